"""``python -m train.compare [--models train/models] [--out train/reports]`` (``--quick``: CI smoke run)

The honest comparison: every row flown through the same env on the same evaluation episodes and
measured by the same code (:func:`splitflyer_env.experiments.rl.rollout`: true state and motor
thrusts, never env returns), written to ``train/reports/README.md`` with its figures.

Rows per vehicle: the **paper-calibrated baseline** (residual action 0); the **best-tuned
baseline** (gains from ``python -m train.tune_baseline``, same env-step budget as the RL rows);
**residual PPO (acceleration)** (``action_type="residual_acceleration"``: the residual enters the
baseline's position loop as feed-forward acceleration); **residual PPO (torque)** and **residual
SAC (torque)** (``action_type="residual"``: added to the baseline's thrust and torque command);
**from scratch** (PPO, ``action_type="thrust_torque"``). The
learned rows load committed runs ``<models>/<config name>/seed_<k>/`` (``python -m train.sweep``
writes them), so this command re-evaluates without retraining. Conditions: :data:`CONDITIONS`
(the paper's flights, domain randomisation, held-out shapes and disturbances). Statistics: for each
row the scores form a (training seeds x evaluation episodes) matrix; IQM (rates: mean) with 95 %
stratified-bootstrap intervals (rliable: runs resampled within each episode) and the probability
of improvement in horizontal RMS over the calibrated baseline; per-seed numbers in
``results.csv`` and the per-seed table. The multi-agent section: mid-air split success rate of
the shared residual policy against the baseline's, on the same seeds.

``--quick`` trains tiny models (tiny budgets, 2 seeds) into a temporary directory, tunes the
baseline for 2 trials, evaluates on short episodes and writes a report with every column (into
``--out``, default a temporary directory): it checks the pipeline, its numbers mean nothing.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from splitflyer_env.bench import cpu_model

from .common import REPO, TrainedPolicy, _git_commit
from .config import load

EVAL_SEED = 1_000_000_000  # evaluation episode j: seed EVAL_SEED + j, for every row (training seeds are < 10**6)
HELD_OUT_DISTURBANCE = {"wind_speed": (0.5, 1.0), "gust_std": (0.3, 0.5), "mocap_latency": (0.03, 0.05)}

# the paper report's conditions (the baseline report's model and its calibrated lab air-flow force,
# splitflyer_env.disturbance), under every condition below and in the training configs
PAPER_CONDITIONS = {"physics": "report", "disturbance": "lab"}
# name -> (env kwargs, held out?, what). Training: random trajectories with domain randomisation.
_COMMON = {
    "training conditions (random trajectories, DR)": (
        {"task": "track", "trajectory": "random", "domain_randomization": True}, False,
        "the training distribution, on evaluation seeds"),
    "held-out shape: figure-8 loop, DR": (
        {"task": "track", "trajectory": "figure8_loop", "domain_randomization": True}, True,
        "a lemniscate 0.8 x 0.4 m: a closed, phase-locked shape the sum-of-sinusoids training references never are"),
    "held-out shape: fast wide circle, DR": (
        {"task": "track", "trajectory": "circle_loop", "trajectory_kwargs": {"radius": 0.9, "rate": 0.8},
         "domain_randomization": True}, True,
        "r = 0.9 m at 0.8 rad/s (0.72 m/s, 0.58 m/s^2), a loop wider than any training reference's axis amplitude"),
    "held-out disturbances: strong wind, gusts, latency": (
        {"task": "track", "trajectory": "random", "domain_randomization": {**HELD_OUT_DISTURBANCE}}, True,
        "wind 0.5-1.0 m/s, gusts 0.3-0.5 m/s, mocap latency 30-50 ms: beyond the training ranges (0-0.5, 0-0.3, 0-30 ms)"),
}
CONDITIONS = {
    "bicopter": {
        "paper circle": ({"task": "track", "trajectory": "circle"}, False,
                         "the paper's bicopter flight: launch platform, take-off, circle, landing (25 s), nominal module"),
        "paper circle, DR": ({"task": "track", "trajectory": "circle", "domain_randomization": True}, False,
                             "the same flight under domain randomisation (the headline condition)"),
        "hand throw": ({"task": "hover", "start": "hand_throw"}, False,
                       "released spinning at ~26 rad/s with tilt and velocity, recover to a hover (10 s)"),
        **_COMMON,
    },
    "quadcopter": {
        "paper ellipse": ({"task": "track", "trajectory": "ellipse"}, False,
                          "the paper's quadcopter flight: take-off, ellipse, landing (25 s), nominal parameters"),
        "paper ellipse, DR": ({"task": "track", "trajectory": "ellipse", "domain_randomization": True}, False,
                              "the same flight under domain randomisation"),
        "hand throw": ({"task": "hover", "start": "hand_throw"}, False, "thrown, recover to a hover (10 s)"),
        **_COMMON,
    },
}
# every condition again under physics="full" (PhysicsModel.full(): rotor inertia, rotor-speed drag,
# asymmetric motor lag, classical ground effect, ...): a model the "report"-trained rows never met
FULL_PHYSICS = " [physics=full]"


def _with_full_physics(conds: dict) -> dict:
    return {**conds, **{name + FULL_PHYSICS: ({**kw, "physics": "full"}, held,
                                              what + "; flown with `physics=\"full\"` (every effect of the simulator on)")
                        for name, (kw, held, what) in conds.items()}}


CONDITIONS = {vehicle: _with_full_physics(conds) for vehicle, conds in CONDITIONS.items()}


def is_full_physics(cond: str) -> bool:
    return cond.endswith(FULL_PHYSICS)


HEADLINE = {"bicopter": "paper circle, DR", "quadcopter": "paper ellipse, DR"}
HEADLINE_VEHICLE = "bicopter"  # its residual PPO rows get --headline-seeds (10) training seeds, the others --seeds (5)
ENV_IDS = {"bicopter": "SplitFlyer/Bicopter-v0", "quadcopter": "SplitFlyer/Quadcopter-v0"}
# condition keys: the learned row's own interface (action type, scales, rates) comes from its training config
CONDITION_KEYS = ("task", "trajectory", "trajectory_kwargs", "domain_randomization", "start", "episode_length",
                  "hover_position", "max_episode_steps", "physics", "disturbance")
RATE_METRICS = ("success", "crash")
COLUMNS = ("h_rms", "v_rms", "success", "crash", "effort", "torque_active", "spin_dev")
COLUMN_TITLES = {"h_rms": "h-RMS (m)", "v_rms": "v-RMS (m)", "success": "success", "crash": "crash",
                 "effort": "effort", "torque_active": "torque-active", "spin_dev": "spin dev (rad/s)"}


@dataclass
class Row:
    """One row of a vehicle's table."""

    name: str
    kind: str  # "baseline", "tuned", "learned"
    config: str = ""  # config name (learned rows: runs in <models>/<config>/seed_*)
    policies: list = field(default_factory=list)
    runs: list = field(default_factory=list)
    env_kwargs: dict = field(default_factory=dict)
    train_steps: list = field(default_factory=list)
    train_wall: list = field(default_factory=list)
    note: str = ""


# the two residual interfaces (the env's action types): on the position loop's acceleration (the
# paper's attitude law stays in the loop) and on its (thrust, torque) command
RESIDUAL_ROWS = ("residual PPO (acceleration)", "residual PPO (torque)")
# issue 18: the acceleration residual on the tuned baseline, trained over the deployment distribution
# inside the geofence, flown inside the whole safety envelope (tube + geofence), as trained (geofence
# only) and with the safety layer off: the same policies, three rows
SAFE_ROW = "safe residual PPO (on tuned, envelope)"
SAFE_GEOFENCE_ROW = "safe residual PPO, geofence only"
SAFE_OFF_ROW = "safe residual PPO, safety layer off"
BASELINE_ROWS = ("calibrated baseline", "best-tuned baseline")
HEADLINE_SEED_ROWS = (*RESIDUAL_ROWS, SAFE_ROW, SAFE_GEOFENCE_ROW, SAFE_OFF_ROW)  # bicopter: --headline-seeds seeds
ROW_COLORS = {"residual PPO (acceleration)": "tab:blue", "residual PPO (torque)": "tab:purple",
              "residual SAC (torque)": "tab:orange", "from scratch (PPO)": "tab:green", SAFE_ROW: "tab:red",
              SAFE_GEOFENCE_ROW: "tab:brown", SAFE_OFF_ROW: "tab:pink"}


def _row_specs(vehicle: str) -> list[tuple[str, str, str, dict]]:
    """(row, kind, config, env arguments over the trained interface) of ``vehicle``'s table."""
    return [("calibrated baseline", "baseline", "", {}), ("best-tuned baseline", "tuned", f"{vehicle}_tuned_baseline", {}),
            (SAFE_ROW, "learned", f"{vehicle}_safe_residual_ppo", {"safety": "envelope"}),
            (SAFE_GEOFENCE_ROW, "learned", f"{vehicle}_safe_residual_ppo", {}),
            (SAFE_OFF_ROW, "learned", f"{vehicle}_safe_residual_ppo", {"safety": None}),
            ("residual PPO (acceleration)", "learned", f"{vehicle}_residual_acceleration_ppo", {}),
            ("residual PPO (torque)", "learned", f"{vehicle}_residual_ppo", {}),
            ("residual SAC (torque)", "learned", f"{vehicle}_residual_sac", {}),
            ("from scratch (PPO)", "learned", f"{vehicle}_scratch_ppo", {})]


def _seed_dirs(models: Path, config: str, seeds: int) -> list[Path]:
    d = models / config
    found = sorted((p for p in d.glob("seed_*") if (p / "model.zip").exists()), key=lambda p: int(p.name[5:]))
    if not found:
        raise ValueError(f"no trained runs in {str(d)!r} (train them: python -m train.sweep --configs "
                         f"train/configs/{config}.toml --seeds 0-{seeds - 1})")
    if len(found) < seeds:
        raise ValueError(f"{str(d)!r} holds {len(found)} trained seeds, the report needs {seeds} "
                         f"(python -m train.sweep --configs train/configs/{config}.toml --seeds 0-{seeds - 1})")
    return found[:seeds]


def build_rows(vehicle: str, models: Path, seeds: int, headline_seeds: int) -> list[Row]:
    from .common import env_kwargs
    from .tune_baseline import load_gains

    rows = []
    loaded: dict[Path, TrainedPolicy] = {}  # rows flying the same runs (the safe rows) share them
    for name, kind, config, override in _row_specs(vehicle):
        row = Row(name, kind, config, env_kwargs={"action_type": "residual"})
        if kind == "baseline":
            row.policies = [None]
            row.note = "residual action 0: the built-in controller with the paper-calibrated gains"
        elif kind == "tuned":
            gains, data = load_gains(models / config)
            row.policies = [None]
            row.env_kwargs["baseline_gains"] = gains
            row.train_steps, row.train_wall = [data["env_steps"]], [data["wall_clock_s"]]
            row.note = (f"Optuna, {data['trials']} trials, {data['env_steps']} env-steps; objective "
                        f"{data['calibrated_value']:.4f} -> {data['best_value']:.4f} on its tuning episodes")
        else:
            n = headline_seeds if (name in HEADLINE_SEED_ROWS and vehicle == HEADLINE_VEHICLE) else seeds
            for d in _seed_dirs(models, config, n):
                if d not in loaded:
                    loaded[d] = TrainedPolicy(d)
                pol = loaded[d]
                row.policies.append(pol)
                row.runs.append(d)
                row.train_steps.append(pol.metadata.get("num_timesteps", 0))
                row.train_wall.append(pol.metadata.get("wall_clock_s", float("nan")))
                iface = {k: v for k, v in env_kwargs(pol.config).items() if k not in CONDITION_KEYS}
                iface.update(override)
                if row.env_kwargs != {"action_type": "residual"} and row.env_kwargs != iface:
                    raise ValueError(f"the seeds of {config} were trained with different env interfaces")
                row.env_kwargs = iface
            if override:
                row.note = f"{config}, flown with " + ", ".join(f"{k}={v!r}" for k, v in override.items())
        rows.append(row)
    return rows


# --------------------------------------------------------------------------- statistics
def _aggregates(scores: np.ndarray) -> np.ndarray:
    """Per metric (last axis) of (runs, episodes, metrics) scores: the IQM (scipy's trim_mean(0.25) of
    all scores, as rliable's ``aggregate_iqm``), or the mean for the rate metrics."""
    a = np.sort(scores.reshape(-1, scores.shape[-1]), axis=0)
    n = a.shape[0]
    k = int(0.25 * n)
    out = a[k:n - k].mean(axis=0)
    rates = [COLUMNS.index(c) for c in RATE_METRICS]
    out[rates] = a[:, rates].mean(axis=0)
    return out


def intervals(res: dict, reps: int) -> dict[str, tuple[float, float, float]]:
    """``{metric: (point, low, high)}``: IQM (rates: mean) and its 95 % stratified-bootstrap interval
    (rliable: runs resampled within each evaluation episode) of a row's (runs, episodes) scores."""
    from rliable import library as rly

    scores = np.stack([res[c] for c in COLUMNS], axis=-1)
    np.random.seed(0)  # rliable's bootstrap draws from the global numpy RNG
    point, ci = rly.get_interval_estimates({"x": scores}, _aggregates, reps=reps)
    return {c: (float(point["x"][i]), float(ci["x"][0, i]), float(ci["x"][1, i])) for i, c in enumerate(COLUMNS)}


def _poi(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """rliable's probability of improvement P(X > Y) (+ ties / 2), per task averaged, for a leading
    batch axis: x (..., nx, T), y (..., ny, T)."""
    d = x[..., :, None, :] - y[..., None, :, :]
    return ((d > 0).mean(axis=(-3, -2)) + 0.5 * (d == 0).mean(axis=(-3, -2))).mean(axis=-1)


def prob_improvement(x: np.ndarray, y: np.ndarray, reps: int) -> tuple[float, float, float]:
    """P(a run of x has a lower h-RMS than a run of y on the same episode) with a 95 % interval.

    The point estimate is rliable's ``metrics.probability_of_improvement`` (Mann-Whitney per episode,
    averaged); the interval resamples the runs of x and of y independently within each episode
    (rliable's stratified independent bootstrap, vectorised here: rliable's own takes ~100 s per
    pair of 10 x 20 scores on 2 cores)."""
    from rliable import metrics

    point = float(metrics.probability_of_improvement(-x, -y))
    rng = np.random.RandomState(0)
    (nx, T), ny = x.shape, y.shape[0]
    ix = rng.randint(0, nx, size=(reps, nx, T))
    iy = rng.randint(0, ny, size=(reps, ny, T))
    xs = np.take_along_axis(np.broadcast_to(-x, (reps, nx, T)), ix, axis=1)
    ys = np.take_along_axis(np.broadcast_to(-y, (reps, ny, T)), iy, axis=1)
    boot = _poi(xs, ys)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return point, float(lo), float(hi)


# --------------------------------------------------------------------------- evaluation
def evaluate(vehicle: str, rows: list[Row], episodes: int, overrides: dict, record: int = 0) -> dict:
    """``{condition: {row name: rollout result}}`` for every condition of ``vehicle``."""
    from splitflyer_env.experiments.rl import rollout

    out = {}
    for cond, (kwargs, _, _) in CONDITIONS[vehicle].items():
        out[cond] = {}
        for row in rows:
            env_kwargs = {**row.env_kwargs, **PAPER_CONDITIONS, **kwargs, **overrides}
            out[cond][row.name] = rollout(ENV_IDS[vehicle], env_kwargs, row.policies, episodes, EVAL_SEED,
                                          record=record if cond == HEADLINE[vehicle] else None)
    return out


def evaluate_multiagent(models: Path, seeds: int, episodes: int, overrides: dict) -> dict | None:
    from splitflyer_env.experiments.rl import midair_success

    config = "multiagent_residual_ppo"
    d = models / config
    if not d.exists():
        return None
    dirs = _seed_dirs(models, config, seeds)
    kwargs = {"domain_randomization": True, **overrides}
    base = midair_success(None, episodes, EVAL_SEED, **kwargs)
    learned = []
    for run in dirs:
        pol = TrainedPolicy(run)
        iface = {k: v for k, v in pol.config.env_kwargs.items() if k not in (*CONDITION_KEYS, "split")}
        res = midair_success(pol, episodes, EVAL_SEED, **{**iface, **kwargs})
        learned.append({"seed": run.name, **res, "train_steps": pol.metadata.get("num_timesteps", 0),
                        "train_wall": pol.metadata.get("wall_clock_s", float("nan"))})
    return {"baseline": base, "learned": learned, "episodes": episodes}


TRANSFER_CONFIG = "bicopter_residual_acceleration_ppo"  # the committed Bicopter-v0 policy flown on the split modules
TRANSFER_ROWS = (  # (row, mirror the CCW module, handover)
    ("Bicopter-v0 residual PPO (acceleration), as is", False, "split"),
    ("... CCW module through the mirror", True, "split"),
    ("... mirror, handover at spin detection", True, "spin"),
)


def _trim_mean(x: np.ndarray, axis=None) -> np.ndarray:
    """IQM (25 % trimmed mean) of the finite entries along ``axis`` (None: all)."""
    from scipy.stats import trim_mean

    if axis is None:
        f = x[np.isfinite(x)]
        return np.array(trim_mean(f, 0.25) if f.size else np.nan)
    return np.array([_trim_mean(np.take(x, i, axis=axis)) for i in range(x.shape[axis])])


def transfer_intervals(success: np.ndarray, h: np.ndarray, reps: int) -> dict:
    """Point estimates and 95 % stratified-bootstrap intervals (runs resampled within each arena, as
    rliable's; numpy seeded) of a row's (runs, arenas) success (mean) and (runs, arenas, 2) per-module
    h-RMS (IQM of the finite entries: a module that ended in its split step has none)."""
    rng = np.random.RandomState(0)
    n, T = success.shape
    idx = rng.randint(0, n, size=(reps, n, T))
    cols = np.arange(T)[None, None, :]
    boot_s = success[idx, cols].mean(axis=(1, 2))
    out = {"success": (float(success.mean()), *np.percentile(boot_s, [2.5, 97.5]))}
    for k, name in enumerate(("h_cw", "h_ccw")):
        hk = h[..., k]
        if not np.isfinite(hk).any():  # no module flew after a split
            out[name] = (np.nan, np.nan, np.nan)
            continue
        boot = [float(_trim_mean(hk[idx[b], cols[0]])) for b in range(reps)]
        out[name] = (float(_trim_mean(hk)), *np.nanpercentile(boot, [2.5, 97.5]))
    return out


def evaluate_transfer(models: Path, seeds: int, episodes: int, overrides: dict, reps: int) -> dict | None:
    """The committed Bicopter-v0 acceleration residual on both modules of ``splitflyer_v0`` after the
    mid-air split (:func:`splitflyer_env.experiments.transfer.fly_split_modules`), against the baseline,
    on the same seeded randomised arenas, under the paper report's conditions."""
    from splitflyer_env.experiments.transfer import fly_split_modules

    if not (models / TRANSFER_CONFIG).exists():
        return None
    dirs = _seed_dirs(models, TRANSFER_CONFIG, seeds)
    pols = [TrainedPolicy(d) for d in dirs]
    iface = {k: v for k, v in pols[0].config.env_kwargs.items() if k in ("action_type", "residual_scale")}
    kwargs = {**iface, **PAPER_CONDITIONS, "domain_randomization": True, **overrides}
    if "episode_length" in overrides:  # --quick's short episodes: release half-way, so a split is flown
        kwargs["split_time"] = 0.5 * overrides["episode_length"]
    rows = {}
    t0 = time.time()
    base = fly_split_modules(None, episodes, EVAL_SEED, **kwargs)
    rows["baseline (residual 0)"] = [base]
    for name, mirror, handover in TRANSFER_ROWS:
        rows[name] = [fly_split_modules(p, episodes, EVAL_SEED, mirror=mirror, handover=handover, **kwargs) for p in pols]
    est = {}
    for name, runs in rows.items():
        success = np.stack([r["success"] for r in runs])
        h = np.stack([r["h_rms"] for r in runs])
        fails: dict[str, int] = {}
        for r in runs:
            for k, v in r["failure_reasons"].items():
                fails[k] = fails.get(k, 0) + v
        est[name] = {**transfer_intervals(success, h, reps), "runs": len(runs), "failures": fails}
    print(f"transfer: {len(rows)} rows x {episodes} arenas in {time.time() - t0:.0f} s")
    return {"rows": est, "episodes": episodes, "seeds": [d.name for d in dirs], "kwargs": kwargs}


def transfer_section(tr: dict | None) -> str:
    if tr is None:
        return ""
    fmt = lambda v, pct=False: (f"{100 * v[0]:.0f} % [{100 * v[1]:.0f}, {100 * v[2]:.0f}]" if pct  # noqa: E731
                                else f"{v[0]:.3f} [{v[1]:.3f}, {v[2]:.3f}]")
    kw = ", ".join(f"{k}={v!r}" for k, v in tr["kwargs"].items())
    lines = ["### A Bicopter-v0 policy on the split modules", "",
             f"The committed `{TRANSFER_CONFIG}` policies (trained on `SplitFlyer/Bicopter-v0`, module CW, seeds "
             f"{', '.join(tr['seeds'])}) fly both modules of `splitflyer_v0` after the mid-air split, unchanged: each "
             "agent's observation starts with its module's `Bicopter-v0` observation "
             "(`splitflyer_env.experiments.transfer.fly_split_modules`; the baseline flies the docked robot, the policy "
             f"from the split on). {tr['episodes']} randomised arenas (seeds from {EVAL_SEED}), `{kw}`, release at 3 s, "
             "10-s episodes. Success: no agent terminated before the time limit; h-RMS: horizontal RMS error of the "
             "true position against the module's own reference from the split to the episode's end, IQM over "
             "(training seed x arena) with 95 % stratified-bootstrap intervals.", "",
             "| row | runs | success | h-RMS CW after the split (m) | h-RMS CCW after the split (m) | failures (all runs) |",
             "|---|---|---|---|---|---|"]
    for name, e in tr["rows"].items():
        lines.append(f"| {name} | {e['runs']} | {fmt(e['success'], True)} | {fmt(e['h_cw'])} | {fmt(e['h_ccw'])} | "
                     f"{e['failures'] or 'none'} |")
    lines += ["", "Reading it: *as is*, the CCW module spins the other way from the module the policy was trained on, "
              "and both modules start their bicopter flight from a non-spinning release (the boards fly the quadcopter "
              "law until the spin is detected, which `Bicopter-v0` never shows). *Through the mirror* the CCW module is "
              "exactly the CW module's mirror image (x -> -x; `tests/test_transfer.py` checks it bit for bit), so the "
              "policy sees what it was trained on; *handover at spin detection* leaves each module to the baseline "
              "until its observed spin passes the boards' 8.7 rad/s threshold, from the observation alone. Nothing "
              "here was trained on the multi-agent env; the handover rule (one choice, no parameter fitted: the boards' "
              "own threshold) was added after the first two rows were seen on these arenas, so they are not unseen by "
              "that choice.", ""]
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures
def _read_curves(run: Path) -> dict:
    cols = {"steps": "time/total_timesteps", "wall": "time/wall_clock_s", "reward": "rollout/ep_rew_mean",
            "rms": "rollout/ep_pos_rms"}
    data = {k: [] for k in cols}
    for part in sorted((run / "logs").glob("part_*/progress.csv")):
        with open(part) as fh:
            for rec in csv.DictReader(fh):
                for k, c in cols.items():
                    v = rec.get(c, "")
                    data[k].append(float(v) if v not in ("", None) else np.nan)
    return {k: np.array(v) for k, v in data.items()}


def learning_curves_figure(vehicle: str, rows: list[Row], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    drawn = set()
    for row in rows:
        if row.config in drawn:  # the same runs as another row's (the safe rows)
            continue
        drawn.add(row.config)
        for k, run in enumerate(row.runs):
            c = _read_curves(run)
            lab = row.name if k == 0 else None
            for i, (y, yl) in enumerate((("reward", "episode return"), ("rms", "episode RMS position error (m)"))):
                for j, (x, xl) in enumerate((("steps", "env-steps"), ("wall", "training wall-clock (s)"))):
                    ok = np.isfinite(c[y]) & np.isfinite(c[x])
                    ax[i, j].plot(c[x][ok], c[y][ok], color=ROW_COLORS.get(row.name, "k"), lw=0.8, alpha=0.7, label=lab)
                    ax[i, j].set(xlabel=xl, ylabel=yl)
    ax[0, 0].legend(fontsize=8)
    fig.suptitle(f"{vehicle}: learning curves (one line per training seed; training conditions)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def trajectory_figure(vehicle: str, results: dict, path: Path, dt: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cond = HEADLINE[vehicle]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ref_drawn = False
    for name, c in (("calibrated baseline", "k"), ("best-tuned baseline", "0.4"),
                    *((r, ROW_COLORS[r]) for r in (*RESIDUAL_ROWS, SAFE_ROW))):
        if name not in results[cond]:
            continue
        tr = results[cond][name].get("trace")
        if tr is None:
            continue
        alive = tr["alive"][0]
        p, r = tr["position"][0][alive], tr["reference"][0][alive]
        if not ref_drawn:
            ax[0].plot(r[:, 0], r[:, 1], color="0.6", ls="--", label="reference")
            ref_drawn = True
        ax[0].plot(p[:, 0], p[:, 1], color=c, lw=1, label=name + ("" if name.endswith("baseline") else ", seed 0"))
        t = np.arange(len(p)) * dt
        ax[1].plot(t, np.linalg.norm(p[:, :2] - r[:, :2], axis=1), color=c, lw=1, label=name)
    ax[0].set(xlabel="x (m)", ylabel="y (m)", title=f"{cond}: evaluation episode 0 (seed {EVAL_SEED})")
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[1].set(xlabel="t (s)", ylabel="horizontal error (m)", title="horizontal tracking error")
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# --------------------------------------------------------------------------- report
def _fmt(v: float, lo: float, hi: float, rate: bool) -> str:
    if rate:
        return f"{100 * v:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"
    return f"{v:.3f} [{lo:.3f}, {hi:.3f}]"


TARGET_CUT = 0.30  # issue 10: residual PPO cuts the calibrated baseline's h-RMS by >= 30 % (IQM, intervals apart)


def target_lines(vehicle: str, rows: list[Row], est: dict) -> list[str]:
    """The targets, checked from the numbers: on the headline and every held-out condition, each
    residual PPO row against the calibrated baseline (h-RMS IQM cut >= 30 % with the 95 % intervals
    apart, success rate no lower) and against the best-tuned baseline (h-RMS IQM no worse). ``est``:
    the :func:`intervals` of every (condition, row)."""
    names = {r.name for r in rows}
    learned = [r for r in RESIDUAL_ROWS if r in names]
    if not learned or not {"calibrated baseline", "best-tuned baseline"} <= names:
        return []
    lines = ["Targets (computed by this command from the tables below):", "",
             "| target condition | row | h-RMS IQM: calibrated -> row | cut | intervals apart | success: calibrated / "
             "row [95 % interval] | >= 30 % cut, success no lower | no worse than best-tuned (h-RMS IQM) |",
             "|---|---|---|---|---|---|---|---|"]
    for cond, (_, held_out, _) in CONDITIONS[vehicle].items():
        if (cond != HEADLINE[vehicle] and not held_out) or is_full_physics(cond):
            continue
        b, t = est[cond]["calibrated baseline"], est[cond]["best-tuned baseline"]
        tag = " (held out)" if held_out else " (headline)"
        for name in learned:
            r = est[cond][name]
            cut = 1.0 - r["h_rms"][0] / b["h_rms"][0]
            apart = r["h_rms"][2] < b["h_rms"][1]
            ok = cut >= TARGET_CUT and apart and r["success"][0] >= b["success"][0]
            lines.append(f"| {cond}{tag} | {name} | {b['h_rms'][0]:.3f} -> {r['h_rms'][0]:.3f} m | {100 * cut:+.2f} % | "
                         f"{'yes' if apart else 'no'} | {100 * b['success'][0]:.0f} % / {100 * r['success'][0]:.0f} % "
                         f"[{100 * r['success'][1]:.0f}, {100 * r['success'][2]:.0f}] | "
                         f"{'met' if ok else '**not met**'} | {'yes' if r['h_rms'][0] <= t['h_rms'][0] else '**no**'} "
                         f"({t['h_rms'][0]:.3f} m) |")
    return lines + [""]


SAFE_HEADLINE_RATIO = 0.7  # issue 18: the headline h-RMS IQM of the safe residual <= 0.7 x the better baseline's


def safe_rows(rows: list[Row]) -> list[str]:
    """The learned residual rows flown inside a safety layer."""
    return [r.name for r in rows if r.kind == "learned" and r.env_kwargs.get("safety")]


def safety_target_lines(vehicle: str, rows: list[Row], est: dict) -> tuple[list[str], list[str]]:
    """Issue 18's promise, checked from the numbers on every condition (held-out and full-physics
    ones included): the best safe residual row (one for all conditions: the highest mean success,
    then the lowest mean h-RMS IQM) against the better of the two baselines, success (the row's
    95 % interval reaches the higher baseline rate or above) and h-RMS (headline: IQM <= 0.7 x the
    lower baseline IQM with the intervals apart; elsewhere: no worse, the row's interval reaching
    the lower baseline IQM or below). Returns the table and the unmet targets (one phrase each,
    with by how much)."""
    safe = safe_rows(rows)
    if not safe or not set(BASELINE_ROWS) <= {r.name for r in rows}:
        return [], []
    conds = CONDITIONS[vehicle]
    # one row for every condition: the safe row with the highest mean success, then the lowest mean h-RMS
    name = max(safe, key=lambda n: (np.mean([est[c][n]["success"][0] for c in conds]),
                                    -np.mean([est[c][n]["h_rms"][0] for c in conds])))
    lines = ["Safety targets (issue 18, computed by this command from the tables below): the best safe residual row "
             f"({name}: of the rows flown inside a safety layer, the highest mean success over the conditions) against "
             "the better of the two baselines on every condition (success: the higher rate, the row's 95 % interval "
             "reaching it or above; h-RMS: the lower IQM; headline: <= 0.7 x with the intervals apart, elsewhere no "
             "worse: the row's interval reaching it or below).", "",
             "| condition | safe row | success: better baseline / row [95 % interval] | success no lower | "
             "h-RMS IQM: better baseline -> row [95 % interval] | ratio | h-RMS target | h-RMS met |",
             "|---|---|---|---|---|---|---|---|"]
    unmet = []
    for cond, (_, held_out, _) in conds.items():
        e = est[cond]
        r = e[name]
        b_succ = max(e[b]["success"][0] for b in BASELINE_ROWS)
        b_name = min(BASELINE_ROWS, key=lambda b: e[b]["h_rms"][0])
        b_h = e[b_name]["h_rms"]
        succ_ok = r["success"][2] >= b_succ - 1e-12
        ratio = r["h_rms"][0] / b_h[0]
        if cond == HEADLINE[vehicle]:
            want = f"<= {SAFE_HEADLINE_RATIO} x, intervals apart"
            h_ok = ratio <= SAFE_HEADLINE_RATIO and r["h_rms"][2] < b_h[1]
        else:
            want = "no worse"
            h_ok = r["h_rms"][1] <= b_h[0]
        tag = " (held out)" if held_out else (" (headline)" if cond == HEADLINE[vehicle] else "")
        if not succ_ok:
            unmet.append(f"{vehicle}, {cond}: success {100 * r['success'][0]:.0f} % [{100 * r['success'][1]:.0f}, "
                         f"{100 * r['success'][2]:.0f}] against {100 * b_succ:.0f} % "
                         f"({100 * (b_succ - r['success'][2]):.0f} points short at the interval's top)")
        if not h_ok:
            unmet.append(f"{vehicle}, {cond}: h-RMS {r['h_rms'][0]:.3f} m = {ratio:.2f} x the {b_name}'s "
                         f"{b_h[0]:.3f} m (target {want})")
        lines.append(f"| {cond}{tag} | {name} | {100 * b_succ:.0f} % / {100 * r['success'][0]:.0f} % "
                     f"[{100 * r['success'][1]:.0f}, {100 * r['success'][2]:.0f}] | {'met' if succ_ok else '**not met**'} "
                     f"| {b_h[0]:.3f} ({b_name}) -> {r['h_rms'][0]:.3f} [{r['h_rms'][1]:.3f}, {r['h_rms'][2]:.3f}] m | "
                     f"{ratio:.2f} | {want} | {'met' if h_ok else '**not met**'} |")
    n_met = len(CONDITIONS[vehicle]) * 2 - len(unmet)
    lines += ["", f"{n_met} of {2 * len(CONDITIONS[vehicle])} safety targets met"
              + (": not met: " + "; ".join(unmet) + "." if unmet else "."), ""]
    return lines, unmet


POLICY_TRAIN_BUDGET_S = 15 * 60  # issue 18: one policy trains in <= 15 min on 2 cores
REPRODUCE_BUDGET_S = 3 * 3600  # issue 18: bash train/reproduce.sh stays <= 3 h
PARALLEL_TRIALS = 2  # train.sweep on this machine: one trial per core


def training_time_lines(all_rows: list[Row], multiagent_walls: list[float], compare_s: float) -> list[str]:
    """Issue 18's time targets from the recorded wall-clocks (each run's ``metadata.json``): the safe
    rows' mean per policy, and ``bash train/reproduce.sh`` estimated as every run's training wall-clock
    (rows that share runs counted once) over two trials at a time, plus the tuning and this command."""
    seen, walls, tuning = set(), [], 0.0
    for row in all_rows:
        if row.kind == "tuned":
            tuning += sum(row.train_wall)
        for run, w in zip(row.runs, row.train_wall):
            if run not in seen:
                seen.add(run)
                walls.append(w)
    walls += list(multiagent_walls)
    total = float(np.nansum(walls)) / PARALLEL_TRIALS + tuning + compare_s
    lines = ["## Training time (issue 18's targets)", "",
             "| target | measured | met |", "|---|---|---|"]
    for row in all_rows:
        if row.name == SAFE_ROW and row.train_wall:
            w = float(np.nanmean(row.train_wall))
            lines.append(f"| one safe residual policy ({row.config}) trains in <= {POLICY_TRAIN_BUDGET_S / 60:.0f} min "
                         f"on 2 cores | {w:.0f} s per policy (mean over {len(row.train_wall)} seeds, two runs at a time) "
                         f"| {'met' if w <= POLICY_TRAIN_BUDGET_S else '**not met**'} |")
    lines += [f"| `bash train/reproduce.sh` <= {REPRODUCE_BUDGET_S / 3600:.0f} h | {total / 3600:.2f} h estimated: "
              f"{len(walls)} runs, {np.nansum(walls):.0f} s of recorded training wall-clock over {PARALLEL_TRIALS} "
              f"trials at a time, {tuning:.0f} s of baseline tuning, {compare_s:.0f} s for this command | "
              f"{'met' if total <= REPRODUCE_BUDGET_S else '**not met**'} |", ""]
    return lines


def vehicle_section(vehicle: str, rows: list[Row], results: dict, reps: int, out: Path, csv_rows: list) -> str:
    lines = [f"## {vehicle.capitalize()} (`{ENV_IDS[vehicle]}`)", ""]
    lines += ["| row | seeds | training env-steps / seed | training wall-clock / seed | note |", "|---|---|---|---|---|"]
    for row in rows:
        seeds = f"{len(row.runs)} ({', '.join(r.name for r in row.runs)})" if row.runs else "deterministic"
        steps = f"{int(np.mean(row.train_steps)):,}" if row.train_steps else "0"
        wall = f"{np.nanmean(row.train_wall):.0f} s" if row.train_wall else "0 s"
        lines.append(f"| {row.name} | {seeds} | {steps} | {wall} | {row.note or row.config} |")
    lines.append("")
    # every row's IQM and interval per condition, once (the targets and the tables read them)
    est = {cond: {row.name: intervals(results[cond][row.name], reps) for row in rows} for cond in CONDITIONS[vehicle]}
    lines += target_lines(vehicle, rows, est)
    lines += safety_target_lines(vehicle, rows, est)[0]
    base = "calibrated baseline"
    header = ("| condition | row | " + " | ".join(COLUMN_TITLES[c] for c in COLUMNS)
              + " | P(h-RMS < calibrated) |")
    for cond, (_, held_out, what) in CONDITIONS[vehicle].items():
        tag = " **(held out: never seen in training)**" if held_out else ""
        lines += [f"### {cond}{tag}", "", what + ".", "", header, "|" + "---|" * (len(COLUMNS) + 3)]
        for row in rows:
            res = results[cond][row.name]
            cells = [_fmt(*est[cond][row.name][c], c in RATE_METRICS) for c in COLUMNS]
            if row.name == base:
                pi = "-"
            else:
                p, lo, hi = prob_improvement(res["h_rms"], results[cond][base]["h_rms"], reps)
                pi = f"{p:.2f} [{lo:.2f}, {hi:.2f}]"
            lines.append(f"| {cond} | {row.name} | " + " | ".join(cells) + f" | {pi} |")
            seeds = [r.name for r in row.runs] or ["-"]
            for k, s in enumerate(seeds):
                csv_rows.append({"vehicle": vehicle, "condition": cond, "held_out": held_out, "row": row.name,
                                 "seed": s, "episodes": res["h_rms"].shape[1],
                                 **{c: float(np.mean(res[c][k])) for c in COLUMNS}})
        lines.append("")
    # per-seed numbers on the headline condition
    cond = HEADLINE[vehicle]
    lines += [f"Per-seed numbers, {cond} (mean over the evaluation episodes: h-RMS m / success):", "",
              "| row | per seed |", "|---|---|"]
    for row in rows:
        res = results[cond][row.name]
        seeds = [r.name for r in row.runs] or ["-"]
        cells = ", ".join(f"{s}: {np.mean(res['h_rms'][k]):.3f} / {100 * np.mean(res['success'][k]):.0f} %"
                          for k, s in enumerate(seeds))
        lines.append(f"| {row.name} | {cells} |")
    lines.append("")
    learning_curves_figure(vehicle, rows, out / f"{vehicle}_learning_curves.png")
    dt = results[cond][base]["dt"]
    trajectory_figure(vehicle, results, out / f"{vehicle}_trajectory.png", dt)
    lines += [f"![{vehicle} learning curves]({vehicle}_learning_curves.png)", "",
              "Learning curves: each row on its own training conditions and reward (the acceleration rows also "
              "start half their episodes on the launch platform; the residual rows' effort term counts only the "
              "residual), so returns compare within a row, not across rows: the tables above compare the rows.", "",
              f"![{vehicle} trajectory]({vehicle}_trajectory.png)", "",
              f"Trajectory: {cond}, evaluation episode 0 (the same seed for every row): the calibrated baseline "
              "and the residual PPO rows (seed 0).", ""]
    return "\n".join(lines)


def multiagent_section(ma: dict | None) -> str:
    if ma is None:
        return "## Multi-agent (`splitflyer_v0`, mid-air split)\n\nNo trained multi-agent runs found.\n"
    b = ma["baseline"]
    lines = ["## Multi-agent (`splitflyer_v0`, mid-air split, domain randomisation)", "",
             "A shared residual PPO policy for the two module agents against the baseline (residual 0), on the "
             f"same {ma['episodes']} seeded arenas (seeds from {EVAL_SEED}). Success: no agent terminated before "
             "the time limit.", "",
             "| row | success rate | failures | training env-steps | training wall-clock |", "|---|---|---|---|---|",
             f"| baseline (residual 0) | {100 * b['success_rate']:.0f} % | {b['failure_reasons'] or 'none'} | 0 | 0 s |"]
    for r in ma["learned"]:
        lines.append(f"| shared residual PPO, {r['seed']} | {100 * r['success_rate']:.0f} % | "
                     f"{r['failure_reasons'] or 'none'} | {r['train_steps']:,} | {r['train_wall']:.0f} s |")
    rates = [r["success_rate"] for r in ma["learned"]]
    lines += ["", f"Shared residual PPO over {len(rates)} seeds: mean success {100 * np.mean(rates):.0f} % "
              f"(baseline {100 * b['success_rate']:.0f} %).", ""]
    return "\n".join(lines)


def write_report(out: Path, sections: list[str], args_line: str, spec: dict, quick: bool, git: dict) -> Path:
    """``git``: the commit evaluated, read before the run (the run rewrites the report's own files)."""
    import torch

    out.mkdir(parents=True, exist_ok=True)
    head = [
        "# Residual RL against the paper's controller: the comparison", "",
        "Generated by `" + args_line + "`" + (" (**--quick smoke run: tiny budgets, numbers meaningless**)" if quick
                                             else "") + ".", "",
        f"* git commit {git['commit']}{' (dirty)' if git['dirty'] else ''}; evaluated on {platform.machine()} "
        f"({cpu_model()}), {os.cpu_count()} cores, torch {torch.__version__} ({time.strftime('%Y-%m-%d')}); the "
        "policies' float32 inference rounds differently on other CPUs, so a learned row's last digits may move "
        "on another CPU (the baseline rows, the envs alone, do not);",
        f"* evaluation: {spec['episodes']} episodes per condition, seeds {EVAL_SEED}-{EVAL_SEED + spec['episodes'] - 1}, "
        "identical for every row (episode j of every row and seed has the same start, reference, randomisation "
        "draw, noise and gusts); training seeds: see each table (training env seeds 10007 x seed + world, disjoint);",
        "* metrics (same code for every row, from the true state and motor thrusts, "
        "`splitflyer_env.experiments.rl`): h-RMS / v-RMS = horizontal / vertical RMS tracking error over the "
        "whole episode; success = reached the time limit without termination; crash = ended by a crash; "
        "effort = RMS (f - f_hover) / f_max of the motor thrusts; torque-active = fraction of steps with a "
        "horizontal torque above 1 % of its range (bicopter: the torque command into the board's torque "
        "generation; quadcopter: body torque of the motor thrusts); spin dev = RMS (omega_z - Omega_z*) "
        "(quadcopter: of omega_z);",
        f"* statistics: IQM (success / crash: mean) over (training seed x episode) scores with 95 % stratified-"
        f"bootstrap intervals ({spec['reps']} replications, rliable 1.2.0; runs resampled within each evaluation "
        "episode; numpy seeded), so the "
        "baselines, deterministic on this evaluation set, have point intervals; P(h-RMS < calibrated) = "
        "probability of improvement (rliable) of the row over the calibrated baseline, with its 95 % interval;",
        "* training wall-clock: as recorded in each run's `metadata.json` (hardware, versions and command there too); "
        "the machine may have been shared during training.", "",
        "Every condition flies the paper report's conditions (`physics=\"report\"`: the paper's model with the "
        "Crazyflie ground-effect fit; `disturbance=\"lab\"`: the report's calibrated air-flow force, 0.15 m/s^2, "
        "1 s; the default sensors), as the training configs do; the conditions below add to them.", "",
        "How the recipes were chosen (not on the evaluation seeds' numbers alone, and stated so): the bicopter "
        "configs (`frame_stack = 4`, `residual_scale = 1.0`, `gamma = 0.995`, `log_std_init = -1`) come from "
        "single-seed pilot runs of 2-3 M env-steps: with the old recipe (one observation, residual_scale 0.25, "
        "gamma 0.99) residual PPO did not improve on the baseline's horizontal error (the bang-bang attitude law "
        "rejects a residual smaller than its own torque, and one observation of a spinning body holds its tilt "
        "rate only in the rotating body frame). The pilots were judged on the training conditions and on the "
        "evaluation conditions, so the learned rows' conditions are not strictly unseen by the recipe choice; "
        "the held-out conditions were never trained on. A first sweep of the quadcopter's residual PPO row on the "
        "old recipe was discarded for the bicopter's recipe; its runs are not in this report. The torque residual "
        "rows then met the error target but ended more episodes early (out of the arena, mostly in the take-off "
        "from the launch platform, whose 10 rad/s spin the hover-start training never showed). The acceleration "
        "residual (`action_type=\"residual_acceleration\"`, the paper's attitude law and its tilt saturation "
        "kept in the loop) was added for that, its recipe (`residual_scale = 1.0`, i.e. up to 1 g; "
        "`start = [\"hover\", \"launch_platform\"]`; the torque rows' other settings) chosen from single-seed "
        "pilots of 3-5 M env-steps (residual_scale 0.5 / 1.0 / 2.0, hover-only / mixed starts, frame stack 1 / 4) "
        "evaluated on every condition here, held-out ones included (so those are not strictly unseen by this "
        "choice either; none was trained on). Every other row is its first sweep.", "",
        "The safe residual rows (issue 18: a residual never less safe than the baseline it corrects) are one sweep of "
        "`{bicopter,quadcopter}_safe_residual_ppo`: the acceleration residual on the best-tuned baseline's gains "
        "(`baseline_gains`), trained inside the arena geofence (`safety=\"geofence\"`) over what the report does "
        "not hold out (every start kind: hover, launch platform, hand throw; random references and the paper's "
        "phased flight; both physics models, `physics=\"report\"` and `\"full\"`, in one batch: `env_groups`), "
        "and flown three ways: inside the whole envelope (`safety=\"envelope\"`: the tracking tube of "
        "`splitflyer_env.task.safety`, then the geofence), as trained (geofence only) and with the safety layer off. "
        "The recipe came from single-seed bicopter pilots of 3 M env-steps judged on the conditions the report does "
        "not hold out (the held-out numbers of the first pilot were printed before that rule was fixed, and played "
        "no part after it): hover / launch / hand-throw starts on random references under both physics models ended "
        "40-65 % of the paper circle's flights in the take-off from the spinning platform (out of the arena within "
        "1.5 s: the phased flight's slow climb was never trained); adding the phased flight as a group cut that to "
        "10-20 % (residual_scale 0.5 and 1.0); a first tracking tube flown on that policy kept every episode of those "
        "conditions; trained inside the tube (its final form), the policy leaned on it (0-10 % success without it) "
        "and tracked no better than the tuned baseline, so the tube is a deployment filter only. The tube's own "
        "constants were chosen on a constant 1 g push at every wall (tests/test_safety.py), not on this report. "
        "No smoothness term or curriculum was tried.", "",
    ]
    path = out / "README.md"
    path.write_text("\n".join(head + sections) + "\n")
    return path


def _quick_train(tmp: Path, vehicles: list[str], seeds: int) -> Path:
    """Tiny models of every learned row, into ``tmp/models``."""
    from .common import train
    from .tune_baseline import save, tune

    models = tmp / "models"
    tiny = ["total_timesteps=256", "num_envs=4", "ppo.n_steps=64", "ppo.batch_size=64", "ppo.n_epochs=1",
            "sac.learning_starts=64", "sac.buffer_size=1000", "sac.batch_size=32", "sac.gradient_steps=1",
            "progress_bar=false", "env_kwargs.episode_length=1.0", "checkpoint_every=100000"]
    configs = list(dict.fromkeys(config for v in vehicles for _, kind, config, _ in _row_specs(v) if kind == "learned"))
    configs.append("multiagent_residual_ppo")
    for name in configs:
        for s in range(seeds):
            cfg = load(REPO / "train" / "configs" / f"{name}.toml", [*tiny, f"seed={s}"])
            train(cfg, models / name / f"seed_{s}", argv=["compare --quick"])
    for v in vehicles:
        cfg = load(REPO / "train" / "configs" / f"{v}_residual_ppo.toml", ["env_kwargs.episode_length=1.0"])
        save(tune(cfg.env_id, cfg.env_kwargs, budget_steps=1, episodes=2), models / f"{v}_tuned_baseline",
             ["compare --quick"])
    return models


def main(argv: list[str] | None = None) -> Path:
    ap = argparse.ArgumentParser(prog="python -m train.compare", description=__doc__.split("\n\n")[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", default=str(REPO / "train" / "models"), help="trained runs (default train/models)")
    ap.add_argument("--out", help="report directory (default train/reports; --quick: a temporary directory)")
    ap.add_argument("--vehicles", nargs="+", default=list(CONDITIONS), choices=list(CONDITIONS))
    ap.add_argument("--episodes", type=int, default=20, help="evaluation episodes per condition (default 20)")
    ap.add_argument("--seeds", type=int, default=5, help="training seeds per learned row (default 5)")
    ap.add_argument("--headline-seeds", type=int, default=10, help="training seeds of bicopter residual PPO (default 10)")
    ap.add_argument("--multiagent-episodes", type=int, default=100, help="mid-air arenas (default 100)")
    ap.add_argument("--reps", type=int, default=2000, help="bootstrap replications (default 2000)")
    ap.add_argument("--quick", action="store_true", help="tiny trained-on-the-spot models; checks the pipeline")
    args = ap.parse_args(argv)
    args_line = " ".join(["python -m train.compare", *(argv if argv is not None else sys.argv[1:])])
    git = _git_commit()  # before this run writes its figures over the committed ones
    overrides: dict = {}
    with tempfile.TemporaryDirectory(prefix="splitflyer-compare-") as tmp:
        try:
            if args.quick:
                args.seeds = args.headline_seeds = 2
                args.episodes, args.multiagent_episodes, args.reps = 2, 2, 200
                overrides = {"episode_length": 1.0}
                t0 = time.time()
                models = _quick_train(Path(tmp), args.vehicles, args.seeds)
                print(f"--quick: trained the tiny models in {time.time() - t0:.0f} s")
                out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="splitflyer-report-"))
            else:
                models = Path(args.models)
                out = Path(args.out) if args.out else REPO / "train" / "reports"
            sections, csv_rows, all_rows = [], [], []
            out.mkdir(parents=True, exist_ok=True)
            t_start = time.time()
            for v in args.vehicles:
                t0 = time.time()
                rows = build_rows(v, models, args.seeds, args.headline_seeds)
                all_rows += rows
                results = evaluate(v, rows, args.episodes, overrides)
                print(f"{v}: evaluated {len(rows)} rows x {len(CONDITIONS[v])} conditions in {time.time() - t0:.0f} s")
                sections.append(vehicle_section(v, rows, results, args.reps, out, csv_rows))
            ma = evaluate_multiagent(models, args.seeds, args.multiagent_episodes, overrides)
            sections.append(multiagent_section(ma))
            tr = evaluate_transfer(models, args.headline_seeds, args.multiagent_episodes, overrides, args.reps)
            sections.append(transfer_section(tr))
            ma_walls = [r["train_wall"] for r in ma["learned"]] if ma else []
            sections.append("\n".join(training_time_lines(all_rows, ma_walls, time.time() - t_start)))
        except ValueError as err:
            ap.exit(2, f"error: {err}\n")
        with open(out / "results.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(csv_rows[0]))
            w.writeheader()
            w.writerows(csv_rows)
        spec = {"episodes": args.episodes, "reps": args.reps}
        path = write_report(out, sections, args_line, spec, args.quick, git)
        (out / "report_spec.json").write_text(json.dumps({**vars(args), "eval_seed": EVAL_SEED}, indent=2) + "\n")
    print(f"report: {path}")
    return path


if __name__ == "__main__":
    main()
