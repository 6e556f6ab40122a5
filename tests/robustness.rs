//! `ssac robustness` through the binary: the files and keys it writes, seeded reproducibility,
//! and what it refuses.

mod common;

use common::{fails_with, ok, path, read_json};

fn run(out: &std::path::Path) -> String {
    ok(&[
        "--set",
        "eval.episodes=20",
        "--set",
        "eval.map_points=11",
        "robustness",
        "--controller",
        "energy",
        "--families",
        "torque_noise,delay,model:m2",
        "--seeds",
        "2",
        "--out",
        path(out),
    ])
}

#[test]
fn curves_maps_and_table_are_written_and_reproducible() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let text = run(&a);
    assert!(text.contains("energy torque_noise: 0: 100%"), "{text}");
    run(&b);
    let ja = std::fs::read(a.join("robustness.json")).expect("json");
    assert_eq!(ja, std::fs::read(b.join("robustness.json")).expect("json"));
    let v = read_json(&a.join("robustness.json"));
    assert_eq!(v["policy"], "energy");
    assert_eq!(v["episodes"], 20);
    let families = v["families"].as_array().expect("families");
    let names: Vec<&str> = families
        .iter()
        .map(|f| f["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["torque_noise", "delay", "model:m2"]);
    for f in families {
        let levels = f["levels"].as_array().unwrap().len();
        let success = f["success"].as_array().unwrap();
        assert_eq!(success.len(), levels);
        assert!(
            success
                .iter()
                .all(|s| (0.0..=1.0).contains(&s.as_f64().unwrap()))
        );
        // Stochastic families run once per seed, deterministic ones once.
        let seeds = f["seeds"].as_array().unwrap().len();
        assert_eq!(seeds, if f["name"] == "torque_noise" { 2 } else { 1 });
        assert_eq!(f["success_per_seed"].as_array().unwrap().len(), seeds);
    }
    // No perturbation: the nominal success (the energy controller balances every state).
    assert_eq!(families[0]["success"][0], 1.0);
    assert_eq!(families[1]["success"][0], 1.0);
    assert_eq!(v["maps"].as_array().unwrap().len(), 3);
    for stem in [
        "robustness_torque_noise",
        "robustness_delay",
        "robustness_model_m2",
    ] {
        assert!(a.join(format!("{stem}.png")).exists() && a.join(format!("{stem}.svg")).exists());
    }
    assert!(a.join("maps/model_m2.json").exists() && a.join("maps/delay.png").exists());
    assert!(a.join("table.md").exists() && a.join("config.toml").exists());

    // Side by side: one figure per family with a line per output, one table.
    let c = tmp.path().join("both");
    let text = ok(&[
        "robustness",
        "--compare",
        path(&a),
        path(&b),
        "--out",
        path(&c),
    ]);
    assert!(text.contains("2 controllers, 3 families"), "{text}");
    let table = std::fs::read_to_string(c.join("table.md")).expect("table");
    assert!(
        table.contains("| family | level | energy | energy |"),
        "{table}"
    );
    assert!(table.contains("| delay | 0 | 100% | 100% |"), "{table}");
    assert!(c.join("robustness_model_m2.png").exists());
}

#[test]
fn unknown_families_other_systems_and_run_directories_are_refused() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let o = tmp.path().join("x");
    let o = path(&o);
    fails_with(
        &[
            "robustness",
            "--controller",
            "lqr",
            "--families",
            "wind",
            "--out",
            o,
        ],
        "unknown family `wind`",
    );
    fails_with(
        &[
            "robustness",
            "--controller",
            "energy",
            "--env",
            "cartpole",
            "--out",
            o,
        ],
        "lqr or zero",
    );
    fails_with(
        &[
            "robustness",
            "--controller",
            "lqr",
            "--env",
            "nosuch",
            "--out",
            o,
        ],
        "unknown system",
    );
    fails_with(
        &[
            "robustness",
            "--controller",
            "lqr",
            "--seeds",
            "0",
            "--out",
            o,
        ],
        "--seeds 0",
    );
}

#[test]
fn a_chain_system_is_judged_on_its_balance_map() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("cp");
    let text = ok(&[
        "--set",
        "eval.map_points=9",
        "robustness",
        "--env",
        "cartpole",
        "--controller",
        "lqr",
        "--families",
        "model:m_cart,torque_noise",
        "--seeds",
        "2",
        "--out",
        path(&out),
    ]);
    assert!(text.contains("lqr on cartpole model:m_cart"), "{text}");
    let v = read_json(&out.join("robustness.json"));
    assert_eq!(
        (v["system"].as_str(), v["episodes"].as_u64()),
        (Some("cartpole"), Some(81))
    );
    // Level 0 is the plain balance map of the same grid.
    let map_dir = tmp.path().join("map");
    ok(&[
        "--set",
        "eval.map_points=9",
        "balance-map",
        "--env",
        "cartpole",
        "--controller",
        "lqr",
        "--out",
        path(&map_dir),
    ]);
    let map = read_json(&map_dir.join("balance_map.json"));
    let noise = &v["families"][1];
    assert_eq!(noise["name"], "torque_noise");
    assert_eq!(noise["success"][0].as_f64(), map["fraction"].as_f64());
    assert!(out.join("system.toml").exists() && out.join("robustness_model_m_cart.png").exists());
}
