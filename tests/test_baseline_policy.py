"""The built-in baseline as a one-line policy ``obs -> action`` on every single-agent env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import splitflyer_env  # noqa: F401  (registers the ids)
from splitflyer_env.envs import BaselinePolicy

FLIGHTS = {"SplitFlyer/Bicopter-v0": "circle", "SplitFlyer/Quadcopter-v0": "ellipse"}


def _fly(env_id, action_type, seed=0, policy=True, **kw):
    env = gym.make(env_id, task="track", trajectory=FLIGHTS[env_id], action_type=action_type, **kw)
    pol = BaselinePolicy(env)
    obs, _ = env.reset(seed=seed)
    pol.reset()
    err, steps = [], 0
    while True:
        a = pol(obs) if policy else np.zeros(env.action_space.shape, np.float32)
        obs, _, term, trunc, info = env.step(a)
        err.append(info["position_error"])
        steps += 1
        if term or trunc:
            return float(np.sqrt(np.mean(np.square(err)))), bool(term), steps


@pytest.mark.parametrize("env_id", list(FLIGHTS))
@pytest.mark.parametrize("action_type", ["thrust_torque", "motor"])
def test_baseline_policy_flies_the_paper_flight_like_the_residual_baseline(env_id, action_type):
    """Through obs -> action only, the paper's 25-s flight to its time limit, with an RMS position
    error within 35 % of the env's own baseline (residual action 0) on the same seed; negative
    control: action 0 of the same env (hover thrust, no feedback) does not track."""
    ref, term_ref, _ = _fly(env_id, "residual")
    rms, term, steps = _fly(env_id, action_type)
    assert not term_ref and not term and steps == 2500
    assert rms == pytest.approx(ref, rel=0.35), (rms, ref)
    open_loop, *_ = _fly(env_id, action_type, policy=False)
    assert open_loop > 2 * ref


def test_residual_policy_is_zero_and_batches_work():
    for vehicle, action_type, dim in (("Bicopter", "residual", 3), ("Bicopter", "residual_acceleration", 3),
                                      ("Quadcopter", "residual", 4), ("Quadcopter", "residual_acceleration", 3)):
        env = gym.make(f"SplitFlyer/{vehicle}-v0", action_type=action_type)
        obs, _ = env.reset(seed=0)
        np.testing.assert_array_equal(BaselinePolicy(env)(obs), np.zeros(dim, np.float32))
    n = 3
    venv = gym.make_vec("SplitFlyer/Quadcopter-v0", num_envs=n, vectorization_mode="vector_entry_point")
    pol = BaselinePolicy(venv)
    obs, _ = venv.reset(seed=1)
    for _ in range(200):
        a = pol(obs)
        assert a.shape == (n, 4) and a.dtype == np.float32
        obs, _, term, trunc, _ = venv.step(a)
        assert not term.any()
    # hover task: stays near its set point
    assert np.all(np.abs(obs[:, 0:3]) < 0.15)


def test_bad_input_is_named():
    env = gym.make("SplitFlyer/Bicopter-v0")
    pol = BaselinePolicy(env)
    with pytest.raises(ValueError, match=r"obs must have shape \(23,\)"):
        pol(np.zeros(5))
    with pytest.raises(ValueError, match="SplitFlyer single-agent env"):
        BaselinePolicy(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="two positive look-ahead"):
        BaselinePolicy(gym.make("SplitFlyer/Bicopter-v0", lookahead=(0.25,)))
