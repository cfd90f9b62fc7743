"""``python -m train.throughput [--config ...] [--num-envs 16 64 256] [--threads 1 2] [--numba-threads 1 2] [--steps 16384]``

End-to-end PPO training throughput (env + learner), env-steps/s, for each number of parallel
worlds N and each (torch threads, numba threads) pair: what ``model.learn`` sustains, rollouts and gradient steps
included. Each (N, threads) pair runs in a fresh process (torch's thread pool is set once per
process), after a warm-up update (numba compile / cache load and torch start-up excluded). The
rollout size is kept at about ``--rollout`` env-steps (``n_steps = rollout / N``), with the
config's batch size and epochs, so every N does the same learner work per env-step.

Prints a Markdown table and the machine's load average before and after: parallel numba kernels
(N >= 16) and torch's pool share the cores, and a busy machine changes the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from .common import REPO


def measure(config: str, num_envs: int, threads: int, steps: int, rollout: int, numba_threads: int = 1) -> float:
    """Env-steps/s of ``learn(steps)`` after one warm-up update (in this process)."""
    from .common import make_env, make_model, set_threads, wrap_normalize
    from .config import load

    set_threads(threads, numba_threads)
    n_steps = max(8, rollout // num_envs)
    cfg = load(config, [f"num_envs={num_envs}", f"ppo.n_steps={n_steps}", f"torch_threads={threads}",
                        f"numba_threads={numba_threads}", "progress_bar=false"])
    venv = wrap_normalize(cfg, make_env(cfg))
    model = make_model(cfg, venv)
    model.learn(n_steps * num_envs)  # warm-up: compile / cache load, first update
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(prog="python -m train.throughput", description=__doc__.split("\n\n")[1])
    ap.add_argument("--config", default=str(REPO / "train/configs/bicopter_residual_ppo.toml"))
    ap.add_argument("--num-envs", type=int, nargs="+", default=[16, 64, 256])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch threads")
    ap.add_argument("--numba-threads", type=int, nargs="+", default=[1, 2], help="numba threads of the env kernels")
    ap.add_argument("--steps", type=int, default=16_384, help="timed env-steps per measurement")
    ap.add_argument("--rollout", type=int, default=4096, help="env-steps per PPO update (default 4096)")
    ap.add_argument("--one", nargs=3, type=int, help=argparse.SUPPRESS)  # worker: N threads numba_threads
    args = ap.parse_args(argv)
    if args.one:
        n, t, nt = args.one
        print(json.dumps({"fps": measure(args.config, n, t, args.steps, args.rollout, nt)}))
        return []
    rows = []
    load0 = os.getloadavg()
    pairs = [(t, nt) for t in args.threads for nt in args.numba_threads]
    for n in args.num_envs:
        for t, nt in pairs:
            env = {**os.environ, "OMP_NUM_THREADS": str(t), "PYTHONPATH": str(REPO)}
            cmd = [sys.executable, "-m", "train.throughput", "--config", args.config, "--steps", str(args.steps),
                   "--rollout", str(args.rollout), "--one", str(n), str(t), str(nt)]
            out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO)
            if out.returncode != 0:
                raise RuntimeError(out.stderr)
            fps = json.loads(out.stdout.strip().splitlines()[-1])["fps"]
            rows.append({"num_envs": n, "threads": t, "numba_threads": nt, "fps": fps, "load": os.getloadavg()[0]})
            print(f"N = {n:4d}, torch threads {t}, numba threads {nt}: {fps:8.0f} env-steps/s "
                  f"(load {rows[-1]['load']:.1f})", flush=True)
    print(f"\nload average (1 min) before {load0[0]:.1f}, after {os.getloadavg()[0]:.1f}; {os.cpu_count()} cores\n")
    print("| N | " + " | ".join(f"torch {t} / numba {nt}" for t, nt in pairs) + " |")
    print("|---|" + "---|" * len(pairs))
    for n in args.num_envs:
        cells = [f"{r['fps']:.0f}" for r in rows if r["num_envs"] == n]
        print(f"| {n} | " + " | ".join(cells) + " |")
    return rows


if __name__ == "__main__":
    main()
