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
//! - Time limits are not terminal (docs/model.md#episodes): at a truncation the discounted value of
//!   the final observation is added to the reward, as SB3's `collect_rollouts` does, and the
//!   λ-trace is cut there as at a true termination.
//! - Row `k = t * n_envs + i` of every rollout array is environment `i` at rollout step `t`.

pub mod actor_critic;
pub mod normalize;
pub mod rollout;
#[cfg(test)]
mod tests;
mod vecenv;

pub use actor_critic::{ActorCritic, orthogonal_init};
use normalize::normalize_with;
pub use normalize::{NORMALIZE_CLIP, NORMALIZE_EPS, Normalizer, RunningMeanStd};
pub use rollout::{RolloutBuffer, gae, normalize_advantages, reset_permutation};
use vecenv::{Episode, VecEnv};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use crate::algo::Actor;
use crate::algo::run::{
    LoopRecord, Metrics, Progress, RunOptions, WALL_TIME, check_finite, checkpoint_path,
    interrupted, recent_mean, stop_requested,
};
use crate::algo::task::{AcrobotTask, EnvKind, Task};
use crate::env::{ChainEnv, Env, Pendulum, PendulumConfig};
use crate::nn::{Mlp, MlpWorkspace, StoreError, TensorStore};
use crate::rng::{self, Rng};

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

/// The `rollout()` and `net()` views of an on-policy config section (PPO, A2C and TRPO name
/// these fields alike): `onpolicy_views!(PpoConfig);`.
macro_rules! onpolicy_views {
    ($section:ty) => {
        impl $section {
            pub fn rollout(&self) -> $crate::algo::onpolicy::RolloutSettings {
                $crate::algo::onpolicy::RolloutSettings {
                    n_envs: self.n_envs,
                    n_steps: self.n_steps,
                    gamma: self.gamma,
                    gae_lambda: self.gae_lambda,
                    normalize: self.normalize,
                }
            }

            pub fn net(&self) -> $crate::algo::onpolicy::NetSettings {
                $crate::algo::onpolicy::NetSettings {
                    hidden: self.hidden.clone(),
                    ortho_init: self.ortho_init,
                    log_std_init: self.log_std_init,
                }
            }
        }
    };
}
pub(crate) use onpolicy_views;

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

pub use crate::check::Check;

impl Check<'_> {
    /// The checks every on-policy preset needs.
    pub fn common(
        &self,
        total_steps: usize,
        r: &RolloutSettings,
        n: &NetSettings,
    ) -> Result<(), String> {
        self.at_least_one("total_steps", total_steps)?;
        self.count("n_envs", r.n_envs, 4096)?;
        self.count("n_steps", r.n_steps, 1_000_000)?;
        if r.n_envs * r.n_steps > 100_000_000 {
            return self.fail(
                "n_steps",
                r.n_steps.to_string(),
                "n_envs x n_steps <= 1e8 (the rollout buffer)",
            );
        }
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
    pub fn from_store(store: &TensorStore, prefix: &str, obs_dim: usize) -> Result<Self> {
        let pi = Mlp::from_store_with_dims(store, &format!("{prefix}.policy"), obs_dim, 1)?;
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
// The loop
// ---------------------------------------------------------------------------------------------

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

    /// Time limits are not terminal (docs/model.md#episodes): `r += gamma V(final obs)` where an
    /// episode was truncated (SB3's "handle timeout by bootstrapping with value function"), the
    /// final observation normalised with the statistics that include this step.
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
        let r = LoopRecord::load(&store, 3, &columns)?;
        LoopState {
            rng: r.rng,
            env_steps: r.counters[0],
            episodes: r.counters[1],
            updates: r.counters[2],
            returns: r.metrics.column("episode_return").unwrap_or_default(),
            metrics: r.metrics,
            last_stats: store.get("loop.last_stats", &[stat_columns.len()])?,
            wall_before: r.wall_before,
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
        if st.env_steps < opts.total_steps && stop_requested().is_some() {
            // Ctrl-C or SIGTERM: the rollout is learnt from, keep it and stop.
            save_checkpoint(opts, agent, &sampler, &st, progress.elapsed())?;
            progress.finish();
            interrupted(opts, st.env_steps)?;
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
    store.insert("loop.last_stats", &[st.last_stats.len()], &st.last_stats);
    let counters = [st.env_steps, st.episodes, st.updates];
    LoopRecord::save(&mut store, &counters, wall, &st.rng, &st.metrics)?;
    store.save(checkpoint_path(&opts.out))?;
    st.metrics.write_outputs(opts)
}

/// Builds `settings.n_envs` environments of `kind` (the acrobot with the run's config, or
/// Pendulum-v1) and runs [`train`].
pub fn train_on(
    task: &Task,
    agent: &mut dyn OnPolicyAgent,
    settings: &RolloutSettings,
    opts: &RunOptions,
    resume: bool,
) -> Result<Metrics> {
    let n = settings.n_envs;
    if let Some(sys) = &task.system {
        let envs = (0..n).map(|_| ChainEnv::new(sys.clone())).collect();
        return train(envs, agent, settings, opts, resume);
    }
    match task.kind {
        EnvKind::Acrobot => {
            let envs = (0..n).map(|_| AcrobotTask::new(task)).collect();
            train(envs, agent, settings, opts, resume)
        }
        EnvKind::Pendulum => {
            let envs = (0..n)
                .map(|_| Pendulum::new(PendulumConfig::default()))
                .collect();
            train(envs, agent, settings, opts, resume)
        }
        EnvKind::Chain => bail!("a chain task without its system"),
    }
}
