//! Helpers shared by the end-to-end tests: run the real `ssac` binary and read what it wrote.
#![allow(dead_code)] // each test file uses its own subset

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;

/// Runs `ssac` with `args`.
pub fn ssac(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ssac"))
        .args(args)
        .output()
        .expect("the ssac binary runs")
}

/// Runs `ssac`, asserts success, returns stdout.
pub fn ok(args: &[&str]) -> String {
    let out = ssac(args);
    assert!(
        out.status.success(),
        "ssac {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs `ssac`, asserts it fails with `needle` in stderr and without a panic.
pub fn fails_with(args: &[&str], needle: &str) {
    let out = ssac(args);
    assert!(!out.status.success(), "ssac {args:?} should fail");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(needle),
        "ssac {args:?}: `{needle}` not in: {err}"
    );
    assert!(!err.contains("panicked"), "ssac {args:?} panicked: {err}");
}

pub fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

pub fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// metrics.csv without the wall-time column (the one column that differs between runs).
pub fn metrics_without_wall_time(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).expect("metrics.csv");
    let header: Vec<&str> = text.lines().next().expect("header").split(',').collect();
    let wall = header
        .iter()
        .position(|c| *c == "wall_time_s")
        .expect("wall_time_s column");
    text.lines()
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| *i != wall)
                .map(|(_, c)| c)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}

/// eval.json without `wall_time_s`.
pub fn eval_json(dir: &Path) -> Value {
    let mut v = read_json(&dir.join("eval.json"));
    if let Some(o) = v.as_object_mut() {
        o.remove("wall_time_s");
    }
    v
}

/// A decoded GIF: size, frame count and the sum of the frame delays (centiseconds).
pub struct GifInfo {
    pub width: u16,
    pub height: u16,
    pub frames: usize,
    pub total_delay_cs: u64,
    pub delays: Vec<u16>,
}

/// Decodes every frame of the GIF at `path` (failing the test if it is not a valid GIF).
pub fn read_gif(path: &Path) -> GifInfo {
    let file = std::fs::File::open(path).expect("the GIF exists");
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut decoder = options.read_info(file).expect("a valid GIF header");
    let (width, height) = (decoder.width(), decoder.height());
    let mut delays = Vec::new();
    while let Some(frame) = decoder.read_next_frame().expect("a valid GIF frame") {
        assert_eq!(
            frame.buffer.len(),
            4 * frame.width as usize * frame.height as usize
        );
        delays.push(frame.delay);
    }
    GifInfo {
        width,
        height,
        frames: delays.len(),
        total_delay_cs: delays.iter().map(|&d| d as u64).sum(),
        delays,
    }
}

/// A Pendulum `eval.json` is consistent: 10 returns, each within what 200 steps can cost
/// (the cost per step is at most pi^2 + 0.1 * 8^2 + 0.001 * 2^2 = 16.27), and the mean and
/// (population) standard deviation are those of the returns.
pub fn assert_pendulum_eval(eval: &Value) {
    let returns: Vec<f64> = eval["returns"]
        .as_array()
        .expect("returns")
        .iter()
        .map(|r| r.as_f64().expect("a number"))
        .collect();
    assert_eq!(returns.len(), 10);
    let worst = -200.0 * (std::f64::consts::PI.powi(2) + 0.1 * 64.0 + 0.001 * 4.0);
    assert!(
        returns.iter().all(|r| (worst..=0.0).contains(r)),
        "returns out of [{worst}, 0]: {returns:?}"
    );
    let mean = returns.iter().sum::<f64>() / 10.0;
    let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / 10.0).sqrt();
    let got = |k: &str| eval[k].as_f64().expect(k);
    assert!((got("mean_return") - mean).abs() < 1e-9 * mean.abs().max(1.0));
    assert!((got("std_return") - std).abs() < 1e-9 * std.max(1.0));
}

/// A small SSAC run (30,000 steps, 20,000 of them gate data) shared by the end-to-end tests:
/// seconds, but every phase of the schedule.
pub const SSAC_SMALL: &[&str] = &[
    "--algo",
    "ssac",
    "--steps",
    "30000",
    "--checkpoint-every",
    "2500",
    "--set",
    "ssac.gate.data_steps=20000",
    "--set",
    "ssac.gate.pretrain_epochs=20",
    "--set",
    "ssac.gate.test_states=500",
    "--set",
    "ssac.gate.update_every=2000",
    "--set",
    "ssac.sac.learning_starts=2000",
    "--set",
    "ssac.sac.replay_batch=512",
];

/// [`SSAC_SMALL`] on the cart-pole (`[ssac_chain]`): 40,000 steps, 20,000 of them gate data
/// (100 LQR rollouts of 200 steps).
pub const SSAC_CHAIN_SMALL: &[&str] = &[
    "--env",
    "cartpole",
    "--algo",
    "ssac",
    "--steps",
    "40000",
    "--checkpoint-every",
    "5000",
    "--set",
    "ssac_chain.gate.data_steps=20000",
    "--set",
    "ssac_chain.gate.pretrain_epochs=20",
    "--set",
    "ssac_chain.gate.test_states=500",
    "--set",
    "ssac_chain.gate.update_every=4000",
    "--set",
    "ssac_chain.sac.learning_starts=2000",
    "--set",
    "ssac_chain.sac.replay_batch=512",
];
