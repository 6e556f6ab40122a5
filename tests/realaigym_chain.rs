//! The RealAIGym plant (DFKI coordinates: q1 from hanging down, inertias about the joints) and
//! the generic pivot chain's `acrobot-realaigym` / `pendubot-realaigym` (0 = upright, inertias
//! about the centres of mass) are one robot: under q1 = q1_DFKI − π their derivatives agree.

use rand::Rng as _;
use ssac::env::chain::MAX_STATE;
use ssac::env::system::builtin;
use ssac::realaigym::{DfkiParams, Plant, System};

#[test]
fn dfki_plant_and_chain_systems_agree_under_the_mapping() {
    for (name, robot) in [
        ("acrobot-realaigym", System::Acrobot),
        ("pendubot-realaigym", System::Pendubot),
    ] {
        let sys = builtin(name).expect("built-in system");
        let chain = sys.chain();
        let plant = Plant::new(DfkiParams::leaderboard(robot), robot.actuation());
        let mut rng = ssac::rng::stream(11, name);
        let mut worst = 0.0f64;
        for _ in 0..2000 {
            let x: [f64; 4] = [
                rng.random_range(-7.0..7.0),
                rng.random_range(-7.0..7.0),
                rng.random_range(-10.0..10.0),
                rng.random_range(-10.0..10.0),
            ];
            let u = rng.random_range(-6.0..6.0);
            let mut tau = [0.0; 2];
            tau[robot.actuated()] = u;
            let dfki = plant.derivative(&x, &tau);
            let mut s = [0.0; MAX_STATE];
            s[..4].copy_from_slice(&[x[0] - std::f64::consts::PI, x[1], x[2], x[3]]);
            let ours = chain.derivative(&s, u);
            for i in 0..4 {
                let err = (ours[i] - dfki[i]).abs() / (1.0 + dfki[i].abs());
                worst = worst.max(err);
            }
        }
        assert!(worst < 1e-12, "{name}: worst relative difference {worst:e}");
    }
}

/// The command: replaying a published trajectory's torques through
/// `ssac simulate --env acrobot-realaigym --set env.substeps=1` (one 2 ms RK4 step per torque)
/// reproduces its recorded states, angles modulo 2π, until floating-point chaos takes over.
#[test]
fn simulate_replays_a_leaderboard_trajectory() {
    let csv = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/realaigym/acrobot_ar_eapo_sim_swingup.csv"),
    )
    .expect("reference CSV");
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .filter(|l| !l.starts_with("time"))
        .map(|l| {
            l.split(',')
                .map(|x| x.trim().parse().expect("number"))
                .collect()
        })
        .collect();
    let torques: Vec<f64> = rows.iter().take(4999).map(|r| r[6]).collect();
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("torques.json");
    std::fs::write(&file, serde_json::to_string(&torques).expect("json")).expect("write");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ssac"))
        .args([
            "simulate",
            "--env",
            "acrobot-realaigym",
            "--init=3.141592653589793,0,0,0",
            "--torques",
            file.to_str().expect("path"),
            "--set",
            "env.substeps=1",
            "--steps",
            "4999",
            "--json",
        ])
        .output()
        .expect("ssac runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let states = v["states"].as_array().expect("states");
    assert_eq!(states.len(), 4999);
    let wrap = |a: f64| {
        (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
    };
    let mut agree = 0;
    for (k, s) in states.iter().enumerate() {
        let s: Vec<f64> = s
            .as_array()
            .expect("state")
            .iter()
            .map(|x| x.as_f64().expect("number"))
            .collect();
        let r = &rows[k + 1]; // states[k] is the state after k + 1 steps
        let err = [
            wrap(s[0] - (r[1] - std::f64::consts::PI)).abs(),
            wrap(s[1] - r[2]).abs(),
            (s[2] - r[3]).abs(),
            (s[3] - r[4]).abs(),
        ]
        .into_iter()
        .fold(0.0f64, f64::max);
        if err > 1e-9 {
            break;
        }
        agree += 1;
    }
    println!("simulate --env acrobot-realaigym replay: {agree} steps agree to 1e-9");
    assert!(agree >= 800, "only {agree} steps agree to 1e-9");
}

/// A `--set` key that does not describe the chain system is refused, never ignored.
#[test]
fn settings_that_do_not_apply_to_a_chain_system_are_refused() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ssac"))
        .args([
            "--set",
            "sac.gamma=0.9",
            "simulate",
            "--env",
            "cartpole",
            "--init=0,3.14,0,0",
            "--controller",
            "zero",
            "--steps",
            "3",
        ])
        .output()
        .expect("ssac runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "accepted: {err}");
    assert!(
        err.contains("sac.gamma") && err.contains("env.FIELD"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}
