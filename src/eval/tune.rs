//! The seeded random search that tunes the energy swing-up's gains and thresholds, scoring
//! each candidate on the balance map and the final-reward evaluation. May import control, env
//! and ground.

use rand::Rng as _;
use serde::{Deserialize, Serialize};

use crate::control::{EnergyConfig, EnergySwingUp, Lqr};
use crate::env::AcrobotConfig;
use crate::eval::{self, Criterion, EvalConfig};
use crate::rng;

/// What one candidate scored: the balance map and the final-reward evaluation
/// (docs/evaluation.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnergyScore {
    /// Fraction of the balance-map cells that satisfy T(s).
    pub map_fraction: f64,
    /// Mean return over the fixed evaluation states.
    pub mean_return: f64,
    /// Population standard deviation of those returns.
    pub std_return: f64,
    /// Fraction of the evaluation states that satisfy T(s).
    pub balanced_fraction: f64,
    /// Cells of the balance map.
    pub map_cells: usize,
    /// Evaluation states.
    pub episodes: usize,
}

impl EnergyScore {
    /// The fraction of all the initial states of both evaluations that satisfy T(s) (both sets
    /// are zero-velocity starts: the map's grid and draws of the reset distribution,
    /// docs/model.md#reset and §6, so each counts as one more sample of the same success rate).
    pub fn pooled_fraction(&self) -> f64 {
        let cells = self.map_cells as f64;
        let episodes = self.episodes as f64;
        (self.map_fraction * cells + self.balanced_fraction * episodes)
            / (cells + episodes).max(1.0)
    }

    /// Ranking: the pooled balanced fraction first, then the mean return.
    fn key(&self) -> (f64, f64) {
        (self.pooled_fraction(), self.mean_return)
    }

    fn beats(&self, other: &EnergyScore) -> bool {
        self.key() > other.key()
    }
}

/// Scores one configuration on the balance map and the final-reward evaluation.
pub fn score(
    lqr: &Lqr,
    env: &AcrobotConfig,
    eval: &EvalConfig,
    criterion: &Criterion,
    cfg: &EnergyConfig,
) -> EnergyScore {
    let mut policy = EnergySwingUp::new(lqr, env, cfg);
    let map = eval::balance_map(&mut policy, env, eval, criterion);
    let reward = eval::evaluate_reward(&mut policy, env, eval, criterion);
    EnergyScore {
        map_fraction: map.fraction,
        mean_return: reward.mean_return,
        std_return: reward.std_return,
        balanced_fraction: reward.balanced_fraction,
        map_cells: map.th1.len() * map.th2.len(),
        episodes: reward.episodes,
    }
}

/// The seeded random search of [`tune`]: `samples` draws from the whole search box, then
/// `refine` perturbations of the best so far, their spread shrinking geometrically.
#[derive(Clone, Debug, PartialEq)]
pub struct TuneConfig {
    pub seed: u64,
    /// Candidates drawn log-uniformly from the search box.
    pub samples: usize,
    /// Local perturbations of the incumbent after the global phase.
    pub refine: usize,
    /// Half-width, in log space, of the first refinement moves (a factor `e^spread`); it
    /// shrinks geometrically to 5% of that over the refinement phase.
    pub spread: f64,
    /// Start the search from this configuration (scored first).
    pub start: EnergyConfig,
}

impl Default for TuneConfig {
    /// The run that produced [`EnergyConfig::default`] (its best, rounded to four digits):
    /// from hand-picked gains with the ellipsoid hand-over alone (82% of the balance map),
    /// the global phase reached 95%, the refinement 100% and then a higher mean return.
    fn default() -> Self {
        Self {
            seed: 1995,
            samples: 1500,
            refine: 1500,
            spread: 1.0,
            start: EnergyConfig {
                kp: 10.0,
                kd: 2.0,
                alpha: 0.5,
                ke: 0.5,
                lookahead: 0.0,
                kick: 5.0,
                kick_energy: 0.05,
                handover: 1.0e4,
                release: 1.0e5,
                capture_horizon: 0.0,
                capture_cost: 1530.0,
            },
        }
    }
}

/// The best configuration found and its score.
#[derive(Clone, Debug, PartialEq)]
pub struct TuneResult {
    pub best: EnergyConfig,
    pub score: EnergyScore,
    /// Candidates scored (including the start).
    pub evaluated: usize,
}

/// Search box of each parameter (log-uniform where the lower end is > 0; a parameter drawn
/// below `zero_below` is set to 0, so that "term off" is a candidate too).
struct Range {
    lo: f64,
    hi: f64,
    zero_below: f64,
}

impl Range {
    const fn new(lo: f64, hi: f64, zero_below: f64) -> Range {
        Range { lo, hi, zero_below }
    }
}

const KP: Range = Range::new(1.0, 200.0, 0.0);
const KD: Range = Range::new(0.1, 40.0, 0.0);
const ALPHA: Range = Range::new(0.01, 3.0, 0.03);
const KE: Range = Range::new(0.001, 5.0, 0.003);
const LOOKAHEAD: Range = Range::new(0.005, 0.2, 0.01);
const HANDOVER: Range = Range::new(100.0, 1e6, 0.0);
const CAPTURE_HORIZON: Range = Range::new(0.05, 3.0, 0.1);
const CAPTURE_COST: Range = Range::new(10.0, 1e5, 0.0);
/// `release / handover`.
const RELEASE_RATIO: Range = Range::new(1.0, 1000.0, 0.0);

fn log_uniform(rng: &mut rng::Rng, r: &Range) -> f64 {
    let x = (rng.random_range(r.lo.ln()..=r.hi.ln())).exp();
    if x < r.zero_below { 0.0 } else { x }
}

/// With probability 1/2, `x * exp(U(-spread, spread))` kept inside the box (a term that is
/// off, 0, is switched on at a fresh draw from the box); otherwise `x` unchanged.
fn perturb(rng: &mut rng::Rng, x: f64, r: &Range, spread: f64) -> f64 {
    if rng.random_bool(0.5) {
        return x;
    }
    if x < r.lo {
        return log_uniform(rng, r);
    }
    let step: f64 = rng.random_range(-1.0..=1.0) * spread;
    let y = (x.ln() + step).exp().clamp(r.lo, r.hi);
    if y < r.zero_below { 0.0 } else { y }
}

fn sample(rng: &mut rng::Rng, base: &EnergyConfig) -> EnergyConfig {
    let handover = log_uniform(rng, &HANDOVER);
    EnergyConfig {
        kp: log_uniform(rng, &KP),
        kd: log_uniform(rng, &KD),
        alpha: log_uniform(rng, &ALPHA),
        ke: log_uniform(rng, &KE),
        lookahead: log_uniform(rng, &LOOKAHEAD),
        handover,
        release: handover * log_uniform(rng, &RELEASE_RATIO),
        capture_horizon: log_uniform(rng, &CAPTURE_HORIZON),
        capture_cost: log_uniform(rng, &CAPTURE_COST),
        ..base.clone()
    }
}

fn neighbour(rng: &mut rng::Rng, c: &EnergyConfig, spread: f64) -> EnergyConfig {
    let handover = perturb(rng, c.handover, &HANDOVER, spread);
    let ratio = perturb(rng, c.release / c.handover, &RELEASE_RATIO, spread);
    EnergyConfig {
        kp: perturb(rng, c.kp, &KP, spread),
        kd: perturb(rng, c.kd, &KD, spread),
        alpha: perturb(rng, c.alpha, &ALPHA, spread),
        ke: perturb(rng, c.ke, &KE, spread),
        lookahead: perturb(rng, c.lookahead, &LOOKAHEAD, spread),
        handover,
        release: handover * ratio,
        capture_horizon: perturb(rng, c.capture_horizon, &CAPTURE_HORIZON, spread),
        capture_cost: perturb(rng, c.capture_cost, &CAPTURE_COST, spread),
        ..c.clone()
    }
}

/// Seeded random search over the gains and thresholds, scored by [`score`] (the pooled
/// balanced fraction first, the mean return second). `progress(i, candidate, score, is_new_best)` is called
/// after every candidate. Deterministic for a given `tune.seed`.
pub fn tune(
    lqr: &Lqr,
    env: &AcrobotConfig,
    eval: &EvalConfig,
    criterion: &Criterion,
    tune: &TuneConfig,
    mut progress: impl FnMut(usize, &EnergyConfig, &EnergyScore, bool),
) -> TuneResult {
    let mut rng = rng::stream(tune.seed, "energy-tuning");
    let mut best = tune.start.clone();
    let mut best_score = score(lqr, env, eval, criterion, &best);
    progress(0, &best, &best_score, true);
    let total = tune.samples + tune.refine;
    for i in 0..total {
        let candidate = if i < tune.samples {
            sample(&mut rng, &tune.start)
        } else {
            let t = (i - tune.samples) as f64 / tune.refine.max(1) as f64;
            neighbour(&mut rng, &best, tune.spread * (0.05f64.ln() * t).exp())
        };
        if candidate.validate().is_err() {
            continue;
        }
        let s = score(lqr, env, eval, criterion, &candidate);
        let improved = s.beats(&best_score);
        progress(i + 1, &candidate, &s, improved);
        if improved {
            best = candidate;
            best_score = s;
        }
    }
    TuneResult {
        best,
        score: best_score,
        evaluated: total + 1,
    }
}
