"""Compiled per-step work of the multi-agent env: references, action maps, rewards, flags, observations.

Plain loops over robots x modules (numba), so that a step of one arena costs a few calls, not
hundreds of small numpy operations. Layouts are documented in :mod:`splitflyer_env.splitflyer_v0`
(observation) and :class:`~splitflyer_env.multiagent.core.MultiAgentTaskCore`.

``cs`` (float64 constants row), see the ``C_*`` indices below.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .._jit import jit
from ..dynamics import PARALLEL_MIN_WORLDS, _clone
from ..task.observation import module_obs
from ..task.terms import (
    T_COLLISION,
    T_DOCKING,
    T_NONFINITE,
    T_REDOCKED,
    T_REWARD,
    T_SIZE,
    T_TERM,
    T_TIME,
    T_TRUNC,
    module_terms,
)

_jit = jit()
# inlined into the per-agent loops: the collision check's helpers, and the reference's entry (a call
# passing a dozen arrays costs more than its common branch; the rarer branches' helpers stay calls,
# so that the kernels compile in seconds)
_inline = jit(inline="always")

NEVER, GROUND, MIDAIR, START_SPLIT, MIDAIR_REDOCK, START_SPLIT_DOCK = 0, 1, 2, 3, 4, 5
MOTOR, THRUST_TORQUE, RESIDUAL, RESIDUAL_ACCELERATION = 0, 1, 2, 3
(C_DT, C_SCHEDULE, C_PREROLL, C_SINK, C_SETTLE, C_MOVE, C_MAX_STEPS, C_EFF_DIM, C_TH_QUAD, C_TH_MOD, C_TAU_DOCKED,
 C_TAU_SPLIT, C_ACTION, C_RES_SCALE, C_F_QUAD, C_F_MOD, C_REQ, C_TTS_NONE, C_SPREAD, C_RETURN, C_APPROACH_MOVE,
 C_APPROACH_DEPTH, C_APPROACH_SPEED, C_ROBOT_PATH, C_MODULE_PATH, C_PATH_DELAY) = range(26)
C_SIZE = 26
# per-agent terms (R, 2, T_SIZE): the module task's term row (splitflyer_env.task.terms)


@_jit
def _min_jerk(u):
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    return (u**3 * (10.0 - 15.0 * u + 6.0 * u * u), 30.0 * u * u * (1.0 - u) ** 2, 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u))


@_jit
def _table(tab, row, sink, dt, out):
    """Row ``row`` of a trajectory table (rows at k dt), held at its ends; past the end the
    reference keeps descending at ``sink`` m/s (touchdown into the floor)."""
    n = tab.shape[0]
    if row < 0:
        row = 0
    extra = 0
    if row > n - 1:
        extra = row - (n - 1)
        row = n - 1
    for i in range(9):
        out[i] = tab[row, i]
    if extra > 0:
        out[2] -= extra * dt * sink
        out[5] -= sink


@_jit
def _add_row(tab, row, out):
    """``out`` (9) += row ``row`` of a path table (held at both ends)."""
    row = min(max(row, 0), tab.shape[0] - 1)
    for i in range(9):
        out[i] += tab[row, i]


@_inline
def reference_at(r, k, step, docked, split_at, split_done, hover, goal, dz, quad_tab, mod_tab, cs, out):
    """Agent (robot ``r``, module ``k``)'s reference p, v, a (``out`` 9) at control step ``step``.

    docked: the robot's reference; split: the module's own (see splitflyer_v0, split schedules);
    outside the ground schedule, ``quad_tab`` is the robot path (every reference moves with it:
    C_ROBOT_PATH) and ``mod_tab`` the module paths (C_MODULE_PATH)."""
    _schedule_reference(r, k, step, docked, split_at, split_done, hover, goal, dz, quad_tab, mod_tab, cs, out)
    if cs[C_ROBOT_PATH] > 0.0:
        _add_row(quad_tab, step, out)


@_inline
def _schedule_reference(r, k, step, docked, split_at, split_done, hover, goal, dz, quad_tab, mod_tab, cs, out):
    sched = int(cs[C_SCHEDULE])
    dt = cs[C_DT]
    for i in range(9):
        out[i] = 0.0
    if sched == GROUND:
        pre = int(cs[C_PREROLL])
        s_split = int(round(split_at[r] / dt))
        if docked or step < s_split:
            _table(quad_tab, step - pre, cs[C_SINK], dt, out)
        else:
            _table(mod_tab[k], step - s_split - pre, cs[C_SINK], dt, out)
        return
    if sched == START_SPLIT:
        for i in range(3):
            out[i] = goal[r, k, i]
        if cs[C_MODULE_PATH] > 0.0:
            _add_row(mod_tab[k], step, out)
        return
    for i in range(3):
        out[i] = hover[r, i]
    ts = split_done[r]
    if sched == MIDAIR_REDOCK or sched == START_SPLIT_DOCK:
        if docked or not math.isfinite(ts):
            return  # docked (before the split, or re-docked): the robot's hover point
        t = step * dt - ts
        if t < cs[C_RETURN]:
            if sched == START_SPLIT_DOCK:
                for i in range(3):
                    out[i] = goal[r, k, i]
            else:
                _midair_reference(r, k, t, hover, goal, dz, cs, out)
            return
        _return_reference(r, k, t - cs[C_RETURN], hover, goal, dz, cs, out)
        return
    if math.isfinite(ts):
        _midair_reference(r, k, step * dt - ts, hover, goal, dz, cs, out)
        if cs[C_MODULE_PATH] > 0.0 and not docked:
            _add_row(mod_tab[k], step - int(round(ts / dt)) - int(cs[C_PATH_DELAY]), out)


@_jit
def _midair_reference(r, k, t, hover, goal, dz, cs, out):
    """After a mid-air release (``t`` s ago): first spread vertically (the upper module up, the
    lower down, C_SPREAD each, in C_SETTLE s), then move to the own points (``goal``, its height
    included) in C_MOVE s."""
    settle, move = cs[C_SETTLE], cs[C_MOVE]
    sa, dsa, ddsa = _min_jerk(t / settle)
    sb, dsb, ddsb = _min_jerk((t - settle) / move)
    up = cs[C_SPREAD] if dz[k] > 0.0 else -cs[C_SPREAD]
    hz = dz[k] + up  # height above the hover point at the end of the spread
    out[2] += dz[k] + sa * up - sb * hz
    out[5] = dsa / settle * up - dsb / move * hz
    out[8] = ddsa / (settle * settle) * up - ddsb / (move * move) * hz
    for i in range(2):
        d = goal[r, k, i] - hover[r, i]
        out[i] += sb * d
        out[3 + i] = dsb / move * d
        out[6 + i] = ddsb / (move * move) * d
    lane = goal[r, k, 2] - hover[r, 2]  # the own point's height above the hover point (goal_layout="swap")
    if lane != 0.0:
        out[2] += sb * lane
        out[5] += dsb / move * lane
        out[8] += ddsb / (move * move) * lane


@_jit
def _return_reference(r, k, t, hover, goal, dz, cs, out):
    """The baseline's docking approach, ``t`` s into it (``out`` holds the hover point): both modules
    move in C_APPROACH_MOVE s (minimum jerk) from their own points, the upper (CW) one to its docked
    point hover + dz_cw, the lower (CCW) one to C_APPROACH_DEPTH below its docked point; then the
    upper one holds and the lower one rises at C_APPROACH_SPEED to its docked point hover + dz_ccw
    and holds there (the latch catches it within its tolerances)."""
    move = cs[C_APPROACH_MOVE]
    s, ds, dds = _min_jerk(t / move)
    below = 0.0 if dz[k] > 0.0 else cs[C_APPROACH_DEPTH]
    for i in range(3):
        start = goal[r, k, i]
        end = hover[r, i] + (dz[k] - below if i == 2 else 0.0)
        out[i] = start + s * (end - start)
        out[3 + i] = ds / move * (end - start)
        out[6 + i] = dds / (move * move) * (end - start)
    if below > 0.0 and t > move:
        rise = min((t - move) * cs[C_APPROACH_SPEED], below)
        out[2] += rise
        out[5] = cs[C_APPROACH_SPEED] if rise < below else 0.0


def _references_impl(steps, docked, split_at, split_done, hover, goal, dz, quad_tab, mod_tab, cs, out):
    """:func:`reference_at` of every agent; ``steps`` (R,), ``out`` (R, 2, 9)."""
    for r in nb.prange(out.shape[0]):
        for k in range(out.shape[1]):
            reference_at(r, k, steps[r], docked[r] != 0, split_at, split_done, hover, goal, dz, quad_tab, mod_tab,
                         cs, out[r, k])


@_jit
def map_actions(a, done, docked, cs, mixer, a_out, motors, thrust, tau):
    """Clip ``a`` (R, 2, A) into ``a_out`` (``done`` agents: 0) and map it to the world's commands:
    ``motors`` (R, 2, 2) N (motor actions; docked thrust_torque: this module's mixer rows),
    ``thrust`` (R, 2) N and ``tau`` (R, 2, 2) N m (split thrust_torque; residual: the residual
    itself, in command units). Action 0 holds hover in every mode."""
    kind = int(cs[C_ACTION])
    R = a.shape[0]
    A = a.shape[2]
    w = np.empty(4)
    for r in range(R):
        dock = docked[r] != 0
        for k in range(2):
            lv = not done[r, k]
            for i in range(A):
                v = min(max(a[r, k, i], -1.0), 1.0)
                a_out[r, k, i] = v if lv else 0.0
            if kind == MOTOR:
                f_h = cs[C_F_QUAD] if dock else cs[C_F_MOD]
                for i in range(2):
                    motors[r, k, i] = f_h * (1.0 + a_out[r, k, i]) if lv else 0.0
                continue
            T_h = cs[C_TH_QUAD] if dock else cs[C_TH_MOD]
            ts = cs[C_TAU_DOCKED] if dock else cs[C_TAU_SPLIT]
            if kind == RESIDUAL_ACCELERATION:
                # the residual is an acceleration on the position loop (MultiAgentTaskCore.act): no
                # command-level residual
                thrust[r, k] = 0.0
                tau[r, k, 0] = 0.0
                tau[r, k, 1] = 0.0
                continue
            if kind == RESIDUAL:
                sc = cs[C_RES_SCALE]
                thrust[r, k] = sc * T_h * a_out[r, k, 0]
                tau[r, k, 0] = sc * ts * a_out[r, k, 1]
                tau[r, k, 1] = sc * ts * a_out[r, k, 2]
                continue
            T = T_h * (1.0 + a_out[r, k, 0]) if lv else 0.0
            tx = ts * a_out[r, k, 1]
            ty = ts * a_out[r, k, 2]
            thrust[r, k] = T
            tau[r, k, 0] = tx
            tau[r, k, 1] = ty
            if dock:
                # the decentralised deployment: this module keeps its own rows of the quad mixer of (T, tx, ty, 0)
                w[0], w[1], w[2], w[3] = T, tx, ty, 0.0
                for i in range(2):
                    m = 2 * k + i
                    s = 0.0
                    for j in range(4):
                        s += mixer[m, j] * w[j]
                    motors[r, k, i] = s if lv else 0.0
            else:
                motors[r, k, 0] = 0.0
                motors[r, k, 1] = 0.0


@_inline
def _body(r, k, docked, alive, xq, xm, half_quad, half_module):
    """Body slot (robot ``r``, slot ``k``) for the collision check: (present, x, y, z, half-height);
    a docked robot is one body in slot 0 (the quadcopter's), a split one its live modules."""
    if docked[r] != 0:
        if k != 0:
            return False, 0.0, 0.0, 0.0, 0.0
        return True, xq[r, 0], xq[r, 1], xq[r, 2], half_quad
    m = 2 * r + k
    return alive[r, k] != 0, xm[m, 0], xm[m, 1], xm[m, 2], half_module


@_inline
def _collides(r, k, K, docked, alive, xq, xm, diameter, half_quad, half_module):
    """The body of agent (``r``, ``k``) overlaps another body of its arena (robots ``K (r // K)`` ...;
    upright cylinders of ``diameter`` / 2 radius: horizontal centre distance below ``diameter``
    and vertical below the sum of the half-heights), as
    :meth:`splitflyer_env.world.SplitFlyerWorld.collisions` (the same comparisons)."""
    kk = 0 if docked[r] != 0 else k  # a docked robot's single body stands for both of its modules
    on, x, y, z, h = _body(r, kk, docked, alive, xq, xm, half_quad, half_module)
    if not on:
        return False
    first = (r // K) * K
    for s in range(first, first + K):
        for j in range(2):
            if s == r and j == kk:
                continue
            on2, x2, y2, z2, h2 = _body(s, j, docked, alive, xq, xm, half_quad, half_module)
            if not on2:
                continue
            dx = x - x2
            dy = y - y2
            if math.sqrt(dx * dx + dy * dy) < diameter and abs(z - z2) < h + h2:
                return True
    return False


def _evaluate_step_impl(step_count, K, docked, alive, split_at, split_done, hover, goal, dz, quad_tab, mod_tab, xq, xm,
                        a, crashed_q, crashed_m, nonfinite, geometry, done, docked_now, dock_done, bonus, cs, tc, ref,
                        terms, terminated, truncated, gone):
    """One step's evaluation of every agent in one pass: each agent's reference at its arena's step
    ``step_count[r // K]`` into ``ref`` (:func:`reference_at`); its reward terms and flags
    (``terms`` (R, 2, T_SIZE)) from the true state of the body its module is on (``xq`` (R, 17)
    quadcopters, ``xm`` (2R, 15) modules): the module task's
    :func:`~splitflyer_env.task.terms.module_terms` (task constants ``tc``), then the collision
    flag (:func:`_collides`, ``geometry`` = (diameter, half-height docked, half-height split), m), one
    end for both agents of a docked body, the time limit, done agents inert; the re-docking terms (``docked_now`` robots: ``bonus`` to both agents' reward; ``dock_done``
    finite: ``redocked``), then ``terminated`` / ``truncated`` (R, 2) bool, ``done`` latched and
    ``gone`` (R, 2): split modules that ended now (they leave the simulation). Returns how many."""
    R = xq.shape[0]
    eff_dim = int(cs[C_EFF_DIM])
    diameter, half_quad, half_module = geometry[0], geometry[1], geometry[2]
    n_gone = 0
    for r in nb.prange(R):
        step = step_count[r // K]
        dock = docked[r] != 0
        for k in range(2):
            reference_at(r, k, step, dock, split_at, split_done, hover, goal, dz, quad_tab, mod_tab, cs, ref[r, k])
        for k in range(2):
            hit = _collides(r, k, K, docked, alive, xq, xm, diameter, half_quad, half_module)
            o = terms[r, k]
            if dock:
                x = xq[r]
                crash = crashed_q[r] != 0
            else:
                x = xm[2 * r + k]
                crash = crashed_m[2 * r + k] != 0 and alive[r, k] != 0
            term = module_terms(x, ref[r, k], a[r, k], eff_dim, crash, nonfinite[r, k] != 0, tc, o)
            o[T_COLLISION] = 1.0 if hit else 0.0
            o[T_TERM] = 1.0 if (term or hit) else 0.0
            o[T_TIME] = step * cs[C_DT]
        if dock:
            t = max(terms[r, 0, T_TERM], terms[r, 1, T_TERM])
            terms[r, 0, T_TERM] = t
            terms[r, 1, T_TERM] = t
        for k in range(2):
            o = terms[r, k]
            if done[r, k]:
                o[T_TERM] = 0.0
                o[T_TRUNC] = 0.0
                o[T_REWARD] = 0.0
                continue
            o[T_TRUNC] = 1.0 if (step >= cs[C_MAX_STEPS] and o[T_TERM] == 0.0) else 0.0
            if o[T_NONFINITE] > 0.0:
                o[T_REWARD] = 0.0
        redocked = math.isfinite(dock_done[r])
        for k in range(2):
            o = terms[r, k]
            if docked_now[r]:
                o[T_DOCKING] = bonus
                o[T_REWARD] += bonus
            if redocked:
                o[T_REDOCKED] = 1.0
            te = o[T_TERM] > 0.0
            tr = o[T_TRUNC] > 0.0
            terminated[r, k] = te
            truncated[r, k] = tr
            done[r, k] = done[r, k] or te or tr
            g = te and not dock and alive[r, k] != 0
            gone[r, k] = g
            if g:
                n_gone += 1
    return n_gone


def _observe_step_impl(rows, step_count, K, docked, split_at, split_done, hover, goal, dz, quad_tab, mod_tab, la_steps,
                       cs, pos, vel, rot, gyro, psi, a, n_act, base, base_norm, done, terminated, truncated, ref_src,
                       ref, obs64, obs, la_ref, la_pos):
    """Observation of every agent of robots ``rows`` (layout: the module task's
    :class:`~splitflyer_env.task.observation.ObsLayout` with the multi-agent extras): the module
    block by :func:`~splitflyer_env.task.observation.module_obs` (the ``Bicopter-v0`` observation
    of a split module), then reference acceleration, reference position, the module frame's x
    axis, mode, time to the split and (split_on_request) the previous request channel.

    ``pos``, ``vel`` (R, 2, 3), ``rot`` (R, 2, 3, 3), ``gyro`` (R, 2, 3), ``psi`` (R, 2): each
    module's view; ``a`` (R, 2, A) the previous actions, ``n_act`` of them the action type's
    channels; ``base`` (R, 2, B) the baseline's raw command (T, tau) with ``base_norm`` (2, 2, B)
    its (offset, scale) docked (row 0) and split (row 1); writes ``ref`` (R, 2, 9). Each arena at
    its step (``step_count[r // K]``); the silent agents (done before this step: ``done`` and neither ``terminated`` nor
    ``truncated``) found here, each agent's reference copied from ``ref_src`` (R, 2, 9) where
    that has them at this step (a (0, 2, 9) array: computed), and the observation written to
    ``obs`` (R, 2, obs_dim) float32 as well (the float64 row rounded, as numpy's cast). ``la_ref``
    (R, 9), ``la_pos`` (R, n_la, 3): scratch rows of the look-ahead references."""
    n_la = la_steps.shape[0]
    A = a.shape[2]
    have_ref = ref_src.shape[0] > 0
    for j in nb.prange(rows.shape[0]):
        r = rows[j]
        step = step_count[r // K]
        dock = docked[r] != 0
        mode = 0 if dock else 1
        for k in range(2):
            rf = ref[r, k]
            if have_ref:
                for i in range(9):
                    rf[i] = ref_src[r, k, i]
            else:
                reference_at(r, k, step, dock, split_at, split_done, hover, goal, dz, quad_tab, mod_tab, cs, rf)
            o = obs64[r, k]
            if done[r, k] and not (terminated[r, k] or truncated[r, k]):
                for i in range(o.shape[0]):
                    o[i] = 0.0
                    obs[r, k, i] = 0.0
                continue
            for m in range(n_la):
                reference_at(r, k, step + la_steps[m], dock, split_at, split_done, hover, goal, dz, quad_tab,
                             mod_tab, cs, la_ref[r])
                for i in range(3):
                    la_pos[r, m, i] = la_ref[r, i]
            c = module_obs(o, pos[r, k], vel[r, k], rot[r, k], gyro[r, k:k + 1], psi[r, k], rf, la_pos[r], a[r, k],
                           n_act, base[r, k], base_norm[mode, 0], base_norm[mode, 1])
            for i in range(3):
                o[c + i] = rf[6 + i]
                o[c + 3 + i] = rf[i]
                o[c + 6 + i] = rot[r, k, i, 0]
            o[c + 9] = 0.0 if dock else 1.0
            t = step * cs[C_DT]
            if dock and math.isfinite(split_at[r]):
                o[c + 10] = max(split_at[r] - t, 0.0)
            else:
                o[c + 10] = cs[C_TTS_NONE] if dock else 0.0
            c += 11
            for i in range(n_act, A):
                o[c + i - n_act] = a[r, k, i]
            for i in range(o.shape[0]):
                obs[r, k, i] = o[i]


@_jit
def split_due(step_count, K, dt, docked, split_at, a, done, req, due):
    """``due`` (R,) := docked robots whose scheduled split time has come (task time
    ``step_count[r // K] dt`` >= ``split_at`` - 1e-9 s) or, with a request channel ``req`` >= 0,
    whose live agents all ask for it (channel > 0; at least one live). Returns how many."""
    n = 0
    for r in range(docked.shape[0]):
        d = False
        if docked[r] != 0:
            d = step_count[r // K] * dt >= split_at[r] - 1e-9
            if req >= 0:
                ask = True
                any_live = False
                for k in range(2):
                    live = not done[r, k]
                    ask = ask and (a[r, k, req] > 0.0 or not live)
                    any_live = any_live or live
                d = d or (ask and any_live)
        due[r] = d
        if d:
            n += 1
    return n


@_jit
def residual_accel(a, done, scale, accel):
    """residual_acceleration: ``accel`` (R, 2, 3) := the clipped action channels 0-2 x ``scale``
    (m/s^2), 0 for ``done`` agents (a NaN stays NaN, as ``np.clip``: the baseline's tick then refuses it)."""
    for r in range(a.shape[0]):
        for k in range(2):
            for i in range(3):
                x = a[r, k, i]
                v = x if x != x else min(max(x, -1.0), 1.0)
                accel[r, k, i] = (0.0 if done[r, k] else v) * scale


@_jit
def add_accel(ref, accel, out):
    """``out`` (R, 2, 9) := the references ``ref`` with ``accel`` added to their accelerations (6-8)."""
    for r in range(ref.shape[0]):
        for k in range(2):
            for i in range(6):
                out[r, k, i] = ref[r, k, i]
            for i in range(3):
                out[r, k, 6 + i] = ref[r, k, 6 + i] + accel[r, k, i]


@_jit
def all_finite(a):
    """True if every entry of the C-contiguous array ``a`` is finite."""
    for v in a.reshape(-1):
        if not math.isfinite(v):
            return False
    return True


@_jit
def baseline_inputs(rows, k, docked, armed, ref, pos, vel, rot, xi, gyro, rest_quad, rest_module, touchdown, dock_yaw,
                    o_pos, o_vel, o_rot, o_xi, o_gyro, o_gz, o_ref, o_armed, o_yaw):
    """Module ``k``'s inputs to its software's ground tick for robots ``rows``, one C-contiguous
    row each (``o_*``, first ``rows.size`` rows), from the (R, 2, ...) views and references ``ref``,
    and the operator's arm / disarm rule (:func:`~splitflyer_env.multiagent.core.arming`, the same
    comparisons) applied to ``armed[:, k]`` in place; ``dock_yaw`` (R,) copied to ``o_yaw`` if it
    has rows (the re-docking schedules)."""
    yaw = dock_yaw.shape[0] > 0
    for j in range(rows.shape[0]):
        r = rows[j]
        rest = rest_quad if docked[r] != 0 else rest_module
        ref_up = ref[r, k, 2] > rest + 0.005
        landed = (not ref_up) and pos[r, k, 2] < rest + touchdown
        on = (not landed) if armed[r, k] else ref_up
        armed[r, k] = on
        o_armed[j] = on
        for i in range(3):
            o_pos[j, i] = pos[r, k, i]
            o_vel[j, i] = vel[r, k, i]
            o_gyro[j, 0, i] = gyro[r, k, i]
            for c in range(3):
                o_rot[j, i, c] = rot[r, k, i, c]
        o_xi[j, 0] = xi[r, k, 0]
        o_xi[j, 1] = xi[r, k, 1]
        o_gz[j] = gyro[r, k, 2]
        for i in range(9):
            o_ref[j, i] = ref[r, k, i]
        if yaw:
            o_yaw[j] = dock_yaw[r]


@_jit
def baseline_command(rows, k, docked, F, I, share, bicopter, offs, base):
    """``base[r, k]`` (T, tau_x, tau_y) of module ``k``'s software (state rows ``F``, ``I``) after its
    tick: the bicopter law's (T, tau) where it flies that law (``I[r, offs[4]] == bicopter``), else the
    quadcopter law's last (T x share, M_x, M_y) (``share`` split, 1 docked). ``offs``: the
    firmware's F_T, F_TAU, F_LAST_T, F_LAST_M, I_MODE slots."""
    f_t, f_tau, f_lt, f_lm, i_mode = offs[0], offs[1], offs[2], offs[3], offs[4]
    for j in range(rows.shape[0]):
        r = rows[j]
        if I[r, i_mode] == bicopter:
            base[r, k, 0] = F[r, f_t]
            base[r, k, 1] = F[r, f_tau]
            base[r, k, 2] = F[r, f_tau + 1]
        else:
            sh = 1.0 if docked[r] != 0 else share
            base[r, k, 0] = F[r, f_lt] * sh
            base[r, k, 1] = F[r, f_lm]
            base[r, k, 2] = F[r, f_lm + 1]


@_jit
def set_residuals(docked, done, thrust, tau, F0, I0, F1, I1, bicopter, f_res, i_mode, enable):
    """The residual action type's hooks of both modules' softwares (state rows ``F0``/``I0``,
    ``F1``/``I1``): thrust channel ``thrust[r, k]`` (twice that for a released module still on the
    quadcopter law: it flies half the collective of its mixer rows), torques ``tau[r, k]``; and
    ``enable[2 r + k]`` = the agent is live (a done agent's motors are off)."""
    for r in range(docked.shape[0]):
        for k in range(2):
            F = F0 if k == 0 else F1
            I = I0 if k == 0 else I1
            released_quad = docked[r] == 0 and I[r, i_mode] != bicopter
            F[r, f_res] = (2.0 if released_quad else 1.0) * thrust[r, k]
            F[r, f_res + 1] = tau[r, k, 0]
            F[r, f_res + 2] = tau[r, k, 1]
            enable[2 * r + k, 0] = 0 if done[r, k] else 1


@_jit
def hold_views(pos, vel, rot, xi, gyro, psi, psi_boards, h_pos, h_vel, h_rot, h_xi, h_gyro, h_psi, h_psi_boards):
    """``h_*[...] = *``: a copy of a measurement's (R, 2, ...) views (the residual_acceleration hold)."""
    h_pos[:] = pos
    h_vel[:] = vel
    h_rot[:] = rot
    h_xi[:] = xi
    h_gyro[:] = gyro
    h_psi[:] = psi
    h_psi_boards[:] = psi_boards


def _builds(impl, name, size_arg):
    """A serial and a ``prange`` build of the same function (separate caches), dispatched by the
    length of argument ``size_arg`` (-1: the last)."""
    serial = jit()(_clone(impl, name + "_serial"))
    parallel = jit(parallel=True)(_clone(impl, name + "_parallel"))

    def dispatch(*args):
        n = args[size_arg].shape[0]
        return (parallel if n >= PARALLEL_MIN_WORLDS else serial)(*args)

    dispatch.__doc__ = impl.__doc__
    dispatch.__name__ = name
    # the build for batches of n (the two give the same floats): a caller of one size binds it once
    dispatch.for_size = lambda n: parallel if n >= PARALLEL_MIN_WORLDS else serial
    dispatch.serial, dispatch.parallel = serial, parallel
    return dispatch


references = _builds(_references_impl, "references", -1)
evaluate_step = _builds(_evaluate_step_impl, "evaluate_step", 11)
observe_step = _builds(_observe_step_impl, "observe_step", 0)

__all__ = ["references", "map_actions", "evaluate_step", "observe_step",
           "split_due", "residual_accel", "add_accel", "all_finite", "baseline_inputs", "baseline_command", "set_residuals", "hold_views", "C_SIZE",
           "T_SIZE"]
