"""``start=(kind, ...)``: each episode draws its start kind uniformly from the listed ones."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import splitflyer_env  # noqa: F401  (registers the ids)

BI = "SplitFlyer/Bicopter-v0"
KW = dict(task="track", trajectory="random", action_type="residual")


def test_each_episode_draws_one_of_the_kinds_and_starts_as_it():
    """About half of the episodes start on the launch platform (on the floor, the platform's 10 rad/s
    spin) and half in hover (in the air near Omega_z*); negative control: a single kind never mixes."""
    env = gym.make(BI, start=("hover", "launch_platform"), **KW)
    core = env.unwrapped.core
    kinds = []
    for seed in range(60):
        env.reset(seed=seed)
        s = env.unwrapped.state
        kind = core.start_names[0]
        kinds.append(kind)
        if kind == "launch_platform":
            assert core.sim.on_platform[0] and s.position[2] < 0.05 and abs(s.body_rates[2]) == pytest.approx(10.0)
        else:
            assert not core.sim.on_platform[0] and s.position[2] > 0.25 and abs(s.body_rates[2]) > 25.0
    n_plat = kinds.count("launch_platform")
    assert 18 <= n_plat <= 42, n_plat  # binomial(60, 1/2): 99.9 % within
    single = gym.make(BI, start="hover", **KW)
    for seed in range(10):
        single.reset(seed=seed)
        assert single.unwrapped.core.start_names[0] == "hover"


def test_mixture_is_seeded_per_world_and_reset_option_overrides_it():
    n = 6
    venv = gym.make_vec(BI, num_envs=n, vectorization_mode="vector_entry_point", start=["hover", "launch_platform"], **KW)
    obs, _ = venv.reset(seed=3)
    for w in range(n):
        env = gym.make(BI, start=("hover", "launch_platform"), **KW)
        o, _ = env.reset(seed=3 + w)
        np.testing.assert_array_equal(o, obs[w])
    env = gym.make(BI, start=("hover", "launch_platform"), **KW)
    for seed in range(8):
        env.reset(seed=seed, options={"start": "hover"})
        assert env.unwrapped.core.start_names[0] == "hover"


@pytest.mark.parametrize("bad, match", [(("hover", "bogus"), "got 'bogus'"), ((), "distinct start kinds"),
                                        (("hover", "hover"), "distinct start kinds"), (("hover", None), "start kinds")])
def test_bad_mixture_is_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        gym.make(BI, start=bad, **KW)
