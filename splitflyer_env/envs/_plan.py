"""One env-step of the single env in one compiled call with one argument: a step plan.

numba unboxes every array argument at every call (about 0.08 us each on this kind of machine):
:func:`~._kernels.step_period` takes 73, which at one world cost as much as the rest of the
step outside the physics. A :class:`StepPlan` (a numba ``StructRef``) holds them once, as views of
the engine's own arrays (never rebound: a snapshot restores arrays in place), so a step passes two
arguments, the plan and the action. Build plans with :func:`new_step_plan` only (compiled and
cached on disk; the proxy's Python constructor would compile at every start).
"""

from __future__ import annotations

from numba.core import types
from numba.experimental import structref

from .._jit import jit
from ._kernels import step_period

# step_period's arguments after the action, in its order
FIELDS = (
    "scale", "offset", "base", "action", "prepared", "step", "mixer", "motor_u", "mode", "x", "noise", "ticks",
    "subs", "sp", "bias", "gyro", "psi", "arm", "wp", "gp", "feet", "ext", "plat", "diag", "status", "ucmd",
    "active", "est_on", "acc_noise", "acc_bias", "board_pos", "v_prev", "w_prev", "accel", "q_est", "integral",
    "streams", "worlds", "mnoise", "heads", "pos_buf", "rot_buf", "psi_hist", "board_yaw", "last_pos", "vel",
    "fresh", "m_pos", "m_rot", "m_xi", "m_psi", "table", "no_table", "la_steps", "ref", "ref_la", "crashed",
    "nonfinite", "consts", "ev", "base_u", "obs", "tick", "F", "I", "B", "C", "no_det", "yaw0", "armed", "no_rot",
    "bad"
)


@structref.register
class StepPlanType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class StepPlan(structref.StructRefProxy):
    """The arguments of :func:`~._kernels.step_period` after the action (see the module docstring)."""


structref.define_proxy(StepPlan, StepPlanType, list(FIELDS))


@jit()
def new_step_plan(scale, offset, base, action, prepared, step, mixer, motor_u, mode, x, noise, ticks, subs, sp,
                  bias, gyro, psi, arm, wp, gp, feet, ext, plat, diag, status, ucmd, active, est_on, acc_noise,
                  acc_bias, board_pos, v_prev, w_prev, accel, q_est, integral, streams, worlds, mnoise, heads,
                  pos_buf, rot_buf, psi_hist, board_yaw, last_pos, vel, fresh, m_pos, m_rot, m_xi, m_psi, table,
                  no_table, la_steps, ref, ref_la, crashed, nonfinite, consts, ev, base_u, obs, tick, F, I, B, C,
                  no_det, yaw0, armed, no_rot, bad):
    """A :class:`StepPlan` of these arrays and scalars (views, not copies)."""
    return StepPlan(scale, offset, base, action, prepared, step, mixer, motor_u, mode, x, noise, ticks, subs, sp, bias,
                gyro, psi, arm, wp, gp, feet, ext, plat, diag, status, ucmd, active, est_on, acc_noise, acc_bias,
                board_pos, v_prev, w_prev, accel, q_est, integral, streams, worlds, mnoise, heads, pos_buf,
                rot_buf, psi_hist, board_yaw, last_pos, vel, fresh, m_pos, m_rot, m_xi, m_psi, table, no_table,
                la_steps, ref, ref_la, crashed, nonfinite, consts, ev, base_u, obs, tick, F, I, B, C, no_det, yaw0,
                armed, no_rot, bad)


@jit()
def run_step_plan(plan, a):
    """:func:`~._kernels.step_period` of the action ``a`` on ``plan``'s arrays."""
    return step_period(a, plan.scale, plan.offset, plan.base, plan.action, plan.prepared, plan.step, plan.mixer,
                       plan.motor_u, plan.mode, plan.x, plan.noise, plan.ticks, plan.subs, plan.sp, plan.bias,
                       plan.gyro, plan.psi, plan.arm, plan.wp, plan.gp, plan.feet, plan.ext, plan.plat, plan.diag,
                       plan.status, plan.ucmd, plan.active, plan.est_on, plan.acc_noise, plan.acc_bias,
                       plan.board_pos, plan.v_prev, plan.w_prev, plan.accel, plan.q_est, plan.integral,
                       plan.streams, plan.worlds, plan.mnoise, plan.heads, plan.pos_buf, plan.rot_buf,
                       plan.psi_hist, plan.board_yaw, plan.last_pos, plan.vel, plan.fresh, plan.m_pos, plan.m_rot,
                       plan.m_xi, plan.m_psi, plan.table, plan.no_table, plan.la_steps, plan.ref, plan.ref_la,
                       plan.crashed, plan.nonfinite, plan.consts, plan.ev, plan.base_u, plan.obs, plan.tick,
                       plan.F, plan.I, plan.B, plan.C, plan.no_det, plan.yaw0, plan.armed, plan.no_rot, plan.bad)
