"""Gymnasium environments of the SplitFlyer: single (``gymnasium.make``) and natively vectorized
(``gymnasium.make_vec``), built on one batched engine (:mod:`splitflyer_env.envs.core`).

Ids (registered by ``import splitflyer_env``): ``SplitFlyer/Bicopter-v0``,
``SplitFlyer/Quadcopter-v0``. The stable-baselines3 adapter is :mod:`splitflyer_env.vec_sb3`; the
built-in baseline as a policy ``obs -> action`` on any of them is :class:`BaselinePolicy`.
"""

from .baseline import BaselinePolicy
from .bicopter import BicopterEnv
from .config import DomainRandomization, UnknownArgumentError
from .quadcopter import QuadcopterEnv
from .registration import ENV_IDS, register_envs
from .snapshot import EnvSnapshot
from .vector import BicopterVectorEnv, QuadcopterVectorEnv, SplitFlyerVectorEnv

__all__ = [
    "BaselinePolicy",
    "BicopterEnv",
    "QuadcopterEnv",
    "BicopterVectorEnv",
    "QuadcopterVectorEnv",
    "SplitFlyerVectorEnv",
    "DomainRandomization",
    "UnknownArgumentError",
    "EnvSnapshot",
    "ENV_IDS",
    "register_envs",
]
