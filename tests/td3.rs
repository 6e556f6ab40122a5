//! TD3 end to end: determinism, exact resume, and the CLI on tiny budgets.

mod common;

use std::panic::AssertUnwindSafe;
use std::path::Path;

use common::{read_json, ssac};
use ssac::algo::offpolicy;
use ssac::algo::run::{Metrics, RunOptions, WALL_TIME};
use ssac::algo::td3::{Td3Config, Td3Learner};
use ssac::env::{Env, Pendulum, PendulumConfig, Transition};
use ssac::rng::{self, Rng};

/// A small Pendulum TD3: updates from step 300, 25 per 100 steps, the actor every third.
fn small() -> Td3Config {
    Td3Config {
        total_steps: 1000,
        hidden: vec![16, 16],
        batch_size: 32,
        learning_starts: 300,
        train_freq: 100,
        gradient_steps: 25,
        policy_delay: 3,
        ..Td3Config::pendulum()
    }
}

fn opts(dir: &Path, total_steps: usize, checkpoint_every: usize) -> RunOptions {
    RunOptions {
        out: dir.to_path_buf(),
        seed: 11,
        total_steps,
        checkpoint_every,
        jsonl: false,
        progress_json: false,
        progress_bar: false,
        tensorboard: false,
    }
}

/// Pendulum that dies (panics) at a given step, as a killed process would.
struct DiesAt {
    env: Pendulum,
    steps: usize,
    die_at: usize,
}

impl Env for DiesAt {
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }
    fn act_dim(&self) -> usize {
        self.env.act_dim()
    }
    fn action_limit(&self) -> f64 {
        self.env.action_limit()
    }
    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        self.env.reset(rng, obs);
    }
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Transition {
        self.steps += 1;
        assert!(self.steps < self.die_at, "killed at step {}", self.steps);
        self.env.step(action, obs)
    }
}

fn run(dir: &Path, resume: bool, checkpoint_every: usize, die_at: usize) -> Metrics {
    let cfg = small();
    let mut init = rng::stream(11, "network-initialisation");
    let mut learner = Td3Learner::new(3, 1, &cfg, &mut init);
    let mut env = DiesAt {
        env: Pendulum::new(PendulumConfig::default()),
        steps: 0,
        die_at,
    };
    let opts = opts(dir, cfg.total_steps, checkpoint_every);
    offpolicy::train(&mut env, &mut learner, cfg.schedule(), &opts, resume).expect("trains")
}

/// The metrics without the wall-time column.
fn without_wall_time(m: &Metrics) -> (Vec<String>, Vec<Vec<f64>>) {
    let keep: Vec<usize> = (0..m.columns.len())
        .filter(|&i| m.columns[i] != WALL_TIME)
        .collect();
    let columns = keep.iter().map(|&i| m.columns[i].clone()).collect();
    // NaN != NaN: compare bit patterns.
    let rows = m
        .rows
        .iter()
        .map(|r| keep.iter().map(|&i| r[i]).collect())
        .collect();
    (columns, rows)
}

fn assert_same(a: &Metrics, b: &Metrics) {
    let (ca, ra) = without_wall_time(a);
    let (cb, rb) = without_wall_time(b);
    assert_eq!(ca, cb);
    assert_eq!(ra.len(), rb.len());
    for (x, y) in ra.iter().zip(&rb) {
        let bits = |r: &Vec<f64>| r.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(x), bits(y), "rows differ: {x:?} vs {y:?}");
    }
}

#[test]
fn same_seed_same_metrics() {
    let (d1, d2) = (
        tempfile::tempdir().expect("temp dir"),
        tempfile::tempdir().expect("temp dir"),
    );
    let a = run(d1.path(), false, 100_000, usize::MAX);
    let b = run(d2.path(), false, 100_000, usize::MAX);
    assert_same(&a, &b);
    assert_eq!(a.rows.len(), 5, "five 200-step episodes");
    let updates = a.column("updates").expect("updates column");
    assert_eq!(
        updates.iter().sum::<f64>(),
        8.0 * 25.0,
        "updates at 300..=1000"
    );
    let q_loss = a.column("q_loss").expect("q_loss column");
    assert!(q_loss[0].is_nan(), "no update in the first episode");
    assert!(q_loss[1..].iter().all(|v| v.is_finite()));
    let actor_loss = a.column("actor_loss").expect("actor_loss column");
    assert!(actor_loss[1..].iter().all(|v| v.is_finite()));
}

#[test]
fn resume_ends_where_an_uninterrupted_run_does() {
    let (d1, d2) = (
        tempfile::tempdir().expect("temp dir"),
        tempfile::tempdir().expect("temp dir"),
    );
    let straight = run(d1.path(), false, 100_000, usize::MAX);
    // Checkpoint at step 600, killed at 700. By 600: 4 update rounds of 25 = 100 critic
    // updates, not a multiple of the delay (3), so the delay phase must come back from the
    // checkpoint.
    let killed = std::panic::catch_unwind(AssertUnwindSafe(|| run(d2.path(), false, 600, 700)));
    assert!(killed.is_err(), "the run died");
    let resumed = run(d2.path(), true, 600, usize::MAX);
    assert_same(&straight, &resumed);
}

#[test]
fn cli_trains_td3_on_pendulum_and_writes_eval_json() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("run");
    let out_s = out.to_str().expect("UTF-8 temp path");
    let o = ssac(&[
        "train",
        "--algo",
        "td3",
        "--env",
        "pendulum",
        "--steps",
        "3000",
        "--seed",
        "3",
        "--out",
        out_s,
        "--set",
        "td3_pendulum.hidden=[32, 32]",
        "--set",
        "td3_pendulum.learning_starts=1000",
    ]);
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let eval = read_json(&out.join("eval.json"));
    let mean = eval["mean_return"].as_f64().expect("mean_return");
    assert!((-2000.0..=0.0).contains(&mean), "mean_return {mean}");
    assert_eq!(eval["episodes"], 10);
    assert_eq!(eval["env_steps"], 3000);
    assert_eq!(eval["algo"], "td3");
    let csv = std::fs::read_to_string(out.join("metrics.csv")).expect("metrics.csv");
    let header = csv.lines().next().unwrap_or_default();
    for col in [
        "episode_return",
        "q_loss",
        "actor_loss",
        "updates",
        "wall_time_s",
    ] {
        assert!(header.split(',').any(|c| c == col), "{col} in {header}");
    }
    assert_eq!(csv.lines().count(), 1 + 15, "15 episodes of 200 steps");
    for f in [
        "model.safetensors",
        "checkpoint.safetensors",
        "learning_curve.png",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let config = std::fs::read_to_string(out.join("config.toml")).expect("config.toml");
    assert!(config.contains("[td3_pendulum]"));

    // `ssac eval RUN_DIR` rebuilds the actor from the checkpoint: the same number.
    std::fs::remove_file(out.join("eval.json")).expect("removes eval.json");
    let o = ssac(&["eval", out_s]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let again = read_json(&out.join("eval.json"));
    assert_eq!(again["mean_return"].as_f64(), Some(mean));
}

#[test]
fn cli_trains_td3_on_the_acrobot() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("run");
    let o = ssac(&[
        "train",
        "--algo",
        "td3",
        "--steps",
        "300",
        "--out",
        out.to_str().expect("UTF-8 temp path"),
        "--set",
        "td3.learning_starts=100",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let eval = read_json(&out.join("eval.json"));
    assert!(eval["mean_return"].as_f64().is_some_and(f64::is_finite));
    assert!(eval["map_balanced_fraction"].as_f64().is_some());
    assert!(out.join("balance_map.json").exists());
}

#[test]
fn bad_td3_settings_are_rejected_with_the_key() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("run");
    let o = ssac(&[
        "train",
        "--algo",
        "td3",
        "--out",
        out.to_str().expect("UTF-8 temp path"),
        "--set",
        "td3.policy_delay=0",
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("td3.policy_delay = 0"), "{err}");
}
