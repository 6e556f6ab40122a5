//! The neural-network core: MLPs with hand-written backward and forward-mode JVP, the SAC and
//! on-policy action distributions, losses, optimisers with PyTorch semantics, and safetensors
//! checkpoints.
//!
//! - [`mlp`]: [`Mlp`] (all parameters in one flat vector, PyTorch `nn.Linear` layout and
//!   initialisation) and its preallocated [`MlpWorkspace`].
//! - [`gaussian`]: SAC's [`SquashedGaussian`] head and the baselines' [`DiagGaussian`].
//! - [`loss`]: [`mse`] and [`bce_with_logits`] (the gate's weighted BCE).
//! - [`optim`]: [`Adam`], [`RmsProp`] (PyTorch and TF-like), [`clip_grad_norm`],
//!   [`polyak_update`].
//! - [`store`]: [`TensorStore`], named tensors + metadata in one atomically written
//!   safetensors file.
//!
//! Everything is generic over the scalar ([`Real`]: `f32` for training, `f64` for the gradient
//! checks) and works on row-major `batch x features` slices.

pub mod gaussian;
pub mod linalg;
pub mod loss;
pub mod mlp;
pub mod optim;
pub mod real;
pub mod store;

#[cfg(test)]
mod tests;

pub use gaussian::{DiagGaussian, SquashedGaussian};
pub use loss::{bce_with_logits, mse};
pub use mlp::{Activation, GradMode, Mlp, MlpWorkspace};
pub use optim::{Adam, RmsProp, RmsPropVariant, clip_grad_norm, polyak_update};
pub use real::Real;
pub use store::{StoreError, TensorStore, write_atomic};
