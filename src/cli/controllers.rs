//! The built-in controllers the CLI can run.
//! CLI layer (the top): may import every other module.

use anyhow::Result;
use clap::ValueEnum;

use crate::config::Config;
use crate::control::{EnergySwingUp, Lqr};
use crate::control::{FeedbackOnly, Policy, ZeroTorque};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ControllerKind {
    /// The LQR balance controller alone, evaluated at every substep.
    Lqr,
    /// Zero torque (the unactuated acrobot).
    Zero,
    /// Spong's energy-pumping swing-up, handing over to the LQR near the top (`[energy]`).
    Energy,
}

impl ControllerKind {
    /// Builds the controller from the configuration (the LQR is designed from the model).
    pub fn build(self, config: &Config) -> Result<Box<dyn Policy>> {
        Ok(match self {
            ControllerKind::Lqr => {
                let lqr = Lqr::design(&config.env, &config.lqr)?;
                Box::new(FeedbackOnly(lqr.feedback()))
            }
            ControllerKind::Zero => Box::new(ZeroTorque),
            ControllerKind::Energy => {
                let lqr = Lqr::design(&config.env, &config.lqr)?;
                Box::new(EnergySwingUp::new(&lqr, &config.env, &config.energy))
            }
        })
    }
}
