"""One module task: a split module of splitflyer_v0 observes exactly what Bicopter-v0 observes, the
docked view starts with Quadcopter-v0's, policies carry over, and the mirror between the modules."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from _ma_oracle import ma_slots

import splitflyer_env  # noqa: F401
from splitflyer_env import splitflyer_v0
from splitflyer_env.experiments.transfer import (
    MirroredPolicy,
    action_signs,
    fly_split_modules,
    mirror_action,
    mirror_observation,
)
from splitflyer_env.sim import quat_to_rot
from splitflyer_env.task.observation import ObsLayout

ACTION_TYPES = ("motor", "thrust_torque", "residual", "residual_acceleration")
M = np.array([-1.0, 1.0, 1.0])  # the mirror x -> -x, which keeps the propellers (on the body y axis) in place


def _euler_zyx(R):
    return np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(R[2, 0]), np.arctan2(R[1, 0], R[0, 0])


def _bicopter_at(module: str, x: np.ndarray, goal, action_type: str, **kw):
    """Bicopter-v0 holding ``goal``, reset to the true state ``x`` (position, velocity, attitude, spin)."""
    env = gym.make("SplitFlyer/Bicopter-v0", module=module, action_type=action_type, hover_position=tuple(goal),
                   **kw).unwrapped
    roll, pitch, yaw = _euler_zyx(quat_to_rot(x[None, 6:10])[0])
    env.reset(seed=0, options=dict(position=x[0:3], velocity=x[3:6], tilt=(roll, pitch), yaw=yaw, yaw_rate=x[12]))
    return env


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_layouts_match(action_type):
    """The module block of splitflyer_v0 has Bicopter-v0's slots, widths and order; the documented
    table (written out in the oracle) places the multi-agent entries after it."""
    ma = splitflyer_v0.parallel_env(action_type=action_type).core.layout
    bi = gym.make("SplitFlyer/Bicopter-v0", action_type=action_type).unwrapped.core.layout
    S = ma_slots(action_type)
    assert ma.module_size == bi.size == S["module_size"]
    assert ma.names[:len(bi.names)] == bi.names
    for name in bi.names:
        assert ma[name] == bi[name]
    assert ma.size == S["size"]
    for mine, doc in (("reference_acceleration", "a_ref"), ("reference_position", "p_ref"), ("x_axis", "x"),
                      ("mode", "mode"), ("time_to_split", "tts")):
        assert ma[mine] == S[doc]
    req = splitflyer_v0.parallel_env(action_type=action_type, split_on_request=True).core.layout
    assert req.module_size == bi.size and req["split_request"] == ma_slots(action_type, split_request=True)["req"]


@pytest.mark.parametrize("action_type", ["motor", "thrust_torque"])
def test_split_module_observes_what_bicopter_v0_observes(action_type):
    """A start_split module of splitflyer_v0 and a Bicopter-v0 env put in the same state, holding the
    same point under the same physics (the paper model with the Crazyflie ground-effect fit), perfect
    sensors, fed the same actions: the module block equals the Bicopter-v0 observation step by step
    (to the rounding of the start attitude through Euler angles); negative control: one different
    action channel shows."""
    ma = splitflyer_v0.parallel_env(split="start_split", action_type=action_type, sensor_noise=False,
                                    separation=1.0, episode_length=3.0)
    obs, _ = ma.reset(seed=4)
    goal = ma.core.goal[0]
    n = ma.core.layout.module_size
    rng = np.random.default_rng(0)
    for k, agent in enumerate(("bicopter_cw", "bicopter_ccw")):
        x = ma.world.modules.sim.state[k].copy()
        out = {}
        for perturb in (False, True):
            env = splitflyer_v0.parallel_env(split="start_split", action_type=action_type, sensor_noise=False,
                                             separation=1.0, episode_length=3.0)
            o_ma, _ = env.reset(seed=4)
            bi = _bicopter_at(("cw", "ccw")[k], x, goal[k], action_type, sensor_noise=False, physics="report",
                              episode_length=3.0)
            o_bi = bi.core.obs[0].copy()
            if not perturb:
                np.testing.assert_allclose(o_ma[agent][:n], o_bi, atol=1e-6, err_msg="after the reset")
            diffs = []
            for step in range(150):
                a = rng.uniform(-0.2, 0.2, bi.action_space.shape).astype(np.float32)
                b = a.copy()
                if perturb and step == 10:
                    b[0] += 0.3
                acts = {ag: np.zeros(env.action_space(ag).shape, np.float32) for ag in env.agents}
                acts[agent] = a
                o_ma, *_ = env.step(acts)
                o_bi, *_ = bi.step(b)
                diffs.append(np.abs(o_ma[agent][:n] - o_bi).max())
            out[perturb] = max(diffs)
        assert out[False] < 1e-5, (agent, out)
        assert out[True] > 1e-3, (agent, out)  # negative control


def test_docked_view_starts_with_quadcopter_v0s():
    """Docked, an agent's first 6 + 3 n_la + 3 entries (position and velocity errors, look-ahead,
    thrust axis) are Quadcopter-v0's for the same state and reference; its gyro is its own board's,
    not the mean of both (as documented)."""
    opts = dict(position=(0.05, -0.1, 1.1), velocity=(0.1, 0.0, -0.05), tilt=(0.02, -0.03), yaw=0.3, yaw_rate=0.5)
    ma = splitflyer_v0.parallel_env(split="never", action_type="thrust_torque", sensor_noise=False, episode_length=2.0)
    quad = gym.make("SplitFlyer/Quadcopter-v0", action_type="thrust_torque", sensor_noise=False, physics="report",
                    episode_length=2.0).unwrapped
    o_ma, _ = ma.reset(seed=0, options=opts)
    o_q, _ = quad.reset(seed=0, options=opts)
    L = ma.core.layout
    n = L["thrust_axis"].stop
    for k in range(40):
        for a in ma.possible_agents:
            np.testing.assert_allclose(o_ma[a][:n], o_q[:n], atol=1e-9, err_msg=f"step {k} {a}")
        hover = {a: np.zeros(3, np.float32) for a in ma.agents}
        o_ma, *_ = ma.step(hover)
        o_q, *_ = quad.step(np.zeros(4, np.float32))
    # the boards' gyros differ from the quadcopter env's mean of both (module frames)
    assert not np.allclose(o_ma["bicopter_ccw"][L["gyro"]], o_q[L["gyro"]], atol=1e-6)


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_mirror_maps_cw_onto_ccw_exactly(action_type):
    """Bicopter-CCW is the mirror image of Bicopter-CW (x -> -x): from mirrored starts, with mirrored
    actions, the CCW module's mirrored observation equals the CW module's at every step (perfect
    sensors; the simulator, sensors and baseline are mirror-equivariant); negative control: the
    unmirrored actions diverge."""
    kw = dict(action_type=action_type, sensor_noise=False, episode_length=3.0)
    opt = dict(position=(0.1, -0.05, 1.0), velocity=(0.1, 0.2, 0.0), tilt=(0.03, -0.02), yaw=0.4, yaw_rate=33.0)
    res = {}
    for mirrored in (True, False):
        cw = gym.make("SplitFlyer/Bicopter-v0", module="cw", **kw).unwrapped
        ccw = gym.make("SplitFlyer/Bicopter-v0", module="ccw", **kw).unwrapped
        cw.reset(seed=0, options=opt)
        R = np.diag(M) @ quat_to_rot(cw.core.sim.quaternion[:1])[0] @ np.diag(M)
        roll, pitch, yaw = _euler_zyx(R)
        ccw.reset(seed=0, options=dict(position=M * opt["position"], velocity=M * opt["velocity"], tilt=(roll, pitch),
                                       yaw=yaw, yaw_rate=-opt["yaw_rate"]))
        L = cw.core.layout
        rng = np.random.default_rng(1)
        err, raw = 0.0, 0.0
        for _ in range(200):
            a = rng.uniform(-0.3, 0.3, cw.action_space.shape).astype(np.float32)
            o1, *_ = cw.step(a)
            o2, *_ = ccw.step(mirror_action(a, action_type) if mirrored else a)
            err = max(err, float(np.abs(mirror_observation(o2, L, action_type) - o1).max()))
            raw = max(raw, float(np.abs(o2 - o1).max()))
        res[mirrored] = err
        if mirrored:
            np.testing.assert_allclose(M * ccw.core.sim.position[0], cw.core.sim.position[0], atol=1e-9)
            assert raw > 1e-2  # negative control: the CCW module's own observation is not the CW's
    assert res[True] < 1e-6, res
    if action_type != "motor":  # (the mirror keeps the propellers: motor actions map to themselves)
        assert res[False] > 1e-2, res  # negative control: the unmirrored actions


class _Linear:
    """A deterministic, stateful test policy: a fixed linear map of the observation (clipped), which
    counts its resets."""

    def __init__(self, n_obs, n_act):
        self.W = np.random.default_rng(3).normal(scale=0.05, size=(n_act, n_obs))
        self.resets = 0

    def reset(self):
        self.resets += 1

    def __call__(self, obs):
        return np.clip(np.asarray(obs, dtype=float) @ self.W.T, -1, 1).astype(np.float32)


@pytest.mark.parametrize("action_type", ["residual_acceleration", "thrust_torque"])
def test_mirrored_policy_flies_the_ccw_module_as_the_cw_one(action_type):
    """A policy for the CW module flown through MirroredPolicy on the CCW module from the mirrored
    start: the CCW module's mirrored observations equal the CW module's under the policy itself, step
    by step (perfect sensors); reset() reaches the policy; negative control: the policy unmirrored on
    the CCW module does not."""
    kw = dict(action_type=action_type, sensor_noise=False, episode_length=3.0)
    opt = dict(position=(0.1, -0.05, 1.0), velocity=(0.1, 0.2, 0.0), tilt=(0.03, -0.02), yaw=0.4, yaw_rate=33.0)
    cw = gym.make("SplitFlyer/Bicopter-v0", module="cw", **kw).unwrapped
    o1, _ = cw.reset(seed=0, options=opt)
    R = np.diag(M) @ quat_to_rot(cw.core.sim.quaternion[:1])[0] @ np.diag(M)
    roll, pitch, yaw = _euler_zyx(R)
    mopt = dict(position=M * opt["position"], velocity=M * opt["velocity"], tilt=(roll, pitch), yaw=yaw,
                yaw_rate=-opt["yaw_rate"])
    L = cw.core.layout
    policy = _Linear(L.size, cw.action_space.shape[0])
    res = {}
    for mirrored in (True, False):
        ccw = gym.make("SplitFlyer/Bicopter-v0", module="ccw", **kw).unwrapped
        o2, _ = ccw.reset(seed=0, options=mopt)
        cw.reset(seed=0, options=opt)
        o1 = cw.core.obs[0].copy()
        pol = MirroredPolicy(policy, L, action_type) if mirrored else policy
        pol.reset()
        err = 0.0
        for _ in range(150):
            o1, *_ = cw.step(policy(o1))
            o2, *_ = ccw.step(pol(o2))
            err = max(err, float(np.abs(mirror_observation(o2, L, action_type) - o1).max()))
        res[mirrored] = err
    assert res[True] < 1e-6, res
    assert res[False] > 1e-2, res
    assert policy.resets == 2


def test_mirror_is_an_involution_and_names_bad_types():
    L = ObsLayout(2, 3, 3)
    o = np.random.default_rng(0).normal(size=(5, L.size)).astype(np.float32)
    np.testing.assert_array_equal(mirror_observation(mirror_observation(o, L, "residual"), L, "residual"), o)
    assert not np.array_equal(mirror_observation(o, L, "residual"), o)
    a = np.array([0.1, -0.2, 0.3], np.float32)
    np.testing.assert_array_equal(mirror_action(mirror_action(a, "residual_acceleration"), "residual_acceleration"), a)
    with pytest.raises(ValueError, match="no mirror for action_type='bogus'"):
        action_signs("bogus")


class _Recorder:
    """A stateful test policy: records the observations it is given, returns a constant action."""

    def __init__(self, value):
        self.value, self.seen, self.resets = value, [], 0

    def reset(self):
        self.resets += 1

    def __call__(self, obs):
        self.seen.append(np.array(obs))
        return np.full((obs.shape[0], 3), self.value, np.float32)


def test_fly_split_modules_baseline_and_policy():
    """The evaluation flies the baseline docked, then the policy on both modules' Bicopter-v0 blocks
    from the split on (reset once there); action 0 equals the baseline's result bit for bit; the
    mirror hands the CCW module's block mirrored; a policy pushing hard sideways ends episodes out
    of the arena or far off."""
    kw = dict(episodes=4, seed=3, split_time=0.5, episode_length=2.5)
    base = fly_split_modules(None, **kw)
    assert base["success"].shape == (4,) and base["h_rms"].shape == (4, 2)
    zero = _Recorder(0.0)
    same = fly_split_modules(zero, **kw)
    np.testing.assert_array_equal(same["h_rms"], base["h_rms"])
    # one reset at the split; one call a step on both modules' blocks (CW rows, then CCW: a frame stack
    # keeps one row per module), from the first observation after the release (in the 51st of 250 steps)
    assert zero.resets == 1 and len(zero.seen) == 199
    assert zero.seen[0].shape == (8, 26)  # 2 x 4 arenas x the Bicopter-v0 block of residual_acceleration
    rec = _Recorder(0.0)
    mirrored = fly_split_modules(rec, mirror=True, **kw)  # action 0 mirrored is 0: the baseline again
    np.testing.assert_array_equal(mirrored["h_rms"], base["h_rms"])
    L = splitflyer_v0.parallel_env(action_type="residual_acceleration").core.layout
    np.testing.assert_array_equal(rec.seen[0][:4], zero.seen[0][:4])  # CW: as it is
    np.testing.assert_array_equal(rec.seen[0][4:], mirror_observation(zero.seen[0][4:], L, "residual_acceleration"))
    assert not np.array_equal(rec.seen[0][4:], zero.seen[0][4:])
    # handover at the spin: the policy is called from the split on, its actions flown only once spun up
    late = fly_split_modules(_Recorder(0.3), handover="spin", **kw)
    early = fly_split_modules(_Recorder(0.3), **kw)
    assert not np.array_equal(late["h_rms"], early["h_rms"])
    with pytest.raises(ValueError, match="handover must be"):
        fly_split_modules(None, handover="never", **kw)
    push = fly_split_modules(_Recorder(1.0), **kw)
    assert push["success_rate"] < base["success_rate"] or np.nanmean(push["h_rms"]) > 3 * np.nanmean(base["h_rms"])
