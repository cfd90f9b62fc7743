"""The flight rig: physics + sensors + on-board loop timing, shared by controllers' scenarios and envs.

One :class:`FlightRig` holds N worlds of one vehicle and runs the paper's timing:

* the ground station (control rate, default 100 Hz) calls :meth:`FlightRig.measure` and then one
  of the ``step_*`` methods, which advance one control period;
* inside it, the on-board loop (default 200 Hz) samples the gyro, propagates the fused yaw
  estimate psi and (for a bicopter torque command) regenerates the motor thrusts from psi
  (paper, Eq. LowLevelLaw);
* the physics runs at ``physics_hz`` with the motor command held between on-board ticks.

Mocap samples are taken at the control rate (the paper's 100 Hz), delayed and noisy; velocity is
estimated on the ground station by differencing mocap positions through a first-order low-pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .controllers.torque_generation import bicopter_motor_thrusts
from .params import BicopterParams, QuadParams, RateConfig
from .sensors import Gyro, MocapSensor, SensorParams, YawEstimator, xi_from_rotation, yaw_from_rotation
from .sim import Simulator, quat_to_rot


@dataclass
class Measurement:
    """What the ground station and the flight board know at a control tick (batched, SI).

    position, velocity: (N, 3) mocap position (delayed, noisy) and its filtered finite-difference
    velocity; rotation: (N, 3, 3) mocap attitude; xi: (N, 2) reduced attitude from mocap;
    gyro: (N, n_imu, 3) latest gyro sample of each flight board (body frame of the vehicle);
    psi: (N,) fused yaw estimate of the (first) flight board.
    """

    position: np.ndarray
    velocity: np.ndarray
    rotation: np.ndarray
    xi: np.ndarray
    gyro: np.ndarray
    psi: np.ndarray


class FlightRig:
    """N worlds of a bicopter or the quadcopter with sensors and the paper's loop rates.

    Args:
        params: :class:`BicopterParams` or :class:`QuadParams`.
        num_worlds: N.
        rates: :class:`RateConfig` (physics / control / on-board Hz).
        sensors: :class:`SensorParams`.
        rng: ``numpy.random.Generator`` for all sensor noise (seed it for repeatable runs).
        velocity_cutoff_hz: cut-off of the low-pass on the mocap finite-difference velocity.
        **sim_kwargs: passed to :class:`Simulator` (ground, ground_effect, contact, ...).
    """

    def __init__(
        self,
        params: BicopterParams | QuadParams,
        num_worlds: int = 1,
        rates: RateConfig | None = None,
        sensors: SensorParams | None = None,
        rng: np.random.Generator | None = None,
        velocity_cutoff_hz: float = 15.0,  # keeps the 1/3 Hz flight dynamics, cuts mocap-difference noise
        **sim_kwargs,
    ):
        self.rates = rates if rates is not None else RateConfig()
        self.sensor_params = sensors if sensors is not None else SensorParams()
        self.rng = rng if rng is not None else np.random.default_rng()
        self.params = params
        self.is_quad = isinstance(params, QuadParams)
        self.sim = Simulator(params, num_worlds, physics_hz=self.rates.physics_hz, **sim_kwargs)
        self.num_worlds = num_worlds
        self.n_imu = 2 if self.is_quad else 1  # quad: each module's board has its own gyro
        self.mocap = MocapSensor(num_worlds, self.sensor_params, self.rng)
        self.gyros = [Gyro(num_worlds, self.sensor_params, self.rng) for _ in range(self.n_imu)]
        self.yaw = YawEstimator(num_worlds, self.sensor_params, self.rates.onboard_per_control)
        dt_c = 1.0 / self.rates.control_hz
        self._vel_alpha = 1.0 - math.exp(-2 * math.pi * velocity_cutoff_hz * dt_c)
        self._last_pos = np.zeros((num_worlds, 3))
        self._vel = np.zeros((num_worlds, 3))
        self._gyro = np.zeros((num_worlds, self.n_imu, 3))
        self._fresh = np.ones(num_worlds, dtype=bool)
        self.arm_length = params.arm_length

    # ----------------------------------------------------------------- setup
    def reset(self, worlds=None, **state) -> None:
        """Reset the selected worlds' physics (kwargs of :meth:`Simulator.reset`) and sensors."""
        self.sim.reset(worlds, **state)
        idx = self.sim._index(worlds)
        self.mocap.reset(idx)
        for g in self.gyros:
            g.reset(idx)
        self.yaw.reset(yaw_from_rotation(quat_to_rot(self.sim.quaternion[idx])), idx)
        self._fresh[idx] = True
        self._vel[idx] = 0.0
        self._gyro[idx] = 0.0

    # ----------------------------------------------------------------- sensing
    def measure(self) -> Measurement:
        """Take the mocap sample of this control tick and return what the controllers know."""
        R = quat_to_rot(self.sim.quaternion)
        pos, rot = self.mocap.measure(self.sim.position, R)
        if np.any(self._fresh):
            self._last_pos[self._fresh] = pos[self._fresh]
            self._fresh[:] = False
        dt_c = 1.0 / self.rates.control_hz
        self._vel += self._vel_alpha * ((pos - self._last_pos) / dt_c - self._vel)
        self._last_pos = pos
        psi = self.yaw.correct(yaw_from_rotation(rot))
        return Measurement(pos, self._vel.copy(), rot, xi_from_rotation(rot), self._gyro.copy(), psi.copy())

    def _onboard_tick(self) -> None:
        """Sample the gyros and propagate psi by one on-board period."""
        rates = self.sim.body_rates
        for k, g in enumerate(self.gyros):
            self._gyro[:, k] = g.measure(rates)
        self.yaw.propagate(self._gyro[:, 0, 2], 1.0 / self.rates.onboard_hz)

    # ----------------------------------------------------------------- actuation
    def step_motors(self, motor_cmd) -> None:
        """Hold per-motor thrust commands (N, n_rotors), N, for one control period."""
        self.step_onboard(lambda gyro, psi: motor_cmd)

    def step_onboard(self, onboard_law) -> None:
        """Advance one control period, calling ``onboard_law(gyro, psi)`` at every on-board tick.

        ``gyro`` is (N, n_imu, 3), ``psi`` (N,); the law returns motor thrust commands
        (N, n_rotors), held until the next tick. This is where an on-board attitude loop runs.
        """
        n = self.rates.substeps_per_onboard
        for _ in range(self.rates.onboard_per_control):
            self._onboard_tick()
            self.sim.step(onboard_law(self._gyro, self.yaw.psi), n)

    def step_thrust_torque(self, total_thrust, tau_d) -> None:
        """Bicopter: collective thrust (N,) and inertial horizontal torque (N, 2) for one period.

        The flight board regenerates the motor thrusts at every on-board tick from its current
        psi estimate (paper, Eq. LowLevelLaw).
        """
        if self.is_quad:
            raise ValueError("step_thrust_torque is the bicopter interface; the quadcopter uses step_onboard/step_motors")
        self.step_onboard(lambda gyro, psi: bicopter_motor_thrusts(total_thrust, tau_d, psi, self.arm_length))

    @property
    def psi(self) -> np.ndarray:
        return self.yaw.psi
