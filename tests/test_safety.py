"""The residual's safety layer (splitflyer_env.task.safety, safety="geofence" / "envelope"): the
barrier and the tracking tube against their definitions, the identity where nothing is near (bit
for bit), a policy pushing at a wall kept inside the arena and one pushing off its reference kept
near it (negative controls: without the filter it leaves), both envs, batched == single."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest

import splitflyer_env  # noqa: F401
from splitflyer_env import splitflyer_v0
from splitflyer_env.task.safety import (
    GEOFENCE_MARGIN,
    GEOFENCE_RATE,
    TUBE,
    TUBE_LOOKAHEAD,
    apply_geofence,
    apply_safety,
    envelope,
    geofence,
    geofence_bounds,
    tube_gate,
)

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


def _fly(safety, push, steps=600, vehicle=BI, options=None, **kw):
    env = gym.make(vehicle, action_type="residual_acceleration", residual_scale=1.0, safety=safety, sensor_noise=False,
                   **kw).unwrapped
    env.reset(seed=0, options=options)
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


@pytest.mark.parametrize("safety", ["geofence", "envelope"])
def test_quadcopter_and_vector_env_and_copies(safety):
    """Quadcopter-v0 pushed at a wall stays in; a vector env of three worlds equals three single envs
    with the filter binding; a deepcopy continues bit for bit."""
    _, ended, _ = _fly(safety, (1, 0, 0), steps=1000, vehicle="SplitFlyer/Quadcopter-v0")
    assert ended is not None and not ended[1]
    kw = dict(action_type="residual_acceleration", residual_scale=1.0, safety=safety, max_episode_steps=300)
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
        gym.make(BI, action_type="motor", safety="envelope")
    with pytest.raises(ValueError, match="needs action_type='residual_acceleration'"):
        splitflyer_v0.parallel_env(action_type="thrust_torque", safety="geofence")


def test_tube_gate_is_its_definition():
    """g = clip((d1 - |e| - T |ve|) / (d1 - d0), 0, 1) written out per row: 1 inside the
    tube (the residual passed bit for bit), 0 beyond either edge, linear between; the compiled filter
    the envs run gives the numpy reference's floats."""
    (d0, d1), T = TUBE, TUBE_LOOKAHEAD
    rng = np.random.default_rng(3)
    n = 400
    pos, vel = rng.uniform(-1, 1, (n, 3)), rng.uniform(-1, 1, (n, 3))
    ref = np.concatenate([pos + rng.normal(0, 0.1, (n, 3)), vel + rng.normal(0, 0.1, (n, 3)), rng.normal(size=(n, 3))], 1)
    g = tube_gate(pos, vel, ref)
    for j in range(n):
        e = float(np.sqrt(sum((pos[j, i] - ref[j, i]) ** 2 for i in range(3))))
        ve = float(np.sqrt(sum((vel[j, i] - ref[j, 3 + i]) ** 2 for i in range(3))))
        assert g[j] == pytest.approx(min(max((d1 - e - T * ve) / (d1 - d0), 0.0), 1.0), abs=1e-12)
    assert 0 < np.mean(g == 1.0) < 1 and 0 < np.mean(g == 0.0) < 1 and np.any((g > 0) & (g < 1))
    r = rng.uniform(-10, 10, (n, 3))
    inside = g == 1.0
    out = envelope(r, pos, vel, ref, ARENA)
    assert np.array_equal(out[inside], geofence(r, pos, vel, ARENA)[inside])  # the tube's identity, bit for bit
    np.testing.assert_array_equal(out, geofence(r * g[:, None], pos, vel, ARENA))  # then the geofence
    assert not np.array_equal(out[~inside], geofence(r, pos, vel, ARENA)[~inside])  # negative control
    for _ in range(3):
        rr = rng.uniform(-10, 10, (n, 3))
        want = envelope(rr, pos, vel, ref, ARENA)
        apply_safety("envelope", rr, pos, vel, ref, ARENA)
        np.testing.assert_array_equal(rr, want)


def test_envelope_is_the_identity_near_the_reference_and_holds_a_pushing_policy_near_it():
    """Small residuals started at the hover point: the envelope's trajectory equals the unfiltered one
    bit for bit (the tube never binds there; from the default start's offset it does: negative
    control). A 1 g
    residual pushing sideways for the whole episode: inside the envelope the module stays near the
    tube's outer edge of its hover point (the residual's authority falls to 0 there and the baseline
    holds it, with its overshoot); without a filter it is pushed far off, and the geofence alone lets it ride its margin
    (negative controls)."""
    at_ref = {"position": [0.0, 0.0, 1.0], "velocity": [0.0, 0.0, 0.0], "tilt": [0.0, 0.0]}
    a, _, _ = _fly("envelope", None, options=at_ref)
    b, _, _ = _fly(None, None, options=at_ref)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(_fly("envelope", None)[0], _fly(None, None)[0])

    def worst_error(safety):
        xs, ended, env = _fly(safety, (1, 0, 0), steps=1000)
        return float(np.max(np.linalg.norm(xs[200:, 0:2] - env.core.ref[0, 0:2], axis=1))), ended

    err_env, ended = worst_error("envelope")
    assert ended is not None and not ended[1]
    assert err_env < TUBE[1] + 0.25, err_env  # the tube's outer edge and the calibrated baseline's overshoot
    assert worst_error("geofence")[0] > TUBE[1] + 0.5
    assert worst_error(None)[1][1]  # out of the arena


def test_envelope_in_the_multiagent_env_and_the_quadcopter():
    """splitflyer_v0's split modules and Quadcopter-v0 pushed at 1 g stay near their references inside
    the envelope (the baseline holds them at the tube's edge); the same pushes leave the arena
    without a filter (test_multiagent_split_modules_pushed_apart_stay_in)."""
    env = splitflyer_v0.parallel_env(split="start_split", action_type="residual_acceleration", residual_scale=1.0,
                                     safety="envelope", sensor_noise=False)
    env.reset(seed=0)
    worst = 0.0
    while env.agents:
        acts = {a: np.array([-1.0 if "_cw" in a else 1.0, 0.0, 0.0], np.float32) for a in env.agents}
        _, _, term, _, infos = env.step(acts)
        assert not any(term.values()), infos
        worst = max([worst] + [infos[a]["position_error"] for a in env.agents])
    assert worst < TUBE[1] + 0.1, worst
    xs, ended, env1 = _fly("envelope", (0, 1, 0), steps=1000, vehicle="SplitFlyer/Quadcopter-v0")
    assert ended is not None and not ended[1]
    assert np.max(np.linalg.norm(xs[200:, 0:2] - env1.core.ref[0, 0:2], axis=1)) < TUBE[1] + 0.05
