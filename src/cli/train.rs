//! `ssac train`, `ssac train --resume`, and `ssac eval RUN_DIR`.
//! CLI layer (the top): may import every other module.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;

use crate::algo::run;
use crate::algo::run::{
    DirLock, MAX_TRAIN_STEPS, Metrics, RunInfo, RunOptions, WALL_TIME, checkpoint_path,
};
use crate::algo::task::EnvKind;
use crate::cli::registry;
use crate::cli::registry::Algo;
use crate::cli::systems;
use crate::config::Config;
use crate::env::System;
use crate::eval::protocol::{self, AcrobotEval, RunFacts};
use crate::io::{stderr_line, stdout_line, write_json};
use crate::nn::TensorStore;
use std::sync::Arc;

use super::{GlobalArgs, chain_run};

#[derive(Args, Debug, Clone)]
pub struct TrainArgs {
    /// Algorithm (its preset is the config section of the same name, `-` as `_`).
    #[arg(long, value_enum, default_value = "ssac")]
    pub algo: Algo,
    /// Environment: `acrobot` (the paper's), `pendulum` (Pendulum-v1), or a chain system — a
    /// built-in name (`ssac systems` lists them) or a system FILE.toml.
    #[arg(long, default_value = "acrobot")]
    pub env: String,
    /// Seed of every random draw of the run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Environment steps (default: the preset's total_steps; 2e6 notation works).
    #[arg(long)]
    pub steps: Option<f64>,
    /// Run directory (created; must not hold another run).
    #[arg(long, required_unless_present = "resume")]
    pub out: Option<PathBuf>,
    /// Continue the run in this directory from its last checkpoint.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "algo", "env", "seed", "steps"])]
    pub resume: Option<PathBuf>,
    /// Environment steps between checkpoints.
    #[arg(long, default_value_t = 100_000)]
    pub checkpoint_every: usize,
    /// Also write metrics.jsonl (JSON lines, for sweep tools).
    #[arg(long)]
    pub jsonl: bool,
    /// Report progress as JSON lines on stdout instead of a progress bar.
    #[arg(long)]
    pub progress_json: bool,
    /// Also write a TensorBoard event file of the per-episode metrics into the run directory
    /// (`tensorboard --logdir runs/`).
    #[arg(long, conflicts_with = "resume")]
    pub tensorboard: bool,
}

pub fn parse_steps(steps: f64) -> Result<usize> {
    if !(steps.is_finite() && steps >= 1.0 && steps.fract() == 0.0) {
        bail!("--steps {steps}: expected a whole number of environment steps >= 1 (2e6 works)");
    }
    if steps > MAX_TRAIN_STEPS {
        bail!("--steps {steps}: at most {MAX_TRAIN_STEPS:e} environment steps");
    }
    Ok(steps as usize)
}

/// `ssac train`. On a chain system `--set env.FIELD=VALUE` sets a field of the system's
/// description (`sets`); the configuration `config` has the other keys.
pub fn train(
    config: Config,
    global_overrides: bool,
    sets: &[String],
    args: &TrainArgs,
) -> Result<()> {
    // The lock is held until the run is evaluated: one writer per run directory.
    let (dir, info, config, resume, _lock, system) = match &args.resume {
        Some(dir) => {
            if global_overrides {
                bail!("--resume continues with the run's own config.toml: drop --config/--set");
            }
            RunInfo::read(dir)?;
            let lock = DirLock::acquire(dir)?;
            let info = RunInfo::read(dir)?;
            let config = Config::load_run(dir)?;
            if !checkpoint_path(dir).exists() {
                bail!(
                    "{} has no checkpoint yet: start the run again instead",
                    dir.display()
                );
            }
            let system = chain_run::run_system(dir, &info)?;
            (dir.clone(), info, config, true, lock, system)
        }
        None => {
            let dir = args.out.clone().context("--out DIR is required")?;
            let system = chain_run::train_system(&args.env, sets)?;
            let (info, lock) = new_run(&config, args, &dir, system.as_deref())?;
            (dir, info, config, false, lock, system)
        }
    };
    let opts = RunOptions {
        out: dir.clone(),
        seed: info.seed,
        total_steps: info.total_steps,
        checkpoint_every: info.checkpoint_every,
        jsonl: info.jsonl,
        progress_json: args.progress_json,
        progress_bar: !args.progress_json && std::io::stderr().is_terminal(),
        tensorboard: info.tensorboard,
    };
    let (algo, env) = parse_info(&info)?;
    run::catch_stop_signals()?;
    let metrics = match &system {
        Some(sys) => registry::train_chain(algo, sys.clone(), &config, &opts, resume)?,
        None => registry::train(algo, env, &config, &opts, resume)?,
    };
    // A signal during the last episode: the training is complete and checkpointed; the
    // evaluation is left to the resume.
    run::interrupted(&opts, info.total_steps)?;
    evaluate(&dir, &config, &info, &metrics)
}

/// Creates the run directory with its `config.toml` and `run.json`, and locks it.
pub fn new_run(
    config: &Config,
    args: &TrainArgs,
    dir: &Path,
    system: Option<&System>,
) -> Result<(RunInfo, DirLock)> {
    let kind = match system {
        Some(_) => EnvKind::Chain,
        None => EnvKind::from_name(&args.env).with_context(|| format!("--env {}", args.env))?,
    };
    let default_steps = args.algo.default_steps(kind, config)?;
    let total = args.steps.map(parse_steps).transpose()?;
    if args.checkpoint_every == 0 {
        bail!("--checkpoint-every 0: expected at least 1 environment step between checkpoints");
    }
    let info = RunInfo {
        algo: args.algo.name().into(),
        env: system.map_or(kind.name(), System::name).into(),
        seed: args.seed,
        total_steps: total.unwrap_or(default_steps),
        checkpoint_every: args.checkpoint_every,
        jsonl: args.jsonl,
        version: env!("CARGO_PKG_VERSION").into(),
        tensorboard: args.tensorboard,
    };
    // Locked before looking for run.json: of two `train --out DIR` started together, one
    // creates the run and the other is refused.
    let lock = DirLock::acquire(dir)?;
    if RunInfo::path(dir).exists() {
        bail!(
            "{} already holds a run: continue it with --resume {} or choose another --out",
            dir.display(),
            dir.display()
        );
    }
    config.write_to(dir)?;
    if let Some(sys) = system {
        systems::write_system(sys, dir)?;
    }
    info.write(dir)?;
    Ok((info, lock))
}

pub fn parse_info(info: &RunInfo) -> Result<(Algo, EnvKind)> {
    let algo = Algo::from_name(&info.algo)
        .with_context(|| format!("run.json: unknown algo `{}`", info.algo))?;
    // Any other name is a chain system, described by the run's system.toml.
    let env = EnvKind::from_name(&info.env).unwrap_or(EnvKind::Chain);
    Ok((algo, env))
}

fn last(metrics: &Metrics, column: &str) -> f64 {
    metrics
        .column(column)
        .and_then(|w| w.last().copied())
        .unwrap_or(0.0)
}

/// Rebuilds the trained policy from the run's checkpoint, writes `model.safetensors` (the
/// networks a user deploys) and evaluates it (docs/evaluation.md).
fn evaluate(dir: &Path, config: &Config, info: &RunInfo, metrics: &Metrics) -> Result<()> {
    let (algo, env) = parse_info(info)?;
    let store = load_checkpoint(dir)?;
    let mut model = TensorStore::new();
    let system = chain_run::run_system(dir, info)?;
    match &system {
        Some(sys) => chain_run::export_model(&mut model, algo, config, &store, sys)?,
        None => registry::export_model(&mut model, algo, env, config, &store)?,
    }
    model.save(dir.join("model.safetensors"))?;
    evaluate_into(dir, config, config, info, metrics, &store, system.as_ref()).map(|_| ())
}

fn load_checkpoint(dir: &Path) -> Result<TensorStore> {
    let path = checkpoint_path(dir);
    TensorStore::load(&path)
        .with_context(|| format!("{} has no readable checkpoint", dir.display()))
}

/// Evaluates a run's trained policy, built with `trained` (the run's own configuration:
/// networks, gate, hysteresis, the LQR designed from the run's model), on the plant, the
/// criterion and the protocol of `config`; writes into `out`.
fn evaluate_into(
    out: &Path,
    trained: &Config,
    config: &Config,
    info: &RunInfo,
    metrics: &Metrics,
    store: &TensorStore,
    system: Option<&Arc<System>>,
) -> Result<Option<AcrobotEval>> {
    let (algo, env) = parse_info(info)?;
    let wall = last(metrics, WALL_TIME);
    let counters_shape = store.shape("loop.counters").unwrap_or(&[2]).to_vec();
    let counters: Vec<u64> = store.get("loop.counters", &counters_shape)?;
    let Some(&env_steps) = counters.first() else {
        bail!(
            "checkpoint: loop.counters is empty (shape {counters_shape:?}), expected the step count first"
        );
    };
    let env_steps = usize::try_from(env_steps).unwrap_or(usize::MAX);
    // An interrupted run can be evaluated as it stands; it must say so.
    let partial = env_steps < info.total_steps;
    if partial {
        stderr_line(&format!(
            "note: this run is unfinished: its checkpoint holds {env_steps} of {} environment \
             steps, so this evaluates the policy as it stands (eval.json gets \"partial\": \
             true); continue the training with `ssac train --resume DIR`",
            info.total_steps
        ));
    }
    let facts = RunFacts {
        algo: info.algo.clone(),
        seed: info.seed,
        env_steps,
        partial,
        last_episode_return: metrics
            .column("episode_return")
            .and_then(|r| r.last().copied())
            .unwrap_or(f64::NAN),
        wall_time_s: wall,
    };
    if let (Some(x), Some(y)) = (
        metrics.column("env_steps"),
        metrics.column("episode_return"),
    ) {
        crate::report::learning_curve(out, &info.algo, x, y)?;
    }
    match env {
        EnvKind::Acrobot => {
            let mut policy = registry::acrobot_policy_from_checkpoint(algo, trained, store)?;
            let e = protocol::evaluate_acrobot(
                out,
                policy.as_mut(),
                &config.env,
                &config.eval,
                &config.criterion,
                Some(facts),
            )?;
            let (algo, seed) = (
                e.algo.clone().unwrap_or_default(),
                e.seed.unwrap_or_default(),
            );
            stdout_line(&format!(
                "{} seed {}: return {:.2} ± {:.2} over {} fixed initial states ({:.2}% \
                 balanced); balance map {:.1}% ({}), {:.1}% (L1 < 0.2); last training episode \
                 {:.2}; {:.0} s; wrote {}",
                algo,
                seed,
                e.mean_return,
                e.std_return,
                e.episodes,
                100.0 * e.eval_balanced_fraction,
                100.0 * e.map_balanced_fraction,
                e.criterion.description,
                100.0 * e.map_balanced_fraction_l1_0_2,
                e.last_episode_return.unwrap_or(f64::NAN),
                e.wall_time_s.unwrap_or(f64::NAN),
                out.display()
            ))?;
            Ok(Some(e))
        }
        EnvKind::Chain => {
            let sys = system.with_context(|| {
                format!(
                    "run.json's env `{}`: a chain system without its description",
                    info.env
                )
            })?;
            chain_run::evaluate(out, trained, &config.eval, facts, store, sys)?;
            Ok(None)
        }
        EnvKind::Pendulum => {
            let mut actor = registry::actor_from_checkpoint(algo, env, trained, store)?;
            let mut act = |obs: &[f32], a: &mut [f32]| actor.actions(obs, a);
            let e = protocol::evaluate_pendulum(out, &mut act, facts, config.eval.seed)?;
            stdout_line(&format!(
                "{} seed {} on pendulum: return {:.1} ± {:.1} over {} episodes; {:.0} s; wrote {}",
                e.algo,
                e.seed,
                e.mean_return,
                e.std_return,
                e.episodes,
                e.wall_time_s,
                out.display()
            ))?;
            Ok(None)
        }
    }
}

/// The sections `ssac eval RUN_DIR --set` may change: the evaluation side. Everything else
/// (the learner, the gate, the LQR design) is fixed by the trained run.
const EVAL_SECTIONS: &[&str] = &["eval", "env", "criterion"];

/// `eval.json` of `ssac eval RUN_DIR --out DIR`: the usual keys, plus what was evaluated and
/// how the evaluation differs from the run's own.
#[derive(Serialize)]
struct EvalElsewhere<'a> {
    #[serde(flatten)]
    eval: &'a AcrobotEval,
    /// The run directory whose trained policy was evaluated.
    run_dir: String,
    /// The `--set` overrides applied on top of the run's configuration.
    overrides: &'a [String],
    /// Grid points per axis of the balance map.
    map_points: usize,
}

/// `ssac eval RUN_DIR [--out DIR]`: re-runs the evaluation from the run's checkpoint.
///
/// The trained policy is always the run's (built from its `config.toml`); `--set` keys of the
/// `eval`, `env` and `criterion` sections change the protocol (states, seed, map), the plant
/// (`--set env.m2=1.1`: the nominal policy and LQR on another robot) and T(s). Other keys,
/// `--config` and `--preset` are refused, never ignored. Only the plain `ssac eval RUN_DIR`
/// writes into the run (the same evaluation again); with overrides `--out DIR` is required,
/// and with `--out` nothing is written into the run directory.
pub fn eval_run(dir: &Path, global: &GlobalArgs, out: Option<&Path>) -> Result<()> {
    if global.config.is_some() || global.preset.is_some() {
        bail!(
            "ssac eval {}: the trained policy keeps the run's own config.toml, so --config and \
             --preset would not apply; change the evaluation with --set eval.*, env.* or \
             criterion.* and --out DIR",
            dir.display()
        );
    }
    for o in &global.set {
        let key = o.split_once('=').map_or(o.as_str(), |(k, _)| k).trim();
        let section = key.split('.').next().unwrap_or(key);
        if !key.contains('.') || !EVAL_SECTIONS.contains(&section) {
            bail!(
                "--set {o}: ssac eval RUN_DIR applies only evaluation-side keys (eval.*, env.*, \
                 criterion.*); `{key}` is fixed by the trained run"
            );
        }
    }
    let info = RunInfo::read(dir)?;
    let run_config = dir.join("config.toml");
    let trained = Config::load(Some(&run_config), &[])?;
    let config = Config::load(Some(&run_config), &global.set)?;
    let store = load_checkpoint(dir)?;
    let metrics = Metrics::load_from(&store)?;
    let Some(out) = out else {
        if !global.set.is_empty() {
            bail!(
                "ssac eval {} with --set changes the evaluation: give --out DIR for its results \
                 (an evaluation with overrides never overwrites the run's own eval.json)",
                dir.display()
            );
        }
        let _lock = DirLock::acquire(dir)?;
        return evaluate(dir, &config, &info, &metrics);
    };
    let same = matches!((out.canonicalize(), dir.canonicalize()), (Ok(a), Ok(b)) if a == b);
    if same || RunInfo::path(out).exists() {
        bail!(
            "--out {}: a training run's directory; write the evaluation elsewhere",
            out.display()
        );
    }
    let (_, env) = parse_info(&info)?;
    // A chain-system run takes eval.* (its plant and T(s) are its system.toml's).
    let chain_ok = env == EnvKind::Chain
        && global
            .set
            .iter()
            .all(|kv| kv.trim_start().starts_with("eval."));
    if env != EnvKind::Acrobot && !global.set.is_empty() && !chain_ok {
        bail!(
            "ssac eval {}: a run on {}; its evaluation overrides are eval.* keys (env.* and \
             criterion.* apply to acrobot runs only)",
            dir.display(),
            info.env
        );
    }
    let _lock = DirLock::acquire(out)?;
    config.write_to(out)?;
    let system = chain_run::run_system(dir, &info)?;
    if let Some(sys) = &system {
        systems::write_system(sys, out)?;
    }
    if let Some(e) = evaluate_into(
        out,
        &trained,
        &config,
        &info,
        &metrics,
        &store,
        system.as_ref(),
    )? {
        let report = EvalElsewhere {
            eval: &e,
            run_dir: dir.display().to_string(),
            overrides: &global.set,
            map_points: config.eval.map_points,
        };
        write_json(&out.join("eval.json"), &report)?;
    }
    Ok(())
}

/// A run directory trained on `want`: its algorithm, its own configuration and its
/// checkpoint (refused, naming the directory, when it was trained on another system).
pub fn open_run(dir: &Path, want: EnvKind) -> Result<(Algo, Config, TensorStore)> {
    let info = RunInfo::read(dir)?;
    let (algo, env) = parse_info(&info)?;
    if env != want {
        bail!(
            "{} was trained on {} (run.json's env), not the {}",
            dir.display(),
            info.env,
            want.name()
        );
    }
    let config = Config::load_run(dir)?;
    let path = checkpoint_path(dir);
    let store = TensorStore::load(&path)
        .with_context(|| format!("{} has no readable checkpoint", dir.display()))?;
    Ok((algo, config, store))
}

/// The trained acrobot policy of a run directory (its networks, built with its own config).
pub fn trained_policy(dir: &Path) -> Result<Box<dyn crate::control::Policy>> {
    let (algo, config, store) = open_run(dir, EnvKind::Acrobot)?;
    registry::acrobot_policy_from_checkpoint(algo, &config, &store)
}
