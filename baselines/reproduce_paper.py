"""Reproduce the paper's flights with the built-in baseline controllers and write the report.

    python -m baselines.reproduce_paper [--short] [--seed S] [--out DIR]

Writes ``DIR/README.md`` (paper-vs-simulation table, the multi-agent env's sequential experiment
and mid-air success rate, command, seed, hardware, calibration) and PNG figures. The logic lives
in :mod:`splitflyer_env.experiments.report` and :mod:`splitflyer_env.experiments.multiagent`.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from splitflyer_env.experiments.estimation_study import estimation_table
from splitflyer_env.experiments.multiagent import multiagent_section
from splitflyer_env.experiments.report import disturbance_sensitivity, run_all, write_report

HERE = os.path.dirname(os.path.abspath(__file__))
CALIBRATION = os.path.join(HERE, "calibration.md")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--short", action="store_true", help="compressed phases (smoke test, < 30 s)")
    ap.add_argument("--seed", type=int, default=0, help="base seed of all scenarios")
    ap.add_argument("--out", default=os.path.join(HERE, "reports"), help="output directory")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)  # the multi-agent figures are written before the report
    cmd = "python -m baselines.reproduce_paper" + (" --short" if args.short else "") + (
        f" --seed {args.seed}" if args.seed else "")
    t0 = time.perf_counter()
    say = lambda m: print("  running:", m, flush=True)  # noqa: E731
    res = run_all(seed=args.seed, short=args.short, progress=say)
    sens = "" if args.short else disturbance_sensitivity(seed=args.seed, progress=say)
    say("quadcopter attitude: mocap vs each board's own estimator")
    est = estimation_table(seeds=range(2) if args.short else range(6), time_scale=0.3 if args.short else 1.0)
    say("multi-agent env: sequential experiment and mid-air split")
    ma = multiagent_section(args.out, seed=args.seed, episodes=8 if args.short else 100, short=args.short)
    calib = open(CALIBRATION).read() if os.path.exists(CALIBRATION) else ""
    path = write_report(res, args.out, cmd, calib, sensitivity_md=sens, total_runtime_s=time.perf_counter() - t0,
                        multiagent_md=ma, estimation_md=est)
    print(open(path).read().split("## Paper vs. simulation")[1].split("Definitions:")[0].strip())
    print(f"\nreport: {path}  ({res.runtime_s:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
