//! The three matrix products of a fully connected layer, on row-major `batch x features` data
//! and PyTorch-layout weights `W[out, in]`.
//!
//! All batched products go through the `gemm` crate, single-threaded (`Parallelism::None`): the
//! networks are small and the machine's other core belongs to another worker. `gemm` takes
//! arbitrary strides, so the transposes (`x W^T`, `dy^T x`) are free.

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
pub(crate) fn linear_forward<T: Real>(
    x: &[T],
    w: &[T],
    bias: &[T],
    (batch, n_in, n_out): (usize, usize, usize),
    y: &mut [T],
) {
    if batch == 1 {
        // Policy inference runs at batch 1, once per environment step. There gemm's dispatch
        // and packing cost more than the arithmetic (4-32-32-32-2 is ~2k multiply-adds), so
        // each output is a plain dot product with the contiguous row `w[j, :]`
        // (benches/nn.rs, "policy forward batch 1": hand path vs gemm).
        for ((y_j, w_j), &b_j) in y[..n_out].iter_mut().zip(w.chunks_exact(n_in)).zip(bias) {
            *y_j = b_j + dot(w_j, &x[..n_in]);
        }
        return;
    }
    for y_b in y[..batch * n_out].chunks_exact_mut(n_out) {
        y_b.copy_from_slice(&bias[..n_out]);
    }
    gemm_into((batch, n_out, n_in), y, true, x, (n_in, 1), w, (1, n_in));
}

/// The batched product `x W^T` through gemm, without bias and without the batch-1 shortcut:
/// `y[b, j] (+)= sum_k x[b, k] w[j, k]`. Also used by the JVP (`W dh`) and by the benchmark
/// that compares the batch-1 path with gemm.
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

/// `sum_i a[i] b[i]` with 16 independent accumulators, so that the compiler can keep them in
/// SIMD lanes (float addition is not associative, so it will not split one accumulator itself).
#[inline]
pub(crate) fn dot<T: Real>(a: &[T], b: &[T]) -> T {
    const LANES: usize = 16;
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [T::ZERO; LANES];
    let mut a_chunks = a.chunks_exact(LANES);
    let mut b_chunks = b.chunks_exact(LANES);
    for (ca, cb) in (&mut a_chunks).zip(&mut b_chunks) {
        for l in 0..LANES {
            acc[l] = ca[l].mul_add(cb[l], acc[l]);
        }
    }
    let mut tail = T::ZERO;
    for (&x, &y) in a_chunks.remainder().iter().zip(b_chunks.remainder()) {
        tail = x.mul_add(y, tail);
    }
    // Pairwise reduction of the lanes.
    let mut width = LANES;
    while width > 1 {
        width /= 2;
        for l in 0..width {
            acc[l] = acc[l] + acc[l + width];
        }
    }
    acc[0] + tail
}
