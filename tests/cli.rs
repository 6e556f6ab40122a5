//! End-to-end tests of the `ssac` command line: run the real binary, assert on what it prints
//! and the files it writes.

mod common;

use common::{fails_with, read_json, ssac};

use serde_json::Value;

fn ok_json(args: &[&str]) -> Value {
    let out = ssac(args);
    assert!(
        out.status.success(),
        "ssac {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

fn reference() -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/acrobot_trajectories.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).expect("reference data")).expect("json")
}

fn f(v: &Value) -> f64 {
    v.as_f64().expect("a number")
}

#[test]
fn lqr_json_has_the_contract_keys_and_the_reference_gain() {
    let v = ok_json(&["lqr", "--json"]);
    let lqr: Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/lqr.json"))
            .expect("lqr.json"),
    )
    .expect("json");
    for i in 0..4 {
        let (k, want) = (f(&v["K"][i]), f(&lqr["K"][i]));
        assert!(
            ((k - want) / want).abs() < 1e-6,
            "K[{i}] = {k}, want {want}"
        );
    }
    assert_eq!(v["P"].as_array().map(Vec::len), Some(4));
    let eig = v["closed_loop_eigenvalues"]
        .as_array()
        .expect("eigenvalues");
    assert_eq!(eig.len(), 4);
    assert!(eig.iter().all(|e| f(&e[0]) < 0.0), "stable closed loop");
}

#[test]
fn lqr_text_and_overrides() {
    let out = ssac(&["lqr", "--set", "lqr.r=1.0"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("K = ["), "{text}");
    fails_with(&["lqr", "--set", "lqr.r=-1"], "lqr.r");
    fails_with(
        &[
            "lqr",
            "--set",
            "lqr.q=[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,-1]]",
        ],
        "positive semi-definite",
    );
}

#[test]
fn simulate_with_a_torque_file_reproduces_the_reference() {
    let reference = reference();
    let t = &reference["trajectories"][1]; // hanging, constant +25
    let dir = tempfile::tempdir().expect("tempdir");
    let torques: Vec<f64> = t["actions"].as_array().expect("actions")[..50]
        .iter()
        .map(f)
        .collect();
    let file = dir.path().join("torques.json");
    std::fs::write(&file, serde_json::to_string(&torques).expect("json")).expect("write");
    let init: Vec<String> = t["init_state"]
        .as_array()
        .expect("init")
        .iter()
        .map(|x| format!("{}", f(x)))
        .collect();
    let init_arg = format!("--init={}", init.join(","));
    let v = ok_json(&[
        "simulate",
        &init_arg,
        "--torques",
        file.to_str().expect("utf8"),
        "--json",
    ]);
    for key in ["observations", "states", "rewards", "torques", "balanced"] {
        assert!(v.get(key).is_some(), "missing key {key}");
    }
    let obs = v["observations"].as_array().expect("observations");
    assert_eq!(obs.len(), 50);
    for k in [0, 10, 49] {
        for i in 0..4 {
            let (got, want) = (f(&obs[k][i]), f(&t["obs"][k][i]));
            assert!(
                (got - want).abs() < 1e-9 * want.abs().max(1.0),
                "step {k} comp {i}"
            );
        }
    }
    assert_eq!(v["balanced"], Value::Bool(false));
}

#[test]
fn simulate_lqr_near_the_top_balances_and_negative_init_parses() {
    let v = ok_json(&[
        "simulate",
        "--init=1.6707963267948966,-0.1,0.5,-0.5",
        "--controller",
        "lqr",
        "--json",
    ]);
    assert_eq!(v["balanced"], Value::Bool(true));
    assert_eq!(v["rewards"].as_array().map(Vec::len), Some(50));
    let v = ok_json(&[
        "simulate",
        "--init=-1.5707963267948966,0,0,0",
        "--controller",
        "zero",
        "--steps",
        "7",
        "--json",
    ]);
    assert_eq!(v["torques"].as_array().map(Vec::len), Some(7));
    assert!((f(&v["rewards"][6]) + 2.0).abs() < 1e-9, "hanging still");
}

#[test]
fn simulate_rejects_bad_input_without_panicking() {
    fails_with(
        &["simulate", "--init", "1,2,3", "--controller", "lqr"],
        "expected 4",
    );
    fails_with(
        &["simulate", "--init", "1,x,3,4", "--controller", "lqr"],
        "not a number",
    );
    fails_with(
        &[
            "simulate",
            "--init",
            "0,0,0,0",
            "--torques",
            "/nonexistent/t.json",
        ],
        "/nonexistent/t.json",
    );
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"not\": \"an array\"}").expect("write");
    fails_with(
        &[
            "simulate",
            "--init",
            "0,0,0,0",
            "--torques",
            bad.to_str().expect("utf8"),
        ],
        "JSON array",
    );
    fails_with(
        &[
            "simulate",
            "--init",
            "0,0,0,0",
            "--controller",
            "lqr",
            "--set",
            "env.mass=3",
        ],
        "mass",
    );
}

#[test]
fn balance_map_writes_the_contract_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("map");
    let o = ssac(&[
        "balance-map",
        "--controller",
        "lqr",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let map = read_json(&out.join("balance_map.json"));
    let balanced = map["balanced"].as_array().expect("balanced");
    assert_eq!(balanced.len(), 41);
    assert!(
        balanced
            .iter()
            .all(|row| row.as_array().map(Vec::len) == Some(41))
    );
    assert_eq!(map["th1"].as_array().map(Vec::len), Some(41));
    assert_eq!(map["th2"].as_array().map(Vec::len), Some(41));
    let fraction = f(&map["fraction"]);
    // The LQR alone balances about 19% of the cells (docs/evaluation.md#orientation): exactly 321 of the
    // 1681 (deterministic; measured with `ssac balance-map --controller lqr`).
    assert_eq!(fraction, 321.0 / 1681.0, "fraction {fraction}");
    let counted = balanced
        .iter()
        .flat_map(|r| r.as_array().expect("row").iter())
        .filter(|b| b.as_bool() == Some(true))
        .count() as f64
        / 1681.0;
    assert!((counted - fraction).abs() < 1e-12);
    assert!(map["criterion"]["description"].as_str().is_some());
    for file in ["balance_map.png", "balance_map.svg", "config.toml"] {
        assert!(out.join(file).exists(), "{file} missing");
    }
}

#[test]
fn trajectory_and_eval_write_their_files_with_the_resolved_config() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("traj");
    let o = ssac(&[
        "trajectory",
        "--controller",
        "lqr",
        "--out",
        out.to_str().expect("utf8"),
        "--set",
        "env.max_torque=20",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).expect("csv");
    assert!(csv.starts_with("time,agent_step,th1,th2"));
    assert_eq!(csv.lines().count(), 1 + 50 * 20, "one row per substep");
    for file in ["trajectory.png", "trajectory.svg"] {
        assert!(out.join(file).exists(), "{file} missing");
    }
    let config = std::fs::read_to_string(out.join("config.toml")).expect("config");
    assert!(
        config.contains("max_torque = 20.0"),
        "resolved config written"
    );

    let out = dir.path().join("eval");
    let o = ssac(&[
        "eval",
        "--controller",
        "lqr",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let eval = read_json(&out.join("eval.json"));
    for key in [
        "mean_return",
        "std_return",
        "map_balanced_fraction",
        "criterion",
    ] {
        assert!(eval.get(key).is_some(), "eval.json lacks {key}");
    }
    assert_eq!(eval["returns"].as_array().map(Vec::len), Some(100));
}

#[test]
fn config_file_is_read_and_checked() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("c.toml");
    std::fs::write(&file, "[criterion]\nnorm = \"l1\"\nthreshold = 0.2\n").expect("write");
    let v = ok_json(&[
        "simulate",
        "--init=1.6707963267948966,-0.1,0.5,-0.5",
        "--controller",
        "lqr",
        "--json",
        "--config",
        file.to_str().expect("utf8"),
    ]);
    assert_eq!(
        v["criterion"]["description"],
        "L1 < 0.2 over the last 10 steps"
    );
    std::fs::write(&file, "[criterion]\nthreshold = \"big\"\n").expect("write");
    fails_with(
        &["lqr", "--config", file.to_str().expect("utf8")],
        "criterion.threshold",
    );
    let paper = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper.toml");
    let out = ssac(&["lqr", "--config", paper]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
