"""The downwash law (splitflyer_env.downwash) against momentum theory and the round-jet spreading it
is built from, at several depths and offsets, with negative controls."""

from __future__ import annotations

import math

import numpy as np
import pytest

from splitflyer_env import BicopterParams
from splitflyer_env.downwash import (
    AIR_DENSITY,
    JET_SPREAD_RATE,
    downwash_forces,
    hover_induced_velocity,
    wake_sigma,
    wake_speed,
)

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
    assert slope == pytest.approx(JET_SPREAD_RATE, rel=1e-3)
    w1, w2 = float(wake_speed(T, 0.2, 0.0, R)), float(wake_speed(T, 0.6, 0.0, R))
    assert w1 / w2 == pytest.approx(float(wake_sigma(0.6, R) / wake_sigma(0.2, R)), rel=1e-12)
    assert w1 / w2 > 1.5  # it decays


def test_no_wake_above_the_rotor_or_far_off_axis():
    assert float(wake_speed(T, -0.05, 0.0, R)) == 0.0
    assert float(wake_speed(T, 0.0, 0.0, R)) == 0.0
    assert float(wake_speed(T, 0.1, 1.0, R)) < 1e-12
    assert float(wake_speed(0.0, 0.1, 0.0, R)) == 0.0


def test_force_on_a_rotor_below_is_the_drag_law_in_that_wind():
    """Upright lower body: the force on each of its rotors is -D_v w (down), w the summed wake speed
    at it; tilted: -R diag(D_h, D_h, D_v) R^T w e_z, which has a horizontal part; nothing on a rotor
    outside the wake (the crossed modules at the docked offset: the lower rotors sit 85 mm off the
    upper axes)."""
    up = np.array([[[0.0, P.arm_length, 1.045], [0.0, -P.arm_length, 1.045]]])
    th = np.array([[T, T]])
    lo = np.array([[[0.0, P.arm_length, 0.9], [P.arm_length, 0.0, 1.0]]])
    f = downwash_forces(up, th, lo, np.eye(3)[None], P.drag_h, P.drag_v, R)
    w0 = float(wake_speed(T, 0.145, 0.0, R) + wake_speed(T, 0.145, 2 * P.arm_length, R))
    np.testing.assert_allclose(f[0, 0], [0.0, 0.0, -P.drag_v * w0], rtol=1e-12)
    assert abs(f[0, 1, 2]) < 0.005 * P.weight  # 85 mm off both upper axes, 45 mm below: < 0.5 % of the weight
    assert abs(f[0, 0, 2]) > 0.3 * P.weight  # on an axis, 145 mm below: a third of the weight
    c, s = math.cos(0.3), math.sin(0.3)
    Rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    ft = downwash_forces(up, th, lo, Rx[None], P.drag_h, P.drag_v, R)[0, 0]
    want = -Rx @ np.diag([P.drag_h, P.drag_h, P.drag_v]) @ Rx.T @ np.array([0.0, 0.0, w0])
    np.testing.assert_allclose(ft, want, rtol=1e-12)
    assert abs(ft[1]) > 1e-4  # the tilted rotor's drag has a horizontal part
    # negative control: the upper body below the lower one pushes nothing
    f_rev = downwash_forces(lo, th, up, np.eye(3)[None], P.drag_h, P.drag_v, R)
    assert not f_rev.any()
