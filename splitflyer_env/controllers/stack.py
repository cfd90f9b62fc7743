"""The modules' flight software: mode detection + both laws, one identical copy per module.

:class:`ModuleFlightSoftware` is what runs for one module (batched over N worlds): mode detection
on the module's own yaw rate (:class:`~.mode.ModeDetector`), the paper's bicopter law
(:class:`~.bicopter.BicopterController` + on-board torque generation) and the decentralised
quadcopter law (:class:`~.quad.QuadController`, keeping only this module's two motors), compiled
per world (:mod:`.firmware`; the numpy classes are the reference). It sees only its own view: the
ground station's mocap feedback of the rigid body it is part of, its own gyro and its own yaw
estimate.

:class:`FlightStack` wires one (bicopter rig) or two (quadcopter rig) copies to a
:class:`~splitflyer_env.rig.FlightRig`: ``stack.step(rig, p_d, v_d, a_d)`` runs one 100-Hz
ground-station period (measure, per-module decisions, on-board ticks). Before ``armed`` a module
idles its motors (the paper's launch platform spins the bicopter up before take-off) and its
controllers stay reset; the mode is decided while idling and in the first seconds of flight.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..params import BicopterParams, QuadParams
from ..rig import FlightRig, Measurement
from ..sensors import ATTITUDE_SOURCES, xi_from_rotation
from . import firmware as FW
from ._checks import world_index
from .bicopter import BicopterController, BicopterGains
from .mode import BICOPTER, QUAD, ModeDetector
from .quad import MODULE_MOTORS, QuadController, QuadGains, board_attitudes, board_estimates, mixer_inverse

# no board attitude estimates for two boards (the mocap rotation restarts them): empty, shared by every call
_NO_ATT_2 = np.zeros((0, 2, 3, 3))


def _module_slot(module: BicopterParams) -> int:
    """Quad slot of a module: 0 = CW (motors 0, 1), 1 = CCW (motors 2, 3)."""
    return 0 if module.spin_dir == 1 else 1


class ModuleFlightSoftware:
    """One module's firmware + ground-station law, for N worlds: **the** built-in baseline.

    The same object flies the paper's scenarios (through :class:`FlightStack`), the multi-agent
    env (one per module agent) and the single-agent residual envs (``mode`` forced to the law
    of their vehicle), with a residual hook (:attr:`residual`).

    Every tick runs compiled per-world laws (:mod:`.firmware`) on explicit state arrays (``_f``,
    ``_i``, ``_b``, one row per world; the attributes below are views of them): the same floats
    for a world whatever the batch size. The numpy controllers (:class:`.BicopterController`,
    :class:`.QuadController`, :class:`.ModeDetector`) are the reference they are tested against.
    The on-board part runs inside the rig's compiled control period (:meth:`step_boards`), or
    per tick from Python (:meth:`onboard`).

    Args:
        module: the module's :class:`BicopterParams` (its delta picks its quad slot).
        num_worlds: N.
        quad_params: the quadcopter the module believes it may be part of.
        bicopter_gains, quad_gains: gains of the two laws.
        idle_thrust_ratio: total thrust of the module before take-off, fraction of its weight.
        detector: keyword arguments of :class:`ModeDetector`.
        control_hz, onboard_hz: loop rates, Hz.
        mode: ``"auto"`` (the paper's mode detection), or ``"bicopter"`` / ``"quad"`` to run only
            that law (a single-agent env knows what it flies).
        spin_check_rate: rad/s, the bicopter law's wrong-module check (``math.inf``: off).
        attitude_source: ``"mocap"`` or ``"onboard"``: the quadcopter law's attitude estimate
            restarts at each ground tick at the view's mocap rotation or at the module board's
            own estimate (``view.attitude_boards``, or ``body_attitude``), then is propagated on
            board with the gyro (both compiled).

    State views (N, ...): ``mode`` (law flown), ``armed``, ``released``, ``residual`` (N, 4);
    the bicopter law's ``T``, ``tau`` (its last command), ``xi_d``, ``xi_filtered``,
    ``xi_tilde``, ``torque_active``, ``integral``; the quadcopter law's ``force_d``, ``R_d``,
    ``R_est``, ``e_R``, ``quad_integral`` and ``last_T``, ``last_M`` ((T, M) at the latest
    on-board tick, before the residual).
    """

    MODES = ("auto", "bicopter", "quad")
    # configuration constants and scratch (rebuilt from the arguments, not copied by snapshots)
    _STATE_CONSTANTS = ("_c", "_all", "_ones", "_bad", "_no_det", "_no_body", "_yaw0", "_no_cmd")

    def __init__(self, module: BicopterParams, num_worlds: int = 1, quad_params: QuadParams | None = None,
                 bicopter_gains: BicopterGains | None = None, quad_gains: QuadGains | None = None,
                 idle_thrust_ratio: float = 0.3, detector: dict | None = None, control_hz: float = 100.0,
                 onboard_hz: float = 200.0, mode: str = "auto", spin_check_rate: float = 8.7,
                 attitude_source: str = "mocap"):
        if not isinstance(module, BicopterParams):
            raise ValueError(f"module must be BicopterParams, got {type(module).__name__}")
        if not (math.isfinite(idle_thrust_ratio) and 0 <= idle_thrust_ratio < 1):
            raise ValueError(f"idle_thrust_ratio must be in [0, 1), got {idle_thrust_ratio!r}")
        if mode not in self.MODES:
            raise ValueError(f"mode must be one of {list(self.MODES)}, got {mode!r}")
        if attitude_source not in ATTITUDE_SOURCES:
            raise ValueError(f"attitude_source must be one of {ATTITUDE_SOURCES}, got {attitude_source!r}")
        self.attitude_source = attitude_source
        self.module = module
        self.num_worlds = n = int(num_worlds)
        self.slot = _module_slot(module)
        if quad_params is None:
            quad_params = QuadParams(cw=module, ccw=module.replace(spin_dir=-1)) if module.spin_dir == 1 else QuadParams(
                cw=module.replace(spin_dir=1), ccw=module)
        self.quad_params = quad_params
        self.rot = quad_params.module_rotations[self.slot]  # module body -> quad body
        self.forced = {"auto": None, "quad": QUAD, "bicopter": BICOPTER}[mode]
        # the reference laws validate the settings; their settings are packed into the constants
        detector = ModeDetector(1, control_hz=control_hz, **(detector or {}))
        bicopter = BicopterController(module, 1, bicopter_gains, control_hz, spin_check_rate=spin_check_rate)
        quad = QuadController(quad_params, 1, quad_gains, control_hz, onboard_hz)
        self.bicopter_gains, self.quad_gains = bicopter.gains, quad.gains
        self.detector_settings = dict(threshold=detector.threshold, debounce_ticks=detector.debounce_ticks,
                                      window_ticks=detector.window_ticks)
        self.idle_thrust = idle_thrust_ratio * module.weight
        self._thrust_scale = module.mass / quad_params.mass  # the module's share of the quad law's thrust
        mixer_rows = mixer_inverse(quad_params)[MODULE_MOTORS[self.slot]]
        self._c = FW.pack_constants(forced=self.forced, idle_thrust=self.idle_thrust, module=module, bicopter=bicopter,
                                    quad=quad, detector=detector, thrust_scale=self._thrust_scale,
                                    mixer_rows=mixer_rows, rot=self.rot)
        self._f = np.zeros((n, FW.NF))
        self._i = np.zeros((n, FW.NI), dtype=np.int64)
        self._b = np.zeros((n, FW.NB), dtype=bool)
        self._all = np.arange(n, dtype=np.int64)
        self._ones = np.ones(n, dtype=bool)
        self._bad = np.zeros(n, dtype=bool)
        self._no_det = np.zeros(0)
        self._no_body = np.zeros((0, 3, 3))
        self._yaw0 = np.zeros(1)
        self._no_cmd = np.zeros((0, 3))
        self.reset()

    # ----------------------------------------------------------------- state views
    def _fv(self, k, width=None):
        return self._f[:, k] if width is None else self._f[:, k:k + width]

    mode = property(lambda self: self._i[:, FW.I_MODE], doc="(N,) int64: the law flown (QUAD / BICOPTER).")
    armed = property(lambda self: self._b[:, FW.B_ARMED], doc="(N,) bool: armed at the last ground tick.")
    released = property(lambda self: self._b[:, FW.B_RELEASED], doc="(N,) bool: released from the quadcopter.")
    torque_active = property(lambda self: self._b[:, FW.B_ACTIVE], doc="(N,) bool: bicopter law's torque on.")
    residual = property(lambda self: self._fv(FW.F_RES, 4), doc=(
        "(N, 4) residual hook, added to this module's command of whichever law runs: quadcopter law: to (T, M_x, "
        "M_y, M_z) in the quad frame before this module's mixer rows; bicopter law: columns 0-2 to (T, tau_x, tau_y) "
        "(inertial) before torque generation."))
    T = property(lambda self: self._fv(FW.F_T), doc="(N,) N: the bicopter law's last collective thrust.")
    total_thrust = T
    tau = property(lambda self: self._fv(FW.F_TAU, 2), doc="(N, 2) N m: the bicopter law's last inertial torque.")
    xi_d = property(lambda self: self._fv(FW.F_XI_D, 2), doc="(N, 2) rad: the bicopter law's saturated xi_d.")
    xi_filtered = property(lambda self: self._fv(FW.F_XI_F, 2), doc="(N, 2) rad: low-passed measured xi.")
    xi_tilde = property(lambda self: self._fv(FW.F_XI_T, 2), doc="(N, 2) rad: xi_filtered - xi_d.")
    integral = property(lambda self: self._fv(FW.F_BI_INT, 3), doc="(N, 3) m s: the bicopter law's integral.")
    quad_integral = property(lambda self: self._fv(FW.F_Q_INT, 3), doc="(N, 3) m s: the quad law's integral.")
    force_d = property(lambda self: self._fv(FW.F_F_D, 3), doc="(N, 3) N: the quad law's F_des (world frame).")
    R_d = property(lambda self: self._fv(FW.F_R_D, 9).reshape(-1, 3, 3), doc="(N, 3, 3): the quad law's R_des.")
    R_est = property(lambda self: self._fv(FW.F_R_EST, 9).reshape(-1, 3, 3), doc="(N, 3, 3): attitude estimate.")
    e_R = property(lambda self: self._fv(FW.F_E_R, 3), doc="(N, 3): the quad law's last attitude error.")
    last_T = property(lambda self: self._fv(FW.F_LAST_T), doc="(N,) N: the quad law's T at the latest on-board tick.")
    last_M = property(lambda self: self._fv(FW.F_LAST_M, 3), doc="(N, 3) N m: its M (quad frame).")

    @property
    def firmware(self) -> tuple:
        """(float state, int state, flags, constants) arrays of the compiled laws."""
        return self._f, self._i, self._b, self._c

    def reset(self, worlds=None) -> None:
        idx = world_index(worlds, self.num_worlds)
        f = self._f[idx]
        f[:] = 0.0
        f[:, FW.F_F_D + 2] = self.quad_params.weight
        f[:, [FW.F_R_D, FW.F_R_D + 4, FW.F_R_D + 8, FW.F_R_EST, FW.F_R_EST + 4, FW.F_R_EST + 8]] = 1.0
        self._f[idx] = f
        self._i[idx] = 0
        self._i[idx, FW.I_MODE] = QUAD if self.forced is None else self.forced
        self._b[idx] = False
        self._b[idx, FW.B_FRESH] = True

    def release(self, worlds) -> None:
        """The module has come apart from its partner (mid-air or on the floor) in ``worlds``.

        Its board knows (it opened the latch), so it re-opens mode detection (the paper's
        take-off rule: bicopter law once ``|psi_dot| > 8.7 rad/s``) and, until the spin is
        detected, flies the quadcopter law on its own two motors without the yaw channel (the
        module cannot oppose its own reaction torque: fighting it would only cost thrust) and
        with its thrust share scaled to its own weight. Documented mid-air strategy; a released
        module's spin builds up from its own reaction torque (about 0.7 s from rest to 8.7 rad/s).
        """
        idx = np.arange(self.num_worlds)[np.asarray(worlds)]
        self._i[idx, FW.I_COUNT] = 0  # the detector starts over
        self._i[idx, FW.I_FLOWN] = 0
        if self.forced is None:
            self._i[idx, FW.I_MODE] = QUAD
        self._b[idx, FW.B_RELEASED] = True

    def dock(self, worlds) -> None:
        """The module has latched onto its partner in ``worlds`` (a re-docking,
        :meth:`splitflyer_env.world.SplitFlyerWorld.dock`). Its board knows (it closed the latch),
        so it restarts as at power-up in the docked configuration (:meth:`reset`: the quadcopter
        law, fresh integrators and attitude estimate, mode detection re-armed). It does not need
        the paper's take-off detection to tell: that reads the yaw rate, and the clutch leaves the
        docked body near zero yaw rate whichever law is right, so the latch is the better sensor."""
        self.reset(worlds)

    # ----------------------------------------------------------------- ground-station tick
    def ground_tick(self, view: Measurement, gyro_z, p_d, v_d, a_d, yaw_d=0.0, armed=True, worlds=None,
                    body_view: Measurement | None = None, nonfinite: str = "raise", body_attitude=None):
        """Decide the mode and run the laws' 100-Hz parts on this module's view.

        ``view``: mocap feedback of the module's frame (rotation, xi in the module frame);
        ``gyro_z`` this board's yaw rate (None: ``view.gyro[:, 0, 2]``). ``worlds``: tick only
        those (arrays one row each). ``body_view``: the same feedback in the quadcopter's frame,
        when the caller has it (the quadcopter law then reads its rotation instead of
        re-expressing ``view``'s). With ``attitude_source="onboard"`` the quadcopter law's estimate
        restarts at the board's own estimate: ``body_attitude`` (k, 3, 3) in the quadcopter's frame
        when the caller has it, else ``view.attitude_boards[:, 0]`` (module frame) re-expressed.
        ``nonfinite``: ``"raise"`` (``ValueError`` on a non-finite
        input, nothing changed) or ``"placeholder"`` (the world's measurement row is replaced by
        zeros and an identity rotation, the other worlds are unaffected); returns the (k,) bool
        mask of the rows replaced (all False with ``"raise"``).
        """
        n = self.num_worlds
        if worlds is None:
            rows, k = self._all, n
        else:
            rows = np.ascontiguousarray(world_index(worlds, n), dtype=np.int64)
            k = rows.shape[0]
        pos = _rows("view.position", view.position, (3,), k)
        vel = _rows("view.velocity", view.velocity, (3,), k)
        rot = _rows("view.rotation", view.rotation, (3, 3), k)
        xi = _rows("view.xi", view.xi, (2,), k)
        gyro = np.ascontiguousarray(view.gyro, dtype=float)
        if gyro.ndim != 3 or gyro.shape[0] != k or gyro.shape[1] < 1 or gyro.shape[2] != 3:
            raise ValueError(f"view.gyro must have shape ({k}, n_imu, 3), got {gyro.shape}")
        det = self._no_det if gyro_z is None else _rows("gyro_z", np.reshape(gyro_z, -1), (), k)
        body = self._no_body if body_view is None else _rows("body_view.rotation", body_view.rotation, (3, 3), k)
        att = self._no_body
        if self.attitude_source == "onboard" and self.forced != BICOPTER:
            if body_attitude is None:
                body_attitude = board_attitudes(view, "onboard", 1)[:, 0] @ self.rot.T
            att = _rows("body_attitude", body_attitude, (3, 3), k)
        p_d = _rows("p_d", p_d, (3,), k, broadcast=True)
        v_d = _rows("v_d", v_d, (3,), k, broadcast=True)
        a_d = _rows("a_d", a_d, (3,), k, broadcast=True)
        kr = max(p_d.shape[0], v_d.shape[0], a_d.shape[0])
        ref = np.empty((kr, 9))
        ref[:, 0:3], ref[:, 3:6], ref[:, 6:9] = p_d, v_d, a_d
        yaw = self._yaw0 if (type(yaw_d) is float and yaw_d == 0.0) else _rows("yaw_d", yaw_d, (), k, broadcast=True)
        arm = self._ones[:k] if armed is True else np.ascontiguousarray(
            np.broadcast_to(np.asarray(armed, dtype=bool), (k,)))
        if nonfinite not in ("raise", "placeholder"):
            raise ValueError(f"nonfinite must be 'raise' or 'placeholder', got {nonfinite!r}")
        bad = self.tick_arrays(rows, pos, vel, rot, xi, gyro, det, ref, yaw, arm, body, nonfinite == "placeholder",
                               att_rot=att)
        return np.zeros(k, dtype=bool) if bad is None else bad.copy()

    def tick_arrays(self, rows, pos, vel, rot, xi, gyro, gyro_z, ref, yaw_d, armed, body_rot, placeholder: bool,
                    cmd=None, att_rot=None) -> np.ndarray:
        """:meth:`ground_tick` on arrays already in the kernel's form (no shape checks: the
        caller's responsibility): C-contiguous float64 ``rows`` (k,) int64, ``pos``, ``vel``
        (k, 3), ``rot`` (k, 3, 3), ``xi`` (k, 2), ``gyro`` (k, m, 3), ``gyro_z`` (k,) or (0,),
        ``ref`` (k or 1, 9) = (p_d, v_d, a_d), ``yaw_d`` (k or 1,), ``armed`` (k,) bool, ``body_rot``
        (k, 3, 3) or (0, 3, 3); ``cmd`` (k, 3): receives the bicopter law's (T, tau); ``att_rot``
        (k, 3, 3) the board's own attitude estimate in the quad frame (None: the mocap rotation;
        with ``attitude_source="onboard"`` the caller must give it). The fast
        path of the envs; returns the (k,) mask of placeholder rows (a scratch view), or None if
        there are none."""
        k = rows.shape[0]
        bad = self._bad[:k]
        if att_rot is None:
            if self.attitude_source == "onboard" and self.forced != BICOPTER:
                raise ValueError("attitude_source='onboard': tick_arrays needs att_rot, the board's own attitude estimate")
            att_rot = self._no_body
        err = FW.ground_tick_rows(rows, pos, vel, rot, xi, gyro, gyro_z, ref, yaw_d, armed, body_rot, att_rot,
                                  placeholder, bad, self._no_cmd if cmd is None else cmd, self._f, self._i, self._b,
                                  self._c)
        if err == -1:
            return None
        if err >= 0:
            self._raise(err, rows, {"view.position": pos, "view.velocity": vel, "view.rotation": rot, "view.xi": xi,
                                 "view.gyro": gyro[:, 0], "gyro_z": gyro_z, "body_view.rotation": body_rot,
                                 "body_attitude": att_rot,
                                 "reference (p_d, v_d, a_d)": ref, "yaw_d": yaw_d})
        return bad

    @property
    def thrust_scale(self) -> float:
        """m_module / m_quad: the module's share of the quadcopter law's collective thrust."""
        return self._thrust_scale

    @property
    def all_worlds(self) -> np.ndarray:
        """(N,) int64 indices of every world (do not write)."""
        return self._all

    def tick_rows(self, rows, pos, vel, rot, xi, gyro, ref, gyro_z=None, armed=None, placeholder: bool = True,
                  cmd=None, yaw_d=None) -> np.ndarray | None:
        """:meth:`tick_arrays` with the envs' defaults: the detector reads ``gyro[:, 0, 2]``
        (``gyro_z`` None), yaw set point 0 (``yaw_d`` None; else (k,) rad, C-contiguous), ``armed``
        None = all armed, no quad-frame rotation; ``rows`` None = every world. Returns the (k,)
        placeholder mask (scratch) or None."""
        rows = self._all if rows is None else rows
        k = rows.shape[0]
        return self.tick_arrays(rows, pos, vel, rot, xi, gyro, self._no_det if gyro_z is None else gyro_z, ref,
                                self._yaw0 if yaw_d is None else yaw_d, self._ones[:k] if armed is None else armed,
                                self._no_body, placeholder, cmd)

    def set_residual(self, du, worlds=None) -> None:
        """The residual hook (:attr:`residual`) of the selected worlds := ``du`` ((4,) / (k, 4), or
        (k, 3) for the bicopter law's (T, tau_x, tau_y)), held until set again."""
        idx = slice(None) if worlds is None else world_index(worlds, self.num_worlds)
        du = np.asarray(du, dtype=float)
        self._f[idx, FW.F_RES:FW.F_RES + du.shape[-1]] = du

    @staticmethod
    def mean_last_command(a: ModuleFlightSoftware, b: ModuleFlightSoftware, out=None) -> np.ndarray:
        """(N, 4) the mean of two softwares' (T, M) at their latest on-board tick (the quadcopter
        residual env's observed baseline command; zeros after a reset)."""
        out = np.empty((a.num_worlds, 4)) if out is None else out
        FW.mean_last_command(a._f, b._f, a._all, out)
        return out

    @staticmethod
    def quad_ground_ticks(a: ModuleFlightSoftware, b: ModuleFlightSoftware, rows, meas: Measurement, ref,
                          out) -> np.ndarray | None:
        """Both modules' ground ticks on the quadcopter body's own feedback ``meas`` (one row per
        ``rows``; armed, yaw 0, non-finite rows replaced by placeholders), then ``out`` (k, 4) =
        their :meth:`mean_last_command`; one compiled call. Returns the (k,) placeholder mask
        (scratch) or None."""
        rows = a._all if rows is None else rows
        k = rows.shape[0]
        bad = a._bad[:k]
        fw = tuple(zip(a.firmware, b.firmware))
        err = FW.quad_ground_ticks(rows, meas.position, meas.velocity, meas.rotation, meas.xi, meas.gyro, _NO_ATT_2,
                                   np.ascontiguousarray(ref), bad, *fw, out)
        if err >= 0:  # pragma: no cover - only non-finite references get here (the envs' are finite)
            raise ValueError(f"non-finite reference in row {err % k}")
        return None if err == -1 else bad

    def _raise(self, err: int, rows: np.ndarray, inputs: dict) -> None:
        code, j = divmod(err, rows.shape[0])
        if code == FW.ERR_SPIN:
            m = self.module
            rate = float(inputs["view.gyro"][j, 2])
            raise ValueError(
                f"this flight software is configured for {m.name} (delta={m.spin_dir:+d}) but world {int(rows[j])} "
                f"(input row {j}) spins at {rate:+.1f} rad/s, i.e. the other module (delta={-m.spin_dir:+d})")
        for name, a in inputs.items():
            if a.shape[0] == 0:
                continue
            r = np.reshape(a[j if a.shape[0] > 1 else 0], -1)
            if not np.all(np.isfinite(r)):
                raise ValueError(f"{name} contains a non-finite value {float(r[~np.isfinite(r)][0])!r} in row {j}")
        raise ValueError(f"non-finite input in row {j}")  # pragma: no cover - the kernel found one

    # ----------------------------------------------------------------- on-board tick
    def onboard(self, gyro, psi, body_gyro: bool = False) -> np.ndarray:
        """This module's two motor commands (N, 2), N, from its own gyro (N, 3) (module frame;
        ``body_gyro``: already in the quadcopter's frame) and yaw psi (N,), one on-board tick from
        Python (the compiled control period runs the same function: :meth:`step_boards`)."""
        n = self.num_worlds
        g = _rows("gyro", gyro, (3,), n)
        p = np.zeros(n) if psi is None else _rows("psi", np.reshape(psi, -1), (), n)
        out = np.empty((n, 2))
        FW.onboard_rows(g, p, bool(body_gyro), self._f, self._i, self._b, self._c, out)
        return out

    def quad_thrust_torque(self, gyro_quad) -> tuple[np.ndarray, np.ndarray]:
        """The quadcopter law's on-board step alone (attitude estimate + attitude law) from the
        quad-frame gyro (N, 3): (T (N,) N, M (N, 3) N m), no residual, no motors."""
        n = self.num_worlds
        out = np.empty((n, 4))
        FW.thrust_torque_rows(_rows("gyro_quad", gyro_quad, (3,), n), self._f, self._c, out)
        return out[:, 0], out[:, 1:]

    @staticmethod
    def step_boards(rig: FlightRig, softwares, sel=None, row=None, enable=None) -> None:
        """One control period of ``rig`` with ``softwares`` (one or two of this class) running on
        its boards inside the compiled period: board b of world w runs ``softwares[sel[w, b]]`` on
        its world ``row[w, b]`` and drives motors 2b, 2b+1 (defaults: board b runs software b on
        world w, all enabled). The rig's gyros are in its body frame (the quadcopter's on the
        quadcopter rig, the module's on a module rig)."""
        sws = tuple(softwares)
        if len(sws) not in (1, 2):
            raise ValueError(f"one or two softwares, got {len(sws)}")
        if len(sws) == 1:
            sws = sws * 2
        if sel is None or row is None or enable is None:
            d_sel, d_row, d_en = _default_map(rig.num_worlds, rig.n_imu)
            sel = d_sel if sel is None else sel
            row = d_row if row is None else row
            enable = d_en if enable is None else enable
        fw = tuple(zip(sws[0].firmware, sws[1].firmware))
        rig.step_compiled(FW.firmware_period, *fw, sel, row, enable)


_MAPS: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _default_map(n: int, n_boards: int):
    """Board b of world w runs software b on world w, enabled (cached per shape; not to be written)."""
    m = _MAPS.get((n, n_boards))
    if m is None:
        sel = np.ascontiguousarray(np.broadcast_to(np.arange(n_boards, dtype=np.int64), (n, n_boards)))
        row = np.ascontiguousarray(np.broadcast_to(np.arange(n, dtype=np.int64)[:, None], (n, n_boards)))
        en = np.ones((n, n_boards), dtype=np.uint8)
        m = _MAPS[(n, n_boards)] = (sel, row, en)
    return m


def _rows(name: str, value, shape: tuple, k: int, broadcast: bool = False) -> np.ndarray:
    """``value`` as a C-contiguous float64 array (k, *shape) (or (1, *shape) with ``broadcast``
    and a single value); ``ValueError`` naming ``name`` on another shape. Finiteness is checked by
    the kernels."""
    if type(value) is np.ndarray and value.dtype == np.float64 and value.flags.c_contiguous and \
            value.shape[:1] == (k,) and value.shape[1:] == shape:
        return value
    arr = np.ascontiguousarray(value, dtype=float)
    if arr.shape == (k, *shape):
        return arr
    if broadcast and arr.shape == shape:
        return arr.reshape((1, *shape))
    raise ValueError(f"{name} must have shape {(k, *shape)}, got {arr.shape}")


class FlightStack:
    """The modules' flight software on a rig: one copy on a bicopter, two on the quadcopter.

    Args:
        vehicle: the rig's :class:`BicopterParams` or :class:`QuadParams`.
        num_worlds: N.
        bicopter_gains, quad_gains, idle_thrust_ratio, detector, attitude_source: see
            :class:`ModuleFlightSoftware` (``"onboard"`` needs a rig built with the same option).

    ``step(rig, p_d, v_d, a_d, yaw_d=0, armed=True) -> Measurement`` runs one control period.
    ``mode`` (N, n_modules) holds each module's current law.
    """

    def __init__(self, vehicle: BicopterParams | QuadParams, num_worlds: int = 1,
                 bicopter_gains: BicopterGains | None = None, quad_gains: QuadGains | None = None,
                 idle_thrust_ratio: float = 0.3, detector: dict | None = None,
                 control_hz: float = 100.0, onboard_hz: float = 200.0, attitude_source: str = "mocap"):
        kw = dict(num_worlds=num_worlds, bicopter_gains=bicopter_gains, quad_gains=quad_gains,
                  idle_thrust_ratio=idle_thrust_ratio, detector=detector, control_hz=control_hz, onboard_hz=onboard_hz,
                  attitude_source=attitude_source)
        self.attitude_source = attitude_source
        self.vehicle = vehicle
        if isinstance(vehicle, QuadParams):
            self.modules = (ModuleFlightSoftware(vehicle.cw, quad_params=vehicle, **kw),
                            ModuleFlightSoftware(vehicle.ccw, quad_params=vehicle, **kw))
        elif isinstance(vehicle, BicopterParams):
            self.modules = (ModuleFlightSoftware(vehicle, **kw),)
        else:
            raise ValueError(f"vehicle must be BicopterParams or QuadParams, got {type(vehicle).__name__}")
        self.is_quad = isinstance(vehicle, QuadParams)
        self.num_worlds = int(num_worlds)

    def reset(self, worlds=None) -> None:
        for m in self.modules:
            m.reset(worlds)

    @property
    def mode(self) -> np.ndarray:
        return np.stack([m.mode for m in self.modules], axis=1)

    def _check_rig(self, rig: FlightRig) -> None:
        if self.attitude_source == "onboard" and rig.attitude_source != "onboard":
            raise ValueError("FlightStack(attitude_source='onboard') needs a FlightRig built with attitude_source='onboard'")
        if rig.num_worlds != self.num_worlds:
            raise ValueError(f"rig has {rig.num_worlds} worlds, this FlightStack {self.num_worlds}")
        if type(rig.params) is not type(self.vehicle):
            raise ValueError(f"FlightStack built for {type(self.vehicle).__name__}, rig flies {type(rig.params).__name__}")
        if not self.is_quad and rig.params.spin_dir != self.vehicle.spin_dir:
            raise ValueError(
                f"FlightStack configured for {self.vehicle.name} (delta={self.vehicle.spin_dir:+d}), "
                f"rig flies {rig.params.name} (delta={rig.params.spin_dir:+d})"
            )

    def step(self, rig: FlightRig, p_d, v_d, a_d, yaw_d=0.0, armed=True) -> Measurement:
        """One ground-station period on ``rig``; returns the measurement the laws used.

        Each module's ground tick on its own view, then the rig's compiled control period with
        every board running its module's on-board law (:meth:`ModuleFlightSoftware.step_boards`).
        """
        self._check_rig(rig)
        meas = rig.measure()
        for k, m in enumerate(self.modules):
            rot = m.rot if self.is_quad else np.eye(3)
            R_mod = meas.rotation @ rot
            view = dataclasses.replace(meas, rotation=R_mod, xi=xi_from_rotation(R_mod), gyro=meas.gyro[:, k : k + 1] @ rot,
                                       **board_estimates(meas, k, rot))
            # the quadcopter law reads the body's own frame directly (no round trip through the module's)
            att = meas.attitude_boards[:, k] if self.attitude_source == "onboard" else None
            m.ground_tick(view, view.gyro[:, 0, 2], p_d, v_d, a_d, yaw_d, armed,
                          body_view=meas if self.is_quad else None, body_attitude=att)
        ModuleFlightSoftware.step_boards(rig, self.modules)
        return meas

    def onboard_law(self, gyro, psi) -> np.ndarray:
        """The rig's ``step_onboard`` callback: every module's motors from its own board (the same
        per-world functions as :meth:`step`'s compiled period, one Python call per tick)."""
        if not self.is_quad:
            return self.modules[0].onboard(gyro[:, 0], psi[:, 0])
        out = np.empty((self.num_worlds, 4))
        for k, m in enumerate(self.modules):
            # board k's gyro is expressed in the quad frame (what the quadcopter law reads); its yaw
            # estimate psi[:, k] is of its own module's x axis
            out[:, MODULE_MOTORS[k]] = m.onboard(gyro[:, k], psi[:, k], body_gyro=True)
        return out


__all__ = ["ModuleFlightSoftware", "FlightStack"]
