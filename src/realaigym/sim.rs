//! The simulation loop of DFKI's `Simulator.controller_step` (docs/realaigym.md "Loop"), one
//! 2 ms step at a time, with every perturbation the robustness protocol applies:
//!
//! 1. measurement: the true state `delay_steps` steps back (x0 while there is no such
//!    history), plus Gaussian noise per component;
//! 2. controller: u = controller(x_m, t) with t = k dt (integer step count k);
//! 3. motor: τ = τ_prev + k_resp (u − τ_prev), τ_prev the torque applied in the previous step
//!    (0 at the start);
//! 4. torque noise: τ += N(0, σ_u²) per joint;
//! 5. clip: τ_j to ±tl_j (the passive joint gets 0);
//! 6. perturbation: τ_j += p_j[k], after the clip;
//! 7. RK4 over dt with τ held;
//! 8. log (t_k+1, x_k+1) and τ_k.

use rand_distr::{Distribution, Normal};

use super::plant::Plant;
use crate::rng::Rng;

/// A controller on the DFKI plant, called every 2 ms with the measured state (DFKI
/// coordinates) and the time; returns the torque of both joints.
pub trait Controller: Send {
    fn name(&self) -> String;
    /// DFKI's `reset()` then `init()`: clears every per-run state (latches, histories).
    fn reset(&mut self);
    fn control(&mut self, x: &[f64; 4], t: f64) -> [f64; 2];
}

/// What the simulator changes about the nominal loop. The default is the nominal loop.
#[derive(Clone, Debug, PartialEq)]
pub struct Perturbation {
    /// Standard deviation of the measurement noise per state component.
    pub meas_noise: [f64; 4],
    /// Steps the measurement lags the true state.
    pub delay_steps: usize,
    /// Motor responsiveness k_resp (1 = ideal).
    pub k_resp: f64,
    /// Standard deviation of the torque noise per joint (N m), before the clip.
    pub torque_noise: [f64; 2],
    /// Torque added after the clip at step k, per joint (empty: none).
    pub pulses: Vec<[f64; 2]>,
}

impl Default for Perturbation {
    fn default() -> Self {
        Self {
            meas_noise: [0.0; 4],
            delay_steps: 0,
            k_resp: 1.0,
            torque_noise: [0.0; 2],
            pulses: Vec::new(),
        }
    }
}

impl Perturbation {
    fn is_stochastic(&self) -> bool {
        self.meas_noise.iter().any(|&s| s > 0.0) || self.torque_noise.iter().any(|&s| s > 0.0)
    }
}

/// One simulated run: `x` has `steps + 1` states (x0 first), `tau` the `steps` applied torques
/// and `u` the controller's outputs.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Run {
    pub dt: f64,
    pub x: Vec<[f64; 4]>,
    pub tau: Vec<[f64; 2]>,
    pub u: Vec<[f64; 2]>,
}

impl Run {
    /// The leaderboard CSV's rows: the first `steps` states with their applied torques
    /// (x_steps is dropped, as DFKI's performance harness does).
    pub fn to_trajectory(&self) -> super::score::Trajectory {
        let n = self.tau.len();
        super::score::Trajectory {
            t: (0..n).map(|k| k as f64 * self.dt).collect(),
            x: self.x[..n].to_vec(),
            tau: self.tau.clone(),
        }
    }
}

/// Runs `steps` steps of `dt` from `x0`. `rng` draws the noise (untouched when there is none).
pub fn simulate(
    plant: &Plant,
    controller: &mut dyn Controller,
    perturbation: &Perturbation,
    x0: [f64; 4],
    dt: f64,
    steps: usize,
    rng: &mut Rng,
) -> Run {
    controller.reset();
    let mut run = Run {
        dt,
        x: Vec::with_capacity(steps + 1),
        tau: Vec::with_capacity(steps),
        u: Vec::with_capacity(steps),
    };
    run.x.push(x0);
    let normal = Normal::new(0.0, 1.0).expect("unit normal");
    let noisy = perturbation.is_stochastic();
    let limit = plant.p.torque_limit;
    let mut x = x0;
    let mut tau_prev = [0.0; 2];
    for k in 0..steps {
        let t = k as f64 * dt;
        // 1. Measurement.
        let mut xm = if k >= perturbation.delay_steps {
            run.x[k - perturbation.delay_steps]
        } else {
            x0
        };
        if noisy {
            for i in 0..4 {
                if perturbation.meas_noise[i] > 0.0 {
                    xm[i] += perturbation.meas_noise[i] * normal.sample(rng);
                }
            }
        }
        // 2. Controller.
        let u = controller.control(&xm, t);
        // 3.-6. Motor response, torque noise, clip, perturbation.
        let mut tau = [0.0; 2];
        for j in 0..2 {
            let mut v = tau_prev[j] + perturbation.k_resp * (u[j] - tau_prev[j]);
            if noisy && perturbation.torque_noise[j] > 0.0 {
                v += perturbation.torque_noise[j] * normal.sample(rng);
            }
            v = v.clamp(-limit[j], limit[j]);
            if let Some(p) = perturbation.pulses.get(k) {
                v += p[j];
            }
            tau[j] = v;
        }
        // 7. Integration.
        plant.rk4(&mut x, &tau, dt);
        // 8. Log.
        run.x.push(x);
        run.tau.push(tau);
        run.u.push(u);
        tau_prev = tau;
    }
    run
}

/// Replays a torque sequence open loop (the controller ignores the state).
pub struct TorqueReplay {
    pub torques: Vec<[f64; 2]>,
    step: usize,
}

impl TorqueReplay {
    pub fn new(torques: Vec<[f64; 2]>) -> Self {
        Self { torques, step: 0 }
    }
}

impl Controller for TorqueReplay {
    fn name(&self) -> String {
        "torques".into()
    }
    fn reset(&mut self) {
        self.step = 0;
    }
    fn control(&mut self, _x: &[f64; 4], _t: f64) -> [f64; 2] {
        let u = self.torques.get(self.step).copied().unwrap_or([0.0; 2]);
        self.step += 1;
        u
    }
}
