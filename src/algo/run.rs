//! What every training run shares: the run directory, the metrics log (CSV, and JSON lines on
//! request), the progress bar, and checkpoints (atomic safetensors files with the RNG state).
//! Algo layer, shared machinery: imports `eval`, `control`, `env`, `report`, `nn` and ground; no
//! algorithm.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicI32, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use indicatif::{
    HumanCount, HumanDuration, ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle,
};
use serde::{Deserialize, Serialize};

use crate::io::{read_json, stdout_line, write_atomic, write_json};
use crate::nn::TensorStore;
use crate::rng::Rng;

/// The largest step budget of a run: 5,000 times the paper's 2e6 (weeks of training). Above
/// it a typo (`--steps 1e20`) would train for ever.
pub const MAX_TRAIN_STEPS: f64 = 1e10;

/// How a run is driven (the CLI's flags), as opposed to what it learns (the config).
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub out: PathBuf,
    pub seed: u64,
    pub total_steps: usize,
    /// Environment steps between checkpoints (taken at the next episode boundary).
    pub checkpoint_every: usize,
    /// Also write `metrics.jsonl`.
    pub jsonl: bool,
    /// Print progress as JSON lines on stdout instead of a progress bar.
    pub progress_json: bool,
    /// Show a progress bar (on a terminal).
    pub progress_bar: bool,
    /// Also write a TensorBoard event file of the metrics.
    pub tensorboard: bool,
}

/// `run.json`: what `ssac train --resume` and `ssac eval RUN_DIR` need to rebuild the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    pub algo: String,
    pub env: String,
    pub seed: u64,
    pub total_steps: usize,
    pub checkpoint_every: usize,
    pub jsonl: bool,
    pub version: String,
    /// The run writes a TensorBoard event file (`--tensorboard`); absent means no.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub tensorboard: bool,
}

impl RunInfo {
    pub fn path(dir: &Path) -> PathBuf {
        dir.join("run.json")
    }
    pub fn write(&self, dir: &Path) -> Result<()> {
        write_json(&Self::path(dir), self)
    }
    /// Reads and checks `dir/run.json` (a hand-edited file is refused with the field named,
    /// rather than crashing a resume later).
    pub fn read(dir: &Path) -> Result<Self> {
        let path = Self::path(dir);
        let info: Self = read_json(&path)
            .with_context(|| format!("{} is not a run directory", dir.display()))?;
        info.validate()
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(info)
    }

    /// Range checks of the fields a resume relies on.
    pub fn validate(&self) -> Result<(), String> {
        if self.checkpoint_every == 0 {
            return Err("checkpoint_every = 0, expected at least 1".into());
        }
        if self.total_steps == 0 || self.total_steps as f64 > MAX_TRAIN_STEPS {
            return Err(format!(
                "total_steps = {}, expected 1 to {MAX_TRAIN_STEPS:e}",
                self.total_steps
            ));
        }
        Ok(())
    }
}

/// The lock file of a directory a command writes into (it stays behind; the OS lock on it is
/// what counts).
pub const LOCK_FILE: &str = ".lock";

/// An exclusive OS file lock on a directory, held for as long as a command writes into it
/// (`train`, `eval RUN_DIR`, `reproduce`, and the commands with an `--out` directory). The OS
/// releases it when the process ends however it ends, SIGKILL included, so a lock never
/// outlives its holder and a killed run can be resumed at once.
#[derive(Debug)]
pub struct DirLock {
    _file: std::fs::File,
}

impl DirLock {
    /// Locks `dir` (created if needed), or says which process holds it.
    pub fn acquire(dir: &Path) -> Result<Self> {
        use std::fs::{File, OpenOptions, TryLockError};
        use std::io::{Read, Seek, Write};
        crate::io::create_dir(dir)?;
        let path = dir.join(LOCK_FILE);
        let mut file: File = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .with_context(|| format!("opening the lock file {}", path.display()))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = holder.trim();
                let who = if holder.is_empty() {
                    "another ssac process".to_string()
                } else {
                    format!("another ssac process (pid {holder})")
                };
                bail!(
                    "{} is in use: {who} is writing into it (it holds the lock on {}). Wait                      for it to finish or stop it; a second writer would mix two runs",
                    dir.display(),
                    path.display()
                );
            }
            Err(TryLockError::Error(e)) if e.kind() == std::io::ErrorKind::Unsupported => {
                // Some network file systems have no locks: go on unprotected, but say so.
                crate::io::stderr_line(&format!(
                    "warning: cannot lock {} ({e}); make sure no other ssac process writes                      into {}",
                    path.display(),
                    dir.display()
                ));
            }
            Err(TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("locking {}", path.display()));
            }
        }
        // The holder's pid, for the message a second writer gets (best effort).
        let _ = file.set_len(0);
        let _ = file.rewind();
        let _ = write!(file, "{}", std::process::id());
        Ok(Self { _file: file })
    }
}

/// Refuses to let a command that is not a training run's own (`balance-map`, `trajectory`,
/// `eval --controller`, `reproduce`, `tune-energy`) write into a run directory: it would
/// replace the run's `config.toml` or outputs, and a later `--resume` would train on with them.
pub fn refuse_run_dir(dir: &Path, command: &str) -> Result<()> {
    if RunInfo::path(dir).exists() {
        bail!(
            "{} is a training run directory (it holds run.json): `ssac {command}` would              overwrite the run's config.toml and outputs. Choose another --out; the run's own              evaluation is `ssac eval {}`",
            dir.display(),
            dir.display()
        );
    }
    Ok(())
}

/// Per-episode rows of named numeric columns; NaN is written as an empty cell (CSV) or null
/// (JSON). Kept in memory and in checkpoints, so a resumed run rewrites exactly the rows an
/// uninterrupted run would have.
#[derive(Clone, Debug, PartialEq)]
pub struct Metrics {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

/// Column that differs between identical runs (excluded from reproducibility checks).
pub const WALL_TIME: &str = "wall_time_s";

impl Metrics {
    pub fn new(columns: &[&str]) -> Self {
        Self {
            columns: columns.iter().map(|c| c.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    pub fn push(&mut self, row: Vec<f64>) {
        debug_assert_eq!(row.len(), self.columns.len());
        self.rows.push(row);
    }

    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.columns.iter().position(|c| c == name)?;
        Some(self.rows.iter().map(|r| r[i]).collect())
    }

    pub fn to_csv(&self) -> String {
        let mut s = self.columns.join(",");
        s.push('\n');
        for row in &self.rows {
            let cells: Vec<String> = row
                .iter()
                .map(|v| {
                    if v.is_nan() {
                        String::new()
                    } else {
                        v.to_string()
                    }
                })
                .collect();
            s.push_str(&cells.join(","));
            s.push('\n');
        }
        s
    }

    pub fn to_jsonl(&self) -> String {
        let mut s = String::new();
        for row in &self.rows {
            let obj: serde_json::Map<String, serde_json::Value> = self
                .columns
                .iter()
                .zip(row)
                .map(|(c, &v)| {
                    let val = serde_json::Number::from_f64(v)
                        .map_or(serde_json::Value::Null, serde_json::Value::Number);
                    (c.clone(), val)
                })
                .collect();
            s.push_str(&serde_json::Value::Object(obj).to_string());
            s.push('\n');
        }
        s
    }

    pub fn write(&self, dir: &Path, jsonl: bool) -> Result<()> {
        write_atomic(&dir.join("metrics.csv"), self.to_csv().as_bytes())?;
        if jsonl {
            write_atomic(&dir.join("metrics.jsonl"), self.to_jsonl().as_bytes())?;
        }
        Ok(())
    }

    /// Writes the metrics files `opts` asks for: `metrics.csv`, `metrics.jsonl`, and the
    /// TensorBoard event file (its wall times count from the run's start, the modification
    /// time of `run.json`, which a resume does not rewrite).
    pub fn write_outputs(&self, opts: &RunOptions) -> Result<()> {
        self.write(&opts.out, opts.jsonl)?;
        if opts.tensorboard {
            let start = std::fs::metadata(RunInfo::path(&opts.out))
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                .map_or(0.0, |d| d.as_secs() as f64);
            crate::io::tensorboard::write_metrics(
                &opts.out,
                &self.columns,
                &self.rows,
                "env_steps",
                WALL_TIME,
                start,
            )?;
        }
        Ok(())
    }

    pub fn save_to(&self, store: &mut TensorStore) {
        let flat: Vec<f64> = self.rows.iter().flatten().copied().collect();
        store.insert("metrics", &[self.rows.len(), self.columns.len()], &flat);
        store.set_metadata("metrics.columns", &self.columns.join(","));
    }

    pub fn load_from(store: &TensorStore) -> Result<Self> {
        let columns: Vec<String> = store
            .require_metadata("metrics.columns")?
            .split(',')
            .map(str::to_string)
            .collect();
        let shape = store
            .shape("metrics")
            .context("checkpoint has no metrics")?
            .to_vec();
        if shape.len() != 2 || shape[1] != columns.len() {
            bail!(
                "checkpoint tensor metrics has shape {shape:?}, but metrics.columns names {} \
                 columns",
                columns.len()
            );
        }
        let flat: Vec<f64> = store.get("metrics", &shape)?;
        let rows = flat.chunks(columns.len()).map(<[f64]>::to_vec).collect();
        Ok(Self { columns, rows })
    }

    /// [`Metrics::load_from`] for a loop that writes exactly `expected` columns: a checkpoint
    /// of another algorithm (or an edited one) is refused before its rows mix with new ones.
    pub fn load_expecting(store: &TensorStore, expected: &[&str]) -> Result<Self> {
        let m = Self::load_from(store)?;
        if m.columns != expected {
            bail!(
                "checkpoint metadata metrics.columns = {:?}, expected this run's {:?}",
                m.columns.join(","),
                expected.join(",")
            );
        }
        Ok(m)
    }
}

/// Saves the RNG state in a checkpoint.
pub fn save_rng(store: &mut TensorStore, name: &str, rng: &Rng) -> Result<()> {
    let state = serde_json::to_string(rng).context("serialising the RNG state")?;
    store.set_metadata(name, &state);
    Ok(())
}

pub fn load_rng(store: &TensorStore, name: &str) -> Result<Rng> {
    let text = store.require_metadata(name)?;
    serde_json::from_str(text).with_context(|| format!("checkpoint RNG state `{name}`"))
}

/// What every training loop checkpoints besides its networks and buffers, in one format
/// (`loop.counters`, `loop.wall_time`, `loop.rng`, `metrics`): its counters (the environment
/// steps first), the wall time so far, its RNG and its metrics.
pub struct LoopRecord {
    pub counters: Vec<usize>,
    pub wall_before: f64,
    pub rng: Rng,
    pub metrics: Metrics,
}

impl LoopRecord {
    /// Writes a loop's record into `store`.
    pub fn save(
        store: &mut TensorStore,
        counters: &[usize],
        wall: f64,
        rng: &Rng,
        metrics: &Metrics,
    ) -> Result<()> {
        let c: Vec<u64> = counters.iter().map(|&c| c as u64).collect();
        store.insert("loop.counters", &[c.len()], &c);
        store.insert("loop.wall_time", &[1], &[wall]);
        save_rng(store, "loop.rng", rng)?;
        metrics.save_to(store);
        Ok(())
    }

    /// Reads the record of a loop with `n` counters that writes the metrics `columns`.
    pub fn load(store: &TensorStore, n: usize, columns: &[&str]) -> Result<Self> {
        let c: Vec<u64> = store.get("loop.counters", &[n])?;
        let counters = c
            .iter()
            .map(|&c| usize::try_from(c))
            .collect::<Result<_, _>>()
            .context("checkpoint tensor loop.counters: a count beyond this machine's range")?;
        let wall: Vec<f64> = store.get("loop.wall_time", &[1])?;
        Ok(Self {
            counters,
            wall_before: wall[0],
            rng: load_rng(store, "loop.rng")?,
            metrics: Metrics::load_expecting(store, columns)?,
        })
    }
}

/// The checkpoint file of a run directory.
pub fn checkpoint_path(dir: &Path) -> PathBuf {
    dir.join("checkpoint.safetensors")
}

/// Live progress: a bar on a terminal, JSON lines on request, nothing otherwise.
///
/// A run may have phases (SSAC: gate data, gate pre-training, SSAC); the bar covers one
/// phase's steps, and its rate and ETA count only the steps made since this process opened
/// the phase, so steps from an earlier phase or a checkpoint are not mistaken for speed.
pub struct Progress {
    bar: Option<ProgressBar>,
    json: bool,
    start: Instant,
    /// Wall time already spent before a resume.
    offset: f64,
    total: usize,
    last_json: usize,
    /// The environment step at which this phase began (0 for a single-phase run).
    phase_start: usize,
}

/// Steps per second and the time left, from the steps made since the bar opened. `None`
/// while there is too little to measure (under a second, or no step yet).
pub fn rate_and_eta(
    steps_since_open: u64,
    elapsed: Duration,
    remaining: u64,
) -> Option<(f64, Duration)> {
    let secs = elapsed.as_secs_f64();
    if steps_since_open == 0 || secs < 1.0 {
        return None;
    }
    let rate = steps_since_open as f64 / secs;
    Some((rate, Duration::from_secs_f64(remaining as f64 / rate)))
}

/// The bar's label: `phase i/n NAME` for a phase of several, the name alone otherwise.
pub fn phase_label(index: usize, count: usize, name: &str) -> String {
    if count > 1 {
        format!("phase {index}/{count} {name}")
    } else {
        name.to_string()
    }
}

impl Progress {
    /// A single-phase run from step `done` (more than 0 after a resume) to `opts.total_steps`.
    pub fn new(opts: &RunOptions, done: usize, elapsed_before: f64) -> Self {
        Self::phase(opts, "training", 0, done, elapsed_before)
    }

    /// The phase of a run that covers environment steps `phase_start..opts.total_steps`,
    /// continuing at `done`; `label` is shown in front of the bar (e.g. `phase 3/3 SSAC`).
    pub fn phase(
        opts: &RunOptions,
        label: &str,
        phase_start: usize,
        done: usize,
        elapsed_before: f64,
    ) -> Self {
        let bar =
            (opts.progress_bar && !opts.progress_json).then(|| {
                let len = opts.total_steps.saturating_sub(phase_start) as u64;
                let base = done.saturating_sub(phase_start) as u64;
                let bar =
                    ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr_with_hz(4))
                        .with_position(base)
                        .with_prefix(label.to_string());
                let style = ProgressStyle::with_template(
                "{prefix} {bar:30} {human_pos}/{human_len} steps | {speed} | ETA {left} | {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .with_key("speed", move |s: &ProgressState, w: &mut dyn std::fmt::Write| {
                let _ = match rate_and_eta(s.pos().saturating_sub(base), s.elapsed(), 0) {
                    Some((rate, _)) => write!(w, "{} steps/s", HumanCount(rate.round() as u64)),
                    None => write!(w, "measuring"),
                };
            })
            .with_key("left", move |s: &ProgressState, w: &mut dyn std::fmt::Write| {
                let remaining = s.len().unwrap_or(0).saturating_sub(s.pos());
                let _ = match rate_and_eta(s.pos().saturating_sub(base), s.elapsed(), remaining) {
                    Some((_, eta)) => write!(w, "{}", HumanDuration(eta)),
                    None => write!(w, "-"),
                };
            });
                bar.set_style(style);
                bar
            });
        Self {
            bar,
            json: opts.progress_json,
            start: Instant::now(),
            offset: elapsed_before,
            total: opts.total_steps,
            last_json: done,
            phase_start,
        }
    }

    /// A phase without steps to count (SSAC's gate data and pre-training): a spinner with the
    /// label and the elapsed time, left on screen with `done` when it ends.
    pub fn spinner(opts: &RunOptions, label: &str) -> Option<ProgressBar> {
        (opts.progress_bar && !opts.progress_json).then(|| {
            let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr_with_hz(4));
            let style = ProgressStyle::with_template("{spinner} {msg} ({elapsed})")
                .unwrap_or_else(|_| ProgressStyle::default_spinner());
            bar.set_style(style);
            bar.set_message(label.to_string());
            bar.enable_steady_tick(Duration::from_millis(200));
            bar
        })
    }

    /// Wall time of the run, including the part before a resume.
    pub fn elapsed(&self) -> f64 {
        self.offset + self.start.elapsed().as_secs_f64()
    }

    pub fn update(&mut self, steps: usize, message: &str) {
        if let Some(bar) = &self.bar {
            bar.set_position(steps.saturating_sub(self.phase_start) as u64);
            bar.set_message(message.to_string());
        }
        if self.json && (steps >= self.last_json + self.total / 100 || steps >= self.total) {
            self.last_json = steps;
            let line = serde_json::json!({
                "env_steps": steps,
                "total_steps": self.total,
                "wall_time_s": self.elapsed(),
                "status": message,
            });
            let _ = stdout_line(&line.to_string());
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// The signal (SIGINT or SIGTERM) that asked this process to stop; 0 while none has.
static STOP: AtomicI32 = AtomicI32::new(0);

/// Ctrl-C (SIGINT) and SIGTERM ask a training run to stop cleanly: the loop finishes the
/// current episode (an on-policy run: the current rollout), writes a checkpoint and returns
/// [`Interrupted`], whose exit code is the shell's 128 + signal (130, 143). A second signal
/// ends the process at once with that code, as without this handler.
///
/// The handler is installed once per process and the stop request is cleared on every call,
/// so a process that trains several runs in turn (the Python bindings' `ssac.train`) starts
/// each one afresh.
pub fn catch_stop_signals() -> Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    static INSTALLED: std::sync::OnceLock<std::result::Result<(), String>> =
        std::sync::OnceLock::new();
    STOP.store(0, Ordering::SeqCst);
    let installed = INSTALLED.get_or_init(|| {
        let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])
            .map_err(|e| format!("installing the SIGINT/SIGTERM handler: {e}"))?;
        std::thread::spawn(move || {
            for signal in signals.forever() {
                let name = signal_name(signal);
                if STOP.swap(signal, Ordering::SeqCst) != 0 {
                    crate::io::stderr_line(&format!("{name} again: stopping at once"));
                    std::process::exit(128 + signal);
                }
                crate::io::stderr_line(&format!(
                    "{name}: finishing the current episode, then writing a checkpoint (send it \
                     again to stop at once)"
                ));
            }
        });
        Ok(())
    });
    installed.clone().map_err(anyhow::Error::msg)
}

fn signal_name(signal: i32) -> &'static str {
    match signal {
        signal_hook::consts::SIGINT => "SIGINT (Ctrl-C)",
        signal_hook::consts::SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}

/// The signal that asked the run to stop, if one has (see [`catch_stop_signals`]).
pub fn stop_requested() -> Option<i32> {
    match STOP.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// A training run stopped by a signal after writing its checkpoint. `main` turns it into
/// the exit code 128 + signal.
#[derive(Debug, thiserror::Error)]
#[error(
    "stopped by {} at environment step {steps} of {total}; the checkpoint is written. \
     Continue the run with `ssac train --resume {}`",
    signal_name(*signal),
    dir.display()
)]
pub struct Interrupted {
    pub signal: i32,
    pub steps: usize,
    pub total: usize,
    pub dir: PathBuf,
}

/// A command other than a training run stopped by a signal after its runs checkpointed
/// (`reproduce`); `main` turns it into the exit code 128 + signal.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", signal_name(*signal))]
pub struct Stopped {
    pub signal: i32,
    pub message: String,
}

impl Stopped {
    pub fn exit_code(&self) -> i32 {
        128 + self.signal
    }
}

impl Interrupted {
    /// The exit code a shell gives a process killed by the signal.
    pub fn exit_code(&self) -> i32 {
        128 + self.signal
    }
}

/// The loops' stop point (called at an episode or rollout boundary, after any checkpoint):
/// `Err(Interrupted)` once a stop was requested; the loop checkpoints first.
pub fn interrupted(opts: &RunOptions, steps: usize) -> Result<()> {
    match stop_requested() {
        None => Ok(()),
        Some(signal) => Err(Interrupted {
            signal,
            steps,
            total: opts.total_steps,
            dir: opts.out.clone(),
        }
        .into()),
    }
}

/// Mean of the last `n` values (NaN if none).
pub fn recent_mean(values: &[f64], n: usize) -> f64 {
    let tail = &values[values.len().saturating_sub(n)..];
    if tail.is_empty() {
        f64::NAN
    } else {
        tail.iter().sum::<f64>() / tail.len() as f64
    }
}

/// Stops a run on a NaN or infinite loss, naming the loss; the last checkpoint stays.
pub fn check_finite(name: &str, value: f64, steps: usize) -> Result<()> {
    if value.is_finite() {
        return Ok(());
    }
    bail!(
        "{name} became {value} at environment step {steps}: stopping. The last good checkpoint \
         is kept; lower the learning rate or check the configuration, then resume with \
         `ssac train --resume`"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_counts_only_the_steps_made_since_the_bar_opened() {
        // A resumed SSAC run at 1.2e6 of 2e6 steps (phase from 1e6): the bar opens at 2e5 of
        // 1e6. Nothing is measured until a second has passed, however far the position is.
        assert_eq!(rate_and_eta(0, Duration::from_secs(5), 800_000), None);
        assert_eq!(
            rate_and_eta(5_000, Duration::from_millis(300), 795_000),
            None
        );
        // 40,000 steps in 10 s: 4,000 steps/s, 760,000 left = 190 s.
        let (rate, eta) = rate_and_eta(40_000, Duration::from_secs(10), 760_000).unwrap();
        assert_eq!(rate, 4_000.0);
        assert_eq!(eta, Duration::from_secs(190));
    }

    #[test]
    fn phases_are_labelled_with_their_number() {
        assert_eq!(phase_label(1, 3, "gate data"), "phase 1/3 gate data");
        assert_eq!(phase_label(3, 3, "SSAC"), "phase 3/3 SSAC");
        assert_eq!(phase_label(1, 1, "training"), "training");
    }
}
