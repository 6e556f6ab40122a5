"""Same physics as the CLI: torque sequences rolled out in Python (single and vector
environments, and `ssac.rollout`) against `ssac simulate --json`; the Pendulum against
Gymnasium's own Pendulum-v1."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import ssac

TOL = 1e-12


def simulate_torques(cli, tmp_path, init, torques, *extra):
    f = tmp_path / "torques.json"
    # float32 torques: the Gymnasium action space is float32, and each converts exactly.
    f.write_text(json.dumps([float(t) for t in torques]))
    init_arg = "--init=" + ",".join(repr(float(x)) for x in init)
    return cli(*extra, "simulate", init_arg, "--torques", str(f), "--json")


def random_case(seed, steps=50):
    rng = np.random.default_rng(seed)
    torques = rng.uniform(-30, 30, steps).astype(np.float32)  # some beyond the ±25 limit
    init = [-math.pi / 2 + rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi),
            rng.uniform(-2, 2), rng.uniform(-2, 2)]
    return init, torques


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_single_env_matches_ssac_simulate(cli, tmp_path, seed):
    init, torques = random_case(seed)
    ref = simulate_torques(cli, tmp_path, init, torques)
    env = gym.make("ssac/Acrobot-v0")
    env.reset(options={"state": init})
    states, obs, rewards, truncs = [], [], [], []
    for t in torques:
        o, r, _, tr, _ = env.unwrapped.step(np.array([t]))
        states.append(env.unwrapped.state)
        obs.append(o)
        rewards.append(r)
        truncs.append(tr)
    states = np.array(states)
    assert states.shape == (50, 4)
    d = np.abs(states - np.array(ref["states"])).max()
    assert d <= TOL, f"max |state - CLI| = {d}"
    assert np.abs(np.array(rewards) - ref["rewards"]).max() <= TOL
    assert np.array_equal(np.array(obs), np.array(ref["observations"], dtype=np.float32))
    assert truncs == [False] * 49 + [True]
    # Chaotic enough that the comparison means something: the motion is not small.
    assert np.ptp(states[:, 0]) > 1.0


def test_vector_env_matches_ssac_simulate_in_every_lane(cli, tmp_path):
    n = 11  # one full SIMD register of 8 and a partial one
    cases = [random_case(100 + j) for j in range(n)]
    env = gym.make_vec("ssac/Acrobot-v0", num_envs=n)
    assert isinstance(env.unwrapped, ssac.AcrobotVectorEnv)
    env.reset(options={"states": np.array([c[0] for c in cases])})
    torques = np.array([c[1] for c in cases]).T  # steps x n
    states = []
    for k, a in enumerate(torques):
        _, _, _, truncated, _ = env.step(a.reshape(n, 1))
        states.append(env.unwrapped.states)
        assert truncated.tolist() == [k == 49] * n
    states = np.array(states)  # steps x n x 4
    for j, (init, tq) in enumerate(cases):
        ref = simulate_torques(cli, tmp_path, init, tq)
        d = np.abs(states[:, j] - np.array(ref["states"])).max()
        assert d <= TOL, f"env {j}: max |state - CLI| = {d}"


def test_rollout_of_torques_is_ssac_simulate_exactly(cli, tmp_path):
    init, torques = random_case(7, steps=30)
    ref = simulate_torques(cli, tmp_path, init, torques)
    r = ssac.rollout(torques, init)
    assert set(r) == set(ref)
    for key in ("observations", "states", "rewards", "torques", "balance_controller"):
        assert np.array_equal(r[key], np.array(ref[key])), key
    for key in ("return", "balanced", "criterion", "policy", "init"):
        assert r[key] == ref[key], key
    # Overrides mean the same as the CLI's --set.
    ref = simulate_torques(cli, tmp_path, init, torques, "--set", "env.m2=1.2")
    r = ssac.rollout(torques, init, set={"env.m2": 1.2})
    assert np.array_equal(r["states"], np.array(ref["states"]))


def test_pendulum_is_gymnasiums_pendulum_v1():
    # Gymnasium (NumPy 2) computes the torque terms in float32 (the action's type), the library
    # in float64: the two agree to float32 rounding, not to the bit.
    ours = gym.make("ssac/Pendulum-v0").unwrapped
    theirs = gym.make("Pendulum-v1").unwrapped
    rng = np.random.default_rng(3)
    ours.reset(seed=0)
    theirs.reset(seed=0)
    th, thdot = 2.5, -0.7
    ours.reset(options={"state": [th, thdot]})
    theirs.state = np.array([th, thdot])
    worst = 0.0
    for _ in range(200):
        a = rng.uniform(-3, 3, 1).astype(np.float32)
        o1, r1, _, _, _ = ours.step(a)
        o2, r2, _, _, _ = theirs.step(a)
        worst = max(worst, np.abs(ours.state - theirs.state).max())
        assert abs(r1 - float(r2)) <= 1e-5
        assert np.allclose(o1, o2, atol=1e-5)
    assert worst <= 1e-6, worst  # measured 1.7e-7
