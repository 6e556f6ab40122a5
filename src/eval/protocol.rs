//! The evaluate-everything protocol: the final-reward evaluation, the balance maps (the run's
//! criterion and the authors' looser figure criterion) and the trajectory (CSV, figure, GIF) of a policy, written
//! with `eval.json` — the one place that file is assembled, for trained agents and
//! controllers alike. Eval layer: imports control, env, report, io and ground.

use std::path::Path;

use anyhow::Result;
use serde::Serialize;

use super::{Criterion, CriterionReport, EvalConfig, mean_std, write};
use crate::control::Policy;
use crate::env::{AcrobotConfig, Env, Pendulum, PendulumConfig};
use crate::io::write_json;
use crate::rng;

/// What is known about a trained run when it is evaluated (absent for a controller).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunFacts {
    pub algo: String,
    pub seed: u64,
    pub env_steps: usize,
    /// The run had not finished its `total_steps` (an interrupted or still-running run).
    pub partial: bool,
    /// The paper's statistic: the return of the last training episode.
    pub last_episode_return: f64,
    pub wall_time_s: f64,
}

/// `eval.json` on the acrobot. Key names are a contract (`mean_return`, `std_return`,
/// `map_balanced_fraction`, `criterion`, `env_steps`); a trained run has `algo`, `seed`,
/// `env_steps`, `last_episode_return` and `wall_time_s`, a controller has `policy` instead.
#[derive(Clone, Debug, Serialize)]
pub struct AcrobotEval {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub policy: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub algo: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub env_steps: Option<usize>,
    /// True (and only then written) when the run had not finished its `total_steps`.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub partial: bool,
    /// Mean undiscounted return over the fixed evaluation states.
    pub mean_return: f64,
    /// Population std of the returns over those states.
    pub std_return: f64,
    pub episodes: usize,
    pub eval_seed: u64,
    /// Fraction of the evaluation episodes that satisfy T(s).
    pub eval_balanced_fraction: f64,
    pub map_balanced_fraction: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub last_episode_return: Option<f64>,
    /// The balance map under the authors' figure criterion (L1 < 0.2, last 10 steps).
    pub map_balanced_fraction_l1_0_2: f64,
    pub criterion: CriterionReport,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wall_time_s: Option<f64>,
    pub returns: Vec<f64>,
}

/// Evaluates an acrobot policy and writes `eval.json`, the balance maps (`balance_map*`) and
/// the trajectory (`trajectory*`) into `dir`.
pub fn evaluate_acrobot(
    dir: &Path,
    policy: &mut dyn Policy,
    env: &AcrobotConfig,
    eval: &EvalConfig,
    criterion: &Criterion,
    run: Option<RunFacts>,
) -> Result<AcrobotEval> {
    let reward = super::evaluate_reward(policy, env, eval, criterion);
    let map = super::balance_map(policy, env, eval, criterion);
    let loose = Criterion::authors_figure();
    let map_loose = super::balance_map(policy, env, eval, &loose);
    let rec = super::trajectory(policy, env, eval, criterion);
    write::write_balance_map(dir, &map, "balance_map")?;
    write::write_balance_map(dir, &map_loose, "balance_map_l1_0.2")?;
    write::write_trajectory(dir, &rec)?;
    super::animation::write_trajectory_gif(
        &dir.join("trajectory.gif"),
        &rec,
        env,
        super::animation::RUN_GIF_SIZE,
        1.0,
    )?;
    let policy_name = run.is_none().then(|| policy.name());
    let report = AcrobotEval {
        policy: policy_name,
        algo: run.as_ref().map(|r| r.algo.clone()),
        seed: run.as_ref().map(|r| r.seed),
        env_steps: run.as_ref().map(|r| r.env_steps),
        partial: run.as_ref().is_some_and(|r| r.partial),
        mean_return: reward.mean_return,
        std_return: reward.std_return,
        episodes: reward.episodes,
        eval_seed: eval.seed,
        eval_balanced_fraction: reward.balanced_fraction,
        map_balanced_fraction: map.fraction,
        last_episode_return: run.as_ref().map(|r| r.last_episode_return),
        map_balanced_fraction_l1_0_2: map_loose.fraction,
        criterion: criterion.into(),
        wall_time_s: run.as_ref().map(|r| r.wall_time_s),
        returns: reward.returns,
    };
    write_json(&dir.join("eval.json"), &report)?;
    Ok(report)
}

/// `eval.json` of a Pendulum run: deterministic policy, seeded initial states.
#[derive(Clone, Debug, Serialize)]
pub struct PendulumEval {
    pub algo: String,
    pub seed: u64,
    pub env_steps: usize,
    /// True (and only then written) when the run had not finished its `total_steps`.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub partial: bool,
    pub mean_return: f64,
    pub std_return: f64,
    pub episodes: usize,
    pub eval_seed: u64,
    pub wall_time_s: f64,
    pub returns: Vec<f64>,
}

/// Runs `episodes` deterministic Pendulum episodes with `act` (actions in [-1, 1]).
pub fn pendulum_returns(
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

/// Evaluates a Pendulum agent over 10 episodes (the zoo's protocol) and writes `eval.json`.
pub fn evaluate_pendulum(
    dir: &Path,
    act: &mut dyn FnMut(&[f32], &mut [f32]),
    run: RunFacts,
    eval_seed: u64,
) -> Result<PendulumEval> {
    let returns = pendulum_returns(act, 10, eval_seed);
    let (mean_return, std_return) = mean_std(&returns);
    let report = PendulumEval {
        algo: run.algo,
        seed: run.seed,
        env_steps: run.env_steps,
        partial: run.partial,
        mean_return,
        std_return,
        episodes: returns.len(),
        eval_seed,
        wall_time_s: run.wall_time_s,
        returns,
    };
    write_json(&dir.join("eval.json"), &report)?;
    Ok(report)
}
