"""Multi-chart geometry videos: a mesh of several parts, each its own chart, packed into one
square grid per frame.

Each connected component is cut and parametrized onto the unit square on its own (``cut``)
and given an ``n x n`` tile of the grid, ``n`` in proportion to the square root of its mean
surface area, so that every part gets about the same pixels per unit area and a small part
costs a small tile. Tiles are packed largest first, each at the first free place in row
order, with one empty pixel between tiles; the scale is the largest that fits.

Pixels in no tile are *empty*. They are filled with the biharmonic extension of the tiles
(the bi-Laplace equation on the empty pixels, the tiles' pixels fixed): smooth across a
tile's edge as well as inside, so that the wavelet coder spends little on them (the
harmonic extension, smooth inside only, costs more; zeros far more: tests/bench/charts.py),
and masked out of every output: a source vertex samples only its own tile (``snap``), and
grid output keeps the quads whose corners lie in one tile (``grid_faces``); stitching runs
along each tile's own perimeter, a boundary map per tile (``perimeters``; ``post/side.py``). The
encoder leaves uncoded the coefficients whose synthesis reaches no tile pixel
(``transform.footprint.seen``).

The layout is ``(C, 3) int64`` rows ``(row, column, side)``, a tile's top-left pixel and side;
it travels in the connectivity block (FORMAT.md, "Charts").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from scipy.sparse.linalg import splu

from geovideo.codec.errors import FormatError

GUTTER = 1  # empty pixels between two tiles
MIN_SIDE = 4  # the smallest tile: a part of a few faces still gets a few pixels
MAX_CHARTS = 1 << 16


def components(faces: np.ndarray, vertices: int) -> list[np.ndarray]:
    """The vertex sets of the mesh's connected components, largest first (ties: lowest vertex)."""
    f = np.asarray(faces, np.int64)
    rows = np.concatenate([f[:, 0], f[:, 1]])
    cols = np.concatenate([f[:, 1], f[:, 2]])
    g = sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), (vertices, vertices))
    n, label = csgraph.connected_components(g, directed=False)
    parts = [np.flatnonzero(label == k) for k in range(n)]
    return sorted(parts, key=lambda p: (-len(p), int(p[0])))


def pack(sides: list[int], size: int, gutter: int = GUTTER) -> np.ndarray | None:
    """``(C, 2)`` top-left pixels of square tiles of ``sides`` (in that order) in a ``size``
    grid, each at the first free place in row order with ``gutter`` empty pixels around it
    (none needed at the grid's edge); None if they do not fit."""
    occupied = np.zeros((size + 2 * gutter, size + 2 * gutter), np.int64)  # padded: a tile's gutter may overhang
    out = np.empty((len(sides), 2), np.int64)
    for k, n in enumerate(sides):
        if n > size:
            return None
        s = np.zeros((occupied.shape[0] + 1, occupied.shape[1] + 1), np.int64)  # summed-area table
        s[1:, 1:] = occupied.cumsum(0).cumsum(1)
        w = n + 2 * gutter  # the tile with its gutter, in padded coordinates from (r, c)
        span = size - n + 1
        free = s[w : w + span, w : w + span] - s[:span, w : w + span] - s[w : w + span, :span] + s[:span, :span]
        spots = np.flatnonzero(free.ravel() == 0)
        if not len(spots):
            return None
        r, c = divmod(int(spots[0]), span)
        out[k] = r, c
        occupied[r + gutter : r + gutter + n, c + gutter : c + gutter + n] = 1
    return out


def layout(areas: np.ndarray, size: int) -> np.ndarray:
    """``(C, 3)`` tiles ``(row, column, side)`` for parts of ``areas`` (in that order): sides
    in proportion to ``sqrt(area)``, at least ``MIN_SIDE``, as large as ``pack`` allows."""
    root = np.sqrt(np.maximum(np.asarray(areas, np.float64), 0))
    root = root / root.max() if root.max() > 0 else np.ones_like(root)

    def sides(scale: float) -> list[int]:
        return [max(MIN_SIDE, int(np.floor(scale * r))) for r in root]

    order = np.argsort(-root, kind="stable")
    lo, hi = 0.0, float(size)  # the largest part's side, for a scale that packs
    best = None
    for _ in range(24):
        mid = (lo + hi) / 2
        s = sides(mid)
        at = pack([s[i] for i in order], size)
        if at is None:
            hi = mid
        else:
            lo, best = mid, (s, at)
    if best is None:
        raise ValueError(
            f"{len(areas)} parts do not fit a {size}x{size} grid with {MIN_SIDE}-pixel tiles: use a larger grid"
        )
    s, at = best
    out = np.empty((len(areas), 3), np.int64)
    out[order, :2] = at
    out[:, 2] = s
    return out


def labels(tiles: np.ndarray, size: int) -> np.ndarray:
    """``(size, size) int32``: each pixel's tile, -1 where empty."""
    out = np.full((size, size), -1, np.int32)
    for k, (r, c, n) in enumerate(np.asarray(tiles, np.int64)):
        out[r : r + n, c : c + n] = k
    return out


def check(tiles: np.ndarray, size: int) -> None:
    """``FormatError`` unless ``tiles`` are 2..MAX_CHARTS disjoint tiles inside the grid."""
    tiles = np.asarray(tiles, np.int64)
    if tiles.ndim != 2 or tiles.shape[1] != 3 or not 2 <= len(tiles) <= MAX_CHARTS:
        raise FormatError(f"charts: {len(tiles)} tiles, not 2..{MAX_CHARTS}")
    r, c, n = tiles.T
    if (n < 2).any() or (r < 0).any() or (c < 0).any() or (r + n > size).any() or (c + n > size).any():
        raise FormatError(f"charts: a tile lies outside the {size}x{size} grid")
    if int(np.sum(n * n)) != int(np.sum(labels(tiles, size) >= 0)):
        raise FormatError("charts: two tiles overlap")


def perimeters(tiles: np.ndarray) -> np.ndarray:
    """``(sum 4 (n - 1), 2)`` (row, column) of every tile's perimeter pixels, tile after tile,
    each counter-clockwise from its top-left pixel (``sampling.perimeter``): where a
    multi-chart video's stitching runs, each tile's part of it along the tile's own cut."""
    from geovideo.codec.remesh.sampling import perimeter

    return np.concatenate([perimeter(int(n)) + [r, c] for r, c, n in np.asarray(tiles, np.int64)])


def place(uv: np.ndarray, tile, size: int) -> np.ndarray:
    """A chart's ``uv`` in the unit square to the whole grid's, on its ``tile`` of a grid of
    ``size`` pixels: pixel ``(c + u (n - 1), r + v (n - 1))``."""
    r, c, n = (int(x) for x in tile)
    return np.stack([c + uv[:, 0] * (n - 1), r + uv[:, 1] * (n - 1)], axis=1) / (size - 1)


def snap(uv: np.ndarray, tiles: np.ndarray, size: int) -> np.ndarray:
    """``uv (V, 2)`` in the square, each vertex moved onto the tile its nearest pixel is in, so
    that bilinear sampling never reads an empty pixel or another tile; ``FormatError`` where a
    vertex's nearest pixel is empty (a quantized uv lies well within a quarter pixel)."""
    lab = labels(tiles, size)
    p = uv * (size - 1)
    j = np.clip(np.rint(p[:, 0]).astype(np.int64), 0, size - 1)
    i = np.clip(np.rint(p[:, 1]).astype(np.int64), 0, size - 1)
    k = lab[i, j]
    if (k < 0).any():
        raise FormatError(f"charts: vertex {int(np.argmax(k < 0))} lies in no tile")
    r, c, n = np.asarray(tiles, np.int64)[k].T
    x = np.clip(p[:, 0], c, c + n - 1)
    y = np.clip(p[:, 1], r, r + n - 1)
    return np.stack([x, y], axis=1) / (size - 1)


def laplacian(size: int) -> sparse.csr_matrix:
    """The ``size`` x ``size`` grid's graph Laplacian (4 neighbours; free at the grid's edge)."""
    idx = np.arange(size * size).reshape(size, size)
    a = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    b = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    links = sparse.coo_matrix((np.ones(2 * len(a)), (np.r_[a, b], np.r_[b, a])), (size * size,) * 2).tocsr()
    return (sparse.diags(np.asarray(links.sum(axis=1)).ravel()) - links).tocsr()


@dataclass
class Fill:
    """The biharmonic extension of the tiles' pixels over the empty ones, factorized once:
    ``(L^2)_ee x_e = -(L^2)_et x_t`` with ``L`` the grid's Laplacian, e the empty pixels and
    t the tiles'."""

    empty: np.ndarray  # (E,) flat indices of the empty pixels
    coupling: sparse.csr_matrix  # (E, N*N): minus the empty rows of L^2, at the tiles' columns only
    lu: Any  # splu of L^2 on the empty pixels, or None

    @classmethod
    def of(cls, tiles: np.ndarray, size: int) -> Fill:
        inside = (labels(tiles, size) >= 0).ravel()
        empty = np.flatnonzero(~inside)
        if not len(empty):
            return cls(empty, sparse.csr_matrix((0, size * size)), None)
        lap = laplacian(size)
        rows = (lap @ lap).tocsr()[empty]
        coupling = -rows.multiply(inside[None, :]).tocsr()
        return cls(empty, coupling, splu(rows[:, empty].tocsc()))

    def apply(self, flat: np.ndarray) -> np.ndarray:
        """``flat (N*N, k)`` with the empty rows replaced by the biharmonic extension."""
        if self.lu is not None:
            flat[self.empty] = self.lu.solve(np.asarray(self.coupling @ flat, np.float64))
        return flat


def grid_faces(faces: np.ndarray, lab: np.ndarray) -> np.ndarray:
    """Of ``faces`` over the grid's pixels (``mesh.split_quads``), those whose three corners
    lie in one tile of ``lab`` (``labels``)."""
    flat = lab.ravel()
    k = flat[faces]
    return faces[(k[:, 0] >= 0) & (k[:, 0] == k[:, 1]) & (k[:, 0] == k[:, 2])]
