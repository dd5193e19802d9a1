"""Embedding -> per-vertex colours: H = PCA₁(E), S = PCA₂(E), V = 1 (paper, Feature Embedding).

Each principal coordinate is mapped to [0,1] by min–max over the vertices (or between the
``percentile`` and ``100 − percentile`` quantiles, clipped, when outliers should not squeeze the
range), then linearly into ``hue_range`` / ``saturation_range``. The defaults keep hue below 0.8
so the two ends of the body (snout, tail tip) do not wrap around to the same red, and keep
saturation above 0.25 so no vertex turns pure white (invisible on a white background). Pass
``hue_range=(0, 1), saturation_range=(0, 1)`` for the literal paper mapping.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..errors import ConfigError


def principal_coordinates(E: np.ndarray, k: int = 2) -> np.ndarray:
    """(V,D) -> (V,k) coordinates on the top-k principal axes, each sign fixed so its skewness
    is non-negative (a deterministic choice, since PCA axes have arbitrary sign)."""
    E = np.asarray(E, dtype=np.float64)
    if E.ndim != 2 or E.shape[1] < k:
        raise ValueError(f"embedding must have shape (V,D) with D >= {k}, got {E.shape}")
    Ec = E - E.mean(0, keepdims=True)
    _, _, vt = np.linalg.svd(Ec, full_matrices=False)
    P = Ec @ vt[:k].T
    sign = np.where((P ** 3).sum(0) < 0, -1.0, 1.0)
    return P * sign[None, :]


def _unit_range(x: np.ndarray, percentile: float) -> np.ndarray:
    lo, hi = (x.min(), x.max()) if percentile <= 0 else np.percentile(x, [percentile, 100.0 - percentile])
    if hi - lo <= 0:
        return np.zeros_like(x)
    return np.clip((x - lo) / (hi - lo), 0.0, 1.0)


def _check_range(name: str, r: Sequence[float]) -> tuple:
    r = tuple(float(x) for x in r)
    if len(r) != 2 or not all(0.0 <= x <= 1.0 for x in r):
        raise ConfigError(f"{name} must be two numbers in [0,1], got {r}")
    return r


def embedding_to_colors(E, hue_range=(0.0, 0.8), saturation_range=(0.25, 1.0), percentile: float = 0.0) -> np.ndarray:
    """Per-vertex RGB colours from an embedding.

    Args:
        E: (V,D) embedding, D >= 2.
        hue_range, saturation_range: where the normalised PCA₁ / PCA₂ land in H / S.
        percentile: 0 = min–max normalisation; p > 0 = robust p..100−p quantile range, clipped.
    Returns:
        (V,3) float32 RGB in [0,1] with max(R,G,B) = 1 (HSV value 1).
    """
    if not 0.0 <= percentile < 50.0:
        raise ConfigError(f"percentile must be in [0, 50), got {percentile}")
    (h0, h1), (s0, s1) = _check_range("hue_range", hue_range), _check_range("saturation_range", saturation_range)
    P = principal_coordinates(E, 2)
    hsv = np.stack([h0 + (h1 - h0) * _unit_range(P[:, 0], percentile),
                    s0 + (s1 - s0) * _unit_range(P[:, 1], percentile),
                    np.ones(len(P))], axis=1)
    from skimage.color import hsv2rgb

    return np.clip(hsv2rgb(hsv), 0.0, 1.0).astype(np.float32)
