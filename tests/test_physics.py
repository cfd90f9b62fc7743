"""Physics core tested against physics: equilibria, conservation laws, precession, convergence."""

from __future__ import annotations

import numpy as np
import pytest

from splitflyer_env import (
    BicopterParams,
    ContactParams,
    NonFiniteStateError,
    QuadParams,
    Simulator,
    dynamics,
    split_quad_state,
)
from splitflyer_env.sim import quat_from_euler, quat_to_rot, yaw_of

G = 9.81


def no_drag(p):
    return p.replace(drag_h=0.0, drag_v=0.0)


# ----------------------------------------------------------------------------- parameters
def test_parameters_match_paper_and_derivations():
    p = BicopterParams.cw()
    assert p.mass == pytest.approx(0.026)
    assert p.arm_length == pytest.approx(0.060)
    assert p.inertia == pytest.approx((6.0e-5, 5.5e-5, 11.3e-5))
    # per-propeller drag convention: c m g = 2 D_h l^2 Omega*
    assert p.omega_z_star == pytest.approx(35.0, rel=1e-12)
    assert 2 * p.drag_h * p.arm_length**2 * p.omega_z_star == pytest.approx(p.torque_coeff * p.mass * G)
    assert BicopterParams.ccw().omega_z_star == pytest.approx(-35.0)
    q = QuadParams()
    assert q.mass == pytest.approx(0.0551)
    # parallel-axis theorem with the modules crossed at 90 deg and 22.5 mm from the CoM
    I = q.inertia_matrix
    assert I[0, 0] == pytest.approx(1.41e-4, rel=5e-3)
    assert I[1, 1] == pytest.approx(I[0, 0])
    assert I[2, 2] == pytest.approx(2.26e-4, rel=1e-3)
    assert np.allclose(q.com_geometric, 0.0)
    # CW pair spins opposite to the CCW pair; propellers 120 mm apart within each module
    assert q.rotor_dirs.tolist() == [1, 1, -1, -1]
    r = q.rotor_positions
    assert np.linalg.norm(r[0, :2] - r[1, :2]) == pytest.approx(0.12)
    assert np.dot(r[0, :2] - r[1, :2], r[2, :2] - r[3, :2]) == pytest.approx(0.0, abs=1e-15)
    assert abs(r[0, 2] - r[2, 2]) == pytest.approx(0.045)


@pytest.mark.parametrize(
    "kwargs",
    [dict(mass=-0.01), dict(mass=float("nan")), dict(inertia=(1e-5, -1e-5, 1e-5)), dict(inertia=(1e-5, 1e-5)),
     dict(spin_dir=0), dict(drag_h=-1.0), dict(max_thrust=0.0), dict(motor_tau=float("inf"))],
)
def test_bad_parameters_raise(kwargs):
    with pytest.raises(ValueError, match=list(kwargs)[0].split("_")[0]):
        BicopterParams(**kwargs)


def test_quad_params_reject_wrong_module_direction():
    with pytest.raises(ValueError, match="spin_dir"):
        QuadParams(cw=BicopterParams.ccw())


# ----------------------------------------------------------------------------- equilibria
def test_free_fall_matches_half_g_t_squared():
    sim = Simulator(no_drag(BicopterParams.cw()), 1, ground=False)
    sim.reset(position=(0, 0, 10.0), velocity=(0.3, 0, 0))
    for _ in range(100):
        sim.step(np.zeros((1, 2)), 10)
    t = 1.0
    assert sim.time[0] == pytest.approx(t)
    assert sim.position[0, 2] == pytest.approx(10.0 - 0.5 * G * t * t, abs=1e-9)
    assert sim.position[0, 0] == pytest.approx(0.3 * t, abs=1e-12)
    assert sim.velocity[0, 2] == pytest.approx(-G * t, abs=1e-9)


def test_quad_hover_with_equal_thrusts_stays_put_and_does_not_spin():
    q = QuadParams()
    sim = Simulator(q, 1, ground=False)
    f = q.weight / 4
    sim.reset(position=(0, 0, 1.0), thrusts=[f] * 4)
    for _ in range(500):
        sim.step(np.full((1, 4), f), 10)
    assert np.abs(sim.position[0] - [0, 0, 1.0]).max() < 1e-9
    assert np.abs(sim.body_rates[0]).max() < 1e-12


@pytest.mark.parametrize("module", ["cw", "ccw"])
@pytest.mark.parametrize("omega0", [0.0, 10.0])
def test_bicopter_converges_to_relaxed_hover_spin(module, omega0):
    p = getattr(BicopterParams, module)()
    sim = Simulator(p, 1, ground=False)
    f = p.weight / 2
    sim.reset(position=(0, 0, 1.0), body_rates=(0, 0, p.spin_dir * omega0), thrusts=[f, f])
    for _ in range(2000):  # 20 s ~ 7.7 spin-up time constants
        sim.step(np.full((1, 2), f), 10)
    assert sim.body_rates[0, 2] == pytest.approx(p.omega_z_star, rel=0.01)
    zb = sim.z_body()[0]
    assert zb[2] > 1 - 1e-9  # stays upright
    assert np.abs(sim.position[0] - [0, 0, 1.0]).max() < 1e-6


def test_spin_up_follows_first_order_time_constant():
    p = BicopterParams.cw()
    sim = Simulator(p, 1, ground=False)
    f = p.weight / 2
    sim.reset(position=(0, 0, 1.0), body_rates=(0, 0, 10.0), thrusts=[f, f])
    T = p.spin_up_time_constant
    n = int(round(T * 100))
    for _ in range(n):
        sim.step(np.full((1, 2), f), 10)
    expected = p.omega_z_star + (10.0 - p.omega_z_star) * np.exp(-n / 100 / T)
    assert sim.body_rates[0, 2] == pytest.approx(expected, rel=1e-4)


# ----------------------------------------------------------------------------- conservation & order
def _tumbling_sim(physics_hz=1000, n=1):
    p = no_drag(BicopterParams.cw())
    sim = Simulator(p, n, physics_hz=physics_hz, ground=False)
    R = quat_to_rot(quat_from_euler(0.3, -0.2, 0.5))
    sim.set_inertia(R @ np.diag([6.0e-5, 5.5e-5, 11.3e-5]) @ R.T)  # full, non-diagonal inertia
    sim.reset(position=(0, 0, 5), quaternion=quat_from_euler(0.2, 0.1, -0.4), body_rates=(2.0, -3.0, 30.0))
    return sim


def test_torque_free_body_conserves_angular_momentum_and_energy():
    sim = _tumbling_sim()
    L0, E0 = sim.angular_momentum()[0].copy(), sim.rotational_energy()[0]
    for _ in range(1000):  # 10 s
        sim.step(np.zeros((1, 2)), 10)
    L1, E1 = sim.angular_momentum()[0], sim.rotational_energy()[0]
    assert np.linalg.norm(L1 - L0) / np.linalg.norm(L0) < 1e-8
    assert abs(E1 - E0) / E0 < 1e-8
    assert np.linalg.norm(sim.quaternion[0]) == pytest.approx(1.0, abs=1e-14)
    # it really tumbles (the test would be vacuous for a pure spin about a principal axis)
    assert np.abs(sim.body_rates[0, :2]).max() > 1.0


def test_integrator_error_shrinks_at_fourth_order():
    def run(hz):
        p = no_drag(BicopterParams.cw()).replace(motor_tau=0.05)
        sim = Simulator(p, 1, physics_hz=hz, ground=False)
        sim.reset(position=(0, 0, 5), quaternion=quat_from_euler(0.2, 0.1, -0.4), body_rates=(2.0, -3.0, 30.0))
        cmd = np.array([[0.2, 0.05]])  # unequal thrusts: torque, translation and motor lag all couple
        sim.step(cmd, int(hz * 0.5))
        return sim.state[0].copy()

    ref = run(16000)
    errs = [np.abs(run(hz) - ref).max() for hz in (250, 500, 1000)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.5) and np.all(orders < 4.6), (errs, orders)


# ----------------------------------------------------------------------------- gyroscopic motion
@pytest.mark.parametrize("module", ["cw", "ccw"])
def test_gyroscopic_precession_rate_and_direction(module):
    p = getattr(BicopterParams, module)()
    sim = Simulator(p, 1, ground=False)
    f = p.weight / 2
    omega = p.omega_z_star
    sim.reset(position=(0, 0, 1.0), body_rates=(0, 0, omega), thrusts=[f, f])
    tau = np.array([1.0e-3, 0.0, 0.0])  # 1 mN m about x_w
    sim.external_torque[0] = tau
    T = 0.2
    sim.step(np.full((1, 2), f), int(T * 1000))
    zb = sim.z_body()[0]
    rate = tau[0] / (p.inertia[2] * omega)  # signed: z_b moves along +tau for CW, -tau for CCW
    # paper's reduced dynamics: xi_dot = -J tau / (I_z Omega*) with z_b ~ (xi_y, -xi_x, 1)
    xi_dot = np.array([[0, -1], [1, 0]]) @ tau[:2] / (p.inertia[2] * omega)
    assert zb[0] == pytest.approx(rate * T, rel=0.05)
    assert zb[0] == pytest.approx(xi_dot[1] * T, rel=0.05)
    assert abs(zb[1]) < 0.1 * abs(zb[0])  # along the torque, not across it
    assert np.sign(zb[0]) == p.spin_dir


def test_cycle_averaged_drag_torque_is_minus_l2_Dv_xi_dot():
    p = BicopterParams.cw()
    sim = Simulator(p, 1, ground=False)
    xi_dot = np.array([0.2, -0.1])  # world horizontal angular velocity of z_b
    torques = []
    for psi in np.linspace(0, 2 * np.pi, 64, endpoint=False):
        q = quat_from_euler(0.0, 0.0, psi)
        R = quat_to_rot(q)
        omega_body = R.T @ np.array([xi_dot[0], xi_dot[1], 0.0]) + [0, 0, p.omega_z_star]
        sim.reset(position=(0, 0, 1), quaternion=q, body_rates=omega_body, thrusts=[0.0, 0.0])
        w = sim.wrench(0)
        torques.append((R @ w[3:6])[:2])
    avg = np.mean(torques, axis=0)
    # per-propeller D_v: the paper's -1/2 l^2 D_v xi_dot reads D_v as the two-propeller sum
    assert avg == pytest.approx(-p.arm_length**2 * p.drag_v * xi_dot, rel=1e-9)
    # instantaneous torque is not the average (the simulator does not use the averaged form)
    assert np.ptp(np.array(torques)[:, 0]) > 0.5 * np.abs(avg).max()


def test_relaxed_hover_drag_forces_cancel_and_yaw_balance():
    p = BicopterParams.cw()
    sim = Simulator(p, 1, ground=False)
    f = p.weight / 2
    sim.reset(position=(0, 0, 1), body_rates=(0, 0, p.omega_z_star), thrusts=[f, f])
    w = sim.wrench(0)
    assert w[:3] == pytest.approx([0, 0, p.weight], abs=1e-15)
    assert w[3:] == pytest.approx([0, 0, 0], abs=1e-15)


# ----------------------------------------------------------------------------- batching
def _random_worlds(n, seed):
    rng = np.random.default_rng(seed)
    p = BicopterParams.cw()
    sim = Simulator(p, n)
    sim.reset(
        position=np.c_[rng.uniform(-1, 1, (n, 2)), rng.uniform(0.0, 0.3, n)],
        velocity=rng.normal(0, 0.5, (n, 3)),
        quaternion=quat_from_euler(*rng.normal(0, 0.3, (3, n))),
        body_rates=np.c_[rng.normal(0, 1, (n, 2)), rng.normal(20, 10, n)],
        thrusts=rng.uniform(0, 0.2, (n, 2)),
    )
    sim.wind[:] = rng.normal(0, 0.5, (n, 3))
    cmds = rng.uniform(0, 0.22, (20, n, 2))
    return sim, cmds


def test_batched_equals_one_by_one():
    n = dynamics.PARALLEL_MIN_WORLDS + 44  # exercises the parallel build against the serial one
    batched, cmds = _random_worlds(n, 0)
    start = batched.state.copy()
    wind = batched.wind.copy()
    for c in cmds:
        batched.step(c, 10)
    assert np.any(batched.crashed | (batched.impact_speed >= 0))  # some worlds touch the ground
    for i in range(0, n, 37):
        single = Simulator(BicopterParams.cw(), 1)
        single.state[:] = start[i]
        single.wind[:] = wind[i]
        for c in cmds:
            single.step(c[i : i + 1], 10)
        np.testing.assert_array_equal(single.state[0], batched.state[i])


def test_same_input_same_trajectory():
    a, cmds = _random_worlds(8, 1)
    b, _ = _random_worlds(8, 1)
    for c in cmds:
        a.step(c, 10)
        b.step(c, 10)
    np.testing.assert_array_equal(a.state, b.state)


# ----------------------------------------------------------------------------- split
def test_split_conserves_momentum_and_energy_mid_air():
    q = QuadParams()
    sim = Simulator(q, 3, ground=False)
    rng = np.random.default_rng(2)
    sim.reset(
        position=rng.normal(0, 1, (3, 3)),
        velocity=rng.normal(0, 1, (3, 3)),
        quaternion=quat_from_euler(*rng.normal(0, 0.5, (3, 3))),
        body_rates=rng.normal(0, 3, (3, 3)),
        thrusts=rng.uniform(0, 0.2, (3, 4)),
    )
    r = split_quad_state(sim.state, q)
    m_cw, m_ccw, m_a = q.cw.mass, q.ccw.mass, q.attachment_mass
    P0 = q.mass * sim.velocity
    P1 = m_cw * r.cw[:, 3:6] + m_ccw * r.ccw[:, 3:6] + m_a * r.attachment_velocity
    np.testing.assert_allclose(P1, P0, atol=1e-14)
    # angular momentum about the world origin: orbital + spin
    L0 = q.mass * np.cross(sim.position, sim.velocity) + sim.angular_momentum()
    L1 = m_a * np.cross(r.attachment_position, r.attachment_velocity)
    for mod, s in ((q.cw, r.cw), (q.ccw, r.ccw)):
        Rm = quat_to_rot(s[:, 6:10])
        L1 = L1 + mod.mass * np.cross(s[:, 0:3], s[:, 3:6]) + np.einsum("nij,jk,nk->ni", Rm, mod.inertia_matrix, s[:, 10:13])
    np.testing.assert_allclose(L1, L0, atol=1e-14)
    # centre of mass and kinetic energy unchanged at the instant of the split
    com = (m_cw * r.cw[:, :3] + m_ccw * r.ccw[:, :3] + m_a * r.attachment_position) / q.mass
    np.testing.assert_allclose(com, sim.position, atol=1e-14)
    ke0 = 0.5 * q.mass * np.sum(sim.velocity**2, 1) + sim.rotational_energy()
    ke1 = 0.5 * m_a * np.sum(r.attachment_velocity**2, 1)
    for mod, s in ((q.cw, r.cw), (q.ccw, r.ccw)):
        ke1 = ke1 + 0.5 * mod.mass * np.sum(s[:, 3:6] ** 2, 1) + 0.5 * np.einsum("ni,ij,nj->n", s[:, 10:13], mod.inertia_matrix, s[:, 10:13])
    np.testing.assert_allclose(ke1, ke0, rtol=1e-12)
    # attitudes continuous: CW keeps the quad frame, CCW is the quad frame turned 90 deg about z
    np.testing.assert_allclose(quat_to_rot(r.cw[:, 6:10]), quat_to_rot(sim.quaternion), atol=1e-12)
    np.testing.assert_allclose(r.cw[:, 13:], sim.thrusts[:, :2])
    np.testing.assert_allclose(r.ccw[:, 13:], sim.thrusts[:, 2:])


def test_split_modules_fly_on_as_bicopters():
    q = QuadParams()
    sim = Simulator(q, 1, ground=False)
    sim.reset(position=(0, 0, 1), body_rates=(0, 0, 2.0), thrusts=[q.hover_thrust_per_motor] * 4)
    r = split_quad_state(sim.state, q)
    cw = Simulator(q.cw, 1, ground=False)
    cw.state[:] = r.cw
    cw.step(np.full((1, 2), q.cw.weight / 2), 100)
    assert np.all(np.isfinite(cw.state))
    assert cw.body_rates[0, 2] > 2.0  # the CW module now spins up under its unbalanced yaw torque


def test_split_rejects_bad_input():
    with pytest.raises(ValueError, match="shape"):
        split_quad_state(np.zeros((2, 15)), QuadParams())
    with pytest.raises(ValueError, match="QuadParams"):
        split_quad_state(np.zeros((2, 17)), BicopterParams())


# ----------------------------------------------------------------------------- ground and platform
def test_rests_on_ground_without_crash_and_hard_impact_is_a_crash():
    p = BicopterParams.cw()
    sim = Simulator(p, 2)
    sim.reset(position=[(0, 0, 0.05), (1, 0, 3.0)])
    for _ in range(300):
        sim.step(np.zeros((2, 2)), 10)
    # world 0 settles on its feet with the static sink m g / (4 k)
    sink = p.weight / (4 * ContactParams().stiffness)
    assert sim.position[0, 2] == pytest.approx(p.foot_depth - sink, abs=2e-5)
    assert np.abs(sim.velocity[0]).max() < 1e-4
    assert not sim.crashed[0]
    # world 1 fell 3 m (7.7 m/s): a crash; it still does not sink through the floor
    assert sim.crashed[1]
    assert sim.position[1, 2] > 0.0


def test_takes_off_from_and_lands_on_the_ground():
    p = BicopterParams.cw()
    sim = Simulator(p, 1)
    sim.reset(position=(0, 0, p.foot_depth))
    sim.step(np.full((1, 2), 0.8 * p.max_thrust), 300)  # 1.4 x the weight: lifts off
    assert sim.position[0, 2] > p.foot_depth + 0.05
    sim.step(np.full((1, 2), 0.45 * p.weight), 3000)  # slightly less than the weight: sinks back
    assert sim.position[0, 2] < p.foot_depth + 1e-3
    assert not sim.crashed[0]


def test_launch_platform_spins_up_and_releases_at_lift_off():
    p = BicopterParams.cw()
    sim = Simulator(p, 1)
    sim.reset(position=(0.5, -0.5, p.foot_depth), on_platform=True, platform_target=10.0)
    sim.step(np.full((1, 2), 0.4 * p.weight), 1000)  # 1 s at 80 % of the weight: held
    assert sim.on_platform[0] and not sim.released[0]
    assert sim.body_rates[0, 2] == pytest.approx(10.0)
    assert np.abs(sim.position[0] - [0.5, -0.5, p.foot_depth]).max() < 1e-12
    assert sim.z_body()[0, 2] == pytest.approx(1.0)
    psi0 = yaw_of(sim.quaternion)[0]
    sim.step(np.full((1, 2), 0.4 * p.weight), 10)
    assert np.angle(np.exp(1j * (yaw_of(sim.quaternion)[0] - psi0))) == pytest.approx(0.1, abs=1e-9)
    sim.step(np.full((1, 2), 0.7 * p.weight), 300)  # thrust above weight: lifts off with its spin
    assert sim.released[0] and not sim.on_platform[0]
    assert sim.position[0, 2] > p.foot_depth + 0.02
    assert sim.body_rates[0, 2] > 9.0


def test_ground_effect_adds_thrust_near_the_floor_only():
    p = BicopterParams.cw()
    hz = []
    for ge in (False, True):
        sim = Simulator(p, 2, ground=False, ground_effect=ge)
        sim.reset(position=[(0, 0, 0.03), (0, 0, 2.0)], thrusts=[0.1, 0.1])
        hz.append([sim.wrench(0)[2], sim.wrench(1)[2]])
    (near0, far0), (near1, far1) = hz
    assert near1 > 1.3 * near0
    assert far1 == pytest.approx(far0, rel=1e-3)


# ----------------------------------------------------------------------------- bad input
def test_bad_commands_and_states_raise():
    sim = Simulator(BicopterParams.cw(), 2)
    with pytest.raises(ValueError, match="shape"):
        sim.step(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        sim.step(np.array([[0.1, np.nan], [0.1, 0.1]]))
    before = sim.state.copy()
    with pytest.raises(ValueError, match="non-finite"):
        sim.step(np.array([[0.1, 0.1], [np.inf, 0.1]]))
    np.testing.assert_array_equal(sim.state, before)  # a rejected command changes nothing
    with pytest.raises(ValueError, match="n_steps"):
        sim.step(np.zeros((2, 2)), 0)
    with pytest.raises(ValueError, match="position"):
        sim.reset(position=(0, np.nan, 0))
    with pytest.raises(ValueError, match="quaternion"):
        sim.reset(quaternion=(0, 0, 0, 0))
    with pytest.raises(ValueError, match="num_worlds"):
        Simulator(BicopterParams.cw(), 0)
    with pytest.raises(ValueError, match="inertia"):
        sim.set_inertia(-np.eye(3))
    sim.wind[1] = np.nan  # a corrupted input that makes the state non-finite is reported
    with pytest.raises(NonFiniteStateError) as err:
        sim.step(np.full((2, 2), 0.1))
    assert err.value.worlds.tolist() == [1]
    assert np.all(np.isfinite(sim.state[1]))  # frozen at its last finite state
