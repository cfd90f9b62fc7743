"""Benchmark: physics world-steps per second and environment steps per second.

    python -m splitflyer_env.bench [--repeats R] [--no-envs] [--quick] [--only TEXT] [--train]
    python -m splitflyer_env.bench --against REV | --against-path DIR [--rounds N] [--no-train] [--json PATH]

Each figure is the best of several repeats (``--repeats``) of a timed loop after a warm-up call
(numba compiles on first use, about 30 s plus one to two minutes for the parallel builds; the
cache makes later runs start fast). Prints the machine. ``--quick``: tiny sizes and one short
repeat, to check that the benchmark runs (its figures are not meaningful). ``--only TEXT``: only the env rows whose label
contains TEXT (e.g. ``--only residual``; the physics rows are skipped then). The ``part`` rows say
where an env-step's time goes (physics, firmware, sensors, task, the shell;
:func:`splitflyer_env.bench_envs.bench_step_parts`, and for one multi-agent arena
:func:`splitflyer_env.multiagent.bench.bench_ma_step_parts`). The ``target`` lines at the end
give each target of issue 19 with the current tree's figure against the issue's absolute one
(``--train`` adds the training lines: end-to-end PPO env-steps/s of the headline config, and the
seconds to train the headline policy with the fast headline recipe; ``--train-config`` one config
for both).

The issue's targets are ratios against 2806791: ``--against REV`` (a revision, checked out as a
temporary git worktree) or ``--against-path DIR`` (an existing checkout) measures every target
in both trees, interleaved in fresh processes, and prints one line per target with both rates,
the ratio, the target and met / not met (:mod:`splitflyer_env.bench_compare`). ``--rounds``
(default 3) baseline / current pairs per target; ``--no-train`` skips training (the longest
row); ``--only TEXT`` keeps the targets whose name contains TEXT; ``--json PATH`` saves every
rate.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform

import numpy as np

from .bench_worker import best_rate, physics_rate
from .params import PhysicsModel

__all__ = ["best_rate", "bench_physics", "cpu_model", "machine", "main"]


def cpu_model() -> str:
    """The CPU's model name (Linux: /proc/cpuinfo), else the platform's processor string."""
    with contextlib.suppress(OSError), open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def machine() -> str:
    return f"{cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}"


QUICK_WORLDS = (1, 64)


def bench_physics(worlds=(1, 64, 1024, 4096), substeps: int = 10, repeats: int = 5, min_time: float = 0.3,
                  physics: PhysicsModel | None = None, label: str = "physics") -> list[tuple[str, float]]:
    """World-physics-steps/s of the bicopter at each batch size (hover thrust, ground on).

    ``physics`` selects the model (default: the paper's); ``label`` prefixes the rows.
    """
    out = []
    for n in worlds:
        rate = physics_rate(n, substeps, repeats, min_time, physics=physics)
        out.append((f"{label} N={n:5d} world-steps/s", rate))
        if n == 1:
            out.append((f"{label} N=    1 us per control step (10 physics steps)", 1e6 * substeps / rate))
    return out


def target_lines(rows: list[tuple[str, float]], train_values: dict[str, float] | None = None, quick: bool = False,
                 train_config: str | None = None) -> list[str]:
    """One line per target of issue 19 from the current tree's ``rows`` and ``train_values`` (the
    training lines' figures by target name): its figure against the issue's absolute one (the
    issue's ratios need ``--against``)."""
    from .bench_compare import BASELINE_REV, fmt, targets
    from .bench_worker import TRAIN_KINDS

    by_label, train_values = dict(rows), train_values or {}
    out = []
    for t in targets(quick=False, train_config=train_config):
        training = t.spec["kind"] in TRAIN_KINDS
        value = train_values.get(t.name) if training else by_label.get(t.row)
        head = f"target {t.name} {t.unit}" if t.is_target else f"{t.name} {t.unit} (for information)"
        ratio = f"ratio >= {t.ratio:g}x: --against {BASELINE_REV}" if t.is_target else f"ratio: --against {BASELINE_REV}"
        if value is None:
            why = "--quick" if quick else ("no --train" if training else "row not run")
            out.append(f"{head}: not measured ({why}); absolute {t.bound()}; {ratio}")
            continue
        reached = value <= t.absolute if t.lower_is_better else value >= t.absolute
        out.append(f"{head}: {fmt(value)}, absolute {t.bound()} {'reached' if reached else 'not reached'}; {ratio}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-envs", action="store_true", help="physics only")
    ap.add_argument("--quick", action="store_true",
                    help="tiny sizes, one short repeat: checks that the benchmark runs (figures not meaningful)")
    ap.add_argument("--only", default=None, metavar="TEXT",
                    help="only the env and multi-agent rows whose label contains TEXT (no physics rows); "
                         "with --against: only the targets whose name contains TEXT")
    ap.add_argument("--train", action="store_true",
                    help="also time end-to-end PPO training (the headline config's env-steps/s, the fast headline "
                         "recipe's time to the headline policy; or --train-config for both)")
    cmp = ap.add_argument_group("comparison against a baseline (issue 19's ratios)")
    src = cmp.add_mutually_exclusive_group()
    src.add_argument("--against", metavar="REV", help="baseline revision (a temporary git worktree), e.g. 2806791")
    src.add_argument("--against-path", metavar="DIR", help="baseline: an existing checkout")
    cmp.add_argument("--rounds", type=int, default=3, help="baseline / current pairs per target (default 3)")
    cmp.add_argument("--no-train", action="store_true", help="skip the training target (the longest row)")
    cmp.add_argument("--train-config", default=None, metavar="TOML",
                     help="training config of both training lines and both trees, relative to each tree's root "
                          "(default: the headline config's env-steps/s in both trees; the time to the headline policy "
                          "with the fast headline recipe in the current tree, the headline config in the baseline)")
    cmp.add_argument("--json", metavar="PATH", help="save every rate, the machine and both revisions")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats must be at least 1, got {args.repeats}")
    if args.rounds < 1:
        ap.error(f"--rounds must be at least 1, got {args.rounds}")
    from .bench_compare import BenchError
    if args.against is not None or args.against_path is not None:
        from . import bench_compare

        try:
            return bench_compare.main(args)
        except BenchError as err:
            ap.error(str(err))
    compare_only = [name for name in ("rounds", "json", "no_train") if getattr(args, name) != ap.get_default(name)]
    if compare_only:
        ap.error(f"--{compare_only[0].replace('_', '-')} needs --against REV or --against-path DIR")
    print(f"machine: {machine()}")
    if args.quick:
        print("--quick: tiny sizes, one short repeat; the figures are not meaningful")
        repeats, min_time, physics_kw = 1, 0.02, dict(worlds=QUICK_WORLDS)
    else:
        repeats, min_time, physics_kw = args.repeats, 0.3, {}
    rows = []
    if args.only is None:
        rows += bench_physics(repeats=repeats, min_time=min_time, **physics_kw)
        # every PhysicsModel effect on (rotor momentum, speed-scaled drag, asymmetric lag, ground effect)
        rows += bench_physics(repeats=repeats, min_time=min_time, physics=PhysicsModel.full(),
                              label="physics full model", **physics_kw)
    if not args.no_envs:
        from .bench_envs import CASES, QUICK_CASES, bench_envs
        from .multiagent.bench import CASES as MA_CASES
        from .multiagent.bench import QUICK_CASES as MA_QUICK
        from .multiagent.bench import bench_ma_step_parts, bench_multiagent

        def pick(cases):
            return tuple(c for c in cases if args.only is None or args.only in c[0])

        rows += bench_envs(repeats=repeats, min_time=min_time, cases=pick(QUICK_CASES if args.quick else CASES))
        if args.only is None or "part" in args.only:
            from .bench_envs import PART_CASES, bench_step_parts

            rows += bench_step_parts(repeats=repeats, min_time=min_time, worlds=(1, 16) if args.quick else (1, 1024),
                                     cases=PART_CASES[:1] if args.quick else PART_CASES)
        if args.quick:
            rows += bench_multiagent(repeats=repeats, min_time=min_time, cases=pick(MA_QUICK), num_worlds=8)
        else:
            rows += bench_multiagent(repeats=repeats, min_time=min_time, cases=pick(MA_CASES))
        if args.only is None or "part" in args.only:
            rows += bench_ma_step_parts(repeats=repeats, min_time=min_time, worlds=(1, 8) if args.quick else (1, 1024))
    train_values = {}
    if args.train:
        from .bench_compare import REPO, run_child, train_targets, tree_spec

        for t in train_targets(quick=args.quick, train_config=args.train_config):
            train_values[t.name] = run_child(REPO, [tree_spec(t.spec, "current")], min(repeats, 2), 0.0,
                                             REPO)["rates"][0]
            rows.append((f"{t.name} {t.unit}", train_values[t.name]))
    if not rows:
        ap.error(f"--only {args.only!r} matches no row")
    width = max(len(label) for label, _ in rows)
    for label, value in rows:
        print(f"{label:<{width}}  {value:>14,.1f}")
    print()
    for line in target_lines(rows, train_values, quick=args.quick, train_config=args.train_config):
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
