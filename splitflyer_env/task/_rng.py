"""Per-world random streams, so that world i of a batch draws exactly what a single env would.

The flight rig draws all sensor noise from one ``numpy.random.Generator`` per call, as one
(N, ...) block. A batch of N worlds fed from one shared generator would give world i different
noise than a single env with the same seed, so the envs hand the rig a :class:`PerWorldNormal`
instead: row i of every block comes from world i's own stream (SplitMix64 + Box-Muller, compiled),
keyed from that world's ``numpy.random.Generator`` at every reset.

The rig's draws are world-first blocks: ``standard_normal((N, ...))`` at every measure and control
period, ``standard_normal((k, ...))`` for the k worlds being reset (the env announces them with
:meth:`PerWorldNormal.resetting`). Any other call raises ``RuntimeError`` rather than silently
sharing a stream between worlds.
"""

from __future__ import annotations

import math
from contextlib import contextmanager

import numpy as np

from .._jit import jit

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0  # 2^-53

_jit = jit()


@_jit
def _next_u64(state, w):
    s = state[w] + _GAMMA
    state[w] = s
    z = (s ^ (s >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@_jit
def fill_row(state, w, out, base, m):
    """``out[base:base + m]`` (1-D) <- the next ``m`` standard normals of world ``w``'s stream.

    Box-Muller on pairs of 53-bit uniforms; an odd ``m`` discards the last sine term. The one
    definition of a world's draw: :func:`fill_normals` and the compiled kernels that draw their
    own noise (the rig's control period and mocap sample) call it, so they give the same floats.
    """
    i = 0
    while i < m:
        u1 = 1.0 - (_next_u64(state, w) >> _S11) * _INV53  # (0, 1]
        u2 = (_next_u64(state, w) >> _S11) * _INV53
        r = math.sqrt(-2.0 * math.log(u1))
        out[base + i] = r * math.cos(2.0 * math.pi * u2)
        if i + 1 < m:
            out[base + i + 1] = r * math.sin(2.0 * math.pi * u2)
        i += 2


@_jit
def fill_normals(state, rows, block):
    """Row j of ``block`` (C-contiguous, k = len(rows) rows along axis 0) <- standard normals from
    world ``rows[j]``'s stream (:func:`fill_row`)."""
    out = block.reshape(block.size)
    k = rows.shape[0]
    m = out.shape[0] // k
    for j in range(k):
        fill_row(state, rows[j], out, j * m, m)


class PerWorldNormal(np.random.Generator):
    """A ``Generator`` whose normal draws come row-by-row from per-world streams.

    Only ``standard_normal`` and ``normal`` with a world-first ``size`` are per-world; the
    selected rows are all worlds, or the worlds announced by :meth:`resetting`.
    """

    def __init__(self, num_worlds: int):
        super().__init__(np.random.PCG64(0))
        self.num_worlds = int(num_worlds)
        self.state = np.zeros(self.num_worlds, dtype=np.uint64)
        self._all = np.arange(self.num_worlds, dtype=np.int64)
        self._rows = self._all

    # pickling / copy.deepcopy: numpy's Generator reduces to a plain Generator, which would drop
    # the per-world streams; rebuild this class with its streams and its parent's bit generator
    def __reduce__(self):
        return (_rebuild_per_world_normal, (self.num_worlds,), self.__getstate__())

    def __getstate__(self):
        return {"bit_generator": self.bit_generator.state, "state": self.state.copy(), "rows": self._rows.copy()}

    def __setstate__(self, state) -> None:
        self.bit_generator.state = state["bit_generator"]
        self.state[...] = state["state"]
        rows = np.asarray(state["rows"], dtype=np.int64)
        self._rows = self._all if np.array_equal(rows, self._all) else np.ascontiguousarray(rows)

    def streams(self) -> np.ndarray | None:
        """The (N,) stream states, for a kernel that draws world w's next block row itself
        (:func:`fill_row`, the same floats as a world-first block drawn here); None inside
        :meth:`resetting`, where only the announced worlds may draw."""
        return self.state if self._rows is self._all else None

    def seed_worlds(self, worlds: np.ndarray, keys) -> None:
        """Restart the streams of ``worlds`` at the given 64-bit keys."""
        self.state[worlds] = np.asarray(keys, dtype=np.uint64)

    @contextmanager
    def resetting(self, worlds: np.ndarray):
        """Within the block, world-first draws cover only ``worlds`` (the rig's reset draws)."""
        self._rows = np.ascontiguousarray(worlds, dtype=np.int64)
        try:
            yield self
        finally:
            self._rows = self._all

    def normals(self, rows, shape: tuple) -> np.ndarray:
        """(len(rows), *shape) standard normals, row j from world ``rows[j]``'s stream."""
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        out = np.empty((rows.shape[0], *shape))
        if out.size:
            fill_normals(self.state, rows, out)
        return out

    def _block(self, size) -> np.ndarray:
        rows = self._rows
        if type(size) is tuple and size and size[0] == rows.shape[0]:
            out = np.empty(size)
        else:
            if size is None:
                raise RuntimeError("PerWorldNormal needs a world-first size, got a scalar draw")
            shape = (size,) if isinstance(size, (int, np.integer)) else tuple(int(s) for s in size)
            if not shape or shape[0] != rows.shape[0]:
                raise RuntimeError(
                    f"PerWorldNormal got a draw of shape {shape} but {rows.shape[0]} worlds are selected: "
                    "the rig's random draws must be world-first blocks"
                )
            out = np.empty(shape)
        if out.size:
            fill_normals(self.state, rows, out)
        return out

    def standard_normal(self, size=None, dtype=np.float64, out=None):
        rows = self._rows
        if out is None and type(size) is tuple and dtype is np.float64 and size[0] == rows.shape[0]:
            # the rig's hot path: a world-first block of standard normals
            block = np.empty(size)
            fill_normals(self.state, rows, block)
            return block
        if out is not None:
            out[...] = self._block(out.shape)
            return out
        if dtype is np.float64:
            return self._block(size)
        return self._block(size).astype(dtype)

    def normal(self, loc=0.0, scale=1.0, size=None):
        return loc + scale * self._block(size)


def _rebuild_per_world_normal(num_worlds: int) -> PerWorldNormal:
    return PerWorldNormal(num_worlds)


@_jit
def gust_step(state, wind_const, gust, gust_std, decay, wind):
    """Ornstein-Uhlenbeck gusts per world: ``gust = decay gust + sqrt(1 - decay^2) std n``.

    ``state`` holds each world's gust stream; ``wind = wind_const + gust`` (N, 3), m/s.
    """
    drive = math.sqrt(max(0.0, 1.0 - decay * decay))
    for w in range(wind.shape[0]):
        s = gust_std[w]
        if s > 0.0:
            for i in range(3):
                u1 = 1.0 - (_next_u64(state, w) >> _S11) * _INV53
                u2 = (_next_u64(state, w) >> _S11) * _INV53
                n = math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)
                gust[w, i] = decay * gust[w, i] + drive * s * n
        for i in range(3):
            wind[w, i] = wind_const[w, i] + gust[w, i]
