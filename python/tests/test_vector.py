"""The vector acrobot (`gymnasium.make_vec`): spaces, seeding, next-step autoreset, partial
resets, and agreement with the single environment."""

import math

import gymnasium as gym
import numpy as np
import pytest

import ssac


def make(n=4, **kw):
    return gym.make_vec("ssac/Acrobot-v0", num_envs=n, **kw)


def test_make_vec_gives_the_batched_acrobot():
    env = make(6)
    assert isinstance(env.unwrapped, ssac.AcrobotVectorEnv)
    assert env.num_envs == 6
    assert env.observation_space.shape == (6, 4)
    assert env.action_space.shape == (6, 1)
    assert env.single_action_space.high[0] == 25.0
    assert env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs, info = env.reset(seed=0)
    assert obs.shape == (6, 4) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    with pytest.raises(gym.error.Error, match="vector entry point"):
        gym.make_vec("ssac/Pendulum-v0", num_envs=2, vectorization_mode="vector_entry_point")
    # Systems without a batched implementation vectorise the usual way.
    pend = gym.make_vec("ssac/Pendulum-v0", num_envs=2, vectorization_mode="sync")
    assert pend.reset(seed=0)[0].shape == (2, 3)


def test_reset_is_seeded_and_environments_differ():
    a, b = make(8), make(8)
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    assert np.array_equal(oa, ob)
    assert len(np.unique(oa[:, 0])) == 8
    oc, _ = b.reset(seed=4)
    assert not np.array_equal(oa, oc)


def test_next_step_autoreset_after_the_time_limit():
    env = make(3)
    env.reset(seed=1)
    zeros = np.zeros((3, 1), dtype=np.float32)
    for k in range(1, 51):
        obs, rew, term, trunc, _ = env.step(zeros)
        assert not term.any()
        assert trunc.tolist() == [k == 50] * 3
    last = env.unwrapped.states.copy()
    obs, rew, term, trunc, _ = env.step(np.full((3, 1), 25.0, dtype=np.float32))
    # The step after the end resets: the action is ignored, reward 0, fresh states at rest.
    assert np.array_equal(rew, np.zeros(3)) and not trunc.any() and not term.any()
    s = env.unwrapped.states
    assert not np.allclose(s, last)
    assert np.all(s[:, 2:] == 0.0)
    assert np.all(np.abs(s[:, 0] + math.pi / 2) <= math.pi)
    # ... and the new episodes run their full length again.
    for k in range(1, 51):
        _, _, _, trunc, _ = env.step(zeros)
        assert trunc.tolist() == [k == 50] * 3


def test_partial_reset_keeps_the_other_environments():
    env = make(5)
    env.reset(seed=2)
    for _ in range(10):
        env.step(np.ones((5, 1), dtype=np.float32))
    before = env.unwrapped.states.copy()
    mask = np.array([True, False, False, True, False])
    obs, _ = env.reset(seed=9, options={"reset_mask": mask})
    after = env.unwrapped.states
    assert np.array_equal(after[~mask], before[~mask])
    assert not np.allclose(after[mask], before[mask])
    # Only the reset environments start a new 50-step episode.
    for k in range(1, 41):
        _, _, _, trunc, _ = env.step(np.zeros((5, 1), dtype=np.float32))
    assert trunc.tolist() == [False, True, True, False, True]


def test_lanes_match_single_environments():
    n = 10
    rng = np.random.default_rng(0)
    inits = np.column_stack(
        [rng.uniform(-4.7, 1.5, n), rng.uniform(-3, 3, n), np.zeros(n), np.zeros(n)]
    )
    vec = make(n)
    vec.reset(options={"states": inits})
    singles = [gym.make("ssac/Acrobot-v0") for _ in range(n)]
    for e, s in zip(singles, inits):
        e.reset(options={"state": s})
    for _ in range(20):
        a = rng.uniform(-25, 25, (n, 1)).astype(np.float32)
        obs, rew, _, _, _ = vec.step(a)
        for j, e in enumerate(singles):
            o, r, _, _, _ = e.step(a[j])
            assert np.array_equal(o, obs[j]) and r == rew[j]
            assert np.array_equal(e.unwrapped.state, vec.unwrapped.states[j])


def test_invalid_arguments_are_refused():
    with pytest.raises(ssac.SsacError, match="num_envs"):
        make(0)
    env = make(2)
    env.reset(seed=0)
    with pytest.raises(ssac.SsacError, match=r"\(2, 4\)"):
        env.reset(options={"states": np.zeros((3, 4))})
