//! `ssac eval RUN_DIR` with evaluation-side overrides (`--set eval.*`, `env.*`,
//! `criterion.*`): applied to the evaluation, recorded in its eval.json, written only to
//! `--out DIR`, never into the run; every other override is refused, never ignored.

mod common;

use common::{fails_with, ok, path, read_json};

const SSAC_TINY: &[&str] = &[
    "train",
    "--algo",
    "ssac",
    "--seed",
    "3",
    "--steps",
    "12000",
    "--set",
    "ssac.gate.data_steps=10000",
    "--set",
    "ssac.gate.pretrain_epochs=10",
    "--set",
    "ssac.gate.test_states=200",
    "--set",
    "ssac.gate.update_every=1000",
    "--set",
    "ssac.sac.learning_starts=1000",
    "--set",
    "ssac.sac.replay_batch=256",
];

fn bytes(p: &std::path::Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn eval_overrides_apply_are_recorded_and_never_touch_the_run() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let run = tmp.path().join("run");
    let mut args = SSAC_TINY.to_vec();
    args.extend(["--out", path(&run)]);
    ok(&args);
    let files = ["eval.json", "config.toml", "balance_map.json", "run.json"];
    let before: Vec<Vec<u8>> = files.iter().map(|f| bytes(&run.join(f))).collect();
    let own = read_json(&run.join("eval.json"));

    // The held-out protocol from the command line: seed, number of states, map resolution.
    let held = tmp.path().join("held-out");
    ok(&[
        "--set",
        "eval.seed=777",
        "--set",
        "eval.episodes=37",
        "--set",
        "eval.map_points=13",
        "eval",
        path(&run),
        "--out",
        path(&held),
    ]);
    let e = read_json(&held.join("eval.json"));
    assert_eq!(e["eval_seed"], 777);
    assert_eq!(e["episodes"], 37);
    assert_eq!(e["returns"].as_array().map(Vec::len), Some(37));
    assert_eq!(e["map_points"], 13);
    let overrides: Vec<&str> = e["overrides"]
        .as_array()
        .expect("overrides recorded")
        .iter()
        .filter_map(|v| v.as_str())
        .collect();
    assert_eq!(
        overrides,
        ["eval.seed=777", "eval.episodes=37", "eval.map_points=13"]
    );
    let map = read_json(&held.join("balance_map.json"));
    assert_eq!(map["th1"].as_array().map(Vec::len), Some(13));
    assert_eq!(map["balanced"][0].as_array().map(Vec::len), Some(13));

    // A plant with a heavier second link: applied (the returns change), and the same as
    // `balance-map --run` on that plant (the nominal policy and LQR in both).
    let heavy = tmp.path().join("m2");
    ok(&[
        "--set",
        "env.m2=1.1",
        "eval",
        path(&run),
        "--out",
        path(&heavy),
    ]);
    let h = read_json(&heavy.join("eval.json"));
    assert_ne!(h["returns"], own["returns"], "env.m2 must change the plant");
    assert_eq!(h["eval_seed"], own["eval_seed"]);
    let bm = tmp.path().join("bm");
    ok(&[
        "--set",
        "env.m2=1.1",
        "balance-map",
        "--run",
        path(&run),
        "--out",
        path(&bm),
    ]);
    assert_eq!(
        read_json(&bm.join("balance_map.json"))["balanced"],
        read_json(&heavy.join("balance_map.json"))["balanced"]
    );
    let cfg = std::fs::read_to_string(heavy.join("config.toml")).expect("config.toml");
    assert!(cfg.contains("m2 = 1.1"), "the evaluation's config: {cfg}");

    // Without overrides, --out reproduces the run's own evaluation elsewhere.
    let again = tmp.path().join("again");
    ok(&["eval", path(&run), "--out", path(&again)]);
    let a = read_json(&again.join("eval.json"));
    assert_eq!(a["returns"], own["returns"]);
    assert_eq!(a["map_balanced_fraction"], own["map_balanced_fraction"]);

    // A criterion override changes what counts as balanced.
    let loose = tmp.path().join("loose");
    ok(&[
        "--set",
        "criterion.threshold=1000",
        "eval",
        path(&run),
        "--out",
        path(&loose),
    ]);
    let l = read_json(&loose.join("eval.json"));
    assert_eq!(l["criterion"]["threshold"], 1000.0);
    assert_eq!(
        l["map_balanced_fraction"], 1.0,
        "every state is within 1000 of the goal"
    );

    // Refused, never ignored.
    fails_with(&["--set", "env.m2=1.1", "eval", path(&run)], "--out DIR");
    let x = tmp.path().join("x");
    fails_with(
        &[
            "--set",
            "ssac.sac.gamma=0.9",
            "eval",
            path(&run),
            "--out",
            path(&x),
        ],
        "fixed by the trained run",
    );
    fails_with(
        &["--preset", "authors", "eval", path(&run), "--out", path(&x)],
        "--preset",
    );
    fails_with(
        &["--set", "env.m2=-1", "eval", path(&run), "--out", path(&x)],
        "env.m2",
    );
    fails_with(
        &[
            "--set",
            "eval.seed=1",
            "eval",
            path(&run),
            "--out",
            path(&run),
        ],
        "training run's directory",
    );
    assert!(!x.exists(), "a refused evaluation writes nothing");

    // The run's own files are unchanged by all of the above.
    for (f, b) in files.iter().zip(&before) {
        assert_eq!(&bytes(&run.join(f)), b, "{f} of the run changed");
    }
}
