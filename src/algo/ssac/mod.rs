//! Switched Soft Actor-Critic (the paper's §III, docs/algorithms.md#ssac).
//!
//! The policy is a gate, a balance controller and a swing-up controller: once per agent step
//! the gate G (through a hysteresis) decides who is in charge; the LQR then acts at every
//! substep, or the SAC swing-up policy's torque is held for the agent step. Training:
//!
//! 1. gate pre-training on labelled LQR rollouts ([`super::gate`]);
//! 2. exploration episodes with uniform random swing-up actions (gate and LQR active);
//! 3. SSAC episodes; every episode goes to `D_all`, balanced ones to `D_bal` too; replay
//!    batches are drawn from `D_all` with probability p, else from `D_bal`; the gate gets
//!    labels from every episode in which it handed over, and is refit periodically.

pub mod gate;
pub mod plant;
pub mod replay;
pub mod select;
pub mod switch;

pub use plant::{AcrobotPlant, ChainPlant, ChainRoa, PerturbDraw, Plant, TrainPerturb};
pub use switch::{ChainSwitchedPolicy, Switch, SwitchedPolicy, hysteresis};

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::HumanCount;
use rand::Rng as _;
use serde::{Deserialize, Serialize};

use crate::algo::offpolicy::buffer::Batch;
use crate::algo::run::{
    LoopRecord, Metrics, Progress, RunOptions, WALL_TIME, check_finite, checkpoint_path,
    interrupted, phase_label, recent_mean, stop_requested,
};
use crate::algo::sac::{DeterministicPolicy, SacConfig, SacLearner};
use crate::algo::task::Task;
use crate::control::{Lqr, LqrConfig};
use crate::env::{System, write_obs};
use crate::eval::Criterion;
use crate::io::write_json;
use crate::nn::{Mlp, TensorStore};
use crate::report::plots;
use crate::rng::{self, Rng};
use gate::{
    Gate, GateConfig, GateData, GateFit, GateQuality, OnlineLabels, PosWeightBasis, RoaFloor,
};
use replay::{End, SplitReplay};
use select::{SelectConfig, SelectPlants, Selection};
use std::sync::Arc;

/// SSAC's hyperparameters (docs/algorithms.md#ssac-settings; the appendix of the paper).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SsacConfig {
    /// Environment steps of the whole run, counting the gate pre-training rollouts.
    pub total_steps: usize,
    /// Probability that a replay batch is drawn from `D_all` (else from `D_bal`, the
    /// balanced episodes): the paper's needle lookup probability p.
    pub needle_lookup_prob: f64,
    /// The balance controller takes over when G rises above this...
    pub hysteresis_on: f64,
    /// ...and hands back when G falls below this.
    pub hysteresis_off: f64,
    /// The hysteresis `[on, off]` the trained policy runs with — evaluation, the policy
    /// selection, export — where it differs from training's (`hysteresis_on`,
    /// `hysteresis_off`); `[]`: the same as training's (`--preset paper`, chain systems).
    /// The default `[0.8, 0.5]` (docs/algorithms.md#deployed-hysteresis) hands over at G > 0.8:
    /// the online refits leave the gate under-confident (held-out recall of G > 0.9 falls to
    /// 0.04), and under a mass error the swing-up policy can circle near the top in states
    /// the LQR catches but where G stays below 0.9.
    pub deploy_hysteresis: Vec<f64>,
    /// The weight of the angles in the LQR the trained policy runs with — evaluation, export,
    /// every command that loads the run — relative to training's `[lqr] q`: the design uses
    /// `S Q S` with `S = diag(√w, √w, 1, 1)` (the angle block times `w`, the angle–velocity
    /// blocks times `√w`). 1 (`--preset paper`, chain systems): training's LQR. The default 2
    /// (docs/algorithms.md#deployed-lqr) moves the paper LQR's slowest closed-loop pole from
    /// −1.0 to −1.41 1/s, so a hand-over settles sooner, also under a ±10% mass error. Training,
    /// the gate's labels and the policy selection use `[lqr]` as it is.
    pub deploy_lqr_angle_weight: f64,
    /// Store the steps the LQR was in charge in the replay buffers (as the authors did),
    /// with the LQR's mean torque over the agent step as the action.
    pub store_balance_steps: bool,
    /// T(s) during training: which episodes go to `D_bal` and how gate data is labelled
    /// (the authors' run script used L1 < 0.25). The evaluation always uses `[criterion]`.
    pub train_criterion: Criterion,
    /// The swing-up SAC: networks, losses and update schedule. `learning_starts` is the
    /// number of exploration steps after the gate pre-training.
    pub sac: SacConfig,
    /// The gate: network, data, training.
    pub gate: GateConfig,
    /// Domain randomisation of the training episodes: each episode's plant has m1 and m2
    /// scaled by independent factors U(1 - w, 1 + w). 0 (the default): the nominal plant. The
    /// LQR and the gate's pre-training data stay nominal.
    pub randomize_masses: f64,
    /// Half-widths of uniform initial velocities (th1dot, th2dot) of the training episodes'
    /// resets, on top of `env.reset_spread`. 0 (the default): the reset of docs/model.md#reset.
    pub randomize_velocity: [f64; 2],
    /// Policy selection: the run ends with the best of its late policies on training-side
    /// episodes (docs/algorithms.md#policy-selection); on by default for the paper acrobot
    /// (`SelectConfig::recommended`), off in `--preset paper` and on chain systems.
    pub select: SelectConfig,
    /// A learning-rate schedule for the swing-up SAC: `[]` (`--preset paper`, chain systems)
    /// keeps `sac.lr` throughout; `[from, to]` keeps it until a fraction `from` of the SSAC
    /// phase (after the gate's pre-training rollouts) and then lowers it linearly to
    /// `to × sac.lr` at the end of the run. Default `[0.5, 0.1]` (docs/algorithms.md#lr-anneal).
    pub lr_anneal: Vec<f64>,
    /// Perturbed training on a chain system (`[ssac_chain.perturb]`: measurement noise, input
    /// noise, motor lag, delay; docs/systems.md#perturbed-training). Off by default; refused on
    /// the paper acrobot.
    pub perturb: TrainPerturb,
    /// Costs subtracted from every training reward (`[ssac.cost]`, `[ssac_chain.cost]`): on the
    /// action, its change and the rates (docs/systems.md#reward-cost). All 0 by default.
    pub cost: RewardCost,
    /// Domain randomisation of the rest of a chain system's model (`[ssac_chain.randomize_model]`,
    /// docs/systems.md#randomize-model): centres of mass, inertias and joint damping of every
    /// training episode's plant. All 0 by default; refused on the paper acrobot.
    pub randomize_model: ModelRandomization,
    /// Chain systems: the swing-up's hand-over is also checked at every substep of its
    /// agent step, in training and in the policy selection, as `ssac realaigym --switch
    /// gate-2ms` deploys the gate (docs/algorithms.md#gate-every-substep). Off by default (the
    /// gate is asked once per agent step); refused on the paper acrobot and with `perturb`.
    pub gate_every_substep: bool,
    /// Chain systems with a held-input low-pass (`env.hold_lowpass`): the swing-up's actor and
    /// critics also see the input the low-pass applies (the observation's input slot,
    /// [`System::input_slot`], a fraction of u_max), the one state of the closed loop they
    /// could not see; the gate and the LQR see the system's state only
    /// (docs/systems.md#observe-input). Off by default; refused on the paper acrobot and on a
    /// system without an input slot.
    pub observe_input: bool,
}

/// Per-episode model randomisation of a chain system's training plant, beside
/// `randomize_masses`: each link's `lc` and `inertia` times U(1 − w, 1 + w) (relative
/// half-widths `lc`, `inertia` in [0, 1)) and each joint's damping plus U(lo, hi) (`damping =
/// [lo, hi]`, N m s/rad; `[]`: unchanged). One draw per link and quantity, after the masses'.
/// Negative damping feeds energy in: on a passive joint a 10 s episode can then grow without
/// bound (the DFKI acrobot's first link with −0.1 N m s does), which stops training with a NaN
/// loss, so `lo` stays at 0 or close to it. The LQR, the gate's labels, the policy selection
/// and the evaluation stay nominal.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelRandomization {
    pub lc: f64,
    pub inertia: f64,
    pub damping: Vec<f64>,
}

impl ModelRandomization {
    pub fn is_active(&self) -> bool {
        self.lc > 0.0 || self.inertia > 0.0 || !self.damping.is_empty()
    }

    fn validate(&self, section: &str) -> Result<(), String> {
        for (key, v) in [("lc", self.lc), ("inertia", self.inertia)] {
            if !(0.0..1.0).contains(&v) {
                return Err(format!(
                    "{section}.randomize_model.{key} = {v}, expected a relative half-width in [0, 1)"
                ));
            }
        }
        match self.damping[..] {
            [] => Ok(()),
            [lo, hi] if lo.is_finite() && hi.is_finite() && lo <= hi => Ok(()),
            _ => Err(format!(
                "{section}.randomize_model.damping = {:?}, expected [] or [lo, hi] with finite \
                 lo <= hi (N m s/rad)",
                self.damping
            )),
        }
    }
}

/// Costs on the input and the motion, subtracted from the training reward of every agent step
/// (docs/systems.md#reward-cost): `torque · a² + rate · (a − a_prev)² + velocity · Σ ω²`, with
/// `a` the step's action scaled to [-1, 1] (under the LQR its mean input over the step),
/// `a_prev` the previous step's (0 at the reset) and `ω` the rates of the true post-step
/// observation (its second half), in rad/s or m/s. The evaluation's reward is unchanged.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardCost {
    pub torque: f64,
    pub rate: f64,
    pub velocity: f64,
    /// `[]` (the default): the full cost from the start. `[from, to]`: no cost until a
    /// fraction `from` of the SSAC phase, then rising linearly to the full cost at `to`, so the
    /// swing-up is found before it is made cheap.
    pub ramp: Vec<f64>,
    /// `[]` (the default): off. `[lo, hi]`: the cost is further scaled by how often the last
    /// [`COST_WINDOW`] training episodes balanced, 0 at a fraction `lo` or below and full at
    /// `hi`, so a run whose swing-up the cost breaks gets it back.
    pub success: Vec<f64>,
}

/// The action a step stores and is charged for (`cost`): the swing-up's `a`, or under the LQR
/// its mean input over the step scaled to [-1, 1].
pub(crate) fn step_action(lqr: bool, input: f64, limit: f64, a: f32) -> f32 {
    if lqr {
        (input / limit).clamp(-1.0, 1.0) as f32
    } else {
        a
    }
}

/// Episodes behind `cost.success`'s balanced fraction.
pub const COST_WINDOW: usize = 100;

/// The fraction of the SSAC phase done after `env_steps` of a run of `total_steps` whose first
/// `data_steps` were the gate's pre-training rollouts (`lr_anneal`, `cost.ramp`).
fn ssac_progress(env_steps: usize, data_steps: usize, total_steps: usize) -> f64 {
    let phase = total_steps.saturating_sub(data_steps).max(1) as f64;
    env_steps.saturating_sub(data_steps) as f64 / phase
}

/// The balanced fraction of the last `n` episodes of `balanced` (1 or 0 per episode); 0 before
/// any.
fn recent_success(balanced: &[f64], n: usize) -> f64 {
    let m = recent_mean(balanced, n);
    if m.is_nan() { 0.0 } else { m }
}

impl RewardCost {
    fn terms(&self) -> [(&'static str, f64); 3] {
        [
            ("torque", self.torque),
            ("rate", self.rate),
            ("velocity", self.velocity),
        ]
    }

    pub fn is_active(&self) -> bool {
        self.terms().iter().any(|&(_, v)| v > 0.0)
    }

    pub fn validate(&self, section: &str) -> Result<(), String> {
        for (name, v) in self.terms() {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!(
                    "{section}.cost.{name} = {v}, expected a finite weight >= 0"
                ));
            }
        }
        for (name, v) in [("ramp", &self.ramp), ("success", &self.success)] {
            match v[..] {
                [] => {}
                [a, b] if 0.0 <= a && a < b && b <= 1.0 => {}
                _ => {
                    return Err(format!(
                        "{section}.cost.{name} = {v:?}: expected [] (off) or [a, b] with \
                         0 <= a < b <= 1"
                    ));
                }
            }
        }
        Ok(())
    }

    /// The fraction of the full cost after a fraction `progress` of the SSAC phase (`ramp`)
    /// when a fraction `balanced` of the recent episodes balanced (`success`).
    pub fn scale(&self, progress: f64, balanced: f64) -> f64 {
        let ramp = match self.ramp[..] {
            [from, to] => ((progress - from) / (to - from)).clamp(0.0, 1.0),
            _ => 1.0,
        };
        let success = match self.success[..] {
            [lo, hi] => ((balanced - lo) / (hi - lo)).clamp(0.0, 1.0),
            _ => 1.0,
        };
        ramp * success
    }

    /// The full cost of one step: action `a`, the previous step's `a_prev`, true post-step
    /// observation `truth` (positions, then rates).
    pub fn of(&self, a: f64, a_prev: f64, truth: &[f64]) -> f64 {
        let rates = &truth[truth.len() / 2..];
        let v2: f64 = rates.iter().map(|w| w * w).sum();
        self.torque * a * a + self.rate * (a - a_prev).powi(2) + self.velocity * v2
    }
}

impl Default for SsacConfig {
    /// SSAC's default on the paper's acrobot (`--preset select`): the paper's appendix plus the
    /// seven additions chosen on validation seeds (docs/algorithms.md#ssac-settings).
    fn default() -> Self {
        Self {
            total_steps: 2_500_000,
            deploy_hysteresis: vec![0.8, 0.5],
            deploy_lqr_angle_weight: 2.0,
            gate: GateConfig::recommended(),
            select: SelectConfig::recommended(),
            lr_anneal: vec![0.5, 0.1],
            ..Self::paper()
        }
    }
}

impl SsacConfig {
    /// `[ssac_chain]`: SSAC on a chain system. The gate learns from labelled LQR rollouts only
    /// (`online_labels = "none"`): with the paper's observed online labels the cart-pole's
    /// gate recall fell from 0.92 to 0.05–0.12 over training (seed 0) and the runs balanced 0–5%
    /// of the reset distribution, against 100% without them.
    ///
    /// The policy selection is off (`SelectConfig::default()`): its recommended settings
    /// randomise the acrobot's initial velocities, which a chain system does not offer; set
    /// `ssac_chain.select.*` to use it. The acrobot default's other additions are off too
    /// (it is [`SsacConfig::paper`] with that gate change and the selection's inert
    /// defaults), so the published chain results stand.
    pub fn chain() -> Self {
        let mut c = Self::paper();
        c.gate.online_labels = OnlineLabels::None;
        c.select = SelectConfig::default();
        c
    }

    /// The paper's appendix literally (`--preset paper`): no policy selection, training's
    /// hysteresis when deployed, the paper's gate labels, a constant learning rate.
    pub fn paper() -> Self {
        Self {
            total_steps: 2_000_000,
            needle_lookup_prob: 0.5,
            hysteresis_on: 0.9,
            hysteresis_off: 0.5,
            deploy_hysteresis: Vec::new(),
            deploy_lqr_angle_weight: 1.0,
            store_balance_steps: true,
            train_criterion: Criterion::default(),
            sac: SacConfig::paper(),
            gate: GateConfig::default(),
            randomize_masses: 0.0,
            randomize_velocity: [0.0, 0.0],
            // Off, with the recommended settings left in place for `every = N` to turn on.
            select: SelectConfig {
                every: 0,
                ..SelectConfig::recommended()
            },
            lr_anneal: Vec::new(),
            perturb: TrainPerturb::default(),
            cost: RewardCost::default(),
            randomize_model: ModelRandomization::default(),
            gate_every_substep: false,
            observe_input: false,
        }
    }

    /// The hysteresis `(on, off)` of the trained policy: `deploy_hysteresis`, else training's.
    pub fn deployed_hysteresis(&self) -> (f64, f64) {
        match self.deploy_hysteresis[..] {
            [on, off] => (on, off),
            _ => (self.hysteresis_on, self.hysteresis_off),
        }
    }

    /// The LQR design the trained policy runs with: training's `lqr` with its angles weighted
    /// by `deploy_lqr_angle_weight` (`lqr` itself at weight 1).
    pub fn deployed_lqr(&self, lqr: &LqrConfig) -> LqrConfig {
        lqr.with_angle_weight(self.deploy_lqr_angle_weight)
    }

    /// The swing-up's learning rate after `env_steps` of a run of `total_steps` whose first
    /// `data_steps` were the gate's pre-training rollouts (`lr_anneal` over the SSAC phase).
    pub fn sac_lr_at(&self, env_steps: usize, data_steps: usize, total_steps: usize) -> f64 {
        self.sac.lr * self.lr_factor(ssac_progress(env_steps, data_steps, total_steps))
    }

    /// The factor of `sac.lr` after a fraction `progress` of the SSAC phase (`lr_anneal`).
    pub fn lr_factor(&self, progress: f64) -> f64 {
        match self.lr_anneal[..] {
            [from, to] if progress > from => {
                let t = ((progress - from) / (1.0 - from)).clamp(0.0, 1.0);
                1.0 - (1.0 - to) * t
            }
            _ => 1.0,
        }
    }

    pub fn validate(&self, section: &str) -> Result<(), String> {
        match self.lr_anneal[..] {
            [] => {}
            [from, to] if (0.0..1.0).contains(&from) && (0.0..=1.0).contains(&to) => {}
            _ => {
                return Err(format!(
                    "{section}.lr_anneal = {:?}: expected [] (a constant learning rate) or \
                     [from, to] with 0 <= from < 1 and 0 <= to <= 1",
                    self.lr_anneal
                ));
            }
        }
        if !(0.0..=1.0).contains(&self.needle_lookup_prob) {
            return Err(format!(
                "{section}.needle_lookup_prob = {}, expected a probability in [0, 1]",
                self.needle_lookup_prob
            ));
        }
        if !(0.0..=1.0).contains(&self.hysteresis_off)
            || !(self.hysteresis_off..=1.0).contains(&self.hysteresis_on)
        {
            return Err(format!(
                "{section}.hysteresis_on = {}, hysteresis_off = {}: expected 0 <= off <= on <= 1",
                self.hysteresis_on, self.hysteresis_off
            ));
        }
        match self.deploy_hysteresis[..] {
            [] => {}
            [on, off] if (0.0..=1.0).contains(&off) && (off..=1.0).contains(&on) => {}
            _ => {
                return Err(format!(
                    "{section}.deploy_hysteresis = {:?}: expected [] (training's hysteresis) or \
                     [on, off] with 0 <= off <= on <= 1",
                    self.deploy_hysteresis
                ));
            }
        }
        let w = self.deploy_lqr_angle_weight;
        if !(w.is_finite() && w > 0.0) {
            return Err(format!(
                "{section}.deploy_lqr_angle_weight = {w}, expected a finite weight > 0 (1: \
                 training's LQR)"
            ));
        }
        self.train_criterion
            .validate()
            .map_err(|e| format!("{section}.train_{e}"))?;
        // A labelling rollout is judged by the training criterion on its last `lookback` steps;
        // one longer than the episode is the whole episode (`GateConfig::label_horizon`, so a
        // short `env.episode_steps` works with the default).
        let (label_steps, lookback) = (self.gate.label_steps, self.train_criterion.lookback);
        if label_steps != 0 && label_steps < lookback {
            return Err(format!(
                "{section}.gate.label_steps = {label_steps}, expected 0 (whole episodes) or at \
                 least {section}.train_criterion.lookback = {lookback} (each labelling rollout is \
                 judged on its last {lookback} steps)"
            ));
        }
        self.randomize_model.validate(section)?;
        if !(0.0..1.0).contains(&self.randomize_masses) {
            return Err(format!(
                "{section}.randomize_masses = {}, expected a relative half-width in [0, 1)",
                self.randomize_masses
            ));
        }
        if self
            .randomize_velocity
            .iter()
            .any(|w| !(w.is_finite() && *w >= 0.0))
        {
            return Err(format!(
                "{section}.randomize_velocity = {:?}, expected finite half-widths >= 0",
                self.randomize_velocity
            ));
        }
        self.perturb.validate(section)?;
        self.cost.validate(section)?;
        self.sac.validate(&format!("{section}.sac"))?;
        self.select.validate(&format!("{section}.select"))?;
        if self.select.cost && !self.cost.is_active() {
            return Err(format!(
                "{section}.select.cost = true ranks candidates net of the reward costs, but \
                 {section}.cost has no weight above 0 (set cost.torque, cost.rate or \
                 cost.velocity)"
            ));
        }
        self.gate.validate(&format!("{section}.gate"))
    }
}

/// The gate's pre-training record (`gate.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct GateReport {
    pub data_steps: usize,
    pub rollouts: usize,
    pub positives: usize,
    pub generation_seconds: f64,
    pub pretrain_seconds: f64,
    pub pretrain: GateFit,
    /// Fresh pre-trainings tried because the first gate was dead (`gate.pretrain_retries`).
    pub pretrain_retries: usize,
    pub before: GateQuality,
    pub after: GateQuality,
    /// Labelled states in the gate dataset at the end (pre-training + online labels).
    pub final_samples: usize,
    pub final_positives: usize,
    pub online_updates: usize,
    /// The LQR region-of-attraction floor under the gate (`ssac.gate.roa_floor`), if on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub roa_floor: Option<RoaFloor>,
}

/// What SSAC's training returns.
pub struct SsacOutcome {
    pub learner: SacLearner,
    pub gate: Gate,
    pub metrics: Metrics,
    pub gate_report: GateReport,
    /// The policy selection's record, if it was on.
    pub selection: Option<select::SelectionReport>,
    pub env_steps: usize,
}

/// Per-episode record of the switched rollout.
struct EpisodeRecord<O> {
    obs: Vec<O>,
    next_obs: Vec<O>,
    /// The true post-step observations, which T(s) judges.
    truth: Vec<O>,
    actions: Vec<f32>,
    rewards: Vec<f64>,
    on: Vec<bool>,
    /// The episode ended in a terminal state (a cart left its rail).
    terminated: bool,
}

const COLUMNS: &[&str] = &[
    "env_steps",
    "episode",
    "episode_return",
    "balanced",
    "lqr_fraction",
    "handed_over",
    "balanced_episodes",
    "d_all",
    "d_bal",
    "gate_samples",
    "gate_loss",
    "q_loss",
    "v_loss",
    "policy_loss",
    "entropy",
    "alpha",
    "updates",
    WALL_TIME,
];

/// The mutable state of a run, all of it in every checkpoint.
struct State {
    rng: Rng,
    learner: SacLearner,
    gate: Gate,
    gate_data: GateData,
    replay: SplitReplay,
    metrics: Metrics,
    env_steps: usize,
    /// SSAC steps after the pre-training (exploration counted in).
    ssac_steps: usize,
    episodes: usize,
    balanced_episodes: usize,
    since_update: usize,
    next_gate_update: usize,
    report: GateReport,
    selection: Selection,
    wall_before: f64,
}

/// Trains SSAC on the task's system (the paper's acrobot, or a chain system); with `resume`,
/// continues from the checkpoint in `opts.out`.
pub fn train(
    task: &Task,
    cfg: &SsacConfig,
    opts: &RunOptions,
    resume: bool,
) -> Result<SsacOutcome> {
    match &task.system {
        Some(sys) => {
            plant::check_chain_settings(cfg, sys).map_err(anyhow::Error::msg)?;
            let plant = |s: &Arc<System>, w| {
                Ok::<_, anyhow::Error>(
                    ChainPlant::new(s.clone())?
                        .with_randomized_masses(w)
                        .with_observed_input(cfg.observe_input),
                )
            };
            // The policy selection's episodes stay unperturbed (nominal, or masses only), from
            // the training reset or `select.reset`.
            let select_sys = match &cfg.select.reset {
                Some(r) => Arc::new(
                    sys.with_reset(r.clone())
                        .map_err(|e| anyhow::anyhow!("ssac_chain.select.reset: {e}"))?,
                ),
                None => sys.clone(),
            };
            let mut select = SelectPlants {
                nominal: plant(&select_sys, 0.0)?,
                perturbed: plant(&select_sys, cfg.select.randomize_masses)?
                    .with_mass_corners(cfg.select.mass_corners),
            };
            train_on(
                &mut plant(sys, cfg.randomize_masses)?
                    .with_randomized_model(cfg.randomize_model.clone())
                    .with_perturbation(cfg.perturb.clone()),
                &mut select,
                cfg,
                opts,
                resume,
            )
        }
        None => {
            if cfg.randomize_model.is_active() {
                anyhow::bail!(
                    "ssac.randomize_model is for chain systems (--env NAME other than acrobot); \
                     on the paper acrobot use ssac.randomize_masses"
                );
            }
            if cfg.select.reset.is_some() {
                anyhow::bail!(
                    "ssac.select.reset is for chain systems (--env NAME other than acrobot); on \
                     the paper acrobot use ssac.select.randomize_velocity"
                );
            }
            if cfg.gate_every_substep {
                anyhow::bail!(
                    "ssac.gate_every_substep is for chain systems (--env NAME other than \
                     acrobot); the paper acrobot's gate is asked once per agent step"
                );
            }
            if cfg.observe_input {
                anyhow::bail!(
                    "ssac.observe_input is for chain systems with env.hold_lowpass (--env NAME \
                     other than acrobot); the paper acrobot applies its input as it is"
                );
            }
            if cfg.perturb.is_active() {
                anyhow::bail!(
                    "ssac.perturb is for chain systems (--env NAME other than acrobot); on the \
                     paper acrobot use ssac.randomize_masses / randomize_velocity"
                );
            }
            let design = Lqr::design(&task.acrobot, &task.lqr)?;
            let select_cfg = SsacConfig {
                randomize_masses: cfg.select.randomize_masses,
                randomize_velocity: cfg.select.randomize_velocity,
                ..cfg.clone()
            };
            let nominal_cfg = SsacConfig {
                randomize_masses: 0.0,
                randomize_velocity: [0.0, 0.0],
                ..cfg.clone()
            };
            let mut select = SelectPlants {
                nominal: AcrobotPlant::new(&task.acrobot, design.clone(), &nominal_cfg),
                perturbed: AcrobotPlant::new(&task.acrobot, design.clone(), &select_cfg)
                    .with_mass_corners(cfg.select.mass_corners),
            };
            train_on(
                &mut AcrobotPlant::new(&task.acrobot, design, cfg),
                &mut select,
                cfg,
                opts,
                resume,
            )
        }
    }
}

/// Algorithm 1 of the paper on one [`Plant`]; `select_plants` run the policy selection's
/// episodes.
fn train_on<P: Plant>(
    plant: &mut P,
    select_plants: &mut SelectPlants<P>,
    cfg: &SsacConfig,
    opts: &RunOptions,
    resume: bool,
) -> Result<SsacOutcome> {
    let dim = plant.obs_dim();
    let gate_dim = plant.gate_dim();
    let test = plant.gate_data(
        cfg.gate.test_states,
        &mut rng::stream(opts.seed, "gate-test-states"),
    );
    let floor = plant.roa_floor();
    let mut st = if resume {
        load_state(cfg, opts, dim, gate_dim)?
    } else {
        let st = pretrain(plant, cfg, opts, &test, floor)?;
        if stop_requested().is_some() {
            // Stopped during the gate's data or pre-training: keep what is done.
            save_state(&st, opts, st.wall_before)?;
            interrupted(opts, st.env_steps)?;
        }
        st
    };
    st.gate.floor = floor;
    st.report.roa_floor = floor;
    let mut progress = Progress::phase(
        opts,
        &phase_label(3, 3, "SSAC"),
        st.env_steps - st.ssac_steps,
        st.env_steps,
        st.wall_before,
    );
    let limit = plant.limit();
    let mut batch = Batch::new(dim, 1, cfg.sac.replay_batch);
    let mut g = [0.0f32];
    let mut o32 = vec![0.0f32; dim];
    let mut a = [0.0f32];
    let mut returns = st.metrics.column("episode_return").unwrap_or_default();
    // Every episode's T(s), 1 or 0 (`cost.success`); like the returns, restored from the
    // metrics on resume.
    let mut balanced_history = st.metrics.column("balanced").unwrap_or_default();
    let mut next_checkpoint = (st.env_steps / opts.checkpoint_every + 1) * opts.checkpoint_every;
    let steps_per_episode = plant.episode_steps();
    let mut ep = EpisodeRecord {
        obs: Vec::with_capacity(steps_per_episode),
        next_obs: Vec::with_capacity(steps_per_episode),
        truth: Vec::with_capacity(steps_per_episode),
        actions: Vec::with_capacity(steps_per_episode),
        rewards: Vec::with_capacity(steps_per_episode),
        on: Vec::with_capacity(steps_per_episode),
        terminated: false,
    };

    while st.env_steps < opts.total_steps {
        // One switched episode (Algorithm 1 of the paper).
        let mut obs = plant.reset(&mut st.rng);
        let mut active = false;
        ep.obs.clear();
        ep.next_obs.clear();
        ep.truth.clear();
        ep.actions.clear();
        ep.rewards.clear();
        ep.on.clear();
        ep.terminated = false;
        let exploring = st.ssac_steps < cfg.sac.learning_starts;
        // The cost's weight for this episode (0: off, or not yet ramped in).
        let cost_scale = if cfg.cost.is_active() {
            let progress = ssac_progress(st.env_steps, st.report.data_steps, opts.total_steps);
            cfg.cost
                .scale(progress, recent_success(&balanced_history, COST_WINDOW))
        } else {
            0.0
        };
        loop {
            write_obs(obs.as_ref(), &mut o32);
            st.gate.probabilities(&o32[..gate_dim], &mut g);
            active = hysteresis(active, g[0] as f64, cfg.hysteresis_on, cfg.hysteresis_off);
            if !active {
                if exploring {
                    a[0] = st.rng.random_range(-1.0..1.0);
                } else {
                    st.learner.act(&o32, &mut st.rng, false, &mut a);
                }
            }
            let (r, handed) = if !active && cfg.gate_every_substep {
                let gate = &mut st.gate;
                let on = cfg.hysteresis_on;
                plant.step_handing_over(a[0], &mut |o| gate_accepts(gate, o, on))
            } else {
                (plant.step(active, a[0]), false)
            };
            let action = step_action(active, r.input, limit, a[0]);
            ep.obs.push(obs);
            ep.next_obs.push(r.obs);
            ep.truth.push(r.truth);
            let mut reward = r.reward;
            if cost_scale > 0.0 {
                let prev = ep.actions.last().map_or(0.0, |&p| p as f64);
                reward -= cost_scale * cfg.cost.of(action as f64, prev, r.truth.as_ref());
            }
            ep.actions.push(action);
            ep.rewards.push(reward);
            ep.on.push(active);
            // Handed over within the step: the LQR is in charge from the next step on.
            active |= handed;
            st.env_steps += 1;
            st.ssac_steps += 1;
            st.since_update += 1;
            obs = r.obs;
            if r.terminated {
                ep.terminated = true;
                break;
            }
            if r.truncated || st.env_steps >= opts.total_steps {
                break;
            }
        }
        let balanced = !ep.terminated && plant.is_balanced(&ep.truth);
        store_episode(&mut st, &ep, balanced, cfg.store_balance_steps);
        add_gate_labels(
            &mut st.gate_data,
            &ep,
            balanced,
            cfg.gate.online_labels,
            cfg.gate.min_negative_steps,
        );
        st.episodes += 1;
        st.balanced_episodes += balanced as usize;

        // Every `train_freq` steps after exploration: `gradient_steps` iterations on replay
        // batches from D_all (probability p) or D_bal (docs/algorithms.md#split-replay).
        if st.ssac_steps >= cfg.sac.learning_starts && st.since_update >= cfg.sac.train_freq {
            st.since_update = 0;
            if !cfg.lr_anneal.is_empty() {
                let lr = cfg.sac_lr_at(st.env_steps, st.report.data_steps, opts.total_steps);
                st.learner.set_lr(lr);
            }
            for _ in 0..cfg.sac.gradient_steps {
                st.replay
                    .sample_into(&mut st.rng, cfg.sac.replay_batch, &mut batch);
                st.learner.update(&batch, &mut st.rng);
            }
        }
        let mut gate_loss = f64::NAN;
        if cfg.gate.online_updates && st.ssac_steps >= st.next_gate_update {
            st.next_gate_update += cfg.gate.update_every;
            if cfg.gate.rollout_labels > 0 && !st.replay.d_all.is_empty() {
                add_rollout_labels(&mut st, cfg, plant);
            }
            let pos_weight = match cfg.gate.pos_weight_basis {
                PosWeightBasis::Pretrain => st.report.pretrain.pos_weight,
                PosWeightBasis::All => gate::class_weight(&st.gate_data, cfg.gate.positive_weight),
            };
            let fit = st.gate.fit(
                &st.gate_data,
                cfg.gate.update_epochs,
                cfg.gate.lr,
                pos_weight,
                &mut st.rng,
            );
            gate_loss = fit.loss;
            st.report.online_updates += 1;
        }
        if st.env_steps < opts.total_steps && st.selection.due(&cfg.select, st.env_steps, false) {
            st.selection.consider(
                cfg,
                select_plants,
                &mut st.learner,
                &mut st.gate,
                st.env_steps,
                opts.seed,
            );
        }

        let stats = st.learner.take_stats();
        let idle = |v: f64| if stats.updates == 0 { f64::NAN } else { v };
        if stats.updates > 0 {
            for (name, v) in [
                ("q_loss", stats.q_loss),
                ("v_loss", stats.v_loss),
                ("policy_loss", stats.policy_loss),
            ] {
                check_finite(name, v, st.env_steps)?;
            }
        }
        let lqr_steps = ep.on.iter().filter(|&&b| b).count();
        let ep_return: f64 = ep.rewards.iter().sum();
        st.metrics.push(vec![
            st.env_steps as f64,
            st.episodes as f64,
            ep_return,
            balanced as u8 as f64,
            lqr_steps as f64 / ep.on.len().max(1) as f64,
            (lqr_steps > 0) as u8 as f64,
            st.balanced_episodes as f64,
            st.replay.d_all.len() as f64,
            st.replay.d_bal.len() as f64,
            st.gate_data.len() as f64,
            gate_loss,
            idle(stats.q_loss),
            idle(stats.v_loss),
            idle(stats.policy_loss),
            idle(stats.entropy),
            stats.alpha,
            stats.updates as f64,
            progress.elapsed(),
        ]);
        returns.push(ep_return);
        balanced_history.push(balanced as u8 as f64);
        progress.update(
            st.env_steps,
            &format!(
                "episode {} | return (last 10) {:.1} | balanced {}",
                st.episodes,
                recent_mean(&returns, 10),
                st.balanced_episodes
            ),
        );
        if st.env_steps >= next_checkpoint && st.env_steps < opts.total_steps {
            save_state(&st, opts, progress.elapsed())?;
            next_checkpoint += opts.checkpoint_every;
        }
        if st.env_steps < opts.total_steps && stop_requested().is_some() {
            // Ctrl-C or SIGTERM: the episode is complete, keep it and stop.
            save_state(&st, opts, progress.elapsed())?;
            progress.finish();
            interrupted(opts, st.env_steps)?;
        }
    }
    progress.finish();
    if st.selection.due(&cfg.select, st.env_steps, true) {
        st.selection.consider(
            cfg,
            select_plants,
            &mut st.learner,
            &mut st.gate,
            st.env_steps,
            opts.seed,
        );
        st.selection.apply(&mut st.learner, &mut st.gate);
        write_json(&opts.out.join("selection.json"), &st.selection.report)?;
    }
    st.report.after = gate::quality(&mut st.gate, &test, cfg.hysteresis_on);
    st.report.final_samples = st.gate_data.len();
    st.report.final_positives = st.gate_data.positives();
    save_state(&st, opts, progress.elapsed())?;
    plant.write_gate_maps(&mut st.gate, &opts.out, "after")?;
    write_json(&opts.out.join("gate.json"), &st.report)?;
    write_training_plots(&opts.out, &st.metrics)?;
    Ok(SsacOutcome {
        learner: st.learner,
        gate: st.gate,
        metrics: st.metrics,
        gate_report: st.report,
        selection: cfg.select.enabled().then_some(st.selection.report),
        env_steps: st.env_steps,
    })
}

/// Gate data, gate pre-training, and the state at the start of SSAC.
fn pretrain<P: Plant>(
    plant: &P,
    cfg: &SsacConfig,
    opts: &RunOptions,
    test: &GateData,
    floor: Option<RoaFloor>,
) -> Result<State> {
    let dim = plant.obs_dim();
    let gate_dim = plant.gate_dim();
    let episode_steps = plant.episode_steps();
    let mut rng = rng::seeded(opts.seed);
    let mut init = rng::stream(opts.seed, "network-initialisation");
    let learner = SacLearner::new(dim, 1, &cfg.sac, &mut init);
    let mut gate = Gate::with_inputs(&cfg.gate, gate_dim, &mut init);
    gate.floor = floor;
    let spinner = Progress::spinner(opts, &phase_label(1, 3, "gate data: LQR rollouts"));
    let t = Instant::now();
    let data = plant.gate_data(cfg.gate.data_steps / episode_steps.max(1), &mut rng);
    let generation_seconds = t.elapsed().as_secs_f64();
    if let Some(s) = spinner {
        s.finish_with_message(format!(
            "{}: {} rollouts, {} steps",
            phase_label(1, 3, "gate data"),
            HumanCount(data.len() as u64),
            HumanCount((data.len() * episode_steps) as u64)
        ));
    }
    let spinner = Progress::spinner(opts, &phase_label(2, 3, "gate pre-training"));
    let t = Instant::now();
    let weight = gate::class_weight(&data, cfg.gate.positive_weight);
    let fit_and_test = |g: &mut Gate, r: &mut Rng| {
        let f = g.fit(
            &data,
            cfg.gate.pretrain_epochs,
            cfg.gate.pretrain_lr,
            weight,
            r,
        );
        (f, gate::quality(g, test, cfg.hysteresis_on))
    };
    let (mut fit, mut before) = fit_and_test(&mut gate, &mut rng);
    // A dead gate (it hands nothing over, so SSAC never balances: one DFKI acrobot seed of
    // about 350 runs) is fitted again from fresh streams, leaving the run's own untouched.
    let mut retries = 0;
    while before.recall < gate::DEAD_GATE_RECALL
        && before.positives > 0
        && data.positives() > 0
        && retries < cfg.gate.pretrain_retries
    {
        retries += 1;
        let mut r = rng::stream(opts.seed, &format!("gate-retry-{retries}"));
        let mut g = Gate::with_inputs(&cfg.gate, gate_dim, &mut r);
        g.floor = floor;
        let (f, q) = fit_and_test(&mut g, &mut r);
        if q.recall > before.recall {
            (gate, fit, before) = (g, f, q);
        }
    }
    let pretrain_seconds = t.elapsed().as_secs_f64();
    if let Some(s) = spinner {
        s.finish_with_message(format!(
            "{}: {} passes, loss {:.4}",
            phase_label(2, 3, "gate pre-training"),
            cfg.gate.pretrain_epochs,
            fit.loss
        ));
    }
    plant.write_gate_maps(&mut gate, &opts.out, "before")?;
    let data_steps = data.len() * episode_steps;
    let report = GateReport {
        data_steps,
        rollouts: data.len(),
        positives: data.positives(),
        generation_seconds,
        pretrain_seconds,
        pretrain: fit,
        pretrain_retries: retries,
        before,
        ..GateReport::default()
    };
    Ok(State {
        rng,
        learner,
        gate,
        gate_data: data,
        replay: SplitReplay::new(dim, 1, cfg.sac.buffer_size, cfg.needle_lookup_prob),
        metrics: Metrics::new(COLUMNS),
        env_steps: data_steps,
        ssac_steps: 0,
        episodes: 0,
        balanced_episodes: 0,
        since_update: 0,
        next_gate_update: cfg.gate.update_every,
        report,
        selection: Selection::new(&cfg.select, data_steps, opts.total_steps),
        wall_before: generation_seconds + pretrain_seconds,
    })
}

fn store_episode<O: AsRef<[f64]>>(
    st: &mut State,
    ep: &EpisodeRecord<O>,
    balanced: bool,
    store_balance: bool,
) {
    let last = ep.obs.len().saturating_sub(1);
    let dim = ep.obs.first().map_or(0, |o| o.as_ref().len());
    let (mut o, mut n) = (vec![0.0f32; dim], vec![0.0f32; dim]);
    for k in 0..ep.obs.len() {
        if ep.on[k] && !store_balance {
            continue;
        }
        write_obs(ep.obs[k].as_ref(), &mut o);
        write_obs(ep.next_obs[k].as_ref(), &mut n);
        let (a, r) = ([ep.actions[k]], ep.rewards[k] as f32);
        // Time limits are not terminal (docs/model.md#episodes): the last step is a truncation,
        // unless a cart left its rail there.
        let end = match (k == last, ep.terminated) {
            (false, _) => End::Continues,
            (true, true) => End::Terminal,
            (true, false) => End::TimeLimit,
        };
        st.replay.push(&o, &a, r, &n, end, balanced);
    }
}

/// Whether the gate hands the swing-up over at observation `o` (G above `on`): the check of
/// `gate_every_substep` between two agent steps.
pub(crate) fn gate_accepts(gate: &mut Gate, o: &[f64], on: f64) -> bool {
    let mut o32 = [0.0f32; crate::env::chain::MAX_STATE];
    write_obs(o, &mut o32[..o.len()]);
    let mut g = [0.0f32];
    gate.probabilities(&o32[..o.len()], &mut g);
    hysteresis(false, g[0] as f64, on, on)
}

/// docs/algorithms.md#gate-data (2): labels from an episode in which the gate handed over.
///
/// `Spec`: the states of the final uninterrupted LQR stretch are positives if the episode
/// balanced; otherwise every state where the LQR was in charge is a negative.
/// `Observed` (default): only states from which the LQR stayed in charge to the end are
/// labelled, by the outcome the LQR itself produced — a hand-back to the swing-up policy, or
/// too few steps left to settle, says nothing about the LQR's basin.
fn add_gate_labels<O: AsRef<[f64]>>(
    data: &mut GateData,
    ep: &EpisodeRecord<O>,
    balanced: bool,
    labels: OnlineLabels,
    min_negative_steps: usize,
) {
    let n = ep.on.len();
    if !ep.on.iter().any(|&b| b) {
        return;
    }
    // Start of the last uninterrupted LQR stretch.
    let start = ep.on.iter().rposition(|&b| !b).map_or(0, |i| i + 1);
    let to_the_end = start < n;
    match labels {
        OnlineLabels::Spec => {
            if balanced {
                for k in start..n {
                    data.push(ep.obs[k].as_ref(), true);
                }
            } else {
                for (o, _) in ep.obs.iter().zip(&ep.on).filter(|(_, on)| **on) {
                    data.push(o.as_ref(), false);
                }
            }
        }
        OnlineLabels::Observed if to_the_end => {
            for k in start..n {
                if balanced {
                    data.push(ep.obs[k].as_ref(), true);
                } else if n - k >= min_negative_steps {
                    data.push(ep.obs[k].as_ref(), false);
                }
            }
        }
        OnlineLabels::Observed | OnlineLabels::None => {}
    }
}

/// `rollout_labels` states drawn from `D_all` (where the swing-up policy and the LQR have
/// been), each labelled by T of a whole LQR episode from it, as the pre-training data.
fn add_rollout_labels<P: Plant>(st: &mut State, cfg: &SsacConfig, plant: &P) {
    let n = cfg.gate.rollout_labels;
    let dim = plant.obs_dim();
    let mut batch = Batch::new(dim, 1, n);
    st.replay.d_all.sample_into(&mut st.rng, n, &mut batch);
    // The gate's part of each observation (the state), without an observed input.
    let gate_dim = plant.gate_dim();
    let obs: Vec<f32> = batch.obs[..dim * n]
        .chunks_exact(dim)
        .flat_map(|o| o[..gate_dim].iter().copied())
        .collect();
    plant.label_observations(&obs, &mut st.gate_data);
}

fn save_state(st: &State, opts: &RunOptions, wall: f64) -> Result<()> {
    let mut store = TensorStore::new();
    st.learner.save_to(&mut store, "sac");
    st.gate.save_to(&mut store, "gate");
    st.gate_data.save_to(&mut store, "gate_data");
    st.replay.save_to(&mut store);
    let counters = [
        st.env_steps,
        st.ssac_steps,
        st.episodes,
        st.balanced_episodes,
        st.since_update,
        st.next_gate_update,
    ];
    LoopRecord::save(&mut store, &counters, wall, &st.rng, &st.metrics)?;
    let report = serde_json::to_string(&st.report).context("serialising the gate report")?;
    store.set_metadata("gate_report", &report);
    st.selection.save_to(&mut store)?;
    store.save(checkpoint_path(&opts.out))?;
    st.metrics.write_outputs(opts)
}

/// `dim`: the swing-up's observation size, `gate_dim` the gate's (the state's).
fn load_state(cfg: &SsacConfig, opts: &RunOptions, dim: usize, gate_dim: usize) -> Result<State> {
    let path = checkpoint_path(&opts.out);
    let store =
        TensorStore::load(&path).with_context(|| format!("resuming from {}", path.display()))?;
    let mut init = rng::stream(opts.seed, "network-initialisation");
    let mut learner = SacLearner::new(dim, 1, &cfg.sac, &mut init);
    let mut gate = Gate::with_inputs(&cfg.gate, gate_dim, &mut init);
    learner.load_from(&store, "sac")?;
    gate.load_from(&store, "gate")?;
    let mut replay = SplitReplay::new(dim, 1, cfg.sac.buffer_size, cfg.needle_lookup_prob);
    replay.load_from(&store)?;
    let r = LoopRecord::load(&store, 6, COLUMNS)?;
    let c = &r.counters;
    let report = restore_report(&store)?;
    let mut selection = Selection::new(&cfg.select, report.data_steps, opts.total_steps);
    selection.load_from(&store, learner.policy_mlp(), &gate.net.mlp)?;
    Ok(State {
        selection,
        learner,
        gate,
        gate_data: GateData::load_from(&store, "gate_data", gate_dim)?,
        replay,
        env_steps: c[0],
        ssac_steps: c[1],
        episodes: c[2],
        balanced_episodes: c[3],
        since_update: c[4],
        next_gate_update: c[5],
        report,
        wall_before: r.wall_before,
        rng: r.rng,
        metrics: r.metrics,
    })
}

/// The gate report is kept as JSON metadata; only its pre-training part must survive.
fn restore_report(store: &TensorStore) -> Result<GateReport> {
    let v: serde_json::Value = serde_json::from_str(store.require_metadata("gate_report")?)
        .context("checkpoint gate report")?;
    // JSON writes NaN as null: read null back as NaN, so gate.json comes out byte-identical
    // after a resume.
    let num = |x: Option<&serde_json::Value>| x.map_or(0.0, |x| x.as_f64().unwrap_or(f64::NAN));
    let get = |k: &str| num(v.get(k));
    let quality = |k: &str| -> Result<GateQuality> {
        match v.get(k) {
            None => Ok(GateQuality::default()),
            Some(q) => serde_json::from_value(q.clone())
                .with_context(|| format!("checkpoint gate report: `{k}`")),
        }
    };
    let pretrain = v.get("pretrain").cloned().unwrap_or_default();
    let pf = |k: &str| num(pretrain.get(k));
    Ok(GateReport {
        data_steps: get("data_steps") as usize,
        rollouts: get("rollouts") as usize,
        positives: get("positives") as usize,
        generation_seconds: get("generation_seconds"),
        pretrain_seconds: get("pretrain_seconds"),
        pretrain: GateFit {
            loss: pf("loss"),
            samples: pf("samples") as usize,
            positives: pf("positives") as usize,
            pos_weight: pf("pos_weight"),
        },
        pretrain_retries: get("pretrain_retries") as usize,
        before: quality("before")?,
        after: quality("after")?,
        final_samples: get("final_samples") as usize,
        final_positives: get("final_positives") as usize,
        online_updates: get("online_updates") as usize,
        roa_floor: None,
    })
}

/// `balanced_episodes.{png,svg}` and `lqr_fraction.{png,svg}` over environment steps.
fn write_training_plots(dir: &Path, metrics: &Metrics) -> Result<()> {
    let (Some(x), Some(bal), Some(lqr)) = (
        metrics.column("env_steps"),
        metrics.column("balanced_episodes"),
        metrics.column("lqr_fraction"),
    ) else {
        return Ok(());
    };
    if x.len() < 2 {
        return Ok(());
    }
    plots::line_plot(
        dir.join("balanced_episodes"),
        &[("balanced episodes".to_string(), x.clone(), bal)],
        "SSAC: balanced training episodes (cumulative)",
        "environment steps (incl. gate pre-training)",
        "episodes satisfying T(s)",
        false,
    )?;
    let window = 100.min(lqr.len());
    let smooth: Vec<f64> = (0..lqr.len())
        .map(|i| {
            let lo = (i + 1).saturating_sub(window);
            lqr[lo..=i].iter().sum::<f64>() / (i + 1 - lo) as f64
        })
        .collect();
    plots::line_plot(
        dir.join("lqr_fraction"),
        &[(format!("mean of {window} episodes"), x, smooth)],
        "SSAC: fraction of each episode with the LQR in charge",
        "environment steps (incl. gate pre-training)",
        "fraction of agent steps",
        false,
    )
}

/// The trained switched policy from a checkpoint or model file with the `sac` and `gate`
/// tensors.
pub fn policy_from_store(
    store: &TensorStore,
    task: &Task,
    cfg: &SsacConfig,
) -> Result<SwitchedPolicy> {
    let design = Lqr::design(&task.acrobot, &task.lqr)?;
    let lqr = Lqr::design(&task.acrobot, &cfg.deployed_lqr(&task.lqr))?.feedback();
    let policy = Mlp::from_store_with_dims(store, "sac.policy", 4, 2)?;
    let mut gate = Gate::new(&cfg.gate, &mut rng::seeded(0));
    gate.net.mlp.load_from(store, "gate")?;
    gate.floor = cfg
        .gate
        .roa_floor
        .then(|| RoaFloor::estimate(&cfg.gate, &task.acrobot, &design, &cfg.train_criterion));
    Ok(SwitchedPolicy::new(
        gate,
        DeterministicPolicy::of_mean(policy, 1),
        lqr,
        task.acrobot.max_torque,
        cfg,
    ))
}

/// The trained switched policy on a chain system, from a checkpoint or model file.
pub fn chain_policy_from_store(
    store: &TensorStore,
    sys: &Arc<System>,
    cfg: &SsacConfig,
) -> Result<ChainSwitchedPolicy> {
    let dim = sys.state_dim();
    let gain = crate::control::SystemLqr::design(sys)?.gain();
    // The swing-up sees the applied input too with `observe_input`.
    let policy =
        Mlp::from_store_with_dims(store, "sac.policy", dim + cfg.observe_input as usize, 2)?;
    let mut gate = Gate::with_inputs(&cfg.gate, dim, &mut rng::seeded(0));
    gate.net.mlp.load_from(store, "gate")?;
    Ok(ChainSwitchedPolicy::new(
        gate,
        DeterministicPolicy::of_mean(policy, 1),
        gain,
        sys.hold_limit(),
        cfg,
    ))
}

#[cfg(test)]
mod tests {
    use super::plant::randomized_plant;
    use super::*;
    use crate::env::AcrobotConfig;

    /// `deploy_lqr_angle_weight`: weight 1 is training's LQR as it is; 2 doubles Q's angle
    /// block exactly, scales the angle–velocity blocks by √2, keeps the velocity block, and
    /// moves the paper LQR's slowest closed-loop pole from −1.0 to −√2 1/s (faster settling,
    /// which is what the default is for); a weight that is not finite and > 0 is refused.
    #[test]
    fn the_deployed_lqr_weights_the_angles() {
        let env = AcrobotConfig::default();
        let lqr = LqrConfig {
            q: [
                [1000.0, -500.0, 3.0, 4.0],
                [-500.0, 1000.0, 5.0, 6.0],
                [3.0, 5.0, 1000.0, -500.0],
                [4.0, 6.0, -500.0, 1000.0],
            ],
            ..LqrConfig::default()
        };
        let paper = SsacConfig::paper();
        assert_eq!(paper.deploy_lqr_angle_weight, 1.0);
        assert_eq!(paper.deployed_lqr(&lqr), lqr);
        let cfg = SsacConfig::default();
        assert_eq!(cfg.deploy_lqr_angle_weight, 2.0);
        let q = cfg.deployed_lqr(&lqr).q;
        let r2 = 2f64.sqrt();
        assert_eq!(q[0][..2], [2000.0, -1000.0]);
        assert_eq!(q[1][..2], [-1000.0, 2000.0]);
        assert_eq!(q[0][2..], [3.0 * r2, 4.0 * r2]);
        assert_eq!(q[3][..2], [4.0 * r2, 6.0 * r2]);
        assert_eq!(q[2][2..], [1000.0, -500.0]);
        assert_eq!(cfg.deployed_lqr(&lqr).r, lqr.r);
        let slowest = |c: &LqrConfig| {
            let d = Lqr::design(&env, c).expect("LQR");
            d.closed_loop_eigenvalues
                .iter()
                .map(|&(re, _)| re)
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let paper_lqr = LqrConfig::default();
        assert!(
            (slowest(&paper_lqr) + 1.0).abs() < 0.01,
            "{}",
            slowest(&paper_lqr)
        );
        let deployed = slowest(&cfg.deployed_lqr(&paper_lqr));
        assert!((deployed + r2).abs() < 0.01, "{deployed}");
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let c = SsacConfig {
                deploy_lqr_angle_weight: bad,
                ..SsacConfig::default()
            };
            let err = c.validate("ssac").expect_err("refused");
            assert!(err.contains("ssac.deploy_lqr_angle_weight"), "{err}");
        }
    }

    /// `gate.pretrain_retries`: a gate that pre-training left dead (here: no passes, so G
    /// stays near 0.5 below the 0.9 threshold everywhere) is fitted again from fresh streams,
    /// up to the limit, and the count is recorded; an alive gate is not, and 0 turns it off.
    #[test]
    fn a_dead_gate_is_pretrained_again() {
        let sys = Arc::new(crate::env::system::builtin("cartpole").expect("built-in"));
        let plant = ChainPlant::new(sys).expect("LQR");
        let dir = tempfile::tempdir().expect("tempdir");
        let opts = RunOptions {
            out: dir.path().to_path_buf(),
            seed: 2,
            total_steps: 1_000_000,
            checkpoint_every: 1 << 40,
            jsonl: false,
            progress_json: false,
            progress_bar: false,
            tensorboard: false,
        };
        let run = |epochs: usize, retries: usize| {
            let mut cfg = SsacConfig::default();
            cfg.gate.data_steps = 300 * plant.episode_steps();
            cfg.gate.pretrain_epochs = epochs;
            cfg.gate.pretrain_retries = retries;
            let test = plant.gate_data(1000, &mut rng::stream(opts.seed, "gate-test-states"));
            assert!(test.positives() > 0);
            pretrain(&plant, &cfg, &opts, &test, None).expect("pretrain")
        };
        let dead = run(0, 3);
        assert_eq!(dead.report.pretrain_retries, 3);
        assert!(dead.report.before.recall < gate::DEAD_GATE_RECALL);
        assert_eq!(run(0, 0).report.pretrain_retries, 0);
        let alive = run(200, 3);
        assert!(alive.report.before.recall >= gate::DEAD_GATE_RECALL);
        assert_eq!(alive.report.pretrain_retries, 0);
    }

    #[test]
    fn reward_cost_weighs_the_action_its_change_and_the_rates() {
        let c = RewardCost {
            torque: 0.5,
            rate: 0.25,
            velocity: 0.01,
            ramp: Vec::new(),
            success: Vec::new(),
        };
        // Positions [1, 2] are not costed; rates [3, -4] give 25 (rad/s)^2.
        let want = 0.5 * 0.36 + 0.25 * 1.0 + 0.01 * 25.0;
        assert!((c.of(0.6, -0.4, &[1.0, 2.0, 3.0, -4.0]) - want).abs() < 1e-15);
        assert_eq!(
            RewardCost::default().of(1.0, -1.0, &[1.0, 2.0, 3.0, -4.0]),
            0.0
        );
        assert!(!RewardCost::default().is_active() && c.is_active());
        let ramped = RewardCost {
            ramp: vec![0.25, 0.75],
            ..c.clone()
        };
        assert_eq!(
            [0.0, 0.25, 0.5, 0.75, 1.0].map(|p| ramped.scale(p, 0.0)),
            [0.0, 0.0, 0.5, 1.0, 1.0]
        );
        assert_eq!(c.scale(0.0, 0.0), 1.0);
        let gated = RewardCost {
            success: vec![0.25, 0.75],
            ..ramped.clone()
        };
        assert_eq!(
            [0.0, 0.25, 0.5, 0.75, 1.0].map(|f| gated.scale(1.0, f)),
            [0.0, 0.0, 0.5, 1.0, 1.0]
        );
        assert_eq!(gated.scale(0.5, 0.5), 0.25, "ramp times success");
        assert_eq!(recent_success(&[], 4), 0.0);
        let history = [1.0, 0.0, 0.0, 1.0, 1.0];
        assert_eq!(recent_success(&history, 4), 0.5);
        assert_eq!(recent_success(&history, 100), 0.6);
        let e = RewardCost {
            ramp: vec![0.6, 0.2],
            ..c.clone()
        }
        .validate("ssac_chain")
        .unwrap_err();
        assert!(e.contains("cost.ramp = [0.6, 0.2]"), "{e}");
        let e = RewardCost {
            success: vec![0.5],
            ..c.clone()
        }
        .validate("ssac_chain")
        .unwrap_err();
        assert!(e.contains("cost.success = [0.5]"), "{e}");
        let bad = RewardCost {
            rate: -1.0,
            ..RewardCost::default()
        };
        let e = bad.validate("ssac_chain").unwrap_err();
        assert!(e.contains("ssac_chain.cost.rate = -1"), "{e}");
        // Ranking the selection net of costs needs a cost.
        let mut cfg = SsacConfig::chain();
        cfg.select.cost = true;
        let e = cfg.validate("ssac_chain").unwrap_err();
        assert!(e.contains("ssac_chain.select.cost = true"), "{e}");
        cfg.cost = c.clone();
        assert!(cfg.validate("ssac_chain").is_ok());
    }

    #[test]
    fn randomized_plants_stay_in_range_and_default_to_nominal() {
        let nominal = AcrobotConfig::default();
        let cfg = SsacConfig {
            randomize_masses: 0.1,
            randomize_velocity: [1.0, 0.5],
            ..SsacConfig::default()
        };
        let mut rng = rng::seeded(3);
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for _ in 0..1000 {
            let p = randomized_plant(&nominal, &cfg, false, &mut rng);
            for m in [p.m1, p.m2] {
                assert!((0.9..1.1).contains(&m), "mass {m}");
                (lo, hi) = (lo.min(m), hi.max(m));
            }
            assert_eq!(p.reset_spread[2..], [1.0, 0.5]);
            assert_eq!((p.l1, p.i2), (nominal.l1, nominal.i2));
        }
        assert!(lo < 0.91 && hi > 1.09, "the range is covered: {lo}..{hi}");
        let off = randomized_plant(&nominal, &SsacConfig::default(), false, &mut rng);
        assert_eq!(off, nominal);
        assert!(
            SsacConfig {
                randomize_masses: 1.0,
                ..SsacConfig::default()
            }
            .validate("ssac")
            .is_err()
        );
    }

    #[test]
    fn the_learning_rate_anneals_from_its_start_to_its_end_factor() {
        let off = SsacConfig::chain();
        assert!(
            off.lr_anneal.is_empty(),
            "chain systems keep a constant rate"
        );
        assert_eq!(off.lr_factor(0.0), 1.0);
        assert_eq!(off.lr_factor(1.0), 1.0);
        let cfg = SsacConfig::default();
        assert_eq!(cfg.lr_anneal, [0.5, 0.1], "the acrobot default");
        assert_eq!(cfg.lr_factor(0.2), 1.0);
        assert_eq!(cfg.lr_factor(0.5), 1.0);
        assert!((cfg.lr_factor(0.75) - 0.55).abs() < 1e-12);
        assert!((cfg.lr_factor(1.0) - 0.1).abs() < 1e-12);
        assert!(
            (cfg.lr_factor(2.0) - 0.1).abs() < 1e-12,
            "clamped past the end"
        );
        // The SSAC phase starts after the gate data: half-way through it at 1.5e6 of 2e6.
        assert_eq!(cfg.sac_lr_at(1_200_000, 1_000_000, 2_000_000), cfg.sac.lr);
        let end = cfg.sac_lr_at(2_000_000, 1_000_000, 2_000_000);
        assert!((end - 0.1 * cfg.sac.lr).abs() < 1e-15, "{end}");
        for bad in [vec![1.0, 0.1], vec![0.5, 1.5], vec![0.5], vec![-0.1, 0.0]] {
            let err = SsacConfig {
                lr_anneal: bad.clone(),
                ..SsacConfig::default()
            }
            .validate("ssac")
            .expect_err("refused");
            assert!(err.contains("ssac.lr_anneal"), "{bad:?}: {err}");
        }
    }
}
