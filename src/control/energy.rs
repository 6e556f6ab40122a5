//! The model-based reference controller: Spong's energy-pumping swing-up with partial feedback
//! linearisation of the elbow (M. W. Spong, "The swing up control problem for the acrobot",
//! IEEE Control Systems 15(1), 1995; the energy term as in X. Xin and M. Kaneda, "Analysis of
//! the energy-based swing-up control of the Acrobot", 2007), handing over to the LQR balance
//! controller of SPEC §2 near the top.
//! Control layer: imports `env` and ground.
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
use serde::{Deserialize, Serialize};

use super::{Lqr, Policy};
use crate::env::acrobot::{AcrobotConfig, Coeffs, Integrator, observe, substep, wrap};
use crate::env::{Command, LinearFeedback};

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
