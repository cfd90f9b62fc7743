"""stable-baselines3 adapter: the native batched env as an SB3 ``VecEnv`` (no subprocesses).

SB3 does not accept Gymnasium vector envs. :class:`SplitFlyerSB3VecEnv` drives one
:class:`~splitflyer_env.envs.vector.SplitFlyerVectorEnv` in ``SAME_STEP`` autoreset mode and
speaks SB3's protocol:

* ``reset()`` takes no arguments; seeds set with ``seed(s)`` (world i gets ``s + i``, as SB3's own
  vec envs do) and options set with ``set_options`` apply at the next ``reset()``;
* ``step_wait()`` returns ``(obs, rewards float32, dones, infos)`` with ``infos`` a list of dicts;
  an ended world is reset in the same step, its last observation in
  ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]`` set when it ended by
  the time limit only, and the episode's return / length / wall time in ``infos[i]["episode"]``
  (what SB3's ``Monitor`` reports: ``ep_rew_mean`` in the logs, ``evaluate_policy`` without a warning). (The terminal observation is the sensor observation of the world's last
  tick, see :mod:`splitflyer_env.envs.vector`.)

Example::

    from stable_baselines3 import PPO
    from splitflyer_env.vec_sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env("SplitFlyer/Bicopter-v0", num_envs=16, seed=0)
    PPO("MlpPolicy", venv).learn(100_000)
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn
except ImportError as err:  # the optional `train` extra
    raise ImportError(
        "splitflyer_env.vec_sb3 needs stable-baselines3 (the `train` extra): install torch==2.13.0 (CPU) first, "
        "then pip install 'splitflyer-env[train]' (see the README)"
    ) from err

from .envs.vector import _STEP_BOOL_KEYS, _STEP_FLOAT_KEYS, SplitFlyerVectorEnv

_INFO_KEYS = tuple(k for k, _ in _STEP_FLOAT_KEYS) + ("time",) + tuple(k for k, _ in _STEP_BOOL_KEYS)


def _info_dicts(rows) -> list[dict[str, Any]]:
    """One info dict per world from the rows of the step's info columns (in ``_INFO_KEYS`` order),
    written as a dict display: half the cost of ``dict(zip(_INFO_KEYS, row))`` (58 against 114 us
    at 128 worlds, every training rollout step)."""
    return [{"reward_tracking": a, "reward_effort": b, "reward_tilt": c, "position_error": d, "time": t,
             "crashed": e, "out_of_arena": f, "flipped": g, "nonfinite": h} for a, b, c, d, t, e, f, g, h in rows]


# the display's keys are the columns', in order: column k lands under _INFO_KEYS[k]
assert list(_info_dicts([range(len(_INFO_KEYS))])[0].items()) == list(zip(_INFO_KEYS, range(len(_INFO_KEYS))))


class SplitFlyerSB3VecEnv(VecEnv):
    """An SB3 ``VecEnv`` over a native SplitFlyer vector env (see the module docstring)."""

    def __init__(self, venv: SplitFlyerVectorEnv):
        if not isinstance(venv, SplitFlyerVectorEnv):
            raise ValueError(f"venv must be a SplitFlyerVectorEnv (gymnasium.make_vec(...).unwrapped), got {venv!r}")
        if venv.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError("the SB3 adapter needs autoreset_mode=SAME_STEP (make_sb3_vec_env sets it)")
        self.venv = venv
        self._actions: np.ndarray | None = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        # episode statistics as SB3's Monitor reports them (ep_rew_mean, ep_len_mean; evaluate_policy)
        self._ep_ret = np.zeros(self.num_envs)
        self._ep_len = np.zeros(self.num_envs, dtype=np.int64)
        self._t0 = time.time()

    # ----------------------------------------------------------------- VecEnv API
    def reset(self):
        seeds = self._seeds
        if all(s is None for s in seeds):
            seed = None
        else:
            seed = [None if s is None else int(s) for s in seeds]
        obs, info = self.venv.reset(seed=seed, options=self._merged_options())
        self.reset_infos = [{"time": 0.0} for _ in range(self.num_envs)]
        self._ep_ret[:] = 0.0
        self._ep_len[:] = 0
        self._reset_seeds()
        self._reset_options()
        return obs

    def _merged_options(self) -> dict[str, Any] | None:
        opts = self._options
        if all(not o for o in opts):
            return None
        keys = set(opts[0])
        if any(set(o) != keys for o in opts):
            raise ValueError("set_options: every world must get the same option names")
        merged = {}
        for k in keys:
            vals = [o[k] for o in opts]
            if k == "start":
                if len(set(vals)) != 1:
                    raise ValueError("set_options: 'start' must be the same for every world")
                merged[k] = vals[0]
            else:
                merged[k] = np.stack([np.asarray(v, dtype=float) for v in vals])
        return merged

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        self._actions = None
        dones = terminated | truncated
        self._ep_ret += rewards
        self._ep_len += 1
        cols = [info.get(k) for k in _INFO_KEYS]  # absent when every world ended this step
        # each column to Python values once (tolist: the values .item() gives, one call per key)
        infos: list[dict[str, Any]] = ([None] * self.num_envs if cols[0] is None else
                                       _info_dicts(zip(*[c.tolist() for c in cols])))
        final = info.get("final_info")
        for i in np.flatnonzero(dones).tolist():
            d = {k: final[k][i].item() for k in _INFO_KEYS}
            d["terminal_observation"] = info["final_obs"][i]
            d["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            d["episode"] = {"r": float(self._ep_ret[i]), "l": int(self._ep_len[i]),
                            "t": round(time.time() - self._t0, 6)}
            self._ep_ret[i] = 0.0
            self._ep_len[i] = 0
            infos[i] = d
            self.reset_infos[i] = {"time": 0.0}
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.venv.render_mode != "rgb_array":
            return [None] * self.num_envs
        return list(self.venv.render())

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError("the worlds of a batched env share their attributes; set them on .venv")

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        out = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [out for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def make_sb3_vec_env(env_id: str = "SplitFlyer/Bicopter-v0", num_envs: int = 8, seed: int | None = None,
                     groups: Sequence[dict] | None = None, **kwargs) -> VecEnv:
    """``gymnasium.make_vec(env_id, num_envs, autoreset_mode=SAME_STEP, **kwargs)`` wrapped for SB3.

    ``seed`` (optional) is used at the first ``reset()`` (world i: ``seed + i``).
    ``groups`` (optional): a list of env-argument dicts laid over ``kwargs``, one per group of
    worlds; the ``num_envs`` worlds are split between them in order, as evenly as they go (the
    first ``num_envs % len(groups)`` groups get one more), into a :class:`ConcatSB3VecEnv`. E.g.
    ``groups=[{"physics": "report"}, {"physics": "full"}]`` trains on both physics models at once.
    """
    from . import register_envs
    from ._args import Arg
    from .envs.config import ARGS, check_seed
    from .envs.registration import ENV_IDS

    ids = ENV_IDS + tuple(f"splitflyer_env:{i}" for i in ENV_IDS)
    Arg("env_id", "choice", choices=ids, reason="the SplitFlyer envs; the multi-agent env has "
        "splitflyer_env.multiagent.vector.make_sb3_multiagent_vec_env").parse(env_id)
    ARGS["num_envs"].parse(num_envs)
    check_seed(seed)
    if "autoreset_mode" in kwargs or "vectorization_mode" in kwargs:
        raise ValueError("make_sb3_vec_env sets autoreset_mode=SAME_STEP and vectorization_mode='vector_entry_point' "
                         "itself (SB3's protocol); do not pass them")
    if groups is not None:
        if isinstance(groups, dict) or not all(isinstance(g, dict) for g in groups) or not groups:
            raise ValueError(f"groups must be a non-empty list of env-argument dicts, got {groups!r}")
        if num_envs < len(groups):
            raise ValueError(f"num_envs={num_envs} is fewer than the {len(groups)} groups: each group needs a world")
        q, r = divmod(int(num_envs), len(groups))
        sizes = [q + (k < r) for k in range(len(groups))]
        out = ConcatSB3VecEnv([make_sb3_vec_env(env_id, n, None, **{**kwargs, **g}) for n, g in zip(sizes, groups)])
    else:
        register_envs()
        venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                            autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
        out = SplitFlyerSB3VecEnv(venv.unwrapped)
    if seed is not None:
        out.seed(seed)
    return out


class ConcatSB3VecEnv(VecEnv):
    """Several SB3 ``VecEnv`` s of one observation and action space as one (no copies of the worlds):
    world i of the whole is world i - offset of the part holding it, in order. The training env of
    a mixed distribution, e.g. both physics models in one batch (:func:`make_sb3_vec_env` ``groups``).
    Seeds and options set on the whole reach each part's worlds at the next ``reset()``."""

    def __init__(self, parts: Sequence[VecEnv]):
        parts = list(parts)
        if not parts:
            raise ValueError("ConcatSB3VecEnv needs at least one vec env")
        for k, part in enumerate(parts):
            if part.observation_space != parts[0].observation_space or part.action_space != parts[0].action_space:
                raise ValueError(f"part {k} has observation / action spaces {part.observation_space} / "
                                 f"{part.action_space}, part 0 {parts[0].observation_space} / {parts[0].action_space}: "
                                 "the parts of one vec env must share them")
        self.parts = parts
        self._bounds = np.cumsum([0] + [p.num_envs for p in parts])
        self._actions: np.ndarray | None = None
        super().__init__(int(self._bounds[-1]), parts[0].observation_space, parts[0].action_space)

    def _slices(self):
        return [(part, slice(int(a), int(b))) for part, a, b in zip(self.parts, self._bounds[:-1], self._bounds[1:])]

    def reset(self):
        obs = []
        for part, sl in self._slices():
            part._seeds, part._options = self._seeds[sl], self._options[sl]  # SB3's VecEnv fields, consumed by reset()
            obs.append(part.reset())
        self.reset_infos = [d for part in self.parts for d in part.reset_infos]
        self._reset_seeds()
        self._reset_options()
        return np.concatenate(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)
        for part, sl in self._slices():
            part.step_async(self._actions[sl])

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        self._actions = None
        outs = [part.step_wait() for part in self.parts]
        self.reset_infos = [d for part in self.parts for d in part.reset_infos]
        return (np.concatenate([o[0] for o in outs]), np.concatenate([o[1] for o in outs]),
                np.concatenate([o[2] for o in outs]), [d for o in outs for d in o[3]])

    def close(self) -> None:
        for part in self.parts:
            part.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [im for part in self.parts for im in part.get_images()]

    def _per_world(self, fn, indices: VecEnvIndices) -> list[Any]:
        values = [v for part in self.parts for v in fn(part)]
        return [values[i] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._per_world(lambda part: part.get_attr(attr_name), indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError("the worlds of a batched env share their attributes; set them on .parts[k]")

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return self._per_world(lambda part: part.env_method(method_name, *method_args, **method_kwargs), indices)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._per_world(lambda part: part.env_is_wrapped(wrapper_class), indices)


__all__ = ["ConcatSB3VecEnv", "SplitFlyerSB3VecEnv", "make_sb3_vec_env"]
