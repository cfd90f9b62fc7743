"""The training-speed changes of issue 19 learn what SB3's own code learns, bit for bit.

* ``train.common.lean_gaussian_passes``: PPO's per-step rollout pass and its minibatch
  ``evaluate_actions`` without distribution objects give SB3's actions, values, log-probabilities,
  entropies and gradients exactly (same torch RNG state);
* ``train.common.lean_rollout_buffer``: minibatches by ``torch.index_select`` are SB3's exactly,
  and a PPO run with both learns SB3's own weights bit for bit;
* ``train.common.make_model``: PPO's Adam runs ``foreach`` (one call over all tensors), and its
  updates equal the per-tensor loop's exactly;
* the faster recipe's options, which do change the floats: ``activation = "fast_tanh"``
  (``train.activations.FastTanh``) and ``adam_fused``.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from gymnasium import spaces  # noqa: E402
from stable_baselines3.common.policies import ActorCriticPolicy  # noqa: E402

from train.common import REPO, lean_gaussian_passes, lean_rollout_buffer  # noqa: E402

REPO_CFG = REPO / "train" / "configs" / "bicopter_residual_acceleration_ppo_fast.toml"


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
    assert lean_gaussian_passes(lean)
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
    assert lean_gaussian_passes(pol)
    with torch.no_grad():
        pol.action_net.bias.fill_(0.5)  # a parameter update reaches the lean pass
        pol.log_std.fill_(-30.0)
    twin = copy.deepcopy(pol)  # the copy's pass reads the copy's parameters
    with torch.no_grad():
        twin.action_net.bias.fill_(-0.5)
        a, _, _ = pol(torch.zeros(3, 104))
        b, _, _ = twin(torch.zeros(3, 104))
    assert torch.allclose(a, torch.full_like(a, 0.5)) and torch.allclose(b, torch.full_like(b, -0.5))


@pytest.mark.parametrize("where", ["layer", "action_net", "global"])
def test_lean_passes_keep_module_hooks(where):
    """The lean passes call the layers' forward directly only where nn.Module.__call__ would:
    with a forward hook on a layer, on the action head or registered globally, the hook runs
    (and edits the output, as it may) on both passes, as through SB3's own."""
    from torch.nn.modules.module import register_module_forward_hook

    sb3 = _policy()
    lean = copy.deepcopy(sb3)
    assert lean_gaussian_passes(lean)
    calls = []

    def hook(module, args, out):
        if isinstance(module, torch.nn.Linear) and out.shape[-1] == 2:
            calls.append(1)
            return out + 1.0
        return None

    handles = []
    for pol in (sb3, lean):
        if where == "layer":
            handles.append(pol.mlp_extractor.policy_net[2].register_forward_hook(lambda m, a, o: calls.append(1) or o * 2))
        elif where == "action_net":
            handles.append(pol.action_net.register_forward_hook(hook))
    if where == "global":
        handles.append(register_module_forward_hook(hook))
    try:
        obs = torch.randn(16, 104)
        with torch.no_grad():
            torch.manual_seed(3)
            want = sb3(obs)
            n_sb3 = len(calls)
            torch.manual_seed(3)
            got = lean(obs)
        assert n_sb3 > 0 and len(calls) == 2 * n_sb3
        for w, g in zip(want, got):
            assert torch.equal(w, g)
        acts = torch.randn(16, 2)
        for w, g in zip(sb3.evaluate_actions(obs, acts), lean.evaluate_actions(obs, acts)):
            assert torch.equal(w, g)
    finally:
        for h in handles:
            h.remove()
    with torch.no_grad():  # negative control: without the hooks the outputs are others
        torch.manual_seed(3)
        assert not torch.equal(lean(obs)[0], want[0])


def test_lean_forward_leaves_other_policies():
    from train.mappo import CentralCriticPolicy

    obs = spaces.Box(-np.inf, np.inf, (10,), np.float32)
    act = spaces.Box(-1.0, 1.0, (2,), np.float32)
    pol = CentralCriticPolicy(obs, act, lambda _: 3e-4, local_dim=6)
    assert not lean_gaussian_passes(pol)
    assert "forward" not in vars(pol)


def test_lean_evaluate_actions_is_sb3s_with_its_gradients():
    sb3 = _policy()
    with torch.no_grad():  # a state away from the start: nonzero action head, per-dim spreads
        for p in sb3.parameters():
            p.add_(0.1 * torch.randn_like(p))
    lean = copy.deepcopy(sb3)
    assert lean_gaussian_passes(lean)
    obs, act = torch.randn(256, 104), torch.randn(256, 2)

    def run(pol, a):
        pol.zero_grad()
        v, lp, ent = pol.evaluate_actions(obs, a)
        (v.sum() + 0.3 * lp.sum() - 0.01 * ent.sum()).backward()
        return [v, lp, ent] + [p.grad.clone() for p in pol.parameters()]

    want, got = run(sb3, act), run(lean, act)
    for w, g in zip(want, got):
        assert w.shape == g.shape and w.dtype == g.dtype
        assert torch.equal(w, g)
    other = run(lean, act + 1e-3)  # negative control: other actions, other log-probabilities and gradients
    assert not torch.equal(want[1], other[1]) and not torch.equal(want[4], other[4])


def _filled_buffer(n_steps=16, n_envs=8, obs_dim=5, act_dim=3):
    from stable_baselines3.common.buffers import RolloutBuffer

    obs = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
    act = spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
    buf = RolloutBuffer(n_steps, obs, act, device="cpu", n_envs=n_envs)
    rng = np.random.default_rng(3)
    torch.manual_seed(3)
    for _ in range(n_steps):
        buf.add(rng.normal(size=(n_envs, obs_dim)).astype(np.float32), rng.normal(size=(n_envs, act_dim)),
                rng.normal(size=n_envs), rng.random(n_envs) < 0.1, torch.randn(n_envs, 1), torch.randn(n_envs))
    buf.compute_returns_and_advantage(torch.randn(n_envs, 1), np.zeros(n_envs, dtype=bool))
    return buf


@pytest.mark.parametrize("batch_size", [32, 48, None])
def test_torch_minibatches_are_sb3s(batch_size):
    """The same rows, order, dtypes and shapes as RolloutBuffer.get for every epoch (one numpy
    permutation each), a last short batch included (48 does not divide 128)."""
    sb3, lean = _filled_buffer(), _filled_buffer()

    class M:
        rollout_buffer = lean

    assert lean_rollout_buffer(M)
    for seed in (0, 1):  # two epochs: the second get() reads the already flattened arrays
        np.random.seed(seed)
        want = list(sb3.get(batch_size))
        np.random.seed(seed)
        got = list(lean.get(batch_size))
        assert len(want) == len(got) == (1 if batch_size is None else -(-128 // batch_size))
        for w, g in zip(want, got):
            for a, b in zip(w, g):
                assert a.shape == b.shape and a.dtype == b.dtype
                assert torch.equal(a, b)
    np.random.seed(5)  # negative control: another permutation, other batches
    assert not torch.equal(next(iter(lean.get(32))).observations, want[0].observations)


def test_lean_ppo_learns_sb3s_weights():
    """Three PPO updates with both lean passes and the torch minibatches give SB3's own weights
    bit for bit (the committed runs trained with them are what SB3 would have trained)."""
    from stable_baselines3.common.env_util import make_vec_env

    import train.common as tc
    from train.config import TrainConfig

    cfg = TrainConfig(env_kwargs={}, num_envs=4, net_arch=[16, 16], log_std_init=-1.0)
    cfg.ppo.n_steps, cfg.ppo.batch_size, cfg.ppo.n_epochs = 32, 48, 3
    runs = {}
    for lean in (True, False):
        model = tc.make_model(cfg, make_vec_env("Pendulum-v1", n_envs=4, seed=0))
        assert ("evaluate_actions" in vars(model.policy)) and ("get" in vars(model.rollout_buffer))
        if not lean:
            del model.policy.forward, model.policy.evaluate_actions, model.rollout_buffer.get
        model.learn(3 * 128)
        runs[lean] = [p.detach().clone() for p in model.policy.parameters()]
    assert all(torch.equal(a, b) for a, b in zip(runs[True], runs[False]))
    assert not torch.equal(runs[True][0], tc.make_model(cfg, make_vec_env("Pendulum-v1", n_envs=4)).policy
                           .mlp_extractor.policy_net[0].weight)  # it learned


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


def test_fast_tanh_is_tanh_and_its_gradient():
    """train.activations.FastTanh (2 sigmoid(2x) - 1): within 2.5e-7 of torch.tanh in float32 over
    [-20, 20] (saturated ends included), its gradient 1 - tanh^2 (gradcheck in float64), and not
    tanh's floats bit for bit (why a model keeps the activation it was trained with)."""
    from train.activations import FastTanh

    x = torch.linspace(-20.0, 20.0, 200_001)
    y = FastTanh()(x)
    assert y.dtype == torch.float32 and float((y - torch.tanh(x)).abs().max()) < 2.5e-7
    assert float(y.abs().max()) <= 1.0 and not torch.equal(y, torch.tanh(x))
    xg = torch.linspace(-4.0, 4.0, 41, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(FastTanh(), (xg,))
    FastTanh()(xg).sum().backward()
    torch.testing.assert_close(xg.grad, 1.0 - torch.tanh(xg.detach()) ** 2)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_fast_tanh_formula_is_the_scalar_formulas_floats(dtype):
    """_sigmoid_tanh's additions and tensor 1 give torch.sigmoid(x * 2.0).mul_(2.0).sub_(1.0)
    bit for bit, on 2 M random bit patterns and the special values (the trained models' floats);
    negative control: 2 sigmoid(2x) - 1 written as s + (s - 1) rounds twice and differs."""
    from train.activations import _sigmoid_tanh

    g = torch.Generator().manual_seed(0)
    ints = torch.int32 if dtype == torch.float32 else torch.int64
    info = torch.iinfo(ints)
    x = torch.randint(info.min, info.max, (2_000_000,), dtype=torch.int64, generator=g).to(ints).view(dtype)
    special = torch.tensor([0.0, -0.0, float("inf"), -float("inf"), float("nan"), 1e-30, -1e-30, 0.25, -3.0], dtype=dtype)
    x = torch.cat([x, special, torch.randn(100_000, generator=g, dtype=dtype) * 4])
    want = torch.sigmoid(x * 2.0).mul_(2.0).sub_(1.0)
    got = _sigmoid_tanh(x)
    assert got.dtype == dtype and torch.equal(got.view(ints), want.view(ints))
    s = torch.sigmoid(x * 2.0)
    assert not torch.equal((s + (s - 1.0)).view(ints), want.view(ints))


def test_fast_tanh_without_a_graph_is_the_functions_floats():
    """Under no_grad (the rollout pass) FastTanh skips the autograd Function: the same floats; with
    a graph it records the Function (tanh's backward), also on an input that needs no gradient."""
    from train.activations import FastTanh, _SigmoidTanh

    x = torch.randn(128, 64) * 3
    want = _SigmoidTanh.apply(x.clone().requires_grad_()).detach()
    with torch.no_grad():
        got = FastTanh()(x.clone().requires_grad_())
    assert torch.equal(got, want) and got.grad_fn is None
    assert torch.equal(FastTanh()(x), want)
    y = FastTanh()(x.clone().requires_grad_())
    assert type(y.grad_fn).__name__ == "_SigmoidTanhBackward"
    assert not torch.equal(FastTanh()(x + 1e-3), want)  # negative control


def test_fast_tanh_and_fused_adam_recipe_trains_saves_and_loads(tmp_path):
    """A config with ``activation = "fast_tanh"`` and ``adam_fused = true`` builds a PPO model with
    FastTanh hidden layers and a fused Adam, learns, and loads back with the same activation and
    the same deterministic actions; an unknown activation is refused by name."""
    from stable_baselines3 import PPO

    from train.activations import FastTanh
    from train.common import make_env, make_model, wrap_normalize
    from train.config import load

    cfg = load(str(REPO_CFG), ["num_envs=4", "ppo.n_steps=16", "ppo.batch_size=32", "ppo.n_epochs=1",
                               "activation=fast_tanh", "adam_fused=true", "progress_bar=false", "frame_stack=1"])
    model = make_model(cfg, wrap_normalize(cfg, make_env(cfg)))
    acts = [m for m in model.policy.mlp_extractor.modules() if isinstance(m, FastTanh)]
    assert len(acts) == 4 and not any(isinstance(m, torch.nn.Tanh) for m in model.policy.modules())
    group = model.policy.optimizer.param_groups[0]
    assert group["fused"] and not group["foreach"]
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(64)
    assert any(not torch.equal(b, p) for b, p in zip(before, model.policy.parameters()))
    model.save(tmp_path / "m.zip")
    back = PPO.load(tmp_path / "m.zip", device="cpu")
    assert sum(isinstance(m, FastTanh) for m in back.policy.mlp_extractor.modules()) == 4
    obs = np.random.default_rng(0).normal(size=(8, *model.observation_space.shape)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], back.predict(obs, deterministic=True)[0])
    with pytest.raises(ValueError, match="activation must be one of .*'fast_tanh'.*got 'gelu'"):
        load(str(REPO_CFG), ["activation=gelu"])
