"""The multi-agent core's per-step kernels with their arguments held once (numba ``StructRef`` plans).

numba unboxes every array argument at every call: :func:`~._kernels.evaluate_step` and
:func:`~._kernels.observe_step` take about 30 each, which at one arena cost as much as their
work. A plan holds the arguments that stay the same from step to step, as views of the core's
and the world's own arrays (never rebound: a snapshot restores arrays in place), so a step
unboxes the plan and the few arguments that change (the flag arrays made fresh at each step,
the rows and the reference source of an observation). Build plans with the ``new_*`` kernels only
(compiled and cached on disk; a proxy's Python constructor would compile at every start).

The fields are the kernels' arguments in their order (``*_PLAN_FIELDS``); keep them in step.
"""

from __future__ import annotations

from numba.core import types
from numba.experimental import structref

from .._jit import jit
from ._kernels import evaluate_step, map_actions, observe_step, split_due

_jit = jit()
_evaluate_serial, _evaluate_parallel = evaluate_step.serial, evaluate_step.parallel
_observe_serial, _observe_parallel = observe_step.serial, observe_step.parallel

# evaluate_step's arguments but nonfinite, terminated and truncated, in its order
EVALUATE_PLAN_FIELDS = (
    "step_count", "K", "docked", "alive", "split_at", "split_done", "hover", "goal", "dz", "quad_tab", "mod_tab", "xq",
    "xm", "a", "crashed_q", "crashed_m", "geometry", "done", "docked_now", "dock_done", "bonus", "cs", "tc", "ref",
    "terms", "gone",
)
# observe_step's arguments but rows, terminated, truncated and ref_src, in its order
OBSERVE_PLAN_FIELDS = (
    "step_count", "K", "docked", "split_at", "split_done", "hover", "goal", "dz", "quad_tab", "mod_tab", "la_steps", "cs",
    "pos", "vel", "rot", "gyro", "psi", "a", "n_act", "base", "base_norm", "done", "ref", "obs64", "obs", "la_ref",
    "la_pos",
)


# split_due's and map_actions' arguments but the actions (one call at the start of a step)
ACT_PLAN_FIELDS = ("step_count", "K", "dt", "docked", "split_at", "done", "req", "due", "cs", "mixer", "a_out", "motors",
                   "thrust", "tau")


@structref.register
class _ActPlanType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class ActPlan(structref.StructRefProxy):
    """:func:`~._kernels.split_due`'s and :func:`~._kernels.map_actions`' fixed arguments."""


structref.define_proxy(ActPlan, _ActPlanType, list(ACT_PLAN_FIELDS))


@structref.register
class _EvaluatePlanType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class EvaluatePlan(structref.StructRefProxy):
    """:func:`~._kernels.evaluate_step`'s fixed arguments (see the module docstring)."""


structref.define_proxy(EvaluatePlan, _EvaluatePlanType, list(EVALUATE_PLAN_FIELDS))


@structref.register
class _ObservePlanType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class ObservePlan(structref.StructRefProxy):
    """:func:`~._kernels.observe_step`'s fixed arguments (see the module docstring)."""


structref.define_proxy(ObservePlan, _ObservePlanType, list(OBSERVE_PLAN_FIELDS))


@_jit
def new_act_plan(step_count, K, dt, docked, split_at, done, req, due, cs, mixer, a_out, motors, thrust, tau):
    """An :class:`ActPlan` of these arrays and scalars (views, not copies)."""
    return ActPlan(step_count, K, dt, docked, split_at, done, req, due, cs, mixer, a_out, motors, thrust, tau)


@_jit
def run_act_plan(p, a):
    """The start of a step on the actions ``a``: :func:`~._kernels.split_due` into ``p.due``, then,
    if no robot is due, :func:`~._kernels.map_actions` (a split changes the modes the map reads: the
    caller splits, then maps). Returns how many robots are due."""
    n = split_due(p.step_count, p.K, p.dt, p.docked, p.split_at, a, p.done, p.req, p.due)
    if n == 0:
        map_actions(a, p.done, p.docked, p.cs, p.mixer, p.a_out, p.motors, p.thrust, p.tau)
    return n


@_jit
def new_evaluate_plan(step_count, K, docked, alive, split_at, split_done, hover, goal, dz, quad_tab, mod_tab, xq, xm, a,
                      crashed_q, crashed_m, geometry, done, docked_now, dock_done, bonus, cs, tc, ref, terms, gone):
    """An :class:`EvaluatePlan` of these arrays and scalars (views, not copies)."""
    return EvaluatePlan(step_count, K, docked, alive, split_at, split_done, hover, goal, dz, quad_tab, mod_tab, xq, xm,
                        a, crashed_q, crashed_m, geometry, done, docked_now, dock_done, bonus, cs, tc, ref, terms, gone)


@_jit
def new_observe_plan(step_count, K, docked, split_at, split_done, hover, goal, dz, quad_tab, mod_tab, la_steps, cs, pos,
                     vel, rot, gyro, psi, a, n_act, base, base_norm, done, ref, obs64, obs, la_ref, la_pos):
    """An :class:`ObservePlan` of these arrays and scalars (views, not copies)."""
    return ObservePlan(step_count, K, docked, split_at, split_done, hover, goal, dz, quad_tab, mod_tab, la_steps, cs,
                       pos, vel, rot, gyro, psi, a, n_act, base, base_norm, done, ref, obs64, obs, la_ref, la_pos)


@_jit
def run_evaluate_serial(p, nonfinite, terminated, truncated):
    """:func:`~._kernels.evaluate_step` (serial build) on ``p``'s arrays; returns its count."""
    return _evaluate_serial(p.step_count, p.K, p.docked, p.alive, p.split_at, p.split_done, p.hover, p.goal, p.dz,
                            p.quad_tab, p.mod_tab, p.xq, p.xm, p.a, p.crashed_q, p.crashed_m, nonfinite, p.geometry,
                            p.done, p.docked_now, p.dock_done, p.bonus, p.cs, p.tc, p.ref, p.terms, terminated,
                            truncated, p.gone)


@_jit
def run_evaluate_parallel(p, nonfinite, terminated, truncated):
    """:func:`~._kernels.evaluate_step` (``prange`` build) on ``p``'s arrays; returns its count."""
    return _evaluate_parallel(p.step_count, p.K, p.docked, p.alive, p.split_at, p.split_done, p.hover, p.goal, p.dz,
                              p.quad_tab, p.mod_tab, p.xq, p.xm, p.a, p.crashed_q, p.crashed_m, nonfinite, p.geometry,
                              p.done, p.docked_now, p.dock_done, p.bonus, p.cs, p.tc, p.ref, p.terms, terminated,
                              truncated, p.gone)


@_jit
def run_observe_serial(p, rows, terminated, truncated, ref_src):
    """:func:`~._kernels.observe_step` (serial build) of robots ``rows`` on ``p``'s arrays."""
    _observe_serial(rows, p.step_count, p.K, p.docked, p.split_at, p.split_done, p.hover, p.goal, p.dz, p.quad_tab,
                    p.mod_tab, p.la_steps, p.cs, p.pos, p.vel, p.rot, p.gyro, p.psi, p.a, p.n_act, p.base, p.base_norm,
                    p.done, terminated, truncated, ref_src, p.ref, p.obs64, p.obs, p.la_ref, p.la_pos)


@_jit
def run_observe_parallel(p, rows, terminated, truncated, ref_src):
    """:func:`~._kernels.observe_step` (``prange`` build) of robots ``rows`` on ``p``'s arrays."""
    _observe_parallel(rows, p.step_count, p.K, p.docked, p.split_at, p.split_done, p.hover, p.goal, p.dz, p.quad_tab,
                      p.mod_tab, p.la_steps, p.cs, p.pos, p.vel, p.rot, p.gyro, p.psi, p.a, p.n_act, p.base,
                      p.base_norm, p.done, terminated, truncated, ref_src, p.ref, p.obs64, p.obs, p.la_ref, p.la_pos)


__all__ = ["new_act_plan", "run_act_plan", "new_evaluate_plan", "new_observe_plan", "run_evaluate_serial", "run_evaluate_parallel",
           "run_observe_serial", "run_observe_parallel"]
