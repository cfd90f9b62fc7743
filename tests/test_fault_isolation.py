"""Fault isolation (issue 9, item 2): in a batch, a world that blows up never changes another.

Every action path (the compiled control period for ``motor`` / ``thrust_torque`` of both vehicles,
the bicopter residual's ground-station baseline, the quadcopter residual's compiled on-board loop)
in every autoreset mode: world ``BAD`` is made to blow up at step ``AT`` -- a huge external torque
(the state overflows), a NaN written into its state, or an absurd motor time constant (RK4
diverges through huge finite values) -- and the other worlds' observations, rewards, flags and
infos must be bit for bit those of the same run without the fault. The bad world must be
flagged (``terminated``, ``info["nonfinite"]``), reset cleanly and not be flagged again.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import splitflyer_env  # noqa: F401  (registers the ids)
from splitflyer_env import dynamics

PATHS = [
    ("SplitFlyer/Bicopter-v0", "motor"),
    ("SplitFlyer/Bicopter-v0", "thrust_torque"),
    ("SplitFlyer/Bicopter-v0", "residual"),
    ("SplitFlyer/Bicopter-v0", "residual_acceleration"),
    ("SplitFlyer/Quadcopter-v0", "motor"),
    ("SplitFlyer/Quadcopter-v0", "thrust_torque"),
    ("SplitFlyer/Quadcopter-v0", "residual"),
    ("SplitFlyer/Quadcopter-v0", "residual_acceleration"),
]
PATH_IDS = [f"{i.split('/')[1][:-3].lower()}-{a}" for i, a in PATHS]
MODES = [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED]
N, BAD, AT, STEPS = 4, 1, 6, 24
HEALTHY = [w for w in range(N) if w != BAD]


def _inject(core, fault: str) -> None:
    sim = core.sim
    if fault == "torque":
        sim.external_torque[BAD] = (1e308, -1e308, 0.0)
    elif fault == "nan_state":
        sim.state[BAD, 10] = np.nan
    elif fault == "motor_tau":
        sim.world_params[BAD, dynamics.WP_TAU] = 1e-7  # RK4 at 1 ms is unstable below ~0.3 ms
    elif fault == "tiny_force":  # not a fault: the negative control (it must change world BAD)
        sim.external_force[BAD] = (0.0, 0.0, 1e-6)
    else:
        raise AssertionError(fault)


def run(env_id, action_type, mode, fault=None, n=N):
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode,
                        action_type=action_type, sensor_noise=True, domain_randomization=True, task="track",
                        trajectory="random", episode_length=0.15)
    core = venv.unwrapped.core
    venv.reset(seed=0)
    rng = np.random.default_rng(1)
    steps = []
    for j in range(STEPS):
        a = np.clip(core.a_hover + 0.2 * rng.uniform(-1, 1, (n, core.act_dim)), -1, 1).astype(np.float32)
        if fault is not None and j == AT:
            _inject(core, fault)
        obs, rew, term, trunc, info = venv.step(a)
        steps.append(("step", obs, rew, term, trunc, info))
        done = term | trunc
        if mode == AutoresetMode.DISABLED and j == AT:
            done[BAD] = True  # the user resets the bad world (in the reference run too: same calls)
        if mode == AutoresetMode.DISABLED and done.any():
            obs, info = venv.reset(options={"reset_mask": done})
            steps.append(("reset", obs, None, None, None, info))
    venv.close()
    return steps


def _rows(x, worlds):
    return None if x is None else np.asarray(x)[worlds]


def assert_worlds_equal(ref, got, worlds):
    """Rows ``worlds`` of everything returned are bit for bit equal (infos: every key present in
    either run; a key's row is compared where either run's mask has it)."""
    assert len(ref) == len(got)
    for j, (r, g) in enumerate(zip(ref, got)):
        assert r[0] == g[0], f"call {j}: {r[0]} vs {g[0]}"
        for name, x, y in zip(("obs", "reward", "terminated", "truncated"), r[1:5], g[1:5]):
            if x is None:
                continue
            assert _rows(x, worlds).tobytes() == _rows(y, worlds).tobytes(), \
                f"call {j}: {name} of worlds {worlds} differ:\n{_rows(x, worlds)}\n{_rows(y, worlds)}"
        _assert_info_rows(r[5], g[5], worlds, f"call {j}: info")


def _assert_info_rows(a, b, worlds, path):
    for k in set(a) | set(b):
        if k.startswith("_"):
            continue
        n = len(a["_time"])
        mask_a = a.get("_" + k, np.zeros(n, bool))[worlds]
        mask_b = b.get("_" + k, np.zeros(n, bool))[worlds]
        np.testing.assert_array_equal(mask_a, mask_b, err_msg=f"{path}[_{k}]")
        if not mask_a.any():
            continue
        if isinstance(a[k], dict):
            _assert_info_rows(a[k], b[k], worlds, f"{path}[{k}]")
        elif a[k].dtype == object:
            for w in np.asarray(worlds)[mask_a]:
                assert a[k][w].tobytes() == b[k][w].tobytes(), f"{path}[{k}][{w}]"
        else:
            assert a[k][worlds].tobytes() == b[k][worlds].tobytes(), f"{path}[{k}] differs for worlds {worlds}"


_REFS: dict = {}


def reference(env_id, action_type, mode):
    key = (env_id, action_type, mode)
    if key not in _REFS:
        _REFS[key] = run(env_id, action_type, mode)
    return _REFS[key]


@pytest.mark.parametrize("fault", ["torque", "nan_state", "motor_tau"])
@pytest.mark.parametrize("mode", MODES, ids=[m.value for m in MODES])
@pytest.mark.parametrize("path", PATHS, ids=PATH_IDS)
def test_a_blown_up_world_changes_no_other_world(path, mode, fault):
    env_id, action_type = path
    ref = reference(env_id, action_type, mode)
    got = run(env_id, action_type, mode, fault)
    assert_worlds_equal(ref, got, HEALTHY)
    # the bad world: flagged at the step it blew up, then reset, then healthy again
    steps = [s for s in got if s[0] == "step"]
    _, _, rew, term, _, info = steps[AT]
    flags = info["final_info"] if mode == AutoresetMode.SAME_STEP else info
    assert term[BAD] and flags["nonfinite"][BAD] and rew[BAD] == 0.0
    assert not any(s[5]["nonfinite"][h] for s in steps for h in HEALTHY if "nonfinite" in s[5])
    after = steps[AT + 1:]
    if mode == AutoresetMode.NEXT_STEP:
        _, obs, rew, term, trunc, info = after[0]  # the autoreset step
        assert rew[BAD] == 0.0 and not term[BAD] and not trunc[BAD]
        after = after[1:]
    for _, obs, rew, _, _, info in after:
        assert np.all(np.isfinite(obs[BAD])) and np.isfinite(rew[BAD])
        assert not info.get("nonfinite", np.zeros(N, bool))[BAD], "the reset world was flagged again"
        if "final_info" in info:
            assert not info["final_info"]["nonfinite"][BAD]


@pytest.mark.parametrize("path", [PATHS[0], PATHS[5]], ids=[PATH_IDS[0], PATH_IDS[5]])
def test_negative_control_the_comparison_sees_a_changed_world(path):
    # a tiny push on world BAD changes world BAD (so the comparison above can fail) and only it
    env_id, action_type = path
    ref = reference(env_id, action_type, AutoresetMode.NEXT_STEP)
    got = run(env_id, action_type, AutoresetMode.NEXT_STEP, "tiny_force")
    assert_worlds_equal(ref, got, HEALTHY)
    with pytest.raises(AssertionError, match="differ"):
        assert_worlds_equal(ref, got, [BAD])


@pytest.mark.parametrize("path", [PATHS[1], PATHS[5]], ids=[PATH_IDS[1], PATH_IDS[5]])
def test_parallel_kernels_isolate_too(path):
    # from dynamics.PARALLEL_MIN_WORLDS worlds on, the compiled kernels run the worlds in threads
    env_id, action_type = path
    n = dynamics.PARALLEL_MIN_WORLDS
    ref = run(env_id, action_type, AutoresetMode.NEXT_STEP, n=n)
    got = run(env_id, action_type, AutoresetMode.NEXT_STEP, "torque", n=n)
    assert_worlds_equal(ref, got, [w for w in range(n) if w != BAD])
    assert got[AT][3][BAD] and got[AT][5]["nonfinite"][BAD]


@pytest.mark.filterwarnings("ignore:.*not within the observation space")  # the NaN world's last obs
def test_single_env_blow_up_in_the_onboard_loop():
    # the quadcopter residual's on-board loop: the env terminates, does not raise, resets cleanly
    env = gym.make("SplitFlyer/Quadcopter-v0", action_type="residual")
    env.reset(seed=0)
    env.unwrapped.core.sim.state[0, 11] = np.nan
    _, r, term, _, info = env.step(np.zeros(4))
    assert term and info["nonfinite"] and r == 0.0
    obs, _ = env.reset()
    obs, r, term, _, info = env.step(np.zeros(4))
    assert not info["nonfinite"] and not term and np.all(np.isfinite(obs))


def test_rig_step_onboard_completes_the_period_for_healthy_worlds():
    # the rig's contract, below the env: the period completes for every world, the bad world is
    # frozen and named once at the end
    from splitflyer_env.params import QuadParams
    from splitflyer_env.rig import FlightRig
    from splitflyer_env.sim import NonFiniteStateError

    def make():
        rig = FlightRig(QuadParams(), 3, rng=np.random.default_rng(0))
        rig.reset(position=(0, 0, 1), thrusts=np.full(4, QuadParams().hover_thrust_per_motor))
        return rig

    hover = np.full((3, 4), QuadParams().hover_thrust_per_motor)

    def law_nan_in_world_2(gyro, psi):
        cmd = hover.copy()
        cmd[2] = np.nan
        return cmd

    a, b = make(), make()
    a.step_onboard(lambda g, p: hover)
    b.sim.external_torque[0] = (1e308, 0.0, 0.0)
    with pytest.raises(NonFiniteStateError) as err:
        b.step_onboard(law_nan_in_world_2)
    assert sorted(err.value.worlds.tolist()) == [0, 2]
    np.testing.assert_array_equal(a.sim.state[1], b.sim.state[1])
    np.testing.assert_array_equal(a.sim.time[1], b.sim.time[1])
    assert np.all(np.isfinite(b.sim.state))  # frozen at their last finite state
    x2 = make().sim.state[2]
    np.testing.assert_array_equal(b.sim.state[2], x2)  # a NaN command: the world did not move
