//! Fault 8: run directories with crafted files (checksums valid, contents that do not fit the
//! run) are refused on load, naming the tensor or key and what was expected, by every command
//! that reads them (`train --resume`, `eval`, `simulate --run`, `export`); nothing panics or
//! allocates what a crafted number says.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{ok, path};
use ssac::nn::TensorStore;

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for e in std::fs::read_dir(from).expect("read_dir") {
        let e = e.expect("entry");
        if e.file_type().expect("type").is_file() {
            std::fs::copy(e.path(), to.join(e.file_name())).expect("copy");
        }
    }
}

fn trained(tmp: &Path, name: &str, args: &[&str]) -> PathBuf {
    let dir = tmp.join(name);
    let mut all = args.to_vec();
    all.extend(["--out", path(&dir)]);
    ok(&all);
    dir
}

/// The commands that read a run directory.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Cmd {
    Resume,
    Eval,
    Simulate,
    Export,
}
use Cmd::*;

const ALL: [Cmd; 4] = [Resume, Eval, Simulate, Export];

/// What is changed, how, which commands must refuse it, and what their error must say.
struct Mutation {
    what: &'static str,
    mutate: fn(&mut TensorStore),
    refused_by: &'static [Cmd],
    needle: &'static str,
}

fn args(cmd: Cmd, dir: &Path) -> Vec<String> {
    let d = path(dir).to_string();
    let v: Vec<&str> = match cmd {
        Resume => vec!["train", "--resume", &d],
        Eval => vec!["eval", &d],
        Simulate => vec!["simulate", "--run", &d, "--init=0,0,0,0", "--steps", "2"],
        Export => {
            return vec![
                "export".into(),
                "--run".into(),
                d.clone(),
                "--out".into(),
                format!("{d}/export"),
            ];
        }
    };
    v.into_iter().map(String::from).collect()
}

/// Applies every mutation to a fresh copy of `base` per command (a resume rewrites the model,
/// so commands never share a copy) and checks the outcome.
fn check(base: &Path, tmp: &Path, file: &str, mutations: &[Mutation]) -> usize {
    let mut cases = 0;
    for (i, m) in mutations.iter().enumerate() {
        for cmd in ALL {
            let dir = tmp.join(format!(
                "{}-{file}-{i}-{cmd:?}",
                base.file_name().expect("name").to_string_lossy()
            ));
            copy_dir(base, &dir);
            let f = dir.join(file);
            let mut store = TensorStore::load(&f).expect("load");
            (m.mutate)(&mut store);
            store.save(&f).expect("save");
            let a = args(cmd, &dir);
            let out = Command::new(env!("CARGO_BIN_EXE_ssac"))
                .args(&a)
                .output()
                .expect("ssac runs");
            let err = String::from_utf8_lossy(&out.stderr);
            let what = m.what;
            assert!(
                !err.contains("panicked"),
                "{what}: ssac {a:?} panicked: {err}"
            );
            assert_eq!(
                out.status.code().map(|c| c <= 1),
                Some(true),
                "{what}: {a:?}: {err}"
            );
            if m.refused_by.contains(&cmd) {
                assert!(!out.status.success(), "{what}: ssac {a:?} accepted it");
                assert!(
                    err.contains(m.needle),
                    "{what}: ssac {a:?}: `{}` not in {err}",
                    m.needle
                );
            }
            cases += 1;
        }
    }
    cases
}

#[test]
fn crafted_checkpoints_and_models_are_refused_naming_the_problem() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let sac = trained(
        tmp.path(),
        "sac",
        &[
            "--set",
            "sac.learning_starts=500",
            "train",
            "--algo",
            "sac",
            "--steps",
            "2000",
            "--checkpoint-every",
            "1000",
        ],
    );
    let ppo = trained(
        tmp.path(),
        "ppo",
        &[
            "--set",
            "ppo.n_steps=64",
            "train",
            "--algo",
            "ppo",
            "--steps",
            "1024",
            "--checkpoint-every",
            "512",
        ],
    );
    let sac_checkpoint = [
        Mutation {
            what: "loop.counters of shape [0]",
            mutate: |s| s.insert::<u64>("loop.counters", &[0], &[]),
            refused_by: &[Resume, Eval],
            needle: "loop.counters",
        },
        Mutation {
            what: "metrics.columns of another algorithm",
            mutate: |s| s.set_metadata("metrics.columns", "a,b"),
            refused_by: &[Resume, Eval],
            needle: "metrics.columns",
        },
        Mutation {
            what: "metrics.columns renamed, same count",
            mutate: |s| {
                let c = s
                    .metadata("metrics.columns")
                    .expect("columns")
                    .replace("q_loss", "x");
                s.set_metadata("metrics.columns", &c);
            },
            refused_by: &[Resume],
            needle: "expected this run's",
        },
        Mutation {
            what: "metrics of the wrong shape",
            mutate: |s| s.insert::<f64>("metrics", &[2, 3], &[0.0; 6]),
            refused_by: &[Resume, Eval],
            needle: "metrics",
        },
        Mutation {
            what: "replay ring past the buffer",
            mutate: |s| s.insert::<u64>("replay.ring", &[3], &[u64::MAX, u64::MAX, 7]),
            refused_by: &[Resume],
            needle: "replay.ring",
        },
        Mutation {
            what: "replay tensor too short",
            mutate: |s| s.insert::<f32>("replay.rewards", &[3], &[0.0; 3]),
            refused_by: &[Resume],
            needle: "replay.rewards",
        },
        Mutation {
            what: "RNG state not an RNG",
            mutate: |s| s.set_metadata("loop.rng", "{}"),
            refused_by: &[Resume],
            needle: "loop.rng",
        },
        Mutation {
            what: "policy of another shape",
            mutate: |s| s.insert::<f32>("sac.policy.0.weight", &[64, 7], &[0.0; 448]),
            refused_by: &[Resume, Eval],
            needle: "sac.policy.0.weight",
        },
    ];
    let ppo_checkpoint = [
        Mutation {
            what: "envs.state of shape [n, 0]",
            mutate: |s| s.insert::<f64>("envs.state", &[16, 0], &[]),
            refused_by: &[Resume],
            needle: "envs.state has shape [16, 0]",
        },
        Mutation {
            what: "envs.state of shape [0, 5]",
            mutate: |s| s.insert::<f64>("envs.state", &[0, 5], &[]),
            refused_by: &[Resume],
            needle: "envs.state",
        },
        Mutation {
            what: "episode lengths beyond any episode",
            mutate: |s| s.insert::<u64>("envs.episode_length", &[16], &[u64::MAX; 16]),
            refused_by: &[Resume],
            needle: "envs.episode_length",
        },
        Mutation {
            what: "episode observations too short",
            mutate: |s| s.insert::<f32>("envs.episode_obs", &[3], &[0.0; 3]),
            refused_by: &[Resume],
            needle: "envs.episode_obs",
        },
        Mutation {
            what: "a consistent network of another size",
            mutate: |s| {
                s.insert::<f32>("ppo.policy.0.weight", &[64, 7], &[0.0; 448]);
                s.set_metadata("ppo.policy.sizes", "7,64,64,1");
            },
            refused_by: &[Resume, Eval, Simulate],
            needle: "ppo.policy",
        },
        Mutation {
            what: "sizes that do not match the tensors",
            mutate: |s| s.set_metadata("ppo.policy.sizes", "4,1000000000,1"),
            refused_by: &[Eval, Simulate],
            needle: "ppo.policy.sizes",
        },
        Mutation {
            what: "normaliser of another size",
            mutate: |s| s.insert::<f64>("normalizer.obs.mean", &[2], &[0.0; 2]),
            refused_by: &[Resume, Eval, Simulate],
            needle: "normalizer.obs.mean",
        },
    ];
    let sac_model = [
        Mutation {
            what: "a consistent policy of another input size",
            mutate: |s| {
                s.insert::<f32>("policy.0.weight", &[64, 7], &[0.0; 448]);
                s.set_metadata("policy.sizes", "7,64,64,2");
            },
            refused_by: &[Export],
            needle: "7 inputs",
        },
        Mutation {
            what: "a policy with three outputs",
            mutate: |s| {
                s.insert::<f32>("policy.4.weight", &[3, 64], &[0.0; 192]);
                s.insert::<f32>("policy.4.bias", &[3], &[0.0; 3]);
                s.set_metadata("policy.sizes", "4,64,64,3");
            },
            refused_by: &[Export],
            needle: "3 outputs",
        },
        Mutation {
            what: "another algorithm",
            mutate: |s| s.set_metadata("algo", "td3"),
            refused_by: &[Export],
            needle: "algo `td3`",
        },
    ];
    let mut cases = check(&sac, tmp.path(), "checkpoint.safetensors", &sac_checkpoint);
    cases += check(&ppo, tmp.path(), "checkpoint.safetensors", &ppo_checkpoint);
    cases += check(&sac, tmp.path(), "model.safetensors", &sac_model);
    assert_eq!(cases, 4 * (8 + 7 + 3));
}

/// Hand-edited `run.json` fields a resume relies on are refused with the field named.
#[test]
fn an_edited_run_json_is_refused_naming_the_field() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let sac = trained(
        tmp.path(),
        "sac",
        &[
            "--set",
            "sac.learning_starts=500",
            "train",
            "--algo",
            "sac",
            "--steps",
            "1000",
        ],
    );
    let edits: [(&str, serde_json::Value, &str); 5] = [
        ("checkpoint_every", 0.into(), "checkpoint_every = 0"),
        ("total_steps", 0.into(), "total_steps = 0"),
        (
            "total_steps",
            100_000_000_000_000u64.into(),
            "total_steps = 100000000000000",
        ),
        ("algo", "nosuch".into(), "nosuch"),
        ("env", "mars".into(), "mars"),
    ];
    let original = common::read_json(&sac.join("run.json"));
    for (i, (key, value, needle)) in edits.iter().enumerate() {
        let mut edited = original.clone();
        assert!(edited.get(key).is_some(), "{key} not in {original}");
        edited[key] = value.clone();
        let dir = tmp.path().join(format!("edit-{i}"));
        copy_dir(&sac, &dir);
        std::fs::write(dir.join("run.json"), edited.to_string()).expect("write");
        let to = format!("{key} = {value}");
        for cmd in ALL {
            let a = args(cmd, &dir);
            let out = Command::new(env!("CARGO_BIN_EXE_ssac"))
                .args(&a)
                .output()
                .expect("ssac runs");
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(!err.contains("panicked"), "ssac {a:?} panicked: {err}");
            if cmd == Resume || i >= 3 {
                assert!(!out.status.success(), "{to}: ssac {a:?} accepted it");
                assert!(
                    err.contains(needle),
                    "{to}: ssac {a:?}: `{needle}` not in {err}"
                );
            }
        }
    }
}
