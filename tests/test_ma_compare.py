"""The multi-agent benchmark report (``python -m train.ma_compare``): its statistics and targets on
given numbers, and a smoke run on tiny trained models that writes every part of the report."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from train import ma_compare as M  # noqa: E402

BASE, TUNED = "baseline (residual 0)", "tuned baseline (Optuna, same budget)"


def _res(success, h):
    success = np.asarray(success, bool)
    return {"success": success, "h_rms": np.asarray(h, float), "failure_reasons": {"collision": int((~success).sum())},
            "settle_time": np.full(np.shape(h), np.nan), "min_separation": np.zeros(success.size),
            "dock_time": np.full(success.size, np.nan)}


def test_row_stats_point_iqm_and_intervals():
    rng = np.random.default_rng(0)
    h = rng.uniform(0.1, 0.5, size=(5, 20, 2))
    runs = [_res(rng.uniform(size=20) > 0.3, h[i]) for i in range(5)]
    s = M.row_stats(runs, reps=300)
    from scipy.stats import trim_mean

    assert s["h_rms"][0] == pytest.approx(trim_mean(h.ravel(), 0.25), rel=1e-12)
    succ = np.stack([r["success"] for r in runs]).astype(float)
    assert s["success"][0] == pytest.approx(succ.mean())
    assert s["success"][1] <= s["success"][0] <= s["success"][2] and s["success"][1] < s["success"][2]
    assert s["collision_rate"] == pytest.approx((1 - succ).mean())
    # one deterministic run (a baseline): a point interval
    one = M.row_stats(runs[:1], reps=300)
    assert one["success"][1] == one["success"][0] == one["success"][2]


def _stats(base, tuned, learned: dict):
    def st(p, lo, hi, runs=5):
        return {"success": (p, lo, hi), "runs": runs}

    rows = {BASE: st(base, base, base, 1), TUNED: st(tuned, tuned, tuned, 1), **{k: st(*v) for k, v in learned.items()}}
    return {"training conditions": rows, "held-out": rows}


def test_targets_need_intervals_apart_and_list_every_row_below():
    t = M.targets({
        "a": _stats(0.5, 0.7, {"ppo": (0.8, 0.6, 0.9), "mappo": (0.6, 0.4, 0.8), "one seed": (0.9, 0.9, 0.9, 1)}),
        "b": _stats(0.5, 0.7, {"ppo": (0.8, 0.45, 0.95)}),  # better point, interval not apart
        "c": _stats(0.5, 0.4, {"ppo": (0.3, 0.2, 0.4), "mappo": (0.45, 0.3, 0.6)}),
    }, min_runs=5)
    # a one-seed row (a point interval over seeds) is never the best row
    assert t["a"]["best"] == "ppo" and t["a"]["beats_baseline"] and not t["a"]["beats_tuned"]
    assert t["a"]["not_eligible"] == ["one seed"]
    assert t["a"]["below"] == []
    assert t["b"]["best"] == "ppo" and not t["b"]["beats_baseline"]
    assert not t["c"]["beats_baseline"]
    below = {(c, k): apart for c, k, _, _, apart in t["c"]["below"]}
    assert below == {("training conditions", "ppo"): True, ("held-out", "ppo"): True,
                     ("training conditions", "mappo"): False, ("held-out", "mappo"): False}


def test_ma_compare_smoke_writes_every_part(tmp_path, monkeypatch):
    from train.common import train
    from train.config import load

    models = tmp_path / "models"
    task = "close_quarters"
    shutil.copytree(M.REPO / "train" / "models" / f"multiagent_{task}_tuned_baseline",
                    models / f"multiagent_{task}_tuned_baseline")
    for suffix in ("ppo", "safe_mappo"):
        cfg = load(M.REPO / "train" / "configs" / f"multiagent_{task}_{suffix}.toml",
                   ["total_timesteps=256", "num_envs=2", "ppo.n_steps=64", "ppo.batch_size=128", "progress_bar=false",
                    f"baseline_gains={models / f'multiagent_{task}_tuned_baseline'}" if "safe" in suffix else "seed=0"])
        train(cfg, models / f"multiagent_{task}_{suffix}" / "seed_0")
    out = tmp_path / "report"
    path = M.main(["--models", str(models), "--out", str(out), "--tasks", task, "--episodes", "2", "--seeds", "1",
                   "--reps", "20", "--no-video"])
    text = path.read_text()
    for row in (BASE, TUNED, "shared residual PPO", "MAPPO (central critic), tuned + envelope"):
        assert f"| {row} |" in text
    assert "**training conditions**" in text and "**held-out**" in text and "## Targets" in text
    assert "agent-steps / s" in text
    assert (out / f"ma_{task}.png").stat().st_size > 10_000
    assert not (out / f"ma_{task}.gif").exists()
    # the GIF: the baseline beside a learned row, on a 2-s version of the task (20 control periods per frame)
    from PIL import Image

    from splitflyer_env.multiagent import tasks as T

    short = dataclasses.replace(T.TASKS[task], env_kwargs={**T.TASKS[task].env_kwargs, "episode_length": 4.0})
    monkeypatch.setitem(T.TASKS, task, short)
    run = models / f"multiagent_{task}_ppo" / "seed_0"
    caption = M.task_video(task, ("shared residual PPO", run), np.array([True, False]), np.array([True, True]),
                           out / "v.gif", every=20, size=(120, 120))
    gif = Image.open(out / "v.gif")
    assert gif.n_frames == 21 and gif.size == (240, 120)  # 400 steps / 20 + the first frame; side by side
    assert "arena seed 1000000001, the first evaluation arena where the two rows' outcomes differ" in caption
    assert caption.startswith("Left: the baseline (fails); right: shared residual PPO")
