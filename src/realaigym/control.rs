//! Controllers on the DFKI plant (docs/realaigym.md "Controllers"):
//!
//! - [`DfkiLqr`]: the LQR designed from the DFKI model at [π, 0, 0, 0] (analytic
//!   linearisation, the project's Riccati solver), u = −K x̃ on the actuated joint, x̃ the state
//!   error with wrapped angles, clipped to the torque limit;
//! - [`SpongAdapter`]: any of the project's [`Policy`]s (written for SPEC's Spong-form acrobot,
//!   th1 from the horizontal, I about the centre of mass) on the DFKI acrobot, through the exact
//!   change of coordinates th1 = q1 − π/2 and the model [`spong_model`] (the same equations);
//!   this is how the energy swing-up runs here;
//! - [`RoaSwitch`]: DFKI's SAC-LQR switch: any swing-up controller until x̃ᵀ S x̃ < 1.5 ρ, then
//!   the LQR for the rest of the run (never switching back).

use std::f64::consts::PI;

use anyhow::{Context, Result};
use nalgebra::{DMatrix, Matrix4, Vector4};

use super::plant::{DfkiParams, GOAL, Plant, System};
use super::sim::Controller;
use crate::control::Policy;
use crate::control::lqr::{check_controllable, solve_care};
use crate::env::acrobot::{AcrobotConfig, Integrator, wrap};
use crate::env::{Command, HoldFilter};

/// DFKI's LQR weights (the SAC-LQR controller of the v1 robustness board):
/// Q = diag(0.97, 0.93, 0.39, 0.26), R = 0.11.
pub const DFKI_Q: [f64; 4] = [0.97, 0.93, 0.39, 0.26];
pub const DFKI_R: f64 = 0.11;
/// ρ of DFKI's acrobot SAC-LQR switch (x̃ᵀ S x̃ < 1.5 ρ).
pub const DFKI_ACROBOT_RHO: f64 = 0.2349853516578003;

/// The state error from the goal with angles wrapped to [−π, π).
pub fn goal_error(x: &[f64; 4]) -> [f64; 4] {
    [
        wrap(x[0] - GOAL[0], -PI, PI),
        wrap(x[1] - GOAL[1], -PI, PI),
        x[2],
        x[3],
    ]
}

/// `dx/dt ≈ A (x − goal) + B u` at the upright, u the torque of the actuated joint:
/// A = [[0, I], [M⁻¹ ∂G/∂q, −M⁻¹ diag(b + 100 cf)]], B = [0; M⁻¹ D e_act] (the velocity terms
/// C q̇ are quadratic and vanish at rest).
pub fn linearize(plant: &Plant, system: System) -> (Matrix4<f64>, Vector4<f64>) {
    let p = &plant.p;
    let m = plant.mass_matrix(GOAL[1]);
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    let minv = [
        [m[1][1] / det, -m[0][1] / det],
        [-m[1][0] / det, m[0][0] / det],
    ];
    let (c1, c12) = (GOAL[0].cos(), (GOAL[0] + GOAL[1]).cos());
    let g2 = -p.g * p.m[1] * p.r[1] * c12;
    let dg = [
        [
            -p.g * p.m[0] * p.r[0] * c1 - p.g * p.m[1] * p.l[0] * c1 + g2,
            g2,
        ],
        [g2, g2],
    ];
    let damp = [p.b[0] + 100.0 * p.cf[0], p.b[1] + 100.0 * p.cf[1]];
    let mut a = Matrix4::zeros();
    a[(0, 2)] = 1.0;
    a[(1, 3)] = 1.0;
    for i in 0..2 {
        for j in 0..2 {
            a[(2 + i, j)] = minv[i][0] * dg[0][j] + minv[i][1] * dg[1][j];
            a[(2 + i, 2 + j)] = -minv[i][j] * damp[j];
        }
    }
    let act = system.actuated();
    let d = plant.d[act];
    let b = Vector4::new(0.0, 0.0, minv[0][act] * d, minv[1][act] * d);
    (a, b)
}

/// The LQR balance controller on the DFKI plant.
#[derive(Clone, Debug)]
pub struct DfkiLqr {
    pub system: System,
    /// u = −K x̃.
    pub k: [f64; 4],
    /// The Riccati solution (the cost-to-go x̃ᵀ S x̃).
    pub s: Matrix4<f64>,
    pub limit: f64,
}

impl DfkiLqr {
    /// Designs the LQR for `params` (the nominal model) with state weight diag(q) and torque
    /// weight r.
    pub fn design(params: &DfkiParams, system: System, q: [f64; 4], r: f64) -> Result<Self> {
        let plant = Plant::new(params.clone(), system.actuation());
        let (a, b) = linearize(&plant, system);
        let to_dyn = |rows: usize, cols: usize, f: &dyn Fn(usize, usize) -> f64| {
            DMatrix::from_fn(rows, cols, f)
        };
        let a_d = to_dyn(4, 4, &|i, j| a[(i, j)]);
        let b_d = to_dyn(4, 1, &|i, _| b[i]);
        let q_d = to_dyn(4, 4, &|i, j| if i == j { q[i] } else { 0.0 });
        let r_d = DMatrix::from_element(1, 1, r);
        check_controllable(&a_d, &b_d).context("LQR on the DFKI plant")?;
        let s_d = solve_care(&a_d, &b_d, &q_d, &r_d).context("LQR on the DFKI plant")?;
        let s = Matrix4::from_fn(|i, j| s_d[(i, j)]);
        let kv = s * b / r;
        Ok(Self {
            system,
            k: [kv[0], kv[1], kv[2], kv[3]],
            s,
            limit: params.torque_limit[system.actuated()],
        })
    }

    /// With DFKI's weights.
    pub fn dfki_weights(params: &DfkiParams, system: System) -> Result<Self> {
        Self::design(params, system, DFKI_Q, DFKI_R)
    }

    pub fn cost_to_go(&self, x: &[f64; 4]) -> f64 {
        let e = Vector4::from(goal_error(x));
        (e.transpose() * self.s * e)[(0, 0)]
    }

    pub fn torque(&self, x: &[f64; 4]) -> [f64; 2] {
        let e = goal_error(x);
        let u = -(0..4).map(|i| self.k[i] * e[i]).sum::<f64>();
        let mut tau = [0.0; 2];
        tau[self.system.actuated()] = u.clamp(-self.limit, self.limit);
        tau
    }
}

impl Controller for DfkiLqr {
    fn name(&self) -> String {
        "lqr".into()
    }
    fn reset(&mut self) {}
    fn control(&mut self, x: &[f64; 4], _t: f64) -> [f64; 2] {
        self.torque(x)
    }
}

/// SPEC's Spong-form acrobot model with the DFKI acrobot's parameters: th1 = q1 − π/2,
/// I_com = I_DFKI − m r², one 2 ms RK4 substep per agent step (so a [`Policy`] is asked every
/// control step), the actuated joint's limit. Motor inertia and friction are not in the Spong
/// form: errors unless they are zero.
pub fn spong_model(p: &DfkiParams) -> Result<AcrobotConfig> {
    if p.ir != 0.0 || p.b != [0.0; 2] || p.cf != [0.0; 2] {
        anyhow::bail!(
            "the Spong-form model has no motor inertia or friction (Ir = {}, b = {:?}, cf = {:?})",
            p.ir,
            p.b,
            p.cf
        );
    }
    let cfg = AcrobotConfig {
        m1: p.m[0],
        m2: p.m[1],
        l1: p.l[0],
        l2: p.l[1],
        lc1: p.r[0],
        lc2: p.r[1],
        i1: p.i[0] - p.m[0] * p.r[0] * p.r[0],
        i2: p.i[1] - p.m[1] * p.r[1] * p.r[1],
        g: p.g,
        max_torque: p.torque_limit[1],
        dt: 0.002,
        substeps: 1,
        episode_steps: 5000,
        integrator: Integrator::Rk4,
        reset_center: [-PI / 2.0, 0.0, 0.0, 0.0],
        reset_spread: [0.0; 4],
    };
    cfg.validate()
        .map_err(|e| anyhow::anyhow!("Spong-form model: {e}"))?;
    Ok(cfg)
}

/// DFKI state → SPEC's wrapped observation (th1 in [0, 2π), th2 in [−π, π)).
pub fn spong_observation(x: &[f64; 4]) -> [f64; 4] {
    [
        wrap(x[0] - PI / 2.0, 0.0, 2.0 * PI),
        wrap(x[1], -PI, PI),
        x[2],
        x[3],
    ]
}

/// A SPEC-form [`Policy`] driving the DFKI acrobot's elbow. The policy is asked every
/// `hold` control steps (1 for controllers built on [`spong_model`]); a held torque is kept
/// in between, a feedback law is evaluated at every step.
pub struct SpongAdapter {
    policy: Box<dyn Policy + Send>,
    name: String,
    hold: usize,
    limit: f64,
    step: usize,
    command: Command,
}

impl SpongAdapter {
    pub fn new(policy: Box<dyn Policy + Send>, hold: usize, limit: f64) -> Self {
        let name = policy.name();
        Self {
            policy,
            name,
            hold: hold.max(1),
            limit,
            step: 0,
            command: Command::Hold(0.0),
        }
    }
}

impl Controller for SpongAdapter {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn reset(&mut self) {
        self.policy.reset(1);
        self.step = 0;
    }
    fn control(&mut self, x: &[f64; 4], _t: f64) -> [f64; 2] {
        let obs = spong_observation(x);
        if self.step.is_multiple_of(self.hold) {
            let mut cmd = [Command::Hold(0.0)];
            self.policy.act(&[obs], &mut cmd);
            self.command = cmd[0];
        }
        self.step += 1;
        let u = match self.command {
            Command::Hold(u) => u,
            Command::Feedback(law) => law.torque(&obs),
        };
        [0.0, u.clamp(-self.limit, self.limit)]
    }
}

/// The balance side of a [`RoaSwitch`]: a Lyapunov level of the measured state (DFKI's
/// state convention) and the torques of the law that takes over.
pub trait BalanceLaw: Send {
    fn level(&self, x: &[f64; 4]) -> f64;
    fn torque(&self, x: &[f64; 4]) -> [f64; 2];
}

impl BalanceLaw for DfkiLqr {
    fn level(&self, x: &[f64; 4]) -> f64 {
        self.cost_to_go(x)
    }
    fn torque(&self, x: &[f64; 4]) -> [f64; 2] {
        DfkiLqr::torque(self, x)
    }
}

/// DFKI's SAC-LQR switch: `swing` until the balance law's level of the measured state is
/// below `factor` ρ, then that law for the rest of the run (never switching back). With
/// [`DfkiLqr`] it is DFKI's own (x̃ᵀ S x̃ < 1.5 ρ); a trained run's `--switch roa` puts our
/// LQR and our region-of-attraction estimate there.
pub struct RoaSwitch<L: BalanceLaw = DfkiLqr> {
    pub swing: Box<dyn Controller>,
    pub lqr: L,
    pub threshold: f64,
    latched: bool,
}

impl<L: BalanceLaw> RoaSwitch<L> {
    pub fn new(swing: Box<dyn Controller>, lqr: L, rho: f64, factor: f64) -> Self {
        Self {
            swing,
            lqr,
            threshold: factor * rho,
            latched: false,
        }
    }
}

impl<L: BalanceLaw> Controller for RoaSwitch<L> {
    fn name(&self) -> String {
        format!("{}+lqr-roa", self.swing.name())
    }
    fn reset(&mut self) {
        self.latched = false;
        self.swing.reset();
    }
    fn control(&mut self, x: &[f64; 4], t: f64) -> [f64; 2] {
        if !self.latched && self.lqr.level(x) < self.threshold {
            self.latched = true;
        }
        if self.latched {
            self.lqr.torque(x)
        } else {
            self.swing.control(x, t)
        }
    }
}

/// A controller whose torque passes through a first-order low-pass filter of time constant
/// `tau` before it leaves the controller (`ssac realaigym … --smooth TAU`): per 2 ms call and
/// joint, the held-input filter of the chain systems ([`HoldFilter`]: `y += k (u − y)`,
/// `k = 1 − exp(−dt/tau)`, `y = 0` at the reset) on every torque. Its gain is the first-order
/// motor's of perturbed training (`ssac_chain.perturb.motor`), so a policy trained with
/// `motor = tau` (draw fixed) sees in the leaderboard's loop the closed loop it was trained in
/// (docs/realaigym.md#smoothing).
pub struct Smoothed {
    inner: Box<dyn Controller>,
    filters: [HoldFilter; 2],
}

impl Smoothed {
    pub fn new(inner: Box<dyn Controller>, tau: f64, dt: f64) -> Self {
        Self {
            inner,
            filters: [HoldFilter::new(tau, dt); 2],
        }
    }
}

impl Controller for Smoothed {
    fn name(&self) -> String {
        format!("{}, smoothed", self.inner.name())
    }
    fn reset(&mut self) {
        self.inner.reset();
        self.filters.iter_mut().for_each(|f| f.set(0.0));
    }
    fn control(&mut self, x: &[f64; 4], t: f64) -> [f64; 2] {
        let u = self.inner.control(x, t);
        [self.filters[0].hold(u[0]), self.filters[1].hold(u[1])]
    }
}

/// An energy cap around a controller (`ssac realaigym … --energy-cap DELTA`,
/// docs/realaigym.md#energy-cap): while the total energy of the nominal model at the measured
/// state is above `E(goal) + delta`, the actuated joint brakes with the full torque against its
/// own rate, `τ = −limit · tanh(q̇ / 0.1 rad/s)`, which takes energy out at the rate `τ q̇ ≤ 0`
/// (the only way an underactuated robot can shed it); the inner controller has the torque
/// again once the energy is below `E(goal) + delta / 2`. The inner controller is called at
/// every step either way, so its own state (gate, hysteresis, held action) runs on. A swing-up
/// that arrives at the top far too fast, or a robot handed back spinning by the global test's
/// reset, is slowed down to a state from which the swing-up can try again. It uses the
/// controller's nominal model, as the LQR does.
pub struct EnergyCap {
    inner: Box<dyn Controller>,
    plant: Plant,
    on: f64,
    off: f64,
    joint: usize,
    limit: f64,
    braking: bool,
}

/// The rate (rad/s) below which the brake's torque fades linearly (`tanh(q̇ / BRAKE_RATE)`).
const BRAKE_RATE: f64 = 0.1;

impl EnergyCap {
    /// Whether `delta` is a usable margin (finite, > 0 J).
    pub fn check_margin(delta: f64) -> Result<()> {
        if !(delta.is_finite() && delta > 0.0) {
            anyhow::bail!("--energy-cap {delta}: expected an energy margin > 0 (J)");
        }
        Ok(())
    }

    pub fn new(inner: Box<dyn Controller>, system: System, delta: f64) -> Result<Self> {
        Self::check_margin(delta)?;
        let params = DfkiParams::leaderboard(system);
        let joint = system.actuated();
        let limit = params.torque_limit[joint];
        let plant = Plant::new(params, [1.0, 1.0]);
        let top = plant.energy(&GOAL);
        Ok(Self {
            inner,
            plant,
            on: top + delta,
            off: top + 0.5 * delta,
            joint,
            limit,
            braking: false,
        })
    }
}

impl Controller for EnergyCap {
    fn name(&self) -> String {
        format!("{}, energy cap", self.inner.name())
    }
    fn reset(&mut self) {
        self.inner.reset();
        self.braking = false;
    }
    fn control(&mut self, x: &[f64; 4], t: f64) -> [f64; 2] {
        let u = self.inner.control(x, t);
        let e = self.plant.energy(x);
        self.braking = if self.braking {
            e > self.off
        } else {
            e > self.on
        };
        if !self.braking {
            return u;
        }
        let mut b = [0.0; 2];
        b[self.joint] = -self.limit * (x[2 + self.joint] / BRAKE_RATE).tanh();
        b
    }
}

/// Where a controller's velocities come from (`ssac realaigym … --velocity`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum VelocitySource {
    /// The measured velocities, as the protocol delivers them (the default).
    #[default]
    Measured,
    /// Differentiated from the measured positions inside the controller, the measured
    /// velocities ignored (docs/realaigym.md#velocity).
    Positions,
}

/// A controller that ignores the measured velocities and differentiates the measured positions
/// instead (`ssac realaigym … --velocity positions`, docs/realaigym.md#velocity): per 2 ms
/// call and joint, the three-point backward difference `(3 q_k − 4 q_{k−1} + q_{k−2}) / (2 dt)`
/// (error O(dt²) at t_k, no lag of its own), the two-point `(q_k − q_{k−1}) / dt` while only
/// one earlier call is at hand, and the measured velocity on the first call and after any gap
/// (a call more than dt after the last one, as after the global test's resets, which do not
/// call the controller). Angle differences are wrapped, so wrapped measurements are fine too.
/// Real encoders give velocities this way; in the leaderboard's protocol the positions carry no
/// noise, so the velocity-noise category no longer reaches the controller.
pub struct PositionVelocity {
    inner: Box<dyn Controller>,
    dt: f64,
    /// The positions of the last two calls and their times, newest first.
    history: [Option<(f64, [f64; 2])>; 2],
}

impl PositionVelocity {
    pub fn new(inner: Box<dyn Controller>, dt: f64) -> Self {
        Self {
            inner,
            dt,
            history: [None; 2],
        }
    }

    /// Whether `later` follows `earlier` by one step.
    fn one_step(&self, earlier: f64, later: f64) -> bool {
        ((later - earlier) - self.dt).abs() <= 1e-6 * self.dt
    }

    fn velocity(&self, x: &[f64; 4], t: f64) -> [f64; 2] {
        let d = |a: f64, b: f64| wrap(a - b, -PI, PI);
        match self.history {
            [Some((t1, q1)), Some((t2, q2))] if self.one_step(t1, t) && self.one_step(t2, t1) => {
                let f = |j: usize| (3.0 * d(x[j], q1[j]) - d(q1[j], q2[j])) / (2.0 * self.dt);
                [f(0), f(1)]
            }
            [Some((t1, q1)), _] if self.one_step(t1, t) => {
                [d(x[0], q1[0]) / self.dt, d(x[1], q1[1]) / self.dt]
            }
            _ => [x[2], x[3]],
        }
    }
}

impl Controller for PositionVelocity {
    fn name(&self) -> String {
        format!("{}, velocities from positions", self.inner.name())
    }
    fn reset(&mut self) {
        self.inner.reset();
        self.history = [None; 2];
    }
    fn control(&mut self, x: &[f64; 4], t: f64) -> [f64; 2] {
        let v = self.velocity(x, t);
        self.history = [Some((t, [x[0], x[1]])), self.history[0]];
        self.inner.control(&[x[0], x[1], v[0], v[1]], t)
    }
}

/// Zero torque.
pub struct Zero;

impl Controller for Zero {
    fn name(&self) -> String {
        "zero".into()
    }
    fn reset(&mut self) {}
    fn control(&mut self, _x: &[f64; 4], _t: f64) -> [f64; 2] {
        [0.0; 2]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::acrobot::derivative;

    /// A controller with a fixed output.
    struct Constant([f64; 2]);

    impl Controller for Constant {
        fn name(&self) -> String {
            "constant".into()
        }
        fn reset(&mut self) {}
        fn control(&mut self, _x: &[f64; 4], _t: f64) -> [f64; 2] {
            self.0
        }
    }

    /// A constant command through `--smooth`: `y_n = u (1 − e^{−n dt/τ})`, from 0 again after
    /// a reset.
    #[test]
    fn smoothed_torque_is_a_first_order_lag() {
        let (tau, dt) = (0.05, 0.002);
        let mut c = Smoothed::new(Box::new(Constant([0.0, 3.0])), tau, dt);
        for round in 0..2 {
            c.reset();
            for n in 1..=100 {
                let y = c.control(&[0.0; 4], 0.0);
                let want = 3.0 * (1.0 - (-(n as f64) * dt / tau).exp());
                assert_eq!(y[0], 0.0);
                assert!(
                    (y[1] - want).abs() < 1e-12,
                    "round {round}, call {n}: {y:?}"
                );
            }
        }
    }

    /// `--energy-cap`: the inner torque below the cap; above it the actuated joint brakes
    /// with the full torque against its rate (power <= 0) and the passive one gets 0, until the
    /// energy is below the lower threshold; a reset ends a braking phase; a bad margin is an
    /// error.
    #[test]
    fn the_energy_cap_brakes_above_its_margin() {
        for system in [System::Acrobot, System::Pendubot] {
            let plant = Plant::new(DfkiParams::leaderboard(system), [1.0, 1.0]);
            let top = plant.energy(&GOAL);
            let mut c = EnergyCap::new(Box::new(Constant([0.5, 0.5])), system, 2.0).expect("cap");
            let j = system.actuated();
            // At the top at rest, and hanging: below the cap.
            assert_eq!(c.control(&GOAL, 0.0), [0.5, 0.5]);
            assert_eq!(c.control(&[0.0; 4], 0.0), [0.5, 0.5]);
            // Upright and spinning: far above it, in both directions.
            for w in [8.0, -8.0] {
                let x = [PI, 0.0, w, w];
                assert!(plant.energy(&x) > top + 2.0);
                let u = c.control(&x, 0.0);
                assert_eq!(u[1 - j], 0.0, "{system:?}");
                assert!((u[j].abs() - 6.0).abs() < 1e-9, "{system:?} {u:?}");
                assert!(
                    u[j] * x[2 + j] < 0.0,
                    "{system:?}: power {}",
                    u[j] * x[2 + j]
                );
            }
            // Between top + 1 and top + 2 J: still braking, and not after a reset.
            let mut w = 0.0;
            let mut x = [PI, 0.0, 0.0, 0.0];
            while plant.energy(&x) < top + 1.5 {
                w += 0.01;
                x = [PI, 0.0, w, 0.0];
            }
            if j == 1 {
                x[3] = 0.5; // the elbow moves, so the brake has a sign
            }
            assert!(plant.energy(&x) > top + 1.0 && plant.energy(&x) < top + 2.0);
            assert_ne!(c.control(&x, 0.0), [0.5, 0.5], "{system:?}");
            c.reset();
            assert_eq!(c.control(&x, 0.0), [0.5, 0.5], "{system:?}");
        }
        for bad in [0.0, -1.0, f64::NAN] {
            assert!(EnergyCap::new(Box::new(Zero), System::Acrobot, bad).is_err());
        }
    }

    /// `--velocity positions`: the measured velocity on the first call and after a gap, the
    /// two-point difference on the next, then the three-point one, accurate to O(dt²) also
    /// when the positions arrive wrapped; the measured velocities never reach the controller
    /// otherwise.
    #[test]
    fn velocities_from_positions() {
        use std::sync::{Arc, Mutex};
        struct Recorder(Arc<Mutex<Vec<[f64; 4]>>>);
        impl Controller for Recorder {
            fn name(&self) -> String {
                "recorder".into()
            }
            fn reset(&mut self) {}
            fn control(&mut self, x: &[f64; 4], _t: f64) -> [f64; 2] {
                self.0.lock().unwrap().push(*x);
                [0.0; 2]
            }
        }
        let seen = Arc::new(Mutex::new(Vec::new()));
        let dt = 0.002;
        let mut c = PositionVelocity::new(Box::new(Recorder(seen.clone())), dt);
        // q1 winds through ±π (delivered wrapped), q2 oscillates; the measured velocities are
        // junk (99) so any use of them shows.
        let q = |t: f64| [3.0 + 20.0 * t, (7.0 * t).sin()];
        let v = |t: f64| [20.0, 7.0 * (7.0 * t).cos()];
        let at = |k: usize| {
            let t = k as f64 * dt;
            let p = q(t);
            ([wrap(p[0], -PI, PI), p[1], 99.0, 99.0], t)
        };
        for round in 0..2 {
            c.reset();
            seen.lock().unwrap().clear();
            // Steps 0..50, a gap (the global test's reset), steps 150..200.
            let steps: Vec<usize> = (0..50).chain(150..200).collect();
            for &k in &steps {
                let (x, t) = at(k);
                c.control(&x, t);
            }
            let seen = seen.lock().unwrap();
            for (i, &k) in steps.iter().enumerate() {
                let (x, t) = at(k);
                let got = seen[i];
                assert_eq!([got[0], got[1]], [x[0], x[1]], "positions pass through");
                let fresh = i % 50;
                if fresh == 0 {
                    assert_eq!([got[2], got[3]], [99.0, 99.0], "round {round}, step {k}");
                    continue;
                }
                let tol = if fresh == 1 { 49.0 * dt } else { 1e-3 };
                for j in 0..2 {
                    assert!(
                        (got[2 + j] - v(t)[j]).abs() < tol,
                        "round {round}, step {k}, joint {j}: {} vs {}",
                        got[2 + j],
                        v(t)[j]
                    );
                }
            }
        }
    }

    #[test]
    fn spong_model_is_the_dfki_plant() {
        let p = DfkiParams::leaderboard(System::Acrobot);
        let plant = Plant::new(p.clone(), [0.0, 1.0]);
        let c = spong_model(&p).unwrap().coeffs();
        for (x, u) in [
            ([0.3, -1.2, 2.0, -0.5], 1.5),
            ([3.0, 0.1, -4.0, 7.0], -6.0),
            ([-2.0, 2.5, 0.0, 1.0], 0.0),
        ] {
            let f = plant.derivative(&x, &[0.0, u]);
            let s = [x[0] - PI / 2.0, x[1], x[2], x[3]];
            let g = derivative::<f64>(&c, &s, u);
            for i in 0..4 {
                assert!(
                    (f[i] - g[i]).abs() < 1e-10 * (1.0 + f[i].abs()),
                    "{f:?} {g:?}"
                );
            }
        }
    }

    #[test]
    fn lqr_matches_a_finite_difference_linearisation_and_balances() {
        for system in [System::Acrobot, System::Pendubot] {
            let p = DfkiParams::leaderboard(system);
            let plant = Plant::new(p.clone(), system.actuation());
            let (a, b) = linearize(&plant, system);
            let h = 1e-6;
            for j in 0..4 {
                let (mut xp, mut xm) = (GOAL, GOAL);
                xp[j] += h;
                xm[j] -= h;
                let (fp, fm) = (
                    plant.derivative(&xp, &[0.0; 2]),
                    plant.derivative(&xm, &[0.0; 2]),
                );
                for i in 0..4 {
                    let fd = (fp[i] - fm[i]) / (2.0 * h);
                    assert!((fd - a[(i, j)]).abs() < 1e-5 * (1.0 + fd.abs()));
                }
            }
            let mut lqr = DfkiLqr::dfki_weights(&p, system).unwrap();
            assert!(b.norm() > 0.0);
            let mut x = [PI + 0.05, -0.05, 0.0, 0.0];
            for k in 0..2500 {
                let u = lqr.control(&x, k as f64 * 0.002);
                plant.rk4(&mut x, &u, 0.002);
            }
            assert!(lqr.cost_to_go(&x) < 1e-6, "{system:?}: {x:?}");
        }
    }
}
