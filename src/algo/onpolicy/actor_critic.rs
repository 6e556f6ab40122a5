//! The Gaussian actor-critic (SB's `MlpPolicy` with separate networks) and its orthogonal
//! initialisation. May import nn and ground.

use anyhow::Result;
use nalgebra::DMatrix;
use rand_distr::{Distribution, StandardNormal};

use super::NetSettings;
use crate::nn::{Activation, DiagGaussian, Mlp, MlpWorkspace, StoreError, TensorStore};
use crate::rng::Rng;
use crate::rng::fill_normal;

/// SB's `MlpPolicy` for continuous actions with separate networks: the policy MLP gives the
/// Gaussian mean, one `log_std` vector (state-independent, a free parameter) gives its spread,
/// and a separate value MLP gives V(s); tanh hidden units. Observations are normalised ones.
#[derive(Clone, Debug)]
pub struct ActorCritic {
    /// `obs -> hidden -> act_dim`: the mean of the action distribution.
    pub pi: Mlp,
    pub log_std: Vec<f32>,
    /// `dL/d log_std`, the gradient companion of `log_std` (as [`Mlp::grads`] is of `pi`).
    pub log_std_grad: Vec<f32>,
    /// `obs -> hidden -> 1`: the state value.
    pub vf: Mlp,
    pub dist: DiagGaussian,
    pi_ws: MlpWorkspace,
    vf_ws: MlpWorkspace,
    eps: Vec<f32>,
}

impl ActorCritic {
    /// Networks for batches of up to `max_batch` rows in [`ActorCritic::act`] and
    /// [`ActorCritic::values`] (the number of environments).
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        net: &NetSettings,
        max_batch: usize,
        rng: &mut Rng,
    ) -> Self {
        let sizes = |out: usize| {
            let mut s = vec![obs_dim];
            s.extend(&net.hidden);
            s.push(out);
            s
        };
        let mut pi = Mlp::new(&sizes(act_dim), Activation::Tanh, rng);
        let mut vf = Mlp::new(&sizes(1), Activation::Tanh, rng);
        if net.ortho_init {
            // SB2 (`ortho_init(np.sqrt(2))` in `mlp_extractor`, `init_scale=0.01` for the
            // action mean, 1 for the value) and SB3 (`ActorCriticPolicy._build`, ortho_init).
            orthogonal_init(&mut pi, 2f64.sqrt(), 0.01, rng);
            orthogonal_init(&mut vf, 2f64.sqrt(), 1.0, rng);
        }
        let pi_ws = pi.workspace(max_batch);
        let vf_ws = vf.workspace(max_batch);
        Self {
            pi,
            log_std: vec![net.log_std_init as f32; act_dim],
            log_std_grad: vec![0.0; act_dim],
            vf,
            dist: DiagGaussian::new(act_dim),
            pi_ws,
            vf_ws,
            eps: vec![0.0; max_batch * act_dim],
        }
    }

    pub fn obs_dim(&self) -> usize {
        self.pi.input_dim()
    }
    pub fn act_dim(&self) -> usize {
        self.log_std.len()
    }

    /// Samples `a = mu(s) + sigma eps` for each row of `obs`, with its log-probability and
    /// V(s) (one forward of each network, as SB's `policy.forward` in `collect_rollouts`).
    pub fn act(
        &mut self,
        obs: &[f32],
        rng: &mut Rng,
        actions: &mut [f32],
        values: &mut [f32],
        log_probs: &mut [f32],
    ) {
        let n = obs.len() / self.obs_dim();
        let d = self.act_dim();
        let eps = &mut self.eps[..n * d];
        fill_normal(rng, eps);
        let mean = self.pi.forward(&mut self.pi_ws, obs);
        self.dist
            .sample(mean, &self.log_std, eps, &mut actions[..n * d]);
        self.dist
            .log_prob(mean, &self.log_std, &actions[..n * d], &mut log_probs[..n]);
        let v = self.vf.forward(&mut self.vf_ws, obs);
        values[..n].copy_from_slice(v);
    }

    /// V(s) for the rows of `obs` (at most `max_batch`).
    pub fn values(&mut self, obs: &[f32], out: &mut [f32]) {
        let v = self.vf.forward(&mut self.vf_ws, obs);
        out[..v.len()].copy_from_slice(v);
    }

    /// Saves the networks as `{prefix}.policy`, `{prefix}.log_std`, `{prefix}.value`.
    pub fn save_to(&self, store: &mut TensorStore, prefix: &str) {
        self.pi.save_to(store, &format!("{prefix}.policy"));
        store.insert(
            &format!("{prefix}.log_std"),
            &[self.act_dim()],
            &self.log_std,
        );
        self.vf.save_to(store, &format!("{prefix}.value"));
    }

    pub fn load_from(&mut self, store: &TensorStore, prefix: &str) -> Result<(), StoreError> {
        self.pi.load_from(store, &format!("{prefix}.policy"))?;
        let d = self.act_dim();
        store.read_into(&format!("{prefix}.log_std"), &[d], &mut self.log_std)?;
        self.vf.load_from(store, &format!("{prefix}.value"))
    }
}

/// Orthogonal weights (`torch.nn.init.orthogonal_`: QR of a Gaussian matrix, signs fixed by
/// R's diagonal), scaled by `hidden_gain` for the hidden layers and `output_gain` for the last
/// one; zero biases.
pub fn orthogonal_init(mlp: &mut Mlp, hidden_gain: f64, output_gain: f64, rng: &mut Rng) {
    let last = mlp.n_layers() - 1;
    for l in 0..mlp.n_layers() {
        let (rows, cols) = (mlp.sizes()[l + 1], mlp.sizes()[l]);
        let gain = if l == last { output_gain } else { hidden_gain };
        let q = orthogonal(rows, cols, rng);
        let w = mlp.weight_range(l);
        for (p, &v) in mlp.params_mut()[w].iter_mut().zip(&q) {
            *p = (gain * v) as f32;
        }
        let b = mlp.bias_range(l);
        mlp.params_mut()[b].fill(0.0);
    }
}

/// A `rows x cols` matrix (row-major) with orthonormal rows or columns, whichever are fewer.
pub fn orthogonal(rows: usize, cols: usize, rng: &mut Rng) -> Vec<f64> {
    let (r, c) = if rows < cols {
        (cols, rows)
    } else {
        (rows, cols)
    };
    let mut draws = Vec::with_capacity(r * c);
    for _ in 0..r * c {
        let x: f64 = StandardNormal.sample(rng);
        draws.push(x);
    }
    let a = DMatrix::from_row_slice(r, c, &draws);
    let qr = a.qr();
    let mut q = qr.q();
    let rm = qr.r();
    for j in 0..c {
        if rm[(j, j)] < 0.0 {
            q.column_mut(j).neg_mut();
        }
    }
    let mut out = vec![0.0; rows * cols];
    for i in 0..rows {
        for j in 0..cols {
            out[i * cols + j] = if rows < cols { q[(j, i)] } else { q[(i, j)] };
        }
    }
    out
}
