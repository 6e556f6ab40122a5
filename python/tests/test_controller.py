"""`ssac.load` and `ssac.rollout`: a trained run's policy and gate against an independent numpy
forward pass of `model.safetensors`, the switched controller against its own rollout, and
rollouts against `ssac simulate --json`."""

import math

import numpy as np
import pytest

import ssac
from conftest import mlp_forward, read_safetensors

DOWN = [-math.pi / 2, 0.0, 0.0, 0.0]
NEAR_TOP = [1.5, 0.1, 0.0, 0.0]


def sample_obs(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [rng.uniform(0, 2 * math.pi, n), rng.uniform(-math.pi, math.pi, n),
         rng.uniform(-5, 5, n), rng.uniform(-10, 10, n)]
    )


def test_ssac_policy_and_gate_are_the_networks_of_model_safetensors(ssac_run):
    c = ssac.load(ssac_run)
    assert c.name == "ssac" and c.env == "acrobot" and c.switched
    assert c.run_dir == ssac_run
    t = read_safetensors(ssac_run / "model.safetensors")
    obs = sample_obs(1000)
    x = obs.astype(np.float32)
    torque = 25.0 * np.tanh(mlp_forward(t, "policy", x)[:, :1].astype(np.float64))
    assert c.policy.act(obs).shape == (1000, 1)
    assert np.abs(c.policy.act(obs) - torque).max() <= 1e-4  # f32 forward passes
    assert c.policy.act(obs[0]).shape == (1,)
    g = 1.0 / (1.0 + np.exp(-mlp_forward(t, "gate", x)[:, 0].astype(np.float64)))
    assert np.abs(c.gate(obs) - g).max() <= 1e-5
    assert isinstance(c.gate(obs[0]), float)
    assert (c.gate.on, c.gate.off) == (0.8, 0.5)  # the default deployed hysteresis
    # The gate was trained: it tells the top from hanging down.
    assert c.gate(ssac.envs._ssac.acrobot_observation(NEAR_TOP)) > c.gate.on
    assert c.gate(ssac.envs._ssac.acrobot_observation(DOWN)) < c.gate.off


def test_ssac_lqr_is_the_cli_lqr_deployed(ssac_run, cli):
    # The trained policy runs the LQR of `[lqr]` with Q's angle block times the run's
    # `ssac.deploy_lqr_angle_weight` (2 by default; the paper's Q is block diagonal).
    c = ssac.load(ssac_run)
    q = [[2000.0, -1000.0, 0.0, 0.0], [-1000.0, 2000.0, 0.0, 0.0],
         [0.0, 0.0, 1000.0, -500.0], [0.0, 0.0, -500.0, 1000.0]]
    deployed = cli("--set", f"lqr.q={q}", "lqr", "--json")
    assert np.allclose(c.K, deployed["K"], rtol=1e-12, atol=0)
    assert np.allclose(c.goal, [math.pi / 2, 0, 0, 0])
    paper = cli("lqr", "--json")
    assert not np.allclose(c.K, paper["K"], rtol=1e-3)


def test_rollout_of_a_run_is_ssac_simulate_run_exactly(ssac_run, cli):
    for init in (DOWN, NEAR_TOP):
        ref = cli("simulate", "--init=" + ",".join(map(repr, init)), "--run", str(ssac_run), "--json")
        by_dir = ssac.rollout(ssac_run, init)
        by_controller = ssac.rollout(ssac.load(ssac_run), init)
        for r in (by_dir, by_controller):
            assert set(r) == set(ref)
            for key in ("observations", "states", "rewards", "torques", "balance_controller"):
                assert np.array_equal(r[key], np.array(ref[key])), key
            assert r["return"] == ref["return"] and r["balanced"] == ref["balanced"]
    # From near the top the gate hands over at once and the LQR balances.
    assert by_dir["balance_controller"].all() and by_dir["balanced"]


def test_switched_controller_step_by_step_is_the_rollout(ssac_run):
    c = ssac.load(ssac_run)
    for init in (DOWN, NEAR_TOP, [0.9, 0.6, 1.0, -1.0]):
        r = ssac.rollout(c, init, substeps=True)
        c.reset()
        obs = ssac.envs._ssac.acrobot_observation(init)
        for k in range(len(r["rewards"])):
            balance, torque = c.act(obs)
            assert balance == r["balance_controller"][k], f"step {k}"
            if not balance:
                assert torque == r["torques"][k]
            else:
                # The LQR's first substep torque at this observation.
                assert torque == r["substeps"]["torques"][20 * k]
            obs = r["observations"][k]


def test_lqr_acts_every_substep_in_rollouts(ssac_run):
    r = ssac.rollout(ssac_run, [1.4, 0.3, 0.0, 0.0], substeps=True)
    sub = r["substeps"]
    steps = len(r["rewards"])
    assert sub["torques"].shape == (20 * steps,) and sub["states"].shape == (20 * steps, 4)
    assert np.allclose(sub["time"], 0.01 * np.arange(1, 20 * steps + 1))
    per_step = sub["torques"].reshape(steps, 20)
    assert np.allclose(per_step.mean(axis=1), r["torques"], atol=1e-12)
    on = r["balance_controller"]
    assert on.any()
    # Under the LQR the torque changes within an agent step; under the swing-up it is held.
    assert np.ptp(per_step[on], axis=1).max() > 1e-3
    assert np.all(np.ptp(per_step[~on], axis=1) == 0.0)
    assert np.array_equal(sub["states"][19::20], r["states"])


def test_sac_run_loads_as_a_policy_without_gate(sac_run, cli):
    c = ssac.load(sac_run)
    assert c.name == "sac" and not c.switched and c.gate is None and c.K is None
    t = read_safetensors(sac_run / "model.safetensors")
    obs = sample_obs(200, seed=1)
    torque = 25.0 * np.tanh(mlp_forward(t, "policy", obs.astype(np.float32))[:, :1].astype(np.float64))
    assert np.abs(c.policy.act(obs) - torque).max() <= 1e-4
    ref = cli("simulate", "--init=" + ",".join(map(repr, DOWN)), "--run", str(sac_run), "--json")
    r = ssac.rollout(c, DOWN)
    assert np.array_equal(r["states"], np.array(ref["states"]))
    assert not r["balance_controller"].any()


def test_builtin_controllers_roll_out_as_the_cli(cli):
    for name in ("energy", "lqr", "zero"):
        ref = cli("simulate", "--init=" + ",".join(map(repr, DOWN)), "--controller", name, "--json")
        c = ssac.controller(name)
        assert c.policy is None and c.name == ref["policy"]
        r = ssac.rollout(c, DOWN)
        assert np.array_equal(r["states"], np.array(ref["states"])), name
        assert np.array_equal(r["balance_controller"], np.array(ref["balance_controller"]))
    with pytest.raises(ssac.SsacError, match="unknown controller"):
        ssac.controller("pid")


def test_errors_name_the_problem(tmp_path, sac_run):
    with pytest.raises(ssac.SsacError, match="not a run directory"):
        ssac.load(tmp_path)
    with pytest.raises(ssac.SsacError, match="not finite"):
        ssac.rollout(sac_run, [math.nan, 0, 0, 0])
    with pytest.raises(ssac.SsacError, match="4 numbers"):
        ssac.rollout(sac_run, [0, 0])
    with pytest.raises(ssac.SsacError, match="steps = 0"):
        ssac.rollout([1.0, 2.0], DOWN, steps=0)
    with pytest.raises(ValueError, match="expected"):
        ssac.load(sac_run).policy.act(np.zeros(3))
