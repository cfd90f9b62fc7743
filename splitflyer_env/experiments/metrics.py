"""Flight metrics of the paper's experiments, on logged arrays (time along axis 0, SI units).

All functions take plain arrays and an optional boolean ``mask`` selecting the samples that
count (e.g. "in flight"); they return floats (or arrays with one value per world when the
inputs carry a trailing world axis, see each docstring).
"""

from __future__ import annotations

import numpy as np

from .. import libm


def _mask(mask, n: int) -> np.ndarray:
    if mask is None:
        return np.ones(n, dtype=bool)
    m = np.asarray(mask, dtype=bool)
    if m.shape != (n,):
        raise ValueError(f"mask must have shape ({n},), got {m.shape}")
    if not m.any():
        raise ValueError("mask selects no samples")
    return m


def rms_tracking_error(position, reference, mask=None) -> tuple[float, float]:
    """RMS horizontal (norm of the x, y error) and vertical position errors, m.

    ``position``, ``reference``: (T, 3) arrays of the same times.
    """
    p, r = np.asarray(position, dtype=float), np.asarray(reference, dtype=float)
    if p.shape != r.shape or p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"position and reference must both be (T, 3), got {p.shape} and {r.shape}")
    m = _mask(mask, p.shape[0])
    e = p[m] - r[m]
    return float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1)))), float(np.sqrt(np.mean(e[:, 2] ** 2)))


def active_fraction(active, mask=None) -> float:
    """Fraction of the selected samples in which ``active`` (T,) is true."""
    a = np.asarray(active, dtype=bool)
    m = _mask(mask, a.shape[0])
    return float(np.mean(a[m]))


def _power_spectrum(x: np.ndarray, dt: float, nfft: int) -> tuple[np.ndarray, np.ndarray]:
    x = x - x.mean(axis=0)
    spec = np.abs(np.fft.rfft(x * np.hanning(x.shape[0])[:, None], n=nfft, axis=0)) ** 2
    return np.fft.rfftfreq(nfft, dt), spec.sum(axis=1)


def dominant_frequency(signal, dt: float, mask=None, f_min: float = 0.05, f_max: float = 5.0) -> float:
    """Frequency (Hz) of the largest peak of the power spectrum of ``signal`` (T,) or (T, k).

    The selected samples (``mask`` should be one contiguous stretch) are de-meaned and
    Hann-windowed; the power of the k channels is summed; the peak is searched in
    [f_min, f_max] and refined by parabolic interpolation on the log power. ``signal`` may also
    be a list of such arrays (with ``mask`` a list of masks or None): their power spectra are
    summed, giving the dominant frequency over several flights.
    """
    signals = signal if isinstance(signal, (list, tuple)) else [signal]
    masks = mask if isinstance(mask, (list, tuple)) else [mask] * len(signals)
    if len(masks) != len(signals):
        raise ValueError(f"got {len(signals)} signals but {len(masks)} masks")
    xs = []
    for sig, m in zip(signals, masks):
        x = np.asarray(sig, dtype=float)
        if x.ndim == 1:
            x = x[:, None]
        xs.append(x[_mask(m, x.shape[0])])
    n = max(x.shape[0] for x in xs)
    nfft = 1 << (max(n, 2) * 4 - 1).bit_length()  # zero-pad for a finer grid: the power of 2 >= 4 n
    power = 0.0
    for x in xs:
        freqs, p = _power_spectrum(x, dt, nfft)
        power = power + p / max(x.shape[0], 1)
    band = np.flatnonzero((freqs >= f_min) & (freqs <= f_max))
    if band.size == 0:
        raise ValueError(f"no frequency bin in [{f_min}, {f_max}] Hz for {n} samples at dt={dt}")
    k = band[np.argmax(power[band])]
    if 0 < k < len(power) - 1:
        a, b, c = libm.log(power[k - 1 : k + 2] + 1e-300)
        denom = a - 2 * b + c
        shift = 0.5 * (a - c) / denom if denom != 0 else 0.0
        return float(freqs[k] + np.clip(shift, -0.5, 0.5) * (freqs[1] - freqs[0]))
    return float(freqs[k])


def lag(follower, leader, dt: float, mask=None, max_lag: float = 3.0) -> float:
    """Delay (s) of ``follower`` behind ``leader``: the shift maximising their cross-correlation.

    Both (T,) or (T, k) (channels summed), de-meaned over the selected samples; shifts from 0
    to ``max_lag`` are searched (``follower(t) ~ leader(t - lag)``), refined parabolically.
    """
    f, ld = np.asarray(follower, dtype=float), np.asarray(leader, dtype=float)
    if f.shape != ld.shape:
        raise ValueError(f"follower and leader must have the same shape, got {f.shape} and {ld.shape}")
    if f.ndim == 1:
        f, ld = f[:, None], ld[:, None]
    m = _mask(mask, f.shape[0])
    f = f[m] - f[m].mean(axis=0)
    ld = ld[m] - ld[m].mean(axis=0)
    n = f.shape[0]
    shifts = np.arange(0, min(int(round(max_lag / dt)), n - 2) + 1)
    corr = np.array([np.sum(f[s:] * ld[: n - s]) / (n - s) for s in shifts])
    k = int(np.argmax(corr))
    if 0 < k < len(corr) - 1:
        a, b, c = corr[k - 1 : k + 2]
        denom = a - 2 * b + c
        shift = 0.5 * (a - c) / denom if denom != 0 else 0.0
        return float((shifts[k] + np.clip(shift, -0.5, 0.5)) * dt)
    return float(shifts[k] * dt)


def airborne(height, threshold: float = 0.1) -> np.ndarray:
    """(T,) or (T, k) bool: the vehicle is above ``threshold`` m."""
    return np.asarray(height, dtype=float) > threshold


def longest_true_run(flags, dt: float) -> float:
    """Duration (s) of the longest stretch of consecutive true samples of ``flags`` (T,)."""
    f = np.concatenate([[False], np.asarray(flags, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(f.astype(int)))
    if edges.size == 0:
        return 0.0
    runs = edges[1::2] - edges[::2]
    return float(runs.max() * dt)


def simultaneous_airborne_time(heights, dt: float, threshold: float = 0.1) -> float:
    """Longest time (s) all vehicles are airborne together; ``heights`` (T, k) m."""
    h = np.asarray(heights, dtype=float)
    if h.ndim != 2:
        raise ValueError(f"heights must be (T, k), got {h.shape}")
    return longest_true_run(np.all(airborne(h, threshold), axis=1), dt)


__all__ = [
    "rms_tracking_error",
    "active_fraction",
    "dominant_frequency",
    "lag",
    "airborne",
    "longest_true_run",
    "simultaneous_airborne_time",
]
