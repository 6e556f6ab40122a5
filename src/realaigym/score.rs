//! The performance leaderboard's metrics and scores (docs/realaigym.md "Performance"): a
//! trajectory in the leaderboard's CSV format in, success, swing-up time, the five v2 metrics,
//! the two v1-only metrics and the scores v2 and v1 out.
//!
//! Every formula is DFKI's `leaderboard.py` / `calculate_leaderboard_score.py` as read, and the
//! test `tests/realaigym.rs` recomputes the published metrics and `RealAI Score` of three
//! leaderboard trajectories to a relative 1e-9.

use std::f64::consts::PI;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::Serialize;

/// The CSV header the leaderboard writes and reads (DFKI convention: q1 from hanging down).
pub const CSV_HEADER: &str = "time,pos_meas1,pos_meas2,vel_meas1,vel_meas2,tau_con1,tau_con2";

/// The run length the performance protocol simulates (s).
pub const T_FINAL: f64 = 10.0;

/// One run as the leaderboard stores it: row k is the time t_k, the state x_k at t_k and the
/// torque applied on [t_k, t_k+1) (both joints; the passive one is 0).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    pub t: Vec<f64>,
    /// [q1, q2, q1dot, q2dot] in DFKI's convention (rad, rad/s).
    pub x: Vec<[f64; 4]>,
    /// Applied torque [tau1, tau2] (N m).
    pub tau: Vec<[f64; 2]>,
}

impl Trajectory {
    pub fn len(&self) -> usize {
        self.t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Parses the leaderboard's CSV. `origin` names the source in errors (a file path).
    ///
    /// Hand-written rather than with the `csv` crate: the format is seven numeric columns
    /// under one fixed header, and the checks that matter (header, column count, finite
    /// numbers, increasing time) are ours either way.
    pub fn parse_csv(text: &str, origin: &str) -> Result<Self> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let (_, header) = lines
            .next()
            .with_context(|| format!("{origin}: empty file, expected the header {CSV_HEADER}"))?;
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let expected: Vec<&str> = CSV_HEADER.split(',').collect();
        if names != expected {
            bail!("{origin}: line 1 is `{header}`, expected the header `{CSV_HEADER}`");
        }
        let mut traj = Trajectory::default();
        for (i, line) in lines {
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() != 7 {
                bail!(
                    "{origin}: line {} has {} columns, expected 7 ({CSV_HEADER})",
                    i + 1,
                    fields.len()
                );
            }
            let mut v = [0.0f64; 7];
            for (c, f) in fields.iter().enumerate() {
                v[c] = f.parse().with_context(|| {
                    format!(
                        "{origin}: line {}, column `{}`: `{f}` is not a number",
                        i + 1,
                        expected[c]
                    )
                })?;
                if !v[c].is_finite() {
                    bail!(
                        "{origin}: line {}, column `{}`: `{f}` is not finite",
                        i + 1,
                        expected[c]
                    );
                }
            }
            if let Some(&last) = traj.t.last()
                && v[0] <= last
            {
                bail!(
                    "{origin}: line {}: time {} does not increase (previous row {last})",
                    i + 1,
                    v[0]
                );
            }
            traj.t.push(v[0]);
            traj.x.push([v[1], v[2], v[3], v[4]]);
            traj.tau.push([v[5], v[6]]);
        }
        if traj.len() < 3 {
            bail!(
                "{origin}: {} data rows, expected at least 3 (the leaderboard's runs have 5000)",
                traj.len()
            );
        }
        Ok(traj)
    }

    pub fn read_csv(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse_csv(&text, &path.display().to_string())
    }

    /// The CSV text in the leaderboard's format (numpy's `%.18e`, so files we write can be
    /// submitted and read back bit for bit).
    pub fn to_csv(&self) -> String {
        let mut s = String::with_capacity(self.len() * 180);
        s.push_str(CSV_HEADER);
        s.push('\n');
        for k in 0..self.len() {
            let x = self.x[k];
            let u = self.tau[k];
            let row = [self.t[k], x[0], x[1], x[2], x[3], u[0], u[1]];
            for (c, v) in row.iter().enumerate() {
                if c > 0 {
                    s.push(',');
                }
                s.push_str(&numpy_e18(*v));
            }
            s.push('\n');
        }
        s
    }

    pub fn write_csv(&self, path: &Path) -> Result<()> {
        crate::io::write_atomic(path, self.to_csv().as_bytes())
    }
}

/// `%.18e` as C's printf writes it (at least two exponent digits, explicit sign).
fn numpy_e18(v: f64) -> String {
    let s = format!("{v:.18e}");
    let (mant, exp) = s.split_once('e').unwrap_or((&s, "0"));
    let (sign, digits) = match exp.strip_prefix('-') {
        Some(d) => ('-', d),
        None => ('+', exp),
    };
    let mut out = String::with_capacity(26);
    let _ = write!(out, "{mant}e{sign}{digits:0>2}");
    out
}

/// The tip height above the shoulder, DFKI convention (q1 from hanging down).
pub fn tip_height(l: [f64; 2], q: [f64; 2]) -> f64 {
    -l[0] * q[0].cos() - l[1] * (q[0] + q[1]).cos()
}

/// The height the leaderboards count as "up": 0.9 (l1 + l2) above the shoulder.
pub fn up_height(l: [f64; 2]) -> f64 {
    0.9 * (l[0] + l[1])
}

impl Trajectory {
    /// The tip height of every row ([`tip_height`]).
    pub fn tip_heights(&self, l: [f64; 2]) -> Vec<f64> {
        self.x.iter().map(|x| tip_height(l, [x[0], x[1]])).collect()
    }

    /// Whether each row is "up": its tip above [`up_height`].
    pub fn up_rows(&self, l: [f64; 2]) -> Vec<bool> {
        let goal = up_height(l);
        self.tip_heights(l).into_iter().map(|h| h > goal).collect()
    }
}

/// The metrics of one trajectory. v2 uses the first five after `success`; v1 all seven.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Metrics {
    /// The tip is above 0.9 (l1 + l2) at row N-2 (t = 9.996 s for 5000 rows).
    pub success: bool,
    /// Start of the last uninterrupted run of "up" rows reaching row N-2 (s); `None` when
    /// the run fails, or is shorter than 0.99 of the 10 s protocol (DFKI: infinity).
    pub swingup_time: Option<f64>,
    /// Σ_j Σ_k |Δq_j[k] τ_j[k]| (J).
    pub energy: f64,
    /// Σ_k Δt_k (τ1² + τ2²) (N² m² s).
    pub torque_cost: f64,
    /// Σ_j std_k(τ_j[k+1] − τ_j[k]), population std (N m).
    pub torque_smoothness: f64,
    /// Σ_k Δt_k (q̇1² + q̇2²) (rad² / s).
    pub velocity_cost: f64,
    /// v1 only: max |τ_j[k]| (N m).
    pub max_torque: f64,
    /// v1 only: Σ_j Σ_k |τ_j[k]| Δt_k (N m s).
    pub integrated_torque: f64,
}

/// The metrics of `traj` for link lengths `l` (docs/realaigym.md: sums over k = 0 … N−2).
pub fn metrics(traj: &Trajectory, l: [f64; 2]) -> Metrics {
    let n = traj.len();
    let last = n - 2;
    let up = traj.up_rows(l);
    let success = up[last];
    let swingup_time = if success && traj.t[n - 1] >= 0.99 * T_FINAL {
        let mut i = last;
        while i > 1 && up[i - 1] {
            i -= 1;
        }
        Some(traj.t[i])
    } else {
        None
    };

    let (mut energy, mut torque_cost, mut velocity_cost, mut integrated) = (0.0, 0.0, 0.0, 0.0);
    for k in 0..=last {
        let dt = traj.t[k + 1] - traj.t[k];
        let (x, x1, u) = (traj.x[k], traj.x[k + 1], traj.tau[k]);
        for j in 0..2 {
            energy += ((x1[j] - x[j]) * u[j]).abs();
            integrated += u[j].abs() * dt;
        }
        torque_cost += dt * (u[0] * u[0] + u[1] * u[1]);
        velocity_cost += dt * (x[2] * x[2] + x[3] * x[3]);
    }
    let mut torque_smoothness = 0.0;
    for j in 0..2 {
        let diffs: Vec<f64> = (0..=last)
            .map(|k| traj.tau[k + 1][j] - traj.tau[k][j])
            .collect();
        torque_smoothness += population_std(&diffs);
    }
    let max_torque = traj
        .tau
        .iter()
        .flat_map(|u| u.iter())
        .fold(0.0f64, |m, u| m.max(u.abs()));
    Metrics {
        success,
        swingup_time,
        energy,
        torque_cost,
        torque_smoothness,
        velocity_cost,
        max_torque,
        integrated_torque: integrated,
    }
}

fn population_std(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / v.len() as f64).sqrt()
}

/// Norms of the v2 score, in the order time, energy, torque cost, smoothness, velocity cost.
pub const V2_NORMS: [f64; 5] = [20.0, 60.0, 20.0, 0.1, 400.0];

/// v1: (weight, norm) for time, max torque, energy, integrated torque, torque cost,
/// smoothness, velocity cost.
pub const V1_WEIGHTS_NORMS: [(f64, f64); 7] = [
    (0.2, 10.0),
    (0.1, 6.0),
    (0.1, 100.0),
    (0.1, 60.0),
    (0.1, 360.0),
    (0.2, 12.0),
    (0.2, 1000.0),
];

/// Score v2: success · (1 − (1/5) Σ tanh(π c_i / n_i)) (π as in DFKI's code).
pub fn score_v2(m: &Metrics) -> f64 {
    let Some(time) = m.swingup_time.filter(|_| m.success) else {
        return 0.0;
    };
    let c = [
        time,
        m.energy,
        m.torque_cost,
        m.torque_smoothness,
        m.velocity_cost,
    ];
    let s: f64 = c
        .iter()
        .zip(V2_NORMS)
        .map(|(c, n)| (PI * c / n).tanh())
        .sum();
    1.0 - s / 5.0
}

/// Score v1: success · (1 − Σ w_i c_i / n_i).
pub fn score_v1(m: &Metrics) -> f64 {
    let Some(time) = m.swingup_time.filter(|_| m.success) else {
        return 0.0;
    };
    let c = [
        time,
        m.max_torque,
        m.energy,
        m.integrated_torque,
        m.torque_cost,
        m.torque_smoothness,
        m.velocity_cost,
    ];
    1.0 - c
        .iter()
        .zip(V1_WEIGHTS_NORMS)
        .map(|(c, (w, n))| w * c / n)
        .sum::<f64>()
}

/// What `ssac realaigym score --json` prints. Key names are a contract.
#[derive(Clone, Debug, Serialize)]
pub struct ScoreReport {
    pub success: bool,
    pub swingup_time: Option<f64>,
    pub energy: f64,
    pub torque_cost: f64,
    pub torque_smoothness: f64,
    pub velocity_cost: f64,
    /// Performance score v2 (the current leaderboard).
    pub score: f64,
    pub max_torque_v1: f64,
    pub integrated_torque_v1: f64,
    /// Performance score v1 (the archived leaderboard's formula on this trajectory).
    pub score_v1: f64,
    pub rows: usize,
}

impl ScoreReport {
    pub fn new(traj: &Trajectory, l: [f64; 2]) -> Self {
        let m = metrics(traj, l);
        Self {
            success: m.success,
            swingup_time: m.swingup_time,
            energy: m.energy,
            torque_cost: m.torque_cost,
            torque_smoothness: m.torque_smoothness,
            velocity_cost: m.velocity_cost,
            score: score_v2(&m),
            max_torque_v1: m.max_torque,
            integrated_torque_v1: m.integrated_torque,
            score_v1: score_v1(&m),
            rows: traj.len(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numpy_format() {
        assert_eq!(numpy_e18(0.002), "2.000000000000000042e-03");
        assert_eq!(numpy_e18(0.0), "0.000000000000000000e+00");
        assert_eq!(
            numpy_e18(-2.297_855_615_615_844_7),
            "-2.297855615615844727e+00"
        );
        assert!(numpy_e18(1.5e123).ends_with("e+123"));
        assert_eq!(numpy_e18(-0.25e-7), "-2.499999999999999887e-08");
    }

    #[test]
    fn malformed_csv_errors_name_the_problem() {
        let ok = format!("{CSV_HEADER}\n0,0,0,0,0,0,1\n0.002,0,0,0,0,0,1\n0.004,0,0,0,0,0,1\n");
        assert!(Trajectory::parse_csv(&ok, "f.csv").is_ok());
        let cases = [
            ("", "empty file"),
            ("a,b\n", "expected the header"),
            (&*format!("{CSV_HEADER}\n0,0,0\n"), "3 columns"),
            (
                &*format!("{CSV_HEADER}\n0,0,0,0,0,0,x\n"),
                "`x` is not a number",
            ),
            (&*format!("{CSV_HEADER}\n0,0,0,0,0,0,nan\n"), "not finite"),
            (
                &*format!("{CSV_HEADER}\n0,0,0,0,0,0,0\n0,0,0,0,0,0,0\n"),
                "does not increase",
            ),
            (&*format!("{CSV_HEADER}\n0,0,0,0,0,0,0\n"), "at least 3"),
        ];
        for (text, want) in cases {
            let err = format!("{:#}", Trajectory::parse_csv(text, "f.csv").unwrap_err());
            assert!(err.contains(want) && err.contains("f.csv"), "{err}");
        }
    }

    #[test]
    fn csv_round_trip_is_exact() {
        let traj = Trajectory {
            t: vec![0.0, 0.002, 0.004],
            x: vec![
                [0.1, -0.2, 1.0 / 3.0, 2.0],
                [PI, 1e-300, -7.5, 0.0],
                [1.0; 4],
            ],
            tau: vec![[0.0, -2.297855615615844], [0.0, 6.0], [0.0, 1e-17]],
        };
        let back = Trajectory::parse_csv(&traj.to_csv(), "mem").unwrap();
        assert_eq!(back, traj);
    }

    #[test]
    fn failed_run_scores_zero() {
        let n = 5000;
        let traj = Trajectory {
            t: (0..n).map(|k| k as f64 * 0.002).collect(),
            x: vec![[0.0; 4]; n],
            tau: vec![[0.0; 2]; n],
        };
        let m = metrics(&traj, [0.2, 0.3]);
        assert!(!m.success);
        assert_eq!(score_v2(&m), 0.0);
        assert_eq!(score_v1(&m), 0.0);
    }
}
