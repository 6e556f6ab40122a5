//! SSAC's split replay (the paper's "needle in a haystack" fix): every transition goes to
//! `D_all`, those of balanced episodes to `D_bal` too, and each replay batch is drawn from
//! `D_all` with probability p, else from `D_bal`. May import the rest of `algo`, nn and ground.

use rand::Rng as _;

use crate::algo::offpolicy::buffer::{Batch, ReplayBuffer};
use crate::nn::{StoreError, TensorStore};
use crate::rng::Rng;

/// `D_all` and `D_bal` with the probability `p` of drawing from `D_all`.
#[derive(Clone, Debug)]
pub struct SplitReplay {
    pub d_all: ReplayBuffer,
    pub d_bal: ReplayBuffer,
    /// The probability of drawing a batch from `D_all` (`needle_lookup_prob`).
    pub p: f64,
}

impl SplitReplay {
    pub fn new(obs_dim: usize, act_dim: usize, capacity: usize, p: f64) -> Self {
        Self {
            d_all: ReplayBuffer::new(obs_dim, act_dim, capacity),
            d_bal: ReplayBuffer::new(obs_dim, act_dim, capacity),
            p,
        }
    }

    /// Stores one transition in `D_all`, and in `D_bal` if its episode balanced.
    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        truncated: bool,
        balanced: bool,
    ) {
        self.d_all
            .push(obs, action, reward, next_obs, false, truncated);
        if balanced {
            self.d_bal
                .push(obs, action, reward, next_obs, false, truncated);
        }
    }

    /// Draws `n` transitions into `batch`: from `D_all` with probability p (always while
    /// `D_bal` is empty), else from `D_bal`. Returns whether the batch came from `D_all`.
    pub fn sample_into(&self, rng: &mut Rng, n: usize, batch: &mut Batch) -> bool {
        let from_all = self.d_bal.is_empty() || rng.random::<f64>() < self.p;
        let source = if from_all { &self.d_all } else { &self.d_bal };
        source.sample_into(rng, n, batch);
        from_all
    }

    /// Both buffers, under the checkpoint names `d_all` and `d_bal`.
    pub fn save_to(&self, store: &mut TensorStore) {
        self.d_all.save_to(store, "d_all");
        self.d_bal.save_to(store, "d_bal");
    }

    pub fn load_from(&mut self, store: &TensorStore) -> Result<(), StoreError> {
        self.d_all.load_from(store, "d_all")?;
        self.d_bal.load_from(store, "d_bal")
    }
}
