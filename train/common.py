"""What the entry points share: env, model, run directory, training with checkpoints / resume,
and loading a trained policy for evaluation.

Run directory (``--run-dir``, default ``runs/<config name>/seed_<seed>``)::

    config.json           the resolved TrainConfig (a resume must match it, see config.RESUMABLE)
    metadata.json         config, package versions, git commit, hardware, env-steps, wall-clock
    model.zip             the final model (SB3), written when the budget is reached
    vecnormalize.pkl      its VecNormalize statistics (when normalize_obs / normalize_reward)
    checkpoints/          model_<steps>_steps.zip + vecnormalize_<steps>_steps.pkl
    logs/part_<k>/        progress.csv and TensorBoard events of the k-th (resumed) session

``progress.csv`` rows hold ``time/total_timesteps`` (env-steps), ``time/wall_clock_s`` (training
wall-clock over all sessions), ``rollout/ep_rew_mean`` and ``rollout/ep_pos_rms`` (RMS of the
3-D position error of the episodes just finished): the learning curves of the report.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import re
import subprocess
import sys
import time
import types
import zipfile
from pathlib import Path

import numpy as np

from .config import RESUMABLE, TrainConfig, diff, from_dict

REPO = Path(__file__).resolve().parent.parent
MODEL = "model.zip"
VECNORM = "vecnormalize.pkl"


# --------------------------------------------------------------------------- threads
def set_threads(n: int, numba_threads: int | None = None) -> None:
    """torch intra-op threads (and OMP's, for libraries started after this) and, if given, the
    threads of numba's parallel env kernels (at most its pool size, ``NUMBA_NUM_THREADS``)."""
    import torch

    os.environ.setdefault("OMP_NUM_THREADS", str(n))
    torch.set_num_threads(int(n))
    if numba_threads is not None:
        import numba

        numba.set_num_threads(min(int(numba_threads), numba.config.NUMBA_NUM_THREADS))


# --------------------------------------------------------------------------- env
def env_kwargs(cfg: TrainConfig) -> dict:
    """The env arguments of ``cfg``: its ``env_kwargs`` with ``baseline_gains`` (a tuned-baseline
    path) read into the gains object the env takes."""
    kwargs = dict(cfg.env_kwargs)
    if cfg.baseline_gains:
        from .tune_baseline import load_gains

        path = Path(cfg.baseline_gains)
        kwargs["baseline_gains"] = load_gains(path if path.is_absolute() else REPO / path)[0]
    return kwargs


def make_env(cfg: TrainConfig, seed: int | None = None):
    """The training VecEnv (native batched env through the SB3 adapter; ``env_groups``: one per
    group, concatenated; frame-stacked if ``frame_stack`` > 1), not yet normalised."""
    seed = cfg.env_seed if seed is None else seed
    if cfg.multiagent:
        from splitflyer_env.multiagent.vector import make_sb3_multiagent_vec_env

        venv = make_sb3_multiagent_vec_env(cfg.num_envs, seed=seed, central_state=cfg.central_critic,
                                           **env_kwargs(cfg))
    else:
        from splitflyer_env.vec_sb3 import make_sb3_vec_env

        venv = make_sb3_vec_env(cfg.env_id, num_envs=cfg.num_envs, seed=seed, groups=cfg.env_groups or None,
                                **env_kwargs(cfg))
    if cfg.frame_stack > 1:
        from stable_baselines3.common.vec_env import VecFrameStack

        from .lean_vec import LeanVecFrameStack, lean_applies

        stack = LeanVecFrameStack if lean_applies(venv.observation_space) else VecFrameStack  # SB3's floats either way
        venv = stack(venv, n_stack=cfg.frame_stack)
    return venv


def wrap_normalize(cfg: TrainConfig, venv, stats: Path | None = None):
    """``venv`` in a training ``VecNormalize`` (``stats``: one saved before, on resume); the lean
    one of :mod:`train.lean_vec` (SB3's floats, saved as SB3's) where it applies."""
    from stable_baselines3.common.vec_env import VecNormalize

    from .lean_vec import LeanVecNormalize, as_lean, lean_applies

    if not (cfg.normalize_obs or cfg.normalize_reward):
        return venv
    if stats is not None:
        vn = as_lean(VecNormalize.load(str(stats), venv))
        vn.training = True
        return vn
    cls = LeanVecNormalize if lean_applies(venv.observation_space) else VecNormalize
    return cls(venv, norm_obs=cfg.normalize_obs, norm_reward=cfg.normalize_reward and cfg.algo == "ppo",
               gamma=cfg.gamma)


# --------------------------------------------------------------------------- model
def _algo_class(algo: str):
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[algo]


def make_model(cfg: TrainConfig, venv, tb_log: str | None = None):
    """The SB3 model of ``cfg``; with ``residual_init`` its initial mean action is exactly 0."""
    import torch.nn as nn

    if cfg.activation == "fast_tanh":
        from .activations import FastTanh as act
    else:
        act = {"tanh": nn.Tanh, "relu": nn.ReLU}[cfg.activation]
    common = dict(learning_rate=cfg.learning_rate, gamma=cfg.gamma, seed=cfg.seed, verbose=cfg.verbose,
                  device="cpu", tensorboard_log=tb_log)
    if cfg.algo == "ppo":
        from stable_baselines3 import PPO

        p = cfg.ppo
        # SB3's Adam (eps 1e-5) over all tensors at once (foreach): the same updates bit for bit, fewer
        # small-tensor calls per gradient step (fused, adam_fused: ~4x cheaper still but rounds differently)
        adam = dict(fused=True) if cfg.adam_fused else dict(foreach=True)
        policy_kwargs = dict(net_arch=dict(pi=list(cfg.net_arch), vf=list(cfg.net_arch)), activation_fn=act,
                             log_std_init=cfg.log_std_init, optimizer_kwargs=dict(eps=1e-5, **adam))
        policy = "MlpPolicy"
        if cfg.central_critic:
            from .mappo import CentralCriticPolicy

            policy = CentralCriticPolicy
            policy_kwargs["local_dim"] = _local_dim(venv)
        model = PPO(policy, venv, n_steps=p.n_steps, batch_size=p.batch_size, n_epochs=p.n_epochs,
                    gae_lambda=p.gae_lambda, clip_range=p.clip_range, ent_coef=p.ent_coef, vf_coef=p.vf_coef,
                    max_grad_norm=p.max_grad_norm, policy_kwargs=policy_kwargs, **common)
    else:
        from stable_baselines3 import SAC

        s = cfg.sac
        policy_kwargs = dict(net_arch=list(cfg.net_arch), activation_fn=act)
        model = SAC("MlpPolicy", venv, buffer_size=s.buffer_size, learning_starts=s.learning_starts,
                    batch_size=s.batch_size, tau=s.tau, train_freq=s.train_freq, gradient_steps=s.gradient_steps,
                    ent_coef=s.ent_coef, policy_kwargs=policy_kwargs, **common)
    if cfg.residual_init:
        zero_last_layer(model, cfg.log_std_init)
    lean_training_passes(model)
    return model


_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))  # torch.distributions.Normal.log_prob's constant
_HALF_LOG_2PI_E = 0.5 + 0.5 * math.log(2 * math.pi)  # Normal.entropy's constant, summed as it sums it


def lean_training_passes(model) -> None:
    """:func:`lean_gaussian_passes` and :func:`lean_rollout_buffer` on a built or loaded model."""
    lean_gaussian_passes(model.policy)
    lean_rollout_buffer(model)


def lean_gaussian_passes(policy) -> bool:
    """Give a plain SB3 ``MlpPolicy`` (diagonal Gaussian, one flatten extractor) its two training
    passes without distribution objects: ``forward`` (PPO's per-step rollout call) and
    ``evaluate_actions`` (each minibatch of the update). Building a ``Normal`` and checking its
    arguments costs about a quarter of the rollout pass at 64 worlds, and a few small ops per
    minibatch. The same ops in the same order (``Normal.sample`` / ``log_prob`` / ``entropy``,
    summed over the action dims), so actions, values, log-probabilities, entropies and their
    gradients are SB3's bit for bit for the same torch RNG state (tests/test_train_fast.py); the
    layers are called as ``nn.Module.__call__`` would call them (:func:`_gaussian_values`).
    ``predict`` keeps SB3's own code. Returns whether it applied (other policies, e.g. MAPPO's
    central critic, keep their passes)."""
    from stable_baselines3.common.distributions import DiagGaussianDistribution
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import FlattenExtractor

    if type(policy) is not ActorCriticPolicy or not isinstance(policy.action_dist, DiagGaussianDistribution) \
            or not policy.share_features_extractor or not isinstance(policy.features_extractor, FlattenExtractor):
        return False
    # instance attributes, bound (a deep copy rebinds them): the saved model (state dict + class) stays plain SB3
    policy.forward = types.MethodType(_lean_forward, policy)
    policy.evaluate_actions = types.MethodType(_lean_evaluate_actions, policy)
    return True


def _forwards_directly(modules) -> bool:
    """Whether ``nn.Module.__call__`` would call each of ``modules``' ``forward`` straight away (its
    fast path: no hook on the module, none global, no tracing, not compiled)."""
    import torch as _torch
    from torch.nn.modules import module as _nn_module

    if (_nn_module._global_forward_hooks or _nn_module._global_forward_pre_hooks
            or _nn_module._global_backward_hooks or _nn_module._global_backward_pre_hooks
            or _torch._C._get_tracing_state()):
        return False
    for m in modules:
        if m._forward_hooks or m._forward_pre_hooks or m._backward_hooks or m._backward_pre_hooks \
                or m._compiled_call_impl is not None:
            return False
    return True


def _gaussian_values(self, obs):
    """The Gaussian's mean and spread (``DiagGaussianDistribution.proba_distribution``) and the
    values of ``obs``: SB3's ``mlp_extractor(extract_features(obs))``, ``action_net`` and
    ``value_net``. For SB3's own ``MlpExtractor`` of two ``nn.Sequential`` s, where
    ``nn.Module.__call__`` would call each module's ``forward`` directly (one check over all of
    them), the layers' ``forward`` s are called in the same order (actor, critic, then the two
    heads), skipping ``__call__``'s checks and ``nn.Module.__getattr__`` (the submodules read
    from ``_modules``): ~15 module calls a pass, ~10 % of the rollout's per-step pass at 128
    worlds."""
    import torch
    from stable_baselines3.common.torch_layers import MlpExtractor as _MlpExtractor
    from torch.nn import Sequential as _Sequential

    mods = self._modules
    ext, action_net, value_net = mods["mlp_extractor"], mods["action_net"], mods["value_net"]
    pi_net, vf_net = ext._modules.get("policy_net"), ext._modules.get("value_net")
    direct = False
    if type(ext) is _MlpExtractor and type(pi_net) is _Sequential and type(vf_net) is _Sequential:
        pi_layers, vf_layers = tuple(pi_net._modules.values()), tuple(vf_net._modules.values())
        direct = _forwards_directly((ext, pi_net, vf_net, action_net, value_net) + pi_layers + vf_layers)
    if direct:
        latent_pi = latent_vf = self.extract_features(obs)
        for m in pi_layers:
            latent_pi = m.forward(latent_pi)
        for m in vf_layers:
            latent_vf = m.forward(latent_vf)
        mean, values = action_net.forward(latent_pi), value_net.forward(latent_vf)
    else:
        latent_pi, latent_vf = ext(self.extract_features(obs))
        mean, values = action_net(latent_pi), value_net(latent_vf)
    return mean, torch.ones_like(mean) * self.log_std.exp(), values


def _lean_forward(self, obs, deterministic: bool = False):
    import torch

    mean, std, values = _gaussian_values(self, obs)
    actions = mean if deterministic else torch.normal(mean, std)  # Normal.sample
    return actions.reshape((-1, *self.action_space.shape)), values, _log_prob(actions, mean, std)


def _lean_evaluate_actions(self, obs, actions):
    import torch

    mean, std, values = _gaussian_values(self, obs)
    log_prob = _log_prob(actions, mean, std)
    entropy = (_HALF_LOG_2PI_E + torch.log(std)).sum(dim=1)  # Normal.entropy
    return values, log_prob, entropy


def _log_prob(actions, mean, std):
    """Normal.log_prob summed over the action dims (sum_independent_dims)."""
    return (-((actions - mean) ** 2) / (2 * std ** 2) - std.log() - _LOG_SQRT_2PI).sum(dim=1)


def lean_rollout_buffer(model) -> bool:
    """Give a PPO model's ``RolloutBuffer`` a minibatch ``get`` that indexes torch views of the
    flattened rollout, instead of SB3's numpy fancy-index and ``th.tensor`` copy of six arrays per
    minibatch (~0.7 ms of a ~5 ms gradient step at 2048 samples). The same permutation from
    numpy's global RNG, the same rows in the same order, the same dtypes: SB3's minibatches bit for
    bit (tests/test_train_fast.py). Returns whether it applied (a plain ``RolloutBuffer`` only)."""
    from stable_baselines3.common.buffers import RolloutBuffer

    buf = getattr(model, "rollout_buffer", None)
    if type(buf) is not RolloutBuffer:
        return False
    buf.get = types.MethodType(_torch_minibatches, buf)  # an instance attribute: SB3 does not save the buffer
    return True


def _torch_minibatches(self, batch_size: int | None = None):
    import torch
    from stable_baselines3.common.type_aliases import RolloutBufferSamples

    assert self.full, ""
    n = self.buffer_size * self.n_envs
    indices = np.random.permutation(n)  # RolloutBuffer.get's draw
    if not self.generator_ready:
        for name in ("observations", "actions", "values", "log_probs", "advantages", "returns"):
            self.__dict__[name] = self.swap_and_flatten(self.__dict__[name])
        self.generator_ready = True
    # RolloutBuffer._get_samples' arrays (actions cast to float32, the rest flattened), as views
    cols = [torch.as_tensor(a) for a in (self.observations, self.actions.astype(np.float32, copy=False),
                                          self.values.reshape(n), self.log_probs.reshape(n),
                                          self.advantages.reshape(n), self.returns.reshape(n))]
    batch_size = n if batch_size is None else batch_size
    for start in range(0, n, batch_size):
        rows = torch.from_numpy(indices[start:start + batch_size])
        yield RolloutBufferSamples(*(torch.index_select(c, 0, rows) for c in cols))  # ~4x faster than c[rows]


def _local_dim(venv) -> int:
    """The agent's own observation size of a ``central_state`` multi-agent VecEnv (through wrappers)."""
    while not hasattr(venv, "local_dim"):
        venv = venv.venv
    return int(venv.local_dim)


def zero_last_layer(model, log_std_init: float) -> None:
    """Start a residual policy exactly at the baseline: zero mean output, small spread.

    PPO: ``policy.action_net`` weights and bias 0 (its ``log_std`` parameter is ``log_std_init``).
    SAC: ``actor.mu`` weights and bias 0, so the deterministic action tanh(0) is 0; the state-
    dependent ``actor.log_std`` layer is zeroed too with its bias at ``log_std_init``.
    """
    import torch

    with torch.no_grad():
        if hasattr(model.policy, "action_net"):
            model.policy.action_net.weight.zero_()
            model.policy.action_net.bias.zero_()
        else:
            actor = model.policy.actor
            actor.mu.weight.zero_()
            actor.mu.bias.zero_()
            actor.log_std.weight.zero_()
            actor.log_std.bias.fill_(log_std_init)


# --------------------------------------------------------------------------- metadata
def _git_commit() -> dict:
    def git(*args):
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10).stdout.strip()

    try:
        return {"commit": git("rev-parse", "HEAD") or None, "dirty": bool(git("status", "--porcelain"))}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def versions() -> dict:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for pkg in ("splitflyer-env", "numpy", "numba", "gymnasium", "pettingzoo", "torch", "stable-baselines3"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def hardware() -> dict:
    import torch

    return {"machine": platform.machine(), "processor": platform.processor() or None, "system": platform.system(),
            "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
            "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    os.replace(tmp, path)


# --------------------------------------------------------------------------- callbacks
def _callbacks(cfg: TrainConfig, run: Path, n_env: int, wall_before: float, t_session: float):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback

    class CurveCallback(BaseCallback):
        """Adds the learning-curve columns: RMS position error of finished episodes, wall-clock."""

        def _on_training_start(self) -> None:
            self.sq = np.zeros(self.training_env.num_envs)
            self.n = np.zeros(self.training_env.num_envs)
            self.recent: list[float] = []

        def _on_step(self) -> bool:
            # one pass over the infos, then whole-batch arithmetic (a per-world loop of numpy scalar
            # updates cost as much as the policy's forward pass); the same sums in the same order
            infos, dones = self.locals["infos"], self.locals["dones"]
            vals = [info.get("position_error") for info in infos]
            has = np.array([v is not None for v in vals])
            e = np.array([0.0 if v is None else v for v in vals], dtype=float)
            self.sq[has] += e[has] * e[has]
            self.n[has] += 1
            ended = np.flatnonzero(np.asarray(dones) & (self.n > 0))
            if ended.size:
                self.recent += [float(r) for r in np.sqrt(self.sq[ended] / self.n[ended])]
                self.sq[ended] = self.n[ended] = 0.0
                self.recent = self.recent[-100:]
            if self.recent:
                self.logger.record("rollout/ep_pos_rms", float(np.mean(self.recent)))
            self.logger.record("time/wall_clock_s", wall_before + time.time() - t_session)
            return True

    ckpt = CheckpointCallback(save_freq=max(cfg.checkpoint_every // n_env, 1),
                              save_path=str(run / "checkpoints"), name_prefix="model",
                              save_vecnormalize=cfg.normalize_obs or cfg.normalize_reward)
    return CallbackList([CurveCallback(), ckpt])


# --------------------------------------------------------------------------- run dir
def default_run_dir(config_path: str | None, cfg: TrainConfig) -> Path:
    name = Path(config_path).stem if config_path else f"{cfg.algo}_{cfg.env_id.split('/')[-1]}"
    return REPO / "runs" / name / f"seed_{cfg.seed}"


def _latest_checkpoint(run: Path) -> tuple[Path | None, Path | None, int]:
    best, steps = None, -1
    for p in (run / "checkpoints").glob("model_*_steps.zip"):
        m = re.fullmatch(r"model_(\d+)_steps\.zip", p.name)
        if m and int(m.group(1)) > steps:
            best, steps = p, int(m.group(1))
    if best is None:
        return None, None, 0
    vn = run / "checkpoints" / f"model_vecnormalize_{steps}_steps.pkl"
    return best, (vn if vn.exists() else None), steps


def check_resume(run: Path, cfg, resumable: tuple = RESUMABLE) -> dict:
    """The saved config of ``run`` (a dict); ``ValueError`` listing the differences if it is not ``cfg``
    (a config dataclass; the ``resumable`` keys may change)."""
    path = run / "config.json"
    if not path.is_file():
        raise ValueError(f"--resume: {str(run)!r} holds no run (no config.json)")
    try:
        saved = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"--resume: {str(path)!r} is corrupt: {err}") from None
    want = json.loads(json.dumps(dataclasses.asdict(cfg), default=str))  # as _write_json saved it
    strip = lambda d: {k: v for k, v in d.items() if k not in resumable}  # noqa: E731
    changes = diff(strip(saved), strip(want))
    if changes:
        raise ValueError(f"--resume: run dir {str(run)!r} was trained with another config; differences "
                         f"(saved -> given):\n  " + "\n  ".join(changes))
    return saved


# --------------------------------------------------------------------------- training
def train(cfg: TrainConfig, run_dir: str | Path, resume: bool = False, argv: list[str] | None = None) -> Path:
    """Train ``cfg`` into ``run_dir`` (or continue it with ``resume``); returns the model path."""
    from stable_baselines3.common.logger import configure

    t_session = time.time()
    run = Path(run_dir).resolve()
    set_threads(cfg.torch_threads, cfg.numba_threads)
    meta_path = run / "metadata.json"
    if resume:
        check_resume(run, cfg)
        meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    else:
        if (run / "config.json").exists() or (run / MODEL).exists():
            raise ValueError(f"run dir {str(run)!r} already holds a run; pass --resume to continue it "
                             f"or choose another --run-dir (nothing was overwritten)")
        meta = {}
    run.mkdir(parents=True, exist_ok=True)
    _write_json(run / "config.json", cfg.to_dict())
    wall_before = float(meta.get("wall_clock_s", 0.0))
    sessions = list(meta.get("sessions", []))
    meta.update({"config": cfg.to_dict(), "versions": versions(), "git": _git_commit(), "hardware": hardware(),
                 "command": " ".join(argv if argv is not None else sys.argv)})

    ckpt, ckpt_vn, done_steps = _latest_checkpoint(run) if resume else (None, None, 0)
    if resume and (run / MODEL).exists() and meta.get("num_timesteps", 0) >= done_steps:
        ckpt, ckpt_vn, done_steps = run / MODEL, (run / VECNORM if (run / VECNORM).exists() else None), \
            int(meta.get("num_timesteps", 0))
    if resume and done_steps >= cfg.total_timesteps:
        print(f"{run}: already trained for {done_steps} >= {cfg.total_timesteps} env-steps; nothing to do")
        return run / MODEL
    # a resumed session draws new episodes (another env seed), not those the first session saw
    venv = wrap_normalize(cfg, make_env(cfg, seed=cfg.env_seed + done_steps), ckpt_vn)
    if ckpt is not None:
        model = load_model(ckpt, cfg.algo, env=venv)
        lean_training_passes(model)
    else:
        model = make_model(cfg, venv)
    part = run / "logs" / f"part_{len(sessions):03d}"
    model.set_logger(configure(str(part), ["csv", "tensorboard"] + (["stdout"] if cfg.verbose else [])))
    meta["sessions"] = sessions + [{"start_steps": int(model.num_timesteps), "log_dir": str(part.relative_to(run))}]
    _write_json(meta_path, meta)
    remaining = cfg.total_timesteps - int(model.num_timesteps)
    model.learn(remaining, callback=_callbacks(cfg, run, venv.num_envs, wall_before, t_session), reset_num_timesteps=False,
                progress_bar=cfg.progress_bar, log_interval=1)
    wall = wall_before + time.time() - t_session
    tmp = run / "model.tmp.zip"
    model.save(str(tmp))
    os.replace(tmp, run / MODEL)
    if hasattr(model.get_env(), "obs_rms"):
        model.get_env().save(str(run / VECNORM))
    meta.update({"num_timesteps": int(model.num_timesteps), "wall_clock_s": wall, "finished": True,
                 "finished_at": time.strftime("%Y-%m-%d %H:%M:%S")})
    _write_json(meta_path, meta)
    venv.close()
    return run / MODEL


# --------------------------------------------------------------------------- loading
def load_model(path: str | Path, algo: str, env=None):
    """An SB3 model from ``path``; a clear ``ValueError`` if it is missing or not a model file."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model file {str(path)!r} does not exist")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"model file {str(path)!r} is corrupt (not an SB3 zip archive)")
    try:
        return _algo_class(algo).load(str(path), env=env, device="cpu")
    except (zipfile.BadZipFile, KeyError, ValueError, RuntimeError, EOFError) as err:
        raise ValueError(f"model file {str(path)!r} is corrupt or not a {algo.upper()} model: {err}") from None


class TrainedPolicy:
    """A trained run as a deterministic policy ``obs (n, obs_dim) -> actions`` (VecNormalize applied)."""

    def __init__(self, run_dir: str | Path):
        import pickle

        run = Path(run_dir)
        cfg_path = run / "config.json"
        if not cfg_path.is_file():
            raise ValueError(f"{str(run)!r} is not a training run (no config.json)")
        try:
            self.config = from_dict(json.loads(cfg_path.read_text()), str(cfg_path))
        except json.JSONDecodeError as err:
            raise ValueError(f"{str(cfg_path)!r} is corrupt: {err}") from None
        meta_path = run / "metadata.json"
        self.metadata = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        self.model = load_model(run / MODEL, self.config.algo)
        self.obs_rms = None
        vn = run / VECNORM
        if self.config.normalize_obs:
            if not vn.is_file():
                raise ValueError(f"{str(vn)!r} is missing (the model was trained on normalised observations)")
            try:
                with open(vn, "rb") as fh:
                    stats = pickle.load(fh)
            except (pickle.UnpicklingError, EOFError, AttributeError, ValueError) as err:
                raise ValueError(f"{str(vn)!r} is corrupt: {err}") from None
            self.obs_rms, self.clip_obs, self.epsilon = stats.obs_rms, stats.clip_obs, stats.epsilon

        self.frame_stack = self.config.frame_stack
        self.reset()

    def reset(self) -> None:
        """Start new episodes: forget the stacked observations (as VecFrameStack at a reset)."""
        self._stack = None

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.obs_rms is None:
            return obs
        return np.clip((obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon),
                       -self.clip_obs, self.clip_obs).astype(np.float32)

    def stacked(self, obs: np.ndarray) -> np.ndarray:
        """``obs`` with the previous ``frame_stack - 1`` observations before it (zeros before the
        first step after :meth:`reset`), SB3 VecFrameStack's layout (oldest first)."""
        if self.frame_stack == 1:
            return obs
        if self._stack is None or self._stack.shape[:-1] != obs.shape[:-1]:
            self._stack = np.zeros((*obs.shape[:-1], obs.shape[-1] * self.frame_stack), dtype=np.float32)
        d = obs.shape[-1]
        self._stack[..., :-d] = self._stack[..., d:].copy()
        self._stack[..., -d:] = obs
        return self._stack.copy()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        o = self.stacked(np.asarray(obs, dtype=np.float32))
        full = self.model.observation_space.shape[0]
        if self.config.central_critic and o.shape[-1] < full:
            # decentralised execution: the actor reads only the agent's own entries (train.mappo); the
            # arena state and one-hot the critic read in training are not needed, fed as zeros
            o = np.concatenate([o, np.zeros((*o.shape[:-1], full - o.shape[-1]), np.float32)], axis=-1)
        action, _ = self.model.predict(self.normalize(o), deterministic=True)
        return action


# --------------------------------------------------------------------------- CLI
def main(algo: str, argv: list[str] | None = None, multiagent: bool = False, central_critic: bool = False) -> Path:
    import argparse

    from . import config as C

    name = "mappo" if central_critic else "multiagent" if multiagent else algo
    ap = argparse.ArgumentParser(
        prog=f"python -m train.{name}", formatter_class=argparse.RawDescriptionHelpFormatter,
        description=f"Train {algo.upper()} on a SplitFlyer env (config file + --set overrides).",
        epilog="config keys (--set key=value):\n" + C.help_text())
    ap.add_argument("--config", help="TOML config file (train/configs/*.toml)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config key (repeatable), e.g. --set seed=3 --set ppo.n_steps=128")
    ap.add_argument("--run-dir", help="output directory (default runs/<config name>/seed_<seed>)")
    ap.add_argument("--resume", action="store_true", help="continue the run in --run-dir from its last checkpoint")
    args = ap.parse_args(argv)
    try:
        cfg = C.load(args.config, args.overrides)
        if cfg.algo != algo:
            raise ValueError(f"config {args.config!r} is for algo={cfg.algo!r}; run it with python -m train.{cfg.algo}")
        if multiagent != cfg.multiagent:
            want = "python -m train.multiagent" if cfg.multiagent else f"python -m train.{algo}"
            raise ValueError(f"env_id {cfg.env_id!r}: run this config with {want}")
        if central_critic != cfg.central_critic:
            want = "python -m train.mappo" if cfg.central_critic else "python -m train.multiagent"
            raise ValueError(f"central_critic={cfg.central_critic}: run this config with {want}")
        run = Path(args.run_dir) if args.run_dir else default_run_dir(args.config, cfg)
        out = train(cfg, run, resume=args.resume, argv=[f"python -m train.{name}", *(argv or sys.argv[1:])])
    except ValueError as err:
        ap.exit(2, f"error: {err}\n")
    print(f"model: {out}")
    return out
