//! The map figures (docs/evaluation.md): the balance map (a marker per initial state, coloured
//! by T(s)) and the heatmap the gate maps use, with angle axes in multiples of π. Report layer:
//! imports only the rest of `report`. Split from `plots.rs`, whose conventions (PNG + SVG,
//! input checked first, NaN skipped) it shares.

use std::f64::consts::FRAC_PI_2;
use std::ops::Range;
use std::path::Path;

use anyhow::{Context, Result, bail, ensure};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::canvas::{
    AXIS_DESC_PX, BALANCED, Figure, LEGEND_PX, NOT_BALANCED, TICK_PX, finite_bounds, font, header,
    plottable_span, render, scientific_axis, tick_label, viridis,
};
use super::plots::GRID_LINE;

const MAP_SIZE: (u32, u32) = (800, 600);

// =============================================================================================
// Balance map

/// The balance map (docs/evaluation.md#balance-map, the paper's "Balance map" figures): one marker
/// per initial state `(th1[i], th2[j], 0, 0)`, blue where the trajectory from it satisfied T(s),
/// orange where not.
///
/// `balanced` is indexed `[i][j]` like the grid. `subtitle` should state the criterion and the
/// fraction balanced (docs/evaluation.md#criterion: every report prints the criterion it used),
/// e.g. `"T(s): L2 < 0.1 over the last 10 steps — 17.3% balanced"`.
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
            .x_desc("initial θ₁ [rad]")
            .y_desc("initial θ₂ [rad]")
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
        for (want, colour) in [(false, NOT_BALANCED), (true, BALANCED)] {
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
            (BALANCED, format!("balanced ({n_balanced})")),
            (
                NOT_BALANCED,
                format!("not balanced ({})", n_total - n_balanced),
            ),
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

/// A heatmap of `z[ix][iy]` over the grid `x` × `y`, with a colour bar labelled `zlabel`
/// (viridis; perceptually uniform, so equal steps in the gate's output look like equal steps in
/// colour).
///
/// Used for the gate maps of docs/evaluation.md#gate-maps with `zrange = (0.0, 1.0)`: the colours
/// mean the same thing in every map. Values outside `zrange` get the end colours; NaN cells stay
/// blank. `x` and `y` must be strictly increasing (cells are bounded halfway between grid points).
// Mirrors the positional signature the figure scripts use; four of the arguments are labels.
#[allow(clippy::too_many_arguments)]
pub fn heatmap(
    stem: impl AsRef<Path>,
    x: &[f64],
    y: &[f64],
    z: &[Vec<f64>],
    title: &str,
    xlabel: &str,
    ylabel: &str,
    zlabel: &str,
    zrange: (f64, f64),
) -> Result<()> {
    let stem = stem.as_ref();
    Heatmap::new(x, y, z, [title, xlabel, ylabel, zlabel], zrange)
        .and_then(|figure| render(stem, &figure))
        .with_context(|| format!("heatmap {}", stem.display()))
}

struct Heatmap<'a> {
    z: &'a [Vec<f64>],
    /// `[title, xlabel, ylabel, zlabel]`
    labels: [&'a str; 4],
    zrange: (f64, f64),
    x_edges: Vec<f64>,
    y_edges: Vec<f64>,
}

impl<'a> Heatmap<'a> {
    fn new(
        x: &'a [f64],
        y: &'a [f64],
        z: &'a [Vec<f64>],
        labels: [&'a str; 4],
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
        let [title, xlabel, ylabel, zlabel] = self.labels;
        let body = header(root, title, None)?;
        let bar_width = 130;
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
            .set_label_area_size(LabelAreaPosition::Right, 80)
            .build_cartesian_2d(0.0..1.0, lo..hi)?;
        colour_bar
            .configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_desc(zlabel)
            .y_label_formatter(&|v| tick_label(*v, scientific_axis(lo..hi)))
            .label_style(font(TICK_PX))
            .axis_desc_style(font(AXIS_DESC_PX))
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
        // docs/evaluation.md#balance-map: th1 in linspace(0, 2pi, 41); the half-cell margin adds no
        // tick.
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
}
