"""The built-in baseline as a policy ``obs -> action`` for the single-agent envs (and their batches).

::

    env = gymnasium.make("SplitFlyer/Bicopter-v0", task="track", trajectory="circle")
    policy = BaselinePolicy(env)          # any action type, Bicopter-v0 or Quadcopter-v0
    obs, _ = env.reset(seed=0)
    policy.reset()
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))

It runs the same flight software the envs and the report fly
(:class:`~splitflyer_env.controllers.stack.ModuleFlightSoftware`, the env's ``baseline_gains`` or
the paper-calibrated ones) on **the observation only** and returns the action in the env's units:

* ``"residual"``: zeros -- the env runs the baseline itself with its 200 Hz on-board loop (the
  exact baseline of the reports; nothing is approximated);
* ``"thrust_torque"``: the ground-station law's command once per control step (bicopter: (T, tau),
  the paper's interface; quadcopter: the decentralised law's (T, M) from the observed gyro, at
  the control rate instead of its 200 Hz attitude loop);
* ``"motor"``: those commands turned into motor thrusts by the law's own allocation (bicopter:
  torque generation from the observed yaw advanced by half a period of its spin, once per control
  step instead of at 200 Hz).

What it reads: position and velocity errors (the laws use only p - p_d and v - v_d), the
reference acceleration estimated from the two nearest look-ahead points (a quadratic through
p_ref(t), p_ref(t + t1), p_ref(t + t2); the observation has no acceleration entry), the thrust
axis z_b, the gyro and the fused yaw. So it is close to, not identical with, the residual env's
action 0; ``python -m splitflyer_env.envs.baseline`` prints both on the paper's flights.
Batched: a policy built on a vector env takes (N, obs_dim) observations and returns (N, act_dim).
"""

from __future__ import annotations

import numpy as np

from .. import libm
from ..controllers.quad import mix_wrench
from ..controllers.stack import ModuleFlightSoftware
from ..rig import Measurement
from ..sensors import xi_from_rotation
from ..torque_generation import bicopter_motor_thrusts
from .config import BASELINE_ACTION_TYPES


def _core(env):
    u = env.unwrapped if hasattr(env, "unwrapped") else env
    core = getattr(u, "core", None)
    if core is None:
        raise ValueError(f"BaselinePolicy needs a SplitFlyer single-agent env (or its vector env), got {type(env).__name__}")
    return core


class BaselinePolicy:
    """The paper's controller as ``policy(obs) -> action`` for a SplitFlyer Gymnasium env (see the
    module docstring). ``reset()`` after ``env.reset`` (or ``reset(worlds)`` for some worlds of a
    batch) forgets the controller's state (integrators, filters)."""

    def __init__(self, env):
        core = _core(env)
        self.core = core
        cfg = core.cfg
        self.cfg = cfg
        self.n = core.N
        self.action_type = cfg.action_type
        self.is_quad = core.is_quad
        p = cfg.params
        rates = cfg.rates
        gains = cfg.baseline_gains
        if self.is_quad:
            self.software = ModuleFlightSoftware(p.cw, self.n, quad_params=p, quad_gains=gains,
                                                 control_hz=rates.control_hz, onboard_hz=rates.onboard_hz, mode="quad")
        else:
            self.software = ModuleFlightSoftware(p, self.n, bicopter_gains=gains, control_hz=rates.control_hz,
                                                 onboard_hz=rates.onboard_hz, mode="bicopter",
                                                 spin_check_rate=float("inf"))
        la = np.asarray(cfg.lookahead_steps, dtype=float) / rates.control_hz
        if len(la) < 2 or np.any(la <= 0):
            raise ValueError(f"BaselinePolicy estimates the reference acceleration from two positive look-ahead "
                             f"times; this env has lookahead {tuple(la)}")
        order = np.argsort(la)
        self._la = (int(order[0]), int(order[1]), float(la[order[0]]), float(la[order[1]]))
        self.dt = 1.0 / rates.control_hz
        self.reset()

    def reset(self, worlds=None) -> None:
        self.software.reset(worlds)

    # ------------------------------------------------------------------ observation -> measurement
    def _measure(self, o: np.ndarray):
        n_la = len(self.cfg.lookahead_steps)
        e_p, e_v = o[:, 0:3], o[:, 3:6]
        i1, i2, t1, t2 = self._la
        d1, d2 = o[:, 6 + 3 * i1:9 + 3 * i1], o[:, 6 + 3 * i2:9 + 3 * i2]
        # p_ref(t + s) - p_ref(t) = v s + a s^2 / 2 through both points: a = 2 (d2 / t2 - d1 / t1) / (t2 - t1)
        a_d = 2.0 * (d2 / t2 - d1 / t1) / (t2 - t1)
        j = 6 + 3 * n_la
        z_b = o[:, j:j + 3]
        gyro = o[:, j + 3:j + 6]
        psi = libm.arctan2(o[:, j + 6], o[:, j + 7])
        if self.is_quad:  # the observed yaw is board 0's (its module's x axis): the body's is board_yaw[0] less
            psi = psi - self.core.rig.board_yaw[0]
        # body frame from z_b and the yaw (its x axis's heading): x = normalised projection of the heading
        s_psi, c_psi = libm.sincos(psi)
        h = np.stack([c_psi, s_psi, np.zeros_like(psi)], axis=1)
        y_b = np.cross(z_b, h)
        y_b /= np.maximum(np.linalg.norm(y_b, axis=1, keepdims=True), 1e-9)
        x_b = np.cross(y_b, z_b)
        R = np.stack([x_b, y_b, z_b], axis=2)
        n_imu = 2 if self.is_quad else 1
        meas = Measurement(e_p, e_v, R, xi_from_rotation(R), np.repeat(gyro[:, None, :], n_imu, axis=1), psi)
        return meas, a_d, gyro, psi

    def __call__(self, obs) -> np.ndarray:
        o = np.asarray(obs, dtype=float)
        single = o.ndim == 1
        o = np.atleast_2d(o)
        if o.shape != (self.n, self.core.obs_dim):
            raise ValueError(f"obs must have shape {(self.core.obs_dim,) if self.n == 1 else (self.n, self.core.obs_dim)}, "
                             f"got {np.shape(obs)}")
        if self.action_type in BASELINE_ACTION_TYPES:
            a = np.zeros((self.n, self.core.act_dim), np.float32)
            return a[0] if single else a
        meas, a_d, gyro, psi = self._measure(o)
        zero = np.zeros((self.n, 3))
        sw = self.software
        if self.is_quad:  # the quadcopter law on the body's own frame (as the residual env's baseline)
            sw.ground_tick(meas, None, zero, zero, a_d, yaw_d=0.0, body_view=meas)
        else:
            sw.ground_tick(meas, None, zero, zero, a_d)
        core = self.core
        if self.is_quad:
            T, M = sw.quad_thrust_torque(gyro)
            u = np.concatenate([T[:, None], M], axis=1)
            if self.action_type == "motor":
                f = mix_wrench(u, core.mixer)
                a = (f - core.a_offset) / core.a_scale
            else:
                a = (u - core.a_offset) / core.a_scale
        else:
            u = np.concatenate([sw.T[:, None], sw.tau], axis=1)
            if self.action_type == "motor":
                # the board's torque generation, once per step at the yaw half a period ahead
                psi_mid = psi + 0.5 * self.dt * gyro[:, 2]
                f = bicopter_motor_thrusts(u[:, 0], u[:, 1:3], psi_mid, self.cfg.params.arm_length)
                a = (f - core.a_offset) / core.a_scale
            else:
                a = (u - core.a_offset) / core.a_scale
        a = np.clip(a, -1.0, 1.0).astype(np.float32)
        return a[0] if single else a


__all__ = ["BaselinePolicy"]
