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

from .._jit import jit
from ..task.observation import module_obs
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
    """:func:`evaluate` then :func:`observe` of every world, in one call."""
    tab = table.shape[0] > 0
    for w in range(state.shape[0]):
        if tab:
            _lookup(table, step, la_steps, ref, ref_la, w)
        _evaluate(w, state, crashed, nonfinite, ref, a, consts, step, ev)
        _observe(w, w, pos, vel, rot, gyro, psi, ref, ref_la, a, base_u, consts, obs)
