"""Reference trajectories, batched and pure functions of time (world frame, SI units).

Every trajectory is a :class:`Trajectory`: ``traj(t) -> (p, v, a)`` with ``t`` an (N,) array of
seconds and each output (N, 3), z up, floor at z = 0, arena centred at x = y = 0
(3 x 3 x 2.5 m, :data:`ARENA_HALF_EXTENT`). Times outside ``[0, duration]`` hold the end points
(zero velocity and acceleration once a phased flight has landed).

The paper ("Experimental Validation") flies 25-s trajectories but does not give sizes or speeds;
the values below are our choice, fixed once, sized for the 3 x 3 x 2.5 m arena and for the
bicopter's tilt limit (|xi_d| <= 0.12 rad -> at most ~1.2 m/s^2 horizontal acceleration):

=================  ========================================================================
name               what
=================  ========================================================================
``hover``          take-off 0-3 s (minimum-jerk to 1.0 m), hover to 22 s, landing 22-25 s
``circle``         paper bicopter flight: take-off 0-3 s, hover 3-6 s, one circle of radius
                   0.5 m about the arena centre 6-20 s (2-s smooth speed ramps, cruise
                   0.52 rad/s -> 0.26 m/s), hover 20-22 s, landing 22-25 s
``ellipse``        paper quadcopter flight: same phases, one ellipse 0.8 m (x) x 0.5 m (y)
                   semi-axes (cruise 0.52 rad/s -> up to 0.42 m/s)
``figure8``        same phases, a Gerono lemniscate 0.8 m (x) x 0.4 m (y), one loop
``hover_point``    pure hover at (0, 0, 1) m, no take-off / landing (env tracking task)
``circle_loop``    endless circle r = 0.5 m at 1 m height, 0.52 rad/s (period 12 s)
``ellipse_loop``   endless ellipse 0.8 x 0.5 m at 1 m, 0.52 rad/s
``figure8_loop``   endless lemniscate 0.8 x 0.4 m at 1 m, 0.52 rad/s
``random``         per-world random sums of sinusoids, bounded position / speed /
                   acceleration (training)
=================  ========================================================================

The phased flights start on the floor below the first point of their loop (``circle``: the
robot takes off at (0.5, 0, 0), ``ellipse`` at (0.8, 0, 0), ``figure8`` and ``hover`` at the
centre); ``start_z`` (default 0) is the take-off / landing height of the reference.
"""

from __future__ import annotations

import abc
import math

import numpy as np

from . import libm
from ._jit import jit

ARENA_HALF_EXTENT = np.array([1.5, 1.5])  # m, x/y half-widths of the 3 x 3 m arena
ARENA_HEIGHT = 2.5  # m

# Phase timing of the paper-style 25-s flights, s (our choice; the paper gives only the total).
T_TAKEOFF = 3.0
T_HOVER_BEFORE = 3.0
T_LOOP = 14.0
T_HOVER_AFTER = 2.0
T_LANDING = 3.0
LOOP_RAMP = 2.0  # s, smooth speed ramp at each end of the loop phase
FLIGHT_HEIGHT = 1.0  # m, hover / loop height

CIRCLE_RADIUS = 0.5  # m
ELLIPSE_AXES = (0.8, 0.5)  # m, semi-axes along x_w, y_w
FIGURE8_AXES = (0.8, 0.4)  # m, half-width along x_w, y_w
LOOP_RATE = 2 * math.pi / (T_LOOP - LOOP_RAMP)  # rad/s: one lap in the loop phase, 0.52 rad/s


def _as_times(t) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim == 0:
        t = t[None]
    if t.ndim != 1:
        raise ValueError(f"t must be a scalar or an (N,) array of seconds, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"t contains non-finite values: {t[~np.isfinite(t)][:4]}")
    return t


def _as_point(name: str, value, dim: int = 3) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (dim,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be {dim} finite numbers, got {value!r}")
    return arr


def _min_jerk(u):
    """Quintic s(u) = 10u^3 - 15u^4 + 6u^5 on [0, 1] and its first two u-derivatives."""
    u = np.clip(u, 0.0, 1.0)
    s = u**3 * (10 - 15 * u + 6 * u**2)
    ds = 30 * u**2 * (1 - u) ** 2
    dds = 60 * u * (1 - u) * (1 - 2 * u)
    return s, ds, dds


class Trajectory(abc.ABC):
    """Base class: ``duration`` (s) and ``__call__(t) -> (p, v, a)``, each (N, 3)."""

    duration: float = math.inf

    @abc.abstractmethod
    def __call__(self, t):
        """Reference position, velocity and acceleration at times ``t`` (N,), each (N, 3)."""

    def start(self) -> np.ndarray:
        """(3,) reference position at t = 0 (first world for per-world trajectories)."""
        return self(np.zeros(1))[0][0]


# --------------------------------------------------------------------------- planar shapes
class _Shape(abc.ABC):
    """A closed planar curve c(theta), theta in [0, 2 pi), with its first two theta-derivatives."""

    @abc.abstractmethod
    def __call__(self, theta):
        """(c, dc/dtheta, d2c/dtheta2) at angles ``theta`` (N,), each (N, 2)."""


class _Circle(_Shape):
    def __init__(self, radius: float):
        self.r = float(radius)

    def __call__(self, th):
        s, c = libm.sincos(th)
        r = self.r
        return np.stack([r * c, r * s], -1), np.stack([-r * s, r * c], -1), np.stack([-r * c, -r * s], -1)


class _Ellipse(_Shape):
    def __init__(self, ax: float, ay: float):
        self.ax, self.ay = float(ax), float(ay)

    def __call__(self, th):
        s, c = libm.sincos(th)
        a, b = self.ax, self.ay
        return np.stack([a * c, b * s], -1), np.stack([-a * s, b * c], -1), np.stack([-a * c, -b * s], -1)


class _Figure8(_Shape):
    """Gerono lemniscate (a sin th, b sin th cos th): starts at the centre heading along +x."""

    def __init__(self, ax: float, ay: float):
        self.ax, self.ay = float(ax), float(ay)

    def __call__(self, th):
        a, b = self.ax, self.ay
        s, c = libm.sincos(th)
        s2, c2 = libm.sincos(2 * th)
        return (
            np.stack([a * s, 0.5 * b * s2], -1),
            np.stack([a * c, b * c2], -1),
            np.stack([-a * s, -2 * b * s2], -1),
        )


class _Point(_Shape):
    def __call__(self, th):
        z = np.zeros(np.shape(th) + (2,))
        return z, z, z


def _make_shape(kind: str, radius=CIRCLE_RADIUS, axes=None) -> _Shape:
    if kind == "circle":
        if not (math.isfinite(radius) and radius > 0):
            raise ValueError(f"radius must be positive, got {radius!r}")
        return _Circle(radius)
    if kind == "ellipse":
        ax, ay = ELLIPSE_AXES if axes is None else axes
        return _Ellipse(ax, ay)
    if kind == "figure8":
        ax, ay = FIGURE8_AXES if axes is None else axes
        return _Figure8(ax, ay)
    if kind == "hover":
        return _Point()
    raise ValueError(f"unknown shape {kind!r}")


def _ramped_angle(tau, T, ramp, rate):
    """Angle, rate and acceleration of a loop at ``rate`` with cubic-smoothstep speed ramps.

    The angular speed rises 0 -> rate over ``ramp`` s, cruises, and falls back over the last
    ``ramp`` s of ``T``; speed and acceleration are continuous. ``tau`` is clipped to [0, T].
    """
    tau = np.clip(tau, 0.0, T)
    if ramp <= 0:
        return rate * tau, np.full_like(tau, rate), np.zeros_like(tau)
    up = np.clip(tau / ramp, 0.0, 1.0)
    dn = np.clip((T - tau) / ramp, 0.0, 1.0)
    g_up = 3 * up**2 - 2 * up**3
    g_dn = 3 * dn**2 - 2 * dn**3
    # integral of the speed profile: ramp-up part, cruise, and the mirrored ramp-down part
    G = np.where(
        tau <= ramp,
        ramp * (up**3 - 0.5 * up**4),
        np.where(tau >= T - ramp, (T - ramp) - ramp * (dn**3 - 0.5 * dn**4), 0.5 * ramp + (tau - ramp)),
    )
    g = np.where(tau <= ramp, g_up, np.where(tau >= T - ramp, g_dn, 1.0))
    dg = np.where(tau <= ramp, 6 * up * (1 - up) / ramp, np.where(tau >= T - ramp, -6 * dn * (1 - dn) / ramp, 0.0))
    return rate * G, rate * g, rate * dg


def _curve_state(shape: _Shape, th, dth, ddth):
    c, dc, ddc = shape(th)
    v = dc * dth[:, None]
    a = ddc * dth[:, None] ** 2 + dc * ddth[:, None]
    return c, v, a


# --------------------------------------------------------------------------- trajectories
class PhasedTrajectory(Trajectory):
    """Paper-style flight: take-off, hover, one loop of a shape, hover, landing (default 25 s).

    Args:
        shape: "hover", "circle", "ellipse" or "figure8".
        center: (3,) x, y of the loop centre and z of the hover / loop height, m.
        start_z: height of the reference at take-off and after landing, m.
        radius: circle radius, m; axes: (a_x, a_y) semi-axes of ellipse / figure8, m.
        laps: loops flown in the loop phase.
        t_takeoff, t_hover_before, t_loop, t_hover_after, t_landing, ramp: phase times, s.
    """

    def __init__(
        self,
        shape: str = "circle",
        center=(0.0, 0.0, FLIGHT_HEIGHT),
        start_z: float = 0.0,
        radius: float = CIRCLE_RADIUS,
        axes=None,
        laps: float = 1.0,
        t_takeoff: float = T_TAKEOFF,
        t_hover_before: float = T_HOVER_BEFORE,
        t_loop: float = T_LOOP,
        t_hover_after: float = T_HOVER_AFTER,
        t_landing: float = T_LANDING,
        ramp: float = LOOP_RAMP,
    ):
        self.kind = shape
        self.shape = _make_shape(shape, radius, axes)
        self.center = _as_point("center", center)
        self.start_z = float(start_z)
        if not self.center[2] > self.start_z:
            raise ValueError(f"flight height center[2]={self.center[2]} must be above start_z={self.start_z}")
        times = dict(t_takeoff=t_takeoff, t_hover_before=t_hover_before, t_loop=t_loop, t_hover_after=t_hover_after, t_landing=t_landing)
        for k, v in times.items():
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{k} must be a non-negative number of seconds, got {v!r}")
        if t_takeoff <= 0 or t_landing <= 0:
            raise ValueError("t_takeoff and t_landing must be positive")
        self.t_takeoff, self.t_hover_before, self.t_loop = float(t_takeoff), float(t_hover_before), float(t_loop)
        self.t_hover_after, self.t_landing = float(t_hover_after), float(t_landing)
        self.ramp = float(min(ramp, 0.5 * t_loop))
        self.laps = float(laps)
        cruise = max(self.t_loop - self.ramp, 1e-9)
        self.loop_rate = 2 * math.pi * self.laps / cruise if self.t_loop > 0 else 0.0  # rad/s
        self.t_loop_start = self.t_takeoff + self.t_hover_before
        self.t_loop_end = self.t_loop_start + self.t_loop
        self.t_landing_start = self.t_loop_end + self.t_hover_after
        self.duration = self.t_landing_start + self.t_landing

    @property
    def phases(self) -> dict[str, tuple[float, float]]:
        """Phase name -> (start, end) time, s."""
        return {
            "takeoff": (0.0, self.t_takeoff),
            "hover": (self.t_takeoff, self.t_loop_start),
            "loop": (self.t_loop_start, self.t_loop_end),
            "hover_after": (self.t_loop_end, self.t_landing_start),
            "landing": (self.t_landing_start, self.duration),
        }

    def __call__(self, t):
        t = _as_times(t)
        n = t.shape[0]
        if self.t_loop > 0:
            th, dth, ddth = _ramped_angle(t - self.t_loop_start, self.t_loop, self.ramp, self.loop_rate)
        else:
            th = dth = ddth = np.zeros(n)
        c, cv, ca = _curve_state(self.shape, th, dth, ddth)
        p = np.empty((n, 3))
        v = np.zeros((n, 3))
        a = np.zeros((n, 3))
        p[:, :2] = self.center[:2] + c
        v[:, :2] = cv
        a[:, :2] = ca
        h = self.center[2] - self.start_z
        s_up, ds_up, dds_up = _min_jerk(t / self.t_takeoff)
        s_dn, ds_dn, dds_dn = _min_jerk((t - self.t_landing_start) / self.t_landing)
        landing = t >= self.t_landing_start
        p[:, 2] = np.where(landing, self.center[2] - h * s_dn, self.start_z + h * s_up)
        v[:, 2] = np.where(landing, -h * ds_dn / self.t_landing, h * ds_up / self.t_takeoff)
        a[:, 2] = np.where(landing, -h * dds_dn / self.t_landing**2, h * dds_up / self.t_takeoff**2)
        return p, v, a

    def takeoff_position(self) -> np.ndarray:
        """(3,) where the robot starts: below the loop's first point, at ``start_z``."""
        return self(np.zeros(1))[0][0]


class LoopTrajectory(Trajectory):
    """Endless loop of a shape at constant angular rate (no take-off / landing).

    Args:
        shape: "hover", "circle", "ellipse" or "figure8".
        center: (3,) loop centre, m. rate: angular rate of the loop parameter, rad/s.
        duration: nominal episode length, s (the loop continues past it).
        ramp: optional smooth speed ramp from rest at t = 0, s (0: starts at cruise speed).
        phase: loop parameter at t = 0, rad.
    """

    def __init__(
        self,
        shape: str = "circle",
        center=(0.0, 0.0, FLIGHT_HEIGHT),
        radius: float = CIRCLE_RADIUS,
        axes=None,
        rate: float = LOOP_RATE,
        duration: float = 20.0,
        ramp: float = 0.0,
        phase: float = 0.0,
    ):
        self.kind = shape
        self.shape = _make_shape(shape, radius, axes)
        self.center = _as_point("center", center)
        if not (math.isfinite(rate) and math.isfinite(duration) and duration > 0 and ramp >= 0):
            raise ValueError(f"bad loop timing: rate={rate!r}, duration={duration!r}, ramp={ramp!r}")
        self.rate, self.duration, self.ramp, self.phase = float(rate), float(duration), float(ramp), float(phase)

    def __call__(self, t):
        t = _as_times(t)
        if self.ramp > 0:
            # ramp-up only: a loop "ending" far beyond any t (element-wise pure in t)
            th, dth, ddth = _ramped_angle(np.minimum(t, self.ramp), 2 * self.ramp, self.ramp, self.rate)
            beyond = np.maximum(t - self.ramp, 0.0)
            th = th + self.rate * beyond
        else:
            th, dth, ddth = self.rate * t, np.full_like(t, self.rate), np.zeros_like(t)
        c, cv, ca = _curve_state(self.shape, th + self.phase, dth, ddth)
        n = t.shape[0]
        p = np.empty((n, 3))
        p[:, :2] = self.center[:2] + c
        p[:, 2] = self.center[2]
        v = np.zeros((n, 3))
        a = np.zeros((n, 3))
        v[:, :2], a[:, :2] = cv, ca
        return p, v, a


class RandomTrajectory(Trajectory):
    """Per-world random smooth trajectories for training: sums of sinusoids on each axis.

    World k, axis j: ``p = c_j + sum_m A_kjm sin(w_kjm t + phi_kjm)``, with 3 components whose
    frequencies are uniform in ``freq_range`` (Hz). The amplitudes are scaled per world and axis
    so that the position stays within ``half_extent`` of ``center`` and the per-axis speed and
    acceleration bounds are ``max_speed / sqrt(3)`` and ``max_accel / sqrt(3)`` (so the norms stay
    below ``max_speed``, ``max_accel``).

    Defaults: centre (0, 0, 1.25) m, half-extent (1.0, 1.0, 0.6) m (0.5 m from the walls,
    z in [0.65, 1.85] m), max_speed 1.0 m/s, max_accel 1.0 m/s^2 (below the bicopter's ~1.2 m/s^2
    tilt limit), frequencies 0.03-0.25 Hz.

    ``__call__(t)`` needs ``t`` of shape (num_worlds,); ``resample(worlds, rng)`` draws new
    trajectories for the selected worlds (index array or boolean mask).
    """

    n_components = 3

    def __init__(
        self,
        num_worlds: int = 1,
        rng: np.random.Generator | None = None,
        duration: float = 20.0,
        center=(0.0, 0.0, 1.25),
        half_extent=(1.0, 1.0, 0.6),
        max_speed: float = 1.0,
        max_accel: float = 1.0,
        freq_range=(0.03, 0.25),
    ):
        if not isinstance(num_worlds, (int, np.integer)) or num_worlds < 1:
            raise ValueError(f"num_worlds must be a positive integer, got {num_worlds!r}")
        self.num_worlds = int(num_worlds)
        self.duration = float(duration)
        self.center = _as_point("center", center)
        self.half_extent = _as_point("half_extent", half_extent)
        lo, hi = (float(f) for f in freq_range)
        if not (0 < lo <= hi) or max_speed <= 0 or max_accel <= 0:
            raise ValueError(f"bad bounds: freq_range={freq_range!r}, max_speed={max_speed!r}, max_accel={max_accel!r}")
        self.freq_range = (lo, hi)
        self.max_speed, self.max_accel = float(max_speed), float(max_accel)
        shape = (self.num_worlds, 3, self.n_components)
        self.amp = np.zeros(shape)
        self.omega = np.zeros(shape)
        self.phase = np.zeros(shape)
        self.resample(None, rng if rng is not None else np.random.default_rng())

    def resample(self, worlds=None, rng: np.random.Generator | None = None) -> None:
        """Draw new random trajectories for ``worlds`` (None: all) from ``rng``."""
        rng = rng if rng is not None else np.random.default_rng()
        idx = np.arange(self.num_worlds) if worlds is None else np.arange(self.num_worlds)[np.asarray(worlds)]
        idx = np.atleast_1d(idx)
        k = len(idx)
        shape = (k, 3, self.n_components)
        omega = 2 * np.pi * rng.uniform(*self.freq_range, size=shape)
        amp = rng.uniform(0.2, 1.0, size=shape)
        phase = rng.uniform(0, 2 * np.pi, size=shape)
        v_axis, a_axis = self.max_speed / math.sqrt(3), self.max_accel / math.sqrt(3)
        scale = np.minimum.reduce(
            [
                self.half_extent[None, :] / amp.sum(-1),
                v_axis / (amp * omega).sum(-1),
                a_axis / (amp * omega**2).sum(-1),
            ]
        )
        self.amp[idx] = amp * scale[..., None]
        self.omega[idx] = omega
        self.phase[idx] = phase

    def __call__(self, t):
        t = _as_times(t)
        if t.shape != (self.num_worlds,):
            raise ValueError(f"t must have shape ({self.num_worlds},) for this random trajectory, got {t.shape}")
        arg = self.omega * t[:, None, None] + self.phase
        s, c = libm.sincos(arg)
        p = self.center + (self.amp * s).sum(-1)
        v = (self.amp * self.omega * c).sum(-1)
        a = -(self.amp * self.omega**2 * s).sum(-1)
        return p, v, a


@jit()
def random_reference(amp, omega, phase, center, step, dt, la_steps, ref, ref_la):
    """The envs' reference of a :class:`RandomTrajectory` (its ``amp``, ``omega``, ``phase``,
    ``center``) at each world's time ``step * dt``: ``ref[w]`` = (p, v, a), ``ref_la[w, j]`` = p at
    ``t + la_steps[j] * dt``. The floats of ``__call__`` (same operations, same order; numpy's sum
    of the 3 components is left to right, its sin / cos those of the C library)."""
    for w in range(step.shape[0]):
        t = step[w] * dt
        for i in range(3):
            sp = 0.0
            sv = 0.0
            sa = 0.0
            for m in range(amp.shape[2]):
                arg = omega[w, i, m] * t + phase[w, i, m]
                s, c = math.sin(arg), math.cos(arg)
                am, om = amp[w, i, m], omega[w, i, m]
                if m == 0:
                    sp, sv, sa = am * s, am * om * c, am * (om * om) * s
                else:
                    sp += am * s
                    sv += am * om * c
                    sa += am * (om * om) * s
            ref[w, i] = center[i] + sp
            ref[w, 3 + i] = sv
            ref[w, 6 + i] = -sa
        for j in range(la_steps.shape[0]):
            tj = t + la_steps[j] * dt
            for i in range(3):
                sp = 0.0
                for m in range(amp.shape[2]):
                    v = amp[w, i, m] * math.sin(omega[w, i, m] * tj + phase[w, i, m])
                    sp = v if m == 0 else sp + v
                ref_la[w, j, i] = center[i] + sp


# --------------------------------------------------------------------------- relative paths
PATH_SHAPES = ("hover", "circle", "line", "figure8")
PATH_RAMP = 1.0  # s, smoothstep ramp of the path's angular speed from rest (our choice, as LOOP_RAMP: continuous v, a)


def path_offsets(kind: str, radius: float, speed: float, t, mirror_x: bool = False) -> np.ndarray:
    """(N, 9) offsets p, v, a (horizontal plane) of a path that starts at rest at 0 at ``t = 0``.

    The multi-agent env's moving references (``robot_path``, ``module_path``): ``"circle"`` (radius
    ``radius``, centred at (-radius, 0): c(theta) - c(0)), ``"line"`` (along x, amplitude ``radius``:
    radius sin theta), ``"figure8"`` (the Gerono lemniscate (radius sin theta, radius sin 2 theta / 2)),
    ``"hover"`` (zeros). The angle's rate rises to ``speed / radius`` rad/s over ``PATH_RAMP`` s (the
    circle's speed is then ``speed`` m/s; the line's and the lemniscate's peak speed) and cruises.
    ``mirror_x``: x negated (a mirror image, e.g. the CCW module's path). Times before 0 hold 0."""
    if kind not in PATH_SHAPES:
        raise ValueError(f"unknown path {kind!r}; choose one of {PATH_SHAPES}")
    t = _as_times(t)
    out = np.zeros((t.size, 9))
    if kind == "hover":
        return out
    shape = {"circle": lambda: _Circle(radius), "line": lambda: _Figure8(radius, 0.0),
             "figure8": lambda: _Figure8(radius, radius)}[kind]()
    # no ramp down: the end is pushed past every episode
    th, dth, ddth = _ramped_angle(np.maximum(t, 0.0), np.inf, PATH_RAMP, speed / radius)
    c, v, a = _curve_state(shape, th, dth, ddth)
    c = c - shape(np.zeros(1))[0]
    sign = np.array([-1.0 if mirror_x else 1.0, 1.0])
    out[:, 0:2], out[:, 3:5], out[:, 6:8] = c * sign, v * sign, a * sign
    return out


# the reach of each path shape in units of its radius, (x, y) low and high (c(theta) - c(0) of the shapes above)
_PATH_REACH = {"hover": ((0, 0), (0, 0)), "circle": ((-2, -1), (0, 1)), "line": ((-1, 0), (1, 0)),
               "figure8": ((-1, -0.5), (1, 0.5))}


def path_box(kind: str, radius: float, mirror_x: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (3,) corners of the box a :func:`path_offsets` path of ``kind`` and ``radius`` stays in."""
    lo, hi = _PATH_REACH[kind]
    lo, hi = np.array([*lo, 0.0]) * radius, np.array([*hi, 0.0]) * radius
    if mirror_x:
        lo[0], hi[0] = -hi[0], -lo[0]
    return lo, hi


# --------------------------------------------------------------------------- registry
TRAJECTORY_NAMES = (
    "hover",
    "circle",
    "ellipse",
    "figure8",
    "hover_point",
    "circle_loop",
    "ellipse_loop",
    "figure8_loop",
    "random",
)


def make_trajectory(name: str, **kwargs) -> Trajectory:
    """Build a named trajectory (see the module docstring); kwargs go to its class.

    ``hover``/``circle``/``ellipse``/``figure8``: :class:`PhasedTrajectory`;
    ``*_point``/``*_loop``: :class:`LoopTrajectory`; ``random``: :class:`RandomTrajectory`
    (``num_worlds=N, rng=generator``).
    """
    if name in ("hover", "circle", "ellipse", "figure8"):
        return PhasedTrajectory(shape=name, **kwargs)
    if name == "hover_point":
        return LoopTrajectory(shape="hover", **kwargs)
    if name in ("circle_loop", "ellipse_loop", "figure8_loop"):
        return LoopTrajectory(shape=name[: -len("_loop")], **kwargs)
    if name == "random":
        return RandomTrajectory(**kwargs)
    raise ValueError(f"unknown trajectory {name!r}; choose one of {TRAJECTORY_NAMES}")


__all__ = [
    "Trajectory",
    "PhasedTrajectory",
    "LoopTrajectory",
    "RandomTrajectory",
    "TRAJECTORY_NAMES",
    "make_trajectory",
    "path_offsets",
    "path_box",
    "PATH_SHAPES",
    "ARENA_HALF_EXTENT",
    "ARENA_HEIGHT",
]
