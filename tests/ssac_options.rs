//! SSAC's optional gate and training settings end to end: the LQR region-of-attraction floor,
//! rollout labels from visited states, and domain randomisation (all off by default).

mod common;

use common::{ok, path, read_json};

#[test]
fn rollout_labels_and_the_roa_floor_reach_the_gate() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let run = tmp.path().join("run");
    ok(&[
        "train",
        "--seed",
        "1",
        "--steps",
        "16000",
        "--out",
        path(&run),
        "--set",
        "ssac.gate.data_steps=10000",
        "--set",
        "ssac.gate.pretrain_epochs=5",
        "--set",
        "ssac.gate.test_states=200",
        "--set",
        "ssac.gate.update_every=2000",
        "--set",
        "ssac.sac.learning_starts=1000",
        "--set",
        "ssac.sac.replay_batch=256",
        "--set",
        "ssac.gate.roa_floor=true",
        "--set",
        "ssac.gate.roa_samples=2000",
        "--set",
        "ssac.gate.online_labels=none",
        "--set",
        "ssac.gate.rollout_labels=300",
        "--set",
        "ssac.randomize_masses=0.1",
        "--set",
        "ssac.randomize_velocity=[1.0, 1.0]",
    ]);
    let gate = read_json(&run.join("gate.json"));
    let updates = gate["online_updates"].as_u64().expect("online_updates");
    assert_eq!(updates, 3, "6000 SSAC steps, an update every 2000");
    // Only rollout labels are added online: 300 per update.
    assert_eq!(
        gate["final_samples"].as_u64(),
        Some(200 + 300 * updates),
        "{gate}"
    );
    let floor = &gate["roa_floor"];
    assert!(floor["rho"].as_f64().is_some_and(|r| r > 0.0), "{gate}");
    assert_eq!(floor["samples"], 2000);
    // The evaluation rebuilds the same floor: the goal is handed to the LQR at once.
    let out = ok(&[
        "simulate",
        "--init=1.5707963267948966,0,0,0",
        "--run",
        path(&run),
        "--json",
    ]);
    let sim: serde_json::Value = serde_json::from_str(&out).expect("json");
    assert_eq!(sim["balance_controller"][0], true, "{sim}");
    assert_eq!(sim["balanced"], true);
}
