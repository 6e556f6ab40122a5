//! Benchmarks of the `nn` core at the paper's sizes (SPEC §4), single-threaded:
//!
//! - `policy_forward/batch_1`: one swing-up action per environment step (target <= 1 us);
//! - `policy_forward/batch_64`;
//! - `sac_update/batch_128`: one minibatch of Q1, Q2, V and policy updates (forward, backward,
//!   Adam; the policy loss backpropagated through Q1 into the action) plus the Polyak update of
//!   V's target (target <= 200 us);
//! - `gate_step/batch_8192`: forward, weighted BCE, backward and Adam of the 4-32-32-1 gate;
//! - `sgemm/*`: gemm alone, with throughput in FLOP/s ("elem/s" = 2 m n k / time), the peak to
//!   compare the network numbers against.
//!
//! The SAC update also prints its FLOP count, the fastest of 2000 single updates (the machine
//! is shared; the minimum is the cost without preemption) and the heap allocations it makes.
//! Throughputs ("elem/s") are FLOP/s of the matrix products.

use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::sync::atomic::{AtomicUsize, Ordering};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand_distr::{Distribution, StandardNormal};
use ssac::nn::linalg::matmul_xwt;
use ssac::nn::{
    Activation, Adam, GradMode, Mlp, MlpWorkspace, SquashedGaussian, bce_with_logits, mse,
};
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

/// The paper's SAC networks and one minibatch of replay data.
struct SacBench {
    policy: Trained,
    head: SquashedGaussian,
    v: Trained,
    v_target: Mlp,
    v_target_ws: MlpWorkspace,
    q1: Trained,
    q2: Trained,
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    eps: Vec<f32>,
    // Scratch, preallocated like an algorithm's would be.
    q_input: Vec<f32>,
    target: Vec<f32>,
    q1_value: Vec<f32>,
    grad_out: Vec<f32>,
    grad_q_input: Vec<f32>,
    grad_action: Vec<f32>,
    grad_log_prob: Vec<f32>,
    grad_head: Vec<f32>,
}

const GAMMA: f32 = 0.95;
const ALPHA: f32 = 0.05;
const POLYAK: f32 = 0.995;

impl SacBench {
    fn new(batch: usize) -> Self {
        let mut rng = seeded(2);
        let value_sizes = [OBS_DIM, HIDDEN, HIDDEN, HIDDEN, 1];
        let q_sizes = [OBS_DIM + ACT_DIM, HIDDEN, HIDDEN, HIDDEN, 1];
        let v = Trained::new(&value_sizes, batch, &mut rng);
        let mut v_target = Mlp::zeros(&value_sizes, Activation::Relu);
        v_target.copy_params_from(&v.net);
        let v_target_ws = v_target.workspace(batch);
        Self {
            policy: Trained::new(&policy_sizes(), batch, &mut rng),
            head: SquashedGaussian::new(ACT_DIM, batch),
            v,
            v_target,
            v_target_ws,
            q1: Trained::new(&q_sizes, batch, &mut rng),
            q2: Trained::new(&q_sizes, batch, &mut rng),
            obs: normal_vec(&mut rng, batch * OBS_DIM),
            action: normal_vec(&mut rng, batch * ACT_DIM),
            reward: normal_vec(&mut rng, batch),
            next_obs: normal_vec(&mut rng, batch * OBS_DIM),
            eps: normal_vec(&mut rng, batch * ACT_DIM),
            q_input: vec![0.0; batch * (OBS_DIM + ACT_DIM)],
            target: vec![0.0; batch],
            q1_value: vec![0.0; batch],
            grad_out: vec![0.0; batch],
            grad_q_input: vec![0.0; batch * (OBS_DIM + ACT_DIM)],
            grad_action: vec![0.0; batch * ACT_DIM],
            grad_log_prob: vec![0.0; batch],
            grad_head: vec![0.0; batch * 2 * ACT_DIM],
        }
    }

    fn fill_q_input(q_input: &mut [f32], obs: &[f32], action: &[f32]) {
        let rows = q_input.chunks_exact_mut(OBS_DIM + ACT_DIM);
        for ((row, s), a) in rows
            .zip(obs.chunks_exact(OBS_DIM))
            .zip(action.chunks_exact(ACT_DIM))
        {
            row[..OBS_DIM].copy_from_slice(s);
            row[OBS_DIM..].copy_from_slice(a);
        }
    }

    /// Samples `a ~ pi(.|obs)` into `self.action`-like scratch and fills `q_input` with it.
    fn sample_policy(&mut self) {
        let head_out = self.policy.net.forward(&mut self.policy.ws, &self.obs);
        let (action, _) = self.head.forward(head_out, &self.eps);
        Self::fill_q_input(&mut self.q_input, &self.obs, action);
    }

    fn update(&mut self) {
        let batch = self.reward.len();
        // Q1, Q2 regress r + gamma V_target(s').
        let v_next = self.v_target.forward(&mut self.v_target_ws, &self.next_obs);
        for ((y, &r), &v) in self.target.iter_mut().zip(&self.reward).zip(v_next) {
            *y = r + GAMMA * v;
        }
        Self::fill_q_input(&mut self.q_input, &self.obs, &self.action);
        for q in [&mut self.q1, &mut self.q2] {
            let pred = q.net.forward(&mut q.ws, &self.q_input);
            mse(pred, &self.target, Some(&mut self.grad_out));
            q.net
                .backward(&mut q.ws, &self.grad_out, GradMode::Overwrite, None);
            q.step();
        }

        // V regresses min(Q1, Q2)(s, a~) - alpha log pi(a~|s).
        self.sample_policy();
        let q1 = self.q1.net.forward(&mut self.q1.ws, &self.q_input);
        self.q1_value.copy_from_slice(q1);
        let q2 = self.q2.net.forward(&mut self.q2.ws, &self.q_input);
        for (((y, &q1), &q2), &logp) in self
            .target
            .iter_mut()
            .zip(&self.q1_value)
            .zip(q2)
            .zip(self.head.log_prob())
        {
            *y = q1.min(q2) - ALPHA * logp;
        }
        let pred = self.v.net.forward(&mut self.v.ws, &self.obs);
        mse(pred, &self.target, Some(&mut self.grad_out));
        self.v
            .net
            .backward(&mut self.v.ws, &self.grad_out, GradMode::Overwrite, None);
        self.v.step();

        // The policy minimises mean(alpha log pi(a~|s) - Q1(s, a~)), through Q1 into a~.
        self.sample_policy();
        self.q1.net.forward(&mut self.q1.ws, &self.q_input);
        self.grad_out.fill(-1.0 / batch as f32);
        self.q1
            .net
            .backward_input(&mut self.q1.ws, &self.grad_out, &mut self.grad_q_input);
        let rows = self.grad_q_input.chunks_exact(OBS_DIM + ACT_DIM);
        for (g_a, row) in self.grad_action.chunks_exact_mut(ACT_DIM).zip(rows) {
            g_a.copy_from_slice(&row[OBS_DIM..]);
        }
        self.grad_log_prob.fill(ALPHA / batch as f32);
        self.head
            .backward(&self.grad_action, &self.grad_log_prob, &mut self.grad_head);
        self.policy.net.backward(
            &mut self.policy.ws,
            &self.grad_head,
            GradMode::Overwrite,
            None,
        );
        self.policy.step();

        self.v_target.polyak_update(&self.v.net, POLYAK);
    }
}

/// Multiply-adds per sample of one forward through `sizes`.
fn forward_macs(sizes: &[usize]) -> usize {
    sizes.windows(2).map(|w| w[0] * w[1]).sum()
}

/// FLOPs of the matrix products in one `SacBench::update` at `batch`: a backward with
/// parameter gradients costs one forward for `dW` plus one for `dX` (minus layer 0's, which is
/// not needed unless the input gradient is asked for).
fn sac_update_flops(batch: usize) -> usize {
    let policy = policy_sizes();
    let v = [OBS_DIM, HIDDEN, HIDDEN, HIDDEN, 1];
    let q = [OBS_DIM + ACT_DIM, HIDDEN, HIDDEN, HIDDEN, 1];
    let fwd = |s: &[usize]| forward_macs(s);
    let first = |s: &[usize]| s[0] * s[1];
    let bwd = |s: &[usize]| 2 * fwd(s) - first(s);
    let q_update = fwd(&v) + 2 * (fwd(&q) + bwd(&q));
    let v_update = fwd(&policy) + 2 * fwd(&q) + fwd(&v) + bwd(&v);
    let policy_update = fwd(&policy) + 2 * fwd(&q) + bwd(&policy);
    2 * batch * (q_update + v_update + policy_update)
}

fn bench_sac_update(c: &mut Criterion) {
    const BATCH: usize = 128;
    let mut sac = SacBench::new(BATCH);
    sac.update(); // warm up (first calls may initialise lazily)
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    sac.update();
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
    // The non-gemm parts of the update alone: squashed Gaussian, losses, Adam, Polyak.
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    sac.head.forward(sac.policy.ws.output(), &sac.eps);
    sac.head
        .backward(&sac.grad_action, &sac.grad_log_prob, &mut sac.grad_head);
    mse(&sac.q1_value, &sac.target, Some(&mut sac.grad_out));
    sac.policy.step();
    sac.v_target.polyak_update(&sac.v.net, POLYAK);
    let outside_gemm = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert_eq!(outside_gemm, 0, "the non-gemm hot path allocated");
    // The machine is shared: the fastest of many single updates shows the cost without
    // preemption by other processes, next to criterion's (contended) estimate.
    let fastest = fastest_per_call(2000, 1, || sac.update());
    let flops = sac_update_flops(BATCH);
    println!(
        "sac_update/batch_128: {:.2} MFLOP of matrix products; fastest of 2000: {:.1} us ({:.1} GFLOP/s); heap allocations per update: {allocations} (all inside gemm)",
        flops as f64 * 1e-6,
        fastest.as_secs_f64() * 1e6,
        flops as f64 / fastest.as_secs_f64() * 1e-9,
    );
    let mut group = c.benchmark_group("sac_update");
    group.throughput(Throughput::Elements(flops as u64));
    group.bench_function("batch_128", |b| b.iter(|| sac.update()));
    group.finish();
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
    targets = bench_policy_forward, bench_sac_update, bench_gate_step, bench_sgemm
}
criterion_main!(benches);
