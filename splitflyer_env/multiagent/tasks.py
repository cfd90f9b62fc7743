"""The multi-agent benchmark: named tasks on :mod:`splitflyer_env.splitflyer_v0`, each one set of env
arguments, a success rule and its metrics, and the one evaluator every row of the benchmark report
is measured with (the baseline, tuned baselines and learned policies alike).

``splitflyer_v0.parallel_env(task="close_quarters", action_type="residual")`` builds a task's env
(arguments given beside ``task`` override the task's). :func:`evaluate_task` flies a policy (None:
the built-in baseline, residual 0) in seeded arenas, batched, and returns per-arena successes and
the metrics below. Every task is flown under ``physics="full"`` (rotor momentum, rotor drag, motor
lag, the Cheeseman-Bennett ground effect and the wakes between bodies of
:mod:`splitflyer_env.downwash`) with domain randomisation: the conditions where the baseline
falls short. Each task's ``heldout`` arguments are a condition no learner is trained on.

Metrics (per arena, modules pooled where per module):

* ``success``: no agent terminated before the time limit (crash, out of arena, flip, collision,
  non-finite), plus the task's own rule (``max_h_rms``: every module's h-RMS below it;
  ``needs_redock``: the robot(s) re-docked);
* ``h_rms`` (per module, m): RMS horizontal distance between the module's true CoM and its
  reference from ``SETTLE_DELAY`` s after its robot's split to the episode's end (or the module's
  termination), the paths' tracking error;
* ``settle_time`` (per module, s after the split): the first time from which the module's 3-D
  position error stays below ``SETTLE_RADIUS`` to the end (NaN if it is outside at the end, or
  ended early);
* ``min_separation`` (m): the smallest clearance between two bodies of the arena from
  ``SEPARATION_DELAY`` s after its first split (the modules leave the latch stacked 15 mm apart), in the collision model of :mod:`splitflyer_env.world` (upright cylinders: the larger of
  the horizontal gap, centre distance - 2 (arm + prop radius), and the vertical gap, height
  difference - both half-heights); <= 0 is a collision (NaN if none split);
* ``collisions``: arenas that ended in a collision; ``failure_reasons``: counts per flag;
* ``dock_time`` (re-docking, s): release to latch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

SETTLE_RADIUS = 0.2  # m: a module has settled once its position error stays inside (our choice: about the
# baseline's hover error under physics="full" with randomisation, ~0.2 m h-RMS, so that settling is a measured event)
SEPARATION_DELAY = 1.0  # s after the split before min_separation counts: the references' vertical spread
SETTLE_DELAY = 3.0  # s after the split before h-RMS counts: the spread (1 s) and the move (2 s) of the references
FAILURES = ("crashed", "out_of_arena", "flipped", "collision", "nonfinite")
# the stress task's sensor and weather ranges: wider than DomainRandomization's defaults (0-30 ms latency,
# x0.5-2 noise, 0-0.5 m/s wind, 0-0.3 m/s gusts), our choice: up to 5 mocap samples late, 3x noise, 1 m/s wind
STRESS_RANDOMIZATION = dict(mocap_latency=(0.01, 0.05), sensor_noise=(1.0, 3.0), wind_speed=(0.0, 1.0),
                            gust_std=(0.0, 0.4))


@dataclass(frozen=True)
class MultiAgentTask:
    """One benchmark task: ``env_kwargs`` of ``splitflyer_v0`` (training and evaluation), ``heldout``
    (arguments replaced for the held-out condition), and its success rule."""

    name: str
    title: str
    description: str
    env_kwargs: dict
    heldout: dict
    heldout_text: str
    max_h_rms: float | None = None  # m: success also needs every module's h-RMS below this
    needs_redock: bool = False  # success also needs every robot re-docked
    metrics: tuple = field(default=("success", "h_rms", "settle_time", "min_separation", "collisions"))

    @property
    def success_rule(self) -> str:
        rule = "no agent terminated before the time limit"
        if self.max_h_rms is not None:
            rule += f", and every module's h-RMS after the split below {100 * self.max_h_rms:.0f} cm"
        if self.needs_redock:
            rule += ", and the robot re-docked"
        return rule

    def kwargs(self, heldout: bool = False, **overrides) -> dict:
        """The env arguments of this task (``heldout``: of its held-out condition), ``overrides`` last."""
        return {**self.env_kwargs, **(self.heldout if heldout else {}), **overrides}


_COMMON = dict(physics="full", domain_randomization=True)
TASKS: dict[str, MultiAgentTask] = {t.name: t for t in (
    MultiAgentTask(
        "split_under_stress", "Split under stress",
        "the mid-air split while the docked robot flies a 0.3 m circle at 0.5 m/s (every reference moves with it), "
        "with up to 50 ms of motion-capture latency, 3x sensor noise, 1 m/s wind and twice the lab's air-flow force",
        dict(_COMMON, split="midair", robot_path="circle", path_speed=0.5, domain_randomization=STRESS_RANDOMIZATION,
             disturbance=dict(accel_std=0.3, tau=1.0, vertical_ratio=0.5)),
        dict(robot_path="figure8"), "the robot path a figure eight instead of the circle"),
    MultiAgentTask(
        "split_fly_apart", "Split and fly apart",
        "the mid-air split, then each module flies its own 0.3 m circle (mirror images, outward) at 0.4 m/s "
        "around its own point",
        dict(_COMMON, split="midair", module_path="circle", path_speed=0.4),
        dict(module_path="figure8"), "the module paths figure eights instead of circles",
        max_h_rms=0.3),
    MultiAgentTask(
        "close_quarters", "Close quarters",
        "the mid-air split with the modules' own points 0.25 m apart (their collision distance is 0.175 m), "
        "each in the other's wake field",
        dict(_COMMON, split="midair", separation=0.25),
        dict(separation=0.22), "0.22 m between the own points"),
    MultiAgentTask(
        "swarm_crossing", "Swarm crossing",
        "3 robots 0.5 m apart split together; every module crosses the row to the other side (goal_layout='swap', "
        "robot k's modules to robot 2-k's side), at height lanes 0.2 m apart",
        dict(_COMMON, split="midair", num_robots=3, robot_spacing=0.5, separation=0.5, goal_layout="swap",
             lane_spacing=0.2),
        dict(lane_spacing=0.17), "height lanes 0.17 m apart"),
    MultiAgentTask(
        "redock", "Re-docking",
        "split, separate to 1 m, hold, return and re-dock in flight (split='midair_redock', the latch's "
        "tolerances of splitflyer_env.dock)",
        dict(_COMMON, split="midair_redock"),
        dict(sensor_noise=False, domain_randomization=False, disturbance="lab"),
        "nominal parameters, no sensor noise, the lab's air-flow force", needs_redock=True),
)}
TASK_NAMES = tuple(TASKS)


def get_task(name: str) -> MultiAgentTask:
    """The task named ``name`` (``ValueError`` naming the choices otherwise)."""
    if not isinstance(name, str) or name not in TASKS:
        raise ValueError(f"task must be one of {list(TASK_NAMES)}, got {name!r}")
    return TASKS[name]


def task_env_kwargs(task: str | None, kwargs: dict) -> dict:
    """The env arguments of ``task`` with ``kwargs`` over them (``task`` None: ``kwargs``)."""
    return dict(kwargs) if task is None else get_task(task).kwargs(**kwargs)


def _format_args(kwargs: dict) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in kwargs.items())


def task_table() -> str:
    """The Markdown table of :data:`TASKS` (the env's docs and the README)."""
    rows = ["| task | what | arguments (over the env's defaults) | success | held-out condition |",
            "|---|---|---|---|---|"]
    for t in TASKS.values():
        rows.append(f"| `{t.name}` ({t.title}) | {t.description} | `{_format_args(t.env_kwargs)}` | {t.success_rule} | "
                    f"{t.heldout_text}: `{_format_args(t.heldout)}` |")
    return "\n".join(rows)


def tally_failures(reasons: dict, info: dict, arenas: np.ndarray) -> None:
    """Add to ``reasons`` one count per flag of :data:`FAILURES` that any agent of the ``arenas``
    (W,) bool mask raised in this step's ``info`` (W, A) arrays."""
    for w in np.flatnonzero(arenas):
        for key in FAILURES:
            if info[key][w].any():
                reasons[key] = reasons.get(key, 0) + 1


def _min_clearance(p: np.ndarray, half: np.ndarray, present: np.ndarray, radius: float) -> np.ndarray:
    """(W,) the smallest clearance between two present bodies of each arena (``p`` (W, B, 3), half-heights
    ``half`` (W, B), cylinder ``radius``): max(horizontal gap, vertical gap), <= 0 overlapping; inf if < 2."""
    dxy = np.linalg.norm(p[:, :, None, 0:2] - p[:, None, :, 0:2], axis=-1) - 2.0 * radius
    dz = np.abs(p[:, :, None, 2] - p[:, None, :, 2]) - (half[:, :, None] + half[:, None, :])
    d = np.maximum(dxy, dz)
    ok = present[:, :, None] & present[:, None, :]
    ok &= ~np.eye(p.shape[1], dtype=bool)[None]
    return np.where(ok, d, np.inf).min(axis=(1, 2))


def evaluate_task(task, policy=None, episodes: int = 50, seed: int = 0, heldout: bool = False,
                  action_type: str = "residual", **overrides) -> dict:
    """Fly ``policy`` on ``task`` (a name or a :class:`MultiAgentTask`) in ``episodes`` arenas (arena
    i: seed ``seed + i``), batched, every arena for one whole episode (no resets: every step is measured).

    ``policy``: ``obs (W A, obs_dim) -> actions (W A, act_dim)`` shared by every agent (None:
    action 0, the built-in baseline for the residual types; agents already done see 0 and are
    ignored). ``heldout``: the task's held-out condition. ``overrides``: env arguments over the
    task's (e.g. ``baseline_gains``). Returns the module docstring's metrics: ``success``
    (episodes,) bool, ``success_rate``, per-module ``h_rms`` and ``settle_time`` (episodes, A),
    ``min_separation`` (episodes,), ``collisions``, ``failure_reasons``, ``dock_time``
    (episodes,), ``agent_steps`` (agent-steps flown) and the arguments flown (``env_kwargs``)."""
    from .vector import SplitFlyerMultiAgentVectorEnv

    spec = task if isinstance(task, MultiAgentTask) else get_task(task)
    kwargs = spec.kwargs(heldout, action_type=action_type, **overrides)
    venv = SplitFlyerMultiAgentVectorEnv(int(episodes), **kwargs)
    venv.reset(seed=int(seed))  # the seeding and first observation of the vector env; then the core, without resets
    if hasattr(policy, "reset"):
        policy.reset()
    core, wl = venv.core, venv.core.world
    W, A, D, K = venv.num_envs, venv.num_agents, core.act_dim, core.K
    radius = core.params.cw.arm_length + core.params.cw.prop_radius  # the collision cylinder (world.collisions)
    failed = np.zeros(W, dtype=bool)
    reasons: dict[str, int] = {}
    sq_sum, n_sq = np.zeros((W, A)), np.zeros((W, A))
    last_out = np.full((W, A), -math.inf)  # the last time (s after the split) the module was outside SETTLE_RADIUS
    final_since = np.full((W, A), -math.inf)  # s after the split at the module's last live step
    alive_end = np.ones((W, A), dtype=bool)
    min_sep = np.full(W, np.inf)
    agent_steps = 0
    zero = np.zeros((core.R, 2, D))
    while not core.done.all():
        was_done = core.done.copy()
        agent_steps += int((~was_done).sum())
        if policy is None:
            act = zero
        else:
            act = np.asarray(policy(core.obs.reshape(W * A, -1)), dtype=np.float64).reshape(core.R, 2, D)
        core.act(act)
        core.evaluate()
        # after the step: true bodies against the references of this time (core.ref, written by evaluate)
        live = ~was_done.reshape(W, A)
        err = (wl.body_state()[..., 0:3] - core.ref[..., 0:3]).reshape(W, A, 3)
        since = np.repeat((core.time - core.split_done_t).reshape(W, K), 2, axis=1)  # s since the split (-inf before)
        live &= np.isfinite(since)
        counted = live & (since >= SETTLE_DELAY - 1e-9)
        sq_sum += np.where(counted, np.sum(err[..., 0:2] ** 2, axis=-1), 0.0)
        n_sq += counted
        last_out = np.where(live & (np.linalg.norm(err, axis=-1) > SETTLE_RADIUS), since, last_out)
        final_since = np.where(live, since, final_since)
        term = core.terminated.reshape(W, A)
        alive_end &= ~term
        if (~wl.docked).any():
            p, half, present = wl.body_positions()
            after = (since.reshape(W, K, 2)[:, :, 0] >= SEPARATION_DELAY - 1e-9).any(axis=1)
            d = _min_clearance(p.reshape(W, K * 2, 3), half.reshape(W, K * 2), present.reshape(W, K * 2), radius)
            min_sep = np.where(after, np.minimum(min_sep, d), min_sep)
        new_fail = term.any(axis=1) & ~failed
        if new_fail.any():
            tally_failures(reasons, {k: v.reshape(W, A) for k, v in core.terms.items()}, new_fail)
        failed |= new_fail
        core.sense()
    h_rms = np.where(n_sq > 0, np.sqrt(sq_sum / np.maximum(n_sq, 1)), np.nan)
    split_t = core.split_done_t.reshape(W, K)
    settled = alive_end & np.repeat(np.isfinite(split_t), 2, axis=1) & (last_out < final_since)
    settle = np.where(settled, np.maximum(last_out + core.dt, 0.0), np.nan)
    ok = ~failed
    if spec.max_h_rms is not None:
        ok &= np.all(np.nan_to_num(h_rms, nan=np.inf) < spec.max_h_rms, axis=1)
    with np.errstate(invalid="ignore"):  # inf - inf: never split, never docked
        dock_time = (core.dock_done_t.reshape(W, K) - split_t).max(axis=1)
    if spec.needs_redock:
        ok &= np.isfinite(dock_time)
    return dict(task=spec.name, heldout=bool(heldout), episodes=W, seed=int(seed), success=ok,
                success_rate=float(ok.mean()), h_rms=h_rms, settle_time=settle,
                min_separation=np.where(np.isfinite(min_sep), min_sep, np.nan),
                collisions=int(reasons.get("collision", 0)), failure_reasons=reasons, agent_steps=agent_steps,
                dock_time=np.where(np.isfinite(dock_time), dock_time, np.nan), env_kwargs=kwargs)


__all__ = ["MultiAgentTask", "TASKS", "TASK_NAMES", "get_task", "task_env_kwargs", "evaluate_task", "task_table",
           "SETTLE_RADIUS", "SETTLE_DELAY", "SEPARATION_DELAY", "STRESS_RANDOMIZATION", "FAILURES", "tally_failures"]
