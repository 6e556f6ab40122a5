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

/// How a stored transition relates to the end of its episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum End {
    /// The episode goes on.
    Continues,
    /// A true terminal state (a cart left its rail): the next value is zero.
    Terminal,
    /// The episode's time limit: not terminal, the next value is bootstrapped.
    TimeLimit,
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
        end: End,
        balanced: bool,
    ) {
        let (terminated, truncated) = (end == End::Terminal, end == End::TimeLimit);
        self.d_all
            .push(obs, action, reward, next_obs, terminated, truncated);
        if balanced {
            self.d_bal
                .push(obs, action, reward, next_obs, terminated, truncated);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng;

    /// 100 transitions, the second half from balanced episodes (reward 1 marks them).
    fn replay(p: f64) -> SplitReplay {
        let mut r = SplitReplay::new(1, 1, 1000, p);
        for k in 0..100 {
            let balanced = k >= 50;
            r.push(
                &[k as f32],
                &[0.0],
                balanced as u8 as f32,
                &[0.0],
                End::Continues,
                balanced,
            );
        }
        r
    }

    #[test]
    fn balanced_episodes_go_to_both_buffers() {
        let r = replay(0.3);
        assert_eq!((r.d_all.len(), r.d_bal.len()), (100, 50));
    }

    #[test]
    fn batches_come_from_d_all_with_probability_p() {
        // N draws of a Bernoulli(p): the fraction from D_all has standard deviation
        // sqrt(p (1 - p) / N) = 0.0032 for p = 0.3, N = 20000; the bound is 5 of those
        // (a false alarm once in ~3.5 million seeds).
        let (p, n) = (0.3, 20_000);
        let r = replay(p);
        let mut rng = rng::seeded(11);
        let mut batch = Batch::new(1, 1, 8);
        let (mut from_all, mut balanced_rows, mut rows) = (0usize, 0usize, 0usize);
        for _ in 0..n {
            let all = r.sample_into(&mut rng, 8, &mut batch);
            from_all += all as usize;
            let bal = batch.rewards[..8].iter().filter(|&&x| x == 1.0).count();
            if !all {
                assert_eq!(bal, 8, "a D_bal batch holds balanced transitions only");
            }
            balanced_rows += bal;
            rows += 8;
        }
        let frac = from_all as f64 / n as f64;
        let sigma = (p * (1.0 - p) / n as f64).sqrt();
        assert!(
            (frac - p).abs() < 5.0 * sigma,
            "from D_all: {frac}, p = {p}"
        );
        // Overall, a replayed row is balanced with probability p/2 + (1 - p) = 0.65.
        let share = balanced_rows as f64 / rows as f64;
        let want = p * 0.5 + (1.0 - p);
        let sigma = (want * (1.0 - want) / rows as f64).sqrt() + sigma;
        assert!(
            (share - want).abs() < 5.0 * sigma,
            "balanced share {share}, want {want}"
        );
    }

    #[test]
    fn an_empty_d_bal_means_d_all() {
        let mut r = SplitReplay::new(1, 1, 10, 0.0);
        r.push(&[1.0], &[0.0], 0.0, &[0.0], End::Continues, false);
        let mut batch = Batch::new(1, 1, 2);
        let mut rng = rng::seeded(0);
        assert!((0..100).all(|_| r.sample_into(&mut rng, 2, &mut batch)));
    }
}
