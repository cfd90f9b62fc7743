"""Arguments of the SplitFlyer envs: defaults, validation, domain-randomisation ranges.

Everything the single env and the vector env accept is parsed here once into an
:class:`EnvConfig`, so both build the same task. Unknown arguments raise
:class:`UnknownArgumentError` (both a ``TypeError`` and a ``ValueError``) listing the valid ones.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

from .._args import Arg, is_number, table
from ..disturbance import Disturbance
from ..limits import MAX_START_ANGLE, MAX_START_SPEED, MAX_START_YAW_RATE, check_integrable, check_sensor_params
from ..params import BicopterParams, PhysicsModel, QuadParams, RateConfig
from ..sensors import MAX_MOCAP_LATENCY, SensorParams
from ..trajectories import ARENA_HALF_EXTENT, ARENA_HEIGHT, TRAJECTORY_NAMES

VEHICLES = ("bicopter", "quadcopter")
MODULES = ("cw", "ccw")
TASKS = ("hover", "track")
STARTS = ("hover", "launch_platform", "hand_throw")
ACTION_TYPES = ("motor", "thrust_torque", "residual", "residual_acceleration")
BASELINE_ACTION_TYPES = ("residual", "residual_acceleration")  # the env runs the built-in baseline (baseline_gains)
RESET_OPTIONS = ("start", "position", "velocity", "tilt", "yaw", "yaw_rate")

PAPER_PLATFORM_SPIN = 10.0  # rad/s, paper "Bicopter Flight" experiments: launch platform ~10 rad/s
PAPER_HAND_THROW_SPIN = 26.0  # rad/s, paper "Sequential quadcopter and bicopter flights": ~26 rad/s


class UnknownArgumentError(TypeError, ValueError):
    """An unknown keyword argument or reset option (message lists the valid ones)."""


def check_known(what: str, given, valid) -> None:
    unknown = sorted(set(given) - set(valid))
    if unknown:
        raise UnknownArgumentError(f"unknown {what} {unknown}; valid {what}: {sorted(valid)}")


def _choice(name: str, value, choices) -> str:
    if value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")
    return value


def _range(name: str, value, lo_min: float = -math.inf) -> tuple[float, float]:
    spec = Arg(name, "vector", shape=(2,), lo=lo_min, what="domain_randomization", reason="a (low, high) range")
    lo, hi = (float(v) for v in spec.parse(value))
    if not lo <= hi:
        raise spec.fail(value, "low > high")
    return lo, hi


# Wind: the linear rotor-drag model f = -D v is the small-airspeed limit, valid while the airspeed
# stays below the rotor's induced velocity sqrt(T / (2 rho A)) ~ 4.7 m/s at the module's hover.
MAX_WIND = 5.0  # m/s: bound on wind_speed high + 3 gust_std high


@dataclass(frozen=True)
class DomainRandomization:
    """Ranges drawn uniformly per world at every reset (``domain_randomization=True`` uses these).

    Scale factors multiply the nominal value (``params``); each is drawn independently. Every
    draw is a body that can exist and fly (reasons beside the defaults):

    Attributes:
        mass: mass scale (default 0.9-1.1).
        inertia: scale of each second moment of the mass distribution, S_k = int r_k^2 dm along
            body axis k, drawn per axis (0.85-1.15); the principal moments are
            I_x = S_y + S_z, I_y = S_x + S_z, I_z = S_x + S_y, so every draw obeys the triangle
            inequalities. The nominal bicopter is nearly planar (S_z = 1e-6 kg m^2): each moment
            stays within +-15 % (std 8.5 % for I_x, I_y, 6 % for I_z, the sum of two), and the
            free nutation stays at 1.954-1.974 Omega_z (nominal 1.965), below the 2 Omega ripple.
        torque_coeff: scale of c, the propeller torque/thrust ratio (0.8-1.2).
        relaxed_spin: scale of the relaxed-hover spin Omega_z* = c m g / (2 D_h l^2) (0.85-1.1,
            i.e. 30-38.5 rad/s for the paper's 35): D_h is identified from the measured spin, so it
            is drawn to give this spin with the world's c and m, not independently of them. The
            range is lopsided because the nominal spin already sits at the gyro's 34.9 rad/s range:
            at 40 rad/s the saturated gyro doubles the baseline's horizontal error.
        drag: scale of the vertical rotor drag D_v (0.7-1.3; 0.014-0.026 N s/m).
        motor_tau: scale of the motor time constant (0.6-1.5, i.e. 12-30 ms around 20 ms; with the
            asymmetric lag of ``PhysicsModel`` both time constants scale together).
        max_thrust: scale of each motor's thrust limit (0.9-1.1).
        mocap_latency: motion-capture latency, s (0-0.03; nominal 0.01), rounded by the rig to
            whole mocap samples (10 ms at 100 Hz); high at most
            :data:`~splitflyer_env.sensors.MAX_MOCAP_LATENCY` (0.1 s).
        sensor_noise: scale of every sensor-noise standard deviation (mocap position and
            attitude, gyro noise and turn-on bias) (0.5-2.0).
        wind_speed: constant horizontal wind speed, m/s, in a uniformly random direction (0-0.5).
        gust_std: stationary standard deviation of the gusts on each axis, m/s (0-0.3): an
            Ornstein-Uhlenbeck process with time constant ``gust_tau`` added to the wind.
        gust_tau: gust correlation time, s (fixed, 0.5).
    """

    mass: tuple[float, float] = (0.9, 1.1)  # with max_thrust 0.9: thrust/weight >= 1.41 (bicopter), 1.34 (quad): hover + the +-18 % cyclic swing fit
    inertia: tuple[float, float] = (0.85, 1.15)  # per-axis second moments (not moments): physical by construction, nutation < 2 Omega
    torque_coeff: tuple[float, float] = (0.8, 1.2)  # c: yaw authority of the quad; the bicopter's spin is set by relaxed_spin
    drag: tuple[float, float] = (0.7, 1.3)  # D_v only: 0.014-0.026 N s/m, above the 0.0085 blade-element bare prop (PARAMETERS.md)
    motor_tau: tuple[float, float] = (0.6, 1.5)  # 12-30 ms: the sourced Crazyflie range (sim_cf 12.5/25 ms, drone-models 30 ms)
    max_thrust: tuple[float, float] = (0.9, 1.1)  # see mass: the worst corner still hovers with margin
    mocap_latency: tuple[float, float] = (0.0, 0.03)  # 0-3 mocap samples; the rig sizes its delay line for the maximum
    sensor_noise: tuple[float, float] = (0.5, 2.0)  # noise scale only, no physical constraint
    wind_speed: tuple[float, float] = (0.0, 0.5)  # drag 2 D_h v = 6 mN at 0.5 m/s: 2.4 % of the weight, a 1.4 deg lean
    gust_std: tuple[float, float] = (0.0, 0.3)  # m/s, with wind_speed below ~1.4 m/s at 3 sigma
    gust_tau: float = 0.5
    relaxed_spin: tuple[float, float] = (0.85, 1.1)  # 30-38.5 rad/s; independent c, D_h gave 19-66 rad/s, far past the 34.9 rad/s gyro range (baseline h-RMS 25 -> 50 cm at 40 rad/s)

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "gust_tau":
                continue
            lo_min = 0.0
            value = _range(f.name, getattr(self, f.name), lo_min)
            if f.name not in ("mocap_latency", "wind_speed", "gust_std") and value[0] <= 0:
                raise ValueError(f"domain_randomization {f.name} scale must be positive, got {value!r}")
            if f.name == "mocap_latency" and value[1] > MAX_MOCAP_LATENCY:
                raise ValueError(
                    f"domain_randomization mocap_latency high must be at most MAX_MOCAP_LATENCY={MAX_MOCAP_LATENCY} s "
                    f"(it sizes the mocap delay line), got {value!r}"
                )
            object.__setattr__(self, f.name, value)
        object.__setattr__(self, "gust_tau", Arg("gust_tau", "number", lo=0.0, lo_open=True, hi=1e3, what="domain_randomization",
                                                 reason="s, the gusts' correlation time").parse(self.gust_tau))

    def check_fits(self, params, physics_hz: int) -> None:
        """``ValueError`` unless every draw of these ranges around ``params`` is a body the
        integrator at ``physics_hz`` can honour: checked at the stiffest corner of the ranges
        (lightest, least inertia, most drag, fastest motors, strongest motors). (A draw too heavy
        to hover is allowed: it falls and crashes, which is safe.)"""
        from .episode import randomized_module

        mods = (params.cw, params.ccw) if isinstance(params, QuadParams) else (params,)
        stiff = dict(mass=self.mass[0], inertia=np.full(3, self.inertia[0]), torque_coeff=self.torque_coeff[1],
                     relaxed_spin=self.relaxed_spin[0], drag_v=self.drag[1], motor_tau=self.motor_tau[0],
                     max_thrust=self.max_thrust[1])
        corner = "mass x{mass:g}, inertia x{inertia[0]:g}, torque_coeff x{torque_coeff:g}, relaxed_spin x{relaxed_spin:g}, " \
                 "drag x{drag_v:g}, motor_tau x{motor_tau:g}, max_thrust x{max_thrust:g}"
        try:
            # D_h of the corner from the heaviest mass (D_h scales with c m / spin): the most drag
            built = [randomized_module(m, dict(stiff, mass=self.mass[1])).replace(mass=m.mass * self.mass[0])
                     for m in mods]
            corner_params = params.replace(cw=built[0], ccw=built[1]) if isinstance(params, QuadParams) else built[0]
            check_integrable(corner_params, physics_hz, what="the body")
        except ValueError as err:
            raise ValueError(f"domain_randomization: at the stiffest corner of its ranges ({corner.format(**stiff)}) "
                             f"{err}") from None
        if self.wind_speed[1] + 3.0 * self.gust_std[1] > MAX_WIND:
            raise ValueError(
                f"domain_randomization wind_speed high + 3 gust_std high = {self.wind_speed[1] + 3.0 * self.gust_std[1]:g} "
                f"m/s exceeds {MAX_WIND:g} m/s (the linear rotor-drag model holds for airspeeds below the rotor's induced "
                f"velocity, ~4.7 m/s)")

    def check_sensors(self, sensors: SensorParams) -> None:
        """``ValueError`` unless the noisiest draw (``sensor_noise`` high) of ``sensors`` is within
        the bounds of :func:`splitflyer_env.limits.check_sensor_params`."""
        k = self.sensor_noise[1]
        try:
            check_sensor_params(dataclasses.replace(
                sensors, mocap_pos_std=k * sensors.mocap_pos_std, mocap_att_std=k * sensors.mocap_att_std,
                gyro_std=k * sensors.gyro_std, gyro_bias_std=k * sensors.gyro_bias_std))
        except ValueError as err:
            raise ValueError(f"domain_randomization sensor_noise high x{k:g}: {err}") from None

    @classmethod
    def parse(cls, value) -> DomainRandomization | None:
        """``False``/``None`` -> off, ``True`` -> defaults, a dict -> defaults with overrides."""
        if value is None or value is False:
            return None
        if value is True:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            check_known("domain_randomization keys", value, [f.name for f in fields(cls)])
            return cls(**value)
        raise ValueError(f"domain_randomization must be a bool, a dict or a DomainRandomization, got {value!r}")



@dataclass(frozen=True)
class EnvConfig:
    """The parsed arguments shared by the single env and the vector env (see the env docstrings)."""

    vehicle: str
    params: BicopterParams | QuadParams
    task: str
    trajectory: str
    trajectory_kwargs: dict
    start: str
    action_type: str
    sensors: SensorParams
    domain_randomization: DomainRandomization | None
    rates: RateConfig
    max_episode_steps: int
    lookahead_steps: tuple[int, ...]
    tracking_scale: float
    effort_weight: float
    tilt_weight: float
    arena: tuple[float, float, float]
    max_tilt: float
    residual_scale: float
    baseline_gains: object
    render_size: tuple[int, int]
    physics: PhysicsModel = PhysicsModel()  # the simulator's effects (make_config's physics=; default the paper's)
    disturbance: Disturbance = Disturbance()  # the report's lab air-flow force (make_config's disturbance=; default off)
    start_mix: tuple[str, ...] = ()  # make_config's start=(kinds...): each episode draws one of them; start is the first

    @property
    def is_quad(self) -> bool:
        return self.vehicle == "quadcopter"

    @property
    def control_dt(self) -> float:
        return 1.0 / self.rates.control_hz

    def replace(self, **changes) -> EnvConfig:
        return dataclasses.replace(self, **changes)


def _positive(name: str, value) -> float:
    return Arg(name, "number", lo=0.0, lo_open=True).parse(value)


def _nonneg(name: str, value) -> float:
    return Arg(name, "number", lo=0.0).parse(value)


# ====================================================================== the argument table
# Every argument of the single-agent envs, the vector envs and (shared entries) the multi-agent
# env, declared once: kind, range and the reason for the range (see splitflyer_env._args).
MAX_EPISODE_LENGTH = 1e9  # s (32 years): k * dt stays exact to 1e-7 s in float64 up to here
MAX_EPISODE_STEPS = 10**11  # control steps: MAX_EPISODE_LENGTH at 100 Hz
MAX_LOOKAHEAD = 10.0  # s: the look-ahead rows are held per world (10 s = 1000 rows, 72 kB per world)
MAX_PHYSICS_HZ = 100_000  # Hz: 1000 RK4 substeps per 100 Hz control step, 100x the default
MAX_NUM_ENVS = 1 << 20  # worlds of one batch: ~1 GiB of state and reference rows
MAX_ARENA = 1000.0  # m: 10x a large motion-capture hall; the simulator flags positions beyond 10 km as a blow-up

ARGS = table(
    Arg("vehicle", "choice", choices=VEHICLES),
    Arg("module", "choice", choices=MODULES),
    Arg("task", "choice", choices=TASKS),
    Arg("trajectory", "choice", choices=TRAJECTORY_NAMES, none=True),
    Arg("trajectory_kwargs", "instance", types=(dict,), none=True),
    Arg("hover_position", "vector", shape=(3,), lo=-MAX_ARENA, hi=MAX_ARENA, reason="m, world frame"),
    Arg("start", "choice", choices=STARTS, none=True),
    Arg("action_type", "choice", choices=ACTION_TYPES),
    Arg("episode_length", "number", lo=0.0, lo_open=True, hi=MAX_EPISODE_LENGTH, none=True,
        reason="s; at least half a control period (it is rounded to whole control steps)"),
    Arg("max_episode_steps", "integer", lo=1, hi=MAX_EPISODE_STEPS, none=True, reason="control steps"),
    Arg("lookahead", "vector", shape=(None,), lo=0.0, lo_open=True, hi=MAX_LOOKAHEAD, none=True,
        reason="s, rounded to whole control steps (at least one); the look-ahead rows are held per world"),
    Arg("control_hz", "integer", lo=1, hi=MAX_PHYSICS_HZ, reason="Hz; it must divide physics_hz and the on-board rate"),
    Arg("physics_hz", "integer", lo=1, hi=MAX_PHYSICS_HZ, reason="Hz, the RK4 rate (default 1000)"),
    Arg("tracking_scale", "number", lo=1e-3, hi=100.0,
        reason="m: reward_tracking = exp(-|e| / scale) is 0 beyond sensor noise below 1 mm and ~1 across any arena above 100 m"),
    Arg("effort_weight", "number", lo=0.0, hi=1e3, reason="reward terms are O(1) per step; beyond 1000 the effort term drowns tracking"),
    Arg("tilt_weight", "number", lo=0.0, hi=1e3, reason="reward terms are O(1) per step; beyond 1000 the tilt term drowns tracking"),
    Arg("arena", "vector", shape=(3,), lo=0.0, lo_open=True, hi=MAX_ARENA, none=True,
        reason="m: half-x, half-y, height; positions beyond 10 km are a blow-up"),
    Arg("max_tilt", "number", lo=0.0, lo_open=True, hi=math.pi, reason="rad, the tilt that ends an episode"),
    Arg("residual_scale", "number", lo=0.0, lo_open=True, hi=2.0,
        reason="fraction of the thrust_torque range (residual: at 2 it reaches every command from any baseline value; "
               "beyond it only saturates) or of g (residual_acceleration: 2 g is past every saturation of the position loop)"),
    Arg("render_size", "vector", shape=(2,), lo=16, hi=4096, integral=True, reason="(width, height) pixels"),
    Arg("render_mode", "choice", choices=("human", "rgb_array"), none=True),
    Arg("num_envs", "integer", lo=1, hi=MAX_NUM_ENVS, reason="worlds of the batch"),
)


# The reset options of the single-agent envs (the multi-agent env shares every entry but "start").
_POS_REASON = ("m, world frame, every foot above the floor (outside the arena the episode ends at its first step; "
               "beyond 1000 m the observation loses float32 resolution)")
RESET_ARGS = table(
    Arg("start", "choice", choices=STARTS, what="reset option"),
    Arg("position", "vector", shape=(3,), lo=-MAX_ARENA, hi=MAX_ARENA, what="reset option", reason=_POS_REASON),
    Arg("velocity", "vector", shape=(3,), lo=-MAX_START_SPEED, hi=MAX_START_SPEED, what="reset option",
        reason=f"m/s, speed at most {MAX_START_SPEED:g} m/s: above the terminal descent (6.4 m/s) and 6x a hand throw"),
    Arg("tilt", "vector", shape=(2,), lo=-math.pi, hi=math.pi, what="reset option",
        reason="rad, roll and pitch (ZYX Euler); past max_tilt the episode ends flipped at its first step"),
    Arg("yaw", "vector", shape=(), lo=-MAX_START_ANGLE, hi=MAX_START_ANGLE, what="reset option", reason="rad; wrap it"),
    Arg("yaw_rate", "vector", shape=(), lo=-MAX_START_YAW_RATE, hi=MAX_START_YAW_RATE, what="reset option",
        reason="rad/s: 1.7x the paper's 35 rad/s relaxed-hover spin, the spin at full thrust"),
)


def check_options_type(options) -> dict:
    """``options`` as a dict (``None``: empty); anything but a mapping is refused."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"reset options must be a dict (option -> value) or None, got {options!r} "
                         f"({type(options).__name__})")
    return dict(options)


# Half-width of the roll / pitch the starts draw, rad (as :func:`splitflyer_env.envs.episode.draw_start`).
START_TILT = {"hover": 0.05, "hand_throw": 0.3, "launch_platform": 0.0}


def check_max_tilt(start: str, max_tilt: float, what: str) -> None:
    """``ValueError`` if ``start`` draws tilts past ``max_tilt`` (episodes would end flipped at once)."""
    t = START_TILT[start]
    drawn = math.acos(math.cos(t) ** 2)  # tilt of the corner roll = pitch = t
    if max_tilt <= drawn:
        raise ValueError(f"{what}: max_tilt={max_tilt:.4g} rad is not above the tilt the {start!r} start draws "
                         f"(roll and pitch up to +-{t:g} rad: {drawn:.4g} rad); such episodes would end flipped at once")


def _lowest_foot(pos: np.ndarray, roll: np.ndarray, pitch: np.ndarray, feet: np.ndarray) -> np.ndarray:
    """(k,) height of the lowest foot (yaw does not move the feet vertically: z row of Rz Ry Rx)."""
    zrow = np.stack([-np.sin(pitch), np.cos(pitch) * np.sin(roll), np.cos(pitch) * np.cos(roll)], axis=1)
    return pos[:, 2] + np.min(zrow @ feet.T, axis=1)


def check_start_pose(pos: np.ndarray, rpy: np.ndarray, vel: np.ndarray, feet: np.ndarray, arena, max_tilt: float,
                     given, drawn_tilt: float = 0.0, what: str = "reset option") -> None:
    """``ValueError`` unless the start poses (k, 3) are possible: every foot above the floor and
    slower than ``MAX_START_SPEED`` (a start outside the arena or tilted past ``max_tilt`` is a
    possible state: that episode ends at its first step with the flag, as a test of the flag may
    want; ``given``:
    the option names that set them, for the message). Unless ``"tilt"`` is given, the feet are
    checked at every corner of the drawn roll / pitch range +-``drawn_tilt`` (the answer does not
    depend on the draw)."""
    if "tilt" in given or drawn_tilt == 0.0:
        foot_z = _lowest_foot(pos, rpy[:, 0], rpy[:, 1], feet)
    else:
        t = drawn_tilt
        foot_z = np.min([_lowest_foot(pos, np.full(len(pos), a), np.full(len(pos), b), feet)
                         for a in (-t, 0.0, t) for b in (-t, 0.0, t)], axis=0)
    names = "/".join(n for n in ("position", "tilt", "yaw") if n in given) or "position"
    j = int(np.argmin(foot_z))
    if foot_z[j] < -1e-9:
        tilt = "" if "tilt" in given or drawn_tilt == 0.0 else f" with the start's drawn roll / pitch up to {drawn_tilt:g} rad"
        raise ValueError(
            f"{what} {names}: the start at position {pos[j].tolist()} m{tilt} puts a foot {-foot_z[j] * 1e3:.3g} mm "
            f"under the floor (z = 0); give a z that keeps every foot above it (the resting height on the feet, "
            f"upright: {-float(np.min(feet[:, 2])):.3g} m)")
    speed = np.linalg.norm(vel, axis=1)
    if np.any(speed > MAX_START_SPEED):
        j = int(np.argmax(speed))
        raise ValueError(f"{what} velocity={vel[j].tolist()} m/s has speed {speed[j]:.4g} m/s > {MAX_START_SPEED:g} m/s "
                         "(above the vehicle's terminal descent, 6.4 m/s, and 6x a hand throw)")


def _start_box(start: str, p0: np.ndarray, rest_z: float) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) corners of the box the drawn start position of ``start`` lies in, for a
    reference start ``p0`` (the ranges of :func:`~splitflyer_env.envs.episode.draw_start`)."""
    p0 = np.asarray(p0, dtype=float)
    if start == "hover":  # p0 + U(-0.1, 0.1), z >= 0.3 m
        lo, hi = p0 - 0.1, p0 + 0.1
        lo[2], hi[2] = max(lo[2], 0.3), max(hi[2], 0.3)
    elif start == "hand_throw":  # x, y: p0 + U(-0.2, 0.2); z: max(p0_z, 1) + U(-0.2, 0.2)
        lo, hi = p0 - 0.2, p0 + 0.2
        z = max(p0[2], 1.0)
        lo[2], hi[2] = z - 0.2, z + 0.2
    else:  # launch_platform: on the floor below p0
        lo, hi = p0.copy(), p0.copy()
        lo[2] = hi[2] = rest_z
    return lo, hi


def check_in_arena(what: str, lo, hi, arena, floor: float = 0.0) -> None:
    """``ValueError`` unless the box [lo, hi] lies inside the arena (|x| <= half_x, |y| <= half_y,
    floor <= z <= height): a body outside it ends its episode at the first step."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    ax, ay, az = arena
    if max(abs(lo[0]), abs(hi[0])) > ax or max(abs(lo[1]), abs(hi[1])) > ay or hi[2] > az or lo[2] < floor:
        raise ValueError(
            f"{what} reaches x in [{lo[0]:.3g}, {hi[0]:.3g}], y in [{lo[1]:.3g}, {hi[1]:.3g}], z in [{lo[2]:.3g}, "
            f"{hi[2]:.3g}] m, outside the arena |x| <= {ax:g}, |y| <= {ay:g}, {floor:.3g} <= z <= {az:g} m "
            f"(arena=(half_x, half_y, height)): every such episode would end out of the arena at its first steps"
        )


def _parse_sensors(sensor_noise, control_hz: int) -> SensorParams:
    if sensor_noise is True:
        return SensorParams(mocap_hz=float(control_hz))
    if sensor_noise is False or sensor_noise is None:
        return SensorParams.noiseless(mocap_hz=float(control_hz))
    if isinstance(sensor_noise, SensorParams):
        if sensor_noise.mocap_hz != control_hz:
            raise ValueError(f"sensor_noise.mocap_hz={sensor_noise.mocap_hz} must equal control_hz={control_hz} "
                             "(the rig samples mocap once per control tick)")
        return sensor_noise
    raise ValueError(f"sensor_noise must be a bool or a SensorParams, got {sensor_noise!r}")


def parse_rates(control_hz, physics_hz) -> RateConfig:
    """The env's rates from the user's ``control_hz`` / ``physics_hz`` (on-board: max(200, control_hz),
    paper: 200 Hz), with a message that names the user's arguments."""
    control_hz = ARGS["control_hz"].parse(control_hz)
    physics_hz = ARGS["physics_hz"].parse(physics_hz)
    onboard = max(200, control_hz)
    if physics_hz % onboard or physics_hz % control_hz or onboard % control_hz:
        raise ValueError(
            f"control_hz={control_hz} and physics_hz={physics_hz} do not fit: the on-board loop runs at "
            f"max(200, control_hz) = {onboard} Hz (paper: 200 Hz torque generation), which must be a multiple of "
            f"control_hz, and physics_hz must be a multiple of both (e.g. control_hz 50 / 100 / 200 / 500 / 1000 "
            f"with physics_hz 1000)")
    return RateConfig(physics_hz=physics_hz, control_hz=control_hz, onboard_hz=onboard)


def parse_episode_steps(episode_length, max_episode_steps, control_hz: int, default_length: float) -> int:
    """Control steps of an episode from ``episode_length`` (s) or ``max_episode_steps``."""
    episode_length = ARGS["episode_length"].parse(episode_length)
    max_episode_steps = ARGS["max_episode_steps"].parse(max_episode_steps)
    if max_episode_steps is not None:
        if episode_length is not None:
            raise ValueError("give episode_length (s) or max_episode_steps, not both")
        return max_episode_steps
    length = default_length if episode_length is None else episode_length
    steps = int(round(length * control_hz))
    if steps < 1:
        raise ValueError(f"episode_length={episode_length!r} s is shorter than half a control period "
                         f"(1 / control_hz = {1.0 / control_hz:g} s): the episode would have no step")
    return steps


def parse_lookahead(lookahead, control_hz: int) -> tuple[int, ...]:
    if is_number(lookahead):
        lookahead = (lookahead,)
    la = ARGS["lookahead"].parse(lookahead)
    la = np.zeros(0) if la is None else la
    return tuple(max(1, int(round(v * control_hz))) for v in la)


def parse_arena(arena) -> tuple[float, float, float]:
    arena = ARGS["arena"].parse(arena)
    if arena is None:
        return (float(ARENA_HALF_EXTENT[0]), float(ARENA_HALF_EXTENT[1]), float(ARENA_HEIGHT))
    return tuple(float(v) for v in arena)


def parse_render_size(render_size) -> tuple[int, int]:
    width, height = (int(v) for v in ARGS["render_size"].parse(render_size))
    return width, height


def make_config(
    vehicle: str,
    *,
    module: str = "cw",
    params=None,
    task: str = "hover",
    trajectory: str | None = None,
    trajectory_kwargs: dict | None = None,
    hover_position=(0.0, 0.0, 1.0),
    start: str | None = None,
    action_type: str = "thrust_torque",
    sensor_noise=True,
    domain_randomization=False,
    episode_length: float | None = None,
    max_episode_steps: int | None = None,
    lookahead=(0.25, 0.5),
    control_hz: int = 100,
    physics_hz: int = 1000,
    tracking_scale: float = 0.2,
    effort_weight: float = 0.05,
    tilt_weight: float = 0.1,
    arena=None,
    max_tilt: float = math.pi / 2,
    residual_scale: float = 0.25,
    baseline_gains=None,
    render_size=(400, 400),
    physics="paper",
    disturbance=None,
) -> EnvConfig:
    """Validate the env arguments (documented in the env class docstrings; ranges in :data:`ARGS`)."""
    A = ARGS
    A["vehicle"].parse(vehicle)
    is_quad = vehicle == "quadcopter"
    if is_quad:
        if params is None:
            params = QuadParams()
        if not isinstance(params, QuadParams):
            raise ValueError(f"params of the quadcopter must be QuadParams, got {type(params).__name__}")
    else:
        A["module"].parse(module)
        if params is None:
            params = BicopterParams.cw() if module == "cw" else BicopterParams.ccw()
        if not isinstance(params, BicopterParams):
            raise ValueError(f"params of the bicopter must be BicopterParams, got {type(params).__name__}")
        if params.spin_dir != (1 if module == "cw" else -1):
            raise ValueError(f"params.spin_dir={params.spin_dir:+d} does not match module={module!r}")
    A["task"].parse(task)
    A["trajectory"].parse(trajectory)
    trajectory_kwargs = dict(A["trajectory_kwargs"].parse(trajectory_kwargs) or {})
    hp = A["hover_position"].parse(hover_position)
    if task == "hover":
        if trajectory is not None:
            raise ValueError("trajectory is only used with task='track' (task='hover' holds hover_position)")
        trajectory = "hover_point"
        trajectory_kwargs = {"center": tuple(float(v) for v in hp), **trajectory_kwargs}
    else:
        trajectory = "circle" if trajectory is None else trajectory
        if not np.array_equal(hp, (0.0, 0.0, 1.0)):
            raise ValueError("hover_position is only used with task='hover' (task='track' follows trajectory; "
                             "move it with trajectory_kwargs, e.g. center=...)")
    phased = trajectory in ("hover", "circle", "ellipse", "figure8")
    rest_z = float(-np.min(params.feet[:, 2]))
    if phased and "start_z" not in trajectory_kwargs:
        # take off from / land at the height of the centre of mass standing on the floor
        trajectory_kwargs["start_z"] = rest_z
    start_mix: tuple[str, ...] = ()
    if isinstance(start, (tuple, list)):
        # a mixture: each episode draws its start kind uniformly from these
        if not start or len(set(start)) != len(start):
            raise ValueError(f"start as a sequence must list distinct start kinds of {list(STARTS)}, got {start!r}")
        for s in start:
            if s is None:
                raise ValueError(f"start as a sequence must list start kinds of {list(STARTS)}, got {start!r}")
            A["start"].parse(s)
        start_mix = tuple(start) if len(start) > 1 else ()
        start = start[0]
    A["start"].parse(start)
    if start is None:
        start = "launch_platform" if phased else "hover"
    A["action_type"].parse(action_type)
    rates = parse_rates(control_hz, physics_hz)
    sensors = _parse_sensors(sensor_noise, rates.control_hz)
    dr = DomainRandomization.parse(domain_randomization)
    if baseline_gains is not None:
        if action_type not in BASELINE_ACTION_TYPES:
            raise ValueError("baseline_gains is only used with action_type='residual' or 'residual_acceleration', "
                             f"got action_type={action_type!r}")
        from ..controllers.bicopter import BicopterGains
        from ..controllers.quad import QuadGains

        want = QuadGains if is_quad else BicopterGains
        if not isinstance(baseline_gains, want):
            raise ValueError(f"baseline_gains of the {vehicle} must be a {want.__name__} or None, "
                             f"got {type(baseline_gains).__name__}")
    # episode length: phased paper flights run to their end (25 s); everything else 10 s
    traj = _make_reference(trajectory, trajectory_kwargs)
    default_length = 10.0
    if phased:
        default_length = 25.0
        if {"t_takeoff", "t_hover_before", "t_loop", "t_hover_after", "t_landing"} & set(trajectory_kwargs):
            default_length = traj.duration
    steps = parse_episode_steps(episode_length, max_episode_steps, rates.control_hz, default_length)
    la_steps = parse_lookahead(lookahead, rates.control_hz)
    arena = parse_arena(arena)
    max_tilt = A["max_tilt"].parse(max_tilt)
    for s in start_mix or (start,):
        check_max_tilt(s, max_tilt, "max_tilt")
    width, height = parse_render_size(render_size)
    # ---- the physics this config builds is integrable, every randomised world included
    physics = PhysicsModel.parse(physics)
    check_integrable(params, rates.physics_hz, physics, what="params")
    if dr is not None:
        dr.check_fits(params, rates.physics_hz)
        dr.check_sensors(sensors)
    # ---- the task fits the arena: the reference and the drawn starts lie inside it
    if task == "hover":
        if hp[2] < rest_z:
            raise ValueError(f"hover_position z={hp[2]:g} m is below the {vehicle}'s resting height {rest_z:g} m "
                             "(its centre of mass standing on the floor): the set point cannot be reached")
        check_in_arena(f"hover_position={tuple(float(v) for v in hp)}", hp, hp, arena)
    _check_reference_in_arena(trajectory, trajectory_kwargs, traj, steps + max(la_steps, default=0) + 1,
                              1.0 / rates.control_hz, arena)
    p0s = _reference_starts(trajectory, traj)
    for s in start_mix or (start,):
        lo, hi = _start_box(s, p0s[0], rest_z)
        lo2, hi2 = _start_box(s, p0s[1], rest_z)
        check_in_arena(f"the {s!r} start (drawn around the reference start)", np.minimum(lo, lo2), np.maximum(hi, hi2),
                       arena)
    return EnvConfig(
        vehicle=vehicle,
        params=params,
        task=task,
        trajectory=trajectory,
        trajectory_kwargs=trajectory_kwargs,
        start=start,
        action_type=action_type,
        sensors=sensors,
        domain_randomization=dr,
        rates=rates,
        max_episode_steps=steps,
        lookahead_steps=la_steps,
        tracking_scale=A["tracking_scale"].parse(tracking_scale),
        effort_weight=A["effort_weight"].parse(effort_weight),
        tilt_weight=A["tilt_weight"].parse(tilt_weight),
        arena=arena,
        max_tilt=max_tilt,
        residual_scale=A["residual_scale"].parse(residual_scale),
        baseline_gains=baseline_gains,
        render_size=(width, height),
        physics=physics,
        disturbance=Disturbance.parse(disturbance),
        start_mix=start_mix,
    )


def _make_reference(trajectory: str, kwargs: dict):
    """The reference trajectory (one world for ``"random"``), with the kwargs' errors named."""
    from ..trajectories import make_trajectory

    extra = {"num_worlds": 1, "rng": np.random.default_rng(0)} if trajectory == "random" else {}
    try:
        return make_trajectory(trajectory, **extra, **kwargs)
    except (TypeError, ValueError) as err:
        raise ValueError(f"trajectory_kwargs {kwargs!r} do not fit trajectory={trajectory!r}: {err}") from None


def _reference_starts(trajectory: str, traj) -> tuple[np.ndarray, np.ndarray]:
    """Two corners of the box of possible reference start points (equal for a fixed trajectory)."""
    if trajectory == "random":
        c, h = np.asarray(traj.center, dtype=float), np.asarray(traj.half_extent, dtype=float)
        return c - h, c + h
    p = np.asarray(traj(np.zeros(1))[0][0], dtype=float)
    return p, p


REFERENCE_CHECK_ROWS = 20_000  # control steps checked one by one from the start (200 s at 100 Hz), then 2000 spread over the rest


def _check_reference_in_arena(trajectory: str, kwargs: dict, traj, rows: int, dt: float, arena) -> None:
    """``ValueError`` if the reference leaves the arena during the episode (then the body, following
    it, would): every row of the first :data:`REFERENCE_CHECK_ROWS`, then 2000 spread over the rest
    (fixed trajectories); the centre +- half_extent box (``"random"``)."""
    if trajectory == "random":
        lo, hi = _reference_starts(trajectory, traj)
        check_in_arena("trajectory 'random' (center +- half_extent)", lo, hi, arena)
        return
    steps = np.arange(min(rows, REFERENCE_CHECK_ROWS))
    if rows > REFERENCE_CHECK_ROWS:
        steps = np.concatenate([steps, np.linspace(REFERENCE_CHECK_ROWS, rows - 1, 2000).round()])
    p = np.asarray(traj(steps * dt)[0], dtype=float)
    what = f"the reference of trajectory={trajectory!r}" + (f" with {kwargs!r}" if kwargs else "")
    check_in_arena(what, p.min(axis=0), p.max(axis=0), arena)


MAX_SEED = 2**64 - 1


def check_seed(seed, n: int | None = None) -> None:
    """``ValueError`` unless ``seed`` is None or a non-negative int (``n``: or a list of ``n`` of
    those and Nones, one per world)."""
    spec = Arg("seed", "integer", lo=0, hi=MAX_SEED, none=True, reason="numpy seeds are non-negative")
    if n is not None and isinstance(seed, (list, tuple, np.ndarray)):
        if len(seed) != n:
            raise ValueError(f"seed must be None, an int or a list of {n} seeds (one per world), got {len(seed)} seeds")
        for s in seed:
            spec.parse(s.item() if isinstance(s, np.generic) else s)
        return
    spec.parse(seed)


def gym_make_time_limit() -> int | None:
    """The ``max_episode_steps`` given to a ``gymnasium.make`` that is constructing an env right now
    (``None``: not called from ``gymnasium.make``, or no limit given, or ``-1``).

    ``gymnasium.make(id, max_episode_steps=N)`` does not pass N to the env: it wraps the env in a
    ``TimeLimit(N)`` over the env's own limit (``episode_length``, default 10 s), which could then
    end episodes before N. ``gymnasium.make_vec`` and the env classes take N as the env's own
    limit. To give N one meaning, the env reads it from ``gymnasium.make``'s frame (found by
    identity of its code object) and takes it as its own limit: both limits then end the episode
    at step N, the same step as in ``make_vec``.
    """
    import sys

    import gymnasium.envs.registration as reg

    code = reg.make.__code__
    frame = sys._getframe(1)
    for _ in range(12):
        frame = frame.f_back
        if frame is None:
            return None
        if frame.f_code is code:
            n = frame.f_locals.get("max_episode_steps")
            if n is None or n == -1:
                return None
            return ARGS["max_episode_steps"].parse(n)
    return None


def config_arg_names(vehicle: str) -> list[str]:
    """Valid keyword arguments of the env constructor for ``vehicle``."""
    import inspect

    names = [p for p in inspect.signature(make_config).parameters if p != "vehicle"]
    if vehicle == "quadcopter":
        names.remove("module")
    return names + ["render_mode"]
