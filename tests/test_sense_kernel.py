"""The batch's evaluate_sense in one compiled call (envs._kernels.sense_serial / sense_parallel:
worlds in blocks of SENSE_BLOCK, a prange in the parallel build) against the Python path it
replaces (the rig's mocap sample, the reference, the baseline's ground tick or, with the
residual_acceleration types, the measurement held for the next act's tick, evaluate_observe):
the same floats in every world, whichever block it falls in."""

import gymnasium as gym
import numpy as np
import pytest

import splitflyer_env
from splitflyer_env.envs import _kernels as K
from splitflyer_env.envs import core as core_mod

splitflyer_env.register_envs()

B, Q = "SplitFlyer/Bicopter-v0", "SplitFlyer/Quadcopter-v0"


def _twins(kwargs, n, mode="NextStep", env_id=B):
    """Two vector envs of the same arguments and seed; the second's core takes the Python path."""
    envs = [gym.make_vec(env_id, num_envs=n, autoreset_mode=mode, **kwargs) for _ in range(2)]
    assert envs[0].unwrapped._core._sense is not None
    envs[1].unwrapped._core._sense = None
    for e in envs:
        e.reset(seed=11)
    return envs


def _arrays(core):
    rig = core.rig
    held = () if core._held is None else tuple(getattr(core._held, f) for f in core_mod._HELD_FIELDS)
    return held + (core.obs, core.ev, core.base_u, core.nonfinite, core.sim.state, core.ref, core.ref_la, rig._psi, rig._vel,
            rig._meas.position, rig._meas.rotation, rig._meas.xi, rig._meas.psi, rig._heads, rig._pos_buf,
            rig.rng.state)


def _assert_same(a, b):
    for x, y in zip(_arrays(a.unwrapped._core), _arrays(b.unwrapped._core)):
        assert np.array_equal(x, y, equal_nan=True)


def _run(a, b, steps, scale, seed=0):
    rng = np.random.default_rng(seed)
    n, m = a.unwrapped._core.N, a.unwrapped._core.act_dim
    for _ in range(steps):
        act = (scale * rng.standard_normal((n, m))).astype(np.float32)
        ra, rb = a.step(act), b.step(act)
        for x, y in zip(ra[:4], rb[:4]):
            assert np.array_equal(x, y)
        assert ra[4].keys() == rb[4].keys()
        _assert_same(a, b)


@pytest.mark.parametrize("kwargs,n,mode", [
    (dict(action_type="motor"), 70, "NextStep"),  # 3 blocks, the last one short; the table
    (dict(action_type="residual", task="track", trajectory="random"), 70, "NextStep"),  # the tick, random reference
    (dict(action_type="residual", domain_randomization=True, max_episode_steps=40, residual_scale=1.0), 33, "SameStep"),
    (dict(action_type="thrust_torque", task="track", trajectory="circle"), 40, "Disabled"),
    (dict(action_type="residual", task="track", trajectory="circle"), 5, "NextStep"),  # the serial build
    # residual_acceleration: the held measurement; the headline's env (random reference, DR, lab gusts, platform)
    (dict(action_type="residual_acceleration", task="track", trajectory="random", domain_randomization=True,
          disturbance="lab", start=["hover", "launch_platform"], residual_scale=1.0), 70, "NextStep"),
    (dict(action_type="residual_acceleration", max_episode_steps=40, safety="geofence"), 33, "SameStep"),
    (dict(action_type="residual_acceleration", task="track", trajectory="circle"), 5, "NextStep"),  # serial
])
def test_sense_kernel_equals_the_python_path(kwargs, n, mode):
    a, b = _twins(kwargs, n, mode)
    kernel = a.unwrapped._core._sense[0]
    assert kernel is (K.sense_parallel if n >= 16 else K.sense_serial)
    _run(a, b, 60, 0.6)


@pytest.mark.parametrize("kwargs,n", [
    (dict(action_type="residual_acceleration", task="track", trajectory="random"), 40),
    (dict(action_type="motor"), 20),
])
def test_quadcopter_sense_kernel_equals_the_python_path(kwargs, n):
    a, b = _twins(kwargs, n, env_id=Q)
    _run(a, b, 40, 0.4)


def test_quadcopter_residual_keeps_the_python_path():
    env = gym.make_vec(Q, num_envs=20, action_type="residual")
    assert env.unwrapped._core._sense is None  # its tick is the quadcopter's, not the kernel's


def test_sense_kernel_refills_a_reference_window(monkeypatch):
    monkeypatch.setattr(core_mod, "FULL_TABLE_MAX_ROWS", 64)
    monkeypatch.setattr(core_mod, "WINDOW_CHUNK_ROWS", 32)
    a, b = _twins(dict(action_type="residual", task="track", trajectory="circle_loop", max_episode_steps=300), 40)
    assert a.unwrapped._core.ref_window is not None
    bases = set()
    for k in range(4):
        _run(a, b, 30, 0.2, seed=k)
        bases.add(int(a.unwrapped._core.ref_window.base[0]))
    assert len(bases) >= 3  # negative control: the window did move


@pytest.mark.parametrize("action_type", ["residual", "residual_acceleration"])
def test_sense_kernel_placeholder_rows_in_a_later_block(action_type):
    # a world of the second block whose measurement is not finite: the tick replaces its row and
    # flags it in both paths (residual_acceleration: at the next act, on the held sample); every
    # other world is unchanged
    a, b = _twins(dict(action_type=action_type), 70)
    _run(a, b, 5, 0.3)
    for e in (a, b):
        core = e.unwrapped._core
        core.rig._pos_buf[:, 45, 0] = np.nan  # the whole delay line: the delayed sample too
        core.evaluate_sense()
        if action_type == "residual_acceleration":
            core.act(np.zeros((70, 3), dtype=np.float32))
            core.evaluate_sense()
    _assert_same(a, b)
    core = a.unwrapped._core
    assert core.nonfinite[45] and core.nonfinite.sum() == 1
    assert np.isfinite(core.base_u).all()


def test_sense_kernel_tick_error_is_the_python_paths():
    # a non-finite reference row: both paths raise the tick's own error, with the same message
    a, b = _twins(dict(action_type="residual"), 40)
    _run(a, b, 3, 0.3)
    msgs = []
    for e in (a, b):
        core = e.unwrapped._core
        core.table[core.step_count[37]] = np.nan  # world 37 (block 1) and every world at this step
        with pytest.raises(ValueError) as err:
            core.evaluate_sense()
        msgs.append(str(err.value))
    assert msgs[0] == msgs[1]


def test_sense_comparison_detects_one_ulp():
    # negative control: a 1-ulp change of one world's state in the last block shows in the outputs
    a, b = _twins(dict(action_type="residual", task="track", trajectory="random"), 70)
    _run(a, b, 3, 0.3)
    s = b.unwrapped._core.sim.state
    s[66, 0] = np.nextafter(s[66, 0], np.inf)
    act = np.zeros((70, 3), dtype=np.float32)
    a.step(act)
    b.step(act)
    with pytest.raises(AssertionError):
        _assert_same(a, b)
