//! `ssac reproduce`: the paper's Table I from one command — every algorithm, several seeds, in
//! parallel over the cores, resumable, shardable (the table itself and `--collect`:
//! `table.rs`).
//! CLI layer (the top): may import every other module.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command as Process, Stdio};
use std::sync::Mutex;

use anyhow::{Context, Result, bail};
use clap::Args;

use super::table::{TABLE1, collect};
use crate::algo::run::{
    DirLock, RunInfo, Stopped, catch_stop_signals, checkpoint_path, refuse_run_dir, stop_requested,
};
use crate::algo::task::EnvKind;
use crate::cli::chain_run;
use crate::cli::registry::Algo;
use crate::config::Config;
use crate::io::{create_dir, stderr_line};

#[derive(Args, Debug)]
pub struct ReproduceArgs {
    /// Seeds per algorithm (0, 1, ...).
    #[arg(long, default_value_t = 4)]
    pub seeds: u64,
    /// Environment steps per run (default: each preset's total_steps, 2e6 for Table I).
    #[arg(long)]
    pub steps: Option<f64>,
    /// Algorithms, comma-separated (default: Table I's six). The LQR-only and energy-based
    /// rows are always added.
    #[arg(long, value_delimiter = ',')]
    pub algos: Option<Vec<String>>,
    /// Environment: `pendulum` runs the validation protocol
    /// (docs/algorithms.md#pendulum-validation: each algorithm's Pendulum-v1 preset; no controller
    /// rows).
    /// A chain system (a built-in name or FILE.toml) runs SSAC and SAC alone (`sac-paper`) by
    /// default, plus the system's LQR row.
    #[arg(long, default_value = "acrobot")]
    pub env: String,
    /// Runs in parallel (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// A small smoke budget (2 seeds, 20k steps, a small gate dataset) to check the pipeline.
    #[arg(long)]
    pub quick: bool,
    /// Run only shard i of n (runs k with k % n == i), e.g. --shard 3/8 for a job array.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Only build the table and figures from the run directories under these outputs.
    #[arg(long, num_args = 1.., value_name = "DIR")]
    pub collect: Option<Vec<PathBuf>>,
    /// Output directory (`runs/<algo>/seed<k>`, table.md, table.json, figures).
    #[arg(long)]
    pub out: PathBuf,
    /// Report each run's progress as JSON lines (the runs' own, prefixed with the run).
    #[arg(long)]
    pub progress_json: bool,
    /// Every new run also writes a TensorBoard event file (`tensorboard --logdir OUT/runs`).
    #[arg(long)]
    pub tensorboard: bool,
}

/// One training run of the grid.
#[derive(Clone, Debug)]
struct Job {
    algo: String,
    seed: u64,
    dir: PathBuf,
}

fn parse_shard(text: &str) -> Result<(usize, usize)> {
    let parse = || -> Option<(usize, usize)> {
        let (i, n) = text.split_once('/')?;
        Some((i.trim().parse().ok()?, n.trim().parse().ok()?))
    };
    match parse() {
        Some((i, n)) if n > 0 && i < n => Ok((i, n)),
        _ => bail!("--shard {text}: expected I/N with 0 <= I < N, e.g. --shard 0/4"),
    }
}

/// Bounds on the grid (far above any real use; they stop a typo from starting thousands of
/// processes).
const MAX_SEEDS: u64 = 1000;
const MAX_JOBS: usize = 1024;

/// Overrides that make `--quick` small for every algorithm.
const QUICK_SETS: &[&str] = &[
    "ssac.gate.data_steps=20000",
    "ssac.gate.test_states=1000",
    "ssac.gate.update_every=5000",
    "ssac.sac.learning_starts=2000",
    "sac.learning_starts=1000",
    "ssac_chain.gate.data_steps=20000",
    "ssac_chain.gate.test_states=1000",
    "ssac_chain.gate.update_every=5000",
    "ssac_chain.sac.learning_starts=2000",
    "sac_paper.learning_starts=1000",
];

pub fn reproduce(global: &super::GlobalArgs, args: &ReproduceArgs) -> Result<()> {
    let config_file = global.config.as_deref();
    let preset = global.preset.as_deref();
    refuse_run_dir(&args.out, "reproduce")?;
    if let Some(dirs) = &args.collect {
        let _lock = DirLock::acquire(&args.out)?;
        return collect(dirs, &args.out);
    }
    let mut sets = global.set.clone();
    let (seeds, steps) = if args.quick {
        sets.extend(QUICK_SETS.iter().map(|s| s.to_string()));
        (args.seeds.min(2), Some(args.steps.unwrap_or(30_000.0)))
    } else {
        (args.seeds, args.steps)
    };
    // A chain system: env.* keys describe it (each run applies them), the rest the learners.
    let system = chain_run::train_system(&args.env, &sets)?;
    let env = match &system {
        Some(_) => EnvKind::Chain,
        None => EnvKind::from_name(&args.env).with_context(|| format!("--env {}", args.env))?,
    };
    let env_name = system
        .as_ref()
        .map_or(env.name().to_string(), |s| s.name().to_string());
    let config_sets: Vec<String> = match system {
        Some(_) => chain_run::split_env_keys(&sets).1,
        None => sets.clone(),
    };
    // Validate the configuration and the algorithms once, before anything runs.
    let config = Config::load_preset(preset, config_file, &config_sets)?;
    let algos: Vec<String> = args.algos.clone().unwrap_or_else(|| match env {
        EnvKind::Chain => vec!["ssac".into(), "sac-paper".into()],
        _ => TABLE1
            .iter()
            .filter(|a| env == EnvKind::Acrobot || **a != "ssac")
            .map(|s| s.to_string())
            .collect(),
    });
    for a in &algos {
        let Some(algo) = Algo::from_name(a) else {
            bail!("--algos: unknown algorithm `{a}`");
        };
        algo.default_steps(env, &config)?;
    }
    if seeds == 0 {
        bail!("--seeds 0: expected at least one seed");
    }
    if seeds > MAX_SEEDS {
        bail!("--seeds {seeds}: at most {MAX_SEEDS}");
    }
    match args.jobs {
        Some(0) => bail!("--jobs 0: expected at least 1 run in parallel"),
        Some(j) if j > MAX_JOBS => bail!("--jobs {j}: at most {MAX_JOBS} runs in parallel"),
        _ => {}
    }
    let steps = steps.map(super::train::parse_steps).transpose()?;
    let _lock = DirLock::acquire(&args.out)?;
    let mut jobs: Vec<Job> = Vec::new();
    for a in &algos {
        for seed in 0..seeds {
            jobs.push(Job {
                algo: a.clone(),
                seed,
                dir: args.out.join("runs").join(a).join(format!("seed{seed}")),
            });
        }
    }
    // Runs already in --out are resumed or kept: only if they were made under this same
    // configuration, or the table would silently mix two.
    same_config_as_before(&args.out.join("config.toml"), &config)?;
    for job in &jobs {
        if RunInfo::path(&job.dir).exists() {
            same_config_as_before(&job.dir.join("config.toml"), &config)?;
            same_run_as_before(job, (env, &env_name), steps, &config)?;
        }
    }
    config.write_to(&args.out)?;
    if let Some(shard) = &args.shard {
        let (i, n) = parse_shard(shard)?;
        jobs = jobs
            .into_iter()
            .enumerate()
            .filter(|(k, _)| k % n == i)
            .map(|(_, j)| j)
            .collect();
    }
    let workers = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    stderr_line(&format!(
        "reproduce: {} runs ({} algorithms x {} seeds{}) on {} workers into {}",
        jobs.len(),
        algos.len(),
        seeds,
        args.shard
            .as_ref()
            .map_or(String::new(), |s| format!(", shard {s}")),
        workers,
        args.out.display()
    ));
    let exe = std::env::current_exe().context("locating the ssac executable")?;
    // Ctrl-C and SIGTERM reach this process alone (the runs have their own process group):
    // it forwards the signal once to every running run, which checkpoints and exits, starts
    // no new run, and exits 130 / 143 itself.
    catch_stop_signals()?;
    let queue = Mutex::new(jobs.into_iter());
    let failures = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                loop {
                    let job = match queue.lock() {
                        Ok(mut q) => q.next(),
                        Err(_) => None,
                    };
                    let Some(job) = job else { break };
                    if stop_requested().is_some() {
                        break;
                    }
                    if let Err(e) = run_job(&exe, &job, (preset, config_file), &sets, steps, args) {
                        stderr_line(&format!(
                            "reproduce: {} seed {} failed: {e:#}",
                            job.algo, job.seed
                        ));
                        if let Ok(mut f) = failures.lock() {
                            f.push(format!("{} seed {}: {e:#}", job.algo, job.seed));
                        }
                    }
                }
            });
        }
    });
    if let Some(signal) = stop_requested() {
        return Err(Stopped {
            signal,
            message: "reproduce stopped: every run it had started wrote a checkpoint; run \
                      the same command again to continue"
                .into(),
        }
        .into());
    }
    // The model-free rows are trained; the controller rows are evaluated once (a chain
    // system's LQR with its env.* and eval.* keys).
    let controllers: &[&str] = match env {
        EnvKind::Acrobot => &["lqr", "energy"],
        EnvKind::Chain => &["lqr"],
        EnvKind::Pendulum => &[],
    };
    if args.shard.as_deref().is_none_or(|s| s.starts_with("0/")) {
        for &controller in controllers {
            let dir = args.out.join("runs").join(controller).join("seed0");
            if dir.join("eval.json").exists() {
                continue;
            }
            let mut cmd = Process::new(&exe);
            if env == EnvKind::Chain {
                let keep = |kv: &&String| {
                    let kv = kv.trim_start();
                    kv.starts_with("env.") || kv.starts_with("eval.")
                };
                for s in sets.iter().filter(keep) {
                    cmd.arg("--set").arg(s);
                }
                cmd.args(["eval", "--env", &args.env]);
            } else {
                add_config_args(&mut cmd, preset, config_file, &sets);
                cmd.arg("eval");
            }
            let status = cmd
                .args(["--controller", controller, "--out"])
                .arg(&dir)
                .stdout(Stdio::null())
                .status()
                .with_context(|| format!("running the {controller} evaluation"))?;
            if !status.success() {
                stderr_line(&format!("reproduce: the {controller} evaluation failed"));
            }
        }
    }
    let failures = failures.into_inner().unwrap_or_default();
    collect(std::slice::from_ref(&args.out), &args.out)?;
    if !failures.is_empty() {
        bail!(
            "{} run(s) failed (the table holds the others; run the same command again to \
             retry them):\n  {}",
            failures.len(),
            failures.join("\n  ")
        );
    }
    Ok(())
}

/// Refuses when `path` (a `config.toml` an earlier `reproduce` wrote) differs from `config`,
/// naming every differing key. A missing file is fine (nothing to mix with).
fn same_config_as_before(path: &Path, config: &Config) -> Result<()> {
    if !path.exists() {
        return Ok(());
    }
    let before = Config::load(Some(path), &[])
        .with_context(|| format!("{} (written by an earlier run)", path.display()))?;
    let (mut old, mut new) = (BTreeMap::new(), BTreeMap::new());
    flatten("", &toml::Value::try_from(&before)?, &mut old);
    flatten("", &toml::Value::try_from(config)?, &mut new);
    let differing: Vec<String> = new
        .iter()
        .filter(|(k, v)| old.get(*k) != Some(*v))
        .map(|(k, v)| {
            let was = old.get(k).map_or("unset", String::as_str);
            format!("{k} = {v} now, {was} there")
        })
        .collect();
    if differing.is_empty() {
        return Ok(());
    }
    bail!(
        "{} was made under another configuration; reusing its runs would mix two. Differing \
         keys: {}. Use another --out, or the same --preset/--config/--set (and --quick) as \
         before",
        path.display(),
        differing.join("; ")
    )
}

/// Refuses when an existing run of the grid was made with another algorithm, environment,
/// seed or step budget.
fn same_run_as_before(
    job: &Job,
    (env, env_name): (EnvKind, &str),
    steps: Option<usize>,
    config: &Config,
) -> Result<()> {
    let info = RunInfo::read(&job.dir)?;
    let algo = Algo::from_name(&job.algo).with_context(|| format!("unknown algo {}", job.algo))?;
    let total = match steps {
        Some(s) => s,
        None => algo.default_steps(env, config)?,
    };
    let mut differing = Vec::new();
    if info.algo != algo.name() {
        differing.push(format!("algo = {} now, {} there", algo.name(), info.algo));
    }
    if info.env != env_name {
        differing.push(format!("env = {env_name} now, {} there", info.env));
    }
    if info.seed != job.seed {
        differing.push(format!("seed = {} now, {} there", job.seed, info.seed));
    }
    if info.total_steps != total {
        differing.push(format!("steps = {total} now, {} there", info.total_steps));
    }
    if differing.is_empty() {
        return Ok(());
    }
    bail!(
        "{} was made with other settings; reusing it would mix two. Differing: {}. Use \
         another --out, or the same --steps/--env/--quick as before",
        RunInfo::path(&job.dir).display(),
        differing.join("; ")
    )
}

/// `section.key` -> value text for every leaf of a TOML tree.
fn flatten(prefix: &str, value: &toml::Value, out: &mut BTreeMap<String, String>) {
    match value {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, v, out);
            }
        }
        leaf => {
            out.insert(prefix.to_string(), leaf.to_string());
        }
    }
}

fn add_config_args(
    cmd: &mut Process,
    preset: Option<&str>,
    config_file: Option<&Path>,
    sets: &[String],
) {
    if let Some(p) = preset {
        cmd.arg("--preset").arg(p);
    }
    if let Some(f) = config_file {
        cmd.arg("--config").arg(f);
    }
    for s in sets {
        cmd.arg("--set").arg(s);
    }
}

/// Runs (or resumes, or skips) one training run as a child process.
fn run_job(
    exe: &Path,
    job: &Job,
    (preset, config_file): (Option<&str>, Option<&Path>),
    sets: &[String],
    steps: Option<usize>,
    args: &ReproduceArgs,
) -> Result<()> {
    if job.dir.join("eval.json").exists() {
        stderr_line(&format!(
            "reproduce: {} seed {} done, skipped",
            job.algo, job.seed
        ));
        return Ok(());
    }
    let mut cmd = Process::new(exe);
    if checkpoint_path(&job.dir).exists() && RunInfo::path(&job.dir).exists() {
        stderr_line(&format!(
            "reproduce: {} seed {} resumed",
            job.algo, job.seed
        ));
        cmd.args(["train", "--resume"]).arg(&job.dir);
    } else {
        if job.dir.exists() {
            // Started but never checkpointed: nothing to keep.
            std::fs::remove_dir_all(&job.dir)
                .with_context(|| format!("clearing {}", job.dir.display()))?;
        }
        stderr_line(&format!(
            "reproduce: {} seed {} started",
            job.algo, job.seed
        ));
        add_config_args(&mut cmd, preset, config_file, sets);
        cmd.args([
            "train",
            "--algo",
            &job.algo,
            "--seed",
            &job.seed.to_string(),
        ])
        .args(["--env", &args.env, "--out"])
        .arg(&job.dir);
        if let Some(s) = steps {
            cmd.args(["--steps", &s.to_string()]);
        }
        if args.tensorboard {
            cmd.arg("--tensorboard");
        }
    }
    cmd.arg("--progress-json");
    if !args.progress_json {
        cmd.stdout(Stdio::null());
    }
    let log = job.dir.with_extension("log");
    if let Some(parent) = log.parent() {
        create_dir(parent)?;
    }
    let stderr = std::fs::File::create(&log)
        .with_context(|| format!("creating the run log {}", log.display()))?;
    let status = run_forwarding_signals(cmd.stderr(stderr))
        .with_context(|| format!("running {}", exe.display()))?;
    if stop_requested().is_some() {
        stderr_line(&format!(
            "reproduce: {} seed {} stopped ({status}); its checkpoint is in {}",
            job.algo,
            job.seed,
            job.dir.display()
        ));
        return Ok(());
    }
    if !status.success() {
        bail!("exit status {status}; see {}", log.display());
    }
    stderr_line(&format!(
        "reproduce: {} seed {} finished",
        job.algo, job.seed
    ));
    Ok(())
}

/// Runs `cmd` in a process group of its own (so a terminal's Ctrl-C reaches only this
/// process) and, once a stop signal has come, forwards it to the child exactly once.
fn run_forwarding_signals(cmd: &mut Process) -> std::io::Result<std::process::ExitStatus> {
    use std::os::unix::process::CommandExt;
    let mut child = cmd.process_group(0).spawn()?;
    let mut forwarded = false;
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(status);
        }
        if let Some(signal) = stop_requested()
            && !forwarded
        {
            forwarded = true;
            let pid = libc::pid_t::try_from(child.id()).map_err(std::io::Error::other)?;
            // SAFETY: kill(2) on our own child's pid; no memory is involved.
            if unsafe { libc::kill(pid, signal) } != 0 {
                return Err(std::io::Error::last_os_error());
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}
