"""The module task's reward terms and termination flags: one compiled row function for every env.

:func:`module_terms` is the whole per-module task of one step, from the true state of the body
the module is on (the module itself, or the docked quadcopter) and the clipped action; the
single-agent kernels (one module or one quadcopter per world) and the multi-agent kernels (two
module agents per robot) both call it, so a reward change is made here once.

Term row (``terms`` (..., T_SIZE), float64; flags are 0 / 1):

==================  =====================================================================
``T_REWARD``        reward_tracking + reward_effort + reward_tilt (0 when non-finite)
``T_TRACK``         reward_tracking = exp(-|p - p_ref| / tracking_scale), in (0, 1]
``T_EFFORT``        reward_effort = -effort_weight mean(a_i^2) over the action type's channels
``T_TILT``          reward_tilt = -tilt_weight (1 - z_b . e_3), in [-2 tilt_weight, 0]
``T_POS_ERR``       |p - p_ref|, m
``T_CRASH``         a foot hit the floor faster than the crash speed (the simulator's flag)
``T_ARENA``         |x| > arena_x or |y| > arena_y or z > arena_z
``T_FLIP``          z_b . e_3 < cos(max_tilt)
``T_NONFINITE``     the state (or a baseline's measurement) went non-finite: terms are 0
``T_COLLISION``     multi-agent only: the body collided with another one (0 in single-agent envs)
``T_TERM``          terminated (crash, arena, flip, non-finite, collision)
``T_TRUNC``         truncated (the time limit, and not terminated)
``T_TIME``          time since reset, s
``T_DOCKING``       multi-agent re-docking schedules: the docking bonus at the step the robot re-docks
``T_REDOCKED``      multi-agent re-docking schedules: the robot has re-docked in this episode
==================  =====================================================================

Constants row ``tc`` (:func:`task_constants`): ``TC_*`` below.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit

_jit = jit()

(T_REWARD, T_TRACK, T_EFFORT, T_TILT, T_POS_ERR, T_CRASH, T_ARENA, T_FLIP, T_NONFINITE, T_COLLISION, T_TERM,
 T_TRUNC, T_TIME, T_DOCKING, T_REDOCKED) = range(15)
T_SIZE = 15

# the info keys of the terms (float) and flags (bool), in one place for both envs
TERM_FLOATS = (("reward_tracking", T_TRACK), ("reward_effort", T_EFFORT), ("reward_tilt", T_TILT),
               ("position_error", T_POS_ERR))
TERM_FLAGS = (("crashed", T_CRASH), ("out_of_arena", T_ARENA), ("flipped", T_FLIP), ("nonfinite", T_NONFINITE))
COLLISION_FLAG = ("collision", T_COLLISION)

# The rewards table every env's docstring includes (one text, as one function computes them).
REWARDS_DOC = """\
Per module (per agent in ``splitflyer_v0``), bounded, from the true state of the body the module
is on after the step (docked: the quadcopter), computed by :func:`splitflyer_env.task.terms.module_terms`;
every term is in ``info``:

* ``reward_tracking`` = exp(-|p - p_ref| / tracking_scale), in (0, 1];
* ``reward_effort`` = -effort_weight * mean(a^2) over the action type's channels of the clipped
  action (0 holds hover in every action type; the residual types: 0 is the baseline; not the
  split-request channel), in [-effort_weight, 0];
* ``reward_tilt`` = -tilt_weight * (1 - z_b . e_3), in [-2 tilt_weight, 0].

``reward = reward_tracking + reward_effort + reward_tilt`` (0 for a non-finite state)."""


def include_rewards_doc(doc: str) -> str:
    """``doc`` with its ``{REWARDS}`` placeholder replaced by :data:`REWARDS_DOC`, indented as the
    placeholder is."""
    for line in doc.splitlines():
        if line.strip() == "{REWARDS}":
            pad = line[:len(line) - len(line.lstrip())]
            return doc.replace(line, "\n".join(pad + t if t else t for t in REWARDS_DOC.splitlines()))
    raise ValueError("no {REWARDS} placeholder line in the docstring")


TC_TRACK_SCALE, TC_EFFORT_W, TC_TILT_W, TC_ARENA_X, TC_ARENA_Y, TC_ARENA_Z, TC_COS_TILT = range(7)
TC_SIZE = 7


def task_constants(cfg) -> np.ndarray:
    """The ``tc`` row of a config holding the module task's shared fields
    (:class:`~splitflyer_env.task.config.ModuleTaskConfig`)."""
    tc = np.zeros(TC_SIZE)
    tc[TC_TRACK_SCALE] = cfg.tracking_scale
    tc[TC_EFFORT_W] = cfg.effort_weight
    tc[TC_TILT_W] = cfg.tilt_weight
    tc[TC_ARENA_X], tc[TC_ARENA_Y], tc[TC_ARENA_Z] = cfg.arena
    tc[TC_COS_TILT] = math.cos(cfg.max_tilt)
    return tc


@_jit
def module_terms(x, ref, a, eff_dim, crash, bad, tc, o):
    """Reward terms and the crash / arena / flip / non-finite flags of one module into the term
    row ``o`` (see the module docstring), from the true state row ``x`` (position 0-2, quaternion
    6-9), the reference row ``ref`` (position 0-2) and the clipped action row ``a`` (its first
    ``eff_dim`` channels count in the effort). Returns True if any of these flags is set (the
    caller adds its own: collision, the time limit)."""
    ex = x[0] - ref[0]
    ey = x[1] - ref[1]
    ez = x[2] - ref[2]
    dist = math.sqrt(ex * ex + ey * ey + ez * ez)
    eff = 0.0
    for i in range(eff_dim):
        eff += a[i] * a[i]
    eff /= eff_dim
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    zz = 1.0 - 2.0 * (qx * qx + qy * qy) / (qw * qw + qx * qx + qy * qy + qz * qz)  # z_b . e_3
    track = math.exp(-dist / tc[TC_TRACK_SCALE])
    effort = -tc[TC_EFFORT_W] * eff
    tilt = -tc[TC_TILT_W] * (1.0 - zz)
    if bad:
        track = 0.0
        effort = 0.0
        tilt = 0.0
    arena = (abs(x[0]) > tc[TC_ARENA_X]) or (abs(x[1]) > tc[TC_ARENA_Y]) or (x[2] > tc[TC_ARENA_Z])
    flip = zz < tc[TC_COS_TILT]
    o[T_TRACK] = track
    o[T_EFFORT] = effort
    o[T_TILT] = tilt
    o[T_REWARD] = track + effort + tilt
    o[T_POS_ERR] = dist
    o[T_CRASH] = 1.0 if crash else 0.0
    o[T_ARENA] = 1.0 if arena else 0.0
    o[T_FLIP] = 1.0 if flip else 0.0
    o[T_NONFINITE] = 1.0 if bad else 0.0
    o[T_COLLISION] = 0.0
    o[T_DOCKING] = 0.0
    o[T_REDOCKED] = 0.0
    return crash or arena or flip or bad
