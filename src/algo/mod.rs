//! The learning algorithms, one module each, over shared machinery:
//! Algo layer, shared machinery: imports `eval`, `control`, `env`, `report`, `nn` and ground; no
//! algorithm.
//!
//! - [`buffer`]: the replay buffer; [`run`]: run directory, metrics, progress, checkpoints;
//! - [`sac`]: SAC's learner (V network or twin targets, fixed or tuned α, per-step or batched
//!   updates); [`td3`]: TD3's learner; [`offpolicy`]: the off-policy training loop SAC and
//!   TD3 run in;
//! - [`task`]: the environments the CLI trains on.
//! - [`onpolicy`]: the on-policy machinery (vectorised environments, VecNormalize, the
//!   Gaussian actor-critic, rollouts, GAE, the loop) that [`ppo`], [`a2c`] and [`trpo`] share.

pub mod a2c;
pub mod offpolicy;
pub mod onpolicy;
pub mod ppo;
pub mod run;
pub mod sac;
pub mod ssac;
pub mod task;
pub mod td3;
pub mod trpo;

use crate::control::Policy;
use crate::env::chain::MAX_STATE;
use crate::env::{Command, Input, write_obs};
use crate::eval::chain::ChainPolicy;
use crate::nn::TensorStore;

/// Anything that maps a batch of observations to actions in `[-1, 1]` (a trained actor in
/// evaluation mode: deterministic, no exploration noise).
pub trait Actor: Send {
    /// `obs` is `n x obs_dim`, `out` is `n x act_dim`.
    fn actions(&mut self, obs: &[f32], out: &mut [f32]);
    /// Writes the networks (and any observation normalisation) a user needs to run the actor
    /// elsewhere, under `prefix`, with metadata describing the output.
    fn save_model(&self, store: &mut TensorStore, prefix: &str);
}

impl Actor for Box<dyn Actor> {
    fn actions(&mut self, obs: &[f32], out: &mut [f32]) {
        (**self).actions(obs, out);
    }
    fn save_model(&self, store: &mut TensorStore, prefix: &str) {
        (**self).save_model(store, prefix);
    }
}

/// A trained acrobot actor as an evaluation [`Policy`]: torque `limit * a`, held for the agent
/// step (docs/algorithms.md#sac: `a = 25 tanh(mu)` for the deterministic SAC policy).
pub struct ActorPolicy<A: Actor> {
    pub actor: A,
    pub limit: f64,
    pub name: String,
    obs: Vec<f32>,
    act: Vec<f32>,
}

impl<A: Actor> ActorPolicy<A> {
    pub fn new(actor: A, limit: f64, name: &str) -> Self {
        Self {
            actor,
            limit,
            name: name.to_string(),
            obs: Vec::new(),
            act: Vec::new(),
        }
    }
}

impl<A: Actor> Policy for ActorPolicy<A> {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn reset(&mut self, n: usize) {
        self.obs.resize(4 * n, 0.0);
        self.act.resize(n, 0.0);
    }
    fn act(&mut self, obs: &[[f64; 4]], commands: &mut [Command]) {
        let n = obs.len();
        self.obs.resize(4 * n, 0.0);
        self.act.resize(n, 0.0);
        for (k, o) in obs.iter().enumerate() {
            write_obs(o, &mut self.obs[4 * k..4 * k + 4]);
        }
        self.actor.actions(&self.obs, &mut self.act);
        for (c, &a) in commands.iter_mut().zip(&self.act) {
            *c = Command::Hold(self.limit * a as f64);
        }
    }
}

/// A trained actor on a chain system as an evaluation [`ChainPolicy`]: input `limit * a`,
/// held for the agent step.
pub struct ChainActorPolicy<A: Actor> {
    pub actor: A,
    pub limit: f64,
    pub name: String,
    dim: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
}

impl<A: Actor> ChainActorPolicy<A> {
    /// `dim`: the system's observation size.
    pub fn new(actor: A, limit: f64, dim: usize, name: &str) -> Self {
        Self {
            actor,
            limit,
            name: name.to_string(),
            dim,
            obs: Vec::new(),
            act: Vec::new(),
        }
    }
}

impl<A: Actor> ChainPolicy for ChainActorPolicy<A> {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn reset(&mut self, _n: usize) {}
    fn act(&mut self, obs: &[[f64; MAX_STATE]], inputs: &mut [Input]) {
        let (n, d) = (obs.len(), self.dim);
        self.obs.resize(d * n, 0.0);
        self.act.resize(n, 0.0);
        for (k, o) in obs.iter().enumerate() {
            write_obs(&o[..d], &mut self.obs[d * k..d * k + d]);
        }
        self.actor.actions(&self.obs, &mut self.act);
        for (u, &a) in inputs.iter_mut().zip(&self.act) {
            *u = Input::Hold(self.limit * a as f64);
        }
    }
}
