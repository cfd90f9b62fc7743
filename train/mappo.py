"""``python -m train.mappo --config train/configs/multiagent_close_quarters_mappo.toml [--set ...] [--resume]``

MAPPO-style residual PPO on ``splitflyer_v0``: one actor shared by every module agent (parameter
sharing), reading only its agent's own observation, and a **centralised critic** that also reads the
arena's global state (``state()``: every body's true state, every module's error against its
reference, the time to the split) and the agent's index. Centralised training, decentralised
execution: the value function is used only in training; a deployed module runs the actor on what
its own board and the ground station see (:class:`train.common.TrainedPolicy` feeds it the agent's
observation alone; the tests check that the state entries cannot change an action).

Everything else is the shared residual PPO of ``python -m train.multiagent`` (the same config keys,
env, budget and evaluation); ``central_critic = true`` in the config selects this policy and the
``central_state=True`` view of :func:`splitflyer_env.multiagent.vector.make_sb3_multiagent_vec_env`
(each slot: its observation, then the arena state, then a one-hot of the agent).
"""

from __future__ import annotations

import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn


class CentralCriticExtractor(nn.Module):
    """The policy's two latent networks: the actor's on the first ``local_dim`` features (the agent's
    own observation), the critic's on all of them (the observation, the arena state, the agent's
    one-hot). The SB3 ``MlpExtractor`` interface (``latent_dim_pi``, ``latent_dim_vf``,
    ``forward_actor``, ``forward_critic``)."""

    def __init__(self, feature_dim: int, local_dim: int, net_arch, activation_fn):
        super().__init__()
        if isinstance(net_arch, dict):
            pi, vf = list(net_arch.get("pi", [])), list(net_arch.get("vf", []))
        else:
            pi = vf = list(net_arch)
        if not 0 < local_dim <= feature_dim:
            raise ValueError(f"local_dim must be in (0, {feature_dim}], got {local_dim!r}")
        self.local_dim = int(local_dim)

        def mlp(n_in, sizes):
            layers = []
            for n in sizes:
                layers += [nn.Linear(n_in, n), activation_fn()]
                n_in = n
            return nn.Sequential(*layers), n_in

        self.policy_net, self.latent_dim_pi = mlp(self.local_dim, pi)
        self.value_net, self.latent_dim_vf = mlp(feature_dim, vf)

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        return self.policy_net(features[..., : self.local_dim])

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        return self.value_net(features)


class CentralCriticPolicy(ActorCriticPolicy):
    """SB3 ``ActorCriticPolicy`` whose actor reads the first ``local_dim`` observation entries and whose
    critic reads all (:class:`CentralCriticExtractor`; the features extractor is the identity)."""

    def __init__(self, *args, local_dim: int, **kwargs):
        self.local_dim = int(local_dim)
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = CentralCriticExtractor(self.features_dim, self.local_dim, self.net_arch,
                                                    self.activation_fn).to(self.device)

    def _get_constructor_parameters(self) -> dict:
        data = super()._get_constructor_parameters()
        data["local_dim"] = self.local_dim
        return data


if __name__ == "__main__":
    from .common import main

    main("ppo", multiagent=True, central_critic=True)
