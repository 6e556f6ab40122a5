//! The continuous-time algebraic Riccati equation and its checks, for any `n x n` A and
//! `n x m` B: controllability, the stabilising solution (matrix sign function + Newton–Kleinman,
//! [`solve_care`]), residuals, eigenvalues, and the input checks behind [`LqrError`], the one
//! error type of every LQR design (the acrobot's in `lqr.rs`, the chain systems' in
//! `chain_lqr.rs`, the RealAIGym plant's). Control layer: imports nothing of the crate.

use nalgebra::{DMatrix, Dyn, SVD, Schur, SymmetricEigen};
use thiserror::Error;

/// Why an LQR could not be designed. Each message names the input to change.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum LqrError {
    /// A NaN or infinite entry in an input (named with its index).
    #[error("{entry} = {value}, expected a finite number")]
    NotFinite { entry: String, value: f64 },
    /// Matrices whose shapes do not fit together (`A` n x n, `B` n x m, `Q` n x n, `R` m x m).
    #[error("dimension mismatch: {0}")]
    DimensionMismatch(String),
    /// Q or R differs from its transpose (the first offending pair).
    #[error("{name} is not symmetric: entry [{row}][{col}] = {upper} but [{col}][{row}] = {lower}")]
    NotSymmetric {
        name: String,
        row: usize,
        col: usize,
        upper: f64,
        lower: f64,
    },
    /// Q has a negative eigenvalue.
    #[error("{name} is not positive semi-definite: smallest eigenvalue {min_eigenvalue}")]
    NotPositiveSemiDefinite { name: String, min_eigenvalue: f64 },
    /// R has an eigenvalue <= 0 (or one negligible against its largest).
    #[error(
        "{name} is not positive definite: smallest eigenvalue {min_eigenvalue} \
         (every torque must cost something: R > 0)"
    )]
    NotPositiveDefinite { name: String, min_eigenvalue: f64 },
    /// The acrobot's parameters fail `AcrobotConfig::validate`.
    #[error("invalid acrobot model: {0}")]
    InvalidModel(String),
    /// `f(goal, 0) != 0`: the acrobot cannot rest at the goal without torque.
    #[error(
        "lqr.goal = {goal:?} is not an equilibrium of the acrobot with tau = 0: \
         f(goal, 0) = {derivative:?}; the goal needs zero velocities and no net gravity torque, \
         e.g. the upright [pi/2, 0, 0, 0]"
    )]
    NotAnEquilibrium {
        goal: [f64; 4],
        derivative: [f64; 4],
    },
    /// The goal's angles are not in the wrapped observation range.
    #[error(
        "lqr.goal = {goal:?} is outside the observation range (th1 in [0, 2pi), th2 in \
         [-pi, pi)); the law u = -K (obs - goal) compares it with wrapped angles, so give the \
         goal wrapped, e.g. [pi/2, 0, 0, 0]"
    )]
    GoalNotWrapped { goal: [f64; 4] },
    /// The controllability matrix is rank deficient (docs/control.md#lqr-checks).
    #[error(
        "the pair (A, B) is not controllable: the controllability matrix [B, AB, ..., A^{}B] \
         has rank {rank} < {n}, so no gain can move every state (check the model parameters)",
        n - 1
    )]
    Uncontrollable { rank: usize, n: usize },
    /// No P makes `A - B K` stable (the reason names the step that showed it).
    #[error("the Riccati equation has no stabilising solution: {0}")]
    NoStabilisingSolution(String),
    /// An iteration ran out of steps or the refined P still misses the equation.
    #[error(
        "the Riccati solver did not converge: {what}, relative residual {residual:e} \
         after {iterations} iterations"
    )]
    NotConverged {
        what: &'static str,
        iterations: usize,
        residual: f64,
    },
}

// ---------------------------------------------------------------------------------------------
// 2. Controllability
// ---------------------------------------------------------------------------------------------

/// Numerical rank of the controllability matrix `[B, AB, ..., A^(n-1) B]`.
///
/// Its columns are scaled to unit length first (which does not change the rank) so that the
/// fast modes' `A^k B`, growing like `|lambda|^k`, do not make `B` itself look negligible; a
/// singular value counts when it exceeds [`CONTROLLABILITY_RTOL`] times the largest.
pub fn controllability_rank(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<usize, LqrError> {
    check_system_dims(a, b)?;
    check_finite("A", a)?;
    check_finite("B", b)?;
    let (n, m) = (a.nrows(), b.ncols());
    let mut ctrb = DMatrix::zeros(n, n * m);
    let mut block = b.clone();
    for k in 0..n {
        ctrb.columns_mut(k * m, m).copy_from(&block);
        block = a * block;
    }
    for mut col in ctrb.column_iter_mut() {
        let norm = col.norm();
        if norm > 0.0 && norm.is_finite() {
            col /= norm;
        }
    }
    check_finite("the controllability matrix", &ctrb)?;
    let svd = SVD::try_new(ctrb, false, false, f64::EPSILON, MAX_EIGEN_ITER).ok_or(
        LqrError::NotConverged {
            what: "SVD of the controllability matrix",
            iterations: MAX_EIGEN_ITER,
            residual: f64::NAN,
        },
    )?;
    let sigma = &svd.singular_values;
    let largest = sigma.max();
    Ok(sigma
        .iter()
        .filter(|&&s| s > CONTROLLABILITY_RTOL * largest)
        .count())
}

/// docs/control.md#lqr-checks: refuse an uncontrollable pair with the rank it has.
pub fn check_controllable(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<(), LqrError> {
    let rank = controllability_rank(a, b)?;
    let n = a.nrows();
    if rank < n {
        return Err(LqrError::Uncontrollable { rank, n });
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// 3. The continuous-time algebraic Riccati equation
// ---------------------------------------------------------------------------------------------

/// Relative tolerance for "the goal is an equilibrium" (see [`linearize`]).
pub const EQUILIBRIUM_RTOL: f64 = 1e-9;
/// Relative singular-value threshold of [`controllability_rank`].
pub const CONTROLLABILITY_RTOL: f64 = 1e-10;
/// The accepted relative CARE residual (see [`care_relative_residual`]).
pub const CARE_RTOL: f64 = 1e-10;

pub(super) const MAX_EIGEN_ITER: usize = 10_000;
const SIGN_MAX_ITER: usize = 100;
const SIGN_TOL: f64 = 1e-13;
const KLEINMAN_MAX_STEPS: usize = 8;

/// The stabilising solution `P = P'` of `A'P + PA - P B R^-1 B' P + Q = 0` (`A - B R^-1 B' P`
/// has every eigenvalue in the open left half-plane), for `n x n` A, `n x m` B, symmetric
/// positive semi-definite Q and symmetric positive definite R.
///
/// Method:
/// 1. The matrix sign function of the Hamiltonian `H = [[A, -G], [-Q, -A']]`, `G = B R^-1 B'`,
///    by Newton's iteration `Z <- (c Z + (c Z)^-1) / 2` with determinant scaling
///    `c = |det Z|^(-1/2n)` (Roberts 1971/1980, "Linear model reduction and solution of the
///    algebraic Riccati equation by use of the sign function"; scaling as in Byers 1987 and
///    Kenney & Laub 1995, "The matrix sign function"). `(sign(H) + I) [I; P] = 0` then gives P
///    by least squares on `[S12; S22 + I] P = -[S11 + I; S21]`.
/// 2. Newton–Kleinman refinement (Kleinman 1968, "On an iterative technique for Riccati
///    equation computations"): `P <- lyap(A - G P, Q + P G P)` until the residual stops
///    shrinking; each Lyapunov equation is solved through its Kronecker form, `O(n^6)`, which
///    is nothing at the acrobot's n = 4 but limits this solver to small systems.
///
/// Requires no imaginary-axis eigenvalues of H, i.e. (A, B) stabilisable and (Q, A) without
/// unobservable modes on the imaginary axis; otherwise an error says which step failed.
pub fn solve_care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, LqrError> {
    validate_care_inputs(a, b, q, r)?;
    let n = a.nrows();
    let r_inv = r
        .clone()
        .cholesky()
        .ok_or_else(|| LqrError::NotPositiveDefinite {
            name: "R".into(),
            min_eigenvalue: min_symmetric_eigenvalue(r).unwrap_or(f64::NAN),
        })?
        .inverse();
    let g = symmetrise(&(b * &r_inv * b.transpose()));

    let mut h = DMatrix::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(-&g));
    h.view_mut((n, 0), (n, n)).copy_from(&(-q));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let s = matrix_sign(&h)?;

    // The stable invariant subspace of H is ker(sign(H) + I) = range [I; P].
    let id = DMatrix::<f64>::identity(n, n);
    let mut lhs = DMatrix::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&s.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(s.view((n, n), (n, n)) + &id));
    let mut rhs = DMatrix::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(s.view((0, 0), (n, n)) + &id)));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-s.view((n, 0), (n, n))));
    let svd = SVD::try_new(lhs, true, true, f64::EPSILON, MAX_EIGEN_ITER).ok_or(
        LqrError::NotConverged {
            what: "SVD of the stable subspace",
            iterations: MAX_EIGEN_ITER,
            residual: f64::NAN,
        },
    )?;
    let sigma_max = svd.singular_values.max();
    let sigma_min = svd.singular_values.min();
    if sigma_min.is_nan() || sigma_min <= 1e-12 * sigma_max {
        return Err(LqrError::NoStabilisingSolution(format!(
            "the stable invariant subspace of the Hamiltonian is not of the form [I; P] \
             (smallest singular value {sigma_min:e} of {sigma_max:e}); (A, B) is probably not \
             stabilisable"
        )));
    }
    let p = svd
        .solve(&rhs, 0.0)
        .map_err(|e| LqrError::NoStabilisingSolution(e.to_string()))?;
    let mut p = symmetrise(&p);
    let eq = Riccati {
        a,
        b,
        q,
        r_inv: &r_inv,
    };
    eq.check_stabilising(&p)?;

    // Newton–Kleinman from a stabilising start converges monotonically (Kleinman 1968); a couple
    // of steps take the sign function's answer to the rounding floor.
    let mut residual = eq.relative_residual(&p);
    let mut steps = 0;
    while steps < KLEINMAN_MAX_STEPS && residual > 0.0 {
        let k = eq.gain(&p);
        let closed = a - b * &k;
        let Some(next) = lyapunov(&closed, &(q + k.transpose() * r * &k)) else {
            break;
        };
        let next = symmetrise(&next);
        let next_residual = eq.relative_residual(&next);
        if next_residual.is_nan() || next_residual >= residual {
            break;
        }
        p = next;
        residual = next_residual;
        steps += 1;
    }
    if residual.is_nan() || residual > CARE_RTOL {
        return Err(LqrError::NotConverged {
            what: "the refined solution does not satisfy the Riccati equation",
            iterations: steps,
            residual,
        });
    }
    eq.check_stabilising(&p)?;
    Ok(p)
}

/// `||A'P + PA - P B R^-1 B' P + Q||_F` (absolute). NaN if R is singular.
pub fn care_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> f64 {
    match r.clone().try_inverse() {
        Some(r_inv) => {
            Riccati {
                a,
                b,
                q,
                r_inv: &r_inv,
            }
            .terms(p)
            .0
        }
        None => f64::NAN,
    }
}

/// The residual relative to the size of the equation's terms,
/// `||A'P + PA - PGP + Q|| / (||A'P + PA|| + ||PGP|| + ||Q||)` with `G = B R^-1 B'`: about
/// machine precision times the conditioning for an exact solution, whatever the scale of Q.
pub fn care_relative_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> f64 {
    match r.clone().try_inverse() {
        Some(r_inv) => Riccati {
            a,
            b,
            q,
            r_inv: &r_inv,
        }
        .relative_residual(p),
        None => f64::NAN,
    }
}

/// The equation's data, for evaluating candidate solutions.
struct Riccati<'a> {
    a: &'a DMatrix<f64>,
    b: &'a DMatrix<f64>,
    q: &'a DMatrix<f64>,
    r_inv: &'a DMatrix<f64>,
}

impl Riccati<'_> {
    /// `K = R^-1 B' P`. Always through `B' P`: for the acrobot P is ~3e5 while `B' P` is ~1e3
    /// (a cancellation), so forming `P G P` as `(P G) P` instead would carry P's rounding
    /// (~1e-11 absolute) through another factor of P and put a floor of ~1e-5 under the
    /// residual that is not in the solution.
    fn gain(&self, p: &DMatrix<f64>) -> DMatrix<f64> {
        self.r_inv * (self.b.transpose() * p)
    }

    /// (residual norm, sum of the norms of its terms).
    fn terms(&self, p: &DMatrix<f64>) -> (f64, f64) {
        let lin = self.a.transpose() * p + p * self.a;
        let pb = p * self.b;
        // P G P = (P B) R^-1 (P B)'.
        let quad = &pb * self.r_inv * pb.transpose();
        let res = &lin - &quad + self.q;
        (res.norm(), lin.norm() + quad.norm() + self.q.norm())
    }

    fn relative_residual(&self, p: &DMatrix<f64>) -> f64 {
        let (abs, scale) = self.terms(p);
        if abs == 0.0 { 0.0 } else { abs / scale }
    }

    fn check_stabilising(&self, p: &DMatrix<f64>) -> Result<(), LqrError> {
        let closed = self.a - self.b * self.gain(p);
        let max_re = eigenvalues(&closed)?
            .iter()
            .map(|z| z.0)
            .fold(f64::NEG_INFINITY, f64::max);
        if max_re.is_nan() || max_re >= 0.0 {
            return Err(LqrError::NoStabilisingSolution(format!(
                "the candidate P (relative residual {:e}) leaves a closed-loop eigenvalue with \
                 real part {max_re:e} >= 0; (A, B) is probably not stabilisable",
                self.relative_residual(p)
            )));
        }
        Ok(())
    }
}

/// sign(H) by the scaled Newton iteration (see [`solve_care`]).
fn matrix_sign(h: &DMatrix<f64>) -> Result<DMatrix<f64>, LqrError> {
    let dim = h.nrows() as f64;
    let mut z = h.clone();
    let mut scale = true;
    let mut previous_change = f64::INFINITY;
    let mut change = f64::INFINITY;
    for _ in 0..SIGN_MAX_ITER {
        let lu = z.clone().lu();
        let Some(z_inv) = lu.try_inverse() else {
            return Err(LqrError::NoStabilisingSolution(
                "the Hamiltonian matrix has an eigenvalue at 0 (an uncontrollable or unobserved \
                 mode of A at 0)"
                    .into(),
            ));
        };
        // Determinant scaling pulls the eigenvalues' geometric mean to 1, which turns the slow
        // initial phase of the iteration into a few steps; it is switched off near convergence,
        // where the plain Newton iteration converges quadratically (Kenney & Laub 1995).
        let c = if scale {
            let log_det: f64 = lu.u().diagonal().iter().map(|d| d.abs().ln()).sum();
            (-log_det / dim).exp()
        } else {
            1.0
        };
        let next = (&z * c + z_inv / c) * 0.5;
        change = (&next - &z).norm() / next.norm();
        z = next;
        if !change.is_finite() {
            break;
        }
        if change < SIGN_TOL {
            return Ok(z);
        }
        if change < 1e-2 {
            scale = false;
        }
        // Rounding floor: the change no longer shrinks, and the refinement takes it from here.
        if change < 1e-7 && change >= previous_change {
            return Ok(z);
        }
        previous_change = change;
    }
    Err(LqrError::NoStabilisingSolution(format!(
        "the matrix sign iteration on the Hamiltonian did not converge in {SIGN_MAX_ITER} \
         iterations (last relative change {change:e}): the Hamiltonian has eigenvalues on or near \
         the imaginary axis, so (A, B) is not stabilisable or (Q, A) has an unobservable mode on \
         the imaginary axis"
    )))
}

/// X with `F' X + X F + C = 0`, through `(I ⊗ F' + F' ⊗ I) vec X = -vec C` (column-major vec).
/// `None` when F has eigenvalues with `lambda_i + lambda_j = 0` (never for a stable F).
fn lyapunov(f: &DMatrix<f64>, c: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = f.nrows();
    let id = DMatrix::<f64>::identity(n, n);
    let ft = f.transpose();
    let op = id.kronecker(&ft) + ft.kronecker(&id);
    let rhs = -DMatrix::from_column_slice(n * n, 1, c.as_slice());
    let x = op.lu().solve(&rhs)?;
    let x = DMatrix::from_column_slice(n, n, x.as_slice());
    x.iter().all(|v| v.is_finite()).then_some(x)
}

// ---------------------------------------------------------------------------------------------
// Input checks and small helpers
// ---------------------------------------------------------------------------------------------

fn validate_care_inputs(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(), LqrError> {
    check_system_dims(a, b)?;
    let (n, m) = (a.nrows(), b.ncols());
    if q.shape() != (n, n) {
        return Err(LqrError::DimensionMismatch(format!(
            "Q is {} x {} but A is {n} x {n}",
            q.nrows(),
            q.ncols()
        )));
    }
    if r.shape() != (m, m) {
        return Err(LqrError::DimensionMismatch(format!(
            "R is {} x {} but B has {m} columns",
            r.nrows(),
            r.ncols()
        )));
    }
    for (name, mat) in [("A", a), ("B", b), ("Q", q), ("R", r)] {
        check_finite(name, mat)?;
    }
    check_symmetric_psd("Q", q)?;
    check_symmetric("R", r)?;
    let r_min = min_symmetric_eigenvalue(r)?;
    let r_max = r.iter().fold(0.0f64, |acc, x| acc.max(x.abs()));
    // Strictly positive, and not so small against R's scale that R^-1 is rounding noise.
    if r_min.is_nan() || r_min <= m as f64 * f64::EPSILON * r_max {
        return Err(LqrError::NotPositiveDefinite {
            name: "R".into(),
            min_eigenvalue: r_min,
        });
    }
    Ok(())
}

fn check_system_dims(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<(), LqrError> {
    let n = a.nrows();
    if n == 0 || a.ncols() != n {
        return Err(LqrError::DimensionMismatch(format!(
            "A must be square and non-empty, got {} x {}",
            a.nrows(),
            a.ncols()
        )));
    }
    if b.nrows() != n || b.ncols() == 0 {
        return Err(LqrError::DimensionMismatch(format!(
            "B is {} x {} but A is {n} x {n} (B needs {n} rows and at least one column)",
            b.nrows(),
            b.ncols()
        )));
    }
    Ok(())
}

pub(super) fn check_finite<
    R: nalgebra::Dim,
    C: nalgebra::Dim,
    S: nalgebra::RawStorage<f64, R, C>,
>(
    name: &str,
    m: &nalgebra::Matrix<f64, R, C, S>,
) -> Result<(), LqrError> {
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            let v = m[(i, j)];
            if !v.is_finite() {
                return Err(LqrError::NotFinite {
                    entry: format!("{name}[{i}][{j}]"),
                    value: v,
                });
            }
        }
    }
    Ok(())
}

fn check_symmetric(name: &str, m: &DMatrix<f64>) -> Result<(), LqrError> {
    let scale = m.iter().fold(0.0f64, |acc, x| acc.max(x.abs()));
    let tol = 1e-12 * scale;
    for i in 0..m.nrows() {
        for j in i + 1..m.ncols() {
            if (m[(i, j)] - m[(j, i)]).abs() > tol {
                return Err(LqrError::NotSymmetric {
                    name: name.into(),
                    row: i,
                    col: j,
                    upper: m[(i, j)],
                    lower: m[(j, i)],
                });
            }
        }
    }
    Ok(())
}

pub(super) fn check_symmetric_psd(name: &str, m: &DMatrix<f64>) -> Result<(), LqrError> {
    check_symmetric(name, m)?;
    let min = min_symmetric_eigenvalue(m)?;
    let scale = m.iter().fold(0.0f64, |acc, x| acc.max(x.abs()));
    // A semi-definite matrix's zero eigenvalues come out as +-rounding.
    if min < -(m.nrows() as f64) * 1e-13 * scale {
        return Err(LqrError::NotPositiveSemiDefinite {
            name: name.into(),
            min_eigenvalue: min,
        });
    }
    Ok(())
}

fn min_symmetric_eigenvalue(m: &DMatrix<f64>) -> Result<f64, LqrError> {
    SymmetricEigen::try_new(symmetrise(m), f64::EPSILON, MAX_EIGEN_ITER)
        .map(|e| e.eigenvalues.min())
        .ok_or(LqrError::NotConverged {
            what: "symmetric eigendecomposition",
            iterations: MAX_EIGEN_ITER,
            residual: f64::NAN,
        })
}

/// Eigenvalues as `(re, im)`, sorted by real part, then imaginary part.
pub fn eigenvalues(m: &DMatrix<f64>) -> Result<Vec<(f64, f64)>, LqrError> {
    check_finite("matrix", m)?;
    let schur =
        Schur::try_new(m.clone(), f64::EPSILON, MAX_EIGEN_ITER).ok_or(LqrError::NotConverged {
            what: "Schur decomposition",
            iterations: MAX_EIGEN_ITER,
            residual: f64::NAN,
        })?;
    let mut eig: Vec<(f64, f64)> = schur
        .complex_eigenvalues()
        .iter()
        .map(|z| (z.re, z.im))
        .collect();
    eig.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1)));
    Ok(eig)
}

pub(super) fn four(v: &[(f64, f64)]) -> [(f64, f64); 4] {
    std::array::from_fn(|i| v[i])
}

fn symmetrise(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

pub(super) fn dyn_matrix<R: nalgebra::Dim, C: nalgebra::Dim, S: nalgebra::RawStorage<f64, R, C>>(
    m: &nalgebra::Matrix<f64, R, C, S>,
) -> DMatrix<f64> {
    DMatrix::from_fn_generic(Dyn(m.nrows()), Dyn(m.ncols()), |i, j| m[(i, j)])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sign_of_a_diagonalisable_matrix() {
        // sign(V diag(d) V^-1) = V diag(sign d) V^-1.
        let v = DMatrix::from_row_slice(3, 3, &[1.0, 2.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 3.0]);
        let v_inv = v.clone().try_inverse().unwrap();
        let d = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![-5.0, 0.1, 40.0]));
        let sd = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![-1.0, 1.0, 1.0]));
        let s = matrix_sign(&(&v * d * &v_inv)).unwrap();
        let expected = &v * sd * &v_inv;
        assert!((s - &expected).norm() < 1e-12 * expected.norm());
    }

    #[test]
    fn sign_iteration_refuses_imaginary_axis_eigenvalues() {
        // A rotation generator: eigenvalues +-i, sign undefined.
        let h = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, 0.0]);
        assert!(matches!(
            matrix_sign(&h),
            Err(LqrError::NoStabilisingSolution(_))
        ));
    }

    #[test]
    fn lyapunov_kronecker_solve() {
        let f = DMatrix::from_row_slice(2, 2, &[-1.0, 2.0, 0.0, -3.0]);
        let c = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 4.0]);
        let x = lyapunov(&f, &c).unwrap();
        let res = f.transpose() * &x + &x * &f + &c;
        assert!(res.norm() < 1e-13);
    }
}
