//! The paper's figures (SPEC §6): balance map, gate map (heatmap), trajectory, learning curves,
//! and plain line plots for losses and counters.
//! Report layer (figures from plain data): imports only `io`, `env` (data types such as poses)
//! and the rest of `report`, never an algorithm.
//!
//! Every function writes `<stem>.png` (for READMEs and quick looks) and `<stem>.svg` (for the
//! paper), and nothing else. Input is checked before any file is created: empty or mismatched
//! input is an error naming the figure's path; NaN and infinite values are skipped (a gap in a
//! line, a missing cell or marker), because a diverged run should still produce its picture.

use std::f64::consts::FRAC_PI_2;
use std::ops::Range;
use std::path::Path;

use anyhow::{Context, Result, bail, ensure};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, DefaultFormatting, KeyPointHint, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::canvas::{
    AXIS_DESC_PX, BALANCE_SHADE, Figure, LEGEND_PX, TICK_PX, finite_bounds, finite_segments, font,
    header, padded, padded_log, plottable_span, render, scientific_axis, series_colour, tick_label,
    viridis,
};
use super::curves::CurveSeries;

const MAP_SIZE: (u32, u32) = (800, 600);
const TRAJECTORY_SIZE: (u32, u32) = (900, 700);
const CURVE_SIZE: (u32, u32) = (800, 600);

const GRID_LINE: RGBColor = RGBColor(225, 225, 225);

/// A 2-D chart with plain `f64` axes, the coordinate system of most figures here.
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

// =============================================================================================
// Balance map

/// The balance map (SPEC §6, the paper's "Balance map" figures): one marker per initial state
/// `(th1[i], th2[j], 0, 0)`, black where the trajectory from it satisfied T(s), red where not.
///
/// `balanced` is indexed `[i][j]` like the grid. `subtitle` should state the criterion and the
/// fraction balanced (SPEC §3: every report prints the criterion it used), e.g.
/// `"T(s): L2 < 0.1 over the last 10 steps — 17.3% balanced"`.
pub fn balance_map(
    stem: impl AsRef<Path>,
    th1: &[f64],
    th2: &[f64],
    balanced: &[Vec<bool>],
    title: &str,
    subtitle: &str,
) -> Result<()> {
    let stem = stem.as_ref();
    BalanceMap::new(th1, th2, balanced, title, subtitle)
        .and_then(|figure| render(stem, &figure))
        .with_context(|| format!("balance map {}", stem.display()))
}

struct BalanceMap<'a> {
    th1: &'a [f64],
    th2: &'a [f64],
    balanced: &'a [Vec<bool>],
    title: &'a str,
    subtitle: &'a str,
    x: (f64, f64),
    y: (f64, f64),
}

impl<'a> BalanceMap<'a> {
    fn new(
        th1: &'a [f64],
        th2: &'a [f64],
        balanced: &'a [Vec<bool>],
        title: &'a str,
        subtitle: &'a str,
    ) -> Result<Self> {
        check_grid(("th1", th1), ("th2", th2), ("balanced", balanced))?;
        let x =
            plottable_span(cell_range(th1).context("th1 has no finite value")?).context("th1")?;
        let y =
            plottable_span(cell_range(th2).context("th2 has no finite value")?).context("th2")?;
        Ok(Self {
            th1,
            th2,
            balanced,
            title,
            subtitle,
            x,
            y,
        })
    }
}

impl Figure for BalanceMap<'_> {
    fn size(&self) -> (u32, u32) {
        MAP_SIZE
    }

    fn draw<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        let body = header(root, self.title, Some(self.subtitle))?;
        let legend_width = 190;
        let (plot, legend) =
            body.split_horizontally(body.dim_in_pixel().0.saturating_sub(legend_width));
        let mut chart = ChartBuilder::on(&plot)
            .margin(10)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(AngleAxis::new(self.x), AngleAxis::new(self.y))?;
        chart
            .configure_mesh()
            .x_desc("θ1 initial [rad]")
            .y_desc("θ2 initial [rad]")
            .x_label_formatter(&angle_label)
            .y_label_formatter(&angle_label)
            .label_style(font(TICK_PX))
            .axis_desc_style(font(AXIS_DESC_PX))
            .bold_line_style(GRID_LINE)
            .draw()?;

        // Markers a little smaller than a cell, so neighbours never merge into a blob.
        let (w, h) = chart.plotting_area().dim_in_pixel();
        let cell_px = (w as f64 / self.th1.len() as f64).min(h as f64 / self.th2.len() as f64);
        let radius = (0.33 * cell_px).clamp(1.5, 8.0);
        let cells = || {
            self.th1.iter().enumerate().flat_map(move |(i, &x)| {
                self.th2
                    .iter()
                    .enumerate()
                    .map(move |(j, &y)| (x, y, self.balanced[i][j]))
            })
        };
        let finite_cells = || cells().filter(|(x, y, _)| x.is_finite() && y.is_finite());
        for (want, colour) in [(false, RED), (true, BLACK)] {
            chart.draw_series(
                finite_cells()
                    .filter(|&(_, _, b)| b == want)
                    .map(|(x, y, _)| Circle::new((x, y), radius, colour.filled())),
            )?;
        }

        // The legend sits beside the map: a full grid leaves no empty corner inside it.
        let n_balanced = finite_cells().filter(|&(_, _, b)| b).count();
        let n_total = finite_cells().count();
        let entries = [
            (BLACK, format!("balanced ({n_balanced})")),
            (RED, format!("not balanced ({})", n_total - n_balanced)),
        ];
        let left_middle = Pos::new(HPos::Left, VPos::Center);
        for (k, (colour, text)) in entries.iter().enumerate() {
            let y = 40 + 28 * k as i32;
            legend.draw(&Circle::new((16, y), 6, colour.filled()))?;
            legend.draw(&Text::new(
                text.clone(),
                (30, y),
                font(LEGEND_PX).pos(left_middle),
            ))?;
        }
        Ok(())
    }
}

/// An `f64` axis in radians with its ticks at [`angle_ticks`]. (plotters' `with_key_points`
/// would do, but its result has no label formatter, so the mesh could not be drawn.)
struct AngleAxis {
    linear: RangedCoordf64,
    ticks: Vec<f64>,
}

impl AngleAxis {
    fn new((lo, hi): (f64, f64)) -> Self {
        Self {
            linear: (lo..hi).into(),
            ticks: angle_ticks((lo, hi)),
        }
    }
}

impl Ranged for AngleAxis {
    // Tick text comes from `angle_label`, passed to the mesh as the label formatter.
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.linear.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> Range<f64> {
        self.linear.range()
    }
}

/// Axis ticks at multiples of pi/2 (coarser for wide ranges), where the acrobot's angles have
/// their landmarks: hanging down, horizontal, upright. A range too narrow to contain two such
/// multiples gets five plain ticks instead.
fn angle_ticks((lo, hi): (f64, f64)) -> Vec<f64> {
    let mut step = FRAC_PI_2;
    while (hi - lo) / step > 8.0 {
        step *= 2.0;
    }
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    if last - first >= 1 {
        (first..=last).map(|k| k as f64 * step).collect()
    } else {
        (0..5)
            .map(|k| lo + (hi - lo) * (k as f64 + 0.5) / 5.0)
            .collect()
    }
}

/// "0", "π/2", "−π", "3π/2", "2π"; other values as plain numbers.
fn angle_label(v: &f64) -> String {
    let halves = v / FRAC_PI_2;
    let k = halves.round();
    if (halves - k).abs() > 1e-9 || k.abs() > 1e6 {
        return tick_label(*v, false);
    }
    let k = k as i64;
    let sign = if k < 0 { "−" } else { "" };
    let n = k.abs();
    match (n, n % 2) {
        (0, _) => "0".into(),
        (1, _) => format!("{sign}π/2"),
        (2, _) => format!("{sign}π"),
        (_, 1) => format!("{sign}{n}π/2"),
        _ => format!("{sign}{}π", n / 2),
    }
}

/// Checks that `cells` is indexed `[x][y]` over the two grids.
fn check_grid<T>(
    (x_name, x): (&str, &[f64]),
    (y_name, y): (&str, &[f64]),
    (cells_name, cells): (&str, &[Vec<T>]),
) -> Result<()> {
    ensure!(!x.is_empty(), "{x_name} is empty");
    ensure!(!y.is_empty(), "{y_name} is empty");
    ensure!(
        cells.len() == x.len(),
        "{cells_name} has {} rows, expected one per {x_name} value ({})",
        cells.len(),
        x.len()
    );
    for (i, row) in cells.iter().enumerate() {
        ensure!(
            row.len() == y.len(),
            "{cells_name}[{i}] has {} entries, expected one per {y_name} value ({})",
            row.len(),
            y.len()
        );
    }
    Ok(())
}

/// The axis range of grid coordinates: the finite extremes widened by half a cell, so the
/// outermost markers are not cut by the frame.
fn cell_range(values: &[f64]) -> Option<(f64, f64)> {
    let (lo, hi) = finite_bounds(values.iter().copied())?;
    let n = values.iter().filter(|v| v.is_finite()).count();
    let half = if hi > lo {
        0.5 * (hi - lo) / (n.max(2) - 1) as f64
    } else {
        0.5
    };
    Some((lo - half, hi + half))
}

// =============================================================================================
// Heatmap

/// A heatmap of `z[ix][iy]` over the grid `x` × `y`, with a colour bar (viridis; perceptually
/// uniform, so equal steps in the gate's output look like equal steps in colour).
///
/// Used for the gate maps of SPEC §6 with `zrange = (0.0, 1.0)`: the colours mean the same
/// thing in every map. Values outside `zrange` get the end colours; NaN cells stay blank.
/// `x` and `y` must be strictly increasing (cells are bounded halfway between grid points).
// Mirrors the positional signature the figure scripts use; three of the arguments are labels.
#[allow(clippy::too_many_arguments)]
pub fn heatmap(
    stem: impl AsRef<Path>,
    x: &[f64],
    y: &[f64],
    z: &[Vec<f64>],
    title: &str,
    xlabel: &str,
    ylabel: &str,
    zrange: (f64, f64),
) -> Result<()> {
    let stem = stem.as_ref();
    Heatmap::new(x, y, z, [title, xlabel, ylabel], zrange)
        .and_then(|figure| render(stem, &figure))
        .with_context(|| format!("heatmap {}", stem.display()))
}

struct Heatmap<'a> {
    z: &'a [Vec<f64>],
    /// `[title, xlabel, ylabel]`
    labels: [&'a str; 3],
    zrange: (f64, f64),
    x_edges: Vec<f64>,
    y_edges: Vec<f64>,
}

impl<'a> Heatmap<'a> {
    fn new(
        x: &'a [f64],
        y: &'a [f64],
        z: &'a [Vec<f64>],
        labels: [&'a str; 3],
        zrange: (f64, f64),
    ) -> Result<Self> {
        check_grid(("x", x), ("y", y), ("z", z))?;
        let (lo, hi) = zrange;
        ensure!(
            lo.is_finite() && hi.is_finite() && lo < hi && (hi - lo).is_finite(),
            "zrange = ({lo}, {hi}), expected finite lo < hi"
        );
        let x_edges = cell_edges("x", x)?;
        let y_edges = cell_edges("y", y)?;
        plottable_span((x_edges[0], x_edges[x.len()])).context("x")?;
        plottable_span((y_edges[0], y_edges[y.len()])).context("y")?;
        Ok(Self {
            z,
            labels,
            zrange,
            x_edges,
            y_edges,
        })
    }
}

/// Cell boundaries of a strictly increasing grid: halfway between neighbours, and half a cell
/// beyond the ends (a whole unit around a single point).
fn cell_edges(name: &str, g: &[f64]) -> Result<Vec<f64>> {
    if let Some(i) = g.iter().position(|v| !v.is_finite()) {
        bail!("{name}[{i}] = {} is not finite", g[i]);
    }
    if let Some(i) = g.windows(2).position(|w| w[1] <= w[0]) {
        bail!(
            "{name} must be strictly increasing, but {name}[{}] = {} follows {}",
            i + 1,
            g[i + 1],
            g[i]
        );
    }
    let n = g.len();
    if n == 1 {
        return Ok(vec![g[0] - 0.5, g[0] + 0.5]);
    }
    let mut edges = Vec::with_capacity(n + 1);
    edges.push(g[0] - 0.5 * (g[1] - g[0]));
    edges.extend(g.windows(2).map(|w| 0.5 * (w[0] + w[1])));
    edges.push(g[n - 1] + 0.5 * (g[n - 1] - g[n - 2]));
    Ok(edges)
}

impl Figure for Heatmap<'_> {
    fn size(&self) -> (u32, u32) {
        MAP_SIZE
    }

    fn draw<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        let [title, xlabel, ylabel] = self.labels;
        let body = header(root, title, None)?;
        let bar_width = 110;
        let (plot, bar) = body.split_horizontally(body.dim_in_pixel().0.saturating_sub(bar_width));
        let (xe, ye) = (&self.x_edges, &self.y_edges);
        let (x0, x1) = (xe[0], xe[xe.len() - 1]);
        let (y0, y1) = (ye[0], ye[ye.len() - 1]);
        // Both charts share top margin and bottom label area, so the bar spans the map's height.
        let (margin, bottom) = (10, 50);
        let mut chart = ChartBuilder::on(&plot)
            .margin(margin)
            .x_label_area_size(bottom)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        let (x_sci, y_sci) = (scientific_axis(x0..x1), scientific_axis(y0..y1));
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(xlabel)
            .y_desc(ylabel)
            .x_label_formatter(&|v| tick_label(*v, x_sci))
            .y_label_formatter(&|v| tick_label(*v, y_sci))
            .label_style(font(TICK_PX))
            .axis_desc_style(font(AXIS_DESC_PX))
            .draw()?;

        let (lo, hi) = self.zrange;
        let colour = |v: f64| viridis((v - lo) / (hi - lo));
        chart.draw_series(self.z.iter().enumerate().flat_map(|(i, column)| {
            column
                .iter()
                .enumerate()
                .filter(|(_, v)| v.is_finite())
                .map(move |(j, &v)| {
                    Rectangle::new([(xe[i], ye[j]), (xe[i + 1], ye[j + 1])], colour(v).filled())
                })
        }))?;

        let mut colour_bar = ChartBuilder::on(&bar)
            .margin(margin)
            .margin_left(15)
            .x_label_area_size(bottom)
            .set_label_area_size(LabelAreaPosition::Right, 60)
            .build_cartesian_2d(0.0..1.0, lo..hi)?;
        colour_bar
            .configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_label_formatter(&|v| tick_label(*v, scientific_axis(lo..hi)))
            .label_style(font(TICK_PX))
            .draw()?;
        let steps = 200;
        colour_bar.draw_series((0..steps).map(|k| {
            let (a, b) = (k as f64 / steps as f64, (k + 1) as f64 / steps as f64);
            Rectangle::new(
                [(0.0, lo + a * (hi - lo)), (1.0, lo + b * (hi - lo))],
                viridis(0.5 * (a + b)).filled(),
            )
        }))?;
        colour_bar.draw_series(std::iter::once(Rectangle::new(
            [(0.0, lo), (1.0, hi)],
            BLACK.stroke_width(1),
        )))?;
        Ok(())
    }
}

// =============================================================================================
// Trajectory

/// One rollout for [`trajectory`] (SPEC §6): angles per integrator substep, torque per agent
/// step, and who was in charge.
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
    /// (SPEC §1), which the per-step plot cannot show; drawn thin under the step plot.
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
            let colour = series_colour(1);
            let segments = finite_segments(t.iter().copied().zip(u.iter().copied()));
            draw_curve(&mut chart, segments, colour.into(), "torque per substep")?;
        }
        let style = series_colour(0).stroke_width(2);
        draw_curve(
            &mut chart,
            self.torque_steps(),
            style,
            "torque per agent step",
        )?;
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;

        // Bottom: angles.
        let (a0, a1) = self.angle_range;
        let mut chart = ChartBuilder::on(&bottom)
            .margin(10)
            .margin_right(20)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(t0..t1, a0..a1)?;
        configure(&mut chart, "time [s]", "angle [rad]")?;
        self.shade(&mut chart, (a0, a1))?;
        for (k, (name, values)) in [("θ1", self.s.th1), ("θ2", self.s.th2)]
            .into_iter()
            .enumerate()
        {
            let points = self.s.t_sub.iter().copied().zip(values.iter().copied());
            let style = series_colour(k).stroke_width(2);
            draw_curve(&mut chart, finite_segments(points), style, name)?;
        }
        // When balanced, th1 sits near pi/2 (top) and th2 near 0: the lower right is free.
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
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
        if self.balance_intervals.is_empty() {
            return Ok(());
        }
        let fill = BALANCE_SHADE.mix(0.18).filled();
        chart
            .draw_series(
                self.balance_intervals
                    .iter()
                    .map(|&(a, b)| Rectangle::new([(a, lo), (b, hi)], fill)),
            )?
            .label("balance controller in charge")
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], fill));
        Ok(())
    }
}

// =============================================================================================
// Learning curves

/// Learning curves (SPEC §6): per series a line at `mean` and a translucent band from `lo` to
/// `hi` in the same colour; distinct colours for up to 8 series. Build the series with
/// [`super::aggregate_runs`].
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
            draw_curve(&mut chart, line, series_colour(k).stroke_width(2), &s.label)?;
        }
        legend(&mut chart, SeriesLabelPosition::LowerRight)?;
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
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .margin_right(25)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(self.x_range.0..self.x_range.1, y_axis)?;
        configure(&mut chart, xlabel, ylabel)?;
        for (k, (label, x, y)) in self.series.iter().enumerate() {
            let log_y = self.log_y;
            let points = x.iter().zip(y).map(|(&x, &y)| {
                if log_y && y <= 0.0 {
                    (x, f64::NAN)
                } else {
                    (x, y)
                }
            });
            let style = series_colour(k).stroke_width(2);
            draw_curve(&mut chart, finite_segments(points), style, label)?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight)?;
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

/// Draws a curve given as pieces between NaNs (see [`finite_segments`]) with a legend entry.
/// A piece of a single point (or of one point repeated) is drawn as a dot: a lone finite value
/// between NaNs, or a run of one episode, would otherwise be invisible.
fn draw_curve<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    segments: Vec<Vec<(f64, f64)>>,
    style: ShapeStyle,
    label: &str,
) -> Result<()>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    CT: CoordTranslate<From = (f64, f64)>,
{
    let (lines, dots): (Vec<_>, Vec<_>) = segments
        .into_iter()
        .partition(|s| s.iter().any(|p| *p != s[0]));
    chart
        .draw_series(lines.into_iter().map(|s| PathElement::new(s, style)))?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    let radius = style.stroke_width + 2;
    chart.draw_series(
        dots.into_iter()
            .map(|s| Circle::new(s[0], radius, style.color.filled())),
    )?;
    Ok(())
}

/// The series legend, on a translucent white box so curves behind it stay visible.
fn legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<()>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    CT: CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .label_font(font(LEGEND_PX))
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn angle_labels() {
        let cases = [
            (0.0, "0"),
            (FRAC_PI_2, "π/2"),
            (PI, "π"),
            (-PI, "−π"),
            (1.5 * PI, "3π/2"),
            (2.0 * PI, "2π"),
            (-1.5 * PI, "−3π/2"),
            (4.0 * PI, "4π"),
            (0.3, "0.3"),
        ];
        for (v, want) in cases {
            assert_eq!(angle_label(&v), want, "angle_label({v})");
        }
    }

    #[test]
    fn angle_ticks_on_the_balance_map_grid() {
        // SPEC §6: th1 in linspace(0, 2pi, 41); the half-cell margin adds no tick.
        let th1: Vec<f64> = (0..41).map(|k| 2.0 * PI * k as f64 / 40.0).collect();
        let x = cell_range(&th1).unwrap();
        assert_eq!(angle_ticks(x), vec![0.0, FRAC_PI_2, PI, 1.5 * PI, 2.0 * PI]);
        // Too narrow for two multiples of pi/2: plain ticks inside the range.
        let t = angle_ticks((0.1, 0.2));
        assert_eq!(t.len(), 5);
        assert!(t.iter().all(|v| (0.1..0.2).contains(v)));
    }

    #[test]
    fn edges_bound_cells_halfway() {
        assert_eq!(
            cell_edges("x", &[0.0, 1.0, 3.0]).unwrap(),
            vec![-0.5, 0.5, 2.0, 4.0]
        );
        assert_eq!(cell_edges("x", &[2.0]).unwrap(), vec![1.5, 2.5]);
        assert!(cell_edges("x", &[0.0, 0.0]).is_err());
        assert!(cell_edges("x", &[0.0, f64::NAN]).is_err());
    }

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
