//! Optimisers and the other loops over flat parameter/gradient vectors, with PyTorch's
//! semantics (torch.optim.Adam, torch.optim.RMSprop, torch.nn.utils.clip_grad_norm_) so that
//! hyperparameters taken from PyTorch/Stable-Baselines code mean the same thing here.
//! Ground layer (`nn`): imports only `rng`, `io` and the rest of `nn`.

use super::real::Real;
use super::store::{StoreError, TensorStore};

/// Adam (Kingma & Ba), as `torch.optim.Adam` without weight decay or amsgrad:
///
/// ```text
/// m = beta1 m + (1 - beta1) g          v = beta2 v + (1 - beta2) g^2
/// p -= lr * m_hat / (sqrt(v_hat) + eps),  m_hat = m / (1 - beta1^t), v_hat = v / (1 - beta2^t)
/// ```
///
/// with `eps` added outside the square root of `v_hat`, as PyTorch does.
#[derive(Clone, Debug, PartialEq)]
pub struct Adam<T: Real = f32> {
    lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    m: Vec<T>,
    v: Vec<T>,
    /// Steps taken so far (`t` of the bias correction).
    step: u64,
}

impl<T: Real> Adam<T> {
    /// Adam for `n_params` parameters with PyTorch's defaults: betas (0.9, 0.999), eps 1e-8.
    pub fn new(n_params: usize, lr: f64) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            m: vec![T::ZERO; n_params],
            v: vec![T::ZERO; n_params],
            step: 0,
        }
    }

    pub fn lr(&self) -> f64 {
        self.lr
    }
    /// Takes effect from the next step (learning-rate schedules).
    pub fn set_lr(&mut self, lr: f64) {
        self.lr = lr;
    }
    pub fn step_count(&self) -> u64 {
        self.step
    }
    /// First-moment estimate `m`.
    pub fn m(&self) -> &[T] {
        &self.m
    }
    /// Second-moment estimate `v`.
    pub fn v(&self) -> &[T] {
        &self.v
    }

    /// One update of `params` from `grads`.
    pub fn step(&mut self, params: &mut [T], grads: &[T]) {
        assert_eq!(
            params.len(),
            self.m.len(),
            "Adam built for {} parameters",
            self.m.len()
        );
        assert_eq!(
            grads.len(),
            self.m.len(),
            "Adam built for {} gradients",
            self.m.len()
        );
        self.step += 1;
        // The scalar factors in f64, as PyTorch computes them in Python floats.
        let t = self.step as i32;
        let bias_correction1 = 1.0 - self.beta1.powi(t);
        let bias_correction2 = 1.0 - self.beta2.powi(t);
        let step_size = T::from_f64(self.lr / bias_correction1);
        // sqrt(v_hat) = sqrt(v) / sqrt(bc2); multiplying by the reciprocal saves a division
        // per parameter (and differs from PyTorch's division by an ulp at most).
        let inv_bias_correction2_sqrt = T::from_f64(1.0 / bias_correction2.sqrt());
        let (beta2, one_minus_beta1, one_minus_beta2) = (
            T::from_f64(self.beta2),
            T::from_f64(1.0 - self.beta1),
            T::from_f64(1.0 - self.beta2),
        );
        let eps = T::from_f64(self.eps);
        for (((p, &g), m), v) in params
            .iter_mut()
            .zip(grads)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            // PyTorch: exp_avg.lerp_(grad, 1 - beta1); exp_avg_sq.mul_(beta2).addcmul_(g, g, 1 - beta2)
            // Flushing subnormal moments to zero changes the step by < 1e-30 (see
            // `Real::flush_subnormal`); in a long run of the SAC benchmark it cut Adam's share
            // of the update from 16% to 2% (perf), dead ReLU units having zero gradients.
            *m = (*m + (g - *m) * one_minus_beta1).flush_subnormal();
            *v = (*v * beta2 + one_minus_beta2 * g * g).flush_subnormal();
            let denom = v.sqrt() * inv_bias_correction2_sqrt + eps;
            *p -= step_size * (*m / denom);
        }
    }

    /// Saves `m` and `v` as `{prefix}.m`, `{prefix}.v` (`[n]`) and the step count as
    /// `{prefix}.step` (`u64 [1]`). The hyperparameters belong to the config, not the file.
    pub fn save_to(&self, store: &mut TensorStore, prefix: &str) {
        let n = self.m.len();
        store.insert::<T>(&format!("{prefix}.m"), &[n], &self.m);
        store.insert::<T>(&format!("{prefix}.v"), &[n], &self.v);
        store.insert::<u64>(&format!("{prefix}.step"), &[1], &[self.step]);
    }

    /// Restores the state written by [`Adam::save_to`]; the sizes must match.
    pub fn load_from(&mut self, store: &TensorStore, prefix: &str) -> Result<(), StoreError> {
        let n = self.m.len();
        store.read_into::<T>(&format!("{prefix}.m"), &[n], &mut self.m)?;
        store.read_into::<T>(&format!("{prefix}.v"), &[n], &mut self.v)?;
        let mut step = [0u64];
        store.read_into::<u64>(&format!("{prefix}.step"), &[1], &mut step)?;
        self.step = step[0];
        Ok(())
    }
}

/// Which RMSprop: where `eps` goes and how the square average starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RmsPropVariant {
    /// `torch.optim.RMSprop`: `v` starts at 0, `p -= lr g / (sqrt(v) + eps)`.
    Torch,
    /// TensorFlow 1's RMSProp, which Stable-Baselines (v2) A2C used and SB3 reproduces as
    /// `RMSpropTFLike`: `v` starts at 1, `p -= lr g / sqrt(v + eps)`. With A2C's eps = 1e-5
    /// the two differ a lot early in training.
    TfLike,
}

/// RMSprop without momentum or centring: `v = alpha v + (1 - alpha) g^2`, then the update of
/// the chosen [`RmsPropVariant`].
#[derive(Clone, Debug, PartialEq)]
pub struct RmsProp<T: Real = f32> {
    lr: f64,
    pub alpha: f64,
    pub eps: f64,
    pub variant: RmsPropVariant,
    square_avg: Vec<T>,
}

impl<T: Real> RmsProp<T> {
    pub fn new(n_params: usize, lr: f64, alpha: f64, eps: f64, variant: RmsPropVariant) -> Self {
        let init = match variant {
            RmsPropVariant::Torch => T::ZERO,
            RmsPropVariant::TfLike => T::ONE,
        };
        Self {
            lr,
            alpha,
            eps,
            variant,
            square_avg: vec![init; n_params],
        }
    }

    pub fn lr(&self) -> f64 {
        self.lr
    }
    /// Takes effect from the next step.
    pub fn set_lr(&mut self, lr: f64) {
        self.lr = lr;
    }
    pub fn square_avg(&self) -> &[T] {
        &self.square_avg
    }

    pub fn step(&mut self, params: &mut [T], grads: &[T]) {
        assert_eq!(
            params.len(),
            self.square_avg.len(),
            "RMSprop built for {} parameters",
            self.square_avg.len()
        );
        assert_eq!(
            grads.len(),
            self.square_avg.len(),
            "RMSprop built for {} gradients",
            self.square_avg.len()
        );
        let (alpha, one_minus_alpha) = (T::from_f64(self.alpha), T::from_f64(1.0 - self.alpha));
        let (lr, eps) = (T::from_f64(self.lr), T::from_f64(self.eps));
        let tf_like = self.variant == RmsPropVariant::TfLike;
        for ((p, &g), v) in params.iter_mut().zip(grads).zip(&mut self.square_avg) {
            *v = (*v * alpha + one_minus_alpha * g * g).flush_subnormal();
            let denom = if tf_like {
                (*v + eps).sqrt()
            } else {
                v.sqrt() + eps
            };
            *p -= lr * (g / denom);
        }
    }

    /// Saves the square average as `{prefix}.square_avg` (`[n]`).
    pub fn save_to(&self, store: &mut TensorStore, prefix: &str) {
        store.insert::<T>(
            &format!("{prefix}.square_avg"),
            &[self.square_avg.len()],
            &self.square_avg,
        );
    }

    pub fn load_from(&mut self, store: &TensorStore, prefix: &str) -> Result<(), StoreError> {
        let n = self.square_avg.len();
        store.read_into::<T>(&format!("{prefix}.square_avg"), &[n], &mut self.square_avg)
    }
}

/// `torch.nn.utils.clip_grad_norm_(params, max_norm)` (2-norm) over one or several gradient
/// vectors: if their joint norm exceeds `max_norm`, all are scaled by
/// `max_norm / (norm + 1e-6)`. Returns the joint norm before clipping.
pub fn clip_grad_norm<T: Real>(grads: &mut [&mut [T]], max_norm: T) -> T {
    let sum_sq: f64 = grads
        .iter()
        .flat_map(|g| g.iter())
        .map(|&x| x.to_f64() * x.to_f64())
        .sum();
    let total_norm = sum_sq.sqrt();
    let clip_coef = max_norm.to_f64() / (total_norm + 1e-6);
    if clip_coef < 1.0 {
        let scale = T::from_f64(clip_coef);
        for g in grads.iter_mut() {
            g.iter_mut().for_each(|x| *x *= scale);
        }
    }
    T::from_f64(total_norm)
}

/// Polyak averaging of a target: `target = c * target + (1 - c) * online` (SPEC §4: c = 0.995;
/// SB's `tau` is `1 - c`).
pub fn polyak_update<T: Real>(target: &mut [T], online: &[T], c: T) {
    assert_eq!(
        target.len(),
        online.len(),
        "Polyak update of vectors of different lengths"
    );
    let one_minus_c = T::ONE - c;
    for (t, &o) in target.iter_mut().zip(online) {
        *t = c * *t + one_minus_c * o;
    }
}
