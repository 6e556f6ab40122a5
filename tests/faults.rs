//! Faults a user hit, each through the real CLI: a closed stdout, signals, a second writer,
//! commands that are not the run's own, corrupted and crafted run files, absurd input.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use common::{SSAC_SMALL, eval_json, metrics_without_wall_time, ok, path};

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
    // The chain systems' table too.
    let child = spawn(&[
        "simulate",
        "--env",
        "cartpole",
        "--init=0,0.1,0,0",
        "--controller",
        "lqr",
        "--steps",
        "100000",
    ]);
    let (lines, out) = read_lines_then_close(child, 1);
    assert!(lines[0].trim_start().starts_with("step"), "{lines:?}");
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

/// Waits until `file` exists (at most two minutes).
fn wait_for(file: &std::path::Path) {
    let start = std::time::Instant::now();
    while !file.exists() && start.elapsed() < std::time::Duration::from_secs(120) {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert!(file.exists(), "{} never appeared", file.display());
}

#[test]
fn a_second_writer_is_refused_and_sigkill_releases_the_lock() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("run");
    // Long enough to be still running while the second writers knock.
    let mut first = Command::new(env!("CARGO_BIN_EXE_ssac"))
        .args([
            "train",
            "--algo",
            "sac",
            "--steps",
            "200000",
            "--out",
            path(&dir),
        ])
        .args([
            "--checkpoint-every",
            "500",
            "--set",
            "sac.learning_starts=100",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    wait_for(&dir.join("checkpoint.safetensors"));
    for args in [
        vec!["train", "--algo", "sac", "--out", path(&dir)],
        vec!["train", "--resume", path(&dir)],
        vec!["eval", path(&dir)],
    ] {
        common::fails_with(&args, "in use");
    }
    assert!(
        first.try_wait().expect("try_wait").is_none(),
        "the first run was still running"
    );
    first.kill().expect("SIGKILL");
    let _ = first.wait();
    // The lock went with the process: the run can be evaluated (and resumed) at once. The
    // evaluation of the unfinished run says so, in its message and in eval.json.
    let out = common::ssac(&["eval", path(&dir)]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("unfinished") && err.contains("--resume"),
        "{err}"
    );
    let eval = eval_json(&dir);
    assert_eq!(eval["partial"], true, "{eval}");
    assert!(
        eval["env_steps"].as_u64().is_some_and(|n| n < 200_000),
        "{eval}"
    );
}

/// Byte range of tensor `name`'s data in a safetensors file.
fn tensor_bytes(file: &[u8], name: &str) -> std::ops::Range<usize> {
    let n = u64::from_le_bytes(file[..8].try_into().expect("8 bytes")) as usize;
    let header: serde_json::Value = serde_json::from_slice(&file[8..8 + n]).expect("header");
    let offsets = &header[name]["data_offsets"];
    let (a, b) = (
        offsets[0].as_u64().expect("start"),
        offsets[1].as_u64().expect("end"),
    );
    8 + n + a as usize..8 + n + b as usize
}

#[test]
fn a_flipped_bit_in_a_checkpoint_or_model_is_an_error_naming_the_file_and_tensor() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("run");
    let mut args = vec!["train", "--seed", "1", "--out", path(&dir)];
    args.extend_from_slice(SAC_SMALL);
    ok(&args);
    assert!(
        eval_json(&dir).get("partial").is_none(),
        "a finished run is not partial"
    );
    let checkpoint = dir.join("checkpoint.safetensors");
    let pristine = std::fs::read(&checkpoint).expect("checkpoint");
    for tensor in ["sac.policy.0.weight", "replay.obs", "metrics"] {
        let mut bytes = pristine.clone();
        let range = tensor_bytes(&bytes, tensor);
        bytes[(range.start + range.end) / 2] ^= 0x10;
        std::fs::write(&checkpoint, &bytes).expect("write");
        for args in [
            vec!["eval", path(&dir)],
            vec!["simulate", "--init=0,0,0,0", "--run", path(&dir)],
        ] {
            common::fails_with(
                &args,
                &format!("checkpoint.safetensors: tensor '{tensor}' is corrupted"),
            );
        }
    }
    // A flipped bit in the metadata (the RNG state, the metrics' column names) too.
    let mut bytes = pristine.clone();
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    let header = String::from_utf8(bytes[8..8 + n].to_vec()).expect("utf-8");
    let at = 8 + header.find("episode_return").expect("the metrics columns");
    bytes[at] ^= 0x01; // 'e' -> 'd'
    std::fs::write(&checkpoint, &bytes).expect("write");
    common::fails_with(&["eval", path(&dir)], "the metadata is corrupted");
    std::fs::write(&checkpoint, &pristine).expect("write");
    ok(&["eval", path(&dir)]);

    // model.safetensors, the file a user deploys, is checked the same way.
    let model = dir.join("model.safetensors");
    assert!(ssac::nn::TensorStore::load(&model).is_ok());
    let mut bytes = std::fs::read(&model).expect("model");
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).expect("header");
    let name = header
        .as_object()
        .and_then(|o| o.keys().find(|k| *k != "__metadata__").cloned())
        .expect("a tensor");
    let range = tensor_bytes(&bytes, &name);
    bytes[range.start] ^= 0x80;
    std::fs::write(&model, &bytes).expect("write");
    let err = ssac::nn::TensorStore::load(&model)
        .expect_err("corruption detected")
        .to_string();
    assert!(
        err.contains("model.safetensors") && err.contains(&format!("tensor '{name}'")),
        "{err}"
    );
}

#[test]
fn commands_that_are_not_the_runs_own_never_write_into_a_run_directory() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("run");
    let mut args = vec!["train", "--seed", "1", "--out", path(&dir)];
    args.extend_from_slice(SAC_SMALL);
    ok(&args);
    let files = |d: &std::path::Path| -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<_> = std::fs::read_dir(d)
            .expect("read_dir")
            .flatten()
            .filter(|e| e.file_name() != ".lock")
            .map(|e| {
                let bytes = std::fs::read(e.path()).expect("read");
                (e.file_name().to_string_lossy().into_owned(), bytes)
            })
            .collect();
        v.sort();
        v
    };
    let before = files(&dir);
    let run = path(&dir);
    let toml = dir.join("energy.toml");
    for args in [
        vec![
            "--set",
            "env.m2=1.1",
            "balance-map",
            "--controller",
            "lqr",
            "--out",
            run,
        ],
        vec!["balance-map", "--run", run, "--out", run],
        vec!["trajectory", "--controller", "energy", "--out", run],
        vec!["eval", "--controller", "lqr", "--out", run],
        vec!["reproduce", "--algos", "sac", "--seeds", "1", "--out", run],
        vec![
            "tune-energy",
            "--samples",
            "1",
            "--refine",
            "0",
            "--out",
            path(&toml),
        ],
    ] {
        common::fails_with(&args, "training run directory");
    }
    assert!(
        files(&dir) == before,
        "a refused command changed the run directory"
    );
    // The run's own evaluation still works, and a resume finds its own settings.
    ok(&["eval", run]);
}

#[test]
fn reproduce_into_an_out_made_under_another_config_is_refused_naming_the_keys() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("t");
    let base = [
        "reproduce",
        "--env",
        "pendulum",
        "--algos",
        "sac",
        "--seeds",
        "1",
        "--set",
        "sac_pendulum.hidden=[16]",
        "--set",
        "sac_pendulum.learning_starts=50",
    ];
    let run = |extra: &[&str]| {
        let mut args = base.to_vec();
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", path(&out)]);
        common::ssac(&args)
    };
    let first = run(&["--steps", "400"]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let table = std::fs::read(out.join("table.json")).expect("table.json");
    let config = std::fs::read(out.join("config.toml")).expect("config.toml");

    let changed = run(&[
        "--steps",
        "400",
        "--set",
        "sac_pendulum.gamma=0.9",
        "--set",
        "eval.seed=3",
    ]);
    let err = String::from_utf8_lossy(&changed.stderr);
    assert!(!changed.status.success(), "{err}");
    assert!(
        err.contains("another configuration")
            && err.contains("sac_pendulum.gamma = 0.9 now, 0.99 there")
            && err.contains("eval.seed = 3 now"),
        "{err}"
    );
    let steps = run(&["--steps", "600"]);
    let err = String::from_utf8_lossy(&steps.stderr);
    assert!(!steps.status.success(), "{err}");
    assert!(err.contains("steps = 600 now, 400 there"), "{err}");
    // Nothing was overwritten; the same command as before is still welcome.
    assert!(std::fs::read(out.join("config.toml")).expect("config") == config);
    assert!(std::fs::read(out.join("table.json")).expect("table") == table);
    let again = run(&["--steps", "400"]);
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
}

const PPO_SMALL: &[&str] = &[
    "--algo",
    "ppo",
    "--steps",
    "20000",
    "--checkpoint-every",
    "100000",
    "--set",
    "ppo.n_envs=2",
    "--set",
    "ppo.n_steps=64",
    "--set",
    "ppo.n_minibatches=2",
    "--set",
    "ppo.n_epochs=1",
];

/// Keys whose values are wall-clock times (they differ between any two runs).
const WALL_KEYS: &[&str] = &["wall_time_s", "generation_seconds", "pretrain_seconds"];

/// Every output file of a run directory, wall times masked: metrics.csv without its
/// wall-time column, JSON lines naming a wall-time key dropped, anything else byte for byte.
/// The checkpoint is left out (it stores the wall time), so is the lock.
fn outputs(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).expect("read_dir").flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name == ".lock" || name == "checkpoint.safetensors" {
            continue;
        }
        let bytes = std::fs::read(entry.path()).expect("read");
        let bytes = if name == "metrics.csv" {
            metrics_without_wall_time(dir).join("\n").into_bytes()
        } else if name.ends_with(".json") {
            String::from_utf8(bytes)
                .expect("utf-8")
                .lines()
                .filter(|l| !WALL_KEYS.iter().any(|k| l.contains(&format!("\"{k}\""))))
                .collect::<Vec<_>>()
                .join("\n")
                .into_bytes()
        } else {
            bytes
        };
        files.push((name, bytes));
    }
    files.sort();
    files
}

/// Starts a run, sends `signal` once its progress passes `after` steps, checks the exit
/// code and message, resumes it, and checks that every output equals an uninterrupted run's.
fn stopped_and_resumed_equals_uninterrupted(
    extra: &[&str],
    signal: &str,
    code: i32,
    after: u64,
    total: u64,
) {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (whole, stopped) = (tmp.path().join("whole"), tmp.path().join("stopped"));
    let mut args = vec!["train", "--seed", "4", "--out", path(&whole)];
    args.extend_from_slice(extra);
    ok(&args);

    let mut args = vec![
        "train",
        "--seed",
        "4",
        "--progress-json",
        "--out",
        path(&stopped),
    ];
    args.extend_from_slice(extra);
    let mut child = spawn(&args);
    let mut reader = BufReader::new(child.stdout.take().expect("stdout"));
    let mut line = String::new();
    let mut steps = 0;
    while steps < after {
        line.clear();
        assert!(
            reader.read_line(&mut line).expect("read") > 0,
            "the run ended first"
        );
        let v: serde_json::Value = serde_json::from_str(&line).expect("a progress line");
        steps = v["env_steps"].as_u64().expect("env_steps");
    }
    let pid = child.id().to_string();
    let sent = Command::new("kill")
        .args([signal, &pid])
        .status()
        .expect("kill");
    assert!(sent.success());
    drop(reader);
    let out = child.wait_with_output().expect("wait");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{err}");
    assert!(
        err.contains(&format!("ssac train --resume {}", path(&stopped)))
            && !err.contains("panicked"),
        "{err}"
    );
    // Stopped mid-run with a checkpoint: no evaluation yet, fewer steps than the budget.
    assert!(
        !stopped.join("eval.json").exists(),
        "the run was not stopped mid-run"
    );
    let store =
        ssac::nn::TensorStore::load(stopped.join("checkpoint.safetensors")).expect("checkpoint");
    let shape = store.shape("loop.counters").expect("counters").to_vec();
    let counters: Vec<u64> = store.get("loop.counters", &shape).expect("counters");
    assert!(counters[0] >= after && counters[0] < total, "{counters:?}");

    ok(&["train", "--resume", path(&stopped)]);
    let (a, b) = (outputs(&whole), outputs(&stopped));
    assert_eq!(
        a.iter().map(|f| &f.0).collect::<Vec<_>>(),
        b.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{name} differs after the stop and resume");
    }
}

#[test]
fn sigterm_checkpoints_exits_143_and_the_resume_ends_byte_identical() {
    // Stopped inside SSAC's loop (the gate pre-training ends at 20,050 steps); gate.json
    // included in the comparison.
    stopped_and_resumed_equals_uninterrupted(SSAC_SMALL, "-TERM", 143, 24_000, 30_000);
}

#[test]
fn ctrl_c_stops_an_on_policy_run_at_a_rollout_boundary_with_exit_130() {
    stopped_and_resumed_equals_uninterrupted(PPO_SMALL, "-INT", 130, 4_000, 20_000);
}

/// Fault 7: absurd values are refused before any work starts, each naming the key, the value
/// and the bound (none runs, allocates or loops for ever).
#[test]
fn every_size_count_and_initial_state_is_bounded() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("out");
    let o = path(&out);
    let cases: &[(&[&str], &str)] = &[
        (
            &["simulate", "--init=1e308,0,0,0", "--controller", "zero"],
            "within ±1000",
        ),
        (
            &[
                "simulate",
                "--env",
                "cartpole",
                "--init=0,1e4,0,0",
                "--controller",
                "zero",
            ],
            "within ±1000",
        ),
        (
            &["--set", "env.reset_center=[0,0,nan,0]", "lqr"],
            "env.reset_center",
        ),
        (
            &[
                "--set",
                "criterion.lookback=60",
                "eval",
                "--controller",
                "lqr",
                "--out",
                o,
            ],
            "criterion.lookback = 60, expected at most env.episode_steps = 50",
        ),
        (
            &[
                "--set",
                "eval.map_points=48109256253",
                "balance-map",
                "--controller",
                "lqr",
                "--out",
                o,
            ],
            "eval.map_points = 48109256253, expected 2 to 1001",
        ),
        (
            &["--set", "env.dt=1e-300", "lqr"],
            "env.dt = 1e-300, expected 1e-6 to 1 s",
        ),
        (
            &["--set", "env.substeps=20000000", "lqr"],
            "env.substeps = 20000000, expected 1 to",
        ),
        (
            &[
                "--set",
                "env.episode_steps=900000",
                "--set",
                "env.substeps=1000",
                "lqr",
            ],
            "substeps per episode",
        ),
        (
            &[
                "--set",
                "eval.episodes=100000000",
                "eval",
                "--controller",
                "lqr",
                "--out",
                o,
            ],
            "eval.episodes = 100000000, expected 1 to 1000000",
        ),
        (
            &[
                "--set",
                "sac.hidden=[100000,100000]",
                "train",
                "--algo",
                "sac",
                "--out",
                o,
            ],
            "sac.hidden = [100000, 100000], expected 1 to 16 layers of 1 to 4096 units",
        ),
        (
            &[
                "--set",
                "td3.buffer_size=100000000000",
                "train",
                "--algo",
                "td3",
                "--out",
                o,
            ],
            "td3.buffer_size = 100000000000, expected 1 to 100000000",
        ),
        (
            &[
                "--set",
                "ssac.gate.batch_size=10000000",
                "train",
                "--out",
                o,
            ],
            "ssac.gate.batch_size = 10000000, expected 1 to 1000000",
        ),
        (
            &[
                "--set",
                "ppo.n_envs=100000",
                "train",
                "--algo",
                "ppo",
                "--out",
                o,
            ],
            "ppo.n_envs = 100000, expected 1 to 4096",
        ),
        (&["train", "--steps", "1e20", "--out", o], "at most 1e10"),
        (
            &["train", "--checkpoint-every", "0", "--out", o],
            "--checkpoint-every 0",
        ),
        (&["reproduce", "--jobs", "0", "--out", o], "--jobs 0"),
        (
            &[
                "--set",
                "env.dt=1e-9",
                "simulate",
                "--env",
                "cartpole",
                "--init=0,3,0,0",
                "--controller",
                "zero",
            ],
            "dt = 1e-9, expected 1e-6 to 1 s",
        ),
    ];
    for (args, needle) in cases {
        common::fails_with(args, needle);
    }
    assert!(!out.exists(), "a refused command wrote {}", out.display());
}

/// Fault 2 for `reproduce`: a SIGINT to the job runner alone (its runs sit in their own
/// process group, as after a terminal's Ctrl-C reaches only the runner) is forwarded once to
/// every running run; each checkpoints, the runner exits 130 saying how to continue, no run is
/// left behind, and the same command then finishes the table from the checkpoints.
#[test]
fn reproduce_forwards_ctrl_c_to_its_runs_and_continues_from_their_checkpoints() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("table");
    let args = [
        "--set",
        "sac.learning_starts=500",
        "reproduce",
        "--algos",
        "sac",
        "--seeds",
        "2",
        "--jobs",
        "2",
        "--steps",
        "30000",
        "--out",
        path(&out),
    ];
    let mut child = spawn(&args);
    let stderr = child.stderr.take().expect("stderr");
    let mut reader = BufReader::new(stderr);
    let mut seen = String::new();
    while !seen.contains("seed 1 started") {
        let mut line = String::new();
        assert!(reader.read_line(&mut line).expect("read") > 0, "{seen}");
        seen += &line;
    }
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let sent = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(sent.success());
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut reader, &mut rest).expect("read");
    let status = child.wait().expect("wait");
    assert_eq!(status.code(), Some(130), "{seen}{rest}");
    assert!(rest.contains("run the same command again"), "{rest}");
    for seed in ["seed0", "seed1"] {
        let log =
            std::fs::read_to_string(out.join("runs/sac").join(format!("{seed}.log"))).expect("log");
        assert!(log.contains("the checkpoint is written"), "{seed}: {log}");
        assert!(
            out.join("runs/sac")
                .join(seed)
                .join("checkpoint.safetensors")
                .exists()
        );
    }
    let again = common::ssac(&args);
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{err}");
    assert!(
        err.contains("sac seed 0 resumed") && err.contains("sac seed 1 resumed"),
        "{err}"
    );
    assert!(out.join("table.json").exists());
}
