"""The training-speed changes of issue 19 learn what SB3's own code learns, bit for bit.

* ``train.common.lean_rollout_forward``: PPO's per-step rollout pass without distribution objects
  gives SB3's actions, values and log-probabilities exactly (same torch RNG state);
* ``train.common.make_model``: PPO's Adam runs ``foreach`` (one call over all tensors), and its
  updates equal the per-tensor loop's exactly.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from gymnasium import spaces  # noqa: E402
from stable_baselines3.common.policies import ActorCriticPolicy  # noqa: E402

from train.common import lean_rollout_forward  # noqa: E402


def _policy(obs_dim=104, act_dim=2, seed=0):
    torch.manual_seed(seed)
    obs = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
    act = spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
    return ActorCriticPolicy(obs, act, lambda _: 3e-4, net_arch=dict(pi=[64, 64], vf=[64, 64]),
                             activation_fn=torch.nn.Tanh, log_std_init=-1.0)


@pytest.mark.parametrize("deterministic", [False, True])
def test_lean_forward_is_sb3s_forward(deterministic):
    sb3 = _policy()
    lean = copy.deepcopy(sb3)
    assert lean_rollout_forward(lean)
    obs = torch.randn(64, 104)
    with torch.no_grad():
        torch.manual_seed(7)
        want = sb3(obs, deterministic=deterministic)
        torch.manual_seed(7)
        got = lean(obs, deterministic=deterministic)
        torch.manual_seed(8)  # negative control: another noise draw gives other actions
        other = lean(obs, deterministic=deterministic)
    for w, g in zip(want, got):
        assert w.shape == g.shape and w.dtype == g.dtype
        assert torch.equal(w, g)
    assert torch.equal(want[0], other[0]) == deterministic


def test_lean_forward_follows_training_and_copies():
    pol = _policy()
    assert lean_rollout_forward(pol)
    with torch.no_grad():
        pol.action_net.bias.fill_(0.5)  # a parameter update reaches the lean pass
        pol.log_std.fill_(-30.0)
    twin = copy.deepcopy(pol)  # the copy's pass reads the copy's parameters
    with torch.no_grad():
        twin.action_net.bias.fill_(-0.5)
        a, _, _ = pol(torch.zeros(3, 104))
        b, _, _ = twin(torch.zeros(3, 104))
    assert torch.allclose(a, torch.full_like(a, 0.5)) and torch.allclose(b, torch.full_like(b, -0.5))


def test_lean_forward_leaves_other_policies():
    from train.mappo import CentralCriticPolicy

    obs = spaces.Box(-np.inf, np.inf, (10,), np.float32)
    act = spaces.Box(-1.0, 1.0, (2,), np.float32)
    pol = CentralCriticPolicy(obs, act, lambda _: 3e-4, local_dim=6)
    assert not lean_rollout_forward(pol)
    assert "forward" not in vars(pol)


def test_foreach_adam_updates_equal_the_loop():
    from stable_baselines3.common.env_util import make_vec_env

    from train.common import make_model
    from train.config import TrainConfig

    cfg = TrainConfig(env_kwargs={}, num_envs=2, net_arch=[16, 16], log_std_init=-1.0)
    cfg.ppo.n_steps, cfg.ppo.batch_size, cfg.ppo.n_epochs = 32, 16, 2
    runs = {}
    for foreach in (True, False, "eps"):
        model = make_model(cfg, make_vec_env("Pendulum-v1", n_envs=2, seed=0))
        opt = model.policy.optimizer
        assert opt.defaults["foreach"] is True and opt.defaults["eps"] == 1e-5
        if foreach is not True:  # the per-tensor loop (SB3's default on CPU); "eps": a negative control
            model.policy.optimizer = torch.optim.Adam(model.policy.parameters(), lr=3e-4, foreach=False,
                                                      eps=1e-5 if foreach is False else 1e-4)
        model.learn(128)
        runs[foreach] = [p.detach().clone() for p in model.policy.parameters()]
    assert all(torch.equal(a, b) for a, b in zip(runs[True], runs[False]))
    assert not all(torch.equal(a, b) for a, b in zip(runs[True], runs["eps"]))
