//! `ssac export`: the generated C, compiled with the system C compiler (`cc`), against the Rust
//! forward pass on 1,000 observations, for a tiny run of every algorithm; and the ONNX file
//! decodes into the graph it should hold.

mod common;

use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use prost::Message;
use rand::Rng as _;

use common::{ok, path};
use ssac::algo::run::{RunInfo, checkpoint_path};
use ssac::algo::task::EnvKind;
use ssac::algo::{Actor, ssac as ssac_algo};
use ssac::cli::registry::{self, Algo};
use ssac::config::Config;
use ssac::control::{Lqr, Policy};
use ssac::env::Command as Cmd;
use ssac::env::acrobot::observe;
use ssac::export::Model;
use ssac::export::onnx::ModelProto;
use ssac::nn::TensorStore;

const N_OBS: usize = 1000;

/// Tiny training runs (seconds each): (directory name, train arguments).
fn runs() -> Vec<(&'static str, Vec<&'static str>)> {
    vec![
        (
            "ssac",
            vec![
                "--algo",
                "ssac",
                "--steps",
                "4000",
                "--set",
                "ssac.gate.data_steps=3000",
                "--set",
                "ssac.gate.pretrain_epochs=20",
                "--set",
                "ssac.gate.test_states=100",
                "--set",
                "ssac.gate.update_every=1000",
                "--set",
                "ssac.sac.learning_starts=500",
            ],
        ),
        (
            "sac",
            vec![
                "--algo",
                "sac",
                "--steps",
                "600",
                "--set",
                "sac.learning_starts=500",
            ],
        ),
        (
            "td3",
            vec![
                "--algo",
                "td3",
                "--steps",
                "600",
                "--set",
                "td3.learning_starts=500",
            ],
        ),
        (
            "ppo",
            vec![
                "--algo",
                "ppo",
                "--steps",
                "256",
                "--set",
                "ppo.n_envs=2",
                "--set",
                "ppo.n_steps=64",
                "--set",
                "ppo.n_minibatches=2",
                "--set",
                "ppo.n_epochs=1",
            ],
        ),
        (
            "a2c",
            vec![
                "--algo",
                "a2c",
                "--steps",
                "100",
                "--set",
                "a2c.n_envs=2",
                "--set",
                "a2c.n_steps=5",
            ],
        ),
        (
            "trpo",
            vec![
                "--algo",
                "trpo",
                "--steps",
                "256",
                "--set",
                "trpo.n_envs=1",
                "--set",
                "trpo.n_steps=128",
                "--set",
                "trpo.vf_iters=1",
            ],
        ),
        (
            "ppo_pendulum",
            vec![
                "--algo",
                "ppo",
                "--env",
                "pendulum",
                "--steps",
                "256",
                "--set",
                "ppo_pendulum.n_envs=2",
                "--set",
                "ppo_pendulum.n_steps=64",
                "--set",
                "ppo_pendulum.n_minibatches=2",
                "--set",
                "ppo_pendulum.n_epochs=1",
            ],
        ),
    ]
}

fn train(root: &Path, name: &str, args: &[&str]) -> PathBuf {
    let dir = root.join(name);
    let mut cmd = vec!["train", "--seed", "3", "--out", path(&dir)];
    cmd.extend_from_slice(args);
    ok(&cmd);
    dir
}

/// Observations: half spread over the whole observation space, half near the goal (where the
/// gate hands over), in a shuffled order so that the hysteresis switches both ways.
fn observations(env: EnvKind, n: usize) -> Vec<Vec<f64>> {
    let mut rng = ssac::rng::seeded(12);
    (0..n)
        .map(|k| match env {
            EnvKind::Acrobot => {
                let s = if k % 2 == 0 {
                    [
                        rng.random_range(-10.0..10.0),
                        rng.random_range(-10.0..10.0),
                        rng.random_range(-15.0..15.0),
                        rng.random_range(-15.0..15.0),
                    ]
                } else {
                    [
                        PI / 2.0 + rng.random_range(-0.3..0.3),
                        rng.random_range(-0.3..0.3),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                    ]
                };
                observe(&s).to_vec()
            }
            EnvKind::Pendulum => {
                let th: f64 = rng.random_range(-PI..PI);
                vec![th.cos(), th.sin(), rng.random_range(-8.0..8.0)]
            }
            EnvKind::Chain => unreachable!("export covers the acrobot and the pendulum"),
        })
        .collect()
}

const HARNESS: &str = r#"
#include <stdio.h>
#include <string.h>
#include "policy.h"

/* Reads observations (POLICY_OBS_DIM numbers each) from stdin; prints per observation the
 * action and torque and, for SSAC, G(s), the hysteresis state after this step and the LQR
 * torque. "observe" as argv[1]: reads acrobot states and prints policy_observe's output. */
int main(int argc, char **argv)
{
    double v[POLICY_OBS_DIM];
    policy_real obs[POLICY_OBS_DIM];
    int i;
#ifdef POLICY_HAS_SWITCH
    policy_switch sw;
    policy_switch_reset(&sw);
#endif
    if (argc > 1 && strcmp(argv[1], "observe") == 0) {
#ifdef POLICY_HAS_OBSERVE
        double o[POLICY_OBS_DIM];
        for (;;) {
            for (i = 0; i < POLICY_OBS_DIM; i++) {
                if (scanf("%lf", &v[i]) != 1) {
                    return 0;
                }
            }
            policy_observe(v, o);
            for (i = 0; i < POLICY_OBS_DIM; i++) {
                printf(i ? " %.17g" : "%.17g", o[i]);
            }
            printf("\n");
        }
#endif
        return 0;
    }
    for (;;) {
        for (i = 0; i < POLICY_OBS_DIM; i++) {
            if (scanf("%lf", &v[i]) != 1) {
                return 0;
            }
            obs[i] = (policy_real)v[i];
        }
        printf("%.17g %.17g", (double)policy_action(obs), (double)policy_torque(obs));
#ifdef POLICY_HAS_SWITCH
        {
            int on = policy_switch_step(&sw, obs);
            printf(" %.17g %d %.17g", (double)policy_gate(obs), on, policy_lqr_torque(v));
        }
#endif
        printf("\n");
    }
}
"#;

/// Compiles the exported C in `dir` with the harness (warnings are errors) and returns the
/// executable.
fn compile(dir: &Path) -> PathBuf {
    std::fs::write(dir.join("harness.c"), HARNESS).expect("writes the harness");
    let exe = dir.join("harness");
    let out = Command::new("cc")
        .args([
            "-std=c99",
            "-O2",
            "-Wall",
            "-Wextra",
            "-pedantic",
            "-Werror",
            "-o",
        ])
        .arg(&exe)
        .arg(dir.join("harness.c"))
        .arg(dir.join("policy.c"))
        .arg("-lm")
        .output()
        .expect("the system C compiler `cc` runs");
    assert!(
        out.status.success(),
        "cc failed on {}:\n{}",
        dir.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

/// Runs `exe` (with `args`) on `input`; returns its output rows of numbers.
fn run_harness(exe: &Path, args: &[&str], input: &str) -> Vec<Vec<f64>> {
    use std::io::Write;
    let mut child = Command::new(exe)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("the harness runs");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(input.as_bytes())
        .expect("writes observations");
    let out = child.wait_with_output().expect("harness output");
    assert!(out.status.success());
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            l.split_whitespace()
                .map(|x| x.parse::<f64>().expect("a number"))
                .collect()
        })
        .collect()
}

fn input_text(obs: &[Vec<f64>]) -> String {
    obs.iter()
        .map(|o| {
            o.iter()
                .map(|x| format!("{x:?}"))
                .collect::<Vec<_>>()
                .join(" ")
                + "\n"
        })
        .collect()
}

/// What the Rust code computes, as the evaluation runs it (from the checkpoint).
struct RustSide {
    torque: Vec<f64>,
    gate: Vec<f64>,
    lqr_on: Vec<bool>,
    lqr_torque: Vec<f64>,
}

fn rust_side(dir: &Path, obs32: &[Vec<f64>]) -> RustSide {
    let info = RunInfo::read(dir).expect("run.json");
    let algo = Algo::from_name(&info.algo).expect("algo");
    let env = EnvKind::from_name(&info.env).expect("env");
    let config = Config::load(Some(&dir.join("config.toml")), &[]).expect("config");
    let store = TensorStore::load(checkpoint_path(dir)).expect("checkpoint");
    let flat: Vec<f32> = obs32.iter().flatten().map(|&x| x as f32).collect();
    let mut a = vec![0.0f32; obs32.len()];
    let mut side = RustSide {
        torque: Vec::new(),
        gate: Vec::new(),
        lqr_on: Vec::new(),
        lqr_torque: Vec::new(),
    };
    if algo == Algo::Ssac {
        let task = config.task(EnvKind::Acrobot);
        let mut p = ssac_algo::policy_from_store(&store, &task, &config.ssac).expect("ssac");
        // The trained policy runs the deployed LQR (the default weights the angles twice),
        // not training's; the C export is checked against it below.
        let deployed =
            Lqr::design(&config.env, &config.ssac.deployed_lqr(&config.lqr)).expect("deployed LQR");
        assert_eq!(p.switch.balance.gain, deployed.k);
        if config.ssac.deploy_lqr_angle_weight != 1.0 {
            let training = Lqr::design(&config.env, &config.lqr).expect("LQR");
            assert_ne!(p.switch.balance.gain, training.k);
        }
        p.swingup.actions(&flat, &mut a);
        let limit = p.switch.limit;
        side.torque = a.iter().map(|&x| limit * x as f64).collect();
        let mut g = vec![0.0f32; obs32.len()];
        p.gate.probabilities(&flat, &mut g);
        side.gate = g.iter().map(|&x| x as f64).collect();
        // The switched policy stepped along the sequence, one observation per agent step.
        p.reset(1);
        let mut command = [Cmd::Hold(0.0)];
        for o in obs32 {
            p.act(&[[o[0], o[1], o[2], o[3]]], &mut command);
            side.lqr_on.push(command[0].is_feedback());
            let u = p.switch.balance.torque(&[o[0], o[1], o[2], o[3]]);
            side.lqr_torque.push(u.clamp(-limit, limit));
        }
    } else {
        let mut actor = registry::actor_from_checkpoint(algo, env, &config, &store).expect("actor");
        actor.actions(&flat, &mut a);
        let limit = Model::from_run(dir).expect("model").max_torque;
        side.torque = a.iter().map(|&x| limit * x as f64).collect();
    }
    side
}

/// Rewrites the run's deployed hysteresis (`deploy_hysteresis`, what evaluation and export
/// switch at) to about the 70% / 40% quantiles of G.
fn set_thresholds_at_quantiles(dir: &Path, model: &Model, obs: &[Vec<f64>]) {
    let mut g: Vec<f64> = obs
        .iter()
        .map(|o| model.gate::<f64>(o).expect("gate"))
        .collect();
    g.sort_by(f64::total_cmp);
    // Midway between neighbouring values: no observation's G sits on a threshold, where the
    // C's and Rust's float rounding could fall on different sides.
    let between = |k: usize| 0.5 * (g[k] + g[k + 1]);
    let (on, off) = (between(g.len() * 7 / 10), between(g.len() * 4 / 10));
    assert!(on > off, "the gate is constant on the test observations");
    let path = dir.join("config.toml");
    let text = std::fs::read_to_string(&path).expect("config.toml");
    let mut found = false;
    let text: String = text
        .lines()
        .map(|l| {
            if l.starts_with("deploy_hysteresis =") {
                found = true;
                format!("deploy_hysteresis = [{on:?}, {off:?}]\n")
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    assert!(found, "{}: no deploy_hysteresis line", path.display());
    std::fs::write(&path, text).expect("writes config.toml");
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn exported_c_matches_the_rust_forward_pass_for_every_algorithm() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let mut switched = (0, 0);
    for (name, args) in runs() {
        let dir = train(tmp.path(), name, &args);
        let model = Model::from_run(&dir).expect("model");
        let obs = observations(model.env, N_OBS);
        if model.switch.is_some() {
            // A briefly trained gate rarely reaches 0.9: put the thresholds at quantiles of its
            // G on these observations, so that the hysteresis switches both ways.
            set_thresholds_at_quantiles(&dir, &model, &obs);
        }
        let model = Model::from_run(&dir).expect("model");
        // The f32 harness reads the observation rounded to float, as the Rust policy sees it.
        let obs32: Vec<Vec<f64>> = obs
            .iter()
            .map(|o| o.iter().map(|&x| x as f32 as f64).collect())
            .collect();
        let rust = rust_side(&dir, &obs32);

        // f32: against the Rust forward pass the evaluation uses.
        let c32 = dir.join("c32");
        ok(&[
            "export",
            "--run",
            path(&dir),
            "--format",
            "c",
            "--out",
            path(&c32),
        ]);
        let rows = run_harness(&compile(&c32), &[], &input_text(&obs32));
        assert_eq!(rows.len(), N_OBS);
        let torque: Vec<f64> = rows.iter().map(|r| r[1]).collect();
        let d_torque = max_abs_diff(&torque, &rust.torque);
        eprintln!("{name}: f32 C vs Rust, max |torque diff| = {d_torque:e} N m");
        assert!(d_torque <= 1e-5, "{name}: f32 torque differs by {d_torque}");
        if model.switch.is_some() {
            let gate: Vec<f64> = rows.iter().map(|r| r[2]).collect();
            let d_gate = max_abs_diff(&gate, &rust.gate);
            eprintln!("{name}: f32 C vs Rust, max |G diff| = {d_gate:e}");
            assert!(d_gate <= 1e-5, "{name}: gate differs by {d_gate}");
            let on: Vec<bool> = rows.iter().map(|r| r[3] == 1.0).collect();
            assert_eq!(
                on, rust.lqr_on,
                "{name}: the hysteresis decides differently"
            );
            // Hand-overs in both directions.
            switched.0 += on.windows(2).filter(|w| !w[0] && w[1]).count();
            switched.1 += on.windows(2).filter(|w| w[0] && !w[1]).count();
            eprintln!(
                "{name}: the LQR takes over {} times, hands back {} times",
                switched.0, switched.1
            );
            let lqr: Vec<f64> = rows.iter().map(|r| r[4]).collect();
            assert_eq!(lqr, rust.lqr_torque, "{name}: the LQR torque is not exact");
        }

        // f64: bit for bit the reference evaluator's result.
        let c64 = dir.join("c64");
        ok(&[
            "export",
            "--run",
            path(&dir),
            "--format",
            "c",
            "--precision",
            "f64",
            "--out",
            path(&c64),
        ]);
        let rows = run_harness(&compile(&c64), &[], &input_text(&obs));
        let torque: Vec<f64> = rows.iter().map(|r| r[1]).collect();
        let reference: Vec<f64> = obs.iter().map(|o| model.torque::<f64>(o)).collect();
        assert_eq!(torque, reference, "{name}: f64 C is not exact");
        if model.switch.is_some() {
            let gate: Vec<f64> = rows.iter().map(|r| r[2]).collect();
            let reference: Vec<f64> = obs
                .iter()
                .map(|o| model.gate::<f64>(o).expect("gate"))
                .collect();
            assert_eq!(gate, reference, "{name}: f64 gate is not exact");
        }
        eprintln!(
            "{name}: f64 C vs the f32 Rust forward pass: max |torque diff| = {:e} N m",
            max_abs_diff(&torque, &rust.torque)
        );

        if model.env == EnvKind::Acrobot {
            // The observation wrap, on unwrapped states far outside the wrapped ranges.
            let mut rng = ssac::rng::seeded(5);
            let states: Vec<Vec<f64>> = (0..200)
                .map(|_| (0..4).map(|_| rng.random_range(-40.0..40.0)).collect())
                .collect();
            let rows = run_harness(&compile(&c64), &["observe"], &input_text(&states));
            for (s, r) in states.iter().zip(&rows) {
                assert_eq!(observe(&[s[0], s[1], s[2], s[3]]).to_vec(), *r);
            }
        }
    }
    assert!(
        switched.0 > 0 && switched.1 > 0,
        "the hysteresis must be exercised both ways: {switched:?}"
    );
}

/// SSAC on chain systems (4 and 6 observations): the exported C's swing-up torque, gate,
/// hysteresis and LQR against the switched policy the evaluation runs (from the checkpoint),
/// and its observation wrap against the system's.
#[test]
fn exported_c_matches_the_switched_policy_on_chain_systems() {
    use ssac::algo::ssac::chain_policy_from_store;
    use ssac::env::Input;
    use ssac::env::chain::MAX_STATE;
    use ssac::env::system::System;
    use ssac::eval::chain::ChainPolicy;
    let tmp = tempfile::tempdir().expect("tempdir");
    for env in ["cartpole", "double-cartpole"] {
        let dir = train(
            tmp.path(),
            env,
            &[
                "--algo",
                "ssac",
                "--env",
                env,
                "--steps",
                "4000",
                "--set",
                "ssac_chain.gate.data_steps=20000",
                "--set",
                "ssac_chain.gate.pretrain_epochs=20",
                "--set",
                "ssac_chain.gate.test_states=100",
                "--set",
                "ssac_chain.sac.learning_starts=500",
            ],
        );
        let sys = std::sync::Arc::new(
            System::from_toml_file(&dir.join("system.toml")).expect("system.toml"),
        );
        let dim = sys.state_dim();
        // States: near the top and anywhere (angles unwrapped, several turns).
        let mut rng = ssac::rng::seeded(21);
        let states: Vec<Vec<f64>> = (0..N_OBS)
            .map(|k| {
                let wide = k % 2 == 0;
                (0..dim)
                    .map(|i| match (wide, i < dim / 2) {
                        (true, true) if sys.is_angle(i) => rng.random_range(-12.0..12.0),
                        (true, _) => rng.random_range(-2.0..2.0),
                        (false, true) => rng.random_range(-0.3..0.3),
                        (false, false) => rng.random_range(-1.0..1.0),
                    })
                    .collect()
            })
            .collect();
        let obs: Vec<Vec<f64>> = states
            .iter()
            .map(|s| {
                let mut o = vec![0.0; dim];
                sys.observe(s, &mut o);
                o
            })
            .collect();
        let model = Model::from_run(&dir).expect("model");
        assert_eq!(model.obs_dim(), dim);
        set_thresholds_at_quantiles(&dir, &model, &obs);
        let obs32: Vec<Vec<f64>> = obs
            .iter()
            .map(|o| o.iter().map(|&x| x as f32 as f64).collect())
            .collect();
        // The Rust side, as `ssac eval RUN_DIR` builds it.
        let config = Config::load(Some(&dir.join("config.toml")), &[]).expect("config");
        let store = TensorStore::load(checkpoint_path(&dir)).expect("checkpoint");
        let mut p = chain_policy_from_store(&store, &sys, &config.ssac_chain).expect("policy");
        let flat: Vec<f32> = obs32.iter().flatten().map(|&x| x as f32).collect();
        let mut a = vec![0.0f32; N_OBS];
        p.swingup.actions(&flat, &mut a);
        let torque: Vec<f64> = a.iter().map(|&x| p.limit * x as f64).collect();
        let mut g = vec![0.0f32; N_OBS];
        p.gate.probabilities(&flat, &mut g);
        p.reset(1);
        let mut input = [Input::Hold(0.0)];
        let (mut on, mut lqr) = (Vec::new(), Vec::new());
        for o in &obs32 {
            let mut row = [0.0; MAX_STATE];
            row[..dim].copy_from_slice(o);
            p.act(&[row], &mut input);
            on.push(matches!(input[0], Input::Feedback(_)));
            lqr.push(p.gain.input(o).clamp(-p.limit, p.limit));
        }

        let c32 = dir.join("c32");
        ok(&["export", "--run", path(&dir), "--out", path(&c32)]);
        let exe = compile(&c32);
        let rows = run_harness(&exe, &[], &input_text(&obs32));
        assert_eq!(rows.len(), N_OBS);
        let c_torque: Vec<f64> = rows.iter().map(|r| r[1]).collect();
        let d = max_abs_diff(&c_torque, &torque);
        eprintln!("{env}: f32 C vs Rust, max |input diff| = {d:e}");
        assert!(d <= 1e-5, "{env}: input differs by {d}");
        let c_gate: Vec<f64> = rows.iter().map(|r| r[2]).collect();
        let g64: Vec<f64> = g.iter().map(|&x| x as f64).collect();
        assert!(max_abs_diff(&c_gate, &g64) <= 1e-5, "{env}: gate");
        let c_on: Vec<bool> = rows.iter().map(|r| r[3] == 1.0).collect();
        assert_eq!(c_on, on, "{env}: the hysteresis decides differently");
        assert!(
            on.windows(2).any(|w| !w[0] && w[1]) && on.windows(2).any(|w| w[0] && !w[1]),
            "{env}: the hysteresis switches both ways"
        );
        let c_lqr: Vec<f64> = rows.iter().map(|r| r[4]).collect();
        assert_eq!(c_lqr, lqr, "{env}: the LQR is not exact");
        // The observation wrap, exactly the system's.
        let rows = run_harness(&exe, &["observe"], &input_text(&states));
        assert_eq!(rows, obs, "{env}: policy_observe");
        // ONNX: the same graph over `dim` inputs.
        let onnx = dir.join("onnx");
        ok(&[
            "export",
            "--run",
            path(&dir),
            "--format",
            "onnx",
            "--out",
            path(&onnx),
        ]);
        let bytes = std::fs::read(onnx.join("policy.onnx")).expect("policy.onnx");
        let m = ModelProto::decode(bytes.as_slice()).expect("ONNX");
        let graph = m.graph.expect("graph");
        let outputs: Vec<&str> = graph.output.iter().map(|o| o.name.as_str()).collect();
        assert_eq!(outputs, ["action", "torque", "gate"]);
        let env_meta = m
            .metadata_props
            .iter()
            .find(|p| p.key == "env")
            .map(|p| p.value.clone());
        assert_eq!(env_meta.as_deref(), Some(env));
    }
}

#[test]
fn onnx_file_decodes_into_the_policy_graph() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (name, args) = runs().swap_remove(3); // ppo: normalisation, clip head
    let dir = train(tmp.path(), name, &args);
    let out = tmp.path().join("onnx");
    ok(&[
        "export",
        "--run",
        path(&dir),
        "--format",
        "onnx",
        "--out",
        path(&out),
    ]);
    let bytes = std::fs::read(out.join("policy.onnx")).expect("policy.onnx");
    let m = ModelProto::decode(bytes.as_slice()).expect("a valid ONNX protobuf");
    assert_eq!(m.ir_version, 7);
    assert_eq!(m.opset_import[0].version, 13);
    let g = m.graph.expect("a graph");
    assert_eq!(g.input[0].name, "obs");
    let outputs: Vec<&str> = g.output.iter().map(|o| o.name.as_str()).collect();
    assert_eq!(outputs, ["action", "torque"]);
    let ops: Vec<&str> = g.node.iter().map(|n| n.op_type.as_str()).collect();
    // Normalisation, three Gemm layers with tanh between them, the clip head and the scale.
    assert_eq!(
        ops,
        [
            "Sub", "Div", "Clip", "Gemm", "Tanh", "Gemm", "Tanh", "Gemm", "Clip", "Mul"
        ]
    );
    // The weights are the run's, unchanged.
    let store = TensorStore::load(dir.join("model.safetensors")).expect("model");
    let w0: Vec<f32> = store
        .get("policy.0.weight", &[64, 4])
        .expect("policy.0.weight");
    let init = g
        .initializer
        .iter()
        .find(|t| t.name == "policy.0.weight")
        .expect("the first weight");
    assert_eq!(init.dims, [64, 4]);
    assert_eq!(init.float_data, w0);
    // Every node input is a graph input, an initializer or an earlier node's output.
    let mut known: Vec<String> = g.initializer.iter().map(|t| t.name.clone()).collect();
    known.push("obs".into());
    for n in &g.node {
        for i in &n.input {
            assert!(known.contains(i), "{}: input {i} is undefined", n.name);
        }
        known.extend(n.output.iter().cloned());
    }
    assert!(known.contains(&"torque".to_string()));
}

#[test]
fn export_refuses_what_it_cannot_do() {
    let tmp = tempfile::tempdir().expect("tempdir");
    common::fails_with(
        &[
            "export",
            "--run",
            path(tmp.path()),
            "--out",
            path(&tmp.path().join("x")),
        ],
        "not a run directory",
    );
}

/// A run whose system low-passes its held input cannot be exported: the exported controller
/// holds its output and has no filter state, so it would not be the trained controller. Nor can
/// a run whose swing-up holds its input within `hold_limit` below `u_max`: the exported
/// controller has one `max_torque` for the policy's scale and the LQR's clip.
#[test]
fn export_refuses_a_run_with_a_held_input_filter_or_range() {
    for (set, expected) in [
        ("env.hold_lowpass=0.05", "hold_lowpass = 0.05"),
        ("env.hold_limit=4", "hold_limit = 4 of u_max"),
    ] {
        let tmp = tempfile::tempdir().expect("tempdir");
        let run = tmp.path().join("run");
        let mut args = vec!["train", "--seed", "1", "--out", path(&run)];
        args.extend_from_slice(common::SSAC_CHAIN_SMALL);
        args.extend_from_slice(&["--set", set]);
        ok(&args);
        let out = tmp.path().join("x");
        common::fails_with(
            &["export", "--run", path(&run), "--out", path(&out)],
            expected,
        );
    }
}
