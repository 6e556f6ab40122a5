//! The RealAIGym plant (DFKI coordinates: q1 from hanging down, inertias about the joints) and
//! the generic pivot chain's `acrobot-realaigym` / `pendubot-realaigym` (0 = upright, inertias
//! about the centres of mass) are one robot: under q1 = q1_DFKI − π their derivatives agree.

use rand::Rng as _;
use ssac::env::chain::MAX_STATE;
use ssac::env::system::builtin;
use ssac::realaigym::{DfkiParams, Plant, System};

#[test]
fn dfki_plant_and_chain_systems_agree_under_the_mapping() {
    for (name, robot) in [
        ("acrobot-realaigym", System::Acrobot),
        ("pendubot-realaigym", System::Pendubot),
    ] {
        let sys = builtin(name).expect("built-in system");
        let chain = sys.chain();
        let plant = Plant::new(DfkiParams::leaderboard(robot), robot.actuation());
        let mut rng = ssac::rng::stream(11, name);
        let mut worst = 0.0f64;
        for _ in 0..2000 {
            let x: [f64; 4] = [
                rng.random_range(-7.0..7.0),
                rng.random_range(-7.0..7.0),
                rng.random_range(-10.0..10.0),
                rng.random_range(-10.0..10.0),
            ];
            let u = rng.random_range(-6.0..6.0);
            let mut tau = [0.0; 2];
            tau[robot.actuated()] = u;
            let dfki = plant.derivative(&x, &tau);
            let mut s = [0.0; MAX_STATE];
            s[..4].copy_from_slice(&[x[0] - std::f64::consts::PI, x[1], x[2], x[3]]);
            let ours = chain.derivative(&s, u);
            for i in 0..4 {
                let err = (ours[i] - dfki[i]).abs() / (1.0 + dfki[i].abs());
                worst = worst.max(err);
            }
        }
        assert!(worst < 1e-12, "{name}: worst relative difference {worst:e}");
    }
}
