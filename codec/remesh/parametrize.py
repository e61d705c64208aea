"""Stretch-minimizing parametrization of a disk onto the unit square.

The disk's boundary goes to the square's by arc length (four boundary vertices on the
corners), the interior starts from Floater's mean-value coordinates, and geometric stretch
(Sander et al. 2001: the L2 norm of the singular values of the uv -> xyz Jacobian) is then
lowered by Yoshizawa, Belyaev & Seidel's reweighting (2004): each weight ``w_ij`` is divided
by the stretch at vertex ``j`` and the system re-solved (``minimize_stretch``). All weights
stay positive and the boundary convex, so each solution is one-to-one (Floater 2003)
provided no interior edge joins two boundary vertices: ``cut.open_disk`` splits such chords.
``optimize_stretch`` then minimizes the stretch energy itself by L-BFGS, optionally with
per-face signal weights (Sander et al. 2002), every step short of the first flip.
Stretch is averaged over frames, so one map serves the whole clip.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import splu

from geovideo.codec.remesh import _geometry


@dataclass
class Stretch:
    """Per-face stretch of a map, averaged over frames."""

    l2sq: np.ndarray  # (F,) squared L2 stretch, averaged over frames weighted by each frame's area
    area3d: np.ndarray  # (F,) mean 3D area
    area_uv: np.ndarray  # (F,) signed uv area

    @property
    def norm(self) -> float:
        """Sander's normalized L2 stretch of the whole map: 1 for an isometry up to scale."""
        total = self.area3d.sum()
        return float(np.sqrt(np.sum(self.area3d * self.l2sq) / total * self.area_uv.sum() / total))

    def per_vertex(self, faces: np.ndarray, vertices: int) -> np.ndarray:
        """``(V,)`` stretch at each vertex: the area-weighted RMS over its faces (Yoshizawa's sigma)."""
        num = np.bincount(faces.ravel(), np.repeat(self.area3d * self.l2sq, 3), vertices)
        den = np.bincount(faces.ravel(), np.repeat(self.area3d, 3), vertices)
        return np.sqrt(num / np.maximum(den, 1e-300))


class SurfaceMetric:
    """What stretch needs of the frames, computed once: per face, the first fundamental form
    in the basis of its edges ``(q1 - q0, q2 - q0)``, averaged over frames with each frame's
    area as weight. The squared L2 stretch of a face under a map is then
    ``trace(E^-T M E^-1) / 2`` with ``E`` its uv edge matrix, the same as averaging the
    per-frame stretches (the trace is linear in ``M``), at the cost of one frame."""

    def __init__(self, xyz: np.ndarray, faces: np.ndarray, weights: np.ndarray | None = None):
        q = xyz[:, faces]  # (T, F, 3 corners, 3)
        e1, e2 = q[:, :, 1] - q[:, :, 0], q[:, :, 2] - q[:, :, 0]
        area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=-1)  # (T, F)
        w = area / np.maximum(area.sum(axis=0), 1e-300)
        self.m11 = np.sum(w * np.einsum("tfi,tfi->tf", e1, e1), axis=0)
        self.m12 = np.sum(w * np.einsum("tfi,tfi->tf", e1, e2), axis=0)
        self.m22 = np.sum(w * np.einsum("tfi,tfi->tf", e2, e2), axis=0)
        self.area = area.mean(axis=0)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        # the energy's per-face weight: the area, times a signal weight when one is given
        self._weigh(weights)

    def _weigh(self, weights: np.ndarray | None) -> None:
        w = self.area if weights is None else self.area * weights * self.area.sum() / np.sum(self.area * weights)
        self.weight = w
        self.packed = np.ascontiguousarray(np.stack([self.m11, self.m12, self.m22, w], axis=1))

    def reweighted(self, weights: np.ndarray | None) -> SurfaceMetric:
        """The same frames with other per-face energy weights (no recomputation of the forms)."""
        other = copy.copy(self)
        other._weigh(weights)
        return other


def stretch(uv: np.ndarray, metric: SurfaceMetric) -> Stretch:
    """Stretch of the map ``uv (V, 2)`` -> the frames ``metric`` was made from."""
    f = metric.faces
    a, b = uv[f[:, 1]] - uv[f[:, 0]], uv[f[:, 2]] - uv[f[:, 0]]  # (F, 2) uv edges, E = [a b]
    det = a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]
    inv = 1.0 / np.where(np.abs(det) > 1e-300, det, 1e-300)
    # J = Q E^-1 maps uv to xyz; J^T J = G^T M G with G = E^-1, whose columns (in the edge basis)
    # are c1 = (b_v, -a_v) / det and c2 = (-b_u, a_u) / det; trace = c1 M c1 + c2 M c2
    c = np.stack([np.stack([b[:, 1], -a[:, 1]], 1), np.stack([-b[:, 0], a[:, 0]], 1)]) * inv[None, :, None]
    tr = (metric.m11 * c[..., 0] ** 2 + 2 * metric.m12 * c[..., 0] * c[..., 1] + metric.m22 * c[..., 1] ** 2).sum(0)
    return Stretch(0.5 * tr, metric.area, 0.5 * det)


def stretch_reference(uv: np.ndarray, xyz: np.ndarray, faces: np.ndarray) -> Stretch:
    """Sander et al.'s formulas frame by frame (the slow twin of ``stretch``): per face,
    ``S_s``, ``S_t`` the partial derivatives of the affine map uv -> xyz, squared L2
    stretch ``(|S_s|^2 + |S_t|^2) / 2``, averaged over frames with their areas as weights."""
    s, t = uv[faces, 0], uv[faces, 1]  # (F, 3)
    a2 = (s[:, 1] - s[:, 0]) * (t[:, 2] - t[:, 0]) - (s[:, 2] - s[:, 0]) * (t[:, 1] - t[:, 0])  # 2 * uv area
    l2sq, areas = [], []
    for q in xyz[:, faces]:  # (F, 3 corners, 3) per frame
        ss = (q[:, 0] * (t[:, 1] - t[:, 2])[:, None] + q[:, 1] * (t[:, 2] - t[:, 0])[:, None]
              + q[:, 2] * (t[:, 0] - t[:, 1])[:, None]) / a2[:, None]  # fmt: skip
        st = (q[:, 0] * (s[:, 2] - s[:, 1])[:, None] + q[:, 1] * (s[:, 0] - s[:, 2])[:, None]
              + q[:, 2] * (s[:, 1] - s[:, 0])[:, None]) / a2[:, None]  # fmt: skip
        l2sq.append(0.5 * (np.sum(ss * ss, 1) + np.sum(st * st, 1)))
        areas.append(0.5 * np.linalg.norm(np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]), axis=1))
    e, w = np.array(l2sq), np.array(areas)  # (T, F) each
    return Stretch(np.sum(w * e, 0) / np.sum(w, 0), w.mean(0), 0.5 * a2)


def mean_value_weights(xyz: np.ndarray, faces: np.ndarray) -> sparse.csr_matrix:
    """Floater's mean-value weights ``w_ij = (tan(a/2) + tan(b/2)) / |x_i - x_j|`` on
    ``xyz (V, 3)``: ``(V, V)``, positive and finite on every edge, not symmetric. Where two
    vertices touch (an edge of no length), the edge counts as one of the mean length and its
    corners as an equilateral triangle's; a corner of 180 degrees as a little less: the map
    stays a convex combination, which its solve needs."""
    xyz = np.asarray(xyz, np.float64)
    edges = np.linalg.norm(xyz[faces] - xyz[np.roll(faces, 1, axis=1)], axis=2)
    scale = float(edges[edges > 0].mean()) if np.any(edges > 0) else 1.0
    tiny = 1e-9 * scale
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, m = faces[:, k], faces[:, (k + 1) % 3], faces[:, (k + 2) % 3]
        e1, e2 = xyz[j] - xyz[i], xyz[m] - xyz[i]
        n1, n2 = np.linalg.norm(e1, axis=1), np.linalg.norm(e2, axis=1)
        sound = (n1 > tiny) & (n2 > tiny)
        cos = np.einsum("fi,fi->f", e1, e2) / np.where(sound, n1 * n2, 1.0)
        cos = np.where(sound, np.clip(cos, -1.0 + 1e-12, 1.0), 0.5)  # 0.5: an equilateral triangle's corner
        n1, n2 = np.where(n1 > tiny, n1, scale), np.where(n2 > tiny, n2, scale)
        half_tan = np.sqrt((1 - cos) / (1 + cos))  # tan(angle / 2) at corner i
        rows += [i, i]
        cols += [j, m]
        vals += [half_tan / n1, half_tan / n2]
    n = len(xyz)
    return sparse.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), (n, n)).tocsr()


def square_boundary(loop: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``(B, 2)`` positions on the unit square's boundary, counter-clockwise from (0, 0),
    for the boundary loop whose edges ``loop[i] -> loop[i+1]`` have ``lengths (B,)``.
    Four vertices go to the corners (the nearest to quarter arc lengths), the others are
    spaced by arc length along their side."""
    B = len(loop)
    if B < 4:
        raise ValueError(f"a boundary of {B} vertices cannot span the square's four corners")
    s = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    total = float(np.sum(lengths))
    corners = [0]
    for k in (1, 2, 3):
        c = int(np.argmin(np.abs(s - total * k / 4)))
        corners.append(min(max(c, corners[-1] + 1), B - (4 - k)))
    corners.append(B)
    start = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]])
    uv = np.empty((B, 2))
    s_end = np.append(s, total)
    for k in range(4):
        a, b = corners[k], corners[k + 1]
        f = (s_end[a:b] - s_end[a]) / (s_end[b] - s_end[a])
        uv[a:b] = start[k] + f[:, None] * (start[k + 1] - start[k])
    return uv


def solve(weights: sparse.csr_matrix, boundary: np.ndarray, uv_boundary: np.ndarray) -> np.ndarray:
    """``uv (V, 2)``: boundary fixed, every interior vertex the weighted mean of its neighbours."""
    n = weights.shape[0]
    interior = np.ones(n, dtype=bool)
    interior[boundary] = False
    inner = np.flatnonzero(interior)
    w_ii = weights[inner][:, inner]
    w_ib = weights[inner][:, boundary]
    diag = np.asarray(weights[inner].sum(axis=1)).ravel()
    system = (sparse.diags(diag) - w_ii).tocsc()
    uv = np.empty((n, 2))
    uv[boundary] = uv_boundary
    uv[inner] = splu(system, permc_spec="COLAMD").solve(np.asarray(w_ib @ uv_boundary))
    return uv


@dataclass
class Parametrization:
    uv: np.ndarray  # (V, 2) the least-stretch map found
    history: list[float]  # normalized stretch after each step: mean-value, then each reweighting
    start: Stretch  # of the mean-value map, where the cut search looks for the worst stretch
    metric: SurfaceMetric  # of the frames it was made for (plain area weights)

    @property
    def stretch(self) -> float:
        return min(self.history)


def minimize_stretch(
    faces: np.ndarray,
    xyz: np.ndarray,
    boundary: np.ndarray,
    uv_boundary: np.ndarray,
    iterations: int = 25,
    patience: int = 3,
    progress=None,
) -> Parametrization:
    """Mean-value start, then Yoshizawa's reweighting (``optimize_stretch`` takes it from
    there). ``xyz (T, V, 3)``: the frames stretch is averaged over (the mean-value
    weights come from the first). The reweighting is not monotone: it keeps the best map
    and stops after ``patience`` steps without a new best, or after ``iterations``."""
    base = mean_value_weights(xyz[0], faces)
    metric = SurfaceMetric(xyz, faces)
    uv = solve(base, boundary, uv_boundary)
    st = stretch(uv, metric)
    start, best, history = st, uv, [st.norm]
    factor, since = np.ones(len(uv)), 0
    for it in range(iterations):
        sigma = np.nan_to_num(st.per_vertex(faces, len(uv)), nan=1e12, posinf=1e12)
        factor = factor / np.clip(sigma, 1e-12, 1e12)
        factor = np.maximum(factor / factor.max(), 1e-12)  # a crowded start (stretch overflowing) keeps every weight
        uv = solve(base @ sparse.diags(factor), boundary, uv_boundary)  # w_ij <- w_ij / sigma_j, accumulated
        st = stretch(uv, metric)
        history.append(st.norm)
        if progress:
            progress(f"reweighting {it + 1}", st.norm)
        if history[-1] < min(history[:-1]):
            best, since = uv, 0
        else:
            since += 1
            if since >= patience:
                break
    return Parametrization(best, history, start, metric)


def stretch_energy_c(uv: np.ndarray, metric: SurfaceMetric) -> tuple[float, np.ndarray]:
    """``stretch_energy`` in C (``_geometry.stretch_energy``): the optimizer's inner loop,
    an order of magnitude faster than the numpy reference it is tested against."""
    energy, grad = _geometry.stretch_energy(np.ascontiguousarray(uv, dtype=np.float64), metric.faces, metric.packed)
    return energy, np.frombuffer(grad, dtype=np.float64).reshape(-1, 2).copy()


def stretch_energy(uv: np.ndarray, metric: SurfaceMetric) -> tuple[float, np.ndarray]:
    """``sum_T w_T L2(T)^2`` (``w_T`` the area, or the signal-weighted area) and its
    gradient ``(V, 2)``. With ``E = [a b]`` a face's uv edges, ``L2^2 = N / (2 det^2)``
    where ``N = m11 |b|^2 - 2 m12 a.b + m22 |a|^2``; the energy is infinite where a face is
    flipped or flat."""
    f = metric.faces
    a, b = uv[f[:, 1]] - uv[f[:, 0]], uv[f[:, 2]] - uv[f[:, 0]]
    det = a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]
    if not np.all(det > 0):
        return np.inf, np.zeros_like(uv)
    num = metric.m11 * np.sum(b * b, 1) - 2 * metric.m12 * np.sum(a * b, 1) + metric.m22 * np.sum(a * a, 1)
    w = metric.weight
    energy = float(np.sum(w * 0.5 * num / det**2))
    dn_da = 2 * (metric.m22[:, None] * a - metric.m12[:, None] * b)
    dn_db = 2 * (metric.m11[:, None] * b - metric.m12[:, None] * a)
    dd_da = np.stack([b[:, 1], -b[:, 0]], 1)
    dd_db = np.stack([-a[:, 1], a[:, 0]], 1)
    k1, k2 = (0.5 * w / det**2)[:, None], (w * num / det**3)[:, None]
    ga, gb = k1 * dn_da - k2 * dd_da, k1 * dn_db - k2 * dd_db
    grad = np.zeros_like(uv)
    for d in range(2):
        grad[:, d] = (np.bincount(f[:, 1], ga[:, d], len(uv)) + np.bincount(f[:, 2], gb[:, d], len(uv))
                      - np.bincount(f[:, 0], ga[:, d] + gb[:, d], len(uv)))  # fmt: skip
    return energy, grad


def max_step(uv: np.ndarray, step: np.ndarray, faces: np.ndarray) -> float:
    """The least t > 0 where a face of ``uv + t * step`` has zero area (det is quadratic in
    t); ``inf`` if none. The numpy twin of ``_geometry.max_step``."""
    a, b = uv[faces[:, 1]] - uv[faces[:, 0]], uv[faces[:, 2]] - uv[faces[:, 0]]
    da, db = step[faces[:, 1]] - step[faces[:, 0]], step[faces[:, 2]] - step[faces[:, 0]]
    c0 = a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]
    c1 = a[:, 0] * db[:, 1] + da[:, 0] * b[:, 1] - b[:, 0] * da[:, 1] - db[:, 0] * a[:, 1]
    c2 = da[:, 0] * db[:, 1] - db[:, 0] * da[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = c1 * c1 - 4 * c2 * c0
        sq = np.sqrt(np.maximum(disc, 0))
        roots = np.stack([(-c1 - sq) / (2 * c2), (-c1 + sq) / (2 * c2)])
        roots = np.where(np.abs(c2) < 1e-30, -c0 / c1, roots)
        roots = np.where((disc >= 0) & (roots > 0), roots, np.inf)
    return float(roots.min())


def optimize_stretch(
    uv: np.ndarray,
    metric: SurfaceMetric,
    boundary: np.ndarray,
    iterations: int = 200,
    tolerance: float = 1e-6,
    progress=None,
) -> tuple[np.ndarray, list[float]]:
    """Minimize the L2 stretch energy directly (what Sander et al. and Gu et al. minimize,
    here by L-BFGS instead of per-vertex line searches), from a one-to-one ``uv``; every
    step stays short of the first flip, so the result is one-to-one too. Interior vertices
    move freely, boundary vertices slide along their side of the square, corners stay.
    Returns ``uv`` and the normalized stretch after each iteration."""
    free = np.ones(uv.shape, dtype=bool)  # (V, 2): which coordinates may move
    b = uv[boundary]
    on_v = (np.abs(b[:, 1]) < 1e-12) | (np.abs(b[:, 1] - 1) < 1e-12)  # bottom or top side: v is fixed
    on_u = (np.abs(b[:, 0]) < 1e-12) | (np.abs(b[:, 0] - 1) < 1e-12)  # left or right side: u is fixed
    free[boundary, 1] = ~on_v
    free[boundary, 0] = ~on_u
    uv = uv.copy()
    total3d = metric.area.sum()

    def norm(e: float) -> float:
        return float(np.sqrt(e / total3d / total3d))  # the uv area is 1

    energy, grad = stretch_energy_c(uv, metric)
    grad[~free] = 0
    history = [norm(energy)]
    s_list: list[np.ndarray] = []
    y_list: list[np.ndarray] = []
    small = 0
    for _ in range(iterations):
        q = grad.ravel().copy()  # L-BFGS two-loop recursion
        alphas = []
        for s, y in zip(reversed(s_list), reversed(y_list)):
            a = np.dot(s, q) / np.dot(y, s)
            alphas.append(a)
            q -= a * y
        if s_list:
            q *= np.dot(s_list[-1], y_list[-1]) / np.dot(y_list[-1], y_list[-1])
        for (s, y), a in zip(zip(s_list, y_list), reversed(alphas)):
            q += (a - np.dot(y, q) / np.dot(y, s)) * s
        step = -q.reshape(uv.shape)
        step[~free] = 0
        slope = float(np.sum(step * grad))
        if slope >= 0:  # not a descent direction: restart from the gradient
            step, s_list, y_list = -grad, [], []
            slope = float(np.sum(step * grad))
        reach = 0.9 * _geometry.max_step(uv, np.ascontiguousarray(step), metric.faces)  # short of the first flip
        longest = max(float(np.abs(step).max()), 1e-300)
        # a quasi-Newton step has its own length (t = 1); a gradient step's is in the mesh's
        # units, so it goes as far as no face flips, at most across the square
        t = min(1.0, reach) if s_list else min(reach, 1.0 / longest)
        while True:
            new = uv + t * step
            e_new, g_new = stretch_energy_c(new, metric)
            if e_new <= energy + 1e-4 * t * slope or t * longest < 1e-12:  # or no vertex moves any more
                break
            t *= 0.5
        if not e_new < energy:
            break
        g_new[~free] = 0
        s_list.append((new - uv).ravel())
        y_list.append((g_new - grad).ravel())
        if len(s_list) > 8:
            s_list.pop(0)
            y_list.pop(0)
        small = small + 1 if (energy - e_new) / energy < tolerance else 0
        uv, energy, grad = new, e_new, g_new
        history.append(norm(energy))
        if progress and len(history) % 100 == 0:
            progress(f"L-BFGS {len(history) - 1}", history[-1])
        if small >= 10:  # ten steps in a row that hardly helped
            break
    return uv, history
