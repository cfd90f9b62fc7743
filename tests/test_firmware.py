"""The compiled flight software (controllers/firmware.py behind ModuleFlightSoftware) against the
numpy reference laws (BicopterController, QuadController, ModeDetector, quad_mixer, torque
generation), single ticks from random states and inputs (to 1e-12, the bicopter law bit for bit);
and the compiled control period against the Python per-tick path of the same software."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from splitflyer_env import BicopterParams, QuadParams
from splitflyer_env.controllers import firmware as FW
from splitflyer_env.controllers.bicopter import BicopterController, BicopterGains, bang_bang_deadzone
from splitflyer_env.controllers.mode import BICOPTER, QUAD, ModeDetector
from splitflyer_env.controllers.quad import MODULE_MOTORS, QuadController, QuadGains, quad_mixer
from splitflyer_env.controllers.stack import FlightStack, ModuleFlightSoftware
from splitflyer_env.controllers.torque_generation import bicopter_motor_thrusts
from splitflyer_env.rig import FlightRig, Measurement
from splitflyer_env.sensors import xi_from_rotation

N = 64
TOL = 1e-12


def _rotations(rng, n, scale=0.4):
    """Random rotation matrices (Rodrigues of random vectors), n x 3 x 3."""
    w = scale * rng.standard_normal((n, 3))
    th = np.linalg.norm(w, axis=1)[:, None, None]
    K = np.zeros((n, 3, 3))
    k = w / np.linalg.norm(w, axis=1, keepdims=True)
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K = K - K.transpose(0, 2, 1)
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * (K @ K)


def _measurement(rng, n, R=None):
    R = _rotations(rng, n) if R is None else R
    return Measurement(rng.uniform(-1, 1, (n, 3)), rng.uniform(-1, 1, (n, 3)), R, xi_from_rotation(R),
                       rng.uniform(-1, 1, (n, 1, 3)), rng.uniform(-3, 3, n))


def _refs(rng, n):
    return rng.uniform(-1, 1, (n, 3)), rng.uniform(-0.5, 0.5, (n, 3)), rng.uniform(-1, 1, (n, 3))


def _close(a, b, what, tol=TOL):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(1.0, float(np.max(np.abs(b))))
    assert np.max(np.abs(a - b)) <= tol * scale, f"{what}: max difference {np.max(np.abs(a - b)):.3e}"


# ----------------------------------------------------------------------------- bicopter law
def _bicopter_pair(rng, delta, gains):
    P = BicopterParams(spin_dir=delta)
    ref = BicopterController(P, N, gains, spin_check_rate=math.inf)
    sw = ModuleFlightSoftware(P, N, bicopter_gains=gains, mode="bicopter", spin_check_rate=math.inf)
    # a random mid-flight state, the same in both (half the worlds fresh: the filter's start rule)
    ref.integral[:] = rng.uniform(-0.4, 0.4, (N, 3))
    ref.xi_filtered[:] = rng.uniform(-0.1, 0.1, (N, 2))
    ref._prev_xi_tilde[:] = rng.uniform(-0.1, 0.1, (N, 2))
    ref._fresh[:] = rng.random(N) < 0.5
    sw.integral[:] = ref.integral
    sw.xi_filtered[:] = ref.xi_filtered
    sw._f[:, FW.F_XI_PREV:FW.F_XI_PREV + 2] = ref._prev_xi_tilde
    sw._b[:, FW.B_FRESH] = ref._fresh
    return P, ref, sw


@pytest.mark.parametrize("delta", [1, -1])
@pytest.mark.parametrize("k_tau_d", [0.0, 0.002])
def test_bicopter_law_equals_the_numpy_reference(delta, k_tau_d):
    rng = np.random.default_rng(3 + delta)
    gains = BicopterGains(k_tau_d=k_tau_d)
    P, ref, sw = _bicopter_pair(rng, delta, gains)
    for tick in range(3):
        meas = _measurement(rng, N)
        p_d, v_d, a_d = _refs(rng, N)
        T, tau = ref(meas, p_d, v_d, a_d)
        sw.ground_tick(meas, None, p_d, v_d, a_d)
        for name, a, b in (("T", sw.T, T), ("tau", sw.tau, tau), ("xi_d", sw.xi_d, ref.xi_d),
                           ("xi_filtered", sw.xi_filtered, ref.xi_filtered), ("xi_tilde", sw.xi_tilde, ref.xi_tilde),
                           ("integral", sw.integral, ref.integral)):
            # the same operations in the same order on the same floats: bit for bit (the bicopter
            # residual env's runs are those of the numpy law)
            np.testing.assert_array_equal(a, b, err_msg=f"{name} at tick {tick}")
        np.testing.assert_array_equal(sw.torque_active, ref.torque_active)
    assert ref.torque_active.any() and not ref.torque_active.all()  # both sides of the deadzone seen
    # negative control: another gain is seen at this tolerance
    other = BicopterController(P, N, dataclasses.replace(gains, k_tau_p=gains.k_tau_p * (1 + 1e-9)),
                               spin_check_rate=math.inf)
    other.integral[:], other.xi_filtered[:] = sw.integral, sw.xi_filtered
    other._fresh[:] = False
    sw2 = ModuleFlightSoftware(P, N, bicopter_gains=gains, mode="bicopter", spin_check_rate=math.inf)
    sw2._f[:] = sw._f
    sw2._b[:] = sw._b
    meas = _measurement(rng, N)
    p_d, v_d, a_d = _refs(rng, N)
    _, tau = other(meas, p_d, v_d, a_d)
    sw2.ground_tick(meas, None, p_d, v_d, a_d)
    assert np.max(np.abs(sw2.tau - tau)) > TOL * np.max(np.abs(tau))


def test_deadzone_boundary_is_decided_identically():
    """|xi~| exactly at, and a few ulps either side of, the deadzone: the compiled law switches
    the torque exactly where the numpy reference does (same float comparisons on the same floats)."""
    P = BicopterParams()
    g = BicopterGains()
    dz = g.torque_deadzone
    # xi~ = xi_filtered - xi_d with xi_d = 0 (no position error), the filter at rest (xi = xi_f)
    mags = [dz * (1.0 + k * np.finfo(float).eps) for k in range(-4, 5)]
    dirs = np.array([[1.0, 0.0], [0.0, -1.0], [0.6, 0.8], [-np.sqrt(0.5), np.sqrt(0.5)], [0.28, -0.96]])
    xt = np.array([m * d for m in mags for d in dirs])
    n = len(xt)
    ref = BicopterController(P, n, g, spin_check_rate=math.inf)
    sw = ModuleFlightSoftware(P, n, bicopter_gains=g, mode="bicopter", spin_check_rate=math.inf)
    ref._fresh[:] = False
    ref.xi_filtered[:] = xt
    sw._b[:, FW.B_FRESH] = False
    sw.xi_filtered[:] = xt
    p = np.zeros((n, 3))
    p[:, 2] = 1.0
    meas = Measurement(p, np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)), xt.copy(), np.zeros((n, 1, 3)), np.zeros(n))
    T, tau = ref(meas, p, np.zeros((n, 3)), np.zeros((n, 3)))
    sw.ground_tick(meas, None, p, np.zeros((n, 3)), np.zeros((n, 3)))
    np.testing.assert_array_equal(ref.xi_tilde, xt)  # the intended inputs reached the deadzone law
    np.testing.assert_array_equal(sw.xi_tilde, xt)
    expect = bang_bang_deadzone(xt, dz)[1]
    np.testing.assert_array_equal(ref.torque_active, expect)
    np.testing.assert_array_equal(sw.torque_active, expect)
    np.testing.assert_array_equal(sw.tau, tau)
    assert expect.any() and not expect.all()  # the sweep straddles the boundary


def test_bicopter_spin_check_and_bad_input_change_nothing():
    P = BicopterParams(spin_dir=1)
    sw = ModuleFlightSoftware(P, 3, mode="bicopter")
    rng = np.random.default_rng(0)
    meas = _measurement(rng, 3)
    meas.gyro[:] = 0.0
    meas.gyro[1, 0, 2] = -20.0  # world 1 spins like the CCW module
    before = sw._f.copy(), sw._b.copy()
    with pytest.raises(ValueError, match=r"Bicopter-CW \(delta=\+1\) but world 1 \(input row 1\) spins at -20.0"):
        sw.ground_tick(meas, None, *_refs(rng, 3))
    np.testing.assert_array_equal(sw._f, before[0])
    np.testing.assert_array_equal(sw._b, before[1])
    meas.gyro[1, 0, 2] = 0.0
    meas.position[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"view.position contains a non-finite value nan in row 2"):
        sw.ground_tick(meas, None, *_refs(rng, 3))
    np.testing.assert_array_equal(sw._f, before[0])
    # placeholder: that world runs on zeros and is flagged, the others exactly as without it
    clean = ModuleFlightSoftware(P, 3, mode="bicopter")
    refs = _refs(rng, 3)
    bad = sw.ground_tick(meas, None, *refs, nonfinite="placeholder")
    ok = dataclasses.replace(meas, position=np.nan_to_num(meas.position, nan=0.0))
    clean.ground_tick(ok, None, *refs)
    np.testing.assert_array_equal(bad, [False, False, True])
    np.testing.assert_array_equal(sw._f[:2], clean._f[:2])
    assert np.all(np.isfinite(sw._f))
    with pytest.raises(ValueError, match="p_d must have shape"):
        sw.ground_tick(meas, None, np.zeros((2, 3)), refs[1], refs[2])


# ----------------------------------------------------------------------------- quadcopter law
def _quad_pair(rng, gains=None):
    Q = QuadParams()
    ref = QuadController(Q, N, gains)
    sw = ModuleFlightSoftware(Q.cw, N, quad_params=Q, quad_gains=gains, mode="quad")
    ref.integral[:] = rng.uniform(-0.4, 0.4, (N, 3))
    sw.quad_integral[:] = ref.integral
    return Q, ref, sw


def test_quad_ground_law_equals_the_numpy_reference():
    rng = np.random.default_rng(7)
    Q, ref, sw = _quad_pair(rng)
    for tick in range(3):
        R = _rotations(rng, N)
        meas = _measurement(rng, N, R)
        p_d, v_d, a_d = _refs(rng, N)
        p_d[:8] += 5.0  # large errors: the tilt and collective limits act
        yaw = rng.uniform(-np.pi, np.pi, N)
        ref.update(meas, p_d, v_d, a_d, yaw)
        sw.ground_tick(meas, None, p_d, v_d, a_d, yaw, body_view=meas)
        for name, a, b in (("F_des", sw.force_d, ref.force_d), ("R_d", sw.R_d, ref.R_d), ("R_est", sw.R_est, ref.R_est),
                           ("integral", sw.quad_integral, ref.integral)):
            _close(a, b, f"{name} at tick {tick}")
    # without a body view the module re-expresses its own frame's rotation (CCW module: rotated 90 deg)
    sw_ccw = ModuleFlightSoftware(Q.ccw, N, quad_params=Q, mode="quad")
    ref2 = QuadController(Q, N)
    R = _rotations(rng, N)
    rot = Q.module_rotations[1]
    view = _measurement(rng, N, R @ rot)
    p_d, v_d, a_d = _refs(rng, N)
    sw_ccw.ground_tick(view, None, p_d, v_d, a_d)
    ref2.update(dataclasses.replace(view, rotation=view.rotation @ rot.T), p_d, v_d, a_d)
    _close(sw_ccw.R_est, ref2.R_est, "R_est from the module frame")
    _close(sw_ccw.R_d, ref2.R_d, "R_d from the module frame")


@pytest.mark.parametrize("slot", [0, 1])
def test_onboard_attitude_source_equals_the_numpy_reference(slot):
    """attitude_source="onboard": the estimate restarts at the board's own attitude estimate
    (module frame in the view, re-expressed in the quad frame, as QuadController.update(attitude=)),
    not at the mocap rotation; the on-board loop propagates it. Negative control: mocap differs."""
    rng = np.random.default_rng(13 + slot)
    Q = QuadParams()
    module = (Q.cw, Q.ccw)[slot]
    rot = Q.module_rotations[slot]
    ref = QuadController(Q, N)
    sw = ModuleFlightSoftware(module, N, quad_params=Q, mode="quad", attitude_source="onboard")
    mocap = ModuleFlightSoftware(module, N, quad_params=Q, mode="quad")
    R = _rotations(rng, N)
    est = _rotations(rng, N, scale=0.1) @ R  # the board's estimate: near, not equal to, mocap
    view = dataclasses.replace(_measurement(rng, N, R @ rot), attitude_boards=(est @ rot)[:, None])
    p_d, v_d, a_d = _refs(rng, N)
    ref.update(dataclasses.replace(view, rotation=view.rotation @ rot.T), p_d, v_d, a_d,
               attitude=view.attitude_boards[:, 0] @ rot.T)
    sw.ground_tick(view, None, p_d, v_d, a_d)
    mocap.ground_tick(view, None, p_d, v_d, a_d)
    R_est0 = ref.R_est.copy()
    _close(sw.R_est, R_est0, "R_est restarted at the board's estimate")
    _close(sw.R_d, ref.R_d, "R_d")
    gyro = rng.uniform(-10, 10, (N, 3))
    T, M = ref.thrust_torque(gyro)
    sw.onboard(gyro, np.zeros(N), body_gyro=True)
    mocap.onboard(gyro, np.zeros(N), body_gyro=True)
    _close(sw.last_T, T, "T")
    _close(sw.last_M, M, "M")
    assert np.max(np.abs(mocap.last_M - M)) > 1e-6 * np.max(np.abs(M))  # the source matters
    # the quad-frame estimate given directly (FlightStack's path) is the same to rounding
    sw2 = ModuleFlightSoftware(module, N, quad_params=Q, mode="quad", attitude_source="onboard")
    sw2.ground_tick(view, None, p_d, v_d, a_d, body_attitude=est)
    _close(sw2.R_est, R_est0, "R_est from body_attitude")
    with pytest.raises(ValueError, match="attitude_source='onboard' needs"):
        sw2.ground_tick(dataclasses.replace(view, attitude_boards=None), None, p_d, v_d, a_d)


@pytest.mark.parametrize("released", [False, True])
def test_quad_onboard_law_equals_the_numpy_reference(released):
    rng = np.random.default_rng(11)
    Q, ref, sw = _quad_pair(rng)
    meas = _measurement(rng, N)
    p_d, v_d, a_d = _refs(rng, N)
    ref.update(meas, p_d, v_d, a_d)
    sw.ground_tick(meas, None, p_d, v_d, a_d, body_view=meas)
    if released:
        sw.release(np.arange(N))
    res = 0.05 * rng.standard_normal((N, 4))
    sw.residual[:] = res
    scale = Q.cw.mass / Q.mass
    for tick in range(4):
        gyro = rng.uniform(-20, 20, (N, 3))
        T, M = ref.thrust_torque(gyro)
        motors = sw.onboard(gyro, np.zeros(N), body_gyro=True)
        _close(sw.last_T, T, f"T at tick {tick}")
        _close(sw.last_M, M, f"M at tick {tick}")
        _close(sw.R_est, ref.R_est, f"R_est at tick {tick}")
        _close(sw.e_R, ref.e_R, f"e_R at tick {tick}")
        if released:  # its own weight's share, no yaw channel
            T = T * (2 * scale)
            M = M * np.array([1.0, 1.0, 0.0])
        expect = quad_mixer(Q, T + res[:, 0], M + res[:, 1:])[:, MODULE_MOTORS[0]]
        _close(motors, expect, f"motors at tick {tick}")
    # the law alone (the obs -> action policy's path): the same attitude step
    gyro = rng.uniform(-20, 20, (N, 3))
    T, M = ref.thrust_torque(gyro)
    T2, M2 = sw.quad_thrust_torque(gyro)
    _close(T2, T, "quad_thrust_torque T")
    _close(M2, M, "quad_thrust_torque M")


def test_quad_gains_reach_the_compiled_law():
    """Negative control of the quadcopter comparisons: a different attitude gain is seen."""
    rng = np.random.default_rng(5)
    Q, ref, sw = _quad_pair(rng, QuadGains(k_R_xy=251.0))
    meas = _measurement(rng, N)
    p_d, v_d, a_d = _refs(rng, N)
    ref_default = QuadController(Q, N)
    ref_default.integral[:] = ref.integral
    for c in (ref, ref_default):
        c.update(meas, p_d, v_d, a_d)
    sw.ground_tick(meas, None, p_d, v_d, a_d, body_view=meas)
    gyro = rng.uniform(-5, 5, (N, 3))
    T, M = ref.thrust_torque(gyro)
    _, M0 = ref_default.thrust_torque(gyro)
    sw.onboard(gyro, np.zeros(N), body_gyro=True)
    _close(sw.last_M, M, "M with the changed gain")
    assert np.max(np.abs(sw.last_M - M0)) > 1e3 * TOL * np.max(np.abs(M0))


# ----------------------------------------------------------------------------- mode detection, laws together
def test_mode_detection_and_both_laws_equal_the_references():
    """Auto mode: the detector's decisions tick by tick (random yaw rates around the threshold,
    arming on and off), the idle reset of both laws, the motors of whichever law is chosen."""
    rng = np.random.default_rng(2)
    Q = QuadParams()
    P = Q.ccw
    det = ModeDetector(N, debounce_s=0.03, window_s=0.2)
    bic = BicopterController(P, N)
    quad = QuadController(Q, N)
    sw = ModuleFlightSoftware(P, N, quad_params=Q, detector=dict(debounce_s=0.03, window_s=0.2))
    rot = sw.rot
    armed = np.zeros(N, dtype=bool)
    for tick in range(30):
        armed = np.where(rng.random(N) < 0.15, ~armed, armed) if tick > 2 else armed
        R = _rotations(rng, N)
        view = _measurement(rng, N, R)
        view.gyro[:, 0, 2] = -np.abs(rng.normal(8.7, 1.5, N))  # the CCW module spins negatively
        p_d, v_d, a_d = _refs(rng, N)
        idle = ~armed
        bic.reset(idle)
        quad.reset(idle)
        mode = det.update(view.gyro[:, 0, 2], armed)
        quad.update(dataclasses.replace(view, rotation=view.rotation @ rot.T), p_d, v_d, a_d)
        T, tau = bic(view, p_d, v_d, a_d)
        sw.ground_tick(view, view.gyro[:, 0, 2], p_d, v_d, a_d, armed=armed)
        np.testing.assert_array_equal(sw.mode, mode, err_msg=f"mode at tick {tick}")
        np.testing.assert_array_equal(sw.armed, armed)
        _close(sw.T, T, "T")
        _close(sw.tau, tau, "tau")
        _close(sw.R_d, quad.R_d, "R_d")
        gyro_mod = rng.uniform(-10, 10, (N, 3))
        psi = rng.uniform(-np.pi, np.pi, N)
        Tq, Mq = quad.thrust_torque(gyro_mod @ rot.T)
        motors = sw.onboard(gyro_mod, psi)
        q_mot = quad_mixer(Q, Tq, Mq)[:, MODULE_MOTORS[1]]
        b_mot = bicopter_motor_thrusts(T, tau, psi, P.arm_length)
        expect = np.where(armed[:, None], np.where((mode == BICOPTER)[:, None], b_mot, q_mot), 0.5 * sw.idle_thrust)
        _close(motors, expect, f"motors at tick {tick}")
    assert (sw.mode == BICOPTER).any() and (sw.mode == QUAD).any()


def test_forced_bicopter_onboard_is_torque_generation_plus_residual():
    rng = np.random.default_rng(4)
    P = BicopterParams()
    sw = ModuleFlightSoftware(P, N, mode="bicopter", spin_check_rate=math.inf)
    meas = _measurement(rng, N)
    sw.ground_tick(meas, None, *_refs(rng, N))
    res = 0.01 * rng.standard_normal((N, 4))
    sw.residual[:] = res
    psi = rng.uniform(-np.pi, np.pi, N)
    expect = bicopter_motor_thrusts(sw.T + res[:, 0], sw.tau + res[:, 1:3], psi, P.arm_length)
    np.testing.assert_array_equal(sw.onboard(np.zeros((N, 3)), psi), expect)


def test_subset_ticks_equal_full_ticks_row_for_row():
    rng = np.random.default_rng(9)
    Q = QuadParams()
    full = ModuleFlightSoftware(Q.cw, 5, quad_params=Q)
    part = ModuleFlightSoftware(Q.cw, 5, quad_params=Q)
    meas = _measurement(rng, 5)
    meas.gyro[:, 0, 2] = 9.5
    refs = _refs(rng, 5)
    full.ground_tick(meas, meas.gyro[:, 0, 2], *refs, armed=True)
    part.ground_tick(meas, meas.gyro[:, 0, 2], *refs, armed=True)
    before = part._f.copy()
    rows = np.array([3, 1])
    sub = Measurement(*(getattr(meas, f.name)[rows] for f in dataclasses.fields(meas) if getattr(meas, f.name) is not None))
    part.ground_tick(sub, sub.gyro[:, 0, 2], *(r[rows] for r in refs), worlds=rows)
    full.ground_tick(meas, meas.gyro[:, 0, 2], *refs)
    np.testing.assert_array_equal(part._f[rows], full._f[rows])
    np.testing.assert_array_equal(part._i[rows], full._i[rows])
    others = [0, 2, 4]
    np.testing.assert_array_equal(part._f[others], before[others])


# ----------------------------------------------------------------------------- the compiled control period
def _python_period(stack: FlightStack, rig: FlightRig, p_d, v_d, a_d, armed):
    """FlightStack.step with the on-board ticks through the rig's Python callback."""
    meas = rig.measure()
    for k, m in enumerate(stack.modules):
        rot = m.rot if stack.is_quad else np.eye(3)
        R_mod = meas.rotation @ rot
        view = dataclasses.replace(meas, rotation=R_mod, xi=xi_from_rotation(R_mod), gyro=meas.gyro[:, k:k + 1] @ rot)
        att = meas.attitude_boards[:, k] if stack.attitude_source == "onboard" else None
        m.ground_tick(view, view.gyro[:, 0, 2], p_d, v_d, a_d, 0.0, armed, body_view=meas if stack.is_quad else None,
                      body_attitude=att)
    rig.step_onboard(stack.onboard_law)


@pytest.mark.parametrize("vehicle, source", [("quad", "mocap"), ("bicopter", "mocap"), ("quad", "onboard")])
def test_compiled_period_equals_the_python_per_tick_path(vehicle, source):
    """The firmware inside the compiled control period computes, bit for bit, what the same
    software computes called from Python at every tick (mode detection from the platform spin,
    arming, the switch of law included; with the boards' own attitude estimators, their
    accelerometer and Mahony steps inside the period too)."""
    params = QuadParams() if vehicle == "quad" else BicopterParams(spin_dir=-1)
    n = 3
    rigs = [FlightRig(params, n, rng=np.random.default_rng(1), attitude_source=source) for _ in range(2)]
    rest = float(-np.min(params.feet[:, 2]))  # standing on its feet (the bicopter spun up by the platform)
    for rig in rigs:
        rig.reset(position=(0.0, 0.0, rest), body_rates=(0.0, 0.0, 0.0 if vehicle == "quad" else -12.0))
    stacks = [FlightStack(params, n, attitude_source=source) for _ in range(2)]
    p_d = np.array([0.1, 0.0, 0.8])
    for k in range(200):
        armed = np.array([k >= 10, k >= 20, k >= 30])
        stacks[0].step(rigs[0], p_d, np.zeros(3), np.zeros(3), armed=armed)
        _python_period(stacks[1], rigs[1], p_d, np.zeros(3), np.zeros(3), armed)
        np.testing.assert_array_equal(rigs[0].sim.state, rigs[1].sim.state, err_msg=f"step {k}")
        np.testing.assert_array_equal(rigs[0].attitude_estimate, rigs[1].attitude_estimate, err_msg=f"step {k}")
    for a, b in zip(stacks[0].modules, stacks[1].modules):
        np.testing.assert_array_equal(a._f, b._f)
    assert np.all(stacks[0].mode == (QUAD if vehicle == "quad" else BICOPTER))
    assert np.all(rigs[0].sim.position[:, 2] > rest + 0.1)  # it took off
