"""What the multi-agent task (splitflyer_v0) means, computed independently of its task layer.

Expected values come from the splitflyer_v0 module docstring (agents, action space per mode,
observation table, rewards, episode end, schedules) written out in plain numpy
(``tests/_ma_oracle.py``, ``tests/_task_oracle.py``), from the true state of the bodies
(``env.world.quad.sim.state`` / ``env.world.modules.sim.state``) and the actions sent; never
from the env's own reference, reward, action-map or observation code. Paired runs are used
only to isolate one agent's channel (decentralisation, residual).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _ma_oracle import (
    DT,
    MODULE_ROT,
    attachment_offset,
    kinetic_energy,
    ma_slots,
    midair_reference,
    module_dz,
    module_offset_vec,
    quad_mixer_rows,
)
from _task_oracle import VelocityFilter, assert_covers, lag_command, rewards, rot, wrap

from splitflyer_env import BicopterParams, QuadParams, splitflyer_v0
from splitflyer_env.sensors import SensorParams
from splitflyer_env.world import SplitFlyerWorld

AGENTS = ["bicopter_cw", "bicopter_ccw"]
ACTION_TYPES = ("motor", "thrust_torque", "residual", "residual_acceleration")
QP = QuadParams()
G = QP.gravity
# level start, no spin; "position" would put both start_split modules on one point (see test_collision_*)
STILL = {"velocity": (0.0, 0.0, 0.0), "tilt": (0.0, 0.0), "yaw_rate": 0.0}
LEVEL = {"position": (0.0, 0.0, 1.0), **STILL, "yaw": 0.0}


def make(**kw):
    return splitflyer_v0.parallel_env(**kw)


def body(env, k, r=0):
    """True (p, v, q, omega body) of the body module k of robot r is on."""
    w = env.world
    x = w.quad.sim.state[r] if w.docked[r] else w.modules.sim.state[2 * r + k]
    return x[0:3].copy(), x[3:6].copy(), x[6:10].copy(), x[10:13].copy()


def module_frame(env, k, r=0):
    """True rotation of module k's frame (docked: quad R @ rot_k) and its body rates in it."""
    p, v, q, w = body(env, k, r)
    if env.world.docked[r]:
        return rot(q) @ MODULE_ROT[k], MODULE_ROT[k].T @ w
    return rot(q), w


def motor_state(env, r=0):
    """(2, 2) true motor thrusts of each module (docked: quad motors 2k, 2k+1)."""
    w = env.world
    if w.docked[r]:
        return w.quad.sim.state[r, 13:17].reshape(2, 2).copy()
    return w.modules.sim.state[2 * r:2 * r + 2, 13:15].copy()


def zeros(env):
    return {a: np.zeros(env.action_space(a).shape) for a in env.agents}


def commands(f0, f1):
    """Constant commands the first-order motors followed from f0 to f1 in one period."""
    return lag_command(f0, f1, QP.cw.motor_tau)


# ====================================================================== rewards
REWARD_CASES = [("midair", "motor"), ("midair", "thrust_torque"), ("midair", "residual"), ("start_split", "motor"),
                ("start_split", "thrust_torque"), ("request", "thrust_torque")]


@pytest.mark.parametrize("split, action_type", REWARD_CASES)
def test_reward_terms_from_true_state(split, action_type):
    """Per agent, from the true state of the body its module is on (docked: the quadcopter;
    split: its own module) and its reference at t = k dt (docked: hover_position; after the
    split the documented spread / move; start_split: its own hover point):
    reward_tracking = exp(-|p - p_ref| / tracking_scale), reward_effort = -effort_weight
    mean(clip(a)^2) over the first 2 (motor) or 3 channels (not the request channel),
    reward_tilt = -tilt_weight (1 - z_b . e_3), reward = their sum, position_error = |p - p_ref|.
    Non-default weights, sensor noise on (a reward from the measurement would not match); the
    split happens at split_time exactly (or in the step both agents request it)."""
    weights = {"tracking_scale": 0.35, "effort_weight": 0.2, "tilt_weight": 0.3}
    hp, sep = np.array([0.2, -0.1, 1.1]), 0.6
    kw = {"split": "midair", "split_on_request": True} if split == "request" else {"split": split}
    if split == "midair":
        kw["split_time"] = 0.2
    env = make(action_type=action_type, hover_position=tuple(hp), separation=sep, **weights, **kw)
    env.reset(seed=7)
    dim = env.action_space(AGENTS[0]).shape[0]
    eff = 2 if action_type == "motor" else 3
    amp = 0.05 if action_type == "residual" else 0.1
    t_split = 0.0 if split == "start_split" else None
    rng = np.random.default_rng(3)
    checked = {"docked": 0, "split": 0}
    for k in range(1, 61):
        acts = {}
        for i, a in enumerate(env.agents):
            v = rng.uniform(-amp, amp, dim)
            if k % 3 == 0:
                v[(k + i) % eff] = 1.7 if k % 2 else -1.3  # the effort uses the clipped action
            if split == "request":
                v[-1] = 3.0 if k >= 25 else -2.0  # large request values: not in the effort
            acts[a] = v
        was_docked = bool(env.world.docked[0])
        _, rew, term, _, info = env.step(acts)
        if was_docked and not env.world.docked[0]:
            t_split = (k - 1) * DT  # the split happens at the start of the period
        for i, a in enumerate(AGENTS):
            if a not in info:
                continue
            p, _, q, _ = body(env, i)
            if split == "start_split":
                p_ref = hp + np.array([(-0.5 if i == 0 else 0.5) * sep, 0.0, 0.0])
            else:
                p_ref = midair_reference(k * DT, t_split, i, QP, hp, sep)[0]
            want = rewards(p, q, p_ref, np.clip(acts[a][:eff], -1, 1), np.zeros(eff), **weights)
            for key in ("reward_tracking", "reward_effort", "reward_tilt", "position_error"):
                assert info[a][key] == pytest.approx(want[key], rel=1e-9, abs=1e-12), (key, k, a)
            assert rew[a] == pytest.approx(want["reward"], rel=1e-9, abs=1e-12)
            assert info[a]["mode"] == ("docked" if env.world.docked[0] else "split")
            checked[info[a]["mode"]] += 1
        if not env.agents:
            break
    assert checked["split"] >= 20
    if split != "start_split":
        assert checked["docked"] >= 30
        assert t_split == pytest.approx({"midair": 0.2, "request": 0.24}[split], abs=1e-12)


# ====================================================================== observations
def test_observation_entries_without_noise():
    """Perfect sensors (no noise, no latency), midair split at 0.3 s, through the spread and the
    move (4 s): per agent, the Bicopter-v0 block: 0-2 p - p_ref (docked: the quadcopter's CoM,
    split: its module's); 3-5 v_est - v_ref with v_est the 15 Hz low-pass of mocap differences (0
    at reset; carried over the split, then differencing the module's own CoM); 6-11 the
    look-aheads p_ref(t + 0.25 / 0.5 s) - p_ref(t) of the agent's current reference (docked
    they do not anticipate the split); 12-14 z axis of the module frame; 15-17 own gyro in the
    module frame (a body rate of the last period); 18-19 sin / cos of its own fused yaw (the
    module's x axis heading); 20-22 the previous clipped action; 23-25 the baseline command;
    then the multi-agent entries: 26-28 a_ref; 29-31 p_ref; 32-34 x axis of the module frame
    (the CCW frame is the quad frame turned +90 deg about z: its x axis is the quad's y axis);
    35 mode; 36 time to the split (0 once split)."""
    S = ma_slots("residual")
    hp, sep, ts = np.array([0.1, 0.2, 1.0]), 0.8, 0.3
    env = make(split="midair", split_time=ts, action_type="residual", sensor_noise=False, hover_position=tuple(hp),
               separation=sep, episode_length=5.0)
    obs, _ = env.reset(seed=2)
    assert env.observation_space(AGENTS[0]).shape == (37,)
    rng = np.random.default_rng(1)
    p0 = body(env, 0)[0]
    vf = [VelocityFilter(p0), VelocityFilter(p0)]
    t_split = None
    prev_rates = [module_frame(env, k)[1] for k in range(2)]
    acts = {a: np.zeros(3) for a in AGENTS}
    spun = 0
    for k in range(0, 401):
        if k > 0:
            acts = {a: rng.uniform(-0.04, 0.04, 3) for a in env.agents}
            if k % 7 == 0:
                acts[AGENTS[k % 2]][0] = 1.5  # clipped in the previous-action entries
            pre_p, _, pre_q, _ = body(env, 0)
            was_docked = bool(env.world.docked[0])
            obs, _, term, _, _ = env.step(acts)
            assert not any(term.values()), k
            if was_docked and not env.world.docked[0]:
                t_split = (k - 1) * DT
                for i in range(2):  # the ground station now differences the module's own CoM
                    vf[i].last = pre_p + rot(pre_q) @ module_offset_vec(QP, i)
        t = k * DT
        for i, a in enumerate(AGENTS):
            o = obs[a].astype(float)
            p = body(env, i)[0]
            v = vf[i].update(p) if k > 0 else np.zeros(3)
            ts_i = t_split if t_split is not None and t >= t_split else None
            p_r, v_r, a_r = midair_reference(t, ts_i, i, QP, hp, sep)
            want = np.concatenate([p - p_r, v - v_r] + [midair_reference(t + la, ts_i, i, QP, hp, sep)[0] - p_r
                                                        for la in (0.25, 0.5)])
            np.testing.assert_allclose(o[0:12], want, atol=3e-6, err_msg=f"step {k} {a}")
            np.testing.assert_allclose(o[S["a_ref"]], a_r, atol=3e-6, err_msg=f"step {k} {a}")
            np.testing.assert_allclose(o[S["p_ref"]], p_r, atol=3e-6, err_msg=f"step {k} {a}")
            Rm, w = module_frame(env, i)
            np.testing.assert_allclose(o[S["z"]], Rm[:, 2], atol=2e-6)
            np.testing.assert_allclose(o[S["x"]], Rm[:, 0], atol=2e-6)
            slack = 2 * np.abs(w - prev_rates[i]) + 0.05 * np.linalg.norm(w) + 1e-3
            assert np.all(np.abs(o[S["gyro"]] - w) <= slack), (k, a, o[S["gyro"]], w)
            prev_rates[i] = w
            sy, cy = o[S["yaw"]]
            assert sy ** 2 + cy ** 2 == pytest.approx(1.0, abs=1e-6)
            heading = math.atan2(Rm[1, 0], Rm[0, 0])
            assert abs(wrap(math.atan2(sy, cy) - heading)) < 0.01 + 0.006 * abs(w[2]), (k, a)
            split_now = not env.world.docked[0]
            assert o[S["mode"]][0] == (1.0 if split_now else 0.0)
            assert o[S["tts"]][0] == pytest.approx(0.0 if split_now else max(ts - t, 0.0), abs=1e-6)
            np.testing.assert_array_equal(obs[a][S["act"]], np.clip(acts[a], -1, 1).astype(np.float32))
            spun += abs(w[2]) > 8.7
        if k == 0:
            # the CCW module's x axis is the quadcopter's y axis (the +90 deg turn), docked
            Rq = rot(body(env, 0)[2])
            np.testing.assert_allclose(obs[AGENTS[1]][S["x"]], Rq[:, 1], atol=2e-6)
            np.testing.assert_allclose(obs[AGENTS[0]][S["x"]], Rq[:, 0], atol=2e-6)
    assert t_split == pytest.approx(ts, abs=1e-12)
    assert spun > 100  # the yaw entries were checked on spinning modules too


def test_time_to_split_is_minus_one_when_none_is_scheduled():
    """Observation 30: -1 when no split is scheduled (never; midair on request without a time),
    0 from the first step of start_split (already split)."""
    for kw, want in (({"split": "never"}, -1.0), ({"split": "midair", "split_on_request": True}, -1.0),
                     ({"split": "start_split"}, 0.0), ({"split": "midair", "split_time": 0.05}, None)):
        env = make(action_type="thrust_torque", sensor_noise=False, **kw)
        obs, _ = env.reset(seed=0)
        for k in range(8):
            if k:
                obs, *_ = env.step(zeros(env))
            for a in AGENTS:
                w = max(0.05 - k * DT, 0.0) if want is None else want
                assert obs[a][ma_slots("thrust_torque", split_request=kw.get("split_on_request", False))["tts"]][0] \
                    == pytest.approx(w, abs=1e-6), (kw, k)


def _floor_rollout(seed, steps):
    """Ground schedule, motors off: the quadcopter rests on the floor (true state constant)."""
    env = make(split="ground", action_type="motor")
    obs, _ = env.reset(seed=seed)
    off = {a: -np.ones(2) for a in AGENTS}
    out = []
    for _ in range(steps):
        obs, _, term, _, _ = env.step(off)
        assert not any(term.values())
        p, _, q, w = body(env, 0)
        out.append((np.stack([obs[a].astype(float) for a in AGENTS]), p, rot(q), w))
    return out


def test_observation_noise_matches_sensor_params():
    """Default sensors, the quadcopter at rest on the floor: both agents see the same mocap
    sample (shared feedback); its position noise has std mocap_pos_std, the z axis' horizontal
    components std mocap_att_std; each agent's gyro is its own board's (module frame): noise
    std gyro_std (not averaged over the two boards) about true rates + bias, independent of
    the other board's; across episodes each board's bias has std gyro_bias_std."""
    sp = SensorParams()
    roll = _floor_rollout(0, 400)[50:]
    o = np.array([r[0] for r in roll])  # (n, 2, obs)
    p = np.array([r[1] for r in roll])
    R = np.array([r[2] for r in roll])
    w = np.array([r[3] for r in roll])
    S = ma_slots("motor")  # the ground schedule's env flies motor actions
    np.testing.assert_array_equal(o[:, 0, 0:12], o[:, 1, 0:12])  # one mocap: identical position entries
    np.testing.assert_array_equal(o[:, 0, S["p_ref"]], o[:, 1, S["p_ref"]])
    np.testing.assert_array_equal(o[:, 0, S["z"]], o[:, 1, S["z"]])  # one z axis
    dpos = o[:, 0, S["pos"]] + o[:, 0, S["p_ref"]] - p
    assert np.std(dpos) == pytest.approx(sp.mocap_pos_std, rel=0.12)
    dz = o[:, 0, S["z"]][:, :2] - R[:, :2, 2]
    assert np.std(dz) == pytest.approx(sp.mocap_att_std, rel=0.12)
    assert np.abs(w).max() < 1e-3
    dg = [o[:, k, S["gyro"]] - w @ MODULE_ROT[k] for k in range(2)]
    for k in range(2):
        assert np.std(dg[k] - dg[k].mean(0)) == pytest.approx(sp.gyro_std, rel=0.1)
    c = np.corrcoef((dg[0] - dg[0].mean(0)).ravel(), (dg[1] - dg[1].mean(0)).ravel())[0, 1]
    assert abs(c) < 0.15  # own boards: independent noise
    biases = []
    for seed in range(1, 26):
        r = _floor_rollout(seed, 30)[10:]
        biases.append([np.mean([x[0][k, S["gyro"]] - MODULE_ROT[k].T @ x[3] for x in r], axis=0) for k in range(2)])
    b = np.array(biases)  # (episodes, 2 boards, 3)
    within = sp.gyro_std / math.sqrt(20)
    assert np.std(b) == pytest.approx(math.hypot(sp.gyro_bias_std, within), rel=0.25)
    assert abs(np.corrcoef(b[:, 0].ravel(), b[:, 1].ravel())[0, 1]) < 0.4  # each board its own bias


# ====================================================================== decentralisation
@pytest.mark.parametrize("split, action_type", [("never", "motor"), ("never", "thrust_torque"), ("start_split", "motor"),
                                                ("start_split", "thrust_torque"), ("start_split", "residual")])
def test_observation_holds_nothing_of_the_other_board(split, action_type):
    """An agent's observation depends only on its own board and the shared mocap: perturbing
    the other board (gyro bias, last gyro sample, fused yaw) leaves it bit for bit unchanged
    over 15 steps (noise on); the other agent's observation changes (negative control).
    (Docked residual is left out: there the other board's law moves the shared body.)"""
    dim = 2 if action_type == "motor" else 3
    b = np.array([0.2, -0.15, 0.3])
    for me in (0, 1):
        other = 1 - me
        runs = []
        for perturb in (False, True):
            env = make(split=split, action_type=action_type)
            env.reset(seed=5)
            if perturb:
                w = env.world
                if split == "never":
                    w.quad._bias[0, other] += b
                    w.quad._gyro[0, other] += b
                    w.quad._psi[0, other] += 0.7
                else:
                    w.modules._bias[other, 0] += b
                    w.modules._gyro[other, 0] += b
                    w.modules._psi[other, 0] += 0.7
            rng = np.random.default_rng(1)
            seq = []
            for _ in range(15):
                o, *_ = env.step({a: 0.05 * rng.standard_normal(dim) for a in AGENTS})
                seq.append((o[AGENTS[me]], o[AGENTS[other]]))
            runs.append(seq)
        for (m0, _), (m1, _) in zip(*runs):
            np.testing.assert_array_equal(m0, m1)
        assert max(np.abs(o0 - o1).max() for (_, o0), (_, o1) in zip(*runs)) > 1e-3


@pytest.mark.parametrize("split", ["never", "start_split"])
@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_action_moves_only_own_motors(split, action_type):
    """An agent's action moves only its own module's two motors (docked: quad motors 2k, 2k+1;
    split: its module's), every action type: paired one-step runs from the same state, one
    agent's action changed. Docked residual: the other module's 200 Hz attitude loop sees the
    shared body react within the period, so its motors move a little (< 5 % of the agent's)."""
    dim = 2 if action_type == "motor" else 3
    push = np.array([0.4, -0.3, 0.2])[:dim]
    for me in (0, 1):
        th = []
        for pushed in (False, True):
            env = make(split=split, action_type=action_type, sensor_noise=False)
            env.reset(seed=4, options=LEVEL if split == "never" else STILL)  # level: no motor saturated
            for _ in range(3):
                env.step(zeros(env))
            acts = zeros(env)
            if pushed:
                acts[AGENTS[me]] = push
            env.step(acts)
            th.append(motor_state(env))
        d_own = np.abs(th[1][me] - th[0][me]).max()
        d_other = np.abs(th[1][1 - me] - th[0][1 - me]).max()
        assert d_own > 1e-3, (me, d_own)
        if split == "never" and action_type in ("residual", "residual_acceleration"):
            assert d_other < 0.05 * d_own, (me, d_own, d_other)
        else:
            assert d_other == 0.0, (me, d_other)


# ====================================================================== the acceleration residual
def test_residual_acceleration_zero_is_the_baseline_and_pushes_where_asked():
    """residual_acceleration: action 0 flies the residual type's action 0 (the baseline) bit for
    bit through the mid-air split (the true states of the quadcopter and both modules); a
    constant +-x acceleration residual on both agents moves the robot, docked, and each module,
    split, along +-x relative to that baseline run (the position loop's a_d shifted); a push on
    one module moves only that module."""
    kw = dict(split="midair", split_time=0.5, sensor_noise=False, episode_length=3.0)

    def run(action_type, push=None, who=(0, 1), steps=200):
        env = make(action_type=action_type, **kw)
        env.reset(seed=3)
        out = []
        for _ in range(steps):
            acts = zeros(env)
            if push is not None:
                for i in who:
                    acts[AGENTS[i]] = np.array(push, dtype=np.float32)
            env.step(acts)
            wl = env.world
            out.append(np.concatenate([wl.quad.sim.state[0, :13], wl.modules.sim.state[:, :13].ravel()]))
        return np.array(out), env

    base, env0 = run("residual")
    zero, _ = run("residual_acceleration")
    np.testing.assert_array_equal(zero, base)
    assert not env0.world.docked[0]  # the split was flown
    docked_steps = 50  # before the release at 0.5 s
    xm = lambda r, i: r[:, 13 + 13 * i]  # noqa: E731  module i's x (split)
    for sign in (1.0, -1.0):
        pushed, _ = run("residual_acceleration", push=(0.2 * sign, 0.0, 0.0))
        dq = pushed[docked_steps - 1, 0] - base[docked_steps - 1, 0]
        assert sign * dq > 0.005, (sign, dq)  # docked: the quadcopter drifts along the push
        for i in (0, 1):
            dm = xm(pushed, i)[-1] - xm(base, i)[-1]
            assert sign * dm > 0.02, (sign, i, dm)
    one, _ = run("residual_acceleration", push=(0.0, 0.2, 0.0), who=(1,), steps=250)
    base250, _ = run("residual", steps=250)
    # only after the split can one module move alone; the other's path is unchanged until then
    y = lambda r, i: r[:, 13 + 13 * i + 1]  # noqa: E731
    assert y(one, 1)[-1] - y(base250, 1)[-1] > 0.02
    assert abs(y(one, 0)[-1] - y(base250, 0)[-1]) < 0.5 * (y(one, 1)[-1] - y(base250, 1)[-1])


# ====================================================================== action maps
@pytest.mark.parametrize("split", ["never", "start_split"])
def test_motor_action_map_per_mode(split):
    """motor: command f_h (1 + clip(a)) per motor, f_h the hover thrust per motor of the body
    the module is on (docked m_quad g / 4, split m_module g / 2), saturating at max_thrust;
    recovered from the true motor states through the first-order lag."""
    f_h = QP.mass * G / 4 if split == "never" else QP.cw.mass * G / 2
    env = make(split=split, action_type="motor", sensor_noise=False)
    env.reset(seed=0, options=LEVEL if split == "never" else STILL)
    cases = [((0.3, -0.6), (0.1, 0.25)), ((2.0, -5.0), (1.0, 0.0)), ((0.0, 0.0), (0.0, 0.0)), ((-0.2, 0.7), (-1, -0.4))]
    for a_cw, a_ccw in cases:
        a = np.array([a_cw, a_ccw], dtype=float)
        f0 = motor_state(env)
        env.step({AGENTS[0]: a[0], AGENTS[1]: a[1]})
        c = commands(f0, motor_state(env))
        want = np.minimum(f_h * (1 + np.clip(a, -1, 1)), QP.cw.max_thrust)
        np.testing.assert_allclose(c, want, rtol=1e-7, atol=1e-8)
    assert 2 * f_h > QP.cw.max_thrust  # a = 1 saturated above


def test_split_thrust_torque_is_the_papers_interface():
    """Split thrust_torque: collective T_h (1 + a0), T_h = m_module g, and the inertial torque
    (a1, a2) l fmax / 4 realised on board from the module's own psi (f0 - f1 = 2 tau . e_psi /
    l): the propeller torque l (f0 - f1) x_b, averaged over the heading, is tau. Both modules,
    no spin (psi constant over the period)."""
    l, fmax = QP.arm_length, QP.cw.max_thrust
    T_h = QP.cw.mass * G
    env = make(split="start_split", action_type="thrust_torque", sensor_noise=False)
    acts = {AGENTS[0]: np.array([0.1, 0.6, -0.35]), AGENTS[1]: np.array([-0.05, -0.3, 0.5])}
    torques = {a: [] for a in AGENTS}
    for yaw in np.linspace(-math.pi, math.pi, 12, endpoint=False):
        env.reset(seed=0, options={**STILL, "yaw": yaw})
        f0 = motor_state(env)
        env.step(acts)
        c = commands(f0, motor_state(env))
        for k, a in enumerate(AGENTS):
            assert np.all((c[k] > 0) & (c[k] < fmax))
            assert c[k].sum() == pytest.approx(T_h * (1 + acts[a][0]), rel=1e-7)
            R = rot(body(env, k)[2])
            torques[a].append(l * (c[k, 0] - c[k, 1]) * R[:2, 0])
    for a in AGENTS:
        np.testing.assert_allclose(np.mean(torques[a], axis=0), acts[a][1:] * l * fmax / 4, rtol=3e-3, atol=1e-7)


def test_docked_thrust_torque_keeps_own_mixer_rows():
    """Docked thrust_torque: agent k's command (T_h (1 + a0), a1 l fmax / 2, a2 l fmax / 2, 0)
    (T_h = m_quad g, quad-frame torque) goes through its own two rows of the quadcopter mixer:
    its motors are rows 2k, 2k+1 of A^-1 (T, tau_x, tau_y, 0) (A from the rotor geometry).
    With both agents sending the same command the four motors realise exactly that wrench;
    the torque channel about the other module's arm normal does nothing through this agent."""
    Ainv, A = quad_mixer_rows(QP)
    l, fmax = QP.arm_length, QP.cw.max_thrust
    T_h = QP.mass * G
    env = make(split="never", action_type="thrust_torque", sensor_noise=False)

    def run(a_cw, a_ccw):
        env.reset(seed=0, options=LEVEL)
        f0 = motor_state(env)
        env.step({AGENTS[0]: np.asarray(a_cw, float), AGENTS[1]: np.asarray(a_ccw, float)})
        return commands(f0, motor_state(env)).reshape(4)

    def wrench(a):
        return np.array([T_h * (1 + a[0]), a[1] * l * fmax / 2, a[2] * l * fmax / 2, 0.0])

    a_cw, a_ccw = np.array([-0.1, 0.4, -0.3]), np.array([0.05, -0.5, 0.2])
    c = run(a_cw, a_ccw)
    np.testing.assert_allclose(c[0:2], (Ainv @ wrench(a_cw))[0:2], rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(c[2:4], (Ainv @ wrench(a_ccw))[2:4], rtol=1e-7, atol=1e-10)
    c = run(a_cw, a_cw)
    np.testing.assert_allclose(A @ c, wrench(a_cw), rtol=1e-7, atol=1e-10)
    # the CW module's props lie on the quad y axis: it realises tau_x only; CCW tau_y only
    base = run([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(run([0.0, 0.0, 0.8], [0.0, 0.8, 0.0]), base, rtol=1e-12)
    assert np.abs(run([0.0, 0.8, 0.0], [0.0, 0.0, 0.8]) - base).max() > 1e-3
    np.testing.assert_allclose(base, T_h / 4, rtol=1e-12)  # action 0 holds hover


def test_residual_adds_to_the_observed_baseline():
    """Residual: the last 3 observation entries are the baseline's command in thrust_torque
    units (T / T_h - 1, ...) of the agent's mode, i.e. at a = 0 the next step's collective is
    T_h (1 + base_0); a residual a0 adds residual_scale T_h a0 to the module's collective
    (split: T_h = m_module g; docked: the quad collective T_h = m_quad g, of which a module
    flies its half through its mixer rows). Split: right after the release (the quadcopter
    law on the module's own motors, before spin detection) and in the bicopter law."""
    sc, x = 0.5, 0.6
    checked = set()
    for split, n_pre, options in (("start_split", 1, STILL), ("start_split", 12, STILL), ("start_split", 8, {}), ("never", 3, LEVEL)):
        T_h = QP.cw.mass * G if split == "start_split" else QP.mass * G
        for me in (0, 1):
            out = []
            for a0 in (0.0, x):
                env = make(split=split, action_type="residual", sensor_noise=False, residual_scale=sc)
                obs, _ = env.reset(seed=0, options=options)
                for _ in range(n_pre):
                    obs, *_ = env.step(zeros(env))
                base = obs[AGENTS[me]][ma_slots("residual")["base"]].astype(float)
                modes = tuple(int(sw.mode[0]) for sw in env.core.software)
                f0 = motor_state(env)
                acts = zeros(env)
                acts[AGENTS[me]][0] = a0
                env.step(acts)
                out.append((base, commands(f0, motor_state(env))))
            (base, c0), (_, cx) = out
            collective = c0[me].sum() if split == "start_split" else c0.sum()
            assert collective == pytest.approx(T_h * (1 + base[0]), rel=2e-3), (split, n_pre, me, base, modes)
            share = 1.0 if split == "start_split" else 0.5
            rel = 2e-3 if split == "start_split" else 1e-2  # docked: the module's 200 Hz loop reacts at tick 2
            assert cx[me].sum() - c0[me].sum() == pytest.approx(share * sc * T_h * x, rel=rel), (split, n_pre, me)
            checked.add((split, modes[me]))
    assert ("start_split", 0) in checked and ("start_split", 1) in checked  # quadcopter law and bicopter law
    # (right after a reset the entries are -1, 0, 0: no baseline tick yet; not documented here)


def test_split_on_request_needs_both_agents():
    """split_on_request: the extra last channel > 0 requests the release; the robot splits in
    the step in which both agents request it (one alone, or a request <= 0, does nothing);
    once split the channel is ignored. No split_time: time to the split is -1."""
    env = make(split="midair", split_on_request=True, action_type="thrust_torque", sensor_noise=False)
    assert env.action_space(AGENTS[0]).shape == (4,)
    obs, _ = env.reset(seed=0)
    assert obs[AGENTS[0]][ma_slots(env.core.cfg.action_type)["tts"]][0] == -1.0
    req = lambda cw, ccw: {AGENTS[0]: np.array([0, 0, 0, cw]), AGENTS[1]: np.array([0, 0, 0, ccw])}  # noqa: E731
    for k, (cw, ccw) in enumerate([(1.0, -1.0), (-1.0, 0.7), (0.9, 0.0), (0.0, 0.0), (-0.5, -0.5)]):
        obs, _, _, _, info = env.step(req(cw, ccw))
        assert env.world.docked[0] and info[AGENTS[0]]["mode"] == "docked", k
    env.step(req(0.2, 1e-3))
    assert not env.world.docked[0]
    assert env.world.split_time[0] == pytest.approx(5 * DT, abs=1e-12)
    # once split: requesting or not changes nothing
    runs = []
    for r in (-1.0, 1.0):
        env2 = make(split="midair", split_on_request=True, action_type="thrust_torque", sensor_noise=False)
        env2.reset(seed=0)
        env2.step(req(1.0, 1.0))
        seq = []
        for _ in range(5):
            o, *_ = env2.step(req(r, r))
            seq.append(np.concatenate([o[a][:-4] for a in AGENTS]))  # all but the previous action
        runs.append(np.array(seq))
    np.testing.assert_array_equal(runs[0], runs[1])


# ====================================================================== episode end
def test_docked_crash_ends_both_agents_together():
    """Docked, motors off from 0.3 m: the body hits the floor faster than 1 m/s; both agents
    terminate in the same step (crashed, not truncated) and leave env.agents."""
    env = make(split="never", action_type="motor", sensor_noise=False)
    env.reset(seed=0, options={**LEVEL, "position": (0.0, 0.0, 0.35)})
    for k in range(1, 60):
        _, _, term, trunc, info = env.step({a: -np.ones(2) for a in env.agents})
        steps = k
        if any(term.values()):
            break
    assert term == {a: True for a in AGENTS} and not any(trunc.values())
    assert all(info[a]["crashed"] for a in AGENTS) and env.agents == []
    assert 15 < steps < 40  # about sqrt(2 x 0.3 / g) = 0.25 s


def test_split_module_crash_partner_flies_on():
    """Split: a module that crashes terminates alone and leaves the simulation (its body is
    frozen); its partner keeps flying, stays in env.agents and keeps getting rewards, until
    its own end (here truncation at the time limit)."""
    env = make(split="start_split", action_type="motor", sensor_noise=False, max_episode_steps=120)
    env.reset(seed=1, options=STILL)
    ended = None
    for k in range(1, 121):
        acts = {a: (-np.ones(2) if a == AGENTS[0] else np.zeros(2)) for a in env.agents}
        _, rew, term, trunc, info = env.step(acts)
        if AGENTS[0] in term and term[AGENTS[0]]:
            ended = k
            assert info[AGENTS[0]]["crashed"] and not term[AGENTS[1]]
            frozen = env.world.modules.sim.state[0].copy()
        if ended is not None and k > ended:
            assert env.agents == ([AGENTS[1]] if k < 120 else []) and set(rew) == {AGENTS[1]}
            np.testing.assert_array_equal(env.world.modules.sim.state[0], frozen)
    assert ended is not None and trunc[AGENTS[1]] and not term[AGENTS[1]] and k == 120
    assert list(env.world.module_alive[0]) == [False, True]


@pytest.mark.parametrize("what", ["arena_x", "arena_y", "arena_z", "flip", "nonfinite"])
def test_split_flags_end_only_that_module(what):
    """Split: leaving the arena (|x| > half_x, |y| > half_y, z > height; custom (1.0, 0.8, 2.0)),
    tilting past max_tilt (0.6 rad) or going non-finite terminates that module's agent only,
    with that flag, judged on its true state; a body just inside does not end."""
    for k_bad in (0, 1):
        for inside in (False, True):
            env = make(split="start_split", action_type="motor", sensor_noise=False, arena=(1.0, 0.8, 2.0),
                       max_tilt=0.6)
            env.reset(seed=2, options=STILL)
            x = env.world.modules.sim.state[k_bad]
            d = -0.02 if inside else 0.02
            if what == "arena_x":
                x[0] = -(1.0 + d)
            elif what == "arena_y":
                x[1] = 0.8 + d
            elif what == "arena_z":
                x[2] = 2.0 + d
            elif what == "flip":
                tilt = 0.6 + 3 * d
                x[6:10] = [math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0]
                x[10:13] = 0.0
            elif not inside:
                env.world.modules.sim.external_torque[k_bad] = (1e308, 1e308, 0.0)
            _, rew, term, trunc, info = env.step(zeros(env))
            a = AGENTS[k_bad]
            p, _, q, _ = body(env, k_bad)
            flag = {"arena_x": "out_of_arena", "arena_y": "out_of_arena", "arena_z": "out_of_arena",
                    "flip": "flipped", "nonfinite": "nonfinite"}[what]
            if what.startswith("arena"):
                assert (abs(p[0]) > 1.0 or abs(p[1]) > 0.8 or p[2] > 2.0) == (not inside)
            if what == "flip":
                assert (rot(q)[2, 2] < math.cos(0.6)) == (not inside)
            assert term[a] == (not inside) and info[a][flag] == (not inside), (what, k_bad, inside)
            assert not term[AGENTS[1 - k_bad]] and not any(trunc.values())
            assert math.isfinite(rew[a])
            assert (a in env.agents) == inside


def test_docked_nonfinite_and_arena_end_both():
    """Docked: a non-finite body state or leaving the arena ends both agents together."""
    for what in ("nonfinite", "arena"):
        env = make(split="never", action_type="motor", sensor_noise=False)
        env.reset(seed=0, options=LEVEL)
        if what == "nonfinite":
            env.world.quad.sim.external_torque[0] = (1e308, 1e308, 0.0)
        else:
            env.world.quad.sim.state[0, 1] = 1.6  # default arena half-y 1.5 m
        obs, rew, term, _, info = env.step(zeros(env))
        flag = "nonfinite" if what == "nonfinite" else "out_of_arena"
        assert all(term.values()) and all(info[a][flag] for a in AGENTS) and env.agents == []
        assert all(math.isfinite(r) for r in rew.values()) and all(np.all(np.isfinite(o)) for o in obs.values())


@pytest.mark.parametrize("axis", ["horizontal", "vertical"])
def test_collision_of_the_two_modules(axis):
    """Split modules are upright cylinders of radius l + R_prop (87.5 mm) and half-height 15 mm:
    they collide when their axes are closer than 2 (l + R_prop) horizontally and 30 mm
    vertically. A collision ends both agents (flag collision); 2 mm apart, nothing ends."""
    r_cyl = QP.cw.arm_length + QP.cw.prop_radius
    assert r_cyl == pytest.approx(0.0875)
    for gap in (-0.002, 0.002):
        env = make(split="start_split", action_type="motor", sensor_noise=False)
        env.reset(seed=3, options=STILL)
        x = env.world.modules.sim.state
        x[:, 3:6] = 0.0
        x[:, 10:12] = 0.0
        x[0, 0:3] = (0.0, 0.0, 1.0)
        x[1, 0:3] = (2 * r_cyl + gap, 0.0, 1.0) if axis == "horizontal" else (0.03, 0.0, 1.0 + 0.03 + gap)
        _, _, term, _, info = env.step(zeros(env))
        hit = gap < 0
        assert all(term[a] == hit and info[a]["collision"] == hit for a in AGENTS), (axis, gap)


def test_collision_between_docked_robots():
    """Two docked robots of one arena collide when their bodies overlap (the docked body's
    cylinder is half_height + module_offset / 2 tall each side): both robots' agents end."""
    r_cyl = QP.cw.arm_length + QP.cw.prop_radius
    for gap in (-0.002, 0.002):
        env = make(split="never", action_type="motor", sensor_noise=False, num_robots=2)
        env.reset(seed=0)
        x = env.world.quad.sim.state
        x[:, 3:6] = 0.0
        x[:, 10:13] = 0.0
        x[0, 0:3] = (0.0, 0.0, 1.0)
        x[1, 0:3] = (0.0, 2 * r_cyl + gap, 1.2)
        _, _, term, _, info = env.step(zeros(env))
        assert not any(term.values())  # 0.2 m apart vertically: no overlap
        x[1, 2] = x[0, 2] + 2 * (0.015 + QP.module_offset / 2) - 0.004
        x[1, 0:2] = x[0, 0:2] + (0.0, 2 * r_cyl + gap)
        _, _, term, _, info = env.step(zeros(env))
        assert all(term[a] == (gap < 0) and info[a]["collision"] == (gap < 0) for a in term), gap


@pytest.mark.parametrize("split", ["never", "start_split", "midair"])
def test_truncation_at_max_episode_steps_only(split):
    """Truncated exactly at max_episode_steps (both agents), never terminated by it."""
    env = make(split=split, action_type="residual", max_episode_steps=37, split_time=0.2) if split == "midair" else \
        make(split=split, action_type="residual", max_episode_steps=37)
    env.reset(seed=0)
    for k in range(1, 38):
        _, _, term, trunc, info = env.step(zeros(env))
        assert not any(term.values())
        assert all(v == (k == 37) for v in trunc.values()) and len(trunc) == 2, k
    assert env.agents == [] and info[AGENTS[0]]["time"] == pytest.approx(0.37)


# ====================================================================== the split
@pytest.mark.parametrize("qp", [QP, QuadParams(ccw=BicopterParams.ccw(mass=0.031))], ids=["nominal", "unequal"])
def test_split_conserves_energy_and_places_the_attachment(qp):
    """The split (world level, a spinning, tumbling, moving quadcopter): modules + attachment
    have the quadcopter's kinetic energy (translation + rotation) and potential energy (their
    CoM is the quad's); the attachment starts at its point of the body with its rigid-body
    velocity (with unequal modules the attachment is off the CoM). Negative control: without the
    attachment the energy balance fails."""
    w = SplitFlyerWorld(qp, 1)
    w.reset_docked([0], position=(0.1, -0.2, 1.0), velocity=(0.3, -0.2, 0.1), body_rates=(1.5, -2.0, 6.0),
                   quaternion=(0.9, 0.2, -0.3, 0.25), thrusts=(qp.weight / 4,) * 4)
    xq = w.quad.sim.state[0].copy()
    Rq = rot(xq[6:10])
    E_q = kinetic_energy(qp.mass, xq[3:6], qp.inertia_matrix, xq[10:13])
    w.split([0])
    xm = w.modules.sim.state
    E_m = sum(kinetic_energy(m.mass, xm[k, 3:6], m.inertia_matrix, xm[k, 10:13]) for k, m in enumerate((qp.cw, qp.ccw)))
    r_a = attachment_offset(qp)
    pa, va = Rq @ r_a + xq[0:3], xq[3:6] + Rq @ np.cross(xq[10:13], r_a)
    np.testing.assert_allclose(w.attachment_position[0], pa, atol=1e-12)
    np.testing.assert_allclose(w.attachment_velocity[0], va, atol=1e-12)
    E_a = 0.5 * qp.attachment_mass * float(va @ va)
    assert E_m + E_a == pytest.approx(E_q, rel=1e-12)
    assert abs(E_m - E_q) > 1e-6 * E_q  # negative control
    if qp is not QP:
        assert np.linalg.norm(r_a) > 1e-3
    com = (qp.cw.mass * xm[0, 0:3] + qp.ccw.mass * xm[1, 0:3] + qp.attachment_mass * pa) / qp.mass
    np.testing.assert_allclose(com, xq[0:3], atol=1e-12)
    for k in range(2):  # each module sits at its own offset with the quad's attitude (its frame)
        np.testing.assert_allclose(xm[k, 0:3], xq[0:3] + Rq @ module_offset_vec(qp, k), atol=1e-12)
        np.testing.assert_allclose(rot(xm[k, 6:10]), Rq @ MODULE_ROT[k], atol=1e-12)


def test_attachment_falls_freely_and_rests_on_the_floor():
    """After a mid-air split at split_time (0.35 s, exactly) the attachment falls with g from
    its point of the body: p(t) = p0 + v0 t - g t^2 / 2 e_3 at every control tick, until it is
    on the floor, where it rests (z = 0, v = 0)."""
    env = make(split="midair", split_time=0.35, action_type="motor", sensor_noise=False)
    env.reset(seed=0, options={**LEVEL, "velocity": (0.3, -0.2, 0.4), "yaw_rate": 2.0})
    for _ in range(35):
        env.step(zeros(env))
        assert env.world.docked[0]
    p, v, q, w = body(env, 0)
    r_a = attachment_offset(QP)
    R = rot(q)
    p0, v0 = p + R @ r_a, v + R @ np.cross(w, r_a)
    landed_at = None
    for n in range(1, 90):
        env.step(zeros(env))
        if n == 1:
            assert not env.world.docked[0] and env.world.split_time[0] == pytest.approx(0.35, abs=1e-12)
        t = n * DT
        z = p0[2] + v0[2] * t - 0.5 * G * t * t
        pa, va = env.world.attachment_position[0], env.world.attachment_velocity[0]
        if landed_at is None and z > 0:
            np.testing.assert_allclose(pa, [p0[0] + v0[0] * t, p0[1] + v0[1] * t, z], atol=1e-9)
            np.testing.assert_allclose(va, [v0[0], v0[1], v0[2] - G * t], atol=1e-9)
        else:
            if landed_at is None:
                landed_at = n
                rest = pa.copy()
            assert pa[2] == 0.0 and np.all(va == 0.0)
            np.testing.assert_array_equal(pa, rest)
            np.testing.assert_allclose(rest[:2], p0[:2] + v0[:2] * landed_at * DT, atol=1e-9)
    t_fall = (v0[2] + math.sqrt(v0[2] ** 2 + 2 * G * p0[2])) / G
    assert landed_at == math.ceil(t_fall / DT - 1e-9)


def test_boards_carry_over_the_split():
    """Each board keeps its fused yaw and its gyro bias, the bias re-expressed in its module's
    frame (CCW: b_mod = rot_z(+90)^T b_quad), and the agent's gyro entries stay rates + the
    same bias across a mid-air split (perfect sensors, an injected bias)."""
    w = SplitFlyerWorld(QP, 1, sensors=SensorParams(), quad_rng=np.random.default_rng(0),
                        module_rng=np.random.default_rng(1))
    w.reset_docked([0], position=(0.0, 0.0, 1.0), body_rates=(0.0, 0.0, 3.0), thrusts=(QP.weight / 4,) * 4)
    for _ in range(5):
        w.step_motors(np.full((1, 2, 2), QP.weight / 4))
    bias, psi = w.quad._bias[0].copy(), w.quad._psi[0].copy()
    w.split([0])
    for k in range(2):
        np.testing.assert_allclose(w.modules._bias[k, 0], MODULE_ROT[k].T @ bias[k], atol=1e-15)
        assert w.modules._psi[k, 0] == psi[k]
    assert abs(psi[1] - psi[0] - math.pi / 2) < 0.05  # CCW board: its own module's heading
    # through the env's observation
    env = make(split="midair", split_time=0.1, action_type="motor", sensor_noise=False)
    env.reset(seed=0, options=LEVEL)
    b = np.array([[0.05, -0.08, 0.03], [-0.06, 0.02, 0.07]])
    env.world.quad._bias[0] = b
    prev = [None, None]
    G = ma_slots("motor")["gyro"]
    for k in range(1, 31):
        obs, *_ = env.step(zeros(env))
        for i, a in enumerate(AGENTS):
            _, wm = module_frame(env, i)
            if k >= 2:  # the sample is 5 ms old: within the period's change of the rates
                slack = np.abs(wm - prev[i]) + 1e-3
                assert np.all(np.abs(obs[a][G] - (wm + MODULE_ROT[i].T @ b[i])) <= slack), (k, a)
            prev[i] = wm
    assert not env.world.docked[0]


def test_ground_schedule_places_modules_on_spinning_platforms():
    """Ground schedule: the robot rests on the floor (motors off here); at 15 s it splits on the
    floor and each module is put on its own launch platform, on the floor, `separation` apart
    along x (CW at -x) on either side of hover_position, keeping its heading; the platforms
    spin them up to 10 rad/s in their own direction and hold them while the motors are off."""
    hp, sep = (0.2, -0.3, 1.0), 0.7
    env = make(split="ground", action_type="motor", sensor_noise=False, hover_position=hp, separation=sep)
    env.reset(seed=0, options={"yaw": 0.7})
    off = {a: -np.ones(2) for a in AGENTS}
    for k in range(1, 1502):
        was_docked = bool(env.world.docked[0])
        obs, _, term, _, _ = env.step(off)
        assert not any(term.values())
        split_step = k
        if was_docked and not env.world.docked[0]:
            break
    assert split_step == 1501 and env.world.split_time[0] == pytest.approx(15.0, abs=1e-9)
    x = env.world.modules.sim.state
    z_rest = -BicopterParams.cw().feet[:, 2].min()
    np.testing.assert_allclose(x[:, 2], z_rest, atol=1e-4)
    np.testing.assert_allclose(x[1, 0] - x[0, 0], sep, atol=1e-9)
    np.testing.assert_allclose(0.5 * (x[0, 0:2] + x[1, 0:2]), hp[:2], atol=1e-9)
    for i in range(2):
        R = rot(x[i, 6:10])
        assert abs(wrap(math.atan2(R[1, 0], R[0, 0]) - (0.7 + i * math.pi / 2))) < 0.01
        np.testing.assert_allclose(R[:, 2], [0, 0, 1], atol=1e-9)
        np.testing.assert_allclose(obs[AGENTS[i]][ma_slots("motor")["p_ref"]][0:2], x[i, 0:2], atol=1e-6)  # the reference starts there
    for _ in range(80):
        env.step(off)
    x = env.world.modules.sim.state
    np.testing.assert_allclose(x[:, 12], [10.0, -10.0], atol=1e-6)
    np.testing.assert_allclose(x[:, 2], z_rest, atol=1e-4)


# ====================================================================== domain randomisation
DOC = {"mass": (0.9, 1.1), "torque_coeff": (0.8, 1.2), "drag": (0.7, 1.3), "motor_tau": (0.6, 1.5),
       "max_thrust": (0.9, 1.1), "mocap_latency": (0.0, 0.03), "sensor_noise": (0.5, 2.0), "wind_speed": (0.0, 0.5),
       "gust_std": (0.0, 0.3), "relaxed_spin": (0.85, 1.1)}


def _spin(c, m, g, dh, l):
    return c * m * g / (2 * dh * l * l)  # Omega_z* = c m g / (2 D_h l^2)


def test_randomised_quantities_per_robot_on_every_body():
    """domain_randomization=True, 2 robots x 15 seeds: per robot one draw, the same on both
    module bodies and on the quadcopter body (mass = module masses + attachment, same c, D_h,
    D_v, motor tau, thrust limit; quad inertia = the modules' by the parallel-axis theorem);
    each scale within its documented range and covering most of it (D_h through the
    relaxed-hover spin it is derived from), latency and noise scale on both rigs' boards,
    constant wind horizontal on every body of the robot; robots draw independently."""
    from splitflyer_env.dynamics import WP_C, WP_DH, WP_DV, WP_FMAX, WP_I, WP_MASS, WP_TAU
    from splitflyer_env.sensors import SP_BIAS_STD, SP_DELAY, SP_GYRO_STD, SP_POS_STD

    env = make(split="never", num_robots=2, domain_randomization=True)
    sp0 = SensorParams()
    m0 = BicopterParams.cw()
    d = {k: [] for k in ("mass", "torque_coeff", "drag", "motor_tau", "max_thrust", "relaxed_spin", "mocap_latency",
                         "sensor_noise", "wind_speed", "gust_std")}
    robot_mass = []
    for seed in range(15):
        env.reset(seed=seed)
        w = env.world
        for r in range(2):
            wq = w.quad.sim.world_params[r]
            wm = w.modules.sim.world_params[2 * r:2 * r + 2]
            np.testing.assert_array_equal(wm[0, :6], wm[1, :6])  # one draw per robot, both modules
            mm = wm[0]
            assert wq[WP_MASS] == pytest.approx(2 * mm[WP_MASS] + QP.attachment_mass, rel=1e-12)
            for i in (WP_C, WP_DH, WP_DV, WP_TAU, WP_FMAX):
                assert wq[i] == pytest.approx(mm[i], rel=1e-12)
            # the quad inertia from the module bodies (parallel axes, module_offset / 2 about the middle)
            ms, h = mm[WP_MASS], 0.5 * QP.module_offset
            com = (ms * h - ms * h) / wq[WP_MASS]
            I = np.zeros((3, 3))
            for k in range(2):
                Ik = wm[k, WP_I:WP_I + 9].reshape(3, 3)
                rk = np.array([0, 0, (h if k == 0 else -h) - com])
                I += MODULE_ROT[k] @ Ik @ MODULE_ROT[k].T + ms * (rk @ rk * np.eye(3) - np.outer(rk, rk))
            ra = np.array([0, 0, -com])
            I += QP.attachment_mass * (ra @ ra * np.eye(3) - np.outer(ra, ra))
            np.testing.assert_allclose(wq[WP_I:WP_I + 9].reshape(3, 3), I, rtol=1e-9, atol=1e-15)
            d["mass"].append(mm[WP_MASS] / m0.mass)
            d["torque_coeff"].append(mm[WP_C] / m0.torque_coeff)
            d["drag"].append(mm[WP_DV] / m0.drag_v)
            d["motor_tau"].append(mm[WP_TAU] / m0.motor_tau)
            d["max_thrust"].append(mm[WP_FMAX] / m0.max_thrust)
            d["relaxed_spin"].append(_spin(mm[WP_C], mm[WP_MASS], G, mm[WP_DH], m0.arm_length)
                                     / _spin(m0.torque_coeff, m0.mass, G, m0.drag_h, m0.arm_length))
            rows = [w.quad._sp[r], w.modules._sp[2 * r], w.modules._sp[2 * r + 1]]
            for row in rows[1:]:
                np.testing.assert_array_equal(row, rows[0])  # the boards keep their sensors after a split
            k_noise = rows[0][SP_POS_STD] / sp0.mocap_pos_std
            assert rows[0][SP_GYRO_STD] == pytest.approx(k_noise * sp0.gyro_std, rel=1e-12)
            assert rows[0][SP_BIAS_STD] == pytest.approx(k_noise * sp0.gyro_bias_std, rel=1e-12)
            d["sensor_noise"].append(k_noise)
            d["mocap_latency"].append(rows[0][SP_DELAY] * DT)  # whole mocap samples
            wind = w.quad.sim.wind[r]
            assert wind[2] == 0.0
            np.testing.assert_array_equal(w.modules.sim.wind[2 * r:2 * r + 2], [wind, wind])
            d["wind_speed"].append(math.hypot(wind[0], wind[1]))
            d["gust_std"].append(env.core.weather.gust_std[r])
            robot_mass.append(mm[WP_MASS])
    for name, (lo, hi) in DOC.items():
        if name == "mocap_latency":
            assert set(np.round(np.array(d[name]) / DT).astype(int)) <= {0, 1, 2, 3}
            assert len(set(np.round(np.array(d[name]) / DT).astype(int))) >= 3
            continue
        assert_covers(d[name], lo, hi, name)
    rm = np.array(robot_mass).reshape(15, 2)
    assert np.all(rm[:, 0] != rm[:, 1])  # robots draw independently
    assert abs(np.corrcoef(d["relaxed_spin"], d["drag"])[0, 1]) < 0.6


def test_wind_and_gusts_act_on_the_simulated_bodies():
    """Wind input = constant wind + gusts on the body being simulated (docked: the quadcopter;
    after the split: both modules, the same wind): it changes every step with gusts and
    pushes the bodies downwind (against the same seed without wind)."""
    dr = {"mass": (1, 1), "inertia": (1, 1), "torque_coeff": (1, 1), "drag": (1, 1), "motor_tau": (1, 1),
          "max_thrust": (1, 1), "relaxed_spin": (1, 1), "mocap_latency": (0.01, 0.01), "sensor_noise": (1, 1),
          "gust_std": (0.2, 0.2)}
    env = make(split="midair", split_time=0.2, action_type="motor", sensor_noise=False, domain_randomization=dr)
    env.reset(seed=3, options=LEVEL)
    w = env.world
    winds = []
    for _ in range(40):
        env.step(zeros(env))
        wind = (w.quad.sim.wind[0] if w.docked[0] else w.modules.sim.wind[0]).copy()
        if not w.docked[0]:
            np.testing.assert_array_equal(w.modules.sim.wind[1], wind)
        winds.append(wind)
    winds = np.array(winds)
    assert np.all(np.abs(np.diff(winds, axis=0)).max(axis=1) > 0)  # gusts move every step, before and after
    # downwind push: the same seed with wind 0.5 m/s vs none (identical draws otherwise)
    vel = {}
    for speed in (0.0, 0.5):
        env = make(split="midair", split_time=0.2, action_type="motor", sensor_noise=False,
                   domain_randomization={**dr, "gust_std": (0.0, 0.0), "wind_speed": (speed, speed)})
        env.reset(seed=3, options=LEVEL)
        wind = env.world.quad.sim.wind[0].copy()
        out = []
        for k in range(1, 51):
            env.step(zeros(env))
            if k in (20, 50):
                out.append(env.world.quad.sim.state[0, 3:5].copy() if k == 20 else
                           env.world.modules.sim.state[:, 3:5].mean(0).copy())
        vel[speed] = (out, wind)
    (v0, _), (v1, wind) = vel[0.0], vel[0.5]
    for a, b in zip(v0, v1):
        dv = b - a
        assert dv @ wind[:2] / (np.linalg.norm(dv) * np.linalg.norm(wind[:2])) > 0.9 and np.linalg.norm(dv) > 1e-3


# ====================================================================== swarms
def test_swarm_names_spacing_and_independence():
    """num_robots=3: agents bicopter_cw_k, bicopter_ccw_k; robot k hovers at hover_position +
    (k - 1) robot_spacing e_y (the reference in the observation); each robot is independent:
    cutting robot 0's motors (it falls and crashes) leaves robots 1, 2 bit for bit as they were."""
    K, spacing, hp = 3, 0.6, np.array([0.1, 0.0, 1.2])
    names = [f"bicopter_{m}_{k}" for k in range(K) for m in ("cw", "ccw")]
    runs = []
    for cut in (False, True):
        env = make(split="midair", split_time=0.3, num_robots=K, robot_spacing=spacing, hover_position=tuple(hp),
                   action_type="motor")
        obs, _ = env.reset(seed=9)
        assert env.possible_agents == names and sorted(obs) == sorted(names)
        for k in range(K):
            for m in ("cw", "ccw"):
                np.testing.assert_allclose(obs[f"bicopter_{m}_{k}"][ma_slots(env.core.cfg.action_type)["p_ref"]], hp + [0, (k - 1) * spacing, 0], atol=1e-6)
        seq = []
        for _ in range(90):  # robot 0 falls 1.2 m and crashes at ~0.6 s
            acts = {a: (-np.ones(2) if (cut and a.endswith("_0")) else np.zeros(2)) for a in env.agents}
            obs, rew, term, _, _ = env.step(acts)
            seq.append({a: obs[a] for a in names[2:]})
        ended = [a for a in names if a not in env.agents]
        runs.append((seq, ended))
    assert runs[0][1] == [] and set(runs[1][1]) == {"bicopter_cw_0", "bicopter_ccw_0"}
    for s0, s1 in zip(runs[0][0], runs[1][0]):
        for a in names[2:]:
            np.testing.assert_array_equal(s0[a], s1[a])
    # after the split each robot's modules go to their own points (robot offset included)
    env = make(split="start_split", num_robots=K, robot_spacing=spacing, hover_position=tuple(hp), separation=0.5)
    obs, _ = env.reset(seed=0)
    for k in range(K):
        for i, m in enumerate(("cw", "ccw")):
            want = hp + [(-0.25 if i == 0 else 0.25), (k - 1) * spacing, 0]
            np.testing.assert_allclose(obs[f"bicopter_{m}_{k}"][ma_slots(env.core.cfg.action_type)["p_ref"]], want, atol=1e-6)


def test_oracle_self_checks():
    """The oracle's conventions: module heights match the docked CoM, min-jerk ends, mixer."""
    assert QP.cw.mass * module_dz(QP, 0) + QP.ccw.mass * module_dz(QP, 1) == pytest.approx(
        -QP.attachment_mass * attachment_offset(QP)[2], abs=1e-15)
    Ainv, A = quad_mixer_rows(QP)
    np.testing.assert_allclose(Ainv @ [QP.weight, 0, 0, 0], QP.weight / 4)
    p, v, a = midair_reference(0.3 + 3.0, 0.3, 1, QP, [0, 0, 1], 1.0)
    np.testing.assert_allclose(p, [0.5, 0, 1]) and np.testing.assert_allclose(v, 0, atol=1e-12)
    p, _, _ = midair_reference(0.3 + 1.0, 0.3, 0, QP, [0, 0, 1], 1.0)
    np.testing.assert_allclose(p, [0, 0, 1 + module_dz(QP, 0) + 0.1])
