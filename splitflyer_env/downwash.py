"""Downwash between bodies: the wake of one body's rotors pushing on a body below it.

A law from two classical results, no constant fitted to the SplitFlyer:

* **momentum theory** (Leishman, *Principles of Helicopter Aerodynamics*, 2nd ed., ch. 2): a rotor
  of thrust T and disk area A = pi R^2 in hover induces v_h = sqrt(T / (2 rho A)) at the disk; its
  fully developed wake moves at 2 v_h through the contracted area A / 2 and carries the momentum
  flux T;
* **the turbulent round jet** (Pope, *Turbulent Flows*, 2000, ch. 5, Table 5.1): farther down the
  wake spreads linearly with distance, its half-velocity radius growing at S = 0.094 per unit
  length, with a self-similar (near Gaussian) profile, conserving its momentum flux.

So the downward wake speed at depth d below a rotor and radius r off its axis is

    w(r, d) = w_c(d) exp(-r^2 / (2 sigma(d)^2)),  sigma(d) = R / sqrt(2) + (S / sqrt(2 ln 2)) d,
    w_c(d) = sqrt(T / (rho pi sigma(d)^2)),

matched at the disk (d = 0) to momentum theory's wake: w_c(0) = 2 v_h and a momentum flux
rho int w^2 dA = T at every depth. The wake only flows down (d > 0; nothing above a rotor), along
the vertical (the bodies fly near upright). The wakes of several rotors add as speeds.

**What a rotor in the wake feels: a thrust loss.** A rotor with its own thrust T_l sitting in a
downward stream w is, to the air, a rotor climbing at V = w. Momentum theory's climb relations
(Leishman, ch. 2) at the rotor's unchanged power (a modelling choice: the motor's power does not
follow the inflow within a control period) give its thrust T_c = T_l / (x + y), with y = w / v_h
(v_h of T_l) and x the induced-velocity ratio solving x (x + y)^2 = 1: no loss at y = 0, 55 % of
T_l lost in the fully developed wake (y = 2), never more than T_l. The loss T_l - T_c acts along
the lower rotor's own thrust axis, at the rotor (so a wake on one rotor also tilts the body). The
rotor-drag law is not used for it: it is a small-airspeed law (below the induced velocity), and a
wake of several m/s through it would push harder than the rotor's whole thrust.
:func:`wake_speed`, :func:`climb_thrust_ratio` and :func:`downwash_forces` compute it.
"""

from __future__ import annotations

import math

import numpy as np

from . import libm
from ._jit import jit
from .dynamics import STATE_DIM, WP_MASS, WP_ROTORS, _rot
from .params import AIR_DENSITY, WAKE_SPREAD_RATE

_jit = jit()

GAUSSIAN_HALF_WIDTH = math.sqrt(2.0 * math.log(2.0))  # r_1/2 = sigma sqrt(2 ln 2) for a Gaussian profile
CLIMB_NEWTON_STEPS = 60  # Newton steps of climb_thrust_ratio (numpy and compiled alike; converged to rounding in < 10)


def hover_induced_velocity(thrust, prop_radius: float, rho: float = AIR_DENSITY) -> np.ndarray:
    """Momentum theory's induced velocity v_h = sqrt(T / (2 rho pi R^2)) of a rotor of thrust T, m/s."""
    return np.sqrt(np.maximum(np.asarray(thrust, dtype=float), 0.0) / (2.0 * rho * math.pi * prop_radius ** 2))


def wake_sigma(depth, prop_radius: float) -> np.ndarray:
    """Gaussian width sigma(d) = R / sqrt(2) + (S / sqrt(2 ln 2)) d of the wake at depth d, m."""
    return prop_radius / math.sqrt(2.0) + WAKE_SPREAD_RATE / GAUSSIAN_HALF_WIDTH * np.asarray(depth, dtype=float)


def wake_speed(thrust, depth, radial, prop_radius: float, rho: float = AIR_DENSITY) -> np.ndarray:
    """Downward wake speed w (m/s) at ``depth`` d (m, below the rotor; 0 where d <= 0) and ``radial``
    offset r (m) from the axis of a rotor of thrust T (N) (module docstring)."""
    d = np.asarray(depth, dtype=float)
    r = np.asarray(radial, dtype=float)
    T = np.maximum(np.asarray(thrust, dtype=float), 0.0)
    sig = wake_sigma(np.maximum(d, 0.0), prop_radius)
    w = np.sqrt(T / (rho * math.pi * sig ** 2)) * libm.exp(-0.5 * (r / sig) ** 2)
    return np.where(d > 0.0, w, 0.0)


def climb_thrust_ratio(inflow_ratio) -> np.ndarray:
    """T_c / T of a rotor at constant power in an axial inflow y = V / v_h (momentum theory in
    climb): 1 / (x + y) with x (x + y)^2 = 1, x the induced velocity over v_h (Newton's method from
    the exact x = 1 at y = 0; the root is unique for y >= 0)."""
    y = np.maximum(np.asarray(inflow_ratio, dtype=float), 0.0)
    x = 1.0 / (1.0 + y)  # below the root: f is increasing and convex there, Newton converges monotonically
    for _ in range(CLIMB_NEWTON_STEPS):
        g = x + y
        x = x - (x * g * g - 1.0) / (g * g + 2.0 * x * g)
    return 1.0 / (x + y)


def downwash_forces(upper_rotors, upper_thrusts, lower_rotors, lower_thrusts, lower_rotation, prop_radius: float,
                    rho: float = AIR_DENSITY) -> np.ndarray:
    """World-frame force (N, L, 3) on each rotor of N lower bodies from the wakes of the rotors of
    N upper bodies: the thrust each lower rotor loses in the summed wake speed there, along its
    thrust axis (module docstring).

    ``upper_rotors`` (N, U, 3) world positions of the upper rotors, ``upper_thrusts`` (N, U) N (0: no
    rotor there); ``lower_rotors`` (N, L, 3), ``lower_thrusts`` (N, L) N, ``lower_rotation`` (N, 3, 3)
    the lower bodies' rotations."""
    up = np.asarray(upper_rotors, dtype=float)
    lo = np.asarray(lower_rotors, dtype=float)
    d = up[:, :, None, 2] - lo[:, None, :, 2]  # (N, U, L) depth of each lower rotor below each upper one
    r = np.linalg.norm(up[:, :, None, 0:2] - lo[:, None, :, 0:2], axis=-1)
    w = wake_speed(np.asarray(upper_thrusts, dtype=float)[:, :, None], d, r, prop_radius, rho).sum(axis=1)  # (N, L)
    T = np.maximum(np.asarray(lower_thrusts, dtype=float), 0.0)
    v_h = hover_induced_velocity(T, prop_radius, rho)
    y = np.divide(w, v_h, out=np.zeros_like(w), where=v_h > 0.0)
    loss = T * (1.0 - climb_thrust_ratio(y))
    z_b = np.asarray(lower_rotation, dtype=float)[:, :, 2]  # (N, 3) each lower body's thrust axis
    return -loss[..., None] * z_b[:, None, :]


# ====================================================================== compiled: the world's step


@_jit
def _wake_speed_1(T, d, r, R, rho):
    if d <= 0.0 or T <= 0.0:
        return 0.0
    sig = R / math.sqrt(2.0) + WAKE_SPREAD_RATE / GAUSSIAN_HALF_WIDTH * d
    return math.sqrt(T / (rho * math.pi * sig * sig)) * math.exp(-0.5 * (r / sig) ** 2)


@_jit
def _climb_ratio_1(y):
    x = 1.0 / (1.0 + y)
    for _ in range(CLIMB_NEWTON_STEPS):
        g = x + y
        x = x - (x * g * g - 1.0) / (g * g + 2.0 * x * g)
    return 1.0 / (x + y)


@_jit
def arena_downwash(docked, alive, per_arena, xq, wpq, xm, wpm, air_accel, prop_radius, rho, force_q, torque_q, force_m,
                   torque_m):
    """The wakes' force and torque (world frame, about each CoM) on every body of R robots, arenas
    of ``per_arena`` consecutive robots: :func:`downwash_forces` (the numpy reference) for every pair
    of bodies of an arena, in one compiled pass. ``docked`` (R,) uint8, ``alive`` (R, 2) uint8 (split
    modules simulated); ``xq`` (R, 17) / ``wpq`` quadcopter states and parameter rows, ``xm``
    (2R, 15) / ``wpm`` the modules'; writes ``force_q``, ``torque_q`` (R, 3), ``force_m``,
    ``torque_m`` (2R, 3): the wakes' wrench plus each body's mass x ``air_accel`` (R, 3) of its robot
    (the air-flow disturbance), on every body row (docked or not)."""
    R = docked.shape[0]
    pos = np.zeros((R, 2, 4, 3))
    thr = np.zeros((R, 2, 4))
    nrot = np.zeros((R, 2), dtype=np.int64)
    zb = np.zeros((R, 2, 3))
    com = np.zeros((R, 2, 3))
    Rm = np.empty((3, 3))
    for r in range(R):
        for k in range(2):
            if docked[r] != 0:
                if k == 1:
                    continue
                x, wp, n = xq[r], wpq[r], 4
            else:
                if alive[r, k] == 0:
                    continue
                x, wp, n = xm[2 * r + k], wpm[2 * r + k], 2
            _rot(x[6], x[7], x[8], x[9], Rm)
            nrot[r, k] = n
            for i in range(3):
                com[r, k, i] = x[i]
                zb[r, k, i] = Rm[i, 2]
            for j in range(n):
                thr[r, k, j] = x[STATE_DIM + j]
                for i in range(3):
                    s = x[i]
                    for c in range(3):
                        s += Rm[i, c] * wp[WP_ROTORS + 4 * j + c]
                    pos[r, k, j, i] = s
    for r in range(R):
        for i in range(3):
            force_q[r, i] = wpq[r, WP_MASS] * air_accel[r, i]
            torque_q[r, i] = 0.0
            force_m[2 * r, i] = wpm[2 * r, WP_MASS] * air_accel[r, i]
            force_m[2 * r + 1, i] = wpm[2 * r + 1, WP_MASS] * air_accel[r, i]
            torque_m[2 * r, i] = 0.0
            torque_m[2 * r + 1, i] = 0.0
    area = math.pi * prop_radius * prop_radius
    for r in range(R):
        a0 = (r // per_arena) * per_arena
        for k in range(2):
            for j in range(nrot[r, k]):
                w = 0.0
                for ru in range(a0, a0 + per_arena):
                    for ku in range(2):
                        if ru == r and ku == k:
                            continue
                        for ju in range(nrot[ru, ku]):
                            dx = pos[ru, ku, ju, 0] - pos[r, k, j, 0]
                            dy = pos[ru, ku, ju, 1] - pos[r, k, j, 1]
                            w += _wake_speed_1(thr[ru, ku, ju], pos[ru, ku, ju, 2] - pos[r, k, j, 2],
                                               math.sqrt(dx * dx + dy * dy), prop_radius, rho)
                T = thr[r, k, j]
                if w <= 0.0 or T <= 0.0:
                    continue
                v_h = math.sqrt(T / (2.0 * rho * area))
                loss = T * (1.0 - _climb_ratio_1(w / v_h))
                f0, f1, f2 = -loss * zb[r, k, 0], -loss * zb[r, k, 1], -loss * zb[r, k, 2]
                l0 = pos[r, k, j, 0] - com[r, k, 0]
                l1 = pos[r, k, j, 1] - com[r, k, 1]
                l2 = pos[r, k, j, 2] - com[r, k, 2]
                t0, t1, t2 = l1 * f2 - l2 * f1, l2 * f0 - l0 * f2, l0 * f1 - l1 * f0
                if docked[r] != 0:
                    F, Tq, row = force_q, torque_q, r
                else:
                    F, Tq, row = force_m, torque_m, 2 * r + k
                F[row, 0] += f0
                F[row, 1] += f1
                F[row, 2] += f2
                Tq[row, 0] += t0
                Tq[row, 1] += t1
                Tq[row, 2] += t2


__all__ = ["AIR_DENSITY", "WAKE_SPREAD_RATE", "hover_induced_velocity", "wake_sigma", "wake_speed",
           "climb_thrust_ratio", "downwash_forces", "arena_downwash"]
