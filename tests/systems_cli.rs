//! `ssac lqr --env NAME` and `ssac simulate --env NAME` for every chain system, through the
//! real binary, against the reference data of `tests/data/systems/`.

mod common;

use std::path::Path;

use common::{fails_with, ok, path};
use serde_json::Value;

const SYSTEMS: [(&str, &str); 5] = [
    ("acrobot-realaigym", "acrobot_dfki"),
    ("pendubot-realaigym", "pendubot_dfki"),
    ("cartpole", "cartpole"),
    ("double-cartpole", "double_cartpole"),
    ("triple-cartpole", "triple_cartpole"),
];

fn reference(file: &str) -> Value {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("tests/data/systems/{file}.json"));
    common::read_json(&p)
}

fn nums(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn json(args: &[&str]) -> Value {
    serde_json::from_str(&ok(args)).unwrap()
}

#[test]
fn lqr_json_for_every_system() {
    for (name, file) in SYSTEMS {
        let out = json(&["lqr", "--env", name, "--json"]);
        let k = nums(&out["K"]);
        let k_ref = nums(&reference(file)["lqr"]["K"]);
        assert_eq!(k.len(), k_ref.len(), "{name}");
        for (a, b) in k.iter().zip(&k_ref) {
            assert!((a - b).abs() <= 1e-6 * b.abs(), "{name}: K {a} vs {b}");
        }
        let n = k.len();
        assert_eq!(out["P"].as_array().unwrap().len(), n);
        assert_eq!(out["closed_loop_eigenvalues"].as_array().unwrap().len(), n);
        assert!(out["spectral_radius_per_substep"].as_f64().unwrap() < 1.0);
    }
}

/// `simulate --torques` reproduces the first reference trajectory that leaves the wrap range
/// (non-chaotic ones to 1e-9; see tests/systems.rs for all of them), and `--controller lqr`
/// from the reference start balances.
#[test]
fn simulate_every_system() {
    let dir = tempfile::tempdir().unwrap();
    for (name, file) in SYSTEMS {
        let d = reference(file);
        let t = d["trajectories"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["name"] == "hanging__saturating")
            .unwrap();
        let torques = dir.path().join(format!("{name}.json"));
        std::fs::write(&torques, t["actions"].to_string()).unwrap();
        let init: Vec<String> = nums(&t["init_state"])
            .iter()
            .map(|x| x.to_string())
            .collect();
        let init = format!("--init={}", init.join(","));
        let out = json(&[
            "simulate",
            "--env",
            name,
            &init,
            "--torques",
            path(&torques),
            "--json",
        ]);
        let states = out["states"].as_array().unwrap();
        let stop = t["terminated_at_step"].as_u64().map_or(100, |s| s as usize);
        assert_eq!(
            states.len(),
            stop,
            "{name}: stops where the cart leaves the rail"
        );
        assert_eq!(
            out["terminated"].as_bool(),
            Some(t["terminated_at_step"].is_u64())
        );
        let raw = t["raw_state"].as_array().unwrap();
        for (k, s) in states.iter().enumerate() {
            for (a, b) in nums(s).iter().zip(nums(&raw[k])) {
                assert!((a - b).abs() < 1e-9, "{name} step {}: {a} vs {b}", k + 1);
            }
        }
        let ret: f64 = nums(&t["reward"])[..stop].iter().sum();
        assert!(
            (out["return"].as_f64().unwrap() - ret).abs() < 1e-8,
            "{name}: return"
        );
        for key in [
            "observations",
            "rewards",
            "torques",
            "balanced",
            "criterion",
        ] {
            assert!(out.get(key).is_some(), "{name}: key {key}");
        }

        let ro = &d["lqr_rollouts"]["rollouts"][0];
        let init: Vec<String> = nums(&ro["init_state"])
            .iter()
            .map(|x| x.to_string())
            .collect();
        let init = format!("--init={}", init.join(","));
        let out = json(&[
            "simulate",
            "--env",
            name,
            &init,
            "--controller",
            "lqr",
            "--json",
        ]);
        assert_eq!(
            out["balanced"].as_bool(),
            Some(true),
            "{name}: LQR balances"
        );
        assert_eq!(out["states"].as_array().unwrap().len(), 200);
    }
}

#[test]
fn a_toml_system_works_like_a_name_and_bad_input_is_refused() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/acrobot-3link.toml");
    let file = path(&file);
    let out = json(&["lqr", "--env", file, "--json"]);
    assert_eq!(nums(&out["K"]).len(), 6);
    let out = json(&[
        "simulate",
        "--env",
        file,
        "--init=0.01,0,0,0,0,0",
        "--controller",
        "lqr",
        "--json",
    ]);
    assert_eq!(out["balanced"].as_bool(), Some(true));
    fails_with(&["lqr", "--env", "no-such-system"], "unknown system");
    fails_with(&["lqr", "--env", "missing.toml"], "cannot read");
    fails_with(
        &[
            "simulate",
            "--env",
            "cartpole",
            "--init=0,0,0",
            "--controller",
            "zero",
        ],
        "expected 4 comma-separated numbers x,phi1,xdot,phi1dot",
    );
    fails_with(
        &[
            "simulate",
            "--env",
            "cartpole",
            "--init=0,nan,0,0",
            "--controller",
            "zero",
        ],
        "phi1",
    );
    fails_with(
        &[
            "simulate",
            "--env",
            "cartpole",
            "--init=0,0,0,0",
            "--controller",
            "energy",
        ],
        "energy swing-up",
    );
}

/// `--set env.FIELD` with a field only the chain system has (`u_max`; the acrobot calls its
/// limit `max_torque`) reaches the system and is not read as the acrobot's configuration.
#[test]
fn set_env_field_of_the_system_alone() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let torques = tmp.path().join("t.json");
    std::fs::write(&torques, "[9.0, -9.0, 3.0]").expect("write");
    let out = json(&[
        "--set",
        "env.u_max=5",
        "simulate",
        "--env",
        "cartpole",
        "--init=0,3.14,0,0",
        "--torques",
        path(&torques),
        "--json",
    ]);
    assert_eq!(nums(&out["torques"]), [5.0, -5.0, 3.0]);
    fails_with(
        &["--set", "env.max_torque=5", "lqr", "--env", "cartpole"],
        "FIELD one of the system's",
    );
}
