"""``python -m train.ma_compare [--episodes 50] [--seeds 5] [--reps 2000] [--tasks ...] [--no-video]``

The multi-agent benchmark report, ``train/reports/multiagent.md``: every task of
:mod:`splitflyer_env.multiagent.tasks` x every row, from the committed models, on the same seeded
evaluation arenas (arena j: seed 10**9 + j for every row), under the task's training conditions and
its held-out condition (never trained on). Rows:

* **baseline**: the paper's per-module firmware, residual 0;
* **tuned baseline**: its split law's gains tuned by Optuna on the task's training conditions with the
  learners' agent-step budget (``python -m train.tune_baseline``, ``train/models/multiagent_<task>_tuned_baseline``);
* **shared residual PPO** (``multiagent_<task>_ppo``): one policy for every module, on the baseline;
* **shared residual PPO, tuned + envelope** (``multiagent_<task>_safe_ppo``): on the tuned baseline,
  inside the safety envelope (``safety="envelope"``), trained and flown so;
* **MAPPO, tuned + envelope** (``multiagent_<task>_safe_mappo``, ``python -m train.mappo``): the same with
  a centralised critic (the actor, deployed, reads only its agent's observation);
* **RLlib shared residual PPO** (where a ``python -m train.rllib`` run is committed): evaluated by the
  same evaluator in the RLlib venv when it was trained (its ``metadata.json``), read here.

Statistics as in ``train/reports``: success rate = mean over (training seed x arena) with a 95 %
stratified-bootstrap interval (runs resampled within each arena, numpy seeded), h-RMS = IQM over
(seed x arena x module) with the same bootstrap; the baselines, deterministic on these arenas, have
point intervals. Targets (computed): a learned row beats the baseline when its interval's low end
is above the baseline's rate. Also writes a figure per task (``ma_<task>.png``) and a GIF of the
task's best learned row beside the baseline (``ma_<task>.gif``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import textwrap
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from splitflyer_env.bench import cpu_model
from splitflyer_env.multiagent.tasks import TASK_NAMES, TASKS, evaluate_task, task_table

from .common import REPO, TrainedPolicy, _git_commit, env_kwargs
from .compare import EVAL_SEED, _seed_dirs, _trim_mean

ACTION_TYPE = "residual_acceleration"  # every row flies this action type (residual 0: the baseline)
LEARNED = (  # (row, config suffix)
    ("shared residual PPO", "ppo"),
    ("shared residual PPO, tuned + envelope", "safe_ppo"),
    ("MAPPO (central critic), tuned + envelope", "safe_mappo"),
)
RLLIB_ROW = "RLlib shared residual PPO"


@dataclass
class Row:
    name: str
    learned: bool
    results: dict = field(default_factory=dict)  # condition -> list of results
    train_steps: list = field(default_factory=list)
    train_wall: list = field(default_factory=list)
    note: str = ""


def _flown_kwargs(pol: TrainedPolicy) -> dict:
    """The env arguments a trained run flies with (its config's, the tuned gains loaded), task removed."""
    kw = env_kwargs(pol.config)
    kw.pop("task", None)
    return kw


def evaluate_rows(task: str, models: Path, seeds: int, episodes: int) -> list[Row]:
    from .tune_baseline import load_gains

    rows = [Row("baseline (residual 0)", False), Row("tuned baseline (Optuna, same budget)", False)]
    tuned = models / f"multiagent_{task}_tuned_baseline"
    gains = load_gains(tuned)[0] if (tuned / "gains.json").is_file() else None
    for cond, held in (("training conditions", False), ("held-out", True)):
        rows[0].results[cond] = [evaluate_task(task, None, episodes, EVAL_SEED, held, action_type=ACTION_TYPE)]
        if gains is not None:
            rows[1].results[cond] = [evaluate_task(task, None, episodes, EVAL_SEED, held, action_type=ACTION_TYPE,
                                                   baseline_gains=gains)]
    if gains is None:
        rows.pop(1)
    for name, suffix in LEARNED:
        if not (models / f"multiagent_{task}_{suffix}").is_dir():
            continue  # a row not trained for this task
        runs = _seed_dirs(models, f"multiagent_{task}_{suffix}", seeds)  # all of them, or a clear error
        row = Row(name, True)
        for run in runs:
            pol = TrainedPolicy(run)
            kw = _flown_kwargs(pol)
            for cond, held in (("training conditions", False), ("held-out", True)):
                row.results.setdefault(cond, []).append(evaluate_task(task, pol, episodes, EVAL_SEED, held, **kw))
            row.train_steps.append(pol.metadata.get("num_timesteps", 0))
            row.train_wall.append(pol.metadata.get("wall_clock_s", float("nan")))
        row.note = f"`{runs[0].parent.name}`, seeds {', '.join(r.name[5:] for r in runs)}"
        rows.append(row)
    rl = models / f"multiagent_{task}_rllib_ppo"
    metas = sorted(rl.glob("seed_*/metadata.json"))
    if metas:
        row = Row(RLLIB_ROW, True, note=f"`{rl.name}` (evaluated in the RLlib venv by the same evaluator)")
        for m in metas:
            meta = json.loads(m.read_text())
            for cond, key in (("training conditions", "evaluation"), ("held-out", "evaluation_heldout")):
                ev = meta.get(key)
                if ev and ev.get("episodes") == episodes and ev.get("seed") == EVAL_SEED:
                    row.results.setdefault(cond, []).append({k: np.asarray(v) if isinstance(v, list) else v
                                                             for k, v in ev.items()})
            row.train_steps.append(meta.get("agent_steps", 0))
            row.train_wall.append(meta.get("wall_clock_s", float("nan")))
        if row.results:
            rows.append(row)
    return rows


# --------------------------------------------------------------------------- statistics
def row_stats(results: list[dict], reps: int) -> dict:
    """Point and 95 % stratified-bootstrap interval of success (mean) and h-RMS (IQM), and summaries."""
    succ = np.stack([r["success"].astype(float) for r in results])  # (runs, arenas)
    h = np.stack([r["h_rms"] for r in results])  # (runs, arenas, modules)
    n, T = succ.shape
    rng = np.random.RandomState(0)
    idx = rng.randint(0, n, size=(reps, n, T))
    cols = np.arange(T)[None, None, :]
    boot_s = succ[idx, cols].mean(axis=(1, 2))
    boot_h = (np.array([float(_trim_mean(h[idx[b], cols[0]])) for b in range(reps)]) if np.isfinite(h).any()
              else np.full(reps, np.nan))
    reasons: dict = {}
    for r in results:
        for k, v in r["failure_reasons"].items():
            reasons[k] = reasons.get(k, 0) + int(v)
    settle = np.concatenate([np.ravel(r["settle_time"]) for r in results]) if "settle_time" in results[0] else np.array([])
    sep = np.concatenate([np.ravel(r["min_separation"]) for r in results]) if "min_separation" in results[0] else np.array([])
    dock = np.concatenate([np.ravel(r["dock_time"]) for r in results]) if "dock_time" in results[0] else np.array([])
    out = {"success": (float(succ.mean()), *map(float, np.percentile(boot_s, [2.5, 97.5]))),
           "h_rms": (float(_trim_mean(h)), *map(float, np.nanpercentile(boot_h, [2.5, 97.5]))) if np.isfinite(boot_h).any()
           else (float("nan"),) * 3,
           "runs": n, "arenas": T, "failures": reasons,
           "collision_rate": reasons.get("collision", 0) / (n * T),
           "settled": float(np.isfinite(settle).mean()) if settle.size else float("nan"),
           "settle_median": float(np.nanmedian(settle)) if np.isfinite(settle).any() else float("nan"),
           "min_sep_median": float(np.nanmedian(sep)) if np.isfinite(sep).any() else float("nan"),
           "docked": float(np.isfinite(dock).mean()) if dock.size and np.isfinite(dock).any() else 0.0,
           "per_run_success": [float(s) for s in succ.mean(axis=1)]}
    return out


def targets(stats: dict, min_runs: int = 1) -> dict:
    """Per task, from ``stats[task][condition][row]``: the best learned row (by success, training
    conditions, among rows of at least ``min_runs`` training seeds: a single seed's interval over
    seeds is a point) and whether its interval is above the baseline's rate (and the tuned
    baseline's); every learned row below the baseline anywhere (point below; "apart" if its
    interval's top is below)."""
    out = {}
    for task, conds in stats.items():
        tr = conds["training conditions"]
        base = tr["baseline (residual 0)"]["success"][0]
        tuned = tr.get("tuned baseline (Optuna, same budget)", {}).get("success", (float("nan"),))[0]
        learned = {k: v for k, v in tr.items() if k not in ("baseline (residual 0)", "tuned baseline (Optuna, same budget)")}
        eligible = {k: v for k, v in learned.items() if v["runs"] >= min_runs}
        best = max(eligible, key=lambda k: eligible[k]["success"][0]) if eligible else None
        below = []
        for cond, rows in conds.items():
            b = rows["baseline (residual 0)"]["success"][0]
            for k, v in rows.items():
                if k in learned and v["success"][0] < b:
                    below.append((cond, k, v["success"], b, v["success"][2] < b))
        out[task] = {"best": best, "baseline": base, "tuned": tuned,
                     "best_success": learned[best]["success"] if best else None,
                     "beats_baseline": bool(best and learned[best]["success"][1] > base),
                     "beats_tuned": bool(best and learned[best]["success"][1] > tuned),
                     "below": below, "not_eligible": sorted(set(learned) - set(eligible)), "min_runs": min_runs}
    return out


# --------------------------------------------------------------------------- figures and videos
def task_figure(task: str, stats: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conds = list(stats)
    names = list(stats[conds[0]])
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    w = 0.8 / len(conds)
    for j, cond in enumerate(conds):
        x = np.arange(len(names)) + (j - 0.5 * (len(conds) - 1)) * w
        for i, metric in enumerate(("success", "h_rms")):
            vals = np.array([stats[cond].get(n, {}).get(metric, (np.nan,) * 3) for n in names], dtype=float)
            scale = 100.0 if metric == "success" else 1.0
            err = np.abs(vals[:, 1:].T - vals[:, 0]) * scale
            ax[i].bar(x, vals[:, 0] * scale, w, yerr=err, capsize=2, label=cond)
    for i, label in enumerate(("success rate (%)", "h-RMS after the split, IQM (m)")):
        ax[i].set_xticks(np.arange(len(names)))
        ax[i].set_xticklabels([textwrap.fill(n, 16) for n in names], fontsize=7)
        ax[i].set_ylabel(label)
    ax[0].legend(fontsize=8)
    fig.suptitle(f"{TASKS[task].title} (`{task}`): every row, 95 % intervals")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _frames(task: str, policy, kwargs: dict, seed: int, every: int, size: tuple) -> list[np.ndarray]:
    from splitflyer_env import splitflyer_v0

    env = splitflyer_v0.parallel_env(task=task, render_mode="rgb_array", render_size=size, **kwargs)
    obs, _ = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    frames, k = [env.render()], 0
    while env.agents:
        agents = list(env.agents)
        if policy is None:
            act = {a: np.zeros(env.action_space(a).shape, np.float32) for a in agents}
        else:
            a = np.asarray(policy(np.stack([obs[a] for a in agents])))
            act = {ag: a[i].astype(np.float32) for i, ag in enumerate(agents)}
        obs, *_ = env.step(act)
        k += 1
        if k % every == 0 or not env.agents:
            frames.append(env.render())
    env.close()
    return frames


def task_video(task: str, best: tuple[str, Path], base_success: np.ndarray, best_success: np.ndarray, path: Path,
               every: int = 10, size: tuple = (260, 260)) -> str:
    """A GIF of the baseline (left) beside the best learned row's seed-0 run (right) on one evaluation
    arena: the first (in seed order) where their outcomes differ, else the first; returns the caption."""
    from PIL import Image

    name, run = best
    differ = np.flatnonzero(base_success != best_success)
    j = int(differ[0]) if differ.size else 0
    seed = EVAL_SEED + j
    left = _frames(task, None, {"action_type": ACTION_TYPE}, seed, every, size)
    pol = TrainedPolicy(run)
    right = _frames(task, pol, _flown_kwargs(pol), seed, every, size)
    n = max(len(left), len(right))
    pad = lambda fr: fr + [fr[-1]] * (n - len(fr))  # noqa: E731 - hold the last frame of the shorter episode
    imgs = [Image.fromarray(np.concatenate([a, b], axis=1)) for a, b in zip(pad(left), pad(right))]
    imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(1000 * every * 0.01), loop=0,
                 optimize=True)
    outcome = lambda s: "succeeds" if s else "fails"  # noqa: E731
    why = "the first evaluation arena where the two rows' outcomes differ" if differ.size else \
        "the first evaluation arena (the two rows' outcomes agree on every arena)"
    return (f"Left: the baseline ({outcome(base_success[j])}); right: {name}, `{run.parent.name}/{run.name}` "
            f"({outcome(best_success[j])}); arena seed {seed}, {why}; real time (one frame per {every} control steps).")


# --------------------------------------------------------------------------- report
def _fmt(v: tuple, pct: bool) -> str:
    p, lo, hi = v
    if not np.isfinite(p):
        return "-"
    if pct:
        return f"{100 * p:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"
    return f"{p:.3f} [{lo:.3f}, {hi:.3f}]"


def task_section(task: str, rows: list[Row], stats: dict, tgt: dict, video: str | None) -> list[str]:
    spec = TASKS[task]
    lines = [f"## {spec.title} (`{task}`)", "", f"{spec.description[0].upper() + spec.description[1:]}. Success: "
             f"{spec.success_rule}. Held out: {spec.heldout_text}.", ""]
    for cond, st in stats.items():
        lines += [f"**{cond}**", "",
                  "| row | runs | success | h-RMS after the split (m) | settled | settle time (s, median) | "
                  "min separation (m, median) | collisions / arena | docked | failures (all runs) |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for row in rows:
            if row.name not in st:
                continue
            s = st[row.name]
            lines.append(f"| {row.name} | {s['runs']} | {_fmt(s['success'], True)} | {_fmt(s['h_rms'], False)} | "
                         f"{100 * s['settled']:.0f} % | {s['settle_median']:.2f} | {s['min_sep_median']:.3f} | "
                         f"{s['collision_rate']:.2f} | {100 * s['docked']:.0f} % | {s['failures'] or 'none'} |")
        lines.append("")
    notes = [f"* {r.name}: {r.note}; training {int(np.mean(r.train_steps)):,} agent-steps, "
             f"{np.nanmean(r.train_wall):.0f} s wall-clock per run (mean)" for r in rows if r.learned]
    lines += notes + [""]
    t = tgt
    if t["best"]:
        lo = t["best_success"][1]
        lines.append(f"Best learned row (training conditions): **{t['best']}**, {_fmt(t['best_success'], True)}: "
                     f"{'above' if t['beats_baseline'] else 'not above'} the baseline's {100 * t['baseline']:.0f} % "
                     f"(interval low end {100 * lo:.0f} %), {'above' if t['beats_tuned'] else 'not above'} the tuned "
                     f"baseline's {100 * t['tuned']:.0f} %.")
        if t["not_eligible"]:
            lines.append(f"Not eligible as the best row (fewer than {t['min_runs']} training seeds; its interval, over "
                         f"seeds, is a point): {', '.join(t['not_eligible'])}.")
        if t["below"]:
            lines.append("Learned rows below the baseline's success rate: " + "; ".join(
                f"{k} ({c}): {100 * v[0]:.0f} % against {100 * b:.0f} %{' (intervals apart)' if apart else ''}"
                for c, k, v, b, apart in t["below"]) + ".")
        lines.append("")
    lines += [f"![{task}](ma_{task}.png)", ""]
    if video:
        lines += [f"![{task} video](ma_{task}.gif)", "", video, ""]
    return lines


def throughput_lines(all_rows: dict) -> list[str]:
    lines = ["## Training throughput (end to end, as recorded in each run's metadata)", "",
             "| row | runs | agent-steps per run | wall-clock per run (s) | agent-steps / s |", "|---|---|---|---|---|"]
    agg: dict = {}
    for rows in all_rows.values():
        for r in rows:
            if r.learned:
                a = agg.setdefault(r.name, [[], []])
                a[0] += r.train_steps
                a[1] += r.train_wall
    for name, (steps, walls) in agg.items():
        rate = np.array(steps, float) / np.array(walls, float)
        lines.append(f"| {name} | {len(steps)} | {int(np.mean(steps)):,} | {np.nanmean(walls):.0f} | {np.nanmean(rate):,.0f} |")
    lines += ["", "Wall-clocks as recorded on a shared machine: the SB3 runs trained two at a time on the 2 cores (one "
              "torch and numba thread each, `python -m train.sweep`), the RLlib run (one env runner) beside them and "
              "other jobs; quiet figures come from `python -m train.throughput` and a short `python -m train.rllib` "
              "run on an otherwise idle machine.", ""]
    return lines


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(prog="python -m train.ma_compare", description=__doc__.split("\n\n")[1])
    ap.add_argument("--models", default=str(REPO / "train" / "models"))
    ap.add_argument("--out", default=str(REPO / "train" / "reports"))
    ap.add_argument("--episodes", type=int, default=50, help="evaluation arenas per condition (default 50)")
    ap.add_argument("--seeds", type=int, default=5, help="training seeds per learned row (default 5)")
    ap.add_argument("--reps", type=int, default=2000, help="bootstrap replications (default 2000)")
    ap.add_argument("--tasks", nargs="*", default=list(TASK_NAMES), choices=TASK_NAMES)
    ap.add_argument("--no-video", action="store_true", help="skip the GIFs")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    git = _git_commit()
    t0 = time.time()
    models, out = Path(args.models), Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    all_rows, stats, sections = {}, {}, []
    for task in args.tasks:
        rows = evaluate_rows(task, models, args.seeds, args.episodes)
        all_rows[task] = rows
        stats[task] = {cond: {r.name: row_stats(r.results[cond], args.reps) for r in rows if r.results.get(cond)}
                       for cond in ("training conditions", "held-out")}
        print(f"{task}: " + ", ".join(f"{k} {100 * v['success'][0]:.0f} %"
                                      for k, v in stats[task]["training conditions"].items()), flush=True)
    tgt = targets(stats, min_runs=args.seeds)
    for task in args.tasks:
        task_figure(task, stats[task], out / f"ma_{task}.png")
        video = None
        t = tgt[task]
        best = next((r for r in all_rows[task] if r.name == t["best"]), None)
        if not args.no_video and best is not None and best.name != RLLIB_ROW:
            suffix = dict(LEARNED)[best.name]
            run = _seed_dirs(models, f"multiagent_{task}_{suffix}", 1)[0]
            video = task_video(task, (best.name, run), all_rows[task][0].results["training conditions"][0]["success"],
                               best.results["training conditions"][0]["success"], out / f"ma_{task}.gif")
        sections += task_section(task, all_rows[task], stats[task], t, video)
    command = " ".join(["python -m train.ma_compare", *(argv if argv is not None else sys.argv[1:])])
    met = [k for k, v in tgt.items() if v["beats_baseline"]]
    met_tuned = [k for k, v in tgt.items() if v["beats_tuned"]]
    import torch as _t

    head = [
        "# The multi-agent benchmark: split tasks, the baseline, tuned baseline and learned policies", "",
        f"Generated by `{command}` from the committed models in `train/models/`.", "",
        f"* git commit {git['commit']}{' (dirty)' if git['dirty'] else ''}; {platform.machine()} ({cpu_model()}), "
        f"{os.cpu_count()} cores, torch {_t.__version__}, {time.strftime('%Y-%m-%d')}; {time.time() - t0:.0f} s;",
        f"* evaluation: {args.episodes} arenas per condition, seeds {EVAL_SEED}-{EVAL_SEED + args.episodes - 1}, the same "
        "for every row (arena j of every row and seed: the same start, randomisation draw, noise and gusts), each "
        "flown for one whole episode by `splitflyer_env.multiagent.tasks.evaluate_task`; every row flies "
        f"`action_type=\"{ACTION_TYPE}\"` (residual 0: the baseline); training seeds 0-{args.seeds - 1} per learned row;",
        f"* statistics: success = mean over (training seed x arena), h-RMS = IQM over (seed x arena x module), each with "
        f"a 95 % stratified-bootstrap interval ({args.reps} replications, runs resampled within each arena, numpy "
        "seeded); settled = modules whose error stays within 0.2 m to the end; min separation = the smallest "
        "clearance between two bodies' collision cylinders from 1 s after the split (<= 0: a collision);",
        "* how the recipe was chosen: the first sweep of residual PPO on the calibrated baseline (1 M agent-steps, "
        "the old multi-agent recipe with the acceleration residual) was seen on two seeds of `split_under_stress` "
        "(30 % and 58 % against the baseline's 54 % and the tuned baseline's 82 %) before the tuned + envelope "
        "rows were added; nothing else was tuned on these arenas.", "",
        "## Tasks", "", task_table(), "",
        "## Targets", "",
        f"* best learned row's success above the baseline's with intervals apart (training conditions): "
        f"**{len(met)} of {len(tgt)} tasks** ({', '.join(met) or 'none'}; the issue asks for at least 3);",
        f"* ... above the tuned baseline's: {len(met_tuned)} of {len(tgt)} ({', '.join(met_tuned) or 'none'}): "
        "what learning adds over tuning the same controller with the same budget;",
        "* learned rows below the baseline's success rate are listed under each task.", "",
    ]
    path = out / "multiagent.md"
    path.write_text("\n".join(head + sections + throughput_lines(all_rows)) + "\n")
    (out / "multiagent.json").write_text(json.dumps(
        {"targets": {k: {kk: vv for kk, vv in v.items()} for k, v in tgt.items()},
         "stats": stats, "episodes": args.episodes, "seeds": args.seeds, "git": git}, indent=1, default=str) + "\n")
    print(f"targets: {len(met)}/{len(tgt)} tasks above the baseline; {path}")
    return path


if __name__ == "__main__":
    main()
