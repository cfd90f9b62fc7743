"""The RLlib path (``python -m train.rllib``): the env through RLlib's PettingZoo wrapper ends its
episodes exactly when no agent is left, one training iteration checkpoints, resumes, and its
checkpoint is evaluated by the benchmark's own evaluator.

Runs in the venv with the ``rllib`` extra (``ray[rllib]`` pins gymnasium; ``.ci/run`` builds that
venv and sets ``SPLITFLYER_REQUIRE_RLLIB=1``, so a missing RLlib there fails instead of skipping)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

if os.environ.get("SPLITFLYER_REQUIRE_RLLIB") == "1":
    import ray.rllib  # noqa: F401  (the RLlib venv: must import)
else:
    pytest.importorskip("ray.rllib", reason="the rllib extra lives in its own venv (README, Multi-agent benchmark)")

from splitflyer_env.multiagent.rllib import RLlibPolicy, make_rllib_env  # noqa: E402
from splitflyer_env.multiagent.tasks import evaluate_task  # noqa: E402


def test_episode_ends_when_no_agent_is_left():
    env = make_rllib_env({"split": "start_split", "action_type": "residual", "episode_length": 0.3,
                          "separation": 0.4})
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"bicopter_cw", "bicopter_ccw"}
    ends = []
    while True:
        obs, rew, term, trunc, _ = env.step({a: np.zeros(3, np.float32) for a in env.par_env.agents})
        ends.append((term["__all__"], trunc["__all__"]))
        if term["__all__"] or trunc["__all__"]:
            break
    assert not env.par_env.agents and len(ends) == 30
    assert ends[-1] == (False, True) and not any(t or u for t, u in ends[:-1])  # the time limit, never earlier
    # a module terminating in the very step its partner is truncated: RLlib's own wrapper reports
    # neither "__all__" (not every agent terminated, not every agent truncated) and would step an
    # env without agents; here the episode ends
    par = env.par_env

    def last_step(actions):
        par.agents = []
        return ({a: None for a in actions}, {a: 0.0 for a in actions}, {"bicopter_cw": True, "bicopter_ccw": False},
                {"bicopter_cw": False, "bicopter_ccw": True}, {a: {} for a in actions})

    env.reset(seed=0)
    par.step = last_step
    _, _, term, trunc, _ = env.step({"bicopter_cw": np.zeros(3), "bicopter_ccw": np.zeros(3)})
    assert term["__all__"] is False and trunc["__all__"] is True
    base = type(env).__mro__[1]  # RLlib's ParallelPettingZooEnv: the case it misses (negative control)
    _, _, t0, u0, _ = base.step(env, {"bicopter_cw": np.zeros(3), "bicopter_ccw": np.zeros(3)})
    assert not t0["__all__"] and not u0["__all__"]


def test_train_one_iteration_checkpoint_resume_and_evaluate(tmp_path):
    from train.rllib import load, train

    sets = ["iterations=1", "train_batch_size=200", "minibatch_size=100", "num_epochs=1", "num_env_runners=0",
            "checkpoint_every=1", "eval_episodes=3", "lr=0.0", "env_kwargs.episode_length=2.0"]
    cfg = load("train/configs/multiagent_close_quarters_rllib_ppo.toml", sets)
    run = tmp_path / "run"
    meta = train(cfg, run)
    assert (run / "checkpoint" / "learner_group").is_dir()
    assert meta["agent_steps"] >= 400 and meta["env_steps"] >= 200  # 2 agents per arena step
    assert meta["evaluation"]["episodes"] == 3
    # lr = 0: the residual is still exactly its initial 0, so the checkpoint flies exactly the baseline
    pol = RLlibPolicy(os.path.relpath(run / "checkpoint"))  # a relative path too (RLlib itself wants a URI)
    obs = np.random.default_rng(0).normal(size=(8, pol.module.observation_space.shape[0])).astype(np.float32)
    assert np.array_equal(pol(obs), np.zeros((8, 3)))
    kw = dict(cfg.env_kwargs)
    task = kw.pop("task")
    learned = evaluate_task(task, pol, 3, 10**9, **kw)
    base = evaluate_task(task, None, 3, 10**9, **kw)
    assert np.array_equal(learned["h_rms"], base["h_rms"], equal_nan=True)
    assert meta["evaluation"]["success_rate"] == base["success_rate"]
    # resume: one more iteration from the checkpoint
    with pytest.raises(ValueError, match="finished run"):
        train(cfg, run)
    with pytest.raises(ValueError, match=r"another config; differences \(saved -> given\):\n  lr: 0.0 -> 0.001$"):
        train(load("train/configs/multiagent_close_quarters_rllib_ppo.toml", [*sets, "lr=1e-3"]), run, resume=True)
    meta2 = train(load("train/configs/multiagent_close_quarters_rllib_ppo.toml", [*sets, "iterations=2"]), run,
                  resume=True)
    assert meta2["resumed_from_iteration"] == 1 and meta2["agent_steps"] > meta["agent_steps"]
    assert json.loads((run / "progress.json").read_text())["iterations"] == 2
    # the evaluation alone again, from the command line
    from train.rllib import main

    (run / "metadata.json").write_text(json.dumps({k: v for k, v in meta2.items() if not k.startswith("evaluation")}))
    main(["--config", "train/configs/multiagent_close_quarters_rllib_ppo.toml", "--run-dir", str(run), "--evaluate-only",
          *[x for s in sets for x in ("--set", s)]])
    again = json.loads((run / "metadata.json").read_text())
    assert again["evaluation"]["episodes"] == 3 and again["evaluation_heldout"]["heldout"] is True
    assert again["agent_steps"] == meta2["agent_steps"]  # the training's record kept
    # negative control: with a learning rate, one iteration moves the residual off 0
    other = train(load("train/configs/multiagent_close_quarters_rllib_ppo.toml", [*sets, "lr=1e-3", "eval_episodes=0"]),
                  tmp_path / "other")
    assert "evaluation" not in other
    assert np.abs(RLlibPolicy(tmp_path / "other" / "checkpoint")(obs)).max() > 0.0


def test_bad_config_names_itself():
    from train.rllib import load

    with pytest.raises(ValueError, match="unknown config key 'iteratons'"):
        load(None, ["iteratons=3", "env_kwargs.task=close_quarters"])
    with pytest.raises(ValueError, match="env_kwargs.task must name"):
        load(None, ["env_kwargs={}"])
    with pytest.raises(ValueError, match="minibatch_size=500 is larger"):
        load(None, ["train_batch_size=100", "minibatch_size=500"])
