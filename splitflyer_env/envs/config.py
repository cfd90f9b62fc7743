"""Arguments of the single-agent SplitFlyer envs: defaults, validation, the reference checks.

Everything the single env and the vector env accept is parsed here once into an
:class:`EnvConfig`, so both build the same task: the module task's shared fields
(:class:`~splitflyer_env.task.config.ModuleTaskConfig`, parsed by
:func:`~splitflyer_env.task.config.parse_module_task`, as the multi-agent env parses its own)
plus the vehicle, the reference and the start. Unknown arguments raise
:class:`UnknownArgumentError` (both a ``TypeError`` and a ``ValueError``) listing the valid ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._args import Arg
from ..limits import check_integrable
from ..params import BicopterParams, QuadParams
from ..task.config import (  # noqa: F401  (the env arguments' names, for the shells and their users)
    ACTION_TYPES,
    ARGS,
    BASELINE_ACTION_TYPES,
    MAX_ARENA,
    MAX_EPISODE_LENGTH,
    MAX_EPISODE_STEPS,
    MAX_LOOKAHEAD,
    MAX_NUM_ENVS,
    MAX_PHYSICS_HZ,
    MAX_WIND,
    MODULES,
    PAPER_HAND_THROW_SPIN,
    PAPER_PLATFORM_SPIN,
    STARTS,
    TASKS,
    VEHICLES,
    DomainRandomization,
    ModuleTaskConfig,
    UnknownArgumentError,
    check_known,
    parse_arena,
    parse_episode_steps,
    parse_lookahead,
    parse_module_task,
    parse_rates,
    parse_render_size,
)
from ..task.options import (  # noqa: F401
    RESET_ARGS,
    RESET_OPTIONS,
    START_TILT,
    _start_box,
    check_in_arena,
    check_max_tilt,
    check_options_type,
    check_start_pose,
)


@dataclass(frozen=True, kw_only=True)
class EnvConfig(ModuleTaskConfig):
    """The parsed arguments of the single env and the vector env (see the env docstrings): the
    module task's shared fields plus the vehicle, its reference and its start."""

    vehicle: str
    params: BicopterParams | QuadParams
    task: str
    trajectory: str
    trajectory_kwargs: dict
    start: str
    baseline_gains: object = None
    start_mix: tuple[str, ...] = ()  # make_config's start=(kinds...): each episode draws one of them; start is the first

    @property
    def is_quad(self) -> bool:
        return self.vehicle == "quadcopter"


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
    safety=None,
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
    shared = parse_module_task(
        action_type=action_type, sensor_noise=sensor_noise, domain_randomization=domain_randomization, rates=rates,
        max_episode_steps=steps, lookahead=lookahead, tracking_scale=tracking_scale, effort_weight=effort_weight,
        tilt_weight=tilt_weight, arena=arena, max_tilt=max_tilt, residual_scale=residual_scale,
        render_size=render_size, physics=physics, disturbance=disturbance, safety=safety)
    la_steps, arena, max_tilt = shared["lookahead_steps"], shared["arena"], shared["max_tilt"]
    for s in start_mix or (start,):
        check_max_tilt(s, max_tilt, "max_tilt")
    # ---- the physics this config builds is integrable, every randomised world included
    check_integrable(params, rates.physics_hz, shared["physics"], what="params")
    dr = shared["domain_randomization"]
    if dr is not None:
        dr.check_fits(params, rates.physics_hz)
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
        **shared,
        vehicle=vehicle,
        params=params,
        task=task,
        trajectory=trajectory,
        trajectory_kwargs=trajectory_kwargs,
        start=start,
        baseline_gains=baseline_gains,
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
