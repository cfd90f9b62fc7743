"""``python -m train.rllib --config train/configs/multiagent_close_quarters_rllib_ppo.toml [--set KEY=VALUE]
[--address ADDR] [--run-dir DIR] [--resume]``

Shared-parameter residual PPO on ``splitflyer_v0`` with **Ray RLlib** (new API stack), for users who
outgrow one machine: the env through RLlib's PettingZoo wrapper
(:func:`splitflyer_env.multiagent.rllib.make_rllib_env`), every module agent mapped to one RLModule,
locally (``ray.init`` on this machine) or on a running Ray cluster (``--address``, e.g.
``ray://head:10001`` or ``auto``). Checkpoints every ``checkpoint_every`` iterations (``--resume``
continues from the last one); at the end the checkpoint is evaluated by the benchmark's own
evaluator (:func:`splitflyer_env.multiagent.tasks.evaluate_task`, the same arenas and seeds as
``python -m train.ma_compare``). Writes ``DIR/checkpoint``, ``DIR/config.json``, ``DIR/metadata.json``
(agent- and env-steps, wall-clock, throughput, evaluation).

Needs the ``rllib`` extra in its own venv: ``ray[rllib]`` pins an exact gymnasium (README).
Differences from the SB3 path, stated: RLlib's default MLP reads raw observations (no running
normalisation); the residual starts at exactly 0 (the policy head's mean outputs zeroed, its
log-std outputs at ``log_std_init``), as the SB3 path's ``residual_init``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
EVAL_SEED = 1_000_000_000  # evaluation arenas (as train.compare): disjoint from training seeds
RESUMABLE = ("iterations", "eval_episodes")  # what --resume may change: the run's length and its evaluation


@dataclass
class RLlibConfig:
    """One RLlib training run (TOML keys; ``--set key=value`` overrides)."""

    env_kwargs: dict = field(default_factory=lambda: {"task": "close_quarters", "action_type": "residual_acceleration"})
    """arguments of splitflyer_v0.parallel_env (a benchmark task and the action type)"""
    seed: int = 0
    """training seed (RLlib's debugging seed)"""
    iterations: int = 50
    """training iterations (each: train_batch_size env-steps sampled, then num_epochs of SGD)"""
    train_batch_size: int = 4000
    """env-steps (arena steps: 2 K agent-steps each) per iteration (RLlib train_batch_size_per_learner)"""
    minibatch_size: int = 1000
    """SGD minibatch, env-steps"""
    num_epochs: int = 5
    """SGD passes per iteration"""
    lr: float = 3e-4
    """Adam learning rate"""
    gamma: float = 0.99
    """discount (100 Hz control: a 1-s horizon)"""
    lambda_: float = 0.95
    """GAE lambda"""
    clip_param: float = 0.2
    """PPO clip range"""
    net_arch: list = field(default_factory=lambda: [64, 64])
    """hidden layers of the policy and (separate) value networks"""
    log_std_init: float = -2.0
    """initial log standard deviation of the Gaussian policy (the residual starts small, at mean 0)"""
    num_env_runners: int = 1
    """RLlib env-runner actors (0: sample in the driver)"""
    num_envs_per_env_runner: int = 1
    """envs per env runner"""
    checkpoint_every: int = 10
    """iterations between checkpoints"""
    eval_episodes: int = 50
    """evaluation arenas after training (0: none)"""


def load(path: str | None, overrides: list[str] = ()) -> RLlibConfig:
    """The config of TOML file ``path`` (None: defaults) with ``KEY=VALUE`` overrides (``env_kwargs.x``
    too); the SB3 configs' parsing rules (:mod:`train.config`), clear errors."""
    from .config import _check_type, parse_value, read_toml

    data = read_toml(path)
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"--set expects key=value, got {item!r}")
        key, text = (x.strip() for x in item.split("=", 1))
        if key.startswith("env_kwargs."):
            data.setdefault("env_kwargs", {})[key.split(".", 1)[1]] = parse_value(text)
        else:
            data[key] = parse_value(text)
    cfg = RLlibConfig()
    names = [f.name for f in dataclasses.fields(RLlibConfig)]
    for key, value in data.items():
        if key not in names:
            raise ValueError(f"unknown config key {key!r}; valid keys: {', '.join(names)}")
        setattr(cfg, key, _check_type(key, value, getattr(cfg, key)))
    for key in ("iterations", "train_batch_size", "minibatch_size", "num_epochs", "checkpoint_every",
                "num_envs_per_env_runner"):
        if getattr(cfg, key) < 1:
            raise ValueError(f"config key {key!r} must be at least 1, got {getattr(cfg, key)!r}")
    if cfg.num_env_runners < 0:
        raise ValueError(f"config key 'num_env_runners' must be at least 0, got {cfg.num_env_runners!r}")
    if cfg.minibatch_size > cfg.train_batch_size:
        raise ValueError(f"minibatch_size={cfg.minibatch_size} is larger than train_batch_size={cfg.train_batch_size}")
    if "task" not in cfg.env_kwargs:
        raise ValueError("env_kwargs.task must name a benchmark task (splitflyer_env.multiagent.tasks.TASK_NAMES)")
    return cfg


def build(cfg: RLlibConfig):
    """The RLlib PPO algorithm of ``cfg`` (Ray must be initialised)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from splitflyer_env.multiagent.rllib import ENV_NAME, POLICY_ID, register

    register()
    model = DefaultModelConfig(fcnet_hiddens=list(cfg.net_arch), fcnet_activation="tanh", vf_share_layers=False)
    config = (
        PPOConfig()
        .environment(ENV_NAME, env_config=dict(cfg.env_kwargs))
        .multi_agent(policies={POLICY_ID}, policy_mapping_fn=lambda agent_id, *args, **kwargs: POLICY_ID)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={POLICY_ID: RLModuleSpec(model_config=model)}))
        .env_runners(num_env_runners=cfg.num_env_runners, num_envs_per_env_runner=cfg.num_envs_per_env_runner)
        .training(lr=cfg.lr, gamma=cfg.gamma, lambda_=cfg.lambda_, clip_param=cfg.clip_param,
                  train_batch_size_per_learner=cfg.train_batch_size, minibatch_size=cfg.minibatch_size,
                  num_epochs=cfg.num_epochs)
        .debugging(seed=cfg.seed)
    )
    return config.build_algo()


def residual_init(algo, log_std_init: float) -> None:
    """Start the residual at exactly 0: the policy head's last layer outputs mean 0 and log-std
    ``log_std_init`` for every input (weights 0), on the learner, then synced to the env runners."""
    import torch

    from splitflyer_env.multiagent.rllib import POLICY_ID

    def zero(learner):
        module = learner.module[POLICY_ID]
        last = [m for m in module.pi.modules() if isinstance(m, torch.nn.Linear)][-1]
        n = last.out_features // 2
        with torch.no_grad():
            last.weight.zero_()
            last.bias[:n] = 0.0
            last.bias[n:] = log_std_init

    algo.learner_group.foreach_learner(zero)
    algo.env_runner_group.sync_weights(from_worker_or_learner_group=algo.learner_group, inference_only=True)


def _steps(result: dict) -> tuple[int, int]:
    """(agent-steps, env-steps) sampled so far, from an RLlib result dict."""
    runners = result.get("env_runners", {})
    agents = runners.get("num_agent_steps_sampled_lifetime", {})
    return int(sum(agents.values()) if isinstance(agents, dict) else agents), int(runners.get("num_env_steps_sampled_lifetime", 0))


def train(cfg: RLlibConfig, run: Path, address: str | None = None, resume: bool = False,
          argv: list[str] | None = None) -> dict:
    """Train (see the module docstring); returns the metadata written to ``run/metadata.json``."""
    import ray

    from .common import _write_json, check_resume, hardware

    run = Path(run)
    ckpt = run / "checkpoint"
    if run.exists() and (run / "metadata.json").exists() and not resume:
        raise ValueError(f"{str(run)!r} holds a finished run; pass --resume or another --run-dir (nothing overwritten)")
    if resume and (run / "config.json").is_file():
        check_resume(run, cfg, RESUMABLE)  # a resumed run continues the same run: only its length may change
    run.mkdir(parents=True, exist_ok=True)
    _write_json(run / "config.json", dataclasses.asdict(cfg))
    pythonpath = os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    if address is None:
        ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False,
                 runtime_env={"env_vars": {"PYTHONPATH": pythonpath}})
    else:
        ray.init(address=address, runtime_env={"working_dir": str(REPO), "excludes": [
            ".git", ".venv*", "runs", "train/models", "**/__pycache__"]})
    try:
        algo = build(cfg)
        done = 0
        state_path = run / "progress.json"
        if resume and ckpt.is_dir():
            algo.restore_from_path(str(ckpt.resolve()))
            done = json.loads(state_path.read_text())["iterations"] if state_path.exists() else 0
        else:
            residual_init(algo, cfg.log_std_init)
        t0 = time.time()
        result = {}
        for it in range(done, cfg.iterations):
            result = algo.train()
            if (it + 1) % cfg.checkpoint_every == 0 or it + 1 == cfg.iterations:
                algo.save_to_path(str(ckpt.resolve()))
                _write_json(state_path, {"iterations": it + 1})
        wall = time.time() - t0
        agent_steps, env_steps = _steps(result)
        algo.stop()
    finally:
        ray.shutdown()
    meta = {"iterations": cfg.iterations, "agent_steps": agent_steps, "env_steps": env_steps,
            "wall_clock_s": wall, "agent_steps_per_s": agent_steps / wall if wall > 0 and not done else None,
            "resumed_from_iteration": done, "hardware": hardware(), "address": address,
            "command": " ".join(argv or [])}
    _write_json(run / "metadata.json", meta)  # the training's record first: an evaluation failure loses nothing
    if cfg.eval_episodes > 0:
        meta.update(evaluations(run, cfg))
        _write_json(run / "metadata.json", meta)
    return meta


def evaluations(run: Path, cfg: RLlibConfig) -> dict:
    """The run's evaluation on its task's training conditions and held-out condition (metadata keys)."""
    return {"evaluation": evaluate(run, cfg), "evaluation_heldout": evaluate(run, cfg, heldout=True)}


def evaluate(run: Path, cfg: RLlibConfig, episodes: int | None = None, seed: int = EVAL_SEED,
             heldout: bool = False) -> dict:
    """The run's checkpoint on its task (:func:`splitflyer_env.multiagent.tasks.evaluate_task`; per-arena
    results kept, so that ``python -m train.ma_compare`` reads them in a venv without RLlib)."""
    from splitflyer_env.multiagent.rllib import RLlibPolicy
    from splitflyer_env.multiagent.tasks import evaluate_task

    kw = dict(cfg.env_kwargs)
    task = kw.pop("task")
    res = evaluate_task(task, RLlibPolicy(Path(run) / "checkpoint"), episodes or cfg.eval_episodes, seed, heldout, **kw)
    keep = ("task", "heldout", "episodes", "seed", "success_rate", "failure_reasons", "success", "h_rms",
            "settle_time", "min_separation", "dock_time")
    return {k: (res[k].tolist() if isinstance(res[k], np.ndarray) else res[k]) for k in keep}


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(prog="python -m train.rllib", description=__doc__.split("\n\n")[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", help="TOML config (train/configs/*_rllib_ppo.toml)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--address", help="an existing Ray cluster (default: start Ray on this machine)")
    ap.add_argument("--run-dir", help="output directory (default runs/<config name>/seed_<seed>)")
    ap.add_argument("--resume", action="store_true", help="continue the run in --run-dir from its last checkpoint")
    ap.add_argument("--evaluate-only", action="store_true",
                    help="evaluate the finished run in --run-dir again (its metadata's evaluation keys), no training")
    args = ap.parse_args(argv)
    try:
        cfg = load(args.config, args.overrides)
        name = Path(args.config).stem if args.config else "rllib_ppo"
        run = Path(args.run_dir) if args.run_dir else REPO / "runs" / name / f"seed_{cfg.seed}"
        if args.evaluate_only:
            if not (run / "metadata.json").is_file():
                raise ValueError(f"--evaluate-only: {str(run)!r} holds no finished run (no metadata.json)")
            meta = json.loads((run / "metadata.json").read_text())
            meta.update(evaluations(run, cfg))
            from .common import _write_json

            _write_json(run / "metadata.json", meta)
        else:
            meta = train(cfg, run, args.address, args.resume, ["python -m train.rllib", *(argv or sys.argv[1:])])
    except ValueError as err:
        ap.exit(2, f"error: {err}\n")
    rate = meta.get("agent_steps_per_s")
    print(f"{meta['iterations']} iterations, {meta['agent_steps']} agent-steps in {meta['wall_clock_s']:.0f} s"
          + (f" ({rate:.0f} agent-steps/s)" if rate else "") + f"; checkpoint {run / 'checkpoint'}")
    if "evaluation" in meta:
        ev = meta["evaluation"]
        print(f"evaluation: {ev['task']}, {ev['episodes']} arenas: success {100 * ev['success_rate']:.0f} %")
    return run


if __name__ == "__main__":
    main()
