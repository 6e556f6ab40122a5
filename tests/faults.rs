//! Faults a user hit, each through the real CLI: a closed stdout, signals, a second writer,
//! commands that are not the run's own, corrupted and crafted run files, absurd input.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use common::{eval_json, metrics_without_wall_time, ok, path};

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

fn spawn(args: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_ssac"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn ssac")
}

/// Reads `n` lines of the child's stdout, then closes it (as `| head -n` does) and waits.
fn read_lines_then_close(
    mut child: std::process::Child,
    n: usize,
) -> (Vec<String>, std::process::Output) {
    let stdout = child.stdout.take().expect("stdout");
    let mut lines = Vec::new();
    let mut reader = BufReader::new(stdout);
    for _ in 0..n {
        let mut line = String::new();
        reader.read_line(&mut line).expect("a line");
        lines.push(line);
    }
    drop(reader);
    let out = child.wait_with_output().expect("wait");
    (lines, out)
}

#[test]
fn a_closed_stdout_neither_panics_nor_stops_a_command() {
    // ~100,000 lines: far more than a pipe buffer, so the writes after `head` hit EPIPE.
    let child = spawn(&[
        "simulate",
        "--init=-1.57,0,0,0",
        "--controller",
        "energy",
        "--steps",
        "100000",
    ]);
    let (lines, out) = read_lines_then_close(child, 1);
    assert!(lines[0].starts_with("step"), "{lines:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}: {err}", out.status);
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_closed_stdout_does_not_kill_or_change_a_training_run() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (piped, whole) = (tmp.path().join("piped"), tmp.path().join("whole"));
    let mut args = vec![
        "train",
        "--seed",
        "3",
        "--progress-json",
        "--out",
        path(&piped),
    ];
    args.extend_from_slice(SAC_SMALL);
    let (lines, out) = read_lines_then_close(spawn(&args), 2);
    assert!(lines[1].contains("env_steps"), "{lines:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}: {err}", out.status);
    assert!(!err.contains("panicked"), "{err}");
    // The run finished, and exactly as one whose output was read to the end.
    let mut args = vec![
        "train",
        "--seed",
        "3",
        "--progress-json",
        "--out",
        path(&whole),
    ];
    args.extend_from_slice(SAC_SMALL);
    ok(&args);
    assert_eq!(eval_json(&piped)["env_steps"], 3000);
    assert_eq!(
        metrics_without_wall_time(&piped),
        metrics_without_wall_time(&whole)
    );
    assert_eq!(eval_json(&piped), eval_json(&whole));
}
