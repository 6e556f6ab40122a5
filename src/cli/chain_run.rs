//! Training runs on a chain system (`ssac train --env NAME|FILE.toml`): which system a run is
//! on (its `system.toml`), its trained policy, `model.safetensors`, and its evaluation.
//! CLI layer (the top): may import every other module.

use std::path::Path;
use std::sync::Arc;

use anyhow::{Context, Result, anyhow, bail};

use super::registry::{self, Algo};
use super::systems::{self, ChainEval};
use crate::algo::run::RunInfo;
use crate::algo::task::EnvKind;
use crate::algo::{ChainActorPolicy, ssac};
use crate::config::Config;
use crate::env::Input;
use crate::env::chain::MAX_STATE;
use crate::env::system::{self, System};
use crate::eval::EvalConfig;
use crate::eval::chain::ChainPolicy;
use crate::eval::protocol::RunFacts;
use crate::nn::TensorStore;

/// The chain system `ssac train --env` names (`None`: the paper's acrobot or the pendulum),
/// with the `env.FIELD=VALUE` keys of `sets` applied to its description.
pub fn train_system(env: &str, sets: &[String]) -> Result<Option<Arc<System>>> {
    if EnvKind::from_name(env).is_some() {
        return Ok(None);
    }
    let sys = system::resolve(env).map_err(|e| anyhow!("--env {env}: {e}"))?;
    if EnvKind::from_name(sys.name()).is_some() {
        bail!(
            "--env {env}: the system is named `{}`, which is reserved for the built-in \
             environment; rename it in the file",
            sys.name()
        );
    }
    let (env_sets, _) = split_env_keys(sets);
    let sys = sys.with_overrides(&env_sets).map_err(|e| anyhow!(e))?;
    Ok(Some(Arc::new(sys)))
}

/// `--set` on a chain system, split: the `env.*` keys describe the system, every other key
/// the learner and the evaluation (the configuration).
pub fn split_env_keys(sets: &[String]) -> (Vec<String>, Vec<String>) {
    sets.iter()
        .cloned()
        .partition(|kv| kv.trim_start().starts_with("env."))
}

/// Whether `dir` holds a run trained on a chain system (by its `run.json`; a missing or
/// unreadable one is left to the command, which reports it).
pub fn is_chain_run(dir: &Path) -> bool {
    RunInfo::read(dir).is_ok_and(|info| EnvKind::from_name(&info.env).is_none())
}

/// The system a run directory trained on: `None` for the acrobot and the pendulum, else the
/// run's `system.toml` (which must name the system of `run.json`).
pub fn run_system(dir: &Path, info: &RunInfo) -> Result<Option<Arc<System>>> {
    Ok(crate::algo::task::run_system(dir, &info.env)?.map(Arc::new))
}

/// The trained policy of a chain-system run, as the evaluation runs it.
pub fn trained_policy(
    algo: Algo,
    config: &Config,
    store: &TensorStore,
    sys: &Arc<System>,
) -> Result<Box<dyn ChainPolicy + Send>> {
    let dim = sys.state_dim();
    Ok(match algo {
        Algo::Ssac => Box::new(ssac::chain_policy_from_store(
            store,
            sys,
            &config.ssac_chain,
        )?),
        _ => {
            let actor = registry::actor_with_inputs(algo, EnvKind::Chain, dim, config, store)?;
            Box::new(ChainActorPolicy::new(actor, sys.u_max(), dim, algo.name()))
        }
    })
}

/// The trained policy of the run directory `dir`, which must have trained on `sys` (by name).
pub fn policy_of_run(dir: &Path, sys: &Arc<System>) -> Result<Box<dyn ChainPolicy + Send>> {
    TrainedRun::open(dir, sys.name())?.policy()
}

/// `model.safetensors` of a chain-system run: the swing-up policy (and for SSAC the gate),
/// named as the acrobot's.
pub fn export_model(
    model: &mut TensorStore,
    algo: Algo,
    config: &Config,
    store: &TensorStore,
    sys: &Arc<System>,
) -> Result<()> {
    model.set_metadata("algo", algo.name());
    model.set_metadata("system", sys.name());
    match algo {
        Algo::Ssac => {
            let policy = ssac::chain_policy_from_store(store, sys, &config.ssac_chain)?;
            policy.swingup.mlp().save_to(model, "policy");
            policy.gate.net.mlp.save_to(model, "gate");
            model.set_metadata("gate", "nn.Sequential of Linear/ReLU; G = sigmoid(output)");
        }
        _ => {
            let dim = sys.state_dim();
            let actor = registry::actor_with_inputs(algo, EnvKind::Chain, dim, config, store)?;
            actor.save_model(model, "policy");
        }
    }
    Ok(())
}

/// Evaluates a chain-system run's trained policy (built with its own configuration
/// `trained`) into `out`: `eval.json` (return and T(s) from `eval.episodes` starts of the reset
/// drawn with `eval.seed`, the wide reset, the balance map over the system's slice with
/// `eval.map_points` per axis) and `balance_map.*`.
pub fn evaluate(
    out: &Path,
    trained: &Config,
    eval: &EvalConfig,
    run: RunFacts,
    store: &TensorStore,
    sys: &Arc<System>,
) -> Result<ChainEval> {
    let algo = Algo::from_name(&run.algo)
        .with_context(|| format!("run.json: unknown algo `{}`", run.algo))?;
    let mut policy = trained_policy(algo, trained, store, sys)?;
    systems::evaluate_policy(
        sys,
        policy.as_mut(),
        eval.episodes,
        eval.map_points,
        eval.seed,
        out,
        Some(run),
    )
}

/// What `ssac realaigym ... --run DIR` needs of a chain-system run: its algorithm, its own
/// configuration, its checkpoint and its system (every policy is rebuilt from them, one per
/// protocol run, so runs in parallel share nothing mutable).
pub struct TrainedRun {
    pub algo: Algo,
    pub config: Config,
    pub store: TensorStore,
    pub system: Arc<System>,
}

impl TrainedRun {
    /// The run in `dir`, which must have trained on the system named `want`.
    pub fn open(dir: &Path, want: &str) -> Result<TrainedRun> {
        let info = RunInfo::read(dir)?;
        let system = match run_system(dir, &info)? {
            Some(s) if s.name() == want => s,
            _ => bail!(
                "{} was trained on {}, not on {want} (train one with `ssac train --env {want}`)",
                dir.display(),
                info.env
            ),
        };
        let algo = Algo::from_name(&info.algo)
            .with_context(|| format!("run.json: unknown algo `{}`", info.algo))?;
        let config = Config::load(Some(&dir.join("config.toml")), &[])?;
        let path = crate::algo::run::checkpoint_path(dir);
        let store = TensorStore::load(&path)
            .with_context(|| format!("{} has no readable checkpoint", dir.display()))?;
        Ok(TrainedRun {
            algo,
            config,
            store,
            system,
        })
    }

    pub fn policy(&self) -> Result<Box<dyn ChainPolicy + Send>> {
        trained_policy(self.algo, &self.config, &self.store, &self.system)
    }

    /// An SSAC run's switched policy itself (gate, swing-up, LQR, hysteresis).
    pub fn switched_policy(&self) -> Result<ssac::ChainSwitchedPolicy> {
        if self.algo != Algo::Ssac {
            bail!(
                "a {} run has no gate; the learned gate belongs to SSAC runs",
                self.algo.name()
            );
        }
        ssac::chain_policy_from_store(&self.store, &self.system, &self.config.ssac_chain)
    }

    /// The learned swing-up policy alone: an SSAC run's without its gate (its hysteresis never
    /// hands over), any other run's actor.
    pub fn swingup_policy(&self) -> Result<Box<dyn ChainPolicy + Send>> {
        Ok(match self.algo {
            Algo::Ssac => {
                let mut p = ssac::chain_policy_from_store(
                    &self.store,
                    &self.system,
                    &self.config.ssac_chain,
                )?;
                p.on = f64::INFINITY;
                Box::new(p)
            }
            _ => self.policy()?,
        })
    }
}

/// An SSAC run on the leaderboard's loop with its learned gate and hysteresis evaluated at
/// **every** 2 ms call (`--switch gate-2ms`), not once per agent step: the LQR in charge from
/// the call G rises above `on` to the call it falls below `off`; the swing-up's action is
/// asked every `substeps` calls (and at a hand-back) and held in between.
pub struct GateEveryCall {
    policy: ssac::ChainSwitchedPolicy,
    system: Arc<System>,
    dfki: crate::realaigym::System,
    limit: f64,
    hold: usize,
    step: usize,
    held: f64,
    active: bool,
}

impl GateEveryCall {
    pub fn new(
        policy: ssac::ChainSwitchedPolicy,
        system: &Arc<System>,
        dfki: crate::realaigym::System,
        limit: f64,
    ) -> Self {
        Self {
            policy,
            system: system.clone(),
            dfki,
            limit,
            hold: system.substeps().max(1),
            step: 0,
            held: 0.0,
            active: false,
        }
    }
}

impl crate::realaigym::Controller for GateEveryCall {
    fn name(&self) -> String {
        "ssac (gate every 2 ms)".into()
    }
    fn reset(&mut self) {
        self.step = 0;
        self.held = 0.0;
        self.active = false;
    }
    fn control(&mut self, x: &[f64; 4], _t: f64) -> [f64; 2] {
        let ours = [x[0] - std::f64::consts::PI, x[1], x[2], x[3]];
        let mut obs = [0.0; MAX_STATE];
        self.system.observe(&ours, &mut obs);
        let dim = self.system.state_dim();
        let o32: Vec<f32> = obs[..dim].iter().map(|&v| v as f32).collect();
        let mut g = [0.0f32];
        self.policy.gate.probabilities(&o32, &mut g);
        let p = &self.policy;
        let was = self.active;
        self.active = ssac::hysteresis(self.active, g[0] as f64, p.on, p.off);
        let u = if self.active {
            p.gain.input(&obs[..dim])
        } else {
            if self.step.is_multiple_of(self.hold) || was {
                let mut a = [0.0f32];
                self.policy.swingup.actions(&o32, &mut a);
                self.held = self.policy.limit * a[0] as f64;
            }
            self.held
        };
        self.step += 1;
        let mut tau = [0.0; 2];
        tau[self.dfki.actuated()] = u.clamp(-self.limit, self.limit);
        tau
    }
}

/// DFKI's SAC-LQR switch (docs/realaigym.md): at every 2 ms call the LQR takes over once the
/// measured state enters `x' P x < factor * rho` (our LQR's P and region-of-attraction
/// estimate), and it never hands back.
pub struct RoaSwitch {
    pub roa: ssac::ChainRoa,
    pub factor: f64,
    pub gain: crate::env::Gain,
    latched: bool,
}

impl RoaSwitch {
    pub fn new(roa: ssac::ChainRoa, factor: f64, gain: crate::env::Gain) -> Self {
        Self {
            roa,
            factor,
            gain,
            latched: false,
        }
    }
}

/// A chain-system policy trained on our model of a DFKI robot, as a controller of the
/// leaderboard's loop (`realaigym::sim`, called every 2 ms with the measured state in DFKI's
/// convention): the state is mapped to ours (q1 − π, docs/systems.md), the policy is asked
/// every `substeps` calls (its agent step: the gate, the hysteresis and the swing-up's held
/// torque), and a feedback law in charge (the LQR) is evaluated at every call, as in training.
pub struct ChainAdapter {
    policy: Box<dyn ChainPolicy + Send>,
    system: Arc<System>,
    dfki: crate::realaigym::System,
    limit: f64,
    hold: usize,
    step: usize,
    input: Input,
    /// Instead of the policy's own switch: DFKI's region-of-attraction test every call.
    roa: Option<RoaSwitch>,
}

impl ChainAdapter {
    pub fn new(
        policy: Box<dyn ChainPolicy + Send>,
        system: &Arc<System>,
        dfki: crate::realaigym::System,
        limit: f64,
    ) -> Self {
        Self {
            policy,
            system: system.clone(),
            dfki,
            limit,
            hold: system.substeps().max(1),
            step: 0,
            input: Input::Hold(0.0),
            roa: None,
        }
    }

    /// With DFKI's region-of-attraction switch (`policy` then the swing-up alone).
    pub fn with_roa_switch(mut self, roa: RoaSwitch) -> Self {
        self.roa = Some(roa);
        self
    }
}

impl crate::realaigym::Controller for ChainAdapter {
    fn name(&self) -> String {
        self.policy.name()
    }
    fn reset(&mut self) {
        self.policy.reset(1);
        self.step = 0;
        self.input = Input::Hold(0.0);
        if let Some(r) = &mut self.roa {
            r.latched = false;
        }
    }
    fn control(&mut self, x: &[f64; 4], _t: f64) -> [f64; 2] {
        let ours = [x[0] - std::f64::consts::PI, x[1], x[2], x[3]];
        let mut obs = [0.0; MAX_STATE];
        self.system.observe(&ours, &mut obs);
        let dim = self.system.state_dim();
        if let Some(r) = &mut self.roa {
            r.latched = r.latched || r.roa.level(&obs[..dim]) < r.factor * r.roa.rho;
            if r.latched {
                self.input = Input::Feedback(r.gain);
            }
        }
        let latched = self.roa.as_ref().is_some_and(|r| r.latched);
        if !latched && self.step.is_multiple_of(self.hold) {
            let mut input = [Input::Hold(0.0)];
            self.policy.act(&[obs], &mut input);
            self.input = input[0];
        }
        self.step += 1;
        let u = match self.input {
            Input::Hold(u) => u,
            Input::Feedback(g) => g.input(&obs[..dim]),
        }
        .clamp(-self.limit, self.limit);
        let mut tau = [0.0; 2];
        tau[self.dfki.actuated()] = u;
        tau
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::chain::ZeroInput;
    use crate::realaigym::Controller as _;

    /// `--switch roa`: the LQR takes over where x'Px < factor * rho and keeps the robot from
    /// then on, whatever the state; a new episode starts with the swing-up again.
    #[test]
    fn the_roa_switch_latches_the_lqr_until_reset() {
        use std::f64::consts::PI;
        let sys = Arc::new(crate::env::system::builtin("acrobot-realaigym").expect("built-in"));
        let plant = ssac::ChainPlant::new(sys.clone()).expect("LQR");
        let roa = plant.roa_estimate(2000).expect("estimate");
        let gain = crate::control::SystemLqr::design(&sys).expect("LQR").gain();
        let dfki = crate::realaigym::System::Acrobot;
        let mut c = ChainAdapter::new(Box::new(ZeroInput), &sys, dfki, 6.0)
            .with_roa_switch(RoaSwitch::new(roa, 1.5, gain));
        // DFKI's convention: upright is q1 = pi.
        let (near, far) = ([PI + 0.01, -0.01, 0.0, 0.0], [0.0, 0.3, 1.0, 0.0]);
        let lqr = |x: &[f64; 4]| {
            let mut o = [0.0; MAX_STATE];
            sys.observe(&[x[0] - PI, x[1], x[2], x[3]], &mut o);
            gain.input(&o[..4]).clamp(-6.0, 6.0)
        };
        c.reset();
        assert_eq!(
            c.control(&far, 0.0),
            [0.0, 0.0],
            "swing-up (zero) in charge"
        );
        let u = c.control(&near, 0.002);
        assert_eq!(u, [0.0, lqr(&near)], "inside: the LQR on the elbow");
        assert!(u[1] != 0.0);
        assert_eq!(c.control(&far, 0.004), [0.0, lqr(&far)], "never hands back");
        c.reset();
        assert_eq!(c.control(&far, 0.0), [0.0, 0.0], "a new episode");
    }
}
