//! What every training run shares: the run directory, the metrics log (CSV, and JSON lines on
//! request), the progress bar, and checkpoints (atomic safetensors files with the RNG state).
//! Algo layer, shared machinery: imports `eval`, `control`, `env`, `report`, `nn` and ground; no
//! algorithm.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::{Deserialize, Serialize};

use crate::io::{read_json, write_atomic, write_json};
use crate::nn::TensorStore;
use crate::rng::Rng;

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
}

impl RunInfo {
    pub fn path(dir: &Path) -> PathBuf {
        dir.join("run.json")
    }
    pub fn write(&self, dir: &Path) -> Result<()> {
        write_json(&Self::path(dir), self)
    }
    pub fn read(dir: &Path) -> Result<Self> {
        read_json(&Self::path(dir))
            .with_context(|| format!("{} is not a run directory", dir.display()))
    }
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
                "checkpoint metrics have shape {shape:?} for {} columns",
                columns.len()
            );
        }
        let flat: Vec<f64> = store.get("metrics", &shape)?;
        let rows = flat.chunks(columns.len()).map(<[f64]>::to_vec).collect();
        Ok(Self { columns, rows })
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

/// The checkpoint file of a run directory.
pub fn checkpoint_path(dir: &Path) -> PathBuf {
    dir.join("checkpoint.safetensors")
}

/// Live progress: a bar on a terminal, JSON lines on request, nothing otherwise.
pub struct Progress {
    bar: Option<ProgressBar>,
    json: bool,
    start: Instant,
    /// Wall time already spent before a resume.
    offset: f64,
    total: usize,
    last_json: usize,
}

impl Progress {
    pub fn new(opts: &RunOptions, done: usize, elapsed_before: f64) -> Self {
        let bar = (opts.progress_bar && !opts.progress_json).then(|| {
            let bar = ProgressBar::with_draw_target(
                Some(opts.total_steps as u64),
                ProgressDrawTarget::stderr_with_hz(4),
            );
            let style = ProgressStyle::with_template(
                "{bar:30} {human_pos}/{human_len} steps | {rate} | ETA {eta} | {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .with_key(
                "rate",
                |state: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                    let _ = write!(w, "{:.0} steps/s", state.per_sec());
                },
            );
            bar.set_style(style);
            bar.set_position(done as u64);
            bar
        });
        Self {
            bar,
            json: opts.progress_json,
            start: Instant::now(),
            offset: elapsed_before,
            total: opts.total_steps,
            last_json: done,
        }
    }

    /// Wall time of the run, including the part before a resume.
    pub fn elapsed(&self) -> f64 {
        self.offset + self.start.elapsed().as_secs_f64()
    }

    pub fn update(&mut self, steps: usize, message: &str) {
        if let Some(bar) = &self.bar {
            bar.set_position(steps as u64);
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
            println!("{line}");
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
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
