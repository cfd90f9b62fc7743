"""The built-in baseline as a per-agent policy ``obs -> action`` for the multi-agent env.

:class:`BaselinePolicy` runs one :class:`~splitflyer_env.controllers.stack.ModuleFlightSoftware`
per agent (the paper's firmware: mode detection, the decentralised quadcopter law, the bicopter
law) on **that agent's observation only** -- nothing is shared between agents, as on the real
boards -- and returns the agent's action in the env's action units::

    env = splitflyer_v0.parallel_env(split="ground", action_type="thrust_torque")
    policy = BaselinePolicy(env)
    obs, _ = env.reset(seed=0)
    policy.reset()
    while env.agents:
        obs, *_ = env.step(policy(obs))

What it reads from the observation (its named slots, ``core.layout``; table in :mod:`splitflyer_env.splitflyer_v0`): position and
velocity errors, the reference acceleration and height, the module frame's z and x axes
(attitude), its board's gyro and fused yaw, and the mode flag (a change to "split" is the board's
own latch opening: :meth:`ModuleFlightSoftware.release`).

Action types:

* ``"residual"``, ``"residual_acceleration"``: zeros -- the env runs the same software itself with
  its 200 Hz attitude loop (the exact baseline of the reports);
* ``"thrust_torque"``: the ground-station law's command at 100 Hz; docked, the quadcopter law's
  (T, M_x, M_y) computed once per control step from the current gyro (the env has no 200 Hz
  attitude loop for this action type, and no yaw channel: the law's yaw set point follows the
  measured yaw); split, the bicopter law's (T, tau) (the paper's interface exactly) or, for a
  released module before its spin is detected, the quadcopter law's torque about the module's own
  arm normal, expressed as the inertial torque the board's torque generation turns into it;
* ``"motor"``: the same commands turned into this module's two motor thrusts.
"""

from __future__ import annotations

import math

import numpy as np

from .. import libm
from ..controllers.mode import BICOPTER
from ..controllers.quad import quad_mixer
from ..controllers.stack import ModuleFlightSoftware
from ..rig import Measurement
from ..sensors import yaw_from_rotation
from ..torque_generation import bicopter_motor_thrusts
from .core import arming


class BaselinePolicy:
    """Per-agent baseline policy for a :mod:`splitflyer_env.splitflyer_v0` parallel env (see the
    module docstring). ``policy(obs) -> actions`` takes and returns dicts keyed by agent."""

    def __init__(self, env):
        core = env.unwrapped.core if hasattr(env, "unwrapped") and hasattr(env.unwrapped, "core") else env.core
        self.cfg = cfg = core.cfg
        self.core = core
        self.agents = list(env.possible_agents)
        self._index = {a: i for i, a in enumerate(self.agents)}  # the agent's slot in core.done (robot-major)
        p = cfg.params
        self.params = p
        self.layout = core.layout  # the observation's named slots (splitflyer_env.task.observation)
        # no wrong-module check, as the env's own baseline: a module spun backwards is a physical outcome
        self.software = {a: ModuleFlightSoftware((p.cw, p.ccw)[i % 2], 1, quad_params=p,
                                                 control_hz=cfg.rates.control_hz, onboard_hz=cfg.rates.onboard_hz,
                                                 spin_check_rate=math.inf)
                         for i, a in enumerate(self.agents)}
        self.rest = (core.rest_quad, core.rest_module)
        self.reset()

    def reset(self) -> None:
        """Forget everything (call after ``env.reset``)."""
        for sw in self.software.values():
            sw.reset()
        self.armed = {a: np.zeros(1, dtype=bool) for a in self.agents}
        self.split = {a: False for a in self.agents}

    def __call__(self, observations: dict) -> dict:
        """Actions of the live agents among ``observations`` (an agent that has just ended still has its
        final observation but gets no action, as the env accepts none): ``env.step(policy(obs))``."""
        done = self.core.done.reshape(-1)
        return {a: self.act(a, o) for a, o in observations.items() if not done[self._index[a]]}

    def act(self, agent: str, obs) -> np.ndarray:
        """The action of ``agent`` from its observation ``obs``."""
        cfg, core = self.cfg, self.core
        o = np.asarray(obs, dtype=float)
        if cfg.action_type in ("residual", "residual_acceleration"):
            return np.zeros(core.act_dim, np.float32)
        sw = self.software[agent]
        L = self.layout
        split = o[L["mode"]][0] > 0.5
        if split and not self.split[agent]:
            sw.release([0])  # the board opened its latch
            self.split[agent] = True
        elif not split and self.split[agent]:
            sw.dock([0])  # re-docked: the board closed its latch
            self.split[agent] = False
        z_b, x_b = o[L["thrust_axis"]], o[L["x_axis"]]
        y_b = np.cross(z_b, x_b)
        R = np.stack([x_b, y_b, z_b], axis=1)[None]
        gyro = o[L["gyro"]][None]
        s_psi, c_psi = o[L["yaw"]]
        psi = libm.arctan2(s_psi, c_psi)
        e_p, e_v = o[L["position_error"]][None], o[L["velocity_error"]][None]
        a_d = o[L["reference_acceleration"]][None]
        ref_z = o[L["reference_position"]][2]
        view = Measurement(e_p, e_v, R, np.array([[-R[0, 1, 2], R[0, 0, 2]]]), gyro[:, None, :], np.array([psi]))
        zero = np.zeros((1, 3))
        self.armed[agent] = arming(self.armed[agent], np.array([ref_z]), np.array([ref_z + e_p[0, 2]]),
                                   np.array([self.rest[int(split)]]))
        # the errors are what the laws use: p - p_d = e_p with p_d = 0; the yaw set point follows the yaw
        yaw = float(yaw_from_rotation(R[0]) - yaw_from_rotation(sw.rot))
        sw.ground_tick(view, gyro[:, 2], zero, zero, a_d, yaw_d=yaw, armed=self.armed[agent])
        return self._action(sw, split, gyro, psi, R[0])

    def _action(self, sw: ModuleFlightSoftware, split: bool, gyro, psi: float, R) -> np.ndarray:
        core = self.core
        T_h = 2 * core.module_hover_f if split else 4 * core.quad_hover_f
        tau_s = core.tau_scale_split if split else core.tau_scale_docked
        if not sw.armed[0]:
            # idle before take-off / after touchdown: this module's motors at idle_thrust / 2 each
            if core.cfg.action_type == "motor":
                f_h = core.module_hover_f if split else core.quad_hover_f
                return np.full(2, 0.5 * sw.idle_thrust / f_h - 1.0, np.float32)
            # (docked, the mixer rows give each motor T / 4)
            T_idle = sw.idle_thrust if split else 2.0 * sw.idle_thrust
            return np.array([T_idle / T_h - 1.0, 0.0, 0.0], np.float32)
        if split and sw.mode[0] == BICOPTER:
            T, tau = float(sw.T[0]), sw.tau[0]
        else:
            Tq, M = sw.quad_thrust_torque(gyro @ sw.rot.T)
            Tq, M = float(Tq[0]), M[0]
            if split:  # a released module: its own share, and only the torque about its own arm normal
                T = Tq * sw.thrust_scale
                m_x = float(M @ sw.rot[:, 0])  # the module-x component of the quad-frame torque
                x_h = R[0:2, 0]  # horizontal direction of the module's x axis
                tau = 0.5 * m_x * x_h / max(float(libm.hypot(*x_h)) ** 2, 1e-6)
            else:
                T, tau = Tq, M[0:2]
        if core.cfg.action_type == "motor":
            if split:
                f = bicopter_motor_thrusts(np.array([T]), tau[None], np.array([psi]), self.params.cw.arm_length)[0]
                return (f / core.module_hover_f - 1.0).astype(np.float32)
            f = quad_mixer(self.params, np.array([T]), np.array([[tau[0], tau[1], 0.0]]))[0]
            k = sw.slot
            return (f[2 * k:2 * k + 2] / core.quad_hover_f - 1.0).astype(np.float32)
        a = np.concatenate([[T / T_h - 1.0], np.asarray(tau) / tau_s])
        return np.clip(a, -1.0, 1.0).astype(np.float32)


__all__ = ["BaselinePolicy"]
