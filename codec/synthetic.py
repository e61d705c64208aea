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


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: ``vertices (V, 3) float64``, ``faces (F, 3) int64`` (outward, CCW);
    V = 10 * 4**subdivisions + 2."""
    p = (1 + 5**0.5) / 2
    v = np.array([[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0], [0, -1, p], [0, 1, p],
                  [0, -1, -p], [0, 1, -p], [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]], float)  # fmt: skip
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])  # fmt: skip
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(subdivisions):
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)  # (3F, 2)
        uniq, inv = np.unique(e[:, 0] * len(v) + e[:, 1], return_inverse=True)
        mid = v[uniq // len(v)] + v[uniq % len(v)]
        m = len(v) + inv.reshape(3, -1).T  # (F, 3): midpoints of edges 01, 12, 20
        v = np.concatenate([v, mid / np.linalg.norm(mid, axis=1, keepdims=True)])
        f = np.concatenate([np.stack([f[:, 0], m[:, 0], m[:, 2]], 1), np.stack([f[:, 1], m[:, 1], m[:, 0]], 1),
                            np.stack([f[:, 2], m[:, 2], m[:, 1]], 1), m])  # fmt: skip
    return v, f.astype(np.int64)


def _rotate(p: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: rotate points ``p (n, 3)`` about unit ``axis (3,)`` by ``angle (n,)``."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return p * c + np.cross(axis, p) * s + axis * (p @ axis)[:, None] * (1 - c)


def creature(frames: int = 64, subdivisions: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """A galloping four-legged creature with a neck and a wagging tail: ``vertices (T, V, 3)``
    and ``faces (F, 3)`` of a closed genus-0 mesh (10242 vertices at the default
    subdivision), deterministic and procedural. Limbs grow out of an ellipsoid and bend at
    their base with phase-shifted swings, so cut, parametrization and coding see the same
    kind of motion as real data (stretched limbs, articulated bending, a repeating gait)."""
    v0, faces = icosphere(subdivisions)
    # limbs: direction out of the body, length, angular half-width, bend axis, swing amplitude, phase
    limbs = [
        ((0.5, 0.35, -1.0), 1.3, 0.34, (0, 1, 0), 0.45, 0.0),  # front legs
        ((0.5, -0.35, -1.0), 1.3, 0.34, (0, 1, 0), 0.45, 0.5 * np.pi),
        ((-0.5, 0.35, -1.0), 1.3, 0.34, (0, 1, 0), 0.45, np.pi),  # hind legs
        ((-0.5, -0.35, -1.0), 1.3, 0.34, (0, 1, 0), 0.45, 1.5 * np.pi),
        ((-1.0, 0.0, 0.35), 0.8, 0.30, (0, 0, 1), 0.6, 0.25 * np.pi),  # tail, wagging sideways
        ((1.0, 0.0, 0.8), 0.55, 0.55, (0, 1, 0), 0.2, 0.75 * np.pi),  # neck and head, nodding
    ]
    body = v0 * np.array([1.3, 0.65, 0.6])
    shape = body.copy()
    weights, bases = [], []
    for d, length, width, _, _, _ in limbs:
        a = np.array(d) / np.linalg.norm(d)
        theta = np.arccos(np.clip(v0 @ a, -1, 1))
        w = np.clip(1 - (theta / width) ** 2, 0, None) ** 2  # smooth bump, 1 on the limb's axis
        shape += (length * w)[:, None] * a
        weights.append(w)
        bases.append(body[np.argmax(v0 @ a)])
    t = np.arange(frames)[:, None] / 32.0  # one stride every 32 frames
    out = np.empty((frames, *v0.shape))
    for k in range(frames):
        p = shape.copy()
        for (d, length, _, axis, amp, phase), w, base in zip(limbs, weights, bases):
            a = np.array(d) / np.linalg.norm(d)
            axis = np.cross(a, np.array(axis, float))
            axis /= np.linalg.norm(axis)
            reach = np.clip(((shape - base) @ a) / length, 0, 1)  # 0 at the limb's root, 1 at its tip
            angle = amp * np.sin(2 * np.pi * t[k, 0] + phase) * w * reach
            p = base + _rotate(p - base, axis, angle)
        out[k] = p + np.array([0.0, 0.0, 0.05 * np.sin(4 * np.pi * t[k, 0])])
    return out, faces
