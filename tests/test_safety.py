"""The residual's safety layer (splitflyer_env.task.safety, safety="geofence"): the barrier against
its definition, the identity where no wall is near (bit for bit), a policy pushing at a wall kept
inside the arena (negative control: without the filter it leaves), both envs, batched == single."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest

import splitflyer_env  # noqa: F401
from splitflyer_env import splitflyer_v0
from splitflyer_env.task.safety import GEOFENCE_MARGIN, GEOFENCE_RATE, apply_geofence, geofence, geofence_bounds

BI = "SplitFlyer/Bicopter-v0"
ARENA = (1.5, 1.5, 2.5)


def test_bounds_are_the_exponential_barrier():
    """hi = w^2 (X - m - p) - 2 w v per axis, lo = -w^2 (X - m + p) - 2 w v (no floor bound), written
    out; the filter passes a residual inside them unchanged and clips one outside to the bound."""
    p = np.array([[0.2, -1.0, 2.0], [1.3, 0.0, 0.5]])
    v = np.array([[0.5, -0.2, 0.1], [0.0, 0.0, 0.0]])
    w, m = GEOFENCE_RATE, GEOFENCE_MARGIN
    lo, hi = geofence_bounds(p, v, ARENA)
    X = np.array(ARENA) - m
    np.testing.assert_allclose(hi, w * w * (X - p) - 2 * w * v, rtol=1e-15)
    np.testing.assert_allclose(lo[:, :2], (-w * w * (X + p) - 2 * w * v)[:, :2], rtol=1e-15)
    assert np.all(np.isneginf(lo[:, 2]))
    inside = 0.5 * (np.maximum(lo, -5) + hi)
    assert np.array_equal(geofence(inside, p, v, ARENA), inside)  # identity, bit for bit
    big = np.full((2, 3), 50.0)
    np.testing.assert_array_equal(geofence(big, p, v, ARENA), hi)
    np.testing.assert_array_equal(geofence(-big, p, v, ARENA)[:, :2], lo[:, :2])
    assert hi[1, 0] < 0  # past the margin: the barrier pulls back
    # the compiled in-place filter the envs run gives the numpy reference's floats
    rng = np.random.default_rng(0)
    for _ in range(5):
        pp, vv, rr = rng.uniform(-2, 2, (50, 3)), rng.uniform(-2, 2, (50, 3)), rng.uniform(-20, 20, (50, 3))
        want = geofence(rr, pp, vv, ARENA)
        apply_geofence(rr, pp, vv, ARENA)
        np.testing.assert_array_equal(rr, want)


def _fly(safety, push, steps=600, vehicle=BI, **kw):
    env = gym.make(vehicle, action_type="residual_acceleration", residual_scale=1.0, safety=safety, sensor_noise=False,
                   **kw).unwrapped
    env.reset(seed=0)
    xs, ended = [], None
    rng = np.random.default_rng(1)
    for k in range(steps):
        a = np.asarray(push, np.float32) if push is not None else rng.uniform(-0.05, 0.05, 3).astype(np.float32)
        _, _, te, tr, info = env.step(a)
        xs.append(env.core.sim.state[0].copy())
        if te or tr:
            ended = (k, info["out_of_arena"])
            break
    return np.array(xs), ended, env


def test_identity_where_no_wall_is_near():
    """Small residuals at the arena's centre: the trajectory with the geofence equals the one without
    it bit for bit (the bounds never bind there)."""
    a, _, _ = _fly("geofence", None)
    b, _, _ = _fly(None, None)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("push", [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1)])
def test_a_policy_pushing_at_a_wall_stays_in_the_arena(push):
    """A 1 g residual straight at a wall (or the ceiling) for the whole episode: with the geofence the
    module stays inside the arena to its time limit; without it, it leaves (negative control)."""
    _, ended, env = _fly("geofence", push, steps=1000)
    assert ended is not None and not ended[1], ended  # truncated, not out of the arena
    assert np.all(np.abs(env.core.sim.state[0, 0:2]) < 1.5) and env.core.sim.state[0, 2] < 2.5
    _, ended_off, _ = _fly(None, push, steps=1000)
    assert ended_off is not None and ended_off[1], ended_off


def test_quadcopter_and_vector_env_and_copies():
    """Quadcopter-v0 pushed at a wall stays in; a vector env of three worlds equals three single envs
    with the filter binding; a deepcopy continues bit for bit."""
    _, ended, _ = _fly("geofence", (1, 0, 0), steps=1000, vehicle="SplitFlyer/Quadcopter-v0")
    assert ended is not None and not ended[1]
    kw = dict(action_type="residual_acceleration", residual_scale=1.0, safety="geofence", max_episode_steps=300)
    venv = gym.make_vec(BI, num_envs=3, vectorization_mode="vector_entry_point", **kw)
    venv.reset(seed=4)
    singles = [gym.make(BI, **kw) for _ in range(3)]
    for i, e in enumerate(singles):
        e.reset(seed=4 + i)
    push = np.array([[1, 0, 0], [0, -1, 0], [0.3, 0.3, 0]], np.float32)
    for _ in range(200):
        vo, *_ = venv.step(push)
        for i, e in enumerate(singles):
            so, *_ = e.step(push[i])
            np.testing.assert_array_equal(vo[i], so)
    clone = copy.deepcopy(singles[0])
    for _ in range(50):
        np.testing.assert_array_equal(clone.step(push[0])[0], singles[0].step(push[0])[0])


def test_multiagent_split_modules_pushed_apart_stay_in():
    """splitflyer_v0, residual_acceleration: both split modules pushed outwards along x at 1 g stay
    inside the arena with the geofence (the modules' own hover points are 0.5 m from the centre) and
    leave without it."""
    def run(safety):
        env = splitflyer_v0.parallel_env(split="start_split", action_type="residual_acceleration", residual_scale=1.0,
                                         safety=safety, sensor_noise=False)
        env.reset(seed=0)
        out = set()
        while env.agents:
            acts = {a: np.array([-1.0 if "_cw" in a else 1.0, 0.0, 0.0], np.float32) for a in env.agents}
            _, _, term, _, infos = env.step(acts)
            out |= {a for a in term if term[a] and infos[a]["out_of_arena"]}
        return out

    assert run("geofence") == set()
    assert run(None)  # negative control


def test_safety_argument_is_validated():
    with pytest.raises(ValueError, match="needs action_type='residual_acceleration'"):
        gym.make(BI, action_type="residual", safety="geofence")
    with pytest.raises(ValueError, match="safety"):
        gym.make(BI, action_type="residual_acceleration", safety="cbf")
    with pytest.raises(ValueError, match="needs action_type='residual_acceleration'"):
        splitflyer_v0.parallel_env(action_type="thrust_torque", safety="geofence")
