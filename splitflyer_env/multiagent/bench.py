"""Multi-agent part of the benchmark (``python -m splitflyer_env.multiagent.bench``; also run by
``python -m splitflyer_env.bench``): PettingZoo ``parallel_env`` steps/s (two agents, one arena)
and the batched multi-agent vector env's world-steps/s (an arena-step moves both agents), and
where an arena-step's time goes (:func:`bench_ma_step_parts`)."""

from __future__ import annotations

import argparse

import numpy as np

from ..bench_envs import part_rows
from ..bench_worker import best_rate, marl_rate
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
    """Best-of-``repeats`` rate of each case (:func:`splitflyer_env.bench_worker.marl_rate`);
    ``num_worlds`` overrides the vector cases' 1024 arenas."""
    out = []
    for label, kwargs, n in cases:
        if n is not None and num_worlds:
            label, n = label.replace(str(n), str(num_worlds)), num_worlds
        out.append((label, marl_rate(kwargs, n, repeats, min_time)))
    return out


MA_PART_CASES = (dict(action_type="residual", split="never"),)


def bench_ma_step_parts(repeats: int = 5, min_time: float = 0.3, worlds=(1, 1024), cases=MA_PART_CASES,
                        ) -> list[tuple[str, float]]:
    """Where an arena-step's time goes, microseconds per arena-step (per arena at N > 1), the
    parts of :func:`splitflyer_env.bench_envs.bench_step_parts` on the multi-agent core
    (:class:`~splitflyer_env.multiagent.core.MultiAgentTaskCore`), zero actions, docked arenas:

    * ``physics``: the quadcopter body's RK4 steps of one control period alone (its simulator at
      the hover thrusts; a docked arena simulates only that body);
    * ``firmware``: :meth:`MultiAgentTaskCore.act` (``control period``) less ``physics``: the
      action map, the split schedule, both modules' compiled firmware at every tick, disturbances;
    * ``sensors``: the world's measurement of every module's view;
    * ``task``: :meth:`~MultiAgentTaskCore.evaluate` and :meth:`~MultiAgentTaskCore.sense`
      (references, reward terms, the baselines' ground ticks, observations) less ``sensors``;
    * ``shell``: the PettingZoo ``parallel_env.step`` (N = 1) or the vector env's ``step`` less
      the core's act, evaluate and sense (dicts per agent, validation, autoreset, copies).
    """
    from .. import splitflyer_v0
    from .vector import SplitFlyerMultiAgentVectorEnv

    out = []
    for kwargs in cases:
        kwargs = dict(kwargs, max_episode_steps=10**9)  # no episode end inside a timed loop
        for n in worlds:
            if n == 1:
                env = splitflyer_v0.parallel_env(**kwargs)
                env.reset(seed=0)
                core = env._core  # the env's engine (private: this is a profile of its parts)
                zero = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.possible_agents}

                def env_step(env=env, zero=zero):
                    if not env.agents:
                        env.reset()
                    env.step({a: zero[a] for a in env.agents})
            else:
                env = SplitFlyerMultiAgentVectorEnv(n, **kwargs)
                env.reset(seed=0)
                core = env.core
                a = np.zeros((n, env.num_agents, *env.single_action_space.shape))

                def env_step(env=env, a=a):
                    env.step(a)
            acts = np.zeros((core.R, 2, core.act_dim))
            sim = core.world.quad.sim
            hover = np.full((core.R, sim.num_rotors), core.params.hover_thrust_per_motor)
            sub = core.cfg.rates.physics_hz // core.cfg.rates.control_hz
            us = 1e6 / n

            def rate(fn, us=us):
                return us / best_rate(fn, 1, min_time, repeats)

            def evaluation(core=core):
                core.evaluate()
                core.sense()

            parts = {
                "physics": rate(lambda sim=sim, hover=hover, sub=sub: sim.step(hover, n_steps=sub)),
                "control period": rate(lambda core=core, acts=acts: core.act(acts)),
                "sensors": rate(lambda core=core: core.world.measure()),
                "evaluation": rate(evaluation),
                "env.step": rate(env_step),
            }
            label = "parallel_env" if n == 1 else "vector"
            out += part_rows(f"part marl {label} {kwargs['action_type']} split={kwargs['split']} N={n}", parts)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    for label, value in bench_multiagent(repeats=args.repeats):
        print(f"{label:<58}  {value:>14,.1f}")


if __name__ == "__main__":
    main()
