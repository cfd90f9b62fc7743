"""The modules' flight software, compiled: per-world scalar laws on packed state rows (numba).

What :class:`~splitflyer_env.controllers.stack.ModuleFlightSoftware` runs every tick, written
once as scalar functions of one world (so a world computes the same floats whatever the batch
size): the paper's bicopter law (:class:`~.bicopter.BicopterController`), the decentralised
quadcopter law's ground part (:meth:`~.quad.QuadController.update`) and on-board attitude loop
(:meth:`~.quad.QuadController.thrust_torque`), mode detection (:class:`~.mode.ModeDetector`) and
the released-module behaviour. The numpy classes stay the reference implementation: the laws
here agree with them to rounding (tested on single ticks; the bicopter law to the bit).

State of one module's software, per world (rows of three arrays owned by the software object):

* ``F`` (N, NF) float64: the ``F_*`` slots below (both laws' integrators, filter, set points,
  attitude estimate, last commands, the residual);
* ``I`` (N, NI) int64: ``I_MODE`` (the law flown: :data:`~.mode.QUAD` / :data:`~.mode.BICOPTER`),
  the mode detector's debounce count and ticks since take-off;
* ``B`` (N, NB) bool: ``B_ARMED``, ``B_RELEASED``, ``B_FRESH`` (bicopter filter not started),
  ``B_ACTIVE`` (torque active at the last tick);

and its constants ``C`` (NC,) float64 (gains, masses, mixer rows, module rotation): built by
:func:`pack_constants`. Rotation matrices are stored row-major (9 slots).

The on-board attitude loop has two stages: :func:`propagate_attitude` (the board's estimate:
restarted at each ground tick at the mocap rotation, or with ``attitude_source="onboard"`` at the
board's own Mahony estimate (``ground_tick_rows``' ``att_rot``), as the numpy
:meth:`~.quad.QuadController.update` does, then propagated with the board's own gyro) and
:func:`quad_attitude_law` (the Mellinger attitude law on that estimate).

:func:`firmware_period` is the rig's compiled control period (:func:`splitflyer_env.onboard.control_period`:
gyro tick, accelerometer and attitude estimators with ``est_on``, physics) with this software on
the boards: at every on-board tick each board runs its own module's law on its own gyro and yaw
estimate and drives its own two motors. It lives here, not in the board layer, so that the
physics layer never imports the controllers; :meth:`~splitflyer_env.rig.FlightRig.step_compiled`
runs it.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .._jit import jit
from ..dynamics import (
    BLOCK,
    GP_G,
    PARALLEL_MIN_WORLDS,
    SOA_MIN_LANES,
    STATUS_NONFINITE,
    WORLD_AT_A_TIME,
    _clone,
    block_lanes,
    block_load,
    block_scratch,
    block_steps,
    block_worlds,
    count_nonfinite,
)
from ..onboard import draw_period_noise
from ..sensors import gyro_tick, imu_tick
from ..torque_generation import torque_generation
from .mode import BICOPTER, QUAD

_jit = jit()

FORCED_AUTO = -1.0  # C[C_FORCED]: the paper's mode detection; else the law's code (QUAD / BICOPTER)


def _offsets(*widths):
    """Consecutive slot offsets of fields of the given widths, and the total width."""
    out, k = [], 0
    for width in widths:
        out.append(k)
        k += width
    return tuple(out), k


# float state slots (F)
(
    (F_BI_INT, F_XI_F, F_XI_D, F_XI_T, F_XI_PREV, F_T, F_TAU,  # bicopter law: integral (3), filtered xi, xi_d, xi~,
     #                                                           previous xi~ (2 each), thrust, tau (2)
     F_Q_INT, F_F_D, F_R_D, F_R_EST, F_E_R, F_LAST_T, F_LAST_M,  # quad law: integral, F_des (3), R_d, R_est (9), e_R (3),
     #                                                            last on-board (T, M) (1, 3)
     F_RES),  # residual hook (4)
    NF,
) = _offsets(3, 2, 2, 2, 2, 1, 2, 3, 3, 9, 9, 3, 1, 3, 4)
I_MODE, I_COUNT, I_FLOWN = range(3)  # int state slots (I): law flown, detector debounce count, ticks since take-off
NI = 3
B_ARMED, B_RELEASED, B_FRESH, B_ACTIVE = range(4)  # flag slots (B)
NB = 4
# constants (C)
(
    (C_FORCED, C_IDLE, C_ARM, C_THRUST_SCALE,
     # bicopter law
     C_B_MASS, C_B_G, C_B_TMIN, C_B_TMAX, C_B_DT, C_B_DELTA, C_B_INTLIM, C_B_XIDMAX, C_B_KTP, C_B_KTD, C_B_DZ,
     C_B_ALPHA, C_B_SPIN, C_B_KP, C_B_KD, C_B_KI,
     # quadcopter law
     C_Q_MASS, C_Q_G, C_Q_TMIN, C_Q_TMAX, C_Q_DT, C_Q_OBDT, C_Q_INTLIM, C_Q_TANTILT, C_Q_KP, C_Q_KD, C_Q_KI, C_Q_KR,
     C_Q_KW, C_Q_J,
     C_Q_MIX,  # this module's two rows of the inverse allocation matrix: (T, M) -> its motors (2 x 4)
     C_ROT,  # module body -> quad body (3 x 3)
     # mode detector
     C_D_THR, C_D_DEBOUNCE, C_D_WINDOW),
    NC,
) = _offsets(1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 3, 3, 3,
             1, 1, 1, 1, 1, 1, 1, 1, 3, 3, 3, 3, 3, 9, 8, 9, 1, 1, 1)

# ground_tick_rows error codes (returned as code * k + row)
ERR_NONFINITE, ERR_SPIN = 1, 2


def pack_constants(*, forced, idle_thrust, module, bicopter, quad, detector, thrust_scale, mixer_rows,
                   rot) -> np.ndarray:
    """The constants row ``C`` of one module's software.

    ``module``: its :class:`~splitflyer_env.params.BicopterParams`; ``bicopter``: a
    :class:`~.bicopter.BicopterController`, ``quad``: a :class:`~.quad.QuadController`,
    ``detector``: a :class:`~.mode.ModeDetector` (their validated settings are read);
    ``forced``: None (auto) or QUAD / BICOPTER; ``mixer_rows`` (2, 4); ``rot`` (3, 3).
    """
    c = np.zeros(NC)
    c[C_FORCED] = FORCED_AUTO if forced is None else float(forced)
    c[C_IDLE] = idle_thrust
    c[C_ARM] = module.arm_length
    c[C_THRUST_SCALE] = thrust_scale
    g, bp = bicopter.gains, bicopter.params
    w = bp.weight
    c[C_B_MASS], c[C_B_G] = bp.mass, bp.gravity
    c[C_B_TMIN], c[C_B_TMAX] = g.min_thrust_ratio * w, g.max_thrust_ratio * w
    c[C_B_DT], c[C_B_DELTA] = bicopter.dt, bicopter.delta
    c[C_B_INTLIM], c[C_B_XIDMAX] = g.integral_limit, g.xi_d_max
    c[C_B_KTP], c[C_B_KTD], c[C_B_DZ] = g.k_tau_p, g.k_tau_d, g.torque_deadzone
    c[C_B_ALPHA], c[C_B_SPIN] = bicopter._alpha, bicopter.spin_check_rate
    c[C_B_KP:C_B_KP + 3], c[C_B_KD:C_B_KD + 3], c[C_B_KI:C_B_KI + 3] = bicopter._kp, bicopter._kd, bicopter._ki
    qg, qp = quad.gains, quad.params
    w = qp.weight
    c[C_Q_MASS], c[C_Q_G] = qp.mass, qp.gravity
    c[C_Q_TMIN], c[C_Q_TMAX] = qg.min_thrust_ratio * w, qg.max_thrust_ratio * w
    c[C_Q_DT], c[C_Q_OBDT] = quad.dt, quad.onboard_dt
    c[C_Q_INTLIM], c[C_Q_TANTILT] = qg.integral_limit, math.tan(qg.max_tilt)
    c[C_Q_KP:C_Q_KP + 3], c[C_Q_KD:C_Q_KD + 3], c[C_Q_KI:C_Q_KI + 3] = quad._kp, quad._kd, quad._ki
    c[C_Q_KR:C_Q_KR + 3], c[C_Q_KW:C_Q_KW + 3] = quad._kR, quad._kw
    c[C_Q_J:C_Q_J + 9] = np.asarray(quad._J, dtype=float).reshape(9)
    c[C_Q_MIX:C_Q_MIX + 8] = np.asarray(mixer_rows, dtype=float).reshape(8)
    c[C_ROT:C_ROT + 9] = np.asarray(rot, dtype=float).reshape(9)
    c[C_D_THR], c[C_D_DEBOUNCE], c[C_D_WINDOW] = detector.threshold, detector.debounce_ticks, detector.window_ticks
    return c


# =============================================================================== state resets
@_jit
def reset_bicopter_law(f, b):
    """:meth:`BicopterController.reset` of one world (state rows ``f``, ``b``)."""
    for i in range(F_BI_INT, F_TAU + 2):
        f[i] = 0.0
    b[B_ACTIVE] = False
    b[B_FRESH] = True


@_jit
def reset_quad_law(f, c):
    """:meth:`QuadController.reset` of one world: no integral, hover force, identity set point
    and estimate."""
    for i in range(F_Q_INT, F_E_R + 3):
        f[i] = 0.0
    f[F_F_D + 2] = c[C_Q_MASS] * c[C_Q_G]
    for i in range(3):
        f[F_R_D + 4 * i] = 1.0
        f[F_R_EST + 4 * i] = 1.0


# =============================================================================== the laws
@_jit
def _clip(x, lo, hi):
    return min(max(x, lo), hi)


@_jit
def _position_pid(f, i_int, c, i_kp, i_kd, i_ki, dt, lim, m, p, v, p_d, v_d, a_d):
    """The position PID of both laws, one world: per axis the integrator f[i_int + i] (clipped to
    +-lim) and m (a_d - kd (v - v_d) - kp e - ki integ), e = p - p_d; gains at c[i_kp / i_kd / i_ki + i].
    Returns the three force components (without gravity), N."""
    out0 = out1 = out2 = 0.0
    for i in range(3):
        e = p[i] - p_d[i]
        integ = _clip(f[i_int + i] + e * dt, -lim, lim)
        f[i_int + i] = integ
        val = m * (a_d[i] - c[i_kd + i] * (v[i] - v_d[i]) - c[i_kp + i] * e - c[i_ki + i] * integ)
        if i == 0:
            out0 = val
        elif i == 1:
            out1 = val
        else:
            out2 = val
    return out0, out1, out2


@_jit
def bicopter_law(f, b, c, p, v, xi, p_d, v_d, a_d):
    """The paper's ground-station bicopter law, one world (numpy reference:
    :meth:`BicopterController.__call__`, same operations in the same order).

    Position PID -> thrust and saturated xi_d; low-pass filter (started at the first sample);
    bang-bang-with-deadzone error; tau = -delta K_tau,p J xi~' - K_tau,d d(xi~)/dt.
    Writes the state row (integrator, filter, xi_d, xi~, T, tau, torque active).
    """
    dt = c[C_B_DT]
    lim = c[C_B_INTLIM]
    m = c[C_B_MASS]
    fx, fy, fz = _position_pid(f, F_BI_INT, c, C_B_KP, C_B_KD, C_B_KI, dt, lim, m, p, v, p_d, v_d, a_d)
    fz += m * c[C_B_G]
    thrust = _clip(fz, c[C_B_TMIN], c[C_B_TMAX])
    xd0 = -fy / thrust
    xd1 = fx / thrust
    mag = math.sqrt(xd0 * xd0 + xd1 * xd1)
    s = min(1.0, c[C_B_XIDMAX] / max(mag, 1e-300))
    xd0 *= s
    xd1 *= s
    f[F_XI_D] = xd0
    f[F_XI_D + 1] = xd1
    # attitude law
    fresh = b[B_FRESH]
    if fresh:
        f[F_XI_F] = xi[0]
        f[F_XI_F + 1] = xi[1]
    alpha = c[C_B_ALPHA]
    xf0 = f[F_XI_F] + alpha * (xi[0] - f[F_XI_F])
    xf1 = f[F_XI_F + 1] + alpha * (xi[1] - f[F_XI_F + 1])
    f[F_XI_F] = xf0
    f[F_XI_F + 1] = xf1
    xt0 = xf0 - xd0
    xt1 = xf1 - xd1
    if fresh:
        f[F_XI_PREV] = xt0
        f[F_XI_PREV + 1] = xt1
    dz = c[C_B_DZ]
    mag = math.sqrt(xt0 * xt0 + xt1 * xt1)
    active = mag >= dz
    scale = dz / max(mag, 1e-300) if active else 0.0
    k = -c[C_B_DELTA] * c[C_B_KTP]
    tau0 = k * (xt1 * scale)  # [[0, 1], [-1, 0]] xi~'
    tau1 = -(k * (xt0 * scale))
    if c[C_B_KTD] > 0.0:
        tau0 -= c[C_B_KTD] * (xt0 - f[F_XI_PREV]) / dt
        tau1 -= c[C_B_KTD] * (xt1 - f[F_XI_PREV + 1]) / dt
    f[F_XI_PREV] = xt0
    f[F_XI_PREV + 1] = xt1
    f[F_XI_T] = xt0
    f[F_XI_T + 1] = xt1
    b[B_FRESH] = False
    b[B_ACTIVE] = active
    f[F_T] = thrust
    f[F_TAU] = tau0
    f[F_TAU + 1] = tau1


@_jit
def quad_ground_law(f, c, p, v, Rq, p_d, v_d, a_d, yaw_d):
    """The quadcopter law's ground-station part, one world (numpy reference:
    :meth:`QuadController.update`): position PID -> F_des (collective and tilt limits), R_des from
    F_des and the yaw set point; the attitude estimate restarts at the quad-frame rotation ``Rq``
    (3, 3): the mocap rotation, or the board's own estimate."""
    dt = c[C_Q_DT]
    lim = c[C_Q_INTLIM]
    m = c[C_Q_MASS]
    F0, F1, F2 = _position_pid(f, F_Q_INT, c, C_Q_KP, C_Q_KD, C_Q_KI, dt, lim, m, p, v, p_d, v_d, a_d)
    F2 += m * c[C_Q_G]
    F2 = _clip(F2, c[C_Q_TMIN], c[C_Q_TMAX])
    h = math.sqrt(F0 * F0 + F1 * F1)
    s = min(1.0, F2 * c[C_Q_TANTILT] / max(h, 1e-12))
    F0 *= s
    F1 *= s
    f[F_F_D] = F0
    f[F_F_D + 1] = F1
    f[F_F_D + 2] = F2
    nF = math.sqrt(F0 * F0 + F1 * F1 + F2 * F2)
    z0, z1, z2 = F0 / nF, F1 / nF, F2 / nF
    cx, cy, cz = math.cos(yaw_d), math.sin(yaw_d), 0.0
    y0 = z1 * cz - z2 * cy  # z_d x x_c
    y1 = z2 * cx - z0 * cz
    y2 = z0 * cy - z1 * cx
    ny = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    y0, y1, y2 = y0 / ny, y1 / ny, y2 / ny
    x0 = y1 * z2 - y2 * z1  # y_d x z_d
    x1 = y2 * z0 - y0 * z2
    x2 = y0 * z1 - y1 * z0
    rd = F_R_D
    f[rd], f[rd + 1], f[rd + 2] = x0, y0, z0  # columns x_d, y_d, z_d
    f[rd + 3], f[rd + 4], f[rd + 5] = x1, y1, z1
    f[rd + 6], f[rd + 7], f[rd + 8] = x2, y2, z2
    for i in range(3):
        for k in range(3):
            f[F_R_EST + 3 * i + k] = Rq[i, k]


@_jit
def propagate_attitude(f, c, w0, w1, w2):
    """The board's attitude estimate, one on-board tick: ``R_est <- R_est exp([omega dt]x)``
    (Rodrigues), from the board's quad-frame rate gyro (numpy reference: the first line of
    :meth:`QuadController.thrust_torque`). The stage another attitude source would replace."""
    dt = c[C_Q_OBDT]
    a0, a1, a2 = w0 * dt, w1 * dt, w2 * dt
    th = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    d = max(th, 1e-12)
    k0, k1, k2 = a0 / d, a1 / d, a2 / d
    s = math.sin(th)
    q = 1.0 - math.cos(th)
    # E = I + s K + q K^2 with K = [k]x (K^2 entry by entry)
    e00 = 1.0 + q * (-(k2 * k2) - k1 * k1)
    e01 = -(s * k2) + q * (k1 * k0)
    e02 = s * k1 + q * (k2 * k0)
    e10 = s * k2 + q * (k0 * k1)
    e11 = 1.0 + q * (-(k2 * k2) - k0 * k0)
    e12 = -(s * k0) + q * (k2 * k1)
    e20 = -(s * k1) + q * (k0 * k2)
    e21 = s * k0 + q * (k1 * k2)
    e22 = 1.0 + q * (-(k1 * k1) - k0 * k0)
    r = F_R_EST
    for i in range(3):
        r0, r1, r2 = f[r + 3 * i], f[r + 3 * i + 1], f[r + 3 * i + 2]
        f[r + 3 * i] = r0 * e00 + r1 * e10 + r2 * e20
        f[r + 3 * i + 1] = r0 * e01 + r1 * e11 + r2 * e21
        f[r + 3 * i + 2] = r0 * e02 + r1 * e12 + r2 * e22


@_jit
def _rdt_r(f, i, k):
    """(R_d^T R_est)[i, k] of a state row."""
    D, R = F_R_D, F_R_EST
    return f[D + i] * f[R + k] + f[D + 3 + i] * f[R + 3 + k] + f[D + 6 + i] * f[R + 6 + k]


@_jit
def quad_attitude_law(f, c, w0, w1, w2, out):
    """Mellinger attitude law on the current estimate, one world (numpy reference: the rest of
    :meth:`QuadController.thrust_torque`)::

        e_R = 1/2 vee(R_d^T R - R^T R_d),  M = -J (k_R e_R + k_w w) + w x J w,  T = F_des . z_b

    with T clipped to the collective limits. Writes e_R; ``out[0:4]`` = (T, M_x, M_y, M_z).
    """
    R = F_R_EST
    a01, a02, a10 = _rdt_r(f, 0, 1), _rdt_r(f, 0, 2), _rdt_r(f, 1, 0)
    a12, a20, a21 = _rdt_r(f, 1, 2), _rdt_r(f, 2, 0), _rdt_r(f, 2, 1)
    # e_R = 1/2 vee(A - A^T)
    e0 = ((a21 - a12) - (a12 - a21)) * 0.5
    e1 = ((a02 - a20) - (a20 - a02)) * 0.5
    e2 = ((a10 - a01) - (a01 - a10)) * 0.5
    f[F_E_R], f[F_E_R + 1], f[F_E_R + 2] = e0, e1, e2
    acc0 = -(c[C_Q_KR] * e0 + c[C_Q_KW] * w0)
    acc1 = -(c[C_Q_KR + 1] * e1 + c[C_Q_KW + 1] * w1)
    acc2 = -(c[C_Q_KR + 2] * e2 + c[C_Q_KW + 2] * w2)
    J = C_Q_J
    L0 = c[J] * w0 + c[J + 1] * w1 + c[J + 2] * w2
    L1 = c[J + 3] * w0 + c[J + 4] * w1 + c[J + 5] * w2
    L2 = c[J + 6] * w0 + c[J + 7] * w1 + c[J + 8] * w2
    out[1] = c[J] * acc0 + c[J + 1] * acc1 + c[J + 2] * acc2 + (w1 * L2 - w2 * L1)
    out[2] = c[J + 3] * acc0 + c[J + 4] * acc1 + c[J + 5] * acc2 + (w2 * L0 - w0 * L2)
    out[3] = c[J + 6] * acc0 + c[J + 7] * acc1 + c[J + 8] * acc2 + (w0 * L1 - w1 * L0)
    T = f[F_F_D] * f[R + 2] + f[F_F_D + 1] * f[R + 5] + f[F_F_D + 2] * f[R + 8]
    out[0] = _clip(T, c[C_Q_TMIN], c[C_Q_TMAX])


@_jit
def detector_update(i_row, c, rate, flying):
    """:meth:`ModeDetector.update` of one world: debounced |yaw rate| > threshold latches the
    bicopter law while watching (before take-off and within the window)."""
    watch = i_row[I_FLOWN] <= c[C_D_WINDOW]
    if watch:
        if abs(rate) > c[C_D_THR]:
            i_row[I_COUNT] += 1
        else:
            i_row[I_COUNT] = 0
        if i_row[I_COUNT] >= c[C_D_DEBOUNCE]:
            i_row[I_MODE] = BICOPTER
    if flying:
        i_row[I_FLOWN] += 1


# =============================================================================== ground-station tick
@_jit
def _finite_row(a, j):
    for i in range(a.shape[1]):
        if not math.isfinite(a[j, i]):
            return False
    return True


@_jit
def _finite_rot(a, j):
    for i in range(3):
        for k in range(3):
            if not math.isfinite(a[j, i, k]):
                return False
    return True


@_jit
def ground_tick_check(rows, pos, vel, rot, xi, gyro, det_z, ref, yaw_d, body_rot, att_rot, placeholder, bad, C):
    """The checks of :func:`ground_tick_rows` alone (its arguments of the same names; k = len(rows)
    rows): ``bad[j]`` := row j's measurement is not finite; returns its error code of the first
    row that fails (``ERR_* * k + j``), else -1. Changes nothing else, so a batch can check every
    part before any part ticks."""
    k = rows.shape[0]
    run_bi = C[C_FORCED] != QUAD
    has_body = body_rot.shape[0] > 0
    has_att = att_rot.shape[0] > 0
    has_det = det_z.shape[0] > 0
    br = ref.shape[0] > 1
    by = yaw_d.shape[0] > 1
    spin = C[C_B_SPIN]
    delta = C[C_B_DELTA]
    for j in range(k):
        ok = (_finite_row(pos, j) and _finite_row(vel, j) and _finite_rot(rot, j) and _finite_row(xi, j)
              and math.isfinite(gyro[j, 0, 0]) and math.isfinite(gyro[j, 0, 1]) and math.isfinite(gyro[j, 0, 2]))
        if has_det:
            ok = ok and math.isfinite(det_z[j])
        if has_body:
            ok = ok and _finite_rot(body_rot, j)
        if has_att:
            ok = ok and _finite_rot(att_rot, j)
        bad[j] = not ok
        if not ok and not placeholder:
            return ERR_NONFINITE * k + j
        if not (_finite_row(ref, j if br else 0) and math.isfinite(yaw_d[j if by else 0])):
            return ERR_NONFINITE * k + j
        if ok and run_bi and delta * gyro[j, 0, 2] < -spin:
            return ERR_SPIN * k + j
    return -1


@_jit
def ground_tick_rows(rows, pos, vel, rot, xi, gyro, det_z, ref, yaw_d, armed, body_rot, att_rot, placeholder, bad,
                     cmd, F, I, B, C):
    """One ground-station tick of the worlds ``rows`` (k,) of one module's software.

    Input row j belongs to world ``rows[j]``: ``pos``, ``vel`` (k, 3); ``rot`` (k, 3, 3) the
    module-frame mocap rotation; ``xi`` (k, 2); ``gyro`` (k, m, 3) (board yaw rate ``gyro[j, 0,
    2]`` for the wrong-module check); ``det_z`` (k,) the yaw rate the mode detector watches (a
    (0,) array: ``gyro[:, 0, 2]``); ``ref`` (k or 1, 9) the references p_d, v_d, a_d; ``yaw_d``
    (k or 1,); ``armed`` (k,); ``body_rot`` (k, 3, 3) the quad-frame rotation (a (0, 3, 3) array:
    ``rot`` times the module rotation's transpose); ``att_rot`` (k, 3, 3) the board's own attitude
    estimate in the quad frame, where the quadcopter law's estimate restarts instead of the mocap
    rotation (``attitude_source="onboard"``; a (0, 3, 3) array: mocap). ``cmd`` (k, 3) receives the bicopter law's
    (T, tau_x, tau_y) (a (0, 3) array: not written).

    Non-finite inputs: with ``placeholder`` the row's measurement is replaced by zeros (identity
    rotation) and ``bad[j]`` set; otherwise nothing is changed and ``ERR_NONFINITE * k + j`` is
    returned. A bicopter-law world spinning against its delta beyond the check rate: nothing is
    changed, ``ERR_SPIN * k + j`` is returned. Else -1, or -2 if some rows were replaced.
    """
    code = ground_tick_check(rows, pos, vel, rot, xi, gyro, det_z, ref, yaw_d, body_rot, att_rot, placeholder, bad, C)
    if code >= 0:  # an error changes nothing
        return code
    k = rows.shape[0]
    forced = C[C_FORCED]
    run_quad = forced != BICOPTER
    run_bi = forced != QUAD
    has_body = body_rot.shape[0] > 0
    has_att = att_rot.shape[0] > 0
    has_det = det_z.shape[0] > 0
    br = ref.shape[0] > 1
    by = yaw_d.shape[0] > 1
    out = cmd.shape[0] > 0
    n_bad = 0
    for j in range(k):
        w = rows[j]
        f, i_row, b = F[w], I[w], B[w]
        placed = bad[j]
        n_bad += placed
        if placed:
            p, v, Rm, x = np.zeros(3), np.zeros(3), np.eye(3), np.zeros(2)
        else:
            p, v, Rm, x = pos[j], vel[j], rot[j], xi[j]
        a_on = armed[j]
        if not a_on:  # idle: both laws start afresh
            reset_bicopter_law(f, b)
            reset_quad_law(f, C)
        b[B_ARMED] = a_on
        if forced == FORCED_AUTO:
            rate = 0.0 if placed else (det_z[j] if has_det else gyro[j, 0, 2])
            detector_update(i_row, C, rate, a_on)
        rj = ref[j if br else 0]
        pd = rj[0:3]
        vd = rj[3:6]
        ad = rj[6:9]
        if run_quad:
            if has_body and not placed:
                Rq = body_rot[j]
            else:  # R_mod rot^T
                Rq = np.empty((3, 3))
                for r in range(3):
                    for q in range(3):
                        Rq[r, q] = Rm[r, 0] * C[C_ROT + 3 * q] + Rm[r, 1] * C[C_ROT + 3 * q + 1] + \
                            Rm[r, 2] * C[C_ROT + 3 * q + 2]
            yaw = yaw_d[j if by else 0]
            if b[B_RELEASED]:  # a released module holds no yaw set point
                yaw = math.atan2(Rq[1, 0], Rq[0, 0])
            if has_att:  # the board's own estimate (a placeholder row: identity)
                Ra = np.eye(3) if placed else att_rot[j]
            else:
                Ra = Rq
            quad_ground_law(f, C, p, v, Ra, pd, vd, ad, yaw)
        if run_bi:
            bicopter_law(f, b, C, p, v, x, pd, vd, ad)
            if out:
                cmd[j, 0] = f[F_T]
                cmd[j, 1] = f[F_TAU]
                cmd[j, 2] = f[F_TAU + 1]
    return -2 if n_bad > 0 else -1


@_jit
def quad_ground_ticks(rows, pos, vel, rot, xi, gyro, att, ref, bad, fw_f, fw_i, fw_b, fw_c, last):
    """The quadcopter residual env's ground tick in one call: both modules' softwares (the tuples
    ``fw_*`` of their state arrays and constants) on the quadcopter's own feedback (``rot`` is
    the body rotation; ``att`` (k, 2, 3, 3) the boards' own attitude estimates, or a (0, 2, 3, 3)
    array: mocap), armed, yaw set point 0, non-finite rows replaced (``bad``); then ``last``
    (k, 4) = :func:`mean_last_command`. Returns as :func:`ground_tick_rows` (of the first error)."""
    k = rows.shape[0]
    no_det = np.zeros(0)
    yaw = np.zeros(1)
    armed = np.ones(k, dtype=np.bool_)
    no_cmd = np.zeros((0, 3))
    code = -1
    for s in range(len(fw_f)):
        a = np.ascontiguousarray(att[:, s])
        r = ground_tick_rows(rows, pos, vel, rot, xi, gyro, no_det, ref, yaw, armed, rot, a, True, bad, no_cmd,
                             fw_f[s], fw_i[s], fw_b[s], fw_c[s])
        if r >= 0:
            return r
        code = min(code, r)
    mean_last_command(fw_f[0], fw_f[1], rows, last)
    return code


@_jit
def mean_last_command(f0, f1, rows, out):
    """``out[j]`` = the mean of two softwares' last on-board (T, M) of world ``rows[j]``
    (the quadcopter residual env's observed baseline command)."""
    for j in range(rows.shape[0]):
        w = rows[j]
        for i in range(4):
            out[j, i] = 0.5 * f0[w, F_LAST_T + i] + 0.5 * f1[w, F_LAST_T + i]


# =============================================================================== on-board tick
@_jit
def board_motors(f, i_row, b, c, g0, g1, g2, psi, out, o, tmp):
    """One on-board tick of one module's board: its two motor thrusts into ``out[o], out[o+1]``.

    ``g0..g2`` the board's gyro in the quad frame, ``psi`` its yaw estimate. Quadcopter law
    (unless the bicopter law is forced): attitude estimate + attitude law (T, M recorded as the
    last command), a released module's share (its thrust to its own weight, no yaw channel),
    the residual, this module's mixer rows. Bicopter law (unless the quadcopter law is forced):
    the residual, torque generation from psi. Idle thrust while not armed. ``tmp`` (4,) scratch.
    """
    forced = c[C_FORCED]
    r = F_RES
    q0 = q1 = 0.0
    if forced != BICOPTER:
        propagate_attitude(f, c, g0, g1, g2)
        quad_attitude_law(f, c, g0, g1, g2, tmp)
        T, M0, M1, M2 = tmp[0], tmp[1], tmp[2], tmp[3]
        f[F_LAST_T] = T
        f[F_LAST_M], f[F_LAST_M + 1], f[F_LAST_M + 2] = M0, M1, M2
        if b[B_RELEASED]:
            T = T * (2.0 * c[C_THRUST_SCALE])  # the mixer rows give this module T/2
            M2 = M2 * 0.0
        T += f[r]
        M0 += f[r + 1]
        M1 += f[r + 2]
        M2 += f[r + 3]
        x = C_Q_MIX
        q0 = c[x] * T + c[x + 1] * M0 + c[x + 2] * M1 + c[x + 3] * M2
        q1 = c[x + 4] * T + c[x + 5] * M0 + c[x + 6] * M1 + c[x + 7] * M2
    idle = 0.5 * c[C_IDLE]
    if not b[B_ARMED]:
        out[o] = idle
        out[o + 1] = idle
        return
    if forced == QUAD or (forced == FORCED_AUTO and i_row[I_MODE] != BICOPTER):
        out[o] = q0
        out[o + 1] = q1
        return
    torque_generation(f[F_T] + f[r], f[F_TAU] + f[r + 1], f[F_TAU + 1] + f[r + 2], psi, c[C_ARM], tmp)
    out[o] = tmp[0]
    out[o + 1] = tmp[1]


@_jit
def quad_gyro(c, gyro_mod, k):
    """A module-frame gyro row as the quad-frame rate (``rot @ g``), component ``k``."""
    return c[C_ROT + 3 * k] * gyro_mod[0] + c[C_ROT + 3 * k + 1] * gyro_mod[1] + c[C_ROT + 3 * k + 2] * gyro_mod[2]


@_jit
def onboard_rows(gyro, psi, body_gyro, F, I, B, C, out):
    """:func:`board_motors` of every world (N): ``gyro`` (N, 3) the board's gyro (quad frame if
    ``body_gyro``, else the module frame), ``psi`` (N,); motors into ``out`` (N, 2)."""
    tmp = np.empty(4)
    for w in range(out.shape[0]):
        if body_gyro:
            g0, g1, g2 = gyro[w, 0], gyro[w, 1], gyro[w, 2]
        else:
            g0, g1, g2 = quad_gyro(C, gyro[w], 0), quad_gyro(C, gyro[w], 1), quad_gyro(C, gyro[w], 2)
        board_motors(F[w], I[w], B[w], C, g0, g1, g2, psi[w], out[w], 0, tmp)


@_jit
def thrust_torque_rows(gyro, F, C, out):
    """The quadcopter law's on-board step alone for every world: estimate + attitude law from the
    quad-frame ``gyro`` (N, 3); (T, M) into ``out`` (N, 4) (no motors, no residual)."""
    for w in range(out.shape[0]):
        propagate_attitude(F[w], C, gyro[w, 0], gyro[w, 1], gyro[w, 2])
        quad_attitude_law(F[w], C, gyro[w, 0], gyro[w, 1], gyro[w, 2], out[w])


# =============================================================================== compiled control period
def _firmware_period_impl(x, noise, n_ticks, n_sub, sp, bias, gyro, psi, wp, gp, feet, ext, plat, diag, status, ucmd,
                          active, est_on, acc_noise, acc_bias, board_pos, v_prev, w_prev, accel, q_est, integral,
                          streams, fw_f, fw_i, fw_b, fw_c, sel, row, enable, body_gyro):
    """:func:`splitflyer_env.onboard.control_period` with the flight software on board.

    The rig's arguments (up to ``streams``) as there (``est_on``: also the accelerometers and
    attitude estimators, :func:`~splitflyer_env.sensors.imu_tick`, right after each gyro tick;
    ``streams``: the noise drawn in the kernel, :func:`~splitflyer_env.onboard.draw_period_noise`).
    Board ``b`` of world ``w`` runs software ``sel[w, b]`` (an index into the tuples ``fw_f``,
    ``fw_i``, ``fw_b`` of state arrays and ``fw_c`` of constants rows), its world ``row[w, b]``,
    and drives motors ``2 b``, ``2 b + 1`` (motors 0 if ``enable[w, b]`` is 0). ``body_gyro``:
    the rig's gyros are in the quadcopter frame (the docked body); else in the module's frame (a
    module body). A world whose command turns non-finite is frozen for the rest of the period
    (``STATUS_NONFINITE``). Returns the number of worlds flagged non-finite."""
    n = x.shape[0]
    # worlds in blocks of BLOCK: each tick runs every live world's boards, then the block's physics
    # together (dynamics.step_block gives each world step_world's floats)
    for blk in nb.prange((n + BLOCK - 1) // BLOCK):
        S, ws, lane, on_lane = block_scratch(n)
        tmp = np.empty(4)
        nw = block_worlds(blk, n, active, status, diag, ws)
        for m in range(nw):
            draw_period_noise(streams, ws[m], noise, acc_noise, est_on)
        nl = -1  # the block's lanes, loaded at the first tick and again if a world drops out
        for t in range(n_ticks):
            live = 0
            for m in range(nw):
                w = ws[m]
                gyro_tick(w, x[w], noise[w, t], sp[w], bias, gyro, psi)
                if est_on != 0:
                    imu_tick(w, x[w], acc_noise[w, t], sp[w], acc_bias, board_pos, v_prev, w_prev, gyro, accel, q_est,
                             integral, gp[GP_G])
                finite = True
                for b in range(gyro.shape[1]):
                    o = 2 * b
                    if enable[w, b] == 0:
                        ucmd[w, o] = 0.0
                        ucmd[w, o + 1] = 0.0
                        continue
                    s = sel[w, b]
                    j = row[w, b]
                    c = fw_c[s]
                    g = gyro[w, b]
                    if body_gyro:
                        g0, g1, g2 = g[0], g[1], g[2]
                    else:
                        g0, g1, g2 = quad_gyro(c, g, 0), quad_gyro(c, g, 1), quad_gyro(c, g, 2)
                    board_motors(fw_f[s][j], fw_i[s][j], fw_b[s][j], c, g0, g1, g2, psi[w, b], ucmd[w], o, tmp)
                    finite = finite and math.isfinite(ucmd[w, o]) and math.isfinite(ucmd[w, o + 1])
                if finite:
                    ws[live] = w
                    live += 1
                else:  # a non-finite command never reaches the physics: the world stops here, for the period
                    status[w] |= STATUS_NONFINITE
            if nl < 0 or live < nw:
                nl = block_lanes(ws, live, x, feet, plat, lane, on_lane)
                if nl > 0:
                    block_load(lane, x, wp, ext, S)
            nw = live
            if nw > 0:
                block_steps(ws, nw, lane, on_lane, nl, x, ucmd, n_sub, wp, gp, feet, ext, plat, diag, status, S)
    return count_nonfinite(status)


firmware_period_serial = jit()(_clone(_firmware_period_impl, "firmware_period_serial"))
firmware_period_parallel = jit(parallel=True)(_clone(_firmware_period_impl, "firmware_period_parallel"))
# for batches of fewer than SOA_MIN_LANES worlds (the single env's plans)
firmware_period_alone = jit()(_clone(_firmware_period_impl, "firmware_period_alone", **WORLD_AT_A_TIME))


def firmware_period(*args) -> int:
    """:func:`_firmware_period_impl`, the parallel kernel from ``PARALLEL_MIN_WORLDS`` worlds, the
    build without the lanes' code below ``SOA_MIN_LANES``."""
    n = args[0].shape[0]
    if n < SOA_MIN_LANES:
        return firmware_period_alone(*args)
    kernel = firmware_period_parallel if n >= PARALLEL_MIN_WORLDS else firmware_period_serial
    return kernel(*args)
