"""``SplitFlyer/Quadcopter-v0``: the two modules attached as one quadcopter, one agent."""

from __future__ import annotations

from .base import SplitFlyerEnv


class QuadcopterEnv(SplitFlyerEnv):
    """The SplitFlyer in quadcopter mode (55.1 g, CW and CCW modules crossed, 45 mm apart) as one
    agent: hover or track a reference.

    ## Description

    A conventional quadrotor built from the two bicopter modules (paper, "Quadcopter Mode"). Motor
    order: 0, 1 = the CW module's propellers (sigma +1, -1), 2, 3 = the CCW module's. Both
    flight boards have a gyro; the observation uses their mean. Physics at 1 kHz, agent at 100 Hz,
    the same sensors as the bicopter env.

    ## Action Space

    ``Box(-1, 1, (4,), float32)``. Values outside [-1, 1] are clipped; a wrong shape or a NaN /
    inf raises ``ValueError``. Held for one control period (10 ms).

    ``action_type="motor"``: thrust command of motor i = (a_i + 1) * m g / 4, N: action 0 holds
    hover (nominal parameters), -1 is idle; commands above max_thrust (a_i > 0.63) saturate.

    ``action_type="thrust_torque"`` (default): collective thrust and body torques, mixed into the
    four motor thrusts by the exact allocation of the rotor geometry:

    | Num | Action                 | Maps to                                   | Unit |
    |-----|------------------------|-------------------------------------------|------|
    | 0   | collective thrust      | (a + 1) m g (0 .. 2 m g; 0 holds hover)   | N    |
    | 1   | body torque tau_x      | a * l * max_thrust / 2 (6.6 mN m)         | N m  |
    | 2   | body torque tau_y      | a * l * max_thrust / 2                    | N m  |
    | 3   | body torque tau_z      | a * c * max_thrust (1.3 mN m)             | N m  |

    ``action_type="residual"``: the same four channels added to the built-in Mellinger-style
    baseline's command (nominal parameters), scaled by ``residual_scale`` times the thrust_torque
    ranges; action 0 is exactly the baseline.

    ``action_type="residual_acceleration"`` (act_dim 3): a world-frame acceleration added to the
    reference acceleration a_d that the same baseline's position loop feeds forward (its
    collective and tilt limits and the on-board attitude loop stay in the loop); the baseline's
    ground tick runs once the action is known:

    | Num | Action                               | Maps to                                | Unit  |
    |-----|--------------------------------------|----------------------------------------|-------|
    | 0-2 | acceleration residual, x_w, y_w, z_w | a_d + a * residual_scale * g           | m/s^2 |

    Action 0 is exactly the baseline.

    ## Observation Space

    ``Box(-inf, inf, (obs_dim,), float32)``, SI units, world frame unless stated; with the default
    two look-ahead times:

    | Num   | Observation                                                   | Unit  |
    |-------|---------------------------------------------------------------|-------|
    | 0-2   | position error p_meas - p_ref(t)                              | m     |
    | 3-5   | velocity error v_meas - v_ref(t)                              | m/s   |
    | 6-8   | reference look-ahead p_ref(t + 0.25 s) - p_ref(t)             | m     |
    | 9-11  | reference look-ahead p_ref(t + 0.5 s) - p_ref(t)              | m     |
    | 12-14 | thrust axis z_b in the world frame                            | -     |
    | 15-17 | body rates, mean of the two boards' gyros                     | rad/s |
    | 18-19 | sin psi, cos psi of the fused yaw estimate                    | -     |
    | 20-   | previous (clipped) action, act_dim entries                    | -     |
    | last 4| residuals only: baseline command in thrust_torque action units| -     |

    obs_dim = 20 + act_dim (+ 4 for the residuals): motor and thrust_torque 24, residual 28,
    residual_acceleration 27. The quadcopter baseline's attitude loop runs on board at every
    200-Hz tick (compiled, inside the control period), so its "command" entries are the latest tick's (T, M), the mean of the two
    modules' laws (all -1 / 0 right after a reset).

    ## Rewards, Starting State, Episode End, Arguments, State save / restore

    As :class:`~splitflyer_env.envs.bicopter.BicopterEnv` (no ``module`` argument; ``params`` is a
    ``QuadParams``), except for the start attitude: yaw U(-0.2, 0.2) rad in every start (the
    quadcopter's yaw axis is weak, c = 6 mm, and its reference yaw is 0); ``"hover"`` yaw rate
    U(-0.2, 0.2) rad/s; the launch platform does not spin the quadcopter; ``"hand_throw"`` yaw
    rate U(-2, 2) rad/s.

    ## Version History

    * v0: initial version. The residual baseline now runs compiled (per-world laws,
      ``controllers/firmware.py``; the attitude loop inside the compiled control period):
      residual trajectories differ from earlier v0 builds by rounding (ulps of the numpy law's
      matrix products, ~1e-14 relative over a flight), and a batch now equals its single envs bit
      for bit (before: to ~1e-9).
    * v0, 2026-12-15: ``motor`` and ``thrust_torque`` actions centred on hover (action 0 holds
      hover; before, 0 asked half of the thrust range and the quadcopter fell, crashing at 1.3 s);
      the effort reward is now mean(a^2) for every action type. The id stays v0 until the
      first release.
    * v0, 2026-12-15: new ``action_type="residual_acceleration"`` (a residual on the baseline's
      position loop); the other action types are unchanged.
    """

    vehicle = "quadcopter"
