"""Sensors, batched over worlds: motion capture, on-board gyro, the fused yaw estimate, and (with
the rig's ``attitude_source="onboard"``) each board's accelerometer and attitude estimator.

The models are compiled per-world functions (numba) driven by :class:`splitflyer_env.rig.FlightRig`,
which owns their state (delay lines, biases, psi, attitude estimates). All randomness is standard
normals drawn by the rig from one ``numpy.random.Generator`` per call, so a seeded run repeats exactly.

On-board attitude estimation (paper, "Experimental setup": in quadcopter mode the robot "received
the position and yaw feedback from the motion capture"; each of the two boards ran on its own IMU):

* accelerometer of board b at ``r_b`` (body frame) = specific force in the body frame,
  ``R^T (a + g e_3) + Omega_dot x r_b + Omega x (Omega x r_b)`` + bias + noise, clipped to its
  range, where ``a`` and ``Omega_dot`` are the mean accelerations over the last on-board period
  (velocity and body-rate differences of the simulated state: exact for the period's mean, a box
  anti-aliasing filter of one period; the Crazyflie's 30-Hz accelerometer low-pass is not
  modelled, its ~5 ms delay is negligible against the estimator's 2.5-s time constant). At rest
  it reads ``+g R^T e_3`` (body "up"; ``-R^T g_vec`` with ``g_vec = -g e_3``);
* Mahony complementary filter exactly as the Crazyflie's ``sensfusion6.c``: error
  ``e = a/|a| x v`` with ``v = R_est^T e_3`` the estimated gravity direction, gyro corrected by
  ``Kp e + integral(Ki e)``, first-order quaternion integration and normalisation at the on-board
  rate. Small tilt errors decay as ``exp(-Kp t)`` (time constant ``1 / Kp``: 2.5 s with the
  firmware gains); a horizontal gyro bias ``b`` leaves a tilt error of at most ``|b| / Kp`` (the
  slow integral, ``Ki``, removes it over ``Kp / Ki`` = 400 s); the yaw has no accelerometer
  correction;
* yaw corrected by the mocap yaw at every mocap sample, as the fused psi is: ``yaw_gain`` of the
  difference between the delayed mocap yaw and the board's own yaw estimate of the same instant
  (kept in a history) is removed, by a rotation about the world z axis. The delay is the mocap
  latency: it already counts the Crazyradio link to the board (see :class:`SensorParams`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import libm
from .dynamics import _jit, _rot
from .task._rng import fill_row

# Longest mocap latency accepted, s: 5x the 20 ms of an OptiTrack + Crazyradio link (the typical
# Crazyswarm figure, see SensorParams) and 3x the default randomisation's 30 ms; it bounds the rig's
# delay line (one sample per mocap period), so memory never depends on a user's number.
MAX_MOCAP_LATENCY = 0.1

G0 = 9.80665  # m/s^2, standard gravity: the unit "g" of the accelerometer datasheet figures below
ATTITUDE_SOURCES = ("mocap", "onboard")  # FlightRig(attitude_source=...): who gives the quad law its attitude


@dataclass(frozen=True)
class SensorParams:
    """Noise, latency and range of the sensors (set ``noise=False`` on users' side to zero them).

    Attributes:
        mocap_hz: motion-capture rate (paper: ground station at 100 Hz), Hz; the rig samples
            mocap once per control tick, so it must equal the control rate.
        mocap_latency: delay of a mocap sample, s (rounded to whole mocap periods); OptiTrack
            + Crazyradio link ~10-20 ms (typical Crazyswarm figure), default 10 ms; at most
            ``MAX_MOCAP_LATENCY`` (0.1 s). It is the whole camera-to-board delay: Crazyswarm
            (Preiss et al., ICRA 2017, Sec. XI) measured ~11 ms (8 ms estimated + 3 ms) from the
            cameras to one Crazyflie, the Crazyradio link a few ms of it; with the rig's
            ``attitude_source="onboard"`` the same delayed sample brings the mocap yaw to each board.
        mocap_pos_std: position noise, m (OptiTrack Prime 13W sub-millimetre, 0.5 mm).
        mocap_att_std: attitude noise per axis, rad (marker-based, ~0.3 deg).
        gyro_std: gyro white noise per sample, rad/s (MPU-9250 0.01 deg/s/rtHz at 200 Hz ~ 0.0025;
            vibration on a small airframe raises it: 0.01).
        gyro_bias_std: turn-on bias per axis, rad/s (MPU-9250 +/-5 deg/s spec; after the
            Crazyflie's stationary calibration ~0.005).
        gyro_range: saturation, rad/s (Crazyflie +/-2000 deg/s = 34.9); ``None`` for no clipping.
        yaw_gain: fraction of the mocap-vs-estimate yaw error corrected at each mocap sample
            (the fused psi, and with ``attitude_source="onboard"`` each board's attitude estimate).
        accel_std: accelerometer white noise per sample and axis, m/s^2 (MPU-9250 datasheet
            PS-MPU-9250A-01 Table 2: total RMS noise 8 mg-rms at the 94-Hz DLPF = 0.078; its
            300 ug/rtHz density through the Crazyflie's 30-Hz filter alone would give ~0.017, the
            rest stands for propeller vibration).
        accel_bias_std: turn-on accelerometer bias per axis, m/s^2 (MPU-9250 zero-g initial
            tolerance +/-60 mg on x, y (+/-80 mg on z), taken as 3 sigma: 20 mg = 0.196; the
            Crazyflie calibrates the gyro bias and the accelerometer scale at start-up, not
            the accelerometer offset). A horizontal bias b tilts the estimate by ~ b / g.
        accel_range: saturation, m/s^2 (Crazyflie +/-16 g, ``SENSORS_ACCEL_FS_CFG`` in
            crazyflie-firmware ``sensors_mpu9250_lps25h.c``); ``None`` for no clipping.
        att_kp: proportional gain of each board's Mahony filter, rad/s per unit of ``a x v``
            (crazyflie-firmware ``sensfusion6.c``: ``TWO_KP_DEF = 2 * 0.4``, applied to half
            the error: Kp = 0.4, tilt time constant 1 / Kp = 2.5 s).
        att_ki: integral gain, 1/s^2 (``sensfusion6.c``: ``TWO_KI_DEF = 2 * 0.001``: Ki = 0.001).
        The last five are used only by a rig built with ``attitude_source="onboard"``.
    """

    mocap_hz: float = 100.0
    mocap_latency: float = 0.010
    mocap_pos_std: float = 0.0005
    mocap_att_std: float = 0.005
    gyro_std: float = 0.01
    gyro_bias_std: float = 0.005
    gyro_range: float | None = math.radians(2000.0)
    yaw_gain: float = 0.2
    accel_std: float = 0.08  # m/s^2, MPU-9250 total RMS noise 8 mg-rms (datasheet Table 2)
    accel_bias_std: float = 0.2  # m/s^2, MPU-9250 zero-g tolerance +/-60 mg taken as 3 sigma
    accel_range: float | None = 16.0 * G0  # m/s^2, Crazyflie MPU6500_ACCEL_FS_16
    att_kp: float = 0.4  # rad/s, crazyflie-firmware sensfusion6.c TWO_KP_DEF = 2 * 0.4
    att_ki: float = 0.001  # 1/s^2, crazyflie-firmware sensfusion6.c TWO_KI_DEF = 2 * 0.001

    def __post_init__(self) -> None:
        from ._args import is_number
        from .limits import check_sensor_params

        for name in ("mocap_hz", "mocap_latency", "mocap_pos_std", "mocap_att_std", "gyro_std", "gyro_bias_std",
                     "gyro_range", "yaw_gain"):
            v = getattr(self, name)
            if not (is_number(v) or (v is None and name == "gyro_range")):
                raise ValueError(f"SensorParams {name} must be a number, got {v!r}")
        for name in ("mocap_hz",):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v!r}")
        for name in ("mocap_latency", "mocap_pos_std", "mocap_att_std", "gyro_std", "gyro_bias_std", "accel_std",
                     "accel_bias_std", "att_kp", "att_ki"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be non-negative, got {v!r}")
        if not self.mocap_latency <= MAX_MOCAP_LATENCY:
            raise ValueError(
                f"mocap_latency must be at most MAX_MOCAP_LATENCY={MAX_MOCAP_LATENCY} s (5x a real mocap + radio "
                f"link; it sizes the delay line), got {self.mocap_latency!r}"
            )
        if self.gyro_range is not None and not (math.isfinite(self.gyro_range) and self.gyro_range > 0):
            raise ValueError(f"gyro_range must be positive or None, got {self.gyro_range!r}")
        if self.accel_range is not None and not (math.isfinite(self.accel_range) and self.accel_range > 0):
            raise ValueError(f"accel_range must be positive or None, got {self.accel_range!r}")
        if not (0.0 <= self.yaw_gain <= 1.0):
            raise ValueError(f"yaw_gain must be in [0, 1], got {self.yaw_gain!r}")
        check_sensor_params(self)

    @classmethod
    def noiseless(cls, **overrides) -> SensorParams:
        """Perfect sensors: no noise, no latency, no bias, no saturation (the estimator's gains stay)."""
        base = dict(mocap_latency=0.0, mocap_pos_std=0.0, mocap_att_std=0.0, gyro_std=0.0, gyro_bias_std=0.0, gyro_range=None,
                    accel_std=0.0, accel_bias_std=0.0, accel_range=None)
        base.update(overrides)
        return cls(**base)

    @property
    def mocap_delay_samples(self) -> int:
        return int(round(self.mocap_latency * self.mocap_hz))


# Packed sensor settings row for the kernels (sp[:]).
(SP_POS_STD, SP_ATT_STD, SP_GYRO_STD, SP_GYRO_RANGE, SP_YAW_GAIN, SP_VEL_ALPHA, SP_DT_CONTROL, SP_DT_ONBOARD,
 SP_DELAY, SP_BIAS_STD, SP_ACC_STD, SP_ACC_BIAS_STD, SP_ACC_RANGE, SP_KP, SP_KI) = range(15)
SP_SIZE = 15  # one row per world (sensors can be randomised per world); SP_DELAY in mocap samples


def pack_sensor_params(p: SensorParams, control_hz: float, onboard_hz: float, velocity_cutoff_hz: float) -> np.ndarray:
    sp = np.zeros(SP_SIZE)
    sp[SP_POS_STD] = p.mocap_pos_std
    sp[SP_ATT_STD] = p.mocap_att_std
    sp[SP_GYRO_STD] = p.gyro_std
    sp[SP_GYRO_RANGE] = np.inf if p.gyro_range is None else p.gyro_range
    sp[SP_YAW_GAIN] = p.yaw_gain
    sp[SP_DT_CONTROL] = 1.0 / control_hz
    # first-order low-pass on the mocap finite-difference velocity, sampled at the control rate
    sp[SP_VEL_ALPHA] = 1.0 - math.exp(-2.0 * math.pi * velocity_cutoff_hz / control_hz)
    sp[SP_DT_ONBOARD] = 1.0 / onboard_hz
    sp[SP_DELAY] = p.mocap_delay_samples
    sp[SP_BIAS_STD] = p.gyro_bias_std
    sp[SP_ACC_STD] = p.accel_std
    sp[SP_ACC_BIAS_STD] = p.accel_bias_std
    sp[SP_ACC_RANGE] = np.inf if p.accel_range is None else p.accel_range
    sp[SP_KP] = p.att_kp
    sp[SP_KI] = p.att_ki
    return sp


@_jit
def wrap_angle(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@_jit
def mocap_measure(x, worlds, noise, sp, heads, pos_buf, rot_buf, psi_hist, psi, board_yaw, last_pos, vel, fresh,
                  out_pos, out_rot, out_xi, streams, out_psi):
    """One mocap sample per world: noisy, pushed into the delay line, the delayed one returned.

    Also runs the ground-station velocity filter on the delayed positions and the yaw fusion
    (paper, "Experimental setup") of every flight board b: the delayed mocap yaw of the board's
    module (body yaw + ``board_yaw[b]``, the module's fixed yaw in the body) is compared with the
    board's estimate of the same instant (``psi_hist[:, w, b]``) and ``yaw_gain`` of the difference
    is removed from that board's estimate ``psi[w, b]``.
    Only the worlds listed in ``worlds`` (k,) are sampled; row j of ``noise`` (k, 6, standard
    normals) and of the outputs belongs to world ``worlds[j]``. ``heads`` (N,) holds each world's
    delay-line slot, advanced here; ``sp`` (N, SP_SIZE) per-world settings. A world with
    ``fresh`` set (just reset) first fills its delay line with this sample. The delay line must
    be longer than every world's delay. ``streams``: (0,) if ``noise`` holds the draws, else the
    (N,) per-world stream states from which world ``worlds[j]`` first draws its row j of ``noise``
    (the floats of a world-first block, :func:`~splitflyer_env.task._rng.fill_row`). ``out_psi``
    (k,) receives board 0's fused psi of each sampled world.
    """
    L = pos_buf.shape[0]
    R = np.empty((3, 3))
    E = np.empty((3, 3))
    draw = streams.shape[0] > 0
    flat = noise.reshape(noise.size)
    for j in range(worlds.shape[0]):
        w = worlds[j]
        if draw:
            fill_row(streams, w, flat, j * 6, 6)
        heads[w] = (heads[w] + 1) % L
        head = heads[w]
        spw = sp[w]
        old = (head - int(spw[SP_DELAY])) % L  # the slot written `delay` samples ago
        _rot(x[w, 6], x[w, 7], x[w, 8], x[w, 9], R)
        # attitude noise: R exp([a]x), a ~ N(0, att_std^2 I) (Rodrigues)
        a0 = spw[SP_ATT_STD] * noise[j, 3]
        a1 = spw[SP_ATT_STD] * noise[j, 4]
        a2 = spw[SP_ATT_STD] * noise[j, 5]
        th = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        if th > 0.0:
            k0, k1, k2 = a0 / th, a1 / th, a2 / th
            s, c = math.sin(th), 1.0 - math.cos(th)
            E[0, 0] = 1.0 - c * (k1 * k1 + k2 * k2)
            E[0, 1] = -s * k2 + c * k0 * k1
            E[0, 2] = s * k1 + c * k0 * k2
            E[1, 0] = s * k2 + c * k0 * k1
            E[1, 1] = 1.0 - c * (k0 * k0 + k2 * k2)
            E[1, 2] = -s * k0 + c * k1 * k2
            E[2, 0] = -s * k1 + c * k0 * k2
            E[2, 1] = s * k0 + c * k1 * k2
            E[2, 2] = 1.0 - c * (k0 * k0 + k1 * k1)
        else:
            for i in range(3):
                for c in range(3):
                    E[i, c] = 1.0 if i == c else 0.0
        fill = fresh[w] != 0
        for i in range(3):
            pi = x[w, i] + spw[SP_POS_STD] * noise[j, i]
            for slot in range(L):
                if fill or slot == head:
                    pos_buf[slot, w, i] = pi
            for c in range(3):
                ric = R[i, 0] * E[0, c] + R[i, 1] * E[1, c] + R[i, 2] * E[2, c]
                for slot in range(L):
                    if fill or slot == head:
                        rot_buf[slot, w, i * 3 + c] = ric
        if fill:
            for slot in range(L):
                for b in range(psi.shape[1]):
                    psi_hist[slot, w, b] = psi[w, b]
            for i in range(3):
                last_pos[w, i] = pos_buf[old, w, i]
                vel[w, i] = 0.0
            fresh[w] = 0
        alpha = spw[SP_VEL_ALPHA]
        for i in range(3):
            mp = pos_buf[old, w, i]
            vel[w, i] += alpha * ((mp - last_pos[w, i]) / spw[SP_DT_CONTROL] - vel[w, i])
            last_pos[w, i] = mp
            out_pos[j, i] = mp
            for c in range(3):
                out_rot[j, i, c] = rot_buf[old, w, i * 3 + c]
        out_xi[j, 0] = -out_rot[j, 1, 2]  # xi from z_b ~ (xi_y, -xi_x, 1), see xi_from_rotation
        out_xi[j, 1] = out_rot[j, 0, 2]
        psi_mocap = math.atan2(rot_buf[old, w, 3], rot_buf[old, w, 0])
        for b in range(psi.shape[1]):
            psi_hist[head, w, b] = psi[w, b]
            err = spw[SP_YAW_GAIN] * wrap_angle(psi_mocap + board_yaw[b] - psi_hist[old, w, b])
            psi[w, b] = wrap_angle(psi[w, b] + err)
            for slot in range(L):
                psi_hist[slot, w, b] += err  # keep the history consistent with the correction
        out_psi[j] = psi[w, 0]


@_jit
def reset_boards(worlds, x, sp, streams, noise, bias, gyro, fresh, vel, rot):
    """The rig's sensor reset of ``worlds`` (k,) in one pass: new gyro biases ``bias_std * n``
    (n: row j of ``noise`` (k, n_imu, 3), drawn from world ``worlds[j]``'s stream ``streams``
    first, :func:`~splitflyer_env.task._rng.fill_row`), the delay line marked ``fresh``, the
    velocity filter at 0, the first gyro sample ``clip(Omega + bias, +-range)``; ``rot`` (k, 3, 3)
    receives R[1, 0] and R[0, 0] of each body's rotation (for its yaw; the expressions of
    :func:`~splitflyer_env.sim.quat_to_rot`), its other entries are not written."""
    flat = noise.reshape(noise.size)
    m = noise.size // max(worlds.shape[0], 1)
    for j in range(worlds.shape[0]):
        w = worlds[j]
        fill_row(streams, w, flat, j * m, m)
        std = sp[w, SP_BIAS_STD]
        lim = sp[w, SP_GYRO_RANGE]
        for b in range(bias.shape[1]):
            for a in range(3):
                bias[w, b, a] = std * noise[j, b, a]
                gyro[w, b, a] = min(max(x[w, 10 + a] + bias[w, b, a], -lim), lim)
        fresh[w] = 1
        for i in range(3):
            vel[w, i] = 0.0
        qw, qx, qy, qz = x[w, 6], x[w, 7], x[w, 8], x[w, 9]
        rot[j, 1, 0] = 2 * (qx * qy + qw * qz)
        rot[j, 0, 0] = 1 - 2 * (qy * qy + qz * qz)


@_jit
def gyro_tick(w, xw, noise, sp, bias, gyro, psi):
    """One on-board tick of world ``w``: sample every board's gyro, propagate its psi by its yaw rate.

    gyro = clip(Omega + bias + gyro_std * noise, +-gyro_range); psi_b += gyro_b,z dt (near upright
    psi_dot ~ Omega_z; every board's z axis is the body's z axis), each board on its own gyro.
    ``sp`` is the world's settings row, ``noise`` (n_imu, 3) standard normals, ``psi`` (N, n_imu).
    """
    lim = sp[SP_GYRO_RANGE]
    for k in range(gyro.shape[1]):
        for a in range(3):
            g = xw[10 + a] + bias[w, k, a] + sp[SP_GYRO_STD] * noise[k, a]
            gyro[w, k, a] = min(max(g, -lim), lim)
        psi[w, k] = wrap_angle(psi[w, k] + gyro[w, k, 2] * sp[SP_DT_ONBOARD])


@_jit
def gyro_ticks(x, noise, sp, bias, gyro, psi, active):
    """:func:`gyro_tick` for every active world; ``noise`` (N, n_imu, 3)."""
    for w in range(x.shape[0]):
        if active[w] == 0:
            continue
        gyro_tick(w, x[w], noise[w], sp[w], bias, gyro, psi)


@_jit
def mahony_update(q, integral, gx, gy, gz, ax, ay, az, kp, ki, dt):
    """One Mahony step of one board, as crazyflie-firmware ``sensfusion6.c`` (``sensfusion6UpdateQImpl``).

    ``q`` (4,) attitude estimate (w, x, y, z), body -> world, updated in place; ``integral`` (3,)
    the integral feedback (rad/s), in place; gyro (rad/s) and accelerometer (any unit) in the
    body frame; ``kp`` (rad/s), ``ki`` (1/s^2) the gains on the full error ``a/|a| x v`` (the
    firmware's ``twoKp``, ``twoKi`` on half of it); ``dt`` s. No accelerometer correction when the
    reading is exactly zero (the firmware's guard).
    """
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    if not (ax == 0.0 and ay == 0.0 and az == 0.0):
        n = 1.0 / math.sqrt(ax * ax + ay * ay + az * az)
        ax *= n
        ay *= n
        az *= n
        # estimated direction of gravity ("up") in the body frame: third row of R_est
        vx = 2.0 * (qx * qz - qw * qy)
        vy = 2.0 * (qw * qx + qy * qz)
        vz = qw * qw - qx * qx - qy * qy + qz * qz
        ex = ay * vz - az * vy
        ey = az * vx - ax * vz
        ez = ax * vy - ay * vx
        if ki > 0.0:
            integral[0] += ki * ex * dt
            integral[1] += ki * ey * dt
            integral[2] += ki * ez * dt
            gx += integral[0]
            gy += integral[1]
            gz += integral[2]
        else:
            integral[0] = 0.0
            integral[1] = 0.0
            integral[2] = 0.0
        gx += kp * ex
        gy += kp * ey
        gz += kp * ez
    hx, hy, hz = 0.5 * dt * gx, 0.5 * dt * gy, 0.5 * dt * gz
    nw = qw + (-qx * hx - qy * hy - qz * hz)
    nx = qx + (qw * hx + qy * hz - qz * hy)
    ny = qy + (qw * hy - qx * hz + qz * hx)
    nz = qz + (qw * hz + qx * hy - qy * hx)
    n = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    q[0] = nw * n
    q[1] = nx * n
    q[2] = ny * n
    q[3] = nz * n


@_jit
def imu_tick(w, xw, noise, sp, acc_bias, board_pos, v_prev, w_prev, gyro, accel, q_est, integral, grav):
    """Accelerometer sample and attitude-estimator step of every board of world ``w``.

    Runs right after :func:`gyro_tick` of the same on-board tick (it uses that gyro sample).
    Specific force from the mean accelerations of the last on-board period (module docstring):
    ``a = (v - v_prev) / dt``, ``Omega_dot = (Omega - w_prev) / dt``; board k sits at
    ``board_pos[k]`` (body frame, m). ``noise`` (n_imu, 3) standard normals; ``acc_bias`` /
    ``accel`` / ``integral`` (N, n_imu, 3), ``q_est`` (N, n_imu, 4), ``v_prev`` / ``w_prev`` (N, 3)
    updated in place; ``grav`` m/s^2.
    """
    dt = sp[SP_DT_ONBOARD]
    inv_dt = 1.0 / dt
    qw, qx, qy, qz = xw[6], xw[7], xw[8], xw[9]
    s = 2.0 / (qw * qw + qx * qx + qy * qy + qz * qz)
    r00 = 1.0 - s * (qy * qy + qz * qz)
    r01 = s * (qx * qy - qw * qz)
    r02 = s * (qx * qz + qw * qy)
    r10 = s * (qx * qy + qw * qz)
    r11 = 1.0 - s * (qx * qx + qz * qz)
    r12 = s * (qy * qz - qw * qx)
    r20 = s * (qx * qz - qw * qy)
    r21 = s * (qy * qz + qw * qx)
    r22 = 1.0 - s * (qx * qx + qy * qy)
    a0 = (xw[3] - v_prev[w, 0]) * inv_dt
    a1 = (xw[4] - v_prev[w, 1]) * inv_dt
    a2 = (xw[5] - v_prev[w, 2]) * inv_dt + grav
    # specific force of the CoM in the body frame, R^T (a + g e3)
    f0 = r00 * a0 + r10 * a1 + r20 * a2
    f1 = r01 * a0 + r11 * a1 + r21 * a2
    f2 = r02 * a0 + r12 * a1 + r22 * a2
    wx, wy, wz = xw[10], xw[11], xw[12]
    d0 = (wx - w_prev[w, 0]) * inv_dt
    d1 = (wy - w_prev[w, 1]) * inv_dt
    d2 = (wz - w_prev[w, 2]) * inv_dt
    std = sp[SP_ACC_STD]
    lim = sp[SP_ACC_RANGE]
    for k in range(accel.shape[1]):
        p0, p1, p2 = board_pos[k, 0], board_pos[k, 1], board_pos[k, 2]
        # lever arm of the board: Omega_dot x r + Omega x (Omega x r)
        c0 = wy * p2 - wz * p1
        c1 = wz * p0 - wx * p2
        c2 = wx * p1 - wy * p0
        m0 = f0 + d1 * p2 - d2 * p1 + wy * c2 - wz * c1 + acc_bias[w, k, 0] + std * noise[k, 0]
        m1 = f1 + d2 * p0 - d0 * p2 + wz * c0 - wx * c2 + acc_bias[w, k, 1] + std * noise[k, 1]
        m2 = f2 + d0 * p1 - d1 * p0 + wx * c1 - wy * c0 + acc_bias[w, k, 2] + std * noise[k, 2]
        accel[w, k, 0] = min(max(m0, -lim), lim)
        accel[w, k, 1] = min(max(m1, -lim), lim)
        accel[w, k, 2] = min(max(m2, -lim), lim)
        mahony_update(q_est[w, k], integral[w, k], gyro[w, k, 0], gyro[w, k, 1], gyro[w, k, 2],
                      accel[w, k, 0], accel[w, k, 1], accel[w, k, 2], sp[SP_KP], sp[SP_KI], dt)
    v_prev[w, 0], v_prev[w, 1], v_prev[w, 2] = xw[3], xw[4], xw[5]
    w_prev[w, 0], w_prev[w, 1], w_prev[w, 2] = wx, wy, wz


@_jit
def imu_ticks(x, noise, sp, acc_bias, board_pos, v_prev, w_prev, gyro, accel, q_est, integral, grav, active):
    """:func:`imu_tick` for every active world; ``noise`` (N, n_imu, 3)."""
    for w in range(x.shape[0]):
        if active[w] == 0:
            continue
        imu_tick(w, x[w], noise[w], sp[w], acc_bias, board_pos, v_prev, w_prev, gyro, accel, q_est, integral, grav)


@_jit
def attitude_yaw_fusion(worlds, sp, heads, rot_buf, yaw_hist, q_est, fresh):
    """Mocap yaw correction of every board's attitude estimate, at a mocap sample.

    Call after :func:`mocap_measure` of the same sample (its ``heads`` and delay line). As the
    psi fusion: board b's estimated yaw is pushed into its history ``yaw_hist[:, w, b]``, and
    ``yaw_gain`` of the difference between the delayed mocap yaw and the history entry of that
    instant is removed from the estimate by a rotation about the world z axis (the history
    shifted along). ``fresh`` (k,) marks worlds whose history is (re)filled with the current
    estimate first (just reset).
    """
    L = rot_buf.shape[0]
    for j in range(worlds.shape[0]):
        w = worlds[j]
        head = heads[w]
        old = (head - int(sp[w, SP_DELAY])) % L
        psi_mocap = math.atan2(rot_buf[old, w, 3], rot_buf[old, w, 0])
        gain = sp[w, SP_YAW_GAIN]
        for b in range(q_est.shape[1]):
            q = q_est[w, b]
            yaw = math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
            if fresh[j] != 0:
                for slot in range(L):
                    yaw_hist[slot, w, b] = yaw
            yaw_hist[head, w, b] = yaw
            err = gain * wrap_angle(psi_mocap - yaw_hist[old, w, b])
            c, s = math.cos(0.5 * err), math.sin(0.5 * err)
            qw, qx, qy, qz = q[0], q[1], q[2], q[3]
            q[0] = c * qw - s * qz  # (cos, 0, 0, sin)(err / 2) (x) q: yaw + err, tilt unchanged
            q[1] = c * qx - s * qy
            q[2] = c * qy + s * qx
            q[3] = c * qz + s * qw
            for slot in range(L):
                yaw_hist[slot, w, b] += err


def yaw_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """psi = angle from x_w to the body x axis projected on the horizontal plane."""
    return libm.arctan2(rotation[..., 1, 0], rotation[..., 0, 0])


def xi_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """Reduced attitude (xi_x, xi_y) with z_b ~ (xi_y, -xi_x, 1) (paper, Eq. angular_momentum)."""
    return np.stack([-rotation[..., 1, 2], rotation[..., 0, 2]], axis=-1)


