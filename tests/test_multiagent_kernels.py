"""The multi-agent core's compiled step against the world's own methods it stands in for: the
collision flags of ``MultiAgentTaskCore.evaluate`` (computed inside its kernel) equal
``SplitFlyerWorld.collisions`` on random layouts, docked and split, one and several robots an arena."""

from __future__ import annotations

import numpy as np
import pytest

from splitflyer_env.multiagent.core import MultiAgentTaskCore, make_multiagent_config
from splitflyer_env.task.terms import T_COLLISION


def _random_layout(core, rng, spread):
    """Every body somewhere in a small box (so that many overlap), robots docked or split at random,
    split modules alive or not."""
    wl = core.world
    R = core.R
    wl.quad.sim.state[:, 0:3] = rng.uniform(-spread, spread, (R, 3)) + [0.0, 0.0, 1.0]
    wl.modules.sim.state[:, 0:3] = rng.uniform(-spread, spread, (2 * R, 3)) + [0.0, 0.0, 1.0]
    docked = rng.random(R) < 0.4
    wl.docked[:] = docked
    wl.module_alive[:] = ~docked[:, None] & (rng.random((R, 2)) < 0.8)
    wl._sync_active()


@pytest.mark.parametrize("num_robots", [1, 2, 3])
def test_collision_flags_are_the_worlds(num_robots):
    cfg = make_multiagent_config(split="midair", num_robots=num_robots, robot_spacing=0.8, sensor_noise=False)
    core = MultiAgentTaskCore(cfg, 16)
    core.reset_worlds(np.arange(16), [np.random.default_rng(s) for s in range(16)])
    rng = np.random.default_rng(num_robots)
    seen = 0
    for _ in range(40):
        _random_layout(core, rng, 0.12)
        core.done[:] = False
        want = core.world.collisions(num_robots)  # before the step removes the modules that ended
        core.evaluate()
        flags = core.term_rows[..., T_COLLISION] > 0.0
        np.testing.assert_array_equal(flags, want)
        seen += int(flags.sum())
    assert seen > 0  # the layouts do collide


def test_collision_flags_negative_control():
    """Bodies far apart collide with nothing; two modules of one robot on one point collide."""
    cfg = make_multiagent_config(split="start_split", sensor_noise=False)
    core = MultiAgentTaskCore(cfg, 1)
    core.reset_worlds([0], [np.random.default_rng(0)])
    core.evaluate()
    assert not (core.term_rows[..., T_COLLISION] > 0.0).any()
    wl = core.world
    wl.modules.sim.state[1, 0:3] = wl.modules.sim.state[0, 0:3]
    core.done[:] = False
    core.evaluate()
    assert (core.term_rows[0, :, T_COLLISION] > 0.0).all()
