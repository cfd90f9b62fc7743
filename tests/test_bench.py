"""The benchmark's comparison against a baseline tree (``python -m splitflyer_env.bench --against``):
the interleaving, the ratio / met logic on a stub runner, the child's tree check (a wrong tree is
refused), a bad revision's error, the temporary worktree, and one real quick run. No test
asserts a speed (timings are the benchmark's business)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from splitflyer_env import bench_compare as bc
from splitflyer_env.bench import target_lines

REPO = Path(__file__).resolve().parents[1]


def _bench(*args, timeout=120):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "splitflyer_env.bench", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)


def _target(name, ratio=2.0, absolute=100.0):
    return bc.Target(name, "steps/s", dict(kind="physics", args=dict(num_worlds=1), tag=name), ratio, absolute)


def test_schedule_alternates_baseline_and_current():
    assert bc.schedule(2, 2) == [(0, 0, "baseline"), (0, 0, "current"), (0, 1, "baseline"), (0, 1, "current"),
                                 (1, 0, "baseline"), (1, 0, "current"), (1, 1, "baseline"), (1, 1, "current")]


def test_compare_ratio_and_met_on_a_stub_runner():
    # per target and tree, the rates the stub returns round by round
    rates = {("fast", "baseline"): [10.0, 12.0], ("fast", "current"): [22.0, 25.0],   # 25 / 12 = 2.08 >= 2
             ("slow", "baseline"): [10.0, 12.0], ("slow", "current"): [23.0, 20.0],   # 23 / 12 = 1.92 < 2
             ("broken", "baseline"): [1.0, 1.0]}
    calls = []

    def runner(tree, spec):
        name = spec["tag"]
        calls.append((name, tree))
        if name == "broken" and tree == "current":
            raise RuntimeError("the child on the current tree failed")
        return rates[name, tree][sum(c == (name, tree) for c in calls) - 1]

    tgts = [_target("fast", absolute=24.0), _target("slow", absolute=24.0), _target("broken")]
    fast, slow, broken = bc.compare(tgts, 2, runner)
    # interleaved B, C, B, C per target; a failed row stops only its own rounds
    assert calls == [(n, t) for n in ("fast", "slow") for _ in range(2) for t in bc.TREES] + [
        ("broken", "baseline"), ("broken", "current")]
    assert fast.best == (12.0, 25.0) and fast.ratio == pytest.approx(25 / 12)
    assert fast.paired == pytest.approx([2.2, 25 / 12])
    assert fast.met and fast.absolute_met
    assert not slow.met and not slow.absolute_met and slow.ratio == pytest.approx(23 / 12)  # negative control
    assert broken.error.startswith("current:") and not broken.met
    lines = bc.table([fast, slow, broken])
    assert len(lines) == 4 and lines[0].startswith("target")
    assert "2.08x (2.08-2.20)" in lines[1] and " met; absolute reached" in lines[1]
    assert "NOT MET; absolute not reached" in lines[2] and "ERROR" in lines[3]
    json.dumps([r.as_dict() for r in (fast, slow, broken)])  # --json can save them


def test_compare_stops_on_a_wrong_tree():
    def runner(tree, spec):
        raise bc.BenchError("splitflyer_env was imported from elsewhere")

    with pytest.raises(bc.BenchError, match="imported from elsewhere"):
        bc.compare([_target("a")], 1, runner)


def test_time_targets_take_the_shortest_round_and_invert_the_ratio():
    """A time (the training target): each tree's best round is its shortest, the ratio is baseline /
    current, the absolute figure a ceiling; a line for information is printed but never met."""
    t = bc.Target("train time", "s", dict(kind="train_time", args={}, tag="t"), 3.5, 60.0, lower_is_better=True)
    res = bc.Result(t, baseline=[170.0, 160.0], current=[50.0, 44.0])
    assert res.best == (160.0, 44.0) and res.ratio == pytest.approx(160 / 44) and res.met and res.absolute_met
    assert res.paired == pytest.approx([170 / 50, 160 / 44])
    slow = bc.Result(t, baseline=[160.0], current=[64.0])  # negative control: 2.5x, over the 60-s ceiling
    assert not slow.met and not slow.absolute_met
    info = bc.Result(bc.Target("train PPO", "env-steps/s", dict(kind="train", args={}), None, 40e3),
                     baseline=[20e3], current=[50e3])
    assert info.ratio == pytest.approx(2.5) and not info.met and info.absolute_met
    lines = bc.table([res, slow, info])
    assert "3.64x (3.40-3.64)" in lines[1] and ">= 3.5x" in lines[1] and "<= 60" in lines[1] and " met;" in lines[1]
    assert "NOT MET; absolute not reached" in lines[2]
    assert "for information; absolute reached" in lines[3] and ">= 40 k" in lines[3]


def test_targets_are_the_issue_and_the_default_rows():
    tgts = bc.targets()
    names = [t.name for t in tgts]
    assert names[:2] == ["physics N=1024", "physics N=4096"]
    assert names[-2] == "train PPO bicopter_residual_acceleration_ppo" and not tgts[-2].is_target
    assert names[-1].startswith("train time to the headline policy") and tgts[-1].lower_is_better
    assert {t.ratio for t in tgts if t.is_target} == {2.0, 2.2, 2.4, 1.9, 3.5}
    for t in tgts:
        json.dumps(t.spec)  # a child gets its spec as JSON
    # the default run's target lines: one per target, its figure against the absolute one
    rows = [(t.row, 2 * t.absolute if i % 2 else 0.5 * t.absolute) for i, t in enumerate(tgts) if t.row]
    lines = target_lines(rows)
    assert len(lines) == len(tgts) and all(ln.startswith("target ") for ln in lines[:-2])
    assert "physics N=1024 world-steps/s: 5 M, absolute >= 10 M not reached" in lines[0]
    assert "physics N=4096 world-steps/s: 20 M, absolute >= 10 M reached" in lines[1]
    assert "not measured (no --train)" in lines[-1] and "(for information)" in lines[-2]
    timed = target_lines(rows, {tgts[-1].name: 45.0, tgts[-2].name: 30e3})
    assert "s: 45, absolute <= 60 reached; ratio >= 3.5x" in timed[-1]
    assert "env-steps/s (for information): 30 k, absolute >= 40 k not reached" in timed[-2]
    assert len(bc.targets(quick=True, train=False)) == len(tgts) - 3  # one physics size, no training


def test_training_targets_time_each_trees_headline_recipe():
    """The target times the fast headline recipe in the current tree and the headline config in the
    baseline tree (the baseline has no fast recipe), in seconds to the end of each one's schedule;
    the line for information runs the headline config in both; ``train_config`` runs one config
    everywhere, and every other target is the same spec in both trees."""
    from train.config import load

    info, train = bc.targets()[-2:]
    cur, base = bc.tree_spec(train.spec, "current"), bc.tree_spec(train.spec, "baseline")
    assert cur["args"]["config"] == bc.FAST_HEADLINE_CONFIG and base["args"]["config"] == bc.HEADLINE_CONFIG
    assert cur["kind"] == base["kind"] == "train_time" and (train.ratio, train.absolute) == (3.5, 60.0)
    assert set(cur) == set(base) == {"kind", "args"} and cur["args"]["rollouts"] == base["args"]["rollouts"] == 8
    assert train.name == "train time to the headline policy"
    assert bc.targets(train_config="x/y.toml")[-1].name == "train time to the headline policy, y"
    assert bc.tree_spec(info.spec, "current") == bc.tree_spec(info.spec, "baseline")
    assert info.spec["kind"] == "train" and info.spec["args"]["config"] == bc.HEADLINE_CONFIG
    fast, head = load(str(REPO / bc.FAST_HEADLINE_CONFIG)), load(str(REPO / bc.HEADLINE_CONFIG))
    assert (fast.env_kwargs, fast.frame_stack, fast.net_arch) == (head.env_kwargs, head.frame_stack, head.net_arch)
    for one in bc.targets(train_config=bc.HEADLINE_CONFIG)[-2:]:
        assert bc.tree_spec(one.spec, "current") == bc.tree_spec(one.spec, "baseline")
        assert bc.tree_spec(one.spec, "current")["args"]["config"] == bc.HEADLINE_CONFIG
    for t in bc.targets()[:-2]:
        assert bc.tree_spec(t.spec, "current") == bc.tree_spec(t.spec, "baseline") == t.spec


def test_train_time_is_the_schedule_at_the_sustained_rate(monkeypatch):
    from splitflyer_env import bench_worker
    from train.config import load

    monkeypatch.setattr(bench_worker, "train_rate", lambda config, *a, **k: 40e3)
    monkeypatch.chdir(REPO)
    cfg = load(bc.FAST_HEADLINE_CONFIG)
    assert (cfg.total_timesteps, cfg.num_envs * cfg.ppo.n_steps) == (2_000_000, 4096)
    # 489 whole updates of 4096 (the runs' 2,002,944 env-steps, train/reports/fast_headline.md)
    assert bench_worker.train_time(bc.FAST_HEADLINE_CONFIG) == pytest.approx(2_002_944 / 40e3)
    assert bench_worker.train_time(bc.HEADLINE_CONFIG) == pytest.approx(733 * 4096 / 40e3)  # 3 M -> 3,002,368


def test_child_times_its_own_tree_and_refuses_another(tmp_path):
    spec = dict(kind="physics", args=dict(num_worlds=1))
    out = bc.run_child(REPO, [spec], 1, 0.001, tmp_path)
    assert Path(out["file"]).resolve().is_relative_to(REPO) and out["rates"][0] > 0
    # negative control: told to time an empty tree, the child imports the editable install (this
    # repository) instead and must refuse
    with pytest.raises(bc.BenchError, match="refusing to time the wrong tree: splitflyer_env was imported from"):
        bc.run_child(tmp_path, [spec], 1, 0.001, tmp_path)


def test_bad_revision_and_misused_flags_are_clear_errors():
    r = _bench("--against", "no-such-rev-19")
    assert r.returncode == 2 and "--against 'no-such-rev-19': not a commit of the repository" in r.stderr, r.stderr
    r = _bench("--against-path", "/nonexistent/tree")
    assert r.returncode == 2 and "no splitflyer_env package in /nonexistent/tree" in r.stderr, r.stderr
    r = _bench("--rounds", "2")
    assert r.returncode == 2 and "--rounds needs --against REV or --against-path DIR" in r.stderr, r.stderr


def _worktrees() -> str:
    return subprocess.run(["git", "-C", str(REPO), "worktree", "list"], capture_output=True, text=True).stdout


def test_worktree_is_temporary_even_on_ctrl_c():
    with pytest.raises(KeyboardInterrupt), bc.worktree(REPO, "HEAD") as path:
        assert (path / "splitflyer_env" / "__init__.py").is_file() and str(path) in _worktrees()
        raise KeyboardInterrupt
    assert not path.exists() and str(path) not in _worktrees()


@pytest.mark.slow
def test_quick_comparison_runs(tmp_path):
    """A real run, B, C x 2, the table and the JSON. The baseline is this checkout itself
    (``--against-path``: its numba cache is warm; a worktree of HEAD compiles every kernel anew,
    30-100 s on 2 busy cores)."""
    out = tmp_path / "cmp.json"
    r = _bench("--against-path", str(REPO), "--quick", "--no-train", "--only", "physics", "--rounds", "2",
               "--json", str(out), timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "physics N=64 baseline round 2" in r.stdout and "physics N=64 current round 2" in r.stdout
    assert "issue 19 targets" in r.stdout and "of 1 targets met" in r.stdout
    doc = json.loads(out.read_text())
    (res,) = doc["results"]
    assert len(res["baseline_rates"]) == len(res["current_rates"]) == 2 and res["ratio"] > 0
    assert doc["machine"]["cores"] == os.cpu_count() and len(doc["load_before"]) == 3
