"""Quadcopter mode: a standard cascaded (Mellinger-style) controller, deployed decentralised.

Paper, section "Quadcopter Mode": "An identical flight controller for the quadcopter mode is
deployed on both bicopter robots. Without direct communication, each bicopter commands its two
propellers according to the quadcopter control law based on its own IMU measurements while
assuming the other robot half behaves in a similar manner."

* :class:`QuadController` is the full law (Mellinger & Kumar 2011, "Minimum snap trajectory
  generation and control for quadrotors"): a position PID at the ground-station rate gives the
  desired force ``F_des``, hence the collective thrust ``T = F_des . z_b`` and the desired attitude
  ``R_des`` (from ``F_des`` and the yaw setpoint); the attitude loop runs on board at every
  200-Hz tick, on an attitude estimate (the latest mocap rotation, or with the rig's
  ``attitude_source="onboard"`` the board's own estimate, propagated with the board's own gyro)::

      e_R = 1/2 vee(R_des^T R - R^T R_des),   e_w = Omega - 0,
      M = -J (k_R e_R + k_w e_w) + Omega x J Omega,

  and :func:`quad_mixer` turns (T, M) into the four motor thrusts. Rotor drag is not modelled in
  the law, as in the paper.
* :class:`DecentralizedQuadController` runs one :class:`QuadController` per module, each fed by
  its own board's gyro (and with ``attitude_source="onboard"`` its own board's attitude
  estimate) and keeping its own integrator and attitude estimate; module k keeps only
  its own two motors (quad motors 0, 1 = CW module, 2, 3 = CCW module). With identical inputs
  it equals the centralised law (tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .. import libm
from ..params import QuadParams
from ..rig import Measurement
from ..sensors import ATTITUDE_SOURCES
from ._checks import batch, world_index

MODULE_MOTORS = (slice(0, 2), slice(2, 4))  # quad motor indices of the CW (0) and CCW (1) module


@dataclass(frozen=True)
class QuadGains:
    """Gains of the Mellinger-style quadcopter law (SI; position gains per unit mass, attitude
    gains per unit inertia, i.e. rad/s^2 per rad and per rad/s).

    The paper gives none ("a standard cascaded controller"); values are chosen for the
    simulated 55-g quadcopter and calibrated as stated in ``baselines/reports``.
    """

    kp_xy: float = 2.0  # calibrated on the paper's horizontal RMS 9.7 cm (firmware-like 7.3 gives ~2-3 cm in sim)
    kd_xy: float = 1.5  # calibrated with kp_xy: 1/s, damping ratio 0.53
    ki_xy: float = 0.5  # chosen: 1/s^3
    kp_z: float = 2.0  # calibrated on the paper's vertical RMS 7.6 cm: 1/s^2
    kd_z: float = 2.5  # calibrated with kp_z: 1/s, damping ratio 0.9
    ki_z: float = 1.0  # chosen: 1/s^3, removes the hover-thrust error
    integral_limit: float = 0.5  # m s, anti-windup bound per axis
    max_tilt: float = 0.5  # rad, limit on the tilt of F_des (keeps the 1.6 thrust-to-weight usable)
    k_R_xy: float = 250.0  # chosen: 1/s^2, attitude natural frequency 16 rad/s (< motor 1/tau = 50 rad/s)
    k_w_xy: float = 25.0  # chosen: 1/s, damping ratio 0.8
    k_R_z: float = 60.0  # chosen: 1/s^2, yaw is weakly actuated (c = 6 mm)
    k_w_z: float = 12.0  # chosen: 1/s
    min_thrust_ratio: float = 0.1  # of the weight, collective floor in flight
    max_thrust_ratio: float = 1.5  # of the weight, below the 1.63 motor limit

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"QuadGains.{f.name} must be a finite non-negative number, got {v!r}")
        if not 0 < self.max_tilt < math.pi / 2:
            raise ValueError(f"max_tilt must be in (0, pi/2), got {self.max_tilt!r}")


def allocation_matrix(params: QuadParams) -> np.ndarray:
    """(4, 4) map from motor thrusts to (T, M_x, M_y, M_z) in the quad body frame.

    ``M = sum_i l_i x f_i e_3 + delta_i c f_i e_3`` from the rotor positions of :class:`QuadParams`
    (the vertical offset of the modules does not enter).
    """
    r = params.rotor_positions
    return np.stack([np.ones(4), r[:, 1], -r[:, 0], params.rotor_dirs * params.torque_coeff])


def quad_mixer(params: QuadParams, thrust, torque) -> np.ndarray:
    """Motor thrusts (N, 4), N, realising collective ``thrust`` (N,) N and body ``torque`` (N, 3) N m.

    Exact inverse of :func:`allocation_matrix` (no saturation: the motor model clips).
    """
    thrust = np.asarray(thrust, dtype=float).reshape(-1)
    torque = np.asarray(torque, dtype=float).reshape(thrust.shape[0], 3)
    wrench = np.concatenate([thrust[:, None], torque], axis=1)
    return mix_wrench(wrench, mixer_inverse(params))


def mix_wrench(wrench: np.ndarray, inverse: np.ndarray) -> np.ndarray:
    """``wrench @ inverse.T`` (rows (T, M_x, M_y, M_z) -> motor thrusts) as elementwise products
    summed left to right (:func:`~splitflyer_env.libm.matmul_in_order`): the same floats on every CPU
    (a matmul runs BLAS kernels chosen per CPU)."""
    return libm.matmul_in_order(wrench, inverse.T)


_MIXER_CACHE: dict[QuadParams, np.ndarray] = {}


def mixer_inverse(params: QuadParams) -> np.ndarray:
    """The inverse of :func:`allocation_matrix` (read-only, cached per params), by Gauss-Jordan
    elimination in plain floats (:func:`~splitflyer_env.libm.inverse_in_order`): the same floats on every CPU.
    ``np.linalg.inv`` runs LAPACK on OpenBLAS kernels picked per CPU, and their roundings differ:
    numpy's OpenBLAS gave this matrix's inverse 1 ulp apart with its Haswell and SkylakeX kernels,
    which moved the paper quadcopter flight by ~1e-14 m (tests/test_estimator.py)."""
    inv = _MIXER_CACHE.get(params)
    if inv is None:
        inv = libm.inverse_in_order(allocation_matrix(params))
        inv.setflags(write=False)
        _MIXER_CACHE[params] = inv
    return inv


def board_attitudes(meas: Measurement, attitude_source: str, n_boards: int) -> np.ndarray | None:
    """The boards' own attitude estimates ``meas.attitude_boards`` (N, n_boards, 3, 3) for
    ``attitude_source="onboard"``, None for ``"mocap"``; a clear error if the rig gave none."""
    if attitude_source == "mocap":
        return None
    att = meas.attitude_boards
    if att is None:
        raise ValueError("attitude_source='onboard' needs the boards' attitude estimates: build the FlightRig "
                         "with attitude_source='onboard'")
    att = np.asarray(att, dtype=float)
    if att.ndim != 4 or att.shape[1:] != (n_boards, 3, 3):
        raise ValueError(f"meas.attitude_boards must be (N, {n_boards}, 3, 3), got {att.shape}")
    return att


def board_estimates(meas: Measurement, k: int, rot: np.ndarray) -> dict:
    """Board k's own estimates of ``meas`` for a module view in its module frame (``rot``: module
    body -> quad body): ``attitude_boards`` (N, 1, 3, 3) and ``accel`` (N, 1, 3), as the view's
    gyro is sliced; {} when the rig gave none (``attitude_source="mocap"``)."""
    out = {}
    if meas.attitude_boards is not None:
        out["attitude_boards"] = meas.attitude_boards[:, k : k + 1] @ rot
    if meas.accel is not None:
        out["accel"] = meas.accel[:, k : k + 1] @ rot
    return out


def _vee_skew(M: np.ndarray) -> np.ndarray:
    """vee of the skew part: (N, 3, 3) -> (N, 3)."""
    return np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], axis=1) * 0.5


def _exp_so3(w: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation matrices (N, 3, 3) of rotation vectors (N, 3)."""
    th = np.linalg.norm(w, axis=1)
    k = w / np.maximum(th, 1e-12)[:, None]
    K = np.zeros((w.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = (v[:, None, None] for v in libm.sincos(th))
    return np.eye(3) + s * K + (1 - c) * (K @ K)


class QuadController:
    """Full (centralised) Mellinger-style law for N quadcopter worlds.

    Use: at each ground-station tick ``update(meas, p_d, v_d, a_d, yaw_d)``; at each on-board
    tick ``motors(gyro)`` (N, 4) or ``thrust_torque(gyro)`` -> (T (N,), M (N, 3)), where ``gyro``
    (N, 3) is the board's rate gyro in the quad body frame. ``onboard_dt`` is the on-board period
    used to propagate the attitude estimate.
    """

    def __init__(
        self,
        params: QuadParams | None = None,
        num_worlds: int = 1,
        gains: QuadGains | None = None,
        control_hz: float = 100.0,
        onboard_hz: float = 200.0,
    ):
        params = params if params is not None else QuadParams()
        if not isinstance(params, QuadParams):
            raise ValueError(f"QuadController flies a QuadParams vehicle, got {type(params).__name__}")
        if not isinstance(num_worlds, (int, np.integer)) or num_worlds < 1:
            raise ValueError(f"num_worlds must be a positive integer, got {num_worlds!r}")
        self.params = params
        self.num_worlds = n = int(num_worlds)
        self.gains = gains if gains is not None else QuadGains()
        self.dt = 1.0 / float(control_hz)
        self.onboard_dt = 1.0 / float(onboard_hz)
        g = self.gains
        self._kp = np.array([g.kp_xy, g.kp_xy, g.kp_z])
        self._kd = np.array([g.kd_xy, g.kd_xy, g.kd_z])
        self._ki = np.array([g.ki_xy, g.ki_xy, g.ki_z])
        J = params.inertia_matrix
        self._J = J
        self._kR = np.array([g.k_R_xy, g.k_R_xy, g.k_R_z])
        self._kw = np.array([g.k_w_xy, g.k_w_xy, g.k_w_z])
        self.integral = np.zeros((n, 3))
        self.force_d = np.zeros((n, 3))
        self.force_d[:, 2] = params.weight
        self.R_d = np.tile(np.eye(3), (n, 1, 1))
        self.R_est = np.tile(np.eye(3), (n, 1, 1))
        self.e_R = np.zeros((n, 3))

    def reset(self, worlds=None) -> None:
        idx = world_index(worlds, self.num_worlds)
        self.integral[idx] = 0.0
        self.force_d[idx] = 0.0
        self.force_d[idx, 2] = self.params.weight
        self.R_d[idx] = np.eye(3)
        self.R_est[idx] = np.eye(3)
        self.e_R[idx] = 0.0

    # ----------------------------------------------------------------- ground station (100 Hz)
    def update(self, meas: Measurement, p_d, v_d, a_d, yaw_d=0.0, worlds=None, attitude=None) -> None:
        """Position loop: desired force and attitude; resets the attitude estimate to mocap.

        With ``worlds`` only those worlds are updated; ``meas`` and the references then have one
        row per listed world (as :meth:`FlightRig.measure` with ``worlds`` returns them).
        ``attitude`` (N, 3, 3): the board's own attitude estimate (quad frame, body -> world,
        e.g. ``meas.attitude_boards[:, k]`` of a rig with ``attitude_source="onboard"``) to reset
        the estimate to instead of the mocap ``meas.rotation`` (the paper's quadcopter received
        only position and yaw from mocap); None: mocap.
        """
        idx = slice(None) if worlds is None else world_index(worlds, self.num_worlds)
        n = self.num_worlds if worlds is None else len(idx)
        p = batch("meas.position", meas.position, (3,), n)
        v = batch("meas.velocity", meas.velocity, (3,), n)
        R = batch("meas.rotation", meas.rotation, (3, 3), n) if attitude is None else batch("attitude", attitude, (3, 3), n)
        p_d = batch("p_d", p_d, (3,), n, broadcast=True)
        v_d = batch("v_d", v_d, (3,), n, broadcast=True)
        a_d = batch("a_d", a_d, (3,), n, broadcast=True)
        yaw_d = batch("yaw_d", np.broadcast_to(np.asarray(yaw_d, dtype=float), (n,)), (), n)
        g = self.gains
        m, grav = self.params.mass, self.params.gravity
        e_p = p - p_d
        integral = np.clip(self.integral[idx] + e_p * self.dt, -g.integral_limit, g.integral_limit)
        self.integral[idx] = integral
        F = m * (a_d - self._kd * (v - v_d) - self._kp * e_p - self._ki * integral)
        F[:, 2] += m * grav
        # tilt limit of F_des, then collective limits
        w = self.params.weight
        F[:, 2] = np.clip(F[:, 2], g.min_thrust_ratio * w, g.max_thrust_ratio * w)
        h = np.linalg.norm(F[:, :2], axis=1)
        h_max = F[:, 2] * math.tan(g.max_tilt)
        F[:, :2] *= np.minimum(1.0, h_max / np.maximum(h, 1e-12))[:, None]
        self.force_d[idx] = F
        z_d = F / np.linalg.norm(F, axis=1, keepdims=True)
        s_yaw, c_yaw = libm.sincos(yaw_d)
        x_c = np.stack([c_yaw, s_yaw, np.zeros(n)], axis=1)
        y_d = np.cross(z_d, x_c)
        y_d /= np.linalg.norm(y_d, axis=1, keepdims=True)
        x_d = np.cross(y_d, z_d)
        self.R_d[idx] = np.stack([x_d, y_d, z_d], axis=2)
        self.R_est[idx] = R

    # ----------------------------------------------------------------- on board (200 Hz)
    def thrust_torque(self, gyro) -> tuple[np.ndarray, np.ndarray]:
        """Propagate the attitude estimate by one on-board period; (T (N,) N, M (N, 3) N m)."""
        n = self.num_worlds
        omega = batch("gyro", gyro, (3,), n)
        self.R_est = self.R_est @ _exp_so3(omega * self.onboard_dt)
        R, Rd = self.R_est, self.R_d
        e_R = _vee_skew(np.einsum("nji,njk->nik", Rd, R) - np.einsum("nji,njk->nik", R, Rd))
        self.e_R = e_R
        acc = -(self._kR * e_R + self._kw * omega)
        L = omega @ self._J.T
        M = acc @ self._J.T + np.cross(omega, L)
        T = np.einsum("ni,ni->n", self.force_d, R[:, :, 2])
        w = self.params.weight
        T = np.clip(T, self.gains.min_thrust_ratio * w, self.gains.max_thrust_ratio * w)
        return T, M

    def motors(self, gyro) -> np.ndarray:
        """Four motor thrust commands (N, 4), N, for this on-board tick."""
        T, M = self.thrust_torque(gyro)
        return quad_mixer(self.params, T, M)


class DecentralizedQuadController:
    """The paper's deployment: one :class:`QuadController` per module, no communication.

    ``update(meas, ...)`` gives both modules the same ground-station feedback (mocap); ``motors
    (gyro)`` with ``gyro`` (N, 2, 3) -- board k's gyro -- returns (N, 4) where motors 0, 1 come
    from module 0's law on its own gyro and motors 2, 3 from module 1's. With
    ``attitude_source="onboard"`` module k's attitude is board k's own estimate
    (``meas.attitude_boards[:, k]``, from a rig with the same option) instead of the mocap rotation.
    """

    def __init__(self, params: QuadParams | None = None, num_worlds: int = 1, gains: QuadGains | None = None,
                 control_hz: float = 100.0, onboard_hz: float = 200.0, attitude_source: str = "mocap"):
        if attitude_source not in ATTITUDE_SOURCES:
            raise ValueError(f"attitude_source must be one of {ATTITUDE_SOURCES}, got {attitude_source!r}")
        self.attitude_source = attitude_source
        self.modules = tuple(QuadController(params, num_worlds, gains, control_hz, onboard_hz) for _ in range(2))
        self.params = self.modules[0].params
        self.num_worlds = self.modules[0].num_worlds

    def reset(self, worlds=None) -> None:
        for m in self.modules:
            m.reset(worlds)

    def update(self, meas: Measurement, p_d, v_d, a_d, yaw_d=0.0, worlds=None) -> None:
        att = board_attitudes(meas, self.attitude_source, 2)
        for k, m in enumerate(self.modules):
            m.update(meas, p_d, v_d, a_d, yaw_d, worlds, attitude=None if att is None else att[:, k])

    def motors(self, gyro) -> np.ndarray:
        gyro = np.asarray(gyro, dtype=float)
        n = self.num_worlds
        if gyro.shape != (n, 2, 3):
            raise ValueError(f"gyro must have shape ({n}, 2, 3) (one gyro per module board), got {gyro.shape}")
        out = np.empty((n, 4))
        for k, m in enumerate(self.modules):
            out[:, MODULE_MOTORS[k]] = m.motors(gyro[:, k])[:, MODULE_MOTORS[k]]
        return out

    def onboard_law(self, gyro, psi) -> np.ndarray:
        """The rig's ``step_onboard`` callback."""
        return self.motors(gyro)


__all__ = [
    "QuadGains",
    "QuadController",
    "DecentralizedQuadController",
    "quad_mixer",
    "mixer_inverse",
    "mix_wrench",
    "allocation_matrix",
    "MODULE_MOTORS",
    "board_attitudes",
]
