//! The neural-network core: MLPs with hand-written backward and forward-mode JVP, the SAC and
//! on-policy action distributions, losses, optimisers with PyTorch semantics, and safetensors
//! checkpoints.
//! Ground layer (`nn`): imports only `rng`, `io` and the rest of `nn`.
//!
//! - [`mlp`]: [`Mlp`] (all parameters in one flat vector, PyTorch `nn.Linear` layout and
//!   initialisation) and its preallocated [`MlpWorkspace`].
//! - [`gaussian`]: SAC's [`SquashedGaussian`] head and the baselines' [`DiagGaussian`].
//! - [`loss`]: [`mse`] and [`bce_with_logits`] (the gate's weighted BCE).
//! - [`optim`]: [`Adam`], [`RmsProp`] (PyTorch and TF-like), [`clip_grad_norm`],
//!   [`polyak_update`].
//! - [`net`]: [`Net`], an MLP with its Adam optimiser and workspace (what every learner trains).
//! - [`store`]: [`TensorStore`], named tensors + metadata in one atomically written
//!   safetensors file.
//!
//! Everything is generic over the scalar ([`Real`]: `f32` for training, `f64` for the gradient
//! checks) and works on row-major `batch x features` slices. Matrix products go through the
//! `gemm` crate, single-threaded; our code allocates nothing after construction (`gemm` itself
//! makes one or two small allocations per packed product, see benches/nn.rs).
//!
//! ## Checkpoint names
//!
//! One [`TensorStore`] file holds any number of these, each under its own prefix:
//!
//! | what | tensors | metadata |
//! |---|---|---|
//! | [`Mlp`] | `{prefix}.{2i}.weight` `[out, in]`, `{prefix}.{2i}.bias` `[out]` for layer `i` | `{prefix}.sizes` (`"4,32,32,32,2"`), `{prefix}.activation` (`"relu"`/`"tanh"`) |
//! | [`Adam`] | `{prefix}.m`, `{prefix}.v` `[n_params]` (the network's flat layout), `{prefix}.step` `u64 [1]` | |
//! | [`RmsProp`] | `{prefix}.square_avg` `[n_params]` | |
//! | anything else | [`TensorStore::insert`] of `f32`, `f64` or `u64` (e.g. RNG states) | [`TensorStore::set_metadata`] |
//!
//! The network names are the state-dict keys of a PyTorch
//! `nn.Sequential(nn.Linear, act, nn.Linear, act, ..., nn.Linear)`, so
//! `safetensors.torch.load_file` plus `load_state_dict` (prefix stripped) loads them.

pub mod gaussian;
pub mod linalg;
pub mod loss;
pub mod mlp;
pub mod net;
pub mod optim;
pub mod real;
pub mod store;

#[cfg(test)]
mod tests;

pub use gaussian::{DiagGaussian, SquashedGaussian};
pub use loss::{bce_with_logits, mse};
pub use mlp::{Activation, GradMode, Mlp, MlpWorkspace};
pub use net::Net;
pub use optim::{Adam, RmsProp, RmsPropVariant, clip_grad_norm, polyak_update};
pub use real::Real;
pub use store::{StoreError, TensorStore, write_atomic};
