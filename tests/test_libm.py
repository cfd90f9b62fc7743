"""splitflyer_env.libm: the C library's floats on every CPU, and no numpy transcendental left in the
simulator.

numpy runs its float64 sin / cos / arctan2 / exp / log / arccos (and angle, through arctan2) with
vectorised approximations on AVX-512 machines and with the C library elsewhere; the two can round an
ulp apart, which moved the paper quadcopter flight between machines. :mod:`math` calls the C library
on every CPU, so each helper is checked against it, and the simulator's sources are scanned for a
numpy call of a CPU-dispatched function (with a negative control showing the scan finds one).
"""

from __future__ import annotations

import ast
import ctypes
import math
import pathlib

import numpy as np
import pytest

from splitflyer_env import libm

PACKAGE = pathlib.Path(libm.__file__).parent

# numpy ufuncs whose float64 loops numpy picks per CPU (SVML / AVX512F on X86_V4 machines); angle and
# hypot included (angle calls arctan2)
DISPATCHED = {"sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh", "tanh", "arcsinh",
              "arccosh", "arctanh", "exp", "exp2", "expm1", "log", "log2", "log10", "log1p", "cbrt", "power",
              "float_power", "hypot", "angle"}
# drawing only: their floats end in pixels, never in a state, an observation or a report number
DRAWING = {"envs/render.py", "multiagent/render.py"}


def _c_hypot():
    """The C library's hypot (math.hypot is CPython's own, not the C library's, since 3.8)."""
    fn = ctypes.CDLL(None).hypot  # the process's own symbols: Python links the C math library
    fn.restype, fn.argtypes = ctypes.c_double, [ctypes.c_double, ctypes.c_double]
    return fn


def _inputs(rng):
    return np.concatenate([rng.uniform(-20.0, 20.0, 4000), rng.normal(0.0, 1e-4, 500),
                           [0.0, -0.0, math.pi, -math.pi, math.pi / 2, 1e-300, 1e5, 123456.789]])


def _math(fn, *arrays):
    return np.array([fn(*v) for v in zip(*arrays)])


@pytest.mark.parametrize("name, fn", [("sin", math.sin), ("cos", math.cos), ("exp", math.exp)])
def test_unary_helpers_are_the_c_librarys_floats(name, fn):
    x = _inputs(np.random.default_rng(0))
    if name == "exp":
        x = x[np.abs(x) < 700]
    got = getattr(libm, name)(x)
    assert got.dtype == np.float64 and got.shape == x.shape
    assert np.array_equal(got, _math(fn, x))
    assert not np.array_equal(got, _math(fn, x + 1e-12))  # negative control: an ulp-level change is seen


def test_log_and_arccos_including_their_edges():
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.uniform(1e-300, 1e3, 3000), [1.0, 2.0, 1e-310]])
    assert np.array_equal(libm.log(x), _math(math.log, x))
    with np.errstate(divide="ignore", invalid="ignore"):
        assert libm.log(0.0) == -np.inf and np.isnan(libm.log(-1.0))
    u = np.concatenate([rng.uniform(-1.0, 1.0, 3000), [-1.0, 1.0, 0.0]])
    assert np.array_equal(libm.arccos(u), _math(math.acos, u))
    assert np.isnan(libm.arccos(1.5))  # numpy's convention, not math's ValueError


def test_binary_helpers_and_wrap_angle():
    rng = np.random.default_rng(2)
    y, x = _inputs(rng), _inputs(rng)[::-1].copy()
    assert np.array_equal(libm.arctan2(y, x), _math(math.atan2, y, x))
    assert np.array_equal(libm.hypot(y, x), _math(_c_hypot(), y, x))
    a = _inputs(rng)
    wrapped = libm.wrap_angle(a)
    assert np.array_equal(wrapped, _math(lambda v: math.atan2(math.sin(v), math.cos(v)), a))
    assert np.all((wrapped > -math.pi - 1e-15) & (wrapped <= math.pi))
    # what it replaced: np.angle(np.exp(1j a)), the same angle to rounding
    assert np.allclose(wrapped, np.angle(np.exp(1j * a)), rtol=0, atol=1e-9)
    s, c = libm.sincos(a)
    assert np.array_equal(s, _math(math.sin, a)) and np.array_equal(c, _math(math.cos, a))


def test_shapes_scalars_and_broadcasting_follow_numpy():
    assert isinstance(libm.sin(0.5), np.float64) and libm.sin(0.5) == math.sin(0.5)
    assert isinstance(libm.arctan2(1.0, 2.0), np.float64)
    m = np.arange(12.0).reshape(3, 4)
    assert libm.cos(m).shape == (3, 4) and np.array_equal(libm.cos(m).ravel(), _math(math.cos, m.ravel()))
    assert libm.cos(m[:, ::2]).shape == (3, 2)  # a strided view
    assert libm.arctan2(np.ones((2, 1)), np.arange(1.0, 4.0)).shape == (2, 3)
    assert libm.sin([1, 2]).dtype == np.float64  # ints and lists as numpy takes them
    x = m.copy()
    libm.sin(x)
    assert np.array_equal(x, m)  # the input is not written


def _dispatched_calls(source: str) -> list[tuple[int, str]]:
    """(line, name) of every ``np.<f>(...)`` / ``numpy.<f>(...)`` call of a CPU-dispatched function."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in DISPATCHED:
            base = node.func.value
            if isinstance(base, ast.Name) and base.id in ("np", "numpy"):
                out.append((node.lineno, node.func.attr))
    return out


def test_the_scan_finds_a_dispatched_call():  # negative control of the next test
    src = "import numpy as np\nx = np.arctan2(a, b)\ny = np.sqrt(a)\nz = libm.sin(a) + np.sin(a)\n"
    assert _dispatched_calls(src) == [(2, "arctan2"), (4, "sin")]


def test_no_numpy_transcendental_in_the_simulator():
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel in DRAWING:
            continue
        found += [f"{rel}:{line} np.{name}" for line, name in _dispatched_calls(path.read_text())]
    assert not found, "use splitflyer_env.libm (the same floats on every CPU): " + ", ".join(found)


def test_matmul_in_order_is_the_product_summed_left_to_right():
    rng = np.random.default_rng(3)
    a, b = rng.integers(-50, 50, (6, 3, 3)).astype(float), rng.integers(-50, 50, (3, 2)).astype(float)
    np.testing.assert_array_equal(libm.matmul_in_order(a, b), a @ b)  # exact in integers
    x, y = rng.normal(size=(4, 3, 3)), rng.normal(size=(4, 3, 3))
    np.testing.assert_allclose(libm.matmul_in_order(x, y), x @ y, rtol=1e-14, atol=1e-15)
    # the order: (1e16 + 1) - 1e16 = 0 left to right (1e16 + 1 rounds to 1e16); other orders give 1
    row, col = np.array([[1e16, 1.0, -1e16]]), np.ones((3, 1))
    assert libm.matmul_in_order(row, col)[0, 0] == 0.0
    with pytest.raises(ValueError, match="do not chain"):
        libm.matmul_in_order(np.ones((2, 3)), np.ones((2, 3)))


def test_redocked_state_is_the_same_under_every_openblas_kernel():
    """dock_module_states (products in order, the inertia's inverse in plain floats) gives the same
    bytes under forced OpenBLAS kernels; the LAPACK solve it replaced did not (negative control,
    where this CPU runs a second kernel family)."""
    import os
    import subprocess
    import sys

    from test_mixer_inverse import REPO, _cpu_flags

    code = ("import numpy as np; from splitflyer_env import QuadParams; from splitflyer_env import dock; "
            "from splitflyer_env.sim import quat_from_euler, quat_to_rot; "
            "rng = np.random.default_rng(0); n = 200; p = dock.redocked_params(QuadParams())\n"
            "def st():\n"
            "    s = np.zeros((n, 15)); s[:, 0:6] = rng.normal(0, 0.5, (n, 6)); s[:, 10:13] = rng.normal(0, 20, (n, 3))\n"
            "    s[:, 6:10] = quat_from_euler(*rng.normal(0, 0.3, (3, n))); return s\n"
            "a, b = st(), st(); out = dock.dock_module_states(a, b, p)\n"
            "R = quat_to_rot(out[:, 6:10]); L = np.einsum('nij,nj->ni', R, out[:, 10:13] @ p.inertia_matrix.T)\n"
            "old = np.linalg.solve(R @ p.inertia_matrix @ np.transpose(R, (0, 2, 1)), L[:, :, None])\n"
            "print(out.tobytes().hex(), old.tobytes().hex())")
    cores = ["Prescott", "Haswell"] if "avx2" in _cpu_flags() else ["Prescott"]
    new, old = set(), set()
    for core in cores:
        env = {**os.environ, "OPENBLAS_CORETYPE": core, "PYTHONPATH": str(REPO)}
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
        assert r.returncode == 0, r.stderr
        n_hex, o_hex = r.stdout.split()
        new.add(n_hex)
        old.add(o_hex)
    assert len(new) == 1
    if len(cores) > 1:
        assert len(old) > 1  # the kernels do round differently here: the test above could fail
