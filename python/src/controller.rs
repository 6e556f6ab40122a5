//! Trained runs and built-in controllers as [`Controller`]s, and rollouts that return what
//! `ssac simulate --json` prints.
//!
//! A run is loaded as `ssac simulate --run` loads it (its `run.json`, its own `config.toml`
//! for the networks, `checkpoint.safetensors`); rollouts call the same
//! [`eval::run_episodes`] on the same configuration the CLI builds from `--config`/`--set`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use pyo3::prelude::*;
use serde_json::json;

use ssac::algo::run::{RunInfo, checkpoint_path};
use ssac::algo::ssac::{
    ChainSwitchedPolicy, SwitchedPolicy, chain_policy_from_store, policy_from_store,
};
use ssac::algo::task::EnvKind;
use ssac::algo::{Actor, ActorPolicy, ChainActorPolicy};
use ssac::cli::chain_run::TrainedRun;
use ssac::cli::registry::{self, Algo};
use ssac::cli::{ControllerKind, PolicyArgs};
use ssac::config::Config;
use ssac::control::{Policy, TorqueSequence};
use ssac::env::chain::MAX_STATE;
use ssac::env::{Command, Input};
use ssac::eval;
use ssac::eval::chain::ChainPolicy;
use ssac::nn::TensorStore;

use crate::{SsacError, load_config, py_err};

/// What a [`Controller`] is.
enum Source {
    /// A trained SSAC run: gate, swing-up policy and LQR behind the hysteresis.
    Switched(Box<SwitchedPolicy>),
    /// A trained run of any other algorithm: its deterministic actor.
    Actor(ActorPolicy<Box<dyn Actor>>),
    /// A built-in controller (`lqr`, `zero`, `energy`).
    Builtin(Box<dyn Policy>),
    /// A run trained on a chain system with SSAC: gate, swing-up policy and the system's LQR.
    ChainSwitched(Box<ChainSwitchedPolicy>),
    /// A run of any other algorithm on a chain system: its deterministic actor.
    ChainActor(Box<ChainActorPolicy<Box<dyn Actor>>>),
}

/// A trained run (`ssac.load`) or a built-in controller (`ssac.controller`).
#[pyclass(module = "ssac._ssac", unsendable)]
pub struct Controller {
    source: Source,
    name: String,
    /// `acrobot`, `pendulum` or the chain system's name.
    env: String,
    run_dir: Option<PathBuf>,
    obs_dim: usize,
    /// The torque limit the controller's torques are clipped to (N m).
    max_torque: f64,
}

impl Controller {
    fn policy(&mut self) -> PyResult<&mut dyn Policy> {
        let wrong = || {
            SsacError::new_err(format!(
                "{} was trained on {}: only acrobot controllers run as ssac simulate does",
                self.name, self.env
            ))
        };
        if self.env != "acrobot" {
            return Err(wrong());
        }
        Ok(match &mut self.source {
            Source::Switched(p) => p.as_mut(),
            Source::Actor(p) => p,
            Source::Builtin(p) => p.as_mut(),
            Source::ChainSwitched(_) | Source::ChainActor(_) => return Err(wrong()),
        })
    }

    /// The policy of a run on a chain system (`None` for the acrobot's and the pendulum's).
    fn chain_policy(&mut self) -> Option<&mut dyn ChainPolicy> {
        match &mut self.source {
            Source::ChainSwitched(p) => Some(p.as_mut()),
            Source::ChainActor(p) => Some(p.as_mut()),
            _ => None,
        }
    }
}

/// Observations, `dim` numbers after `dim` numbers, as the networks' `f32` input.
fn rows(obs: &[f64], dim: usize) -> PyResult<Vec<f32>> {
    if !obs.len().is_multiple_of(dim) {
        return Err(SsacError::new_err(format!(
            "{} observation numbers, expected rows of {dim}",
            obs.len()
        )));
    }
    Ok(obs.iter().map(|&x| x as f32).collect())
}

/// Observations as rows of a chain system's state size (zero-padded to `MAX_STATE`).
fn chain_rows(obs: &[f64], dim: usize) -> PyResult<Vec<[f64; MAX_STATE]>> {
    rows(obs, dim)?;
    Ok(obs
        .chunks_exact(dim)
        .map(|r| {
            let mut o = [0.0; MAX_STATE];
            o[..dim].copy_from_slice(r);
            o
        })
        .collect())
}

fn obs4(obs: &[f64]) -> PyResult<Vec<[f64; 4]>> {
    rows(obs, 4)?;
    Ok(obs
        .chunks_exact(4)
        .map(|r| [r[0], r[1], r[2], r[3]])
        .collect())
}

#[pymethods]
impl Controller {
    /// `ssac`, `sac`, ... for a run; `lqr`, `energy`, `zero` for a built-in controller.
    #[getter]
    fn name(&self) -> &str {
        &self.name
    }
    /// The system the controller was trained on.
    #[getter]
    fn env(&self) -> &str {
        &self.env
    }
    #[getter]
    fn run_dir(&self) -> Option<PathBuf> {
        self.run_dir.clone()
    }
    #[getter]
    fn switched(&self) -> bool {
        matches!(self.source, Source::Switched(_) | Source::ChainSwitched(_))
    }
    #[getter]
    fn learned(&self) -> bool {
        !matches!(self.source, Source::Builtin(_))
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The learned policy's torque (N m, deterministic) for each observation (`obs` holds
    /// them one after another; one torque each); for SSAC the swing-up policy alone
    /// (`max_torque * tanh(mu)`).
    fn policy_act(&mut self, obs: Vec<f64>) -> PyResult<Vec<f64>> {
        let x = rows(&obs, self.obs_dim)?;
        let n = x.len() / self.obs_dim;
        let mut a = vec![0.0f32; n];
        let limit = match &mut self.source {
            Source::Switched(p) => {
                p.swingup.actions(&x, &mut a);
                p.switch.limit
            }
            Source::Actor(p) => {
                p.actor.actions(&x, &mut a);
                p.limit
            }
            Source::ChainSwitched(p) => {
                p.swingup.actions(&x, &mut a);
                p.limit
            }
            Source::ChainActor(p) => {
                p.actor.actions(&x, &mut a);
                p.limit
            }
            Source::Builtin(_) => {
                return Err(SsacError::new_err(format!(
                    "{} is a built-in controller, not a learned policy: use act()",
                    self.name
                )));
            }
        };
        Ok(a.iter().map(|&v| limit * v as f64).collect())
    }

    /// SSAC's gate G(s) = sigmoid(logit) for each row of `obs` (wrapped observations).
    fn gate(&mut self, obs: Vec<f64>) -> PyResult<Vec<f64>> {
        let dim = self.obs_dim;
        let gate = match &mut self.source {
            Source::Switched(p) => &mut p.gate,
            Source::ChainSwitched(p) => &mut p.gate,
            _ => {
                return Err(SsacError::new_err(format!(
                    "{} has no gate (only SSAC runs do)",
                    self.name
                )));
            }
        };
        let x = rows(&obs, dim)?;
        let mut g = vec![0.0f32; x.len() / dim];
        gate.probabilities(&x, &mut g);
        Ok(g.iter().map(|&v| v as f64).collect())
    }

    /// SSAC's hysteresis thresholds `(on, off)`: the LQR takes over when G > on and hands
    /// back when G < off.
    #[getter]
    fn hysteresis(&self) -> Option<(f64, f64)> {
        match &self.source {
            Source::Switched(p) => Some((p.switch.on, p.switch.off)),
            Source::ChainSwitched(p) => Some((p.on, p.off)),
            _ => None,
        }
    }

    /// The balance controller's law `u = -K (obs - goal)` as `(K, goal)` (SSAC runs; one
    /// entry per observation component).
    #[getter]
    fn lqr(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        match &self.source {
            Source::Switched(p) => Some((
                p.switch.balance.gain.to_vec(),
                p.switch.balance.goal.to_vec(),
            )),
            Source::ChainSwitched(p) => {
                Some((p.gain.k[..self.obs_dim].to_vec(), vec![0.0; self.obs_dim]))
            }
            _ => None,
        }
    }

    /// Starts `n` episodes (clears the hysteresis: the swing-up is in charge first).
    #[pyo3(signature = (n=1))]
    fn reset(&mut self, n: usize) -> PyResult<()> {
        if let Some(p) = self.chain_policy() {
            p.reset(n);
            return Ok(());
        }
        self.policy()?.reset(n);
        Ok(())
    }

    /// The command of the next agent step for each row of `obs`, as `(balance, torque)`:
    /// whether the balance controller is in charge, and the torque it applies first (the held
    /// torque, or the LQR's clipped torque at this observation; the LQR is evaluated again at
    /// every substep, which `ssac.rollout` does).
    fn act(&mut self, obs: Vec<f64>) -> PyResult<(Vec<bool>, Vec<f64>)> {
        let max_torque = self.max_torque;
        let dim = self.obs_dim;
        if let Some(p) = self.chain_policy() {
            let obs = chain_rows(&obs, dim)?;
            let mut inputs = vec![Input::Hold(0.0); obs.len()];
            p.act(&obs, &mut inputs);
            return Ok(obs
                .iter()
                .zip(&inputs)
                .map(|(o, i)| match i {
                    Input::Hold(u) => (false, u.clamp(-max_torque, max_torque)),
                    Input::Feedback(g) => (true, g.input(&o[..dim]).clamp(-max_torque, max_torque)),
                })
                .unzip());
        }
        let obs = obs4(&obs)?;
        let mut commands = vec![Command::Hold(0.0); obs.len()];
        self.policy()?.act(&obs, &mut commands);
        Ok(obs
            .iter()
            .zip(&commands)
            .map(|(o, c)| match c {
                Command::Hold(t) => (false, t.clamp(-max_torque, max_torque)),
                Command::Feedback(law) => (true, law.torque(o).clamp(-max_torque, max_torque)),
            })
            .unzip())
    }
}

/// Loads a run directory as `ssac simulate --run` does.
fn load_run(dir: &Path) -> anyhow::Result<Controller> {
    let info = RunInfo::read(dir)?;
    let algo = Algo::from_name(&info.algo)
        .with_context(|| format!("{}/run.json: unknown algo `{}`", dir.display(), info.algo))?;
    let Some(env) = EnvKind::from_name(&info.env) else {
        return load_chain_run(dir, &info.env);
    };
    let config = Config::load(Some(&dir.join("config.toml")), &[])?;
    let path = checkpoint_path(dir);
    let store = TensorStore::load(&path)
        .with_context(|| format!("{} has no readable checkpoint", dir.display()))?;
    let max_torque = match env {
        EnvKind::Acrobot => config.env.max_torque,
        EnvKind::Pendulum => ssac::env::PendulumConfig::default().max_torque,
        EnvKind::Chain => anyhow::bail!("{}: a chain-system run", dir.display()),
    };
    let source = match algo {
        Algo::Ssac => Source::Switched(Box::new(policy_from_store(
            &store,
            &config.task(env),
            &config.ssac,
        )?)),
        _ => {
            let actor = registry::actor_from_checkpoint(algo, env, &config, &store)?;
            Source::Actor(ActorPolicy::new(actor, max_torque, algo.name()))
        }
    };
    Ok(Controller {
        source,
        name: algo.name().into(),
        env: env.name().into(),
        run_dir: Some(dir.to_path_buf()),
        obs_dim: env.obs_dim(),
        max_torque,
    })
}

/// A run trained on a chain system (`system.toml` beside its checkpoint), as `ssac eval
/// RUN_DIR` builds its policy.
fn load_chain_run(dir: &Path, env: &str) -> anyhow::Result<Controller> {
    let run = TrainedRun::open(dir, env)?;
    if run.config.ssac_chain.observe_input {
        anyhow::bail!(
            "{}: this run's swing-up also observes the input its low-pass applies \
             (ssac_chain.observe_input), which an observation passed from Python does not \
             carry; evaluate it with `ssac eval` or `ssac realaigym`",
            dir.display()
        );
    }
    let (sys, dim) = (run.system.clone(), run.system.state_dim());
    let source = match run.algo {
        Algo::Ssac => Source::ChainSwitched(Box::new(chain_policy_from_store(
            &run.store,
            &sys,
            &run.config.ssac_chain,
        )?)),
        algo => {
            let actor =
                registry::actor_with_inputs(algo, EnvKind::Chain, dim, &run.config, &run.store)?;
            Source::ChainActor(Box::new(ChainActorPolicy::new(
                actor,
                sys.u_max(),
                dim,
                algo.name(),
            )))
        }
    };
    Ok(Controller {
        source,
        name: run.algo.name().into(),
        env: sys.name().into(),
        run_dir: Some(dir.to_path_buf()),
        obs_dim: dim,
        max_torque: sys.u_max(),
    })
}

/// The trained controller of a run directory written by `ssac train`.
#[pyfunction]
fn load(run_dir: PathBuf) -> PyResult<Controller> {
    load_run(&run_dir).map_err(py_err)
}

/// A built-in controller (`lqr`, `zero`, `energy`), designed from the configuration.
#[pyfunction]
#[pyo3(signature = (name, config=None, preset=None, set=Vec::new()))]
fn controller(
    name: &str,
    config: Option<PathBuf>,
    preset: Option<String>,
    set: Vec<String>,
) -> PyResult<Controller> {
    let cfg = load_config(config, preset, &set)?;
    let kind = <ControllerKind as clap::ValueEnum>::from_str(name, false).map_err(|_| {
        SsacError::new_err(format!(
            "unknown controller `{name}`, expected lqr, zero or energy"
        ))
    })?;
    let policy = kind.build(&cfg).map_err(py_err)?;
    Ok(Controller {
        name: policy.name(),
        source: Source::Builtin(policy),
        env: "acrobot".into(),
        run_dir: None,
        obs_dim: 4,
        max_torque: cfg.env.max_torque,
    })
}

/// The policy of one rollout.
enum Rollout<'a> {
    Controller(&'a mut Controller),
    Run(PathBuf),
    Torques(Vec<f64>),
}

fn parse_init(init: &[f64]) -> PyResult<[f64; 4]> {
    if init.len() != 4 {
        return Err(SsacError::new_err(format!(
            "init {init:?}: expected 4 numbers th1, th2, th1dot, th2dot"
        )));
    }
    if let Some(i) = init.iter().position(|x| !x.is_finite()) {
        return Err(SsacError::new_err(format!(
            "init {init:?}: component {i} is not finite"
        )));
    }
    Ok([init[0], init[1], init[2], init[3]])
}

/// One rollout as `ssac simulate --json` (same keys), as a JSON string; with `substeps` also
/// `substeps: {time, states, torques}`, one entry per integration substep.
fn rollout(
    source: Rollout<'_>,
    init: &[f64],
    steps: Option<usize>,
    config: &Config,
    substeps: bool,
) -> PyResult<String> {
    let init = parse_init(init)?;
    let mut owned: Box<dyn Policy>;
    let (policy, default_steps): (&mut dyn Policy, usize) = match source {
        Rollout::Controller(c) => (c.policy()?, config.env.episode_steps),
        Rollout::Run(dir) => {
            let args = PolicyArgs {
                controller: None,
                run: Some(dir),
            };
            owned = args.build(config).map_err(py_err)?;
            (owned.as_mut(), config.env.episode_steps)
        }
        Rollout::Torques(torques) => {
            if let Some(i) = torques.iter().position(|t| !t.is_finite()) {
                return Err(SsacError::new_err(format!("torque {i} is not finite")));
            }
            let n = torques.len();
            owned = Box::new(TorqueSequence::new(torques));
            (owned.as_mut(), n)
        }
    };
    let steps = steps.unwrap_or(default_steps);
    if steps == 0 {
        return Err(SsacError::new_err(
            "steps = 0: expected at least one agent step",
        ));
    }
    let (e, trace) = if substeps {
        let (e, t) = eval::run_traced(policy, &config.env, init, steps);
        (e, Some(t))
    } else {
        let mut episodes = eval::run_episodes(policy, &config.env, &[init], steps);
        (episodes.remove(0), None)
    };
    let mut report = json!({
        "policy": policy.name(),
        "init": init,
        "observations": e.observations,
        "states": e.states,
        "rewards": e.rewards,
        "torques": e.torques,
        "balance_controller": e.balance_on,
        "return": e.episode_return(),
        "balanced": config.criterion.is_balanced(&e.observations),
        "criterion": eval::CriterionReport::from(&config.criterion),
    });
    if let Some(t) = trace {
        report["substeps"] = json!({"time": t.time, "states": t.states, "torques": t.torques});
    }
    serde_json::to_string(&report).map_err(|e| py_err(e.into()))
}

#[pyfunction]
#[pyo3(signature = (controller, init, steps=None, config=None, preset=None, set=Vec::new(), substeps=false))]
#[allow(clippy::too_many_arguments)]
fn rollout_controller(
    controller: &mut Controller,
    init: Vec<f64>,
    steps: Option<usize>,
    config: Option<PathBuf>,
    preset: Option<String>,
    set: Vec<String>,
    substeps: bool,
) -> PyResult<String> {
    let config = load_config(config, preset, &set)?;
    rollout(
        Rollout::Controller(controller),
        &init,
        steps,
        &config,
        substeps,
    )
}

#[pyfunction]
#[pyo3(signature = (run_dir, init, steps=None, config=None, preset=None, set=Vec::new(), substeps=false))]
#[allow(clippy::too_many_arguments)]
fn rollout_run(
    run_dir: PathBuf,
    init: Vec<f64>,
    steps: Option<usize>,
    config: Option<PathBuf>,
    preset: Option<String>,
    set: Vec<String>,
    substeps: bool,
) -> PyResult<String> {
    let config = load_config(config, preset, &set)?;
    rollout(Rollout::Run(run_dir), &init, steps, &config, substeps)
}

#[pyfunction]
#[pyo3(signature = (torques, init, steps=None, config=None, preset=None, set=Vec::new(), substeps=false))]
#[allow(clippy::too_many_arguments)]
fn rollout_torques(
    torques: Vec<f64>,
    init: Vec<f64>,
    steps: Option<usize>,
    config: Option<PathBuf>,
    preset: Option<String>,
    set: Vec<String>,
    substeps: bool,
) -> PyResult<String> {
    let config = load_config(config, preset, &set)?;
    rollout(Rollout::Torques(torques), &init, steps, &config, substeps)
}

/// One rollout of a chain system (`ssac simulate --env NAME --json`): `controller` ("lqr",
/// "zero") or `torques`, one input per agent step; `set` holds `env.FIELD=VALUE` overrides of
/// the system's description.
#[pyfunction]
#[pyo3(signature = (system, init, controller=None, torques=None, steps=None, set=Vec::new(), run=None, substeps=false))]
#[allow(clippy::too_many_arguments)]
fn rollout_system(
    py: Python<'_>,
    system: Option<&str>,
    init: Vec<f64>,
    controller: Option<String>,
    torques: Option<Vec<f64>>,
    steps: Option<usize>,
    set: Vec<String>,
    run: Option<PathBuf>,
    substeps: bool,
) -> PyResult<String> {
    use ssac::cli::systems::{ChainSource, rollout_with};
    // A run brings its own system (`system.toml`); `set` changes its plant.
    let (base, trained) = match &run {
        Some(dir) => {
            let info = RunInfo::read(dir).map_err(py_err)?;
            let r = TrainedRun::open(dir, &info.env).map_err(py_err)?;
            if let Some(name) = system
                && name != r.system.name()
            {
                return Err(SsacError::new_err(format!(
                    "{} was trained on {}, not {name}",
                    dir.display(),
                    r.system.name()
                )));
            }
            let policy = r.policy().map_err(py_err)?;
            ((*r.system).clone(), Some(policy))
        }
        None => {
            let name = system.ok_or_else(|| SsacError::new_err("give a system or a run"))?;
            (
                ssac::env::system::resolve(name).map_err(SsacError::new_err)?,
                None,
            )
        }
    };
    let system = base.name().to_string();
    let sys = std::sync::Arc::new(base.with_overrides(&set).map_err(SsacError::new_err)?);
    let source = match (trained, controller.as_deref(), torques) {
        (Some(p), None, None) => ChainSource::Trained(p),
        (Some(_), _, _) => {
            return Err(SsacError::new_err(
                "a run's rollout takes no controller and no inputs",
            ));
        }
        (None, None, Some(t)) => ChainSource::Inputs(t),
        (None, Some(name), None) => ChainSource::Controller(match name {
            "lqr" => ControllerKind::Lqr,
            "zero" => ControllerKind::Zero,
            other => {
                return Err(SsacError::new_err(format!(
                    "controller {other:?} on {system}: expected \"lqr\" or \"zero\" (or a \
                     sequence of inputs)"
                )));
            }
        }),
        _ => {
            return Err(SsacError::new_err(
                "give a controller name (\"lqr\", \"zero\") or a sequence of inputs",
            ));
        }
    };
    let report = py
        .detach(|| rollout_with(sys, init, source, steps, substeps))
        .map_err(py_err)?;
    serde_json::to_string(&report).map_err(|e| py_err(e.into()))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(rollout_system, m)?)?;
    m.add_class::<Controller>()?;
    m.add_function(wrap_pyfunction!(load, m)?)?;
    m.add_function(wrap_pyfunction!(controller, m)?)?;
    m.add_function(wrap_pyfunction!(rollout_controller, m)?)?;
    m.add_function(wrap_pyfunction!(rollout_run, m)?)?;
    m.add_function(wrap_pyfunction!(rollout_torques, m)?)?;
    Ok(())
}
