//! Twin Delayed DDPG, TD3 (Fujimoto, van Hoof & Meger 2018, "Addressing Function
//! Approximation Error in Actor-Critic Methods"), as Stable-Baselines implements it:
//! Algo layer: imports `algo::offpolicy`, the `Actor` trait and the layers below `algo`; no other
//! algorithm.
//!
//! - a deterministic actor `π(s) = tanh(mlp(s))` in the [-1, 1]-scaled action space, explored
//!   with Gaussian action noise `clip(π(s) + N(0, σ), -1, 1)`;
//! - twin critics Q1, Q2 with target networks Q̄1, Q̄2 and a target actor π̄ (Polyak, τ);
//! - clipped double-Q learning with target policy smoothing:
//!   `y = r + γ (1 - d) min(Q̄1, Q̄2)(s', clip(π̄(s') + clip(ε, -c, c), -1, 1))`, `ε ~ N(0, σ̃)`;
//! - delayed policy updates: the actor (loss `-Q1(s, π(s))`) and all three targets move once
//!   every `policy_delay` critic updates.
//!
//! [`Td3Learner`] holds the networks and makes the updates; it runs in the shared off-policy
//! loop (`offpolicy.rs`) through [`OffPolicyAgent`]. [`Td3Actor`] is the trained policy.

use serde::{Deserialize, Serialize};

use super::offpolicy::actor::TanhActor;
use super::offpolicy::buffer::{Batch, BatchView};
use super::offpolicy::fill_q_input;
use super::offpolicy::{OffPolicyAgent, Schedule};
use crate::check::{Check, MAX_BATCH, MAX_BUFFER};
use crate::nn::Net;
use crate::nn::{GradMode, Mlp, MlpWorkspace, StoreError, TensorStore, mse};
use crate::rng::Rng;
use crate::rng::fill_normal;

/// TD3's hyperparameters. Defaults are Table I's TD3 row: Stable-Baselines 2's TD3 with the
/// authors' zoo entry (docs/algorithms.md#td3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Td3Config {
    /// Environment steps of the whole run.
    pub total_steps: usize,
    /// Hidden layer widths of the actor and of each critic (ReLU).
    pub hidden: Vec<usize>,
    /// Adam learning rate of the actor and the critics.
    pub lr: f64,
    /// Discount.
    pub gamma: f64,
    /// Polyak step of the target networks: `target <- (1 - tau) target + tau online`.
    pub tau: f64,
    /// Minibatch size of each gradient step.
    pub batch_size: usize,
    /// Replay buffer capacity.
    pub buffer_size: usize,
    /// Environment steps with uniform random actions before the actor acts and learning
    /// starts (SB's learning_starts).
    pub learning_starts: usize,
    /// Environment steps between updates.
    pub train_freq: usize,
    /// Critic updates (gradient steps) per update.
    pub gradient_steps: usize,
    /// Std of the Gaussian exploration noise added to π(s), in the [-1, 1]-scaled action space
    /// (SB's NormalActionNoise sigma; the TD3 paper's σ).
    pub action_noise: f64,
    /// The actor and the targets are updated once every `policy_delay` critic updates (the
    /// TD3 paper's d).
    pub policy_delay: usize,
    /// Std of the target policy smoothing noise (the TD3 paper's σ̃).
    pub target_policy_noise: f64,
    /// The smoothing noise is clipped to `[-target_noise_clip, target_noise_clip]` (the TD3
    /// paper's c).
    pub target_noise_clip: f64,
}

impl Default for Td3Config {
    fn default() -> Self {
        Self::table1()
    }
}

impl Td3Config {
    /// Table I's TD3: SB2's TD3 defaults + the authors' zoo entry (`learning_starts 1000`,
    /// normal action noise σ = 0.1), docs/algorithms.md#td3.
    pub fn table1() -> Self {
        Self {
            total_steps: 2_000_000,
            hidden: vec![64, 64],
            lr: 3e-4,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 128,
            buffer_size: 50_000,
            learning_starts: 1000,
            train_freq: 100,
            gradient_steps: 100,
            action_noise: 0.1,
            policy_delay: 2,
            target_policy_noise: 0.2,
            target_noise_clip: 0.5,
        }
    }

    /// rl-baselines3-zoo's Pendulum-v1 TD3 (hyperparams/td3.yml): n_timesteps 20000,
    /// gamma 0.98, buffer_size 200000, learning_starts 10000, normal noise 0.1, lr 1e-3,
    /// net_arch [400, 300], `train_freq: [1, "episode"]` with `gradient_steps: -1` (one
    /// gradient step per environment step, after each episode: Pendulum's episodes are 200
    /// steps, so every 200 steps, 200 steps). The other keys are SB3's TD3 defaults of the
    /// versions that entry was written for (< 2.3): batch 100, tau 0.005, policy_delay 2,
    /// target noise 0.2 clipped at 0.5.
    pub fn pendulum() -> Self {
        Self {
            total_steps: 20_000,
            hidden: vec![400, 300],
            lr: 1e-3,
            gamma: 0.98,
            tau: 0.005,
            batch_size: 100,
            buffer_size: 200_000,
            learning_starts: 10_000,
            train_freq: 200,
            gradient_steps: 200,
            action_noise: 0.1,
            policy_delay: 2,
            target_policy_noise: 0.2,
            target_noise_clip: 0.5,
        }
    }

    /// The shared loop's schedule: one minibatch per gradient step.
    pub fn schedule(&self) -> Schedule {
        Schedule {
            learning_starts: self.learning_starts,
            train_freq: self.train_freq,
            gradient_steps: self.gradient_steps,
            replay_batch: self.batch_size,
            buffer_size: self.buffer_size,
        }
    }

    /// Range checks; `section` is the config section name used in messages.
    pub fn validate(&self, section: &str) -> Result<(), String> {
        let c = Check(section);
        c.widths("hidden", &self.hidden)?;
        c.positive("lr", self.lr)?;
        c.polyak("tau", self.tau)?;
        c.unit("gamma", self.gamma, false)?;
        c.non_negative("action_noise", self.action_noise)?;
        c.non_negative("target_policy_noise", self.target_policy_noise)?;
        c.non_negative("target_noise_clip", self.target_noise_clip)?;
        c.count("batch_size", self.batch_size, MAX_BATCH)?;
        c.count("buffer_size", self.buffer_size, MAX_BUFFER)?;
        c.at_least_one("train_freq", self.train_freq)?;
        c.at_least_one("gradient_steps", self.gradient_steps)?;
        c.at_least_one("policy_delay", self.policy_delay)?;
        Ok(())
    }
}

/// Sums of the update statistics since the last [`Td3Learner::take_stats`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Td3Stats {
    q_loss: f64,
    actor_loss: f64,
    critic_updates: usize,
    actor_updates: usize,
}

/// The learning side of TD3: actor, twin critics, their targets, and the update.
#[derive(Clone, Debug)]
pub struct Td3Learner {
    cfg: Td3Config,
    obs_dim: usize,
    act_dim: usize,
    /// π: observation -> pre-tanh action.
    actor: Net,
    actor_target: Mlp,
    actor_target_ws: MlpWorkspace,
    q1: Net,
    q2: Net,
    q1_target: Mlp,
    q2_target: Mlp,
    /// One workspace for Q̄1 and Q̄2 (same architecture, evaluated one after the other).
    q_target_ws: MlpWorkspace,
    /// Critic updates so far (SB3's `_n_updates`): the delay counts across updates and is
    /// saved, so a resumed run delays exactly as an uninterrupted one.
    n_updates: u64,
    scratch: Scratch,
    stats: Td3Stats,
}

/// Preallocated per-update buffers: the hot path does not allocate.
#[derive(Clone, Debug)]
struct Scratch {
    /// The critics' regression target y for each row.
    q_hat: Vec<f32>,
    /// `[obs, action]` rows for the critics.
    q_in: Vec<f32>,
    /// Target smoothing noise `ε ~ N(0, σ̃)` (unclipped), or exploration noise.
    noise: Vec<f32>,
    /// `a' = clip(π̄(s') + clip(ε, -c, c), -1, 1)`, then `π(s)` for the actor step.
    actions: Vec<f32>,
    q_min: Vec<f32>,
    grad_out: Vec<f32>,
    grad_q_in: Vec<f32>,
    grad_actor: Vec<f32>,
}

impl Td3Learner {
    pub fn new(obs_dim: usize, act_dim: usize, cfg: &Td3Config, rng: &mut Rng) -> Self {
        let max_batch = cfg.batch_size;
        let sizes = |input: usize, output: usize| {
            let mut s = vec![input];
            s.extend(&cfg.hidden);
            s.push(output);
            s
        };
        let actor = Net::new(&sizes(obs_dim, act_dim), cfg.lr, max_batch, rng);
        let q1 = Net::new(&sizes(obs_dim + act_dim, 1), cfg.lr, max_batch, rng);
        let q2 = Net::new(&sizes(obs_dim + act_dim, 1), cfg.lr, max_batch, rng);
        // TD3 paper, Algorithm 1: the targets start as copies of the online networks.
        let actor_target = actor.mlp.clone();
        let (q1_target, q2_target) = (q1.mlp.clone(), q2.mlp.clone());
        let q_in = obs_dim + act_dim;
        Self {
            obs_dim,
            act_dim,
            actor_target_ws: actor_target.workspace(max_batch),
            q_target_ws: q1_target.workspace(max_batch),
            actor,
            actor_target,
            q1,
            q2,
            q1_target,
            q2_target,
            n_updates: 0,
            scratch: Scratch {
                q_hat: vec![0.0; max_batch],
                q_in: vec![0.0; max_batch * q_in],
                noise: vec![0.0; max_batch * act_dim],
                actions: vec![0.0; max_batch * act_dim],
                q_min: vec![0.0; max_batch],
                grad_out: vec![0.0; max_batch],
                grad_q_in: vec![0.0; max_batch * q_in],
                grad_actor: vec![0.0; max_batch * act_dim],
            },
            stats: Td3Stats::default(),
            cfg: cfg.clone(),
        }
    }

    pub fn config(&self) -> &Td3Config {
        &self.cfg
    }

    /// Critic updates made so far.
    pub fn n_updates(&self) -> u64 {
        self.n_updates
    }

    /// The actor network (input: observation; output: pre-tanh action).
    pub fn actor_mlp(&self) -> &Mlp {
        &self.actor.mlp
    }

    /// The critics, online and target: `[q1, q2, q1_target, q2_target]`.
    pub fn critic_mlps(&self) -> [&Mlp; 4] {
        [&self.q1.mlp, &self.q2.mlp, &self.q1_target, &self.q2_target]
    }

    /// The target actor π̄.
    pub fn actor_target_mlp(&self) -> &Mlp {
        &self.actor_target
    }

    /// One action in [-1, 1] for one observation: `π(s)`, plus exploration noise unless
    /// deterministic: `clip(π(s) + N(0, σ), -1, 1)` (TD3 paper, Algorithm 1; SB's
    /// NormalActionNoise added to the scaled action, then clipped).
    pub fn act(&mut self, obs: &[f32], rng: &mut Rng, deterministic: bool, action: &mut [f32]) {
        let d = self.act_dim;
        let out = self.actor.mlp.forward(&mut self.actor.ws, obs);
        for (a, &z) in action.iter_mut().zip(&out[..d]) {
            *a = z.tanh();
        }
        if !deterministic {
            let noise = &mut self.scratch.noise[..d];
            fill_normal(rng, noise);
            let sigma = self.cfg.action_noise as f32;
            for (a, &e) in action.iter_mut().zip(noise.iter()) {
                *a = (*a + sigma * e).clamp(-1.0, 1.0);
            }
        }
    }

    /// One TD3 iteration on a minibatch: the critics regress y, then, every `policy_delay`-th
    /// iteration, the actor's step and the Polyak update of all targets.
    pub fn update(&mut self, batch: &Batch, rng: &mut Rng) {
        let b = batch.view();
        let n = b.len;
        let noise = &mut self.scratch.noise[..n * self.act_dim];
        fill_normal(rng, noise);
        let sigma = self.cfg.target_policy_noise as f32;
        for e in noise.iter_mut() {
            *e *= sigma;
        }
        self.compute_targets(b);
        self.critic_step(b);
        self.n_updates += 1;
        // TD3 paper §5.2 (delayed policy updates); SB3: `_n_updates % policy_delay == 0`.
        if self.n_updates.is_multiple_of(self.cfg.policy_delay as u64) {
            self.actor_step(b);
            let c = (1.0 - self.cfg.tau) as f32;
            self.q1_target.polyak_update(&self.q1.mlp, c);
            self.q2_target.polyak_update(&self.q2.mlp, c);
            self.actor_target.polyak_update(&self.actor.mlp, c);
        }
    }

    /// The critics' target y for the rows of `b`, given the unclipped smoothing noise
    /// `ε` (`n x act_dim`). Exposed for tests; [`Td3Learner::update`] draws ε ~ N(0, σ̃).
    pub fn value_target(&mut self, b: BatchView<'_>, smoothing_noise: &[f32]) -> &[f32] {
        let m = b.len * self.act_dim;
        self.scratch.noise[..m].copy_from_slice(&smoothing_noise[..m]);
        self.compute_targets(b);
        &self.scratch.q_hat[..b.len]
    }

    /// `y = r + γ (1 - d) min(Q̄1, Q̄2)(s', a')`, `a' = clip(π̄(s') + clip(ε, -c, c), -1, 1)`,
    /// with ε in `scratch.noise` (TD3 paper eq. 10 and §5.3, target policy smoothing).
    fn compute_targets(&mut self, b: BatchView<'_>) {
        let n = b.len;
        let (o, d) = (self.obs_dim, self.act_dim);
        let gamma = self.cfg.gamma as f32;
        let c = self.cfg.target_noise_clip as f32;
        let s = &mut self.scratch;
        let next = self
            .actor_target
            .forward(&mut self.actor_target_ws, b.next_obs);
        for k in 0..n * d {
            let eps = s.noise[k].clamp(-c, c);
            s.actions[k] = (next[k].tanh() + eps).clamp(-1.0, 1.0);
        }
        fill_q_input(&mut s.q_in, b.next_obs, &s.actions[..n * d], o, d);
        let q_in = &s.q_in[..n * (o + d)];
        let t1 = self.q1_target.forward(&mut self.q_target_ws, q_in);
        s.q_min[..n].copy_from_slice(&t1[..n]);
        let t2 = self.q2_target.forward(&mut self.q_target_ws, q_in);
        for k in 0..n {
            // Clipped double Q-learning (TD3 paper eq. 10); time limits bootstrap
            // (docs/model.md#episodes).
            let next_q = s.q_min[k].min(t2[k]);
            s.q_hat[k] = b.rewards[k] + gamma * b.not_done[k] * next_q;
        }
    }

    /// Q1 and Q2 regress y on the stored (s, a): SB's `sum(F.mse_loss(q_i, y))`.
    fn critic_step(&mut self, b: BatchView<'_>) {
        let n = b.len;
        let (o, d) = (self.obs_dim, self.act_dim);
        let s = &mut self.scratch;
        fill_q_input(&mut s.q_in, b.obs, b.actions, o, d);
        let q_in = &s.q_in[..n * (o + d)];
        let mut loss = 0.0;
        for q in [&mut self.q1, &mut self.q2] {
            let pred = q.mlp.forward(&mut q.ws, q_in);
            loss += mse(pred, &s.q_hat[..n], Some(&mut s.grad_out[..n])) as f64;
            q.mlp
                .backward(&mut q.ws, &s.grad_out[..n], GradMode::Overwrite, None);
            q.step();
        }
        self.stats.q_loss += loss;
        self.stats.critic_updates += 1;
    }

    /// The actor minimises `-E[Q1(s, π(s))]` (TD3 paper, Algorithm 1: the deterministic
    /// policy gradient through Q1 only), Q1 held fixed.
    fn actor_step(&mut self, b: BatchView<'_>) {
        let n = b.len;
        let (o, d) = (self.obs_dim, self.act_dim);
        let width = o + d;
        let s = &mut self.scratch;
        let out = self.actor.mlp.forward(&mut self.actor.ws, b.obs);
        for (a, &z) in s.actions[..n * d].iter_mut().zip(&out[..n * d]) {
            *a = z.tanh();
        }
        fill_q_input(&mut s.q_in, b.obs, &s.actions[..n * d], o, d);
        let q = self.q1.mlp.forward(&mut self.q1.ws, &s.q_in[..n * width]);
        let mean_q = q[..n].iter().map(|&v| v as f64).sum::<f64>() / n as f64;
        s.grad_out[..n].fill(-1.0 / n as f32);
        self.q1.mlp.backward_input(
            &mut self.q1.ws,
            &s.grad_out[..n],
            &mut s.grad_q_in[..n * width],
        );
        // dL/dz = dL/da (1 - tanh(z)^2), a = tanh(z).
        for k in 0..n {
            for j in 0..d {
                let a = s.actions[k * d + j];
                s.grad_actor[k * d + j] = s.grad_q_in[k * width + o + j] * (1.0 - a * a);
            }
        }
        self.actor.mlp.backward(
            &mut self.actor.ws,
            &s.grad_actor[..n * d],
            GradMode::Overwrite,
            None,
        );
        self.actor.step();
        self.stats.actor_loss += -mean_q;
        self.stats.actor_updates += 1;
    }

    /// Means since the last call, then resets them: `[q_loss, actor_loss, updates]`, NaN for
    /// a loss with no update behind it.
    pub fn take_stats(&mut self) -> [f64; 3] {
        let s = std::mem::take(&mut self.stats);
        let mean = |sum: f64, count: usize| {
            if count == 0 {
                f64::NAN
            } else {
                sum / count as f64
            }
        };
        [
            mean(s.q_loss, s.critic_updates),
            mean(s.actor_loss, s.actor_updates),
            s.critic_updates as f64,
        ]
    }

    /// Saves the networks, targets, optimisers and the update counter under `prefix`.
    pub fn save_to(&self, store: &mut TensorStore, prefix: &str) {
        self.actor.save(store, &format!("{prefix}.actor"));
        self.actor_target
            .save_to(store, &format!("{prefix}.actor_target"));
        self.q1.save(store, &format!("{prefix}.q1"));
        self.q2.save(store, &format!("{prefix}.q2"));
        self.q1_target
            .save_to(store, &format!("{prefix}.q1_target"));
        self.q2_target
            .save_to(store, &format!("{prefix}.q2_target"));
        store.insert(&format!("{prefix}.n_updates"), &[1], &[self.n_updates]);
    }

    /// Restores what [`Td3Learner::save_to`] saved (same architecture).
    pub fn load_from(&mut self, store: &TensorStore, prefix: &str) -> Result<(), StoreError> {
        self.actor.load(store, &format!("{prefix}.actor"))?;
        self.actor_target
            .load_from(store, &format!("{prefix}.actor_target"))?;
        self.q1.load(store, &format!("{prefix}.q1"))?;
        self.q2.load(store, &format!("{prefix}.q2"))?;
        self.q1_target
            .load_from(store, &format!("{prefix}.q1_target"))?;
        self.q2_target
            .load_from(store, &format!("{prefix}.q2_target"))?;
        let mut n = [0u64];
        store.read_into(&format!("{prefix}.n_updates"), &[1], &mut n)?;
        self.n_updates = n[0];
        Ok(())
    }

    /// A copy of the actor for deterministic evaluation.
    pub fn deterministic_actor(&self) -> Td3Actor {
        TanhActor::of_output(self.actor.mlp.clone(), self.act_dim)
    }
}

impl OffPolicyAgent for Td3Learner {
    fn stat_columns(&self) -> Vec<&'static str> {
        vec!["q_loss", "actor_loss", "updates"]
    }
    fn explore(&mut self, obs: &[f32], rng: &mut Rng, action: &mut [f32]) {
        self.act(obs, rng, false, action);
    }
    fn update(&mut self, batch: &Batch, rng: &mut Rng) {
        Td3Learner::update(self, batch, rng);
    }
    fn take_stats(&mut self) -> Vec<f64> {
        Td3Learner::take_stats(self).to_vec()
    }
    fn save_to(&self, store: &mut TensorStore) {
        Td3Learner::save_to(self, store, "td3");
    }
    fn load_from(&mut self, store: &TensorStore) -> Result<(), StoreError> {
        Td3Learner::load_from(self, store, "td3")
    }
}

/// `a = tanh(mlp(s))`: the trained TD3 actor, no exploration noise, batched.
pub type Td3Actor = TanhActor;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng;

    fn tiny_config() -> Td3Config {
        Td3Config {
            hidden: vec![8, 8],
            batch_size: 16,
            policy_delay: 3,
            ..Td3Config::table1()
        }
    }

    /// A batch of `n` random transitions.
    fn random_batch(o: usize, d: usize, n: usize, rng: &mut Rng) -> Batch {
        use rand::Rng as _;
        let mut b = Batch::new(o, d, n);
        b.len = n;
        for x in b.obs.iter_mut().chain(&mut b.next_obs) {
            *x = rng.random_range(-1.0..1.0);
        }
        for x in b.actions.iter_mut() {
            *x = rng.random_range(-1.0..1.0);
        }
        for k in 0..n {
            b.rewards[k] = rng.random_range(-1.0..1.0);
            b.not_done[k] = if k % 4 == 0 { 0.0 } else { 1.0 };
        }
        b
    }

    /// Sets layer `l` of `mlp` to weights `w` (row-major `[out, in]`) and bias `b`.
    fn set_layer(mlp: &mut Mlp, l: usize, w: &[f32], b: &[f32]) {
        let (wr, br) = (mlp.weight_range(l), mlp.bias_range(l));
        mlp.params_mut()[wr].copy_from_slice(w);
        mlp.params_mut()[br].copy_from_slice(b);
    }

    #[test]
    fn value_target_matches_a_hand_computation() {
        let cfg = Td3Config {
            hidden: vec![1],
            gamma: 0.9,
            batch_size: 4,
            target_noise_clip: 0.5,
            ..Td3Config::table1()
        };
        let mut learner = Td3Learner::new(1, 1, &cfg, &mut rng::seeded(0));
        // π̄(s') = tanh(relu(s')), Q̄1(s', a') = relu(s' + a'), Q̄2(s', a') = 2 relu(a' + 1) - 1.
        set_layer(&mut learner.actor_target, 0, &[1.0], &[0.0]);
        set_layer(&mut learner.actor_target, 1, &[1.0], &[0.0]);
        set_layer(&mut learner.q1_target, 0, &[1.0, 1.0], &[0.0]);
        set_layer(&mut learner.q1_target, 1, &[1.0], &[0.0]);
        set_layer(&mut learner.q2_target, 0, &[0.0, 1.0], &[1.0]);
        set_layer(&mut learner.q2_target, 1, &[2.0], &[-1.0]);
        // The online networks must not enter the target: scramble them.
        for p in learner.actor.mlp.params_mut() {
            *p = 7.0;
        }
        let mut b = Batch::new(1, 1, 4);
        b.len = 4;
        b.next_obs.copy_from_slice(&[0.5, 3.0, 3.0, 0.5]);
        b.rewards.copy_from_slice(&[1.0, 0.0, 0.25, -0.5]);
        b.not_done.copy_from_slice(&[1.0, 1.0, 1.0, 0.0]);
        let noise = [0.9, 0.3, -0.2, 0.0];
        let y = learner.value_target(b.view(), &noise).to_vec();

        let q1 = |s: f64, a: f64| (s + a).max(0.0);
        let q2 = |s: f64, a: f64| {
            let _ = s;
            2.0 * (a + 1.0).max(0.0) - 1.0
        };
        // Row 0: noise 0.9 clipped to 0.5; a' = tanh(0.5) + 0.5 < 1; Q̄1 is the smaller.
        let a0 = 0.5f64.tanh() + 0.5;
        assert!(q1(0.5, a0) < q2(0.5, a0));
        let y0 = 1.0 + 0.9 * q1(0.5, a0);
        // Row 1: tanh(3) + 0.3 > 1 is clipped to a' = 1; Q̄2 (3) is below Q̄1 (4).
        let y1 = 0.0 + 0.9 * q2(3.0, 1.0).min(q1(3.0, 1.0));
        assert_eq!(q2(3.0, 1.0), 3.0);
        // Row 2: a' = tanh(3) - 0.2; Q̄2 is the smaller.
        let a2 = 3.0f64.tanh() - 0.2;
        assert!(q2(3.0, a2) < q1(3.0, a2));
        let y2 = 0.25 + 0.9 * q2(3.0, a2);
        // Row 3: terminal, no bootstrap.
        let y3 = -0.5;
        for (k, (&got, want)) in y.iter().zip([y0, y1, y2, y3]).enumerate() {
            assert!(
                (got as f64 - want).abs() < 1e-5,
                "row {k}: y = {got}, expected {want}"
            );
        }
    }

    #[test]
    fn actor_and_targets_move_only_every_policy_delay_updates() {
        let cfg = tiny_config();
        let mut r = rng::seeded(1);
        let mut learner = Td3Learner::new(3, 1, &cfg, &mut r);
        let batch = random_batch(3, 1, cfg.batch_size, &mut r);
        for round in 0..2 {
            let actor = learner.actor.mlp.params().to_vec();
            let targets: Vec<Vec<f32>> = [
                &learner.actor_target,
                &learner.q1_target,
                &learner.q2_target,
            ]
            .iter()
            .map(|m| m.params().to_vec())
            .collect();
            for i in 1..cfg.policy_delay {
                let q1 = learner.q1.mlp.params().to_vec();
                learner.update(&batch, &mut r);
                assert_ne!(
                    learner.q1.mlp.params(),
                    &q1[..],
                    "critic moves every update"
                );
                assert_eq!(learner.actor.mlp.params(), &actor[..], "round {round}, {i}");
                assert_eq!(learner.actor_target.params(), &targets[0][..]);
                assert_eq!(learner.q1_target.params(), &targets[1][..]);
                assert_eq!(learner.q2_target.params(), &targets[2][..]);
            }
            learner.update(&batch, &mut r);
            assert_ne!(learner.actor.mlp.params(), &actor[..], "the delayed update");
            // Polyak: target = (1 - tau) target + tau online, with the online nets after
            // this update's steps.
            let tau = cfg.tau as f32;
            let online = [&learner.actor.mlp, &learner.q1.mlp, &learner.q2.mlp];
            let now = [
                &learner.actor_target,
                &learner.q1_target,
                &learner.q2_target,
            ];
            for ((old, online), now) in targets.iter().zip(online).zip(now) {
                for ((&t, &p), &got) in old.iter().zip(online.params()).zip(now.params()) {
                    let want = (1.0 - tau) * t + tau * p;
                    assert!((got - want).abs() <= 1e-6 * (1.0 + want.abs()));
                }
            }
        }
        assert_eq!(learner.n_updates(), 2 * cfg.policy_delay as u64);
        let [q_loss, actor_loss, updates] = learner.take_stats();
        assert!(q_loss.is_finite() && actor_loss.is_finite());
        assert_eq!(updates, 6.0);
        let [q_loss, actor_loss, updates] = learner.take_stats();
        assert!(q_loss.is_nan() && actor_loss.is_nan() && updates == 0.0);
    }

    /// `-mean Q1(s, tanh(actor(s)))` at the learner's current parameters.
    fn actor_loss(learner: &mut Td3Learner, b: BatchView<'_>) -> f64 {
        let (o, d) = (learner.obs_dim, learner.act_dim);
        let z = learner
            .actor
            .mlp
            .forward(&mut learner.actor.ws, b.obs)
            .to_vec();
        let a: Vec<f32> = z.iter().map(|z| z.tanh()).collect();
        let mut q_in = vec![0.0; b.len * (o + d)];
        fill_q_input(&mut q_in, b.obs, &a, o, d);
        let q = learner.q1.mlp.forward(&mut learner.q1.ws, &q_in);
        -q.iter().map(|&v| v as f64).sum::<f64>() / b.len as f64
    }

    #[test]
    fn actor_gradient_is_the_deterministic_policy_gradient() {
        let cfg = tiny_config();
        let mut r = rng::seeded(2);
        let mut learner = Td3Learner::new(3, 1, &cfg, &mut r);
        let batch = random_batch(3, 1, cfg.batch_size, &mut r);
        let mut stepped = learner.clone();
        stepped.actor_step(batch.view());
        let g = stepped.actor.mlp.grads().to_vec();
        let g2: f64 = g.iter().map(|&x| (x as f64).powi(2)).sum();
        assert!(g2 > 0.0);
        // Directional derivative along g by central differences: (L(θ + h g) - L(θ - h g)) / 2h.
        let h = 1e-2 / g2.sqrt();
        let theta = learner.actor.mlp.params().to_vec();
        let mut at = |sign: f64| {
            for ((p, &t), &gi) in learner
                .actor
                .mlp
                .params_mut()
                .iter_mut()
                .zip(&theta)
                .zip(&g)
            {
                *p = (t as f64 + sign * h * gi as f64) as f32;
            }
            actor_loss(&mut learner, batch.view())
        };
        let fd = (at(1.0) - at(-1.0)) / (2.0 * h);
        assert!(
            (fd - g2).abs() < 0.05 * g2,
            "finite difference {fd}, analytic {g2}"
        );
    }

    #[test]
    fn exploration_adds_clipped_gaussian_noise() {
        let cfg = Td3Config {
            action_noise: 0.5,
            ..tiny_config()
        };
        let mut r = rng::seeded(3);
        let mut learner = Td3Learner::new(3, 1, &cfg, &mut r);
        let obs = [0.3, -0.2, 0.9];
        let mut mean = [0.0f32];
        learner.act(&obs, &mut r, true, &mut mean);
        let mut actor = learner.deterministic_actor();
        let mut a = [0.0f32];
        actor.actions(&obs, &mut a);
        assert_eq!(a, mean, "the evaluation actor is π(s)");
        let n = 20_000;
        let (mut sum, mut sq) = (0.0f64, 0.0f64);
        for _ in 0..n {
            learner.act(&obs, &mut r, false, &mut a);
            assert!((-1.0..=1.0).contains(&a[0]));
            let e = (a[0] - mean[0]) as f64;
            sum += e;
            sq += e * e;
        }
        // |π(s)| is small for a fresh net, so clipping at ±1 barely bites at σ = 0.5.
        assert!(mean[0].abs() < 0.3, "{}", mean[0]);
        let std = (sq / n as f64 - (sum / n as f64).powi(2)).sqrt();
        assert!((std - 0.5).abs() < 0.03, "noise std {std}");
    }

    #[test]
    fn save_load_round_trip_restores_everything() {
        let cfg = tiny_config();
        let mut r = rng::seeded(4);
        let mut a = Td3Learner::new(3, 1, &cfg, &mut r);
        let batch = random_batch(3, 1, cfg.batch_size, &mut r);
        for _ in 0..4 {
            a.update(&batch, &mut r);
        }
        let mut store = TensorStore::new();
        a.save_to(&mut store, "td3");
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("td3.safetensors");
        store.save(&path).expect("saves");
        let store = TensorStore::load(&path).expect("loads");

        let mut b = Td3Learner::new(3, 1, &cfg, &mut rng::seeded(99));
        assert_ne!(b.actor.mlp.params(), a.actor.mlp.params());
        b.load_from(&store, "td3").expect("same architecture");
        assert_eq!(b.n_updates(), 4);
        let nets = |l: &Td3Learner| -> Vec<Vec<f32>> {
            [&l.actor.mlp, &l.actor_target]
                .into_iter()
                .chain(l.critic_mlps())
                .map(|m| m.params().to_vec())
                .collect()
        };
        assert_eq!(nets(&a), nets(&b));
        for (x, y) in [(&a.actor, &b.actor), (&a.q1, &b.q1), (&a.q2, &b.q2)] {
            assert_eq!(x.opt, y.opt, "Adam state restored");
        }
        // And they continue identically (optimiser moments, delay phase).
        let (mut ra, mut rb) = (rng::seeded(5), rng::seeded(5));
        for _ in 0..3 {
            a.update(&batch, &mut ra);
            b.update(&batch, &mut rb);
        }
        assert_eq!(nets(&a), nets(&b));

        let wrong = Td3Config {
            hidden: vec![4],
            ..cfg
        };
        let mut c = Td3Learner::new(3, 1, &wrong, &mut rng::seeded(0));
        assert!(c.load_from(&store, "td3").is_err(), "other architecture");
    }

    #[test]
    fn presets_validate_and_bad_values_are_named() {
        Td3Config::table1().validate("td3").expect("table1");
        Td3Config::pendulum()
            .validate("td3_pendulum")
            .expect("pendulum");
        let bad = Td3Config {
            policy_delay: 0,
            ..Td3Config::table1()
        };
        let e = bad.validate("td3").unwrap_err();
        assert!(e.contains("td3.policy_delay = 0"), "{e}");
        let bad = Td3Config {
            target_noise_clip: -0.1,
            ..Td3Config::table1()
        };
        let e = bad.validate("td3").unwrap_err();
        assert!(e.contains("td3.target_noise_clip = -0.1"), "{e}");
    }
}
