//! The deployable policy of a run directory as plain data ([`Model`]), read from its
//! `model.safetensors` (the networks and their metadata), `run.json` (algorithm, environment)
//! and `config.toml` (torque limit, LQR design, hysteresis thresholds), plus a reference
//! evaluator in plain loops ([`Model::torque`]) in the operation order the generated C uses.

use std::path::Path;

use anyhow::{Context, Result, bail};

use crate::algo::run::RunInfo;
use crate::algo::task::{Algo, EnvKind};
use crate::config::Config;
use crate::control::{Lqr, SystemLqr};
use crate::env::PendulumConfig;
use crate::env::chain::Family;
use crate::env::system::System;
use crate::nn::{Activation, Mlp, Real, TensorStore};

/// `clip((obs - mean) / sqrt(var + EPS), -CLIP, CLIP)`: the on-policy observation normalisation
/// (Stable-Baselines' VecNormalize), with its statistics frozen at the end of training.
pub const NORM_EPS: f64 = 1e-8;
pub const NORM_CLIP: f64 = 10.0;

/// A dense network: `Linear -> act -> ... -> Linear` (identity output).
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    pub sizes: Vec<usize>,
    pub activation: Activation,
    /// Per layer: the weight `[out][in]` row-major and the bias `[out]`.
    pub layers: Vec<(Vec<f32>, Vec<f32>)>,
}

impl Dense {
    fn from_mlp(mlp: &Mlp) -> Self {
        let layers = (0..mlp.n_layers())
            .map(|l| (mlp.weight(l).to_vec(), mlp.bias(l).to_vec()))
            .collect();
        Self {
            sizes: mlp.sizes().to_vec(),
            activation: mlp.activation(),
            layers,
        }
    }

    pub fn input_dim(&self) -> usize {
        self.sizes[0]
    }

    /// The network's output for one input, accumulated `b[j] + sum_i W[j][i] x[i]` from `i = 0`
    /// upwards (the generated C's order).
    pub fn forward<T: Real>(&self, x: &[T]) -> Vec<T> {
        let mut h: Vec<T> = x.to_vec();
        let last = self.layers.len() - 1;
        for (l, (w, b)) in self.layers.iter().enumerate() {
            let n_in = h.len();
            let mut out = vec![T::ZERO; b.len()];
            for (j, o) in out.iter_mut().enumerate() {
                let mut acc = T::from_f64(b[j] as f64);
                for i in 0..n_in {
                    acc += T::from_f64(w[j * n_in + i] as f64) * h[i];
                }
                *o = if l == last {
                    acc
                } else {
                    match self.activation {
                        Activation::Relu => acc.max(T::ZERO),
                        Activation::Tanh => acc.tanh(),
                    }
                };
            }
            h = out;
        }
        h
    }
}

/// How the policy network's output becomes an action in `[-1, 1]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Head {
    /// SAC: the output is `[mu, log_std]`; the deterministic action is `tanh(mu)`.
    TanhOfMean,
    /// TD3: the output is the pre-tanh action; the action is `tanh(output)`.
    Tanh,
    /// PPO, A2C, TRPO: the output is the Gaussian mean; the action is `clip(mean, -1, 1)`.
    Clip,
}

/// SSAC's switch: the gate, the hysteresis, and the LQR that takes over.
#[derive(Clone, Debug, PartialEq)]
pub struct Switch {
    /// G(s) = sigmoid(gate(obs)).
    pub gate: Dense,
    /// The LQR takes over when G > `on` and hands back when G < `off`.
    pub on: f64,
    pub off: f64,
    /// `u = -K (obs - goal)`, on the wrapped observation, at every substep; clipped. One
    /// entry per observation component.
    pub gain: Vec<f64>,
    pub goal: Vec<f64>,
    /// Substep length (s) and substeps per agent step.
    pub dt: f64,
    pub substeps: usize,
}

/// A chain system's observation, as the exported `policy_observe` computes it.
#[derive(Clone, Debug, PartialEq)]
pub struct ChainObservation {
    /// The system's name (`cartpole`, a TOML file's `name`, ...).
    pub system: String,
    /// Names of the state components, in order.
    pub state: Vec<String>,
    /// Per component: an angle, wrapped to [-pi, pi) with a floored modulo (the rest as is).
    pub angles: Vec<bool>,
    /// The input is a force on a cart (N), not a joint torque (N m).
    pub cart: bool,
}

/// Everything the exported controller computes.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    pub algo: Algo,
    pub env: EnvKind,
    /// For a run on a chain system: its observation (`env` is then [`EnvKind::Chain`]).
    pub chain: Option<ChainObservation>,
    pub policy: Dense,
    pub head: Head,
    /// `(mean, var)` of the observation normalisation (on-policy runs that normalised).
    pub obs_norm: Option<(Vec<f64>, Vec<f64>)>,
    /// Torque = `max_torque * action` (N m), clipped to `[-max_torque, max_torque]`.
    pub max_torque: f64,
    pub switch: Option<Switch>,
}

impl Model {
    /// Reads the run directory `dir` (`ssac train --out DIR`).
    pub fn from_run(dir: &Path) -> Result<Self> {
        let info = RunInfo::read(dir)?;
        let algo = Algo::from_name(&info.algo)
            .with_context(|| format!("{}: unknown algo `{}`", dir.display(), info.algo))?;
        let system = crate::algo::task::run_system(dir, &info.env)?;
        let env = EnvKind::from_name(&info.env).unwrap_or(EnvKind::Chain);
        let config = Config::load_run(dir)?;
        let path = dir.join("model.safetensors");
        let store = TensorStore::load(&path).with_context(|| {
            format!(
                "{} has no readable model.safetensors (is the run finished?)",
                dir.display()
            )
        })?;
        Self::from_store(&store, algo, env, &config, system.as_ref())
            .with_context(|| format!("reading {}", path.display()))
    }

    /// The model from the contents of a `model.safetensors` and the run's configuration
    /// (`system`: the run's chain system, for `env` = [`EnvKind::Chain`]).
    pub fn from_store(
        store: &TensorStore,
        algo: Algo,
        env: EnvKind,
        config: &Config,
        system: Option<&System>,
    ) -> Result<Self> {
        if (env == EnvKind::Chain) != system.is_some() {
            bail!("a chain-system run needs its system, and only it has one");
        }
        if let Some(sys) = system {
            // The exported step function holds its output; it has no filter state.
            if let Some(tau) = sys.spec().hold_lowpass
                && tau > 0.0
            {
                bail!(
                    "the run's system filters its held input (hold_lowpass = {tau} s), which the \
                     exported controller does not: export a run without hold_lowpass"
                );
            }
            // One `max_torque` scales the policy's action and clips the LQR's input.
            if sys.hold_limit() != sys.u_max() {
                bail!(
                    "the run's swing-up holds inputs within hold_limit = {} of u_max = {}, which \
                     the exported controller does not separate: export a run without hold_limit",
                    sys.hold_limit(),
                    sys.u_max()
                );
            }
        }
        if let Some(stored) = store.metadata("algo")
            && stored != algo.name()
        {
            bail!(
                "model.safetensors says algo `{stored}`, run.json `{}`",
                algo.name()
            );
        }
        let policy = Dense::from_mlp(&Mlp::from_store(store, "policy")?);
        let (obs_dim, env_name) = match system {
            Some(sys) => (sys.state_dim(), sys.name()),
            None => (env.obs_dim(), env.name()),
        };
        if policy.input_dim() != obs_dim {
            bail!(
                "policy takes {} inputs, the {env_name} observation has {obs_dim}",
                policy.input_dim(),
            );
        }
        let head = match algo {
            Algo::Ssac | Algo::Sac | Algo::SacPaper => Head::TanhOfMean,
            Algo::Td3 => Head::Tanh,
            Algo::Ppo | Algo::A2c | Algo::Trpo => Head::Clip,
        };
        let out = *policy.sizes.last().unwrap_or(&0);
        let expected = if head == Head::TanhOfMean { 2 } else { 1 };
        if out != expected {
            bail!("policy has {out} outputs; {} needs {expected}", algo.name());
        }
        let obs_norm = if store.contains("policy.obs_mean") {
            let mean: Vec<f32> = store.get("policy.obs_mean", &[obs_dim])?;
            let var: Vec<f32> = store.get("policy.obs_var", &[obs_dim])?;
            Some((
                mean.iter().map(|&x| x as f64).collect(),
                var.iter().map(|&x| x as f64).collect(),
            ))
        } else {
            None
        };
        let max_torque = match (env, system) {
            (_, Some(sys)) => sys.u_max(),
            (EnvKind::Pendulum, None) => PendulumConfig::default().max_torque,
            (_, None) => config.env.max_torque,
        };
        let switch = match algo {
            Algo::Ssac => {
                let gate = Dense::from_mlp(&Mlp::from_store(store, "gate")?);
                if gate.input_dim() != obs_dim || gate.sizes.last() != Some(&1) {
                    bail!(
                        "gate has sizes {:?}: expected {obs_dim} inputs, 1 output",
                        gate.sizes
                    );
                }
                Some(match system {
                    Some(sys) => {
                        let lqr = SystemLqr::design(sys)?;
                        let (on, off) = config.ssac_chain.deployed_hysteresis();
                        Switch {
                            gate,
                            on,
                            off,
                            gain: lqr.gain().k[..obs_dim].to_vec(),
                            goal: vec![0.0; obs_dim],
                            dt: sys.dt(),
                            substeps: sys.substeps(),
                        }
                    }
                    None => {
                        let lqr = Lqr::design(&config.env, &config.ssac.deployed_lqr(&config.lqr))?;
                        let (on, off) = config.ssac.deployed_hysteresis();
                        Switch {
                            gate,
                            on,
                            off,
                            gain: lqr.k.to_vec(),
                            goal: lqr.goal.to_vec(),
                            dt: config.env.dt,
                            substeps: config.env.substeps,
                        }
                    }
                })
            }
            _ => None,
        };
        let chain = system.map(|sys| ChainObservation {
            system: sys.name().into(),
            state: sys.state_names(),
            angles: (0..obs_dim).map(|i| sys.is_angle(i)).collect(),
            cart: sys.family() == Family::Cart,
        });
        Ok(Self {
            algo,
            env,
            chain,
            policy,
            head,
            obs_norm,
            max_torque,
            switch,
        })
    }

    pub fn obs_dim(&self) -> usize {
        self.policy.input_dim()
    }

    /// `acrobot`, `pendulum`, or the chain system's name.
    pub fn env_name(&self) -> &str {
        match &self.chain {
            Some(c) => &c.system,
            None => self.env.name(),
        }
    }

    /// The network's input for an observation: normalised in f64 (as training did), then
    /// rounded to `T`.
    pub fn input<T: Real>(&self, obs: &[T]) -> Vec<T> {
        match &self.obs_norm {
            None => obs.to_vec(),
            Some((mean, var)) => obs
                .iter()
                .enumerate()
                .map(|(i, &x)| {
                    let z = (x.to_f64() - mean[i]) / (var[i] + NORM_EPS).sqrt();
                    T::from_f64(z.clamp(-NORM_CLIP, NORM_CLIP))
                })
                .collect(),
        }
    }

    /// The deterministic action in `[-1, 1]`.
    pub fn action<T: Real>(&self, obs: &[T]) -> T {
        let y = self.policy.forward(&self.input(obs));
        match self.head {
            Head::TanhOfMean | Head::Tanh => y[0].tanh(),
            Head::Clip => y[0].max(-T::ONE).min(T::ONE),
        }
    }

    /// The policy's torque (N m): `max_torque * action`, computed in `T`.
    pub fn torque<T: Real>(&self, obs: &[T]) -> T {
        T::from_f64(self.max_torque) * self.action(obs)
    }

    /// SSAC's gate G(s) (None for other algorithms).
    pub fn gate<T: Real>(&self, obs: &[T]) -> Option<T> {
        let s = self.switch.as_ref()?;
        let logit = s.gate.forward(obs)[0];
        Some(T::ONE / (T::ONE + (-logit).exp()))
    }
}
