"""The one batched task engine behind every SplitFlyer env (single env = one world).

:class:`FlightTaskCore` holds a :class:`~splitflyer_env.rig.FlightRig` of N worlds and does,
for all worlds at once: reset of any subset of worlds (start state, reference, domain
randomisation, random streams), action -> command, reward and termination from the true state,
and the observation from the rig's measurement. The single env (N = 1), the Gymnasium vector env
and the stable-baselines3 adapter only arrange these calls.

Per-step order (every mode)::

    act(actions)      clip, map, one control period of the rig (physics + on-board loop)
    evaluate()        reference at the new time, reward terms, terminated / truncated (true state)
    [reset_worlds()]  worlds being (auto)reset: new start state, reference, randomisation
    sense([worlds])   the rig's mocap sample of this tick -> observations (reset worlds: initial);
                      a same-step autoreset or a masked reset samples the reset worlds again

Randomness is per world: world w's reset draws come from the ``numpy.random.Generator`` passed
for it (the single env's ``np_random``; the vector env's world-w generator), in a fixed order
(random reference, start state, domain randomisation, two stream keys), and its sensor noise and
gusts from streams keyed by those draws (:mod:`splitflyer_env.task._rng`). So world w of a batch
evolves exactly as a single env given the same generator.
"""

from __future__ import annotations

import math

import numpy as np

from .. import dynamics, onboard
from .._jit import entry_point
from .._snapshot import capture, restore
from ..controllers import firmware as FW
from ..controllers.stack import ModuleFlightSoftware, _default_map
from ..params import BicopterParams, QuadParams
from ..rig import FlightRig, Measurement
from ..sensors import SensorParams
from ..sim import NonFiniteStateError
from ..task import episode
from ..task._rng import PerWorldNormal
from ..task.observation import ObsLayout
from ..task.options import parse_reset_options
from ..task.safety import apply_safety
from ..task.terms import TC_SIZE, task_constants
from ..task.weather import Weather
from ..trajectories import make_trajectory, random_reference
from . import _kernels as K
from ._plan import (
    new_baseline_plan,
    new_period_plan,
    run_baseline_plan,
    run_baseline_plan_alone,
    run_period_plan,
    run_period_plan_alone,
)
from .config import (
    BASELINE_ACTION_TYPES,
    RESET_ARGS,
    RESET_OPTIONS,
    START_TILT,
    EnvConfig,
    _reference_starts,
    _start_box,
    check_in_arena,
    check_max_tilt,
    check_start_pose,
)

_STEP_OK = K.STEP_OK
MOTOR, THRUST_TORQUE, RESIDUAL = "motor", "thrust_torque", "residual"
RESIDUAL_ACCELERATION = "residual_acceleration"


# Episodes up to this many reference rows (655 s at 100 Hz, 4.5 MiB) keep the whole table; longer
# ones a ReferenceWindow, so memory does not grow with the episode length.
FULL_TABLE_MAX_ROWS = 1 << 16
# Rows a ReferenceWindow computes per world at a refill, before the look-ahead (fewer for big batches).
WINDOW_CHUNK_ROWS = 1024
WINDOW_MAX_CELLS = 1 << 18  # worlds x chunk rows: 18 MiB at most, plus N x (max look-ahead + 1) rows of 72 B


def reference_rows(traj, steps: np.ndarray, dt: float) -> np.ndarray:
    """(len(steps), 9) rows p, v, a of ``traj`` at times ``steps * dt``: row k is the same floats
    whichever batch it is computed in (the trajectories are element-wise in t, ``k * dt`` is one
    rounding of the same product)."""
    return np.ascontiguousarray(np.concatenate(traj(steps * dt), axis=1))


class ReferenceWindow:
    """The reference table of a long episode, a window of rows per world computed on demand.

    Row ``k`` is ``reference_rows(traj, [k], dt)`` and a look-up reads rows ``min(step, last)`` and
    ``min(step + la, last)`` of the episode's ``rows``, exactly as the whole table would (same
    floats), but only ``chunk + max(la) + 1`` rows per world are held: a world whose look-up
    leaves its window gets a new one starting at its current step (all such worlds in one call).
    """

    def __init__(self, traj, dt: float, rows: int, lookahead: np.ndarray, num_worlds: int):
        self.traj, self.dt, self.last = traj, float(dt), int(rows) - 1
        self.la = np.asarray(lookahead, dtype=np.int64)
        la_max = int(self.la.max(initial=0))
        chunk = max(32, min(WINDOW_CHUNK_ROWS, WINDOW_MAX_CELLS // num_worlds))
        self.width = chunk + la_max + 1
        self.rows = np.zeros((num_worlds, self.width, 9))
        self.base = np.full(num_worlds, -(self.width + 1), dtype=np.int64)  # no window yet
        self._all = np.arange(num_worlds)
        self._offsets = np.arange(self.width, dtype=np.int64)
        self.row0 = reference_rows(traj, np.zeros(1, dtype=np.int64), dt)[0]

    @property
    def nbytes(self) -> int:
        return self.rows.nbytes + self.base.nbytes

    def lookup(self, step: np.ndarray, ref: np.ndarray, ref_la: np.ndarray) -> None:
        """``ref[w]`` = row ``step[w]`` (p, v, a), ``ref_la[w, j]`` = p of row ``step[w] + la[j]``."""
        if not K.window_fresh(self.base, self.width, self.last, self.la, step, 0):
            self.refill(step)
        K.window_lookup(self.rows, self.base, self.last, self.la, step, ref, ref_la)

    def refill(self, step: np.ndarray) -> None:
        """A new window, starting at its step, for each world whose look-up at ``step`` would leave its own."""
        k = np.minimum(step, self.last)
        hi = np.minimum(k + (self.la.max() if self.la.size else 0), self.last)
        stale = (k < self.base) | (hi >= self.base + self.width)
        if stale.any():
            w = np.flatnonzero(stale)
            self.base[w] = k[w]
            steps = np.minimum(k[w, None] + self._offsets[None, :], self.last)
            self.rows[w] = reference_rows(self.traj, steps.reshape(-1), self.dt).reshape(len(w), self.width, 9)


_HELD_FIELDS = ("position", "velocity", "rotation", "xi", "gyro", "psi")  # what the ground tick and the observation read


def _zero_measurement(n: int, n_imu: int) -> Measurement:
    """A measurement of ``n`` worlds, all zeros, whose rows are filled before they are read."""
    return Measurement(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((n, 2)),
                       np.zeros((n, n_imu, 3)), np.zeros(n))


class FlightTaskCore:
    """Batched task engine: N worlds of one vehicle, task, action type (see module docstring).

    Attributes (leading world axis N): ``obs`` (N, obs_dim) float32 observations of the last
    :meth:`sense`; ``ev`` (N, EV_SIZE) reward terms / flags of the last :meth:`evaluate`;
    ``terminated``, ``truncated`` (N,) bool; ``step_count`` (N,) control steps since reset;
    ``ref`` (N, 9) reference p, v, a at the current time; ``action`` (N, act_dim) last clipped action.

    State: :meth:`get_state` / :meth:`set_state` snapshot and restore everything that evolves
    (physics, sensors and boards, controller, reference, random streams, counters) by walking
    the engine objects (:mod:`splitflyer_env._snapshot`); pickling and ``copy.deepcopy`` rebuild
    the core from its config and restore that snapshot, so a copy continues bit for bit.

    Fault isolation: worlds never interact. A world whose state turns non-finite is frozen and
    flagged (``nonfinite``, it terminates at the next evaluation); a baseline's non-finite
    measurement rows are replaced by a placeholder for the controller and flagged likewise.
    """

    # attributes that only depend on the config (restored by building the same config, not copied)
    _STATE_CONSTANTS = ("table", "_plan", "_run_plan", "_plan_entries", "_sense")

    def __init__(self, cfg: EnvConfig, num_worlds: int):
        if not isinstance(num_worlds, (int, np.integer)) or num_worlds < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_worlds!r}")
        self.cfg = cfg
        self.N = n = int(num_worlds)
        self.params = p = cfg.params
        self.is_quad = isinstance(p, QuadParams)
        self.noise = PerWorldNormal(n)
        dr = cfg.domain_randomization
        max_latency = max(cfg.sensors.mocap_latency, dr.mocap_latency[1]) if dr is not None else None
        self.rig = FlightRig(p, n, rates=cfg.rates, sensors=cfg.sensors, rng=self.noise, max_mocap_latency=max_latency,
                             physics=cfg.physics)
        self.sim = self.rig.sim
        self.dt = cfg.control_dt
        self.max_steps = cfg.max_episode_steps
        self._all = np.arange(n, dtype=np.int64)

        # ----------------------------------------------------------- reference
        self.lookahead = np.asarray(cfg.lookahead_steps, dtype=np.int64)
        n_la = len(self.lookahead)
        self.ref = np.zeros((n, 9))
        self.ref_la = np.zeros((n, n_la, 3))
        self._random_ref = cfg.trajectory == "random"
        # tabulated reference (fixed trajectories): the whole episode's rows when that is small
        # (``table``), else a per-world window of rows computed on demand (``ref_window``)
        self.table = None
        self.ref_window = None
        if self._random_ref:
            self.traj = make_trajectory("random", num_worlds=n, rng=np.random.default_rng(0), **cfg.trajectory_kwargs)
        else:
            self.traj = make_trajectory(cfg.trajectory, **cfg.trajectory_kwargs)
            rows = self.max_steps + int(self.lookahead.max(initial=0)) + 1
            if rows <= FULL_TABLE_MAX_ROWS:
                self.table = reference_rows(self.traj, np.arange(rows), self.dt)
            else:
                self.ref_window = ReferenceWindow(self.traj, self.dt, rows, self.lookahead, n)
        self._ref_stale = True

        # ----------------------------------------------------------- actions
        self.action_type = cfg.action_type
        fmax = p.max_thrust
        n_rot = p.num_rotors
        self.n_rotors = n_rot
        if self.is_quad:
            # thrust_torque scales: collective thrust (a + 1) m g; |tau_xy| <= l fmax / 2; |tau_z| <= c fmax
            tt_scale = np.array([p.weight, 0.5 * p.arm_length * fmax, 0.5 * p.arm_length * fmax, p.torque_coeff * fmax])
            tt_offset = np.array([p.weight, 0.0, 0.0, 0.0])
            from ..controllers.quad import mixer_inverse

            self.mixer = mixer_inverse(p)
        else:
            # thrust_torque scales: collective thrust (a + 1) m g; |tau_x|, |tau_y| <= l fmax / 4
            tt_scale = np.array([p.weight, 0.25 * p.arm_length * fmax, 0.25 * p.arm_length * fmax])
            tt_offset = np.array([p.weight, 0.0, 0.0])
            self.mixer = None
        self.tt_scale, self.tt_offset = tt_scale, tt_offset
        # motor and thrust_torque (and so the residual's thrust range): the thrust channels map
        # a -> hover (1 + a) (nominal params), so action 0 holds hover, -1 is idle and 1 asks twice
        # hover (above max_thrust: the motors saturate), the multi-agent env's convention
        if self.action_type == MOTOR:
            self.act_dim = n_rot
            self.a_scale = np.full(n_rot, p.hover_thrust_per_motor)
            self.a_offset = np.full(n_rot, p.hover_thrust_per_motor)
            self.a_hover = np.zeros(n_rot)
            self.a_idle = np.full(n_rot, -1.0)
        elif self.action_type == THRUST_TORQUE:
            self.act_dim = len(tt_scale)
            self.a_scale, self.a_offset = tt_scale.copy(), tt_offset.copy()
            self.a_hover = np.zeros(self.act_dim)
            self.a_idle = np.zeros(self.act_dim)
            self.a_idle[0] = -1.0
        elif self.action_type == RESIDUAL:
            self.act_dim = len(tt_scale)
            self.a_scale = cfg.residual_scale * tt_scale
            self.a_offset = np.zeros(self.act_dim)
            self.a_hover = np.zeros(self.act_dim)
            self.a_idle = np.zeros(self.act_dim)
        else:
            # world-frame acceleration added to the reference acceleration a_d that the baseline's
            # position loop feeds forward: a = 1 asks residual_scale g more (before its saturations)
            self.act_dim = 3
            self.a_scale = np.full(3, cfg.residual_scale * p.gravity)
            self.a_offset = np.zeros(3)
            self.a_hover = np.zeros(3)
            self.a_idle = np.zeros(3)
        baseline = self.action_type in BASELINE_ACTION_TYPES
        self.residual_acceleration = self.action_type == RESIDUAL_ACCELERATION
        self.action = np.zeros((n, self.act_dim))
        # the command into the rig (thrust_torque units; motor thrusts for "motor"); with the
        # acceleration residual, prepare_action writes the residual acceleration (m/s^2) to accel
        self.u = np.zeros((n, n_rot if self.action_type == MOTOR else len(tt_scale)))
        self.accel = np.zeros((n, 3 if self.residual_acceleration else 0))
        self.base_u = np.zeros((n, len(tt_scale) if baseline else 0))
        # what prepare_action adds to offset + scale * a: the baseline command (residual) or zeros
        # (the quadcopter's baseline adds its command at every on-board tick instead)
        add_base = self.action_type == RESIDUAL and not self.is_quad
        self._base = self.base_u if add_base else np.zeros((n, self.act_dim))
        self._prepared = self.accel if self.residual_acceleration else self.u
        self.motor_u = np.zeros((n, n_rot))
        self.controller = self._make_controller() if baseline else None
        # the acceleration residual's baseline ticks in act (after the action is known) on the
        # measurement of the last sense, held here (one row per world)
        # (every row is written by the first sense, the reset's, before an act reads it)
        self._held = _zero_measurement(n, self.rig.n_imu) if self.residual_acceleration else None
        self._ref_cmd = np.zeros((n, 9 if self.residual_acceleration else 0))  # its reference with a_d shifted

        # ----------------------------------------------------------- observation / evaluation
        self.layout = ObsLayout(n_la, self.act_dim, self.base_u.shape[1])  # the module block alone
        self.obs_dim = self.layout.size
        self.obs = np.zeros((n, self.obs_dim), dtype=np.float32)
        self.ev = np.zeros((n, K.EV_SIZE))
        self.nonfinite = np.zeros(n, dtype=bool)
        self.step_count = np.zeros(n, dtype=np.int64)
        mb = self.base_u.shape[1]
        c = np.zeros(K.consts_size(mb))
        c[K.C_MAX_STEPS] = self.max_steps
        c[K.C_DT] = self.dt
        c[K.C_TASK:K.C_TASK + TC_SIZE] = task_constants(cfg)
        c[K.C_BASE:K.C_BASE + mb] = tt_offset[:mb]
        c[K.C_BASE + mb:K.C_BASE + 2 * mb] = tt_scale[:mb]
        self.consts = c
        self._no_table = np.zeros((0, 9))
        # crash flags: a view of the simulator's latched diagnostics (read each step without a copy)
        self._crashed_view = self.sim.crash_flags
        self.start_names = [cfg.start] * n

        # ----------------------------------------------------------- disturbances / randomisation
        self.dr = dr
        # wind, gusts and the report's lab air-flow force (one air volume per world)
        self.weather = Weather(dr, cfg.disturbance, n, self.dt)
        self.world_params: list[BicopterParams | QuadParams] = [p] * n
        self.world_sensors: list[SensorParams] = [cfg.sensors] * n
        self._run_plan, self._plan = self._step_plan()
        self._plan_entries = ({}, {}, {})  # [ndim][dtype] -> the step's entry point (_plan_entry)
        self._sense = self._sense_plan()

    def _step_plan(self):
        """(runner, plan) of one compiled call per env-step (:mod:`._plan`: the arguments of
        :func:`~._kernels.step_period` or :func:`~._kernels.step_baseline` after the action, views
        of the state, never rebound: a snapshot restores arrays in place), or (None, None) where
        the step takes :meth:`act` and :meth:`evaluate_sense`: a batch of parallel builds, the
        lab disturbance (drawn between the action map and the period). Below ``SOA_MIN_LANES`` worlds
        (the single env) the runners are the builds without the physics lanes' code (the same floats;
        a quarter of the first step's compile time on a cold cache)."""
        rig = self.rig
        if (self.N >= dynamics.PARALLEL_MIN_WORLDS or self.weather.disturbance is not None
                or rig._fast_period is None or rig._onboard_att):
            return None, None
        n, m = self.N, rig._meas
        alone = rig._alone  # below SOA_MIN_LANES worlds no block has lanes: the builds without their code
        measure = (rig._all, rig._mnoise, rig._heads, rig._pos_buf, rig._rot_buf, rig._psi_hist, rig.board_yaw,
                   rig._last_pos, rig._vel, rig._fresh, m.position, m.rotation, m.xi, m.psi)
        table, source = self._reference_source()
        evaluation = (table, self._no_table, *source, self.dt, self.lookahead, self.ref, self.ref_la,
                      self._crashed_view, self.nonfinite, self.consts, self.ev, self.base_u, self.obs)
        no_det, yaw0, no_rot = np.zeros(0), np.zeros(1), np.zeros((0, 3, 3))
        if self.action_type in (MOTOR, THRUST_TORQUE) or (self.action_type == RESIDUAL and not self.is_quad):
            mixer = self.mixer if (self.is_quad and self.action_type == THRUST_TORQUE) else np.zeros((0, 0))
            mode = onboard.MODE_MOTORS if (self.action_type == MOTOR or self.is_quad) else onboard.MODE_THRUST_TORQUE
            prep = (self.a_scale, self.a_offset, self._base, self.action, self._prepared, self.step_count, mixer,
                    self.motor_u, mode)
            run = run_period_plan_alone if alone else run_period_plan
            return run, new_period_plan(*prep, *rig._fast_period, *measure, *evaluation, *self._bicopter_tick())
        # residual_acceleration (both vehicles) and the quadcopter residual: step_baseline
        if self.is_quad:
            a, b = self.controller.modules
            software = a.firmware  # (unread: the bicopter law's slots)
            fw = tuple(zip(a.firmware, b.firmware))
            boards, bad = self.controller._boards, a._bad
        else:
            sw = self.controller.software
            software = sw.firmware
            fw = tuple((x, x) for x in sw.firmware)  # (unread: the quadcopter's two softwares)
            boards, bad = _default_map(n, 2), sw._bad
        held = self._held if self.residual_acceleration else _zero_measurement(n, rig.n_imu)
        ref_cmd = self._ref_cmd if self.residual_acceleration else np.zeros((n, 9))
        safety = {None: 0, "geofence": 1, "envelope": 2}[self.cfg.safety]
        args = (self.a_scale, self.a_offset, self._base, self.action, self._prepared, self.step_count, self.u,
                *rig._fast_period, *measure, *evaluation, self.is_quad, self.residual_acceleration, safety,
                np.array(self.cfg.arena, dtype=float), ref_cmd, held.position, held.velocity, held.rotation, held.xi,
                held.gyro, held.psi, *software, *fw, *boards, no_det, yaw0, np.ones(n, dtype=bool), no_rot,
                np.zeros((0, 2, 3, 3)), bad)
        return (run_baseline_plan_alone if alone else run_baseline_plan), new_baseline_plan(*args)

    def _reference_source(self):
        """(table, source) of the compiled steps' reference arguments: the evaluation's table (the
        (0, 9) placeholder without one) and ``ref_kind``, the window's ``rows``, ``base``, ``last``
        and the random trajectory's ``amp``, ``omega``, ``phase``, ``center`` (the other two
        sources' arrays: unread placeholders)."""
        n, win, tr = self.N, self.ref_window, self.traj
        no_win = (np.zeros((n, 1, 9)), np.zeros(n, dtype=np.int64), 0)
        no_random = (np.zeros((n, 3, 1)), np.zeros((n, 3, 1)), np.zeros((n, 3, 1)), np.zeros(3))
        source = ((K.REF_TABLE, *no_win, *no_random) if self.table is not None else
                  (K.REF_WINDOW, win.rows, win.base, win.last, *no_random) if win is not None else
                  (K.REF_RANDOM, *no_win, tr.amp, tr.omega, tr.phase, tr.center))
        return (self.table if self.table is not None else self._no_table), source

    def _bicopter_tick(self):
        """The compiled steps' ground-tick arguments: ``tick``, the bicopter baseline's software
        ``F, I, B, C`` and its tick's ``no_det, yaw0, armed, no_rot, bad`` (placeholders, and
        ``tick`` False, without a controller or where the tick runs in the act, with the
        residual_acceleration types)."""
        n = self.N
        if self.controller is None or self.residual_acceleration:
            return (False, np.zeros((n, 0)), np.zeros((n, 0), dtype=np.int64), np.zeros((n, 0), dtype=bool),
                    np.zeros(0), np.zeros(0), np.zeros(1), np.ones(n, dtype=bool), np.zeros((0, 3, 3)),
                    np.zeros(n, dtype=bool))
        sw = self.controller.software
        return (True, *sw.firmware, sw._no_det, sw._yaw0, sw._ones, sw._no_body, sw._bad)

    def _hold_args(self):
        """The sense kernel's ``hold`` and held-measurement arguments (:meth:`_hold`'s fields;
        zero-row placeholders, and ``hold`` False, but with the residual_acceleration types)."""
        h = self._held
        if h is None:
            return (False, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 2)),
                    np.zeros((0, self.rig.n_imu, 3)), np.zeros(0))
        return (True, *(getattr(h, name) for name in _HELD_FIELDS))

    def _sense_plan(self):
        """(kernel, arguments) of :meth:`evaluate_sense` in one compiled call
        (:func:`~._kernels.sense_serial` / ``sense_parallel`` by batch size: worlds in blocks on
        the threads), or None where it takes the Python path: the boards' own attitude
        estimators, a rig drawing its noise outside the kernels and the quadcopter residual (its
        tick is the quadcopter's). The residual_acceleration types hold the sample for the next
        act (their tick runs there)."""
        rig = self.rig
        if (rig._fast_measure is None or rig._onboard_att
                or (self.controller is not None and self.is_quad and not self.residual_acceleration)):
            return None
        n, m = self.N, rig._meas
        sim = self.sim
        table, source = self._reference_source()
        args = (sim.state, rig._all, rig._mnoise, rig._sp, rig._heads, rig._pos_buf, rig._rot_buf, rig._psi_hist,
                rig._psi, rig.board_yaw, rig._last_pos, rig._vel, rig._fresh, m.position, m.rotation, m.xi,
                rig.rng.state, m.psi, table, self._no_table, *source, self.dt, self.lookahead, self.step_count,
                self.ref, self.ref_la, rig._gyro, *self._bicopter_tick(), *self._hold_args(), self._crashed_view,
                self.nonfinite, self.action,
                self.consts, self.ev, self.base_u, self.obs)
        kernel = K.sense_parallel if n >= dynamics.PARALLEL_MIN_WORLDS else K.sense_serial
        return kernel, args

    def act_evaluate_sense(self, actions: np.ndarray) -> None:
        """:meth:`act` then :meth:`evaluate_sense` (no world resets between them): one compiled
        call where :meth:`_step_plan` allows it (the same floats as the two calls)."""
        plan = self._plan
        a = actions
        # (outside reset_worlds the per-world streams are always the kernel's to draw from)
        run = None
        if plan is not None and type(a) is np.ndarray and a.ndim <= 2:
            flags = a.flags
            if flags.c_contiguous and flags.aligned:
                run = self._plan_entries[a.ndim].get(a.dtype)
                if run is None and a.dtype.char in "fd":
                    run = self._plan_entry(a)
        if run is None:
            self.act(a)
            self.evaluate_sense()
            return
        code = run(plan, a)
        if code != _STEP_OK:
            if code == K.STEP_REFILL:  # the window's rows of the coming step first (the same rows, computed earlier)
                self.ref_window.refill(self.step_count + 1)
                code = run(plan, a)
            if code != _STEP_OK:
                self._step_error(code, a)
        if self.weather.gusts:  # the wind of the next period (nothing in this step's evaluation reads it)
            self.rig.set_wind(self.weather.step_gusts())
        self._ref_stale = False

    def _plan_entry(self, a: np.ndarray):
        """The compiled step for actions of ``a``'s ndim and dtype (C-contiguous, aligned), kept in
        ``_plan_entries[ndim][dtype]``: the build's entry point, called without numba's dispatcher, whose type
        resolution of the plan costs about as much as a tenth of the step at one world. (The entry
        point unboxes its arguments as its signature says: only arrays of that ndim, dtype and
        layout may reach it, which act_evaluate_sense checks.)"""
        entry = entry_point(self._run_plan, self._plan, a)
        self._plan_entries[a.ndim][a.dtype] = entry
        return entry

    def _step_error(self, code: int, a: np.ndarray) -> None:
        """Raise what the separate path raises for the step kernel's ``code``."""
        if code >= 0:
            self._bad_action(code, a)
        if code == K.STEP_BAD_COMMAND:
            u = self._prepared
            raise ValueError(f"command contains non-finite values: {u[~np.isfinite(u)][:4]}")
        # the tick raises its own error (it changed nothing): in the action part with the
        # acceleration residual (on the held measurement), else after the period
        if self.residual_acceleration:
            self._run_baseline(self._held, ref=self._ref_cmd)
        else:
            self._run_baseline(self.rig._meas)
        raise AssertionError(f"the step's kernel returned {code}")  # pragma: no cover

    def _bad_action(self, bad: int, a: np.ndarray) -> None:
        w, i = divmod(int(bad), self.act_dim)
        where = f"action[{i}]" if self.N == 1 else f"action[{w}, {i}]"
        raise ValueError(f"{where} is {a.reshape(-1)[bad]!r}: actions must be finite")

    # ================================================================= state
    def get_state(self) -> dict:
        """Snapshot of every evolving quantity (see the class docstring); restore with :meth:`set_state`."""
        return capture(self)

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` snapshot of a core of the same config (``ValueError`` if it
        does not fit; nothing is changed then)."""
        restore(self, state, "core")

    def __reduce__(self):
        return (FlightTaskCore, (self.cfg, self.N), self.get_state())

    def __setstate__(self, state: dict) -> None:
        self.set_state(state)

    # ================================================================= construction helpers
    def _make_controller(self):
        if self.is_quad:
            return _QuadResidualBaseline(self.params, self.N, self.cfg.rates, self.cfg.baseline_gains)
        return _BicopterResidualBaseline(self.params, self.N, self.cfg.rates, self.cfg.baseline_gains)

    # ================================================================= reset
    def reset_worlds(self, worlds, rngs, options: dict | None = None) -> None:
        """Start new episodes in ``worlds`` (indices), drawing from ``rngs[j]`` for ``worlds[j]``.

        ``options`` (see :data:`~splitflyer_env.envs.config.RESET_OPTIONS`) override the drawn
        start; each value is one value for all these worlds or one row per world of the batch.
        """
        idx = np.asarray(worlds, dtype=np.int64).reshape(-1)
        k = len(idx)
        if k == 0:
            return
        options = parse_reset_options(options, RESET_OPTIONS, unknown="raise")
        mix = self.cfg.start_mix
        if mix and "start" not in options:
            # a start mixture: each world draws its start kind (from its own rng, first), then the
            # worlds of each kind start as that kind
            kinds = np.array([int(rng.integers(len(mix))) for rng in rngs])
            rngs = list(rngs)
            for c in np.unique(kinds):
                sel = np.flatnonzero(kinds == c)
                self.reset_worlds(idx[sel], [rngs[j] for j in sel], {**options, "start": mix[c]})
            return
        start = RESET_ARGS["start"].parse(options.get("start", self.cfg.start))
        if start != self.cfg.start and start not in self.cfg.start_mix:
            # the drawn start of another start kind must fit the arena too (the config checked cfg.start and
            # every kind of a start mixture)
            rest_z = float(-np.min(self.sim.feet[:, 2]))
            a, b = _reference_starts(self.cfg.trajectory, self.traj)
            lo, hi = _start_box(start, a, rest_z)
            lo2, hi2 = _start_box(start, b, rest_z)
            check_in_arena(f"reset option start={start!r} (drawn around the reference start)", np.minimum(lo, lo2),
                           np.maximum(hi, hi2), self.cfg.arena)
            check_max_tilt(start, self.cfg.max_tilt, f"reset option start={start!r}")
        if self._random_ref:
            for w, rng in zip(idx, rngs):
                self.traj.resample([int(w)], rng)
            p0 = self.traj(np.zeros(self.N))[0][idx]
        elif self.table is not None:
            p0 = np.broadcast_to(self.table[0, 0:3], (k, 3))
        else:
            p0 = np.broadcast_to(self.ref_window.row0[0:3], (k, 3))
        pos = np.empty((k, 3))
        vel = np.empty((k, 3))
        rpy = np.empty((k, 3))
        rates = np.empty((k, 3))
        keys = np.empty((k, 2), dtype=np.uint64)
        drs = []
        for j, rng in enumerate(rngs):
            pos[j], vel[j], rpy[j], rates[j] = episode.draw_start(rng, start, p0[j], self.params)
            drs.append(episode.draw_randomization(self.dr, rng) if self.dr is not None else None)
            keys[j] = rng.integers(0, 2**63, size=2, dtype=np.int64).astype(np.uint64)
        dkeys = None
        if self.weather.disturbance is not None:  # drawn after the others: with the disturbance off nothing changes
            dkeys = np.array([rng.integers(0, 2**63, dtype=np.int64) for rng in rngs]).astype(np.uint64)
        self._apply_overrides(options, idx, pos, vel, rpy, rates, start)
        on_platform = start == "launch_platform"
        if on_platform:
            # the platform holds the robot upright on the floor at its spin
            feet_z = -float(np.min(self.sim.feet[:, 2]))
            pos[:, 2] = feet_z
        quat = np.empty((k, 4))
        K.quat_from_euler_rows(rpy, quat)
        hover_f = self.params.hover_thrust_per_motor
        thrusts = np.zeros((k, self.n_rotors)) if on_platform else np.full((k, self.n_rotors), hover_f)
        for j, w in enumerate(idx):
            self._apply_randomization(int(w), drs[j])
        self.noise.seed_worlds(idx, keys[:, 0])
        self.weather.restart(idx, keys[:, 1], dkeys)
        with self.noise.resetting(idx):
            self.rig.reset(
                idx, position=pos, velocity=vel, quaternion=quat, body_rates=rates, thrusts=thrusts,
                on_platform=on_platform, platform_target=rates[:, 2] if on_platform else 0.0,
            )
        self.rig.set_wind(self.weather.wind_const[idx], idx)
        self.step_count[idx] = 0
        self.action[idx] = self.a_idle if on_platform else self.a_hover
        self.nonfinite[idx] = False
        for w in idx:
            self.start_names[int(w)] = start
        if self.controller is not None:
            self.controller.reset(idx)
            self.base_u[idx] = 0.0
        self._ref_stale = True

    def _apply_overrides(self, options, idx, pos, vel, rpy, rates, start=None) -> None:
        """Write the reset options into the drawn start (rows of ``idx``); refuse impossible or
        ignored ones (:data:`~splitflyer_env.envs.config.RESET_ARGS`, :func:`check_start_pose`)."""
        def value(name, shape):
            spec = RESET_ARGS[name]
            v = spec.parse(options[name], rows=self.N)
            if v.shape == shape:
                return np.broadcast_to(v, (len(idx), *shape))
            return v[idx]

        given = [n for n in ("position", "velocity", "tilt", "yaw", "yaw_rate") if n in options]
        if not given:
            return
        if start == "launch_platform":
            # the platform holds the robot still and upright on the floor: refuse what it would drop
            feet_z = -float(np.min(self.sim.feet[:, 2]))
            if "position" in options and np.any(np.abs(value("position", (3,))[:, 2] - feet_z) > 1e-9):
                raise ValueError(f"reset option position with start='launch_platform': the platform holds the robot on "
                                 f"the floor, so z must be its resting height {feet_z:.6g} m (x, y are used), got "
                                 f"{options['position']!r}")
            for name, shape in (("velocity", (3,)), ("tilt", (2,))):
                if name in options and np.any(value(name, shape) != 0.0):
                    raise ValueError(f"reset option {name} with start='launch_platform' must be zero (the platform "
                                     f"holds the robot still and upright until it lifts off), got {options[name]!r}")
        if "position" in options:
            pos[:] = value("position", (3,))
        if "velocity" in options:
            vel[:] = value("velocity", (3,))
        if "tilt" in options:
            rpy[:, 0:2] = value("tilt", (2,))
        if "yaw" in options:
            rpy[:, 2] = value("yaw", ())
        if "yaw_rate" in options:
            rates[:, 2] = value("yaw_rate", ())
        if start == "launch_platform":  # checked where the platform will hold it
            pos, rpy = pos.copy(), rpy.copy()
            pos[:, 2] = -float(np.min(self.sim.feet[:, 2]))
            rpy[:, 0:2] = 0.0
        check_start_pose(pos, rpy, vel, self.sim.feet, self.cfg.arena, self.cfg.max_tilt, given, START_TILT[start])

    # ----------------------------------------------------------------- domain randomisation
    def _apply_randomization(self, w: int, d: dict | None) -> None:
        if d is None:
            return
        wp, ws = episode.randomized_episode(self.params, self.cfg.sensors, d)
        self.rig.set_params(wp, [w])
        self.world_params[w] = wp
        self.rig.set_sensor_params(ws, [w])
        self.world_sensors[w] = ws
        self.weather.set_draw(w, d)

    # ================================================================= stepping
    def act(self, actions: np.ndarray) -> None:
        """Validate, clip and apply ``actions`` (N, act_dim) for one control period.

        A single world may pass a 1-D (act_dim,) float32 / float64 array (no copy made).
        """
        a = actions
        if type(a) is not np.ndarray or a.dtype.char not in "fd" or not a.flags.c_contiguous:
            a = np.ascontiguousarray(a, dtype=np.float64)
        if a.ndim == 1:
            bad = K.prepare_action_1(a, self.a_scale, self.a_offset, self._base, self.action, self._prepared,
                                     self.step_count)
        else:
            bad = K.prepare_action(a, self.a_scale, self.a_offset, self._base, self.action, self._prepared,
                                   self.step_count)
        if bad >= 0:
            self._bad_action(bad, a)
        if self.residual_acceleration:
            # the baseline's ground tick on the last sense's measurement, its reference acceleration
            # a_d plus the residual: the command the rig flies (the quadcopter's on-board attitude
            # loop gets du = self.u, which stays zero: nothing writes it in this mode)
            if self.cfg.safety is not None:  # the arena's barrier (and the tube) on what the residual adds (task.safety)
                apply_safety(self.cfg.safety, self.accel, self._held.position, self._held.velocity, self.ref,
                             self.cfg.arena)
            r = self._ref_cmd
            r[:] = self.ref
            r[:, 6:9] += self.accel
            self._run_baseline(self._held, ref=r)
            if not self.is_quad:
                self.u[:] = self.base_u
        accel = self.weather.step_disturbance()
        if accel is not None:  # held over the control period, as in the paper scenarios
            self.rig.set_external_acceleration(accel)
        try:
            # the rig's control period on the core's own command arrays (C-contiguous, of the
            # mode's shape: the rig's step_motors / step_thrust_torque checks cannot fail here)
            if self.action_type == MOTOR:
                self.rig._run(onboard.MODE_MOTORS, self.u)
            elif self.controller is not None and self.is_quad:
                # the baseline's attitude loop runs at every on-board tick (compiled, inside the
                # control period); the residual is held
                self.controller.step(self.rig, self.u)
            elif self.is_quad:
                K.mix(self.u, self.mixer, self.motor_u)
                self.rig._run(onboard.MODE_MOTORS, self.motor_u)
            else:  # the bicopter's (T, tau_x, tau_y) rows: the board's torque generation
                self.rig._run(onboard.MODE_THRUST_TORQUE, self.u)
        except NonFiniteStateError as err:
            # those worlds are frozen at their last finite state; they terminate this step
            self.nonfinite[err.worlds] = True
        wind = self.weather.step_gusts()
        if wind is not None:
            self.rig.set_wind(wind)
        self._ref_stale = True

    def _update_reference(self) -> None:
        if self.table is not None:
            K.lookup_reference(self.table, self.step_count, self.lookahead, self.ref, self.ref_la)
        elif self.ref_window is not None:
            self.ref_window.lookup(self.step_count, self.ref, self.ref_la)
        else:  # the random trajectory, compiled (RandomTrajectory.__call__'s floats)
            tr = self.traj
            random_reference(tr.amp, tr.omega, tr.phase, tr.center, self.step_count, self.dt, self.lookahead,
                             self.ref, self.ref_la)
        self._ref_stale = False

    def _crashed(self) -> np.ndarray:
        return self._crashed_view

    @property
    def terminated(self) -> np.ndarray:
        """(N,) bool: crash, arena, flip or non-finite state at the last evaluation."""
        return self.ev[:, K.EV_TERM] > 0.0

    @property
    def truncated(self) -> np.ndarray:
        """(N,) bool: the time limit was reached at the last evaluation."""
        return self.ev[:, K.EV_TRUNC] > 0.0

    def evaluate(self) -> None:
        """Reference at the current time, reward terms and flags (``ev``) from the true state."""
        # the same reference path as evaluate_sense (bit-identical rewards on every path)
        if self.controller is not None or self.table is None:
            self._update_reference()
            table = self._no_table
        else:
            table = self.table
        K.evaluate(table, self.lookahead, self.ref, self.ref_la, self.sim.state, self._crashed(), self.nonfinite,
                   self.action, self.consts, self.step_count, self.ev)
        self._ref_stale = False

    def _run_baseline(self, meas: Measurement, worlds=None, ref=None) -> None:
        """The baseline's ground-station tick (``worlds``: only those, ``meas`` one row each) on
        the reference ``ref`` (N, 9) (default: the env's reference at the current time).

        A world whose measurement is not finite (its state blew up) gets a placeholder row (zeros,
        identity rotation) inside the compiled tick, so the controller still runs every other
        world unchanged, and is flagged non-finite.
        """
        ref = self.ref if ref is None else ref
        r = ref if worlds is None else ref[worlds]
        idx = slice(None) if worlds is None else worlds
        bad = self.controller.tick(meas, r, worlds, self.base_u)
        if bad is not None:
            self.nonfinite[(self._all if worlds is None else np.asarray(worlds))[bad]] = True
        rows = self.base_u[idx]
        if not dynamics.commands_finite(rows):  # never a non-finite baseline command into the rig
            ok = np.isfinite(rows).all(axis=1)
            rows[~ok] = 0.0
            self.base_u[idx] = rows
            self.nonfinite[(self._all if worlds is None else np.asarray(worlds))[~ok]] = True

    def sense(self, worlds=None) -> None:
        """The rig's measurement of this control tick -> ``obs`` of every world (or of ``worlds``
        only: a second sample of worlds just reset, e.g. for a same-step autoreset)."""
        if self._ref_stale:
            self._update_reference()
        if worlds is None:
            meas = self.rig._measure_all()
            idx = self._all
        else:
            idx = np.ascontiguousarray(worlds, dtype=np.int64).reshape(-1)
            with self.noise.resetting(idx):
                part = self.rig.measure(idx)
            meas = self._scatter(part, idx)
        if self.residual_acceleration:
            self._hold(meas if worlds is None else part, idx)
        elif self.controller is not None:
            self._run_baseline(meas if worlds is None else part, None if worlds is None else idx)
        out = self.obs if worlds is None else np.empty((len(idx), self.obs_dim), dtype=np.float32)
        K.observe(meas.position, meas.velocity, meas.rotation, meas.gyro, meas.psi, self.ref, self.ref_la,
                  self.action, self.base_u, self.consts, idx, out)
        if worlds is not None:
            self.obs[idx] = out

    def _hold(self, meas: Measurement, idx: np.ndarray) -> None:
        """Rows ``idx`` of the held measurement := ``meas`` (one row each), for the next :meth:`act`."""
        h = self._held
        rows = slice(None) if idx is self._all else idx
        for name in _HELD_FIELDS:
            getattr(h, name)[rows] = getattr(meas, name)

    def _scatter(self, part: Measurement, idx: np.ndarray) -> Measurement:
        """A full-batch measurement whose rows ``idx`` are ``part`` (the other rows are zero:
        only rows ``idx`` are read)."""
        full = _zero_measurement(self.N, part.gyro.shape[1])
        for name in _HELD_FIELDS:
            getattr(full, name)[idx] = getattr(part, name)
        return full

    def evaluate_sense(self) -> None:
        """:meth:`evaluate` and :meth:`sense` in one pass (valid when no world resets between them:
        the measurement does not touch the true state)."""
        if self._sense is not None:  # one compiled call (the same floats)
            kernel, args = self._sense
            code = kernel(*args)
            if code == K.STEP_REFILL:  # the window's rows of this step first (nothing was changed)
                self.ref_window.refill(self.step_count)
                code = kernel(*args)
            if code != _STEP_OK:  # the tick raises its own error (it changed nothing)
                self._run_baseline(self.rig._meas)
                raise AssertionError(f"the sense kernel returned {code}")  # pragma: no cover
            self._ref_stale = False
            return
        meas = self.rig._measure_all()
        if self.controller is not None or self.table is None:
            self._update_reference()
            table = self._no_table
            if self.residual_acceleration:
                self._hold(meas, self._all)
            elif self.controller is not None:
                self._run_baseline(meas)
        else:
            table = self.table
        K.evaluate_observe(table, self.lookahead, self.ref, self.ref_la, self.sim.state, self._crashed(),
                           self.nonfinite, self.action, self.consts, self.step_count, self.ev, meas.position,
                           meas.velocity, meas.rotation, meas.gyro, meas.psi, self.base_u, self.obs)
        self._ref_stale = False

    # ================================================================= info
    @property
    def time(self) -> np.ndarray:
        return self.step_count * self.dt


class _BicopterResidualBaseline:
    """The bicopter baseline for residual actions: the module's flight software
    (:class:`~splitflyer_env.controllers.stack.ModuleFlightSoftware`, the same object the paper's
    scenarios fly, compiled) with the bicopter law forced (a bicopter env knows what it flies) and
    no wrong-module check (a residual policy may spin the module backwards before it learns).
    :meth:`tick` is its ground-station tick; the env adds the residual and the rig runs the
    compiled torque generation of the same law."""

    def __init__(self, params: BicopterParams, num_worlds: int, rates, gains):
        self.software = ModuleFlightSoftware(params, num_worlds, bicopter_gains=gains, control_hz=rates.control_hz,
                                             onboard_hz=rates.onboard_hz, mode="bicopter", spin_check_rate=math.inf)

    def reset(self, worlds) -> None:
        self.software.reset(worlds)

    def tick(self, meas: Measurement, ref: np.ndarray, worlds, base_u: np.ndarray) -> np.ndarray | None:
        """Ground tick on ``meas`` (the rig's measurement of ``worlds``, one row each) with the
        reference rows ``ref`` (k, 9); the command (T, tau) into those rows of ``base_u``;
        returns the (k,) mask of non-finite measurement rows (placeholders, see ``_run_baseline``)
        or None."""
        sw = self.software
        rows = sw.all_worlds if worlds is None else np.ascontiguousarray(worlds, dtype=np.int64)
        cmd = base_u if worlds is None else np.empty((rows.shape[0], 3))
        bad = sw.tick_rows(rows, meas.position, meas.velocity, meas.rotation, meas.xi, meas.gyro,
                           np.ascontiguousarray(ref), placeholder=True, cmd=cmd)
        if worlds is not None:
            base_u[worlds] = cmd
        return bad


class _QuadResidualBaseline:
    """The quadcopter baseline for residual actions: the paper's decentralised deployment.

    The two modules' flight software (:class:`~splitflyer_env.controllers.stack.ModuleFlightSoftware`,
    the objects the scenarios and the multi-agent env fly) with the quadcopter law forced: own
    gyro, own integrator and attitude estimate, own two motors; the ground-station part at the
    control rate and the attitude loop at every on-board tick, inside the rig's compiled control
    period. The residual ``du`` (T, M) is added to each module's (T, M) before its mixer rows, so
    ``du = 0`` is exactly the decentralised baseline the scenarios fly
    (:class:`~splitflyer_env.controllers.stack.FlightStack`). ``last`` is the mean of the two
    modules' (T, M) at the latest on-board tick (zeros after a reset).
    """

    # the kernels' argument tuples: views of the modules' own arrays (rebuilt with the object, not copied)
    _STATE_CONSTANTS = ("_fw", "_boards")

    def __init__(self, params: QuadParams, num_worlds: int, rates, gains):
        self.params = params
        self.modules = tuple(ModuleFlightSoftware(m, num_worlds, quad_params=params, quad_gains=gains,
                                                  control_hz=rates.control_hz, onboard_hz=rates.onboard_hz, mode="quad")
                             for m in (params.cw, params.ccw))
        self._fw = tuple(zip(*(m.firmware for m in self.modules)))
        self._boards = _default_map(num_worlds, 2)  # board k runs module k's software on world w

    def reset(self, worlds) -> None:
        for m in self.modules:
            m.reset(worlds)

    @property
    def last(self) -> np.ndarray:
        return ModuleFlightSoftware.mean_last_command(*self.modules)

    def tick(self, meas: Measurement, ref: np.ndarray, worlds, base_u: np.ndarray) -> np.ndarray | None:
        """Both boards' ground ticks on the ground station's feedback of the quadcopter body (its
        own frame); ``base_u`` rows: :attr:`last`; returns the (k,) non-finite row mask or None."""
        a, b = self.modules
        rows = a.all_worlds if worlds is None else np.ascontiguousarray(worlds, dtype=np.int64)
        out = base_u if worlds is None else np.empty((rows.shape[0], 4))
        # both modules' ground ticks (body_view = meas, armed, yaw 0, placeholders) and the mean last
        # command, in one compiled call
        bad = ModuleFlightSoftware.quad_ground_ticks(a, b, rows, meas, ref, out)
        if worlds is not None:
            base_u[worlds] = out
        return bad

    def step(self, rig, du: np.ndarray) -> None:
        """One control period of ``rig`` with both boards' attitude loops compiled on board and
        the residual ``du`` (N, 4) held."""
        for m in self.modules:
            m.set_residual(du)
        rig.step_compiled(FW.firmware_period, *self._fw, *self._boards)  # ModuleFlightSoftware.step_boards, prepared
