"""Input validation shared by the controllers: clear ``ValueError``s naming the bad value."""

from __future__ import annotations

import numpy as np


def batch(name: str, value, shape: tuple[int, ...], num_worlds: int, broadcast: bool = False) -> np.ndarray:
    """``value`` as float64 of shape (num_worlds, *shape); raises ``ValueError`` naming ``name``.

    With ``broadcast`` a single (*shape) value is repeated for every world.
    """
    arr = np.asarray(value, dtype=float)
    want = (num_worlds, *shape)
    if arr.shape != want:
        if broadcast and arr.shape == shape:
            arr = np.broadcast_to(arr, want)
        else:
            raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} contains a non-finite value {arr[tuple(bad)]!r} at index {tuple(bad.tolist())}")
    return arr


def world_index(worlds, num_worlds: int) -> np.ndarray:
    """Indices of the selected worlds (None: all; index array or boolean mask)."""
    if worlds is None:
        return np.arange(num_worlds)
    idx = np.asarray(worlds)
    if idx.dtype == np.bool_:
        if idx.shape != (num_worlds,):
            raise ValueError(f"world mask must have shape ({num_worlds},), got {idx.shape}")
        return np.flatnonzero(idx)
    idx = np.atleast_1d(idx).astype(int).reshape(-1)
    if np.any((idx < 0) | (idx >= num_worlds)):
        raise ValueError(f"world indices out of range 0..{num_worlds - 1}: {idx.tolist()}")
    return idx
