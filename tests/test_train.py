"""The training infrastructure (train/): configs, residual initialisation, training end to end,
resume, evaluation metrics, the comparison report (--quick) and the Ray Tune sweep."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="the `train` extra is not installed")

from train import common  # noqa: E402
from train import config as C  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
RLLIB_CONFIGS = sorted((REPO / "train" / "configs").glob("*_rllib_*.toml"))  # python -m train.rllib's own keys
CONFIGS = sorted(set((REPO / "train" / "configs").glob("*.toml")) - set(RLLIB_CONFIGS))
TINY = ["total_timesteps=256", "num_envs=4", "ppo.n_steps=64", "ppo.batch_size=64", "ppo.n_epochs=1",
        "sac.learning_starts=32", "sac.buffer_size=1000", "sac.batch_size=32", "sac.gradient_steps=1",
        "progress_bar=false", "env_kwargs.episode_length=0.5"]
SHORT = {"episode_length": 0.5}


def tiny(name: str, *extra: str) -> C.TrainConfig:
    return C.load(REPO / "train" / "configs" / f"{name}.toml", [*TINY, *extra])


# --------------------------------------------------------------------------- config
@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_committed_configs_load(path):
    cfg = C.load(path)
    assert cfg.env_id in C.ENV_IDS and cfg.algo in C.ALGOS
    if "residual_acceleration" in path.stem or "safe_residual" in path.stem:
        assert cfg.env_kwargs["action_type"] == "residual_acceleration" and cfg.residual_init
    elif "residual" in path.stem:
        assert cfg.env_kwargs["action_type"] == "residual" and cfg.residual_init
    if "safe_residual" in path.stem:  # issue 18's row: on the tuned baseline, in the safety layer, every start
        assert cfg.baseline_gains and cfg.env_kwargs["safety"] == "geofence"
        assert set(cfg.env_kwargs["start"]) == {"hover", "launch_platform", "hand_throw"}
        assert {g.get("physics") for g in cfg.env_groups} == {"report", "full"}
    if "scratch" in path.stem:
        assert cfg.env_kwargs["action_type"] == "thrust_torque" and not cfg.residual_init
    if cfg.multiagent and "task" in cfg.env_kwargs:  # the multi-agent benchmark: a task, the learner's keys
        from splitflyer_env.multiagent.tasks import TASK_NAMES

        assert cfg.env_kwargs["task"] in TASK_NAMES and path.stem.startswith(f"multiagent_{cfg.env_kwargs['task']}_")
        assert cfg.central_critic == path.stem.endswith("_mappo")
        if "_safe_" in path.stem:
            assert cfg.env_kwargs["safety"] == "envelope"
            assert (REPO / cfg.baseline_gains / "gains.json").is_file()


@pytest.mark.parametrize("path", RLLIB_CONFIGS, ids=[p.stem for p in RLLIB_CONFIGS])
def test_committed_rllib_configs_load(path):
    from splitflyer_env.multiagent.tasks import TASK_NAMES
    from train.rllib import load

    cfg = load(path)  # no Ray needed to read one
    assert cfg.env_kwargs["task"] in TASK_NAMES


def test_every_config_field_has_a_docstring():
    for cls in (C.TrainConfig, C.PPOConfig, C.SACConfig):
        docs = C.field_docs(cls)
        missing = [f.name for f in dataclasses.fields(cls) if not docs.get(f.name)]
        assert not missing, f"{cls.__name__}: fields without a docstring: {missing}"


def test_overrides_are_typed_and_nested():
    cfg = C.load(None, ["seed=3", "learning_rate=1e-4", "net_arch=[32, 32]", "ppo.n_steps=128",
                        "env_kwargs.trajectory=circle", "progress_bar=false"])
    assert (cfg.seed, cfg.learning_rate, cfg.net_arch, cfg.ppo.n_steps) == (3, 1e-4, [32, 32], 128)
    assert cfg.env_kwargs["trajectory"] == "circle" and cfg.env_kwargs["action_type"] == "residual"
    assert cfg.progress_bar is False
    with pytest.raises(ValueError, match="must be an integer"):
        C.load(None, ["seed=1.5"])


@pytest.mark.parametrize("override, match", [
    ("env_id=SplitFlyer/Hexacopter-v0", r"unknown env id .*SplitFlyer/Bicopter-v0.*splitflyer_v0"),
    ("algo=dqn", r"unknown algorithm 'dqn'; valid algorithms: \['ppo', 'sac'\]"),
    ("lerning_rate=1e-3", r"unknown config key 'lerning_rate'.*valid keys: .*learning_rate"),
    ("ppo.nsteps=3", r"unknown config key 'ppo.nsteps'.*ppo.n_steps"),
])
def test_bad_config_values_list_the_valid_ones(override, match):
    with pytest.raises(ValueError, match=match):
        C.load(None, [override])


def test_unknown_key_in_a_toml_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('algo = "ppo"\nnum_env = 4\n')
    with pytest.raises(ValueError, match=r"unknown config key 'num_env' in .*bad.toml.*num_envs"):
        C.load(bad)
    with pytest.raises(ValueError, match="does not exist"):
        C.load(tmp_path / "missing.toml")


def test_unknown_env_argument_is_reported_by_the_env():
    cfg = C.load(None, ["env_kwargs.trajectroy=circle", "num_envs=2"])
    with pytest.raises(ValueError, match=r"unknown keyword arguments \['trajectroy'\].*trajectory"):
        common.make_env(cfg)


def test_baseline_gains_path_gives_the_env_the_tuned_gains(tmp_path):
    """``baseline_gains`` (a tuned-baseline path) reaches the env as that gains object: residual 0 then
    flies the tuned baseline, not the calibrated one (negative control)."""
    from train.tune_baseline import load_gains

    path = "train/models/bicopter_tuned_baseline"
    cfg = C.load(None, ["num_envs=2", f"baseline_gains={path}", "env_kwargs.action_type=residual_acceleration"])
    gains = load_gains(REPO / path)[0]
    assert common.env_kwargs(cfg)["baseline_gains"] == gains and "baseline_gains" not in cfg.env_kwargs
    calibrated = C.load(None, ["num_envs=2", "env_kwargs.action_type=residual_acceleration"])
    tuned_env, cal_env = common.make_env(cfg), common.make_env(calibrated)
    assert tuned_env.venv.core.cfg.baseline_gains == gains
    tuned_env.reset(), cal_env.reset()
    for _ in range(30):
        ot, *_ = tuned_env.step(np.zeros((2, 3), np.float32))
        oc, *_ = cal_env.step(np.zeros((2, 3), np.float32))
    assert not np.array_equal(ot, oc)
    with pytest.raises(ValueError, match="does not exist"):
        common.make_env(C.load(None, ["baseline_gains=no/such/dir", "env_kwargs.action_type=residual_acceleration"]))
    with pytest.raises(ValueError, match="not both"):
        C.from_dict({"baseline_gains": path, "env_kwargs": {"baseline_gains": {}}})


def test_env_groups_split_the_worlds_and_are_checked():
    cfg = C.load(None, ["num_envs=3", "env_kwargs.episode_length=0.2",
                        'env_groups=[{physics = "report"}, {physics = "full"}]'])
    venv = common.make_env(cfg)
    assert [(p.num_envs, p.venv.core.cfg.physics.rotor_inertia) for p in venv.parts] == [(2, False), (1, True)]
    for bad, match in (('env_groups=[{}]', "non-empty env-argument tables"), ("env_groups=[1]", "tables"),
                       ('env_groups=[{physics = "full"}, {physics = "full"}]', "at least as many worlds")):
        with pytest.raises(ValueError, match=match):
            C.load(None, ["num_envs=1", bad])
    with pytest.raises(ValueError, match="multi-agent"):
        C.load(None, ["env_id=splitflyer_v0", 'env_groups=[{physics = "full"}]'])


def test_cli_error_exits_cleanly(capsys):
    from train import ppo  # noqa: F401  (the entry point module imports)

    with pytest.raises(SystemExit) as exc:
        common.main("ppo", ["--set", "algo=a2c"])
    assert exc.value.code == 2
    assert "unknown algorithm 'a2c'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        common.main("ppo", ["--config", str(REPO / "train/configs/bicopter_residual_sac.toml")])
    assert "run it with python -m train.sac" in capsys.readouterr().err


# --------------------------------------------------------------------------- residual start
@pytest.mark.parametrize("name", ["bicopter_residual_ppo", "bicopter_residual_sac", "quadcopter_residual_ppo",
                                  "multiagent_residual_ppo"])
def test_residual_policy_starts_exactly_at_the_baseline(name):
    cfg = tiny(name, "num_envs=2")
    venv = common.wrap_normalize(cfg, common.make_env(cfg))
    model = common.make_model(cfg, venv)
    obs = venv.reset()
    rng = np.random.default_rng(0)
    for o in (obs, rng.normal(size=obs.shape).astype(np.float32) * 5):
        action, _ = model.predict(o, deterministic=True)
        assert np.array_equal(action, np.zeros_like(action)), action  # exactly 0: residual 0 is the baseline
    # the model's initial actions fly exactly the zero-residual (baseline) episode
    if not cfg.multiagent:
        a, b = common.make_env(cfg, seed=5), common.make_env(cfg, seed=5)
        oa, ob = a.reset(), b.reset()
        for _ in range(20):
            act, _ = model.predict(oa, deterministic=True)
            oa, *_ = a.step(act)
            ob, *_ = b.step(np.zeros_like(act))
        assert np.array_equal(oa, ob)
    # negative control: SB3's default initialisation does not output exactly 0
    cfg.residual_init = False
    model = common.make_model(cfg, venv)
    action, _ = model.predict(rng.normal(size=obs.shape).astype(np.float32), deterministic=True)
    assert np.any(action != 0)


# --------------------------------------------------------------------------- training
def test_quick_training_writes_a_loadable_model_that_reproduces(tmp_path):
    from splitflyer_env.experiments.rl import rollout

    run = tmp_path / "run"
    path = common.train(tiny("bicopter_residual_ppo"), run, argv=["test"])
    assert path == run.resolve() / "model.zip"
    for f in ("model.zip", "vecnormalize.pkl", "config.json", "metadata.json"):
        assert (run / f).is_file(), f
    meta = json.loads((run / "metadata.json").read_text())
    assert meta["num_timesteps"] == 256 and meta["finished"]
    assert meta["config"]["seed"] == 0 and meta["versions"]["stable-baselines3"]
    assert "commit" in meta["git"] and meta["hardware"]["cpu_count"]
    assert list((run / "logs" / "part_000").glob("events.out.tfevents.*")), "no TensorBoard log"
    pol = common.TrainedPolicy(run)
    assert pol.obs_rms is not None
    kwargs = {**pol.config.env_kwargs, "trajectory": "circle_loop", **SHORT}
    r1 = rollout("SplitFlyer/Bicopter-v0", kwargs, [pol], 3, 123)
    r2 = rollout("SplitFlyer/Bicopter-v0", kwargs, [common.TrainedPolicy(run)], 3, 123)
    for k in ("h_rms", "v_rms", "effort", "torque_active", "spin_dev", "success"):
        assert np.array_equal(r1[k], r2[k]), k
    r3 = rollout("SplitFlyer/Bicopter-v0", kwargs, [pol], 3, 124)  # negative control: other episodes
    assert not np.array_equal(r1["h_rms"], r3["h_rms"])


def test_frame_stacked_policy_sees_what_vecframestack_fed_it_in_training(tmp_path):
    """A frame_stack=3 run: TrainedPolicy rebuilds the stacked observation (oldest first, zeros
    after a reset) exactly as SB3's VecFrameStack did on the training env; negative control: a
    policy that was not reset keeps the previous episode's frames."""
    run = tmp_path / "fs"
    common.train(tiny("bicopter_residual_ppo", "frame_stack=3"), run, argv=["test"])
    pol = common.TrainedPolicy(run)
    assert pol.frame_stack == 3 and pol.obs_rms.mean.shape == (3 * 26,)
    venv = common.make_env(pol.config, seed=7)  # VecFrameStack around the SB3 adapter
    stacked = venv.reset()
    pol.reset()
    np.testing.assert_array_equal(pol.stacked(stacked[:, -26:]), stacked)  # newest frame last, zeros before
    for _ in range(5):
        a = np.zeros((venv.num_envs, 3), np.float32)
        stacked, *_ = venv.step(a)
        np.testing.assert_array_equal(pol.stacked(stacked[:, -26:]), stacked)
    pol.stacked(stacked[:, -26:])  # no reset: the frames carry over
    assert not np.array_equal(pol.stacked(stacked[:, -26:])[:, :26], np.zeros((venv.num_envs, 26)))


def test_resume_continues_the_step_count_and_refuses_another_config(tmp_path):
    run = tmp_path / "run"
    cfg = tiny("bicopter_residual_ppo", "checkpoint_every=128")
    common.train(cfg, run)
    assert sorted(p.name for p in (run / "checkpoints").glob("model_*_steps.zip")) == \
        ["model_128_steps.zip", "model_256_steps.zip"]
    model_bytes = (run / "model.zip").read_bytes()
    # a second run into the same dir without --resume is refused, nothing overwritten
    with pytest.raises(ValueError, match="already holds a run; pass --resume"):
        common.train(cfg, run)
    assert (run / "model.zip").read_bytes() == model_bytes
    # resume into a run of another config: refused with the difference
    other = tiny("bicopter_residual_ppo", "checkpoint_every=128", "learning_rate=0.001", "env_kwargs.trajectory=circle_loop")
    with pytest.raises(ValueError, match=r"(?s)another config.*env_kwargs.trajectory: 'random' -> 'circle_loop'"
                                         r".*learning_rate: 0.0003 -> 0.001"):
        common.train(other, run, resume=True)
    # resume with a larger budget continues from 256
    more = tiny("bicopter_residual_ppo", "checkpoint_every=128", "total_timesteps=512")
    common.train(more, run, resume=True)
    meta = json.loads((run / "metadata.json").read_text())
    assert meta["num_timesteps"] == 512
    assert [s["start_steps"] for s in meta["sessions"]] == [0, 256]
    steps = [int(line.split(",")[0]) for line in _column(run / "logs/part_001/progress.csv", "time/total_timesteps")]
    assert steps[0] > 256 and steps[-1] == 512
    assert (run / "checkpoints" / "model_512_steps.zip").exists()


def _column(path: Path, name: str) -> list[str]:
    import csv

    with open(path) as fh:
        return [row[name] for row in csv.DictReader(fh)]


def test_missing_or_corrupt_model_file_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="model file .* does not exist"):
        common.load_model(tmp_path / "nope.zip", "ppo")
    bad = tmp_path / "model.zip"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="is corrupt"):
        common.load_model(bad, "ppo")
    assert bad.read_bytes() == b"not a zip file"  # nothing overwritten
    with pytest.raises(ValueError, match="not a training run"):
        common.TrainedPolicy(tmp_path)
    from train.tune_baseline import load_gains

    with pytest.raises(ValueError, match="does not exist"):  # (optuna is imported only to tune)
        load_gains(tmp_path / "missing")


# --------------------------------------------------------------------------- metrics
def test_rollout_metrics_match_an_independent_single_env_computation():
    """h-RMS, v-RMS and effort of the batched rollout against a plain single-env loop on the true state."""
    import gymnasium as gym

    from splitflyer_env.experiments.rl import rollout

    kwargs = dict(task="track", trajectory="circle_loop", action_type="residual", episode_length=0.3,
                  domain_randomization=True)
    res = rollout("SplitFlyer/Bicopter-v0", kwargs, [None, lambda o: np.full((len(o), 3), 0.5)], 2, 40)
    for k, act in enumerate((0.0, 0.5)):
        for j in range(2):
            env = gym.make("SplitFlyer/Bicopter-v0", **kwargs)
            env.reset(seed=40 + j)
            u = env.unwrapped
            h2 = v2 = e2 = 0.0
            n = 0
            done = False
            wp = u.episode_params
            while not done:
                _, _, term, trunc, _ = env.step(np.full(3, act, np.float32))
                err = u.state.position - u.core.ref[0, 0:3]
                h2 += err[0] ** 2 + err[1] ** 2
                v2 += err[2] ** 2
                e2 += np.mean(((u.core.sim.thrusts[0] - wp.hover_thrust_per_motor) / wp.max_thrust) ** 2)
                n += 1
                done = term or trunc
            assert res["steps"][k, j] == n
            np.testing.assert_allclose(res["h_rms"][k, j], np.sqrt(h2 / n), rtol=1e-12)
            np.testing.assert_allclose(res["v_rms"][k, j], np.sqrt(v2 / n), rtol=1e-12)
            np.testing.assert_allclose(res["effort"][k, j], np.sqrt(e2 / n), rtol=1e-12)
    # a constant thrust residual costs effort and changes the vertical error (negative control)
    assert np.all(res["effort"][1] > res["effort"][0]) and not np.allclose(res["v_rms"][1], res["v_rms"][0])


def test_probability_of_improvement_matches_rliable():
    pytest.importorskip("rliable", reason="the `train` extra (rliable) is not installed")
    from rliable import metrics

    from train.compare import _poi, prob_improvement

    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(5, 7)), rng.normal(0.3, size=(1, 7))
    np.testing.assert_allclose(_poi(-x, -y), metrics.probability_of_improvement(-x, -y), rtol=1e-12)
    p, lo, hi = prob_improvement(x, y, 200)
    assert lo <= p <= hi
    q, *_ = prob_improvement(y, x, 200)
    np.testing.assert_allclose(p + q, 1.0)  # P(x better) + P(y better) = 1 (ties count half)


# --------------------------------------------------------------------------- report, sweep
@pytest.mark.slow
def test_compare_quick_writes_a_report_with_every_column(tmp_path):
    for mod in ("rliable", "optuna"):
        pytest.importorskip(mod, reason="the `train` extra is not installed")
    from splitflyer_env.experiments.rl import METRICS
    from train import compare

    path = compare.main(["--quick", "--out", str(tmp_path)])
    text = path.read_text()
    header = [line for line in text.splitlines() if line.startswith("| condition | row |")]
    assert header and all(h == header[0] for h in header)
    for col in compare.COLUMNS:
        assert col in METRICS and compare.COLUMN_TITLES[col] in header[0]
    assert "P(h-RMS < calibrated)" in header[0]
    for vehicle, conds in compare.CONDITIONS.items():
        for cond in conds:
            assert f"### {cond}" in text
        for name, *_ in compare._row_specs(vehicle):
            assert f"| {name} |" in text
        assert any(f"### {c}" in text and compare.is_full_physics(c) for c in conds)
    assert text.count("(held out: never seen in training)") == 2 * 3 * 2  # vehicles x held out x physics
    assert text.count("Safety targets (issue 18") == 2 and text.count("safety targets met") == 2
    assert "shared residual PPO" in text and "Multi-agent" in text
    # the Bicopter-v0 policy on the split modules: every row, with numbers (a split is flown in --quick)
    assert "### A Bicopter-v0 policy on the split modules" in text
    for name in ("baseline (residual 0)", *(r[0] for r in compare.TRANSFER_ROWS)):
        line = next(ln for ln in text.splitlines() if ln.startswith(f"| {name} |"))
        assert "nan" not in line, line
    for f in ("bicopter_learning_curves.png", "bicopter_trajectory.png", "quadcopter_trajectory.png", "results.csv"):
        assert (tmp_path / f).stat().st_size > 0, f


def test_safety_targets_follow_their_rule():
    """Issue 18's targets from given numbers: success met when the safe row's interval reaches the higher
    baseline rate; h-RMS on the headline met at <= 0.7 x the lower baseline IQM with the intervals apart,
    elsewhere when the row's interval reaches the lower baseline IQM; one safe row for every condition."""
    from train import compare as M

    conds = list(M.CONDITIONS["bicopter"])
    head = M.HEADLINE["bicopter"]
    rows = [M.Row("calibrated baseline", "baseline"), M.Row("best-tuned baseline", "tuned"),
            M.Row(M.SAFE_ROW, "learned", env_kwargs={"safety": "envelope"}),
            M.Row(M.SAFE_OFF_ROW, "learned", env_kwargs={"safety": None})]

    def est(safe_succ, safe_h, head_h):
        out = {}
        for c in conds:
            h = head_h if c == head else safe_h
            out[c] = {"calibrated baseline": {"success": (0.9, 0.9, 0.9), "h_rms": (0.3, 0.3, 0.3)},
                      "best-tuned baseline": {"success": (1.0, 1.0, 1.0), "h_rms": (0.2, 0.2, 0.2)},
                      M.SAFE_ROW: {"success": safe_succ, "h_rms": h},
                      M.SAFE_OFF_ROW: {"success": (1.0, 1.0, 1.0), "h_rms": (0.01, 0.01, 0.01)}}  # not a safe row
        return out

    lines, unmet = M.safety_target_lines("bicopter", rows, est((0.99, 0.97, 1.0), (0.21, 0.19, 0.23), (0.1, 0.09, 0.11)))
    assert unmet == [] and f"{2 * len(conds)} of {2 * len(conds)} safety targets met." in "\n".join(lines)
    assert all(M.SAFE_OFF_ROW not in ln for ln in lines)
    # the success interval below the tuned baseline's 100 %: every condition unmet, by how much
    _, unmet = M.safety_target_lines("bicopter", rows, est((0.95, 0.92, 0.98), (0.21, 0.19, 0.23), (0.1, 0.09, 0.11)))
    assert len(unmet) == len(conds) and all("2 points short" in u for u in unmet)
    # the headline at 0.75 x (not <= 0.7 x), and elsewhere an interval entirely above the tuned IQM
    _, unmet = M.safety_target_lines("bicopter", rows, est((1.0, 1.0, 1.0), (0.25, 0.21, 0.3), (0.15, 0.14, 0.16)))
    assert len(unmet) == len(conds) and any(head in u and "0.75 x" in u for u in unmet)
    # the headline at 0.6 x but intervals touching the baseline's: not apart, unmet
    _, unmet = M.safety_target_lines("bicopter", rows, est((1.0, 1.0, 1.0), (0.2, 0.18, 0.22), (0.12, 0.08, 0.2)))
    assert len(unmet) == 1 and head in unmet[0]


@pytest.mark.slow
def test_sweep_runs_two_tiny_trials_on_local_ray(tmp_path):
    pytest.importorskip("ray.tune", reason="the `sweep` extra is not installed")
    from train.sweep import parse_seeds, sweep

    assert parse_seeds("0-2,5") == [0, 1, 2, 5]
    res = sweep([str(REPO / "train/configs/bicopter_residual_ppo.toml")], [0, 1], tmp_path,
                TINY, num_cpus=2)
    assert sorted(r["seed"] for r in res) == [0, 1]
    for s in (0, 1):
        meta = json.loads((tmp_path / "bicopter_residual_ppo" / f"seed_{s}" / "metadata.json").read_text())
        assert meta["num_timesteps"] == 256 and meta["config"]["seed"] == s
    assert os.path.isdir(tmp_path / "_ray")
