//! The rollout buffer, GAE(λ), advantage normalisation and the minibatch permutation the
//! on-policy updates share. May import ground.

/// One rollout of `n_steps` steps of `n_envs` environments (SB's `RolloutBuffer`).
#[derive(Clone, Debug)]
pub struct RolloutBuffer {
    pub n_steps: usize,
    pub n_envs: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// The (normalised) observations the policy saw, `rows x obs_dim`.
    pub obs: Vec<f32>,
    /// The unclipped Gaussian samples, `rows x act_dim`.
    pub actions: Vec<f32>,
    /// The (scaled) rewards, with `gamma V(final obs)` added at a time-limit truncation.
    pub rewards: Vec<f32>,
    /// V(s) at collection time.
    pub values: Vec<f32>,
    /// log pi(a|s) at collection time.
    pub log_probs: Vec<f32>,
    /// The episode reached a true terminal state at this step.
    pub terminated: Vec<bool>,
    /// The episode hit its time limit at this step (bootstrapped through the reward).
    pub truncated: Vec<bool>,
    /// V(s) of the observation after the last step, per environment.
    pub last_values: Vec<f32>,
    /// GAE(λ) advantages and the λ-returns `advantages + values`, from [`RolloutBuffer::finish`].
    pub advantages: Vec<f32>,
    pub returns: Vec<f32>,
}

impl RolloutBuffer {
    pub fn new(n_steps: usize, n_envs: usize, obs_dim: usize, act_dim: usize) -> Self {
        let rows = n_steps * n_envs;
        Self {
            n_steps,
            n_envs,
            obs_dim,
            act_dim,
            obs: vec![0.0; rows * obs_dim],
            actions: vec![0.0; rows * act_dim],
            rewards: vec![0.0; rows],
            values: vec![0.0; rows],
            log_probs: vec![0.0; rows],
            terminated: vec![false; rows],
            truncated: vec![false; rows],
            last_values: vec![0.0; n_envs],
            advantages: vec![0.0; rows],
            returns: vec![0.0; rows],
        }
    }

    /// Rows in the rollout (`n_steps * n_envs`).
    pub fn len(&self) -> usize {
        self.n_steps * self.n_envs
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Computes advantages and returns (GAE, see [`gae`]).
    pub fn finish(&mut self, gamma: f64, lambda: f64) {
        gae(
            &self.rewards,
            &self.values,
            (&self.terminated, &self.truncated),
            &self.last_values,
            (gamma, lambda),
            &mut self.advantages,
            &mut self.returns,
        );
    }

    /// `1 - Var(returns - values) / Var(returns)` of this rollout (SB's explained_variance;
    /// NaN when the returns are constant).
    pub fn explained_variance(&self) -> f64 {
        let var = |f: &dyn Fn(usize) -> f64| {
            let n = self.len() as f64;
            let mean = (0..self.len()).map(f).sum::<f64>() / n;
            (0..self.len()).map(|k| (f(k) - mean).powi(2)).sum::<f64>() / n
        };
        let var_y = var(&|k| self.returns[k] as f64);
        let var_res = var(&|k| (self.returns[k] - self.values[k]) as f64);
        if var_y == 0.0 {
            f64::NAN
        } else {
            1.0 - var_res / var_y
        }
    }
}

/// Generalised advantage estimation (Schulman et al. 2016, "High-dimensional continuous
/// control using GAE"), as SB3's `compute_returns_and_advantage`:
///
/// ```text
/// delta_t = r_t + gamma V(s_{t+1}) (1 - done_t) - V(s_t)
/// A_t     = delta_t + gamma lambda (1 - done_t) A_{t+1},      R_t = A_t + V(s_t)
/// ```
///
/// with `V(s_T)` = `last_values` after the last step. `done` is termination or truncation:
/// a truncation's `gamma V(final obs)` is already in its reward. lambda = 1 gives A2C's
/// n-step returns (Mnih et al. 2016). Rows are `t * n_envs + i`, `n_envs = last_values.len()`.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    (terminated, truncated): (&[bool], &[bool]),
    last_values: &[f32],
    (gamma, lambda): (f64, f64),
    advantages: &mut [f32],
    returns: &mut [f32],
) {
    let n_envs = last_values.len();
    let rows = rewards.len();
    assert!(
        rows.is_multiple_of(n_envs),
        "rollout rows are not whole steps"
    );
    let n_steps = rows / n_envs;
    for i in 0..n_envs {
        let mut last_gae = 0.0f64;
        for t in (0..n_steps).rev() {
            let k = t * n_envs + i;
            let next_non_terminal = if terminated[k] || truncated[k] {
                0.0
            } else {
                1.0
            };
            let next_value = if t + 1 == n_steps {
                last_values[i]
            } else {
                values[k + n_envs]
            } as f64;
            let delta =
                rewards[k] as f64 + gamma * next_value * next_non_terminal - values[k] as f64;
            last_gae = delta + gamma * lambda * next_non_terminal * last_gae;
            advantages[k] = last_gae as f32;
            returns[k] = (last_gae + values[k] as f64) as f32;
        }
    }
}

/// `indices = [0, 1, 2, ...]`.
pub fn reset_permutation(indices: &mut [usize]) {
    for (i, x) in indices.iter_mut().enumerate() {
        *x = i;
    }
}

/// `(A - mean(A)) / (std(A) + 1e-8)` in place, population std (numpy's, as SB2).
pub fn normalize_advantages(adv: &mut [f32]) {
    let n = adv.len() as f64;
    let mean = adv.iter().map(|&a| a as f64).sum::<f64>() / n;
    let var = adv.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / n;
    let scale = 1.0 / (var.sqrt() + 1e-8);
    for a in adv.iter_mut() {
        *a = ((*a as f64 - mean) * scale) as f32;
    }
}
