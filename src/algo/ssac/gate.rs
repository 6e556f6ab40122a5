//! SSAC's gate G: S -> [0, 1] (docs/algorithms.md#gate): which states the balance controller can
//! take from.
//!
//! - Data: labelled LQR rollouts. Initial states are drawn half near the top, half everywhere;
//!   the LQR runs alone for one episode; the label is T(trajectory). Generated in parallel
//!   (rayon) on the batched acrobot; the states are drawn up front from the seed, so the
//!   result does not depend on the number of threads.
//! - Training: binary cross-entropy with logits and a positive-class weight
//!   `c_w = n_total / n_positive * w` (w = 0.01: a conservative basin), over the whole dataset
//!   in full passes — not a minibatch sample (the paper: the gate otherwise "forgets" the
//!   basin early in training).
//! - Quality: precision (of the states it would hand to the LQR, the fraction the LQR really
//!   balances) and recall on held-out labelled states; gate maps on two slices
//!   (docs/evaluation.md#gate-maps).

use std::f64::consts::PI;
use std::path::Path;

use anyhow::Result;
use rand::Rng as _;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::check::Check;
use crate::env::{AcrobotBatch, AcrobotConfig, StepResult, write_obs};
use crate::env::{Command, LinearFeedback};
use crate::eval::{Criterion, linspace};
use crate::io::write_json;
use crate::nn::bce_with_logits;
use crate::nn::{GradMode, Net, StoreError, TensorStore};
use crate::report::plots;
use crate::rng::{self, Rng};

/// The gate's network, data and training (docs/algorithms.md#gate).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GateConfig {
    /// Hidden layer widths (ReLU); the output is one logit, G = sigmoid(logit).
    pub hidden: Vec<usize>,
    /// Environment steps of labelled LQR rollouts before SSAC starts (episodes x steps).
    pub data_steps: usize,
    /// Range of the "near the top" initial states: th1 in pi/2 ± a, th2 ± b, th1dot ± c,
    /// th2dot ± d.
    pub near_top: [f64; 4],
    /// Half-widths of th1dot and th2dot for the "everywhere" states (angles span the circle).
    pub everywhere_velocity: [f64; 2],
    /// w in the positive-class weight c_w = n_total / n_positive * w.
    pub positive_weight: f64,
    /// Pre-training: passes over the dataset. The authors made 50 passes in batches of 2048
    /// over 250k states (about 6,000 Adam steps); over the default 20k rollouts, 200 passes in
    /// batches of 128 give a similar number of steps (31k) and a gate that hands over.
    pub pretrain_epochs: usize,
    /// Pre-training Adam learning rate.
    pub pretrain_lr: f64,
    /// Batch size of the passes (pre-training and online updates).
    pub batch_size: usize,
    /// Adam learning rate of the online gate updates during SSAC.
    pub lr: f64,
    /// Environment steps between online gate updates.
    pub update_every: usize,
    /// Passes over the whole gate dataset per online update.
    pub update_epochs: usize,
    /// Update the gate online from SSAC's episodes (false: the ablation "no online updates").
    pub online_updates: bool,
    /// Which states of SSAC's episodes become gate labels: `observed` (the paper's default;
    /// `none` in SSAC's, [`GateConfig::recommended`]) labels only
    /// states from which the LQR stayed in charge to the end of the episode — positive if the
    /// episode balanced, negative if it did not and the LQR had at least
    /// `min_negative_steps` agent steps to succeed; `spec` is the paper's literal reading
    /// (docs/deviations.md#gate-labels) (in an unbalanced episode every LQR state is a negative,
    /// even where the gate handed back and the swing-up policy caused the failure).
    pub online_labels: OnlineLabels,
    /// Dataset the class weight `c_w = n_total / n_positive * w` is computed on for online
    /// updates: `pretrain` (default: fixed at its pre-training value) or `all` (the paper's
    /// literal reading, the whole growing dataset). Online positives are many near-duplicate
    /// states near the goal (a balanced episode adds up to 50); with `all` they drive c_w
    /// towards w and the gate's basin shrinks until it hands over nowhere (measured: recall
    /// 0.20 -> 0.008 over one run).
    pub pos_weight_basis: PosWeightBasis,
    /// `observed` labelling: a state is a negative only if the LQR had this many agent steps
    /// from it and still failed (20 steps = 4 s, four time constants of its slowest mode).
    pub min_negative_steps: usize,
    /// Held-out labelled states for the gate's precision and recall.
    pub test_states: usize,
    /// A floor under the gate from a region-of-attraction estimate of the LQR: G = 1 where
    /// `(obs - goal)' P (obs - goal) < rho` (P the Riccati solution), with rho the largest
    /// level below which no sampled LQR rollout fails (see [`RoaFloor`]). Off by default.
    pub roa_floor: bool,
    /// Near-top LQR rollouts sampled (from a fixed stream, the same for every run) to
    /// estimate rho.
    pub roa_samples: usize,
    /// Labelled LQR rollouts added at every online gate update, started at states drawn from
    /// `D_all` (the states the swing-up policy actually visits); labelled like the
    /// pre-training data (T of a whole LQR episode). 0: off (the paper, chain systems);
    /// 10,000 in SSAC's default ([`GateConfig::recommended`]).
    pub rollout_labels: usize,
    /// Fresh pre-trainings tried when the first leaves a dead gate (held-out recall of
    /// G > `hysteresis_on` below [`DEAD_GATE_RECALL`] though the held-out states have
    /// positives): each from its own initialisation and shuffling stream (`gate-retry-K`), the
    /// gate with the best held-out recall kept. 0: off. A run whose first gate is alive draws
    /// exactly as without it (docs/algorithms.md#gate-retries).
    pub pretrain_retries: usize,
    /// Labels robust to a mass error (the paper acrobot): a state is a positive only if the LQR
    /// episode from it balances on the nominal plant and on the four corners of m1, m2 each
    /// scaled by 1 - w or 1 + w, the LQR kept nominal. Every label of the gate (pre-training,
    /// held-out, rollout labels, the `roa_floor` samples) is made so. 0: off (the paper's labels, nominal plant only)
    /// (docs/algorithms.md#robust-labels).
    pub label_masses: f64,
    /// Agent steps of every labelling LQR rollout (the paper acrobot; the whole episode if that
    /// is shorter): a state is a positive only if the LQR balances it within this many steps
    /// (the training criterion judged on that rollout's last `lookback` steps, so at least
    /// that many), a margin for the hand-overs that come late in an episode
    /// and for an LQR slowed by a model error. Applies wherever [`robust_labels`] labels. 0:
    /// off (the paper's labels, one whole episode, `env.episode_steps`); 30 in SSAC's default
    /// ([`GateConfig::recommended`]) (docs/algorithms.md#label-steps).
    pub label_steps: usize,
}

/// A pre-trained gate with a held-out recall below this hands nothing to the LQR.
pub const DEAD_GATE_RECALL: f64 = 0.02;

impl Default for GateConfig {
    fn default() -> Self {
        Self {
            hidden: vec![32, 32],
            data_steps: 1_000_000,
            near_top: [0.5, 1.0, 5.0, 10.0],
            everywhere_velocity: [10.0, 30.0],
            positive_weight: 0.01,
            pretrain_epochs: 200,
            pretrain_lr: 3e-3,
            batch_size: 128,
            lr: 1e-5,
            update_every: 50_000,
            update_epochs: 1,
            online_updates: true,
            online_labels: OnlineLabels::Observed,
            min_negative_steps: 20,
            pos_weight_basis: PosWeightBasis::Pretrain,
            test_states: 10_000,
            roa_floor: false,
            roa_samples: 20_000,
            rollout_labels: 0,
            pretrain_retries: 3,
            label_masses: 0.0,
            label_steps: 0,
        }
    }
}

impl GateConfig {
    /// The gate of SSAC's default on the paper's acrobot (`[ssac.gate]`, `--preset select`):
    /// the paper's, but learning online only from labelled LQR rollouts at visited states
    /// (`online_labels = "none"`, `rollout_labels = 10000`) rather than from the episodes'
    /// observed outcomes, which collapsed training on some seeds
    /// (docs/algorithms.md#rollout-gate), and with every label from a 30-step LQR rollout
    /// (`label_steps = 30`, docs/algorithms.md#label-steps), so the states it trusts leave the
    /// LQR 20 agent steps of margin.
    pub fn recommended() -> Self {
        Self {
            online_labels: OnlineLabels::None,
            rollout_labels: 10_000,
            label_steps: 30,
            ..Self::default()
        }
    }

    /// Agent steps of a labelling rollout on `env`: `label_steps`, or the episode when that is
    /// 0 or shorter.
    pub fn label_horizon(&self, env: &AcrobotConfig) -> usize {
        match self.label_steps {
            0 => env.episode_steps,
            h => h.min(env.episode_steps),
        }
    }

    pub fn validate(&self, section: &str) -> Result<(), String> {
        let c = Check(section);
        c.widths("hidden", &self.hidden)?;
        c.positive("positive_weight", self.positive_weight)?;
        c.positive("pretrain_lr", self.pretrain_lr)?;
        c.positive("lr", self.lr)?;
        c.count("batch_size", self.batch_size, crate::check::MAX_BATCH)?;
        c.at_least_one("update_every", self.update_every)?;
        c.at_least_one("data_steps", self.data_steps)?;
        c.at_least_one("pretrain_epochs", self.pretrain_epochs)?;
        c.count("test_states", self.test_states, 10_000_000)?;
        c.unit("label_masses", self.label_masses, false)?;
        for (i, &w) in self.near_top.iter().enumerate() {
            c.non_negative(&format!("near_top[{i}]"), w)?;
        }
        for (i, &w) in self.everywhere_velocity.iter().enumerate() {
            c.non_negative(&format!("everywhere_velocity[{i}]"), w)?;
        }
        Ok(())
    }
}

/// How SSAC's episodes label gate data (see [`GateConfig::online_labels`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OnlineLabels {
    #[default]
    Observed,
    Spec,
    /// No labels from SSAC's episodes (with `rollout_labels`, only rollout labels).
    None,
}

/// See [`GateConfig::pos_weight_basis`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PosWeightBasis {
    #[default]
    Pretrain,
    All,
}

/// Labelled states: `x` is `n x dim` observations, `y` is 1.0 (the LQR balances from there) or
/// 0.0. `dim` is 4 for the acrobot (the default), the system's observation size otherwise.
#[derive(Clone, Debug, PartialEq)]
pub struct GateData {
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    pub dim: usize,
}

impl Default for GateData {
    fn default() -> Self {
        Self::new(4)
    }
}

impl GateData {
    pub fn new(dim: usize) -> Self {
        Self {
            x: Vec::new(),
            y: Vec::new(),
            dim,
        }
    }

    pub fn len(&self) -> usize {
        self.y.len()
    }

    pub fn is_empty(&self) -> bool {
        self.y.is_empty()
    }

    pub fn positives(&self) -> usize {
        self.y.iter().filter(|&&y| y > 0.5).count()
    }

    /// Adds one labelled observation (its first `dim` entries).
    pub fn push(&mut self, obs: &[f64], label: bool) {
        self.x.extend(obs[..self.dim].iter().map(|&v| v as f32));
        self.y.push(label as u8 as f32);
    }

    pub fn save_to(&self, store: &mut TensorStore, prefix: &str) {
        store.insert(&format!("{prefix}.x"), &[self.len(), self.dim], &self.x);
        store.insert(&format!("{prefix}.y"), &[self.len()], &self.y);
    }

    /// Reads data of observation size `dim` (the run's system's).
    pub fn load_from(store: &TensorStore, prefix: &str, dim: usize) -> Result<Self, StoreError> {
        let n = store
            .shape(&format!("{prefix}.y"))
            .and_then(|s| s.first().copied())
            .unwrap_or(0);
        Ok(Self {
            x: store.get(&format!("{prefix}.x"), &[n, dim])?,
            y: store.get(&format!("{prefix}.y"), &[n])?,
            dim,
        })
    }
}

/// A draw from U(−w, w), or 0 without a draw when w is 0 (a box without extent).
pub fn symmetric(rng: &mut Rng, w: f64) -> f64 {
    if w > 0.0 {
        rng.random_range(-w..w)
    } else {
        0.0
    }
}

/// Initial states for labelling: the first half near the top, the rest everywhere
/// (docs/algorithms.md#gate-data).
pub fn sample_states(cfg: &GateConfig, n: usize, rng: &mut Rng) -> Vec<[f64; 4]> {
    let [a, b, c, d] = cfg.near_top;
    let [vc, vd] = cfg.everywhere_velocity;
    let sym = symmetric;
    (0..n)
        .map(|i| {
            if i < n / 2 {
                [
                    PI / 2.0 + sym(rng, a),
                    sym(rng, b),
                    sym(rng, c),
                    sym(rng, d),
                ]
            } else {
                [
                    rng.random_range(0.0..2.0 * PI),
                    rng.random_range(-PI..PI),
                    sym(rng, vc),
                    sym(rng, vd),
                ]
            }
        })
        .collect()
}

/// T of an LQR rollout of `steps` agent steps from each initial state (one episode:
/// `env.episode_steps`), run in parallel chunks of the batched acrobot.
pub fn label_states(
    states: &[[f64; 4]],
    env: &AcrobotConfig,
    lqr: LinearFeedback,
    criterion: &Criterion,
    steps: usize,
) -> Vec<bool> {
    const CHUNK: usize = 1024;
    states
        .par_chunks(CHUNK)
        .flat_map_iter(|chunk| {
            let n = chunk.len();
            let mut batch = AcrobotBatch::new(env.clone(), n);
            batch.reset_to(chunk);
            let commands = vec![Command::Feedback(lqr); n];
            let mut out = vec![
                StepResult {
                    obs: [0.0; 4],
                    reward: 0.0,
                    torque: 0.0,
                    truncated: false
                };
                n
            ];
            // The rollout's observations, judged by the one T(s) (`Criterion::is_balanced`).
            let mut observations = vec![Vec::with_capacity(steps); n];
            for _ in 0..steps {
                batch.step(&commands, &mut out);
                for (o, r) in observations.iter_mut().zip(&out) {
                    o.push(r.obs);
                }
            }
            observations.into_iter().map(|o| criterion.is_balanced(&o))
        })
        .collect()
}

/// The four corners of the mass box `m1, m2 x (1 ± w)`, the plants of [`robust_labels`].
pub fn mass_corners(w: f64) -> [(f64, f64); 4] {
    let (lo, hi) = (1.0 - w, 1.0 + w);
    [(lo, lo), (lo, hi), (hi, lo), (hi, hi)]
}

/// `env` at each of the [`mass_corners`]: m1 and m2 scaled by the corner's factors.
pub fn mass_corner_plants(env: &AcrobotConfig, w: f64) -> [AcrobotConfig; 4] {
    mass_corners(w).map(|(f1, f2)| AcrobotConfig {
        m1: env.m1 * f1,
        m2: env.m2 * f2,
        ..env.clone()
    })
}

/// The gate's labels: [`label_states`] on the nominal plant and, with `label_masses = w > 0`,
/// also on the [`mass_corners`] (the LQR kept nominal); a positive must balance on all five.
/// Only the states still positive are rolled out on the next corner. With `label_steps > 0`
/// every rollout lasts that many agent steps instead of one episode (the episode if shorter).
pub fn robust_labels(
    cfg: &GateConfig,
    states: &[[f64; 4]],
    env: &AcrobotConfig,
    lqr: LinearFeedback,
    criterion: &Criterion,
) -> Vec<bool> {
    let steps = cfg.label_horizon(env);
    let mut labels = label_states(states, env, lqr, criterion, steps);
    if cfg.label_masses <= 0.0 {
        return labels;
    }
    for corner in mass_corner_plants(env, cfg.label_masses) {
        let positive: Vec<usize> = (0..states.len()).filter(|&i| labels[i]).collect();
        let starts: Vec<[f64; 4]> = positive.iter().map(|&i| states[i]).collect();
        for (&i, ok) in positive
            .iter()
            .zip(label_states(&starts, &corner, lqr, criterion, steps))
        {
            labels[i] = ok;
        }
    }
    labels
}

/// Labelled LQR rollouts worth `steps` environment steps (docs/algorithms.md#gate-data).
pub fn generate(
    cfg: &GateConfig,
    env: &AcrobotConfig,
    lqr: LinearFeedback,
    criterion: &Criterion,
    steps: usize,
    rng: &mut Rng,
) -> GateData {
    let n = steps / env.episode_steps.max(1);
    let states = sample_states(cfg, n, rng);
    let labels = robust_labels(cfg, &states, env, lqr, criterion);
    let mut data = GateData::default();
    for (s, &l) in states.iter().zip(&labels) {
        data.push(&crate::env::acrobot::observe(s), l);
    }
    data
}

/// The paper's positive-class weight `c_w = n_total / n_positive * w` (1 without positives),
/// docs/algorithms.md#gate-training.
pub fn class_weight(data: &GateData, w: f64) -> f64 {
    match data.positives() {
        0 => 1.0,
        p => data.len() as f64 / p as f64 * w,
    }
}

/// The gate network with its optimiser and workspace (one [`Net`], as SAC's networks).
#[derive(Clone, Debug)]
pub struct Gate {
    pub net: Net,
    /// G = 1 inside the LQR's estimated region of attraction (`roa_floor`).
    pub floor: Option<RoaFloor>,
    grad: Vec<f32>,
    /// Observation size (4 for the acrobot).
    dim: usize,
}

/// One gate-training summary.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct GateFit {
    pub loss: f64,
    pub samples: usize,
    pub positives: usize,
    pub pos_weight: f64,
}

impl Gate {
    /// The acrobot's gate (4 inputs).
    pub fn new(cfg: &GateConfig, rng: &mut Rng) -> Self {
        Self::with_inputs(cfg, 4, rng)
    }

    /// A gate over observations of size `dim`.
    pub fn with_inputs(cfg: &GateConfig, dim: usize, rng: &mut Rng) -> Self {
        let mut sizes = vec![dim];
        sizes.extend(&cfg.hidden);
        sizes.push(1);
        Self {
            net: Net::new(&sizes, cfg.lr, cfg.batch_size, rng),
            grad: vec![0.0; cfg.batch_size],
            floor: None,
            dim,
        }
    }

    /// Observation size.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// G(s) = sigmoid(logit) for a batch of observations (`n x dim`).
    pub fn probabilities(&mut self, obs: &[f32], out: &mut [f32]) {
        let d = self.dim;
        let n = obs.len() / d;
        let Net { mlp, ws, .. } = &mut self.net;
        let cap = ws.max_batch();
        for start in (0..n).step_by(cap) {
            let end = (start + cap).min(n);
            let logits = mlp.forward(ws, &obs[d * start..d * end]);
            for (o, &l) in out[start..end].iter_mut().zip(logits) {
                *o = 1.0 / (1.0 + (-l).exp());
            }
        }
        if let Some(floor) = &self.floor {
            for (o, x) in out[..n].iter_mut().zip(obs.chunks_exact(d)) {
                if floor.contains(x) {
                    *o = 1.0;
                }
            }
        }
    }

    /// `epochs` shuffled passes over the whole dataset in minibatches, BCE with logits and
    /// the positive-class weight `pos_weight` (see [`class_weight`]).
    pub fn fit(
        &mut self,
        data: &GateData,
        epochs: usize,
        lr: f64,
        pos_weight: f64,
        rng: &mut Rng,
    ) -> GateFit {
        let n = data.len();
        let positives = data.positives();
        let mut fit = GateFit {
            loss: f64::NAN,
            samples: n,
            positives,
            pos_weight,
        };
        if n == 0 || epochs == 0 {
            return fit;
        }
        self.net.opt.set_lr(lr);
        let batch = self.net.ws.max_batch();
        let mut order: Vec<usize> = (0..n).collect();
        let d = self.dim;
        let mut xb = vec![0.0f32; d * batch];
        let mut yb = vec![0.0f32; batch];
        for _ in 0..epochs {
            // Fisher-Yates with the run's RNG (deterministic).
            for i in (1..n).rev() {
                order.swap(i, rng.random_range(0..=i));
            }
            let mut total = 0.0;
            for chunk in order.chunks(batch) {
                let m = chunk.len();
                for (k, &i) in chunk.iter().enumerate() {
                    xb[d * k..d * k + d].copy_from_slice(&data.x[d * i..d * i + d]);
                    yb[k] = data.y[i];
                }
                let Net { mlp, ws, .. } = &mut self.net;
                let logits = mlp.forward(ws, &xb[..d * m]);
                let loss = bce_with_logits(
                    logits,
                    &yb[..m],
                    pos_weight as f32,
                    Some(&mut self.grad[..m]),
                );
                total += loss as f64 * m as f64;
                mlp.backward(ws, &self.grad[..m], GradMode::Overwrite, None);
                self.net.step();
            }
            fit.loss = total / n as f64;
        }
        fit
    }

    pub fn save_to(&self, store: &mut TensorStore, prefix: &str) {
        self.net.save(store, prefix);
    }

    pub fn load_from(&mut self, store: &TensorStore, prefix: &str) -> Result<(), StoreError> {
        self.net.load(store, prefix)
    }
}

/// How well the gate's hand-over decision (G > threshold) matches the truth.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GateQuality {
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub threshold: f64,
    pub states: usize,
    /// States the LQR really balances from.
    pub positives: usize,
    /// States the gate would hand to the LQR.
    pub predicted_positive: usize,
    /// Of the states handed to the LQR, the fraction the LQR balances.
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub precision: f64,
    /// Of the states the LQR balances from, the fraction the gate hands over.
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub recall: f64,
    #[serde(deserialize_with = "crate::io::f64_or_nan")]
    pub accuracy: f64,
}

pub fn quality(gate: &mut Gate, test: &GateData, threshold: f64) -> GateQuality {
    let mut p = vec![0.0f32; test.len()];
    gate.probabilities(&test.x, &mut p);
    let (mut tp, mut fp, mut fneg, mut correct) = (0usize, 0usize, 0usize, 0usize);
    for (&prob, &y) in p.iter().zip(&test.y) {
        let (pred, truth) = (prob as f64 > threshold, y > 0.5);
        match (pred, truth) {
            (true, true) => tp += 1,
            (true, false) => fp += 1,
            (false, true) => fneg += 1,
            (false, false) => {}
        }
        correct += (pred == truth) as usize;
    }
    let ratio = |a: usize, b: usize| {
        if b == 0 {
            f64::NAN
        } else {
            a as f64 / b as f64
        }
    };
    GateQuality {
        threshold,
        states: test.len(),
        positives: tp + fneg,
        predicted_positive: tp + fp,
        precision: ratio(tp, tp + fp),
        recall: ratio(tp, tp + fneg),
        accuracy: ratio(correct, test.len()),
    }
}

/// The gate's output on the two slices of docs/evaluation.md#gate-maps, as written to
/// `gate_map_*.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GateMap {
    pub slice: String,
    pub x_name: String,
    pub y_name: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    /// `g[i][j]` = G at `(x[i], y[j])`.
    pub g: Vec<Vec<f64>>,
}

/// Gate maps on the slice th1dot = th2dot = 0 (angles) and th1 = pi/2, th2 = 0 (velocities).
pub fn gate_maps(gate: &mut Gate, cfg: &GateConfig, points: usize) -> [GateMap; 2] {
    let th1 = linspace(0.0, 2.0 * PI, points);
    let th2 = linspace(-PI, PI, points);
    let [vc, vd] = cfg.everywhere_velocity;
    let d1 = linspace(-vc, vc, points);
    let d2 = linspace(-vd, vd, points);
    let mut map = |x: &[f64], y: &[f64], at: &dyn Fn(f64, f64) -> [f64; 4]| {
        let mut obs = Vec::with_capacity(4 * x.len() * y.len());
        for &a in x {
            for &b in y {
                let mut o = [0.0f32; 4];
                write_obs(&at(a, b), &mut o);
                obs.extend_from_slice(&o);
            }
        }
        let mut p = vec![0.0f32; x.len() * y.len()];
        gate.probabilities(&obs, &mut p);
        p.chunks(y.len())
            .map(|r| r.iter().map(|&v| v as f64).collect())
            .collect::<Vec<Vec<f64>>>()
    };
    let g_angles = map(&th1, &th2, &|a, b| [a, b, 0.0, 0.0]);
    let g_vel = map(&d1, &d2, &|a, b| [PI / 2.0, 0.0, a, b]);
    [
        GateMap {
            slice: "th1dot = th2dot = 0".into(),
            x_name: "th1".into(),
            y_name: "th2".into(),
            x: th1,
            y: th2,
            g: g_angles,
        },
        GateMap {
            slice: "th1 = pi/2, th2 = 0".into(),
            x_name: "th1dot".into(),
            y_name: "th2dot".into(),
            x: d1,
            y: d2,
            g: g_vel,
        },
    ]
}

/// Writes `gate_map_{tag}_angles` and `gate_map_{tag}_velocities` (JSON, PNG, SVG).
pub fn write_gate_maps(dir: &Path, maps: &[GateMap; 2], tag: &str) -> Result<()> {
    // The figures name the slices in the paper's symbols (θ̇ as dθ/dt: the PNG renderer places a
    // combining dot over the next glyph); the JSON keeps its ASCII names.
    for (map, name, slice, units) in [
        (
            &maps[0],
            "angles",
            "dθ₁/dt = dθ₂/dt = 0",
            ("θ₁ [rad]", "θ₂ [rad]"),
        ),
        (
            &maps[1],
            "velocities",
            "θ₁ = π/2, θ₂ = 0",
            ("dθ₁/dt [rad/s]", "dθ₂/dt [rad/s]"),
        ),
    ] {
        let stem = dir.join(format!("gate_map_{tag}_{name}"));
        write_json(&stem.with_extension("json"), map)?;
        plots::heatmap(
            &stem,
            &map.x,
            &map.y,
            &map.g,
            &format!("Gate G(s) {tag} training, slice {slice}"),
            units.0,
            units.1,
            "G(s)",
            (0.0, 1.0),
        )?;
    }
    Ok(())
}

/// A held-out labelled set from an independent stream (same distribution as the gate data).
pub fn test_set(
    cfg: &GateConfig,
    env: &AcrobotConfig,
    lqr: LinearFeedback,
    criterion: &Criterion,
    seed: u64,
) -> GateData {
    let mut rng = rng::stream(seed, "gate-test-states");
    generate(
        cfg,
        env,
        lqr,
        criterion,
        cfg.test_states * env.episode_steps,
        &mut rng,
    )
}

/// An estimate of the LQR's region of attraction, `{obs : (obs - goal)' P (obs - goal) <
/// rho}` with P the Riccati solution (the LQR's quadratic Lyapunov function). rho is the
/// smallest level of any sampled near-top state from which the LQR episode fails T(s): the
/// largest sublevel set that holds no observed failure. Sampled from a fixed stream, so the
/// estimate is a function of the model, the LQR and the criterion alone (a run and its
/// evaluation compute the same one).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RoaFloor {
    pub p: [[f64; 4]; 4],
    pub goal: [f64; 4],
    pub rho: f64,
    /// Sampled states, and of those inside the level set the fraction the LQR balances
    /// (1 by construction) and of the balanced ones the fraction inside (its recall).
    pub samples: usize,
    pub recall: f64,
}

impl RoaFloor {
    pub fn level(&self, obs: &[f32]) -> f64 {
        let x: [f64; 4] = std::array::from_fn(|i| obs[i] as f64 - self.goal[i]);
        let mut v = 0.0;
        for i in 0..4 {
            for j in 0..4 {
                v += x[i] * self.p[i][j] * x[j];
            }
        }
        v
    }

    pub fn contains(&self, obs: &[f32]) -> bool {
        self.level(obs) < self.rho
    }

    pub fn estimate(
        cfg: &GateConfig,
        env: &AcrobotConfig,
        lqr: &crate::control::Lqr,
        criterion: &Criterion,
    ) -> Self {
        let mut rng = rng::stream(0, "lqr-region-of-attraction");
        // Twice the samples, of which sample_states puts the first half near the top.
        let states: Vec<[f64; 4]> = sample_states(cfg, 2 * cfg.roa_samples, &mut rng)
            .into_iter()
            .take(cfg.roa_samples)
            .collect();
        // The floor is a gate label too: under `label_masses` it must hold only robust positives.
        let labels = robust_labels(cfg, &states, env, lqr.feedback(), criterion);
        let p: [[f64; 4]; 4] = std::array::from_fn(|i| std::array::from_fn(|j| lqr.p[(i, j)]));
        let mut floor = Self {
            p,
            goal: lqr.goal,
            rho: f64::INFINITY,
            samples: states.len(),
            recall: 0.0,
        };
        let levels: Vec<f64> = states
            .iter()
            .map(|s| {
                let mut o = [0.0f32; 4];
                write_obs(&crate::env::acrobot::observe(s), &mut o);
                floor.level(&o)
            })
            .collect();
        (floor.rho, floor.recall) = largest_safe_level(&levels, &labels);
        floor
    }
}

/// Of sampled states with Lyapunov levels `levels` and LQR outcomes `balanced`: rho, the
/// smallest level of a failure (the largest sublevel set without an observed failure), and the
/// fraction of the balanced states that lie below it (its recall).
pub fn largest_safe_level(levels: &[f64], balanced: &[bool]) -> (f64, f64) {
    let rho = levels
        .iter()
        .zip(balanced)
        .filter(|(_, ok)| !**ok)
        .map(|(v, _)| *v)
        .fold(f64::INFINITY, f64::min);
    let positives = balanced.iter().filter(|&&b| b).count();
    let inside = levels.iter().filter(|&&v| v < rho).count();
    (rho, inside as f64 / positives.max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{Lqr, LqrConfig};

    #[test]
    fn mass_robust_labels_are_the_nominal_positives_every_corner_balances() {
        let (env, criterion) = (AcrobotConfig::default(), Criterion::default());
        let lqr = Lqr::design(&env, &LqrConfig::default()).expect("LQR");
        let mut rng = rng::stream(11, "test");
        let cfg = GateConfig::default();
        let states: Vec<[f64; 4]> = sample_states(&cfg, 6000, &mut rng)[..3000].to_vec();
        let nominal = robust_labels(&cfg, &states, &env, lqr.feedback(), &criterion);
        assert_eq!(
            nominal,
            label_states(&states, &env, lqr.feedback(), &criterion, env.episode_steps)
        );
        let w = 0.2;
        let robust_cfg = GateConfig {
            label_masses: w,
            ..cfg
        };
        let robust = robust_labels(&robust_cfg, &states, &env, lqr.feedback(), &criterion);
        assert_eq!(
            mass_corners(0.5),
            [(0.5, 0.5), (0.5, 1.5), (1.5, 0.5), (1.5, 1.5)]
        );
        let corners: Vec<Vec<bool>> = mass_corner_plants(&env, w)
            .iter()
            .map(|plant| {
                label_states(
                    &states,
                    plant,
                    lqr.feedback(),
                    &criterion,
                    env.episode_steps,
                )
            })
            .collect();
        assert_eq!(corners.len(), 4);
        assert_eq!(
            mass_corner_plants(&env, w)[1].m2,
            env.m2 * (1.0 + w),
            "the second corner is (1 - w, 1 + w)"
        );
        for i in 0..states.len() {
            let every = nominal[i] && corners.iter().all(|c| c[i]);
            assert_eq!(robust[i], every, "state {:?}", states[i]);
        }
        let count = |l: &[bool]| l.iter().filter(|&&b| b).count();
        // Near the top, some nominal positives fail with a 20% mass error, not all of them.
        assert!(
            count(&robust) > 0 && count(&robust) < count(&nominal),
            "{} of {}",
            count(&robust),
            count(&nominal)
        );
        let bad = GateConfig {
            label_masses: 1.0,
            ..GateConfig::default()
        };
        assert!(
            bad.validate("ssac.gate")
                .unwrap_err()
                .contains("label_masses")
        );
    }

    #[test]
    fn shortened_labels_judge_a_shorter_lqr_rollout() {
        let (env, criterion) = (AcrobotConfig::default(), Criterion::default());
        let lqr = Lqr::design(&env, &LqrConfig::default()).expect("LQR");
        let mut rng = rng::stream(12, "test");
        let cfg = GateConfig::default();
        let states: Vec<[f64; 4]> = sample_states(&cfg, 6000, &mut rng)[..3000].to_vec();
        let whole = robust_labels(&cfg, &states, &env, lqr.feedback(), &criterion);
        let short_cfg = GateConfig {
            label_steps: 30,
            ..cfg.clone()
        };
        let short = robust_labels(&short_cfg, &states, &env, lqr.feedback(), &criterion);
        assert_eq!(
            short,
            label_states(&states, &env, lqr.feedback(), &criterion, 30)
        );
        // Near the top the LQR settles for good once it has: a state balanced within 30 steps
        // is balanced at 50, and some take longer than 30.
        let count = |l: &[bool]| l.iter().filter(|&&b| b).count();
        assert!(short.iter().zip(&whole).all(|(&s, &w)| !s || w));
        assert!(
            count(&short) > 0 && count(&short) < count(&whole),
            "{} of {}",
            count(&short),
            count(&whole)
        );
        // With mass-robust labels too, each corner is judged on the shorter rollout.
        let both = GateConfig {
            label_masses: 0.1,
            ..short_cfg.clone()
        };
        let robust = robust_labels(&both, &states, &env, lqr.feedback(), &criterion);
        let corners_ok = |i: usize| {
            mass_corner_plants(&env, 0.1).iter().all(|plant| {
                label_states(&states[i..i + 1], plant, lqr.feedback(), &criterion, 30)[0]
            })
        };
        for i in (0..states.len()).filter(|&i| short[i]).take(50) {
            assert_eq!(robust[i], corners_ok(i), "state {:?}", states[i]);
        }
        // An episode shorter than `label_steps` is labelled whole.
        let twelve = AcrobotConfig {
            episode_steps: 12,
            ..env.clone()
        };
        assert_eq!(short_cfg.label_horizon(&twelve), 12);
        assert_eq!(short_cfg.label_horizon(&env), 30);
        assert_eq!(cfg.label_horizon(&env), 50);
        assert_eq!(
            robust_labels(
                &short_cfg,
                &states[..500],
                &twelve,
                lqr.feedback(),
                &criterion
            ),
            label_states(&states[..500], &twelve, lqr.feedback(), &criterion, 12)
        );
    }

    #[test]
    fn roa_floor_holds_only_states_the_lqr_balances() {
        let (cfg, env, criterion) = (
            GateConfig {
                roa_samples: 4000,
                ..GateConfig::default()
            },
            AcrobotConfig::default(),
            Criterion::default(),
        );
        let lqr = Lqr::design(&env, &LqrConfig::default()).expect("LQR");
        let floor = RoaFloor::estimate(&cfg, &env, &lqr, &criterion);
        assert_eq!(floor, RoaFloor::estimate(&cfg, &env, &lqr, &criterion));
        assert!(
            floor.rho.is_finite() && floor.rho > 0.0,
            "rho {}",
            floor.rho
        );
        let goal = lqr.goal.map(|x| x as f32);
        assert!(floor.contains(&goal));
        assert!(
            !floor.contains(&[3.0 * PI as f32 / 2.0, 0.0, 0.0, 0.0]),
            "hanging down"
        );
        // Independent near-top states: inside the level set, the LQR balances.
        let mut rng = rng::stream(7, "test");
        let states: Vec<[f64; 4]> = sample_states(&cfg, 8000, &mut rng)[..4000].to_vec();
        let labels = label_states(&states, &env, lqr.feedback(), &criterion, env.episode_steps);
        let (mut inside, mut ok) = (0, 0);
        for (s, &l) in states.iter().zip(&labels) {
            let o = crate::env::acrobot::observe(s).map(|x| x as f32);
            if floor.contains(&o) {
                inside += 1;
                ok += l as usize;
            }
        }
        assert!(inside > 100, "{inside} of 4000 inside");
        assert!(
            ok as f64 >= 0.99 * inside as f64,
            "{ok} of {inside} balanced"
        );
        // The floor lifts the gate to 1 inside, and leaves it alone outside.
        let mut gate = Gate::new(&cfg, &mut rng::seeded(1));
        let obs = [goal, [3.0 * PI as f32 / 2.0, 0.0, 0.0, 0.0]].concat();
        let (mut plain, mut floored) = ([0.0f32; 2], [0.0f32; 2]);
        gate.probabilities(&obs, &mut plain);
        gate.floor = Some(floor);
        gate.probabilities(&obs, &mut floored);
        assert_eq!(floored, [1.0, plain[1]]);
    }
}

#[cfg(test)]
mod training_tests {
    use super::*;
    use crate::control::{FeedbackOnly, Lqr, LqrConfig};
    use crate::eval;
    use crate::rng;

    fn data(points: &[([f64; 4], bool)]) -> GateData {
        let mut d = GateData::default();
        for (o, l) in points {
            d.push(o, *l);
        }
        d
    }

    #[test]
    fn class_weight_is_total_over_positives_times_w() {
        let z = [0.0; 4];
        let ten: Vec<([f64; 4], bool)> = (0..10).map(|i| (z, i < 2)).collect();
        assert_eq!(class_weight(&data(&ten), 0.5), 10.0 / 2.0 * 0.5);
        assert_eq!(class_weight(&data(&ten), 1.0), 5.0);
        let none: Vec<([f64; 4], bool)> = (0..10).map(|_| (z, false)).collect();
        assert_eq!(
            class_weight(&data(&none), 0.5),
            1.0,
            "no positives: weight 1"
        );
        assert_eq!(class_weight(&GateData::default(), 0.5), 1.0);
    }

    #[test]
    fn the_gate_fits_a_separable_toy_set() {
        // Positives near the top (th1 = pi/2), negatives hanging down, 100 each.
        let mut r = rng::seeded(1);
        let mut points = Vec::new();
        for i in 0..200 {
            let top = i % 2 == 0;
            let th1 = if top { PI / 2.0 } else { -PI / 2.0 };
            let o = [
                th1 + r.random_range(-0.3..0.3),
                r.random_range(-0.3..0.3),
                r.random_range(-1.0..1.0),
                r.random_range(-1.0..1.0),
            ];
            points.push((o, top));
        }
        let d = data(&points);
        let cfg = GateConfig::default();
        let mut gate = Gate::new(&cfg, &mut rng::seeded(2));
        let before = gate
            .fit(&d, 1, 3e-3, class_weight(&d, 0.5), &mut rng::seeded(3))
            .loss;
        let after = gate
            .fit(&d, 200, 3e-3, class_weight(&d, 0.5), &mut rng::seeded(4))
            .loss;
        assert!(after < 0.1 * before, "loss {before} -> {after}");
        let mut g = vec![0.0f32; d.len()];
        gate.probabilities(&d.x, &mut g);
        for (k, (&p, &y)) in g.iter().zip(&d.y).enumerate() {
            if y > 0.5 {
                assert!(p > 0.9, "positive {k}: G = {p}");
            } else {
                assert!(p < 0.5, "negative {k}: G = {p}");
            }
        }
        let q = quality(&mut gate, &d, 0.9);
        assert_eq!(q.accuracy, 1.0, "{q:?}");
    }

    #[test]
    fn labels_are_t_of_the_lqr_rollout() {
        // The labels must be what the evaluation's own rollout of the LQR alone says.
        let env = AcrobotConfig::default();
        let lqr = Lqr::design(&env, &LqrConfig::default())
            .expect("design")
            .feedback();
        let criterion = Criterion::default();
        let cfg = GateConfig::default();
        let states = sample_states(&cfg, 400, &mut rng::seeded(6));
        let labels = label_states(&states, &env, lqr, &criterion, env.episode_steps);
        let episodes = eval::run_episodes(&mut FeedbackOnly(lqr), &env, &states, env.episode_steps);
        let expected: Vec<bool> = episodes
            .iter()
            .map(|e| criterion.is_balanced(&e.observations))
            .collect();
        assert_eq!(labels, expected);
        let positives = labels.iter().filter(|&&l| l).count();
        assert!(
            positives > 20 && positives < 380,
            "{positives} of 400: both classes must occur for the comparison to mean anything"
        );
    }
}
