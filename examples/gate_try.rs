use ssac::algo::gate::*;
use ssac::config::Config;
use ssac::control::Lqr;
fn main() {
    let c = Config::default();
    let lqr = Lqr::design(&c.env, &c.lqr).unwrap().feedback();
    let g = GateConfig::default();
    let t = std::time::Instant::now();
    let mut rng = ssac::rng::seeded(1);
    let data = generate(&g, &c.env, lqr, &c.criterion, g.data_steps, &mut rng);
    println!(
        "data {} pos {} in {:?}",
        data.len(),
        data.positives(),
        t.elapsed()
    );
    let test = test_set(&g, &c.env, lqr, &c.criterion, 1);
    println!("test {} pos {}", test.len(), test.positives());
    for (bs, epochs, lr, w) in [
        (256, 50, 1e-2, 0.01),
        (256, 200, 1e-2, 0.01),
        (128, 200, 3e-3, 0.01),
        (256, 500, 3e-3, 0.01),
        (64, 200, 1e-3, 0.01),
        (256, 200, 1e-2, 0.03),
    ] {
        let g2 = GateConfig {
            batch_size: bs,
            ..g.clone()
        };
        let mut gate = Gate::new(&g2, &mut ssac::rng::seeded(2));
        let t = std::time::Instant::now();
        let fit = gate.fit(&data, epochs, lr, class_weight(&data, w), &mut rng);
        let q = quality(&mut gate, &test, 0.9);
        let q5 = quality(&mut gate, &test, 0.5);
        println!(
            "bs {bs} epochs {epochs} lr {lr} w {w}: loss {:.4} {:?} | p {:.3} r {:.3} | @0.5 p {:.3} r {:.3}",
            fit.loss,
            t.elapsed(),
            q.precision,
            q.recall,
            q5.precision,
            q5.recall
        );
    }
}
