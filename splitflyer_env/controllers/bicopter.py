"""The paper's bicopter flight controller (section "Flight control" + "Practical considerations").

Ground station, at the control rate (100 Hz), for N batched worlds of one module type (delta):

1. position PID (paper, Eq. Positioncontrol2), mass-normalised gains::

       sum_i f_i [xi_y,d, -xi_x,d, 1]^T = m (a_d - K_p,d v~ - K_p,p p~ - K_p,i int p~ + g e_3)

   so the total thrust is the z component and xi_d = (-F_y, F_x) / F_z, with |xi_d| saturated at
   ``xi_d_max`` = 0.12 rad ("Modification to the position controller");
2. low-pass filter on the measured xi in the feedback loop ("Modification to the attitude
   controller", Fig. block_diag);
3. attitude law (Eq. AttitudeController) with the bang-bang-with-deadzone error::

       xi~ = xi_f - xi_d,   xi~' = 0 if |xi~| < xi~dagger else xi~dagger xi~ / |xi~|
       tau_bar_p,d = -delta K_tau,p [[0, 1], [-1, 0]] xi~' - K_tau,d d(xi~)/dt

   (``K_tau,d = 0`` as in the paper's experiments, supported).

The flight board then generates the motor thrusts at 200 Hz from its fused yaw psi (paper,
Eq. LowLevelLaw) -- that is :meth:`splitflyer_env.rig.FlightRig.step_thrust_torque`.

All controller state (integrator, filter, last setpoints) lives here, batched over worlds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ..params import BicopterParams
from ..rig import Measurement
from ._checks import batch, world_index

_J = np.array([[0.0, 1.0], [-1.0, 0.0]])  # the paper's [[0, 1], [-1, 0]]


@dataclass(frozen=True)
class BicopterGains:
    """Gains and constants of the bicopter controller (SI units; position gains per unit mass).

    The paper gives the structure and ``xi_d_max``, ``torque_deadzone``, ``K_tau_d = 0``; the
    other values are calibrated in simulation (see ``baselines/reports``) and say so.
    """

    # position PID, horizontal (x, y) and vertical (z), per unit mass (m/s^2 per m, per m/s, per m s)
    kp_xy: float = 0.5  # calibrated (grid, report): 1/s^2; with kd_xy, the paper's h-RMS / 68 % / 1 s / 1/3 Hz
    kd_xy: float = 2.5  # calibrated: 1/s; derivative-heavy (kd w >> kp): the ~1 s attitude lag needs phase lead
    ki_xy: float = 0.1  # chosen: 1/s^3; slow trim only (more integral costs phase the slow attitude lacks)
    kp_z: float = 2.0  # calibrated on the quadcopter's vertical RMS (7.6 cm), same vertical loop for both vehicles
    kd_z: float = 2.5  # calibrated with kp_z: 1/s, damping ratio 0.9
    ki_z: float = 1.0  # chosen: 1/s^3; removes the hover-thrust error (rotor drag, ground effect)
    integral_limit: float = 0.5  # m s; anti-windup bound on each axis of the position integral
    xi_d_max: float = 0.12  # rad, paper "Modification to the position controller"
    # attitude controller (paper Eq. AttitudeController, with the bang-bang/deadzone error)
    k_tau_p: float = 0.04  # calibrated (grid, report): N m/rad; torque when active 1.4 mN m (motor limit ~13 mN m)
    k_tau_d: float = 0.0  # N m s/rad; paper "Modification to the attitude controller": omitted in experiments
    torque_deadzone: float = 0.035  # rad, paper: xi~dagger = 0.035
    xi_filter_hz: float = 0.5  # calibrated: Hz, first-order low-pass on measured xi (paper gives no cut-off); 1/22 at the 11-Hz nutation
    # thrust limits of the collective command, as fractions of the module weight
    min_thrust_ratio: float = 0.2  # keeps the torque generation meaningful in free fall
    max_thrust_ratio: float = 1.6  # below the 2 x max_thrust = 1.73 m g motor limit

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"BicopterGains.{f.name} must be a finite non-negative number, got {v!r}")
        if self.xi_d_max <= 0 or self.xi_filter_hz <= 0:
            raise ValueError("xi_d_max and xi_filter_hz must be positive")
        if self.min_thrust_ratio >= self.max_thrust_ratio:
            raise ValueError("min_thrust_ratio must be below max_thrust_ratio")


def bang_bang_deadzone(xi_tilde: np.ndarray, deadzone: float) -> tuple[np.ndarray, np.ndarray]:
    """Paper's modified error: 0 inside ``|xi~| < deadzone``, else ``deadzone * xi~/|xi~|``.

    Returns the modified error (N, 2) and whether it is non-zero (torque active) (N,).
    """
    mag = np.linalg.norm(xi_tilde, axis=-1)
    active = mag >= deadzone
    scale = np.where(active, deadzone / np.maximum(mag, 1e-300), 0.0)
    return xi_tilde * scale[..., None], active


class BicopterController:
    """The paper's ground-station bicopter law for N worlds of one module type.

    Args:
        params: the module flown (its ``spin_dir`` is the controller's delta).
        num_worlds: N.
        gains: :class:`BicopterGains` (defaults: the calibrated baseline).
        control_hz: rate at which ``__call__`` runs (paper: 100 Hz).
        spin_check_rate: rad/s; a measured yaw rate beyond this in the direction opposite to delta
            means this controller is flying the wrong module and raises ``ValueError``.

    ``__call__(meas, p_d, v_d, a_d) -> (total_thrust (N,) N, tau_d (N, 2) N m)``; afterwards
    ``xi_d``, ``xi_filtered``, ``xi_tilde``, ``torque_active`` hold this tick's values.
    """

    def __init__(
        self,
        params: BicopterParams,
        num_worlds: int = 1,
        gains: BicopterGains | None = None,
        control_hz: float = 100.0,
        spin_check_rate: float = 8.7,
    ):
        if not isinstance(params, BicopterParams):
            raise ValueError(f"BicopterController flies a BicopterParams module, got {type(params).__name__}")
        if not isinstance(num_worlds, (int, np.integer)) or num_worlds < 1:
            raise ValueError(f"num_worlds must be a positive integer, got {num_worlds!r}")
        if not (math.isfinite(control_hz) and control_hz > 0):
            raise ValueError(f"control_hz must be positive, got {control_hz!r}")
        self.params = params
        self.delta = params.spin_dir
        self.num_worlds = int(num_worlds)
        self.gains = gains if gains is not None else BicopterGains()
        self.control_hz = float(control_hz)
        self.dt = 1.0 / self.control_hz
        self.spin_check_rate = float(spin_check_rate)
        g = self.gains
        self._kp = np.array([g.kp_xy, g.kp_xy, g.kp_z])
        self._kd = np.array([g.kd_xy, g.kd_xy, g.kd_z])
        self._ki = np.array([g.ki_xy, g.ki_xy, g.ki_z])
        self._alpha = 1.0 - math.exp(-2 * math.pi * g.xi_filter_hz * self.dt)
        n = self.num_worlds
        self.integral = np.zeros((n, 3))
        self.xi_filtered = np.zeros((n, 2))
        self.xi_d = np.zeros((n, 2))
        self.xi_tilde = np.zeros((n, 2))
        self.torque_active = np.zeros(n, dtype=bool)
        self.total_thrust = np.zeros(n)
        self.tau_d = np.zeros((n, 2))
        self._prev_xi_tilde = np.zeros((n, 2))
        self._fresh = np.ones(n, dtype=bool)

    def reset(self, worlds=None) -> None:
        """Clear the integrator, the filter and the last outputs of the selected worlds."""
        idx = world_index(worlds, self.num_worlds)
        for arr in (self.integral, self.xi_filtered, self.xi_d, self.xi_tilde, self.tau_d, self._prev_xi_tilde):
            arr[idx] = 0.0
        self.total_thrust[idx] = 0.0
        self.torque_active[idx] = False
        self._fresh[idx] = True

    def check_module(self, params: BicopterParams) -> None:
        """Raise ``ValueError`` unless ``params`` is the module type this controller was built for."""
        if not isinstance(params, BicopterParams):
            raise ValueError(f"BicopterController flies a bicopter, not {type(params).__name__}")
        if params.spin_dir != self.delta:
            raise ValueError(
                f"this BicopterController is configured for {self.params.name} (delta={self.delta:+d}), "
                f"asked to fly {params.name} (delta={params.spin_dir:+d})"
            )

    # ------------------------------------------------------------------ the law
    def position_law(self, p, v, p_d, v_d, a_d, idx=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """Eq. Positioncontrol2: total thrust and saturated xi_d (N, 2) of the worlds ``idx``;
        updates their integrator."""
        g = self.gains
        m, grav = self.params.mass, self.params.gravity
        p_err = p - p_d
        integral = np.clip(self.integral[idx] + p_err * self.dt, -g.integral_limit, g.integral_limit)
        self.integral[idx] = integral
        acc = a_d - self._kd * (v - v_d) - self._kp * p_err - self._ki * integral
        force = m * acc
        force[:, 2] += m * grav
        w = self.params.weight
        thrust = np.clip(force[:, 2], g.min_thrust_ratio * w, g.max_thrust_ratio * w)
        xi_d = np.stack([-force[:, 1], force[:, 0]], axis=1) / thrust[:, None]
        mag = np.linalg.norm(xi_d, axis=1)
        xi_d *= np.minimum(1.0, g.xi_d_max / np.maximum(mag, 1e-300))[:, None]
        return thrust, xi_d

    def attitude_law(self, xi, idx=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """Low-pass filter + Eq. AttitudeController with the bang-bang/deadzone error.

        Uses ``self.xi_d`` (set by :meth:`position_law`) of the worlds ``idx``. Returns tau_d
        (N, 2), N m (inertial x_w, y_w components) and whether the torque is active (N,).
        """
        g = self.gains
        fresh = self._fresh[idx]
        xi_f = self.xi_filtered[idx]
        if np.any(fresh):
            xi_f[fresh] = xi[fresh]  # start the filter at the first measurement
        xi_f += self._alpha * (xi - xi_f)
        self.xi_filtered[idx] = xi_f
        xi_tilde = xi_f - self.xi_d[idx]
        prev = self._prev_xi_tilde[idx]
        if np.any(fresh):
            prev[fresh] = xi_tilde[fresh]
        xi_tilde_mod, active = bang_bang_deadzone(xi_tilde, g.torque_deadzone)
        tau = -self.delta * g.k_tau_p * xi_tilde_mod @ _J.T
        if g.k_tau_d > 0:
            tau -= g.k_tau_d * (xi_tilde - prev) / self.dt
        self._prev_xi_tilde[idx] = xi_tilde
        self.xi_tilde[idx] = xi_tilde
        return tau, active

    def __call__(self, meas: Measurement, p_d, v_d, a_d, worlds=None) -> tuple[np.ndarray, np.ndarray]:
        """One ground-station tick: (total_thrust (N,) N, tau_d (N, 2) N m).

        With ``worlds`` only those worlds tick; ``meas``, the references and the outputs then have
        one row per listed world (as :meth:`FlightRig.measure` with ``worlds`` returns them).
        """
        idx = slice(None) if worlds is None else world_index(worlds, self.num_worlds)
        n = self.num_worlds if worlds is None else len(idx)
        p = batch("meas.position", meas.position, (3,), n)
        v = batch("meas.velocity", meas.velocity, (3,), n)
        xi = batch("meas.xi", meas.xi, (2,), n)
        gyro = np.asarray(meas.gyro, dtype=float)
        if gyro.ndim != 3 or gyro.shape[0] != n or gyro.shape[2] != 3:
            raise ValueError(f"meas.gyro must have shape ({n}, n_imu, 3), got {gyro.shape}")
        gyro = batch("meas.gyro", gyro[:, 0], (3,), n)
        wrong = self.delta * gyro[:, 2] < -self.spin_check_rate
        if np.any(wrong):
            w = int(np.flatnonzero(wrong)[0])
            raise ValueError(
                f"this BicopterController is configured for {self.params.name} (delta={self.delta:+d}) but world {w} "
                f"spins at {gyro[w, 2]:+.1f} rad/s, i.e. the other module (delta={-self.delta:+d})"
            )
        p_d = batch("p_d", p_d, (3,), n, broadcast=True)
        v_d = batch("v_d", v_d, (3,), n, broadcast=True)
        a_d = batch("a_d", a_d, (3,), n, broadcast=True)
        thrust, self.xi_d[idx] = self.position_law(p, v, p_d, v_d, a_d, idx)
        tau, active = self.attitude_law(xi, idx)
        self._fresh[idx] = False
        self.total_thrust[idx], self.tau_d[idx], self.torque_active[idx] = thrust, tau, active
        return thrust.copy(), tau.copy()


__all__ = ["BicopterGains", "BicopterController", "bang_bang_deadzone"]
