//! Where a system's parts are, in metres: what an animation frame draws. A system supplies only
//! its kinematics (state -> [`Pose`]); the drawing (`report::animate`) is the same for all.
//! Imports nothing but the systems' configurations.

use super::chain::Family;
use super::system::System;
use super::{AcrobotConfig, PendulumConfig};

/// A planar chain of rigid links, optionally on a cart that runs along a horizontal rail.
///
/// Coordinates are metres in the plane of motion, x to the right, y up, with the origin at the
/// fixed pivot (or, for a cart, on the rail's centre line).
#[derive(Clone, Debug, PartialEq)]
pub struct Pose {
    /// The joints from the base to the tip: `joints[0]` is the first link's pivot (on the cart
    /// when there is one), `joints[i]` the end of link `i`. At least one point.
    pub joints: Vec<[f64; 2]>,
    /// The cart the chain's base sits on, if the system has one.
    pub cart: Option<Cart>,
    /// How far from the origin any part can ever be (metres): the drawing's scale is fixed by
    /// it, so that all frames of an animation are drawn to the same scale.
    pub reach: f64,
}

/// A cart on a horizontal rail through the origin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cart {
    /// The cart's centre (metres along the rail).
    pub x: f64,
    pub width: f64,
    pub height: f64,
    /// The ends of the rail (metres along it).
    pub rail: [f64; 2],
}

impl AcrobotConfig {
    /// The acrobot at state `s = [th1, th2, ...]`: th1 from the horizontal (hanging down is
    /// -pi/2), th2 relative to the first link, so the tip's height is the reward
    /// `l1 sin(th1) + l2 sin(th1 + th2)`.
    pub fn pose(&self, s: &[f64; 4]) -> Pose {
        let elbow = [self.l1 * s[0].cos(), self.l1 * s[0].sin()];
        let a = s[0] + s[1];
        let tip = [elbow[0] + self.l2 * a.cos(), elbow[1] + self.l2 * a.sin()];
        Pose {
            joints: vec![[0.0, 0.0], elbow, tip],
            cart: None,
            reach: self.l1 + self.l2,
        }
    }
}

impl PendulumConfig {
    /// Pendulum-v1 at angle `theta` (0 is upright, counter-clockwise positive, as Gymnasium
    /// draws it).
    pub fn pose(&self, theta: f64) -> Pose {
        Pose {
            joints: vec![[0.0, 0.0], [-self.l * theta.sin(), self.l * theta.cos()]],
            cart: None,
            reach: self.l,
        }
    }
}

impl System {
    /// The chain at (raw) state `s`: every link at its absolute angle φ (0 = up,
    /// counter-clockwise positive, so a link points along `(−sin φ, cos φ)`), from the fixed
    /// pivot or from the cart at `x = s[0]` on a rail of ±`x_max`.
    pub fn pose(&self, s: &[f64]) -> Pose {
        let chain = self.chain();
        let phi = chain.absolute_angles(s);
        let length = chain.length();
        let (base, cart, reach) = match self.family() {
            Family::Pivot => ([0.0, 0.0], None, length),
            Family::Cart => {
                let x_max = self.x_max().unwrap_or(1.0);
                // Drawn in proportion to the chain, not to scale: the model has no cart size.
                let width = (0.25 * length).clamp(0.05, 0.5 * x_max.max(0.1));
                let cart = Cart {
                    x: s[0],
                    width,
                    height: 0.5 * width,
                    rail: [-x_max, x_max],
                };
                // The rail plus a chain standing straight up at its end.
                ([s[0], 0.0], Some(cart), (x_max + 0.5 * width).hypot(length))
            }
        };
        let mut joints = Vec::with_capacity(chain.links + 1);
        joints.push(base);
        let mut p = base;
        for (l, phi) in chain.l[..chain.links].iter().zip(&phi) {
            p = [p[0] - l * phi.sin(), p[1] + l * phi.cos()];
            joints.push(p);
        }
        Pose {
            joints,
            cart,
            reach,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn acrobot_hangs_down_and_stands_up() {
        let c = AcrobotConfig::default();
        let down = c.pose(&[-PI / 2.0, 0.0, 0.0, 0.0]);
        let tip = down.joints[2];
        assert!(tip[0].abs() < 1e-12 && (tip[1] + c.l1 + c.l2).abs() < 1e-12);
        let up = c.pose(&[PI / 2.0, 0.0, 0.0, 0.0]);
        assert!((up.joints[2][1] - (c.l1 + c.l2)).abs() < 1e-12);
        // The tip's height is the reward's formula.
        let s = [0.3, -1.1, 0.0, 0.0];
        let p = c.pose(&s);
        let height = c.l1 * s[0].sin() + c.l2 * (s[0] + s[1]).sin();
        assert!((p.joints[2][1] - height).abs() < 1e-12);
    }

    #[test]
    fn chain_tip_height_is_the_rewards_and_the_cart_carries_the_base() {
        for name in crate::env::system::NAMES {
            let sys = crate::env::system::builtin(name).unwrap();
            let s: Vec<f64> = (0..sys.state_dim()).map(|i| 0.3 * i as f64 - 0.7).collect();
            let p = sys.pose(&s);
            assert_eq!(p.joints.len(), sys.chain().links + 1, "{name}");
            let base = p.joints[0];
            let tip = p.joints[p.joints.len() - 1];
            // The reward is (1 + h / L) / 2 with h the tip's height above the base.
            let h = 2.0 * sys.reward(&s) - 1.0;
            assert!(
                ((tip[1] - base[1]) / sys.chain().length() - h).abs() < 1e-12,
                "{name}"
            );
            for j in &p.joints {
                assert!(j[0].hypot(j[1]) <= p.reach + 1e-12, "{name}");
            }
            match p.cart {
                Some(c) => assert_eq!((c.x, base), (s[0], [s[0], 0.0]), "{name}"),
                None => assert_eq!(base, [0.0, 0.0], "{name}"),
            }
        }
        // Hanging down: the tip straight below the base.
        let sys = crate::env::system::builtin("double-cartpole").unwrap();
        let p = sys.pose(&sys.hanging());
        assert!(p.joints[2][0].abs() < 1e-12 && (p.joints[2][1] + 1.2).abs() < 1e-12);
    }

    #[test]
    fn pendulum_upright_at_zero() {
        let c = PendulumConfig::default();
        assert_eq!(c.pose(0.0).joints[1], [0.0, c.l]);
        assert!((c.pose(PI).joints[1][1] + c.l).abs() < 1e-12);
    }
}
