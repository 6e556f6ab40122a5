//! Gymnasium's Pendulum-v1, ported exactly (SPEC §5), for validating the learning algorithms
//! on a task where they are known to work.
//! Env layer: imports only ground (`rng`, `io`, `check`) and the rest of `env`.

use std::f64::consts::PI;

use rand::Rng as _;

use super::{Env, Transition};
use crate::rng::Rng;

/// Pendulum-v1's constants.
#[derive(Clone, Debug, PartialEq)]
pub struct PendulumConfig {
    pub max_speed: f64,
    pub max_torque: f64,
    pub dt: f64,
    pub g: f64,
    pub m: f64,
    pub l: f64,
    /// Steps per episode (the TimeLimit wrapper).
    pub episode_steps: usize,
}

impl Default for PendulumConfig {
    fn default() -> Self {
        Self {
            max_speed: 8.0,
            max_torque: 2.0,
            dt: 0.05,
            g: 10.0,
            m: 1.0,
            l: 1.0,
            episode_steps: 200,
        }
    }
}

/// The pendulum: state (th, thdot), observation (cos th, sin th, thdot).
#[derive(Clone, Debug)]
pub struct Pendulum {
    config: PendulumConfig,
    th: f64,
    thdot: f64,
    steps: usize,
}

impl Pendulum {
    pub fn new(config: PendulumConfig) -> Self {
        Self {
            config,
            th: 0.0,
            thdot: 0.0,
            steps: 0,
        }
    }

    /// Sets the state directly (tests, evaluation from fixed states).
    pub fn reset_to(&mut self, th: f64, thdot: f64, obs: &mut [f32]) {
        self.th = th;
        self.thdot = thdot;
        self.steps = 0;
        self.write_obs(obs);
    }

    pub fn state(&self) -> (f64, f64) {
        (self.th, self.thdot)
    }

    fn write_obs(&self, obs: &mut [f32]) {
        obs[0] = self.th.cos() as f32;
        obs[1] = self.th.sin() as f32;
        obs[2] = self.thdot as f32;
    }
}

/// Gymnasium's `angle_normalize`: ((x + pi) % (2 pi)) - pi with a floored modulo.
fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Env for Pendulum {
    fn obs_dim(&self) -> usize {
        3
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn action_limit(&self) -> f64 {
        self.config.max_torque
    }
    fn reset(&mut self, rng: &mut Rng, obs: &mut [f32]) {
        // Gymnasium: high = [pi, 1]; state = uniform(-high, high).
        let th = rng.random_range(-PI..PI);
        let thdot = rng.random_range(-1.0..1.0);
        self.reset_to(th, thdot, obs);
    }
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Transition {
        let c = &self.config;
        let u = (action[0] as f64).clamp(-c.max_torque, c.max_torque);
        let cost = angle_normalize(self.th).powi(2) + 0.1 * self.thdot.powi(2) + 0.001 * u * u;
        // Semi-implicit Euler, as Gymnasium: the new speed moves the angle.
        let newthdot = self.thdot
            + (3.0 * c.g / (2.0 * c.l) * self.th.sin() + 3.0 / (c.m * c.l * c.l) * u) * c.dt;
        let newthdot = newthdot.clamp(-c.max_speed, c.max_speed);
        self.th += newthdot * c.dt;
        self.thdot = newthdot;
        self.steps += 1;
        self.write_obs(obs);
        Transition {
            reward: -cost,
            terminated: false,
            truncated: self.steps >= c.episode_steps,
        }
    }
    fn save_state(&self) -> Option<Vec<f64>> {
        Some(vec![self.th, self.thdot, self.steps as f64])
    }
    fn load_state(&mut self, state: &[f64]) -> bool {
        match state {
            &[th, thdot, steps] if steps >= 0.0 && steps.fract() == 0.0 => {
                (self.th, self.thdot, self.steps) = (th, thdot, steps as usize);
                true
            }
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_step_matches_gymnasium_by_hand() {
        let mut p = Pendulum::new(PendulumConfig::default());
        let mut obs = [0.0f32; 3];
        p.reset_to(0.5, -0.3, &mut obs);
        let t = p.step(&[1.5], &mut obs);
        // By hand from Gymnasium's step(): cost on the old state, then the update.
        let cost = 0.25 + 0.1 * 0.09 + 0.001 * 2.25;
        assert!((t.reward + cost).abs() < 1e-12);
        let thdot = -0.3 + (15.0 * 0.5f64.sin() + 3.0 * 1.5) * 0.05;
        let th = 0.5 + thdot * 0.05;
        assert!((p.state().0 - th).abs() < 1e-12 && (p.state().1 - thdot).abs() < 1e-12);
        assert!((obs[0] as f64 - th.cos()).abs() < 1e-6);
    }

    #[test]
    fn speed_and_torque_are_clipped_and_episodes_last_200_steps() {
        let mut p = Pendulum::new(PendulumConfig::default());
        let mut obs = [0.0f32; 3];
        p.reset_to(0.0, 7.9, &mut obs);
        let mut last = None;
        for k in 0..200 {
            let t = p.step(&[100.0], &mut obs);
            assert!(p.state().1.abs() <= 8.0);
            assert_eq!(t.truncated, k == 199);
            last = Some(t);
        }
        assert!(last.is_some_and(|t| !t.terminated));
    }

    #[test]
    fn angle_normalize_wraps_to_minus_pi_pi() {
        assert!((angle_normalize(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((angle_normalize(-PI / 2.0) + PI / 2.0).abs() < 1e-12);
    }
}
