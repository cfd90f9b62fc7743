"""Closed-loop and unit tests of the paper's controllers (physics against physics)."""

from __future__ import annotations

import numpy as np
import pytest

from splitflyer_env import BicopterParams, QuadParams, SensorParams
from splitflyer_env.controllers.bicopter import BicopterController, BicopterGains, bang_bang_deadzone
from splitflyer_env.controllers.mode import BICOPTER, QUAD, ModeDetector
from splitflyer_env.controllers.quad import (
    DecentralizedQuadController,
    QuadController,
    allocation_matrix,
    quad_mixer,
)
from splitflyer_env.controllers.stack import FlightStack
from splitflyer_env.rig import FlightRig, Measurement
from splitflyer_env.sim import quat_from_euler


def _hover_bicopter(delta, seconds, tilt=0.0, gains=None, seed=0, sensors=None, n=2):
    """Fly n worlds of a bicopter from a hover at 1 m (tilted by ``tilt`` rad) with the paper's law."""
    P = BicopterParams(spin_dir=delta)
    rig = FlightRig(P, n, rng=np.random.default_rng(seed), sensors=sensors)
    axis = np.linspace(0, np.pi, n, endpoint=False)
    q = quat_from_euler(tilt * np.cos(axis), tilt * np.sin(axis), np.zeros(n))
    rig.reset(position=(0.0, 0.0, 1.0), quaternion=q, body_rates=(0.0, 0.0, P.omega_z_star),
              thrusts=(P.weight / 2,) * 2)
    ctrl = BicopterController(P, n, gains)
    ctrl.check_module(rig.params)
    p_d = np.array([0.0, 0.0, 1.0])
    err, xi = [], []
    for _ in range(int(seconds * 100)):
        meas = rig.measure()
        T, tau = ctrl(meas, p_d, np.zeros(3), np.zeros(3))
        rig.step_thrust_torque(T, tau)
        err.append(rig.sim.position - p_d)
        xi.append(rig.sim.xi())
    return np.array(err), np.array(xi), rig


def _mean_tilt(xi, window=25):
    """|xi| of the 0.25-s moving average of xi (T, N, 2): removes the ~11-Hz nutation ripple."""
    k = np.ones(window) / window
    smooth = np.apply_along_axis(lambda a: np.convolve(a, k, mode="valid"), 0, xi)
    return np.linalg.norm(smooth, axis=-1)


# ----------------------------------------------------------------------------- bicopter
@pytest.mark.parametrize("delta", [1, -1])
def test_bicopter_hover_holds_with_noise(delta):
    err, xi, rig = _hover_bicopter(delta, 6.0)
    assert not rig.sim.crashed.any()
    assert np.max(np.linalg.norm(err, axis=2)) < 0.05  # within a few cm, sensor noise on
    assert np.max(np.linalg.norm(xi, axis=-1)) < 0.05


@pytest.mark.parametrize("delta", [1, -1])
def test_bicopter_recovers_from_tilt(delta):
    """A 0.1-rad tilt is removed by the attitude law, CW and CCW (delta handled)."""
    err, xi, rig = _hover_bicopter(delta, 12.0, tilt=0.1)
    assert not rig.sim.crashed.any()
    late = slice(-300, None)
    # cycle-averaged tilt back near upright (the raw tilt keeps the nutation ripple), position held
    tilt = _mean_tilt(xi)[late]
    assert np.mean(tilt) < 0.08 and np.max(tilt) < 0.12  # back in the controlled regime (|xi_d| <= 0.12)
    assert np.max(np.linalg.norm(err[late, :, :2], axis=2)) < 0.5
    assert np.max(np.abs(err[late, :, 2])) < 0.1


def test_tilt_is_not_recovered_without_attitude_torque():
    """The recovery test can fail: with K_tau,p = 0 the same tilt drifts the robot away."""
    err, xi, rig = _hover_bicopter(1, 6.0, tilt=0.1, gains=BicopterGains(k_tau_p=0.0))
    assert np.max(np.linalg.norm(err[-100:, :, :2], axis=2)) > 1.0
    assert np.mean(_mean_tilt(xi)[-100:]) > 0.08


def test_wrong_spin_direction_flies_away():
    """delta matters: the same law with the sign of delta flipped cannot hold the same tilt."""
    P = BicopterParams.cw()
    ctrl = BicopterController(P, 1, spin_check_rate=np.inf)
    ctrl.delta = -1  # sabotage: the paper's delta_i removed from Eq. AttitudeController
    rig = FlightRig(P, 1, rng=np.random.default_rng(0))
    rig.reset(position=(0, 0, 1), quaternion=quat_from_euler(0.1, 0.0, 0.0), body_rates=(0, 0, P.omega_z_star),
              thrusts=(P.weight / 2,) * 2, )
    tilt = []
    for _ in range(600):
        T, tau = ctrl(rig.measure(), (0, 0, 1.0), (0, 0, 0), (0, 0, 0))
        rig.step_thrust_torque(T, tau)
        tilt.append(np.linalg.norm(rig.sim.xi()[0]))
    assert np.mean(tilt[-100:]) > 0.2 or rig.sim.crashed[0]


def test_bang_bang_deadzone():
    xi = np.array([[0.0, 0.02], [0.1, 0.0], [0.03, 0.04]])
    out, active = bang_bang_deadzone(xi, 0.035)
    np.testing.assert_array_equal(active, [False, True, True])
    np.testing.assert_allclose(out[0], 0.0)
    np.testing.assert_allclose(out[1], [0.035, 0.0])
    np.testing.assert_allclose(np.linalg.norm(out[2]), 0.035)
    np.testing.assert_allclose(out[2] / np.linalg.norm(out[2]), [0.6, 0.8])


def test_attitude_torque_sign_follows_delta():
    """tau = -delta K J xi~ (paper Eq. AttitudeController): opposite modules, opposite torques."""
    taus = []
    for d in (1, -1):
        c = BicopterController(BicopterParams(spin_dir=d), 1)
        c.xi_d = np.zeros((1, 2))
        c._fresh[:] = False
        c.xi_filtered[:] = [[0.1, 0.0]]
        tau, active = c.attitude_law(np.array([[0.1, 0.0]]))
        assert active[0]
        taus.append(tau[0])
    np.testing.assert_allclose(taus[0], [0.0, BicopterGains().k_tau_p * 0.035])
    np.testing.assert_allclose(taus[0], -taus[1])


def test_xi_d_saturation():
    P = BicopterParams()
    c = BicopterController(P, 1)
    meas = Measurement(np.array([[5.0, 0.0, 1.0]]), np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, 2)),
                       np.zeros((1, 1, 3)), np.zeros(1))
    T, _ = c(meas, (0.0, 0.0, 1.0), (0, 0, 0), (0, 0, 0))
    assert np.linalg.norm(c.xi_d[0]) == pytest.approx(0.12)
    assert c.xi_d[0, 1] < 0  # pushed back towards -x: z_b ~ (xi_y, ...) must point to -x
    assert T[0] == pytest.approx(P.weight, rel=0.05)


def _meas(n=1, **over):
    m = dict(position=np.zeros((n, 3)), velocity=np.zeros((n, 3)), rotation=np.tile(np.eye(3), (n, 1, 1)),
             xi=np.zeros((n, 2)), gyro=np.zeros((n, 1, 3)), psi=np.zeros(n))
    m.update(over)
    return Measurement(**m)


def test_bicopter_bad_input():
    c = BicopterController(BicopterParams(), 2)
    with pytest.raises(ValueError, match="meas.position"):
        c(_meas(1), np.zeros(3), np.zeros(3), np.zeros(3))
    bad = _meas(2, xi=np.array([[0.0, np.nan], [0.0, 0.0]]))
    with pytest.raises(ValueError, match="meas.xi.*non-finite"):
        c(bad, np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="p_d"):
        c(_meas(2), np.zeros(4), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="a_d.*non-finite"):
        c(_meas(2), np.zeros(3), np.zeros(3), [0.0, np.inf, 0.0])


def test_bicopter_wrong_module_is_named():
    c = BicopterController(BicopterParams.cw(), 1)
    with pytest.raises(ValueError, match="Bicopter-CW.*Bicopter-CCW"):
        c.check_module(BicopterParams.ccw())
    spinning_ccw = _meas(1, gyro=np.array([[[0.0, 0.0, -30.0]]]))
    with pytest.raises(ValueError, match="configured for Bicopter-CW.*other module"):
        c(spinning_ccw, np.zeros(3), np.zeros(3), np.zeros(3))
    rig = FlightRig(BicopterParams.ccw(), 1)
    with pytest.raises(ValueError, match="configured for Bicopter-CW"):
        FlightStack(BicopterParams.cw(), 1).step(rig, np.zeros(3), np.zeros(3), np.zeros(3))


def test_one_controller_drives_batched_worlds_independently():
    """Controller state is per world: world 1's history does not leak into world 0."""
    P = BicopterParams()
    c2 = BicopterController(P, 2)
    c1 = BicopterController(P, 1)
    rng = np.random.default_rng(3)
    for _ in range(50):
        pos = rng.normal(0, 0.2, (2, 3))
        xi = rng.normal(0, 0.05, (2, 2))
        m2 = _meas(2, position=pos, xi=xi)
        m1 = _meas(1, position=pos[:1], xi=xi[:1])
        T2, tau2 = c2(m2, np.zeros(3), np.zeros(3), np.zeros(3))
        T1, tau1 = c1(m1, np.zeros(3), np.zeros(3), np.zeros(3))
        np.testing.assert_allclose(T2[:1], T1)
        np.testing.assert_allclose(tau2[:1], tau1)
    c2.reset([1])
    assert np.all(c2.integral[1] == 0) and np.any(c2.integral[0] != 0)


# ----------------------------------------------------------------------------- quadcopter
def test_quad_mixer_inverts_allocation():
    P = QuadParams()
    rng = np.random.default_rng(0)
    T = rng.uniform(0.3, 0.6, 5)
    M = rng.normal(0, 1e-3, (5, 3))
    f = quad_mixer(P, T, M)
    w = f @ allocation_matrix(P).T
    np.testing.assert_allclose(w[:, 0], T)
    np.testing.assert_allclose(w[:, 1:], M, atol=1e-15)
    # the kernel's wrench of the mixed motors (hover, at rest) matches the request
    from splitflyer_env import Simulator

    sim = Simulator(P, 1, ground=False)
    sim.reset(position=(0, 0, 1), thrusts=f[0])
    wr = sim.wrench(0)
    np.testing.assert_allclose(wr[2], T[0], rtol=1e-12)
    np.testing.assert_allclose(wr[3:], M[0], atol=1e-12)


def test_quad_hover_holds_with_noise():
    P = QuadParams()
    rig = FlightRig(P, 2, rng=np.random.default_rng(1))
    rig.reset(position=(0.0, 0.0, 1.0), thrusts=(P.weight / 4,) * 4)
    ctrl = DecentralizedQuadController(P, 2)
    errs = []
    for _ in range(300):
        meas = rig.measure()
        ctrl.update(meas, (0.0, 0.0, 1.0), (0, 0, 0), (0, 0, 0))
        rig.step_onboard(ctrl.onboard_law)
        errs.append(np.linalg.norm(rig.sim.position - [0, 0, 1.0], axis=1))
    assert np.max(errs) < 0.02


def test_decentralized_equals_centralized_on_the_same_state():
    """Each module's full law from its own board = the single-board law when both see the same."""
    P = QuadParams()
    sens = SensorParams.noiseless()
    rig = FlightRig(P, 3, sensors=sens, rng=np.random.default_rng(0))
    rng = np.random.default_rng(5)
    rig.reset(position=rng.normal([0, 0, 1], 0.2, (3, 3)), quaternion=quat_from_euler(*rng.normal(0, 0.1, (3, 3)).T),
              body_rates=rng.normal(0, 0.5, (3, 3)), thrusts=(P.weight / 4,) * 4)
    dec = DecentralizedQuadController(P, 3)
    cen = QuadController(P, 3)
    max_diff = 0.0
    for _ in range(100):
        meas = rig.measure()
        dec.update(meas, (0, 0, 1.0), (0, 0, 0), (0, 0, 0))
        cen.update(meas, (0, 0, 1.0), (0, 0, 0), (0, 0, 0))

        def law(gyro, psi):
            nonlocal max_diff
            assert np.array_equal(gyro[:, 0], gyro[:, 1])  # same state seen by both boards
            a = dec.motors(gyro)
            b = cen.motors(gyro[:, 0])
            max_diff = max(max_diff, float(np.max(np.abs(a - b))))
            return a

        rig.step_onboard(law)
    assert max_diff < 1e-12
    assert np.max(np.linalg.norm(rig.sim.position - [0, 0, 1.0], axis=1)) < 0.5


def test_decentralized_modules_differ_when_their_gyros_differ():
    """The decentralised law really uses each board's own gyro (the equality above is not trivial)."""
    P = QuadParams()
    dec = DecentralizedQuadController(P, 1)
    cen = QuadController(P, 1)
    m = _meas(1, position=np.array([[0.0, 0.0, 1.0]]), gyro=np.zeros((1, 2, 3)))
    dec.update(m, (0, 0, 1.0), (0, 0, 0), (0, 0, 0))
    cen.update(m, (0, 0, 1.0), (0, 0, 0), (0, 0, 0))
    gyro = np.array([[[0.0, 0.0, 0.0], [0.0, 0.5, 0.0]]])  # board 1 sees a pitch rate, board 0 does not
    a = dec.motors(gyro)
    b = cen.motors(gyro[:, 0])
    np.testing.assert_allclose(a[:, :2], b[:, :2])
    assert not np.allclose(a[:, 2:], b[:, 2:])


def test_quad_bad_input():
    c = DecentralizedQuadController(QuadParams(), 2)
    with pytest.raises(ValueError, match="gyro must have shape"):
        c.motors(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="meas.rotation"):
        c.update(_meas(2, rotation=np.zeros((2, 3))), np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="v_d.*non-finite"):
        c.update(_meas(2), np.zeros(3), [np.nan, 0, 0], np.zeros(3))
    with pytest.raises(ValueError, match="QuadParams"):
        QuadController(BicopterParams())


# ----------------------------------------------------------------------------- mode detection
def test_mode_detector_threshold_debounce_latch_window():
    d = ModeDetector(3, debounce_s=0.05, window_s=1.0)
    rates = np.array([10.0, 8.0, -26.0])
    for _ in range(4):
        mode = d.update(rates)
    np.testing.assert_array_equal(mode, [QUAD, QUAD, QUAD])  # debounce: 4 ticks < 5
    mode = d.update(rates)
    np.testing.assert_array_equal(mode, [BICOPTER, QUAD, BICOPTER])  # |rate| > 8.7, either sign
    mode = d.update(np.zeros(3))
    np.testing.assert_array_equal(mode, [BICOPTER, QUAD, BICOPTER])  # latched
    for _ in range(200):
        d.update(np.zeros(3))
    mode = None
    for _ in range(10):
        mode = d.update(np.full(3, 30.0))
    assert mode[1] == QUAD  # window over: an in-flight yaw spin does not switch the law
    d.reset([0])
    assert d.mode[0] == QUAD
    with pytest.raises(ValueError, match="yaw_rate"):
        d.update(np.zeros(2))


def _takeoff_modes(vehicle, **reset):
    rig = FlightRig(vehicle, 1, rng=np.random.default_rng(0))
    rig.reset(**reset)
    stack = FlightStack(vehicle, 1)
    z = float(reset.get("position", (0, 0, 0))[2])
    for k in range(150):  # 1 s idling on the platform / ground, then 0.5 s of take-off
        stack.step(rig, (0, 0, z + 0.3 * max(0, k - 100) / 50), (0, 0, 0), (0, 0, 0), armed=k >= 100)
    return stack.mode[0]


def test_mode_detection_picks_the_law_from_the_takeoff_yaw_rate():
    P = BicopterParams()
    z0 = -P.feet[:, 2].min()
    assert _takeoff_modes(P, position=(0, 0, z0), on_platform=True, platform_target=10.0)[0] == BICOPTER
    assert _takeoff_modes(BicopterParams.ccw(), position=(0, 0, z0), on_platform=True,
                          platform_target=-10.0)[0] == BICOPTER
    assert _takeoff_modes(P, position=(0, 0, z0), on_platform=True, platform_target=5.0)[0] == QUAD
    Q = QuadParams()
    modes = _takeoff_modes(Q, position=(0, 0, -Q.feet[:, 2].min()))
    np.testing.assert_array_equal(modes, [QUAD, QUAD])  # both modules of the quad
