//! Soft Actor-Critic (Haarnoja et al. 2018) with the variants the paper needs, chosen by
//! configuration:
//! Algo layer: imports `algo::offpolicy`, the `Actor` trait and the layers below `algo`; no other
//! algorithm.
//!
//! - a soft value network V with a Polyak target V̄ (SAC v1: the paper's §II-C, and
//!   Stable-Baselines 2's SAC that Table I ran), or twin target Q networks (SAC v2, SB3);
//! - a fixed entropy coefficient α, or α tuned automatically towards a target entropy;
//! - one minibatch per gradient step (SB), or the paper's batched schedule: every 500 env
//!   steps, 4 iterations, each drawing a replay batch of 4096 and sweeping it in minibatches of
//!   128 for Q, then V, then the policy, then one Polyak update.
//!
//! [`SacLearner`] holds the networks and does the updates; the training loops (plain SAC here,
//! SSAC in `ssac/`) collect experience and hand it replay batches.

use serde::{Deserialize, Serialize};

use super::offpolicy::actor::TanhActor;
use super::offpolicy::buffer::{Batch, BatchView};
use super::offpolicy::{OffPolicyAgent, Schedule, fill_q_input};
use crate::check::{Check, MAX_BATCH, MAX_BUFFER};
use crate::nn::{Adam, GradMode, Mlp, MlpWorkspace, SquashedGaussian, StoreError};
use crate::nn::{Net, TensorStore, mse};
use crate::rng::Rng;
use crate::rng::fill_normal;

/// SAC's hyperparameters. Defaults are Table I's SAC row: Stable-Baselines 2's SAC with the
/// authors' zoo entry (docs/algorithms.md#sac-table1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Environment steps of the whole run.
    pub total_steps: usize,
    /// Hidden layer widths of the policy, Q and V networks.
    pub hidden: Vec<usize>,
    /// Adam learning rate of every network (and of log α).
    pub lr: f64,
    /// Discount.
    pub gamma: f64,
    /// Polyak step of the target networks: `target <- (1 - tau) target + tau online`
    /// (the paper's c_py = 1 - tau).
    pub tau: f64,
    /// Minibatch size of each gradient step.
    pub batch_size: usize,
    /// Transitions drawn per update iteration and swept in minibatches of `batch_size`
    /// (the paper: 4096). Equal to `batch_size` for one minibatch per iteration.
    pub replay_batch: usize,
    /// Replay buffer capacity.
    pub buffer_size: usize,
    /// Environment steps with uniform random actions before the policy acts and learning
    /// starts (SB's learning_starts; the paper's exploration steps).
    pub learning_starts: usize,
    /// Environment steps between updates.
    pub train_freq: usize,
    /// Update iterations per update.
    pub gradient_steps: usize,
    /// A V network with a Polyak target (SAC v1, the paper, SB2), else twin target Qs (SB3).
    pub value_network: bool,
    /// The entropy coefficient α (its initial value when `auto_entropy`).
    pub ent_coef: f64,
    /// Tune α by gradient descent on `-log α (log π + target_entropy)`.
    pub auto_entropy: bool,
    /// Target entropy for `auto_entropy`; default `-act_dim`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_entropy: Option<f64>,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self::table1()
    }
}

impl SacConfig {
    /// The off-policy loop's schedule.
    pub fn schedule(&self) -> Schedule {
        Schedule {
            learning_starts: self.learning_starts,
            train_freq: self.train_freq,
            gradient_steps: self.gradient_steps,
            replay_batch: self.replay_batch,
            buffer_size: self.buffer_size,
        }
    }

    /// Table I's SAC: SB2 defaults + `learning_starts 1000` (docs/algorithms.md#sac-table1).
    pub fn table1() -> Self {
        Self {
            total_steps: 2_000_000,
            hidden: vec![64, 64],
            lr: 3e-4,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 64,
            replay_batch: 64,
            buffer_size: 50_000,
            learning_starts: 1000,
            train_freq: 1,
            gradient_steps: 1,
            value_network: true,
            ent_coef: 1.0,
            auto_entropy: true,
            target_entropy: None,
        }
    }

    /// The SAC inside SSAC without gate and LQR (docs/algorithms.md#sac), an ablation row.
    pub fn paper() -> Self {
        Self {
            total_steps: 2_000_000,
            hidden: vec![32, 32, 32],
            lr: 1e-3,
            gamma: 0.95,
            tau: 0.005,
            batch_size: 128,
            replay_batch: 4096,
            buffer_size: 500_000,
            learning_starts: 50_000,
            train_freq: 500,
            gradient_steps: 4,
            value_network: true,
            ent_coef: 0.05,
            auto_entropy: false,
            target_entropy: None,
        }
    }

    /// rl-baselines3-zoo's Pendulum-v1 SAC: lr 1e-3 and SB3's defaults
    /// (docs/algorithms.md#pendulum-validation).
    pub fn pendulum() -> Self {
        Self {
            total_steps: 20_000,
            hidden: vec![256, 256],
            lr: 1e-3,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            replay_batch: 256,
            buffer_size: 1_000_000,
            learning_starts: 100,
            train_freq: 1,
            gradient_steps: 1,
            value_network: false,
            ent_coef: 1.0,
            auto_entropy: true,
            target_entropy: None,
        }
    }

    /// Range checks; `section` is the config section name used in messages.
    pub fn validate(&self, section: &str) -> Result<(), String> {
        let c = Check(section);
        c.widths("hidden", &self.hidden)?;
        c.positive("lr", self.lr)?;
        c.positive("ent_coef", self.ent_coef)?;
        c.polyak("tau", self.tau)?;
        c.unit("gamma", self.gamma, false)?;
        c.count("batch_size", self.batch_size, MAX_BATCH)?;
        c.count("buffer_size", self.buffer_size, MAX_BUFFER)?;
        c.at_least_one("train_freq", self.train_freq)?;
        c.at_least_one("gradient_steps", self.gradient_steps)?;
        c.count("replay_batch", self.replay_batch, 10 * MAX_BATCH)?;
        if self.replay_batch < self.batch_size {
            return c.fail(
                "replay_batch",
                self.replay_batch.to_string(),
                "at least batch_size",
            );
        }
        if let Some(t) = self.target_entropy
            && !t.is_finite()
        {
            return c.fail("target_entropy", t.to_string(), "a finite value");
        }
        Ok(())
    }
}

/// Means of the update statistics since the last [`SacLearner::take_stats`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SacStats {
    pub q_loss: f64,
    pub v_loss: f64,
    pub policy_loss: f64,
    /// `-E[log π]` of the policy's samples (the entropy estimate).
    pub entropy: f64,
    pub alpha: f64,
    pub updates: usize,
}

/// The learning side of SAC: policy, critics, entropy coefficient, and the update.
#[derive(Clone, Debug)]
pub struct SacLearner {
    cfg: SacConfig,
    obs_dim: usize,
    act_dim: usize,
    policy: Net,
    head: SquashedGaussian,
    q1: Net,
    q2: Net,
    /// V and V̄ (value_network) — or the twin target Qs, Q̄1 and Q̄2.
    v: Option<Net>,
    target1: Mlp,
    target1_ws: MlpWorkspace,
    target2: Option<(Mlp, MlpWorkspace)>,
    log_alpha: f64,
    alpha_opt: Adam<f64>,
    target_entropy: f64,
    scratch: Scratch,
    stats: SacStats,
}

/// Preallocated per-update buffers: the hot path does not allocate.
#[derive(Clone, Debug)]
struct Scratch {
    /// Regression targets of Q and V for the replay batch.
    q_hat: Vec<f32>,
    v_hat: Vec<f32>,
    /// `[obs, action]` rows for the Q networks.
    q_in: Vec<f32>,
    eps: Vec<f32>,
    grad_out: Vec<f32>,
    grad_q_in: Vec<f32>,
    grad_action: Vec<f32>,
    grad_logp: Vec<f32>,
    grad_head: Vec<f32>,
    actions: Vec<f32>,
    logp: Vec<f32>,
    q_min: Vec<f32>,
}

impl SacLearner {
    pub fn new(obs_dim: usize, act_dim: usize, cfg: &SacConfig, rng: &mut Rng) -> Self {
        let max_batch = cfg.replay_batch.max(cfg.batch_size);
        let sizes = |input: usize, output: usize| {
            let mut s = vec![input];
            s.extend(&cfg.hidden);
            s.push(output);
            s
        };
        let policy = Net::new(&sizes(obs_dim, 2 * act_dim), cfg.lr, max_batch, rng);
        let q1 = Net::new(&sizes(obs_dim + act_dim, 1), cfg.lr, max_batch, rng);
        let q2 = Net::new(&sizes(obs_dim + act_dim, 1), cfg.lr, max_batch, rng);
        let (v, target1, target2) = if cfg.value_network {
            let v = Net::new(&sizes(obs_dim, 1), cfg.lr, max_batch, rng);
            let target = v.mlp.clone();
            (Some(v), target, None)
        } else {
            let t2 = q2.mlp.clone();
            let ws2 = t2.workspace(max_batch);
            (None, q1.mlp.clone(), Some((t2, ws2)))
        };
        let target1_ws = target1.workspace(max_batch);
        let q_in = obs_dim + act_dim;
        Self {
            obs_dim,
            act_dim,
            policy,
            head: SquashedGaussian::new(act_dim, max_batch),
            q1,
            q2,
            v,
            target1,
            target1_ws,
            target2,
            log_alpha: cfg.ent_coef.ln(),
            alpha_opt: Adam::<f64>::new(1, cfg.lr),
            target_entropy: cfg.target_entropy.unwrap_or(-(act_dim as f64)),
            scratch: Scratch {
                q_hat: vec![0.0; max_batch],
                v_hat: vec![0.0; max_batch],
                q_in: vec![0.0; max_batch * q_in],
                eps: vec![0.0; max_batch * act_dim],
                grad_out: vec![0.0; max_batch],
                grad_q_in: vec![0.0; max_batch * q_in],
                grad_action: vec![0.0; max_batch * act_dim],
                grad_logp: vec![0.0; max_batch],
                grad_head: vec![0.0; max_batch * 2 * act_dim],
                actions: vec![0.0; max_batch * act_dim],
                logp: vec![0.0; max_batch],
                q_min: vec![0.0; max_batch],
            },
            stats: SacStats::default(),
            cfg: cfg.clone(),
        }
    }

    pub fn config(&self) -> &SacConfig {
        &self.cfg
    }

    pub fn alpha(&self) -> f64 {
        self.log_alpha.exp()
    }

    /// The policy network (input: observation; output: `[mu, log_std]` per action dim).
    pub fn policy_mlp(&self) -> &Mlp {
        &self.policy.mlp
    }

    /// The learning rate of every network (and of log α) from the next update on: a schedule
    /// over the run (`[ssac] lr_anneal`).
    pub fn set_lr(&mut self, lr: f64) {
        for net in [&mut self.policy, &mut self.q1, &mut self.q2] {
            net.opt.set_lr(lr);
        }
        if let Some(v) = &mut self.v {
            v.opt.set_lr(lr);
        }
        self.alpha_opt.set_lr(lr);
    }

    /// Replaces the policy network's weights (same shape), keeping its optimiser state.
    pub fn set_policy_mlp(&mut self, mlp: &Mlp) {
        self.policy.mlp.clone_from(mlp);
    }

    /// One action in [-1, 1] for one observation: sampled, or `tanh(mu)` if deterministic.
    pub fn act(&mut self, obs: &[f32], rng: &mut Rng, deterministic: bool, action: &mut [f32]) {
        let d = self.act_dim;
        let eps = &mut self.scratch.eps[..d];
        if deterministic {
            eps.fill(0.0);
        } else {
            fill_normal(rng, eps);
        }
        let head_out = self.policy.mlp.forward(&mut self.policy.ws, obs);
        let (a, _) = self.head.forward(head_out, eps);
        action.copy_from_slice(a);
    }

    /// Means of the update statistics since the last call, then resets them.
    pub fn take_stats(&mut self) -> SacStats {
        let s = self.stats;
        let n = s.updates.max(1) as f64;
        self.stats = SacStats::default();
        SacStats {
            q_loss: s.q_loss / n,
            v_loss: s.v_loss / n,
            policy_loss: s.policy_loss / n,
            entropy: s.entropy / n,
            alpha: self.alpha(),
            updates: s.updates,
        }
    }

    /// One update iteration on a replay batch: targets from the current networks for the
    /// whole batch, then one sweep in minibatches for Q1 and Q2, then V, then the policy
    /// (and α), then one Polyak update of the targets.
    pub fn update(&mut self, batch: &Batch, rng: &mut Rng) {
        let n = batch.len;
        let m = self.cfg.batch_size;
        // docs/deviations.md#targets-once (the authors' sac_switched): the regression targets of a
        // replay batch are computed once, before any network of this iteration moves.
        self.compute_targets(batch.view(), rng);
        for start in (0..n).step_by(m) {
            self.q_step(batch.rows(start, m), start);
        }
        if self.v.is_some() {
            for start in (0..n).step_by(m) {
                self.v_step(batch.rows(start, m), start);
            }
        }
        for start in (0..n).step_by(m) {
            self.policy_step(batch.rows(start, m), rng);
        }
        let c = (1.0 - self.cfg.tau) as f32;
        match (&self.v, &mut self.target2) {
            (Some(v), _) => self.target1.polyak_update(&v.mlp, c),
            (None, Some((t2, _))) => {
                self.target1.polyak_update(&self.q1.mlp, c);
                t2.polyak_update(&self.q2.mlp, c);
            }
            (None, None) => unreachable!("twin targets exist without a V network"),
        }
        self.stats.updates += 1;
    }

    /// `q_hat` (and `v_hat` with a V network) for every row of the replay batch.
    fn compute_targets(&mut self, b: BatchView<'_>, rng: &mut Rng) {
        let n = b.len;
        let gamma = self.cfg.gamma as f32;
        let alpha = self.alpha() as f32;
        let (o, d) = (self.obs_dim, self.act_dim);
        let s = &mut self.scratch;
        if self.v.is_some() {
            // Q̂(s, a) = r + γ V̄(s') (paper eq. for Q̂; time limits bootstrap,
            // docs/model.md#episodes)
            let v_next = self.target1.forward(&mut self.target1_ws, b.next_obs);
            for k in 0..n {
                s.q_hat[k] = b.rewards[k] + gamma * b.not_done[k] * v_next[k];
            }
            // V̂(s) = min(Q1, Q2)(s, ã) - α log π(ã|s),  ã ~ π(·|s)
            fill_normal(rng, &mut s.eps[..n * d]);
            let head_out = self.policy.mlp.forward(&mut self.policy.ws, b.obs);
            let (a, logp) = self.head.forward(head_out, &s.eps[..n * d]);
            fill_q_input(&mut s.q_in, b.obs, a, o, d);
            let q1 = self.q1.mlp.forward(&mut self.q1.ws, &s.q_in[..n * (o + d)]);
            s.q_min[..n].copy_from_slice(&q1[..n]);
            let q2 = self.q2.mlp.forward(&mut self.q2.ws, &s.q_in[..n * (o + d)]);
            for k in 0..n {
                s.v_hat[k] = s.q_min[k].min(q2[k]) - alpha * logp[k];
            }
        } else {
            // Q̂(s, a) = r + γ (min(Q̄1, Q̄2)(s', ã') - α log π(ã'|s')),  ã' ~ π(·|s')
            fill_normal(rng, &mut s.eps[..n * d]);
            let head_out = self.policy.mlp.forward(&mut self.policy.ws, b.next_obs);
            let (a, logp) = self.head.forward(head_out, &s.eps[..n * d]);
            s.logp[..n].copy_from_slice(&logp[..n]);
            fill_q_input(&mut s.q_in, b.next_obs, a, o, d);
            let q_in = &s.q_in[..n * (o + d)];
            let t1 = self.target1.forward(&mut self.target1_ws, q_in);
            s.q_min[..n].copy_from_slice(&t1[..n]);
            let (t2, ws2) = self.target2.as_mut().expect("twin targets without V");
            let t2 = t2.forward(ws2, q_in);
            for k in 0..n {
                let next = s.q_min[k].min(t2[k]) - alpha * s.logp[k];
                s.q_hat[k] = b.rewards[k] + gamma * b.not_done[k] * next;
            }
        }
    }

    /// Q1 and Q2 regress Q̂ on the stored (s, a): `L = 1/2 E[(Q - Q̂)^2]`.
    fn q_step(&mut self, b: BatchView<'_>, offset: usize) {
        let n = b.len;
        let (o, d) = (self.obs_dim, self.act_dim);
        let s = &mut self.scratch;
        fill_q_input(&mut s.q_in, b.obs, b.actions, o, d);
        let target = &s.q_hat[offset..offset + n];
        let mut loss = 0.0;
        for q in [&mut self.q1, &mut self.q2] {
            let pred = q.mlp.forward(&mut q.ws, &s.q_in[..n * (o + d)]);
            loss += 0.5 * mse(pred, target, Some(&mut s.grad_out[..n])) as f64;
            for g in &mut s.grad_out[..n] {
                *g *= 0.5;
            }
            q.mlp
                .backward(&mut q.ws, &s.grad_out[..n], GradMode::Overwrite, None);
            q.step();
        }
        self.stats.q_loss += loss / 2.0 / self.sweeps();
    }

    /// V regresses V̂: `L = 1/2 E[(V - V̂)^2]`.
    fn v_step(&mut self, b: BatchView<'_>, offset: usize) {
        let n = b.len;
        let s = &mut self.scratch;
        let v = self.v.as_mut().expect("v_step without a V network");
        let pred = v.mlp.forward(&mut v.ws, b.obs);
        let target = &s.v_hat[offset..offset + n];
        let loss = 0.5 * mse(pred, target, Some(&mut s.grad_out[..n])) as f64;
        for g in &mut s.grad_out[..n] {
            *g *= 0.5;
        }
        v.mlp
            .backward(&mut v.ws, &s.grad_out[..n], GradMode::Overwrite, None);
        v.step();
        self.stats.v_loss += loss / self.sweeps();
    }

    /// The policy minimises `E[α log π(ã|s) - Q(s, ã)]`, ã reparameterised; Q is Q1 with a V
    /// network (the paper, SB2) and min(Q1, Q2) without (SB3). Then α's step.
    fn policy_step(&mut self, b: BatchView<'_>, rng: &mut Rng) {
        let n = b.len;
        let (o, d) = (self.obs_dim, self.act_dim);
        let alpha = self.alpha() as f32;
        let s = &mut self.scratch;
        fill_normal(rng, &mut s.eps[..n * d]);
        let head_out = self.policy.mlp.forward(&mut self.policy.ws, b.obs);
        let (a, logp) = self.head.forward(head_out, &s.eps[..n * d]);
        s.actions[..n * d].copy_from_slice(&a[..n * d]);
        s.logp[..n].copy_from_slice(&logp[..n]);
        fill_q_input(&mut s.q_in, b.obs, &s.actions[..n * d], o, d);
        let q_in = &s.q_in[..n * (o + d)];
        let inv_n = 1.0 / n as f32;
        // dL/dQ = -1/n for the critic that is the minimum (Q1 alone with a V network).
        let q1 = self.q1.mlp.forward(&mut self.q1.ws, q_in);
        s.q_min[..n].copy_from_slice(&q1[..n]);
        s.grad_out[..n].fill(-inv_n);
        let twin = self.v.is_none();
        if twin {
            let q2 = self.q2.mlp.forward(&mut self.q2.ws, q_in);
            for k in 0..n {
                if q2[k] < s.q_min[k] {
                    s.q_min[k] = q2[k];
                    s.grad_out[k] = 0.0; // the gradient goes through Q2 for this row
                }
            }
        }
        let width = o + d;
        self.q1.mlp.backward_input(
            &mut self.q1.ws,
            &s.grad_out[..n],
            &mut s.grad_q_in[..n * width],
        );
        for k in 0..n {
            for j in 0..d {
                s.grad_action[k * d + j] = s.grad_q_in[k * width + o + j];
            }
        }
        if twin {
            for k in 0..n {
                s.grad_out[k] = if s.grad_out[k] == 0.0 { -inv_n } else { 0.0 };
            }
            self.q2.mlp.backward_input(
                &mut self.q2.ws,
                &s.grad_out[..n],
                &mut s.grad_q_in[..n * width],
            );
            for k in 0..n {
                for j in 0..d {
                    s.grad_action[k * d + j] += s.grad_q_in[k * width + o + j];
                }
            }
        }
        s.grad_logp[..n].fill(alpha * inv_n);
        self.head.backward(
            &s.grad_action[..n * d],
            &s.grad_logp[..n],
            &mut s.grad_head[..n * 2 * d],
        );
        self.policy.mlp.backward(
            &mut self.policy.ws,
            &s.grad_head[..n * 2 * d],
            GradMode::Overwrite,
            None,
        );
        self.policy.step();

        let mean_logp = s.logp[..n].iter().map(|&l| l as f64).sum::<f64>() / n as f64;
        let mean_q = s.q_min[..n].iter().map(|&q| q as f64).sum::<f64>() / n as f64;
        self.stats.policy_loss += (alpha as f64 * mean_logp - mean_q) / self.sweeps();
        self.stats.entropy += -mean_logp / self.sweeps();
        if self.cfg.auto_entropy {
            // J(α) = E[-log α (log π + target entropy)]  (SB2/SB3's ent_coef_loss).
            let grad = [-(mean_logp + self.target_entropy)];
            let mut p = [self.log_alpha];
            self.alpha_opt.step(&mut p, &grad);
            self.log_alpha = p[0];
        }
    }

    /// Minibatches per sweep, so that per-iteration statistics are means.
    fn sweeps(&self) -> f64 {
        self.cfg.replay_batch.div_ceil(self.cfg.batch_size) as f64
    }

    /// Saves networks, optimisers and α under `prefix`.
    pub fn save_to(&self, store: &mut TensorStore, prefix: &str) {
        self.policy.save(store, &format!("{prefix}.policy"));
        self.q1.save(store, &format!("{prefix}.q1"));
        self.q2.save(store, &format!("{prefix}.q2"));
        if let Some(v) = &self.v {
            v.save(store, &format!("{prefix}.v"));
            self.target1.save_to(store, &format!("{prefix}.v_target"));
        } else {
            self.target1.save_to(store, &format!("{prefix}.q1_target"));
            if let Some((t2, _)) = &self.target2 {
                t2.save_to(store, &format!("{prefix}.q2_target"));
            }
        }
        store.insert(&format!("{prefix}.log_alpha"), &[1], &[self.log_alpha]);
        self.alpha_opt
            .save_to(store, &format!("{prefix}.log_alpha.adam"));
    }

    /// Restores what [`SacLearner::save_to`] saved (same architecture).
    pub fn load_from(&mut self, store: &TensorStore, prefix: &str) -> Result<(), StoreError> {
        self.policy.load(store, &format!("{prefix}.policy"))?;
        self.q1.load(store, &format!("{prefix}.q1"))?;
        self.q2.load(store, &format!("{prefix}.q2"))?;
        if let Some(v) = &mut self.v {
            v.load(store, &format!("{prefix}.v"))?;
            self.target1
                .load_from(store, &format!("{prefix}.v_target"))?;
        } else {
            self.target1
                .load_from(store, &format!("{prefix}.q1_target"))?;
            if let Some((t2, _)) = &mut self.target2 {
                t2.load_from(store, &format!("{prefix}.q2_target"))?;
            }
        }
        let la: Vec<f64> = store.get(&format!("{prefix}.log_alpha"), &[1])?;
        self.log_alpha = la[0];
        self.alpha_opt
            .load_from(store, &format!("{prefix}.log_alpha.adam"))
    }

    /// A copy of the policy for deterministic evaluation.
    pub fn deterministic_policy(&self) -> DeterministicPolicy {
        TanhActor::of_mean(self.policy.mlp.clone(), self.act_dim)
    }
}

impl OffPolicyAgent for SacLearner {
    fn stat_columns(&self) -> Vec<&'static str> {
        vec![
            "q_loss",
            "v_loss",
            "policy_loss",
            "entropy",
            "alpha",
            "updates",
        ]
    }
    fn explore(&mut self, obs: &[f32], rng: &mut Rng, action: &mut [f32]) {
        self.act(obs, rng, false, action);
    }
    fn update(&mut self, batch: &Batch, rng: &mut Rng) {
        SacLearner::update(self, batch, rng);
    }
    fn take_stats(&mut self) -> Vec<f64> {
        let s = SacLearner::take_stats(self);
        let nan_if_idle = |v: f64| if s.updates == 0 { f64::NAN } else { v };
        let v_loss = if self.config().value_network {
            nan_if_idle(s.v_loss)
        } else {
            f64::NAN
        };
        vec![
            nan_if_idle(s.q_loss),
            v_loss,
            nan_if_idle(s.policy_loss),
            nan_if_idle(s.entropy),
            s.alpha,
            s.updates as f64,
        ]
    }
    fn save_to(&self, store: &mut TensorStore) {
        SacLearner::save_to(self, store, "sac");
    }
    fn load_from(&mut self, store: &TensorStore) -> Result<(), StoreError> {
        SacLearner::load_from(self, store, "sac")
    }
}

/// `a = tanh(mu(s))`: the deterministic SAC policy (eps = 0), batched.
pub type DeterministicPolicy = TanhActor;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::offpolicy::buffer::Batch;
    use crate::rng;

    fn set_layer(mlp: &mut Mlp, l: usize, w: &[f32], b: &[f32]) {
        let (wr, br) = (mlp.weight_range(l), mlp.bias_range(l));
        mlp.params_mut()[wr].copy_from_slice(w);
        mlp.params_mut()[br].copy_from_slice(b);
    }

    /// `log pi(a|s)` of the tanh-squashed Gaussian, written out: the Normal log-density of
    /// `u = mu + sigma eps` minus `ln(1 - tanh(u)^2)`.
    fn log_prob(mu: f64, log_std: f64, eps: f64) -> (f64, f64) {
        let u = mu + log_std.exp() * eps;
        let a = u.tanh();
        let log_normal = -0.5 * eps * eps - log_std - 0.5 * (2.0 * std::f64::consts::PI).ln();
        (a, log_normal - (1.0 - a * a).ln())
    }

    /// Networks with hand-set weights (one hidden unit): the policy ignores s and outputs
    /// `mu = 0.3, log_std = -0.5`; `Q1(s, a) = relu(s + a)`, `Q2(s, a) = 2 relu(a + 1) - 1`.
    fn learner(value_network: bool) -> SacLearner {
        let cfg = SacConfig {
            hidden: vec![1],
            gamma: 0.9,
            batch_size: 4,
            replay_batch: 4,
            value_network,
            ent_coef: 0.2,
            auto_entropy: false,
            ..SacConfig::table1()
        };
        let mut l = SacLearner::new(1, 1, &cfg, &mut rng::seeded(0));
        set_layer(&mut l.policy.mlp, 0, &[0.0], &[0.0]);
        set_layer(&mut l.policy.mlp, 1, &[0.0, 0.0], &[0.3, -0.5]);
        set_layer(&mut l.q1.mlp, 0, &[1.0, 1.0], &[0.0]);
        set_layer(&mut l.q1.mlp, 1, &[1.0], &[0.0]);
        set_layer(&mut l.q2.mlp, 0, &[0.0, 1.0], &[1.0]);
        set_layer(&mut l.q2.mlp, 1, &[2.0], &[-1.0]);
        l
    }

    fn batch() -> Batch {
        let mut b = Batch::new(1, 1, 4);
        b.len = 4;
        b.obs.copy_from_slice(&[0.5, -2.0, 1.0, 0.0]);
        b.next_obs.copy_from_slice(&[0.5, 3.0, -1.0, 0.5]);
        b.rewards.copy_from_slice(&[1.0, 0.0, 0.25, -0.5]);
        b.not_done.copy_from_slice(&[1.0, 1.0, 1.0, 0.0]);
        b
    }

    fn q1(s: f64, a: f64) -> f64 {
        (s + a).max(0.0)
    }
    fn q2(a: f64) -> f64 {
        2.0 * (a + 1.0).max(0.0) - 1.0
    }

    fn assert_close(got: &[f32], want: &[f64], what: &str) {
        for (k, (&g, &w)) in got.iter().zip(want).enumerate() {
            assert!(
                (g as f64 - w).abs() < 1e-5,
                "{what} row {k}: {g}, expected {w}"
            );
        }
    }

    #[test]
    fn v1_targets_match_a_hand_computation() {
        // SAC v1 (the paper, SB2): Q̂ = r + γ (1 - done) V̄(s'), V̂ = min(Q1, Q2)(s, ã) - α log π(ã|s).
        let mut l = learner(true);
        // V̄(s) = 2 relu(s) + 0.5; the online V must not enter Q̂: scramble it.
        set_layer(&mut l.target1, 0, &[1.0], &[0.0]);
        set_layer(&mut l.target1, 1, &[2.0], &[0.5]);
        for p in l.v.as_mut().expect("a V network").mlp.params_mut() {
            *p = 7.0;
        }
        let b = batch();
        let mut eps = [0.0f32; 4];
        fill_normal(&mut rng::seeded(5), &mut eps);
        l.compute_targets(b.view(), &mut rng::seeded(5));
        let v_bar = |s: f64| 2.0 * s.max(0.0) + 0.5;
        let q_hat: Vec<f64> = (0..4)
            .map(|k| {
                let bootstrap = b.not_done[k] as f64 * v_bar(b.next_obs[k] as f64);
                b.rewards[k] as f64 + 0.9 * bootstrap
            })
            .collect();
        assert_eq!(q_hat[3], -0.5, "a terminal row does not bootstrap");
        assert_close(&l.scratch.q_hat[..4], &q_hat, "Q̂");
        let v_hat: Vec<f64> = (0..4)
            .map(|k| {
                let (a, logp) = log_prob(0.3, -0.5, eps[k] as f64);
                let s = b.obs[k] as f64;
                q1(s, a).min(q2(a)) - 0.2 * logp
            })
            .collect();
        assert_close(&l.scratch.v_hat[..4], &v_hat, "V̂");
    }

    #[test]
    fn twin_target_q_hat_matches_a_hand_computation() {
        // SAC v2 (SB3): Q̂ = r + γ (1 - done) (min(Q̄1, Q̄2)(s', ã') - α log π(ã'|s')).
        let mut l = learner(false);
        // Q̄1 = relu(s + a) + 1, Q̄2 = 2 relu(a + 1) - 1 (its own copy); the online Qs are
        // scrambled so that only the targets can produce the numbers below.
        set_layer(&mut l.target1, 0, &[1.0, 1.0], &[0.0]);
        set_layer(&mut l.target1, 1, &[1.0], &[1.0]);
        let (t2, _) = l.target2.as_mut().expect("twin targets");
        set_layer(t2, 0, &[0.0, 1.0], &[1.0]);
        set_layer(t2, 1, &[2.0], &[-1.0]);
        for q in [&mut l.q1, &mut l.q2] {
            for p in q.mlp.params_mut() {
                *p = 7.0;
            }
        }
        let b = batch();
        let mut eps = [0.0f32; 4];
        fill_normal(&mut rng::seeded(9), &mut eps);
        l.compute_targets(b.view(), &mut rng::seeded(9));
        let want: Vec<f64> = (0..4)
            .map(|k| {
                let (a, logp) = log_prob(0.3, -0.5, eps[k] as f64);
                let s = b.next_obs[k] as f64;
                let next = (q1(s, a) + 1.0).min(q2(a)) - 0.2 * logp;
                b.rewards[k] as f64 + 0.9 * b.not_done[k] as f64 * next
            })
            .collect();
        // Both branches of the min are taken somewhere in the batch.
        let takes_q1 = (0..4).any(|k| {
            let (a, _) = log_prob(0.3, -0.5, eps[k] as f64);
            q1(b.next_obs[k] as f64, a) + 1.0 < q2(a)
        });
        let takes_q2 = (0..3).any(|k| {
            let (a, _) = log_prob(0.3, -0.5, eps[k] as f64);
            q2(a) < q1(b.next_obs[k] as f64, a) + 1.0
        });
        assert!(
            takes_q1 && takes_q2,
            "eps {eps:?}: the batch should exercise both targets"
        );
        assert_close(&l.scratch.q_hat[..4], &want, "Q̂");
    }
}
