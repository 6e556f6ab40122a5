use super::actor_critic::orthogonal;
use super::*;
use crate::env::Transition;
use nalgebra::DMatrix;
use rand_distr::{Distribution, StandardNormal};

#[test]
fn gae_matches_a_hand_computation() {
    // Two environments, three steps; env 0 truncates at t = 1 (its reward already holds
    // gamma V(final obs)), env 1 terminates at t = 0.
    let (gamma, lambda) = (0.9, 0.5);
    let rewards = [1.0, 2.0, 0.5, -1.0, 2.0, 1.0];
    let values = [0.2, 0.4, 1.0, 0.1, 0.3, 0.6];
    let terminated = [false, true, false, false, false, false];
    let truncated = [false, false, true, false, false, false];
    let last_values = [0.7, -0.3];
    let (mut adv, mut ret) = ([0.0f32; 6], [0.0f32; 6]);
    gae(
        &rewards,
        &values,
        (&terminated, &truncated),
        &last_values,
        (gamma, lambda),
        &mut adv,
        &mut ret,
    );
    let gl = gamma * lambda;
    // env 0: rows 0, 2, 4
    let a0_2 = 2.0 + 0.9 * 0.7 - 0.3;
    let a0_1 = 0.5 - 1.0; // truncated: no gamma V(s_{t+1}), no trace
    let a0_0 = (1.0 + 0.9 * 1.0 - 0.2) + gl * a0_1;
    // env 1: rows 1, 3, 5
    let a1_2 = 1.0 + 0.9 * -0.3 - 0.6;
    let a1_1 = (-1.0 + 0.9 * 0.6 - 0.1) + gl * a1_2;
    let a1_0 = 2.0 - 0.4; // terminated
    let want = [a0_0, a1_0, a0_1, a1_1, a0_2, a1_2];
    for k in 0..6 {
        assert!(
            (adv[k] as f64 - want[k]).abs() < 1e-6,
            "row {k}: {} vs {}",
            adv[k],
            want[k]
        );
        assert!((ret[k] - adv[k] - values[k]).abs() < 1e-6);
    }
}

/// One observation (the step count), reward k + 1 at the k-th step overall, episodes of
/// scripted lengths ending by truncation or termination in turn.
#[derive(Clone)]
struct Scripted {
    total: usize,
    in_episode: usize,
    episode: usize,
}

impl Scripted {
    const EPISODES: [(usize, bool); 3] = [(3, false), (2, true), (10, false)];
}

impl Env for Scripted {
    fn obs_dim(&self) -> usize {
        1
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn action_limit(&self) -> f64 {
        1.0
    }
    fn reset(&mut self, _rng: &mut Rng, obs: &mut [f32]) {
        self.in_episode = 0;
        obs[0] = self.total as f32;
    }
    fn step(&mut self, _action: &[f32], obs: &mut [f32]) -> Transition {
        self.total += 1;
        self.in_episode += 1;
        obs[0] = self.total as f32;
        let (len, terminal) = Self::EPISODES[self.episode % 3];
        let end = self.in_episode == len;
        if end {
            self.episode += 1;
        }
        Transition {
            reward: self.total as f64,
            terminated: end && terminal,
            truncated: end && !terminal,
        }
    }
    fn save_state(&self) -> Option<Vec<f64>> {
        Some(vec![
            self.total as f64,
            self.in_episode as f64,
            self.episode as f64,
        ])
    }
    fn load_state(&mut self, s: &[f64]) -> bool {
        (self.total, self.in_episode, self.episode) = (s[0] as usize, s[1] as usize, s[2] as usize);
        true
    }
}

/// An agent whose value is the constant `c` and that keeps every rollout it is given.
struct Recorder {
    ac: ActorCritic,
    seen: Vec<RolloutBuffer>,
}

impl OnPolicyAgent for Recorder {
    fn name(&self) -> &'static str {
        "recorder"
    }
    fn stat_columns(&self) -> Vec<&'static str> {
        vec![]
    }
    fn actor_critic(&mut self) -> &mut ActorCritic {
        &mut self.ac
    }
    fn update(&mut self, r: &RolloutBuffer, _: &mut Rng, _: f64) -> Vec<f64> {
        self.seen.push(r.clone());
        vec![]
    }
    fn save_to(&self, store: &mut TensorStore) {
        self.ac.save_to(store, "recorder");
    }
    fn load_from(&mut self, store: &TensorStore) -> Result<(), StoreError> {
        self.ac.load_from(store, "recorder")
    }
}

fn options(dir: &std::path::Path, total_steps: usize) -> RunOptions {
    RunOptions {
        out: dir.to_path_buf(),
        seed: 3,
        total_steps,
        checkpoint_every: 1 << 40,
        jsonl: false,
        progress_json: false,
        progress_bar: false,
    }
}

#[test]
fn the_loop_bootstraps_truncations_and_not_terminations() {
    let (gamma, lambda, c) = (0.5, 0.8, 2.0f32);
    let net = NetSettings {
        hidden: vec![3],
        ortho_init: false,
        log_std_init: 0.0,
    };
    let mut ac = ActorCritic::new(1, 1, &net, 1, &mut rng::seeded(0));
    ac.vf.params_mut().fill(0.0);
    let bias = ac.vf.bias_range(ac.vf.n_layers() - 1);
    ac.vf.params_mut()[bias].fill(c);
    let mut agent = Recorder { ac, seen: vec![] };
    let settings = RolloutSettings {
        n_envs: 1,
        n_steps: 6,
        gamma,
        gae_lambda: lambda,
        normalize: false,
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let env = Scripted {
        total: 0,
        in_episode: 0,
        episode: 0,
    };
    let metrics = train(
        vec![env],
        &mut agent,
        &settings,
        &options(dir.path(), 6),
        false,
    )
    .expect("trains");
    let r = &agent.seen[0];
    // Steps 1..6 earn 1..6; episode 1 truncates after step 3, episode 2 terminates after
    // step 5. By hand, with V = 2 everywhere:
    let want_rewards = [1.0, 2.0, 3.0 + 0.5 * 2.0, 4.0, 5.0, 6.0];
    assert_eq!(r.rewards, want_rewards);
    assert_eq!(r.truncated, [false, false, true, false, false, false]);
    assert_eq!(r.terminated, [false, false, false, false, true, false]);
    let a5 = 6.0 + 0.5 * 2.0 - 2.0; // bootstrapped from last_values
    let a4 = 5.0 - 2.0; // termination: no value after it
    let a3 = (4.0 + 0.5 * 2.0 - 2.0) + 0.4 * a4;
    let a2 = 4.0 - 2.0; // truncation: gamma V(final) is in the reward, the trace stops
    let a1 = (2.0 + 0.5 * 2.0 - 2.0) + 0.4 * a2;
    let a0 = (1.0 + 0.5 * 2.0 - 2.0) + 0.4 * a1;
    let want = [a0, a1, a2, a3, a4, a5];
    for k in 0..6 {
        assert!((r.advantages[k] as f64 - want[k]).abs() < 1e-5, "row {k}");
        assert!((r.returns[k] - r.advantages[k] - c).abs() < 1e-5);
    }
    // The metrics log raw episode returns: 1 + 2 + 3 and 4 + 5.
    assert_eq!(metrics.column("episode_return"), Some(vec![6.0, 9.0]));
    assert_eq!(metrics.column("episode_length"), Some(vec![3.0, 2.0]));
}

#[test]
fn running_mean_std_matches_a_two_pass_computation() {
    let mut rng = rng::seeded(5);
    let dim = 3;
    let mut rms = RunningMeanStd::new(dim);
    let mut all = Vec::new();
    for size in [1, 7, 16, 2, 30] {
        let batch: Vec<f64> = (0..size * dim)
            .map(|k| {
                let x: f64 = StandardNormal.sample(&mut rng);
                3.0 * x + (k % dim) as f64 * 10.0 - 4.0
            })
            .collect();
        rms.update(&batch);
        all.extend(batch);
    }
    let n = (all.len() / dim) as f64;
    for j in 0..dim {
        let col: Vec<f64> = all.iter().skip(j).step_by(dim).copied().collect();
        let mean = col.iter().sum::<f64>() / n;
        let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        // The prior is a pseudo-sample of weight 1e-4 with mean 0 and variance 1.
        let c = 1e-4;
        let want_mean = n * mean / (n + c);
        let want_var = (c + n * var + mean * mean * c * n / (n + c)) / (n + c);
        assert!((rms.mean[j] - want_mean).abs() < 1e-12 * (1.0 + want_mean.abs()));
        assert!(
            (rms.var[j] - want_var).abs() < 1e-10 * want_var,
            "{} vs {want_var}",
            rms.var[j]
        );
        assert!((rms.var[j] - var).abs() < 1e-4 * var);
    }
    assert!((rms.count - (n + 1e-4)).abs() < 1e-9);
}

#[test]
fn rewards_are_scaled_by_the_running_return_std_and_clipped() {
    let mut norm = Normalizer::new(true, 0.5, 1, 2);
    let mut out = [0.0f32; 2];
    norm.scale_rewards(&[1.0, 3.0], &[false, true], &mut out);
    // returns = [1, 3], var of {1, 3} merged into the prior (mean 0, var 1, count 1e-4)
    let mut rms = RunningMeanStd::new(1);
    rms.update(&[1.0, 3.0]);
    let s = (rms.var[0] + NORMALIZE_EPS).sqrt();
    assert!((out[0] as f64 - 1.0 / s).abs() < 1e-6 && (out[1] as f64 - 3.0 / s).abs() < 1e-6);
    assert_eq!(
        norm.returns,
        [1.0, 0.0],
        "an ended episode restarts its return"
    );
    // Many small returns, then a reward far beyond their spread: clipped at 10.
    for _ in 0..1000 {
        norm.scale_rewards(&[0.01, 0.01], &[true, true], &mut out);
    }
    norm.scale_rewards(&[1e3, 0.0], &[false, false], &mut out);
    assert_eq!(out[0], NORMALIZE_CLIP as f32);
    assert_eq!(norm.returns, [1e3, 0.0]);
    let mut obs = [0.0f32; 2];
    norm.observe(&[1e9, -1e9], &mut obs);
    assert!(obs.iter().all(|o| o.abs() <= NORMALIZE_CLIP as f32));
}

#[test]
fn orthogonal_init_has_orthonormal_rows_or_columns() {
    let mut rng = rng::seeded(1);
    for (rows, cols) in [(3, 5), (5, 3), (4, 4)] {
        let q = orthogonal(rows, cols, &mut rng);
        let m = DMatrix::from_row_slice(rows, cols, &q);
        let gram = if rows <= cols {
            &m * m.transpose()
        } else {
            m.transpose() * &m
        };
        let eye = DMatrix::<f64>::identity(gram.nrows(), gram.ncols());
        assert!((gram - eye).abs().max() < 1e-12);
    }
}
