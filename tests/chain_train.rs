//! Training on the chain systems (`ssac train --env NAME|FILE.toml`): SSAC with the system's
//! own LQR and gate, every other algorithm through the same `Env`, the run directory's
//! contract (`system.toml`, `eval.json` over the reset distribution and the balance-map slice,
//! `model.safetensors`), determinism, `ssac eval RUN_DIR`, and clear errors.

mod common;

use std::path::Path;

use common::{SSAC_CHAIN_SMALL, eval_json, metrics_without_wall_time, ok, path, ssac};
use serde_json::Value;

fn train(dir: &Path, seed: &str, extra: &[&str]) -> String {
    let mut args = vec!["train", "--seed", seed, "--out", path(dir)];
    args.extend_from_slice(extra);
    ok(&args)
}

/// `ssac eval RUN --out again` gives the return and T(s) fractions training's own evaluation
/// wrote.
fn reevaluates_exactly(run: &Path, again: &Path) {
    ok(&["eval", path(run), "--out", path(again)]);
    let (trained, e2) = (eval_json(run), eval_json(again));
    for key in [
        "mean_return",
        "eval_balanced_fraction",
        "map_balanced_fraction",
    ] {
        assert_eq!(e2[key], trained[key], "{key}");
    }
}

fn fraction(v: &Value, key: &str) -> f64 {
    let x = v[key].as_f64().unwrap_or_else(|| panic!("{key} in {v}"));
    assert!((0.0..=1.0).contains(&x), "{key} = {x}");
    x
}

#[test]
fn ssac_trains_on_the_cartpole_with_its_own_lqr_and_gate() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let out = train(&a, "3", SSAC_CHAIN_SMALL);
    assert!(out.contains("gate: 100 labelled LQR rollouts"), "{out}");
    assert!(out.contains("ssac seed 3 on cartpole"), "{out}");
    for f in [
        "run.json",
        "config.toml",
        "system.toml",
        "checkpoint.safetensors",
        "model.safetensors",
        "metrics.csv",
        "gate.json",
        "gate_map_before_slice.png",
        "gate_map_after_slice.json",
        "balance_map.json",
        "balance_map.png",
        "learning_curve.png",
        "eval.json",
    ] {
        assert!(a.join(f).exists(), "{f} missing");
    }
    let run: Value = common::read_json(&a.join("run.json"));
    assert_eq!(run["env"], "cartpole");
    let eval = eval_json(&a);
    assert_eq!(eval["system"], "cartpole");
    assert_eq!(eval["algo"], "ssac");
    assert_eq!(eval["seed"], 3);
    assert_eq!(eval["env_steps"], 40_000);
    assert_eq!(eval["partial"], false);
    assert_eq!(eval["episodes"], 100);
    assert_eq!(eval["map_points"], 41);
    assert_eq!(eval["returns"].as_array().map(Vec::len), Some(100));
    assert_eq!(eval["map_axes"], serde_json::json!(["x", "phi1"]));
    for key in [
        "eval_balanced_fraction",
        "wide_reset_balanced_fraction",
        "map_balanced_fraction",
    ] {
        fraction(&eval, key);
    }
    // The gate saw the cart-pole's 4 observations and its LQR labelled them: the pre-trained
    // gate hands over somewhere (the LQR balances about 57% of the sampled states).
    let gate: Value = common::read_json(&a.join("gate.json"));
    assert_eq!(gate["rollouts"], 100);
    let positives = gate["positives"].as_u64().expect("positives");
    assert!(
        (20..=90).contains(&positives),
        "{positives} of 100 balanced"
    );
    // The same seed gives the same run.
    train(&b, "3", SSAC_CHAIN_SMALL);
    assert_eq!(metrics_without_wall_time(&a), metrics_without_wall_time(&b));
    assert_eq!(eval_json(&a), eval_json(&b));
    // `ssac eval RUN_DIR --out` re-evaluates it exactly (from system.toml and the checkpoint).
    let again = tmp.path().join("again");
    reevaluates_exactly(&a, &again);
    assert!(again.join("system.toml").exists());
    // One rollout of the trained switched policy (`simulate --run`), on its own system only.
    let sim: Value = serde_json::from_str(&ok(&[
        "simulate",
        "--env",
        "cartpole",
        "--run",
        path(&a),
        "--init=0,3.14159,0,0",
        "--json",
    ]))
    .expect("json");
    assert_eq!(sim["policy"], "ssac");
    // 200 steps, or fewer where the (barely trained) policy drove the cart off its rail.
    let n = sim["observations"].as_array().map_or(0, Vec::len);
    let left_rail = sim["terminated"].as_bool().expect("terminated");
    assert!(
        n == 200 || (left_rail && (1..200).contains(&n)),
        "{n} steps"
    );
    assert_eq!(sim["balance_controller"].as_array().map(Vec::len), Some(n));
    let wrong = ssac(&[
        "simulate",
        "--env",
        "double-cartpole",
        "--run",
        path(&a),
        "--init=0,3.14,0,0,0,0",
    ]);
    assert!(!wrong.status.success());
    assert!(String::from_utf8_lossy(&wrong.stderr).contains("trained on cartpole"));
    // The evaluation protocol is a setting of the evaluation.
    let more = tmp.path().join("more");
    ok(&[
        "eval",
        path(&a),
        "--out",
        path(&more),
        "--set",
        "eval.episodes=7",
        "--set",
        "eval.map_points=5",
    ]);
    let e3 = eval_json(&more);
    assert_eq!(
        (e3["episodes"].clone(), e3["map_points"].clone()),
        (7.into(), 5.into())
    );
    let refused = ssac(&[
        "eval",
        path(&a),
        "--out",
        path(&tmp.path().join("x")),
        "--set",
        "env.m1=2",
    ]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("eval.* keys"));
}

#[test]
fn every_algorithm_trains_on_a_chain_system() {
    let tmp = tempfile::tempdir().expect("tempdir");
    for (algo, steps, extra) in [
        ("sac-paper", "3000", "sac_paper.learning_starts=500"),
        ("sac", "3000", "sac.learning_starts=500"),
        ("td3", "3000", "td3.learning_starts=500"),
        ("ppo", "2048", "ppo.n_steps=256"),
        ("a2c", "2000", "a2c.n_steps=5"),
        ("trpo", "2048", "trpo.n_steps=512"),
    ] {
        let dir = tmp.path().join(algo);
        let out = train(
            &dir,
            "1",
            &[
                "--env",
                "double-cartpole",
                "--algo",
                algo,
                "--steps",
                steps,
                "--set",
                extra,
            ],
        );
        assert!(out.contains("on double-cartpole"), "{algo}: {out}");
        let eval = eval_json(&dir);
        assert_eq!(eval["system"], "double-cartpole", "{algo}");
        assert_eq!(eval["algo"], algo);
        fraction(&eval, "eval_balanced_fraction");
        assert!(dir.join("model.safetensors").exists(), "{algo}");
    }
}

#[test]
fn a_system_file_and_env_overrides_train_like_a_built_in() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/acrobot-3link.toml");
    let dir = tmp.path().join("three");
    let out = train(
        &dir,
        "0",
        &[
            "--env",
            path(&file),
            "--algo",
            "sac-paper",
            "--steps",
            "1500",
            "--set",
            "sac_paper.learning_starts=500",
            "--set",
            "env.u_max=5",
        ],
    );
    let eval = eval_json(&dir);
    let name = eval["system"].as_str().expect("system").to_string();
    assert!(out.contains(&format!("on {name}")), "{out}");
    let system = std::fs::read_to_string(dir.join("system.toml")).expect("system.toml");
    assert!(system.contains("u_max = 5.0"), "{system}");
    // A resume reads the run's own system.toml (the file may have moved since).
    let run: Value = common::read_json(&dir.join("run.json"));
    assert_eq!(run["env"], name.as_str());
}

/// `[ssac_chain.perturb]`: a perturbed run is reproducible, differs from the nominal one,
/// labels its gate under the perturbation only with `gate = true`, and records the levels in
/// its config.
#[test]
fn perturbed_chain_training_is_reproducible_and_recorded() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let perturbed: Vec<&str> = SSAC_CHAIN_SMALL
        .iter()
        .copied()
        .chain([
            "--set",
            "ssac_chain.perturb.velocity_noise=0.3",
            "--set",
            "ssac_chain.perturb.delay=0.04",
            "--set",
            "ssac_chain.perturb.draw=uniform",
        ])
        .collect();
    let labelled: Vec<&str> = perturbed
        .iter()
        .copied()
        .chain(["--set", "ssac_chain.perturb.gate=true"])
        .collect();
    let (a, b, n, g) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("n"),
        tmp.path().join("g"),
    );
    train(&a, "2", &perturbed);
    train(&b, "2", &perturbed);
    train(&n, "2", SSAC_CHAIN_SMALL);
    train(&g, "2", &labelled);
    assert_eq!(metrics_without_wall_time(&a), metrics_without_wall_time(&b));
    assert_ne!(metrics_without_wall_time(&a), metrics_without_wall_time(&n));
    let positives = |d: &Path| {
        common::read_json(&d.join("gate.json"))["positives"]
            .as_u64()
            .expect("positives")
    };
    // The gate's labels are nominal by default, and under the perturbation with `gate`.
    assert_eq!(positives(&a), positives(&n));
    assert!(
        positives(&g) < positives(&n),
        "perturbed labels {} vs nominal {}",
        positives(&g),
        positives(&n)
    );
    let config = std::fs::read_to_string(a.join("config.toml")).expect("config.toml");
    let section = config
        .split("[ssac_chain.perturb]")
        .nth(1)
        .expect("[ssac_chain.perturb] in config.toml");
    for line in ["velocity_noise = 0.3", "delay = 0.04", "draw = \"uniform\""] {
        assert!(section.contains(line), "{line} not in {section}");
    }
}

/// `[ssac_chain.cost]`: the costs lower the training returns of the very same episodes (the
/// exploration phase draws the same actions), are reproducible and recorded in config.toml.
#[test]
fn reward_costs_lower_the_training_returns_and_are_recorded() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let costed: Vec<&str> = SSAC_CHAIN_SMALL
        .iter()
        .copied()
        .chain([
            "--set",
            "ssac_chain.cost.torque=0.5",
            "--set",
            "ssac_chain.cost.velocity=0.01",
        ])
        .collect();
    let (a, b, n) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("n"),
    );
    train(&a, "2", &costed);
    train(&b, "2", &costed);
    train(&n, "2", SSAC_CHAIN_SMALL);
    assert_eq!(metrics_without_wall_time(&a), metrics_without_wall_time(&b));
    let first_return = |d: &Path| -> f64 {
        let text = std::fs::read_to_string(d.join("metrics.csv")).expect("metrics.csv");
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().expect("header").split(',').collect();
        let col = header
            .iter()
            .position(|h| *h == "episode_return")
            .expect("episode_return column");
        lines
            .next()
            .expect("a first episode")
            .split(',')
            .nth(col)
            .expect("value")
            .parse()
            .expect("a number")
    };
    let (costed_return, plain_return) = (first_return(&a), first_return(&n));
    assert!(
        costed_return < plain_return - 1.0,
        "costed {costed_return} vs plain {plain_return}"
    );
    let config = std::fs::read_to_string(a.join("config.toml")).expect("config.toml");
    let section = config
        .split("[ssac_chain.cost]")
        .nth(1)
        .expect("[ssac_chain.cost] in config.toml");
    for line in ["torque = 0.5", "velocity = 0.01"] {
        assert!(section.contains(line), "{line} not in {section}");
    }
}

#[test]
fn the_chain_selection_can_start_from_its_own_reset() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let select = [
        "--set",
        "ssac_chain.select.every=10000",
        "--set",
        "ssac_chain.select.from=0.5",
        "--set",
        "ssac_chain.select.episodes=50",
    ];
    let mut plain: Vec<&str> = SSAC_CHAIN_SMALL.to_vec();
    plain.extend_from_slice(&select);
    let mut spinning = plain.clone();
    spinning.extend_from_slice(&[
        "--set",
        "ssac_chain.select.reset={kind=\"wide\",velocity=3.0}",
    ]);
    train(&a, "5", &plain);
    train(&b, "5", &spinning);
    // Training is the same; only the selection's episodes start elsewhere.
    assert_eq!(metrics_without_wall_time(&a), metrics_without_wall_time(&b));
    let returns = |d: &Path| -> Vec<f64> {
        let sel: Value = common::read_json(&d.join("selection.json"));
        sel["candidates"]
            .as_array()
            .expect("candidates")
            .iter()
            .map(|c| c["mean_return"].as_f64().expect("mean_return"))
            .collect()
    };
    let (ra, rb) = (returns(&a), returns(&b));
    assert_eq!(ra.len(), rb.len());
    assert!(ra.len() >= 2, "{ra:?}");
    assert!(ra.iter().zip(&rb).all(|(x, y)| x != y), "{ra:?} {rb:?}");
    let config = std::fs::read_to_string(b.join("config.toml")).expect("config.toml");
    let section = config
        .split("[ssac_chain.select.reset]")
        .nth(1)
        .expect("[ssac_chain.select.reset] in config.toml");
    assert!(section.contains("kind = \"wide\""), "{section}");
    assert!(section.contains("velocity = 3.0"), "{section}");
}

#[test]
fn the_selection_can_rank_its_candidates_net_of_the_reward_costs() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let mut plain: Vec<&str> = SSAC_CHAIN_SMALL.to_vec();
    plain.extend_from_slice(&[
        "--set",
        "ssac_chain.select.every=5000",
        "--set",
        "ssac_chain.select.from=0.3",
        "--set",
        "ssac_chain.select.episodes=40",
        "--set",
        "ssac_chain.select.tolerance=0.9",
        "--set",
        "ssac_chain.cost.torque=0.5",
        "--set",
        "ssac_chain.cost.rate=1.0",
    ]);
    let mut net = plain.clone();
    net.extend_from_slice(&["--set", "ssac_chain.select.cost=true"]);
    train(&a, "3", &plain);
    train(&b, "3", &net);
    // Training and the candidates' tallies are the same; only the ranking differs.
    assert_eq!(metrics_without_wall_time(&a), metrics_without_wall_time(&b));
    // env_steps, balanced, mean_return, mean_cost.
    type Tally = (f64, f64, f64, f64);
    let selection = |d: &Path| -> (Vec<Tally>, f64) {
        let sel: Value = common::read_json(&d.join("selection.json"));
        let num = |c: &Value, k: &str| c[k].as_f64().unwrap_or_else(|| panic!("{k} in {c}"));
        let candidates = sel["candidates"]
            .as_array()
            .expect("candidates")
            .iter()
            .map(|c| {
                (
                    num(c, "env_steps"),
                    num(c, "balanced"),
                    num(c, "mean_return"),
                    num(c, "mean_cost"),
                )
            })
            .collect();
        (candidates, num(&sel["chosen"], "env_steps"))
    };
    let ((ca, chosen_a), (cb, chosen_b)) = (selection(&a), selection(&b));
    assert_eq!(ca, cb);
    assert!(ca.len() >= 3, "{ca:?}");
    assert!(
        ca.iter().all(|c| c.3 > 0.0),
        "every candidate pays costs: {ca:?}"
    );
    // Within the slack (36 of 40 episodes) the best plain return, and the best net of costs.
    let best = ca.iter().map(|c| c.1).fold(0.0, f64::max);
    let argmax = |score: &dyn Fn(&Tally) -> f64| {
        ca.iter()
            .filter(|c| c.1 + 36.0 >= best)
            .max_by(|x, y| score(x).total_cmp(&score(y)))
            .map(|c| c.0)
            .expect("a candidate")
    };
    assert_eq!(chosen_a, argmax(&|c| c.2));
    assert_eq!(chosen_b, argmax(&|c| c.2 - c.3));
    let config = std::fs::read_to_string(b.join("config.toml")).expect("config.toml");
    assert!(config.contains("cost = true"), "{config}");
}

#[test]
fn bad_chain_training_input_is_a_clear_error() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let cases: [(Vec<&str>, &str); 25] = [
        (
            vec!["--env", "cartpole", "--set", "ssac_chain.select.cost=true"],
            "ssac_chain.select.cost = true ranks candidates net of the reward costs",
        ),
        (
            vec!["--set", "ssac.observe_input=true"],
            "ssac.observe_input is for chain systems",
        ),
        (
            vec![
                "--env",
                "cartpole",
                "--set",
                "ssac_chain.observe_input=true",
            ],
            "cartpole has no held-input low-pass: set env.hold_lowpass",
        ),
        (
            vec!["--set", "ssac.randomize_model.lc=0.1"],
            "ssac.randomize_model is for chain systems",
        ),
        (
            vec![
                "--env",
                "cartpole",
                "--set",
                "ssac_chain.randomize_model.damping=[0.1,0]",
            ],
            "ssac_chain.randomize_model.damping = [0.1, 0.0]",
        ),
        (
            vec!["--env", "cartpole", "--set", "ssac_chain.cost.rate=-1"],
            "ssac_chain.cost.rate = -1",
        ),
        (
            vec!["--env", "cartpole", "--set", "env.hold_lowpass=-0.1"],
            "hold_lowpass = -0.1",
        ),
        (
            vec!["--env", "cartpole", "--set", "env.hold_limit=0"],
            "hold_limit = 0, expected an input range > 0 and at most u_max = 10",
        ),
        (vec!["--env", "nosuch"], "--env nosuch"),
        (
            vec!["--set", "ssac.perturb.delay=0.01"],
            "ssac.perturb is for chain systems",
        ),
        (
            vec![
                "--env",
                "cartpole",
                "--set",
                "ssac_chain.perturb.velocity_noise=-1",
            ],
            "ssac_chain.perturb.velocity_noise = -1",
        ),
        (
            vec![
                "--env",
                "cartpole",
                "--set",
                "ssac_chain.randomize_velocity=[1.0, 1.0]",
            ],
            "ssac_chain.randomize_velocity is the paper acrobot's",
        ),
        (
            vec!["--set", "ssac.select.reset={kind=\"wide\",velocity=5.0}"],
            "ssac.select.reset is for chain systems",
        ),
        (
            vec!["--set", "ssac.gate_every_substep=true"],
            "ssac.gate_every_substep is for chain systems",
        ),
        (
            vec![
                "--env",
                "cartpole",
                "--set",
                "ssac_chain.gate.label_masses=0.1",
            ],
            "ssac_chain.gate.label_masses is the paper acrobot's",
        ),
        (
            vec!["--set", "ssac.gate.label_masses=1.5"],
            "ssac.gate.label_masses = 1.5, expected a value in [0, 1)",
        ),
        (
            vec![
                "--env",
                "cartpole",
                "--set",
                "ssac_chain.gate.label_steps=30",
            ],
            "ssac_chain.gate.label_steps is the paper acrobot's",
        ),
        (
            vec![
                "--env",
                "cartpole",
                "--set",
                "ssac_chain.deploy_lqr_angle_weight=2",
            ],
            "ssac_chain.deploy_lqr_angle_weight is the paper acrobot's",
        ),
        (
            vec!["--set", "ssac.deploy_lqr_angle_weight=0"],
            "ssac.deploy_lqr_angle_weight = 0, expected a finite weight > 0",
        ),
        (
            vec!["--set", "ssac.gate.label_steps=5"],
            "ssac.gate.label_steps = 5, expected 0 (whole episodes) or at least ssac.train_criterion.lookback = 10",
        ),
        (
            vec![
                "--env",
                "cartpole",
                "--set",
                "ssac_chain.gate_every_substep=true",
                "--set",
                "ssac_chain.perturb.delay=0.01",
            ],
            "does not combine with ssac_chain.perturb",
        ),
        (
            vec![
                "--env",
                "cartpole",
                "--set",
                "env.reset={kind=\"wide\",fast_fraction=0.2}",
            ],
            "reset.fast_fraction = 0.2 needs reset.fast_velocity > 0",
        ),
        (
            vec![
                "--env",
                "cartpole",
                "--set",
                "ssac_chain.select.reset={kind=\"wide\",velocity=-1.0}",
            ],
            "ssac_chain.select.reset: system cartpole: reset.velocity = -1",
        ),
        (
            vec!["--env", "cartpole", "--set", "env.nosuch=1"],
            "env.nosuch",
        ),
        (
            vec![
                "--env",
                "cartpole",
                "--algo",
                "sac",
                "--set",
                "env.u_max=-1",
            ],
            "u_max",
        ),
    ];
    for (i, (extra, needle)) in cases.iter().enumerate() {
        let dir = tmp.path().join(format!("bad-{i}"));
        let mut args = vec!["train", "--steps", "1000", "--out", path(&dir)];
        args.extend_from_slice(extra);
        let out = ssac(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} accepted");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: `{needle}` not in {err}");
    }
}

#[test]
fn reproduce_runs_ssac_sac_and_the_lqr_on_a_chain_system() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("rq");
    let text = ok(&[
        "reproduce",
        "--env",
        "cartpole",
        "--quick",
        "--seeds",
        "1",
        "--jobs",
        "2",
        "--out",
        path(&out),
    ]);
    assert!(text.contains("cartpole: T(s)"), "{text}");
    let table: Value = common::read_json(&out.join("table.json"));
    let rows = table.as_array().expect("rows");
    let algos: Vec<&str> = rows.iter().filter_map(|r| r["algo"].as_str()).collect();
    for a in ["ssac", "sac-paper", "lqr"] {
        assert!(algos.contains(&a), "{a} not in {algos:?}");
    }
    for r in rows {
        assert_eq!(r["system"], "cartpole");
        let (m, _, worst) = (
            r["reset_balanced_fraction"][0].as_f64().expect("mean"),
            (),
            r["reset_balanced_fraction"][2].as_f64().expect("worst"),
        );
        assert!((0.0..=1.0).contains(&m) && worst <= m + 1e-12, "{r}");
    }
    // The LQR row is the controller's own evaluation: 18.3% of the slice (the x-phi1 map).
    let lqr = rows.iter().find(|r| r["algo"] == "lqr").expect("lqr row");
    let map = lqr["map_balanced_fraction"].as_f64().expect("map");
    assert!((map - 308.0 / 1681.0).abs() < 1e-12, "{map}");
    assert!(out.join("balance_maps/ssac.png").exists());
    // The same command again finds everything done.
    let again = ok(&[
        "reproduce",
        "--env",
        "cartpole",
        "--quick",
        "--seeds",
        "1",
        "--out",
        path(&out),
    ]);
    assert!(again.contains("| ssac | 1 |"), "{again}");
}

#[test]
fn a_run_on_our_model_of_the_dfki_robot_is_scored_by_the_leaderboard_protocols() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let run = tmp.path().join("dfki");
    train(
        &run,
        "0",
        &[
            "--env",
            "acrobot-realaigym",
            "--algo",
            "ssac",
            "--steps",
            "25000",
            "--set",
            "ssac_chain.gate.data_steps=20000",
            "--set",
            "ssac_chain.gate.pretrain_epochs=5",
            "--set",
            "ssac_chain.gate.test_states=200",
            "--set",
            "ssac_chain.sac.learning_starts=1000",
        ],
    );
    // `realaigym performance --run RUN --system acrobot [extra] --out DIR --json`: its JSON.
    let performance = |out: &Path, extra: &[&str]| -> Value {
        let mut args = vec!["realaigym", "performance", "--run", path(&run)];
        args.extend_from_slice(&["--system", "acrobot"]);
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", path(out), "--json"]);
        serde_json::from_str(&ok(&args)).expect("json")
    };
    let out = tmp.path().join("perf");
    let v = performance(&out, &[]);
    for key in ["success", "swingup_time", "energy", "torque_cost", "score"] {
        assert!(v.get(key).is_some(), "{key} in {v}");
    }
    // 10 s at 2 ms, in the leaderboard's CSV format.
    let csv = std::fs::read_to_string(out.join("sim_swingup.csv")).expect("csv");
    assert_eq!(csv.lines().count(), 5001, "header + 5000 rows");
    let rob = tmp.path().join("rob");
    ok(&[
        "realaigym",
        "robustness",
        "--run",
        path(&run),
        "--system",
        "acrobot",
        "--out",
        path(&rob),
    ]);
    let r: Value = common::read_json(&rob.join("robustness.json"));
    assert!(r.to_string().contains("velocity_noise"), "{r}");
    // DFKI's region-of-attraction switch instead of the learned gate: named in config.json.
    let roa = tmp.path().join("roa");
    let v = performance(&roa, &["--switch", "roa"]);
    assert!(v["score"].as_f64().is_some(), "{v}");
    let config: Value = common::read_json(&roa.join("config.json"));
    assert_eq!(
        (config["switch"].as_str(), config["roa_factor"].as_f64()),
        (Some("roa"), Some(1.5))
    );
    assert!(
        config["controller"]
            .as_str()
            .is_some_and(|c| c.contains("x'Px <")),
        "{config}"
    );
    // The learned gate at every 2 ms call: the same run, its own switch tested 25 times as often.
    let fast = tmp.path().join("gate-2ms");
    let v = performance(&fast, &["--switch", "gate-2ms"]);
    assert!(v["score"].as_f64().is_some(), "{v}");
    let config: Value = common::read_json(&fast.join("config.json"));
    assert_eq!(config["switch"].as_str(), Some("gate-2ms"));
    // The run's own resolved settings sit next to its scores.
    for (copy, original) in [
        ("run_config.toml", "config.toml"),
        ("run_system.toml", "system.toml"),
    ] {
        assert_eq!(
            std::fs::read(fast.join(copy)).expect("copied"),
            std::fs::read(run.join(original)).expect("original"),
            "{copy}"
        );
    }
    common::fails_with(
        &[
            "realaigym",
            "performance",
            "--controller",
            "lqr",
            "--switch",
            "roa",
            "--out",
            path(&tmp.path().join("no-roa")),
        ],
        "give --run",
    );
    // The run is the acrobot's: the pendubot protocol refuses it, naming why.
    let wrong = ssac(&[
        "realaigym",
        "performance",
        "--run",
        path(&run),
        "--system",
        "pendubot",
        "--out",
        path(&tmp.path().join("no")),
    ]);
    assert!(!wrong.status.success());
    let err = String::from_utf8_lossy(&wrong.stderr);
    assert!(err.contains("not on pendubot-realaigym"), "{err}");
}

#[test]
fn the_hand_over_can_be_checked_at_every_substep() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    // From anywhere on the circle, so that hand-overs happen in so short a run.
    let mut plain: Vec<&str> = SSAC_CHAIN_SMALL.to_vec();
    plain.extend_from_slice(&[
        "--set",
        "env.reset={kind=\"wide\"}",
        "--set",
        "ssac_chain.hysteresis_on=0.3",
        "--set",
        "ssac_chain.hysteresis_off=0.2",
    ]);
    let mut every = plain.clone();
    every.extend_from_slice(&["--set", "ssac_chain.gate_every_substep=true"]);
    train(&a, "5", &plain);
    train(&b, "5", &every);
    // The earlier hand-overs change the episodes, so training differs.
    let (ma, mb) = (metrics_without_wall_time(&a), metrics_without_wall_time(&b));
    let handed = |m: &[String]| {
        m.iter()
            .filter(|r| r.split(',').nth(5) == Some("1"))
            .count()
    };
    assert!(
        handed(&ma) > 0 && handed(&mb) > 0,
        "{} {}",
        handed(&ma),
        handed(&mb)
    );
    assert!(
        ma != mb,
        "the same training with and without the substep checks"
    );
    let config = std::fs::read_to_string(b.join("config.toml")).expect("config.toml");
    let section = config
        .split("[ssac_chain]")
        .nth(1)
        .expect("[ssac_chain] in config.toml");
    assert!(section.contains("gate_every_substep = true"), "{section}");
    // The trained run evaluates like any other.
    let v = eval_json(&b);
    fraction(&v, "eval_balanced_fraction");
}

/// `ssac_chain.observe_input` with the held input's low-pass: the swing-up's networks take the
/// state and the applied input (one more input than the gate), training is reproducible and
/// differs from the same low-pass unobserved, the key is recorded, and the run evaluates and
/// scores on the leaderboard's loop like any other.
#[test]
fn the_swing_up_can_observe_the_input_its_low_pass_applies() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b, n) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("n"),
    );
    let mut filtered: Vec<&str> = SSAC_CHAIN_SMALL.to_vec();
    filtered.extend_from_slice(&["--set", "env.hold_lowpass=0.05"]);
    let mut observed = filtered.clone();
    observed.extend_from_slice(&["--set", "ssac_chain.observe_input=true"]);
    train(&a, "4", &observed);
    train(&b, "4", &observed);
    train(&n, "4", &filtered);
    assert_eq!(metrics_without_wall_time(&a), metrics_without_wall_time(&b));
    assert_ne!(metrics_without_wall_time(&a), metrics_without_wall_time(&n));
    let inputs = |d: &Path, prefix: &str| -> usize {
        let store = ssac::nn::TensorStore::load(d.join("model.safetensors")).expect("model");
        let first = store
            .names()
            .filter(|k| k.starts_with(prefix) && k.ends_with("weight"))
            .min()
            .expect("a first layer")
            .to_string();
        let shape = store.shape(&first).expect("shape");
        shape[shape.len() - 1]
    };
    // The cart-pole's state has 4 entries; the observed input is the fifth.
    assert_eq!((inputs(&a, "policy."), inputs(&a, "gate.")), (5, 4));
    assert_eq!((inputs(&n, "policy."), inputs(&n, "gate.")), (4, 4));
    let config = std::fs::read_to_string(a.join("config.toml")).expect("config.toml");
    let section = config
        .split("[ssac_chain]")
        .nth(1)
        .expect("[ssac_chain] in config.toml");
    assert!(section.contains("observe_input = true"), "{section}");
    // `ssac eval RUN_DIR` rebuilds the policy with its input and evaluates it exactly as
    // training's own evaluation did.
    reevaluates_exactly(&a, &tmp.path().join("again"));
    fraction(&eval_json(&a), "eval_balanced_fraction");
}
