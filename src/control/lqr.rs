//! The LQR balance controller of docs/control.md#lqr.
//! Control layer: imports `env` and ground.
//!
//! The design reads top to bottom:
//!
//! 1. [`linearize`]: `ds/dt ≈ A (s - goal) + B tau` about the goal with `tau = 0`, analytic
//!    from the equations of motion of docs/model.md#dynamics (the goal must be an equilibrium).
//! 2. [`check_controllable`]: rank of `[B, AB, A^2 B, A^3 B]`.
//! 3. [`solve_care`]: the stabilising solution `P` of the continuous-time algebraic Riccati
//!    equation `A'P + PA - P B R^-1 B' P + Q = 0`, for any `n x n` A and `n x m` B.
//! 4. [`Lqr::design`]: `K = R^-1 B' P`, the control law `u = -K (obs - goal)` as a
//!    [`LinearFeedback`] that the environment evaluates at every substep (docs/model.md#timing).
//!
//! Every input (Q, R, the goal, the model parameters) is user-supplied, so every failure is an
//! [`LqrError`] that names the offending input; nothing here panics on bad input.

use std::f64::consts::PI;

use nalgebra::{DMatrix, Matrix4, SMatrix, Schur, Vector4};
use serde::{Deserialize, Serialize};

pub use super::care::{
    CARE_RTOL, CONTROLLABILITY_RTOL, EQUILIBRIUM_RTOL, LqrError, care_relative_residual,
    care_residual, check_controllable, controllability_rank, eigenvalues, solve_care,
};
use super::care::{MAX_EIGEN_ITER, check_finite, check_symmetric_psd, dyn_matrix, four};
use crate::env::LinearFeedback;
use crate::env::acrobot::{AcrobotConfig, GOAL, Integrator, derivative};

/// The LQR design inputs. Defaults are docs/control.md#lqr-design.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LqrConfig {
    /// State weight Q (symmetric positive semi-definite, rows of a 4 x 4 matrix) over the state
    /// error `[th1, th2, th1dot, th2dot] - goal`.
    pub q: [[f64; 4]; 4],
    /// Torque weight R (> 0).
    pub r: f64,
    /// Equilibrium to balance at, in observation coordinates (th1 in [0, 2pi), th2 in
    /// [-pi, pi), zero velocities); the upright `[pi/2, 0, 0, 0]` by default.
    pub goal: [f64; 4],
}

impl Default for LqrConfig {
    fn default() -> Self {
        Self {
            q: [
                [1000.0, -500.0, 0.0, 0.0],
                [-500.0, 1000.0, 0.0, 0.0],
                [0.0, 0.0, 1000.0, -500.0],
                [0.0, 0.0, -500.0, 1000.0],
            ],
            r: 0.5,
            goal: GOAL,
        }
    }
}

impl LqrConfig {
    /// The same design with the angles weighted by `w`: `Q' = S Q S`, `S = diag(√w, √w, 1, 1)`
    /// (the angle block times `w`, the angle–velocity blocks times `√w`; `w = 1` is `self`).
    pub fn with_angle_weight(&self, w: f64) -> LqrConfig {
        // Entry by entry, the angle block times `w` itself (`√w · √w` is not exactly `w` in
        // floating point); times 1 and √1 are exact, so `w = 1` changes nothing.
        let mut q = self.q;
        for (i, row) in q.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x *= match (i < 2, j < 2) {
                    (true, true) => w,
                    (false, false) => 1.0,
                    _ => w.sqrt(),
                };
            }
        }
        LqrConfig { q, ..self.clone() }
    }

    /// Checks Q, R and the goal on their own (whether the goal is an equilibrium depends on the
    /// model and is checked by [`linearize`]).
    pub fn validate(&self) -> Result<(), LqrError> {
        let q = Matrix4::from_fn(|i, j| self.q[i][j]);
        check_finite("lqr.q", &q)?;
        check_symmetric_psd("lqr.q", &dyn_matrix(&q))?;
        if !self.r.is_finite() {
            return Err(LqrError::NotFinite {
                entry: "lqr.r".into(),
                value: self.r,
            });
        }
        if self.r <= 0.0 {
            return Err(LqrError::NotPositiveDefinite {
                name: "lqr.r".into(),
                min_eigenvalue: self.r,
            });
        }
        for (i, &g) in self.goal.iter().enumerate() {
            if !g.is_finite() {
                return Err(LqrError::NotFinite {
                    entry: format!("lqr.goal[{i}]"),
                    value: g,
                });
            }
        }
        // The law compares the goal with the wrapped observation (docs/model.md#observation), so a
        // goal given as, say, th1 = -3pi/2 would look 2pi away from the upright it denotes.
        let [th1, th2, _, _] = self.goal;
        if !((0.0..2.0 * PI).contains(&th1) && (-PI..PI).contains(&th2)) {
            return Err(LqrError::GoalNotWrapped { goal: self.goal });
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// The design
// ---------------------------------------------------------------------------------------------

/// A designed balance controller: the linearisation, the Riccati solution and the gain.
#[derive(Clone, Debug, PartialEq)]
pub struct Lqr {
    /// The equilibrium the law regulates to.
    pub goal: [f64; 4],
    /// `∂f/∂s` at the goal with tau = 0.
    pub a: Matrix4<f64>,
    /// `∂f/∂tau` at the goal.
    pub b: Vector4<f64>,
    /// State weight.
    pub q: Matrix4<f64>,
    /// Torque weight.
    pub r: f64,
    /// Stabilising solution of `A'P + PA - P B R^-1 B' P + Q = 0` (symmetric).
    pub p: Matrix4<f64>,
    /// `K = R^-1 B' P`; the law is `u = -K (obs - goal)`.
    pub k: [f64; 4],
    /// Eigenvalues of A as `(re, im)`, sorted by real then imaginary part.
    pub open_loop_eigenvalues: [(f64, f64); 4],
    /// Eigenvalues of `A - B K` as `(re, im)`, sorted by real then imaginary part.
    pub closed_loop_eigenvalues: [(f64, f64); 4],
}

impl Lqr {
    /// docs/control.md#lqr-design: linearise the model about `cfg.goal`, check controllability,
    /// solve the CARE.
    pub fn design(env: &AcrobotConfig, cfg: &LqrConfig) -> Result<Lqr, LqrError> {
        env.validate().map_err(LqrError::InvalidModel)?;
        cfg.validate()?;
        let Linearization { a, b } = linearize(env, &cfg.goal)?;
        let q = Matrix4::from_fn(|i, j| cfg.q[i][j]);
        let (a_d, b_d, q_d) = (dyn_matrix(&a), dyn_matrix(&b), dyn_matrix(&q));
        let r_d = DMatrix::from_element(1, 1, cfg.r);
        check_controllable(&a_d, &b_d)?;
        let p_d = solve_care(&a_d, &b_d, &q_d, &r_d)?;
        let p = Matrix4::from_column_slice(p_d.as_slice());
        // K = R^-1 B' P (R is a scalar here).
        let kv = p * b / cfg.r;
        let k = [kv[0], kv[1], kv[2], kv[3]];
        let closed = a - b * kv.transpose();
        Ok(Lqr {
            goal: cfg.goal,
            a,
            b,
            q,
            r: cfg.r,
            p,
            k,
            open_loop_eigenvalues: four(&eigenvalues(&a_d)?),
            closed_loop_eigenvalues: four(&eigenvalues(&dyn_matrix(&closed))?),
        })
    }

    /// The control law `u = -K (obs - goal)` for the environment to evaluate at every substep.
    pub fn feedback(&self) -> LinearFeedback {
        LinearFeedback {
            gain: self.k,
            goal: self.goal,
        }
    }

    /// Spectral radius of the linearised closed loop over one agent step (`env.substeps`
    /// substeps of `env.dt` with `env.integrator`):
    ///
    /// - `per_substep = true`: the torque is recomputed from the state at every substep, as the
    ///   environment does for [`crate::env::Command::Feedback`] (docs/model.md#timing: about 0.82
    ///   per 0.2 s for the paper's K, stable);
    /// - `per_substep = false`: the torque `-K s` is computed at the start of the agent step and
    ///   held for all substeps, as for [`crate::env::Command::Hold`] (docs/model.md#timing: about
    ///   45, unstable).
    ///
    /// Below 1 means that small errors shrink from one agent step to the next. Returns NaN when
    /// `env.dt` is not finite or the eigenvalues cannot be computed.
    pub fn discrete_spectral_radius(&self, env: &AcrobotConfig, per_substep: bool) -> f64 {
        let map = substep_map(&self.a, &self.b, env.dt, env.integrator);
        let phi_ss = map.fixed_view::<4, 4>(0, 0).into_owned();
        let phi_su = map.fixed_view::<4, 1>(0, 4).into_owned();
        let k = Vector4::from(self.k).transpose();
        let step = if per_substep {
            // s <- (Phi_ss - Phi_su K) s at every substep.
            (phi_ss - phi_su * k).pow(env.substeps as u32)
        } else {
            // [s; u] <- Phi [s; u] with u frozen for all substeps, then u = -K s0.
            let held = map.pow(env.substeps as u32);
            held.fixed_view::<4, 4>(0, 0) - held.fixed_view::<4, 1>(0, 4) * k
        };
        spectral_radius(&step)
    }
}

/// One substep of `ds/dt = A s + B u` with `u` held, as a map of the augmented state `[s; u]`
/// (`u' = 0`): `I + hZ` for Euler, the degree-4 Taylor polynomial of `exp(hZ)` for RK4 (which is
/// what classic RK4 computes on a linear system).
fn substep_map(
    a: &Matrix4<f64>,
    b: &Vector4<f64>,
    dt: f64,
    integrator: Integrator,
) -> SMatrix<f64, 5, 5> {
    let mut z = SMatrix::<f64, 5, 5>::zeros();
    z.fixed_view_mut::<4, 4>(0, 0).copy_from(a);
    z.fixed_view_mut::<4, 1>(0, 4).copy_from(b);
    let hz = z * dt;
    let id = SMatrix::<f64, 5, 5>::identity();
    match integrator {
        Integrator::Euler => id + hz,
        Integrator::Rk4 => {
            let hz2 = hz * hz;
            let hz3 = hz2 * hz;
            id + hz + hz2 / 2.0 + hz3 / 6.0 + hz3 * hz / 24.0
        }
    }
}

fn spectral_radius(m: &Matrix4<f64>) -> f64 {
    if !m.iter().all(|x| x.is_finite()) {
        return f64::NAN;
    }
    match Schur::try_new(*m, f64::EPSILON, MAX_EIGEN_ITER) {
        Some(schur) => schur
            .complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max),
        None => f64::NAN,
    }
}

// ---------------------------------------------------------------------------------------------
// 1. Linearisation
// ---------------------------------------------------------------------------------------------

/// `ds/dt ≈ A (s - goal) + B tau` near an equilibrium.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Linearization {
    pub a: Matrix4<f64>,
    pub b: Vector4<f64>,
}

/// Linearises the acrobot of docs/model.md#dynamics about `goal` with `tau = 0`; errors unless the
/// goal is an equilibrium there.
///
/// With `qdd = M(q)^-1 ([0, tau] - H(q, qd) - PHI(q))`: at an equilibrium (`qd = 0`,
/// `PHI(q) = 0`) the bracket vanishes, so the derivative of `M^-1` drops out; `H` is quadratic in
/// `qd`, so it and its derivatives vanish too. What is left is
///
/// ```text
/// A = [[0, I], [-M^-1 dPHI/dq, 0]],   B = [0; M^-1 [0, 1]']
/// ```
///
/// with `dPHI/dq = -[[g1 sin th1 + g2 sin(th1 + th2), g2 sin(th1 + th2)],
///                   [g2 sin(th1 + th2),              g2 sin(th1 + th2)]]`.
pub fn linearize(env: &AcrobotConfig, goal: &[f64; 4]) -> Result<Linearization, LqrError> {
    env.validate().map_err(LqrError::InvalidModel)?;
    let c = env.coeffs();
    let [th1, th2, _, _] = *goal;
    let cos2 = th2.cos();
    let m11 = c.m11_0 + 2.0 * c.b * cos2;
    let m12 = c.m22 + c.b * cos2;
    let m22 = c.m22;
    let det = m11 * m22 - m12 * m12;
    // M is positive definite for every valid model (I1, I2 > 0), so det > 0; guard anyway so that
    // a degenerate model is an error and not a NaN gain.
    if !(det.is_finite() && det > 0.0) {
        return Err(LqrError::InvalidModel(format!(
            "the mass matrix at the goal is singular (det M = {det})"
        )));
    }
    let m_inv = [[m22 / det, -m12 / det], [-m12 / det, m11 / det]];

    // docs/control.md#lqr-checks: the goal must be an equilibrium with tau = 0, or the
    // linearisation (and the LQR built on it) describes nothing the acrobot can stay at. The
    // tolerance is relative to the largest gravitational acceleration the model can produce.
    let f = derivative::<f64>(&c, goal, 0.0);
    let accel_scale = (c.g1.abs() + c.g2.abs())
        * (m_inv[0][0].abs() + m_inv[0][1].abs()).max(m_inv[1][0].abs() + m_inv[1][1].abs());
    let tol = EQUILIBRIUM_RTOL * accel_scale.max(1.0);
    if f.iter().any(|x| x.is_nan() || x.abs() > tol) {
        return Err(LqrError::NotAnEquilibrium {
            goal: *goal,
            derivative: f,
        });
    }

    let s12 = (th1 + th2).sin();
    let dphi = [
        [-c.g1 * th1.sin() - c.g2 * s12, -c.g2 * s12],
        [-c.g2 * s12, -c.g2 * s12],
    ];
    let mut a = Matrix4::zeros();
    a[(0, 2)] = 1.0;
    a[(1, 3)] = 1.0;
    for i in 0..2 {
        for j in 0..2 {
            a[(2 + i, j)] = -(m_inv[i][0] * dphi[0][j] + m_inv[i][1] * dphi[1][j]);
        }
    }
    let b = Vector4::new(0.0, 0.0, m_inv[0][1], m_inv[1][1]);
    Ok(Linearization { a, b })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rk4_substep_map_matches_rk4_on_a_linear_system() {
        let a = Matrix4::from_fn(|i, j| ((i * 4 + j) as f64 * 0.37).sin());
        let b = Vector4::new(0.3, -0.2, 1.0, 0.5);
        let h = 0.05;
        let (s0, u) = (Vector4::new(1.0, -2.0, 0.5, 0.25), 0.7);
        let f = |s: &Vector4<f64>| a * s + b * u;
        let k1 = f(&s0);
        let k2 = f(&(s0 + k1 * (h / 2.0)));
        let k3 = f(&(s0 + k2 * (h / 2.0)));
        let k4 = f(&(s0 + k3 * h));
        let rk4 = s0 + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
        let map = substep_map(&a, &b, h, Integrator::Rk4);
        let mapped = map.fixed_view::<4, 4>(0, 0) * s0 + map.fixed_view::<4, 1>(0, 4) * u;
        assert!((rk4 - mapped).norm() < 1e-14);
    }
}
