//! Property tests over everything a user (or a damaged disk) hands the program: `--set`
//! overrides and TOML config files, command lines, torque files, `run.json` and checkpoint
//! bytes. Each property: no panic, no abort, no hang, and every error names the problem (the
//! key, the flag or the file).
//!
//! `SSAC_FUZZ_CASES` sets the cases per property (default 2,000: 12,000 in all, a few
//! seconds); e.g. `SSAC_FUZZ_CASES=100000 cargo test --release --test fuzz` for a long run.

use std::path::Path;

use clap::Parser;
use proptest::prelude::*;
use proptest::test_runner::{Config as RunnerConfig, TestRunner};

use ssac::config::Config;
use ssac::nn::TensorStore;

fn cases() -> u32 {
    std::env::var("SSAC_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2000)
}

fn runner() -> TestRunner {
    TestRunner::new(RunnerConfig {
        cases: cases(),
        failure_persistence: None,
        ..RunnerConfig::default()
    })
}

/// Every `section.key` of the configuration, from the defaults.
fn config_keys() -> Vec<String> {
    fn walk(prefix: &str, v: &toml::Value, out: &mut Vec<String>) {
        if let toml::Value::Table(t) = v {
            for (k, v) in t {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                walk(&key, v, out);
            }
        } else {
            out.push(prefix.to_string());
        }
    }
    let mut keys = Vec::new();
    walk(
        "",
        &toml::Value::try_from(Config::default()).expect("defaults serialise"),
        &mut keys,
    );
    keys
}

/// Values a user might type, hostile ones included.
fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("0".to_string()),
        Just("-1".to_string()),
        Just("1e308".to_string()),
        Just("-1e308".to_string()),
        Just("1e-300".to_string()),
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("18446744073709551615".to_string()),
        Just("48109256253".to_string()),
        Just("9223372036854775807".to_string()),
        Just("true".to_string()),
        Just("\"\"".to_string()),
        Just("[]".to_string()),
        Just("[1e308, 0, 0, 0]".to_string()),
        Just("[nan, 0, 0, 0]".to_string()),
        Just("[0, 0]".to_string()),
        Just("{ a = 1 }".to_string()),
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:e}")),
        (0u64..100_000).prop_map(|v| v.to_string()),
        (0.0f64..2.0).prop_map(|v| v.to_string()),
        "[a-z_]{0,12}",
        "\\PC{0,16}",
        prop::collection::vec(-1e3f64..1e3, 0..6).prop_map(|v| format!("{v:?}")),
    ]
}

/// A `--set` assignment: a real key (or a mangled one) and a value.
fn assignment(keys: Vec<String>) -> impl Strategy<Value = String> {
    let key = prop_oneof![
        8 => prop::sample::select(keys),
        1 => "[a-z_.]{0,20}",
        1 => "\\PC{0,20}",
    ];
    (key, value(), prop::bool::weighted(0.95)).prop_map(|(k, v, eq)| {
        if eq {
            format!("{k}={v}")
        } else {
            format!("{k}{v}")
        }
    })
}

/// Checks that a configuration error names what it is about.
fn names_the_problem(err: &str, sets: &[String]) -> bool {
    sets.iter().any(|s| {
        let key = s.split_once('=').map_or(s.as_str(), |(k, _)| k).trim();
        err.contains(s.as_str()) || key.split('.').any(|p| !p.is_empty() && err.contains(p))
    }) || err.contains("--set")
}

#[test]
fn set_overrides_never_panic_and_errors_name_the_key() {
    let keys = config_keys();
    runner()
        .run(&prop::collection::vec(assignment(keys), 1..4), |sets| {
            match Config::load(None, &sets) {
                Ok(c) => {
                    // Accepted: valid, and its resolved TOML reads back the same.
                    prop_assert!(c.validate().is_ok());
                    let text = c.to_toml().expect("serialises");
                    let back: Config = toml::from_str(&text).expect("reads back");
                    prop_assert_eq!(back, c);
                }
                Err(e) => {
                    let msg = format!("{e:#}");
                    prop_assert!(names_the_problem(&msg, &sets), "{sets:?}: {msg}");
                }
            }
            Ok(())
        })
        .expect("no failing case");
}

#[test]
fn config_files_never_panic_and_errors_name_the_file() {
    let keys = config_keys();
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("c.toml");
    // A TOML file of real sections and keys with hostile values, or arbitrary text.
    let line = (prop::sample::select(keys), value()).prop_map(|(k, v)| {
        let (section, key) = k.rsplit_once('.').unwrap_or(("env", k.as_str()));
        format!("[{section}]\n{key} = {v}\n")
    });
    let file = prop_oneof![
        4 => prop::collection::vec(line, 0..5).prop_map(|v| v.concat()),
        1 => "\\PC{0,200}",
        1 => prop::collection::vec(any::<u8>(), 0..200)
            .prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
    ];
    runner()
        .run(&file, |text| {
            std::fs::write(&path, &text).expect("write");
            if let Err(e) = Config::load(Some(&path), &[]) {
                let msg = format!("{e:#}");
                prop_assert!(msg.contains(&path.display().to_string()), "{text:?}: {msg}");
            }
            Ok(())
        })
        .expect("no failing case");
}

#[test]
fn command_lines_never_panic() {
    let words = prop::sample::select(vec![
        "lqr",
        "simulate",
        "balance-map",
        "trajectory",
        "tune-energy",
        "train",
        "reproduce",
        "eval",
        "animate",
        "--json",
        "--init",
        "--init=0,0,0,0",
        "--init=1e308,0,0,0",
        "--controller",
        "lqr",
        "energy",
        "zero",
        "switched",
        "--run",
        "--out",
        "/nonexistent",
        "--steps",
        "1e20",
        "-5",
        "0",
        "nan",
        "--algo",
        "ssac",
        "sac",
        "ppo",
        "dqn",
        "--env",
        "pendulum",
        "--seed",
        "--resume",
        "--checkpoint-every",
        "--set",
        "env.dt=0",
        "--config",
        "--preset",
        "authors",
        "--jobs",
        "--shard",
        "1/0",
        "--collect",
        "--quick",
        "--help",
        "--version",
        "--torques",
        "",
        "-",
        "--",
        "=",
        "\u{0}",
        "é",
    ]);
    runner()
        .run(&prop::collection::vec(words, 0..8), |args| {
            let argv = std::iter::once("ssac").chain(args.iter().copied());
            match ssac::cli::Cli::try_parse_from(argv) {
                Ok(_) => {}
                Err(e) => {
                    // clap's message says what is wrong (or is the help/version text).
                    prop_assert!(!e.to_string().trim().is_empty());
                }
            }
            Ok(())
        })
        .expect("no failing case");
}

#[test]
fn torque_files_never_panic_and_errors_name_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("torques.json");
    let number = prop_oneof![
        any::<f64>().prop_map(|v| format!("{v:e}")),
        Just("1e999".to_string()),
        Just("NaN".to_string()),
        Just("null".to_string()),
        Just("\"1\"".to_string()),
        (-30.0f64..30.0).prop_map(|v| v.to_string()),
    ];
    let file = prop_oneof![
        4 => prop::collection::vec(number, 0..20).prop_map(|v| format!("[{}]", v.join(","))),
        1 => "\\PC{0,60}",
        1 => Just("{\"torques\": [1, 2]}".to_string()),
    ];
    runner()
        .run(&file, |text| {
            std::fs::write(&path, &text).expect("write");
            match ssac::cli::read_torques(&path) {
                Ok(t) => prop_assert!(!t.is_empty() && t.iter().all(|x| x.is_finite())),
                Err(e) => {
                    let msg = format!("{e:#}");
                    prop_assert!(msg.contains(&path.display().to_string()), "{text:?}: {msg}");
                }
            }
            Ok(())
        })
        .expect("no failing case");
}

#[test]
fn run_json_files_never_panic_and_errors_name_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("run.json");
    let field = prop_oneof![
        Just("0"),
        Just("1"),
        Just("-1"),
        Just("1e20"),
        Just("18446744073709551615"),
        Just("null"),
        Just("\"ssac\""),
        Just("\"dqn\""),
        Just("true"),
        Just("[]"),
    ];
    let file = (
        prop::collection::vec(field, 7),
        prop::collection::vec(prop::bool::ANY, 7),
    )
        .prop_map(|(v, keep)| {
            let keys = [
                "algo",
                "env",
                "seed",
                "total_steps",
                "checkpoint_every",
                "jsonl",
                "version",
            ];
            let fields: Vec<String> = keys
                .iter()
                .zip(&v)
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|((k, v), _)| format!("\"{k}\": {v}"))
                .collect();
            format!("{{{}}}", fields.join(", "))
        });
    runner()
        .run(&file, |text| {
            std::fs::write(&path, &text).expect("write");
            match ssac::algo::run::RunInfo::read(dir.path()) {
                Ok(info) => {
                    prop_assert!(info.checkpoint_every >= 1 && info.total_steps >= 1);
                }
                Err(e) => {
                    let msg = format!("{e:#}");
                    prop_assert!(msg.contains("run.json"), "{text}: {msg}");
                }
            }
            Ok(())
        })
        .expect("no failing case");
}

/// A store like a checkpoint: tensors of each dtype, and metadata.
fn sample_store() -> TensorStore {
    let mut s = TensorStore::new();
    let w: Vec<f32> = (0..64).map(|i| i as f32 * 0.25 - 3.0).collect();
    s.insert("net.0.weight", &[8, 8], &w);
    s.insert("net.0.bias", &[8], &w[..8]);
    let m: Vec<f64> = (0..30).map(|i| i as f64 / 7.0).collect();
    s.insert("metrics", &[10, 3], &m);
    s.insert::<u64>("loop.counters", &[2], &[1234, 56]);
    s.set_metadata("metrics.columns", "a,b,c");
    s.set_metadata("net.sizes", "8,8");
    s
}

fn check_checkpoint_bytes(
    path: &Path,
    bytes: &[u8],
    data_start: usize,
    touched: &[usize],
) -> Result<(), TestCaseError> {
    std::fs::write(path, bytes).expect("write");
    match TensorStore::load(path) {
        Ok(_) => {
            // A change inside the tensor data is always caught by the CRC-32.
            prop_assert!(
                touched.iter().all(|&i| i < data_start),
                "a change in the tensor data at {touched:?} went undetected"
            );
        }
        Err(e) => {
            let msg = e.to_string();
            prop_assert!(msg.contains(&path.display().to_string()), "{msg}");
        }
    }
    Ok(())
}

#[test]
fn damaged_checkpoint_bytes_never_panic_and_data_damage_is_always_caught() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("checkpoint.safetensors");
    sample_store().save(&path).expect("save");
    let pristine = std::fs::read(&path).expect("read");
    let header = u64::from_le_bytes(pristine[..8].try_into().expect("8 bytes")) as usize;
    let data_start = 8 + header;
    let n = pristine.len();
    // 1 to 3 bit flips anywhere, or a truncation, or an overwrite with random bytes.
    let damage = prop_oneof![
        3 => prop::collection::vec((0..n, 0u8..8), 1..4).prop_map(|flips| (flips, None, vec![])),
        1 => (0..n).prop_map(|cut| (vec![], Some(cut), vec![])),
        1 => (0..n, prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(at, b)| (vec![(at, 0u8)], None, b)),
    ];
    runner()
        .run(&damage, |(flips, cut, overwrite)| {
            let mut bytes = pristine.clone();
            let mut touched = Vec::new();
            if overwrite.is_empty() {
                for &(at, bit) in &flips {
                    bytes[at] ^= 1 << bit;
                    touched.push(at);
                }
            } else {
                let at = flips[0].0;
                for (i, b) in overwrite.iter().enumerate() {
                    if let Some(x) = bytes.get_mut(at + i) {
                        if *x != *b {
                            touched.push(at + i);
                        }
                        *x = *b;
                    }
                }
            }
            // Two flips of the same bit cancel out.
            touched.retain(|&i| bytes[i] != pristine[i]);
            if let Some(cut) = cut {
                bytes.truncate(cut);
                if cut < n {
                    touched.push(cut.max(data_start));
                }
            }
            check_checkpoint_bytes(&path, &bytes, data_start, &touched)
        })
        .expect("no failing case");
}
