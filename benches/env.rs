//! Agent steps per second of the acrobot on one core: the scalar environment (one `f64`
//! acrobot) and the batched one (many acrobots, four per SIMD register). One agent step is 20
//! Euler substeps. Reported per agent step; the batched figures are per environment.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use ssac::env::{Acrobot, AcrobotBatch, AcrobotConfig, GOAL, StepResult};
use ssac::env::{Command, LinearFeedback};
use ssac::rng::seeded;

const PAPER_K: [f64; 4] = [-1649.86567367, -460.15780461, -716.07110032, -278.15312267];

fn inits(n: usize) -> Vec<[f64; 4]> {
    let config = AcrobotConfig::default();
    let mut rng = seeded(0);
    (0..n)
        .map(|_| config.sample_initial_state(&mut rng))
        .collect()
}

fn scalar(c: &mut Criterion) {
    let mut group = c.benchmark_group("acrobot_scalar");
    group.throughput(Throughput::Elements(1));
    let init = inits(1)[0];
    let law = LinearFeedback {
        gain: PAPER_K,
        goal: GOAL,
    };
    for (name, command) in [
        ("hold", Command::Hold(7.5)),
        ("lqr", Command::Feedback(law)),
    ] {
        let mut env = Acrobot::new(AcrobotConfig::default());
        env.reset_to(init);
        group.bench_function(name, |b| {
            b.iter(|| {
                // Restart before the state runs off (keeps the work per step representative).
                if env.steps() == 50 {
                    env.reset_to(init);
                }
                black_box(env.step(black_box(command)))
            })
        });
    }
    group.finish();
}

fn batched(c: &mut Criterion) {
    let mut group = c.benchmark_group("acrobot_batched");
    let law = LinearFeedback {
        gain: PAPER_K,
        goal: GOAL,
    };
    for n in [64usize, 1024] {
        group.throughput(Throughput::Elements(n as u64));
        let starts = inits(n);
        for (name, command) in [
            ("hold", Command::Hold(7.5)),
            ("lqr", Command::Feedback(law)),
        ] {
            let mut env = AcrobotBatch::new(AcrobotConfig::default(), n);
            env.reset_to(&starts);
            let commands = vec![command; n];
            let mut out = vec![
                StepResult {
                    obs: [0.0; 4],
                    reward: 0.0,
                    torque: 0.0,
                    truncated: false,
                };
                n
            ];
            group.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| {
                    if env.steps() == 50 {
                        env.reset_to(&starts);
                    }
                    env.step(black_box(&commands), &mut out);
                    black_box(&out);
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, scalar, batched);
criterion_main!(benches);
