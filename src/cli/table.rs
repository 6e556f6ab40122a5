//! The tables and figures of `ssac reproduce`: Table I's rows, `--collect` building
//! `table.md`, `table.json`, the learning curves and the combined balance maps from finished
//! run directories. CLI layer (the top): may import every other module.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::Serialize;

use crate::config::Config;
use crate::eval::mean_std;
use crate::io::{create_dir, read_json, write_atomic, write_json};
use crate::report::{aggregate_runs, heatmap, learning_curves};

/// Table I's algorithms, in the paper's order.
pub const TABLE1: &[&str] = &["ssac", "sac", "ppo", "td3", "trpo", "a2c"];

/// The paper's Table I (2e6 interactions, 51-step episodes; mean ± population std over 4 seeds
/// of the last training episode's return; TD3's std corrected to 6.19, docs/deviations.md#td3-std).
pub fn paper_row(algo: &str) -> Option<(f64, f64)> {
    match algo {
        "ssac" => Some((92.12, 2.35)),
        "sac" => Some((73.01, 11.41)),
        "ppo" => Some((0.43, 8.89)),
        "td3" => Some((78.67, 6.19)),
        "trpo" => Some((17.63, 3.39)),
        "a2c" => Some((2.57, 3.63)),
        _ => None,
    }
}

/// One row of `table.json`. Key names are a contract (`algo`, `seeds`, `mean_return`,
/// `std_return`, `map_balanced_fraction`).
#[derive(Clone, Debug, Serialize)]
pub struct TableRow {
    pub algo: String,
    pub seeds: usize,
    /// Mean over seeds of each seed's final evaluation return (docs/evaluation.md#table1).
    pub mean_return: f64,
    /// Population std over seeds of those returns.
    pub std_return: f64,
    /// Mean over seeds of the balance-map fraction.
    pub map_balanced_fraction: f64,
    pub map_balanced_fraction_min: f64,
    /// Mean over seeds of the map fraction under the authors' L1 < 0.2 criterion.
    pub map_balanced_fraction_l1_0_2: f64,
    /// The paper's statistic: the last training episode's return, mean ± population std.
    pub last_episode_mean: f64,
    pub last_episode_std: f64,
    pub paper_mean: Option<f64>,
    pub paper_std: Option<f64>,
    pub env_steps: f64,
    /// Total wall time of the algorithm's runs.
    pub wall_time_s: f64,
    pub criterion: String,
    /// A chain system's runs (`reproduce --env NAME`): the system, and T(s) from its reset
    /// distribution (mean and worst seed) and from the wide reset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub system: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reset_balanced_fraction: Option<(f64, f64, f64)>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wide_reset_balanced_fraction: Option<f64>,
}

/// Reads every `runs/<algo>/seed<k>/eval.json` under the given outputs and writes
/// `table.md`, `table.json`, `learning_curves.{png,svg}` and `balance_maps/`.
pub fn collect(dirs: &[PathBuf], out: &Path) -> Result<()> {
    let mut evals: BTreeMap<String, Vec<(PathBuf, serde_json::Value)>> = BTreeMap::new();
    for dir in dirs {
        let runs = dir.join("runs");
        let Ok(algos) = std::fs::read_dir(&runs) else {
            bail!("{}: no runs/ directory to collect", dir.display());
        };
        for algo in algos.flatten() {
            let name = algo.file_name().to_string_lossy().into_owned();
            let Ok(seeds) = std::fs::read_dir(algo.path()) else {
                continue;
            };
            for seed in seeds.flatten() {
                let path = seed.path().join("eval.json");
                if path.exists() {
                    let v: serde_json::Value = read_json(&path)?;
                    evals
                        .entry(name.clone())
                        .or_default()
                        .push((seed.path(), v));
                }
            }
        }
    }
    if evals.is_empty() {
        bail!("no finished runs (eval.json) found to collect");
    }
    let config = collected_config(dirs, &evals)?;
    create_dir(out)?;
    config.write_to(out)?;
    let order: Vec<String> = TABLE1
        .iter()
        .map(|s| s.to_string())
        .chain(evals.keys().cloned())
        .fold(Vec::new(), |mut v, a| {
            if evals.contains_key(&a) && !v.contains(&a) {
                v.push(a);
            }
            v
        });
    let num =
        |v: &serde_json::Value, k: &str| v.get(k).and_then(|x| x.as_f64()).unwrap_or(f64::NAN);
    let mut rows = Vec::new();
    let mut curves = Vec::new();
    for algo in &order {
        let runs = &evals[algo];
        let returns: Vec<f64> = runs.iter().map(|(_, v)| num(v, "mean_return")).collect();
        let maps: Vec<f64> = runs
            .iter()
            .map(|(_, v)| num(v, "map_balanced_fraction"))
            .collect();
        let loose: Vec<f64> = runs
            .iter()
            .map(|(_, v)| num(v, "map_balanced_fraction_l1_0_2"))
            .collect();
        let last: Vec<f64> = runs
            .iter()
            .map(|(_, v)| num(v, "last_episode_return"))
            .collect();
        let (mean_return, std_return) = mean_std(&returns);
        let (last_mean, last_std) = mean_std(&last);
        // A chain system's runs (their eval.json names the system).
        let system = runs
            .first()
            .and_then(|(_, v)| v["system"].as_str())
            .map(str::to_string);
        let column = |k: &str| -> Vec<f64> { runs.iter().map(|(_, v)| num(v, k)).collect() };
        let paper = paper_row(algo);
        rows.push(TableRow {
            algo: algo.clone(),
            seeds: runs.len(),
            mean_return,
            std_return,
            map_balanced_fraction: mean_std(&maps).0,
            map_balanced_fraction_min: maps.iter().copied().fold(f64::INFINITY, f64::min),
            map_balanced_fraction_l1_0_2: mean_std(&loose).0,
            last_episode_mean: last_mean,
            last_episode_std: last_std,
            paper_mean: paper.map(|p| p.0),
            paper_std: paper.map(|p| p.1),
            env_steps: runs
                .iter()
                .map(|(_, v)| num(v, "env_steps"))
                .fold(0.0, f64::max),
            wall_time_s: runs
                .iter()
                .map(|(_, v)| num(v, "wall_time_s"))
                .filter(|t| t.is_finite())
                .fold(0.0, |a, b| a + b),
            criterion: runs
                .first()
                .and_then(|(_, v)| v["criterion"]["description"].as_str())
                .unwrap_or("")
                .to_string(),
            system: system.clone(),
            reset_balanced_fraction: system.as_ref().map(|_| {
                let f = column("eval_balanced_fraction");
                let (m, sd) = mean_std(&f);
                (m, sd, f.iter().copied().fold(f64::INFINITY, f64::min))
            }),
            wide_reset_balanced_fraction: system
                .as_ref()
                .map(|_| mean_std(&column("wide_reset_balanced_fraction")).0),
        });
        // Learning curve: episode return against environment steps, every seed.
        let mut seeds = Vec::new();
        for (dir, _) in runs {
            if let Some((x, y)) = read_curve(&dir.join("metrics.csv")) {
                seeds.push((x, y));
            }
        }
        if !seeds.is_empty() {
            let window = (seeds[0].0.len() / 200).clamp(1, 200);
            let label = format!("{algo} (trailing mean of {window} episodes)");
            if let Ok(c) = aggregate_runs(&label, &seeds, 300, window, 0.0) {
                curves.push(c);
            }
        }
        combined_map(out, algo, runs)?;
    }
    write_json(&out.join("table.json"), &rows)?;
    write_atomic(&out.join("table.md"), table_markdown(&rows).as_bytes())?;
    if !curves.is_empty() {
        learning_curves(
            out.join("learning_curves"),
            &curves,
            "Episode return during training (smoothed mean; band: best and worst seed)",
            "environment steps (SSAC's include its gate pre-training)",
            "episode return",
        )?;
    }
    if let Some((dir, _)) = evals.get("ssac").and_then(|r| r.first()) {
        for f in ["trajectory.png", "trajectory.svg", "trajectory.csv"] {
            let from = dir.join(f);
            if from.exists() {
                std::fs::copy(&from, out.join(format!("ssac_{f}")))
                    .with_context(|| format!("copying {}", from.display()))?;
            }
        }
    }
    crate::io::stdout_line(table_markdown(&rows).trim_end_matches('\n'))?;
    Ok(())
}

/// `(env_steps, episode_return)` of a run's metrics.csv.
fn read_curve(path: &Path) -> Option<(Vec<f64>, Vec<f64>)> {
    let text = std::fs::read_to_string(path).ok()?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next()?.split(',').collect();
    let ix = header.iter().position(|c| *c == "env_steps")?;
    let iy = header.iter().position(|c| *c == "episode_return")?;
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for line in lines {
        let cells: Vec<&str> = line.split(',').collect();
        if let (Some(a), Some(b)) = (cells.get(ix), cells.get(iy))
            && let (Ok(a), Ok(b)) = (a.parse::<f64>(), b.parse::<f64>())
        {
            x.push(a);
            y.push(b);
        }
    }
    (!x.is_empty()).then_some((x, y))
}

/// `balance_maps/<algo>.{png,svg,json}`: per cell, the fraction of seeds that balance from it;
/// and a copy of every seed's map picture.
fn combined_map(out: &Path, algo: &str, runs: &[(PathBuf, serde_json::Value)]) -> Result<()> {
    let dir = out.join("balance_maps");
    create_dir(&dir)?;
    // (th1, th2, per-cell sum over seeds); a chain system's map has its own `axes` and `x`, `y`.
    type Grid = (Vec<f64>, Vec<f64>, Vec<Vec<f64>>);
    let mut sum: Option<Grid> = None;
    let mut axes: Option<[String; 2]> = None;
    let mut n = 0usize;
    for (run, _) in runs {
        let path = run.join("balance_map.json");
        let Ok(map) = read_json::<serde_json::Value>(&path) else {
            continue;
        };
        let seed = run
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        for ext in ["png", "svg"] {
            let from = run.join(format!("balance_map.{ext}"));
            if from.exists() {
                std::fs::copy(&from, dir.join(format!("{algo}_{seed}.{ext}")))
                    .with_context(|| format!("copying {}", from.display()))?;
            }
        }
        let vec = |k: &str| -> Vec<f64> {
            map[k]
                .as_array()
                .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
                .unwrap_or_default()
        };
        let grid: Vec<Vec<f64>> = map["balanced"]
            .as_array()
            .map(|rows| {
                rows.iter()
                    .map(|r| {
                        r.as_array()
                            .map(|c| {
                                c.iter()
                                    .map(|b| b.as_bool().unwrap_or(false) as u8 as f64)
                                    .collect()
                            })
                            .unwrap_or_default()
                    })
                    .collect()
            })
            .unwrap_or_default();
        let names = |i: usize| map["axes"][i].as_str().map(str::to_string);
        if let (Some(a), Some(b)) = (names(0), names(1)) {
            axes = Some([a, b]);
        }
        let (kx, ky) = if axes.is_some() {
            ("x", "y")
        } else {
            ("th1", "th2")
        };
        match &mut sum {
            None => sum = Some((vec(kx), vec(ky), grid)),
            Some((_, _, acc)) => {
                for (ra, rb) in acc.iter_mut().zip(&grid) {
                    for (a, b) in ra.iter_mut().zip(rb) {
                        *a += b;
                    }
                }
            }
        }
        n += 1;
    }
    let Some((th1, th2, mut grid)) = sum else {
        return Ok(());
    };
    for row in &mut grid {
        for v in row {
            *v /= n as f64;
        }
    }
    let (json, xl, yl) = match &axes {
        Some([a, b]) => (
            serde_json::json!({"algo": algo, "seeds": n, "axes": [a, b], "x": th1, "y": th2, "fraction_of_seeds": grid}),
            format!("initial {a}"),
            format!("initial {b}"),
        ),
        None => (
            serde_json::json!({"algo": algo, "seeds": n, "th1": th1, "th2": th2, "fraction_of_seeds": grid}),
            "initial θ₁ [rad]".to_string(),
            "initial θ₂ [rad]".to_string(),
        ),
    };
    write_json(&dir.join(format!("{algo}.json")), &json)?;
    heatmap(
        dir.join(algo),
        &th1,
        &th2,
        &grid,
        &format!("{algo}: fraction of {n} seeds that balance from each initial state"),
        &xl,
        &yl,
        "fraction of seeds balanced",
        (0.0, 1.0),
    )
}

/// The one configuration the collected runs were made under: each output's own `config.toml`
/// (written by `reproduce`), or, where an output has none, its first run's. Outputs made under
/// different configurations are refused: their table would mix them silently.
fn collected_config(
    dirs: &[PathBuf],
    evals: &BTreeMap<String, Vec<(PathBuf, serde_json::Value)>>,
) -> Result<Config> {
    let first_run = evals
        .values()
        .flatten()
        .map(|(run, _)| run.join("config.toml"));
    let mut files: Vec<PathBuf> = dirs
        .iter()
        .map(|d| d.join("config.toml"))
        .filter(|f| f.exists())
        .collect();
    if files.is_empty() {
        files.extend(first_run.take(1));
    }
    let Some(first) = files.first() else {
        bail!("no config.toml found in the collected outputs");
    };
    let config = Config::load(Some(first), &[])?;
    for other in &files[1..] {
        if Config::load(Some(other), &[])? != config {
            bail!(
                "{} and {} differ: the outputs were made under different configurations; \
                 collect them separately",
                first.display(),
                other.display()
            );
        }
    }
    Ok(config)
}

fn table_markdown(rows: &[TableRow]) -> String {
    let mut s = String::new();
    if rows.iter().all(|r| !r.map_balanced_fraction.is_finite()) {
        // A task without balance maps (Pendulum-v1): return and time only.
        s.push_str(
            "| algorithm | seeds | final return (10 deterministic episodes) | wall time |\n",
        );
        s.push_str("|---|---|---|---|\n");
        for r in rows {
            s.push_str(&format!(
                "| {} | {} | {:.2} ± {:.2} | {:.0} s |\n",
                r.algo, r.seeds, r.mean_return, r.std_return, r.wall_time_s
            ));
        }
        return s;
    }
    let criterion = rows.first().map_or("", |r| r.criterion.as_str());
    if let Some(system) = rows.iter().find_map(|r| r.system.as_deref()) {
        s.push_str(&format!(
            "{system}: T(s) {criterion}.\n\n| controller | seeds | reset (mean ± std, worst seed) | wide reset | balance map (worst seed) | return | wall time |\n|---|---|---|---|---|---|---|\n"
        ));
        for r in rows {
            let (m, sd, worst) =
                r.reset_balanced_fraction
                    .unwrap_or((f64::NAN, f64::NAN, f64::NAN));
            s.push_str(&format!(
                "| {} | {} | {:.1} ± {:.1}% ({:.1}%) | {:.1}% | {:.1}% ({:.1}%) | {:.2} ± {:.2} | {:.0} s |\n",
                r.algo,
                r.seeds,
                100.0 * m,
                100.0 * sd,
                100.0 * worst,
                100.0 * r.wide_reset_balanced_fraction.unwrap_or(f64::NAN),
                100.0 * r.map_balanced_fraction,
                100.0 * r.map_balanced_fraction_min,
                r.mean_return,
                r.std_return,
                r.wall_time_s
            ));
        }
        return s;
    }
    s.push_str(&format!(
        "| algorithm | seeds | final return (100 fixed states, 50 steps) | balance map ({criterion}) | balance map (L1 < 0.2) | last training episode | paper (51 steps) | wall time |\n"
    ));
    s.push_str("|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        let paper = match (r.paper_mean, r.paper_std) {
            (Some(m), Some(sd)) => format!("{m:.2} ± {sd:.2}"),
            _ => "—".into(),
        };
        let last = if r.last_episode_mean.is_finite() {
            format!("{:.2} ± {:.2}", r.last_episode_mean, r.last_episode_std)
        } else {
            "—".into()
        };
        s.push_str(&format!(
            "| {} | {} | {:.2} ± {:.2} | {:.1}% (min {:.1}%) | {:.1}% | {} | {} | {:.0} s |\n",
            r.algo,
            r.seeds,
            r.mean_return,
            r.std_return,
            100.0 * r.map_balanced_fraction,
            100.0 * r.map_balanced_fraction_min,
            100.0 * r.map_balanced_fraction_l1_0_2,
            last,
            paper,
            r.wall_time_s
        ));
    }
    s
}
