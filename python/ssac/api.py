"""Trained controllers, rollouts and training: the library's code paths, called in-process.

``load(run_dir)`` loads a run as ``ssac simulate --run`` does, ``rollout`` returns what
``ssac simulate --json`` prints, ``train`` runs ``ssac train`` with the same flags and
configuration keys.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Optional, Sequence, Union

import numpy as np

from . import _ssac
from .envs import Overrides, overrides


def _batch(obs, dim: int) -> tuple[np.ndarray, bool]:
    """``obs`` as an ``(n, dim)`` float64 array, and whether it was one observation."""
    x = np.asarray(obs, dtype=np.float64)
    single = x.ndim == 1
    x = np.ascontiguousarray(x.reshape(1, -1) if single else x)
    if x.ndim != 2 or x.shape[1] != dim:
        raise ValueError(f"observation of shape {np.shape(obs)}: expected ({dim},) or (n, {dim})")
    return x, single


class Policy:
    """A run's learned policy: ``act(obs)`` is the deterministic torque (N m), shape
    ``(act_dim,)`` for one observation or ``(n, act_dim)`` for a batch. For SSAC this is the
    swing-up policy alone (``max_torque * tanh(mu)``), without gate and LQR."""

    def __init__(self, controller: "Controller"):
        self._c = controller

    def act(self, obs) -> np.ndarray:
        x, single = _batch(obs, self._c._rs.obs_dim)
        a = np.array(self._c._rs.policy_act(x.ravel().tolist())).reshape(len(x), 1)
        return a[0] if single else a


class Gate:
    """SSAC's gate: ``gate(obs)`` (or ``gate.probability(obs)``) is G(s), the predicted
    probability that the LQR balances from s; ``on``/``off`` are the hysteresis thresholds."""

    def __init__(self, controller: "Controller"):
        self._c = controller
        self.on, self.off = controller._rs.hysteresis

    def probability(self, obs):
        x, single = _batch(obs, self._c._rs.obs_dim)
        g = np.array(self._c._rs.gate(x.ravel().tolist()))
        return float(g[0]) if single else g

    __call__ = probability


class Controller:
    """A trained run (``ssac.load``) or a built-in controller (``ssac.controller``).

    ``reset(n)`` and ``act(obs)`` run it as the evaluation does, one agent step at a time:
    ``act`` returns ``(balance, torque)``, whether the balance controller (LQR) is in charge
    and the torque it applies first. Under the LQR the torque is recomputed at every 0.01 s
    substep, which a Gymnasium action (one torque per 0.2 s step) cannot express: use
    ``ssac.rollout`` for the switched controller's real trajectory.

    ``policy`` is the learned policy (runs only), ``gate`` SSAC's gate (SSAC runs only);
    ``K``/``goal`` the LQR's law ``u = -K (obs - goal)`` (SSAC runs).

    A run trained on a chain system (``env`` is its name, e.g. ``"cartpole"``) takes that
    system's observations (``obs_dim`` numbers, angles wrapped to [-pi, pi)) and gives its
    input (N on a cart); ``ssac.rollout(controller, init)`` rolls it out on its own system.
    """

    def __init__(self, rs):
        self._rs = rs
        self.policy: Optional[Policy] = Policy(self) if rs.learned else None
        self.gate: Optional[Gate] = Gate(self) if rs.switched else None
        lqr = rs.lqr
        self.K, self.goal = (np.array(lqr[0]), np.array(lqr[1])) if lqr else (None, None)

    @property
    def name(self) -> str:
        return self._rs.name

    @property
    def env(self) -> str:
        return self._rs.env

    @property
    def run_dir(self) -> Optional[Path]:
        d = self._rs.run_dir
        return Path(d) if d is not None else None

    @property
    def switched(self) -> bool:
        return self._rs.switched

    def reset(self, n: int = 1) -> None:
        self._rs.reset(n)

    @property
    def obs_dim(self) -> int:
        return self._rs.obs_dim

    def act(self, obs):
        x, single = _batch(obs, self._rs.obs_dim)
        balance, torque = self._rs.act(x.ravel().tolist())
        if single:
            return balance[0], torque[0]
        return np.array(balance), np.array(torque)

    def __repr__(self) -> str:
        where = f" from {self.run_dir}" if self.run_dir else ""
        return f"<ssac.Controller {self.name} ({self.env}){where}>"


def load(run_dir: Union[str, os.PathLike]) -> Controller:
    """The trained controller of a run directory written by ``ssac train`` (on the acrobot,
    the pendulum or a chain system)."""
    return Controller(_ssac.load(os.fspath(run_dir)))


def controller(
    name: str,
    *,
    config: Optional[Union[str, os.PathLike]] = None,
    preset: Optional[str] = None,
    set: Overrides = None,
) -> Controller:
    """A built-in controller (``lqr``, ``zero``, ``energy``), designed from the configuration
    as ``ssac simulate --controller NAME`` designs it."""
    cfg = os.fspath(config) if config is not None else None
    return Controller(_ssac.controller(name, config=cfg, preset=preset, set=overrides(set)))


_ARRAYS = ("observations", "states", "rewards", "torques", "balance_controller")
_OWN_CONFIG = ("acrobot", "pendulum")


def _chain_run(source) -> Optional[str]:
    """The run directory of ``source`` if it is a run trained on a chain system."""
    if isinstance(source, Controller):
        return os.fspath(source.run_dir) if source.env not in _OWN_CONFIG and source.run_dir else None
    if isinstance(source, (str, os.PathLike)):
        info = Path(os.fspath(source)) / "run.json"
        if info.is_file():
            try:
                env = json.loads(info.read_text()).get("env")
            except (OSError, ValueError):
                return None  # the library reports it
            return os.fspath(source) if env not in _OWN_CONFIG else None
    return None


def _arrays(report: dict[str, Any]) -> dict[str, Any]:
    for key in _ARRAYS:
        report[key] = np.array(report[key])
    if "substeps" in report:
        report["substeps"] = {k: np.array(v) for k, v in report["substeps"].items()}
    return report


def rollout(
    source: Union[Controller, str, os.PathLike, Sequence[float]],
    init: Sequence[float],
    steps: Optional[int] = None,
    *,
    config: Optional[Union[str, os.PathLike]] = None,
    preset: Optional[str] = None,
    set: Overrides = None,
    substeps: bool = False,
    env: str = "acrobot",
) -> dict[str, Any]:
    """One acrobot rollout from ``init`` (th1, th2, th1dot, th2dot), as ``ssac simulate
    --json``: the same keys (``observations``, ``states``, ``rewards``, ``torques``,
    ``balance_controller`` as numpy arrays; ``return``, ``balanced``, ``criterion``,
    ``policy``, ``init``), with the LQR evaluated at every substep.

    ``env="cartpole"`` (any chain system: a built-in name or a ``FILE.toml``) rolls out that
    system as ``ssac simulate --env NAME --json`` does (its keys add ``system``, ``state`` and
    ``terminated``): ``source`` is then ``"lqr"`` (the system's LQR, every substep),
    ``"zero"``, or a sequence of inputs, and ``set`` holds ``env.FIELD`` overrides of the
    system's own description. A run trained on a chain system (its ``Controller`` or its
    directory) rolls out on its own system (``env`` may name it), the plant changed by
    ``set``'s ``env.FIELD`` keys, its LQR designed from the run's own model.

    ``source`` is a ``Controller``, a run directory (``ssac simulate --run``) or a sequence
    of torques, one per agent step (``ssac simulate --torques``). ``steps`` defaults to the
    episode length (the number of torques for a sequence). The environment is built from
    ``config``/``preset``/``set`` as the CLI's ``--config``/``--preset``/``--set``, the
    networks from the run's own configuration. ``substeps=True`` adds ``substeps``:
    ``time``, ``states`` and ``torques`` of every integration substep.
    """
    run = _chain_run(source)
    if run is not None or env != "acrobot":
        if config is not None or preset is not None:
            raise ValueError(
                f"ssac.rollout on a chain system: config= and preset= are the acrobot's "
                f"(change the system with set={{'env.FIELD': value}})"
            )
        init = [float(x) for x in init]
        system = None if run is not None and env == "acrobot" else env
        kw = dict(steps=steps, set=overrides(set), substeps=substeps)
        if run is not None:
            text = _ssac.rollout_system(system, init, run=run, **kw)
        elif isinstance(source, str):
            text = _ssac.rollout_system(system, init, controller=source, **kw)
        elif isinstance(source, (Controller, os.PathLike)):
            raise ValueError(
                f"ssac.rollout(env={env!r}): give \"lqr\", \"zero\", inputs or a run trained "
                f"on {env}"
            )
        else:
            inputs = [float(t) for t in np.asarray(source, dtype=np.float64).ravel()]
            text = _ssac.rollout_system(system, init, torques=inputs, **kw)
        return _arrays(json.loads(text))
    kw = dict(
        steps=steps,
        config=os.fspath(config) if config is not None else None,
        preset=preset,
        set=overrides(set),
        substeps=substeps,
    )
    init = [float(x) for x in init]
    if isinstance(source, Controller):
        text = _ssac.rollout_controller(source._rs, init, **kw)
    elif isinstance(source, (str, os.PathLike)):
        text = _ssac.rollout_run(os.fspath(source), init, **kw)
    else:
        torques = [float(t) for t in np.asarray(source, dtype=np.float64).ravel()]
        text = _ssac.rollout_torques(torques, init, **kw)
    return _arrays(json.loads(text))


def train(
    algo: str = "ssac",
    out: Optional[Union[str, os.PathLike]] = None,
    *,
    env: str = "acrobot",
    seed: int = 0,
    steps: Optional[Union[int, float]] = None,
    set: Overrides = None,
    config: Optional[Union[str, os.PathLike]] = None,
    preset: Optional[str] = None,
    checkpoint_every: Optional[int] = None,
    jsonl: bool = False,
    progress_json: bool = False,
    resume: Optional[Union[str, os.PathLike]] = None,
) -> Path:
    """Runs ``ssac train`` in this process (the GIL released) and returns the run directory.

    The arguments are the CLI's: ``ssac.train(algo="ssac", out="runs/x", seed=0, steps=2e5,
    set={"ssac.gate.data_steps": 20000})`` is ``ssac --set ssac.gate.data_steps=20000 train
    --algo ssac --out runs/x --seed 0 --steps 200000``. The run directory gets everything
    ``ssac train`` writes (``eval.json``, ``metrics.csv``, ``model.safetensors``, ...).
    ``resume=DIR`` continues a run from its checkpoint (``ssac train --resume DIR``).
    """
    args: list[str] = []
    if config is not None:
        args += ["--config", os.fspath(config)]
    if preset is not None:
        args += ["--preset", preset]
    for s in overrides(set):
        args += ["--set", s]
    args.append("train")
    if resume is not None:
        args += ["--resume", os.fspath(resume)]
        run_dir = resume
    else:
        if out is None:
            raise ValueError("ssac.train: give out= (the run directory) or resume=")
        args += ["--algo", algo, "--env", env, "--seed", str(int(seed)), "--out", os.fspath(out)]
        if steps is not None:
            args += ["--steps", repr(float(steps))]
        run_dir = out
    if checkpoint_every is not None:
        args += ["--checkpoint-every", str(int(checkpoint_every))]
    if jsonl:
        args.append("--jsonl")
    if progress_json:
        args.append("--progress-json")
    _ssac.train(args)
    return Path(run_dir)
