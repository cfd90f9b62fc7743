"""Gymnasium registration of the SplitFlyer envs (Gymnasium 1.x loads no entry-point plugins).

``import splitflyer_env`` calls :func:`register_envs`, after which ``gymnasium.make`` and
``gymnasium.make_vec`` know the ids below (or use ``"splitflyer_env:SplitFlyer/Bicopter-v0"``).
"""

from __future__ import annotations

import gymnasium as gym

ENV_IDS = ("SplitFlyer/Bicopter-v0", "SplitFlyer/Quadcopter-v0")

_ENTRY_POINTS = {
    "SplitFlyer/Bicopter-v0": ("splitflyer_env.envs.bicopter:BicopterEnv", "splitflyer_env.envs.vector:BicopterVectorEnv"),
    "SplitFlyer/Quadcopter-v0": (
        "splitflyer_env.envs.quadcopter:QuadcopterEnv",
        "splitflyer_env.envs.vector:QuadcopterVectorEnv",
    ),
}


def register_envs() -> None:
    """Register the SplitFlyer ids (idempotent). The envs apply their own time limit
    (``episode_length``), so the specs carry no ``max_episode_steps`` and ``make`` adds no
    ``TimeLimit``."""
    for env_id, (entry, vector_entry) in _ENTRY_POINTS.items():
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point=entry, vector_entry_point=vector_entry, max_episode_steps=None)
