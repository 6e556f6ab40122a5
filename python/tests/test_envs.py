"""The Gymnasium environments: registration, spaces, seeding, truncation, raw state,
configuration, and Gymnasium's own environment checker."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ssac
from ssac import _ssac


def test_every_system_of_the_library_is_registered():
    ids = [f"ssac/{i}" for i, _, _ in _ssac.systems()]
    assert ssac.ENV_IDS == ids
    assert {"ssac/Acrobot-v0", "ssac/Pendulum-v0"} <= set(ids)
    for i in ids:
        assert i in gym.registry


@pytest.mark.parametrize("env_id", ssac.ENV_IDS)
def test_passes_gymnasiums_env_checker(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        # The checker recommends [-1, 1] actions and bounded observations; the issue asks
        # for torques in the system's units, and velocities are unbounded.
        warnings.simplefilter("ignore", UserWarning)
        check_env(env.unwrapped)
    env.close()


def test_action_space_is_the_torque_in_newton_metres():
    acrobot = gym.make("ssac/Acrobot-v0")
    assert acrobot.action_space.shape == (1,)
    assert acrobot.action_space.high[0] == 25.0 and acrobot.action_space.low[0] == -25.0
    assert gym.make("ssac/Pendulum-v0").action_space.high[0] == 2.0
    weaker = gym.make("ssac/Acrobot-v0", set={"env.max_torque": 20})
    assert weaker.action_space.high[0] == 20.0


def test_actions_are_clipped_to_the_limit():
    a, b = gym.make("ssac/Acrobot-v0"), gym.make("ssac/Acrobot-v0")
    init = [-math.pi / 2, 0.1, 0.0, 0.0]
    a.reset(options={"state": init})
    b.reset(options={"state": init})
    # Outside the Box on purpose: the environment clips as the library does.
    a.unwrapped.step(np.array([100.0], dtype=np.float32))
    b.unwrapped.step(np.array([25.0], dtype=np.float32))
    assert np.array_equal(a.unwrapped.state, b.unwrapped.state)


@pytest.mark.parametrize(
    "env_id,steps,kwargs",
    [
        ("ssac/Acrobot-v0", 50, {}),
        ("ssac/Acrobot-v0", 12, {"set": {"env.episode_steps": 12}}),
        ("ssac/Acrobot-v0", 7, {"set": {"env.episode_steps": 7, "criterion.lookback": 5}}),
        ("ssac/Pendulum-v0", 200, {}),
    ],
)
def test_truncated_exactly_at_the_episode_length(env_id, steps, kwargs):
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    for k in range(1, steps + 1):
        _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated
        assert truncated == (k == steps), f"step {k}"
        assert np.isfinite(reward)


def test_reset_is_seeded_and_draws_from_the_reset_distribution():
    env = gym.make("ssac/Acrobot-v0")
    o1, _ = env.reset(seed=5)
    s1 = env.unwrapped.state.copy()
    o2, _ = env.reset(seed=5)
    assert np.array_equal(o1, o2) and np.array_equal(s1, env.unwrapped.state)
    states = []
    for seed in range(200):
        env.reset(seed=seed)
        states.append(env.unwrapped.state.copy())
    states = np.array(states)
    # SPEC's reset: th1 in -pi/2 ± pi, th2 in ± pi, at rest.
    assert np.all(np.abs(states[:, 0] + math.pi / 2) <= math.pi)
    assert np.all(np.abs(states[:, 1]) <= math.pi)
    assert np.all(states[:, 2:] == 0.0)
    assert len(np.unique(states[:, 0])) == 200
    # Spread over the whole range, not a corner of it.
    assert states[:, 0].min() < -math.pi / 2 - 2.5 and states[:, 0].max() > -math.pi / 2 + 2.5


def test_state_is_raw_and_observation_wrapped():
    env = gym.make("ssac/Acrobot-v0")
    init = [-math.pi / 2 - 4 * math.pi, 3.5, 0.25, -0.5]
    obs, _ = env.reset(options={"state": init})
    assert np.array_equal(env.unwrapped.state, np.array(init))
    assert env.unwrapped.state.dtype == np.float64
    expected = _ssac.acrobot_observation(init)
    assert obs.dtype == np.float32
    assert np.array_equal(obs, np.array(expected, dtype=np.float32))
    assert 0.0 <= obs[0] < 2 * math.pi and -math.pi <= obs[1] < math.pi
    assert env.observation_space.contains(obs)


def test_pendulum_observation_and_state():
    env = gym.make("ssac/Pendulum-v0")
    obs, _ = env.reset(options={"state": [0.5, -0.3]})
    assert np.allclose(obs, [math.cos(0.5), math.sin(0.5), -0.3], atol=1e-7)
    assert np.array_equal(env.unwrapped.state, [0.5, -0.3])


def test_invalid_configuration_and_state_are_refused_with_the_key():
    with pytest.raises(ssac.SsacError, match="env.m2"):
        gym.make("ssac/Acrobot-v0", set={"env.m2": -1})
    with pytest.raises(ssac.SsacError, match="no_such_key|unknown"):
        gym.make("ssac/Acrobot-v0", set={"env.no_such_key": 1})
    env = gym.make("ssac/Acrobot-v0")
    with pytest.raises(ssac.SsacError, match="not finite"):
        env.reset(options={"state": [float("nan"), 0, 0, 0]})
    with pytest.raises(ssac.SsacError, match="expected 4"):
        env.reset(options={"state": [0, 0, 0]})
    with pytest.raises(ValueError, match="render_mode"):
        ssac.SsacEnv("acrobot", render_mode="ansi")


def test_the_configuration_changes_the_physics():
    heavy = gym.make("ssac/Acrobot-v0", set={"env.m2": 1.5})
    plain = gym.make("ssac/Acrobot-v0")
    init = [-math.pi / 2 + 0.3, 0.0, 0.0, 0.0]
    for env in (heavy, plain):
        env.reset(options={"state": init})
        env.step(np.array([0.0], dtype=np.float32))
    assert not np.allclose(heavy.unwrapped.state, plain.unwrapped.state)


@pytest.mark.parametrize("env_id", ssac.ENV_IDS)
def test_rgb_array_frames_pass_the_checker(env_id):
    env = gym.make(env_id, render_mode="rgb_array", width=200, height=160)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (160, 200, 3) and frame.dtype == np.uint8
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        check_env(env.unwrapped)
    assert env.metadata["render_fps"] == pytest.approx(1.0 / env.unwrapped._env.agent_dt)


def test_frames_show_the_acrobot_where_it_is():
    env = gym.make("ssac/Acrobot-v0", render_mode="rgb_array", width=240, height=240)

    def inked(state):
        env.reset(options={"state": state})
        f = env.render().astype(int)
        ink = (255 * 3 - f.sum(axis=2)) > 150  # clearly darker than the white background
        # Ignore the top rows, where the time and torque are written.
        return ink[40:120].sum(), ink[120:].sum()

    up_top, up_bottom = inked([math.pi / 2, 0, 0, 0])
    down_top, down_bottom = inked([-math.pi / 2, 0, 0, 0])
    assert up_top > 2 * down_top and down_bottom > 2 * up_bottom
    # Deterministic: the same state, the same picture.
    env.reset(options={"state": [0.3, 0.2, 0, 0]})
    a = env.render()
    env.reset(options={"state": [0.3, 0.2, 0, 0]})
    assert np.array_equal(a, env.render())
    env.step(np.array([10.0], dtype=np.float32))
    assert not np.array_equal(a, env.render())
