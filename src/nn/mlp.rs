//! The multilayer perceptron: `Linear -> act -> ... -> Linear`, identity output.
//! Ground layer (`nn`): imports only `rng`, `io` and the rest of `nn`.
//!
//! All parameters of one network live in ONE flat vector, layer after layer, each layer's
//! weight `W[out, in]` (row-major, PyTorch's layout) followed by its bias `b[out]`; the
//! gradient is a second flat vector of the same layout. Adam, Polyak averaging, gradient
//! clipping, copying and checkpointing are then loops over two slices.
//!
//! Activations and deltas live in an [`MlpWorkspace`] sized once for a maximum batch, so that
//! forward, backward and the JVP allocate nothing.

use std::ops::Range;

use rand::Rng as _;

use super::linalg::{linear_backward_input, linear_backward_params, linear_forward, matmul_xwt};
use super::real::Real;
use super::store::{StoreError, TensorStore};
use crate::rng::Rng;

/// The hidden-layer nonlinearity (the output layer is always the identity).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// `max(0, z)`: the paper's SAC/SSAC networks and SB's SAC/TD3 baselines.
    Relu,
    /// `tanh(z)`: SB's PPO/A2C/TRPO baselines.
    Tanh,
}

impl Activation {
    /// The name used in checkpoint metadata and configs.
    pub fn name(self) -> &'static str {
        match self {
            Activation::Relu => "relu",
            Activation::Tanh => "tanh",
        }
    }

    /// Inverse of [`Activation::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "relu" => Some(Activation::Relu),
            "tanh" => Some(Activation::Tanh),
            _ => None,
        }
    }

    fn apply<T: Real>(self, z: &mut [T]) {
        match self {
            Activation::Relu => z.iter_mut().for_each(|v| *v = v.max(T::ZERO)),
            Activation::Tanh => z.iter_mut().for_each(|v| *v = v.tanh()),
        }
    }

    /// `t *= act'(z)`, with the derivative written in terms of the output `h = act(z)` (which
    /// is what the workspace keeps): ReLU' = [h > 0] (PyTorch's choice at 0), tanh' = 1 - h^2.
    fn mul_derivative<T: Real>(self, h: &[T], t: &mut [T]) {
        match self {
            Activation::Relu => {
                for (t, &h) in t.iter_mut().zip(h) {
                    if h <= T::ZERO {
                        *t = T::ZERO;
                    }
                }
            }
            Activation::Tanh => {
                for (t, &h) in t.iter_mut().zip(h) {
                    *t *= T::ONE - h * h;
                }
            }
        }
    }
}

/// Whether a backward pass overwrites the parameter gradient or adds to it (e.g. the sum of
/// a policy loss and a value loss sharing a network, or gradients over several minibatches).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GradMode {
    Overwrite,
    Accumulate,
}

/// Where layer `l` lives in the flat parameter vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct LayerSlot {
    n_in: usize,
    n_out: usize,
    /// Start of `W[n_out, n_in]`; the bias `b[n_out]` follows it.
    offset: usize,
}

impl LayerSlot {
    fn w(&self) -> Range<usize> {
        self.offset..self.offset + self.n_out * self.n_in
    }
    fn b(&self) -> Range<usize> {
        let start = self.offset + self.n_out * self.n_in;
        start..start + self.n_out
    }
    fn dims(&self, batch: usize) -> (usize, usize, usize) {
        (batch, self.n_in, self.n_out)
    }
}

/// A fully connected network `sizes[0] -> sizes[1] -> ... -> sizes[L]` with `activation` after
/// every layer but the last. Inputs and outputs are row-major `batch x features`.
#[derive(Clone, Debug)]
pub struct Mlp<T: Real = f32> {
    sizes: Vec<usize>,
    activation: Activation,
    layers: Vec<LayerSlot>,
    params: Vec<T>,
    grads: Vec<T>,
}

impl<T: Real> Mlp<T> {
    /// A network with PyTorch's default `nn.Linear` initialisation: weights and biases of a
    /// layer drawn from U(-1/sqrt(fan_in), 1/sqrt(fan_in)), weights first (row-major), then the
    /// bias, layer by layer. (PyTorch's `kaiming_uniform_(a = sqrt(5))` bound is exactly
    /// `1/sqrt(fan_in)`.) The draws are made in f64 and rounded, so an f32 and an f64 network
    /// from the same seed agree to f32 precision.
    pub fn new(sizes: &[usize], activation: Activation, rng: &mut Rng) -> Self {
        let mut mlp = Self::zeros(sizes, activation);
        for layer in mlp.layers.clone() {
            let bound = 1.0 / (layer.n_in as f64).sqrt();
            for p in &mut mlp.params[layer.offset..layer.b().end] {
                *p = T::from_f64(rng.random_range(-bound..bound));
            }
        }
        mlp
    }

    /// A network with all parameters zero (to be filled by [`Mlp::load_from`] or a copy).
    pub fn zeros(sizes: &[usize], activation: Activation) -> Self {
        assert!(
            sizes.len() >= 2,
            "an MLP needs an input and an output size, got {sizes:?}"
        );
        assert!(
            sizes.iter().all(|&s| s > 0),
            "MLP sizes must be positive, got {sizes:?}"
        );
        let mut layers = Vec::with_capacity(sizes.len() - 1);
        let mut offset = 0;
        for pair in sizes.windows(2) {
            let (n_in, n_out) = (pair[0], pair[1]);
            layers.push(LayerSlot {
                n_in,
                n_out,
                offset,
            });
            offset += n_out * n_in + n_out;
        }
        Self {
            sizes: sizes.to_vec(),
            activation,
            layers,
            params: vec![T::ZERO; offset],
            grads: vec![T::ZERO; offset],
        }
    }

    /// The same network in another precision (the f64 twin used by the gradient checks).
    pub fn cast<U: Real>(&self) -> Mlp<U> {
        let mut out = Mlp::<U>::zeros(&self.sizes, self.activation);
        for (o, &p) in out.params.iter_mut().zip(&self.params) {
            *o = U::from_f64(p.to_f64());
        }
        for (o, &g) in out.grads.iter_mut().zip(&self.grads) {
            *o = U::from_f64(g.to_f64());
        }
        out
    }

    /// A workspace for batches of at most `max_batch` rows.
    pub fn workspace(&self, max_batch: usize) -> MlpWorkspace<T> {
        MlpWorkspace::new(self, max_batch)
    }

    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }
    pub fn activation(&self) -> Activation {
        self.activation
    }
    pub fn input_dim(&self) -> usize {
        self.sizes[0]
    }
    pub fn output_dim(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }
    pub fn n_layers(&self) -> usize {
        self.layers.len()
    }
    pub fn n_params(&self) -> usize {
        self.params.len()
    }

    /// The flat parameter vector (layout: see the module docs).
    pub fn params(&self) -> &[T] {
        &self.params
    }
    pub fn params_mut(&mut self) -> &mut [T] {
        &mut self.params
    }
    /// The flat gradient vector, same layout as [`Mlp::params`].
    pub fn grads(&self) -> &[T] {
        &self.grads
    }
    pub fn grads_mut(&mut self) -> &mut [T] {
        &mut self.grads
    }
    /// Both at once, for an optimiser step: `adam.step(params, grads)`.
    pub fn params_and_grads_mut(&mut self) -> (&mut [T], &[T]) {
        (&mut self.params, &self.grads)
    }
    pub fn zero_grad(&mut self) {
        self.grads.fill(T::ZERO);
    }

    /// Layer `l`'s weight `W[out, in]`, row-major.
    pub fn weight(&self, l: usize) -> &[T] {
        &self.params[self.layers[l].w()]
    }
    /// Layer `l`'s bias `b[out]`.
    pub fn bias(&self, l: usize) -> &[T] {
        &self.params[self.layers[l].b()]
    }
    /// The range of layer `l`'s weight inside the flat vectors.
    pub fn weight_range(&self, l: usize) -> Range<usize> {
        self.layers[l].w()
    }
    /// The range of layer `l`'s bias inside the flat vectors.
    pub fn bias_range(&self, l: usize) -> Range<usize> {
        self.layers[l].b()
    }

    /// `self = other` (parameters only), e.g. initialising a target network.
    pub fn copy_params_from(&mut self, other: &Mlp<T>) {
        self.assert_same_shape(other);
        self.params.copy_from_slice(&other.params);
    }

    /// Polyak averaging of a target network: `self = c * self + (1 - c) * online`.
    pub fn polyak_update(&mut self, online: &Mlp<T>, c: T) {
        self.assert_same_shape(online);
        super::optim::polyak_update(&mut self.params, &online.params, c);
    }

    fn assert_same_shape(&self, other: &Mlp<T>) {
        assert_eq!(self.sizes, other.sizes, "networks of different shapes");
    }

    /// Checks that `ws` belongs to this architecture and that `len` values form whole rows
    /// of `row_len`; returns the batch size.
    fn batch_of(&self, ws: &MlpWorkspace<T>, len: usize, row_len: usize) -> usize {
        assert_eq!(
            ws.sizes, self.sizes,
            "workspace built for another architecture"
        );
        assert!(
            len.is_multiple_of(row_len),
            "{len} values are not whole rows of {row_len}"
        );
        let batch = len / row_len;
        assert!(
            batch <= ws.max_batch,
            "batch {batch} exceeds the workspace's max batch {}",
            ws.max_batch
        );
        batch
    }

    /// The network's output for the rows of `x` (`batch x input_dim`); the activations stay in
    /// `ws` for a following [`Mlp::backward`].
    pub fn forward<'w>(&self, ws: &'w mut MlpWorkspace<T>, x: &[T]) -> &'w [T] {
        let batch = self.batch_of(ws, x.len(), self.input_dim());
        ws.batch = batch;
        ws.acts[0][..x.len()].copy_from_slice(x);
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate() {
            let (before, after) = ws.acts.split_at_mut(l + 1);
            let (h_in, h_out) = (&before[l], &mut after[0]);
            let w = &self.params[layer.w()];
            let b = &self.params[layer.b()];
            linear_forward(h_in, w, b, layer.dims(batch), h_out);
            if l != last {
                self.activation.apply(&mut h_out[..batch * layer.n_out]);
            }
        }
        ws.output()
    }

    /// Backpropagates `grad_output = dL/d(output)` (`batch x output_dim`) through the last
    /// forward in `ws`: writes or adds `dL/d(params)` into [`Mlp::grads`], and, if asked,
    /// writes `dL/d(input)` into `grad_input` (`batch x input_dim`).
    pub fn backward(
        &mut self,
        ws: &mut MlpWorkspace<T>,
        grad_output: &[T],
        mode: GradMode,
        grad_input: Option<&mut [T]>,
    ) {
        let batch = self.batch_of(ws, grad_output.len(), self.output_dim());
        assert_eq!(
            batch, ws.batch,
            "grad_output's batch differs from the last forward's"
        );
        backprop(
            &self.layers,
            self.activation,
            &self.params,
            ws,
            grad_output,
            Some((&mut self.grads, mode)),
            grad_input,
        );
    }

    /// `dL/d(input)` only, leaving [`Mlp::grads`] untouched: backpropagating a Q-network's
    /// gradient into the action for the policy loss, where Q's own parameters are not updated.
    pub fn backward_input(
        &self,
        ws: &mut MlpWorkspace<T>,
        grad_output: &[T],
        grad_input: &mut [T],
    ) {
        let batch = self.batch_of(ws, grad_output.len(), self.output_dim());
        assert_eq!(
            batch, ws.batch,
            "grad_output's batch differs from the last forward's"
        );
        backprop(
            &self.layers,
            self.activation,
            &self.params,
            ws,
            grad_output,
            None,
            Some(grad_input),
        );
    }

    /// Forward-mode Jacobian-vector product w.r.t. the parameters: for a parameter tangent
    /// `v` (same layout as [`Mlp::params`]) returns `d output / d params . v` for each row of
    /// `x` (`batch x output_dim`). TRPO's Fisher-vector product is `J^T M J v`: this gives
    /// `J v`, [`Mlp::backward`] gives `J^T`. The forward output is left in `ws` (so a
    /// backward may follow).
    ///
    /// Per layer: `dz = dW h + db + W dh`, `dh' = act'(z) * dz`, with `dh = 0` at the input.
    pub fn jvp<'w>(&self, ws: &'w mut MlpWorkspace<T>, x: &[T], v: &[T]) -> &'w [T] {
        assert_eq!(v.len(), self.params.len(), "tangent has the wrong length");
        let batch = self.batch_of(ws, x.len(), self.input_dim());
        ws.batch = batch;
        ws.acts[0][..x.len()].copy_from_slice(x);
        let last = self.layers.len() - 1;
        let MlpWorkspace { acts, tangent, .. } = ws;
        let [t_a, t_b] = tangent;
        let (mut t_in, mut t_out) = (t_a, t_b);
        for (l, layer) in self.layers.iter().enumerate() {
            let (before, after) = acts.split_at_mut(l + 1);
            let (h_in, h_out) = (&before[l], &mut after[0]);
            let n = batch * layer.n_out;
            linear_forward(
                h_in,
                &self.params[layer.w()],
                &self.params[layer.b()],
                layer.dims(batch),
                h_out,
            );
            linear_forward(h_in, &v[layer.w()], &v[layer.b()], layer.dims(batch), t_out);
            if l > 0 {
                matmul_xwt(
                    t_in,
                    &self.params[layer.w()],
                    layer.dims(batch),
                    t_out,
                    true,
                );
            }
            if l != last {
                self.activation.apply(&mut h_out[..n]);
                self.activation.mul_derivative(&h_out[..n], &mut t_out[..n]);
            }
            std::mem::swap(&mut t_in, &mut t_out);
        }
        let t_output: &'w [T] = t_in;
        &t_output[..batch * self.output_dim()]
    }

    /// Writes the parameters as `{prefix}.{2 i}.weight` (`[out, in]`) and `{prefix}.{2 i}.bias`
    /// (`[out]`) for layer `i`: the state-dict keys of a PyTorch
    /// `nn.Sequential(Linear, act, Linear, act, ..., Linear)`, whose Linear modules sit at the
    /// even indices. In Python:
    /// `net.load_state_dict({k[len(prefix) + 1:]: v for k, v in load_file(path).items() if
    /// k.startswith(prefix + ".")})`. The architecture goes into the metadata as
    /// `{prefix}.sizes` = `"4,32,32,32,2"` and `{prefix}.activation` = `"relu"`.
    pub fn save_to(&self, store: &mut TensorStore, prefix: &str) {
        for (i, layer) in self.layers.iter().enumerate() {
            store.insert::<T>(
                &format!("{prefix}.{}.weight", 2 * i),
                &[layer.n_out, layer.n_in],
                &self.params[layer.w()],
            );
            store.insert::<T>(
                &format!("{prefix}.{}.bias", 2 * i),
                &[layer.n_out],
                &self.params[layer.b()],
            );
        }
        let sizes: Vec<String> = self.sizes.iter().map(|s| s.to_string()).collect();
        store.set_metadata(&format!("{prefix}.sizes"), &sizes.join(","));
        store.set_metadata(&format!("{prefix}.activation"), self.activation.name());
    }

    /// Reads parameters written by [`Mlp::save_to`] into this network; every tensor must have
    /// this network's shape (the error names the tensor and both shapes).
    pub fn load_from(&mut self, store: &TensorStore, prefix: &str) -> Result<(), StoreError> {
        for (i, layer) in self.layers.iter().enumerate() {
            store.read_into::<T>(
                &format!("{prefix}.{}.weight", 2 * i),
                &[layer.n_out, layer.n_in],
                &mut self.params[layer.w()],
            )?;
            store.read_into::<T>(
                &format!("{prefix}.{}.bias", 2 * i),
                &[layer.n_out],
                &mut self.params[layer.b()],
            )?;
        }
        Ok(())
    }

    /// A network rebuilt from a checkpoint alone, its architecture read from the metadata
    /// written by [`Mlp::save_to`].
    pub fn from_store(store: &TensorStore, prefix: &str) -> Result<Self, StoreError> {
        let sizes_key = format!("{prefix}.sizes");
        let sizes_text = store.require_metadata(&sizes_key)?;
        let sizes: Vec<usize> = sizes_text
            .split(',')
            .map(|s| s.trim().parse::<usize>())
            .collect::<Result<_, _>>()
            .ok()
            .filter(|s: &Vec<usize>| s.len() >= 2 && s.iter().all(|&n| n > 0))
            .ok_or_else(|| {
                store.bad_metadata(&sizes_key, "expected comma-separated layer sizes")
            })?;
        let act_key = format!("{prefix}.activation");
        let activation = Activation::from_name(store.require_metadata(&act_key)?)
            .ok_or_else(|| store.bad_metadata(&act_key, "expected \"relu\" or \"tanh\""))?;
        // The sizes must be those of the stored tensors, checked before anything is allocated:
        // edited sizes then fail here, naming the tensor, instead of allocating what they say.
        for (i, pair) in sizes.windows(2).enumerate() {
            let name = format!("{prefix}.{}.weight", 2 * i);
            let found = store.shape(&name).ok_or_else(|| StoreError::Missing {
                origin: String::new(),
                name: name.clone(),
            })?;
            if found != [pair[1], pair[0]] {
                return Err(store.bad_metadata(
                    &sizes_key,
                    &format!(
                        "tensor '{name}' has shape {found:?}, the sizes say {:?}",
                        [pair[1], pair[0]]
                    ),
                ));
            }
        }
        let mut mlp = Self::zeros(&sizes, activation);
        mlp.load_from(store, prefix)?;
        Ok(mlp)
    }

    /// [`Mlp::from_store`] for a network that must map `n_in` inputs to `n_out` outputs (a
    /// consistent but foreign network is refused here, not by an index out of bounds later).
    pub fn from_store_with_dims(
        store: &TensorStore,
        prefix: &str,
        n_in: usize,
        n_out: usize,
    ) -> Result<Self, StoreError> {
        let mlp = Self::from_store(store, prefix)?;
        if (mlp.input_dim(), mlp.output_dim()) != (n_in, n_out) {
            let key = format!("{prefix}.sizes");
            return Err(store.bad_metadata(
                &key,
                &format!("expected a network from {n_in} inputs to {n_out} outputs"),
            ));
        }
        Ok(mlp)
    }
}

/// Reverse-mode sweep shared by [`Mlp::backward`] and [`Mlp::backward_input`].
fn backprop<T: Real>(
    layers: &[LayerSlot],
    activation: Activation,
    params: &[T],
    ws: &mut MlpWorkspace<T>,
    grad_output: &[T],
    mut param_grads: Option<(&mut [T], GradMode)>,
    grad_input: Option<&mut [T]>,
) {
    let batch = ws.batch;
    let MlpWorkspace { acts, delta, .. } = ws;
    let [d_a, d_b] = delta;
    let (mut d_out, mut d_in) = (d_a, d_b);
    d_out[..grad_output.len()].copy_from_slice(grad_output);
    for (l, layer) in layers.iter().enumerate().rev() {
        let w = &params[layer.w()];
        if let Some((grads, mode)) = param_grads.as_mut() {
            let (grad_w, grad_b) =
                grads[layer.w().start..layer.b().end].split_at_mut(layer.n_out * layer.n_in);
            let accumulate = *mode == GradMode::Accumulate;
            linear_backward_params(
                d_out,
                &acts[l],
                layer.dims(batch),
                grad_w,
                grad_b,
                accumulate,
            );
        }
        if l > 0 {
            linear_backward_input(d_out, w, layer.dims(batch), d_in);
            let n = batch * layer.n_in;
            activation.mul_derivative(&acts[l][..n], &mut d_in[..n]);
            std::mem::swap(&mut d_out, &mut d_in);
        }
    }
    if let Some(grad_input) = grad_input {
        let layer = &layers[0];
        assert_eq!(
            grad_input.len(),
            batch * layer.n_in,
            "grad_input has the wrong length"
        );
        linear_backward_input(d_out, &params[layer.w()], layer.dims(batch), grad_input);
    }
}

/// Preallocated buffers for one network's forward, backward and JVP at batches up to
/// `max_batch`.
#[derive(Clone, Debug)]
pub struct MlpWorkspace<T: Real = f32> {
    sizes: Vec<usize>,
    max_batch: usize,
    /// Rows in the last forward.
    batch: usize,
    /// `acts[0]` = the input; `acts[l + 1]` = layer `l`'s output (after the activation for
    /// hidden layers): what backward needs, since both activations' derivatives can be written
    /// in terms of their output.
    acts: Vec<Vec<T>>,
    /// Ping-pong buffers for `dL/dz` in backward.
    delta: [Vec<T>; 2],
    /// Ping-pong buffers for the JVP's tangents.
    tangent: [Vec<T>; 2],
}

impl<T: Real> MlpWorkspace<T> {
    pub fn new(mlp: &Mlp<T>, max_batch: usize) -> Self {
        let widest = mlp.sizes.iter().copied().max().unwrap_or(0);
        let buf = || vec![T::ZERO; max_batch * widest];
        Self {
            sizes: mlp.sizes.clone(),
            max_batch,
            batch: 0,
            acts: mlp
                .sizes
                .iter()
                .map(|&n| vec![T::ZERO; max_batch * n])
                .collect(),
            delta: [buf(), buf()],
            tangent: [buf(), buf()],
        }
    }

    pub fn max_batch(&self) -> usize {
        self.max_batch
    }

    /// Rows in the last forward.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// The output of the last forward (`batch x output_dim`).
    pub fn output(&self) -> &[T] {
        let n_out = self.sizes[self.sizes.len() - 1];
        &self.acts[self.acts.len() - 1][..self.batch * n_out]
    }

    /// Hidden layer `l`'s activations in the last forward (`batch x sizes[l + 1]`).
    pub fn hidden(&self, l: usize) -> &[T] {
        &self.acts[l + 1][..self.batch * self.sizes[l + 1]]
    }
}
