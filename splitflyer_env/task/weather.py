"""The air around the bodies of a module task: wind, gusts and the lab air-flow disturbance.

:class:`Weather` holds, for N air volumes (a world of a single-agent env; a robot of the
multi-agent env, whose docked body and both modules share the air around them), everything that
moves the air or pushes on a body from outside:

* the episode's constant horizontal wind (domain randomisation: ``wind_speed``, uniform direction);
* Ornstein-Uhlenbeck gusts added to it (``gust_std``, correlation time ``gust_tau``), from each
  volume's own stream (:func:`~splitflyer_env.task._rng.gust_step`), advanced after each control
  period;
* the report's lab air-flow force (:class:`~splitflyer_env.disturbance.DisturbanceProcess`), an
  acceleration held over each control period, from its own per-volume streams.

It never touches a simulator: :meth:`step_disturbance` and :meth:`step_gusts` return what the
env then hands to its rig or world (``set_external_acceleration``, ``set_wind``).
"""

from __future__ import annotations

import math

import numpy as np

from ..disturbance import Disturbance, DisturbanceProcess
from ._rng import PerWorldNormal, gust_step
from .config import DomainRandomization
from .episode import constant_wind


class Weather:
    """Wind, gusts and the lab disturbance of ``n`` air volumes (module docstring).

    Attributes (n, ...): ``wind_const`` (n, 3) this episode's constant wind, m/s; ``gust`` (n, 3)
    the gusts, m/s; ``gust_std`` (n,) their stationary std, m/s; ``wind`` (n, 3) wind + gust of the
    last :meth:`step_gusts`; ``disturbance`` the lab process (None when off).
    """

    def __init__(self, dr: DomainRandomization | None, disturbance: Disturbance, n: int, dt: float):
        self.n = int(n)
        self.wind_const = np.zeros((n, 3))
        self.gust = np.zeros((n, 3))
        self.gust_std = np.zeros(n)
        self.gust_state = np.zeros(n, dtype=np.uint64)
        self.wind = np.zeros((n, 3))
        self.gust_decay = math.exp(-dt / dr.gust_tau) if dr is not None else 0.0
        self.gusts = dr is not None and dr.gust_std[1] > 0
        self.disturbance = None
        if disturbance.active:
            self.disturbance_noise = PerWorldNormal(n)
            self.disturbance = DisturbanceProcess(disturbance, n, self.disturbance_noise, dt)

    def set_draw(self, row: int, d: dict | None) -> None:
        """Volume ``row``'s constant wind and gust level from its domain-randomisation draw
        (:func:`~splitflyer_env.task.episode.draw_randomization`; None: unchanged)."""
        if d is None:
            return
        self.wind_const[row] = constant_wind(d)
        self.gust_std[row] = d["gust_std"]

    def restart(self, rows, gust_keys, disturbance_keys=None) -> None:
        """New episodes in ``rows``: gusts restart at 0 from streams keyed ``gust_keys``; the lab
        process (if on) restarts from its stationary law, keyed ``disturbance_keys``."""
        self.gust_state[rows] = gust_keys
        self.gust[rows] = 0.0
        self.wind[rows] = self.wind_const[rows]
        if self.disturbance is not None:
            self.disturbance_noise.seed_worlds(rows, disturbance_keys)
            self.disturbance.restart(rows, self.disturbance_noise.normals(rows, (3,)))

    def step_disturbance(self) -> np.ndarray | None:
        """The lab force's acceleration (n, 3), m/s^2, for the coming control period (None: off)."""
        return None if self.disturbance is None else self.disturbance.step()

    def step_gusts(self) -> np.ndarray | None:
        """Advance the gusts one control period; the wind (n, 3) for the next one (None: no gusts,
        the wind stays the episode's constant)."""
        if not self.gusts:
            return None
        gust_step(self.gust_state, self.wind_const, self.gust, self.gust_std, self.gust_decay, self.wind)
        return self.wind
