"""What the single-agent tasks mean, computed independently of the task layer.

Every expected value here comes from the env docstrings (Action Space, Observation Space,
Rewards, Starting State, Episode End, Arguments; ``DomainRandomization``) written out in plain
numpy (``tests/_task_oracle.py``), from the true state (``env.unwrapped.state``), the reference
built from ``splitflyer_env.trajectories`` at the documented time, and the actions sent -- never
from the env's own reference, reward or observation code, and never by comparing two runs of
the same code path (the one paired run below isolates one residual channel).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from _task_oracle import (
    DT,
    Reference,
    VelocityFilter,
    allocation,
    assert_covers,
    euler_zyx,
    floor_height,
    hover_action,
    lag_command,
    lowest_foot,
    motor_thrust,
    rewards,
    rot,
    thrust_torque_scale,
    wrap,
)

import splitflyer_env  # noqa: F401  (registers the ids)
from splitflyer_env import BicopterParams, QuadParams
from splitflyer_env.sensors import SensorParams

BI, QUAD = "SplitFlyer/Bicopter-v0", "SplitFlyer/Quadcopter-v0"
VEHICLES = {"cw": (BI, {"module": "cw"}), "ccw": (BI, {"module": "ccw"}), "quad": (QUAD, {})}
ACTION_TYPES = ("motor", "thrust_torque", "residual", "residual_acceleration")
RESIDUALS = ("residual", "residual_acceleration")  # the env runs the baseline
# one track reference per vehicle: endless loop, random (per-episode draw), phased paper flight
TRACK = {"cw": "circle_loop", "ccw": "random", "quad": "ellipse"}
LEVEL = {"position": (0.0, 0.0, 1.0), "velocity": (0.0, 0.0, 0.0), "tilt": (0.0, 0.0), "yaw": 0.0, "yaw_rate": 0.0}


def _make(vehicle, **kw):
    env_id, base = VEHICLES[vehicle]
    return gym.make(env_id, **base, **kw)


def _nominal(vehicle):
    return QuadParams() if vehicle == "quad" else BicopterParams.cw() if vehicle == "cw" else BicopterParams.ccw()


def _task_kwargs(vehicle, task):
    if task == "hover":
        return {"task": "hover", "hover_position": (0.2, -0.3, 1.2)}
    return {"task": "track", "trajectory": TRACK[vehicle]}


def _reference(vehicle, task, seed):
    kw = _task_kwargs(vehicle, task)
    return Reference(task, _nominal(vehicle), hover_position=kw.get("hover_position", (0, 0, 1)),
                     trajectory=kw.get("trajectory"), seed=seed)


def _n_motors(vehicle):
    return 4 if vehicle == "quad" else 2


# ====================================================================== rewards
@pytest.mark.parametrize("vehicle", list(VEHICLES))
@pytest.mark.parametrize("action_type", ACTION_TYPES)
@pytest.mark.parametrize("task", ["hover", "track"])
def test_reward_terms_recomputed_from_true_state(vehicle, action_type, task):
    """Rewards (docstring "Rewards") from the true state after the step, the reference at
    t = k dt and the clipped action:

    reward_tracking = exp(-|p - p_ref(t)| / tracking_scale); reward_effort = -effort_weight *
    mean((clip(a) - a_hover)^2) with a_hover the action whose mapped thrust equals the weight
    (residual: 0); reward_tilt = -tilt_weight (1 - z_b . e_3); reward = their sum;
    position_error = |p - p_ref(t)|. Non-default weights (hover) catch hard-coded constants;
    sensor noise and latency are on, so a reward read from the measurement would not match.
    """
    weights = ({"tracking_scale": 0.35, "effort_weight": 0.2, "tilt_weight": 0.3} if task == "hover"
               else {"tracking_scale": 0.2, "effort_weight": 0.05, "tilt_weight": 0.1})  # the documented defaults
    seed = 11
    env = _make(vehicle, action_type=action_type, **_task_kwargs(vehicle, task), **(weights if task == "hover" else {}))
    u = env.unwrapped
    ref = _reference(vehicle, task, seed)
    a_hov = hover_action(u.params, vehicle == "quad", action_type)
    env.reset(seed=seed)
    rng = np.random.default_rng(5)
    steps = 12 if (vehicle == "quad" and action_type in RESIDUALS) else 25
    for k in range(1, steps + 1):
        a = (a_hov + rng.uniform(-0.6, 0.6, a_hov.shape)).astype(np.float32)
        a[k % len(a)] = 1.6 if k % 2 else -1.4  # out of range: the effort uses the clipped action
        _, r, term, _, info = env.step(a)
        s = u.state
        want = rewards(s.position, s.quaternion, ref.p(k * DT), np.clip(a, -1, 1), a_hov, **weights)
        for key in ("reward_tracking", "reward_effort", "reward_tilt", "position_error"):
            assert info[key] == pytest.approx(want[key], rel=1e-9, abs=1e-12), (key, k)
        assert r == pytest.approx(want["reward"], rel=1e-9, abs=1e-12)
        assert info["time"] == pytest.approx(k * DT)
        if term:
            break


# ====================================================================== observations
def _expected_obs_head(ref, t, p_meas, v_meas, R_meas, lookahead):
    """Entries 0 .. 5 + 3 n_la + 3 of the documented layout from the given measurement."""
    p0 = ref.p(t)
    out = [p_meas - p0, v_meas - ref.v(t)]
    out += [ref.p(t + la) - p0 for la in lookahead]
    out.append(R_meas[:, 2])
    return np.concatenate(out)


@pytest.mark.parametrize("vehicle", list(VEHICLES))
@pytest.mark.parametrize("action_type", ACTION_TYPES)
@pytest.mark.parametrize("task", ["hover", "track"])
def test_observation_entries_without_noise(vehicle, action_type, task):
    """Perfect sensors (no noise, no latency): position error = p - p_ref(t); velocity error =
    (15-Hz low-pass of the finite differences of p, 0 at reset) - v_ref(t); look-ahead
    p_ref(t + la) - p_ref(t) for the given times; z_b = third column of R(q); gyro (mean of the
    boards) = a body rate of the last period; (sin psi, cos psi) of the true yaw; then the
    previous clipped action. Three look-ahead times (not the default two) check the layout."""
    seed = 3
    lookahead = (0.1, 0.3, 0.7)
    env = _make(vehicle, action_type=action_type, sensor_noise=False, lookahead=lookahead, **_task_kwargs(vehicle, task))
    u = env.unwrapped
    m = len(env.action_space.low)
    n_head = 6 + 3 * len(lookahead) + 3
    n_base = (4 if vehicle == "quad" else 3) if action_type in RESIDUALS else 0  # the baseline command (thrust_torque units)
    assert env.observation_space.shape == (n_head + 3 + 2 + m + n_base,)
    ref = _reference(vehicle, task, seed)
    obs, _ = env.reset(seed=seed)
    s = u.state
    vf = VelocityFilter(s.position)
    np.testing.assert_allclose(obs[:n_head], _expected_obs_head(ref, 0.0, s.position, np.zeros(3), rot(s.quaternion),
                                                                lookahead), atol=2e-6)
    a_hov = hover_action(u.params, vehicle == "quad", action_type)
    rng = np.random.default_rng(1)
    prev_rates = s.body_rates
    steps = 10 if (vehicle == "quad" and action_type in RESIDUALS) else 30
    # thrust slightly above hover (+10 %) so a start on the floor lifts off instead of chattering in contact
    lift = np.zeros(m) if action_type in RESIDUALS else (np.full(m, 0.1) if action_type == "motor" else np.eye(m)[0] * 0.1)
    for k in range(1, steps + 1):
        a = (a_hov + lift + rng.uniform(-0.15, 0.15, m)).astype(np.float32)
        if k == 4:
            a[0] = 2.5  # clipped in the previous-action entries
        obs, _, term, _, _ = env.step(a)
        s = u.state
        v = vf.update(s.position)
        want = _expected_obs_head(ref, k * DT, s.position, v, rot(s.quaternion), lookahead)
        np.testing.assert_allclose(obs[:n_head], want, atol=2e-6, err_msg=f"step {k}")
        # the gyro sample is 5 ms old: near the rates of the period (exact check: test_gyro_entries_*)
        g = obs[n_head:n_head + 3]
        slack = 2 * np.abs(s.body_rates - prev_rates) + 0.05 * np.linalg.norm(s.body_rates) + 1e-3
        assert np.all(np.abs(g - s.body_rates) <= slack), (k, g, prev_rates, s.body_rates)
        prev_rates = s.body_rates
        sc = obs[n_head + 3:n_head + 5]
        yaw = euler_zyx(s.quaternion)[2]
        assert sc[0] ** 2 + sc[1] ** 2 == pytest.approx(1.0, abs=1e-6)
        assert abs(wrap(math.atan2(sc[0], sc[1]) - yaw)) < 0.01, (k, sc, yaw)
        np.testing.assert_array_equal(obs[n_head + 5:n_head + 5 + m], np.clip(a, -1, 1))
        if term:
            break


@pytest.mark.parametrize("vehicle", ["cw", "quad"])
def test_observation_follows_mocap_latency(vehicle):
    """With a mocap latency of d samples the position and attitude entries are those of the true
    state d control ticks ago (the first sample fills the delay line). Default sensors (10 ms):
    the position error is p(t - 10 ms) - p_ref(t) up to the 0.5 mm noise, not p(t) - p_ref(t)."""
    sensors = SensorParams.noiseless(mocap_latency=0.02)
    env = _make(vehicle, action_type="motor", sensor_noise=sensors)
    u = env.unwrapped
    hp = np.array([0.0, 0.0, 1.0])
    obs, _ = env.reset(seed=0, options=LEVEL)
    hist = [(u.state.position, rot(u.state.quaternion))]
    for k in range(1, 16):
        obs, *_ = env.step(np.full(_n_motors(vehicle), -1.0, np.float32))  # free fall: p changes every tick
        hist.append((u.state.position, rot(u.state.quaternion)))
        p_d, R_d = hist[max(k - 2, 0)]
        np.testing.assert_allclose(obs[0:3], p_d - hp, atol=1e-6)
        np.testing.assert_allclose(obs[12:15], R_d[:, 2], atol=1e-6)
        if k >= 3:
            assert np.abs(obs[2] - (hist[k][0][2] - hp[2])) > 1e-3  # not the current position
    env = _make(vehicle, action_type="motor")  # default sensors: 10 ms latency, 0.5 mm noise
    env.reset(seed=1, options=LEVEL)
    hist = [env.unwrapped.state.position]
    err_now, err_delayed = [], []
    for k in range(1, 25):
        obs, *_ = env.step(np.full(_n_motors(vehicle), -1.0, np.float32))
        hist.append(env.unwrapped.state.position)
        err_delayed.append(obs[0:3] - (hist[k - 1] - hp))
        err_now.append(obs[0:3] - (hist[k] - hp))
    assert np.max(np.abs(err_delayed)) < 5 * 0.0005
    assert np.max(np.abs(err_now)) > 5 * 0.0005


def _platform_rollout(env, seed, steps, options=None):
    """Launch-platform start with the motors off: the vehicle is held still (spinning at the
    platform rate), so the true state is known and constant; returns obs and true states."""
    obs, _ = env.reset(seed=seed, options={"start": "launch_platform", **(options or {})})
    u = env.unwrapped
    off = np.full(env.action_space.shape, -1.0, np.float32)
    if u.config.action_type in RESIDUALS:
        raise ValueError("use motor or thrust_torque actions on the platform")
    out, pos, rates, Rs = [obs], [u.state.position], [u.state.body_rates], [rot(u.state.quaternion)]
    for _ in range(steps):
        obs, _, term, trunc, _ = env.step(off)
        assert not term
        out.append(obs)
        pos.append(u.state.position)
        rates.append(u.state.body_rates)
        Rs.append(rot(u.state.quaternion))
    assert u.core.sim.on_platform[0]
    return np.array(out), np.array(pos), np.array(rates), np.array(Rs)


@pytest.mark.parametrize("vehicle", ["cw", "ccw", "quad"])
def test_observation_noise_matches_sensor_params(vehicle):
    """Default sensors (SensorParams()), vehicle held on the launch platform (true state known):
    position-error noise has std mocap_pos_std per axis; the horizontal components of z_b have
    std mocap_att_std; the gyro entries (mean of n_imu boards) have std gyro_std / sqrt(n_imu)
    about true rates + bias, and across episodes the bias has std gyro_bias_std / sqrt(n_imu)."""
    sp = SensorParams()
    n_imu = 2 if vehicle == "quad" else 1
    env = _make(vehicle, action_type="motor")
    obs, pos, rates, Rs = _platform_rollout(env, 0, 600)
    ref = np.array([0.0, 0.0, 1.0])
    dpos = obs[1:, 0:3] - (pos[1:] - ref)
    assert np.std(dpos) == pytest.approx(sp.mocap_pos_std, rel=0.12)
    assert np.all(np.abs(dpos.mean(0)) < 5 * sp.mocap_pos_std / math.sqrt(len(dpos)))
    dz = obs[1:, 12:14] - Rs[1:, :2, 2]
    assert np.std(dz) == pytest.approx(sp.mocap_att_std, rel=0.12)
    spin = 0.0 if vehicle == "quad" else 10.0 * _nominal(vehicle).spin_dir  # the platform's 10 rad/s
    np.testing.assert_allclose(rates, np.broadcast_to([0.0, 0.0, spin], rates.shape), atol=1e-9)
    dg = obs[1:, 15:18] - rates[1:]
    assert np.std(dg - dg.mean(0)) == pytest.approx(sp.gyro_std / math.sqrt(n_imu), rel=0.1)
    # turn-on bias: constant within an episode, std gyro_bias_std / sqrt(n_imu) across episodes
    biases = []
    for seed in range(1, 41):
        obs, _, rates, _ = _platform_rollout(env, seed, 40)
        biases.append((obs[1:, 15:18] - rates[1:]).mean(0))
    within = sp.gyro_std / math.sqrt(n_imu * 40)  # the noise left in a 40-sample mean
    want = math.sqrt(sp.gyro_bias_std**2 / n_imu + within**2)
    assert np.std(biases) == pytest.approx(want, rel=0.25)


@pytest.mark.parametrize("vehicle", ["cw", "ccw", "quad"])
def test_gyro_entries_are_the_body_rates(vehicle):
    """Perfect sensors, body rates (nearly) constant over a period: the gyro entries are the
    true body rates (x, y, z), in the body frame. Bicopter: relaxed hover (spin Omega_z*, level,
    hover thrust, no torque); quadcopter: a hand-throw start (random roll / pitch / yaw rates)
    at hover thrust."""
    action_type = "motor" if vehicle == "quad" else "thrust_torque"
    env = _make(vehicle, action_type=action_type, sensor_noise=False)
    u = env.unwrapped
    a = hover_action(u.params, vehicle == "quad", action_type).astype(np.float32)
    for seed in range(4):
        if vehicle == "quad":
            env.reset(seed=seed, options={"start": "hand_throw"})
        else:
            env.reset(seed=seed, options={**LEVEL, "yaw_rate": u.params.omega_z_star})
        for _ in range(5):
            prev = u.state.body_rates
            obs, *_ = env.step(a)
            w = u.state.body_rates
            assert np.max(np.abs(w - prev)) < 0.05  # nearly constant
            # the sample is 5 ms old: off by at most about half the period's change
            assert np.all(np.abs(obs[15:18] - w) <= 0.75 * np.abs(w - prev) + 2e-4), (obs[15:18], prev, w)
        assert np.linalg.norm(w) > 0.3


def test_gyro_saturates_at_its_range():
    """Default sensors: the gyro saturates at +-gyro_range (34.9 rad/s, 2000 deg/s); perfect
    sensors have no range."""
    lim = SensorParams().gyro_range
    for module, sign in (("cw", 1), ("ccw", -1)):
        for noise in (True, False):
            env = _make(module, action_type="motor", sensor_noise=noise)
            env.reset(seed=0, options={**LEVEL, "yaw_rate": sign * 40.0})
            hov = hover_action(env.unwrapped.params, False, "motor").astype(np.float32)
            for _ in range(3):
                obs, *_ = env.step(hov)
                wz = env.unwrapped.state.body_rates[2]
                assert abs(wz) > lim + 1.0
                if noise:
                    assert obs[17] == pytest.approx(sign * lim, rel=1e-6)
                else:
                    assert abs(obs[17]) > lim + 1.0


# ====================================================================== actions
@pytest.mark.parametrize("vehicle", list(VEHICLES))
def test_motor_action_maps_to_commanded_thrust(vehicle):
    """Motor action a -> command (clip(a) + 1) m g / n per motor, saturated at fmax by the motor;
    the motor thrust follows it with first-order lag motor_tau: f(dt) = c + (f(0) - c) exp(-dt / tau);
    repeated, f -> c. Out-of-range actions act as their clipped value; a = 0 is hover."""
    env = _make(vehicle, action_type="motor", sensor_noise=False)
    u = env.unwrapped
    p = u.params
    tau = p.cw.motor_tau if vehicle == "quad" else p.motor_tau
    n = _n_motors(vehicle)
    env.reset(seed=0, options=LEVEL)
    cases = [np.linspace(-0.9, 0.8, n), np.array([3.0, -7.0, 0.5, -0.2])[:n], np.zeros(n), np.ones(n), -np.ones(n)]
    for a in cases:
        c = np.minimum(motor_thrust(p, vehicle == "quad", np.clip(a, -1, 1)), p.max_thrust)
        f0 = u.state.motor_thrusts
        env.step(a.astype(np.float32))
        np.testing.assert_allclose(u.state.motor_thrusts, c + (f0 - c) * math.exp(-DT / tau), rtol=1e-7, atol=1e-10)
    a = np.linspace(-0.5, 0.5, n).astype(np.float32)
    env.reset(seed=0, options=LEVEL)
    for _ in range(25):
        env.step(a)
    np.testing.assert_allclose(u.state.motor_thrusts, motor_thrust(p, vehicle == "quad", a), rtol=1e-4)
    # a = 0 holds the hover thrust: m g in all
    env.reset(seed=0, options=LEVEL)
    for _ in range(25):
        env.step(np.zeros(n, np.float32))
    assert u.state.motor_thrusts.sum() == pytest.approx(p.weight, rel=1e-4)


@pytest.mark.parametrize("module", ["cw", "ccw"])
def test_bicopter_thrust_torque_action_mapping(module):
    """Bicopter thrust_torque: collective (a0 + 1) m g; horizontal inertial torque command
    tau = (a1, a2) l fmax / 4. The board realises it with f0 - f1 = 2 (tau . e_psi) / l (paper,
    Eq. LowLevelLaw), so the world-frame propeller torque l (f0 - f1) e_psi averaged over the
    yaw angle psi is tau. Checked without spin (psi constant over a period) from the commanded
    thrusts recovered from the true motor states through the motor lag."""
    env = _make(module, action_type="thrust_torque", sensor_noise=False)
    u = env.unwrapped
    p = u.params
    l, fmax = p.arm_length, p.max_thrust
    a = np.array([0.1, 0.6, -0.35], np.float32)
    yaws = np.linspace(-math.pi, math.pi, 12, endpoint=False)
    torques = []
    for yaw in yaws:
        env.reset(seed=0, options={**LEVEL, "yaw": yaw})
        f0 = u.state.motor_thrusts
        env.step(a)
        c = lag_command(f0, u.state.motor_thrusts, p.motor_tau)
        assert np.all((c > 0) & (c < fmax))
        assert c.sum() == pytest.approx((float(a[0]) + 1) * p.weight, rel=1e-7)
        R = rot(u.state.quaternion)
        torques.append(l * (c[0] - c[1]) * R[:2, 0])  # body x axis: sigma_i l e_2 x f_i e_3 = sigma_i l f_i e_1
    np.testing.assert_allclose(np.mean(torques, axis=0), a[1:].astype(float) * l * fmax / 4, rtol=2e-3, atol=1e-7)
    # action 0: collective m g (hover), no torque; out of range: clipped
    W = p.weight
    for a, want in ((np.zeros(3), (W, 0.0)), (np.array([0.1, 3.0, 0.0]), (1.1 * W, l * fmax / 4)),
                    (np.array([0.5, 0.0, 0.0]), (1.5 * W, 0.0)), (np.array([0.1, -2.0, 0.0]), (1.1 * W, -l * fmax / 4))):
        env.reset(seed=0, options=LEVEL)
        f0 = u.state.motor_thrusts
        env.step(a.astype(np.float32))
        c = lag_command(f0, u.state.motor_thrusts, p.motor_tau)
        assert c.sum() == pytest.approx(want[0], rel=1e-7)
        assert l * (c[0] - c[1]) / 2 == pytest.approx(want[1], rel=1e-3, abs=1e-8)  # yaw 0: tau_x = l (f0 - f1) / 2


def test_quadcopter_thrust_torque_action_mapping():
    """Quadcopter thrust_torque: (T, tau_x, tau_y, tau_z) = ((a0 + 1) m g, a1 l fmax / 2,
    a2 l fmax / 2, a3 c fmax), mixed exactly: the commanded motor thrusts (recovered from the
    true motor states through the lag) have this wrench under the rotor geometry."""
    env = _make("quad", action_type="thrust_torque", sensor_noise=False)
    u = env.unwrapped
    p = u.params
    A = allocation(p)
    off, scale = thrust_torque_scale(p, True)
    for a in (np.array([-0.4, 0.3, -0.5, 0.6]), np.array([-0.2, -0.6, 0.2, -0.9]), np.zeros(4)):
        env.reset(seed=0, options=LEVEL)
        f0 = u.state.motor_thrusts
        env.step(a.astype(np.float32))
        c = lag_command(f0, u.state.motor_thrusts, p.cw.motor_tau)
        assert np.all((c > 0) & (c < p.max_thrust))
        np.testing.assert_allclose(A @ c, off + scale * a.astype(np.float32), rtol=1e-6, atol=1e-10)
    assert p.weight == pytest.approx(off[0])  # a = 0: collective m g, hover


@pytest.mark.parametrize("module", ["cw", "ccw"])
def test_bicopter_residual_adds_to_the_observed_baseline(module):
    """Residual: the command is the baseline's plus residual_scale x the thrust_torque ranges x a;
    the observation's last 3 entries are the baseline command in thrust_torque action units
    ((T - fmax) / fmax, tau / (l fmax / 4)), i.e. what the next step applies at a = 0."""
    scale_r = 0.5
    env = _make(module, action_type="residual", sensor_noise=False, residual_scale=scale_r)
    u = env.unwrapped
    p = u.params
    l = p.arm_length
    off, sc = thrust_torque_scale(p, False)
    for yaw, a in ((0.3, np.array([0.4, -0.5, 0.8])), (-2.0, np.zeros(3)), (1.2, np.array([-0.6, 0.2, -0.3]))):
        obs, _ = env.reset(seed=2, options={**LEVEL, "yaw": yaw})
        base = off + sc * obs[-3:].astype(float)
        assert base[0] == pytest.approx(p.weight, rel=0.2)  # the baseline holds the hover set point
        f0 = u.state.motor_thrusts
        env.step(a.astype(np.float32))
        c = lag_command(f0, u.state.motor_thrusts, p.motor_tau)
        cmd = base + scale_r * sc * a
        assert c.sum() == pytest.approx(cmd[0], rel=1e-6)
        e_psi = np.array([math.cos(yaw), math.sin(yaw)])
        assert c[0] - c[1] == pytest.approx(2 * cmd[1:] @ e_psi / l, rel=2e-3, abs=2e-6)


def test_quadcopter_residual_channels():
    """Quadcopter residual: right after a reset the baseline entries are -1 / 0; then they are
    the baseline's (T, M) in thrust_torque units (T near the weight in hover); a residual
    a adds residual_scale x the thrust_torque ranges x a to (T, M) before the exact mixer:
    changing only the collective channel changes the four commands by A^-1 (dT, 0, 0, 0)."""
    scale_r = 0.5
    p = QuadParams()
    off, sc = thrust_torque_scale(p, True)

    def run(a_last):
        env = _make("quad", action_type="residual", sensor_noise=False, residual_scale=scale_r)
        obs0, _ = env.reset(seed=3, options=LEVEL)
        for _ in range(3):
            obs, *_ = env.step(np.zeros(4, np.float32))
        f0 = env.unwrapped.state.motor_thrusts
        env.step(np.asarray(a_last, np.float32))
        return obs0, obs, f0, env.unwrapped.state.motor_thrusts

    obs0, obs, f0, f_base = run(np.zeros(4))
    np.testing.assert_array_equal(obs0[-4:], [-1.0, 0.0, 0.0, 0.0])
    assert off[0] + sc[0] * obs[-4] == pytest.approx(p.weight, rel=0.05)
    x = 0.6
    _, _, f0b, f_res = run([x, 0, 0, 0])
    np.testing.assert_array_equal(f0, f0b)
    e = math.exp(-DT / p.cw.motor_tau)
    dcmd = (f_res - f_base) / (1 - e)
    np.testing.assert_allclose(dcmd, np.linalg.solve(allocation(p), [scale_r * sc[0] * x, 0, 0, 0]), rtol=1e-7)
    for i in (1, 3):
        a = np.zeros(4)
        a[i] = 0.5
        _, _, _, f_tau = run(a)
        dw = allocation(p) @ ((f_tau - f_base) / (1 - e))
        want = np.zeros(4)
        want[i] = scale_r * sc[i] * 0.5
        np.testing.assert_allclose(dw, want, rtol=0.05, atol=0.05 * abs(want[i]))  # the baseline reacts at tick 2


# ====================================================================== episode end
def _check_flags(env, info, term, trunc, k, max_steps, crashed_expected=None):
    """Flags recomputed from the true state: arena |x| > ax, |y| > ay, z > az; flip tilt >
    max_tilt; terminated = crash | arena | flip | non-finite; truncated = k >= max_steps."""
    u = env.unwrapped
    cfg = u.config
    s = u.state
    ax, ay, az = cfg.arena
    out = abs(s.position[0]) > ax or abs(s.position[1]) > ay or s.position[2] > az
    flip = rot(s.quaternion)[2, 2] < math.cos(cfg.max_tilt)
    assert info["out_of_arena"] == out, (k, s.position)
    assert info["flipped"] == flip, (k, s.quaternion)
    if crashed_expected is not None:
        assert info["crashed"] == crashed_expected
    assert term == (info["crashed"] or out or flip or info["nonfinite"])
    assert trunc == (k >= max_steps)


@pytest.mark.parametrize("vehicle", ["cw", "quad"])
def test_crash_only_above_the_impact_speed(vehicle):
    """Motors off (-1), level, dropped from a sweep of heights: the episode terminates as
    crashed (not truncated) exactly when a foot reaches the floor faster than 1 m/s. The
    touchdown speed is extrapolated from the last state before contact (foot height h, speed
    v, motors spun down): sqrt(v^2 + 2 g h); the 3 % band around 1 m/s is not judged."""
    env = _make(vehicle, action_type="motor", sensor_noise=False)
    u = env.unwrapped
    p = u.params
    off = np.full(_n_motors(vehicle), -1.0, np.float32)
    z0 = floor_height(p)
    judged = {False: 0, True: 0}
    for drop in np.arange(0.03, 0.16, 0.01):
        env.reset(seed=0, options={**LEVEL, "position": (0, 0, z0 + drop)})
        v_touch, crashed_at = None, None
        for k in range(1, 60):
            h_before, v_before = lowest_foot(p, u.state), -u.state.velocity[2]
            _, _, term, trunc, info = env.step(off)
            if v_touch is None and lowest_foot(p, u.state) < 0.0:
                v_touch = math.sqrt(v_before**2 + 2 * p.gravity * h_before)
                touched = k
            _check_flags(env, info, term, trunc, k, u.config.max_episode_steps)
            if term:
                crashed_at = k
                break
        assert v_touch is not None
        if abs(v_touch - 1.0) < 0.03:
            continue
        crash = v_touch > 1.0
        judged[crash] += 1
        assert (crashed_at is not None) == crash, (drop, v_touch, crashed_at)
        if crash:
            assert info["crashed"] and not trunc and crashed_at == touched  # at the impact, not later
        else:
            assert not info["crashed"] and abs(u.state.velocity[2]) < 0.05  # resting on the floor
    assert judged[False] >= 3 and judged[True] >= 3


@pytest.mark.parametrize("vehicle", ["cw", "quad"])
def test_leaving_the_arena_terminates(vehicle):
    """Custom arena (half-x 1.0, half-y 0.8, height 2.0 m): crossing each face terminates at the
    first step the true position is outside; the default arena is (1.5, 1.5, 2.5) m."""
    env = _make(vehicle, action_type="thrust_torque", sensor_noise=False, arena=(1.0, 0.8, 2.0))
    u = env.unwrapped
    hov = hover_action(u.params, vehicle == "quad", "thrust_torque").astype(np.float32)
    cases = [((0.95, 0, 1.0), (1.5, 0, 0)), ((-0.95, 0, 1.0), (-1.5, 0, 0)), ((0, 0.75, 1.0), (0, 1.5, 0)),
             ((0, -0.75, 1.0), (0, -1.5, 0)), ((0, 0, 1.95), (0, 0, 1.5))]
    for pos, vel in cases:
        env.reset(seed=0, options={**LEVEL, "position": pos, "velocity": vel})
        for k in range(1, 30):
            _, _, term, trunc, info = env.step(hov)
            _check_flags(env, info, term, trunc, k, u.config.max_episode_steps, crashed_expected=False)
            if term:
                break
        assert term and info["out_of_arena"] and not trunc, (pos, vel)
        assert 2 <= k <= 8
    env2 = _make(vehicle, action_type="thrust_torque", sensor_noise=False)
    for pos, out in (((1.45, 0, 1), False), ((-1.55, 0, 1), True), ((0, 1.45, 1), False), ((0, -1.55, 1), True),
                     ((0, 0, 2.45), False), ((0, 0, 2.55), True)):
        env2.reset(seed=0, options={**LEVEL, "position": pos})
        _, _, term, _, info = env2.step(hov)
        assert info["out_of_arena"] == out and term == out, pos


@pytest.mark.parametrize("vehicle", ["cw", "quad"])
def test_flip_terminates_beyond_max_tilt(vehicle):
    """Tilt beyond max_tilt terminates (flipped); below it does not (default pi/2, custom 0.6)."""
    for max_tilt, kw in ((math.pi / 2, {}), (0.6, {"max_tilt": 0.6})):
        env = _make(vehicle, action_type="thrust_torque", sensor_noise=False, **kw)
        u = env.unwrapped
        hov = hover_action(u.params, vehicle == "quad", "thrust_torque").astype(np.float32)
        for tilt, flipped in ((max_tilt - 0.05, False), (max_tilt + 0.05, True)):
            for axis in (0, 1):
                tl = [0.0, 0.0]
                tl[axis] = tilt
                env.reset(seed=0, options={**LEVEL, "position": (0, 0, 1.5), "tilt": tuple(tl)})
                _, _, term, trunc, info = env.step(hov)
                _check_flags(env, info, term, trunc, 1, u.config.max_episode_steps, crashed_expected=False)
                assert info["flipped"] == flipped and term == flipped and not trunc


def test_nonfinite_state_terminates():
    """A non-finite simulation state terminates (info["nonfinite"]), not truncates; the reward
    stays finite."""
    env = _make("cw", action_type="motor")
    env.reset(seed=0)
    env.unwrapped.core.sim.external_torque[0] = (1e308, 1e308, 0.0)
    obs, r, term, trunc, info = env.step(np.zeros(2, np.float32))
    assert term and not trunc and info["nonfinite"] and math.isfinite(r) and np.all(np.isfinite(obs))


@pytest.mark.parametrize("vehicle", ["cw", "quad"])
def test_truncation_at_the_time_limit_only(vehicle):
    """truncated exactly at max_episode_steps (or episode_length / dt, default 10 s), never
    before, and never terminated by it (vehicle held on the launch platform)."""
    for kw, n in (({"max_episode_steps": 7}, 7), ({"episode_length": 0.13}, 13), ({}, 1000)):
        env = _make(vehicle, action_type="motor", start="launch_platform", **kw)
        env.reset(seed=0)
        off = np.full(_n_motors(vehicle), -1.0, np.float32)
        for k in range(1, n + 1):
            _, _, term, trunc, info = env.step(off)
            assert not term and trunc == (k == n), (k, n)
        assert info["time"] == pytest.approx(n * DT)


# ====================================================================== domain randomisation
# documented defaults (DomainRandomization docstring)
DOC_DR = {"mass": (0.9, 1.1), "torque_coeff": (0.8, 1.2), "drag": (0.7, 1.3), "motor_tau": (0.6, 1.5),
          "max_thrust": (0.9, 1.1), "mocap_latency": (0.0, 0.03), "sensor_noise": (0.5, 2.0),
          "wind_speed": (0.0, 0.5), "gust_std": (0.0, 0.3), "relaxed_spin": (0.85, 1.1)}
CUSTOM_DR = {"mass": (1.3, 1.6), "torque_coeff": (0.4, 0.6), "drag": (1.5, 2.5), "motor_tau": (2.0, 3.0),
             "max_thrust": (0.6, 0.7), "mocap_latency": (0.02, 0.05), "sensor_noise": (3.0, 4.0),
             "wind_speed": (1.0, 1.2), "gust_std": (0.5, 0.6), "relaxed_spin": (1.15, 1.25)}


def _modules(vehicle, params):
    return (params.cw, params.ccw) if vehicle == "quad" else (params,)


@pytest.mark.parametrize("vehicle", ["cw", "ccw", "quad"])
@pytest.mark.parametrize("ranges", ["default", "custom"])
def test_randomised_quantities_within_their_ranges(vehicle, ranges):
    """domain_randomization=True (or a dict): over 40 seeded resets each scale factor of the
    episode's parameters (mass, torque_coeff, drag_v, motor_tau, max_thrust, and the relaxed-hover
    spin Omega_z* = c m g / (2 D_h l^2) that D_h is derived from; every module of the
    quadcopter), the mocap latency, the sensor-noise scale (same for mocap position / attitude,
    gyro noise and bias), the wind speed (horizontal, uniform direction) and gust std lie in
    their range and cover most of it; the spin and drag_v are drawn independently. Inertia is
    not checked here."""
    dr = DOC_DR if ranges == "default" else CUSTOM_DR
    if ranges == "default":
        from splitflyer_env.envs import DomainRandomization

        d = DomainRandomization()
        for k, v in DOC_DR.items():
            assert getattr(d, k) == v, k
        env = _make(vehicle, domain_randomization=True)
    else:
        env = _make(vehicle, domain_randomization=CUSTOM_DR)
    u = env.unwrapped
    nominal = _nominal(vehicle)
    sp0 = SensorParams()
    draws = {k: [] for k in ("mass", "torque_coeff", "spin", "drag_v", "motor_tau", "max_thrust", "latency",
                             "noise", "wind_speed", "wind_dir", "gust_std")}
    for seed in range(40):
        env.reset(seed=seed)
        ep = u.episode_params
        for m_ep, m0 in zip(_modules(vehicle, ep), _modules(vehicle, nominal)):
            for name in ("mass", "torque_coeff", "drag_v", "motor_tau", "max_thrust"):
                draws[name].append(getattr(m_ep, name) / getattr(m0, name))
            # independent formula: Omega_z* = c m g / (2 D_h l^2), ratio to the nominal module's
            spin = lambda m: m.torque_coeff * m.mass * m.gravity / (2 * m.drag_h * m.arm_length**2)  # noqa: E731
            draws["spin"].append(spin(m_ep) / spin(m0))
        ws = u.core.world_sensors[0]
        draws["latency"].append(ws.mocap_latency)
        k = ws.mocap_pos_std / sp0.mocap_pos_std
        for name in ("mocap_att_std", "gyro_std", "gyro_bias_std"):
            assert getattr(ws, name) == pytest.approx(k * getattr(sp0, name), rel=1e-12), name
        draws["noise"].append(k)
        w = u.core.sim.wind[0]
        assert w[2] == 0.0
        draws["wind_speed"].append(math.hypot(w[0], w[1]))
        draws["wind_dir"].append(math.atan2(w[1], w[0]))
        draws["gust_std"].append(u.core.weather.gust_std[0])
    assert u.params == nominal  # the nominal parameters are untouched
    for name in ("mass", "torque_coeff", "motor_tau", "max_thrust"):
        assert_covers(draws[name], *dr[name], name)
    assert_covers(draws["spin"], *dr["relaxed_spin"], "relaxed_spin")
    assert_covers(draws["drag_v"], *dr["drag"], "drag_v")
    assert abs(np.corrcoef(draws["spin"], draws["drag_v"])[0, 1]) < 0.5
    assert abs(np.corrcoef(draws["mass"], draws["max_thrust"])[0, 1]) < 0.5
    assert_covers(draws["latency"], *dr["mocap_latency"], "mocap_latency")
    assert_covers(draws["noise"], *dr["sensor_noise"], "sensor_noise")
    assert_covers(draws["wind_speed"], *dr["wind_speed"], "wind_speed")
    assert_covers(draws["gust_std"], *dr["gust_std"], "gust_std")
    quadrants = set(np.floor(np.asarray(draws["wind_dir"][::2 if vehicle == "quad" else 1]) / (math.pi / 2)).astype(int))
    assert quadrants == {-2, -1, 0, 1}  # uniform direction: every quadrant


def test_randomisation_off_by_default():
    """domain_randomization=False: nominal parameters and sensors, no wind at any step."""
    env = _make("cw", action_type="motor")
    u = env.unwrapped
    for seed in range(3):
        env.reset(seed=seed)
        assert u.episode_params == BicopterParams.cw()
        assert u.core.world_sensors[0] == SensorParams()
        for _ in range(5):
            env.step(np.zeros(2, np.float32))
            assert np.all(u.core.sim.wind == 0.0)


@pytest.mark.parametrize("vehicle", ["cw", "quad"])
def test_randomised_motor_and_mass_are_applied(vehicle):
    """The drawn parameters reach the physics: with the motors cut (a = -1) from hover thrust,
    the thrust decays as exp(-t / motor_tau of the episode) and the vertical velocity after one
    period is (F0 tau (1 - e^-dt/tau)) / m_episode - g dt (level, at rest, no wind); at a = +1
    the motors follow min(2 m_nominal g / n, fmax_episode) (the action map is nominal, the limit
    is the episode's)."""
    dr = {"wind_speed": (0.0, 0.0), "gust_std": (0.0, 0.0)}
    env = _make(vehicle, action_type="motor", sensor_noise=False, domain_randomization=dr)
    u = env.unwrapped
    n = _n_motors(vehicle)
    g = u.params.gravity
    fmax_nom = u.params.max_thrust
    below = 0
    for seed in range(6):
        env.reset(seed=seed, options=LEVEL)
        ep = u.episode_params
        tau = ep.cw.motor_tau if vehicle == "quad" else ep.motor_tau
        f0 = u.state.motor_thrusts
        env.step(np.full(n, -1.0, np.float32))
        np.testing.assert_allclose(u.state.motor_thrusts, f0 * math.exp(-DT / tau), rtol=1e-7)
        vz = f0.sum() * tau * (1 - math.exp(-DT / tau)) / ep.mass - g * DT
        assert u.state.velocity[2] == pytest.approx(vz, rel=0.01)
        wrong = f0.sum() * tau * (1 - math.exp(-DT / tau)) / u.params.mass - g * DT
        if abs(ep.mass / u.params.mass - 1) > 0.04:
            assert abs(u.state.velocity[2] - vz) < 0.3 * abs(wrong - vz)
        f0 = u.state.motor_thrusts
        env.step(np.ones(n, np.float32))
        c = min(motor_thrust(u.params, vehicle == "quad", 1.0), ep.max_thrust)
        below += ep.max_thrust < fmax_nom
        np.testing.assert_allclose(u.state.motor_thrusts, c + (f0 - c) * math.exp(-DT / tau), rtol=1e-7)
    assert 0 < below < 6  # both sides of the nominal limit were exercised


@pytest.mark.parametrize("vehicle", ["cw", "quad"])
def test_randomised_latency_is_applied(vehicle):
    """The episode's mocap latency delays the position entries by round(latency x 100 Hz) ticks."""
    env = _make(vehicle, action_type="motor", sensor_noise=False, domain_randomization={"gust_std": (0.0, 0.0)})
    u = env.unwrapped
    seen = set()
    for seed in range(8):
        obs, _ = env.reset(seed=seed, options=LEVEL)
        d = int(round(u.core.world_sensors[0].mocap_latency * 100))
        seen.add(d)
        hist = [u.state.position]
        for k in range(1, 10):
            obs, *_ = env.step(np.full(_n_motors(vehicle), -1.0, np.float32))
            hist.append(u.state.position)
            np.testing.assert_allclose(obs[0:3], hist[max(k - d, 0)] - np.array([0, 0, 1.0]), atol=1e-6)
    assert len(seen) >= 3


@pytest.mark.parametrize("vehicle", ["cw", "quad"])
def test_randomised_sensor_noise_is_applied(vehicle):
    """The episode's noise scale k multiplies the realised noise: on the platform the position
    noise std is k x 0.5 mm and the gyro noise std k x gyro_std / sqrt(n_imu)."""
    n_imu = 2 if vehicle == "quad" else 1
    env = _make(vehicle, action_type="motor", domain_randomization=True)
    u = env.unwrapped
    ks = []
    for seed in range(5):
        obs, pos, rates, _ = _platform_rollout(env, seed, 200)
        ws = u.core.world_sensors[0]
        dpos = obs[1:, 0:3] - (pos[1:] - np.array([0, 0, 1.0]))
        assert np.std(dpos) == pytest.approx(ws.mocap_pos_std, rel=0.15)
        dg = obs[1:, 15:18] - rates[1:]
        assert np.std(dg - dg.mean(0)) == pytest.approx(ws.gyro_std / math.sqrt(n_imu), rel=0.15)
        ks.append(ws.mocap_pos_std)
    assert max(ks) > 1.5 * min(ks)


def _gust_series(env, seed, steps):
    """sim.wind over a platform episode (the vehicle is held, so nothing ends it)."""
    env.reset(seed=seed, options={"start": "launch_platform"})
    u = env.unwrapped
    w0 = u.core.sim.wind[0].copy()
    off = np.full(env.action_space.shape, -1.0, np.float32)
    out = []
    for _ in range(steps):
        _, _, term, _, _ = env.step(off)
        assert not term
        out.append(u.core.sim.wind[0].copy())
    return w0, np.array(out)


def _autocorr(x, lag):
    x = x - x.mean(0)
    return float(np.sum(x[lag:] * x[:-lag]) / np.sum(x * x))


def test_gusts_are_an_ou_process_with_the_documented_std_and_time():
    """Wind input = constant wind (speed wind_speed, horizontal) + gusts: an Ornstein-Uhlenbeck
    process per axis with stationary std gust_std and correlation time gust_tau (autocorrelation
    exp(-lag / tau)); it starts at 0 at the reset. Here wind 0.2 m/s, gusts 0.3 m/s, tau 0.25 s."""
    dr = {"wind_speed": (0.2, 0.2), "gust_std": (0.3, 0.3), "gust_tau": 0.25}
    env = _make("cw", action_type="motor", sensor_noise=False, domain_randomization=dr, episode_length=100)
    series = []
    for seed in range(2):
        w0, w = _gust_series(env, seed, 4000)
        assert w0[2] == 0.0 and math.hypot(w0[0], w0[1]) == pytest.approx(0.2, rel=1e-12)
        gust = w - w0
        assert np.all(np.abs(gust[0]) < 0.3)  # one step after the reset: small
        series.append(gust[100:])  # past the 4 tau transient
    g = np.concatenate(series)
    assert np.std(g, axis=0) == pytest.approx(np.full(3, 0.3), rel=0.2)
    assert np.all(np.abs(g.mean(0)) < 0.1)
    lag_tau = 25  # steps = 0.25 s
    ac = np.mean([_autocorr(s, lag_tau) for s in series])
    assert ac == pytest.approx(math.exp(-1.0), abs=0.1)
    ac1 = np.mean([_autocorr(s, 1) for s in series])
    assert ac1 == pytest.approx(math.exp(-DT / 0.25), abs=0.01)
    assert np.all(np.abs(np.diff(g, axis=0)).max(0) > 0)  # it changes at every step


def test_gust_std_per_episode_and_constant_wind_without_gusts():
    """Per episode the realised gust std follows the drawn gust_std; with gust_std (0, 0) the
    wind is the constant drawn wind at every step."""
    env = _make("quad", action_type="motor", sensor_noise=False, domain_randomization=True, episode_length=100)
    u = env.unwrapped
    ratios = []
    for seed in range(6):
        w0, w = _gust_series(env, seed, 1500)
        s = u.core.weather.gust_std[0]
        if s > 0.05:
            ratios.append(np.std(w[150:] - w0) / s)
    assert len(ratios) >= 3
    assert np.all((np.array(ratios) > 0.6) & (np.array(ratios) < 1.5)), ratios
    env = _make("cw", action_type="motor", sensor_noise=False, domain_randomization={"gust_std": (0.0, 0.0)})
    for seed in range(3):
        w0, w = _gust_series(env, seed, 50)
        np.testing.assert_array_equal(w, np.broadcast_to(w0, w.shape))


def test_wind_pushes_the_vehicle_downwind():
    """The wind input acts: a level quadcopter at hover thrust drifts along the drawn wind
    (rotor drag on the air-relative velocity); without wind it does not."""
    drift = {}
    for speed in (0.0, 0.5):
        dr = {"wind_speed": (speed, speed), "gust_std": (0.0, 0.0), "mass": (1, 1), "max_thrust": (1, 1),
              "torque_coeff": (1, 1)}
        env = _make("quad", action_type="motor", sensor_noise=False, domain_randomization=dr)
        u = env.unwrapped
        env.reset(seed=4, options=LEVEL)
        wind = u.core.sim.wind[0].copy()
        hov = hover_action(u.params, True, "motor").astype(np.float32)
        for _ in range(30):
            env.step(hov)
        v = u.state.velocity[:2]
        drift[speed] = np.linalg.norm(v)
        if speed > 0:
            assert v @ wind[:2] / (np.linalg.norm(v) * np.linalg.norm(wind[:2])) > 0.95
    assert drift[0.5] > 0.01 and drift[0.0] < 0.05 * drift[0.5]


# ====================================================================== start states
HP = (0.3, -0.2, 1.1)


def _starts(vehicle, start, n=30, **kw):
    env = _make(vehicle, action_type="motor", sensor_noise=False, hover_position=HP, start=start, **kw)
    u = env.unwrapped
    rows = []
    for seed in range(n):
        env.reset(seed=seed)
        s = u.state
        rows.append(dict(p=s.position, v=s.velocity, rpy=np.array(euler_zyx(s.quaternion)), w=s.body_rates,
                         f=s.motor_thrusts, plat=bool(u.core.sim.on_platform[0])))
    return u, {k: np.array([r[k] for r in rows]) for k in rows[0]}


@pytest.mark.parametrize("vehicle", ["cw", "ccw", "quad"])
def test_hover_start_ranges(vehicle):
    """"hover": reference start + U(-0.1, 0.1) m per axis (z >= 0.3 m), velocity U(-0.1, 0.1),
    roll / pitch U(-0.05, 0.05), yaw U(-pi, pi) (quad U(-0.2, 0.2)), spin Omega_z* U(0.9, 1.1)
    (quad yaw rate U(-0.2, 0.2)), no roll / pitch rate, motors at hover thrust."""
    u, d = _starts(vehicle, "hover")
    p = u.params
    for i in range(3):
        assert_covers(d["p"][:, i] - HP[i], -0.1, 0.1, f"position {i}")
        assert_covers(d["v"][:, i], -0.1, 0.1, f"velocity {i}")
    assert_covers(d["rpy"][:, 0], -0.05, 0.05, "roll")
    assert_covers(d["rpy"][:, 1], -0.05, 0.05, "pitch")
    np.testing.assert_array_equal(d["w"][:, :2], 0.0)
    if vehicle == "quad":
        assert_covers(d["rpy"][:, 2], -0.2, 0.2, "yaw")
        assert_covers(d["w"][:, 2], -0.2, 0.2, "yaw rate")
    else:
        assert_covers(d["rpy"][:, 2], -math.pi, math.pi, "yaw")
        spin = d["w"][:, 2] / p.omega_z_star  # omega_z_star carries the sign delta
        assert_covers(spin, 0.9, 1.1, "spin / Omega_z*")
    np.testing.assert_allclose(d["f"], p.weight / _n_motors(vehicle), rtol=1e-12)
    assert not d["plat"].any()
    # a reference on the floor: the hover start is at least 0.3 m up
    env = _make(vehicle, hover_position=(0.0, 0.0, 0.05))
    for seed in range(5):
        env.reset(seed=seed)
        assert env.unwrapped.state.position[2] == pytest.approx(0.3)


@pytest.mark.parametrize("vehicle", ["cw", "ccw", "quad"])
def test_launch_platform_start(vehicle):
    """"launch_platform": on the floor below the reference start, upright, at rest, spun at
    10 rad/s (bicopter, signed by the module; the quadcopter does not spin), motors off; it
    stays on the platform while the thrust is below the weight and is released once it exceeds it."""
    u, d = _starts(vehicle, "launch_platform", n=20)
    p = u.params
    np.testing.assert_allclose(d["p"][:, :2], np.broadcast_to(HP[:2], (20, 2)), atol=1e-12)
    np.testing.assert_allclose(d["p"][:, 2], floor_height(p), atol=1e-12)
    np.testing.assert_array_equal(d["v"], 0.0)
    np.testing.assert_allclose(d["rpy"][:, :2], 0.0, atol=1e-12)
    assert_covers(d["rpy"][:, 2], *((-0.2, 0.2) if vehicle == "quad" else (-math.pi, math.pi)), "yaw")
    spin = 0.0 if vehicle == "quad" else 10.0 * p.spin_dir
    np.testing.assert_allclose(d["w"], np.broadcast_to([0, 0, spin], (20, 3)), atol=1e-12)
    np.testing.assert_array_equal(d["f"], 0.0)
    assert d["plat"].all()
    # release once the total thrust exceeds the weight
    env = _make(vehicle, action_type="motor", sensor_noise=False, start="launch_platform")
    env.reset(seed=0)
    n = _n_motors(vehicle)
    a_frac = lambda frac: np.full(n, frac - 1, np.float32)  # noqa: E731  (a + 1) m g / n: total frac m g
    for _ in range(30):
        env.step(a_frac(0.97))
    assert env.unwrapped.core.sim.on_platform[0]
    assert env.unwrapped.state.position[2] == pytest.approx(floor_height(p), abs=1e-9)
    for _ in range(30):
        before = env.unwrapped.state.motor_thrusts.sum()
        env.step(a_frac(1.05))
        if not env.unwrapped.core.sim.on_platform[0]:
            break
        assert before < p.weight
    assert not env.unwrapped.core.sim.on_platform[0]
    assert env.unwrapped.state.motor_thrusts.sum() > p.weight
    for _ in range(20):
        env.step(a_frac(1.05))
    assert env.unwrapped.state.position[2] > floor_height(p) + 1e-3


@pytest.mark.parametrize("vehicle", ["cw", "ccw", "quad"])
def test_hand_throw_start_ranges(vehicle):
    """"hand_throw": 1 m up, or the reference height if higher, +-0.2 m (x, y: reference start
    +-0.2 m); thrown at U(0.5, 1.5) m/s in a uniform horizontal direction and U(0, 0.5) m/s up;
    roll / pitch U(-0.3, 0.3); roll / pitch rates U(-1, 1); spin U(22, 30) rad/s in the module's
    direction (quad: yaw U(-0.2, 0.2), yaw rate U(-2, 2)); motors at hover thrust."""
    u, d = _starts(vehicle, "hand_throw", n=40)
    p = u.params
    for i in range(2):
        assert_covers(d["p"][:, i] - HP[i], -0.2, 0.2, f"position {i}")
    assert_covers(d["p"][:, 2], max(HP[2], 1.0) - 0.2, max(HP[2], 1.0) + 0.2, "height")
    speed = np.hypot(d["v"][:, 0], d["v"][:, 1])
    assert_covers(speed, 0.5, 1.5, "throw speed")
    heading = np.arctan2(d["v"][:, 1], d["v"][:, 0])
    assert set(np.floor(heading / (math.pi / 2)).astype(int)) == {-2, -1, 0, 1}
    assert_covers(d["v"][:, 2], 0.0, 0.5, "vertical speed")
    assert_covers(d["rpy"][:, 0], -0.3, 0.3, "roll")
    assert_covers(d["rpy"][:, 1], -0.3, 0.3, "pitch")
    assert_covers(d["w"][:, 0], -1, 1, "roll rate")
    assert_covers(d["w"][:, 1], -1, 1, "pitch rate")
    if vehicle == "quad":
        assert_covers(d["rpy"][:, 2], -0.2, 0.2, "yaw")
        assert_covers(d["w"][:, 2], -2.0, 2.0, "yaw rate")
    else:
        assert_covers(d["rpy"][:, 2], -math.pi, math.pi, "yaw")
        assert_covers(p.spin_dir * d["w"][:, 2], 22.0, 30.0, "spin")
    np.testing.assert_allclose(d["f"], p.weight / _n_motors(vehicle), rtol=1e-12)
    # below 1 m the throw is at 1 m +- 0.2 m
    env = _make(vehicle, hover_position=(0.0, 0.0, 0.5), start="hand_throw")
    zs = []
    for seed in range(20):
        env.reset(seed=seed)
        zs.append(env.unwrapped.state.position[2])
    assert_covers(zs, 0.8, 1.2, "height below 1 m reference")


def test_track_reference_start_point():
    """Starts are placed at the reference's start point: circle_loop starts at (0.5, 0, 1);
    the phased circle (launch platform by default) on the floor below (0.5, 0)."""
    env = gym.make(BI, task="track", trajectory="circle_loop", sensor_noise=False)
    p0 = Reference("track", BicopterParams.cw(), trajectory="circle_loop").p(0.0)
    for seed in range(10):
        env.reset(seed=seed)
        assert np.all(np.abs(env.unwrapped.state.position - np.maximum(p0, [-9, -9, 0.3])) <= 0.1 + 1e-12)
    env = gym.make(BI, task="track", trajectory="circle", sensor_noise=False)
    env.reset(seed=0)
    p0 = Reference("track", BicopterParams.cw(), trajectory="circle").p(0.0)
    np.testing.assert_allclose(env.unwrapped.state.position, [p0[0], p0[1], floor_height(BicopterParams.cw())], atol=1e-12)
    assert env.unwrapped.core.sim.on_platform[0]


def test_oracle_self_checks():
    """The oracle's own conventions (negative controls for the helpers)."""
    from splitflyer_env.sim import quat_from_euler

    q = quat_from_euler(0.2, -0.1, 0.7)
    np.testing.assert_allclose(euler_zyx(q), (0.2, -0.1, 0.7), atol=1e-12)
    R = rot(q)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    with pytest.raises(AssertionError):
        assert_covers([0.0, 0.1], 0.0, 1.0, "x")
    with pytest.raises(AssertionError):
        assert_covers([0.0, 1.1], 0.0, 1.0, "x")
