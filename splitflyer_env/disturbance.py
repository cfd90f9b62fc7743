"""The lab disturbance: a random air-flow force on each body (the baseline report's conditions).

One implementation, used by the paper scenarios (:mod:`splitflyer_env.experiments.scenarios`)
and, as the ``disturbance=`` argument, by the Gymnasium and PettingZoo envs, so that training,
evaluation and the paper report fly the same conditions.

The model: per world-frame axis an Ornstein-Uhlenbeck acceleration ``a`` with stationary std
``accel_std`` (horizontal; vertical ``vertical_ratio`` of it) and correlation time ``tau``, drawn
from its stationary law at the start and updated once per control period,
``a <- d a + sqrt(1 - d^2) sigma n`` with ``d = exp(-dt / tau)``, ``n ~ N(0, 1)``; the force
``mass * a`` is held over the period through the simulator's external-force hook. It is not the
envs' wind / gust process (an air velocity seen by the rotor-drag model): it stands for the room's
recirculating downwash and draughts, which the rotor-drag model alone does not produce.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

MAX_ACCEL_STD = 50.0  # m/s^2 (5 g): the largest accepted accel_std; the lab level is 0.15


@dataclass(frozen=True)
class Disturbance:
    """Random air-flow force on each vehicle: per-axis Ornstein-Uhlenbeck acceleration.

    ``accel_std`` (m/s^2, stationary std per horizontal axis; vertical ``vertical_ratio`` of it)
    and correlation time ``tau`` (s). The force is ``mass * a`` in the world frame, applied through
    the simulator's external-force hook and held over each control period. Its level is calibrated
    (see ``baselines/reports``). ``none()`` disables it.
    """

    accel_std: float = 0.0
    tau: float = 1.0
    vertical_ratio: float = 0.5

    def __post_init__(self) -> None:
        for k in ("accel_std", "tau", "vertical_ratio"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not (math.isfinite(v) and v >= 0):
                raise ValueError(f"Disturbance.{k} must be a non-negative number, got {v!r}")
        if self.tau <= 0:
            raise ValueError(f"Disturbance.tau must be positive, got {self.tau!r}")
        for k, hi, why in (("accel_std", MAX_ACCEL_STD, "m/s^2: 5 g, beyond any vehicle's thrust margin"),
                           ("vertical_ratio", 10.0, "of accel_std"), ("tau", 1e6, "s")):
            if getattr(self, k) > hi:
                raise ValueError(f"Disturbance.{k}={getattr(self, k)!r} is above {hi:g} ({why})")

    @classmethod
    def none(cls) -> Disturbance:
        return cls(accel_std=0.0)

    @property
    def active(self) -> bool:
        return self.accel_std > 0

    @classmethod
    def parse(cls, value) -> Disturbance:
        """``None`` / ``"none"`` (off), ``"lab"`` (:data:`LAB_DISTURBANCE`), a ``Disturbance`` or a
        dict of its fields; anything else raises ``ValueError`` naming the valid forms."""
        if value is None or (isinstance(value, str) and value == "none"):
            return cls.none()
        if isinstance(value, str) and value == "lab":
            return LAB_DISTURBANCE
        if isinstance(value, Disturbance):
            return value
        if isinstance(value, dict):
            unknown = set(value) - {"accel_std", "tau", "vertical_ratio"}
            if unknown:
                raise ValueError(f"disturbance has unknown keys {sorted(unknown)}; valid: accel_std, tau, vertical_ratio")
            return cls(**value)
        raise ValueError(f"disturbance must be None, 'none', 'lab', a Disturbance or a dict of accel_std / tau / "
                         f"vertical_ratio, got {value!r}")


# calibrated lab air flow (~0.9 deg tilt-equivalent); its sensitivity is in the baseline report
LAB_DISTURBANCE = Disturbance(accel_std=0.15, tau=1.0, vertical_ratio=0.5)


class DisturbanceProcess:
    """The OU acceleration of ``num_worlds`` bodies (``a`` (N, 3), m/s^2), for control period ``dt``.

    ``rng`` is any ``numpy.random.Generator``; its ``standard_normal((N, 3))`` supplies the
    draws (the envs pass their per-world streams, so world w's process depends only on world w's
    seed).
    """

    def __init__(self, d: Disturbance, num_worlds: int, rng: np.random.Generator, dt: float):
        self.d = d
        self.rng = rng
        self.a = np.zeros((num_worlds, 3))
        self.decay = math.exp(-dt / d.tau)
        self.scale = np.array([1.0, 1.0, d.vertical_ratio]) * d.accel_std
        if d.accel_std > 0:
            self.a = self.rng.standard_normal((num_worlds, 3)) * self.scale

    def restart(self, worlds, normals: np.ndarray) -> None:
        """Start ``worlds`` afresh from the stationary law, given standard normals (len(worlds), 3)."""
        self.a[worlds] = normals * self.scale

    def step(self) -> np.ndarray:
        """Advance every world one control period; returns ``a`` (N, 3), m/s^2."""
        if self.d.accel_std > 0:
            w = self.rng.standard_normal(self.a.shape)
            self.a = self.decay * self.a + math.sqrt(1 - self.decay**2) * self.scale * w
        return self.a
