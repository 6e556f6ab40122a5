//! The RealAIGym protocols' figures (docs/realaigym.md#figures), written beside their scores as PNG and
//! SVG: the swing-up of the performance protocol, success against level for every robustness
//! category, and the tip height through the global-policy test's minute.

use std::path::Path;

use anyhow::Result;

use crate::realaigym::protocol::{GlobalResult, Level, RESET_DURATION, RobustnessResult};
use crate::realaigym::score::{Trajectory, up_height};
use crate::realaigym::{DfkiParams, System};
use crate::report::plots::line_plot;

/// `swingup_angles`, `swingup_torque` and `swingup_height` of one trajectory (DFKI's
/// convention: q1 from hanging down).
pub fn swingup(dir: &Path, traj: &Trajectory, system: System) -> Result<()> {
    let l = DfkiParams::leaderboard(system).l;
    let t = traj.t.clone();
    let col = |f: &dyn Fn(usize) -> f64| (0..traj.len()).map(f).collect::<Vec<f64>>();
    line_plot(
        dir.join("swingup_angles"),
        &[
            ("q1".into(), t.clone(), col(&|k| traj.x[k][0])),
            ("q2".into(), t.clone(), col(&|k| traj.x[k][1])),
        ],
        &format!("{} performance run: joint angles", system.name()),
        "time [s]",
        "angle [rad] (q1 = 0 hanging)",
        false,
    )?;
    let joint = system.actuated();
    line_plot(
        dir.join("swingup_torque"),
        &[(
            format!("tau{}", joint + 1),
            t.clone(),
            col(&|k| traj.tau[k][joint]),
        )],
        &format!("{} performance run: applied torque", system.name()),
        "time [s]",
        "torque [N m]",
        false,
    )?;
    let up = up_height(l);
    line_plot(
        dir.join("swingup_height"),
        &[
            ("tip height".into(), t.clone(), traj.tip_heights(l)),
            (format!("up ({up:.2} m)"), t.clone(), vec![up; t.len()]),
        ],
        &format!("{} performance run: tip height", system.name()),
        "time [s]",
        "tip height above the shoulder [m]",
        false,
    )
}

/// Success fraction (v2 rule) of each level, over every seed's runs.
fn fractions(results: &[RobustnessResult], category: usize) -> Vec<(String, f64, f64)> {
    let first: &[Level] = &results[0].levels[category].1;
    (0..first.len())
        .map(|i| {
            let (ok, runs) = results.iter().fold((0, 0), |(ok, runs), r| {
                let level = &r.levels[category].1[i];
                (ok + level.successes_v2, runs + level.runs)
            });
            let frac = if runs == 0 {
                f64::NAN
            } else {
                ok as f64 / runs as f64
            };
            (first[i].parameter.clone(), first[i].value, frac)
        })
        .collect()
}

/// The model category's parameters as the protocol grids them: relative to nominal (the
/// grid's middle level is the nominal value), or absolute.
const RELATIVE: [&str; 5] = ["m1r1", "I1", "m2r2", "m2", "I2"];
const FRICTION: [&str; 4] = ["b1", "b2", "cf1", "cf2"];

/// Per category `robustness_<category>`; the model category as three figures:
/// `robustness_model_relative` (against value / nominal), `robustness_model_friction` (damping
/// and Coulomb friction) and `robustness_model_motor_inertia`.
pub fn robustness(dir: &Path, results: &[RobustnessResult], system: System) -> Result<()> {
    let Some(first) = results.first() else {
        anyhow::bail!("no robustness results to draw");
    };
    let seeds = if results.len() == 1 {
        format!("seed {}", first.seed)
    } else {
        format!("{} seeds", results.len())
    };
    for (c, (category, _)) in first.levels.iter().enumerate() {
        let levels = fractions(results, c);
        if category == "model" {
            let series = |names: &[&str], relative: bool| -> Vec<(String, Vec<f64>, Vec<f64>)> {
                names
                    .iter()
                    .filter_map(|&n| {
                        let pts: Vec<&(String, f64, f64)> =
                            levels.iter().filter(|l| l.0 == n).collect();
                        let mid = pts.get(pts.len() / 2)?.1;
                        let x = pts
                            .iter()
                            .map(|l| if relative { l.1 / mid } else { l.1 })
                            .collect();
                        Some((n.to_string(), x, pts.iter().map(|l| l.2).collect()))
                    })
                    .collect()
            };
            for (stem, names, relative, xlabel) in [
                (
                    "robustness_model_relative",
                    &RELATIVE[..],
                    true,
                    "simulator parameter / nominal",
                ),
                (
                    "robustness_model_friction",
                    &FRICTION[..],
                    false,
                    "damping [N m s] or Coulomb friction [N m]",
                ),
                (
                    "robustness_model_motor_inertia",
                    &["Ir"][..],
                    false,
                    "motor inertia Ir [kg m²]",
                ),
            ] {
                let s = series(names, relative);
                if s.is_empty() {
                    continue;
                }
                line_plot(
                    dir.join(stem),
                    &s,
                    &format!("{} model category ({seeds})", system.name()),
                    xlabel,
                    "fraction of runs succeeding",
                    false,
                )?;
            }
            continue;
        }
        let x: Vec<f64> = levels.iter().map(|l| l.1).collect();
        let y: Vec<f64> = levels.iter().map(|l| l.2).collect();
        let mut series = vec![("success (v2)".to_string(), x.clone(), y)];
        // The noise categories count a level as passed when more than half its runs succeed.
        if category == "velocity_noise" || category == "torque_noise" {
            series.push(("pass (> 0.5)".into(), x.clone(), vec![0.5; x.len()]));
        }
        let xlabel = match category.as_str() {
            "velocity_noise" => "velocity noise σ [rad/s]",
            "torque_noise" => "torque noise σ [N m]",
            "torque_step_response" => "motor response k (1: the command at once)",
            "time_delay" => "measurement delay [s]",
            "perturbation" => "pulse profile",
            _ => "level",
        };
        line_plot(
            dir.join(format!("robustness_{category}")),
            &series,
            &format!("{} {category} ({seeds})", system.name()),
            xlabel,
            "fraction of runs succeeding",
            false,
        )?;
    }
    Ok(())
}

/// `global`: the tip height over the minute, the "up" line and the resets (drawn as short
/// segments above the line while the reset PID is in charge).
pub fn global(dir: &Path, result: &GlobalResult, system: System) -> Result<()> {
    let l = DfkiParams::leaderboard(system).l;
    let traj = &result.trajectory;
    let t = traj.t.clone();
    let up = up_height(l);
    let top = l[0] + l[1];
    let resets: Vec<f64> = t
        .iter()
        .map(|&tk| {
            let resetting = result
                .resets
                .iter()
                .any(|&(start, _)| (start..start + RESET_DURATION).contains(&tk));
            if resetting { top * 1.05 } else { f64::NAN }
        })
        .collect();
    line_plot(
        dir.join("global"),
        &[
            ("tip height".into(), t.clone(), traj.tip_heights(l)),
            (format!("up ({up:.2} m)"), t.clone(), vec![up; t.len()]),
            ("reset PID in charge".into(), t.clone(), resets),
        ],
        &format!(
            "{} global-policy test, reset draw {}: uptime {:.2} s, score {:.3}",
            system.name(),
            result.seed,
            result.uptime_s,
            result.score
        ),
        "time [s]",
        "tip height above the shoulder [m]",
        false,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realaigym::protocol::Categories;

    fn result(seed: u64, successes: [usize; 2]) -> RobustnessResult {
        let level = |value: f64, ok: usize| Level {
            parameter: "torque_noise".into(),
            value,
            runs: 10,
            successes_v2: ok,
            successes_v1: 10,
        };
        RobustnessResult {
            seed,
            runs: 20,
            score: 0.0,
            categories: Categories::from_array([0.0; 6]),
            score_v1: 0.0,
            categories_v1: Categories::from_array([0.0; 6]),
            levels: vec![(
                "torque_noise".into(),
                vec![level(0.0, successes[0]), level(0.5, successes[1])],
            )],
            delay_steps: Vec::new(),
        }
    }

    /// A level's fraction pools the runs of every seed (the v2 rule's successes, not v1's).
    #[test]
    fn fractions_pool_every_seeds_runs() {
        let f = fractions(&[result(0, [10, 2]), result(1, [8, 5])], 0);
        assert_eq!(f.len(), 2);
        assert_eq!((f[0].1, f[0].2), (0.0, 0.9));
        assert_eq!((f[1].1, f[1].2), (0.5, 0.35));
    }
}
