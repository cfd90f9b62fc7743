"""A safety layer between a residual policy and the vehicle: the arena geofence.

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
"""

from __future__ import annotations

import numpy as np

from .._jit import jit

_jit = jit()

SAFETY_FILTERS = ("geofence",)
GEOFENCE_MARGIN = 0.3  # m inside each wall: modelling choice, a body length (120 mm) plus the bicopter's ~15 cm hover error
GEOFENCE_RATE = 2.0  # rad/s, w of the barrier's critically damped approach: modelling choice, slower than the position loop (~3 rad/s) so it never fights it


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


__all__ = ["SAFETY_FILTERS", "GEOFENCE_MARGIN", "GEOFENCE_RATE", "geofence_bounds", "geofence", "apply_geofence"]
