"""The systems as Gymnasium environments, registered as ``ssac/<Name>-v0`` on ``import ssac``.

Each environment is the library's own (the one ``ssac train`` learns on and ``ssac simulate``
runs), stepped through the extension module; the configuration is the CLI's (``config=``,
``preset=``, ``set={"env.m2": 1.1}``). Observations are what the learners see (the CLI's
observation as float32; the acrobot's angles wrapped), actions are torques in the system's
units, and every episode is truncated at the system's episode length.
"""

from __future__ import annotations

from typing import Any, Mapping, Optional, Sequence, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _ssac

Overrides = Union[Mapping[str, Any], Sequence[str], None]


def overrides(set: Overrides) -> list[str]:
    """``--set`` arguments from a dict ``{"env.m2": 1.1}`` or a list ``["env.m2=1.1"]``."""
    if set is None:
        return []
    if isinstance(set, Mapping):
        return [f"{k}={_toml_value(v)}" for k, v in set.items()]
    return [str(s) for s in set]


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return str(v)


def _seed(rng: np.random.Generator) -> int:
    """A seed for the library's RNG, drawn from the environment's ``np_random``."""
    return int(rng.integers(0, 2**63 - 1))


class SsacEnv(gym.Env):
    """One system of the library as a Gymnasium environment.

    ``reset(options={"state": s})`` starts from a given raw state; ``env.unwrapped.state`` is
    the raw (unwrapped) state, as ``ssac simulate --json`` reports it under ``states``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}
    # ``system`` is the CLI's ``--env`` name: ``acrobot``, ``pendulum``, a built-in chain
    # system (``cartpole``, ``double-cartpole``, ...) or a system ``FILE.toml``.

    def __init__(
        self,
        system: str = "acrobot",
        render_mode: Optional[str] = None,
        config: Optional[str] = None,
        preset: Optional[str] = None,
        set: Overrides = None,
        width: int = 500,
        height: int = 500,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r}: expected one of {self.metadata['render_modes']}"
            )
        self.render_mode = render_mode
        self._env = _ssac.Env(system, config=config, preset=preset, set=overrides(set))
        self.width, self.height = int(width), int(height)
        # Real time: one frame per agent step.
        self.metadata = {**self.metadata, "render_fps": 1.0 / self._env.agent_dt}
        limit = np.float32(self._env.action_limit)
        self.action_space = spaces.Box(-limit, limit, (self._env.act_dim,), np.float32)
        low, high = np.array(self._env.obs_bounds, dtype=np.float32).T
        self.observation_space = spaces.Box(low, high, dtype=np.float32)

    @property
    def system(self) -> str:
        return self._env.name

    @property
    def state(self) -> np.ndarray:
        """The raw state (float64; the acrobot's angles not wrapped)."""
        return np.array(self._env.state)

    @property
    def episode_steps(self) -> int:
        return self._env.episode_steps

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        if options and options.get("state") is not None:
            state = [float(x) for x in np.asarray(options["state"], dtype=np.float64).ravel()]
            obs = self._env.reset_to(state)
        else:
            obs = self._env.reset(_seed(self.np_random))
        return np.array(obs, dtype=np.float32), {}

    def step(self, action):
        a = np.asarray(action, dtype=np.float32).reshape(self._env.act_dim)
        obs, reward, terminated, truncated = self._env.step(a.tolist())
        return np.array(obs, dtype=np.float32), reward, terminated, truncated, {}

    def render(self):
        """``render_mode="rgb_array"``: the system drawn to scale (with its cart and rail where
        it has one), ``(height, width, 3)`` uint8, with the time and the last torque or force
        (the library's frame renderer, as ``ssac animate``)."""
        if self.render_mode != "rgb_array":
            return None
        frame = self._env.render(self.width, self.height)
        return np.frombuffer(frame, dtype=np.uint8).reshape(self.height, self.width, 3)


class SsacVectorEnv(VectorEnv):
    """``num_envs`` copies of one system stepped together in SIMD registers (the library's
    batched implementations, the ones its evaluation, balance maps and gate data run on): the
    paper's acrobot, or any chain system (``system="cartpole"``, a built-in name or a
    ``FILE.toml``).

    Autoreset is Gymnasium's default, next-step: the step after an episode ends resets that
    environment (its action is ignored, reward 0). ``reset(options={"reset_mask": m})`` resets
    only where ``m`` is true; ``reset(options={"states": S})`` starts from the raw states ``S``
    (``num_envs x state_dim``); ``states`` are the raw states. A cart that leaves its rail
    terminates its episode.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        system: str = "acrobot",
        config: Optional[str] = None,
        preset: Optional[str] = None,
        set: Overrides = None,
        render_mode: Optional[str] = None,
    ):
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r}: the vector environments do not render")
        if system == "acrobot":
            self._vec = _ssac.AcrobotVec(num_envs, config=config, preset=preset, set=overrides(set))
            bounds = _ssac.Env("acrobot").obs_bounds
            self._dim = 4
        elif system == "pendulum":
            raise ValueError("system='pendulum': Pendulum-v1 has no batched implementation")
        else:
            self._vec = _ssac.ChainVec(
                num_envs, system, config=config, preset=preset, set=overrides(set)
            )
            bounds = self._vec.obs_bounds
            self._dim = self._vec.state_dim
        self.system = system
        self.num_envs = num_envs
        limit = np.float32(self._vec.action_limit)
        self.single_action_space = spaces.Box(-limit, limit, (1,), np.float32)
        low, high = np.array(bounds, dtype=np.float32).T
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._autoreset = np.zeros(num_envs, dtype=bool)

    @property
    def states(self) -> np.ndarray:
        """The raw states, ``num_envs x state_dim`` (float64; angles not wrapped)."""
        return self._rows(self._vec.states, np.float64)

    def _rows(self, data: bytes, dtype) -> np.ndarray:
        return np.frombuffer(data, dtype=dtype).reshape(self.num_envs, self._dim).copy()

    @property
    def episode_steps(self) -> int:
        return self._vec.episode_steps

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        options = options or {}
        if options.get("states") is not None:
            states = np.ascontiguousarray(options["states"], dtype=np.float64)
            obs = self._vec.reset_to(states.tobytes())
            self._autoreset[:] = False
            return self._rows(obs, np.float32), {}
        mask = options.get("reset_mask")
        if mask is None:
            obs = self._vec.reset(_seed(self.np_random))
            self._autoreset[:] = False
        else:
            mask = np.asarray(mask, dtype=bool)
            obs = self._vec.reset(_seed(self.np_random), mask.tolist())
            self._autoreset[mask] = False
        return self._rows(obs, np.float32), {}

    def step(self, actions):
        # float32 as the single environment's Box: both step the same inputs.
        a = np.asarray(actions, dtype=np.float32).reshape(self.num_envs).astype(np.float64)
        obs, rewards, terminated, truncated = self._vec.step(a.tobytes())
        rewards = np.frombuffer(rewards, dtype=np.float64).copy()
        terminated = np.array(terminated, dtype=bool)
        truncated = np.array(truncated, dtype=bool)
        if self._autoreset.any():
            obs = self._vec.reset(_seed(self.np_random), self._autoreset.tolist())
            rewards[self._autoreset] = 0.0
            terminated[self._autoreset] = False
            truncated[self._autoreset] = False
        self._autoreset = terminated | truncated
        return self._rows(obs, np.float32), rewards, terminated, truncated, {}


class AcrobotVectorEnv(SsacVectorEnv):
    """``num_envs`` paper acrobots stepped together in SIMD registers (``SsacVectorEnv`` with
    ``system="acrobot"``)."""

    def __init__(self, num_envs: int = 1, system: str = "acrobot", **kwargs):
        if system != "acrobot":
            raise ValueError(f"system={system!r}: AcrobotVectorEnv is the acrobot's; use SsacVectorEnv")
        super().__init__(num_envs, system=system, **kwargs)


def _vector_entry_point(name: str) -> str:
    return "ssac.envs:AcrobotVectorEnv" if name == "acrobot" else "ssac.envs:SsacVectorEnv"


def register_all() -> list[str]:
    """Registers every system of the library; returns the Gymnasium ids."""
    ids = []
    for env_id, name, batched in _ssac.systems():
        full = f"ssac/{env_id}"
        if full not in gym.registry:
            gym.register(
                id=full,
                entry_point="ssac.envs:SsacEnv",
                vector_entry_point=_vector_entry_point(name) if batched else None,
                kwargs={"system": name},
            )
        ids.append(full)
    return ids
