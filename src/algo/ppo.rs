//! Proximal Policy Optimization (Schulman et al. 2017, "Proximal Policy Optimization
//! Algorithms"), as Stable-Baselines 2's PPO2 that Table I ran: GAE(λ) advantages, several
//! epochs of shuffled minibatches, the clipped surrogate (eq. 7), a clipped value loss, an
//! entropy bonus, one Adam over policy, `log_std` and value with the joint gradient norm
//! clipped. Rollouts, normalisation and the loop are the shared ones (`onpolicy.rs`).
//! Algo layer: imports `algo::onpolicy`, `algo::run`, `algo::task` and the layers below `algo`; no
//! other algorithm.

use anyhow::Result;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use super::onpolicy::{
    self, ActorCritic, Check, LrSchedule, OnPolicyAgent, RolloutBuffer, normalize_advantages,
    onpolicy_views, reset_permutation,
};
use super::run::{Metrics, RunOptions};
use super::task::Task;
use crate::nn::clip_grad_norm;
use crate::nn::{Adam, DiagGaussian, GradMode, MlpWorkspace, Real, StoreError, TensorStore};
use crate::rng::{self, Rng};

/// Adam's epsilon in SB2's PPO2 (`tf.train.AdamOptimizer(epsilon=1e-5)`) and in SB3's
/// policies (`optimizer_kwargs["eps"] = 1e-5`).
pub const ADAM_EPS: f64 = 1e-5;

/// PPO's hyperparameters. Defaults are Table I's PPO row (docs/algorithms.md#ppo).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Environment steps of the whole run (in whole rollouts: the last may run past it).
    pub total_steps: usize,
    /// Environments stepped in turn (SB's n_envs).
    pub n_envs: usize,
    /// Steps per environment per rollout; a rollout is `n_envs * n_steps` transitions.
    pub n_steps: usize,
    /// Minibatches per epoch (SB2's nminibatches; SB3's batch_size is the rollout divided by it).
    pub n_minibatches: usize,
    /// Passes over each rollout (SB2's noptepochs, SB3's n_epochs).
    pub n_epochs: usize,
    /// Discount.
    pub gamma: f64,
    /// GAE's λ.
    pub gae_lambda: f64,
    /// Adam's learning rate (epsilon 1e-5, as SB).
    pub lr: f64,
    /// How the learning rate changes over the run.
    pub lr_schedule: LrSchedule,
    /// ε of the clipped surrogate: the ratio is clipped to [1 - ε, 1 + ε].
    pub clip_range: f64,
    /// Clip of the value prediction around its rollout value (SB2's cliprange_vf, which
    /// defaults to clip_range); 0 disables value clipping (SB3's default).
    pub clip_range_vf: f64,
    /// Weight of the entropy bonus.
    pub ent_coef: f64,
    /// Weight of the value loss `1/2 mean(max((V - R)^2, (V_clipped - R)^2))` (SB2's form,
    /// with the 1/2; SB3's `vf_coef` multiplies `mean((R - V)^2)`, i.e. twice ours).
    pub vf_coef: f64,
    /// Clip of the joint gradient norm of all parameters.
    pub max_grad_norm: f64,
    /// VecNormalize on observations and returns (clipped at 10).
    pub normalize: bool,
    /// Hidden widths of the policy and of the separate value network (tanh).
    pub hidden: Vec<usize>,
    /// SB's orthogonal initialisation (else PyTorch's default).
    pub ortho_init: bool,
    /// Initial `log_std` of the Gaussian in the [-1, 1]-scaled action space.
    pub log_std_init: f64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self::table1()
    }
}

onpolicy_views!(PpoConfig);

impl PpoConfig {
    /// Table I's PPO: the authors' zoo entry (16 envs, normalize, n_steps 256, 8 minibatches,
    /// λ 0.94, γ 0.99, 4 epochs, ent_coef 0) over SB2 PPO2's defaults (lr 2.5e-4, clip 0.2 for
    /// the ratio and the value, vf_coef 0.5, max_grad_norm 0.5), docs/algorithms.md#ppo.
    pub fn table1() -> Self {
        Self {
            total_steps: 2_000_000,
            n_envs: 16,
            n_steps: 256,
            n_minibatches: 8,
            n_epochs: 4,
            gamma: 0.99,
            gae_lambda: 0.94,
            lr: 2.5e-4,
            lr_schedule: LrSchedule::Constant,
            clip_range: 0.2,
            clip_range_vf: 0.2,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            normalize: true,
            hidden: vec![64, 64],
            ortho_init: true,
            log_std_init: 0.0,
        }
    }

    /// rl-baselines3-zoo's `hyperparams/ppo.yml`, `Pendulum-v1` (tuned): n_envs 4,
    /// n_timesteps 1e5, n_steps 1024, gae_lambda 0.95, gamma 0.9, n_epochs 10, ent_coef 0,
    /// learning_rate 1e-3, clip_range 0.2, use_sde True, sde_sample_freq 4; SB3 PPO defaults
    /// for the rest: batch_size 64 (so 4096 / 64 = 64 minibatches), no value clipping,
    /// vf_coef 0.5 on `mean((R - V)^2)` (= 1.0 on our `1/2 mean`), max_grad_norm 0.5, no
    /// normalisation, orthogonal init, log_std_init 0, i.e. sigma = 1 N m, which is
    /// ln(1/2) on the ±2 N m torque scaled to [-1, 1]. gSDE is not implemented: exploration
    /// is the plain state-independent Gaussian.
    pub fn pendulum() -> Self {
        Self {
            // The zoo trains 1e5 steps (with gSDE); without gSDE the validation budget is
            // 3e5 (docs/algorithms.md#pendulum-validation: >= -250 after 300k steps).
            total_steps: 300_000,
            n_envs: 4,
            n_steps: 1024,
            n_minibatches: 64,
            n_epochs: 10,
            gamma: 0.9,
            gae_lambda: 0.95,
            lr: 1e-3,
            lr_schedule: LrSchedule::Constant,
            clip_range: 0.2,
            clip_range_vf: 0.0,
            ent_coef: 0.0,
            vf_coef: 1.0,
            max_grad_norm: 0.5,
            normalize: false,
            hidden: vec![64, 64],
            ortho_init: true,
            log_std_init: -std::f64::consts::LN_2,
        }
    }

    /// Rows per minibatch.
    pub fn minibatch(&self) -> usize {
        self.n_envs * self.n_steps / self.n_minibatches
    }

    /// Range checks; `section` is the config section name used in messages.
    pub fn validate(&self, section: &str) -> Result<(), String> {
        let c = Check(section);
        c.common(self.total_steps, &self.rollout(), &self.net())?;
        c.at_least_one("n_minibatches", self.n_minibatches)?;
        c.at_least_one("n_epochs", self.n_epochs)?;
        if !(self.n_envs * self.n_steps).is_multiple_of(self.n_minibatches) {
            return Err(format!(
                "{section}.n_minibatches = {}, expected a divisor of n_envs * n_steps = {}",
                self.n_minibatches,
                self.n_envs * self.n_steps
            ));
        }
        c.positive("lr", self.lr)?;
        c.positive("clip_range", self.clip_range)?;
        c.non_negative("clip_range_vf", self.clip_range_vf)?;
        c.non_negative("ent_coef", self.ent_coef)?;
        c.non_negative("vf_coef", self.vf_coef)?;
        c.positive("max_grad_norm", self.max_grad_norm)
    }
}

pub fn train(task: &Task, cfg: &PpoConfig, opts: &RunOptions, resume: bool) -> Result<Metrics> {
    let mut init = rng::stream(opts.seed, "network-initialisation");
    let mut agent = Ppo::new(task.obs_dim(), 1, cfg, &mut init);
    onpolicy::train_on(task, &mut agent, &cfg.rollout(), opts, resume)
}

// ---------------------------------------------------------------------------------------------
// The loss
// ---------------------------------------------------------------------------------------------

/// The coefficients of PPO's loss.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PpoCoefs {
    pub clip_range: f64,
    /// 0: no value clipping.
    pub clip_range_vf: f64,
    pub ent_coef: f64,
    pub vf_coef: f64,
}

/// A minibatch's rollout data: what the loss compares the current networks with.
#[derive(Clone, Copy, Debug)]
pub struct PpoTargets<'a, T> {
    pub actions: &'a [T],
    pub old_log_probs: &'a [T],
    /// Normalised advantages.
    pub advantages: &'a [T],
    pub returns: &'a [T],
    pub old_values: &'a [T],
}

/// The loss of one minibatch and its parts (means over the minibatch).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PpoLoss {
    /// `policy + vf_coef value - ent_coef entropy`.
    pub total: f64,
    /// `-mean(min(r A, clip(r, 1 - ε, 1 + ε) A))` (Schulman et al. 2017, eq. 7, negated).
    pub policy: f64,
    /// `1/2 mean(max((V - R)^2, (V_clipped - R)^2))`.
    pub value: f64,
    pub entropy: f64,
    /// `mean((r - 1) - ln r)`, SB3's estimate of KL(old || new).
    pub approx_kl: f64,
    /// Fraction of ratios outside [1 - ε, 1 + ε].
    pub clip_fraction: f64,
}

/// Where [`ppo_loss`] writes the gradient of the total loss.
pub struct PpoGrads<'a, T> {
    /// `dL/d mean`, `batch x act_dim` (overwritten).
    pub mean: &'a mut [T],
    /// `dL/d log_std` (overwritten).
    pub log_std: &'a mut [T],
    /// `dL/d V`, `batch` (overwritten).
    pub values: &'a mut [T],
    /// Scratch for the log-probabilities, `batch`.
    pub log_probs: &'a mut [T],
}

/// PPO's loss on one minibatch given the current policy mean, `log_std` and value
/// predictions, with its gradient w.r.t. all three (SB2 PPO2's `_setup_model` loss).
pub fn ppo_loss<T: Real>(
    c: &PpoCoefs,
    dist: &DiagGaussian,
    (mean, log_std, values): (&[T], &[T], &[T]),
    b: &PpoTargets<'_, T>,
    g: PpoGrads<'_, T>,
) -> PpoLoss {
    let PpoGrads {
        mean: grad_mean,
        log_std: grad_log_std,
        values: grad_values,
        log_probs,
    } = g;
    let n = values.len();
    let inv_n = 1.0 / n as f64;
    let eps = c.clip_range;
    dist.log_prob(mean, log_std, b.actions, &mut log_probs[..n]);
    let (mut policy, mut value, mut kl, mut clipped) = (0.0, 0.0, 0.0, 0.0);
    for k in 0..n {
        // The probability ratio r = pi(a|s) / pi_old(a|s) (eq. 6).
        let log_ratio = (log_probs[k] - b.old_log_probs[k]).to_f64();
        let ratio = log_ratio.exp();
        let adv = b.advantages[k].to_f64();
        let surr1 = ratio * adv;
        let surr2 = ratio.clamp(1.0 - eps, 1.0 + eps) * adv;
        policy -= surr1.min(surr2) * inv_n;
        // Where the clipped term is the minimum the ratio is outside the range and the
        // gradient is zero; where both agree the clip is the identity (eq. 7).
        let grad_ratio = if surr1 <= surr2 { -adv * inv_n } else { 0.0 };
        log_probs[k] = T::from_f64(grad_ratio * ratio); // now dL/d log pi
        kl += (ratio - 1.0 - log_ratio) * inv_n;
        if (ratio - 1.0).abs() > eps {
            clipped += inv_n;
        }

        // Value loss, clipped around the rollout's prediction as in SB2/baselines PPO2.
        let (v, ret, v_old) = (
            values[k].to_f64(),
            b.returns[k].to_f64(),
            b.old_values[k].to_f64(),
        );
        let l1 = (v - ret).powi(2);
        let (l, grad_v) = if c.clip_range_vf > 0.0 {
            let v_clipped = v_old + (v - v_old).clamp(-c.clip_range_vf, c.clip_range_vf);
            let l2 = (v_clipped - ret).powi(2);
            if l1 >= l2 { (l1, v - ret) } else { (l2, 0.0) }
        } else {
            (l1, v - ret)
        };
        value += 0.5 * l * inv_n;
        grad_values[k] = T::from_f64(c.vf_coef * grad_v * inv_n);
    }
    grad_log_std.fill(T::ZERO);
    dist.log_prob_backward(
        (mean, log_std, b.actions),
        &log_probs[..n],
        grad_mean,
        grad_log_std,
    );
    // The entropy bonus: d(-ent_coef H)/d log_std_i = -ent_coef.
    let entropy = dist.entropy(log_std).to_f64();
    for gl in grad_log_std.iter_mut() {
        *gl -= T::from_f64(c.ent_coef);
    }
    PpoLoss {
        total: policy + c.vf_coef * value - c.ent_coef * entropy,
        policy,
        value,
        entropy,
        approx_kl: kl,
        clip_fraction: clipped,
    }
}

// ---------------------------------------------------------------------------------------------
// The learner
// ---------------------------------------------------------------------------------------------

/// Preallocated minibatch buffers: the update does not allocate.
#[derive(Clone, Debug)]
struct Scratch {
    indices: Vec<usize>,
    obs: Vec<f32>,
    actions: Vec<f32>,
    old_log_probs: Vec<f32>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
    old_values: Vec<f32>,
    log_probs: Vec<f32>,
    grad_mean: Vec<f32>,
    grad_values: Vec<f32>,
}

/// PPO: the actor-critic, its Adam optimisers, and the update.
#[derive(Clone, Debug)]
pub struct Ppo {
    cfg: PpoConfig,
    ac: ActorCritic,
    pi_ws: MlpWorkspace,
    vf_ws: MlpWorkspace,
    pi_opt: Adam,
    log_std_opt: Adam,
    vf_opt: Adam,
    s: Scratch,
}

impl Ppo {
    pub fn new(obs_dim: usize, act_dim: usize, cfg: &PpoConfig, rng: &mut Rng) -> Self {
        let ac = ActorCritic::new(obs_dim, act_dim, &cfg.net(), cfg.n_envs, rng);
        let mb = cfg.minibatch();
        let adam = |n: usize| {
            let mut a = Adam::new(n, cfg.lr);
            a.eps = ADAM_EPS;
            a
        };
        Self {
            pi_ws: ac.pi.workspace(mb),
            vf_ws: ac.vf.workspace(mb),
            pi_opt: adam(ac.pi.n_params()),
            log_std_opt: adam(act_dim),
            vf_opt: adam(ac.vf.n_params()),
            s: Scratch {
                indices: (0..cfg.n_envs * cfg.n_steps).collect(),
                obs: vec![0.0; mb * obs_dim],
                actions: vec![0.0; mb * act_dim],
                old_log_probs: vec![0.0; mb],
                advantages: vec![0.0; mb],
                returns: vec![0.0; mb],
                old_values: vec![0.0; mb],
                log_probs: vec![0.0; mb],
                grad_mean: vec![0.0; mb * act_dim],
                grad_values: vec![0.0; mb],
            },
            ac,
            cfg: cfg.clone(),
        }
    }

    pub fn actor_critic_ref(&self) -> &ActorCritic {
        &self.ac
    }

    /// Copies the rollout rows `indices` into the minibatch buffers and normalises their
    /// advantages (SB2 PPO2 normalises per minibatch; population std, + 1e-8).
    fn gather(&mut self, r: &RolloutBuffer, start: usize, mb: usize) {
        let (o, d) = (r.obs_dim, r.act_dim);
        let s = &mut self.s;
        for (row, &k) in s.indices[start..start + mb].iter().enumerate() {
            s.obs[row * o..(row + 1) * o].copy_from_slice(&r.obs[k * o..(k + 1) * o]);
            s.actions[row * d..(row + 1) * d].copy_from_slice(&r.actions[k * d..(k + 1) * d]);
            s.old_log_probs[row] = r.log_probs[k];
            s.advantages[row] = r.advantages[k];
            s.returns[row] = r.returns[k];
            s.old_values[row] = r.values[k];
        }
        normalize_advantages(&mut s.advantages[..mb]);
    }

    /// One gradient step on the gathered minibatch.
    fn minibatch_step(&mut self, mb: usize) -> PpoLoss {
        let c = PpoCoefs {
            clip_range: self.cfg.clip_range,
            clip_range_vf: self.cfg.clip_range_vf,
            ent_coef: self.cfg.ent_coef,
            vf_coef: self.cfg.vf_coef,
        };
        let (o, d) = (self.ac.obs_dim(), self.ac.act_dim());
        let s = &mut self.s;
        let ac = &mut self.ac;
        let mean = ac.pi.forward(&mut self.pi_ws, &s.obs[..mb * o]);
        let values = ac.vf.forward(&mut self.vf_ws, &s.obs[..mb * o]);
        let targets = PpoTargets {
            actions: &s.actions[..mb * d],
            old_log_probs: &s.old_log_probs[..mb],
            advantages: &s.advantages[..mb],
            returns: &s.returns[..mb],
            old_values: &s.old_values[..mb],
        };
        let grads = PpoGrads {
            mean: &mut s.grad_mean[..mb * d],
            log_std: &mut ac.log_std_grad,
            values: &mut s.grad_values[..mb],
            log_probs: &mut s.log_probs[..mb],
        };
        let loss = ppo_loss(&c, &ac.dist, (mean, &ac.log_std, values), &targets, grads);
        ac.pi.backward(
            &mut self.pi_ws,
            &s.grad_mean[..mb * d],
            GradMode::Overwrite,
            None,
        );
        ac.vf.backward(
            &mut self.vf_ws,
            &s.grad_values[..mb],
            GradMode::Overwrite,
            None,
        );
        clip_grad_norm(
            &mut [ac.pi.grads_mut(), &mut ac.log_std_grad, ac.vf.grads_mut()],
            self.cfg.max_grad_norm as f32,
        );
        let (p, g) = ac.pi.params_and_grads_mut();
        self.pi_opt.step(p, g);
        self.log_std_opt.step(&mut ac.log_std, &ac.log_std_grad);
        let (p, g) = ac.vf.params_and_grads_mut();
        self.vf_opt.step(p, g);
        loss
    }
}

impl OnPolicyAgent for Ppo {
    fn name(&self) -> &'static str {
        "ppo"
    }

    fn stat_columns(&self) -> Vec<&'static str> {
        vec![
            "policy_loss",
            "value_loss",
            "entropy",
            "approx_kl",
            "clip_fraction",
            "explained_variance",
            "lr",
        ]
    }

    fn actor_critic(&mut self) -> &mut ActorCritic {
        &mut self.ac
    }

    /// `n_epochs` passes over the rollout in shuffled minibatches (SB2 PPO2's `learn`).
    fn update(&mut self, r: &RolloutBuffer, rng: &mut Rng, progress_remaining: f64) -> Vec<f64> {
        let lr = self.cfg.lr_schedule.at(self.cfg.lr, progress_remaining);
        for opt in [&mut self.pi_opt, &mut self.log_std_opt, &mut self.vf_opt] {
            opt.set_lr(lr);
        }
        let explained_variance = r.explained_variance();
        let mb = self.cfg.minibatch();
        let mut sum = PpoLoss::default();
        let mut steps = 0.0;
        for _ in 0..self.cfg.n_epochs {
            // A fresh permutation per epoch (SB3's `np.random.permutation` in `get`), so that
            // the order depends on the RNG alone and a resumed run shuffles alike.
            reset_permutation(&mut self.s.indices);
            self.s.indices.shuffle(rng);
            for start in (0..r.len()).step_by(mb) {
                self.gather(r, start, mb);
                let l = self.minibatch_step(mb);
                sum.policy += l.policy;
                sum.value += l.value;
                sum.entropy += l.entropy;
                sum.approx_kl += l.approx_kl;
                sum.clip_fraction += l.clip_fraction;
                steps += 1.0;
            }
        }
        vec![
            sum.policy / steps,
            sum.value / steps,
            sum.entropy / steps,
            sum.approx_kl / steps,
            sum.clip_fraction / steps,
            explained_variance,
            lr,
        ]
    }

    fn save_to(&self, store: &mut TensorStore) {
        self.ac.save_to(store, "ppo");
        self.pi_opt.save_to(store, "ppo.policy.adam");
        self.log_std_opt.save_to(store, "ppo.log_std.adam");
        self.vf_opt.save_to(store, "ppo.value.adam");
    }

    fn load_from(&mut self, store: &TensorStore) -> Result<(), StoreError> {
        self.ac.load_from(store, "ppo")?;
        self.pi_opt.load_from(store, "ppo.policy.adam")?;
        self.log_std_opt.load_from(store, "ppo.log_std.adam")?;
        self.vf_opt.load_from(store, "ppo.value.adam")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Case {
        mean: Vec<f64>,
        log_std: Vec<f64>,
        values: Vec<f64>,
        actions: Vec<f64>,
        old_log_probs: Vec<f64>,
        advantages: Vec<f64>,
        returns: Vec<f64>,
        old_values: Vec<f64>,
    }

    const COEFS: PpoCoefs = PpoCoefs {
        clip_range: 0.2,
        clip_range_vf: 0.2,
        ent_coef: 0.01,
        vf_coef: 0.5,
    };
    const RATIOS: [f64; 4] = [1.05, 1.5, 0.6, 1.4];

    /// Four rows, two action dims, ratios chosen inside and on both sides of the clip range.
    fn case() -> Case {
        let dist = DiagGaussian::new(2);
        let mean = vec![0.1, -0.4, 0.7, 0.2, -0.3, 0.0, 0.5, 0.9];
        let log_std = vec![-0.3, 0.2];
        let actions = vec![0.3, -0.1, 0.2, 0.6, -1.0, 0.4, 0.5, 0.1];
        let mut lp = vec![0.0; 4];
        dist.log_prob(&mean, &log_std, &actions, &mut lp);
        let old_log_probs = lp.iter().zip(RATIOS).map(|(l, r)| l - r.ln()).collect();
        Case {
            mean,
            log_std,
            // Row 0: inside the value clip; row 1: clipped and the clipped loss is larger
            // (zero gradient); row 2: clipped, unclipped loss larger; row 3: inside.
            values: vec![1.0, 2.0, -1.0, 0.3],
            old_values: vec![0.9, 1.5, -0.5, 0.35],
            returns: vec![1.5, 2.1, 0.0, 0.0],
            actions,
            old_log_probs,
            advantages: vec![1.0, 1.0, -0.5, -1.0],
        }
    }

    fn loss_and_grads(
        c: &Case,
        mean: &[f64],
        log_std: &[f64],
        values: &[f64],
    ) -> (PpoLoss, Vec<f64>, Vec<f64>, Vec<f64>) {
        let dist = DiagGaussian::new(2);
        let (mut gm, mut gl, mut gv, mut lp) =
            (vec![0.0; 8], vec![0.0; 2], vec![0.0; 4], vec![0.0; 4]);
        let targets = PpoTargets {
            actions: &c.actions,
            old_log_probs: &c.old_log_probs,
            advantages: &c.advantages,
            returns: &c.returns,
            old_values: &c.old_values,
        };
        let grads = PpoGrads {
            mean: &mut gm,
            log_std: &mut gl,
            values: &mut gv,
            log_probs: &mut lp,
        };
        let loss = ppo_loss(&COEFS, &dist, (mean, log_std, values), &targets, grads);
        (loss, gm, gl, gv)
    }

    #[test]
    fn clipped_loss_matches_a_hand_computation() {
        let c = case();
        let (l, ..) = loss_and_grads(&c, &c.mean, &c.log_std, &c.values);
        // min(r A, clip(r) A): 1.05; 1.2 (clipped); 0.8 * -0.5 = -0.4 (clipped); -1.4.
        let policy = -(1.05 + 1.2 - 0.4 - 1.4) / 4.0;
        assert!(
            (l.policy - policy).abs() < 1e-12,
            "{} vs {policy}",
            l.policy
        );
        // max((V - R)^2, (V_clip - R)^2): 0.25; (1.7 - 2.1)^2 = 0.16 vs 0.01; 1 vs 0.09; 0.09.
        let value = 0.5 * (0.25 + 0.16 + 1.0 + 0.09) / 4.0;
        assert!((l.value - value).abs() < 1e-12, "{} vs {value}", l.value);
        let entropy = 2.0 * (0.5 + 0.5 * (2.0 * std::f64::consts::PI).ln()) + (-0.3 + 0.2);
        assert!((l.entropy - entropy).abs() < 1e-12);
        assert!((l.total - (policy + 0.5 * value - 0.01 * entropy)).abs() < 1e-12);
        assert_eq!(l.clip_fraction, 0.75);
        let kl: f64 = RATIOS.iter().map(|r| r - 1.0 - r.ln()).sum::<f64>() / 4.0;
        assert!((l.approx_kl - kl).abs() < 1e-12);
    }

    #[test]
    fn clipped_loss_gradient_matches_finite_differences() {
        let c = case();
        let (_, gm, gl, gv) = loss_and_grads(&c, &c.mean, &c.log_std, &c.values);
        let h = 1e-6;
        let total = |m: &[f64], l: &[f64], v: &[f64]| loss_and_grads(&c, m, l, v).0.total;
        let fd = |f: &dyn Fn(f64) -> f64| (f(h) - f(-h)) / (2.0 * h);
        for k in 0..8 {
            let num = fd(&|e| {
                let mut m = c.mean.clone();
                m[k] += e;
                total(&m, &c.log_std, &c.values)
            });
            assert!(
                (num - gm[k]).abs() < 1e-7,
                "d/dmean[{k}]: {num} vs {}",
                gm[k]
            );
        }
        for i in 0..2 {
            let num = fd(&|e| {
                let mut l = c.log_std.clone();
                l[i] += e;
                total(&c.mean, &l, &c.values)
            });
            assert!(
                (num - gl[i]).abs() < 1e-7,
                "d/dlog_std[{i}]: {num} vs {}",
                gl[i]
            );
        }
        for k in 0..4 {
            let num = fd(&|e| {
                let mut v = c.values.clone();
                v[k] += e;
                total(&c.mean, &c.log_std, &v)
            });
            assert!((num - gv[k]).abs() < 1e-7, "d/dV[{k}]: {num} vs {}", gv[k]);
        }
        // The clipped rows carry no policy gradient: rows 1 and 2.
        assert!(gm[2..6].iter().all(|&g| g == 0.0));
        assert_eq!(
            gv[1], 0.0,
            "the clipped value loss is the larger: no gradient"
        );
    }

    #[test]
    fn presets_validate() {
        PpoConfig::table1().validate("ppo").expect("table 1");
        PpoConfig::pendulum()
            .validate("ppo_pendulum")
            .expect("pendulum");
        let bad = PpoConfig {
            n_minibatches: 7,
            ..PpoConfig::table1()
        };
        let err = bad.validate("ppo").expect_err("4096 rows in 7 minibatches");
        assert!(err.contains("ppo.n_minibatches = 7"), "{err}");
    }
}
