"""``splitflyer_v0`` on Ray RLlib (new API stack): the env through RLlib's PettingZoo wrapper, one
shared module policy, and trained checkpoints as policies for :func:`~splitflyer_env.multiagent.tasks.evaluate_task`.

Needs the ``rllib`` extra (``pip install -e ".[rllib]"``: ``ray[rllib]``, which pins an exact
gymnasium version, so it lives in its own venv; README, Multi-agent benchmark). The training entry
point is ``python -m train.rllib``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ENV_NAME = "splitflyer_v0"
POLICY_ID = "shared"  # every module agent maps to this one RLModule (parameter sharing, as the SB3 path)


def _rllib():
    try:
        from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    except ImportError as err:  # pragma: no cover - exercised without the extra
        raise ImportError('the RLlib path needs ray[rllib]: pip install -e ".[rllib]" (its own venv: it pins '
                          "gymnasium; README)") from err
    return ParallelPettingZooEnv


def make_rllib_env(env_config: dict | None = None):
    """An RLlib ``MultiAgentEnv`` of ``splitflyer_v0.parallel_env(**env_config)``.

    RLlib's ``ParallelPettingZooEnv`` ends the episode when every agent *in this step's dict* is
    terminated (or every one truncated); here one module can terminate in the very step its partner
    is truncated, so ``"__all__"`` is set from the env's own agent list: the episode ends exactly when
    no agent is left, as a terminal (every agent that ended in the step terminated) or a truncation."""
    from .. import splitflyer_v0

    base = _rllib()

    class SplitFlyerRLlibEnv(base):
        def step(self, action_dict):
            obs, rew, term, trunc, infos = self.par_env.step(action_dict)
            over = not self.par_env.agents
            term["__all__"] = over and all(term.values())
            trunc["__all__"] = over and not term["__all__"]
            return obs, rew, term, trunc, infos

    return SplitFlyerRLlibEnv(splitflyer_v0.parallel_env(**dict(env_config or {})))


def register() -> None:
    """Register :func:`make_rllib_env` with Ray Tune's registry under :data:`ENV_NAME`."""
    from ray.tune.registry import register_env

    register_env(ENV_NAME, make_rllib_env)


class RLlibPolicy:
    """A trained RLlib checkpoint's shared module as a deterministic policy ``obs (n, obs_dim) -> actions``
    (the Gaussian's mean; the env clips to [-1, 1]), for :func:`~splitflyer_env.multiagent.tasks.evaluate_task`."""

    def __init__(self, checkpoint: str | Path):
        import torch
        from ray.rllib.core.rl_module.rl_module import RLModule

        path = (Path(checkpoint) / "learner_group" / "learner" / "rl_module" / POLICY_ID).resolve()  # RLlib wants a URI
        if not path.is_dir():
            raise ValueError(f"{str(checkpoint)!r} is not an RLlib checkpoint of python -m train.rllib (no {path})")
        self.module = RLModule.from_checkpoint(path)
        self.module.eval()
        self._torch = torch

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        torch = self._torch
        with torch.no_grad():
            out = self.module.forward_inference({"obs": torch.as_tensor(np.asarray(obs, dtype=np.float32))})
        dist = out["action_dist_inputs"].numpy()
        return dist[:, : dist.shape[1] // 2]  # (mean, log_std): the mean


__all__ = ["make_rllib_env", "register", "RLlibPolicy", "ENV_NAME", "POLICY_ID"]
