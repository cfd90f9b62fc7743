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

``attitude_source="onboard"`` adds each board's accelerometer and its own attitude estimator
(Crazyflie Mahony filter on its gyro + accelerometer, yaw corrected by the delayed mocap yaw;
:mod:`splitflyer_env.sensors`), run at every on-board tick; :meth:`FlightRig.measure` then also
returns every board's estimate (``Measurement.attitude_boards``), which the quadcopter law uses in
place of the mocap rotation (the paper's quadcopter received only position and yaw from mocap).
The default ``"mocap"`` runs none of it (trajectories bit-identical to before it existed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import dynamics, libm, onboard
from . import sensors as sensor_models
from .params import BicopterParams, QuadParams, RateConfig
from .sensors import SensorParams, yaw_from_rotation
from .sim import NonFiniteStateError, Simulator, quat_to_rot


@dataclass
class Measurement:
    """What the ground station and the flight board know at a control tick (batched, SI).

    position, velocity: (N, 3) mocap position (delayed, noisy) and its filtered finite-difference
    velocity; rotation: (N, 3, 3) mocap attitude; xi: (N, 2) reduced attitude from mocap;
    gyro: (N, n_imu, 3) latest gyro sample of each flight board (body frame of the vehicle);
    psi: (N,) fused yaw estimate of the first flight board; psi_boards: (N, n_imu) every board's
    own fused yaw estimate (of its module's x axis: board b reads body yaw + ``board_yaw[b]``).
    attitude_boards: (N, n_imu, 3, 3) every board's own attitude estimate of the vehicle body
    (body -> world, same frame as ``rotation``) and accel: (N, n_imu, 3) its latest accelerometer
    sample, m/s^2 (body frame); both only from a rig with ``attitude_source="onboard"``, else None.
    """

    position: np.ndarray
    velocity: np.ndarray
    rotation: np.ndarray
    xi: np.ndarray
    gyro: np.ndarray
    psi: np.ndarray
    psi_boards: np.ndarray | None = None
    attitude_boards: np.ndarray | None = None
    accel: np.ndarray | None = None


class FlightRig:
    """N worlds of a bicopter or the quadcopter with sensors and the paper's loop rates.

    Args:
        params: :class:`BicopterParams` or :class:`QuadParams`.
        num_worlds: N.
        rates: :class:`RateConfig` (physics / control / on-board Hz).
        sensors: :class:`SensorParams`.
        rng: ``numpy.random.Generator`` for all sensor noise (seed it for repeatable runs). Each
            control period draws the gyro noise of all its ticks, then each measure the mocap
            noise, both as one (N, ...) block.
        velocity_cutoff_hz: cut-off of the low-pass on the mocap finite-difference velocity.
        max_mocap_latency: longest mocap latency any world may be given later through
            :meth:`set_sensor_params` (sizes the delay line), s; default: that of ``sensors``.
        board_yaw: (n_imu,) fixed yaw of each flight board's module in the body frame, rad
            (quadcopter default: its modules' rotations; bicopter: 0). Each board fuses the yaw
            of its own module.
        attitude_source: ``"mocap"`` (default: no accelerometer or attitude estimator is run,
            bit-identical to before they existed) or ``"onboard"``: every board samples its
            accelerometer and runs its own attitude estimator at each on-board tick (module
            docstring), and measurements carry the estimates. Its accelerometer noise is drawn
            after the gyro noise of each period, its biases after the gyro biases at reset.
        board_position: (n_imu, 3) position of each board's IMU in the body frame, m, for the
            accelerometer's lever arm (quadcopter default: its modules' CoMs, documented choice:
            the Crazyflie board sits at the module's centre; bicopter: the CoM).
        **sim_kwargs: passed to :class:`Simulator` (ground, ground_effect, contact, physics, ...).
    """

    def __init__(
        self,
        params: BicopterParams | QuadParams,
        num_worlds: int = 1,
        rates: RateConfig | None = None,
        sensors: SensorParams | None = None,
        rng: np.random.Generator | None = None,
        velocity_cutoff_hz: float = 15.0,  # keeps the 1/3 Hz flight dynamics, cuts mocap-difference noise
        max_mocap_latency: float | None = None,
        board_yaw=None,
        attitude_source: str = "mocap",
        board_position=None,
        **sim_kwargs,
    ):
        self.rates = rates if rates is not None else RateConfig()
        self.sensor_params = sensors if sensors is not None else SensorParams()
        if not isinstance(self.rates, RateConfig):
            raise ValueError(f"rates must be a RateConfig, got {type(self.rates).__name__}")
        if not isinstance(self.sensor_params, SensorParams):
            raise ValueError(f"sensors must be a SensorParams, got {type(self.sensor_params).__name__}")
        if self.sensor_params.mocap_hz != self.rates.control_hz:
            raise ValueError(
                f"mocap is sampled once per control tick: mocap_hz={self.sensor_params.mocap_hz} must equal "
                f"control_hz={self.rates.control_hz}"
            )
        if attitude_source not in sensor_models.ATTITUDE_SOURCES:
            raise ValueError(f"attitude_source must be one of {sensor_models.ATTITUDE_SOURCES}, got {attitude_source!r}")
        self.attitude_source = attitude_source
        self._onboard_att = attitude_source == "onboard"
        self.rng = rng if rng is not None else np.random.default_rng()
        self.params = params
        self.is_quad = isinstance(params, QuadParams)
        valid = ("ground", "ground_effect", "contact", "platform_accel", "physics", "ground_effect_model")
        unknown = sorted(set(sim_kwargs) - set(valid))
        if unknown:
            raise ValueError(f"unknown FlightRig option(s) {unknown}; valid simulator options are {list(valid)}")
        self.sim = Simulator(params, num_worlds, physics_hz=self.rates.physics_hz, **sim_kwargs)
        self.num_worlds = n = int(num_worlds)
        self.n_imu = 2 if self.is_quad else 1  # quad: each module's board has its own gyro
        self.arm_length = float(params.arm_length)
        self.velocity_cutoff_hz = float(velocity_cutoff_hz)
        row = sensor_models.pack_sensor_params(
            self.sensor_params, self.rates.control_hz, self.rates.onboard_hz, self.velocity_cutoff_hz
        )
        self._sp = np.tile(row, (n, 1))
        max_lat = self.sensor_params.mocap_latency if max_mocap_latency is None else float(max_mocap_latency)
        if not (np.isfinite(max_lat) and self.sensor_params.mocap_latency <= max_lat <= sensor_models.MAX_MOCAP_LATENCY):
            raise ValueError(
                f"max_mocap_latency must be >= the sensors' mocap_latency ({self.sensor_params.mocap_latency} s) and "
                f"<= MAX_MOCAP_LATENCY={sensor_models.MAX_MOCAP_LATENCY} s, got {max_mocap_latency!r}"
            )
        self.max_delay = int(round(max_lat * self.sensor_params.mocap_hz))
        L = self.max_delay + 1
        self._pos_buf = np.zeros((L, n, 3))
        self._rot_buf = np.zeros((L, n, 9))
        self._psi_hist = np.zeros((L, n, self.n_imu))
        self._heads = np.zeros(n, dtype=np.int64)  # each world's delay-line slot
        self._all = np.arange(n, dtype=np.int64)
        self._fresh = np.ones(n, dtype=np.uint8)
        self._last_pos = np.zeros((n, 3))
        self._vel = np.zeros((n, 3))
        self._bias = np.zeros((n, self.n_imu, 3))
        self._gyro = np.zeros((n, self.n_imu, 3))
        self._psi = np.zeros((n, self.n_imu))
        if board_yaw is None:
            board_yaw = ([math.atan2(r[1, 0], r[0, 0]) for r in params.module_rotations] if self.is_quad else [0.0])
        self.board_yaw = np.array(board_yaw, dtype=float).reshape(-1)
        if self.board_yaw.shape != (self.n_imu,) or not np.all(np.isfinite(self.board_yaw)):
            raise ValueError(f"board_yaw must be {self.n_imu} finite angles, got {board_yaw!r}")
        self._board_yawed = bool(self.board_yaw.any())  # some board's psi must be wrapped at a reset
        self._ucmd = np.zeros((n, self.sim.num_rotors))
        self._u3 = np.zeros((n, 3))
        # on-board attitude estimation (allocated either way: the compiled period takes them)
        if board_position is None:
            board_position = np.stack(params.module_positions) if self.is_quad else np.zeros((1, 3))
        self.board_position = np.ascontiguousarray(np.array(board_position, dtype=float))
        if self.board_position.shape != (self.n_imu, 3) or not np.all(np.isfinite(self.board_position)):
            raise ValueError(f"board_position must be {self.n_imu} finite (x, y, z) positions, got {board_position!r}")
        self._acc_bias = np.zeros((n, self.n_imu, 3))
        self._accel = np.zeros((n, self.n_imu, 3))
        self._q_est = np.zeros((n, self.n_imu, 4))
        self._q_est[..., 0] = 1.0
        self._int_fb = np.zeros((n, self.n_imu, 3))
        self._v_prev = np.zeros((n, 3))
        self._w_prev = np.zeros((n, 3))
        self._yaw_hist = np.zeros((L, n, self.n_imu))
        self._est_fresh = np.ones(n, dtype=np.uint8)
        # per-step constants and scratch of the compiled calls (built once: at one world a step's
        # cost is call overhead). With per-world streams (``rng.streams()``, the envs' noise) the
        # kernels draw their own noise into these blocks, the floats of the blocks drawn here.
        self._parallel = n >= dynamics.PARALLEL_MIN_WORLDS
        self._alone = n < dynamics.SOA_MIN_LANES  # no block of the batch has lanes (onboard.control_period_alone)
        self._ticks = self.rates.onboard_per_control
        self._subs = self.rates.substeps_per_onboard
        self._est_on = np.uint8(self._onboard_att)
        self._per_world = hasattr(self.rng, "streams")
        self._no_streams = np.zeros(0, dtype=np.uint64)
        self._gnoise = np.zeros((n, self._ticks, self.n_imu, 3))
        self._anoise = np.zeros((n, self._ticks, self.n_imu, 3)) if self._onboard_att else self._gnoise
        self._mnoise = np.zeros((n, 6))
        # the measurement of every world that :meth:`_measure_all` overwrites in place
        self._meas = m = Measurement(np.zeros((n, 3)), self._vel, np.zeros((n, 3, 3)), np.zeros((n, 2)), self._gyro,
                                     np.zeros(n), self._psi)
        # the kernels' arguments where they draw their own noise, in their order (every array is
        # the rig's or the simulator's own, never rebound: a snapshot restores them in place)
        self._fast_period = self._fast_compiled = self._fast_measure = None
        if self._per_world:
            sim, streams = self.sim, self.rng.state
            est = (sim.active, self._est_on, self._anoise, self._acc_bias, self.board_position, self._v_prev,
                   self._w_prev, self._accel, self._q_est, self._int_fb, streams)
            self._fast_period = (sim.state, self._gnoise, self._ticks, self._subs, self._sp, self._bias, self._gyro,
                                 self._psi, self.arm_length, sim.world_params, sim._gp, sim.feet, sim._ext, sim._plat,
                                 sim._diag, sim._status, self._ucmd, *est)
            self._fast_compiled = (sim.state, self._gnoise, self._ticks, self._subs, self._sp, self._bias, self._gyro,
                                   self._psi, sim.world_params, sim._gp, sim.feet, sim._ext, sim._plat, sim._diag,
                                   sim._status, self._ucmd, *est)
            self._fast_measure = (sim.state, self._all, self._mnoise, self._sp, self._heads, self._pos_buf,
                                  self._rot_buf, self._psi_hist, self._psi, self.board_yaw, self._last_pos, self._vel,
                                  self._fresh, m.position, m.rotation, m.xi, streams, m.psi)

    # scratch (noise blocks, the in-place measurement) and the kernels' argument tuples (views of
    # the state, not copies): rewritten before every read or rebuilt with the rig, not state
    _STATE_CONSTANTS = ("_gnoise", "_anoise", "_mnoise", "_meas", "_no_streams", "_fast_period", "_fast_compiled",
                        "_fast_measure")

    def _streams(self):
        """The per-world stream states the kernels draw from, or None (draw the blocks here)."""
        return self.rng.streams() if self._per_world else None

    def _streams_of(self, idx):
        """The stream states from which the worlds ``idx`` being reset draw their rows (the
        per-world streams announced for exactly these worlds), or None (draw the blocks here)."""
        if not self._per_world:
            return None
        rows = self.rng._rows
        if rows.shape != np.shape(idx) or not np.array_equal(rows, idx):
            return None
        return self.rng.state

    # ----------------------------------------------------------------- setup
    def set_sensor_params(self, sensors: SensorParams, worlds=None) -> None:
        """Give the selected worlds other sensor noise / latency / range (domain randomisation).

        Takes effect at once; reset the worlds too if their delay changed mid-flight.
        """
        if not isinstance(sensors, SensorParams):
            raise ValueError(f"sensors must be a SensorParams, got {type(sensors).__name__}")
        if sensors.mocap_delay_samples > self.max_delay:
            raise ValueError(
                f"mocap_latency={sensors.mocap_latency} s exceeds this rig's delay line "
                f"({self.max_delay} samples); build the rig with a larger max_mocap_latency"
            )
        if sensors.mocap_hz != self.sensor_params.mocap_hz:
            raise ValueError(f"mocap_hz is fixed by the rig ({self.sensor_params.mocap_hz}), got {sensors.mocap_hz}")
        idx = self.sim._index(worlds)
        self._sp[idx] = sensor_models.pack_sensor_params(
            sensors, self.rates.control_hz, self.rates.onboard_hz, self.velocity_cutoff_hz
        )

    def set_params(self, params, worlds=None) -> None:
        """Give the selected worlds other physical parameters of the same vehicle type (domain
        randomisation); takes effect at the next step."""
        self.sim.set_params(params, worlds)

    @property
    def mass(self) -> np.ndarray:
        """(N,) each world's mass, kg (read-only view)."""
        return self.sim.mass

    @property
    def wind(self) -> np.ndarray:
        """(N, 3) world-frame wind velocity each world's rotors feel, m/s (a read-only copy; set it
        with :meth:`set_wind`)."""
        return self.sim.wind.copy()

    def set_wind(self, wind, worlds=None) -> None:
        """Set the wind velocity (m/s, world frame) of the selected worlds: ``wind`` (3,) for all
        of them or (k, 3) one row each; held until set again (the rotor drag reads the airspeed
        relative to it)."""
        if worlds is None:
            self.sim.wind[:] = wind
        else:
            self.sim.wind[self.sim._index(worlds)] = wind

    @property
    def external_force(self) -> np.ndarray:
        """(N, 3) external world-frame force on each body, N (a read-only copy; set it with
        :meth:`set_external_force` / :meth:`set_external_acceleration`)."""
        return self.sim.external_force.copy()

    def set_external_force(self, force, worlds=None) -> None:
        """Apply an external world-frame force (N) at the CoM of the selected worlds, (3,) or (k, 3),
        held until set again."""
        if worlds is None:
            self.sim.external_force[:] = force
        else:
            self.sim.external_force[self.sim._index(worlds)] = force

    def set_external_torque(self, torque, worlds=None) -> None:
        """Apply an external world-frame torque (N m) about the CoM of the selected worlds, (3,) or
        (k, 3), held until set again."""
        if worlds is None:
            self.sim.external_torque[:] = torque
        else:
            self.sim.external_torque[self.sim._index(worlds)] = torque

    def set_external_acceleration(self, accel, worlds=None) -> None:
        """:meth:`set_external_force` of ``mass * accel`` (m/s^2, (N, 3) or for ``worlds`` (k, 3)):
        an air-flow disturbance given as the acceleration it would give the body."""
        if worlds is None:
            np.multiply(self.sim.mass[:, None], accel, out=self.sim.external_force)
        else:
            idx = self.sim._index(worlds)
            self.sim.external_force[idx] = self.sim.mass[idx, None] * accel

    def _boards_yaw(self, yaw: np.ndarray) -> np.ndarray:
        """(k, n_boards) each board's yaw from the body's (k,): plus its mounting yaw, wrapped to
        (-pi, pi] where that is not 0 (a board yaw 0 adds exactly nothing and is left unwrapped)."""
        psi = yaw[:, None] + self.board_yaw[None, :]
        return np.where(self.board_yaw == 0.0, psi, libm.wrap_angle(psi)) if self._board_yawed else psi

    def reset(self, worlds=None, **state) -> None:
        """Reset the selected worlds' physics (kwargs of :meth:`Simulator.reset`) and sensors.

        Draws new gyro biases for them; their mocap delay line refills at the next measure.
        """
        self.sim.reset(worlds, **state)
        idx = self.sim._index(worlds)
        streams = self._streams_of(idx)
        if streams is not None and not self._onboard_att:
            # one compiled pass (the same floats as below; the yaw from the rotation it writes)
            rows = np.ascontiguousarray(idx, dtype=np.int64)
            k = rows.shape[0]
            rot = np.empty((k, 3, 3))  # (the yaw's two entries, strided as yaw_from_rotation reads them)
            sensor_models.reset_boards(rows, self.sim.state, self._sp, streams, np.empty((k, self.n_imu, 3)),
                                       self._bias, self._gyro, self._fresh, self._vel, rot)
            self._psi[idx] = self._boards_yaw(yaw_from_rotation(rot))
            return
        std = self._sp[idx, sensor_models.SP_BIAS_STD]
        self._bias[idx] = std[:, None, None] * self.rng.standard_normal((len(idx), self.n_imu, 3))
        self._psi[idx] = self._boards_yaw(yaw_from_rotation(quat_to_rot(self.sim.quaternion[idx])))
        self._fresh[idx] = 1
        self._vel[idx] = 0.0
        # the boards' first gyro sample (before any on-board tick): true rates + bias, clipped
        lim = self._sp[idx, sensor_models.SP_GYRO_RANGE][:, None, None]
        self._gyro[idx] = np.clip(self.sim.body_rates[idx][:, None, :] + self._bias[idx], -lim, lim)
        if self._onboard_att:
            self._reset_estimators(idx)

    def _reset_estimators(self, idx) -> None:
        """New accelerometer biases; each estimate starts at the true attitude (a board that has
        been running, converged), its integral at zero; the first accelerometer sample is that of
        a body without linear or angular acceleration."""
        std = self._sp[idx, sensor_models.SP_ACC_BIAS_STD]
        self._acc_bias[idx] = std[:, None, None] * self.rng.standard_normal((len(idx), self.n_imu, 3))
        q = self.sim.quaternion[idx]
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        self._q_est[idx] = q[:, None, :]
        self._int_fb[idx] = 0.0
        self._v_prev[idx] = self.sim.velocity[idx]
        w = self.sim.body_rates[idx]
        self._w_prev[idx] = w
        R = quat_to_rot(q)
        up = self.sim._gp[dynamics.GP_G] * R[:, 2, :]  # R^T (g e3)
        r = self.board_position[None]
        centripetal = np.cross(w[:, None, :], np.cross(w[:, None, :], r))
        lim = self._sp[idx, sensor_models.SP_ACC_RANGE][:, None, None]
        self._accel[idx] = np.clip(up[:, None, :] + centripetal + self._acc_bias[idx], -lim, lim)
        self._est_fresh[idx] = 1

    def set_attitude_estimate(self, quaternion, worlds=None) -> None:
        """Overwrite the boards' attitude estimates (``attitude_source="onboard"``), e.g. to start
        them wrong: ``quaternion`` (4,), (n_imu, 4) or (k, n_imu, 4) (w, x, y, z), normalised here;
        their integral feedback is zeroed and their yaw history refilled at the next measure."""
        if not self._onboard_att:
            raise ValueError("set_attitude_estimate needs a rig built with attitude_source='onboard'")
        idx = self.sim._index(worlds)
        q = np.asarray(quaternion, dtype=float)
        try:
            q = np.broadcast_to(q, (len(idx), self.n_imu, 4))
        except ValueError:
            raise ValueError(f"quaternion must be (4,), ({self.n_imu}, 4) or ({len(idx)}, {self.n_imu}, 4), "
                             f"got shape {q.shape}") from None
        norm = np.linalg.norm(q, axis=-1, keepdims=True)
        if not np.all(np.isfinite(q)) or np.any(norm == 0):
            raise ValueError(f"quaternion must be finite and non-zero, got {quaternion!r}")
        self._q_est[idx] = q / norm
        self._int_fb[idx] = 0.0
        self._est_fresh[idx] = 1

    # ----------------------------------------------------------------- sensing
    def measure(self, worlds=None) -> Measurement:
        """Take the mocap sample of this control tick and return what the controllers know.

        With ``worlds`` (indices or a mask) only those worlds are sampled (e.g. worlds just reset
        while the others are mid-step); the returned arrays then have one row per listed world,
        in order, and the noise block drawn is ``(len(worlds), 6)``.
        """
        idx = self._all if worlds is None else np.ascontiguousarray(self.sim._index(worlds), dtype=np.int64)
        k = idx.shape[0]
        noise = self._normals(None if worlds is None else idx, (6,))
        pos = np.empty((k, 3))
        rot = np.empty((k, 3, 3))
        xi = np.empty((k, 2))
        psi0 = np.empty(k)
        sensor_models.mocap_measure(
            self.sim.state, idx, noise, self._sp, self._heads, self._pos_buf, self._rot_buf, self._psi_hist,
            self._psi, self.board_yaw, self._last_pos, self._vel, self._fresh, pos, rot, xi, self._no_streams, psi0,
        )
        att = acc = None
        if self._onboard_att:
            fresh = self._est_fresh[idx].copy()
            sensor_models.attitude_yaw_fusion(idx, self._sp, self._heads, self._rot_buf, self._yaw_hist, self._q_est, fresh)
            self._est_fresh[idx] = 0
            att = quat_to_rot(self._q_est[idx])
            acc = self._accel[idx]
        if worlds is None:
            return Measurement(pos, self._vel.copy(), rot, xi, self._gyro.copy(), psi0, self._psi.copy(), att, acc)
        return Measurement(pos, self._vel[idx], rot, xi, self._gyro[idx], psi0, self._psi[idx], att, acc)

    def _measure_all(self) -> Measurement:
        """:meth:`measure` of every world into the rig's own arrays (the envs' per-step path): the
        same floats, but the returned measurement is overwritten by the next call and its
        ``velocity``, ``gyro`` and ``psi_boards`` are the rig's live state (read it, do not keep
        or write it). Falls back to :meth:`measure` where the kernel cannot draw the noise
        itself or the boards run their own attitude estimators."""
        if self._onboard_att or self._streams() is None:
            return self.measure()
        # (serial at every batch size: a parallel build lost to it on the shared 2-core machine)
        sensor_models.mocap_measure(*self._fast_measure)
        return self._meas

    def _normals(self, rows, shape: tuple) -> np.ndarray:
        """Standard normals for ``rows`` (None: every world), one world-first block."""
        if rows is None:
            return self.rng.standard_normal((self.num_worlds, *shape))
        if hasattr(self.rng, "normals"):  # per-world streams (splitflyer_env.task._rng.PerWorldNormal)
            return self.rng.normals(rows, shape)
        return self.rng.standard_normal((len(rows), *shape))

    def _gyro_noise(self) -> np.ndarray:
        """Gyro noise of one control period; only active worlds draw (inactive rows are zero).
        The accelerometer noise of a rig with ``attitude_source="onboard"`` is a second such block."""
        shape = (self.rates.onboard_per_control, self.n_imu, 3)
        active = self.sim.active
        if active.all():
            return self._normals(None, shape)
        noise = np.zeros((self.num_worlds, *shape))
        rows = np.flatnonzero(active)
        noise[rows] = self._normals(rows, shape)
        return noise

    # ----------------------------------------------------------------- actuation
    def _period_noise(self):
        """(gyro noise, accelerometer noise, streams) for a compiled control period: the scratch
        blocks and the stream states where the kernel draws them itself, else blocks drawn here."""
        streams = self._streams()
        if streams is not None:
            return self._gnoise, self._anoise, streams
        gyro_noise = self._gyro_noise()
        acc_noise = self._gyro_noise() if self._onboard_att else gyro_noise  # (unread when off)
        return gyro_noise, acc_noise, self._no_streams

    def _run(self, mode: int, u_in: np.ndarray) -> None:
        """One control period on the command ``u_in`` (``mode``: :mod:`~splitflyer_env.onboard`'s
        ``MODE_*``; a C-contiguous float64 array of the mode's shape, not checked here)."""
        sim = self.sim
        kernel = onboard.control_period_kernel(self.num_worlds)
        if self._streams() is not None:
            n_bad = kernel(mode, u_in, *self._fast_period)
        else:
            gyro_noise, acc_noise, streams = self._period_noise()
            n_bad = kernel(
                mode, u_in, sim.state, gyro_noise, self._ticks, self._subs, self._sp, self._bias, self._gyro,
                self._psi, self.arm_length, sim.world_params, sim._gp, sim.feet, sim._ext, sim._plat, sim._diag,
                sim._status, self._ucmd, sim.active, self._est_on, acc_noise, self._acc_bias, self.board_position,
                self._v_prev, self._w_prev, self._accel, self._q_est, self._int_fb, streams,
            )
        if n_bad:
            if n_bad < 0:
                raise ValueError(f"command contains non-finite values: {u_in[~np.isfinite(u_in)][:4]}")
            raise NonFiniteStateError(np.flatnonzero(sim._status & dynamics.STATUS_NONFINITE))

    def step_motors(self, motor_cmd) -> None:
        """Hold per-motor thrust commands (N, n_rotors), N, for one control period."""
        cmd = np.ascontiguousarray(motor_cmd, dtype=float)
        if cmd.shape != self._ucmd.shape:
            raise ValueError(f"motor_cmd must have shape {self._ucmd.shape}, got {cmd.shape}")
        self._run(onboard.MODE_MOTORS, cmd)

    def step_thrust_torque(self, total_thrust, tau_d) -> None:
        """Bicopter: collective thrust (N,) and inertial horizontal torque (N, 2) for one period.

        The flight board regenerates the motor thrusts at every on-board tick from its current
        psi estimate (paper, Eq. LowLevelLaw).
        """
        if self.is_quad:
            raise ValueError("step_thrust_torque is the bicopter interface; the quadcopter uses step_onboard/step_motors")
        T = np.asarray(total_thrust, dtype=float)
        tau = np.asarray(tau_d, dtype=float)
        n = self.num_worlds
        if T.shape not in ((n,), (n, 1)) or tau.shape != (n, 2):
            raise ValueError(f"total_thrust must have shape ({n},) and tau_d ({n}, 2), got {T.shape} and {tau.shape}")
        self._u3[:, 0] = T.reshape(n)
        self._u3[:, 1:] = tau
        self._run(onboard.MODE_THRUST_TORQUE, self._u3)

    def step_compiled(self, period, *law_args) -> None:
        """One control period with a compiled on-board law (no Python per tick).

        ``period`` is a numba control period with the signature of
        :func:`splitflyer_env.controllers.firmware.firmware_period` (the flight software on the
        boards): the rig's arrays as :func:`~splitflyer_env.onboard.control_period` takes them
        (state, gyro noise, ticks, substeps, sensor rows, boards, physics, the attitude
        estimators, the noise streams), then ``law_args`` and whether the gyros are in the
        quadcopter frame. The
        rig draws the same noise blocks as :meth:`step_onboard`. Raises
        :class:`NonFiniteStateError` listing worlds whose state or command turned non-finite
        (frozen; every other world completes the period).
        """
        sim = self.sim
        if self._streams() is not None:
            n_bad = period(*self._fast_compiled, *law_args, self.is_quad)
        else:
            gyro_noise, acc_noise, streams = self._period_noise()
            n_bad = period(
                sim.state, gyro_noise, self._ticks, self._subs, self._sp, self._bias, self._gyro, self._psi,
                sim.world_params, sim._gp, sim.feet, sim._ext, sim._plat, sim._diag, sim._status, self._ucmd,
                sim.active, self._est_on, acc_noise, self._acc_bias, self.board_position, self._v_prev, self._w_prev,
                self._accel, self._q_est, self._int_fb, streams, *law_args, self.is_quad,
            )
        if n_bad:
            raise NonFiniteStateError(np.flatnonzero(sim._status & dynamics.STATUS_NONFINITE))

    def step_onboard(self, onboard_law) -> None:
        """Advance one control period, calling ``onboard_law(gyro, psi)`` at every on-board tick.

        ``gyro`` is (N, n_imu, 3), ``psi`` (N, n_imu) every board's yaw estimate; the law returns
        motor thrust commands (N, n_rotors), held until the next tick. This is where an on-board
        attitude loop runs. Inactive worlds (``sim.active == 0``) are not ticked.

        Worlds stay independent, as in the compiled path: a world whose state turns non-finite, or
        whose law returns a non-finite command, is frozen for the rest of the period while every
        other world completes it; :class:`NonFiniteStateError` listing those worlds is raised at
        the end.
        """
        noise = self._gyro_noise()
        acc_noise = self._gyro_noise() if self._onboard_att else None
        sim = self.sim
        grav = float(sim._gp[dynamics.GP_G])
        shape = self._ucmd.shape
        peak = np.zeros(self.num_worlds)  # impact speed over the whole period, as the compiled path reports it
        bad = np.zeros(self.num_worlds, dtype=bool)
        for t in range(self.rates.onboard_per_control):
            sensor_models.gyro_ticks(sim.state, noise[:, t], self._sp, self._bias, self._gyro, self._psi, sim.active)
            if acc_noise is not None:
                sensor_models.imu_ticks(sim.state, acc_noise[:, t], self._sp, self._acc_bias, self.board_position,
                                        self._v_prev, self._w_prev, self._gyro, self._accel, self._q_est, self._int_fb,
                                        grav, sim.active)
            cmd = np.ascontiguousarray(onboard_law(self._gyro.copy(), self._psi.copy()), dtype=float)
            if cmd.shape != shape:
                if cmd.shape != shape[1:] or shape[0] != 1:
                    raise ValueError(f"onboard_law must return motor thrust commands of shape {shape}, got {cmd.shape}")
                cmd = cmd.reshape(shape)
            if not dynamics.commands_finite(cmd):
                bad |= ~np.isfinite(cmd).all(axis=1)
            frozen = None
            if bad.any():  # rare: hold the bad worlds where they are, give the kernel a finite command
                cmd = cmd.copy()  # (the law's own array)
                cmd[bad] = 0.0
                fidx = np.flatnonzero(bad)
                frozen = (fidx, sim.state[fidx].copy(), sim._plat[fidx].copy())
            try:
                sim.step(cmd, self.rates.substeps_per_onboard)
            except NonFiniteStateError as err:  # those worlds stopped at their last finite state
                bad[err.worlds] = True
            if frozen is not None:
                fidx, x, plat = frozen
                sim.state[fidx] = x
                sim._plat[fidx] = plat
            np.maximum(peak, sim.impact_speed, out=peak)
        sim.impact_speed[:] = peak
        if bad.any():
            raise NonFiniteStateError(np.flatnonzero(bad))

    @property
    def psi(self) -> np.ndarray:
        """(N,) current fused yaw estimate of the first board, rad (copy)."""
        return self._psi[:, 0].copy()

    @property
    def psi_boards(self) -> np.ndarray:
        """(N, n_imu) every board's fused yaw estimate of its own module, rad (copy)."""
        return self._psi.copy()

    @property
    def velocity_estimate(self) -> np.ndarray:
        return self._vel.copy()

    @property
    def attitude_estimate(self) -> np.ndarray:
        """(N, n_imu, 4) every board's current attitude estimate (w, x, y, z) of the body (copy;
        meaningful with ``attitude_source="onboard"``)."""
        return self._q_est.copy()

    @property
    def accel(self) -> np.ndarray:
        """(N, n_imu, 3) every board's latest accelerometer sample, m/s^2, body frame (copy)."""
        return self._accel.copy()
