"""The built-in baseline on the multi-agent env (:mod:`splitflyer_env.splitflyer_v0`): the paper's
sequential experiment and the mid-air split (the paper's future work), both through the env's
public API with residual action 0 (exactly the per-module baseline: mode detection, the
decentralised quadcopter law, the bicopter law). Used by the reproduction report and
``python -m baselines.multiagent_baseline``."""

from __future__ import annotations

import os

import numpy as np

from .. import libm, splitflyer_v0
from ..multiagent.tasks import FAILURES, tally_failures
from ..multiagent.vector import SplitFlyerMultiAgentVectorEnv
from ..params import PhysicsModel

AIRBORNE = 0.1  # m: a bicopter counts as airborne above this CoM height (resting height 2 cm)


def _zeros(env):
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}


def fly(split: str, seed: int = 0, **kwargs) -> dict:
    """One episode of ``parallel_env(split=split, action_type="residual", **kwargs)`` with the
    baseline; logs time, mode, both bodies' positions and yaw rates, and who ended how."""
    env = splitflyer_v0.parallel_env(split=split, action_type="residual", **kwargs)
    env.reset(seed=seed)
    w = env.world
    log = dict(t=[], docked=[], position=[], yaw_rate=[], terminated={}, truncated=[])
    while env.agents:
        _, _, term, trunc, infos = env.step(_zeros(env))
        for a, t in term.items():
            if t:
                log["terminated"][a] = [k for k in FAILURES if infos[a][k]]
        log["truncated"] += [a for a, t in trunc.items() if t]
        x = w.body_state()[0]
        log["t"].append(env.core.time[0])
        log["docked"].append(bool(w.docked[0]))
        log["position"].append(x[:, 0:3].copy())
        log["yaw_rate"].append(x[:, 12].copy())
    for k in ("t", "docked", "position", "yaw_rate"):
        log[k] = np.array(log[k])
    log["dt"] = env.core.dt
    return log


def sequential_through_env(seed: int = 0) -> dict:
    """``split="ground"``: the longest time both bicopters are airborne together, and failures."""
    log = fly("ground", seed)
    up = ~log["docked"] & np.all(log["position"][:, :, 2] > AIRBORNE, axis=1)
    best = run = 0
    for u in up:
        run = run + 1 if u else 0
        best = max(best, run)
    log["airborne_together_s"] = best * log["dt"]
    return log


def midair_success(num_episodes: int = 100, seed: int = 0, domain_randomization=True, policy=None, **kwargs) -> dict:
    """Success rate of the mid-air split over seeded episodes (arena i: seed + i), batched.

    ``policy``: a shared per-agent policy ``obs (W A, obs_dim) -> actions``, None for residual 0
    (the baseline). ``kwargs`` go to the multi-agent vector env (default ``split="midair"``,
    ``action_type="residual"``). Success: no agent terminated (crash, arena, flip, collision,
    non-finite) before the time limit. Returns ``success`` (episodes,) floats, ``success_rate``,
    ``failure_reasons`` (counts) and the median final distance of the successful modules to their
    own hover point."""
    kwargs = {"split": "midair", "action_type": "residual", **kwargs}
    venv = SplitFlyerMultiAgentVectorEnv(num_episodes, domain_randomization=domain_randomization, **kwargs)
    obs, _ = venv.reset(seed=seed)
    W, A, D = venv.num_envs, venv.num_agents, venv.core.act_dim
    failed = np.zeros(W, dtype=bool)
    reasons: dict[str, int] = {}
    finished = np.zeros(W, dtype=bool)
    final_err = np.full((W, A), np.nan)
    zero = np.zeros((W, A, D))
    while not finished.all():
        act = zero if policy is None else np.asarray(policy(obs.reshape(W * A, -1)), dtype=np.float32).reshape(W, A, D)
        obs, _, term, _, info = venv.step(act)
        new_fail = term.any(axis=1) & ~finished
        tally_failures(reasons, info, new_fail)
        failed |= new_fail
        ended = info["reset"] & ~finished
        final_err[ended] = info["position_error"][ended]
        finished |= info["reset"]
    ok = ~failed
    return dict(episodes=W, seed=seed, successes=int(ok.sum()), success_rate=float(ok.mean()),
                success=ok.astype(float), failure_reasons=reasons,
                final_error_median=float(np.nanmedian(final_err[ok])) if ok.any() else float("nan"))


def redock_success(num_episodes: int = 100, seed: int = 0, split: str = "midair_redock", domain_randomization=True,
                   **kwargs) -> dict:
    """The baseline's re-docking (residual action 0) over seeded arenas (arena i: seed + i), batched:
    ``docking_rate`` (the robot re-docked before the episode's end), ``success_rate`` (re-docked and
    no agent terminated), the time from the release to the docking (``dock_times`` s, of the docked
    arenas) and the failure reasons of the arenas that ended early."""
    kwargs = {"split": split, "action_type": "residual", **kwargs}
    venv = SplitFlyerMultiAgentVectorEnv(num_episodes, domain_randomization=domain_randomization, **kwargs)
    venv.reset(seed=seed)
    core = venv.core
    W = venv.num_envs
    finished = np.zeros(W, dtype=bool)
    failed = np.zeros(W, dtype=bool)
    dock_t = np.full(W, np.nan)
    reasons: dict[str, int] = {}
    zero = np.zeros((W, venv.num_agents, core.act_dim))
    while not finished.all():
        _, _, term, _, info = venv.step(zero)
        now = np.isfinite(core.dock_done_t) & np.isnan(dock_t) & ~finished
        dock_t[now] = core.dock_done_t[now] - core.split_done_t[now]
        new_fail = term.any(axis=1) & ~finished
        tally_failures(reasons, info, new_fail)
        failed |= new_fail
        finished |= info["reset"]
    docked = np.isfinite(dock_t)
    return dict(episodes=W, seed=seed, docking_rate=float(docked.mean()), success_rate=float((docked & ~failed).mean()),
                dock_times=dock_t[docked], failure_reasons=reasons)


def redock_figure(log: dict, path: str) -> None:
    """Heights and horizontal distance of the two modules through a split and a re-docking."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, p = log["t"], log["position"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    for k, (name, c) in enumerate((("Bicopter-CW", "tab:red"), ("Bicopter-CCW", "tab:blue"))):
        ax[0].plot(t, p[:, k, 2], c, label=name)
    ax[1].plot(t, libm.hypot(p[:, 0, 0] - p[:, 1, 0], p[:, 0, 1] - p[:, 1, 1]), "k")
    for a in ax:
        for name, tt, ls in (("split", log["t_split"], "--"), ("docked", log["t_dock"], ":")):
            if tt is not None and np.isfinite(tt):
                a.axvline(tt, color="0.4", ls=ls, lw=0.9, label=name)
        a.set_xlabel("t (s)")
    ax[0].set(ylabel="height z (m)", title="split, separate, return, rise from below, dock")
    ax[1].set(ylabel="horizontal distance CW-CCW (m)", title="the lower module's approach")
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fly_redock(seed: int = 0, search: int = 50, **kwargs) -> dict:
    """The first re-docking episode (noiseless, nominal) that docks from ``seed`` on (``search``
    seeds at most; the last one tried if none docks), logged: the one the figure shows, its seed
    in ``"seed"``."""
    for s in range(int(seed), int(seed) + int(search)):
        log = _fly_redock_once(s, **kwargs)
        if np.isfinite(log["t_dock"]):
            break
    return log


def _fly_redock_once(seed: int, **kwargs) -> dict:
    env = splitflyer_v0.parallel_env(split="midair_redock", action_type="residual", sensor_noise=False, **kwargs)
    env.reset(seed=seed)
    core, w = env.core, env.world
    t, pos = [], []
    while env.agents:
        env.step({a: np.zeros(3, np.float32) for a in env.agents})
        xq = w.quad.sim.position[0]
        xm = w.modules.sim.position
        t.append(float(core.time[0]))
        pos.append(np.stack([xq + w.quad.sim.rotation[0] @ w.module_pos[k] if w.docked[0] else xm[k] for k in range(2)]))
    return {"t": np.array(t), "position": np.array(pos), "t_split": float(core.split_done_t[0]),
            "t_dock": float(core.dock_done_t[0]), "seed": seed}


def midair_figure(log: dict, path: str) -> None:
    """Heights, horizontal positions and yaw rates of both modules through a mid-air split."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, p, wz = log["t"], log["position"], log["yaw_rate"]
    t_split = t[np.argmax(~log["docked"])] if (~log["docked"]).any() else None
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    for k, (name, c) in enumerate((("Bicopter-CW", "tab:red"), ("Bicopter-CCW", "tab:blue"))):
        ax[0].plot(t, p[:, k, 2], c, label=name)
        ax[1].plot(t, p[:, k, 0], c, label=name)
        ax[2].plot(t, wz[:, k], c, label=name)
    for a in ax:
        if t_split is not None:
            a.axvline(t_split, color="0.5", ls="--", lw=0.8)
        a.set_xlabel("t (s)")
    for a in (ax[2],):
        for v in (8.7, -8.7):
            a.axhline(v, color="g", ls=":", lw=0.8)
    ax[0].set(ylabel="height z (m)", title="mid-air split (dashed): heights")
    ax[1].set(ylabel="x (m)", title="moving apart to the own hover points")
    ax[2].set(ylabel="yaw rate (rad/s)", title="spin-up by reaction torque (±8.7: mode switch)")
    ax[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def multiagent_section(out_dir: str, seed: int = 0, episodes: int = 100, short: bool = False) -> str:
    """The report's multi-agent section (Markdown) and its figure ``midair_split.png``."""
    mid = midair_success(episodes, seed=seed)
    nominal = midair_success(episodes, seed=seed, domain_randomization=False)
    # the same arenas with the wakes between the modules on (PhysicsModel.downwash, splitflyer_env.downwash)
    wakes = midair_success(episodes, seed=seed, physics=PhysicsModel.paper().replace(downwash=True))
    redock = {name: redock_success(episodes, seed=seed, **kw) for name, kw in (
        ("domain randomisation", {}), ("nominal parameters", {"domain_randomization": False}),
        ("domain randomisation, downwash on", {"physics": PhysicsModel.paper().replace(downwash=True)}),
        ("start split, then dock, domain randomisation", {"split": "start_split_dock"}))}
    redock_log = fly_redock(seed)
    redock_figure(redock_log, os.path.join(out_dir, "redocking.png"))
    example = fly("midair", seed=seed)
    os.makedirs(out_dir, exist_ok=True)
    midair_figure(example, os.path.join(out_dir, "midair_split.png"))
    rows = ["| experiment (through `splitflyer_v0`, residual action 0) | paper | simulation |", "|---|---|---|"]
    if not short:
        seq = sequential_through_env(seed)
        fails = seq["terminated"] or "none"
        rows.append(f"| sequential experiment (`split=\"ground\"`, seed {seed}): both bicopters airborne together "
                    f"| > 20 s | {seq['airborne_together_s']:.1f} s; terminated: {fails} |")
    for name, r in (("domain randomisation", mid), ("nominal parameters", nominal),
                    ("domain randomisation, downwash on (`PhysicsModel.downwash`)", wakes)):
        rows.append(f"| mid-air split (`split=\"midair\"`, release at 3 s, 10-s episodes), {name}, "
                    f"{r['episodes']} episodes, seeds {seed}-{seed + r['episodes'] - 1} | not flown (future work) | "
                    f"success {r['successes']}/{r['episodes']} = {100 * r['success_rate']:.0f} %; failures "
                    f"{r['failure_reasons'] or 'none'}; median final distance to the own hover point "
                    f"{100 * r['final_error_median']:.1f} cm |")
    return "\n".join([
        "## The multi-agent env: the same baseline as two module agents", "",
        "Each module's flight software is an agent of `splitflyer_env.splitflyer_v0` (its own board, its own "
        "two motors, the shared motion capture). Residual action 0 is the baseline above. The mid-air success "
        "rate is the number residual learning will be asked to beat.", "",
        *rows, "",
        "Mid-air strategy of the baseline: the docked quadcopter hovers without spin; at the release each "
        "board re-opens its mode detection and flies the quadcopter law on its own two motors without the "
        "yaw channel (thrust share scaled to its own weight) while its reaction torque spins it up from rest; "
        "at |ψ̇| > 8.7 rad/s (50 ms debounce) it switches to the paper's bicopter law. The references first "
        "spread the modules 0.1 m vertically beyond their docked offsets (1 s), then move them to their own "
        "hover points 1 m apart (2 s). Spinning the quadcopter up before the release would help only the "
        "module whose spin direction matches: the other would have to reverse its spin through zero.", "",
        "![midair_split.png](midair_split.png)", "",
        f"A mid-air split (seed {seed}, nominal parameters): heights, x positions and yaw rates of both modules.", "",
        "### Re-docking in flight", "",
        "The paper's future work, simulated: `split=\"midair_redock\"` releases at 3 s, spreads and separates as "
        "above, holds 1 s, then comes back and docks; `\"start_split_dock\"` starts as two bicopters and docks. "
        "The latch (`splitflyer_env.dock.LatchParams`, every tolerance a stated modelling choice) catches the "
        "modules in the docked configuration within 10 mm vertically, 30 mm horizontally, 0.5 m/s relative "
        "speed, 14 deg tilt and 15 deg of its keyed yaw detent (the CCW module +90 deg from the CW one); the merge is inelastic (momenta conserved, the "
        "counter-rotation absorbed by the clutch) into the two-module body (the attachment fell at the split). "
        "Baseline strategy (residual action 0, the same per-module software; nothing shared between the "
        "boards): the upper CW module flies back to its docked point and holds; the lower CCW module flies to "
        "0.25 m below its docked point, out of the strongest wake, and rises at 0.1 m/s; both keep their "
        "bicopter law and spin (the clutch takes the relative spin); once latched, both boards restart on "
        "the quadcopter law (they closed the latch themselves, so they do not need the take-off detection, "
        "which reads a yaw rate the clutch has just brought near zero).", "",
        "| re-docking (through `splitflyer_v0`, residual action 0) | episodes | docked | docked, no agent "
        "terminated | release to docked (s), median [min, max] | failures |",
        "|---|---|---|---|---|---|",
        *[f"| {name} | {r['episodes']} (seeds {seed}-{seed + r['episodes'] - 1}) | {100 * r['docking_rate']:.0f} % "
          f"| {100 * r['success_rate']:.0f} % | " + (f"{np.median(r['dock_times']):.2f} [{r['dock_times'].min():.2f}, "
                                                    f"{r['dock_times'].max():.2f}]" if r['dock_times'].size else "-")
          + f" | {r['failure_reasons'] or 'none'} |" for name, r in redock.items()], "",
        "The paper's bicopter law holds a hover point to several cm (its horizontal error is the report's "
        "15-20 cm RMS on the circle), so the baseline rarely brings the two modules within the latch's 30 mm: "
        "re-docking is an open task for learned policies (and a harder one with the wakes on, where the lower "
        "module rises into the upper one's wake). After a docking the body flies above its set point for a while "
        "(about 0.15 m in the figure): the boards' quadcopter law keeps the 55.1 g body's weight in its "
        "feed-forward, and the re-docked body is 3.1 g lighter (the boards have no per-episode parameters).", "",
        "![redocking.png](redocking.png)", "",
        f"A split and a re-docking (nominal parameters, no sensor noise; seed {redock_log['seed']}, the first from "
        f"{seed} on whose episode docks, searched by `fly_redock`): the modules' heights and their horizontal "
        "distance; dashed: the release, dotted: the docking.", "",
    ])


__all__ = ["fly", "sequential_through_env", "midair_success", "midair_figure", "redock_success", "redock_figure",
           "fly_redock", "multiagent_section"]
