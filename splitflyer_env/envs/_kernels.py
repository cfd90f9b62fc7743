"""Compiled per-step work of the envs: action -> command, reference look-up, reward, observation.

Plain loops over worlds (numba). A single env step makes two calls into this module (the action
map before the rig's control period, :func:`evaluate_observe` after its measurement), because at
one world the cost of a step is dominated by call overhead, not arithmetic.

The reward terms and the observation are the module task's (:func:`~splitflyer_env.task.terms.module_terms`,
:func:`~splitflyer_env.task.observation.module_obs`), the same compiled functions the multi-agent
env calls. ``consts`` row (float64): the scalars ``C_*``, then from ``C_VEC`` the task constants
(:data:`~splitflyer_env.task.terms.TC_SIZE`) and, for residual actions, ``tt_offset`` and
``tt_scale`` (the baseline command's observation units, base_dim each). ``ev`` row per world: the
module task's term row (``EV_*`` = :mod:`splitflyer_env.task.terms` ``T_*``).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .._jit import jit
from ..controllers.firmware import (
    F_RES,
    firmware_period_alone,
    firmware_period_serial,
    ground_tick_check,
    ground_tick_rows,
    quad_ground_ticks,
)
from ..dynamics import STATUS_NONFINITE, _clone
from ..onboard import MODE_THRUST_TORQUE, control_period_alone, control_period_serial
from ..sensors import mocap_measure
from ..task.observation import module_obs
from ..task.safety import GEOFENCE_MARGIN, GEOFENCE_RATE, TUBE, TUBE_LOOKAHEAD, geofence_inplace, tube_inplace
from ..task.terms import (
    T_ARENA,
    T_CRASH,
    T_EFFORT,
    T_FLIP,
    T_NONFINITE,
    T_POS_ERR,
    T_REWARD,
    T_SIZE,
    T_TERM,
    T_TILT,
    T_TIME,
    T_TRACK,
    T_TRUNC,
    TC_SIZE,
    module_terms,
)
from ..trajectories import random_reference

_jit = jit()

# ev columns (N, EV_SIZE): the module task's term row
EV_REWARD, EV_TRACK, EV_EFFORT, EV_TILT, EV_POS_ERR = T_REWARD, T_TRACK, T_EFFORT, T_TILT, T_POS_ERR
EV_CRASH, EV_ARENA, EV_FLIP, EV_NONFINITE, EV_TERM, EV_TRUNC, EV_TIME = (T_CRASH, T_ARENA, T_FLIP, T_NONFINITE, T_TERM,
                                                                         T_TRUNC, T_TIME)
EV_SIZE = T_SIZE
# consts scalars
C_MAX_STEPS, C_DT = range(2)
C_VEC = 2
C_TASK = C_VEC  # the task constants row (TC_SIZE)
C_BASE = C_TASK + TC_SIZE  # tt_offset (base_dim), then tt_scale (base_dim)


# where the reference comes from (the core's table, ReferenceWindow or RandomTrajectory)
REF_TABLE, REF_WINDOW, REF_RANDOM = range(3)


def consts_size(base_dim: int) -> int:
    return C_BASE + 2 * base_dim


@_jit
def prepare_action(a, scale, offset, base, a_out, u_out, step):
    """Clip ``a`` (N, A) into ``a_out``, map it to ``u_out = offset + base + scale * a`` and count
    the step (``step += 1``).

    Returns the flat index of the first non-finite entry, or -1 (nothing written then).
    """
    n, m = a.shape
    for w in range(n):
        for i in range(m):
            if not math.isfinite(a[w, i]):
                return w * m + i
    for w in range(n):
        for i in range(m):
            v = min(max(a[w, i], -1.0), 1.0)
            a_out[w, i] = v
            u_out[w, i] = offset[i] + base[w, i] + scale[i] * v
        step[w] += 1
    return -1


@_jit
def prepare_action_1(a, scale, offset, base, a_out, u_out, step):
    """:func:`prepare_action` of a single world given as a 1-D ``a`` (act_dim,)."""
    m = a.shape[0]
    for i in range(m):
        if not math.isfinite(a[i]):
            return i
    for i in range(m):
        v = min(max(a[i], -1.0), 1.0)
        a_out[0, i] = v
        u_out[0, i] = offset[i] + base[0, i] + scale[i] * v
    step[0] += 1
    return -1


@_jit
def quat_from_euler_rows(rpy, out):
    """:func:`~splitflyer_env.sim.quat_from_euler` of the rows (roll, pitch, yaw) of ``rpy`` (k, 3)
    into ``out`` (k, 4): the same expressions, compiled (the C library's sin / cos, as numpy's)."""
    for j in range(rpy.shape[0]):
        cr, sr = math.cos(rpy[j, 0] / 2), math.sin(rpy[j, 0] / 2)
        cp, sp = math.cos(rpy[j, 1] / 2), math.sin(rpy[j, 1] / 2)
        cy, sy = math.cos(rpy[j, 2] / 2), math.sin(rpy[j, 2] / 2)
        out[j, 0] = cr * cp * cy + sr * sp * sy
        out[j, 1] = sr * cp * cy - cr * sp * sy
        out[j, 2] = cr * sp * cy + sr * cp * sy
        out[j, 3] = cr * cp * sy - sr * sp * cy


@_jit
def mix(u, mixer, out):
    """Quadcopter: (T, tau_x, tau_y, tau_z) rows of ``u`` -> motor thrusts ``out = u @ mixer.T``."""
    for w in range(u.shape[0]):
        for i in range(out.shape[1]):
            s = 0.0
            for j in range(u.shape[1]):
                s += mixer[i, j] * u[w, j]
            out[w, i] = s


@_jit
def _lookup(table, step, la_steps, ref, ref_la, w):
    last = table.shape[0] - 1
    k = min(step[w], last)
    for i in range(9):
        ref[w, i] = table[k, i]
    for j in range(la_steps.shape[0]):
        kj = min(k + la_steps[j], last)
        for i in range(3):
            ref_la[w, j, i] = table[kj, i]


@_jit
def lookup_reference(table, step, la_steps, ref, ref_la):
    """Tabulated reference: ``ref[w] = table[step[w]]`` (p, v, a), ``ref_la[w, j]`` = p ahead."""
    for w in range(step.shape[0]):
        _lookup(table, step, la_steps, ref, ref_la, w)


@_jit
def window_fresh(base, width, last, la_steps, step, ahead):
    """Whether every world's look-up at ``step + ahead`` stays inside its window of a
    :class:`~.core.ReferenceWindow` (rows ``base`` .. ``base + width - 1``)."""
    la_max = 0
    for j in range(la_steps.shape[0]):
        la_max = max(la_max, la_steps[j])
    for w in range(step.shape[0]):
        k = min(step[w] + ahead, last)
        if k < base[w] or min(k + la_max, last) >= base[w] + width:
            return False
    return True


@_jit
def window_lookup(rows, base, last, la_steps, step, ref, ref_la):
    """:func:`lookup_reference` from the windows of a :class:`~.core.ReferenceWindow` (``rows``
    (N, width, 9) from row ``base[w]`` on, every look-up inside its window: :func:`window_fresh`)."""
    for w in range(step.shape[0]):
        k = min(step[w], last)
        r = k - base[w]
        for i in range(9):
            ref[w, i] = rows[w, r, i]
        for j in range(la_steps.shape[0]):
            kj = min(k + la_steps[j], last) - base[w]
            for i in range(3):
                ref_la[w, j, i] = rows[w, kj, i]


@_jit
def update_reference(kind, table, win_rows, win_base, win_last, amp, omega, phase, center, dt, step, la_steps, ref,
                     ref_la):
    """The reference at each world's step, from the source ``kind`` (``REF_*``)."""
    if kind == REF_TABLE:
        lookup_reference(table, step, la_steps, ref, ref_la)
    elif kind == REF_WINDOW:
        window_lookup(win_rows, win_base, win_last, la_steps, step, ref, ref_la)
    else:
        random_reference(amp, omega, phase, center, step, dt, la_steps, ref, ref_la)


@_jit
def _evaluate(w, state, crashed, nonfinite, ref, a, consts, step, ev):
    o = ev[w]
    tc = consts[C_TASK:C_TASK + TC_SIZE]
    term = module_terms(state[w], ref[w], a[w], a.shape[1], crashed[w] > 0.0, nonfinite[w], tc, o)
    o[EV_TERM] = 1.0 if term else 0.0
    o[EV_TRUNC] = 1.0 if step[w] >= consts[C_MAX_STEPS] else 0.0
    o[EV_TIME] = step[w] * consts[C_DT]


@_jit
def _observe(w, j, pos, vel, rot, gyro, psi, ref, ref_la, a, base_u, consts, obs):
    mb = base_u.shape[1]
    module_obs(obs[j], pos[w], vel[w], rot[w], gyro[w], psi[w], ref[w], ref_la[w], a[w], a.shape[1], base_u[w],
               consts[C_BASE:C_BASE + mb], consts[C_BASE + mb:C_BASE + 2 * mb])


@_jit
def evaluate(table, la_steps, ref, ref_la, state, crashed, nonfinite, a, consts, step, ev):
    """Reference at each world's step (``table`` rows; a (0, 9) table: ``ref`` given), reward
    terms and termination flags from the true state into ``ev``."""
    tab = table.shape[0] > 0
    for w in range(state.shape[0]):
        if tab:
            _lookup(table, step, la_steps, ref, ref_la, w)
        _evaluate(w, state, crashed, nonfinite, ref, a, consts, step, ev)


@_jit
def observe(pos, vel, rot, gyro, psi, ref, ref_la, a, base_u, consts, rows, obs):
    """Observation rows ``obs[j]`` of worlds ``rows[j]`` (float32; layout in the env docstrings).

    ``base_u`` (N, A) is the baseline command (residual actions only; a (N, 0) array otherwise),
    written as ``(base_u - tt_offset) / tt_scale`` (thrust_torque action units).
    """
    for j in range(rows.shape[0]):
        _observe(rows[j], j, pos, vel, rot, gyro, psi, ref, ref_la, a, base_u, consts, obs)


@_jit
def evaluate_observe(table, la_steps, ref, ref_la, state, crashed, nonfinite, a, consts, step, ev,
                     pos, vel, rot, gyro, psi, base_u, obs):
    """:func:`evaluate` then :func:`observe` of every world, in one call (serial at every batch
    size: a parallel build lost to it on the shared 2-core machine)."""
    tab = table.shape[0] > 0
    for w in range(state.shape[0]):
        if tab:
            _lookup(table, step, la_steps, ref, ref_la, w)
        _evaluate(w, state, crashed, nonfinite, ref, a, consts, step, ev)
        _observe(w, w, pos, vel, rot, gyro, psi, ref, ref_la, a, base_u, consts, obs)


# =============================================================================== one env-step, one call
# At one world an env-step's cost is the calls into compiled code, not their arithmetic: the single
# env (fewer than PARALLEL_MIN_WORLDS worlds, serial builds) runs the action map, the rig's control
# period, its mocap sample, the reference, the residual baseline's ground tick and the evaluation
# in one call, each the same compiled function as on the separate path (same floats, same order).
STEP_OK, STEP_BAD_COMMAND = -1, -2  # step_period's codes besides a bad action's flat index (>= 0)
STEP_TICK_ERROR = -3  # -3 - the ground tick's error code
STEP_REFILL = -(1 << 40)  # a ReferenceWindow must be refilled before this step (nothing was changed)


@_jit
def _first_nonfinite(a):
    """The flat index of the first non-finite entry of the C-contiguous ``a``, or -1."""
    flat = a.reshape(a.size)
    for i in range(flat.shape[0]):
        if not math.isfinite(flat[i]):
            return i
    return -1


@_jit
def _flag_nonfinite_status(status, nonfinite):
    """The worlds the period froze (``STATUS_NONFINITE``) terminate at this evaluation."""
    for w in range(status.shape[0]):
        if status[w] & STATUS_NONFINITE:
            nonfinite[w] = True


@_jit
def _zero_nonfinite_commands(base_u, nonfinite):
    """Never a non-finite baseline command into the rig: such rows are zeroed, their worlds flagged."""
    for w in range(base_u.shape[0]):
        ok = True
        for i in range(base_u.shape[1]):
            ok = ok and math.isfinite(base_u[w, i])
        if not ok:
            for i in range(base_u.shape[1]):
                base_u[w, i] = 0.0
            nonfinite[w] = True


SENSE_BLOCK = 32  # worlds per task of the parallel sense pass


def _sense_impl(x, worlds, mnoise, sp, heads, pos_buf, rot_buf, psi_hist, psi, board_yaw, last_pos, vel, fresh, m_pos,
                m_rot, m_xi, streams, m_psi, table, no_table, ref_kind, win_rows, win_base, win_last, amp, omega, phase,
                center, dt, la_steps, step, ref, ref_la, gyro, tick, F, I, B, C, no_det, yaw0, armed, no_rot, bad,
                hold, h_pos, h_vel, h_rot, h_xi, h_gyro, h_psi, crashed, nonfinite, action, consts, ev, base_u, obs):
    """The core's ``evaluate_sense`` of every action type on every world: the rig's mocap sample
    (noise drawn from ``streams``), the reference (:func:`update_reference` from ``ref_kind``'s
    source, if ``tick``, ``hold`` or not ``REF_TABLE``; else the evaluation looks ``table`` up),
    with ``tick`` the bicopter baseline's ground tick into ``base_u``
    (:func:`~splitflyer_env.controllers.firmware.ground_tick_rows`, non-finite rows replaced and
    flagged, non-finite commands zeroed), with ``hold`` (the residual_acceleration types, whose
    tick runs in the next act) the sample copied into the held measurement ``h_*``, and
    :func:`evaluate_observe`. ``worlds`` is ``arange(N)`` (row j of every measurement array is
    world j).

    Worlds in blocks of ``SENSE_BLOCK`` (a ``prange`` in the parallel build): every world's floats
    are those of one pass over all worlds, since no world reads another's rows. Every block's
    tick is checked before any block ticks, so that an error changes nothing, as the one pass.
    Returns ``STEP_OK``, ``STEP_REFILL`` (a ReferenceWindow must be refilled first; nothing was
    changed) or ``STEP_TICK_ERROR`` - the tick's error code (the tick changed nothing)."""
    n = x.shape[0]
    lookup = tick or hold or ref_kind != REF_TABLE
    if lookup and ref_kind == REF_WINDOW and not window_fresh(win_base, win_rows.shape[1], win_last, la_steps, step, 0):
        return STEP_REFILL
    tab = no_table if lookup else table
    n_blocks = (n + SENSE_BLOCK - 1) // SENSE_BLOCK
    codes = np.empty(n_blocks if tick else 0, dtype=np.int64)
    for b in nb.prange(n_blocks):
        lo = b * SENSE_BLOCK
        hi = min(n, lo + SENSE_BLOCK)
        rows = worlds[lo:hi]
        mocap_measure(x, rows, mnoise[lo:hi], sp, heads, pos_buf, rot_buf, psi_hist, psi, board_yaw, last_pos, vel,
                      fresh, m_pos[lo:hi], m_rot[lo:hi], m_xi[lo:hi], streams, m_psi[lo:hi])
        if lookup:
            update_reference(ref_kind, table, win_rows[lo:hi], win_base[lo:hi], win_last, amp[lo:hi], omega[lo:hi],
                             phase[lo:hi], center, dt, step[lo:hi], la_steps, ref[lo:hi], ref_la[lo:hi])
        if tick:
            codes[b] = ground_tick_check(rows, m_pos[lo:hi], vel[lo:hi], m_rot[lo:hi], m_xi[lo:hi], gyro[lo:hi],
                                         no_det, ref[lo:hi], yaw0, no_rot, no_rot, True, bad[lo:hi], C)
        else:
            if hold:  # the core's _hold: the measurement the next act's tick reads
                h_pos[lo:hi] = m_pos[lo:hi]
                h_vel[lo:hi] = vel[lo:hi]
                h_rot[lo:hi] = m_rot[lo:hi]
                h_xi[lo:hi] = m_xi[lo:hi]
                h_gyro[lo:hi] = gyro[lo:hi]
                h_psi[lo:hi] = m_psi[lo:hi]
            evaluate_observe(tab, la_steps, ref[lo:hi], ref_la[lo:hi], x[lo:hi], crashed[lo:hi], nonfinite[lo:hi],
                             action[lo:hi], consts, step[lo:hi], ev[lo:hi], m_pos[lo:hi], vel[lo:hi], m_rot[lo:hi],
                             gyro[lo:hi], m_psi[lo:hi], base_u[lo:hi], obs[lo:hi])
    if not tick:
        return STEP_OK
    for b in range(n_blocks):  # the first error in world order, as the one pass returns it
        if codes[b] >= 0:
            lo = b * SENSE_BLOCK
            k = min(n, lo + SENSE_BLOCK) - lo
            return STEP_TICK_ERROR - ((codes[b] // k) * n + lo + codes[b] % k)
    for b in nb.prange(n_blocks):
        lo = b * SENSE_BLOCK
        hi = min(n, lo + SENSE_BLOCK)
        rows = worlds[lo:hi]
        err = ground_tick_rows(rows, m_pos[lo:hi], vel[lo:hi], m_rot[lo:hi], m_xi[lo:hi], gyro[lo:hi], no_det,
                               ref[lo:hi], yaw0, armed[lo:hi], no_rot, no_rot, True, bad[lo:hi], base_u[lo:hi], F, I,
                               B, C)
        if err == -2:  # the placeholder rows' worlds terminate (the core's _run_baseline)
            for w in range(lo, hi):
                if bad[w]:
                    nonfinite[w] = True
        _zero_nonfinite_commands(base_u[lo:hi], nonfinite[lo:hi])
        evaluate_observe(no_table, la_steps, ref[lo:hi], ref_la[lo:hi], x[lo:hi], crashed[lo:hi], nonfinite[lo:hi],
                         action[lo:hi], consts, step[lo:hi], ev[lo:hi], m_pos[lo:hi], vel[lo:hi], m_rot[lo:hi],
                         gyro[lo:hi], m_psi[lo:hi], base_u[lo:hi], obs[lo:hi])
    return STEP_OK


sense_serial = jit()(_clone(_sense_impl, "sense_serial"))
sense_parallel = jit(parallel=True)(_clone(_sense_impl, "sense_parallel"))


@_jit
def step_period(a, scale, offset, base, action, prepared, step, mixer, motor_u, mode,
                x, noise, ticks, subs, sp, bias, gyro, psi, arm, wp, gp, feet, ext, plat, diag, status, ucmd, active,
                est_on, acc_noise, acc_bias, board_pos, v_prev, w_prev, accel, q_est, integral, streams,
                worlds, mnoise, heads, pos_buf, rot_buf, psi_hist, board_yaw, last_pos, vel, fresh, m_pos, m_rot,
                m_xi, m_psi, table, no_table, ref_kind, win_rows, win_base, win_last, amp, omega, phase, center, dt,
                la_steps, ref, ref_la, crashed, nonfinite, consts, ev, base_u, obs,
                tick, F, I, B, C, no_det, yaw0, armed, no_rot, bad):
    """One env-step of the motor / thrust_torque / bicopter residual action types (the core's
    ``act`` then ``evaluate_sense``): :func:`prepare_action` of ``a`` (1-D: world 0; else (N, A)),
    :func:`mix` (``mixer`` (0, 0): none), the rig's control period (``mode``, noise drawn from
    ``streams``), its mocap sample, the reference (:func:`update_reference` from ``ref_kind``'s
    source: ``table``, the window ``win_*`` or the random trajectory's ``amp``, ``omega``,
    ``phase``, ``center``), with ``tick`` the bicopter baseline's ground tick into ``base_u``
    (:func:`~splitflyer_env.controllers.firmware.ground_tick_rows`, placeholders), and
    :func:`evaluate_observe`. Returns ``STEP_OK``, a bad action's flat index or ``STEP_REFILL``
    (nothing changed), ``STEP_BAD_COMMAND`` (the rig's non-finite command) or ``STEP_TICK_ERROR``
    - the tick's error code (the tick changed nothing; the caller raises). ``no_table`` (0, 9):
    the evaluation's table once the reference is looked up."""
    bad_a = _first_nonfinite(a)
    if bad_a >= 0:
        return bad_a
    if ref_kind == REF_WINDOW and not window_fresh(win_base, win_rows.shape[1], win_last, la_steps, step, 1):
        return STEP_REFILL  # nothing changed: the caller refills the window at the coming step
    if a.ndim == 1:
        prepare_action_1(a, scale, offset, base, action, prepared, step)
    else:
        prepare_action(a, scale, offset, base, action, prepared, step)
    u_in = prepared
    if mixer.shape[0] > 0:
        mix(prepared, mixer, motor_u)
        u_in = motor_u
    n_bad = control_period_serial(mode, u_in, x, noise, ticks, subs, sp, bias, gyro, psi, arm, wp, gp, feet, ext,
                                  plat, diag, status, ucmd, active, est_on, acc_noise, acc_bias, board_pos, v_prev,
                                  w_prev, accel, q_est, integral, streams)
    if n_bad < 0:
        return STEP_BAD_COMMAND
    if n_bad > 0:
        _flag_nonfinite_status(status, nonfinite)
    # (the tail of _sense_impl on the whole batch, written out: at one world its slices and its
    # call cost ~2 % of the step)
    mocap_measure(x, worlds, mnoise, sp, heads, pos_buf, rot_buf, psi_hist, psi, board_yaw, last_pos, vel, fresh,
                  m_pos, m_rot, m_xi, streams, m_psi)
    if tick or ref_kind != REF_TABLE:
        update_reference(ref_kind, table, win_rows, win_base, win_last, amp, omega, phase, center, dt, step, la_steps,
                         ref, ref_la)
        table = no_table
    if tick:
        err = ground_tick_rows(worlds, m_pos, vel, m_rot, m_xi, gyro, no_det, ref, yaw0, armed, no_rot, no_rot, True,
                               bad, base_u, F, I, B, C)
        if err >= 0:
            return STEP_TICK_ERROR - err
        if err == -2:
            for j in range(worlds.shape[0]):
                if bad[j]:
                    nonfinite[worlds[j]] = True
        _zero_nonfinite_commands(base_u, nonfinite)
    evaluate_observe(table, la_steps, ref, ref_la, x, crashed, nonfinite, action, consts, step, ev,
                     m_pos, vel, m_rot, gyro, m_psi, base_u, obs)
    return STEP_OK


@_jit
def _mark_placeholders(code, worlds, bad, nonfinite, base_u):
    """After a ground tick that returned ``code`` (-2: some rows were placeholders, ``bad``): flag
    those worlds, then zero and flag every non-finite baseline command (the core's ``_run_baseline``)."""
    if code == -2:
        for j in range(worlds.shape[0]):
            if bad[j]:
                nonfinite[worlds[j]] = True
    _zero_nonfinite_commands(base_u, nonfinite)


@_jit
def step_baseline(a, scale, offset, base, action, prepared, step, u,
                  x, noise, ticks, subs, sp, bias, gyro, psi, arm, wp, gp, feet, ext, plat, diag, status, ucmd, active,
                  est_on, acc_noise, acc_bias, board_pos, v_prev, w_prev, accel, q_est, integral, streams,
                  worlds, mnoise, heads, pos_buf, rot_buf, psi_hist, board_yaw, last_pos, vel, fresh, m_pos, m_rot,
                  m_xi, m_psi, table, no_table, ref_kind, win_rows, win_base, win_last, amp, omega, phase, center,
                  dt, la_steps, ref, ref_la, crashed, nonfinite, consts, ev, base_u, obs, quad, accel_residual, safety, arena, ref_cmd, h_pos, h_vel, h_rot, h_xi, h_gyro, h_psi,
                  F, I, B, C, fw_f, fw_i, fw_b, fw_c, sel, row, enable, no_det, yaw0, armed, no_rot, no_att, bad):
    """:func:`step_period` of the baseline action types that :func:`step_period` does not run:
    ``residual_acceleration`` (bicopter and quadcopter: the residual through the safety layer
    ``safety`` (0 none, 1 geofence, 2 envelope: :func:`~splitflyer_env.task.safety.apply_safety`),
    added to the reference acceleration in ``ref_cmd``, the ground tick on the held measurement
    ``h_*``, the period, then the new measurement held) and the quadcopter ``residual`` (the
    residual ``u`` into both modules' hook, the firmware period ``fw_*`` on boards ``sel``,
    ``row``, ``enable``, both ground ticks on the new measurement). The bicopter software is
    ``F, I, B, C``, the quadcopter's two the tuples ``fw_*``. Returns as :func:`step_period`
    (``STEP_TICK_ERROR`` - code: of the tick of this step, in the action part with
    ``accel_residual``, else after the period)."""
    bad_a = _first_nonfinite(a)
    if bad_a >= 0:
        return bad_a
    if ref_kind == REF_WINDOW and not window_fresh(win_base, win_rows.shape[1], win_last, la_steps, step, 1):
        return STEP_REFILL  # nothing changed: the caller refills the window at the coming step
    if a.ndim == 1:
        prepare_action_1(a, scale, offset, base, action, prepared, step)
    else:
        prepare_action(a, scale, offset, base, action, prepared, step)
    if accel_residual:
        if safety == 2:
            tube_inplace(prepared, h_pos, h_vel, ref, TUBE[0], TUBE[1], TUBE_LOOKAHEAD)
        if safety >= 1:
            geofence_inplace(prepared, h_pos, h_vel, arena[0], arena[1], arena[2], GEOFENCE_MARGIN, GEOFENCE_RATE)
        for w in range(ref.shape[0]):
            for i in range(9):
                ref_cmd[w, i] = ref[w, i]
            for i in range(3):
                ref_cmd[w, 6 + i] = ref_cmd[w, 6 + i] + prepared[w, i]
        if quad:
            err = quad_ground_ticks(worlds, h_pos, h_vel, h_rot, h_xi, h_gyro, no_att, ref_cmd, bad, fw_f, fw_i, fw_b,
                                    fw_c, base_u)
        else:
            err = ground_tick_rows(worlds, h_pos, h_vel, h_rot, h_xi, h_gyro, no_det, ref_cmd, yaw0, armed, no_rot,
                                   no_rot, True, bad, base_u, F, I, B, C)
        if err >= 0:
            return STEP_TICK_ERROR - err
        _mark_placeholders(err, worlds, bad, nonfinite, base_u)
        if not quad:
            for w in range(u.shape[0]):
                for i in range(u.shape[1]):
                    u[w, i] = base_u[w, i]
    if quad:
        for s in range(len(fw_f)):  # the residual hook of both modules (ModuleFlightSoftware.set_residual)
            f = fw_f[s]
            for w in range(u.shape[0]):
                for i in range(u.shape[1]):
                    f[w, F_RES + i] = u[w, i]
        n_bad = firmware_period_serial(x, noise, ticks, subs, sp, bias, gyro, psi, wp, gp, feet, ext, plat, diag,
                                       status, ucmd, active, est_on, acc_noise, acc_bias, board_pos, v_prev, w_prev,
                                       accel, q_est, integral, streams, fw_f, fw_i, fw_b, fw_c, sel, row, enable,
                                       True)
    else:
        n_bad = control_period_serial(MODE_THRUST_TORQUE, u, x, noise, ticks, subs, sp, bias, gyro, psi, arm, wp, gp,
                                      feet, ext, plat, diag, status, ucmd, active, est_on, acc_noise, acc_bias,
                                      board_pos, v_prev, w_prev, accel, q_est, integral, streams)
    if n_bad < 0:
        return STEP_BAD_COMMAND
    if n_bad > 0:
        _flag_nonfinite_status(status, nonfinite)
    mocap_measure(x, worlds, mnoise, sp, heads, pos_buf, rot_buf, psi_hist, psi, board_yaw, last_pos, vel, fresh,
                  m_pos, m_rot, m_xi, streams, m_psi)
    update_reference(ref_kind, table, win_rows, win_base, win_last, amp, omega, phase, center, dt, step, la_steps, ref,
                     ref_la)
    if accel_residual:  # held for the next step's ground tick
        for w in range(m_pos.shape[0]):
            for i in range(3):
                h_pos[w, i] = m_pos[w, i]
                h_vel[w, i] = vel[w, i]
                for c in range(3):
                    h_rot[w, i, c] = m_rot[w, i, c]
            h_xi[w, 0] = m_xi[w, 0]
            h_xi[w, 1] = m_xi[w, 1]
            for b in range(gyro.shape[1]):
                for i in range(3):
                    h_gyro[w, b, i] = gyro[w, b, i]
            h_psi[w] = m_psi[w]
    else:
        err = quad_ground_ticks(worlds, m_pos, vel, m_rot, m_xi, gyro, no_att, ref, bad, fw_f, fw_i, fw_b, fw_c,
                                base_u)
        if err >= 0:
            return STEP_TICK_ERROR - err
        _mark_placeholders(err, worlds, bad, nonfinite, base_u)
    evaluate_observe(no_table, la_steps, ref, ref_la, x, crashed, nonfinite, action, consts, step, ev,
                     m_pos, vel, m_rot, gyro, m_psi, base_u, obs)
    return STEP_OK


# =============================================================================== the vector env's step outputs
INFO_FLOAT_COLS = (EV_TRACK, EV_EFFORT, EV_TILT, EV_POS_ERR)  # the vector env's float infos, in its key order
INFO_BOOL_COLS = (EV_CRASH, EV_ARENA, EV_FLIP, EV_NONFINITE)


@_jit
def step_results(ev, reset_mask, rewards, terminated, truncated):
    """The vector env's rewards and flags from ``ev``; 0 / False in the worlds of ``reset_mask``
    (reset this step: their action was ignored)."""
    for w in range(ev.shape[0]):
        r = reset_mask[w]
        rewards[w] = 0.0 if r else ev[w, EV_REWARD]
        terminated[w] = (not r) and ev[w, EV_TERM] > 0.0
        truncated[w] = (not r) and ev[w, EV_TRUNC] > 0.0


@_jit
def info_rows(ev, mask, t, tmask, floats, bools):
    """The vector env's masked info arrays in one pass: ``floats`` (5, N) = the ``INFO_FLOAT_COLS``
    terms where ``mask`` (else 0), then ``t`` where ``tmask`` (else 0); ``bools`` (4, N) = the
    ``INFO_BOOL_COLS`` flags where ``mask``. Returns whether ``mask`` has a world."""
    any_world = False
    for w in range(ev.shape[0]):
        m = mask[w]
        any_world = any_world or m
        for k in range(4):
            floats[k, w] = ev[w, INFO_FLOAT_COLS[k]] if m else 0.0
            bools[k, w] = m and ev[w, INFO_BOOL_COLS[k]] > 0.0
        floats[4, w] = t[w] if tmask[w] else 0.0
    return any_world


# the builds of the two steps for batches of fewer than SOA_MIN_LANES worlds (the single env):
# the control periods without the lanes' code (dynamics.WORLD_AT_A_TIME), the same floats
# (at the end: a clone sees the module's globals as they are when it is made)
step_period_alone = jit()(_clone(step_period.py_func, "step_period_alone", control_period_serial=control_period_alone))
step_baseline_alone = jit()(_clone(step_baseline.py_func, "step_baseline_alone",
                                   control_period_serial=control_period_alone,
                                   firmware_period_serial=firmware_period_alone))
