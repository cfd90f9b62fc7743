"""``python -m train.tune_baseline --config train/configs/bicopter_residual_ppo.toml [--out DIR]``

The **best-tuned baseline**: the built-in controller's gains tuned by Optuna (TPE) on the RL
config's training conditions (its env and ``env_kwargs``, e.g. random trajectories with domain
randomisation, flown with residual action 0), with a compute budget equal to the RL budget: trials
run until the env-steps they flew reach ``--budget-steps`` (default: the config's
``total_timesteps``). A residual that beats only a deliberately detuned controller proves nothing
(the quadcopter's gains are detuned on purpose to match the paper); this row says what the
controller can do when tuned as hard as the policy is trained.

Tuned: the calibrated and chosen gains of :class:`~splitflyer_env.controllers.bicopter.BicopterGains`
/ :class:`~splitflyer_env.controllers.quad.QuadGains` (log-uniform in [1/4, 4] x their value);
fixed: the paper's constants (``xi_d_max``, ``torque_deadzone``, ``k_tau_d = 0``) and the thrust and
tilt limits. Objective (lower is better): mean horizontal RMS error (m) + 1 m per failed episode,
over the same ``--episodes`` tuning episodes for every trial (seeds from 500 000 000: disjoint from
training and evaluation seeds). The calibrated gains are the first trial, so the result is never
worse than them on the tuning episodes.

On ``splitflyer_v0`` (a multi-agent benchmark config: ``env_kwargs.task``) the tuned law is the
split modules' ``BicopterGains`` (both boards run it; the docked quadcopter law stays calibrated),
each trial flies the task's arenas (:func:`splitflyer_env.multiagent.tasks.evaluate_task`), the
h-RMS is the mean over modules after the split, and the budget counts agent-steps, as the
multi-agent RL budget does; default output ``train/models/multiagent_<task>_tuned_baseline``.

Writes ``DIR/gains.json`` (best gains, calibrated gains, objective values, trials, env-steps,
wall-clock, versions) and ``DIR/trials.csv``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from .common import REPO, _git_commit, _write_json, versions
from .config import MULTIAGENT_ENV_ID, load

TUNE_SEED = 500_000_000
BICOPTER_TUNED = ("kp_xy", "kd_xy", "ki_xy", "kp_z", "kd_z", "ki_z", "k_tau_p", "xi_filter_hz")
QUAD_TUNED = ("kp_xy", "kd_xy", "ki_xy", "kp_z", "kd_z", "ki_z", "k_R_xy", "k_w_xy", "k_R_z", "k_w_z")
FAILURE_PENALTY = 1.0  # m of objective per failed episode


def gains_class(env_id: str):
    # the multi-agent env (splitflyer_v0): the split modules' bicopter law, what its tasks fly after the split
    if "Quadcopter" in env_id:
        from splitflyer_env.controllers.quad import QuadGains

        return QuadGains, QUAD_TUNED
    from splitflyer_env.controllers.bicopter import BicopterGains

    return BicopterGains, BICOPTER_TUNED


def make_gains(env_id: str, values: dict):
    cls, _ = gains_class(env_id)
    return cls(**values)


def objective_value(res: dict) -> float:
    return float(np.mean(res["h_rms"]) + FAILURE_PENALTY * np.mean(1.0 - res["success"]))


def _rollout(env_id: str, env_kwargs: dict, episodes: int) -> dict:
    """The baseline (residual 0) on the tuning episodes: per-episode ``h_rms``, ``success``, ``steps``
    (multi-agent: a benchmark task's arenas by :func:`splitflyer_env.multiagent.tasks.evaluate_task`,
    h-RMS the mean over the modules, steps the agent-steps, as the RL budget counts them)."""
    if env_id == MULTIAGENT_ENV_ID:
        from splitflyer_env.multiagent.tasks import evaluate_task

        kw = dict(env_kwargs)
        task = kw.pop("task", None)
        if task is None:
            raise ValueError("tuning the multi-agent baseline needs env_kwargs.task (a benchmark task)")
        res = evaluate_task(task, None, episodes, TUNE_SEED, **kw)
        fin = np.isfinite(res["h_rms"])  # a module that ended before SETTLE_DELAY after the split has none
        h = np.where(fin.any(axis=1), np.where(fin, res["h_rms"], 0.0).sum(axis=1) / np.maximum(fin.sum(axis=1), 1),
                     FAILURE_PENALTY)
        return {"h_rms": h, "success": res["success"].astype(float),
                "steps": np.array([res["agent_steps"]])}
    from splitflyer_env.experiments.rl import rollout

    return rollout(env_id, env_kwargs, [None], episodes, TUNE_SEED)


def tune(env_id: str, env_kwargs: dict, budget_steps: int, episodes: int = 32, seed: int = 0,
         min_trials: int = 2) -> dict:
    """Tune the baseline's gains (see the module docstring); returns the result dict."""
    import optuna

    if env_kwargs.get("action_type") not in ("residual", "residual_acceleration"):
        env_kwargs = {**env_kwargs, "action_type": "residual"}  # residual 0 is the baseline
    cls, names = gains_class(env_id)
    calibrated = dataclasses.asdict(cls())
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(seed=seed))
    study.enqueue_trial({k: calibrated[k] for k in names})
    used = {"steps": 0}
    t0 = time.time()

    def objective(trial) -> float:
        g = dict(calibrated)
        for k in names:
            v = calibrated[k]
            g[k] = trial.suggest_float(k, v / 4, v * 4, log=True) if v > 0 else 0.0
        res = _rollout(env_id, {**env_kwargs, "baseline_gains": cls(**g)}, episodes)
        used["steps"] += int(res["steps"].sum())
        trial.set_user_attr("env_steps", int(res["steps"].sum()))
        trial.set_user_attr("h_rms", float(np.mean(res["h_rms"])))
        trial.set_user_attr("success", float(np.mean(res["success"])))
        return objective_value(res)

    def stop(study_, trial) -> None:
        if used["steps"] >= budget_steps and len(study_.trials) >= min_trials:
            study_.stop()

    study.optimize(objective, n_trials=None if budget_steps > 0 else min_trials, callbacks=[stop])
    best = dict(calibrated)
    best.update(study.best_params)
    first = study.trials[0]
    return {
        "env_id": env_id, "env_kwargs": {k: v for k, v in env_kwargs.items() if k != "baseline_gains"},
        "gains": best, "calibrated_gains": calibrated, "tuned_keys": list(names),
        "objective": f"mean h_rms (m) + {FAILURE_PENALTY:g} m per failed episode",
        "best_value": float(study.best_value), "calibrated_value": float(first.value),
        "trials": len(study.trials), "episodes_per_trial": episodes, "tune_seed": TUNE_SEED,
        "env_steps": used["steps"], "budget_steps": budget_steps, "wall_clock_s": time.time() - t0,
        "trial_table": [{"number": t.number, "value": t.value, **t.params, **t.user_attrs} for t in study.trials],
    }


def save(result: dict, out: Path, argv: list[str]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    table = result.pop("trial_table")
    result.update({"versions": versions(), "git": _git_commit(), "command": " ".join(argv)})
    _write_json(out / "gains.json", result)
    keys = sorted({k for row in table for k in row})
    lines = [",".join(keys)] + [",".join("" if row.get(k) is None else str(row.get(k)) for k in keys) for row in table]
    (out / "trials.csv").write_text("\n".join(lines) + "\n")


def load_gains(path: str | Path):
    """The tuned gains object (``BicopterGains`` / ``QuadGains``) of a ``gains.json``; clear errors."""
    path = Path(path)
    if path.is_dir():
        path = path / "gains.json"
    if not path.is_file():
        raise ValueError(f"tuned-baseline file {str(path)!r} does not exist (run python -m train.tune_baseline)")
    try:
        data = json.loads(path.read_text())
        return make_gains(data["env_id"], data["gains"]), data
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise ValueError(f"tuned-baseline file {str(path)!r} is corrupt: {err!r}") from None


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(prog="python -m train.tune_baseline", description=__doc__.split("\n\n")[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, help="the RL config whose conditions and budget to match")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--budget-steps", type=int, help="env-steps to spend (default: the config's total_timesteps)")
    ap.add_argument("--episodes", type=int, default=32, help="tuning episodes per trial (default 32)")
    ap.add_argument("--seed", type=int, default=0, help="sampler seed")
    ap.add_argument("--out", help="output dir (default train/models/<vehicle>_tuned_baseline)")
    ap.add_argument("--numba-threads", type=int, default=1,
                    help="threads of the env's parallel kernels (default 1: one process per core, README Training)")
    args = ap.parse_args(argv)
    try:
        cfg = load(args.config, args.overrides)
        if cfg.multiagent:
            task = cfg.env_kwargs.get("task")
            if task is None:
                raise ValueError("tune_baseline tunes the multi-agent baseline on a benchmark task: the config's "
                                 "env_kwargs.task")
            name = f"multiagent_{task}_tuned_baseline"
        else:
            name = f"{'quadcopter' if 'Quadcopter' in cfg.env_id else 'bicopter'}_tuned_baseline"
        out = Path(args.out) if args.out else REPO / "train" / "models" / name
        if (out / "gains.json").exists():
            raise ValueError(f"{str(out / 'gains.json')!r} exists; remove it or pass another --out (nothing overwritten)")
        budget = cfg.total_timesteps if args.budget_steps is None else args.budget_steps
        import numba

        numba.set_num_threads(min(args.numba_threads, numba.config.NUMBA_NUM_THREADS))
        res = tune(cfg.env_id, cfg.env_kwargs, budget, args.episodes, args.seed)
    except ValueError as err:
        ap.exit(2, f"error: {err}\n")
    save(res, out, ["python -m train.tune_baseline", *(argv if argv is not None else sys.argv[1:])])
    print(f"{res['trials']} trials, {res['env_steps']} env-steps, {res['wall_clock_s']:.0f} s: objective "
          f"{res['calibrated_value']:.4f} (calibrated) -> {res['best_value']:.4f} (tuned); {out / 'gains.json'}")
    return out


if __name__ == "__main__":
    main()

