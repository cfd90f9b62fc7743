"""``SplitFlyerWorld.measure``'s compiled path (one call for both rigs, the noise drawn from the
per-world streams inside it) against its path through ``FlightRig.measure`` (each rig's sample,
then the module views): the same views, rig states and streams bit for bit, every robot or some,
docked, split and with modules removed; and a world built with a plain generator takes the rig
path (nothing to draw from)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from splitflyer_env.multiagent.core import MultiAgentTaskCore, make_multiagent_config
from splitflyer_env.world import SplitFlyerWorld

_VIEW_FIELDS = ("position", "velocity", "rotation", "xi", "gyro", "psi", "psi_boards")
_RIG_ARRAYS = ("_heads", "_pos_buf", "_rot_buf", "_psi_hist", "_psi", "_last_pos", "_vel", "_fresh", "_gyro")


def _assert_same(a: SplitFlyerWorld, b: SplitFlyerWorld, where: str) -> None:
    va, vb = a._views, b._views
    for f in _VIEW_FIELDS:
        np.testing.assert_array_equal(getattr(va, f), getattr(vb, f), err_msg=f"{where}: view {f}")
    np.testing.assert_array_equal(a._qbuf, b._qbuf, err_msg=f"{where}: _qbuf")
    np.testing.assert_array_equal(a._mbuf, b._mbuf, err_msg=f"{where}: _mbuf")
    for rig in ("quad", "modules"):
        ra, rb = getattr(a, rig), getattr(b, rig)
        for name in _RIG_ARRAYS:
            np.testing.assert_array_equal(getattr(ra, name), getattr(rb, name), err_msg=f"{where}: {rig}.{name}")
        np.testing.assert_array_equal(ra.rng.state, rb.rng.state, err_msg=f"{where}: {rig} streams")


def _pair(split, num_robots, worlds):
    kw = dict(split_time=0.1) if split == "midair" else {}
    cfg = make_multiagent_config(split=split, num_robots=num_robots, action_type="thrust_torque", robot_spacing=0.8,
                                 **kw)
    a = MultiAgentTaskCore(cfg, worlds)
    a.reset_worlds(np.arange(worlds), [np.random.default_rng(s) for s in range(worlds)])
    a.sense()
    b = copy.deepcopy(a)
    b.world._ms_plan = None  # the path through FlightRig.measure
    assert a.world._ms_plan is not None
    return a, b


@pytest.mark.parametrize("split,num_robots", [("midair", 1), ("midair", 3), ("start_split", 2), ("never", 2)])
def test_compiled_measure_is_the_rigs(split, num_robots):
    a, b = _pair(split, num_robots, 3)
    rng = np.random.default_rng(0)
    R = a.R
    seen_split = seen_removed = 0
    for t in range(40):
        u = 0.3 * rng.uniform(-1, 1, (R, 2, a.act_dim))
        for c in (a, b):
            c.act(u)
            c.evaluate()
        if t == 15 and split != "never":  # some modules leave the simulation (as after a crash)
            for c in (a, b):
                c.world.remove_modules([0], [1])
        before = a.world._views.position.copy()
        for c in (a, b):
            c.sense()
        _assert_same(a.world, b.world, f"step {t}")
        # a new sample (noise on; the first one after the reset is the delay line's reset sample again)
        assert t == 0 or not np.array_equal(before, a.world._views.position)
        if t % 7 == 3:  # some robots only, as after a reset of some arenas
            robots = np.flatnonzero(rng.random(R) < 0.5)
            for c in (a, b):
                c.world.measure(robots)
            _assert_same(a.world, b.world, f"step {t}, robots {robots.tolist()}")
        seen_split += int((~a.world.docked).sum())
        seen_removed += int((~a.world.docked[:, None] & ~a.world.module_alive).sum())
    if split != "never":
        assert seen_split > 0 and seen_removed > 0


def test_measure_of_some_robots_leaves_the_others():
    """Negative control of the row selection: measure(robots) samples only those robots' bodies."""
    a, _ = _pair("start_split", 2, 2)
    wl = a.world
    wl.measure()  # past the delay line's reset fill (its next sample is the reset one again)
    v0 = {f: getattr(wl._views, f).copy() for f in _VIEW_FIELDS}
    heads = wl.modules._heads.copy()
    wl.measure([1])
    rows = wl.rows([1])
    others = np.setdiff1d(np.arange(2 * a.R), rows)
    np.testing.assert_array_equal(wl.modules._heads[others], heads[others])
    assert (wl.modules._heads[rows] != heads[rows]).all()
    for f in ("position", "rotation"):
        np.testing.assert_array_equal(getattr(wl._views, f)[[0, 2, 3]], v0[f][[0, 2, 3]])
        assert not np.array_equal(getattr(wl._views, f)[1], v0[f][1])


def test_plain_generator_world_uses_the_rig_path():
    wl = SplitFlyerWorld(num_robots=2, quad_rng=np.random.default_rng(0), module_rng=np.random.default_rng(1))
    assert wl._ms_plan is None
    wl.quad.reset(None)
    m = wl.measure()
    assert m.position.shape == (2, 2, 3) and np.isfinite(m.position).all()
    np.testing.assert_array_equal(m.position[:, 0], m.position[:, 1])  # docked: one body's mocap


@pytest.mark.parametrize("action_type", ["motor", "thrust_torque"])
def test_control_period_plan_is_the_rigs(action_type):
    """The world's control period through its plans (small batches) against FlightRig's own call:
    the same states bit for bit, docked and split; a non-finite command refused by both, naming it."""
    cfg = make_multiagent_config(split="midair", split_time=0.1, action_type=action_type)
    a = MultiAgentTaskCore(cfg, 2)
    a.reset_worlds(np.arange(2), [np.random.default_rng(s) for s in range(2)])
    a.sense()
    b = copy.deepcopy(a)
    assert all(p is not None for p in a.world._period_plans)
    b.world._period_plans = (None, None)  # FlightRig._run
    rng = np.random.default_rng(1)
    for t in range(30):
        u = 0.2 * rng.uniform(-1, 1, (a.R, 2, a.act_dim))
        for c in (a, b):
            c.act(u)
            c.evaluate()
            c.sense()
        for rig in ("quad", "modules"):
            np.testing.assert_array_equal(getattr(a.world, rig).sim.state, getattr(b.world, rig).sim.state,
                                          err_msg=f"step {t}: {rig}")
            np.testing.assert_array_equal(getattr(a.world, rig)._gyro, getattr(b.world, rig)._gyro)
        np.testing.assert_array_equal(a.obs, b.obs)
    assert not a.world.docked.any()  # both rigs were stepped
    bad = np.full((a.R, 2, 2), np.nan)
    for c in (a, b):
        with pytest.raises(ValueError, match="non-finite"):
            c.world.step_motors(bad)
