//! The RealAIGym / AI Olympics evaluation of the DFKI Underactuated Lab (docs/realaigym.md):
//! the DFKI double-pendulum plant in DFKI's coordinates, its simulation loop with every
//! perturbation of the robustness protocol, the performance metrics and scores, and the three
//! leaderboard protocols.
//!
//! - [`score`]: the leaderboard's CSV format, the performance metrics and scores v2 and v1.
//! - [`plant`]: the plant (design C.1, motor inertia, friction, per-joint limits).
//! - [`sim`]: the 2 ms loop (delay, noise, controller, motor response, torque noise, clip,
//!   pulses, RK4).
//! - [`control`]: controllers on the DFKI plant (LQR, SPEC-form policies through the change
//!   of coordinates, DFKI's SAC-LQR switch).
//! - [`protocol`]: performance v2, robustness v2 (and v1) and the ICRA 2025 global-policy test.
//! - [`leaderboard`]: the published entries, printed beside ours.

pub mod control;
pub mod leaderboard;
pub mod plant;
pub mod protocol;
pub mod score;
pub mod sim;

pub use plant::{DfkiParams, GOAL, Plant, System};
pub use score::{Metrics, ScoreReport, Trajectory};
pub use sim::{Controller, Perturbation, Run, TorqueReplay, simulate};
