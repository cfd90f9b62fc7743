"""Re-docking schedules of splitflyer_v0: split, separate, come back and dock (midair_redock), and
start split, then dock (start_split_dock): the PettingZoo API, the docking event in the env (mode,
observation, reward, info), batched == single and snapshot restore through a docking."""

from __future__ import annotations

import numpy as np
import pytest
from _ma_oracle import ma_slots
from pettingzoo.test import parallel_api_test

from splitflyer_env import splitflyer_v0
from splitflyer_env.multiagent.core import DOCKING_BONUS
from splitflyer_env.multiagent.vector import SplitFlyerMultiAgentVectorEnv

AGENTS = ("bicopter_cw", "bicopter_ccw")
# the noiseless nominal mid-air re-docking of seed 3 docks (the baseline, residual action 0): found
# by running it (tests/test_redock.py below checks the step); most randomised arenas do not dock
SEED, KW = 3, dict(split="midair_redock", action_type="residual", sensor_noise=False)


def zeros(env):
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}


@pytest.mark.parametrize("split", ["midair_redock", "start_split_dock"])
def test_pettingzoo_api_on_the_redocking_schedules(split):
    parallel_api_test(splitflyer_v0.parallel_env(split=split, action_type="residual", max_episode_steps=200),
                      num_cycles=250)


def _fly_to_docking(env):
    obs, infos = env.reset(seed=SEED)
    seen_split = False
    for k in range(3000):
        prev = obs
        obs, rew, term, trunc, infos = env.step(zeros(env))
        seen_split |= infos[AGENTS[0]]["mode"] == "split"
        if seen_split and infos[AGENTS[0]]["mode"] == "docked":
            return k, prev, obs, rew, infos
        assert env.agents, "the episode ended before the docking"
    raise AssertionError("no docking")


def test_the_docking_event_in_the_env():
    """The mode goes docked -> split -> docked; at the docking step each agent gets the docking bonus
    (reward_docking, added to its reward), the observation's mode entry returns to 0 and the time to
    the split is -1 (none scheduled any more: no second split), ``redocked`` is set from then on; the
    world's body is the re-docked one (no attachment) and both boards fly the quadcopter law."""
    env = splitflyer_v0.parallel_env(**KW)
    k, prev, obs, rew, infos = _fly_to_docking(env)
    S = ma_slots("residual")
    for a in AGENTS:
        assert prev[a][S["mode"]][0] == 1.0 and obs[a][S["mode"]][0] == 0.0
        assert obs[a][S["tts"]][0] == -1.0
        assert infos[a]["reward_docking"] == DOCKING_BONUS and infos[a]["redocked"]
        assert rew[a] == pytest.approx(DOCKING_BONUS + infos[a]["reward_tracking"] + infos[a]["reward_effort"]
                                       + infos[a]["reward_tilt"], rel=1e-12)
    w = env.world
    assert w.docked[0] and not w.has_attachment[0]
    assert all(int(sw.mode[0]) == 0 for sw in env.core.software)  # QUAD
    obs, rew, term, trunc, infos = env.step(zeros(env))
    for a in AGENTS:
        assert infos[a]["reward_docking"] == 0.0 and infos[a]["redocked"] and infos[a]["mode"] == "docked"
    # flies on docked to the time limit, at the hover point (the docked reference)
    while env.agents:
        obs, rew, term, trunc, infos = env.step(zeros(env))
        assert not any(term.values())
    np.testing.assert_allclose(env.core.ref[0, 0, 0:3], KW.get("hover_position", (0.0, 0.0, 1.0)), atol=1e-12)


def test_no_docking_outside_the_return():
    """Negative control: the plain midair schedule never re-docks (no latch outside the re-docking
    schedules), even though its modules start their spread one above the other."""
    env = splitflyer_v0.parallel_env(split="midair", split_time=0.3, action_type="residual", sensor_noise=False)
    env.reset(seed=0)
    for _ in range(400):
        if not env.agents:
            break
        env.step(zeros(env))
        assert not (env.core.split_done_t[0] < env.core.time[0] and env.world.docked[0])
    assert not np.isfinite(env.core.dock_done_t[0]) and not env.core.redock


def test_batched_equals_single_through_a_docking():
    """Arena 1 of a batch of three (seeded so that it is the docking episode) equals the parallel env
    seeded the same, bit for bit, through its docking."""
    W = 3
    venv = SplitFlyerMultiAgentVectorEnv(W, **KW)
    obs, _ = venv.reset(seed=[5, SEED, 7])
    env = splitflyer_v0.parallel_env(**KW)
    o1, _ = env.reset(seed=SEED)
    docked_seen = False
    for _ in range(1500):
        obs, rew, term, trunc, info = venv.step(np.zeros((W, 2, 3)))
        if not env.agents:
            break
        o, r, *_ = env.step(zeros(env))
        for i, a in enumerate(AGENTS):
            expect = info["final_obs"][1, i] if info["reset"][1] else obs[1, i]  # same-step reset at the end
            np.testing.assert_array_equal(expect, o[a])
            assert rew[1, i] == np.float32(r[a])
        docked_seen |= bool(np.isfinite(env.core.dock_done_t[0]))
    assert docked_seen


def test_state_restore_through_a_docking():
    """A snapshot taken split, a few steps before the docking, replays it bit for bit (and in a copy)."""
    import copy

    env = splitflyer_v0.parallel_env(**KW)
    k, *_ = _fly_to_docking(env)
    env = splitflyer_v0.parallel_env(**KW)
    env.reset(seed=SEED)
    for _ in range(k - 5):
        env.step(zeros(env))
    snap = env.get_state()
    clone = copy.deepcopy(env)

    def run(e):
        out = []
        for _ in range(30):
            o, r, *_ = e.step(zeros(e))
            out.append(np.concatenate([o[a] for a in AGENTS] + [[r[a] for a in AGENTS]]))
        return np.array(out), bool(e.world.docked[0])

    ref, docked = run(env)
    assert docked
    env.set_state(snap)
    for e in (env, clone):
        got, d = run(e)
        np.testing.assert_array_equal(got, ref)
        assert d


def test_baseline_policy_follows_the_docking():
    """The obs-only BaselinePolicy (thrust_torque) through a re-docking schedule: its boards follow the
    mode entry (released at the split, back on the quadcopter law when the env re-docks) and the
    episode runs to its end; from observations alone it docks (seed 0, noiseless: found by running it,
    7 of seeds 0-19 dock)."""
    env = splitflyer_v0.parallel_env(split="start_split_dock", action_type="thrust_torque", sensor_noise=False)
    policy = splitflyer_v0.BaselinePolicy(env)
    obs, _ = env.reset(seed=0)
    policy.reset()
    docked_seen = False
    while env.agents:
        act = policy(obs)  # the policy reads this observation's mode entry
        if np.isfinite(env.core.dock_done_t[0]):
            docked_seen = True
            assert not any(policy.split.values())  # the boards saw the latch close
            assert all(int(sw.mode[0]) == 0 for sw in policy.software.values())
        obs, rew, term, trunc, infos = env.step(act)
    assert docked_seen and np.isfinite(env.core.dock_done_t[0])
