//! What SSAC's training loop needs of the system it trains on: resets, one switched agent step,
//! T(s), labelled LQR rollouts for the gate, and the gate's figures. [`AcrobotPlant`] is the
//! paper's acrobot (with its domain randomisation, region-of-attraction floor and gate maps);
//! [`ChainPlant`] is any chain system of `env::system` (docs/systems.md), balanced by its own
//! LQR. May import the rest of `algo`, eval, control, env and ground.

use std::f64::consts::PI;
use std::path::Path;
use std::sync::Arc;

use anyhow::Result;
use rand::Rng as _;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::gate::{self, Gate, GateData, RoaFloor};
use super::switch::Switch;
use super::{ModelRandomization, SsacConfig};
use crate::control::{Lqr, LqrError, SystemLqr};
use crate::env::chain::MAX_STATE;
use crate::env::{Acrobot, AcrobotConfig, ChainEnv, Gain, Input, System};
use crate::eval::Criterion;
use crate::eval::chain::{LqrOnly, map_starts, run_episodes};
use crate::eval::perturb::{Perturbation, PerturbedChain, run_perturbed_chain};
use crate::io::write_json;
use crate::report::plots;
use crate::rng::Rng;

/// One switched agent step of a [`Plant`].
#[derive(Clone, Copy, Debug)]
pub struct PlantStep<O> {
    /// What the agent observes next.
    pub obs: O,
    /// The true post-step observation, which T(s) judges: `obs` itself unless the plant's
    /// measurements are perturbed (`ssac_chain.perturb`).
    pub truth: O,
    pub reward: f64,
    /// The input applied (under the LQR its mean over the substeps).
    pub input: f64,
    /// The episode reached its step limit.
    pub truncated: bool,
    /// A true terminal state (a cart left its rail).
    pub terminated: bool,
}

/// A system SSAC trains on.
pub trait Plant {
    /// One observation (the acrobot's `[f64; 4]`, or [`ChainObs`]).
    type Obs: Copy + AsRef<[f64]>;
    /// The swing-up's observation size (its actor's and critics' inputs).
    fn obs_dim(&self) -> usize;
    /// The gate's: the first `gate_dim` entries of an observation (the state's; the same as
    /// `obs_dim` unless the swing-up also observes the applied input).
    fn gate_dim(&self) -> usize {
        self.obs_dim()
    }
    /// Input limit: the swing-up action `a` in [-1, 1] is the input `limit * a`, held.
    fn limit(&self) -> f64;
    fn episode_steps(&self) -> usize;
    /// Starts a training episode (on a freshly randomised plant where that is configured).
    fn reset(&mut self, rng: &mut Rng) -> Self::Obs;
    /// One agent step: the LQR at every substep while `balancing`, else `limit * swingup` held.
    fn step(&mut self, balancing: bool, swingup: f32) -> PlantStep<Self::Obs>;
    /// One swing-up step (`limit * swingup` held) handed to the LQR from the first substep
    /// whose observation `hand_over` accepts (`gate_every_substep`); with whether it handed
    /// over. Only chain plants without perturbations check substeps (checked before training
    /// by [`check_chain_settings`]); the others take the plain step.
    fn step_handing_over(
        &mut self,
        swingup: f32,
        hand_over: &mut dyn FnMut(&[f64]) -> bool,
    ) -> (PlantStep<Self::Obs>, bool) {
        let _ = hand_over;
        (self.step(false, swingup), false)
    }
    /// T(s) of training over an episode's true post-step observations ([`PlantStep::truth`]).
    fn is_balanced(&self, observations: &[Self::Obs]) -> bool;
    /// `n` initial states from the gate's pre-training distribution, each labelled by T of a
    /// whole LQR episode from it.
    fn gate_data(&self, n: usize, rng: &mut Rng) -> GateData;
    /// Labels observations (`n x gate_dim`: states) the same way and adds them to `data`.
    fn label_observations(&self, obs: &[f32], data: &mut GateData);
    /// The LQR region-of-attraction floor under the gate, where configured.
    fn roa_floor(&self) -> Option<RoaFloor>;
    /// The gate's figures, `gate_map_{tag}_*`.
    fn write_gate_maps(&self, gate: &mut Gate, dir: &Path, tag: &str) -> Result<()>;
}

/// The paper's acrobot, its LQR every substep.
pub struct AcrobotPlant {
    nominal: AcrobotConfig,
    env: Acrobot,
    switch: Switch,
    design: Lqr,
    cfg: SsacConfig,
    randomized: bool,
    /// Randomised masses at the corners of their box (each factor 1 - w or 1 + w).
    mass_corners: bool,
}

impl AcrobotPlant {
    pub fn new(nominal: &AcrobotConfig, design: Lqr, cfg: &SsacConfig) -> Self {
        let switch = Switch::new(design.feedback(), nominal.max_torque, cfg);
        Self {
            nominal: nominal.clone(),
            env: Acrobot::new(nominal.clone()),
            switch,
            design,
            cfg: cfg.clone(),
            randomized: cfg.randomize_masses > 0.0
                || cfg.randomize_velocity.iter().any(|&w| w > 0.0),
            mass_corners: false,
        }
    }

    /// Draws the randomised masses at the corners of their box only.
    pub fn with_mass_corners(mut self, corners: bool) -> Self {
        self.mass_corners = corners;
        self
    }

    fn criterion(&self) -> &Criterion {
        &self.cfg.train_criterion
    }
}

impl Plant for AcrobotPlant {
    type Obs = [f64; 4];

    fn obs_dim(&self) -> usize {
        4
    }
    fn limit(&self) -> f64 {
        self.nominal.max_torque
    }
    fn episode_steps(&self) -> usize {
        self.nominal.episode_steps
    }
    fn reset(&mut self, rng: &mut Rng) -> [f64; 4] {
        if self.randomized {
            let plant = randomized_plant(&self.nominal, &self.cfg, self.mass_corners, rng);
            self.env = Acrobot::new(plant);
        }
        self.env.reset(rng)
    }
    fn step(&mut self, balancing: bool, swingup: f32) -> PlantStep<[f64; 4]> {
        let r = self.env.step(self.switch.command(balancing, swingup));
        PlantStep {
            obs: r.obs,
            truth: r.obs,
            reward: r.reward,
            input: r.torque,
            truncated: r.truncated,
            terminated: false,
        }
    }
    fn is_balanced(&self, observations: &[[f64; 4]]) -> bool {
        self.criterion().is_balanced(observations)
    }
    fn gate_data(&self, n: usize, rng: &mut Rng) -> GateData {
        let steps = n * self.nominal.episode_steps;
        let lqr = self.design.feedback();
        gate::generate(
            &self.cfg.gate,
            &self.nominal,
            lqr,
            self.criterion(),
            steps,
            rng,
        )
    }
    fn label_observations(&self, obs: &[f32], data: &mut GateData) {
        let states: Vec<[f64; 4]> = obs
            .chunks_exact(4)
            .map(|o| [o[0] as f64, o[1] as f64, o[2] as f64, o[3] as f64])
            .collect();
        let labels = gate::robust_labels(
            &self.cfg.gate,
            &states,
            &self.nominal,
            self.design.feedback(),
            self.criterion(),
        );
        for (s, &l) in states.iter().zip(&labels) {
            data.push(s, l);
        }
    }
    fn roa_floor(&self) -> Option<RoaFloor> {
        self.cfg.gate.roa_floor.then(|| {
            RoaFloor::estimate(
                &self.cfg.gate,
                &self.nominal,
                &self.design,
                self.criterion(),
            )
        })
    }
    fn write_gate_maps(&self, gate: &mut Gate, dir: &Path, tag: &str) -> Result<()> {
        let maps = gate::gate_maps(gate, &self.cfg.gate, 101);
        gate::write_gate_maps(dir, &maps, tag)
    }
}

/// The plant of one randomised training episode (`randomize_masses`, `randomize_velocity`),
/// the mass factors at the corners of their box if `mass_corners`.
pub fn randomized_plant(
    nominal: &AcrobotConfig,
    cfg: &SsacConfig,
    mass_corners: bool,
    rng: &mut Rng,
) -> AcrobotConfig {
    let mut plant = nominal.clone();
    let w = cfg.randomize_masses;
    if w > 0.0 {
        plant.m1 *= mass_factor(w, mass_corners, rng);
        plant.m2 *= mass_factor(w, mass_corners, rng);
    }
    for (k, &v) in cfg.randomize_velocity.iter().enumerate() {
        plant.reset_spread[2 + k] = plant.reset_spread[2 + k].max(v);
    }
    plant
}

/// A mass factor of a randomised plant (w > 0): U(1 - w, 1 + w), or with `corners` that draw
/// moved to the nearer corner of the box, 1 - w or 1 + w (one draw either way, so the rest of
/// the episode's stream is the same).
fn mass_factor(w: f64, corners: bool, rng: &mut Rng) -> f64 {
    let f = 1.0 + rng.random_range(-w..w);
    if corners { corner(f, w) } else { f }
}

/// A factor in U(1 - w, 1 + w) moved to the nearer corner of the box.
fn corner(factor: f64, w: f64) -> f64 {
    if factor < 1.0 { 1.0 - w } else { 1.0 + w }
}

/// An observation of a chain system: the first `n` entries of `v`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChainObs {
    v: [f64; MAX_STATE],
    n: usize,
}

impl ChainObs {
    pub fn new(v: [f64; MAX_STATE], n: usize) -> Self {
        Self { v, n }
    }
}

impl AsRef<[f64]> for ChainObs {
    fn as_ref(&self) -> &[f64] {
        &self.v[..self.n]
    }
}

/// The gate's pre-training boxes on a chain system (docs/systems.md#ssac-on-a-system): half
/// the states near the goal, half everywhere.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChainGateBoxes {
    /// Near the goal: each angle ± this (rad)...
    pub near_angle: f64,
    /// ... the cart ± this (m) ...
    pub near_x: f64,
    /// ... and every velocity ± this.
    pub near_velocity: f64,
    /// Everywhere: angles uniform on the circle, the cart anywhere on its rail, link rates ±
    /// this (rad/s) ...
    pub link_rate: f64,
    /// ... and the cart's speed ± this (m/s).
    pub cart_speed: f64,
}

impl Default for ChainGateBoxes {
    fn default() -> Self {
        Self {
            near_angle: 0.3,
            near_x: 0.3,
            near_velocity: 1.0,
            link_rate: 10.0,
            cart_speed: 3.0,
        }
    }
}

/// Perturbed training on a chain system (`[ssac_chain.perturb]`,
/// docs/systems.md#perturbed-training): the perturbations of `ssac robustness` acting during
/// training. The swing-up policy, the gate and the LQR see only the measured state; rewards and
/// T(s) are judged on the true one. All zero (the default): the nominal loop, unchanged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainPerturb {
    /// Std of the noise on the measured positions (rad; m for a cart).
    pub position_noise: f64,
    /// Std of the noise on the measured rates (rad/s; m/s for a cart).
    pub velocity_noise: f64,
    /// Std of the input noise added at every substep, as a fraction of `u_max`.
    pub torque_noise: f64,
    /// Time constant of a first-order motor between the command and the plant (s).
    pub motor: f64,
    /// Measurement delay (s; whole substeps, rounded).
    pub delay: f64,
    /// `fixed`: every episode at these levels; `uniform`: each episode draws every level from
    /// U(0, level), so training sees the whole range up to it.
    pub draw: PerturbDraw,
    /// Label the gate's LQR rollouts under the same perturbation, each rollout's levels drawn
    /// as an episode's (the gate then learns how likely the LQR balances despite it). Off by
    /// default: on the DFKI robots such labels kept G below the hand-over threshold everywhere
    /// and the LQR never took over (docs/systems.md#perturbed-training).
    pub gate: bool,
}

/// How [`TrainPerturb`]'s levels are drawn per episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PerturbDraw {
    #[default]
    Fixed,
    Uniform,
}

impl Default for TrainPerturb {
    fn default() -> Self {
        Self {
            position_noise: 0.0,
            velocity_noise: 0.0,
            torque_noise: 0.0,
            motor: 0.0,
            delay: 0.0,
            draw: PerturbDraw::Fixed,
            gate: false,
        }
    }
}

impl TrainPerturb {
    fn levels(&self) -> [(&'static str, f64); 5] {
        [
            ("position_noise", self.position_noise),
            ("velocity_noise", self.velocity_noise),
            ("torque_noise", self.torque_noise),
            ("motor", self.motor),
            ("delay", self.delay),
        ]
    }

    /// Some level is on.
    pub fn is_active(&self) -> bool {
        self.levels().iter().any(|&(_, v)| v > 0.0)
    }

    pub fn validate(&self, section: &str) -> Result<(), String> {
        for (name, v) in self.levels() {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "{section}.perturb.{name} = {v}, expected a finite level >= 0"
                ));
            }
        }
        Ok(())
    }

    /// The perturbation at these levels times `scale` (one factor per level), on a plant with
    /// substep `dt`.
    fn perturbation(&self, scale: [f64; 5], dt: f64) -> Perturbation {
        Perturbation {
            position_noise: self.position_noise * scale[0],
            velocity_noise: self.velocity_noise * scale[1],
            torque_noise: self.torque_noise * scale[2],
            motor_tau: self.motor * scale[3],
            delay: (self.delay * scale[4] / dt).round() as usize,
            ..Perturbation::default()
        }
    }
}

/// The perturbed loop of one training episode.
struct Perturbed {
    world: PerturbedChain,
    /// Draws the episode's noise (seeded from the run's stream at the reset).
    rng: Rng,
    /// What the controller sees next.
    measured: [f64; MAX_STATE],
}

/// A chain system (`--env NAME` or a TOML file), balanced by its LQR at every substep.
pub struct ChainPlant {
    sys: Arc<System>,
    env: ChainEnv,
    gain: Gain,
    boxes: ChainGateBoxes,
    /// Domain randomisation (`ssac_chain.randomize_masses`): every training episode's plant
    /// has each link mass and the cart's mass times U(1 - w, 1 + w); the LQR, the gate's
    /// labels and the evaluation stay nominal.
    randomize_masses: f64,
    /// The randomised masses at the corners of their box (each factor 1 - w or 1 + w).
    mass_corners: bool,
    /// Randomised centres of mass, inertias and damping (`ssac_chain.randomize_model`).
    randomize_model: ModelRandomization,
    /// Perturbed training (`ssac_chain.perturb`), and the episode's loop when it is on.
    perturb: TrainPerturb,
    perturbed: Option<Perturbed>,
    /// The swing-up's observations carry the applied input (`ssac_chain.observe_input`).
    observe_input: bool,
}

impl ChainPlant {
    pub fn new(sys: Arc<System>) -> Result<Self, LqrError> {
        let gain = SystemLqr::design(&sys)?.gain();
        Ok(Self {
            env: ChainEnv::new(sys.clone()),
            sys,
            gain,
            boxes: ChainGateBoxes::default(),
            randomize_masses: 0.0,
            mass_corners: false,
            randomize_model: ModelRandomization::default(),
            perturb: TrainPerturb::default(),
            perturbed: None,
            observe_input: false,
        })
    }

    /// With the applied input in the swing-up's observations (the system's input slot, whose
    /// existence [`check_chain_settings`] checks).
    pub fn with_observed_input(mut self, on: bool) -> Self {
        self.observe_input = on;
        self
    }

    /// With perturbed training episodes (and gate labels, if `p.gate`).
    pub fn with_perturbation(mut self, p: TrainPerturb) -> Self {
        self.perturb = p;
        self
    }

    /// The perturbation of one episode (or one gate label's rollout): the levels, or under
    /// `draw = "uniform"` each level times U(0, 1) (five draws from `rng`).
    fn draw_perturbation(&self, rng: &mut Rng) -> Perturbation {
        let scale = match self.perturb.draw {
            PerturbDraw::Fixed => [1.0; 5],
            PerturbDraw::Uniform => std::array::from_fn(|_| rng.random_range(0.0..1.0)),
        };
        self.perturb.perturbation(scale, self.sys.dt())
    }

    /// With per-episode mass randomisation of half-width `w` (relative).
    pub fn with_randomized_masses(mut self, w: f64) -> Self {
        self.randomize_masses = w;
        self
    }

    /// Draws the randomised masses at the corners of their box only.
    pub fn with_mass_corners(mut self, corners: bool) -> Self {
        self.mass_corners = corners;
        self
    }

    /// With per-episode randomisation of the centres of mass, inertias and damping.
    pub fn with_randomized_model(mut self, r: ModelRandomization) -> Self {
        self.randomize_model = r;
        self
    }

    /// The plant of one randomised episode: masses times U(1 - w, 1 + w), one draw each, then
    /// (`randomize_model`) each link's lc, inertia and damping, one draw each where on.
    fn randomized(&self, rng: &mut Rng) -> Result<System, String> {
        let mut spec = self.sys.spec().clone();
        let w = self.randomize_masses;
        if w > 0.0 {
            for m in spec.m.iter_mut().chain(spec.m_cart.as_mut()) {
                *m *= mass_factor(w, self.mass_corners, rng);
            }
        }
        let r = &self.randomize_model;
        let n = spec.m.len();
        for (w, v) in [(r.lc, &mut spec.lc), (r.inertia, &mut spec.inertia)] {
            if w > 0.0 {
                v.iter_mut()
                    .for_each(|x| *x *= 1.0 + rng.random_range(-w..w));
            }
        }
        if let [lo, hi] = r.damping[..] {
            let d = spec.joint_damping.get_or_insert_with(|| vec![0.0; n]);
            d.iter_mut().for_each(|x| {
                *x += if lo < hi {
                    rng.random_range(lo..hi)
                } else {
                    lo
                }
            });
        }
        System::new(spec)
    }

    /// Initial states for the gate's labels: the first half near the goal, the rest
    /// everywhere (in the state's order, one draw per coordinate).
    pub fn sample_states(&self, n: usize, rng: &mut Rng) -> Vec<Vec<f64>> {
        let dim = self.sys.state_dim();
        let nc = dim / 2;
        let b = &self.boxes;
        let x_max = self.sys.x_max().unwrap_or(0.0);
        let sym = gate::symmetric;
        (0..n)
            .map(|k| {
                (0..dim)
                    .map(|i| {
                        // Coordinate i, or the rate of coordinate i - nc.
                        let angular = self.sys.is_angle(i % nc);
                        match (k < n / 2, i < nc, angular) {
                            (true, true, true) => sym(rng, b.near_angle),
                            (true, true, false) => sym(rng, b.near_x),
                            (true, false, _) => sym(rng, b.near_velocity),
                            (false, true, true) => rng.random_range(-PI..PI),
                            (false, true, false) => sym(rng, x_max),
                            (false, false, true) => sym(rng, b.link_rate),
                            (false, false, false) => sym(rng, b.cart_speed),
                        }
                    })
                    .collect()
            })
            .collect()
    }

    /// T(LQR episode) from each initial state, in parallel chunks of the batched system (the
    /// states are fixed up front, so the labels do not depend on the number of threads).
    /// An estimate of the LQR's region of attraction on this system, `{obs : obs' P obs <
    /// rho}` (P the Riccati solution): `n` states sampled near the goal (the gate's near-goal
    /// box, from a fixed stream), labelled by LQR episodes; rho is the smallest level of a state
    /// the LQR fails from (the largest sublevel set holding no observed failure). The
    /// region-of-attraction switch of DFKI's SAC-LQR (`--switch roa`) uses it.
    pub fn roa_estimate(&self, n: usize) -> Result<ChainRoa, LqrError> {
        let lqr = SystemLqr::design(&self.sys)?;
        let dim = self.sys.state_dim();
        let mut rng = crate::rng::stream(0, "chain-lqr-region-of-attraction");
        // sample_states puts the first half near the goal.
        let states: Vec<Vec<f64>> = self
            .sample_states(2 * n, &mut rng)
            .into_iter()
            .take(n)
            .collect();
        let labels = self.label_states(&states);
        let p: Vec<Vec<f64>> = (0..dim)
            .map(|i| (0..dim).map(|j| lqr.p[(i, j)]).collect())
            .collect();
        let mut roa = ChainRoa {
            p,
            rho: f64::INFINITY,
            samples: n,
            recall: 0.0,
        };
        let mut o = [0.0; MAX_STATE];
        let levels: Vec<f64> = states
            .iter()
            .map(|s| {
                self.sys.observe(s, &mut o);
                roa.level(&o[..dim])
            })
            .collect();
        (roa.rho, roa.recall) = gate::largest_safe_level(&levels, &labels);
        Ok(roa)
    }

    pub fn label_states(&self, states: &[Vec<f64>]) -> Vec<bool> {
        const CHUNK: usize = 1024;
        if self.perturb.is_active() && self.perturb.gate {
            // One scalar perturbed rollout per state, its levels drawn as a training episode's
            // and its noise seeded by the state itself: the labels depend neither on the
            // threads nor on what was labelled before.
            return states
                .par_iter()
                .map(|state| {
                    let mut rng = crate::rng::seeded(content_seed(state));
                    let p = self.draw_perturbation(&mut rng);
                    let mut lqr = LqrOnly(self.gain);
                    run_perturbed_chain(
                        &self.sys,
                        &mut lqr,
                        std::slice::from_ref(state),
                        &p,
                        &mut rng,
                    )
                    // The nominal model has no mismatch to refuse.
                    .is_ok_and(|(flags, _)| flags[0])
                })
                .collect();
        }
        states
            .par_chunks(CHUNK)
            .flat_map_iter(|chunk| {
                let mut lqr = LqrOnly(self.gain);
                run_episodes(&self.sys, &mut lqr, chunk)
                    .into_iter()
                    .map(|e| e.balanced)
            })
            .collect()
    }
}

impl Plant for ChainPlant {
    type Obs = ChainObs;

    fn obs_dim(&self) -> usize {
        self.sys.state_dim() + self.observe_input as usize
    }
    fn gate_dim(&self) -> usize {
        self.sys.state_dim()
    }
    fn limit(&self) -> f64 {
        self.sys.hold_limit()
    }
    fn episode_steps(&self) -> usize {
        self.sys.episode_steps()
    }
    fn reset(&mut self, rng: &mut Rng) -> ChainObs {
        if self.randomize_masses > 0.0 || self.randomize_model.is_active() {
            // Factors within ±w < 100% keep a valid system's masses, lc and inertias positive
            // (or zero where they were), and damping may be negative, so every draw is valid.
            let plant = self.randomized(rng).unwrap_or_else(|_| (*self.sys).clone());
            self.env = ChainEnv::new(Arc::new(plant));
        }
        if !self.perturb.is_active() {
            self.env.reset_random(rng);
            return ChainObs::new(self.env.obs(), self.obs_dim());
        }
        let p = self.draw_perturbation(rng);
        let init = self.env.system().sample_reset(rng);
        let mut episode_rng = crate::rng::seeded(rng.random());
        // The episode's plant (masses randomised, or the nominal one) has no mismatch to refuse.
        let mut world = PerturbedChain::new(self.env.system(), &p)
            .unwrap_or_else(|e| unreachable!("a perturbation without a model mismatch: {e}"));
        world.reset(&init, &mut episode_rng);
        let measured = world.measure(&mut episode_rng);
        self.perturbed = Some(Perturbed {
            world,
            rng: episode_rng,
            measured,
        });
        ChainObs::new(measured, self.obs_dim())
    }
    fn step(&mut self, balancing: bool, swingup: f32) -> PlantStep<ChainObs> {
        let input = if balancing {
            Input::Feedback(self.gain)
        } else {
            Input::Hold(self.sys.hold_limit() * swingup as f64)
        };
        // The truth T(s) judges is the state; the swing-up's observation may add the input.
        let (dim, obs_dim) = (self.sys.state_dim(), self.obs_dim());
        if let Some(e) = self.perturbed.as_mut() {
            let mean = e.world.step(input, &e.measured, &mut e.rng);
            e.measured = e.world.measure(&mut e.rng);
            return PlantStep {
                obs: ChainObs::new(e.measured, obs_dim),
                truth: ChainObs::new(e.world.obs(), dim),
                reward: e.world.plant().reward(e.world.state()),
                input: mean,
                truncated: e.world.steps() >= self.sys.episode_steps(),
                terminated: e.world.failed(),
            };
        }
        let r = self.env.step(input);
        PlantStep {
            obs: ChainObs::new(r.obs, obs_dim),
            truth: ChainObs::new(r.obs, dim),
            reward: r.reward,
            input: r.input,
            truncated: r.truncated,
            terminated: r.terminated,
        }
    }
    fn step_handing_over(
        &mut self,
        swingup: f32,
        hand_over: &mut dyn FnMut(&[f64]) -> bool,
    ) -> (PlantStep<ChainObs>, bool) {
        if self.perturbed.is_some() {
            return (self.step(false, swingup), false);
        }
        let u = self.sys.hold_limit() * swingup as f64;
        let (r, handed) = self.env.step_handing_over(u, self.gain, hand_over);
        let step = PlantStep {
            obs: ChainObs::new(r.obs, self.obs_dim()),
            truth: ChainObs::new(r.obs, self.sys.state_dim()),
            reward: r.reward,
            input: r.input,
            truncated: r.truncated,
            terminated: r.terminated,
        };
        (step, handed)
    }
    fn is_balanced(&self, observations: &[ChainObs]) -> bool {
        self.sys.is_balanced(observations)
    }
    fn gate_data(&self, n: usize, rng: &mut Rng) -> GateData {
        let states = self.sample_states(n, rng);
        let labels = self.label_states(&states);
        let mut data = GateData::new(self.gate_dim());
        let mut o = [0.0; MAX_STATE];
        for (s, &l) in states.iter().zip(&labels) {
            self.sys.observe(s, &mut o);
            data.push(&o, l);
        }
        data
    }
    fn label_observations(&self, obs: &[f32], data: &mut GateData) {
        let states: Vec<Vec<f64>> = obs
            .chunks_exact(self.gate_dim())
            .map(|o| o.iter().map(|&x| x as f64).collect())
            .collect();
        let labels = self.label_states(&states);
        for (s, &l) in states.iter().zip(&labels) {
            data.push(s, l);
        }
    }
    fn roa_floor(&self) -> Option<RoaFloor> {
        None
    }
    /// G over the system's balance-map slice (the rest at the goal): `gate_map_{tag}_slice`.
    fn write_gate_maps(&self, gate: &mut Gate, dir: &Path, tag: &str) -> Result<()> {
        let (x, y, starts) = map_starts(&self.sys, 101);
        let dim = self.gate_dim();
        let mut obs = Vec::with_capacity(dim * starts.len());
        let mut o = [0.0; MAX_STATE];
        for s in &starts {
            self.sys.observe(s, &mut o);
            obs.extend(o[..dim].iter().map(|&v| v as f32));
        }
        let mut p = vec![0.0f32; starts.len()];
        gate.probabilities(&obs, &mut p);
        let g: Vec<Vec<f64>> = p
            .chunks(y.len().max(1))
            .map(|r| r.iter().map(|&v| v as f64).collect())
            .collect();
        let names = self.sys.map_slice().names;
        let map = gate::GateMap {
            slice: "the balance-map slice, the rest at the goal".into(),
            x_name: names[0].clone(),
            y_name: names[1].clone(),
            x,
            y,
            g,
        };
        let stem = dir.join(format!("gate_map_{tag}_slice"));
        write_json(&stem.with_extension("json"), &map)?;
        plots::heatmap(
            &stem,
            &map.x,
            &map.y,
            &map.g,
            &format!("Gate G(s) {tag} training on {}", self.sys.name()),
            &map.x_name,
            &map.y_name,
            "G(s)",
            (0.0, 1.0),
        )
    }
}

/// A seed from the bits of a state (FNV-1a).
fn content_seed(state: &[f64]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for x in state {
        for b in x.to_bits().to_le_bytes() {
            h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// A chain system's LQR region-of-attraction estimate ([`ChainPlant::roa_estimate`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChainRoa {
    /// The Riccati solution P (n x n, the state's order).
    pub p: Vec<Vec<f64>>,
    pub rho: f64,
    /// Sampled near-goal states, and the fraction of those the LQR balances that lie inside.
    pub samples: usize,
    pub recall: f64,
}

impl ChainRoa {
    /// `obs' P obs` (the goal is 0).
    pub fn level(&self, obs: &[f64]) -> f64 {
        let mut v = 0.0;
        for (i, row) in self.p.iter().enumerate() {
            for (j, pij) in row.iter().enumerate() {
                v += obs[i] * pij * obs[j];
            }
        }
        v
    }
}

/// Settings that exist only for the paper acrobot, refused on a chain system (whose gate
/// samples [`ChainGateBoxes`] rather than `ssac.gate.near_top`).
pub fn check_chain_settings(cfg: &SsacConfig, sys: &System) -> Result<(), String> {
    // Named as the `[ssac_chain]` keys that set them.
    let acrobot_only = [
        (
            "ssac_chain.randomize_velocity",
            cfg.randomize_velocity.iter().any(|&w| w != 0.0),
        ),
        ("ssac_chain.gate.roa_floor", cfg.gate.roa_floor),
        ("ssac_chain.gate.label_masses", cfg.gate.label_masses != 0.0),
        ("ssac_chain.gate.label_steps", cfg.gate.label_steps != 0),
        (
            "ssac_chain.deploy_lqr_angle_weight",
            cfg.deploy_lqr_angle_weight != 1.0,
        ),
        (
            "ssac_chain.select.randomize_velocity",
            cfg.select.randomize_velocity.iter().any(|&w| w != 0.0),
        ),
    ];
    for (key, set) in acrobot_only {
        if set {
            return Err(format!(
                "{key} is the paper acrobot's; it is not available on {}",
                sys.name()
            ));
        }
    }
    if cfg.observe_input && sys.input_slot().is_none() {
        return Err(format!(
            "ssac_chain.observe_input shows the swing-up the input its low-pass applies; {} has \
             {}: set env.hold_lowpass (s) or turn observe_input off",
            sys.name(),
            if sys.state_dim() < crate::env::chain::MAX_STATE {
                "no held-input low-pass"
            } else {
                "no room for it (its state fills the observation)"
            }
        ));
    }
    if cfg.gate_every_substep && cfg.perturb.is_active() {
        return Err(
            "ssac_chain.gate_every_substep checks the true state at every substep; it does not \
             combine with ssac_chain.perturb (measured states): turn one off"
                .into(),
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `with_mass_corners`: every mass factor is 1 - w or 1 + w, and both occur.
    #[test]
    fn mass_corners_are_the_vertices_of_the_box() {
        let sys = Arc::new(crate::env::system::builtin("cartpole").expect("built-in"));
        let plant = ChainPlant::new(sys.clone())
            .expect("LQR")
            .with_randomized_masses(0.1)
            .with_mass_corners(true);
        let mut rng = crate::rng::seeded(5);
        let (mut low, mut high) = (0, 0);
        for _ in 0..100 {
            let p = plant.randomized(&mut rng).expect("valid");
            let f = p.spec().m[0] / sys.spec().m[0];
            assert!((f - 0.9).abs() < 1e-12 || (f - 1.1).abs() < 1e-12, "{f}");
            (low, high) = (low + (f < 1.0) as usize, high + (f > 1.0) as usize);
        }
        assert!(low > 30 && high > 30, "{low} low, {high} high");
        // The acrobot's plant draws its corners through the same factor.
        let nominal = crate::env::AcrobotConfig::default();
        let cfg = SsacConfig {
            randomize_masses: 0.1,
            ..SsacConfig::default()
        };
        for _ in 0..20 {
            let p = randomized_plant(&nominal, &cfg, true, &mut rng);
            for f in [p.m1 / nominal.m1, p.m2 / nominal.m2] {
                assert!((f - 0.9).abs() < 1e-12 || (f - 1.1).abs() < 1e-12, "{f}");
            }
        }
        assert_eq!(corner(0.95, 0.1), 0.9);
        assert_eq!(corner(1.0, 0.1), 1.1);
    }

    /// `env.hold_limit`: the swing-up's action `a` is the input `hold_limit · a`, also in a
    /// step that may hand over; the LQR keeps the whole `u_max`, and an LQR step's stored
    /// action is its input over the swing-up's range, clipped to [−1, 1]. Absent: `u_max`.
    #[test]
    fn hold_limit_scales_the_swingup_and_leaves_the_lqr_its_range() {
        let base = crate::env::system::builtin("pendubot-realaigym").expect("built-in");
        assert_eq!(
            ChainPlant::new(Arc::new(base.clone()))
                .expect("LQR")
                .limit(),
            6.0
        );
        let sys = base
            .with_overrides(&["env.hold_limit=3".into()])
            .expect("hold_limit is a field");
        let mut plant = ChainPlant::new(Arc::new(sys)).expect("LQR");
        assert_eq!(plant.limit(), 3.0);
        plant.reset(&mut crate::rng::seeded(1));
        let s = plant.step(false, 0.5);
        assert!((s.input - 1.5).abs() < 1e-12, "{}", s.input);
        let (s, handed) = plant.step_handing_over(-1.0, &mut |_| false);
        assert!(!handed && (s.input + 3.0).abs() < 1e-12, "{}", s.input);
        // Off the goal where the LQR asks for 30 N m, it gets u_max for most of the agent step:
        // beyond the swing-up's range.
        // (The goal is the zero state and u = −K x.)
        let mut x = plant.sys.goal();
        x[0] = -30.0 / plant.gain.k[0];
        plant.env.reset_to(&x);
        let s = plant.step(true, 0.0);
        assert!(s.input.abs() > 4.0 && s.input.abs() <= 6.0, "{}", s.input);
        let stored = crate::algo::ssac::step_action(true, s.input, plant.limit(), 0.0);
        assert_eq!(stored.abs(), 1.0);
    }

    /// `randomize_masses` on a chain system: each episode's masses within ±w of nominal, all
    /// different draws, the rest of the system unchanged; w = 0 keeps the nominal plant.
    #[test]
    fn randomized_chain_plants_vary_the_masses_only() {
        let sys = Arc::new(crate::env::system::builtin("double-cartpole").expect("built-in"));
        let plant = ChainPlant::new(sys.clone())
            .expect("LQR")
            .with_randomized_masses(0.2);
        let mut rng = crate::rng::seeded(4);
        let nominal = sys.spec();
        let mut seen = Vec::new();
        for _ in 0..200 {
            let p = plant.randomized(&mut rng).expect("valid");
            let spec = p.spec();
            let ms: Vec<f64> = spec.m.iter().chain(spec.m_cart.iter()).copied().collect();
            let nom: Vec<f64> = nominal
                .m
                .iter()
                .chain(nominal.m_cart.iter())
                .copied()
                .collect();
            for (m, n) in ms.iter().zip(&nom) {
                assert!((m / n - 1.0).abs() <= 0.2, "{m} vs {n}");
            }
            assert_eq!(
                (&spec.l, &spec.lc, spec.u_max),
                (&nominal.l, &nominal.lc, nominal.u_max)
            );
            seen.push(ms);
        }
        let spread = seen.iter().map(|m| m[0]).fold(f64::MIN, f64::max)
            - seen.iter().map(|m| m[0]).fold(f64::MAX, f64::min);
        assert!(spread > 0.3 * nominal.m[0], "the masses vary: {spread}");
        // The training loop's reset swaps the plant only when w > 0.
        let mut nominal_plant = ChainPlant::new(sys.clone()).expect("LQR");
        let mut a = crate::rng::seeded(9);
        let mut b = crate::rng::seeded(9);
        nominal_plant.reset(&mut a);
        let mut env = ChainEnv::new(sys.clone());
        env.reset_random(&mut b);
        assert_eq!(
            nominal_plant.env.state(),
            env.state(),
            "w = 0 draws nothing extra"
        );
    }

    /// `randomize_model` on the DFKI acrobot: each link's lc and inertia within ±w of
    /// nominal, each joint's damping within [lo, hi] of nominal (here ±0.1, so sometimes
    /// negative), the masses untouched without `randomize_masses`; with masses on too, the
    /// masses draw exactly as without the model's randomisation (so earlier runs reproduce).
    #[test]
    fn randomized_models_vary_lc_inertia_and_damping() {
        let sys = Arc::new(crate::env::system::builtin("acrobot-realaigym").expect("built-in"));
        let r = ModelRandomization {
            lc: 0.25,
            inertia: 0.2,
            damping: vec![-0.1, 0.1],
        };
        let plant = ChainPlant::new(sys.clone())
            .expect("LQR")
            .with_randomized_model(r.clone());
        let nominal = sys.spec();
        let nominal_d = [0.0; 2];
        let mut rng = crate::rng::seeded(11);
        let (mut negative, mut lc_spread) = (0, (f64::MAX, f64::MIN));
        for _ in 0..200 {
            let p = plant.randomized(&mut rng).expect("valid");
            let spec = p.spec();
            assert_eq!(spec.m, nominal.m);
            for i in 0..2 {
                let f = spec.lc[i] / nominal.lc[i];
                assert!((f - 1.0).abs() <= 0.25, "lc factor {f}");
                let g = spec.inertia[i] / nominal.inertia[i];
                assert!((g - 1.0).abs() <= 0.2, "inertia factor {g}");
                let d = spec.joint_damping.as_ref().expect("drawn")[i] - nominal_d[i];
                assert!(d.abs() <= 0.1, "damping {d}");
                negative += usize::from(d < 0.0);
            }
            lc_spread = (lc_spread.0.min(spec.lc[0]), lc_spread.1.max(spec.lc[0]));
        }
        assert!(
            negative > 100 && negative < 300,
            "{negative} negative of 400"
        );
        assert!(
            lc_spread.1 - lc_spread.0 > 0.3 * nominal.lc[0],
            "{lc_spread:?}"
        );
        // The masses' draws come first and are unchanged by the model's.
        let masses = ChainPlant::new(sys.clone())
            .expect("LQR")
            .with_randomized_masses(0.2);
        let both = ChainPlant::new(sys.clone())
            .expect("LQR")
            .with_randomized_masses(0.2)
            .with_randomized_model(r.clone());
        let (mut a, mut b) = (crate::rng::seeded(3), crate::rng::seeded(3));
        assert_eq!(
            masses.randomized(&mut a).expect("valid").spec().m,
            both.randomized(&mut b).expect("valid").spec().m
        );
        // Bad half-widths are refused with the key's name.
        for bad in [
            ModelRandomization {
                lc: 1.0,
                ..r.clone()
            },
            ModelRandomization {
                inertia: -0.1,
                ..r.clone()
            },
            ModelRandomization {
                damping: vec![0.1, -0.1],
                ..r.clone()
            },
            ModelRandomization {
                damping: vec![f64::NAN, 0.1],
                ..r.clone()
            },
            ModelRandomization {
                damping: vec![0.1],
                ..r.clone()
            },
        ] {
            let cfg = SsacConfig {
                randomize_model: bad,
                ..SsacConfig::default()
            };
            let e = cfg.validate("ssac_chain").expect_err("refused");
            assert!(e.contains("ssac_chain.randomize_model."), "{e}");
        }
    }

    /// Perturbed training with a delay of one agent step and no noise: the policy sees the
    /// true observation one step late, rewards and T(s) follow the true state; with velocity
    /// noise the measurement differs from the truth, reproducibly for one seed.
    #[test]
    fn perturbed_training_measures_late_and_noisy_and_judges_the_truth() {
        let sys = Arc::new(crate::env::system::builtin("pendubot-realaigym").expect("built-in"));
        let step_s = sys.dt() * sys.substeps() as f64;
        let delayed = TrainPerturb {
            delay: step_s,
            ..TrainPerturb::default()
        };
        let mut plant = ChainPlant::new(sys.clone())
            .expect("LQR")
            .with_perturbation(delayed);
        let mut rng = crate::rng::seeded(3);
        let first = plant.reset(&mut rng);
        let mut truth = vec![first];
        for k in 0..20 {
            let push = if k < 10 { 0.7 } else { -0.4 };
            let r = plant.step(false, push);
            // The measurement after step k is the true state after step k - 1.
            assert_eq!(r.obs.as_ref(), truth[k].as_ref(), "step {k}");
            let world = &plant.perturbed.as_ref().expect("perturbed").world;
            assert_eq!(
                r.truth.as_ref(),
                &world.obs()[..sys.state_dim()],
                "step {k}"
            );
            assert_eq!(
                r.reward,
                sys.reward(world.state()),
                "the true state's reward"
            );
            assert_eq!((world.steps(), r.truncated), (k + 1, false));
            truth.push(r.truth);
        }

        let noisy = TrainPerturb {
            velocity_noise: 0.1,
            draw: PerturbDraw::Uniform,
            ..TrainPerturb::default()
        };
        let run = |seed| {
            let mut p = ChainPlant::new(sys.clone())
                .expect("LQR")
                .with_perturbation(noisy.clone());
            let mut rng = crate::rng::seeded(seed);
            p.reset(&mut rng);
            let mut out = Vec::new();
            for _ in 0..10 {
                let r = p.step(true, 0.0);
                out.push((r.obs.as_ref().to_vec(), r.truth.as_ref().to_vec()));
            }
            out
        };
        let a = run(5);
        assert_eq!(a, run(5), "reproducible");
        assert_ne!(a, run(6));
        for (measured, truth) in &a {
            assert_eq!(measured[..2], truth[..2], "positions are exact");
            assert_ne!(measured[2..], truth[2..], "rates are noisy");
        }
    }

    /// Gate labels under the training perturbation: reproducible, and velocity noise the LQR
    /// cannot hold through makes fewer states balance than nominal labels; `gate = false`
    /// (the default) keeps the nominal labels.
    #[test]
    fn perturbed_gate_labels_are_harder_and_reproducible() {
        let sys = Arc::new(crate::env::system::builtin("cartpole").expect("built-in"));
        let nominal = ChainPlant::new(sys.clone()).expect("LQR");
        let states: Vec<Vec<f64>> = nominal
            .sample_states(4000, &mut crate::rng::seeded(11))
            .into_iter()
            .take(2000)
            .collect();
        let count = |l: &[bool]| l.iter().filter(|&&b| b).count();
        let base = nominal.label_states(&states);
        let p = TrainPerturb {
            velocity_noise: 0.2,
            gate: true,
            ..TrainPerturb::default()
        };
        let noisy = ChainPlant::new(sys.clone())
            .expect("LQR")
            .with_perturbation(p.clone());
        let labels = noisy.label_states(&states);
        assert_eq!(labels, noisy.label_states(&states), "reproducible");
        assert!(
            count(&labels) + 100 < count(&base),
            "{} of 2000 balance under noise, {} nominal",
            count(&labels),
            count(&base)
        );
        // Under `uniform` each rollout draws its levels: milder on average than the full ones.
        let drawn = ChainPlant::new(sys.clone())
            .expect("LQR")
            .with_perturbation(TrainPerturb {
                draw: PerturbDraw::Uniform,
                ..p.clone()
            });
        let drawn = count(&drawn.label_states(&states));
        assert!(
            drawn > count(&labels) + 50 && drawn < count(&base),
            "uniform {drawn}, full {}, nominal {}",
            count(&labels),
            count(&base)
        );
        let unlabelled = ChainPlant::new(sys)
            .expect("LQR")
            .with_perturbation(TrainPerturb { gate: false, ..p });
        assert_eq!(unlabelled.label_states(&states), base);
        assert!(
            TrainPerturb {
                delay: -0.1,
                ..TrainPerturb::default()
            }
            .validate("s")
            .is_err()
        );
        assert!(
            TrainPerturb {
                motor: f64::NAN,
                ..TrainPerturb::default()
            }
            .validate("s")
            .is_err()
        );
    }

    /// The region-of-attraction estimate holds what the LQR balances: fresh near-goal states
    /// (another stream than the estimate's) inside the level set are balanced.
    #[test]
    fn the_roa_estimate_holds_states_the_lqr_balances() {
        for name in ["acrobot-realaigym", "pendubot-realaigym", "cartpole"] {
            let sys = Arc::new(crate::env::system::builtin(name).expect("built-in"));
            let plant = ChainPlant::new(sys.clone()).expect("LQR");
            let roa = plant.roa_estimate(4000).expect("estimate");
            assert!(
                roa.rho.is_finite() && roa.rho > 0.0,
                "{name}: rho {}",
                roa.rho
            );
            assert!((0.0..=1.0).contains(&roa.recall), "{name}");
            let mut rng = crate::rng::seeded(77);
            let dim = sys.state_dim();
            let mut o = [0.0; MAX_STATE];
            let inside: Vec<Vec<f64>> = plant
                .sample_states(20_000, &mut rng)
                .into_iter()
                .take(10_000)
                .filter(|s| {
                    sys.observe(s, &mut o);
                    roa.level(&o[..dim]) < roa.rho
                })
                .collect();
            assert!(inside.len() >= 50, "{name}: {} inside", inside.len());
            let labels = plant.label_states(&inside);
            let ok = labels.iter().filter(|&&b| b).count() as f64 / labels.len() as f64;
            assert!(
                ok >= 0.98,
                "{name}: the LQR balances {ok} of the states inside"
            );
        }
    }
}
