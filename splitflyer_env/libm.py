"""Elementwise sin, cos, atan2, exp, ... that give the same floats on every x86-64 CPU.

numpy picks each ufunc's inner loop per CPU when it is imported. On an AVX-512 machine (numpy's
``X86_V4``) its float64 ``sin``, ``cos``, ``arctan2``, ``exp``, ``arccos``, ... (and ``angle``,
which calls ``arctan2``) run vectorised approximations (Intel SVML, numpy's AVX512F exp / log)
that can round differently from the C library's, by an ulp. On an AVX2 machine the same calls
run the C library's scalar functions (``np.sin(x) == math.sin(x)`` element for element there).
An ulp in a trajectory's sin or a board's yaw moves a closed-loop flight by ~1e-15 m a few
seconds later, so the paper quadcopter flight came out differently on the two kinds of machine
(tests/test_estimator.py, tests/test_rotor_effects.py).

The simulator's Python-side transcendentals therefore go through these loops. Each one is a
numba loop calling the C library's scalar function, as every numba kernel of the package does,
so the floats are the same on every CPU; on a machine without AVX-512 they are numpy's own.
:func:`matmul_in_order` and :func:`inverse_in_order` do the same for small matrix products and
inverses, which numpy hands to BLAS / LAPACK kernels picked per CPU (OpenBLAS's Haswell and
Prescott kernels round them differently). ``tests/test_libm.py`` checks the helpers against
:mod:`math` (the C library) and scans the package for a numpy transcendental call left in.
(numba itself vectorises math calls with SVML only where Intel's ``icc_rt`` package is installed;
this package does not install it, and with it every kernel here, not only these, would change.)
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit

__all__ = ["sin", "cos", "sincos", "arctan2", "exp", "log", "arccos", "hypot", "wrap_angle", "matmul_in_order",
           "inverse_in_order"]


@jit()
def _unary(code, x, out):
    # one loop per function, picked by `code`: one compiled kernel instead of six
    for i in range(x.size):
        v = x[i]
        if code == 0:
            out[i] = math.sin(v)
        elif code == 1:
            out[i] = math.cos(v)
        elif code == 2:
            out[i] = math.exp(v)
        elif code == 3:
            out[i] = math.acos(v)
        elif code == 4:
            out[i] = math.log(v)
        else:  # wrap_angle
            out[i] = math.atan2(math.sin(v), math.cos(v))


@jit()
def _sincos(x, s, c):
    for i in range(x.size):
        s[i] = math.sin(x[i])
        c[i] = math.cos(x[i])


@jit()
def _binary(code, y, x, out):
    for i in range(y.size):
        if code == 0:
            out[i] = math.atan2(y[i], x[i])
        else:
            out[i] = math.hypot(y[i], x[i])


def _flat(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64, order="C")  # (not ascontiguousarray: it makes 0-d 1-d)


def _result(out: np.ndarray):
    # numpy's convention: a 0-d input gives a numpy scalar
    return out[()] if out.ndim == 0 else out


def _apply(code: int, x):
    a = _flat(x)
    out = np.empty_like(a)
    _unary(code, a.reshape(-1), out.reshape(-1))
    return _result(out)


def sin(x):
    """``np.sin(x)`` computed by the C library's ``sin`` (float64)."""
    return _apply(0, x)


def cos(x):
    """``np.cos(x)`` computed by the C library's ``cos`` (float64)."""
    return _apply(1, x)


def exp(x):
    """``np.exp(x)`` (real ``x``) computed by the C library's ``exp`` (float64)."""
    return _apply(2, x)


def arccos(x):
    """``np.arccos(x)`` computed by the C library's ``acos`` (float64; NaN outside [-1, 1])."""
    return _apply(3, x)


def log(x):
    """``np.log(x)`` computed by the C library's ``log`` (float64; -inf at 0, NaN below)."""
    return _apply(4, x)


def sincos(x):
    """``(sin(x), cos(x))`` in one pass."""
    a = _flat(x)
    s, c = np.empty_like(a), np.empty_like(a)
    _sincos(a.reshape(-1), s.reshape(-1), c.reshape(-1))
    return _result(s), _result(c)


def _apply2(code: int, y, x):
    a, b = _flat(y), _flat(x)
    if a.shape != b.shape:  # (broadcast_arrays costs more than the loop for a few elements: only when needed)
        a, b = (np.array(v, order="C") for v in np.broadcast_arrays(a, b))
    out = np.empty_like(a)
    _binary(code, a.reshape(-1), b.reshape(-1), out.reshape(-1))
    return _result(out)


def arctan2(y, x):
    """``np.arctan2(y, x)`` computed by the C library's ``atan2`` (float64, broadcast)."""
    return _apply2(0, y, x)


def hypot(x, y):
    """``np.hypot(x, y)`` computed by the C library's ``hypot`` (float64, broadcast)."""
    return _apply2(1, x, y)


def wrap_angle(a):
    """``a`` wrapped to (-pi, pi] as ``np.angle(np.exp(1j * a))`` gives it: atan2(sin a, cos a)."""
    return _apply(5, a)


def matmul_in_order(a, b) -> np.ndarray:
    """``a @ b`` over the last two axes (batched, broadcast) as elementwise products summed over
    the inner index left to right: one operation order, so the same floats on every CPU (numpy's
    ``@`` runs an OpenBLAS kernel chosen per CPU). For the small (3 x 3, 3 x 1) products of the
    Python-side physics; a matrix-vector product is ``matmul_in_order(A, v[..., None])[..., 0]``."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.ndim < 2 or b.ndim < 2 or a.shape[-1] != b.shape[-2]:
        raise ValueError(f"matmul_in_order: shapes {a.shape} and {b.shape} do not chain")
    out = a[..., :, 0:1] * b[..., 0:1, :]
    for j in range(1, a.shape[-1]):
        out = out + a[..., :, j:j + 1] * b[..., j:j + 1, :]
    return out


def inverse_in_order(a: np.ndarray) -> np.ndarray:
    """The inverse of a small square matrix by Gauss-Jordan elimination with partial pivoting
    (the first largest pivot), in Python floats (IEEE double, no fused multiply-add): one
    operation order, so one result, whatever the CPU. ``ValueError`` if ``a`` is singular."""
    a = np.asarray(a, dtype=float)
    n = a.shape[0]
    if a.shape != (n, n) or not np.isfinite(a).all():
        raise ValueError(f"inverse_in_order needs a finite square matrix, got shape {a.shape}")
    m = [[float(v) for v in a[i]] + [1.0 if j == i else 0.0 for j in range(n)] for i in range(n)]
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(m[r][c]))
        if m[p][c] == 0.0:
            raise ValueError(f"inverse_in_order: the matrix is singular (no pivot in column {c})")
        m[c], m[p] = m[p], m[c]
        piv = m[c][c]
        m[c] = [v / piv for v in m[c]]
        for r in range(n):
            f = m[r][c]
            if r != c and f != 0.0:
                m[r] = [v - f * w for v, w in zip(m[r], m[c])]
    return np.array([row[n:] for row in m])
