"""The multi-agent benchmark: moving references, the swap layout, the named tasks and their metrics
(each computed again here from its definition), the tuned multi-agent baseline, and the
centralised critic's training view (the actor never reads the state)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from splitflyer_env import splitflyer_v0
from splitflyer_env.controllers.bicopter import BicopterGains
from splitflyer_env.multiagent import tasks as T
from splitflyer_env.multiagent.core import MIDAIR_MOVE, MIDAIR_SETTLE, make_multiagent_config
from splitflyer_env.multiagent.vector import SplitFlyerMultiAgentVectorEnv
from splitflyer_env.trajectories import path_box, path_offsets


def _refs(steps, **kwargs):
    """(steps, R, 2, 9) the references every agent sees, flown by the baseline (residual 0)."""
    v = SplitFlyerMultiAgentVectorEnv(1, action_type="residual", sensor_noise=False, **kwargs)
    v.reset(seed=3)
    out = []
    for _ in range(steps):
        v.step(np.zeros((1, v.num_agents, 3)))
        out.append(v.core.ref.copy())
    return np.array(out), v


# ----------------------------------------------------------------------------- paths
@pytest.mark.parametrize("kind", ["circle", "line", "figure8"])
def test_path_offsets_are_consistent_and_start_at_rest(kind):
    dt = 1e-3
    t = np.arange(0.0, 8.0, dt)
    o = path_offsets(kind, 0.3, 0.4, t)
    assert np.all(o[0] == 0.0) and np.all(o[:, [2, 5, 8]] == 0.0)
    # v and a are the derivatives of p and v (central differences, O(dt^2))
    assert np.abs(np.gradient(o[:, 0:2], dt, axis=0) - o[:, 3:5])[2:-2].max() < 1e-5
    assert np.abs(np.gradient(o[:, 3:5], dt, axis=0) - o[:, 6:8])[2:-2].max() < 1e-3
    speed = np.linalg.norm(o[-1, 3:5]) if kind == "circle" else np.linalg.norm(o[:, 3:5], axis=1).max()
    assert speed == pytest.approx(0.4 if kind != "figure8" else 0.4 * math.sqrt(2), rel=2e-3)
    m = path_offsets(kind, 0.3, 0.4, t, mirror_x=True)
    assert np.array_equal(m[:, [0, 3, 6]], -o[:, [0, 3, 6]]) and np.array_equal(m[:, [1, 4, 7]], o[:, [1, 4, 7]])
    with pytest.raises(ValueError, match="unknown path 'spiral'"):
        path_offsets("spiral", 0.3, 0.4, t)
    # the box the layout check and the renderer use: the path stays inside it and reaches its corners
    long = np.arange(0.0, 40.0, 1e-3)
    for mirror in (False, True):
        p = path_offsets(kind, 0.3, 0.4, long, mirror_x=mirror)[:, 0:2]
        lo, hi = path_box(kind, 0.3, mirror)
        assert np.all(p >= lo[:2] - 1e-12) and np.all(p <= hi[:2] + 1e-12)
        assert np.allclose(p.min(axis=0), lo[:2], atol=1e-5) and np.allclose(p.max(axis=0), hi[:2], atol=1e-5)


def test_robot_path_moves_every_reference_by_the_path():
    n = 700  # 7 s: docked for 3 s, then the split, the spread and the move
    still, _ = _refs(n, split="midair")
    moving, v = _refs(n, split="midair", robot_path="circle", path_speed=0.5)
    want = path_offsets("circle", 0.3, 0.5, np.arange(1, n + 1) * 0.01)
    # docked and split alike (both agents), the difference is the path itself
    diff = moving - still
    assert np.allclose(diff, want[:, None, None, :], atol=1e-12)
    # negative control: another speed is another path
    assert np.abs(diff[-1, 0, 0, :2] - path_offsets("circle", 0.3, 0.4, [n * 0.01])[0, :2]).max() > 0.05
    assert np.isfinite(v.core.split_done_t).all()


def test_module_path_starts_at_the_own_point_mirrored():
    n = 900
    still, _ = _refs(n, split="midair")
    moving, v = _refs(n, split="midair", module_path="circle")
    t = np.arange(1, n + 1) * 0.01
    t0 = v.core.split_done_t[0] + MIDAIR_SETTLE + MIDAIR_MOVE
    for k, mirror in ((0, False), (1, True)):
        want = path_offsets("circle", 0.3, 0.3, np.round((t - t0) / 0.01) * 0.01, mirror_x=mirror)
        assert np.allclose(moving[:, 0, k] - still[:, 0, k], want, atol=1e-12)
    # the CW module (at -x) circles further out to -x, the CCW one to +x
    assert (moving[:, 0, 0, 0] - still[:, 0, 0, 0]).min() < -0.5 and (moving[:, 0, 1, 0] - still[:, 0, 1, 0]).max() > 0.5


def test_swap_layout_crosses_the_row_at_height_lanes():
    kw = dict(split="midair", num_robots=3, robot_spacing=0.5, separation=0.5, goal_layout="swap", lane_spacing=0.2)
    ref, v = _refs(700, **kw)
    core = v.core
    start_y = core.hover[:, 1]
    end = ref[-1]  # 4 s after the split: at the own points
    for r in range(3):
        for k in range(2):
            assert end[r, k, 1] == pytest.approx(-start_y[r], abs=1e-12)
            assert end[r, k, 2] == pytest.approx(1.0 + (r - 1) * 0.2, abs=1e-12)
            assert end[r, k, 0] == pytest.approx((-0.25, 0.25)[k], abs=1e-12)
    # negative control: the beside layout keeps every module at its own robot's y and the hover height
    beside, _ = _refs(700, **{**kw, "goal_layout": "beside", "lane_spacing": None})
    assert np.allclose(beside[-1, :, :, 1], start_y[:, None]) and np.allclose(beside[-1, :, :, 2], 1.0)


def test_the_baseline_flies_a_moving_docked_reference():
    v = SplitFlyerMultiAgentVectorEnv(4, split="never", action_type="residual", robot_path="circle", path_speed=0.3)
    v.reset(seed=0)
    err, moved = [], []
    for _ in range(800):
        v.step(np.zeros((4, 2, 3)))
        x = v.core.world.quad.sim.position
        err.append(np.linalg.norm(x[:, :2] - v.core.ref[:, 0, :2], axis=1))
        moved.append(np.linalg.norm(x[:, :2] - v.core.hover[:, :2], axis=1))
    err, moved = np.array(err[300:]), np.array(moved[300:])
    assert err.mean() < 0.1  # it tracks the circle ...
    assert moved.max() > 0.45  # ... which takes it 0.6 m across (negative control: not a hover)


@pytest.mark.parametrize("kwargs, words", [
    (dict(robot_path="circle", path_radius=1.0), "outside the arena"),
    (dict(split="ground", robot_path="line"), "not used with split='ground'"),
    (dict(split="midair_redock", module_path="circle"), "module_path='circle' needs split in"),
    (dict(path_speed=0.5), "path_speed is only used with a robot_path"),
    (dict(lane_spacing=0.2), "lane_spacing is only used with goal_layout='swap'"),
    (dict(split="never", goal_layout="swap"), "goal_layout='swap' needs a split in flight"),
    (dict(robot_path="spiral"), "robot_path must be one of"),
    (dict(num_robots=3, robot_spacing=0.5, goal_layout="swap", lane_spacing=1.5), "outside the arena"),
    (dict(baseline_gains=BicopterGains()), "baseline_gains is only used with action_type='residual'"),
    (dict(action_type="residual", baseline_gains=object()), "baseline_gains must be a BicopterGains"),
])
def test_bad_layouts_and_arguments_name_themselves(kwargs, words):
    with pytest.raises(ValueError, match=words):
        make_multiagent_config(**kwargs)


def test_baseline_gains_change_the_split_flight_only():
    def fly(gains):
        v = SplitFlyerMultiAgentVectorEnv(2, split="midair", action_type="residual", baseline_gains=gains)
        v.reset(seed=5)
        xs = []
        for _ in range(500):
            v.step(np.zeros((2, 2, 3)))
            xs.append(v.core.world.body_state()[..., 0:3].copy())
        return np.array(xs), v.core

    base, core = fly(None)
    soft, _ = fly(BicopterGains(kp_xy=0.5 * BicopterGains().kp_xy))
    s = int(round(core.split_done_t[0] / core.dt))  # docked until here: the same quadcopter law
    assert np.array_equal(base[: s - 1], soft[: s - 1])
    assert np.abs(base[s + 50:] - soft[s + 50:]).max() > 1e-3  # negative control: the modules' law changed


# ----------------------------------------------------------------------------- tasks
def test_every_task_builds_and_documents_itself():
    doc = splitflyer_v0.__doc__
    for name, task in T.TASKS.items():
        env = splitflyer_v0.parallel_env(task=name, action_type="residual")
        obs, _ = env.reset(seed=0)
        assert set(obs) == set(env.possible_agents)
        assert env.config.physics.downwash  # every task flies the full physics
        cfg = env.config
        for k, v in task.env_kwargs.items():
            if k in ("physics", "domain_randomization", "disturbance"):
                continue
            assert getattr(cfg, k) == v, (name, k)
        assert f"`{name}`" in doc and task.success_rule in doc
        held = splitflyer_v0.parallel_env(task=name, action_type="residual", **task.heldout).config
        assert held != cfg  # the held-out condition is another condition
    with pytest.raises(ValueError, match="task must be one of"):
        splitflyer_v0.parallel_env(task="loop_the_loop")
    # an argument beside the task overrides it
    assert splitflyer_v0.parallel_env(task="close_quarters", separation=0.4).config.separation == 0.4


def _independent_metrics(task, seed, **kw):
    """The metrics of one arena, from the definitions, through the PettingZoo env's step loop."""
    env = splitflyer_v0.parallel_env(task=task, action_type="residual", **kw)
    env.reset(seed=seed)
    core, w = env.core, env.world
    r = core.params.cw.arm_length + core.params.cw.prop_radius
    h2 = {a: [] for a in env.possible_agents}
    out_t = {a: -math.inf for a in env.possible_agents}
    last_t = {a: -math.inf for a in env.possible_agents}
    clear, failed = math.inf, False
    while env.agents:
        live = list(env.agents)
        _, _, term, _, _ = env.step({a: np.zeros(3, np.float32) for a in live})
        failed |= any(term.values())
        t = core.time[0]
        for i, a in enumerate(env.possible_agents):
            rob, k = divmod(i, 2)
            ts = core.split_done_t[rob]
            if a not in live or not math.isfinite(ts):
                continue
            e = w.body_state()[rob, k, 0:3] - core.ref[rob, k, 0:3]
            if t - ts >= T.SETTLE_DELAY - 1e-9:
                h2[a].append(e[0] ** 2 + e[1] ** 2)
            if np.linalg.norm(e) > T.SETTLE_RADIUS:
                out_t[a] = t - ts
            last_t[a] = t - ts
        p, half, present = w.body_positions()
        if np.isfinite(core.split_done_t).any() and t - np.nanmin(core.split_done_t) >= T.SEPARATION_DELAY - 1e-9:
            bodies = [(p[i, j], half[i, j]) for i in range(core.R) for j in range(2) if present[i, j]]
            for x in range(len(bodies)):
                for y in range(x + 1, len(bodies)):
                    (pa, ha), (pb, hb) = bodies[x], bodies[y]
                    gap = max(np.hypot(*(pa[:2] - pb[:2])) - 2 * r, abs(pa[2] - pb[2]) - ha - hb)
                    clear = min(clear, gap)
    return dict(h_rms=[math.sqrt(np.mean(h2[a])) if h2[a] else math.nan for a in env.possible_agents],
                out=out_t, last=last_t, clearance=clear, failed=failed)


@pytest.mark.parametrize("task, seed", [("close_quarters", 10**9 + 2), ("swarm_crossing", 10**9)])
def test_task_metrics_mean_what_they_say(task, seed):
    kw = dict(episode_length=6.0)
    res = T.evaluate_task(task, None, episodes=1, seed=seed, **kw)
    ind = _independent_metrics(task, seed, **kw)
    assert np.allclose(res["h_rms"][0], ind["h_rms"], rtol=1e-12, equal_nan=True)
    assert res["min_separation"][0] == pytest.approx(ind["clearance"], abs=1e-12)
    assert bool(res["success"][0]) == (not ind["failed"])
    for i, a in enumerate(ind["out"]):
        settled = ind["out"][a] < ind["last"][a]
        if settled and not ind["failed"]:
            assert res["settle_time"][0, i] == pytest.approx(max(ind["out"][a] + 0.01, 0.0), abs=1e-9)
        elif not settled:
            assert math.isnan(res["settle_time"][0, i])
    # a collision is a clearance <= 0
    if res["failure_reasons"].get("collision"):
        assert res["min_separation"][0] <= 0.0


def test_success_rule_is_applied():
    base = dataclasses.replace(T.TASKS["split_fly_apart"], env_kwargs={**T.TASKS["split_fly_apart"].env_kwargs,
                                                                       "episode_length": 6.0})
    loose = T.evaluate_task(dataclasses.replace(base, max_h_rms=None), episodes=6, seed=10**9)
    strict = T.evaluate_task(dataclasses.replace(base, max_h_rms=1e-3), episodes=6, seed=10**9)
    assert loose["success"].any()
    assert not strict["success"].any()  # nobody tracks a circle to 1 mm (negative control)
    normal = T.evaluate_task(base, episodes=6, seed=10**9)
    want = loose["success"] & np.all(np.nan_to_num(normal["h_rms"], nan=np.inf) < base.max_h_rms, axis=1)
    assert np.array_equal(normal["success"], want)


def test_redock_task_counts_only_docked_arenas():
    res = T.evaluate_task("redock", episodes=4, seed=10**9, domain_randomization=False, physics="paper",
                          sensor_noise=False)
    assert np.array_equal(res["success"], res["success"] & np.isfinite(res["dock_time"]))
    assert np.all(np.isnan(res["dock_time"]) | (res["dock_time"] > 0))


# ----------------------------------------------------------------------------- centralised critic
def test_central_state_view_and_the_actor_ignores_it():
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO

    from splitflyer_env.multiagent.vector import make_sb3_multiagent_vec_env
    from train.mappo import CentralCriticPolicy

    venv = make_sb3_multiagent_vec_env(2, seed=0, central_state=True, task="swarm_crossing",
                                       action_type="residual_acceleration", episode_length=0.2)
    obs = venv.reset()
    local = venv.local_dim
    inner = venv.venv
    st = inner.state()
    assert obs.shape == (12, local + 3 * 47 + 6)
    assert np.array_equal(obs[:, :local], inner._view(inner.core.obs).reshape(12, -1))
    assert np.array_equal(obs[3, local:local + 141], st[0]) and np.array_equal(obs[7, local:local + 141], st[1])
    assert np.array_equal(obs[7, -6:], np.eye(6)[1])
    # terminal observations carry the state from before the reset
    for _ in range(25):
        obs, _, done, infos = venv.step(np.zeros((12, 3)))
        if done.any():
            break
    assert done.all()
    term = np.stack([i["terminal_observation"] for i in infos])
    assert not np.array_equal(term[:, local:], obs[:, local:])
    model = PPO(CentralCriticPolicy, venv, n_steps=8, batch_size=24, policy_kwargs=dict(local_dim=local), seed=0,
                device="cpu")
    x = torch.as_tensor(obs)
    y = x.clone()
    y[:, local:] = torch.randn_like(y[:, local:]) * 5
    with torch.no_grad():
        a1 = model.policy.get_distribution(x).distribution.mean
        a2 = model.policy.get_distribution(y).distribution.mean
        v1, v2 = model.policy.predict_values(x), model.policy.predict_values(y)
    assert torch.equal(a1, a2)  # decentralised execution: the state entries cannot change an action
    assert not torch.allclose(v1, v2)  # negative control: the critic does read them


def test_readme_task_table_is_the_generated_one():
    from pathlib import Path

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    assert T.task_table() in readme  # regenerate: python -c "from splitflyer_env.multiagent.tasks import task_table; print(task_table())"


@pytest.mark.parametrize("task", ["swarm_crossing", "split_fly_apart"])
def test_task_envs_pass_the_pettingzoo_api_test(task):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(splitflyer_v0.parallel_env(task=task, action_type="residual", max_episode_steps=120), num_cycles=150)


@pytest.mark.parametrize("action_type", ["residual", "thrust_torque"])
def test_a_module_spun_backwards_ends_by_the_task_not_by_an_exception(action_type):
    # a valid reset option spins both modules at +30 rad/s: the CCW one against its delta. The boards'
    # wrong-module check (a configuration error on a bench) raised inside env.step here.
    env = splitflyer_v0.parallel_env(split="start_split", action_type=action_type, episode_length=3.0)
    obs, _ = env.reset(seed=0, options={"yaw_rate": 30.0})
    policy = splitflyer_v0.BaselinePolicy(env)
    policy.reset()
    ended = {}
    while env.agents:
        act = policy(obs) if action_type == "thrust_torque" else {a: np.zeros(3, np.float32) for a in env.agents}
        assert set(act) == set(env.agents)  # the policy acts for the live agents only (the ended one has an obs)
        obs, _, term, trunc, _ = env.step(act)
        ended.update({a: "terminated" for a, t in term.items() if t})
        ended.update({a: "truncated" for a, t in trunc.items() if t})
    assert ended["bicopter_ccw"] == "terminated"  # it cannot fly its law spinning the wrong way ...
    assert ended["bicopter_cw"] == "truncated"  # ... and its partner flies on
