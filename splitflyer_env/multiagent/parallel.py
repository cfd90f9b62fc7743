"""The PettingZoo parallel env of one SplitFlyer arena (documented in :mod:`splitflyer_env.splitflyer_v0`)."""

from __future__ import annotations

import functools
import inspect
import math

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..envs.config import check_known, check_seed
from ..task.terms import T_REWARD, T_TERM, T_TRUNC
from . import _kernels as KN
from .core import TERM_FLAGS, TERM_FLOATS, MultiAgentTaskCore, agent_names, make_multiagent_config
from .tasks import task_env_kwargs

RENDER_MODES = ["human", "rgb_array"]
_INFO_KEYS = tuple(k for k, _ in TERM_FLOATS)
_FLAG_KEYS = tuple(k for k, _ in TERM_FLAGS)
_FLOAT_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


def _info_builder():
    """``info(mode, time, row)``: a step's info dict of one agent from its term row ``row`` (a list):
    ``mode``, ``time``, then the terms (floats) and flags (``row[slot] > 0.0``) of
    :data:`~.core.TERM_FLOATS` / :data:`~.core.TERM_FLAGS`, in that order. Built as one dict
    display from those tables (a step builds one per agent: this is several times faster than a
    loop over the keys)."""
    items = ["'mode': mode", "'time': time", *(f"{k!r}: row[{i}]" for k, i in TERM_FLOATS),
             *(f"{k!r}: row[{i}] > 0.0" for k, i in TERM_FLAGS)]
    return eval("lambda mode, time, row: {" + ", ".join(items) + "}")  # noqa: S307 - our own key tables only


_step_info = _info_builder()


def config_arg_names() -> list[str]:
    return [p for p in inspect.signature(make_multiagent_config).parameters] + ["render_mode"]


class SplitFlyerParallelEnv(ParallelEnv):
    """One arena of ``num_robots`` SplitFlyers, two module agents each (see :mod:`splitflyer_env.splitflyer_v0`)."""

    metadata = {"render_modes": RENDER_MODES, "name": "splitflyer_v0", "render_fps": 100, "is_parallelizable": True}

    def __init__(self, render_mode: str | None = None, task: str | None = None, **kwargs):
        check_known("keyword arguments", kwargs, config_arg_names())
        self.task = task
        kwargs = task_env_kwargs(task, kwargs)  # a benchmark task's arguments (multiagent.tasks), kwargs over them
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}")
        self.config = make_multiagent_config(**kwargs)
        self.render_mode = render_mode
        self._core = MultiAgentTaskCore(self.config, 1)
        self.possible_agents = agent_names(self.config.num_robots)
        self.agents: list[str] = []
        self._slot = {a: divmod(i, 2) for i, a in enumerate(self.possible_agents)}
        self._index = {a: i for i, a in enumerate(self.possible_agents)}  # row 2 r + k of the (R, 2, ...) arrays
        core = self._core
        self._obs_space = spaces.Box(-np.inf, np.inf, (core.obs_dim,), dtype=np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, (core.act_dim,), dtype=np.float32)
        self.np_random, self._np_random_seed = gymnasium.utils.seeding.np_random(None)
        self._renderer = None

    # ----------------------------------------------------------------- spaces (same object every call)
    @functools.cache  # noqa: B019 - one cache entry per agent name, PettingZoo's pattern
    def observation_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._obs_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._act_space

    def _check_agent(self, agent) -> None:
        if agent not in self._slot:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")

    @property
    def core(self) -> MultiAgentTaskCore:
        """The batched engine (one arena)."""
        return self._core

    @property
    def world(self):
        """The :class:`~splitflyer_env.world.SplitFlyerWorld` (true state, rigs, boards)."""
        return self._core.world

    # ----------------------------------------------------------------- API
    def reset(self, seed: int | None = None, options: dict | None = None):
        check_seed(seed)
        if seed is not None:
            self.np_random, self._np_random_seed = gymnasium.utils.seeding.np_random(seed)
        core = self._core
        core.reset_worlds([0], [self.np_random], options)
        core.sense()
        self.agents = list(self.possible_agents)
        obs = {a: core.obs[self._slot[a]].copy() for a in self.agents}
        infos = {a: self._info(a) for a in self.agents}
        if self.render_mode == "human":
            self.render()
        return obs, infos

    # ----------------------------------------------------------------- state save / restore
    def get_state(self):
        """An opaque, picklable snapshot of the whole env state (physics, boards, baselines,
        schedule, every random stream, the live agents); :meth:`set_state` restores it here or
        in another env built with the same arguments, and the steps that follow are bit for bit
        those that followed ``get_state()``."""
        from .._snapshot import capture_rng
        from ..envs.snapshot import EnvSnapshot

        env_state = {"np_random": capture_rng(self.np_random), "np_random_seed": self._np_random_seed,
                     "agents": list(self.agents)}
        return EnvSnapshot("multiagent", 1, self.config, env_state, self._core.get_state())

    def set_state(self, snapshot) -> None:
        from .._snapshot import restore_rng
        from ..envs.snapshot import check_fits

        check_fits(snapshot, "multiagent", 1, self.config)
        self._core.set_state(snapshot.core_state)
        s = snapshot.env_state
        self.np_random = restore_rng(self.np_random, s["np_random"])
        self._np_random_seed = s["np_random_seed"]
        self.agents = list(s["agents"])

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_renderer"] = None  # matplotlib figures are not copied; render() makes a new one
        return state

    def _mode(self, r: int) -> str:
        return "docked" if self._core.world.docked[r] else "split"

    def _info(self, agent: str, step: bool = False) -> dict:
        r, k = self._slot[agent]
        core = self._core
        info = {"mode": self._mode(r), "time": float(core.step_count[r // core.K] * core.dt)}
        if step:
            row = core.term_rows[r, k].tolist()
            for key, i in TERM_FLOATS:
                info[key] = row[i]
            for key, i in TERM_FLAGS:
                info[key] = row[i] > 0.0
        return info

    def _actions(self, actions) -> np.ndarray:
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        agents = self.agents
        if len(actions) != len(agents) or any(a not in actions for a in agents):
            missing = [a for a in agents if a not in actions]
            if missing:
                raise ValueError(f"actions missing for agent(s) {missing}; every live agent in env.agents needs one")
            extra = [a for a in actions if a not in agents]
            unknown = [a for a in extra if a not in self._slot]
            if unknown:
                raise ValueError(f"unknown agent(s) {unknown}; agents are {self.possible_agents}")
            raise ValueError(f"action given for agent(s) {extra} that are done (not in env.agents)")
        core = self._core
        shape = (core.act_dim,)
        u = np.zeros((core.R, 2, core.act_dim))
        rows = u.reshape(2 * core.R, core.act_dim)
        index = self._index
        for a, v in actions.items():
            # float32 / float64 arrays are cast exactly by the assignment (as np.asarray(v, float64) would)
            arr = v if type(v) is np.ndarray and v.dtype in _FLOAT_DTYPES else np.asarray(v, dtype=np.float64)
            if arr.shape != shape:
                return self._checked_actions(actions)  # raises, naming the first bad agent
            rows[index[a]] = arr
        if not KN.all_finite(u):
            return self._checked_actions(actions)
        return u

    def _checked_actions(self, actions) -> np.ndarray:
        """The actions agent by agent, raising ``ValueError`` at the first wrong shape or non-finite one."""
        core = self._core
        act_dim = core.act_dim
        u = np.zeros((core.R, 2, act_dim))
        slot = self._slot
        for a, v in actions.items():
            arr = v if type(v) is np.ndarray and v.dtype in _FLOAT_DTYPES else np.asarray(v, dtype=np.float64)
            if arr.shape != (act_dim,):
                raise ValueError(f"action of agent {a!r} must have shape ({act_dim},), got {arr.shape}")
            r, k = slot[a]
            row = u[r, k]
            row[:] = arr
            if not all(map(math.isfinite, row.tolist())):
                raise ValueError(f"action of agent {a!r} must be finite, got {np.asarray(v, dtype=np.float64).tolist()}")
        return u

    def step(self, actions):
        if not self.agents:
            raise RuntimeError("every agent is done: call reset() before step()")
        core = self._core
        core.act(self._actions(actions))
        core.evaluate()
        core.sense()
        R2 = 2 * core.R
        # every agent's term row (reward, terms, flags: core.reward / terminated / truncated are its columns)
        rows = core.term_rows.reshape(R2, -1).tolist()
        obs_rows = core.obs.reshape(R2, -1)
        # per robot its mode; the arena's task time (one arena: step_count[0])
        modes = ["docked" if d else "split" for d in core.world.docked.tolist()]
        time = float(core.step_count.tolist()[0] * core.dt)
        obs, rew, term, trunc, infos = {}, {}, {}, {}, {}
        ended = False
        for a in self.agents:
            i = self._index[a]
            row = rows[i]
            obs[a] = obs_rows[i].copy()
            rew[a] = row[T_REWARD]
            te = term[a] = row[T_TERM] > 0.0
            tr = trunc[a] = row[T_TRUNC] > 0.0
            ended = ended or te or tr
            infos[a] = _step_info(modes[i >> 1], time, row)
        if ended:
            self.agents = [a for a in self.agents if not (term[a] or trunc[a])]
        if self.render_mode == "human":
            self.render()
        return obs, rew, term, trunc, infos

    def state(self) -> np.ndarray:
        """Global state for centralised critics (float32): per robot, the docked flag, the
        quadcopter body's true state (13) and both module bodies' true states (2 x 13), true
        positions relative to each module's reference (2 x 3) and the time to the scheduled split."""
        return self._core.global_state().reshape(-1).astype(np.float32)

    @property
    def state_space(self) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, (self.config.num_robots * MultiAgentTaskCore.STATE_DIM,), dtype=np.float32)

    def render(self):
        from ..envs.render import render_frame
        from .render import ArenaRenderer

        return render_frame(self, ArenaRenderer)

    def close(self):
        from ..envs.render import close_renderer

        close_renderer(self)


__all__ = ["SplitFlyerParallelEnv", "RENDER_MODES", "config_arg_names"]
