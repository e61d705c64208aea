"""Built-in synthetic geometry videos: smooth, deterministic, no data files needed."""

from __future__ import annotations

import numpy as np


def _upsample_linear(a: np.ndarray, size: int) -> np.ndarray:
    """Bilinear interpolation of ``(T, n, n, 3)`` to ``(T, size, size, 3)``, corners kept."""
    n = a.shape[1]
    pos = np.linspace(0, n - 1, size)
    i0 = np.minimum(pos.astype(int), n - 2)
    w = (pos - i0)[None, :, None, None]
    a = a[:, i0] * (1 - w) + a[:, i0 + 1] * w
    w = w.reshape(1, 1, -1, 1)
    return a[:, :, i0] * (1 - w) + a[:, :, i0 + 1] * w


def wobbling_sphere(frames: int = 16, size: int = 64, seed: int = 0, facets: int | None = None) -> np.ndarray:
    """``(frames, size, size, 3)`` float32: a sphere, parametrized by longitude and latitude,
    whose radius carries a few travelling waves, rotating and stretching slowly over time.

    Smooth in space and time like a real geometry video; ``seed`` varies the waves. With
    ``facets``, the surface is evaluated on a ``facets`` x ``facets`` grid and interpolated
    bilinearly, so that it has the creases of a geometry image sampled from a mesh of about
    ``facets**2`` vertices (a real clip's high-frequency content).
    """
    n = facets or size
    rng = np.random.default_rng(seed)
    t = np.arange(frames, dtype=np.float64)[:, None, None] / 16.0
    v = np.linspace(0.0, np.pi, n)[None, :, None]
    u = np.linspace(0.0, 2.0 * np.pi, n)[None, None, :]
    r = np.ones((frames, n, n))
    for _ in range(4):
        a, m, k, w = rng.uniform(0.02, 0.12), rng.integers(1, 6), rng.integers(1, 5), rng.uniform(0.5, 2.0)
        r = r + a * np.sin(m * u + 2 * np.pi * w * t + rng.uniform(0, 6.3)) * np.sin(k * v) ** 2
    spin = u + 0.3 * np.sin(2 * np.pi * t / 4)
    xyz = np.stack([r * np.sin(v) * np.cos(spin), r * np.sin(v) * np.sin(spin), r * np.cos(v) * (1 + 0.1 * t)], -1)
    if facets:
        xyz = _upsample_linear(xyz, size)
    return xyz.astype(np.float32)
