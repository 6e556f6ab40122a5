//! The `ssac` command line: argument definitions and one function per subcommand. `main.rs`
//! only parses and calls [`run`].
//! CLI layer (the top): may import every other module.

mod animate;
pub mod chain_run;
mod chain_views;
mod controllers;
mod realaigym;
mod realaigym_figures;
pub mod registry;
mod reproduce;
mod robustness;
pub mod systems;
mod table;
mod train;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use serde::Serialize;

use crate::algo::run::{DirLock, refuse_run_dir};
use crate::config::Config;
use crate::control::Lqr;
use crate::control::{Policy, TorqueSequence};
use crate::eval;
use crate::io::{read_json, stderr_line, stdout_line};

pub use animate::AnimateArgs;
pub use controllers::ControllerKind;
pub use realaigym::RealaigymArgs;
pub use reproduce::ReproduceArgs;
pub use robustness::RobustnessArgs;
pub use train::TrainArgs;

/// Switched Soft Actor-Critic for the acrobot swing-up and balance task.
#[derive(Parser, Debug)]
#[command(name = "ssac", version, about, propagate_version = true)]
pub struct Cli {
    #[command(flatten)]
    pub global: GlobalArgs,
    #[command(subcommand)]
    pub command: Command,
}

/// Options every subcommand takes.
#[derive(Args, Debug, Clone)]
pub struct GlobalArgs {
    /// TOML configuration file (see configs/paper.toml); defaults are the paper's values plus
    /// SSAC's policy selection (configs/ssac-select.toml).
    #[arg(long, global = true, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// A built-in configuration: `select` (the defaults: the paper's appendix plus SSAC's
    /// policy selection, configs/ssac-select.toml), `paper` (the appendix literally, without
    /// the selection, configs/paper.toml), `authors` (SSAC with the authors' run-script
    /// settings, configs/ssac-authors.toml) or `sb2-std` (the on-policy baselines with SB2's
    /// initial exploration std, configs/onpolicy-sb2-std.toml). Applied below --config and
    /// --set.
    #[arg(long, global = true, value_name = "NAME")]
    pub preset: Option<String>,
    /// Override one configuration value, e.g. --set env.max_torque=20 (repeatable).
    #[arg(long = "set", global = true, value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Design the LQR balance controller from the model; print K, P and the closed-loop
    /// eigenvalues.
    Lqr {
        /// Print JSON (keys K, P, closed_loop_eigenvalues, ...).
        #[arg(long)]
        json: bool,
        /// The system: `acrobot` (the paper's, default), a built-in chain system
        /// (acrobot-realaigym, pendubot-realaigym, cartpole, double-cartpole, triple-cartpole)
        /// or a FILE.toml (docs/systems.md).
        #[arg(long, value_name = "NAME|FILE.toml")]
        env: Option<String>,
    },
    /// One rollout from a given initial state.
    Simulate(SimulateArgs),
    /// The balance map of a controller or trained agent: T(s) from a grid of initial angles.
    BalanceMap {
        #[command(flatten)]
        source: PolicyArgs,
        /// The system (see `lqr`); a chain system's map is over its own slice
        /// (docs/systems.md) and writes system.toml instead of config.toml.
        #[arg(long, value_name = "NAME|FILE.toml")]
        env: Option<String>,
        /// Output directory (balance_map.json, balance_map.png/svg, config.toml).
        #[arg(long)]
        out: PathBuf,
    },
    /// The trajectory from hanging straight down: torque and angle plots, a CSV and a GIF.
    Trajectory {
        #[command(flatten)]
        source: PolicyArgs,
        /// The system (see `lqr`) for --controller; a run trained on a chain system brings its
        /// own. A chain system's trajectory also writes trajectory.json (the `simulate --json`
        /// report with every substep) and trajectory_input.png/svg, and system.toml instead of
        /// config.toml.
        #[arg(long, value_name = "NAME|FILE.toml")]
        env: Option<String>,
        /// Output directory (trajectory.csv, trajectory.png/svg, trajectory.gif, config.toml).
        #[arg(long)]
        out: PathBuf,
    },
    /// Tune the energy swing-up's gains by seeded random search (the run that produced the
    /// defaults); prints each improvement and writes the best `[energy]` section as TOML.
    TuneEnergy {
        /// Search seed (1995 reproduces the defaults).
        #[arg(long, default_value_t = 1995)]
        seed: u64,
        /// Candidates drawn from the search box.
        #[arg(long, default_value_t = 1500)]
        samples: usize,
        /// Local refinements of the best candidate.
        #[arg(long, default_value_t = 1500)]
        refine: usize,
        /// Start from the current `[energy]` values instead of the hand-picked gains.
        #[arg(long)]
        from_config: bool,
        /// Write the best `[energy]` section here (TOML, usable with --config).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// One episode as a GIF drawn to scale: links coloured by the controller in charge, time
    /// and torque on each frame, real-time playback.
    Animate(AnimateArgs),
    /// Export a trained run's deterministic policy (SSAC: with gate, hysteresis and LQR) for
    /// deployment: C99 source (policy.h, policy.c) or an ONNX model (policy.onnx).
    Export {
        /// The run directory `ssac train` wrote.
        #[arg(long, value_name = "RUN_DIR")]
        run: PathBuf,
        #[arg(long, value_enum, default_value = "c")]
        format: crate::export::Format,
        /// Floating-point type of the C networks (ONNX is always float32).
        #[arg(long, value_enum, default_value = "f32")]
        precision: crate::export::Precision,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Train an agent; its run directory gets metrics, checkpoints, the evaluation and figures.
    Train(TrainArgs),
    /// The paper's Table I: every algorithm x seeds, in parallel, resumable; table.md,
    /// table.json, learning curves and balance maps.
    Reproduce(ReproduceArgs),
    /// The whole evaluation (docs/evaluation.md): final reward over the fixed initial states,
    /// balance map and trajectory. Either of a trained run (`ssac eval RUN_DIR`, from its
    /// checkpoint) or of a built-in controller (`ssac eval --controller lqr --out DIR`).
    Eval {
        /// A run directory written by `ssac train`. `--set eval.*/env.*/criterion.*` change
        /// the evaluation (then --out DIR is required); only the plain `ssac eval RUN_DIR`
        /// writes into the run directory.
        #[arg(required_unless_present = "controller", conflicts_with = "controller")]
        run_dir: Option<PathBuf>,
        #[arg(long, value_enum, requires = "out")]
        controller: Option<ControllerKind>,
        /// Output directory (eval.json, balance map, trajectory, config.toml).
        #[arg(long)]
        out: Option<PathBuf>,
        /// With --controller: the system (see `lqr`); a chain system's eval.json holds the
        /// success from its reset distribution and from the wide reset, and its balance map.
        #[arg(long, value_name = "NAME|FILE.toml", requires = "controller")]
        env: Option<String>,
    },
    /// The RealAIGym / AI Olympics leaderboards on the DFKI plant: `score` a trajectory CSV;
    /// `performance`, `robustness`, `global` of a controller or a trained run.
    Realaigym(RealaigymArgs),
    /// Success against the level of each perturbation family (wrong model, measurement and
    /// torque noise, motor lag, delay, torque pulses) on the paper's acrobot or any chain
    /// system (a run trained on it, or its LQR), with a balance map per family
    /// (docs/evaluation.md#robustness).
    Robustness(RobustnessArgs),
}

/// Which policy a command runs: a built-in controller or a trained agent.
#[derive(Args, Debug, Clone)]
pub struct PolicyArgs {
    /// A built-in controller.
    #[arg(
        long,
        value_enum,
        required_unless_present = "run",
        conflicts_with = "run"
    )]
    pub controller: Option<ControllerKind>,
    /// A trained agent: the run directory `ssac train` wrote (its networks and its own
    /// configuration; the environment and criterion come from this command's configuration,
    /// so `--set env.m2=1.2` tests the agent on another robot).
    #[arg(long, value_name = "RUN_DIR")]
    pub run: Option<PathBuf>,
}

impl PolicyArgs {
    pub fn build(&self, config: &Config) -> Result<Box<dyn Policy>> {
        match (&self.run, self.controller) {
            (Some(dir), _) => train::trained_policy(dir),
            (None, Some(kind)) => kind.build(config),
            (None, None) => bail!("give --controller or --run RUN_DIR"),
        }
    }
}

#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// The system: `acrobot` (default), a built-in chain system or a FILE.toml (see `lqr`).
    #[arg(long, value_name = "NAME|FILE.toml")]
    pub env: Option<String>,
    /// Initial state th1,th2,th1dot,th2dot (write negative values as --init=-1.57,0,0,0); for
    /// a chain system its own state order (`ssac lqr --env NAME` prints it).
    #[arg(long, value_name = "TH1,TH2,TH1DOT,TH2DOT", allow_hyphen_values = true)]
    pub init: String,
    /// JSON array of torques, one per agent step.
    #[arg(long, value_name = "FILE.json", conflicts_with_all = ["controller", "run"])]
    pub torques: Option<PathBuf>,
    /// A built-in controller.
    #[arg(long, value_enum, required_unless_present_any = ["torques", "run"])]
    pub controller: Option<ControllerKind>,
    /// A trained agent: the run directory `ssac train` wrote.
    #[arg(long, value_name = "RUN_DIR", conflicts_with = "controller")]
    pub run: Option<PathBuf>,
    /// Agent steps (default: env.episode_steps; with --torques: the number of torques).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Print the rollout as JSON.
    #[arg(long)]
    pub json: bool,
}

impl Command {
    /// The system a command's `--env` names (`None` without one, and for the pendulum, which
    /// has the acrobot's configuration).
    fn env_name(&self) -> Option<&str> {
        match self {
            Command::Lqr { env, .. }
            | Command::BalanceMap { env, .. }
            | Command::Trajectory { env, .. }
            | Command::Eval { env, .. } => env.as_deref(),
            Command::Simulate(args) => args.env.as_deref(),
            Command::Robustness(args) => Some(&args.env),
            Command::Animate(args) if args.env != "pendulum" => Some(&args.env),
            _ => None,
        }
    }

    /// The run directory a command's `--run` names.
    fn run_dir(&self) -> Option<&Path> {
        match self {
            Command::BalanceMap { source, .. } | Command::Trajectory { source, .. } => {
                source.run.as_deref()
            }
            Command::Animate(args) => args.source.run.as_deref(),
            Command::Robustness(args) => args.run.as_deref(),
            Command::Simulate(args) => args.run.as_deref(),
            _ => None,
        }
    }
}

/// `acrobot` or `pendulum`: an environment with its own configuration sections.
fn is_builtin_env(env: &str) -> bool {
    crate::algo::task::EnvKind::from_name(env).is_some()
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    let g = &cli.global;
    // A chain system takes `--set env.FIELD` as its own description's fields (see
    // `systems::chain_system_with`); the paper acrobot's configuration gets only `eval.*`.
    let sets: Vec<String> = match &cli.command {
        // Training on a chain system: env.* keys describe the system, the rest the learner.
        Command::Train(args) if args.resume.is_none() && !is_builtin_env(&args.env) => {
            chain_run::split_env_keys(&g.set).1
        }
        Command::Reproduce(args) if !is_builtin_env(&args.env) => {
            chain_run::split_env_keys(&g.set).1
        }
        // A run trained on a chain system brings its own system: env.* keys change its plant.
        _ if cli.command.run_dir().is_some_and(chain_run::is_chain_run) => g
            .set
            .iter()
            .filter(|kv| kv.trim_start().starts_with("eval."))
            .cloned()
            .collect(),
        _ => match systems::chain_system(cli.command.env_name())? {
            Some(_) => g
                .set
                .iter()
                .filter(|kv| kv.trim_start().starts_with("eval."))
                .cloned()
                .collect(),
            None => g.set.clone(),
        },
    };
    let config = Config::load_preset(g.preset.as_deref(), g.config.as_deref(), &sets)?;
    let overrides = g.config.is_some() || !g.set.is_empty() || g.preset.is_some();
    match cli.command {
        Command::Lqr { json, env } => match systems::chain_system_with(env.as_deref(), g)? {
            Some(sys) => systems::lqr(&sys, json),
            None => lqr(&config, json),
        },
        Command::Simulate(args) => {
            // A run trained on a chain system brings its own system (`--env` may name it).
            let run = match &args.run {
                Some(dir) if args.env.is_none() => chain_views::Subject::of_run(dir, None, g)?,
                _ => None,
            };
            match (run, systems::chain_system_with(args.env.as_deref(), g)?) {
                (Some(subject), _) => systems::simulate(subject.plant().clone(), &args),
                (None, Some(sys)) => systems::simulate(sys, &args),
                (None, None) => simulate(&config, &args),
            }
        }
        Command::BalanceMap { source, out, env } => {
            match chain_views::Subject::of(&source, env.as_deref(), g)? {
                Some(subject) => subject.balance_map(config.eval.map_points, &out),
                None => balance_map(&config, &source, &out),
            }
        }
        Command::Trajectory { source, out, env } => {
            match chain_views::Subject::of(&source, env.as_deref(), g)? {
                Some(subject) => chain_views::trajectory(&subject, &out),
                None => trajectory(&config, &source, &out),
            }
        }
        Command::TuneEnergy {
            seed,
            samples,
            refine,
            from_config,
            out,
        } => tune_energy(&config, seed, samples, refine, from_config, out.as_deref()),
        Command::Animate(args) => animate::animate(&config, g, &args),
        Command::Export {
            run,
            format,
            precision,
            out,
        } => {
            if overrides {
                bail!("ssac export uses the run's own config.toml: drop --config/--preset/--set");
            }
            if format == crate::export::Format::Onnx && precision != crate::export::Precision::F32 {
                bail!("--format onnx is float32 only: drop --precision");
            }
            for path in crate::export::export(&run, format, precision, &out)? {
                stdout_line(&format!("wrote {}", path.display()))?;
            }
            Ok(())
        }
        Command::Train(args) => train::train(config, overrides, &g.set, &args),
        Command::Reproduce(args) => reproduce::reproduce(&cli.global, &args),
        Command::Eval {
            run_dir,
            controller,
            out,
            env,
        } => match (run_dir, controller, out) {
            (None, Some(kind), Some(out))
                if systems::chain_system_with(env.as_deref(), g)?.is_some() =>
            {
                let sys = systems::chain_system_with(env.as_deref(), g)?.context("--env")?;
                let e = &config.eval;
                systems::eval_controller(sys, kind, e.episodes, e.map_points, e.seed, &out)
            }
            (Some(dir), _, out) => train::eval_run(&dir, &cli.global, out.as_deref()),
            (None, Some(kind), Some(out)) => eval_controller(&config, kind, &out),
            _ => bail!("give a run directory, or --controller and --out"),
        },
        Command::Realaigym(args) => realaigym::run(&args),
        Command::Robustness(args) => robustness::robustness(&config, g, &args),
    }
}

fn lqr(config: &Config, json: bool) -> Result<()> {
    let lqr = Lqr::design(&config.env, &config.lqr)?;
    let report = systems::LqrReport {
        system: None,
        k: lqr.k.to_vec(),
        p: rows(&lqr.p),
        closed_loop_eigenvalues: lqr
            .closed_loop_eigenvalues
            .map(|(re, im)| [re, im])
            .to_vec(),
        open_loop_eigenvalues: lqr.open_loop_eigenvalues.map(|(re, im)| [re, im]).to_vec(),
        a: rows(&lqr.a),
        b: lqr.b.iter().copied().collect(),
        q: None,
        r: None,
        state: None,
        spectral_radius_per_substep: lqr.discrete_spectral_radius(&config.env, true),
        spectral_radius_held: lqr.discrete_spectral_radius(&config.env, false),
    };
    if json {
        stdout_line(&serde_json::to_string_pretty(&report)?)?;
        return Ok(());
    }
    stdout_line(&format!(
        "LQR about the goal {:?}, u = -K (obs - goal)",
        config.lqr.goal
    ))?;
    print_lqr(
        &report.k,
        &report.p,
        &report.closed_loop_eigenvalues,
        [
            report.spectral_radius_per_substep,
            report.spectral_radius_held,
        ],
    )
}

fn rows(m: &nalgebra::Matrix4<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

/// The human-readable part of `ssac lqr` after its heading (the acrobot's and every system's).
fn print_lqr(k: &[f64], p: &[Vec<f64>], eigenvalues: &[[f64; 2]], rho: [f64; 2]) -> Result<()> {
    stdout_line(&format!("K = [{}]", fmt_row(k)))?;
    stdout_line("P =")?;
    for row in p {
        stdout_line(&format!("  [{}]", fmt_row(row)))?;
    }
    stdout_line("closed-loop eigenvalues (continuous):")?;
    for [re, im] in eigenvalues {
        stdout_line(&format!("  {re:+.6} {im:+.6}i"))?;
    }
    stdout_line(&format!(
        "spectral radius over one agent step: {:.4} (K every substep), {:.2} (K held)",
        rho[0], rho[1]
    ))
}

fn fmt_row(row: &[f64]) -> String {
    row.iter()
        .map(|x| format!("{x:.8}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The longest `simulate` rollout (10^6 agent steps = 2.3 days of the paper's acrobot; the
/// rollout is kept in memory, about 100 bytes a step).
pub const MAX_SIMULATE_STEPS: usize = 1_000_000;

/// A torque file of `simulate --torques`: a JSON array of finite numbers, one per agent step.
pub fn read_torques(path: &Path) -> Result<Vec<f64>> {
    let torques: Vec<f64> = read_json(path)
        .with_context(|| format!("{}: expected a JSON array of numbers", path.display()))?;
    if torques.is_empty() {
        bail!(
            "{}: no torques (expected one per agent step)",
            path.display()
        );
    }
    if torques.len() > MAX_SIMULATE_STEPS {
        bail!(
            "{}: {} torques, at most {MAX_SIMULATE_STEPS}",
            path.display(),
            torques.len()
        );
    }
    if let Some(i) = torques.iter().position(|t| !t.is_finite()) {
        bail!("{}: torque {i} is not finite", path.display());
    }
    Ok(torques)
}

fn parse_init(text: &str) -> Result<[f64; 4]> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != 4 {
        bail!(
            "--init {text}: expected 4 comma-separated numbers th1,th2,th1dot,th2dot, got {}",
            parts.len()
        );
    }
    let mut s = [0.0f64; 4];
    for (i, p) in parts.iter().enumerate() {
        s[i] = p
            .parse()
            .with_context(|| format!("--init {text}: `{p}` is not a number"))?;
        let max = crate::eval::MAX_INIT;
        if !(s[i].is_finite() && s[i].abs() <= max) {
            bail!("--init {text}: `{p}`, expected a finite number within ±{max}");
        }
    }
    Ok(s)
}

/// `ssac simulate --json` output. Key names are a contract.
#[derive(Serialize)]
struct SimulateReport {
    policy: String,
    init: [f64; 4],
    /// Observation after each agent step (wrapped angles).
    observations: Vec<[f64; 4]>,
    /// Internal state after each agent step (unwrapped).
    states: Vec<[f64; 4]>,
    rewards: Vec<f64>,
    /// Torque of each agent step (the mean over substeps when the balance controller acts).
    torques: Vec<f64>,
    balance_controller: Vec<bool>,
    #[serde(rename = "return")]
    episode_return: f64,
    balanced: bool,
    criterion: eval::CriterionReport,
}

fn simulate(config: &Config, args: &SimulateArgs) -> Result<()> {
    let init = parse_init(&args.init)?;
    let (mut policy, default_steps): (Box<dyn Policy>, usize) =
        match (&args.torques, args.controller) {
            (None, None) if args.run.is_some() => {
                let source = PolicyArgs {
                    controller: None,
                    run: args.run.clone(),
                };
                (source.build(config)?, config.env.episode_steps)
            }
            (Some(path), _) => {
                let torques = read_torques(path)?;
                if let Some(steps) = args.steps.filter(|&s| s > torques.len()) {
                    bail!(
                        "--steps {steps}, but {} holds {} torques: give one torque per agent \
                         step (or drop --steps to simulate as many steps as there are torques)",
                        path.display(),
                        torques.len()
                    );
                }
                let n = torques.len();
                (Box::new(TorqueSequence::new(torques)), n)
            }
            (None, Some(kind)) => (kind.build(config)?, config.env.episode_steps),
            (None, None) => bail!("give --torques FILE.json or --controller"),
        };
    let steps = args.steps.unwrap_or(default_steps);
    if steps == 0 {
        bail!("--steps 0: expected at least one agent step");
    }
    if steps > MAX_SIMULATE_STEPS {
        bail!("--steps {steps}: at most {MAX_SIMULATE_STEPS} agent steps in one rollout");
    }
    let episodes = eval::run_episodes(policy.as_mut(), &config.env, &[init], steps);
    let e = &episodes[0];
    if let Some(k) = e
        .states
        .iter()
        .position(|s| s.iter().any(|x| !x.is_finite()))
    {
        bail!(
            "the simulation diverged at agent step {} (the state became {:?}): the integrator \
             is unstable here; lower env.dt or start closer to rest",
            k + 1,
            e.states[k]
        );
    }
    let balanced = config.criterion.is_balanced(&e.observations);
    let report = SimulateReport {
        policy: policy.name(),
        init,
        observations: e.observations.clone(),
        states: e.states.clone(),
        rewards: e.rewards.clone(),
        torques: e.torques.clone(),
        balance_controller: e.balance_on.clone(),
        episode_return: e.episode_return(),
        balanced,
        criterion: (&config.criterion).into(),
    };
    if args.json {
        stdout_line(&serde_json::to_string_pretty(&report)?)?;
        return Ok(());
    }
    stdout_line(&format!(
        "{:>4} {:>10} {:>10} {:>10} {:>10} {:>9} {:>8} controller",
        "step", "th1", "th2", "th1dot", "th2dot", "torque", "reward"
    ))?;
    for k in 0..e.rewards.len() {
        if crate::io::stdout_closed() {
            return Ok(()); // the reader has gone (`| head`): nothing left to say
        }
        let o = e.observations[k];
        stdout_line(&format!(
            "{:>4} {:>10.5} {:>10.5} {:>10.5} {:>10.5} {:>9.3} {:>8.4} {}",
            k + 1,
            o[0],
            o[1],
            o[2],
            o[3],
            e.torques[k],
            e.rewards[k],
            if e.balance_on[k] {
                "balance"
            } else {
                "swing-up"
            }
        ))?;
    }
    stdout_line(&format!(
        "return {:.4} over {} steps; balanced: {} ({})",
        report.episode_return,
        e.rewards.len(),
        balanced,
        config.criterion.describe()
    ))?;
    Ok(())
}

/// Locks `out` and writes the resolved configuration into it; refuses a training run's
/// directory (see [`refuse_run_dir`]).
fn prepare_out(config: &Config, out: &Path, command: &str) -> Result<DirLock> {
    refuse_run_dir(out, command)?;
    let lock = DirLock::acquire(out)?;
    refuse_run_dir(out, command)?;
    config.write_to(out)?;
    Ok(lock)
}

fn balance_map(config: &Config, source: &PolicyArgs, out: &Path) -> Result<()> {
    let _lock = prepare_out(config, out, "balance-map")?;
    let mut policy = source.build(config)?;
    let map = eval::balance_map(
        policy.as_mut(),
        &config.env,
        &config.eval,
        &config.criterion,
    );
    eval::write::write_balance_map(out, &map, "balance_map")?;
    stdout_line(&format!(
        "{}: {:.1}% of the {}x{} balance map balanced ({}); wrote {}",
        map.policy,
        100.0 * map.fraction,
        map.th1.len(),
        map.th2.len(),
        map.criterion.description,
        out.join("balance_map.json").display()
    ))?;
    Ok(())
}

fn trajectory(config: &Config, source: &PolicyArgs, out: &Path) -> Result<()> {
    let _lock = prepare_out(config, out, "trajectory")?;
    let mut policy = source.build(config)?;
    let rec = eval::trajectory(
        policy.as_mut(),
        &config.env,
        &config.eval,
        &config.criterion,
    );
    eval::write::write_trajectory(out, &rec)?;
    eval::animation::write_trajectory_gif(
        &out.join("trajectory.gif"),
        &rec,
        &config.env,
        eval::animation::RUN_GIF_SIZE,
        1.0,
    )?;
    stdout_line(&format!(
        "{}: return {:.3}, balanced: {}; wrote {}",
        rec.policy,
        rec.episode.episode_return(),
        rec.balanced,
        out.join("trajectory.png").display()
    ))?;
    Ok(())
}

fn eval_controller(config: &Config, kind: ControllerKind, out: &Path) -> Result<()> {
    let _lock = prepare_out(config, out, "eval --controller")?;
    let mut policy = kind.build(config)?;
    let report = eval::protocol::evaluate_acrobot(
        out,
        policy.as_mut(),
        &config.env,
        &config.eval,
        &config.criterion,
        None,
    )?;
    stdout_line(&format!(
        "{}: return {:.2} ± {:.2} over {} initial states ({:.1}% balanced); balance map {:.1}% \
         ({}); wrote {}",
        report.policy.as_deref().unwrap_or_default(),
        report.mean_return,
        report.std_return,
        report.episodes,
        100.0 * report.eval_balanced_fraction,
        100.0 * report.map_balanced_fraction,
        report.criterion.description,
        out.display()
    ))?;
    Ok(())
}

fn tune_energy(
    config: &Config,
    seed: u64,
    samples: usize,
    refine: usize,
    from_config: bool,
    out: Option<&Path>,
) -> Result<()> {
    use crate::eval::tune::{self, TuneConfig};
    // Refused before the search, not after it.
    if let Some(dir) = out
        .and_then(Path::parent)
        .filter(|d| !d.as_os_str().is_empty())
    {
        refuse_run_dir(dir, "tune-energy --out")?;
    }
    let lqr = Lqr::design(&config.env, &config.lqr)?;
    let mut tune = TuneConfig {
        seed,
        samples,
        refine,
        ..TuneConfig::default()
    };
    if from_config {
        tune.start = config.energy.clone();
    }
    let result = tune::tune(
        &lqr,
        &config.env,
        &config.eval,
        &config.criterion,
        &tune,
        |i, _, s, improved| {
            if improved {
                stderr_line(&format!(
                    "candidate {i}: map {:.2}%, 100 states {:.1}% balanced, return {:.2}",
                    100.0 * s.map_fraction,
                    100.0 * s.balanced_fraction,
                    s.mean_return
                ));
            }
        },
    );
    #[derive(Serialize)]
    struct Section<'a> {
        energy: &'a crate::control::EnergyConfig,
    }
    let text = toml::to_string(&Section {
        energy: &result.best,
    })?;
    stdout_line(&text)?;
    stderr_line(&format!(
        "best of {} candidates: map {:.2}% ({}), 100 states {:.1}% balanced",
        result.evaluated,
        100.0 * result.score.map_fraction,
        config.criterion.describe(),
        100.0 * result.score.balanced_fraction
    ));
    if let Some(path) = out {
        crate::io::write_atomic(path, text.as_bytes())?;
    }
    Ok(())
}
