//! The realistic acrobot of docs/model.md: Spong's parameters, explicit Euler at dt = 0.01 s, an
//! agent step of 20 substeps, torque clipped to ±25 N·m, 50-step episodes.
//! Env layer: imports only ground (`rng`, `io`, `check`) and the rest of `env`.
//!
//! Two environments share one implementation of the dynamics ([`substep`], generic over
//! [`Lane`]): [`Acrobot`], one environment on `f64`, and [`AcrobotBatch`], many environments
//! stepped together in SIMD registers (evaluation, balance maps, gate data).

use std::f64::consts::PI;

use rand::Rng as _;
use serde::{Deserialize, Serialize};
use wide::f64x8;

/// The SIMD register of the batched environment: eight `f64` lanes (AVX-512 where the CPU has
/// it, otherwise two AVX2 or four SSE2 registers, chosen by `wide` at compile time).
type Simd = f64x8;
/// Environments per register.
const LANES: usize = 8;

use super::Command;
use super::lane::Lane;
use crate::rng::Rng;

/// The goal: both links straight up.
pub const GOAL: [f64; 4] = [PI / 2.0, 0.0, 0.0, 0.0];

/// How one substep advances the state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    /// `s <- s + dt f(s, tau)`: the paper's integrator, the one all results are reported on.
    #[default]
    Euler,
    /// Classic fourth-order Runge–Kutta.
    Rk4,
}

/// Everything that defines the acrobot environment. Defaults are docs/model.md#parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AcrobotConfig {
    /// Mass of link 1 (kg).
    pub m1: f64,
    /// Mass of link 2 (kg).
    pub m2: f64,
    /// Length of link 1 (m).
    pub l1: f64,
    /// Length of link 2 (m).
    pub l2: f64,
    /// Distance from the shoulder to link 1's centre of mass (m).
    pub lc1: f64,
    /// Distance from the elbow to link 2's centre of mass (m).
    pub lc2: f64,
    /// Moment of inertia of link 1 (kg m^2).
    pub i1: f64,
    /// Moment of inertia of link 2 (kg m^2).
    pub i2: f64,
    /// Gravity (m/s^2).
    pub g: f64,
    /// Elbow torque limit (N m); every applied torque is clipped to ±max_torque.
    pub max_torque: f64,
    /// Integration substep (s).
    pub dt: f64,
    /// Substeps per agent step (20 x 0.01 s = 0.2 s).
    pub substeps: usize,
    /// Agent steps per episode (50 = 10 s; 51 reproduces the authors' off-by-one episodes).
    pub episode_steps: usize,
    /// `euler` (default, the paper's) or `rk4`.
    pub integrator: Integrator,
    /// Centre of the reset distribution [th1, th2, th1dot, th2dot].
    pub reset_center: [f64; 4],
    /// Half-widths of the uniform reset distribution around `reset_center`.
    pub reset_spread: [f64; 4],
}

impl Default for AcrobotConfig {
    fn default() -> Self {
        Self {
            m1: 1.0,
            m2: 1.0,
            l1: 1.0,
            l2: 1.0,
            lc1: 0.5,
            lc2: 0.5,
            i1: 0.2,
            i2: 1.0,
            g: 9.8,
            max_torque: 25.0,
            dt: 0.01,
            substeps: 20,
            episode_steps: 50,
            integrator: Integrator::Euler,
            reset_center: [-PI / 2.0, 0.0, 0.0, 0.0],
            reset_spread: [PI, PI, 0.0, 0.0],
        }
    }
}

/// Bounds that keep a typo from integrating for ever: the substep (s), substeps per agent step,
/// agent steps per episode, and substeps per episode.
pub const MIN_DT: f64 = 1e-6;
pub const MAX_DT: f64 = 1.0;
pub const MAX_SUBSTEPS: usize = 100_000;
pub const MAX_EPISODE_STEPS: usize = 1_000_000;
pub const MAX_EPISODE_SUBSTEPS: usize = 100_000_000;

impl AcrobotConfig {
    /// Checks every field; the error names the field, its value and what was expected.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("m1", self.m1),
            ("m2", self.m2),
            ("l1", self.l1),
            ("l2", self.l2),
            ("i1", self.i1),
            ("i2", self.i2),
            ("dt", self.dt),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("env.{name} = {v}, expected a finite value > 0"));
            }
        }
        for (name, v) in [
            ("lc1", self.lc1),
            ("lc2", self.lc2),
            ("g", self.g),
            ("max_torque", self.max_torque),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("env.{name} = {v}, expected a finite value >= 0"));
            }
        }
        if !(MIN_DT..=MAX_DT).contains(&self.dt) {
            return Err(format!(
                "env.dt = {:e}, expected {MIN_DT:e} to {MAX_DT} s per substep",
                self.dt
            ));
        }
        if !(1..=MAX_SUBSTEPS).contains(&self.substeps) {
            return Err(format!(
                "env.substeps = {}, expected 1 to {MAX_SUBSTEPS}",
                self.substeps
            ));
        }
        if !(1..=MAX_EPISODE_STEPS).contains(&self.episode_steps) {
            return Err(format!(
                "env.episode_steps = {}, expected 1 to {MAX_EPISODE_STEPS}",
                self.episode_steps
            ));
        }
        if self.substeps * self.episode_steps > MAX_EPISODE_SUBSTEPS {
            return Err(format!(
                "env.substeps x env.episode_steps = {} x {}, expected at most {MAX_EPISODE_SUBSTEPS} \
                 substeps per episode",
                self.substeps, self.episode_steps
            ));
        }
        for i in 0..4 {
            if !self.reset_center[i].is_finite() {
                return Err(format!(
                    "env.reset_center[{i}] = {}, expected a finite value",
                    self.reset_center[i]
                ));
            }
            if !(self.reset_spread[i].is_finite() && self.reset_spread[i] >= 0.0) {
                return Err(format!(
                    "env.reset_spread[{i}] = {}, expected a finite value >= 0",
                    self.reset_spread[i]
                ));
            }
        }
        Ok(())
    }

    /// Length of one agent step (s).
    pub fn agent_dt(&self) -> f64 {
        self.dt * self.substeps as f64
    }

    /// A fresh initial state: `reset_center + U(-spread, spread)` (docs/model.md#reset).
    pub fn sample_initial_state(&self, rng: &mut Rng) -> [f64; 4] {
        let mut s = self.reset_center;
        for (x, &w) in s.iter_mut().zip(&self.reset_spread) {
            if w > 0.0 {
                *x += rng.random_range(-w..w);
            }
        }
        s
    }

    /// The physical constants folded into the coefficients of the equations of motion.
    pub fn coeffs(&self) -> Coeffs {
        Coeffs {
            m11_0: self.m1 * self.lc1 * self.lc1
                + self.m2 * (self.l1 * self.l1 + self.lc2 * self.lc2)
                + self.i1
                + self.i2,
            m22: self.m2 * self.lc2 * self.lc2 + self.i2,
            b: self.m2 * self.l1 * self.lc2,
            g1: (self.m1 * self.lc1 + self.m2 * self.l1) * self.g,
            g2: self.m2 * self.lc2 * self.g,
            l1: self.l1,
            l2: self.l2,
            dt: self.dt,
            max_torque: self.max_torque,
        }
    }
}

/// Constants of the equations of motion `M(q) qdd + H(q, qd) + PHI(q) = [0, tau]`:
/// `m11 = m11_0 + 2 b cos th2`, `m12 = m22 + b cos th2`, `h1 = -b sin th2 (th2dot^2 +
/// 2 th2dot th1dot)`, `h2 = b sin th2 th1dot^2`, `phi1 = g1 cos th1 + g2 cos(th1 + th2)`,
/// `phi2 = g2 cos(th1 + th2)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Coeffs {
    pub m11_0: f64,
    pub m22: f64,
    pub b: f64,
    pub g1: f64,
    pub g2: f64,
    pub l1: f64,
    pub l2: f64,
    pub dt: f64,
    pub max_torque: f64,
}

/// `ds/dt = f(s, tau)` for the acrobot (docs/model.md#dynamics).
#[inline(always)]
pub fn derivative<L: Lane>(c: &Coeffs, s: &[L; 4], tau: L) -> [L; 4] {
    let [th1, th2, th1d, th2d] = *s;
    let (s1, c1) = th1.sin_cos();
    let (s2, c2) = th2.sin_cos();
    // cos(th1 + th2) from the two sin_cos calls instead of a third.
    let c12 = c1 * c2 - s1 * s2;
    let b = L::splat(c.b);
    let m22 = L::splat(c.m22);
    let bc2 = b * c2;
    let m11 = L::splat(c.m11_0) + bc2 + bc2;
    let m12 = m22 + bc2;
    let bs2 = b * s2;
    let h1 = -(bs2 * (th2d * th2d + L::splat(2.0) * th2d * th1d));
    let h2 = bs2 * th1d * th1d;
    let phi2 = L::splat(c.g2) * c12;
    let phi1 = L::splat(c.g1) * c1 + phi2;
    let r1 = -h1 - phi1;
    let r2 = tau - h2 - phi2;
    let inv_det = L::splat(1.0) / (m11 * m22 - m12 * m12);
    let th1dd = (m22 * r1 - m12 * r2) * inv_det;
    let th2dd = (m11 * r2 - m12 * r1) * inv_det;
    [th1d, th2d, th1dd, th2dd]
}

/// One integration substep with the torque `tau` (already clipped) held.
#[inline(always)]
pub fn substep<L: Lane>(c: &Coeffs, integrator: Integrator, s: &mut [L; 4], tau: L) {
    let dt = L::splat(c.dt);
    match integrator {
        Integrator::Euler => {
            let d = derivative(c, s, tau);
            for i in 0..4 {
                s[i] = s[i] + dt * d[i];
            }
        }
        Integrator::Rk4 => {
            let half = L::splat(0.5) * dt;
            let k1 = derivative(c, s, tau);
            let k2 = derivative(c, &add_scaled(s, &k1, half), tau);
            let k3 = derivative(c, &add_scaled(s, &k2, half), tau);
            let k4 = derivative(c, &add_scaled(s, &k3, dt), tau);
            let sixth = dt / L::splat(6.0);
            for i in 0..4 {
                s[i] = s[i] + sixth * (k1[i] + L::splat(2.0) * (k2[i] + k3[i]) + k4[i]);
            }
        }
    }
}

#[inline(always)]
fn add_scaled<L: Lane>(s: &[L; 4], d: &[L; 4], h: L) -> [L; 4] {
    [
        s[0] + h * d[0],
        s[1] + h * d[1],
        s[2] + h * d[2],
        s[3] + h * d[3],
    ]
}

/// `wrap(x, lo, hi) = (x - lo) mod (hi - lo) + lo` with a floored modulo
/// (docs/model.md#observation).
#[inline]
pub fn wrap(x: f64, lo: f64, hi: f64) -> f64 {
    (x - lo).rem_euclid(hi - lo) + lo
}

/// The observation: th1 wrapped to [0, 2pi), th2 to [-pi, pi), velocities as they are.
#[inline]
pub fn observe(s: &[f64; 4]) -> [f64; 4] {
    [wrap(s[0], 0.0, 2.0 * PI), wrap(s[1], -PI, PI), s[2], s[3]]
}

/// docs/model.md#reward: `r = l1 sin(th1) + l2 sin(th1 + th2)` on the state at the end of the step.
#[inline]
pub fn reward(c: &Coeffs, s: &[f64; 4]) -> f64 {
    c.l1 * s[0].sin() + c.l2 * (s[0] + s[1]).sin()
}

#[inline(always)]
fn clip(tau: f64, limit: f64) -> f64 {
    tau.clamp(-limit, limit)
}

/// What one agent step produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepResult {
    /// Observation after the step (wrapped angles).
    pub obs: [f64; 4],
    /// Reward of the step (docs/model.md#reward).
    pub reward: f64,
    /// Mean torque applied over the substeps (the held torque for [`Command::Hold`]).
    pub torque: f64,
    /// The episode reached its step limit (a time limit, not a terminal state).
    pub truncated: bool,
}

/// One acrobot on `f64`.
#[derive(Clone, Debug)]
pub struct Acrobot {
    config: AcrobotConfig,
    coeffs: Coeffs,
    state: [f64; 4],
    steps: usize,
}

impl Acrobot {
    pub fn new(config: AcrobotConfig) -> Self {
        let coeffs = config.coeffs();
        let state = config.reset_center;
        Self {
            config,
            coeffs,
            state,
            steps: 0,
        }
    }

    pub fn config(&self) -> &AcrobotConfig {
        &self.config
    }

    /// Starts an episode from a fresh draw of the reset distribution; returns the observation.
    pub fn reset(&mut self, rng: &mut Rng) -> [f64; 4] {
        let s = self.config.sample_initial_state(rng);
        self.reset_to(s)
    }

    /// Starts an episode from the given (unwrapped) state; returns the observation.
    pub fn reset_to(&mut self, state: [f64; 4]) -> [f64; 4] {
        self.state = state;
        self.steps = 0;
        observe(&self.state)
    }

    /// The internal, never-wrapped state.
    pub fn state(&self) -> [f64; 4] {
        self.state
    }

    pub fn obs(&self) -> [f64; 4] {
        observe(&self.state)
    }

    /// Agent steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Puts the acrobot back mid-episode: `steps` agent steps into an episode at `state`
    /// (resuming a checkpoint).
    pub fn restore(&mut self, state: [f64; 4], steps: usize) {
        self.state = state;
        self.steps = steps;
    }

    /// One agent step.
    pub fn step(&mut self, command: Command) -> StepResult {
        self.step_recorded(command, |_, _| {})
    }

    /// One agent step; `on_substep(state_after, torque)` is called after every substep
    /// (for trajectory plots).
    pub fn step_recorded(
        &mut self,
        command: Command,
        mut on_substep: impl FnMut(&[f64; 4], f64),
    ) -> StepResult {
        let c = &self.coeffs;
        let limit = c.max_torque;
        let mut torque_sum = 0.0;
        for _ in 0..self.config.substeps {
            let tau = match command {
                Command::Hold(tau) => clip(tau, limit),
                Command::Feedback(law) => clip(law.torque(&observe(&self.state)), limit),
            };
            substep(c, self.config.integrator, &mut self.state, tau);
            torque_sum += tau;
            on_substep(&self.state, tau);
        }
        self.steps += 1;
        StepResult {
            obs: observe(&self.state),
            reward: reward(c, &self.state),
            torque: match command {
                Command::Hold(tau) => clip(tau, limit),
                Command::Feedback(_) => torque_sum / self.config.substeps as f64,
            },
            truncated: self.steps >= self.config.episode_steps,
        }
    }
}

/// Many acrobots stepped together, eight to a SIMD register (structure-of-arrays layout).
///
/// Every environment may get a different [`Command`]: lanes that hold a torque and lanes under
/// feedback share a register. Results agree with [`Acrobot`] to rounding (the vectorised
/// `sin_cos` differs from libm's in the last bit).
#[derive(Clone, Debug)]
pub struct AcrobotBatch {
    config: AcrobotConfig,
    coeffs: Coeffs,
    n: usize,
    /// `states[k][i]` holds component `i` of environments `LANES*k..LANES*(k+1)`.
    states: Vec<[Simd; 4]>,
    steps: usize,
}

impl AcrobotBatch {
    pub fn new(config: AcrobotConfig, n: usize) -> Self {
        let coeffs = config.coeffs();
        let mut batch = Self {
            config,
            coeffs,
            n,
            states: Vec::new(),
            steps: 0,
        };
        let center = batch.config.reset_center;
        batch.reset_to(&vec![center; n]);
        batch
    }

    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    pub fn config(&self) -> &AcrobotConfig {
        &self.config
    }

    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Starts one episode per given state (the batch takes their number as its size).
    pub fn reset_to(&mut self, states: &[[f64; 4]]) {
        self.n = states.len();
        let chunks = self.n.div_ceil(LANES);
        self.states.clear();
        // Padding lanes hold the goal state and are never reported.
        let pad = GOAL;
        for k in 0..chunks {
            let comp = |i: usize| {
                Simd::new(std::array::from_fn(|j| {
                    states.get(LANES * k + j).unwrap_or(&pad)[i]
                }))
            };
            self.states.push([comp(0), comp(1), comp(2), comp(3)]);
        }
        self.steps = 0;
    }

    /// The unwrapped state of environment `j`.
    pub fn state(&self, j: usize) -> [f64; 4] {
        let chunk = &self.states[j / LANES];
        let lane = j % LANES;
        [
            chunk[0].to_array()[lane],
            chunk[1].to_array()[lane],
            chunk[2].to_array()[lane],
            chunk[3].to_array()[lane],
        ]
    }

    /// Observations of all environments.
    pub fn observations(&self, out: &mut [[f64; 4]]) {
        for (j, o) in out.iter_mut().enumerate().take(self.n) {
            *o = observe(&self.state(j));
        }
    }

    /// One agent step of every environment; `commands[j]` drives environment `j`.
    pub fn step(&mut self, commands: &[Command], out: &mut [StepResult]) {
        self.step_recorded(commands, out, |_, _, _| {});
    }

    /// One agent step; `on_substep(env, state_after, torque)` is called after every substep of
    /// every environment (for trajectory plots).
    pub fn step_recorded(
        &mut self,
        commands: &[Command],
        out: &mut [StepResult],
        mut on_substep: impl FnMut(usize, &[f64; 4], f64),
    ) {
        assert_eq!(commands.len(), self.n, "one command per environment");
        assert!(out.len() >= self.n, "one result slot per environment");
        let c = self.coeffs;
        let limit = c.max_torque;
        let integrator = self.config.integrator;
        let substeps = self.config.substeps;
        let record = std::mem::size_of_val(&on_substep) > 0;
        for (k, s) in self.states.iter_mut().enumerate() {
            let lanes = (self.n - LANES * k).min(LANES);
            let mut held = [0.0; LANES];
            let mut feedback = [false; LANES];
            let mut gain = [[0.0; LANES]; 4];
            let mut goal = [[0.0; LANES]; 4];
            for j in 0..lanes {
                match commands[LANES * k + j] {
                    Command::Hold(tau) => held[j] = clip(tau, limit),
                    Command::Feedback(law) => {
                        feedback[j] = true;
                        for i in 0..4 {
                            gain[i][j] = law.gain[i];
                            goal[i][j] = law.goal[i];
                        }
                    }
                }
            }
            let any_feedback = feedback.iter().any(|&f| f);
            let mask =
                Simd::new(feedback.map(|f| if f { 1.0 } else { 0.0 })).simd_gt(Simd::splat(0.5));
            let held = Simd::new(held);
            let gain = gain.map(Simd::new);
            let goal = goal.map(Simd::new);
            let mut torque_sum = Simd::splat(0.0);
            for _ in 0..substeps {
                let tau = if any_feedback {
                    let fb = feedback_torque(s, &gain, &goal).min(Simd::splat(limit));
                    let fb = fb.max(Simd::splat(-limit));
                    mask.select(fb, held)
                } else {
                    held
                };
                substep(&c, integrator, s, tau);
                torque_sum += tau;
                if record {
                    let taus = tau.to_array();
                    let comps = s.map(|x| x.to_array());
                    for j in 0..lanes {
                        let st = [comps[0][j], comps[1][j], comps[2][j], comps[3][j]];
                        on_substep(LANES * k + j, &st, taus[j]);
                    }
                }
            }
            let mean_torque = mask
                .select(torque_sum / Simd::splat(substeps as f64), held)
                .to_array();
            let comps = s.map(|x| x.to_array());
            for j in 0..lanes {
                let st = [comps[0][j], comps[1][j], comps[2][j], comps[3][j]];
                out[LANES * k + j] = StepResult {
                    obs: observe(&st),
                    reward: reward(&c, &st),
                    torque: mean_torque[j],
                    truncated: false,
                };
            }
        }
        self.steps += 1;
        let truncated = self.steps >= self.config.episode_steps;
        for r in out.iter_mut().take(self.n) {
            r.truncated = truncated;
        }
    }
}

/// `-K (wrap(s) - goal)` in all lanes.
#[inline(always)]
fn feedback_torque(s: &[Simd; 4], gain: &[Simd; 4], goal: &[Simd; 4]) -> Simd {
    let obs = [
        wrap_lanes(s[0], 0.0, 2.0 * PI),
        wrap_lanes(s[1], -PI, PI),
        s[2],
        s[3],
    ];
    let mut u = Simd::splat(0.0);
    for i in 0..4 {
        u -= gain[i] * (obs[i] - goal[i]);
    }
    u
}

/// [`wrap`] in all lanes. With FMA the remainder `y - w * floor(y / w)` is computed with one
/// rounding, so it equals the exact floored modulo that [`wrap`] computes.
#[inline(always)]
pub(super) fn wrap_lanes(x: Simd, lo: f64, hi: f64) -> Simd {
    let w = Simd::splat(hi - lo);
    let y = x - Simd::splat(lo);
    let k = (y * Simd::splat(1.0 / (hi - lo))).floor();
    let mut r = (-k).mul_add(w, y);
    // k can be one off when y / w rounds across an integer.
    r = r.simd_lt(Simd::splat(0.0)).select(r + w, r);
    r = r.simd_ge(w).select(r - w, r);
    r + Simd::splat(lo)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::LinearFeedback;
    use crate::rng::seeded;

    #[test]
    fn wrap_is_a_floored_modulo() {
        assert_eq!(wrap(-PI / 2.0, 0.0, 2.0 * PI), 3.0 * PI / 2.0);
        assert_eq!(wrap(PI, -PI, PI), -PI);
        assert_eq!(wrap(0.5, -PI, PI), 0.5);
        assert!((wrap(7.0 * PI, 0.0, 2.0 * PI) - PI).abs() < 1e-12);
    }

    #[test]
    fn lane_wrap_matches_scalar_wrap() {
        let xs = [
            -20.123,
            -PI,
            -1e-17,
            0.0,
            1.0,
            PI,
            2.0 * PI,
            13.7,
            1e5 + 0.3,
        ];
        for &x in &xs {
            for (lo, hi) in [(0.0, 2.0 * PI), (-PI, PI)] {
                let v = wrap_lanes(Simd::splat(x), lo, hi).to_array()[0];
                let s = wrap(x, lo, hi);
                // Equal, or at the two ends of the period for x a hair below a multiple of it
                // (the floored modulo of -1e-17 rounds to exactly 2 pi).
                let d = (v - s).abs();
                let d = d.min((d - (hi - lo)).abs());
                assert!(d <= 1e-12 * x.abs().max(1.0), "x={x}: {v} vs {s}");
                assert!((lo..hi).contains(&v), "x={x}: {v} not in [{lo}, {hi})");
            }
        }
    }

    #[test]
    fn batch_agrees_with_scalar() {
        let config = AcrobotConfig::default();
        let mut rng = seeded(3);
        let inits: Vec<[f64; 4]> = (0..7)
            .map(|_| config.sample_initial_state(&mut rng))
            .collect();
        let law = LinearFeedback {
            gain: [-1649.86567367, -460.15780461, -716.07110032, -278.15312267],
            goal: GOAL,
        };
        let mut batch = AcrobotBatch::new(config.clone(), inits.len());
        batch.reset_to(&inits);
        let mut scalars: Vec<Acrobot> = inits
            .iter()
            .map(|&s| {
                let mut a = Acrobot::new(config.clone());
                a.reset_to(s);
                a
            })
            .collect();
        let mut out = vec![
            StepResult {
                obs: [0.0; 4],
                reward: 0.0,
                torque: 0.0,
                truncated: false
            };
            inits.len()
        ];
        // Non-chaotic: a few steps of mixed commands.
        for step in 0..3 {
            let cmds: Vec<Command> = (0..inits.len())
                .map(|j| {
                    if (j + step) % 3 == 0 {
                        Command::Feedback(law)
                    } else {
                        Command::Hold(10.0 * (j as f64 - 3.0))
                    }
                })
                .collect();
            batch.step(&cmds, &mut out);
            for (j, a) in scalars.iter_mut().enumerate() {
                let r = a.step(cmds[j]);
                for i in 0..4 {
                    assert!((r.obs[i] - out[j].obs[i]).abs() < 1e-9, "env {j} comp {i}");
                }
                assert!((r.reward - out[j].reward).abs() < 1e-9);
                assert!((r.torque - out[j].torque).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn episodes_count_integer_steps() {
        let mut a = Acrobot::new(AcrobotConfig::default());
        a.reset_to([-PI / 2.0, 0.0, 0.0, 0.0]);
        for k in 1..=50 {
            let r = a.step(Command::Hold(0.0));
            assert_eq!(r.truncated, k == 50);
        }
    }

    #[test]
    fn reset_draws_from_the_spec_distribution() {
        let config = AcrobotConfig::default();
        let mut rng = seeded(11);
        for _ in 0..1000 {
            let s = config.sample_initial_state(&mut rng);
            assert!((-1.5 * PI..0.5 * PI).contains(&s[0]));
            assert!((-PI..PI).contains(&s[1]));
            assert_eq!((s[2], s[3]), (0.0, 0.0));
        }
    }
}
