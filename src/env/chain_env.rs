//! Environments over a [`System`]: [`ChainEnv`], one system on `f64` (what the learning
//! algorithms step), and [`ChainBatch`], many stepped together eight to a SIMD register
//! (evaluation, balance maps, gate data). Both share `env::chain`'s dynamics, so they agree to
//! rounding (the vectorised `sin_cos` differs from libm's in the last bit). Imports only `env`.

use std::f64::consts::PI;
use std::sync::Arc;

use wide::f64x8;

use super::acrobot::wrap_lanes;
use super::chain::MAX_STATE;
use super::system::{HoldFilter, System};
use super::{Env, Transition, write_obs};
use crate::rng::Rng;

type Simd = f64x8;
const LANES: usize = 8;

/// `u = −K obs`: the balance law, evaluated on the wrapped observation at every substep (the
/// goal is the zero state for every system).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gain {
    /// The first `state_dim` entries are used.
    pub k: [f64; MAX_STATE],
}

impl Gain {
    pub fn new(k: &[f64]) -> Gain {
        let mut g = [0.0; MAX_STATE];
        let n = k.len().min(MAX_STATE);
        g[..n].copy_from_slice(&k[..n]);
        Gain { k: g }
    }

    /// The unclipped input for an observation.
    #[inline]
    pub fn input(&self, obs: &[f64]) -> f64 {
        -obs.iter().zip(&self.k).map(|(o, k)| k * o).sum::<f64>()
    }
}

/// What drives the system for one agent step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Input {
    /// Hold this input (clipped to ±u_max) for every substep.
    Hold(f64),
    /// Recompute the input from the current observation before every substep.
    Feedback(Gain),
}

/// What one agent step produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChainStep {
    /// Observation after the step (first `state_dim` entries; then the applied input where
    /// the system has an input slot, [`System::input_slot`]).
    pub obs: [f64; MAX_STATE],
    /// `(1 + h/L) / 2` on the state after the step.
    pub reward: f64,
    /// The input applied (the mean over the substeps under feedback).
    pub input: f64,
    /// The cart left the rail: a terminal state.
    pub terminated: bool,
    /// The episode reached its step limit (not terminal).
    pub truncated: bool,
}

impl Default for ChainStep {
    fn default() -> Self {
        ChainStep {
            obs: [0.0; MAX_STATE],
            reward: 0.0,
            input: 0.0,
            terminated: false,
            truncated: false,
        }
    }
}

/// One system on `f64`.
#[derive(Clone, Debug)]
pub struct ChainEnv {
    system: Arc<System>,
    state: [f64; MAX_STATE],
    steps: usize,
    /// The held input's low-pass (`hold_lowpass`; off by default).
    filter: HoldFilter,
}

impl ChainEnv {
    pub fn new(system: Arc<System>) -> ChainEnv {
        let mut state = [0.0; MAX_STATE];
        let h = system.hanging();
        state[..h.len()].copy_from_slice(&h);
        let filter = system.hold_filter();
        ChainEnv {
            system,
            state,
            steps: 0,
            filter,
        }
    }

    pub fn system(&self) -> &System {
        &self.system
    }

    /// Starts an episode from the given (unwrapped) state.
    pub fn reset_to(&mut self, state: &[f64]) {
        let dim = self.system.state_dim();
        self.state = [0.0; MAX_STATE];
        self.state[..dim].copy_from_slice(&state[..dim]);
        self.steps = 0;
        self.filter.set(0.0);
    }

    /// Starts an episode from the system's reset distribution.
    pub fn reset_random(&mut self, rng: &mut Rng) {
        self.state = self.system.sample_reset(rng);
        self.steps = 0;
        self.filter.set(0.0);
    }

    /// The internal, never-wrapped state.
    pub fn state(&self) -> &[f64] {
        &self.state[..self.system.state_dim()]
    }

    /// The observation, with the applied input in its slot where the system has one
    /// ([`System::input_slot`]).
    pub fn obs(&self) -> [f64; MAX_STATE] {
        let mut o = [0.0; MAX_STATE];
        self.system.observe(&self.state, &mut o);
        self.system.observe_input(self.filter.value(), &mut o);
        o
    }

    pub fn steps(&self) -> usize {
        self.steps
    }

    pub fn step(&mut self, input: Input) -> ChainStep {
        self.step_recorded(input, |_, _| {})
    }

    /// One agent step; `on_substep(state_after, input)` after every substep.
    pub fn step_recorded(
        &mut self,
        input: Input,
        on_substep: impl FnMut(&[f64], f64),
    ) -> ChainStep {
        self.advance(input, None::<(Gain, fn(&[f64]) -> bool)>, on_substep)
            .0
    }

    /// One agent step holding `u`, handed to the feedback `gain` from the first substep
    /// whose observation (wrapped, `state_dim` entries) `hand_over` accepts; the step's first
    /// observation is not asked (the caller decided on it). The swing-up's hand-over checked
    /// every substep, as a gate evaluated every 2 ms deploys it
    /// (docs/algorithms.md#gate-every-substep). Returns the step and whether it handed over;
    /// a handed-over step reports its mean input.
    pub fn step_handing_over(
        &mut self,
        u: f64,
        gain: Gain,
        hand_over: impl FnMut(&[f64]) -> bool,
    ) -> (ChainStep, bool) {
        self.advance(Input::Hold(u), Some((gain, hand_over)), |_, _| {})
    }

    // Inlined into each caller, so the plain step compiles without the hand-over check.
    #[inline(always)]
    fn advance<H: FnMut(&[f64]) -> bool>(
        &mut self,
        mut input: Input,
        mut hand_over: Option<(Gain, H)>,
        mut on_substep: impl FnMut(&[f64], f64),
    ) -> (ChainStep, bool) {
        let sys = &*self.system;
        let (chain, limit, dim) = (sys.chain(), sys.u_max(), sys.state_dim());
        let mut sum = 0.0;
        let mut obs = [0.0; MAX_STATE];
        let mut handed = false;
        for k in 0..sys.substeps() {
            if k > 0
                && let Some((gain, accept)) = hand_over.as_mut()
            {
                sys.observe(&self.state, &mut obs);
                if accept(&obs[..dim]) {
                    input = Input::Feedback(*gain);
                    handed = true;
                    hand_over = None;
                }
            }
            let u = match input {
                Input::Hold(u) => self.filter.hold(u.clamp(-limit, limit)),
                Input::Feedback(gain) => {
                    sys.observe(&self.state, &mut obs);
                    self.filter
                        .feedback(gain.input(&obs[..dim]).clamp(-limit, limit))
                }
            };
            chain.substep(sys.integrator(), sys.dt(), &mut self.state, u);
            sum += u;
            on_substep(&self.state[..dim], u);
        }
        self.steps += 1;
        sys.observe(&self.state, &mut obs);
        sys.observe_input(self.filter.value(), &mut obs);
        let step = ChainStep {
            obs,
            reward: sys.reward(&self.state),
            input: match input {
                Input::Hold(u) if self.filter.gain().is_none() => u.clamp(-limit, limit),
                _ => sum / sys.substeps() as f64,
            },
            terminated: sys.off_rail(&self.state),
            truncated: self.steps >= sys.episode_steps(),
        };
        (step, handed)
    }
}

impl Env for ChainEnv {
    fn obs_dim(&self) -> usize {
        self.system.state_dim()
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn action_limit(&self) -> f64 {
        self.system.hold_limit()
    }
    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        self.reset_random(rng);
        write_obs(&self.obs()[..self.system.state_dim()], obs);
    }
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Transition {
        let r = ChainEnv::step(self, Input::Hold(action[0] as f64));
        write_obs(&r.obs[..self.system.state_dim()], obs);
        Transition {
            reward: r.reward,
            terminated: r.terminated,
            truncated: r.truncated && !r.terminated,
        }
    }
    fn judge_episode(&self, observations: &[f32]) -> Option<bool> {
        let dim = self.system.state_dim();
        let obs: Vec<Vec<f64>> = observations
            .chunks_exact(dim)
            .map(|o| o.iter().map(|&x| x as f64).collect())
            .collect();
        Some(self.system.is_balanced(&obs))
    }
    /// The state, the step count and, with `hold_lowpass`, the filter's applied input.
    fn save_state(&self) -> Option<Vec<f64>> {
        let mut v = self.state().to_vec();
        v.push(self.steps as f64);
        if self.filter.gain().is_some() {
            v.push(self.filter.value());
        }
        Some(v)
    }
    fn load_state(&mut self, state: &[f64]) -> bool {
        let dim = self.system.state_dim();
        let filtered = self.filter.gain().is_some();
        if state.len() != dim + 1 + filtered as usize || !state.iter().all(|x| x.is_finite()) {
            return false;
        }
        let steps = state[dim];
        if steps < 0.0 || steps.fract() != 0.0 {
            return false;
        }
        self.reset_to(&state[..dim]);
        self.steps = steps as usize;
        if filtered {
            self.filter.set(state[dim + 1]);
        }
        true
    }
}

/// Many copies of one system stepped together, eight to a SIMD register (structure of arrays).
/// Lanes that hold an input and lanes under feedback share a register.
#[derive(Clone, Debug)]
pub struct ChainBatch {
    system: Arc<System>,
    n: usize,
    /// `states[k][i]`: component `i` of environments `8k .. 8k + 8`.
    states: Vec<[Simd; MAX_STATE]>,
    /// The held input's low-pass per environment (`hold_lowpass`): the input applied last.
    applied: Vec<Simd>,
    steps: usize,
}

impl ChainBatch {
    pub fn new(system: Arc<System>) -> ChainBatch {
        ChainBatch {
            system,
            n: 0,
            states: Vec::new(),
            applied: Vec::new(),
            steps: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    pub fn system(&self) -> &System {
        &self.system
    }

    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Starts one episode per given state (rows of at least `state_dim`); the batch takes their
    /// number as its size. Padding lanes sit at the goal and are never reported.
    pub fn reset_to<S: AsRef<[f64]>>(&mut self, states: &[S]) {
        let dim = self.system.state_dim();
        self.n = states.len();
        self.states.clear();
        for k in 0..self.n.div_ceil(LANES) {
            let mut chunk = [Simd::splat(0.0); MAX_STATE];
            for (i, c) in chunk.iter_mut().enumerate().take(dim) {
                *c = Simd::new(std::array::from_fn(|j| {
                    states.get(LANES * k + j).map_or(0.0, |s| s.as_ref()[i])
                }));
            }
            self.states.push(chunk);
        }
        self.applied = vec![Simd::splat(0.0); self.states.len()];
        self.steps = 0;
    }

    /// The unwrapped state of environment `j`.
    pub fn state(&self, j: usize) -> [f64; MAX_STATE] {
        let chunk = &self.states[j / LANES];
        std::array::from_fn(|i| chunk[i].to_array()[j % LANES])
    }

    pub fn step(&mut self, inputs: &[Input], out: &mut [ChainStep]) {
        self.step_recorded(inputs, out, |_, _, _| {});
    }

    /// One agent step of every environment; `on_substep(env, state_after, input)` after every
    /// substep of every environment (trajectory plots).
    pub fn step_recorded(
        &mut self,
        inputs: &[Input],
        out: &mut [ChainStep],
        mut on_substep: impl FnMut(usize, &[f64], f64),
    ) {
        assert_eq!(inputs.len(), self.n, "one input per environment");
        assert!(out.len() >= self.n, "one result slot per environment");
        let sys = &*self.system;
        let (chain, limit, dim) = (sys.chain(), sys.u_max(), sys.state_dim());
        let (integrator, dt, substeps) = (sys.integrator(), sys.dt(), sys.substeps());
        let angle: [bool; MAX_STATE] = std::array::from_fn(|i| sys.is_angle(i));
        let record = std::mem::size_of_val(&on_substep) > 0;
        let lowpass = sys.hold_filter().gain().map(Simd::splat);
        // Where the observations carry the applied input (with the low-pass), once per step.
        let slot = sys.input_slot();
        for (k, (s, y)) in self.states.iter_mut().zip(&mut self.applied).enumerate() {
            let lanes = (self.n - LANES * k).min(LANES);
            let mut held = [0.0; LANES];
            let mut feedback = [false; LANES];
            let mut gain = [[0.0; LANES]; MAX_STATE];
            for j in 0..lanes {
                match inputs[LANES * k + j] {
                    Input::Hold(u) => held[j] = u.clamp(-limit, limit),
                    Input::Feedback(g) => {
                        feedback[j] = true;
                        for i in 0..dim {
                            gain[i][j] = g.k[i];
                        }
                    }
                }
            }
            let any_feedback = feedback.iter().any(|&f| f);
            let mask =
                Simd::new(feedback.map(|f| if f { 1.0 } else { 0.0 })).simd_gt(Simd::splat(0.5));
            let held = Simd::new(held);
            let gain = gain.map(Simd::new);
            let mut sum = Simd::splat(0.0);
            for _ in 0..substeps {
                // The held input through the low-pass, where `hold_lowpass` is on.
                let held = match lowpass {
                    Some(g) => *y + g * (held - *y),
                    None => held,
                };
                let u = if any_feedback {
                    let mut fb = Simd::splat(0.0);
                    for i in 0..dim {
                        let o = if angle[i] {
                            wrap_lanes(s[i], -PI, PI)
                        } else {
                            s[i]
                        };
                        fb -= gain[i] * o;
                    }
                    let fb = fb.min(Simd::splat(limit)).max(Simd::splat(-limit));
                    mask.select(fb, held)
                } else {
                    held
                };
                if lowpass.is_some() {
                    *y = u;
                }
                chain.substep(integrator, dt, s, u);
                sum += u;
                if record {
                    let us = u.to_array();
                    let comps = s.map(|x| x.to_array());
                    for j in 0..lanes {
                        let st: [f64; MAX_STATE] = std::array::from_fn(|i| comps[i][j]);
                        on_substep(LANES * k + j, &st[..dim], us[j]);
                    }
                }
            }
            let mean = match lowpass {
                Some(_) => sum / Simd::splat(substeps as f64),
                None => mask.select(sum / Simd::splat(substeps as f64), held),
            }
            .to_array();
            let comps = s.map(|x| x.to_array());
            let applied = y.to_array().map(|u| u / limit);
            for j in 0..lanes {
                let st: [f64; MAX_STATE] = std::array::from_fn(|i| comps[i][j]);
                let r = &mut out[LANES * k + j];
                sys.observe(&st, &mut r.obs);
                if let Some(i) = slot {
                    r.obs[i] = applied[j];
                }
                r.reward = sys.reward(&st);
                r.input = mean[j];
                r.terminated = sys.off_rail(&st);
            }
        }
        self.steps += 1;
        let truncated = self.steps >= sys.episode_steps();
        for r in out.iter_mut().take(self.n) {
            r.truncated = truncated;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::system::builtin;

    /// `step_handing_over`: never accepted, the plain held step bit for bit (asked at every
    /// substep but the first); accepted before substep 5, the held input for substeps 0–4
    /// and the feedback law from substep 5 on, as substeps integrated by hand.
    #[test]
    fn a_hand_over_within_the_step_switches_at_that_substep() {
        let sys = Arc::new(builtin("acrobot-realaigym").expect("built in"));
        let n = sys.substeps();
        let x0 = [0.3, -0.2, 1.0, -2.0];
        let gain = Gain::new(&[-20.0, -8.0, -3.0, -1.5]);
        let (mut a, mut b) = (ChainEnv::new(sys.clone()), ChainEnv::new(sys.clone()));
        a.reset_to(&x0);
        b.reset_to(&x0);
        let mut asked = 0;
        let (r, handed) = a.step_handing_over(2.0, gain, |_| {
            asked += 1;
            false
        });
        assert_eq!((handed, asked), (false, n - 1));
        assert_eq!(r, b.step(Input::Hold(2.0)));

        let mut c = ChainEnv::new(sys.clone());
        c.reset_to(&x0);
        let mut calls = 0;
        let (r, handed) = c.step_handing_over(2.0, gain, |_| {
            calls += 1;
            calls == 5
        });
        assert!(handed);
        assert_eq!(calls, 5, "not asked again once handed over");
        let (limit, dim) = (sys.u_max(), sys.state_dim());
        let mut s = [0.0; MAX_STATE];
        s[..4].copy_from_slice(&x0);
        let mut obs = [0.0; MAX_STATE];
        let mut sum = 0.0;
        for k in 0..n {
            let u = if k < 5 {
                2.0
            } else {
                sys.observe(&s, &mut obs);
                gain.input(&obs[..dim]).clamp(-limit, limit)
            };
            sys.chain().substep(sys.integrator(), sys.dt(), &mut s, u);
            sum += u;
        }
        assert_eq!(c.state(), &s[..dim]);
        assert_eq!(r.input, sum / n as f64);
        assert_ne!(c.state(), b.state());
    }

    /// With `hold_lowpass` the observation's input slot (entry `state_dim`) is the input the
    /// low-pass applied at the last substep, as a fraction of u_max, in the scalar and the
    /// batched environment alike, after a held input and under feedback; 0 after a reset.
    /// Without the low-pass there is no slot and the entry stays 0.
    #[test]
    fn the_input_slot_carries_the_low_passed_input() {
        let plain = Arc::new(builtin("acrobot-realaigym").expect("built in"));
        assert_eq!(plain.input_slot(), None);
        let sys = Arc::new(
            plain
                .with_overrides(&["env.hold_lowpass=0.05".into()])
                .expect("override"),
        );
        let dim = sys.state_dim();
        assert_eq!(sys.input_slot(), Some(dim));
        let x0 = [0.3, -0.2, 1.0, -2.0];
        let gain = Gain::new(&[-20.0, -8.0, -3.0, -1.5]);
        let mut env = ChainEnv::new(sys.clone());
        env.reset_to(&x0);
        assert_eq!(env.obs()[dim], 0.0);
        let mut batch = ChainBatch::new(sys.clone());
        batch.reset_to(&[x0]);
        let mut out = [ChainStep::default()];
        for input in [Input::Hold(3.0), Input::Hold(3.0), Input::Feedback(gain)] {
            let mut last = 0.0;
            let r = env.step_recorded(input, |_, u| last = u);
            assert_eq!(r.obs[dim], last / sys.u_max(), "{input:?}");
            assert_eq!(env.obs()[dim], r.obs[dim]);
            batch.step(&[input], &mut out);
            assert!((out[0].obs[dim] - r.obs[dim]).abs() < 1e-12, "{input:?}");
        }
        assert!(env.obs()[dim] != 0.0);
        let mut unfiltered = ChainEnv::new(plain.clone());
        unfiltered.reset_to(&x0);
        assert_eq!(unfiltered.step(Input::Hold(3.0)).obs[dim], 0.0);
    }
}
