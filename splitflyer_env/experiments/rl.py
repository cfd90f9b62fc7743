"""Evaluation of policies for the residual-RL comparison (``python -m train.compare``).

Every row of the comparison (the paper-calibrated baseline, a tuned baseline, residual and
from-scratch policies) is flown here through the same native vector env and measured by the
same code, from the **true state and the simulated motor thrusts**, never from env returns: in
residual mode the env's effort term counts only the residual, so returns are not comparable
across action types.

:func:`rollout` flies K policies x E episodes in one batched env of K E worlds, world
(k, j) seeded ``seed + j``: every policy meets exactly the same E episodes (start, random
reference, domain-randomisation draw, sensor-noise and gust streams). A policy is a callable
``obs (E, obs_dim) float32 -> actions (E, act_dim)`` or ``None`` for action 0 (in residual mode:
exactly the built-in baseline).

Metrics of one episode (:data:`METRICS`), over every control step from the reset to the end of
the episode (its time limit, or the step that terminated it):

=================  ==============================================================================
``h_rms``          horizontal RMS tracking error, m: sqrt(mean |p_xy - p_ref,xy|^2), true position
``v_rms``          vertical RMS tracking error, m
``success``        1 if the episode ran to its time limit without a termination, else 0
``crash``          1 if it ended by a crash (a foot into the floor faster than 1 m/s), else 0
``effort``         control effort: RMS over motors and steps of (f_i - f_hover) / f_max, from the
                   simulated motor thrusts (f_hover, f_max of the episode's own parameters)
``torque_active``  fraction of steps with a horizontal torque above 1 % of its range: bicopter,
                   the inertial torque command the board's torque generation receives (baseline
                   plus residual, or the policy's own); quadcopter, the body torque (x, y) of the
                   four motor thrusts
``spin_dev``       spin-rate deviation, rad/s: RMS of omega_z - Omega_z* (bicopter, the episode's
                   own relaxed-hover spin, signed by delta) or of omega_z (quadcopter, target 0),
                   over the airborne steps (CoM above 0.1 m; all steps if it never took off)
=================  ==============================================================================

:func:`midair_success` is the multi-agent counterpart: the success rate of the mid-air split
(no agent terminated before the time limit) of a shared per-agent policy, on seeded arenas.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

METRICS: dict[str, str] = {
    "h_rms": "horizontal RMS tracking error (m)",
    "v_rms": "vertical RMS tracking error (m)",
    "success": "success rate (episode reached its time limit)",
    "crash": "crash rate",
    "effort": "control effort: RMS (f - f_hover) / f_max of the motor thrusts",
    "torque_active": "torque-active fraction",
    "spin_dev": "spin-rate deviation: RMS (omega_z - Omega_z*) (rad/s)",
}
LOWER_IS_BETTER = {"h_rms": True, "v_rms": True, "success": False, "crash": True, "effort": True,
                   "torque_active": True, "spin_dev": True}
TORQUE_ACTIVE_THRESHOLD = 0.01  # fraction of the horizontal torque range below which the torque counts as off
AIRBORNE = 0.1  # m: CoM height above which a vehicle counts as airborne (resting height ~2 cm), for spin_dev

Policy = Callable[[np.ndarray], np.ndarray]


def _make_vec(env_id: str, num_envs: int, env_kwargs: dict):
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    from .. import register_envs

    register_envs()
    venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.DISABLED, **env_kwargs)
    return venv.unwrapped


def rollout(env_id: str, env_kwargs: dict, policies: Sequence[Policy | None], episodes: int, seed: int,
            record: int | None = None) -> dict:
    """Fly ``policies`` (K) for ``episodes`` (E) seeded episodes each (see the module docstring).

    Returns ``{metric: (K, E) array}`` for every metric of :data:`METRICS`, plus ``"steps"``
    (K, E) episode lengths, ``"dt"`` and, with ``record=j``, ``"trace"``: the true positions
    ``"position"`` (K, T, 3), references ``"reference"`` (K, T, 3) and ``"alive"`` (K, T) of
    episode j of every policy.
    """
    K, E = len(policies), int(episodes)
    if K < 1 or E < 1:
        raise ValueError(f"need at least one policy and one episode, got {K} policies, {E} episodes")
    venv = _make_vec(env_id, K * E, env_kwargs)
    core = venv.core
    p = core.params
    is_quad = core.is_quad
    N = K * E
    obs, _ = venv.reset(seed=[int(seed) + j for _ in range(K) for j in range(E)])
    act_dim = core.act_dim
    if is_quad:
        from ..controllers.quad import allocation_matrix

        alloc = allocation_matrix(p)[1:3]  # (2, 4): motor thrusts -> body torque x, y
        tau_range = 0.5 * p.arm_length * p.max_thrust
    else:
        tau_range = 0.25 * p.arm_length * p.max_thrust
    wp = core.world_params  # this episode's (randomised) parameters, fixed until the next reset
    f_hover = np.array([w.hover_thrust_per_motor for w in wp])[:, None]
    f_max = np.array([w.max_thrust for w in wp])[:, None]
    spin_target = np.zeros(N) if is_quad else np.array([w.omega_z_star for w in wp])
    alive = np.ones(N, dtype=bool)
    acc = {k: np.zeros(N) for k in ("h2", "v2", "effort2", "torque_on", "spin2", "spin2_air", "air")}
    steps = np.zeros(N, dtype=np.int64)
    crashed = np.zeros(N, dtype=bool)
    terminated = np.zeros(N, dtype=bool)
    trace = {"position": [], "reference": [], "alive": []} if record is not None else None
    actions = np.zeros((N, act_dim), dtype=np.float32)
    for pol in policies:  # stateful policies (e.g. frame-stacked) start their episodes here
        if hasattr(pol, "reset"):
            pol.reset()
    while alive.any():
        for k, pol in enumerate(policies):
            sl = slice(k * E, (k + 1) * E)
            actions[sl] = 0.0 if pol is None else np.asarray(pol(obs[sl]), dtype=np.float32).reshape(E, act_dim)
        obs, _, term, trunc, info = venv.step(actions)
        x = core.sim.state
        err = x[:, 0:3] - core.ref[:, 0:3]
        f = core.sim.thrusts
        if is_quad:
            tau = f @ alloc.T
        else:
            tau = core.u[:, 1:3]
        a = alive
        acc["h2"][a] += np.sum(err[a, :2] ** 2, axis=1)
        acc["v2"][a] += err[a, 2] ** 2
        acc["effort2"][a] += np.mean(((f[a] - f_hover[a]) / f_max[a]) ** 2, axis=1)
        acc["torque_on"][a] += np.linalg.norm(tau[a], axis=1) > TORQUE_ACTIVE_THRESHOLD * tau_range
        spin2 = (x[:, 12] - spin_target) ** 2
        up = a & (x[:, 2] > AIRBORNE)
        acc["spin2"][a] += spin2[a]
        acc["spin2_air"][up] += spin2[up]
        acc["air"][up] += 1
        steps[a] += 1
        crashed[a] |= np.asarray(info.get("crashed", np.zeros(N, bool)), dtype=bool)[a] & term[a]
        terminated[a] |= term[a]
        if trace is not None:
            idx = np.arange(K) * E + record
            trace["position"].append(x[idx, 0:3].copy())
            trace["reference"].append(core.ref[idx, 0:3].copy())
            trace["alive"].append(alive[idx].copy())
        alive = alive & ~(term | trunc)
    n = np.maximum(steps, 1)
    out = {
        "h_rms": np.sqrt(acc["h2"] / n), "v_rms": np.sqrt(acc["v2"] / n),
        "success": (~terminated).astype(float), "crash": crashed.astype(float),
        "effort": np.sqrt(acc["effort2"] / n), "torque_active": acc["torque_on"] / n,
        "spin_dev": np.where(acc["air"] > 0, np.sqrt(acc["spin2_air"] / np.maximum(acc["air"], 1)), np.sqrt(acc["spin2"] / n)),
        "steps": steps.astype(float),
    }
    out = {k: v.reshape(K, E) for k, v in out.items()}
    out["dt"] = core.dt
    if trace is not None:
        out["trace"] = {k: np.stack(v, axis=1) for k, v in trace.items()}
    venv.close()
    return out



def midair_success(policy: Policy | None, episodes: int = 100, seed: int = 0, **env_kwargs) -> dict:
    """Success rate of the mid-air split with a shared per-agent ``policy`` (None: residual 0, the
    baseline) over ``episodes`` arenas (arena i seeded ``seed + i``): the multi-agent report's
    :func:`splitflyer_env.experiments.multiagent.midair_success` (``env_kwargs`` to the vector env;
    domain randomisation only if given). Returns ``success`` (episodes,) floats, ``success_rate``
    and ``failure_reasons`` (counts)."""
    from .multiagent import midair_success as rollout_midair

    dr = env_kwargs.pop("domain_randomization", False)
    out = rollout_midair(int(episodes), seed=int(seed), domain_randomization=dr, policy=policy, **env_kwargs)
    return {k: out[k] for k in ("success", "success_rate", "failure_reasons")}


__all__ = ["METRICS", "LOWER_IS_BETTER", "rollout", "midair_success"]
