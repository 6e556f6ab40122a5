//! The model-based reference controller: Spong's energy-pumping swing-up with partial feedback
//! linearisation of the elbow (M. W. Spong, "The swing up control problem for the acrobot",
//! IEEE Control Systems 15(1), 1995; the energy term as in X. Xin and M. Kaneda, "Analysis of
//! the energy-based swing-up control of the Acrobot", 2007), handing over to the LQR balance
//! controller of SPEC §2 near the top.
//!
//! The controller reads top to bottom:
//!
//! 1. [`EnergySwingUp::elbow_acceleration`], the outer loop: the elbow acceleration `v` to ask
//!    for, a PD law about Spong's elbow reference `q2d = -alpha atan(th1dot)` plus the
//!    energy-pumping term `ke (E - E_top) th1dot`.
//! 2. [`EnergySwingUp::pfl_torque`], the inner loop: Spong's collocated partial feedback
//!    linearisation, the torque that makes `th2dd = v` under the model.
//! 3. [`EnergySwingUp::swingup_torque`]: under SPEC §1 timing the torque is decided once per
//!    agent step (0.2 s) and held for its 20 substeps ([`Command::Hold`]), so the law is
//!    evaluated at the model's prediction of the state `lookahead` seconds into the step; a
//!    `kick` starts the swing from rest at the bottom.
//! 4. [`EnergySwingUp::lqr_captures`], the hand-over: the LQR's cost-to-go `(s - g)' P (s - g)`
//!    is below `handover` and the model predicts that the LQR, in charge from now on, brings
//!    it below `capture_cost` within `capture_horizon` (its basin under the torque limit).
//!    Then the LQR runs every substep ([`Command::Feedback`]) until the cost-to-go exceeds
//!    `release` (the hysteresis, one state per environment of the batch).
//!
//! [`tune`] is the seeded random search that produced [`EnergyConfig::default`].

use std::f64::consts::PI;

use nalgebra::{Matrix4, Vector4};
use rand::Rng as _;
use serde::{Deserialize, Serialize};

use super::{Command, LinearFeedback, Lqr};
use crate::env::acrobot::{AcrobotConfig, Coeffs, Integrator, observe, substep, wrap};
use crate::eval::{self, Criterion, EvalConfig, Policy};
use crate::rng;

/// Gains of the swing-up and the hand-over thresholds. Defaults are the best values [`tune`]
/// found on the default environment, LQR and criterion (SPEC §1-§3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnergyConfig {
    /// Proportional gain of the elbow's outer loop
    /// `v = kp (q2d - th2) - kd th2dot + ke (E - E_top) th1dot` [1/s^2] (Spong 1995).
    pub kp: f64,
    /// Derivative gain of the elbow's outer loop [1/s].
    pub kd: f64,
    /// Amplitude of Spong's elbow reference `q2d = -alpha atan(th1dot)` (rad). The sign is the
    /// one that pumps in this model's conventions (the search tried both): the elbow bends
    /// against the shoulder's swing, and the reaction `th1dd = -(m12 v + ...) / m11` pushes
    /// link 1 along its motion.
    pub alpha: f64,
    /// Gain of the energy-pumping term `ke (E - E_top) th1dot` of `v` [1/(J s)]: pumps
    /// (as `alpha` does) while the total energy E is short of the upright's E_top, brakes
    /// when above it, and vanishes at E_top (Xin & Kaneda).
    pub ke: f64,
    /// How far into the held agent step the law is evaluated (s): 0 evaluates it at the
    /// observation; larger values at the model's prediction of the state that far into the
    /// step, compensating for the torque being held for 0.2 s (SPEC §1 "Timing").
    pub lookahead: f64,
    /// The torque held to start the swing from rest at the bottom (N m): the hanging
    /// equilibrium is an equilibrium of the pumping law too (there is no motion to amplify).
    pub kick: f64,
    /// The kick is held while the total energy is within this of the hanging equilibrium's
    /// (J) (0.05 J is a swing of the straight acrobot of about 0.07 rad).
    pub kick_energy: f64,
    /// The LQR may take over only below this cost-to-go `(s - g)' P (s - g)` (P from SPEC §2,
    /// angles wrapped about the goal); with `capture_horizon = 0` this ellipsoid is the whole
    /// hand-over test.
    pub handover: f64,
    /// The LQR hands back to the swing-up when its cost-to-go exceeds this (>= `handover`;
    /// the gap is the hysteresis).
    pub release: f64,
    /// With a horizon > 0 (s), a state below `handover` is handed over only if the model
    /// predicts that the LQR, in charge from now on (every substep, clipped, SPEC §1), brings
    /// the cost-to-go below `capture_cost` within this horizon without exceeding `release`.
    /// 0: the ellipsoid test `cost-to-go < handover` alone.
    pub capture_horizon: f64,
    /// The cost-to-go at which the predicted LQR rollout counts as caught (see
    /// `capture_horizon`); a state already below it is handed over at once.
    pub capture_cost: f64,
}

impl Default for EnergyConfig {
    fn default() -> Self {
        // The best of `tune(.., &TuneConfig::default(), ..)` on the SPEC defaults, rounded to
        // four digits and re-measured: 100% of the balance map, 100% of the evaluation states.
        Self {
            kp: 2.879,
            kd: 3.387,
            alpha: 0.9291,
            ke: 0.7689,
            lookahead: 0.03,
            kick: 5.0,
            kick_energy: 0.05,
            handover: 1.0e6,
            release: 9.82e6,
            capture_horizon: 2.45,
            capture_cost: 1285.0,
        }
    }
}

impl EnergyConfig {
    /// Checks every field; the error names the key (`energy.<field>`), its value and what
    /// was expected.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("kp", self.kp),
            ("kd", self.kd),
            ("alpha", self.alpha),
            ("ke", self.ke),
            ("kick_energy", self.kick_energy),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("energy.{name} = {v}, expected a finite value >= 0"));
            }
        }
        if !self.kick.is_finite() {
            return Err(format!(
                "energy.kick = {}, expected a finite value",
                self.kick
            ));
        }
        // Upper bounds keep the per-step model predictions affordable.
        for (name, v, max) in [
            ("lookahead", self.lookahead, 1.0),
            ("capture_horizon", self.capture_horizon, 60.0),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(format!(
                    "energy.{name} = {v}, expected a value in [0, {max}] s"
                ));
            }
        }
        for (name, v) in [
            ("handover", self.handover),
            ("capture_cost", self.capture_cost),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("energy.{name} = {v}, expected a finite value > 0"));
            }
        }
        if !(self.release.is_finite() && self.release >= self.handover) {
            return Err(format!(
                "energy.release = {}, expected a finite value >= energy.handover = {}",
                self.release, self.handover
            ));
        }
        Ok(())
    }
}

/// Spong's swing-up with the LQR hand-over, for a batch of acrobots (one hysteresis state per
/// environment).
#[derive(Clone, Debug)]
pub struct EnergySwingUp {
    cfg: EnergyConfig,
    coeffs: Coeffs,
    integrator: Integrator,
    /// Substeps of the model prediction (`lookahead / dt`, rounded).
    lookahead_substeps: usize,
    /// Substeps of the capture prediction (`capture_horizon / dt`, rounded).
    capture_substeps: usize,
    balance_controller: LinearFeedback,
    p: Matrix4<f64>,
    goal: [f64; 4],
    /// Total energy at the goal (the upright: `g1 + g2`).
    e_top: f64,
    /// Total energy hanging at rest (`-(g1 + g2)`).
    e_bottom: f64,
    /// `balancing[j]`: the LQR is in charge of environment `j`.
    balancing: Vec<bool>,
}

impl EnergySwingUp {
    /// The controller for the model `env`, handing over to `lqr` (designed for the same
    /// model). Does not validate `cfg` (see [`EnergyConfig::validate`]); no value panics.
    pub fn new(lqr: &Lqr, env: &AcrobotConfig, cfg: &EnergyConfig) -> Self {
        let coeffs = env.coeffs();
        // Saturating casts: NaN and negative durations give 0 substeps (validation rejects them).
        let substeps = |t: f64| {
            if env.dt > 0.0 {
                (t / env.dt).round().min(1e6) as usize
            } else {
                0
            }
        };

        let mut controller = Self {
            cfg: cfg.clone(),
            coeffs,
            integrator: env.integrator,
            lookahead_substeps: substeps(cfg.lookahead),
            capture_substeps: substeps(cfg.capture_horizon),
            balance_controller: lqr.feedback(),
            p: lqr.p,
            goal: lqr.goal,
            e_top: 0.0,
            e_bottom: -(coeffs.g1.abs() + coeffs.g2.abs()),
            balancing: Vec::new(),
        };
        controller.e_top = controller.energy(&lqr.goal);
        controller
    }

    pub fn config(&self) -> &EnergyConfig {
        &self.cfg
    }

    /// Total mechanical energy `E = 1/2 qd' M(q) qd + g1 sin th1 + g2 sin(th1 + th2)`
    /// (th1 from the horizontal, so the potential is the heights of the two centres of mass).
    pub fn energy(&self, s: &[f64; 4]) -> f64 {
        let c = &self.coeffs;
        let [th1, th2, th1d, th2d] = *s;
        let c2 = th2.cos();
        let m11 = c.m11_0 + 2.0 * c.b * c2;
        let m12 = c.m22 + c.b * c2;
        let kinetic = 0.5 * (m11 * th1d * th1d + 2.0 * m12 * th1d * th2d + c.m22 * th2d * th2d);
        kinetic + c.g1 * th1.sin() + c.g2 * (th1 + th2).sin()
    }

    /// The energy of the goal (the target of the pumping).
    pub fn target_energy(&self) -> f64 {
        self.e_top
    }

    /// The outer loop: `v = kp (q2d - th2) - kd th2dot + ke (E - E_top) th1dot` with Spong's
    /// elbow reference `q2d = -alpha atan(th1dot)` (signs: see [`EnergyConfig::alpha`]).
    pub fn elbow_acceleration(&self, s: &[f64; 4]) -> f64 {
        let cfg = &self.cfg;
        let th2 = wrap(s[1], -PI, PI);
        let (th1d, th2d) = (s[2], s[3]);
        let q2d = -cfg.alpha * th1d.atan();
        cfg.kp * (q2d - th2) - cfg.kd * th2d + cfg.ke * (self.energy(s) - self.e_top) * th1d
    }

    /// The inner loop: Spong's collocated partial feedback linearisation. From the first row
    /// of `M qdd + H + PHI = [0, tau]`, `th1dd = -(m12 v + h1 + phi1) / m11`; the second row
    /// then gives `tau = (m22 - m12^2 / m11) v + h2 + phi2 - m12 (h1 + phi1) / m11`
    /// (unclipped), which makes `th2dd = v` exactly under the model.
    pub fn pfl_torque(&self, s: &[f64; 4], v: f64) -> f64 {
        let c = &self.coeffs;
        let [th1, th2, th1d, th2d] = *s;
        let (s2, c2) = th2.sin_cos();
        let m11 = c.m11_0 + 2.0 * c.b * c2;
        let m12 = c.m22 + c.b * c2;
        let h1 = -c.b * s2 * (th2d * th2d + 2.0 * th2d * th1d);
        let h2 = c.b * s2 * th1d * th1d;
        let phi2 = c.g2 * (th1 + th2).cos();
        let phi1 = c.g1 * th1.cos() + phi2;
        (c.m22 - m12 * m12 / m11) * v + h2 + phi2 - m12 * (h1 + phi1) / m11
    }

    /// The swing-up torque to hold for the next agent step (clipped to the torque limit).
    /// SPEC §1: it is held for 0.2 s, over which the state moves far, so the law is evaluated
    /// at the model's prediction of the state `lookahead` into the step (made with the torque
    /// the law gives at the observation). At rest at the bottom, the `kick`.
    pub fn swingup_torque(&self, obs: &[f64; 4]) -> f64 {
        let limit = self.coeffs.max_torque;
        if self.energy(obs) - self.e_bottom < self.cfg.kick_energy {
            return self.cfg.kick.clamp(-limit, limit);
        }
        let law = |s: &[f64; 4]| {
            self.pfl_torque(s, self.elbow_acceleration(s))
                .clamp(-limit, limit)
        };
        let tau = law(obs);
        if self.lookahead_substeps == 0 {
            return tau;
        }
        let mut s = *obs;
        for _ in 0..self.lookahead_substeps {
            substep(&self.coeffs, self.integrator, &mut s, tau);
        }
        let predicted = law(&s);
        if predicted.is_finite() {
            predicted
        } else {
            tau
        }
    }

    /// The LQR's cost-to-go `(s - g)' P (s - g)`, the angle errors wrapped to [-pi, pi).
    pub fn cost_to_go(&self, obs: &[f64; 4]) -> f64 {
        let e = Vector4::new(
            wrap(obs[0] - self.goal[0], -PI, PI),
            wrap(obs[1] - self.goal[1], -PI, PI),
            obs[2] - self.goal[2],
            obs[3] - self.goal[3],
        );
        (e.transpose() * self.p * e)[(0, 0)]
    }

    /// The hand-over test on an observation: the cost-to-go is below `handover`, and, with a
    /// capture horizon, the model predicts that the LQR from here gets it below
    /// `capture_cost` within the horizon (the model is the controller's own, so this is the
    /// LQR's basin under the torque limit, up to the horizon).
    pub fn lqr_captures(&self, obs: &[f64; 4]) -> bool {
        let v = self.cost_to_go(obs);
        if v.is_nan() || v >= self.cfg.handover {
            return false;
        }
        if self.capture_substeps == 0 || v < self.cfg.capture_cost {
            return true;
        }
        // The environment's feedback loop, on the model: the law on the wrapped observation at
        // every substep, clipped (SPEC §1 "Timing").
        let limit = self.coeffs.max_torque;
        let mut s = *obs;
        for _ in 0..self.capture_substeps {
            let tau = self
                .balance_controller
                .torque(&observe(&s))
                .clamp(-limit, limit);
            substep(&self.coeffs, self.integrator, &mut s, tau);
            let v = self.cost_to_go(&observe(&s));
            if v < self.cfg.capture_cost {
                return true;
            }
            if v.is_nan() || v > self.cfg.release {
                return false;
            }
        }
        false
    }
}

impl Policy for EnergySwingUp {
    fn name(&self) -> String {
        "energy".into()
    }

    fn reset(&mut self, n: usize) {
        // Every episode starts with the swing-up in charge.
        self.balancing.clear();
        self.balancing.resize(n, false);
    }

    fn act(&mut self, obs: &[[f64; 4]], commands: &mut [Command]) {
        if self.balancing.len() != obs.len() {
            self.reset(obs.len());
        }
        for (j, (o, cmd)) in obs.iter().zip(commands).enumerate() {
            // Hysteresis: take over when the LQR captures, hand back above `release`.
            let balancing = if self.balancing[j] {
                self.cost_to_go(o) <= self.cfg.release
            } else {
                self.lqr_captures(o)
            };
            self.balancing[j] = balancing;
            *cmd = if balancing {
                Command::Feedback(self.balance_controller)
            } else {
                Command::Hold(self.swingup_torque(o))
            };
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Tuning
// ---------------------------------------------------------------------------------------------

/// What one candidate scored: the balance map and the final-reward evaluation (SPEC §6).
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
    /// are zero-velocity starts: the map's grid and draws of the reset distribution, SPEC §1
    /// and §6, so each counts as one more sample of the same success rate).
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

const KP: Range = Range {
    lo: 1.0,
    hi: 200.0,
    zero_below: 0.0,
};
const KD: Range = Range {
    lo: 0.1,
    hi: 40.0,
    zero_below: 0.0,
};
const ALPHA: Range = Range {
    lo: 0.01,
    hi: 3.0,
    zero_below: 0.03,
};
const KE: Range = Range {
    lo: 0.001,
    hi: 5.0,
    zero_below: 0.003,
};
const LOOKAHEAD: Range = Range {
    lo: 0.005,
    hi: 0.2,
    zero_below: 0.01,
};
const HANDOVER: Range = Range {
    lo: 100.0,
    hi: 1e6,
    zero_below: 0.0,
};
const CAPTURE_HORIZON: Range = Range {
    lo: 0.05,
    hi: 3.0,
    zero_below: 0.1,
};
const CAPTURE_COST: Range = Range {
    lo: 10.0,
    hi: 1e5,
    zero_below: 0.0,
};
/// `release / handover`.
const RELEASE_RATIO: Range = Range {
    lo: 1.0,
    hi: 1000.0,
    zero_below: 0.0,
};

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
