use ssac::control::energy::{self, EnergyConfig};
use ssac::control::{Lqr, LqrConfig};
use ssac::env::AcrobotConfig;
use ssac::eval::{Criterion, EvalConfig};

#[test]
#[ignore]
fn explore() {
    let env = AcrobotConfig::default();
    let lqr = Lqr::design(&env, &LqrConfig::default()).unwrap();
    let eval = EvalConfig::default();
    let crit = Criterion::default();
    let args: Vec<f64> = std::env::var("CFG")
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    let cfg = EnergyConfig {
        kp: args[0],
        kd: args[1],
        alpha: args[2],
        ke: args[3],
        lookahead: args[4],
        handover: args[5],
        release: args[6],
    };
    let t = std::time::Instant::now();
    let s = energy::score(&lqr, &env, &eval, &crit, &cfg);
    println!("{s:?} {:?}", t.elapsed());
}

#[test]
#[ignore]
fn explore_signs() {
    use rand::Rng as _;
    let env = AcrobotConfig::default();
    let lqr = Lqr::design(&env, &LqrConfig::default()).unwrap();
    let eval = EvalConfig::default();
    let crit = Criterion::default();
    let mut rng = ssac::rng::seeded(1);
    let mut res = vec![];
    let n: usize = std::env::var("N").unwrap().parse().unwrap();
    for _ in 0..n {
        let lu = |rng: &mut ssac::rng::Rng, lo: f64, hi: f64| {
            rng.random_range(f64::ln(lo)..f64::ln(hi)).exp()
        };
        let sa = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let se = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let on_a = rng.random_bool(0.5);
        let on_e = rng.random_bool(0.5);
        let h = lu(&mut rng, 10.0, 1e5);
        let cfg = EnergyConfig {
            kp: lu(&mut rng, 1.0, 200.0),
            kd: lu(&mut rng, 0.1, 40.0),
            alpha: if on_a {
                sa * lu(&mut rng, 0.05, 3.0)
            } else {
                0.0
            },
            ke: if on_e {
                se * lu(&mut rng, 0.001, 5.0)
            } else {
                0.0
            },
            lookahead: if rng.random_bool(0.5) {
                0.0
            } else {
                lu(&mut rng, 0.01, 0.2)
            },
            handover: h,
            release: h * lu(&mut rng, 1.0, 100.0),
        };
        let s = energy::score(&lqr, &env, &eval, &crit, &cfg);
        res.push((s.map_fraction, cfg));
    }
    res.sort_by(|a, b| b.0.total_cmp(&a.0));
    for (f, c) in res.iter().take(25) {
        println!("{f:.4} {c:?}");
    }
}

#[test]
#[ignore]
fn tune_run() {
    let env = AcrobotConfig::default();
    let lqr = Lqr::design(&env, &LqrConfig::default()).unwrap();
    let eval = EvalConfig::default();
    let crit = Criterion::default();
    let samples: usize = std::env::var("SAMPLES").unwrap().parse().unwrap();
    let refine: usize = std::env::var("REFINE").unwrap().parse().unwrap();
    let seed: u64 = std::env::var("SEED")
        .map(|s| s.parse().unwrap())
        .unwrap_or(1995);
    let t = energy::TuneConfig {
        seed,
        samples,
        refine,
        start: EnergyConfig::default(),
    };
    let r = energy::tune(&lqr, &env, &eval, &crit, &t, |i, c, s, best| {
        if best {
            println!("{i}: {s:?}\n    {c:?}");
        }
    });
    println!("BEST {:?}\n{:?}", r.best, r.score);
}
