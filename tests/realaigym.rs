//! The RealAIGym reference trajectories (tests/data/realaigym, published by the DFKI
//! Underactuated Lab): our scoring reproduces their metrics and `RealAI Score`, and our plant
//! reproduces their states from their torques while floating-point chaos allows.

mod common;

use std::f64::consts::PI;
use std::path::PathBuf;

use ssac::realaigym::score::{Trajectory, metrics, score_v2};
use ssac::realaigym::{DfkiParams, Perturbation, Plant, System, TorqueReplay, simulate};

const CASES: [(&str, System); 3] = [
    ("acrobot_ar_eapo", System::Acrobot),
    ("acrobot_ilqr_tvlqr", System::Acrobot),
    ("pendubot_ar_eapo", System::Pendubot),
];

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/realaigym")
        .join(name)
}

/// The published scores row: success, time, energy, torque cost, smoothness, velocity cost,
/// score.
fn published(case: &str) -> [f64; 7] {
    let text = std::fs::read_to_string(data(&format!("{case}_scores.csv"))).unwrap();
    let row = text.lines().nth(1).unwrap();
    let v: Vec<f64> = row.split(',').map(|f| f.trim().parse().unwrap()).collect();
    v.try_into().unwrap()
}

fn close(ours: f64, theirs: f64, what: &str) {
    let rel = (ours - theirs).abs() / theirs.abs().max(1e-300);
    assert!(
        rel < 1e-9,
        "{what}: ours {ours:.17e}, published {theirs:.17e}, relative {rel:e}"
    );
}

/// `ssac realaigym PROTOCOL --controller energy --out OUT --json EXTRA…`, its printed JSON.
fn energy_protocol(protocol: &str, out: &std::path::Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "realaigym",
        protocol,
        "--controller",
        "energy",
        "--out",
        common::path(out),
        "--json",
    ];
    args.extend_from_slice(extra);
    serde_json::from_str(&common::ok(&args)).unwrap()
}

#[test]
fn scores_reproduce_the_leaderboard() {
    for (case, system) in CASES {
        let traj = Trajectory::read_csv(&data(&format!("{case}_sim_swingup.csv"))).unwrap();
        assert_eq!(traj.len(), 5000);
        let p = DfkiParams::leaderboard(system);
        let m = metrics(&traj, p.l);
        let want = published(case);
        assert_eq!(m.success, want[0] == 1.0, "{case}: success");
        close(
            m.swingup_time.unwrap(),
            want[1],
            &format!("{case}: swing-up time"),
        );
        close(m.energy, want[2], &format!("{case}: energy"));
        close(m.torque_cost, want[3], &format!("{case}: torque cost"));
        close(m.torque_smoothness, want[4], &format!("{case}: smoothness"));
        close(m.velocity_cost, want[5], &format!("{case}: velocity cost"));
        close(score_v2(&m), want[6], &format!("{case}: RealAI Score"));
    }
}

fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(2.0 * PI);
    d.min(2.0 * PI - d)
}

/// Steps k (from 1) for which every recorded state up to k agrees with ours within `tol`
/// (angles modulo 2π, absolute).
fn agreeing_steps(ours: &[[f64; 4]], theirs: &Trajectory, tol: f64) -> usize {
    for (k, (a, b)) in ours.iter().zip(&theirs.x).enumerate().skip(1) {
        let err = angle_diff(a[0], b[0])
            .max(angle_diff(a[1], b[1]))
            .max((a[2] - b[2]).abs())
            .max((a[3] - b[3]).abs());
        if err.is_nan() || err > tol {
            return k - 1;
        }
    }
    theirs.len() - 1
}

/// Replays each file's torques from x0 = 0 through the plant of the performance harness
/// (D = I, the leaderboard's limits, RK4 at 2 ms). The published runs balance at the top, an
/// unstable equilibrium under open-loop torques, so agreement ends where float64 rounding
/// differences have grown: we require the first 800 steps (1.6 s, through the swing-up) to
/// agree to 1e-9 and measure the rest (printed; see docs/realaigym.md).
#[test]
fn replaying_published_torques_reproduces_the_states() {
    for (case, system) in CASES {
        let traj = Trajectory::read_csv(&data(&format!("{case}_sim_swingup.csv"))).unwrap();
        let plant = Plant::new(DfkiParams::leaderboard(system), [1.0, 1.0]);
        let mut replay = TorqueReplay::new(traj.tau.clone());
        let run = simulate(
            &plant,
            &mut replay,
            &Perturbation::default(),
            [0.0; 4],
            0.002,
            traj.len() - 1,
            &mut ssac::rng::seeded(0),
        );
        // The applied torques are the recorded ones (within the limits, not clipped).
        assert_eq!(run.tau[..], traj.tau[..traj.len() - 1]);
        let n9 = agreeing_steps(&run.x, &traj, 1e-9);
        let n6 = agreeing_steps(&run.x, &traj, 1e-6);
        let n12 = agreeing_steps(&run.x, &traj, 1e-12);
        println!("{case}: {n12} steps agree to 1e-12, {n9} to 1e-9, {n6} to 1e-6 (of 4999)");
        assert!(n9 >= 800, "{case}: only {n9} steps agree to 1e-9");
        assert!(n6 >= n9);
    }
}

#[test]
fn score_command_prints_the_contract_keys() {
    let file = data("pendubot_ar_eapo_sim_swingup.csv");
    let out = common::ok(&[
        "realaigym",
        "score",
        "--trajectory",
        common::path(&file),
        "--system",
        "pendubot",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let want = published("pendubot_ar_eapo");
    assert_eq!(v["success"], true);
    for (key, i) in [
        ("swingup_time", 1),
        ("energy", 2),
        ("torque_cost", 3),
        ("torque_smoothness", 4),
        ("velocity_cost", 5),
        ("score", 6),
    ] {
        close(v[key].as_f64().unwrap(), want[i], key);
    }
    for key in ["score_v1", "max_torque_v1", "integrated_torque_v1"] {
        assert!(v[key].as_f64().unwrap().is_finite(), "{key}");
    }
}

#[test]
fn score_command_rejects_malformed_csv() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.csv");
    std::fs::write(
        &bad,
        "time,pos_meas1,pos_meas2,vel_meas1,vel_meas2,tau_con1,tau_con2\n0,0,0,0,0,0\n",
    )
    .unwrap();
    common::fails_with(
        &["realaigym", "score", "--trajectory", common::path(&bad)],
        "line 2 has 6 columns",
    );
    common::fails_with(
        &["realaigym", "score", "--trajectory", "/nonexistent/x.csv"],
        "reading /nonexistent/x.csv",
    );
}

/// Each `<stem>.png` decodes and each `<stem>.svg` is an SVG naming `text` (docs/realaigym.md#figures).
fn assert_figures(dir: &std::path::Path, stems: &[&str], text: &str) {
    for stem in stems {
        let png = dir.join(format!("{stem}.png"));
        let bytes = std::fs::read(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display()));
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", png.display());
        image::load_from_memory(&bytes).unwrap_or_else(|e| panic!("{}: {e}", png.display()));
        let svg = dir.join(format!("{stem}.svg"));
        let svg_text =
            std::fs::read_to_string(&svg).unwrap_or_else(|e| panic!("{}: {e}", svg.display()));
        assert!(
            svg_text.contains("<svg") && svg_text.contains(text),
            "{} lacks {text:?}",
            svg.display()
        );
    }
}

#[test]
fn performance_protocol_writes_a_scorable_trajectory() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("perf");
    let v = energy_protocol("performance", &out, &["--system", "acrobot"]);
    // The energy swing-up swings the DFKI acrobot up and balances it.
    assert_eq!(v["success"], true);
    let score = v["score"].as_f64().unwrap();
    assert!(score > 0.0 && score < 1.0);
    // The CSV we wrote, in the leaderboard's format, scores the same when read back.
    let traj = Trajectory::read_csv(&out.join("sim_swingup.csv")).unwrap();
    assert_eq!(traj.len(), 5000);
    assert_eq!(traj.x[0], [0.0; 4]);
    let m = metrics(&traj, DfkiParams::leaderboard(System::Acrobot).l);
    close(score_v2(&m), score, "re-scored CSV");
    assert!(traj.tau.iter().all(|u| u[0] == 0.0 && u[1].abs() <= 6.0));
    for f in ["scores.csv", "performance.json", "table.md", "config.json"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    assert_figures(
        &out,
        &["swingup_angles", "swingup_torque", "swingup_height"],
        "acrobot performance run",
    );
}

/// `--smooth TAU`: the controller's torque through a first-order low-pass (smoother than the
/// same controller's without it), recorded in config.json; a negative time constant is refused.
#[test]
fn smooth_filters_the_controller_torque_and_is_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, extra: &[&str]| {
        let args = [&["--system", "acrobot"][..], extra].concat();
        energy_protocol("performance", &dir.path().join(name), &args)
    };
    let (plain, smooth) = (run("plain", &[]), run("smooth", &["--smooth", "0.01"]));
    let s = |v: &serde_json::Value| v["torque_smoothness"].as_f64().unwrap();
    assert!(s(&smooth) < s(&plain), "{} vs {}", s(&smooth), s(&plain));
    let config: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("smooth/config.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(config["smooth"], 0.01);
    assert!(
        config["controller"]
            .as_str()
            .unwrap()
            .contains("low-pass 0.01 s")
    );
    common::fails_with(
        &[
            "realaigym",
            "performance",
            "--controller",
            "energy",
            "--system",
            "acrobot",
            "--smooth=-1",
            "--out",
            common::path(&dir.path().join("bad")),
        ],
        "--smooth -1",
    );
}

#[test]
fn robustness_protocol_runs_722_runs_with_the_contract_keys() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rob");
    let v = energy_protocol("robustness", &out, &[]);
    assert_eq!(v["runs_per_seed"], 722);
    let mut sum = 0.0;
    for key in [
        "model",
        "velocity_noise",
        "torque_noise",
        "torque_step_response",
        "time_delay",
        "perturbation",
    ] {
        let c = v["categories"][key].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&c), "{key} = {c}");
        sum += c;
    }
    close(
        v["score"].as_f64().unwrap(),
        sum / 6.0,
        "score = mean of categories",
    );
    // Zero noise is the nominal run, which succeeds: the first level of each noise category
    // passes, so both are above 0.
    assert!(v["categories"]["velocity_noise"].as_f64().unwrap() > 0.0);
    let full = common::read_json(&out.join("robustness.json"));
    assert_eq!(
        full["results"][0]["delay_steps"].as_array().unwrap().len(),
        21
    );
    assert!(out.join("sim_swingup.csv").is_file() && out.join("table.md").is_file());
    assert_figures(
        &out,
        &[
            "robustness_model_relative",
            "robustness_model_friction",
            "robustness_model_motor_inertia",
            "robustness_velocity_noise",
            "robustness_torque_noise",
            "robustness_torque_step_response",
            "robustness_time_delay",
            "robustness_perturbation",
        ],
        "acrobot",
    );

    // `--velocity positions`: the controller differentiates the exact positions, so the
    // velocity-noise category (noise on the measured velocities only) no longer reaches it:
    // every level passes where the measured velocities fail most of them; recorded in
    // config.json.
    let vel_out = dir.path().join("rob-vel");
    let w = energy_protocol("robustness", &vel_out, &["--velocity", "positions"]);
    let noise = |v: &serde_json::Value| v["categories"]["velocity_noise"].as_f64().unwrap();
    assert!(noise(&v) < 0.5, "measured velocities: {}", noise(&v));
    assert_eq!(noise(&w), 1.0);
    let config = common::read_json(&vel_out.join("config.json"));
    assert_eq!(config["velocity"], "positions");
    assert!(
        config["controller"]
            .as_str()
            .unwrap()
            .contains("velocities from positions")
    );
    assert!(
        common::read_json(&out.join("config.json"))
            .get("velocity")
            .is_none()
    );
}

#[test]
fn global_protocol_is_seeded_and_reports_uptime() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, seed: &str| {
        let out = dir.path().join(name);
        (energy_protocol("global", &out, &["--seed", seed]), out)
    };
    let (a, out) = run("a", "5");
    let (b, _) = run("b", "5");
    assert_eq!(a, b, "same seed, same result");
    let uptime = a["uptime_s"].as_f64().unwrap();
    close(
        a["score"].as_f64().unwrap(),
        uptime / 60.0,
        "score = uptime / 60",
    );
    let traj = Trajectory::read_csv(&out.join("sim_global.csv")).unwrap();
    assert_eq!(traj.len(), 30_000);
    let g = common::read_json(&out.join("global.json"));
    assert_eq!(g["results"][0]["resets"].as_array().unwrap().len(), 15);
    assert_figures(&out, &["global"], "global-policy test, reset draw 5");
}

/// `--energy-cap`: recorded in config.json; the energy swing-up, which the global test's
/// resets hand back spinning, spends more of the minute up with the brake than without (seeds
/// 0-2 of the reset schedule: 0.177 without, 0.266 with a 1 J margin, measured 2026-12-21);
/// performance from hanging does not reach the cap and is unchanged; a bad margin is an error.
#[test]
fn the_energy_cap_raises_the_energy_swing_ups_global_score() {
    let dir = tempfile::tempdir().unwrap();
    let score = |name: &str, extra: &[&str]| {
        let args = [&["--seeds", "3"][..], extra].concat();
        energy_protocol("global", &dir.path().join(name), &args)["score_mean"]
            .as_f64()
            .unwrap()
    };
    let (plain, capped) = (score("plain", &[]), score("capped", &["--energy-cap", "1"]));
    assert!(capped > plain + 0.05, "{capped} vs {plain}");
    let config = common::read_json(&dir.path().join("capped").join("config.json"));
    assert_eq!(config["energy_cap"], 1.0);
    assert!(
        config["controller"]
            .as_str()
            .unwrap()
            .contains("energy cap 1 J")
    );
    let perf = |name: &str, extra: &[&str]| {
        energy_protocol("performance", &dir.path().join(name), extra)["score"]
            .as_f64()
            .unwrap()
    };
    assert_eq!(
        perf("p-plain", &[]),
        perf("p-capped", &["--energy-cap", "1"])
    );
    common::fails_with(
        &[
            "realaigym",
            "global",
            "--controller",
            "energy",
            "--energy-cap",
            "-1",
            "--out",
            common::path(&dir.path().join("bad")),
        ],
        "--energy-cap -1: expected an energy margin > 0",
    );
}
