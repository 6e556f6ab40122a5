//! A run trained on a chain system, seen by every command that takes `--run`: `balance-map`
//! (the run's own map again, and the same policy on a changed plant), `trajectory` (CSV,
//! JSON, figures, GIF, agreeing with `simulate --run`), `animate` and `robustness` (whose
//! model-family map is `balance-map` on the perturbed plant).

mod common;

use std::path::Path;

use common::{SSAC_CHAIN_SMALL, eval_json, fails_with, ok, path, read_gif, read_json};
use serde_json::Value;

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("an array")
        .iter()
        .map(|x| x.as_f64().expect("a number"))
        .collect()
}

#[test]
fn a_chain_run_is_seen_by_balance_map_trajectory_animate_and_robustness() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let run = tmp.path().join("run");
    let mut args = vec!["train", "--seed", "5", "--out", path(&run)];
    args.extend_from_slice(SSAC_CHAIN_SMALL);
    // A gate pre-trained as by default (a short run otherwise): it hands over near the top.
    args.extend_from_slice(&[
        "--set",
        "ssac_chain.gate.data_steps=1000000",
        "--set",
        "ssac_chain.gate.pretrain_epochs=200",
    ]);
    ok(&args);
    let eval = eval_json(&run);

    // balance-map --run: the map of the run's own evaluation, cell for cell.
    let bm = tmp.path().join("bm");
    let out = ok(&["balance-map", "--run", path(&run), "--out", path(&bm)]);
    assert!(out.contains("ssac on cartpole"), "{out}");
    let map = read_json(&bm.join("balance_map.json"));
    let own = read_json(&run.join("balance_map.json"));
    assert_eq!(map["balanced"], own["balanced"]);
    assert_eq!(map["fraction"], eval["map_balanced_fraction"]);
    assert!(
        map["fraction"].as_f64().expect("fraction") > 0.0,
        "the gate hands the upright cells to the LQR"
    );
    assert!(bm.join("balance_map.png").exists() && bm.join("system.toml").exists());

    // trajectory --run: from hanging at rest; every substep in the CSV, agreeing with the
    // JSON and with `simulate --run` from the same state.
    let tr = tmp.path().join("tr");
    ok(&["trajectory", "--run", path(&run), "--out", path(&tr)]);
    for f in [
        "trajectory.csv",
        "trajectory.json",
        "trajectory.png",
        "trajectory.svg",
        "trajectory_input.png",
        "trajectory.gif",
        "system.toml",
    ] {
        assert!(tr.join(f).exists(), "{f} missing");
    }
    let traj = read_json(&tr.join("trajectory.json"));
    let sim: Value = serde_json::from_str(&ok(&[
        "simulate",
        "--env",
        "cartpole",
        "--run",
        path(&run),
        "--init=0,3.141592653589793,0,0",
        "--json",
    ]))
    .expect("json");
    for key in [
        "observations",
        "states",
        "torques",
        "balance_controller",
        "balanced",
    ] {
        assert_eq!(traj[key], sim[key], "{key}");
    }
    let steps = traj["observations"].as_array().map_or(0, Vec::len);
    let csv = std::fs::read_to_string(tr.join("trajectory.csv")).expect("csv");
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some(
            "time,agent_step,x,phi1,xdot,phi1dot,obs_x,obs_phi1,obs_xdot,obs_phi1dot,input,\
             balance_controller"
        )
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|c| c.parse().expect("a number")).collect())
        .collect();
    assert_eq!(rows.len(), 5 * steps, "five substeps per agent step");
    // The state after the last substep of each agent step is the JSON's state of that step.
    let states = traj["states"].as_array().expect("states");
    for k in [0, steps / 2, steps - 1] {
        let row = &rows[5 * k + 4];
        assert_eq!(row[1], k as f64);
        assert_eq!(&row[2..6], &numbers(&states[k])[..], "step {k}");
    }
    // The mean input over an agent step's substeps is its reported torque.
    let torques = numbers(&traj["torques"]);
    for k in [0, steps - 1] {
        let mean: f64 = rows[5 * k..5 * k + 5].iter().map(|r| r[10]).sum::<f64>() / 5.0;
        assert!(
            (mean - torques[k]).abs() < 1e-9,
            "step {k}: {mean} vs {}",
            torques[k]
        );
    }

    // animate --run: the same episode, a frame every 0.05 s.
    let gif = tmp.path().join("a.gif");
    let out = ok(&["animate", "--run", path(&run), "--out", path(&gif)]);
    let ret = traj["return"].as_f64().expect("return");
    assert!(out.contains(&format!("return {ret:.3}")), "{out} vs {ret}");
    assert_eq!(read_gif(&gif).frames, steps + 1);

    // The policy on another plant: its LQR stays the nominal one, the plant changes.
    let heavy = tmp.path().join("heavy");
    ok(&[
        "balance-map",
        "--run",
        path(&run),
        "--set",
        "env.m_cart=1.2",
        "--out",
        path(&heavy),
    ]);
    let system = std::fs::read_to_string(heavy.join("system.toml")).expect("system.toml");
    assert!(system.contains("m_cart = 1.2"), "{system}");

    // robustness --run: judged from the reset's starts; with no perturbation it is the
    // evaluation's success; the model family's map is balance-map on that plant.
    let rb = tmp.path().join("rb");
    ok(&[
        "robustness",
        "--run",
        path(&run),
        "--families",
        "model:m_cart,delay",
        "--seeds",
        "1",
        "--out",
        path(&rb),
    ]);
    let report = read_json(&rb.join("robustness.json"));
    assert_eq!(report["system"], "cartpole");
    assert_eq!(report["policy"], "ssac");
    assert_eq!(report["episodes"], 100);
    let families = report["families"].as_array().expect("families");
    let delay = families
        .iter()
        .find(|f| f["name"] == "delay")
        .expect("delay");
    let levels = numbers(&delay["levels"]);
    let at_zero = levels.iter().position(|&l| l == 0.0).expect("level 0");
    assert_eq!(
        delay["success"][at_zero], eval["eval_balanced_fraction"],
        "no delay: the evaluation's starts and outcome"
    );
    let maps = report["maps"].as_array().expect("maps");
    let m = maps
        .iter()
        .find(|m| m["family"] == "model:m_cart")
        .expect("model map");
    let level = m["level"].as_f64().expect("level");
    let changed = tmp.path().join("changed");
    ok(&[
        "balance-map",
        "--run",
        path(&run),
        "--set",
        &format!("env.m_cart={level}"),
        "--out",
        path(&changed),
    ]);
    let file = m["file"].as_str().expect("file");
    let family_map = read_json(&rb.join(file));
    assert_eq!(
        family_map["balanced"],
        read_json(&changed.join("balance_map.json"))["balanced"]
    );
    assert!(Path::new(&rb.join("robustness_delay.png")).exists());

    // A run brings its own system.
    fails_with(
        &[
            "trajectory",
            "--run",
            path(&run),
            "--env",
            "double-cartpole",
            "--out",
            path(&tmp.path().join("x")),
        ],
        "trained on cartpole",
    );
    fails_with(
        &[
            "balance-map",
            "--run",
            path(&run),
            "--preset",
            "authors",
            "--out",
            path(&tmp.path().join("y")),
        ],
        "--config and --preset",
    );
}
