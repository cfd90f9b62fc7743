"""The module task layer (splitflyer_env.task) and the public seams the envs use instead of
reaching through the simulation layers."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import splitflyer_env  # noqa: F401
from splitflyer_env import BicopterParams, QuadParams, splitflyer_v0
from splitflyer_env.controllers.stack import ModuleFlightSoftware
from splitflyer_env.envs.config import EnvConfig, make_config
from splitflyer_env.multiagent.core import MultiAgentConfig, make_multiagent_config
from splitflyer_env.params import RateConfig
from splitflyer_env.rig import FlightRig
from splitflyer_env.sensors import SensorParams
from splitflyer_env.task.config import ModuleTaskConfig, UnknownArgumentError
from splitflyer_env.task.observation import ObsLayout
from splitflyer_env.task.options import UnknownOptionWarning, parse_reset_options
from splitflyer_env.task.terms import T_SIZE, TERM_FLAGS, TERM_FLOATS, module_terms, task_constants
from splitflyer_env.world import SplitFlyerWorld

G = 9.81


# ====================================================================== one config
def test_both_configs_share_the_module_task_fields():
    """EnvConfig and MultiAgentConfig are ModuleTaskConfig plus their own fields; the same
    arguments parse to the same shared values in both."""
    kw = dict(action_type="residual_acceleration", tracking_scale=0.3, effort_weight=0.02, tilt_weight=0.2,
              arena=(2.0, 2.0, 3.0), max_tilt=1.2, residual_scale=0.8, lookahead=(0.1, 0.3, 0.6),
              domain_randomization=True, disturbance="lab", physics="report", episode_length=4.0)
    single = make_config("bicopter", **kw)
    multi = make_multiagent_config(**kw)
    assert isinstance(single, EnvConfig) and isinstance(multi, MultiAgentConfig)
    assert isinstance(single, ModuleTaskConfig) and isinstance(multi, ModuleTaskConfig)
    for f in ("action_type", "tracking_scale", "effort_weight", "tilt_weight", "arena", "max_tilt", "residual_scale",
              "lookahead_steps", "domain_randomization", "disturbance", "physics", "sensors", "rates",
              "max_episode_steps"):
        assert getattr(single, f) == getattr(multi, f), f
    np.testing.assert_array_equal(task_constants(single), task_constants(multi))
    # the same bad value gets the same message from both
    for bad in (dict(tracking_scale=0.0), dict(max_tilt=4.0), dict(action_type="rpm")):
        with pytest.raises(ValueError) as e1:
            make_config("bicopter", **bad)
        with pytest.raises(ValueError) as e2:
            make_multiagent_config(**bad)
        assert str(e1.value) == str(e2.value), bad


# ====================================================================== one options rule
def test_one_reset_options_rule():
    """One rule: the same message for an unknown name; Gymnasium envs raise it, the PettingZoo env
    warns and ignores it (its API test passes options={"options": 1}); a bad value raises the same
    error in both."""
    with pytest.raises(UnknownArgumentError) as err:
        gym.make("SplitFlyer/Bicopter-v0").reset(seed=0, options={"bogus": 1})
    msg = str(err.value)
    assert "bogus" in msg and "yaw_rate" in msg
    env = splitflyer_v0.parallel_env()
    with pytest.warns(UnknownOptionWarning, match="bogus") as rec:
        env.reset(seed=0, options={"bogus": 1})
    assert "unknown reset options ['bogus']" in str(rec[0].message)
    with pytest.raises(ValueError) as e1:
        gym.make("SplitFlyer/Bicopter-v0").reset(seed=0, options={"velocity": (20.0, 0.0, 0.0)})
    with pytest.raises(ValueError) as e2:
        splitflyer_v0.parallel_env().reset(seed=0, options={"velocity": (20.0, 0.0, 0.0)})
    assert str(e1.value) == str(e2.value)
    with pytest.raises(ValueError, match="must be a dict"):
        parse_reset_options([("start", "hover")], ("start",))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert parse_reset_options(None, ("start",)) == {}


# ====================================================================== one reward function
def test_module_terms_against_their_definition():
    """module_terms against the reward definitions written out here (tilted, off the reference,
    an effort of 2 of 3 channels), and each flag at its limit with a negative control."""
    class Cfg:
        tracking_scale, effort_weight, tilt_weight, arena, max_tilt = 0.2, 0.05, 0.1, (1.5, 1.5, 2.5), 1.0

    tc = task_constants(Cfg)
    th = 0.3
    x = np.zeros(15)
    x[0:3] = (0.1, -0.2, 1.3)
    x[6:10] = (math.cos(th / 2), math.sin(th / 2), 0.0, 0.0)  # roll th
    ref = np.array([0.0, 0.0, 1.0])
    a = np.array([0.5, -0.4, 0.9])
    o = np.zeros(T_SIZE)
    term = module_terms(x, ref, a, 2, False, False, tc, o)
    d = math.sqrt(0.1 ** 2 + 0.2 ** 2 + 0.3 ** 2)
    want = {"reward_tracking": math.exp(-d / 0.2), "reward_effort": -0.05 * (0.25 + 0.16) / 2,
            "reward_tilt": -0.1 * (1 - math.cos(th)), "position_error": d}
    for name, i in TERM_FLOATS:
        assert o[i] == pytest.approx(want[name], rel=1e-12), name
    assert not term and not any(o[i] for _, i in TERM_FLAGS)
    for change, flag in ((dict(x0=1.6), "out_of_arena"), (dict(z=2.6), "out_of_arena"), (dict(th=1.1), "flipped"),
                         (dict(crash=True), "crashed"), (dict(bad=True), "nonfinite")):
        for over in (True, False):  # just past the limit / just inside it (negative control)
            y = x.copy()
            t = th
            if "x0" in change:
                y[0] = change["x0"] if over else 1.49
            if "z" in change:
                y[2] = change["z"] if over else 2.49
            if "th" in change:
                t = change["th"] if over else 0.99
                y[6:10] = (math.cos(t / 2), math.sin(t / 2), 0.0, 0.0)
            out = np.zeros(T_SIZE)
            hit = module_terms(y, ref, a, 2, change.get("crash", False) and over, change.get("bad", False) and over, tc,
                               out)
            i = dict(TERM_FLAGS)[flag]
            assert bool(hit) == over and (out[i] > 0) == over, (flag, over)
            if flag == "nonfinite" and over:
                assert out[0] == 0.0  # no reward from a non-finite state


def test_layout_slots():
    L = ObsLayout(2, 3, 3, (("mode", 1),))
    assert L.module_size == 26 and L.size == 27 and L["gyro"] == slice(15, 18) and L["mode"] == slice(26, 27)
    with pytest.raises(KeyError, match="no observation slot 'bogus'"):
        L["bogus"]
    with pytest.raises(ValueError, match="duplicate"):
        ObsLayout(2, 3, 0, (("gyro", 3),))


# ====================================================================== seams: FlightRig
def _rig(n=3):
    rig = FlightRig(BicopterParams.cw(), n, sensors=SensorParams.noiseless())
    rig.reset(position=np.tile([0.0, 0.0, 2.0], (n, 1)), thrusts=np.zeros((n, 2)))
    return rig


def test_rig_external_acceleration_and_force_per_world():
    """A body with its motors off falls at g; set_external_acceleration(a, worlds) adds exactly a
    to the selected worlds' acceleration (F = m a), nothing to the others; set_external_force is F."""
    rig = _rig()
    a = np.array([[0.5, -0.3, 0.2]])
    rig.set_external_acceleration(a, [1])
    np.testing.assert_allclose(rig.external_force[1], rig.mass[1] * a[0])
    assert not rig.external_force[[0, 2]].any()
    rig.set_external_force([0.0, 0.026, 0.0], [2])
    for _ in range(10):
        rig.step_motors(np.zeros((3, 2)))
    t = 0.1
    v = rig.sim.velocity
    # the same fall (motors off) plus the response to a under the linear rotor drag of the two
    # propellers, upright and not turning: dv/dt = a - k v, k = 2 diag(D_h, D_h, D_v) / m, so
    # v - v_0 = a (1 - exp(-k t)) / k
    p = BicopterParams.cw()
    k = 2 * np.array([p.drag_h, p.drag_h, p.drag_v]) / p.mass
    assert v[0, 2] < -0.5 and abs(v[0, 0]) < 1e-12 and abs(v[0, 1]) < 1e-12
    np.testing.assert_allclose(v[1] - v[0], a[0] * (1 - np.exp(-k * t)) / k, rtol=1e-6)
    np.testing.assert_allclose(v[2, 1], 0.026 / p.mass * (1 - np.exp(-k[1] * t)) / k[1], rtol=1e-6)
    assert abs(v[1, 0] - v[0, 0] - a[0, 0] * t) > 1e-4  # negative control: the drag is seen
    rig.set_external_acceleration(np.zeros((3, 3)))
    assert not rig.external_force.any()
    with pytest.raises(ValueError):
        rig.set_external_acceleration(np.zeros((2, 3)), [0, 1, 2])


def test_rig_wind_per_world_and_read_only_views():
    """Wind is felt through the rotor drag by the selected worlds only; the rig's wind /
    external_force attributes are copies (writing them changes nothing)."""
    rig = _rig()
    rig.set_wind([1.0, 0.0, 0.0], [0])
    w = rig.wind
    w[:] = 5.0  # a copy
    assert rig.wind[1].sum() == 0.0 and rig.wind[0, 0] == 1.0
    hover = np.full((3, 2), BicopterParams.cw().weight / 2)
    for _ in range(50):
        rig.step_motors(hover)
    vx = rig.sim.velocity[:, 0]
    assert vx[0] > 1e-3 and abs(vx[1]) < 1e-9 and abs(vx[2]) < 1e-9


def test_rig_set_params_per_world():
    rig = _rig()
    heavy = BicopterParams.cw(mass=0.03)
    rig.set_params(heavy, [2])
    np.testing.assert_allclose(rig.mass, [0.026, 0.026, 0.03])
    with pytest.raises(ValueError, match="params must be BicopterParams"):
        rig.set_params(QuadParams(), [0])


# ====================================================================== seams: SplitFlyerWorld
def test_world_air_reaches_docked_body_and_both_modules():
    """SplitFlyerWorld.set_wind / set_external_acceleration: robot r's docked body, and after its
    split both its modules, get robot r's value; other robots nothing."""
    qp = QuadParams()
    w = SplitFlyerWorld(qp, 2, sensors=SensorParams.noiseless())
    w.reset_docked([0, 1], position=np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 1.0]]))
    w.split([1])
    w.set_wind(np.array([[0.2, 0.0, 0.0], [0.0, -0.3, 0.0]]))
    np.testing.assert_array_equal(w.quad.wind[0], [0.2, 0.0, 0.0])
    np.testing.assert_array_equal(w.modules.wind[2:4], [[0.0, -0.3, 0.0]] * 2)
    w.set_external_acceleration([0.0, 0.0, 1.0], [1])
    np.testing.assert_allclose(w.modules.external_force[2:4, 2], w.modules.mass[2:4])
    assert not w.quad.external_force[0].any() and not w.modules.external_force[0:2].any()
    heavy = qp.replace(cw=qp.cw.replace(mass=0.03))
    w.set_robot_params(heavy, [1])
    np.testing.assert_allclose(w.modules.mass, [qp.cw.mass, qp.ccw.mass, 0.03, qp.ccw.mass])
    assert w.quad.mass[1] == pytest.approx(heavy.mass) and w.quad.mass[0] == pytest.approx(qp.mass)
    with pytest.raises(ValueError, match="wind must be"):
        w.set_wind(np.zeros((3, 3)))


# ====================================================================== seams: ModuleFlightSoftware
def test_flight_software_public_residual_and_mean_command():
    a = ModuleFlightSoftware(BicopterParams.cw(), 3)
    b = ModuleFlightSoftware(BicopterParams.ccw(), 3)
    a.set_residual([0.1, 0.2, 0.3, 0.4], [1])
    np.testing.assert_array_equal(a.residual[1], [0.1, 0.2, 0.3, 0.4])
    assert not a.residual[[0, 2]].any()
    a.set_residual(np.ones((3, 3)))
    np.testing.assert_array_equal(a.residual[:, :3], 1.0)
    np.testing.assert_array_equal(ModuleFlightSoftware.mean_last_command(a, b), np.zeros((3, 4)))  # after reset
    assert a.thrust_scale == pytest.approx(BicopterParams.cw().mass / QuadParams().mass)
    np.testing.assert_array_equal(a.all_worlds, [0, 1, 2])


def test_rates_and_sensors_parse_alike():
    """The multi-agent env's sensors parse as the single-agent envs' (mocap at the control rate)."""
    assert make_multiagent_config(sensor_noise=True).sensors == make_config("bicopter").sensors
    assert make_multiagent_config(sensor_noise=False).sensors == make_config("bicopter", sensor_noise=False).sensors
    assert make_multiagent_config().rates == RateConfig()
