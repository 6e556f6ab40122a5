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
use crate::env::acrobot::{AcrobotConfig, observe, substep};
use crate::env::chain::MAX_STATE;
use crate::env::system::first_order_gain;
use crate::env::{Command, HoldFilter, Input, System};
use crate::eval::chain::ChainPolicy;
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

/// One model-mismatch family per parameter: the plant's value over the nominal, 0.8 to 1.2.
fn model_families<S: AsRef<str>>(params: &[S]) -> Vec<Family> {
    params
        .iter()
        .map(|p| {
            let p = p.as_ref();
            Family {
                name: format!("model:{p}"),
                unit: format!("plant {p} / nominal {p}"),
                levels: vec![0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.2],
                map_level: 1.1,
                stochastic: false,
            }
        })
        .collect()
}

/// The default families and their levels (docs/evaluation.md#robustness).
pub fn default_families() -> Vec<Family> {
    let mut out = model_families(&MODEL_PARAMETERS);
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

    /// [`Perturbation::of`] for a chain system: any `model:PARAM` is accepted here (the
    /// system's plant checks that it has the parameter).
    pub fn of_chain(family: &str, level: f64, dt: f64) -> Result<Perturbation, String> {
        match family.strip_prefix("model:") {
            Some(param) => {
                if !(level.is_finite() && level > 0.0) {
                    return Err(format!("{family}: factor {level}, expected > 0"));
                }
                Ok(Perturbation {
                    model: Some((param.to_string(), level)),
                    ..Perturbation::default()
                })
            }
            None => Perturbation::of(family, level, dt),
        }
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
    let motor = first_order_gain(p.motor_tau, dt).unwrap_or(1.0);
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

// ---------------------------------------------------------------------------------------------
// The chain systems (`ssac robustness --env NAME`)
// ---------------------------------------------------------------------------------------------

/// The families of a chain system: a mismatch of every link's mass, length and centre of mass
/// (and the cart's mass), and the noise, motor, delay and pulse families of the acrobot, with
/// torque noise and pulses as fractions of the system's input limit `u_max`. Run from the
/// balance map's grid (the LQR cannot swing up, so its success from hanging down is 0).
pub fn chain_families(sys: &System) -> Vec<Family> {
    let links = sys.chain().links;
    let mut params: Vec<String> = Vec::new();
    for i in 1..=links {
        params.extend([format!("m{i}"), format!("l{i}"), format!("lc{i}")]);
    }
    if sys.family() == crate::env::chain::Family::Cart {
        params.push("m_cart".into());
    }
    let mut out = model_families(&params);
    for f in default_families() {
        if f.name.starts_with("model:") {
            continue;
        }
        let (unit, levels, map_level) = match f.name.as_str() {
            "torque_noise" => (
                "std of the input added at every substep (x u_max)".to_string(),
                vec![0.0, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5],
                0.05,
            ),
            "pulse" => (
                "a 0.1 s input pulse of this size at a random time (x u_max)".to_string(),
                vec![0.0, 0.25, 0.5, 1.0, 2.0, 4.0],
                1.0,
            ),
            "position_noise" => (
                "std of the measured positions (rad; m for the cart)".to_string(),
                f.levels.clone(),
                f.map_level,
            ),
            _ => (f.unit.clone(), f.levels.clone(), f.map_level),
        };
        out.push(Family {
            unit,
            levels,
            map_level,
            ..f
        });
    }
    out
}

/// A chain system's plant under a model mismatch `(parameter, factor)` (`m2`, `lc1`,
/// `m_cart`, ...).
fn chain_plant(sys: &System, model: &Option<(String, f64)>) -> Result<System, String> {
    let Some((param, factor)) = model else {
        return Ok(sys.clone());
    };
    let mut spec = sys.spec().clone();
    let index = |p: &str, prefix: &str| -> Option<usize> {
        p.strip_prefix(prefix)?
            .parse::<usize>()
            .ok()?
            .checked_sub(1)
    };
    let field: Option<&mut f64> = if param == "m_cart" {
        spec.m_cart.as_mut()
    } else if let Some(i) = index(param, "lc") {
        spec.lc.get_mut(i)
    } else if let Some(i) = index(param, "m") {
        spec.m.get_mut(i)
    } else if let Some(i) = index(param, "l") {
        spec.l.get_mut(i)
    } else {
        None
    };
    let Some(field) = field else {
        return Err(format!("model:{param}: not a parameter of {}", sys.name()));
    };
    *field *= factor;
    System::new(spec)
}

/// A chain system under one [`Perturbation`], stepped one agent step at a time: the loop of
/// [`run_perturbed_chain`] (the robustness evaluation) and of SSAC's perturbed training
/// (`ssac_chain.perturb`, docs/systems.md#perturbed-training). A controller sees only
/// [`PerturbedChain::measure`] (the state `delay` substeps back, plus noise on positions and
/// velocities); the input it commands reaches the plant through the first-order motor, with
/// torque noise and the episode's one pulse added.
#[derive(Clone, Debug)]
pub struct PerturbedChain {
    plant: System,
    p: Perturbation,
    /// The nominal system's input limit.
    limit: f64,
    pos_noise: Normal<f64>,
    vel_noise: Normal<f64>,
    u_noise: Normal<f64>,
    /// Motor: the applied input moves this fraction of the way to the command per substep.
    motor: f64,
    pulse_len: usize,
    state: [f64; MAX_STATE],
    history: std::collections::VecDeque<[f64; MAX_STATE]>,
    /// The controller's low-pass on a held input (`hold_lowpass`), before the motor.
    filter: HoldFilter,
    applied: f64,
    pulse_start: usize,
    pulse: f64,
    /// Substeps since the reset.
    t: usize,
}

impl PerturbedChain {
    /// The nominal system `sys` under `p` (its model mismatch applied to the plant).
    pub fn new(sys: &System, p: &Perturbation) -> Result<Self, String> {
        let plant = chain_plant(sys, &p.model)?;
        let dt = plant.dt();
        let total = plant.episode_steps() * plant.substeps();
        let limit = sys.u_max();
        let noise =
            |sd: f64| Normal::new(0.0, sd.max(f64::MIN_POSITIVE)).map_err(|e| e.to_string());
        Ok(PerturbedChain {
            pos_noise: noise(p.position_noise)?,
            vel_noise: noise(p.velocity_noise)?,
            u_noise: noise(p.torque_noise * limit)?,
            motor: first_order_gain(p.motor_tau, dt).unwrap_or(1.0),
            pulse_len: ((PULSE_DURATION / dt).round() as usize).clamp(1, total.max(1)),
            state: [0.0; MAX_STATE],
            history: std::iter::repeat_n([0.0; MAX_STATE], p.delay + 1).collect(),
            filter: sys.hold_filter(),
            applied: 0.0,
            pulse_start: 0,
            pulse: 0.0,
            t: 0,
            limit,
            p: p.clone(),
            plant,
        })
    }

    /// The (perturbed) plant.
    pub fn plant(&self) -> &System {
        &self.plant
    }

    /// Starts an episode from `init`: an empty motor, a history of `init`, and the time and
    /// sign of the episode's pulse (two draws from `rng`).
    pub fn reset(&mut self, init: &[f64], rng: &mut Rng) {
        let dim = self.plant.state_dim();
        self.state = [0.0; MAX_STATE];
        self.state[..dim].copy_from_slice(&init[..dim]);
        for h in self.history.iter_mut() {
            *h = self.state;
        }
        let total = self.plant.episode_steps() * self.plant.substeps();
        self.pulse_start = rng.random_range(0..=total - self.pulse_len);
        self.pulse = if rng.random_bool(0.5) { 1.0 } else { -1.0 } * self.p.pulse * self.limit;
        self.filter.set(0.0);
        self.applied = 0.0;
        self.t = 0;
    }

    /// The measured observation: the delayed state plus noise (one draw per component whose
    /// noise is on, positions first), and the controller's own filtered input in the input
    /// slot where the system has one (known exactly, not measured).
    pub fn measure(&self, rng: &mut Rng) -> [f64; MAX_STATE] {
        let mut obs = self.measure_state(rng);
        self.plant.observe_input(self.filter.value(), &mut obs);
        obs
    }

    /// [`PerturbedChain::measure`] without the input slot: what a feedback law reads at every
    /// substep.
    fn measure_state(&self, rng: &mut Rng) -> [f64; MAX_STATE] {
        let dim = self.plant.state_dim();
        let coords = dim / 2;
        let mut m = self.history[0];
        for (i, x) in m.iter_mut().enumerate().take(dim) {
            let (sd, level) = if i < coords {
                (&self.pos_noise, self.p.position_noise)
            } else {
                (&self.vel_noise, self.p.velocity_noise)
            };
            if level > 0.0 {
                *x += sd.sample(rng);
            }
        }
        let mut obs = [0.0; MAX_STATE];
        self.plant.observe(&m, &mut obs);
        obs
    }

    /// One agent step under `input`, chosen on the measurement `first`; a feedback law is
    /// re-evaluated on a fresh measurement at every later substep. Returns the mean commanded
    /// (clipped) input.
    pub fn step(&mut self, input: Input, first: &[f64; MAX_STATE], rng: &mut Rng) -> f64 {
        let dim = self.plant.state_dim();
        let substeps = self.plant.substeps();
        let lim = self.limit;
        let mut sum = 0.0;
        for k in 0..substeps {
            let commanded = match input {
                Input::Hold(u) => self.filter.hold(u.clamp(-lim, lim)),
                Input::Feedback(g) => {
                    // The first substep's measurement is the one the input was chosen on.
                    let m = if k == 0 {
                        *first
                    } else {
                        self.measure_state(rng)
                    };
                    self.filter.feedback(g.input(&m[..dim]).clamp(-lim, lim))
                }
            };
            sum += commanded;
            self.applied += self.motor * (commanded - self.applied);
            let mut u = self.applied;
            if self.p.torque_noise > 0.0 {
                u += self.u_noise.sample(rng);
            }
            if (self.pulse_start..self.pulse_start + self.pulse_len).contains(&self.t) {
                u += self.pulse;
            }
            self.plant.chain().substep(
                self.plant.integrator(),
                self.plant.dt(),
                &mut self.state,
                u,
            );
            self.history.push_back(self.state);
            self.history.pop_front();
            self.t += 1;
        }
        sum / substeps as f64
    }

    /// Agent steps since the reset.
    pub fn steps(&self) -> usize {
        self.t / self.plant.substeps()
    }

    /// The true (never-wrapped) state.
    pub fn state(&self) -> &[f64] {
        &self.state[..self.plant.state_dim()]
    }

    /// The true observation.
    pub fn obs(&self) -> [f64; MAX_STATE] {
        let mut o = [0.0; MAX_STATE];
        self.plant.observe(&self.state, &mut o);
        o
    }

    /// The episode ends as a failure: a cart off its rail, or a state that is not finite.
    pub fn failed(&self) -> bool {
        self.plant.off_rail(&self.state) || self.state().iter().any(|x| !x.is_finite())
    }
}

/// [`run_perturbed`] for a chain system under `policy` (designed on the nominal model; the
/// LQR alone is [`crate::eval::chain::LqrOnly`]). The policy decides once per agent step from
/// the measured observation (delayed, noisy); a feedback law in charge is re-evaluated on a
/// fresh measurement at every substep, as in training. A cart that leaves its rail ends its
/// episode as a failure.
pub fn run_perturbed_chain(
    sys: &System,
    policy: &mut dyn ChainPolicy,
    inits: &[Vec<f64>],
    p: &Perturbation,
    rng: &mut Rng,
) -> Result<(Vec<bool>, Vec<f64>), String> {
    let mut world = PerturbedChain::new(sys, p)?;
    let (dim, steps) = (sys.state_dim(), world.plant().episode_steps());
    let mut flags = Vec::with_capacity(inits.len());
    let mut returns = Vec::with_capacity(inits.len());
    let mut input = [Input::Hold(0.0)];
    for init in inits {
        world.reset(init, rng);
        let (mut ret, mut failed) = (0.0, false);
        let mut observations: Vec<Vec<f64>> = Vec::with_capacity(steps);
        policy.reset(1);
        for _ in 0..steps {
            let measured = world.measure(rng);
            policy.act(&[measured], &mut input);
            world.step(input[0], &measured, rng);
            observations.push(world.obs()[..dim].to_vec());
            ret += world.plant().reward(world.state());
            if world.failed() {
                failed = true;
                break;
            }
        }
        flags.push(!failed && world.plant().is_balanced(&observations));
        returns.push(ret);
    }
    Ok((flags, returns))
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

    /// A chain system without perturbation: the balance map's own flags (the same scalar
    /// `ChainEnv` physics as `ssac balance-map --env NAME`).
    #[test]
    fn chain_without_perturbation_is_the_balance_map() {
        use crate::env::system::builtin;
        use crate::eval::chain::{LqrOnly, balance_map, map_starts};
        for name in ["cartpole", "pendubot-realaigym"] {
            let sys = std::sync::Arc::new(builtin(name).expect("built-in"));
            let mut lqr = LqrOnly::design(&sys).expect("LQR");
            let map = balance_map(&sys, &mut lqr, 9);
            let (_, _, inits) = map_starts(&sys, 9);
            let p = Perturbation::of_chain("delay", 0.0, sys.dt()).expect("family");
            let (flags, _) =
                run_perturbed_chain(&sys, &mut lqr, &inits, &p, &mut rng::seeded(0)).expect("runs");
            let expected: Vec<bool> = map.balanced.concat();
            assert_eq!(flags, expected, "{name}");
            assert!(
                flags.iter().any(|&b| b),
                "{name}: the LQR balances some cells"
            );
            // A mismatch the plant does not have is refused; one it has changes the plant.
            let bad = Perturbation::of_chain("model:m9", 1.1, sys.dt()).expect("parses");
            let mut zero = crate::eval::chain::ZeroInput;
            assert!(
                run_perturbed_chain(&sys, &mut zero, &inits, &bad, &mut rng::seeded(0)).is_err()
            );
            let heavy = Perturbation::of_chain("model:m1", 1.2, sys.dt()).expect("parses");
            let plant = chain_plant(&sys, &heavy.model).expect("plant");
            assert!((plant.spec().m[0] / sys.spec().m[0] - 1.2).abs() < 1e-12);
        }
    }

    /// A policy that holds an input first and hands over to a feedback law later (as SSAC's
    /// switch does) runs here as in the evaluation's batched rollout: the same flags, the
    /// same returns to rounding, on the cart-pole and the DFKI acrobot.
    #[test]
    fn a_switching_chain_policy_runs_as_in_the_evaluation() {
        use crate::env::system::builtin;
        use crate::eval::chain::{ChainPolicy, LqrOnly, run_episodes};
        struct Switching {
            gain: crate::env::Gain,
            push: f64,
            step: Vec<usize>,
        }
        impl ChainPolicy for Switching {
            fn name(&self) -> String {
                "switching".into()
            }
            fn reset(&mut self, n: usize) {
                self.step = vec![0; n];
            }
            fn act(&mut self, obs: &[[f64; MAX_STATE]], inputs: &mut [Input]) {
                for ((o, input), k) in obs.iter().zip(inputs).zip(&mut self.step) {
                    *k += 1;
                    // A pushing input that depends on the observation, then the LQR.
                    *input = if *k <= 3 {
                        Input::Hold(self.push * (o[0].signum() + 0.2))
                    } else {
                        Input::Feedback(self.gain)
                    };
                }
            }
        }
        for name in ["cartpole", "acrobot-realaigym"] {
            let sys = std::sync::Arc::new(builtin(name).expect("built-in"));
            let gain = LqrOnly::design(&sys).expect("LQR").0;
            // A small push: the LQR recovers, and the rollouts stay far from chaos (where
            // the batch's SIMD rounding and this scalar loop's would part).
            let push = 0.02 * sys.u_max();
            let mut policy = Switching {
                gain,
                push,
                step: vec![],
            };
            let mut rng = rng::seeded(3);
            let inits = crate::eval::chain::box_starts(&sys, 40, 0.05, &mut rng);
            let reference = run_episodes(&sys, &mut policy, &inits);
            let p = Perturbation::of_chain("delay", 0.0, sys.dt()).expect("family");
            let (flags, returns) =
                run_perturbed_chain(&sys, &mut policy, &inits, &p, &mut rng::seeded(0))
                    .expect("runs");
            let expected: Vec<bool> = reference.iter().map(|e| e.balanced).collect();
            assert_eq!(flags, expected, "{name}");
            let balanced = flags.iter().filter(|&&b| b).count();
            assert!(balanced >= 20, "{name}: {balanced} of 40 balance");
            // Where the LQR fails the motion is chaotic and rounding parts the two: compare
            // returns where it balances.
            for (r, e) in returns.iter().zip(&reference).filter(|(_, e)| e.balanced) {
                let want = e.episode_return();
                assert!(
                    (r - want).abs() < 1e-9,
                    "{name}: return {r} vs {want} (balanced {})",
                    e.balanced
                );
            }
        }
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
