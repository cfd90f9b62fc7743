"""The quadcopter's mixer inverse and product give the same floats on every CPU
(controllers.quad.mixer_inverse / mix_wrench / inverse_in_order).

``np.linalg.inv`` runs LAPACK on the OpenBLAS kernels numpy picks for the CPU, and a matmul runs
BLAS: with numpy's OpenBLAS the allocation matrix's inverse came out 1 ulp apart with its Haswell
and SkylakeX kernels, which moved the paper quadcopter flight (tests/test_estimator.py) by 1e-14 m
between machines."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from splitflyer_env import QuadParams
from splitflyer_env.controllers.quad import allocation_matrix, mix_wrench, mixer_inverse, quad_mixer
from splitflyer_env.libm import inverse_in_order

REPO = Path(__file__).resolve().parents[1]
# mixer_inverse(QuadParams()), computed once (Gauss-Jordan in plain floats: the same on every CPU)
WANT_HEX = ['0x1.0000000000000p-2', '0x1.0aaaaaaaaaaabp+3', '-0x1.0000000000000p-49', '0x1.4f507a980c577p+5',
            '0x1.0000000000000p-2', '-0x1.0aaaaaaaaaaabp+3', '0x1.0000000000000p-49', '0x1.4f507a980c578p+5',
            '0x1.0000000000000p-2', '0x0.0p+0', '0x1.0aaaaaaaaaaabp+3', '-0x1.4f507a980c578p+5',
            '0x1.0000000000000p-2', '-0x0.0p+0', '-0x1.0aaaaaaaaaaabp+3', '-0x1.4f507a980c578p+5']


def test_mixer_inverse_is_the_committed_floats_and_inverts():
    inv = mixer_inverse(QuadParams())
    assert [float(x).hex() for x in inv.ravel()] == WANT_HEX
    a = allocation_matrix(QuadParams())
    np.testing.assert_allclose(inv @ a, np.eye(4), atol=1e-15)
    np.testing.assert_allclose(inv, np.linalg.inv(a), rtol=1e-13, atol=1e-13)
    assert not inv.flags.writeable and mixer_inverse(QuadParams()) is inv  # cached, read-only
    q = QuadParams()
    other = mixer_inverse(q.replace(cw=q.cw.replace(torque_coeff=2 * q.torque_coeff),
                                    ccw=q.ccw.replace(torque_coeff=2 * q.torque_coeff)))
    assert not np.array_equal(other, inv)  # negative control: the params reach it


def _cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    line = next((ln for ln in text.splitlines() if ln.startswith("flags")), "")
    return set(line.split(":", 1)[-1].split())


def test_mixer_inverse_is_the_same_under_every_openblas_kernel():
    """Forced OpenBLAS kernels (those this CPU can run): the same mixer inverse and product bytes."""
    cores = ["Prescott", "Haswell"] + (["SkylakeX"] if "avx512f" in _cpu_flags() else [])
    code = ("import numpy as np; from splitflyer_env import QuadParams; "
            "from splitflyer_env.controllers.quad import mixer_inverse, quad_mixer; "
            "w = np.random.default_rng(0).normal(size=(5, 4)); "
            "print(mixer_inverse(QuadParams()).tobytes().hex(), quad_mixer(QuadParams(), w[:, 0], w[:, 1:]).tobytes().hex())")
    outs = set()
    for core in cores:
        env = {**os.environ, "OPENBLAS_CORETYPE": core, "PYTHONPATH": str(REPO)}
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
        assert r.returncode == 0, r.stderr
        outs.add(r.stdout.strip())
    assert len(outs) == 1, outs


def test_mix_wrench_is_the_product():
    rng = np.random.default_rng(1)
    w, inv = rng.normal(size=(7, 4)), mixer_inverse(QuadParams())
    np.testing.assert_allclose(mix_wrench(w, inv), w @ inv.T, rtol=1e-14, atol=1e-15)
    np.testing.assert_array_equal(quad_mixer(QuadParams(), w[:, 0], w[:, 1:]), mix_wrench(w, inv))
    # the motor thrusts realise the wrench they came from
    np.testing.assert_allclose(mix_wrench(w, inv) @ allocation_matrix(QuadParams()).T, w, atol=1e-12)


def test_inverse_in_order_inverts_and_refuses_bad_matrices():
    rng = np.random.default_rng(2)
    for n in (1, 3, 4, 6):
        a = rng.normal(size=(n, n)) + n * np.eye(n)
        np.testing.assert_allclose(inverse_in_order(a) @ a, np.eye(n), atol=1e-12)
    p = np.array([[0.0, 1.0], [1.0, 0.0]])  # needs a row swap (a zero first pivot)
    np.testing.assert_array_equal(inverse_in_order(p), p)
    with pytest.raises(ValueError, match="singular"):
        inverse_in_order(np.array([[1.0, 2.0], [2.0, 4.0]]))
    with pytest.raises(ValueError, match=r"finite square matrix, got shape \(2, 3\)"):
        inverse_in_order(np.ones((2, 3)))
    with pytest.raises(ValueError, match="finite square matrix"):
        inverse_in_order(np.array([[1.0, np.nan], [0.0, 1.0]]))
