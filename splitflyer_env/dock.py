"""The docking latch: two module states become one docked body again (the inverse of the split).

The paper's future work is "an automated detachment mechanism, with a possibility of mid-air
re-docking". Two modules of one robot dock when they are in the docked configuration within the
latch's tolerances (:class:`LatchParams`, :func:`latch_conditions`): the CW module on top at the
docked vertical offset, horizontally aligned, slowly closing, both nearly upright, their relative
yaw at the latch's keyed detent (the CCW module turned +90 deg from the CW one, the quadcopter's
configuration: a 180 deg turn would swap its propellers and its board's heading, which the boards'
firmware does not know about, so the latch is keyed to one orientation). The latch then snaps them into the docked configuration
and a clutch absorbs their relative motion (they counter-rotate at about +35 and -35 rad/s): the
merge is perfectly inelastic (:func:`dock_module_states`), linear momentum and angular momentum
about the common centre of mass conserved, kinetic energy lost. The attachment fell at the split,
so the re-docked body is the two modules only (:func:`redocked_params`: the attachment mass 0,
every derived quantity -- mass, centre of mass, module offsets, inertia -- recomputed by
:class:`~splitflyer_env.params.QuadParams`).

Frames: a module's body frame is the docked body's frame turned by ``module_rotations[k]`` (the CCW
module +90 deg about z), as in :func:`~splitflyer_env.split.split_quad_state`. The docked body's
attitude after the snap is the CW module's yaw-detent-aligned attitude: the latch guides the CCW
module onto the CW module's frame (a modelling choice: the upper module carries the latch's
receiving half).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from . import libm
from .dynamics import STATE_DIM
from .params import QuadParams
from .sensors import yaw_from_rotation
from .sim import quat_to_rot, rot_to_quat


@dataclass(frozen=True)
class LatchParams:
    """Tolerances of the docking latch. None of them is in the paper (it has no re-docking); each
    is a modelling choice sized from the modules' geometry, with the reason beside it.

    Attributes:
        vertical_tolerance: m, |(z_cw - z_ccw) - docked offset| at which the latch engages.
        horizontal_tolerance: m, horizontal distance between the two modules' docked positions.
        relative_speed: m/s, |v_cw - v_ccw| of the two centres of mass at the latch.
        max_tilt: rad, tilt of each module's thrust axis from the vertical.
        yaw_tolerance: rad, relative yaw from the latch's keyed detent (the docked configuration).
    """

    vertical_tolerance: float = 0.01  # modelling choice: the 10 mm lead-in of the latch's guide funnel (the module offset is 45 mm)
    horizontal_tolerance: float = 0.03  # modelling choice: a guide funnel of half the 60 mm arm under the upper module
    relative_speed: float = 0.5  # modelling choice: half the contact model's 1 m/s crash speed: a contact the latch survives
    max_tilt: float = 0.25  # modelling choice: rad (14 deg), the funnel's cone; a spinning bicopter's hover wobble stays inside it
    yaw_tolerance: float = math.radians(15.0)  # modelling choice: the keyed detent's chamfer (the spins bring it round every 90 ms)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"LatchParams.{f.name} must be a positive finite number, got {v!r}")
        if self.yaw_tolerance >= math.pi / 2:
            raise ValueError(f"LatchParams.yaw_tolerance must be below pi/2 (the modules must cross), "
                             f"got {self.yaw_tolerance!r}")
        if self.max_tilt >= math.pi / 2:
            raise ValueError(f"LatchParams.max_tilt must be below pi/2, got {self.max_tilt!r}")


LATCH_CONDITIONS = ("vertical", "horizontal", "speed", "tilt", "yaw")


def redocked_params(params: QuadParams) -> QuadParams:
    """The body the two modules form when they re-dock: ``params`` without the attachment (it
    fell at the split), its mass, centre of mass, module offsets and inertia derived anew."""
    if not isinstance(params, QuadParams):
        raise ValueError(f"params must be QuadParams, got {type(params).__name__}")
    return params.replace(attachment_mass=0.0)


def _states(name: str, x, n: int | None = None) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] < 13:
        raise ValueError(f"{name} must have shape (N, >= 13) (module states), got {np.shape(x)}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name} has {a.shape[0]} rows, the other state {n}")
    if not np.all(np.isfinite(a[:, :13])):
        raise ValueError(f"{name} contains non-finite values")
    return a


def _docked_frame(R_cw: np.ndarray, params: QuadParams) -> np.ndarray:
    """(N, 3, 3) the docked body's attitude from the CW module's: R_cw rot_cw^T."""
    return libm.matmul_in_order(R_cw, params.module_rotations[0].T)


def latch_conditions(cw_state, ccw_state, params: QuadParams, latch: LatchParams | None = None) -> dict:
    """Each latch condition (:data:`LATCH_CONDITIONS`) of N pairs of module states (N, >= 13),
    (N,) bool each, and ``"ready"``: all of them. ``params`` is the re-docked body
    (:func:`redocked_params`), whose module offsets define the docked configuration."""
    latch = latch if latch is not None else LatchParams()
    a = _states("cw_state", cw_state)
    b = _states("ccw_state", ccw_state, a.shape[0])
    Ra = quat_to_rot(a[:, 6:10] / np.linalg.norm(a[:, 6:10], axis=1, keepdims=True))
    Rb = quat_to_rot(b[:, 6:10] / np.linalg.norm(b[:, 6:10], axis=1, keepdims=True))
    r_cw, r_ccw = params.module_positions
    dz_docked = float(r_cw[2] - r_ccw[2])  # > 0: the CW module on top
    d = a[:, 0:3] - b[:, 0:3]
    out = {
        "vertical": np.abs(d[:, 2] - dz_docked) <= latch.vertical_tolerance,
        "horizontal": libm.hypot(d[:, 0], d[:, 1]) <= latch.horizontal_tolerance,
        "speed": np.linalg.norm(a[:, 3:6] - b[:, 3:6], axis=1) <= latch.relative_speed,
        "tilt": (Ra[:, 2, 2] >= math.cos(latch.max_tilt)) & (Rb[:, 2, 2] >= math.cos(latch.max_tilt)),
    }
    # relative yaw: the CCW module's x axis seen in the docked frame the CW module defines, against
    # the docked rotation rot_ccw (the keyed detent)
    Rd = _docked_frame(Ra, params)
    rel = libm.matmul_in_order(np.einsum("nji,njk->nik", Rd, Rb), params.module_rotations[1].T)  # I when aligned
    yaw = yaw_from_rotation(rel)
    out["yaw"] = np.abs(yaw) <= latch.yaw_tolerance
    out["ready"] = np.logical_and.reduce([out[c] for c in LATCH_CONDITIONS])
    return out


def kinetic_energy(m, v, I_body, R, omega_body) -> np.ndarray:
    """(N,) translational + rotational kinetic energy of rigid bodies, J."""
    w = omega_body
    return 0.5 * m * np.sum(v * v, axis=1) + 0.5 * np.einsum("ni,ij,nj->n", w, I_body, w)


def dock_module_states(cw_state, ccw_state, params: QuadParams) -> np.ndarray:
    """The docked body's states (N, 17) from N pairs of module states (N, 15) the latch has caught:
    a perfectly inelastic merge of the two modules into the rigid body ``params`` (the re-docked
    body, :func:`redocked_params`).

    Conserved: the total linear momentum (the CoM moves at the mass-weighted velocity) and the
    total angular momentum about the common CoM (each module's spin I_k omega_k plus its orbital
    r_k x m_k v_k); the relative motion (the counter-rotation, a closing speed) is absorbed by the
    clutch, so kinetic energy only decreases. The docked attitude is the CW module's frame
    (module docstring); the CoM is the modules' mass-weighted centre. Motor thrust states carry
    over: the CW module's to quad motors 0, 1, the CCW module's to 2, 3.
    """
    if not isinstance(params, QuadParams):
        raise ValueError(f"params must be QuadParams, got {type(params).__name__}")
    if params.attachment_mass != 0.0:
        raise ValueError(f"the re-docked body has no attachment (it fell at the split), got attachment_mass="
                         f"{params.attachment_mass!r}: pass redocked_params(params)")
    a = _states("cw_state", cw_state)
    b = _states("ccw_state", ccw_state, a.shape[0])
    if a.shape[1] != STATE_DIM + 2 or b.shape[1] != STATE_DIM + 2:
        raise ValueError(f"module states must have shape (N, {STATE_DIM + 2}), got {a.shape} and {b.shape}")
    m = np.array([params.cw.mass, params.ccw.mass])
    M = m.sum()
    mods = (a, b)
    Rk = [quat_to_rot(s[:, 6:10] / np.linalg.norm(s[:, 6:10], axis=1, keepdims=True)) for s in mods]
    p = (m[0] * a[:, 0:3] + m[1] * b[:, 0:3]) / M
    v = (m[0] * a[:, 3:6] + m[1] * b[:, 3:6]) / M
    # angular momentum about the common CoM (world frame)
    L = np.zeros_like(p)
    # products in a fixed order and the body inertia's inverse in plain floats, not BLAS / LAPACK
    # (their kernels are picked per CPU and moved this state by ~1e-13 between kernels)
    for k, (s, R, mod) in enumerate(zip(mods, Rk, (params.cw, params.ccw))):
        spin = libm.matmul_in_order(R, libm.matmul_in_order(mod.inertia_matrix, s[:, 10:13, None]))[:, :, 0]
        L += spin + m[k] * np.cross(s[:, 0:3] - p, s[:, 3:6] - v)
    Rd = _docked_frame(Rk[0], params)
    # body rates: Rd^T (Rd I Rd^T)^-1 L = I^-1 Rd^T L
    L_body = libm.matmul_in_order(np.transpose(Rd, (0, 2, 1)), L[:, :, None])
    omega_body = libm.matmul_in_order(libm.inverse_in_order(params.inertia_matrix), L_body)[:, :, 0]
    out = np.empty((a.shape[0], STATE_DIM + 4))
    out[:, 0:3] = p
    out[:, 3:6] = v
    out[:, 6:10] = rot_to_quat(Rd)
    out[:, 10:13] = omega_body  # body rates in the docked frame
    out[:, STATE_DIM:STATE_DIM + 2] = a[:, STATE_DIM:]
    out[:, STATE_DIM + 2:] = b[:, STATE_DIM:]
    return out


__all__ = ["LatchParams", "LATCH_CONDITIONS", "latch_conditions", "dock_module_states", "redocked_params",
           "kinetic_energy"]
