//! The evaluation protocol of docs/evaluation.md, for any [`Policy`]: the success criterion
//! T(s), the final-reward evaluation over a fixed seeded set of initial states, the balance
//! map, and the trajectory from hanging straight down.
//! Eval layer: imports `control`, `env`, `report` and ground.

pub mod animation;
pub mod chain;
pub mod criterion;
pub mod perturb;
pub mod protocol;
pub mod rollout;
pub mod tune;
pub mod write;

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

pub use criterion::{Criterion, CriterionReport, Norm};
pub use rollout::{Episode, SubstepTrace, run_episodes, run_traced};

use crate::control::Policy;
use crate::env::AcrobotConfig;
use crate::rng;

/// How trained agents and controllers are judged (docs/evaluation.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Seed of the fixed set of initial states (the same for every algorithm and run).
    pub seed: u64,
    /// Number of initial states drawn from the reset distribution.
    pub episodes: usize,
    /// Grid points per axis of the balance map (th1 in [0, 2pi], th2 in [-pi, pi]).
    pub map_points: usize,
    /// Initial state of the trajectory figure.
    pub trajectory_init: [f64; 4],
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            seed: 20_200_101,
            episodes: 100,
            map_points: 41,
            trajectory_init: [-PI / 2.0, 0.0, 0.0, 0.0],
        }
    }
}

/// Most evaluation episodes, and most balance-map points per axis (a million cells).
pub const MAX_EPISODES: usize = 1_000_000;
pub const MAX_MAP_POINTS: usize = 1001;
/// Largest magnitude of an initial state's component (rad, rad/s, m, m/s): beyond it the
/// physics means nothing (angles lose their precision, rates blow the integrator up).
pub const MAX_INIT: f64 = 1e3;

impl EvalConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=MAX_EPISODES).contains(&self.episodes) {
            return Err(format!(
                "eval.episodes = {}, expected 1 to {MAX_EPISODES}",
                self.episodes
            ));
        }
        if !(2..=MAX_MAP_POINTS).contains(&self.map_points) {
            return Err(format!(
                "eval.map_points = {}, expected 2 to {MAX_MAP_POINTS} per axis",
                self.map_points
            ));
        }
        if let Some(x) = self
            .trajectory_init
            .iter()
            .find(|x| !(x.is_finite() && x.abs() <= MAX_INIT))
        {
            return Err(format!(
                "eval.trajectory_init has {x}, expected finite values within ±{MAX_INIT}"
            ));
        }
        Ok(())
    }

    /// The fixed evaluation states: `episodes` draws of the reset distribution from a
    /// generator seeded by `seed` alone (independent of any training randomness).
    pub fn initial_states(&self, env: &AcrobotConfig) -> Vec<[f64; 4]> {
        let mut rng = rng::stream(self.seed, "evaluation-initial-states");
        (0..self.episodes)
            .map(|_| env.sample_initial_state(&mut rng))
            .collect()
    }
}

/// Final-reward evaluation (docs/evaluation.md#final-reward): deterministic policy, fixed initial
/// states.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardEval {
    pub episodes: usize,
    /// Mean undiscounted episode return over the initial states.
    pub mean_return: f64,
    /// Population standard deviation of the returns over the initial states.
    pub std_return: f64,
    /// Fraction of those episodes that satisfy T(s).
    pub balanced_fraction: f64,
    pub returns: Vec<f64>,
}

/// Runs the final-reward evaluation.
pub fn evaluate_reward(
    policy: &mut dyn Policy,
    env: &AcrobotConfig,
    eval: &EvalConfig,
    criterion: &Criterion,
) -> RewardEval {
    let inits = eval.initial_states(env);
    let episodes = run_episodes(policy, env, &inits, env.episode_steps);
    let returns: Vec<f64> = episodes.iter().map(Episode::episode_return).collect();
    let balanced = episodes
        .iter()
        .filter(|e| criterion.is_balanced(&e.observations))
        .count();
    let (mean_return, std_return) = mean_std(&returns);
    RewardEval {
        episodes: returns.len(),
        mean_return,
        std_return,
        balanced_fraction: balanced as f64 / returns.len().max(1) as f64,
        returns,
    }
}

/// Mean and population standard deviation (0, 0 for an empty slice).
pub fn mean_std(x: &[f64]) -> (f64, f64) {
    if x.is_empty() {
        return (0.0, 0.0);
    }
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// `n` evenly spaced points from `lo` to `hi` inclusive (numpy's linspace).
pub fn linspace(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    match n {
        0 => vec![],
        1 => vec![lo],
        _ => (0..n)
            .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
            .collect(),
    }
}

/// The balance map (docs/evaluation.md#balance-map): T(s) from every cell of a grid of initial
/// angles, zero velocities. JSON keys are a contract: `th1`, `th2`, `balanced` (`[th1][th2]`),
/// `fraction`, `criterion`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BalanceMap {
    pub policy: String,
    pub th1: Vec<f64>,
    pub th2: Vec<f64>,
    /// `balanced[i][j]`: the episode from `[th1[i], th2[j], 0, 0]` satisfies T(s).
    pub balanced: Vec<Vec<bool>>,
    pub fraction: f64,
    pub criterion: CriterionReport,
}

pub fn balance_map(
    policy: &mut dyn Policy,
    env: &AcrobotConfig,
    eval: &EvalConfig,
    criterion: &Criterion,
) -> BalanceMap {
    let th1 = linspace(0.0, 2.0 * PI, eval.map_points);
    let th2 = linspace(-PI, PI, eval.map_points);
    let inits: Vec<[f64; 4]> = th1
        .iter()
        .flat_map(|&a| th2.iter().map(move |&b| [a, b, 0.0, 0.0]))
        .collect();
    let episodes = run_episodes(policy, env, &inits, env.episode_steps);
    let flags: Vec<bool> = episodes
        .iter()
        .map(|e| criterion.is_balanced(&e.observations))
        .collect();
    let balanced: Vec<Vec<bool>> = flags.chunks(th2.len()).map(<[bool]>::to_vec).collect();
    let fraction = flags.iter().filter(|&&b| b).count() as f64 / flags.len().max(1) as f64;
    BalanceMap {
        policy: policy.name(),
        th1,
        th2,
        balanced,
        fraction,
        criterion: criterion.into(),
    }
}

/// The trajectory figure's data (docs/evaluation.md#trajectory): one deterministic episode from
/// `eval.trajectory_init`, per agent step and per substep.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryRecord {
    pub policy: String,
    pub episode: Episode,
    pub trace: SubstepTrace,
    pub agent_dt: f64,
    pub balanced: bool,
}

pub fn trajectory(
    policy: &mut dyn Policy,
    env: &AcrobotConfig,
    eval: &EvalConfig,
    criterion: &Criterion,
) -> TrajectoryRecord {
    let (episode, trace) = run_traced(policy, env, eval.trajectory_init, env.episode_steps);
    let balanced = criterion.is_balanced(&episode.observations);
    TrajectoryRecord {
        policy: policy.name(),
        episode,
        trace,
        agent_dt: env.agent_dt(),
        balanced,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::FeedbackOnly;
    use crate::env::GOAL;
    use crate::env::LinearFeedback;

    const PAPER_K: [f64; 4] = [-1649.86567367, -460.15780461, -716.07110032, -278.15312267];

    #[test]
    fn linspace_matches_numpy() {
        let x = linspace(0.0, 2.0 * PI, 41);
        assert_eq!(x.len(), 41);
        assert_eq!(x[0], 0.0);
        assert_eq!(x[40], 2.0 * PI);
        assert!((x[10] - PI / 2.0).abs() < 1e-15);
    }

    #[test]
    fn evaluation_states_are_fixed_by_the_seed() {
        let env = AcrobotConfig::default();
        let eval = EvalConfig::default();
        assert_eq!(eval.initial_states(&env), eval.initial_states(&env));
        let other = EvalConfig {
            seed: 1,
            ..EvalConfig::default()
        };
        assert_ne!(eval.initial_states(&env), other.initial_states(&env));
    }

    #[test]
    fn lqr_alone_balances_only_near_the_top() {
        let env = AcrobotConfig::default();
        let eval = EvalConfig::default();
        let mut lqr = FeedbackOnly(LinearFeedback {
            gain: PAPER_K,
            goal: GOAL,
        });
        let map = balance_map(&mut lqr, &env, &eval, &Criterion::default());
        assert_eq!(map.balanced.len(), 41);
        assert_eq!(map.balanced[0].len(), 41);
        // The upright cell balances; hanging down does not.
        assert!(map.balanced[10][20], "[pi/2, 0] is the goal");
        assert!(!map.balanced[30][20], "[3pi/2, 0] hangs down");
        // The paper's gain alone balances about 19% of the map cells; the count is exact
        // (the map is deterministic).
        let count = map.balanced.iter().flatten().filter(|&&b| b).count();
        assert_eq!(count, 321, "fraction {}", map.fraction);
        assert_eq!(map.fraction, count as f64 / 1681.0);
    }
}
