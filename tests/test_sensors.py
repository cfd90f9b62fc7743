"""Sensors and the flight rig: latency, noise statistics, saturation, yaw fusion, timing paths."""

from __future__ import annotations

import numpy as np
import pytest

from splitflyer_env import BicopterParams, QuadParams, RateConfig, SensorParams
from splitflyer_env.rig import FlightRig
from splitflyer_env.sim import yaw_of
from splitflyer_env.torque_generation import bicopter_motor_thrusts


def _hover_rig(sensors, n=1, seed=0, spin=35.0, params=None):
    p = params or BicopterParams.cw()
    rig = FlightRig(p, n, sensors=sensors, rng=np.random.default_rng(seed), ground=False)
    rig.reset(position=(0, 0, 1.0), body_rates=(0, 0, spin), thrusts=[p.weight / 2] * 2)
    return rig, p


def test_mocap_latency_is_whole_samples_of_the_true_state():
    sp = SensorParams.noiseless(mocap_latency=0.03)  # 3 samples at 100 Hz
    p = BicopterParams.cw()
    rig = FlightRig(p, 1, sensors=sp, rng=np.random.default_rng(0), ground=False)
    rig.reset(position=(0, 0, 5.0))  # free fall: z(t) known exactly
    truth, seen = [], []
    for _ in range(20):
        truth.append(rig.sim.position[0, 2])
        seen.append(rig.measure().position[0, 2])
        rig.step_motors(np.zeros((1, 2)))
    assert seen[:4] == [truth[0]] * 4  # the delay line starts filled with the first sample
    np.testing.assert_array_equal(seen[3:], truth[:-3])


def test_mocap_noise_has_the_configured_statistics():
    sp = SensorParams(mocap_pos_std=0.002, mocap_att_std=0.01, mocap_latency=0.0)
    rig, _ = _hover_rig(sp, n=2000, spin=0.0)
    m = rig.measure()
    err = m.position - rig.sim.position
    assert err.std() == pytest.approx(0.002, rel=0.05)
    assert abs(err.mean()) < 3 * 0.002 / np.sqrt(err.size)
    # attitude noise: small random rotations, xi error per axis ~ att_std
    assert m.xi.std(axis=0) == pytest.approx([0.01, 0.01], rel=0.08)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", m.rotation, m.rotation), np.broadcast_to(np.eye(3), (2000, 3, 3)), atol=1e-12)


def test_gyro_saturates_at_its_range_and_has_per_world_bias():
    sp = SensorParams.noiseless(gyro_range=np.deg2rad(2000.0), gyro_bias_std=0.01)
    rig, _ = _hover_rig(sp, n=500, spin=40.0)
    rig.measure()
    rig.step_motors(np.full((500, 2), 0.1275))
    g = rig.measure().gyro[:, 0]
    assert np.all(g[:, 2] == pytest.approx(np.deg2rad(2000.0)))  # 40 rad/s clipped to 34.9
    assert g[:, 0].std() == pytest.approx(0.01, rel=0.15)  # bias spread across worlds


@pytest.mark.parametrize("saturate", [True, False])
def test_fused_yaw_tracks_the_spinning_body(saturate):
    # the paper fuses integrated gyro with mocap yaw; at 35 rad/s a +-34.9 rad/s gyro saturates
    sp = SensorParams(gyro_range=np.deg2rad(2000.0) if saturate else None)
    rig, p = _hover_rig(sp, spin=36.0)
    errs = []
    for k in range(300):
        rig.measure()
        rig.step_motors(np.full((1, 2), p.weight / 2))
        if k > 100:
            errs.append(np.angle(np.exp(1j * (rig.psi[0] - yaw_of(rig.sim.quaternion)[0]))))
    errs = np.abs(errs)
    assert errs.max() < 0.1  # rad; the torque generation needs psi to a few degrees
    # without the mocap correction the integrated gyro would drift by bias and saturation
    sp0 = SensorParams(yaw_gain=0.0, gyro_range=np.deg2rad(2000.0))
    rig0, _ = _hover_rig(sp0, spin=36.0)
    for _ in range(300):
        rig0.measure()
        rig0.step_motors(np.full((1, 2), p.weight / 2))
    drift = abs(np.angle(np.exp(1j * (rig0.psi[0] - yaw_of(rig0.sim.quaternion)[0]))))
    if saturate:
        assert drift > 5 * errs.max()


def test_fused_and_callback_paths_compute_the_same_flight():
    def run(fused):
        rig, p = _hover_rig(SensorParams(), n=3, seed=4)
        T = np.full(3, p.weight)
        tau = np.tile([[1e-4, -5e-5]], (3, 1))
        for _ in range(100):
            rig.measure()
            if fused:
                rig.step_thrust_torque(T, tau)
            else:
                rig.step_onboard(lambda gyro, psi: bicopter_motor_thrusts(T, tau, psi, p.arm_length))
        return rig.sim.state.copy()

    np.testing.assert_array_equal(run(True), run(False))


def test_rig_is_deterministic_per_seed_and_batched_worlds_differ():
    a, p = _hover_rig(SensorParams(), n=4, seed=7)
    b, _ = _hover_rig(SensorParams(), n=4, seed=7)
    c, _ = _hover_rig(SensorParams(), n=4, seed=8)
    for rig in (a, b, c):
        for _ in range(50):
            m = rig.measure()
            rig.step_thrust_torque(np.full(4, p.weight), 1e-4 * m.xi)
    np.testing.assert_array_equal(a.sim.state, b.sim.state)
    assert not np.array_equal(a.sim.state, c.sim.state)
    assert len({tuple(row) for row in np.round(a.sim.state, 12)}) == 4


def test_quad_rig_has_a_gyro_per_module_and_rejects_the_bicopter_interface():
    rig = FlightRig(QuadParams(), 2, rng=np.random.default_rng(0))
    rig.reset(position=(0, 0, 0.0425))
    m = rig.measure()
    assert m.gyro.shape == (2, 2, 3)
    with pytest.raises(ValueError, match="quadcopter"):
        rig.step_thrust_torque(np.zeros(2), np.zeros((2, 2)))


def test_rig_rejects_bad_input():
    rig, _ = _hover_rig(SensorParams())
    with pytest.raises(ValueError, match="non-finite"):
        rig.step_thrust_torque(np.array([np.nan]), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="shape"):
        rig.step_thrust_torque(np.zeros(2), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="motor_cmd"):
        rig.step_motors(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="yaw_gain"):
        SensorParams(yaw_gain=2.0)
    with pytest.raises(ValueError, match="mocap_pos_std"):
        SensorParams(mocap_pos_std=-1.0)
    with pytest.raises(ValueError, match="physics_hz"):
        RateConfig(physics_hz=1000, onboard_hz=300)


def test_per_world_sensor_params_set_each_worlds_latency_and_noise():
    base = SensorParams.noiseless()
    p = BicopterParams.cw()
    rig = FlightRig(p, 3, sensors=base, rng=np.random.default_rng(0), ground=False, max_mocap_latency=0.05)
    rig.set_sensor_params(SensorParams.noiseless(mocap_latency=0.02), worlds=[1])
    rig.set_sensor_params(SensorParams.noiseless(mocap_latency=0.05, mocap_pos_std=0.01), worlds=[2])
    rig.reset(position=(0, 0, 5.0))
    truth, seen = [], []
    for _ in range(12):
        truth.append(rig.sim.position[:, 2].copy())
        seen.append(rig.measure().position[:, 2])
        rig.step_motors(np.zeros((3, 2)))
    truth, seen = np.array(truth), np.array(seen)
    np.testing.assert_array_equal(seen[:, 0], truth[:, 0])
    np.testing.assert_array_equal(seen[2:, 1], truth[:-2, 1])
    assert np.abs(seen[5:, 2] - truth[:-5, 2]).max() > 1e-3  # noisy and 5 samples late
    assert np.abs(seen[5:, 2] - truth[:-5, 2]).max() < 0.05
    with pytest.raises(ValueError, match="max_mocap_latency"):
        rig.set_sensor_params(SensorParams(mocap_latency=0.08))


def test_rig_rejects_unknown_options_listing_the_valid_ones():
    with pytest.raises(ValueError, match="ground_effect"):
        FlightRig(BicopterParams.cw(), 1, gravity_well=True)


def test_first_measurement_after_reset_has_the_gyro_reading():
    sp = SensorParams.noiseless(gyro_range=np.deg2rad(2000.0))
    rig, _ = _hover_rig(sp, n=2, spin=40.0)
    g = rig.measure().gyro
    assert g[:, 0, 2] == pytest.approx(np.deg2rad(2000.0))  # saturated like every later sample


def test_measuring_some_worlds_equals_those_rows_of_a_full_measure():
    a, p = _hover_rig(SensorParams(), n=3, seed=5)
    b, _ = _hover_rig(SensorParams(), n=3, seed=5)
    for _ in range(5):
        full = a.measure()
        parts = [b.measure([w]) for w in range(3)]  # same draws, world by world
        for w, m in enumerate(parts):
            np.testing.assert_array_equal(m.position[0], full.position[w])
            np.testing.assert_array_equal(m.xi[0], full.xi[w])
            np.testing.assert_array_equal(m.velocity[0], full.velocity[w])
            assert m.psi[0] == full.psi[w]
        for rig in (a, b):
            rig.step_motors(np.full((3, 2), p.weight / 2))
    np.testing.assert_array_equal(a.sim.state, b.sim.state)
    # a world measured twice in one tick advances only its own delay line
    b.measure([2])
    assert b.measure([0]).position.shape == (1, 3)


def test_yaw_quaternion_is_the_level_attitude_of_that_yaw():
    """sim.yaw_quaternion: unit, level (body z = world z), its yaw (sim.yaw_of) the input wrapped to
    (-pi, pi]; a NaN yaw gives NaN in every component. Negative control: another yaw reads back other."""
    from splitflyer_env.sim import quat_to_rot, yaw_quaternion

    psi = np.concatenate([np.linspace(-3.1, 3.1, 41), [5.0, -7.5]])
    q = yaw_quaternion(psi)
    assert q.shape == (psi.size, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(quat_to_rot(q)[:, :, 2], np.tile([0.0, 0.0, 1.0], (psi.size, 1)), atol=1e-15)
    np.testing.assert_allclose(yaw_of(q), np.angle(np.exp(1j * psi)), rtol=0, atol=1e-12)
    assert not np.allclose(yaw_of(yaw_quaternion(psi + 0.1)), np.angle(np.exp(1j * psi)), atol=1e-3)
    assert np.isnan(yaw_quaternion(np.array([np.nan]))).all()
