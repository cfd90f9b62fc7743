"""The batched task behind the multi-agent SplitFlyer env: W arenas x K robots x 2 module agents.

:class:`MultiAgentTaskCore` runs a :class:`~splitflyer_env.world.SplitFlyerWorld` of R = W K
robots and does, for all of them at once: the episode layer (start states, the split schedule,
domain randomisation, random streams) and the task layer (each agent's reference, action ->
command, reward terms, termination, observation). The PettingZoo env (W = 1) and the batched
multi-agent vector env only arrange these calls, so world w of a batch behaves exactly as a
single env given the same generator.

Agents are (robot, module) slots: module 0 is Bicopter-CW (delta = +1), module 1 Bicopter-CCW.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .._args import Arg, table
from .._jit import entry_point
from .._snapshot import capture, restore
from ..controllers import firmware as FW
from ..controllers.bicopter import BicopterGains
from ..controllers.mode import BICOPTER
from ..controllers.quad import QuadGains, mixer_inverse
from ..controllers.stack import ModuleFlightSoftware, _default_map
from ..dynamics import PARALLEL_MIN_WORLDS
from ..limits import check_integrable
from ..params import QuadParams, RateConfig
from ..rig import Measurement
from ..sensors import yaw_from_rotation
from ..sim import quat_from_euler, yaw_quaternion
from ..task import episode
from ..task._rng import PerWorldNormal
from ..task.config import ARGS, MAX_ARENA, ModuleTaskConfig, parse_episode_steps, parse_module_task
from ..task.episode import PLATFORM_SPIN
from ..task.observation import MULTIAGENT_EXTRAS, SPLIT_REQUEST_EXTRA, ObsLayout
from ..task.options import RESET_ARGS, START_TILT, check_in_arena, check_max_tilt, check_start_pose, parse_reset_options
from ..task.options import RESET_OPTIONS as TASK_RESET_OPTIONS
from ..task.safety import apply_safety
from ..task.terms import COLLISION_FLAG, T_DOCKING, T_REDOCKED, T_REWARD, T_SIZE, task_constants
from ..task.terms import TERM_FLAGS as TASK_TERM_FLAGS
from ..task.terms import TERM_FLOATS as TASK_TERM_FLOATS
from ..task.weather import Weather
from ..trajectories import PATH_SHAPES, PhasedTrajectory, path_box, path_offsets
from ..world import MODULE_HALF_HEIGHT, N_MODULES, SplitFlyerWorld, rest_height
from . import _kernels as KN
from . import _plans as PL

SPLITS = ("never", "ground", "midair", "start_split", "midair_redock", "start_split_dock")
MIDAIR_SPLITS = ("midair", "midair_redock")  # start docked, release at split_time (or on request)
START_SPLITS = ("start_split", "start_split_dock")  # two bicopters from the first step
REDOCK_SPLITS = ("midair_redock", "start_split_dock")  # the modules come back and re-dock
ACTION_TYPES = ("motor", "thrust_torque", "residual", "residual_acceleration")  # every type of the single-agent envs
RESET_OPTIONS = (*TASK_RESET_OPTIONS, "split_time")
MODULE_NAMES = ("cw", "ccw")

# the paper's sequential experiment, as the "ground" schedule (times in s; our choice, as scenarios.sequential)
GROUND_PREROLL = 1.0  # s idle on the floor / on the platform before each take-off (paper: spin-up, mode detection)
GROUND_QUAD = dict(t_takeoff=3.0, t_hover_before=4.0, t_loop=0.0, t_hover_after=2.0, t_landing=3.0)
GROUND_SETTLE = 2.0  # s on the floor after the quadcopter's landing reference, before the split
GROUND_BICOPTER = dict(t_takeoff=3.0, t_hover_before=3.0, t_loop=14.0, t_hover_after=3.0, t_landing=3.0)
GROUND_CIRCLE_RADIUS = 0.3  # m, as scenarios.sequential
MIDAIR_SETTLE = 1.0  # s after a mid-air split: the references spread vertically (minimum jerk) ...
MIDAIR_SPREAD = 0.1  # m ... the upper module up, the lower down, beyond their docked offsets
MIDAIR_MOVE = 2.0  # s, then a minimum-jerk move of each module's reference to its own hover point
REDOCK_HOLD = 1.0  # s at the own hover points before the return (midair_redock: after the spread and the move)
APPROACH_MOVE = 2.0  # s, minimum jerk back: the upper (CW) module to its docked point, the lower below its own
APPROACH_DEPTH = 0.25  # m below its docked point the lower (CCW) module starts its rise (out of the strongest wake)
APPROACH_SPEED = 0.1  # m/s, the lower module's closing speed in the rise (a third of the latch's relative_speed)
DOCKING_BONUS = 10.0  # reward of each agent at the step its robot re-docks (the approach's success)
LAND_SINK_RATE = 0.3  # m/s, reference descent below the floor after a landing (as scenarios: beats the ground-effect cushion)
SPLIT_TIME_NONE = -1.0  # observation value of "time to the scheduled split" when none is scheduled
PATH_RADIUS = 0.3  # m, default size of robot_path / module_path (our choice: inside the 3 x 3 m arena beside a 1 m separation)
PATH_SPEED = 0.3  # m/s, default path speed (our choice: about the paper flights' 0.26-0.42 m/s, trajectories)
GOAL_LAYOUTS = ("beside", "swap")  # the modules' own points: beside their robot, or across the row (see module_goal)
LANE_SPACING = 0.15  # m, default height step between the robots' goal lanes of goal_layout="swap" (our choice:
# 5 module heights, so the crossing modules pass 7.5 cm apart vertically at the closest, with two robots)
MODULE_PATH_SPLITS = ("midair", "start_split")  # module_path: after the move to the own point / from the start


@dataclass(frozen=True, kw_only=True)
class MultiAgentConfig(ModuleTaskConfig):
    """Parsed arguments of the multi-agent env (see :mod:`splitflyer_env.splitflyer_v0`): the module
    task's shared fields (:class:`~splitflyer_env.task.config.ModuleTaskConfig`, parsed by the same
    :func:`~splitflyer_env.task.config.parse_module_task` as the single-agent envs') plus the
    robots, their split schedule and their layout."""

    params: QuadParams
    split: str
    split_time: float
    split_on_request: bool
    num_robots: int
    hover_position: tuple[float, float, float]
    separation: float
    robot_spacing: float
    ground_effect: bool
    robot_path: str = "hover"
    module_path: str = "hover"
    path_radius: float = PATH_RADIUS
    path_speed: float = PATH_SPEED
    goal_layout: str = "beside"
    lane_spacing: float = LANE_SPACING
    baseline_gains: tuple = (None, None)  # (BicopterGains | None, QuadGains | None) of the built-in baseline


def make_multiagent_config(
    *,
    split: str = "midair",
    split_time: float | None = None,
    split_on_request: bool = False,
    action_type: str = "thrust_torque",
    num_robots: int = 1,
    params: QuadParams | None = None,
    sensor_noise=True,
    domain_randomization=False,
    episode_length: float | None = None,
    max_episode_steps: int | None = None,
    hover_position=(0.0, 0.0, 1.0),
    separation: float = 1.0,
    robot_spacing: float = 0.8,
    lookahead=(0.25, 0.5),
    tracking_scale: float = 0.2,
    effort_weight: float = 0.05,
    tilt_weight: float = 0.1,
    arena=None,
    max_tilt: float = math.pi / 2,
    residual_scale: float = 0.25,
    ground_effect: bool = True,
    render_size=(400, 400),
    physics="paper",
    disturbance=None,
    safety=None,
    robot_path: str = "hover",
    module_path: str = "hover",
    path_radius: float | None = None,
    path_speed: float | None = None,
    goal_layout: str = "beside",
    lane_spacing: float | None = None,
    baseline_gains=None,
) -> MultiAgentConfig:
    """Validate the multi-agent env's arguments (documented in :mod:`splitflyer_env.splitflyer_v0`;
    ranges in :data:`MA_ARGS`, which shares its common entries with the single-agent envs)."""
    A = MA_ARGS
    A["split"].parse(split)
    A["action_type"].parse(action_type)
    params = A["params"].parse(params) or QuadParams()
    num_robots = A["num_robots"].parse(num_robots)
    split_on_request = A["split_on_request"].parse(split_on_request)
    if split_on_request and split not in MIDAIR_SPLITS:
        raise ValueError(f"split_on_request=True needs split='midair' or 'midair_redock', got split={split!r}")
    ground_total = GROUND_PREROLL + sum(GROUND_QUAD.values()) + GROUND_SETTLE
    split_time = A["split_time"].parse(split_time)
    split_time_given = split_time is not None
    if split_time is None:
        split_time = {"midair": 3.0, "midair_redock": 3.0, "ground": ground_total}.get(split, math.inf)
        if split in MIDAIR_SPLITS and split_on_request:
            split_time = math.inf  # only on request
    elif split not in MIDAIR_SPLITS:
        raise ValueError(f"split_time is only used with split='midair' or 'midair_redock', got split={split!r}")
    rates = RateConfig()
    # re-docking: the return, the rise and 5 s after it (to dock late and to fly docked)
    dock_phase = APPROACH_MOVE + APPROACH_DEPTH / APPROACH_SPEED + 5.0
    default_length = {"ground": ground_total + GROUND_PREROLL + sum(GROUND_BICOPTER.values()) + 2.0,
                      "midair_redock": 3.0 + MIDAIR_SETTLE + MIDAIR_MOVE + REDOCK_HOLD + dock_phase,
                      "start_split_dock": REDOCK_HOLD + dock_phase}.get(split, 10.0)
    steps = parse_episode_steps(episode_length, max_episode_steps, rates.control_hz, default_length)
    shared = parse_module_task(
        action_type=action_type, sensor_noise=sensor_noise, domain_randomization=domain_randomization, rates=rates,
        max_episode_steps=steps, lookahead=lookahead, tracking_scale=tracking_scale, effort_weight=effort_weight,
        tilt_weight=tilt_weight, arena=arena, max_tilt=max_tilt, residual_scale=residual_scale,
        render_size=render_size, physics=physics, disturbance=disturbance, safety=safety,
        action_types=ACTION_TYPES)
    hp = A["hover_position"].parse(hover_position)
    if hp[2] <= 0.1:
        raise ValueError(f"hover_position must be 3 finite numbers with z > 0.1 m, got {hover_position!r}")
    arena = shared["arena"]
    check_max_tilt("hover", shared["max_tilt"], "max_tilt")  # the robots' starts draw roll / pitch U(-0.05, 0.05)
    separation = A["separation"].parse(separation)
    robot_spacing = A["robot_spacing"].parse(robot_spacing)
    ground_effect = A["ground_effect"].parse(ground_effect)
    # ---- the physics is integrable (docked body and each module, every randomised draw included)
    # what the world's rigs integrate: the chosen model, ground effect as ``ground_effect`` says
    integrated = dataclasses.replace(shared["physics"], ground_effect=ground_effect)
    for body, what in ((params, "params"), (params.cw, "params.cw"), (params.ccw, "params.ccw")):
        check_integrable(body, rates.physics_hz, integrated, what=what)
    dr = shared["domain_randomization"]
    if dr is not None:
        dr.check_fits(params, rates.physics_hz)
    # ---- the schedule happens and the layout fits: no split_time given past the episode's end, no bodies
    # colliding at the start, every reference and start inside the arena
    if split_time_given and math.isfinite(split_time) and split_time >= steps / rates.control_hz:
        raise ValueError(f"split_time={split_time:g} s is not before the end of the episode ({steps / rates.control_hz:g} s): "
                         "the split would never happen (use split='never', or split_time=inf with split_on_request)")
    paths = _parse_paths(split, robot_path, module_path, path_radius, path_speed, goal_layout, lane_spacing)
    gains = _parse_baseline_gains(baseline_gains, shared["action_type"])
    _check_layout(params, split, num_robots, hp, separation, robot_spacing, arena, **paths)
    return MultiAgentConfig(
        **shared, params=params, split=split, split_time=float(split_time), split_on_request=split_on_request,
        num_robots=num_robots, hover_position=tuple(float(v) for v in hp), separation=separation,
        robot_spacing=robot_spacing, ground_effect=ground_effect, **paths, baseline_gains=gains,
    )


def _parse_paths(split, robot_path, module_path, path_radius, path_speed, goal_layout, lane_spacing) -> dict:
    """The moving references and the goal layout (see :mod:`splitflyer_env.splitflyer_v0`): each only
    where the schedule has it, its size arguments only with it (refused otherwise, not ignored)."""
    A = MA_ARGS
    robot_path = A["robot_path"].parse(robot_path)
    module_path = A["module_path"].parse(module_path)
    goal_layout = A["goal_layout"].parse(goal_layout)
    if robot_path != "hover" and split == "ground":
        raise ValueError(f"robot_path={robot_path!r} is not used with split='ground' (the sequential experiment flies "
                         "its own trajectories)")
    if module_path != "hover" and split not in MODULE_PATH_SPLITS:
        raise ValueError(f"module_path={module_path!r} needs split in {MODULE_PATH_SPLITS} (the modules' own flight "
                         f"after the split), got split={split!r}")
    moving = robot_path != "hover" or module_path != "hover"
    for name, v in (("path_radius", path_radius), ("path_speed", path_speed)):
        if v is not None and not moving:
            raise ValueError(f"{name} is only used with a robot_path or module_path other than 'hover', got {name}={v!r}")
    if goal_layout != "beside" and split in ("never", "ground"):
        raise ValueError(f"goal_layout={goal_layout!r} needs a split in flight (the modules' own points), got split={split!r}")
    if lane_spacing is not None and goal_layout != "swap":
        raise ValueError(f"lane_spacing is only used with goal_layout='swap', got lane_spacing={lane_spacing!r}")
    radius = A["path_radius"].parse(path_radius)
    speed = A["path_speed"].parse(path_speed)
    lanes = A["lane_spacing"].parse(lane_spacing)
    return dict(robot_path=robot_path, module_path=module_path,
                path_radius=PATH_RADIUS if radius is None else float(radius),
                path_speed=PATH_SPEED if speed is None else float(speed),
                goal_layout=goal_layout, lane_spacing=LANE_SPACING if lanes is None else float(lanes))


def _parse_baseline_gains(value, action_type) -> tuple:
    """``baseline_gains``: a ``BicopterGains`` (the split modules' law), a ``QuadGains`` (the docked
    law) or a pair of them, for the residual action types' built-in baseline."""
    if value is None:
        return (None, None)
    if action_type not in ("residual", "residual_acceleration"):
        raise ValueError("baseline_gains is only used with action_type='residual' or 'residual_acceleration', "
                         f"got action_type={action_type!r}")
    items = list(value) if isinstance(value, (tuple, list)) else [value]
    bic = [g for g in items if isinstance(g, BicopterGains)]
    quad = [g for g in items if isinstance(g, QuadGains)]
    if len(bic) + len(quad) != len(items) or len(bic) > 1 or len(quad) > 1 or not items:
        raise ValueError("baseline_gains must be a BicopterGains, a QuadGains or a pair of one of each, got "
                         f"{value!r}")
    return (bic[0] if bic else None, quad[0] if quad else None)


START_SPREAD = 0.1  # m, the robots' and modules' start positions: reference + U(-0.1, 0.1) per axis (reset_worlds)


def _collision_distance(params: QuadParams) -> float:
    """Horizontal distance below which two bodies collide (the world's upright cylinders), m."""
    return 2.0 * (params.cw.arm_length + params.cw.prop_radius)


def _check_layout(params, split, num_robots, hp, separation, robot_spacing, arena, robot_path="hover",
                  module_path="hover", path_radius=PATH_RADIUS, path_speed=PATH_SPEED, goal_layout="beside",
                  lane_spacing=LANE_SPACING) -> None:
    """``ValueError`` if two bodies would collide at the start, or a start or reference point of any
    robot or module (its paths' reach and the swap layout's lanes included) leaves the arena (every
    such episode would end at its first steps)."""
    d = _collision_distance(params)
    if num_robots > 1 and robot_spacing - 2 * START_SPREAD < d:
        raise ValueError(f"robot_spacing={robot_spacing:g} m: robots drawn +-{START_SPREAD:g} m around points that close "
                         f"can start within the collision distance {d:.3g} m (2 (arm + prop radius)); "
                         f"robot_spacing must be at least {d + 2 * START_SPREAD:.3g} m")
    if split != "never":
        need = d + (2 * START_SPREAD if split in START_SPLITS else 0.0)
        if separation < need:
            raise ValueError(f"separation={separation:g} m: the modules' own hover points would be within their collision "
                             f"distance {d:.3g} m (2 (arm + prop radius)){' after the start draw' if split == 'start_split' else ''}; "
                             f"separation must be at least {need:.3g} m")
    offset = 0.5 * (num_robots - 1) * robot_spacing
    lo = np.array(hp, dtype=float) - [0.0, offset, 0.0]
    hi = np.array(hp, dtype=float) + [0.0, offset, 0.0]
    dz = np.abs(np.array(params.module_positions)[:, 2]).max()
    if split in MIDAIR_SPLITS + START_SPLITS:
        lo = lo - [0.5 * separation, 0.0, dz]
        hi = hi + [0.5 * separation, 0.0, dz]
    if split == "ground":
        lo = lo - [0.5 * separation + 2 * GROUND_CIRCLE_RADIUS, 0.0, 0.0]
        hi = hi + [0.5 * separation, 0.0, 0.0]
        lo[2] = 0.0
    if goal_layout == "swap":
        lane = 0.5 * (num_robots - 1) * lane_spacing
        lo, hi = lo - [0.0, 0.0, lane], hi + [0.0, 0.0, lane]
    plo, phi = path_box(robot_path, path_radius)
    mlo = np.minimum(*(path_box(module_path, path_radius, m)[0] for m in (False, True)))
    mhi = np.maximum(*(path_box(module_path, path_radius, m)[1] for m in (False, True)))
    lo, hi = lo + plo + mlo, hi + phi + mhi
    lo, hi = lo - START_SPREAD, hi + START_SPREAD
    if split == "ground":
        lo[2] = 0.0
    moving = "" if robot_path == module_path == "hover" else \
        f", robot_path={robot_path!r}, module_path={module_path!r}, path_radius {path_radius:g} m"
    lanes = f", goal_layout='swap' lanes {lane_spacing:g} m" if goal_layout == "swap" else ""
    check_in_arena(f"the layout of {num_robots} robot(s) (hover_position {tuple(float(v) for v in hp)}, robot_spacing "
                   f"{robot_spacing:g} m, separation {separation:g} m, split={split!r}{moving}{lanes}, starts "
                   f"+-{START_SPREAD:g} m)", lo, hi, arena)


MA_ARGS = {
    **{k: ARGS[k] for k in ("action_type", "hover_position", "tracking_scale", "effort_weight", "tilt_weight", "arena",
                            "max_tilt", "residual_scale", "render_size", "render_mode", "num_envs", "safety")},
    **table(
        Arg("split", "choice", choices=SPLITS),
        Arg("split_time", "number", lo=0.0, lo_open=True, inf=True, none=True,
            reason="s after reset; inf: only on request"),
        Arg("split_on_request", "bool"),
        Arg("num_robots", "integer", lo=1, hi=64, reason="robots of one arena, side by side along y"),
        Arg("params", "instance", types=(QuadParams,), none=True),
        Arg("separation", "number", lo=0.0, lo_open=True, hi=MAX_ARENA, reason="m between the modules' own hover points"),
        Arg("robot_spacing", "number", lo=0.0, lo_open=True, hi=MAX_ARENA, reason="m between robots along y"),
        Arg("ground_effect", "bool"),
        Arg("reset_when", "choice", choices=("all_done", "any_done")),
        Arg("robot_path", "choice", choices=PATH_SHAPES),
        Arg("module_path", "choice", choices=PATH_SHAPES),
        Arg("path_radius", "number", lo=0.0, lo_open=True, hi=MAX_ARENA, none=True, reason="m, size of the paths"),
        Arg("path_speed", "number", lo=0.0, lo_open=True, hi=10.0, none=True,
            reason="m/s, the paths' speed; 10 m/s bounds the start speeds too"),
        Arg("goal_layout", "choice", choices=GOAL_LAYOUTS),
        Arg("lane_spacing", "number", lo=0.0, hi=MAX_ARENA, none=True, reason="m between the swap layout's height lanes"),
    ),
}


def agent_names(num_robots: int) -> list[str]:
    """``["bicopter_cw", "bicopter_ccw"]`` for one robot; ``bicopter_cw_k`` ... for K > 1."""
    if num_robots == 1:
        return [f"bicopter_{m}" for m in MODULE_NAMES]
    return [f"bicopter_{m}_{k}" for k in range(num_robots) for m in MODULE_NAMES]


class MultiAgentTaskCore:
    """W arenas x K robots x 2 agents on one :class:`SplitFlyerWorld` (see module docstring).

    Arrays have a leading robot axis R = W K and an agent (module) axis 2: ``obs`` (R, 2, obs_dim)
    float32, laid out as ``layout`` (:class:`~splitflyer_env.task.observation.ObsLayout`: the module
    block of ``Bicopter-v0``, then the multi-agent extras); ``reward``, ``terminated``, ``truncated`` (R, 2); ``done`` (R, 2) latched until reset;
    ``terms`` a dict of (R, 2) reward terms and flags of the last step.
    """

    # attributes that only depend on the config (rebuilt from it, not copied by snapshots)
    _STATE_CONSTANTS = ("quad_tab", "mod_tab", "cs", "tc", "mixer", "hover", "goal", "la_steps", "robot_offset",
                        "_quad_boards", "_module_sel", "_module_row", "_enable", "base_norm", "layout", "_geometry",
                        # per-step scratch of the compiled calls (written whole before each read) and the
                        # argument tuples of the boards' compiled period (views of the softwares' state)
                        "_due", "_gone", "_tick_in", "_fw_offs", "_fw_quad_args", "_fw_module_args", "_yaw0",
                        "_no_ref", "_no_body", "_la_ref", "_la_pos", "_docked_u8",
                        # the kernels' plans (their fixed arguments: views of the state, see _plans) and runners
                        "_act_plan", "_evaluate_plan", "_observe_plan", "_run_evaluate", "_run_observe", "_ground",
                        "_entries")

    def __init__(self, cfg: MultiAgentConfig, num_worlds: int):
        if not isinstance(num_worlds, (int, np.integer)) or num_worlds < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_worlds!r}")
        self.cfg = cfg
        self.W = int(num_worlds)
        self.K = cfg.num_robots
        self.R = R = self.W * self.K
        p = self.params = cfg.params
        self.dt = cfg.control_dt
        dr = cfg.domain_randomization
        max_latency = max(cfg.sensors.mocap_latency, dr.mocap_latency[1]) if dr is not None else None
        self.quad_noise = PerWorldNormal(R)
        self.module_noise = PerWorldNormal(N_MODULES * R)
        self.world = SplitFlyerWorld(p, R, rates=cfg.rates, sensors=cfg.sensors, quad_rng=self.quad_noise,
                                     module_rng=self.module_noise, max_mocap_latency=max_latency,
                                     robots_per_arena=self.K, ground_effect=cfg.ground_effect, physics=cfg.physics)
        self.modules = (p.cw, p.ccw)
        self.module_dz = np.array(p.module_positions)[:, 2]  # (2,) module CoM heights in the docked body, m
        self.rest_quad = rest_height(p)
        self.rest_module = rest_height(p.cw)
        # ---------------------------------------------------------------- actions
        fmax = p.cw.max_thrust
        self.quad_hover_f = p.hover_thrust_per_motor
        self.module_hover_f = p.cw.hover_thrust_per_motor
        self.n_act = 2 if cfg.action_type == "motor" else 3  # the action type's channels (the module task's)
        self.req_channel = self.n_act if cfg.split_on_request else -1
        self.act_dim = self.n_act + (1 if cfg.split_on_request else 0)
        self.residual_acceleration = cfg.action_type == "residual_acceleration"
        self.baseline = cfg.action_type in ("residual", "residual_acceleration")  # the env runs the built-in baseline
        # residual_acceleration: a = 1 asks residual_scale g more of the position loop (as the single-agent envs)
        self.accel_scale = cfg.residual_scale * p.cw.gravity
        # thrust_torque / residual scales (as the single-agent envs): split |tau| <= l fmax / 4 (inertial);
        # docked |tau_xy| <= l fmax / 2 (quad frame)
        self.tau_scale_split = 0.25 * p.cw.arm_length * fmax
        self.tau_scale_docked = 0.5 * p.arm_length * fmax
        self.mixer = mixer_inverse(p)  # (T, Mx, My, Mz) -> 4 motors
        # ---------------------------------------------------------------- baseline (residual)
        bic_gains, quad_gains = cfg.baseline_gains
        # no wrong-module check (as the single-agent residual baseline): a module spun backwards (a reset
        # yaw_rate, a collision, a residual) is a physical outcome the task's terms end, not a miswired board
        self.software = tuple(ModuleFlightSoftware(m, R, quad_params=p, control_hz=cfg.rates.control_hz,
                                                   onboard_hz=cfg.rates.onboard_hz, bicopter_gains=bic_gains,
                                                   quad_gains=quad_gains, spin_check_rate=math.inf)
                              for m in self.modules)
        # the compiled on-board period's board maps (see _act_residual); scratch, not state
        self._quad_boards = _default_map(R, N_MODULES)  # quadcopter board k runs software k on robot r
        w = np.arange(N_MODULES * R, dtype=np.int64)
        self._module_sel = (w % N_MODULES).reshape(-1, 1)  # module-rig row 2 r + k runs software k ...
        self._module_row = (w // N_MODULES).reshape(-1, 1)  # ... on its robot r
        self._enable = np.ones((N_MODULES * R, 1), dtype=np.uint8)
        self.armed = np.zeros((R, N_MODULES), dtype=bool)
        # the baseline's command (T, tau_x, tau_y), raw; observed in thrust_torque action units of the agent's
        # mode: (u - offset) / scale, docked (row 0: the quadcopter's T_h = m_quad g, l f_max / 2) and split (row 1:
        # the module's m g, l f_max / 4, as Bicopter-v0's baseline entries)
        nb = 3 if self.baseline else 0
        self.base_cmd = np.zeros((R, N_MODULES, nb))
        norm = np.zeros((2, 2, 3))
        norm[0, 0, 0], norm[0, 1] = p.weight, (p.weight, self.tau_scale_docked, self.tau_scale_docked)
        norm[1, 0, 0], norm[1, 1] = p.cw.weight, (p.cw.weight, self.tau_scale_split, self.tau_scale_split)
        self.base_norm = np.ascontiguousarray(norm[:, :, :nb])
        # residual_acceleration: the last sense's module views, for the act-time tick (every row is
        # written by the reset's sense before an act reads it)
        z3 = np.zeros((R, N_MODULES, 3)) if self.residual_acceleration else np.zeros((0, N_MODULES, 3))
        rr = z3.shape[0]
        self._held = Measurement(z3, z3.copy(), np.zeros((rr, N_MODULES, 3, 3)), np.zeros((rr, N_MODULES, 2)),
                                 z3.copy(), np.zeros((rr, N_MODULES)), np.zeros((rr, N_MODULES)))
        self._accel = np.zeros((R, N_MODULES, 3))
        self._ref_cmd = np.zeros((R, N_MODULES, 9))
        # ---------------------------------------------------------------- task state
        self.step_count = np.zeros(self.W, dtype=np.int64)
        self.robot_offset = np.zeros((R, 3))
        self.robot_offset[:, 1] = (np.arange(R) % self.K - 0.5 * (self.K - 1)) * cfg.robot_spacing
        self.split_at = np.full(R, math.inf)  # scheduled split time of each robot, s
        self.redock = cfg.split in REDOCK_SPLITS
        self.dock_done_t = np.full(R, math.inf)  # time of the re-docking that happened, s
        self.dock_yaw = np.zeros(R)  # the docked body's yaw at the re-docking: its quadcopter law's set point, rad
        self._docked_now = np.zeros(R, dtype=bool)  # re-docked in this step
        self.split_done_t = np.full(R, math.inf)  # time of the split that happened, s
        self.placed = np.zeros(R, dtype=bool)  # ground schedule: modules put on their platforms
        self.done = np.zeros((R, N_MODULES), dtype=bool)
        self.action = np.zeros((R, N_MODULES, self.act_dim))
        n_la = len(cfg.lookahead_steps)
        extras = MULTIAGENT_EXTRAS + ((SPLIT_REQUEST_EXTRA,) if cfg.split_on_request else ())
        self.layout = ObsLayout(n_la, self.n_act, nb, extras)
        self.obs_dim = self.layout.size
        self.obs = np.zeros((R, N_MODULES, self.obs_dim), dtype=np.float32)
        self._obs64 = np.zeros((R, N_MODULES, self.obs_dim))
        self._ref_now = np.zeros((R, N_MODULES, 9))
        self.ref = np.zeros((R, N_MODULES, 9))
        self.reward = np.zeros((R, N_MODULES))
        self.terminated = np.zeros((R, N_MODULES), dtype=bool)
        self.truncated = np.zeros((R, N_MODULES), dtype=bool)
        self.world_params: list[QuadParams] = [p] * R
        # wind, gusts and the report's lab air-flow force: one air volume per robot, felt by its docked
        # body and, after the split, by both modules (the same air around them)
        self.weather = Weather(dr, cfg.disturbance, R, self.dt)
        self.dr = dr
        self.quad_tab = np.zeros((1, 9))
        self.mod_tab = np.zeros((2, 1, 9))
        if cfg.split == "ground":
            z0 = self.rest_quad
            hx, hy, hz = cfg.hover_position
            self.quad_traj = PhasedTrajectory("hover", center=(hx, hy, hz), start_z=z0, **GROUND_QUAD)
            self.module_traj = tuple(
                PhasedTrajectory("circle", center=(hx + s * 0.5 * cfg.separation - GROUND_CIRCLE_RADIUS, hy, hz),
                                 radius=GROUND_CIRCLE_RADIUS, start_z=self.rest_module, **GROUND_BICOPTER)
                for s in (-1.0, 1.0))
            # the trajectories sampled at every control step (rows k dt; the kernels hold the ends)
            self.quad_tab = _tabulate(self.quad_traj, self.dt)
            tabs = [_tabulate(tr, self.dt) for tr in self.module_traj]
            self.mod_tab = np.ascontiguousarray(np.stack(tabs))
        else:
            # the moving references, sampled at every control step of the episode and its look-ahead
            n = cfg.max_episode_steps + max(cfg.lookahead_steps, default=0) + 1
            t = np.arange(n) * self.dt
            if cfg.robot_path != "hover":
                self.quad_tab = path_offsets(cfg.robot_path, cfg.path_radius, cfg.path_speed, t)
            if cfg.module_path != "hover":
                # the CW module (to -x) flies the path as drawn, the CCW module its mirror image: both outward
                self.mod_tab = np.ascontiguousarray(np.stack([
                    path_offsets(cfg.module_path, cfg.path_radius, cfg.path_speed, t, mirror_x=m == 1)
                    for m in range(N_MODULES)]))
        # per robot: its hover point and its modules' own points (robot offsets included)
        self.hover = np.asarray(cfg.hover_position) + self.robot_offset
        self.goal = self.module_goal()
        self.la_steps = np.asarray(cfg.lookahead_steps, dtype=np.int64)
        cs = np.zeros(KN.C_SIZE)
        cs[KN.C_DT] = self.dt
        cs[KN.C_SCHEDULE] = SPLITS.index(cfg.split)
        cs[KN.C_RETURN] = (MIDAIR_SETTLE + MIDAIR_MOVE if cfg.split == "midair_redock" else 0.0) + REDOCK_HOLD
        cs[KN.C_APPROACH_MOVE], cs[KN.C_APPROACH_DEPTH] = APPROACH_MOVE, APPROACH_DEPTH
        cs[KN.C_APPROACH_SPEED] = APPROACH_SPEED
        cs[KN.C_PREROLL] = round(GROUND_PREROLL / self.dt)
        cs[KN.C_SINK] = LAND_SINK_RATE
        cs[KN.C_SETTLE], cs[KN.C_MOVE], cs[KN.C_SPREAD] = MIDAIR_SETTLE, MIDAIR_MOVE, MIDAIR_SPREAD
        cs[KN.C_MAX_STEPS] = cfg.max_episode_steps
        cs[KN.C_EFF_DIM] = self.n_act
        cs[KN.C_TH_QUAD], cs[KN.C_TH_MOD] = 4 * self.quad_hover_f, 2 * self.module_hover_f
        cs[KN.C_TAU_DOCKED], cs[KN.C_TAU_SPLIT] = self.tau_scale_docked, self.tau_scale_split
        cs[KN.C_ACTION] = ACTION_TYPES.index(cfg.action_type)
        cs[KN.C_RES_SCALE] = cfg.residual_scale
        cs[KN.C_F_QUAD], cs[KN.C_F_MOD] = self.quad_hover_f, self.module_hover_f
        cs[KN.C_TTS_NONE] = SPLIT_TIME_NONE
        cs[KN.C_ROBOT_PATH] = cfg.split != "ground" and cfg.robot_path != "hover"
        cs[KN.C_MODULE_PATH] = cfg.module_path != "hover"
        # midair: the module path starts once the module has reached its own point (spread + move)
        cs[KN.C_PATH_DELAY] = round((MIDAIR_SETTLE + MIDAIR_MOVE) / self.dt) if cfg.split == "midair" else 0
        self.cs = cs
        self.tc = task_constants(cfg)
        self._terms = np.zeros((R, N_MODULES, T_SIZE))
        self._motors = np.zeros((R, N_MODULES, 2))
        self._thrust = np.zeros((R, N_MODULES))
        self._tau = np.zeros((R, N_MODULES, 2))
        self._nonfinite = np.zeros((R, N_MODULES), dtype=bool)
        # the world's collision cylinders (SplitFlyerWorld.collisions): diameter, half-height docked and split, m
        self._geometry = np.array([2 * (p.cw.arm_length + p.cw.prop_radius), MODULE_HALF_HEIGHT + 0.5 * p.module_offset,
                                   MODULE_HALF_HEIGHT])
        self._all_robots = np.arange(R, dtype=np.int64)
        self._docked_u8 = self.world.docked.view(np.uint8)  # the world's docked flags as the kernels read them
        self._due = np.zeros(R, dtype=bool)  # split_due's robots
        self._ref_fresh = False  # self.ref is this step's (set by evaluate, cleared by act and reset_worlds)
        self._gone = np.zeros((R, N_MODULES), dtype=bool)  # evaluate_step's modules that leave the simulation
        self._no_ref = np.zeros((0, N_MODULES, 9))  # observe_step: compute the references
        self._la_ref = np.zeros((R, 9))  # observe_step's look-ahead scratch
        self._la_pos = np.zeros((R, len(cfg.lookahead_steps), 3))
        # the baseline's ground-tick inputs, one C-contiguous block per module (rows first), and the firmware
        # slots the compiled calls read (passed, not imported into the kernels: their caches stay valid)
        # (position, velocity, rotation, xi, gyro, yaw rate, reference, armed, yaw set point)
        self._tick_in = tuple((np.zeros((R, 3)), np.zeros((R, 3)), np.zeros((R, 3, 3)), np.zeros((R, 2)),
                               np.zeros((R, 1, 3)), np.zeros(R), np.zeros((R, 9)), np.zeros(R, dtype=bool), np.zeros(R))
                              for _ in range(N_MODULES))
        self._share = tuple(m.mass / p.mass for m in self.modules)  # a module's share of the quad law's collective
        self._yaw0 = np.zeros(1)  # yaw set point 0 (every schedule but the re-docking ones)
        self._no_body = np.zeros((0, 3, 3))  # no quad-frame rotation given to the ground tick
        self._fw_offs = np.array([FW.F_T, FW.F_TAU, FW.F_LAST_T, FW.F_LAST_M, FW.I_MODE], dtype=np.int64)
        fw = tuple(zip(*(sw.firmware for sw in self.software)))
        self._fw_quad_args = (*fw, *self._quad_boards)
        self._fw_module_args = (*fw, self._module_sel, self._module_row, self._enable)
        # the per-step kernels' fixed arguments held once (_plans: at one arena unboxing ~30 arrays per call
        # costs as much as the kernel's work); every array is the core's or the world's own, never rebound
        wl = self.world
        self._ground = cfg.split == "ground"
        self._act_plan = PL.new_act_plan(self.step_count, self.K, self.dt, self._docked_u8, self.split_at, self.done,
                                         self.req_channel, self._due, self.cs, self.mixer, self.action, self._motors,
                                         self._thrust, self._tau)
        # the plan runners' entry points (_jit.entry_point), made at their first call: for the arguments
        # of fixed types only (the plans and the core's own arrays)
        self._entries = {}
        big = R >= PARALLEL_MIN_WORLDS  # this batch size's builds (serial below PARALLEL_MIN_WORLDS robots)
        self._run_evaluate = PL.run_evaluate_parallel if big else PL.run_evaluate_serial
        self._run_observe = PL.run_observe_parallel if big else PL.run_observe_serial
        self._evaluate_plan = PL.new_evaluate_plan(
            self.step_count, self.K, self._docked_u8, wl.module_alive, self.split_at, self.split_done_t, self.hover,
            self.goal, self.module_dz, self.quad_tab, self.mod_tab, wl.quad.sim.state, wl.modules.sim.state,
            self.action, wl.quad.sim.crash_flags, wl.modules.sim.crash_flags, self._geometry, self.done,
            self._docked_now, self.dock_done_t, DOCKING_BONUS, self.cs, self.tc, self.ref, self._terms, self._gone)
        v = wl._views  # what world.measure returns (its own buffers)
        self._observe_plan = PL.new_observe_plan(
            self.step_count, self.K, self._docked_u8, self.split_at, self.split_done_t, self.hover, self.goal,
            self.module_dz, self.quad_tab, self.mod_tab, self.la_steps, self.cs, v.position, v.velocity, v.rotation,
            v.gyro, v.psi, self.action, self.n_act, self.base_cmd, self.base_norm, self.done, self.ref, self._obs64,
            self.obs, self._la_ref, self._la_pos)

    # ================================================================= state
    def get_state(self) -> dict:
        """Snapshot of everything that evolves (physics, boards, baseline software, schedule,
        random streams, counters); restore with :meth:`set_state` (:mod:`splitflyer_env._snapshot`)."""
        return capture(self)

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` snapshot of a core of the same config (``ValueError`` if it
        does not fit; nothing is changed then)."""
        restore(self, state, "core")

    def __reduce__(self):
        return (MultiAgentTaskCore, (self.cfg, self.W), self.get_state())

    def __setstate__(self, state: dict) -> None:
        self.set_state(state)

    # ================================================================= reference
    def module_goal(self) -> np.ndarray:
        """(R, 2, 3) each module's own hover point after a split: its robot's hover point -/+
        separation/2 in x (the CW module to -x); ``goal_layout="swap"``: across the row (the robot's
        y offset negated: robot k's modules go beside robot K-1-k), at its robot's height lane
        hover_z + (k - (K-1)/2) lane_spacing (crossing modules pass at different heights)."""
        cfg = self.cfg
        g = np.broadcast_to(np.asarray(cfg.hover_position), (self.R, N_MODULES, 3)).copy()
        g[:, 0, 0] -= 0.5 * cfg.separation
        g[:, 1, 0] += 0.5 * cfg.separation
        off = self.robot_offset.copy()
        if cfg.goal_layout == "swap":
            off[:, 1] = -off[:, 1]
            off[:, 2] = (np.arange(self.R) % self.K - 0.5 * (self.K - 1)) * cfg.lane_spacing
        return g + off[:, None, :]

    STATE_DIM = 47  # per robot: docked flag 1, quadcopter body 13, two module bodies 26, errors 6, time to split 1

    def global_state(self) -> np.ndarray:
        """(W, K STATE_DIM) float64 global state of every arena for centralised critics: per robot, the
        docked flag, the quadcopter body's true state (13), both module bodies' true states (2 x 13),
        the true positions relative to each module's reference (2 x 3) and the time to the scheduled
        split (-1: none)."""
        w = self.world
        parts = [w.docked.astype(float)[:, None], w.quad.sim.state[:, :13],
                 w.modules.sim.state[:, :13].reshape(self.R, 26),
                 (w.body_state()[..., 0:3] - self.reference(self.time)[..., 0:3]).reshape(self.R, 6),
                 np.where(np.isfinite(self.split_at), self.split_at - self.time, -1.0)[:, None]]
        return np.concatenate(parts, axis=1).reshape(self.W, self.K * self.STATE_DIM)

    def reference_box(self, robots) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) corners of a box holding every reference point of ``robots``: their hover points
        and their modules' own points, with the reach of the robot and module paths."""
        cfg = self.cfg
        robots = np.asarray(robots, dtype=np.int64)
        plo, phi = path_box(cfg.robot_path, cfg.path_radius) if cfg.split != "ground" else (0.0, 0.0)
        goals = self.goal[robots]  # (n, 2, 3)
        m = [path_box(cfg.module_path, cfg.path_radius, k == 1) for k in range(N_MODULES)]
        lo = np.minimum(self.hover[robots].min(axis=0), np.min([goals[:, k].min(axis=0) + m[k][0] for k in range(2)], 0))
        hi = np.maximum(self.hover[robots].max(axis=0), np.max([goals[:, k].max(axis=0) + m[k][1] for k in range(2)], 0))
        return lo + plo, hi + phi

    def reference(self, t: np.ndarray) -> np.ndarray:
        """(R, 2, 9) each agent's p, v, a reference at times ``t`` (R,) s since reset (rounded to
        control steps). docked: the robot's reference (both agents); split: the module's own."""
        steps = np.round(np.asarray(t, dtype=float) / self.dt).astype(np.int64)
        out = np.zeros((self.R, N_MODULES, 9))
        KN.references(steps, self.world.docked.view(np.uint8), self.split_at, self.split_done_t, self.hover, self.goal,
                      self.module_dz, self.quad_tab, self.mod_tab, self.cs, out)
        return out

    # ================================================================= reset
    def robots_of(self, worlds) -> np.ndarray:
        w = np.asarray(worlds, dtype=np.int64).reshape(-1)
        return (w[:, None] * self.K + np.arange(self.K)).reshape(-1)

    def reset_worlds(self, worlds, rngs, options: dict | None = None) -> None:
        """New episodes in arenas ``worlds``, drawing from ``rngs[j]`` for ``worlds[j]``."""
        worlds = np.asarray(worlds, dtype=np.int64).reshape(-1)
        if worlds.size == 0:
            return
        self._ref_fresh = False
        # the module task's rule; PettingZoo's own API test resets with an unknown option: warn, ignore it
        options = parse_reset_options(options, RESET_OPTIONS, unknown="warn")
        cfg = self.cfg
        robots = self.robots_of(worlds)
        k = robots.size
        pos = np.empty((k, N_MODULES, 3))
        vel = np.empty((k, N_MODULES, 3))
        rpy = np.empty((k, N_MODULES, 3))
        rates = np.zeros((k, N_MODULES, 3))
        qkeys = np.empty(k, dtype=np.uint64)
        mkeys = np.empty((k, N_MODULES), dtype=np.uint64)
        gkeys = np.empty(k, dtype=np.uint64)
        dkeys = np.empty(k, dtype=np.uint64)
        drs = []
        split_start = cfg.split in START_SPLITS
        start = RESET_ARGS["start"].parse(options.get("start", "launch_platform" if cfg.split == "ground" else "hover"))
        if cfg.split == "ground" and start != "launch_platform":
            raise ValueError(f"split='ground' starts on the floor (start='launch_platform'), got start={start!r}")
        j = 0
        for rng in rngs:
            for _ in range(self.K):
                r = robots[j]
                if split_start:
                    for m in range(N_MODULES):
                        pos[j, m], vel[j, m], rpy[j, m], rates[j, m] = episode.draw_start(
                            rng, start, self.goal[r, m], self.modules[m])
                else:
                    p0 = self.hover[r] if cfg.split != "ground" else self.quad_traj.takeoff_position() + self.robot_offset[r]
                    pos[j, 0], vel[j, 0], rpy[j, 0], rates[j, 0] = episode.draw_start(rng, start, p0, self.params)
                drs.append(episode.draw_randomization(self.dr, rng) if self.dr is not None else None)
                keys = rng.integers(0, 2**63, size=4, dtype=np.int64).astype(np.uint64)
                qkeys[j], mkeys[j], gkeys[j] = keys[0], keys[1:3], keys[3]
                if self.weather.disturbance is not None:  # drawn only then: with it off nothing changes
                    dkeys[j] = np.uint64(rng.integers(0, 2**63, dtype=np.int64))
                j += 1
        on_floor = start == "launch_platform"
        if on_floor:  # standing on the floor (split modules: on their spinning launch platforms)
            pos[..., 2] = self.rest_module if split_start else self.rest_quad
        self._apply_overrides(options, robots, pos, vel, rpy, rates, split_start, start)
        for jj, r in enumerate(robots):
            self._apply_randomization(int(r), drs[jj])
        self.quad_noise.seed_worlds(robots, qkeys)
        self.module_noise.seed_worlds(self.world.rows(robots), mkeys.reshape(-1))
        self.weather.restart(robots, gkeys, dkeys if self.weather.disturbance is not None else None)
        world = self.world
        if split_start:
            q = quat_from_euler(rpy[..., 0], rpy[..., 1], rpy[..., 2]).reshape(-1, 4)
            f = np.full((2 * k, 2), 0.0 if on_floor else self.module_hover_f)
            with self.module_noise.resetting(world.rows(robots)):
                world.reset_split(robots, position=pos.reshape(-1, 3), velocity=vel.reshape(-1, 3), quaternion=q,
                                  body_rates=rates.reshape(-1, 3), thrusts=f, on_platform=on_floor,
                                  platform_target=rates[..., 2].reshape(-1) if on_floor else 0.0)
        else:
            q = quat_from_euler(rpy[:, 0, 0], rpy[:, 0, 1], rpy[:, 0, 2])
            f = np.zeros((k, 4)) if on_floor else np.full((k, 4), self.quad_hover_f)
            with self.quad_noise.resetting(robots):
                world.reset_docked(robots, position=pos[:, 0], velocity=vel[:, 0], quaternion=q,
                                   body_rates=rates[:, 0], thrusts=f)
        world.set_wind(self.weather.wind_const[robots], robots)
        split_time = options.get("split_time", cfg.split_time)
        self.split_at[robots] = float(split_time)
        self.split_done_t[robots] = 0.0 if split_start else math.inf
        self.dock_done_t[robots] = math.inf
        self.dock_yaw[robots] = 0.0
        self._docked_now[robots] = False
        self.placed[robots] = False
        self.step_count[worlds] = 0
        self.done[robots] = False
        self.terminated[robots] = False
        self.truncated[robots] = False
        self.action[robots] = 0.0
        for sw in self.software:
            sw.reset(robots)
            if split_start:
                sw.release(robots)
        self.armed[robots] = cfg.split != "ground"
        self.base_cmd[robots] = 0.0

    def _apply_overrides(self, options, robots, pos, vel, rpy, rates, split_start, start="hover") -> None:
        """Write the reset options (one value for every robot; ranges: the single-agent envs'
        ``RESET_ARGS``) into the drawn starts; refuse impossible ones (a foot under the floor,
        bodies placed on one another, absurd speeds or spins, a split_time that cannot happen)."""
        k = robots.size
        slots = slice(None) if split_start else slice(0, 1)
        cfg = self.cfg

        def value(name, shape):
            return np.broadcast_to(RESET_ARGS[name].parse(options[name]), (k, *shape))

        if "position" in options:
            pv = value("position", (3,))
            if split_start or self.K > 1:
                what = "both modules of a robot" if split_start else f"all {self.K} robots"
                raise ValueError(f"reset option position puts {what} at the same point {options['position']!r} (they "
                                 f"would collide at once); it sets the start of a single docked robot only "
                                 f"(split={cfg.split!r}, num_robots={self.K})")
            if pv[0, 2] <= 0.05:
                raise ValueError(f"reset option position must be above the floor (z > 0.05 m), got {options['position']!r}")
            pos[:, slots] = pv[:, None]
        if split_start and start == "launch_platform":
            # the modules' platforms hold them still and upright until lift-off: refuse what they would drop
            for name, shape in (("velocity", (3,)), ("tilt", (2,))):
                if name in options and np.any(value(name, shape) != 0.0):
                    raise ValueError(f"reset option {name} with start='launch_platform' must be zero (the platforms hold "
                                     f"the modules still and upright until they lift off), got {options[name]!r}")
        if "velocity" in options:
            vel[:, slots] = value("velocity", (3,))[:, None]
        if "tilt" in options:
            rpy[:, slots, 0:2] = value("tilt", (2,))[:, None]
        if "yaw" in options:
            rpy[:, slots, 2] = value("yaw", ())[:, None]
        if "yaw_rate" in options:
            rates[:, slots, 2] = value("yaw_rate", ())[:, None]
        given = [n for n in ("position", "velocity", "tilt", "yaw", "yaw_rate") if n in options]
        if given:
            bodies = [(m, self.modules[m].feet) for m in range(N_MODULES)] if split_start else [(0, self.params.feet)]
            for m, feet in bodies:
                check_start_pose(pos[:, m], rpy[:, m], vel[:, m], feet, cfg.arena, cfg.max_tilt, given,
                                 START_TILT[start])
        if "split_time" in options:
            st = options["split_time"]
            if cfg.split not in MIDAIR_SPLITS:
                raise ValueError(f"reset option split_time needs split='midair' or 'midair_redock', got split={cfg.split!r}")
            st = MA_ARGS["split_time"].parse(st)
            end = cfg.max_episode_steps * self.dt
            if st is None or (math.isfinite(st) and st >= end):
                raise ValueError(f"reset option split_time must be a number of seconds in (0, {end:g}) or inf (the "
                                 f"episode lasts {end:g} s), got {options['split_time']!r}")

    # ----------------------------------------------------------------- domain randomisation
    def _apply_randomization(self, r: int, d: dict | None) -> None:
        if d is None:
            return
        # both modules of one robot share the draw (one build), as the single-agent quadcopter env does
        qp, ws = episode.randomized_episode(self.params, self.cfg.sensors, d)
        self.world.set_robot_params(qp, [r])
        self.world_params[r] = qp
        self.world.set_sensor_params(ws, [r])
        self.weather.set_draw(r, d)

    # ================================================================= stepping
    @property
    def time(self) -> np.ndarray:
        """(R,) task time since reset, s."""
        return (np.repeat(self.step_count, self.K) if self.K > 1 else self.step_count) * self.dt

    def act(self, actions: np.ndarray) -> None:
        """Apply ``actions`` (R, 2, act_dim) (clipped to [-1, 1]) for one control period.

        Done agents' actions are ignored (their module is idle or removed)."""
        cfg = self.cfg
        wl = self.world
        done = self.done
        self._ref_fresh = False
        actions = np.ascontiguousarray(actions, dtype=np.float64)
        if self.residual_acceleration:
            # the baseline's ground tick on the last sense's views (before this period's split, as the
            # residual type's tick in sense), its reference acceleration a_d plus the agent's residual
            KN.residual_accel(actions, done, self.accel_scale, self._accel)
            if cfg.safety is not None:  # the arena's barrier (and the tube) on what the residual adds (task.safety)
                apply_safety(cfg.safety, self._accel, self._held.position, self._held.velocity, self._ref_now, cfg.arena)
            KN.add_accel(self._ref_now, self._accel, self._ref_cmd)
            self._run_baseline(self._held, self._ref_cmd)
        # the split schedule / requests happen at the start of the period (before the action map,
        # which depends on the mode); one compiled pass finds the robots due and, if none is, maps
        # the actions (the ground schedule puts split modules on their platforms first)
        if actions.ndim == 3:  # (R, 2, act_dim) float64: the entry point's types
            run = self._entries.get("act")
            if run is None:
                run = self._entries["act"] = entry_point(PL.run_act_plan, self._act_plan, actions)
        else:
            run = PL.run_act_plan
        if self._ground or run(self._act_plan, actions):
            if KN.split_due(self.step_count, self.K, self.dt, self._docked_u8, self.split_at, actions, done,
                            self.req_channel, self._due):
                self._split(np.flatnonzero(self._due))
            if self._ground:
                self._place_on_platforms()
            KN.map_actions(actions, done, self._docked_u8, self.cs, self.mixer, self.action, self._motors,
                           self._thrust, self._tau)
        accel = self.weather.step_disturbance()
        if accel is not None:  # held over the control period, as in the paper scenarios
            wl.set_external_acceleration(accel)
        kind = cfg.action_type
        if kind == "motor":
            bad = wl.step_motors(self._motors)
        elif kind == "thrust_torque":
            bad = wl.step_split_thrust_torque(self._motors, self._thrust, self._tau)
        else:
            bad = self._act_residual()
        self._nonfinite = bad
        self._step_gusts()
        self.step_count += 1

    def _act_residual(self):
        # a released module still on the quadcopter law flies half the collective of its mixer
        # rows: twice the residual adds residual_scale T_h a0 to its own collective (set_residuals)
        (f0, i0, _, _), (f1, i1, _, _) = (sw.firmware for sw in self.software)
        KN.set_residuals(self._docked_u8, self.done, self._thrust, self._tau, f0, i0, f1, i1, BICOPTER,
                         FW.F_RES, FW.I_MODE, self._enable)
        # each module's flight software runs compiled inside the control period with the agent's
        # residual held: docked, on the quadcopter's board of its slot; split, on its own module body
        # (module k of robot r is module-rig row 2 r + k); done agents' motors are off
        return self.world.step_compiled(FW.firmware_period, self._fw_quad_args, self._fw_module_args)

    def _step_gusts(self) -> None:
        wind = self.weather.step_gusts()
        if wind is not None:
            self.world.set_wind(wind)

    def _split(self, robots) -> None:
        robots = np.asarray(robots, dtype=np.int64)
        self.world.split(robots)
        self.split_done_t[robots] = self.time[robots]
        self.split_at[robots] = np.minimum(self.split_at[robots], self.time[robots])
        for sw in self.software:
            sw.release(robots)
        if self.cfg.split == "ground":
            self.armed[robots] = False

    def _place_on_platforms(self) -> None:
        """Ground schedule: right after the split the operator puts each module on its own
        spinning launch platform, ``separation`` apart, keeping its heading (paper, sequential)."""
        wl = self.world
        due = ~wl.docked & ~self.placed & np.isfinite(self.split_done_t)
        if not np.any(due):
            return
        robots = np.flatnonzero(due)
        rows = wl.rows(robots)
        start = np.stack([self.module_traj[k].takeoff_position() for k in range(N_MODULES)])  # (2, 3)
        pos = (start[None] + self.robot_offset[robots, None, :]).reshape(-1, 3)
        Rm = wl.modules.sim.rotation[rows]
        q = yaw_quaternion(yaw_from_rotation(Rm))
        target = np.tile([PLATFORM_SPIN * m.spin_dir for m in self.modules], robots.size)
        with self.module_noise.resetting(rows):
            wl.place_modules(robots, position=pos, quaternion=q, on_platform=True, platform_target=target)
        self.placed[robots] = True

    # ================================================================= evaluate + observe
    def evaluate(self) -> None:
        """Reward terms and flags of every agent from the true state (after :meth:`act`)."""
        wl = self.world
        if self.redock:
            self._latch()
        R = self.R
        # fresh flag arrays each step (callers may keep the last step's)
        terminated = np.empty((R, N_MODULES), dtype=bool)
        truncated = np.empty((R, N_MODULES), dtype=bool)
        # references, collisions, terms, the re-docking bonus, the flags and the done latch in one compiled pass
        run = self._entries.get("evaluate")
        if run is None:
            run = self._entries["evaluate"] = entry_point(self._run_evaluate, self._evaluate_plan, self._nonfinite,
                                                          terminated, truncated)
        n_gone = run(self._evaluate_plan, self._nonfinite, terminated, truncated)
        self.reward = self._terms[..., T_REWARD]
        self.terminated = terminated
        self.truncated = truncated
        self._ref_fresh = True  # self.ref holds this step's references (until the next act or reset)
        # a module that ended after the split leaves the simulation (its partner flies on)
        if n_gone:
            r, k = np.nonzero(self._gone)
            wl.remove_modules(r, k)

    def _latch(self) -> None:
        """Re-docking schedules: robots whose modules meet the latch's conditions
        (:meth:`SplitFlyerWorld.latch_conditions`) in their return dock now (the world's inelastic
        merge; both boards restart on the quadcopter law, :meth:`ModuleFlightSoftware.dock`)."""
        wl = self.world
        self._docked_now[:] = False
        if wl.docked.all():
            return
        returning = (self.time - self.split_done_t) >= self.cs[KN.C_RETURN] - 1e-9
        ready = wl.latch_conditions()["ready"] & returning & ~self.done.any(axis=1)
        if not ready.any():
            return
        robots = np.flatnonzero(ready)
        wl.dock(robots)
        Rq = wl.quad.sim.rotation[robots]
        self.dock_yaw[robots] = yaw_from_rotation(Rq)
        for sw in self.software:
            sw.dock(robots)
        self.dock_done_t[robots] = self.time[robots]
        self.split_at[robots] = math.inf  # no second split
        self._docked_now[robots] = True

    @property
    def term_rows(self) -> np.ndarray:
        """(R, 2, T_SIZE) the last step's term rows (:mod:`splitflyer_env.task.terms`), the core's
        own array (read-only use: the shells build their infos from it)."""
        return self._terms

    @property
    def terms(self) -> dict[str, np.ndarray]:
        """The last step's reward terms (float) and flags (bool), (R, 2) each."""
        tm = self._terms
        out = {name: tm[..., i].copy() for name, i in TERM_FLOATS}
        out.update({name: tm[..., i] > 0.0 for name, i in TERM_FLAGS})
        return out

    def sense(self, worlds=None) -> None:
        """Observation of every agent from the world's measurement (call after reset / evaluate);
        with ``worlds`` only those arenas are sampled and observed (arenas just reset)."""
        wl = self.world
        if worlds is None:
            robots = self._all_robots
            meas = wl.measure(None)
        else:
            robots = self.robots_of(worlds)
            meas = wl.measure(robots)
        docked = self._docked_u8
        # right after evaluate, self.ref holds every agent's reference of this step (the same call on
        # the same inputs): the observation copies it
        fresh = worlds is None and self._ref_fresh
        ref_src = self.ref if fresh else self._no_ref
        if self.baseline:
            if fresh:
                self._ref_now[...] = self.ref
            else:
                steps = np.repeat(self.step_count, self.K) if self.K > 1 else self.step_count
                KN.references(steps, docked, self.split_at, self.split_done_t, self.hover, self.goal, self.module_dz,
                              self.quad_tab, self.mod_tab, self.cs, self._ref_now)
            ref_src = self._ref_now
            if self.residual_acceleration:
                self._hold(meas)  # the next act ticks the baseline on it, once the residual is known
            else:
                self._run_baseline(meas, self._ref_now, None if worlds is None else robots)
        # agents done before this step get no further observations (kept inert at 0); an agent
        # that ended in this step still sees its final observation
        if worlds is None:  # every robot: the arguments of fixed types (robots_of's may be of others)
            run = self._entries.get("observe")
            if run is None:
                run = self._entries["observe"] = entry_point(self._run_observe, self._observe_plan, robots,
                                                             self.terminated, self.truncated, ref_src)
        else:
            run = self._run_observe
        run(self._observe_plan, robots, self.terminated, self.truncated, ref_src)

    def _hold(self, meas: Measurement) -> None:
        """Keep a copy of this sense's module views (every row: the world recomputes them all) for
        the act-time baseline tick of ``residual_acceleration``."""
        h = self._held
        KN.hold_views(meas.position, meas.velocity, meas.rotation, meas.xi, meas.gyro, meas.psi, meas.psi_boards,
                      h.position, h.velocity, h.rotation, h.xi, h.gyro, h.psi, h.psi_boards)

    def _run_baseline(self, meas: Measurement, ref: np.ndarray, robots=None) -> None:
        """The built-in per-module baseline's ground-station tick (residual action types; with
        ``robots``: a tick of those robots only, e.g. just reset) on the references ``ref``
        (R, 2, 9), and its command (T, tau) (the observation's baseline entries)."""
        rows = self._all_robots if robots is None else np.asarray(robots, dtype=np.int64)
        n = rows.shape[0]
        docked = self._docked_u8
        # a re-docked robot holds the heading it docked at (its yaw is wherever the spins left it)
        dock_yaw = self.dock_yaw if self.redock else self._no_ref.reshape(-1)
        for k, sw in enumerate(self.software):
            # this module's view and reference, one contiguous row each, and the operator's arming
            # rule (arming(), compiled) on its armed flags
            b = self._tick_in[k]
            KN.baseline_inputs(rows, k, docked, self.armed, ref, meas.position, meas.velocity, meas.rotation, meas.xi,
                               meas.gyro, self.rest_quad, self.rest_module, TOUCHDOWN_HEIGHT, dock_yaw, *b)
            pos, vel, rot, xi, gyro, gz, r, armed, yaw = b if n == self.R else (a[:n] for a in b)
            # ModuleFlightSoftware's ground tick on this module's view (the detector reads its own gyro);
            # a non-finite input raises there, naming it
            sw.tick_arrays(rows, pos, vel, rot, xi, gyro, gz, r, yaw if self.redock else self._yaw0, armed,
                           self._no_body, False)
            # split, the quadcopter law's T is scaled to this module (x 2 m_module / m_quad) and
            # its mixer rows fly half of it: the module's own collective is T m_module / m_quad
            f, i, _, _ = sw.firmware
            KN.baseline_command(rows, k, docked, f, i, self._share[k], BICOPTER, self._fw_offs, self.base_cmd)


_HELD_FIELDS = ("position", "velocity", "rotation", "xi", "gyro", "psi", "psi_boards")


TERM_FLOATS = (*TASK_TERM_FLOATS, ("reward_docking", T_DOCKING))
TERM_FLAGS = (*TASK_TERM_FLAGS[:3], COLLISION_FLAG, TASK_TERM_FLAGS[3], ("redocked", T_REDOCKED))  # collision before nonfinite, as before


def _tabulate(traj, dt: float) -> np.ndarray:
    """(n, 9) rows p, v, a of ``traj`` at k dt for k = 0 .. round(duration / dt)."""
    n = int(round(traj.duration / dt)) + 1
    p, v, a = traj(np.arange(n) * dt)
    return np.ascontiguousarray(np.concatenate([p, v, a], axis=1))


TOUCHDOWN_HEIGHT = 0.03  # m above the resting height at which the motors are cut after landing (as scenarios)


def arming(armed, ref_z, z, rest_z):
    """The operator's arm / disarm rule of the baseline (as the paper's scenarios): arm when the
    reference leaves the floor (take-off), disarm when it is back on the floor and the body is
    within ``TOUCHDOWN_HEIGHT`` of its resting height (touchdown)."""
    ref_up = ref_z > rest_z + 0.005
    landed = ~ref_up & (z < rest_z + TOUCHDOWN_HEIGHT)
    return np.where(armed, ~landed, ref_up)


__all__ = ["MultiAgentConfig", "MultiAgentTaskCore", "make_multiagent_config", "agent_names", "SPLITS",
           "ACTION_TYPES", "RESET_OPTIONS", "arming"]
