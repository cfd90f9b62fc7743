"""Read-only views of the true vehicle state for ``env.unwrapped.state`` (SI units)."""

from __future__ import annotations

import numpy as np


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a)  # a copy: the simulator keeps moving
    a.flags.writeable = False
    return a


class VehicleState:
    """The true state of one world (single env) or of all worlds (vector env, leading axis N).

    Properties (read-only copies): ``position`` (m, world frame, z up), ``velocity`` (m/s, world),
    ``quaternion`` (w, x, y, z), body -> world), ``body_rates`` (rad/s, body frame),
    ``motor_thrusts`` (N), ``time`` (s since the episode's reset).
    """

    __slots__ = ("_core", "_world")

    def __init__(self, core, world: int | None):
        self._core = core
        self._world = world

    def _get(self, sl) -> np.ndarray:
        x = self._core.sim.state
        return _ro(x[:, sl] if self._world is None else x[self._world, sl])

    @property
    def position(self) -> np.ndarray:
        return self._get(slice(0, 3))

    @property
    def velocity(self) -> np.ndarray:
        return self._get(slice(3, 6))

    @property
    def quaternion(self) -> np.ndarray:
        return self._get(slice(6, 10))

    @property
    def body_rates(self) -> np.ndarray:
        return self._get(slice(10, 13))

    @property
    def motor_thrusts(self) -> np.ndarray:
        return self._get(slice(13, None))

    @property
    def time(self):
        t = self._core.time
        return float(t[self._world]) if self._world is not None else _ro(t)

    def __repr__(self) -> str:
        return (
            f"VehicleState(position={self.position}, velocity={self.velocity}, "
            f"quaternion={self.quaternion}, body_rates={self.body_rates})"
        )
