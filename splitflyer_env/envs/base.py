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
from .config import check_known, config_arg_names, make_config
from .core import FlightTaskCore
from .render import WorldRenderer
from .state import VehicleState

RENDER_MODES = ["human", "rgb_array"]


def step_info(ev: list) -> dict[str, Any]:
    """The per-step ``info`` of one world from its row of ``core.ev`` (a list)."""
    return {
        "reward_tracking": ev[K.EV_TRACK],
        "reward_effort": ev[K.EV_EFFORT],
        "reward_tilt": ev[K.EV_TILT],
        "position_error": ev[K.EV_POS_ERR],
        "time": ev[K.EV_TIME],
        "crashed": ev[K.EV_CRASH] > 0.0,
        "out_of_arena": ev[K.EV_ARENA] > 0.0,
        "flipped": ev[K.EV_FLIP] > 0.0,
        "nonfinite": ev[K.EV_NONFINITE] > 0.0,
    }


class SplitFlyerEnv(gym.Env):
    """Base class of the single-world envs (see :class:`BicopterEnv`, :class:`QuadcopterEnv`)."""

    metadata = {"render_modes": RENDER_MODES, "render_fps": 100}
    vehicle = ""

    def __init__(self, render_mode: str | None = None, **kwargs):
        check_known("keyword arguments", kwargs, config_arg_names(self.vehicle))
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}")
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

    # ----------------------------------------------------------------- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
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
        core = self._core
        core.act(a)
        core.evaluate_sense()
        ev = core.ev[0].tolist()
        info = step_info(ev)
        if self.render_mode == "human":
            self.render()
        return core.obs[0].copy(), ev[K.EV_REWARD], ev[K.EV_TERM] > 0.0, ev[K.EV_TRUNC] > 0.0, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            self._renderer = WorldRenderer(self._core, 0, self.config.render_size, self.metadata["render_fps"])
        frame = self._renderer.render()
        if self.render_mode == "human":
            self._renderer.show(frame)
            return None
        return frame

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
