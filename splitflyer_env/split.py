"""The split: one quadcopter state becomes two bicopter states (and the freed attachment).

Each module keeps its own centre of mass, moves with the rigid-body velocity ``v + omega x r``
of that point, and keeps the quadcopter's attitude and angular velocity (expressed in its own
body frame). Works on the ground (as in the paper, by hand) and mid-air. Motor thrust states
carry over: quad motors 0, 1 -> CW module, 2, 3 -> CCW module (see :class:`QuadParams`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dynamics import STATE_DIM
from .params import QuadParams
from .sim import quat_to_rot, rot_to_quat


@dataclass(frozen=True)
class SplitResult:
    """States (N, 15) of the two modules and the attachment's position/velocity (N, 3)."""

    cw: np.ndarray
    ccw: np.ndarray
    attachment_position: np.ndarray
    attachment_velocity: np.ndarray


def split_quad_state(quad_state, params: QuadParams) -> SplitResult:
    """Split batched quadcopter states (N, 17) into the two modules' states (N, 15) each."""
    if not isinstance(params, QuadParams):
        raise ValueError(f"params must be QuadParams, got {type(params).__name__}")
    x = np.asarray(quad_state, dtype=float)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2 or x.shape[1] != STATE_DIM + 4:
        raise ValueError(f"quad_state must have shape (N, {STATE_DIM + 4}), got {np.shape(quad_state)}")
    if not np.all(np.isfinite(x)):
        raise ValueError("quad_state contains non-finite values")
    p, v, q, omega, f = x[:, 0:3], x[:, 3:6], x[:, 6:10], x[:, 10:13], x[:, STATE_DIM:]
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    R = quat_to_rot(q)

    def point(r):
        """World position and velocity of a point fixed at body-frame offset r."""
        return p + R @ r, v + np.einsum("nij,nj->ni", R, np.cross(omega, r))

    out = []
    for r, rot, motors in zip(params.module_positions, params.module_rotations, (slice(0, 2), slice(2, 4))):
        pk, vk = point(r)
        s = np.empty((x.shape[0], STATE_DIM + 2))
        s[:, 0:3] = pk
        s[:, 3:6] = vk
        s[:, 6:10] = rot_to_quat(R @ rot)
        s[:, 10:13] = omega @ rot  # = (rot^T omega^T)^T: body rates in the module frame
        s[:, STATE_DIM:] = f[:, motors]
        out.append(s)
    pa, va = point(params.attachment_position)
    return SplitResult(out[0], out[1], pa, va)
