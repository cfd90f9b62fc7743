"""The builds for batches below ``SOA_MIN_LANES`` worlds (``*_alone``: the single env, one arena).

They are the serial kernels compiled with :data:`~splitflyer_env.dynamics.WORLD_AT_A_TIME` in
place of the block functions, so they carry none of the physics lanes' code (most of a single
env's first-step compile time on a cold cache). Below ``SOA_MIN_LANES`` worlds no block has lanes,
so they must give the serial builds' floats, and the envs of such batches must pick them.
"""

from __future__ import annotations

import types

import gymnasium as gym
import numpy as np
import pytest
from numba.core.registry import CPUDispatcher

import splitflyer_env  # noqa: F401  (registers the envs)
from splitflyer_env import dynamics, onboard, world
from splitflyer_env.controllers import firmware
from splitflyer_env.envs import _kernels, _plan

LANE_CODE = {dynamics.block_lanes, dynamics.block_load, dynamics.block_steps}
ALONE = [  # (alone build, the serial build it stands for)
    (onboard.control_period_alone, onboard.control_period_serial),
    (firmware.firmware_period_alone, firmware.firmware_period_serial),
    (_kernels.step_period_alone, _kernels.step_period),
    (_kernels.step_baseline_alone, _kernels.step_baseline),
    (_plan.run_period_plan_alone, _plan.run_period_plan),
    (_plan.run_baseline_plan_alone, _plan.run_baseline_plan),
    (world.run_rig_period_plan_alone, world.run_rig_period_plan),
]


def _reachable(dispatcher) -> set:
    """Every numba dispatcher that ``dispatcher``'s function can call: the globals its code names
    (and its nested code objects name), followed through their own functions."""
    seen, todo = set(), [dispatcher]
    while todo:
        d = todo.pop()
        if d in seen:
            continue
        seen.add(d)
        fn = d.py_func
        codes, names = [fn.__code__], set()
        while codes:
            c = codes.pop()
            names.update(c.co_names)
            codes.extend(k for k in c.co_consts if isinstance(k, types.CodeType))
        todo.extend(v for n in names if isinstance(v := fn.__globals__.get(n), CPUDispatcher))
    return seen


@pytest.mark.parametrize("alone,serial", ALONE, ids=lambda d: d.py_func.__name__)
def test_alone_builds_reach_no_lane_code(alone, serial):
    """No path of an alone build reaches the block functions; negative control: its serial build does."""
    assert not (_reachable(alone) & LANE_CODE), alone.py_func.__name__
    assert _reachable(serial) >= LANE_CODE, serial.py_func.__name__
    assert alone.py_func.__code__ is serial.py_func.__code__  # the same source, only the callees rebound


def _trace(env, actions):
    out = []
    for a in actions:
        obs, rew, term, trunc, _ = env.step(a)
        out.append((np.array(obs, copy=True), np.array(rew, copy=True), np.array(term), np.array(trunc)))
        if np.ndim(term) == 0 and (term or trunc):  # the single env (the vector env resets itself)
            env.reset()
    return out


def _serial_runner(core):
    """Put ``core`` (an env's FlightTaskCore) on the serial build of its plan runner."""
    core._run_plan = {_plan.run_period_plan_alone: _plan.run_period_plan,
                      _plan.run_baseline_plan_alone: _plan.run_baseline_plan}[core._run_plan]
    core._plan_entries = ({}, {}, {})


@pytest.mark.parametrize("num_envs", [1, 2])
@pytest.mark.parametrize("action_type", ["motor", "thrust_torque", "residual", "residual_acceleration"])
def test_small_batches_take_the_alone_builds_with_the_serial_floats(action_type, num_envs):
    """A single env and a 2-world vector env step through the alone runners, with the floats of the
    serial runners (the same seed and actions, 120 steps through resets). Negative control: from
    SOA_MIN_LANES worlds the vector env keeps the serial runner."""
    kwargs = dict(action_type=action_type, domain_randomization=True, max_episode_steps=50)

    def make():
        if num_envs == 1:
            return gym.make("SplitFlyer/Bicopter-v0", **kwargs)
        return gym.make_vec("SplitFlyer/Bicopter-v0", num_envs=num_envs, vectorization_mode="vector_entry_point",
                            **kwargs)

    traces = []
    for serial in (False, True):
        env = make()
        env.reset(seed=3)
        core = env.unwrapped._core
        assert core._run_plan in (_plan.run_period_plan_alone, _plan.run_baseline_plan_alone)
        if serial:
            _serial_runner(core)
        shape = env.action_space.shape
        actions = np.random.default_rng(7).uniform(-0.3, 0.3, (120, *shape)).astype(np.float32)
        traces.append(_trace(env, actions))
        env.close()
    for a, b in zip(*traces):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    venv = gym.make_vec("SplitFlyer/Bicopter-v0", num_envs=dynamics.SOA_MIN_LANES,
                        vectorization_mode="vector_entry_point", **kwargs)
    assert venv.unwrapped._core._run_plan in (_plan.run_period_plan, _plan.run_baseline_plan)


def test_one_arena_rigs_take_the_alone_period(monkeypatch):
    """splitflyer_v0 at one arena runs its rigs' periods through the alone runner, with the serial
    runner's floats (monkeypatched in: the same seed and actions)."""
    from splitflyer_env import splitflyer_v0

    def run():
        env = splitflyer_v0.parallel_env(action_type="thrust_torque", split="midair")
        env.reset(seed=5)
        rng = np.random.default_rng(2)
        out = []
        for _ in range(150):
            if not env.agents:
                env.reset()
            acts = {a: rng.uniform(-0.2, 0.2, env.action_space(a).shape).astype(np.float32) for a in env.agents}
            obs, rew, *_ = env.step(acts)
            out.append((sorted(obs.items()), sorted(rew.items())))
        w = env.unwrapped._core.world
        assert all(r._alone for r in (w.quad, w.modules))
        return out

    calls = []
    real = world.entry_point
    monkeypatch.setattr(world, "entry_point", lambda disp, *a: calls.append(disp) or real(disp, *a))
    a = run()
    assert world.run_rig_period_plan_alone in calls and world.run_rig_period_plan not in calls
    monkeypatch.setattr(world, "run_rig_period_plan_alone", world.run_rig_period_plan)
    calls.clear()
    b = run()
    assert world.run_rig_period_plan in calls
    for (oa, ra), (ob, rb) in zip(a, b):
        assert [k for k, _ in oa] == [k for k, _ in ob] and ra == rb
        for (_, x), (_, y) in zip(oa, ob):
            np.testing.assert_array_equal(x, y)
