//! Evaluation on the chain systems (`docs/systems.md`): batched rollouts of a [`ChainPolicy`],
//! success T(s) from the reset distribution, from a box around the goal, and the balance map
//! over the system's own 2-D slice of initial states. Eval layer: imports `control`, `env` and
//! ground.

use serde::Serialize;

use crate::control::SystemLqr;
use crate::env::chain::MAX_STATE;
use crate::env::system::{MapSlice, Reset, System};
use crate::env::{ChainBatch, ChainStep, Input};
use crate::rng::{self, Rng};
use rand::Rng as _;
use std::sync::Arc;

/// Decides, once per agent step, the input of each of a batch of chain systems.
pub trait ChainPolicy {
    fn name(&self) -> String;
    /// Starts `n` fresh episodes.
    fn reset(&mut self, n: usize);
    /// `obs[j]`: the observation of environment j (first `state_dim` entries).
    fn act(&mut self, obs: &[[f64; MAX_STATE]], inputs: &mut [Input]);
}

/// The system's LQR alone, in charge from the first step, recomputed every substep.
pub struct LqrOnly(pub crate::env::Gain);

impl LqrOnly {
    pub fn design(sys: &System) -> Result<LqrOnly, crate::control::LqrError> {
        Ok(LqrOnly(SystemLqr::design(sys)?.gain()))
    }
}

impl ChainPolicy for LqrOnly {
    fn name(&self) -> String {
        "lqr".into()
    }
    fn reset(&mut self, _n: usize) {}
    fn act(&mut self, _obs: &[[f64; MAX_STATE]], inputs: &mut [Input]) {
        inputs.fill(Input::Feedback(self.0));
    }
}

/// No input at all.
pub struct ZeroInput;

impl ChainPolicy for ZeroInput {
    fn name(&self) -> String {
        "zero".into()
    }
    fn reset(&mut self, _n: usize) {}
    fn act(&mut self, _obs: &[[f64; MAX_STATE]], inputs: &mut [Input]) {
        inputs.fill(Input::Hold(0.0));
    }
}

/// One episode, per agent step; it ends early where the cart leaves the rail.
#[derive(Clone, Debug, PartialEq)]
pub struct ChainEpisode {
    pub observations: Vec<Vec<f64>>,
    pub rewards: Vec<f64>,
    pub terminated: bool,
    pub balanced: bool,
}

impl ChainEpisode {
    pub fn episode_return(&self) -> f64 {
        self.rewards.iter().sum()
    }

    /// For a balanced episode, the simulated time (s) after which every observation stays
    /// within `threshold` of the goal: the swing-up time. `None` otherwise.
    pub fn swingup_time(&self, threshold: f64, agent_dt: f64) -> Option<f64> {
        if !self.balanced {
            return None;
        }
        let inside = |o: &Vec<f64>| o.iter().map(|x| x * x).sum::<f64>().sqrt() < threshold;
        let first = self
            .observations
            .iter()
            .rposition(|o| !inside(o))
            .map_or(0, |k| k + 1);
        Some(first as f64 * agent_dt)
    }
}

/// One episode of the system's length from each initial state, all in one batch.
pub fn run_episodes<S: AsRef<[f64]>>(
    sys: &Arc<System>,
    policy: &mut dyn ChainPolicy,
    inits: &[S],
) -> Vec<ChainEpisode> {
    let n = inits.len();
    let dim = sys.state_dim();
    let mut batch = ChainBatch::new(sys.clone());
    batch.reset_to(inits);
    policy.reset(n);
    let mut obs: Vec<[f64; MAX_STATE]> = (0..n)
        .map(|j| {
            let mut o = [0.0; MAX_STATE];
            sys.observe(&batch.state(j), &mut o);
            o
        })
        .collect();
    let mut inputs = vec![Input::Hold(0.0); n];
    let mut out = vec![ChainStep::default(); n];
    let mut episodes = vec![
        ChainEpisode {
            observations: Vec::new(),
            rewards: Vec::new(),
            terminated: false,
            balanced: false,
        };
        n
    ];
    for _ in 0..sys.episode_steps() {
        policy.act(&obs, &mut inputs);
        batch.step(&inputs, &mut out);
        for (j, (e, r)) in episodes.iter_mut().zip(&out).enumerate() {
            obs[j] = r.obs;
            if e.terminated {
                continue;
            }
            e.observations.push(r.obs[..dim].to_vec());
            e.rewards.push(r.reward);
            e.terminated = r.terminated;
        }
        if episodes.iter().all(|e| e.terminated) {
            break;
        }
    }
    for e in &mut episodes {
        e.balanced = !e.terminated && sys.is_balanced(&e.observations);
    }
    episodes
}

/// Success and return over a set of episodes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Outcome {
    pub episodes: usize,
    pub balanced_fraction: f64,
    pub mean_return: f64,
    pub std_return: f64,
    /// Episodes that left the rail.
    pub terminated: usize,
}

pub fn outcome(episodes: &[ChainEpisode]) -> Outcome {
    let n = episodes.len().max(1) as f64;
    let returns: Vec<f64> = episodes.iter().map(ChainEpisode::episode_return).collect();
    let mean = returns.iter().sum::<f64>() / n;
    let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    Outcome {
        episodes: episodes.len(),
        balanced_fraction: episodes.iter().filter(|e| e.balanced).count() as f64 / n,
        mean_return: mean,
        std_return: var.sqrt(),
        terminated: episodes.iter().filter(|e| e.terminated).count(),
    }
}

/// `n` starts from the system's reset distribution (or the `wide` one), drawn from the
/// seeded stream `"chain-eval-starts"`.
pub fn reset_starts(sys: &System, n: usize, seed: u64, wide: bool) -> Vec<Vec<f64>> {
    let sys = if wide {
        let mut spec = sys.spec().clone();
        spec.reset = Reset::wide(0.0);
        // Only the reset changes, so the spec stays valid.
        System::new(spec).unwrap_or_else(|_| sys.clone())
    } else {
        sys.clone()
    };
    let mut rng = rng::stream(seed, "chain-eval-starts");
    (0..n)
        .map(|_| sys.sample_reset(&mut rng)[..sys.state_dim()].to_vec())
        .collect()
}

/// `n` starts with every coordinate uniform in goal ± `delta`.
pub fn box_starts(sys: &System, n: usize, delta: f64, rng: &mut Rng) -> Vec<Vec<f64>> {
    (0..n)
        .map(|_| {
            (0..sys.state_dim())
                .map(|_| rng.random_range(-delta..delta))
                .collect()
        })
        .collect()
}

/// The balance map over the system's slice.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChainMap {
    pub system: String,
    pub policy: String,
    /// Names of the two axes (state components).
    pub axes: [String; 2],
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    /// `balanced[i][j]`: the episode from `x[i], y[j]` (the rest at the goal) satisfies T(s).
    pub balanced: Vec<Vec<bool>>,
    pub fraction: f64,
}

pub fn balance_map(sys: &Arc<System>, policy: &mut dyn ChainPolicy, points: usize) -> ChainMap {
    let (x, y, inits) = map_starts(sys, points);
    let episodes = run_episodes(sys, policy, &inits);
    let flags: Vec<bool> = episodes.iter().map(|e| e.balanced).collect();
    let fraction = flags.iter().filter(|&&b| b).count() as f64 / flags.len().max(1) as f64;
    ChainMap {
        system: sys.name().into(),
        policy: policy.name(),
        axes: sys.map_slice().names,
        balanced: flags.chunks(y.len().max(1)).map(<[bool]>::to_vec).collect(),
        x,
        y,
        fraction,
    }
}

/// The balance map's grid of initial states (the system's [`MapSlice`], `points` per axis,
/// the rest at the goal): the two axes and the states, `x` major.
pub fn map_starts(sys: &System, points: usize) -> (Vec<f64>, Vec<f64>, Vec<Vec<f64>>) {
    let MapSlice { coords, ranges, .. } = sys.map_slice();
    let axis = |(lo, hi): (f64, f64)| -> Vec<f64> {
        (0..points)
            .map(|i| lo + (hi - lo) * i as f64 / points as f64)
            .collect()
    };
    let (x, y) = (axis(ranges[0]), axis(ranges[1]));
    let inits: Vec<Vec<f64>> = x
        .iter()
        .flat_map(|&a| {
            y.iter().map(move |&b| {
                let mut s = vec![0.0; sys.state_dim()];
                s[coords[0]] = a;
                s[coords[1]] = b;
                s
            })
        })
        .collect();
    (x, y, inits)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(norms: &[f64], balanced: bool) -> ChainEpisode {
        ChainEpisode {
            observations: norms.iter().map(|&n| vec![0.6 * n, 0.8 * n]).collect(),
            rewards: vec![0.0; norms.len()],
            terminated: false,
            balanced,
        }
    }

    #[test]
    fn the_swingup_time_is_when_the_state_stays_near_the_goal() {
        // Inside at steps 1 and 3.., outside at 0 and 2: it stays inside from the fourth
        // post-step observation on, i.e. after 3 agent steps.
        let e = episode(&[1.0, 0.05, 0.2, 0.05, 0.01, 0.0], true);
        assert_eq!(e.swingup_time(0.1, 0.5), Some(1.5));
        assert_eq!(episode(&[0.0, 0.0], true).swingup_time(0.1, 0.5), Some(0.0));
        assert_eq!(
            e.swingup_time(0.01, 0.5),
            Some(2.5),
            "the threshold is strict"
        );
        let mut failed = e.clone();
        failed.balanced = false;
        assert_eq!(failed.swingup_time(0.1, 0.5), None);
    }
}
