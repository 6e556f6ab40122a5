//! A system: one chain of `env::chain` plus its task (input limit, timing, rail, reset, reward,
//! success criterion, LQR weights), the built-in parameter sets, and user-defined systems read
//! from TOML. `docs/systems.md` describes the conventions and how to add a system. Imports only
//! `env` and the ground layer (`rng`).

use std::f64::consts::PI;
use std::path::Path;

use rand::Rng as _;
use serde::{Deserialize, Serialize};

use super::acrobot::{Integrator, wrap};
use super::chain::{Chain, ChainParams, Family, MAX_STATE};
use crate::rng::Rng;

/// The reset distribution of an episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Reset {
    /// Hanging plus an independent `U(−spread, spread)` on every state coordinate (the
    /// swing-up task of DFKI, PILCO and the Control Suite; spread 0.05 by default).
    Narrow { spread: f64 },
    /// Every angle coordinate uniform on the circle (hanging + `U(−π, π)`), cart at 0, at rest
    /// (the paper's style of reset); with `velocity = v > 0` every angular rate `U(−v, v)`
    /// rad/s too, drawn after the angles (like a robot handed back spinning, as after the
    /// global-policy test's resets).
    Wide {
        #[serde(default, skip_serializing_if = "is_zero")]
        velocity: f64,
        /// The fraction of resets whose rates are drawn `U(−fast_velocity, fast_velocity)`
        /// instead (a heavier tail of spins, like the 20–60 rad/s hand-backs of the global
        /// test's reset PID, docs/systems.md#fast-resets); 0 (the default): none, and no
        /// extra draw.
        #[serde(default, skip_serializing_if = "is_zero")]
        fast_fraction: f64,
        /// The rates' half-width (rad/s) of the `fast_fraction` resets.
        #[serde(default, skip_serializing_if = "is_zero")]
        fast_velocity: f64,
    },
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl Reset {
    /// The wide reset with rates `U(−velocity, velocity)` and no fast tail.
    pub fn wide(velocity: f64) -> Reset {
        Reset::Wide {
            velocity,
            fast_fraction: 0.0,
            fast_velocity: 0.0,
        }
    }
}

impl Default for Reset {
    fn default() -> Self {
        Reset::Narrow { spread: 0.05 }
    }
}

/// T(s): each of the last `lookback` agent-step observations is within `threshold` of the goal
/// (Euclidean norm over every coordinate), and the episode did not leave the rail.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Success {
    pub threshold: f64,
    pub lookback: usize,
}

impl Default for Success {
    fn default() -> Self {
        Success {
            threshold: 0.1,
            lookback: 40,
        }
    }
}

/// The state weight of the LQR: a diagonal or a full symmetric matrix.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Weight {
    Diagonal(Vec<f64>),
    Full(Vec<Vec<f64>>),
}

/// The balance controller's design weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LqrWeights {
    /// State weight Q over `obs − goal`; default 10 per angle, 1 for x, 1 per velocity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q: Option<Weight>,
    /// Input weight R (> 0); default 1.
    #[serde(default = "one")]
    pub r: f64,
}

fn one() -> f64 {
    1.0
}

impl Default for LqrWeights {
    fn default() -> Self {
        LqrWeights { q: None, r: 1.0 }
    }
}

/// Everything that defines a system, as written in a TOML file (see `configs/acrobot-3link.toml`)
/// and next to every output. Angles in rad, SI units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemSpec {
    /// Name used in outputs (`--env NAME`).
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// `pivot` (a chain on a fixed base, one joint motor) or `cart` (a chain on a cart).
    pub family: Family,
    /// Pivot chains: the joint with the motor, 1-based (1 = the base joint).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuated_joint: Option<usize>,
    /// Link masses (kg), base first.
    pub m: Vec<f64>,
    /// Link lengths (m).
    pub l: Vec<f64>,
    /// Distance from each link's proximal joint to its centre of mass (m).
    pub lc: Vec<f64>,
    /// Moment of inertia of each link about its centre of mass (kg m²).
    pub inertia: Vec<f64>,
    /// Viscous joint damping (N m s/rad; may be negative); zeros when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_damping: Option<Vec<f64>>,
    /// Gravity (m/s²).
    pub g: f64,
    /// Cart chains: cart mass (kg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub m_cart: Option<f64>,
    /// Cart chains: viscous cart friction (N s/m); 0 when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cart_friction: Option<f64>,
    /// Cart chains: the rail's half-length (m); the episode terminates when `|x| > x_max`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x_max: Option<f64>,
    /// Input limit (N m or N); every applied input is clipped to ±u_max.
    pub u_max: f64,
    /// `euler` or `rk4`.
    pub integrator: Integrator,
    /// Integration substep (s).
    pub dt: f64,
    /// Substeps per agent step.
    pub substeps: usize,
    /// Agent steps per episode.
    pub episode_steps: usize,
    /// Time constant (s) of a first-order low-pass between a held agent input and the plant
    /// (docs/systems.md#hold-lowpass): per substep `y += k (u − y)`, `k = 1 − exp(−dt/τ)`, `y = 0`
    /// at a reset. A feedback law (the LQR) passes unfiltered and sets `y`, so the swing-up
    /// resumes from the torque the LQR left. Part of the controller, not of the robot: the
    /// swing-up's torque stays smooth. Absent or 0: the input is held as it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_lowpass: Option<f64>,
    /// The range of a held agent input (docs/systems.md#hold-limit): the swing-up's action `a`
    /// in [−1, 1] is the input `hold_limit · a`, while a feedback law (the LQR) keeps `u_max`.
    /// Part of the controller, not of the robot: a swing-up that may not use the whole motor.
    /// Absent: `u_max`, bit for bit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_limit: Option<f64>,
    #[serde(default)]
    pub reset: Reset,
    #[serde(default)]
    pub criterion: Success,
    #[serde(default)]
    pub lqr: LqrWeights,
}

/// The low-pass between a held agent input and the plant ([`SystemSpec::hold_lowpass`]), one
/// per environment. Off (`k = None`), every input passes as it is, bit for bit. On or off,
/// [`HoldFilter::value`] is the input applied last.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HoldFilter {
    k: Option<f64>,
    y: f64,
}

/// The gain per step `dt` of a first-order lag with time constant `tau` (s), the exact
/// discretisation `1 − exp(−dt/τ)`; `None` for `tau <= 0` (no lag). The held-input low-pass,
/// the perturbed loops' motor and `ssac realaigym --smooth` all use it.
pub fn first_order_gain(tau: f64, dt: f64) -> Option<f64> {
    (tau > 0.0).then(|| 1.0 - (-dt / tau).exp())
}

impl HoldFilter {
    /// Time constant `tau` (s; 0 = off) at substep `dt`.
    pub fn new(tau: f64, dt: f64) -> HoldFilter {
        HoldFilter {
            k: first_order_gain(tau, dt),
            y: 0.0,
        }
    }

    /// The filter's gain per substep, if on.
    pub fn gain(&self) -> Option<f64> {
        self.k
    }

    /// The input it applies now.
    pub fn value(&self) -> f64 {
        self.y
    }

    /// Sets the applied input (a reset: 0; a restored checkpoint).
    pub fn set(&mut self, y: f64) {
        self.y = y;
    }

    /// One substep of a held input `u`: the input applied.
    #[inline]
    pub fn hold(&mut self, u: f64) -> f64 {
        match self.k {
            Some(k) => {
                self.y += k * (u - self.y);
                self.y
            }
            None => {
                self.y = u;
                u
            }
        }
    }

    /// One substep of a feedback input `u`: applied as it is, and remembered.
    #[inline]
    pub fn feedback(&mut self, u: f64) -> f64 {
        self.y = u;
        u
    }
}

impl SystemSpec {
    /// The fields that are left out of a description (and of its TOML) when unset; `--set
    /// env.FIELD` accepts them as well as the ones a system writes.
    pub const OPTIONAL: [&'static str; 7] = [
        "actuated_joint",
        "joint_damping",
        "m_cart",
        "cart_friction",
        "x_max",
        "hold_lowpass",
        "hold_limit",
    ];
}

/// A validated system: its spec and the folded chain constants.
#[derive(Clone, Debug, PartialEq)]
pub struct System {
    spec: SystemSpec,
    params: ChainParams,
    chain: Chain,
    q: Vec<Vec<f64>>,
}

// The bounds that keep a typo from looping without end are the acrobot's.
use super::acrobot::{MAX_DT, MAX_EPISODE_STEPS, MAX_EPISODE_SUBSTEPS, MAX_SUBSTEPS, MIN_DT};

impl System {
    /// Validates a spec; the error names the field, its value and what was expected.
    pub fn new(spec: SystemSpec) -> Result<System, String> {
        let n = spec.m.len();
        let field = |f: &str| format!("system {}: {f}", spec.name);
        let params = ChainParams {
            family: spec.family,
            m: spec.m.clone(),
            l: spec.l.clone(),
            lc: spec.lc.clone(),
            inertia: spec.inertia.clone(),
            joint_damping: spec.joint_damping.clone().unwrap_or_else(|| vec![0.0; n]),
            g: spec.g,
            actuated_joint: spec.actuated_joint.unwrap_or(0),
            m_cart: spec.m_cart.unwrap_or(0.0),
            cart_friction: spec.cart_friction.unwrap_or(0.0),
        };
        match spec.family {
            Family::Pivot => {
                if spec.actuated_joint.is_none() {
                    return Err(field(
                        "actuated_joint is missing (pivot chains need the joint with the motor, 1 = base)",
                    ));
                }
                for (name, v) in [
                    ("m_cart", spec.m_cart),
                    ("cart_friction", spec.cart_friction),
                    ("x_max", spec.x_max),
                ] {
                    if v.is_some() {
                        return Err(field(&format!(
                            "{name} is set, but a pivot chain has no cart"
                        )));
                    }
                }
            }
            Family::Cart => {
                if spec.actuated_joint.is_some() {
                    return Err(field(
                        "actuated_joint is set, but a cart chain is driven by the force on the cart",
                    ));
                }
                if spec.m_cart.is_none() {
                    return Err(field("m_cart is missing (cart chains need the cart mass)"));
                }
                match spec.x_max {
                    Some(x) if x.is_finite() && x > 0.0 => {}
                    Some(x) => {
                        return Err(field(&format!("x_max = {x}, expected a finite value > 0")));
                    }
                    None => {
                        return Err(field(
                            "x_max is missing (cart chains need the rail's half-length)",
                        ));
                    }
                }
            }
        }
        params.validate().map_err(|e| field(&e))?;
        if !(spec.u_max.is_finite() && spec.u_max > 0.0) {
            return Err(field(&format!(
                "u_max = {}, expected a finite value > 0",
                spec.u_max
            )));
        }
        if !(MIN_DT..=MAX_DT).contains(&spec.dt) {
            return Err(field(&format!(
                "dt = {:e}, expected {MIN_DT:e} to {MAX_DT} s per substep",
                spec.dt
            )));
        }
        if !(1..=MAX_SUBSTEPS).contains(&spec.substeps) {
            return Err(field(&format!(
                "substeps = {}, expected 1 to {MAX_SUBSTEPS}",
                spec.substeps
            )));
        }
        if !(1..=MAX_EPISODE_STEPS).contains(&spec.episode_steps) {
            return Err(field(&format!(
                "episode_steps = {}, expected 1 to {MAX_EPISODE_STEPS}",
                spec.episode_steps
            )));
        }
        if spec.substeps * spec.episode_steps > MAX_EPISODE_SUBSTEPS {
            return Err(field(&format!(
                "substeps x episode_steps = {} x {}, expected at most {MAX_EPISODE_SUBSTEPS} \
                 substeps per episode",
                spec.substeps, spec.episode_steps
            )));
        }
        if let Some(tau) = spec.hold_lowpass
            && !(tau.is_finite() && tau >= 0.0)
        {
            return Err(field(&format!(
                "hold_lowpass = {tau}, expected a time constant >= 0 (s)"
            )));
        }
        if let Some(limit) = spec.hold_limit
            && !(limit > 0.0 && limit <= spec.u_max)
        {
            return Err(field(&format!(
                "hold_limit = {limit}, expected an input range > 0 and at most u_max = {}",
                spec.u_max
            )));
        }
        if let Reset::Narrow { spread } = spec.reset
            && !(spread.is_finite() && (0.0..=PI).contains(&spread))
        {
            return Err(field(&format!(
                "reset.spread = {spread}, expected a value in [0, pi]"
            )));
        }
        if let Reset::Wide {
            velocity,
            fast_fraction,
            fast_velocity,
        } = spec.reset
        {
            if !(velocity.is_finite() && velocity >= 0.0) {
                return Err(field(&format!(
                    "reset.velocity = {velocity}, expected a finite half-width >= 0 (rad/s)"
                )));
            }
            if !(0.0..=1.0).contains(&fast_fraction) {
                return Err(field(&format!(
                    "reset.fast_fraction = {fast_fraction}, expected a fraction in [0, 1]"
                )));
            }
            if !(fast_velocity.is_finite() && fast_velocity >= 0.0) {
                return Err(field(&format!(
                    "reset.fast_velocity = {fast_velocity}, expected a finite half-width >= 0 (rad/s)"
                )));
            }
            if fast_fraction > 0.0 && fast_velocity == 0.0 {
                return Err(field(&format!(
                    "reset.fast_fraction = {fast_fraction} needs reset.fast_velocity > 0 (rad/s)"
                )));
            }
        }
        let c = &spec.criterion;
        if !(c.threshold.is_finite() && c.threshold > 0.0) {
            return Err(field(&format!(
                "criterion.threshold = {}, expected a finite value > 0",
                c.threshold
            )));
        }
        if !(1..=spec.episode_steps).contains(&c.lookback) {
            return Err(field(&format!(
                "criterion.lookback = {}, expected 1 to episode_steps = {}",
                c.lookback, spec.episode_steps
            )));
        }
        if !(spec.lqr.r.is_finite() && spec.lqr.r > 0.0) {
            return Err(field(&format!(
                "lqr.r = {}, expected a finite value > 0",
                spec.lqr.r
            )));
        }
        let chain = Chain::new(&params);
        let dim = chain.state_dim();
        let q = match &spec.lqr.q {
            None => (0..dim)
                .map(|i| {
                    (0..dim)
                        .map(|j| match (i == j, chain.is_angle(i)) {
                            (false, _) => 0.0,
                            (true, true) => 10.0,
                            (true, false) => 1.0,
                        })
                        .collect()
                })
                .collect(),
            Some(Weight::Diagonal(d)) => {
                if d.len() != dim {
                    return Err(field(&format!(
                        "lqr.q has {} diagonal entries, expected {dim} (one per state component)",
                        d.len()
                    )));
                }
                (0..dim)
                    .map(|i| (0..dim).map(|j| if i == j { d[i] } else { 0.0 }).collect())
                    .collect()
            }
            Some(Weight::Full(rows)) => {
                if rows.len() != dim || rows.iter().any(|r| r.len() != dim) {
                    return Err(field(&format!(
                        "lqr.q must be {dim} rows of {dim} numbers (or a list of {dim} diagonal entries)"
                    )));
                }
                rows.clone()
            }
        };
        for (i, row) in q.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                if !v.is_finite() {
                    return Err(field(&format!(
                        "lqr.q[{i}][{j}] = {v}, expected a finite number"
                    )));
                }
            }
        }
        Ok(System {
            spec,
            params,
            chain,
            q,
        })
    }

    /// Reads a system from a TOML file (see `configs/acrobot-3link.toml`).
    pub fn from_toml_file(path: &Path) -> Result<System, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        let de = toml::Deserializer::parse(&text)
            .map_err(|e| format!("{}: not valid TOML: {e}", path.display()))?;
        let spec: SystemSpec = serde_path_to_error::deserialize(de)
            .map_err(|e| format!("{}: {}: {}", path.display(), e.path(), e.inner()))?;
        System::new(spec).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// The system with `env.FIELD=VALUE` overrides applied to its description (`FIELD` one of
    /// the names of a system TOML file: `dt`, `substeps`, `u_max`, `m`, ...; `VALUE` in TOML).
    /// `eval.*` keys are skipped (they set the evaluation protocol, not the system); any other
    /// key is refused, naming the fields that exist. The result is validated again.
    pub fn with_overrides(&self, sets: &[String]) -> Result<System, String> {
        if sets.is_empty() {
            return Ok(self.clone());
        }
        let name = self.name();
        let mut spec = toml::Value::try_from(&self.spec)
            .map_err(|e| format!("the description of {name}: {e}"))?;
        let Some(table) = spec.as_table_mut() else {
            return Err(format!("the description of {name} is not a table"));
        };
        // The fields a description may leave out can be set too.
        let mut known: Vec<String> = table.keys().cloned().collect();
        known.extend(SystemSpec::OPTIONAL.iter().map(|f| f.to_string()));
        known.sort();
        known.dedup();
        let fields = known.join(", ");
        for kv in sets {
            let Some((key, value)) = kv.split_once('=') else {
                return Err(format!("--set {kv}: expected KEY=VALUE"));
            };
            let key = key.trim();
            if key.starts_with("eval.") {
                continue;
            }
            let Some(field) = key
                .strip_prefix("env.")
                .filter(|f| known.iter().any(|k| k == f))
            else {
                return Err(format!(
                    "--set {key}: with --env {name} only eval.* and env.FIELD keys apply, FIELD \
                     one of the system's: {fields}"
                ));
            };
            let parsed: toml::Table = toml::from_str(&format!("v = {}", value.trim()))
                .or_else(|_| toml::from_str(&format!("v = {:?}", value.trim())))
                .map_err(|e| format!("--set {key}={value}: not a TOML value: {e}"))?;
            table.insert(field.to_string(), parsed["v"].clone());
        }
        let spec: SystemSpec = spec
            .try_into()
            .map_err(|e| format!("--set on --env {name}: {e}"))?;
        System::new(spec).map_err(|e| format!("--set on --env {name}: {e}"))
    }

    /// The same system with another reset distribution, validated again.
    pub fn with_reset(&self, reset: Reset) -> Result<System, String> {
        let mut spec = self.spec.clone();
        spec.reset = reset;
        System::new(spec)
    }

    /// The held input's low-pass (`hold_lowpass`), fresh at a reset.
    pub fn hold_filter(&self) -> HoldFilter {
        HoldFilter::new(self.spec.hold_lowpass.unwrap_or(0.0), self.spec.dt)
    }

    /// Where an observation array carries the input applied last (docs/systems.md#observe-input):
    /// entry `state_dim`, as a fraction of `u_max`, on a system whose held input passes a
    /// low-pass (`hold_lowpass`), which makes that input part of the closed loop's state. `None`
    /// without the low-pass, or when the state fills the array (the triple cart-pole).
    pub fn input_slot(&self) -> Option<usize> {
        let dim = self.state_dim();
        let filtered = self.spec.hold_lowpass.is_some_and(|tau| tau > 0.0);
        (filtered && dim < MAX_STATE).then_some(dim)
    }

    /// Writes the applied input `u` into an observation's input slot, where it has one.
    #[inline]
    pub fn observe_input(&self, u: f64, obs: &mut [f64; MAX_STATE]) {
        if let Some(i) = self.input_slot() {
            obs[i] = u / self.u_max();
        }
    }

    pub fn spec(&self) -> &SystemSpec {
        &self.spec
    }

    pub fn name(&self) -> &str {
        &self.spec.name
    }

    pub fn params(&self) -> &ChainParams {
        &self.params
    }

    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    pub fn family(&self) -> Family {
        self.chain.family
    }

    /// State (and observation) size: 4 for the two-link pivots and the cart-pole, 6 for the
    /// double and 8 for the triple cart-pole.
    pub fn state_dim(&self) -> usize {
        self.chain.state_dim()
    }

    pub fn u_max(&self) -> f64 {
        self.spec.u_max
    }

    /// The range of a held agent input: the swing-up's action `a` in [−1, 1] is the input
    /// `hold_limit() · a` (`hold_limit`, else `u_max`).
    pub fn hold_limit(&self) -> f64 {
        self.spec.hold_limit.unwrap_or(self.spec.u_max)
    }

    pub fn integrator(&self) -> Integrator {
        self.spec.integrator
    }

    pub fn dt(&self) -> f64 {
        self.spec.dt
    }

    pub fn substeps(&self) -> usize {
        self.spec.substeps
    }

    pub fn episode_steps(&self) -> usize {
        self.spec.episode_steps
    }

    /// Length of one agent step (s).
    pub fn agent_dt(&self) -> f64 {
        self.spec.dt * self.spec.substeps as f64
    }

    /// The discount that keeps the paper's 0.95 per 0.2 s: `0.95^(agent_dt / 0.2)`.
    pub fn gamma(&self) -> f64 {
        0.95f64.powf(self.agent_dt() / 0.2)
    }

    /// The rail's half-length for cart chains.
    pub fn x_max(&self) -> Option<f64> {
        self.spec.x_max
    }

    pub fn criterion(&self) -> &Success {
        &self.spec.criterion
    }

    /// LQR state weight (rows).
    pub fn q(&self) -> &[Vec<f64>] {
        &self.q
    }

    pub fn r(&self) -> f64 {
        self.spec.lqr.r
    }

    /// Whether state component `i` is an angle.
    pub fn is_angle(&self, i: usize) -> bool {
        self.chain.is_angle(i)
    }

    /// The goal: every link up, cart at the centre, at rest (all zeros).
    pub fn goal(&self) -> Vec<f64> {
        vec![0.0; self.state_dim()]
    }

    /// Every link hanging down, at rest: `[π, 0, …]` (pivot) or `[0, π, …, π, 0, …]` (cart).
    pub fn hanging(&self) -> Vec<f64> {
        let mut s = vec![0.0; self.state_dim()];
        match self.family() {
            Family::Pivot => s[0] = PI,
            Family::Cart => s[1..=self.chain.links].fill(PI),
        }
        s
    }

    /// The observation: every angle wrapped to [−π, π), x and the rates as they are.
    pub fn observe(&self, s: &[f64], obs: &mut [f64]) {
        for i in 0..self.state_dim() {
            obs[i] = if self.is_angle(i) {
                wrap(s[i], -PI, PI)
            } else {
                s[i]
            };
        }
    }

    /// `(1 + h/L) / 2 ∈ [0, 1]` on the raw state: the tip height h rescaled by the chain length.
    pub fn reward(&self, s: &[f64]) -> f64 {
        0.5 * (1.0 + self.chain.tip_height(s) / self.chain.length())
    }

    /// The cart has left the rail (`|x| > x_max`); never for pivot chains.
    pub fn off_rail(&self, s: &[f64]) -> bool {
        match self.spec.x_max {
            // A NaN position counts as off the rail.
            Some(x_max) if self.family() == Family::Cart => s[0].is_nan() || s[0].abs() > x_max,
            _ => false,
        }
    }

    /// T(s) from the post-step observations of an episode (rows of [`System::state_dim`]).
    /// An episode that left the rail ends with an observation at `|x| > x_max >` the threshold
    /// (its last observation is far from the goal), so it fails here too.
    pub fn is_balanced<O: AsRef<[f64]>>(&self, observations: &[O]) -> bool {
        let c = &self.spec.criterion;
        if observations.len() < c.lookback {
            return false;
        }
        observations[observations.len() - c.lookback..]
            .iter()
            .all(|o| {
                let o = o.as_ref();
                let sq: f64 = o.iter().map(|x| x * x).sum();
                sq.sqrt() < c.threshold && !self.off_rail(o)
            })
    }

    /// A fresh initial state from the reset distribution. Draws, in state order, one uniform per
    /// coordinate that the distribution perturbs.
    pub fn sample_reset(&self, rng: &mut Rng) -> [f64; MAX_STATE] {
        let mut s = [0.0; MAX_STATE];
        let hanging = self.hanging();
        s[..hanging.len()].copy_from_slice(&hanging);
        let nc = self.chain.coords();
        match self.spec.reset {
            Reset::Narrow { spread } => {
                if spread > 0.0 {
                    for x in s.iter_mut().take(2 * nc) {
                        *x += rng.random_range(-spread..spread);
                    }
                }
            }
            Reset::Wide {
                velocity,
                fast_fraction,
                fast_velocity,
            } => {
                for i in 0..nc {
                    if self.is_angle(i) {
                        s[i] += rng.random_range(-PI..PI);
                    }
                }
                // One more uniform only when the fast tail is on, so the streams without it
                // are unchanged.
                let velocity = if fast_fraction > 0.0 && rng.random_range(0.0..1.0) < fast_fraction
                {
                    fast_velocity
                } else {
                    velocity
                };
                if velocity > 0.0 {
                    for i in 0..nc {
                        if self.is_angle(i) {
                            s[nc + i] = rng.random_range(-velocity..velocity);
                        }
                    }
                }
            }
        }
        s
    }

    /// The 2-D slice of initial states of the balance map: which state components vary and
    /// over which ranges (the rest at the goal). Pivot chains: `q1, q2`; the cart-pole: `x` in
    /// ±x_max/2 and `φ1`; longer cart chains: `φ1, φ2`; angles over [−π, π).
    pub fn map_slice(&self) -> MapSlice {
        let angle = (-PI, PI);
        match (self.family(), self.chain.links) {
            (Family::Pivot, _) => MapSlice {
                coords: [0, 1],
                names: ["q1".into(), "q2".into()],
                ranges: [angle, angle],
            },
            (Family::Cart, 1) => {
                let half = 0.5 * self.spec.x_max.unwrap_or(1.0);
                MapSlice {
                    coords: [0, 1],
                    names: ["x".into(), "phi1".into()],
                    ranges: [(-half, half), angle],
                }
            }
            (Family::Cart, _) => MapSlice {
                coords: [1, 2],
                names: ["phi1".into(), "phi2".into()],
                ranges: [angle, angle],
            },
        }
    }

    /// Names of the state components, in order (`q1 …, q1dot …` or `x, phi1 …, xdot, phi1dot …`).
    pub fn state_names(&self) -> Vec<String> {
        let n = self.chain.links;
        let coords: Vec<String> = match self.family() {
            Family::Pivot => (1..=n).map(|i| format!("q{i}")).collect(),
            Family::Cart => std::iter::once("x".to_string())
                .chain((1..=n).map(|i| format!("phi{i}")))
                .collect(),
        };
        let rates: Vec<String> = coords.iter().map(|c| format!("{c}dot")).collect();
        coords.into_iter().chain(rates).collect()
    }
}

/// A 2-D slice of the initial-state space (the balance map's axes).
#[derive(Clone, Debug, PartialEq)]
pub struct MapSlice {
    /// State components on the two axes.
    pub coords: [usize; 2],
    pub names: [String; 2],
    /// `[lo, hi)` of each axis.
    pub ranges: [(f64, f64); 2],
}

// ---------------------------------------------------------------------------------------------
// The registry
// ---------------------------------------------------------------------------------------------

/// The built-in systems' command-line names.
pub const NAMES: [&str; 6] = [
    "acrobot-realaigym",
    "pendubot-realaigym",
    "cartpole",
    "double-cartpole",
    "triple-cartpole",
    "acrobot-paper-chain",
];

/// A built-in system by its command-line name (or its reference-data name, e.g.
/// `acrobot_dfki`); `None` for an unknown name. `acrobot-paper-chain` is the paper's acrobot
/// written in the pivot family (Euler, 0.01 s x 20, ±25 N m, 50 steps, SPEC's Q and R,
/// q1 = th1 − π/2), for cross-checks against the hand-written `--env acrobot`.
pub fn builtin(name: &str) -> Option<System> {
    let spec = match name {
        "acrobot-realaigym" | "acrobot_dfki" => dfki("acrobot-realaigym", 2),
        "pendubot-realaigym" | "pendubot_dfki" => dfki("pendubot-realaigym", 1),
        "cartpole" => cartpole(),
        "double-cartpole" | "double_cartpole" => cart_chain("double-cartpole", 2),
        "triple-cartpole" | "triple_cartpole" => cart_chain("triple-cartpole", 3),
        "acrobot-paper-chain" | "acrobot_paper" => paper_chain(),
        _ => return None,
    };
    // The built-in specs are constants that pass validation (tested).
    System::new(spec).ok()
}

/// A system by name, or from a TOML file when `name` ends in `.toml` or names a file.
pub fn resolve(name: &str) -> Result<System, String> {
    if let Some(s) = builtin(name) {
        return Ok(s);
    }
    let path = Path::new(name);
    if name.ends_with(".toml") || path.is_file() {
        return System::from_toml_file(path);
    }
    Err(format!(
        "unknown system `{name}`: expected acrobot, pendulum, one of {} or a FILE.toml",
        NAMES.join(", ")
    ))
}

/// DFKI RealAIGym double pendulum, design C.1, model 1.0 (their `I` is about the joint:
/// `I_com = I − m r²`), motor inertia and friction 0, 6 N m, RK4 at 2 ms, 10 s.
fn dfki(name: &str, actuated_joint: usize) -> SystemSpec {
    let what = if actuated_joint == 2 {
        "acrobot (elbow motor)"
    } else {
        "pendubot (shoulder motor)"
    };
    SystemSpec {
        name: name.into(),
        description: format!(
            "DFKI RealAIGym double pendulum (design C.1, model 1.0) as an {what}, 6 N m"
        ),
        family: Family::Pivot,
        actuated_joint: Some(actuated_joint),
        m: vec![0.5234602302310271, 0.6255677234174437],
        l: vec![0.2, 0.3],
        lc: vec![0.2, 0.25569305436052964],
        inertia: vec![0.010948790382272026, 0.009970894693799519],
        joint_damping: None,
        g: 9.81,
        m_cart: None,
        cart_friction: None,
        x_max: None,
        u_max: 6.0,
        integrator: Integrator::Rk4,
        dt: 0.002,
        substeps: 25,
        episode_steps: 200,
        hold_lowpass: None,
        hold_limit: None,
        reset: Reset::default(),
        criterion: Success::default(),
        lqr: LqrWeights::default(),
    }
}

/// Barto, Sutton and Anderson's cart-pole as in Gymnasium CartPole-v1 (uniform 1 m pole),
/// continuous force ±10 N, rail ±2.4 m.
fn cartpole() -> SystemSpec {
    SystemSpec {
        name: "cartpole".into(),
        description: "cart-pole of Barto, Sutton and Anderson (Gymnasium CartPole-v1), \
                      continuous force ±10 N, swing-up from hanging"
            .into(),
        family: Family::Cart,
        actuated_joint: None,
        m: vec![0.1],
        l: vec![1.0],
        lc: vec![0.5],
        inertia: vec![0.1 / 12.0],
        joint_damping: None,
        g: 9.8,
        m_cart: Some(1.0),
        cart_friction: Some(0.0),
        x_max: Some(2.4),
        u_max: 10.0,
        integrator: Integrator::Rk4,
        dt: 0.01,
        substeps: 5,
        episode_steps: 200,
        hold_lowpass: None,
        hold_limit: None,
        reset: Reset::default(),
        criterion: Success::default(),
        lqr: LqrWeights::default(),
    }
}

/// PILCO's cart double pendulum (`links = 2`) and the same with a third identical link.
fn cart_chain(name: &str, links: usize) -> SystemSpec {
    SystemSpec {
        name: name.into(),
        description: if links == 2 {
            "PILCO's cart double pendulum (dynamics_cdp.m), ±20 N, rail ±2.4 m".into()
        } else {
            "PILCO's cart double pendulum with a third identical link, ±20 N, rail ±2.4 m".into()
        },
        family: Family::Cart,
        actuated_joint: None,
        m: vec![0.5; links],
        l: vec![0.6; links],
        lc: vec![0.3; links],
        inertia: vec![0.015; links],
        joint_damping: None,
        g: 9.82,
        m_cart: Some(0.5),
        cart_friction: Some(0.1),
        x_max: Some(2.4),
        u_max: 20.0,
        integrator: Integrator::Rk4,
        dt: 0.01,
        substeps: 5,
        episode_steps: 200,
        hold_lowpass: None,
        hold_limit: None,
        reset: Reset::default(),
        criterion: Success::default(),
        lqr: LqrWeights::default(),
    }
}

/// The paper's acrobot in the pivot family.
fn paper_chain() -> SystemSpec {
    SystemSpec {
        name: "acrobot-paper-chain".into(),
        description: "the paper's acrobot (Spong's parameters) written in the pivot family, \
                      q1 = th1 - pi/2, for cross-checks against --env acrobot"
            .into(),
        family: Family::Pivot,
        actuated_joint: Some(2),
        m: vec![1.0, 1.0],
        l: vec![1.0, 1.0],
        lc: vec![0.5, 0.5],
        inertia: vec![0.2, 1.0],
        joint_damping: None,
        g: 9.8,
        m_cart: None,
        cart_friction: None,
        x_max: None,
        u_max: 25.0,
        integrator: Integrator::Euler,
        dt: 0.01,
        substeps: 20,
        episode_steps: 50,
        hold_lowpass: None,
        hold_limit: None,
        reset: Reset::wide(0.0),
        criterion: Success {
            threshold: 0.1,
            lookback: 10,
        },
        lqr: LqrWeights {
            q: Some(Weight::Full(vec![
                vec![1000.0, -500.0, 0.0, 0.0],
                vec![-500.0, 1000.0, 0.0, 0.0],
                vec![0.0, 0.0, 1000.0, -500.0],
                vec![0.0, 0.0, -500.0, 1000.0],
            ])),
            r: 0.5,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_is_valid() {
        for name in NAMES {
            let s = builtin(name).unwrap_or_else(|| panic!("{name} does not validate"));
            assert_eq!(s.name(), name);
        }
        let dims: Vec<usize> = NAMES[..5]
            .iter()
            .map(|n| builtin(n).map_or(0, |s| s.state_dim()))
            .collect();
        assert_eq!(dims, [4, 4, 4, 6, 8]);
    }

    /// `SystemSpec::OPTIONAL` names exactly the fields a description may leave out: each is
    /// written when set, and a spec with none of them set writes every other field.
    #[test]
    fn optional_fields_are_the_ones_left_out() {
        let keys = |spec: &SystemSpec| -> Vec<String> {
            let v = toml::Value::try_from(spec).expect("serialises");
            v.as_table().expect("table").keys().cloned().collect()
        };
        let mut all = dfki("x", 2);
        all.actuated_joint = Some(2);
        all.joint_damping = Some(vec![0.0; 2]);
        all.m_cart = Some(1.0);
        all.cart_friction = Some(0.0);
        all.x_max = Some(1.0);
        all.hold_lowpass = Some(0.05);
        all.hold_limit = Some(3.0);
        let mut none = all.clone();
        none.actuated_joint = None;
        none.joint_damping = None;
        none.m_cart = None;
        none.cart_friction = None;
        none.x_max = None;
        none.hold_lowpass = None;
        none.hold_limit = None;
        let (all, none) = (keys(&all), keys(&none));
        let left_out: Vec<&String> = all.iter().filter(|k| !none.contains(k)).collect();
        let mut want: Vec<&str> = SystemSpec::OPTIONAL.to_vec();
        want.sort();
        let mut got: Vec<&str> = left_out.iter().map(|k| k.as_str()).collect();
        got.sort();
        assert_eq!(got, want);
        // And `--set` reaches one that a built-in leaves out.
        let sys = builtin("cartpole").expect("built-in");
        let set = sys
            .with_overrides(&["env.joint_damping=[0.01]".into()])
            .expect("joint_damping can be set");
        assert_eq!(set.spec().joint_damping, Some(vec![0.01]));
    }

    #[test]
    fn gamma_keeps_the_papers_discount_per_second() {
        let s = builtin("cartpole").unwrap();
        assert!((s.gamma() - 0.987259).abs() < 1e-6, "{}", s.gamma());
        let p = builtin("acrobot-paper-chain").unwrap();
        assert!((p.gamma() - 0.95).abs() < 1e-15);
    }

    #[test]
    fn default_q_weights_angles_ten() {
        let s = builtin("double-cartpole").unwrap();
        let diag: Vec<f64> = (0..6).map(|i| s.q()[i][i]).collect();
        assert_eq!(diag, [1.0, 10.0, 10.0, 1.0, 1.0, 1.0]);
    }

    #[test]
    fn bad_specs_are_refused_with_the_field() {
        let mut spec = builtin("cartpole").unwrap().spec().clone();
        spec.x_max = None;
        assert!(System::new(spec.clone()).unwrap_err().contains("x_max"));
        spec.x_max = Some(2.4);
        spec.m = vec![0.1, 0.2];
        assert!(System::new(spec.clone()).unwrap_err().contains("l has 1"));
        let mut spec = builtin("acrobot-realaigym").unwrap().spec().clone();
        spec.actuated_joint = Some(3);
        assert!(
            System::new(spec.clone())
                .unwrap_err()
                .contains("actuated_joint")
        );
        spec.actuated_joint = Some(2);
        spec.criterion.lookback = 500;
        assert!(System::new(spec.clone()).unwrap_err().contains("lookback"));
        spec.criterion.lookback = 40;
        spec.lqr.q = Some(Weight::Diagonal(vec![1.0; 3]));
        assert!(System::new(spec).unwrap_err().contains("lqr.q"));
    }

    #[test]
    fn narrow_reset_stays_near_hanging_and_wide_covers_the_circle() {
        let s = builtin("double-cartpole").unwrap();
        let mut rng = crate::rng::seeded(4);
        let h = s.hanging();
        for _ in 0..200 {
            let x = s.sample_reset(&mut rng);
            for i in 0..6 {
                assert!((x[i] - h[i]).abs() < 0.05);
            }
        }
        let mut spec = s.spec().clone();
        spec.reset = Reset::wide(0.0);
        let w = System::new(spec).unwrap();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for _ in 0..2000 {
            let x = w.sample_reset(&mut rng);
            assert_eq!((x[0], x[3], x[4], x[5]), (0.0, 0.0, 0.0, 0.0));
            lo = lo.min(x[1]);
            hi = hi.max(x[1]);
        }
        assert!(lo < 0.05 && hi > 2.0 * PI - 0.05, "{lo} {hi}");
        // With `velocity`, the angles draw exactly as without it (the same stream), then every
        // angular rate is U(−v, v) and the cart stays at rest.
        let mut spec = s.spec().clone();
        spec.reset = Reset::wide(5.0);
        let v = System::new(spec).unwrap();
        let (mut a, mut b) = (crate::rng::seeded(8), crate::rng::seeded(8));
        let mut fastest: f64 = 0.0;
        for _ in 0..500 {
            let (x, y) = (w.sample_reset(&mut a), v.sample_reset(&mut b));
            assert_eq!(x[..3], y[..3]);
            assert_eq!(y[3], 0.0);
            for r in &y[4..6] {
                assert!(r.abs() <= 5.0, "{r}");
                fastest = fastest.max(r.abs());
            }
            // Keep the streams aligned: the velocity draws come after the angles'.
            a.random_range(0.0..1.0);
            a.random_range(0.0..1.0);
        }
        assert!(fastest > 4.5, "{fastest}");
        // `with_reset` gives the same system with the other reset, validated again.
        let (mut a, mut b) = (crate::rng::seeded(9), crate::rng::seeded(9));
        let u = s.with_reset(Reset::wide(5.0)).unwrap();
        assert_eq!(u.sample_reset(&mut a), v.sample_reset(&mut b));
        assert_eq!(u.params(), s.params());
        let bad = s.with_reset(Reset::wide(-1.0)).unwrap_err();
        assert!(bad.contains("reset.velocity = -1"), "{bad}");
        for (text, ok) in [
            ("kind = \"wide\"", true),
            ("kind = \"wide\"\nvelocity = 3.0", true),
            ("kind = \"wide\"\nvelocity = -1.0", false),
            (
                "kind = \"wide\"\nvelocity = 3.0\nfast_fraction = 0.3\nfast_velocity = 40.0",
                true,
            ),
            (
                "kind = \"wide\"\nfast_fraction = 1.5\nfast_velocity = 40.0",
                false,
            ),
            ("kind = \"wide\"\nfast_fraction = 0.3", false),
            (
                "kind = \"wide\"\nfast_fraction = 0.3\nfast_velocity = -2.0",
                false,
            ),
        ] {
            let r: Reset = toml::from_str(text).expect("parses");
            let mut spec = s.spec().clone();
            spec.reset = r;
            assert_eq!(System::new(spec).is_ok(), ok, "{text}");
        }
    }

    #[test]
    fn the_fast_tail_draws_that_fraction_of_resets_from_the_wider_rates() {
        let s = builtin("acrobot-realaigym").unwrap();
        let tail = s
            .with_reset(Reset::Wide {
                velocity: 10.0,
                fast_fraction: 0.25,
                fast_velocity: 40.0,
            })
            .unwrap();
        let mut rng = crate::rng::seeded(11);
        let n = 4000;
        let (mut fast, mut fastest) = (0, 0.0f64);
        for _ in 0..n {
            let x = tail.sample_reset(&mut rng);
            let v = x[2].abs().max(x[3].abs());
            assert!(v <= 40.0, "{v}");
            fast += (v > 10.0) as usize;
            fastest = fastest.max(v);
        }
        // A fast reset exceeds 10 rad/s on one of two rates with probability 1 − (1/4)² = 15/16.
        let expected = 0.25 * 15.0 / 16.0 * n as f64;
        assert!(
            (fast as f64 - expected).abs() < 60.0,
            "{fast} vs {expected}"
        );
        assert!(fastest > 39.0, "{fastest}");
        // Off, the stream is the plain wide reset's, draw for draw.
        let off = s
            .with_reset(Reset::Wide {
                velocity: 10.0,
                fast_fraction: 0.0,
                fast_velocity: 40.0,
            })
            .unwrap();
        let plain = s.with_reset(Reset::wide(10.0)).unwrap();
        let (mut a, mut b) = (crate::rng::seeded(12), crate::rng::seeded(12));
        for _ in 0..100 {
            assert_eq!(off.sample_reset(&mut a), plain.sample_reset(&mut b));
        }
    }

    #[test]
    fn observation_wraps_only_angles() {
        let s = builtin("cartpole").unwrap();
        let mut o = [0.0; 4];
        s.observe(&[5.0, 3.0 * PI + 0.1, -7.0, 9.0], &mut o);
        assert_eq!(o[0], 5.0);
        assert!((o[1] - (-PI + 0.1)).abs() < 1e-12);
        assert_eq!((o[2], o[3]), (-7.0, 9.0));
    }
}
