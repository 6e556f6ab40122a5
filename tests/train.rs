//! Training end to end on tiny budgets: the run directory's contract, determinism, and exact
//! resume after SIGKILL, for SAC and SSAC.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};

use common::{SSAC_CHAIN_SMALL, SSAC_SMALL, eval_json, metrics_without_wall_time, ok, path, ssac};
use std::time::{Duration, Instant};

use serde_json::Value;

const SAC_SMALL: &[&str] = &[
    "--algo",
    "sac",
    "--steps",
    "3000",
    "--checkpoint-every",
    "1000",
    "--set",
    "sac.learning_starts=500",
];

fn train(dir: &Path, seed: &str, extra: &[&str]) -> String {
    let mut args = vec!["train", "--seed", seed, "--out", path(dir)];
    args.extend_from_slice(extra);
    ok(&args)
}

#[test]
fn sac_run_directory_has_the_contract_files() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("sac");
    let out = train(&dir, "1", SAC_SMALL);
    assert!(out.contains("balance map"), "{out}");
    for f in [
        "config.toml",
        "run.json",
        "metrics.csv",
        "checkpoint.safetensors",
        "model.safetensors",
        "eval.json",
        "balance_map.json",
        "balance_map.png",
        "trajectory.csv",
        "trajectory.png",
        "trajectory.gif",
        "learning_curve.png",
        "learning_curve.svg",
    ] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    // The trajectory as a real-time animation: 50 agent steps of 0.2 s, a frame every 0.05 s.
    let gif = common::read_gif(&dir.join("trajectory.gif"));
    assert_eq!((gif.width, gif.height, gif.frames), (320, 320, 201));
    assert_eq!(
        gif.total_delay_cs - *gif.delays.last().expect("frames") as u64,
        1000
    );

    let eval = eval_json(&dir);
    for key in [
        "mean_return",
        "std_return",
        "map_balanced_fraction",
        "criterion",
        "env_steps",
    ] {
        assert!(eval.get(key).is_some(), "eval.json lacks {key}");
    }
    assert_eq!(eval["env_steps"], 3000);
    let header = std::fs::read_to_string(dir.join("metrics.csv")).expect("csv");
    let header = header.lines().next().expect("header");
    assert!(
        header.starts_with("env_steps,episode,episode_return"),
        "{header}"
    );
    // 3000 steps of 50-step episodes.
    assert_eq!(metrics_without_wall_time(&dir).len(), 1 + 60);

    // Re-running the evaluation from the checkpoint gives the same numbers.
    let before = eval_json(&dir);
    ok(&["eval", path(&dir)]);
    assert_eq!(eval_json(&dir), before);

    // A second run into the same directory is refused, not overwritten.
    let again = ssac(&["train", "--algo", "sac", "--out", path(&dir)]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
}

#[test]
fn sac_same_seed_gives_identical_metrics() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    train(&a, "7", SAC_SMALL);
    train(&b, "7", SAC_SMALL);
    train(&c, "8", SAC_SMALL);
    assert_eq!(metrics_without_wall_time(&a), metrics_without_wall_time(&b));
    assert_ne!(metrics_without_wall_time(&a), metrics_without_wall_time(&c));
    assert_eq!(eval_json(&a), eval_json(&b));
    let model = |d: &Path| std::fs::read(d.join("model.safetensors")).expect("model");
    assert!(model(&a) == model(&b), "the weights differ");
}

/// Starts a run, SIGKILLs it once a checkpoint exists (mid-run), resumes it, and checks that
/// it ends exactly as an uninterrupted run with the same seed.
fn killed_and_resumed_equals_uninterrupted(extra: &[&str]) {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (whole, killed) = (tmp.path().join("whole"), tmp.path().join("killed"));
    train(&whole, "5", extra);

    let mut args = vec!["train", "--seed", "5", "--out", path(&killed)];
    args.extend_from_slice(extra);
    let mut child = Command::new(env!("CARGO_BIN_EXE_ssac"))
        .args(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    let checkpoint = killed.join("checkpoint.safetensors");
    let start = Instant::now();
    while !checkpoint.exists() && start.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().expect("SIGKILL");
    let status = child.wait().expect("waits for the child");
    assert!(checkpoint.exists(), "no checkpoint was written");
    // The kill landed mid-run: the process did not exit by itself, no evaluation was written,
    // and the metrics on disk stop short of the uninterrupted run's.
    assert!(
        !status.success(),
        "the run finished before the kill: {status:?}"
    );
    assert!(
        !killed.join("eval.json").exists(),
        "the killed run got to its evaluation"
    );
    // metrics.csv is written after the first checkpoint: a kill between the two leaves none.
    let partial = if killed.join("metrics.csv").exists() {
        metrics_without_wall_time(&killed).len()
    } else {
        0
    };
    let full = metrics_without_wall_time(&whole).len();
    assert!(
        partial < full,
        "{partial} of {full} metric rows before the resume"
    );
    ok(&["train", "--resume", path(&killed)]);

    assert_eq!(
        metrics_without_wall_time(&whole),
        metrics_without_wall_time(&killed)
    );
    let model = |d: &Path| std::fs::read(d.join("model.safetensors")).expect("model");
    assert!(model(&whole) == model(&killed), "the final weights differ");
    assert_eq!(eval_json(&whole), eval_json(&killed));
}

#[test]
fn sac_resume_after_sigkill_is_exact() {
    killed_and_resumed_equals_uninterrupted(SAC_SMALL);
}

#[test]
fn ssac_resume_after_sigkill_is_exact() {
    killed_and_resumed_equals_uninterrupted(SSAC_SMALL);
}

#[test]
fn ssac_on_a_chain_system_resumes_exactly() {
    killed_and_resumed_equals_uninterrupted(SSAC_CHAIN_SMALL);
}

#[test]
fn ssac_run_of_only_gate_data_says_it_did_not_train() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let mut args = SSAC_SMALL.to_vec();
    let at = args.iter().position(|&a| a == "30000").expect("steps");
    args[at] = "20000";
    let out = train(tmp.path(), "2", &args);
    assert!(
        out.contains("the run's 20000 environment steps are not more than the gate's")
            && out.contains("no training step"),
        "{out}"
    );
}

#[test]
fn ssac_run_directory_has_gate_outputs_and_is_deterministic() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let out = train(&a, "2", SSAC_SMALL);
    assert!(out.contains("gate:"), "{out}");
    assert!(!out.contains("no training step"), "{out}");
    train(&b, "2", SSAC_SMALL);
    assert_eq!(metrics_without_wall_time(&a), metrics_without_wall_time(&b));
    for f in [
        "gate.json",
        "gate_map_before_angles.png",
        "gate_map_before_velocities.png",
        "gate_map_after_angles.png",
        "gate_map_after_velocities.svg",
        "gate_map_after_angles.json",
        "balanced_episodes.png",
        "lqr_fraction.png",
        "balance_map_l1_0.2.json",
    ] {
        assert!(a.join(f).exists(), "{f} missing");
    }
    let gate: Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("gate.json")).expect("gate.json"))
            .expect("json");
    assert_eq!(gate["rollouts"], 400, "20000 steps of 50-step LQR rollouts");
    for key in ["precision", "recall"] {
        assert!(gate["before"].get(key).is_some() && gate["after"].get(key).is_some());
    }
    // The metrics start after the gate pre-training (env steps count it).
    let rows = metrics_without_wall_time(&a);
    let first: f64 = rows[1]
        .split(',')
        .next()
        .expect("cell")
        .parse()
        .expect("number");
    assert_eq!(first, 20_050.0);
    let eval = eval_json(&a);
    assert_eq!(eval["env_steps"], 30_000);
}

#[test]
fn pendulum_sac_runs_end_to_end() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("p");
    let out = train(
        &dir,
        "0",
        &[
            "--algo",
            "sac",
            "--env",
            "pendulum",
            "--steps",
            "1000",
            "--set",
            "sac_pendulum.hidden=[32,32]",
            "--set",
            "sac_pendulum.batch_size=32",
            "--set",
            "sac_pendulum.replay_batch=32",
        ],
    );
    assert!(out.contains("on pendulum"), "{out}");
    let eval = eval_json(&dir);
    assert_eq!(eval["episodes"], 10);
    common::assert_pendulum_eval(&eval);
}

#[test]
fn bad_training_input_is_a_clear_error() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("x");
    for (args, needle) in [
        (
            vec!["train", "--algo", "sac", "--steps=-5", "--out", path(&dir)],
            "--steps",
        ),
        (
            vec![
                "train",
                "--algo",
                "sac",
                "--steps",
                "1.5",
                "--out",
                path(&dir),
            ],
            "whole number",
        ),
        (
            vec![
                "train",
                "--algo",
                "ssac",
                "--env",
                "pendulum",
                "--out",
                path(&dir),
            ],
            "acrobot",
        ),
        (
            vec![
                "train",
                "--algo",
                "sac",
                "--out",
                path(&dir),
                "--set",
                "sac.gamma=1.5",
            ],
            "sac.gamma",
        ),
        (
            vec!["train", "--resume", "/nonexistent/run"],
            "not a run directory",
        ),
    ] {
        let out = ssac(&args);
        assert!(!out.status.success(), "{args:?} should fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: `{needle}` not in {err}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
}

#[test]
fn a_diverging_run_stops_with_a_clear_message_and_keeps_its_checkpoint() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("nan");
    let out = ssac(&[
        "train",
        "--algo",
        "sac",
        "--steps",
        "3000",
        "--checkpoint-every",
        "100",
        "--set",
        "sac.learning_starts=200",
        "--set",
        "sac.lr=1e12",
        "--out",
        path(&dir),
    ]);
    assert!(!out.status.success(), "a lr of 1e12 must diverge");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("became") && err.contains("checkpoint"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(dir.join("checkpoint.safetensors").exists());
}

/// [`SSAC_SMALL`] with the policy selection on: a candidate every 2,000 steps of the last
/// 10,000 (the run's last 10,000 of 30,000), 40 episodes each.
const SSAC_SELECT_SMALL: &[&str] = &[
    "--set",
    "ssac.select.every=2000",
    "--set",
    "ssac.select.from=0.0",
    "--set",
    "ssac.select.episodes=40",
];

fn with_selection(base: &[&'static str]) -> Vec<&'static str> {
    let mut args = base.to_vec();
    args.extend_from_slice(SSAC_SELECT_SMALL);
    args
}

#[test]
fn ssac_with_policy_selection_resumes_exactly() {
    killed_and_resumed_equals_uninterrupted(&with_selection(SSAC_SMALL));
}

/// The selection tests candidates and keeps the best without touching training: the metrics
/// are those of the run without it, and the final weights are the last ones exactly when the
/// last candidate is the one chosen.
#[test]
fn policy_selection_keeps_the_best_candidate_and_leaves_training_alone() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (plain, selected) = (tmp.path().join("plain"), tmp.path().join("selected"));
    // Both from `--preset paper` (the default's other additions change training itself).
    let paper = [SSAC_SMALL, &["--preset", "paper"]].concat();
    train(&plain, "3", &paper);
    train(&selected, "3", &with_selection(&paper));
    assert!(!plain.join("selection.json").exists());
    assert_eq!(
        metrics_without_wall_time(&plain),
        metrics_without_wall_time(&selected)
    );
    let report = common::read_json(&selected.join("selection.json"));
    let candidates = report["candidates"].as_array().expect("candidates");
    // SSAC starts after 20,000 steps of gate data: candidates at 20,000 + 2,000 k (the first
    // episode boundary at or after each), and at the end.
    assert!(candidates.len() >= 5, "{report}");
    let steps: Vec<u64> = candidates
        .iter()
        .map(|c| c["env_steps"].as_u64().expect("env_steps"))
        .collect();
    assert!(steps.windows(2).all(|w| w[0] < w[1]), "{steps:?}");
    assert_eq!(steps.last(), Some(&30000));
    let key = |c: &Value| {
        (
            c["balanced"].as_u64().expect("balanced"),
            c["mean_return"].as_f64().expect("mean_return"),
        )
    };
    let best = candidates
        .iter()
        .fold(None::<&Value>, |b, c| match b {
            Some(b) if key(b) >= key(c) => Some(b),
            _ => Some(c),
        })
        .expect("a candidate");
    assert_eq!(&report["chosen"], best, "{report}");
    let model = |d: &Path| std::fs::read(d.join("model.safetensors")).expect("model");
    let last_chosen = best["env_steps"] == 30000;
    assert_eq!(
        model(&plain) == model(&selected),
        last_chosen,
        "chosen: {best}"
    );
    let config = std::fs::read_to_string(selected.join("config.toml")).expect("config");
    assert!(config.contains("[ssac.select]"), "{config}");
}
