"""Single Gymnasium envs: API checkers, seeding, bad input, options, state, rendering."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import splitflyer_env  # noqa: F401  (registers the ids)
from splitflyer_env import BicopterParams, QuadParams
from splitflyer_env.envs import ENV_IDS, BicopterEnv, DomainRandomization

ACTION_TYPES = ("motor", "thrust_torque", "residual", "residual_acceleration")


def _rollout(env, seed, steps, action_seed=0, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    rng = np.random.default_rng(action_seed)
    out = [obs]
    rewards = []
    for _ in range(steps):
        a = rng.uniform(-0.3, 0.3, env.action_space.shape).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        rewards.append(r)
        if term or trunc:
            obs, _ = env.reset()
            out.append(obs)
    return np.array(out), np.array(rewards)


def test_ids_registered_on_import():
    for env_id in ENV_IDS:
        spec = gym.spec(env_id)
        assert spec.vector_entry_point is not None
        assert spec.max_episode_steps is None  # the env truncates itself (episode_length)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_gymnasium_check_env(env_id, action_type):
    env = gym.make(env_id, action_type=action_type, render_mode="rgb_array", render_size=(64, 64))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker reports problems as warnings
        # unbounded observations (SI units, as Gymnasium's MuJoCo envs) are intended
        warnings.filterwarnings("ignore", message=".*infinity.*")
        # the checker also renders in "human" mode, which warns on a headless machine
        warnings.filterwarnings("ignore", message="render_mode='human' needs an interactive")
        gym_check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_sb3_check_env(env_id, action_type):
    pytest.importorskip("stable_baselines3", reason="the `train` extra is not installed")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id, action_type=action_type)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(env.unwrapped, warn=True)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_spaces_and_shapes(env_id):
    for action_type in ACTION_TYPES:
        env = gym.make(env_id, action_type=action_type)
        quad = "Quad" in env_id
        act_dim = {"motor": 4 if quad else 2, "thrust_torque": 4 if quad else 3, "residual": 4 if quad else 3,
                   "residual_acceleration": 3}[action_type]
        assert env.action_space.shape == (act_dim,)
        assert env.action_space.dtype == np.float32
        assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
        # the residuals observe the baseline's command too, in thrust_torque units
        obs_dim = 20 + act_dim + ((4 if quad else 3) if action_type.startswith("residual") else 0)
        assert env.observation_space.shape == (obs_dim,)
        obs, info = env.reset(seed=0)
        assert obs.dtype == np.float32 and obs.shape == (obs_dim,)
        _, r, term, trunc, info = env.step(env.action_space.sample())
        assert isinstance(r, float) and isinstance(term, bool) and isinstance(trunc, bool)
        assert math.isclose(r, info["reward_tracking"] + info["reward_effort"] + info["reward_tilt"], abs_tol=1e-12)
        env.close()


def test_observation_layout_matches_truth_without_noise():
    env = gym.make("SplitFlyer/Bicopter-v0", sensor_noise=False, action_type="motor")
    obs, _ = env.reset(seed=3, options={"position": (0.2, -0.1, 0.9), "tilt": (0.1, 0.0), "yaw": 0.5})
    u = env.unwrapped
    ref = u.core.ref[0]
    np.testing.assert_allclose(obs[0:3], u.state.position - ref[0:3], atol=1e-6)
    np.testing.assert_allclose(obs[3:6], 0.0, atol=1e-6)  # velocity estimate starts at 0
    np.testing.assert_allclose(obs[6:12], 0.0, atol=1e-6)  # hover set point: no look-ahead motion
    q = u.state.quaternion
    from splitflyer_env.sim import quat_to_rot

    np.testing.assert_allclose(obs[12:15], quat_to_rot(q)[:, 2], atol=1e-6)
    np.testing.assert_allclose(obs[18:20], [math.sin(0.5), math.cos(0.5)], atol=1e-6)
    np.testing.assert_allclose(obs[20:22], u.core.a_hover, atol=1e-6)
    a = np.array([0.3, -0.2], dtype=np.float32)
    obs, *_ = env.step(a)
    np.testing.assert_allclose(obs[20:22], a, atol=1e-7)  # previous action
    np.testing.assert_allclose(obs[15:18], u.state.body_rates, atol=0.5)  # gyro (5 ms old sample)


def test_tracking_lookahead_in_observation():
    env = gym.make("SplitFlyer/Bicopter-v0", task="track", trajectory="circle_loop", sensor_noise=False)
    env.reset(seed=0)
    core = env.unwrapped.core
    traj = core.traj
    obs, *_ = env.step(np.zeros(3, np.float32))
    t = 0.01
    p = traj(np.array([t]))[0][0]
    np.testing.assert_allclose(obs[6:9], traj(np.array([t + 0.25]))[0][0] - p, atol=1e-6)
    np.testing.assert_allclose(obs[9:12], traj(np.array([t + 0.5]))[0][0] - p, atol=1e-6)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_seeded_determinism(env_id):
    kw = dict(episode_length=0.5, domain_randomization=True)
    a1, r1 = _rollout(gym.make(env_id, **kw), 7, 120)
    a2, r2 = _rollout(gym.make(env_id, **kw), 7, 120)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(r1, r2)
    a3, _ = _rollout(gym.make(env_id, **kw), 8, 120)
    assert not np.allclose(a1[0], a3[0])
    # a reset without a seed continues the generator: a new, different episode
    env = gym.make(env_id, **kw)
    o1, _ = env.reset(seed=7)
    o2, _ = env.reset()
    assert not np.allclose(o1, o2)


def test_sensor_noise_on_by_default_and_switchable():
    env = gym.make("SplitFlyer/Bicopter-v0")
    assert env.unwrapped.config.sensors.mocap_latency > 0 and env.unwrapped.config.sensors.gyro_std > 0
    opts = {"position": (0, 0, 1), "velocity": (0, 0, 0), "tilt": (0, 0), "yaw": 0.0}
    o_noisy, _ = env.reset(seed=0, options=opts)
    quiet = gym.make("SplitFlyer/Bicopter-v0", sensor_noise=False)
    o_quiet, _ = quiet.reset(seed=0, options=opts)
    assert np.all(o_quiet[0:3] == 0.0)
    assert np.any(o_noisy[0:3] != 0.0)


def test_bad_actions():
    env = gym.make("SplitFlyer/Bicopter-v0", action_type="motor")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(3, np.float32))
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros((1, 2), np.float32))
    with pytest.raises(ValueError, match=r"action\[1\].*nan"):
        env.step(np.array([0.0, np.nan], np.float32))
    with pytest.raises(ValueError, match=r"action\[0\].*inf"):
        env.step(np.array([np.inf, 0.0]))
    # out of range: clipped (documented), the previous-action entries show the clipped value
    obs, *_ = env.step(np.array([3.0, -7.0], np.float32))
    np.testing.assert_array_equal(obs[20:22], [1.0, -1.0])
    core = env.unwrapped.core
    np.testing.assert_allclose(core.u[0], [core.params.weight, 0.0])  # (a + 1) m g / 2 at a = 1, -1
    # lists work too
    env.step([0.1, 0.1])


def test_unknown_kwargs_and_options_list_valid_ones():
    with pytest.raises(ValueError, match="valid keyword arguments.*action_type"):
        gym.make("SplitFlyer/Bicopter-v0", acton_type="motor")
    with pytest.raises(TypeError, match="valid keyword arguments"):
        BicopterEnv(foo=1)
    with pytest.raises(ValueError, match="module"):
        gym.make("SplitFlyer/Quadcopter-v0", module="cw")
    with pytest.raises(ValueError, match="action_type must be one of"):
        gym.make("SplitFlyer/Bicopter-v0", action_type="rpm")
    with pytest.raises(ValueError, match="trajectory must be one of"):
        gym.make("SplitFlyer/Bicopter-v0", task="track", trajectory="square")
    with pytest.raises(ValueError, match="valid domain_randomization keys"):
        gym.make("SplitFlyer/Bicopter-v0", domain_randomization={"mas": (0.9, 1.1)})
    env = gym.make("SplitFlyer/Bicopter-v0")
    with pytest.raises(ValueError, match="valid reset options.*yaw_rate"):
        env.reset(seed=0, options={"yaw_rat": 3.0})
    with pytest.raises(ValueError, match="position"):
        env.reset(seed=0, options={"position": (0, 0)})
    with pytest.raises(ValueError, match="start must be one of"):
        env.reset(seed=0, options={"start": "catapult"})


def test_reset_options_set_up_a_hand_throw():
    env = gym.make("SplitFlyer/Bicopter-v0", sensor_noise=False)
    opts = {"start": "hand_throw", "position": (0.1, 0.2, 1.3), "velocity": (1.0, -0.5, 0.3),
            "tilt": (0.2, -0.1), "yaw": 0.3, "yaw_rate": 26.0}
    env.reset(seed=0, options=opts)
    s = env.unwrapped.state
    np.testing.assert_allclose(s.position, opts["position"])
    np.testing.assert_allclose(s.velocity, opts["velocity"])
    np.testing.assert_allclose(s.body_rates[2], 26.0)
    from splitflyer_env.sim import quat_from_euler

    np.testing.assert_allclose(s.quaternion, quat_from_euler(0.2, -0.1, 0.3), atol=1e-12)
    assert env.unwrapped.core.start_names[0] == "hand_throw"
    # the options do not stick: the next reset draws a default (hover) start again
    env.reset()
    assert env.unwrapped.core.start_names[0] == "hover"


def test_starts():
    env = gym.make("SplitFlyer/Bicopter-v0", start="launch_platform")
    env.reset(seed=0)
    core = env.unwrapped.core
    assert core.sim.on_platform[0]
    assert env.unwrapped.state.position[2] < 0.05
    np.testing.assert_allclose(env.unwrapped.state.body_rates[2], 10.0)  # paper's platform spin
    env = gym.make("SplitFlyer/Bicopter-v0", module="ccw", start="hand_throw")
    env.reset(seed=0)
    assert -30.0 <= env.unwrapped.state.body_rates[2] <= -22.0  # CCW spins the other way
    assert np.linalg.norm(env.unwrapped.state.velocity[:2]) >= 0.5
    env = gym.make("SplitFlyer/Bicopter-v0")
    env.reset(seed=0)
    p = env.unwrapped.params
    assert 0.85 * p.omega_z_star <= env.unwrapped.state.body_rates[2] <= 1.15 * p.omega_z_star
    # the paper's phased flights start on the launch platform by default
    env = gym.make("SplitFlyer/Bicopter-v0", task="track", trajectory="circle")
    env.reset(seed=0)
    assert env.unwrapped.core.sim.on_platform[0]
    assert env.unwrapped.config.max_episode_steps == 2500


def test_params_and_read_only_state():
    env = gym.make("SplitFlyer/Bicopter-v0", module="ccw")
    env.reset(seed=0)
    u = env.unwrapped
    assert isinstance(u.params, BicopterParams) and u.params.spin_dir == -1
    assert isinstance(gym.make("SplitFlyer/Quadcopter-v0").unwrapped.params, QuadParams)
    s = u.state
    for name, shape in (("position", (3,)), ("velocity", (3,)), ("quaternion", (4,)), ("body_rates", (3,))):
        v = getattr(s, name)
        assert v.shape == shape
        with pytest.raises(ValueError):
            v[0] = 1.0  # read-only
        with pytest.raises(AttributeError):
            setattr(s, name, v)
    np.testing.assert_allclose(np.linalg.norm(s.quaternion), 1.0)
    before = s.position
    env.step(env.action_space.sample())
    assert not np.array_equal(before, s.position)  # a snapshot, not a live view


def test_termination_and_truncation():
    env = gym.make("SplitFlyer/Bicopter-v0", episode_length=0.2, action_type="motor")
    env.reset(seed=0)
    hover = env.unwrapped.core.a_hover.astype(np.float32)
    for k in range(20):
        _, _, term, trunc, info = env.step(hover)
        assert not term
        assert trunc == (k == 19)
    assert math.isclose(info["time"], 0.2)
    # motors off in the air: falls and crashes (terminated, not truncated)
    env = gym.make("SplitFlyer/Bicopter-v0", action_type="motor")
    env.reset(seed=0, options={"position": (0, 0, 1.5)})
    for _ in range(200):
        _, r, term, trunc, info = env.step(np.full(2, -1.0, np.float32))
        if term:
            break
    assert term and not trunc and info["crashed"]
    # leaving the arena
    env.reset(seed=0, options={"position": (1.45, 0, 1.0), "velocity": (2.0, 0, 0)})
    for _ in range(20):
        _, _, term, _, info = env.step(hover)
        if term:
            break
    assert term and info["out_of_arena"]
    # flipping
    env.reset(seed=0, options={"position": (0, 0, 2.0), "tilt": (math.pi / 2 + 0.2, 0.0)})
    _, _, term, _, info = env.step(hover)
    assert term and info["flipped"]


def test_reward_terms_bounded():
    env = gym.make("SplitFlyer/Bicopter-v0", action_type="motor", effort_weight=0.05, tilt_weight=0.1)
    env.reset(seed=0)
    for _ in range(50):
        _, r, term, trunc, info = env.step(env.action_space.sample())
        assert 0.0 < info["reward_tracking"] <= 1.0
        assert -4 * 0.05 <= info["reward_effort"] <= 0.0
        assert -2 * 0.1 <= info["reward_tilt"] <= 0.0
        if term:
            env.reset()
    env.reset(seed=0, options={"position": (0, 0, 1.0), "velocity": (0, 0, 0), "tilt": (0, 0)})
    _, r, *_ = env.step(env.unwrapped.core.a_hover.astype(np.float32))
    assert r > 0.9  # on the set point, upright, hover effort


def test_domain_randomization():
    assert DomainRandomization().mass == (0.9, 1.1)
    env = gym.make("SplitFlyer/Bicopter-v0", domain_randomization=True)
    masses, winds, lat = set(), [], set()
    for s in range(4):
        env.reset(seed=s)
        u = env.unwrapped
        masses.add(u.episode_params.mass)
        winds.append(np.linalg.norm(u.core.sim.wind[0]))
        lat.add(u.core.world_sensors[0].mocap_latency)
        assert u.params.mass == BicopterParams.cw().mass  # nominal untouched
        for _ in range(5):
            obs, *_ = env.step(env.action_space.sample())
            assert np.all(np.isfinite(obs))
    assert len(masses) == 4 and len(lat) == 4 and max(winds) > 0
    env = gym.make("SplitFlyer/Bicopter-v0", domain_randomization={"mass": (2.0, 2.0), "gust_std": (0.0, 0.0)})
    env.reset(seed=0)
    np.testing.assert_allclose(env.unwrapped.episode_params.mass, 2 * BicopterParams.cw().mass)
    with pytest.raises(ValueError, match="mass"):
        DomainRandomization(mass=(1.2, 1.0))
    q = gym.make("SplitFlyer/Quadcopter-v0", domain_randomization=True)
    q.reset(seed=0)
    assert q.unwrapped.episode_params.mass != QuadParams().mass


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_rgb_array_rendering_headless(env_id):
    env = gym.make(env_id, render_mode="rgb_array", render_size=(96, 80), task="track", trajectory="circle_loop")
    env.reset(seed=0)
    f0 = env.render()
    assert f0.dtype == np.uint8 and f0.shape == (80, 96, 3)
    for _ in range(5):
        env.step(env.action_space.sample())
    f1 = env.render()
    assert f1.shape == (80, 96, 3) and not np.array_equal(f0, f1)
    assert f1.std() > 5  # not a blank canvas
    env.close()


def test_human_render_mode_headless_warns_not_fails():
    env = gym.make("SplitFlyer/Bicopter-v0", render_mode="human", render_size=(48, 48))
    with pytest.warns(UserWarning, match="interactive"):
        env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()


def test_record_video(tmp_path):
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo

    env = gym.make("SplitFlyer/Bicopter-v0", render_mode="rgb_array", render_size=(64, 64), episode_length=0.1)
    env = RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        done = term or trunc
    env.close()
    assert list((tmp_path / "videos").glob("*.mp4"))


def test_nonfinite_state_terminates_without_raising():
    env = gym.make("SplitFlyer/Bicopter-v0", action_type="motor")
    env.reset(seed=0)
    env.unwrapped.core.sim.external_torque[0] = (1e308, 1e308, 0.0)  # blows the state up
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert term and info["nonfinite"] and r == 0.0
    assert np.all(np.isfinite(obs))  # the world is frozen at its last finite state
    obs, _ = env.reset()
    _, _, term, _, info = env.step(env.action_space.sample())
    assert not info["nonfinite"]


def test_bench_envs_runs():
    from splitflyer_env.bench_envs import bench_envs

    cases = (("single", "SplitFlyer/Bicopter-v0", {"action_type": "motor"}, None),
             ("vector", "SplitFlyer/Bicopter-v0", {"action_type": "motor"}, 8))
    rows = bench_envs(repeats=1, min_time=0.01, cases=cases)
    assert [label for label, _ in rows] == ["single", "vector"]
    assert all(rate > 0 for _, rate in rows)
