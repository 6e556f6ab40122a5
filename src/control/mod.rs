//! Controllers: what drives the acrobot's elbow during one agent step.
//! Control layer: imports `env` and ground.
//!
//! A controller decides once per agent step (0.2 s) and hands the environment a [`Command`]:
//! either a torque to hold for all substeps (a learned swing-up policy, random exploration,
//! the energy-pumping swing-up) or a [`LinearFeedback`] law that the environment evaluates at
//! every substep (the LQR balance controller, docs/model.md#timing).

pub mod care;
pub mod chain_lqr;
pub mod energy;
pub mod lqr;
pub mod policy;
pub use chain_lqr::SystemLqr;
pub use energy::{EnergyConfig, EnergySwingUp};
pub use lqr::{Lqr, LqrConfig, LqrError};
pub use policy::{FeedbackOnly, Policy, TorqueSequence, ZeroTorque};
