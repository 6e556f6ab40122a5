//! What a controller hands the environment for one agent step: a torque held for every
//! substep, or a linear feedback law evaluated at every substep. Imports nothing of the crate.

/// `u = -K (obs - goal)`, evaluated on the wrapped observation at every substep.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearFeedback {
    pub gain: [f64; 4],
    pub goal: [f64; 4],
}

impl LinearFeedback {
    /// The unclipped torque for an observation (the environment clips it to its torque limit).
    #[inline]
    pub fn torque(&self, obs: &[f64; 4]) -> f64 {
        -(0..4)
            .map(|i| self.gain[i] * (obs[i] - self.goal[i]))
            .sum::<f64>()
    }
}

/// What the environment does for the next agent step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Command {
    /// Hold this torque (clipped to the limit) for every substep of the agent step.
    Hold(f64),
    /// Recompute the torque from the current observation at every substep (100 Hz).
    Feedback(LinearFeedback),
}

impl Command {
    /// True when the balance controller is in charge (used for "which controller" plots).
    pub fn is_feedback(&self) -> bool {
        matches!(self, Command::Feedback(_))
    }
}
