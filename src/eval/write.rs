//! Writing evaluation results: JSON and CSV for tools, PNG and SVG for papers.
//! Eval layer: imports `control`, `env`, `report` and ground.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;

use super::{BalanceMap, TrajectoryRecord};
use crate::env::acrobot::observe;
use crate::io::{write_atomic, write_json};
use crate::report::plots;

/// `balance_map.json` and `balance_map.{png,svg}` in `dir`.
pub fn write_balance_map(dir: &Path, map: &BalanceMap, file_stem: &str) -> Result<()> {
    write_json(&dir.join(format!("{file_stem}.json")), map)?;
    let subtitle = format!(
        "T(s): {} | {:.1}% of {} cells balanced",
        map.criterion.description,
        100.0 * map.fraction,
        map.th1.len() * map.th2.len()
    );
    plots::balance_map(
        dir.join(file_stem),
        &map.th1,
        &map.th2,
        &map.balanced,
        &format!("Balance map: {}", map.policy),
        &subtitle,
    )
}

/// `trajectory.csv` (one row per substep) and `trajectory.{png,svg}` in `dir`.
pub fn write_trajectory(dir: &Path, rec: &TrajectoryRecord) -> Result<()> {
    let substeps_per_step = (rec.trace.time.len() / rec.episode.torques.len().max(1)).max(1);
    let mut csv = String::from(
        "time,agent_step,th1,th2,th1dot,th2dot,obs_th1,obs_th2,torque,balance_controller\n",
    );
    for (i, (t, s)) in rec.trace.time.iter().zip(&rec.trace.states).enumerate() {
        let step = i / substeps_per_step;
        let o = observe(s);
        let on = rec.episode.balance_on.get(step).copied().unwrap_or(false);
        let _ = writeln!(
            csv,
            "{t},{step},{},{},{},{},{},{},{},{}",
            s[0], s[1], s[2], s[3], o[0], o[1], rec.trace.torques[i], on as u8
        );
    }
    write_atomic(&dir.join("trajectory.csv"), csv.as_bytes())?;

    let obs: Vec<[f64; 4]> = rec.trace.states.iter().map(observe).collect();
    let th1 = break_at_wraps(obs.iter().map(|o| o[0]).collect());
    let th2 = break_at_wraps(obs.iter().map(|o| o[1]).collect());
    let t_step: Vec<f64> = (0..rec.episode.torques.len())
        .map(|k| k as f64 * rec.agent_dt)
        .collect();
    let title = format!(
        "{} from [{:.3}, {:.3}, {:.3}, {:.3}] ({})",
        rec.policy,
        rec.episode.init_state[0],
        rec.episode.init_state[1],
        rec.episode.init_state[2],
        rec.episode.init_state[3],
        if rec.balanced {
            "balanced"
        } else {
            "not balanced"
        }
    );
    // Under the balance controller the torque changes every substep: draw those too.
    let substep_torque = rec
        .episode
        .balance_on
        .iter()
        .any(|&b| b)
        .then_some((rec.trace.time.as_slice(), rec.trace.torques.as_slice()));
    plots::trajectory(
        dir.join("trajectory"),
        &plots::TrajectorySeries {
            t_sub: &rec.trace.time,
            th1: &th1,
            th2: &th2,
            t_step: &t_step,
            torque: &rec.episode.torques,
            balance_on: &rec.episode.balance_on,
            torque_sub: substep_torque,
        },
        &title,
    )
}

/// The observed angles jump by 2 pi where they wrap; a NaN there breaks the plotted line
/// instead of drawing a vertical stroke across the panel.
fn break_at_wraps(mut angles: Vec<f64>) -> Vec<f64> {
    for i in (1..angles.len()).rev() {
        if (angles[i] - angles[i - 1]).abs() > std::f64::consts::PI {
            angles[i] = f64::NAN;
        }
    }
    angles
}
