"""Independent oracle for tests/test_task_meaning.py: the env docstrings' formulas in plain numpy.

Nothing here calls the task layer (``splitflyer_env.envs``); the reference comes from
``splitflyer_env.trajectories`` at the documented time, geometry from the parameter dataclasses.
"""

from __future__ import annotations

import math

import numpy as np

from splitflyer_env.trajectories import RandomTrajectory, make_trajectory

DT = 0.01  # s, agent period at the default control_hz = 100
PHASED = ("hover", "circle", "ellipse", "figure8")
VELOCITY_CUTOFF_HZ = 15.0  # FlightRig's documented default low-pass on the mocap finite difference


def rot(q) -> np.ndarray:
    """Body -> world rotation of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def euler_zyx(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    R = rot(q)
    return (math.atan2(R[2, 1], R[2, 2]), math.asin(max(-1.0, min(1.0, -R[2, 0]))), math.atan2(R[1, 0], R[0, 0]))


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def floor_height(params) -> float:
    """CoM height with the lowest foot on the floor, upright (m)."""
    return float(-np.min(np.asarray(params.feet)[:, 2]))


def lowest_foot(params, state) -> float:
    """z of the lowest foot in the world frame (m) for the true state (position, quaternion)."""
    R = rot(state.quaternion)
    return float(state.position[2] + np.min(np.asarray(params.feet) @ R[2]))


class Reference:
    """p_ref(t), v_ref(t) of a task as the docstrings define it.

    hover: the fixed ``hover_position``; track: ``make_trajectory(trajectory)`` (phased flights
    take off from the CoM height on the floor); ``random``: the reference is the first draw
    from the episode's ``np_random`` (seeded like ``reset(seed=seed)``).
    """

    def __init__(self, task, params, hover_position=(0.0, 0.0, 1.0), trajectory=None, seed=None):
        if task == "hover":
            hp = np.asarray(hover_position, dtype=float)
            self._fn = lambda t: (hp.copy(), np.zeros(3))
            return
        if trajectory == "random":
            tr = RandomTrajectory(1, rng=np.random.default_rng(999))
            tr.resample([0], np.random.default_rng(seed))
        else:
            kw = {"start_z": floor_height(params)} if trajectory in PHASED else {}
            tr = make_trajectory(trajectory, **kw)

        def fn(t):
            p, v, _ = tr(np.array([t]))
            return p[0], v[0]

        self._fn = fn

    def p(self, t) -> np.ndarray:
        return self._fn(t)[0]

    def v(self, t) -> np.ndarray:
        return self._fn(t)[1]


def hover_action(params, quad: bool, action_type: str) -> np.ndarray:
    """a_hover from the documented action maps: 0 in every action type (motor: (a + 1) m g / n;
    thrust_torque: collective (a + 1) m g; residual: 0 is the baseline; residual_acceleration: 3
    channels, 0 is the baseline)."""
    if action_type == "residual_acceleration":
        return np.zeros(3)
    return np.zeros((4 if quad else 2) if action_type == "motor" else (4 if quad else 3))


def motor_thrust(params, quad: bool, a) -> np.ndarray:
    """The documented motor map: (a + 1) m g / n_rotors, N (before the motor's saturation)."""
    return (np.asarray(a, dtype=float) + 1.0) * params.weight / (4 if quad else 2)


def thrust_torque_scale(params, quad: bool) -> tuple[np.ndarray, np.ndarray]:
    """(offset, scale) of the documented thrust_torque map: u = offset + scale * a (N, N m)."""
    W, fmax, l = params.weight, params.max_thrust, params.arm_length
    if quad:
        return np.array([W, 0, 0, 0]), np.array([W, l * fmax / 2, l * fmax / 2, params.torque_coeff * fmax])
    return np.array([W, 0, 0]), np.array([W, l * fmax / 4, l * fmax / 4])


def rewards(position, quaternion, p_ref, a_clipped, a_hov, tracking_scale, effort_weight, tilt_weight) -> dict:
    """The docstring's reward terms from the true state."""
    dist = float(np.linalg.norm(np.asarray(position) - p_ref))
    zz = rot(quaternion)[2, 2]  # z_b . e_3
    track = math.exp(-dist / tracking_scale)
    effort = -effort_weight * float(np.mean((np.asarray(a_clipped, dtype=float) - a_hov) ** 2))
    tilt = -tilt_weight * (1.0 - zz)
    return {"reward_tracking": track, "reward_effort": effort, "reward_tilt": tilt,
            "reward": track + effort + tilt, "position_error": dist}


class VelocityFilter:
    """Ground-station velocity: first-order low-pass (15 Hz) of mocap finite differences, 0 at reset."""

    def __init__(self, p0, dt=DT, cutoff_hz=VELOCITY_CUTOFF_HZ):
        self.alpha = 1.0 - math.exp(-2 * math.pi * cutoff_hz * dt)
        self.dt = dt
        self.last = np.array(p0, dtype=float)
        self.v = np.zeros(3)

    def update(self, p) -> np.ndarray:
        p = np.asarray(p, dtype=float)
        self.v = self.v + self.alpha * ((p - self.last) / self.dt - self.v)
        self.last = p
        return self.v


def lag_command(f0, f1, tau, dt=DT) -> np.ndarray:
    """The constant command c that a first-order motor (time constant tau) followed from f0 to f1 in dt."""
    e = math.exp(-dt / tau)
    return (np.asarray(f1) - e * np.asarray(f0)) / (1.0 - e)


def allocation(params) -> np.ndarray:
    """(4, 4) quad wrench map: (T, M) = A f, M = sum r_i x f_i e_3 + delta_i c f_i e_3."""
    r = np.asarray(params.rotor_positions)
    return np.stack([np.ones(4), r[:, 1], -r[:, 0], np.asarray(params.rotor_dirs) * params.torque_coeff])


def assert_covers(values, lo, hi, name, frac=0.6):
    """All values in [lo, hi] and their spread covers at least ``frac`` of the range."""
    v = np.asarray(values, dtype=float)
    tol = 1e-12 * max(1.0, abs(lo), abs(hi))
    assert np.all(v >= lo - tol) and np.all(v <= hi + tol), f"{name}: {v.min()}..{v.max()} outside [{lo}, {hi}]"
    if hi > lo:
        assert v.max() - v.min() >= frac * (hi - lo), f"{name}: spread {v.min()}..{v.max()} covers too little of [{lo}, {hi}]"
