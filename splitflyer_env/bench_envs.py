"""Env part of the benchmark: ``env.step`` per second, single env and native vector env.

Called by :func:`splitflyer_env.bench.main`; ``python -m splitflyer_env.bench_envs`` runs it alone.
Each env-step is one 100 Hz control period = 10 physics steps at 1 kHz (plus the sensors).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

from . import register_envs
from .bench import best_rate

# What each row means: (label, id, kwargs, num_envs or None for gymnasium.make)
CASES = (
    ("env  Bicopter-v0 motor         make()      env-steps/s", "SplitFlyer/Bicopter-v0", {"action_type": "motor"}, None),
    ("env  Bicopter-v0 thrust_torque make()      env-steps/s", "SplitFlyer/Bicopter-v0", {}, None),
    ("env  Bicopter-v0 residual      make()      env-steps/s", "SplitFlyer/Bicopter-v0", {"action_type": "residual"}, None),
    ("env  Quadcopter-v0 thrust_torque make()    env-steps/s", "SplitFlyer/Quadcopter-v0", {}, None),
    ("env  Quadcopter-v0 residual  make()        env-steps/s", "SplitFlyer/Quadcopter-v0", {"action_type": "residual"}, None),
    ("env  Bicopter-v0 residual_acceleration make() env-steps/s", "SplitFlyer/Bicopter-v0",
     {"action_type": "residual_acceleration"}, None),
    ("env  Quadcopter-v0 residual_acceleration make() env-steps/s", "SplitFlyer/Quadcopter-v0",
     {"action_type": "residual_acceleration"}, None),
    ("env  Bicopter-v0 residual_acceleration safety=geofence make() env-steps/s", "SplitFlyer/Bicopter-v0",
     {"action_type": "residual_acceleration", "safety": "geofence"}, None),
    ("vec  Bicopter-v0 motor N=1024  make_vec()  env-steps/s", "SplitFlyer/Bicopter-v0", {"action_type": "motor"}, 1024),
    ("vec  Bicopter-v0 thrust_torque N=1024 make_vec() env-steps/s", "SplitFlyer/Bicopter-v0", {}, 1024),
    ("vec  Bicopter-v0 residual N=1024 make_vec() env-steps/s", "SplitFlyer/Bicopter-v0", {"action_type": "residual"}, 1024),
    ("vec  Quadcopter-v0 thrust_torque N=1024 make_vec() env-steps/s", "SplitFlyer/Quadcopter-v0", {}, 1024),
    ("vec  Quadcopter-v0 residual N=1024 make_vec() env-steps/s", "SplitFlyer/Quadcopter-v0",
     {"action_type": "residual"}, 1024),
    ("vec  Bicopter-v0 residual_acceleration N=1024 make_vec() env-steps/s", "SplitFlyer/Bicopter-v0",
     {"action_type": "residual_acceleration"}, 1024),
    ("vec  Quadcopter-v0 residual_acceleration N=1024 make_vec() env-steps/s", "SplitFlyer/Quadcopter-v0",
     {"action_type": "residual_acceleration"}, 1024),
    ("vec  Bicopter-v0 residual_acceleration safety=geofence N=1024 make_vec() env-steps/s", "SplitFlyer/Bicopter-v0",
     {"action_type": "residual_acceleration", "safety": "geofence"}, 1024),
)
# python -m splitflyer_env.bench --quick: one single env and a small batch (parallel kernels from 16 worlds)
QUICK_CASES = (
    CASES[1],
    ("vec  Bicopter-v0 thrust_torque N=64 make_vec()   env-steps/s", "SplitFlyer/Bicopter-v0", {}, 64),
)


def bench_envs(repeats: int = 5, min_time: float = 0.3, cases=CASES) -> list[tuple[str, float]]:
    """Best-of-``repeats`` env-steps/s for each case (hover task, default sensors, autoreset on)."""
    register_envs()
    out = []
    for label, env_id, kwargs, num_envs in cases:
        if num_envs is None:
            env = gym.make(env_id, **kwargs)
            env.reset(seed=0)
            action = np.asarray(env.unwrapped.core.a_hover, dtype=np.float32)

            def step(env=env, action=action):
                if env.step(action)[2]:
                    env.reset()

            out.append((label, best_rate(step, 1, min_time, repeats)))
        else:
            env = gym.make_vec(env_id, num_envs=num_envs, **kwargs)
            env.reset(seed=0)
            actions = np.tile(np.asarray(env.unwrapped.core.a_hover, dtype=np.float32), (num_envs, 1))
            out.append((label, best_rate(lambda env=env, a=actions: env.step(a), num_envs, min_time, repeats)))
        env.close()
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    rows = bench_envs(repeats=args.repeats)
    width = max(len(label) for label, _ in rows)
    for label, value in rows:
        print(f"{label:<{width}}  {value:>14,.1f}")


if __name__ == "__main__":
    main()
