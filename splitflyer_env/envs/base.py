"""The single-world Gymnasium env shared by ``SplitFlyer/Bicopter-v0`` and ``SplitFlyer/Quadcopter-v0``.

A thin shell over :class:`~splitflyer_env.envs.core.FlightTaskCore` with one world; the vector env
runs the same core with N worlds, so the two cannot drift apart.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _kernels as K
from .config import ARGS, check_known, check_seed, config_arg_names, gym_make_time_limit, make_config
from .core import FlightTaskCore
from .render import WorldRenderer, close_renderer, render_frame
from .snapshot import EnvSnapshot, capture_rng, check_fits, restore_rng
from .state import VehicleState

RENDER_MODES = ["human", "rgb_array"]


# the ev columns as plain module constants (one global look-up each in the per-step info)
_TRACK, _EFFORT, _TILT, _POS_ERR, _TIME = K.EV_TRACK, K.EV_EFFORT, K.EV_TILT, K.EV_POS_ERR, K.EV_TIME
_CRASH, _ARENA, _FLIP, _NONFINITE = K.EV_CRASH, K.EV_ARENA, K.EV_FLIP, K.EV_NONFINITE
# SplitFlyerEnv.step unpacks an ev row in this order
assert (K.EV_REWARD, K.EV_TRACK, K.EV_EFFORT, K.EV_TILT, K.EV_POS_ERR, K.EV_CRASH, K.EV_ARENA, K.EV_FLIP,
        K.EV_NONFINITE, K.EV_TERM, K.EV_TRUNC, K.EV_TIME) == (0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11, 12)


def step_info(ev: list) -> dict[str, Any]:
    """The per-step ``info`` of one world from its row of ``core.ev`` (a list); the single env's
    step builds the same dict inline from the unpacked row."""
    return {
        "reward_tracking": ev[_TRACK],
        "reward_effort": ev[_EFFORT],
        "reward_tilt": ev[_TILT],
        "position_error": ev[_POS_ERR],
        "time": ev[_TIME],
        "crashed": ev[_CRASH] > 0.0,
        "out_of_arena": ev[_ARENA] > 0.0,
        "flipped": ev[_FLIP] > 0.0,
        "nonfinite": ev[_NONFINITE] > 0.0,
    }


class SplitFlyerEnv(gym.Env):
    """Base class of the single-world envs (see :class:`BicopterEnv`, :class:`QuadcopterEnv`).

    State save / restore (:mod:`splitflyer_env.envs.snapshot`): ``snap = env.unwrapped.get_state()``
    is an opaque, picklable :class:`EnvSnapshot` of everything that evolves (physics, sensors and
    boards, baseline controller, reference, every random stream, counters);
    ``env.unwrapped.set_state(snap)`` puts this env, or another one built with the same arguments,
    back there, so that the next steps and resets equal those after ``get_state`` bit for bit.
    A snapshot of another vehicle, action type, argument or env kind raises ``ValueError``.
    ``pickle``, ``copy.deepcopy`` and ``cloudpickle`` copy the env the same way (the renderer is
    not copied: the copy opens its own at its first ``render()``).
    """

    metadata = {"render_modes": RENDER_MODES, "render_fps": 100}
    vehicle = ""

    def __init__(self, render_mode: str | None = None, **kwargs):
        check_known("keyword arguments", kwargs, config_arg_names(self.vehicle))
        ARGS["render_mode"].parse(render_mode)
        limit = gym_make_time_limit()
        if limit is not None:
            # gymnasium.make(id, max_episode_steps=N) keeps N for its TimeLimit wrapper; the env takes
            # the same limit as its own, so that N means what it means in make_vec and the env itself
            if kwargs.get("max_episode_steps") is None and kwargs.get("episode_length") is not None:
                raise ValueError("give episode_length (s) or max_episode_steps, not both "
                                 f"(gymnasium.make got max_episode_steps={limit})")
            kwargs["max_episode_steps"] = limit
        self.config = make_config(self.vehicle, **kwargs)
        self.render_mode = render_mode
        self._core = FlightTaskCore(self.config, 1)
        core = self._core
        self.metadata = {**type(self).metadata, "render_fps": self.config.rates.control_hz}
        self.action_space = spaces.Box(-1.0, 1.0, (core.act_dim,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (core.obs_dim,), dtype=np.float32)
        self._act_shape = (core.act_dim,)
        self._state = VehicleState(core, 0)
        self._renderer: WorldRenderer | None = None
        self._has_reset = False
        self._views()

    def _views(self) -> None:
        # world 0's rows of the core's observation and evaluation (views: the core's arrays are
        # written in place, never rebound; rebuilt, not copied, with the env)
        self._obs0, self._ev0 = self._core.obs[0], self._core.ev[0]

    # ----------------------------------------------------------------- public attributes
    @property
    def params(self):
        """The nominal parameter dataclass (:class:`BicopterParams` or :class:`QuadParams`)."""
        return self._core.params

    @property
    def episode_params(self):
        """This episode's parameters (differ from ``params`` under domain randomisation)."""
        return self._core.world_params[0]

    @property
    def state(self) -> VehicleState:
        """Read-only true state: ``position``, ``velocity``, ``quaternion`` (w, x, y, z), ``body_rates``."""
        return self._state

    @property
    def core(self) -> FlightTaskCore:
        """The batched engine (one world); its ``rig`` exposes the simulator and sensors."""
        return self._core

    # ----------------------------------------------------------------- state save / restore
    def get_state(self) -> EnvSnapshot:
        """An opaque, picklable snapshot of the whole env state (see the class docstring)."""
        env_state = {"np_random": capture_rng(self._np_random), "np_random_seed": self._np_random_seed,
                     "has_reset": self._has_reset}
        return EnvSnapshot("single", 1, self.config, env_state, self._core.get_state())

    def set_state(self, snapshot: EnvSnapshot) -> None:
        """Restore a :meth:`get_state` snapshot (of this env or one built with the same arguments).

        Raises ``ValueError`` (and changes nothing) if the snapshot is of another kind of env.
        """
        check_fits(snapshot, "single", 1, self.config)
        self._core.set_state(snapshot.core_state)
        s = snapshot.env_state
        self._np_random = restore_rng(self._np_random, s["np_random"])
        self._np_random_seed = s["np_random_seed"]
        self._has_reset = bool(s["has_reset"])
        if self._renderer is not None:
            self._renderer.restart()

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_renderer"] = None  # matplotlib figures are not copied; render() makes a new one
        del state["_obs0"], state["_ev0"]  # a pickled view would be a copy, no longer the core's row
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._views()

    # ----------------------------------------------------------------- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        check_seed(seed)
        super().reset(seed=seed)
        core = self._core
        core.reset_worlds([0], [self.np_random], options)
        core.sense()
        self._has_reset = True
        if self.render_mode == "human":
            self.render()
        return core.obs[0].copy(), {"time": 0.0}

    def step(self, action):
        if not self._has_reset:
            raise RuntimeError("call reset() before step()")
        a = action if type(action) is np.ndarray else np.asarray(action, dtype=np.float64)
        if a.shape != self._act_shape:
            raise ValueError(f"action must have shape {self._act_shape}, got {a.shape}")
        self._core.act_evaluate_sense(a)
        # world 0's ev row unpacked in its column order (checked at import), the info built from it
        (reward, track, effort, tilt, pos_err, crash, arena, flip, nonfinite, _, term, trunc, t,
         *_) = self._ev0.tolist()
        info = {"reward_tracking": track, "reward_effort": effort, "reward_tilt": tilt, "position_error": pos_err,
                "time": t, "crashed": crash > 0.0, "out_of_arena": arena > 0.0, "flipped": flip > 0.0,
                "nonfinite": nonfinite > 0.0}
        if self.render_mode == "human":
            self.render()
        return self._obs0.copy(), reward, term > 0.0, trunc > 0.0, info

    def render(self):
        return render_frame(self, WorldRenderer)

    def close(self):
        close_renderer(self)
        super().close()
