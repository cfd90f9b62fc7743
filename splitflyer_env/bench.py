"""Benchmark: physics world-steps per second and environment steps per second.

    python -m splitflyer_env.bench [--repeats R] [--no-envs] [--quick] [--only TEXT]

Each figure is the best of several repeats (``--repeats``) of a timed loop after a warm-up call
(numba compiles on first use, about 10 s plus the parallel builds; the cache makes later runs
start fast). Prints the machine. ``--quick``: tiny sizes and one short repeat, to check that the
benchmark runs (its figures are not meaningful). ``--only TEXT``: only the env rows whose label
contains TEXT (e.g. ``--only residual``; the physics rows are skipped then). The ``part`` rows say
where an env-step's time goes (physics, the control period with the on-board firmware, sensors,
task, the shell; :func:`splitflyer_env.bench_envs.bench_step_parts`).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import time

import numpy as np

from .params import BicopterParams, PhysicsModel
from .sim import Simulator


def cpu_model() -> str:
    """The CPU's model name (Linux: /proc/cpuinfo), else the platform's processor string."""
    with contextlib.suppress(OSError), open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def machine() -> str:
    return f"{cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}"


def best_rate(fn, work_per_call: float, min_time: float = 0.3, repeats: int = 5) -> float:
    """Best-of-``repeats`` rate (work units per second) of calling ``fn`` for >= ``min_time``."""
    fn()
    best = 0.0
    for _ in range(repeats):
        calls = 0
        t0 = time.perf_counter()
        while True:
            fn()
            calls += 1
            dt = time.perf_counter() - t0
            if dt >= min_time:
                break
        best = max(best, calls * work_per_call / dt)
    return best


QUICK_WORLDS = (1, 64)


def bench_physics(worlds=(1, 64, 1024, 4096), substeps: int = 10, repeats: int = 5, min_time: float = 0.3,
                  physics: PhysicsModel | None = None, label: str = "physics") -> list[tuple[str, float]]:
    """World-physics-steps/s of the bicopter at each batch size (hover thrust, ground on).

    ``physics`` selects the model (default: the paper's); ``label`` prefixes the rows.
    """
    p = BicopterParams.cw()
    out = []
    for n in worlds:
        sim = Simulator(p, n, physics=physics)
        sim.reset(position=(0, 0, 1.0), body_rates=(0, 0, 30.0), thrusts=[p.weight / 2] * 2)
        cmd = np.full((n, 2), p.weight / 2)
        rate = best_rate(lambda sim=sim, cmd=cmd: sim.step(cmd, substeps), n * substeps, min_time, repeats)
        out.append((f"{label} N={n:5d} world-steps/s", rate))
        if n == 1:
            out.append((f"{label} N=    1 us per control step (10 physics steps)", 1e6 * substeps / rate))
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-envs", action="store_true", help="physics only")
    ap.add_argument("--quick", action="store_true",
                    help="tiny sizes, one short repeat: checks that the benchmark runs (figures not meaningful)")
    ap.add_argument("--only", default=None, metavar="TEXT",
                    help="only the env and multi-agent rows whose label contains TEXT (no physics rows)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats must be at least 1, got {args.repeats}")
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
        from .multiagent.bench import bench_multiagent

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
    if not rows:
        ap.error(f"--only {args.only!r} matches no row")
    width = max(len(label) for label, _ in rows)
    for label, value in rows:
        print(f"{label:<{width}}  {value:>14,.1f}")


if __name__ == "__main__":
    main()
