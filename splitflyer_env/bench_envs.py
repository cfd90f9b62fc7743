"""Env part of the benchmark: ``env.step`` per second, single env and native vector env.

Called by :func:`splitflyer_env.bench.main`; ``python -m splitflyer_env.bench_envs`` runs it alone.
Each env-step is one 100 Hz control period = 10 physics steps at 1 kHz (plus the sensors).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

from . import register_envs
from .bench_worker import best_rate, env_rate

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
    ("env  Bicopter-v0 residual_acceleration safety=envelope make() env-steps/s", "SplitFlyer/Bicopter-v0",
     {"action_type": "residual_acceleration", "safety": "envelope"}, None),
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
    ("vec  Bicopter-v0 residual_acceleration safety=envelope N=1024 make_vec() env-steps/s", "SplitFlyer/Bicopter-v0",
     {"action_type": "residual_acceleration", "safety": "envelope"}, 1024),
)
# python -m splitflyer_env.bench --quick: one single env and a small batch (parallel kernels from 16 worlds)
QUICK_CASES = (
    CASES[1],
    ("vec  Bicopter-v0 thrust_torque N=64 make_vec()   env-steps/s", "SplitFlyer/Bicopter-v0", {}, 64),
)


def bench_envs(repeats: int = 5, min_time: float = 0.3, cases=CASES) -> list[tuple[str, float]]:
    """Best-of-``repeats`` env-steps/s for each case (hover task, default sensors, reset on
    termination / autoreset; :func:`splitflyer_env.bench_worker.env_rate`)."""
    return [(label, env_rate(env_id, kwargs, num_envs, repeats, min_time)) for label, env_id, kwargs, num_envs in cases]


PART_CASES = (("Bicopter-v0", "SplitFlyer/Bicopter-v0", "residual"), ("Bicopter-v0", "SplitFlyer/Bicopter-v0", "motor"),
              ("Quadcopter-v0", "SplitFlyer/Quadcopter-v0", "residual"))


def bench_step_parts(repeats: int = 5, min_time: float = 0.3, worlds=(1, 1024), cases=PART_CASES) -> list[tuple[str, float]]:
    """Where an env-step's time goes, microseconds per env-step (per world at N > 1), each part timed
    alone on the env's own engine (so the next bottleneck is visible):

    * ``physics``: the control period's RK4 steps alone (``Simulator.step`` at the hover thrusts);
    * ``firmware``: the control period less ``physics``, i.e. the action map, the motors and the
      compiled on-board firmware at every physics tick, and the disturbances
      (``control period`` = :meth:`FlightTaskCore.act`, both together);
    * ``sensors``: the rig's measurement (mocap delay line, filter, gyro);
    * ``task``: :meth:`FlightTaskCore.evaluate_sense`, i.e. the measurement, the baseline's ground
      tick (residual types), reference, reward terms and the observation, less ``sensors``;
    * ``engine step``: :meth:`FlightTaskCore.act_evaluate_sense`, what ``env.step`` runs inside the
      shell: the control period and the evaluation, in one compiled call where the env allows it
      (so it can cost less than the two parts above timed apart);
    * ``shell``: ``env.step`` (the whole step through the Gymnasium shell) less the engine step:
      validation, info dicts, copies, autoreset.

    The derived parts (firmware, task, shell) are differences of best-of timings, so on a busy
    machine they can come out slightly negative."""
    register_envs()
    out = []
    for name, env_id, action_type in cases:
        for n in worlds:
            if n == 1:
                env = gym.make(env_id, action_type=action_type, max_episode_steps=10**9)
            else:
                env = gym.make_vec(env_id, num_envs=n, action_type=action_type, max_episode_steps=10**9)
            env.reset(seed=0)
            core = env.unwrapped.core
            a = np.asarray(core.a_hover, dtype=np.float32)
            act = a if n == 1 else np.tile(a, (n, 1))
            sim = core.sim
            hover = np.full((n, sim.num_rotors), core.params.hover_thrust_per_motor)
            sub = core.cfg.rates.physics_hz // core.cfg.rates.control_hz
            us = 1e6 / n

            def rate(fn, us=us):
                return us / best_rate(fn, 1, min_time, repeats)

            parts = {
                "physics": rate(lambda sim=sim, hover=hover, sub=sub: sim.step(hover, n_steps=sub)),
                "control period": rate(lambda core=core, act=act: core.act(act)),
                "sensors": rate(lambda core=core: core.rig.measure()),
                "evaluation": rate(lambda core=core: core.evaluate_sense()),
                "engine step": rate(lambda core=core, act=act: core.act_evaluate_sense(act)),
                "env.step": rate(lambda env=env, act=act: env.step(act)),
            }
            out += part_rows(f"part {name} {action_type} N={n}", parts)
            env.close()
    return out


def part_rows(tag: str, parts: dict) -> list[tuple[str, float]]:
    """The rows of :func:`bench_step_parts` from its timed ``parts`` (us per env-step): physics,
    firmware, sensors, task, shell, then the measured totals. The shell is ``env.step`` less the
    ``engine step`` where that was timed, else less the control period and the evaluation."""
    inner = parts["engine step"] if "engine step" in parts else parts["control period"] + parts["evaluation"]
    rows = [(f"{tag} physics us/env-step", parts["physics"]),
            (f"{tag} firmware (control period less physics) us/env-step", parts["control period"] - parts["physics"]),
            (f"{tag} sensors us/env-step", parts["sensors"]),
            (f"{tag} task (+ ground tick) us/env-step", parts["evaluation"] - parts["sensors"]),
            (f"{tag} shell us/env-step", parts["env.step"] - inner),
            (f"{tag} control period (physics + firmware) us/env-step", parts["control period"])]
    if "engine step" in parts:
        rows.append((f"{tag} engine step (control period + evaluation, one call) us/env-step", parts["engine step"]))
    return rows + [(f"{tag} env.step us/env-step", parts["env.step"])]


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
