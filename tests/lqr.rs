//! The LQR balance controller (docs/control.md#lqr) against the independent reference in
//! `tests/data/lqr.json` (scipy's CARE solver), closed forms, random systems, and every way the
//! design must refuse bad input.

use std::f64::consts::PI;

use nalgebra::{DMatrix, Matrix4};
use rand::Rng as _;
use serde::Deserialize;
use ssac::control::lqr::{
    self, Linearization, check_controllable, controllability_rank, linearize, solve_care,
};
use ssac::control::{Lqr, LqrConfig, LqrError};
use ssac::env::Command;
use ssac::env::acrobot::{Acrobot, AcrobotConfig, GOAL, derivative};
use ssac::rng::seeded;

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct Reference {
    A: [[f64; 4]; 4],
    B: [f64; 4],
    M_at_upright: [[f64; 2]; 2],
    Q: [[f64; 4]; 4],
    R: f64,
    open_loop_eigenvalues: Vec<[f64; 2]>,
    closed_loop_eigenvalues_continuous: Vec<[f64; 2]>,
    P_care: [[f64; 4]; 4],
    K: [f64; 4],
}

fn reference() -> Reference {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/lqr.json");
    let text = std::fs::read_to_string(path).expect("tests/data/lqr.json is readable");
    serde_json::from_str(&text).expect("tests/data/lqr.json parses")
}

fn design() -> Lqr {
    Lqr::design(&AcrobotConfig::default(), &LqrConfig::default()).expect("the default design works")
}

fn rel_close(x: f64, reference: f64, rtol: f64) -> bool {
    (x - reference).abs() <= rtol * reference.abs()
}

fn sorted(v: &[[f64; 2]]) -> Vec<(f64, f64)> {
    let mut v: Vec<(f64, f64)> = v.iter().map(|z| (z[0], z[1])).collect();
    v.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1)));
    v
}

fn dm(rows: usize, cols: usize, row_major: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(rows, cols, row_major)
}

/// `||A'P + PA - P B R^-1 B' P + Q||_F / ||Q||_F`, computed here independently of the library.
fn relative_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> f64 {
    let r_inv = r.clone().try_inverse().unwrap();
    let res = a.transpose() * p + p * a - p * b * r_inv * b.transpose() * p + q;
    res.norm() / q.norm()
}

fn max_real_part(m: &DMatrix<f64>) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max)
}

// ----- linearisation -------------------------------------------------------------------------

#[test]
fn linearization_matches_reference() {
    let reference = reference();
    let Linearization { a, b } = linearize(&AcrobotConfig::default(), &GOAL).unwrap();
    for i in 0..4 {
        for j in 0..4 {
            let r = reference.A[i][j];
            assert!(
                (a[(i, j)] - r).abs() <= 1e-12 * r.abs().max(1.0),
                "A[{i}][{j}]"
            );
        }
        assert!((b[i] - reference.B[i]).abs() <= 1e-12, "B[{i}]");
    }
    // The mass matrix behind them: m11 = m11_0 + 2b, m12 = m22 + b at th2 = 0.
    let c = AcrobotConfig::default().coeffs();
    let m = reference.M_at_upright;
    assert!((c.m11_0 + 2.0 * c.b - m[0][0]).abs() < 1e-12);
    assert!((c.m22 + c.b - m[0][1]).abs() < 1e-12);
    assert!((c.m22 - m[1][1]).abs() < 1e-12);
}

/// Central differences of the simulator's own `derivative`, at the upright and at other
/// equilibria (hanging, and link 1 up with link 2 folded down), for non-default parameters too.
#[test]
fn linearization_matches_numerical_jacobian() {
    let heavy = AcrobotConfig {
        m1: 1.7,
        m2: 0.6,
        l1: 1.3,
        lc1: 0.4,
        lc2: 0.7,
        i1: 0.35,
        i2: 0.2,
        g: 9.81,
        ..AcrobotConfig::default()
    };
    let goals = [GOAL, [1.5 * PI, 0.0, 0.0, 0.0], [PI / 2.0, -PI, 0.0, 0.0]];
    for env in [AcrobotConfig::default(), heavy] {
        let c = env.coeffs();
        for goal in goals {
            let Linearization { a, b } = linearize(&env, &goal).unwrap();
            let h = 1e-6;
            for j in 0..4 {
                let (mut plus, mut minus) = (goal, goal);
                plus[j] += h;
                minus[j] -= h;
                let fp = derivative::<f64>(&c, &plus, 0.0);
                let fm = derivative::<f64>(&c, &minus, 0.0);
                for i in 0..4 {
                    let numeric = (fp[i] - fm[i]) / (2.0 * h);
                    assert!(
                        (a[(i, j)] - numeric).abs() < 1e-7 * numeric.abs().max(1.0),
                        "goal {goal:?}: A[{i}][{j}] = {} vs {numeric}",
                        a[(i, j)]
                    );
                }
            }
            let fp = derivative::<f64>(&c, &goal, h);
            let fm = derivative::<f64>(&c, &goal, -h);
            for i in 0..4 {
                let numeric = (fp[i] - fm[i]) / (2.0 * h);
                assert!((b[i] - numeric).abs() < 1e-7 * numeric.abs().max(1.0));
            }
        }
    }
}

#[test]
fn upright_goal_is_an_equilibrium() {
    let f = derivative::<f64>(&AcrobotConfig::default().coeffs(), &GOAL, 0.0);
    assert!(f.iter().all(|x| x.abs() < 1e-12), "f(goal, 0) = {f:?}");
}

// ----- the default design against the reference ------------------------------------------------

#[test]
fn gain_matches_reference() {
    let reference = reference();
    let lqr = design();
    let worst = (0..4)
        .map(|i| ((lqr.k[i] - reference.K[i]) / reference.K[i]).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "K = {:?}, largest relative error vs lqr.json {worst:e}",
        lqr.k
    );
    for i in 0..4 {
        assert!(
            rel_close(lqr.k[i], reference.K[i], 1e-6),
            "K[{i}] = {} vs {}",
            lqr.k[i],
            reference.K[i]
        );
    }
    // The paper's printed gain (and the authors' code's), docs/control.md#lqr-design.
    let paper = [-1649.86567367, -460.15780461, -716.07110032, -278.15312267];
    for (k, p) in lqr.k.iter().zip(paper) {
        assert!(rel_close(*k, p, 1e-6), "{k} vs {p}");
    }
}

#[test]
fn riccati_solution_matches_reference_and_is_symmetric() {
    let reference = reference();
    let lqr = design();
    let worst = (0..16)
        .map(|e| {
            let (i, j) = (e / 4, e % 4);
            ((lqr.p[(i, j)] - reference.P_care[i][j]) / reference.P_care[i][j]).abs()
        })
        .fold(0.0, f64::max);
    eprintln!("P: largest relative error vs lqr.json {worst:e}");
    for i in 0..4 {
        for j in 0..4 {
            assert!(
                rel_close(lqr.p[(i, j)], reference.P_care[i][j], 1e-6),
                "P[{i}][{j}] = {} vs {}",
                lqr.p[(i, j)],
                reference.P_care[i][j]
            );
            assert_eq!(lqr.p[(i, j)], lqr.p[(j, i)]);
        }
    }
    // P is positive definite here (Q > 0).
    assert!(lqr.p.symmetric_eigen().eigenvalues.min() > 0.0);
}

#[test]
fn riccati_residual_is_small() {
    let reference = reference();
    let lqr = design();
    let a = DMatrix::from_column_slice(4, 4, lqr.a.as_slice());
    let b = DMatrix::from_column_slice(4, 1, lqr.b.as_slice());
    let q = DMatrix::from_fn(4, 4, |i, j| reference.Q[i][j]);
    let r = DMatrix::from_element(1, 1, reference.R);
    let p = DMatrix::from_column_slice(4, 4, lqr.p.as_slice());
    let residual = relative_residual(&a, &b, &q, &r, &p);
    eprintln!("default design: ||CARE residual|| / ||Q|| = {residual:e}");
    assert!(residual < 1e-9, "residual {residual:e}");
    // The library's own residual (summed in another order, so with other rounding) is as small.
    let own = lqr::care_residual(&a, &b, &q, &r, &p) / q.norm();
    eprintln!("default design: library's ||CARE residual|| / ||Q|| = {own:e}");
    assert!(own < 1e-9, "library residual {own:e}");
}

#[test]
fn eigenvalues_match_reference() {
    let reference = reference();
    let lqr = design();
    let pairs = [
        (&lqr.open_loop_eigenvalues, &reference.open_loop_eigenvalues),
        (
            &lqr.closed_loop_eigenvalues,
            &reference.closed_loop_eigenvalues_continuous,
        ),
    ];
    for (ours, theirs) in pairs {
        let theirs = sorted(theirs);
        for (x, y) in ours.iter().zip(&theirs) {
            let tol = 1e-6 * (y.0.hypot(y.1)).max(1.0);
            assert!(
                (x.0 - y.0).abs() < tol && (x.1 - y.1).abs() < tol,
                "{x:?} vs {y:?}"
            );
        }
    }
}

#[test]
fn closed_loop_is_stable_and_eigenvalues_are_sorted() {
    let lqr = design();
    assert!(lqr.closed_loop_eigenvalues.iter().all(|z| z.0 < 0.0));
    // The upright is open-loop unstable (the reason for a controller, docs/control.md#lqr).
    assert!(lqr.open_loop_eigenvalues.iter().any(|z| z.0 > 0.0));
    for w in lqr.closed_loop_eigenvalues.windows(2) {
        assert!(w[0].0 < w[1].0 || (w[0].0 == w[1].0 && w[0].1 <= w[1].1));
    }
    let acl = lqr.a - lqr.b * nalgebra::Vector4::from(lqr.k).transpose();
    let direct = DMatrix::from_column_slice(4, 4, acl.as_slice());
    assert!(max_real_part(&direct) < 0.0);
}

#[test]
fn feedback_is_the_gain_and_goal() {
    let lqr = design();
    let law = lqr.feedback();
    assert_eq!(law.gain, lqr.k);
    assert_eq!(law.goal, GOAL);
    // u = -K (obs - goal): a positive th1 error pushes with -K[0] > 0.
    let mut obs = GOAL;
    obs[0] += 0.01;
    assert!((law.torque(&obs) + lqr.k[0] * 0.01).abs() < 1e-12);
}

/// docs/model.md#timing: the law recomputed every substep is stable (about 0.82 per 0.2 s), the
/// same gain held for the whole agent step is not (about 45).
#[test]
fn discrete_spectral_radii_per_substep_and_held() {
    let env = AcrobotConfig::default();
    let lqr = design();
    let per_substep = lqr.discrete_spectral_radius(&env, true);
    let held = lqr.discrete_spectral_radius(&env, false);
    eprintln!("spectral radius per 0.2 s: per substep {per_substep}, held {held}");
    assert!(
        (per_substep - 0.82).abs() < 0.02,
        "per substep {per_substep}"
    );
    assert!((held - 45.0).abs() < 5.0, "held {held}");
    // RK4 substeps: the per-substep map must match the exact zero-order hold of the linearised
    // dynamics over each 0.01 s substep, exp(dt [[A, B], [0, 0]]) (Taylor series, converged).
    let rk4 = AcrobotConfig {
        integrator: ssac::env::Integrator::Rk4,
        ..env.clone()
    };
    let mut z = nalgebra::SMatrix::<f64, 5, 5>::zeros();
    z.fixed_view_mut::<4, 4>(0, 0).copy_from(&lqr.a);
    z.fixed_view_mut::<4, 1>(0, 4).copy_from(&lqr.b);
    let z = z * env.dt;
    let (mut exp, mut term) = (
        nalgebra::SMatrix::<f64, 5, 5>::identity(),
        nalgebra::SMatrix::<f64, 5, 5>::identity(),
    );
    for k in 1..30 {
        term = term * z / k as f64;
        exp += term;
    }
    let k_row = nalgebra::Vector4::from(lqr.k).transpose();
    let zoh = exp.fixed_view::<4, 4>(0, 0) - exp.fixed_view::<4, 1>(0, 4) * k_row;
    let zoh = DMatrix::from_column_slice(4, 4, zoh.pow(env.substeps as u32).as_slice());
    let exact = zoh
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max);
    let rk4_radius = lqr.discrete_spectral_radius(&rk4, true);
    eprintln!("RK4 per substep {rk4_radius}, exact zero-order hold {exact}");
    // RK4 is exact to O((dt |A|)^5 / 120) per substep.
    assert!((rk4_radius - exact).abs() < 1e-7, "{rk4_radius} vs {exact}");
}

/// The law balances the nonlinear acrobot at 100 Hz from a small perturbation, and the same gain
/// held for an agent step loses it (docs/model.md#timing).
#[test]
fn feedback_balances_the_simulated_acrobot() {
    let lqr = design();
    let start = [PI / 2.0 + 0.05, -0.05, 0.1, -0.1];
    let mut env = Acrobot::new(AcrobotConfig::default());
    env.reset_to(start);
    for _ in 0..50 {
        env.step(Command::Feedback(lqr.feedback()));
    }
    let err: f64 = env
        .obs()
        .iter()
        .zip(&GOAL)
        .map(|(o, g)| (o - g).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(err < 1e-3, "error after 10 s: {err}");

    let mut held = Acrobot::new(AcrobotConfig::default());
    let mut obs = held.reset_to(start);
    for _ in 0..10 {
        obs = held.step(Command::Hold(lqr.feedback().torque(&obs))).obs;
    }
    let err: f64 = obs
        .iter()
        .zip(&GOAL)
        .map(|(o, g)| (o - g).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(err > 0.5, "held gain should fall, error {err}");
}

/// The hanging equilibrium is a legitimate (if pointless) goal: the design works there too.
#[test]
fn design_about_the_hanging_equilibrium() {
    let cfg = LqrConfig {
        goal: [1.5 * PI, 0.0, 0.0, 0.0],
        ..LqrConfig::default()
    };
    let lqr = Lqr::design(&AcrobotConfig::default(), &cfg).unwrap();
    // Open loop: a pendulum's oscillations (purely imaginary eigenvalues, to rounding).
    assert!(lqr.open_loop_eigenvalues.iter().all(|z| z.0.abs() < 1e-9));
    assert!(lqr.closed_loop_eigenvalues.iter().all(|z| z.0 < 0.0));
}

// ----- config ------------------------------------------------------------------------------

#[test]
fn default_config_is_spec_and_round_trips() {
    let reference = reference();
    let cfg = LqrConfig::default();
    assert_eq!(cfg.q, reference.Q);
    assert_eq!(cfg.r, reference.R);
    assert_eq!(cfg.goal, [PI / 2.0, 0.0, 0.0, 0.0]);
    let json = serde_json::to_string(&cfg).unwrap();
    assert_eq!(serde_json::from_str::<LqrConfig>(&json).unwrap(), cfg);
    // Missing keys take the defaults; unknown keys are refused.
    let partial: LqrConfig = toml::from_str("r = 2.0").unwrap();
    assert_eq!(partial.r, 2.0);
    assert_eq!(partial.q, cfg.q);
    assert!(toml::from_str::<LqrConfig>("rr = 2.0").is_err());
}

// ----- the Riccati solver on its own --------------------------------------------------------

/// Scalar CARE `2 a p - p^2 b^2 / r + q = 0`: `p = r (a + sqrt(a^2 + b^2 q / r)) / b^2`.
#[test]
fn scalar_care_closed_form() {
    let cases = [
        (1.0, 1.0, 1.0, 1.0),
        (-2.0, 0.5, 3.0, 0.1),
        (10.0, -3.0, 100.0, 7.0),
        // q = 0 with an unstable a: the optimal law mirrors the pole, p = 2 a r / b^2.
        (0.8, 2.0, 0.0, 1.5),
        // q = 0 with a stable a: doing nothing is optimal.
        (-0.8, 2.0, 0.0, 1.5),
    ];
    for (a, b, q, r) in cases {
        let p = solve_care(
            &dm(1, 1, &[a]),
            &dm(1, 1, &[b]),
            &dm(1, 1, &[q]),
            &dm(1, 1, &[r]),
        )
        .unwrap()[(0, 0)];
        let exact = r * (a + (a * a + b * b * q / r).sqrt()) / (b * b);
        assert!(
            (p - exact).abs() <= 1e-12 * exact.abs().max(1.0),
            "a={a} b={b} q={q} r={r}: {p} vs {exact}"
        );
        assert!(a - b * b * p / r < 0.0);
    }
}

/// Double integrator with Q = I, R = 1: `P = [[sqrt 3, 1], [1, sqrt 3]]`.
#[test]
fn double_integrator_closed_form() {
    let p = solve_care(
        &dm(2, 2, &[0.0, 1.0, 0.0, 0.0]),
        &dm(2, 1, &[0.0, 1.0]),
        &DMatrix::identity(2, 2),
        &dm(1, 1, &[1.0]),
    )
    .unwrap();
    let s3 = 3f64.sqrt();
    let exact = dm(2, 2, &[s3, 1.0, 1.0, s3]);
    assert!((p - &exact).norm() < 1e-12);
}

/// Random (seeded) systems, several inputs, semi-definite Q: the residual is at rounding level
/// and the closed loop is stable.
#[test]
fn random_controllable_systems() {
    let mut rng = seeded(2024);
    for trial in 0..40 {
        let n = 1 + trial % 6;
        let m = 1 + trial % 3;
        let mut rand_mat = |r: usize, c: usize, s: f64| {
            DMatrix::from_fn(r, c, |_, _| s * rng.random_range(-1.0..1.0))
        };
        let a = rand_mat(n, n, 3.0);
        let b = rand_mat(n, m, 1.0);
        // Q = C'C with a rank-deficient C for odd trials (semi-definite), R = D'D + I.
        let c = rand_mat(if trial % 2 == 1 { n.div_ceil(2) } else { n }, n, 2.0);
        let d = rand_mat(m, m, 1.0);
        let q = c.transpose() * &c + DMatrix::identity(n, n) * 1e-3;
        let q = if trial % 2 == 1 {
            c.transpose() * &c
        } else {
            q
        };
        let r = d.transpose() * &d + DMatrix::identity(m, m);
        if check_controllable(&a, &b).is_err() {
            continue;
        }
        let p = match solve_care(&a, &b, &q, &r) {
            Ok(p) => p,
            // Semi-definite Q may leave an unobservable imaginary-axis mode (measure zero).
            Err(e) => panic!("trial {trial} (n={n}, m={m}): {e}"),
        };
        let residual = relative_residual(&a, &b, &q, &r, &p);
        assert!(
            residual < 1e-9,
            "trial {trial} (n={n}, m={m}): residual {residual:e}"
        );
        assert!((&p - p.transpose()).norm() <= 1e-12 * p.norm());
        let closed = &a - &b * r.clone().try_inverse().unwrap() * b.transpose() * &p;
        assert!(max_real_part(&closed) < 0.0, "trial {trial}: unstable");
    }
}

// ----- every way the design refuses -------------------------------------------------------

fn design_with(cfg: LqrConfig) -> Result<Lqr, LqrError> {
    Lqr::design(&AcrobotConfig::default(), &cfg)
}

#[test]
fn refuses_q_with_a_negative_eigenvalue() {
    let mut cfg = LqrConfig::default();
    cfg.q[0][0] = -10.0;
    let err = design_with(cfg).unwrap_err();
    match &err {
        LqrError::NotPositiveSemiDefinite {
            name,
            min_eigenvalue,
        } => {
            assert_eq!(name, "lqr.q");
            assert!(*min_eigenvalue < 0.0);
        }
        other => panic!("wrong error: {other}"),
    }
    let msg = err.to_string();
    assert!(msg.starts_with("lqr.q is not positive semi-definite: smallest eigenvalue -"));
}

#[test]
fn refuses_asymmetric_q() {
    let mut cfg = LqrConfig::default();
    cfg.q[1][0] = -400.0;
    let err = design_with(cfg).unwrap_err();
    assert!(
        matches!(&err, LqrError::NotSymmetric { name, row: 0, col: 1, .. } if name == "lqr.q"),
        "{err}"
    );
}

#[test]
fn refuses_non_positive_r() {
    for r in [0.0, -0.5] {
        let cfg = LqrConfig {
            r,
            ..LqrConfig::default()
        };
        let err = design_with(cfg).unwrap_err();
        assert!(
            matches!(&err, LqrError::NotPositiveDefinite { name, .. } if name == "lqr.r"),
            "{err}"
        );
    }
    // The general solver: a 2 x 2 R with a negative eigenvalue, and a singular one.
    let a = DMatrix::identity(2, 2);
    let b = DMatrix::identity(2, 2);
    let q = DMatrix::identity(2, 2);
    for r in [
        dm(2, 2, &[1.0, 2.0, 2.0, 1.0]),
        dm(2, 2, &[1.0, 1.0, 1.0, 1.0]),
    ] {
        assert!(matches!(
            solve_care(&a, &b, &q, &r),
            Err(LqrError::NotPositiveDefinite { .. })
        ));
    }
    assert!(matches!(
        solve_care(&a, &b, &q, &dm(2, 2, &[1.0, 0.5, 0.0, 1.0])),
        Err(LqrError::NotSymmetric { .. })
    ));
}

#[test]
fn refuses_non_finite_entries() {
    let mut cfg = LqrConfig::default();
    cfg.q[2][3] = f64::NAN;
    let err = design_with(cfg).unwrap_err();
    assert!(
        matches!(&err, LqrError::NotFinite { entry, .. } if entry == "lqr.q[2][3]"),
        "{err}"
    );
    let cfg = LqrConfig {
        r: f64::INFINITY,
        ..LqrConfig::default()
    };
    assert!(matches!(
        design_with(cfg),
        Err(LqrError::NotFinite { entry, .. }) if entry == "lqr.r"
    ));
    let mut cfg = LqrConfig::default();
    cfg.goal[1] = f64::NAN;
    assert!(matches!(
        design_with(cfg),
        Err(LqrError::NotFinite { entry, .. }) if entry == "lqr.goal[1]"
    ));
    // The general solver names the matrix.
    let mut a = DMatrix::identity(2, 2);
    a[(1, 0)] = f64::NAN;
    let err = solve_care(
        &a,
        &DMatrix::identity(2, 1),
        &DMatrix::identity(2, 2),
        &DMatrix::identity(1, 1),
    )
    .unwrap_err();
    assert!(
        matches!(&err, LqrError::NotFinite { entry, .. } if entry == "A[1][0]"),
        "{err}"
    );
    // A NaN model parameter is caught by the model's own validation.
    let env = AcrobotConfig {
        m1: f64::NAN,
        ..AcrobotConfig::default()
    };
    assert!(matches!(
        Lqr::design(&env, &LqrConfig::default()),
        Err(LqrError::InvalidModel(_))
    ));
}

#[test]
fn refuses_uncontrollable_pairs() {
    // B = 0: rank 0.
    let a = DMatrix::from_column_slice(
        4,
        4,
        linearize(&AcrobotConfig::default(), &GOAL)
            .unwrap()
            .a
            .as_slice(),
    );
    let zero = DMatrix::zeros(4, 1);
    assert_eq!(controllability_rank(&a, &zero).unwrap(), 0);
    assert!(matches!(
        check_controllable(&a, &zero),
        Err(LqrError::Uncontrollable { rank: 0, n: 4 })
    ));
    // The Riccati solver on its own sees that nothing stabilises the unstable upright.
    assert!(matches!(
        solve_care(
            &a,
            &zero,
            &DMatrix::identity(4, 4),
            &DMatrix::identity(1, 1)
        ),
        Err(LqrError::NoStabilisingSolution(_))
    ));
    // Without gravity the linearised acrobot is a double integrator pushed along one direction:
    // rank 2. The design must say so rather than return a gain.
    let no_gravity = AcrobotConfig {
        g: 0.0,
        ..AcrobotConfig::default()
    };
    let err = Lqr::design(&no_gravity, &LqrConfig::default()).unwrap_err();
    assert!(
        matches!(err, LqrError::Uncontrollable { rank: 2, n: 4 }),
        "{err}"
    );
    assert!(err.to_string().contains("rank 2 < 4"));
}

#[test]
fn refuses_dimension_mismatch() {
    let a = DMatrix::identity(4, 4);
    let q = DMatrix::identity(4, 4);
    let r = DMatrix::identity(1, 1);
    let cases = [
        (
            DMatrix::identity(4, 3),
            DMatrix::zeros(3, 1),
            q.clone(),
            r.clone(),
        ),
        (a.clone(), DMatrix::zeros(3, 1), q.clone(), r.clone()),
        (
            a.clone(),
            DMatrix::zeros(4, 0),
            q.clone(),
            DMatrix::zeros(0, 0),
        ),
        (
            a.clone(),
            DMatrix::zeros(4, 1),
            DMatrix::identity(3, 3),
            r.clone(),
        ),
        (
            a.clone(),
            DMatrix::zeros(4, 1),
            q.clone(),
            DMatrix::identity(2, 2),
        ),
        (
            DMatrix::zeros(0, 0),
            DMatrix::zeros(0, 1),
            DMatrix::zeros(0, 0),
            r.clone(),
        ),
    ];
    for (a, b, q, r) in cases {
        assert!(matches!(
            solve_care(&a, &b, &q, &r),
            Err(LqrError::DimensionMismatch(_))
        ));
    }
    assert!(matches!(
        controllability_rank(&DMatrix::identity(4, 4), &DMatrix::zeros(2, 1)),
        Err(LqrError::DimensionMismatch(_))
    ));
}

#[test]
fn refuses_a_goal_that_is_not_an_equilibrium() {
    for goal in [
        [1.0, 0.0, 0.0, 0.0],
        [PI / 2.0, 0.0, 0.3, 0.0],
        [PI / 2.0, 0.5, 0.0, 0.0],
    ] {
        let cfg = LqrConfig {
            goal,
            ..LqrConfig::default()
        };
        let err = design_with(cfg).unwrap_err();
        assert!(matches!(err, LqrError::NotAnEquilibrium { .. }), "{err}");
        assert!(err.to_string().contains("is not an equilibrium"));
    }
}

#[test]
fn refuses_an_unwrapped_goal() {
    // -3pi/2 is the upright too, but the law compares the goal with wrapped observations.
    let cfg = LqrConfig {
        goal: [-1.5 * PI, 0.0, 0.0, 0.0],
        ..LqrConfig::default()
    };
    assert!(matches!(
        design_with(cfg),
        Err(LqrError::GoalNotWrapped { .. })
    ));
}

#[test]
fn a_design_from_a_written_config_is_bitwise_the_same() {
    // Evaluation rebuilds the LQR from the run's config.toml: the TOML round trip of the
    // environment and LQR sections must give the very same gain, bit for bit.
    let mut config = ssac::config::Config::default();
    config.env.m2 = 1.0 / 3.0;
    config.lqr.r = 0.1 + 0.2;
    let text = config.to_toml().expect("serialises");
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("config.toml");
    std::fs::write(&file, text).expect("writes");
    let back = ssac::config::Config::load(Some(&file), &[]).expect("loads");
    let a = Lqr::design(&config.env, &config.lqr).expect("design");
    let b = Lqr::design(&back.env, &back.lqr).expect("design");
    assert_eq!(a.k.map(f64::to_bits), b.k.map(f64::to_bits));
    assert_eq!(a.p.map(f64::to_bits), b.p.map(f64::to_bits));
    let m: Matrix4<f64> = design().p;
    assert!(m.iter().all(|x| x.is_finite()));
}
