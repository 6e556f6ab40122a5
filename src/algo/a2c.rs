//! Advantage Actor-Critic, the synchronous variant of A3C (Mnih et al. 2016, "Asynchronous
//! Methods for Deep Reinforcement Learning"), as Stable-Baselines 2's A2C that Table I ran:
//! every `n_steps` steps of all environments, one gradient step on
//! `-mean(A log pi(a|s)) - ent_coef H + vf_coef mean((V - R)^2)` with n-step returns
//! bootstrapped from V (GAE with λ = 1), the joint gradient norm clipped, and TensorFlow's
//! RMSprop. Rollouts, normalisation and the loop are the shared ones (`onpolicy.rs`).
//! Algo layer: imports `algo::onpolicy`, `algo::run`, `algo::task` and the layers below `algo`; no
//! other algorithm.

use anyhow::Result;
use serde::{Deserialize, Serialize};

use super::onpolicy::{
    self, ActorCritic, Check, LrSchedule, OnPolicyAgent, RolloutBuffer, onpolicy_views,
};
use super::run::{Metrics, RunOptions};
use super::task::Task;
use crate::nn::clip_grad_norm;
use crate::nn::{GradMode, MlpWorkspace, RmsProp, RmsPropVariant, StoreError, TensorStore};
use crate::rng::{self, Rng};

/// Which RMSprop A2C uses, as a config value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RmsPropKind {
    /// TensorFlow 1's `RMSPropOptimizer` (SB2's A2C; SB3's `RMSpropTFLike`): the square
    /// average starts at 1 and eps goes under the square root.
    Tf,
    /// `torch.optim.RMSprop` (SB3's A2C default): starts at 0, eps outside the root.
    Torch,
}

impl RmsPropKind {
    fn variant(self) -> RmsPropVariant {
        match self {
            RmsPropKind::Tf => RmsPropVariant::TfLike,
            RmsPropKind::Torch => RmsPropVariant::Torch,
        }
    }
}

/// A2C's hyperparameters. Defaults are Table I's A2C row (docs/algorithms.md#a2c).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct A2cConfig {
    /// Environment steps of the whole run (in whole rollouts: the last may run past it).
    pub total_steps: usize,
    /// Environments stepped in turn (SB's n_envs).
    pub n_envs: usize,
    /// Steps per environment between updates (the n of the n-step returns).
    pub n_steps: usize,
    /// Discount.
    pub gamma: f64,
    /// GAE's λ: 1 gives the plain n-step returns of SB2's A2C.
    pub gae_lambda: f64,
    /// RMSprop's learning rate.
    pub lr: f64,
    /// How the learning rate changes over the run.
    pub lr_schedule: LrSchedule,
    /// Which RMSprop.
    pub rmsprop: RmsPropKind,
    /// RMSprop's decay of the square average.
    pub rms_alpha: f64,
    /// RMSprop's epsilon.
    pub rms_eps: f64,
    /// Weight of the entropy bonus.
    pub ent_coef: f64,
    /// Weight of the value loss `mean((V - R)^2)`.
    pub vf_coef: f64,
    /// Clip of the joint gradient norm of all parameters.
    pub max_grad_norm: f64,
    /// Normalise the advantages of each rollout (SB3's normalize_advantage; SB2 never did).
    pub normalize_advantage: bool,
    /// VecNormalize on observations and returns (clipped at 10).
    pub normalize: bool,
    /// Hidden widths of the policy and of the separate value network (tanh).
    pub hidden: Vec<usize>,
    /// SB's orthogonal initialisation (else PyTorch's default).
    pub ortho_init: bool,
    /// Initial `log_std` of the Gaussian in the [-1, 1]-scaled action space.
    pub log_std_init: f64,
}

impl Default for A2cConfig {
    fn default() -> Self {
        Self::table1()
    }
}

onpolicy_views!(A2cConfig);

impl A2cConfig {
    /// Table I's A2C: the authors' zoo entry (16 envs, normalize, ent_coef 0) over SB2 A2C's
    /// defaults (n_steps 5, vf_coef 0.25, lr 7e-4 constant, RMSprop alpha 0.99 eps 1e-5,
    /// max_grad_norm 0.5, gamma 0.99), docs/algorithms.md#a2c.
    pub fn table1() -> Self {
        Self {
            total_steps: 2_000_000,
            n_envs: 16,
            n_steps: 5,
            gamma: 0.99,
            gae_lambda: 1.0,
            lr: 7e-4,
            lr_schedule: LrSchedule::Constant,
            rmsprop: RmsPropKind::Tf,
            rms_alpha: 0.99,
            rms_eps: 1e-5,
            ent_coef: 0.0,
            vf_coef: 0.25,
            max_grad_norm: 0.5,
            normalize_advantage: false,
            normalize: true,
            hidden: vec![64, 64],
            ortho_init: true,
            log_std_init: 0.0,
        }
    }

    /// rl-baselines3-zoo's `hyperparams/a2c.yml`, `Pendulum-v1` (tuned): normalize True,
    /// n_envs 8, n_timesteps 1e6, ent_coef 0, max_grad_norm 0.5, n_steps 8, gae_lambda 0.9,
    /// vf_coef 0.4, gamma 0.9, use_rms_prop True (torch RMSprop, alpha 0.99, eps 1e-5),
    /// normalize_advantage False, learning_rate lin_7e-4, use_sde True,
    /// policy_kwargs `dict(log_std_init=-2, ortho_init=False)`. gSDE is not implemented, and
    /// its log_std_init = -2 is the log-std of gSDE's noise *weights* (the action's std is that
    /// times the norm of 64 features, about 0.5-1 N m), not of the action: the plain Gaussian
    /// here starts at SB3's non-gSDE default instead, sigma = 1 N m (ln(1/2) scaled to [-1, 1]).
    pub fn pendulum() -> Self {
        Self {
            total_steps: 1_000_000,
            n_envs: 8,
            n_steps: 8,
            gamma: 0.9,
            gae_lambda: 0.9,
            lr: 7e-4,
            lr_schedule: LrSchedule::Linear,
            rmsprop: RmsPropKind::Torch,
            rms_alpha: 0.99,
            rms_eps: 1e-5,
            ent_coef: 0.0,
            vf_coef: 0.4,
            max_grad_norm: 0.5,
            normalize_advantage: false,
            normalize: true,
            hidden: vec![64, 64],
            ortho_init: false,
            log_std_init: -std::f64::consts::LN_2,
        }
    }

    /// Range checks; `section` is the config section name used in messages.
    pub fn validate(&self, section: &str) -> Result<(), String> {
        let c = Check(section);
        c.common(self.total_steps, &self.rollout(), &self.net())?;
        c.positive("lr", self.lr)?;
        c.unit("rms_alpha", self.rms_alpha, false)?;
        c.positive("rms_eps", self.rms_eps)?;
        c.non_negative("ent_coef", self.ent_coef)?;
        c.non_negative("vf_coef", self.vf_coef)?;
        c.positive("max_grad_norm", self.max_grad_norm)?;
        if self.normalize_advantage && self.n_envs * self.n_steps < 2 {
            return Err(format!(
                "{section}.normalize_advantage = true needs n_envs * n_steps >= 2"
            ));
        }
        Ok(())
    }
}

pub fn train(task: &Task, cfg: &A2cConfig, opts: &RunOptions, resume: bool) -> Result<Metrics> {
    let mut init = rng::stream(opts.seed, "network-initialisation");
    let mut agent = A2c::new(task.obs_dim(), 1, cfg, &mut init);
    onpolicy::train_on(task, &mut agent, &cfg.rollout(), opts, resume)
}

/// A2C: the actor-critic, its RMSprop optimisers, and the update.
#[derive(Clone, Debug)]
pub struct A2c {
    cfg: A2cConfig,
    ac: ActorCritic,
    pi_ws: MlpWorkspace,
    vf_ws: MlpWorkspace,
    pi_opt: RmsProp,
    log_std_opt: RmsProp,
    vf_opt: RmsProp,
    advantages: Vec<f32>,
    log_probs: Vec<f32>,
    grad_mean: Vec<f32>,
    grad_values: Vec<f32>,
}

impl A2c {
    pub fn new(obs_dim: usize, act_dim: usize, cfg: &A2cConfig, rng: &mut Rng) -> Self {
        let ac = ActorCritic::new(obs_dim, act_dim, &cfg.net(), cfg.n_envs, rng);
        let batch = cfg.n_envs * cfg.n_steps;
        let rms =
            |n: usize| RmsProp::new(n, cfg.lr, cfg.rms_alpha, cfg.rms_eps, cfg.rmsprop.variant());
        Self {
            pi_ws: ac.pi.workspace(batch),
            vf_ws: ac.vf.workspace(batch),
            pi_opt: rms(ac.pi.n_params()),
            log_std_opt: rms(act_dim),
            vf_opt: rms(ac.vf.n_params()),
            advantages: vec![0.0; batch],
            log_probs: vec![0.0; batch],
            grad_mean: vec![0.0; batch * act_dim],
            grad_values: vec![0.0; batch],
            ac,
            cfg: cfg.clone(),
        }
    }
}

impl OnPolicyAgent for A2c {
    fn name(&self) -> &'static str {
        "a2c"
    }

    fn stat_columns(&self) -> Vec<&'static str> {
        vec![
            "policy_loss",
            "value_loss",
            "entropy",
            "explained_variance",
            "lr",
        ]
    }

    fn actor_critic(&mut self) -> &mut ActorCritic {
        &mut self.ac
    }

    /// One gradient step on the whole rollout (SB2 A2C's `_train_step`).
    fn update(&mut self, r: &RolloutBuffer, _rng: &mut Rng, progress_remaining: f64) -> Vec<f64> {
        let lr = self.cfg.lr_schedule.at(self.cfg.lr, progress_remaining);
        for opt in [&mut self.pi_opt, &mut self.log_std_opt, &mut self.vf_opt] {
            opt.set_lr(lr);
        }
        let n = r.len();
        let inv_n = 1.0 / n as f64;
        let ac = &mut self.ac;
        self.advantages.copy_from_slice(&r.advantages);
        if self.cfg.normalize_advantage {
            super::onpolicy::normalize_advantages(&mut self.advantages);
        }

        // Policy gradient: L_pi = -mean(A log pi(a|s)) (Mnih et al. 2016, Algorithm S3).
        let mean = ac.pi.forward(&mut self.pi_ws, &r.obs);
        ac.dist
            .log_prob(mean, &ac.log_std, &r.actions, &mut self.log_probs);
        let mut policy_loss = 0.0;
        for k in 0..n {
            let a = self.advantages[k] as f64;
            policy_loss -= a * self.log_probs[k] as f64 * inv_n;
            self.log_probs[k] = (-a * inv_n) as f32; // now dL/d log pi
        }
        ac.log_std_grad.fill(0.0);
        ac.dist.log_prob_backward(
            (mean, &ac.log_std, &r.actions),
            &self.log_probs,
            &mut self.grad_mean,
            &mut ac.log_std_grad,
        );
        // Entropy bonus: d(-ent_coef H)/d log_std_i = -ent_coef.
        let entropy = ac.dist.entropy(&ac.log_std) as f64;
        for g in ac.log_std_grad.iter_mut() {
            *g -= self.cfg.ent_coef as f32;
        }
        ac.pi
            .backward(&mut self.pi_ws, &self.grad_mean, GradMode::Overwrite, None);

        // Value regression on the n-step returns: vf_coef * mean((V - R)^2).
        let values = ac.vf.forward(&mut self.vf_ws, &r.obs);
        let mut value_loss = 0.0;
        for k in 0..n {
            let diff = values[k] as f64 - r.returns[k] as f64;
            value_loss += diff * diff * inv_n;
            self.grad_values[k] = (self.cfg.vf_coef * 2.0 * diff * inv_n) as f32;
        }
        ac.vf.backward(
            &mut self.vf_ws,
            &self.grad_values,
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
        vec![policy_loss, value_loss, entropy, r.explained_variance(), lr]
    }

    fn save_to(&self, store: &mut TensorStore) {
        self.ac.save_to(store, "a2c");
        self.pi_opt.save_to(store, "a2c.policy.rmsprop");
        self.log_std_opt.save_to(store, "a2c.log_std.rmsprop");
        self.vf_opt.save_to(store, "a2c.value.rmsprop");
    }

    fn load_from(&mut self, store: &TensorStore) -> Result<(), StoreError> {
        self.ac.load_from(store, "a2c")?;
        self.pi_opt.load_from(store, "a2c.policy.rmsprop")?;
        self.log_std_opt.load_from(store, "a2c.log_std.rmsprop")?;
        self.vf_opt.load_from(store, "a2c.value.rmsprop")
    }
}
