//! `ssac train`, `ssac train --resume`, and `ssac eval RUN_DIR`.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};

use crate::algo::run::{Metrics, RunInfo, RunOptions, WALL_TIME, checkpoint_path};
use crate::algo::sac::{SacConfig, SacLearner};
use crate::algo::task::{self, AcrobotTask, EnvKind};
use crate::algo::{ActorPolicy, offpolicy, ssac};
use crate::config::Config;
use crate::env::{Pendulum, PendulumConfig};
use crate::io::create_dir;
use crate::nn::TensorStore;
use crate::rng;

/// The learning algorithms `ssac train` runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Algo {
    /// Switched Soft Actor-Critic (SPEC §4), `[ssac]`.
    Ssac,
    /// Table I's SAC (Stable-Baselines 2 SAC with the authors' zoo settings), `[sac]`.
    Sac,
    /// The SAC inside SSAC without gate and LQR (SPEC §4), `[sac_paper]`.
    SacPaper,
}

impl Algo {
    pub fn name(self) -> &'static str {
        match self {
            Algo::Ssac => "ssac",
            Algo::Sac => "sac",
            Algo::SacPaper => "sac-paper",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Algo::value_variants()
            .iter()
            .copied()
            .find(|a| a.name() == name)
    }
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Algorithm (its preset is the config section of the same name).
    #[arg(long, value_enum, default_value = "ssac")]
    pub algo: Algo,
    /// Environment.
    #[arg(long, value_enum, default_value = "acrobot")]
    pub env: EnvKind,
    /// Seed of every random draw of the run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Environment steps (default: the preset's total_steps).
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

fn sac_preset(config: &Config, algo: Algo, env: EnvKind) -> Result<&SacConfig> {
    Ok(match (algo, env) {
        (Algo::Sac, EnvKind::Acrobot) => &config.sac,
        (Algo::SacPaper, EnvKind::Acrobot) => &config.sac_paper,
        (Algo::Sac, EnvKind::Pendulum) => &config.sac_pendulum,
        (Algo::SacPaper, EnvKind::Pendulum) => {
            bail!("--algo sac-paper is an acrobot ablation; on pendulum use --algo sac")
        }
        (Algo::Ssac, _) => bail!("ssac has no SAC preset"),
    })
}

fn parse_steps(steps: f64) -> Result<usize> {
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
            if RunInfo::path(&dir).exists() {
                bail!(
                    "{} already holds a run: continue it with --resume {} or choose another --out",
                    dir.display(),
                    dir.display()
                );
            }
            let default_steps = match args.algo {
                Algo::Ssac if args.env == EnvKind::Acrobot => config.ssac.total_steps,
                Algo::Ssac => {
                    bail!("--algo ssac needs the acrobot (its gate hands over to the LQR)")
                }
                _ => sac_preset(&config, args.algo, args.env)?.total_steps,
            };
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
            create_dir(&dir)?;
            config.write_to(&dir)?;
            info.write(&dir)?;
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
        progress_bar: std::io::stderr().is_terminal(),
    };
    run(&dir, &config, &info, &opts, resume)
}

fn parse_info(info: &RunInfo) -> Result<(Algo, EnvKind)> {
    let algo = Algo::from_name(&info.algo)
        .with_context(|| format!("run.json: unknown algo `{}`", info.algo))?;
    let env = EnvKind::from_name(&info.env)
        .with_context(|| format!("run.json: unknown env `{}`", info.env))?;
    Ok((algo, env))
}

fn run(dir: &Path, config: &Config, info: &RunInfo, opts: &RunOptions, resume: bool) -> Result<()> {
    let (algo, env) = parse_info(info)?;
    if algo == Algo::Ssac {
        let outcome = ssac::train(config, &config.ssac, opts, resume)?;
        let g = &outcome.gate_report;
        println!(
            "gate: {} labelled LQR rollouts ({} balanced) in {:.2} s, pre-trained in {:.2} s; \
             held-out precision {:.3} recall {:.3} before, {:.3} / {:.3} after",
            g.rollouts,
            g.positives,
            g.generation_seconds,
            g.pretrain_seconds,
            g.before.precision,
            g.before.recall,
            g.after.precision,
            g.after.recall
        );
        let wall = last(&outcome.metrics, WALL_TIME);
        return evaluate(dir, config, info, &outcome.metrics, wall);
    }
    let cfg = sac_preset(config, algo, env)?.clone();
    let schedule = offpolicy::Schedule {
        learning_starts: cfg.learning_starts,
        train_freq: cfg.train_freq,
        gradient_steps: cfg.gradient_steps,
        replay_batch: cfg.replay_batch,
        buffer_size: cfg.buffer_size,
    };
    let mut init = rng::stream(info.seed, "network-initialisation");
    let metrics = match env {
        EnvKind::Acrobot => {
            let mut task = AcrobotTask::new(config);
            let mut learner = SacLearner::new(4, 1, &cfg, &mut init);
            offpolicy::train(&mut task, &mut learner, schedule, opts, resume)?
        }
        EnvKind::Pendulum => {
            let mut pendulum = Pendulum::new(PendulumConfig::default());
            let mut learner = SacLearner::new(3, 1, &cfg, &mut init);
            offpolicy::train(&mut pendulum, &mut learner, schedule, opts, resume)?
        }
    };
    let wall = last(&metrics, WALL_TIME);
    evaluate(dir, config, info, &metrics, wall)
}

fn last(metrics: &Metrics, column: &str) -> f64 {
    metrics
        .column(column)
        .and_then(|w| w.last().copied())
        .unwrap_or(0.0)
}

/// Rebuilds the trained policy from the run's checkpoint, writes `model.safetensors` (the
/// networks a user deploys) and evaluates it (SPEC §6).
fn evaluate(
    dir: &Path,
    config: &Config,
    info: &RunInfo,
    metrics: &Metrics,
    wall: f64,
) -> Result<()> {
    let (algo, env) = parse_info(info)?;
    let path = checkpoint_path(dir);
    let store = TensorStore::load(&path).with_context(|| format!("loading {}", path.display()))?;
    let counters: Vec<u64> = store.get(
        "loop.counters",
        store.shape("loop.counters").unwrap_or(&[2]),
    )?;
    let run_info = (info.algo.as_str(), info.seed, counters[0] as usize);
    let mut model = TensorStore::new();
    model.set_metadata("algo", &info.algo);
    model.set_metadata(
        "policy",
        "nn.Sequential of Linear/ReLU; output [mu, log_std]; action = max_torque * tanh(mu)",
    );
    if algo == Algo::Ssac {
        let mut policy = ssac::policy_from_store(&store, config, &config.ssac)?;
        policy.swingup.mlp().save_to(&mut model, "policy");
        policy.gate.mlp.save_to(&mut model, "gate");
        model.set_metadata("gate", "nn.Sequential of Linear/ReLU; G = sigmoid(output)");
        model.save(dir.join("model.safetensors"))?;
        let e = task::finish_acrobot(dir, config, &mut policy, run_info, metrics, wall)?;
        print_acrobot(&e, dir);
        return Ok(());
    }
    let cfg = sac_preset(config, algo, env)?.clone();
    let obs_dim = if env == EnvKind::Acrobot { 4 } else { 3 };
    let mut learner = SacLearner::new(obs_dim, 1, &cfg, &mut rng::seeded(0));
    learner.load_from(&store, "sac")?;
    learner.policy_mlp().save_to(&mut model, "policy");
    model.save(dir.join("model.safetensors"))?;
    match env {
        EnvKind::Acrobot => {
            let mut policy = ActorPolicy::new(
                learner.deterministic_policy(),
                config.env.max_torque,
                &info.algo,
            );
            let e = task::finish_acrobot(dir, config, &mut policy, run_info, metrics, wall)?;
            print_acrobot(&e, dir);
        }
        EnvKind::Pendulum => {
            let mut actor = learner.deterministic_policy();
            let mut act = |obs: &[f32], a: &mut [f32]| actor.actions(obs, a);
            let e =
                task::finish_pendulum(dir, &mut act, run_info, config.eval.seed, metrics, wall)?;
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

fn print_acrobot(e: &task::AcrobotEval, dir: &Path) {
    println!(
        "{} seed {}: return {:.2} ± {:.2} over {} fixed initial states; balance map {:.1}% ({}), \
         {:.1}% (L1 < 0.2); last training episode {:.2}; {:.0} s; wrote {}",
        e.algo,
        e.seed,
        e.mean_return,
        e.std_return,
        e.episodes,
        100.0 * e.map_balanced_fraction,
        e.criterion.description,
        100.0 * e.map_balanced_fraction_l1_0_2,
        e.last_episode_return,
        e.wall_time_s,
        dir.display()
    );
}

/// `ssac eval RUN_DIR`: re-runs the evaluation from the run's checkpoint.
pub fn eval_run(dir: &Path) -> Result<()> {
    let info = RunInfo::read(dir)?;
    let config = Config::load(Some(&dir.join("config.toml")), &[])?;
    let metrics = match TensorStore::load(checkpoint_path(dir)) {
        Ok(store) => Metrics::load_from(&store)?,
        Err(e) => return Err(e).with_context(|| format!("{} has no checkpoint", dir.display())),
    };
    let wall = last(&metrics, WALL_TIME);
    evaluate(dir, &config, &info, &metrics, wall)
}
