"""Regenerate ``env_paper_reference.json``: short seeded episodes of the three envs.

The committed JSON was computed on the code *before* the envs took a ``physics=`` argument
(commit 98291ca, main; the ``multiagent_midair`` entries regenerated after the stated fix of the
released module's residual thrust and its observed baseline, branch ``mameaning``, with the
single-agent entries checked unchanged; regenerated again when the baseline was compiled,
controllers/firmware.py: ``multiagent_midair/reward`` moved by controller rounding, at most 2e-16,
every other entry bit for bit; the single-agent entries regenerated after the stated change of the
motor / thrust_torque action maps to hover-centred ones, 2026-12-15: with the old seeded actions
converted to the new units the true states agreed with the old entries to 1e-15; ``multiagent_midair/obs``
regenerated for the one module-task observation layout, 2026-12-21: each of its columns equals a column of
the old entries bit for bit, a permutation, every other entry unchanged); tests/test_physics_choice.py checks that ``physics="paper"`` (and the
default) still reproduce it bit for bit. ``env_kwargs`` let the tests build the same episodes
with other arguments (e.g. ``physics="full"`` as the negative control).
Run: ``PYTHONPATH=$PWD python tests/data/make_env_paper_reference.py``.
"""

from __future__ import annotations

import json
import pathlib

import gymnasium as gym
import numpy as np

# the same exact (hex-float) JSON encoding as the physics reference beside this file
from make_paper_reference import from_json, to_json  # noqa: F401  (from_json: used by the tests)

import splitflyer_env  # noqa: F401  (registers the ids)
from splitflyer_env import splitflyer_v0

STEPS = 40


def single_agent(env_id: str, seed: int, **env_kwargs) -> dict[str, np.ndarray]:
    """Seeded episode with seeded random actions: observations, rewards and the true state."""
    env = gym.make(env_id, **env_kwargs)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out_obs, out_rew, out_state = [obs], [], []
    for _ in range(STEPS):
        a = rng.uniform(-0.3, 0.3, env.action_space.shape).astype(np.float32)
        obs, r, term, trunc, _ = env.step(a)
        out_obs.append(obs)
        out_rew.append(r)
        out_state.append(np.array(env.unwrapped._core.sim.state[0]))
        if term or trunc:
            break
    env.close()
    return {"obs": np.array(out_obs, dtype=float), "reward": np.array(out_rew, dtype=float),
            "state": np.array(out_state)}


def multi_agent(seed: int, **env_kwargs) -> dict[str, np.ndarray]:
    """Mid-air split after 0.2 s, residual action 0 (the baseline) + small seeded residuals."""
    env = splitflyer_v0.parallel_env(split="midair", split_time=0.2, action_type="residual", **env_kwargs)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out_obs, out_rew = [], []
    for _ in range(STEPS):
        if not env.agents:
            break
        actions = {a: rng.uniform(-0.1, 0.1, env.action_space(a).shape).astype(np.float32) for a in env.agents}
        obs, rew, _, _, _ = env.step(actions)
        out_obs.append(np.concatenate([obs[a] for a in sorted(obs)]))
        out_rew.append([rew[a] for a in sorted(rew)])
    env.close()
    return {"obs": np.array(out_obs, dtype=float), "reward": np.array(out_rew, dtype=float)}


def compute(**env_kwargs) -> dict[str, np.ndarray]:
    out = {}
    for name, res in (
        ("bicopter_hover", single_agent("SplitFlyer/Bicopter-v0", 3, **env_kwargs)),
        ("bicopter_track_platform", single_agent("SplitFlyer/Bicopter-v0", 4, task="track", module="ccw", **env_kwargs)),
        ("quadcopter_hover", single_agent("SplitFlyer/Quadcopter-v0", 5, action_type="motor", **env_kwargs)),
        ("multiagent_midair", multi_agent(6, **env_kwargs)),
    ):
        out.update({f"{name}/{k}": v for k, v in res.items()})
    return out


if __name__ == "__main__":
    path = pathlib.Path(__file__).with_name("env_paper_reference.json")
    path.write_text(json.dumps(to_json(compute()), indent=0) + "\n")
    print(f"wrote {path}")
