//! The DFKI double-pendulum plant (docs/realaigym.md "Plant"), in DFKI's coordinates: q1 from
//! hanging straight down, q2 relative, the goal [π, 0, 0, 0], inertias about the joints, motor
//! inertia with a gear ratio, viscous and Coulomb friction, one torque limit per joint.
//!
//! `M(q) q̈ + C(q, q̇) q̇ = G(q) + D τ − F(q̇)` with
//!
//! ```text
//! M11 = I1 + I2 + m2 l1² + 2 m2 l1 r2 cos q2 + gr² Ir + Ir
//! M12 = M21 = I2 + m2 l1 r2 cos q2 − gr Ir,   M22 = I2 + gr² Ir
//! C   = [[−2 m2 l1 r2 sin q2 q̇2, −m2 l1 r2 sin q2 q̇2], [m2 l1 r2 sin q2 q̇1, 0]]
//! G   = [−g m1 r1 sin q1 − g m2 (l1 sin q1 + r2 sin(q1+q2)), −g m2 r2 sin(q1+q2)]
//! F   = [b1 q̇1 + cf1 atan(100 q̇1), b2 q̇2 + cf2 atan(100 q̇2)]
//! ```
//!
//! The terms are evaluated in the order of DFKI's `plant.py` (force = G + Dτ − Cq̇, then
//! M⁻¹ (force − F)), which keeps a replay of a published trajectory close to it for longer.

use clap::ValueEnum;
use serde::{Deserialize, Serialize};

/// Which joint carries the motor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum System {
    /// Elbow actuated.
    Acrobot,
    /// Shoulder actuated.
    Pendubot,
}

impl System {
    /// Index of the actuated joint (0 = shoulder, 1 = elbow).
    pub fn actuated(self) -> usize {
        match self {
            System::Acrobot => 1,
            System::Pendubot => 0,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            System::Acrobot => "acrobot",
            System::Pendubot => "pendubot",
        }
    }

    /// D = diag(1, 0) or diag(0, 1): the actuated joint only.
    pub fn actuation(self) -> [f64; 2] {
        let mut d = [0.0; 2];
        d[self.actuated()] = 1.0;
        d
    }
}

/// The goal in DFKI coordinates: both links straight up.
pub const GOAL: [f64; 4] = [std::f64::consts::PI, 0.0, 0.0, 0.0];

/// Physical parameters of the DFKI double pendulum.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DfkiParams {
    /// Link masses (kg).
    pub m: [f64; 2],
    /// Link lengths (m).
    pub l: [f64; 2],
    /// Distance of each centre of mass from its joint (m).
    pub r: [f64; 2],
    /// Inertias about each link's joint axis, not its centre of mass (kg m²).
    pub i: [f64; 2],
    /// Motor rotor inertia (kg m²), acting through the gear ratio on joint 2's motor.
    pub ir: f64,
    /// Viscous friction (N m s).
    pub b: [f64; 2],
    /// Coulomb friction (N m), smoothed as cf atan(100 q̇).
    pub cf: [f64; 2],
    /// Gravity (m/s²).
    pub g: f64,
    /// Gear ratio.
    pub gr: f64,
    /// Torque limit per joint (N m); 0 for a passive joint.
    pub torque_limit: [f64; 2],
}

impl DfkiParams {
    /// Design C.1, model 1.0, as identified (motor inertia, friction, 10 N m on both joints).
    pub fn identified_c1() -> Self {
        Self {
            m: [0.5234602302310271, 0.6255677234174437],
            l: [0.2, 0.3],
            r: [0.2, 0.25569305436052964],
            i: [0.031887199591513114, 0.05086984812807257],
            ir: 6.287203962819607e-05,
            b: [0.001, 0.001],
            cf: [0.16, 0.12],
            g: 9.81,
            gr: 6.0,
            torque_limit: [10.0, 10.0],
        }
    }

    /// The current simulation leaderboards' plant: design C.1 with Ir = b = cf = 0 and 6 N m
    /// on the actuated joint only (model 1.1 is the same plant).
    pub fn leaderboard(system: System) -> Self {
        let mut p = Self::identified_c1();
        p.ir = 0.0;
        p.b = [0.0; 2];
        p.cf = [0.0; 2];
        p.torque_limit = [0.0; 2];
        p.torque_limit[system.actuated()] = 6.0;
        p
    }

    /// The archived v1 boards' plants (same zeroing and limit): acrobot design C.0 model 3.0,
    /// pendubot design A.0 model 2.0.
    pub fn archived_v1(system: System) -> Self {
        let mut p = Self::leaderboard(system);
        match system {
            System::Acrobot => {
                p.m = [0.6416937799349799, 0.563935954099688];
                p.l = [0.2, 0.3];
                p.r = [0.2, 0.3212669909674605];
                p.i = [0.02671076499939512, 0.053878129629650884];
            }
            System::Pendubot => {
                p.m = [0.5593806151425046, 0.6043459469186889];
                p.l = [0.3, 0.2];
                p.r = [0.3, 0.18377686083653508];
                p.i = [0.053470810264216295, 0.02392374528789766];
            }
        }
        p
    }

    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("m1", self.m[0]),
            ("m2", self.m[1]),
            ("l1", self.l[0]),
            ("l2", self.l[1]),
            ("I1", self.i[0]),
            ("I2", self.i[1]),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v}, expected a finite value > 0"));
            }
        }
        for (name, v) in [
            ("r1", self.r[0]),
            ("r2", self.r[1]),
            ("Ir", self.ir),
            ("g", self.g),
            ("gr", self.gr),
            ("tl1", self.torque_limit[0]),
            ("tl2", self.torque_limit[1]),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} = {v}, expected a finite value >= 0"));
            }
        }
        for (name, v) in [
            ("b1", self.b[0]),
            ("b2", self.b[1]),
            ("cf1", self.cf[0]),
            ("cf2", self.cf[1]),
        ] {
            if !v.is_finite() {
                return Err(format!("{name} = {v}, expected a finite value"));
            }
        }
        Ok(())
    }
}

/// The plant: parameters and the actuation matrix D = diag(d).
#[derive(Clone, Debug, PartialEq)]
pub struct Plant {
    pub p: DfkiParams,
    /// Diagonal of D: [0, 1] for the robustness harness's acrobot (anything on the passive
    /// joint is discarded), [1, 1] for the performance and global-policy harnesses.
    pub d: [f64; 2],
}

impl Plant {
    pub fn new(p: DfkiParams, d: [f64; 2]) -> Self {
        Self { p, d }
    }

    /// M(q), depending on q2 only.
    pub fn mass_matrix(&self, q2: f64) -> [[f64; 2]; 2] {
        let p = &self.p;
        let c = p.m[1] * p.l[0] * p.r[1] * q2.cos();
        let m00 = p.i[0] + p.i[1] + p.m[1] * p.l[0] * p.l[0] + 2.0 * c + p.gr * p.gr * p.ir + p.ir;
        let m01 = p.i[1] + c - p.gr * p.ir;
        let m11 = p.i[1] + p.gr * p.gr * p.ir;
        [[m00, m01], [m01, m11]]
    }

    /// G(q): the gravity torques (the right-hand side's sign; −G compensates gravity).
    pub fn gravity(&self, q: [f64; 2]) -> [f64; 2] {
        let p = &self.p;
        let (s1, s12) = (q[0].sin(), (q[0] + q[1]).sin());
        [
            -p.m[0] * p.g * p.r[0] * s1 - p.m[1] * p.g * (p.l[0] * s1 + p.r[1] * s12),
            -p.m[1] * p.g * p.r[1] * s12,
        ]
    }

    /// dx/dt for the torque `tau` held.
    pub fn derivative(&self, x: &[f64; 4], tau: &[f64; 2]) -> [f64; 4] {
        let p = &self.p;
        let [_, q2, v1, v2] = *x;
        let m = self.mass_matrix(q2);
        let k = p.m[1] * p.l[0] * p.r[1] * q2.sin();
        // C q̇ with C = [[-2k v2, -k v2], [k v1, 0]].
        let cv = [-2.0 * k * v2 * v1 + -k * v2 * v2, k * v1 * v1];
        let g = self.gravity([x[0], q2]);
        let f = [
            p.b[0] * v1 + p.cf[0] * (100.0 * v1).atan(),
            p.b[1] * v2 + p.cf[1] * (100.0 * v2).atan(),
        ];
        let force = [
            g[0] + self.d[0] * tau[0] - cv[0] - f[0],
            g[1] + self.d[1] * tau[1] - cv[1] - f[1],
        ];
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        let a1 = (m[1][1] * force[0] - m[0][1] * force[1]) / det;
        let a2 = (-m[1][0] * force[0] + m[0][0] * force[1]) / det;
        [v1, v2, a1, a2]
    }

    /// One classic RK4 step of `dt` with `tau` held: x += dt (k1 + 2 (k2 + k3) + k4) / 6.
    pub fn rk4(&self, x: &mut [f64; 4], tau: &[f64; 2], dt: f64) {
        let add = |x: &[f64; 4], k: &[f64; 4], h: f64| {
            let mut y = *x;
            for i in 0..4 {
                y[i] += h * k[i];
            }
            y
        };
        let k1 = self.derivative(x, tau);
        let k2 = self.derivative(&add(x, &k1, 0.5 * dt), tau);
        let k3 = self.derivative(&add(x, &k2, 0.5 * dt), tau);
        let k4 = self.derivative(&add(x, &k3, dt), tau);
        for i in 0..4 {
            x[i] += dt * ((k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]) / 6.0);
        }
    }

    /// Total energy (kinetic + potential, zero potential at the shoulder's height).
    pub fn energy(&self, x: &[f64; 4]) -> f64 {
        let p = &self.p;
        let m = self.mass_matrix(x[1]);
        let (v1, v2) = (x[2], x[3]);
        let kinetic = 0.5 * (m[0][0] * v1 * v1 + 2.0 * m[0][1] * v1 * v2 + m[1][1] * v2 * v2);
        let (c1, c12) = (x[0].cos(), (x[0] + x[1]).cos());
        let potential = -p.g * (p.m[0] * p.r[0] * c1 + p.m[1] * (p.l[0] * c1 + p.r[1] * c12));
        kinetic + potential
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goal_and_bottom_are_equilibria() {
        let plant = Plant::new(DfkiParams::leaderboard(System::Acrobot), [1.0, 1.0]);
        for x in [[0.0; 4], GOAL] {
            let f = plant.derivative(&x, &[0.0, 0.0]);
            assert!(f.iter().all(|v| v.abs() < 1e-12), "{f:?}");
        }
    }

    #[test]
    fn energy_is_conserved_without_friction_or_torque() {
        let plant = Plant::new(DfkiParams::leaderboard(System::Acrobot), [1.0, 1.0]);
        let mut x = [1.0, -0.5, 2.0, -3.0];
        let e0 = plant.energy(&x);
        for _ in 0..5000 {
            plant.rk4(&mut x, &[0.0, 0.0], 0.002);
        }
        assert!((plant.energy(&x) - e0).abs() < 1e-6 * e0.abs().max(1.0));
    }
}
