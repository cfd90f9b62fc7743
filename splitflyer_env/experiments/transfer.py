"""Single-agent policies flying the split modules of the multi-agent env.

The module task has one observation layout (:mod:`splitflyer_env.task.observation`): a split
module's observation in ``splitflyer_v0`` starts with exactly its ``SplitFlyer/Bicopter-v0``
observation. So a policy trained on ``Bicopter-v0`` flies a split module unchanged:
``policy(obs[..., :layout.module_size])``. :func:`fly_split_modules` measures it on seeded
mid-air splits: the built-in baseline flies the docked robot (residual action 0), and from the
split on the policy flies both modules (its frame stack, if any, starts at the split, as at an
episode start of ``Bicopter-v0``).

**The mirror.** Bicopter-CCW is the mirror image of Bicopter-CW: under the reflection
M = diag(-1, 1, 1) of the world (and of the body frame), positions, velocities, forces and the
thrust axis map as vectors (v -> M v), angular velocities and torques as pseudovectors
(w -> -M w), so the reaction torque delta c f changes sign: a mirrored CW module is a CCW
module, with the same mass, inertia, propeller positions (l_i = sigma_i l e_2, which M keeps),
feet and gyro range
(``tests/test_transfer.py`` checks the simulator and the baseline against this). A policy
trained on one module flies the other through :func:`mirror_observation` and
:func:`mirror_action` (:class:`MirroredPolicy`); without the mirror it sees a spin of the other
sign than it was trained on.
"""

from __future__ import annotations

import numpy as np

from ..task.observation import ObsLayout

# M = diag(-1, 1, 1): vectors flip x; pseudovectors w -> -M w flip y and z
_VECTOR = np.array([-1.0, 1.0, 1.0])
_PSEUDO = np.array([1.0, -1.0, -1.0])


def _signs(layout: ObsLayout, action_type: str) -> np.ndarray:
    """Sign of each entry of the module block under the mirror (every entry maps to itself or its
    negative: the slots are world-frame vectors, body rates, sin / cos psi, actions)."""
    s = np.ones(layout.module_size)
    for name in ("position_error", "velocity_error", "lookahead", "thrust_axis"):
        sl = layout[name]
        s[sl] = np.tile(_VECTOR, (sl.stop - sl.start) // 3)
    s[layout["gyro"]] = _PSEUDO  # body rates: the body frame is mirrored too
    s[layout["yaw"]] = (-1.0, 1.0)  # psi -> -psi
    s[layout["action"]] = action_signs(action_type)
    if layout.widths["baseline_command"]:
        s[layout["baseline_command"]] = (1.0, 1.0, -1.0)  # (T, tau_x, tau_y): the torque is a pseudovector
    return s


def action_signs(action_type: str) -> np.ndarray:
    """Sign of each action channel under the mirror: ``residual_acceleration`` a world-frame
    acceleration (x flips); ``thrust_torque`` / ``residual`` (T, tau_x, tau_y) with the inertial
    torque a pseudovector (tau_y flips); ``motor`` the two propellers, on the body y axis, which
    the mirror keeps in place."""
    if action_type == "residual_acceleration":
        return _VECTOR.copy()
    if action_type in ("thrust_torque", "residual"):
        return np.array([1.0, 1.0, -1.0])
    if action_type == "motor":
        return np.ones(2)
    raise ValueError(f"no mirror for action_type={action_type!r}")


def mirror_observation(obs: np.ndarray, layout: ObsLayout, action_type: str) -> np.ndarray:
    """The module block of ``obs`` (..., >= module_size) as the mirror image of the module sees it
    (float32, (..., module_size)); mirroring twice gives the block back."""
    o = np.asarray(obs)[..., :layout.module_size]
    return (o * _signs(layout, action_type)).astype(np.float32)


def mirror_action(action: np.ndarray, action_type: str) -> np.ndarray:
    """An action of the mirror image as the action of the module itself."""
    return (np.asarray(action, dtype=np.float32) * action_signs(action_type)).astype(np.float32)


class MirroredPolicy:
    """``policy`` (trained on one module) flying the other module through the mirror; ``reset()``
    is forwarded to a stateful policy (e.g. a frame stack)."""

    def __init__(self, policy, layout: ObsLayout, action_type: str):
        self.policy, self.layout, self.action_type = policy, layout, action_type

    def reset(self) -> None:
        if hasattr(self.policy, "reset"):
            self.policy.reset()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return mirror_action(self.policy(mirror_observation(obs, self.layout, self.action_type)), self.action_type)


SPIN_DETECTED = 8.7  # rad/s: the paper's mode-detection threshold on |psi_dot| (the boards switch to the bicopter law)


def fly_split_modules(policy=None, episodes: int = 100, seed: int = 0, mirror: bool = False, handover: str = "split",
                      **env_kwargs) -> dict:
    """Seeded mid-air splits (arena i seeded ``seed + i``) of ``splitflyer_v0``: the baseline flies
    the docked robot, ``policy`` (a ``Bicopter-v0`` policy ``obs (n, module_size) -> actions``; None:
    action 0, the baseline throughout) both modules from the first split step on, the CCW one through
    the mirror if ``mirror``: one call a step on a (2 W, module_size) batch, CW rows first, so a
    stateful policy (a frame stack) keeps one row per module. ``handover="spin"``: each module's
    actions are the policy's only from the step its observed spin |gyro_z| first exceeds
    :data:`SPIN_DETECTED` (its board's own rule for the bicopter law, from the observation alone;
    the policy is called from the split on all the same, so a frame stack holds the module's
    history). ``env_kwargs`` go to the multi-agent vector env (default ``split="midair"``,
    ``action_type="residual_acceleration"``).

    Per arena: ``success`` (no agent terminated before the time limit); per arena and module
    (CW, CCW): ``h_rms`` / ``v_rms`` the horizontal / vertical RMS error of the true position
    against the module's own reference from the split to the episode's end, ``final_error`` at the
    end (NaN where a module did not survive); ``failure_reasons`` counts."""
    from ..multiagent.vector import SplitFlyerMultiAgentVectorEnv
    from .multiagent import tally_failures

    if handover not in ("split", "spin"):
        raise ValueError(f"handover must be 'split' or 'spin', got {handover!r}")
    kwargs = {"split": "midair", "action_type": "residual_acceleration", **env_kwargs}
    if kwargs.get("num_robots", 1) != 1:
        raise ValueError("fly_split_modules flies one robot per arena")
    venv = SplitFlyerMultiAgentVectorEnv(int(episodes), **kwargs)
    core = venv.core
    layout, act = core.layout, core.cfg.action_type
    W, A, D = venv.num_envs, venv.num_agents, core.act_dim
    n = layout.module_size
    obs, _ = venv.reset(seed=int(seed))
    started = False
    finished = np.zeros(W, dtype=bool)
    failed = np.zeros(W, dtype=bool)
    alive = np.ones((W, A), dtype=bool)
    reasons: dict[str, int] = {}
    sums = {k: np.zeros((W, A)) for k in ("h2", "v2", "n")}
    final_err = np.full((W, A), np.nan)
    actions = np.zeros((W, A, D), dtype=np.float32)
    flying = np.zeros((W, A), dtype=bool)  # the policy's actions are flown
    g_z = layout["gyro"].start + 2
    while not finished.all():
        split = ~core.world.docked.reshape(W)
        flying |= split[:, None] & ((np.abs(obs[:, :, g_z]) > SPIN_DETECTED) if handover == "spin" else True)
        actions[:] = 0.0
        if policy is not None and split.any():
            if not started:  # the policy's episodes start at the split (a frame stack: zeros before it)
                if hasattr(policy, "reset"):
                    policy.reset()
                started = True
            # one call for both modules (rows: CW of every arena, then CCW), so a stateful policy (a
            # frame stack) keeps one row per module
            ccw = mirror_observation(obs[:, 1], layout, act) if mirror else obs[:, 1, :n]
            a = np.asarray(policy(np.concatenate([obs[:, 0, :n], ccw])), dtype=np.float32).reshape(2, W, -1)
            if mirror:
                a[1] = mirror_action(a[1], act)
            for k in range(A):
                actions[flying[:, k], k, :a.shape[2]] = a[k, flying[:, k]]
        was_split = split.copy()
        obs, _, term, _, info = venv.step(actions)
        # the true position against each module's own reference, from the split on
        x = _module_positions(core)
        err = x - core.ref.reshape(W, A, 9)[..., 0:3]
        count = (was_split & ~finished)[:, None] & alive
        sums["h2"] += np.where(count, np.sum(err[..., :2] ** 2, axis=-1), 0.0)
        sums["v2"] += np.where(count, err[..., 2] ** 2, 0.0)
        sums["n"] += count
        new_fail = term.any(axis=1) & ~finished
        tally_failures(reasons, info, new_fail)
        failed |= new_fail
        alive &= ~term
        ended = info["reset"] & ~finished
        final_err[ended] = np.where(alive[ended], info["position_error"][ended], np.nan)
        finished |= info["reset"]
    ok = ~failed
    with np.errstate(invalid="ignore", divide="ignore"):
        h = np.sqrt(sums["h2"] / sums["n"])
        v = np.sqrt(sums["v2"] / sums["n"])
    h[sums["n"] == 0] = np.nan
    v[sums["n"] == 0] = np.nan
    return dict(episodes=W, seed=int(seed), success=ok.astype(float), success_rate=float(ok.mean()),
                h_rms=h, v_rms=v, final_error=final_err, failure_reasons=reasons)


def _module_positions(core) -> np.ndarray:
    """(W, 2, 3) the true CoM of the body each module agent is on (docked: the quadcopter's)."""
    wl = core.world
    xq = wl.quad.sim.position
    xm = wl.modules.sim.position.reshape(-1, 2, 3)
    return np.where(wl.docked[:, None, None], xq[:, None, :], xm).reshape(core.W, 2, 3)


__all__ = ["mirror_observation", "mirror_action", "action_signs", "MirroredPolicy", "fly_split_modules"]
