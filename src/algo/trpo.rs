//! Trust Region Policy Optimization (Schulman et al. 2015, "Trust Region Policy
//! Optimization"), as Stable-Baselines 2's `trpo_mpi` that Table I ran:
//! Algo layer: imports `algo::onpolicy`, `algo::run`, `algo::task` and the layers below `algo`; no
//! other algorithm.
//!
//! 1. GAE(λ) advantages of one rollout, standardised over the whole batch;
//! 2. `g`, the gradient of the surrogate `mean(A pi/pi_old) + ent_coef H` at the old policy;
//! 3. the natural gradient `x = F^-1 g` by conjugate gradient (appendix C), where F is the
//!    Fisher information, the Hessian of the mean KL at the old policy, applied as
//!    `F v = J^T diag(1/sigma^2) J v` for the mean network (forward-mode `J v`, reverse-mode
//!    `J^T`) and `2 v` for the `log_std` block, on every `fvp_subsample`-th state, plus
//!    `cg_damping v`;
//! 4. the step `x / sqrt(x^T F x / (2 max_kl))`, which reaches the KL bound on the quadratic
//!    model, then a backtracking line search that accepts the first step whose mean KL is
//!    within `kl_accept_factor * max_kl` and whose surrogate did not get worse;
//! 5. the value function fitted separately by Adam on the λ-returns.
//!
//! Rollouts, normalisation and the loop are the shared ones (`onpolicy.rs`).

use anyhow::Result;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use super::onpolicy::{self, ActorCritic, Check, OnPolicyAgent, RolloutBuffer, onpolicy_views};
use super::onpolicy::{normalize_advantages, reset_permutation};
use super::run::{Metrics, RunOptions};
use super::task::Task;
use crate::nn::{Adam, GradMode, Mlp, MlpWorkspace, Real, StoreError, TensorStore};
use crate::rng::{self, Rng};

/// SB2's conjugate gradient stops once the squared residual is below this.
pub const CG_RESIDUAL_TOL: f64 = 1e-10;

/// TRPO's hyperparameters. Defaults are Table I's TRPO row (docs/algorithms.md#trpo).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrpoConfig {
    /// Environment steps of the whole run (in whole rollouts: the last may run past it).
    pub total_steps: usize,
    /// Environments stepped in turn (SB2 ran one per MPI worker, the zoo one worker).
    pub n_envs: usize,
    /// Steps per environment per rollout (SB2's timesteps_per_batch with one environment).
    pub n_steps: usize,
    /// Discount.
    pub gamma: f64,
    /// GAE's λ.
    pub gae_lambda: f64,
    /// The trust region: the bound on the mean KL(old || new) of a step.
    pub max_kl: f64,
    /// Conjugate-gradient iterations.
    pub cg_iters: usize,
    /// Added to the Fisher-vector product: `(F + cg_damping I) v`.
    pub cg_damping: f64,
    /// Weight of the entropy bonus in the surrogate (SB2's entcoeff).
    pub ent_coef: f64,
    /// Factor by which the line search shrinks the step (SB2: 0.5; sb3-contrib: 0.8).
    pub line_search_shrink: f64,
    /// Steps the line search tries before keeping the old policy.
    pub line_search_max_iter: usize,
    /// A step is accepted when its mean KL is at most this times max_kl (SB2: 1.5;
    /// sb3-contrib: 1).
    pub kl_accept_factor: f64,
    /// The Fisher-vector products use every n-th state of the rollout (SB2: 5, "see p40-42
    /// of John Schulman's thesis"; sb3-contrib: 1).
    pub fvp_subsample: usize,
    /// Epochs of value-function fitting per rollout.
    pub vf_iters: usize,
    /// Adam's learning rate for the value function.
    pub vf_stepsize: f64,
    /// Minibatch size of the value-function fit (a final partial batch is dropped, as SB2).
    pub vf_batch_size: usize,
    /// VecNormalize on observations and returns (clipped at 10).
    pub normalize: bool,
    /// Hidden widths of the policy and of the separate value network (tanh).
    pub hidden: Vec<usize>,
    /// SB's orthogonal initialisation (else PyTorch's default).
    pub ortho_init: bool,
    /// Initial `log_std` of the Gaussian in the [-1, 1]-scaled action space.
    pub log_std_init: f64,
}

impl Default for TrpoConfig {
    fn default() -> Self {
        Self::table1()
    }
}

onpolicy_views!(TrpoConfig);

impl TrpoConfig {
    /// Table I's TRPO: the authors' zoo entry (timesteps_per_batch 1024, γ 0.99, λ 0.9,
    /// max_kl 1.93e-4, entcoeff 0.01118, cg_damping 2.35e-5, vf_iters 10, vf_stepsize
    /// 4.28e-3) over SB2 trpo_mpi's defaults (cg_iters 10, backtracking by halves up to 10
    /// times accepting KL <= 1.5 max_kl, Fisher on every 5th state), one environment (the
    /// zoo ran one MPI worker), no normalisation. Value batch 64 as docs/algorithms.md#trpo says;
    /// SB2's trpo_mpi.py itself iterates the value fit in batches of 128.
    pub fn table1() -> Self {
        Self {
            total_steps: 2_000_000,
            n_envs: 1,
            n_steps: 1024,
            gamma: 0.99,
            gae_lambda: 0.9,
            max_kl: 1.93e-4,
            cg_iters: 10,
            cg_damping: 2.35e-5,
            ent_coef: 0.01118,
            line_search_shrink: 0.5,
            line_search_max_iter: 10,
            kl_accept_factor: 1.5,
            fvp_subsample: 5,
            vf_iters: 10,
            vf_stepsize: 4.28e-3,
            vf_batch_size: 64,
            normalize: false,
            hidden: vec![64, 64],
            ortho_init: true,
            log_std_init: 0.0,
        }
    }

    /// rl-baselines3-zoo's `hyperparams/trpo.yml`, `Pendulum-v1` (tuned): n_envs 2,
    /// n_timesteps 1e5, n_steps 1024, gamma 0.9, n_critic_updates 15, use_sde True,
    /// sde_sample_freq 4; sb3-contrib TRPO's defaults for the rest: learning_rate 1e-3 (the
    /// critic's Adam), batch_size 128, cg_max_steps 15, cg_damping 0.1, line search
    /// shrinking factor 0.8 for up to 10 steps accepting KL < target_kl = 0.01,
    /// gae_lambda 0.95, no entropy bonus, sub_sampling_factor 1, orthogonal init,
    /// log_std_init 0 (sigma = 1 N m, ln(1/2) scaled to [-1, 1]). gSDE is not implemented.
    pub fn pendulum() -> Self {
        Self {
            // The zoo trains 1e5 steps (with gSDE); without gSDE the validation budget is
            // 3e5 (docs/algorithms.md#pendulum-validation: >= -250 after 300k steps).
            total_steps: 300_000,
            n_envs: 2,
            n_steps: 1024,
            gamma: 0.9,
            gae_lambda: 0.95,
            max_kl: 0.01,
            cg_iters: 15,
            cg_damping: 0.1,
            ent_coef: 0.0,
            line_search_shrink: 0.8,
            line_search_max_iter: 10,
            kl_accept_factor: 1.0,
            fvp_subsample: 1,
            vf_iters: 15,
            vf_stepsize: 1e-3,
            vf_batch_size: 128,
            normalize: false,
            hidden: vec![64, 64],
            ortho_init: true,
            log_std_init: -std::f64::consts::LN_2,
        }
    }

    /// Range checks; `section` is the config section name used in messages.
    pub fn validate(&self, section: &str) -> Result<(), String> {
        let c = Check(section);
        c.common(self.total_steps, &self.rollout(), &self.net())?;
        c.positive("max_kl", self.max_kl)?;
        c.at_least_one("cg_iters", self.cg_iters)?;
        c.non_negative("cg_damping", self.cg_damping)?;
        c.non_negative("ent_coef", self.ent_coef)?;
        if !(self.line_search_shrink > 0.0 && self.line_search_shrink < 1.0) {
            return Err(format!(
                "{section}.line_search_shrink = {}, expected a value in (0, 1)",
                self.line_search_shrink
            ));
        }
        c.at_least_one("line_search_max_iter", self.line_search_max_iter)?;
        c.positive("kl_accept_factor", self.kl_accept_factor)?;
        c.at_least_one("fvp_subsample", self.fvp_subsample)?;
        c.at_least_one("vf_iters", self.vf_iters)?;
        c.positive("vf_stepsize", self.vf_stepsize)?;
        c.at_least_one("vf_batch_size", self.vf_batch_size)?;
        let batch = self.n_envs * self.n_steps;
        if self.vf_batch_size > batch {
            return Err(format!(
                "{section}.vf_batch_size = {}, expected at most n_envs * n_steps = {batch}",
                self.vf_batch_size
            ));
        }
        if batch < 2 {
            return Err(format!(
                "{section}: n_envs * n_steps = {batch}, expected at least 2 (advantages are \
                 standardised over the batch)"
            ));
        }
        Ok(())
    }
}

pub fn train(task: &Task, cfg: &TrpoConfig, opts: &RunOptions, resume: bool) -> Result<Metrics> {
    let mut init = rng::stream(opts.seed, "network-initialisation");
    let mut agent = Trpo::new(task.obs_dim(), 1, cfg, &mut init);
    onpolicy::train_on(task, &mut agent, &cfg.rollout(), opts, resume)
}

// ---------------------------------------------------------------------------------------------
// The natural gradient
// ---------------------------------------------------------------------------------------------

/// `(F + damping I) v` for the policy's parameters `[pi params, log_std]` on the rows of `obs`.
///
/// F is the Hessian of the mean `KL(pi_old || pi)` at `pi = pi_old`: for the Gaussian head it
/// is `diag(1/sigma^2)` in the mean and `2` in each `log_std` (no cross terms), so through the
/// mean network it is `(1/m) J^T diag(1/sigma^2) J` with `J = d mean / d params`. `jv` is
/// scratch (`rows x act_dim`); `pi`'s gradient buffer is overwritten.
#[allow(clippy::too_many_arguments)]
pub fn fisher_vector_product<T: Real>(
    pi: &mut Mlp<T>,
    ws: &mut MlpWorkspace<T>,
    obs: &[T],
    log_std: &[T],
    v: &[T],
    damping: f64,
    jv: &mut [T],
    out: &mut [T],
) {
    let np = pi.n_params();
    let d = log_std.len();
    let (v_net, v_log_std) = v.split_at(np);
    let tangent = pi.jvp(ws, obs, v_net);
    let rows = tangent.len() / d;
    let inv_m = 1.0 / rows as f64;
    for (k, (j, &t)) in jv.iter_mut().zip(tangent).enumerate() {
        let inv_var = (-2.0 * log_std[k % d].to_f64()).exp();
        *j = T::from_f64(t.to_f64() * inv_var * inv_m);
    }
    pi.backward(ws, &jv[..rows * d], GradMode::Overwrite, None);
    let damping = T::from_f64(damping);
    for ((o, &g), &vi) in out[..np].iter_mut().zip(pi.grads()).zip(v_net) {
        *o = g + damping * vi;
    }
    let two = T::from_f64(2.0);
    for (o, &vi) in out[np..np + d].iter_mut().zip(v_log_std) {
        *o = two * vi + damping * vi;
    }
}

fn dot<T: Real>(a: &[T], b: &[T]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| x.to_f64() * y.to_f64())
        .sum()
}

/// Solves `A x = b` for a symmetric positive-definite `A` given as `fvp(v, A v)`, by at most
/// `iters` conjugate-gradient iterations from `x = 0` (SB2's `conjugate_gradient`, after
/// Demmel p. 312). `r`, `p`, `z` are scratch of `b`'s length. Returns the iterations done.
pub fn conjugate_gradient<T: Real>(
    mut fvp: impl FnMut(&[T], &mut [T]),
    b: &[T],
    iters: usize,
    x: &mut [T],
    (r, p, z): (&mut [T], &mut [T], &mut [T]),
) -> usize {
    x.fill(T::ZERO);
    r.copy_from_slice(b);
    p.copy_from_slice(b);
    let mut r_dot_r = dot(r, r);
    for i in 0..iters {
        fvp(p, z);
        let alpha = r_dot_r / dot(p, z);
        let a = T::from_f64(alpha);
        for ((xi, ri), (&pi, &zi)) in x.iter_mut().zip(r.iter_mut()).zip(p.iter().zip(z.iter())) {
            *xi += a * pi;
            *ri -= a * zi;
        }
        let new_r_dot_r = dot(r, r);
        let mu = T::from_f64(new_r_dot_r / r_dot_r);
        for (pi, &ri) in p.iter_mut().zip(r.iter()) {
            *pi = ri + mu * *pi;
        }
        r_dot_r = new_r_dot_r;
        if r_dot_r < CG_RESIDUAL_TOL {
            return i + 1;
        }
    }
    iters
}

// ---------------------------------------------------------------------------------------------
// The learner
// ---------------------------------------------------------------------------------------------

/// Preallocated buffers: the update does not allocate.
#[derive(Clone, Debug)]
struct Scratch {
    advantages: Vec<f32>,
    old_mean: Vec<f32>,
    old_log_std: Vec<f32>,
    old_log_probs: Vec<f32>,
    log_probs: Vec<f32>,
    kl: Vec<f32>,
    grad_mean: Vec<f32>,
    /// The subsampled states of the Fisher-vector products.
    sub_obs: Vec<f32>,
    jv: Vec<f32>,
    /// Vectors over `[pi params, log_std]`.
    g: Vec<f32>,
    x: Vec<f32>,
    r: Vec<f32>,
    p: Vec<f32>,
    z: Vec<f32>,
    theta_old: Vec<f32>,
    full_step: Vec<f32>,
    /// The value fit's shuffled rows and minibatch.
    indices: Vec<usize>,
    mb_obs: Vec<f32>,
    mb_returns: Vec<f32>,
    grad_values: Vec<f32>,
}

/// What one TRPO update did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrpoStep {
    /// Surrogate improvement of the accepted step (0 if none).
    pub surrogate_gain: f64,
    /// Its mean KL(old || new) (0 if none).
    pub kl: f64,
    /// Fraction of the full natural step taken (0 if the line search failed).
    pub step_fraction: f64,
    /// Conjugate-gradient iterations.
    pub cg_iters: usize,
}

/// TRPO: the actor-critic, the value function's Adam, and the update.
#[derive(Clone, Debug)]
pub struct Trpo {
    cfg: TrpoConfig,
    ac: ActorCritic,
    pi_ws: MlpWorkspace,
    sub_ws: MlpWorkspace,
    vf_ws: MlpWorkspace,
    vf_opt: Adam,
    s: Scratch,
}

impl Trpo {
    pub fn new(obs_dim: usize, act_dim: usize, cfg: &TrpoConfig, rng: &mut Rng) -> Self {
        let ac = ActorCritic::new(obs_dim, act_dim, &cfg.net(), cfg.n_envs, rng);
        let batch = cfg.n_envs * cfg.n_steps;
        let sub = batch.div_ceil(cfg.fvp_subsample);
        let n = ac.pi.n_params() + act_dim;
        let vb = cfg.vf_batch_size;
        Self {
            pi_ws: ac.pi.workspace(batch),
            sub_ws: ac.pi.workspace(sub),
            vf_ws: ac.vf.workspace(vb),
            vf_opt: Adam::new(ac.vf.n_params(), cfg.vf_stepsize),
            s: Scratch {
                advantages: vec![0.0; batch],
                old_mean: vec![0.0; batch * act_dim],
                old_log_std: vec![0.0; act_dim],
                old_log_probs: vec![0.0; batch],
                log_probs: vec![0.0; batch],
                kl: vec![0.0; batch],
                grad_mean: vec![0.0; batch * act_dim],
                sub_obs: vec![0.0; sub * obs_dim],
                jv: vec![0.0; sub * act_dim],
                g: vec![0.0; n],
                x: vec![0.0; n],
                r: vec![0.0; n],
                p: vec![0.0; n],
                z: vec![0.0; n],
                theta_old: vec![0.0; n],
                full_step: vec![0.0; n],
                indices: (0..batch).collect(),
                mb_obs: vec![0.0; vb * obs_dim],
                mb_returns: vec![0.0; vb],
                grad_values: vec![0.0; vb],
            },
            ac,
            cfg: cfg.clone(),
        }
    }

    pub fn actor_critic_ref(&self) -> &ActorCritic {
        &self.ac
    }

    /// `theta = theta_old + scale * full_step` into the policy network and `log_std`.
    fn set_policy(&mut self, scale: f32) {
        let np = self.ac.pi.n_params();
        let s = &self.s;
        for ((p, &t), &f) in self
            .ac
            .pi
            .params_mut()
            .iter_mut()
            .zip(&s.theta_old[..np])
            .zip(&s.full_step[..np])
        {
            *p = t + scale * f;
        }
        for ((p, &t), &f) in self
            .ac
            .log_std
            .iter_mut()
            .zip(&s.theta_old[np..])
            .zip(&s.full_step[np..])
        {
            *p = t + scale * f;
        }
    }

    /// The surrogate `mean(A exp(log pi - log pi_old)) + ent_coef H` and the mean
    /// `KL(old || current)` of the current policy on the whole rollout.
    fn surrogate_and_kl(&mut self, r: &RolloutBuffer) -> (f64, f64) {
        let ac = &mut self.ac;
        let s = &mut self.s;
        let n = r.len();
        let mean = ac.pi.forward(&mut self.pi_ws, &r.obs);
        ac.dist
            .log_prob(mean, &ac.log_std, &r.actions, &mut s.log_probs);
        ac.dist.kl(
            (&s.old_mean, &s.old_log_std),
            (mean, &ac.log_std),
            &mut s.kl,
        );
        let surr = (0..n)
            .map(|k| s.advantages[k] as f64 * ((s.log_probs[k] - s.old_log_probs[k]) as f64).exp())
            .sum::<f64>()
            / n as f64;
        let kl = s.kl.iter().map(|&k| k as f64).sum::<f64>() / n as f64;
        (
            surr + self.cfg.ent_coef * ac.dist.entropy(&ac.log_std) as f64,
            kl,
        )
    }

    /// The policy step: natural gradient and line search (steps 2-4 of the module docs).
    pub fn policy_step(&mut self, r: &RolloutBuffer) -> TrpoStep {
        let n = r.len();
        let (o, d) = (r.obs_dim, r.act_dim);
        let np = self.ac.pi.n_params();
        self.s.advantages.copy_from_slice(&r.advantages);
        normalize_advantages(&mut self.s.advantages);

        // The old policy: pi_old is the current one, evaluated on the whole batch.
        {
            let ac = &mut self.ac;
            let s = &mut self.s;
            let mean = ac.pi.forward(&mut self.pi_ws, &r.obs);
            s.old_mean.copy_from_slice(mean);
            s.old_log_std.copy_from_slice(&ac.log_std);
            ac.dist
                .log_prob(mean, &ac.log_std, &r.actions, &mut s.old_log_probs);
            // g = d/dtheta [mean(A pi/pi_old) + ent_coef H] at pi_old, where d ratio/d log pi = 1.
            let inv_n = 1.0 / n as f64;
            for k in 0..n {
                s.log_probs[k] = (s.advantages[k] as f64 * inv_n) as f32;
            }
            ac.log_std_grad.fill(0.0);
            ac.dist.log_prob_backward(
                (mean, &ac.log_std, &r.actions),
                &s.log_probs,
                &mut s.grad_mean,
                &mut ac.log_std_grad,
            );
            for g in ac.log_std_grad.iter_mut() {
                *g += self.cfg.ent_coef as f32;
            }
            ac.pi
                .backward(&mut self.pi_ws, &s.grad_mean, GradMode::Overwrite, None);
            s.g[..np].copy_from_slice(ac.pi.grads());
            s.g[np..].copy_from_slice(&ac.log_std_grad);
            s.theta_old[..np].copy_from_slice(ac.pi.params());
            s.theta_old[np..].copy_from_slice(&ac.log_std);
        }
        let none = TrpoStep {
            surrogate_gain: 0.0,
            kl: 0.0,
            step_fraction: 0.0,
            cg_iters: 0,
        };
        // SB2: `if np.allclose(g, 0): "Got zero gradient. not updating"`.
        if self.s.g.iter().all(|&g| g.abs() <= 1e-8) {
            return none;
        }

        // x = F^-1 g by conjugate gradient on the subsampled states.
        let k = self.cfg.fvp_subsample;
        let m = n.div_ceil(k);
        for (row, src) in (0..n).step_by(k).enumerate() {
            self.s.sub_obs[row * o..(row + 1) * o].copy_from_slice(&r.obs[src * o..(src + 1) * o]);
        }
        let damping = self.cfg.cg_damping;
        let (pi, log_std) = (&mut self.ac.pi, &self.ac.log_std);
        let sub_ws = &mut self.sub_ws;
        let Scratch {
            sub_obs,
            jv,
            g,
            x,
            r: res,
            p,
            z,
            full_step,
            ..
        } = &mut self.s;
        let sub_obs = &sub_obs[..m * o];
        let jv = &mut jv[..m * d];
        let mut fvp = |v: &[f32], out: &mut [f32]| {
            fisher_vector_product(pi, sub_ws, sub_obs, log_std, v, damping, jv, out);
        };
        let cg_iters = conjugate_gradient(&mut fvp, g, self.cfg.cg_iters, x, (res, p, z));
        // Scale to the trust region: 1/2 s^T F s = max_kl (SB2: lm = sqrt(shs / max_kl)).
        fvp(x, z);
        let shs = 0.5 * dot(x, z);
        let lagrange = (shs.abs() / self.cfg.max_kl).sqrt();
        for (f, &xi) in full_step.iter_mut().zip(x.iter()) {
            *f = (xi as f64 / lagrange) as f32;
        }

        // Backtracking line search.
        let surr_before = {
            let mean_adv = self.s.advantages.iter().map(|&a| a as f64).sum::<f64>() / n as f64;
            mean_adv + self.cfg.ent_coef * self.ac.dist.entropy(&self.ac.log_std) as f64
        };
        let mut fraction = 1.0f64;
        for _ in 0..self.cfg.line_search_max_iter {
            self.set_policy(fraction as f32);
            let (surr, kl) = self.surrogate_and_kl(r);
            let improve = surr - surr_before;
            let ok = surr.is_finite()
                && kl.is_finite()
                && kl <= self.cfg.kl_accept_factor * self.cfg.max_kl
                && improve >= 0.0;
            if ok {
                return TrpoStep {
                    surrogate_gain: improve,
                    kl,
                    step_fraction: fraction,
                    cg_iters,
                };
            }
            fraction *= self.cfg.line_search_shrink;
        }
        // "couldn't compute a good step": keep the old policy.
        self.set_policy(0.0);
        TrpoStep { cg_iters, ..none }
    }

    /// Fits V to the λ-returns: `vf_iters` epochs of shuffled minibatches, Adam on
    /// `mean((V - R)^2)` (SB2's `vferr`). Returns the mean loss.
    fn value_step(&mut self, r: &RolloutBuffer, rng: &mut Rng) -> f64 {
        let o = r.obs_dim;
        let b = self.cfg.vf_batch_size;
        let s = &mut self.s;
        let (mut sum, mut count) = (0.0, 0.0);
        for _ in 0..self.cfg.vf_iters {
            reset_permutation(&mut s.indices);
            s.indices.shuffle(rng);
            for chunk in s.indices.chunks_exact(b) {
                for (row, &k) in chunk.iter().enumerate() {
                    s.mb_obs[row * o..(row + 1) * o].copy_from_slice(&r.obs[k * o..(k + 1) * o]);
                    s.mb_returns[row] = r.returns[k];
                }
                let v = self.ac.vf.forward(&mut self.vf_ws, &s.mb_obs);
                let mut loss = 0.0;
                for row in 0..b {
                    let diff = v[row] as f64 - s.mb_returns[row] as f64;
                    loss += diff * diff / b as f64;
                    s.grad_values[row] = (2.0 * diff / b as f64) as f32;
                }
                self.ac
                    .vf
                    .backward(&mut self.vf_ws, &s.grad_values, GradMode::Overwrite, None);
                let (p, g) = self.ac.vf.params_and_grads_mut();
                self.vf_opt.step(p, g);
                sum += loss;
                count += 1.0;
            }
        }
        sum / count
    }
}

impl OnPolicyAgent for Trpo {
    fn name(&self) -> &'static str {
        "trpo"
    }

    fn stat_columns(&self) -> Vec<&'static str> {
        vec![
            "surrogate_gain",
            "kl",
            "step_fraction",
            "entropy",
            "value_loss",
            "explained_variance",
        ]
    }

    fn actor_critic(&mut self) -> &mut ActorCritic {
        &mut self.ac
    }

    /// The policy step, then the value fit (SB2 trpo_mpi's order).
    fn update(&mut self, r: &RolloutBuffer, rng: &mut Rng, _progress_remaining: f64) -> Vec<f64> {
        let explained_variance = r.explained_variance();
        let step = self.policy_step(r);
        let value_loss = self.value_step(r, rng);
        vec![
            step.surrogate_gain,
            step.kl,
            step.step_fraction,
            self.ac.dist.entropy(&self.ac.log_std) as f64,
            value_loss,
            explained_variance,
        ]
    }

    fn save_to(&self, store: &mut TensorStore) {
        self.ac.save_to(store, "trpo");
        self.vf_opt.save_to(store, "trpo.value.adam");
    }

    fn load_from(&mut self, store: &TensorStore) -> Result<(), StoreError> {
        self.ac.load_from(store, "trpo")?;
        self.vf_opt.load_from(store, "trpo.value.adam")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{Activation, DiagGaussian};
    use nalgebra::{DMatrix, DVector};
    use rand_distr::{Distribution, StandardNormal};

    fn normals(rng: &mut Rng, n: usize) -> Vec<f64> {
        (0..n).map(|_| StandardNormal.sample(rng)).collect()
    }

    /// A tiny policy in f64: 3 inputs, 4 tanh units, 2 action dims, and 5 states.
    fn tiny() -> (Mlp<f64>, Vec<f64>, Vec<f64>) {
        let mut rng = rng::seeded(11);
        let pi = Mlp::<f64>::new(&[3, 4, 2], Activation::Tanh, &mut rng);
        let obs = normals(&mut rng, 5 * 3);
        (pi, vec![0.1, -0.4], obs)
    }

    /// `d/dtheta mean_k KL(old_k || pi_theta(s_k))` with `old` fixed.
    fn kl_gradient(
        pi: &mut Mlp<f64>,
        theta: &[f64],
        old: (&[f64], &[f64]),
        obs: &[f64],
    ) -> Vec<f64> {
        let np = pi.n_params();
        pi.params_mut().copy_from_slice(&theta[..np]);
        let log_std = &theta[np..];
        let mut ws = pi.workspace(5);
        let mean = pi.forward(&mut ws, obs).to_vec();
        let dist = DiagGaussian::new(2);
        let (mut gm, mut gl) = (vec![0.0; mean.len()], vec![0.0; 2]);
        dist.kl_backward(old, (&mean, log_std), &[0.2; 5], &mut gm, &mut gl);
        pi.backward(&mut ws, &gm, GradMode::Overwrite, None);
        let mut g = pi.grads().to_vec();
        g.extend(gl);
        g
    }

    #[test]
    fn the_fisher_vector_product_is_the_hessian_of_the_mean_kl() {
        let (mut pi, log_std, obs) = tiny();
        let np = pi.n_params();
        let mut ws = pi.workspace(5);
        let old_mean = pi.forward(&mut ws, &obs).to_vec();
        let mut theta = pi.params().to_vec();
        theta.extend(&log_std);
        let v = normals(&mut rng::seeded(2), np + 2);
        let (mut jv, mut fv) = (vec![0.0; 10], vec![0.0; np + 2]);
        fisher_vector_product(&mut pi, &mut ws, &obs, &log_std, &v, 0.0, &mut jv, &mut fv);
        let h = 1e-5;
        let at = |s: f64| {
            let t: Vec<f64> = theta.iter().zip(&v).map(|(t, v)| t + s * v).collect();
            kl_gradient(&mut pi.clone(), &t, (&old_mean, &log_std), &obs)
        };
        let (plus, minus) = (at(h), at(-h));
        for j in 0..np + 2 {
            let hv = (plus[j] - minus[j]) / (2.0 * h);
            assert!(
                (hv - fv[j]).abs() < 1e-7 * (1.0 + hv.abs()),
                "component {j}: {hv} vs {}",
                fv[j]
            );
        }
    }

    #[test]
    fn conjugate_gradient_solves_the_dense_fisher_system() {
        let (mut pi, log_std, obs) = tiny();
        let n = pi.n_params() + 2;
        let damping = 1e-2;
        let mut ws = pi.workspace(5);
        let mut jv = vec![0.0; 10];
        let mut fvp = |v: &[f64], out: &mut [f64]| {
            fisher_vector_product(&mut pi, &mut ws, &obs, &log_std, v, damping, &mut jv, out);
        };
        // F column by column.
        let mut f = DMatrix::<f64>::zeros(n, n);
        let (mut e, mut col) = (vec![0.0; n], vec![0.0; n]);
        for j in 0..n {
            e.fill(0.0);
            e[j] = 1.0;
            fvp(&e, &mut col);
            f.set_column(j, &DVector::from_column_slice(&col));
        }
        assert!((&f - f.transpose()).abs().max() < 1e-12, "F is symmetric");
        let g = normals(&mut rng::seeded(4), n);
        let want = f
            .clone()
            .cholesky()
            .expect("F + damping is positive definite")
            .solve(&DVector::from_column_slice(&g));
        let (mut x, mut r, mut p, mut z) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let iters = conjugate_gradient(&mut fvp, &g, 4 * n, &mut x, (&mut r, &mut p, &mut z));
        assert!(iters < 4 * n, "converged to the residual tolerance");
        let err = (DVector::from_column_slice(&x) - &want).norm() / want.norm();
        assert!(err < 1e-4, "relative error {err}");
        // With fewer iterations (10, as Table I) CG still descends the quadratic model.
        let q = |x: &[f64]| {
            let xv = DVector::from_column_slice(x);
            0.5 * xv.dot(&(&f * &xv)) - xv.dot(&DVector::from_column_slice(&g))
        };
        conjugate_gradient(&mut fvp, &g, 10, &mut x, (&mut r, &mut p, &mut z));
        assert!(q(&x) < 0.0 && q(&x) >= q(want.as_slice()) - 1e-12);
    }

    /// A Trpo learner and a synthetic rollout of 128 rows from its own policy.
    fn learner_and_rollout(cfg: &TrpoConfig) -> (Trpo, RolloutBuffer) {
        let mut rng = rng::seeded(8);
        let mut t = Trpo::new(3, 1, cfg, &mut rng);
        let mut r = RolloutBuffer::new(cfg.n_steps, cfg.n_envs, 3, 1);
        for k in 0..r.len() {
            let obs: Vec<f32> = normals(&mut rng, 3).iter().map(|&x| x as f32).collect();
            r.obs[k * 3..k * 3 + 3].copy_from_slice(&obs);
        }
        for k in 0..r.len() {
            let (mut a, mut v, mut lp) = ([0.0f32], [0.0f32], [0.0f32]);
            t.ac.act(&r.obs[k * 3..k * 3 + 3], &mut rng, &mut a, &mut v, &mut lp);
            r.actions[k] = a[0];
            r.values[k] = v[0];
            r.log_probs[k] = lp[0];
            // Advantage: better where the action is larger (a learnable direction).
            r.advantages[k] = a[0] + 0.1 * normals(&mut rng, 1)[0] as f32;
            r.returns[k] = r.values[k] + r.advantages[k];
        }
        (t, r)
    }

    fn tiny_cfg() -> TrpoConfig {
        TrpoConfig {
            n_envs: 1,
            n_steps: 128,
            hidden: vec![8],
            ..TrpoConfig::table1()
        }
    }

    fn mean_kl(before: &ActorCritic, after: &ActorCritic, obs: &[f32]) -> f64 {
        let n = obs.len() / 3;
        let (mut ws0, mut ws1) = (before.pi.workspace(n), after.pi.workspace(n));
        let m0 = before.pi.forward(&mut ws0, obs);
        let m1 = after.pi.forward(&mut ws1, obs);
        let mut kl = vec![0.0f32; n];
        before
            .dist
            .kl((m0, &before.log_std), (m1, &after.log_std), &mut kl);
        kl.iter().map(|&k| k as f64).sum::<f64>() / n as f64
    }

    #[test]
    fn the_line_search_respects_max_kl() {
        for max_kl in [1.93e-4, 1e-2, 0.5] {
            let cfg = TrpoConfig {
                max_kl,
                ..tiny_cfg()
            };
            let (mut t, r) = learner_and_rollout(&cfg);
            let before = t.actor_critic_ref().clone();
            let step = t.policy_step(&r);
            let kl = mean_kl(&before, t.actor_critic_ref(), &r.obs);
            assert!(step.step_fraction > 0.0, "max_kl {max_kl}: a step is found");
            assert!(
                kl <= 1.5 * max_kl * (1.0 + 1e-4),
                "max_kl {max_kl}: KL {kl}"
            );
            assert!(
                (kl - step.kl).abs() <= 1e-3 * kl + 1e-9,
                "{kl} vs reported {}",
                step.kl
            );
            assert!(step.surrogate_gain >= 0.0);
            if max_kl < 0.01 && step.step_fraction == 1.0 {
                // The full natural step reaches the bound of the quadratic model.
                assert!(
                    kl > 0.5 * max_kl,
                    "KL {kl} of a full step for max_kl {max_kl}"
                );
            }
        }
    }

    #[test]
    fn a_failed_line_search_keeps_the_old_policy() {
        let cfg = TrpoConfig {
            kl_accept_factor: 1e-12,
            ..tiny_cfg()
        };
        let (mut t, r) = learner_and_rollout(&cfg);
        let before = t.actor_critic_ref().clone();
        let step = t.policy_step(&r);
        assert_eq!(step.step_fraction, 0.0);
        assert_eq!(t.actor_critic_ref().pi.params(), before.pi.params());
        assert_eq!(t.actor_critic_ref().log_std, before.log_std);
    }

    #[test]
    fn presets_validate() {
        TrpoConfig::table1().validate("trpo").expect("table 1");
        TrpoConfig::pendulum()
            .validate("trpo_pendulum")
            .expect("pendulum");
    }
}
