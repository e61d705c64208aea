"""Built-in synthetic geometry videos: smooth, deterministic, no data files needed."""

from __future__ import annotations

import numpy as np


def wobbling_sphere(frames: int = 16, size: int = 64, seed: int = 0) -> np.ndarray:
    """``(frames, size, size, 3)`` float32: a sphere, parametrized by longitude and latitude,
    whose radius carries a few travelling waves, rotating and stretching slowly over time.

    Smooth in space and time like a real geometry video; ``seed`` varies the waves.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(frames, dtype=np.float64)[:, None, None] / 16.0
    v = np.linspace(0.0, np.pi, size)[None, :, None]
    u = np.linspace(0.0, 2.0 * np.pi, size)[None, None, :]
    r = np.ones((frames, size, size))
    for _ in range(4):
        a, m, n, w = rng.uniform(0.02, 0.12), rng.integers(1, 6), rng.integers(1, 5), rng.uniform(0.5, 2.0)
        r = r + a * np.sin(m * u + 2 * np.pi * w * t + rng.uniform(0, 6.3)) * np.sin(n * v) ** 2
    spin = u + 0.3 * np.sin(2 * np.pi * t / 4)
    xyz = np.stack([r * np.sin(v) * np.cos(spin), r * np.sin(v) * np.sin(spin), r * np.cos(v) * (1 + 0.1 * t)], -1)
    return xyz.astype(np.float32)
