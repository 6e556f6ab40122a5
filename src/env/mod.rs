//! Environments: the acrobot of the paper (scalar and batched) and Gymnasium's Pendulum-v1
//! for validating the learning algorithms, behind one [`Env`] interface.
//! Env layer: imports only ground (`rng`, `io`, `check`) and the rest of `env`.

pub mod acrobot;
pub mod chain;
pub mod chain_env;
pub mod command;
pub mod lane;
pub mod pendulum;
pub mod pose;
pub mod system;

pub use acrobot::{Acrobot, AcrobotBatch, AcrobotConfig, GOAL, Integrator, StepResult};
pub use chain_env::{ChainBatch, ChainEnv, ChainStep, Gain, Input};
pub use command::{Command, LinearFeedback};
pub use pendulum::{Pendulum, PendulumConfig};
pub use system::{HoldFilter, System};

use crate::rng::Rng;

/// What a learning algorithm sees of one environment step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    pub reward: f64,
    /// A true terminal state (the value of the next state is zero).
    pub terminated: bool,
    /// The episode hit its time limit: not terminal, the next value is bootstrapped
    /// (docs/model.md#episodes).
    pub truncated: bool,
}

/// A continuous-control environment with a symmetric box action space.
///
/// Actions are physical (N m for the acrobot); algorithms that work in `[-1, 1]` multiply by
/// [`Env::action_limit`].
pub trait Env: Send {
    fn obs_dim(&self) -> usize;
    fn act_dim(&self) -> usize;
    /// Actions are clipped to `[-action_limit, action_limit]`.
    fn action_limit(&self) -> f64;
    /// Starts a fresh episode and writes its first observation.
    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]);
    /// One step with `action` held; writes the next observation.
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Transition;
    /// Whether a finished episode succeeded, from its post-step observations (`steps x
    /// obs_dim`); `None` where the task has no success criterion.
    fn judge_episode(&self, _observations: &[f32]) -> Option<bool> {
        None
    }
    /// The internal state (physical state and the step count of the episode) as numbers, so
    /// that a run checkpointed mid-episode (the on-policy loops, at rollout boundaries) resumes
    /// it exactly; `None` where the environment cannot do that.
    fn save_state(&self) -> Option<Vec<f64>> {
        None
    }
    /// Restores a state written by [`Env::save_state`]; false if it does not fit.
    fn load_state(&mut self, _state: &[f64]) -> bool {
        false
    }
}

impl Env for Acrobot {
    fn obs_dim(&self) -> usize {
        4
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn action_limit(&self) -> f64 {
        self.config().max_torque
    }
    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        let o = Acrobot::reset(self, rng);
        write_obs(&o, obs);
    }
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Transition {
        let r = Acrobot::step(self, Command::Hold(action[0] as f64));
        write_obs(&r.obs, obs);
        Transition {
            reward: r.reward,
            terminated: false,
            truncated: r.truncated,
        }
    }
    fn save_state(&self) -> Option<Vec<f64>> {
        let s = self.state();
        Some(vec![s[0], s[1], s[2], s[3], self.steps() as f64])
    }
    fn load_state(&mut self, state: &[f64]) -> bool {
        match state {
            &[a, b, c, d, steps] if steps >= 0.0 && steps.fract() == 0.0 => {
                self.restore([a, b, c, d], steps as usize);
                true
            }
            _ => false,
        }
    }
}

/// Copies an `f64` observation into a network's `f32` input.
pub fn write_obs(o: &[f64], out: &mut [f32]) {
    for (d, s) in out.iter_mut().zip(o) {
        *d = *s as f32;
    }
}
