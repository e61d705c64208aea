"""How far a reconstruction is from the original: the RMS surface distance of DESIGN.md, and bpv.

RMS forward (``rms_f``) is the root mean square, over area-uniform samples of the original
surface M, of the distance to the exact closest point on the reconstruction R's triangles;
backward (``rms_b``) the same from R to M; ``rms`` their mean. Samples use a fixed seed.

Closest points are exact, not nearest-vertex approximations: triangles are grouped by the
radius of their bounding sphere around the centroid; for each group a k-d tree of centroids
yields candidates, and a point is settled once the k-th candidate's centroid is farther
than the best distance found plus the group's largest radius (no other triangle of the
group can then be closer). Unsettled points ask for more candidates, up to the whole group.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from . import _geometry
from .mesh import face_areas, split_quads

DEFAULT_SAMPLES = 100_000


def bits_per_vertex(nbytes: int, vertices: int, frames: int) -> float:
    """bpv: 8 x bytes / (vertices of the original mesh x frames)."""
    return 8.0 * nbytes / (vertices * frames)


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


@dataclass
class _Group:
    faces: np.ndarray  # indices into the mesh's faces
    tree: cKDTree
    radius: float


class MeshDistance:
    """Exact distance from points to one triangle mesh ``vertices (V, 3)``, ``faces (F, 3)``."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.tri = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64)[faces])  # (F, 3, 3)
        centroid = self.tri.mean(axis=1)
        radius = np.linalg.norm(self.tri - centroid[:, None], axis=-1).max(axis=1)
        base = max(float(np.median(radius)) * 2, 1e-300)
        klass = np.maximum(np.ceil(np.log(np.maximum(radius, 1e-300) / base) / np.log(4)), 0).astype(int)
        self.groups = []
        for k in np.unique(klass):
            idx = np.flatnonzero(klass == k)
            self.groups.append(_Group(idx, cKDTree(centroid[idx]), float(radius[idx].max())))

    def _nearest(self, points: np.ndarray, cand: np.ndarray) -> np.ndarray:
        """``(m,)`` least squared distance from each point to its ``cand (m, k)`` triangles (C)."""
        cand = np.ascontiguousarray(cand, dtype=np.int64)
        out = _geometry.triangle_sqdist(np.ascontiguousarray(points), self.tri, cand, cand.shape[1])
        return np.frombuffer(out, dtype=np.float64)

    def sqdist(self, points: np.ndarray, k: int = 8) -> np.ndarray:
        """``(n,)`` squared distance from each of ``points (n, 3)`` to the closest triangle."""
        points = np.asarray(points, dtype=np.float64)
        best = np.full(len(points), np.inf)
        for g in self.groups:  # the largest (finest) group first: it sets a tight bound for the others
            n = len(g.faces)
            todo, kk = np.arange(len(points)), min(k, n)
            known = np.sqrt(best[np.isfinite(best)])
            # Centroids farther than ``bound`` are skipped; a point is settled when what was skipped
            # or never asked for (farther than the k-th centroid) cannot hold a closer triangle.
            bound = g.radius + float(np.quantile(known, 0.99)) if len(known) == len(points) else np.inf
            while len(todo):
                dist, cand = g.tree.query(points[todo], k=kk, distance_upper_bound=bound, workers=-1)
                dist, cand = dist.reshape(len(todo), kk), cand.reshape(len(todo), kk)
                cand = np.where(cand < n, cand, cand[:, :1] if np.all(cand[:, 0] < n) else 0)
                best[todo] = np.minimum(best[todo], self._nearest(points[todo], g.faces[cand]))
                reach = np.sqrt(best[todo]) + g.radius
                settled = (dist[:, -1] >= reach) | (np.isinf(dist[:, -1]) & (reach <= bound))
                todo = todo[~settled]
                if kk == n:
                    if bound == np.inf:
                        break
                    bound = np.inf
                kk = min(kk * 4, n)
        return best


def surface_samples(vertices: np.ndarray, faces: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """``(count, 3)`` area-uniform random points on a triangle mesh (fixed ``seed``)."""
    rng = np.random.default_rng(seed)
    area = face_areas(vertices, faces)
    cdf = np.cumsum(area)
    f = np.minimum(np.searchsorted(cdf, rng.random(count) * cdf[-1], side="right"), len(faces) - 1)
    r1, r2 = np.sqrt(rng.random(count)), rng.random(count)
    a, b, c = (vertices[faces[f, k]] for k in range(3))
    return (1 - r1)[:, None] * a + (r1 * (1 - r2))[:, None] * b + (r1 * r2)[:, None] * c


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
        self.points = surface_samples(vertices, faces, samples, seed)
        self.distance = MeshDistance(vertices, faces)
        self.diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
        self.samples, self.seed = samples, seed

    def compare(self, vertices: np.ndarray, faces: np.ndarray) -> FrameError:
        """Forward and backward RMS against the reconstruction ``vertices``, ``faces``."""
        rms_f = np.sqrt(MeshDistance(vertices, faces).sqdist(self.points).mean())
        rms_b = np.sqrt(self.distance.sqdist(surface_samples(vertices, faces, self.samples, self.seed + 1)).mean())
        return FrameError(float(rms_f), float(rms_b), self.diagonal)

    def compare_grid(self, grid: np.ndarray) -> FrameError:
        """The same against a geometry image ``grid (N, N, 3)``, quads split on the shorter diagonal."""
        return self.compare(grid.reshape(-1, 3).astype(np.float64), split_quads(grid))


def surface_rms(m_vertices, m_faces, r_vertices, r_faces, samples: int = DEFAULT_SAMPLES, seed: int = 0) -> FrameError:
    """RMS surface distance between two triangle meshes (one frame)."""
    return OriginalFrame(m_vertices, m_faces, samples, seed).compare(r_vertices, r_faces)
