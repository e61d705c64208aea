"""Stretch-adaptive triangulation of a geometry image (paper, Sect. 4.3; Algorithm 2 after
Bayazit 2019), in C (``c/_triangulate.c``, whose header comment explains the algorithm),
with the checks that make a triangulation valid and the dihedral-angle measure it improves.

``mesh.split_quads`` (each quad split on its shorter 3D diagonal) is the plain alternative.
Both give ``(F, 3)`` indices into the ``N * N`` pixels, counter-clockwise in (column, row).

One triangulation per GOF (of its middle frame) serves all its frames: per-frame
triangulations did not change the RMS measurably. It lowers the dihedral angle between
neighbouring faces against quads on uncoded frames, but where coding has already smoothed
the surface quads can score lower: the region grows long, thin triangles there. ``reach``
caps the edges' extent; no cap won everywhere, so the default is the paper's: no cap.
tests/bench/post.py prints its speed, RMS and dihedral angles.
"""

from __future__ import annotations

import numpy as np

from geovideo.codec.post import _triangulate

MAX_SIZE = 2048
REACH = 1 << 30


def triangulate(frame: np.ndarray, reach: int = REACH) -> np.ndarray:
    """``(F, 3) int32``: the greedy region-growing triangulation of ``frame (N, N, 3)``, no
    edge longer than ``reach`` pixels along a row or a column."""
    N = frame.shape[0]
    if frame.shape != (N, N, 3) or not 2 <= N <= MAX_SIZE:
        raise ValueError(f"frame must be (N, N, 3) with 2 <= N <= {MAX_SIZE}, got {frame.shape}")
    xyz = np.ascontiguousarray(frame, dtype=np.float32)
    return np.frombuffer(_triangulate.triangulate(xyz, N, int(reach)), dtype=np.int32).reshape(-1, 3)


def problems(faces: np.ndarray, size: int) -> list[str]:
    """What makes ``faces`` not a valid triangulation of the ``size`` x ``size`` grid (empty
    if none): unused pixels, faces not counter-clockwise in (column, row), an edge used twice
    in one direction (inconsistent orientation or overlap) or by more than two faces, or a
    total area other than the square's (with the rest, that means overlap or holes)."""
    out = []
    f = np.asarray(faces, dtype=np.int64)
    x, y = f % size, f // size
    area2 = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (y[:, 1] - y[:, 0]) * (x[:, 2] - x[:, 0])
    if (area2 <= 0).any():
        out.append(f"{int((area2 <= 0).sum())} faces are not counter-clockwise")
    if int(area2.sum()) != 2 * (size - 1) ** 2:
        out.append(f"total area {area2.sum() / 2} is not {(size - 1) ** 2}")
    unused = size * size - len(np.unique(f))
    if unused:
        out.append(f"{unused} pixels are in no face")
    half = np.stack([f, np.roll(f, -1, axis=1)], -1).reshape(-1, 2)
    key = half[:, 0] * size * size + half[:, 1]
    if len(np.unique(key)) != len(key):
        out.append("a directed edge is used twice (overlap or inconsistent orientation)")
    rev = half[:, 1] * size * size + half[:, 0]
    border = np.isin(key, rev, invert=True)  # edges with one face: must lie on the square's border
    a, b = half[border, 0], half[border, 1]
    on = ((a % size == b % size) & np.isin(a % size, [0, size - 1])) | (
        (a // size == b // size) & np.isin(a // size, [0, size - 1])
    )
    if not on.all():
        out.append(f"{int((~on).sum())} edges with one face lie inside the square (holes)")
    return out


def dihedral_angles(frame: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Radians between the normals of each pair of faces sharing an edge."""
    p = frame.reshape(-1, 3).astype(np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    V = len(p)
    half = np.stack([f, np.roll(f, -1, axis=1)], -1).reshape(-1, 2)
    face = np.repeat(np.arange(len(f)), 3)
    key = np.minimum(half[:, 0], half[:, 1]) * V + np.maximum(half[:, 0], half[:, 1])
    order = np.argsort(key, kind="stable")
    k, fo = key[order], face[order]
    pair = np.flatnonzero(k[1:] == k[:-1])
    cos = np.sum(n[fo[pair]] * n[fo[pair + 1]], axis=1)
    return np.arccos(np.clip(cos, -1, 1))
