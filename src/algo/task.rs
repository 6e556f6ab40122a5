//! The tasks the learning algorithms train on, and how a finished run is evaluated on each.

use std::path::Path;

use anyhow::Result;
use serde::Serialize;

use super::run::Metrics;
use crate::config::Config;
use crate::env::{Acrobot, Env, Pendulum, PendulumConfig, Transition};
use crate::eval::{self, Criterion, CriterionReport, Policy};
use crate::io::write_json;
use crate::report::plots;
use crate::rng::{self, Rng};

/// Which environment a run trains on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EnvKind {
    /// The paper's acrobot (SPEC §1).
    Acrobot,
    /// Gymnasium's Pendulum-v1 (SPEC §5), for validating the algorithms.
    Pendulum,
}

impl EnvKind {
    pub fn name(self) -> &'static str {
        match self {
            EnvKind::Acrobot => "acrobot",
            EnvKind::Pendulum => "pendulum",
        }
    }

    /// Observation size.
    pub fn obs_dim(self) -> usize {
        match self {
            EnvKind::Acrobot => 4,
            EnvKind::Pendulum => 3,
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "acrobot" => Some(EnvKind::Acrobot),
            "pendulum" => Some(EnvKind::Pendulum),
            _ => None,
        }
    }
}

/// The acrobot with the success criterion, so training logs which episodes balanced.
#[derive(Clone, Debug)]
pub struct AcrobotTask {
    pub env: Acrobot,
    pub criterion: Criterion,
}

impl AcrobotTask {
    pub fn new(config: &Config) -> Self {
        Self {
            env: Acrobot::new(config.env.clone()),
            criterion: config.criterion.clone(),
        }
    }
}

impl Env for AcrobotTask {
    fn obs_dim(&self) -> usize {
        4
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn action_limit(&self) -> f64 {
        self.env.action_limit()
    }
    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        Env::reset(&mut self.env, rng, obs);
    }
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Transition {
        Env::step(&mut self.env, action, obs)
    }
    fn judge_episode(&self, observations: &[f32]) -> Option<bool> {
        let obs: Vec<[f64; 4]> = observations
            .chunks_exact(4)
            .map(|o| [o[0] as f64, o[1] as f64, o[2] as f64, o[3] as f64])
            .collect();
        Some(self.criterion.is_balanced(&obs))
    }
    fn save_state(&self) -> Option<Vec<f64>> {
        Env::save_state(&self.env)
    }
    fn load_state(&mut self, state: &[f64]) -> bool {
        Env::load_state(&mut self.env, state)
    }
}

/// `eval.json` of a trained acrobot agent. Key names are a contract (`mean_return`,
/// `std_return`, `map_balanced_fraction`, `criterion`, `env_steps`).
#[derive(Clone, Debug, Serialize)]
pub struct AcrobotEval {
    pub algo: String,
    pub seed: u64,
    pub env_steps: usize,
    /// Mean undiscounted return over the fixed evaluation states (SPEC §6).
    pub mean_return: f64,
    /// Population std of the returns over those states.
    pub std_return: f64,
    pub episodes: usize,
    pub eval_seed: u64,
    pub eval_balanced_fraction: f64,
    pub map_balanced_fraction: f64,
    /// The paper's statistic: the return of the last training episode.
    pub last_episode_return: f64,
    /// The balance map under the authors' figure criterion (L1 < 0.2, last 10 steps).
    pub map_balanced_fraction_l1_0_2: f64,
    pub criterion: CriterionReport,
    pub wall_time_s: f64,
    pub returns: Vec<f64>,
}

/// Evaluates a trained acrobot policy (SPEC §6) and writes `eval.json`, the balance maps
/// (default criterion and the authors' looser one), the trajectory and the learning curve.
pub fn finish_acrobot(
    dir: &Path,
    config: &Config,
    policy: &mut dyn Policy,
    info: (&str, u64, usize),
    metrics: &Metrics,
    wall_time_s: f64,
) -> Result<AcrobotEval> {
    let (algo, seed, env_steps) = info;
    let env = &config.env;
    let reward = eval::evaluate_reward(policy, env, &config.eval, &config.criterion);
    let map = eval::balance_map(policy, env, &config.eval, &config.criterion);
    let loose = Criterion::authors_figure();
    let map_loose = eval::balance_map(policy, env, &config.eval, &loose);
    let rec = eval::trajectory(policy, env, &config.eval, &config.criterion);
    eval::write::write_balance_map(dir, &map, "balance_map")?;
    eval::write::write_balance_map(dir, &map_loose, "balance_map_l1_0.2")?;
    eval::write::write_trajectory(dir, &rec)?;
    eval::animation::write_trajectory_gif(
        &dir.join("trajectory.gif"),
        &rec,
        env,
        eval::animation::RUN_GIF_SIZE,
        1.0,
    )?;
    learning_curve(dir, algo, metrics, 0.0)?;
    let last = metrics
        .column("episode_return")
        .and_then(|r| r.last().copied())
        .unwrap_or(f64::NAN);
    let report = AcrobotEval {
        algo: algo.to_string(),
        seed,
        env_steps,
        mean_return: reward.mean_return,
        std_return: reward.std_return,
        episodes: reward.episodes,
        eval_seed: config.eval.seed,
        eval_balanced_fraction: reward.balanced_fraction,
        map_balanced_fraction: map.fraction,
        last_episode_return: last,
        map_balanced_fraction_l1_0_2: map_loose.fraction,
        criterion: (&config.criterion).into(),
        wall_time_s,
        returns: reward.returns,
    };
    write_json(&dir.join("eval.json"), &report)?;
    Ok(report)
}

/// `learning_curve.{png,svg}`: episode return against environment steps, smoothed.
pub fn learning_curve(dir: &Path, label: &str, metrics: &Metrics, x_shift: f64) -> Result<()> {
    let (Some(x), Some(y)) = (
        metrics.column("env_steps"),
        metrics.column("episode_return"),
    ) else {
        return Ok(());
    };
    if x.len() < 2 {
        return Ok(());
    }
    let window = (x.len() / 50).clamp(1, 100);
    let series = crate::report::curves::aggregate_runs(label, &[(x, y)], 400, window, x_shift)?;
    plots::learning_curves(
        dir.join("learning_curve"),
        &[series],
        &format!("Learning curve: {label}"),
        "environment steps",
        "episode return",
    )
}

/// `eval.json` of a Pendulum run: deterministic policy, seeded initial states.
#[derive(Clone, Debug, Serialize)]
pub struct PendulumEval {
    pub algo: String,
    pub seed: u64,
    pub env_steps: usize,
    pub mean_return: f64,
    pub std_return: f64,
    pub episodes: usize,
    pub eval_seed: u64,
    pub wall_time_s: f64,
    pub returns: Vec<f64>,
}

/// Runs `episodes` deterministic Pendulum episodes with `act` (actions in [-1, 1]).
pub fn evaluate_pendulum(
    act: &mut dyn FnMut(&[f32], &mut [f32]),
    episodes: usize,
    eval_seed: u64,
) -> Vec<f64> {
    let mut rng = rng::stream(eval_seed, "pendulum-evaluation");
    let mut env = Pendulum::new(PendulumConfig::default());
    let limit = env.action_limit() as f32;
    let (mut obs, mut next) = ([0.0f32; 3], [0.0f32; 3]);
    let mut a = [0.0f32; 1];
    (0..episodes)
        .map(|_| {
            env.reset(&mut rng, &mut obs);
            let mut ret = 0.0;
            loop {
                act(&obs, &mut a);
                let t = env.step(&[a[0] * limit], &mut next);
                ret += t.reward;
                obs = next;
                if t.terminated || t.truncated {
                    break ret;
                }
            }
        })
        .collect()
}

/// Evaluates a Pendulum agent over 10 episodes (the zoo's protocol) and writes `eval.json`
/// and the learning curve.
pub fn finish_pendulum(
    dir: &Path,
    act: &mut dyn FnMut(&[f32], &mut [f32]),
    info: (&str, u64, usize),
    eval_seed: u64,
    metrics: &Metrics,
    wall_time_s: f64,
) -> Result<PendulumEval> {
    let (algo, seed, env_steps) = info;
    let returns = evaluate_pendulum(act, 10, eval_seed);
    let (mean_return, std_return) = eval::mean_std(&returns);
    learning_curve(dir, algo, metrics, 0.0)?;
    let report = PendulumEval {
        algo: algo.to_string(),
        seed,
        env_steps,
        mean_return,
        std_return,
        episodes: returns.len(),
        eval_seed,
        wall_time_s,
        returns,
    };
    write_json(&dir.join("eval.json"), &report)?;
    Ok(report)
}
