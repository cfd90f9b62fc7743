"""``splitflyer_v0``: the SplitFlyer as a PettingZoo multi-agent env, two module agents per robot.

```python
from splitflyer_env import splitflyer_v0

env = splitflyer_v0.parallel_env(split="midair", action_type="residual")
obs, infos = env.reset(seed=0)
while env.agents:
    actions = {a: env.action_space(a).sample() * 0 for a in env.agents}
    obs, rewards, terminations, truncations, infos = env.step(actions)
```

| Property          | Value                                                                     |
|-------------------|---------------------------------------------------------------------------|
| Agents            | ``["bicopter_cw", "bicopter_ccw"]`` (``num_robots=K``: ``bicopter_cw_0``,  |
|                   | ``bicopter_ccw_0``, ..., ``bicopter_ccw_{K-1}``)                          |
| Action shape      | (2,) motor, (3,) thrust_torque / residual(_acceleration); +1 on request   |
| Action values     | [-1, 1] (float32; clipped)                                                 |
| Observation shape | (31 + act_dim,) with two look-ahead times (+3 for the residual types)     |
| State shape       | (47 K,)                                                                   |
| Parallel API      | yes (``parallel_env``); AEC through ``parallel_to_aec`` (``env``)          |

## Description

The paper's two flight controllers are the agents: each runs on its own module's board and
drives only that module's two propellers. **Docked** (quadcopter mode), the robot is one rigid
body; each agent sees the shared motion-capture feedback of the body and only its own board
(its own gyro and fused yaw), and nothing of the other board: the paper's decentralised,
no-communication deployment. **Split**, the body becomes two bicopters
(:func:`~splitflyer_env.split.split_quad_state`: momentum, angular momentum and energy
conserved with the 3.1 g attachment, which then falls freely to the floor and touches nothing);
the boards carry over and each agent flies its own spinning bicopter.
The engine is :class:`~splitflyer_env.world.SplitFlyerWorld`.

## Split schedules (``split=``)

* ``"midair"`` (default): start docked, hovering at ``hover_position``; the modules release at
  ``split_time`` (default 3 s), or, with ``split_on_request=True``, when both agents of a robot
  ask for it in the same step (last action channel > 0; a request is ignored once split).
  After the split each module's reference first spreads vertically for 1 s (minimum jerk, the
  upper CW module 0.1 m up, the lower CCW module 0.1 m down, beyond their docked offsets of
  +-module_offset / 2), then moves in 2 s (minimum jerk) to its own hover point
  ``hover_position -/+ (separation / 2) e_x``. Before the split the look-ahead entries show the
  docked reference only (they do not anticipate the split).
* ``"ground"``: the paper's sequential experiment. Docked on the floor, 1 s idle, take-off,
  hover, landing (12 s), 2 s on the floor; split on the floor at 15 s; the operator puts each
  module on its own launch platform (spun to 10 rad/s, paper), ``separation`` apart
  symmetrically about ``hover_position`` (CW at -x), keeping its heading; after 1 s each takes off, hovers, flies a 0.3 m circle and lands
  (26 s). Episode 44 s.
* ``"never"``: docked all episode (hover); ``"start_split"``: two bicopters from the first
  step, each hovering at its own point, spinning at U(0.9, 1.1) Omega_z*.
* ``"midair_redock"``: as ``"midair"``, then 1 s at the own hover points and the **re-docking**
  (episode 16.5 s); ``"start_split_dock"``: as ``"start_split"``, 1 s at the own points, then the
  re-docking (episode 10.5 s). The return (the baseline docking strategy, in the references every
  module's software tracks): in 2 s (minimum jerk) the upper CW module flies to its docked point
  ``hover_position + module offset`` and holds; the lower CCW module flies to 0.25 m below its
  docked point (out of the strongest wake) and rises at 0.1 m/s to it; both keep their bicopter
  law and their spin. The latch (:class:`splitflyer_env.dock.LatchParams`: 10 mm vertically, 30 mm
  horizontally, 0.5 m/s relative speed, 14 deg tilt, 15 deg of its keyed yaw detent, each a
  stated modelling choice) catches them from the start of the return on: the inelastic merge of
  :mod:`splitflyer_env.dock` (momenta conserved, the counter-rotation absorbed by a clutch) into
  the two-module body without the attachment. Both boards then restart on the quadcopter law
  (they closed the latch themselves; the paper's take-off detection reads the yaw rate, which the
  clutch has just brought near zero, so the latch is the better sensor) and the robot hovers at
  ``hover_position`` holding the heading it docked at. No second split follows.

**Moving references** (any schedule but ``"ground"``). ``robot_path`` (``"hover"`` default,
``"circle"``, ``"line"``, ``"figure8"``): the whole arena's references move along this path
(:func:`splitflyer_env.trajectories.path_offsets`: it starts at rest at 0, its angular rate ramped
in over 1 s to ``path_speed / path_radius``): the docked robot flies it, and after the split the
modules spread, move and hold relative to it. ``module_path`` (``"midair"`` and ``"start_split"``
only): each module flies the path around its own point once it has reached it (``"midair"``: 3 s
after the split; ``"start_split"``: from the start), the CW module as drawn, the CCW module its
mirror image in x (a circle: both outward, away from each other). ``path_radius`` (m, default 0.3)
and ``path_speed`` (m/s, default 0.3) size both paths. **Goal layout**: ``goal_layout="beside"``
(default: each module's own point beside its robot, -/+ separation / 2 in x); ``"swap"``: across
the row, robot k's modules beside robot K-1-k's point, at height lanes hover_z + (k - (K-1)/2)
``lane_spacing`` (default 0.15 m), so that crossing modules pass at different heights.

## Benchmark tasks (``task=``)

``parallel_env(task=name, **kwargs)`` (and the vector env) builds a named task of the multi-agent
benchmark (:mod:`splitflyer_env.multiagent.tasks`; ``kwargs`` override the task's arguments);
:func:`splitflyer_env.multiagent.tasks.evaluate_task` measures a policy on it: success rate,
per-module h-RMS after the split, time to settle, minimum separation, collisions, failure reasons.

{TASKS}

## Action Space

Per agent ``Box(-1, 1, (act_dim,), float32)``, held one control period (10 ms); action 0 holds
hover in every mode. Its meaning follows the mode the agent's module is in:

* ``"motor"`` (2): its two motors, thrust f_h (1 + a), f_h the hover thrust per motor of the
  body it is on (docked m_quad g / 4, split m_module g / 2); saturates at ``max_thrust``.
* ``"thrust_torque"`` (3): **split**: the paper's ground-station command, collective thrust
  T_h (1 + a_0) (T_h = m_module g) and the inertial torque (x_w, y_w) a_1,2 l f_max / 4, turned
  into motor thrusts on board at 200 Hz from the module's own psi. **Docked**: the quadcopter's
  collective T_h (1 + a_0) (T_h = m_quad g) and body torque (x, y of the quad frame)
  a_1,2 l f_max / 2 *as this module believes them*; its board keeps its own two rows of the
  quadcopter mixer of (T, tau_x, tau_y, 0). A module can realise only the torque about its own
  arm normal: the other torque channel is the other module's and has no effect through this
  agent's motors; yaw is not commanded in this action type.
* ``"residual"`` (3): added to the built-in per-module baseline
  (:class:`~splitflyer_env.controllers.stack.ModuleFlightSoftware`: mode detection, the
  decentralised quadcopter law with its 200 Hz attitude loop, the bicopter law with torque
  generation; compiled, its on-board part inside the control period) at the same level
  (T, tau), scaled by ``residual_scale`` x the thrust_torque ranges; action 0 is exactly the
  baseline. The baseline's own command is in the observation (last 3
  entries, thrust_torque units of the agent's mode; -1, 0, 0 until its first tick after a reset).
  A released module flies the quadcopter law until its spin is detected: its residual torque
  channels then add to that law's body torque (quad frame, split scale l f_max / 4), its thrust
  channel to its own share of the collective.
* ``"residual_acceleration"`` (3): a world-frame acceleration a * residual_scale * g added to the
  reference acceleration a_d that the same per-module baseline's position loop feeds forward
  (docked: each board's decentralised quadcopter law; split: the bicopter law, or the quadcopter
  law until the spin is detected), so the laws' attitude saturations stay in the loop; the
  baseline ticks once the action is known, on the last observation's measurement, as in
  ``Bicopter-v0``; action 0 is exactly the baseline. Its baseline entries are the command flown
  over the last control period (zeros after a reset).
* ``split_on_request=True`` adds one channel: > 0 requests the release.

Actions of agents that are done are not accepted (PettingZoo); a missing live agent, an unknown
agent, a wrong shape or a NaN / inf raise ``ValueError`` naming the agent.

## Observation Space

Per agent ``Box(-inf, inf, (obs_dim,), float32)``, world frame, from the sensors the agent's
own board and the ground station have (docked: the quadcopter body's mocap, its own board). It
is the module task's one layout (:mod:`splitflyer_env.task.observation`,
``env.core.layout`` names every slot): it **starts with exactly the** ``SplitFlyer/Bicopter-v0``
**observation** of the agent's module (same entries, order and units, action type for action
type), then the multi-agent entries. With two look-ahead times:

| Num     | Observation                                                           | Unit  |
|---------|-----------------------------------------------------------------------|-------|
| 0-2     | position error p_meas - p_ref                                         | m     |
| 3-5     | velocity error v_est - v_ref                                          | m/s   |
| 6-11    | look-ahead p_ref(t + 0.25 s) - p_ref(t), p_ref(t + 0.5 s) - p_ref(t)  | m     |
| 12-14   | z axis of the agent's module frame (mocap)                            | -     |
| 15-17   | own board's gyro, module frame                                        | rad/s |
| 18-19   | sin psi, cos psi of its own board's fused yaw                         | -     |
| 20-     | previous (clipped) action, act_dim entries (not the request channel)  | -     |
| next 3  | residual types only: baseline command (T - T_h, tau) / ranges         | -     |
| then 3  | reference acceleration a_ref                                          | m/s^2 |
| then 3  | reference position p_ref                                              | m     |
| then 3  | x axis of the agent's module frame (mocap)                            | -     |
| then 1  | mode: 0 docked, 1 split                                               | -     |
| then 1  | time to the scheduled split, s (-1: none scheduled, 0 once split)     | s     |
| last 1  | ``split_on_request`` only: the previous request channel               | -     |

**Split**, the first ``obs_dim(Bicopter-v0)`` entries (23 for thrust_torque, 26 for the residual
types, 22 for motor) are the ``Bicopter-v0`` observation of that module: a policy trained there
flies it unchanged (``policy(obs[:n])``, frame stacks included); the baseline entries use the
module's T_h = m g and l f_max / 4, as there. **Docked**, the first 6 + 3 n_la + 3 entries are
``Quadcopter-v0``'s (the quadcopter body's mocap feedback; the module frame's z axis is the
body's); the rest differ where a module cannot see what the quadcopter env observes: the gyro and
yaw are the agent's own board's (module frame, not the mean of both boards), the action has the
module's 3 (or 2) channels, not the quadcopter's 4, and the baseline entries are (T - T_h, M_x,
M_y) / (T_h, l f_max / 2, l f_max / 2) with the quadcopter's T_h = m_quad g.

## Rewards

{REWARDS}

Re-docking schedules add ``reward_docking``: ``DOCKING_BONUS`` (10) to both agents of a robot in
the step it re-docks (0 otherwise); the approach itself is rewarded by the tracking term, whose
reference is the docking approach above. ``info["redocked"]``: the robot has re-docked in this
episode (the docking success); ``info["mode"]`` goes ``"split"`` -> ``"docked"`` and the
observation's mode entry back to 0 (time to the split: -1).

## Episode End

Termination of an agent: its body crashes (a foot faster than 1 m/s into the floor), leaves the
arena, flips past ``max_tilt``, collides with another body (upright cylinders, see
:mod:`splitflyer_env.world`; no contact forces are simulated) or goes non-finite. Docked, both
agents end together (one body); split, a terminated module leaves the simulation and its partner
flies on. In the re-docking schedules two modules that meet the latch's conditions dock (no
collision); one that meets the other without them (closer than 30 mm vertically, inside the
collision radius) collides. Truncation: ``episode_length`` (default 10 s, ground 44 s,
midair_redock 16.5 s, start_split_dock 10.5 s). Done agents leave ``env.agents``.

## Arguments

``split``, ``split_time``, ``split_on_request``, ``action_type``, ``num_robots`` (K robots side
by side along y, ``robot_spacing`` apart), ``params`` (``QuadParams``), ``sensor_noise``,
``domain_randomization`` (as the single-agent envs; one draw per robot), ``episode_length`` /
``max_episode_steps``, ``hover_position``, ``separation``, ``lookahead``, ``tracking_scale``,
``effort_weight``, ``tilt_weight``, ``arena``, ``max_tilt``, ``residual_scale``,
``ground_effect`` (default True: on, by the chosen model's law: "paper" the Crazyflie fit,
"full" Cheeseman-Bennett), ``physics`` (default ``"paper"``: ``PhysicsModel.paper()``, the
paper's idealised model; ``"full"``: ``PhysicsModel.full()``, rotor momentum, rotor-speed drag,
asymmetric motor lag, the Cheeseman-Bennett ground effect and the launch release on that thrust;
or a ``PhysicsModel``; anything else raises ``ValueError``), ``safety`` (default None; ``"geofence"`` with ``residual_acceleration``: each agent's residual
filtered by the arena barrier of :mod:`splitflyer_env.task.safety`, ``"envelope"``: by its tracking
tube and then the barrier, as in the single-agent envs),
``robot_path``, ``module_path``, ``path_radius``, ``path_speed``, ``goal_layout``,
``lane_spacing`` (above, moving references), ``baseline_gains`` (residual types: a ``BicopterGains``
for the split modules' law, a ``QuadGains`` for the docked law, or a pair; default the calibrated
gains), ``task`` (a benchmark task's arguments, above),
``disturbance`` (default None; "lab":
the baseline report's calibrated air-flow force, as in the single-agent envs, one process per
robot felt by its docked body and after the split by both modules), ``render_mode`` ("rgb_array" /
"human"), ``render_size``.

## Starting State

Drawn from the env's ``np_random`` as in the single-agent envs (:mod:`splitflyer_env.task.episode`),
for the docked robot (at ``hover_position``) or, with ``"start_split"``, for each module (at its own
hover point): ``start="hover"`` (default: +-0.1 m, +-0.1 m/s, tilt +-0.05 rad; docked yaw and yaw
rate +-0.2, a module spinning at U(0.9, 1.1) Omega_z*), ``"launch_platform"`` (on the floor, motors
off; a module on its own platform spun to 10 rad/s, released once its thrust exceeds its weight;
the ``"ground"`` schedule's only start) or ``"hand_throw"`` (thrown at U(0.5, 1.5) m/s, tilt
+-0.3 rad; a module spinning at U(22, 30) rad/s, paper ~26 rad/s).

``reset(seed=, options=)``: ``start``, and ``position``, ``velocity``, ``tilt``, ``yaw``,
``yaw_rate`` override the drawn start (docked: of the robot; start_split: of both modules;
``position`` only for one docked robot, since it would put several bodies on one point);
``split_time`` (midair; before the episode's end, or inf). The module task's one options rule
(:func:`splitflyer_env.task.options.parse_reset_options`): under this PettingZoo API an unknown
option name is ignored with an ``UnknownOptionWarning`` (PettingZoo's own API test resets with
``options={"options": 1}`` and requires it to pass; the Gymnasium envs raise on it, same
message); bad values raise ``ValueError`` (the ranges of the
single-agent envs' ``RESET_ARGS``: feet above the floor, speed <= 10 m/s, yaw rate <= 60 rad/s,
nothing the launch platforms would drop). Arguments are validated by the same table
(``splitflyer_env.multiagent.core.MA_ARGS``), plus the layout: robots and modules at least their
collision distance apart, every start and reference inside the arena.

Downwash between the bodies of an arena (a module's rotor wake on the module or robot below it)
is a physics switch, ``PhysicsModel.downwash`` (on in ``physics="full"``, off in ``"paper"``):
:mod:`splitflyer_env.downwash` (momentum theory's wake spreading as a turbulent round jet, the lower
rotors losing thrust as in an axial climb), applied by :mod:`splitflyer_env.world` once per control
period.

## Built-in baseline

``BaselinePolicy(env)`` is the paper's firmware as a per-agent policy ``obs -> action`` (each
agent's own observation only; mode detection, the decentralised quadcopter law docked, the
bicopter law after the split): ``actions = policy(obs)``. It flies the sequential experiment and
the mid-air split with ``thrust_torque`` or ``motor`` actions; with the residual types it
returns zeros (the env then runs the same software with its 200 Hz attitude loop).

## Policies from the single-agent envs

``splitflyer_env.experiments.transfer`` flies a policy trained on ``Bicopter-v0`` on both split
modules of ``splitflyer_v0`` (the baseline flies the docked phase), reading each agent's
``Bicopter-v0`` block; ``mirror=True`` flies the CCW module through the mirror image of the CW
module it was trained on (the two modules are mirror images: see that module).

## Version History

* v0: initial version (mid-air and ground splits, swarms, the residual baseline compiled).
* v0, 2026-12-21 (later): moving references (``robot_path``, ``module_path``), ``goal_layout``,
  ``baseline_gains``, the benchmark ``task`` argument; defaults unchanged (every stored reference
  trajectory is bit for bit the same).
* v0, 2026-12-21: one module task layer with the single-agent envs (:mod:`splitflyer_env.task`):
  the observation is reordered so that it starts with the ``Bicopter-v0`` observation (every old
  entry is still there, bit for bit: a permutation, the multi-agent entries now after the module
  block), ``residual_acceleration`` added, unknown reset options warn through the one options
  rule (``UnknownOptionWarning``). Rewards and trajectories are unchanged. Policies trained on
  the old layout must be retrained (the committed ``train/models/multiagent_residual_ppo`` were).
"""

from __future__ import annotations

from pettingzoo.utils import parallel_to_aec, wrappers

from .multiagent.baseline import BaselinePolicy
from .multiagent.parallel import SplitFlyerParallelEnv
from .multiagent.tasks import TASK_NAMES, TASKS, task_table
from .task.terms import include_rewards_doc

__doc__ = include_rewards_doc(__doc__).replace("{TASKS}", task_table())


def parallel_env(**kwargs) -> SplitFlyerParallelEnv:
    """The PettingZoo ``ParallelEnv`` (see the module docstring for the arguments)."""
    return SplitFlyerParallelEnv(**kwargs)


def raw_env(**kwargs):
    """The AEC env without wrappers (``parallel_to_aec`` of :func:`parallel_env`)."""
    return parallel_to_aec(parallel_env(**kwargs))


def env(**kwargs):
    """The AEC env, with PettingZoo's order-enforcing wrapper."""
    return wrappers.OrderEnforcingWrapper(raw_env(**kwargs))


__all__ = ["env", "parallel_env", "raw_env", "SplitFlyerParallelEnv", "BaselinePolicy", "TASKS", "TASK_NAMES"]
