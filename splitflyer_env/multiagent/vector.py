"""Batched training interface of the multi-agent env: W arenas x A agents on one engine, and an
adapter presenting every (arena, agent) slot to stable-baselines3 as one ``VecEnv``.

:class:`SplitFlyerMultiAgentVectorEnv` steps W arenas of :mod:`splitflyer_env.splitflyer_v0`
with one batched call. Arrays are (W, A, ...) with A = 2 K agents in ``possible_agents`` order.

* seeding: ``reset(seed=s)`` gives arena w the seed ``s + w`` (a list: one per arena), so arena w
  behaves exactly as ``splitflyer_v0.parallel_env(...)`` reset with ``seed=s + w``;
* autoreset: same step. ``reset_when="all_done"`` (default) resets an arena once all its agents
  are done (as the parallel env, whose agents leave one by one); ``"any_done"`` resets it as soon
  as one agent is done, the other agents being *truncated* there (their episode was cut short,
  not ended by their MDP). Agents already done in a still-running arena get observation 0 and
  reward 0, and their actions are ignored. ``infos["final_obs"]`` (W, A, obs_dim) holds the last
  observation of the arenas reset in this step (``infos["reset"]`` (W,) bool), and, when any
  reset, ``infos["final_state"]`` their global state before it (``core.global_state()`` rows);
* ``state()``: (W, K STATE_DIM) the global state of every arena (the parallel env's ``state()``).

:class:`SplitFlyerMultiAgentSB3VecEnv` flattens the slots (parameter sharing: one policy for
every agent) and runs the arenas with ``reset_when="any_done"``, so every slot's episode ends
with a correct ``terminal_observation`` and ``TimeLimit.truncated`` (True for the time limit and
for partners cut short by another agent's termination: SB3 bootstraps those), and never
produces the "dead agent" transitions of SuperSuit's black-death path. Episode statistics
(``info["episode"]``, as SB3's ``Monitor``) are reported per slot.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from ..envs.config import check_known, check_seed
from . import _kernels as KN
from .core import MA_ARGS, TERM_FLAGS, TERM_FLOATS, MultiAgentTaskCore, agent_names, make_multiagent_config
from .parallel import _FLAG_KEYS, _INFO_KEYS, config_arg_names
from .tasks import task_env_kwargs

RESET_WHEN = ("all_done", "any_done")
_FLOAT_SLOTS = [i for _, i in TERM_FLOATS]  # the term-row slots of the infos' terms and flags
_FLAG_SLOTS = [i for _, i in TERM_FLAGS]


def _all_agents(x: np.ndarray) -> np.ndarray:
    """(W,) every agent's flag of ``x`` (W, A) set: column by column (``x.all(axis=1)`` over a
    short axis is ten times slower)."""
    out = x[:, 0].copy()
    for j in range(1, x.shape[1]):
        out &= x[:, j]
    return out


def _any_agent(x: np.ndarray) -> np.ndarray:
    """(W,) any agent's flag of ``x`` (W, A) set (as :func:`_all_agents`)."""
    out = x[:, 0].copy()
    for j in range(1, x.shape[1]):
        out |= x[:, j]
    return out


class SplitFlyerMultiAgentVectorEnv:
    """W arenas of the multi-agent SplitFlyer env stepped together (see the module docstring)."""

    render_mode = None  # the batched arenas do not render (one arena's PettingZoo env does)

    def __init__(self, num_envs: int = 1, reset_when: str = "all_done", task: str | None = None, **kwargs):
        check_known("keyword arguments", kwargs, [a for a in config_arg_names() if a != "render_mode"])
        self.task = task
        kwargs = task_env_kwargs(task, kwargs)  # a benchmark task's arguments (multiagent.tasks), kwargs over them
        MA_ARGS["num_envs"].parse(num_envs)
        MA_ARGS["reset_when"].parse(reset_when)
        self.reset_when = reset_when
        self.config = make_multiagent_config(**kwargs)
        self.core = MultiAgentTaskCore(self.config, num_envs)
        self.num_envs = self.core.W
        self.possible_agents = agent_names(self.config.num_robots)
        self.num_agents = len(self.possible_agents)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (self.core.obs_dim,), dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (self.core.act_dim,), dtype=np.float32)
        self._rngs = [gymnasium.utils.seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._has_reset = False

    def _view(self, arr: np.ndarray) -> np.ndarray:
        """(R, 2, ...) robot-major arrays -> (W, A, ...)."""
        return arr.reshape(self.num_envs, self.num_agents, *arr.shape[2:])

    def reset(self, seed=None, options: dict | None = None):
        W = self.num_envs
        check_seed(seed, W)
        if seed is not None:
            seeds = [int(seed) + w for w in range(W)] if np.isscalar(seed) else list(seed)
            if any(s is None for s in seeds):
                raise ValueError(f"seed must be an int or a list of {W} int seeds, got {seed!r}")
            self._rngs = [gymnasium.utils.seeding.np_random(s)[0] for s in seeds]
        self.core.reset_worlds(np.arange(W), self._rngs, options)
        self.core.sense()
        self._has_reset = True
        self._ret = np.zeros((W, self.num_agents))
        return self._view(self.core.obs).copy(), {"mode": self._modes()}

    def _modes(self) -> np.ndarray:
        return np.repeat(~self.core.world.docked, 2).reshape(self.num_envs, self.num_agents)

    def step(self, actions):
        if not self._has_reset:
            raise RuntimeError("call reset() before step()")
        core = self.core
        a = np.asarray(actions, dtype=np.float64)
        want = (self.num_envs, self.num_agents, core.act_dim)
        if a.shape != want:
            raise ValueError(f"actions must have shape {want}, got {a.shape}")
        a = np.ascontiguousarray(a)
        if not KN.all_finite(a):
            w, i, _ = np.argwhere(~np.isfinite(a))[0]
            raise ValueError(f"action of agent {self.possible_agents[i]!r} in arena {w} must be finite")
        core.act(a.reshape(core.R, 2, core.act_dim))
        core.evaluate()
        term = self._view(core.terminated).copy()
        trunc = self._view(core.truncated).copy()
        done = self._view(core.done)
        if self.reset_when == "any_done":
            ended = _any_agent(term | trunc)
            cut = ended[:, None] & ~done & ~term & ~trunc
            trunc |= cut
            core.done.reshape(self.num_envs, self.num_agents)[cut] = True
            core.truncated.reshape(self.num_envs, self.num_agents)[cut] = True
            finished = ended
        else:
            finished = _all_agents(done)
        core.sense()
        rew = self._view(core.reward).astype(np.float32)
        # the terms and flags of the term rows (core.terms), one (W, A) array each, in two passes
        tm = core.term_rows.reshape(-1, core.term_rows.shape[-1]).T
        shape = (-1, self.num_envs, self.num_agents)
        floats = tm[_FLOAT_SLOTS].reshape(shape)
        flags = (tm[_FLAG_SLOTS] > 0.0).reshape(shape)
        infos: dict[str, Any] = dict(zip(_INFO_KEYS, floats))
        infos.update(zip(_FLAG_KEYS, flags))
        infos["mode"] = self._modes()
        infos["reset"] = finished
        infos["final_obs"] = np.zeros((self.num_envs, self.num_agents, core.obs_dim), dtype=np.float32)
        if finished.any():
            # the last observation of every agent of a finished arena: the sense() above (agents that
            # ended earlier have 0), then the reset arenas take their first observation
            infos["final_obs"][finished] = self._view(core.obs)[finished]
            infos["final_state"] = core.global_state()  # (W, K STATE_DIM), rows of the finished arenas before their reset
            ws = np.flatnonzero(finished)
            core.reset_worlds(ws, [self._rngs[w] for w in ws])
            core.sense(ws)
        obs = self._view(core.obs).copy()
        return obs, rew, term, trunc, infos

    def state(self) -> np.ndarray:
        """(W, K STATE_DIM) float32 global state of every arena (centralised critics)."""
        return self.core.global_state().astype(np.float32)

    def close(self) -> None:
        pass


def _sb3():
    try:
        from stable_baselines3.common.vec_env.base_vec_env import VecEnv
    except ImportError as err:  # pragma: no cover - exercised without the train extra
        raise ImportError("the SB3 adapter needs stable-baselines3: pip install 'splitflyer-env[train]'") from err
    return VecEnv


def make_sb3_multiagent_vec_env(num_envs: int = 8, seed: int | None = None, central_state: bool = False, **kwargs):
    """All (arena, agent) slots of ``num_envs`` arenas as one SB3 ``VecEnv`` (parameter sharing).

    ``kwargs``: the multi-agent env's arguments. ``seed``: arena w gets ``seed + w`` at the first
    ``reset()``. ``central_state=True``: each slot's observation is its agent's observation, then
    its arena's global state (``state()``, K STATE_DIM) and a one-hot of the agent's index in the
    arena (A): what a centralised critic reads (:class:`train.mappo.CentralCriticPolicy`'s actor
    reads only the first ``obs_dim`` entries, the agent's own); terminal observations carry the
    state before the arena's reset.
    """
    MA_ARGS["num_envs"].parse(num_envs)
    check_seed(seed)
    if not isinstance(central_state, (bool, np.bool_)):
        raise ValueError(f"central_state must be a bool, got {central_state!r}")
    VecEnv = _sb3()

    class SplitFlyerMultiAgentSB3VecEnv(VecEnv):
        """SB3 view of :class:`SplitFlyerMultiAgentVectorEnv` (see the module docstring)."""

        def __init__(self, venv: SplitFlyerMultiAgentVectorEnv):
            self.venv = venv
            self._actions = None
            n = venv.num_envs * venv.num_agents
            self.local_dim = venv.core.obs_dim  # each slot's own observation: the first local_dim entries
            obs_space = venv.single_observation_space
            if central_state:
                A = venv.num_agents
                dim = self.local_dim + venv.core.K * venv.core.STATE_DIM + A
                obs_space = spaces.Box(-np.inf, np.inf, (dim,), dtype=np.float32)
                self._onehot = np.tile(np.eye(A, dtype=np.float32), (venv.num_envs, 1))  # (n, A)
            super().__init__(n, obs_space, venv.single_action_space)
            self._ep_ret = np.zeros(n)
            self._ep_len = np.zeros(n, dtype=np.int64)
            self._t0 = time.time()

        def reset(self):
            seeds = self._seeds
            seed = None if all(s is None for s in seeds) else int(seeds[0])
            obs, _ = self.venv.reset(seed=seed, options=self._options[0] or None)
            self._reset_seeds()
            self._reset_options()
            self._ep_ret[:] = 0.0
            self._ep_len[:] = 0
            self.reset_infos = [{} for _ in range(self.num_envs)]
            return self._augment(obs, self.venv.state() if central_state else None)

        def _augment(self, obs, state):
            """(W, A, obs_dim) observations -> (n, dim) slots (with the arena state and agent one-hot)."""
            n = self.num_envs
            obs = obs.reshape(n, -1)
            if not central_state:
                return obs
            st = np.repeat(np.asarray(state, dtype=np.float32), self.venv.num_agents, axis=0)
            return np.concatenate([obs, st, self._onehot], axis=1)

        def step_async(self, actions):
            self._actions = np.asarray(actions).reshape(self.venv.num_envs, self.venv.num_agents, -1)

        def step_wait(self):
            obs, rew, term, trunc, info = self.venv.step(self._actions)
            n = self.num_envs
            rew = rew.reshape(n)
            term, trunc = term.reshape(n), trunc.reshape(n)
            dones = term | trunc
            self._ep_ret += rew
            self._ep_len += 1
            final = (self._augment(info["final_obs"], info["final_state"]) if central_state and "final_state" in info
                     else info["final_obs"].reshape(n, -1))
            pos_err = info["position_error"].reshape(n)
            infos = []
            for i in range(n):
                d = {"position_error": float(pos_err[i])}
                if dones[i]:
                    d["terminal_observation"] = final[i]
                    d["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                    d["episode"] = {"r": float(self._ep_ret[i]), "l": int(self._ep_len[i]),
                                    "t": round(time.time() - self._t0, 6)}
                    self._ep_ret[i] = 0.0
                    self._ep_len[i] = 0
                infos.append(d)
            obs = self._augment(obs, self.venv.state() if central_state else None)
            return obs, rew.astype(np.float32), dones, infos

        def close(self):
            self.venv.close()

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

        def set_attr(self, attr_name, value, indices=None):
            raise AttributeError("the slots of a batched env share their attributes; set them on .venv")

        def env_method(self, method_name, *args, indices=None, **kwargs):
            out = getattr(self.venv, method_name)(*args, **kwargs)
            return [out for _ in self._get_indices(indices)]

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False for _ in self._get_indices(indices)]

    venv = SplitFlyerMultiAgentVectorEnv(num_envs, reset_when="any_done", **kwargs)
    out = SplitFlyerMultiAgentSB3VecEnv(venv)
    if seed is not None:
        out.seed(seed)
    return out


__all__ = ["SplitFlyerMultiAgentVectorEnv", "make_sb3_multiagent_vec_env", "RESET_WHEN"]
