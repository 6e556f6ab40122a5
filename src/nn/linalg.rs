//! The three matrix products of a fully connected layer, on row-major `batch x features` data
//! and PyTorch-layout weights `W[out, in]`.
//! Ground layer (`nn`): imports only `rng`, `io` and the rest of `nn`.
//!
//! All products go through the `gemm` crate, single-threaded (`Parallelism::None`): at 32-unit
//! layers threads cost more than they save, and seeds run in parallel processes anyway. `gemm`
//! takes arbitrary strides, so the transposes (`x W^T`, `dy^T x`) are free.
//! It runs its AVX2/FMA kernels on every x86-64 CPU (the crate's AVX-512 kernels are not enabled:
//! they sum in another order, and runs then differed between machines;
//! docs/reproducibility.md#machines).
//!
//! Measured alternatives (benches/nn.rs, on the AVX-512 machine with the AVX-512 kernels then):
//! a hand-written 8 x 16 register-tile outer-product kernel was no faster than gemm on the
//! 32 x 32 layers (2.8 us vs 2.6 us at batch 128) and won only on the thin input layer, so it is
//! not kept; for batch 1 see `linear_forward`.

use gemm::Parallelism;

use super::real::Real;

/// `dst[m x n] (row-major, contiguous) = [dst +] lhs . rhs`, where
/// `lhs(i, p) = lhs[i * lhs_rs + p * lhs_cs]` and `rhs(p, j) = rhs[p * rhs_rs + j * rhs_cs]`.
///
/// The bounds of every operand are checked here, once, so the `unsafe` call below cannot read or
/// write outside the slices.
#[allow(clippy::too_many_arguments)]
fn gemm_into<T: Real>(
    (m, n, k): (usize, usize, usize),
    dst: &mut [T],
    accumulate: bool,
    lhs: &[T],
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: &[T],
    (rhs_rs, rhs_cs): (usize, usize),
) {
    assert!(
        dst.len() >= m * n,
        "gemm: dst holds {} < {m} x {n}",
        dst.len()
    );
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst[..m * n].fill(T::ZERO);
        }
        return;
    }
    let last = |rows: usize, cols: usize, rs: usize, cs: usize| (rows - 1) * rs + (cols - 1) * cs;
    assert!(
        last(m, k, lhs_rs, lhs_cs) < lhs.len(),
        "gemm: lhs out of bounds"
    );
    assert!(
        last(k, n, rhs_rs, rhs_cs) < rhs.len(),
        "gemm: rhs out of bounds"
    );
    // SAFETY: every index the product touches was bounds-checked above; `dst` is borrowed
    // mutably and so cannot alias `lhs` or `rhs`; `Real` is implemented only for f32 and f64,
    // both of which gemm supports.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            T::ONE,
            T::ONE,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

/// `y[b, j] = bias[j] + sum_k x[b, k] w[j, k]` for `b < batch`: the forward of `Linear`.
///
/// Batch 1 (policy inference) goes through gemm too: gemm switches to its own matrix-vector
/// kernel there, and a hand-written dot-product path (16 SIMD accumulators per output row of
/// `W`) measured slower, 383 ns against gemm's 276 ns for the 4-32-32-32-2 policy, because
/// every output then ends in a horizontal reduction.
pub(crate) fn linear_forward<T: Real>(
    x: &[T],
    w: &[T],
    bias: &[T],
    (batch, n_in, n_out): (usize, usize, usize),
    y: &mut [T],
) {
    gemm_into((batch, n_out, n_in), y, false, x, (n_in, 1), w, (1, n_in));
    // The bias is added afterwards rather than copied in first for gemm to accumulate onto:
    // row copies of 32 values are each a `memmove` call, ~5% of a SAC update in `perf`.
    let bias = &bias[..n_out];
    for y_b in y[..batch * n_out].chunks_exact_mut(n_out) {
        for (y_j, &b_j) in y_b.iter_mut().zip(bias) {
            *y_j += b_j;
        }
    }
}

/// The product `x W^T` without bias: `y[b, j] (+)= sum_k x[b, k] w[j, k]` (the JVP's `W dh`,
/// and the sgemm benchmark).
pub fn matmul_xwt<T: Real>(
    x: &[T],
    w: &[T],
    (batch, n_in, n_out): (usize, usize, usize),
    y: &mut [T],
    accumulate: bool,
) {
    gemm_into(
        (batch, n_out, n_in),
        y,
        accumulate,
        x,
        (n_in, 1),
        w,
        (1, n_in),
    );
}

/// `dx[b, k] = sum_j dy[b, j] w[j, k]`: the gradient of `Linear` w.r.t. its input.
pub(crate) fn linear_backward_input<T: Real>(
    dy: &[T],
    w: &[T],
    (batch, n_in, n_out): (usize, usize, usize),
    dx: &mut [T],
) {
    gemm_into(
        (batch, n_in, n_out),
        dx,
        false,
        dy,
        (n_out, 1),
        w,
        (n_in, 1),
    );
}

/// `grad_w[j, k] (+)= sum_b dy[b, j] x[b, k]` and `grad_b[j] (+)= sum_b dy[b, j]`: the gradient
/// of `Linear` w.r.t. its parameters.
pub(crate) fn linear_backward_params<T: Real>(
    dy: &[T],
    x: &[T],
    (batch, n_in, n_out): (usize, usize, usize),
    grad_w: &mut [T],
    grad_b: &mut [T],
    accumulate: bool,
) {
    gemm_into(
        (n_out, n_in, batch),
        grad_w,
        accumulate,
        dy,
        (1, n_out),
        x,
        (n_in, 1),
    );
    let grad_b = &mut grad_b[..n_out];
    if !accumulate {
        grad_b.fill(T::ZERO);
    }
    for dy_b in dy[..batch * n_out].chunks_exact(n_out) {
        for (g, &d) in grad_b.iter_mut().zip(dy_b) {
            *g += d;
        }
    }
}
