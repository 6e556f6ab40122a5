//! End-to-end runs of `ssac train --algo ppo|a2c|trpo` on tiny budgets: the run directory
//! holds the metrics, the checkpoint, the deployable model and eval.json, and `--resume`
//! continues a finished-early run.

mod common;

use std::path::Path;

use common::{ok, read_json};

/// Overrides that shrink each preset's rollout to a few hundred steps.
fn tiny(algo: &str, section: &str) -> Vec<String> {
    let set = |kv: &str| format!("{section}.{kv}");
    match algo {
        "ppo" => vec![
            set("n_envs=2"),
            set("n_steps=64"),
            set("n_minibatches=2"),
            set("n_epochs=1"),
        ],
        "a2c" => vec![set("n_envs=2"), set("n_steps=5")],
        _ => vec![set("n_envs=1"), set("n_steps=128"), set("vf_iters=1")],
    }
}

fn train(algo: &str, env: &str, dir: &Path, steps: &str) -> String {
    let section = if env == "pendulum" {
        format!("{algo}_pendulum")
    } else {
        algo.to_string()
    };
    let out = dir.to_str().expect("utf8").to_string();
    let mut args: Vec<String> = [
        "train", "--algo", algo, "--env", env, "--seed", "1", "--steps", steps, "--out", &out,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for kv in tiny(algo, &section) {
        args.push("--set".into());
        args.push(kv);
    }
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    ok(&refs)
}

#[test]
fn pendulum_runs_write_eval_json_metrics_and_a_model() {
    for algo in ["ppo", "a2c", "trpo"] {
        let dir = tempfile::tempdir().expect("tempdir");
        let run = dir.path().join(algo);
        let stdout = train(algo, "pendulum", &run, "500");
        assert!(stdout.contains("on pendulum: return"), "{stdout}");
        let eval = read_json(&run.join("eval.json"));
        assert_eq!(eval["algo"], algo);
        assert_eq!(eval["returns"].as_array().map(Vec::len), Some(10));
        common::assert_pendulum_eval(&eval);
        assert!(eval["env_steps"].as_u64().is_some_and(|s| s >= 500));
        let csv = std::fs::read_to_string(run.join("metrics.csv")).expect("metrics.csv");
        let header = csv.lines().next().expect("header");
        for col in [
            "env_steps",
            "episode",
            "episode_return",
            "episode_length",
            "balanced",
            "wall_time_s",
        ] {
            assert!(
                header.split(',').any(|c| c == col),
                "{algo}: no {col} in {header}"
            );
        }
        assert!(csv.lines().count() >= 3, "{algo}: episodes logged");
        for file in [
            "model.safetensors",
            "checkpoint.safetensors",
            "config.toml",
            "run.json",
        ] {
            assert!(run.join(file).exists(), "{algo}: {file} missing");
        }
    }
}

#[test]
fn an_acrobot_run_writes_the_evaluation_protocol_and_resumes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("ppo");
    train("ppo", "acrobot", &run, "300");
    let eval = read_json(&run.join("eval.json"));
    for key in [
        "mean_return",
        "std_return",
        "map_balanced_fraction",
        "criterion",
        "last_episode_return",
    ] {
        assert!(eval.get(key).is_some(), "eval.json lacks {key}");
    }
    assert_eq!(eval["returns"].as_array().map(Vec::len), Some(100));
    for file in ["balance_map.json", "learning_curve.png", "trajectory.csv"] {
        assert!(run.join(file).exists(), "{file} missing");
    }
    let csv = std::fs::read_to_string(run.join("metrics.csv")).expect("metrics.csv");
    let balanced = csv
        .lines()
        .nth(1)
        .and_then(|l| l.split(',').nth(4))
        .expect("a row");
    assert!(
        balanced == "0" || balanced == "1",
        "acrobot episodes are judged: {balanced}"
    );

    // --resume continues to the run's own budget: raise it in run.json as a longer run would.
    let info = run.join("run.json");
    let text = std::fs::read_to_string(&info).expect("run.json");
    std::fs::write(
        &info,
        text.replace("\"total_steps\": 300", "\"total_steps\": 600"),
    )
    .expect("write");
    ok(&["train", "--resume", run.to_str().expect("utf8")]);
    let eval = read_json(&run.join("eval.json"));
    assert!(
        eval["env_steps"].as_u64().is_some_and(|s| s >= 600),
        "{}",
        eval["env_steps"]
    );
}
