"""Native vector envs: N worlds stepped by one batched call (``gymnasium.make_vec``'s entry point).

``gymnasium.make_vec("SplitFlyer/Bicopter-v0", num_envs=N)`` builds a :class:`BicopterVectorEnv`
running the same :class:`~splitflyer_env.envs.core.FlightTaskCore` as the single env, with N
worlds. It returns exactly what ``gymnasium.vector.SyncVectorEnv`` over N single envs returns
(observations, rewards, terminations, truncations and the masked ``info`` arrays), only faster:

* seeding: ``reset(seed=s)`` gives world i the seed ``s + i`` (a list gives one seed per world),
  so world i behaves exactly like a single env reset with ``seed=s + i``; ``reset()`` without a
  seed continues every world's generator, as a single env does;
* autoreset (``metadata["autoreset_mode"]``): ``NEXT_STEP`` (default, as Gymnasium's vector
  envs): the step after a world ended resets it, ignores its action and returns its initial
  observation with reward 0, ``terminated = truncated = False`` and the reset ``info``;
  ``SAME_STEP`` (``autoreset_mode="SameStep"``): an ended world is reset in the same step; its
  last observation and info are in ``info["final_obs"]`` / ``info["final_info"]`` (the sensor
  observation of its last tick; the reset worlds then take a second sensor sample for their
  first observation, exactly as a single env's ``reset`` would);
  ``DISABLED``: worlds are never reset by ``step``; ``reset(options={"reset_mask": mask})``
  resets only the masked worlds (as ``SyncVectorEnv``); stepping an ended world without
  resetting it continues its (finished) episode.

State save / restore: ``snap = venv.unwrapped.get_state()`` is an opaque, picklable snapshot of
all N worlds (physics, sensors and boards, baseline controller, references, the per-world
generators and noise / gust streams, counters, pending autoresets); ``set_state(snap)`` restores
it into this env or another built with the same arguments, ``num_envs`` and ``autoreset_mode``,
so the next steps (autoresets included) and resets are bit for bit those after ``get_state``;
anything else raises ``ValueError``. ``pickle`` / ``copy.deepcopy`` / ``cloudpickle`` copy the env
the same way (renderers are not copied). Worlds are independent: a world that goes non-finite is
frozen and terminated (``info["nonfinite"]``) and changes no other world.

The episode time limit (``episode_length`` / ``max_episode_steps``) is applied by the env
itself; ``make_vec`` adds no ``TimeLimit``. ``max_episode_steps=N`` means the same everywhere:
episodes end (truncated) at step N, in ``make_vec``, in the env classes and in
``gymnasium.make`` (whose ``TimeLimit(N)`` wrapper the env matches with its own limit, see
:func:`~splitflyer_env.envs.config.gym_make_time_limit`); give it or ``episode_length``, not both.

The first ``reset`` / ``step`` of a process compiles the batched kernels (one to two minutes for
the parallel builds used from 16 worlds on; cached on disk afterwards, see
:mod:`splitflyer_env._jit`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .._args import Arg
from . import _kernels as K
from .config import ARGS, check_known, check_options_type, check_seed, config_arg_names, make_config
from .core import FlightTaskCore
from .render import WorldRenderer
from .snapshot import EnvSnapshot, capture_rng, check_fits, restore_rng
from .state import VehicleState

_STEP_FLOAT_KEYS = (("reward_tracking", K.EV_TRACK), ("reward_effort", K.EV_EFFORT), ("reward_tilt", K.EV_TILT),
                    ("position_error", K.EV_POS_ERR))
_STEP_BOOL_KEYS = (("crashed", K.EV_CRASH), ("out_of_arena", K.EV_ARENA), ("flipped", K.EV_FLIP),
                   ("nonfinite", K.EV_NONFINITE))
# the compiled info pass writes the columns in these keys' order
assert tuple(c for _, c in _STEP_FLOAT_KEYS) == K.INFO_FLOAT_COLS
assert tuple(c for _, c in _STEP_BOOL_KEYS) == K.INFO_BOOL_COLS


_AUTORESET = Arg("autoreset_mode", "choice", choices=tuple(AutoresetMode) + tuple(m.value for m in AutoresetMode))


def _parse_autoreset(mode) -> AutoresetMode:
    return AutoresetMode(_AUTORESET.parse(mode))


class SplitFlyerVectorEnv(VectorEnv):
    """Base of the native vector envs (see the module docstring; single-env docs for the task)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100, "autoreset_mode": AutoresetMode.NEXT_STEP}
    vehicle = ""

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, autoreset_mode=AutoresetMode.NEXT_STEP,
                 **kwargs):
        check_known("keyword arguments", kwargs, config_arg_names(self.vehicle))
        ARGS["num_envs"].parse(num_envs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.autoreset_mode = _parse_autoreset(autoreset_mode)
        self.config = make_config(self.vehicle, **kwargs)
        self._core = FlightTaskCore(self.config, num_envs)
        core = self._core
        self.num_envs = core.N
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": self.config.rates.control_hz,
                         "autoreset_mode": self.autoreset_mode}
        self.single_action_space = spaces.Box(-1.0, 1.0, (core.act_dim,), dtype=np.float32)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (core.obs_dim,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._act_shape = (self.num_envs, core.act_dim)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._prev_done = np.zeros(self.num_envs, dtype=bool)
        self._state = VehicleState(core, None)
        self._renderers: list[WorldRenderer] | None = None
        self._has_reset = False

    # ----------------------------------------------------------------- attributes
    @property
    def params(self):
        """The nominal parameter dataclass shared by all worlds."""
        return self._core.params

    @property
    def episode_params(self) -> list:
        """Each world's parameters of its current episode (domain randomisation)."""
        return list(self._core.world_params)

    @property
    def state(self) -> VehicleState:
        """Read-only true state of all worlds, leading axis N (SI units)."""
        return self._state

    @property
    def core(self) -> FlightTaskCore:
        return self._core

    def world_rng(self, i: int) -> np.random.Generator:
        """World i's generator (what a single env's ``np_random`` is)."""
        if self._rngs[i] is None:
            self._rngs[i] = seeding.np_random(None)[0]
        return self._rngs[i]

    # ----------------------------------------------------------------- state save / restore
    def get_state(self) -> EnvSnapshot:
        """An opaque, picklable snapshot of the state of every world (see the module docstring)."""
        env_state = {"np_random": capture_rng(self._np_random), "np_random_seed": self._np_random_seed,
                     "has_reset": self._has_reset, "prev_done": self._prev_done.copy(),
                     "rngs": [capture_rng(g) for g in self._rngs], "autoreset_mode": self.autoreset_mode.value}
        return EnvSnapshot("vector", self.num_envs, self.config, env_state, self._core.get_state())

    def set_state(self, snapshot: EnvSnapshot) -> None:
        """Restore a :meth:`get_state` snapshot (of this env or one built with the same arguments,
        ``num_envs`` and ``autoreset_mode``); ``ValueError`` (nothing changed) otherwise."""
        check_fits(snapshot, "vector", self.num_envs, self.config, {"autoreset_mode": self.autoreset_mode.value})
        s = snapshot.env_state
        prev_done = np.array(s["prev_done"], dtype=bool)
        if prev_done.shape != (self.num_envs,) or len(s["rngs"]) != self.num_envs:
            raise ValueError(f"this snapshot does not hold {self.num_envs} worlds")
        self._core.set_state(snapshot.core_state)
        self._np_random = restore_rng(self._np_random, s["np_random"])
        self._np_random_seed = s["np_random_seed"]
        self._has_reset = bool(s["has_reset"])
        self._prev_done = prev_done
        self._rngs = [restore_rng(g, r) for g, r in zip(self._rngs, s["rngs"])]
        if self._renderers is not None:
            for r in self._renderers:
                r.restart()

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_renderers"] = None  # matplotlib figures are not copied; render() makes new ones
        return state

    # ----------------------------------------------------------------- gymnasium API
    def reset(self, *, seed=None, options: dict[str, Any] | None = None):
        n = self.num_envs
        check_seed(seed, n)
        options = check_options_type(options) or None
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (int, np.integer)):
            super().reset(seed=int(seed))
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
        for i, s in enumerate(seeds):
            if s is not None:
                self._rngs[i] = seeding.np_random(int(s))[0]
        core = self._core
        if options and "reset_mask" in options:
            options = dict(options)
            mask = options.pop("reset_mask")
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n,):
                raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({n},), got {mask!r}")
            if not mask.any():
                raise ValueError("options['reset_mask'] must select at least one world")
            if not self._has_reset and not mask.all():
                raise RuntimeError("the first reset() must reset every world (no reset_mask)")
            idx = np.flatnonzero(mask)
            core.reset_worlds(idx, [self.world_rng(int(i)) for i in idx], options or None)
            core.sense(idx)
            self._prev_done[idx] = False
            self._has_reset = True
            t = core.step_count * core.dt
            return core.obs.copy(), {"time": np.where(mask, t, 0.0), "_time": mask.copy()}
        core.reset_worlds(np.arange(n), [self.world_rng(i) for i in range(n)], options)
        core.sense()
        self._prev_done[:] = False
        self._has_reset = True
        return core.obs.copy(), {"time": np.zeros(n), "_time": np.ones(n, dtype=bool)}

    def step(self, actions):
        if not self._has_reset:
            raise RuntimeError("call reset() before step()")
        a = actions  # float32 / float64 as given (the action map reads either exactly)
        if type(a) is not np.ndarray or a.dtype.char not in "fd":
            a = np.asarray(actions, dtype=np.float64)
        if a.shape != self._act_shape:
            raise ValueError(f"actions must have shape {self._act_shape}, got {a.shape}")
        core = self._core
        core.act(a)
        final = None
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            # worlds that ended last step start again now (their action is ignored)
            reset_mask = self._prev_done
            if reset_mask.any():
                idx = np.flatnonzero(reset_mask)
                core.reset_worlds(idx, [self.world_rng(int(i)) for i in idx])
            core.evaluate_sense()
            ev = core.ev  # (nothing writes it before the infos are built)
            rewards, terminated, truncated = self._results(ev, reset_mask)
            self._prev_done = terminated | truncated
        elif self.autoreset_mode == AutoresetMode.DISABLED:
            # the user resets ended worlds with reset(options={"reset_mask": ...})
            core.evaluate_sense()
            ev = core.ev
            reset_mask = np.zeros(self.num_envs, dtype=bool)
            rewards, terminated, truncated = self._results(ev, reset_mask)
        else:  # SAME_STEP: evaluate and take the sensor sample, then reset the ended worlds
            # (one pass: no world resets between the two; the sample is the final observation of
            # ended worlds, and nothing after writes the evaluation rows)
            core.evaluate_sense()
            ev = core.ev
            rewards, terminated, truncated = self._results(ev, np.zeros(self.num_envs, dtype=bool))
            reset_mask = terminated | truncated
            if reset_mask.any():
                idx = np.flatnonzero(reset_mask)
                final = (core.obs[idx].copy(), core.step_count * core.dt)
                core.reset_worlds(idx, [self.world_rng(int(i)) for i in idx])
                core.sense(idx)  # and a second sample of the reset worlds: their first observation
        infos = self._step_infos(ev, ~reset_mask)
        if final is not None:
            fobs = np.full(self.num_envs, None, dtype=object)
            for j, i in enumerate(np.flatnonzero(reset_mask)):
                fobs[i] = final[0][j]
            infos["final_obs"] = fobs
            infos["_final_obs"] = reset_mask.copy()
            infos["final_info"] = self._step_infos(ev, reset_mask, time=final[1], time_mask=reset_mask)
            infos["_final_info"] = reset_mask.copy()
        return core.obs.copy(), rewards, terminated, truncated, infos

    def _results(self, ev: np.ndarray, reset_mask: np.ndarray):
        """(rewards, terminated, truncated) of a step from ``ev``, 0 / False for ``reset_mask``."""
        n = self.num_envs
        rewards, terminated, truncated = np.empty(n), np.empty(n, dtype=bool), np.empty(n, dtype=bool)
        K.step_results(ev, reset_mask, rewards, terminated, truncated)
        return rewards, terminated, truncated

    def _step_infos(self, ev: np.ndarray, mask: np.ndarray, time=None, time_mask=None) -> dict[str, Any]:
        """Masked info arrays as ``SyncVectorEnv`` builds them from the single envs' infos (a key
        is present when at least one world has it), built in one compiled pass (each value a row
        of one new block per step)."""
        n = self.num_envs
        t = self._core.step_count * self._core.dt if time is None else time
        tm = np.ones(n, dtype=bool) if time_mask is None else time_mask
        floats, bools = np.empty((5, n)), np.empty((4, n), dtype=bool)
        any_step = K.info_rows(ev, mask, t, tm, floats, bools)
        infos: dict[str, Any] = {}
        if any_step:
            for k, (key, _) in enumerate(_STEP_FLOAT_KEYS):
                infos[key] = floats[k]
                infos["_" + key] = mask.copy()
        infos["time"] = floats[4]
        infos["_time"] = tm.copy()
        if any_step:
            for k, (key, _) in enumerate(_STEP_BOOL_KEYS):
                infos[key] = bools[k]
                infos["_" + key] = mask.copy()
        return infos

    def render(self):
        if self.render_mode is None:
            return None
        if self._renderers is None:
            size, fps = self.config.render_size, self.metadata["render_fps"]
            self._renderers = [WorldRenderer(self._core, i, size, fps) for i in range(self.num_envs)]
        return tuple(r.render() for r in self._renderers)

    def close_extras(self, **kwargs):
        if self._renderers is not None:
            for r in self._renderers:
                r.close()
            self._renderers = None


class BicopterVectorEnv(SplitFlyerVectorEnv):
    """N worlds of ``SplitFlyer/Bicopter-v0`` in one batch (arguments as :class:`BicopterEnv`)."""

    vehicle = "bicopter"

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, module: str = "cw", **kwargs):
        super().__init__(num_envs=num_envs, render_mode=render_mode, module=module, **kwargs)


class QuadcopterVectorEnv(SplitFlyerVectorEnv):
    """N worlds of ``SplitFlyer/Quadcopter-v0`` in one batch (arguments as :class:`QuadcopterEnv`)."""

    vehicle = "quadcopter"
