//! `ssac train`, `ssac train --resume`, and `ssac eval RUN_DIR`.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;

use crate::algo::run::{Metrics, RunInfo, RunOptions, WALL_TIME, checkpoint_path};
use crate::algo::task::EnvKind;
use crate::cli::registry;
use crate::cli::registry::Algo;
use crate::config::Config;
use crate::eval::protocol::{self, RunFacts};
use crate::io::create_dir;
use crate::nn::TensorStore;

#[derive(Args, Debug, Clone)]
pub struct TrainArgs {
    /// Algorithm (its preset is the config section of the same name, `-` as `_`).
    #[arg(long, value_enum, default_value = "ssac")]
    pub algo: Algo,
    /// Environment.
    #[arg(long, value_enum, default_value = "acrobot")]
    pub env: EnvKind,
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
}

pub fn parse_steps(steps: f64) -> Result<usize> {
    if !(steps.is_finite() && steps >= 1.0 && steps.fract() == 0.0) {
        bail!("--steps {steps}: expected a whole number of environment steps >= 1 (2e6 works)");
    }
    Ok(steps as usize)
}

pub fn train(config: Config, global_overrides: bool, args: &TrainArgs) -> Result<()> {
    let (dir, info, config, resume) = match &args.resume {
        Some(dir) => {
            if global_overrides {
                bail!("--resume continues with the run's own config.toml: drop --config/--set");
            }
            let info = RunInfo::read(dir)?;
            let config = Config::load(Some(&dir.join("config.toml")), &[])?;
            if !checkpoint_path(dir).exists() {
                bail!(
                    "{} has no checkpoint yet: start the run again instead",
                    dir.display()
                );
            }
            (dir.clone(), info, config, true)
        }
        None => {
            let dir = args.out.clone().context("--out DIR is required")?;
            let info = new_run(&config, args, &dir)?;
            (dir, info, config, false)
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
    };
    let (algo, env) = parse_info(&info)?;
    let metrics = registry::train(algo, env, &config, &opts, resume)?;
    evaluate(&dir, &config, &info, &metrics)
}

/// Creates the run directory with its `config.toml` and `run.json`.
pub fn new_run(config: &Config, args: &TrainArgs, dir: &Path) -> Result<RunInfo> {
    if RunInfo::path(dir).exists() {
        bail!(
            "{} already holds a run: continue it with --resume {} or choose another --out",
            dir.display(),
            dir.display()
        );
    }
    let default_steps = args.algo.default_steps(args.env, config)?;
    let total = args.steps.map(parse_steps).transpose()?;
    let info = RunInfo {
        algo: args.algo.name().into(),
        env: args.env.name().into(),
        seed: args.seed,
        total_steps: total.unwrap_or(default_steps),
        checkpoint_every: args.checkpoint_every.max(1),
        jsonl: args.jsonl,
        version: env!("CARGO_PKG_VERSION").into(),
    };
    create_dir(dir)?;
    config.write_to(dir)?;
    info.write(dir)?;
    Ok(info)
}

pub fn parse_info(info: &RunInfo) -> Result<(Algo, EnvKind)> {
    let algo = Algo::from_name(&info.algo)
        .with_context(|| format!("run.json: unknown algo `{}`", info.algo))?;
    let env = EnvKind::from_name(&info.env)
        .with_context(|| format!("run.json: unknown env `{}`", info.env))?;
    Ok((algo, env))
}

fn last(metrics: &Metrics, column: &str) -> f64 {
    metrics
        .column(column)
        .and_then(|w| w.last().copied())
        .unwrap_or(0.0)
}

/// Rebuilds the trained policy from the run's checkpoint, writes `model.safetensors` (the
/// networks a user deploys) and evaluates it (SPEC §6).
fn evaluate(dir: &Path, config: &Config, info: &RunInfo, metrics: &Metrics) -> Result<()> {
    let (algo, env) = parse_info(info)?;
    let wall = last(metrics, WALL_TIME);
    let path = checkpoint_path(dir);
    let store = TensorStore::load(&path).with_context(|| format!("loading {}", path.display()))?;
    let counters_shape = store.shape("loop.counters").unwrap_or(&[2]).to_vec();
    let counters: Vec<u64> = store.get("loop.counters", &counters_shape)?;
    let facts = RunFacts {
        algo: info.algo.clone(),
        seed: info.seed,
        env_steps: counters[0] as usize,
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
        crate::report::learning_curve(dir, &info.algo, x, y)?;
    }
    let mut model = TensorStore::new();
    registry::export_model(&mut model, algo, env, config, &store)?;
    model.save(dir.join("model.safetensors"))?;
    match env {
        EnvKind::Acrobot => {
            let mut policy = registry::acrobot_policy_from_checkpoint(algo, config, &store)?;
            let e = protocol::evaluate_acrobot(
                dir,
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
            println!(
                "{} seed {}: return {:.2} ± {:.2} over {} fixed initial states; balance map \
                 {:.1}% ({}), {:.1}% (L1 < 0.2); last training episode {:.2}; {:.0} s; wrote {}",
                algo,
                seed,
                e.mean_return,
                e.std_return,
                e.episodes,
                100.0 * e.map_balanced_fraction,
                e.criterion.description,
                100.0 * e.map_balanced_fraction_l1_0_2,
                e.last_episode_return.unwrap_or(f64::NAN),
                e.wall_time_s.unwrap_or(f64::NAN),
                dir.display()
            );
        }
        EnvKind::Pendulum => {
            let mut actor = registry::actor_from_checkpoint(algo, env, config, &store)?;
            let mut act = |obs: &[f32], a: &mut [f32]| actor.actions(obs, a);
            let e = protocol::evaluate_pendulum(dir, &mut act, facts, config.eval.seed)?;
            println!(
                "{} seed {} on pendulum: return {:.1} ± {:.1} over {} episodes; {:.0} s; wrote {}",
                e.algo,
                e.seed,
                e.mean_return,
                e.std_return,
                e.episodes,
                e.wall_time_s,
                dir.display()
            );
        }
    }
    Ok(())
}

/// `ssac eval RUN_DIR`: re-runs the evaluation from the run's checkpoint.
pub fn eval_run(dir: &Path) -> Result<()> {
    let info = RunInfo::read(dir)?;
    let config = Config::load(Some(&dir.join("config.toml")), &[])?;
    let path = checkpoint_path(dir);
    let store = TensorStore::load(&path)
        .with_context(|| format!("{} has no readable checkpoint", dir.display()))?;
    let metrics = Metrics::load_from(&store)?;
    evaluate(dir, &config, &info, &metrics)
}

/// The trained acrobot policy of a run directory (its networks, built with its own config).
pub fn trained_policy(dir: &Path) -> Result<Box<dyn crate::control::Policy>> {
    let info = RunInfo::read(dir)?;
    let (algo, env) = parse_info(&info)?;
    if env != EnvKind::Acrobot {
        bail!(
            "{} was trained on {}, not the acrobot",
            dir.display(),
            env.name()
        );
    }
    let config = Config::load(Some(&dir.join("config.toml")), &[])?;
    let path = checkpoint_path(dir);
    let store = TensorStore::load(&path)
        .with_context(|| format!("{} has no readable checkpoint", dir.display()))?;
    registry::acrobot_policy_from_checkpoint(algo, &config, &store)
}
