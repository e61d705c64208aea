"""How far a reconstruction is from the original: the RMS surface distance of DESIGN.md, and bpv.

RMS forward (``rms_f``) is the root mean square, over area-uniform samples of the original
surface M, of the distance to the exact closest point on the reconstruction R's triangles;
backward (``rms_b``) the same from R to M; ``rms`` their mean. Samples use a fixed seed and are
stratified along the surface (``surface_samples``).

Closest points are exact, not nearest-vertex approximations: the C core
(``_geometry.bvh_sqdist``) searches a bounding-volume hierarchy of the triangles, built once per mesh;
``MeshDistance.sqdist_reference`` is the brute-force numpy twin it is tested against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geovideo.codec.mesh import face_areas, split_quads
from geovideo.codec.remesh import _geometry, charts
from geovideo.codec.remesh.charts import grid_faces

DEFAULT_SAMPLES = 25_000  # per frame and side: tests/bench/eval.py measures the precision it gives


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def point_segment_sqdist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(_dot(p - a, ab) / np.maximum(_dot(ab, ab), 1e-300), 0.0, 1.0)
    d = p - (a + t[..., None] * ab)
    return _dot(d, d)


def point_triangle_sqdist(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Squared distance from points ``p (..., 3)`` to triangles ``a, b, c (..., 3)``
    (Ericson, *Real-Time Collision Detection*, 5.1.5: the Voronoi region of the closest
    feature, then its closest point). Degenerate triangles fall back to their edges."""
    p, a, b, c = np.broadcast_arrays(p, a, b, c)
    ab, ac, ap, bp, cp = b - a, c - a, p - a, p - b, p - c
    d1, d2, d3, d4, d5, d6 = _dot(ab, ap), _dot(ac, ap), _dot(ab, bp), _dot(ac, bp), _dot(ab, cp), _dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        s = va + vb + vc
        q = a + (vb / s)[..., None] * ab + (vc / s)[..., None] * ac  # inside the face
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        q = np.where(((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0))[..., None], b + w[..., None] * (c - b), q)
        w = d2 / (d2 - d6)
        q = np.where(((vb <= 0) & (d2 >= 0) & (d6 <= 0))[..., None], a + w[..., None] * ac, q)
        q = np.where(((d6 >= 0) & (d5 <= d6))[..., None], c, q)
        v = d1 / (d1 - d3)
        q = np.where(((vc <= 0) & (d1 >= 0) & (d3 <= 0))[..., None], a + v[..., None] * ab, q)
        q = np.where(((d3 >= 0) & (d4 <= d3))[..., None], b, q)
        q = np.where(((d1 <= 0) & (d2 <= 0))[..., None], a, q)
    out = _dot(p - q, p - q)
    n = np.cross(ab, ac)
    flat = _dot(n, n) <= 1e-24 * np.maximum(_dot(ab, ab) * _dot(ac, ac), 1e-300)
    if np.any(flat | ~np.isfinite(out)):
        bad = flat | ~np.isfinite(out)
        pb, ab_, bb, cb = p[bad], a[bad], b[bad], c[bad]
        out[bad] = np.minimum(
            np.minimum(point_segment_sqdist(pb, ab_, bb), point_segment_sqdist(pb, bb, cb)),
            point_segment_sqdist(pb, cb, ab_),
        )
    return out


class MeshDistance:
    """Exact distance from points to one triangle mesh ``vertices (V, 3)``, ``faces (F, 3)``;
    threads may query one at once."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.vertices, self.faces = np.asarray(vertices, dtype=np.float64), faces
        tri = self.triangles()
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        ext = np.maximum(np.maximum(a, b), c) - np.minimum(np.minimum(a, b), c)  # (F, 3) bounding boxes
        self.cell = float(np.median(np.maximum(np.maximum(ext[:, 0], ext[:, 1]), ext[:, 2])))  # a typical triangle
        self.tree = _geometry.bvh(tri)  # holds its own copy of the triangles, in leaf order

    def triangles(self) -> np.ndarray:
        """``(F, 3, 3)`` corner positions."""
        return np.ascontiguousarray(self.vertices[self.faces])

    def sqdist(self, points: np.ndarray) -> np.ndarray:
        """``(n,)`` squared distance from each of ``points (n, 3)`` to the closest triangle (C, BVH)."""
        points = np.asarray(points, dtype=np.float64)
        out = np.empty(len(points))
        if not len(points):
            return out
        span = 4 * self.cell  # 0 for a mesh collapsed to a point (a decode from no bytes): any order then
        key = np.floor((points - points.min(axis=0)) / span).astype(np.int64) if span > 0 else np.zeros_like(points)
        order = np.lexsort((key[:, 2], key[:, 1], key[:, 0]))  # neighbours in space queried one after another
        d = _geometry.bvh_sqdist(self.tree, np.ascontiguousarray(points[order]))
        out[order] = np.frombuffer(d, np.float64)
        return out

    def sqdist_reference(self, points: np.ndarray, chunk: int = 64) -> np.ndarray:
        """The same by brute force in numpy, every point against every triangle (small inputs)."""
        t = self.triangles()
        out = [point_triangle_sqdist(points[i : i + chunk, None], t[None, :, 0], t[None, :, 1], t[None, :, 2]).min(1)
               for i in range(0, len(points), chunk)]  # fmt: skip
        return np.concatenate(out) if out else np.zeros(0)


def surface_samples(
    vertices: np.ndarray, faces: np.ndarray, count: int, seed: int = 0, order: np.ndarray | None = None
) -> np.ndarray:
    """``(count, 3)`` area-uniform random points on a triangle mesh (fixed ``seed``), stratified:
    the faces laid end to end in ``order`` (by default ``spatial_order``'s), their area cut into
    ``count`` equal strata and one uniform point drawn in each. Each point is uniform on its
    stratum, so a mean over them estimates the surface's mean without bias, and with less
    variance than independent points: neighbours in the order are neighbours on the surface."""
    rng = np.random.default_rng(seed)
    if order is None:
        order = spatial_order(vertices, faces)
    faces = faces[order]
    cdf = np.cumsum(face_areas(vertices, faces))
    u = (np.arange(count) + rng.random(count)) / max(count, 1)
    f = np.minimum(np.searchsorted(cdf, u * cdf[-1], side="right"), len(faces) - 1)
    r1, r2 = np.sqrt(rng.random(count)), rng.random(count)
    a, b, c = (vertices[faces[f, k]] for k in range(3))
    return (1 - r1)[:, None] * a + (r1 * (1 - r2))[:, None] * b + (r1 * r2)[:, None] * c


def spatial_order(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The faces' order along a Morton (Z-order) curve through their centroids, quantized to
    2^10 cells a side of the bounding box: a path that stays near where it has been."""
    v = np.asarray(vertices, np.float64)
    centroids = v[faces[:, 0]] + v[faces[:, 1]] + v[faces[:, 2]]
    lo, span = centroids.min(axis=0), np.ptp(centroids, axis=0)
    cells = (centroids - lo) / np.where(span > 0, span, 1.0) * 1023
    return np.argsort(_morton(cells.astype(np.uint32)), kind="stable")


def _morton(cells: np.ndarray) -> np.ndarray:
    """``(n,)`` uint32 codes of ``(n, 3)`` 10-bit cells: their bits interleaved, x lowest."""
    code = np.zeros(len(cells), np.uint32)
    for axis in range(3):
        x = cells[:, axis].astype(np.uint32)
        for shift, mask in ((16, 0x030000FF), (8, 0x0300F00F), (4, 0x030C30C3), (2, 0x09249249)):
            x = (x | (x << np.uint32(shift))) & np.uint32(mask)  # two zero bits after each bit, in four steps
        code |= x << np.uint32(axis)
    return code


@dataclass
class FrameError:
    rms_f: float
    rms_b: float
    diagonal: float

    @property
    def rms(self) -> float:
        return 0.5 * (self.rms_f + self.rms_b)


class OriginalFrame:
    """One frame of the original mesh, ready to be compared with reconstructions."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, samples: int = DEFAULT_SAMPLES, seed: int = 0):
        self.faces, self.order = faces, spatial_order(vertices, faces)
        self.points = surface_samples(vertices, faces, samples, seed, self.order)
        self.distance = MeshDistance(vertices, faces)
        self.diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
        self.samples, self.seed = samples, seed

    def compare(self, vertices: np.ndarray, faces: np.ndarray, order: np.ndarray | None = None) -> FrameError:
        """Forward and backward RMS against the reconstruction ``vertices``, ``faces``, whose
        samples are stratified along ``order``: by default the original's where it has the
        original's faces, else ``spatial_order``'s."""
        rms_f = np.sqrt(MeshDistance(vertices, faces).sqdist(self.points).mean())
        if order is None and (
            faces is self.faces or (faces.shape == self.faces.shape and np.array_equal(faces, self.faces))
        ):
            order = self.order
        points = surface_samples(vertices, faces, self.samples, self.seed + 1, order)
        rms_b = np.sqrt(self.distance.sqdist(points).mean())
        return FrameError(float(rms_f), float(rms_b), self.diagonal)

    def compare_grid(self, grid: np.ndarray, labels: np.ndarray | None = None) -> FrameError:
        """The same against a geometry image ``grid (N, N, 3)``, quads split on the shorter
        diagonal; in a multi-chart video (``labels``, ``charts.labels``) those within one tile."""
        faces = split_quads(grid)
        faces = faces if labels is None else grid_faces(faces, labels)
        return self.compare(
            grid.reshape(-1, 3).astype(np.float64), faces, np.arange(len(faces))
        )  # raster order: a path too


def surface_rms(m_vertices, m_faces, r_vertices, r_faces, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> FrameError:
    """RMS surface distance between two triangle meshes (one frame)."""
    return OriginalFrame(m_vertices, m_faces, samples, seed).compare(r_vertices, r_faces)


def remeshing_error(
    seq,
    frames: np.ndarray,
    which: np.ndarray | None = None,
    samples: int = DEFAULT_SAMPLES,
    tiles: np.ndarray | None = None,
    origin: np.ndarray | None = None,
) -> list[FrameError]:
    """RMS between the original frames ``which`` (all by default) and geometry images ``frames``
    (of a multi-chart video when ``tiles`` are given; measured from ``origin`` where the clip
    has one, ``GeometryVideo.origin``)."""
    which = np.arange(seq.frames) if which is None else which
    labels = None if tiles is None else charts.labels(tiles, frames.shape[1])
    out = []
    for t in which:
        ref = OriginalFrame(seq.vertices[t], seq.faces, samples)
        grid = frames[t] if origin is None or not np.any(origin) else np.asarray(frames[t], np.float64) + origin
        out.append(ref.compare_grid(grid, labels))
    return out
