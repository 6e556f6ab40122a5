"""The chain systems (RealAIGym acrobot and pendubot, cart-pole, double and triple cart-pole,
the paper's acrobot in the pivot family) as Gymnasium environments: one id per built-in
system, the CLI's physics (`ssac simulate --env NAME --json`, states to 1e-12), termination
at the rail, the batched vector environment, overrides and frames."""

import json

import gymnasium as gym
import numpy as np
import pytest

import ssac
from ssac import _ssac

TOL = 1e-12
CHAIN_IDS = {name: env_id for env_id, name, _ in _ssac.systems()}
CHAINS = list(_ssac.builtin_systems())


def env_id(name):
    return f"ssac/{CHAIN_IDS[name]}"


def test_every_builtin_system_has_a_gymnasium_id():
    assert set(CHAINS) <= set(CHAIN_IDS), set(CHAINS) - set(CHAIN_IDS)
    for name in CHAINS:
        spec = gym.spec(env_id(name))
        assert spec.kwargs == {"system": name}
        assert spec.vector_entry_point == "ssac.envs:SsacVectorEnv"


def random_case(env, seed):
    """A start near hanging and a random input sequence, some of it beyond the limit."""
    rng = np.random.default_rng(seed)
    u = env.unwrapped._env.action_limit
    env.reset(seed=seed)
    init = env.unwrapped.state + rng.uniform(-0.3, 0.3, env.unwrapped.state.shape)
    inputs = rng.uniform(-1.2 * u, 1.2 * u, env.unwrapped.episode_steps).astype(np.float32)
    return init, inputs


def simulate(cli, tmp_path, name, init, inputs):
    f = tmp_path / "inputs.json"
    f.write_text(json.dumps([float(t) for t in inputs]))
    init_arg = "--init=" + ",".join(repr(float(x)) for x in init)
    return cli("simulate", "--env", name, init_arg, "--torques", str(f), "--json")


@pytest.mark.parametrize("name", CHAINS)
def test_single_env_matches_ssac_simulate(cli, tmp_path, name):
    env = gym.make(env_id(name))
    init, inputs = random_case(env, 11)
    ref = simulate(cli, tmp_path, name, init, inputs)
    env.reset(options={"state": init})
    states, obs, rewards = [], [], []
    for u in inputs:
        o, r, term, trunc, _ = env.unwrapped.step(np.array([u]))
        states.append(env.unwrapped.state)
        obs.append(o)
        rewards.append(r)
        if term:
            break
    assert len(states) == len(ref["states"])
    d = np.abs(np.array(states) - np.array(ref["states"])).max()
    assert d <= TOL, f"{name}: max |state - CLI| = {d}"
    assert np.abs(np.array(rewards) - ref["rewards"]).max() <= TOL
    assert np.array_equal(np.array(obs), np.array(ref["observations"], dtype=np.float32))
    assert term == ref["terminated"]


def test_the_cart_leaving_the_rail_terminates_and_the_time_limit_truncates():
    env = gym.make("ssac/CartPole-v0")
    env.reset(seed=0)
    x_max = 2.4
    for k in range(1, 201):
        _, _, term, trunc, _ = env.step(np.array([10.0], dtype=np.float32))
        if term:
            break
    assert term and not trunc and k < 200
    assert abs(env.unwrapped.state[0]) > x_max
    # No input: the cart stays on the rail and the episode is truncated at 200 steps.
    env.reset(seed=0)
    for k in range(1, 201):
        _, _, term, trunc, _ = env.step(np.array([0.0], dtype=np.float32))
        assert not term
        assert trunc == (k == 200), k


def test_overrides_are_the_systems_fields_and_refused_otherwise(tmp_path):
    weak = gym.make("ssac/CartPole-v0", set={"env.u_max": 4, "env.episode_steps": 90})
    assert weak.action_space.high[0] == 4.0
    assert weak.unwrapped.episode_steps == 90
    with pytest.raises(ssac.SsacError, match="env.max_torque.*u_max"):
        gym.make("ssac/CartPole-v0", set={"env.max_torque": 4})
    with pytest.raises(ssac.SsacError, match="preset"):
        gym.make("ssac/DoubleCartPole-v0", preset="paper")
    with pytest.raises(ssac.SsacError, match="u_max"):
        gym.make("ssac/CartPole-v0", set={"env.u_max": -1})
    # A system of the user's own, from its TOML file.
    spec = tmp_path / "pole.toml"
    spec.write_text(
        'name = "my-pole"\nfamily = "cart"\nm = [0.2]\nl = [0.5]\nlc = [0.25]\n'
        "inertia = [0.004]\ng = 9.81\nm_cart = 0.8\nx_max = 1.0\nu_max = 5.0\n"
        'integrator = "rk4"\ndt = 0.01\nsubsteps = 2\nepisode_steps = 60\n'
    )
    mine = ssac.SsacEnv(system=str(spec))
    assert mine.system == "my-pole" and mine.episode_steps == 60
    assert mine.observation_space.shape == (4,)


@pytest.mark.parametrize("name", ["cartpole", "triple-cartpole", "pendubot-realaigym"])
def test_vector_env_agrees_with_the_single_env_in_every_lane(name):
    n = 10  # a full SIMD register of 8 and a partial one
    vec = gym.make_vec(env_id(name), num_envs=n)
    assert isinstance(vec.unwrapped, ssac.SsacVectorEnv)
    single = gym.make(env_id(name))
    dim = single.unwrapped.state.shape[0]
    assert vec.observation_space.shape == (n, dim)
    cases = [random_case(single, 50 + j) for j in range(n)]
    inits = np.array([c[0] for c in cases])
    vec.reset(options={"states": inits})
    assert np.array_equal(vec.unwrapped.states, inits)
    steps = 40
    lanes = []
    for k in range(steps):
        a = np.array([c[1][k] for c in cases], dtype=np.float32).reshape(n, 1)
        _, _, term, trunc, _ = vec.step(a)
        lanes.append(vec.unwrapped.states)
        if term.any():
            break
    lanes = np.array(lanes)
    for j, (init, inputs) in enumerate(cases):
        single.reset(options={"state": init})
        for k in range(len(lanes)):
            single.unwrapped.step(np.array([inputs[k]]))
            # The SIMD sin/cos differs from libm's in the last bit; chaos grows it a little.
            d = np.abs(single.unwrapped.state - lanes[k, j]).max()
            assert d <= 1e-9, f"{name} env {j} step {k}: {d}"


def test_vector_env_autoresets_a_terminated_cart():
    vec = gym.make_vec("ssac/CartPole-v0", num_envs=3)
    vec.reset(seed=2)
    push = np.array([[10.0], [0.0], [0.0]], dtype=np.float32)
    for _ in range(200):
        _, _, term, trunc, _ = vec.step(push)
        if term.any():
            break
    assert term.tolist() == [True, False, False] and not trunc.any()
    obs, rew, term, trunc, _ = vec.step(push)
    # The step after the end: the pushed cart starts afresh near the centre, reward 0.
    assert rew[0] == 0.0 and not term[0]
    assert abs(vec.unwrapped.states[0, 0]) < 0.1
    assert abs(vec.unwrapped.states[1, 0]) < 2.4


def test_frames_show_the_cart_and_its_rail():
    env = gym.make("ssac/CartPole-v0", render_mode="rgb_array", width=200, height=200)
    env.reset(options={"state": [-1.0, 3.1, 0.0, 0.0]})
    left = env.render()
    env.reset(options={"state": [1.0, 3.1, 0.0, 0.0]})
    right = env.render()
    assert left.shape == (200, 200, 3) and left.dtype == np.uint8
    # The hanging pole (the dark pixels below the rail) moves with the cart: from the left
    # half of the frame to the right half.
    def pole_columns(frame):
        dark = frame[110:].astype(int).max(axis=2) < 160
        return np.nonzero(dark.any(axis=0))[0]

    assert 0 < len(pole_columns(left)) and 0 < len(pole_columns(right))
    assert pole_columns(left).max() < 100 < pole_columns(right).min()
    # The rail: a horizontal line through the middle, wider than the cart's travel.
    drawn = (left[90:111].astype(int).max(axis=2) < 230).sum(axis=1)
    assert drawn.max() > 120, drawn


@pytest.mark.parametrize("name", ["double-cartpole", "pendubot-realaigym"])
def test_rollout_of_a_chain_system_is_ssac_simulate(cli, tmp_path, name):
    env = gym.make(env_id(name))
    init, inputs = random_case(env, 5)
    ref = simulate(cli, tmp_path, name, init, inputs)
    r = ssac.rollout(inputs, init, env=name)
    assert set(r) == set(ref)
    for key in ("observations", "states", "rewards", "torques", "balance_controller"):
        assert np.array_equal(r[key], np.array(ref[key])), key
    for key in ("return", "balanced", "terminated", "criterion", "policy", "init", "state"):
        assert r[key] == ref[key], key
    # The LQR from near the top, as `ssac simulate --env NAME --controller lqr`.
    near = [0.05] + [0.0] * (len(init) - 1)
    ref = cli("simulate", "--env", name, "--init=" + ",".join(map(repr, near)),
              "--controller", "lqr", "--json")
    r = ssac.rollout("lqr", near, env=name)
    assert np.array_equal(r["states"], np.array(ref["states"])) and r["balanced"]
    with pytest.raises(ssac.SsacError, match="lqr"):
        ssac.rollout("energy", near, env=name)
    with pytest.raises(ssac.SsacError, match="init has"):
        ssac.rollout("lqr", [0.0], env=name)


def test_train_drives_a_chain_system_run(tmp_path):
    run = ssac.train(algo="sac-paper", out=tmp_path / "cp", env="cartpole", seed=0, steps=1500,
                     set={"sac_paper.learning_starts": 500})
    ev = json.loads((run / "eval.json").read_text())
    assert ev["system"] == "cartpole" and ev["algo"] == "sac-paper" and ev["env_steps"] == 1500
    assert (run / "system.toml").exists()
    # A chain-system run loads as its actor on its own system, and rolls out as the CLI does.
    ctrl = ssac.load(run)
    assert (ctrl.env, ctrl.obs_dim, ctrl.switched, ctrl.gate) == ("cartpole", 4, False, None)
    hanging = [0.0, np.pi, 0.0, 0.0]
    r = ssac.rollout(ctrl, hanging)
    u = ctrl.policy.act(r["observations"][:-1])
    # Batched here, one at a time there: float32 network sums in another order.
    assert np.allclose(u[:, 0], r["torques"][1:], rtol=0, atol=1e-5)


def test_a_chain_ssac_run_loads_and_rolls_out_as_the_cli(tmp_path, cli):
    run = ssac.train(algo="ssac", out=tmp_path / "cp", env="cartpole", seed=1, steps=40000,
                     set={"ssac_chain.gate.data_steps": 1000000,
                          "ssac_chain.gate.pretrain_epochs": 200,
                          "ssac_chain.sac.learning_starts": 5000})
    ctrl = ssac.load(run)
    assert (ctrl.env, ctrl.obs_dim, ctrl.switched) == ("cartpole", 4, True)
    lqr = cli("lqr", "--env", "cartpole", "--json")
    assert np.array_equal(ctrl.K, np.array(lqr["K"])) and np.array_equal(ctrl.goal, np.zeros(4))
    # Near the top: the gate hands over to the LQR (a short run does not swing up yet).
    near = [0.3, 0.2, 0.0, 0.0]
    ref = cli("simulate", "--env", "cartpole", "--run", str(run),
              "--init=" + ",".join(map(repr, near)), "--json")
    for source in (ctrl, run, str(run)):
        r = ssac.rollout(source, near)
        for key in ("observations", "states", "torques", "balance_controller"):
            assert np.array_equal(r[key], np.array(ref[key])), key
        assert r["balanced"] == ref["balanced"] and r["system"] == "cartpole"
    # Step by step, as the evaluation runs it: who is in charge, and the held input.
    obs = np.vstack([np.array(near)[None], r["observations"][:-1]])
    ctrl.reset()
    for k, o in enumerate(obs):
        balance, u = ctrl.act(o)
        assert balance == r["balance_controller"][k], k
        if not balance:
            assert u == r["torques"][k], k
    assert r["balance_controller"].any(), "the gate hands the top to the LQR"
    g = ctrl.gate(obs)
    assert g.shape == (len(obs),) and ((g >= 0) & (g <= 1)).all() and g.max() > 0.9
    # Every substep on request, and the plant changed by `set` (the LQR stays the run's).
    hanging = [0.0, np.pi, 0.0, 0.0]
    sub = ssac.rollout(ctrl, hanging, substeps=True)
    assert sub["substeps"]["states"].shape == (5 * len(sub["states"]), 4)
    assert np.array_equal(sub["substeps"]["states"][4::5], sub["states"])
    heavy = ssac.rollout(ctrl, hanging, set={"env.m_cart": 1.5})
    ref = cli("simulate", "--env", "cartpole", "--run", str(run), "--set", "env.m_cart=1.5",
              "--init=" + ",".join(map(repr, hanging)), "--json")
    assert np.array_equal(heavy["states"], np.array(ref["states"]))
    with pytest.raises(ssac.SsacError, match="trained on cartpole"):
        ssac.rollout(ctrl, [0.0] * 6, env="double-cartpole")
