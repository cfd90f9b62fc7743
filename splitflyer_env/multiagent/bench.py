"""Multi-agent part of the benchmark (``python -m splitflyer_env.multiagent.bench``; also run by
``python -m splitflyer_env.bench``): PettingZoo ``parallel_env`` steps/s (two agents, one arena)
and the batched multi-agent vector env's world-steps/s (an arena-step moves both agents)."""

from __future__ import annotations

import argparse

import numpy as np

from ..bench import best_rate
from ..params import PhysicsModel

CASES = (
    ("marl parallel_env thrust_torque 1 arena   env-steps/s", dict(action_type="thrust_torque", split="never"), None),
    ("marl parallel_env residual      1 arena   env-steps/s", dict(action_type="residual", split="never"), None),
    ("marl vector thrust_torque 1024 x 2 agents world-steps/s", dict(action_type="thrust_torque", split="never"), 1024),
    ("marl vector residual      1024 x 2 agents world-steps/s", dict(action_type="residual", split="never"), 1024),
    ("marl vector residual midair 1024 x 2 agents world-steps/s", dict(action_type="residual", split="midair"), 1024),
    ("marl vector residual midair downwash 1024 x 2 agents world-steps/s",
     dict(action_type="residual", split="midair", physics=PhysicsModel.paper().replace(downwash=True)), 1024),
    ("marl parallel_env residual midair downwash 1 arena env-steps/s",
     dict(action_type="residual", split="midair", physics=PhysicsModel.paper().replace(downwash=True)), None),
    ("marl parallel_env residual midair 1 arena env-steps/s", dict(action_type="residual", split="midair"), None),
    ("marl parallel_env residual_acceleration 1 arena env-steps/s", dict(action_type="residual_acceleration",
                                                                        split="never"), None),
    ("marl vector residual_acceleration 1024 x 2 agents world-steps/s", dict(action_type="residual_acceleration",
                                                                            split="never"), 1024),
)
# python -m splitflyer_env.bench --quick: the residual parallel env and a small residual batch
QUICK_CASES = (CASES[1], CASES[3])


def bench_multiagent(repeats: int = 5, min_time: float = 0.3, cases=CASES, num_worlds=None) -> list[tuple[str, float]]:
    from .. import splitflyer_v0
    from .vector import SplitFlyerMultiAgentVectorEnv

    out = []
    for label, kwargs, n in cases:
        if n is None:
            env = splitflyer_v0.parallel_env(**kwargs)
            env.reset(seed=0)
            zero = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.possible_agents}

            def step(env=env, zero=zero):
                if not env.agents:
                    env.reset()
                env.step({a: zero[a] for a in env.agents})

            out.append((label, best_rate(step, 1, min_time, repeats)))
        else:
            n = num_worlds or n
            venv = SplitFlyerMultiAgentVectorEnv(n, **kwargs)
            venv.reset(seed=0)
            a = np.zeros((n, venv.num_agents, venv.core.act_dim))
            out.append((label.replace("1024", str(n)), best_rate(lambda v=venv, a=a: v.step(a), n, min_time, repeats)))
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    for label, value in bench_multiagent(repeats=args.repeats):
        print(f"{label:<58}  {value:>14,.1f}")


if __name__ == "__main__":
    main()
