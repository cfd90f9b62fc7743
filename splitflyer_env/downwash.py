"""Downwash between bodies: the wake of one body's rotors pushing on a body below it.

A law from two classical results, no constant fitted to the SplitFlyer:

* **momentum theory** (Leishman, *Principles of Helicopter Aerodynamics*, 2nd ed., ch. 2): a rotor
  of thrust T and disk area A = pi R^2 in hover induces v_h = sqrt(T / (2 rho A)) at the disk; its
  fully developed wake moves at 2 v_h through the contracted area A / 2 and carries the momentum
  flux T;
* **the turbulent round jet** (Pope, *Turbulent Flows*, 2000, ch. 5, Table 5.1): farther down the
  wake spreads linearly with distance, its half-velocity radius growing at S = 0.094 per unit
  length, with a self-similar (near Gaussian) profile, conserving its momentum flux.

So the downward wake speed at depth d below a rotor and radius r off its axis is

    w(r, d) = w_c(d) exp(-r^2 / (2 sigma(d)^2)),  sigma(d) = R / sqrt(2) + (S / sqrt(2 ln 2)) d,
    w_c(d) = sqrt(T / (rho pi sigma(d)^2)),

matched at the disk (d = 0) to momentum theory's wake: w_c(0) = 2 v_h and a momentum flux
rho int w^2 dA = T at every depth. The wake only flows down (d > 0; nothing above a rotor), along
the vertical (the bodies fly near upright; their tilt is within a few degrees in hover).

The force on a rotor of the body below follows from the simulator's own rotor-drag law
f_d = -diag(D_h, D_h, D_v) v_i with v_i the rotor's airspeed: the wake is a local wind w(r, d)
downwards at that rotor, so it adds f = -R diag(D_h, D_h, D_v) R^T (0, 0, w) (world frame; upright:
-D_v w, down), applied at the rotor (a torque about the body's CoM through the lever arm).
:func:`wake_speed` and :func:`downwash_forces` compute it for batches of body pairs.
"""

from __future__ import annotations

import math

import numpy as np

AIR_DENSITY = 1.225  # kg/m^3: ISA sea-level standard atmosphere (the paper's lab is near sea level)
JET_SPREAD_RATE = 0.094  # Pope (2000), Turbulent Flows, Table 5.1: round-jet half-velocity radius r_1/2 = S x
GAUSSIAN_HALF_WIDTH = math.sqrt(2.0 * math.log(2.0))  # r_1/2 = sigma sqrt(2 ln 2) for a Gaussian profile


def hover_induced_velocity(thrust, prop_radius: float, rho: float = AIR_DENSITY) -> np.ndarray:
    """Momentum theory's induced velocity v_h = sqrt(T / (2 rho pi R^2)) of a rotor of thrust T, m/s."""
    return np.sqrt(np.maximum(np.asarray(thrust, dtype=float), 0.0) / (2.0 * rho * math.pi * prop_radius ** 2))


def wake_sigma(depth, prop_radius: float) -> np.ndarray:
    """Gaussian width sigma(d) = R / sqrt(2) + (S / sqrt(2 ln 2)) d of the wake at depth d, m."""
    return prop_radius / math.sqrt(2.0) + JET_SPREAD_RATE / GAUSSIAN_HALF_WIDTH * np.asarray(depth, dtype=float)


def wake_speed(thrust, depth, radial, prop_radius: float, rho: float = AIR_DENSITY) -> np.ndarray:
    """Downward wake speed w (m/s) at ``depth`` d (m, below the rotor; 0 where d <= 0) and ``radial``
    offset r (m) from the axis of a rotor of thrust T (N) (module docstring)."""
    d = np.asarray(depth, dtype=float)
    r = np.asarray(radial, dtype=float)
    T = np.maximum(np.asarray(thrust, dtype=float), 0.0)
    sig = wake_sigma(np.maximum(d, 0.0), prop_radius)
    w = np.sqrt(T / (rho * math.pi * sig ** 2)) * np.exp(-0.5 * (r / sig) ** 2)
    return np.where(d > 0.0, w, 0.0)


def downwash_forces(upper_rotors, upper_thrusts, lower_rotors, lower_rotation, drag_h: float, drag_v: float,
                    prop_radius: float, rho: float = AIR_DENSITY) -> np.ndarray:
    """World-frame force (N, 3) on each rotor of the lower bodies from the wakes of the upper bodies'
    rotors (summed over them: the wakes are superposed as winds, within the linear drag law).

    ``upper_rotors`` (N, U, 3) world positions of the upper rotors, ``upper_thrusts`` (N, U) N;
    ``lower_rotors`` (N, L, 3) world positions of the lower rotors, ``lower_rotation`` (N, 3, 3) the
    lower body's rotation; returns (N, L, 3)."""
    up = np.asarray(upper_rotors, dtype=float)
    lo = np.asarray(lower_rotors, dtype=float)
    d = up[:, :, None, 2] - lo[:, None, :, 2]  # (N, U, L) depth of each lower rotor below each upper one
    r = np.linalg.norm(up[:, :, None, 0:2] - lo[:, None, :, 0:2], axis=-1)
    w = wake_speed(np.asarray(upper_thrusts, dtype=float)[:, :, None], d, r, prop_radius, rho).sum(axis=1)  # (N, L)
    R = np.asarray(lower_rotation, dtype=float)
    D = np.diag([drag_h, drag_h, drag_v])
    wind = np.zeros((*w.shape, 3))
    wind[..., 2] = -w  # the wake flows down
    # the rotor's airspeed changes by -wind: f = -R D R^T (v - wind) adds R D R^T wind
    body = np.einsum("nji,nlj->nli", R, wind)
    return np.einsum("nij,nlj->nli", R, body @ D.T)


__all__ = ["AIR_DENSITY", "JET_SPREAD_RATE", "hover_induced_velocity", "wake_sigma", "wake_speed", "downwash_forces"]
