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
use crate::env::chain::MAX_STATE;
use crate::env::system::{self, System};
use crate::env::{HoldFilter, Input};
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
            Box::new(ChainActorPolicy::new(
                actor,
                sys.hold_limit(),
                dim,
                algo.name(),
            ))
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
        match Self::open_chain(dir)? {
            Some(run) if run.system.name() == want => Ok(run),
            _ => bail!(
                "{} was trained on {}, not on {want} (train one with `ssac train --env {want}`)",
                dir.display(),
                RunInfo::read(dir)?.env
            ),
        }
    }

    /// The run in `dir` if it trained on a chain system (`None`: the acrobot or the pendulum).
    pub fn open_chain(dir: &Path) -> Result<Option<TrainedRun>> {
        let info = RunInfo::read(dir)?;
        let Some(system) = run_system(dir, &info)? else {
            return Ok(None);
        };
        let algo = Algo::from_name(&info.algo)
            .with_context(|| format!("run.json: unknown algo `{}`", info.algo))?;
        let config = Config::load_run(dir)?;
        let path = crate::algo::run::checkpoint_path(dir);
        let store = TensorStore::load(&path)
            .with_context(|| format!("{} has no readable checkpoint", dir.display()))?;
        Ok(Some(TrainedRun {
            algo,
            config,
            store,
            system,
        }))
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

/// Our model of a DFKI robot seen from the leaderboard's loop: the measured state (DFKI's
/// convention) as our observation (q1 − π, angles wrapped, docs/systems.md), and our input as
/// the loop's torque pair (clipped, on the actuated joint).
#[derive(Clone)]
pub struct DfkiView {
    pub system: Arc<System>,
    pub dfki: crate::realaigym::System,
    pub limit: f64,
}

impl DfkiView {
    pub fn observe(&self, x: &[f64; 4]) -> [f64; MAX_STATE] {
        let mut obs = [0.0; MAX_STATE];
        self.system
            .observe(&[x[0] - std::f64::consts::PI, x[1], x[2], x[3]], &mut obs);
        obs
    }

    /// [`DfkiView::observe`] with the controller's applied input `u` in the observation's
    /// input slot, where the system has one (as training's environment shows it).
    pub fn observe_applied(&self, x: &[f64; 4], u: f64) -> [f64; MAX_STATE] {
        let mut obs = self.observe(x);
        self.system.observe_input(u, &mut obs);
        obs
    }

    pub fn torque(&self, u: f64) -> [f64; 2] {
        let mut tau = [0.0; 2];
        tau[self.dfki.actuated()] = u.clamp(-self.limit, self.limit);
        tau
    }

    /// Controller calls per agent step (the loop calls every 2 ms = one substep).
    fn hold(&self) -> usize {
        self.system.substeps().max(1)
    }
}

/// Our LQR as the balance side of DFKI's SAC-LQR switch (`--switch roa`,
/// [`crate::realaigym::control::RoaSwitch`]): the level `x' P x` of our region-of-attraction
/// estimate, and the system's LQR.
pub struct ChainBalance {
    pub view: DfkiView,
    pub roa: ssac::ChainRoa,
    pub gain: crate::env::Gain,
}

impl crate::realaigym::control::BalanceLaw for ChainBalance {
    fn level(&self, x: &[f64; 4]) -> f64 {
        let obs = self.view.observe(x);
        self.roa.level(&obs[..self.view.system.state_dim()])
    }
    fn torque(&self, x: &[f64; 4]) -> [f64; 2] {
        let obs = self.view.observe(x);
        self.view
            .torque(self.gain.input(&obs[..self.view.system.state_dim()]))
    }
}

/// An SSAC run on the leaderboard's loop with its learned gate and hysteresis evaluated at
/// **every** 2 ms call (`--switch gate-2ms`), not once per agent step: the LQR in charge from
/// the call G rises above `on` to the call it falls below `off`; the swing-up's action is
/// asked every `substeps` calls (and at a hand-back) and held in between.
pub struct GateEveryCall {
    policy: ssac::ChainSwitchedPolicy,
    view: DfkiView,
    step: usize,
    held: f64,
    active: bool,
    /// The system's low-pass on the held swing-up torque (`hold_lowpass`), as in training.
    filter: HoldFilter,
    /// Bumpless hand-over (`--bumpless`): the per-call decay of `offset`, when on.
    bumpless: Option<f64>,
    /// The applied torque minus the LQR's, from the hand-over on, decaying to 0.
    offset: f64,
}

impl GateEveryCall {
    pub fn new(policy: ssac::ChainSwitchedPolicy, view: DfkiView) -> Self {
        let filter = view.system.hold_filter();
        Self {
            policy,
            view,
            step: 0,
            held: 0.0,
            active: false,
            filter,
            bumpless: None,
            offset: 0.0,
        }
    }

    /// A bumpless hand-over (docs/realaigym.md#bumpless): at each hand-over to the LQR the
    /// torque continues from the one applied last, and its difference to the LQR's decays with
    /// time constant `tau` (s; per call `offset *= exp(−dt/τ)`); 0: off, the LQR's torque at
    /// once.
    pub fn with_bumpless(mut self, tau: f64, dt: f64) -> Self {
        self.bumpless = crate::env::system::first_order_gain(tau, dt);
        self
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
        self.filter.set(0.0);
    }
    fn control(&mut self, x: &[f64; 4], _t: f64) -> [f64; 2] {
        let obs = self.view.observe_applied(x, self.filter.value());
        let dim = self.view.system.state_dim();
        let sd = self.policy.swingup_dim();
        let mut o32 = [0.0f32; MAX_STATE];
        crate::env::write_obs(&obs[..sd], &mut o32[..sd]);
        let mut g = [0.0f32];
        self.policy.gate.probabilities(&o32[..dim], &mut g);
        let p = &mut self.policy;
        let was = self.active;
        self.active = ssac::hysteresis(self.active, g[0] as f64, p.on, p.off);
        let limit = self.view.limit;
        let u = if self.active {
            let lqr = p.gain.input(&obs[..dim]).clamp(-limit, limit);
            let u = match self.bumpless {
                Some(k) => {
                    if !was {
                        // The hand-over: continue from the input applied at the last call.
                        self.offset = self.filter.value() - lqr;
                    }
                    let u = (lqr + self.offset).clamp(-limit, limit);
                    self.offset *= 1.0 - k;
                    u
                }
                None => lqr,
            };
            self.filter.feedback(u)
        } else {
            if self.step.is_multiple_of(self.view.hold()) || was {
                let mut a = [0.0f32];
                p.swingup.actions(&o32[..sd], &mut a);
                self.held = p.limit * a[0] as f64;
            }
            self.filter.hold(self.held.clamp(-limit, limit))
        };
        self.step += 1;
        self.view.torque(u)
    }
}

/// A chain-system policy trained on our model of a DFKI robot, as a controller of the
/// leaderboard's loop (`realaigym::sim`, called every 2 ms with the measured state in DFKI's
/// convention, seen through [`DfkiView`]): the policy is asked every `substeps` calls (its
/// agent step: the gate, the hysteresis and the swing-up's held torque), and a feedback law in
/// charge (the LQR) is evaluated at every call, as in training.
pub struct ChainAdapter {
    policy: Box<dyn ChainPolicy + Send>,
    view: DfkiView,
    step: usize,
    input: Input,
    /// The system's low-pass on a held input (`hold_lowpass`), as in training.
    filter: HoldFilter,
}

impl ChainAdapter {
    pub fn new(policy: Box<dyn ChainPolicy + Send>, view: DfkiView) -> Self {
        let filter = view.system.hold_filter();
        Self {
            policy,
            view,
            step: 0,
            input: Input::Hold(0.0),
            filter,
        }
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
        self.filter.set(0.0);
    }
    fn control(&mut self, x: &[f64; 4], _t: f64) -> [f64; 2] {
        let obs = self.view.observe_applied(x, self.filter.value());
        if self.step.is_multiple_of(self.view.hold()) {
            let mut input = [Input::Hold(0.0)];
            self.policy.act(&[obs], &mut input);
            self.input = input[0];
        }
        self.step += 1;
        let limit = self.view.limit;
        self.view.torque(match self.input {
            Input::Hold(u) => self.filter.hold(u.clamp(-limit, limit)),
            Input::Feedback(g) => self.filter.feedback(
                g.input(&obs[..self.view.system.state_dim()])
                    .clamp(-limit, limit),
            ),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::chain::ZeroInput;
    use crate::realaigym::Controller as _;

    /// The DFKI acrobot with the held input's low-pass (0.05 s), and its leaderboard view.
    fn filtered_acrobot() -> (Arc<System>, DfkiView) {
        let sys = crate::env::system::builtin("acrobot-realaigym").expect("built-in");
        let sys = Arc::new(
            sys.with_overrides(&["env.hold_lowpass=0.05".into()])
                .expect("override"),
        );
        let view = DfkiView {
            system: sys.clone(),
            dfki: crate::realaigym::System::Acrobot,
            limit: 6.0,
        };
        (sys, view)
    }

    /// With the system's `hold_lowpass` the leaderboard controller filters the held torque at
    /// every 2 ms call, as training's environment does per substep; from 0 at every reset.
    #[test]
    fn the_adapter_filters_a_held_torque_like_training() {
        struct Constant;
        impl ChainPolicy for Constant {
            fn name(&self) -> String {
                "constant".into()
            }
            fn reset(&mut self, _n: usize) {}
            fn act(&mut self, _obs: &[[f64; MAX_STATE]], inputs: &mut [Input]) {
                inputs.fill(Input::Hold(3.0));
            }
        }
        let (sys, view) = filtered_acrobot();
        let mut env = crate::env::ChainEnv::new(sys.clone());
        env.reset_to(&sys.hanging());
        let mut trained = Vec::new();
        env.step_recorded(Input::Hold(3.0), |_, u| trained.push(u));
        let mut c = ChainAdapter::new(Box::new(Constant), view);
        for _ in 0..2 {
            c.reset();
            for (n, want) in trained.iter().enumerate() {
                let tau = c.control(&[0.0; 4], 0.002 * n as f64);
                assert_eq!(tau, [0.0, *want], "call {n}");
            }
        }
        assert!(trained[0] < 0.2 && trained[24] > 1.0, "{trained:?}");
    }

    /// With `hold_lowpass` the adapter's policy sees, in the observation's input slot, the
    /// input its filter applied at the last 2 ms call (as a fraction of u_max), as training's
    /// environment shows it after a step.
    #[test]
    fn the_adapter_shows_the_policy_the_filtered_input() {
        use std::sync::Mutex;
        struct Recorder(Arc<Mutex<Vec<f64>>>);
        impl ChainPolicy for Recorder {
            fn name(&self) -> String {
                "recorder".into()
            }
            fn reset(&mut self, _n: usize) {}
            fn act(&mut self, obs: &[[f64; MAX_STATE]], inputs: &mut [Input]) {
                if let Ok(mut seen) = self.0.lock() {
                    seen.push(obs[0][4]);
                }
                inputs.fill(Input::Hold(3.0));
            }
        }
        let (sys, view) = filtered_acrobot();
        let seen = Arc::new(Mutex::new(Vec::new()));
        let mut c = ChainAdapter::new(Box::new(Recorder(seen.clone())), view);
        let mut env = crate::env::ChainEnv::new(sys.clone());
        env.reset_to(&sys.hanging());
        let mut want = vec![env.obs()[4]];
        c.reset();
        let hold = sys.substeps();
        for n in 0..3 * hold {
            c.control(&[0.0; 4], 0.002 * n as f64);
            if n % hold == hold - 1 {
                want.push(env.step(Input::Hold(3.0)).obs[4]);
            }
        }
        want.pop();
        let seen = seen.lock().expect("lock").clone();
        assert_eq!(seen, want);
        assert!(
            seen[0] == 0.0 && seen[1] > 0.1 && seen[2] > seen[1],
            "{seen:?}"
        );
    }

    /// `--bumpless`: at the hand-over the torque continues from the one applied last (0 at
    /// the first call), and its difference to the LQR's decays by exp(−dt/τ) per call;
    /// without it the LQR's torque applies at once. A reset starts afresh.
    #[test]
    fn a_bumpless_hand_over_continues_from_the_last_torque() {
        use crate::nn::{Activation, Mlp};
        let sys = Arc::new(crate::env::system::builtin("acrobot-realaigym").expect("built-in"));
        let view = DfkiView {
            system: sys.clone(),
            dfki: crate::realaigym::System::Acrobot,
            limit: 6.0,
        };
        let gain = crate::control::SystemLqr::design(&sys).expect("LQR").gain();
        let switched = || {
            let cfg = ssac::SsacConfig::chain();
            let mut rng = crate::rng::seeded(1);
            let gate = ssac::gate::Gate::with_inputs(&cfg.gate, 4, &mut rng);
            let actor = Mlp::new(&[4, 8, 2], Activation::Relu, &mut rng);
            let mut p = ssac::ChainSwitchedPolicy::new(
                gate,
                crate::algo::sac::DeterministicPolicy::of_mean(actor, 1),
                gain,
                6.0,
                &cfg,
            );
            // Any G hands over at the first call and never back.
            (p.on, p.off) = (-1.0, -2.0);
            p
        };
        let lqr = |x: &[f64; 4]| {
            let mut o = [0.0; MAX_STATE];
            sys.observe(&[x[0] - std::f64::consts::PI, x[1], x[2], x[3]], &mut o);
            gain.input(&o[..4]).clamp(-6.0, 6.0)
        };
        let states = [
            [std::f64::consts::PI + 0.05, -0.02, 0.1, 0.0],
            [std::f64::consts::PI + 0.04, -0.02, 0.1, 0.05],
            [std::f64::consts::PI + 0.03, -0.01, 0.0, 0.05],
        ];
        let tau = 0.05;
        let decay = (-0.002f64 / tau).exp();
        let mut plain = GateEveryCall::new(switched(), view.clone());
        let mut smooth = GateEveryCall::new(switched(), view.clone()).with_bumpless(tau, 0.002);
        for _ in 0..2 {
            plain.reset();
            smooth.reset();
            let e0 = -lqr(&states[0]);
            assert!(e0.abs() > 0.1, "{e0}");
            for (n, x) in states.iter().enumerate() {
                assert_eq!(plain.control(x, 0.0)[1], lqr(x), "call {n}");
                let u = smooth.control(x, 0.0)[1];
                let want = lqr(x) + e0 * decay.powi(n as i32);
                assert!((u - want).abs() < 1e-12, "call {n}: {u} vs {want}");
            }
        }
    }

    /// `--switch roa`: the LQR takes over where x'Px < factor * rho and keeps the robot from
    /// then on, whatever the state; a new episode starts with the swing-up again.
    #[test]
    fn the_roa_switch_latches_the_lqr_until_reset() {
        use std::f64::consts::PI;
        let sys = Arc::new(crate::env::system::builtin("acrobot-realaigym").expect("built-in"));
        let plant = ssac::ChainPlant::new(sys.clone()).expect("LQR");
        let roa = plant.roa_estimate(2000).expect("estimate");
        let gain = crate::control::SystemLqr::design(&sys).expect("LQR").gain();
        let view = DfkiView {
            system: sys.clone(),
            dfki: crate::realaigym::System::Acrobot,
            limit: 6.0,
        };
        let rho = roa.rho;
        let balance = ChainBalance {
            view: view.clone(),
            roa,
            gain,
        };
        let swing = Box::new(ChainAdapter::new(Box::new(ZeroInput), view));
        let mut c = crate::realaigym::control::RoaSwitch::new(swing, balance, rho, 1.5);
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
