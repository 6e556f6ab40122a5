//! The LQR balance controller of any chain [`System`], for its n states: the family's analytic
//! linearisation at the goal (checked against a central-difference Jacobian of the dynamics),
//! controllability, the CARE of `control::lqr::solve_care`, `K = R⁻¹ Bᵀ P`, and the spectral
//! radius of the closed loop over one agent step through the actual integrator. Imports `env`
//! and `control::lqr`.

use nalgebra::DMatrix;

use super::lqr::{LqrError, check_controllable, eigenvalues, solve_care};
use crate::env::acrobot::Integrator;
use crate::env::chain::MAX_STATE;
use crate::env::{Gain, System};

/// Relative agreement required between the analytic and the numerical Jacobian.
pub const JACOBIAN_RTOL: f64 = 1e-6;

/// A designed balance controller of a chain system.
#[derive(Clone, Debug, PartialEq)]
pub struct SystemLqr {
    /// `∂f/∂s` at the goal with u = 0 (n x n).
    pub a: DMatrix<f64>,
    /// `∂f/∂u` at the goal (n x 1).
    pub b: DMatrix<f64>,
    pub q: DMatrix<f64>,
    pub r: f64,
    /// Stabilising solution of `AᵀP + PA − P B R⁻¹ Bᵀ P + Q = 0`.
    pub p: DMatrix<f64>,
    /// `K = R⁻¹ Bᵀ P`; the law is `u = −K (obs − goal)` (the goal is 0).
    pub k: Vec<f64>,
    /// Eigenvalues `(re, im)` of A and of `A − BK`, sorted by real then imaginary part.
    pub open_loop_eigenvalues: Vec<(f64, f64)>,
    pub closed_loop_eigenvalues: Vec<(f64, f64)>,
}

impl SystemLqr {
    /// Linearise at the goal, check the linearisation numerically and controllability, solve
    /// the CARE with the system's Q and R.
    pub fn design(sys: &System) -> Result<SystemLqr, LqrError> {
        let (a, b) = linearize(sys)?;
        let (a_num, b_num) = numerical_jacobian(sys);
        check_jacobian("A", &a, &a_num)?;
        check_jacobian("B", &b, &b_num)?;
        let n = sys.state_dim();
        let q = DMatrix::from_fn(n, n, |i, j| sys.q()[i][j]);
        let r = DMatrix::from_element(1, 1, sys.r());
        check_controllable(&a, &b)?;
        let p = solve_care(&a, &b, &q, &r)?;
        let k_row = (b.transpose() * &p) / sys.r();
        let k: Vec<f64> = k_row.iter().copied().collect();
        let closed = &a - &b * &k_row;
        Ok(SystemLqr {
            open_loop_eigenvalues: eigenvalues(&a)?,
            closed_loop_eigenvalues: eigenvalues(&closed)?,
            a,
            b,
            q,
            r: sys.r(),
            p,
            k,
        })
    }

    /// The law for the environment to evaluate before every substep.
    pub fn gain(&self) -> Gain {
        Gain::new(&self.k)
    }

    /// Spectral radius of the linearised closed loop over one agent step: the input recomputed
    /// at every substep (`per_substep`, what the environment does under feedback), or computed
    /// once at the start of the agent step and held. Below 1: small errors shrink from one
    /// agent step to the next.
    pub fn spectral_radius(&self, sys: &System, per_substep: bool) -> f64 {
        let n = self.a.nrows();
        let map = substep_map(&self.a, &self.b, sys.dt(), sys.integrator());
        let phi_ss = map.view((0, 0), (n, n)).into_owned();
        let phi_su = map.view((0, n), (n, 1)).into_owned();
        let k = DMatrix::from_row_slice(1, n, &self.k);
        let step = if per_substep {
            power(&(phi_ss - phi_su * &k), sys.substeps())
        } else {
            let held = power(&map, sys.substeps());
            held.view((0, 0), (n, n)).into_owned() - held.view((0, n), (n, 1)) * &k
        };
        match eigenvalues(&step) {
            Ok(eig) => eig.iter().map(|(re, im)| re.hypot(*im)).fold(0.0, f64::max),
            Err(_) => f64::NAN,
        }
    }
}

/// The analytic linearisation of the system at the goal (see `env::chain`).
pub fn linearize(sys: &System) -> Result<(DMatrix<f64>, DMatrix<f64>), LqrError> {
    sys.chain()
        .linearize_at_goal()
        .ok_or_else(|| LqrError::InvalidModel("the mass matrix at the goal is singular".into()))
}

/// Central differences of `f(s, u)` at the goal, step `1e-6` (relative truncation error about
/// 1e-12 for these smooth dynamics, rounding about 1e-10).
pub fn numerical_jacobian(sys: &System) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = sys.state_dim();
    let chain = sys.chain();
    let h = 1e-6;
    let f = |s: &[f64; MAX_STATE], u: f64| chain.derivative::<f64>(s, u);
    let goal = [0.0; MAX_STATE];
    let mut a = DMatrix::zeros(n, n);
    for j in 0..n {
        let (mut plus, mut minus) = (goal, goal);
        plus[j] += h;
        minus[j] -= h;
        let (fp, fm) = (f(&plus, 0.0), f(&minus, 0.0));
        for i in 0..n {
            a[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    let (fp, fm) = (f(&goal, h), f(&goal, -h));
    let b = DMatrix::from_fn(n, 1, |i, _| (fp[i] - fm[i]) / (2.0 * h));
    (a, b)
}

fn check_jacobian(
    name: &str,
    analytic: &DMatrix<f64>,
    numerical: &DMatrix<f64>,
) -> Result<(), LqrError> {
    let scale = analytic.amax().max(1.0);
    let dev = (analytic - numerical).amax();
    if dev.is_nan() || dev > JACOBIAN_RTOL * scale {
        return Err(LqrError::InvalidModel(format!(
            "the analytic linearisation {name} differs from the numerical Jacobian by {dev:e} \
             (relative to {scale:e}); the model's equations are inconsistent"
        )));
    }
    Ok(())
}

/// One substep of `ds/dt = A s + B u` with u held, as a map of `[s; u]`: `I + hZ` (Euler) or
/// the degree-4 Taylor polynomial of `exp(hZ)` (what RK4 computes on a linear system).
fn substep_map(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    dt: f64,
    integrator: Integrator,
) -> DMatrix<f64> {
    let n = a.nrows();
    let mut z = DMatrix::zeros(n + 1, n + 1);
    z.view_mut((0, 0), (n, n)).copy_from(a);
    z.view_mut((0, n), (n, 1)).copy_from(b);
    let hz = z * dt;
    let id = DMatrix::identity(n + 1, n + 1);
    match integrator {
        Integrator::Euler => id + hz,
        Integrator::Rk4 => {
            let hz2 = &hz * &hz;
            let hz3 = &hz2 * &hz;
            let hz4 = &hz3 * &hz;
            id + &hz + hz2 / 2.0 + hz3 / 6.0 + hz4 / 24.0
        }
    }
}

fn power(m: &DMatrix<f64>, k: usize) -> DMatrix<f64> {
    let mut out = DMatrix::identity(m.nrows(), m.ncols());
    for _ in 0..k {
        out = &out * m;
    }
    out
}
