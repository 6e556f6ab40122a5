//! The acrobot against reference data computed independently of this code
//! (`tests/data/acrobot_trajectories.json`, a numpy port of the authors' environment).

use serde::Deserialize;
use ssac::env::{Acrobot, AcrobotBatch, AcrobotConfig, GOAL, StepResult};
use ssac::env::{Command, LinearFeedback};

#[derive(Deserialize)]
struct Reference {
    #[serde(rename = "K_used_for_lqr")]
    k_used_for_lqr: [f64; 4],
    trajectories: Vec<Trajectory>,
    lqr_rollouts: LqrRollouts,
}

#[derive(Deserialize)]
struct Trajectory {
    name: String,
    init_state: [f64; 4],
    actions: Vec<f64>,
    applied_torque: Vec<f64>,
    obs: Vec<[f64; 4]>,
    raw_state: Vec<[f64; 4]>,
    reward: Vec<f64>,
    episode_return_50: f64,
}

#[derive(Deserialize)]
struct LqrRollouts {
    rollouts: Vec<LqrRollout>,
}

#[derive(Deserialize)]
struct LqrRollout {
    name: String,
    init_state: [f64; 4],
    #[serde(rename = "hold_0.2s")]
    hold: HoldRollout,
    #[serde(rename = "per_substep_0.01s")]
    per_substep: SubstepRollout,
    #[serde(rename = "T_l2_0.1_last10_of_50_hold")]
    balanced_hold: bool,
    #[serde(rename = "T_l2_0.1_last10_of_50_substep")]
    balanced_substep: bool,
}

#[derive(Deserialize)]
struct HoldRollout {
    torque_per_step: Vec<f64>,
    obs: Vec<[f64; 4]>,
}

#[derive(Deserialize)]
struct SubstepRollout {
    torque_per_substep: Vec<f64>,
    #[serde(rename = "obs_every_0.2s")]
    obs: Vec<[f64; 4]>,
    #[serde(rename = "reward_every_0.2s")]
    reward: Vec<f64>,
}

fn reference() -> Reference {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/acrobot_trajectories.json"
    );
    let text = std::fs::read_to_string(path).expect("reference data is in the repository");
    serde_json::from_str(&text).expect("reference data parses")
}

/// Episodes are 50 steps; the reference has the authors' 51.
const STEPS: usize = 50;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1.0)
}

fn assert_close4(what: &str, step: usize, got: &[f64; 4], want: &[f64; 4], tol: f64) {
    for i in 0..4 {
        assert!(
            close(got[i], want[i], tol),
            "{what}, step {}: component {i} = {} but the reference has {} (tol {tol})",
            step + 1,
            got[i],
            want[i]
        );
    }
}

fn paper_feedback(reference: &Reference) -> LinearFeedback {
    LinearFeedback {
        gain: reference.k_used_for_lqr,
        goal: GOAL,
    }
}

fn empty_result() -> StepResult {
    StepResult {
        obs: [0.0; 4],
        reward: 0.0,
        torque: 0.0,
        truncated: false,
    }
}

// Every open-loop reference trajectory is reproducible to 1e-9: the reference file's
// `first_step_dev_exceeds_vs_mpmath40` is null for all of them (an independent float64
// implementation stays within 1e-9 of a 40-digit evaluation for all 51 steps).
const OPEN_LOOP_TOL: f64 = 1e-9;

#[test]
fn scalar_acrobot_reproduces_every_open_loop_trajectory() {
    let reference = reference();
    assert_eq!(reference.trajectories.len(), 8);
    for t in &reference.trajectories {
        let mut env = Acrobot::new(AcrobotConfig::default());
        env.reset_to(t.init_state);
        let mut ret = 0.0;
        for k in 0..STEPS {
            let r = env.step(Command::Hold(t.actions[k]));
            assert_close4(&t.name, k, &r.obs, &t.obs[k], OPEN_LOOP_TOL);
            assert_close4(&t.name, k, &env.state(), &t.raw_state[k], OPEN_LOOP_TOL);
            assert!(
                close(r.reward, t.reward[k], OPEN_LOOP_TOL),
                "{} reward",
                t.name
            );
            assert_eq!(r.torque, t.applied_torque[k], "{}: clipped torque", t.name);
            assert_eq!(r.truncated, k + 1 == STEPS);
            ret += r.reward;
        }
        assert!(close(ret, t.episode_return_50, 1e-8), "{} return", t.name);
    }
}

#[test]
fn batched_acrobot_reproduces_every_open_loop_trajectory() {
    let reference = reference();
    let inits: Vec<[f64; 4]> = reference
        .trajectories
        .iter()
        .map(|t| t.init_state)
        .collect();
    let mut batch = AcrobotBatch::new(AcrobotConfig::default(), inits.len());
    batch.reset_to(&inits);
    let mut out = vec![empty_result(); inits.len()];
    for k in 0..STEPS {
        let commands: Vec<Command> = reference
            .trajectories
            .iter()
            .map(|t| Command::Hold(t.actions[k]))
            .collect();
        batch.step(&commands, &mut out);
        for (j, t) in reference.trajectories.iter().enumerate() {
            assert_close4(&t.name, k, &out[j].obs, &t.obs[k], OPEN_LOOP_TOL);
            assert_close4(&t.name, k, &batch.state(j), &t.raw_state[k], OPEN_LOOP_TOL);
            assert!(close(out[j].reward, t.reward[k], OPEN_LOOP_TOL));
            assert_eq!(out[j].torque, t.applied_torque[k]);
        }
    }
}

#[test]
fn lqr_every_substep_balances_as_the_reference() {
    let reference = reference();
    let law = paper_feedback(&reference);
    for r in &reference.lqr_rollouts.rollouts {
        assert!(r.balanced_substep);
        let mut env = Acrobot::new(AcrobotConfig::default());
        env.reset_to(r.init_state);
        let mut substep_torques = Vec::new();
        for k in 0..STEPS {
            let res = env.step_recorded(Command::Feedback(law), |_, tau| substep_torques.push(tau));
            // The closed loop contracts, so roundoff does not grow: compare tightly.
            assert_close4(&r.name, k, &res.obs, &r.per_substep.obs[k], 1e-8);
            assert!(close(res.reward, r.per_substep.reward[k], 1e-8));
        }
        for (i, (got, want)) in substep_torques
            .iter()
            .zip(&r.per_substep.torque_per_substep)
            .enumerate()
        {
            assert!(close(*got, *want, 1e-6), "{}: substep {i} torque", r.name);
        }
        let last = env.obs();
        let dist = (0..4)
            .map(|i| (last[i] - GOAL[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(dist < 1e-3, "{}: ends {dist} from the goal", r.name);
    }
}

#[test]
fn lqr_held_for_the_agent_step_falls_as_the_reference() {
    let reference = reference();
    let law = paper_feedback(&reference);
    for r in &reference.lqr_rollouts.rollouts {
        assert!(!r.balanced_hold);
        let mut env = Acrobot::new(AcrobotConfig::default());
        let mut obs = env.reset_to(r.init_state);
        let mut max_dist: f64 = 0.0;
        for k in 0..STEPS {
            let tau = law.torque(&obs);
            let res = env.step(Command::Hold(tau));
            // The held loop is violently unstable (saturating bang-bang); compare the first
            // steps, before roundoff has grown, then only the qualitative outcome.
            if k < 3 {
                assert_eq!(
                    res.torque, r.hold.torque_per_step[k],
                    "{}: step {k}",
                    r.name
                );
                assert_close4(&r.name, k, &res.obs, &r.hold.obs[k], 1e-6);
            }
            obs = res.obs;
            let d = (0..4)
                .map(|i| (obs[i] - GOAL[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            max_dist = max_dist.max(d);
        }
        assert!(max_dist > 1.0, "{}: the held LQR should fall", r.name);
    }
}

#[test]
fn batched_lqr_rollouts_match_the_reference() {
    let reference = reference();
    let law = paper_feedback(&reference);
    let inits: Vec<[f64; 4]> = reference
        .lqr_rollouts
        .rollouts
        .iter()
        .map(|r| r.init_state)
        .collect();
    let mut batch = AcrobotBatch::new(AcrobotConfig::default(), inits.len());
    batch.reset_to(&inits);
    let mut out = vec![empty_result(); inits.len()];
    let commands = vec![Command::Feedback(law); inits.len()];
    for k in 0..STEPS {
        batch.step(&commands, &mut out);
        for (j, r) in reference.lqr_rollouts.rollouts.iter().enumerate() {
            assert_close4(&r.name, k, &out[j].obs, &r.per_substep.obs[k], 1e-8);
        }
    }
}
