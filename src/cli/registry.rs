//! Which algorithms exist, their presets, and how each is trained and turned back into a
//! policy from a checkpoint. Adding an algorithm means a variant of [`Algo`] and one arm in
//! each function below; its module keeps everything else.
//! CLI layer (the top): may import every other module.

use anyhow::{Result, bail};

use crate::algo::a2c::A2cConfig;
use crate::algo::onpolicy::OnPolicyActor;
use crate::algo::ppo::PpoConfig;
use crate::algo::run::{Metrics, RunOptions};
use crate::algo::sac::{SacConfig, SacLearner};
use crate::algo::ssac::SsacConfig;
use crate::algo::task::{EnvKind, Task};
use crate::algo::td3::{Td3Config, Td3Learner};
use crate::algo::trpo::TrpoConfig;
use crate::algo::{Actor, ActorPolicy, a2c, offpolicy, ppo, ssac, trpo};
use crate::config::Config;
use crate::control::Policy;
use crate::io::stdout_line;
use crate::nn::TensorStore;
use crate::rng;

pub use crate::algo::task::Algo;

impl Algo {
    /// The preset's number of environment steps.
    pub fn default_steps(self, env: EnvKind, config: &Config) -> Result<usize> {
        Ok(match self {
            Algo::Ssac => {
                require_acrobot(self, env)?;
                ssac_preset(config, env).total_steps
            }
            Algo::Sac | Algo::SacPaper => sac_preset(config, self, env)?.total_steps,
            Algo::Td3 => td3_preset(config, env).total_steps,
            Algo::Ppo => ppo_preset(config, env).total_steps,
            Algo::A2c => a2c_preset(config, env).total_steps,
            Algo::Trpo => trpo_preset(config, env).total_steps,
        })
    }
}

fn require_acrobot(algo: Algo, env: EnvKind) -> Result<()> {
    if env == EnvKind::Pendulum {
        bail!(
            "--algo {} runs on the acrobot and the chain systems (it has no preset for {})",
            algo.name(),
            env.name()
        );
    }
    Ok(())
}

/// The SSAC preset: `[ssac]` on the paper acrobot, `[ssac_chain]` on a chain system.
pub fn ssac_preset(config: &Config, env: EnvKind) -> &SsacConfig {
    match env {
        EnvKind::Chain => &config.ssac_chain,
        EnvKind::Acrobot | EnvKind::Pendulum => &config.ssac,
    }
}

/// The name of [`ssac_preset`]'s section, for messages that name its keys.
pub fn ssac_section(env: EnvKind) -> &'static str {
    match env {
        EnvKind::Chain => "ssac_chain",
        EnvKind::Acrobot | EnvKind::Pendulum => "ssac",
    }
}

/// The SAC preset of an algorithm and environment.
pub fn sac_preset(config: &Config, algo: Algo, env: EnvKind) -> Result<&SacConfig> {
    Ok(match (algo, env) {
        (Algo::Sac, EnvKind::Acrobot | EnvKind::Chain) => &config.sac,
        (Algo::Sac, EnvKind::Pendulum) => &config.sac_pendulum,
        (Algo::SacPaper, _) => {
            require_acrobot(algo, env)?;
            &config.sac_paper
        }
        (Algo::Ssac, _) => &ssac_preset(config, env).sac,
        (Algo::Td3, _) => bail!("--algo td3 has a TD3 preset, not a SAC one"),
        (Algo::Ppo | Algo::A2c | Algo::Trpo, _) => bail!("--algo {} is not SAC", algo.name()),
    })
}

/// The TD3 preset of an environment.
pub fn td3_preset(config: &Config, env: EnvKind) -> &Td3Config {
    match env {
        EnvKind::Acrobot | EnvKind::Chain => &config.td3,
        EnvKind::Pendulum => &config.td3_pendulum,
    }
}

/// The PPO preset of an environment.
pub fn ppo_preset(config: &Config, env: EnvKind) -> &PpoConfig {
    match env {
        EnvKind::Acrobot | EnvKind::Chain => &config.ppo,
        EnvKind::Pendulum => &config.ppo_pendulum,
    }
}

/// The A2C preset of an environment.
pub fn a2c_preset(config: &Config, env: EnvKind) -> &A2cConfig {
    match env {
        EnvKind::Acrobot | EnvKind::Chain => &config.a2c,
        EnvKind::Pendulum => &config.a2c_pendulum,
    }
}

/// The TRPO preset of an environment.
pub fn trpo_preset(config: &Config, env: EnvKind) -> &TrpoConfig {
    match env {
        EnvKind::Acrobot | EnvKind::Chain => &config.trpo,
        EnvKind::Pendulum => &config.trpo_pendulum,
    }
}

/// Trains one run; returns its per-episode metrics. The checkpoint in `opts.out` holds the
/// trained networks afterwards.
pub fn train(
    algo: Algo,
    env: EnvKind,
    config: &Config,
    opts: &RunOptions,
    resume: bool,
) -> Result<Metrics> {
    train_task(algo, &config.task(env), config, opts, resume)
}

/// Trains one run on a chain system (`system`), with the presets' discounts rescaled to its
/// agent step ([`Config::for_agent_step`]).
pub fn train_chain(
    algo: Algo,
    system: std::sync::Arc<crate::env::System>,
    config: &Config,
    opts: &RunOptions,
    resume: bool,
) -> Result<Metrics> {
    let config = config.for_agent_step(system.agent_dt());
    train_task(algo, &Task::chain(system), &config, opts, resume)
}

fn train_task(
    algo: Algo,
    task: &Task,
    config: &Config,
    opts: &RunOptions,
    resume: bool,
) -> Result<Metrics> {
    let env = task.kind;
    let mut init = rng::stream(opts.seed, "network-initialisation");
    match algo {
        Algo::Ssac => {
            require_acrobot(algo, env)?;
            let outcome = ssac::train(task, ssac_preset(config, env), opts, resume)?;
            let g = &outcome.gate_report;
            let _ = stdout_line(&format!(
                "gate: {} labelled LQR rollouts ({} balanced) in {:.2} s, pre-trained in {:.2} s{}; \
                 held-out precision {:.3} recall {:.3} before, {:.3} / {:.3} after",
                g.rollouts,
                g.positives,
                g.generation_seconds,
                g.pretrain_seconds,
                match g.pretrain_retries {
                    0 => String::new(),
                    n => format!(" ({n} fresh pre-trainings after a dead gate)"),
                },
                g.before.precision,
                g.before.recall,
                g.after.precision,
                g.after.recall
            ));
            if outcome.env_steps <= g.data_steps {
                let section = ssac_section(env);
                let _ = stdout_line(&format!(
                    "note: the run's {} environment steps are not more than the gate's \
                     pre-training rollouts ({section}.gate.data_steps = {}, counted in --steps), so SSAC \
                     took no training step and the swing-up policy is the untrained one; give \
                     --steps more than that or lower {section}.gate.data_steps",
                    opts.total_steps, g.data_steps
                ));
            }
            if let Some(s) = &outcome.selection
                && let Some(c) = s.chosen
            {
                let _ = stdout_line(&format!(
                    "policy selection: the policy of step {} of {} candidates ({}/{} \
                     selection episodes balanced, mean return {:.2}) in {:.1} s",
                    c.env_steps,
                    s.candidates.len(),
                    c.balanced,
                    c.episodes,
                    c.mean_return,
                    s.wall_time_s
                ));
            }
            Ok(outcome.metrics)
        }
        Algo::Sac | Algo::SacPaper => {
            let cfg = sac_preset(config, algo, env)?;
            let mut learner = SacLearner::new(task.obs_dim(), 1, cfg, &mut init);
            offpolicy::train_on(task, &mut learner, cfg.schedule(), opts, resume)
        }
        Algo::Td3 => {
            let cfg = td3_preset(config, env);
            let mut learner = Td3Learner::new(task.obs_dim(), 1, cfg, &mut init);
            offpolicy::train_on(task, &mut learner, cfg.schedule(), opts, resume)
        }
        Algo::Ppo => ppo::train(task, ppo_preset(config, env), opts, resume),
        Algo::A2c => a2c::train(task, a2c_preset(config, env), opts, resume),
        Algo::Trpo => trpo::train(task, trpo_preset(config, env), opts, resume),
    }
}

/// The trained, deterministic actor (actions in [-1, 1]) of a non-switched algorithm.
pub fn actor_from_checkpoint(
    algo: Algo,
    env: EnvKind,
    config: &Config,
    store: &TensorStore,
) -> Result<Box<dyn Actor>> {
    actor_with_inputs(algo, env, env.obs_dim(), config, store)
}

/// [`actor_from_checkpoint`] for observations of size `obs_dim` (a chain system's).
pub fn actor_with_inputs(
    algo: Algo,
    env: EnvKind,
    obs_dim: usize,
    config: &Config,
    store: &TensorStore,
) -> Result<Box<dyn Actor>> {
    match algo {
        Algo::Sac | Algo::SacPaper => {
            let cfg = sac_preset(config, algo, env)?;
            let mut learner = SacLearner::new(obs_dim, 1, cfg, &mut rng::seeded(0));
            learner.load_from(store, "sac")?;
            Ok(Box::new(learner.deterministic_policy()))
        }
        Algo::Td3 => {
            let cfg = td3_preset(config, env);
            let mut learner = Td3Learner::new(obs_dim, 1, cfg, &mut rng::seeded(0));
            learner.load_from(store, "td3")?;
            Ok(Box::new(learner.deterministic_actor()))
        }
        Algo::Ssac => bail!("ssac's policy is switched: use acrobot_policy_from_checkpoint"),
        Algo::Ppo | Algo::A2c | Algo::Trpo => Ok(Box::new(OnPolicyActor::from_store(
            store,
            algo.name(),
            obs_dim,
        )?)),
    }
}

/// The trained acrobot policy, as the evaluation runs it.
pub fn acrobot_policy_from_checkpoint(
    algo: Algo,
    config: &Config,
    store: &TensorStore,
) -> Result<Box<dyn Policy>> {
    Ok(match algo {
        Algo::Ssac => Box::new(ssac::policy_from_store(
            store,
            &config.task(EnvKind::Acrobot),
            &config.ssac,
        )?),
        _ => {
            let actor = actor_from_checkpoint(algo, EnvKind::Acrobot, config, store)?;
            Box::new(ActorPolicy::new(actor, config.env.max_torque, algo.name()))
        }
    })
}

/// `model.safetensors`: the networks a user deploys, named for PyTorch.
pub fn export_model(
    policy_store: &mut TensorStore,
    algo: Algo,
    env: EnvKind,
    config: &Config,
    store: &TensorStore,
) -> Result<()> {
    policy_store.set_metadata("algo", algo.name());
    match algo {
        Algo::Ssac => {
            let policy =
                ssac::policy_from_store(store, &config.task(EnvKind::Acrobot), &config.ssac)?;
            policy.swingup.mlp().save_to(policy_store, "policy");
            policy.gate.net.mlp.save_to(policy_store, "gate");
            policy_store.set_metadata("gate", "nn.Sequential of Linear/ReLU; G = sigmoid(output)");
        }
        Algo::Sac | Algo::SacPaper | Algo::Td3 | Algo::Ppo | Algo::A2c | Algo::Trpo => {
            let actor = actor_from_checkpoint(algo, env, config, store)?;
            actor.save_model(policy_store, "policy");
        }
    }
    policy_store.set_metadata(
        "policy",
        "nn.Sequential of Linear/activation layers; see the algorithm's actor for its output",
    );
    Ok(())
}
