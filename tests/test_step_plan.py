"""The single env's one-call step (envs._kernels.step_period / step_baseline through envs._plan)
against the separate path it replaces (FlightTaskCore.act, then evaluate_sense): the same floats."""

import copy
import inspect

import gymnasium as gym
import numpy as np
import pytest

import splitflyer_env
from splitflyer_env.envs import _kernels as K
from splitflyer_env.envs import _plan
from splitflyer_env.envs import core as core_mod

splitflyer_env.register_envs()

B, Q = "SplitFlyer/Bicopter-v0", "SplitFlyer/Quadcopter-v0"
CASES = [
    (B, dict(action_type="motor")),
    (B, dict(action_type="thrust_torque", domain_randomization=True)),
    (B, dict(action_type="residual", task="track", trajectory="random")),
    (B, dict(action_type="residual_acceleration", safety="envelope", task="track", trajectory="circle")),
    (B, dict(action_type="residual_acceleration", safety="geofence", residual_scale=1.0)),
    (Q, dict(action_type="thrust_torque")),
    (Q, dict(action_type="residual", task="track", trajectory="random")),
    (Q, dict(action_type="residual_acceleration", sensor_noise=False)),
]


def _twins(env_id, kwargs):
    a, b = gym.make(env_id, **kwargs).unwrapped, gym.make(env_id, **kwargs).unwrapped
    a.reset(seed=5)
    b.reset(seed=5)
    return a, b


def _run(a, b, steps, scale, seed=0):
    """Step ``a`` through env.step (the one-call path) and ``b`` through act + evaluate_sense."""
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        act = (scale * rng.standard_normal(a.core.act_dim)).astype(np.float32)
        a.step(act)
        b.core.act(act)
        b.core.evaluate_sense()
        assert np.array_equal(a.core.obs, b.core.obs)
        assert np.array_equal(a.core.ev, b.core.ev)
        assert np.array_equal(a.core.sim.state, b.core.sim.state)
        if a.core.ev[0, K.EV_TERM] or a.core.ev[0, K.EV_TRUNC]:
            a.reset()
            b.reset()


def test_plan_fields_are_the_kernels_arguments():
    for fields, kernel in ((_plan.PERIOD_PLAN_FIELDS, K.step_period), (_plan.BASELINE_PLAN_FIELDS, K.step_baseline)):
        assert tuple(inspect.signature(kernel.py_func).parameters)[1:] == fields


@pytest.mark.parametrize("env_id,kwargs", CASES)
def test_one_call_step_equals_the_separate_path(env_id, kwargs):
    a, b = _twins(env_id, kwargs)
    assert a.core._plan is not None  # the one-call path runs here
    _run(a, b, 120, 0.5)


def test_one_call_step_refills_a_reference_window(monkeypatch):
    # a window of 32 rows for a 300-step episode: refilled about every 30 steps, in the step before
    monkeypatch.setattr(core_mod, "FULL_TABLE_MAX_ROWS", 64)
    monkeypatch.setattr(core_mod, "WINDOW_CHUNK_ROWS", 32)
    kwargs = dict(action_type="residual", task="track", trajectory="circle_loop", max_episode_steps=300)
    a, b = _twins(B, kwargs)
    assert a.core.ref_window is not None and a.core._plan is not None
    bases = set()
    for k in range(5):
        _run(a, b, 30, 0.2, seed=k)
        bases.add(int(a.core.ref_window.base[0]))
        assert np.array_equal(a.core.ref_window.base, b.core.ref_window.base)
    assert len(bases) >= 4  # negative control: the window did move


def test_one_call_step_after_restore_and_copy():
    env = gym.make(B, action_type="residual").unwrapped
    env.reset(seed=1)
    acts = np.random.default_rng(2).uniform(-1, 1, (40, env.core.act_dim)).astype(np.float32)
    for a in acts[:10]:
        env.step(a)
    snap = env.get_state()
    twin = copy.deepcopy(env)
    first = [env.step(a)[0] for a in acts[10:]]
    env.set_state(snap)  # restored in place: the plan still sees the engine's arrays
    again = [env.step(a)[0] for a in acts[10:]]
    copied = [twin.step(a)[0] for a in acts[10:]]
    assert all(np.array_equal(x, y) and np.array_equal(x, z) for x, y, z in zip(first, again, copied))
    assert not np.array_equal(first[0], first[-1])  # negative control: the steps did something


def test_one_call_step_bad_action_changes_nothing():
    env = gym.make(B, action_type="thrust_torque").unwrapped
    env.reset(seed=0)
    state, obs = env.core.sim.state.copy(), env.core.obs.copy()
    with pytest.raises(ValueError, match=r"action\[1\] is .*nan.*: actions must be finite"):
        env.step(np.array([0.0, np.nan, 0.0], dtype=np.float32))
    assert np.array_equal(env.core.sim.state, state) and np.array_equal(env.core.obs, obs)
    assert env.core.step_count[0] == 0
    env.step(np.zeros(3, dtype=np.float32))  # negative control: a finite action steps
    assert env.core.step_count[0] == 1 and not np.array_equal(env.core.sim.state, state)


def test_one_call_step_entry_points_by_ndim_and_dtype():
    """The step's compiled entry point is kept per (ndim, dtype) of the action (called without
    numba's dispatcher): float32 and float64 actions, 1-D (a single env) and 2-D (a small vector
    batch), each get their own, and arrays it must not see (strided, other dtypes) take the
    separate path; every path gives the floats of act + evaluate_sense."""
    a, b = _twins(B, dict(action_type="thrust_torque"))
    rng = np.random.default_rng(3)
    kinds = [np.float32, np.float64]
    for t in range(40):
        act = 0.4 * rng.standard_normal(a.core.act_dim)
        if t % 4 == 3:
            given = np.repeat(act, 2)[::2]  # strided: not C-contiguous
        elif t % 4 == 2:
            given = act.astype(np.float16)
        else:
            given = act.astype(kinds[t % 2])
        a.core.act_evaluate_sense(given)
        b.core.act(np.ascontiguousarray(given))
        b.core.evaluate_sense()
        assert np.array_equal(a.core.obs, b.core.obs) and np.array_equal(a.core.sim.state, b.core.sim.state)
    assert set(a.core._plan_entries[1]) == {np.dtype(np.float32), np.dtype(np.float64)}
    # a vector batch below the parallel size (the plan's 2-D actions)
    va, vb = (gym.make_vec(B, num_envs=3, action_type="thrust_torque") for _ in range(2))
    va.reset(seed=4)
    vb.reset(seed=4)
    core_a, core_b = va.unwrapped._core, vb.unwrapped._core
    for t in range(20):
        act = (0.4 * rng.standard_normal((3, core_a.act_dim))).astype(kinds[t % 2])
        core_a.act_evaluate_sense(act)
        core_b.act(act)
        core_b.evaluate_sense()
        assert np.array_equal(core_a.obs, core_b.obs)
    assert set(core_a._plan_entries[2]) == {np.dtype(np.float32), np.dtype(np.float64)}
    assert not np.array_equal(core_a.obs[0], core_a.obs[1])  # negative control: the worlds differ
