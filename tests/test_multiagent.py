"""The multi-agent SplitFlyer env: PettingZoo API, the split, decentralisation, batching, SB3."""

from __future__ import annotations

import numpy as np
import pytest
from _ma_oracle import ma_slots
from pettingzoo.test import api_test, parallel_api_test, render_test

from splitflyer_env import QuadParams, splitflyer_v0
from splitflyer_env.multiagent.core import MultiAgentTaskCore, make_multiagent_config
from splitflyer_env.multiagent.vector import SplitFlyerMultiAgentVectorEnv
from splitflyer_env.world import SplitFlyerWorld

AGENTS = ["bicopter_cw", "bicopter_ccw"]


def zeros(env):
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}


@pytest.mark.parametrize("action_type", ["motor", "thrust_torque", "residual", "residual_acceleration"])
def test_pettingzoo_api(action_type):
    parallel_api_test(splitflyer_v0.parallel_env(action_type=action_type, max_episode_steps=120), num_cycles=150)
    api_test(splitflyer_v0.env(action_type=action_type, max_episode_steps=80), num_cycles=100)


def test_render_and_spaces_identity():
    render_test(lambda render_mode=None: splitflyer_v0.env(render_mode=render_mode, max_episode_steps=10))
    env = splitflyer_v0.parallel_env(render_mode="rgb_array", split="start_split")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (400, 400, 3) and frame.std() > 0
    assert env.observation_space("bicopter_cw") is env.observation_space("bicopter_cw")
    assert env.possible_agents == AGENTS
    assert env.state().shape == env.state_space.shape


def test_swarm_agent_names():
    env = splitflyer_v0.parallel_env(num_robots=3, split="never")
    obs, _ = env.reset(seed=1)
    assert env.possible_agents == [f"bicopter_{m}_{k}" for k in range(3) for m in ("cw", "ccw")]
    assert set(obs) == set(env.possible_agents)
    # the robots hover side by side, robot_spacing apart along y
    y = env.world.quad.sim.position[:, 1]
    assert np.allclose(np.diff(y), 0.8, atol=0.25)


def test_bad_input():
    env = splitflyer_v0.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="missing.*bicopter_ccw"):
        env.step({"bicopter_cw": np.zeros(3)})
    with pytest.raises(ValueError, match="unknown agent.*bicopter_x"):
        env.step({**zeros(env), "bicopter_x": np.zeros(3)})
    with pytest.raises(ValueError, match="bicopter_cw.*shape"):
        env.step({"bicopter_cw": np.zeros(2), "bicopter_ccw": np.zeros(3)})
    with pytest.raises(ValueError, match="bicopter_ccw.*finite"):
        env.step({"bicopter_cw": np.zeros(3), "bicopter_ccw": np.array([0.0, np.nan, 0.0])})
    with pytest.raises(ValueError, match="split must be one of"):
        splitflyer_v0.parallel_env(split="sideways")
    with pytest.raises(ValueError, match="unknown keyword"):
        splitflyer_v0.parallel_env(splt="midair")
    with pytest.raises(ValueError, match="split_on_request"):
        splitflyer_v0.parallel_env(split="never", split_on_request=True)


def test_seeded_determinism_many_steps():
    def run():
        env = splitflyer_v0.parallel_env(action_type="residual", domain_randomization=True)
        obs, _ = env.reset(seed=123)
        rng = np.random.default_rng(5)
        out = []
        for _ in range(400):
            if not env.agents:
                break
            obs, rew, *_ = env.step({a: 0.1 * rng.standard_normal(3) for a in env.agents})
            out.append(np.concatenate([obs[a] for a in sorted(obs)] + [[rew[a] for a in sorted(rew)]]))
        return np.array(out)

    a, b = run(), run()
    assert a.shape[0] > 300
    np.testing.assert_array_equal(a, b)


def test_midair_split_conserves_momentum():
    """Linear and angular momentum of modules + attachment just after the split equal the
    quadcopter's just before it (the split is instantaneous; thrust/gravity act over dt only)."""
    qp = QuadParams()
    w = SplitFlyerWorld(qp, 1)
    w.reset_docked([0], position=(0.0, 0.0, 1.0), velocity=(0.3, -0.2, 0.1), body_rates=(0.4, -0.3, 2.0),
                   thrusts=(qp.weight / 4,) * 4)
    xq = w.quad.sim.state[0].copy()
    Rq = w.quad.sim.rotation[0]
    L_quad = Rq @ (qp.inertia_matrix @ xq[10:13]) + qp.mass * np.cross(xq[0:3], xq[3:6])
    P_quad = qp.mass * xq[3:6]
    w.split([0])
    assert not w.docked[0] and w.module_alive[0].all()
    xm = w.modules.sim.state
    P = sum(m.mass * xm[k, 3:6] for k, m in enumerate((qp.cw, qp.ccw))) + qp.attachment_mass * w.attachment_velocity[0]
    L = qp.attachment_mass * np.cross(w.attachment_position[0], w.attachment_velocity[0])
    for k, m in enumerate((qp.cw, qp.ccw)):
        R = w.modules.sim.rotation[k]
        L += R @ (m.inertia_matrix @ xm[k, 10:13]) + m.mass * np.cross(xm[k, 0:3], xm[k, 3:6])
    np.testing.assert_allclose(P, P_quad, atol=1e-12)
    np.testing.assert_allclose(L, L_quad, atol=1e-12)
    # negative control: dropping the attachment breaks the momentum balance
    assert np.abs(P - qp.attachment_mass * w.attachment_velocity[0] - P_quad).max() > 1e-5
    # boards survive: each module's fused yaw is its quad board's
    np.testing.assert_array_equal(w.modules._psi[:, 0], w.quad._psi[0])


def test_docked_decentralisation():
    """Docked, an agent's action moves only its own module's motors, and its observation holds
    nothing of the other board (changing the other board's gyro bias leaves it unchanged)."""
    env = splitflyer_v0.parallel_env(split="never", action_type="motor", sensor_noise=False)
    env.reset(seed=0)
    sim = env.world.quad.sim
    env.step({"bicopter_cw": np.array([0.5, -0.5]), "bicopter_ccw": np.zeros(2)})
    f = sim.thrusts[0]
    hover = QuadParams().hover_thrust_per_motor
    assert f[0] > hover * 1.05 and f[1] < hover * 0.95  # CW's motors moved
    np.testing.assert_allclose(f[2:], hover, rtol=1e-9)  # CCW's untouched
    # observation: perturb board 1 (CCW) only -> CW's observation is unchanged
    obs_ref = []
    for bias in (0.0, 0.5):
        e = splitflyer_v0.parallel_env(split="never", action_type="thrust_torque", sensor_noise=False)
        e.reset(seed=3)
        e.world.quad._bias[0, 1] = bias
        e.world.quad._gyro[0, 1] += bias
        o, *_ = e.step(zeros(e))
        obs_ref.append(o)
    np.testing.assert_array_equal(obs_ref[0]["bicopter_cw"], obs_ref[1]["bicopter_cw"])
    assert not np.array_equal(obs_ref[0]["bicopter_ccw"], obs_ref[1]["bicopter_ccw"])  # negative control


def test_observation_meaning_and_mode():
    """Observation entries against an independent computation (perfect sensors, no latency)."""
    env = splitflyer_v0.parallel_env(split="midair", split_time=0.5, action_type="residual", sensor_noise=False)
    obs, infos = env.reset(seed=2)
    assert infos["bicopter_cw"]["mode"] == "docked"
    core = env.core
    x = env.world.quad.sim.state[0]
    S = ma_slots("residual")
    np.testing.assert_allclose(obs["bicopter_cw"][S["pos"]], x[0:3] - np.array([0.0, 0.0, 1.0]), atol=1e-6)
    np.testing.assert_allclose(obs["bicopter_cw"][S["mode"]], 0.0)
    np.testing.assert_allclose(obs["bicopter_cw"][S["tts"]], 0.5, atol=1e-6)  # time to the split
    R = env.world.rotations()[0]
    for k, a in enumerate(AGENTS):
        np.testing.assert_allclose(obs[a][S["z"]], R[k][:, 2], atol=1e-6)
        np.testing.assert_allclose(obs[a][S["x"]], R[k][:, 0], atol=1e-6)
    # the CCW module is turned 90 deg about z: its x axis differs from the CW's
    assert np.abs(obs["bicopter_cw"][S["x"]] - obs["bicopter_ccw"][S["x"]]).max() > 0.5
    for _ in range(60):
        obs, rew, term, trunc, infos = env.step(zeros(env))
    assert infos["bicopter_cw"]["mode"] == "split" and obs["bicopter_cw"][S["mode"]] == 1.0
    xm = env.world.modules.sim.state
    ref = core.ref[0]
    for k, a in enumerate(AGENTS):
        np.testing.assert_allclose(obs[a][S["pos"]], xm[k, 0:3] - ref[k, 0:3], atol=1e-6)
        err = np.linalg.norm(xm[k, 0:3] - ref[k, 0:3])
        assert infos[a]["reward_tracking"] == pytest.approx(np.exp(-err / 0.2), rel=1e-9)
        assert rew[a] == pytest.approx(infos[a]["reward_tracking"] + infos[a]["reward_effort"]
                                       + infos[a]["reward_tilt"], rel=1e-12)


def test_baseline_flies_midair_split():
    """The built-in per-module baseline (residual 0) through the public API: docked hover,
    mid-air release, both modules detect their spin, switch to the bicopter law and hover
    at their own points, no crash."""
    env = splitflyer_v0.parallel_env(split="midair", action_type="residual", episode_length=8.0)
    env.reset(seed=0)
    while env.agents:
        obs, rew, term, trunc, infos = env.step(zeros(env))
        assert not any(term.values()), infos
    core = env.core
    assert all(sw.mode[0] == 1 for sw in core.software)  # bicopter law on both
    x = env.world.modules.sim.state
    goal = core.module_goal()[0]
    assert np.linalg.norm(x[:, 0:3] - goal, axis=1).max() < 0.25
    assert x[0, 12] > 15 and x[1, 12] < -15  # each spins its own way


def test_sequential_experiment_through_env():
    """The paper's sequential experiment (split on the floor, launch platforms) end to end."""
    env = splitflyer_v0.parallel_env(split="ground", action_type="residual", sensor_noise=True)
    env.reset(seed=0)
    airborne_both = 0
    while env.agents:
        obs, rew, term, trunc, infos = env.step(zeros(env))
        assert not any(term.values()), infos
        w = env.world
        if not w.docked[0]:
            z = w.modules.sim.position[:, 2]
            airborne_both += int(np.all(z > 0.1))
    assert airborne_both * 0.01 > 20.0  # paper: both bicopters airborne together for over 20 s


@pytest.mark.parametrize("action_type, steps", [("motor", 60), ("thrust_torque", 60), ("residual", 60),
                                                 ("residual", 150)])
def test_batched_equals_single(action_type, steps):
    """Arena w of the batch == a parallel env seeded s + w, bit for bit, through the split, the
    time limit and the same-step reset (residual: the baseline's compiled per-world laws compute
    the same floats whatever the batch size; the longer episodes go through the released modules'
    quadcopter law and their switch to the bicopter law)."""
    kw = dict(action_type=action_type, domain_randomization=True, max_episode_steps=steps, split_time=0.3)
    W = 3
    venv = SplitFlyerMultiAgentVectorEnv(W, **kw)
    obs, _ = venv.reset(seed=10)
    envs = [splitflyer_v0.parallel_env(**kw) for _ in range(W)]
    first = [e.reset(seed=10 + w)[0] for w, e in enumerate(envs)]
    for w in range(W):
        for i, a in enumerate(AGENTS):
            np.testing.assert_array_equal(obs[w, i], first[w][a])
    rng = np.random.default_rng(0)
    switched = np.zeros((W, 2), dtype=bool)
    for _ in range(steps + 10):  # through the time limit and the same-step reset
        act = 0.3 * rng.standard_normal((W, 2, venv.core.act_dim))
        obs, rew, term, trunc, info = venv.step(act)
        switched |= np.stack([sw.mode == 1 for sw in venv.core.software], axis=1)
        for w, e in enumerate(envs):
            o, r, te, tr, _ = e.step({a: act[w, i] for i, a in enumerate(AGENTS) if a in e.agents})
            for i, a in enumerate(AGENTS):
                if a in o:
                    expect = info["final_obs"][w, i] if info["reset"][w] else obs[w, i]
                    np.testing.assert_array_equal(expect, o[a])
                    assert rew[w, i] == np.float32(r[a]) and term[w, i] == te[a] and trunc[w, i] == tr[a]
            if not e.agents:
                e.reset(seed=None)
    if action_type == "residual" and steps > 100:
        assert switched.all()  # every released module reached the bicopter law


def test_core_rejects_bad_worlds():
    with pytest.raises(ValueError, match="num_envs"):
        MultiAgentTaskCore(make_multiagent_config(), 0)


def test_sb3_adapter_ppo_smoke():
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env  # noqa: F401
    from stable_baselines3.common.vec_env import VecEnv

    from splitflyer_env.multiagent.vector import make_sb3_multiagent_vec_env

    venv = make_sb3_multiagent_vec_env(num_envs=4, seed=0, action_type="thrust_torque", max_episode_steps=30)
    assert isinstance(venv, VecEnv) and venv.num_envs == 8
    obs = venv.reset()
    assert obs.shape == (8, venv.observation_space.shape[0])
    done_seen = False
    for _ in range(35):
        obs, rew, dones, infos = venv.step(np.zeros((8, 3), np.float32))
        if dones.any():
            i = int(np.flatnonzero(dones)[0])
            assert "terminal_observation" in infos[i] and infos[i]["TimeLimit.truncated"]
            assert "episode" in infos[i]
            done_seen = True
    assert done_seen
    model = sb3.PPO("MlpPolicy", venv, n_steps=16, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(256)


@pytest.mark.parametrize("action_type", ["thrust_torque", "residual", "residual_acceleration"])
def test_state_restore_and_copies_continue_exactly(action_type):
    """get_state/set_state (same env, another instance), pickle and deepcopy continue bit for
    bit through the mid-air split, with noise and domain randomisation on."""
    import copy
    import pickle

    kw = dict(action_type=action_type, domain_randomization=True, split_time=0.5)
    env = splitflyer_v0.parallel_env(**kw)
    env.reset(seed=4)
    rng = np.random.default_rng(1)
    for _ in range(20):
        env.step({a: 0.05 * rng.standard_normal(3) for a in env.agents})
    snap = env.get_state()
    clones = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    other = splitflyer_v0.parallel_env(**kw)
    other.reset(seed=99)
    other.set_state(snap)
    acts = [{a: 0.05 * rng.standard_normal(3) for a in env.possible_agents} for _ in range(80)]

    def run(e):
        out = []
        for ac in acts:
            if not e.agents:
                break
            o, r, *_ = e.step({a: ac[a] for a in e.agents})
            out.append(np.concatenate([o[a] for a in sorted(o)] + [[r[a] for a in sorted(r)]]))
        return np.array(out)

    ref = run(env)
    assert len(ref) > 40 and not env.world.docked[0]  # the split happened in the replayed part
    env.set_state(snap)
    for e in [env, other, *clones]:
        np.testing.assert_array_equal(run(e), ref)
    with pytest.raises(ValueError, match="other arguments"):
        splitflyer_v0.parallel_env(action_type=action_type).set_state(snap)


@pytest.mark.parametrize("split, action_type", [("ground", "thrust_torque"), ("midair", "motor")])
def test_baseline_policy_from_observations(split, action_type):
    """splitflyer_v0.BaselinePolicy (each agent's own observation only) flies the paper's
    sequential experiment and the mid-air split through the public API, no termination."""
    env = splitflyer_v0.parallel_env(split=split, action_type=action_type)
    policy = splitflyer_v0.BaselinePolicy(env)
    need = 20.0 if split == "ground" else 5.0

    def fly(act):
        obs, _ = env.reset(seed=0)
        policy.reset()
        together, ended = 0, False
        while env.agents:
            obs, rew, term, trunc, infos = env.step(act(obs))
            ended |= any(term.values())
            w = env.world
            together += int(not w.docked[0] and np.all(w.modules.sim.position[:, 2] > 0.1))
        return together * env.core.dt, ended

    together, ended = fly(policy)
    assert not ended and together > need
    # negative control: holding action 0 (hover thrust, no feedback) does not fly the experiment
    together, ended = fly(lambda obs: {a: np.zeros(env.action_space(a).shape, np.float32) for a in obs})
    assert ended or together < need


def test_downwash_is_not_modelled():
    """Stated modelling choice (splitflyer_env.world): a module's forces do not depend on where
    the other module is, e.g. directly above it (in its wake) or far away."""
    def lower_module_after(upper_xy):
        w = SplitFlyerWorld(QuadParams(), 1, sensors=None)
        w.reset_split([0], position=np.array([[upper_xy[0], upper_xy[1], 1.3], [0.0, 0.0, 1.0]]),
                      thrusts=(0.13, 0.13))
        for _ in range(20):
            w.step_motors(np.full((1, 2, 2), 0.13))
        return w.modules.sim.state[1].copy(), w.modules.sim.wrench(1)

    above, far = lower_module_after((0.0, 0.0)), lower_module_after((1.0, 1.0))
    np.testing.assert_array_equal(above[0], far[0])
    np.testing.assert_array_equal(above[1], far[1])
    # negative control: the same comparison sees a change of the module's own command
    w = SplitFlyerWorld(QuadParams(), 1)
    w.reset_split([0], position=np.array([[0.0, 0.0, 1.3], [0.0, 0.0, 1.0]]), thrusts=(0.13, 0.13))
    for _ in range(20):
        w.step_motors(np.array([[[0.13, 0.13], [0.131, 0.13]]]))
    assert not np.array_equal(w.modules.sim.state[1], above[0])


def test_attachment_falls_freely_and_rests_on_the_floor():
    w = SplitFlyerWorld(QuadParams(), 1)
    w.reset_docked([0], position=(0.0, 0.0, 1.0), velocity=(0.2, 0.0, 0.0), thrusts=(QuadParams().weight / 4,) * 4)
    w.split([0])
    p0, v0 = w.attachment_position[0].copy(), w.attachment_velocity[0].copy()
    dt, g = 0.01, QuadParams().gravity
    for k in range(1, 31):
        w.step_motors(np.full((1, 2, 2), 0.13))
        t = k * dt
        np.testing.assert_allclose(w.attachment_position[0], p0 + v0 * t - [0, 0, 0.5 * g * t * t], atol=1e-12)
    for _ in range(100):
        w.step_motors(np.full((1, 2, 2), 0.13))
    assert w.attachment_position[0, 2] == 0.0 and np.all(w.attachment_velocity[0] == 0.0)


@pytest.mark.parametrize("split, start", [("start_split", "launch_platform"), ("start_split", "hand_throw"),
                                          ("never", "hand_throw"), ("never", "launch_platform")])
def test_reset_start_options_fly_with_the_baseline(split, start):
    """The Gymnasium envs' starts as reset options: each module on its own spinning launch
    platform (it lifts off once its thrust exceeds its weight), thrown by hand at ~26 rad/s, or
    the quadcopter thrown / standing on the floor; the baseline recovers to the hover points."""
    env = splitflyer_v0.parallel_env(split=split, action_type="residual", episode_length=8.0)
    env.reset(seed=1, options={"start": start})
    w = env.world
    if start == "launch_platform":
        z0 = (w.modules.sim.position[:, 2] if split == "start_split" else w.quad.sim.position[:, 2])
        assert np.all(z0 < 0.05)  # on the floor
        if split == "start_split":
            assert np.all(w.modules.sim.on_platform)
            np.testing.assert_allclose(w.modules.sim.platform_target, [10.0, -10.0])
    else:
        wz = w.modules.sim.body_rates[:, 2] if split == "start_split" else w.quad.sim.body_rates[:, 2]
        assert (np.all(np.abs(wz) > 20) and wz[0] > 0 > wz[1]) if split == "start_split" else np.all(np.abs(wz) <= 2)
    while env.agents:
        _, _, term, _, infos = env.step(zeros(env))
        assert not any(term.values()), infos
    err = [infos[a]["position_error"] for a in infos]
    assert max(err) < 0.3, err
    with pytest.raises(ValueError, match="start must be one of"):
        env.reset(seed=1, options={"start": "catapult"})


def test_render_axes_stay_fixed_through_a_split():
    """The arena view does not rescale as the bodies move (a video would jump): the axis limits are
    those of the first frame through the split and the modules' move apart, and they hold the
    arena's hover and module points."""
    env = splitflyer_v0.parallel_env(render_mode="rgb_array", split="midair", split_time=0.2, sensor_noise=False)
    env.reset(seed=0)
    env.render()
    r = env.unwrapped._renderer if hasattr(env.unwrapped, "_renderer") else env._renderer
    limits = (r.ax.get_xlim(), r.ax.get_ylim(), r.ax.get_zlim())
    for _ in range(150):
        env.step({a: np.zeros(3, np.float32) for a in env.agents})
    frame = env.render()
    assert frame.shape[2] == 3
    assert (r.ax.get_xlim(), r.ax.get_ylim(), r.ax.get_zlim()) == limits
    (x0, x1), (y0, y1) = limits[0], limits[1]
    for p in np.concatenate([env.core.hover, env.core.goal.reshape(-1, 3)]):
        assert x0 < p[0] < x1 and y0 < p[1] < y1
    env.close()
