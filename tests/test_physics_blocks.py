"""The structure-of-arrays block path of the physics kernel equals ``step_world`` bit for bit.

:func:`splitflyer_env.dynamics.step_worlds` steps worlds ``BLOCK`` at a time, vectorised across
worlds (:func:`~splitflyer_env.dynamics.step_block`); ``step_world`` is the per-world kernel it
must reproduce exactly: same state, diagnostics, status and platform rows after every call, in
every regime the block models (contact, both ground-effect laws, wind and external wrenches,
per-world parameters, blow-ups, every optional effect of ``PhysicsModel``) and those it hands to
``step_world`` (launch platform, inactive worlds), for full and partial blocks, serial and parallel
builds.
"""

from __future__ import annotations

import numba as nb
import numpy as np
import pytest

from splitflyer_env import dynamics as d
from splitflyer_env.params import BicopterParams, PhysicsModel, QuadParams
from splitflyer_env.sim import Simulator


@nb.njit(error_model="numpy")
def _one_by_one(x, u, n_steps, wp, gp, feet, ext, plat, diag, status, active):
    """The kernel as it was before the block path: step_world for every active world."""
    for w in range(x.shape[0]):
        status[w] = d.STATUS_OK
        diag[w, d.DG_IMPACT] = 0.0
        if active[w] == 0:
            continue
        d.step_world(w, x[w], u[w], n_steps, wp, gp, feet, ext, plat, diag, status)
    return d.count_nonfinite(status)


def _worlds(vehicle, ge_model, full, n, seed):
    """``n`` worlds in mixed regimes: resting in and above contact, low and high, tilted, spinning."""
    rng = np.random.default_rng(seed)
    p = BicopterParams.cw() if vehicle == "bicopter" else QuadParams()
    kw = {} if ge_model is None else dict(ground_effect=True, ground_effect_model=ge_model)
    sim = Simulator(p, n, physics=PhysicsModel.full() if full else None, **kw)
    x = sim.state
    x[:, 0:2] = rng.normal(0, 1, (n, 2))
    x[:, 2] = rng.choice([-0.01, 0.0, 0.02, 0.05, 0.3, 1.5], n) + rng.normal(0, 0.005, n)
    x[:, 3:6] = rng.normal(0, 1.5, (n, 3))
    q = rng.normal(0, 1, (n, 4))
    q[:, 0] += 3 * rng.random(n)
    x[:, 6:10] = q / np.linalg.norm(q, axis=1, keepdims=True)
    x[:, 10:13] = rng.normal(0, 3, (n, 3))
    x[:, 12] += rng.normal(0, 30, n)
    nr = sim.num_rotors
    x[:, 13:] = p.weight / nr * rng.uniform(0.3, 1.7, (n, nr))
    sim._ext[:] = rng.normal(0, 0.3, sim._ext.shape) * (rng.random((n, 1)) < 0.5)
    for col, lo, hi in ((d.WP_MASS, 0.8, 1.2), (d.WP_DH, 0.5, 1.5), (d.WP_TAU, 0.5, 1.5)):
        sim.world_params[:, col] *= rng.uniform(lo, hi, n)
    on = rng.random(n) < 0.2
    sim._plat[on, d.PL_ON] = 1.0
    sim._plat[on, d.PL_TARGET] = 10.0
    x[on, 2] = 0.0
    sim.active[rng.random(n) < 0.15] = 0
    if n > 3:
        x[n - 1, 3] = 1e6  # blows up in its first step
        sim.active[n - 1] = 1
        sim._plat[n - 1, d.PL_ON] = 0.0
    u = p.weight / nr * rng.uniform(0.0, 2.5, (n, nr))
    return sim, u


def _run(kernel, sim, u, calls=12, n_steps=5):
    x, ext, plat, diag, status = sim.state.copy(), sim._ext.copy(), sim._plat.copy(), sim._diag.copy(), sim._status.copy()
    out = []
    for _ in range(calls):
        r = kernel(x, u, n_steps, sim.world_params, sim._gp, sim.feet, ext, plat, diag, status, sim.active)
        out.append((r, x.copy(), diag.copy(), status.copy(), plat.copy()))
    return out


def _assert_same(ref, got):
    for a, b in zip(ref, got, strict=True):
        assert a[0] == b[0]
        for i in range(1, 5):
            np.testing.assert_array_equal(a[i], b[i])


@pytest.mark.parametrize("vehicle", ["bicopter", "quadcopter"])
@pytest.mark.parametrize("ge_model", [None, "crazyflie_fit", "cheeseman_bennett"])
@pytest.mark.parametrize("n", [1, 7, 8, 13, 40])
def test_blocks_equal_step_world(vehicle, ge_model, n):
    sim, u = _worlds(vehicle, ge_model, False, n, seed=n)
    ref = _run(_one_by_one, sim, u)
    if n >= 8:
        # the regimes the block must reproduce occur: contact (an impact), a blow-up, the platform
        assert ref[-1][2][:, d.DG_IMPACT].max() > 0 or ref[0][2][:, d.DG_IMPACT].max() > 0
        assert ref[-1][0] >= 1
        assert sim._plat[:, d.PL_ON].any()
    _assert_same(ref, _run(d.step_worlds_serial, sim, u))
    _assert_same(ref, _run(d.step_worlds_parallel, sim, u))


@pytest.mark.parametrize("vehicle", ["bicopter", "quadcopter"])
@pytest.mark.parametrize("n", [8, 29])
def test_blocks_equal_step_world_full_model(vehicle, n):
    """Every PhysicsModel effect on: rotor momentum (the momentum form), speed-scaled drag, asymmetric lag,
    Cheeseman-Bennett ground effect, release with ground effect (platform worlds)."""
    sim, u = _worlds(vehicle, "cheeseman_bennett", True, n, seed=100 + n)
    assert sim._gp[d.GP_ROTOR_INERTIA] and sim._gp[d.GP_ROTOR_DRAG] and sim._gp[d.GP_ASYM_LAG]
    ref = _run(_one_by_one, sim, u)
    _assert_same(ref, _run(d.step_worlds_serial, sim, u))
    _assert_same(ref, _run(d.step_worlds_parallel, sim, u))


def test_block_comparison_can_fail():
    """Negative control: the comparison sees a one-ulp change of one world's mass."""
    sim, u = _worlds("bicopter", None, False, 16, seed=5)
    sim.active[:] = 1
    sim._plat[:, d.PL_ON] = 0.0
    ref = _run(_one_by_one, sim, u)
    sim.world_params[9, d.WP_MASS] = np.nextafter(sim.world_params[9, d.WP_MASS], np.inf)
    with pytest.raises(AssertionError):
        _assert_same(ref, _run(d.step_worlds_serial, sim, u))


def test_step_block_itself():
    """step_block called directly on one full block of lanes gives step_world's floats (so the tests
    above do not pass by step_worlds handing every world to step_world), in a scratch full of NaN
    (nothing is read before it is written)."""
    assert d.SOA_SIZE == d.SOA_ROWS * d.BLOCK
    sim, u = _worlds("quadcopter", "crazyflie_fit", False, d.BLOCK, seed=6)
    sim.active[:] = 1
    sim._plat[:, d.PL_ON] = 0.0
    ref = _run(_one_by_one, sim, u, calls=1, n_steps=20)[0]
    x, diag, status, plat = sim.state.copy(), sim._diag.copy(), sim._status.copy(), sim._plat.copy()
    S = np.full(d.SOA_SIZE, np.nan)
    d.step_block(np.arange(d.BLOCK, dtype=np.int64), d.BLOCK, x, u, 20, sim.world_params, sim._gp, sim.feet,
                 sim._ext, plat, diag, status, S)
    np.testing.assert_array_equal(x, ref[1])
    np.testing.assert_array_equal(diag, ref[2])
    np.testing.assert_array_equal(status, ref[3])
    assert not np.isnan(S[d._R_X * d.BLOCK:(d._R_X + 1) * d.BLOCK]).any()  # the lanes went through the scratch


@nb.njit(error_model="numpy")
def _period_loaded_once(x, us, n_steps, wp, gp, feet, ext, plat, diag, status, active):
    """A control period as the rig's runs it: each block's lanes loaded once (block_lanes,
    block_load), then one block_steps per tick with that tick's commands ``us[t]``."""
    n = x.shape[0]
    for b in range((n + d.BLOCK - 1) // d.BLOCK):
        S, ws, lane, on_lane = d.block_scratch(n)
        nw = d.block_worlds(b, n, active, status, diag, ws)
        nl = d.block_lanes(ws, nw, x, feet, plat, lane, on_lane)
        if nl > 0:
            d.block_load(lane, x, wp, ext, S)
        for t in range(us.shape[0]):
            d.block_steps(ws, nw, lane, on_lane, nl, x, us[t], n_steps, wp, gp, feet, ext, plat, diag, status, S)
    return d.count_nonfinite(status)


@nb.njit(error_model="numpy")
def _period_one_by_one(x, us, n_steps, wp, gp, feet, ext, plat, diag, status, active):
    for w in range(x.shape[0]):
        status[w] = d.STATUS_OK
        diag[w, d.DG_IMPACT] = 0.0
    for t in range(us.shape[0]):
        for w in range(x.shape[0]):
            if active[w] != 0:
                d.step_world(w, x[w], us[t, w], n_steps, wp, gp, feet, ext, plat, diag, status)
    return d.count_nonfinite(status)


@pytest.mark.parametrize("vehicle,full,n", [("bicopter", False, 13), ("quadcopter", False, 24),
                                            ("bicopter", True, 16), ("quadcopter", True, 2)])
def test_lanes_loaded_once_per_period(vehicle, full, n):
    """Lanes loaded once and stepped tick after tick under new commands (the rig's control period)
    equal step_world tick by tick: the lanes' state kept in the scratch between ticks, a world
    launched from its platform during the period (it stays off the lanes), a lane that blows up in
    one tick stepped again from its frozen state at the next, each tick's time and impact."""
    sim, u = _worlds(vehicle, "crazyflie_fit", full, n, seed=40 + n)
    sim._plat[:, d.PL_TARGET] = 0.0  # the platform worlds launch in the first tick
    rng = np.random.default_rng(n)
    us = u[None] * rng.uniform(0.5, 1.5, (4, n, 1))
    if n > 3:
        assert sim._plat[:, d.PL_ON].any()
    outs = []
    for kernel in (_period_one_by_one, _period_loaded_once):
        x, ext, plat, diag, status = (sim.state.copy(), sim._ext.copy(), sim._plat.copy(), sim._diag.copy(),
                                      sim._status.copy())
        runs = []
        for _ in range(3):
            r = kernel(x, us, 5, sim.world_params, sim._gp, sim.feet, ext, plat, diag, status, sim.active)
            runs.append((r, x.copy(), diag.copy(), status.copy(), plat.copy()))
        outs.append(runs)
    _assert_same(*outs)
    if n > 3:
        assert outs[0][0][0] >= 1  # a blow-up occurred
        launched = (sim._plat[:, d.PL_ON] > 0) & (outs[0][-1][4][:, d.PL_ON] == 0)
        assert launched.any()  # and a platform world launched during the periods
    # negative control: the same loop with the command of tick 0 held differs
    x = sim.state.copy()
    _period_loaded_once(x, us[:1].repeat(4, axis=0), 5, sim.world_params, sim._gp, sim.feet, sim._ext.copy(),
                        sim._plat.copy(), sim._diag.copy(), sim._status.copy(), sim.active)
    assert not np.array_equal(x, outs[1][0][1])
