"""Rigid-body dynamics of a multi-propeller body, batched over worlds, compiled with numba.

One implementation serves every batch size: the per-world functions below are plain scalar code,
and :func:`step_worlds` loops over worlds inside compiled code (a serial and a ``prange`` build of
the *same* function; results are identical because worlds never interact). From ``SOA_MIN_LANES``
worlds it steps them ``BLOCK`` at a time (:func:`step_block`): the same expressions in the same
order, laid out as a structure of arrays so that LLVM vectorises them across worlds (about 2x per
core; fastmath stays off, so every world gets :func:`step_world`'s floats bit for bit, which
``tests/test_physics_blocks.py`` checks in every regime).

State of one world (``STATE_DIM + n_rotors`` floats)::

    [0:3]   p       position of the CoM, world frame (z up), m
    [3:6]   v       velocity of the CoM, world frame, m/s
    [6:10]  q       attitude quaternion (w, x, y, z), body -> world
    [10:13] Omega   body angular velocity, body frame, rad/s
    [13:]   f       thrust of each motor (first-order lag state), N

Forces and torques (paper, "Translational dynamics" and "Attitude dynamics"), per propeller i:

* thrust ``f_i e_3`` (times the optional ground-effect factor),
* reaction torque ``delta_i c f_i e_3``,
* rotor drag ``f_d,i = -diag(D_h, D_h, D_v) v_i`` from the *instantaneous* local air velocity
  ``v_i = R^T (p_dot - wind) + Omega x l_i``, applied at ``l_i`` (so it also makes a torque),

plus gravity, an external world-frame force and torque (disturbance hook), and penalty ground
contact at the feet. Euler's equations use the full inertia matrix including the gyroscopic term.

Optional effects beyond the paper's model (``params.PhysicsModel``; switches in ``gp``, all off by
default, and then every expression below is evaluated exactly as before they existed):

* rotor angular momentum ``h_r = sum_i s_i I_r omega_i e_3`` with rotor spin ``s_i = -delta_i`` and
  ``omega_i = omega_r(f_i)`` (:func:`rotor_speed`): Euler becomes
  ``I Omega_dot = tau - Omega x (I Omega + h_r) - dh_r/dt``. :func:`step_world` integrates it in
  momentum form, ``K = I Omega + h_r``, ``K_dot = tau - Omega x K``, with
  ``Omega = I^-1 (K - h_r(f))`` at every RK4 stage: the reaction ``-dh_r/dt`` of the motors
  accelerating their rotors (``f`` follows the motor lag) is then exact, however steep
  ``omega_r(f)`` is (a motor starting from rest), and the exchange conserves momentum exactly;
* rotor drag scaled by rotor speed, ``D omega_i / omega_hover``;
* asymmetric motor lag (``tau_up`` while the thrust rises, ``tau_down`` while it falls);
* Cheeseman-Bennett ground effect ``f / (1 - (R / 4 z)^2)`` beside the Crazyflie fit;
* launch-platform release on the vertical force the body feels (with ground effect).
"""

from __future__ import annotations

import math
import types

import numba as nb
import numpy as np

from . import limits as _limits
from ._jit import jit

STATE_DIM = 13
P, V, Q, W, F = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), 13

# Packed per-world parameter row (wp[w, :]): scalars, then inertia, its inverse, rotors.
WP_MASS, WP_C, WP_DH, WP_DV, WP_TAU, WP_FMAX = 0, 1, 2, 3, 4, 5
WP_I = 6  # 9 entries, row-major
WP_IINV = 15  # 9 entries
WP_ROTORS = 24  # per rotor: lx, ly, lz, delta


# After the rotors, per-world constants of the optional effects, at wp_extra(n_rotors) + WPX_*:
# rotor inertia (kg m^2), thrust coefficient k_f (N/(rad/s)^2), motor tau up / down (s),
# 1 / hover rotor speed (s/rad).
WPX_IR, WPX_KF, WPX_TAU_UP, WPX_TAU_DOWN, WPX_INV_WHOVER, WPX_SIZE = 0, 1, 2, 3, 4, 5


def wp_extra(n_rotors: int) -> int:
    return WP_ROTORS + 4 * n_rotors


def wp_size(n_rotors: int) -> int:
    return WP_ROTORS + 4 * n_rotors + WPX_SIZE


# Global settings row (gp[:]).
GP_DT, GP_G, GP_KC, GP_BC, GP_MU, GP_VEPS, GP_GROUND, GP_GE, GP_PROPR, GP_PACCEL, GP_REACH, GP_CRASH = range(12)
# GP_REACH: largest distance of a foot from the CoM (skip contact when higher)
# PhysicsModel switches (1/0; GP_GE_MODEL 0 Crazyflie fit, 1 Cheeseman-Bennett), the lowest rotor height
# of the Cheeseman-Bennett law (m) and the rotor-speed blend thrust (N) (params.ROTOR_SPEED_BLEND_THRUST).
GP_ROTOR_INERTIA, GP_ROTOR_DRAG, GP_ASYM_LAG, GP_GE_MODEL, GP_RELEASE_GE, GP_GE_ZMIN, GP_F0 = range(12, 19)
GP_SIZE = 19
# Per-world diagnostics row (diag[w, :]): time (s), impact speed of the last call (m/s),
# released from the platform (latched 0/1), crashed (latched 0/1).
DG_TIME, DG_IMPACT, DG_RELEASED, DG_CRASHED, DG_SIZE = 0, 1, 2, 3, 4
# Per-world exogenous inputs (ext[w, :]): wind (3), external force (3), external torque (3).
EXT_WIND, EXT_FORCE, EXT_TORQUE, EXT_SIZE = 0, 3, 6, 9
# Per-world launch-platform row (plat[w, :]): on (1/0), current rate, target rate, rad/s.
PL_ON, PL_RATE, PL_TARGET, PL_SIZE = 0, 1, 2, 3

# Status bits returned per world by step_worlds.
STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_RELEASED = 2  # left the launch platform during this call

_jit = jit(fastmath=False)
# small helpers of the optional rotor effects, inlined into their callers (no call / refcount overhead)
_jit_inline = jit(fastmath=False, inline="always")


@_jit
def _rot(qw, qx, qy, qz, R):
    """Body->world rotation matrix of a (possibly slightly non-unit) quaternion.

    Scaling the products by 2/|q|^2 equals normalising q first, with one division.
    """
    s = 2.0 / (qw * qw + qx * qx + qy * qy + qz * qz)
    R[0, 0] = 1.0 - s * (qy * qy + qz * qz)
    R[0, 1] = s * (qx * qy - qw * qz)
    R[0, 2] = s * (qx * qz + qw * qy)
    R[1, 0] = s * (qx * qy + qw * qz)
    R[1, 1] = 1.0 - s * (qx * qx + qz * qz)
    R[1, 2] = s * (qy * qz - qw * qx)
    R[2, 0] = s * (qx * qz - qw * qy)
    R[2, 1] = s * (qy * qz + qw * qx)
    R[2, 2] = 1.0 - s * (qx * qx + qy * qy)


@_jit_inline
def rotor_speed(f, kf, f0):
    """Rotor speed omega_r (rad/s) of a rotor giving thrust ``f`` (N): f = kf omega_r^2.

    sqrt(f / kf) for f >= f0; below, the C1 quadratic omega_0 s (3 - s) / 2 (s = f / f0) that
    meets it with equal value and slope and reaches 0 at f = 0 with a finite slope (sqrt's is
    infinite), so the drag and the rotor momentum stay smooth down to a motor at rest.
    """
    if f >= f0:
        return math.sqrt(f / kf)
    if f <= 0.0:
        return 0.0
    s = f / f0
    return math.sqrt(f0 / kf) * s * (1.5 - 0.5 * s)


@_jit_inline
def rotor_speeds(x, wp, gp, wr):
    """wr[i] = :func:`rotor_speed` of every motor's thrust state in ``x`` (computed once per RK4 stage)."""
    n = x.shape[0] - STATE_DIM
    kf = wp[WP_ROTORS + 4 * n + WPX_KF]
    f0 = gp[GP_F0]
    for i in range(n):
        wr[i] = rotor_speed(x[STATE_DIM + i], kf, f0)


@_jit_inline
def rotor_momentum(wp, n, wr):
    """z_b component of the rotors' angular momentum relative to the body, sum_i -delta_i I_r wr_i, N m s."""
    h = 0.0
    for i in range(n):
        h -= wp[WP_ROTORS + 4 * i + 3] * wr[i]
    return h * wp[WP_ROTORS + 4 * n + WPX_IR]


@_jit_inline
def _set_rates_from_momentum(x, kx, ky, kz, wp, wr):
    """x[10:13] = Omega = I^-1 (K - h_r e_3) for body-frame total angular momentum K (``wr``: speeds of ``x``)."""
    kz -= rotor_momentum(wp, x.shape[0] - STATE_DIM, wr)
    J = WP_IINV
    x[10] = wp[J] * kx + wp[J + 1] * ky + wp[J + 2] * kz
    x[11] = wp[J + 3] * kx + wp[J + 4] * ky + wp[J + 5] * kz
    x[12] = wp[J + 6] * kx + wp[J + 7] * ky + wp[J + 8] * kz


@_jit_inline
def rotor_wrench(x, wp, gp, ext, R, out):
    """Total propeller force and torque in the body frame: out[0:3] force, out[3:6] torque.

    Thrust, reaction torque and rotor drag of every propeller from its instantaneous local air
    velocity; ``R`` must hold the rotation of ``x``. Exposed so tests can check it against the
    paper's cycle-averaged forms. With ``GP_ROTOR_DRAG`` on, ``out`` is (6 + n_rotors,) and
    ``out[6:]`` must hold the rotor speeds of ``x`` (:func:`rotor_speeds`; the RK4 loop computes
    them once per stage); they are read, not written.
    """
    c = wp[WP_C]
    dh = wp[WP_DH]
    dv = wp[WP_DV]
    ge = gp[GP_GE]
    prop_r = gp[GP_PROPR]
    cheeseman = gp[GP_GE_MODEL] > 0.0
    speed_drag = gp[GP_ROTOR_DRAG] > 0.0
    ax = x[3] - ext[EXT_WIND]
    ay = x[4] - ext[EXT_WIND + 1]
    az = x[5] - ext[EXT_WIND + 2]
    # air-relative CoM velocity in the body frame, R^T (p_dot - wind)
    vbx = R[0, 0] * ax + R[1, 0] * ay + R[2, 0] * az
    vby = R[0, 1] * ax + R[1, 1] * ay + R[2, 1] * az
    vbz = R[0, 2] * ax + R[1, 2] * ay + R[2, 2] * az
    wx, wy, wz = x[10], x[11], x[12]
    for k in range(6):
        out[k] = 0.0
    n = x.shape[0] - STATE_DIM
    xb = WP_ROTORS + 4 * n
    for i in range(n):
        b = WP_ROTORS + 4 * i
        lx, ly, lz, delta = wp[b], wp[b + 1], wp[b + 2], wp[b + 3]
        f = x[STATE_DIM + i]
        thrust = f
        if ge > 0.0 and cheeseman:
            # ground effect (Cheeseman & Bennett 1955): f / (1 - (R / 4z)^2), z >= GP_GE_ZMIN
            hz = x[2] + R[2, 0] * lx + R[2, 1] * ly + R[2, 2] * lz
            if hz < gp[GP_GE_ZMIN]:
                hz = gp[GP_GE_ZMIN]
            ratio = prop_r / (4.0 * hz)
            thrust = f / (1.0 - ratio * ratio)
        elif ge > 0.0:
            # ground effect (gym-pybullet-drones' Crazyflie fit): f (1 + k (R / 4h)^2), h >= R
            hz = x[2] + R[2, 0] * lx + R[2, 1] * ly + R[2, 2] * lz
            if hz < prop_r:
                hz = prop_r
            ratio = prop_r / (4.0 * hz)
            thrust = f * (1.0 + ge * ratio * ratio)
        # local air velocity at the propeller, v_i = R^T(p_dot - wind) + Omega x l_i
        vix = vbx + (wy * lz - wz * ly)
        viy = vby + (wz * lx - wx * lz)
        viz = vbz + (wx * ly - wy * lx)
        if speed_drag:
            # drag per rad/s of rotor speed, equal to (D_h, D_v) at the hover rotor speed
            scale = out[6 + i] * wp[xb + WPX_INV_WHOVER]
            fx = -(dh * scale) * vix
            fy = -(dh * scale) * viy
            fz = thrust - (dv * scale) * viz
        else:
            fx = -dh * vix
            fy = -dh * viy
            fz = thrust - dv * viz
        out[0] += fx
        out[1] += fy
        out[2] += fz
        # l_i x f_i + reaction torque delta_i c f_i e_3 (reaction follows the motor thrust state)
        out[3] += ly * fz - lz * fy
        out[4] += lz * fx - lx * fz
        out[5] += lx * fy - ly * fx + delta * c * f


@_jit_inline
def world_deriv(x, u, wp, gp, feet, ext, R, wrench, out):
    """Time derivative of one world's state (layout in the module docstring).

    ``R`` (3, 3) and ``wrench`` (6 + n_rotors,) are scratch buffers; with the rotor effects on,
    ``wrench[6:]`` must hold the rotor speeds of ``x`` (:func:`rotor_speeds`). With ``GP_ROTOR_INERTIA`` on,
    ``out[10:13]`` is the rate of the body-frame total angular momentum K = I Omega + h_r,
    tau - Omega x K (:func:`step_world` integrates K; see the module docstring).
    """
    _rot(x[6], x[7], x[8], x[9], R)
    rotor_wrench(x, wp, gp, ext, R, wrench)
    mass = wp[WP_MASS]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]

    # world-frame force and torque from outside the propellers
    Fw0 = R[0, 0] * wrench[0] + R[0, 1] * wrench[1] + R[0, 2] * wrench[2] + ext[EXT_FORCE]
    Fw1 = R[1, 0] * wrench[0] + R[1, 1] * wrench[1] + R[1, 2] * wrench[2] + ext[EXT_FORCE + 1]
    Fw2 = R[2, 0] * wrench[0] + R[2, 1] * wrench[1] + R[2, 2] * wrench[2] + ext[EXT_FORCE + 2] - mass * gp[GP_G]
    Tw0, Tw1, Tw2 = ext[EXT_TORQUE], ext[EXT_TORQUE + 1], ext[EXT_TORQUE + 2]

    if gp[GP_GROUND] > 0.0 and x[2] < gp[GP_REACH]:
        k_c, b_c, mu, v_eps = gp[GP_KC], gp[GP_BC], gp[GP_MU], gp[GP_VEPS]
        # world angular velocity, for foot velocities v + omega_w x r
        ow0 = R[0, 0] * wx + R[0, 1] * wy + R[0, 2] * wz
        ow1 = R[1, 0] * wx + R[1, 1] * wy + R[1, 2] * wz
        ow2 = R[2, 0] * wx + R[2, 1] * wy + R[2, 2] * wz
        for k in range(feet.shape[0]):
            r2 = R[2, 0] * feet[k, 0] + R[2, 1] * feet[k, 1] + R[2, 2] * feet[k, 2]
            depth = -(x[2] + r2)
            if depth > 0.0:
                r0 = R[0, 0] * feet[k, 0] + R[0, 1] * feet[k, 1] + R[0, 2] * feet[k, 2]
                r1 = R[1, 0] * feet[k, 0] + R[1, 1] * feet[k, 1] + R[1, 2] * feet[k, 2]
                v0 = x[3] + ow1 * r2 - ow2 * r1
                v1 = x[4] + ow2 * r0 - ow0 * r2
                v2 = x[5] + ow0 * r1 - ow1 * r0
                fn = k_c * depth - b_c * v2
                if fn < 0.0:
                    fn = 0.0  # the floor pushes, never pulls
                s = math.sqrt(v0 * v0 + v1 * v1 + v_eps * v_eps)
                f0 = -mu * fn * v0 / s
                f1 = -mu * fn * v1 / s
                Fw0 += f0
                Fw1 += f1
                Fw2 += fn
                Tw0 += r1 * fn - r2 * f1
                Tw1 += r2 * f0 - r0 * fn
                Tw2 += r0 * f1 - r1 * f0

    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    inv_mass = 1.0 / mass
    out[3] = Fw0 * inv_mass
    out[4] = Fw1 * inv_mass
    out[5] = Fw2 * inv_mass
    # q_dot = 1/2 q (x) (0, Omega)
    out[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    # body torque = propellers + R^T (external + contact); Euler: I Omega_dot = tau - Omega x I Omega
    tb0 = wrench[3] + R[0, 0] * Tw0 + R[1, 0] * Tw1 + R[2, 0] * Tw2
    tb1 = wrench[4] + R[0, 1] * Tw0 + R[1, 1] * Tw1 + R[2, 1] * Tw2
    tb2 = wrench[5] + R[0, 2] * Tw0 + R[1, 2] * Tw1 + R[2, 2] * Tw2
    I = WP_I
    L0 = wp[I] * wx + wp[I + 1] * wy + wp[I + 2] * wz
    L1 = wp[I + 3] * wx + wp[I + 4] * wy + wp[I + 5] * wz
    L2 = wp[I + 6] * wx + wp[I + 7] * wy + wp[I + 8] * wz
    if gp[GP_ROTOR_INERTIA] > 0.0:
        # gyrostat in momentum form: K_dot = tau - Omega x K, K = I Omega + h_r e_3 (rotors spin against delta)
        nr = x.shape[0] - STATE_DIM
        hr = 0.0
        for i in range(nr):
            hr -= wp[WP_ROTORS + 4 * i + 3] * wrench[6 + i]
        K2 = L2 + hr * wp[WP_ROTORS + 4 * nr + WPX_IR]
        out[10] = tb0 - (wy * K2 - wz * L1)
        out[11] = tb1 - (wz * L0 - wx * K2)
        out[12] = tb2 - (wx * L1 - wy * L0)
    else:
        e0 = tb0 - (wy * L2 - wz * L1)
        e1 = tb1 - (wz * L0 - wx * L2)
        e2 = tb2 - (wx * L1 - wy * L0)
        J = WP_IINV
        out[10] = wp[J] * e0 + wp[J + 1] * e1 + wp[J + 2] * e2
        out[11] = wp[J + 3] * e0 + wp[J + 4] * e1 + wp[J + 5] * e2
        out[12] = wp[J + 6] * e0 + wp[J + 7] * e1 + wp[J + 8] * e2
    # first-order motors with thrust saturation of the command
    n = x.shape[0] - STATE_DIM
    fmax = wp[WP_FMAX]
    if gp[GP_ASYM_LAG] > 0.0:
        # asymmetric lag: the time constant of the side the command lies on (continuous at cmd = f;
        # a held command is approached monotonically, so every RK4 stage of a step uses one branch)
        xb = WP_ROTORS + 4 * n
        inv_up = 1.0 / wp[xb + WPX_TAU_UP]
        inv_down = 1.0 / wp[xb + WPX_TAU_DOWN]
        for i in range(n):
            cmd = min(max(u[i], 0.0), fmax)
            d = cmd - x[STATE_DIM + i]
            out[STATE_DIM + i] = d * (inv_up if d > 0.0 else inv_down)
    else:
        inv_tau = 1.0 / wp[WP_TAU]
        for i in range(n):
            cmd = min(max(u[i], 0.0), fmax)
            out[STATE_DIM + i] = (cmd - x[STATE_DIM + i]) * inv_tau


@_jit
def _platform_substep(xw, uw, wp, gp, pl):
    """One step on the spinning launch platform: held upright and still, spun about z_w.

    The motorised platform drives its rate towards the target at a bounded angular acceleration;
    the robot is clamped to it (position and tilt fixed, yaw rate = platform rate). Motors follow
    their command (exact solution of the first-order lag over dt; the asymmetric lag with the
    time constant of the side the command lies on).
    """
    dt = gp[GP_DT]
    step = gp[GP_PACCEL] * dt
    err = min(max(pl[PL_TARGET] - pl[PL_RATE], -step), step)
    pl[PL_RATE] += err
    rate = pl[PL_RATE]
    # yaw-only attitude advanced by rate * dt
    psi = 2.0 * math.atan2(xw[9], xw[6]) + rate * dt
    xw[6] = math.cos(0.5 * psi)
    xw[7] = 0.0
    xw[8] = 0.0
    xw[9] = math.sin(0.5 * psi)
    for j in range(3, 6):
        xw[j] = 0.0
    xw[10] = 0.0
    xw[11] = 0.0
    xw[12] = rate
    fmax = wp[WP_FMAX]
    if gp[GP_ASYM_LAG] > 0.0:
        xb = WP_ROTORS + 4 * uw.shape[0]
        a_up = 1.0 - math.exp(-dt / wp[xb + WPX_TAU_UP])
        a_down = 1.0 - math.exp(-dt / wp[xb + WPX_TAU_DOWN])
        for i in range(uw.shape[0]):
            cmd = min(max(uw[i], 0.0), fmax)
            d = cmd - xw[STATE_DIM + i]
            xw[STATE_DIM + i] += d * (a_up if d > 0.0 else a_down)
        return
    a = 1.0 - math.exp(-dt / wp[WP_TAU])
    for i in range(uw.shape[0]):
        cmd = min(max(uw[i], 0.0), fmax)
        xw[STATE_DIM + i] += (cmd - xw[STATE_DIM + i]) * a


@_jit
def _foot_vz(xw, R, feet, f):
    """World vertical velocity of foot ``f`` (rotation ``R`` of state ``xw``), m/s."""
    r0 = R[0, 0] * feet[f, 0] + R[0, 1] * feet[f, 1] + R[0, 2] * feet[f, 2]
    r1 = R[1, 0] * feet[f, 0] + R[1, 1] * feet[f, 1] + R[1, 2] * feet[f, 2]
    ow0 = R[0, 0] * xw[10] + R[0, 1] * xw[11] + R[0, 2] * xw[12]
    ow1 = R[1, 0] * xw[10] + R[1, 1] * xw[11] + R[1, 2] * xw[12]
    return xw[5] + ow0 * r1 - ow1 * r0


# Blow-up bounds (values and reasons: splitflyer_env.limits; numba reads them as compile-time constants)
BLOWUP_SPEED = _limits.BLOWUP_SPEED
BLOWUP_BODY_RATE = _limits.BLOWUP_BODY_RATE
BLOWUP_POSITION = _limits.BLOWUP_POSITION


@_jit
def _sane(x):
    """A finite state is sane unless its speed, a body rate or a coordinate is beyond the blow-up bounds."""
    if x[3] * x[3] + x[4] * x[4] + x[5] * x[5] > BLOWUP_SPEED * BLOWUP_SPEED:
        return False
    for j in range(3):
        if abs(x[j]) > BLOWUP_POSITION or abs(x[10 + j]) > BLOWUP_BODY_RATE:
            return False
    return True


@_jit
def step_world(w, xw, uw, n_steps, wp, gp, feet, ext, plat, diag, status):
    """Advance world ``w`` (state row ``xw``) ``n_steps`` RK4 steps under the held command ``uw``.

    ``diag[w, DG_IMPACT]`` receives the largest downward foot speed seen while a foot touched the
    ground, counting a foot's speed at the start of the step in which it touched (its approach
    speed: by the end of that step the contact damping has already slowed it); above
    ``gp[GP_CRASH]`` it latches ``DG_CRASHED``. A world on its launch platform is
    released (latching ``DG_RELEASED``) when its total thrust (with ``GP_RELEASE_GE``: the vertical
    propeller force incl. ground effect) exceeds its weight. If the state
    turns non-finite, or blows up past the bounds of :mod:`splitflyer_env.limits` (speed, body
    rate, position), the world is frozen at its last sane state and ``STATUS_NONFINITE`` set.
    """
    ns = xw.shape[0]
    dt = gp[GP_DT]
    ground = gp[GP_GROUND] > 0.0
    impact = 0.0
    wpw = wp[w]
    extw = ext[w]
    nr = ns - STATE_DIM
    n_feet = feet.shape[0]
    # one scratch allocation per call (an allocation costs about as much as an RK4 stage):
    # 4 stage derivatives and the stage state, R, the wrench (force, torque, then the stage's
    # rotor speeds) and the downward foot speeds at the start of the step
    o_r = 5 * ns
    o_wrench = o_r + 9
    o_feet = o_wrench + 6 + nr
    scratch = np.empty(o_feet + n_feet)
    k = scratch[:o_r].reshape((5, ns))
    R = scratch[o_r:o_wrench].reshape((3, 3))
    wrench = scratch[o_wrench:o_feet]
    v_feet = scratch[o_feet:]
    wr = wrench[6:]
    k1, k2, k3, k4, tmp = k[0], k[1], k[2], k[3], k[4]
    rotors = gp[GP_ROTOR_INERTIA] > 0.0  # integrate K = I Omega + h_r instead of Omega (module docstring)
    speeds = rotors or gp[GP_ROTOR_DRAG] > 0.0  # wr holds the rotor speeds of the stage state
    have_wr = False  # wr is that of xw (a pure function of its thrusts, so reusing it changes nothing)
    kx = ky = kz = 0.0
    h_stage = (0.5 * dt, 0.5 * dt, dt)
    I = WP_I
    for _ in range(n_steps):
        if plat[w, PL_ON] > 0.0:
            _platform_substep(xw, uw, wpw, gp, plat[w])
            have_wr = False
            thrust = 0.0
            if gp[GP_RELEASE_GE] > 0.0:
                # the vertical force the body feels (held upright: body z = world z), ground effect included
                _rot(xw[6], xw[7], xw[8], xw[9], R)
                if speeds:
                    rotor_speeds(xw, wpw, gp, wr)
                rotor_wrench(xw, wpw, gp, extw, R, wrench)
                thrust = wrench[2]
            else:
                for i in range(ns - STATE_DIM):
                    thrust += xw[STATE_DIM + i]
            if thrust > wpw[WP_MASS] * gp[GP_G]:
                # lift-off: the platform lets go; the robot keeps its spin
                plat[w, PL_ON] = 0.0
                status[w] |= STATUS_RELEASED
                diag[w, DG_RELEASED] = 1.0
            continue
        if speeds and not have_wr:
            rotor_speeds(xw, wpw, gp, wr)
        if rotors:
            kx = wpw[I] * xw[10] + wpw[I + 1] * xw[11] + wpw[I + 2] * xw[12]
            ky = wpw[I + 3] * xw[10] + wpw[I + 4] * xw[11] + wpw[I + 5] * xw[12]
            kz = wpw[I + 6] * xw[10] + wpw[I + 7] * xw[11] + wpw[I + 8] * xw[12] + rotor_momentum(wpw, nr, wr)
        # the four RK4 stages through one call site of world_deriv (inlined once); stage s > 0
        # evaluates at xw + h[s-1] k_s, h = (dt/2, dt/2, dt), exactly as written out per stage
        src = xw
        for s in range(4):
            if s > 0:
                hs = h_stage[s - 1]
                kp = k[s - 1]
                for j in range(ns):
                    tmp[j] = xw[j] + hs * kp[j]
                if speeds:
                    rotor_speeds(tmp, wpw, gp, wr)
                if rotors:
                    _set_rates_from_momentum(tmp, kx + hs * kp[10], ky + hs * kp[11], kz + hs * kp[12], wpw, wr)
                src = tmp
            world_deriv(src, uw, wpw, gp, feet, extw, R, wrench, k[s])
        finite = True
        for j in range(ns):
            tmp[j] = xw[j] + dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            if not math.isfinite(tmp[j]):
                finite = False
        if speeds and finite:
            rotor_speeds(tmp, wpw, gp, wr)
            have_wr = True
        if rotors and finite:
            c6 = dt / 6.0
            _set_rates_from_momentum(tmp, kx + c6 * (k1[10] + 2.0 * k2[10] + 2.0 * k3[10] + k4[10]),
                                     ky + c6 * (k1[11] + 2.0 * k2[11] + 2.0 * k3[11] + k4[11]),
                                     kz + c6 * (k1[12] + 2.0 * k2[12] + 2.0 * k3[12] + k4[12]), wpw, wr)
            for j in range(10, 13):
                if not math.isfinite(tmp[j]):
                    finite = False
        if finite and not _sane(tmp):
            finite = False  # a blow-up (splitflyer_env.limits): treated exactly as a NaN
        if not finite:
            status[w] |= STATUS_NONFINITE
            break
        near = ground and tmp[2] < gp[GP_REACH]
        if near:
            _rot(xw[6], xw[7], xw[8], xw[9], R)
            for f in range(feet.shape[0]):
                v_feet[f] = -_foot_vz(xw, R, feet, f)
        qn = math.sqrt(tmp[6] ** 2 + tmp[7] ** 2 + tmp[8] ** 2 + tmp[9] ** 2)
        for j in range(ns):
            xw[j] = tmp[j]
        for j in range(6, 10):
            xw[j] /= qn
        if near:
            _rot(xw[6], xw[7], xw[8], xw[9], R)
            for f in range(feet.shape[0]):
                r2 = R[2, 0] * feet[f, 0] + R[2, 1] * feet[f, 1] + R[2, 2] * feet[f, 2]
                if xw[2] + r2 < 0.0:
                    v = max(-_foot_vz(xw, R, feet, f), v_feet[f])
                    if v > impact:
                        impact = v
    diag[w, DG_TIME] += n_steps * dt
    if impact > diag[w, DG_IMPACT]:
        diag[w, DG_IMPACT] = impact
    if impact > gp[GP_CRASH]:
        diag[w, DG_CRASHED] = 1.0


# ----------------------------------------------------------------------------- structure of arrays
# The same RK4 step as step_world, for BLOCK worlds at once: every quantity is a row of BLOCK lanes
# in one flat scratch array ``S`` (row r, lane j at S[r * BLOCK + j]). Every lane evaluates
# step_world's expressions in step_world's order (fastmath off), so a world gets the same floats bit
# for bit whichever path steps it (tests/test_physics_blocks.py). What lets LLVM vectorise it
# across the lanes (checked on the generated code; each rule broke it when missing):
# * the lane loops run to ``L``, a run-time argument equal to BLOCK (a constant trip count of 8 is
#   unrolled first and then not vectorised);
# * the rows of a lane loop are compile-time constants: per-rotor work goes through helpers inlined
#   with a constant rotor index, work on a run-time number of state rows through flat loops over
#   ``rows * BLOCK`` consecutive floats;
# * no branch inside a lane loop guards a load (the optional effects' switches are the same for
#   every lane, so LLVM takes them out of the loop).
BLOCK = 8  # lanes: one AVX-512 register of float64 (two AVX2 ones)
SOA_MIN_LANES = 3  # below, step_world per world is faster (an 8-lane block costs about 2.5 worlds one by one)
NS_MAX = STATE_DIM + 4  # the quadcopter
_R_X = 0  # state rows
_R_T = _R_X + NS_MAX  # stage state
_R_D = _R_T + NS_MAX  # stage derivative
_R_ACC = _R_D + NS_MAX  # k1 + 2 k2 + 2 k3 + k4
_R_ROT = _R_ACC + NS_MAX  # R, 9 rows
_R_WR = _R_ROT + 9  # propeller force and torque, body frame
_R_VB = _R_WR + 6  # air-relative CoM velocity, body frame
_R_FW = _R_VB + 3  # world force and torque outside the propellers (with contact)
_R_P = _R_FW + 6  # per-world parameters: wp[:WP_ROTORS + 4 n_rotors]
_R_EXT = _R_P + WP_ROTORS + 4 * 4  # wind, external force and torque
_R_U = _R_EXT + EXT_SIZE  # the held motor commands
_R_PX = _R_U + 4  # the optional effects' per-world constants, wp[wp_extra(n_rotors) + WPX_*]
_R_WRS = _R_PX + WPX_SIZE  # rotor speeds of the stage state (rotor inertia, speed-scaled drag)
_R_HR = _R_WRS + 4  # sum_i -delta_i wr_i of those speeds (rotor inertia)
_R_K = _R_HR + 1  # body-frame total angular momentum K = I Omega + h_r at the step's start (rotor inertia)
_R_INV = _R_K + 3  # 1 / mass, 1 / tau, 1 / tau_up, 1 / tau_down: world_deriv's divisions, done once per call
_R_NEW = _R_INV + 4  # the step's result before it is committed
_R_ALIVE = _R_NEW + NS_MAX  # 1: stepping; 0: turned non-finite this call (frozen, as step_world's break)
_R_OK = _R_ALIVE + 1  # 1: this step's result is finite and sane
_R_NEAR = _R_OK + 1  # 1: this step's result is within reach of the ground
_R_QN = _R_NEAR + 1  # the norm of this step's quaternion
_R_IMP = _R_QN + 1  # the largest impact speed of this call, per lane
FEET_MAX = 4  # contact feet a block models (more: its worlds are stepped one by one)
_R_VF = _R_IMP + 1  # downward foot speeds at the start of the step, FEET_MAX rows (lane j: floats j * FEET_MAX ..)
_R_XO = _R_VF + FEET_MAX  # one lane's state (NS_MAX floats) and rotation (9 floats), for the near-ground code
SOA_ROWS = _R_XO + (NS_MAX + 9 + BLOCK - 1) // BLOCK
SOA_SIZE = SOA_ROWS * BLOCK
_B = BLOCK


@_jit_inline
def _soa_rotor(S, i, L, ge, cheeseman, prop_r, ge_zmin, speed_drag):
    """Rotor ``i``'s thrust, drag and reaction torque added to rows _R_WR (rotor_wrench's loop body)."""
    pb = _R_P + WP_ROTORS + 4 * i
    for j in range(L):
        R20 = S[(_R_ROT + 6) * _B + j]
        R21 = S[(_R_ROT + 7) * _B + j]
        R22 = S[(_R_ROT + 8) * _B + j]
        vbx = S[(_R_VB + 0) * _B + j]
        vby = S[(_R_VB + 1) * _B + j]
        vbz = S[(_R_VB + 2) * _B + j]
        wx = S[(_R_T + 10) * _B + j]
        wy = S[(_R_T + 11) * _B + j]
        wz = S[(_R_T + 12) * _B + j]
        c = S[(_R_P + WP_C) * _B + j]
        dh = S[(_R_P + WP_DH) * _B + j]
        dv = S[(_R_P + WP_DV) * _B + j]
        lx = S[(pb + 0) * _B + j]
        ly = S[(pb + 1) * _B + j]
        lz = S[(pb + 2) * _B + j]
        delta = S[(pb + 3) * _B + j]
        f = S[(_R_T + STATE_DIM + i) * _B + j]
        thrust = f
        if ge > 0.0 and cheeseman:
            hz = S[(_R_T + 2) * _B + j] + R20 * lx + R21 * ly + R22 * lz
            if hz < ge_zmin:
                hz = ge_zmin
            ratio = prop_r / (4.0 * hz)
            thrust = f / (1.0 - ratio * ratio)
        elif ge > 0.0:
            hz = S[(_R_T + 2) * _B + j] + R20 * lx + R21 * ly + R22 * lz
            if hz < prop_r:
                hz = prop_r
            ratio = prop_r / (4.0 * hz)
            thrust = f * (1.0 + ge * ratio * ratio)
        vix = vbx + (wy * lz - wz * ly)
        viy = vby + (wz * lx - wx * lz)
        viz = vbz + (wx * ly - wy * lx)
        if speed_drag:
            # drag per rad/s of rotor speed, equal to (D_h, D_v) at the hover rotor speed
            scale = S[(_R_WRS + i) * _B + j] * S[(_R_PX + WPX_INV_WHOVER) * _B + j]
            fx = -(dh * scale) * vix
            fy = -(dh * scale) * viy
            fz = thrust - (dv * scale) * viz
        else:
            fx = -dh * vix
            fy = -dh * viy
            fz = thrust - dv * viz
        S[(_R_WR + 0) * _B + j] += fx
        S[(_R_WR + 1) * _B + j] += fy
        S[(_R_WR + 2) * _B + j] += fz
        S[(_R_WR + 3) * _B + j] += ly * fz - lz * fy
        S[(_R_WR + 4) * _B + j] += lz * fx - lx * fz
        S[(_R_WR + 5) * _B + j] += lx * fy - ly * fx + delta * c * f


@_jit_inline
def _soa_motor(S, i, L, asym):
    """Rotor ``i``'s first-order motor (world_deriv's last loop) into row _R_D + STATE_DIM + i."""
    for j in range(L):
        fmax = S[(_R_P + WP_FMAX) * _B + j]
        cmd = min(max(S[(_R_U + i) * _B + j], 0.0), fmax)
        d = cmd - S[(_R_T + STATE_DIM + i) * _B + j]
        if asym:
            inv_up = S[(_R_INV + 2) * _B + j]
            inv_down = S[(_R_INV + 3) * _B + j]
            S[(_R_D + STATE_DIM + i) * _B + j] = d * (inv_up if d > 0.0 else inv_down)
        else:
            S[(_R_D + STATE_DIM + i) * _B + j] = d * S[(_R_INV + 1) * _B + j]


@_jit_inline
def _soa_speed(S, src, i, L, f0):
    """Row _R_WRS + i = :func:`rotor_speed` of the thrust in row ``src + STATE_DIM + i``: its three
    branches each evaluated and one selected (the same floats; the lanes vectorise)."""
    for j in range(L):
        f = S[(src + STATE_DIM + i) * _B + j]
        kf = S[(_R_PX + WPX_KF) * _B + j]
        high = math.sqrt(f / kf)
        s = f / f0
        low = math.sqrt(f0 / kf) * s * (1.5 - 0.5 * s)
        S[(_R_WRS + i) * _B + j] = high if f >= f0 else (0.0 if f <= 0.0 else low)


@_jit_inline
def _soa_hr_add(S, i, L):
    """Row _R_HR -= delta_i wr_i (rotor_momentum's loop body, before its factor I_r)."""
    for j in range(L):
        S[_R_HR * _B + j] -= S[(_R_P + WP_ROTORS + 4 * i + 3) * _B + j] * S[(_R_WRS + i) * _B + j]


@_jit_inline
def _soa_speeds(S, src, nr, L, f0, rotors):
    """Rows _R_WRS: the rotor speeds of the state in rows ``src`` (rotor_speeds); with ``rotors`` also
    row _R_HR, their sum_i -delta_i wr_i."""
    _soa_speed(S, src, 0, L, f0)
    _soa_speed(S, src, 1, L, f0)
    if nr > 2:
        _soa_speed(S, src, 2, L, f0)
        _soa_speed(S, src, 3, L, f0)
    if rotors:
        for j in range(L):
            S[_R_HR * _B + j] = 0.0
        _soa_hr_add(S, 0, L)
        _soa_hr_add(S, 1, L)
        if nr > 2:
            _soa_hr_add(S, 2, L)
            _soa_hr_add(S, 3, L)


@_jit_inline
def _soa_rates_from_momentum(S, dst, c, src, L):
    """Rows ``dst + 10..12`` = I^-1 (K + c k - h_r e_3), K in rows _R_K, k in rows ``src + 10..12``,
    h_r = I_r * row _R_HR (step_world's _set_rates_from_momentum of kx + c k[10], ky + c k[11], kz + c k[12])."""
    J = _R_P + WP_IINV
    for j in range(L):
        kx = S[_R_K * _B + j] + c * S[(src + 10) * _B + j]
        ky = S[(_R_K + 1) * _B + j] + c * S[(src + 11) * _B + j]
        kz = S[(_R_K + 2) * _B + j] + c * S[(src + 12) * _B + j]
        kz -= S[_R_HR * _B + j] * S[(_R_PX + WPX_IR) * _B + j]
        S[(dst + 10) * _B + j] = S[J * _B + j] * kx + S[(J + 1) * _B + j] * ky + S[(J + 2) * _B + j] * kz
        S[(dst + 11) * _B + j] = S[(J + 3) * _B + j] * kx + S[(J + 4) * _B + j] * ky + S[(J + 5) * _B + j] * kz
        S[(dst + 12) * _B + j] = S[(J + 6) * _B + j] * kx + S[(J + 7) * _B + j] * ky + S[(J + 8) * _B + j] * kz


# The rotor-effect passes of step_block as functions of their own (each compiled once, not inlined at
# every use: that tripled step_block's compile time), each with its rows as constants.
@_jit
def _soa_speeds_x(S, nr, L, f0, rotors):
    _soa_speeds(S, _R_X, nr, L, f0, rotors)


@_jit
def _soa_speeds_t(S, nr, L, f0, rotors):
    _soa_speeds(S, _R_T, nr, L, f0, rotors)


@_jit
def _soa_speeds_new(S, nr, L, f0, rotors):
    _soa_speeds(S, _R_NEW, nr, L, f0, rotors)


@_jit
def _soa_rates_stage(S, c, L):
    """The stage state's rates from its momentum (rows _R_T; k in rows _R_D)."""
    _soa_rates_from_momentum(S, _R_T, c, _R_D, L)


@_jit
def _soa_rates_step(S, c, L):
    """The step's rates from its momentum (rows _R_NEW; k1 + 2 k2 + 2 k3 + k4 in rows _R_ACC)."""
    _soa_rates_from_momentum(S, _R_NEW, c, _R_ACC, L)


@_jit
def _soa_deriv(S, L, nr, n_feet, feet, mass_g, ge, cheeseman, prop_r, ge_zmin, contact, k_c, b_c, mu, v_eps, reach,
               speed_drag, rotors, asym):
    """world_deriv of the stage state (rows _R_T) into rows _R_D, for every lane; with ``speed_drag`` or
    ``rotors``, rows _R_WRS (and _R_HR) hold the stage state's rotor speeds; with ``rotors``, rows
    _R_D[10:13] are K_dot = tau - Omega x K (world_deriv's momentum form)."""
    any_near = 0
    for j in range(L):
        qw = S[(_R_T + 6) * _B + j]
        qx = S[(_R_T + 7) * _B + j]
        qy = S[(_R_T + 8) * _B + j]
        qz = S[(_R_T + 9) * _B + j]
        s = 2.0 / (qw * qw + qx * qx + qy * qy + qz * qz)
        R00 = 1.0 - s * (qy * qy + qz * qz)
        R01 = s * (qx * qy - qw * qz)
        R02 = s * (qx * qz + qw * qy)
        R10 = s * (qx * qy + qw * qz)
        R11 = 1.0 - s * (qx * qx + qz * qz)
        R12 = s * (qy * qz - qw * qx)
        R20 = s * (qx * qz - qw * qy)
        R21 = s * (qy * qz + qw * qx)
        R22 = 1.0 - s * (qx * qx + qy * qy)
        S[(_R_ROT + 0) * _B + j] = R00
        S[(_R_ROT + 1) * _B + j] = R01
        S[(_R_ROT + 2) * _B + j] = R02
        S[(_R_ROT + 3) * _B + j] = R10
        S[(_R_ROT + 4) * _B + j] = R11
        S[(_R_ROT + 5) * _B + j] = R12
        S[(_R_ROT + 6) * _B + j] = R20
        S[(_R_ROT + 7) * _B + j] = R21
        S[(_R_ROT + 8) * _B + j] = R22
        # air-relative CoM velocity in the body frame, R^T (p_dot - wind)
        ax = S[(_R_T + 3) * _B + j] - S[(_R_EXT + EXT_WIND) * _B + j]
        ay = S[(_R_T + 4) * _B + j] - S[(_R_EXT + EXT_WIND + 1) * _B + j]
        az = S[(_R_T + 5) * _B + j] - S[(_R_EXT + EXT_WIND + 2) * _B + j]
        S[(_R_VB + 0) * _B + j] = R00 * ax + R10 * ay + R20 * az
        S[(_R_VB + 1) * _B + j] = R01 * ax + R11 * ay + R21 * az
        S[(_R_VB + 2) * _B + j] = R02 * ax + R12 * ay + R22 * az
        for k in range(6):
            S[(_R_WR + k) * _B + j] = 0.0
        any_near += contact and S[(_R_T + 2) * _B + j] < reach
    _soa_rotor(S, 0, L, ge, cheeseman, prop_r, ge_zmin, speed_drag)
    _soa_rotor(S, 1, L, ge, cheeseman, prop_r, ge_zmin, speed_drag)
    if nr > 2:
        _soa_rotor(S, 2, L, ge, cheeseman, prop_r, ge_zmin, speed_drag)
        _soa_rotor(S, 3, L, ge, cheeseman, prop_r, ge_zmin, speed_drag)
    for j in range(L):
        w0 = S[(_R_WR + 0) * _B + j]
        w1 = S[(_R_WR + 1) * _B + j]
        w2 = S[(_R_WR + 2) * _B + j]
        S[(_R_FW + 0) * _B + j] = (S[(_R_ROT + 0) * _B + j] * w0 + S[(_R_ROT + 1) * _B + j] * w1
                                   + S[(_R_ROT + 2) * _B + j] * w2 + S[(_R_EXT + EXT_FORCE) * _B + j])
        S[(_R_FW + 1) * _B + j] = (S[(_R_ROT + 3) * _B + j] * w0 + S[(_R_ROT + 4) * _B + j] * w1
                                   + S[(_R_ROT + 5) * _B + j] * w2 + S[(_R_EXT + EXT_FORCE + 1) * _B + j])
        S[(_R_FW + 2) * _B + j] = (S[(_R_ROT + 6) * _B + j] * w0 + S[(_R_ROT + 7) * _B + j] * w1
                                   + S[(_R_ROT + 8) * _B + j] * w2 + S[(_R_EXT + EXT_FORCE + 2) * _B + j]
                                   - S[(_R_P + WP_MASS) * _B + j] * mass_g)
        S[(_R_FW + 3) * _B + j] = S[(_R_EXT + EXT_TORQUE) * _B + j]
        S[(_R_FW + 4) * _B + j] = S[(_R_EXT + EXT_TORQUE + 1) * _B + j]
        S[(_R_FW + 5) * _B + j] = S[(_R_EXT + EXT_TORQUE + 2) * _B + j]
    if any_near > 0:
        # penalty contact at the feet (world_deriv's), lane by lane (rare: only near the ground)
        for k in range(n_feet):
            p0, p1, p2 = feet[k, 0], feet[k, 1], feet[k, 2]
            for j in range(L):
                z = S[(_R_T + 2) * _B + j]
                R20 = S[(_R_ROT + 6) * _B + j]
                R21 = S[(_R_ROT + 7) * _B + j]
                R22 = S[(_R_ROT + 8) * _B + j]
                r2 = R20 * p0 + R21 * p1 + R22 * p2
                depth = -(z + r2)
                if z < reach and depth > 0.0:
                    R00 = S[(_R_ROT + 0) * _B + j]
                    R01 = S[(_R_ROT + 1) * _B + j]
                    R02 = S[(_R_ROT + 2) * _B + j]
                    R10 = S[(_R_ROT + 3) * _B + j]
                    R11 = S[(_R_ROT + 4) * _B + j]
                    R12 = S[(_R_ROT + 5) * _B + j]
                    wx = S[(_R_T + 10) * _B + j]
                    wy = S[(_R_T + 11) * _B + j]
                    wz = S[(_R_T + 12) * _B + j]
                    ow0 = R00 * wx + R01 * wy + R02 * wz
                    ow1 = R10 * wx + R11 * wy + R12 * wz
                    ow2 = R20 * wx + R21 * wy + R22 * wz
                    r0 = R00 * p0 + R01 * p1 + R02 * p2
                    r1 = R10 * p0 + R11 * p1 + R12 * p2
                    v0 = S[(_R_T + 3) * _B + j] + ow1 * r2 - ow2 * r1
                    v1 = S[(_R_T + 4) * _B + j] + ow2 * r0 - ow0 * r2
                    v2 = S[(_R_T + 5) * _B + j] + ow0 * r1 - ow1 * r0
                    fn = k_c * depth - b_c * v2
                    if fn < 0.0:
                        fn = 0.0  # the floor pushes, never pulls
                    sv = math.sqrt(v0 * v0 + v1 * v1 + v_eps * v_eps)
                    f0 = -mu * fn * v0 / sv
                    f1 = -mu * fn * v1 / sv
                    S[(_R_FW + 0) * _B + j] += f0
                    S[(_R_FW + 1) * _B + j] += f1
                    S[(_R_FW + 2) * _B + j] += fn
                    S[(_R_FW + 3) * _B + j] += r1 * fn - r2 * f1
                    S[(_R_FW + 4) * _B + j] += r2 * f0 - r0 * fn
                    S[(_R_FW + 5) * _B + j] += r0 * f1 - r1 * f0
    I = _R_P + WP_I
    J = _R_P + WP_IINV
    for j in range(L):
        inv_mass = S[_R_INV * _B + j]
        S[(_R_D + 0) * _B + j] = S[(_R_T + 3) * _B + j]
        S[(_R_D + 1) * _B + j] = S[(_R_T + 4) * _B + j]
        S[(_R_D + 2) * _B + j] = S[(_R_T + 5) * _B + j]
        S[(_R_D + 3) * _B + j] = S[(_R_FW + 0) * _B + j] * inv_mass
        S[(_R_D + 4) * _B + j] = S[(_R_FW + 1) * _B + j] * inv_mass
        S[(_R_D + 5) * _B + j] = S[(_R_FW + 2) * _B + j] * inv_mass
        qw = S[(_R_T + 6) * _B + j]
        qx = S[(_R_T + 7) * _B + j]
        qy = S[(_R_T + 8) * _B + j]
        qz = S[(_R_T + 9) * _B + j]
        wx = S[(_R_T + 10) * _B + j]
        wy = S[(_R_T + 11) * _B + j]
        wz = S[(_R_T + 12) * _B + j]
        S[(_R_D + 6) * _B + j] = 0.5 * (-qx * wx - qy * wy - qz * wz)
        S[(_R_D + 7) * _B + j] = 0.5 * (qw * wx + qy * wz - qz * wy)
        S[(_R_D + 8) * _B + j] = 0.5 * (qw * wy - qx * wz + qz * wx)
        S[(_R_D + 9) * _B + j] = 0.5 * (qw * wz + qx * wy - qy * wx)
        Tw0 = S[(_R_FW + 3) * _B + j]
        Tw1 = S[(_R_FW + 4) * _B + j]
        Tw2 = S[(_R_FW + 5) * _B + j]
        tb0 = (S[(_R_WR + 3) * _B + j] + S[(_R_ROT + 0) * _B + j] * Tw0 + S[(_R_ROT + 3) * _B + j] * Tw1
               + S[(_R_ROT + 6) * _B + j] * Tw2)
        tb1 = (S[(_R_WR + 4) * _B + j] + S[(_R_ROT + 1) * _B + j] * Tw0 + S[(_R_ROT + 4) * _B + j] * Tw1
               + S[(_R_ROT + 7) * _B + j] * Tw2)
        tb2 = (S[(_R_WR + 5) * _B + j] + S[(_R_ROT + 2) * _B + j] * Tw0 + S[(_R_ROT + 5) * _B + j] * Tw1
               + S[(_R_ROT + 8) * _B + j] * Tw2)
        L0 = S[I * _B + j] * wx + S[(I + 1) * _B + j] * wy + S[(I + 2) * _B + j] * wz
        L1 = S[(I + 3) * _B + j] * wx + S[(I + 4) * _B + j] * wy + S[(I + 5) * _B + j] * wz
        L2 = S[(I + 6) * _B + j] * wx + S[(I + 7) * _B + j] * wy + S[(I + 8) * _B + j] * wz
        if rotors:
            # gyrostat in momentum form: K_dot = tau - Omega x K, K = I Omega + h_r e_3
            K2 = L2 + S[_R_HR * _B + j] * S[(_R_PX + WPX_IR) * _B + j]
            S[(_R_D + 10) * _B + j] = tb0 - (wy * K2 - wz * L1)
            S[(_R_D + 11) * _B + j] = tb1 - (wz * L0 - wx * K2)
            S[(_R_D + 12) * _B + j] = tb2 - (wx * L1 - wy * L0)
        else:
            e0 = tb0 - (wy * L2 - wz * L1)
            e1 = tb1 - (wz * L0 - wx * L2)
            e2 = tb2 - (wx * L1 - wy * L0)
            S[(_R_D + 10) * _B + j] = S[J * _B + j] * e0 + S[(J + 1) * _B + j] * e1 + S[(J + 2) * _B + j] * e2
            S[(_R_D + 11) * _B + j] = S[(J + 3) * _B + j] * e0 + S[(J + 4) * _B + j] * e1 + S[(J + 5) * _B + j] * e2
            S[(_R_D + 12) * _B + j] = S[(J + 6) * _B + j] * e0 + S[(J + 7) * _B + j] * e1 + S[(J + 8) * _B + j] * e2
    _soa_motor(S, 0, L, asym)
    _soa_motor(S, 1, L, asym)
    if nr > 2:
        _soa_motor(S, 2, L, asym)
        _soa_motor(S, 3, L, asym)


@_jit
def block_scratch(n):
    """A block's scratch for a batch of ``n`` worlds: ``S`` (SOA_SIZE,), and ``ws``, ``lane``,
    ``on_lane`` (BLOCK,) int64, as views of one array (where no block of ``n`` worlds can have
    lanes, only ``ws``: a single env allocates two small arrays per call)."""
    lanes = n >= SOA_MIN_LANES
    S = np.empty(SOA_SIZE if lanes else 1)
    idx = np.empty(3 * BLOCK if lanes else BLOCK, dtype=np.int64)
    return S, idx[:BLOCK], idx[BLOCK:2 * BLOCK], idx[2 * BLOCK:]


@_jit
def block_worlds(b, n, active, status, diag, ws):
    """The active worlds of block ``b`` (worlds ``b * BLOCK`` .. of ``n``) into ``ws``; returns their
    number. Every world of the block starts the call with ``STATUS_OK`` and no impact."""
    nw = 0
    for w in range(b * BLOCK, min(n, (b + 1) * BLOCK)):
        status[w] = STATUS_OK
        diag[w, DG_IMPACT] = 0.0
        if active[w] != 0:
            ws[nw] = w
            nw += 1
    return nw


@_jit
def block_lanes(ws, nw, x, feet, plat, lane, on_lane):
    """Which of the worlds ``ws[:nw]`` a block steps together: those off their launch platform, in
    ``ws``'s order, into ``lane`` (padded to BLOCK with the first one's world: padding lanes are
    stepped and discarded); ``on_lane[m]`` = 1 for those. Returns their number, or 0 where the
    block steps every world alone (fewer than ``SOA_MIN_LANES`` of them, or a body the block does
    not model: a rotor count other than 2 and 4, more than ``FEET_MAX`` feet). A world launched
    later stays off the lanes: either way it gets step_world's floats. ``lane`` and ``on_lane``
    empty (:func:`block_scratch` of a batch too small for lanes): 0, nothing written."""
    if lane.shape[0] < BLOCK:
        return 0
    nr = x.shape[1] - STATE_DIM
    nl = 0
    for m in range(nw):
        nl += plat[ws[m], PL_ON] <= 0.0
    if nl < SOA_MIN_LANES or (nr != 2 and nr != 4) or feet.shape[0] > FEET_MAX:  # (a few cost less one by one)
        for m in range(nw):
            on_lane[m] = 0
        return 0
    nl = 0
    for m in range(nw):
        w = ws[m]
        on_lane[m] = plat[w, PL_ON] <= 0.0
        if on_lane[m]:
            lane[nl] = w
            nl += 1
    for j in range(nl, BLOCK):
        lane[j] = lane[0]
    return nl


@_jit
def block_load(lane, x, wp, ext, S):
    """Rows of the lanes ``lane`` (BLOCK worlds) in the scratch ``S``: state, per-world parameters,
    wind and external wrench, the optional effects' constants and the reciprocals world_deriv
    divides by. Read once for several :func:`block_steps` calls (a control period's ticks): the
    caller reloads them if any of them changes in between (the state rows are kept current by
    :func:`block_steps` itself)."""
    L = BLOCK
    ns = x.shape[1]
    nr = ns - STATE_DIM
    np_ = WP_ROTORS + 4 * nr
    for j in range(L):
        w = lane[j]
        for r in range(ns):
            S[(_R_X + r) * _B + j] = x[w, r]
        for r in range(np_):
            S[(_R_P + r) * _B + j] = wp[w, r]
        for r in range(EXT_SIZE):
            S[(_R_EXT + r) * _B + j] = ext[w, r]
        for r in range(WPX_SIZE):
            S[(_R_PX + r) * _B + j] = wp[w, np_ + r]
        S[_R_INV * _B + j] = 1.0 / wp[w, WP_MASS]
        S[(_R_INV + 1) * _B + j] = 1.0 / wp[w, WP_TAU]
        S[(_R_INV + 2) * _B + j] = 1.0 / wp[w, np_ + WPX_TAU_UP]
        S[(_R_INV + 3) * _B + j] = 1.0 / wp[w, np_ + WPX_TAU_DOWN]


@_jit
def no_lanes(ws, nw, x, feet, plat, lane, on_lane):
    """:func:`block_lanes` of a build for batches below ``SOA_MIN_LANES`` worlds: 0, nothing written."""
    return 0


@_jit
def no_load(lane, x, wp, ext, S):
    """:func:`block_load` of a build without lanes: never called (no lanes), nothing read."""


@_jit
def worlds_alone(ws, nw, lane, on_lane, nl, x, u, n_steps, wp, gp, feet, ext, plat, diag, status, S):
    """:func:`block_steps` without lanes: :func:`step_world` for each of the worlds ``ws[:nw]``."""
    for m in range(nw):
        w = ws[m]
        step_world(w, x[w], u[w], n_steps, wp, gp, feet, ext, plat, diag, status)


# The block functions of a build for batches of fewer than SOA_MIN_LANES worlds (the single env,
# one arena), where block_lanes always returns 0: _clone(..., **WORLD_AT_A_TIME) of a kernel that
# steps blocks gives the same floats without the lanes' code, whose compilation (LLVM vectorising
# the lane loops, again in every kernel that calls them) is about three quarters of a single
# env's first step on a cold cache.
WORLD_AT_A_TIME = dict(block_lanes=no_lanes, block_load=no_load, block_steps=worlds_alone)


@_jit
def step_block(ws, nw, x, u, n_steps, wp, gp, feet, ext, plat, diag, status, S):
    """:func:`step_world` for each of the worlds ``ws[:nw]`` (nw <= BLOCK; ``S``: (SOA_SIZE,) scratch).

    The worlds off their launch platform are stepped together, vectorised across them, when there
    are at least ``SOA_MIN_LANES`` of them; every other world is handed to :func:`step_world`.
    Either way each world gets the same floats. (The composition of :func:`block_lanes`,
    :func:`block_load` and :func:`block_steps`, which the batch kernels call themselves with their
    block's scratch: a caller stepping the same block several times loads it once.)
    """
    idx = np.empty(2 * BLOCK, dtype=np.int64)
    lane, on_lane = idx[:BLOCK], idx[BLOCK:]
    nl = block_lanes(ws, nw, x, feet, plat, lane, on_lane)
    if nl > 0:
        block_load(lane, x, wp, ext, S)
    block_steps(ws, nw, lane, on_lane, nl, x, u, n_steps, wp, gp, feet, ext, plat, diag, status, S)


@_jit
def _lane_state(S, j, ns, xo, Rs):
    """Lane ``j``'s state into ``xo`` and its rotation into ``Rs`` (the near-ground code's step_world view)."""
    for r in range(ns):
        xo[r] = S[(_R_X + r) * _B + j]
    _rot(xo[6], xo[7], xo[8], xo[9], Rs)


@_jit
def block_steps(ws, nw, lane, on_lane, nl, x, u, n_steps, wp, gp, feet, ext, plat, diag, status, S):
    """:func:`step_world` of ``n_steps`` for each of the worlds ``ws[:nw]`` under the commands ``u``:
    the ``nl`` lanes of :func:`block_lanes` (``lane``, ``on_lane``; their rows loaded by
    :func:`block_load`, the state rows current) vectorised across them, every other world alone.
    The lanes' state is written back to ``x`` (and kept in ``S``), their diagnostics updated.
    (``nl`` = 0: ``on_lane`` is not read, it may be empty.)"""
    for m in range(nw):
        if nl == 0 or on_lane[m] == 0:
            w = ws[m]
            step_world(w, x[w], u[w], n_steps, wp, gp, feet, ext, plat, diag, status)
    if nl == 0:
        return
    L = BLOCK
    ns = x.shape[1]
    nr = ns - STATE_DIM
    dt = gp[GP_DT]
    for j in range(L):
        w = lane[j]
        for r in range(nr):
            S[(_R_U + r) * _B + j] = u[w, r]
        S[_R_ALIVE * _B + j] = 1.0
        S[_R_IMP * _B + j] = 0.0
    mass_g = gp[GP_G]
    ge = gp[GP_GE]
    cheeseman = gp[GP_GE_MODEL] > 0.0
    prop_r = gp[GP_PROPR]
    ge_zmin = gp[GP_GE_ZMIN]
    ground = gp[GP_GROUND] > 0.0
    k_c, b_c, mu, v_eps, reach = gp[GP_KC], gp[GP_BC], gp[GP_MU], gp[GP_VEPS], gp[GP_REACH]
    rotors = gp[GP_ROTOR_INERTIA] > 0.0  # integrate K = I Omega + h_r instead of Omega (module docstring)
    speed_drag = gp[GP_ROTOR_DRAG] > 0.0
    speeds = rotors or speed_drag  # rows _R_WRS hold the rotor speeds of the stage state
    asym = gp[GP_ASYM_LAG] > 0.0
    f0 = gp[GP_F0]
    n_feet = feet.shape[0]
    h_half = 0.5 * dt
    c6 = dt / 6.0
    xo = S[_R_XO * _B:_R_XO * _B + NS_MAX]
    Rs = S[_R_XO * _B + NS_MAX:_R_XO * _B + NS_MAX + 9].reshape((3, 3))
    nf = ns * _B  # the state rows as one run of floats (flat loops: the rows need not be constants)
    n_alive = L
    for _ in range(n_steps):
        for k in range(nf):
            S[_R_T * _B + k] = S[_R_X * _B + k]
        if speeds:
            _soa_speeds_x(S, nr, L, f0, rotors)
        if rotors:
            I = _R_P + WP_I
            for j in range(L):
                w10 = S[(_R_X + 10) * _B + j]
                w11 = S[(_R_X + 11) * _B + j]
                w12 = S[(_R_X + 12) * _B + j]
                S[_R_K * _B + j] = S[I * _B + j] * w10 + S[(I + 1) * _B + j] * w11 + S[(I + 2) * _B + j] * w12
                S[(_R_K + 1) * _B + j] = S[(I + 3) * _B + j] * w10 + S[(I + 4) * _B + j] * w11 + S[(I + 5) * _B + j] * w12
                S[(_R_K + 2) * _B + j] = (S[(I + 6) * _B + j] * w10 + S[(I + 7) * _B + j] * w11
                                          + S[(I + 8) * _B + j] * w12 + S[_R_HR * _B + j] * S[(_R_PX + WPX_IR) * _B + j])
        # the four RK4 stages, k_s in rows _R_D in turn; rows _R_ACC gather k1 + 2 k2 + 2 k3 + k4 in
        # step_world's order, and stage s > 0 evaluates at x + h k_s, h = (dt/2, dt/2, dt)
        for s in range(4):
            _soa_deriv(S, L, nr, n_feet, feet, mass_g, ge, cheeseman, prop_r, ge_zmin, ground, k_c, b_c, mu, v_eps,
                       reach, speed_drag, rotors, asym)
            if s == 3:
                break
            hs = dt if s == 2 else h_half
            if s == 0:
                for k in range(nf):
                    d = S[_R_D * _B + k]
                    S[_R_ACC * _B + k] = d
                    S[_R_T * _B + k] = S[_R_X * _B + k] + hs * d
            else:
                for k in range(nf):
                    d = S[_R_D * _B + k]
                    S[_R_ACC * _B + k] = S[_R_ACC * _B + k] + 2.0 * d
                    S[_R_T * _B + k] = S[_R_X * _B + k] + hs * d
            if speeds:
                _soa_speeds_t(S, nr, L, f0, rotors)
            if rotors:
                _soa_rates_stage(S, hs, L)
        # the step's result, and whether it is finite and sane (splitflyer_env.limits), per lane;
        # rows _R_T hold v - v, 0 for a finite v and NaN else
        for k in range(nf):
            a = S[_R_ACC * _B + k] + S[_R_D * _B + k]
            S[_R_ACC * _B + k] = a
            v = S[_R_X * _B + k] + c6 * a
            S[_R_NEW * _B + k] = v
            S[_R_T * _B + k] = v - v
        if rotors:
            # the rates of the step's momentum at the step's rotor speeds (a lane already non-finite is
            # dead whatever they are, as step_world skips them then)
            _soa_speeds_new(S, nr, L, f0, rotors)
            _soa_rates_step(S, c6, L)
            for r in range(10, 13):
                for j in range(L):
                    v = S[(_R_NEW + r) * _B + j]
                    S[(_R_T + r) * _B + j] += v - v
        n_dead = 0
        n_near = 0
        for j in range(L):
            fin = 0.0
            for r in range(ns):
                fin += S[(_R_T + r) * _B + j]
            ok = S[_R_ALIVE * _B + j]
            if fin != 0.0:  # NaN: some row is not finite
                ok = 0.0
            v3 = S[(_R_NEW + 3) * _B + j]
            v4 = S[(_R_NEW + 4) * _B + j]
            v5 = S[(_R_NEW + 5) * _B + j]
            if v3 * v3 + v4 * v4 + v5 * v5 > BLOWUP_SPEED * BLOWUP_SPEED:
                ok = 0.0
            if (abs(S[(_R_NEW + 0) * _B + j]) > BLOWUP_POSITION or abs(S[(_R_NEW + 1) * _B + j]) > BLOWUP_POSITION
                    or abs(S[(_R_NEW + 2) * _B + j]) > BLOWUP_POSITION):
                ok = 0.0
            if (abs(S[(_R_NEW + 10) * _B + j]) > BLOWUP_BODY_RATE or abs(S[(_R_NEW + 11) * _B + j]) > BLOWUP_BODY_RATE
                    or abs(S[(_R_NEW + 12) * _B + j]) > BLOWUP_BODY_RATE):
                ok = 0.0
            if ok < S[_R_ALIVE * _B + j]:
                n_dead += 1
            S[_R_OK * _B + j] = ok
            near = 0.0
            if ground and S[(_R_NEW + 2) * _B + j] < reach:
                near = ok
            S[_R_NEAR * _B + j] = near
            if near > 0.0:
                n_near += 1
            a6 = S[(_R_NEW + 6) * _B + j]
            a7 = S[(_R_NEW + 7) * _B + j]
            a8 = S[(_R_NEW + 8) * _B + j]
            a9 = S[(_R_NEW + 9) * _B + j]
            S[_R_QN * _B + j] = math.sqrt(a6 ** 2 + a7 ** 2 + a8 ** 2 + a9 ** 2)
        if n_dead > 0:
            n_alive -= n_dead
            for j in range(nl):  # turned non-finite now: frozen at the last sane state (step_world's break)
                if S[_R_OK * _B + j] < S[_R_ALIVE * _B + j]:
                    status[lane[j]] |= STATUS_NONFINITE
            for j in range(L):
                S[_R_ALIVE * _B + j] = S[_R_OK * _B + j]
        if n_near > 0:
            for j in range(nl):  # the downward foot speeds at the start of the step (step_world's v_feet)
                if S[_R_NEAR * _B + j] > 0.0:
                    _lane_state(S, j, ns, xo, Rs)
                    for f in range(n_feet):
                        S[_R_VF * _B + j * FEET_MAX + f] = -_foot_vz(xo, Rs, feet, f)
        # commit the lanes still stepping, with the quaternion normalised
        if n_alive == L:
            for k in range(nf):
                S[_R_X * _B + k] = S[_R_NEW * _B + k]
            for j in range(L):
                qn = S[_R_QN * _B + j]
                S[(_R_X + 6) * _B + j] = S[(_R_X + 6) * _B + j] / qn
                S[(_R_X + 7) * _B + j] = S[(_R_X + 7) * _B + j] / qn
                S[(_R_X + 8) * _B + j] = S[(_R_X + 8) * _B + j] / qn
                S[(_R_X + 9) * _B + j] = S[(_R_X + 9) * _B + j] / qn
        else:
            for j in range(L):
                if S[_R_ALIVE * _B + j] > 0.0:
                    for r in range(ns):
                        S[(_R_X + r) * _B + j] = S[(_R_NEW + r) * _B + j]
                    for r in range(6, 10):
                        S[(_R_X + r) * _B + j] = S[(_R_X + r) * _B + j] / S[_R_QN * _B + j]
        if n_near > 0:
            for j in range(nl):
                if S[_R_NEAR * _B + j] > 0.0:
                    _lane_state(S, j, ns, xo, Rs)
                    for f in range(n_feet):
                        r2 = Rs[2, 0] * feet[f, 0] + Rs[2, 1] * feet[f, 1] + Rs[2, 2] * feet[f, 2]
                        if xo[2] + r2 < 0.0:
                            v = max(-_foot_vz(xo, Rs, feet, f), S[_R_VF * _B + j * FEET_MAX + f])
                            if v > S[_R_IMP * _B + j]:
                                S[_R_IMP * _B + j] = v
    for j in range(nl):
        w = lane[j]
        for r in range(ns):
            x[w, r] = S[(_R_X + r) * _B + j]
        diag[w, DG_TIME] += n_steps * dt
        imp = S[_R_IMP * _B + j]
        if imp > diag[w, DG_IMPACT]:
            diag[w, DG_IMPACT] = imp
        if imp > gp[GP_CRASH]:
            diag[w, DG_CRASHED] = 1.0


@_jit
def commands_finite(u):
    for w in range(u.shape[0]):
        for i in range(u.shape[1]):
            if not math.isfinite(u[w, i]):
                return False
    return True


@_jit
def count_nonfinite(status):
    n_bad = 0
    for w in range(status.shape[0]):
        if status[w] & STATUS_NONFINITE:
            n_bad += 1
    return n_bad


def _step_worlds_impl(x, u, n_steps, wp, gp, feet, ext, plat, diag, status, active):
    """Advance every active world ``n_steps`` fixed RK4 steps of ``gp[GP_DT]`` under a held command.

    Returns -1 (and changes nothing) if any command is non-finite, else the number of worlds
    whose state turned non-finite (see :func:`step_world`). ``diag[:, DG_IMPACT]`` is the
    largest impact speed of this call. Worlds with ``active[w] == 0`` are left untouched.
    """
    if not commands_finite(u):
        return -1
    n = x.shape[0]
    for b in nb.prange((n + BLOCK - 1) // BLOCK):
        S, ws, lane, on_lane = block_scratch(n)
        nw = block_worlds(b, n, active, status, diag, ws)
        if nw == 0:
            continue
        nl = block_lanes(ws, nw, x, feet, plat, lane, on_lane)
        if nl > 0:
            block_load(lane, x, wp, ext, S)
        block_steps(ws, nw, lane, on_lane, nl, x, u, n_steps, wp, gp, feet, ext, plat, diag, status, S)
    return count_nonfinite(status)


def _clone(fn, name, **rebind):
    """A copy of ``fn`` under another name, so numba's on-disk cache keeps two builds apart.
    ``rebind``: globals the copy sees in place of its module's (numba resolves a global once, at
    compile time), e.g. :data:`WORLD_AT_A_TIME`'s block functions for a build without lanes; such
    a copy sees the module's globals as they are when it is made (make it at the module's end)."""
    globals_ = {**fn.__globals__, **rebind} if rebind else fn.__globals__
    clone = types.FunctionType(fn.__code__, globals_, name, fn.__defaults__, fn.__closure__)
    clone.__qualname__ = name
    clone.__doc__ = fn.__doc__
    return clone


step_worlds_serial = jit()(_clone(_step_worlds_impl, "step_worlds_serial"))
step_worlds_parallel = jit(parallel=True)(
    _clone(_step_worlds_impl, "step_worlds_parallel")
)

# Below this many worlds the thread start-up costs more than it saves.
PARALLEL_MIN_WORLDS = 16


def step_worlds(x, u, n_steps, wp, gp, feet, ext, plat, diag, status, active):
    """Dispatch to the serial or parallel build of the same kernel by batch size."""
    kernel = step_worlds_parallel if x.shape[0] >= PARALLEL_MIN_WORLDS else step_worlds_serial
    return kernel(x, u, n_steps, wp, gp, feet, ext, plat, diag, status, active)
