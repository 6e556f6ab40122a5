//! The energy-pumping swing-up with the LQR hand-over (`ssac::control::energy`): the model
//! pieces (energy, partial feedback linearisation), the hand-over and its per-environment
//! hysteresis, the evaluation numbers of the tuned defaults (regression tests), validation, the
//! tuner, and the CLI.
//!
//! The tuner itself runs from the command line: `ssac tune-energy` (minutes).

use std::f64::consts::PI;

use clap::Parser as _;
use rand::Rng as _;
use ssac::config::Config;
use ssac::control::energy::{EnergyConfig, EnergySwingUp};
use ssac::control::{FeedbackOnly, Policy};
use ssac::control::{Lqr, LqrConfig};
use ssac::env::Command;
use ssac::env::GOAL;
use ssac::env::acrobot::{AcrobotConfig, derivative};
use ssac::eval::tune::{self, TuneConfig};
use ssac::eval::{self, Criterion, EvalConfig};
use ssac::rng::seeded;

/// Measured with the defaults on the default environment, LQR, evaluation and criterion
/// (L2 < 0.1 over the last 10 steps); the runs are deterministic, so the tests below allow
/// only a small margin for platform rounding.
const MAP_FRACTION: f64 = 1.0;
const EVAL_MEAN_RETURN: f64 = 79.80;
const EVAL_BALANCED_FRACTION: f64 = 1.0;
/// Off the tuning sets: 2000 fresh draws of the reset distribution (seed 12345) and a
/// 61 x 61 balance map.
const HELD_OUT_BALANCED_FRACTION: f64 = 0.9965;
const FINE_MAP_FRACTION: f64 = 0.9981;
const MARGIN: f64 = 0.01;

fn setup() -> (AcrobotConfig, Lqr) {
    let env = AcrobotConfig::default();
    let lqr = Lqr::design(&env, &LqrConfig::default()).expect("the SPEC design works");
    (env, lqr)
}

fn controller() -> EnergySwingUp {
    let (env, lqr) = setup();
    EnergySwingUp::new(&lqr, &env, &EnergyConfig::default())
}

fn random_state(rng: &mut ssac::rng::Rng) -> [f64; 4] {
    [
        rng.random_range(-PI..PI),
        rng.random_range(-PI..PI),
        rng.random_range(-5.0..5.0),
        rng.random_range(-10.0..10.0),
    ]
}

#[test]
fn energy_is_the_goal_energy_at_the_top_and_changes_at_th2dot_tau() {
    let (env, _) = setup();
    let c = controller();
    let k = env.coeffs();
    // Both centres of mass at their highest: E_top = g1 + g2.
    assert!((c.target_energy() - (k.g1 + k.g2)).abs() < 1e-12);
    assert!((c.energy(&[-PI / 2.0, 0.0, 0.0, 0.0]) + k.g1 + k.g2).abs() < 1e-12);
    // Passivity: dE/dt = th2dot * tau along the model (the only input enters at the elbow).
    let mut rng = seeded(3);
    for _ in 0..100 {
        let s = random_state(&mut rng);
        let tau = rng.random_range(-25.0..25.0);
        let d = derivative(&k, &s, tau);
        let h = 1e-6;
        let plus: [f64; 4] = std::array::from_fn(|i| s[i] + h * d[i]);
        let minus: [f64; 4] = std::array::from_fn(|i| s[i] - h * d[i]);
        let rate = (c.energy(&plus) - c.energy(&minus)) / (2.0 * h);
        assert!(
            (rate - s[3] * tau).abs() < 1e-5 * (1.0 + rate.abs()),
            "{s:?}: dE/dt {rate} vs th2dot tau {}",
            s[3] * tau
        );
    }
}

#[test]
fn partial_feedback_linearisation_gives_the_asked_elbow_acceleration() {
    let (env, _) = setup();
    let c = controller();
    let k = env.coeffs();
    let mut rng = seeded(4);
    for _ in 0..100 {
        let s = random_state(&mut rng);
        let v = rng.random_range(-50.0..50.0);
        let tau = c.pfl_torque(&s, v);
        let th2dd = derivative(&k, &s, tau)[3];
        assert!(
            (th2dd - v).abs() < 1e-9 * (1.0 + v.abs()),
            "{s:?}: {th2dd} vs {v}"
        );
    }
}

#[test]
fn swings_up_and_balances_from_hanging_straight_down() {
    let (env, lqr) = setup();
    let mut policy = EnergySwingUp::new(&lqr, &env, &EnergyConfig::default());
    let eval_cfg = EvalConfig::default();
    assert_eq!(eval_cfg.trajectory_init, [-PI / 2.0, 0.0, 0.0, 0.0]);
    let rec = eval::trajectory(&mut policy, &env, &eval_cfg, &Criterion::default());
    assert!(rec.balanced, "T(s) from hanging down");
    let on = &rec.episode.balance_on;
    assert!(!on[0], "the swing-up starts in charge");
    assert!(on[on.len() - 1], "the LQR finishes");
    // One hand-over, never handed back: the swing-up's steps come first.
    let first = on.iter().position(|&b| b).expect("a hand-over");
    assert!(on[first..].iter().all(|&b| b), "{on:?}");
    // Swing-up torques are held (and clipped) for the whole agent step.
    let substeps = env.substeps;
    for step in 0..first {
        let taus = &rec.trace.torques[step * substeps..(step + 1) * substeps];
        assert!(taus.iter().all(|&t| t == taus[0] && t.abs() <= 25.0));
    }
}

#[test]
fn balance_map_fraction_of_the_defaults() {
    let (env, lqr) = setup();
    let mut policy = EnergySwingUp::new(&lqr, &env, &EnergyConfig::default());
    let map = eval::balance_map(
        &mut policy,
        &env,
        &EvalConfig::default(),
        &Criterion::default(),
    );
    assert_eq!(map.policy, "energy");
    assert!(
        map.fraction >= MAP_FRACTION - MARGIN,
        "balance map {:.4}, measured {MAP_FRACTION}",
        map.fraction
    );
    // SPEC §6 orientation: the independent reference balanced about 75% of the cells.
    assert!(map.fraction > 0.75);
}

#[test]
fn final_reward_evaluation_of_the_defaults() {
    let (env, lqr) = setup();
    let mut policy = EnergySwingUp::new(&lqr, &env, &EnergyConfig::default());
    let r = eval::evaluate_reward(
        &mut policy,
        &env,
        &EvalConfig::default(),
        &Criterion::default(),
    );
    assert_eq!(r.episodes, 100);
    assert!(
        r.balanced_fraction >= EVAL_BALANCED_FRACTION - MARGIN,
        "{r:?}"
    );
    assert!(r.mean_return >= EVAL_MEAN_RETURN - 1.0, "{r:?}");
}

#[test]
fn generalises_off_the_tuning_sets() {
    let (env, lqr) = setup();
    let mut policy = EnergySwingUp::new(&lqr, &env, &EnergyConfig::default());
    let crit = Criterion::default();
    let fresh = EvalConfig {
        seed: 12345,
        episodes: 2000,
        ..EvalConfig::default()
    };
    let r = eval::evaluate_reward(&mut policy, &env, &fresh, &crit);
    assert!(
        r.balanced_fraction >= HELD_OUT_BALANCED_FRACTION - MARGIN,
        "{:.4} of 2000 fresh states",
        r.balanced_fraction
    );
    let fine = EvalConfig {
        map_points: 61,
        ..EvalConfig::default()
    };
    let map = eval::balance_map(&mut policy, &env, &fine, &crit);
    assert!(
        map.fraction >= FINE_MAP_FRACTION - MARGIN,
        "{:.4} of the 61 x 61 map",
        map.fraction
    );
}

#[test]
fn the_score_function_reports_both_evaluations() {
    let (env, lqr) = setup();
    let s = tune::score(
        &lqr,
        &env,
        &EvalConfig::default(),
        &Criterion::default(),
        &EnergyConfig::default(),
    );
    assert!(s.map_fraction >= MAP_FRACTION - MARGIN, "{s:?}");
    assert!(
        s.balanced_fraction >= EVAL_BALANCED_FRACTION - MARGIN,
        "{s:?}"
    );
    assert_eq!((s.map_cells, s.episodes), (1681, 100));
    let pooled = (s.map_fraction * 1681.0 + s.balanced_fraction * 100.0) / 1781.0;
    assert!((s.pooled_fraction() - pooled).abs() < 1e-12);
}

#[test]
fn per_environment_state_is_independent() {
    let (env, lqr) = setup();
    let cfg = EnergyConfig::default();
    // Hanging, near the top, at rest elsewhere, and moving: they hand over at different steps
    // (or never), so a shared hysteresis would show.
    let inits = [
        [-PI / 2.0, 0.0, 0.0, 0.0],
        [PI / 2.0 + 0.05, -0.05, 0.0, 0.0],
        [0.3, 2.0, 0.0, 0.0],
        [PI, -1.0, 1.0, -2.0],
        [PI / 2.0 + 0.8, 0.4, 0.0, 0.0],
        [2.0, -3.0, 0.0, 0.0],
        [-1.0, 1.5, -2.0, 3.0],
        [4.0, 0.5, 0.0, 0.0],
        [PI / 2.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0],
    ];
    let mut batched = EnergySwingUp::new(&lqr, &env, &cfg);
    let together = eval::run_episodes(&mut batched, &env, &inits, env.episode_steps);
    let handover_steps: Vec<Option<usize>> = together
        .iter()
        .map(|e| e.balance_on.iter().position(|&b| b))
        .collect();
    let mut distinct = handover_steps.clone();
    distinct.sort();
    distinct.dedup();
    assert!(distinct.len() >= 3, "{handover_steps:?}");
    for (init, episode) in inits.iter().zip(&together) {
        let mut alone = EnergySwingUp::new(&lqr, &env, &cfg);
        let single = eval::run_episodes(&mut alone, &env, &[*init], env.episode_steps);
        assert_eq!(&single[0], episode, "from {init:?}");
    }
    // A reused policy starts every episode afresh (`reset`).
    let again = eval::run_episodes(&mut batched, &env, &inits, env.episode_steps);
    assert_eq!(again, together);
}

#[test]
fn hands_over_with_feedback_near_the_top_and_holds_when_hanging() {
    let (env, lqr) = setup();
    let mut policy = EnergySwingUp::new(&lqr, &env, &EnergyConfig::default());
    let hanging = [3.0 * PI / 2.0, 0.0, 0.0, 0.0];
    let near_top = [GOAL[0] + 0.02, -0.01, 0.05, -0.05];
    let swinging = [PI, 0.5, 2.0, -1.0];
    let mut commands = [Command::Hold(0.0); 3];
    policy.reset(3);
    policy.act(&[hanging, near_top, swinging], &mut commands);
    // At rest at the bottom there is no swing to pump: the kick.
    assert_eq!(commands[0], Command::Hold(EnergyConfig::default().kick));
    assert_eq!(commands[1], Command::Feedback(lqr.feedback()));
    match commands[2] {
        Command::Hold(t) => assert!(t.abs() <= 25.0 && t == policy.swingup_torque(&swinging)),
        other => panic!("swinging far from the top: {other:?}"),
    }
    assert!(policy.cost_to_go(&hanging) > EnergyConfig::default().handover);
}

#[test]
fn capture_prediction_agrees_with_the_lqr_alone() {
    let (env, lqr) = setup();
    let policy = controller();
    let cfg = EnergyConfig::default();
    // Zero-velocity starts around the top, all inside the `handover` ellipsoid.
    let mut inits = Vec::new();
    for i in -10..=10 {
        for j in -10..=10 {
            let s = [GOAL[0] + 0.08 * i as f64, 0.08 * j as f64, 0.0, 0.0];
            if policy.cost_to_go(&s) < cfg.handover {
                inits.push(s);
            }
        }
    }
    let mut lqr_alone = FeedbackOnly(lqr.feedback());
    let episodes = eval::run_episodes(&mut lqr_alone, &env, &inits, env.episode_steps);
    let crit = Criterion::default();
    let (mut captured, mut refused) = (0, 0);
    for (s, e) in inits.iter().zip(&episodes) {
        if policy.lqr_captures(s) {
            captured += 1;
            assert!(
                crit.is_balanced(&e.observations),
                "predicted capture from {s:?}"
            );
        } else {
            refused += 1;
        }
    }
    // The prediction is what makes the hand-over: the ellipsoid alone would accept them all.
    assert!(
        captured > 10 && refused > 10,
        "{captured} captured, {refused} refused"
    );
}

#[test]
fn hysteresis_keeps_the_lqr_between_the_thresholds() {
    let (env, lqr) = setup();
    let cfg = EnergyConfig {
        handover: 1000.0,
        release: 100_000.0,
        ..EnergyConfig::default()
    };
    let mut policy = EnergySwingUp::new(&lqr, &env, &cfg);
    let inside = [GOAL[0] + 0.01, 0.0, 0.0, 0.0];
    let between = [GOAL[0] + 0.1, 0.0, 0.0, 0.0];
    let outside = [GOAL[0] + 1.0, 0.0, 0.0, 0.0];
    let v = policy.cost_to_go(&between);
    assert!(cfg.handover < v && v < cfg.release, "{v}");
    assert!(policy.cost_to_go(&inside) < cfg.handover);
    assert!(policy.cost_to_go(&outside) > cfg.release);
    let mut cmd = [Command::Hold(0.0); 2];
    policy.reset(2);
    // Env 0 enters the basin, env 1 does not.
    policy.act(&[inside, between], &mut cmd);
    assert!(cmd[0].is_feedback() && !cmd[1].is_feedback());
    // Both between the thresholds: env 0 keeps the LQR, env 1 keeps the swing-up.
    policy.act(&[between, between], &mut cmd);
    assert!(cmd[0].is_feedback() && !cmd[1].is_feedback());
    // Env 0 leaves: handed back.
    policy.act(&[outside, between], &mut cmd);
    assert!(!cmd[0].is_feedback() && !cmd[1].is_feedback());
    // reset clears the hysteresis.
    policy.act(&[inside, inside], &mut cmd);
    policy.reset(2);
    policy.act(&[between, between], &mut cmd);
    assert!(!cmd[0].is_feedback() && !cmd[1].is_feedback());
}

#[test]
fn cost_to_go_wraps_the_angles_about_the_goal() {
    let c = controller();
    let a = [GOAL[0] + 0.1, 0.2, 0.3, -0.4];
    let b = [GOAL[0] + 0.1 + 2.0 * PI, 0.2 - 2.0 * PI, 0.3, -0.4];
    assert!((c.cost_to_go(&a) - c.cost_to_go(&b)).abs() < 1e-6 * c.cost_to_go(&a));
    assert_eq!(c.cost_to_go(&GOAL), 0.0);
}

#[test]
fn validation_names_the_key() {
    assert_eq!(EnergyConfig::default().validate(), Ok(()));
    type Break = fn(&mut EnergyConfig);
    let cases: [(&str, Break); 13] = [
        ("energy.kp", |c| c.kp = -1.0),
        ("energy.kd", |c| c.kd = f64::NAN),
        ("energy.alpha", |c| c.alpha = f64::INFINITY),
        ("energy.ke", |c| c.ke = f64::NAN),
        ("energy.lookahead", |c| c.lookahead = -0.1),
        ("energy.lookahead", |c| c.lookahead = 2.0),
        ("energy.kick", |c| c.kick = f64::NAN),
        ("energy.kick_energy", |c| c.kick_energy = -1.0),
        ("energy.handover", |c| c.handover = 0.0),
        ("energy.release", |c| c.release = 1.0),
        ("energy.capture_horizon", |c| c.capture_horizon = 100.0),
        ("energy.capture_horizon", |c| c.capture_horizon = f64::NAN),
        ("energy.capture_cost", |c| c.capture_cost = -5.0),
    ];
    for (key, break_it) in cases {
        let mut cfg = EnergyConfig::default();
        break_it(&mut cfg);
        let err = cfg.validate().expect_err(key);
        assert!(err.contains(key), "{key}: {err}");
    }
    // Through the configuration file / --set path, unknown keys and types included.
    let err = Config::load(None, &["energy.kd=-2".into()]).unwrap_err();
    assert!(err.to_string().contains("energy.kd = -2"), "{err}");
    let err = Config::load(None, &["energy.gain=2".into()]).unwrap_err();
    assert!(err.to_string().contains("gain"), "{err}");
    let err = Config::load(None, &["energy.kp=fast".into()]).unwrap_err();
    assert!(err.to_string().contains("energy.kp"), "{err}");
    let ok = Config::load(None, &["energy.kp=5".into()]).expect("valid");
    assert_eq!(ok.energy.kp, 5.0);
}

#[test]
fn bad_values_do_not_panic_the_controller() {
    let (env, lqr) = setup();
    let cfg = EnergyConfig {
        kp: f64::NAN,
        lookahead: -1.0,
        capture_horizon: f64::NAN,
        handover: f64::INFINITY,
        ..EnergyConfig::default()
    };
    let mut policy = EnergySwingUp::new(&lqr, &env, &cfg);
    let mut cmd = [Command::Hold(0.0); 2];
    policy.reset(2);
    policy.act(
        &[[0.0, 0.0, 0.0, 0.0], [GOAL[0] + 0.3, 0.0, 0.0, 0.0]],
        &mut cmd,
    );
    // A batch of another size than the last reset is started afresh, not indexed out of
    // bounds.
    let mut cmd = [Command::Hold(0.0); 3];
    policy.act(&[GOAL; 3], &mut cmd);
    assert!(cmd.iter().all(Command::is_feedback));
}

#[test]
fn tuning_is_deterministic_and_never_worse_than_its_start() {
    let (env, lqr) = setup();
    // A small problem: a coarse map and few evaluation states.
    let eval_cfg = EvalConfig {
        episodes: 10,
        map_points: 9,
        ..EvalConfig::default()
    };
    let crit = Criterion::default();
    let tune_cfg = TuneConfig {
        seed: 7,
        samples: 6,
        refine: 6,
        spread: 1.0,
        start: EnergyConfig::default(),
    };
    let start = tune::score(&lqr, &env, &eval_cfg, &crit, &tune_cfg.start);
    let mut seen = 0;
    let a = tune::tune(&lqr, &env, &eval_cfg, &crit, &tune_cfg, |_, c, _, _| {
        seen += 1;
        assert_eq!(c.validate(), Ok(()));
    });
    let b = tune::tune(&lqr, &env, &eval_cfg, &crit, &tune_cfg, |_, _, _, _| {});
    assert_eq!(a, b);
    assert_eq!(a.evaluated, 13);
    assert_eq!(seen, 13);
    assert!(a.score.map_fraction >= start.map_fraction);
    assert_eq!(a.best.validate(), Ok(()));
}

#[test]
fn cli_balance_map_and_trajectory_run_the_energy_controller() {
    let dir = tempfile::tempdir().expect("temp dir");
    let map_dir = dir.path().join("map");
    let cli = ssac::cli::Cli::parse_from([
        "ssac",
        "--set",
        "eval.map_points=5",
        "balance-map",
        "--controller",
        "energy",
        "--out",
        map_dir.to_str().expect("utf-8 path"),
    ]);
    ssac::cli::run(cli).expect("balance-map runs");
    let map: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(map_dir.join("balance_map.json")).expect("written"),
    )
    .expect("JSON");
    assert_eq!(map["policy"], "energy");
    assert_eq!(map["balanced"].as_array().map(Vec::len), Some(5));
    assert!(map_dir.join("balance_map.png").exists());
    let config = std::fs::read_to_string(map_dir.join("config.toml")).expect("written");
    assert!(config.contains("[energy]"), "{config}");

    let traj_dir = dir.path().join("traj");
    let cli = ssac::cli::Cli::parse_from([
        "ssac",
        "trajectory",
        "--controller",
        "energy",
        "--out",
        traj_dir.to_str().expect("utf-8 path"),
    ]);
    ssac::cli::run(cli).expect("trajectory runs");
    let csv = std::fs::read_to_string(traj_dir.join("trajectory.csv")).expect("written");
    // 50 agent steps of 20 substeps, plus the header; the last row is under the LQR.
    assert_eq!(csv.lines().count(), 1001);
    assert!(csv.lines().last().expect("rows").ends_with(",1"));
    assert!(traj_dir.join("trajectory.png").exists());
}
