"""`ssac export --format onnx`: the exported model, run by onnxruntime, against the Rust forward
pass (`ssac.load(run).policy.act` / `.gate`, or where the Python package is not built, the
torque `ssac simulate --run` applies), for SSAC (policy and gate), TD3 and PPO (observation
normalisation baked in)."""

from __future__ import annotations

import json
import math
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

ort = pytest.importorskip("onnxruntime")

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("SSAC_BIN", ROOT / "target" / "release" / "ssac"))

RUNS = {
    "ssac": [
        "--algo", "ssac", "--steps", "4000",
        "--set", "ssac.gate.data_steps=3000", "--set", "ssac.gate.pretrain_epochs=20",
        "--set", "ssac.gate.test_states=100", "--set", "ssac.gate.update_every=1000",
        "--set", "ssac.sac.learning_starts=500",
    ],
    "td3": ["--algo", "td3", "--steps", "600", "--set", "td3.learning_starts=500"],
    "ppo": [
        "--algo", "ppo", "--steps", "256", "--set", "ppo.n_envs=2", "--set", "ppo.n_steps=64",
        "--set", "ppo.n_minibatches=2", "--set", "ppo.n_epochs=1",
    ],
}


def cli(*args: str) -> str:
    if not BIN.exists():
        pytest.fail(f"{BIN} does not exist: run `cargo build --release` first (or set SSAC_BIN)")
    return subprocess.run([str(BIN), *args], check=True, capture_output=True, text=True).stdout


@pytest.fixture(scope="module", params=sorted(RUNS))
def exported(request, tmp_path_factory):
    """(algo, run directory, onnxruntime session) of a tiny training run."""
    root = tmp_path_factory.mktemp(request.param)
    run = root / "run"
    cli("train", "--seed", "3", "--out", str(run), *RUNS[request.param])
    cli("export", "--run", str(run), "--format", "onnx", "--out", str(root / "onnx"))
    session = ort.InferenceSession(str(root / "onnx" / "policy.onnx"))
    return request.param, run, session


def observations(n: int, seed: int = 0) -> np.ndarray:
    """Wrapped acrobot observations: half anywhere, half near the goal."""
    rng = np.random.default_rng(seed)
    anywhere = np.column_stack([
        rng.uniform(0, 2 * math.pi, n), rng.uniform(-math.pi, math.pi, n),
        rng.uniform(-15, 15, n), rng.uniform(-15, 15, n),
    ])
    near = np.column_stack([
        math.pi / 2 + rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n),
        rng.uniform(-1, 1, n), rng.uniform(-1, 1, n),
    ])
    obs = np.where((np.arange(n) % 2 == 0)[:, None], anywhere, near)
    # The networks see float32 observations: compare on exactly those.
    return obs.astype(np.float32).astype(np.float64)


def run_onnx(session, obs: np.ndarray) -> dict[str, np.ndarray]:
    names = [o.name for o in session.get_outputs()]
    values = session.run(None, {"obs": obs.astype(np.float32)})
    return dict(zip(names, values))


def test_graph_interface(exported):
    algo, _, session = exported
    assert [i.name for i in session.get_inputs()] == ["obs"]
    assert session.get_inputs()[0].shape[1] == 4
    names = [o.name for o in session.get_outputs()]
    assert names == (["action", "torque", "gate"] if algo == "ssac" else ["action", "torque"])
    meta = session.get_modelmeta().custom_metadata_map
    assert meta["algo"] == algo and float(meta["max_torque"]) == 25.0
    if algo == "ssac":
        # The default deployed hysteresis (training switches at 0.9).
        assert (float(meta["hysteresis_on"]), float(meta["hysteresis_off"])) == (0.8, 0.5)
        assert len(meta["lqr_K"].split(",")) == 4


def test_onnxruntime_matches_the_rust_forward_pass(exported):
    algo, run, session = exported
    try:
        import ssac

        controller = ssac.load(run)
    except (ImportError, AttributeError):
        controller = None
    if controller is None:
        pytest.skip("the ssac Python package is not installed; see the CLI comparison below")
    obs = observations(1000)
    out = run_onnx(session, obs)
    torque = np.asarray(controller.policy.act(obs), dtype=np.float64).reshape(-1)
    assert np.abs(out["torque"][:, 0] - torque).max() <= 1e-5
    assert np.abs(out["action"][:, 0] * 25.0 - out["torque"][:, 0]).max() <= 1e-5
    if algo == "ssac":
        gate = np.asarray(controller.gate(obs), dtype=np.float64).reshape(-1)
        assert np.abs(out["gate"][:, 0] - gate).max() <= 1e-5


def test_onnxruntime_matches_the_torque_ssac_simulate_applies(exported):
    """Independent of the Python package: the first agent step's torque of `ssac simulate
    --run` from states where the swing-up policy is in charge (it holds its torque)."""
    algo, run, session = exported
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(12):
        state = [rng.uniform(-4, 4), rng.uniform(-4, 4), rng.uniform(-3, 3), rng.uniform(-3, 3)]
        report = json.loads(cli(
            "simulate", "--init=" + ",".join(repr(x) for x in state), "--run", str(run),
            "--steps", "1", "--json",
        ))
        if report["balance_controller"][0]:
            continue  # the LQR's torque changes every substep: not the network's output
        obs = np.array([[
            math.fmod(math.fmod(state[0], 2 * math.pi) + 2 * math.pi, 2 * math.pi),
            math.fmod(math.fmod(state[1] + math.pi, 2 * math.pi) + 2 * math.pi, 2 * math.pi)
            - math.pi,
            state[2], state[3],
        ]])
        out = run_onnx(session, obs)
        assert abs(out["torque"][0, 0] - report["torques"][0]) <= 1e-5, (state, algo)
        checked += 1
    assert checked >= 6
