"""ssac: Switched Soft Actor-Critic for the acrobot, from Python.

- Gymnasium environments, registered on import: ``gymnasium.make("ssac/Acrobot-v0")`` (one id
  per system: the paper's acrobot, Pendulum-v1, the RealAIGym acrobot and pendubot, the
  cart-pole family; see ``ssac.ENV_IDS``); ``gymnasium.make_vec("ssac/CartPole-v0",
  num_envs=64)`` steps the SIMD-batched implementation.
- ``ssac.load(run_dir)``: a trained run's policy, gate and switched controller;
  ``ssac.controller("energy")``: a built-in controller.
- ``ssac.rollout(source, init, steps)``: what ``ssac simulate --json`` prints.
- ``ssac.train(algo=..., out=..., set={...})``: ``ssac train`` in-process.

See docs/python.md in the repository.
"""

from ._ssac import SsacError, __version__
from .api import Controller, Gate, Policy, controller, load, rollout, train
from .envs import AcrobotVectorEnv, SsacEnv, SsacVectorEnv, register_all

ENV_IDS = register_all()

__all__ = [
    "AcrobotVectorEnv",
    "Controller",
    "ENV_IDS",
    "Gate",
    "Policy",
    "SsacEnv",
    "SsacError",
    "SsacVectorEnv",
    "__version__",
    "controller",
    "load",
    "rollout",
    "train",
]
