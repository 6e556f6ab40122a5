//! The replay buffer: a preallocated ring of arrays (as Stable-Baselines3's `ReplayBuffer`),
//! with time-limit truncations kept apart from true terminations, and seeded uniform sampling
//! into a preallocated [`Batch`]. Nothing allocates per transition or per sample.

use rand::Rng as _;

use crate::nn::{StoreError, TensorStore};
use crate::rng::Rng;

/// A fixed-capacity ring of transitions `(obs, action, reward, next_obs, terminated,
/// truncated)`; when full, the oldest transition is overwritten.
#[derive(Clone, Debug)]
pub struct ReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    next_obs: Vec<f32>,
    /// 1.0 where the next state is terminal (its value is zero).
    terminated: Vec<f32>,
    /// 1.0 where the episode ended by its time limit (not terminal: bootstrapped).
    truncated: Vec<f32>,
    /// Next slot to write.
    pos: usize,
    len: usize,
}

/// A sample of transitions, row-major, reused across draws.
#[derive(Clone, Debug)]
pub struct Batch {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub len: usize,
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub next_obs: Vec<f32>,
    /// `1 - terminated`: multiplies the bootstrapped next value. Truncations stay 1.
    pub not_done: Vec<f32>,
}

/// Rows `start..start + len` of a [`Batch`] (a minibatch of a replay batch).
#[derive(Clone, Copy, Debug)]
pub struct BatchView<'a> {
    pub len: usize,
    pub obs: &'a [f32],
    pub actions: &'a [f32],
    pub rewards: &'a [f32],
    pub next_obs: &'a [f32],
    pub not_done: &'a [f32],
}

impl Batch {
    pub fn new(obs_dim: usize, act_dim: usize, capacity: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            len: 0,
            obs: vec![0.0; capacity * obs_dim],
            actions: vec![0.0; capacity * act_dim],
            rewards: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            not_done: vec![0.0; capacity],
        }
    }

    pub fn capacity(&self) -> usize {
        self.rewards.len()
    }

    /// The whole batch.
    pub fn view(&self) -> BatchView<'_> {
        self.rows(0, self.len)
    }

    /// Rows `start..start + len` (clamped to the batch).
    pub fn rows(&self, start: usize, len: usize) -> BatchView<'_> {
        let end = (start + len).min(self.len);
        let (o, a) = (self.obs_dim, self.act_dim);
        BatchView {
            len: end - start,
            obs: &self.obs[start * o..end * o],
            actions: &self.actions[start * a..end * a],
            rewards: &self.rewards[start..end],
            next_obs: &self.next_obs[start * o..end * o],
            not_done: &self.not_done[start..end],
        }
    }
}

impl ReplayBuffer {
    pub fn new(obs_dim: usize, act_dim: usize, capacity: usize) -> Self {
        assert!(
            capacity > 0,
            "a replay buffer needs room for one transition"
        );
        Self {
            capacity,
            obs_dim,
            act_dim,
            obs: vec![0.0; capacity * obs_dim],
            actions: vec![0.0; capacity * act_dim],
            rewards: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            terminated: vec![0.0; capacity],
            truncated: vec![0.0; capacity],
            pos: 0,
            len: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Stores one transition, overwriting the oldest when full.
    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) {
        let (o, a, i) = (self.obs_dim, self.act_dim, self.pos);
        self.obs[i * o..(i + 1) * o].copy_from_slice(obs);
        self.actions[i * a..(i + 1) * a].copy_from_slice(action);
        self.rewards[i] = reward;
        self.next_obs[i * o..(i + 1) * o].copy_from_slice(next_obs);
        self.terminated[i] = terminated as u8 as f32;
        self.truncated[i] = truncated as u8 as f32;
        self.pos = (self.pos + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// Draws `n` transitions uniformly with replacement (as SB3 and the authors' buffer) into
    /// `out`, which must have room for them.
    pub fn sample_into(&self, rng: &mut Rng, n: usize, out: &mut Batch) {
        assert!(!self.is_empty(), "sampling an empty replay buffer");
        assert!(
            n <= out.capacity(),
            "the batch has room for {}",
            out.capacity()
        );
        let (o, a) = (self.obs_dim, self.act_dim);
        for k in 0..n {
            let i = rng.random_range(0..self.len);
            out.obs[k * o..(k + 1) * o].copy_from_slice(&self.obs[i * o..(i + 1) * o]);
            out.actions[k * a..(k + 1) * a].copy_from_slice(&self.actions[i * a..(i + 1) * a]);
            out.rewards[k] = self.rewards[i];
            out.next_obs[k * o..(k + 1) * o].copy_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            out.not_done[k] = 1.0 - self.terminated[i];
        }
        out.len = n;
    }

    /// Saves the filled part and the ring position under `prefix`.
    pub fn save_to(&self, store: &mut TensorStore, prefix: &str) {
        let (o, a, n) = (self.obs_dim, self.act_dim, self.len);
        store.insert(&format!("{prefix}.obs"), &[n, o], &self.obs[..n * o]);
        store.insert(
            &format!("{prefix}.actions"),
            &[n, a],
            &self.actions[..n * a],
        );
        store.insert(&format!("{prefix}.rewards"), &[n], &self.rewards[..n]);
        store.insert(
            &format!("{prefix}.next_obs"),
            &[n, o],
            &self.next_obs[..n * o],
        );
        store.insert(&format!("{prefix}.terminated"), &[n], &self.terminated[..n]);
        store.insert(&format!("{prefix}.truncated"), &[n], &self.truncated[..n]);
        let meta = [self.capacity as u64, self.pos as u64, self.len as u64];
        store.insert(&format!("{prefix}.ring"), &[3], &meta);
    }

    /// Restores a buffer saved by [`ReplayBuffer::save_to`] into this one (same dimensions
    /// and capacity).
    pub fn load_from(&mut self, store: &TensorStore, prefix: &str) -> Result<(), StoreError> {
        let ring: Vec<u64> = store.get(&format!("{prefix}.ring"), &[3])?;
        let (capacity, pos, len) = (ring[0] as usize, ring[1] as usize, ring[2] as usize);
        if capacity != self.capacity || len > capacity || pos >= capacity {
            return Err(store.bad_metadata(
                &format!("{prefix}.ring"),
                &format!(
                    "capacity {capacity}, position {pos}, length {len}; this run's buffer has \
                     capacity {}",
                    self.capacity
                ),
            ));
        }
        let (o, a) = (self.obs_dim, self.act_dim);
        store.read_into(
            &format!("{prefix}.obs"),
            &[len, o],
            &mut self.obs[..len * o],
        )?;
        store.read_into(
            &format!("{prefix}.actions"),
            &[len, a],
            &mut self.actions[..len * a],
        )?;
        store.read_into(
            &format!("{prefix}.rewards"),
            &[len],
            &mut self.rewards[..len],
        )?;
        let next = &mut self.next_obs[..len * o];
        store.read_into(&format!("{prefix}.next_obs"), &[len, o], next)?;
        let term = &mut self.terminated[..len];
        store.read_into(&format!("{prefix}.terminated"), &[len], term)?;
        let trunc = &mut self.truncated[..len];
        store.read_into(&format!("{prefix}.truncated"), &[len], trunc)?;
        self.pos = pos;
        self.len = len;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;

    fn filled(capacity: usize, n: usize) -> ReplayBuffer {
        let mut b = ReplayBuffer::new(2, 1, capacity);
        for i in 0..n {
            let x = i as f32;
            b.push(
                &[x, -x],
                &[x / 10.0],
                x,
                &[x + 1.0, -x - 1.0],
                i % 7 == 0,
                i % 5 == 0,
            );
        }
        b
    }

    #[test]
    fn ring_wraps_and_keeps_the_newest() {
        let b = filled(4, 10);
        assert_eq!(b.len(), 4);
        let mut kept: Vec<f32> = b.rewards.clone();
        kept.sort_by(f32::total_cmp);
        assert_eq!(kept, vec![6.0, 7.0, 8.0, 9.0]);
        assert_eq!(b.pos, 10 % 4);
        // Row consistency survives the wrap: obs, next_obs and action belong together.
        for i in 0..4 {
            let r = b.rewards[i];
            assert_eq!(b.obs[2 * i], r);
            assert_eq!(b.next_obs[2 * i], r + 1.0);
            assert_eq!(b.actions[i], r / 10.0);
        }
    }

    #[test]
    fn terminations_and_truncations_are_kept_apart() {
        let b = filled(16, 16);
        let mut batch = Batch::new(2, 1, 4096);
        b.sample_into(&mut seeded(1), 4096, &mut batch);
        for k in 0..batch.len {
            let i = batch.rewards[k] as usize;
            // Only true terminations zero the bootstrap; truncations (i % 5 == 0) do not.
            assert_eq!(
                batch.not_done[k],
                if i.is_multiple_of(7) { 0.0 } else { 1.0 }
            );
        }
        assert_eq!(b.truncated.iter().filter(|&&t| t == 1.0).count(), 4);
    }

    #[test]
    fn sampling_is_uniform_and_seeded() {
        let b = filled(10, 10);
        let mut batch = Batch::new(2, 1, 100_000);
        b.sample_into(&mut seeded(7), 100_000, &mut batch);
        let mut counts = [0usize; 10];
        for &r in &batch.rewards[..batch.len] {
            counts[r as usize] += 1;
        }
        // Each index has probability 0.1: 10,000 expected, sd about 95; allow 5 sd.
        for c in counts {
            assert!((c as f64 - 10_000.0).abs() < 475.0, "{counts:?}");
        }
        let mut again = Batch::new(2, 1, 100_000);
        b.sample_into(&mut seeded(7), 100_000, &mut again);
        assert_eq!(batch.rewards, again.rewards);
    }

    #[test]
    fn minibatch_views_slice_rows() {
        let b = filled(8, 8);
        let mut batch = Batch::new(2, 1, 8);
        b.sample_into(&mut seeded(3), 8, &mut batch);
        let v = batch.rows(2, 3);
        assert_eq!(v.len, 3);
        assert_eq!(v.obs, &batch.obs[4..10]);
        assert_eq!(batch.rows(6, 5).len, 2, "clamped at the end");
    }

    #[test]
    fn save_load_round_trip() {
        let b = filled(6, 9);
        let mut store = TensorStore::new();
        b.save_to(&mut store, "replay");
        let mut c = ReplayBuffer::new(2, 1, 6);
        c.load_from(&store, "replay").expect("loads");
        assert_eq!((c.pos, c.len), (b.pos, b.len));
        assert_eq!(c.obs, b.obs);
        assert_eq!(c.truncated, b.truncated);
        let mut wrong = ReplayBuffer::new(2, 1, 5);
        assert!(wrong.load_from(&store, "replay").is_err());
    }
}
