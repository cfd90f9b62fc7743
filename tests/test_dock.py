"""The docking latch and the inelastic merge (splitflyer_env.dock): conservation laws, the inverse
of the split, each latch condition at its tolerance with a negative control."""

from __future__ import annotations

import math

import numpy as np
import pytest

from splitflyer_env import QuadParams
from splitflyer_env.dock import (
    LATCH_CONDITIONS,
    LatchParams,
    dock_module_states,
    kinetic_energy,
    latch_conditions,
    redocked_params,
)
from splitflyer_env.sim import quat_from_euler, quat_to_rot
from splitflyer_env.split import split_quad_state

QP = redocked_params(QuadParams())


def _quad_state(rng, n=6, still=False):
    x = np.zeros((n, 17))
    x[:, 0:3] = rng.uniform(-1, 1, (n, 3)) + [0, 0, 1.5]
    x[:, 6:10] = quat_from_euler(*rng.uniform(-0.3, 0.3, (2, n)), rng.uniform(-math.pi, math.pi, n))
    if not still:
        x[:, 3:6] = rng.uniform(-1, 1, (n, 3))
        x[:, 10:13] = rng.uniform(-3, 3, (n, 3))
    x[:, 13:17] = rng.uniform(0.05, 0.2, (n, 4))
    return x


def _momenta(states, bodies):
    """Total linear momentum and angular momentum about the origin of rigid bodies (world frame)."""
    P, L = 0.0, 0.0
    for x, (m, I) in zip(states, bodies):
        R = quat_to_rot(x[:, 6:10] / np.linalg.norm(x[:, 6:10], axis=1, keepdims=True))
        P = P + m * x[:, 3:6]
        L = L + np.einsum("nij,jk,nk->ni", R, I, x[:, 10:13]) + m * np.cross(x[:, 0:3], x[:, 3:6])
    return P, L


def _energy(states, bodies):
    E = 0.0
    for x, (m, I) in zip(states, bodies):
        R = quat_to_rot(x[:, 6:10] / np.linalg.norm(x[:, 6:10], axis=1, keepdims=True))
        E = E + kinetic_energy(m, x[:, 3:6], I, R, x[:, 10:13])
    return E


MODULES = [(QP.cw.mass, QP.cw.inertia_matrix), (QP.ccw.mass, QP.ccw.inertia_matrix)]
DOCKED = [(QP.mass, QP.inertia_matrix)]


def test_split_then_dock_returns_the_docked_state():
    """A split of the two-module body followed at once by a docking gives the state back, moving and
    spinning or at rest (the merge is the inverse of the split); negative control: a module spun up
    in between changes the docked state."""
    rng = np.random.default_rng(0)
    for still in (True, False):
        x = _quad_state(rng, still=still)
        s = split_quad_state(x, QP)
        back = dock_module_states(s.cw, s.ccw, QP)
        np.testing.assert_allclose(back[:, 0:6], x[:, 0:6], atol=1e-12)
        np.testing.assert_allclose(np.abs(np.sum(back[:, 6:10] * x[:, 6:10], axis=1)), 1.0, atol=1e-12)  # same attitude
        np.testing.assert_allclose(back[:, 10:17], x[:, 10:17], atol=1e-10)
    # negative control: one module spun up before the latch, the docked body turns (the state differs)
    b = s.ccw.copy()
    b[:, 12] += 1.0
    assert np.abs(dock_module_states(s.cw, b, QP)[:, 10:13] - x[:, 10:13]).max() > 0.1
    # the body with the attachment is not what re-docks (the attachment fell at the split)
    with pytest.raises(ValueError, match="no attachment"):
        dock_module_states(s.cw, s.ccw, QuadParams())


def test_docking_conserves_momenta_and_loses_energy():
    """Counter-rotating modules (+35 / -35 rad/s about their thrust axes) with a closing speed, in the
    docked configuration: linear and angular momentum (about the origin) are conserved by the merge,
    kinetic energy drops (the clutch absorbs the relative spin); equal modules dock near zero yaw
    rate."""
    rng = np.random.default_rng(1)
    x = _quad_state(rng, still=True)
    s = split_quad_state(x, QP)
    a, b = s.cw.copy(), s.ccw.copy()
    a[:, 12], b[:, 12] = 35.0, -35.0
    a[:, 3:6] += rng.uniform(-0.1, 0.1, (len(a), 3))
    b[:, 3:6] += rng.uniform(-0.1, 0.1, (len(a), 3))
    d = dock_module_states(a, b, QP)
    P0, L0 = _momenta([a, b], MODULES)
    P1, L1 = _momenta([d], DOCKED)
    np.testing.assert_allclose(P1, P0, atol=1e-15)
    np.testing.assert_allclose(L1, L0, atol=1e-15)
    E0, E1 = _energy([a, b], MODULES), _energy([d], DOCKED)
    assert np.all(E1 < E0) and np.all(E1 < 0.1 * E0)  # the spin energy is absorbed
    # equal modules: the spins cancel; what is left is the closing motion's angular momentum
    assert np.abs(d[:, 12]).max() < 1.0
    # negative control: without the counter-rotation there is no spin energy to lose
    a[:, 12] = b[:, 12] = 0.0
    a[:, 3:6] = b[:, 3:6] = x[:, 3:6]
    d = dock_module_states(a, b, QP)
    np.testing.assert_allclose(_energy([d], DOCKED), _energy([a, b], MODULES), rtol=1e-12)


def _aligned_pair(yaw=0.3):
    x = np.zeros((1, 17))
    x[0, 0:3] = (0.2, -0.1, 1.2)
    x[0, 6:10] = quat_from_euler(np.array([0.0]), np.array([0.0]), np.array([yaw]))[0]
    s = split_quad_state(x, QP)
    return s.cw.copy(), s.ccw.copy()


def _yawed(state, dyaw):
    out = state.copy()
    R = quat_to_rot(out[:, 6:10])
    Rz = quat_to_rot(quat_from_euler(np.array([0.0]), np.array([0.0]), np.array([dyaw])))
    from splitflyer_env.sim import rot_to_quat

    out[:, 6:10] = rot_to_quat(Rz @ R)
    return out


def _tilted(state, roll):
    out = state.copy()
    R = quat_to_rot(out[:, 6:10])
    Rx = quat_to_rot(quat_from_euler(np.array([roll]), np.array([0.0]), np.array([0.0])))
    from splitflyer_env.sim import rot_to_quat

    out[:, 6:10] = rot_to_quat(R @ Rx)
    return out


@pytest.mark.parametrize("condition", LATCH_CONDITIONS)
def test_each_latch_condition_at_its_tolerance(condition):
    """From the docked configuration (ready), one quantity moved just inside its tolerance (still
    ready) and just outside (that condition fails, the others hold)."""
    lp = LatchParams()
    a, b = _aligned_pair()
    assert latch_conditions(a, b, QP, lp)["ready"].all()
    eps = 1e-3

    def moved(frac):
        aa, bb = a.copy(), b.copy()
        if condition == "vertical":
            bb[:, 2] -= frac * lp.vertical_tolerance
        elif condition == "horizontal":
            bb[:, 0] += frac * lp.horizontal_tolerance
        elif condition == "speed":
            bb[:, 3] += frac * lp.relative_speed
        elif condition == "tilt":
            bb = _tilted(bb, frac * lp.max_tilt)
        else:
            bb = _yawed(bb, frac * lp.yaw_tolerance)
        return latch_conditions(aa, bb, QP, lp)

    inside, outside = moved(1 - eps), moved(1 + eps)
    assert inside["ready"].all(), {k: bool(v[0]) for k, v in inside.items()}
    assert not outside[condition].any() and not outside["ready"].any()
    assert all(outside[c].all() for c in LATCH_CONDITIONS if c != condition)


def test_latch_detent_is_keyed_and_the_upper_module():
    """The latch is keyed to the docked configuration: the CCW module turned by a full turn is ready
    again, by 90 or 180 deg more it is not (its propellers and board would sit rotated); the CCW
    module on top (the docked offset upside down) is not."""
    a, b = _aligned_pair()
    assert latch_conditions(a, _yawed(b, 2 * math.pi), QP)["ready"].all()
    for turn in (math.pi / 2, math.pi, -math.pi / 2):
        assert not latch_conditions(a, _yawed(b, turn), QP)["yaw"].any(), turn
    swapped_a, swapped_b = a.copy(), b.copy()
    swapped_a[:, 2], swapped_b[:, 2] = b[:, 2], a[:, 2]
    assert not latch_conditions(swapped_a, swapped_b, QP)["vertical"].any()


def test_bad_inputs_are_named():
    a, b = _aligned_pair()
    with pytest.raises(ValueError, match="ccw_state has 2 rows"):
        latch_conditions(a, np.vstack([b, b]), QP)
    bad = b.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="ccw_state contains non-finite"):
        dock_module_states(a, bad, QP)
    with pytest.raises(ValueError, match="yaw_tolerance must be below pi/2"):
        LatchParams(yaw_tolerance=1.6)
    with pytest.raises(ValueError, match="vertical_tolerance must be a positive"):
        LatchParams(vertical_tolerance=0.0)
    assert redocked_params(QuadParams()).mass == pytest.approx(QuadParams().mass - QuadParams().attachment_mass)


# ====================================================================== in the world
def _world(n=1, **kw):
    from splitflyer_env.sensors import SensorParams
    from splitflyer_env.world import SplitFlyerWorld

    return SplitFlyerWorld(QuadParams(), n, sensors=SensorParams.noiseless(), quad_rng=np.random.default_rng(0),
                           module_rng=np.random.default_rng(1), **kw)


def test_world_split_then_dock_returns_the_docked_body():
    """A robot hovering (moving, turning) splits and re-docks at once: the docked body's state is the
    one before the split (the attachment fell, and sits at the middle: nothing moves), its rig now
    has the re-docked body's parameters (no attachment), the latch was ready, the boards carry back
    their bias (re-expressed in the quadcopter frame) and fused yaw; a new episode restores the
    attachment."""
    qp = QuadParams()
    w = _world()
    w.reset_docked([0], position=(0.1, -0.2, 1.2), velocity=(0.1, 0.0, -0.05), body_rates=(0.02, -0.01, 0.3),
                   thrusts=(qp.weight / 4,) * 4)
    bias = np.array([[0.01, -0.02, 0.005], [0.0, 0.03, -0.01]])
    w.quad._bias[0] = bias
    x0 = w.quad.sim.state[0].copy()
    psi0 = w.quad._psi[0].copy()
    w.split([0])
    assert w.latch_conditions()["ready"][0]
    w.dock([0])
    assert w.docked[0] and not w.module_alive[0].any() and not w.has_attachment[0]
    x1 = w.quad.sim.state[0]
    np.testing.assert_allclose(x1[0:6], x0[0:6], atol=1e-12)
    assert abs(abs(x1[6:10] @ x0[6:10]) - 1.0) < 1e-12
    np.testing.assert_allclose(x1[10:], x0[10:], atol=1e-10)
    assert w.quad.mass[0] == pytest.approx(qp.mass - qp.attachment_mass)
    np.testing.assert_allclose(w.quad._bias[0], bias, atol=1e-15)
    np.testing.assert_array_equal(w.quad._psi[0], psi0)
    assert w.latch_conditions()["ready"].sum() == 0  # docked: nothing to latch
    w.reset_docked([0], position=(0.0, 0.0, 1.0))
    assert w.has_attachment[0] and w.quad.mass[0] == pytest.approx(qp.mass)


def test_world_docking_of_counter_rotating_modules():
    """Split robot, its modules spinning at +35 / -35 rad/s and latched: the docked body's yaw rate is
    near zero (equal modules), linear and angular momentum carry over; a robot whose modules are
    apart is not ready and dock() of a docked robot does nothing."""
    w = _world(2)
    w.reset_docked([0, 1], position=np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 1.0]]))
    w.split([0, 1])
    x = w.modules.sim.state
    x[0, 12], x[1, 12] = 35.0, -35.0
    x[2:4, 0] += [0.0, 0.5]  # robot 1: the CCW module 0.5 m away
    ready = w.latch_conditions()["ready"]
    assert ready.tolist() == [True, False]
    P0 = QuadParams().cw.mass * (x[0, 3:6] + x[1, 3:6])
    w.dock([0, 1])  # robot 1 is not latched: dock() docks it anyway (the caller checks the latch)
    assert w.docked.tolist() == [True, True]
    d = w.quad.sim.state[0]
    assert abs(d[12]) < 1e-9
    np.testing.assert_allclose(w.quad.mass[0] * d[3:6], P0, atol=1e-15)
    before = w.quad.sim.state.copy()
    w.dock([0])
    np.testing.assert_array_equal(w.quad.sim.state, before)


def test_world_batched_equals_single_through_a_docking():
    """Robot 1 of a batch of three splits, flies, docks and flies on exactly as a world of one
    robot doing the same; the other robots are untouched by its docking."""
    def run(n, r):
        w = _world(n)
        pos = np.array([[0.0, 2.0 * (k - r), 1.0] for k in range(n)])  # robot r at the same point
        w.reset_docked(np.arange(n), position=pos, thrusts=np.full((n, 4), QuadParams().weight / 4))
        hover = np.full((n, 2, 2), QuadParams().weight / 4)
        out = []
        for step in range(40):
            if step == 5:
                w.split([r])
            if step == 15:
                w.dock([r])
            if w.docked[r]:
                w.step_motors(hover)
            else:
                w.step_motors(np.full((n, 2, 2), QuadParams().cw.weight / 2))
            out.append(w.quad.sim.state[r].copy() if w.docked[r] else w.modules.sim.state[2 * r:2 * r + 2].ravel())
        return out, w

    single, _ = run(1, 0)
    batch, wb = run(3, 1)
    for a, b in zip(single, batch):
        np.testing.assert_array_equal(a, b)
    assert wb.has_attachment.tolist() == [True, False, True]


def test_world_state_restore_through_a_docking():
    """A snapshot taken split, before the docking, replays the docking and the flight after it bit
    for bit (the re-docked parameters and the attachment flag are state too)."""
    from splitflyer_env._snapshot import capture, restore

    w = _world()
    w.reset_docked([0], position=(0.0, 0.0, 1.0), thrusts=(QuadParams().weight / 4,) * 4)
    w.split([0])
    for _ in range(3):
        w.step_motors(np.full((1, 2, 2), QuadParams().cw.weight / 2))
    snap = capture(w)

    def run():
        out = []
        for step in range(30):
            if step == 2:
                w.dock([0])
            w.step_motors(np.full((1, 2, 2), QuadParams().weight / 4 if w.docked[0] else QuadParams().cw.weight / 2))
            out.append(np.concatenate([w.quad.sim.state[0], w.modules.sim.state.ravel(), w.quad.mass]))
        return np.array(out)

    ref = run()
    restore(w, snap, "world")
    assert not w.docked[0] and w.has_attachment[0]
    np.testing.assert_array_equal(run(), ref)
