//! The success criterion T(s) of SPEC §3: a trajectory is balanced when each of its last
//! `lookback` agent-step observations is within `threshold` of the goal.
//! Eval layer: imports `control`, `env`, `report` and ground.

use serde::{Deserialize, Serialize};

use crate::env::GOAL;

/// Which norm measures the distance to the goal.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Norm {
    /// Sum of absolute values (the authors' figure script).
    L1,
    /// Euclidean (the default: the paper does not name the norm).
    #[default]
    L2,
    /// Largest absolute component.
    Linf,
}

impl Norm {
    pub fn of(self, d: &[f64; 4]) -> f64 {
        match self {
            Norm::L1 => d.iter().map(|x| x.abs()).sum(),
            Norm::L2 => d.iter().map(|x| x * x).sum::<f64>().sqrt(),
            Norm::Linf => d.iter().fold(0.0, |m, x| m.max(x.abs())),
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Norm::L1 => "L1",
            Norm::L2 => "L2",
            Norm::Linf => "Linf",
        }
    }
}

/// T(s), SPEC §3. Defaults: L2 norm, threshold 0.1, the last 10 steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Criterion {
    /// `l1`, `l2` or `linf`: the norm of `obs - goal`.
    pub norm: Norm,
    /// Each of the last `lookback` observations must be closer than this to the goal.
    pub threshold: f64,
    /// How many of the final agent-step observations must be within the threshold.
    pub lookback: usize,
}

impl Default for Criterion {
    fn default() -> Self {
        Self {
            norm: Norm::L2,
            threshold: 0.1,
            lookback: 10,
        }
    }
}

impl Criterion {
    /// The looser criterion of the authors' figure script (L1 < 0.2 over the last 10 steps).
    pub fn authors_figure() -> Self {
        Self {
            norm: Norm::L1,
            threshold: 0.2,
            lookback: 10,
        }
    }

    pub fn validate(&self) -> Result<(), String> {
        if !(self.threshold.is_finite() && self.threshold > 0.0) {
            return Err(format!(
                "criterion.threshold = {}, expected a finite value > 0",
                self.threshold
            ));
        }
        if self.lookback == 0 {
            return Err("criterion.lookback = 0, expected at least 1".into());
        }
        Ok(())
    }

    /// Distance of one observation from the goal.
    pub fn distance(&self, obs: &[f64; 4]) -> f64 {
        let d = [
            obs[0] - GOAL[0],
            obs[1] - GOAL[1],
            obs[2] - GOAL[2],
            obs[3] - GOAL[3],
        ];
        self.norm.of(&d)
    }

    /// T(s) on the agent-step observations of one episode (after each step). An episode
    /// shorter than the look-back is not balanced.
    pub fn is_balanced(&self, observations: &[[f64; 4]]) -> bool {
        observations.len() >= self.lookback
            && observations[observations.len() - self.lookback..]
                .iter()
                .all(|o| self.distance(o) < self.threshold)
    }

    /// "L2 < 0.1 over the last 10 steps": printed on every report.
    pub fn describe(&self) -> String {
        format!(
            "{} < {} over the last {} steps",
            self.norm.label(),
            self.threshold,
            self.lookback
        )
    }
}

/// The criterion as reports write it (the fields plus the human-readable line).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CriterionReport {
    pub norm: Norm,
    pub threshold: f64,
    pub lookback: usize,
    pub description: String,
}

impl From<&Criterion> for CriterionReport {
    fn from(c: &Criterion) -> Self {
        Self {
            norm: c.norm,
            threshold: c.threshold,
            lookback: c.lookback,
            description: c.describe(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_last_lookback_steps_count() {
        let c = Criterion::default();
        let far = [0.0, 0.0, 0.0, 0.0];
        let near = [GOAL[0] + 0.05, 0.0, 0.0, 0.0];
        let mut obs = vec![far; 40];
        obs.extend(vec![near; 10]);
        assert!(c.is_balanced(&obs));
        obs[40] = far;
        assert!(!c.is_balanced(&obs));
        assert!(!c.is_balanced(&obs[45..]), "shorter than the look-back");
    }

    #[test]
    fn norms_differ_as_expected() {
        let o = [GOAL[0] + 0.06, 0.06, 0.0, 0.0];
        let l2 = Criterion::default();
        let l1 = Criterion {
            norm: Norm::L1,
            ..Criterion::default()
        };
        assert!(l2.distance(&o) < 0.1 && l1.distance(&o) > 0.1);
        assert_eq!(l2.describe(), "L2 < 0.1 over the last 10 steps");
    }

    #[test]
    fn bad_values_are_rejected() {
        let c = Criterion {
            threshold: -1.0,
            ..Criterion::default()
        };
        assert!(c.validate().unwrap_err().contains("criterion.threshold"));
    }
}
