"""The module task's reset options: one rule, one table of values, for every env.

:func:`parse_reset_options` is the rule: ``options`` is a dict or None; each value is parsed by
:data:`RESET_ARGS` (ranges and reasons beside each entry); an unknown option name is refused with
:class:`~splitflyer_env.task.config.UnknownArgumentError` naming it and the valid ones -- except
under the PettingZoo API, whose own conformance test (``pettingzoo.test.parallel_api_test``,
``api_test``) resets with ``options={"options": 1}`` and requires that to be accepted: there an
unknown name is ignored with an :class:`UnknownOptionWarning` carrying the same message. The
start-pose checks (:func:`check_start_pose`, :func:`check_in_arena`, :func:`check_max_tilt`) are
the same functions in every env.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping

import numpy as np

from .. import libm
from .._args import Arg, table
from ..limits import MAX_START_ANGLE, MAX_START_SPEED, MAX_START_YAW_RATE
from .config import MAX_ARENA, STARTS, UnknownArgumentError

# The reset options every module task accepts (the multi-agent env adds "split_time").
RESET_OPTIONS = ("start", "position", "velocity", "tilt", "yaw", "yaw_rate")


class UnknownOptionWarning(UserWarning):
    """An unknown reset option name, ignored (PettingZoo API only; see :func:`parse_reset_options`)."""


_POS_REASON = ("m, world frame, every foot above the floor (outside the arena the episode ends at its first step; "
               "beyond 1000 m the observation loses float32 resolution)")
RESET_ARGS = table(
    Arg("start", "choice", choices=STARTS, what="reset option"),
    Arg("position", "vector", shape=(3,), lo=-MAX_ARENA, hi=MAX_ARENA, what="reset option", reason=_POS_REASON),
    Arg("velocity", "vector", shape=(3,), lo=-MAX_START_SPEED, hi=MAX_START_SPEED, what="reset option",
        reason=f"m/s, speed at most {MAX_START_SPEED:g} m/s: above the terminal descent (6.4 m/s) and 6x a hand throw"),
    Arg("tilt", "vector", shape=(2,), lo=-math.pi, hi=math.pi, what="reset option",
        reason="rad, roll and pitch (ZYX Euler); past max_tilt the episode ends flipped at its first step"),
    Arg("yaw", "vector", shape=(), lo=-MAX_START_ANGLE, hi=MAX_START_ANGLE, what="reset option", reason="rad; wrap it"),
    Arg("yaw_rate", "vector", shape=(), lo=-MAX_START_YAW_RATE, hi=MAX_START_YAW_RATE, what="reset option",
        reason="rad/s: 1.7x the paper's 35 rad/s relaxed-hover spin, the spin at full thrust"),
)


def check_options_type(options) -> dict:
    """``options`` as a dict (``None``: empty); anything but a mapping is refused."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"reset options must be a dict (option -> value) or None, got {options!r} "
                         f"({type(options).__name__})")
    return dict(options)


# Half-width of the roll / pitch the starts draw, rad (as :func:`splitflyer_env.task.episode.draw_start`).
START_TILT = {"hover": 0.05, "hand_throw": 0.3, "launch_platform": 0.0}


def check_max_tilt(start: str, max_tilt: float, what: str) -> None:
    """``ValueError`` if ``start`` draws tilts past ``max_tilt`` (episodes would end flipped at once)."""
    t = START_TILT[start]
    drawn = math.acos(math.cos(t) ** 2)  # tilt of the corner roll = pitch = t
    if max_tilt <= drawn:
        raise ValueError(f"{what}: max_tilt={max_tilt:.4g} rad is not above the tilt the {start!r} start draws "
                         f"(roll and pitch up to +-{t:g} rad: {drawn:.4g} rad); such episodes would end flipped at once")


def _lowest_foot(pos: np.ndarray, roll: np.ndarray, pitch: np.ndarray, feet: np.ndarray) -> np.ndarray:
    """(k,) height of the lowest foot (yaw does not move the feet vertically: z row of Rz Ry Rx)."""
    (s_p, c_p), (s_r, c_r) = libm.sincos(pitch), libm.sincos(roll)
    zrow = np.stack([-s_p, c_p * s_r, c_p * c_r], axis=1)
    return pos[:, 2] + np.min(zrow @ feet.T, axis=1)


def check_start_pose(pos: np.ndarray, rpy: np.ndarray, vel: np.ndarray, feet: np.ndarray, arena, max_tilt: float,
                     given, drawn_tilt: float = 0.0, what: str = "reset option") -> None:
    """``ValueError`` unless the start poses (k, 3) are possible: every foot above the floor and
    slower than ``MAX_START_SPEED`` (a start outside the arena or tilted past ``max_tilt`` is a
    possible state: that episode ends at its first step with the flag, as a test of the flag may
    want; ``given``:
    the option names that set them, for the message). Unless ``"tilt"`` is given, the feet are
    checked at every corner of the drawn roll / pitch range +-``drawn_tilt`` (the answer does not
    depend on the draw)."""
    if "tilt" in given or drawn_tilt == 0.0:
        foot_z = _lowest_foot(pos, rpy[:, 0], rpy[:, 1], feet)
    else:
        t = drawn_tilt
        foot_z = np.min([_lowest_foot(pos, np.full(len(pos), a), np.full(len(pos), b), feet)
                         for a in (-t, 0.0, t) for b in (-t, 0.0, t)], axis=0)
    names = "/".join(n for n in ("position", "tilt", "yaw") if n in given) or "position"
    j = int(np.argmin(foot_z))
    if foot_z[j] < -1e-9:
        tilt = "" if "tilt" in given or drawn_tilt == 0.0 else f" with the start's drawn roll / pitch up to {drawn_tilt:g} rad"
        raise ValueError(
            f"{what} {names}: the start at position {pos[j].tolist()} m{tilt} puts a foot {-foot_z[j] * 1e3:.3g} mm "
            f"under the floor (z = 0); give a z that keeps every foot above it (the resting height on the feet, "
            f"upright: {-float(np.min(feet[:, 2])):.3g} m)")
    speed = np.linalg.norm(vel, axis=1)
    if np.any(speed > MAX_START_SPEED):
        j = int(np.argmax(speed))
        raise ValueError(f"{what} velocity={vel[j].tolist()} m/s has speed {speed[j]:.4g} m/s > {MAX_START_SPEED:g} m/s "
                         "(above the vehicle's terminal descent, 6.4 m/s, and 6x a hand throw)")


def _start_box(start: str, p0: np.ndarray, rest_z: float) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) corners of the box the drawn start position of ``start`` lies in, for a
    reference start ``p0`` (the ranges of :func:`~splitflyer_env.task.episode.draw_start`)."""
    p0 = np.asarray(p0, dtype=float)
    if start == "hover":  # p0 + U(-0.1, 0.1), z >= 0.3 m
        lo, hi = p0 - 0.1, p0 + 0.1
        lo[2], hi[2] = max(lo[2], 0.3), max(hi[2], 0.3)
    elif start == "hand_throw":  # x, y: p0 + U(-0.2, 0.2); z: max(p0_z, 1) + U(-0.2, 0.2)
        lo, hi = p0 - 0.2, p0 + 0.2
        z = max(p0[2], 1.0)
        lo[2], hi[2] = z - 0.2, z + 0.2
    else:  # launch_platform: on the floor below p0
        lo, hi = p0.copy(), p0.copy()
        lo[2] = hi[2] = rest_z
    return lo, hi


def check_in_arena(what: str, lo, hi, arena, floor: float = 0.0) -> None:
    """``ValueError`` unless the box [lo, hi] lies inside the arena (|x| <= half_x, |y| <= half_y,
    floor <= z <= height): a body outside it ends its episode at the first step."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    ax, ay, az = arena
    if max(abs(lo[0]), abs(hi[0])) > ax or max(abs(lo[1]), abs(hi[1])) > ay or hi[2] > az or lo[2] < floor:
        raise ValueError(
            f"{what} reaches x in [{lo[0]:.3g}, {hi[0]:.3g}], y in [{lo[1]:.3g}, {hi[1]:.3g}], z in [{lo[2]:.3g}, "
            f"{hi[2]:.3g}] m, outside the arena |x| <= {ax:g}, |y| <= {ay:g}, {floor:.3g} <= z <= {az:g} m "
            f"(arena=(half_x, half_y, height)): every such episode would end out of the arena at its first steps"
        )




def parse_reset_options(options, valid, unknown: str = "raise") -> dict:
    """The one reset-options rule (module docstring): ``options`` as a dict (None: empty), names
    checked against ``valid``; ``unknown="raise"`` (Gymnasium envs) refuses an unknown name,
    ``unknown="warn"`` (PettingZoo envs) ignores it with an :class:`UnknownOptionWarning`."""
    options = check_options_type(options)
    bad = sorted(set(options) - set(valid), key=str)
    if bad:
        msg = f"unknown reset options {bad}; valid reset options: {sorted(valid)}"
        if unknown == "raise":
            raise UnknownArgumentError(msg)
        warnings.warn(f"ignoring {msg}", UnknownOptionWarning, stacklevel=3)
        options = {k: v for k, v in options.items() if k in valid}
    return options
