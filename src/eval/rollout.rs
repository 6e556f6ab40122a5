//! Rollouts of a [`Policy`] on the batched acrobot, recorded per agent step (and per substep
//! for trajectory plots).
//! Eval layer: imports `control`, `env`, `report` and ground.

use crate::env::Command;
use crate::env::{AcrobotBatch, AcrobotConfig, StepResult};

use crate::control::Policy;

/// One episode, recorded per agent step; entry `k` is about step `k + 1`.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    pub init_state: [f64; 4],
    /// Observation after each step (wrapped angles).
    pub observations: Vec<[f64; 4]>,
    /// Internal (unwrapped) state after each step.
    pub states: Vec<[f64; 4]>,
    pub rewards: Vec<f64>,
    /// The torque of each step (held torque, or the mean under the balance controller).
    pub torques: Vec<f64>,
    /// The balance controller was in charge during the step.
    pub balance_on: Vec<bool>,
}

impl Episode {
    fn with_capacity(init_state: [f64; 4], steps: usize) -> Self {
        Self {
            init_state,
            observations: Vec::with_capacity(steps),
            states: Vec::with_capacity(steps),
            rewards: Vec::with_capacity(steps),
            torques: Vec::with_capacity(steps),
            balance_on: Vec::with_capacity(steps),
        }
    }

    /// Undiscounted return.
    pub fn episode_return(&self) -> f64 {
        self.rewards.iter().sum()
    }
}

/// Per-substep record of one episode, for trajectory figures and CSV.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SubstepTrace {
    pub time: Vec<f64>,
    pub states: Vec<[f64; 4]>,
    pub torques: Vec<f64>,
}

/// Runs one episode of `steps` agent steps from each initial state, all in one batch.
pub fn run_episodes(
    policy: &mut dyn Policy,
    env: &AcrobotConfig,
    inits: &[[f64; 4]],
    steps: usize,
) -> Vec<Episode> {
    run(policy, env, inits, steps, None)
}

/// Runs one episode from `init` and records every substep too.
pub fn run_traced(
    policy: &mut dyn Policy,
    env: &AcrobotConfig,
    init: [f64; 4],
    steps: usize,
) -> (Episode, SubstepTrace) {
    let mut trace = SubstepTrace::default();
    let mut episodes = run(policy, env, &[init], steps, Some(&mut trace));
    let episode = episodes
        .pop()
        .unwrap_or_else(|| Episode::with_capacity(init, 0));
    (episode, trace)
}

fn run(
    policy: &mut dyn Policy,
    env: &AcrobotConfig,
    inits: &[[f64; 4]],
    steps: usize,
    mut trace: Option<&mut SubstepTrace>,
) -> Vec<Episode> {
    let n = inits.len();
    let mut batch = AcrobotBatch::new(env.clone(), n);
    batch.reset_to(inits);
    policy.reset(n);
    let mut episodes: Vec<Episode> = inits
        .iter()
        .map(|&s| Episode::with_capacity(s, steps))
        .collect();
    let mut obs = vec![[0.0; 4]; n];
    batch.observations(&mut obs);
    let mut commands = vec![Command::Hold(0.0); n];
    let mut results = vec![
        StepResult {
            obs: [0.0; 4],
            reward: 0.0,
            torque: 0.0,
            truncated: false,
        };
        n
    ];
    let dt = env.dt;
    let mut substep = 0usize;
    for _ in 0..steps {
        policy.act(&obs, &mut commands);
        match trace.as_deref_mut() {
            Some(t) => batch.step_recorded(&commands, &mut results, |_, s, tau| {
                substep += 1;
                t.time.push(substep as f64 * dt);
                t.states.push(*s);
                t.torques.push(tau);
            }),
            None => batch.step(&commands, &mut results),
        }
        for (j, (e, r)) in episodes.iter_mut().zip(&results).enumerate() {
            e.observations.push(r.obs);
            e.states.push(batch.state(j));
            e.rewards.push(r.reward);
            e.torques.push(r.torque);
            e.balance_on.push(commands[j].is_feedback());
            obs[j] = r.obs;
        }
    }
    episodes
}
