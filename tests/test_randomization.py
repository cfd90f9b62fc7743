"""Physically valid bodies: inertia checks and the domain randomisation's draws (>= 1e4 each)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import splitflyer_env  # noqa: F401  (registers the envs)
from splitflyer_env import BicopterParams, QuadParams, Simulator
from splitflyer_env.envs.config import DomainRandomization
from splitflyer_env.params import check_physical_inertia, scale_mass_distribution, second_moments
from splitflyer_env.sim import quat_from_euler, quat_to_rot
from splitflyer_env.task.episode import draw_randomization, randomized_module, randomized_vehicle

N_DRAWS = 10_000


def _physical(I) -> bool:
    a, b, c = I
    return min(I) > 0 and a <= b + c and b <= a + c and c <= a + b


@pytest.mark.parametrize("moments", [(1e-5, 1e-5, 2.1e-5), (2.1e-5, 1e-5, 1e-5), (1e-5, 2.1e-5, 1e-5)])
def test_params_reject_every_violated_triangle_inequality(moments):
    with pytest.raises(ValueError, match="not a physical rigid body") as err:
        BicopterParams(inertia=moments)
    assert "2.1e-05" in str(err.value)  # names the offending moment
    BicopterParams(inertia=(1e-5, 1e-5, 2e-5))  # a planar body (equality) is physical


def test_quad_checks_its_derived_inertia():
    QuadParams()  # the nominal quadcopter is physical
    bad = BicopterParams.ccw()
    object.__setattr__(bad, "inertia", (1e-5, 1e-5, 9e-5))  # bypass the module's own check
    with pytest.raises(ValueError, match="QuadParams inertia derived from the modules"):
        QuadParams(ccw=bad)
    # negative control: the same tampering with a physical value is accepted
    ok = BicopterParams.ccw()
    object.__setattr__(ok, "inertia", (6e-5, 5.5e-5, 11e-5))
    QuadParams(ccw=ok)


def test_set_inertia_rejects_unphysical_full_matrices():
    sim = Simulator(BicopterParams.cw(), 2)
    R = quat_to_rot(quat_from_euler(0.3, -0.2, 0.5))
    with pytest.raises(ValueError, match="set_inertia.*not a physical rigid body"):
        sim.set_inertia(R @ np.diag([1e-5, 1.2e-5, 3e-5]) @ R.T)  # positive definite, but I_z > I_x + I_y
    sim.set_inertia(R @ np.diag([1e-5, 1.2e-5, 2.1e-5]) @ R.T)  # negative control: a physical rotated body
    with pytest.raises(ValueError, match="positive definite"):
        sim.set_inertia(-np.eye(3))


def test_mass_distribution_helpers():
    I = (6.0e-5, 5.5e-5, 11.3e-5)
    S = second_moments(I)
    np.testing.assert_allclose(S, [5.4e-5, 5.9e-5, 0.1e-5], rtol=1e-12)  # nearly planar: S_z is 1 % of I_z
    np.testing.assert_allclose(scale_mass_distribution(I, (1, 1, 1)), I, rtol=1e-12)
    np.testing.assert_allclose(scale_mass_distribution(I, (1.1, 1.1, 1.1)), np.multiply(I, 1.1), rtol=1e-12)
    check_physical_inertia("any", scale_mass_distribution(I, (0.01, 5.0, 0.01)))


def _module_draws(env_id, n):
    core = gym.make(env_id, domain_randomization=True).unwrapped.core
    rng = np.random.default_rng(0)
    draws = [draw_randomization(core.dr, rng) for _ in range(n)]
    return core, draws


def test_randomised_bicopters_are_physical_and_still_vary():
    core, draws = _module_draws("SplitFlyer/Bicopter-v0", N_DRAWS)
    p = core.params
    dr = DomainRandomization()
    mods = [randomized_module(p, d) for d in draws]  # each construction runs BicopterParams' checks
    I = np.array([m.inertia for m in mods])
    assert all(_physical(row) for row in I)  # independent check of every draw
    # nutation of the torque-free body, Omega (1 + sqrt((I_z-I_x)(I_z-I_y)/(I_x I_y))), stays below 2 Omega
    nut = 1 + np.sqrt((I[:, 2] - I[:, 0]) * (I[:, 2] - I[:, 1]) / (I[:, 0] * I[:, 1]))
    assert nut.max() < 2.0 and nut.min() > 1.9
    # every moment varies (not a constant, not only a common scale)
    rel = I / np.array(p.inertia)
    assert np.all(rel.std(axis=0) > 0.04) and np.all(rel.max(axis=0) > 1.09) and np.all(rel.min(axis=0) < 0.91)
    assert np.corrcoef(rel[:, 0], rel[:, 1])[0, 1] < 0.2  # I_x and I_y vary independently
    # the relaxed-hover spin is the drawn one: D_h follows c and m
    spin = np.array([m.omega_z_star for m in mods]) / p.omega_z_star
    np.testing.assert_allclose(spin, [d["relaxed_spin"] for d in draws], rtol=1e-12)
    assert dr.relaxed_spin[0] <= spin.min() and spin.max() <= dr.relaxed_spin[1] and spin.std() > 0.05
    # every draw can hover with the +18 % cyclic swing of the torque generation
    tw = np.array([2 * m.max_thrust / m.weight for m in mods])
    assert tw.min() > 1.4
    # negative control: the old scheme (each principal moment scaled independently) breaks the checks
    old = np.array(p.inertia) * np.array([d["inertia"] for d in draws])
    bad = ~np.array([_physical(row) for row in old])
    assert 0.3 < bad.mean() < 0.6  # the "about 44 %"
    with pytest.raises(ValueError, match="not a physical rigid body"):
        BicopterParams(inertia=tuple(old[np.flatnonzero(bad)[0]]))


def test_randomised_quadcopters_are_physical():
    core, draws = _module_draws("SplitFlyer/Quadcopter-v0", N_DRAWS)
    p = core.params
    for d in draws:
        q = randomized_vehicle(p, d)  # runs QuadParams' derived check
        assert _physical(np.linalg.eigvalsh(q.inertia_matrix))
        assert 4 * q.max_thrust / q.weight > 1.33


def test_env_applies_the_physical_randomisation():
    env = gym.make("SplitFlyer/Bicopter-v0", domain_randomization=True)
    seen = set()
    for s in range(5):
        env.reset(seed=s)
        u = env.unwrapped
        assert _physical(u.episode_params.inertia)
        np.testing.assert_allclose(u.core.sim.inertia[0], np.diag(u.episode_params.inertia))
        seen.add(u.episode_params.inertia)
        assert 0.85 * 35 - 1e-9 <= u.episode_params.omega_z_star <= 1.1 * 35 + 1e-9
    assert len(seen) == 5
    with pytest.raises(ValueError, match="relaxed_spin"):
        DomainRandomization(relaxed_spin=(0.0, 1.0))
    assert math.isclose(DomainRandomization().relaxed_spin[1], 1.1)
