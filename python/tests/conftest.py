"""Shared fixtures: the `ssac` command-line binary (to compare with), and small trained runs
made with `ssac.train` once per session."""

from __future__ import annotations

import json
import os
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

import ssac

ROOT = Path(__file__).resolve().parents[2]

# A small SSAC run whose gate hands over to the LQR (balanced classes, 2,000 labelled LQR
# rollouts): about a second of training.
SSAC_SMALL = {
    "ssac.gate.data_steps": 100000,
    "ssac.gate.pretrain_epochs": 200,
    "ssac.gate.positive_weight": 1,
    "ssac.gate.test_states": 500,
    "ssac.gate.update_every": 2000,
    "ssac.sac.learning_starts": 2000,
    "ssac.sac.replay_batch": 256,
}
SSAC_STEPS = 105000
SAC_SMALL = {"sac.learning_starts": 500}
SAC_STEPS = 2000


@pytest.fixture(scope="session")
def ssac_bin() -> Path:
    """The CLI binary `cargo test --release` (or `cargo build --release`) builds."""
    path = Path(os.environ.get("SSAC_BIN", ROOT / "target" / "release" / "ssac"))
    if not path.exists():
        pytest.fail(f"{path} does not exist: run `cargo build --release` first (or set SSAC_BIN)")
    return path


@pytest.fixture(scope="session")
def cli(ssac_bin):
    """Runs `ssac ARGS...`; returns stdout (parsed when `--json` is among the arguments)."""

    def run(*args: str):
        p = subprocess.run([str(ssac_bin), *args], capture_output=True, text=True)
        if p.returncode != 0:
            pytest.fail(f"ssac {' '.join(args)} exited {p.returncode}: {p.stderr.strip()}")
        return json.loads(p.stdout) if "--json" in args else p.stdout

    return run


@pytest.fixture(scope="session")
def ssac_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "ssac"
    return ssac.train(algo="ssac", out=out, seed=0, steps=SSAC_STEPS, set=SSAC_SMALL)


@pytest.fixture(scope="session")
def sac_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "sac"
    return ssac.train(algo="sac", out=out, seed=1, steps=SAC_STEPS, set=SAC_SMALL)


def read_safetensors(path: Path) -> dict[str, np.ndarray]:
    """A safetensors file read with nothing but numpy (8-byte header length, JSON header,
    little-endian raw tensors)."""
    data = path.read_bytes()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    body = data[8 + n :]
    dtypes = {"F32": "<f4", "F64": "<f8", "I64": "<i8", "U64": "<u8"}
    tensors = {}
    for name, t in header.items():
        if name == "__metadata__":
            continue
        a, b = t["data_offsets"]
        tensors[name] = np.frombuffer(body[a:b], dtype=dtypes[t["dtype"]]).reshape(t["shape"])
    return tensors


def mlp_forward(tensors: dict[str, np.ndarray], prefix: str, x: np.ndarray) -> np.ndarray:
    """An `nn.Sequential` of Linear layers with ReLU between them, in float32."""
    layers = sorted(
        {int(k.split(".")[1]) for k in tensors if k.startswith(prefix + ".")}
    )
    h = np.asarray(x, dtype=np.float32)
    for i, layer in enumerate(layers):
        w = tensors[f"{prefix}.{layer}.weight"]
        b = tensors[f"{prefix}.{layer}.bias"]
        h = h @ w.T + b
        if i < len(layers) - 1:
            h = np.maximum(h, 0)
    return h
