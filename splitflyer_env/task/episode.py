"""The episode layer shared by every SplitFlyer env: start states, domain randomisation and the
disturbances a world is given at reset. Pure functions of a ``numpy.random.Generator`` and the
parameter dataclasses; the task layers (:mod:`splitflyer_env.envs.core` for the single-agent
envs, :mod:`splitflyer_env.multiagent.core` for the multi-agent env) apply what they return.

Draw order matters for determinism (a world's generator is consumed in a fixed order): the task
cores call :func:`draw_start`, then :func:`draw_randomization`, then draw their stream keys.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..params import BicopterParams, QuadParams, scale_mass_distribution
from ..sensors import SensorParams
from .config import PAPER_HAND_THROW_SPIN, PAPER_PLATFORM_SPIN, DomainRandomization

HOVER_START_MIN_HEIGHT = 0.3  # m: a "hover" start is never placed lower than this (reference on the floor)
PLATFORM_SPIN = PAPER_PLATFORM_SPIN
HAND_THROW_SPIN = (PAPER_HAND_THROW_SPIN - 4.0, PAPER_HAND_THROW_SPIN + 4.0)  # rad/s, +-4 around the paper's ~26


def draw_start(rng: np.random.Generator, start: str, p0: np.ndarray, params: BicopterParams | QuadParams):
    """Random start state (position, velocity, roll/pitch/yaw, body rates) of one vehicle near
    ``p0`` (uniform ranges: the env docstrings' "Starting State")."""
    is_quad = isinstance(params, QuadParams)
    spin = 0.0 if is_quad else float(params.spin_dir)
    # the bicopter spins anyway; the quadcopter's weak yaw axis starts near the baseline's yaw 0
    yaw = rng.uniform(-0.2, 0.2) if is_quad else rng.uniform(-math.pi, math.pi)
    if start == "hover":
        pos = p0 + rng.uniform(-0.1, 0.1, 3)
        pos[2] = max(pos[2], HOVER_START_MIN_HEIGHT)
        vel = rng.uniform(-0.1, 0.1, 3)
        tilt = rng.uniform(-0.05, 0.05, 2)
        wz = rng.uniform(-0.2, 0.2) if is_quad else params.omega_z_star * rng.uniform(0.9, 1.1)
        wxy = np.zeros(2)
    elif start == "launch_platform":
        pos = np.array(p0, dtype=float)
        vel = np.zeros(3)
        tilt = np.zeros(2)
        wz = spin * PLATFORM_SPIN  # the quadcopter's platform does not spin
        wxy = np.zeros(2)
    else:  # hand_throw
        pos = p0 + rng.uniform(-0.2, 0.2, 3)
        pos[2] = max(p0[2], 1.0) + rng.uniform(-0.2, 0.2)
        heading = rng.uniform(-math.pi, math.pi)
        speed = rng.uniform(0.5, 1.5)
        vel = np.array([speed * math.cos(heading), speed * math.sin(heading), rng.uniform(0.0, 0.5)])
        tilt = rng.uniform(-0.3, 0.3, 2)
        wxy = rng.uniform(-1.0, 1.0, 2)
        wz = rng.uniform(-2.0, 2.0) if is_quad else spin * rng.uniform(*HAND_THROW_SPIN)
    return pos, vel, np.array([tilt[0], tilt[1], yaw]), np.array([wxy[0], wxy[1], wz])


def draw_randomization(dr: DomainRandomization, rng: np.random.Generator) -> dict:
    """One world's draw of every randomised quantity (ranges: :class:`DomainRandomization`)."""
    u = rng.uniform
    return dict(
        mass=u(*dr.mass), inertia=u(*dr.inertia, 3), torque_coeff=u(*dr.torque_coeff),
        relaxed_spin=u(*dr.relaxed_spin), drag_v=u(*dr.drag), motor_tau=u(*dr.motor_tau), max_thrust=u(*dr.max_thrust),
        latency=u(*dr.mocap_latency), noise=u(*dr.sensor_noise), wind_speed=u(*dr.wind_speed), wind_dir=u(-math.pi, math.pi),
        gust_std=u(*dr.gust_std),
    )


def randomized_module(m: BicopterParams, d: dict) -> BicopterParams:
    """A module with the draw ``d`` applied."""
    # inertia: the mass distribution's second moments scaled per axis (always a physical body);
    # D_h follows from the relaxed-hover spin it was identified from: Omega* = c m g / (2 D_h l^2)
    drag_h_scale = d["torque_coeff"] * d["mass"] / d["relaxed_spin"]
    return m.replace(
        mass=m.mass * d["mass"], inertia=scale_mass_distribution(m.inertia, d["inertia"]),
        torque_coeff=m.torque_coeff * d["torque_coeff"], drag_h=m.drag_h * drag_h_scale,
        drag_v=m.drag_v * d["drag_v"], motor_tau=m.motor_tau * d["motor_tau"],
        max_thrust=m.max_thrust * d["max_thrust"],
    )


def randomized_vehicle(params: BicopterParams | QuadParams, d: dict):
    """The vehicle with the draw applied (a quadcopter's two modules share it)."""
    if isinstance(params, QuadParams):
        return params.replace(cw=randomized_module(params.cw, d), ccw=randomized_module(params.ccw, d))
    return randomized_module(params, d)


def randomized_episode(params: BicopterParams | QuadParams, sensors: SensorParams, d: dict):
    """(vehicle, sensors) of one episode with the draw ``d`` applied (:func:`randomized_vehicle`,
    :func:`randomized_sensors`): what an env gives the randomised world."""
    return randomized_vehicle(params, d), randomized_sensors(sensors, d)


def randomized_sensors(sp: SensorParams, d: dict) -> SensorParams:
    """Sensors with the draw's latency and noise scale (every noise std scaled alike)."""
    k = d["noise"]
    return dataclasses.replace(sp, mocap_latency=d["latency"], mocap_pos_std=k * sp.mocap_pos_std,
                               mocap_att_std=k * sp.mocap_att_std, gyro_std=k * sp.gyro_std,
                               gyro_bias_std=k * sp.gyro_bias_std)


def constant_wind(d: dict) -> np.ndarray:
    """(3,) the draw's horizontal constant wind, m/s."""
    return d["wind_speed"] * np.array([math.cos(d["wind_dir"]), math.sin(d["wind_dir"]), 0.0])


__all__ = ["draw_start", "draw_randomization", "randomized_episode", "randomized_module", "randomized_vehicle", "randomized_sensors",
           "constant_wind", "HOVER_START_MIN_HEIGHT", "PLATFORM_SPIN", "HAND_THROW_SPIN"]
