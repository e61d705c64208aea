"""Sampling a parametrized sequence on an N x N grid, and what post-processing needs with it.

Pixel ``(row i, column j)`` sits at ``uv = (j, i) / (N - 1)``, so the outermost pixels lie
on the square's boundary, that is on the cut. Each pixel is a barycentric combination of
the three corners of the uv triangle containing it; all of them together make one sparse
``(N*N, V)`` matrix from mesh vertices to pixels, applied to every frame at once.

The perimeter runs counter-clockwise from pixel (0, 0): row 0 left to right, column N-1
upwards, row N-1 right to left, column 0 downwards; ``4 (N - 1)`` pixels. A perimeter
pixel's *partner* is the perimeter pixel at the same surface point on the other side of the
cut (``-1`` on the mesh's own boundary, which has no other side).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import sparse

from geovideo.codec.mesh.frames import Frames
from geovideo.codec.remesh.cut import Disk


@dataclass
class Sampler:
    """``matrix (N*N, V)``: pixels from mesh vertices; ``face (N, N)``: the original face
    each pixel lies in; ``fill`` (a ``charts.Fill``) the empty pixels of a multi-chart grid."""

    size: int
    matrix: sparse.csr_matrix
    face: np.ndarray | None
    fill: Any = None

    def sample(self, xyz: np.ndarray | Frames) -> np.ndarray:
        """Frames ``(T, N, N, 3) float32`` from mesh frames ``xyz (T, V, 3)``."""
        T, V, _ = xyz.shape
        out = np.empty((T, self.size, self.size, 3), dtype=np.float32)
        for t0 in range(0, T, 16):  # 16 frames at a time: float64 temporaries stay small on long clips
            part = xyz[t0 : t0 + 16]
            flat = np.moveaxis(part, 0, 1).reshape(V, -1)
            img = self.matrix @ flat
            if self.fill is not None:
                img = self.fill.apply(img)
            img = img.reshape(self.size, self.size, len(part), 3)
            out[t0 : t0 + len(part)] = np.moveaxis(img, 2, 0)
        return out

    def frames(self, xyz) -> Sampled:
        """The frames of mesh frames ``xyz (T, V, 3)`` (held or ``Frames``), sampled on demand."""
        return Sampled(self, xyz)


class Sampled(Frames):
    """A geometry video ``(T, N, N, 3) float32``: ``sampler``'s samples of mesh frames
    ``xyz``, made when asked for."""

    dtype = np.dtype(np.float32)

    def __init__(self, sampler: Sampler, xyz):
        self.sampler, self.xyz = sampler, xyz
        self.shape = (len(xyz), sampler.size, sampler.size, 3)

    def take(self, index: np.ndarray) -> np.ndarray:
        return self.sampler.sample(np.asarray(self.xyz[index]))


def rasterize(uv: np.ndarray, faces: np.ndarray, size: int, chunk: int = 20000) -> tuple[np.ndarray, np.ndarray]:
    """For each grid point, the face containing it and its barycentric coordinates:
    ``(N, N) int64`` and ``(N, N, 3)``. Points on shared edges go to the face where they are
    deepest inside; every point of the square is covered (``RuntimeError`` otherwise)."""
    P = uv * (size - 1)  # (V, 2) in pixel units: x = column, y = row
    best = np.full(size * size, -np.inf)
    face = np.full(size * size, -1, dtype=np.int64)
    bary = np.zeros((size * size, 3))
    for eps in (1e-9, 1e-6, 1e-3):
        todo = face < 0
        if not todo.any():
            break
        for f0 in range(0, len(faces), chunk):
            fi = np.arange(f0, min(f0 + chunk, len(faces)))
            t = P[faces[fi]]  # (n, 3, 2)
            lo = np.clip(np.ceil(t.min(axis=1) - eps), 0, size - 1).astype(np.int64)
            hi = np.clip(np.floor(t.max(axis=1) + eps), 0, size - 1).astype(np.int64)
            nx, ny = hi[:, 0] - lo[:, 0] + 1, hi[:, 1] - lo[:, 1] + 1
            count = np.maximum(nx, 0) * np.maximum(ny, 0)
            owner = np.repeat(np.arange(len(fi)), count)  # (m,) candidate -> face in chunk
            local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
            x = lo[owner, 0] + local % nx[owner]
            y = lo[owner, 1] + local // nx[owner]
            a, b, c = t[owner, 0], t[owner, 1], t[owner, 2]
            den = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
            l1 = ((x - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (y - a[:, 1])) / den
            l2 = ((b[:, 0] - a[:, 0]) * (y - a[:, 1]) - (x - a[:, 0]) * (b[:, 1] - a[:, 1])) / den
            lam = np.stack([1 - l1 - l2, l1, l2], axis=1)
            score = lam.min(axis=1)
            pix = y * size + x
            keep = (score >= -eps) & todo[pix]
            pix, score, lam, owner = pix[keep], score[keep], lam[keep], owner[keep]
            order = np.lexsort((score, pix))  # per pixel, the deepest candidate last
            last = np.r_[pix[order][1:] != pix[order][:-1], True]
            sel = order[last]
            better = score[sel] > best[pix[sel]]
            sel = sel[better]
            best[pix[sel]], face[pix[sel]], bary[pix[sel]] = score[sel], fi[owner[sel]], lam[sel]
    if (face < 0).any():
        raise RuntimeError(f"{int((face < 0).sum())} grid points lie in no uv triangle")
    bary = np.clip(bary, 0, None)
    bary /= bary.sum(axis=1, keepdims=True)
    return face.reshape(size, size), bary.reshape(size, size, 3)


def sampler(disk: Disk, uv: np.ndarray, size: int) -> Sampler:
    """The sparse sampling matrix of a parametrized disk on an N x N grid."""
    face, bary = rasterize(uv, disk.faces, size)
    corners = disk.faces[face.ravel()]  # (N*N, 3) disk vertices
    rows = np.repeat(np.arange(size * size), 3)
    to_disk = sparse.coo_matrix((bary.ravel(), (rows, corners.ravel())), (size * size, disk.lift.shape[0]))
    return Sampler(size, (to_disk.tocsr() @ disk.lift).tocsr(), disk.face_origin[face])


def perimeter(size: int) -> np.ndarray:
    """``(4 (N-1), 2)`` (row, column) of the perimeter pixels, counter-clockwise from (0, 0)."""
    n = size - 1
    k = np.arange(n)
    return np.concatenate([
        np.stack([np.zeros(n, int), k], 1), np.stack([k, np.full(n, n)], 1),
        np.stack([np.full(n, n), n - k], 1), np.stack([n - k, np.zeros(n, int)], 1),
    ])  # fmt: skip


def _perimeter_param(uv: np.ndarray) -> np.ndarray:
    """Position along the square's boundary in [0, 4), counter-clockwise from (0, 0)."""
    u, v = uv[:, 0], uv[:, 1]
    s = np.where(v <= 1e-12, u, np.where(u >= 1 - 1e-12, 1 + v, np.where(v >= 1 - 1e-12, 3 - u, 4 - v)))
    return np.where(s >= 4, 0.0, s)


def partners(disk: Disk, uv: np.ndarray, size: int) -> np.ndarray:
    """``(4 (N-1),) int64``: for each perimeter pixel, the perimeter index of the pixel at the
    same surface point across the cut (the nearest one to the exact point), ``-1`` where
    the boundary is the mesh's own."""
    loop, src = disk.boundary, disk.boundary_source
    B = len(loop)
    s = _perimeter_param(uv[loop])  # (B,), increasing from 0 (loop[0] sits on corner (0, 0))
    s_next = np.append(s[1:], 4.0)
    twin = {(int(src[k]), int(src[(k + 1) % B])): k for k in range(B)}
    other = np.array([twin.get((int(src[(k + 1) % B]), int(src[k])), -1) for k in range(B)])
    n = 4 * (size - 1)
    sp = np.arange(n) / (size - 1)  # each perimeter pixel's position
    k = np.clip(np.searchsorted(s, sp, side="right") - 1, 0, B - 1)
    tau = (sp - s[k]) / (s_next[k] - s[k])
    j = other[k]
    sj, sj_next = s[np.maximum(j, 0)], s_next[np.maximum(j, 0)]
    s_partner = sj + (1 - tau) * (sj_next - sj)  # the twin edge runs the other way
    out = np.rint(s_partner * (size - 1)).astype(np.int64) % n
    return np.where(j >= 0, out, -1)


def pixel_features(smp: Sampler, xyz: np.ndarray, faces: np.ndarray, per_vertex: np.ndarray) -> np.ndarray:
    """``(N, N) float32``: each pixel's feature content, interpolated from the corners of the
    original triangle it lies in with inverse-distance weights (Sect. 4.2.1; the pixel is
    on that triangle, so the paper's walk to the nearest triangle ends there)."""
    p = (smp.matrix @ xyz).reshape(smp.size, smp.size, 1, 3)
    corners = faces[smp.face]  # (N, N, 3)
    dist = np.linalg.norm(xyz[corners] - p, axis=-1)  # (N, N, 3)
    hit = dist < 1e-12
    w = np.where(hit.any(-1, keepdims=True), hit.astype(float), 1.0 / np.maximum(dist, 1e-300))
    return (np.sum(w * per_vertex[corners], -1) / np.sum(w, -1)).astype(np.float32)
