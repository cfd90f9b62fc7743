"""The module task's arguments, declared once for every SplitFlyer env.

The argument table :data:`ARGS` (kind, range and the reason for the range of every argument of
the single-agent, vector and multi-agent envs), the domain-randomisation ranges
(:class:`DomainRandomization`) and :class:`ModuleTaskConfig`, the fields every env's config
shares: the single-agent :class:`~splitflyer_env.envs.config.EnvConfig` and the multi-agent
:class:`~splitflyer_env.multiagent.core.MultiAgentConfig` are this plus their own fields, and
:func:`parse_module_task` parses the shared ones for both. Unknown arguments raise
:class:`UnknownArgumentError` (both a ``TypeError`` and a ``ValueError``) listing the valid ones.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields

import numpy as np

from .._args import Arg, is_number, table
from ..disturbance import Disturbance
from ..limits import check_integrable, check_sensor_params
from ..params import PhysicsModel, QuadParams, RateConfig
from ..sensors import MAX_MOCAP_LATENCY, SensorParams
from ..trajectories import ARENA_HALF_EXTENT, ARENA_HEIGHT, TRAJECTORY_NAMES
from .safety import SAFETY_FILTERS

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



@dataclass(frozen=True, kw_only=True)
class ModuleTaskConfig:
    """The parsed fields of the module task that every env shares (:func:`parse_module_task`):
    the action type, sensors, randomisation, disturbance, physics, rates, episode length, the
    look-ahead, the reward weights and the termination limits."""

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
    render_size: tuple[int, int]
    physics: PhysicsModel = PhysicsModel()  # the simulator's effects (physics=; default the paper's)
    disturbance: Disturbance = Disturbance()  # the report's lab air-flow force (disturbance=; default off)
    safety: str | None = None  # the residual's safety layer (safety=; splitflyer_env.task.safety), None: off

    @property
    def control_dt(self) -> float:
        return 1.0 / self.rates.control_hz

    def replace(self, **changes):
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
    Arg("safety", "choice", choices=SAFETY_FILTERS, none=True),
    Arg("num_envs", "integer", lo=1, hi=MAX_NUM_ENVS, reason="worlds of the batch"),
)


# The reset options of the single-agent envs (the multi-agent env shares every entry but "start").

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


def parse_module_task(*, action_type, sensor_noise, domain_randomization, rates: RateConfig, max_episode_steps: int,
                      lookahead, tracking_scale, effort_weight, tilt_weight, arena, max_tilt, residual_scale,
                      render_size, physics, disturbance, safety=None, action_types=ACTION_TYPES) -> dict:
    """The shared fields of :class:`ModuleTaskConfig`, parsed and validated (ranges in :data:`ARGS`);
    ``action_types``: those the calling env flies. The caller checks what depends on its bodies
    (:meth:`DomainRandomization.check_fits`, the arena layout)."""
    if action_type not in action_types:
        ARGS["action_type"].parse(action_type)  # names the valid ones of the table, or ...
        raise ValueError(f"action_type must be one of {list(action_types)}, got {action_type!r}")
    ARGS["safety"].parse(safety)
    if safety is not None and action_type != "residual_acceleration":
        raise ValueError(f"safety={safety!r} filters the position-loop residual: it needs "
                         f"action_type='residual_acceleration', got action_type={action_type!r}")
    sensors = _parse_sensors(sensor_noise, rates.control_hz)
    dr = DomainRandomization.parse(domain_randomization)
    if dr is not None:
        dr.check_sensors(sensors)
    return dict(
        action_type=action_type, sensors=sensors, domain_randomization=dr, rates=rates,
        max_episode_steps=max_episode_steps, lookahead_steps=parse_lookahead(lookahead, rates.control_hz),
        tracking_scale=ARGS["tracking_scale"].parse(tracking_scale),
        effort_weight=ARGS["effort_weight"].parse(effort_weight), tilt_weight=ARGS["tilt_weight"].parse(tilt_weight),
        arena=parse_arena(arena), max_tilt=ARGS["max_tilt"].parse(max_tilt),
        residual_scale=ARGS["residual_scale"].parse(residual_scale), render_size=parse_render_size(render_size),
        physics=PhysicsModel.parse(physics), disturbance=Disturbance.parse(disturbance), safety=safety,
    )
