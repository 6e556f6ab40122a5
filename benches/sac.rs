//! One SAC update of the real learner ([`SacLearner::update`]) at the paper's sizes (SPEC §4:
//! policy 4-32-32-32-2, V 4-32-32-32-1, Q1/Q2 5-32-32-32-1, minibatch 128): targets, one
//! minibatch each for Q1 and Q2, V and the policy (through Q1 into the action), and the Polyak
//! update of V̄. Target on this machine class, one thread: <= 200 µs (PyTorch: 3.4–4.4 ms).
//! Also Table I's SAC (SB2 settings: [64, 64], batch 64, auto α), one update per env step.
//!
//! Besides criterion's estimate (contended on a shared machine), it prints the fastest of many
//! single updates and the FLOP/s of the matrix products, to compare with `benches/nn.rs`'s
//! sgemm peak.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::Rng as _;
use ssac::algo::offpolicy::buffer::{Batch, ReplayBuffer};
use ssac::algo::sac::{SacConfig, SacLearner};
use ssac::rng::seeded;

fn filled_buffer(n: usize) -> ReplayBuffer {
    let mut rng = seeded(1);
    let mut b = ReplayBuffer::new(4, 1, n);
    for _ in 0..n {
        let o: [f32; 4] = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
        let p: [f32; 4] = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
        b.push(
            &o,
            &[rng.random_range(-1.0..1.0)],
            rng.random_range(-2.0..2.0),
            &p,
            false,
            false,
        );
    }
    b
}

/// Multiply-adds per sample of one forward through `sizes`.
fn macs(sizes: &[usize]) -> usize {
    sizes.windows(2).map(|w| w[0] * w[1]).sum()
}

/// FLOPs of the matrix products of one update with a V network: a backward with parameter
/// gradients costs a forward for dW plus one for dX (layer 0's dX is skipped).
fn update_flops(hidden: &[usize], batch: usize) -> usize {
    let net = |i: usize, o: usize| {
        let mut s = vec![i];
        s.extend(hidden);
        s.push(o);
        s
    };
    let (pi, v, q) = (net(4, 2), net(4, 1), net(5, 1));
    let bwd = |s: &[usize]| 2 * macs(s) - s[0] * s[1];
    let targets = macs(&v) + macs(&pi) + 2 * macs(&q);
    let q_step = 2 * (macs(&q) + bwd(&q));
    let v_step = macs(&v) + bwd(&v);
    // The policy step: forward, Q1 forward, Q1's input gradient (a full backward of dX), then
    // the policy's backward.
    let pi_step = macs(&pi) + macs(&q) + macs(&q) + bwd(&pi);
    2 * batch * (targets + q_step + v_step + pi_step)
}

fn fastest(samples: usize, mut f: impl FnMut()) -> std::time::Duration {
    (0..samples)
        .map(|_| {
            let t = std::time::Instant::now();
            f();
            t.elapsed()
        })
        .min()
        .unwrap_or_default()
}

fn bench(c: &mut Criterion, name: &str, cfg: SacConfig) {
    let buffer = filled_buffer(10_000);
    let mut rng = seeded(2);
    let mut learner = SacLearner::new(4, 1, &cfg, &mut rng);
    let mut batch = Batch::new(4, 1, cfg.replay_batch);
    buffer.sample_into(&mut rng, cfg.replay_batch, &mut batch);
    learner.update(&batch, &mut rng);
    let flops = update_flops(&cfg.hidden, cfg.batch_size);
    let best = fastest(2000, || learner.update(&batch, &mut rng));
    println!(
        "{name}: {:.2} MFLOP of matrix products; fastest of 2000: {:.1} us ({:.1} GFLOP/s)",
        flops as f64 * 1e-6,
        best.as_secs_f64() * 1e6,
        flops as f64 / best.as_secs_f64() * 1e-9
    );
    let mut group = c.benchmark_group("sac_update");
    group.throughput(Throughput::Elements(flops as u64));
    group.bench_function(name, |b| {
        b.iter(|| learner.update(black_box(&batch), &mut rng))
    });
    group.finish();
}

fn sac_update(c: &mut Criterion) {
    let paper = SacConfig {
        replay_batch: 128,
        ..SacConfig::paper()
    };
    bench(c, "paper_batch_128", paper);
    bench(c, "table1_sac_batch_64", SacConfig::table1());
}

criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = sac_update
}
criterion_main!(benches);
