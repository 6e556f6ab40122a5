//! The systems as environments for Python: [`SYSTEMS`] and [`CHAIN_SYSTEMS`] list them (the
//! Gymnasium ids python/ssac/envs.py registers), [`PyEnv`] steps one through the library's
//! [`Env`] interface, [`AcrobotVec`] steps many acrobots in SIMD registers ([`AcrobotBatch`]),
//! [`ChainVec`] many copies of a chain system ([`ChainBatch`]).

use std::f64::consts::{PI, TAU};
use std::path::PathBuf;
use std::sync::Arc;

use pyo3::prelude::*;
use pyo3::types::PyBytes;

use ssac::config::Config;
use ssac::env::Command;
use ssac::env::acrobot::observe;
use ssac::env::chain::{Family, MAX_STATE};
use ssac::env::pose::Pose;
use ssac::env::system::{self, System as ChainSystem};
use ssac::env::{
    AcrobotBatch, AcrobotConfig, ChainBatch, ChainEnv, ChainStep, Env, Input, Pendulum,
    PendulumConfig, StepResult, Transition, write_obs,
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
    /// `(low, high)` of each observation component (infinite where unbounded).
    fn obs_bounds(&self) -> Vec<(f64, f64)>;
    /// The input is a force on a cart (N) rather than a torque (N m).
    fn input_is_force(&self) -> bool {
        false
    }
}

/// `(low, high)` of the acrobot's observation: th1 in [0, 2π), th2 in [−π, π), the rates.
const ACROBOT_BOUNDS: [(f64, f64); 4] = [(0.0, TAU), (-PI, PI), (-INF, INF), (-INF, INF)];

/// `(low, high)` of a chain system's observation: angles wrapped to [−π, π], the rest free.
fn chain_bounds(sys: &ChainSystem) -> Vec<(f64, f64)> {
    (0..sys.state_dim())
        .map(|i| {
            if sys.is_angle(i) {
                (-PI, PI)
            } else {
                (-INF, INF)
            }
        })
        .collect()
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
    fn obs_bounds(&self) -> Vec<(f64, f64)> {
        ACROBOT_BOUNDS.to_vec()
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
    fn obs_bounds(&self) -> Vec<(f64, f64)> {
        vec![(-1.0, 1.0), (-1.0, 1.0), (-8.0, 8.0)]
    }
}

/// A chain system as `ssac simulate --env NAME` steps it (the scalar [`ChainEnv`]).
impl Plant for ChainEnv {
    fn state(&self) -> Vec<f64> {
        ChainEnv::state(self).to_vec()
    }
    fn reset_to(&mut self, state: &[f64], obs: &mut [f32]) {
        ChainEnv::reset_to(self, state);
        let dim = self.system().state_dim();
        write_obs(&self.obs()[..dim], obs);
    }
    fn episode_steps(&self) -> usize {
        self.system().episode_steps()
    }
    fn agent_dt(&self) -> f64 {
        self.system().agent_dt()
    }
    fn pose(&self) -> Pose {
        self.system().pose(ChainEnv::state(self))
    }
    fn obs_bounds(&self) -> Vec<(f64, f64)> {
        chain_bounds(self.system())
    }
    fn input_is_force(&self) -> bool {
        self.system().family() == Family::Cart
    }
}

/// One of the systems with a configuration of its own (the paper's acrobot and Pendulum-v1).
pub struct System {
    /// The Gymnasium id, registered as `ssac/<id>`.
    pub id: &'static str,
    /// The CLI's `--env` name.
    pub name: &'static str,
    /// Length of the raw state.
    pub state_dim: usize,
    /// The environment, built from the configuration as the CLI builds it.
    pub make: fn(&Config) -> Box<dyn Plant>,
    /// `gymnasium.make_vec` steps [`AcrobotVec`] instead of a loop over single environments.
    pub batched: bool,
}

/// The systems configured by the CLI's configuration (`config=`, `preset=`, `set=`).
#[rustfmt::skip]
pub const SYSTEMS: &[System] = &[
    System { id: "Acrobot-v0", name: "acrobot", state_dim: 4, make: |c| Box::new(AcrobotLane::new(c.env.clone())), batched: true },
    System { id: "Pendulum-v0", name: "pendulum", state_dim: 2, make: |_| Box::new(Pendulum::new(PendulumConfig::default())), batched: false },
];

/// The built-in chain systems (`ssac lqr --env NAME`), `(Gymnasium id, CLI name)`: every one
/// of `ssac::env::system::NAMES` (checked by [`builtin_systems`]'s test in the pytest suite).
/// Each is batched ([`ChainVec`]); any other system can be made from its TOML file with
/// `ssac.SsacEnv(system="FILE.toml")`.
pub const CHAIN_SYSTEMS: &[(&str, &str)] = &[
    ("AcrobotRealAIGym-v0", "acrobot-realaigym"),
    ("PendubotRealAIGym-v0", "pendubot-realaigym"),
    ("CartPole-v0", "cartpole"),
    ("DoubleCartPole-v0", "double-cartpole"),
    ("TripleCartPole-v0", "triple-cartpole"),
    ("AcrobotPaperChain-v0", "acrobot-paper-chain"),
];

/// `(gymnasium id, CLI name, batched)` of every system.
#[pyfunction]
fn systems() -> Vec<(&'static str, &'static str, bool)> {
    SYSTEMS
        .iter()
        .map(|s| (s.id, s.name, s.batched))
        .chain(CHAIN_SYSTEMS.iter().map(|&(id, name)| (id, name, true)))
        .collect()
}

/// The library's built-in chain systems, by their CLI names.
#[pyfunction]
fn builtin_systems() -> Vec<&'static str> {
    system::NAMES.to_vec()
}

/// A chain system by name or TOML file, with `env.FIELD=VALUE` overrides; the acrobot's
/// `config=` and `preset=` do not describe it and are refused.
fn chain_system(
    name: &str,
    config: &Option<PathBuf>,
    preset: &Option<String>,
    set: &[String],
) -> PyResult<Arc<ChainSystem>> {
    if config.is_some() || preset.is_some() {
        return Err(SsacError::new_err(format!(
            "system {name}: config= and preset= describe the paper's acrobot; change this \
             system with set={{\"env.FIELD\": value}} or a system TOML file"
        )));
    }
    let sys = system::resolve(name).map_err(SsacError::new_err)?;
    let sys = sys.with_overrides(set).map_err(SsacError::new_err)?;
    Ok(Arc::new(sys))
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
    name: String,
    state_dim: usize,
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
        let (name, state_dim, env): (String, usize, Box<dyn Plant>) =
            match SYSTEMS.iter().find(|s| s.name == name) {
                Some(system) => {
                    let config = load_config(config, preset, &set)?;
                    (system.name.into(), system.state_dim, (system.make)(&config))
                }
                None => {
                    let sys = chain_system(name, &config, &preset, &set)?;
                    let dim = sys.state_dim();
                    (sys.name().into(), dim, Box::new(ChainEnv::new(sys)))
                }
            };
        let obs = vec![0.0; env.obs_dim()];
        Ok(Self {
            name,
            state_dim,
            env,
            obs,
            steps: 0,
            torque: None,
        })
    }

    #[getter]
    fn name(&self) -> &str {
        &self.name
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }
    /// `(low, high)` of each observation component.
    #[getter]
    fn obs_bounds(&self) -> Vec<(f64, f64)> {
        self.env.obs_bounds()
    }
    #[getter]
    fn act_dim(&self) -> usize {
        self.env.act_dim()
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.state_dim
    }
    /// The action is a force on a cart (N), not a torque (N m).
    #[getter]
    fn input_is_force(&self) -> bool {
        self.env.input_is_force()
    }
    /// Actions are clipped to `[-action_limit, action_limit]` (N m, or N for a cart).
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
        finite_state(&state, self.state_dim)?;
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
            force: self.env.input_is_force(),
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
        obs_bytes(py, obs.iter().map(|o| &o[..]))
    }
}

/// What a vector step returns: observations (float32 bytes), rewards (float64 bytes),
/// terminated and truncated.
type VecStep<'py> = (
    Bound<'py, PyBytes>,
    Bound<'py, PyBytes>,
    Vec<bool>,
    Vec<bool>,
);

// Arrays cross as little-endian bytes (numpy.frombuffer on the Python side): abi3 before
// Python 3.11 has no buffer protocol, and the `numpy` crate would rebuild the library with
// other dependency features (a second full compile in CI).

/// Observations as `f32` bytes, row after row.
fn obs_bytes<'a, 'py>(
    py: Python<'py>,
    rows: impl Iterator<Item = &'a [f64]>,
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

/// The reset mask of a vector reset (every environment without one).
fn reset_mask(mask: Option<Vec<bool>>, n: usize) -> PyResult<Vec<bool>> {
    let mask = mask.unwrap_or_else(|| vec![true; n]);
    if mask.len() != n {
        return Err(SsacError::new_err(format!(
            "reset mask of {} entries, expected num_envs = {n}",
            mask.len()
        )));
    }
    Ok(mask)
}

/// Raw states for a vector reset: `n` finite rows of `dim` from float64 bytes.
fn state_rows(bytes: &[u8], n: usize, dim: usize) -> PyResult<Vec<Vec<f64>>> {
    let flat = f64s(bytes, "states")?;
    if flat.len() != dim * n {
        return Err(SsacError::new_err(format!(
            "{} state numbers, expected num_envs x state_dim = ({n}, {dim})",
            flat.len()
        )));
    }
    let rows: Vec<Vec<f64>> = flat.chunks_exact(dim).map(<[f64]>::to_vec).collect();
    for s in &rows {
        finite_state(s, dim)?;
    }
    Ok(rows)
}

/// One action per environment from float64 bytes.
fn vec_actions(bytes: &[u8], n: usize) -> PyResult<Vec<f64>> {
    let actions = f64s(bytes, "actions")?;
    if actions.len() != n {
        return Err(SsacError::new_err(format!(
            "{} actions, expected one per environment ({n})",
            actions.len()
        )));
    }
    Ok(actions)
}

/// Advances every environment's episode clock by one step: truncated where it reaches
/// `limit` without having terminated.
fn tick(steps: &mut [usize], limit: usize, terminated: &[bool]) -> Vec<bool> {
    steps
        .iter_mut()
        .zip(terminated)
        .map(|(s, &t)| {
            *s += 1;
            *s >= limit && !t
        })
        .collect()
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
        let mask = reset_mask(mask, n)?;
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
        let states: Vec<[f64; 4]> = state_rows(states, self.batch.len(), 4)?
            .iter()
            .map(|r| [r[0], r[1], r[2], r[3]])
            .collect();
        self.batch.reset_to(&states);
        self.steps.fill(0);
        Ok(self.observations(py))
    }

    /// One agent step of every environment, `actions[j]` (N m) held by environment `j`:
    /// `(observations, rewards, terminated, truncated)` (float32 and float64 bytes, lists;
    /// the acrobot never terminates).
    fn step<'py>(&mut self, py: Python<'py>, actions: &[u8]) -> PyResult<VecStep<'py>> {
        let n = self.batch.len();
        let actions = vec_actions(actions, n)?;
        for (c, &a) in self.commands.iter_mut().zip(actions.iter()) {
            *c = Command::Hold(a);
        }
        self.batch.step(&self.commands, &mut self.results);
        let truncated = tick(&mut self.steps, self.config.episode_steps, &vec![false; n]);
        let obs = obs_bytes(py, self.results.iter().map(|r| &r.obs[..]));
        let rewards = f64_bytes(py, self.results.iter().map(|r| r.reward));
        Ok((obs, rewards, vec![false; n], truncated))
    }

    /// The raw (unwrapped) states, one row per environment (float64 bytes).
    #[getter]
    fn states<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        f64_bytes(py, (0..self.batch.len()).flat_map(|j| self.batch.state(j)))
    }
}

/// Many copies of one chain system stepped together, eight to a SIMD register
/// ([`ChainBatch`], the batch its evaluation and balance maps run on), each with its own
/// episode clock (autoreset is python/ssac/envs.py's).
#[pyclass(module = "ssac._ssac")]
pub struct ChainVec {
    system: Arc<ChainSystem>,
    batch: ChainBatch,
    /// Agent steps into each environment's episode.
    steps: Vec<usize>,
    inputs: Vec<Input>,
    results: Vec<ChainStep>,
}

impl ChainVec {
    fn rows(&self) -> Vec<[f64; MAX_STATE]> {
        (0..self.batch.len()).map(|j| self.batch.state(j)).collect()
    }

    fn observations<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        let dim = self.system.state_dim();
        let obs: Vec<[f64; MAX_STATE]> = self
            .rows()
            .iter()
            .map(|s| {
                let mut o = [0.0; MAX_STATE];
                self.system.observe(s, &mut o);
                o
            })
            .collect();
        obs_bytes(py, obs.iter().map(|o| &o[..dim]))
    }
}

#[pymethods]
impl ChainVec {
    #[new]
    #[pyo3(signature = (num_envs, name, config=None, preset=None, set=Vec::new()))]
    fn new(
        num_envs: usize,
        name: &str,
        config: Option<PathBuf>,
        preset: Option<String>,
        set: Vec<String>,
    ) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(SsacError::new_err("num_envs = 0, expected at least 1"));
        }
        let system = chain_system(name, &config, &preset, &set)?;
        let mut batch = ChainBatch::new(system.clone());
        batch.reset_to(&vec![system.hanging(); num_envs]);
        Ok(Self {
            system,
            batch,
            steps: vec![0; num_envs],
            inputs: vec![Input::Hold(0.0); num_envs],
            results: vec![ChainStep::default(); num_envs],
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.batch.len()
    }
    #[getter]
    fn name(&self) -> &str {
        self.system.name()
    }
    #[getter]
    fn state_dim(&self) -> usize {
        self.system.state_dim()
    }
    #[getter]
    fn action_limit(&self) -> f64 {
        self.system.u_max()
    }
    #[getter]
    fn episode_steps(&self) -> usize {
        self.system.episode_steps()
    }
    #[getter]
    fn obs_bounds(&self) -> Vec<(f64, f64)> {
        chain_bounds(&self.system)
    }

    /// Fresh episodes (from the reset distribution, drawn with the seeded RNG) where `mask` is
    /// true (everywhere without a mask); the others keep their state. Returns every
    /// environment's observation.
    #[pyo3(signature = (seed, mask=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: u64,
        mask: Option<Vec<bool>>,
    ) -> PyResult<Bound<'py, PyBytes>> {
        let mask = reset_mask(mask, self.batch.len())?;
        let mut rng = rng::seeded(seed);
        let mut rows = self.rows();
        for (j, row) in rows.iter_mut().enumerate() {
            if mask[j] {
                self.steps[j] = 0;
                *row = self.system.sample_reset(&mut rng);
            }
        }
        self.batch.reset_to(&rows);
        Ok(self.observations(py))
    }

    /// Starts every environment's episode from the given raw states (`num_envs x state_dim`
    /// float64 bytes).
    fn reset_to<'py>(&mut self, py: Python<'py>, states: &[u8]) -> PyResult<Bound<'py, PyBytes>> {
        let rows = state_rows(states, self.batch.len(), self.system.state_dim())?;
        self.batch.reset_to(&rows);
        self.steps.fill(0);
        Ok(self.observations(py))
    }

    /// One agent step of every environment, `actions[j]` held by environment `j`:
    /// `(observations, rewards, terminated, truncated)`; terminated where the cart left the
    /// rail.
    fn step<'py>(&mut self, py: Python<'py>, actions: &[u8]) -> PyResult<VecStep<'py>> {
        let actions = vec_actions(actions, self.batch.len())?;
        for (c, &a) in self.inputs.iter_mut().zip(actions.iter()) {
            *c = Input::Hold(a);
        }
        self.batch.step(&self.inputs, &mut self.results);
        let dim = self.system.state_dim();
        let terminated: Vec<bool> = self.results.iter().map(|r| r.terminated).collect();
        let truncated = tick(&mut self.steps, self.system.episode_steps(), &terminated);
        let obs = obs_bytes(py, self.results.iter().map(|r| &r.obs[..dim]));
        let rewards = f64_bytes(py, self.results.iter().map(|r| r.reward));
        Ok((obs, rewards, terminated, truncated))
    }

    /// The raw (unwrapped) states, one row per environment (float64 bytes).
    #[getter]
    fn states<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        let dim = self.system.state_dim();
        f64_bytes(py, self.rows().iter().flat_map(|s| s[..dim].to_vec()))
    }
}

/// The acrobot's observation of a raw state (wrapped angles), as `ssac simulate` reports it.
#[pyfunction]
fn acrobot_observation(state: [f64; 4]) -> [f64; 4] {
    observe(&state)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(systems, m)?)?;
    m.add_function(wrap_pyfunction!(builtin_systems, m)?)?;
    m.add_class::<ChainVec>()?;
    m.add_function(wrap_pyfunction!(acrobot_observation, m)?)?;
    m.add_class::<PyEnv>()?;
    m.add_class::<AcrobotVec>()?;
    Ok(())
}
