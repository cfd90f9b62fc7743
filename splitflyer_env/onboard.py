"""Compiled control period of the flight rig: on-board ticks (gyro, psi, motor law) + physics.

One call advances every world one ground-station period: ``n_ticks`` on-board ticks, each
sampling the gyros, propagating psi, (with ``est_on``) sampling the accelerometers and stepping
the boards' attitude estimators (:func:`~splitflyer_env.sensors.imu_tick`), forming the motor
command, and running ``n_sub`` physics steps with it held. The same per-world functions (:func:`~splitflyer_env.sensors.gyro_tick`,
:func:`~splitflyer_env.torque_generation.torque_generation`,
:func:`~splitflyer_env.dynamics.step_world`) serve the Python-callback path of the rig, so both
paths compute the same thing (here the physics of a block of worlds runs together,
:func:`~splitflyer_env.dynamics.step_block`, which gives each world step_world's floats).
"""

from __future__ import annotations

import numba as nb

from ._jit import jit
from .dynamics import (
    BLOCK,
    GP_G,
    PARALLEL_MIN_WORLDS,
    SOA_MIN_LANES,
    WORLD_AT_A_TIME,
    _clone,
    block_lanes,
    block_load,
    block_scratch,
    block_steps,
    block_worlds,
    commands_finite,
    count_nonfinite,
)
from .sensors import gyro_tick, imu_tick
from .task._rng import fill_row
from .torque_generation import torque_generation

MODE_MOTORS = 0  # u_in (N, n_rotors): motor thrust commands, N
MODE_THRUST_TORQUE = 1  # u_in (N, 3): bicopter collective thrust N, inertial torque (x, y) N m


@jit()
def draw_period_noise(streams, w, noise, acc_noise, est_on):
    """World ``w``'s rows of the period's gyro noise (then accelerometer noise with ``est_on``)
    from its stream ``streams[w]`` (nothing if ``streams`` is (0,)): the same floats, in the same
    per-world order, as the rig's world-first blocks drawn one after the other."""
    if streams.shape[0] == 0:
        return
    m = noise.size // noise.shape[0]
    fill_row(streams, w, noise.reshape(noise.size), w * m, m)
    if est_on != 0:
        fill_row(streams, w, acc_noise.reshape(acc_noise.size), w * m, m)


def _control_period_impl(mode, u_in, x, noise, n_ticks, n_sub, sp, bias, gyro, psi, arm_length,
                         wp, gp, feet, ext, plat, diag, status, ucmd, active, est_on, acc_noise, acc_bias, board_pos,
                         v_prev, w_prev, accel, q_est, integral, streams):
    """Advance every active world one control period. Returns -1 on non-finite input (nothing
    changed), else the number of worlds whose state turned non-finite. ``noise`` (N, n_ticks,
    n_imu, 3); ``psi`` (N, n_imu) each board's yaw estimate (torque generation reads board 0's);
    ``active`` (N,) uint8: worlds with 0 are left untouched (their body is not simulated now).
    ``est_on`` (uint8): also run the accelerometers and attitude estimators (arguments after it,
    as :func:`~splitflyer_env.sensors.imu_tick`; ``acc_noise`` shaped as ``noise``), else they
    are not read. ``streams``: (0,) if ``noise`` (and ``acc_noise``) hold the period's standard
    normals, else (N,) per-world stream states from which each active world first draws its own
    rows of them (:func:`draw_period_noise`: the floats of the rig's world-first blocks)."""
    if not commands_finite(u_in):
        return -1
    n = x.shape[0]
    # worlds in blocks of BLOCK: each tick runs every world's boards, then the block's physics
    # together (dynamics.step_block: each world's floats are step_world's, so the order is the same
    # per world as one world at a time)
    for b in nb.prange((n + BLOCK - 1) // BLOCK):
        S, ws, lane, on_lane = block_scratch(n)
        nw = block_worlds(b, n, active, status, diag, ws)
        if nw == 0:
            continue
        for m in range(nw):
            draw_period_noise(streams, ws[m], noise, acc_noise, est_on)
        # the block's lanes loaded once for the period (nothing but the physics changes their rows)
        nl = block_lanes(ws, nw, x, feet, plat, lane, on_lane)
        if nl > 0:
            block_load(lane, x, wp, ext, S)
        for t in range(n_ticks):
            for m in range(nw):
                w = ws[m]
                gyro_tick(w, x[w], noise[w, t], sp[w], bias, gyro, psi)
                if est_on != 0:
                    imu_tick(w, x[w], acc_noise[w, t], sp[w], acc_bias, board_pos, v_prev, w_prev, gyro, accel, q_est,
                             integral, gp[GP_G])
                if mode == MODE_THRUST_TORQUE:
                    torque_generation(u_in[w, 0], u_in[w, 1], u_in[w, 2], psi[w, 0], arm_length, ucmd[w])
                else:
                    for i in range(ucmd.shape[1]):
                        ucmd[w, i] = u_in[w, i]
            block_steps(ws, nw, lane, on_lane, nl, x, ucmd, n_sub, wp, gp, feet, ext, plat, diag, status, S)
    return count_nonfinite(status)


control_period_serial = jit()(
    _clone(_control_period_impl, "control_period_serial")
)
control_period_parallel = jit(parallel=True)(
    _clone(_control_period_impl, "control_period_parallel")
)
# for batches of fewer than SOA_MIN_LANES worlds (the single env's and one arena's plans)
control_period_alone = jit()(_clone(_control_period_impl, "control_period_alone", **WORLD_AT_A_TIME))


def control_period_kernel(num_worlds: int):
    """The build of :func:`_control_period_impl` for a batch of ``num_worlds`` (parallel from
    ``PARALLEL_MIN_WORLDS``; below ``SOA_MIN_LANES``, the build without the lanes' code): a caller
    with a fixed batch picks it once."""
    if num_worlds < SOA_MIN_LANES:
        return control_period_alone
    return control_period_parallel if num_worlds >= PARALLEL_MIN_WORLDS else control_period_serial


def control_period(*args) -> int:
    return control_period_kernel(args[2].shape[0])(*args)


__all__ = ["control_period", "control_period_kernel", "draw_period_noise", "MODE_MOTORS", "MODE_THRUST_TORQUE"]
