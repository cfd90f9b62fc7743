"""The paper report's lab disturbance as an env option (``disturbance=``): one implementation with
the scenarios, its statistics from their definition, its force on the body, seeding and bad input."""

from __future__ import annotations

import copy
import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import splitflyer_env  # noqa: F401  (registers the ids)
from splitflyer_env.disturbance import LAB_DISTURBANCE, Disturbance, DisturbanceProcess
from splitflyer_env.experiments import scenarios
from splitflyer_env.params import PhysicsModel

BI, QUAD = "SplitFlyer/Bicopter-v0", "SplitFlyer/Quadcopter-v0"
DT = 0.01


def test_scenarios_and_envs_share_one_implementation():
    assert scenarios.Disturbance is Disturbance
    assert scenarios.LAB_DISTURBANCE is LAB_DISTURBANCE
    env = gym.make(BI, disturbance="lab")
    assert env.unwrapped.config.disturbance == LAB_DISTURBANCE
    assert isinstance(env.unwrapped.core.weather.disturbance, DisturbanceProcess)
    assert gym.make(BI).unwrapped.core.weather.disturbance is None  # off by default
    assert PhysicsModel.parse("report") == PhysicsModel.paper().replace(ground_effect=True)  # the scenarios' model


def _forces(env_id, n, steps, d, seed=0):
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", disturbance=d,
                        sensor_noise=False, max_episode_steps=steps + 5)
    venv.reset(seed=seed)
    core = venv.unwrapped.core
    a = np.zeros((n, core.act_dim), np.float32)
    out = []
    for _ in range(steps):
        venv.step(a)
        out.append(core.sim.external_force / core.sim.mass[:, None])
    return np.array(out)  # (T, N, 3) m/s^2


def test_force_is_the_documented_ou_process():
    """a per axis: stationary std accel_std (vertical x vertical_ratio) from the first step, lag-k
    autocorrelation exp(-k dt / tau); the force is mass * a."""
    d = Disturbance(accel_std=0.4, tau=0.2, vertical_ratio=0.5)
    acc = _forces(BI, 64, 300, d)
    std = acc.reshape(-1, 3).std(axis=0)
    np.testing.assert_allclose(std, [0.4, 0.4, 0.2], rtol=0.08)
    np.testing.assert_allclose(acc[0].std(axis=0), [0.4, 0.4, 0.2], rtol=0.3)  # stationary at once, no ramp-up
    for lag in (1, 10, 20):
        x, y = acc[:-lag, :, 0].ravel(), acc[lag:, :, 0].ravel()
        assert np.corrcoef(x, y)[0, 1] == pytest.approx(math.exp(-lag * DT / d.tau), abs=0.05), lag
    # negative control: another correlation time is told apart
    assert abs(np.corrcoef(acc[:-10, :, 0].ravel(), acc[10:, :, 0].ravel())[0, 1] - math.exp(-10 * DT / 1.0)) > 0.2


def test_force_accelerates_the_body_by_force_over_mass():
    """Same seed with and without the disturbance, perfect sensors, motor action 0: after one period
    the velocity differs by a dt (the force is held over the period, a = F / m)."""
    kw = dict(action_type="motor", sensor_noise=False, start="hover")
    e0 = gym.make(QUAD, **kw)
    e1 = gym.make(QUAD, disturbance=Disturbance(accel_std=2.0, tau=1.0), **kw)
    e0.reset(seed=3)
    e1.reset(seed=3)
    np.testing.assert_array_equal(e0.unwrapped.state.velocity, e1.unwrapped.state.velocity)
    a = np.zeros(4, np.float32)
    e0.step(a)
    e1.step(a)
    core = e1.unwrapped.core
    acc = core.sim.external_force[0] / core.sim.mass[0]
    assert np.linalg.norm(acc) > 0.5
    dv = e1.unwrapped.state.velocity - e0.unwrapped.state.velocity
    np.testing.assert_allclose(dv, acc * DT, rtol=0.05, atol=2e-4)


def test_world_w_of_a_batch_is_the_single_env_seeded_s_plus_w():
    n, steps = 3, 40
    venv = gym.make_vec(BI, num_envs=n, vectorization_mode="vector_entry_point", disturbance="lab",
                        action_type="residual", task="track", trajectory="random", domain_randomization=True)
    venv.reset(seed=11)
    traj = []
    for _ in range(steps):
        o, *_ = venv.step(np.zeros((n, 3), np.float32))
        traj.append(o.copy())
    for w in range(n):
        env = gym.make(BI, disturbance="lab", action_type="residual", task="track", trajectory="random",
                       domain_randomization=True)
        env.reset(seed=11 + w)
        for k in range(steps):
            o, *_ = env.step(np.zeros(3, np.float32))
            np.testing.assert_array_equal(o, traj[k][w], err_msg=f"world {w} step {k}")


def test_same_seed_same_forces_and_copies_continue_exactly():
    env = gym.make(BI, disturbance="lab", task="track", trajectory="circle")
    env.reset(seed=5)
    a = np.zeros(3, np.float32)
    for _ in range(20):
        env.step(a)
    clones = [copy.deepcopy(env.unwrapped), pickle.loads(pickle.dumps(env.unwrapped))]
    state = env.unwrapped.get_state()
    ref = [env.step(a)[0] for _ in range(30)]
    env.unwrapped.set_state(state)
    again = [env.step(a)[0] for _ in range(30)]
    np.testing.assert_array_equal(ref, again)
    for c in clones:
        np.testing.assert_array_equal(ref, [c.step(a)[0] for _ in range(30)])
    # another seed, other forces
    e2 = gym.make(BI, disturbance="lab", task="track", trajectory="circle")
    e2.reset(seed=6)
    e2.step(a)
    env.reset(seed=5)
    env.step(a)
    assert not np.array_equal(e2.unwrapped.core.sim.external_force, env.unwrapped.core.sim.external_force)


@pytest.mark.parametrize("bad, match", [
    ("gale", "disturbance must be None, 'none', 'lab'"),
    ({"accel_std": -0.1}, "accel_std must be a non-negative number"),
    ({"accel_std": float("nan")}, "accel_std must be a non-negative number"),
    ({"accel_std": 100.0}, "accel_std=100.0 is above 50"),
    ({"tau": 0.0}, "tau must be positive"),
    ({"accel": 0.1}, "unknown keys \\['accel'\\]"),
    (0.15, "disturbance must be None"),
])
def test_bad_disturbance_is_refused_with_its_value(bad, match):
    with pytest.raises(ValueError, match=match):
        gym.make(BI, disturbance=bad)


def test_multiagent_env_feels_one_process_per_robot_through_the_split():
    """Docked: the quadcopter body gets m_quad a; after the mid-air split each module gets m_k a
    with the same a (one air flow per robot), continuing the same process; seeded."""
    from splitflyer_env import splitflyer_v0

    def run(seed):
        env = splitflyer_v0.parallel_env(split="midair", split_time=0.3, action_type="residual", disturbance="lab")
        obs, _ = env.reset(seed=seed)
        core = env.unwrapped.core
        wl = core.world
        out = []
        for _ in range(60):
            env.step({a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents})
            a = core.weather.disturbance.a[0].copy()
            if wl.docked[0]:
                np.testing.assert_allclose(wl.quad.sim.external_force[0], wl.quad.sim.mass[0] * a, rtol=1e-15)
            else:
                for m in range(2):
                    np.testing.assert_allclose(wl.modules.sim.external_force[m], wl.modules.sim.mass[m] * a, rtol=1e-15)
            out.append((bool(wl.docked[0]), a))
        return out

    a, b, c = run(1), run(1), run(2)
    assert a[0][0] and not a[-1][0]  # docked first, split later
    assert all(np.array_equal(x[1], y[1]) for x, y in zip(a, b))
    assert not np.array_equal(a[5][1], c[5][1])
    acc = np.array([x[1] for x in a])
    d = math.exp(-DT / LAB_DISTURBANCE.tau)  # one OU step per period, across the split too
    assert np.all(np.abs(acc[1:] - d * acc[:-1]) < 6 * math.sqrt(1 - d * d) * LAB_DISTURBANCE.accel_std)
