"""A batch of SplitFlyers that can come apart: each robot is one docked quadcopter body or two
module bodies, with one flight board per module that survives the split.

:class:`SplitFlyerWorld` holds R robots (batched, no Python loop over robots) as two rigs that
share the paper's timing (:class:`~splitflyer_env.rig.FlightRig`):

* ``quad``: R quadcopter bodies (17 states each) with two boards each (board k = module k's
  gyro, bias, fused yaw), simulated while the robot is docked;
* ``modules``: 2R bicopter bodies, row ``2 r + k`` (k = 0 Bicopter-CW, 1 Bicopter-CCW), simulated
  once the robot has split (and until a module is removed, e.g. after its crash).

Each rig steps only its active rows (the kernels' ``active`` mask), so robots in different
phases share one batch. :meth:`SplitFlyerWorld.split` is the transition, in the air or on the
floor: the two module states come from :func:`~splitflyer_env.split.split_quad_state` (momentum,
angular momentum and energy conserved with the attachment), and every board carries over: its
gyro bias and last sample (expressed in its module's frame), its fused yaw and yaw history, and
the ground station's mocap delay line and velocity estimate of the body it is on (re-expressed
for the module's own centre of mass and frame, which the motion capture then tracks).

Modelling statements (documented choices):

* the 3.1 g attachment leaves the simulation at the split as a point mass falling freely (no
  drag) to the floor, where it rests (``attachment_position``); it touches nothing;
* bodies are upright cylinders for collisions (radius ``l + R_prop`` = 87.5 mm; half-height
  ``MODULE_HALF_HEIGHT`` per module, the docked quadcopter one module offset more):
  :meth:`collisions` reports overlapping pairs of a robot's own bodies and of the robots of one
  arena; the envs end the episode for the bodies involved (no contact forces between bodies);
* downwash (``PhysicsModel.downwash``, on in ``"full"``, off in the paper's model): each body's
  rotor wakes push on the bodies of its arena below them (:mod:`splitflyer_env.downwash`:
  momentum theory's wake spreading as a turbulent round jet; a rotor in it loses thrust as in an
  axial climb at constant power), computed from the rotors' positions and thrusts at the start of
  each control period and held over it as an external force and torque, added to the air-flow
  disturbance (:meth:`set_external_acceleration`). Off, a module's forces do not depend on where
  the other module is (tested).
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba.core import types
from numba.experimental import structref

from . import dynamics, onboard
from ._jit import entry_point, jit
from .dock import LatchParams, dock_module_states, latch_conditions, redocked_params
from .downwash import arena_downwash, downwash_forces
from .dynamics import STATE_DIM, _clone
from .onboard import control_period_alone, control_period_serial
from .params import AIR_DENSITY, QuadParams, RateConfig
from .rig import FlightRig, Measurement
from .sensors import SP_DELAY, SensorParams, mocap_measure
from .sim import NonFiniteStateError, quat_to_rot
from .split import split_quad_state

_jit = jit()

MODULE_HALF_HEIGHT = 0.015  # m, modelling choice: a module ~30 mm tall (7x20 mm motors stand 20 mm; props, frame)
N_MODULES = 2


class SplitFlyerWorld:
    """R SplitFlyer robots, docked or split, with per-module boards (see module docstring).

    Args:
        params: :class:`QuadParams` (its ``cw`` / ``ccw`` modules fly after the split).
        num_robots: R.
        rates, sensors, max_mocap_latency: as :class:`~splitflyer_env.rig.FlightRig`.
        quad_rng, module_rng: random streams of the two rigs' sensor noise (``Generator`` or
            :class:`~splitflyer_env.task._rng.PerWorldNormal` of R and 2R worlds).
        **sim_kwargs: simulator options (ground_effect, contact, platform_accel, physics) of both rigs.

    Attributes: ``docked`` (R,) bool; ``module_alive`` (R, 2) bool, the module's body is simulated
    (split robots); ``attachment_position`` / ``attachment_velocity`` (R, 3); ``quad``,
    ``modules`` the two rigs.
    """

    # scratch of the downwash kernel and of the compiled measure (written whole before it is read), and the
    # measure kernel's argument tuples (the rigs' and the world's own arrays, never rebound)
    _STATE_CONSTANTS = ("_dw_out", "_ms_scratch", "_ms_all", "_ms_sel", "_ms_quad", "_ms_modules", "_ms_out",
                        "_ms_plan", "_period_plans", "_entries")

    def __init__(self, params: QuadParams | None = None, num_robots: int = 1, rates: RateConfig | None = None,
                 sensors: SensorParams | None = None, quad_rng=None, module_rng=None,
                 max_mocap_latency: float | None = None, robots_per_arena: int = 1, **sim_kwargs):
        params = params if params is not None else QuadParams()
        if not isinstance(params, QuadParams):
            raise ValueError(f"params must be QuadParams, got {type(params).__name__}")
        if not isinstance(num_robots, (int, np.integer)) or num_robots < 1:
            raise ValueError(f"num_robots must be a positive integer, got {num_robots!r}")
        self.params = params
        self.num_robots = R = int(num_robots)
        if not isinstance(robots_per_arena, (int, np.integer)) or robots_per_arena < 1 or R % robots_per_arena:
            raise ValueError(f"robots_per_arena must be a positive divisor of num_robots={R}, got {robots_per_arena!r}")
        self.robots_per_arena = int(robots_per_arena)
        # PhysicsModel.downwash: the wakes between the bodies of an arena, once per control period
        self.downwash = bool(getattr(sim_kwargs.get("physics"), "downwash", False))
        self._air_accel = np.zeros((R, 3))  # set_external_acceleration's value, composed with the downwash
        # the downwash kernel's outputs (scratch: written whole before each control period)
        self._dw_out = (np.zeros((R, 3)), np.zeros((R, 3)), np.zeros((2 * R, 3)), np.zeros((2 * R, 3)))
        kw = dict(rates=rates, sensors=sensors, max_mocap_latency=max_mocap_latency, **sim_kwargs)
        self.quad = FlightRig(params, R, rng=quad_rng, **kw)
        self.modules = FlightRig(params.cw, N_MODULES * R, rng=module_rng, **kw)
        self.modules.sim.set_params(params.ccw, np.arange(1, N_MODULES * R, 2))
        self.rates = self.quad.rates
        self.module_rot = np.stack(params.module_rotations)  # (2, 3, 3) module body -> quad body
        self.module_pos = np.stack(params.module_positions)  # (2, 3) module CoM in the quad body frame
        self.docked = np.ones(R, dtype=bool)
        self.module_alive = np.zeros((R, N_MODULES), dtype=bool)
        # each robot's parameters (set_robot_params) and whether its docked body has the attachment:
        # re-docked (dock), it is the two modules only (splitflyer_env.dock.redocked_params)
        self.robot_params: list[QuadParams] = [params] * R
        self.has_attachment = np.ones(R, dtype=bool)
        self.latch = LatchParams()
        self.attachment_position = np.zeros((R, 3))
        self.attachment_velocity = np.zeros((R, 3))
        self.split_time = np.full(R, np.nan)  # s of simulated time at the split (NaN: not split)
        M = N_MODULES * R
        # each rig's last sample of every body (rows not sampled keep theirs), one row per body:
        # position 3, velocity 3, rotation 9, every board's gyro (3 each) and fused yaw (QB_* / MB_*)
        self._qbuf = np.zeros((R, QB_SIZE))
        self._mbuf = np.zeros((M, MB_SIZE))
        psi = np.zeros((R, N_MODULES))
        self._views = Measurement(np.zeros((R, N_MODULES, 3)), np.zeros((R, N_MODULES, 3)),
                                  np.zeros((R, N_MODULES, 3, 3)), np.zeros((R, N_MODULES, 2)),
                                  np.zeros((R, N_MODULES, 3)), psi, psi)
        self._build_measure()
        self._sync_active()

    def _build_measure(self) -> None:
        """The compiled measure's arguments (:func:`measure_views`): each rig's sensor arrays in
        :func:`~splitflyer_env.sensors.mocap_measure`'s order, the scratch rows and the outputs.
        Only for rigs whose per-world streams the kernel can draw from itself (the envs' rigs);
        otherwise (None) :meth:`measure` samples through :meth:`FlightRig.measure`."""
        R, M = self.num_robots, N_MODULES * self.num_robots
        self._ms_quad = self._ms_modules = self._ms_plan = None
        self._entries = {}  # the plan runners' entry points (_jit.entry_point), made at their first call
        # each rig's control period (FlightRig._run) with its arguments held once, where its kernel
        # draws its own noise and runs serially (a small batch: there the unboxing costs most)
        self._period_plans = tuple(
            new_rig_period_plan(*rig._fast_period) if rig._fast_period is not None and not rig._parallel else None
            for rig in (self.quad, self.modules))
        v = self._views
        self._ms_scratch = (np.zeros(M, dtype=np.int64), np.zeros(M, dtype=np.uint8), np.zeros((M, 6)), np.zeros((M, 3)), np.zeros((M, 3, 3)),
                            np.zeros((M, 2)), np.zeros(M))
        self._ms_all = np.ones(R, dtype=np.uint8)  # every robot selected
        self._ms_sel = np.zeros(R, dtype=np.uint8)  # the robots of measure(robots)
        self._ms_out = (self._qbuf, self._mbuf, self.module_rot, v.position, v.velocity, v.rotation, v.xi, v.gyro, v.psi)
        rigs = []
        for rig in (self.quad, self.modules):
            if rig._onboard_att or not rig._per_world:
                return
            rigs.append((rig.sim.state, rig._sp, rig._heads, rig._pos_buf, rig._rot_buf, rig._psi_hist, rig._psi,
                         rig.board_yaw, rig._last_pos, rig._vel, rig._fresh, rig._gyro, rig.rng.state))
        self._ms_quad, self._ms_modules = rigs
        # the arguments held once (numba unboxes every array argument at every call: 43 of them cost
        # more than a one-robot sample itself)
        self._ms_plan = new_measure_plan(self.docked, self.modules.sim.active, *self._ms_quad, *self._ms_modules,
                                         *self._ms_scratch, *self._ms_out)

    # copy.deepcopy / pickle of a world: the plan (views of this world's arrays) is rebuilt for the copy's
    def __getstate__(self):
        state = dict(self.__dict__)
        state.pop("_ms_plan", None)
        state.pop("_period_plans", None)
        state.pop("_entries", None)
        return state

    def __setstate__(self, state) -> None:
        self.__dict__.update(state)
        self._build_measure()

    # ----------------------------------------------------------------- bookkeeping
    def _sync_active(self) -> None:
        self.quad.sim.active[:] = self.docked
        self.modules.sim.active[:] = (~self.docked[:, None] & self.module_alive).reshape(-1)
        # which rigs step and whether attachments may fall, as plain flags (a numpy reduction on a few
        # elements costs more than the rest of a one-robot step's bookkeeping)
        self._quad_on = bool(self.docked.any())
        self._modules_on = bool(self.modules.sim.active.any())
        self._all_docked = bool(self.docked.all())

    @staticmethod
    def rows(robots) -> np.ndarray:
        """Module-rig rows (2 k,) of ``robots`` (k,): 2 r, 2 r + 1 for each robot."""
        r = np.asarray(robots, dtype=np.int64).reshape(-1)
        return (N_MODULES * r[:, None] + np.arange(N_MODULES)).reshape(-1)

    def _idx(self, robots) -> np.ndarray:
        return self.quad.sim._index(robots)

    @property
    def time(self) -> np.ndarray:
        """(R,) simulated time since each robot's reset, s."""
        mod_t = self.modules.sim.time.reshape(-1, N_MODULES).max(axis=1)
        return np.where(self.docked, self.quad.sim.time, mod_t)

    # ----------------------------------------------------------------- the robots' parameters and air
    def set_robot_params(self, params: QuadParams, robots) -> None:
        """Give ``robots`` other physical parameters (domain randomisation): the docked body
        ``params`` and, after a split, its modules ``params.cw`` / ``params.ccw``."""
        if not isinstance(params, QuadParams):
            raise ValueError(f"params must be QuadParams, got {type(params).__name__}")
        idx = self._idx(robots)
        self.quad.set_params(params, idx)
        self.modules.set_params(params.cw, N_MODULES * idx)
        self.modules.set_params(params.ccw, N_MODULES * idx + 1)
        for r in idx:
            self.robot_params[int(r)] = params
        self.has_attachment[idx] = True

    def set_sensor_params(self, sensors, robots) -> None:
        """Sensor parameters of ``robots``: the docked body's rig and both modules' boards."""
        idx = self._idx(robots)
        self.quad.set_sensor_params(sensors, idx)
        self.modules.set_sensor_params(sensors, self.rows(idx))

    def _per_robot(self, name: str, value, robots, setter: str) -> None:
        """Rig method ``setter`` of the docked bodies of ``robots`` and of both modules of each with
        its row of ``value`` ((3,) or one row per robot)."""
        idx = self._idx(robots) if robots is not None else np.arange(self.num_robots)
        v = np.asarray(value, dtype=float)
        try:
            v = np.broadcast_to(v, (idx.size, 3))
        except ValueError:
            raise ValueError(f"{name} must be (3,) or ({idx.size}, 3), got shape {v.shape}") from None
        rows = None if robots is None else idx
        getattr(self.quad, setter)(v, rows)
        getattr(self.modules, setter)(np.repeat(v, N_MODULES, axis=0), None if robots is None else self.rows(idx))

    def set_wind(self, wind, robots=None) -> None:
        """Wind velocity (m/s, world frame) around ``robots`` ((3,) or one row each): felt by the
        docked body and by both its modules after the split (the same air around them)."""
        self._per_robot("wind", wind, robots, "set_wind")

    def set_external_acceleration(self, accel, robots=None) -> None:
        """An air-flow force given as the acceleration (m/s^2, world frame) it gives each body of
        ``robots``: the docked body, and after the split each module (force = its mass x accel);
        with ``PhysicsModel.downwash`` the wakes' forces are added to it at every control period."""
        self._per_robot("accel", accel, robots, "set_external_acceleration")
        idx = self._idx(robots) if robots is not None else slice(None)
        self._air_accel[idx] = accel

    # ----------------------------------------------------------------- downwash
    def _bodies(self):
        """Every body of every robot as (R, 2) slots of up to 4 rotors: world rotor positions
        (R, 2, 4, 3), thrusts (R, 2, 4), CoM (R, 2, 3), rotation (R, 2, 3, 3) and which rotors exist
        (R, 2, 4) bool (none: no body in that slot). Slot 0 is the docked body or the CW module, slot 1
        the CCW module (split only)."""
        R = self.num_robots
        rot_pos = np.zeros((R, N_MODULES, 4, 3))
        thrust = np.zeros((R, N_MODULES, 4))
        com = np.zeros((R, N_MODULES, 3))
        rot = np.tile(np.eye(3), (R, N_MODULES, 1, 1))
        has_rotor = np.zeros((R, N_MODULES, 4), dtype=bool)
        for rig, n_rot, rows, slots in ((self.quad, 4, np.flatnonzero(self.docked), None),
                                        (self.modules, 2, np.flatnonzero((~self.docked[:, None] & self.module_alive).reshape(-1)),
                                         N_MODULES)):
            if rows.size == 0:
                continue
            sim = rig.sim
            Rw = sim.rotation[rows]
            wp = sim.world_params[rows]
            lever = wp[:, dynamics.WP_ROTORS:dynamics.WP_ROTORS + 4 * n_rot].reshape(-1, n_rot, 4)[:, :, 0:3]
            r, k = (rows, np.zeros_like(rows)) if slots is None else divmod(rows, slots)
            com[r, k] = sim.position[rows]
            rot[r, k] = Rw
            rot_pos[r, k, :n_rot] = sim.position[rows][:, None, :] + np.einsum("nij,nkj->nki", Rw, lever)
            thrust[r, k, :n_rot] = sim.thrusts[rows]
            has_rotor[r, k, :n_rot] = True
        return rot_pos, thrust, com, rot, has_rotor

    def downwash_wrench(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, 2, 3) force and (R, 2, 3) torque about its CoM (world frame, N, N m) that the wakes of
        the other bodies of its arena put on each body slot (:meth:`_bodies`; zeros where absent):
        :func:`splitflyer_env.downwash.downwash_forces` summed over every rotor above each rotor."""
        R, K = self.num_robots, self.robots_per_arena
        pos, thr, com, rot, has_rotor = self._bodies()
        A, B = R // K, K * N_MODULES
        # each body (N = A B lower bodies) below every rotor of its arena but its own (A B 4 upper rotors)
        P = pos.reshape(A, B, 4, 3)
        Tq = np.where(has_rotor, thr, 0.0).reshape(A, 1, B, 4)
        Tq = np.where(~np.eye(B, dtype=bool)[None, :, :, None], Tq, 0.0)  # (A, B_low, B_up, 4): not on itself
        up = np.broadcast_to(P[:, None], (A, B, B, 4, 3)).reshape(A * B, B * 4, 3)
        f = downwash_forces(up, Tq.reshape(A * B, B * 4), pos.reshape(-1, 4, 3),
                            np.where(has_rotor, thr, 0.0).reshape(-1, 4), rot.reshape(-1, 3, 3), self.params.cw.prop_radius)
        f = f.reshape(R, N_MODULES, 4, 3)
        f = np.where(has_rotor[..., None], f, 0.0)
        force = f.sum(axis=2)
        torque = np.cross(pos - com[:, :, None, :], f).sum(axis=2)
        return force, torque

    def _apply_downwash(self) -> None:
        """Write each body's external force (its air acceleration x mass + the wakes' force) and
        torque (the wakes') for the coming control period (compiled:
        :func:`splitflyer_env.downwash.arena_downwash`, equal to :meth:`downwash_wrench`)."""
        fq, tq, fm, tm = self._dw_out
        qs, ms = self.quad.sim, self.modules.sim
        arena_downwash(self.docked.view(np.uint8), self.module_alive.view(np.uint8), self.robots_per_arena, qs.state,
                       qs.world_params, ms.state, ms.world_params, self._air_accel, self.params.cw.prop_radius,
                       AIR_DENSITY, fq, tq, fm, tm)
        self.quad.set_external_force(fq)
        self.quad.set_external_torque(tq)
        self.modules.set_external_force(fm)
        self.modules.set_external_torque(tm)

    # ----------------------------------------------------------------- reset
    def _restore_attachment(self, idx) -> None:
        """A new episode of robots ``idx``: a re-docked body gets its attachment (and its
        parameters) back."""
        for r in idx[~self.has_attachment[idx]]:
            self.quad.set_params(self.robot_params[int(r)], [int(r)])
        self.has_attachment[idx] = True

    def reset_docked(self, robots, **state) -> None:
        """Start ``robots`` docked; ``state`` as :meth:`FlightRig.reset` (quadcopter body)."""
        idx = self._idx(robots)
        self._restore_attachment(idx)
        self.docked[idx] = True
        self.module_alive[idx] = False
        self.split_time[idx] = np.nan
        self._sync_active()
        self.quad.reset(idx, **state)
        self.attachment_position[idx] = 0.0
        self.attachment_velocity[idx] = 0.0

    def reset_split(self, robots, **state) -> None:
        """Start ``robots`` as two separate bicopters; ``state`` values are per module row
        ((2k, ...) arrays for rows :meth:`rows`, or one value for all), as :meth:`FlightRig.reset`."""
        idx = self._idx(robots)
        self._restore_attachment(idx)
        self.docked[idx] = False
        self.module_alive[idx] = True
        self.split_time[idx] = 0.0
        self._sync_active()
        self.modules.reset(self.rows(idx), **state)
        self.attachment_position[idx] = 0.0
        self.attachment_velocity[idx] = 0.0

    def place_modules(self, robots, keep_boards: bool = True, **state) -> None:
        """Move split modules (by hand: the paper's operator), e.g. onto launch platforms.

        ``state`` as :meth:`reset_split`; with ``keep_boards`` the boards keep their gyro bias
        and fused yaw (they keep running; give the modules their current heading), and the
        motion capture picks the modules up at their new place.
        """
        idx = self._idx(robots)
        if np.any(self.docked[idx]):
            raise ValueError(f"place_modules needs split robots, robots {idx[self.docked[idx]].tolist()} are docked")
        rows = self.rows(idx)
        rig = self.modules
        saved = (rig._bias[rows].copy(), rig._psi[rows].copy()) if keep_boards else None
        time = rig.sim.time[rows].copy()
        rig.reset(rows, **state)
        rig.sim.time[rows] = time  # the clock keeps running
        if saved is not None:
            rig._bias[rows], rig._psi[rows] = saved
        self.module_alive[idx] = True
        self._sync_active()

    # ----------------------------------------------------------------- the split
    def split(self, robots) -> None:
        """Release the two modules of the docked ``robots`` (mid-air or on the floor).

        Bodies: :func:`split_quad_state`; boards, mocap history and velocity estimate carry over
        (module docstring); the attachment starts its fall. Robots already split are ignored.
        """
        idx = self._idx(robots)
        idx = idx[self.docked[idx]]
        if idx.size == 0:
            return
        q, m = self.quad, self.modules
        rows = self.rows(idx)
        parts = split_quad_state(q.sim.state[idx], self.params)
        bare = ~self.has_attachment[idx]  # re-docked bodies: the two modules only, nothing falls this time
        if bare.any():
            bare_parts = split_quad_state(q.sim.state[idx[bare]], redocked_params(self.params))
            parts.cw[bare], parts.ccw[bare] = bare_parts.cw, bare_parts.ccw
        x = np.empty((idx.size, N_MODULES, STATE_DIM + 2))
        x[:, 0], x[:, 1] = parts.cw, parts.ccw
        m.sim.state[rows] = x.reshape(-1, STATE_DIM + 2)
        # simulator bookkeeping: no platform, the clock and the disturbance inputs carry over
        m.sim._plat[rows] = 0.0
        m.sim._diag[rows] = 0.0
        m.sim._diag[rows, 0] = np.repeat(q.sim.time[idx], N_MODULES)
        m.sim._diag[rows, 2] = 1.0  # released (no platform to leave)
        m.sim._ext[rows] = np.repeat(q.sim._ext[idx], N_MODULES, axis=0)
        rot, pos = self.module_rot, self.module_pos
        # boards: module k's board is quad board k; vectors re-expressed in the module frame (v @ rot_k)
        m._bias[rows, 0] = np.einsum("rki,kij->rkj", q._bias[idx], rot).reshape(-1, 3)
        m._gyro[rows, 0] = np.einsum("rki,kij->rkj", q._gyro[idx], rot).reshape(-1, 3)
        m._psi[rows, 0] = q._psi[idx].reshape(-1)
        m._psi_hist[:, rows, 0] = q._psi_hist[:, idx, :].reshape(q._psi_hist.shape[0], -1)
        m._sp[rows] = np.repeat(q._sp[idx], N_MODULES, axis=0)
        # ground station: the delay line of the quad body, re-expressed for each module's markers
        L = q._pos_buf.shape[0]
        Rb = q._rot_buf[:, idx].reshape(L, idx.size, 3, 3)
        mod_pos = q._pos_buf[:, idx, None, :] + np.einsum("lrij,kj->lrki", Rb, pos)
        mod_rot = np.einsum("lrij,kjm->lrkim", Rb, rot)
        m._pos_buf[:, rows] = mod_pos.reshape(L, -1, 3)
        m._rot_buf[:, rows] = mod_rot.reshape(L, -1, 9)
        m._heads[rows] = np.repeat(q._heads[idx], N_MODULES)
        delay = q._sp[idx, SP_DELAY].astype(np.int64)  # the sample the ground station used last
        old = (q._heads[idx] - delay) % L
        offset = mod_pos[old, np.arange(idx.size)] - q._pos_buf[old, idx][:, None, :]
        m._last_pos[rows] = (q._last_pos[idx][:, None, :] + offset).reshape(-1, 3)
        m._vel[rows] = np.repeat(q._vel[idx], N_MODULES, axis=0)  # omega x r (< 1 cm/s here) neglected
        m._fresh[rows] = np.repeat(q._fresh[idx], N_MODULES)
        fell = idx[~bare]
        self.attachment_position[fell] = parts.attachment_position[~bare]
        self.attachment_velocity[fell] = parts.attachment_velocity[~bare]
        self.split_time[idx] = q.sim.time[idx]
        self.docked[idx] = False
        self.module_alive[idx] = True
        self._sync_active()

    def latch_conditions(self) -> dict:
        """Each docking-latch condition (:data:`splitflyer_env.dock.LATCH_CONDITIONS`, tolerances
        ``self.latch``) of every robot, (R,) bool each, and ``"ready"``: all of them and both modules
        of a split robot simulated (docked robots: False)."""
        R = self.num_robots
        x = self.modules.sim.state.reshape(R, N_MODULES, -1)
        out = latch_conditions(x[:, 0], x[:, 1], redocked_params(self.params), self.latch)
        out["ready"] = out["ready"] & ~self.docked & self.module_alive.all(axis=1)
        return out

    def dock(self, robots) -> None:
        """Latch the two modules of the split ``robots`` (both simulated) into one docked body.

        Body: :func:`splitflyer_env.dock.dock_module_states` (inelastic: momenta conserved, the
        relative spin absorbed by the clutch) into the robot's re-docked body (no attachment, its
        derived parameters). Boards: quad board k is module k's board (gyro bias and sample
        re-expressed in the quadcopter frame, fused yaw and its history kept). Ground station: the
        motion capture tracks a new rigid body (the docked markers), so its delay line and velocity
        filter restart as at a reset (a modelling choice). The flight software's boards are the
        caller's (``ModuleFlightSoftware.dock``). Robots docked already or with a module gone are
        ignored."""
        idx = self._idx(robots)
        idx = idx[~self.docked[idx] & self.module_alive[idx].all(axis=1)]
        if idx.size == 0:
            return
        q, m = self.quad, self.modules
        rows = self.rows(idx)
        xm = m.sim.state[rows].reshape(idx.size, N_MODULES, -1)
        x = np.empty((idx.size, STATE_DIM + 4))
        for j, r in enumerate(idx):  # each robot's own (possibly randomised) modules
            body = redocked_params(self.robot_params[int(r)])
            q.set_params(body, [int(r)])
            x[j] = dock_module_states(xm[j:j + 1, 0], xm[j:j + 1, 1], body)[0]
        q.sim.state[idx] = x
        q.sim._plat[idx] = 0.0
        q.sim._diag[idx] = 0.0
        q.sim._diag[idx, 0] = m.sim.time[rows].reshape(idx.size, N_MODULES).max(axis=1)
        q.sim._diag[idx, 2] = 1.0  # released (no platform)
        q.sim._ext[idx] = m.sim._ext[rows[::N_MODULES]]
        rot = self.module_rot
        mb = m._bias[rows, 0].reshape(idx.size, N_MODULES, 3)
        mg = m._gyro[rows, 0].reshape(idx.size, N_MODULES, 3)
        q._bias[idx] = np.einsum("kij,rkj->rki", rot, mb)
        q._gyro[idx] = np.einsum("kij,rkj->rki", rot, mg)
        q._psi[idx] = m._psi[rows, 0].reshape(idx.size, N_MODULES)
        q._psi_hist[:, idx, :] = m._psi_hist[:, rows, 0].reshape(m._psi_hist.shape[0], idx.size, N_MODULES)
        q._sp[idx] = m._sp[rows[::N_MODULES]]
        q._fresh[idx] = 1
        q._vel[idx] = 0.0
        self.has_attachment[idx] = False
        self.docked[idx] = True
        self.module_alive[idx] = False
        self._sync_active()

    def remove_modules(self, robots, modules) -> None:
        """Stop simulating module ``modules[j]`` (0 CW, 1 CCW) of split robot ``robots[j]``."""
        r = np.asarray(robots, dtype=np.int64).reshape(-1)
        k = np.asarray(modules, dtype=np.int64).reshape(-1)
        self.module_alive[r, k] = False
        self._sync_active()

    # ----------------------------------------------------------------- stepping
    def _fall_attachment(self) -> None:
        """Advance the free-falling attachments of split robots by one control period."""
        if self._all_docked:
            return
        falling = ~self.docked & (self.attachment_position[:, 2] > 0.0)
        if not np.any(falling):
            return
        dt, g = 1.0 / self.rates.control_hz, self.params.gravity
        p, v = self.attachment_position[falling], self.attachment_velocity[falling]
        p += v * dt
        p[:, 2] -= 0.5 * g * dt * dt
        v[:, 2] -= g * dt
        landed = p[:, 2] <= 0.0
        p[landed, 2] = 0.0
        v[landed] = 0.0
        self.attachment_position[falling], self.attachment_velocity[falling] = p, v

    def _run(self, quad_call, quad_args: tuple, module_call, module_args: tuple) -> np.ndarray:
        """Run each rig's control period (``quad_call(*quad_args)``, ``module_call(*module_args)``) if
        any of its rows is active; (R, 2) non-finite flags."""
        bad = np.zeros((self.num_robots, N_MODULES), dtype=bool)
        if self.downwash:
            self._apply_downwash()
        if self._quad_on:
            try:
                quad_call(*quad_args)
            except NonFiniteStateError as err:
                bad[err.worlds] = True
        if self._modules_on:
            try:
                module_call(*module_args)
            except NonFiniteStateError as err:
                bad.reshape(-1)[err.worlds] = True
        if not self._all_docked:
            self._fall_attachment()
        return bad

    def step_motors(self, motor_cmd) -> np.ndarray:
        """Every module's two motor commands (R, 2, 2), N, held one control period.

        Docked robots: module k drives quad motors 2k, 2k + 1. Returns (R, 2) non-finite flags.
        """
        u = np.ascontiguousarray(motor_cmd, dtype=float)
        R = self.num_robots
        if u.shape != (R, N_MODULES, 2):
            raise ValueError(f"motor_cmd must have shape {(R, N_MODULES, 2)}, got {u.shape}")
        qp, mp = self._period_plans
        return self._run(_rig_period, (self.quad, qp, onboard.MODE_MOTORS, u.reshape(R, 4), self._entries), _rig_period,
                         (self.modules, mp, onboard.MODE_MOTORS, u.reshape(N_MODULES * R, 2), self._entries))

    def step_split_thrust_torque(self, motor_cmd, total_thrust, tau_d) -> np.ndarray:
        """Docked robots: motor commands (R, 2, 2); split modules: the paper's ground-station
        command, collective thrust (R, 2) N and inertial torque (R, 2, 2) N m, turned into
        motor thrusts on board at every tick from the module's own psi."""
        u = np.ascontiguousarray(motor_cmd, dtype=float)
        R = self.num_robots
        return self._run(_rig_period, (self.quad, self._period_plans[0], onboard.MODE_MOTORS, u.reshape(R, 4),
                                       self._entries),
                         self.modules.step_thrust_torque, (np.reshape(total_thrust, -1), np.reshape(tau_d, (-1, 2))))

    def step_onboard(self, quad_law, module_law) -> np.ndarray:
        """On-board laws at every tick: ``quad_law(gyro (R, 2, 3), psi (R, 2)) -> (R, 4)`` for the
        docked bodies (gyro in the quad frame, each board's yaw of its own module) and
        ``module_law(gyro (2R, 1, 3), psi (2R, 1)) -> (2R, 2)`` for the module bodies."""
        return self._run(self.quad.step_onboard, (quad_law,), self.modules.step_onboard, (module_law,))

    def step_compiled(self, period, quad_args: tuple, module_args: tuple) -> np.ndarray:
        """A compiled on-board law at every tick (no Python per tick): ``period`` (see
        :meth:`FlightRig.step_compiled`) on the docked bodies with ``quad_args`` and on the module
        bodies with ``module_args`` (module k of robot r is module-rig row ``2 r + k``). Returns
        (R, 2) non-finite flags."""
        return self._run(self.quad.step_compiled, (period, *quad_args), self.modules.step_compiled,
                         (period, *module_args))

    # ----------------------------------------------------------------- sensing
    def measure(self, robots=None) -> Measurement:
        """Every module's view, (R, 2, ...) arrays: mocap position / velocity estimate of the
        body it is on (docked: the quadcopter, whose markers the motion capture tracks; split:
        its own body), the mocap rotation of its own module frame, its own board's gyro (module
        frame) and fused yaw. Only bodies being simulated are sampled; with ``robots`` only those
        robots' bodies (e.g. robots just reset). Rows not sampled keep their last values.
        The arrays are the world's own buffers (overwritten by the next call)."""
        if robots is None:
            sel = self._ms_all
        else:
            sel = self._ms_sel
            sel[:] = 0
            sel[self._idx(robots)] = 1
        # one compiled call where both rigs' kernels may draw their noise from the per-world streams
        # (the floats FlightRig.measure draws; inside a reset's resetting() block they may not)
        plan = self._ms_plan
        if plan is not None and self.quad.rng.streams() is not None and self.modules.rng.streams() is not None:
            run = self._entries.get("measure")
            if run is None:
                runner = run_measure_plan_parallel if self.num_robots >= dynamics.PARALLEL_MIN_WORLDS else run_measure_plan
                run = self._entries["measure"] = entry_point(runner, plan, sel)
            run(plan, sel)
            return self._views
        qsel = self.docked & (sel != 0)
        msel = (self.modules.sim.active != 0) & np.repeat(sel != 0, N_MODULES)
        _sample(self.quad, qsel, self._qbuf)
        _sample(self.modules, msel, self._mbuf)
        v = self._views
        module_views(self.docked, msel, self._qbuf, self._mbuf, self.module_rot, v.position, v.velocity, v.rotation,
                     v.xi, v.gyro, v.psi)
        return v

    # ----------------------------------------------------------------- true state
    def body_state(self) -> np.ndarray:
        """(R, 2, 13) true state of the body each module is on (docked: the quadcopter's, with
        its attitude expressed in the module frame; split: the module's own)."""
        R = self.num_robots
        out = np.zeros((R, N_MODULES, STATE_DIM))
        xq = self.quad.sim.state[:, :STATE_DIM]
        xm = self.modules.sim.state[:, :STATE_DIM].reshape(R, N_MODULES, STATE_DIM)
        out[:] = np.where(self.docked[:, None, None], xq[:, None, :], xm)
        return out

    def rotations(self) -> np.ndarray:
        """(R, 2, 3, 3) true module-frame rotation of every module (docked: quad R @ rot_k)."""
        Rq = quat_to_rot(self.quad.sim.quaternion)
        Rm = quat_to_rot(self.modules.sim.quaternion).reshape(self.num_robots, N_MODULES, 3, 3)
        docked = np.einsum("rij,kjm->rkim", Rq, self.module_rot)
        return np.where(self.docked[:, None, None, None], docked, Rm)

    def crashed(self) -> np.ndarray:
        """(R, 2) bool: the body the module is on hit the floor too fast since its reset/split."""
        qc = self.quad.sim.crashed
        mc = self.modules.sim.crashed.reshape(self.num_robots, N_MODULES)
        return np.where(self.docked[:, None], qc[:, None], mc & self.module_alive)

    def body_positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bodies for collision checks: positions (R, 2, 3), half-heights (R, 2), present (R, 2).

        A docked robot is one body (slot 0; slot 1 absent)."""
        R = self.num_robots
        p = self.modules.sim.position.reshape(R, N_MODULES, 3).copy()
        present = ~self.docked[:, None] & self.module_alive
        half = np.full((R, N_MODULES), MODULE_HALF_HEIGHT)
        p[self.docked, 0] = self.quad.sim.position[self.docked]
        present[self.docked, 0] = True
        half[self.docked, 0] = MODULE_HALF_HEIGHT + 0.5 * self.params.module_offset
        return p, half, present

    def collisions(self, robots_per_arena: int = 1) -> np.ndarray:
        """(R, 2) bool: the body of this module overlaps another body of its arena (its own
        partner or another robot's body; arenas are consecutive groups of ``robots_per_arena``)."""
        p, half, present = self.body_positions()
        K = int(robots_per_arena)
        A = self.num_robots // K
        radius = self.params.cw.arm_length + self.params.cw.prop_radius
        pb = p.reshape(A, K * N_MODULES, 3)
        hb = half.reshape(A, K * N_MODULES)
        on = present.reshape(A, K * N_MODULES)
        dxy = np.linalg.norm(pb[:, :, None, :2] - pb[:, None, :, :2], axis=-1)
        dz = np.abs(pb[:, :, None, 2] - pb[:, None, :, 2])
        hit = (dxy < 2 * radius) & (dz < hb[:, :, None] + hb[:, None, :]) & on[:, :, None] & on[:, None, :]
        hit &= ~np.eye(K * N_MODULES, dtype=bool)[None]
        hit = hit.any(axis=2).reshape(self.num_robots, N_MODULES)
        # a docked robot's single body stands for both of its modules
        hit[self.docked, 1] = hit[self.docked, 0]
        return hit


# the rigs' last samples, one row per body (SplitFlyerWorld._qbuf / _mbuf): position, velocity,
# rotation (row-major), every board's gyro and fused yaw (the quadcopter's two boards, a module's one)
QB_POS, QB_VEL, QB_ROT, QB_GYRO, QB_PSI, QB_SIZE = 0, 3, 6, 15, 21, 23
MB_POS, MB_VEL, MB_ROT, MB_GYRO, MB_PSI, MB_SIZE = 0, 3, 6, 15, 18, 19


@_jit
def module_views(docked, active_m, qbuf, mbuf, module_rot, pos, vel, rot, xi, gyro, psi):
    """Each module's view (R, 2, ...) from the two rigs' last samples (``qbuf`` (R, QB_SIZE),
    ``mbuf`` (2R, MB_SIZE)): docked, the quadcopter's mocap with the module's own frame (R rot_k),
    its own board's gyro in the module frame (g @ rot_k) and its fused yaw; split, its own body's
    where ``active_m`` (module rows sampled; the others keep their views). ``xi`` of every view from
    its rotation (-R[1, 2], R[0, 2])."""
    R = docked.shape[0]
    for r in range(R):
        for k in range(2):
            if docked[r] != 0:
                for i in range(3):
                    pos[r, k, i] = qbuf[r, QB_POS + i]
                    vel[r, k, i] = qbuf[r, QB_VEL + i]
                    for c in range(3):
                        s = 0.0
                        for j in range(3):
                            s += qbuf[r, QB_ROT + 3 * i + j] * module_rot[k, j, c]
                        rot[r, k, i, c] = s
                    s = 0.0
                    for j in range(3):
                        s += qbuf[r, QB_GYRO + 3 * k + j] * module_rot[k, j, i]
                    gyro[r, k, i] = s
                psi[r, k] = qbuf[r, QB_PSI + k]
            else:
                row = 2 * r + k
                if active_m[row] != 0:
                    for i in range(3):
                        pos[r, k, i] = mbuf[row, MB_POS + i]
                        vel[r, k, i] = mbuf[row, MB_VEL + i]
                        gyro[r, k, i] = mbuf[row, MB_GYRO + i]
                        for c in range(3):
                            rot[r, k, i, c] = mbuf[row, MB_ROT + 3 * i + c]
                    psi[r, k] = mbuf[row, MB_PSI]
            xi[r, k, 0] = -rot[r, k, 1, 2]
            xi[r, k, 1] = rot[r, k, 0, 2]


@_jit
def _sample_rows(rows, n, x, sp, heads, pos_buf, rot_buf, psi_hist, psi, board_yaw, last_pos, vel, fresh, gyro, streams,
                 noise, o_pos, o_rot, o_xi, o_psi, buf, b_pos, b_vel, b_rot, b_gyro, b_psi):
    """The mocap sample of bodies ``rows[:n]`` of one rig (:func:`~splitflyer_env.sensors.mocap_measure`,
    each body drawing its noise from its own stream), kept in ``buf`` (one row per body, the
    columns at ``b_*``) with the body's velocity estimate, boards' gyros and fused yaws after it."""
    if n == 0:
        return
    mocap_measure(x, rows[:n], noise, sp, heads, pos_buf, rot_buf, psi_hist, psi, board_yaw, last_pos, vel, fresh,
                  o_pos, o_rot, o_xi, streams, o_psi)
    n_imu = psi.shape[1]
    for j in range(n):
        w = rows[j]
        for i in range(3):
            buf[w, b_pos + i] = o_pos[j, i]
            buf[w, b_vel + i] = vel[w, i]
            for c in range(3):
                buf[w, b_rot + 3 * i + c] = o_rot[j, i, c]
        for b in range(n_imu):
            for i in range(3):
                buf[w, b_gyro + 3 * b + i] = gyro[w, b, i]
            buf[w, b_psi + b] = psi[w, b]


SAMPLE_BLOCK = 32  # bodies per task of the parallel measure


def _measure_views_impl(sel, docked, active_m,
                        qx, q_sp, q_heads, q_pos_buf, q_rot_buf, q_psi_hist, q_psi, q_board_yaw, q_last_pos, q_vel,
                        q_fresh, q_gyro, q_streams,
                        mx, m_sp, m_heads, m_pos_buf, m_rot_buf, m_psi_hist, m_psi, m_board_yaw, m_last_pos, m_vel,
                        m_fresh, m_gyro, m_streams,
                        rows, msel, noise, o_pos, o_rot, o_xi, o_psi,
                        qbuf, mbuf, module_rot, pos, vel, rot, xi, gyro, psi):
    """:meth:`SplitFlyerWorld.measure` in one call: the docked bodies of the robots ``sel`` (R,)
    and the simulated modules (``active_m`` (2R,)) of those robots sampled, each rig drawing from
    its per-world streams, their samples kept (``qbuf``, ``mbuf``), then every module's view
    (:func:`module_views`). ``rows`` ... ``o_psi``: scratch of 2R rows (``msel``: the module rows sampled).

    Bodies in blocks of ``SAMPLE_BLOCK``, then robots in such blocks (a ``prange`` in the parallel
    build, :func:`measure_views_parallel`): no body reads another's rows, so every body gets the
    floats of one pass."""
    R = docked.shape[0]
    n = 0
    for r in range(R):
        if docked[r] and sel[r] != 0:
            rows[n] = r
            n += 1
    for c in nb.prange((n + SAMPLE_BLOCK - 1) // SAMPLE_BLOCK):
        lo = c * SAMPLE_BLOCK
        hi = min(n, lo + SAMPLE_BLOCK)
        _sample_rows(rows[lo:hi], hi - lo, qx, q_sp, q_heads, q_pos_buf, q_rot_buf, q_psi_hist, q_psi, q_board_yaw,
                     q_last_pos, q_vel, q_fresh, q_gyro, q_streams, noise[lo:hi], o_pos[lo:hi], o_rot[lo:hi],
                     o_xi[lo:hi], o_psi[lo:hi], qbuf, QB_POS, QB_VEL, QB_ROT, QB_GYRO, QB_PSI)
    n = 0
    for w in range(2 * R):
        on = active_m[w] != 0 and sel[w // 2] != 0
        msel[w] = on
        if on:
            rows[n] = w
            n += 1
    for c in nb.prange((n + SAMPLE_BLOCK - 1) // SAMPLE_BLOCK):
        lo = c * SAMPLE_BLOCK
        hi = min(n, lo + SAMPLE_BLOCK)
        _sample_rows(rows[lo:hi], hi - lo, mx, m_sp, m_heads, m_pos_buf, m_rot_buf, m_psi_hist, m_psi, m_board_yaw,
                     m_last_pos, m_vel, m_fresh, m_gyro, m_streams, noise[lo:hi], o_pos[lo:hi], o_rot[lo:hi],
                     o_xi[lo:hi], o_psi[lo:hi], mbuf, MB_POS, MB_VEL, MB_ROT, MB_GYRO, MB_PSI)
    for c in nb.prange((R + SAMPLE_BLOCK - 1) // SAMPLE_BLOCK):
        lo = c * SAMPLE_BLOCK
        hi = min(R, lo + SAMPLE_BLOCK)
        module_views(docked[lo:hi], msel[2 * lo:2 * hi], qbuf[lo:hi], mbuf[2 * lo:2 * hi], module_rot, pos[lo:hi],
                     vel[lo:hi], rot[lo:hi], xi[lo:hi], gyro[lo:hi], psi[lo:hi])


measure_views = jit()(_clone(_measure_views_impl, "measure_views"))
measure_views_parallel = jit(parallel=True)(_clone(_measure_views_impl, "measure_views_parallel"))


# measure_views' arguments after ``sel``, in its order (SplitFlyerWorld._ms_plan)
MEASURE_PLAN_FIELDS = (
    "docked", "active_m",
    "qx", "q_sp", "q_heads", "q_pos_buf", "q_rot_buf", "q_psi_hist", "q_psi", "q_board_yaw", "q_last_pos", "q_vel",
    "q_fresh", "q_gyro", "q_streams",
    "mx", "m_sp", "m_heads", "m_pos_buf", "m_rot_buf", "m_psi_hist", "m_psi", "m_board_yaw", "m_last_pos", "m_vel",
    "m_fresh", "m_gyro", "m_streams",
    "rows", "msel", "noise", "o_pos", "o_rot", "o_xi", "o_psi",
    "qbuf", "mbuf", "module_rot", "pos", "vel", "rot", "xi", "gyro", "psi",
)


@structref.register
class _MeasurePlanType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class MeasurePlan(structref.StructRefProxy):
    """:func:`measure_views`' arguments after ``sel`` held once (views of the world's and its rigs'
    arrays, never rebound: a snapshot restores arrays in place). Built by :func:`new_measure_plan`
    only (compiled and cached; the proxy's Python constructor would compile at every start)."""


structref.define_proxy(MeasurePlan, _MeasurePlanType, list(MEASURE_PLAN_FIELDS))


@_jit
def new_measure_plan(docked, active_m, qx, q_sp, q_heads, q_pos_buf, q_rot_buf, q_psi_hist, q_psi, q_board_yaw,
                     q_last_pos, q_vel, q_fresh, q_gyro, q_streams, mx, m_sp, m_heads, m_pos_buf, m_rot_buf,
                     m_psi_hist, m_psi, m_board_yaw, m_last_pos, m_vel, m_fresh, m_gyro, m_streams, rows, msel, noise,
                     o_pos, o_rot, o_xi, o_psi, qbuf, mbuf, module_rot, pos, vel, rot, xi, gyro, psi):
    """A :class:`MeasurePlan` of these arrays (views, not copies)."""
    return MeasurePlan(docked, active_m, qx, q_sp, q_heads, q_pos_buf, q_rot_buf, q_psi_hist, q_psi, q_board_yaw,
                       q_last_pos, q_vel, q_fresh, q_gyro, q_streams, mx, m_sp, m_heads, m_pos_buf, m_rot_buf,
                       m_psi_hist, m_psi, m_board_yaw, m_last_pos, m_vel, m_fresh, m_gyro, m_streams, rows, msel,
                       noise, o_pos, o_rot, o_xi, o_psi, qbuf, mbuf, module_rot, pos, vel, rot, xi, gyro, psi)


@_jit
def run_measure_plan(p, sel):
    """:func:`measure_views` of the robots ``sel`` on ``p``'s arrays."""
    measure_views(sel, p.docked, p.active_m, p.qx, p.q_sp, p.q_heads, p.q_pos_buf, p.q_rot_buf, p.q_psi_hist, p.q_psi,
                  p.q_board_yaw, p.q_last_pos, p.q_vel, p.q_fresh, p.q_gyro, p.q_streams, p.mx, p.m_sp, p.m_heads,
                  p.m_pos_buf, p.m_rot_buf, p.m_psi_hist, p.m_psi, p.m_board_yaw, p.m_last_pos, p.m_vel, p.m_fresh,
                  p.m_gyro, p.m_streams, p.rows, p.msel, p.noise, p.o_pos, p.o_rot, p.o_xi, p.o_psi, p.qbuf, p.mbuf,
                  p.module_rot, p.pos, p.vel, p.rot, p.xi, p.gyro, p.psi)


@_jit
def run_measure_plan_parallel(p, sel):
    """:func:`run_measure_plan` through the parallel build (a batch of ``PARALLEL_MIN_WORLDS`` robots or more)."""
    measure_views_parallel(sel, p.docked, p.active_m, p.qx, p.q_sp, p.q_heads, p.q_pos_buf, p.q_rot_buf, p.q_psi_hist,
                           p.q_psi, p.q_board_yaw, p.q_last_pos, p.q_vel, p.q_fresh, p.q_gyro, p.q_streams, p.mx,
                           p.m_sp, p.m_heads, p.m_pos_buf, p.m_rot_buf, p.m_psi_hist, p.m_psi, p.m_board_yaw,
                           p.m_last_pos, p.m_vel, p.m_fresh, p.m_gyro, p.m_streams, p.rows, p.msel, p.noise, p.o_pos,
                           p.o_rot, p.o_xi, p.o_psi, p.qbuf, p.mbuf, p.module_rot, p.pos, p.vel, p.rot, p.xi, p.gyro,
                           p.psi)


# FlightRig._fast_period: the rig's control-period arguments after mode and command, in their order
# (splitflyer_env.onboard.control_period)
RIG_PERIOD_PLAN_FIELDS = (
    "x", "noise", "ticks", "subs", "sp", "bias", "gyro", "psi", "arm", "wp", "gp", "feet", "ext", "plat", "diag",
    "status", "ucmd", "active", "est_on", "acc_noise", "acc_bias", "board_pos", "v_prev", "w_prev", "accel", "q_est",
    "integral", "streams",
)


@structref.register
class _RigPeriodPlanType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class RigPeriodPlan(structref.StructRefProxy):
    """A rig's :attr:`FlightRig._fast_period` held once (the rig's own arrays, never rebound)."""


structref.define_proxy(RigPeriodPlan, _RigPeriodPlanType, list(RIG_PERIOD_PLAN_FIELDS))


@_jit
def new_rig_period_plan(x, noise, ticks, subs, sp, bias, gyro, psi, arm, wp, gp, feet, ext, plat, diag, status, ucmd,
                        active, est_on, acc_noise, acc_bias, board_pos, v_prev, w_prev, accel, q_est, integral,
                        streams):
    """A :class:`RigPeriodPlan` of these arrays and scalars (views, not copies)."""
    return RigPeriodPlan(x, noise, ticks, subs, sp, bias, gyro, psi, arm, wp, gp, feet, ext, plat, diag, status, ucmd,
                         active, est_on, acc_noise, acc_bias, board_pos, v_prev, w_prev, accel, q_est, integral,
                         streams)


@_jit
def run_rig_period_plan(p, mode, u):
    """:func:`~splitflyer_env.onboard.control_period` (serial build) of the command ``u`` on ``p``'s arrays."""
    return control_period_serial(mode, u, p.x, p.noise, p.ticks, p.subs, p.sp, p.bias, p.gyro, p.psi, p.arm, p.wp, p.gp,
                                 p.feet, p.ext, p.plat, p.diag, p.status, p.ucmd, p.active, p.est_on, p.acc_noise,
                                 p.acc_bias, p.board_pos, p.v_prev, p.w_prev, p.accel, p.q_est, p.integral, p.streams)


# for rigs of fewer than SOA_MIN_LANES worlds (one arena): the control period without the lanes' code
run_rig_period_plan_alone = _jit(_clone(run_rig_period_plan.py_func, "run_rig_period_plan_alone",
                                        control_period_serial=control_period_alone))


def _rig_period(rig: FlightRig, plan, mode: int, u: np.ndarray, entries: dict) -> None:
    """``rig``'s control period on the command ``u`` (C-contiguous float64, the rig's command
    shape), as :meth:`FlightRig._run`: through its plan where the kernel may draw from the
    per-world streams (not inside a reset's resetting block), the same errors. ``entries``: the
    world's entry points, where the plan runner's is kept (by the plan)."""
    if plan is None or rig.rng.streams() is None:
        rig._run(mode, u)
        return
    run = entries.get(id(plan))
    if run is None:
        runner = run_rig_period_plan_alone if rig._alone else run_rig_period_plan
        run = entries[id(plan)] = entry_point(runner, plan, mode, u)
    n_bad = run(plan, mode, u)
    if n_bad:
        if n_bad < 0:
            raise ValueError(f"command contains non-finite values: {u[~np.isfinite(u)][:4]}")
        raise NonFiniteStateError(np.flatnonzero(rig.sim._status & dynamics.STATUS_NONFINITE))


def _sample(rig: FlightRig, sel: np.ndarray, buf: np.ndarray) -> None:
    """Take ``rig``'s mocap sample of the rows ``sel`` (mask) through :meth:`FlightRig.measure`
    into ``buf`` (``_qbuf`` / ``_mbuf`` layout); rows not selected keep their values."""
    if not sel.any():
        return
    rows = None if sel.all() else np.flatnonzero(sel)
    m = rig.measure(rows)
    n = m.position.shape[0]
    b = slice(None) if rows is None else rows
    n_imu = rig.n_imu
    buf[b, 0:3] = m.position
    buf[b, 3:6] = m.velocity
    buf[b, 6:15] = m.rotation.reshape(n, 9)
    buf[b, 15:15 + 3 * n_imu] = m.gyro.reshape(n, 3 * n_imu)
    buf[b, 15 + 3 * n_imu:15 + 4 * n_imu] = m.psi_boards


def rest_height(params) -> float:
    """CoM height of a vehicle standing on its feet, m."""
    return float(-np.min(params.feet[:, 2]))


__all__ = ["SplitFlyerWorld", "MODULE_HALF_HEIGHT", "N_MODULES", "rest_height"]
