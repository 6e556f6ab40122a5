//! Action distributions: SAC's tanh-squashed Gaussian, whose parameters are a network's
//! output, and the on-policy baselines' diagonal Gaussian with a state-independent `log_std`.
//! Ground layer (`nn`): imports only `rng`, `io` and the rest of `nn`.

use super::real::Real;

/// SAC's log-std clamp (SPEC §4, and SB/CleanRL): `log_std` in [-20, 2].
pub const LOG_STD_MIN: f64 = -20.0;
pub const LOG_STD_MAX: f64 = 2.0;

/// `ln(2 pi) / 2`, the per-dimension constant of a Normal log-density.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// The tanh-squashed Gaussian of SAC (Haarnoja et al. 2018, appendix C):
///
/// ```text
/// head row = [mu_0 .. mu_{d-1}, log_std_0 .. log_std_{d-1}]   (the policy MLP's output)
/// sigma = exp(clamp(log_std, -20, 2)),  u = mu + sigma * eps,  a = tanh(u)
/// log pi(a|s) = sum_i [ log N(u_i; mu_i, sigma_i) - log(1 - tanh(u_i)^2) ]
/// ```
///
/// `a` is in [-1, 1]; scaling to the torque limit (SPEC §4: 25 a) is the caller's, and so is
/// the constant `-d ln 25` it would add to the log-probability. The gradients are the
/// reparameterised ones (`eps` held fixed), i.e. what autograd gives through `rsample`.
#[derive(Clone, Debug)]
pub struct SquashedGaussian<T: Real = f32> {
    action_dim: usize,
    max_batch: usize,
    /// Rows in the last forward.
    batch: usize,
    eps: Vec<T>,
    sigma: Vec<T>,
    /// Whether `log_std` was inside the clamp range (else its gradient is zero).
    log_std_free: Vec<bool>,
    action: Vec<T>,
    log_prob: Vec<T>,
}

impl<T: Real> SquashedGaussian<T> {
    /// Buffers for batches of up to `max_batch` rows.
    pub fn new(action_dim: usize, max_batch: usize) -> Self {
        let n = action_dim * max_batch;
        Self {
            action_dim,
            max_batch,
            batch: 0,
            eps: vec![T::ZERO; n],
            sigma: vec![T::ZERO; n],
            log_std_free: vec![false; n],
            action: vec![T::ZERO; n],
            log_prob: vec![T::ZERO; max_batch],
        }
    }

    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// The network outputs per sample this head reads: `mu` and `log_std` per action dim.
    pub fn head_dim(&self) -> usize {
        2 * self.action_dim
    }

    /// Samples `a = tanh(mu + sigma eps)` for each row of `head` (`batch x 2d`) with the given
    /// standard-normal noise `eps` (`batch x d`; zeros give the deterministic action
    /// `tanh(mu)`), and its log-probability. Returns `(actions [batch x d], log_probs [batch])`
    /// and keeps what [`SquashedGaussian::backward`] needs.
    pub fn forward(&mut self, head: &[T], eps: &[T]) -> (&[T], &[T]) {
        let d = self.action_dim;
        assert!(
            head.len().is_multiple_of(2 * d),
            "head has {} values, not rows of {}",
            head.len(),
            2 * d
        );
        let batch = head.len() / (2 * d);
        assert!(
            batch <= self.max_batch,
            "batch {batch} exceeds max batch {}",
            self.max_batch
        );
        assert_eq!(eps.len(), batch * d, "eps must be batch x action_dim");
        self.batch = batch;
        self.eps[..batch * d].copy_from_slice(eps);
        let (lo, hi) = (T::from_f64(LOG_STD_MIN), T::from_f64(LOG_STD_MAX));
        let (half, two, ln2) = (
            T::from_f64(0.5),
            T::from_f64(2.0),
            T::from_f64(std::f64::consts::LN_2),
        );
        let half_ln_2pi = T::from_f64(HALF_LN_2PI);
        for b in 0..batch {
            let (mu, log_std) = head[b * 2 * d..(b + 1) * 2 * d].split_at(d);
            let mut log_prob = T::ZERO;
            for i in 0..d {
                let k = b * d + i;
                let s = log_std[i].max(lo).min(hi);
                self.log_std_free[k] = log_std[i] >= lo && log_std[i] <= hi;
                let sigma = s.exp();
                let e = eps[k];
                let u = mu[i] + sigma * e;
                self.sigma[k] = sigma;
                self.action[k] = u.tanh();
                // log N(u; mu, sigma) with (u - mu) / sigma = eps exactly, minus the tanh
                // Jacobian log(1 - tanh(u)^2) = 2 (ln 2 - u - softplus(-2u)), which stays
                // finite where 1 - tanh(u)^2 rounds to 0 (SB3/CleanRL use the same form).
                let log_normal = -half * e * e - s - half_ln_2pi;
                let log_det = two * (ln2 - u - (-two * u).softplus());
                log_prob += log_normal - log_det;
            }
            self.log_prob[b] = log_prob;
        }
        (&self.action[..batch * d], &self.log_prob[..batch])
    }

    /// Actions of the last forward (`batch x d`).
    pub fn action(&self) -> &[T] {
        &self.action[..self.batch * self.action_dim]
    }

    /// Log-probabilities of the last forward (`batch`).
    pub fn log_prob(&self) -> &[T] {
        &self.log_prob[..self.batch]
    }

    /// The deterministic (evaluation) action `tanh(mu)` of each row of `head`, without
    /// touching the training buffers.
    pub fn mean_action(&self, head: &[T], action: &mut [T]) {
        let d = self.action_dim;
        for (row, a) in head.chunks_exact(2 * d).zip(action.chunks_exact_mut(d)) {
            for (a_i, &mu_i) in a.iter_mut().zip(&row[..d]) {
                *a_i = mu_i.tanh();
            }
        }
    }

    /// Given `dL/da` (`batch x d`) and `dL/d log pi` (`batch`) for the last forward, writes
    /// `dL/d head` (`batch x 2d`) through both paths, action and log-probability:
    ///
    /// ```text
    /// dL/du_i      = dL/da_i (1 - a_i^2) + dL/dlogp * 2 a_i     (d/du of -log(1 - tanh^2) = 2 tanh)
    /// dL/dmu_i     = dL/du_i                                     (log N(u; mu, sigma) is const in mu
    /// dL/dlogstd_i = dL/du_i sigma_i eps_i - dL/dlogp             given eps, and -log_std in log_std)
    /// ```
    /// and zero for a `log_std` outside the clamp.
    pub fn backward(&self, grad_action: &[T], grad_log_prob: &[T], grad_head: &mut [T]) {
        let (d, batch) = (self.action_dim, self.batch);
        assert_eq!(
            grad_action.len(),
            batch * d,
            "grad_action must be batch x action_dim"
        );
        assert_eq!(
            grad_log_prob.len(),
            batch,
            "grad_log_prob must have one value per row"
        );
        assert_eq!(
            grad_head.len(),
            batch * 2 * d,
            "grad_head must be batch x 2 action_dim"
        );
        let two = T::from_f64(2.0);
        for b in 0..batch {
            let (grad_mu, grad_log_std) = grad_head[b * 2 * d..(b + 1) * 2 * d].split_at_mut(d);
            let g_logp = grad_log_prob[b];
            for i in 0..d {
                let k = b * d + i;
                let a = self.action[k];
                let grad_u = grad_action[k] * (T::ONE - a * a) + g_logp * two * a;
                grad_mu[i] = grad_u;
                grad_log_std[i] = if self.log_std_free[k] {
                    grad_u * self.sigma[k] * self.eps[k] - g_logp
                } else {
                    T::ZERO
                };
            }
        }
    }
}

/// A diagonal Gaussian `N(mean, diag(exp(log_std))^2)` with one `log_std` vector shared by all
/// states (SB's PPO/A2C/TRPO for continuous actions). Means are row-major `batch x d`.
///
/// Parameter gradients w.r.t. `log_std` are *added* into the caller's vector: it is one
/// parameter shared by every row (and usually by several loss terms).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DiagGaussian {
    pub action_dim: usize,
}

// The per-dimension formulas read over four or five parallel slices (row b, dimension i);
// indices say that more plainly than nested zips.
#[allow(clippy::needless_range_loop)]
impl DiagGaussian {
    pub fn new(action_dim: usize) -> Self {
        Self { action_dim }
    }

    fn rows<T: Real>(&self, mean: &[T], log_std: &[T]) -> usize {
        let d = self.action_dim;
        assert_eq!(log_std.len(), d, "log_std must have action_dim values");
        assert!(
            mean.len().is_multiple_of(d),
            "mean is not rows of action_dim"
        );
        mean.len() / d
    }

    /// `a = mean + exp(log_std) eps`.
    pub fn sample<T: Real>(&self, mean: &[T], log_std: &[T], eps: &[T], action: &mut [T]) {
        self.rows(mean, log_std);
        let d = self.action_dim;
        for (k, a) in action[..mean.len()].iter_mut().enumerate() {
            *a = mean[k] + log_std[k % d].exp() * eps[k];
        }
    }

    /// `log N(a; mean, sigma) = sum_i [-(a_i - mu_i)^2 / (2 sigma_i^2) - log_std_i - ln(2 pi)/2]`
    /// per row.
    pub fn log_prob<T: Real>(&self, mean: &[T], log_std: &[T], action: &[T], log_prob: &mut [T]) {
        let batch = self.rows(mean, log_std);
        let d = self.action_dim;
        let (half, half_ln_2pi) = (T::from_f64(0.5), T::from_f64(HALF_LN_2PI));
        for b in 0..batch {
            let mut lp = T::ZERO;
            for i in 0..d {
                let k = b * d + i;
                let z = (action[k] - mean[k]) / log_std[i].exp();
                lp += -half * z * z - log_std[i] - half_ln_2pi;
            }
            log_prob[b] = lp;
        }
    }

    /// From `dL/d log_prob` per row: writes `dL/d mean` (`batch x d`) and adds `dL/d log_std`:
    /// `d logp / d mu_i = (a_i - mu_i) / sigma_i^2`, `d logp / d log_std_i = (a_i - mu_i)^2 /
    /// sigma_i^2 - 1`.
    pub fn log_prob_backward<T: Real>(
        &self,
        (mean, log_std, action): (&[T], &[T], &[T]),
        grad_log_prob: &[T],
        grad_mean: &mut [T],
        grad_log_std: &mut [T],
    ) {
        let batch = self.rows(mean, log_std);
        let d = self.action_dim;
        for b in 0..batch {
            let g = grad_log_prob[b];
            for i in 0..d {
                let k = b * d + i;
                let inv_var = (-(log_std[i] + log_std[i])).exp();
                let diff = action[k] - mean[k];
                grad_mean[k] = g * diff * inv_var;
                grad_log_std[i] += g * (diff * diff * inv_var - T::ONE);
            }
        }
    }

    /// The entropy `sum_i (1/2 + ln(2 pi)/2 + log_std_i)`, the same for every state; its
    /// gradient w.r.t. each `log_std_i` is 1.
    pub fn entropy<T: Real>(&self, log_std: &[T]) -> T {
        assert_eq!(
            log_std.len(),
            self.action_dim,
            "log_std must have action_dim values"
        );
        let c = T::from_f64(0.5 + HALF_LN_2PI);
        log_std.iter().map(|&s| c + s).sum()
    }

    /// Per row, `KL(old || new) = sum_i [log_std_new_i - log_std_old_i + (sigma_old_i^2 +
    /// (mu_old_i - mu_new_i)^2) / (2 sigma_new_i^2) - 1/2]`: TRPO's trust-region constraint.
    /// At `new = old` its Hessian w.r.t. `(mu_new, log_std_new)` is `diag(1 / sigma^2, 2)`,
    /// the Fisher information of the head.
    pub fn kl<T: Real>(&self, old: (&[T], &[T]), new: (&[T], &[T]), kl: &mut [T]) {
        let (mean_old, log_std_old) = old;
        let (mean_new, log_std_new) = new;
        let batch = self.rows(mean_new, log_std_new);
        self.rows(mean_old, log_std_old);
        let d = self.action_dim;
        let half = T::from_f64(0.5);
        for b in 0..batch {
            let mut sum = T::ZERO;
            for i in 0..d {
                let k = b * d + i;
                let var_old = (log_std_old[i] + log_std_old[i]).exp();
                let var_new = (log_std_new[i] + log_std_new[i]).exp();
                let diff = mean_old[k] - mean_new[k];
                sum += log_std_new[i] - log_std_old[i]
                    + (var_old + diff * diff) / (var_new + var_new)
                    - half;
            }
            kl[b] = sum;
        }
    }

    /// Gradient of [`DiagGaussian::kl`] w.r.t. the new distribution (the old one is fixed):
    /// writes `dL/d mean_new` and adds `dL/d log_std_new`, from `dL/d kl` per row:
    /// `dKL/dmu_new_i = (mu_new_i - mu_old_i) / sigma_new_i^2`,
    /// `dKL/dlog_std_new_i = 1 - (sigma_old_i^2 + (mu_old_i - mu_new_i)^2) / sigma_new_i^2`.
    pub fn kl_backward<T: Real>(
        &self,
        old: (&[T], &[T]),
        new: (&[T], &[T]),
        grad_kl: &[T],
        grad_mean_new: &mut [T],
        grad_log_std_new: &mut [T],
    ) {
        let (mean_old, log_std_old) = old;
        let (mean_new, log_std_new) = new;
        let batch = self.rows(mean_new, log_std_new);
        self.rows(mean_old, log_std_old);
        let d = self.action_dim;
        for b in 0..batch {
            let g = grad_kl[b];
            for i in 0..d {
                let k = b * d + i;
                let var_old = (log_std_old[i] + log_std_old[i]).exp();
                let inv_var_new = (-(log_std_new[i] + log_std_new[i])).exp();
                let diff = mean_new[k] - mean_old[k];
                grad_mean_new[k] = g * diff * inv_var_new;
                grad_log_std_new[i] += g * (T::ONE - (var_old + diff * diff) * inv_var_new);
            }
        }
    }
}
