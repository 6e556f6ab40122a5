//! `ssac animate`: one episode of a controller or trained agent as a GIF, drawn to scale.
//! CLI layer (the top): may import every other module.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;

use super::chain_views::{self, Subject};
use super::{ControllerKind, GlobalArgs, PolicyArgs, parse_init, systems};
use crate::algo::run::RunInfo;
use crate::algo::task::EnvKind;
use crate::cli::registry;
use crate::config::Config;
use crate::env::{Env, Pendulum, PendulumConfig};
use crate::eval::{self, TrajectoryRecord, animation};
use crate::report::animate::{self, Frame, InCharge, Overlay, Role};

#[derive(Args, Debug, Clone)]
pub struct AnimateArgs {
    #[command(flatten)]
    pub source: PolicyArgs,
    /// The system drawn: `acrobot` (--controller or an acrobot run), `pendulum` (a run trained
    /// with --env pendulum, or --controller zero), or a chain system as for `ssac lqr`
    /// (pendubot-realaigym, cartpole, double-cartpole, ..., or a FILE.toml; --controller lqr or
    /// zero), drawn with its cart and rail where it has one.
    #[arg(long, value_name = "NAME|FILE.toml", default_value = "acrobot")]
    pub env: String,
    /// Initial state: th1,th2,th1dot,th2dot for the acrobot, th,thdot for the pendulum, the
    /// system's own state order for a chain system (`ssac lqr --env NAME` prints it; write
    /// negative values as --init=-1.57,0,0,0). Default: hanging straight down at rest.
    #[arg(long, allow_hyphen_values = true)]
    pub init: Option<String>,
    /// Agent steps (default: the system's episode length).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Width and height of the frames in pixels.
    #[arg(long, default_value_t = 400)]
    pub size: u32,
    /// Playback speed (1 = real time; 0.5 = slow motion).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// The GIF to write.
    #[arg(long, value_name = "FILE.gif")]
    pub out: PathBuf,
}

const MAX_STEPS: usize = 100_000;

pub fn animate(config: &Config, g: &GlobalArgs, args: &AnimateArgs) -> Result<()> {
    if !(16..=2048).contains(&args.size) {
        bail!("--size {}: expected 16 to 2048 pixels", args.size);
    }
    if args.steps == Some(0) || args.steps.is_some_and(|s| s > MAX_STEPS) {
        bail!("--steps: expected 1 to {MAX_STEPS} agent steps");
    }
    if let Some(dir) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        crate::io::create_dir(dir)?;
    }
    let env = (args.env != "acrobot").then_some(args.env.as_str());
    let (frames, times, summary) = match args.env.as_str() {
        "pendulum" => pendulum(args)?,
        _ => match Subject::of(&args.source, env, g)? {
            Some(subject) => chain(&subject, args)?,
            None => acrobot(config, args)?,
        },
    };
    animate::write_gif(&args.out, &frames, &times, args.size, args.size, args.speed)?;
    crate::io::stdout_line(&format!(
        "{summary}; {} frames, {:.2} s; wrote {}",
        frames.len(),
        times.last().copied().unwrap_or(0.0) / args.speed,
        args.out.display()
    ))?;
    Ok(())
}

type Animation = (Vec<Frame>, Vec<f64>, String);

/// A pendulum actor: observations to actions in [-1, 1].
type PendulumAct = Box<dyn FnMut(&[f32], &mut [f32])>;

fn acrobot(config: &Config, args: &AnimateArgs) -> Result<Animation> {
    let init = match &args.init {
        Some(text) => parse_init(text)?,
        None => config.eval.trajectory_init,
    };
    let env = &config.env;
    let mut policy = args.source.build(config)?;
    let steps = args.steps.unwrap_or(env.episode_steps);
    let (episode, trace) = eval::run_traced(policy.as_mut(), env, init, steps);
    let rec = TrajectoryRecord {
        policy: policy.name(),
        balanced: config.criterion.is_balanced(&episode.observations),
        episode,
        trace,
        agent_dt: env.agent_dt(),
    };
    let (frames, times) = animation::trajectory_frames(&rec, env, animation::FRAME_PERIOD);
    let summary = format!(
        "{}: return {:.3}, balanced: {}",
        rec.policy,
        rec.episode.episode_return(),
        rec.balanced
    );
    Ok((frames, times, summary))
}

fn pendulum(args: &AnimateArgs) -> Result<Animation> {
    let cfg = PendulumConfig::default();
    let (th, thdot) = match &args.init {
        Some(text) => parse_pendulum_init(text)?,
        None => (std::f64::consts::PI, 0.0),
    };
    let (mut act, name): (PendulumAct, String) = match (&args.source.run, args.source.controller) {
        (Some(dir), _) => {
            let mut actor = pendulum_actor(dir)?;
            (
                Box::new(move |o, a| actor.actions(o, a)),
                format!("{} policy", run_algo(dir)?),
            )
        }
        (None, Some(ControllerKind::Zero)) => (
            Box::new(|_, a: &mut [f32]| a.fill(0.0)),
            "zero torque".into(),
        ),
        (None, Some(kind)) => bail!(
            "--controller {kind:?} is an acrobot controller; on the pendulum give --run \
                 RUN_DIR (trained with --env pendulum) or --controller zero"
        ),
        (None, None) => bail!("give --controller or --run RUN_DIR"),
    };
    let mut env = Pendulum::new(cfg.clone());
    let mut obs = [0.0f32; 3];
    env.reset_to(th, thdot, &mut obs);
    let steps = args.steps.unwrap_or(cfg.episode_steps);
    let limit = env.action_limit();
    let frame = |th: f64, t: f64, torque: Option<f64>| Frame {
        pose: cfg.pose(th),
        overlay: Overlay {
            time: Some(t),
            torque,
            controller: Some(InCharge {
                name: name.clone(),
                role: Role::SwingUp,
            }),
            force: false,
        },
    };
    let mut frames = Vec::with_capacity(steps + 1);
    let mut times = Vec::with_capacity(steps + 1);
    let mut ret = 0.0;
    let mut a = [0.0f32];
    for k in 0..steps {
        act(&obs, &mut a);
        let torque = (limit * a[0] as f64).clamp(-limit, limit);
        frames.push(frame(env.state().0, k as f64 * cfg.dt, Some(torque)));
        times.push(k as f64 * cfg.dt);
        let scaled = [torque as f32];
        ret += env.step(&scaled, &mut obs).reward;
    }
    frames.push(frame(env.state().0, steps as f64 * cfg.dt, None));
    times.push(steps as f64 * cfg.dt);
    Ok((
        frames,
        times,
        format!("{name} on the pendulum: return {ret:.1}"),
    ))
}

/// A chain system under a trained run's policy (`--run DIR` of a run on a chain system), its
/// LQR (every substep) or no input, a frame every [`animation::FRAME_PERIOD`] seconds; the
/// episode ends early if the cart leaves the rail.
fn chain(subject: &Subject, args: &AnimateArgs) -> Result<Animation> {
    let sys = subject.plant();
    let init = match &args.init {
        Some(text) => Some(systems::parse_init(sys, text)?),
        None => None,
    };
    let r = subject.episode(init, args.steps)?;
    let (frames, times) = chain_views::frames(sys, &r);
    Ok((frames, times, chain_views::summary(&r)))
}

fn parse_pendulum_init(text: &str) -> Result<(f64, f64)> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let values: Vec<f64> = parts
        .iter()
        .map(|p| p.parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect::<Option<_>>()
        .with_context(|| format!("--init {text}: expected two finite numbers th,thdot"))?;
    match values[..] {
        [th, thdot] => Ok((th, thdot)),
        _ => bail!(
            "--init {text}: the pendulum's state is th,thdot (2 numbers), got {}",
            values.len()
        ),
    }
}

fn run_algo(dir: &Path) -> Result<String> {
    Ok(RunInfo::read(dir)?.algo)
}

/// The deterministic actor of a run trained on the pendulum (actions in [-1, 1]).
fn pendulum_actor(dir: &Path) -> Result<Box<dyn crate::algo::Actor>> {
    let (algo, config, store) = super::train::open_run(dir, EnvKind::Pendulum)?;
    registry::actor_from_checkpoint(algo, EnvKind::Pendulum, &config, &store)
}
