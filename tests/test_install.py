"""Installs as users have them: read-only site-packages and home (issue 9, item 6).

The package is copied, with its warm numba cache, into the site-packages of a temporary venv
whose other packages come from this interpreter; the venv, ``$HOME`` and ``$NUMBA_CACHE_DIR`` are
then made read-only (``chmod`` for a normal user; a read-only bind mount in a private mount
namespace for root, for whom ``chmod`` changes nothing; paths below a regular file where neither
works). ``import splitflyer_env``, ``gym.make`` and a few steps must work with exactly one warning.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

import pytest

import splitflyer_env

PKG_DIR = Path(splitflyer_env.__file__).resolve().parent

PROBE = r"""
import json, sys, time, warnings
warnings.simplefilter("always")
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    t0 = time.perf_counter()
    import splitflyer_env
    _jit = sys.modules.get("splitflyer_env._jit")
    t_import = time.perf_counter() - t0
    steps = 0
    if "--step" in sys.argv:
        import gymnasium as gym
        import numpy as np
        env = gym.make("SplitFlyer/Bicopter-v0")
        env.reset(seed=0)
        for _ in range(5):
            obs, reward, terminated, truncated, info = env.step(np.zeros(3, dtype=np.float32))
            assert np.all(np.isfinite(obs)) and np.isfinite(reward)
            steps += 1
    t_total = time.perf_counter() - t0
print("RESULT " + json.dumps(dict(
    file=splitflyer_env.__file__, cache_enabled=getattr(_jit, "CACHE_ENABLED", None),
    cache=_jit.cache_location() if _jit else None, steps=steps,
    t_import=t_import, t_total=t_total,
    warnings=[(w.category.__name__, str(w.message)) for w in caught],
)))
"""


def _make_install(root: Path) -> tuple[Path, Path]:
    """A venv under ``root`` with a copy of the package (and its __pycache__) in site-packages;
    numpy, numba, gymnasium, ... from this interpreter's site-packages (a .pth line)."""
    venv = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, capture_output=True)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    paths = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "_parent_site.pth").write_text("\n".join(sorted(paths)) + "\n")
    shutil.copytree(PKG_DIR, site / "splitflyer_env", symlinks=False)
    return py, site


def _chmod_readonly(root: Path) -> None:
    for dirpath, _, filenames in os.walk(root):
        for name in filenames:
            p = Path(dirpath, name)
            if not p.is_symlink():
                p.chmod(p.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    for dirpath, _, _ in sorted(os.walk(root), key=lambda t: -len(t[0])):
        p = Path(dirpath)
        p.chmod(p.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))


def _make_writable(root: Path) -> None:
    for dirpath, _, filenames in os.walk(root):
        Path(dirpath).chmod(0o755)
        for name in filenames:
            p = Path(dirpath, name)
            if not p.is_symlink():
                p.chmod(0o644 | (p.stat().st_mode & 0o111))


def _can_bind_mount_readonly() -> bool:
    if shutil.which("unshare") is None:
        return False
    with tempfile.TemporaryDirectory() as d:
        r = subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c",
                            f"mount --bind -o ro {d} {d} && ! touch {d}/x 2>/dev/null"], capture_output=True)
        return r.returncode == 0


def _run(cmd: list[str], env: dict, cwd: Path, readonly_root: Path | None, timeout: float):
    if readonly_root is not None:  # root: a read-only bind mount in a private mount namespace
        inner = " ".join(f"'{c}'" for c in cmd)
        cmd = ["unshare", "--mount", "--propagation", "private", "sh", "-c",
               f"mount --bind -o ro '{readonly_root}' '{readonly_root}' && exec {inner}"]
    r = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    assert r.returncode == 0 and lines, f"rc={r.returncode}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr[-4000:]}"
    return json.loads(lines[-1][len("RESULT "):]), r.stderr


def _clean_env(**overrides) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "NUMBA_", "XDG_"))}
    env.update(overrides)
    return env


@pytest.mark.slow
def test_import_and_step_on_a_read_only_install():
    """Read-only site-packages (with a warm cache in it), $HOME and $NUMBA_CACHE_DIR: the import
    works, an env steps, the kernels compile in memory, and exactly one warning says why and how
    to fix it. Negative control: the same install with a writable NUMBA_CACHE_DIR caches there
    and warns about nothing."""
    with tempfile.TemporaryDirectory(prefix="splitflyer-ro-") as tmp:
        tmp = Path(tmp)
        ro = tmp / "ro"
        (ro / "home").mkdir(parents=True)
        (ro / "numba-cache").mkdir()
        py, site = _make_install(ro)
        writable_cache = tmp / "writable-cache"
        writable_cache.mkdir()
        env = _clean_env(HOME=str(ro / "home"), NUMBA_CACHE_DIR=str(ro / "numba-cache"))
        mount_root = None
        if os.geteuid() != 0:
            mode = "chmod"
            _chmod_readonly(ro)
        elif _can_bind_mount_readonly():
            mode = "bind mount"
            mount_root = ro
        else:
            # root without mount rights: make every cache location impossible to create
            mode = "blocked paths"
            blocker = tmp / "blocker"
            blocker.write_text("a file, so no directory can be made below it\n")
            env.update(HOME=str(blocker / "home"), NUMBA_CACHE_DIR=str(blocker / "numba-cache"))
            for d in (site / "splitflyer_env").rglob("__pycache__"):
                shutil.rmtree(d)
            for d in [site / "splitflyer_env", *[p.parent for p in (site / "splitflyer_env").rglob("__init__.py")]]:
                (d / "__pycache__").write_text("")
        try:
            res, stderr = _run([str(py), "-c", PROBE, "--step"], env, tmp, mount_root, timeout=240)
            # negative control: the same read-only install with a writable NUMBA_CACHE_DIR caches
            # there (first run: one first-use notice) and the next process compiles nothing
            env_w = dict(env, NUMBA_CACHE_DIR=str(writable_cache))
            ctrl, ctrl_err = _run([str(py), "-c", PROBE, "--step"], env_w, tmp, mount_root, timeout=240)
            cached = sorted(p.name for p in writable_cache.rglob("*.nbi"))
            warm, warm_err = _run([str(py), "-c", PROBE, "--step"], env_w, tmp, mount_root, timeout=120)
        finally:
            _make_writable(ro)
    assert Path(res["file"]).is_relative_to(site), (mode, res["file"])
    assert res["steps"] == 5 and not res["cache_enabled"] and res["cache"] is None, (mode, res)
    assert len(res["warnings"]) == 1, (mode, res["warnings"])
    category, message = res["warnings"][0]
    assert category == "JitCacheWarning" and "NUMBA_CACHE_DIR" in message, (mode, message)
    # the compile itself is announced where it happens (a log record on stderr, not a warning)
    assert stderr.count("compiling the numba kernels in memory") == 1, (mode, stderr[-2000:])
    assert ctrl["warnings"] == [] and ctrl["cache_enabled"] and ctrl["steps"] == 5, (mode, ctrl)
    assert ctrl["cache"].startswith(str(writable_cache)), (mode, ctrl)
    assert ctrl_err.count("compiling the numba kernels on first use") == 1, ctrl_err[-2000:]
    assert any("control_period_alone" in c for c in cached), cached  # the single env's period (no lanes)
    assert warm["warnings"] == [] and "compiling" not in warm_err, warm_err[-2000:]
    print(f"read-only install ({mode}): import {res['t_import']:.2f} s, import + make + 5 steps {res['t_total']:.1f} s; "
          f"writable cache: cold {ctrl['t_total']:.1f} s, warm {warm['t_total']:.1f} s")


def test_every_kernel_is_built_by_the_one_decorator():
    """No module builds a numba dispatcher itself (it would bypass the read-only fallback); the
    serial / parallel clones stay distinct builds. Negative control: the scan sees _jit.py's own
    njit calls."""
    direct = []
    for path in sorted(PKG_DIR.rglob("*.py")):
        for i, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            if any(s in code for s in ("nb.njit(", "numba.njit(", "@njit", "nb.jit(", "numba.jit(", "cache=True")):
                direct.append(f"{path.relative_to(PKG_DIR)}:{i}")
    assert direct and all(d.startswith("_jit.py:") for d in direct), direct
    from splitflyer_env import dynamics, onboard

    for serial, parallel in ((dynamics.step_worlds_serial, dynamics.step_worlds_parallel),
                             (onboard.control_period_serial, onboard.control_period_parallel)):
        assert parallel.targetoptions.get("parallel") and not serial.targetoptions.get("parallel")
        assert serial.py_func.__name__ != parallel.py_func.__name__
