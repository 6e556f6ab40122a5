//! [`TanhActor`]: `a = tanh(z)` of a network's first `act_dim` outputs per row, batched: the
//! deterministic policy of SAC (`z = mu`, the network also outputs `log_std`) and TD3's actor
//! (`z` is the whole output). Algo layer: imports `nn` and the `Actor` trait.

use crate::algo::Actor;
use crate::nn::{Activation, Mlp, MlpWorkspace, TensorStore};

/// A trained off-policy actor in evaluation mode (no noise), actions in `[-1, 1]`.
#[derive(Clone, Debug)]
pub struct TanhActor {
    mlp: Mlp,
    act_dim: usize,
    /// Outputs per row: `2 act_dim` for SAC's `[mu, log_std]`, `act_dim` for TD3.
    stride: usize,
    /// What the network's output means, written into exported models.
    output: &'static str,
    ws: Option<MlpWorkspace>,
}

impl TanhActor {
    /// SAC's deterministic policy (eps = 0): `tanh(mu)` of a network with outputs
    /// `[mu, log_std]` per action dimension.
    pub fn of_mean(mlp: Mlp, act_dim: usize) -> Self {
        Self {
            mlp,
            act_dim,
            stride: 2 * act_dim,
            output: "[mu, log_std] per action dim; action = max_torque * tanh(mu)",
            ws: None,
        }
    }

    /// TD3's actor: `tanh` of a ReLU network with one output per action dimension.
    pub fn of_output(mlp: Mlp, act_dim: usize) -> Self {
        assert_eq!(
            mlp.output_dim(),
            act_dim,
            "the actor outputs one value per action"
        );
        assert_eq!(
            mlp.activation(),
            Activation::Relu,
            "TD3's networks are ReLU"
        );
        Self {
            mlp,
            act_dim,
            stride: act_dim,
            output: "pre-tanh action per action dim; action = max_torque * tanh(output)",
            ws: None,
        }
    }

    /// The network.
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }

    /// Actions in [-1, 1] for `obs` (`n x obs_dim`), written to `out` (`n x act_dim`).
    pub fn actions(&mut self, obs: &[f32], out: &mut [f32]) {
        let n = obs.len() / self.mlp.input_dim();
        if self.ws.as_ref().is_none_or(|w| w.max_batch() < n) {
            self.ws = Some(self.mlp.workspace(n.max(1)));
        }
        let ws = self.ws.as_mut().expect("workspace just made");
        let z = self.mlp.forward(ws, obs);
        let d = self.act_dim;
        for k in 0..n {
            for j in 0..d {
                out[k * d + j] = z[k * self.stride + j].tanh();
            }
        }
    }
}

impl Actor for TanhActor {
    fn actions(&mut self, obs: &[f32], out: &mut [f32]) {
        TanhActor::actions(self, obs, out);
    }
    fn save_model(&self, store: &mut TensorStore, prefix: &str) {
        self.mlp.save_to(store, prefix);
        store.set_metadata(&format!("{prefix}.output"), self.output);
    }
}
