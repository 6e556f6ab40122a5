//! Policy selection (docs/algorithms.md#policy-selection): late in training, the switched
//! policy of the moment (the swing-up policy's mean action, the gate with its hysteresis and
//! the LQR) is tested every `every` steps on a fixed set of training-side episodes, and the run
//! ends with the best one instead of the last.
//!
//! The selection episodes come from the training reset (a seeded stream of the run's own,
//! `selection-episodes`), never from an evaluation seed: it is part of training, as an early
//! stopping rule is, and the evaluation stays held out.

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use crate::algo::sac::SacLearner;
use crate::env::system::Reset;
use crate::env::write_obs;
use crate::nn::{Mlp, TensorStore};
use crate::rng;

use super::gate::Gate;
use super::{Plant, hysteresis};

/// `[ssac.select]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectConfig {
    /// Environment steps between two candidates; 0 (the default): off, the run ends with its
    /// last policy.
    pub every: usize,
    /// Candidates are tested from this fraction of the SSAC phase on (0: from its start); the
    /// last policy is always a candidate.
    pub from: f64,
    /// Selection episodes per candidate (the same episodes for every candidate).
    pub episodes: usize,
    /// The selection episodes' plants have m1, m2 (chains: every link mass) scaled by
    /// independent factors U(1 - w, 1 + w); 0: the nominal plant.
    pub randomize_masses: f64,
    /// The selection plants' mass factors at the corners of their box only (each 1 - w or
    /// 1 + w, the vertices a robust design is checked at), not uniform inside it.
    pub mass_corners: bool,
    /// Half-widths of uniform initial velocities of the selection episodes (acrobot only).
    pub randomize_velocity: [f64; 2],
    /// The fraction of the selection episodes with the perturbations above (masses,
    /// velocities); the others are on the nominal plant from the training reset.
    pub perturbed: f64,
    /// Candidates whose balanced episodes are within this fraction of the episodes of the
    /// best count are tied, and the tie goes to the highest mean return; 0: the most balanced
    /// episodes win, the return only breaks exact ties.
    pub tolerance: f64,
    /// The selection episodes switch at the deployed hysteresis (`[ssac] deploy_hysteresis`);
    /// false (the default): at training's (`hysteresis_on`, `hysteresis_off`). Measured on the
    /// validation seeds, choosing at training's and deploying at G > 0.8 kept more of the
    /// mass-error maps (docs/algorithms.md#deployed-hysteresis).
    pub deployed_hysteresis: bool,
    /// Chain systems: the selection episodes start from this reset instead of the training
    /// reset (same TOML as `env.reset`, e.g. `{kind = "wide", velocity = 20.0}`); unset (the
    /// default): the training reset. Refused on the paper acrobot.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reset: Option<Reset>,
    /// The return that ranks tied candidates has the training reward's costs (`cost`, at full
    /// weight, docs/systems.md#reward-cost) subtracted, so among candidates that balance
    /// alike the cheaper, smoother swing-up wins; false (the default): the plain return.
    /// Needs a cost weight above 0.
    pub cost: bool,
}

impl Default for SelectConfig {
    fn default() -> Self {
        Self {
            every: 0,
            from: 0.5,
            episodes: 1000,
            randomize_masses: 0.0,
            mass_corners: false,
            randomize_velocity: [0.0, 0.0],
            tolerance: 0.0,
            perturbed: 1.0,
            deployed_hysteresis: false,
            reset: None,
            cost: false,
        }
    }
}

impl SelectConfig {
    /// The default of `[ssac]` (`--preset select`, configs/ssac-select.toml; chosen on the
    /// validation seeds, docs/algorithms.md#policy-selection): 51 candidates over the last 30%
    /// of training, 5,000 episodes each with m1, m2 x U(0.9, 1.1) and initial velocities
    /// U(±1 rad/s), ties within 0.1% of the episodes to the higher return.
    pub fn recommended() -> Self {
        Self {
            every: 10_000,
            from: 0.7,
            episodes: 5000,
            randomize_masses: 0.1,
            mass_corners: false,
            randomize_velocity: [1.0, 1.0],
            tolerance: 0.001,
            perturbed: 1.0,
            deployed_hysteresis: false,
            reset: None,
            cost: false,
        }
    }

    pub fn enabled(&self) -> bool {
        self.every > 0
    }

    pub fn validate(&self, section: &str) -> Result<(), String> {
        if !(0.0..=1.0).contains(&self.from) {
            return Err(format!(
                "{section}.from = {}, expected a fraction in [0, 1]",
                self.from
            ));
        }
        if self.enabled() && self.episodes == 0 {
            return Err(format!(
                "{section}.episodes = 0, expected at least one episode while every = {}",
                self.every
            ));
        }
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
        if !(0.0..=1.0).contains(&self.perturbed) {
            return Err(format!(
                "{section}.perturbed = {}, expected a fraction in [0, 1]",
                self.perturbed
            ));
        }
        if !(0.0..1.0).contains(&self.tolerance) {
            return Err(format!(
                "{section}.tolerance = {}, expected a fraction of the episodes in [0, 1)",
                self.tolerance
            ));
        }
        Ok(())
    }

    /// Selection episodes on the perturbed plant.
    fn perturbed_episodes(&self) -> usize {
        (self.perturbed * self.episodes as f64).round() as usize
    }

    /// The tolerance in episodes.
    fn slack(&self) -> usize {
        (self.tolerance * self.episodes as f64).floor() as usize
    }
}

/// One candidate's result on the selection episodes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    pub env_steps: usize,
    /// Episodes that satisfied the training T(s).
    pub balanced: usize,
    pub episodes: usize,
    pub mean_return: f64,
    /// The mean over the episodes of the reward costs summed (at full weight; 0 without
    /// costs; not written then, so a run without costs records what it always did).
    #[serde(default, skip_serializing_if = "no_cost")]
    pub mean_cost: f64,
}

fn no_cost(c: &f64) -> bool {
    *c == 0.0
}

impl Candidate {
    /// The return that ranks tied candidates: with `cost`, net of the reward costs.
    fn ranked_return(&self, cost: bool) -> f64 {
        if cost {
            self.mean_return - self.mean_cost
        } else {
            self.mean_return
        }
    }
}

/// The choice among `candidates`: of those within `slack` balanced episodes of the most
/// balanced, the highest mean return (net of the costs with `cost`; then the most balanced,
/// then the earliest).
fn choose(candidates: &[Candidate], slack: usize, cost: bool) -> Option<usize> {
    let best = candidates.iter().map(|c| c.balanced).max()?;
    let mut chosen: Option<usize> = None;
    for (i, c) in candidates.iter().enumerate() {
        if c.balanced + slack < best {
            continue;
        }
        let better = chosen.is_none_or(|j| {
            let b = &candidates[j];
            (c.ranked_return(cost), c.balanced) > (b.ranked_return(cost), b.balanced)
        });
        if better {
            chosen = Some(i);
        }
    }
    chosen
}

/// What `selection.json` records.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SelectionReport {
    pub candidates: Vec<Candidate>,
    /// The candidate the run ended with.
    pub chosen: Option<Candidate>,
    /// Wall time of the selection episodes, s.
    pub wall_time_s: f64,
}

/// The plants of the selection episodes: nominal, and with the selection's perturbations.
pub struct SelectPlants<P> {
    pub nominal: P,
    pub perturbed: P,
}

/// The selection's running state, in every checkpoint.
#[derive(Clone, Debug)]
pub struct Selection {
    /// Environment steps of the next candidate.
    pub next: usize,
    pub report: SelectionReport,
    /// The candidates that can still be chosen, with their swing-up policy and gate network.
    kept: Vec<(Candidate, Mlp, Mlp)>,
}

impl Selection {
    /// Candidates from `start` (environment steps) on, every `cfg.every`.
    pub fn new(cfg: &SelectConfig, data_steps: usize, total_steps: usize) -> Self {
        let ssac = total_steps.saturating_sub(data_steps) as f64;
        Self {
            next: data_steps + (cfg.from * ssac).ceil() as usize,
            report: SelectionReport::default(),
            kept: Vec::new(),
        }
    }

    /// Whether a candidate is due after `env_steps` (always at the end of the run).
    pub fn due(&self, cfg: &SelectConfig, env_steps: usize, last: bool) -> bool {
        cfg.enabled() && (last || env_steps >= self.next)
    }

    /// Tests the current policy as a candidate.
    pub fn consider<P: Plant>(
        &mut self,
        cfg: &super::SsacConfig,
        plants: &mut SelectPlants<P>,
        learner: &mut SacLearner,
        gate: &mut Gate,
        env_steps: usize,
        seed: u64,
    ) {
        while self.next <= env_steps {
            self.next += cfg.select.every;
        }
        let t = std::time::Instant::now();
        let perturbed = cfg.select.perturbed_episodes();
        let runs = [
            (&mut plants.perturbed, perturbed, "selection-episodes"),
            (
                &mut plants.nominal,
                cfg.select.episodes - perturbed,
                "selection-episodes-nominal",
            ),
        ];
        let mut sum = Tally::default();
        for (plant, n, stream) in runs {
            sum += evaluate(cfg, plant, learner, gate, n, rng::stream(seed, stream));
        }
        let episodes = cfg.select.episodes.max(1) as f64;
        let c = Candidate {
            env_steps,
            balanced: sum.balanced,
            episodes: cfg.select.episodes,
            mean_return: sum.reward / episodes,
            mean_cost: sum.cost / episodes,
        };
        self.report.wall_time_s += t.elapsed().as_secs_f64();
        self.report.candidates.push(c);
        self.kept
            .push((c, learner.policy_mlp().clone(), gate.net.mlp.clone()));
        // A candidate further than the slack below the best can never be chosen again.
        let slack = cfg.select.slack();
        let best = self.kept.iter().map(|k| k.0.balanced).max().unwrap_or(0);
        self.kept.retain(|k| k.0.balanced + slack >= best);
        let kept: Vec<Candidate> = self.kept.iter().map(|k| k.0).collect();
        self.report.chosen = choose(&kept, slack, cfg.select.cost).map(|i| kept[i]);
    }

    /// Ends the run with the chosen candidate: its policy and gate replace the last ones.
    pub fn apply(&self, learner: &mut SacLearner, gate: &mut Gate) {
        let chosen = self.kept.iter().find(|k| Some(k.0) == self.report.chosen);
        if let Some((_, policy, g)) = chosen {
            learner.set_policy_mlp(policy);
            gate.net.mlp.clone_from(g);
        }
    }

    pub fn save_to(&self, store: &mut TensorStore) -> Result<()> {
        let mut kept = Vec::with_capacity(self.kept.len());
        for (i, (c, policy, g)) in self.kept.iter().enumerate() {
            policy.save_to(store, &format!("select.{i}.policy"));
            g.save_to(store, &format!("select.{i}.gate"));
            kept.push(*c);
        }
        let meta = serde_json::to_string(&(self.next, &self.report, kept))
            .context("serialising the policy selection")?;
        store.set_metadata("selection", &meta);
        Ok(())
    }

    /// Restores what [`Selection::save_to`] saved; `like` gives the networks' shapes.
    pub fn load_from(
        &mut self,
        store: &TensorStore,
        policy_like: &Mlp,
        gate_like: &Mlp,
    ) -> Result<()> {
        let Some(meta) = store.metadata("selection") else {
            return Ok(());
        };
        let (next, report, kept): (usize, SelectionReport, Vec<Candidate>) =
            serde_json::from_str(meta).context("checkpoint: the policy selection")?;
        self.next = next;
        self.kept.clear();
        for (i, c) in kept.into_iter().enumerate() {
            let (mut p, mut g) = (policy_like.clone(), gate_like.clone());
            p.load_from(store, &format!("select.{i}.policy"))?;
            g.load_from(store, &format!("select.{i}.gate"))?;
            self.kept.push((c, p, g));
        }
        self.report = report;
        Ok(())
    }
}

/// What a candidate's selection episodes add up to.
#[derive(Clone, Copy, Debug, Default)]
struct Tally {
    balanced: usize,
    /// The rewards summed.
    reward: f64,
    /// The reward costs summed, at full weight.
    cost: f64,
}

impl std::ops::AddAssign for Tally {
    fn add_assign(&mut self, o: Tally) {
        self.balanced += o.balanced;
        self.reward += o.reward;
        self.cost += o.cost;
    }
}

/// The switched policy as it acts at evaluation (deterministic swing-up) on `episodes`
/// selection episodes of `plant`: the balanced ones, their rewards and their reward costs
/// (charged as training charges them, the LQR's steps at its mean input).
fn evaluate<P: Plant>(
    cfg: &super::SsacConfig,
    plant: &mut P,
    learner: &mut SacLearner,
    gate: &mut Gate,
    episodes: usize,
    mut rng: rng::Rng,
) -> Tally {
    let (dim, gate_dim) = (plant.obs_dim(), plant.gate_dim());
    let mut o32 = vec![0.0f32; dim];
    let (mut g, mut a) = ([0.0f32], [0.0f32]);
    // The true post-step observations, which T(s) judges.
    let mut truth = Vec::with_capacity(plant.episode_steps());
    let mut sum = Tally::default();
    let limit = plant.limit();
    let costs = cfg.cost.is_active();
    let (on, off) = if cfg.select.deployed_hysteresis {
        cfg.deployed_hysteresis()
    } else {
        (cfg.hysteresis_on, cfg.hysteresis_off)
    };
    for _ in 0..episodes {
        let mut obs = plant.reset(&mut rng);
        let mut active = false;
        let mut terminated = false;
        let mut prev = 0.0;
        truth.clear();
        loop {
            write_obs(obs.as_ref(), &mut o32);
            gate.probabilities(&o32[..gate_dim], &mut g);
            active = hysteresis(active, g[0] as f64, on, off);
            if !active {
                // Deterministic: the generator is not drawn from.
                learner.act(&o32, &mut rng, true, &mut a);
            }
            let (r, handed) = if !active && cfg.gate_every_substep {
                plant.step_handing_over(a[0], &mut |o| super::gate_accepts(gate, o, on))
            } else {
                (plant.step(active, a[0]), false)
            };
            if costs {
                let action = super::step_action(active, r.input, limit, a[0]) as f64;
                sum.cost += cfg.cost.of(action, prev, r.truth.as_ref());
                prev = action;
            }
            active |= handed;
            sum.reward += r.reward;
            truth.push(r.truth);
            obs = r.obs;
            if r.terminated {
                terminated = true;
                break;
            }
            if r.truncated {
                break;
            }
        }
        sum.balanced += (!terminated && plant.is_balanced(&truth)) as usize;
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(env_steps: usize, balanced: usize, mean_return: f64) -> Candidate {
        Candidate {
            env_steps,
            balanced,
            episodes: 1000,
            mean_return,
            mean_cost: 0.0,
        }
    }

    #[test]
    fn the_choice_is_the_most_balanced_then_the_best_return_within_the_slack() {
        let cs = [
            c(1, 990, 91.0),
            c(2, 1000, 89.0),
            c(3, 998, 90.5),
            c(4, 1000, 89.0),
        ];
        // Exact: the most balanced; equal returns keep the earlier.
        assert_eq!(choose(&cs, 0, false), Some(1));
        // Within 2 episodes of the best: the best return among 2, 3, 4.
        assert_eq!(choose(&cs, 2, false), Some(2));
        assert_eq!(choose(&cs, 10, false), Some(0));
        assert_eq!(choose(&[], 3, false), None);
    }

    #[test]
    fn with_costs_the_tie_goes_to_the_best_return_net_of_them() {
        let cost = |c: Candidate, mean_cost| Candidate { mean_cost, ..c };
        let cs = [
            cost(c(1, 1000, 91.0), 12.0),
            cost(c(2, 998, 90.0), 3.0),
            cost(c(3, 1000, 89.0), 6.0),
        ];
        // The plain return picks 1; net of the costs 2 (87), then 3 (83), then 1 (79).
        assert_eq!(choose(&cs, 2, false), Some(0));
        assert_eq!(choose(&cs, 2, true), Some(1));
        // Outside the slack the count still decides.
        assert_eq!(choose(&cs, 0, true), Some(2));
    }

    #[test]
    fn the_slack_is_a_whole_number_of_episodes() {
        let cfg = SelectConfig {
            every: 1,
            episodes: 5000,
            tolerance: 0.001,
            ..SelectConfig::default()
        };
        assert_eq!(cfg.slack(), 5);
        assert!(cfg.validate("ssac.select").is_ok());
        let bad = SelectConfig {
            tolerance: 1.0,
            ..cfg.clone()
        };
        assert!(bad.validate("ssac.select").is_err());
        let none = SelectConfig { episodes: 0, ..cfg };
        assert!(
            none.validate("ssac.select")
                .unwrap_err()
                .contains("episodes")
        );
    }
}
