//! What every figure shares: the embedded font, text styles, colours, axis ranges and tick
//! labels, and [`render`], which draws one figure to both `<stem>.png` and `<stem>.svg`.
//! Report layer (figures from plain data): imports only `io`, `env` (data types such as poses)
//! and the rest of `report`, never an algorithm.
//!
//! The font is compiled into the binary and rendered by `ab_glyph` (pure Rust), so plotting
//! needs no fontconfig or freetype on the machine: CI runners have only the Rust toolchain.

use std::ffi::OsString;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{Result, anyhow, bail};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// The one font family every text style names (registered from `assets/DejaVuSans.ttf`).
pub(crate) const FAMILY: &str = "DejaVu Sans";

const FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Font sizes in pixels, chosen so that an 800x600 figure stays readable when shrunk into a
/// two-column paper or a README.
pub(crate) const TITLE_PX: f64 = 24.0;
pub(crate) const SUBTITLE_PX: f64 = 16.0;
pub(crate) const AXIS_DESC_PX: f64 = 18.0;
pub(crate) const TICK_PX: f64 = 15.0;
pub(crate) const LEGEND_PX: f64 = 15.0;

/// Registers the embedded font with plotters, once per process.
///
/// plotters' `ab_glyph` backend looks fonts up by family name in a global table; a text style
/// naming an unregistered family fails at draw time, so every public plot calls this first.
pub(crate) fn register_font() -> Result<()> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FAMILY, FontStyle::Normal, FONT_BYTES)
                .map_err(|_| "assets/DejaVuSans.ttf is not a valid TrueType font".to_string())
        })
        .clone()
        .map_err(|e| anyhow!(e))
}

/// A text style in the embedded font.
pub(crate) fn font(px: f64) -> TextStyle<'static> {
    TextStyle::from((FAMILY, px).into_font()).color(&BLACK)
}

/// A figure that can draw itself on any plotters backend (bitmap or SVG).
pub(crate) trait Figure {
    /// Width and height in pixels.
    fn size(&self) -> (u32, u32);

    fn draw<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static;
}

/// `<stem>.<ext>`, appended rather than replacing an extension: a stem like `runs/seed0.5/map`
/// or `balance_map_td3.final` keeps its dots.
pub(crate) fn with_suffix(stem: &Path, ext: &str) -> PathBuf {
    let mut name = OsString::from(stem.as_os_str());
    name.push(".");
    name.push(ext);
    PathBuf::from(name)
}

/// Draws `figure` to `<stem>.png` and then `<stem>.svg`.
///
/// The parent directory must exist (it is the caller's run directory; creating directories
/// here would hide a mistyped path). If either file cannot be written, neither is left behind.
pub(crate) fn render(stem: &Path, figure: &impl Figure) -> Result<()> {
    register_font()?;
    let png = with_suffix(stem, "png");
    let svg = with_suffix(stem, "svg");
    draw_to(&png, BitMapBackend::new(&png, figure.size()), figure)?;
    if let Err(e) = draw_to(&svg, SVGBackend::new(&svg, figure.size()), figure) {
        let _ = fs::remove_file(&png);
        return Err(e);
    }
    Ok(())
}

fn draw_to<DB>(path: &Path, backend: DB, figure: &impl Figure) -> Result<()>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let root = backend.into_drawing_area();
    let drawn: Result<()> = (|| {
        root.fill(&WHITE)?;
        figure.draw(&root)?;
        root.present()?;
        Ok(())
    })();
    if let Err(e) = drawn {
        // Both backends write on drop as well; drop first so the removal is final.
        drop(root);
        let _ = fs::remove_file(path);
        return Err(e.context(format!("cannot write {}", path.display())));
    }
    Ok(())
}

/// Draws a centred title (and an optional smaller subtitle under it) across the top of `root`
/// and returns the area below it.
pub(crate) fn header<DB>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    subtitle: Option<&str>,
) -> Result<DrawingArea<DB, Shift>>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let height = if subtitle.is_some() { 62 } else { 40 };
    let (top, rest) = root.split_vertically(height);
    let centre = top.dim_in_pixel().0 as i32 / 2;
    let top_centre = Pos::new(HPos::Center, VPos::Top);
    if !title.is_empty() {
        top.draw(&Text::new(
            title.to_string(),
            (centre, 8),
            font(TITLE_PX).pos(top_centre),
        ))?;
    }
    if let Some(sub) = subtitle.filter(|s| !s.is_empty()) {
        top.draw(&Text::new(
            sub.to_string(),
            (centre, 38),
            font(SUBTITLE_PX)
                .color(&RGBColor(60, 60, 60))
                .pos(top_centre),
        ))?;
    }
    Ok(rest)
}

// ---------------------------------------------------------------------------------------------
// Colours

/// Matplotlib's "tab10" without its last two entries: 8 colours that stay distinct for
/// colour-blind readers and in greyscale print better than plotters' default palette.
const SERIES_COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),  // blue
    RGBColor(255, 127, 14),  // orange
    RGBColor(44, 160, 44),   // green
    RGBColor(214, 39, 40),   // red
    RGBColor(148, 103, 189), // purple
    RGBColor(140, 86, 75),   // brown
    RGBColor(227, 119, 194), // pink
    RGBColor(127, 127, 127), // grey
];

/// The colour of the `i`-th series; distinct for 8 series, cycling after that.
pub(crate) fn series_colour(i: usize) -> RGBColor {
    SERIES_COLOURS[i % SERIES_COLOURS.len()]
}

/// Shading for the intervals where the balance controller is in charge.
pub(crate) const BALANCE_SHADE: RGBColor = RGBColor(44, 160, 44);

/// Viridis sampled at 10 evenly spaced points (R's `viridis(10)`); linear interpolation
/// between them keeps the map perceptually uniform enough to read a gate's 0.5 crossing.
const VIRIDIS: [(u8, u8, u8); 10] = [
    (0x44, 0x01, 0x54),
    (0x48, 0x28, 0x78),
    (0x3e, 0x49, 0x89),
    (0x31, 0x68, 0x8e),
    (0x26, 0x82, 0x8e),
    (0x1f, 0x9e, 0x89),
    (0x35, 0xb7, 0x79),
    (0x6e, 0xce, 0x58),
    (0xb5, 0xde, 0x2b),
    (0xfd, 0xe7, 0x25),
];

/// Viridis colour of `t`, clamped to [0, 1].
pub(crate) fn viridis(t: f64) -> RGBColor {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let pos = t * (VIRIDIS.len() - 1) as f64;
    let i = (pos.floor() as usize).min(VIRIDIS.len() - 2);
    let f = pos - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    let mix = |p: u8, q: u8| (p as f64 + (q as f64 - p as f64) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

// ---------------------------------------------------------------------------------------------
// Ranges and ticks

/// Smallest and largest finite value, or `None` if there is none (empty or all NaN/inf).
pub(crate) fn finite_bounds(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// Widens `[lo, hi]` by `frac` of its span on each side so no curve sits on the frame, and
/// gives a single value a span of its own: plotters cannot place ticks on an empty range.
pub(crate) fn padded((lo, hi): (f64, f64), frac: f64) -> Result<(f64, f64)> {
    let span = hi - lo;
    let (lo, hi) = if span > f64::EPSILON * lo.abs().max(hi.abs()) {
        (lo - frac * span, hi + frac * span)
    } else {
        let d = if lo == 0.0 { 1.0 } else { 0.1 * lo.abs() };
        (lo - d, hi + d)
    };
    plottable_span((lo, hi))
}

/// `range` if plotters can lay an axis over it: finite, non-empty, and a finite width (an
/// infinite one makes plotters' tick placement loop or divide by zero).
pub(crate) fn plottable_span((lo, hi): (f64, f64)) -> Result<(f64, f64)> {
    if !(lo.is_finite() && hi.is_finite() && hi - lo > 0.0 && (hi - lo).is_finite()) {
        bail!("values span [{lo:e}, {hi:e}], too wide to plot");
    }
    Ok((lo, hi))
}

/// Like [`padded`] for a logarithmic axis (`lo > 0`): pads by 5% of the decades spanned, and
/// a single value by a factor of 2 either way.
pub(crate) fn padded_log((lo, hi): (f64, f64)) -> Result<(f64, f64)> {
    // In log space, so that a ratio like 1e300 / 1e-310 cannot overflow.
    let (a, b) = (lo.log10(), hi.log10());
    let pad = if b - a > 1e-6 {
        0.05 * (b - a)
    } else {
        2f64.log10()
    };
    // Near the ends of f64 the padding would underflow or overflow: go without it there.
    let lo = Some(10f64.powf(a - pad)).filter(|v| *v > 0.0).unwrap_or(lo);
    let hi = Some(10f64.powf(b + pad))
        .filter(|v| v.is_finite())
        .unwrap_or(hi);
    // plotters' log axis divides hi by lo and never ends its tick loop if that overflows.
    if !(lo > 0.0 && hi > lo && (hi / lo).is_finite()) {
        bail!("values span [{lo:e}, {hi:e}], too wide for a logarithmic axis");
    }
    Ok((lo, hi))
}

/// Whether an axis over `range` labels its ticks in scientific notation: when its largest
/// magnitude is at least 1e5 or below 1e-3, where plain numbers ("1500000", "0.00025") crowd
/// the axis. Decided per axis, not per tick, so "80000" never stands next to "1e5".
pub(crate) fn scientific_axis(range: std::ops::Range<f64>) -> bool {
    let m = range.start.abs().max(range.end.abs());
    m.is_finite() && m > 0.0 && !(1e-3..1e5).contains(&m)
}

/// Tick label with at most 4 significant digits: "0.25", "12.5", "1000", or with
/// `scientific` "2e6", "1.5e-4" ("0" stays "0").
pub(crate) fn tick_label(v: f64, scientific: bool) -> String {
    let a = v.abs();
    if a == 0.0 || !v.is_finite() {
        return if v.is_finite() {
            "0".into()
        } else {
            format!("{v}")
        };
    }
    if scientific {
        let s = format!("{v:.3e}");
        return match s.split_once('e') {
            Some((mantissa, exp)) => format!("{}e{exp}", trim_zeros(mantissa)),
            None => s,
        };
    }
    let decimals = (3 - a.log10().floor() as i32).clamp(0, 6) as usize;
    let s = trim_zeros(&format!("{v:.decimals$}")).to_string();
    if s == "-0" { "0".into() } else { s }
}

fn trim_zeros(s: &str) -> &str {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    }
}

/// Splits a polyline at non-finite points, so a NaN leaves a gap instead of a line to nowhere.
pub(crate) fn finite_segments(
    points: impl IntoIterator<Item = (f64, f64)>,
) -> Vec<Vec<(f64, f64)>> {
    let mut segments = Vec::new();
    let mut current = Vec::new();
    for (x, y) in points {
        if x.is_finite() && y.is_finite() {
            current.push((x, y));
        } else if !current.is_empty() {
            segments.push(std::mem::take(&mut current));
        }
    }
    if !current.is_empty() {
        segments.push(current);
    }
    segments
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_are_short() {
        let plain = [
            (0.0, "0"),
            (-0.0, "0"),
            (0.25, "0.25"),
            (0.1 + 0.2, "0.3"),
            (12.5, "12.5"),
            (-3.0, "-3"),
            (1000.0, "1000"),
            (25000.0, "25000"),
        ];
        for (v, want) in plain {
            assert_eq!(tick_label(v, false), want, "tick_label({v})");
        }
        let scientific = [
            (0.0, "0"),
            (2e6, "2e6"),
            (1.5e6, "1.5e6"),
            (80000.0, "8e4"),
            (600000.0000001, "6e5"),
            (1.5e-4, "1.5e-4"),
        ];
        for (v, want) in scientific {
            assert_eq!(tick_label(v, true), want, "tick_label({v}, sci)");
        }
        assert!(scientific_axis(0.0..2e5));
        assert!(scientific_axis(1e-5..1e-4));
        assert!(!scientific_axis(-10.0..99_999.0));
        assert!(!scientific_axis(0.0..0.0));
    }

    #[test]
    fn padding_gives_degenerate_ranges_a_span() {
        assert_eq!(padded((0.0, 0.0), 0.05).unwrap(), (-1.0, 1.0));
        let (lo, hi) = padded((5.0, 5.0), 0.05).unwrap();
        assert!(lo < 5.0 && hi > 5.0);
        let (lo, hi) = padded((0.0, 10.0), 0.1).unwrap();
        assert!((lo + 1.0).abs() < 1e-12 && (hi - 11.0).abs() < 1e-12);
        assert!(padded((-1e308, 1e308), 0.1).is_err());
        let (lo, hi) = padded_log((1.0, 1.0)).unwrap();
        assert!((lo - 0.5).abs() < 1e-12 && (hi - 2.0).abs() < 1e-12);
        let (lo, hi) = padded_log((f64::MAX, f64::MAX)).unwrap();
        assert!(lo > 0.0 && hi.is_finite() && hi > lo);
        assert!(padded_log((1e-300, 1e-200)).is_ok());
        assert!(padded_log((1e-300, 1e300)).is_err());
    }

    #[test]
    fn segments_break_at_nan() {
        let pts = [
            (0.0, 1.0),
            (1.0, f64::NAN),
            (2.0, 2.0),
            (3.0, 3.0),
            (f64::NAN, 0.0),
        ];
        let segs = finite_segments(pts);
        assert_eq!(segs, vec![vec![(0.0, 1.0)], vec![(2.0, 2.0), (3.0, 3.0)]]);
    }

    #[test]
    fn viridis_ends() {
        assert_eq!(viridis(0.0), RGBColor(0x44, 0x01, 0x54));
        assert_eq!(viridis(1.0), RGBColor(0xfd, 0xe7, 0x25));
        assert_eq!(viridis(7.0), viridis(1.0));
    }

    #[test]
    fn suffix_keeps_dots() {
        assert_eq!(
            with_suffix(Path::new("out/map.final"), "png"),
            PathBuf::from("out/map.final.png")
        );
    }
}
