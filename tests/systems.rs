//! The chain systems against the independent reference data in `tests/data/systems/` (see
//! `tests/data/README.md`): derived constants, every open-loop trajectory and the closed-loop
//! LQR rollouts, scalar and batched; and the paper's acrobot written in the pivot family
//! against the hand-written `Acrobot`.

#![allow(clippy::needless_range_loop)]

use std::f64::consts::PI;
use std::path::Path;
use std::sync::Arc;

use serde_json::Value;
use ssac::env::Command;
use ssac::env::chain::MAX_STATE;
use ssac::env::system::{self, System};
use ssac::env::{Acrobot, AcrobotConfig, ChainBatch, ChainEnv, ChainStep, Gain, Input};
use ssac::rng::seeded;

/// Reference-data file name → command-line name.
const FILES: [(&str, &str); 6] = [
    ("acrobot_dfki", "acrobot-realaigym"),
    ("pendubot_dfki", "pendubot-realaigym"),
    ("cartpole", "cartpole"),
    ("double_cartpole", "double-cartpole"),
    ("triple_cartpole", "triple-cartpole"),
    ("acrobot_paper", "acrobot-paper-chain"),
];

fn load(file: &str) -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/systems")
        .join(format!("{file}.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    serde_json::from_str(&text).unwrap()
}

fn vec(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn rows(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().unwrap().iter().map(vec).collect()
}

fn system(name: &str) -> Arc<System> {
    Arc::new(system::builtin(name).unwrap())
}

/// The paper's reference file is in SPEC's coordinates (`th1 = q1 + π/2`, reward `h`).
fn is_paper(file: &str) -> bool {
    file == "acrobot_paper"
}

fn to_ours(file: &str, s: &[f64]) -> Vec<f64> {
    let mut s = s.to_vec();
    if is_paper(file) {
        s[0] -= PI / 2.0;
    }
    s
}

/// SPEC's reward `h` → ours `(1 + h/L) / 2` with L = 2.
fn reward_to_ours(file: &str, r: f64) -> f64 {
    if is_paper(file) {
        0.5 * (1.0 + r / 2.0)
    } else {
        r
    }
}

/// The README's step limits: `(c9, c6)`, each the smaller non-null of the deviation steps
/// against the 40-digit and the independent float64 runs (1-based; `None` = never).
fn limits(run: &Value) -> (Option<u64>, Option<u64>) {
    let first = |key: &str| {
        [
            "first_step_dev_exceeds_vs_mpmath40",
            "first_step_dev_exceeds_vs_independent_float64",
        ]
        .iter()
        .filter_map(|f| run[f][key].as_u64())
        .min()
    };
    (first("1e-09"), first("1e-06"))
}

/// Angular distance modulo 2π.
fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(2.0 * PI);
    d.min(2.0 * PI - d)
}

/// Compares one simulated run with a reference run. `strict`: 1e-9 at every step (runs that
/// are not chaotic). Otherwise the chaos-aware rule of the reference data: 1e-6 before c9 and
/// 1e-4 from c9 up to c6, and only finiteness and the reward range after. Returns the largest
/// state deviation seen before c9.
fn check_run(
    file: &str,
    sys: &System,
    label: &str,
    reference: &Value,
    steps: &[ChainStep],
    states: &[[f64; MAX_STATE]],
    strict: bool,
) -> f64 {
    let dim = sys.state_dim();
    let (c9, c6) = limits(reference);
    let raw = rows(&reference["raw_state"]);
    let obs = rows(&reference["obs"]);
    let rewards = vec(&reference["reward"]);
    let terminated: Vec<bool> = reference["terminated"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_bool().unwrap())
        .collect();
    assert_eq!(raw.len(), steps.len(), "{file} {label}: step count");
    let mut worst = 0.0f64;
    for (k, (r, s)) in steps.iter().zip(states).enumerate() {
        let t = k as u64 + 1;
        let tol = match (c9, c6) {
            _ if strict => 1e-9,
            (None, _) => 1e-6,
            (Some(c9), _) if t < c9 => 1e-6,
            (_, Some(c6)) if t >= c6 => f64::INFINITY,
            _ => 1e-4,
        };
        let expect = to_ours(file, &raw[k]);
        if tol.is_infinite() {
            assert!(
                s[..dim].iter().all(|x| x.is_finite()),
                "{file} {label} step {t}"
            );
            assert!((0.0..=1.0).contains(&r.reward));
            continue;
        }
        let dev = (0..dim)
            .map(|i| (s[i] - expect[i]).abs())
            .fold(0.0, f64::max);
        assert!(
            dev <= tol,
            "{file} {label} step {t}: state deviates by {dev:e} > {tol:e}\n ours {:?}\n ref  {:?}",
            &s[..dim],
            expect
        );
        if c9.is_none_or(|c9| t < c9) {
            worst = worst.max(dev);
        }
        let o_ref = to_ours(file, &obs[k]);
        for i in 0..dim {
            let d = if sys.is_angle(i) {
                angle_diff(r.obs[i], o_ref[i])
            } else {
                (r.obs[i] - o_ref[i]).abs()
            };
            assert!(
                d <= tol,
                "{file} {label} step {t}: obs[{i}] deviates by {d:e}"
            );
            if sys.is_angle(i) {
                assert!(
                    (-PI..PI).contains(&r.obs[i]),
                    "{file} {label}: obs[{i}] not wrapped"
                );
            }
        }
        let rr = reward_to_ours(file, rewards[k]);
        assert!(
            (r.reward - rr).abs() <= tol,
            "{file} {label} step {t}: reward {} vs {rr}",
            r.reward
        );
        assert_eq!(
            r.terminated, terminated[k],
            "{file} {label} step {t}: terminated"
        );
    }
    worst
}

#[test]
fn derived_constants_match_the_table() {
    // (name, a, J, C12, C13, C23) from docs/systems.md (the reference table, 8 digits).
    type Row<'a> = (&'a str, &'a [f64], &'a [f64], &'a [f64]);
    let table: [Row; 5] = [
        ("acrobot-paper-chain", &[1.5, 0.5], &[1.45, 1.25], &[0.5]),
        (
            "acrobot-realaigym",
            &[0.22980559, 0.15995332],
            &[0.05690991, 0.05086985],
            &[0.03199066],
        ),
        ("cartpole", &[0.05], &[0.0333333], &[]),
        ("double-cartpole", &[0.45, 0.15], &[0.24, 0.06], &[0.09]),
        (
            "triple-cartpole",
            &[0.75, 0.45, 0.15],
            &[0.42, 0.24, 0.06],
            &[0.27, 0.09, 0.09],
        ),
    ];
    for (name, a, j, c) in table {
        let s = system(name);
        let ch = s.chain();
        for i in 0..a.len() {
            assert!((ch.a[i] - a[i]).abs() < 5e-9, "{name} a[{i}] = {}", ch.a[i]);
            assert!((ch.j[i] - j[i]).abs() < 5e-8, "{name} J[{i}] = {}", ch.j[i]);
        }
        let pairs = [(0, 1), (0, 2), (1, 2)];
        for (v, &(i, k)) in c.iter().zip(&pairs) {
            assert!(
                (ch.c[i][k] - v).abs() < 5e-9,
                "{name} C{}{} = {}",
                i + 1,
                k + 1,
                ch.c[i][k]
            );
            assert_eq!(ch.c[i][k], ch.c[k][i]);
        }
    }
    // The pendubot is the same double pendulum with the motor at the shoulder.
    let (a, p) = (system("acrobot-realaigym"), system("pendubot-realaigym"));
    assert_eq!(a.chain().a, p.chain().a);
    assert_eq!((a.chain().actuated, p.chain().actuated), (1, 0));
}

#[test]
fn configs_match_the_reference_files() {
    for (file, name) in FILES {
        let d = load(file);
        let c = &d["config"];
        let s = system(name);
        let spec = s.spec();
        assert_eq!(vec(&c["m"]), spec.m, "{file} m");
        assert_eq!(vec(&c["l"]), spec.l, "{file} l");
        assert_eq!(vec(&c["lc"]), spec.lc, "{file} lc");
        let inertia = vec(&c["I_com"]);
        for (x, y) in inertia.iter().zip(&spec.inertia) {
            assert!((x - y).abs() < 1e-15, "{file} I_com");
        }
        assert_eq!(c["g"].as_f64(), Some(spec.g));
        assert_eq!(c["u_max"].as_f64(), Some(spec.u_max));
        assert_eq!(c["dt"].as_f64(), Some(spec.dt));
        assert_eq!(
            c["substeps_per_agent_step"].as_u64(),
            Some(spec.substeps as u64)
        );
        assert_eq!(
            c["episode_agent_steps"].as_u64(),
            Some(spec.episode_steps as u64)
        );
        assert_eq!(c["x_max"].as_f64(), spec.x_max, "{file} x_max");
        assert_eq!(c["m_cart"].as_f64(), spec.m_cart, "{file} m_cart");
        let crit = &d["success_criterion"];
        assert_eq!(crit["eps"].as_f64(), Some(spec.criterion.threshold));
        assert_eq!(
            crit["last_agent_steps"].as_u64(),
            Some(spec.criterion.lookback as u64)
        );
        if !is_paper(file) {
            assert_eq!(
                to_ours(file, &vec(&c["hanging"])),
                s.hanging(),
                "{file} hanging"
            );
        }
    }
}

/// Every open-loop trajectory of every file, one scalar environment each.
#[test]
fn open_loop_trajectories_scalar() {
    for (file, name) in FILES {
        let d = load(file);
        let sys = system(name);
        let mut worst = 0.0f64;
        for t in d["trajectories"].as_array().unwrap() {
            let label = t["name"].as_str().unwrap();
            let mut env = ChainEnv::new(sys.clone());
            env.reset_to(&to_ours(file, &vec(&t["init_state"])));
            let mut steps = Vec::new();
            let mut states = Vec::new();
            for &a in &vec(&t["actions"]) {
                steps.push(env.step(Input::Hold(a)));
                let mut s = [0.0; MAX_STATE];
                s[..sys.state_dim()].copy_from_slice(env.state());
                states.push(s);
            }
            for (r, &u) in steps.iter().zip(&vec(&t["applied_torque"])) {
                assert_eq!(r.input, u, "{file} {label}: applied input");
            }
            for (k, r) in steps.iter().enumerate() {
                assert_eq!(
                    r.truncated,
                    k + 1 >= sys.episode_steps(),
                    "{file} {label}: truncated"
                );
            }
            worst = worst.max(check_run(file, &sys, label, t, &steps, &states, false));
        }
        // The README's third implementation reached 1.5e-9 before c9; so should we.
        eprintln!("{file}: scalar, largest state deviation before c9 {worst:.2e}");
        assert!(worst < 1e-8, "{file}: {worst:e} before c9");
    }
}

/// The same trajectories, all of a file in one batch (one SIMD register holds seven).
#[test]
fn open_loop_trajectories_batched() {
    for (file, name) in FILES {
        let d = load(file);
        let sys = system(name);
        let trajs = d["trajectories"].as_array().unwrap();
        let inits: Vec<Vec<f64>> = trajs
            .iter()
            .map(|t| to_ours(file, &vec(&t["init_state"])))
            .collect();
        let actions: Vec<Vec<f64>> = trajs.iter().map(|t| vec(&t["actions"])).collect();
        let mut batch = ChainBatch::new(sys.clone());
        batch.reset_to(&inits);
        let mut out = vec![ChainStep::default(); inits.len()];
        let mut steps = vec![Vec::new(); inits.len()];
        let mut states = vec![Vec::new(); inits.len()];
        for k in 0..actions[0].len() {
            let inputs: Vec<Input> = actions.iter().map(|a| Input::Hold(a[k])).collect();
            batch.step(&inputs, &mut out);
            for j in 0..inits.len() {
                steps[j].push(out[j]);
                states[j].push(batch.state(j));
            }
        }
        for (j, t) in trajs.iter().enumerate() {
            let label = format!("{} (batched)", t["name"].as_str().unwrap());
            let worst = check_run(file, &sys, &label, t, &steps[j], &states[j], false);
            assert!(worst < 1e-8, "{file} {label}: {worst:e} before c9");
        }
    }
}

/// The closed-loop rollouts with the reference gain: recomputed every substep (not chaotic:
/// 1e-9 at every step, and it balances) and held for an agent step (chaos rule), scalar and
/// batched (one lane each way in one register).
#[test]
fn lqr_rollouts_with_the_reference_gain() {
    for (file, name) in FILES {
        let d = load(file);
        let sys = system(name);
        let gain = Gain::new(&vec(&d["lqr"]["K"]));
        let ro = &d["lqr_rollouts"]["rollouts"][0];
        let init = to_ours(file, &vec(&ro["init_state"]));
        let every = &ro["every_substep"];
        let held = &ro["held_one_agent_step"];
        let n = rows(&every["raw_state"]).len();
        let dim = sys.state_dim();

        // Scalar.
        let mut env = ChainEnv::new(sys.clone());
        env.reset_to(&init);
        let mut inputs = Vec::new();
        let (mut steps, mut states) = (Vec::new(), Vec::new());
        for _ in 0..n {
            steps.push(env.step_recorded(Input::Feedback(gain), |_, u| inputs.push(u)));
            let mut s = [0.0; MAX_STATE];
            s[..dim].copy_from_slice(env.state());
            states.push(s);
        }
        assert_eq!(
            limits(every),
            (None, None),
            "{file}: every-substep run is regular"
        );
        check_run(
            file,
            &sys,
            "lqr every substep",
            every,
            &steps,
            &states,
            true,
        );
        let expect_u = vec(&every["torque_per_substep"]);
        assert_eq!(inputs.len(), expect_u.len());
        for (k, (u, e)) in inputs.iter().zip(&expect_u).enumerate() {
            assert!(
                (u - e).abs() < 1e-9 * e.abs().max(1.0),
                "{file} substep {k}: {u} vs {e}"
            );
        }
        let obs: Vec<Vec<f64>> = steps.iter().map(|r| r.obs[..dim].to_vec()).collect();
        assert!(every["balanced_T"].as_bool().unwrap());
        assert!(
            sys.is_balanced(&obs),
            "{file}: the LQR every substep balances"
        );

        let mut env = ChainEnv::new(sys.clone());
        env.reset_to(&init);
        let (mut hsteps, mut hstates) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let u = gain.input(&env.obs()[..dim]);
            hsteps.push(env.step(Input::Hold(u)));
            let mut s = [0.0; MAX_STATE];
            s[..dim].copy_from_slice(env.state());
            hstates.push(s);
        }
        // SPEC wraps th1 to [0, 2pi) where the family wraps q1 = th1 - pi/2 to [-pi, pi): once
        // the falling acrobot passes q1 < -pi/2 the held law sees an angle 2 pi apart, so the
        // paper's held run is not the family's held run (the every-substep run stays upright).
        if is_paper(file) {
            continue;
        }
        check_run(file, &sys, "lqr held", held, &hsteps, &hstates, false);
        let hobs: Vec<Vec<f64>> = hsteps.iter().map(|r| r.obs[..dim].to_vec()).collect();
        assert_eq!(
            sys.is_balanced(&hobs),
            held["balanced_T"].as_bool().unwrap(),
            "{file}: held LQR balanced_T"
        );

        // Batched: lane 0 under feedback, lane 1 holding what the scalar run held.
        let mut batch = ChainBatch::new(sys.clone());
        batch.reset_to(&[init.clone(), init.clone()]);
        let mut out = vec![ChainStep::default(); 2];
        let (mut bsteps, mut bstates) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let u = gain.input(
                &{
                    let mut o = [0.0; MAX_STATE];
                    sys.observe(&batch.state(1), &mut o);
                    o
                }[..dim],
            );
            batch.step(&[Input::Feedback(gain), Input::Hold(u)], &mut out);
            bsteps.push(out[0]);
            bstates.push(batch.state(0));
        }
        check_run(
            file,
            &sys,
            "lqr every substep (batched)",
            every,
            &bsteps,
            &bstates,
            true,
        );
    }
}

/// The paper's acrobot in the pivot family equals the hand-written `Acrobot` (SPEC's
/// coordinates, `th1 = q1 + π/2`) to 1e-12: the derivative at random states, and one agent
/// step (20 Euler substeps) from random states under held torques and under the LQR.
#[test]
fn pivot_family_acrobot_matches_the_hand_written_one() {
    let sys = system("acrobot-paper-chain");
    let config = AcrobotConfig::default();
    let coeffs = config.coeffs();
    let mut rng = seeded(7);
    use rand::Rng as _;
    let mut worst = 0.0f64;
    for _ in 0..2000 {
        let th: [f64; 4] = [
            rng.random_range(-4.0..4.0),
            rng.random_range(-4.0..4.0),
            rng.random_range(-8.0..8.0),
            rng.random_range(-8.0..8.0),
        ];
        let tau = rng.random_range(-25.0..25.0);
        let hand = ssac::env::acrobot::derivative::<f64>(&coeffs, &th, tau);
        let mut s = [0.0; MAX_STATE];
        s[..4].copy_from_slice(&to_ours("acrobot_paper", &th));
        let ours = sys.chain().derivative::<f64>(&s, tau);
        for i in 0..4 {
            let d = (ours[i] - hand[i]).abs() / hand[i].abs().max(1.0);
            worst = worst.max(d);
            assert!(
                d < 1e-12,
                "derivative {i} at {th:?}: {} vs {}",
                ours[i],
                hand[i]
            );
        }
    }
    let k = [-1649.86567367, -460.15780461, -716.07110032, -278.15312267];
    let law = ssac::env::LinearFeedback {
        gain: k,
        goal: ssac::env::GOAL,
    };
    for trial in 0..400 {
        let feedback = trial % 2 == 1;
        // Under feedback, stay where SPEC's wrap of th1 to [0, 2pi) and the family's wrap of q1
        // to [-pi, pi) give the same angle error (q1 in [-pi/2, pi)): near the upright.
        let spread = if feedback {
            [0.3, 0.3, 0.5, 0.5]
        } else {
            [3.0; 4]
        };
        let th: [f64; 4] = [
            PI / 2.0 + rng.random_range(-spread[0]..spread[0]),
            rng.random_range(-spread[1]..spread[1]),
            rng.random_range(-spread[2]..spread[2]),
            rng.random_range(-spread[3]..spread[3]),
        ];
        let (command, input) = if !feedback {
            let tau = rng.random_range(-30.0..30.0);
            (Command::Hold(tau), Input::Hold(tau))
        } else {
            (Command::Feedback(law), Input::Feedback(Gain::new(&k)))
        };
        let mut hand = Acrobot::new(config.clone());
        hand.reset_to(th);
        let h = hand.step(command);
        let mut env = ChainEnv::new(sys.clone());
        env.reset_to(&to_ours("acrobot_paper", &th));
        let r = env.step(input);
        let expect = to_ours("acrobot_paper", &hand.state());
        for i in 0..4 {
            let d = (env.state()[i] - expect[i]).abs() / expect[i].abs().max(1.0);
            assert!(
                d < 1e-12,
                "trial {trial} comp {i}: {} vs {}",
                env.state()[i],
                expect[i]
            );
        }
        assert!((r.input - h.torque).abs() < 1e-12 * h.torque.abs().max(1.0));
        // The family's reward is the paper's tip height rescaled.
        assert!((r.reward - reward_to_ours("acrobot_paper", h.reward)).abs() < 1e-12);
    }
    eprintln!(
        "pivot family vs hand-written acrobot: worst relative derivative difference {worst:e}"
    );
}

#[test]
fn rail_exit_terminates_and_the_time_limit_truncates() {
    let sys = system("cartpole");
    let mut env = ChainEnv::new(sys.clone());
    env.reset_to(&sys.hanging());
    let mut k = 0;
    loop {
        k += 1;
        let r = env.step(Input::Hold(10.0));
        if r.terminated {
            assert!(env.state()[0] > 2.4);
            break;
        }
        assert!(k < 200, "a constant 10 N push leaves the rail");
    }
    let mut env = ChainEnv::new(sys.clone());
    env.reset_to(&sys.hanging());
    for k in 1..=200 {
        let r = env.step(Input::Hold(0.0));
        assert!(!r.terminated);
        assert_eq!(r.truncated, k == 200);
    }
}

#[test]
fn a_user_defined_system_loads_from_toml() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/acrobot-3link.toml");
    let s = System::from_toml_file(&path).unwrap();
    assert_eq!(s.state_dim(), 6);
    assert_eq!(s.chain().actuated, 1, "joint 2, 0-based");
    // Hanging at rest is an equilibrium: nothing moves without input.
    let mut env = ChainEnv::new(Arc::new(s.clone()));
    env.reset_to(&s.hanging());
    for _ in 0..20 {
        env.step(Input::Hold(0.0));
    }
    let d: f64 = env
        .state()
        .iter()
        .zip(s.hanging())
        .map(|(a, b)| (a - b).abs())
        .sum();
    assert!(d < 1e-9, "{:?}", env.state());
    // Through the registry's resolver, too, and a bad file names the field.
    assert_eq!(system::resolve(path.to_str().unwrap()).unwrap(), s);
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("u_max = ", "u_max = -");
    std::fs::write(&bad, text).unwrap();
    let err = System::from_toml_file(&bad).unwrap_err();
    assert!(err.contains("u_max"), "{err}");
    let typo = dir.path().join("typo.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("inertia", "inertias");
    std::fs::write(&typo, text).unwrap();
    let err = System::from_toml_file(&typo).unwrap_err();
    assert!(err.contains("inertia"), "{err}");
}

fn close(x: f64, y: f64, rtol: f64) -> bool {
    (x - y).abs() <= rtol * y.abs().max(1.0)
}

/// The LQR of every system from its own linearisation: A and B to 1e-9, K and P to a relative
/// 1e-6, the eigenvalues and both spectral radii per agent step to 1e-6.
#[test]
fn lqr_matches_the_reference() {
    use ssac::control::SystemLqr;
    use ssac::control::chain_lqr::numerical_jacobian;
    for (file, name) in FILES {
        let d = load(file);
        let l = &d["lqr"];
        let sys = system(name);
        let lqr = SystemLqr::design(&sys).unwrap_or_else(|e| panic!("{file}: {e}"));
        let n = sys.state_dim();
        let (a_ref, b_ref, p_ref) = (rows(&l["A"]), vec(&l["B"]), rows(&l["P_care"]));
        for i in 0..n {
            for j in 0..n {
                assert!(
                    close(lqr.a[(i, j)], a_ref[i][j], 1e-9),
                    "{file} A[{i}][{j}]"
                );
                let p = p_ref[i][j];
                assert!(
                    (lqr.p[(i, j)] - p).abs() <= 1e-6 * p.abs().max(1e-6 * lqr.p.amax()),
                    "{file} P[{i}][{j}] = {} vs {p}",
                    lqr.p[(i, j)]
                );
            }
            assert!(close(lqr.b[(i, 0)], b_ref[i], 1e-9), "{file} B[{i}]");
        }
        let k_ref = vec(&l["K"]);
        for (i, (k, r)) in lqr.k.iter().zip(&k_ref).enumerate() {
            assert!(
                (k - r).abs() <= 1e-6 * r.abs(),
                "{file} K[{i}] = {k} vs {r}"
            );
        }
        for (key, ours) in [
            ("open_loop_eigenvalues", &lqr.open_loop_eigenvalues),
            ("closed_loop_eigenvalues", &lqr.closed_loop_eigenvalues),
        ] {
            let mut theirs: Vec<(f64, f64)> = rows(&l[key]).iter().map(|z| (z[0], z[1])).collect();
            theirs.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1)));
            assert_eq!(ours.len(), theirs.len());
            for (z, w) in ours.iter().zip(&theirs) {
                assert!(
                    close(z.0, w.0, 1e-6) && close(z.1, w.1, 1e-6),
                    "{file} {key}: {z:?} vs {w:?}"
                );
            }
        }
        let every = lqr.spectral_radius(&sys, true);
        let held = lqr.spectral_radius(&sys, false);
        let every_ref = l["spectral_radius_per_agent_step_lqr_every_substep"]
            .as_f64()
            .unwrap();
        let held_ref = l["spectral_radius_per_agent_step_lqr_held_one_agent_step"]
            .as_f64()
            .unwrap();
        assert!(
            (every - every_ref).abs() < 1e-6,
            "{file}: rho every {every} vs {every_ref}"
        );
        assert!(
            close(held, held_ref, 1e-6),
            "{file}: rho held {held} vs {held_ref}"
        );
        assert_eq!(
            held < 1.0,
            l["held_one_agent_step_is_stable"].as_bool().unwrap()
        );
        // The analytic linearisation is the numerical Jacobian of the dynamics.
        let (a_num, b_num) = numerical_jacobian(&sys);
        assert!(
            (&lqr.a - a_num).amax() < 1e-7 * lqr.a.amax(),
            "{file}: A vs Jacobian"
        );
        assert!(
            (&lqr.b - b_num).amax() < 1e-7 * lqr.b.amax(),
            "{file}: B vs Jacobian"
        );
        eprintln!("{file}: rho {every:.4} every substep, {held:.3} held");
    }
}

/// Our own LQR reproduces the closed-loop reference rollout (recomputed every substep) to 1e-9.
#[test]
fn lqr_rollout_with_the_designed_gain() {
    use ssac::control::SystemLqr;
    for (file, name) in FILES {
        let d = load(file);
        let sys = system(name);
        let gain = SystemLqr::design(&sys).unwrap().gain();
        let ro = &d["lqr_rollouts"]["rollouts"][0];
        let every = &ro["every_substep"];
        let mut env = ChainEnv::new(sys.clone());
        env.reset_to(&to_ours(file, &vec(&ro["init_state"])));
        let n = rows(&every["raw_state"]).len();
        let (mut steps, mut states) = (Vec::new(), Vec::new());
        for _ in 0..n {
            steps.push(env.step(Input::Feedback(gain)));
            let mut s = [0.0; MAX_STATE];
            s[..sys.state_dim()].copy_from_slice(env.state());
            states.push(s);
        }
        check_run(file, &sys, "designed lqr", every, &steps, &states, true);
    }
}

/// A damped cart chain and a damped pivot chain: the analytic linearisation (with the damping
/// blocks) still equals the numerical Jacobian, and the 3-link acrobot example is controllable.
#[test]
fn damped_linearisations_match_the_numerical_jacobian() {
    use ssac::control::SystemLqr;
    use ssac::control::chain_lqr::{linearize, numerical_jacobian};
    for name in ["triple-cartpole", "acrobot-realaigym"] {
        let mut spec = system::builtin(name).unwrap().spec().clone();
        let n = spec.m.len();
        spec.joint_damping = Some((0..n).map(|i| 0.01 * (i + 1) as f64).collect());
        let sys = System::new(spec).unwrap();
        let (a, b) = linearize(&sys).unwrap();
        let (an, bn) = numerical_jacobian(&sys);
        assert!((&a - an).amax() < 1e-7 * a.amax(), "{name}");
        assert!((&b - bn).amax() < 1e-7 * b.amax(), "{name}");
        SystemLqr::design(&sys).unwrap();
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/acrobot-3link.toml");
    let s = System::from_toml_file(&path).unwrap();
    let lqr = SystemLqr::design(&s).unwrap();
    assert!(lqr.closed_loop_eigenvalues.iter().all(|z| z.0 < 0.0));
    assert!(lqr.spectral_radius(&s, true) < 1.0);
}

/// `env.hold_lowpass`: a held input reaches the plant through `y += k (u − y)` per substep
/// (`k = 1 − e^{−dt/τ}`, `y = 0` at a reset), a feedback input passes as it is and sets `y`;
/// the batched environment, the perturbed loop at zero perturbation and a restored checkpoint
/// apply the same inputs; off, a held input is applied as it is.
#[test]
fn hold_lowpass_filters_held_inputs_and_passes_feedback() {
    use ssac::env::Env as _;
    use ssac::eval::perturb::{Perturbation, PerturbedChain};
    let base = system("acrobot-realaigym");
    let sys = Arc::new(
        base.with_overrides(&["env.hold_lowpass=0.05".into()])
            .expect("hold_lowpass is a field"),
    );
    let k = 1.0 - (-sys.dt() / 0.05f64).exp();
    let init = sys.hanging();
    let gain = Gain::new(&[-2.0, 1.0, -0.5, 0.3]);
    let inputs = [
        Input::Hold(3.0),
        Input::Hold(-9.0),
        Input::Feedback(gain),
        Input::Hold(1.0),
    ];
    let trace = |sys: &Arc<System>| {
        let mut env = ChainEnv::new(sys.clone());
        env.reset_to(&init);
        let mut applied = Vec::new();
        for &input in &inputs {
            env.step_recorded(input, |_, u| applied.push(u));
        }
        (applied, env.state().to_vec())
    };
    let (applied, end) = trace(&sys);
    let n = sys.substeps();
    let mut y = 0.0;
    for (j, &u) in applied.iter().enumerate() {
        let want = match inputs[j / n] {
            // Held inputs are clipped to ±u_max before the filter.
            Input::Hold(h) => y + k * (h.clamp(-6.0, 6.0) - y),
            Input::Feedback(_) => u,
        };
        assert!((u - want).abs() < 1e-12, "substep {j}: {u} vs {want}");
        y = u;
    }
    assert!(applied[0] > 0.0 && applied[0] < 0.1 * 3.0, "{}", applied[0]);
    // Off: the held input as it is.
    let (plain, _) = trace(&base);
    assert!(plain[..n].iter().all(|&u| u == 3.0));
    assert!(plain[n..2 * n].iter().all(|&u| u == -6.0));

    // The batch, two copies with the same inputs.
    let mut batch = ChainBatch::new(sys.clone());
    batch.reset_to(&[init.clone(), init.clone()]);
    let mut out = [ChainStep::default(); 2];
    for &input in &inputs {
        batch.step(&[input, input], &mut out);
    }
    for j in 0..2 {
        let s = batch.state(j);
        for i in 0..4 {
            assert!(
                (s[i] - end[i]).abs() < 1e-9,
                "batch lane {j}: {s:?} vs {end:?}"
            );
        }
    }

    // The perturbed loop with nothing perturbed.
    let mut world = PerturbedChain::new(&sys, &Perturbation::default()).expect("loop");
    let mut rng = seeded(1);
    world.reset(&init, &mut rng);
    for &input in &inputs {
        let first = world.measure(&mut rng);
        world.step(input, &first, &mut rng);
    }
    for i in 0..4 {
        assert!(
            (world.state()[i] - end[i]).abs() < 1e-12,
            "{:?} vs {end:?}",
            world.state()
        );
    }

    // A checkpoint mid-episode carries the filter: the next step is the same.
    let mut a = ChainEnv::new(sys.clone());
    a.reset_to(&init);
    a.step(Input::Hold(3.0));
    let saved = a.save_state().expect("state");
    assert_eq!(saved.len(), 4 + 2, "state, steps and the filter");
    let mut b = ChainEnv::new(sys.clone());
    assert!(b.load_state(&saved));
    assert_eq!(a.step(Input::Hold(3.0)), b.step(Input::Hold(3.0)));

    let bad = base
        .with_overrides(&["env.hold_lowpass=-1".into()])
        .unwrap_err();
    assert!(bad.contains("hold_lowpass = -1"), "{bad}");
}
