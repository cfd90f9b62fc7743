"""On-board torque generation of a bicopter (paper, Eq. LowLevelLaw), batched.

The ground station sends the inertial-frame horizontal torque command tau_bar_{p,d} and the
collective thrust; the flight board turns them into the two motor thrusts at 200 Hz with the
fused yaw angle psi:

    sum_i sigma_i l f_i = 2 (tau_bar_{p,d} . [cos psi, sin psi]),   f_0 + f_1 = T,

so that the cycle average of the realised torque equals the command (paper, Eq. course1).
Propeller 0 has sigma = +1, propeller 1 sigma = -1 (see :mod:`splitflyer_env.params`).
"""

from __future__ import annotations

import numpy as np


def bicopter_motor_thrusts(total_thrust, tau_d, psi, arm_length: float) -> np.ndarray:
    """Motor thrusts (N, 2), N, realising ``total_thrust`` (N,) and ``tau_d`` (N, 2) on average.

    Args:
        total_thrust: collective thrust sum_i f_i, N.
        tau_d: desired horizontal torque in the inertial frame (x_w, y_w components), N m.
        psi: yaw angle of the body x axis from x_w, rad.
        arm_length: l, m.

    Saturation is left to the motor model; the thrusts may come out negative or above the
    motor limit for extreme commands.
    """
    total_thrust = np.asarray(total_thrust, dtype=float)
    tau_d = np.asarray(tau_d, dtype=float)
    psi = np.asarray(psi, dtype=float)
    diff = 2.0 * (tau_d[..., 0] * np.cos(psi) + tau_d[..., 1] * np.sin(psi)) / arm_length  # f_0 - f_1
    out = np.empty(total_thrust.shape + (2,))
    out[..., 0] = 0.5 * (total_thrust + diff)
    out[..., 1] = 0.5 * (total_thrust - diff)
    return out
