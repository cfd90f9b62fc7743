"""The benchmark's timed loops, and the child process that runs them on one source tree.

:mod:`splitflyer_env.bench` times the current tree with these functions in its own process;
``python -m splitflyer_env.bench --against REV`` (:mod:`splitflyer_env.bench_compare`) runs this
file *by path* in fresh processes, once with ``PYTHONPATH`` on the baseline tree and once on the
current one, so both trees are timed by the very same loops. That is why this module imports
nothing of the package at module level and uses only public APIs that the baseline of issue 19
(2806791) has too: ``Simulator(params, n).reset / step``, ``gymnasium.make`` / ``make_vec``,
``splitflyer_v0.parallel_env``, ``SplitFlyerMultiAgentVectorEnv`` and ``train.throughput.measure``.

Child protocol: ``python -c <runpy of this file> JSON`` with JSON ``{"tree": DIR, "specs": [...],
"repeats": R, "min_time": S}``; each spec is ``{"kind": "physics" | "env" | "marl" | "train" |
"train_time", "args": {...}}`` (the keyword arguments of the function of that kind, :data:`KINDS`;
``train_time`` is in seconds, every other kind a rate). The child first
checks that ``splitflyer_env`` (and ``train`` for a training spec) was imported from ``DIR`` and
exits with status 3 if not (an editable install or a stray ``sys.path`` entry would otherwise
time the wrong tree silently). It prints one line ``RESULT {"file": ..., "rates": [...]}``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

RESULT_TAG = "RESULT "
WRONG_TREE = 3  # the child's exit status when it imported another tree than the one it was given


def best_rate(fn, work_per_call: float, min_time: float = 0.3, repeats: int = 5) -> float:
    """Best-of-``repeats`` rate (work units per second) of calling ``fn`` for >= ``min_time`` s,
    after one untimed call (numba compiles or loads its cache on the first one)."""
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


def physics_rate(num_worlds: int, substeps: int = 10, repeats: int = 5, min_time: float = 0.3, physics=None) -> float:
    """World-physics-steps/s of ``num_worlds`` bicopters at hover thrust (spinning at 30 rad/s,
    ground on), ``substeps`` RK4 steps a call; ``physics``: a PhysicsModel (None: the paper's)."""
    from splitflyer_env.params import BicopterParams
    from splitflyer_env.sim import Simulator

    p = BicopterParams.cw()
    sim = Simulator(p, num_worlds) if physics is None else Simulator(p, num_worlds, physics=physics)
    sim.reset(position=(0, 0, 1.0), body_rates=(0, 0, 30.0), thrusts=[p.weight / 2] * 2)
    import numpy as np

    cmd = np.full((num_worlds, 2), p.weight / 2)
    return best_rate(lambda: sim.step(cmd, substeps), num_worlds * substeps, min_time, repeats)


def env_rate(env_id: str, kwargs: dict, num_envs: int | None = None, repeats: int = 5, min_time: float = 0.3) -> float:
    """Env-steps/s of ``gymnasium.make(env_id, **kwargs)`` (``num_envs`` None; reset when an
    episode ends) or of the native vector env ``gymnasium.make_vec(env_id, num_envs, **kwargs)``
    (autoreset), at the hover action (hover task, default sensors)."""
    import gymnasium as gym
    import numpy as np

    import splitflyer_env  # noqa: F401 - registers the envs

    if num_envs is None:
        env = gym.make(env_id, **kwargs)
        env.reset(seed=0)
        action = np.asarray(env.unwrapped.core.a_hover, dtype=np.float32)

        def step():
            if env.step(action)[2]:
                env.reset()

        rate = best_rate(step, 1, min_time, repeats)
    else:
        env = gym.make_vec(env_id, num_envs=num_envs, **kwargs)
        env.reset(seed=0)
        actions = np.tile(np.asarray(env.unwrapped.core.a_hover, dtype=np.float32), (num_envs, 1))
        rate = best_rate(lambda: env.step(actions), num_envs, min_time, repeats)
    env.close()
    return rate


def marl_rate(kwargs: dict, num_worlds: int | None = None, repeats: int = 5, min_time: float = 0.3) -> float:
    """``splitflyer_v0.parallel_env(**kwargs)`` env-steps/s (one arena, ``num_worlds`` None; reset
    when every agent is done) or the multi-agent vector env's world-steps/s (``num_worlds``
    arenas; an arena-step moves both agents), zero actions."""
    import numpy as np

    if num_worlds is None:
        from splitflyer_env import splitflyer_v0

        env = splitflyer_v0.parallel_env(**kwargs)
        env.reset(seed=0)
        zero = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.possible_agents}

        def step():
            if not env.agents:
                env.reset()
            env.step({a: zero[a] for a in env.agents})

        return best_rate(step, 1, min_time, repeats)
    from splitflyer_env.multiagent.vector import SplitFlyerMultiAgentVectorEnv

    venv = SplitFlyerMultiAgentVectorEnv(num_worlds, **kwargs)
    venv.reset(seed=0)
    a = np.zeros((num_worlds, venv.num_agents, *venv.single_action_space.shape))
    return best_rate(lambda: venv.step(a), num_worlds, min_time, repeats)


def train_recipe(config: str) -> dict:
    """What end-to-end training runs with in this tree's ``config`` (a path relative to the
    repository root): num_envs, the PPO rollout per update, batch, epochs, torch / numba threads."""
    from train.config import load

    cfg = load(config)
    return dict(total_timesteps=cfg.total_timesteps, num_envs=cfg.num_envs, n_steps=cfg.ppo.n_steps,
                rollout=cfg.num_envs * cfg.ppo.n_steps,
                batch_size=cfg.ppo.batch_size, n_epochs=cfg.ppo.n_epochs, torch_threads=cfg.torch_threads,
                numba_threads=cfg.numba_threads)


def train_rate(config: str, rollouts: int = 8, repeats: int = 2, min_time: float = 0.0) -> float:
    """End-to-end PPO env-steps/s of this tree's ``config`` with its own num_envs, rollout and
    threads: the best of ``repeats`` calls of ``train.throughput.measure`` (each builds the env
    and model, one untimed update, then ``rollouts`` timed updates). ``min_time`` is unused
    (a training measurement is as long as its rollouts)."""
    from train.throughput import measure

    r = train_recipe(config)
    steps = rollouts * r["rollout"]  # whole updates, so steps / time is exact
    return max(measure(config, r["num_envs"], r["torch_threads"], steps, r["rollout"], r["numba_threads"])
               for _ in range(repeats))


def train_time(config: str, rollouts: int = 8, repeats: int = 2, min_time: float = 0.0) -> float:
    """Seconds to train this tree's ``config`` to its end: the env-steps it runs (``total_timesteps``
    in whole updates, as SB3 rounds it up) at the rate of :func:`train_rate` (sustained training;
    the start-up before the first update, a few seconds, is not in it: ``train.fast_headline``'s
    report times whole runs)."""
    r = train_recipe(config)
    steps = -(-r["total_timesteps"] // r["rollout"]) * r["rollout"]
    return steps / train_rate(config, rollouts, repeats, min_time)


KINDS = {"physics": physics_rate, "env": env_rate, "marl": marl_rate, "train": train_rate, "train_time": train_time}
TRAIN_KINDS = ("train", "train_time")  # run from the tree's root, import its train package


def run_spec(spec: dict, repeats: int, min_time: float) -> float:
    """The rate of one spec (``{"kind": ..., "args": {...}}``)."""
    if spec.get("kind") not in KINDS:
        raise ValueError(f"spec kind must be one of {sorted(KINDS)}, got {spec.get('kind')!r}")
    return KINDS[spec["kind"]](**spec["args"], repeats=repeats, min_time=min_time)


def imported_from(tree: str | os.PathLike, modules=("splitflyer_env",)) -> str | None:
    """None if every module of ``modules`` was imported from inside ``tree``, else a message
    naming the module, the file it came from and the tree it should have come from."""
    root = Path(tree).resolve()
    for name in modules:
        mod = __import__(name)
        f = Path(mod.__file__).resolve()
        if not f.is_relative_to(root):
            return f"{name} was imported from {f}, not from the tree {root} (PYTHONPATH={os.environ.get('PYTHONPATH')!r})"
    return None


def main(argv: list[str] | None = None) -> int:
    job = json.loads((argv if argv is not None else sys.argv[1:])[0])
    specs = job["specs"]
    training = any(s["kind"] in TRAIN_KINDS for s in specs)
    wrong = imported_from(job["tree"], ("splitflyer_env", "train") if training else ("splitflyer_env",))
    if wrong:
        print(f"bench worker: refusing to time the wrong tree: {wrong}", file=sys.stderr)
        return WRONG_TREE
    import splitflyer_env

    extra = {}
    if training:
        extra["recipes"] = {s["args"]["config"]: train_recipe(s["args"]["config"]) for s in specs
                            if s["kind"] in TRAIN_KINDS}
    rates = [run_spec(s, job["repeats"], job["min_time"]) for s in specs]
    print(RESULT_TAG + json.dumps({"file": splitflyer_env.__file__, "rates": rates, **extra}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
