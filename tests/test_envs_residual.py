"""Residual actions: action 0 reproduces the built-in baseline run exactly."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import splitflyer_env  # noqa: F401  (registers the ids)
from splitflyer_env.controllers import firmware as FW
from splitflyer_env.controllers.bicopter import BicopterController
from splitflyer_env.controllers.mode import BICOPTER
from splitflyer_env.controllers.quad import DecentralizedQuadController
from splitflyer_env.controllers.stack import FlightStack
from splitflyer_env.rig import FlightRig
from splitflyer_env.sensors import SensorParams
from splitflyer_env.trajectories import make_trajectory

STEPS = 300


def _baseline_rig(env):
    """A fresh rig in the env's start state (noiseless sensors, like the env under test)."""
    u = env.unwrapped
    x0 = u.core.sim.state[0].copy()
    rig = FlightRig(u.params, 1, sensors=SensorParams.noiseless(), rng=np.random.default_rng(123))
    rig.reset(position=x0[0:3], velocity=x0[3:6], quaternion=x0[6:10], body_rates=x0[10:13], thrusts=x0[13:])
    return rig


@pytest.mark.parametrize("module", ["cw", "ccw"])
@pytest.mark.parametrize("trajectory", ["circle_loop", "random"])
def test_bicopter_residual_zero_is_the_baseline(module, trajectory):
    env = gym.make("SplitFlyer/Bicopter-v0", module=module, action_type="residual", task="track",
                   trajectory=trajectory, sensor_noise=False)
    env.reset(seed=4)
    u = env.unwrapped
    rig = _baseline_rig(env)
    ctrl = BicopterController(u.params, 1)
    traj = u.core.traj  # the env's reference (the random one is drawn per episode)
    if trajectory != "random":
        traj = make_trajectory(trajectory)
    zero = np.zeros(3, np.float32)
    for k in range(STEPS):
        meas = rig.measure()
        p, v, a = traj(np.array([k * 0.01]))
        T, tau = ctrl(meas, p, v, a)
        rig.step_thrust_torque(T, tau)
        obs, _, term, trunc, _ = env.step(zero)
        assert not (term or trunc)
        np.testing.assert_array_equal(u.core.sim.state[0], rig.sim.state[0], err_msg=f"step {k}")
    # the observation carries the baseline's next command (thrust_torque action units)
    meas = rig.measure()
    p, v, a = traj(np.array([STEPS * 0.01]))
    T, tau = ctrl(meas, p, v, a)
    core = u.core
    expect = (np.concatenate([T, tau[0]]) - core.tt_offset) / core.tt_scale
    np.testing.assert_allclose(obs[-3:], expect, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("module", ["cw", "ccw"])
def test_bicopter_residual_zero_is_the_flight_stack_the_report_flies(module):
    """Residual 0 is, bit for bit, the FlightStack of the paper's scenarios and report (mode
    detection latched on the bicopter law, as after the launch platform's spin-up), its on-board
    part inside the compiled control period; and the numpy reference law agrees to the bit."""
    env = gym.make("SplitFlyer/Bicopter-v0", module=module, action_type="residual", task="track",
                   trajectory="circle_loop", sensor_noise=False)
    env.reset(seed=7)
    u = env.unwrapped
    rig = _baseline_rig(env)
    stack = FlightStack(u.params, 1)
    stack.modules[0]._i[:, FW.I_MODE] = BICOPTER  # the launch platform's spin was detected before take-off
    traj = make_trajectory("circle_loop")
    zero = np.zeros(3, np.float32)
    for k in range(STEPS):
        p, v, a = traj(np.array([k * 0.01]))
        stack.step(rig, p, v, a)
        env.step(zero)
        np.testing.assert_array_equal(u.core.sim.state[0], rig.sim.state[0], err_msg=f"step {k}")
    assert np.all(stack.mode == BICOPTER)
    assert np.linalg.norm(rig.sim.position[0] - traj(np.array([STEPS * 0.01]))[0][0]) < 0.2  # it tracks
    # negative control: a non-zero residual changes the flight
    p, v, a = traj(np.array([STEPS * 0.01]))
    stack.step(rig, p, v, a)
    env.step(np.full(3, 0.3, np.float32))
    assert not np.allclose(u.core.sim.state[0], rig.sim.state[0])


def test_bicopter_residual_is_added_at_the_thrust_torque_level():
    env = gym.make("SplitFlyer/Bicopter-v0", action_type="residual", residual_scale=0.5)
    env.reset(seed=0)
    core = env.unwrapped.core
    base = core.base_u[0].copy()
    a = np.array([0.5, -1.0, 0.25], np.float32)
    env.step(a)
    np.testing.assert_allclose(core.u[0], base + 0.5 * core.tt_scale * a, rtol=1e-12)


def test_quadcopter_residual_zero_is_the_decentralised_baseline():
    """Residual 0 is, bit for bit, the FlightStack the paper's scenarios and report fly (two module
    softwares, compiled attitude loops on board), and agrees with the numpy reference law
    (DecentralizedQuadController) to rounding."""
    env = gym.make("SplitFlyer/Quadcopter-v0", action_type="residual", task="track", trajectory="ellipse_loop",
                   sensor_noise=False)
    env.reset(seed=2)
    u = env.unwrapped
    rig = _baseline_rig(env)
    ref_rig = _baseline_rig(env)
    stack = FlightStack(u.params, 1)
    ctrl = DecentralizedQuadController(u.params, 1)
    traj = make_trajectory("ellipse_loop")
    zero = np.zeros(4, np.float32)
    worst = 0.0
    for k in range(STEPS):
        p, v, a = traj(np.array([k * 0.01]))
        stack.step(rig, p, v, a)
        meas = ref_rig.measure()
        ctrl.update(meas, p, v, a)
        ref_rig.step_onboard(ctrl.onboard_law)
        env.step(zero)
        np.testing.assert_array_equal(u.core.sim.state[0], rig.sim.state[0], err_msg=f"step {k}")
        worst = max(worst, float(np.max(np.abs(rig.sim.state[0] - ref_rig.sim.state[0]))))
    assert worst < 1e-9  # the numpy reference: rounding only (a smooth law does not amplify it)
    assert np.max(np.abs(rig.sim.position[0] - traj(np.array([STEPS * 0.01]))[0][0])) < 0.1  # it tracks
    # and a non-zero residual changes the flight
    p, v, a = traj(np.array([STEPS * 0.01]))
    stack.step(rig, p, v, a)
    env.step(np.full(4, 0.5, np.float32))
    assert not np.allclose(u.core.sim.state[0], rig.sim.state[0])


@pytest.mark.parametrize("env_id, trajectory, module", [("SplitFlyer/Bicopter-v0", "circle_loop", "cw"),
                                                         ("SplitFlyer/Bicopter-v0", "circle_loop", "ccw"),
                                                         ("SplitFlyer/Quadcopter-v0", "ellipse_loop", None)])
def test_residual_acceleration_is_the_flight_stack_on_a_shifted_reference_acceleration(env_id, trajectory, module):
    """``action_type="residual_acceleration"``: action a flies, bit for bit, the report's FlightStack
    on the reference (p_d, v_d, a_d + residual_scale g a) -- the residual enters the baseline's
    position loop as feed-forward acceleration, at the tick of the same control period; a = 0 is
    the baseline. Negative control: the same actions against the unshifted reference diverge."""
    kw = {} if module is None else {"module": module}
    env = gym.make(env_id, action_type="residual_acceleration", residual_scale=0.5, task="track",
                   trajectory=trajectory, sensor_noise=False, **kw)
    env.reset(seed=5)
    u = env.unwrapped
    assert env.action_space.shape == (3,)
    rig, plain = _baseline_rig(env), _baseline_rig(env)
    stack, stack0 = FlightStack(u.params, 1), FlightStack(u.params, 1)
    if module is not None:
        for s in (stack, stack0):
            s.modules[0]._i[:, FW.I_MODE] = BICOPTER  # as after the launch platform's spin-up
    traj = make_trajectory(trajectory)
    gen = np.random.default_rng(0)
    scale = 0.5 * u.params.gravity
    for k in range(STEPS):
        act = (gen.uniform(-1.2, 1.2, 3) if k >= 50 else np.zeros(3)).astype(np.float32)  # 0 first, then clipped too
        p, v, a = traj(np.array([k * 0.01]))
        stack.step(rig, p, v, a + scale * np.clip(act.astype(np.float64), -1.0, 1.0))
        stack0.step(plain, p, v, a)
        _, _, term, trunc, _ = env.step(act)
        assert not (term or trunc)
        np.testing.assert_array_equal(u.core.sim.state[0], rig.sim.state[0], err_msg=f"step {k}")
        if k < 50:  # action 0: the baseline itself
            np.testing.assert_array_equal(u.core.sim.state[0], plain.sim.state[0])
    assert np.max(np.abs(rig.sim.state[0, 0:3] - plain.sim.state[0, 0:3])) > 1e-3  # the residual moved it


def test_residual_acceleration_observes_the_applied_command():
    """The observation's baseline entries hold the command of the last control period (the
    acceleration residual's baseline ticks once the action is known), zeros after a reset."""
    env = gym.make("SplitFlyer/Bicopter-v0", action_type="residual_acceleration")
    obs, _ = env.reset(seed=1)
    core = env.unwrapped.core
    np.testing.assert_array_equal(obs[-3:], (np.zeros(3) - core.tt_offset) / core.tt_scale)
    obs, *_ = env.step(np.array([0.2, -0.1, 0.3], np.float32))
    np.testing.assert_allclose(obs[-3:], (core.u[0] - core.tt_offset) / core.tt_scale, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(obs[-6:-3], [0.2, -0.1, 0.3], rtol=1e-6)  # and the last action
    assert core.u[0, 0] > 0.5 * core.params.weight  # the baseline's thrust, not the residual's 0
