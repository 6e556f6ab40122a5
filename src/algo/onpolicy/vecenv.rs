//! `n_envs` environments stepped in turn with auto-reset (SB's DummyVecEnv). May import env
//! and ground.

use anyhow::{Context, Result, bail};

use crate::env::Env;
use crate::nn::TensorStore;
use crate::rng::Rng;

/// `n_envs` environments stepped one after another (SB's DummyVecEnv) with auto-reset, and
/// what each has seen of its current episode (for the metrics).
pub struct VecEnv<E> {
    pub envs: Vec<E>,
    pub obs_dim: usize,
    /// The raw observation of each environment (the first of the next episode after a reset).
    pub obs: Vec<f32>,
    /// The last observation of an episode that just ended (for the truncation bootstrap).
    pub final_obs: Vec<f32>,
    pub reward: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub done: Vec<bool>,
    pub episode_return: Vec<f64>,
    pub episode_length: Vec<usize>,
    /// Post-step observations of the current episode, for [`Env::judge_episode`].
    pub episode_obs: Vec<Vec<f32>>,
}

/// One finished episode.
pub struct Episode {
    pub env_steps: usize,
    pub ret: f64,
    pub length: usize,
    pub balanced: f64,
}

impl<E: Env> VecEnv<E> {
    pub fn new(envs: Vec<E>) -> Self {
        let n = envs.len();
        let o = envs[0].obs_dim();
        Self {
            envs,
            obs_dim: o,
            obs: vec![0.0; n * o],
            final_obs: vec![0.0; n * o],
            reward: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            done: vec![false; n],
            episode_return: vec![0.0; n],
            episode_length: vec![0; n],
            episode_obs: (0..n).map(|_| Vec::with_capacity(256 * o)).collect(),
        }
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn reset_all(&mut self, rng: &mut Rng) {
        let o = self.obs_dim;
        for (i, env) in self.envs.iter_mut().enumerate() {
            env.reset(rng, &mut self.obs[i * o..(i + 1) * o]);
        }
    }

    /// Steps every environment with its action in [-1, 1] (clipped, then scaled), resets the
    /// ones whose episode ended, and reports those episodes through `on_episode`.
    pub fn step(
        &mut self,
        actions: &[f32],
        scaled: &mut [f32],
        rng: &mut Rng,
        env_steps: &mut usize,
        on_episode: &mut dyn FnMut(Episode),
    ) {
        let o = self.obs_dim;
        let d = scaled.len();
        for i in 0..self.len() {
            let env = &mut self.envs[i];
            let limit = env.action_limit() as f32;
            for (s, &a) in scaled.iter_mut().zip(&actions[i * d..(i + 1) * d]) {
                *s = a.clamp(-1.0, 1.0) * limit;
            }
            let obs = &mut self.obs[i * o..(i + 1) * o];
            let t = env.step(scaled, obs);
            *env_steps += 1;
            self.reward[i] = t.reward;
            self.terminated[i] = t.terminated;
            self.truncated[i] = t.truncated;
            self.done[i] = t.terminated || t.truncated;
            self.episode_return[i] += t.reward;
            self.episode_length[i] += 1;
            self.episode_obs[i].extend_from_slice(obs);
            if self.done[i] {
                self.final_obs[i * o..(i + 1) * o].copy_from_slice(obs);
                let balanced = env
                    .judge_episode(&self.episode_obs[i])
                    .map_or(f64::NAN, |b| b as u8 as f64);
                on_episode(Episode {
                    env_steps: *env_steps,
                    ret: self.episode_return[i],
                    length: self.episode_length[i],
                    balanced,
                });
                self.episode_return[i] = 0.0;
                self.episode_length[i] = 0;
                self.episode_obs[i].clear();
                env.reset(rng, obs);
            }
        }
    }

    pub fn save_to(&self, store: &mut TensorStore) -> Result<()> {
        let n = self.len();
        let mut states = Vec::new();
        for env in &self.envs {
            let s = env
                .save_state()
                .context("this environment cannot be checkpointed mid-episode")?;
            states.extend(s);
        }
        store.insert("envs.state", &[n, states.len() / n], &states);
        store.insert("envs.obs", &[n, self.obs_dim], &self.obs);
        store.insert("envs.episode_return", &[n], &self.episode_return);
        let lengths: Vec<u64> = self.episode_length.iter().map(|&l| l as u64).collect();
        store.insert("envs.episode_length", &[n], &lengths);
        let seen: Vec<f32> = self.episode_obs.iter().flatten().copied().collect();
        store.insert("envs.episode_obs", &[seen.len()], &seen);
        Ok(())
    }

    pub fn load_from(&mut self, store: &TensorStore) -> Result<()> {
        let n = self.len();
        let shape = store
            .shape("envs.state")
            .context("checkpoint has no envs.state")?
            .to_vec();
        if shape.len() != 2 || shape[0] != n || shape[1] == 0 {
            bail!(
                "checkpoint tensor envs.state has shape {shape:?}, expected [{n}, state size] \
                 (this run has {n} environments)"
            );
        }
        let states: Vec<f64> = store.get("envs.state", &shape)?;
        for (env, s) in self.envs.iter_mut().zip(states.chunks(shape[1])) {
            if !env.load_state(s) {
                bail!("checkpoint environment state {s:?} does not fit this environment");
            }
        }
        store.read_into("envs.obs", &[n, self.obs_dim], &mut self.obs)?;
        store.read_into("envs.episode_return", &[n], &mut self.episode_return)?;
        let lengths: Vec<u64> = store.get("envs.episode_length", &[n])?;
        // The observations seen so far in each episode; lengths beyond any episode are refused
        // before they are multiplied (no overflow, no allocation from a crafted number).
        let total = lengths
            .iter()
            .try_fold(0usize, |acc, &l| {
                usize::try_from(l)
                    .ok()
                    .filter(|&l| l <= crate::env::acrobot::MAX_EPISODE_STEPS)
                    .and_then(|l| l.checked_mul(self.obs_dim))
                    .and_then(|k| acc.checked_add(k))
            })
            .with_context(|| {
                format!("checkpoint tensor envs.episode_length = {lengths:?}: not episode lengths")
            })?;
        let seen: Vec<f32> = store.get("envs.episode_obs", &[total])?;
        let mut start = 0;
        for (i, &l) in lengths.iter().enumerate() {
            self.episode_length[i] = l as usize;
            let end = start + l as usize * self.obs_dim;
            self.episode_obs[i].clear();
            self.episode_obs[i].extend_from_slice(&seen[start..end]);
            start = end;
        }
        Ok(())
    }
}
