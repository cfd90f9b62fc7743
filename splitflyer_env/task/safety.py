"""A safety layer between a residual policy and the vehicle: the arena geofence and the tracking tube.

``safety="geofence"`` (env argument, ``action_type="residual_acceleration"``): the policy's
acceleration residual r (m/s^2, world frame, added to the baseline position loop's feed-forward
a_d) is filtered by an exponential control-barrier function per wall of the arena, in closed form,
before the baseline ticks. The baseline's own command is taken as safe (its references lie inside
the arena, checked by the config); the filter bounds only what the residual adds. For the wall
x <= X (and alike for -X, +-Y, the ceiling Z), with the margin m and the barrier
h = X - m - p (>= 0 inside), the double integrator p'' = r needs h'' + k1 h' + k0 h >= 0, i.e.

    r <= k0 (X - m - p) - k1 v,

with p, v the measured position and velocity the baseline ticks on (the ground station's mocap:
no true state is read). k0 = w^2, k1 = 2 w: a critically damped approach at w rad/s. Where no bound
binds the filter is the identity, bit for bit (the residual is passed through, not recomputed);
the floor is the baseline's job (the landing references touch it). The tilt and acceleration the
residual can ask for stay inside the baseline's own saturations (the position loop's xi_d / tilt
limit is downstream of it).

``safety="envelope"`` adds the **tracking tube** before the geofence: the residual keeps its full
authority while the measured state is near its reference and hands it back to the baseline as the
state leaves that tube, r <- g r with

    d = |p - p_ref| + T |v - v_ref|,   g = clip((d1 - d) / (d1 - d0), 0, 1)

(p, v measured as above; p_ref, v_ref the reference the baseline tracks; T a look-ahead: the error
the velocity error makes in the vehicle's attitude lag). Inside (d <= d0) g = 1 and the residual is
passed through bit for bit; beyond d1 the vehicle flies the baseline alone. Why: the baseline's
recovery from a large tracking error is the behaviour the user trusts (it is what the baseline
rows measure); a residual is learned on the states a good residual keeps, and off them (a hand
throw, a take-off gone wrong, a gust) it is extrapolating, while a spinning bicopter's ~1 s
attitude lag means a wall barrier alone acts too late once the vehicle is racing off (hence the
velocity term: the gate closes on the way out, not at the edge). The gate is continuous, so the
command does not jump.
"""

from __future__ import annotations

import numpy as np

from .._jit import jit

_jit = jit()

SAFETY_FILTERS = ("geofence", "envelope")
GEOFENCE_MARGIN = 0.3  # m inside each wall: modelling choice, a body length (120 mm) plus the bicopter's ~15 cm hover error
GEOFENCE_RATE = 2.0  # rad/s, w of the barrier's critically damped approach: modelling choice, slower than the position loop (~3 rad/s) so it never fights it
TUBE = (0.2, 0.4)  # m, (d0, d1) of the tube: modelling choice, d0 ~ the tuned bicopter's h-RMS under randomisation (0.19 m, train/reports), d1 = 2 d0; with T, the one of 4 settings tried ((0.3, 0.6) / 0.5 s, (0.2, 0.4) / 1 s, (0.3, 0.6) / 1 s, (0.2, 0.5) / 1.5 s) that holds a 1 g push at every wall inside the arena with both baselines' gains (tests/test_safety.py)
TUBE_LOOKAHEAD = 1.0  # s, T: modelling choice, the bicopter's attitude settling time (~1 s, baselines/reports): the error its velocity error makes before a tilt command takes effect


def geofence_bounds(pos: np.ndarray, vel: np.ndarray, arena, margin: float = GEOFENCE_MARGIN,
                    rate: float = GEOFENCE_RATE) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (..., 3) bounds of the acceleration residual the geofence allows at measured
    ``pos``, ``vel`` (..., 3) in an ``arena`` (half_x, half_y, height) (module docstring); no lower
    bound on z (the floor is not a wall)."""
    k0, k1 = rate * rate, 2.0 * rate
    wall = np.asarray(arena, dtype=float) - margin
    hi = k0 * (wall - pos) - k1 * vel
    lo = -k0 * (wall + pos) - k1 * vel
    lo[..., 2] = -np.inf
    return lo, hi


def geofence(residual: np.ndarray, pos: np.ndarray, vel: np.ndarray, arena, margin: float = GEOFENCE_MARGIN,
             rate: float = GEOFENCE_RATE) -> np.ndarray:
    """The filtered residual (..., 3): ``residual`` where it is inside :func:`geofence_bounds`
    (bit for bit), else the bound it crosses (where the bounds cross, e.g. past a wall, the upper)."""
    lo, hi = geofence_bounds(pos, vel, arena, margin, rate)
    r = np.asarray(residual, dtype=float)
    out = np.where(r > hi, hi, r)
    return np.where(out < lo, np.minimum(lo, hi), out)


@_jit
def geofence_inplace(r, pos, vel, ax, ay, az, margin, rate):
    """:func:`geofence` of rows ``r`` (..., 3 flattened to (n, 3)) in place, compiled (the envs' hot
    path; the same floats as the numpy reference, tested)."""
    k0 = rate * rate
    k1 = 2.0 * rate
    walls = (ax - margin, ay - margin, az - margin)
    n = r.shape[0]
    for j in range(n):
        for i in range(3):
            hi = k0 * (walls[i] - pos[j, i]) - k1 * vel[j, i]
            v = r[j, i]
            if v > hi:
                v = hi
            if i < 2:
                lo = -k0 * (walls[i] + pos[j, i]) - k1 * vel[j, i]
                if v < lo:
                    v = min(lo, hi)
            r[j, i] = v


def apply_geofence(residual: np.ndarray, pos: np.ndarray, vel: np.ndarray, arena, margin: float = GEOFENCE_MARGIN,
                   rate: float = GEOFENCE_RATE) -> None:
    """:func:`geofence` of ``residual`` (..., 3), C-contiguous float64, in place (compiled)."""
    n = residual.size // 3
    geofence_inplace(residual.reshape(n, 3), np.ascontiguousarray(pos).reshape(n, 3),
                     np.ascontiguousarray(vel).reshape(n, 3), float(arena[0]), float(arena[1]), float(arena[2]),
                     float(margin), float(rate))


def tube_gate(pos: np.ndarray, vel: np.ndarray, ref: np.ndarray, tube=TUBE, lookahead: float = TUBE_LOOKAHEAD) -> np.ndarray:
    """The tube's gain g (...,) in [0, 1] at measured ``pos``, ``vel`` (..., 3) against the reference
    rows ``ref`` (..., >= 6: p_ref, v_ref first) (module docstring)."""
    d0, d1 = tube
    d = (np.linalg.norm(np.asarray(pos) - ref[..., 0:3], axis=-1)
         + lookahead * np.linalg.norm(np.asarray(vel) - ref[..., 3:6], axis=-1))
    return np.clip((d1 - d) / (d1 - d0), 0.0, 1.0)


def envelope(residual: np.ndarray, pos: np.ndarray, vel: np.ndarray, ref: np.ndarray, arena) -> np.ndarray:
    """The residual (..., 3) through the tube (:func:`tube_gate`; unchanged where g = 1) and then the
    geofence (:func:`geofence`): ``safety="envelope"``'s filter, the numpy reference."""
    g = tube_gate(pos, vel, ref)
    return geofence(np.asarray(residual, dtype=float) * g[..., None], pos, vel, arena)  # x 1.0 is exact


@_jit
def tube_inplace(r, pos, vel, ref, d0, d1, lookahead):
    """:func:`tube_gate` applied to rows ``r`` (n, 3) in place, compiled (the numpy reference's floats,
    tested): ``ref`` (n, >= 6)."""
    for j in range(r.shape[0]):
        e2 = 0.0
        w2 = 0.0
        for i in range(3):
            d = pos[j, i] - ref[j, i]
            e2 += d * d
            d = vel[j, i] - ref[j, 3 + i]
            w2 += d * d
        g = min(max((d1 - (np.sqrt(e2) + lookahead * np.sqrt(w2))) / (d1 - d0), 0.0), 1.0)
        if g < 1.0:
            for i in range(3):
                r[j, i] = r[j, i] * g


def apply_safety(kind: str, residual: np.ndarray, pos: np.ndarray, vel: np.ndarray, ref: np.ndarray, arena) -> None:
    """The env's safety layer ``kind`` (``"geofence"`` / ``"envelope"``) on ``residual`` (..., 3),
    C-contiguous float64, in place (compiled); ``ref`` (..., 9) the reference rows."""
    if kind == "envelope":
        n = residual.size // 3
        tube_inplace(residual.reshape(n, 3), np.ascontiguousarray(pos).reshape(n, 3),
                     np.ascontiguousarray(vel).reshape(n, 3), np.ascontiguousarray(ref).reshape(n, -1),
                     float(TUBE[0]), float(TUBE[1]), float(TUBE_LOOKAHEAD))
    apply_geofence(residual, pos, vel, arena)


__all__ = ["SAFETY_FILTERS", "GEOFENCE_MARGIN", "GEOFENCE_RATE", "TUBE", "TUBE_LOOKAHEAD", "geofence_bounds",
           "geofence", "apply_geofence", "tube_gate", "envelope", "apply_safety"]
