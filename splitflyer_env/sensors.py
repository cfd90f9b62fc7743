"""Sensors, batched over worlds: motion capture, on-board gyro, and the fused yaw estimate.

All randomness comes from a ``numpy.random.Generator`` passed in, so a seeded run repeats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .sim import quat_to_rot


def _wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class SensorParams:
    """Noise, latency and range of the sensors (set ``noise=False`` on users' side to zero them).

    Attributes:
        mocap_hz: motion-capture rate (paper: ground station at 100 Hz), Hz.
        mocap_latency: delay of a mocap sample, s (rounded to whole mocap periods); OptiTrack
            + Crazyradio link ~10-20 ms (typical Crazyswarm figure), default 10 ms.
        mocap_pos_std: position noise, m (OptiTrack Prime 13W sub-millimetre, 0.5 mm).
        mocap_att_std: attitude noise per axis, rad (marker-based, ~0.3 deg).
        gyro_std: gyro white noise per sample, rad/s (MPU-9250 0.01 deg/s/rtHz at 200 Hz ~ 0.0025;
            vibration on a small airframe raises it: 0.01).
        gyro_bias_std: turn-on bias per axis, rad/s (MPU-9250 +/-5 deg/s spec; after the
            Crazyflie's stationary calibration ~0.005).
        gyro_range: saturation, rad/s (Crazyflie +/-2000 deg/s = 34.9); ``None`` for no clipping.
        yaw_gain: fraction of the mocap-vs-estimate yaw error corrected at each mocap sample.
    """

    mocap_hz: float = 100.0
    mocap_latency: float = 0.010
    mocap_pos_std: float = 0.0005
    mocap_att_std: float = 0.005
    gyro_std: float = 0.01
    gyro_bias_std: float = 0.005
    gyro_range: float | None = math.radians(2000.0)
    yaw_gain: float = 0.2

    def __post_init__(self) -> None:
        for name in ("mocap_hz",):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v!r}")
        for name in ("mocap_latency", "mocap_pos_std", "mocap_att_std", "gyro_std", "gyro_bias_std"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be non-negative, got {v!r}")
        if self.gyro_range is not None and not (math.isfinite(self.gyro_range) and self.gyro_range > 0):
            raise ValueError(f"gyro_range must be positive or None, got {self.gyro_range!r}")
        if not (0.0 <= self.yaw_gain <= 1.0):
            raise ValueError(f"yaw_gain must be in [0, 1], got {self.yaw_gain!r}")

    @classmethod
    def noiseless(cls, **overrides) -> SensorParams:
        """Perfect sensors: no noise, no latency, no bias, no saturation."""
        base = dict(mocap_latency=0.0, mocap_pos_std=0.0, mocap_att_std=0.0, gyro_std=0.0, gyro_bias_std=0.0, gyro_range=None)
        base.update(overrides)
        return cls(**base)

    @property
    def mocap_delay_samples(self) -> int:
        return int(round(self.mocap_latency * self.mocap_hz))


def _small_rotation(rng, std, n):
    """(n, 3, 3) rotations by random small angles (axis-angle with per-axis std)."""
    a = rng.normal(0.0, std, size=(n, 3)) if std > 0 else np.zeros((n, 3))
    theta = np.linalg.norm(a, axis=1)
    k = np.where(theta[:, None] > 0, a / np.maximum(theta, 1e-300)[:, None], 0.0)
    K = np.zeros((n, 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


class MocapSensor:
    """Motion capture: noisy position and attitude, delayed by whole samples.

    ``measure(position, rotation)`` is called once per mocap period with the true state and
    returns the sample taken ``delay`` periods ago (the first samples repeat the first truth).
    """

    def __init__(self, num_worlds: int, params: SensorParams, rng: np.random.Generator):
        self.params = params
        self.num_worlds = num_worlds
        self.rng = rng
        self.delay = params.mocap_delay_samples
        self._pos = np.zeros((self.delay + 1, num_worlds, 3))
        self._rot = np.zeros((self.delay + 1, num_worlds, 3, 3))
        self._head = 0
        self._fresh = np.ones(num_worlds, dtype=bool)

    def reset(self, worlds=None) -> None:
        idx = slice(None) if worlds is None else worlds
        self._fresh[idx] = True

    def measure(self, position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.num_worlds
        p = self.params
        pos = position + (self.rng.normal(0.0, p.mocap_pos_std, size=(n, 3)) if p.mocap_pos_std > 0 else 0.0)
        rot = rotation @ _small_rotation(self.rng, p.mocap_att_std, n) if p.mocap_att_std > 0 else rotation.copy()
        if np.any(self._fresh):
            # a reset world has no history yet: fill its buffer with the current sample
            self._pos[:, self._fresh] = pos[self._fresh]
            self._rot[:, self._fresh] = rot[self._fresh]
            self._fresh[:] = False
        self._head = (self._head + 1) % (self.delay + 1)
        self._pos[self._head] = pos
        self._rot[self._head] = rot
        oldest = (self._head + 1) % (self.delay + 1)  # written `delay` samples ago
        return self._pos[oldest].copy(), self._rot[oldest].copy()


class Gyro:
    """On-board rate gyro: body rates + per-world bias + white noise, clipped to its range."""

    def __init__(self, num_worlds: int, params: SensorParams, rng: np.random.Generator):
        self.params = params
        self.num_worlds = num_worlds
        self.rng = rng
        self.bias = np.zeros((num_worlds, 3))

    def reset(self, worlds=None) -> None:
        idx = np.arange(self.num_worlds) if worlds is None else np.asarray(worlds)
        k = len(np.atleast_1d(np.arange(self.num_worlds)[idx]))
        std = self.params.gyro_bias_std
        self.bias[idx] = self.rng.normal(0.0, std, size=(k, 3)) if std > 0 else 0.0

    def measure(self, body_rates: np.ndarray) -> np.ndarray:
        p = self.params
        out = body_rates + self.bias
        if p.gyro_std > 0:
            out = out + self.rng.normal(0.0, p.gyro_std, size=out.shape)
        if p.gyro_range is not None:
            out = np.clip(out, -p.gyro_range, p.gyro_range)
        return out


class YawEstimator:
    """The paper's yaw psi: integrated gyro at the on-board rate, corrected by (delayed) mocap.

    ``propagate(gyro_z, dt)`` integrates the measured yaw rate (near upright, psi_dot ~ Omega_z);
    ``correct(psi_mocap)`` compares the delayed mocap yaw with the estimate of the same instant
    (kept in a short history) and removes ``yaw_gain`` of the difference from the estimate now.
    """

    def __init__(self, num_worlds: int, params: SensorParams, onboard_per_mocap: int):
        self.params = params
        self.num_worlds = num_worlds
        self.psi = np.zeros(num_worlds)
        # history of the estimate at each mocap sample time, to match the mocap delay
        self._hist = np.zeros((params.mocap_delay_samples + 1, num_worlds))
        self._head = 0
        self.onboard_per_mocap = onboard_per_mocap

    def reset(self, psi0, worlds=None) -> None:
        idx = slice(None) if worlds is None else worlds
        self.psi[idx] = psi0
        self._hist[:, idx] = np.asarray(psi0)

    def propagate(self, gyro_z: np.ndarray, dt: float) -> np.ndarray:
        self.psi = _wrap(self.psi + gyro_z * dt)
        return self.psi

    def correct(self, psi_mocap: np.ndarray) -> np.ndarray:
        self._head = (self._head + 1) % len(self._hist)
        self._hist[self._head] = self.psi
        then = self._hist[(self._head + 1) % len(self._hist)]  # estimate `delay` samples ago
        err = _wrap(psi_mocap - then)
        self.psi = _wrap(self.psi + self.params.yaw_gain * err)
        self._hist += self.params.yaw_gain * err  # keep the history consistent with the shift
        return self.psi


def yaw_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """psi = angle from x_w to the body x axis projected on the horizontal plane."""
    return np.arctan2(rotation[..., 1, 0], rotation[..., 0, 0])


def xi_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """Reduced attitude (xi_x, xi_y) with z_b ~ (xi_y, -xi_x, 1) (paper, Eq. angular_momentum)."""
    return np.stack([-rotation[..., 1, 2], rotation[..., 0, 2]], axis=-1)


__all__ = ["SensorParams", "MocapSensor", "Gyro", "YawEstimator", "yaw_from_rotation", "xi_from_rotation", "quat_to_rot"]
