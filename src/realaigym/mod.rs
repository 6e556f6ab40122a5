//! The RealAIGym / AI Olympics evaluation of the DFKI Underactuated Lab (docs/realaigym.md):
//! the DFKI double-pendulum plant in DFKI's coordinates, its simulation loop with every
//! perturbation of the robustness protocol, the performance metrics and scores, and the three
//! leaderboard protocols.
//!
//! - [`score`]: the leaderboard's CSV format, the performance metrics and scores v2 and v1.
//! - [`plant`]: the plant (design C.1, motor inertia, friction, per-joint limits).
//! - [`sim`]: the 2 ms loop (delay, noise, controller, motor response, torque noise, clip,
//!   pulses, RK4).

pub mod plant;
pub mod score;
pub mod sim;

pub use plant::{DfkiParams, GOAL, Plant, System};
pub use score::{Metrics, ScoreReport, Trajectory};
pub use sim::{Controller, Perturbation, Run, TorqueReplay, simulate};
