"""The paper's flight experiments as reusable, seeded scenarios returning logged arrays.

=======================  =================================================================
scenario                 what (paper, "Flight experiments")
=======================  =================================================================
:func:`quad_flight`      quadcopter, 25 s: take-off, hover, ellipse, landing
:func:`bicopter_flight`  bicopter on the spinning launch platform (10 rad/s), 25 s: take-off,
                         hover, circle, landing (the paper flies it three times)
:func:`hand_throw`       bicopter released in the air spinning at 26 rad/s with tilt and
                         velocity; must recover to a hover
:func:`sequential`       quadcopter flies and lands, is split, both bicopters take off from
                         launch platforms one after the other, fly together, land
=======================  =================================================================

Every scenario runs the modules' flight software (:class:`~.controllers.stack.FlightStack`:
mode detection + the paper's laws) on a :class:`~.rig.FlightRig` with the default sensors
(noise, latency, gyro saturation) and physics (rotor drag, motor lag, ground effect; ``physics=`` picks the
:class:`~splitflyer_env.params.PhysicsModel`) on, plus the documented
lab disturbance :class:`Disturbance` (random air-flow forces), seeded by ``seed``.
Trajectory sizes and timings: :mod:`splitflyer_env.trajectories`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import libm
from ..controllers.bicopter import BicopterGains
from ..controllers.mode import BICOPTER
from ..controllers.quad import QuadGains
from ..controllers.stack import FlightStack
from ..disturbance import LAB_DISTURBANCE, Disturbance
from ..disturbance import DisturbanceProcess as _DisturbanceProcess
from ..params import BicopterParams, PhysicsModel, QuadParams
from ..rig import FlightRig
from ..sensors import SensorParams
from ..sim import quat_from_euler, quat_to_rot, yaw_of
from ..split import split_quad_state
from ..trajectories import LoopTrajectory, PhasedTrajectory, Trajectory, make_trajectory

CONTROL_HZ = 100
PLATFORM_SPIN = 10.0  # rad/s, paper: launch platform ~10 rad/s
HAND_THROW_SPIN = 26.0  # rad/s, paper: hand throw ~26 rad/s
PREROLL = 1.0  # s on the platform / in hand with idle motors before take-off (spin-up, mode detection)
LANDED_TAIL = 2.0  # s logged after the reference has landed (touchdown, then motors idle)
TOUCHDOWN_HEIGHT = 0.03  # m above the resting CoM height at which the motors are cut after landing (a <0.8 m/s drop)
TOUCHDOWN_TIMEOUT = 2.0  # s after the landing reference ends, motors cut regardless
LAND_SINK_RATE = 0.3  # m/s, reference descent below the floor after the landing phase (beats the ground-effect cushion)
GROUND_EFFECT = True  # take-off and landing near the floor: the simulator's ground-effect model is on


def _sim_options(physics: PhysicsModel | None) -> dict:
    """Simulator options of a scenario rig.

    ``physics=None`` (default): the scenarios as they have always flown, the paper's idealised
    model with the ground effect on (:data:`GROUND_EFFECT`, Crazyflie fit). A
    :class:`~splitflyer_env.params.PhysicsModel` is used exactly as given (its own ground-effect
    switch and law), e.g. ``PhysicsModel.full()``.
    """
    if physics is None:
        return dict(ground_effect=GROUND_EFFECT)
    if not isinstance(physics, PhysicsModel):
        raise ValueError(f"physics must be a PhysicsModel or None, got {physics!r}")
    return dict(physics=physics)


@dataclass
class FlightLog:
    """Logged arrays of one scenario run (control rate; time axis first, then worlds).

    t (T,) s since the start of the run; position, reference (T, N, 3) m (true CoM, p_d);
    velocity (T, N, 3) m/s; xi (T, N, 2) true reduced attitude; xi_d, xi_filtered, xi_tilde
    (T, N, 2) rad of the (first module's) bicopter law; torque_active (T, N) bool;
    yaw_rate (T, N) true body yaw rate rad/s; mode (T, N, n_modules) law of each module;
    armed, airborne (T, N) bool; thrust (T, N) commanded total thrust of the bicopter law, N;
    crashed (N,) bool. ``flight`` (T,) marks the samples between take-off command and landing
    (the window of the paper's metrics). The log carries what it flew: ``trajectory`` (the
    reference, in time since arming), ``t_arm`` (N,) the arming time of each world (s since the
    start of the run) and ``rest_height`` the vehicle's CoM height standing on its feet, so a
    report needs nothing from the scenario that made it (:meth:`phase_window`).
    ``board_tilt_error`` (T, N, n_imu): with ``attitude_source="onboard"``, the angle between the
    true body z axis and each board's estimate of it, rad (None otherwise).
    """

    name: str
    vehicle: str
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    reference: np.ndarray
    xi: np.ndarray
    xi_d: np.ndarray
    xi_filtered: np.ndarray
    xi_tilde: np.ndarray
    torque_active: np.ndarray
    yaw_rate: np.ndarray
    mode: np.ndarray
    armed: np.ndarray
    airborne: np.ndarray
    thrust: np.ndarray
    crashed: np.ndarray
    flight: np.ndarray
    meta: dict = field(default_factory=dict)
    trajectory: Trajectory | None = None
    t_arm: np.ndarray | None = None
    rest_height: float = 0.0
    board_tilt_error: np.ndarray | None = None

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else 1.0 / CONTROL_HZ

    def phase_window(self, first: str, last: str | None = None, world: int = 0) -> np.ndarray:
        """(T,) mask of the samples from the start of phase ``first`` to the end of phase ``last``
        (default: ``first``) of the log's phased trajectory, in world ``world``'s time since arming.

        Phases: ``PhasedTrajectory.phases`` ("takeoff", "hover", "loop", "hover_after", "landing").
        """
        if not isinstance(self.trajectory, PhasedTrajectory):
            raise ValueError(f"log {self.name!r} has no phased trajectory (it flew {type(self.trajectory).__name__})")
        phases = self.trajectory.phases
        for name in (first, last or first):
            if name not in phases:
                raise ValueError(f"unknown phase {name!r}; phases are {list(phases)}")
        t = self.t - self.t[0]
        t0 = float(self.t_arm[world])
        return (t >= t0 + phases[first][0]) & (t < t0 + phases[last or first][1])


def _rest_height(params) -> float:
    """CoM height of a vehicle standing on its feet, m."""
    return float(-np.min(params.feet[:, 2]))


def _run(name, rig: FlightRig, stack: FlightStack, traj: Trajectory, t_start, t_end, t_total,
         disturbance: Disturbance, rng: np.random.Generator, yaw_d=0.0, meta=None) -> FlightLog:
    """Fly ``traj`` from ``t_start`` (arming) to ``t_end`` (reference landed, motors idle after).

    ``t_start``/``t_end`` may be (N,) per world. Logs ``t_total`` seconds at the control rate.
    """
    n = rig.num_worlds
    dt = 1.0 / CONTROL_HZ
    steps = int(round(t_total * CONTROL_HZ))
    t_start = np.broadcast_to(np.asarray(t_start, dtype=float), (n,))
    t_end = np.broadcast_to(np.asarray(t_end, dtype=float), (n,))
    dist = _DisturbanceProcess(disturbance, n, rng, dt)
    rest_z = _rest_height(rig.params)
    buf = {k: [] for k in ("position", "velocity", "reference", "xi", "xi_d", "xi_filtered", "xi_tilde",
                           "torque_active", "yaw_rate", "mode", "armed", "thrust")}
    bi = stack.modules[0]  # the (first) module's flight software: its bicopter law's state
    landed = np.zeros(n, dtype=bool)
    tilt_err = [] if rig.attitude_source == "onboard" else None
    for k in range(steps):
        t = k * dt
        # touchdown: once the reference has landed, the motors are cut when the CoM is within
        # TOUCHDOWN_HEIGHT of its resting height (ground effect can hold it a few cm up), or
        # TOUCHDOWN_TIMEOUT s later at the latest
        z = rig.sim.position[:, 2]
        landed |= (t >= t_end) & ((z < rest_z + TOUCHDOWN_HEIGHT) | (t >= t_end + TOUCHDOWN_TIMEOUT))
        armed = (t >= t_start) & ~landed
        p_d, v_d, a_d = traj(np.maximum(t - t_start, 0.0))
        # after the landing reference: keep descending at LAND_SINK_RATE into the floor until touchdown
        sink = np.clip(t - t_end, 0.0, None) * LAND_SINK_RATE
        p_d[:, 2] -= sink
        v_d[:, 2] -= np.where(t >= t_end, LAND_SINK_RATE, 0.0)
        rig.set_external_acceleration(dist.step())
        buf["reference"].append(p_d)
        buf["position"].append(rig.sim.position.copy())
        buf["velocity"].append(rig.sim.velocity.copy())
        buf["xi"].append(rig.sim.xi())
        buf["yaw_rate"].append(rig.sim.body_rates[:, 2].copy())
        if tilt_err is not None:
            z_true = quat_to_rot(rig.sim.quaternion)[:, :, 2]
            z_est = quat_to_rot(rig.attitude_estimate)[..., 2]
            tilt_err.append(libm.arccos(np.clip(np.einsum("ni,nki->nk", z_true, z_est), -1.0, 1.0)))
        stack.step(rig, p_d, v_d, a_d, yaw_d, armed)
        buf["xi_d"].append(bi.xi_d.copy())
        buf["xi_filtered"].append(bi.xi_filtered.copy())
        buf["xi_tilde"].append(bi.xi_tilde.copy())
        buf["torque_active"].append(bi.torque_active & armed & (stack.modules[0].mode == BICOPTER))
        buf["thrust"].append(bi.total_thrust.copy())
        buf["mode"].append(stack.mode)
        buf["armed"].append(armed)
    arr = {k: np.array(v) for k, v in buf.items()}
    t = np.arange(steps) * dt
    flight = (t[:, None] >= t_start[None]) & (t[:, None] < t_end[None])
    return FlightLog(
        name=name,
        vehicle=rig.params.name if isinstance(rig.params, BicopterParams) else "Quadcopter",
        t=t,
        airborne=arr["position"][..., 2] > rest_z + 0.05,
        crashed=rig.sim.crashed.copy(),
        flight=flight.all(axis=1),
        meta=dict(meta or {}),
        trajectory=traj,
        t_arm=np.array(t_start, dtype=float),
        rest_height=rest_z,
        board_tilt_error=None if tilt_err is None else np.array(tilt_err),
        **arr,
    )


def _sensor_rng(seed) -> tuple[np.random.Generator, np.random.Generator]:
    ss = np.random.SeedSequence(seed)
    a, b = ss.spawn(2)
    return np.random.default_rng(a), np.random.default_rng(b)


# ----------------------------------------------------------------------------- scenarios
def quad_flight(seed: int = 0, num_worlds: int = 1, trajectory: str = "ellipse", time_scale: float = 1.0,
                quad_gains: QuadGains | None = None, params: QuadParams | None = None,
                sensors: SensorParams | None = None, disturbance: Disturbance | None = None,
                attitude_source: str = "mocap", physics: PhysicsModel | None = None) -> FlightLog:
    """Paper's quadcopter flight: 25 s take-off, hover, ellipse, landing (decentralised law).

    ``time_scale`` < 1 shortens every phase (for quick tests). ``attitude_source``: the quad
    law's attitude from mocap (default) or from each board's own estimator (``"onboard"``, the
    paper's setup: mocap gave only position and yaw; see :class:`~splitflyer_env.rig.FlightRig`).
    ``physics``: the simulator's :class:`~splitflyer_env.params.PhysicsModel` (default None: see
    :func:`_sim_options`), as in every scenario here.
    """
    params = params if params is not None else QuadParams()
    z0 = _rest_height(params)
    traj = _scaled(make_trajectory(trajectory, start_z=z0), time_scale)
    rng_s, rng_d = _sensor_rng(seed)
    rig = FlightRig(params, num_worlds, sensors=sensors, rng=rng_s, attitude_source=attitude_source,
                    **_sim_options(physics))
    rig.reset(position=traj.takeoff_position())
    stack = FlightStack(params, num_worlds, quad_gains=quad_gains, attitude_source=attitude_source)
    t0 = PREROLL * time_scale
    return _run("quad_" + trajectory, rig, stack, traj, t0, t0 + traj.duration, t0 + traj.duration + LANDED_TAIL,
                disturbance if disturbance is not None else LAB_DISTURBANCE, rng_d,
                meta=dict(seed=seed, trajectory=trajectory, time_scale=time_scale, attitude_source=attitude_source))


def bicopter_flight(spin_dir: int = 1, seed: int = 0, num_worlds: int = 1, trajectory: str = "circle",
                    time_scale: float = 1.0, gains: BicopterGains | None = None,
                    params: BicopterParams | None = None, sensors: SensorParams | None = None,
                    disturbance: Disturbance | None = None, platform_spin: float = PLATFORM_SPIN,
                    center=None, physics: PhysicsModel | None = None) -> FlightLog:
    """Paper's bicopter flight: on the launch platform spun to ``platform_spin`` rad/s for 1 s
    with idle motors (mode detection), then 25 s take-off, hover, circle, landing."""
    params = params if params is not None else BicopterParams(spin_dir=spin_dir)
    if params.spin_dir != spin_dir:
        raise ValueError(f"spin_dir={spin_dir} but params is {params.name} (delta={params.spin_dir})")
    z0 = _rest_height(params)
    kw = {} if center is None else dict(center=center)
    traj = _scaled(make_trajectory(trajectory, start_z=z0, **kw), time_scale)
    rng_s, rng_d = _sensor_rng(seed)
    rig = FlightRig(params, num_worlds, sensors=sensors, rng=rng_s, **_sim_options(physics))
    rig.reset(position=traj.takeoff_position(), on_platform=True, platform_target=spin_dir * platform_spin)
    stack = FlightStack(params, num_worlds, bicopter_gains=gains)
    t0 = PREROLL
    return _run(f"bicopter_{'cw' if spin_dir == 1 else 'ccw'}_{trajectory}", rig, stack, traj, t0, t0 + traj.duration,
                t0 + traj.duration + LANDED_TAIL, disturbance if disturbance is not None else LAB_DISTURBANCE, rng_d,
                meta=dict(seed=seed, spin_dir=spin_dir, trajectory=trajectory, time_scale=time_scale,
                          platform_spin=platform_spin))


def hand_throw(spin_dir: int = 1, seed: int = 0, num_worlds: int = 1, duration: float = 10.0,
               spin: float = HAND_THROW_SPIN, tilt: float = 0.15, velocity=(0.5, -0.3, 0.6),
               position=(0.0, 0.0, 1.2), gains: BicopterGains | None = None, params: BicopterParams | None = None,
               sensors: SensorParams | None = None, disturbance: Disturbance | None = None,
               physics: PhysicsModel | None = None) -> FlightLog:
    """Hand throw: released at ``position`` spinning at ``spin`` rad/s, tilted by ``tilt`` rad
    (about a random horizontal axis per world) and moving at ``velocity`` m/s, motors idle; the
    controller arms after 0.1 s (mode detected) and must recover to a hover at the release point.
    """
    params = params if params is not None else BicopterParams(spin_dir=spin_dir)
    rng_s, rng_d = _sensor_rng(seed)
    axis_angle = rng_d.uniform(0, 2 * np.pi, num_worlds)
    s_axis, c_axis = libm.sincos(axis_angle)
    q = quat_from_euler(tilt * c_axis, tilt * s_axis, rng_d.uniform(-np.pi, np.pi, num_worlds))
    rig = FlightRig(params, num_worlds, sensors=sensors, rng=rng_s, **_sim_options(physics))
    rig.reset(position=position, velocity=velocity, quaternion=q, body_rates=(0.0, 0.0, spin_dir * spin),
              thrusts=(0.5 * 0.3 * params.weight,) * 2)
    stack = FlightStack(params, num_worlds, bicopter_gains=gains)
    traj = LoopTrajectory("hover", center=position, duration=duration)
    t0 = 0.1
    return _run(f"hand_throw_{'cw' if spin_dir == 1 else 'ccw'}", rig, stack, traj, t0, duration + 1.0, duration,
                disturbance if disturbance is not None else LAB_DISTURBANCE, rng_d,
                meta=dict(seed=seed, spin_dir=spin_dir, spin=spin, tilt=tilt, velocity=list(velocity)))


@dataclass
class SequentialLog:
    """The sequential experiment: quad log, then the two bicopters' logs on one time axis
    (``cw.t``/``ccw.t`` start at ``t_split``)."""

    quad: FlightLog
    cw: FlightLog
    ccw: FlightLog
    t_split: float
    meta: dict = field(default_factory=dict)


def sequential(seed: int = 0, time_scale: float = 1.0, second_takeoff_delay: float = 4.0,
               bicopter_gains: BicopterGains | None = None, quad_gains: QuadGains | None = None,
               sensors: SensorParams | None = None, disturbance: Disturbance | None = None,
               physics: PhysicsModel | None = None) -> SequentialLog:
    """Quadcopter flies (take-off, hover, landing: 12 s) and lands; it is split on the floor
    (:func:`split_quad_state`) and a person puts each module on its launch platform, CW at
    x = -0.4 m, CCW at x = +1.0 m; the CW bicopter takes off, the CCW one
    ``second_takeoff_delay`` s later; both hover and fly a 0.3-m circle (centres x = -0.7 and
    +0.7 m, so the circles stay 0.8 m apart) and land together (the paper: "simultaneously ... for over 20 s")."""
    qp = QuadParams()
    dist = disturbance if disturbance is not None else LAB_DISTURBANCE
    z0q = _rest_height(qp)
    s = time_scale
    quad_traj = PhasedTrajectory("hover", start_z=z0q, t_takeoff=3 * s, t_hover_before=4 * s, t_loop=0.0,
                                 t_hover_after=2 * s, t_landing=3 * s)
    ss = np.random.SeedSequence(seed)
    seeds = ss.spawn(3)
    rng_q = [np.random.default_rng(x) for x in seeds[0].spawn(2)]
    rig_q = FlightRig(qp, 1, sensors=sensors, rng=rng_q[0], **_sim_options(physics))
    rig_q.reset(position=quad_traj.takeoff_position())
    stack_q = FlightStack(qp, 1, quad_gains=quad_gains)
    t0 = PREROLL * s
    quad = _run("sequential_quad", rig_q, stack_q, quad_traj, t0, t0 + quad_traj.duration,
                t0 + quad_traj.duration + LANDED_TAIL, dist, rng_q[1])
    parts = split_quad_state(rig_q.sim.state, qp)
    t_split = float(quad.t[-1] + quad.dt)
    delay = second_takeoff_delay * s
    logs = {}
    for key, params, state, x0, rng_seed, start_delay in (
        ("cw", qp.cw, parts.cw, -0.4, seeds[1], 0.0),
        ("ccw", qp.ccw, parts.ccw, 1.0, seeds[2], delay),
    ):
        z0 = _rest_height(params)
        # hover waits for the other module so that both loop and land together
        traj = PhasedTrajectory("circle", center=(x0 - 0.3, 0.0, 1.0), radius=0.3, start_z=z0, t_takeoff=3 * s,
                                t_hover_before=3 * s + (delay - start_delay), t_loop=14 * s, t_hover_after=3 * s,
                                t_landing=3 * s)
        rs = [np.random.default_rng(x) for x in rng_seed.spawn(2)]
        rig = FlightRig(params, 1, sensors=sensors, rng=rs[0], **_sim_options(physics))
        yaw = float(yaw_of(state[0, 6:10]))  # the person keeps the module's heading
        rig.reset(position=traj.takeoff_position(), quaternion=(math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)),
                  thrusts=state[0, 13:], on_platform=True, platform_target=params.spin_dir * PLATFORM_SPIN)
        stack = FlightStack(params, 1, bicopter_gains=bicopter_gains)
        t_arm = PREROLL + start_delay
        log = _run(f"sequential_{key}", rig, stack, traj, t_arm, t_arm + traj.duration,
                   PREROLL + delay + traj.duration - (delay - start_delay) + LANDED_TAIL,
                   dist, rs[1])
        log.t = log.t + t_split
        logs[key] = log
    return SequentialLog(quad=quad, cw=logs["cw"], ccw=logs["ccw"], t_split=t_split,
                         meta=dict(seed=seed, time_scale=time_scale, second_takeoff_delay=second_takeoff_delay))


def _scaled(traj: PhasedTrajectory, s: float) -> PhasedTrajectory:
    """The same phased trajectory with every phase ``s`` times as long."""
    if s == 1.0:
        return traj
    if not (math.isfinite(s) and s > 0):
        raise ValueError(f"time_scale must be positive, got {s!r}")
    return PhasedTrajectory(traj.kind, center=traj.center, start_z=traj.start_z,
                            radius=getattr(traj.shape, "r", 0.5), axes=_axes(traj), laps=traj.laps,
                            t_takeoff=traj.t_takeoff * s, t_hover_before=traj.t_hover_before * s,
                            t_loop=traj.t_loop * s, t_hover_after=traj.t_hover_after * s,
                            t_landing=traj.t_landing * s, ramp=traj.ramp * s)


def _axes(traj):
    sh = traj.shape
    return (sh.ax, sh.ay) if hasattr(sh, "ax") else None


__all__ = [
    "FlightLog",
    "SequentialLog",
    "Disturbance",
    "LAB_DISTURBANCE",
    "quad_flight",
    "bicopter_flight",
    "hand_throw",
    "sequential",
]
