"""Copies and state save / restore (issue 9, item 1): every id x action type, noise and
randomisation on, single and vector envs, through resets (with and without seed) and autoresets.

A clone (pickle, copy.deepcopy, cloudpickle) or a restored snapshot (get_state / set_state, into the
same env or into another env built with the same arguments) must continue exactly -- bit for bit
-- as the original. Each test runs the original's continuation as the reference, so a missed
piece of state (a random stream, a delay line, a controller integrator) shows up as a difference.
"""

from __future__ import annotations

import copy
import dataclasses
import pickle

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import splitflyer_env  # noqa: F401  (registers the ids)
from splitflyer_env import Simulator
from splitflyer_env.params import BicopterParams
from splitflyer_env.rig import FlightRig

VEHICLES = [("SplitFlyer/Bicopter-v0", {"module": "cw"}), ("SplitFlyer/Bicopter-v0", {"module": "ccw"}),
            ("SplitFlyer/Quadcopter-v0", {})]
VEHICLE_IDS = ["bicopter-cw", "bicopter-ccw", "quadcopter"]
ACTIONS = ["motor", "thrust_torque", "residual", "residual_acceleration"]
# random per-world references, noise, randomisation (gusts included), short episodes from a throw:
# terminations, truncations and (auto)resets within a few dozen steps
KW = dict(task="track", trajectory="random", start="hand_throw", sensor_noise=True, domain_randomization=True,
          episode_length=0.2)
N = 3


# ----------------------------------------------------------------------------- comparison
def assert_same(a, b, path="out"):
    """Bit-for-bit equality of nested step / reset results (arrays: dtype and bytes)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            assert_same(a[k], b[k], f"{path}[{k!r}]")
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), f"{path}: {a!r:.80} != {b!r:.80}"
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, path
        if a.dtype == object:
            for i, (x, y) in enumerate(zip(a, b)):
                assert_same(x, y, f"{path}[{i}]")
        else:
            assert a.tobytes() == b.tobytes(), f"{path} differs: {a!r} vs {b!r}"
    else:
        assert type(a) is type(b), f"{path}: {type(a)} != {type(b)}"
        assert a == b or (a != a and b != b), f"{path}: {a!r} != {b!r}"


# ----------------------------------------------------------------------------- drivers
def _actions(space_shape, n, seed):
    return np.random.default_rng(seed).uniform(-1, 1, (n, *space_shape)).astype(np.float32)


def drive_single(env, actions, seeded_reset_at=9, plain_reset_at=4):
    """Steps with resets: on every episode end, a reset() without seed at one step and a
    reset(seed=...) at another. Returns everything the env returned."""
    out = []
    for j, a in enumerate(actions):
        if j == plain_reset_at:
            out.append(env.reset())
        if j == seeded_reset_at:
            out.append(env.reset(seed=1234))
        r = env.step(a)
        out.append(r)
        if r[2] or r[3]:
            out.append(env.reset())
    return out


def drive_vector(venv, actions, seeded_reset_at=27, plain_reset_at=13):
    out = []
    for j, a in enumerate(actions):
        if j == plain_reset_at:
            out.append(venv.reset())
        if j == seeded_reset_at:
            out.append(venv.reset(seed=99))
        out.append(venv.step(a))
    return out


def make_single(env_id, extra, action_type, **kw):
    return gym.make(env_id, action_type=action_type, **extra, **KW, **kw)


def make_vector(env_id, extra, action_type, **kw):
    return gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point", action_type=action_type,
                        **extra, **KW, **kw)


def _warm_single(env, steps=7, seed=3):
    env.reset(seed=seed)
    for a in _actions(env.action_space.shape, steps, 5):
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()


def _warm_vector(venv, steps=20, seed=3):
    # 20 steps = the episode length: worlds end at the snapshot, their autoreset is pending
    venv.reset(seed=seed)
    for a in _actions(venv.single_action_space.shape, steps, 5)[:, None].repeat(N, 1):
        venv.step(a)


CLONERS = {
    "pickle": lambda e: pickle.loads(pickle.dumps(e)),
    "deepcopy": copy.deepcopy,
    "cloudpickle": lambda e: cloudpickle.loads(cloudpickle.dumps(e)),
}


# ----------------------------------------------------------------------------- single env
@pytest.mark.parametrize("method", list(CLONERS))
@pytest.mark.parametrize("action_type", ACTIONS)
@pytest.mark.parametrize("vehicle", VEHICLES, ids=VEHICLE_IDS)
def test_single_env_copies_continue_exactly(vehicle, action_type, method):
    env_id, extra = vehicle
    env = make_single(env_id, extra, action_type)
    _warm_single(env)
    actions = _actions(env.action_space.shape, 24, 11)
    clone = CLONERS[method](env)
    res = drive_single(clone, actions)  # the copy first: it must share nothing with the original
    ref = drive_single(env, actions)
    assert any(isinstance(r, tuple) and len(r) == 2 for r in ref), "the run must include resets"
    assert_same(ref, res, method)


@pytest.mark.parametrize("action_type", ACTIONS)
@pytest.mark.parametrize("vehicle", VEHICLES, ids=VEHICLE_IDS)
def test_single_env_snapshots_continue_exactly(vehicle, action_type):
    env_id, extra = vehicle
    env = make_single(env_id, extra, action_type)
    _warm_single(env)
    actions = _actions(env.action_space.shape, 24, 11)
    snap = env.unwrapped.get_state()
    other = make_single(env_id, extra, action_type)
    # reset first (gym.make's OrderEnforcing wrapper wants one) with another seed and start:
    # everything must come from the snapshot
    other.reset(seed=999, options={"start": "hover"})
    other.unwrapped.set_state(pickle.loads(pickle.dumps(snap)))
    res = drive_single(other, actions)
    ref = drive_single(env, actions)
    assert_same(ref, res, "snapshot into another env")
    # restore the same snapshot into the same env, twice: the snapshot is not used up
    for _ in range(2):
        env.unwrapped.set_state(snap)
        assert_same(ref, drive_single(env, actions), "set_state into the same env")


# ----------------------------------------------------------------------------- vector env
@pytest.mark.parametrize("method", list(CLONERS))
@pytest.mark.parametrize("action_type", ACTIONS)
@pytest.mark.parametrize("vehicle", VEHICLES, ids=VEHICLE_IDS)
def test_vector_env_copies_continue_exactly(vehicle, action_type, method):
    env_id, extra = vehicle
    venv = make_vector(env_id, extra, action_type)
    _warm_vector(venv)
    assert venv.unwrapped._prev_done.any(), "the copy should hold pending autoresets"
    actions = _actions(venv.action_space.shape, 36, 12)
    clone = CLONERS[method](venv)
    res = drive_vector(clone, actions)
    ref = drive_vector(venv, actions)
    assert_same(ref, res, method)


@pytest.mark.parametrize("action_type", ACTIONS)
@pytest.mark.parametrize("vehicle", VEHICLES, ids=VEHICLE_IDS)
def test_vector_env_snapshots_continue_exactly(vehicle, action_type):
    env_id, extra = vehicle
    venv = make_vector(env_id, extra, action_type)
    _warm_vector(venv)
    actions = _actions(venv.action_space.shape, 36, 12)
    snap = venv.unwrapped.get_state()
    other = make_vector(env_id, extra, action_type)  # never reset: everything comes from the snapshot
    other.unwrapped.set_state(cloudpickle.loads(cloudpickle.dumps(snap)))
    res = drive_vector(other, actions)
    ref = drive_vector(venv, actions)
    assert_same(ref, res, "snapshot into another env")
    venv.unwrapped.set_state(snap)
    assert_same(ref, drive_vector(venv, actions), "set_state into the same env")


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.DISABLED])
def test_vector_snapshot_in_other_autoreset_modes(mode):
    env_id, extra = VEHICLES[2]
    venv = make_vector(env_id, extra, "residual", autoreset_mode=mode)
    venv.reset(seed=0)
    acts = _actions(venv.action_space.shape, 40, 1)

    def run(v):
        out = []
        for a in acts:
            r = v.step(a)
            out.append(r)
            if mode == AutoresetMode.DISABLED and (r[2] | r[3]).any():
                out.append(v.reset(options={"reset_mask": r[2] | r[3]}))
        return out

    for a in acts[:15]:
        venv.step(a)
    snap = venv.unwrapped.get_state()
    clone = copy.deepcopy(venv)
    ref = run(venv)
    venv.unwrapped.set_state(snap)
    assert_same(ref, run(venv), "set_state")
    assert_same(ref, run(clone), "deepcopy")


def test_snapshot_before_the_first_reset_and_of_a_fixed_reference():
    # the hover task's precomputed reference table is a constant (not in the snapshot), the
    # launch platform and the snapshot of a never-reset env restore too
    env = gym.make("SplitFlyer/Bicopter-v0", action_type="thrust_torque", start="launch_platform",
                   domain_randomization=True)
    fresh = env.unwrapped.get_state()
    assert "table" not in fresh.core_state
    env.reset(seed=2)
    acts = _actions(env.action_space.shape, 30, 2)
    snap = env.unwrapped.get_state()
    ref = drive_single(env, acts)
    env.unwrapped.set_state(fresh)
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.step(acts[0])  # the restored env has not been reset, like the fresh one
    env.unwrapped.set_state(snap)
    assert_same(ref, drive_single(env, acts), "launch platform")


# ----------------------------------------------------------------------------- validation
def test_set_state_refuses_snapshots_of_other_envs():
    from splitflyer_env.envs.snapshot import EnvSnapshot

    bi = gym.make("SplitFlyer/Bicopter-v0", action_type="motor").unwrapped
    bi.reset(seed=0)
    snap = bi.get_state()
    x0 = bi.core.sim.state.copy()
    cases = [
        ("garbage", "EnvSnapshot", bi),
        (None, "EnvSnapshot", bi),
        ({"core": 1}, "EnvSnapshot", bi),
        (snap, "vehicle", gym.make("SplitFlyer/Quadcopter-v0", action_type="motor").unwrapped),
        (snap, "params", gym.make("SplitFlyer/Bicopter-v0", module="ccw", action_type="motor").unwrapped),
        (snap, "action_type", gym.make("SplitFlyer/Bicopter-v0", action_type="thrust_torque").unwrapped),
        (snap, "vector env", gym.make_vec("SplitFlyer/Bicopter-v0", num_envs=1, action_type="motor").unwrapped),
    ]
    for bad, words, target in cases:
        with pytest.raises(ValueError, match=words):
            target.set_state(bad)
    v3 = gym.make_vec("SplitFlyer/Bicopter-v0", num_envs=3, action_type="motor").unwrapped
    v3.reset(seed=0)
    vsnap = v3.get_state()
    with pytest.raises(ValueError, match="num_envs=3"):
        gym.make_vec("SplitFlyer/Bicopter-v0", num_envs=4, action_type="motor").unwrapped.set_state(vsnap)
    with pytest.raises(ValueError, match="autoreset_mode"):
        gym.make_vec("SplitFlyer/Bicopter-v0", num_envs=3, action_type="motor",
                     autoreset_mode=AutoresetMode.SAME_STEP).unwrapped.set_state(vsnap)
    with pytest.raises(ValueError, match="single env"):
        v3.set_state(snap)
    # a snapshot tampered with: the bad entry is named and nothing is changed
    core_state = dict(snap.core_state)
    core_state["obs"] = ("array", np.zeros((5, 5), dtype=np.float32))
    bad = dataclasses.replace(snap, core_state=core_state)
    bi.step(np.zeros(2))
    x1 = bi.core.sim.state.copy()
    assert not np.array_equal(x0, x1)
    with pytest.raises(ValueError, match=r"core\.obs has shape"):
        bi.set_state(bad)
    np.testing.assert_array_equal(bi.core.sim.state, x1)
    bi.set_state(snap)
    np.testing.assert_array_equal(bi.core.sim.state, x0)
    assert isinstance(snap, EnvSnapshot) and "bicopter" in repr(snap)


# ----------------------------------------------------------------------------- rendering, engine
def test_copies_drop_the_renderer_and_render_again():
    env = gym.make("SplitFlyer/Bicopter-v0", render_mode="rgb_array", render_size=(48, 48))
    env.reset(seed=0)
    env.step(env.action_space.sample())
    f0 = env.render()
    for clone in (copy.deepcopy(env), pickle.loads(pickle.dumps(env))):
        assert clone.unwrapped._renderer is None
        f1 = clone.render()
        assert f1.shape == f0.shape and f1.dtype == np.uint8
        clone.close()
    env.unwrapped.set_state(env.unwrapped.get_state())
    assert len(env.unwrapped._renderer.trail) == 0  # restored: the trail starts again
    env.close()


@pytest.mark.parametrize("copier", list(CLONERS.values()), ids=list(CLONERS))
def test_simulator_and_rig_copies_keep_their_array_views(copier):
    # the simulator's wind / external force / platform / diagnostics attributes are views into the
    # blocks the kernel reads; a copy whose views became independent arrays would ignore them
    rig = FlightRig(BicopterParams.cw(), 2, rng=np.random.default_rng(0))
    rig.reset(position=(0, 0, 1), body_rates=(0, 0, 30.0), thrusts=(0.12, 0.12))
    clone = copier(rig)
    for r in (rig, clone):
        r.sim.wind[0] = (1.0, 0.0, 0.0)
        r.sim.external_torque[1] = (0.0, 1e-4, 0.0)
        assert np.shares_memory(r.sim.wind, r.sim._ext) and np.shares_memory(r.sim.time, r.sim._diag)
        for _ in range(3):
            r.measure()
            r.step_motors(np.full((2, 2), 0.13))
    np.testing.assert_array_equal(rig.sim.state, clone.sim.state)
    np.testing.assert_array_equal(rig.sim.time, clone.sim.time)
    sim = copier(Simulator(BicopterParams.cw(), 1))
    sim.external_force[0] = (0.0, 0.0, 1.0)
    assert sim._ext[0, 3:6].tolist() == [0.0, 0.0, 1.0]
