"""Packaging that fits the ecosystem (issue 9, item 8): what users run, each in a fresh process.

* the package imports, and an env steps, without the optional ``train`` / ``video`` extras, and
  the tests that need them are skipped with a reason instead of failing;
* the wheel ships ``splitflyer_env`` only (no top-level ``baselines``);
* ``"splitflyer_env:SplitFlyer/Bicopter-v0"`` works in a process that never imported the package
  (what subprocess vector envs need; Gymnasium loads no plugins);
* ``python -m splitflyer_env.bench --quick`` and ``python -m splitflyer_env.param_table`` run
  without errors or warnings.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
OPTIONAL = ("stable_baselines3", "torch", "moviepy")  # the train and video extras

# Runs in a fresh interpreter before anything else: the optional extras are "not installed".
BLOCK = "import sys\nfor _name in {names!r}:\n    sys.modules[_name] = None  # import raises ModuleNotFoundError\n"


def _python(code_or_args, *, extra_path=(), timeout=180, check=True, env_extra=None):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([*map(str, extra_path), str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.update(env_extra or {})
    args = ["-c", code_or_args] if isinstance(code_or_args, str) else list(code_or_args)
    r = subprocess.run([sys.executable, *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)
    if check:
        assert r.returncode == 0, f"rc={r.returncode}\nstdout:\n{r.stdout[-3000:]}\nstderr:\n{r.stderr[-3000:]}"
    return r


def _blocker(tmp_path: Path) -> Path:
    (tmp_path / "block_optional.py").write_text(BLOCK.format(names=OPTIONAL))
    return tmp_path


def test_import_and_step_without_the_optional_extras(tmp_path):
    """Every module of the package but the SB3 adapter imports with torch, SB3 and moviepy
    missing, an env steps and renders, and the adapter's ImportError says what to install.
    Negative control: the blocker does make those imports fail."""
    code = BLOCK.format(names=OPTIONAL) + f"OPTIONAL = {OPTIONAL!r}\n" + r"""
import importlib, pkgutil, warnings
warnings.simplefilter("error")  # nothing to warn about either
for name in OPTIONAL:
    try:
        importlib.import_module(name)
    except ImportError:
        pass
    else:
        raise SystemExit(f"blocker failed for {name}")
import numpy as np
import gymnasium as gym
import splitflyer_env
mods = [m.name for m in pkgutil.walk_packages(splitflyer_env.__path__, "splitflyer_env.")]
assert "splitflyer_env.vec_sb3" in mods and len(mods) > 20, mods
for m in mods:
    if m != "splitflyer_env.vec_sb3":
        importlib.import_module(m)
try:
    importlib.import_module("splitflyer_env.vec_sb3")
except ImportError as err:
    assert "stable-baselines3" in str(err) and "train" in str(err), err
else:
    raise SystemExit("vec_sb3 imported without stable_baselines3")
env = gym.make("SplitFlyer/Bicopter-v0", render_mode="rgb_array")
env.reset(seed=0)
env.step(np.zeros(3, dtype=np.float32))
assert env.render().shape[2] == 3
assert not any(n in sys.modules and sys.modules[n] is not None for n in OPTIONAL)
print("ok")
"""
    r = _python(code)
    assert r.stdout.strip().endswith("ok")


def _tests_needing_optional() -> list[str]:
    """Node ids of the test functions (or files, for module-level imports) that import an
    optional extra."""
    ids = []
    for path in sorted(TESTS.glob("test_*.py")):
        tree = ast.parse(path.read_text())

        def imports_optional(node):
            for sub in ast.walk(node):
                names = []
                if isinstance(sub, ast.Import):
                    names = [a.name for a in sub.names]
                elif isinstance(sub, ast.ImportFrom) and sub.module:
                    names = [sub.module]
                elif isinstance(sub, ast.Call) and getattr(sub.func, "attr", "") == "importorskip" and sub.args:
                    names = [getattr(sub.args[0], "value", "")]
                if any(str(n).split(".")[0] in OPTIONAL for n in names):
                    return True
            return False

        rel = path.relative_to(REPO).as_posix()
        top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
        if any(imports_optional(n) for n in top):
            ids.append(rel)
            continue
        ids += [f"{rel}::{n.name}" for n in tree.body
                if isinstance(n, ast.FunctionDef) and n.name.startswith("test") and imports_optional(n)]
    return ids


@pytest.mark.slow
def test_suite_skips_what_the_missing_extras_would_test(tmp_path):
    """The tests that use SB3 / torch / moviepy, run with those missing: every one is skipped
    with a reason, none fails (today's `pip install -e .` made six fail)."""
    ids = _tests_needing_optional()
    assert any("sb3" in i for i in ids) and any("video" in i for i in ids), ids  # the scan finds them
    r = _python(["-m", "pytest", "-q", "-p", "block_optional", "-p", "no:cacheprovider", "-rs", *ids],
                extra_path=[_blocker(tmp_path)], check=False, timeout=300)
    summary = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else ""
    assert r.returncode == 0 and "failed" not in summary and "error" not in summary, r.stdout[-4000:]
    assert "skipped" in summary and "passed" not in summary, summary
    assert "could not import 'stable_baselines3'" in r.stdout or "train" in r.stdout


def test_wheel_ships_only_the_package():
    """setuptools' discovery with pyproject's rules finds splitflyer_env and its subpackages only:
    no top-level `baselines` (OpenAI's name) or `train` in site-packages."""
    tomllib = pytest.importorskip("tomllib", reason="Python < 3.11")
    setuptools = pytest.importorskip("setuptools")
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]
    found = setuptools.find_packages(where=str(REPO), include=cfg["include"], exclude=cfg.get("exclude", ()))
    assert "splitflyer_env" in found and "splitflyer_env.envs" in found and "splitflyer_env.controllers" in found
    assert all(p == "splitflyer_env" or p.startswith("splitflyer_env.") for p in found), found
    # negative control: the same discovery with a catch-all rule does see the script directories
    assert "baselines" in setuptools.find_packages(where=str(REPO), include=["*"])
    # the scripts still run from the repository root
    _python(["-c", "import baselines.reproduce_paper"])


def test_module_prefixed_id_in_a_fresh_process():
    """gym.make / gym.make_vec with "splitflyer_env:SplitFlyer/Bicopter-v0" in a process that never
    imported splitflyer_env (a subprocess vector env's worker), as the README documents.
    Negative control: the bare id is unknown there."""
    code = r"""
import sys
import gymnasium as gym
import numpy as np
assert "splitflyer_env" not in sys.modules
try:
    gym.make("SplitFlyer/Bicopter-v0")
except gym.error.Error as err:
    print("bare id:", type(err).__name__)
else:
    raise SystemExit("the bare id worked without the import")
env = gym.make("splitflyer_env:SplitFlyer/Bicopter-v0", task="track", trajectory="circle_loop")
env.reset(seed=0)
env.step(np.zeros(3, dtype=np.float32))
venv = gym.make_vec("splitflyer_env:SplitFlyer/Quadcopter-v0", num_envs=2)
venv.reset(seed=0)
venv.step(np.zeros((2, 4), dtype=np.float32))
print("ok", type(env.unwrapped).__name__, type(venv.unwrapped).__name__)
"""
    r = _python(code, env_extra={"PYTHONPATH": str(REPO)})
    assert "bare id: NamespaceNotFound" in r.stdout and "ok BicopterEnv QuadcopterVectorEnv" in r.stdout, r.stdout
    readme = (REPO / "README.md").read_text()
    assert '"splitflyer_env:SplitFlyer/Bicopter-v0"' in readme


@pytest.mark.slow
def test_bench_quick_runs():
    """The documented `python -m splitflyer_env.bench --quick` runs (tiny sizes) and prints rows."""
    r = _python(["-W", "error", "-m", "splitflyer_env.bench", "--quick"], timeout=300)
    rows = [ln for ln in r.stdout.splitlines() if "/s" in ln]
    assert any("physics N=   64" in ln for ln in rows) and any("make_vec" in ln for ln in rows), r.stdout
    # where an env-step's time goes: one row per part, positive times for the timed parts
    parts = {ln.split(" us/env-step")[0]: float(ln.split()[-1].replace(",", "")) for ln in r.stdout.splitlines()
             if "us/env-step" in ln}
    for part in ("physics", "control period (physics + firmware)", "sensors", "env.step"):
        assert parts[f"part Bicopter-v0 residual N=1 {part}"] > 0.0, (part, r.stdout)
        assert parts[f"part marl parallel_env residual split=never N=1 {part}"] > 0.0, (part, r.stdout)
    for part in ("firmware (control period less physics)", "task (+ ground tick)", "shell"):
        assert f"part Bicopter-v0 residual N=1 {part}" in parts, (part, r.stdout)
    # a line per target of issue 19
    from splitflyer_env.bench_compare import targets

    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("target ")]
    assert len(lines) == sum(t.is_target for t in targets()) and "env Bicopter-v0 thrust_torque env-steps/s: " in lines[3]
    assert any(ln.startswith("train PPO ") and "(for information)" in ln for ln in r.stdout.splitlines()), r.stdout
    assert "error" not in r.stderr.lower(), r.stderr
    # negative control: an unknown flag is refused
    bad = _python(["-m", "splitflyer_env.bench", "--quik"], check=False)
    assert bad.returncode == 2 and "unrecognized arguments" in bad.stderr


def test_parameter_table_entry_point_without_warnings():
    """`python -m splitflyer_env.param_table` prints the README's table with warnings as errors
    (runpy's RuntimeWarning came from running splitflyer_env.params after the package imported it).
    The README's table is the one it prints."""
    r = _python(["-W", "error", "-m", "splitflyer_env.param_table"])
    assert r.stderr == "", r.stderr
    table = r.stdout.strip()
    assert table.startswith("| class | parameter | value | source |") and "`omega_z_star`" in table
    assert table in (REPO / "README.md").read_text()
    # negative control: the old command warns (that is why the table has a module of its own)
    old = _python(["-W", "error::RuntimeWarning", "-m", "splitflyer_env.params"], check=False)
    assert old.returncode != 0 and "RuntimeWarning" in old.stderr
