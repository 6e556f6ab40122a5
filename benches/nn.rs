//! Benchmarks of the `nn` core at the paper's sizes (docs/algorithms.md#sac), single-threaded:
//!
//! - `policy_forward/batch_1`: one swing-up action per environment step (target <= 1 us);
//! - `policy_forward/batch_64`;
//! - (the SAC update itself is benchmarked on the real learner in `benches/sac.rs`);
//! - `gate_step/batch_8192`: forward, weighted BCE, backward and Adam of the 4-32-32-1 gate;
//! - `sgemm/*`: gemm alone, with throughput in FLOP/s ("elem/s" = 2 m n k / time), the peak to
//!   compare the network numbers against.
//!
//! Throughputs ("elem/s") are FLOP/s of the matrix products.

use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::sync::atomic::{AtomicUsize, Ordering};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand_distr::{Distribution, StandardNormal};
use ssac::nn::linalg::matmul_xwt;
use ssac::nn::{Activation, Adam, GradMode, Mlp, MlpWorkspace, bce_with_logits};
use ssac::rng::{Rng, seeded};

/// Counts allocations so the benchmark can show the hot path makes none.
struct CountingAlloc;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

const OBS_DIM: usize = 4;
const ACT_DIM: usize = 1;
const HIDDEN: usize = 32;

/// The fastest of `samples` timings of `inner` back-to-back calls, per call: on a shared
/// machine the minimum is the cost without preemption by other processes.
fn fastest_per_call(samples: usize, inner: usize, mut f: impl FnMut()) -> std::time::Duration {
    (0..samples)
        .map(|_| {
            let start = std::time::Instant::now();
            for _ in 0..inner {
                f();
            }
            start.elapsed() / inner as u32
        })
        .min()
        .unwrap_or_default()
}

fn normal_vec(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| StandardNormal.sample(rng)).collect()
}

fn policy_sizes() -> Vec<usize> {
    vec![OBS_DIM, HIDDEN, HIDDEN, HIDDEN, 2 * ACT_DIM]
}

fn bench_policy_forward(c: &mut Criterion) {
    let mut rng = seeded(1);
    let policy = Mlp::<f32>::new(&policy_sizes(), Activation::Relu, &mut rng);
    {
        // Where allocations come from: none in our code (batch 1 goes through gemm's
        // matrix-vector path, which allocates nothing), a few inside each packed gemm call.
        let mut ws = policy.workspace(1);
        let obs = normal_vec(&mut rng, OBS_DIM);
        policy.forward(&mut ws, &obs);
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        policy.forward(&mut ws, &obs);
        let in_forward = ALLOCATIONS.load(Ordering::Relaxed) - before;
        let (x, w) = (
            normal_vec(&mut rng, 128 * 32),
            normal_vec(&mut rng, 32 * 32),
        );
        let mut y = vec![0.0f32; 128 * 32];
        matmul_xwt(&x, &w, (128, 32, 32), &mut y, false); // first call: gemm's lazy set-up
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        matmul_xwt(&x, &w, (128, 32, 32), &mut y, false);
        let in_gemm = ALLOCATIONS.load(Ordering::Relaxed) - before;
        println!(
            "heap allocations: batch-1 policy forward {in_forward}, one 128x32x32 gemm {in_gemm}"
        );
    }
    let mut group = c.benchmark_group("policy_forward");
    for batch in [1usize, 64] {
        let mut ws = policy.workspace(batch);
        let obs = normal_vec(&mut rng, batch * OBS_DIM);
        let fastest = fastest_per_call(2000, 100, || {
            black_box(policy.forward(&mut ws, black_box(&obs))[0]);
        });
        println!("policy_forward/batch_{batch}: fastest of 2000 x 100: {fastest:.2?}");
        group.bench_function(format!("batch_{batch}"), |b| {
            b.iter(|| black_box(policy.forward(&mut ws, black_box(&obs))[0]))
        });
    }
    group.finish();
}

/// One network with its workspace and optimiser.
struct Trained {
    net: Mlp,
    ws: MlpWorkspace,
    adam: Adam,
}

impl Trained {
    fn new(sizes: &[usize], batch: usize, rng: &mut Rng) -> Self {
        let net = Mlp::new(sizes, Activation::Relu, rng);
        let ws = net.workspace(batch);
        let adam = Adam::new(net.n_params(), 1e-3);
        Self { net, ws, adam }
    }

    fn step(&mut self) {
        let (params, grads) = self.net.params_and_grads_mut();
        self.adam.step(params, grads);
    }
}

fn bench_gate_step(c: &mut Criterion) {
    const BATCH: usize = 8192;
    let mut rng = seeded(3);
    let mut gate = Trained::new(&[OBS_DIM, HIDDEN, HIDDEN, 1], BATCH, &mut rng);
    gate.adam.set_lr(1e-5);
    let obs = normal_vec(&mut rng, BATCH * OBS_DIM);
    let labels: Vec<f32> = obs
        .iter()
        .step_by(OBS_DIM)
        .map(|&x| if x > 0.5 { 1.0 } else { 0.0 })
        .collect();
    let mut grad = vec![0.0f32; BATCH];
    let mut step = || {
        let logits = gate.net.forward(&mut gate.ws, &obs);
        let loss = bce_with_logits(logits, &labels, 3.0, Some(&mut grad));
        gate.net
            .backward(&mut gate.ws, &grad, GradMode::Overwrite, None);
        gate.step();
        black_box(loss);
    };
    let fastest = fastest_per_call(200, 1, &mut step);
    println!("gate_step/batch_8192: fastest of 200: {fastest:.2?}");
    c.bench_function("gate_step/batch_8192", |b| b.iter(&mut step));
}

fn bench_sgemm(c: &mut Criterion) {
    let mut rng = seeded(4);
    let mut group = c.benchmark_group("sgemm");
    for (m, k, n) in [
        (256usize, 256usize, 256usize),
        (128, 32, 32),
        (8192, 32, 32),
    ] {
        let x = normal_vec(&mut rng, m * k);
        let w = normal_vec(&mut rng, n * k);
        let mut y = vec![0.0f32; m * n];
        let flops = 2 * m * n * k;
        let fastest = fastest_per_call(500, 1, || {
            matmul_xwt(black_box(&x), &w, (m, k, n), &mut y, false);
        });
        println!(
            "sgemm/{m}x{k}x{n}: fastest of 500: {fastest:.2?} ({:.1} GFLOP/s)",
            flops as f64 / fastest.as_secs_f64() * 1e-9
        );
        group.throughput(Throughput::Elements(flops as u64));
        group.bench_function(format!("{m}x{k}x{n}"), |b| {
            b.iter(|| {
                matmul_xwt(black_box(&x), &w, (m, k, n), &mut y, false);
                black_box(y[0])
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    // No plots: criterion's plotting backend needs system fonts the CI machine may lack.
    config = Criterion::default().without_plots();
    targets = bench_policy_forward, bench_gate_step, bench_sgemm
}
criterion_main!(benches);
