"""Issue 19's targets, each measured as a ratio against a baseline revision in one run.

    python -m splitflyer_env.bench --against 2806791 [--rounds 3] [--no-train] [--json PATH]
    python -m splitflyer_env.bench --against-path DIR ...   (an existing checkout as the baseline)

Machines of this kind differ by up to ~40 % from one day to the next, so the issue states its
targets as ratios against 2806791 measured in the same run, interleaved. For every target this
runs the same timed loop (:mod:`splitflyer_env.bench_worker`) in fresh processes, alternating
the baseline tree and the current tree, B, C, B, C, ... (``--rounds`` pairs), each process
taking the best of ``--repeats``; a tree's rate is the best of its rounds and the ratio is
current / baseline (the spread of the rounds' paired ratios is printed beside it). A target is
met when the ratio reaches the issue's ratio; the issue's absolute figure (for a faster Intel
machine) is printed beside it.

``--against REV`` checks REV out as a temporary detached ``git worktree`` (removed at the end,
also on Ctrl-C or an error); its numba kernels compile on first use (a few minutes for every
row, once per run: ``--against-path`` on a kept checkout reuses its cache). Each child imports
``splitflyer_env`` from its own tree (``PYTHONPATH`` = the tree, working directory outside the
repository, so the editable install of the current tree cannot shadow the baseline) and refuses
to run if it got the wrong one. The training rows run ``train.throughput.measure`` of each tree
from that tree's root, with the config's own num_envs, rollout, batch, epochs and threads
(:func:`train_targets`): the headline config's env-steps/s in both trees (for information), and
the target, the time to train the headline policy: the recipe's env-steps at that rate, the
current tree's fast recipe against the baseline's headline config (the issue's 3.5x is its
211 s -> 60 s; ``--train-config`` runs one config in both); the recipes are printed.
``--quick``: small sizes, one short repeat, to check that it runs (figures not meaningful).
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from . import bench_worker

REPO = Path(__file__).resolve().parents[1]
WORKER = Path(bench_worker.__file__).resolve()
BASELINE_REV = "2806791"  # the baseline
# The headline bicopter residual policy (train/reports/README.md: the paper-circle headline's
# learned row that meets its report target, 211 s a run): the acceleration residual.
HEADLINE_CONFIG = "train/configs/bicopter_residual_acceleration_ppo.toml"
# The recipe that trains the same policy (env, reward, observation, network, residual interface) to the
# report's target within issue 19's 60-s budget (python -m train.fast_headline, train/reports/fast_headline.md):
# the training target times it in the current tree against the headline recipe in the baseline tree,
# which has no such recipe (the issue: "the recipe may change").
FAST_HEADLINE_CONFIG = "train/configs/bicopter_residual_acceleration_ppo_fast.toml"
TREES = ("baseline", "current")


class BenchError(RuntimeError):
    """A comparison that cannot run (bad revision, wrong tree imported, no git)."""


@dataclass(frozen=True)
class Target:
    """One target of issue 19: a measurement (a :mod:`~splitflyer_env.bench_worker` spec), the
    ratio against the baseline it must reach and the issue's absolute figure."""

    name: str
    unit: str
    spec: dict
    ratio: float | None  # None: a line for information (printed, not one of the targets)
    absolute: float
    row: str | None = None  # the label of the same measurement among python -m splitflyer_env.bench's rows
    lower_is_better: bool = False  # a time (the training target), not a rate: the ratio is baseline / current

    @property
    def is_target(self) -> bool:
        return self.ratio is not None

    def bound(self) -> str:
        """The issue's absolute figure as a bound: ``>= 10 M``, ``<= 60``."""
        return f"{'<=' if self.lower_is_better else '>='} {fmt(self.absolute)}"


def _env_target(label: str, ratio: float, absolute: float, quick_n: int | None = None) -> Target:
    from .bench_envs import CASES

    (_, env_id, kwargs, n), = (c for c in CASES if c[0] == label)
    kind = "env" if n is None else "vec"
    what = f"{env_id.split('/')[1]} {kwargs.get('action_type', 'thrust_torque')}"
    name = f"{kind} {what}" + ("" if n is None else f" N={quick_n or n}")
    spec = dict(kind="env", args=dict(env_id=env_id, kwargs=kwargs, num_envs=quick_n or n))
    return Target(name, "env-steps/s", spec, ratio, absolute, None if quick_n else label)


def _marl_target(label: str, ratio: float, absolute: float, quick_n: int | None = None) -> Target:
    from .multiagent.bench import CASES

    (_, kwargs, n), = (c for c in CASES if c[0] == label)
    json.dumps(kwargs)  # a child gets its arguments as JSON
    what = kwargs["action_type"]
    if n is None:
        return Target(f"marl 1 arena {what}", "env-steps/s", dict(kind="marl", args=dict(kwargs=kwargs)), ratio,
                      absolute, label)
    n = quick_n or n
    return Target(f"marl {n} arenas {what}", "world-steps/s", dict(kind="marl", args=dict(kwargs=kwargs, num_worlds=n)),
                  ratio, absolute, None if quick_n else label)


def targets(quick: bool = False, train: bool = True, train_config: str | None = None) -> list[Target]:
    """Issue 19's targets in order (``quick``: small batches, one update of training). The training
    target runs ``train_config`` in both trees, or by default :data:`FAST_HEADLINE_CONFIG` in the
    current tree and :data:`HEADLINE_CONFIG` in the baseline (the spec's ``baseline_args``)."""
    phys = (64,) if quick else (1024, 4096)
    out = [Target(f"physics N={n}", "world-steps/s", dict(kind="physics", args=dict(num_worlds=n)), 2.0, 10e6,
                  f"physics N={n:5d} world-steps/s") for n in phys]
    vec_n = 16 if quick else None
    out += [
        _env_target("env  Bicopter-v0 motor         make()      env-steps/s", 2.2, 90e3),
        _env_target("env  Bicopter-v0 thrust_torque make()      env-steps/s", 2.2, 90e3),
        _env_target("env  Bicopter-v0 residual      make()      env-steps/s", 2.2, 60e3),
        _env_target("env  Bicopter-v0 residual_acceleration make() env-steps/s", 2.2, 60e3),
        _env_target("vec  Bicopter-v0 motor N=1024  make_vec()  env-steps/s", 2.0, 600e3, vec_n),
        _env_target("vec  Bicopter-v0 residual N=1024 make_vec() env-steps/s", 2.0, 400e3, vec_n),
        _marl_target("marl parallel_env thrust_torque 1 arena   env-steps/s", 2.4, 30e3),
        _marl_target("marl parallel_env residual      1 arena   env-steps/s", 2.4, 30e3),
        _marl_target("marl vector thrust_torque 1024 x 2 agents world-steps/s", 1.9, 500e3, 8 if quick else None),
        _marl_target("marl vector residual      1024 x 2 agents world-steps/s", 1.9, 500e3, 8 if quick else None),
    ]
    if train:
        out += train_targets(quick, train_config)
    return out


def train_targets(quick: bool = False, train_config: str | None = None) -> list[Target]:
    """Issue 19's training target and a line for information.

    * ``train PPO <config>`` (information): end-to-end env-steps/s of one config in both trees, by
      default the headline config :data:`HEADLINE_CONFIG` (the engine's gain on an unchanged
      recipe), against the issue's absolute 40 k.
    * ``train time to the headline policy`` (the target): seconds to train the headline policy in
      each tree, the recipe's ``total_timesteps`` at its sustained rate: the current tree's
      :data:`FAST_HEADLINE_CONFIG`, the baseline's :data:`HEADLINE_CONFIG` (its only recipe that
      trains it: 3 M env-steps; the issue's 211 s). The issue's 3.5x is 211 s -> 60 s (its
      wall-clock budget); ``train_config`` times one config in both trees instead.
    """
    rollouts = 1 if quick else 8
    fast, head = train_config or FAST_HEADLINE_CONFIG, train_config or HEADLINE_CONFIG
    rate = Target(f"train PPO {Path(head).stem}", "env-steps/s",
                  dict(kind="train", args=dict(config=head, rollouts=rollouts)), None, 40e3)
    spec = dict(kind="train_time", args=dict(config=fast, rollouts=rollouts))
    name = "train time to the headline policy"  # (the recipes are printed before the table)
    if fast != head:
        spec["baseline_args"] = dict(config=head, rollouts=rollouts)
    else:
        name += f", {Path(fast).stem}"
    return [rate, Target(name, "s", spec, 3.5, 60.0, lower_is_better=True)]


def tree_spec(spec: dict, tree: str) -> dict:
    """The measurement ``spec`` as run in ``tree`` ("baseline" or "current"): its ``baseline_args``
    (where it has them) in place of its ``args`` in the baseline tree; the worker's spec keys only."""
    args = spec.get("baseline_args", spec["args"]) if tree == "baseline" else spec["args"]
    return dict(kind=spec["kind"], args=args)


# ----------------------------------------------------------------------------- the interleaved runs
def schedule(n_targets: int, rounds: int) -> list[tuple[int, int, str]]:
    """(target, round, tree) in run order: for each target B, C, B, C, ... ``rounds`` pairs, so a
    drift in the machine's speed (another job starting, a frequency change) hits both trees alike."""
    return [(i, r, tree) for i in range(n_targets) for r in range(rounds) for tree in TREES]


@dataclass
class Result:
    """One target's outcome: every round's rate of each tree and what follows from them."""

    target: Target
    baseline: list[float] = field(default_factory=list)
    current: list[float] = field(default_factory=list)
    error: str | None = None

    @property
    def best(self) -> tuple[float, float]:
        """Each tree's best round: the highest rate, or the shortest time."""
        pick = min if self.target.lower_is_better else max
        return pick(self.baseline, default=float("nan")), pick(self.current, default=float("nan"))

    def _gain(self, b: float, c: float) -> float:
        if self.target.lower_is_better:
            return b / c if c > 0 else float("nan")
        return c / b if b > 0 else float("nan")

    @property
    def ratio(self) -> float:
        """How many times faster the current tree is: current / baseline rate, baseline / current time."""
        return self._gain(*self.best)

    @property
    def paired(self) -> list[float]:
        """Each round's ratio (the spread says how much the machine moved)."""
        return [self._gain(b, c) for b, c in zip(self.baseline, self.current, strict=False) if b > 0 and c > 0]

    @property
    def met(self) -> bool:
        """The ratio reached (False for a line for information)."""
        return self.error is None and self.target.is_target and self.ratio >= self.target.ratio

    @property
    def absolute_met(self) -> bool:
        c = self.best[1]
        return self.error is None and (c <= self.target.absolute if self.target.lower_is_better
                                       else c >= self.target.absolute)

    def as_dict(self) -> dict:
        b, c = self.best
        return dict(target=asdict(self.target), baseline_rates=self.baseline, current_rates=self.current,
                    baseline=b, current=c, ratio=self.ratio, paired_ratios=self.paired, met=self.met,
                    absolute_met=self.absolute_met, error=self.error)


Runner = Callable[[str, dict], float]  # (tree, spec) -> rate; raises on a failed measurement


def compare(tgts: list[Target], rounds: int, runner: Runner, progress: Callable[[str], None] = lambda s: None,
            ) -> list[Result]:
    """Run every target's rounds in :func:`schedule` order through ``runner``. A failed
    measurement marks its target ``error`` and skips its remaining rounds (the other targets
    still run); :class:`BenchError` (the wrong tree, say) stops everything."""
    results = [Result(t) for t in tgts]
    order = schedule(len(tgts), rounds)
    for k, (i, r, tree) in enumerate(order, 1):
        res = results[i]
        if res.error is not None:
            continue
        try:
            rate = runner(tree, res.target.spec)
        except BenchError:
            raise
        except Exception as err:  # a tree that fails one row (mid-rewrite, a missing argument) loses only that row
            res.error = f"{tree}: {err}"
            progress(f"[{k}/{len(order)}] {res.target.name} {tree} round {r + 1}: ERROR {err}")
            continue
        getattr(res, tree).append(rate)
        progress(f"[{k}/{len(order)}] {res.target.name} {tree} round {r + 1}: {fmt(rate)} {res.target.unit}")
    return results


# ----------------------------------------------------------------------------- child processes
def _warm_up_spec(spec: dict) -> dict:
    """``spec`` as run once to compile / load the caches (training: one update is enough)."""
    return {**spec, "args": {**spec["args"], "rollouts": 1}} if spec["kind"] in bench_worker.TRAIN_KINDS else spec


def _child_cmd(job: dict) -> list[str]:
    # runpy by path: the worker comes from the current tree whatever tree PYTHONPATH names, and
    # python -c puts only the working directory (a temporary one) in front of PYTHONPATH
    code = f"import runpy; runpy.run_path({str(WORKER)!r}, run_name='__main__')"
    return [sys.executable, "-c", code, json.dumps(job)]


def run_child(tree: Path, specs: list[dict], repeats: int, min_time: float, workdir: Path,
              timeout: float = 1800.0) -> dict:
    """Run ``specs`` in one fresh process on ``tree``; its RESULT (``rates``, ``file``, ``recipes``).

    Training specs run from the tree's root (their config paths are relative to it), others from
    ``workdir``. Raises :class:`BenchError` if the child imported another tree, RuntimeError if it
    failed (with the end of its stderr)."""
    tree = Path(tree).resolve()
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cwd = tree if any(s["kind"] in bench_worker.TRAIN_KINDS for s in specs) else workdir
    job = dict(tree=str(tree), specs=specs, repeats=repeats, min_time=min_time)
    out = subprocess.run(_child_cmd(job), capture_output=True, text=True, env=env, cwd=cwd, timeout=timeout)
    if out.returncode == bench_worker.WRONG_TREE:
        raise BenchError(out.stderr.strip())
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith(bench_worker.RESULT_TAG)]
    if out.returncode != 0 or not lines:
        tail = "\n".join(out.stderr.strip().splitlines()[-6:])
        raise RuntimeError(f"the child on {tree} failed (exit {out.returncode}): {tail}")
    return json.loads(lines[-1][len(bench_worker.RESULT_TAG):])


def _git(repo: Path, *args: str) -> str:
    out = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True)
    if out.returncode != 0:
        raise BenchError(f"git {' '.join(args)} in {repo} failed: {out.stderr.strip()}")
    return out.stdout.strip()


def resolve_rev(repo: Path, rev: str) -> str:
    """The full commit hash of ``rev`` in ``repo``; :class:`BenchError` naming ``rev`` if none."""
    out = subprocess.run(["git", "-C", str(repo), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
                         capture_output=True, text=True)
    if out.returncode != 0 or not out.stdout.strip():
        raise BenchError(f"--against {rev!r}: not a commit of the repository {repo}")
    return out.stdout.strip()


def describe(tree: Path) -> str:
    """``<hash> <subject>`` of a checkout, ``+ uncommitted changes`` if its tracked files differ."""
    try:
        head = _git(tree, "log", "-1", "--format=%h %s")
        dirty = _git(tree, "status", "--porcelain", "--untracked-files=no")
    except BenchError:
        return f"{tree} (not a git checkout)"
    subject = head if len(head) < 72 else head[:69] + "..."
    return f"{subject}{' + uncommitted changes' if dirty else ''}"


@contextlib.contextmanager
def worktree(repo: Path, rev: str):
    """A temporary detached ``git worktree`` of ``rev`` (removed on exit, error or Ctrl-C)."""
    sha = resolve_rev(repo, rev)
    tmp = Path(tempfile.mkdtemp(prefix="splitflyer_bench_"))
    path = tmp / f"baseline_{sha[:7]}"
    try:
        _git(repo, "worktree", "add", "--detach", str(path), sha)
        yield path
    finally:
        subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(path)], capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
        subprocess.run(["git", "-C", str(repo), "worktree", "prune"], capture_output=True)


# ----------------------------------------------------------------------------- output
def fmt(x: float) -> str:
    """A rate with 3 significant digits and k / M."""
    if x != x:
        return "-"
    for scale, s in ((1e6, " M"), (1e3, " k")):
        if abs(x) >= scale:
            return f"{x / scale:.3g}{s}"
    return f"{x:.3g}"


def machine_info() -> dict:
    import numba
    import numpy as np

    from .bench import cpu_model

    return dict(cpu=cpu_model(), cores=os.cpu_count(), python=platform.python_version(), numpy=np.__version__,
                numba=numba.__version__)


def table(results: list[Result]) -> list[str]:
    """One line per target: baseline, current, ratio (rounds' spread), the target ratio, the
    absolute figure, and met / not met."""
    head = ("target", "unit", "baseline", "current", "ratio (rounds)", "target", "absolute", "")
    rows = []
    for res in results:
        t = res.target
        b, c = res.best
        absolute = f"absolute {'reached' if res.absolute_met else 'not reached'}"
        if res.error is not None:
            verdict = f"ERROR ({res.error.splitlines()[-1][:90]})"
        elif not t.is_target:
            verdict = f"for information; {absolute}"
        else:
            verdict = ("met" if res.met else "NOT MET") + f"; {absolute}"
        p = res.paired
        spread = f"{res.ratio:.2f}x" + (f" ({min(p):.2f}-{max(p):.2f})" if len(p) > 1 else "")
        rows.append((t.name, t.unit, fmt(b), fmt(c), spread, f">= {t.ratio:g}x" if t.is_target else "-", t.bound(),
                     verdict))
    w = [max(len(r[k]) for r in (head, *rows)) for k in range(len(head))]

    def line(r):  # names and verdicts to the left, numbers to the right
        return "  ".join(f"{v:<{w[k]}}" if k in (0, 1, 7) else f"{v:>{w[k]}}" for k, v in enumerate(r)).rstrip()
    return [line(head), *(line(r) for r in rows)]


def main(args) -> int:
    """The comparison for :func:`splitflyer_env.bench.main`'s parsed ``args``; the exit status."""
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # a kill runs the clean-up below too
    quick = args.quick
    repeats, min_time = (1, 0.02) if quick else (args.repeats, 0.3)
    tgts = targets(quick=quick, train=not args.no_train, train_config=args.train_config)
    if args.only is not None:
        tgts = [t for t in tgts if args.only in t.name]
        if not tgts:
            raise BenchError(f"--only {args.only!r} matches no target")
    load0 = os.getloadavg()
    t_start = time.perf_counter()
    with contextlib.ExitStack() as stack:
        if args.against_path is not None:
            base = Path(args.against_path).resolve()
            if not (base / "splitflyer_env" / "__init__.py").is_file():
                raise BenchError(f"--against-path {args.against_path!r}: no splitflyer_env package in {base}")
            base_rev = describe(base)
        else:
            base = stack.enter_context(worktree(REPO, args.against))
            base_rev = f"{args.against} = {describe(base)}"
        workdir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="splitflyer_bench_cwd_")))
        trees = {"baseline": base, "current": REPO}
        print(f"baseline: {base_rev} ({base})")
        print(f"current:  {describe(REPO)} ({REPO})")
        info = machine_info()
        print(f"machine:  {info['cpu']}, {info['cores']} cores, Python {info['python']}, numpy {info['numpy']}, "
              f"numba {info['numba']}; load average {load0[0]:.2f} before")
        # warm-up: numba compiles (or loads its cache) on first use; the training spec last (it
        # sets numba's thread count for the rest of its process)
        recipes = {}
        for name in TREES:
            t0 = time.perf_counter()
            print(f"warm-up of the {name} tree (numba compiles on first use) ...", flush=True)
            specs = sorted((_warm_up_spec(tree_spec(t.spec, name)) for t in tgts),
                           key=lambda s: s["kind"] in bench_worker.TRAIN_KINDS)
            try:
                out = run_child(trees[name], specs, 1, 0.0, workdir)
                recipes[name] = out.get("recipes", {})
            except BenchError:
                raise
            except (RuntimeError, subprocess.TimeoutExpired) as err:
                print(f"  warm-up failed (the failing rows will say so): {err}")
            print(f"  {time.perf_counter() - t0:.0f} s", flush=True)
        for name, rec in recipes.items():
            for cfg, r in rec.items():
                print(f"training recipe ({name}, {cfg}): " + ", ".join(f"{k} {v}" for k, v in r.items()))

        def runner(tree: str, spec: dict) -> float:
            return run_child(trees[tree], [tree_spec(spec, tree)], repeats, min_time, workdir)["rates"][0]

        results = compare(tgts, args.rounds, runner, progress=lambda s: print("  " + s, flush=True))
    load1 = os.getloadavg()
    print()
    print(f"issue 19 targets: current / baseline, interleaved B, C x {args.rounds} rounds, best of {repeats} "
          f"repeats each{' (--quick: not meaningful)' if quick else ''}")
    for ln in table(results):
        print(ln)
    n_met, n_targets = sum(r.met for r in results), sum(r.target.is_target for r in results)
    info_lines = len(results) - n_targets
    print(f"{n_met} of {n_targets} targets met" + (f" (and {info_lines} line{'s' * (info_lines > 1)} for "
                                                    f"information)" if info_lines else "") + f"; load average (1 min) before {load0[0]:.2f}, after {load1[0]:.2f}, "
          f"{info['cores']} cores; {time.perf_counter() - t_start:.0f} s")
    if args.json:
        doc = dict(baseline=base_rev, current=describe(REPO), machine=info, load_before=load0, load_after=load1,
                   rounds=args.rounds, repeats=repeats, min_time=min_time, quick=quick, recipes=recipes,
                   results=[r.as_dict() for r in results])
        Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
        print(f"saved {args.json}")
    return 0 if all(r.error is None for r in results) else 1
