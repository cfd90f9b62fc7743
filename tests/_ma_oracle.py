"""Independent oracle for tests/test_multiagent_meaning.py: splitflyer_v0's docstring in plain numpy.

Nothing here calls the multi-agent task layer (``splitflyer_env.multiagent``) or the world's
geometry helpers: module offsets, frames and masses come from the parameter dataclasses and
the paper's numbers, the mid-air schedule from the formulas below.

Mid-air schedule (splitflyer_v0 "Split schedules", completed from ``_kernels.reference_at``;
the docstring still says "waits 1 s at its docked height"): after a release at t_s each
module's reference first spreads vertically for 1 s (minimum jerk; the upper module 0.1 m up,
the lower 0.1 m down, from its docked height), then moves for 2 s (minimum jerk) from there to
its own hover point ``hover_position -/+ (separation / 2) e_x`` (CW to -x).
"""

from __future__ import annotations

import numpy as np

DT = 0.01  # s, control period at the default 100 Hz
SETTLE, SPREAD, MOVE = 1.0, 0.1, 2.0  # s, m, s: the mid-air spread and move (see module docstring)
RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # CCW module frame -> quad frame
MODULE_ROT = (np.eye(3), RZ90)  # module k's frame in the quad frame (docstring: CCW turned +90 deg about z)


def min_jerk(u: float) -> tuple[float, float, float]:
    """s(u) = 10u^3 - 15u^4 + 6u^5 on [0, 1] (held at the ends) and its first two derivatives."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    return 10 * u**3 - 15 * u**4 + 6 * u**5, 30 * u**2 - 60 * u**3 + 30 * u**4, 60 * u - 180 * u**2 + 120 * u**3


def module_dz(qp, k: int) -> float:
    """Height of module k's CoM above the quadcopter's CoM, m: the CW module sits module_offset/2
    above the geometric middle, the CCW module as far below, the attachment at the middle."""
    h = 0.5 * qp.module_offset
    z = (h, -h)
    com = (qp.cw.mass * z[0] + qp.ccw.mass * z[1]) / (qp.cw.mass + qp.ccw.mass + qp.attachment_mass)
    return z[k] - com


def module_offset_vec(qp, k: int) -> np.ndarray:
    return np.array([0.0, 0.0, module_dz(qp, k)])


def attachment_offset(qp) -> np.ndarray:
    h = 0.5 * qp.module_offset
    com = (qp.cw.mass * h - qp.ccw.mass * h) / (qp.cw.mass + qp.ccw.mass + qp.attachment_mass)
    return np.array([0.0, 0.0, -com])


def midair_reference(t: float, t_split: float | None, k: int, qp, hover, separation: float):
    """(p, v, a) of agent k at time t (s since reset) for a split at t_split (None: not yet)."""
    hover = np.asarray(hover, dtype=float)
    p, v, a = hover.copy(), np.zeros(3), np.zeros(3)
    if t_split is None or t < t_split - 1e-9:
        return p, v, a
    dz = module_dz(qp, k)
    up = SPREAD if dz > 0 else -SPREAD
    tt = t - t_split
    sa, dsa, ddsa = min_jerk(tt / SETTLE)
    sb, dsb, ddsb = min_jerk((tt - SETTLE) / MOVE)
    goal = hover + np.array([(-0.5 if k == 0 else 0.5) * separation, 0.0, 0.0])
    z_start = hover[2] + dz + up  # end of the spread
    p[2] = hover[2] + dz + sa * up + sb * (goal[2] - z_start)
    v[2] = dsa / SETTLE * up + dsb / MOVE * (goal[2] - z_start)
    a[2] = ddsa / SETTLE**2 * up + ddsb / MOVE**2 * (goal[2] - z_start)
    for i in range(2):
        d = goal[i] - hover[i]
        p[i] += sb * d
        v[i] = dsb / MOVE * d
        a[i] = ddsb / MOVE**2 * d
    return p, v, a


def quad_mixer_rows(qp) -> tuple[np.ndarray, np.ndarray]:
    """(A^-1, A) of the quad wrench map (T, tau_x, tau_y, tau_z) = A f from the rotor geometry:
    each module's props on its own y arm at +-l (motors 0, 1: CW; 2, 3: CCW, whose frame is
    turned +90 deg about z, so its props sit at -+l on the quad x axis); tau = sum r_i x f_i e_3
    + delta_i c f_i e_3 with delta = +1, +1, -1, -1 (motor order of QuadParams)."""
    l, c = qp.arm_length, qp.cw.torque_coeff
    arm = np.array([[0.0, l, 0.0], [0.0, -l, 0.0]])
    r = np.concatenate([arm @ MODULE_ROT[0].T, arm @ MODULE_ROT[1].T])
    A = np.stack([np.ones(4), r[:, 1], -r[:, 0], c * np.array([1.0, 1.0, -1.0, -1.0])])
    return np.linalg.inv(A), A


def kinetic_energy(m, v, inertia_body, omega_body) -> float:
    return 0.5 * m * float(v @ v) + 0.5 * float(omega_body @ inertia_body @ omega_body)


def ma_slots(action_type: str = "thrust_torque", n_la: int = 2, split_request: bool = False) -> dict:
    """The documented observation layout of splitflyer_v0 (its docstring table), written out here
    independently of the env's ``ObsLayout``: the Bicopter-v0 block (position error, velocity error,
    look-ahead, thrust axis, gyro, yaw, action, baseline command), then the multi-agent entries."""
    n_act = 2 if action_type == "motor" else 3
    n_base = 3 if action_type in ("residual", "residual_acceleration") else 0
    widths = [("pos", 3), ("vel", 3), ("la", 3 * n_la), ("z", 3), ("gyro", 3), ("yaw", 2), ("act", n_act),
              ("base", n_base), ("a_ref", 3), ("p_ref", 3), ("x", 3), ("mode", 1), ("tts", 1)]
    if split_request:
        widths.append(("req", 1))
    out, i = {}, 0
    for name, w in widths:
        out[name] = slice(i, i + w)
        i += w
    out["size"] = i
    out["module_size"] = out["a_ref"].start  # the Bicopter-v0 observation's size
    return out
