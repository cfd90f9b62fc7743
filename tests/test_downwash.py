"""The downwash law (splitflyer_env.downwash) against momentum theory and the round-jet spreading it
is built from, at several depths and offsets, with negative controls."""

from __future__ import annotations

import math

import numpy as np
import pytest

from splitflyer_env import BicopterParams
from splitflyer_env.downwash import (
    climb_thrust_ratio,
    downwash_forces,
    hover_induced_velocity,
    wake_sigma,
    wake_speed,
)
from splitflyer_env.params import AIR_DENSITY, WAKE_SPREAD_RATE

P = BicopterParams.cw()
R = P.prop_radius
T = P.weight / 2  # one rotor at hover


def test_hover_induced_velocity_is_momentum_theory():
    """v_h = sqrt(T / (2 rho A)): 4.7 m/s for the module's rotor at hover (the value the envs' wind
    bound cites); T = 2 rho A v_h^2 back."""
    v = float(hover_induced_velocity(T, R))
    A = math.pi * R ** 2
    assert 2 * AIR_DENSITY * A * v ** 2 == pytest.approx(T, rel=1e-12)
    assert 4.5 < v < 4.9


def test_wake_at_the_disk_and_its_momentum_flux():
    """At the disk the centreline speed is momentum theory's far-wake 2 v_h; at every depth the
    momentum flux rho int w^2 dA equals the thrust (the jet conserves it)."""
    assert float(wake_speed(T, 1e-12, 0.0, R)) == pytest.approx(2 * float(hover_induced_velocity(T, R)), rel=1e-9)
    for d in (0.02, 0.045, 0.1, 0.3, 1.0):
        r = np.linspace(0.0, 2.0, 400_001)
        flux = getattr(np, "trapezoid", getattr(np, "trapz", None))(AIR_DENSITY * wake_speed(T, d, r, R) ** 2 * 2 * math.pi * r, r)
        assert flux == pytest.approx(T, rel=1e-6), d


def test_wake_spreads_at_the_round_jet_rate():
    """The half-velocity radius grows at Pope's S = 0.094 per unit depth; the centreline speed falls
    as 1 / sigma(d) (negative control: not as a non-spreading column)."""
    def half_radius(d):
        wc = float(wake_speed(T, d, 0.0, R))
        return float(np.interp(0.5, (wake_speed(T, d, np.linspace(0, 1, 20001), R) / wc)[::-1],
                               np.linspace(0, 1, 20001)[::-1]))

    slope = (half_radius(0.8) - half_radius(0.3)) / 0.5
    assert slope == pytest.approx(WAKE_SPREAD_RATE, rel=1e-3)
    w1, w2 = float(wake_speed(T, 0.2, 0.0, R)), float(wake_speed(T, 0.6, 0.0, R))
    assert w1 / w2 == pytest.approx(float(wake_sigma(0.6, R) / wake_sigma(0.2, R)), rel=1e-12)
    assert w1 / w2 > 1.5  # it decays


def test_no_wake_above_the_rotor_or_far_off_axis():
    assert float(wake_speed(T, -0.05, 0.0, R)) == 0.0
    assert float(wake_speed(T, 0.0, 0.0, R)) == 0.0
    assert float(wake_speed(T, 0.1, 1.0, R)) < 1e-12
    assert float(wake_speed(0.0, 0.1, 0.0, R)) == 0.0


def _climb_ratio_oracle(y: float) -> float:
    """T_c / T at constant power in climb y = V / v_h, from the cubic x (x + y)^2 = 1 by numpy's roots
    (the one real positive root), independently of the library's Newton iteration."""
    roots = np.roots([1.0, 2.0 * y, y * y, -1.0])
    x = float(max(r.real for r in roots if abs(r.imag) < 1e-9 and r.real > 0))
    return 1.0 / (x + y)


def test_climb_thrust_ratio_is_momentum_theory():
    """No loss without inflow; in the fully developed wake (y = 2) the rotor keeps 1 / (x + 2) with
    x (x + 2)^2 = 1 (45 %); monotone, never negative; constant power: T_c (V + v_c) = T v_h."""
    ys = np.array([0.0, 0.1, 0.5, 1.0, 2.0, 5.0, 20.0])
    got = climb_thrust_ratio(ys)
    np.testing.assert_allclose(got, [_climb_ratio_oracle(y) for y in ys], rtol=1e-12)
    assert got[0] == 1.0 and 0.44 < got[4] < 0.46
    assert np.all(np.diff(got) < 0) and np.all(got > 0)
    x = 1.0 / got - ys  # the induced velocity over v_h
    np.testing.assert_allclose(got * (ys + x), 1.0, rtol=1e-12)  # the same power as in hover


def test_force_on_a_rotor_below_is_its_thrust_loss():
    """Upright lower body: the force on each of its rotors is its thrust loss, down, in the summed
    wake speed there; tilted: along its tilted thrust axis; a rotor outside the wakes (the crossed
    modules at the docked offset: the lower rotors 85 mm off the upper axes) loses almost nothing;
    an idle rotor nothing; the upper body below the lower one pushes nothing."""
    up = np.array([[[0.0, P.arm_length, 1.045], [0.0, -P.arm_length, 1.045]]])
    th = np.array([[T, T]])
    lo = np.array([[[0.0, P.arm_length, 0.9], [P.arm_length, 0.0, 1.0]]])
    tl = np.array([[T, T]])
    f = downwash_forces(up, th, lo, tl, np.eye(3)[None], R)
    w0 = float(wake_speed(T, 0.145, 0.0, R) + wake_speed(T, 0.145, 2 * P.arm_length, R))
    loss = T * (1 - _climb_ratio_oracle(w0 / float(hover_induced_velocity(T, R))))
    np.testing.assert_allclose(f[0, 0], [0.0, 0.0, -loss], rtol=1e-12)
    assert 0.2 * T < loss < T
    assert abs(f[0, 1, 2]) < 0.01 * T  # 85 mm off both upper axes, 45 mm below
    c, s_ = math.cos(0.3), math.sin(0.3)
    Rx = np.array([[1, 0, 0], [0, c, -s_], [0, s_, c]])
    ft = downwash_forces(up, th, lo, tl, Rx[None], R)[0, 0]
    np.testing.assert_allclose(ft, -loss * Rx[:, 2], rtol=1e-12)
    assert not downwash_forces(up, th, lo, np.zeros((1, 2)), np.eye(3)[None], R).any()  # idle rotors
    assert not downwash_forces(lo, tl, up, th, np.eye(3)[None], R).any()  # negative control: nothing upwards


# ====================================================================== in the world
def _pair(offset, downwash=True, thrust=None, robots=1, per_arena=1):
    """Robots split into two modules, the CCW one at ``offset`` (m) from the CW one, level, still."""
    from splitflyer_env import QuadParams
    from splitflyer_env.params import PhysicsModel
    from splitflyer_env.sensors import SensorParams
    from splitflyer_env.world import SplitFlyerWorld

    qp = QuadParams()
    w = SplitFlyerWorld(qp, robots, sensors=SensorParams.noiseless(), robots_per_arena=per_arena,
                        physics=PhysicsModel.paper().replace(downwash=downwash))
    r = np.arange(robots)
    pos = np.zeros((robots, 2, 3))
    pos[:, 0] = [0.0, 0.0, 1.5]
    pos[:, 1] = pos[:, 0] + np.asarray(offset)
    pos[:, :, 1] += 2.0 * r[:, None]  # robots 2 m apart along y
    f = np.full((2 * robots, 2), qp.cw.weight / 2 if thrust is None else thrust)
    w.reset_split(r, position=pos.reshape(-1, 3), thrusts=f)
    return w, qp


@pytest.mark.parametrize("offset", [(0.0, 0.0, -0.1), (0.0, 0.03, -0.2), (0.02, -0.01, -0.5), (0.0, 0.0, -1.0)])
def test_world_downwash_is_the_law_on_the_lower_module(offset):
    """Two split modules, the CCW one below the CW one at a few depths and offsets: the force on the
    lower module is the law written out here (momentum theory's wake spreading at Pope's rate, summed
    over the upper rotors at each lower rotor), the torque its lever arms'; the
    upper module feels nothing; after one control period the lower module has gained F dt / m of
    vertical speed against the same pair without downwash (momentum theory's thrust loss of each
    lower rotor in the summed wake, the oracle's own cubic root)."""
    w, qp = _pair(offset)
    F, tau = w.downwash_wrench()
    m = qp.cw
    l = m.arm_length
    up = np.array([[0.0, l, 1.5], [0.0, -l, 1.5]])  # CW module's rotors (sigma l e_2, level, yaw 0)
    # CCW module: its own body frame, level, yaw 0: rotors at sigma l e_2 of it
    lo = np.array([[0.0, l, 0.0], [0.0, -l, 0.0]]) + np.array([0.0, 0.0, 1.5]) + np.asarray(offset)
    want_f, want_tau = np.zeros(3), np.zeros(3)
    T = m.weight / 2
    v_h = math.sqrt(T / (2 * AIR_DENSITY * math.pi * R ** 2))
    for pl in lo:
        wsum = 0.0
        for pu in up:
            d = pu[2] - pl[2]
            r = math.hypot(pu[0] - pl[0], pu[1] - pl[1])
            sig = R / math.sqrt(2) + WAKE_SPREAD_RATE / math.sqrt(2 * math.log(2)) * d
            wsum += math.sqrt(T / (AIR_DENSITY * math.pi * sig ** 2)) * math.exp(-0.5 * (r / sig) ** 2)
        fz = -T * (1 - _climb_ratio_oracle(wsum / v_h))
        want_f[2] += fz
        want_tau += np.cross(pl - lo.mean(axis=0), [0.0, 0.0, fz])
    np.testing.assert_allclose(F[0, 1], want_f, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(tau[0, 1], want_tau, rtol=1e-10, atol=1e-15)
    assert not F[0, 0].any() and not tau[0, 0].any()
    # its effect on the motion: one control period against the same pair with downwash off
    w_off, _ = _pair(offset, downwash=False)
    hover = np.full((1, 2, 2), m.weight / 2)
    w.step_motors(hover)
    w_off.step_motors(hover)
    dv = w.modules.sim.velocity[1, 2] - w_off.modules.sim.velocity[1, 2]
    assert dv == pytest.approx(want_f[2] / qp.ccw.mass * 0.01, rel=0.05)
    assert w.modules.sim.velocity[0, 2] == w_off.modules.sim.velocity[0, 2]  # the upper one: as without


def test_world_downwash_negative_controls():
    """Off: no force and the world's external forces stay the air-flow ones (bit for bit as before);
    side by side (the same height): no force; robots of different arenas do not feel each other,
    robots of one arena do."""
    w, _ = _pair((0.0, 0.0, -0.2), downwash=False)
    assert not w.downwash
    w.step_motors(np.full((1, 2, 2), 0.1))
    assert not w.modules.external_force.any()
    w, _ = _pair((0.3, 0.0, 0.0))
    F, _ = w.downwash_wrench()
    assert not F.any()
    # two robots, each one's modules side by side; robot 1 put 0.3 m right below robot 0: in one
    # arena robot 0's wakes push robot 1's modules, in two arenas (two vector-env worlds) they do not
    for per_arena, coupled in ((2, True), (1, False)):
        w, qp = _pair((0.5, 0.0, 0.0), robots=2, per_arena=per_arena)
        x = w.modules.sim.state.copy()
        x[2:4, 0:3] = x[0:2, 0:3] - [0.0, 0.0, 0.3]  # robot 1 right below robot 0
        w.modules.sim.reset(position=x[:, 0:3], thrusts=np.full((4, 2), qp.cw.weight / 2))
        F, _ = w.downwash_wrench()
        assert (np.abs(F[1, :, 2]).max() > 1e-3) == coupled, per_arena


def test_compiled_world_step_equals_the_numpy_law():
    """The world's compiled per-period wrench (what it applies) equals its numpy reference
    (:meth:`downwash_wrench`, built on :func:`downwash_forces`), split and docked robots, one arena
    of three robots, tilted, spinning bodies; and the rigs get it on top of the air acceleration."""
    from splitflyer_env import QuadParams
    from splitflyer_env.params import PhysicsModel
    from splitflyer_env.sensors import SensorParams
    from splitflyer_env.sim import quat_from_euler
    from splitflyer_env.world import SplitFlyerWorld

    qp = QuadParams()
    rng = np.random.default_rng(0)
    w = SplitFlyerWorld(qp, 3, sensors=SensorParams.noiseless(), robots_per_arena=3,
                        physics=PhysicsModel.paper().replace(downwash=True))
    w.reset_docked([0], position=(0.0, 0.0, 1.6), quaternion=quat_from_euler(0.1, -0.05, 0.3), thrusts=(0.13,) * 4)
    pos = np.array([[0.02, 0.01, 1.3], [0.05, -0.03, 1.0], [0.0, 0.06, 0.8], [-0.04, 0.0, 0.5]])
    q = quat_from_euler(rng.uniform(-0.1, 0.1, 4), rng.uniform(-0.1, 0.1, 4), rng.uniform(-3, 3, 4))
    w.reset_split([1, 2], position=pos, quaternion=q, thrusts=rng.uniform(0.08, 0.16, (4, 2)))
    F, tau = w.downwash_wrench()
    assert np.abs(F).max() > 1e-3  # they do push each other
    accel = np.array([[0.1, 0.0, 0.0], [0.0, -0.2, 0.05], [0.0, 0.0, 0.0]])
    w.set_external_acceleration(accel)
    w._apply_downwash()
    np.testing.assert_allclose(w.quad.external_force[0], qp.mass * accel[0] + F[0, 0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(w.quad.external_torque[0] if hasattr(w.quad, "external_torque") else
                               w.quad.sim.external_torque[0], tau[0, 0], rtol=1e-10, atol=1e-15)
    for r in (1, 2):
        for k in range(2):
            np.testing.assert_allclose(w.modules.external_force[2 * r + k],
                                       w.modules.mass[2 * r + k] * accel[r] + F[r, k], rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(w.modules.sim.external_torque[2 * r + k], tau[r, k], rtol=1e-10, atol=1e-15)
