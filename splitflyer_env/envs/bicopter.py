"""``SplitFlyer/Bicopter-v0``: one spinning two-propeller SplitFlyer module."""

from __future__ import annotations

from ..task.terms import include_rewards_doc
from .base import SplitFlyerEnv


class BicopterEnv(SplitFlyerEnv):
    """One SplitFlyer bicopter (Bicopter-CW or -CCW): hover or track a reference, from a hover,
    a launch platform or a hand throw.

    ## Description

    The 26 g module has two propellers 120 mm apart and spins about its thrust axis at the relaxed
    hover rate Omega_z* (about 35 rad/s) set by propeller torque and rotor drag (paper, "Bicopter
    Flight"). The simulator integrates the full rigid body with rotor drag, motor lag and ground
    contact at 1 kHz; the agent acts at the ground-station rate (100 Hz) through the rig's sensors:
    motion capture (delayed, noisy) and the on-board gyro with its fused yaw estimate psi.

    ## Action Space

    ``Box(-1, 1, (act_dim,), float32)``. Values outside [-1, 1] are clipped; a wrong shape or a
    NaN / inf raises ``ValueError``. Held for one control period (10 ms).

    ``action_type="motor"`` (act_dim 2):

    | Num | Action                                   | Maps to                         | Unit |
    |-----|------------------------------------------|---------------------------------|------|
    | 0   | thrust command of propeller 0 (sigma +1) | (a + 1) * m g / 2               | N    |
    | 1   | thrust command of propeller 1 (sigma -1) | (a + 1) * m g / 2               | N    |

    Action 0 holds hover (nominal parameters), -1 is idle; commands above max_thrust (a > 0.73)
    saturate in the motor model.

    ``action_type="thrust_torque"`` (default, act_dim 3): the ground-station interface of the
    paper; the flight board turns it into motor thrusts at 200 Hz from its psi estimate
    (paper, Eq. LowLevelLaw):

    | Num | Action                                      | Maps to                              | Unit |
    |-----|---------------------------------------------|--------------------------------------|------|
    | 0   | collective thrust (0 holds hover)           | (a + 1) * m g (0 .. 2 m g)           | N    |
    | 1   | horizontal torque command, x_w component    | a * l * max_thrust / 4 (3.3 mN m)    | N m  |
    | 2   | horizontal torque command, y_w component    | a * l * max_thrust / 4               | N m  |

    ``action_type="residual"`` (act_dim 3): the same three channels added to the built-in
    baseline controller's command (the module's flight software
    :class:`~splitflyer_env.controllers.stack.ModuleFlightSoftware` that the paper's scenarios and
    report fly, bicopter law: :class:`~splitflyer_env.controllers.bicopter.BicopterController`
    compiled, same floats; nominal parameters), scaled by ``residual_scale`` times the
    thrust_torque ranges; action 0 is exactly the baseline.

    ``action_type="residual_acceleration"`` (act_dim 3): a world-frame acceleration added to the
    reference acceleration a_d that the same baseline's position loop feeds forward, so the
    paper's attitude law and its xi_d saturation stay in the loop (the residual cannot ask for
    more tilt than the baseline may); the baseline ticks once the action is known:

    | Num | Action                               | Maps to                                | Unit  |
    |-----|--------------------------------------|----------------------------------------|-------|
    | 0-2 | acceleration residual, x_w, y_w, z_w | a_d + a * residual_scale * g           | m/s^2 |

    Action 0 is exactly the baseline.

    ## Observation Space

    ``Box(-inf, inf, (obs_dim,), float32)``, SI units, world frame unless stated. Sensor values:
    position, velocity and attitude from the (delayed, noisy) motion capture, rates from the gyro,
    psi from the on-board yaw fusion. With the default two look-ahead times (0.25 s, 0.5 s):

    | Num   | Observation                                                   | Unit  |
    |-------|---------------------------------------------------------------|-------|
    | 0-2   | position error p_meas - p_ref(t)                              | m     |
    | 3-5   | velocity error v_meas - v_ref(t)                              | m/s   |
    | 6-8   | reference look-ahead p_ref(t + 0.25 s) - p_ref(t)             | m     |
    | 9-11  | reference look-ahead p_ref(t + 0.5 s) - p_ref(t)              | m     |
    | 12-14 | thrust axis z_b in the world frame (xi = (-z_b,y, z_b,x))     | -     |
    | 15-17 | gyro body rates (x, y, z); z is the spin, saturates at 34.9   | rad/s |
    | 18-19 | sin psi, cos psi of the fused yaw estimate                    | -     |
    | 20-   | previous (clipped) action, act_dim entries                    | -     |
    | last 3| residuals only: baseline command in thrust_torque action units | -     |

    obs_dim = 20 + act_dim (+ 3 for the residuals): motor 22, thrust_torque 23, residual and
    residual_acceleration 26. With ``residual_acceleration`` the last 3 entries are the command
    the rig flew over the last control period (zeros after a reset), since this period's is only
    known once the action is. More or fewer look-ahead times (``lookahead``) add or remove three
    entries each after index 5.

    ## Rewards

    {REWARDS}

    ## Starting State

    ``start`` (reset option ``"start"`` overrides it; all uniform draws from ``np_random``):

    * ``"hover"``: at the reference's start point (at least 0.3 m up) + U(-0.1, 0.1) m per axis,
      velocity U(-0.1, 0.1) m/s, roll / pitch U(-0.05, 0.05) rad, yaw U(-pi, pi), spin
      Omega_z* x U(0.9, 1.1), motors at hover thrust;
    * ``"launch_platform"``: on the paper's spinning platform on the floor below the reference
      start, spun at 10 rad/s (paper), motors off; released once the thrust exceeds the weight;
    * ``"hand_throw"``: 1 m up (or the reference height) +-0.2 m, thrown at U(0.5, 1.5) m/s in a
      random horizontal direction and U(0, 0.5) m/s up, roll / pitch U(-0.3, 0.3) rad, roll /
      pitch rates U(-1, 1) rad/s, spin U(22, 30) rad/s (paper: ~26 rad/s), motors at hover thrust.

    ``reset(options=...)`` overrides: ``position`` (3,) m, ``velocity`` (3,) m/s, ``tilt`` (roll,
    pitch) rad, ``yaw`` rad, ``yaw_rate`` rad/s (body z), ``start``. Unknown options raise
    ``ValueError`` listing the valid ones; so do impossible values (ranges and reasons in
    ``splitflyer_env.envs.config.RESET_ARGS``): a foot under the floor (checked for every
    roll / pitch the start may draw, not just this draw's), positions beyond 1000 m, a speed above
    10 m/s, a yaw rate beyond 60 rad/s, and with ``start="launch_platform"`` a velocity, a tilt
    or a height the platform would drop (it holds the robot still and upright on the floor; x, y
    and the yaw rate, its spin, are used). A start outside the arena or tilted past ``max_tilt``
    is possible: it ends at the first step with its flag.

    ## Episode End

    * Termination: a crash (a foot hits the floor faster than 1 m/s), leaving the arena
      (|x| > 1.5 m, |y| > 1.5 m or z > 2.5 m by default, ``arena``), flipping (tilt beyond
      ``max_tilt``, default 90 deg), or a non-finite simulation state (``info["nonfinite"]``);
      ``info`` says which (``crashed``, ``out_of_arena``, ``flipped``).
    * Truncation: the time limit only (``episode_length`` s, default 10 s, 25 s for the paper's
      phased flights ``hover``, ``circle``, ``ellipse``, ``figure8``).

    ## Arguments

    ``gymnasium.make("SplitFlyer/Bicopter-v0", **kwargs)``:

    | Argument            | Default          | Meaning                                                       |
    |---------------------|------------------|---------------------------------------------------------------|
    | module              | "cw"             | "cw" (delta = +1) or "ccw" (delta = -1)                       |
    | task                | "hover"          | "hover" (hold ``hover_position``) or "track"                  |
    | trajectory          | "circle" (track) | any name of ``splitflyer_env.trajectories.TRAJECTORY_NAMES``: |
    |                     |                  | paper flights "circle" / "ellipse" (25 s, take-off to         |
    |                     |                  | landing), endless "circle_loop" ..., "random" (training)      |
    | trajectory_kwargs   | {}               | passed to ``make_trajectory``                                 |
    | hover_position      | (0, 0, 1)        | m, the hover task's set point                                 |
    | start               | see above        | "hover" (phased flights: "launch_platform"); a tuple of kinds,|
    |                     |                  | e.g. ("hover", "launch_platform"): each episode draws one,    |
    |                     |                  | uniformly, from its own seed (reset option start overrides)   |
    | action_type         | "thrust_torque"  | "motor", "thrust_torque", "residual",                         |
    |                     |                  | "residual_acceleration"                                       |
    | sensor_noise        | True             | True: ``SensorParams()`` (noise, 10 ms mocap latency, gyro    |
    |                     |                  | bias and range); False: perfect sensors; or a SensorParams    |
    | domain_randomization| False            | True, a dict of overrides, or a ``DomainRandomization``       |
    |                     |                  | (ranges in :class:`~splitflyer_env.envs.DomainRandomization`) |
    | episode_length      | 10 s / 25 s      | time limit, s (or ``max_episode_steps``)                      |
    | lookahead           | (0.25, 0.5)      | s, reference look-ahead times in the observation              |
    | control_hz          | 100              | agent / ground-station rate (physics 1 kHz, board 200 Hz)     |
    | tracking_scale      | 0.2              | m, length scale of ``reward_tracking``                        |
    | effort_weight       | 0.05             | weight of ``reward_effort``                                   |
    | tilt_weight         | 0.1              | weight of ``reward_tilt``                                     |
    | arena               | (1.5, 1.5, 2.5)  | m, half-x, half-y, height of the arena                        |
    | max_tilt            | pi / 2           | rad, tilt that ends the episode                               |
    | residual_scale      | 0.25             | residual range: a fraction of the thrust_torque range         |
    |                     |                  | (residual) or of g (residual_acceleration)                    |
    | baseline_gains      | None             | ``BicopterGains`` of the residual's baseline                  |
    | params              | None             | a ``BicopterParams`` to fly instead of the nominal module     |
    | render_mode         | None             | "rgb_array" (uint8 (H, W, 3), headless) or "human"            |
    | render_size         | (400, 400)       | frame width, height in pixels                                 |
    | physics             | "paper"          | the simulator's model: "paper" (``PhysicsModel.paper()``, the |
    |                     |                  | paper's idealised model, no ground effect), "report" (the     |
    |                     |                  | baseline report's: paper + Crazyflie ground-effect fit), "full"|
    |                     |                  | (``PhysicsModel.full()``: rotor momentum, rotor-speed drag,   |
    |                     |                  | asymmetric motor lag, Cheeseman-Bennett ground effect) or a   |
    |                     |                  | ``PhysicsModel``; headline rows of both in                    |
    |                     |                  | ``baselines/reports/uncertainty.md``                          |
    | disturbance         | None             | the report's lab air-flow force (``splitflyer_env.disturbance``:|
    |                     |                  | OU acceleration, force m a): None, "lab" (0.15 m/s^2, 1 s), a |
    |                     |                  | ``Disturbance`` or a dict of its fields. The paper's flight   |
    |                     |                  | conditions: ``physics="report", disturbance="lab"``           |
    | safety              | None             | "geofence": residual_acceleration's safety layer, an arena    |
    |                     |                  | barrier on what the residual adds, the identity where no wall |
    |                     |                  | is near; "envelope": the geofence after a tracking tube that  |
    |                     |                  | hands the residual's authority back to the baseline off the   |
    |                     |                  | reference (``splitflyer_env.task.safety``)                    |

    Unknown arguments raise ``ValueError`` (also a ``TypeError``) listing the valid ones. Every
    argument is validated by one table (``splitflyer_env.envs.config.ARGS``: type, range, shape,
    allowed values and the reason; no strings parsed as numbers, no ``True`` as 1, no float
    truncated to an int), and the combination by the physics and the arena: the parameters (and
    every draw of the randomisation ranges) must be integrable by RK4 at ``physics_hz``
    (:mod:`splitflyer_env.limits`), the reference and the drawn starts must lie in the arena,
    ``hover_position`` above the resting height. ``max_episode_steps=N`` ends episodes at step N
    in ``gymnasium.make``, ``make_vec`` and the class alike (give it or ``episode_length``).

    ``env.unwrapped.params`` is the nominal parameter dataclass, ``env.unwrapped.episode_params``
    this episode's (randomised) one, ``env.unwrapped.state`` the read-only true state
    (``position``, ``velocity``, ``quaternion`` (w, x, y, z), ``body_rates``; SI units).

    Seeding: ``reset(seed=s)`` seeds ``np_random``, which draws everything of the episode (start,
    random reference, randomisation, keys of the sensor-noise and gust streams). World i of
    ``gymnasium.make_vec(..., num_envs=N)`` reset with seed s behaves exactly like this env reset
    with seed s + i.

    ## State save / restore and copies

    ``snap = env.unwrapped.get_state()`` is an opaque, picklable snapshot of everything that
    evolves (physics, sensors and boards, baseline controller, reference, every random stream,
    counters); ``env.unwrapped.set_state(snap)`` restores it into this env or another one built
    with the same arguments, after which steps and resets are bit for bit those that followed
    ``get_state()`` (a snapshot of another env raises ``ValueError``). ``pickle``,
    ``copy.deepcopy`` and ``cloudpickle`` copies continue exactly the same way; the renderer is
    not copied. ``gymnasium.make``'s order-enforcing wrapper wants a ``reset()`` before the
    first ``step()`` even after ``set_state``.

    First use: the numba kernels behind the env compile on the first ``reset`` / ``step`` of a
    process (about 30 s on 2 cores, announced by one record on the ``splitflyer_env`` logger) and
    are cached on disk for later processes (``$NUMBA_CACHE_DIR``, else the package's
    ``__pycache__``, else ``~/.cache/numba``; see :mod:`splitflyer_env._jit`). Where none of these
    is writable they compile in memory in every process, with one ``JitCacheWarning``.

    ## Version History

    * v0: initial version. The residual baseline now runs compiled (per-world laws,
      ``controllers/firmware.py``, no Python per tick); its floats are those of the numpy law
      before (tested bit for bit), so residual runs are unchanged.
    * v0, 2026-12-15: ``motor`` and ``thrust_torque`` actions centred on hover (action 0 holds
      hover; before, 0 asked half of the thrust range and the vehicle sank); the effort reward is
      now mean(a^2) for every action type. The id stays v0 until the first release.
    * v0, 2026-12-15: new ``action_type="residual_acceleration"`` (a residual on the baseline's
      position loop); the other action types are unchanged.
    * v0, 2026-12-21: the module task layer (:mod:`splitflyer_env.task`) computes the rewards,
      flags and observation for this env and ``splitflyer_v0`` alike; this env's observations,
      rewards and trajectories are unchanged bit for bit (``tests/data/env_paper_reference.json``);
      an unknown reset option raises :class:`~splitflyer_env.task.config.UnknownArgumentError`
      as before, through the one options rule.
    """

    vehicle = "bicopter"

    def __init__(self, render_mode: str | None = None, module: str = "cw", **kwargs):
        super().__init__(render_mode=render_mode, module=module, **kwargs)


BicopterEnv.__doc__ = include_rewards_doc(BicopterEnv.__doc__)
