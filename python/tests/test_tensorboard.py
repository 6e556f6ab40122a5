"""`ssac train --tensorboard`: the event file, read back by the `tensorboard` package's own
reader, holds every per-episode metric of metrics.csv at its environment step."""

from __future__ import annotations

import csv
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

event_accumulator = pytest.importorskip(
    "tensorboard.backend.event_processing.event_accumulator"
)

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("SSAC_BIN", ROOT / "target" / "release" / "ssac"))


def cli(*args: str) -> str:
    if not BIN.exists():
        pytest.fail(f"{BIN} does not exist: run `cargo build --release` first (or set SSAC_BIN)")
    return subprocess.run([str(BIN), *args], check=True, capture_output=True, text=True).stdout


def read_metrics(run: Path) -> dict[str, list[str]]:
    with open(run / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return {c: [r[c] for r in rows] for c in rows[0]}


def scalars(run: Path):
    files = sorted(run.glob("events.out.tfevents.*"))
    assert len(files) == 1, files
    acc = event_accumulator.EventAccumulator(str(run), size_guidance={"scalars": 0})
    acc.Reload()
    return acc


def check_against_csv(run: Path, expected_tags: set[str]):
    acc = scalars(run)
    metrics = read_metrics(run)
    tags = set(acc.Tags()["scalars"])
    assert expected_tags <= tags, expected_tags - tags
    steps = [int(float(s)) for s in metrics["env_steps"]]
    for column, cells in metrics.items():
        if column in ("env_steps", "wall_time_s"):
            assert f"episode/{column}" not in tags
            continue
        rows = [(s, float(c)) for s, c in zip(steps, cells) if c != ""]
        if not rows:
            assert f"episode/{column}" not in tags
            continue
        events = acc.Scalars(f"episode/{column}")
        assert [e.step for e in events] == [s for s, _ in rows], column
        got = np.array([e.value for e in events])
        want = np.array([v for _, v in rows], dtype=np.float32)  # simple_value is a float32
        assert np.array_equal(got.astype(np.float32), want), column
    # Wall times are the run's start plus wall_time_s.
    walls = [e.wall_time for e in acc.Scalars("episode/episode_return")]
    assert all(b >= a for a, b in zip(walls, walls[1:]))


def test_sac_run_writes_every_episode_metric(tmp_path):
    run = tmp_path / "sac"
    cli("train", "--algo", "sac", "--seed", "1", "--steps", "1500", "--checkpoint-every", "500",
        "--set", "sac.learning_starts=500", "--out", str(run), "--tensorboard")
    check_against_csv(run, {"episode/episode_return", "episode/balanced", "episode/q_loss",
                            "episode/policy_loss", "episode/alpha"})


def test_ssac_run_has_the_lqr_share(tmp_path):
    run = tmp_path / "ssac"
    cli("train", "--algo", "ssac", "--seed", "3", "--steps", "4000", "--tensorboard",
        "--set", "ssac.gate.data_steps=3000", "--set", "ssac.gate.pretrain_epochs=20",
        "--set", "ssac.gate.test_states=100", "--set", "ssac.gate.update_every=1000",
        "--set", "ssac.sac.learning_starts=500", "--out", str(run))
    check_against_csv(run, {"episode/episode_return", "episode/lqr_fraction",
                            "episode/entropy", "episode/alpha", "episode/balanced"})


def test_ppo_run(tmp_path):
    run = tmp_path / "ppo"
    cli("train", "--algo", "ppo", "--seed", "1", "--steps", "256", "--tensorboard",
        "--set", "ppo.n_envs=2", "--set", "ppo.n_steps=64", "--set", "ppo.n_minibatches=2",
        "--set", "ppo.n_epochs=1", "--out", str(run))
    check_against_csv(run, {"episode/episode_return"})
