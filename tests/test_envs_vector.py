"""Native vector envs against N single envs, autoreset semantics, the SB3 adapter and a PPO smoke run."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import splitflyer_env  # noqa: F401  (registers the ids)
from splitflyer_env.envs import ENV_IDS, BicopterVectorEnv

N = 4


def _assert_infos_equal(a: dict, b: dict, path="info", rtol=0.0, atol=0.0):
    """Same keys, dtypes and masks; values equal (within rtol/atol for float arrays)."""
    assert set(a) == set(b), f"{path}: keys {sorted(a)} != {sorted(b)}"
    for k in a:
        if isinstance(a[k], dict):
            _assert_infos_equal(a[k], b[k], f"{path}[{k!r}]", rtol, atol)
        else:
            assert a[k].dtype == b[k].dtype, f"{path}[{k!r}] dtype {a[k].dtype} != {b[k].dtype}"
            if a[k].dtype.kind == "f":
                np.testing.assert_allclose(a[k], b[k], rtol=rtol, atol=atol, err_msg=f"{path}[{k!r}]")
            else:
                np.testing.assert_array_equal(a[k], b[k], err_msg=f"{path}[{k!r}]")


# every action type, the residual envs included, is exact between the batch and single envs (the
# residual baselines are compiled per-world laws: the same floats whatever the batch size)
EXACT = {"rtol": 0.0, "atol": 0.0}


def _episode_kwargs(**kw):
    # short episodes and throws with random actions: truncations and terminations at different steps
    return dict(episode_length=0.25, start="hand_throw", action_type="motor", **kw)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("dr", [False, True])
@pytest.mark.parametrize("action_type", ["motor", "residual", "residual_acceleration"])
def test_vector_env_equals_sync_vector_of_single_envs(env_id, dr, action_type):
    kw = _episode_kwargs(domain_randomization=dr)
    kw["action_type"] = action_type
    native = gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point", **kw)
    sync = gym.make_vec(env_id, num_envs=N, vectorization_mode="sync", **kw)
    assert type(native.unwrapped).__name__.endswith("VectorEnv") and native.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert sync.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    o1, i1 = native.reset(seed=11)
    o2, i2 = sync.reset(seed=11)
    np.testing.assert_array_equal(o1, o2)
    _assert_infos_equal(i1, i2)
    rng = np.random.default_rng(0)
    ended = 0
    for step in range(70):
        a = rng.uniform(-1, 1, native.action_space.shape).astype(np.float32)
        r1 = native.step(a)
        r2 = sync.step(a)
        for x, y, name in zip(r1[:4], r2[:4], ("obs", "reward", "terminated", "truncated")):
            assert x.dtype == y.dtype, name
            np.testing.assert_array_equal(x, y, err_msg=f"{name} at step {step}")
        _assert_infos_equal(r1[4], r2[4])
        ended += int(np.sum(r1[2] | r1[3]))
        if step == 35:  # a reset without seed continues every world's generator
            np.testing.assert_array_equal(native.reset()[0], sync.reset()[0])
    assert ended > N  # autoresets happened (several episodes per world)
    native.close()
    sync.close()


def test_world_i_is_a_single_env_seeded_s_plus_i():
    kw = dict(task="track", trajectory="random", domain_randomization=True)
    venv = gym.make_vec("SplitFlyer/Bicopter-v0", num_envs=3, **kw)
    obs, _ = venv.reset(seed=100)
    singles = [gym.make("SplitFlyer/Bicopter-v0", **kw) for _ in range(3)]
    for i, env in enumerate(singles):
        o, _ = env.reset(seed=100 + i)
        np.testing.assert_array_equal(o, obs[i])
    a = np.full((3, 3), 0.1, np.float32)
    for _ in range(30):
        obs, *_ = venv.step(a)
    for i, env in enumerate(singles):
        for _ in range(30):
            o, *_ = env.step(a[i])
        np.testing.assert_array_equal(o, obs[i])
        np.testing.assert_array_equal(env.unwrapped.state.position, venv.unwrapped.state.position[i])


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("action_type", ["motor", "residual", "residual_acceleration"])
def test_same_step_autoreset(env_id, action_type):
    kw = _episode_kwargs()
    kw["action_type"] = action_type  # sensor noise on: final and first observations are real samples
    native = gym.make_vec(env_id, num_envs=N, autoreset_mode="SameStep", **kw)
    sync = gym.make_vec(env_id, num_envs=N, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, **kw)
    assert native.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    np.testing.assert_array_equal(native.reset(seed=5)[0], sync.reset(seed=5)[0])
    close = EXACT
    rng = np.random.default_rng(1)
    finals = 0
    for step in range(60):
        a = rng.uniform(-1, 1, native.action_space.shape).astype(np.float32)
        o1, r1, t1, u1, i1 = native.step(a)
        o2, r2, t2, u2, i2 = sync.step(a)
        np.testing.assert_allclose(o1, o2, err_msg=f"obs at step {step}", **close)  # incl. reset observations
        np.testing.assert_allclose(r1, r2, **close)
        np.testing.assert_array_equal(t1, t2)
        np.testing.assert_array_equal(u1, u2)
        if "final_obs" in i2:
            finals += 1
            f1, f2 = i1.pop("final_obs"), i2.pop("final_obs")
            np.testing.assert_array_equal(i1["_final_obs"], i2["_final_obs"])
            for k in np.flatnonzero(i2["_final_obs"]):
                np.testing.assert_allclose(f1[k], f2[k], err_msg=f"final obs of world {k} at step {step}", **close)
        else:
            assert "final_obs" not in i1
        _assert_infos_equal(i1, i2, **close)
    assert finals > 0


@pytest.mark.parametrize("action_type", ["thrust_torque", "residual", "residual_acceleration"])
def test_disabled_autoreset_with_reset_mask(action_type):
    kw = _episode_kwargs()
    kw["action_type"] = action_type
    native = gym.make_vec("SplitFlyer/Bicopter-v0", num_envs=N, autoreset_mode=AutoresetMode.DISABLED, **kw)
    sync = gym.make_vec("SplitFlyer/Bicopter-v0", num_envs=N, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode.DISABLED}, **kw)
    assert native.metadata["autoreset_mode"] == AutoresetMode.DISABLED
    np.testing.assert_array_equal(native.reset(seed=9)[0], sync.reset(seed=9)[0])
    close = EXACT
    rng = np.random.default_rng(2)
    resets = 0
    for step in range(60):
        a = rng.uniform(-1, 1, native.action_space.shape).astype(np.float32)
        o1, r1, t1, u1, i1 = native.step(a)
        o2, r2, t2, u2, i2 = sync.step(a)
        np.testing.assert_allclose(o1, o2, err_msg=f"obs at step {step}", **close)
        np.testing.assert_allclose(r1, r2, **close)
        np.testing.assert_array_equal(t1 | u1, t2 | u2)
        _assert_infos_equal(i1, i2, **close)
        done = t1 | u1
        if done.any():
            resets += 1
            (o1, i1), (o2, i2) = (env.reset(options={"reset_mask": done.copy()}) for env in (native, sync))
            np.testing.assert_allclose(o1, o2, err_msg=f"obs after the partial reset at step {step}", **close)
            _assert_infos_equal(i1, i2, **close)
    assert resets > 0
    with pytest.raises(ValueError, match="reset_mask"):
        native.reset(options={"reset_mask": np.zeros(N, dtype=bool)})


def test_vector_env_bad_input_and_attributes():
    venv = BicopterVectorEnv(num_envs=3, action_type="motor")
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((3, 2), np.float32))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="actions must have shape"):
        venv.step(np.zeros((2, 2), np.float32))
    bad = np.zeros((3, 2), np.float32)
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"action\[2, 1\]"):
        venv.step(bad)
    with pytest.raises(ValueError, match="valid keyword arguments"):
        BicopterVectorEnv(num_envs=2, bogus=1)
    with pytest.raises(ValueError, match="autoreset_mode"):
        BicopterVectorEnv(num_envs=2, autoreset_mode="EveryOtherStep")
    assert venv.unwrapped.state.position.shape == (3, 3)
    assert venv.unwrapped.params.spin_dir == 1
    # per-world options: one row per world
    pos = np.array([[0, 0, 1.0], [0.5, 0, 1.0], [0, 0.5, 1.5]])
    venv.reset(seed=0, options={"position": pos})
    np.testing.assert_allclose(venv.state.position, pos)


def test_vector_rendering():
    venv = gym.make_vec("SplitFlyer/Bicopter-v0", num_envs=2, render_mode="rgb_array", render_size=(48, 40))
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and all(f.shape == (40, 48, 3) and f.dtype == np.uint8 for f in frames)


def test_sb3_adapter_same_step_semantics():
    pytest.importorskip("stable_baselines3")
    from splitflyer_env.vec_sb3 import make_sb3_vec_env

    venv = make_sb3_vec_env("SplitFlyer/Bicopter-v0", num_envs=N, seed=3, episode_length=0.1)
    obs = venv.reset()
    assert obs.shape == (N, 23) and obs.dtype == np.float32
    single = gym.make("SplitFlyer/Bicopter-v0", episode_length=0.1)
    o, _ = single.reset(seed=3 + 2)
    np.testing.assert_array_equal(obs[2], o)  # world i is seeded s + i
    a = np.zeros((N, 3), np.float32)
    ep_return = np.zeros(N)
    for _ in range(10):
        venv.step_async(a)
        obs, rew, dones, infos = venv.step_wait()
        ep_return += rew
        assert rew.dtype == np.float32 and dones.dtype == bool and len(infos) == N
    assert dones.all()  # 0.1 s episodes end at step 10 ...
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == (23,)
        # Monitor-style episode statistics: the summed rewards and the length of that episode
        assert info["episode"]["l"] == 10 and np.isfinite(info["episode"]["r"])
    np.testing.assert_allclose([i["episode"]["r"] for i in infos], ep_return, rtol=1e-6)
    o_reset, _ = single.reset()  # ... and were reset in the same step, as a single env continues
    assert not np.array_equal(obs[2], infos[2]["terminal_observation"])
    venv.seed(9)
    obs = venv.reset()
    np.testing.assert_array_equal(obs[0], single.reset(seed=9)[0])
    assert venv.get_attr("render_mode") == [None] * N
    assert venv.env_is_wrapped(gym.Wrapper) == [False] * N
    venv.close()


def test_sb3_groups_are_their_parts_side_by_side():
    """``make_sb3_vec_env(groups=...)``: world i of the whole is world i of its part, seeded as the whole
    (s + i), with that group's arguments: the same floats as the parts built alone."""
    pytest.importorskip("stable_baselines3")
    from splitflyer_env.vec_sb3 import ConcatSB3VecEnv, make_sb3_vec_env

    common = dict(episode_length=0.2, action_type="residual_acceleration", domain_randomization=True)
    whole = make_sb3_vec_env("SplitFlyer/Bicopter-v0", num_envs=5, seed=3,
                             groups=[{"physics": "report"}, {"physics": "full"}], **common)
    assert isinstance(whole, ConcatSB3VecEnv) and [p.num_envs for p in whole.parts] == [3, 2]  # 5 = 3 + 2
    a = make_sb3_vec_env("SplitFlyer/Bicopter-v0", num_envs=3, seed=3, physics="report", **common)
    b = make_sb3_vec_env("SplitFlyer/Bicopter-v0", num_envs=2, seed=6, physics="full", **common)
    wrong = make_sb3_vec_env("SplitFlyer/Bicopter-v0", num_envs=2, seed=6, physics="report", **common)
    obs, oa, ob, ow = whole.reset(), a.reset(), b.reset(), wrong.reset()
    np.testing.assert_array_equal(obs, np.concatenate([oa, ob]))
    rng = np.random.default_rng(0)
    differs = False
    for _ in range(25):  # past the 0.2 s episodes: the autoresets too
        act = rng.uniform(-1, 1, (5, 3)).astype(np.float32)
        obs, rew, done, infos = whole.step(act)
        (oa, ra, da, ia), (ob, rb, db, ib) = a.step(act[:3]), b.step(act[3:])
        ow, *_ = wrong.step(act[3:])
        np.testing.assert_array_equal(obs, np.concatenate([oa, ob]))
        np.testing.assert_array_equal(rew, np.concatenate([ra, rb]))
        np.testing.assert_array_equal(done, np.concatenate([da, db]))
        assert [set(i) for i in infos] == [set(i) for i in ia + ib]
        differs |= not np.array_equal(ob, ow)
    assert differs  # negative control: the second group's physics matters
    assert whole.get_attr("num_envs", indices=[0, 4]) == [3, 2]
    whole.seed(9)  # a new seed reaches each part's worlds as the whole's (s + i)
    np.testing.assert_array_equal(whole.reset()[3], make_sb3_vec_env(
        "SplitFlyer/Bicopter-v0", num_envs=1, seed=12, physics="full", **common).reset()[0])
    for bad, match in (({"physics": "full"}, "non-empty list"), ([], "non-empty list"),
                       ([{"physics": "report"}] * 6, "fewer than the 6 groups")):
        with pytest.raises(ValueError, match=match):
            make_sb3_vec_env("SplitFlyer/Bicopter-v0", num_envs=5, groups=bad)
    with pytest.raises(ValueError, match="share them"):
        ConcatSB3VecEnv([a, make_sb3_vec_env("SplitFlyer/Bicopter-v0", num_envs=1, action_type="motor")])


@pytest.mark.slow
def test_ppo_smoke_on_vector_env():
    pytest.importorskip("stable_baselines3")
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from splitflyer_env.vec_sb3 import make_sb3_vec_env

    torch.set_num_threads(1)
    venv = VecNormalize(VecMonitor(make_sb3_vec_env("SplitFlyer/Bicopter-v0", num_envs=8, seed=0, episode_length=1.0,
                                                    action_type="residual")))
    model = PPO("MlpPolicy", venv, n_steps=128, batch_size=256, n_epochs=2, seed=0, device="cpu", verbose=0,
                policy_kwargs=dict(net_arch=[32, 32], log_std_init=-2.0))
    model.learn(total_timesteps=3072)
    assert model.num_timesteps >= 3072
    assert len(model.ep_info_buffer) > 0  # episodes ended and were autoreset
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (8, 3) and np.all(np.isfinite(action))
    venv.close()
