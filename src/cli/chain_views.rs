//! One chain-system episode seen three ways: `ssac trajectory` (CSV, JSON, figures and a GIF),
//! the frames of `ssac animate`, and `ssac balance-map`, for a run trained on a chain system
//! (`--run DIR`) or a built-in controller (`--env NAME --controller lqr|zero`).
//! CLI layer (the top): may import every other module.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use anyhow::{Result, anyhow, bail};

use super::chain_run::TrainedRun;
use super::systems::{ChainSource, SimulateReport, rollout_with};
use super::{ControllerKind, GlobalArgs};
use crate::env::chain::Family;
use crate::env::system::System;
use crate::eval::animation::{self, FRAME_PERIOD, in_charge};
use crate::eval::chain::ChainPolicy;
use crate::io::{create_dir, stdout_line, write_atomic, write_json};
use crate::report::animate::{self as gif, Frame, Overlay};
use crate::report::plots;

/// What a chain-system view runs: a trained run (its policy, on its own system or a plant
/// changed with `--set env.*`) or a built-in controller on a system.
pub enum Subject {
    Run(Box<TrainedRun>, Arc<System>),
    Controller(ControllerKind, Arc<System>),
}

impl Subject {
    /// What `--run`/`--controller` and `--env` name, if it is a chain system (`None`: the
    /// paper acrobot's or the pendulum's, which the acrobot's commands take).
    pub fn of(
        source: &super::PolicyArgs,
        env: Option<&str>,
        g: &GlobalArgs,
    ) -> Result<Option<Subject>> {
        if let Some(dir) = &source.run {
            let subject = Subject::of_run(dir, env, g)?;
            if subject.is_none()
                && let Some(sys) = super::systems::chain_system(env)?
            {
                bail!(
                    "--env {}: {} was not trained on it (drop --env: a run brings its own system)",
                    sys.name(),
                    dir.display()
                );
            }
            return Ok(subject);
        }
        match (
            super::systems::chain_system_with(env, g)?,
            source.controller,
        ) {
            (Some(sys), Some(kind)) => Ok(Some(Subject::Controller(kind, sys))),
            (Some(sys), None) => bail!(
                "--env {}: give --controller lqr|zero or --run DIR",
                sys.name()
            ),
            (None, _) => Ok(None),
        }
    }

    /// The run in `dir` if it trained on a chain system (`None`: an acrobot or pendulum run,
    /// which the acrobot's commands take). `env`, when given, must name the run's system;
    /// `--set env.FIELD=VALUE` changes the plant the run's policy (and its LQR, designed
    /// from the run's own model) is tested on.
    pub fn of_run(dir: &Path, env: Option<&str>, g: &GlobalArgs) -> Result<Option<Subject>> {
        // An unreadable run.json is left to the acrobot's commands, which report it.
        if !super::chain_run::is_chain_run(dir) {
            return Ok(None);
        }
        let Some(run) = TrainedRun::open_chain(dir)? else {
            return Ok(None);
        };
        if let Some(name) = env
            && let Some(named) = super::systems::chain_system(Some(name))?
            && named.name() != run.system.name()
        {
            bail!(
                "--env {name}: {} was trained on {}; drop --env (the run's own system is used) \
                 or change its plant with --set env.FIELD=VALUE",
                dir.display(),
                run.system.name()
            );
        }
        if g.config.is_some() || g.preset.is_some() {
            bail!(
                "{}: a run on {}; --config and --preset describe the paper's acrobot and do \
                 not apply (change the plant with --set env.FIELD=VALUE)",
                dir.display(),
                run.system.name()
            );
        }
        let plant = Arc::new(run.system.with_overrides(&g.set).map_err(|e| anyhow!(e))?);
        Ok(Some(Subject::Run(Box::new(run), plant)))
    }

    /// The system the episode runs on.
    pub fn plant(&self) -> &Arc<System> {
        match self {
            Subject::Run(_, p) | Subject::Controller(_, p) => p,
        }
    }

    /// The policy: the run's trained one (built from its own model), or the controller
    /// designed on the plant.
    pub fn policy(&self) -> Result<Box<dyn ChainPolicy + Send>> {
        match self {
            Subject::Run(run, _) => run.policy(),
            Subject::Controller(kind, sys) => super::systems::controller(sys, *kind),
        }
    }

    /// Whether the policy was trained (a run), not a built-in controller.
    pub fn trained(&self) -> bool {
        matches!(self, Subject::Run(..))
    }

    /// `ssac balance-map` over the plant's own slice (`points` per axis).
    pub fn balance_map(&self, points: usize, out: &Path) -> Result<()> {
        let mut policy = self.policy()?;
        super::systems::balance_map(self.plant().clone(), policy.as_mut(), points, out)
    }

    /// One episode from `init` (default: hanging at rest), every substep recorded.
    pub fn episode(&self, init: Option<Vec<f64>>, steps: Option<usize>) -> Result<SimulateReport> {
        let plant = self.plant();
        let init = init.unwrap_or_else(|| plant.hanging());
        let r = rollout_with(
            plant.clone(),
            init,
            ChainSource::Trained(self.policy()?),
            steps,
            true,
        )?;
        if let Some(k) = r
            .states
            .iter()
            .position(|s| s.iter().any(|x| !x.is_finite()))
        {
            bail!(
                "the simulation of {} diverged at agent step {}: lower env.dt",
                plant.name(),
                k + 1
            );
        }
        Ok(r)
    }
}

/// Frames of a recorded episode every [`FRAME_PERIOD`] s (whole substeps), drawn to scale with
/// the cart and rail where the system has them, coloured by the controller in charge.
pub fn frames(sys: &System, r: &SimulateReport) -> (Vec<Frame>, Vec<f64>) {
    let stride = ((FRAME_PERIOD / sys.dt()).round() as usize).max(1);
    let force = sys.family() == Family::Cart;
    let frame = |s: &[f64], t: f64, input: Option<f64>, step: usize| Frame {
        pose: sys.pose(s),
        overlay: Overlay {
            time: Some(t),
            torque: input,
            controller: Some(in_charge(
                &r.policy,
                r.balance_controller.get(step).copied().unwrap_or(false),
            )),
            force,
        },
    };
    let mut frames = vec![frame(&r.init, 0.0, None, 0)];
    let mut times = vec![0.0];
    if let Some(trace) = &r.substeps {
        for (i, step, t, s, u) in trace.rows(sys.substeps()) {
            if (i + 1).is_multiple_of(stride) {
                frames.push(frame(s, t, Some(u), step));
                times.push(t);
            }
        }
    }
    (frames, times)
}

/// One line of summary for a recorded episode.
pub fn summary(r: &SimulateReport) -> String {
    format!(
        "{} on {}: return {:.3}, balanced: {}{}",
        r.policy,
        r.system,
        r.episode_return,
        r.balanced,
        if r.terminated { " (left the rail)" } else { "" }
    )
}

/// `ssac trajectory` on a chain system: from hanging at rest, `trajectory.csv` (every
/// substep: time, agent step, state, observation, input, who is in charge),
/// `trajectory.json` (the `simulate --json` report with its substeps), `trajectory.png/svg`
/// (the observed configuration coordinates), `trajectory_input.png/svg` and
/// `trajectory.gif`.
pub fn trajectory(subject: &Subject, out: &Path) -> Result<()> {
    create_dir(out)?;
    let sys = subject.plant();
    super::systems::write_system(sys, out)?;
    let r = subject.episode(None, None)?;
    let trace = r
        .substeps
        .as_ref()
        .ok_or_else(|| anyhow!("no substeps recorded"))?;
    let names = sys.state_names();
    let dim = sys.state_dim();
    let mut csv = String::from("time,agent_step");
    for n in &names {
        let _ = write!(csv, ",{n}");
    }
    for n in &names {
        let _ = write!(csv, ",obs_{n}");
    }
    csv.push_str(",input,balance_controller\n");
    let mut obs = vec![0.0; crate::env::chain::MAX_STATE];
    let mut observed: Vec<Vec<f64>> = Vec::with_capacity(trace.states.len());
    for (_, step, t, s, u) in trace.rows(sys.substeps()) {
        sys.observe(s, &mut obs);
        let _ = write!(csv, "{t},{step}");
        for x in s {
            let _ = write!(csv, ",{x}");
        }
        for x in &obs[..dim] {
            let _ = write!(csv, ",{x}");
        }
        let on = r.balance_controller.get(step).copied().unwrap_or(false);
        let _ = writeln!(csv, ",{u},{}", on as u8);
        observed.push(obs[..dim].to_vec());
    }
    write_atomic(&out.join("trajectory.csv"), csv.as_bytes())?;
    write_json(&out.join("trajectory.json"), &r)?;

    let handover = r
        .balance_controller
        .iter()
        .position(|&b| b)
        .map_or("never".to_string(), |k| {
            format!("at {:.2} s", k as f64 * sys.agent_dt())
        });
    let title = format!(
        "{} on {} from hanging ({}; LQR in charge first {handover})",
        r.policy,
        r.system,
        if r.balanced {
            "balanced"
        } else {
            "not balanced"
        }
    );
    // The configuration coordinates (angles wrapped, broken where they wrap; x as it is).
    let series: Vec<(String, Vec<f64>, Vec<f64>)> = (0..dim / 2)
        .map(|i| {
            let mut y: Vec<f64> = observed.iter().map(|o| o[i]).collect();
            if sys.is_angle(i) {
                for k in (1..y.len()).rev() {
                    if (y[k] - y[k - 1]).abs() > std::f64::consts::PI {
                        y[k] = f64::NAN;
                    }
                }
            }
            (names[i].clone(), trace.time.clone(), y)
        })
        .collect();
    plots::line_plot(
        out.join("trajectory"),
        &series,
        &title,
        "time (s)",
        "observed coordinate (rad, m)",
        false,
    )?;
    plots::line_plot(
        out.join("trajectory_input"),
        &[("input".into(), trace.time.clone(), trace.torques.clone())],
        &format!("{}: input at every substep", r.policy),
        "time (s)",
        if sys.family() == Family::Cart {
            "force (N)"
        } else {
            "torque (N m)"
        },
        false,
    )?;
    let (frames, times) = frames(sys, &r);
    let size = animation::RUN_GIF_SIZE;
    gif::write_gif(
        &out.join("trajectory.gif"),
        &frames,
        &times,
        size,
        size,
        1.0,
    )?;
    stdout_line(&format!(
        "{}; wrote {}",
        summary(&r),
        out.join("trajectory.png").display()
    ))
}
