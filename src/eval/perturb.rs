//! Robustness of a controller on the paper's acrobot (`ssac robustness`, docs/evaluation.md#robustness):
//! perturbation families — a wrong model, noisy position and velocity measurements, torque
//! noise, a first-order motor, a measurement delay, torque pulses — each as the success
//! fraction T(s) over the fixed evaluation states against the level of the perturbation.
//! Eval layer: imports `control`, `env` and ground.
//!
//! The plant is integrated substep by substep here (the scalar acrobot of `env::acrobot`), so
//! that a perturbation can act where it acts on a robot: the controller sees only the measured
//! state (delayed, noisy) — the learned policy once per agent step, the LQR at every substep —
//! and the torque it commands reaches the plant through the motor (lag, noise, pulses). The
//! controller and its LQR are always the nominal ones; only the plant is perturbed.

use std::f64::consts::PI;

use rand::Rng as _;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::criterion::Criterion;
use super::linspace;
use crate::control::Policy;
use crate::env::Command;
use crate::env::acrobot::{AcrobotConfig, observe, substep};
use crate::rng::{self, Rng};

/// One perturbation family: what it changes, in which unit, over which levels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Family {
    /// `model:m1`, ..., `position_noise`, `velocity_noise`, `torque_noise`, `motor`, `delay`,
    /// `pulse`.
    pub name: String,
    /// What a level means, with its unit.
    pub unit: String,
    pub levels: Vec<f64>,
    /// The level of the family's balance map.
    pub map_level: f64,
    /// Whether the family draws random numbers (then it is run once per seed).
    pub stochastic: bool,
}

/// The model parameters a mismatch can change.
pub const MODEL_PARAMETERS: [&str; 8] = ["m1", "m2", "l1", "l2", "lc1", "lc2", "i1", "i2"];

/// The default families and their levels (docs/evaluation.md#robustness).
pub fn default_families() -> Vec<Family> {
    let model = [0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.2];
    let mut out: Vec<Family> = MODEL_PARAMETERS
        .iter()
        .map(|p| Family {
            name: format!("model:{p}"),
            unit: format!("plant {p} / nominal {p}"),
            levels: model.to_vec(),
            map_level: 1.1,
            stochastic: false,
        })
        .collect();
    let f = |name: &str, unit: &str, levels: &[f64], map_level: f64, stochastic: bool| Family {
        name: name.into(),
        unit: unit.into(),
        levels: levels.to_vec(),
        map_level,
        stochastic,
    };
    out.extend([
        f(
            "position_noise",
            "std of the measured angles (rad)",
            &[0.0, 0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05],
            0.002,
            true,
        ),
        f(
            "velocity_noise",
            "std of the measured rates (rad/s)",
            &[0.0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5],
            0.02,
            true,
        ),
        f(
            "torque_noise",
            "std of the torque added at every substep (N m)",
            &[0.0, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0],
            1.0,
            true,
        ),
        f(
            "motor",
            "time constant of a first-order motor (s)",
            &[0.0, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1],
            0.01,
            false,
        ),
        f(
            "delay",
            "measurement delay (s, whole substeps)",
            &[0.0, 0.01, 0.02, 0.03, 0.05, 0.1],
            0.01,
            false,
        ),
        f(
            "pulse",
            "a 0.1 s torque pulse of this size at a random time (N m)",
            &[0.0, 5.0, 10.0, 25.0, 50.0, 100.0],
            25.0,
            true,
        ),
    ]);
    out
}

/// One perturbation at one level, as the rollout applies it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Perturbation {
    /// `(parameter, factor)`: the plant's parameter is `factor` times the nominal one.
    pub model: Option<(String, f64)>,
    pub position_noise: f64,
    pub velocity_noise: f64,
    pub torque_noise: f64,
    /// Motor time constant (s); 0 is an ideal motor.
    pub motor_tau: f64,
    /// Measurement delay in substeps.
    pub delay: usize,
    /// Size of the one torque pulse per episode (N m).
    pub pulse: f64,
}

/// Duration of a torque pulse (s).
pub const PULSE_DURATION: f64 = 0.1;

impl Perturbation {
    /// The perturbation `family` describes at `level`, for a plant with substep `dt`.
    pub fn of(family: &str, level: f64, dt: f64) -> Result<Perturbation, String> {
        let mut p = Perturbation::default();
        if !(level.is_finite() && level >= 0.0) {
            return Err(format!(
                "{family}: level {level}, expected a finite value >= 0"
            ));
        }
        match family {
            "position_noise" => p.position_noise = level,
            "velocity_noise" => p.velocity_noise = level,
            "torque_noise" => p.torque_noise = level,
            "motor" => p.motor_tau = level,
            "delay" => p.delay = (level / dt).round() as usize,
            "pulse" => p.pulse = level,
            name => match name.strip_prefix("model:") {
                Some(param) if MODEL_PARAMETERS.contains(&param) => {
                    if level <= 0.0 {
                        return Err(format!("{family}: factor {level}, expected > 0"));
                    }
                    p.model = Some((param.to_string(), level));
                }
                _ => {
                    return Err(format!(
                        "unknown perturbation family `{family}`: expected model:PARAM (PARAM one \
                         of {}), position_noise, velocity_noise, torque_noise, motor, delay or \
                         pulse",
                        MODEL_PARAMETERS.join(", ")
                    ));
                }
            },
        }
        Ok(p)
    }

    /// The plant: the nominal model with the mismatch applied.
    pub fn plant(&self, nominal: &AcrobotConfig) -> Result<AcrobotConfig, String> {
        let mut c = nominal.clone();
        if let Some((param, factor)) = &self.model {
            let field = match param.as_str() {
                "m1" => &mut c.m1,
                "m2" => &mut c.m2,
                "l1" => &mut c.l1,
                "l2" => &mut c.l2,
                "lc1" => &mut c.lc1,
                "lc2" => &mut c.lc2,
                "i1" => &mut c.i1,
                "i2" => &mut c.i2,
                other => return Err(format!("model:{other}: not a model parameter")),
            };
            *field *= factor;
        }
        c.validate()?;
        Ok(c)
    }
}

/// Success and return of one batch of perturbed episodes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// Fraction of episodes satisfying T(s) (judged on the true states).
    pub success: f64,
    /// Mean episode return (the paper's reward on the true states).
    pub mean_return: f64,
}

/// Runs one episode from each of `inits` on the plant `nominal` perturbed by `p`, with the
/// controller `policy` (nominal), drawing the perturbation's random numbers from `rng`.
/// Returns the per-episode balanced flags and returns.
pub fn run_perturbed(
    policy: &mut dyn Policy,
    nominal: &AcrobotConfig,
    criterion: &Criterion,
    inits: &[[f64; 4]],
    p: &Perturbation,
    rng: &mut Rng,
) -> Result<(Vec<bool>, Vec<f64>), String> {
    let plant = p.plant(nominal)?;
    let coeffs = plant.coeffs();
    let n = inits.len();
    let (dt, substeps, steps) = (plant.dt, plant.substeps, plant.episode_steps);
    let limit = nominal.max_torque;
    let total = steps * substeps;
    let pulse_len = ((PULSE_DURATION / dt).round() as usize).clamp(1, total.max(1));
    let noise = |sd: f64| Normal::new(0.0, sd.max(f64::MIN_POSITIVE)).map_err(|e| e.to_string());
    let (pos_noise, vel_noise, tq_noise) = (
        noise(p.position_noise)?,
        noise(p.velocity_noise)?,
        noise(p.torque_noise)?,
    );
    let motor = if p.motor_tau > 0.0 {
        1.0 - (-dt / p.motor_tau).exp()
    } else {
        1.0
    };
    // Per environment: state, past states (for the delay), applied torque, pulse.
    let mut states: Vec<[f64; 4]> = inits.to_vec();
    let mut history: Vec<std::collections::VecDeque<[f64; 4]>> = inits
        .iter()
        .map(|s| std::iter::repeat_n(*s, p.delay + 1).collect())
        .collect();
    let mut applied = vec![0.0f64; n];
    let pulses: Vec<(usize, f64)> = (0..n)
        .map(|_| {
            let start = rng.random_range(0..=total - pulse_len);
            let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            (start, sign * p.pulse)
        })
        .collect();
    let measure = |s: &[f64; 4], rng: &mut Rng| -> [f64; 4] {
        let mut m = *s;
        if p.position_noise > 0.0 {
            m[0] += pos_noise.sample(rng);
            m[1] += pos_noise.sample(rng);
        }
        if p.velocity_noise > 0.0 {
            m[2] += vel_noise.sample(rng);
            m[3] += vel_noise.sample(rng);
        }
        observe(&m)
    };
    policy.reset(n);
    let mut commands = vec![Command::Hold(0.0); n];
    let mut observed = vec![[0.0; 4]; n];
    let mut true_obs: Vec<Vec<[f64; 4]>> = vec![Vec::with_capacity(steps); n];
    let mut returns = vec![0.0; n];
    for step in 0..steps {
        for j in 0..n {
            let delayed = history[j][0];
            observed[j] = measure(&delayed, rng);
        }
        policy.act(&observed, &mut commands);
        for j in 0..n {
            for k in 0..substeps {
                let t = step * substeps + k;
                let commanded = match commands[j] {
                    Command::Hold(tau) => tau,
                    Command::Feedback(f) => {
                        let delayed = history[j][0];
                        f.torque(&measure(&delayed, rng))
                    }
                }
                .clamp(-limit, limit);
                applied[j] += motor * (commanded - applied[j]);
                let mut tau = applied[j];
                if p.torque_noise > 0.0 {
                    tau += tq_noise.sample(rng);
                }
                let (start, size) = pulses[j];
                if (start..start + pulse_len).contains(&t) {
                    tau += size;
                }
                substep(&coeffs, plant.integrator, &mut states[j], tau);
                history[j].push_back(states[j]);
                history[j].pop_front();
            }
            let o = observe(&states[j]);
            returns[j] += crate::env::acrobot::reward(&coeffs, &states[j]);
            true_obs[j].push(o);
        }
    }
    let balanced = true_obs
        .iter()
        .map(|o| o.iter().all(|x| x.iter().all(|v| v.is_finite())) && criterion.is_balanced(o))
        .collect();
    Ok((balanced, returns))
}

/// [`run_perturbed`] summarised.
pub fn outcome(balanced: &[bool], returns: &[f64]) -> Outcome {
    let n = balanced.len().max(1) as f64;
    Outcome {
        success: balanced.iter().filter(|&&b| b).count() as f64 / n,
        mean_return: returns.iter().sum::<f64>() / n,
    }
}

/// The balance-map grid (docs/evaluation.md#balance-map) as initial states, `th1` major.
pub fn map_states(points: usize) -> (Vec<f64>, Vec<f64>, Vec<[f64; 4]>) {
    let th1 = linspace(0.0, 2.0 * PI, points);
    let th2 = linspace(-PI, PI, points);
    let inits = th1
        .iter()
        .flat_map(|&a| th2.iter().map(move |&b| [a, b, 0.0, 0.0]))
        .collect();
    (th1, th2, inits)
}

/// The seed of one family's level: runs are reproducible one by one.
pub fn level_rng(seed: u64, family: &str, level: usize) -> Rng {
    rng::stream(seed, &format!("robustness/{family}/{level}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{EnergyConfig, EnergySwingUp, FeedbackOnly, Lqr, LqrConfig};
    use crate::eval::{EvalConfig, run_episodes};

    fn energy(env: &AcrobotConfig) -> EnergySwingUp {
        let lqr = Lqr::design(env, &LqrConfig::default()).expect("LQR");
        EnergySwingUp::new(&lqr, env, &EnergyConfig::default())
    }

    /// Without a perturbation the substep loop here is the environment's: the same flags and
    /// returns as the evaluation's batched rollout (to rounding: libm vs SIMD sin/cos).
    #[test]
    fn no_perturbation_is_the_nominal_evaluation() {
        let env = AcrobotConfig::default();
        let criterion = Criterion::default();
        let inits = EvalConfig::default().initial_states(&env);
        let mut policy = energy(&env);
        let reference = run_episodes(&mut policy, &env, &inits, env.episode_steps);
        for family in [
            "position_noise",
            "torque_noise",
            "motor",
            "delay",
            "pulse",
            "model:m2",
        ] {
            let level = if family.starts_with("model") {
                1.0
            } else {
                0.0
            };
            let p = Perturbation::of(family, level, env.dt).expect("family");
            let (flags, returns) = run_perturbed(
                &mut policy,
                &env,
                &criterion,
                &inits,
                &p,
                &mut rng::seeded(1),
            )
            .expect("runs");
            for (k, e) in reference.iter().enumerate() {
                assert_eq!(
                    flags[k],
                    criterion.is_balanced(&e.observations),
                    "{family} {k}"
                );
                let r = e.episode_return();
                assert!(
                    (returns[k] - r).abs() < 1e-6 * r.abs().max(1.0),
                    "{family} {k}"
                );
            }
        }
    }

    #[test]
    fn perturbations_hurt_and_are_reproducible() {
        let env = AcrobotConfig::default();
        let criterion = Criterion::default();
        let inits: Vec<[f64; 4]> = (0..20)
            .map(|k| [1.5 + 0.005 * k as f64, 0.0, 0.0, 0.0])
            .collect();
        let lqr = Lqr::design(&env, &LqrConfig::default()).expect("LQR");
        let mut policy = FeedbackOnly(lqr.feedback());
        let mut run = |family: &str, level: f64, seed: u64| {
            let p = Perturbation::of(family, level, env.dt).expect("family");
            run_perturbed(
                &mut policy,
                &env,
                &criterion,
                &inits,
                &p,
                &mut rng::seeded(seed),
            )
            .expect("runs")
        };
        let (nominal, _) = run("torque_noise", 0.0, 0);
        assert!(nominal.iter().all(|&b| b), "the LQR balances near the top");
        // The LQR's gains (|K| ~ 1,700 N m/rad) amplify measurement noise and a 10 ms delay
        // destabilises its -138 rad/s mode: both must show.
        for (family, level) in [
            ("torque_noise", 10.0),
            ("position_noise", 0.05),
            ("delay", 0.05),
        ] {
            let (flags, _) = run(family, level, 0);
            assert!(
                flags.iter().filter(|&&b| b).count() < 10,
                "{family} {level}: {flags:?}"
            );
        }
        assert_eq!(
            run("position_noise", 0.002, 7),
            run("position_noise", 0.002, 7)
        );
        assert_ne!(run("pulse", 50.0, 7).1, run("pulse", 50.0, 8).1);
    }

    #[test]
    fn families_parse_and_refuse_what_they_do_not_know() {
        let dt = 0.01;
        assert_eq!(Perturbation::of("delay", 0.03, dt).unwrap().delay, 3);
        let m = Perturbation::of("model:lc2", 1.1, dt).unwrap();
        let plant = m.plant(&AcrobotConfig::default()).unwrap();
        assert!((plant.lc2 - 0.55).abs() < 1e-12 && plant.lc1 == 0.5);
        assert!(
            Perturbation::of("model:g", 1.1, dt)
                .unwrap_err()
                .contains("unknown")
        );
        assert!(
            Perturbation::of("wind", 1.0, dt)
                .unwrap_err()
                .contains("unknown")
        );
        assert!(Perturbation::of("pulse", -1.0, dt).is_err());
        for f in default_families() {
            for l in &f.levels {
                Perturbation::of(&f.name, *l, dt).expect("every default level parses");
            }
        }
    }
}
