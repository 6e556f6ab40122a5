//! Pins the outputs of a short run of every algorithm, bit for bit: `eval.json` and
//! `metrics.csv` (without their wall-time fields), and for SSAC also `gate.json`,
//! `balance_map.json` and `selection.json`. The runs use the seeds and budgets of the end-to-end tests in
//! `tests/train.rs`, `tests/td3.rs` and `tests/onpolicy.rs`. A refactor must leave every file
//! byte-identical; a change that is meant to change an output re-blesses the files with
//!
//! ```text
//! SSAC_BLESS=1 cargo test --release --test golden
//! ```
//!
//! and the `git diff tests/data/golden/` shows the reviewer exactly which numbers moved.
//!
//! Floats are compared as the text the program wrote (shortest round-trip form), never parsed
//! and re-printed, so equal text means equal f64 bits.

mod common;

use std::path::{Path, PathBuf};

use common::{SSAC_SMALL, metrics_without_wall_time, ok, path};

/// The on-policy overrides of `tests/onpolicy.rs` that shrink each rollout to a few hundred steps.
const ONPOLICY_PPO: &[&str] = &["n_envs=2", "n_steps=64", "n_minibatches=2", "n_epochs=1"];
const ONPOLICY_A2C: &[&str] = &["n_envs=2", "n_steps=5"];
const ONPOLICY_TRPO: &[&str] = &["n_envs=1", "n_steps=128", "vf_iters=1"];

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden")
}

/// JSON keys that hold wall-clock durations: the only fields that differ between two runs.
const WALL_TIME_KEYS: &[&str] = &[
    "\"wall_time_s\"",
    "\"generation_seconds\"",
    "\"pretrain_seconds\"",
];

/// The file's text without the lines of its wall-time fields (`"wall_time_s": …` in JSON).
fn without_wall_time_lines(text: &str) -> String {
    text.lines()
        .filter(|l| !WALL_TIME_KEYS.iter().any(|k| l.trim_start().starts_with(k)))
        .map(|l| format!("{l}\n"))
        .collect()
}

/// The pinned texts of one run: (file name, text).
fn pinned(dir: &Path, extra: &[&str]) -> Vec<(String, String)> {
    let read =
        |f: &str| std::fs::read_to_string(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
    let mut files = vec![
        (
            "eval.json".to_string(),
            without_wall_time_lines(&read("eval.json")),
        ),
        (
            "metrics.csv".to_string(),
            metrics_without_wall_time(dir)
                .iter()
                .map(|l| format!("{l}\n"))
                .collect(),
        ),
    ];
    for f in extra {
        files.push((f.to_string(), without_wall_time_lines(&read(f))));
    }
    files
}

/// Trains `args` into a fresh directory and compares (or, with `SSAC_BLESS=1`, rewrites) the
/// golden files `tests/data/golden/<name>/…`.
fn check(name: &str, args: &[&str], extra: &[&str]) {
    let tmp = tempfile::tempdir().expect("tempdir");
    let run = tmp.path().join(name);
    let mut cmd = vec!["train", "--out", path(&run)];
    cmd.extend_from_slice(args);
    ok(&cmd);
    let golden = golden_dir().join(name);
    let bless = std::env::var("SSAC_BLESS").is_ok_and(|v| v == "1");
    for (file, text) in pinned(&run, extra) {
        let want_path = golden.join(&file);
        if bless {
            std::fs::create_dir_all(&golden).expect("creates the golden directory");
            std::fs::write(&want_path, &text).expect("writes a golden file");
            continue;
        }
        let want = std::fs::read_to_string(&want_path).unwrap_or_else(|e| {
            panic!(
                "{}: {e} (generate it with SSAC_BLESS=1 cargo test --release --test golden)",
                want_path.display()
            )
        });
        if want != text {
            let first = want
                .lines()
                .zip(text.lines())
                .enumerate()
                .find(|(_, (a, b))| a != b);
            panic!(
                "{name}/{file} changed (first differing line: {first:?}; lines {} -> {}). \
                 If the change is intended, re-bless with SSAC_BLESS=1 and review the git diff.",
                want.lines().count(),
                text.lines().count()
            );
        }
    }
}

fn onpolicy(algo: &str, env: &str, steps: &str, tiny: &[&str]) -> Vec<String> {
    let section = if env == "pendulum" {
        format!("{algo}_pendulum")
    } else {
        algo.to_string()
    };
    let mut args: Vec<String> = [
        "--algo", algo, "--env", env, "--seed", "1", "--steps", steps,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for kv in tiny {
        args.push("--set".into());
        args.push(format!("{section}.{kv}"));
    }
    args
}

fn check_owned(name: &str, args: &[String], extra: &[&str]) {
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    check(name, &refs, extra);
}

#[test]
fn sac_outputs_are_pinned() {
    // tests/train.rs: SAC_SMALL, seed 1; and the Pendulum run, seed 0.
    check(
        "sac_acrobot",
        &[
            "--seed",
            "1",
            "--algo",
            "sac",
            "--steps",
            "3000",
            "--checkpoint-every",
            "1000",
            "--set",
            "sac.learning_starts=500",
        ],
        &[],
    );
    check(
        "sac_pendulum",
        &[
            "--seed",
            "0",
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
        &[],
    );
}

#[test]
fn ssac_outputs_are_pinned() {
    // The end-to-end tests' SSAC_SMALL, seed 2.
    check(
        "ssac_acrobot",
        &[&["--seed", "2"], SSAC_SMALL].concat(),
        &["gate.json", "balance_map.json", "selection.json"],
    );
}

#[test]
fn td3_outputs_are_pinned() {
    // tests/td3.rs: the Pendulum CLI run (seed 3) and the acrobot CLI run (default seed).
    check(
        "td3_pendulum",
        &[
            "--algo",
            "td3",
            "--env",
            "pendulum",
            "--steps",
            "3000",
            "--seed",
            "3",
            "--set",
            "td3_pendulum.hidden=[32, 32]",
            "--set",
            "td3_pendulum.learning_starts=1000",
        ],
        &[],
    );
    check(
        "td3_acrobot",
        &[
            "--algo",
            "td3",
            "--steps",
            "300",
            "--set",
            "td3.learning_starts=100",
        ],
        &[],
    );
}

#[test]
fn ppo_outputs_are_pinned() {
    // tests/onpolicy.rs: seed 1, 300 steps on the acrobot, 500 on the Pendulum.
    check_owned(
        "ppo_acrobot",
        &onpolicy("ppo", "acrobot", "300", ONPOLICY_PPO),
        &[],
    );
    check_owned(
        "ppo_pendulum",
        &onpolicy("ppo", "pendulum", "500", ONPOLICY_PPO),
        &[],
    );
}

#[test]
fn a2c_outputs_are_pinned() {
    check_owned(
        "a2c_acrobot",
        &onpolicy("a2c", "acrobot", "300", ONPOLICY_A2C),
        &[],
    );
    check_owned(
        "a2c_pendulum",
        &onpolicy("a2c", "pendulum", "500", ONPOLICY_A2C),
        &[],
    );
}

#[test]
fn trpo_outputs_are_pinned() {
    check_owned(
        "trpo_acrobot",
        &onpolicy("trpo", "acrobot", "300", ONPOLICY_TRPO),
        &[],
    );
    check_owned(
        "trpo_pendulum",
        &onpolicy("trpo", "pendulum", "500", ONPOLICY_TRPO),
        &[],
    );
}
