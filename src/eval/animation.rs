//! The trajectory as an animation: frames of a recorded episode ([`TrajectoryRecord`]) for
//! `report::animate`, and `trajectory.gif`.
//! Eval layer: imports `control`, `env`, `report` and ground.

use std::path::Path;

use anyhow::Result;

use super::TrajectoryRecord;
use crate::env::AcrobotConfig;
use crate::report::animate::{self, Frame, InCharge, Overlay, Role};

/// Seconds between animation frames (20 frames per second), rounded to whole substeps.
pub const FRAME_PERIOD: f64 = 0.05;

/// Size of the `trajectory.gif` every run directory gets (pixels).
pub const RUN_GIF_SIZE: u32 = 320;

/// What the frame says is in charge, from the policy's name.
pub fn in_charge(policy: &str, balance: bool) -> InCharge {
    if balance {
        return InCharge {
            name: "LQR (balance)".into(),
            role: Role::Balance,
        };
    }
    let name = match policy {
        "ssac" => "SAC swing-up".to_string(),
        "energy" => "energy swing-up".to_string(),
        "zero" => "zero torque".to_string(),
        "torques" => "torque sequence".to_string(),
        other => format!("{other} policy"),
    };
    InCharge {
        name,
        role: Role::SwingUp,
    }
}

/// Frames of the recorded episode every `frame_period` seconds (at least one substep), from the
/// initial state to the end, and their times.
pub fn trajectory_frames(
    rec: &TrajectoryRecord,
    env: &AcrobotConfig,
    frame_period: f64,
) -> (Vec<Frame>, Vec<f64>) {
    let n = rec.trace.states.len();
    let stride = ((frame_period / env.dt).round() as usize).max(1);
    let substeps = env.substeps.max(1);
    let mut frames = Vec::with_capacity(n / stride + 1);
    let mut times = Vec::with_capacity(n / stride + 1);
    for j in (0..=n).step_by(stride) {
        // Substep j ends at time j dt; frame 0 is the initial state, before the first torque.
        let (state, torque_index) = match j {
            0 => (rec.episode.init_state, 0),
            _ => (rec.trace.states[j - 1], j - 1),
        };
        let step = torque_index / substeps;
        let balance = rec.episode.balance_on.get(step).copied().unwrap_or(false);
        let time = j as f64 * env.dt;
        frames.push(Frame {
            pose: env.pose(&state),
            overlay: Overlay {
                time: Some(time),
                torque: rec.trace.torques.get(torque_index).copied(),
                controller: Some(in_charge(&rec.policy, balance)),
                force: false,
            },
        });
        times.push(time);
    }
    (frames, times)
}

/// Writes the recorded episode as a real-time GIF (`speed` = 1) of `size x size` pixels.
pub fn write_trajectory_gif(
    path: &Path,
    rec: &TrajectoryRecord,
    env: &AcrobotConfig,
    size: u32,
    speed: f64,
) -> Result<()> {
    let (frames, times) = trajectory_frames(rec, env, FRAME_PERIOD);
    animate::write_gif(path, &frames, &times, size, size, speed)
}
