"""Batched simulator: N worlds of one vehicle type (bicopter or quadcopter), fixed-step RK4.

The simulation data is a plain structure of arrays with a leading world axis; the physics is the
compiled kernel in :mod:`splitflyer_env.dynamics`. Per-world parameters allow domain
randomisation (set them with :meth:`Simulator.set_params`).
"""

from __future__ import annotations

import math

import numpy as np

from . import dynamics, libm
from ._snapshot import KeepsArrayViews
from .dynamics import STATE_DIM
from .limits import check_integrable, check_integrable_terms
from .params import (
    CHEESEMAN_BENNETT_MIN_HEIGHT,
    CRAZYFLIE_GE_COEFF,
    ROTOR_SPEED_BLEND_THRUST,
    BicopterParams,
    ContactParams,
    PhysicsModel,
    QuadParams,
    check_physical_inertia,
)
from .sensors import yaw_from_rotation  # sensors imports libm, dynamics and task._rng only: no cycle

VehicleParams = BicopterParams | QuadParams


class NonFiniteStateError(FloatingPointError):
    """Raised when a world's state became NaN/inf or blew up past the bounds of
    :mod:`splitflyer_env.limits`; ``worlds`` lists which."""

    def __init__(self, worlds):
        self.worlds = np.asarray(worlds)
        super().__init__(f"simulation state became non-finite in world(s) {self.worlds.tolist()}")


def _as_batch(name: str, value, shape: tuple[int, ...], num_worlds: int) -> np.ndarray:
    """Broadcast ``value`` to (num_worlds, *shape) as float64, naming bad input."""
    arr = np.asarray(value, dtype=float)
    if arr.shape == shape:
        arr = np.broadcast_to(arr, (num_worlds, *shape))
    elif arr.shape != (num_worlds, *shape):
        raise ValueError(f"{name} must have shape {shape} or {(num_worlds, *shape)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values: {arr[~np.isfinite(arr)][:4]}")
    return np.array(arr, dtype=float)


def quat_from_euler(roll, pitch, yaw) -> np.ndarray:
    """(w, x, y, z) from ZYX Euler angles (yaw about z_w, then pitch, then roll), batched."""
    roll, pitch, yaw = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (roll, pitch, yaw)))
    sr, cr = libm.sincos(roll / 2)
    sp, cp = libm.sincos(pitch / 2)
    sy, cy = libm.sincos(yaw / 2)
    return np.stack(
        [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy],
        axis=-1,
    )


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z) -> (..., 3, 3) body->world rotation matrices."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def rot_to_quat(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) quaternions (w >= 0), batched, robust branch."""
    R = np.asarray(R, dtype=float)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    cand = np.stack(
        [
            np.stack([1 + tr, R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1),
            np.stack([R[..., 2, 1] - R[..., 1, 2], 1 + 2 * R[..., 0, 0] - tr, R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0]], -1),
            np.stack([R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0], 1 + 2 * R[..., 1, 1] - tr, R[..., 1, 2] + R[..., 2, 1]], -1),
            np.stack([R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1], 1 + 2 * R[..., 2, 2] - tr], -1),
        ],
        -2,
    )
    diag = np.stack([tr, R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]], -1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def yaw_of(q: np.ndarray) -> np.ndarray:
    """Yaw psi: the angle from x_w to the body x axis projected on the horizontal plane (paper)."""
    return yaw_from_rotation(quat_to_rot(q))


def yaw_quaternion(psi: np.ndarray) -> np.ndarray:
    """(N, 4) the level attitude of yaw ``psi`` (N,): (cos psi/2, 0, 0, sin psi/2), its zeros
    ``0 * psi`` (a NaN yaw stays NaN in every component)."""
    s, c = libm.sincos(psi / 2)
    return np.stack([c, 0 * psi, 0 * psi, s], axis=1)


def pack_params(params: VehicleParams) -> np.ndarray:
    """One world's parameter row for the kernel (layout ``dynamics.WP_*``)."""
    row = np.zeros(dynamics.wp_size(params.num_rotors))
    inertia = params.inertia_matrix
    if isinstance(params, QuadParams):
        # module-level aerodynamic coefficients: the mean of the two modules (equal by default)
        mods = (params.cw, params.ccw)
        aero = [np.mean([getattr(m, k) for m in mods]) for k in ("torque_coeff", "drag_h", "drag_v", "motor_tau")]
    else:
        aero = [params.torque_coeff, params.drag_h, params.drag_v, params.motor_tau]
    row[dynamics.WP_MASS] = params.mass
    row[dynamics.WP_C : dynamics.WP_TAU + 1] = aero
    row[dynamics.WP_FMAX] = params.max_thrust
    row[dynamics.WP_I : dynamics.WP_I + 9] = inertia.reshape(-1)
    # inverse in plain floats (LAPACK's kernels are picked per CPU and round a non-diagonal inertia differently)
    row[dynamics.WP_IINV : dynamics.WP_IINV + 9] = libm.inverse_in_order(inertia).reshape(-1)
    rotors = np.concatenate([params.rotor_positions, params.rotor_dirs[:, None]], axis=1)
    xb = dynamics.wp_extra(params.num_rotors)
    row[dynamics.WP_ROTORS : xb] = rotors.reshape(-1)
    # constants of the optional rotor effects (PhysicsModel); quadcopter: the modules' mean
    mods = (params.cw, params.ccw) if isinstance(params, QuadParams) else (params,)
    mean = lambda k: float(np.mean([getattr(m, k) for m in mods]))  # noqa: E731
    row[xb + dynamics.WPX_IR] = mean("rotor_inertia")
    row[xb + dynamics.WPX_KF] = mean("thrust_coeff")
    row[xb + dynamics.WPX_TAU_UP] = mean("motor_tau_up")
    row[xb + dynamics.WPX_TAU_DOWN] = mean("motor_tau_down")
    row[xb + dynamics.WPX_INV_WHOVER] = 1.0 / params.hover_rotor_speed
    return row


class Simulator(KeepsArrayViews):
    """N worlds of one vehicle, advanced together by a fixed-step RK4 integrator.

    Args:
        params: :class:`BicopterParams` or :class:`QuadParams` (shared by all worlds until
            :meth:`set_params` changes a world).
        num_worlds: N.
        physics_hz: integration rate (default 1 kHz).
        ground: ground plane z = 0 with penalty contact at the feet.
        ground_effect: if given, overrides ``physics.ground_effect``. ``True`` alone (the paper
            model's ``ground_effect_model="crazyflie_fit"``) is thrust x (1 + 11.36859 (R / 4h)^2)
            with h >= R the propeller height (gym-pybullet-drones' Crazyflie fit); off by default.
        ground_effect_model: if given, overrides ``physics.ground_effect_model``
            (``"crazyflie_fit"`` or ``"cheeseman_bennett"``).
        contact: :class:`ContactParams`.
        platform_accel: launch-platform spin-up angular acceleration, rad/s^2.
        physics: :class:`~splitflyer_env.params.PhysicsModel`, the optional effects (default
            ``PhysicsModel.paper()``: none, trajectories as before the switches existed).

    Attributes (arrays, leading world axis): ``state`` (N, 13 + n), ``wind`` (N, 3) world m/s,
    ``external_force`` (N, 3) world N, ``external_torque`` (N, 3) world N m, ``on_platform`` (N,),
    ``platform_rate``/``platform_target`` (N,) rad/s, ``crashed`` (N,) latched until reset,
    ``impact_speed`` (N,) m/s of the last step, ``time`` (N,) s.
    """

    GE_COEFF = CRAZYFLIE_GE_COEFF  # gym-pybullet-drones BaseAviary GND_EFF_COEFF (Crazyflie fit)

    def __init__(
        self,
        params: VehicleParams,
        num_worlds: int = 1,
        physics_hz: int = 1000,
        ground: bool = True,
        ground_effect: bool | None = None,
        contact: ContactParams | None = None,
        platform_accel: float = 20.0,  # rad/s^2: reaches the paper's ~10 rad/s in 0.5 s (modelling choice)
        physics: PhysicsModel | None = None,
        ground_effect_model: str | None = None,
    ):
        if not isinstance(params, (BicopterParams, QuadParams)):
            raise ValueError(f"params must be BicopterParams or QuadParams, got {type(params).__name__}")
        if not isinstance(num_worlds, (int, np.integer)) or num_worlds < 1:
            raise ValueError(f"num_worlds must be a positive integer, got {num_worlds!r}")
        if not isinstance(physics_hz, (int, np.integer)) or physics_hz <= 0:
            raise ValueError(f"physics_hz must be a positive integer, got {physics_hz!r}")
        if not (math.isfinite(platform_accel) and platform_accel > 0):
            raise ValueError(f"platform_accel must be positive, got {platform_accel!r}")
        physics = PhysicsModel.paper() if physics is None else physics
        if not isinstance(physics, PhysicsModel):
            raise ValueError(f"physics must be a PhysicsModel, got {type(physics).__name__}")
        if ground_effect is not None:
            physics = physics.replace(ground_effect=bool(ground_effect))
        if ground_effect_model is not None:
            physics = physics.replace(ground_effect_model=ground_effect_model)
        self.physics = physics
        self.params = params
        self.num_worlds = int(num_worlds)
        self.num_rotors = params.num_rotors
        self.physics_hz = int(physics_hz)
        self.dt = 1.0 / self.physics_hz
        self.ground = bool(ground)
        self.ground_effect = bool(physics.ground_effect)
        self.contact = contact if contact is not None else ContactParams()
        self.platform_accel = float(platform_accel)
        self.feet = np.ascontiguousarray(params.feet, dtype=float)
        self._check(params, type(params).__name__)
        n = self.num_worlds
        self.world_params = np.tile(pack_params(params), (n, 1))
        c = self.contact
        self._gp = np.zeros(dynamics.GP_SIZE)
        self._gp[[dynamics.GP_DT, dynamics.GP_G, dynamics.GP_KC, dynamics.GP_BC, dynamics.GP_MU, dynamics.GP_VEPS]] = (
            self.dt, params.gravity, c.stiffness, c.damping, c.friction, c.friction_v_eps)
        self._gp[dynamics.GP_GROUND] = 1.0 if self.ground else 0.0
        self._gp[dynamics.GP_GE] = self.GE_COEFF if self.ground_effect else 0.0
        self._gp[dynamics.GP_PROPR] = params.prop_radius
        self._gp[dynamics.GP_PACCEL] = self.platform_accel
        self._gp[dynamics.GP_REACH] = float(np.max(np.linalg.norm(self.feet, axis=1))) + 1e-9
        self.state = np.zeros((n, STATE_DIM + self.num_rotors))
        self.state[:, 6] = 1.0
        self._ext = np.zeros((n, dynamics.EXT_SIZE))
        self.wind = self._ext[:, 0:3]  # views: writing them changes what the kernel sees
        self.external_force = self._ext[:, 3:6]
        self.external_torque = self._ext[:, 6:9]
        self._plat = np.zeros((n, dynamics.PL_SIZE))
        self.platform_rate = self._plat[:, dynamics.PL_RATE]
        self.platform_target = self._plat[:, dynamics.PL_TARGET]
        self._gp[dynamics.GP_CRASH] = self.contact.crash_speed
        pm = self.physics
        self._gp[dynamics.GP_ROTOR_INERTIA] = 1.0 if pm.rotor_inertia else 0.0
        self._gp[dynamics.GP_ROTOR_DRAG] = 1.0 if pm.rotor_speed_drag else 0.0
        self._gp[dynamics.GP_ASYM_LAG] = 1.0 if pm.asymmetric_motor_lag else 0.0
        self._gp[dynamics.GP_GE_MODEL] = 1.0 if pm.ground_effect_model == "cheeseman_bennett" else 0.0
        self._gp[dynamics.GP_RELEASE_GE] = 1.0 if pm.release_with_ground_effect else 0.0
        self._gp[dynamics.GP_GE_ZMIN] = CHEESEMAN_BENNETT_MIN_HEIGHT * params.prop_radius
        self._gp[dynamics.GP_F0] = ROTOR_SPEED_BLEND_THRUST
        self._diag = np.zeros((n, dynamics.DG_SIZE))
        self.time = self._diag[:, dynamics.DG_TIME]  # views into the kernel's diagnostics
        self.impact_speed = self._diag[:, dynamics.DG_IMPACT]
        self._status = np.zeros(n, dtype=np.int64)
        # 1: the world's body is simulated; 0: left untouched by step (e.g. a module body while
        # its robot is docked, see splitflyer_env.world)
        self.active = np.ones(n, dtype=np.uint8)
        self._cmd_shape = (n, self.num_rotors)

    @property
    def crashed(self) -> np.ndarray:
        """(N,) bool: a foot hit the ground faster than ``contact.crash_speed`` since reset."""
        return self._diag[:, dynamics.DG_CRASHED] > 0.0

    @property
    def crash_flags(self) -> np.ndarray:
        """(N,) float view of the latched crash flag (1.0 once :attr:`crashed`), updated in place by
        every step: the envs' compiled evaluations read it without a copy (do not write)."""
        return self._diag[:, dynamics.DG_CRASHED]

    @property
    def released(self) -> np.ndarray:
        """(N,) bool: the world lifted off its launch platform since reset."""
        return self._diag[:, dynamics.DG_RELEASED] > 0.0

    @property
    def on_platform(self) -> np.ndarray:
        """(N,) bool: the world is held by its launch platform (read-only copy)."""
        return self._plat[:, dynamics.PL_ON] > 0.0

    # ----------------------------------------------------------------- views
    @property
    def position(self) -> np.ndarray:
        return self.state[:, 0:3]

    @property
    def velocity(self) -> np.ndarray:
        return self.state[:, 3:6]

    @property
    def quaternion(self) -> np.ndarray:
        return self.state[:, 6:10]

    @property
    def body_rates(self) -> np.ndarray:
        return self.state[:, 10:13]

    @property
    def thrusts(self) -> np.ndarray:
        return self.state[:, STATE_DIM:]

    @property
    def rotation(self) -> np.ndarray:
        return quat_to_rot(self.quaternion)

    # ----------------------------------------------------------------- setup
    def _index(self, worlds) -> np.ndarray:
        if worlds is None:
            return np.arange(self.num_worlds)
        idx = np.asarray(worlds)
        if idx.dtype == np.bool_:
            if idx.shape != (self.num_worlds,):
                raise ValueError(f"world mask must have shape ({self.num_worlds},), got {idx.shape}")
            return np.flatnonzero(idx)
        idx = idx.astype(int).reshape(-1)
        if np.any((idx < 0) | (idx >= self.num_worlds)):
            raise ValueError(f"world indices out of range 0..{self.num_worlds - 1}: {idx.tolist()}")
        return idx

    def set_params(self, params: VehicleParams, worlds=None) -> None:
        """Give the selected worlds new physical parameters (same vehicle type)."""
        if type(params) is not type(self.params):
            raise ValueError(f"params must be {type(self.params).__name__}, got {type(params).__name__}")
        row = pack_params(params)
        self._check_row(row, "set_params: params")
        self.world_params[self._index(worlds)] = row

    def _check(self, params: VehicleParams, what: str) -> None:
        """``ValueError`` unless RK4 at this ``physics_hz`` integrates ``params`` stably
        (:func:`splitflyer_env.limits.check_integrable`: motor lag, rotor drag, rotor
        gyroscopics, contact)."""
        check_integrable(params, self.physics_hz, self.physics, self.contact, self.ground, what=what)

    def _check_row(self, row: np.ndarray, what: str) -> None:
        """:meth:`_check` of a packed parameter row (the values the kernel integrates; ~40 us, so
        every domain-randomised reset is checked)."""
        d = dynamics
        n = self.num_rotors
        xb = d.wp_extra(n)
        taus = [("motor_tau", row[d.WP_TAU])]
        if self.physics.asymmetric_motor_lag:
            taus += [("motor_tau_up = 2 motor_tau / (1 + motor_lag_ratio)", row[xb + d.WPX_TAU_UP]),
                     ("motor_tau_down", row[xb + d.WPX_TAU_DOWN])]
        mass, fmax = row[d.WP_MASS], row[d.WP_FMAX]
        rotors = row[d.WP_ROTORS:xb].reshape(n, 4)[:, 0:3]
        check_integrable_terms(
            what, self.physics_hz, self.physics, self.contact, self.ground, taus=taus, mass=mass,
            inertia=row[d.WP_I:d.WP_I + 9], rotors=rotors, drag=max(row[d.WP_DH], row[d.WP_DV]), max_thrust=fmax,
            hover_thrust=mass * self.params.gravity / n,
            rotor_momentum=n * row[xb + d.WPX_IR] * math.sqrt(fmax / row[xb + d.WPX_KF]), feet=self.feet,
            gravity=self.params.gravity)

    def set_inertia(self, inertia, worlds=None) -> None:
        """Give the selected worlds a full (symmetric positive-definite) 3x3 inertia, kg m^2."""
        inertia = np.asarray(inertia, dtype=float)
        if inertia.shape != (3, 3):
            raise ValueError(f"inertia must have shape (3, 3), got {inertia.shape}")
        if not np.all(np.isfinite(inertia)) or not np.allclose(inertia, inertia.T, rtol=1e-12, atol=0.0):
            raise ValueError(f"inertia must be finite and symmetric, got {inertia.tolist()}")
        eig = np.linalg.eigvalsh(inertia)
        if eig[0] <= 0:
            raise ValueError(f"inertia must be positive definite, eigenvalues {eig.tolist()}")
        check_physical_inertia("set_inertia: inertia (principal moments = eigenvalues)", eig)
        idx = self._index(worlds)
        self.world_params[idx, dynamics.WP_I : dynamics.WP_I + 9] = inertia.reshape(-1)
        self.world_params[idx, dynamics.WP_IINV : dynamics.WP_IINV + 9] = libm.inverse_in_order(inertia).reshape(-1)

    def reset(
        self,
        worlds=None,
        position=(0.0, 0.0, 0.0),
        velocity=(0.0, 0.0, 0.0),
        quaternion=(1.0, 0.0, 0.0, 0.0),
        body_rates=(0.0, 0.0, 0.0),
        thrusts=None,
        on_platform=False,
        platform_target=0.0,
    ) -> None:
        """Set the state of the selected worlds. Values broadcast per world; SI units.

        ``thrusts`` defaults to zero; ``on_platform`` puts the worlds on a launch platform that
        holds them upright at ``position`` and spins them up to ``platform_target`` (rad/s).
        """
        idx = self._index(worlds)
        k = len(idx)
        q = _as_batch("quaternion", quaternion, (4,), k)
        norm = np.linalg.norm(q, axis=1)
        if np.any(norm < 1e-9):
            raise ValueError(f"quaternion must be non-zero, got {q[norm < 1e-9][0]}")
        s = np.zeros((k, STATE_DIM + self.num_rotors))
        s[:, 0:3] = _as_batch("position", position, (3,), k)
        s[:, 3:6] = _as_batch("velocity", velocity, (3,), k)
        s[:, 6:10] = q / norm[:, None]
        s[:, 10:13] = _as_batch("body_rates", body_rates, (3,), k)
        if thrusts is not None:
            s[:, STATE_DIM:] = _as_batch("thrusts", thrusts, (self.num_rotors,), k)
        self.state[idx] = s
        plat = np.broadcast_to(np.asarray(on_platform, dtype=bool), (k,))
        self._plat[idx, dynamics.PL_ON] = plat
        self.platform_target[idx] = _as_batch("platform_target", platform_target, (), k)
        # a world placed on a platform starts at the platform's current (given) spin
        self.platform_rate[idx] = np.where(plat, s[:, 12], 0.0)
        if np.any(plat):
            pidx = idx[plat]
            psi = yaw_of(self.state[pidx, 6:10])
            self.state[pidx, 6:10] = yaw_quaternion(psi)
            self.state[pidx, 3:6] = 0.0
            self.state[pidx, 10:12] = 0.0
        self._diag[idx] = 0.0
        self._ext[idx] = 0.0

    # ----------------------------------------------------------------- stepping
    def step(self, motor_cmd, n_steps: int = 1) -> None:
        """Hold ``motor_cmd`` (N, n_rotors) thrust commands, N, for ``n_steps`` physics steps.

        Commands are saturated to [0, max_thrust] by the motor model. Raises ``ValueError`` on
        bad input and :class:`NonFiniteStateError` if a world's state turns non-finite.
        """
        cmd = motor_cmd
        if not (type(cmd) is np.ndarray and cmd.dtype == np.float64 and cmd.flags.c_contiguous):
            cmd = np.ascontiguousarray(cmd, dtype=float)
        if cmd.shape != self._cmd_shape:
            if cmd.shape == (self.num_rotors,) and self.num_worlds == 1:
                cmd = cmd[None, :]
            else:
                raise ValueError(
                    f"motor_cmd must have shape ({self.num_worlds}, {self.num_rotors}), got {cmd.shape}"
                )
        if type(n_steps) is not int and not isinstance(n_steps, np.integer) or n_steps < 1:
            raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}")
        n_bad = dynamics.step_worlds(
            self.state, cmd, int(n_steps), self.world_params, self._gp, self.feet, self._ext,
            self._plat, self._diag, self._status, self.active,
        )
        if n_bad:
            if n_bad < 0:
                raise ValueError(f"motor_cmd contains non-finite values: {cmd[~np.isfinite(cmd)][:4]}")
            raise NonFiniteStateError(np.flatnonzero(self._status & dynamics.STATUS_NONFINITE))

    # ----------------------------------------------------------------- diagnostics
    def wrench(self, world: int = 0) -> np.ndarray:
        """Propeller force (body, [0:3]) and torque (body, [3:6]) of one world at its state."""
        x = self.state[world]
        R = quat_to_rot(x[6:10] / np.linalg.norm(x[6:10]))
        out = np.zeros(6 + self.num_rotors)  # [6:]: the rotor speeds the speed-scaled drag reads
        out[6:] = self.rotor_speeds()[world]
        dynamics.rotor_wrench(x, self.world_params[world], self._gp, self._ext[world], R, out)
        return out[:6]

    @property
    def inertia(self) -> np.ndarray:
        """(N, 3, 3) per-world inertia matrices."""
        return self.world_params[:, dynamics.WP_I : dynamics.WP_I + 9].reshape(-1, 3, 3)

    @property
    def mass(self) -> np.ndarray:
        return self.world_params[:, dynamics.WP_MASS]

    def angular_momentum(self) -> np.ndarray:
        """(N, 3) world-frame angular momentum about each world's CoM, R I Omega."""
        R = self.rotation
        L_body = np.einsum("nij,nj->ni", self.inertia, self.body_rates)
        return np.einsum("nij,nj->ni", R, L_body)

    def rotor_speeds(self) -> np.ndarray:
        """(N, n_rotors) rotor speed omega_r(f_i) of each motor's thrust state, rad/s (>= 0).

        ``sqrt(f / k_f)`` above ``params.ROTOR_SPEED_BLEND_THRUST`` (see :func:`dynamics.rotor_speed`).
        """
        xb = dynamics.wp_extra(self.num_rotors)
        kf = self.world_params[:, xb + dynamics.WPX_KF]
        f0 = self._gp[dynamics.GP_F0]
        out = np.empty((self.num_worlds, self.num_rotors))
        for w in range(self.num_worlds):
            for i in range(self.num_rotors):
                out[w, i] = dynamics.rotor_speed(float(self.state[w, STATE_DIM + i]), float(kf[w]), f0)
        return out

    def rotor_angular_momentum(self) -> np.ndarray:
        """(N, 3) world-frame angular momentum of the spinning rotors relative to the body,
        R sum_i (-delta_i) I_r omega_i e_3 (zero unless ``physics.rotor_inertia``), N m s."""
        if not self.physics.rotor_inertia:
            return np.zeros((self.num_worlds, 3))
        xb = dynamics.wp_extra(self.num_rotors)
        delta = self.world_params[:, dynamics.WP_ROTORS + 3 : xb : 4]
        hz = -np.sum(delta * self.rotor_speeds(), axis=1) * self.world_params[:, xb + dynamics.WPX_IR]
        return self.rotation[:, :, 2] * hz[:, None]

    def rotational_energy(self) -> np.ndarray:
        L_body = np.einsum("nij,nj->ni", self.inertia, self.body_rates)
        return 0.5 * np.einsum("ni,ni->n", self.body_rates, L_body)

    def z_body(self) -> np.ndarray:
        """(N, 3) thrust axis z_b in the world frame."""
        return self.rotation[:, :, 2]

    def xi(self) -> np.ndarray:
        """(N, 2) paper's reduced attitude xi = (xi_x, xi_y) with z_b ~ (xi_y, -xi_x, 1)."""
        zb = self.z_body()
        return np.stack([-zb[:, 1], zb[:, 0]], axis=1)
