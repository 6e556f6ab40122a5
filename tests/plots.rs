//! The figures of docs/evaluation.md on hand-made data: each writes a decodable PNG and an SVG with
//! its title, the balance map shows both of its colours, the learning-curve aggregation matches
//! hand-computed numbers, and bad input is an error naming the path, never a panic.
//!
//! Set `SSAC_KEEP_PLOTS=<dir>` to write the pictures there instead of a temporary directory,
//! to look at them.

use std::f64::consts::PI;
use std::fs;
use std::path::{Path, PathBuf};

use ssac::report::{
    CurveSeries, TrajectorySeries, aggregate_runs, balance_map, heatmap, learning_curves,
    line_plot, trajectory,
};

/// A directory for the pictures: `$SSAC_KEEP_PLOTS/<test>` if set, else a fresh temporary one
/// (the guard removes it when dropped).
fn out_dir(test: &str) -> (Option<tempfile::TempDir>, PathBuf) {
    match std::env::var_os("SSAC_KEEP_PLOTS") {
        Some(dir) => {
            let dir = PathBuf::from(dir).join(test);
            fs::create_dir_all(&dir).expect("create SSAC_KEEP_PLOTS directory");
            (None, dir)
        }
        None => {
            let tmp = tempfile::tempdir().expect("create temporary directory");
            let dir = tmp.path().to_path_buf();
            (Some(tmp), dir)
        }
    }
}

fn path_with(stem: &Path, ext: &str) -> PathBuf {
    PathBuf::from(format!("{}.{ext}", stem.display()))
}

/// Checks the PNG signature, a non-trivial size, and that it decodes; returns the pixels.
fn read_png(stem: &Path, size: (u32, u32)) -> image::RgbImage {
    let path = path_with(stem, "png");
    let bytes = fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    assert!(
        bytes.len() > 5_000,
        "{}: only {} bytes",
        path.display(),
        bytes.len()
    );
    let img = image::load_from_memory(&bytes)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    assert_eq!(img.dimensions(), size, "{}", path.display());
    img
}

/// Checks the SVG is an SVG and contains every one of `texts`; returns it.
fn read_svg(stem: &Path, texts: &[&str]) -> String {
    let path = path_with(stem, "svg");
    let svg = fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(svg.contains("<svg"), "{} is not an SVG", path.display());
    for text in texts {
        assert!(svg.contains(text), "{} lacks {text:?}", path.display());
    }
    svg
}

/// The directory holds exactly `<stem>.png` and `<stem>.svg`, for each stem given.
fn assert_only_files(dir: &Path, stems: &[&str]) {
    let mut found: Vec<String> = fs::read_dir(dir)
        .expect("read output directory")
        .map(|e| {
            e.expect("directory entry")
                .file_name()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    found.sort();
    let mut want: Vec<String> = stems
        .iter()
        .flat_map(|s| [format!("{s}.png"), format!("{s}.svg")])
        .collect();
    want.sort();
    assert_eq!(found, want);
}

fn count_pixels(img: &image::RgbImage, pred: impl Fn([u8; 3]) -> bool) -> usize {
    img.pixels().filter(|p| pred(p.0)).count()
}

/// Okabe–Ito orange (230, 159, 0): not balanced.
fn is_orange(p: [u8; 3]) -> bool {
    p[0] > 200 && (130..190).contains(&p[1]) && p[2] < 50
}

/// Okabe–Ito blue (0, 114, 178): balanced.
fn is_blue(p: [u8; 3]) -> bool {
    p[0] < 40 && (90..140).contains(&p[1]) && p[2] > 150
}

fn linspace(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|k| lo + (hi - lo) * k as f64 / (n - 1) as f64)
        .collect()
}

/// Error message with its whole context chain.
fn message(e: anyhow::Error) -> String {
    format!("{e:#}")
}

// ---------------------------------------------------------------------------------------------
// Balance map

#[test]
fn balance_map_shows_both_colours() {
    let (_guard, dir) = out_dir("balance_map");
    let th1 = linspace(0.0, 2.0 * PI, 9);
    let th2 = linspace(-PI, PI, 7);
    // Balanced near the upright (th1 = pi/2, th2 = 0) only.
    let grid = |f: &dyn Fn(f64, f64) -> bool| -> Vec<Vec<bool>> {
        th1.iter()
            .map(|&a| th2.iter().map(|&b| f(a, b)).collect())
            .collect()
    };
    let mixed = grid(&|a, b| (a - PI / 2.0).abs() < 1.0 && b.abs() < 1.5);
    let all = grid(&|_, _| true);

    let stem = dir.join("mixed");
    let subtitle = "T(s): L2 < 0.1 over the last 10 steps — 14.3% balanced";
    balance_map(&stem, &th1, &th2, &mixed, "Balance map (test)", subtitle).unwrap();
    let img = read_png(&stem, (800, 600));
    // The subtitle's "<" must be escaped, or the SVG is not well-formed.
    read_svg(
        &stem,
        &["Balance map (test)", "L2 &lt; 0.1", "not balanced"],
    );
    let orange_mixed = count_pixels(&img, is_orange);
    let blue_mixed = count_pixels(&img, is_blue);
    assert!(orange_mixed > 1_000, "only {orange_mixed} orange pixels");
    assert!(blue_mixed > 1_000, "only {blue_mixed} blue pixels");

    let stem = dir.join("all");
    balance_map(&stem, &th1, &th2, &all, "All balanced", "").unwrap();
    let img = read_png(&stem, (800, 600));
    // Only the legend's orange dot is left; every cell's blue dot is added.
    let orange_all = count_pixels(&img, is_orange);
    assert!(
        orange_all < orange_mixed / 4,
        "{orange_all} orange vs {orange_mixed}"
    );
    assert!(count_pixels(&img, is_blue) > blue_mixed);

    assert_only_files(&dir, &["mixed", "all"]);
}

#[test]
fn balance_map_full_paper_grid_and_nan() {
    let (_guard, dir) = out_dir("balance_map_41");
    let mut th1 = linspace(0.0, 2.0 * PI, 41);
    let th2 = linspace(-PI, PI, 41);
    let balanced: Vec<Vec<bool>> = (0..41)
        .map(|i| (0..41).map(|j| (i * 7 + j * 3) % 5 == 0).collect())
        .collect();
    th1[3] = f64::NAN; // one column of markers skipped, not a panic
    let stem = dir.join("map41");
    balance_map(
        &stem,
        &th1,
        &th2,
        &balanced,
        "Balance map 41x41",
        "20% balanced",
    )
    .unwrap();
    read_png(&stem, (800, 600));
    read_svg(&stem, &["Balance map 41x41", "20% balanced"]);
}

#[test]
fn balance_map_rejects_bad_input() {
    let (_guard, dir) = out_dir("balance_map_bad");
    let stem = dir.join("bad");
    let e = balance_map(&stem, &[], &[0.0], &[], "t", "s").unwrap_err();
    let msg = message(e);
    assert!(msg.contains("th1 is empty"), "{msg}");
    assert!(msg.contains(&stem.display().to_string()), "{msg}");

    let e = balance_map(&stem, &[0.0, 1.0], &[0.0], &[vec![true]], "t", "s").unwrap_err();
    assert!(message(e).contains("balanced has 1 rows"));
    let e = balance_map(&stem, &[0.0], &[0.0, 1.0], &[vec![true]], "t", "s").unwrap_err();
    assert!(message(e).contains("balanced[0] has 1 entries"));
    let e = balance_map(&stem, &[f64::NAN], &[0.0], &[vec![true]], "t", "s").unwrap_err();
    assert!(message(e).contains("th1 has no finite value"));
    assert_only_files(&dir, &[]);
}

#[test]
fn balance_map_single_cell() {
    let (_guard, dir) = out_dir("balance_map_single");
    let stem = dir.join("one");
    balance_map(
        &stem,
        &[1.0],
        &[0.0],
        &[vec![false]],
        "One cell",
        "0% balanced",
    )
    .unwrap();
    read_png(&stem, (800, 600));
}

// ---------------------------------------------------------------------------------------------
// Heatmap

#[test]
fn heatmap_gate_map() {
    let (_guard, dir) = out_dir("heatmap");
    let x = linspace(0.0, 2.0 * PI, 41);
    let y = linspace(-PI, PI, 31);
    let mut z: Vec<Vec<f64>> = x
        .iter()
        .map(|&a| {
            y.iter()
                .map(|&b| 1.0 / (1.0 + (4.0 * ((a - PI / 2.0).powi(2) + b * b - 1.0)).exp()))
                .collect()
        })
        .collect();
    z[0][0] = f64::NAN; // blank cell
    z[1][0] = 7.0; // clamped to the top colour
    let stem = dir.join("gate");
    heatmap(
        &stem,
        &x,
        &y,
        &z,
        "Gate output, dθ₁/dt = dθ₂/dt = 0",
        "θ₁ [rad]",
        "θ₂ [rad]",
        "G(s)",
        (0.0, 1.0),
    )
    .unwrap();
    let img = read_png(&stem, (800, 600));
    read_svg(
        &stem,
        &["Gate output, dθ₁/dt = dθ₂/dt = 0", "θ₁ [rad]", "G(s)"],
    );
    // Both ends of viridis appear (the cells and the colour bar).
    let near = |p: [u8; 3], q: [u8; 3]| p.iter().zip(q).all(|(&a, b)| a.abs_diff(b) < 12);
    assert!(count_pixels(&img, |p| near(p, [0xfd, 0xe7, 0x25])) > 100);
    assert!(count_pixels(&img, |p| near(p, [0x44, 0x01, 0x54])) > 100);
    assert_only_files(&dir, &["gate"]);
}

#[test]
fn heatmap_rejects_bad_input() {
    let (_guard, dir) = out_dir("heatmap_bad");
    let stem = dir.join("bad");
    let z = vec![vec![0.5; 2]; 2];
    let e = heatmap(
        &stem,
        &[0.0, 1.0],
        &[0.0, 1.0],
        &z,
        "t",
        "x",
        "y",
        "z",
        (1.0, 1.0),
    )
    .unwrap_err();
    assert!(message(e).contains("zrange"));
    let e = heatmap(
        &stem,
        &[1.0, 0.0],
        &[0.0, 1.0],
        &z,
        "t",
        "x",
        "y",
        "z",
        (0.0, 1.0),
    )
    .unwrap_err();
    assert!(message(e).contains("strictly increasing"));
    let e = heatmap(&stem, &[], &[0.0], &[], "t", "x", "y", "z", (0.0, 1.0)).unwrap_err();
    assert!(message(e).contains("x is empty"));
    assert_only_files(&dir, &[]);
}

// ---------------------------------------------------------------------------------------------
// Trajectory

/// A made-up rollout: 50 agent steps of 0.2 s, 20 substeps each; the balance controller takes
/// over at step 30 and then changes the torque every substep.
struct Rollout {
    t_sub: Vec<f64>,
    th1: Vec<f64>,
    th2: Vec<f64>,
    u_sub: Vec<f64>,
    t_step: Vec<f64>,
    torque: Vec<f64>,
    balance_on: Vec<bool>,
}

fn rollout() -> Rollout {
    let (steps, sub, dt) = (50usize, 20usize, 0.01);
    let t_step: Vec<f64> = (0..steps).map(|i| i as f64 * 0.2).collect();
    let balance_on: Vec<bool> = (0..steps).map(|i| i >= 30).collect();
    let swing: Vec<f64> = (0..steps).map(|i| 25.0 * (i as f64 * 0.9).sin()).collect();
    let t_sub: Vec<f64> = (0..steps * sub).map(|k| k as f64 * dt).collect();
    let th1: Vec<f64> = t_sub
        .iter()
        .map(|&t| -PI / 2.0 + PI * (1.0 - (-t / 3.0).exp()))
        .collect();
    let th2: Vec<f64> = t_sub
        .iter()
        .map(|&t| 2.0 * (2.0 * t).sin() * (-t / 4.0).exp())
        .collect();
    // Under the LQR the torque changes every substep; the agent-step torque is its first value.
    let u_sub: Vec<f64> = (0..steps * sub)
        .map(|k| {
            let i = k / sub;
            let t = k as f64 * dt;
            if i < 30 {
                swing[i]
            } else {
                -12.0 * (9.0 * (t - 6.0)).cos() * (-(t - 6.0) / 0.8).exp()
            }
        })
        .collect();
    let torque: Vec<f64> = (0..steps).map(|i| u_sub[i * sub]).collect();
    Rollout {
        t_sub,
        th1,
        th2,
        u_sub,
        t_step,
        torque,
        balance_on,
    }
}

#[test]
fn trajectory_two_panels() {
    let (_guard, dir) = out_dir("trajectory");
    let r = rollout();
    let series = TrajectorySeries {
        t_sub: &r.t_sub,
        th1: &r.th1,
        th2: &r.th2,
        t_step: &r.t_step,
        torque: &r.torque,
        balance_on: &r.balance_on,
        torque_sub: Some((&r.t_sub, &r.u_sub)),
    };
    let stem = dir.join("traj");
    trajectory(&stem, &series, "SSAC from [-π/2, 0, 0, 0]").unwrap();
    read_png(&stem, (900, 700));
    read_svg(
        &stem,
        &[
            "SSAC from [-π/2, 0, 0, 0]",
            "balance controller in charge",
            "torque [N·m]",
            "time [s]",
            "θ₁",
        ],
    );

    // Without the substep torque, with NaN here and there, and never balancing.
    let mut th1 = r.th1.clone();
    th1[100] = f64::NAN;
    let mut torque = r.torque.clone();
    torque[5] = f64::NAN;
    let off = vec![false; r.t_step.len()];
    let series = TrajectorySeries {
        th1: &th1,
        torque: &torque,
        balance_on: &off,
        torque_sub: None,
        ..series
    };
    let stem = dir.join("traj_plain");
    trajectory(&stem, &series, "Swing-up only").unwrap();
    read_png(&stem, (900, 700));
    let svg = read_svg(&stem, &["Swing-up only"]);
    assert!(!svg.contains("balance controller in charge"));
    assert_only_files(&dir, &["traj", "traj_plain"]);
}

#[test]
fn trajectory_degenerate_and_bad_input() {
    let (_guard, dir) = out_dir("trajectory_bad");
    // A single substep and a single agent step: a picture, not a panic.
    let one = TrajectorySeries {
        t_sub: &[0.0],
        th1: &[-PI / 2.0],
        th2: &[0.0],
        t_step: &[0.0],
        torque: &[3.0],
        balance_on: &[true],
        torque_sub: None,
    };
    let stem = dir.join("one");
    trajectory(&stem, &one, "One step").unwrap();
    read_png(&stem, (900, 700));

    let stem = dir.join("bad");
    let e = trajectory(&stem, &TrajectorySeries { t_sub: &[], ..one }, "t").unwrap_err();
    assert!(message(e).contains("t_sub is empty"));
    let e = trajectory(
        &stem,
        &TrajectorySeries {
            th2: &[0.0, 1.0],
            ..one
        },
        "t",
    )
    .unwrap_err();
    assert!(message(e).contains("expected one per substep"));
    let e = trajectory(
        &stem,
        &TrajectorySeries {
            balance_on: &[],
            ..one
        },
        "t",
    )
    .unwrap_err();
    let msg = message(e);
    assert!(msg.contains("expected one per agent step"), "{msg}");
    assert!(msg.contains(&stem.display().to_string()), "{msg}");
    let e = trajectory(
        &stem,
        &TrajectorySeries {
            torque_sub: Some((&[0.0], &[])),
            ..one
        },
        "t",
    )
    .unwrap_err();
    assert!(message(e).contains("per-substep torque"));
    assert_only_files(&dir, &["one"]);
}

// ---------------------------------------------------------------------------------------------
// Learning curves

#[test]
fn aggregate_runs_matches_hand_computation() {
    // Seed A: y = 2x, smoothed over 2 points -> [0, 1, 3, 5] at x = 0, 1, 2, 3.
    // Seed B: constant 1 at x = 0.5 .. 3.5. Common range [0.5, 3], grid 0.5, 1.75, 3.
    // A there: 0.5, 2.5, 5; B: 1, 1, 1.
    let runs = vec![
        (vec![0.0, 1.0, 2.0, 3.0], vec![0.0, 2.0, 4.0, 6.0]),
        (vec![0.5, 1.5, 2.5, 3.5], vec![1.0, 1.0, 1.0, 1.0]),
    ];
    let c = aggregate_runs("SSAC", &runs, 3, 2, 10.0).unwrap();
    let close = |a: &[f64], b: &[f64]| {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    };
    assert_eq!(c.label, "SSAC");
    assert!(close(&c.x, &[10.5, 11.75, 13.0]), "{:?}", c.x);
    assert!(close(&c.mean, &[0.75, 1.75, 3.0]), "{:?}", c.mean);
    assert!(close(&c.lo, &[0.5, 1.0, 1.0]), "{:?}", c.lo);
    assert!(close(&c.hi, &[1.0, 2.5, 5.0]), "{:?}", c.hi);

    // No smoothing, one seed: the seed itself, resampled.
    let c = aggregate_runs("one", &runs[..1], 4, 0, 0.0).unwrap();
    assert!(close(&c.mean, &[0.0, 2.0, 4.0, 6.0]), "{:?}", c.mean);
    assert_eq!(c.lo, c.mean);
    assert_eq!(c.hi, c.mean);

    // NaN points are dropped before smoothing: A without its NaN equals A at x = 0, 2, 3.
    let with_nan = vec![(vec![0.0, 1.0, 2.0, 3.0], vec![0.0, f64::NAN, 4.0, 6.0])];
    let c = aggregate_runs("nan", &with_nan, 4, 1, 0.0).unwrap();
    assert!(close(&c.mean, &[0.0, 2.0, 4.0, 6.0]), "{:?}", c.mean);
}

#[test]
fn aggregate_runs_rejects_bad_input() {
    let msg = |r: anyhow::Result<CurveSeries>| message(r.unwrap_err());
    assert!(msg(aggregate_runs("A", &[], 10, 1, 0.0)).contains("no runs"));
    let runs = vec![(vec![0.0, 1.0], vec![1.0, 2.0])];
    assert!(msg(aggregate_runs("A", &runs, 0, 1, 0.0)).contains("n_points"));
    let bad_len = vec![(vec![0.0, 1.0], vec![1.0])];
    assert!(msg(aggregate_runs("A", &bad_len, 5, 1, 0.0)).contains("run 0 has 2 x values"));
    let decreasing = vec![(vec![0.0, 2.0, 1.0], vec![1.0, 2.0, 3.0])];
    assert!(msg(aggregate_runs("A", &decreasing, 5, 1, 0.0)).contains("decreases"));
    let disjoint = vec![
        (vec![0.0, 1.0], vec![1.0, 2.0]),
        (vec![2.0, 3.0], vec![1.0, 2.0]),
    ];
    assert!(msg(aggregate_runs("A", &disjoint, 5, 1, 0.0)).contains("share no x range"));
    let all_nan = vec![(vec![0.0], vec![f64::NAN])];
    assert!(msg(aggregate_runs("A", &all_nan, 5, 1, 0.0)).contains("no finite points"));
}

#[test]
fn learning_curves_bands_and_legend() {
    let (_guard, dir) = out_dir("learning_curves");
    // Three algorithms, four seeds each, episodes every 50 environment steps.
    let algos = ["SSAC", "SAC", "TD3"];
    let series: Vec<CurveSeries> = algos
        .iter()
        .enumerate()
        .map(|(a, name)| {
            let runs: Vec<(Vec<f64>, Vec<f64>)> = (0..4)
                .map(|seed| {
                    let x: Vec<f64> = (1..=400).map(|k| (k * 50) as f64).collect();
                    let y = x
                        .iter()
                        .enumerate()
                        .map(|(k, &s)| {
                            let level = (90.0 - 25.0 * a as f64) * (0.9 + 0.07 * seed as f64);
                            let noise = 8.0 * ((k * (seed + 3) + a * 17) as f64).sin();
                            level * (1.0 - (-s / 5_000.0).exp()) + noise
                        })
                        .collect();
                    (x, y)
                })
                .collect();
            let shift = if *name == "SSAC" { 2_000.0 } else { 0.0 };
            aggregate_runs(name, &runs, 200, 20, shift).unwrap()
        })
        .collect();
    let stem = dir.join("curves");
    learning_curves(
        &stem,
        &series,
        "Learning curves",
        "environment steps",
        "episode return",
    )
    .unwrap();
    read_png(&stem, (800, 600));
    read_svg(
        &stem,
        &[
            "Learning curves",
            "SSAC",
            "TD3",
            "environment steps",
            "<polygon",
        ],
    );

    // One point and NaN in the band: drawn, not a panic.
    let odd = vec![
        CurveSeries {
            label: "single".into(),
            x: vec![1.0],
            mean: vec![2.0],
            lo: vec![1.0],
            hi: vec![3.0],
        },
        CurveSeries {
            label: "gappy".into(),
            x: vec![0.0, 1.0, 2.0, 3.0],
            mean: vec![1.0, f64::NAN, 2.0, 2.5],
            lo: vec![0.5, 0.5, f64::NAN, 2.0],
            hi: vec![1.5, 1.5, 2.5, 3.0],
        },
    ];
    let stem = dir.join("odd");
    learning_curves(&stem, &odd, "Odd curves", "x", "y").unwrap();
    read_png(&stem, (800, 600));
    assert_only_files(&dir, &["curves", "odd"]);
}

#[test]
fn learning_curves_reject_bad_input() {
    let (_guard, dir) = out_dir("learning_curves_bad");
    let stem = dir.join("bad");
    let e = learning_curves(&stem, &[], "t", "x", "y").unwrap_err();
    let msg = message(e);
    assert!(msg.contains("no curves"), "{msg}");
    assert!(msg.contains(&stem.display().to_string()), "{msg}");
    let empty = CurveSeries {
        label: "empty".into(),
        x: vec![],
        mean: vec![],
        lo: vec![],
        hi: vec![],
    };
    let e = learning_curves(&stem, &[empty], "t", "x", "y").unwrap_err();
    assert!(message(e).contains("has no points"));
    let ragged = CurveSeries {
        label: "ragged".into(),
        x: vec![0.0, 1.0],
        mean: vec![0.0, 1.0],
        lo: vec![0.0],
        hi: vec![0.0, 1.0],
    };
    let e = learning_curves(&stem, &[ragged], "t", "x", "y").unwrap_err();
    assert!(message(e).contains("x, mean, lo and hi"));
    assert_only_files(&dir, &[]);
}

#[test]
fn eight_distinct_colours() {
    let (_guard, dir) = out_dir("eight_curves");
    let series: Vec<CurveSeries> = (0..8)
        .map(|k| {
            let x = linspace(0.0, 1e6, 50);
            let mean: Vec<f64> = x.iter().map(|&s| k as f64 * 10.0 + s / 1e5).collect();
            CurveSeries {
                label: format!("run {k}"),
                lo: mean.iter().map(|m| m - 3.0).collect(),
                hi: mean.iter().map(|m| m + 3.0).collect(),
                x,
                mean,
            }
        })
        .collect();
    let stem = dir.join("eight");
    learning_curves(
        &stem,
        &series,
        "Eight curves",
        "environment steps",
        "return",
    )
    .unwrap();
    let svg = read_svg(&stem, &["run 7"]);
    // Each series' line has its own stroke colour.
    let mut strokes: Vec<&str> = svg
        .match_indices("stroke=\"#")
        .map(|(i, _)| &svg[i + 8..i + 15])
        .collect();
    strokes.sort();
    strokes.dedup();
    assert!(strokes.len() >= 8, "{strokes:?}");
}

// ---------------------------------------------------------------------------------------------
// Line plot

#[test]
fn line_plot_linear_and_log() {
    let (_guard, dir) = out_dir("line_plot");
    let x = linspace(0.0, 2e5, 100);
    let loss: Vec<f64> = x.iter().map(|&s| 10.0 * (-s / 3e4).exp() + 1e-3).collect();
    let mut alpha_loss: Vec<f64> = x.iter().map(|&s| 0.5 * (-s / 8e4).exp()).collect();
    alpha_loss[10] = 0.0; // not placeable on a log axis: skipped
    alpha_loss[11] = -1.0;
    alpha_loss[12] = f64::NAN;
    let series = vec![
        ("q1 loss".to_string(), x.clone(), loss),
        ("alpha loss".to_string(), x.clone(), alpha_loss),
    ];
    let stem = dir.join("losses_log");
    line_plot(&stem, &series, "Losses", "environment steps", "loss", true).unwrap();
    read_png(&stem, (800, 600));
    read_svg(&stem, &["Losses", "q1 loss", "alpha loss"]);

    let stem = dir.join("losses");
    line_plot(
        &stem,
        &series,
        "Losses (linear)",
        "environment steps",
        "loss",
        false,
    )
    .unwrap();
    read_png(&stem, (800, 600));

    // A constant series: the axis gets a span of its own.
    let flat = vec![(
        "balanced episodes".to_string(),
        vec![0.0, 1.0, 2.0],
        vec![3.0; 3],
    )];
    let stem = dir.join("flat");
    line_plot(&stem, &flat, "Balanced episodes", "episode", "count", false).unwrap();
    read_png(&stem, (800, 600));
    assert_only_files(&dir, &["losses_log", "losses", "flat"]);
}

#[test]
fn line_plot_rejects_bad_input() {
    let (_guard, dir) = out_dir("line_plot_bad");
    let stem = dir.join("bad");
    assert!(
        message(line_plot(&stem, &[], "t", "x", "y", false).unwrap_err()).contains("no series")
    );
    let ragged = vec![("a".to_string(), vec![0.0, 1.0], vec![1.0])];
    assert!(
        message(line_plot(&stem, &ragged, "t", "x", "y", false).unwrap_err())
            .contains("2 x values")
    );
    let nonpositive = vec![("a".to_string(), vec![0.0, 1.0], vec![0.0, -1.0])];
    let msg = message(line_plot(&stem, &nonpositive, "t", "x", "y", true).unwrap_err());
    assert!(msg.contains("positive"), "{msg}");
    let all_nan = vec![("a".to_string(), vec![0.0], vec![f64::NAN])];
    assert!(line_plot(&stem, &all_nan, "t", "x", "y", false).is_err());
    assert_only_files(&dir, &[]);
}

// ---------------------------------------------------------------------------------------------
// Files

#[test]
fn missing_directory_is_an_error_with_the_path() {
    let (_guard, dir) = out_dir("missing_dir");
    let stem = dir.join("no_such_dir").join("map");
    let e = balance_map(&stem, &[0.0], &[0.0], &[vec![true]], "t", "s").unwrap_err();
    let msg = message(e);
    assert!(msg.contains("no_such_dir"), "{msg}");
    assert!(!dir.join("no_such_dir").exists());
    assert_only_files(&dir, &[]);
}

#[test]
fn stem_keeps_its_dots() {
    let (_guard, dir) = out_dir("dotted_stem");
    let stem = dir.join("map.final");
    balance_map(&stem, &[0.0], &[0.0], &[vec![true]], "t", "s").unwrap();
    assert_only_files(&dir, &["map.final"]);
}

#[test]
fn extreme_values_are_a_picture_or_an_error() {
    let (_guard, dir) = out_dir("extreme");
    let cases: [(&str, Vec<f64>); 7] = [
        ("ulps", vec![1.0, 1.0 + 3.0 * f64::EPSILON]),
        ("denormal", vec![1e-310, 2e-310]),
        ("decades", vec![1e-300, 1e300]),
        ("huge_narrow", vec![1e300, 1.000_000_1e300]),
        ("huge_wide", vec![-1e300, 1e300]),
        ("max", vec![-f64::MAX, f64::MAX]),
        ("inf", vec![f64::INFINITY, 1.0, f64::NEG_INFINITY]),
    ];
    for (name, y) in cases {
        let x: Vec<f64> = (0..y.len()).map(|i| i as f64).collect();
        let series = vec![(name.to_string(), x, y)];
        // Either outcome is fine; a panic or a hang is not.
        let _ = line_plot(dir.join(name), &series, name, "x", "y", false);
        let _ = line_plot(
            dir.join(format!("{name}_log")),
            &series,
            name,
            "x",
            "y",
            true,
        );
    }
    let huge = [-f64::MAX, f64::MAX];
    let z = vec![vec![0.5; 2]; 2];
    assert!(
        heatmap(
            dir.join("h"),
            &huge,
            &[0.0, 1.0],
            &z,
            "t",
            "x",
            "y",
            "z",
            (0.0, 1.0)
        )
        .is_err()
    );
    let b = vec![vec![true; 2]; 2];
    assert!(balance_map(dir.join("b"), &huge, &[0.0, 1.0], &b, "t", "s").is_err());
    let one = [0.0];
    let traj = TrajectorySeries {
        t_sub: &one,
        th1: &one,
        th2: &one,
        t_step: &one,
        torque: &[f64::MAX],
        balance_on: &[false],
        torque_sub: Some((&[0.0], &[-f64::MAX])),
    };
    assert!(trajectory(dir.join("t"), &traj, "t").is_err());
}

/// Points every pixel or so along the SVG's polylines and polygons (their outlines), so a test
/// can see where lines run, not only where their vertices are.
fn svg_points(svg: &str) -> Vec<(f64, f64)> {
    let mut points = Vec::new();
    for piece in svg.split("points=\"").skip(1) {
        let list = piece.split('"').next().unwrap_or("");
        let vertices: Vec<(f64, f64)> = list
            .split_whitespace()
            .filter_map(|pair| pair.split_once(','))
            .map(|(x, y)| (x.parse().unwrap(), y.parse().unwrap()))
            .collect();
        for w in vertices.windows(2) {
            let ((x0, y0), (x1, y1)) = (w[0], w[1]);
            let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
            for k in 0..=n {
                let f = k as f64 / n as f64;
                points.push((x0 + f * (x1 - x0), y0 + f * (y1 - y0)));
            }
        }
    }
    points
}

/// `(x, y)` of the `<text>` element whose content is `label`.
fn svg_text_position(svg: &str, label: &str) -> (f64, f64) {
    let end = svg.find(label).expect("label in the SVG");
    let start = svg[..end].rfind("<text").unwrap();
    let attr = |name: &str| -> f64 {
        let tag = &svg[start..end];
        let at = tag.find(&format!(" {name}=\"")).unwrap() + name.len() + 3;
        tag[at..].split('"').next().unwrap().parse().unwrap()
    };
    (attr("x"), attr("y"))
}

#[test]
fn legends_cover_no_data() {
    let (_guard, dir) = out_dir("legend_placement");
    // Curves that fill the whole plot, corners included: no corner is free for a legend.
    let x = linspace(0.0, 1e5, 200);
    let zigzag = |phase: usize| -> Vec<f64> {
        (0..x.len())
            .map(|k| [0.0, 100.0][(k + phase) % 2])
            .collect()
    };
    let series: Vec<CurveSeries> = (0..2)
        .map(|k| CurveSeries {
            label: format!("curve {k}"),
            x: x.clone(),
            mean: zigzag(k),
            lo: vec![0.0; x.len()],
            hi: vec![100.0; x.len()],
        })
        .collect();
    let stem = dir.join("full");
    learning_curves(&stem, &series, "Full", "steps", "return").unwrap();
    let svg = read_svg(&stem, &["curve 0", "curve 1"]);
    let points = svg_points(&svg);
    for label in ["curve 0", "curve 1"] {
        let (tx, ty) = svg_text_position(&svg, label);
        // The entry: a 22 px line sample left of the text, the text about 60 px wide.
        let in_entry =
            |&(x, y): &(f64, f64)| (y - ty).abs() < 10.0 && x > tx - 30.0 && x < tx + 70.0;
        let is_sample = |&(x, y): &(f64, f64)| y == ty && x >= tx - 28.0 && x <= tx - 6.0;
        let covered: Vec<_> = points
            .iter()
            .filter(|p| in_entry(p) && !is_sample(p))
            .collect();
        assert!(
            covered.is_empty(),
            "{label} at ({tx}, {ty}) covers {covered:?}"
        );
    }
    assert_only_files(&dir, &["full"]);
}
