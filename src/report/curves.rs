//! Learning-curve aggregation (SPEC §6): "episode return against environment steps, smoothed
//! mean over seeds with the best and worst seed shaded".
//! Report layer (figures from plain data): imports only `io`, `env` (data types such as poses)
//! and the rest of `report`, never an algorithm.
//!
//! Seeds log episodes at different environment steps, so they are first smoothed on their own
//! time base, then resampled onto one common grid, and only then combined.

use std::path::Path;

use anyhow::{Result, bail, ensure};

/// One curve of a learning-curve figure: a mean line and a band from `lo` to `hi`.
///
/// [`aggregate_runs`] fills the band with the worst and best seed; any other band (a standard
/// deviation, a confidence interval) works the same way.
#[derive(Debug, Clone, PartialEq)]
pub struct CurveSeries {
    /// Legend text, e.g. the algorithm's name.
    pub label: String,
    pub x: Vec<f64>,
    pub mean: Vec<f64>,
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
}

/// Smoothed mean, worst and best seed of several runs of one algorithm.
///
/// - `runs`: `(x, y)` per seed, `x` non-decreasing (e.g. environment steps at the end of each
///   episode and that episode's return). Points whose `x` or `y` is NaN or infinite are dropped.
/// - `smooth_window`: each seed's `y` is replaced by the trailing moving average of its last
///   `smooth_window` points (fewer at the start of the run); 0 and 1 mean no smoothing.
///   Smoothing happens before resampling, so the window counts episodes, not grid points.
/// - `n_points`: size of the common grid, spread evenly over the x range that *every* seed
///   covers; outside it some seeds would be extrapolated, which would invent data.
/// - `x_shift`: added to every grid x. SSAC's curve is shifted right by the environment steps
///   its gate was pre-trained on (SPEC §4), so all algorithms are compared per interaction.
///
/// Seeds are resampled by linear interpolation; the result's `mean`, `lo` and `hi` are the mean,
/// minimum and maximum over seeds at each grid point.
pub fn aggregate_runs(
    label: &str,
    runs: &[(Vec<f64>, Vec<f64>)],
    n_points: usize,
    smooth_window: usize,
    x_shift: f64,
) -> Result<CurveSeries> {
    ensure!(!runs.is_empty(), "{label}: no runs to aggregate");
    ensure!(n_points > 0, "{label}: n_points must be at least 1");
    ensure!(
        x_shift.is_finite(),
        "{label}: x_shift = {x_shift} is not finite"
    );

    let mut seeds = Vec::with_capacity(runs.len());
    for (i, (x, y)) in runs.iter().enumerate() {
        ensure!(
            x.len() == y.len(),
            "{label}: run {i} has {} x values but {} y values",
            x.len(),
            y.len()
        );
        let (x, y): (Vec<f64>, Vec<f64>) = x
            .iter()
            .zip(y)
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .map(|(x, y)| (*x, *y))
            .unzip();
        ensure!(!x.is_empty(), "{label}: run {i} has no finite points");
        if let Some(k) = x.windows(2).position(|w| w[1] < w[0]) {
            bail!(
                "{label}: run {i}: x decreases from {} to {} at point {}",
                x[k],
                x[k + 1],
                k + 1
            );
        }
        let y = trailing_mean(&y, smooth_window.max(1));
        seeds.push((x, y));
    }

    // Only the x range covered by all seeds.
    let start = seeds.iter().map(|(x, _)| x[0]).fold(f64::MIN, f64::max);
    let end = seeds
        .iter()
        .map(|(x, _)| x[x.len() - 1])
        .fold(f64::MAX, f64::min);
    if start > end {
        let spans: Vec<String> = seeds
            .iter()
            .enumerate()
            .map(|(i, (x, _))| format!("run {i}: [{}, {}]", x[0], x[x.len() - 1]))
            .collect();
        bail!("{label}: the runs share no x range ({})", spans.join(", "));
    }
    let n = if start == end { 1 } else { n_points };
    let grid: Vec<f64> = (0..n)
        .map(|k| {
            if k + 1 == n && n > 1 {
                end // exactly, not start + (end - start) * 1.0 with rounding
            } else {
                start + (end - start) * k as f64 / (n - 1).max(1) as f64
            }
        })
        .collect();

    let mut curve = CurveSeries {
        label: label.to_string(),
        x: grid.iter().map(|g| g + x_shift).collect(),
        mean: Vec::with_capacity(n),
        lo: Vec::with_capacity(n),
        hi: Vec::with_capacity(n),
    };
    for &g in &grid {
        let values = seeds.iter().map(|(x, y)| interpolate(x, y, g));
        let (mut sum, mut lo, mut hi) = (0.0, f64::INFINITY, f64::NEG_INFINITY);
        for v in values {
            sum += v;
            lo = lo.min(v);
            hi = hi.max(v);
        }
        curve.mean.push(sum / seeds.len() as f64);
        curve.lo.push(lo);
        curve.hi.push(hi);
    }
    Ok(curve)
}

/// Trailing moving average: point `i` is the mean of `y[i + 1 - window ..= i]`, or of
/// `y[..= i]` while fewer than `window` points exist. Trailing (not centred) so the curve at
/// step `x` only uses episodes that had finished by `x`.
fn trailing_mean(y: &[f64], window: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(y.len());
    let mut sum = 0.0;
    for i in 0..y.len() {
        sum += y[i];
        if i >= window {
            sum -= y[i - window];
        }
        out.push(sum / (i + 1).min(window) as f64);
    }
    out
}

/// Linear interpolation of `(x, y)` at `g`, with `x` non-decreasing and
/// `x[0] <= g <= x[last]`. At a repeated x the later point wins.
fn interpolate(x: &[f64], y: &[f64], g: f64) -> f64 {
    // Number of points with x <= g: the bracketing pair is (idx - 1, idx).
    let idx = x.partition_point(|&v| v <= g);
    if idx == 0 {
        return y[0];
    }
    if idx == x.len() {
        return y[idx - 1];
    }
    let (x0, x1, y0, y1) = (x[idx - 1], x[idx], y[idx - 1], y[idx]);
    y0 + (y1 - y0) * (g - x0) / (x1 - x0)
}

/// `learning_curve.{png,svg}` of one run: episode return (`y`) against environment steps
/// (`x`), smoothed over a window of a fiftieth of the episodes (1 to 100). Nothing is written
/// for fewer than two episodes.
pub fn learning_curve(dir: &Path, label: &str, x: Vec<f64>, y: Vec<f64>) -> Result<()> {
    if x.len() < 2 {
        return Ok(());
    }
    let window = (x.len() / 50).clamp(1, 100);
    let series = aggregate_runs(label, &[(x, y)], 400, window, 0.0)?;
    super::plots::learning_curves(
        dir.join("learning_curve"),
        &[series],
        &format!("Learning curve: {label}"),
        "environment steps",
        "episode return",
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trailing_mean_uses_partial_windows() {
        let m = trailing_mean(&[1.0, 2.0, 3.0, 4.0, 5.0], 3);
        assert_eq!(m, vec![1.0, 1.5, 2.0, 3.0, 4.0]);
        assert_eq!(trailing_mean(&[1.0, 5.0], 1), vec![1.0, 5.0]);
    }

    #[test]
    fn interpolate_between_and_at_points() {
        let x = [0.0, 1.0, 1.0, 3.0];
        let y = [0.0, 2.0, 4.0, 8.0];
        assert_eq!(interpolate(&x, &y, 0.0), 0.0);
        assert_eq!(interpolate(&x, &y, 0.5), 1.0);
        assert_eq!(interpolate(&x, &y, 1.0), 4.0);
        assert_eq!(interpolate(&x, &y, 2.0), 6.0);
        assert_eq!(interpolate(&x, &y, 3.0), 8.0);
    }
}
