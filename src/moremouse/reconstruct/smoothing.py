"""Smoothing a keypoint trajectory over time: a zero-phase Savitzky–Golay filter that tolerates gaps.

:class:`SavitzkyGolay` replaces every sample by the value at its own time of the polynomial of
degree ``degree`` fitted by least squares to the samples of a centred window of ``window`` samples
(``window // 2`` on each side). The window is symmetric, so the filter has no lag (zero phase).

* Where every sample of the window is finite, this is the classic Savitzky–Golay filter (the same
  numbers as ``scipy.signal.savgol_filter`` away from the ends).
* Missing samples (NaN: a failed frame, a keypoint that was not estimated) are left out of the fit,
  and so are samples past the ends of the trajectory: the fit uses the finite samples of the window
  that exist. With fewer than ``degree + 1`` of them the degree is lowered to their count minus one
  (one sample: its own value).
* A missing sample stays missing: the filter never fills a gap.
* A polynomial of degree ``degree`` or less (a constant, a uniform motion) comes out unchanged.

Samples are taken to be equally spaced in time and given in time order: the first axis of the
array is time. With ``stride=N`` a run's samples are N video frames apart, so the window spans
``window * N`` video frames.

Defaults: ``window=7``, ``degree=2``. With every sample present, its half-power (-3 dB) frequency
is about 0.16 cycles per sample (4.8 Hz at 30 frames/s, 16 Hz at 100 frames/s) and it divides the
variance of white noise by 3 (:meth:`SavitzkyGolay.describe` computes both).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict

import numpy as np

from ..errors import ConfigError, InputError

#: samples filtered at once (bounds the memory of the windows: CHUNK x columns x window floats)
CHUNK = 4096


@dataclass(frozen=True)
class SavitzkyGolay:
    """Zero-phase, NaN-tolerant Savitzky–Golay smoothing along the first axis (see module doc)."""

    window: int = 7
    degree: int = 2

    def __post_init__(self) -> None:
        w, d = self.window, self.degree
        if isinstance(w, bool) or not isinstance(w, (int, np.integer)) or w < 3 or w % 2 == 0:
            raise ConfigError(f"smoothing window must be an odd number of samples >= 3, got {w!r}")
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or not 0 <= d < w:
            raise ConfigError(f"smoothing degree must be an integer in [0, window - 1] = [0, {w - 1}], got {d!r}")

    def gains(self) -> Dict[str, float]:
        """Of the full-window filter: its half-power frequency (cycles per sample) and the factor
        by which it divides the variance of white noise."""
        from scipy.signal import freqz, savgol_coeffs

        c = savgol_coeffs(self.window, self.degree)
        f, h = freqz(c, worN=8192)
        below = np.nonzero(np.abs(h) ** 2 < 0.5)[0]
        half_power = float(f[below[0]] / (2 * np.pi)) if len(below) else 0.5
        return {"half_power_cycles_per_sample": round(half_power, 4),
                "white_noise_variance_divided_by": round(float(1.0 / np.sum(c ** 2)), 3)}

    def describe(self) -> Dict[str, Any]:
        """The filter and its parameters, as written into the smoothed outputs."""
        return {"filter": "savitzky_golay", "window": int(self.window), "degree": int(self.degree),
                "phase": "zero (centred window)", "axis": "time, one sample per frame of the run, in order",
                "missing": "NaN samples and samples past the ends are left out of each fit; a NaN sample stays NaN",
                **self.gains()}

    def __call__(self, x: Any) -> np.ndarray:
        """``x`` (T, ...) float, time first -> the smoothed array of the same shape (float64)."""
        a = np.asarray(x, dtype=np.float64)
        if a.ndim == 0:
            raise InputError("smoothing needs an array whose first axis is time, got a scalar")
        if np.isinf(a).any():
            raise InputError("smoothing: the trajectory holds infinite values (use NaN for missing samples)")
        flat = a.reshape(len(a), -1)
        out = np.full_like(flat, np.nan)
        for s in range(0, len(flat), CHUNK):
            out[s:s + CHUNK] = self._chunk(flat, s, min(s + CHUNK, len(flat)))
        return out.reshape(a.shape)

    def _chunk(self, flat: np.ndarray, start: int, stop: int) -> np.ndarray:
        """Filtered samples ``start:stop`` of ``flat`` (T, C)."""
        h = self.window // 2
        T, C = flat.shape
        lo, hi = max(start - h, 0), min(stop + h, T)
        padded = np.full((stop - start + 2 * h, C), np.nan)
        padded[lo - (start - h):hi - (start - h)] = flat[lo:hi]
        win = np.lib.stride_tricks.sliding_window_view(padded, self.window, axis=0)  # (n, C, W)
        have = np.isfinite(win)
        vals = np.where(have, win, 0.0)
        count = have.sum(-1)
        centre = np.isfinite(flat[start:stop])
        out = np.full((stop - start, C), np.nan)
        todo = centre.copy()
        u = np.arange(-h, h + 1, dtype=np.float64) / h  # offsets scaled to [-1, 1] (conditioning)
        for deg in range(int(self.degree), -1, -1):
            sel = todo & (count >= deg + 1)
            if not sel.any():
                continue
            V = u[:, None] ** np.arange(deg + 1)  # (W, deg+1); value at the centre = coefficient 0
            m, v = have[sel].astype(np.float64), vals[sel]  # (E, W)
            G = np.einsum("ew,wi,wj->eij", m, V, V)
            b = np.einsum("ew,wi->ei", v, V)
            out[sel] = np.linalg.solve(G, b[..., None])[:, 0, 0]
            todo &= ~sel
        return out


__all__ = ["SavitzkyGolay"]
