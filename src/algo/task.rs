//! The tasks the learning algorithms train on: which environment, and the settings of the
//! task an algorithm needs besides its own section. Algo layer: imports eval, control, env and
//! ground, never the aggregate configuration.

use crate::control::LqrConfig;
use crate::env::{Acrobot, AcrobotConfig, Env, Transition};
use crate::eval::Criterion;
use crate::rng::Rng;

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

/// What a run trains on, besides its algorithm's own section: the environment, and for the
/// acrobot its parameters, the success criterion and the LQR design (SSAC's balance
/// controller).
#[derive(Clone, Debug, PartialEq)]
pub struct Task {
    pub kind: EnvKind,
    pub acrobot: AcrobotConfig,
    pub criterion: Criterion,
    pub lqr: LqrConfig,
}

/// The acrobot with the success criterion, so training logs which episodes balanced.
#[derive(Clone, Debug)]
pub struct AcrobotTask {
    pub env: Acrobot,
    pub criterion: Criterion,
}

impl AcrobotTask {
    pub fn new(task: &Task) -> Self {
        Self {
            env: Acrobot::new(task.acrobot.clone()),
            criterion: task.criterion.clone(),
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
