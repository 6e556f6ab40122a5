//! The one abstraction every evaluation runs: a [`Policy`] decides, once per agent step, the
//! [`Command`] for each of a batch of acrobots from their observations.
//! Control layer: imports `env` and ground.
//!
//! Controllers (LQR, energy swing-up), fixed torque sequences and trained agents (SAC, SSAC,
//! the baselines) all implement it, so the balance map, the final-reward evaluation and the
//! trajectory treat them alike.

use crate::env::{Command, LinearFeedback};

pub trait Policy {
    /// A short name for reports, e.g. "lqr", "energy", "ssac".
    fn name(&self) -> String;
    /// Starts `n` fresh episodes (clears per-episode state such as a hysteresis).
    fn reset(&mut self, n: usize);
    /// The command of the next agent step for each environment, from its observation
    /// (`obs.len() == commands.len() == n`).
    fn act(&mut self, obs: &[[f64; 4]], commands: &mut [Command]);
}

/// The balance controller alone, in charge from the first step (the "LQR only" row).
#[derive(Clone, Debug)]
pub struct FeedbackOnly(pub LinearFeedback);

impl Policy for FeedbackOnly {
    fn name(&self) -> String {
        "lqr".into()
    }
    fn reset(&mut self, _n: usize) {}
    fn act(&mut self, _obs: &[[f64; 4]], commands: &mut [Command]) {
        commands.fill(Command::Feedback(self.0));
    }
}

/// Zero torque: the unactuated acrobot.
#[derive(Clone, Debug, Default)]
pub struct ZeroTorque;

impl Policy for ZeroTorque {
    fn name(&self) -> String {
        "zero".into()
    }
    fn reset(&mut self, _n: usize) {}
    fn act(&mut self, _obs: &[[f64; 4]], commands: &mut [Command]) {
        commands.fill(Command::Hold(0.0));
    }
}

/// A fixed open-loop torque sequence, one torque per agent step (zero after its end).
#[derive(Clone, Debug)]
pub struct TorqueSequence {
    torques: Vec<f64>,
    step: usize,
}

impl TorqueSequence {
    pub fn new(torques: Vec<f64>) -> Self {
        Self { torques, step: 0 }
    }
}

impl Policy for TorqueSequence {
    fn name(&self) -> String {
        "torques".into()
    }
    fn reset(&mut self, _n: usize) {
        self.step = 0;
    }
    fn act(&mut self, _obs: &[[f64; 4]], commands: &mut [Command]) {
        let tau = self.torques.get(self.step).copied().unwrap_or(0.0);
        commands.fill(Command::Hold(tau));
        self.step += 1;
    }
}
