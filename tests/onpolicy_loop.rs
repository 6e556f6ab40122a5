//! The on-policy loop with the real PPO, A2C and TRPO on tiny Pendulum budgets: the same seed
//! gives the same run, a resumed run ends bitwise where an uninterrupted one does, and the
//! evaluation actor is the clipped mean after normalisation.

use ssac::algo::Actor;
use ssac::algo::a2c::{A2c, A2cConfig};
use ssac::algo::onpolicy::normalize::normalize_with;
use ssac::algo::onpolicy::{OnPolicyActor, train};
use ssac::algo::ppo::{Ppo, PpoConfig};
use ssac::algo::run::{Metrics, RunOptions, WALL_TIME, checkpoint_path};
use ssac::algo::trpo::{Trpo, TrpoConfig};
use ssac::env::{Pendulum, PendulumConfig};
use ssac::nn::TensorStore;
use ssac::rng;

fn options(dir: &std::path::Path, total_steps: usize) -> RunOptions {
    RunOptions {
        out: dir.to_path_buf(),
        seed: 3,
        total_steps,
        checkpoint_every: 1 << 40,
        jsonl: false,
        progress_json: false,
        progress_bar: false,
        tensorboard: false,
    }
}

// ---- determinism and resume, all three algorithms on tiny budgets ----

fn tiny_ppo() -> PpoConfig {
    PpoConfig {
        n_envs: 2,
        n_steps: 64,
        n_minibatches: 4,
        n_epochs: 2,
        normalize: true,
        ..PpoConfig::pendulum()
    }
}
fn tiny_a2c() -> A2cConfig {
    A2cConfig {
        n_envs: 3,
        n_steps: 5,
        ..A2cConfig::table1()
    }
}
fn tiny_trpo() -> TrpoConfig {
    TrpoConfig {
        n_envs: 2,
        n_steps: 64,
        vf_iters: 2,
        vf_batch_size: 32,
        normalize: true,
        ..TrpoConfig::table1()
    }
}

fn pendulums(n: usize) -> Vec<Pendulum> {
    (0..n)
        .map(|_| Pendulum::new(PendulumConfig::default()))
        .collect()
}

/// Trains algorithm `algo` (0 PPO, 1 A2C, 2 TRPO) for `total` steps (resuming if asked);
/// returns the metrics and the final checkpoint.
fn run(algo: usize, dir: &std::path::Path, total: usize, resume: bool) -> (Metrics, TensorStore) {
    let opts = options(dir, total);
    let mut init = rng::stream(opts.seed, "network-initialisation");
    let metrics = match algo {
        0 => {
            let c = tiny_ppo();
            let mut a = Ppo::new(3, 1, &c, &mut init);
            train(pendulums(c.n_envs), &mut a, &c.rollout(), &opts, resume)
        }
        1 => {
            let c = tiny_a2c();
            let mut a = A2c::new(3, 1, &c, &mut init);
            train(pendulums(c.n_envs), &mut a, &c.rollout(), &opts, resume)
        }
        _ => {
            let c = tiny_trpo();
            let mut a = Trpo::new(3, 1, &c, &mut init);
            train(pendulums(c.n_envs), &mut a, &c.rollout(), &opts, resume)
        }
    }
    .expect("trains");
    let store = TensorStore::load(checkpoint_path(dir)).expect("checkpoint");
    (metrics, store)
}

fn without_wall_time(m: &Metrics) -> Vec<Vec<f64>> {
    let w = m
        .columns
        .iter()
        .position(|c| c == WALL_TIME)
        .expect("wall time column");
    m.rows
        .iter()
        .map(|r| {
            r.iter()
                .enumerate()
                .filter(|(i, _)| *i != w)
                .map(|(_, &v)| v)
                .collect()
        })
        .collect()
}

fn same_rows(a: &Metrics, b: &Metrics) {
    assert_eq!(a.columns, b.columns);
    let (ra, rb) = (without_wall_time(a), without_wall_time(b));
    assert_eq!(ra.len(), rb.len());
    for (x, y) in ra.iter().zip(&rb) {
        // NaN (no update yet) equals NaN here.
        assert!(
            x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()),
            "{x:?} vs {y:?}"
        );
    }
}

/// Every tensor under `prefix`, as f64, whatever its stored type.
fn tensors(store: &TensorStore, prefix: &str) -> Vec<(String, Vec<f64>)> {
    store
        .names()
        .filter(|n| n.starts_with(prefix))
        .map(|name| {
            let shape = store.shape(name).expect("shape").to_vec();
            let values = if let Ok(v) = store.get::<f32>(name, &shape) {
                v.iter().map(|&x| x as f64).collect()
            } else if let Ok(v) = store.get::<u64>(name, &shape) {
                v.iter().map(|&x| x as f64).collect()
            } else {
                store.get::<f64>(name, &shape).expect("f32, u64 or f64")
            };
            (name.to_string(), values)
        })
        .collect()
}

fn same_tensors(a: &TensorStore, b: &TensorStore, prefix: &str) {
    let (x, y) = (tensors(a, prefix), tensors(b, prefix));
    assert!(!x.is_empty(), "no tensors under {prefix}");
    assert_eq!(x, y, "tensors under {prefix}");
}

#[test]
fn the_same_seed_gives_the_same_run() {
    for algo in 0..3 {
        let (d1, d2) = (
            tempfile::tempdir().expect("dir"),
            tempfile::tempdir().expect("dir"),
        );
        let (m1, s1) = run(algo, d1.path(), 900, false);
        let (m2, s2) = run(algo, d2.path(), 900, false);
        assert!(m1.rows.len() >= 2, "algo {algo}: some episodes finish");
        same_rows(&m1, &m2);
        let prefix = ["ppo.policy", "a2c.policy", "trpo.policy"][algo];
        same_tensors(&s1, &s2, prefix);
    }
}

#[test]
fn a_resumed_run_ends_where_an_uninterrupted_one_does() {
    for algo in 0..3 {
        let (d1, d2) = (
            tempfile::tempdir().expect("dir"),
            tempfile::tempdir().expect("dir"),
        );
        let (whole, s_whole) = run(algo, d1.path(), 1000, false);
        // Stopped after the first rollout past 450 steps (mid-episode), then resumed.
        run(algo, d2.path(), 450, false);
        let (resumed, s_resumed) = run(algo, d2.path(), 1000, true);
        same_rows(&whole, &resumed);
        let prefix = ["ppo.", "a2c.", "trpo."][algo];
        for p in [
            prefix,
            "normalizer.",
            "envs.",
            "loop.obs_norm",
            "loop.counters",
        ] {
            same_tensors(&s_whole, &s_resumed, p);
        }
    }
}

#[test]
fn the_evaluation_actor_is_the_clipped_mean_after_normalisation() {
    let dir = tempfile::tempdir().expect("dir");
    let (_, store) = run(0, dir.path(), 300, false);
    let mut actor = OnPolicyActor::from_store(&store, "ppo", 3).expect("actor");
    let (mean, var) = actor.obs_norm.clone().expect("tiny_ppo normalises");
    let obs = [0.3f32, -0.9, 4.0, 1.0, 0.0, -7.0];
    let mut got = [0.0f32; 2];
    actor.actions(&obs, &mut got);
    let mut x = [0.0f32; 6];
    normalize_with(&mean, &var, &obs, &mut x);
    let mut ws = actor.pi.workspace(2);
    let mu = actor.pi.forward(&mut ws, &x).to_vec();
    for k in 0..2 {
        assert_eq!(got[k], mu[k].clamp(-1.0, 1.0));
    }
    let mut model = TensorStore::new();
    actor.save_model(&mut model, "policy");
    assert!(model.contains("policy.obs_mean") && model.contains("policy.obs_var"));
    assert!(model.contains("policy.0.weight") && model.contains("policy.log_std"));
}
