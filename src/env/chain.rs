//! The two model families of `docs/systems.md`, written once each: a serial chain of rigid
//! links on a fixed pivot with one actuated joint (family P: acrobot, pendubot, n-link
//! acrobots) and a chain on a cart pushed along a rail (family C: cart-pole, double and triple
//! cart-pole). Imports only `env::lane` and the integrator choice of `env::acrobot`.
//!
//! Both are `M(q) q̈ + h(q, q̇) = B u` built from one chain core in absolute angles φ (0 = the
//! link points up, counter-clockwise positive). With `T_i` the mass beyond link i:
//!
//! ```text
//! a_i = m_i lc_i + l_i T_i      J_i = I_i + m_i lc_i² + l_i² T_i      C_ij = l_min(i,j) a_max(i,j)
//! Mφ_ii = J_i    Mφ_ij = C_ij cos(φ_i − φ_j)
//! hφ_i  = Σ_{j≠i} C_ij sin(φ_i − φ_j) φ̇_j² − g a_i sin φ_i
//! ```
//!
//! Family P uses relative joint angles `q` (`φ = S q`, S lower-triangular ones):
//! `M = Sᵀ Mφ S`, `h = Sᵀ hφ + d ∘ q̇`, `B = e_k` for the motor at joint k. Family C uses
//! `q = [x, φ]`: the cart row couples through `−a_i cos φ_i`, `h_x = Σ a_i sin φ_i φ̇_i² + b_c ẋ`,
//! `B = e_1`. The dynamics are generic over [`Lane`] (one `f64`, or several environments in the
//! SIMD lanes), sized at run time up to [`MAX_LINKS`] links in fixed-capacity arrays, so one
//! implementation serves every parameter set without allocation.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::acrobot::Integrator;
use super::lane::Lane;

/// Most links a chain may have (the triple cart-pole has 3; a 4-link chain still fits).
pub const MAX_LINKS: usize = 4;
/// Most generalised coordinates: the links plus the cart.
pub const MAX_COORDS: usize = MAX_LINKS + 1;
/// Most state components: coordinates and their rates.
pub const MAX_STATE: usize = 2 * MAX_COORDS;

/// Which family a chain belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Family {
    /// A chain on a fixed pivot; state `[q_1 … q_n, q̇_1 … q̇_n]` with relative joint angles
    /// (`q_1` from the upward vertical); the input is a torque at one joint.
    Pivot,
    /// A chain on a cart; state `[x, φ_1 … φ_n, ẋ, φ̇_1 … φ̇_n]` with absolute angles; the
    /// input is a horizontal force on the cart.
    Cart,
}

/// The physical parameters of a chain (SI units). Link 1 is at the base.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChainParams {
    pub family: Family,
    /// Link masses (kg).
    pub m: Vec<f64>,
    /// Link lengths (m).
    pub l: Vec<f64>,
    /// Distance from each link's proximal joint to its centre of mass (m).
    pub lc: Vec<f64>,
    /// Moment of inertia of each link about its centre of mass (kg m²).
    pub inertia: Vec<f64>,
    /// Viscous damping of each joint (N m s/rad; negative feeds energy in); for a cart chain
    /// joint 1 joins the cart and link 1.
    pub joint_damping: Vec<f64>,
    /// Gravity (m/s²).
    pub g: f64,
    /// Pivot chains: the joint with the motor, 1-based (acrobot 2, pendubot 1). Ignored for carts.
    pub actuated_joint: usize,
    /// Cart chains: cart mass (kg).
    pub m_cart: f64,
    /// Cart chains: viscous friction of the cart on the rail (N s/m).
    pub cart_friction: f64,
}

impl ChainParams {
    /// Checks every field; the error names the field, its value and what was expected.
    pub fn validate(&self) -> Result<(), String> {
        let n = self.m.len();
        let min_links = match self.family {
            Family::Pivot => 2,
            Family::Cart => 1,
        };
        if !(min_links..=MAX_LINKS).contains(&n) {
            return Err(format!(
                "m has {n} entries (links), expected {min_links} to {MAX_LINKS} for a {} chain",
                self.family.name()
            ));
        }
        for (name, v) in [
            ("l", &self.l),
            ("lc", &self.lc),
            ("inertia", &self.inertia),
            ("joint_damping", &self.joint_damping),
        ] {
            if v.len() != n {
                return Err(format!(
                    "{name} has {} entries, expected {n} (one per link, as m)",
                    v.len()
                ));
            }
        }
        for i in 0..n {
            for (name, v, strict) in [
                ("m", self.m[i], true),
                ("l", self.l[i], true),
                ("lc", self.lc[i], false),
                ("inertia", self.inertia[i], false),
            ] {
                let ok = v.is_finite() && if strict { v > 0.0 } else { v >= 0.0 };
                if !ok {
                    let bound = if strict { "> 0" } else { ">= 0" };
                    return Err(format!(
                        "{name}[{i}] = {v}, expected a finite value {bound}"
                    ));
                }
            }
        }
        // Damping may be negative (energy fed in, as in the RealAIGym model grid), not infinite.
        if let Some((i, v)) = self
            .joint_damping
            .iter()
            .enumerate()
            .find(|(_, v)| !v.is_finite())
        {
            return Err(format!("joint_damping[{i}] = {v}, expected a finite value"));
        }
        if !(self.g.is_finite() && self.g >= 0.0) {
            return Err(format!("g = {}, expected a finite value >= 0", self.g));
        }
        match self.family {
            Family::Pivot => {
                if !(1..=n).contains(&self.actuated_joint) {
                    return Err(format!(
                        "actuated_joint = {}, expected a joint from 1 (the base) to {n}",
                        self.actuated_joint
                    ));
                }
                // A link with neither mass offset nor inertia beyond the base would make M
                // singular; the check below on M itself catches every such case.
            }
            Family::Cart => {
                if !(self.m_cart.is_finite() && self.m_cart > 0.0) {
                    return Err(format!(
                        "m_cart = {}, expected a finite value > 0",
                        self.m_cart
                    ));
                }
                if !(self.cart_friction.is_finite() && self.cart_friction >= 0.0) {
                    return Err(format!(
                        "cart_friction = {}, expected a finite value >= 0",
                        self.cart_friction
                    ));
                }
            }
        }
        // M must be positive definite everywhere; it is when every link has inertia about its
        // centre of mass or the chain is otherwise non-degenerate. Check it at the goal and at
        // a bent configuration, where a point-mass chain would fold onto itself.
        let chain = Chain::new(self);
        for angle in [0.0, 1.0, std::f64::consts::FRAC_PI_2] {
            let m = chain.mass_matrix_at(angle);
            if m.clone().cholesky().is_none() {
                return Err(format!(
                    "the mass matrix is not positive definite (at joint angles {angle} rad); \
                     give every link a positive inertia or centre-of-mass distance"
                ));
            }
        }
        Ok(())
    }

    pub fn links(&self) -> usize {
        self.m.len()
    }
}

impl Family {
    pub fn name(self) -> &'static str {
        match self {
            Family::Pivot => "pivot",
            Family::Cart => "cart",
        }
    }
}

/// The constants of the equations of motion, folded from [`ChainParams`] once.
#[derive(Clone, Debug, PartialEq)]
pub struct Chain {
    pub family: Family,
    /// Number of links n.
    pub links: usize,
    /// First moments `a_i = m_i lc_i + l_i T_i` (kg m).
    pub a: [f64; MAX_LINKS],
    /// Inertias about each joint with the outer links lumped at the tip, `J_i` (kg m²).
    pub j: [f64; MAX_LINKS],
    /// Couplings `C_ij = l_min(i,j) a_max(i,j)` for i ≠ j (diagonal unused).
    pub c: [[f64; MAX_LINKS]; MAX_LINKS],
    /// Joint damping `d_i`.
    pub d: [f64; MAX_LINKS],
    /// Link lengths (for the tip height).
    pub l: [f64; MAX_LINKS],
    pub g: f64,
    /// Cart chains: `m_c + Σ m_i`.
    pub total_mass: f64,
    /// Cart chains: `b_c`.
    pub cart_friction: f64,
    /// The coordinate (0-based) the input acts on: joint k - 1 for a pivot chain, 0 (the cart)
    /// for a cart chain.
    pub actuated: usize,
    damped: bool,
}

impl Chain {
    /// Folds the parameters into the chain constants (the parameters must be valid: call
    /// [`ChainParams::validate`] first; out-of-range link counts are clamped, never indexed).
    pub fn new(p: &ChainParams) -> Chain {
        let n = p.links().min(MAX_LINKS);
        let mut a = [0.0; MAX_LINKS];
        let mut j = [0.0; MAX_LINKS];
        let mut c = [[0.0; MAX_LINKS]; MAX_LINKS];
        let mut d = [0.0; MAX_LINKS];
        let mut l = [0.0; MAX_LINKS];
        for i in 0..n {
            let beyond: f64 = p.m[i + 1..n].iter().sum();
            a[i] = p.m[i] * p.lc[i] + p.l[i] * beyond;
            j[i] = p.inertia[i] + p.m[i] * p.lc[i] * p.lc[i] + p.l[i] * p.l[i] * beyond;
            d[i] = p.joint_damping[i];
            l[i] = p.l[i];
        }
        for i in 0..n {
            for k in 0..n {
                if i != k {
                    c[i][k] = p.l[i.min(k)] * a[i.max(k)];
                }
            }
        }
        let (total_mass, cart_friction, actuated) = match p.family {
            Family::Pivot => (0.0, 0.0, p.actuated_joint.clamp(1, n) - 1),
            Family::Cart => (p.m_cart + p.m[..n].iter().sum::<f64>(), p.cart_friction, 0),
        };
        Chain {
            family: p.family,
            links: n,
            a,
            j,
            c,
            d,
            l,
            g: p.g,
            total_mass,
            cart_friction,
            actuated,
            damped: d.iter().any(|&x| x != 0.0),
        }
    }

    /// Generalised coordinates: n for a pivot chain, n + 1 for a cart chain.
    #[inline(always)]
    pub fn coords(&self) -> usize {
        match self.family {
            Family::Pivot => self.links,
            Family::Cart => self.links + 1,
        }
    }

    /// State components: coordinates and their rates.
    #[inline(always)]
    pub fn state_dim(&self) -> usize {
        2 * self.coords()
    }

    /// Whether state component `i` is an angle (wrapped in the observation).
    pub fn is_angle(&self, i: usize) -> bool {
        let nc = self.coords();
        match self.family {
            Family::Pivot => i < nc,
            Family::Cart => (1..nc).contains(&i),
        }
    }

    /// Absolute link angles φ of a state (f64).
    pub fn absolute_angles(&self, s: &[f64]) -> [f64; MAX_LINKS] {
        let mut phi = [0.0; MAX_LINKS];
        match self.family {
            Family::Pivot => {
                let mut acc = 0.0;
                for i in 0..self.links {
                    acc += s[i];
                    phi[i] = acc;
                }
            }
            Family::Cart => phi[..self.links].copy_from_slice(&s[1..=self.links]),
        }
        phi
    }

    /// Height of the chain's tip above its base joint, `Σ l_i cos φ_i` (m).
    pub fn tip_height(&self, s: &[f64]) -> f64 {
        let phi = self.absolute_angles(s);
        (0..self.links).map(|i| self.l[i] * phi[i].cos()).sum()
    }

    /// Total length `Σ l_i` (m).
    pub fn length(&self) -> f64 {
        self.l[..self.links].iter().sum()
    }

    /// `ds/dt = f(s, u)` for the first [`Chain::state_dim`] components of `s` (the rest are
    /// returned as zero).
    #[inline(always)]
    pub fn derivative<L: Lane>(&self, s: &[L; MAX_STATE], u: L) -> [L; MAX_STATE] {
        let n = self.links;
        let nc = self.coords();
        let zero = L::splat(0.0);
        // Absolute angles and rates of the links.
        let mut phi = [zero; MAX_LINKS];
        let mut phid = [zero; MAX_LINKS];
        match self.family {
            Family::Pivot => {
                phi[0] = s[0];
                phid[0] = s[nc];
                for i in 1..n {
                    phi[i] = phi[i - 1] + s[i];
                    phid[i] = phid[i - 1] + s[nc + i];
                }
            }
            Family::Cart => {
                for i in 0..n {
                    phi[i] = s[1 + i];
                    phid[i] = s[nc + 1 + i];
                }
            }
        }
        let mut sn = [zero; MAX_LINKS];
        let mut cs = [zero; MAX_LINKS];
        for i in 0..n {
            (sn[i], cs[i]) = phi[i].sin_cos();
        }
        // The chain core in absolute angles: Mφ and hφ (velocity terms and gravity).
        let mut mphi = [[zero; MAX_LINKS]; MAX_LINKS];
        let mut hphi = [zero; MAX_LINKS];
        for i in 0..n {
            mphi[i][i] = L::splat(self.j[i]);
            hphi[i] = -(L::splat(self.g * self.a[i]) * sn[i]);
        }
        for i in 0..n {
            for k in i + 1..n {
                let cik = L::splat(self.c[i][k]);
                let cos_ik = cs[i] * cs[k] + sn[i] * sn[k];
                let sin_ik = sn[i] * cs[k] - cs[i] * sn[k];
                let m = cik * cos_ik;
                mphi[i][k] = m;
                mphi[k][i] = m;
                let cs_ik = cik * sin_ik;
                hphi[i] = hphi[i] + cs_ik * phid[k] * phid[k];
                hphi[k] = hphi[k] - cs_ik * phid[i] * phid[i];
            }
        }
        let mut m = [[zero; MAX_COORDS]; MAX_COORDS];
        let mut rhs = [zero; MAX_COORDS];
        match self.family {
            Family::Pivot => {
                // M = Sᵀ Mφ S and h = Sᵀ hφ: suffix sums over rows, then over columns.
                let mut rows = [[zero; MAX_LINKS]; MAX_LINKS];
                rows[n - 1] = mphi[n - 1];
                let mut hs = [zero; MAX_LINKS];
                hs[n - 1] = hphi[n - 1];
                for a in (0..n - 1).rev() {
                    for k in 0..n {
                        rows[a][k] = rows[a + 1][k] + mphi[a][k];
                    }
                    hs[a] = hs[a + 1] + hphi[a];
                }
                for a in 0..n {
                    m[a][n - 1] = rows[a][n - 1];
                    for b in (0..n - 1).rev() {
                        m[a][b] = m[a][b + 1] + rows[a][b];
                    }
                    rhs[a] = -hs[a];
                    if self.damped {
                        rhs[a] = rhs[a] - L::splat(self.d[a]) * s[nc + a];
                    }
                }
                rhs[self.actuated] = rhs[self.actuated] + u;
            }
            Family::Cart => {
                m[0][0] = L::splat(self.total_mass);
                let mut hx = L::splat(self.cart_friction) * s[nc];
                for i in 0..n {
                    let coupling = -(L::splat(self.a[i]) * cs[i]);
                    m[0][i + 1] = coupling;
                    m[i + 1][0] = coupling;
                    for k in 0..n {
                        m[i + 1][k + 1] = mphi[i][k];
                    }
                    hx = hx + L::splat(self.a[i]) * sn[i] * phid[i] * phid[i];
                    let mut h = hphi[i];
                    if self.damped {
                        let w = |k: usize| {
                            if k == 0 {
                                phid[0]
                            } else {
                                phid[k] - phid[k - 1]
                            }
                        };
                        h = h + L::splat(self.d[i]) * w(i);
                        if i + 1 < n {
                            h = h - L::splat(self.d[i + 1]) * w(i + 1);
                        }
                    }
                    rhs[i + 1] = -h;
                }
                rhs[0] = u - hx;
            }
        }
        solve_spd(&mut m, &mut rhs, nc);
        let mut out = [zero; MAX_STATE];
        out[..nc].copy_from_slice(&s[nc..2 * nc]);
        out[nc..2 * nc].copy_from_slice(&rhs[..nc]);
        out
    }

    /// One integration substep with the input `u` (already clipped) held.
    #[inline(always)]
    pub fn substep<L: Lane>(&self, integrator: Integrator, dt: f64, s: &mut [L; MAX_STATE], u: L) {
        let dim = self.state_dim();
        let h = L::splat(dt);
        match integrator {
            Integrator::Euler => {
                let d = self.derivative(s, u);
                for i in 0..dim {
                    s[i] = s[i] + h * d[i];
                }
            }
            Integrator::Rk4 => {
                let half = L::splat(0.5 * dt);
                let k1 = self.derivative(s, u);
                let k2 = self.derivative(&add_scaled(s, &k1, half, dim), u);
                let k3 = self.derivative(&add_scaled(s, &k2, half, dim), u);
                let k4 = self.derivative(&add_scaled(s, &k3, h, dim), u);
                let sixth = h / L::splat(6.0);
                let two = L::splat(2.0);
                for i in 0..dim {
                    s[i] = s[i] + sixth * (k1[i] + two * (k2[i] + k3[i]) + k4[i]);
                }
            }
        }
    }

    /// The mass matrix with every joint angle (relative for pivot chains, absolute for carts)
    /// equal to `angle`, as a dense matrix (validation).
    fn mass_matrix_at(&self, angle: f64) -> DMatrix<f64> {
        let nc = self.coords();
        let mut phi = [0.0; MAX_LINKS];
        for i in 0..self.links {
            phi[i] = match self.family {
                Family::Pivot => angle * (i + 1) as f64,
                Family::Cart => angle,
            };
        }
        let mphi = DMatrix::from_fn(self.links, self.links, |i, k| {
            if i == k {
                self.j[i]
            } else {
                self.c[i][k] * (phi[i] - phi[k]).cos()
            }
        });
        match self.family {
            Family::Pivot => {
                let s = lower_ones(self.links);
                s.transpose() * mphi * s
            }
            Family::Cart => DMatrix::from_fn(nc, nc, |i, k| match (i, k) {
                (0, 0) => self.total_mass,
                (0, k) => -self.a[k - 1] * phi[k - 1].cos(),
                (i, 0) => -self.a[i - 1] * phi[i - 1].cos(),
                (i, k) => mphi[(i - 1, k - 1)],
            }),
        }
    }

    /// The linearisation at the goal (every link up, at rest, u = 0), analytic from the
    /// manipulator form: velocity terms vanish to first order, so with `M0 = M(goal)`,
    /// `G' = ∂h/∂q` and `D = ∂h/∂q̇` there,
    /// `A = [[0, I], [−M0⁻¹ G', −M0⁻¹ D]]` and `B = [0; M0⁻¹ e_k]`, where
    /// `G' = −g Sᵀ diag(a) S` (pivot) or `diag(0, −g a_1 … −g a_n)` (cart), and D is `diag(d)`
    /// (pivot) or `b_c` in the cart entry plus the joint-damping tridiagonal (cart).
    /// Returns `None` if M0 is singular (an invalid chain).
    pub fn linearize_at_goal(&self) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
        let n = self.links;
        let nc = self.coords();
        let m0 = self.mass_matrix_at(0.0);
        let (gp, dm) = match self.family {
            Family::Pivot => {
                let s = lower_ones(n);
                let ga =
                    DMatrix::from_fn(n, n, |i, k| if i == k { -self.g * self.a[i] } else { 0.0 });
                let d = DMatrix::from_fn(n, n, |i, k| if i == k { self.d[i] } else { 0.0 });
                (s.transpose() * ga * &s, d)
            }
            Family::Cart => {
                let gp = DMatrix::from_fn(nc, nc, |i, k| {
                    if i == k && i > 0 {
                        -self.g * self.a[i - 1]
                    } else {
                        0.0
                    }
                });
                let mut d = DMatrix::zeros(nc, nc);
                d[(0, 0)] = self.cart_friction;
                // Link i's row: d_i (φ̇_i − φ̇_{i−1}) − d_{i+1} (φ̇_{i+1} − φ̇_i), φ̇_0 = 0.
                for i in 0..n {
                    let row = i + 1;
                    d[(row, row)] += self.d[i];
                    if i > 0 {
                        d[(row, row - 1)] -= self.d[i];
                    }
                    if i + 1 < n {
                        d[(row, row)] += self.d[i + 1];
                        d[(row, row + 1)] -= self.d[i + 1];
                    }
                }
                (gp, d)
            }
        };
        let m0_inv = m0.cholesky()?.inverse();
        let dim = 2 * nc;
        let mut a = DMatrix::zeros(dim, dim);
        a.view_mut((0, nc), (nc, nc))
            .copy_from(&DMatrix::identity(nc, nc));
        a.view_mut((nc, 0), (nc, nc)).copy_from(&(-&m0_inv * gp));
        a.view_mut((nc, nc), (nc, nc)).copy_from(&(-&m0_inv * dm));
        let mut b = DMatrix::zeros(dim, 1);
        for i in 0..nc {
            b[(nc + i, 0)] = m0_inv[(i, self.actuated)];
        }
        Some((a, b))
    }
}

/// The lower-triangular matrix of ones (`φ = S q`).
fn lower_ones(n: usize) -> DMatrix<f64> {
    DMatrix::from_fn(n, n, |i, k| if k <= i { 1.0 } else { 0.0 })
}

#[inline(always)]
fn add_scaled<L: Lane>(s: &[L; MAX_STATE], d: &[L; MAX_STATE], h: L, dim: usize) -> [L; MAX_STATE] {
    let mut out = *s;
    for i in 0..dim {
        out[i] = s[i] + h * d[i];
    }
    out
}

/// Solves `M x = b` in place for a symmetric positive definite M (Gaussian elimination without
/// pivoting, which is stable for SPD matrices; only +, −, ×, ÷, so it runs in SIMD lanes).
#[inline(always)]
fn solve_spd<L: Lane>(m: &mut [[L; MAX_COORDS]; MAX_COORDS], b: &mut [L; MAX_COORDS], n: usize) {
    for k in 0..n {
        let inv = L::splat(1.0) / m[k][k];
        for i in k + 1..n {
            let f = m[i][k] * inv;
            for j in k + 1..n {
                m[i][j] = m[i][j] - f * m[k][j];
            }
            b[i] = b[i] - f * b[k];
        }
    }
    for k in (0..n).rev() {
        let mut x = b[k];
        for j in k + 1..n {
            x = x - m[k][j] * b[j];
        }
        b[k] = x / m[k][k];
    }
}
