"""One env-step of the single env in one compiled call with two arguments: a step plan and the action.

numba unboxes every array argument at every call (about 0.08 us each on this kind of machine):
:func:`~._kernels.step_period` and :func:`~._kernels.step_baseline` take 70 to 90, which at one
world cost as much as the rest of the step outside the physics. A plan (a numba ``StructRef``)
holds them once, as views of the engine's own arrays (never rebound: a snapshot restores arrays
in place), so a step unboxes the plan and the action. Build plans with the ``new_*`` kernels only
(compiled and cached on disk; a proxy's Python constructor would compile at every start).

Generated from the kernels' signatures (``FIELDS`` lists them in order); keep them in step.
"""

from __future__ import annotations

from numba.core import types
from numba.experimental import structref

from .._jit import jit
from ..dynamics import _clone
from ._kernels import step_baseline, step_baseline_alone, step_period, step_period_alone

# step_period's arguments after the action, in its order
PERIOD_PLAN_FIELDS = (
    "scale", "offset", "base", "action", "prepared", "step", "mixer", "motor_u", "mode", "x", "noise", "ticks",
    "subs", "sp", "bias", "gyro", "psi", "arm", "wp", "gp", "feet", "ext", "plat", "diag", "status", "ucmd",
    "active", "est_on", "acc_noise", "acc_bias", "board_pos", "v_prev", "w_prev", "accel", "q_est", "integral",
    "streams", "worlds", "mnoise", "heads", "pos_buf", "rot_buf", "psi_hist", "board_yaw", "last_pos", "vel",
    "fresh", "m_pos", "m_rot", "m_xi", "m_psi", "table", "no_table", "ref_kind", "win_rows", "win_base",
    "win_last", "amp", "omega", "phase", "center", "dt", "la_steps", "ref", "ref_la", "crashed", "nonfinite",
    "consts", "ev", "base_u", "obs", "tick", "F", "I", "B", "C", "no_det", "yaw0", "armed", "no_rot", "bad"
)


@structref.register
class _PeriodPlanType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class PeriodPlan(structref.StructRefProxy):
    """The arguments of :func:`~._kernels.step_period` after the action (see the module docstring)."""


structref.define_proxy(PeriodPlan, _PeriodPlanType, list(PERIOD_PLAN_FIELDS))


@jit()
def new_period_plan(scale, offset, base, action, prepared, step, mixer, motor_u, mode, x, noise, ticks,
                    subs, sp, bias, gyro, psi, arm, wp, gp, feet, ext, plat, diag, status, ucmd, active, est_on,
                    acc_noise, acc_bias, board_pos, v_prev, w_prev, accel, q_est, integral, streams, worlds,
                    mnoise, heads, pos_buf, rot_buf, psi_hist, board_yaw, last_pos, vel, fresh, m_pos, m_rot, m_xi,
                    m_psi, table, no_table, ref_kind, win_rows, win_base, win_last, amp, omega, phase, center, dt,
                    la_steps, ref, ref_la, crashed, nonfinite, consts, ev, base_u, obs, tick, F, I, B, C, no_det,
                    yaw0, armed, no_rot, bad):
    """A :class:`PeriodPlan` of these arrays and scalars (views, not copies)."""
    return PeriodPlan(scale, offset, base, action, prepared, step, mixer, motor_u, mode, x, noise, ticks, subs, sp,
                      bias, gyro, psi, arm, wp, gp, feet, ext, plat, diag, status, ucmd, active, est_on, acc_noise,
                      acc_bias, board_pos, v_prev, w_prev, accel, q_est, integral, streams, worlds, mnoise, heads,
                      pos_buf, rot_buf, psi_hist, board_yaw, last_pos, vel, fresh, m_pos, m_rot, m_xi, m_psi,
                      table, no_table, ref_kind, win_rows, win_base, win_last, amp, omega, phase, center, dt,
                      la_steps, ref, ref_la, crashed, nonfinite, consts, ev, base_u, obs, tick, F, I, B, C, no_det,
                      yaw0, armed, no_rot, bad)


@jit()
def run_period_plan(plan, a):
    """:func:`~._kernels.step_period` of the action ``a`` on ``plan``'s arrays."""
    return step_period(a, plan.scale, plan.offset, plan.base, plan.action, plan.prepared, plan.step, plan.mixer,
                       plan.motor_u, plan.mode, plan.x, plan.noise, plan.ticks, plan.subs, plan.sp, plan.bias,
                       plan.gyro, plan.psi, plan.arm, plan.wp, plan.gp, plan.feet, plan.ext, plan.plat, plan.diag,
                       plan.status, plan.ucmd, plan.active, plan.est_on, plan.acc_noise, plan.acc_bias,
                       plan.board_pos, plan.v_prev, plan.w_prev, plan.accel, plan.q_est, plan.integral,
                       plan.streams, plan.worlds, plan.mnoise, plan.heads, plan.pos_buf, plan.rot_buf,
                       plan.psi_hist, plan.board_yaw, plan.last_pos, plan.vel, plan.fresh, plan.m_pos, plan.m_rot,
                       plan.m_xi, plan.m_psi, plan.table, plan.no_table, plan.ref_kind, plan.win_rows,
                       plan.win_base, plan.win_last, plan.amp, plan.omega, plan.phase, plan.center, plan.dt,
                       plan.la_steps, plan.ref, plan.ref_la, plan.crashed, plan.nonfinite, plan.consts, plan.ev,
                       plan.base_u, plan.obs, plan.tick, plan.F, plan.I, plan.B, plan.C, plan.no_det, plan.yaw0,
                       plan.armed, plan.no_rot, plan.bad)


# step_baseline's arguments after the action, in its order
BASELINE_PLAN_FIELDS = (
    "scale", "offset", "base", "action", "prepared", "step", "u", "x", "noise", "ticks", "subs", "sp", "bias",
    "gyro", "psi", "arm", "wp", "gp", "feet", "ext", "plat", "diag", "status", "ucmd", "active", "est_on",
    "acc_noise", "acc_bias", "board_pos", "v_prev", "w_prev", "accel", "q_est", "integral", "streams", "worlds",
    "mnoise", "heads", "pos_buf", "rot_buf", "psi_hist", "board_yaw", "last_pos", "vel", "fresh", "m_pos", "m_rot",
    "m_xi", "m_psi", "table", "no_table", "ref_kind", "win_rows", "win_base", "win_last", "amp", "omega", "phase",
    "center", "dt", "la_steps", "ref", "ref_la", "crashed", "nonfinite", "consts", "ev", "base_u", "obs", "quad",
    "accel_residual", "safety", "arena", "ref_cmd", "h_pos", "h_vel", "h_rot", "h_xi", "h_gyro", "h_psi", "F", "I",
    "B", "C", "fw_f", "fw_i", "fw_b", "fw_c", "sel", "row", "enable", "no_det", "yaw0", "armed", "no_rot",
    "no_att", "bad"
)


@structref.register
class _BaselinePlanType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class BaselinePlan(structref.StructRefProxy):
    """The arguments of :func:`~._kernels.step_baseline` after the action (see the module docstring)."""


structref.define_proxy(BaselinePlan, _BaselinePlanType, list(BASELINE_PLAN_FIELDS))


@jit()
def new_baseline_plan(scale, offset, base, action, prepared, step, u, x, noise, ticks, subs, sp, bias, gyro,
                      psi, arm, wp, gp, feet, ext, plat, diag, status, ucmd, active, est_on, acc_noise, acc_bias,
                      board_pos, v_prev, w_prev, accel, q_est, integral, streams, worlds, mnoise, heads, pos_buf,
                      rot_buf, psi_hist, board_yaw, last_pos, vel, fresh, m_pos, m_rot, m_xi, m_psi, table,
                      no_table, ref_kind, win_rows, win_base, win_last, amp, omega, phase, center, dt, la_steps,
                      ref, ref_la, crashed, nonfinite, consts, ev, base_u, obs, quad, accel_residual, safety,
                      arena, ref_cmd, h_pos, h_vel, h_rot, h_xi, h_gyro, h_psi, F, I, B, C, fw_f, fw_i, fw_b, fw_c,
                      sel, row, enable, no_det, yaw0, armed, no_rot, no_att, bad):
    """A :class:`BaselinePlan` of these arrays and scalars (views, not copies)."""
    return BaselinePlan(scale, offset, base, action, prepared, step, u, x, noise, ticks, subs, sp, bias, gyro, psi,
                        arm, wp, gp, feet, ext, plat, diag, status, ucmd, active, est_on, acc_noise, acc_bias,
                        board_pos, v_prev, w_prev, accel, q_est, integral, streams, worlds, mnoise, heads, pos_buf,
                        rot_buf, psi_hist, board_yaw, last_pos, vel, fresh, m_pos, m_rot, m_xi, m_psi, table,
                        no_table, ref_kind, win_rows, win_base, win_last, amp, omega, phase, center, dt, la_steps,
                        ref, ref_la, crashed, nonfinite, consts, ev, base_u, obs, quad, accel_residual, safety,
                        arena, ref_cmd, h_pos, h_vel, h_rot, h_xi, h_gyro, h_psi, F, I, B, C, fw_f, fw_i, fw_b,
                        fw_c, sel, row, enable, no_det, yaw0, armed, no_rot, no_att, bad)


@jit()
def run_baseline_plan(plan, a):
    """:func:`~._kernels.step_baseline` of the action ``a`` on ``plan``'s arrays."""
    return step_baseline(a, plan.scale, plan.offset, plan.base, plan.action, plan.prepared, plan.step, plan.u,
                         plan.x, plan.noise, plan.ticks, plan.subs, plan.sp, plan.bias, plan.gyro, plan.psi,
                         plan.arm, plan.wp, plan.gp, plan.feet, plan.ext, plan.plat, plan.diag, plan.status,
                         plan.ucmd, plan.active, plan.est_on, plan.acc_noise, plan.acc_bias, plan.board_pos,
                         plan.v_prev, plan.w_prev, plan.accel, plan.q_est, plan.integral, plan.streams,
                         plan.worlds, plan.mnoise, plan.heads, plan.pos_buf, plan.rot_buf, plan.psi_hist,
                         plan.board_yaw, plan.last_pos, plan.vel, plan.fresh, plan.m_pos, plan.m_rot, plan.m_xi,
                         plan.m_psi, plan.table, plan.no_table, plan.ref_kind, plan.win_rows, plan.win_base,
                         plan.win_last, plan.amp, plan.omega, plan.phase, plan.center, plan.dt, plan.la_steps,
                         plan.ref, plan.ref_la, plan.crashed, plan.nonfinite, plan.consts, plan.ev, plan.base_u,
                         plan.obs, plan.quad, plan.accel_residual, plan.safety, plan.arena, plan.ref_cmd,
                         plan.h_pos, plan.h_vel, plan.h_rot, plan.h_xi, plan.h_gyro, plan.h_psi, plan.F, plan.I,
                         plan.B, plan.C, plan.fw_f, plan.fw_i, plan.fw_b, plan.fw_c, plan.sel, plan.row,
                         plan.enable, plan.no_det, plan.yaw0, plan.armed, plan.no_rot, plan.no_att, plan.bad)


# the runners for batches of fewer than SOA_MIN_LANES worlds (the single env): the same plans and floats,
# the steps' builds without the lanes' code (_kernels.step_period_alone, step_baseline_alone)
run_period_plan_alone = jit()(_clone(run_period_plan.py_func, "run_period_plan_alone", step_period=step_period_alone))
run_baseline_plan_alone = jit()(_clone(run_baseline_plan.py_func, "run_baseline_plan_alone",
                                       step_baseline=step_baseline_alone))
