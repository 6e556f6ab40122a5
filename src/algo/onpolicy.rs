//! What PPO, A2C and TRPO share (Stable-Baselines' `common/`): N environments stepped in turn
//! with auto-reset, VecNormalize's running normalisation of observations and returns, the
//! Gaussian actor-critic, the rollout buffer, GAE(λ), and the training loop that logs every
//! episode and checkpoints at rollout boundaries so that a resumed run ends bitwise where an
//! uninterrupted one would.
//!
//! Each algorithm module (`ppo.rs`, `a2c.rs`, `trpo.rs`) owns its update and its preset and
//! implements [`OnPolicyAgent`]; everything else is here, once.
//!
//! Conventions:
//! - Actions live in `[-1, 1]`: the policy's Gaussian sample is stored unclipped (SB stores
//!   the sample; its log-probability is the sample's), clipped to `[-1, 1]`, then multiplied
//!   by [`Env::action_limit`] for the environment.
//! - Time limits are not terminal (SPEC §1): at a truncation the discounted value of the final
//!   observation is added to the reward, as SB3's `collect_rollouts` does, and the λ-trace is
//!   cut there as at a true termination.
//! - Row `k = t * n_envs + i` of every rollout array is environment `i` at rollout step `t`.

use anyhow::{Context, Result, bail};
use nalgebra::DMatrix;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::Actor;
use super::run::{
    Metrics, Progress, RunOptions, WALL_TIME, check_finite, checkpoint_path, load_rng, recent_mean,
    save_rng,
};
use super::sac::fill_normal;
use super::task::{AcrobotTask, EnvKind};
use crate::config::Config;
use crate::env::{Env, Pendulum, PendulumConfig};
use crate::nn::{Activation, DiagGaussian, Mlp, MlpWorkspace, StoreError, TensorStore};
use crate::rng::{self, Rng};

/// VecNormalize's clip of normalised observations and of scaled rewards.
pub const NORMALIZE_CLIP: f64 = 10.0;
/// VecNormalize's epsilon under the square root.
pub const NORMALIZE_EPS: f64 = 1e-8;

/// A learning-rate schedule over the run, as SB3 writes them (`lin_7e-4` in the zoo).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LrSchedule {
    /// The same learning rate throughout (SB2's `lr_schedule='constant'`).
    Constant,
    /// `lr * progress_remaining`, decaying linearly to 0 at `total_steps` (SB3's
    /// `linear_schedule`, evaluated once per update after the rollout).
    Linear,
}

impl LrSchedule {
    /// The learning rate when a fraction `progress_remaining` of the run is left.
    pub fn at(self, lr: f64, progress_remaining: f64) -> f64 {
        match self {
            LrSchedule::Constant => lr,
            LrSchedule::Linear => lr * progress_remaining.clamp(0.0, 1.0),
        }
    }
}

/// How rollouts are collected: the part of a preset the shared loop reads.
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutSettings {
    /// Environments stepped in turn.
    pub n_envs: usize,
    /// Steps per environment per rollout (the batch is `n_envs * n_steps`).
    pub n_steps: usize,
    pub gamma: f64,
    pub gae_lambda: f64,
    /// VecNormalize on observations and returns.
    pub normalize: bool,
}

/// The actor-critic's architecture and initialisation: the rest of a preset the shared code
/// reads.
#[derive(Clone, Debug, PartialEq)]
pub struct NetSettings {
    /// Hidden widths of the policy and of the (separate) value network; tanh units.
    pub hidden: Vec<usize>,
    /// SB's orthogonal initialisation (gains sqrt 2 / 0.01 / 1), else PyTorch's default.
    pub ortho_init: bool,
    /// Initial value of every component of the state-independent `log_std`.
    pub log_std_init: f64,
}

pub use crate::config::Check;

impl Check<'_> {
    /// The checks every on-policy preset needs.
    pub fn common(
        &self,
        total_steps: usize,
        r: &RolloutSettings,
        n: &NetSettings,
    ) -> Result<(), String> {
        self.at_least_one("total_steps", total_steps)?;
        self.at_least_one("n_envs", r.n_envs)?;
        self.at_least_one("n_steps", r.n_steps)?;
        self.unit("gamma", r.gamma, false)?;
        self.unit("gae_lambda", r.gae_lambda, true)?;
        self.widths("hidden", &n.hidden)?;
        if !n.log_std_init.is_finite() {
            return self.fail("log_std_init", n.log_std_init.to_string(), "a finite value");
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Normalisation (SB's VecNormalize)
// ---------------------------------------------------------------------------------------------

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
fn normalize_with(mean: &[f64], var: &[f64], raw: &[f32], out: &mut [f32]) {
    let d = mean.len();
    for (k, (o, &x)) in out.iter_mut().zip(raw).enumerate() {
        let j = k % d;
        let z = (x as f64 - mean[j]) / (var[j] + NORMALIZE_EPS).sqrt();
        *o = z.clamp(-NORMALIZE_CLIP, NORMALIZE_CLIP) as f32;
    }
}

// ---------------------------------------------------------------------------------------------
// The actor-critic
// ---------------------------------------------------------------------------------------------

/// SB's `MlpPolicy` for continuous actions with separate networks: the policy MLP gives the
/// Gaussian mean, one `log_std` vector (state-independent, a free parameter) gives its spread,
/// and a separate value MLP gives V(s); tanh hidden units. Observations are normalised ones.
#[derive(Clone, Debug)]
pub struct ActorCritic {
    /// `obs -> hidden -> act_dim`: the mean of the action distribution.
    pub pi: Mlp,
    pub log_std: Vec<f32>,
    /// `dL/d log_std`, the gradient companion of `log_std` (as [`Mlp::grads`] is of `pi`).
    pub log_std_grad: Vec<f32>,
    /// `obs -> hidden -> 1`: the state value.
    pub vf: Mlp,
    pub dist: DiagGaussian,
    pi_ws: MlpWorkspace,
    vf_ws: MlpWorkspace,
    eps: Vec<f32>,
}

impl ActorCritic {
    /// Networks for batches of up to `max_batch` rows in [`ActorCritic::act`] and
    /// [`ActorCritic::values`] (the number of environments).
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        net: &NetSettings,
        max_batch: usize,
        rng: &mut Rng,
    ) -> Self {
        let sizes = |out: usize| {
            let mut s = vec![obs_dim];
            s.extend(&net.hidden);
            s.push(out);
            s
        };
        let mut pi = Mlp::new(&sizes(act_dim), Activation::Tanh, rng);
        let mut vf = Mlp::new(&sizes(1), Activation::Tanh, rng);
        if net.ortho_init {
            // SB2 (`ortho_init(np.sqrt(2))` in `mlp_extractor`, `init_scale=0.01` for the
            // action mean, 1 for the value) and SB3 (`ActorCriticPolicy._build`, ortho_init).
            orthogonal_init(&mut pi, 2f64.sqrt(), 0.01, rng);
            orthogonal_init(&mut vf, 2f64.sqrt(), 1.0, rng);
        }
        let pi_ws = pi.workspace(max_batch);
        let vf_ws = vf.workspace(max_batch);
        Self {
            pi,
            log_std: vec![net.log_std_init as f32; act_dim],
            log_std_grad: vec![0.0; act_dim],
            vf,
            dist: DiagGaussian::new(act_dim),
            pi_ws,
            vf_ws,
            eps: vec![0.0; max_batch * act_dim],
        }
    }

    pub fn obs_dim(&self) -> usize {
        self.pi.input_dim()
    }
    pub fn act_dim(&self) -> usize {
        self.log_std.len()
    }

    /// Samples `a = mu(s) + sigma eps` for each row of `obs`, with its log-probability and
    /// V(s) (one forward of each network, as SB's `policy.forward` in `collect_rollouts`).
    pub fn act(
        &mut self,
        obs: &[f32],
        rng: &mut Rng,
        actions: &mut [f32],
        values: &mut [f32],
        log_probs: &mut [f32],
    ) {
        let n = obs.len() / self.obs_dim();
        let d = self.act_dim();
        let eps = &mut self.eps[..n * d];
        fill_normal(rng, eps);
        let mean = self.pi.forward(&mut self.pi_ws, obs);
        self.dist
            .sample(mean, &self.log_std, eps, &mut actions[..n * d]);
        self.dist
            .log_prob(mean, &self.log_std, &actions[..n * d], &mut log_probs[..n]);
        let v = self.vf.forward(&mut self.vf_ws, obs);
        values[..n].copy_from_slice(v);
    }

    /// V(s) for the rows of `obs` (at most `max_batch`).
    pub fn values(&mut self, obs: &[f32], out: &mut [f32]) {
        let v = self.vf.forward(&mut self.vf_ws, obs);
        out[..v.len()].copy_from_slice(v);
    }

    /// Saves the networks as `{prefix}.policy`, `{prefix}.log_std`, `{prefix}.value`.
    pub fn save_to(&self, store: &mut TensorStore, prefix: &str) {
        self.pi.save_to(store, &format!("{prefix}.policy"));
        store.insert(
            &format!("{prefix}.log_std"),
            &[self.act_dim()],
            &self.log_std,
        );
        self.vf.save_to(store, &format!("{prefix}.value"));
    }

    pub fn load_from(&mut self, store: &TensorStore, prefix: &str) -> Result<(), StoreError> {
        self.pi.load_from(store, &format!("{prefix}.policy"))?;
        let d = self.act_dim();
        store.read_into(&format!("{prefix}.log_std"), &[d], &mut self.log_std)?;
        self.vf.load_from(store, &format!("{prefix}.value"))
    }
}

/// Orthogonal weights (`torch.nn.init.orthogonal_`: QR of a Gaussian matrix, signs fixed by
/// R's diagonal), scaled by `hidden_gain` for the hidden layers and `output_gain` for the last
/// one; zero biases.
pub fn orthogonal_init(mlp: &mut Mlp, hidden_gain: f64, output_gain: f64, rng: &mut Rng) {
    let last = mlp.n_layers() - 1;
    for l in 0..mlp.n_layers() {
        let (rows, cols) = (mlp.sizes()[l + 1], mlp.sizes()[l]);
        let gain = if l == last { output_gain } else { hidden_gain };
        let q = orthogonal(rows, cols, rng);
        let w = mlp.weight_range(l);
        for (p, &v) in mlp.params_mut()[w].iter_mut().zip(&q) {
            *p = (gain * v) as f32;
        }
        let b = mlp.bias_range(l);
        mlp.params_mut()[b].fill(0.0);
    }
}

/// A `rows x cols` matrix (row-major) with orthonormal rows or columns, whichever are fewer.
fn orthogonal(rows: usize, cols: usize, rng: &mut Rng) -> Vec<f64> {
    let (r, c) = if rows < cols {
        (cols, rows)
    } else {
        (rows, cols)
    };
    let mut draws = Vec::with_capacity(r * c);
    for _ in 0..r * c {
        let x: f64 = StandardNormal.sample(rng);
        draws.push(x);
    }
    let a = DMatrix::from_row_slice(r, c, &draws);
    let qr = a.qr();
    let mut q = qr.q();
    let rm = qr.r();
    for j in 0..c {
        if rm[(j, j)] < 0.0 {
            q.column_mut(j).neg_mut();
        }
    }
    let mut out = vec![0.0; rows * cols];
    for i in 0..rows {
        for j in 0..cols {
            out[i * cols + j] = if rows < cols { q[(j, i)] } else { q[(i, j)] };
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Rollouts and GAE
// ---------------------------------------------------------------------------------------------

/// One rollout of `n_steps` steps of `n_envs` environments (SB's `RolloutBuffer`).
#[derive(Clone, Debug)]
pub struct RolloutBuffer {
    pub n_steps: usize,
    pub n_envs: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// The (normalised) observations the policy saw, `rows x obs_dim`.
    pub obs: Vec<f32>,
    /// The unclipped Gaussian samples, `rows x act_dim`.
    pub actions: Vec<f32>,
    /// The (scaled) rewards, with `gamma V(final obs)` added at a time-limit truncation.
    pub rewards: Vec<f32>,
    /// V(s) at collection time.
    pub values: Vec<f32>,
    /// log pi(a|s) at collection time.
    pub log_probs: Vec<f32>,
    /// The episode reached a true terminal state at this step.
    pub terminated: Vec<bool>,
    /// The episode hit its time limit at this step (bootstrapped through the reward).
    pub truncated: Vec<bool>,
    /// V(s) of the observation after the last step, per environment.
    pub last_values: Vec<f32>,
    /// GAE(λ) advantages and the λ-returns `advantages + values`, from [`RolloutBuffer::finish`].
    pub advantages: Vec<f32>,
    pub returns: Vec<f32>,
}

impl RolloutBuffer {
    pub fn new(n_steps: usize, n_envs: usize, obs_dim: usize, act_dim: usize) -> Self {
        let rows = n_steps * n_envs;
        Self {
            n_steps,
            n_envs,
            obs_dim,
            act_dim,
            obs: vec![0.0; rows * obs_dim],
            actions: vec![0.0; rows * act_dim],
            rewards: vec![0.0; rows],
            values: vec![0.0; rows],
            log_probs: vec![0.0; rows],
            terminated: vec![false; rows],
            truncated: vec![false; rows],
            last_values: vec![0.0; n_envs],
            advantages: vec![0.0; rows],
            returns: vec![0.0; rows],
        }
    }

    /// Rows in the rollout (`n_steps * n_envs`).
    pub fn len(&self) -> usize {
        self.n_steps * self.n_envs
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Computes advantages and returns (GAE, see [`gae`]).
    pub fn finish(&mut self, gamma: f64, lambda: f64) {
        gae(
            &self.rewards,
            &self.values,
            (&self.terminated, &self.truncated),
            &self.last_values,
            (gamma, lambda),
            &mut self.advantages,
            &mut self.returns,
        );
    }

    /// `1 - Var(returns - values) / Var(returns)` of this rollout (SB's explained_variance;
    /// NaN when the returns are constant).
    pub fn explained_variance(&self) -> f64 {
        let var = |f: &dyn Fn(usize) -> f64| {
            let n = self.len() as f64;
            let mean = (0..self.len()).map(f).sum::<f64>() / n;
            (0..self.len()).map(|k| (f(k) - mean).powi(2)).sum::<f64>() / n
        };
        let var_y = var(&|k| self.returns[k] as f64);
        let var_res = var(&|k| (self.returns[k] - self.values[k]) as f64);
        if var_y == 0.0 {
            f64::NAN
        } else {
            1.0 - var_res / var_y
        }
    }
}

/// Generalised advantage estimation (Schulman et al. 2016, "High-dimensional continuous
/// control using GAE"), as SB3's `compute_returns_and_advantage`:
///
/// ```text
/// delta_t = r_t + gamma V(s_{t+1}) (1 - done_t) - V(s_t)
/// A_t     = delta_t + gamma lambda (1 - done_t) A_{t+1},      R_t = A_t + V(s_t)
/// ```
///
/// with `V(s_T)` = `last_values` after the last step. `done` is termination or truncation:
/// a truncation's `gamma V(final obs)` is already in its reward. lambda = 1 gives A2C's
/// n-step returns (Mnih et al. 2016). Rows are `t * n_envs + i`, `n_envs = last_values.len()`.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    (terminated, truncated): (&[bool], &[bool]),
    last_values: &[f32],
    (gamma, lambda): (f64, f64),
    advantages: &mut [f32],
    returns: &mut [f32],
) {
    let n_envs = last_values.len();
    let rows = rewards.len();
    assert!(
        rows.is_multiple_of(n_envs),
        "rollout rows are not whole steps"
    );
    let n_steps = rows / n_envs;
    for i in 0..n_envs {
        let mut last_gae = 0.0f64;
        for t in (0..n_steps).rev() {
            let k = t * n_envs + i;
            let next_non_terminal = if terminated[k] || truncated[k] {
                0.0
            } else {
                1.0
            };
            let next_value = if t + 1 == n_steps {
                last_values[i]
            } else {
                values[k + n_envs]
            } as f64;
            let delta =
                rewards[k] as f64 + gamma * next_value * next_non_terminal - values[k] as f64;
            last_gae = delta + gamma * lambda * next_non_terminal * last_gae;
            advantages[k] = last_gae as f32;
            returns[k] = (last_gae + values[k] as f64) as f32;
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The algorithms' side, and the evaluation actor
// ---------------------------------------------------------------------------------------------

/// What the loop needs of an on-policy algorithm.
pub trait OnPolicyAgent {
    /// The checkpoint prefix ("ppo", "a2c", "trpo").
    fn name(&self) -> &'static str;
    /// Names of the statistics [`OnPolicyAgent::update`] returns, in order.
    fn stat_columns(&self) -> Vec<&'static str>;
    fn actor_critic(&mut self) -> &mut ActorCritic;
    /// Learns from a finished rollout (advantages and returns computed); `progress_remaining`
    /// is `1 - env_steps / total_steps` (for learning-rate schedules). Returns the statistics.
    fn update(
        &mut self,
        rollout: &RolloutBuffer,
        rng: &mut Rng,
        progress_remaining: f64,
    ) -> Vec<f64>;
    /// Networks and optimiser states.
    fn save_to(&self, store: &mut TensorStore);
    fn load_from(&mut self, store: &TensorStore) -> Result<(), StoreError>;
}

/// The trained policy for evaluation: `clip(mu(normalise(obs)), -1, 1)`, the Gaussian mean
/// after VecNormalize's observation normalisation with the statistics frozen at the end of
/// training (SB's `predict(deterministic=True)` with `VecNormalize(training=False)`).
#[derive(Clone, Debug)]
pub struct OnPolicyActor {
    pub pi: Mlp,
    pub log_std: Vec<f32>,
    /// `(mean, var)` of the observation normaliser, if the run normalised observations.
    pub obs_norm: Option<(Vec<f64>, Vec<f64>)>,
    ws: Option<MlpWorkspace>,
    normalized: Vec<f32>,
}

impl OnPolicyActor {
    /// The actor saved under `prefix` in a checkpoint of the on-policy loop.
    pub fn from_store(store: &TensorStore, prefix: &str) -> Result<Self> {
        let pi = Mlp::from_store(store, &format!("{prefix}.policy"))?;
        let d = pi.output_dim();
        let log_std: Vec<f32> = store.get(&format!("{prefix}.log_std"), &[d])?;
        let obs_norm = match store.metadata("normalizer.enabled") {
            Some("true") => {
                let o = pi.input_dim();
                let mean: Vec<f64> = store.get("normalizer.obs.mean", &[o])?;
                let var: Vec<f64> = store.get("normalizer.obs.var", &[o])?;
                Some((mean, var))
            }
            Some("false") => None,
            _ => bail!("checkpoint has no on-policy normaliser (normalizer.enabled)"),
        };
        Ok(Self {
            pi,
            log_std,
            obs_norm,
            ws: None,
            normalized: Vec::new(),
        })
    }
}

impl Actor for OnPolicyActor {
    fn actions(&mut self, obs: &[f32], out: &mut [f32]) {
        let n = obs.len() / self.pi.input_dim();
        if self.ws.as_ref().is_none_or(|w| w.max_batch() < n) {
            self.ws = Some(self.pi.workspace(n.max(1)));
        }
        self.normalized.resize(obs.len(), 0.0);
        match &self.obs_norm {
            Some((mean, var)) => normalize_with(mean, var, obs, &mut self.normalized),
            None => self.normalized.copy_from_slice(obs),
        }
        let ws = self.ws.as_mut().expect("workspace just made");
        let mean = self.pi.forward(ws, &self.normalized);
        for (o, &m) in out.iter_mut().zip(mean) {
            *o = m.clamp(-1.0, 1.0);
        }
    }

    fn save_model(&self, store: &mut TensorStore, prefix: &str) {
        self.pi.save_to(store, prefix);
        store.insert(
            &format!("{prefix}.log_std"),
            &[self.log_std.len()],
            &self.log_std,
        );
        let normalisation = match &self.obs_norm {
            Some((mean, var)) => {
                let o = mean.len();
                let mean32: Vec<f32> = mean.iter().map(|&x| x as f32).collect();
                let var32: Vec<f32> = var.iter().map(|&x| x as f32).collect();
                store.insert(&format!("{prefix}.obs_mean"), &[o], &mean32);
                store.insert(&format!("{prefix}.obs_var"), &[o], &var32);
                "x = clip((obs - obs_mean) / sqrt(obs_var + 1e-8), -10, 10)"
            }
            None => "x = obs",
        };
        store.set_metadata(
            &format!("{prefix}.output"),
            &format!(
                "{normalisation}; mean = net(x) per action dim; deterministic action = \
                 max_torque * clip(mean, -1, 1); exploration adds exp(log_std) * N(0, 1)"
            ),
        );
    }
}

// ---------------------------------------------------------------------------------------------
// The environments and the loop
// ---------------------------------------------------------------------------------------------

/// `n_envs` environments stepped one after another (SB's DummyVecEnv) with auto-reset, and
/// what each has seen of its current episode (for the metrics).
struct VecEnv<E> {
    envs: Vec<E>,
    obs_dim: usize,
    /// The raw observation of each environment (the first of the next episode after a reset).
    obs: Vec<f32>,
    /// The last observation of an episode that just ended (for the truncation bootstrap).
    final_obs: Vec<f32>,
    reward: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    done: Vec<bool>,
    episode_return: Vec<f64>,
    episode_length: Vec<usize>,
    /// Post-step observations of the current episode, for [`Env::judge_episode`].
    episode_obs: Vec<Vec<f32>>,
}

/// One finished episode.
struct Episode {
    env_steps: usize,
    ret: f64,
    length: usize,
    balanced: f64,
}

impl<E: Env> VecEnv<E> {
    fn new(envs: Vec<E>) -> Self {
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

    fn len(&self) -> usize {
        self.envs.len()
    }

    fn reset_all(&mut self, rng: &mut Rng) {
        let o = self.obs_dim;
        for (i, env) in self.envs.iter_mut().enumerate() {
            env.reset(rng, &mut self.obs[i * o..(i + 1) * o]);
        }
    }

    /// Steps every environment with its action in [-1, 1] (clipped, then scaled), resets the
    /// ones whose episode ended, and reports those episodes through `on_episode`.
    fn step(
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

    fn save_to(&self, store: &mut TensorStore) -> Result<()> {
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

    fn load_from(&mut self, store: &TensorStore) -> Result<()> {
        let n = self.len();
        let shape = store
            .shape("envs.state")
            .context("checkpoint has no envs.state")?
            .to_vec();
        if shape.len() != 2 || shape[0] != n {
            bail!("checkpoint holds {shape:?} environment states, this run has {n} environments");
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
        let total: usize = lengths.iter().map(|&l| l as usize * self.obs_dim).sum();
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

/// The loop's own state, saved in every checkpoint.
struct LoopState {
    rng: Rng,
    env_steps: usize,
    episodes: usize,
    updates: usize,
    metrics: Metrics,
    /// The statistics of the last update (logged with every episode until the next).
    last_stats: Vec<f64>,
    /// Every episode return so far (for the progress message).
    returns: Vec<f64>,
    wall_before: f64,
}

/// The environment side of the loop: the environments, the normaliser, the rollout being
/// filled, and the scratch of one step (preallocated: collecting allocates nothing but the
/// metrics rows of finished episodes).
struct Sampler<E> {
    venv: VecEnv<E>,
    normalizer: Normalizer,
    rollout: RolloutBuffer,
    gamma: f64,
    /// The normalised observation of each environment: the policy's next input.
    obs_norm: Vec<f32>,
    scaled: Vec<f32>,
    step_rewards: Vec<f32>,
    boot_envs: Vec<usize>,
    boot_obs: Vec<f32>,
    boot_norm: Vec<f32>,
    boot_values: Vec<f32>,
}

impl<E: Env> Sampler<E> {
    fn new(envs: Vec<E>, settings: &RolloutSettings) -> Self {
        let (n, o, d) = (envs.len(), envs[0].obs_dim(), envs[0].act_dim());
        Self {
            venv: VecEnv::new(envs),
            normalizer: Normalizer::new(settings.normalize, settings.gamma, o, n),
            rollout: RolloutBuffer::new(settings.n_steps, n, o, d),
            gamma: settings.gamma,
            obs_norm: vec![0.0; n * o],
            scaled: vec![0.0; d],
            step_rewards: vec![0.0; n],
            boot_envs: Vec::with_capacity(n),
            boot_obs: vec![0.0; n * o],
            boot_norm: vec![0.0; n * o],
            boot_values: vec![0.0; n],
        }
    }

    /// Fresh episodes everywhere (VecNormalize.reset: the first observations update the
    /// statistics too).
    fn reset(&mut self, rng: &mut Rng) {
        self.venv.reset_all(rng);
        self.normalizer.observe(&self.venv.obs, &mut self.obs_norm);
    }

    /// Fills the rollout (SB3's `collect_rollouts`) and computes its advantages; every
    /// episode that ends becomes a metrics row.
    fn collect(
        &mut self,
        agent: &mut dyn OnPolicyAgent,
        st: &mut LoopState,
        elapsed: f64,
        gae_lambda: f64,
    ) {
        let (n, o, d) = (self.venv.len(), self.venv.obs_dim, self.rollout.act_dim);
        for t in 0..self.rollout.n_steps {
            let rows = t * n..(t + 1) * n;
            let r = &mut self.rollout;
            r.obs[rows.start * o..rows.end * o].copy_from_slice(&self.obs_norm);
            let actions = &mut r.actions[rows.start * d..rows.end * d];
            agent.actor_critic().act(
                &self.obs_norm,
                &mut st.rng,
                actions,
                &mut r.values[rows.clone()],
                &mut r.log_probs[rows.clone()],
            );
            let LoopState {
                rng,
                env_steps,
                episodes,
                metrics,
                last_stats,
                returns,
                ..
            } = st;
            self.venv.step(
                actions,
                &mut self.scaled,
                rng,
                env_steps,
                &mut |e: Episode| {
                    *episodes += 1;
                    let mut row = vec![
                        e.env_steps as f64,
                        *episodes as f64,
                        e.ret,
                        e.length as f64,
                        e.balanced,
                    ];
                    row.extend_from_slice(last_stats);
                    row.push(elapsed);
                    metrics.push(row);
                    returns.push(e.ret);
                },
            );
            self.normalizer.observe(&self.venv.obs, &mut self.obs_norm);
            self.normalizer.scale_rewards(
                &self.venv.reward,
                &self.venv.done,
                &mut self.step_rewards,
            );
            self.bootstrap_truncations(agent);
            let r = &mut self.rollout;
            r.rewards[rows.clone()].copy_from_slice(&self.step_rewards);
            r.terminated[rows.clone()].copy_from_slice(&self.venv.terminated);
            r.truncated[rows].copy_from_slice(&self.venv.truncated);
        }
        agent
            .actor_critic()
            .values(&self.obs_norm, &mut self.rollout.last_values);
        self.rollout.finish(self.gamma, gae_lambda);
    }

    /// Time limits are not terminal (SPEC §1): `r += gamma V(final obs)` where an episode was
    /// truncated (SB3's "handle timeout by bootstrapping with value function"), the final
    /// observation normalised with the statistics that include this step.
    fn bootstrap_truncations(&mut self, agent: &mut dyn OnPolicyAgent) {
        let (n, o) = (self.venv.len(), self.venv.obs_dim);
        let v = &self.venv;
        self.boot_envs.clear();
        self.boot_envs
            .extend((0..n).filter(|&i| v.truncated[i] && !v.terminated[i]));
        let m = self.boot_envs.len();
        if m == 0 {
            return;
        }
        for (row, &i) in self.boot_envs.iter().enumerate() {
            self.boot_obs[row * o..(row + 1) * o].copy_from_slice(&v.final_obs[i * o..(i + 1) * o]);
        }
        self.normalizer
            .normalize_obs(&self.boot_obs[..m * o], &mut self.boot_norm[..m * o]);
        agent
            .actor_critic()
            .values(&self.boot_norm[..m * o], &mut self.boot_values[..m]);
        for (row, &i) in self.boot_envs.iter().enumerate() {
            self.step_rewards[i] += (self.gamma * self.boot_values[row] as f64) as f32;
        }
    }

    fn save_to(&self, store: &mut TensorStore) -> Result<()> {
        self.normalizer.save_to(store);
        self.venv.save_to(store)?;
        let shape = [self.venv.len(), self.venv.obs_dim];
        store.insert("loop.obs_norm", &shape, &self.obs_norm);
        Ok(())
    }

    fn load_from(&mut self, store: &TensorStore) -> Result<()> {
        self.normalizer.load_from(store)?;
        self.venv.load_from(store)?;
        let shape = [self.venv.len(), self.venv.obs_dim];
        store.read_into("loop.obs_norm", &shape, &mut self.obs_norm)?;
        Ok(())
    }
}

/// Trains `agent` on the environments `envs` (one per `settings.n_envs`) for at least
/// `opts.total_steps` environment steps, in whole rollouts (SB3: the last rollout may run
/// past the budget). With `resume`, continues from the checkpoint in `opts.out` and ends
/// exactly where an uninterrupted run would.
pub fn train<E: Env>(
    envs: Vec<E>,
    agent: &mut dyn OnPolicyAgent,
    settings: &RolloutSettings,
    opts: &RunOptions,
    resume: bool,
) -> Result<Metrics> {
    if envs.len() != settings.n_envs || envs.is_empty() {
        bail!(
            "{} environments for n_envs = {}",
            envs.len(),
            settings.n_envs
        );
    }
    let mut sampler = Sampler::new(envs, settings);
    let stat_columns = agent.stat_columns();
    let mut columns = vec![
        "env_steps",
        "episode",
        "episode_return",
        "episode_length",
        "balanced",
    ];
    columns.extend(&stat_columns);
    columns.push(WALL_TIME);

    let mut st = if resume {
        let path = checkpoint_path(&opts.out);
        let store = TensorStore::load(&path)
            .with_context(|| format!("resuming from {}", path.display()))?;
        agent.load_from(&store)?;
        sampler.load_from(&store)?;
        let counters: Vec<u64> = store.get("loop.counters", &[3])?;
        let wall: Vec<f64> = store.get("loop.wall_time", &[1])?;
        let metrics = Metrics::load_from(&store)?;
        LoopState {
            rng: load_rng(&store, "loop.rng")?,
            env_steps: counters[0] as usize,
            episodes: counters[1] as usize,
            updates: counters[2] as usize,
            returns: metrics.column("episode_return").unwrap_or_default(),
            metrics,
            last_stats: store.get("loop.last_stats", &[stat_columns.len()])?,
            wall_before: wall[0],
        }
    } else {
        let mut st = LoopState {
            rng: rng::seeded(opts.seed),
            env_steps: 0,
            episodes: 0,
            updates: 0,
            metrics: Metrics::new(&columns),
            last_stats: vec![f64::NAN; stat_columns.len()],
            returns: Vec::new(),
            wall_before: 0.0,
        };
        sampler.reset(&mut st.rng);
        st
    };

    let mut progress = Progress::new(opts, st.env_steps, st.wall_before);
    let mut next_checkpoint = (st.env_steps / opts.checkpoint_every + 1) * opts.checkpoint_every;
    while st.env_steps < opts.total_steps {
        sampler.collect(agent, &mut st, progress.elapsed(), settings.gae_lambda);

        let progress_remaining = 1.0 - st.env_steps as f64 / opts.total_steps as f64;
        let stats = agent.update(&sampler.rollout, &mut st.rng, progress_remaining);
        for (name, &v) in stat_columns.iter().zip(&stats) {
            if !v.is_nan() {
                check_finite(name, v, st.env_steps)?;
            }
        }
        st.last_stats = stats;
        st.updates += 1;
        progress.update(
            st.env_steps,
            &format!(
                "update {} | episodes {} | return (last 10) {:.2}",
                st.updates,
                st.episodes,
                recent_mean(&st.returns, 10)
            ),
        );
        if st.env_steps >= next_checkpoint && st.env_steps < opts.total_steps {
            save_checkpoint(opts, agent, &sampler, &st, progress.elapsed())?;
            while next_checkpoint <= st.env_steps {
                next_checkpoint += opts.checkpoint_every;
            }
        }
    }
    progress.finish();
    save_checkpoint(opts, agent, &sampler, &st, progress.elapsed())?;
    Ok(st.metrics)
}

fn save_checkpoint<E: Env>(
    opts: &RunOptions,
    agent: &dyn OnPolicyAgent,
    sampler: &Sampler<E>,
    st: &LoopState,
    wall: f64,
) -> Result<()> {
    let mut store = TensorStore::new();
    agent.save_to(&mut store);
    sampler.save_to(&mut store)?;
    store.insert(
        "loop.counters",
        &[3],
        &[st.env_steps as u64, st.episodes as u64, st.updates as u64],
    );
    store.insert("loop.last_stats", &[st.last_stats.len()], &st.last_stats);
    store.insert("loop.wall_time", &[1], &[wall]);
    save_rng(&mut store, "loop.rng", &st.rng)?;
    st.metrics.save_to(&mut store);
    store.save(checkpoint_path(&opts.out))?;
    st.metrics.write_outputs(opts)
}

/// Builds `settings.n_envs` environments of `kind` (the acrobot with the run's config, or
/// Pendulum-v1) and runs [`train`].
pub fn train_on(
    kind: EnvKind,
    config: &Config,
    agent: &mut dyn OnPolicyAgent,
    settings: &RolloutSettings,
    opts: &RunOptions,
    resume: bool,
) -> Result<Metrics> {
    let n = settings.n_envs;
    match kind {
        EnvKind::Acrobot => {
            let envs = (0..n).map(|_| AcrobotTask::new(config)).collect();
            train(envs, agent, settings, opts, resume)
        }
        EnvKind::Pendulum => {
            let envs = (0..n)
                .map(|_| Pendulum::new(PendulumConfig::default()))
                .collect();
            train(envs, agent, settings, opts, resume)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::a2c::{A2c, A2cConfig};
    use crate::algo::ppo::{Ppo, PpoConfig};
    use crate::algo::trpo::{Trpo, TrpoConfig};
    use crate::env::Transition;

    #[test]
    fn gae_matches_a_hand_computation() {
        // Two environments, three steps; env 0 truncates at t = 1 (its reward already holds
        // gamma V(final obs)), env 1 terminates at t = 0.
        let (gamma, lambda) = (0.9, 0.5);
        let rewards = [1.0, 2.0, 0.5, -1.0, 2.0, 1.0];
        let values = [0.2, 0.4, 1.0, 0.1, 0.3, 0.6];
        let terminated = [false, true, false, false, false, false];
        let truncated = [false, false, true, false, false, false];
        let last_values = [0.7, -0.3];
        let (mut adv, mut ret) = ([0.0f32; 6], [0.0f32; 6]);
        gae(
            &rewards,
            &values,
            (&terminated, &truncated),
            &last_values,
            (gamma, lambda),
            &mut adv,
            &mut ret,
        );
        let gl = gamma * lambda;
        // env 0: rows 0, 2, 4
        let a0_2 = 2.0 + 0.9 * 0.7 - 0.3;
        let a0_1 = 0.5 - 1.0; // truncated: no gamma V(s_{t+1}), no trace
        let a0_0 = (1.0 + 0.9 * 1.0 - 0.2) + gl * a0_1;
        // env 1: rows 1, 3, 5
        let a1_2 = 1.0 + 0.9 * -0.3 - 0.6;
        let a1_1 = (-1.0 + 0.9 * 0.6 - 0.1) + gl * a1_2;
        let a1_0 = 2.0 - 0.4; // terminated
        let want = [a0_0, a1_0, a0_1, a1_1, a0_2, a1_2];
        for k in 0..6 {
            assert!(
                (adv[k] as f64 - want[k]).abs() < 1e-6,
                "row {k}: {} vs {}",
                adv[k],
                want[k]
            );
            assert!((ret[k] - adv[k] - values[k]).abs() < 1e-6);
        }
    }

    /// One observation (the step count), reward k + 1 at the k-th step overall, episodes of
    /// scripted lengths ending by truncation or termination in turn.
    #[derive(Clone)]
    struct Scripted {
        total: usize,
        in_episode: usize,
        episode: usize,
    }

    impl Scripted {
        const EPISODES: [(usize, bool); 3] = [(3, false), (2, true), (10, false)];
    }

    impl Env for Scripted {
        fn obs_dim(&self) -> usize {
            1
        }
        fn act_dim(&self) -> usize {
            1
        }
        fn action_limit(&self) -> f64 {
            1.0
        }
        fn reset(&mut self, _rng: &mut Rng, obs: &mut [f32]) {
            self.in_episode = 0;
            obs[0] = self.total as f32;
        }
        fn step(&mut self, _action: &[f32], obs: &mut [f32]) -> Transition {
            self.total += 1;
            self.in_episode += 1;
            obs[0] = self.total as f32;
            let (len, terminal) = Self::EPISODES[self.episode % 3];
            let end = self.in_episode == len;
            if end {
                self.episode += 1;
            }
            Transition {
                reward: self.total as f64,
                terminated: end && terminal,
                truncated: end && !terminal,
            }
        }
        fn save_state(&self) -> Option<Vec<f64>> {
            Some(vec![
                self.total as f64,
                self.in_episode as f64,
                self.episode as f64,
            ])
        }
        fn load_state(&mut self, s: &[f64]) -> bool {
            (self.total, self.in_episode, self.episode) =
                (s[0] as usize, s[1] as usize, s[2] as usize);
            true
        }
    }

    /// An agent whose value is the constant `c` and that keeps every rollout it is given.
    struct Recorder {
        ac: ActorCritic,
        seen: Vec<RolloutBuffer>,
    }

    impl OnPolicyAgent for Recorder {
        fn name(&self) -> &'static str {
            "recorder"
        }
        fn stat_columns(&self) -> Vec<&'static str> {
            vec![]
        }
        fn actor_critic(&mut self) -> &mut ActorCritic {
            &mut self.ac
        }
        fn update(&mut self, r: &RolloutBuffer, _: &mut Rng, _: f64) -> Vec<f64> {
            self.seen.push(r.clone());
            vec![]
        }
        fn save_to(&self, store: &mut TensorStore) {
            self.ac.save_to(store, "recorder");
        }
        fn load_from(&mut self, store: &TensorStore) -> Result<(), StoreError> {
            self.ac.load_from(store, "recorder")
        }
    }

    fn options(dir: &std::path::Path, total_steps: usize) -> RunOptions {
        RunOptions {
            out: dir.to_path_buf(),
            seed: 3,
            total_steps,
            checkpoint_every: 1 << 40,
            jsonl: false,
            progress_json: false,
            progress_bar: false,
            tensorboard: false,
        }
    }

    #[test]
    fn the_loop_bootstraps_truncations_and_not_terminations() {
        let (gamma, lambda, c) = (0.5, 0.8, 2.0f32);
        let net = NetSettings {
            hidden: vec![3],
            ortho_init: false,
            log_std_init: 0.0,
        };
        let mut ac = ActorCritic::new(1, 1, &net, 1, &mut rng::seeded(0));
        ac.vf.params_mut().fill(0.0);
        let bias = ac.vf.bias_range(ac.vf.n_layers() - 1);
        ac.vf.params_mut()[bias].fill(c);
        let mut agent = Recorder { ac, seen: vec![] };
        let settings = RolloutSettings {
            n_envs: 1,
            n_steps: 6,
            gamma,
            gae_lambda: lambda,
            normalize: false,
        };
        let dir = tempfile::tempdir().expect("tempdir");
        let env = Scripted {
            total: 0,
            in_episode: 0,
            episode: 0,
        };
        let metrics = train(
            vec![env],
            &mut agent,
            &settings,
            &options(dir.path(), 6),
            false,
        )
        .expect("trains");
        let r = &agent.seen[0];
        // Steps 1..6 earn 1..6; episode 1 truncates after step 3, episode 2 terminates after
        // step 5. By hand, with V = 2 everywhere:
        let want_rewards = [1.0, 2.0, 3.0 + 0.5 * 2.0, 4.0, 5.0, 6.0];
        assert_eq!(r.rewards, want_rewards);
        assert_eq!(r.truncated, [false, false, true, false, false, false]);
        assert_eq!(r.terminated, [false, false, false, false, true, false]);
        let a5 = 6.0 + 0.5 * 2.0 - 2.0; // bootstrapped from last_values
        let a4 = 5.0 - 2.0; // termination: no value after it
        let a3 = (4.0 + 0.5 * 2.0 - 2.0) + 0.4 * a4;
        let a2 = 4.0 - 2.0; // truncation: gamma V(final) is in the reward, the trace stops
        let a1 = (2.0 + 0.5 * 2.0 - 2.0) + 0.4 * a2;
        let a0 = (1.0 + 0.5 * 2.0 - 2.0) + 0.4 * a1;
        let want = [a0, a1, a2, a3, a4, a5];
        for k in 0..6 {
            assert!((r.advantages[k] as f64 - want[k]).abs() < 1e-5, "row {k}");
            assert!((r.returns[k] - r.advantages[k] - c).abs() < 1e-5);
        }
        // The metrics log raw episode returns: 1 + 2 + 3 and 4 + 5.
        assert_eq!(metrics.column("episode_return"), Some(vec![6.0, 9.0]));
        assert_eq!(metrics.column("episode_length"), Some(vec![3.0, 2.0]));
    }

    #[test]
    fn running_mean_std_matches_a_two_pass_computation() {
        let mut rng = rng::seeded(5);
        let dim = 3;
        let mut rms = RunningMeanStd::new(dim);
        let mut all = Vec::new();
        for size in [1, 7, 16, 2, 30] {
            let batch: Vec<f64> = (0..size * dim)
                .map(|k| {
                    let x: f64 = StandardNormal.sample(&mut rng);
                    3.0 * x + (k % dim) as f64 * 10.0 - 4.0
                })
                .collect();
            rms.update(&batch);
            all.extend(batch);
        }
        let n = (all.len() / dim) as f64;
        for j in 0..dim {
            let col: Vec<f64> = all.iter().skip(j).step_by(dim).copied().collect();
            let mean = col.iter().sum::<f64>() / n;
            let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
            // The prior is a pseudo-sample of weight 1e-4 with mean 0 and variance 1.
            let c = 1e-4;
            let want_mean = n * mean / (n + c);
            let want_var = (c + n * var + mean * mean * c * n / (n + c)) / (n + c);
            assert!((rms.mean[j] - want_mean).abs() < 1e-12 * (1.0 + want_mean.abs()));
            assert!(
                (rms.var[j] - want_var).abs() < 1e-10 * want_var,
                "{} vs {want_var}",
                rms.var[j]
            );
            assert!((rms.var[j] - var).abs() < 1e-4 * var);
        }
        assert!((rms.count - (n + 1e-4)).abs() < 1e-9);
    }

    #[test]
    fn rewards_are_scaled_by_the_running_return_std_and_clipped() {
        let mut norm = Normalizer::new(true, 0.5, 1, 2);
        let mut out = [0.0f32; 2];
        norm.scale_rewards(&[1.0, 3.0], &[false, true], &mut out);
        // returns = [1, 3], var of {1, 3} merged into the prior (mean 0, var 1, count 1e-4)
        let mut rms = RunningMeanStd::new(1);
        rms.update(&[1.0, 3.0]);
        let s = (rms.var[0] + NORMALIZE_EPS).sqrt();
        assert!((out[0] as f64 - 1.0 / s).abs() < 1e-6 && (out[1] as f64 - 3.0 / s).abs() < 1e-6);
        assert_eq!(
            norm.returns,
            [1.0, 0.0],
            "an ended episode restarts its return"
        );
        // Many small returns, then a reward far beyond their spread: clipped at 10.
        for _ in 0..1000 {
            norm.scale_rewards(&[0.01, 0.01], &[true, true], &mut out);
        }
        norm.scale_rewards(&[1e3, 0.0], &[false, false], &mut out);
        assert_eq!(out[0], NORMALIZE_CLIP as f32);
        assert_eq!(norm.returns, [1e3, 0.0]);
        let mut obs = [0.0f32; 2];
        norm.observe(&[1e9, -1e9], &mut obs);
        assert!(obs.iter().all(|o| o.abs() <= NORMALIZE_CLIP as f32));
    }

    #[test]
    fn orthogonal_init_has_orthonormal_rows_or_columns() {
        let mut rng = rng::seeded(1);
        for (rows, cols) in [(3, 5), (5, 3), (4, 4)] {
            let q = orthogonal(rows, cols, &mut rng);
            let m = DMatrix::from_row_slice(rows, cols, &q);
            let gram = if rows <= cols {
                &m * m.transpose()
            } else {
                m.transpose() * &m
            };
            let eye = DMatrix::<f64>::identity(gram.nrows(), gram.ncols());
            assert!((gram - eye).abs().max() < 1e-12);
        }
    }

    // ---- determinism and resume, all three algorithms on tiny budgets ----

    fn tiny_ppo() -> PpoConfig {
        PpoConfig {
            n_envs: 2,
            n_steps: 64,
            n_minibatches: 4,
            n_epochs: 2,
            normalize: true,
            ..PpoConfig::pendulum()
        }
    }
    fn tiny_a2c() -> A2cConfig {
        A2cConfig {
            n_envs: 3,
            n_steps: 5,
            ..A2cConfig::table1()
        }
    }
    fn tiny_trpo() -> TrpoConfig {
        TrpoConfig {
            n_envs: 2,
            n_steps: 64,
            vf_iters: 2,
            vf_batch_size: 32,
            normalize: true,
            ..TrpoConfig::table1()
        }
    }

    fn pendulums(n: usize) -> Vec<Pendulum> {
        (0..n)
            .map(|_| Pendulum::new(PendulumConfig::default()))
            .collect()
    }

    /// Trains algorithm `algo` (0 PPO, 1 A2C, 2 TRPO) for `total` steps (resuming if asked);
    /// returns the metrics and the final checkpoint.
    fn run(
        algo: usize,
        dir: &std::path::Path,
        total: usize,
        resume: bool,
    ) -> (Metrics, TensorStore) {
        let opts = options(dir, total);
        let mut init = rng::stream(opts.seed, "network-initialisation");
        let metrics = match algo {
            0 => {
                let c = tiny_ppo();
                let mut a = Ppo::new(3, 1, &c, &mut init);
                train(pendulums(c.n_envs), &mut a, &c.rollout(), &opts, resume)
            }
            1 => {
                let c = tiny_a2c();
                let mut a = A2c::new(3, 1, &c, &mut init);
                train(pendulums(c.n_envs), &mut a, &c.rollout(), &opts, resume)
            }
            _ => {
                let c = tiny_trpo();
                let mut a = Trpo::new(3, 1, &c, &mut init);
                train(pendulums(c.n_envs), &mut a, &c.rollout(), &opts, resume)
            }
        }
        .expect("trains");
        let store = TensorStore::load(checkpoint_path(dir)).expect("checkpoint");
        (metrics, store)
    }

    fn without_wall_time(m: &Metrics) -> Vec<Vec<f64>> {
        let w = m
            .columns
            .iter()
            .position(|c| c == WALL_TIME)
            .expect("wall time column");
        m.rows
            .iter()
            .map(|r| {
                r.iter()
                    .enumerate()
                    .filter(|(i, _)| *i != w)
                    .map(|(_, &v)| v)
                    .collect()
            })
            .collect()
    }

    fn same_rows(a: &Metrics, b: &Metrics) {
        assert_eq!(a.columns, b.columns);
        let (ra, rb) = (without_wall_time(a), without_wall_time(b));
        assert_eq!(ra.len(), rb.len());
        for (x, y) in ra.iter().zip(&rb) {
            // NaN (no update yet) equals NaN here.
            assert!(
                x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()),
                "{x:?} vs {y:?}"
            );
        }
    }

    /// Every tensor under `prefix`, as f64, whatever its stored type.
    fn tensors(store: &TensorStore, prefix: &str) -> Vec<(String, Vec<f64>)> {
        store
            .names()
            .filter(|n| n.starts_with(prefix))
            .map(|name| {
                let shape = store.shape(name).expect("shape").to_vec();
                let values = if let Ok(v) = store.get::<f32>(name, &shape) {
                    v.iter().map(|&x| x as f64).collect()
                } else if let Ok(v) = store.get::<u64>(name, &shape) {
                    v.iter().map(|&x| x as f64).collect()
                } else {
                    store.get::<f64>(name, &shape).expect("f32, u64 or f64")
                };
                (name.to_string(), values)
            })
            .collect()
    }

    fn same_tensors(a: &TensorStore, b: &TensorStore, prefix: &str) {
        let (x, y) = (tensors(a, prefix), tensors(b, prefix));
        assert!(!x.is_empty(), "no tensors under {prefix}");
        assert_eq!(x, y, "tensors under {prefix}");
    }

    #[test]
    fn the_same_seed_gives_the_same_run() {
        for algo in 0..3 {
            let (d1, d2) = (
                tempfile::tempdir().expect("dir"),
                tempfile::tempdir().expect("dir"),
            );
            let (m1, s1) = run(algo, d1.path(), 900, false);
            let (m2, s2) = run(algo, d2.path(), 900, false);
            assert!(m1.rows.len() >= 2, "algo {algo}: some episodes finish");
            same_rows(&m1, &m2);
            let prefix = ["ppo.policy", "a2c.policy", "trpo.policy"][algo];
            same_tensors(&s1, &s2, prefix);
        }
    }

    #[test]
    fn a_resumed_run_ends_where_an_uninterrupted_one_does() {
        for algo in 0..3 {
            let (d1, d2) = (
                tempfile::tempdir().expect("dir"),
                tempfile::tempdir().expect("dir"),
            );
            let (whole, s_whole) = run(algo, d1.path(), 1000, false);
            // Stopped after the first rollout past 450 steps (mid-episode), then resumed.
            run(algo, d2.path(), 450, false);
            let (resumed, s_resumed) = run(algo, d2.path(), 1000, true);
            same_rows(&whole, &resumed);
            let prefix = ["ppo.", "a2c.", "trpo."][algo];
            for p in [
                prefix,
                "normalizer.",
                "envs.",
                "loop.obs_norm",
                "loop.counters",
            ] {
                same_tensors(&s_whole, &s_resumed, p);
            }
        }
    }

    #[test]
    fn the_evaluation_actor_is_the_clipped_mean_after_normalisation() {
        let dir = tempfile::tempdir().expect("dir");
        let (_, store) = run(0, dir.path(), 300, false);
        let mut actor = OnPolicyActor::from_store(&store, "ppo").expect("actor");
        let (mean, var) = actor.obs_norm.clone().expect("tiny_ppo normalises");
        let obs = [0.3f32, -0.9, 4.0, 1.0, 0.0, -7.0];
        let mut got = [0.0f32; 2];
        actor.actions(&obs, &mut got);
        let mut x = [0.0f32; 6];
        normalize_with(&mean, &var, &obs, &mut x);
        let mut ws = actor.pi.workspace(2);
        let mu = actor.pi.forward(&mut ws, &x).to_vec();
        for k in 0..2 {
            assert_eq!(got[k], mu[k].clamp(-1.0, 1.0));
        }
        let mut model = TensorStore::new();
        actor.save_model(&mut model, "policy");
        assert!(model.contains("policy.obs_mean") && model.contains("policy.obs_var"));
        assert!(model.contains("policy.0.weight") && model.contains("policy.log_std"));
    }
}
