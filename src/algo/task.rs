//! The tasks the learning algorithms train on: which environment, and the settings of the
//! task an algorithm needs besides its own section. Algo layer: imports eval, control, env and
//! ground, never the aggregate configuration.

use std::sync::Arc;

use crate::control::LqrConfig;
use crate::env::{Acrobot, AcrobotConfig, Env, System, Transition};
use crate::eval::Criterion;
use crate::rng::Rng;

/// Which environment a run trains on.
/// The learning algorithms `ssac train` runs (the names of `run.json`'s `algo`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Algo {
    /// Switched Soft Actor-Critic (docs/algorithms.md#ssac), `[ssac]`.
    Ssac,
    /// Table I's SAC (Stable-Baselines 2 SAC with the authors' zoo settings), `[sac]`.
    Sac,
    /// The SAC inside SSAC without gate and LQR (docs/algorithms.md#sac), `[sac_paper]`.
    SacPaper,
    /// Table I's TD3 (Stable-Baselines 2 TD3 with the authors' zoo settings), `[td3]`.
    Td3,
    /// Table I's PPO (SB2 PPO2 with the authors' zoo settings), `[ppo]`.
    Ppo,
    /// Table I's A2C (SB2 A2C with the authors' zoo settings), `[a2c]`.
    A2c,
    /// Table I's TRPO (SB2 trpo_mpi with the authors' zoo settings), `[trpo]`.
    Trpo,
}

impl Algo {
    pub fn name(self) -> &'static str {
        match self {
            Algo::Ssac => "ssac",
            Algo::Sac => "sac",
            Algo::SacPaper => "sac-paper",
            Algo::Td3 => "td3",
            Algo::Ppo => "ppo",
            Algo::A2c => "a2c",
            Algo::Trpo => "trpo",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        <Algo as clap::ValueEnum>::value_variants()
            .iter()
            .copied()
            .find(|a| a.name() == name)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EnvKind {
    /// The paper's acrobot (docs/model.md).
    Acrobot,
    /// Gymnasium's Pendulum-v1 (docs/model.md#pendulum), for validating the algorithms.
    Pendulum,
    /// A chain system (docs/systems.md): a built-in name or a TOML file, carried by
    /// [`Task::system`]; run.json names the system.
    #[value(skip)]
    Chain,
}

impl EnvKind {
    pub fn name(self) -> &'static str {
        match self {
            EnvKind::Acrobot => "acrobot",
            EnvKind::Pendulum => "pendulum",
            EnvKind::Chain => "chain",
        }
    }

    /// Observation size (a chain system's is its state size: [`Task::obs_dim`]).
    pub fn obs_dim(self) -> usize {
        match self {
            EnvKind::Acrobot => 4,
            EnvKind::Pendulum => 3,
            EnvKind::Chain => 0,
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
    /// The chain system of [`EnvKind::Chain`] (its own timing, limits, reward, T(s) and LQR
    /// weights); `None` for the acrobot and the pendulum.
    pub system: Option<Arc<System>>,
}

impl Task {
    /// The task on a chain system.
    pub fn chain(sys: Arc<System>) -> Task {
        Task {
            kind: EnvKind::Chain,
            acrobot: AcrobotConfig::default(),
            criterion: Criterion::default(),
            lqr: LqrConfig::default(),
            system: Some(sys),
        }
    }

    /// Observation size.
    pub fn obs_dim(&self) -> usize {
        match &self.system {
            Some(sys) => sys.state_dim(),
            None => self.kind.obs_dim(),
        }
    }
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

/// The chain system a run directory trained on, from its run.json's `env`: `None` for the
/// acrobot and the pendulum, else the run's `system.toml`, which must name that system.
pub fn run_system(dir: &std::path::Path, env: &str) -> anyhow::Result<Option<System>> {
    if EnvKind::from_name(env).is_some() {
        return Ok(None);
    }
    let path = dir.join("system.toml");
    let sys = System::from_toml_file(&path).map_err(|e| {
        anyhow::anyhow!(
            "run.json's env `{env}` is a chain system, whose description {} should hold: {e}",
            path.display()
        )
    })?;
    if sys.name() != env {
        anyhow::bail!(
            "{} describes `{}` but run.json's env is `{env}`",
            path.display(),
            sys.name()
        );
    }
    Ok(Some(sys))
}
