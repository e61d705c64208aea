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
            bend = np.cross(a, np.array(axis, float))
            bend /= np.linalg.norm(bend)
            reach = np.clip(((shape - base) @ a) / length, 0, 1)  # 0 at the limb's root, 1 at its tip
            angle = amp * np.sin(2 * np.pi * t[k, 0] + phase) * w * reach
            p = base + _rotate(p - base, bend, angle)
        out[k] = p + np.array([0.0, 0.0, 0.05 * np.sin(4 * np.pi * t[k, 0])])
    return out, faces


def torus(n: int = 32, m: int = 12, major: float = 1.0, minor: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """A closed genus-1 torus about the z axis: ``vertices (n m, 3)``, ``faces (2 n m, 3)`` (outward)."""
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    a, b = 2 * np.pi * i.ravel() / n, 2 * np.pi * j.ravel() / m
    v = np.stack([(major + minor * np.cos(b)) * np.cos(a), (major + minor * np.cos(b)) * np.sin(a),
                  minor * np.sin(b)], -1)  # fmt: skip
    k = lambda x, y: (x % n) * m + (y % m)  # noqa: E731
    x, y = i.ravel(), j.ravel()
    f = np.concatenate([np.stack([k(x, y), k(x + 1, y), k(x + 1, y + 1)], 1),
                        np.stack([k(x, y), k(x + 1, y + 1), k(x, y + 1)], 1)])  # fmt: skip
    return v, f.astype(np.int64)


def multi_part_creature(frames: int = 64, subdivisions: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """``creature`` with parts as artists make them: two eyes (small closed spheres) that ride
    on its head, and a detached ring (a torus: genus 1) spinning and bobbing over its back.
    Four connected components; vertices ``(T, V, 3)`` and faces ``(F, 3)``."""
    body, faces = creature(frames, subdivisions)
    head = np.argmax(body[0] @ np.array([1.0, 0.0, 0.8]))  # the head's tip: the eyes follow it
    ev, ef = icosphere(2)
    parts, part_faces, count = [body], [faces], len(body[0])
    for side in (1, -1):
        offset = np.array([-0.12, 0.14 * side, 0.02])
        parts.append(body[:, head][:, None, :] + offset + 0.07 * ev[None])
        part_faces.append(ef + count)
        count += len(ev)
    rv, rf = torus(40, 10, 0.45, 0.08)
    t = np.arange(frames) / 32.0
    spin = 2 * np.pi * t / 2
    ring = np.empty((frames, len(rv), 3))
    for k in range(frames):
        c, s = np.cos(spin[k]), np.sin(spin[k])
        tilt = _rotate(rv, np.array([1.0, 0.0, 0.0]), np.full(len(rv), 0.5))  # tilted, so it shows its hole
        ring[k] = tilt @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) + [
            -0.2,
            0.0,
            1.1 + 0.1 * np.sin(4 * np.pi * t[k]),
        ]
    parts.append(ring)
    part_faces.append(rf + count)
    return np.concatenate(parts, axis=1), np.concatenate(part_faces)


def double_torus(frames: int = 32, cells: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """An animated genus-2 surface: a plate with two holes (the boundary of a voxel solid,
    ``cells`` voxels per unit, rounded by Taubin smoothing), bending and twisting over time.
    Vertices ``(T, V, 3)`` and faces ``(F, 3)`` of one closed piece."""
    w, h, d = 6 * cells, 3 * cells, cells  # the plate, in voxels
    solid = np.zeros((w + 2, h + 2, d + 2), bool)
    solid[1:-1, 1:-1, 1:-1] = True
    for x0 in (cells, 4 * cells):  # two square holes through the plate
        solid[1 + x0 : 1 + x0 + cells, 1 + cells : 1 + 2 * cells, :] = False
    index: dict[tuple[int, int, int], int] = {}
    quads = []
    for axis in range(3):
        step = np.eye(3, dtype=int)[axis]
        a, b = np.eye(3, dtype=int)[(axis + 1) % 3], np.eye(3, dtype=int)[(axis + 2) % 3]
        inside = solid & ~np.roll(solid, -1, axis)  # a filled voxel whose + neighbour is empty
        outside = ~solid & np.roll(solid, -1, axis)
        for cells_, flip in ((inside, False), (outside, True)):
            for p in np.argwhere(cells_):
                o = p + step  # the face lies on the voxel's + side
                ring = [o, o + a, o + a + b, o + b]
                if flip:
                    ring = ring[::-1]
                quads.append([index.setdefault((int(q[0]), int(q[1]), int(q[2])), len(index)) for q in ring])
    q = np.array(quads)
    faces = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]).astype(np.int64)
    v = np.array(list(index), float) / cells
    v -= v.mean(axis=0)
    nb: list[set[int]] = [set() for _ in range(len(v))]
    for f in faces:
        for x in range(3):
            nb[f[x]].update((f[(x + 1) % 3], f[(x + 2) % 3]))
    ring_ = [np.array(sorted(s)) for s in nb]
    for k in range(40):  # Taubin smoothing: rounds the voxel steps without shrinking much
        lam = 0.5 if k % 2 == 0 else -0.53
        v = v + lam * (np.array([v[r].mean(axis=0) for r in ring_]) - v)
    t = np.arange(frames)[:, None] / 16.0
    out = np.empty((frames, *v.shape))
    for k in range(frames):
        bend = 0.25 * np.sin(2 * np.pi * t[k, 0])
        twist = 0.3 * np.sin(2 * np.pi * t[k, 0] + 1.0) * v[:, 0] / 3
        p = _rotate(v, np.array([1.0, 0.0, 0.0]), twist)
        p[:, 2] += bend * p[:, 0] ** 2
        out[k] = p
    return out, faces
