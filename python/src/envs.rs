//! The systems as environments for Python: [`SYSTEMS`] lists them (the Gymnasium ids
//! python/ssac/envs.py registers), [`PyEnv`] steps one through the library's [`Env`]
//! interface, [`AcrobotVec`] steps many acrobots in SIMD registers ([`AcrobotBatch`]).

use std::f64::consts::{PI, TAU};
use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::PyBytes;

use ssac::config::Config;
use ssac::env::Command;
use ssac::env::acrobot::observe;
use ssac::env::pose::Pose;
use ssac::env::{
    AcrobotBatch, AcrobotConfig, Env, Pendulum, PendulumConfig, StepResult, Transition, write_obs,
};
use ssac::report::animate::{Overlay, render_rgb};
use ssac::rng;

use crate::{SsacError, load_config};

const INF: f64 = f64::INFINITY;

/// What the bindings need of an environment beyond [`Env`]: its raw state, read and set (the
/// unwrapped state `ssac simulate --json` reports as `states`).
pub trait Plant: Env + Sync {
    fn state(&self) -> Vec<f64>;
    /// Starts an episode from `state`; writes the observation.
    fn reset_to(&mut self, state: &[f64], obs: &mut [f32]);
    /// Agent steps per episode (the episode is truncated after them).
    fn episode_steps(&self) -> usize;
    /// Seconds per agent step.
    fn agent_dt(&self) -> f64;
    /// Where the parts are, for drawing a frame.
    fn pose(&self) -> Pose;
}

/// The acrobot as `ssac simulate` steps it: one environment of [`AcrobotBatch`], so that its
/// states equal the CLI's bit for bit (the scalar [`ssac::env::Acrobot`] that `ssac train` steps agrees to
/// rounding: the SIMD `sin_cos` differs from libm's in the last bit, and over 50 chaotic steps
/// that grows to ~1e-9).
pub struct AcrobotLane {
    batch: AcrobotBatch,
    result: [StepResult; 1],
}

impl AcrobotLane {
    pub fn new(config: AcrobotConfig) -> Self {
        Self {
            batch: AcrobotBatch::new(config, 1),
            result: [EMPTY_RESULT],
        }
    }
}

const EMPTY_RESULT: StepResult = StepResult {
    obs: [0.0; 4],
    reward: 0.0,
    torque: 0.0,
    truncated: false,
};

impl Env for AcrobotLane {
    fn obs_dim(&self) -> usize {
        4
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn action_limit(&self) -> f64 {
        self.batch.config().max_torque
    }
    fn reset(&mut self, rng: &mut rng::Rng, obs: &mut [f32]) {
        let s = self.batch.config().sample_initial_state(rng);
        self.batch.reset_to(&[s]);
        write_obs(&observe(&s), obs);
    }
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Transition {
        self.batch
            .step(&[Command::Hold(action[0] as f64)], &mut self.result);
        let r = &self.result[0];
        write_obs(&r.obs, obs);
        Transition {
            reward: r.reward,
            terminated: false,
            truncated: r.truncated,
        }
    }
}

impl Plant for AcrobotLane {
    fn state(&self) -> Vec<f64> {
        self.batch.state(0).to_vec()
    }
    fn reset_to(&mut self, state: &[f64], obs: &mut [f32]) {
        let s = [state[0], state[1], state[2], state[3]];
        self.batch.reset_to(&[s]);
        write_obs(&observe(&s), obs);
    }
    fn episode_steps(&self) -> usize {
        self.batch.config().episode_steps
    }
    fn agent_dt(&self) -> f64 {
        self.batch.config().agent_dt()
    }
    fn pose(&self) -> Pose {
        self.batch.config().pose(&self.batch.state(0))
    }
}

impl Plant for Pendulum {
    fn state(&self) -> Vec<f64> {
        let (th, thdot) = Pendulum::state(self);
        vec![th, thdot]
    }
    fn reset_to(&mut self, state: &[f64], obs: &mut [f32]) {
        Pendulum::reset_to(self, state[0], state[1], obs);
    }
    fn episode_steps(&self) -> usize {
        PendulumConfig::default().episode_steps
    }
    fn agent_dt(&self) -> f64 {
        PendulumConfig::default().dt
    }
    fn pose(&self) -> Pose {
        PendulumConfig::default().pose(Pendulum::state(self).0)
    }
}

/// One system of the Python package.
pub struct System {
    /// The Gymnasium id, registered as `ssac/<id>`.
    pub id: &'static str,
    /// The CLI's `--env` name.
    pub name: &'static str,
    /// Length of the raw state.
    pub state_dim: usize,
    /// `(low, high)` of each observation component (infinite where unbounded).
    pub obs_bounds: &'static [(f64, f64)],
    /// The environment, built from the configuration as the CLI builds it.
    pub make: fn(&Config) -> Box<dyn Plant>,
    /// `gymnasium.make_vec` steps [`AcrobotVec`] instead of a loop over single environments.
    pub batched: bool,
}

/// Every system the package offers; adding one is one line.
#[rustfmt::skip]
pub const SYSTEMS: &[System] = &[
    System { id: "Acrobot-v0", name: "acrobot", state_dim: 4, obs_bounds: &[(0.0, TAU), (-PI, PI), (-INF, INF), (-INF, INF)], make: |c| Box::new(AcrobotLane::new(c.env.clone())), batched: true },
    System { id: "Pendulum-v0", name: "pendulum", state_dim: 2, obs_bounds: &[(-1.0, 1.0), (-1.0, 1.0), (-8.0, 8.0)], make: |_| Box::new(Pendulum::new(PendulumConfig::default())), batched: false },
];

fn system(name: &str) -> PyResult<&'static System> {
    SYSTEMS.iter().find(|s| s.name == name).ok_or_else(|| {
        let names: Vec<&str> = SYSTEMS.iter().map(|s| s.name).collect();
        SsacError::new_err(format!(
            "unknown system `{name}`, expected one of {names:?}"
        ))
    })
}

/// `(gymnasium id, CLI name, batched)` of every system.
#[pyfunction]
fn systems() -> Vec<(&'static str, &'static str, bool)> {
    SYSTEMS.iter().map(|s| (s.id, s.name, s.batched)).collect()
}

fn finite_state(state: &[f64], dim: usize) -> PyResult<()> {
    if state.len() != dim {
        return Err(SsacError::new_err(format!(
            "state {state:?}: expected {dim} numbers, got {}",
            state.len()
        )));
    }
    if let Some(i) = state.iter().position(|x| !x.is_finite()) {
        return Err(SsacError::new_err(format!(
            "state {state:?}: component {i} is not finite"
        )));
    }
    Ok(())
}

/// One environment of one system.
#[pyclass(module = "ssac._ssac", name = "Env")]
pub struct PyEnv {
    system: &'static System,
    env: Box<dyn Plant>,
    obs: Vec<f32>,
    /// Agent steps into the episode and the last torque applied, for the frame's text.
    steps: usize,
    torque: Option<f64>,
}

#[pymethods]
impl PyEnv {
    #[new]
    #[pyo3(signature = (name, config=None, preset=None, set=Vec::new()))]
    fn new(
        name: &str,
        config: Option<PathBuf>,
        preset: Option<String>,
        set: Vec<String>,
    ) -> PyResult<Self> {
        let system = system(name)?;
        let config = load_config(config, preset, &set)?;
        let env = (system.make)(&config);
        let obs = vec![0.0; env.obs_dim()];
        Ok(Self {
            system,
            env,
            obs,
            steps: 0,
            torque: None,
        })
    }

    #[getter]
    fn name(&self) -> &'static str {
        self.system.name
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }
    /// `(low, high)` of each observation component.
    #[getter]
    fn obs_bounds(&self) -> Vec<(f64, f64)> {
        self.system.obs_bounds.to_vec()
    }
    #[getter]
    fn act_dim(&self) -> usize {
        self.env.act_dim()
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.system.state_dim
    }
    /// Actions are clipped to `[-action_limit, action_limit]` (N m for the acrobot).
    #[getter]
    fn action_limit(&self) -> f64 {
        self.env.action_limit()
    }
    #[getter]
    fn episode_steps(&self) -> usize {
        self.env.episode_steps()
    }

    /// A fresh episode from the system's reset distribution, drawn with the seeded RNG.
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        let mut rng = rng::seeded(seed);
        self.env.reset(&mut rng, &mut self.obs);
        (self.steps, self.torque) = (0, None);
        self.obs.clone()
    }

    /// A fresh episode from the given raw state.
    fn reset_to(&mut self, state: Vec<f64>) -> PyResult<Vec<f32>> {
        finite_state(&state, self.system.state_dim)?;
        self.env.reset_to(&state, &mut self.obs);
        (self.steps, self.torque) = (0, None);
        Ok(self.obs.clone())
    }

    /// One agent step with `action` held: `(observation, reward, terminated, truncated)`.
    fn step(&mut self, action: Vec<f32>) -> PyResult<(Vec<f32>, f64, bool, bool)> {
        if action.len() != self.env.act_dim() {
            return Err(SsacError::new_err(format!(
                "action of {} numbers, expected {}",
                action.len(),
                self.env.act_dim()
            )));
        }
        let t = self.env.step(&action, &mut self.obs);
        let limit = self.env.action_limit();
        self.steps += 1;
        self.torque = Some((action[0] as f64).clamp(-limit, limit));
        Ok((self.obs.clone(), t.reward, t.terminated, t.truncated))
    }

    /// Seconds per agent step.
    #[getter]
    fn agent_dt(&self) -> f64 {
        self.env.agent_dt()
    }

    /// The current state drawn to scale, as `height` rows of `width` RGB pixels (the
    /// library's frame renderer, the one `ssac animate` draws with), with the time and the
    /// torque of the last step on it.
    fn render<'py>(
        &self,
        py: Python<'py>,
        width: u32,
        height: u32,
    ) -> PyResult<Bound<'py, PyBytes>> {
        let overlay = Overlay {
            time: Some(self.steps as f64 * self.env.agent_dt()),
            torque: self.torque,
            controller: None,
        };
        let rgb = render_rgb(&self.env.pose(), &overlay, width, height).map_err(crate::py_err)?;
        Ok(PyBytes::new(py, &rgb))
    }

    /// The raw (unwrapped) state.
    #[getter]
    fn state(&self) -> Vec<f64> {
        self.env.state()
    }
}

/// Many acrobots stepped together in SIMD registers ([`AcrobotBatch`]), each with its own
/// episode clock (autoreset is python/ssac/envs.py's).
#[pyclass(module = "ssac._ssac")]
pub struct AcrobotVec {
    config: AcrobotConfig,
    batch: AcrobotBatch,
    /// Agent steps into each environment's episode.
    steps: Vec<usize>,
    commands: Vec<Command>,
    results: Vec<StepResult>,
}

impl AcrobotVec {
    fn observations<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        let mut obs = vec![[0.0; 4]; self.batch.len()];
        self.batch.observations(&mut obs);
        obs_bytes(py, obs.iter())
    }
}

// Arrays cross as little-endian bytes (numpy.frombuffer on the Python side): abi3 before
// Python 3.11 has no buffer protocol, and the `numpy` crate would rebuild the library with
// other dependency features (a second full compile in CI).

/// Observations as `f32` bytes, row after row.
fn obs_bytes<'a, 'py>(
    py: Python<'py>,
    rows: impl Iterator<Item = &'a [f64; 4]>,
) -> Bound<'py, PyBytes> {
    let b: Vec<u8> = rows
        .flat_map(|r| r.iter().flat_map(|&x| (x as f32).to_le_bytes()))
        .collect();
    PyBytes::new(py, &b)
}

fn f64_bytes<'py>(py: Python<'py>, xs: impl Iterator<Item = f64>) -> Bound<'py, PyBytes> {
    let b: Vec<u8> = xs.flat_map(f64::to_le_bytes).collect();
    PyBytes::new(py, &b)
}

/// `f64`s from little-endian bytes.
pub fn f64s(bytes: &[u8], what: &str) -> PyResult<Vec<f64>> {
    if !bytes.len().is_multiple_of(8) {
        return Err(SsacError::new_err(format!(
            "{what}: {} bytes are not float64s",
            bytes.len()
        )));
    }
    Ok(bytes
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect())
}

#[pymethods]
impl AcrobotVec {
    #[new]
    #[pyo3(signature = (num_envs, config=None, preset=None, set=Vec::new()))]
    fn new(
        num_envs: usize,
        config: Option<PathBuf>,
        preset: Option<String>,
        set: Vec<String>,
    ) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(SsacError::new_err("num_envs = 0, expected at least 1"));
        }
        let config = load_config(config, preset, &set)?.env;
        let batch = AcrobotBatch::new(config.clone(), num_envs);
        let result = EMPTY_RESULT;
        Ok(Self {
            config,
            batch,
            steps: vec![0; num_envs],
            commands: vec![Command::Hold(0.0); num_envs],
            results: vec![result; num_envs],
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.batch.len()
    }
    #[getter]
    fn action_limit(&self) -> f64 {
        self.config.max_torque
    }
    #[getter]
    fn episode_steps(&self) -> usize {
        self.config.episode_steps
    }

    /// Fresh episodes (from the reset distribution, drawn with the seeded RNG) for the
    /// environments where `mask` is true (all without a mask); the others keep their state.
    /// Returns every environment's observation.
    #[pyo3(signature = (seed, mask=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: u64,
        mask: Option<Vec<bool>>,
    ) -> PyResult<Bound<'py, PyBytes>> {
        let n = self.batch.len();
        let mask = mask.unwrap_or_else(|| vec![true; n]);
        if mask.len() != n {
            return Err(SsacError::new_err(format!(
                "reset mask of {} entries, expected num_envs = {n}",
                mask.len()
            )));
        }
        let mut rng = rng::seeded(seed);
        let states: Vec<[f64; 4]> = (0..n)
            .map(|j| {
                if mask[j] {
                    self.steps[j] = 0;
                    self.config.sample_initial_state(&mut rng)
                } else {
                    self.batch.state(j)
                }
            })
            .collect();
        self.batch.reset_to(&states);
        Ok(self.observations(py))
    }

    /// Starts every environment's episode from the given raw states (`num_envs x 4` float64
    /// bytes).
    fn reset_to<'py>(&mut self, py: Python<'py>, states: &[u8]) -> PyResult<Bound<'py, PyBytes>> {
        let flat = f64s(states, "states")?;
        let n = self.batch.len();
        if flat.len() != 4 * n {
            return Err(SsacError::new_err(format!(
                "{} state numbers, expected num_envs x 4 = ({n}, 4)",
                flat.len()
            )));
        }
        let states: Vec<[f64; 4]> = flat
            .chunks_exact(4)
            .map(|r| [r[0], r[1], r[2], r[3]])
            .collect();
        for s in &states {
            finite_state(s, 4)?;
        }
        self.batch.reset_to(&states);
        self.steps.fill(0);
        Ok(self.observations(py))
    }

    /// One agent step of every environment, `actions[j]` (N m) held by environment `j`:
    /// `(observations, rewards, truncated)` (float32 and float64 bytes, a list).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &[u8],
    ) -> PyResult<(Bound<'py, PyBytes>, Bound<'py, PyBytes>, Vec<bool>)> {
        let n = self.batch.len();
        let actions = f64s(actions, "actions")?;
        if actions.len() != n {
            return Err(SsacError::new_err(format!(
                "{} actions, expected one per environment ({n})",
                actions.len()
            )));
        }
        for (c, &a) in self.commands.iter_mut().zip(actions.iter()) {
            *c = Command::Hold(a);
        }
        self.batch.step(&self.commands, &mut self.results);
        let limit = self.config.episode_steps;
        let mut truncated = Vec::with_capacity(n);
        for s in self.steps.iter_mut() {
            *s += 1;
            truncated.push(*s >= limit);
        }
        let obs = obs_bytes(py, self.results.iter().map(|r| &r.obs));
        let rewards = f64_bytes(py, self.results.iter().map(|r| r.reward));
        Ok((obs, rewards, truncated))
    }

    /// The raw (unwrapped) states, one row per environment (float64 bytes).
    #[getter]
    fn states<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        f64_bytes(py, (0..self.batch.len()).flat_map(|j| self.batch.state(j)))
    }
}

/// The acrobot's observation of a raw state (wrapped angles), as `ssac simulate` reports it.
#[pyfunction]
fn acrobot_observation(state: [f64; 4]) -> [f64; 4] {
    observe(&state)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(systems, m)?)?;
    m.add_function(wrap_pyfunction!(acrobot_observation, m)?)?;
    m.add_class::<PyEnv>()?;
    m.add_class::<AcrobotVec>()?;
    Ok(())
}
