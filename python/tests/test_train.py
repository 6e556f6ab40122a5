"""`ssac.train`: the CLI's trainer in-process, with the CLI's flags and keys, the GIL released;
and the Optuna example's objective."""

import csv
import json
import runpy
import threading
import time

import numpy as np
import pytest

import ssac
from conftest import ROOT, SAC_SMALL, SAC_STEPS, SSAC_SMALL, SSAC_STEPS


def metrics_without_wall_time(run):
    with open(run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r.pop("wall_time_s")
    return rows


def eval_without_wall_time(run):
    e = json.loads((run / "eval.json").read_text())
    e.pop("wall_time_s")
    return e


def test_run_directory_and_resolved_config(ssac_run):
    for f in ("config.toml", "run.json", "metrics.csv", "eval.json", "model.safetensors",
              "checkpoint.safetensors", "balance_map.json", "trajectory.csv"):
        assert (ssac_run / f).exists(), f
    info = json.loads((ssac_run / "run.json").read_text())
    assert (info["algo"], info["env"], info["seed"], info["total_steps"]) == (
        "ssac", "acrobot", 0, SSAC_STEPS)
    config = (ssac_run / "config.toml").read_text()
    assert "data_steps = 100000" in config and "positive_weight = 1.0" in config


def test_same_as_the_cli_and_deterministic(tmp_path, cli):
    py = ssac.train(algo="sac", out=tmp_path / "py", seed=3, steps=SAC_STEPS, set=SAC_SMALL)
    assert py == tmp_path / "py"
    args = [a for k, v in SAC_SMALL.items() for a in ("--set", f"{k}={v}")]
    cli(*args, "train", "--algo", "sac", "--seed", "3", "--steps", str(SAC_STEPS),
        "--out", str(tmp_path / "cli"))
    assert metrics_without_wall_time(py) == metrics_without_wall_time(tmp_path / "cli")
    assert eval_without_wall_time(py) == eval_without_wall_time(tmp_path / "cli")
    other = ssac.train(algo="sac", out=tmp_path / "seed4", seed=4, steps=SAC_STEPS, set=SAC_SMALL)
    assert metrics_without_wall_time(other) != metrics_without_wall_time(py)


def test_pendulum_run_loads(tmp_path):
    run = ssac.train(algo="sac", env="pendulum", out=tmp_path / "p", seed=0, steps=1000,
                     set={"sac_pendulum.learning_starts": 200})
    c = ssac.load(run)
    assert c.env == "pendulum" and c.name == "sac"
    a = c.policy.act(np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.5]]))
    assert a.shape == (2, 1) and np.all(np.abs(a) <= 2.0)
    with pytest.raises(ssac.SsacError, match="pendulum"):
        ssac.rollout(c, [0, 0, 0, 0])


def test_errors_are_the_clis(tmp_path, sac_run):
    with pytest.raises(ssac.SsacError, match="sac.no_such_key"):
        ssac.train(algo="sac", out=tmp_path / "x", steps=100, set={"sac.no_such_key": 1})
    with pytest.raises(ssac.SsacError, match="already holds a run"):
        ssac.train(algo="sac", out=sac_run, steps=100)
    with pytest.raises(ssac.SsacError, match="algo"):
        ssac.train(algo="dqn", out=tmp_path / "y", steps=100)
    with pytest.raises(ValueError, match="out="):
        ssac.train(algo="sac")


def test_training_releases_the_gil(tmp_path):
    ticks = 0
    err = []

    def work():
        try:
            ssac.train(algo="sac", out=tmp_path / "gil", seed=0, steps=3000, set=SAC_SMALL)
        except Exception as e:  # reported below
            err.append(e)

    t = threading.Thread(target=work)
    start = time.perf_counter()
    t.start()
    while t.is_alive():
        ticks += 1
        time.sleep(0.005)
    t.join()
    elapsed = time.perf_counter() - start
    assert not err, err
    # Python kept running while Rust trained: about one tick per 5 ms of training.
    assert elapsed > 0.3 and ticks >= 0.3 * elapsed / 0.005, (ticks, elapsed)


def test_optuna_example_objective_trains_and_scores(tmp_path):
    example = runpy.run_path(str(ROOT / "examples" / "optuna_sweep.py"))

    class Trial:
        """The part of optuna.Trial the objective uses, choosing the lowest values."""

        number = 0

        def suggest_float(self, name, low, high, log=False):
            return low

        def suggest_int(self, name, low, high, log=False):
            return low

        def suggest_categorical(self, name, choices):
            return choices[0]

    score = example["objective"](Trial(), out_dir=tmp_path, steps=SSAC_STEPS, fixed=SSAC_SMALL)
    e = json.loads((tmp_path / "trial-0" / "eval.json").read_text())
    assert score == e["map_balanced_fraction"]
    assert 0.0 <= score <= 1.0
