//! SB's VecNormalize: running mean and variance of observations and of discounted returns,
//! merged batch by batch. May import nn, env and ground.

use anyhow::Result;

use crate::nn::{StoreError, TensorStore};

/// VecNormalize's clip of normalised observations and of scaled rewards.
pub const NORMALIZE_CLIP: f64 = 10.0;
/// VecNormalize's epsilon under the square root.
pub const NORMALIZE_EPS: f64 = 1e-8;

/// SB's `RunningMeanStd`: mean and (population) variance of everything seen, merged batch by
/// batch with Chan et al.'s parallel formula, starting from mean 0, variance 1 and a pseudo
/// count of 1e-4.
#[derive(Clone, Debug, PartialEq)]
pub struct RunningMeanStd {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    pub count: f64,
}

impl RunningMeanStd {
    pub fn new(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
        }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Merges a batch of rows (`rows x dim`, row-major).
    pub fn update(&mut self, batch: &[f64]) {
        let d = self.dim();
        let n = batch.len() / d;
        if n == 0 {
            return;
        }
        let (nf, tot) = (n as f64, self.count + n as f64);
        for j in 0..d {
            let col = || batch.iter().skip(j).step_by(d);
            let batch_mean = col().sum::<f64>() / nf;
            let batch_var = col().map(|x| (x - batch_mean).powi(2)).sum::<f64>() / nf;
            let delta = batch_mean - self.mean[j];
            let m2 =
                self.var[j] * self.count + batch_var * nf + delta * delta * self.count * nf / tot;
            self.mean[j] += delta * nf / tot;
            self.var[j] = m2 / tot;
        }
        self.count = tot;
    }

    fn save_to(&self, store: &mut TensorStore, prefix: &str) {
        store.insert(&format!("{prefix}.mean"), &[self.dim()], &self.mean);
        store.insert(&format!("{prefix}.var"), &[self.dim()], &self.var);
        store.insert(&format!("{prefix}.count"), &[1], &[self.count]);
    }

    fn load_from(&mut self, store: &TensorStore, prefix: &str) -> Result<(), StoreError> {
        let d = self.dim();
        store.read_into(&format!("{prefix}.mean"), &[d], &mut self.mean)?;
        store.read_into(&format!("{prefix}.var"), &[d], &mut self.var)?;
        let mut c = [0.0];
        store.read_into(&format!("{prefix}.count"), &[1], &mut c)?;
        self.count = c[0];
        Ok(())
    }
}

/// VecNormalize (SB2/SB3): observations become `clip((obs - mean) / sqrt(var + 1e-8), ±10)`;
/// rewards are divided by the standard deviation of the discounted return
/// `ret = gamma * ret + r` (reset at episode ends) and clipped to ±10. The statistics update
/// while training and are frozen for evaluation (and for the bootstrap value of a final
/// observation, which is normalised with the statistics that already include this step).
#[derive(Clone, Debug, PartialEq)]
pub struct Normalizer {
    pub enabled: bool,
    pub gamma: f64,
    pub obs_rms: RunningMeanStd,
    pub ret_rms: RunningMeanStd,
    /// Each environment's running discounted return (VecNormalize's `ret`).
    pub returns: Vec<f64>,
    /// Scratch: a batch of observations (or returns) in f64 for the statistics.
    batch: Vec<f64>,
}

impl Normalizer {
    pub fn new(enabled: bool, gamma: f64, obs_dim: usize, n_envs: usize) -> Self {
        Self {
            enabled,
            gamma,
            obs_rms: RunningMeanStd::new(obs_dim),
            ret_rms: RunningMeanStd::new(1),
            returns: vec![0.0; n_envs],
            batch: vec![0.0; n_envs * obs_dim.max(1)],
        }
    }

    /// Updates the observation statistics with a batch of raw observations (`n_envs x
    /// obs_dim`), then writes them normalised (VecNormalize's `_normalize_observation` while
    /// training).
    pub fn observe(&mut self, raw: &[f32], out: &mut [f32]) {
        if self.enabled {
            self.batch.clear();
            self.batch.extend(raw.iter().map(|&x| x as f64));
            self.obs_rms.update(&self.batch);
        }
        self.normalize_obs(raw, out);
    }

    /// Normalises observations with the current (frozen) statistics.
    pub fn normalize_obs(&self, raw: &[f32], out: &mut [f32]) {
        if !self.enabled {
            out[..raw.len()].copy_from_slice(raw);
            return;
        }
        normalize_with(&self.obs_rms.mean, &self.obs_rms.var, raw, out);
    }

    /// Scales one step's raw rewards of all environments into `out`, updating the return
    /// statistics, then zeroes the running return of every environment whose episode ended.
    pub fn scale_rewards(&mut self, raw: &[f64], done: &[bool], out: &mut [f32]) {
        if !self.enabled {
            for (o, &r) in out.iter_mut().zip(raw) {
                *o = r as f32;
            }
            return;
        }
        for (ret, &r) in self.returns.iter_mut().zip(raw) {
            *ret = *ret * self.gamma + r;
        }
        self.batch.clear();
        self.batch.extend_from_slice(&self.returns);
        self.ret_rms.update(&self.batch);
        let scale = 1.0 / (self.ret_rms.var[0] + NORMALIZE_EPS).sqrt();
        for (o, &r) in out.iter_mut().zip(raw) {
            *o = (r * scale).clamp(-NORMALIZE_CLIP, NORMALIZE_CLIP) as f32;
        }
        for (ret, &d) in self.returns.iter_mut().zip(done) {
            if d {
                *ret = 0.0;
            }
        }
    }

    pub fn save_to(&self, store: &mut TensorStore) {
        store.set_metadata(
            "normalizer.enabled",
            if self.enabled { "true" } else { "false" },
        );
        self.obs_rms.save_to(store, "normalizer.obs");
        self.ret_rms.save_to(store, "normalizer.ret");
        store.insert("normalizer.returns", &[self.returns.len()], &self.returns);
    }

    pub fn load_from(&mut self, store: &TensorStore) -> Result<(), StoreError> {
        self.obs_rms.load_from(store, "normalizer.obs")?;
        self.ret_rms.load_from(store, "normalizer.ret")?;
        let n = self.returns.len();
        store.read_into("normalizer.returns", &[n], &mut self.returns)
    }
}

/// `clip((x - mean) / sqrt(var + eps), ±10)` row by row.
pub fn normalize_with(mean: &[f64], var: &[f64], raw: &[f32], out: &mut [f32]) {
    let d = mean.len();
    for (k, (o, &x)) in out.iter_mut().zip(raw).enumerate() {
        let j = k % d;
        let z = (x as f64 - mean[j]) / (var[j] + NORMALIZE_EPS).sqrt();
        *o = z.clamp(-NORMALIZE_CLIP, NORMALIZE_CLIP) as f32;
    }
}
