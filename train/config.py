"""The training configuration: one typed dataclass, read from a committed TOML file
(``train/configs/*.toml``) with command-line overrides (``--set key=value``).

Every field has a one-line docstring (``python -m train.ppo --help`` lists them). A TOML file
holds the top-level fields and the tables ``[env_kwargs]``, ``[ppo]``, ``[sac]``; an override
names a field by its dotted path (``--set seed=3 --set ppo.n_steps=128 --set
env_kwargs.trajectory=circle``) and its value is read as a TOML value (``3``, ``true``,
``[64, 64]``, ``"text"``; a bare word is a string). Unknown keys, env ids and algorithms raise
``ValueError`` listing the valid ones.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import tomllib

ALGOS = ("ppo", "sac")
SINGLE_AGENT_ENV_IDS = ("SplitFlyer/Bicopter-v0", "SplitFlyer/Quadcopter-v0")
MULTIAGENT_ENV_ID = "splitflyer_v0"
ENV_IDS = SINGLE_AGENT_ENV_IDS + (MULTIAGENT_ENV_ID,)
ACTIVATIONS = ("tanh", "relu", "fast_tanh")
# fields that may change when a run is resumed (they do not change what is learned)
RESUMABLE = ("total_timesteps", "progress_bar", "checkpoint_every", "torch_threads", "numba_threads", "verbose")


@dataclass
class PPOConfig:
    """PPO hyperparameters (stable-baselines3 ``PPO``)."""

    n_steps: int = 64
    """rollout length per env: one update every n_steps x num_envs env-steps"""
    batch_size: int = 1024
    """minibatch size of the gradient steps"""
    n_epochs: int = 5
    """passes over each rollout"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clip_range: float = 0.2
    """PPO ratio clipping"""
    ent_coef: float = 0.0
    """entropy bonus weight"""
    vf_coef: float = 0.5
    """value-loss weight"""
    max_grad_norm: float = 0.5
    """gradient-norm clipping"""


@dataclass
class SACConfig:
    """SAC hyperparameters (stable-baselines3 ``SAC``)."""

    buffer_size: int = 300_000
    """replay buffer size, transitions"""
    learning_starts: int = 10_000
    """env-steps collected before the first update"""
    batch_size: int = 256
    """minibatch size"""
    tau: float = 0.005
    """target-network soft-update rate"""
    train_freq: int = 1
    """vector steps between updates (each vector step is num_envs env-steps)"""
    gradient_steps: int = 4
    """gradient steps per update"""
    ent_coef: str = "auto_0.01"
    """entropy weight ("auto" learns it; "auto_0.01" learns it from 0.01, a small start for residuals)"""


@dataclass
class TrainConfig:
    """One training run (see the module docstring for files and overrides)."""

    algo: str = "ppo"
    """algorithm: "ppo" or "sac" (the entry point must match: python -m train.ppo / train.sac)"""
    env_id: str = "SplitFlyer/Bicopter-v0"
    """"SplitFlyer/Bicopter-v0", "SplitFlyer/Quadcopter-v0" or "splitflyer_v0" (multi-agent, shared policy)"""
    env_kwargs: dict = field(default_factory=lambda: {"task": "track", "trajectory": "random",
                                                      "action_type": "residual", "domain_randomization": True})
    """arguments of the env (validated by the env; see its docstring)"""
    baseline_gains: str = ""
    """a tuned baseline (a ``python -m train.tune_baseline`` directory or its gains.json, relative to the
    repository root) whose gains the residual's built-in baseline runs with (the env's baseline_gains);
    "": the paper-calibrated gains"""
    env_groups: list = field(default_factory=list)
    """env-argument tables laid over env_kwargs, one per group of the num_envs worlds (split evenly, in
    order): one training batch over several conditions, e.g. [{physics = "report"}, {physics = "full"}]"""
    central_critic: bool = False
    """multi-agent only: a centralised critic (python -m train.mappo; the critic also reads the arena's global
    state and the agent's index, the actor only the agent's own observation)"""
    seed: int = 0
    """training seed: torch / numpy / SB3 and the env (world i of the training env: 10007 seed + i)"""
    total_timesteps: int = 2_000_000
    """training budget, env-steps (multi-agent: agent-steps, 2 per arena step)"""
    num_envs: int = 64
    """parallel worlds of the native vector env (multi-agent: arenas, 2 agents each)"""
    torch_threads: int = 1
    """torch intra-op threads (1: as fast or faster than 2 on 2 cores with the numba env; README, Training)"""
    frame_stack: int = 1
    """observations stacked over this many control steps (SB3 VecFrameStack; the policy of a spinning
    bicopter needs the tilt rate, which one observation holds only in the rotating body frame)"""
    numba_threads: int = 1
    """numba threads of the env's parallel kernels (1: numba's and torch's pools fight for 2 cores,
    20-50x slower end to end with numba's default pool; README, Training; one training run per core)"""
    learning_rate: float = 3e-4
    """Adam learning rate"""
    adam_fused: bool = False
    """PPO: torch's fused Adam (one kernel for every tensor; the same update up to rounding, ~10 % of a
    64 x 64 network's gradient step less), else its multi-tensor (foreach) Adam, SB3's updates bit for bit"""
    gamma: float = 0.99
    """discount factor (100 Hz control: a 1-s horizon)"""
    net_arch: list = field(default_factory=lambda: [64, 64])
    """hidden layers of the policy and value / Q networks"""
    activation: str = "tanh"
    """hidden activation: "tanh", "relu" or "fast_tanh" (tanh as 2 sigmoid(2x) - 1, ~3x cheaper on CPUs;
    train.activations.FastTanh)"""
    residual_init: bool = True
    """zero the policy's last layer (PPO action_net, SAC actor.mu): the initial mean action is exactly 0"""
    log_std_init: float = -2.0
    """initial log standard deviation of the Gaussian policy (small: start close to the baseline)"""
    normalize_obs: bool = True
    """VecNormalize observations (statistics saved beside the model)"""
    normalize_reward: bool = True
    """VecNormalize rewards (PPO only; SAC keeps raw rewards)"""
    checkpoint_every: int = 250_000
    """env-steps between checkpoints (model + VecNormalize statistics)"""
    progress_bar: bool = True
    """show SB3's progress bar (tqdm + rich)"""
    verbose: int = 0
    """SB3 verbosity (1: print the log table at every update)"""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO hyperparameters ([ppo] table)"""
    sac: SACConfig = field(default_factory=SACConfig)
    """SAC hyperparameters ([sac] table)"""

    @property
    def multiagent(self) -> bool:
        return self.env_id == MULTIAGENT_ENV_ID

    @property
    def env_seed(self) -> int:
        """Seed of world 0 of the training env (evaluation seeds start at 10**9: disjoint)."""
        return 10_007 * self.seed

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


_SECTIONS = {"ppo": PPOConfig, "sac": SACConfig}


@cache
def field_docs(cls) -> dict[str, str]:
    """The attribute docstrings of a dataclass (the string literal under each field)."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body
    docs = {}
    for a, b in zip(body, body[1:]):
        if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant):
            docs[a.target.id] = str(b.value.value)
    return docs


def valid_keys() -> list[str]:
    keys = [f.name for f in dataclasses.fields(TrainConfig) if f.name not in _SECTIONS]
    for name, cls in _SECTIONS.items():
        keys += [f"{name}.{f.name}" for f in dataclasses.fields(cls)]
    return keys + ["env_kwargs.<any env argument>"]


def _unknown(where: str, key: str) -> ValueError:
    return ValueError(f"unknown config key {key!r} in {where}; valid keys: {', '.join(valid_keys())}")


def _check_type(key: str, value, default) -> Any:
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"config key {key!r} must be true or false, got {value!r}")
    elif isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"config key {key!r} must be an integer, got {value!r}")
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"config key {key!r} must be a number, got {value!r}")
        value = float(value)
    elif isinstance(default, str):
        if not isinstance(value, str):
            raise ValueError(f"config key {key!r} must be a string, got {value!r}")
    elif isinstance(default, list):
        if not isinstance(value, list):
            raise ValueError(f"config key {key!r} must be a list, got {value!r}")
    elif isinstance(default, dict):
        if not isinstance(value, dict):
            raise ValueError(f"config key {key!r} must be a table, got {value!r}")
    return value


def from_dict(data: dict, where: str = "config") -> TrainConfig:
    """A :class:`TrainConfig` from nested dicts (a TOML file, a saved ``config.json``)."""
    cfg = TrainConfig()
    for key, value in data.items():
        if key in _SECTIONS:
            if not isinstance(value, dict):
                raise ValueError(f"config key {key!r} must be a table, got {value!r}")
            section = getattr(cfg, key)
            for sub, v in value.items():
                if sub not in {f.name for f in dataclasses.fields(section)}:
                    raise _unknown(where, f"{key}.{sub}")
                setattr(section, sub, _check_type(f"{key}.{sub}", v, getattr(section, sub)))
        elif key in {f.name for f in dataclasses.fields(TrainConfig)}:
            setattr(cfg, key, _check_type(key, value, getattr(cfg, key)))
        else:
            raise _unknown(where, key)
    validate(cfg)
    return cfg


def validate(cfg: TrainConfig) -> None:
    if cfg.algo not in ALGOS:
        raise ValueError(f"unknown algorithm {cfg.algo!r}; valid algorithms: {list(ALGOS)}")
    if cfg.env_id not in ENV_IDS:
        raise ValueError(f"unknown env id {cfg.env_id!r}; valid env ids: {list(ENV_IDS)}")
    if cfg.multiagent and cfg.algo != "ppo":
        raise ValueError("the multi-agent env is trained with PPO (python -m train.multiagent)")
    if cfg.central_critic and not cfg.multiagent:
        raise ValueError("central_critic: a centralised critic needs the multi-agent env (env_id = \"splitflyer_v0\")")
    if cfg.activation not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {list(ACTIVATIONS)}, got {cfg.activation!r}")
    for key in ("total_timesteps", "num_envs", "torch_threads", "numba_threads", "frame_stack", "checkpoint_every"):
        if getattr(cfg, key) < 1:
            raise ValueError(f"config key {key!r} must be at least 1, got {getattr(cfg, key)!r}")
    if cfg.baseline_gains and "baseline_gains" in cfg.env_kwargs:
        raise ValueError("give the residual's baseline gains once: baseline_gains (a tuned-baseline path) or "
                         "env_kwargs.baseline_gains, not both")
    if cfg.env_groups:
        if cfg.multiagent:
            raise ValueError("env_groups: the multi-agent training env is one batch of arenas (no groups)")
        if not all(isinstance(g, dict) and g for g in cfg.env_groups):
            raise ValueError(f"env_groups must be a list of non-empty env-argument tables, got {cfg.env_groups!r}")
        if len(cfg.env_groups) > cfg.num_envs:
            raise ValueError(f"env_groups: {len(cfg.env_groups)} groups need at least as many worlds, "
                             f"num_envs={cfg.num_envs}")
    if not all(isinstance(n, int) and n > 0 for n in cfg.net_arch):
        raise ValueError(f"net_arch must be a list of positive layer sizes, got {cfg.net_arch!r}")


def parse_value(text: str):
    """A ``--set`` value: a TOML value (``3``, ``1e-4``, ``true``, ``[64, 64]``, ``"s"``) or a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """``data`` (nested dicts) with ``key=value`` overrides applied (dotted keys)."""
    data = json.loads(json.dumps(data))  # a deep copy
    top = {f.name for f in dataclasses.fields(TrainConfig)}
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"--set expects key=value, got {item!r}")
        key, text = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        if parts[0] not in top or (len(parts) > 1 and parts[0] not in (*_SECTIONS, "env_kwargs")) \
                or (parts[0] in _SECTIONS and len(parts) != 2):
            raise _unknown("--set", key)
        if parts[0] == "env_kwargs" and "env_kwargs" not in data:  # a file's table replaces the default one
            data["env_kwargs"] = dict(TrainConfig().env_kwargs)
        node = data
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = parse_value(text)
    return data


def load(path: str | Path | None, overrides: list[str] = ()) -> TrainConfig:
    """The config of TOML file ``path`` (None: the defaults) with ``overrides`` applied."""
    data = read_toml(path)
    return from_dict(apply_overrides(data, list(overrides)), "defaults" if path is None else str(path))


def read_toml(path: str | Path | None) -> dict:
    """The tables of config file ``path`` (None: {}); a clear ``ValueError`` if missing or not TOML."""
    if path is None:
        return {}
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"config file {str(path)!r} does not exist")
    with open(path, "rb") as fh:
        try:
            return tomllib.load(fh)
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"config file {str(path)!r} is not valid TOML: {err}") from None


def diff(a: dict, b: dict, prefix: str = "") -> list[str]:
    """The differences of two nested config dicts, one ``key: a -> b`` line each."""
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k, "<absent>"), b.get(k, "<absent>")
        if isinstance(va, dict) and isinstance(vb, dict):
            out += diff(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k}: {va!r} -> {vb!r}")
    return out


def help_text() -> str:
    """Every config key with its default and docstring (for ``--help``)."""
    lines = []
    for cls, prefix in ((TrainConfig, ""), (PPOConfig, "ppo."), (SACConfig, "sac.")):
        docs = field_docs(cls)
        default = cls()
        for f in dataclasses.fields(cls):
            if f.name in _SECTIONS:
                continue
            lines.append(f"  {prefix}{f.name} = {getattr(default, f.name)!r}\n      {docs.get(f.name, '')}")
    return "\n".join(lines)
