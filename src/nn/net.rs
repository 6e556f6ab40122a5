//! One network with its Adam optimiser and workspace: what every learner trains. Imports
//! only the rest of `nn` and ground.

use super::{Activation, Adam, Mlp, MlpWorkspace, StoreError, TensorStore};
use crate::rng::Rng;

/// A network with its optimiser and workspace (used by SAC, TD3, ...).
#[derive(Clone, Debug)]
pub struct Net {
    pub mlp: Mlp,
    pub opt: Adam,
    pub ws: MlpWorkspace,
}

impl Net {
    pub fn new(sizes: &[usize], lr: f64, max_batch: usize, rng: &mut Rng) -> Self {
        let mlp = Mlp::new(sizes, Activation::Relu, rng);
        let opt = Adam::new(mlp.n_params(), lr);
        let ws = mlp.workspace(max_batch);
        Self { mlp, opt, ws }
    }

    pub fn step(&mut self) {
        let (params, grads) = self.mlp.params_and_grads_mut();
        self.opt.step(params, grads);
    }

    pub fn save(&self, store: &mut TensorStore, name: &str) {
        self.mlp.save_to(store, name);
        self.opt.save_to(store, &format!("{name}.adam"));
    }

    pub fn load(&mut self, store: &TensorStore, name: &str) -> Result<(), StoreError> {
        self.mlp.load_from(store, name)?;
        self.opt.load_from(store, &format!("{name}.adam"))
    }
}
