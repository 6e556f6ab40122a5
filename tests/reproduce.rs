//! `ssac reproduce` end to end on the smoke budget: the table's contract, resumability
//! (finished runs are skipped), sharding and collecting.

mod common;

use common::{fails_with, path, read_json, ssac};

#[test]
fn quick_reproduce_writes_the_table_and_skips_finished_runs() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("t");
    let args = [
        "reproduce",
        "--quick",
        "--seeds",
        "1",
        "--algos",
        "ssac,sac,ppo",
        "--jobs",
        "2",
        "--out",
        path(&out),
    ];
    let first = ssac(&args);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let table = read_json(&out.join("table.json"));
    let rows = table.as_array().expect("a list of rows");
    let algos: Vec<&str> = rows.iter().filter_map(|r| r["algo"].as_str()).collect();
    assert_eq!(algos, ["ssac", "sac", "ppo", "energy", "lqr"]);
    for r in rows {
        for key in [
            "algo",
            "seeds",
            "mean_return",
            "std_return",
            "map_balanced_fraction",
        ] {
            assert!(r.get(key).is_some(), "row lacks {key}: {r}");
        }
    }
    assert_eq!(rows[0]["paper_mean"], 92.12);
    // The LQR row is the controller's own deterministic map: 321 of 1681 cells.
    assert_eq!(
        rows[4]["map_balanced_fraction"].as_f64(),
        Some(321.0 / 1681.0)
    );
    // A trained row aggregates its runs: with one seed, exactly that run's eval.json.
    for (row, algo) in rows.iter().zip(["ssac", "sac", "ppo"]) {
        let run = read_json(&out.join(format!("runs/{algo}/seed0/eval.json")));
        for key in ["mean_return", "map_balanced_fraction"] {
            assert_eq!(row[key].as_f64(), run[key].as_f64(), "{algo} {key}");
        }
        assert_eq!(row["seeds"], 1);
    }
    let md = std::fs::read_to_string(out.join("table.md")).expect("table.md");
    assert!(
        md.contains("| ssac | 1 |") && md.contains("92.12 ± 2.35"),
        "{md}"
    );
    for f in [
        "learning_curves.png",
        "learning_curves.svg",
        "balance_maps/ssac.png",
        "balance_maps/ssac_seed0.png",
        "ssac_trajectory.png",
        "runs/sac/seed0/eval.json",
        "config.toml",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }

    // The same command again trains nothing.
    let again = ssac(&args);
    assert!(again.status.success());
    let log = String::from_utf8_lossy(&again.stderr);
    assert_eq!(log.matches("done, skipped").count(), 3, "{log}");
    assert!(!log.contains("started"), "{log}");
}

#[test]
fn shards_partition_the_runs_and_collect_joins_them() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    for (dir, shard) in [(&a, "0/2"), (&b, "1/2")] {
        let out = ssac(&[
            "reproduce",
            "--quick",
            "--seeds",
            "2",
            "--algos",
            "sac",
            "--shard",
            shard,
            "--out",
            path(dir),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    assert!(a.join("runs/sac/seed0/eval.json").exists());
    assert!(
        !a.join("runs/sac/seed1").exists(),
        "seed 1 belongs to shard 1"
    );
    assert!(b.join("runs/sac/seed1/eval.json").exists());
    let all = tmp.path().join("all");
    let out = ssac(&[
        "reproduce",
        "--collect",
        path(&a),
        path(&b),
        "--out",
        path(&all),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The collected table says which configuration it was made under: the shards' own.
    let config = |dir: &std::path::Path| std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert_eq!(config(&all), config(&a));
    assert!(
        config(&all).contains("data_steps = 20000"),
        "the --quick settings"
    );
    let table = read_json(&all.join("table.json"));
    let sac = table
        .as_array()
        .and_then(|rows| rows.iter().find(|r| r["algo"] == "sac"))
        .expect("a sac row");
    assert_eq!(sac["seeds"], 2);
    // Outputs made under different configurations are not mixed into one table.
    let edited = config(&b).replace("data_steps = 20000", "data_steps = 30000");
    std::fs::write(b.join("config.toml"), edited).unwrap();
    let mixed = tmp.path().join("mixed");
    fails_with(
        &[
            "reproduce",
            "--collect",
            path(&a),
            path(&b),
            "--out",
            path(&mixed),
        ],
        "different configurations",
    );
    // Bad arguments, into a fresh --out (an --out made under another config is refused
    // before them: tests/faults.rs).
    let fresh = tmp.path().join("fresh");
    fails_with(
        &["reproduce", "--shard", "2/2", "--out", path(&fresh)],
        "--shard",
    );
    fails_with(
        &["reproduce", "--algos", "dqn", "--out", path(&fresh)],
        "unknown algorithm",
    );
}
