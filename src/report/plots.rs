//! The paper's figures (docs/evaluation.md): trajectory, learning curves, and plain line plots
//! for losses and counters (the balance map and the gate maps' heatmap are in `maps.rs`). Report layer (figures from plain data):
//! imports only `io`, `env` (data types such as poses) and the rest of `report`, never an
//! algorithm.
//!
//! Every function writes `<stem>.png` (for READMEs and quick looks) and `<stem>.svg` (for the
//! paper), and nothing else. Input is checked before any file is created: empty or mismatched
//! input is an error naming the figure's path; NaN and infinite values are skipped (a gap in a
//! line, a missing cell or marker), because a diverged run should still produce its picture.

use std::ops::Range;
use std::path::Path;

use anyhow::{Context, Result, bail, ensure};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::canvas::{
    AXIS_DESC_PX, BALANCE_SHADE, Figure, LEGEND_PX, TICK_PX, finite_bounds, finite_segments, font,
    header, padded, padded_log, render, scientific_axis, series_colour, tick_label,
};
use super::curves::CurveSeries;
pub use super::maps::{balance_map, heatmap};

const TRAJECTORY_SIZE: (u32, u32) = (900, 700);
const CURVE_SIZE: (u32, u32) = (800, 600);

pub(super) const GRID_LINE: RGBColor = RGBColor(225, 225, 225);

/// Where a chart's plotting area starts: its margin (10) plus the y label area (70).
const PLOT_LEFT_PX: i32 = 80;

/// A 2-D chart with plain `f64` axes, the coordinate system of most figures here.
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

// =============================================================================================
// Trajectory

/// One rollout for [`trajectory`] (docs/evaluation.md#trajectory): angles per integrator substep,
/// torque per agent step, and who was in charge.
///
/// Named fields rather than seven positional slices: `t_sub` and `t_step` have different
/// lengths and are easy to swap.
#[derive(Debug, Clone, Copy)]
pub struct TrajectorySeries<'a> {
    /// Time of each substep, in s.
    pub t_sub: &'a [f64],
    /// th1 at each substep, in rad.
    pub th1: &'a [f64],
    /// th2 at each substep, in rad.
    pub th2: &'a [f64],
    /// Start time of each agent step, in s; its torque is held until the next one starts.
    pub t_step: &'a [f64],
    /// Torque of each agent step, in N·m.
    pub torque: &'a [f64],
    /// Per agent step: the balance controller (LQR), not the swing-up policy, was in charge.
    pub balance_on: &'a [bool],
    /// Optional `(time, torque)` per substep. Under the LQR the torque changes every substep
    /// (docs/model.md#timing), which the per-step plot cannot show; drawn thin under the step plot.
    pub torque_sub: Option<(&'a [f64], &'a [f64])>,
}

/// The trajectory figure: torque (top) and th1, th2 (bottom) against time, with the
/// intervals where the balance controller was in charge shaded in both panels.
pub fn trajectory(
    stem: impl AsRef<Path>,
    series: &TrajectorySeries<'_>,
    title: &str,
) -> Result<()> {
    let stem = stem.as_ref();
    TrajectoryFigure::new(series, title)
        .and_then(|figure| render(stem, &figure))
        .with_context(|| format!("trajectory {}", stem.display()))
}

struct TrajectoryFigure<'a> {
    s: TrajectorySeries<'a>,
    title: &'a str,
    t_range: (f64, f64),
    /// Where the last agent step's torque stops being drawn.
    t_end: f64,
    torque_range: (f64, f64),
    angle_range: (f64, f64),
    balance_intervals: Vec<(f64, f64)>,
}

impl<'a> TrajectoryFigure<'a> {
    fn new(s: &TrajectorySeries<'a>, title: &'a str) -> Result<Self> {
        let n_sub = s.t_sub.len();
        ensure!(n_sub > 0, "no substeps (t_sub is empty)");
        ensure!(
            s.th1.len() == n_sub && s.th2.len() == n_sub,
            "t_sub, th1 and th2 have {n_sub}, {} and {} values, expected one per substep",
            s.th1.len(),
            s.th2.len()
        );
        let n_step = s.t_step.len();
        ensure!(n_step > 0, "no agent steps (t_step is empty)");
        ensure!(
            s.torque.len() == n_step && s.balance_on.len() == n_step,
            "t_step, torque and balance_on have {n_step}, {} and {} values, expected one per \
             agent step",
            s.torque.len(),
            s.balance_on.len()
        );
        if let Some((t, u)) = s.torque_sub {
            ensure!(
                t.len() == u.len(),
                "per-substep torque has {} times but {} values",
                t.len(),
                u.len()
            );
        }

        let t_sub_bounds = finite_bounds(s.t_sub.iter().copied());
        let t_step_bounds =
            finite_bounds(s.t_step.iter().copied()).context("t_step has no finite value")?;
        // The last step is held for as long as the one before it (or to the last substep).
        let last_dt = match n_step {
            1 => 0.0,
            n => s.t_step[n - 1] - s.t_step[n - 2],
        };
        let mut t_end = t_step_bounds.1;
        if last_dt.is_finite() && last_dt > 0.0 {
            t_end += last_dt;
        }
        if let Some((_, hi)) = t_sub_bounds {
            t_end = t_end.max(hi);
        }
        let t_start = t_sub_bounds.map_or(t_step_bounds.0, |(lo, _)| lo.min(t_step_bounds.0));
        let t_range = if t_end > t_start {
            (t_start, t_end)
        } else {
            padded((t_start, t_end), 0.0)?
        };

        let sub_torque = s.torque_sub.map(|(_, u)| u).unwrap_or(&[]);
        let torque_bounds = finite_bounds(s.torque.iter().chain(sub_torque).copied())
            .context("torque has no finite value")?;
        let angle_bounds = finite_bounds(s.th1.iter().chain(s.th2).copied())
            .context("th1 and th2 have no finite value")?;

        Ok(Self {
            s: *s,
            title,
            t_range,
            t_end,
            torque_range: padded(torque_bounds, 0.08)?,
            angle_range: padded(angle_bounds, 0.08)?,
            balance_intervals: balance_intervals(s.t_step, s.balance_on, t_end),
        })
    }

    /// The torque held over each agent step, as a staircase polyline (gaps at NaN).
    fn torque_steps(&self) -> Vec<Vec<(f64, f64)>> {
        let (t, u) = (self.s.t_step, self.s.torque);
        let mut points = Vec::with_capacity(2 * t.len());
        for i in 0..t.len() {
            let next = t.get(i + 1).copied().unwrap_or(self.t_end);
            if [t[i], next, u[i]].iter().all(|v| v.is_finite()) {
                points.push((t[i], u[i]));
                points.push((next, u[i]));
            } else {
                points.push((f64::NAN, f64::NAN)); // breaks the line
            }
        }
        finite_segments(points)
    }
}

/// The time intervals during which `balance_on` was true, merged across consecutive steps.
/// Step `i` lasts from `t_step[i]` to `t_step[i + 1]` (the last one to `t_end`).
fn balance_intervals(t_step: &[f64], balance_on: &[bool], t_end: f64) -> Vec<(f64, f64)> {
    let mut intervals: Vec<(f64, f64)> = Vec::new();
    for (i, (&t, &on)) in t_step.iter().zip(balance_on).enumerate() {
        let next = t_step.get(i + 1).copied().unwrap_or(t_end);
        if !on || !t.is_finite() || !next.is_finite() {
            continue;
        }
        match intervals.last_mut() {
            Some(last) if last.1 == t => last.1 = next,
            _ => intervals.push((t, next)),
        }
    }
    intervals
}

impl Figure for TrajectoryFigure<'_> {
    fn size(&self) -> (u32, u32) {
        TRAJECTORY_SIZE
    }

    fn draw<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        let body = header(root, self.title, None)?;
        let (top, bottom) = body.split_vertically(body.dim_in_pixel().1 * 9 / 20);
        let (t0, t1) = self.t_range;

        // Top: torque.
        let substep_style = ShapeStyle::from(series_colour(1));
        let step_style = series_colour(0).stroke_width(2);
        let mut entries = Vec::new();
        if !self.balance_intervals.is_empty() {
            let key = Key::Patch(self.shade_style());
            entries.push(("balance controller in charge".to_string(), key));
        }
        if self.s.torque_sub.is_some() {
            entries.push(("torque per substep".to_string(), Key::Line(substep_style)));
        }
        entries.push(("torque per agent step".to_string(), Key::Line(step_style)));
        let top = legend_strip(&top, &entries, PLOT_LEFT_PX)?;
        let (u0, u1) = self.torque_range;
        let mut chart = ChartBuilder::on(&top)
            .margin(10)
            .margin_right(20)
            .x_label_area_size(30)
            .y_label_area_size(70)
            .build_cartesian_2d(t0..t1, u0..u1)?;
        configure(&mut chart, "", "torque [N·m]")?;
        self.shade(&mut chart, (u0, u1))?;
        if let Some((t, u)) = self.s.torque_sub {
            let segments = finite_segments(t.iter().copied().zip(u.iter().copied()));
            draw_curve(&mut chart, segments, substep_style)?;
        }
        draw_curve(&mut chart, self.torque_steps(), step_style)?;

        // Bottom: angles.
        let angles = [("θ₁", self.s.th1), ("θ₂", self.s.th2)];
        let style = |k: usize| series_colour(k).stroke_width(2);
        let entries: Vec<(String, Key)> = (angles.iter().enumerate())
            .map(|(k, (name, _))| (name.to_string(), Key::Line(style(k))))
            .collect();
        let bottom = legend_strip(&bottom, &entries, PLOT_LEFT_PX)?;
        let (a0, a1) = self.angle_range;
        let mut chart = ChartBuilder::on(&bottom)
            .margin(10)
            .margin_right(20)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(t0..t1, a0..a1)?;
        configure(&mut chart, "time [s]", "angle [rad]")?;
        self.shade(&mut chart, (a0, a1))?;
        for (k, (_, values)) in angles.into_iter().enumerate() {
            let points = self.s.t_sub.iter().copied().zip(values.iter().copied());
            draw_curve(&mut chart, finite_segments(points), style(k))?;
        }
        Ok(())
    }
}

impl TrajectoryFigure<'_> {
    /// Shades the balance controller's intervals over the full height of a panel.
    fn shade<DB>(&self, chart: &mut Chart<'_, DB>, (lo, hi): (f64, f64)) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        let fill = self.shade_style();
        chart.draw_series(
            self.balance_intervals
                .iter()
                .map(|&(a, b)| Rectangle::new([(a, lo), (b, hi)], fill)),
        )?;
        Ok(())
    }

    fn shade_style(&self) -> ShapeStyle {
        BALANCE_SHADE.mix(0.18).filled()
    }
}

// =============================================================================================
// Learning curves

/// Learning curves (docs/evaluation.md#learning-curves): per series a line at `mean` and a
/// translucent band from `lo` to `hi` in the same colour; distinct colours for up to 8 series.
/// Build the series with [`super::aggregate_runs`].
pub fn learning_curves(
    stem: impl AsRef<Path>,
    series: &[CurveSeries],
    title: &str,
    xlabel: &str,
    ylabel: &str,
) -> Result<()> {
    let stem = stem.as_ref();
    LearningCurves::new(series, [title, xlabel, ylabel])
        .and_then(|figure| render(stem, &figure))
        .with_context(|| format!("learning curves {}", stem.display()))
}

struct LearningCurves<'a> {
    series: &'a [CurveSeries],
    labels: [&'a str; 3],
    x_range: (f64, f64),
    y_range: (f64, f64),
}

impl<'a> LearningCurves<'a> {
    fn new(series: &'a [CurveSeries], labels: [&'a str; 3]) -> Result<Self> {
        ensure!(!series.is_empty(), "no curves to plot");
        for s in series {
            let n = s.x.len();
            ensure!(n > 0, "curve {:?} has no points", s.label);
            ensure!(
                s.mean.len() == n && s.lo.len() == n && s.hi.len() == n,
                "curve {:?}: x, mean, lo and hi have {n}, {}, {} and {} values",
                s.label,
                s.mean.len(),
                s.lo.len(),
                s.hi.len()
            );
        }
        let xs = series.iter().flat_map(|s| s.x.iter().copied());
        let ys = series
            .iter()
            .flat_map(|s| s.mean.iter().chain(&s.lo).chain(&s.hi).copied());
        let x_bounds = finite_bounds(xs).context("no finite x value")?;
        let y_bounds = finite_bounds(ys).context("no finite y value")?;
        Ok(Self {
            series,
            labels,
            x_range: padded(x_bounds, 0.01)?,
            y_range: padded(y_bounds, 0.05)?,
        })
    }
}

impl Figure for LearningCurves<'_> {
    fn size(&self) -> (u32, u32) {
        CURVE_SIZE
    }

    fn draw<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        let [title, xlabel, ylabel] = self.labels;
        let body = header(root, title, None)?;
        let entries: Vec<(String, Key)> = (self.series.iter().enumerate())
            .map(|(k, s)| (s.label.clone(), Key::Line(series_colour(k).stroke_width(2))))
            .collect();
        let body = legend_strip(&body, &entries, PLOT_LEFT_PX)?;
        let mut chart = ChartBuilder::on(&body)
            .margin(10)
            .margin_right(25)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(
                self.x_range.0..self.x_range.1,
                self.y_range.0..self.y_range.1,
            )?;
        configure(&mut chart, xlabel, ylabel)?;

        // Bands first, so that no band covers another series' mean line.
        for (k, s) in self.series.iter().enumerate() {
            let fill = series_colour(k).mix(0.2).filled();
            let band = s.x.iter().zip(&s.lo).zip(&s.hi).map(|((&x, &lo), &hi)| {
                if lo.is_finite() && hi.is_finite() {
                    (x, lo, hi)
                } else {
                    (f64::NAN, f64::NAN, f64::NAN)
                }
            });
            let pieces = finite_segments(band.clone().map(|(x, _, hi)| (x, hi)))
                .into_iter()
                .zip(finite_segments(band.map(|(x, lo, _)| (x, lo))));
            chart.draw_series(pieces.map(|(upper, lower)| {
                let outline: Vec<(f64, f64)> =
                    upper.into_iter().chain(lower.into_iter().rev()).collect();
                Polygon::new(outline, fill)
            }))?;
        }
        for (k, s) in self.series.iter().enumerate() {
            let line = finite_segments(s.x.iter().copied().zip(s.mean.iter().copied()));
            draw_curve(&mut chart, line, series_colour(k).stroke_width(2))?;
        }
        Ok(())
    }
}

// =============================================================================================
// Line plot

/// Simple curves `(label, x, y)`: losses, the number of balanced episodes over time, ...
///
/// With `log_y`, points with `y <= 0` cannot be placed and are skipped like NaN.
pub fn line_plot(
    stem: impl AsRef<Path>,
    series: &[(String, Vec<f64>, Vec<f64>)],
    title: &str,
    xlabel: &str,
    ylabel: &str,
    log_y: bool,
) -> Result<()> {
    let stem = stem.as_ref();
    LinePlot::new(series, [title, xlabel, ylabel], log_y)
        .and_then(|figure| render(stem, &figure))
        .with_context(|| format!("line plot {}", stem.display()))
}

struct LinePlot<'a> {
    series: &'a [(String, Vec<f64>, Vec<f64>)],
    labels: [&'a str; 3],
    log_y: bool,
    x_range: (f64, f64),
    y_range: (f64, f64),
}

impl<'a> LinePlot<'a> {
    fn new(
        series: &'a [(String, Vec<f64>, Vec<f64>)],
        labels: [&'a str; 3],
        log_y: bool,
    ) -> Result<Self> {
        ensure!(!series.is_empty(), "no series to plot");
        for (label, x, y) in series {
            ensure!(!x.is_empty(), "series {label:?} has no points");
            ensure!(
                x.len() == y.len(),
                "series {label:?} has {} x values but {} y values",
                x.len(),
                y.len()
            );
        }
        let plottable = |y: f64| y.is_finite() && (!log_y || y > 0.0);
        let points = || {
            series.iter().flat_map(move |(_, x, y)| {
                x.iter()
                    .zip(y)
                    .filter(move |&(x, &y)| x.is_finite() && plottable(y))
            })
        };
        let x_bounds = finite_bounds(points().map(|(&x, _)| x));
        let y_bounds = finite_bounds(points().map(|(_, &y)| y));
        let (Some(x_bounds), Some(y_bounds)) = (x_bounds, y_bounds) else {
            bail!(
                "no point has a finite x and a {} y",
                if log_y { "positive" } else { "finite" }
            );
        };
        Ok(Self {
            series,
            labels,
            log_y,
            x_range: padded(x_bounds, 0.01)?,
            y_range: if log_y {
                padded_log(y_bounds)?
            } else {
                padded(y_bounds, 0.05)?
            },
        })
    }

    fn draw_on<DB, Y>(&self, area: &DrawingArea<DB, Shift>, y_axis: Y) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let [_, xlabel, ylabel] = self.labels;
        let entries: Vec<(String, Key)> = (self.series.iter().enumerate())
            .map(|(k, (label, ..))| (label.clone(), Key::Line(series_colour(k).stroke_width(2))))
            .collect();
        let area = legend_strip(area, &entries, PLOT_LEFT_PX)?;
        let mut chart = ChartBuilder::on(&area)
            .margin(10)
            .margin_right(25)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(self.x_range.0..self.x_range.1, y_axis)?;
        configure(&mut chart, xlabel, ylabel)?;
        for (k, (_, x, y)) in self.series.iter().enumerate() {
            let log_y = self.log_y;
            let points = x.iter().zip(y).map(|(&x, &y)| {
                if log_y && y <= 0.0 {
                    (x, f64::NAN)
                } else {
                    (x, y)
                }
            });
            let style = series_colour(k).stroke_width(2);
            draw_curve(&mut chart, finite_segments(points), style)?;
        }
        Ok(())
    }
}

impl Figure for LinePlot<'_> {
    fn size(&self) -> (u32, u32) {
        CURVE_SIZE
    }

    fn draw<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        let body = header(root, self.labels[0], None)?;
        let (lo, hi) = self.y_range;
        let y: Range<f64> = lo..hi;
        if self.log_y {
            self.draw_on(&body, y.log_scale())
        } else {
            self.draw_on(&body, y)
        }
    }
}

// =============================================================================================
// Shared chart furniture

/// Axis descriptions, tick labels and a light grid in the embedded font.
fn configure<DB, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, Y>>,
    xlabel: &str,
    ylabel: &str,
) -> Result<()>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let x_sci = scientific_axis(chart.x_range());
    let y_sci = scientific_axis(chart.y_range());
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .x_label_formatter(&|v| tick_label(*v, x_sci))
        .y_label_formatter(&|v| tick_label(*v, y_sci))
        .label_style(font(TICK_PX))
        .axis_desc_style(font(AXIS_DESC_PX))
        .bold_line_style(GRID_LINE)
        // No minor grid: at plotters' default of 10 per tick it buries thin curves.
        .max_light_lines(1)
        .draw()?;
    Ok(())
}

/// Draws a curve given as pieces between NaNs (see [`finite_segments`]); its legend entry is
/// the caller's ([`legend_strip`]). A piece of a single point (or of one point repeated) is drawn as a dot: a lone finite value
/// between NaNs, or a run of one episode, would otherwise be invisible.
fn draw_curve<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    segments: Vec<Vec<(f64, f64)>>,
    style: ShapeStyle,
) -> Result<()>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    CT: CoordTranslate<From = (f64, f64)>,
{
    let (lines, dots): (Vec<_>, Vec<_>) = segments
        .into_iter()
        .partition(|s| s.iter().any(|p| *p != s[0]));
    chart.draw_series(lines.into_iter().map(|s| PathElement::new(s, style)))?;
    let radius = style.stroke_width + 2;
    chart.draw_series(
        dots.into_iter()
            .map(|s| Circle::new(s[0], radius, style.color.filled())),
    )?;
    Ok(())
}

/// What a legend entry shows next to its text.
#[derive(Clone, Copy)]
enum Key {
    Line(ShapeStyle),
    Patch(ShapeStyle),
}

const LEGEND_ROW_PX: u32 = 24;

/// Draws the legend as rows of entries across the top of `area`, above the plot, so it can
/// never cover data whatever the curves do; returns the area below it. The entries start at
/// `left` pixels (the plot's left edge) and wrap onto further rows when the width runs out.
fn legend_strip<DB>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, Key)],
    left: i32,
) -> Result<DrawingArea<DB, Shift>>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    if entries.is_empty() {
        return Ok(area.clone());
    }
    let width = area.dim_in_pixel().0 as i32;
    let style = font(LEGEND_PX);
    let (sample, gap) = (22, 24);
    // Lay out first (the strip's height depends on the number of rows), then draw.
    let mut placed = Vec::with_capacity(entries.len());
    let (mut x, mut row) = (left, 0);
    for (text, key) in entries {
        let text_w = area
            .estimate_text_size(text, &style)
            .map_or(8 * text.len() as i32, |(w, _)| w as i32);
        let w = sample + 6 + text_w;
        if x > left && x + w > width - 10 {
            (x, row) = (left, row + 1);
        }
        placed.push((x, row, text, *key));
        x += w + gap;
    }
    let height = (row + 1) as u32 * LEGEND_ROW_PX + 6;
    let (strip, rest) = area.split_vertically(height);
    let left_middle = Pos::new(HPos::Left, VPos::Center);
    for (x, row, text, key) in placed {
        let y = 4 + row * LEGEND_ROW_PX as i32 + LEGEND_ROW_PX as i32 / 2;
        match key {
            Key::Line(s) => strip.draw(&PathElement::new(vec![(x, y), (x + sample, y)], s))?,
            Key::Patch(s) => strip.draw(&Rectangle::new([(x, y - 7), (x + sample, y + 7)], s))?,
        }
        strip.draw(&Text::new(
            text.clone(),
            (x + sample + 6, y),
            style.pos(left_middle),
        ))?;
    }
    Ok(rest)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn balance_intervals_merge_consecutive_steps() {
        let t = [0.0, 0.2, 0.4, 0.6, 0.8];
        let on = [false, true, true, false, true];
        assert_eq!(
            balance_intervals(&t, &on, 1.0),
            vec![(0.2, 0.6), (0.8, 1.0)]
        );
    }
}
