"""Animated triangle meshes: the sequence, its validation and topology.

A sequence is ``vertices (T, V, 3) float64`` over one ``faces (F, 3) int64`` (files in and
out: ``files``); the vertices of a long clip may be read on demand (``frames.Frames``), and
what runs over every frame here takes them a few frames at a time. ``validate`` checks what
a geometry video needs and raises ``MeshError`` naming the frame and the problem: an edge-
and vertex-manifold, consistently oriented surface (of any number of parts, any genus,
boundaries allowed: they join the cut), finite coordinates within ``MAX_COORDINATE``, no face
that repeats a vertex; faces of zero area in some frames only draw a warning (in every frame,
an error: there is no surface). ``orient`` winds an orientable surface's faces one way
first, which is what conversion does with a source that is not.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import sparse, spatial
from scipy.sparse import csgraph

from geovideo.codec.errors import MeshError
from geovideo.codec.mesh.formats import MAX_COORDINATE, MAX_FACES, MAX_VERTICES
from geovideo.codec.mesh.frames import Frames, chunks


@dataclass
class Sequence:
    """An animated mesh: ``vertices (T, V, 3) float64`` (an array or ``frames.Frames``),
    ``faces (F, 3) int64``."""

    vertices: np.ndarray | Frames
    faces: np.ndarray
    names: list[str] = field(default_factory=list)  # one per frame, for messages
    texcoords: np.ndarray | None = None  # (K, 2) float32: the OBJ's vt, if it has them
    corner_texcoords: np.ndarray | None = None  # (F, 3) int64: each face corner's vt

    @property
    def frames(self) -> int:
        return self.vertices.shape[0]

    def frame_name(self, t: int) -> str:
        return f"frame {t + 1}" + (f" ({self.names[t]})" if t < len(self.names) and self.names[t] else "")


# ---------------------------------------------------------------- topology


@dataclass
class Topology:
    """Edges of a manifold triangle mesh.

    ``edges (E, 2)`` sorted vertex pairs; ``edge_faces (E, 2)`` the faces on each side
    (``-1`` where the edge is on a boundary); ``face_edges (F, 3)`` edge ``k`` of a face is
    the one opposite its corner ``k``; ``loops`` the boundary loops as vertex lists.
    """

    edges: np.ndarray
    edge_faces: np.ndarray
    face_edges: np.ndarray
    loops: list[np.ndarray]

    @property
    def boundary_edges(self) -> np.ndarray:
        return self.edge_faces[:, 1] < 0

    @property
    def euler(self) -> int:
        vertices = int(self.edges.max()) + 1 if len(self.edges) else 0
        return vertices - len(self.edges) + len(self.face_edges)


def collapsed(faces: np.ndarray) -> np.ndarray:
    """``(F,) bool``: the faces that name a vertex twice (an exporter's ``f 1 1 2``: no triangle)."""
    faces = np.asarray(faces)
    return (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])


def half_edges(faces: np.ndarray) -> np.ndarray:
    """``(3F, 2)`` directed edges; row ``3f + k`` runs opposite corner ``k`` of face ``f``."""
    return np.stack([faces[:, [1, 2, 0]], faces[:, [2, 0, 1]]], axis=-1).reshape(-1, 2)


def orient(faces: np.ndarray, vertices: int, what: str = "mesh") -> tuple[np.ndarray, np.ndarray | None]:
    """The faces wound consistently (each edge between two faces run once each way), and
    which were turned (``(F,) bool``; None where none needed it). In each connected part the
    winding most of its faces have is kept. ``MeshError`` where a part cannot be wound one
    way (a Moebius strip); edges in three or more faces are left for ``topology`` to refuse."""
    faces = np.asarray(faces, np.int64)
    he = half_edges(faces)
    if len(np.unique(he[:, 0] * np.int64(vertices) + he[:, 1])) == len(he):
        return faces, None  # every edge already runs each way once
    F = len(faces)
    key = he.min(axis=1) * np.int64(vertices) + he.max(axis=1)
    order = np.argsort(key, kind="stable")
    k = key[order]
    pair = np.flatnonzero((k[1:] == k[:-1]) & np.r_[True, k[1:-1] != k[:-2]] & np.r_[k[2:] != k[1:-1], True])
    a, b = order[pair], order[pair + 1]  # the two half-edges of each edge in exactly two faces
    same = he[a, 0] == he[b, 0]  # both faces run it the same way: one of them must turn
    fa, fb = a // 3, b // 3
    # a face's two windings are nodes f and F + f; an edge joins equal windings, or opposite
    # ones where the faces disagree; a part that reaches both windings of a face is not orientable
    rows = np.concatenate([fa, fa + F])
    cols = np.concatenate([np.where(same, fb + F, fb), np.where(same, fb, fb + F)])
    g = sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(2 * F, 2 * F))
    _, label = csgraph.connected_components(g, directed=False)
    bad = np.flatnonzero(label[:F] == label[F:])
    if len(bad):
        raise MeshError(f"{what}: the surface is not orientable (a Moebius strip): face {bad[0] + 1} "
                        "cannot be wound the same way as its neighbours")  # fmt: skip
    _, part = csgraph.connected_components(sparse.coo_matrix((np.ones(len(fa)), (fa, fb)), shape=(F, F)),
                                           directed=False)  # fmt: skip
    first = np.unique(part, return_index=True)[1]  # each part's first face
    kept = label[first][part]  # the winding of its part's first face
    turned = label[:F] != kept
    flip = np.bincount(part, turned, len(first)) * 2 > np.bincount(part, minlength=len(first))
    turned ^= flip[part]  # where most of a part would turn, the others do
    out = faces.copy()
    out[turned] = out[turned][:, [0, 2, 1]]
    return out, turned if turned.any() else None


def topology(faces: np.ndarray, vertices: int, what: str = "mesh") -> Topology:
    """Edges, their faces and the boundary loops; ``MeshError`` where the mesh is not an
    oriented 2-manifold (an edge in three faces, two faces running an edge the same way,
    or a vertex whose faces form more than one fan: ``split_fans`` parts those)."""
    F = len(faces)
    he, edges, inverse, counts, edge_faces = _edge_table(faces, vertices)
    if (counts > 2).any():
        a, b = edges[np.argmax(counts > 2)]
        raise MeshError(f"{what}: non-manifold edge ({a + 1}, {b + 1}) is shared by {counts.max()} faces")
    directed = he[:, 0] * np.int64(vertices) + he[:, 1]
    uniq, dcount = np.unique(directed, return_counts=True)
    if (dcount > 1).any():
        d = int(uniq[np.argmax(dcount > 1)])
        raise MeshError(
            f"{what}: faces are inconsistently oriented: two faces run edge "
            f"({d // vertices + 1}, {d % vertices + 1}) the same way"
        )
    face_edges = inverse.reshape(F, 3)
    n_groups, labels = _fans(faces, edges, edge_faces)
    used = np.count_nonzero(np.bincount(faces.ravel(), minlength=vertices))  # vertices in a face
    if n_groups != used:
        per_vertex = np.zeros(vertices, dtype=np.int64)
        first_corner = np.unique(labels, return_index=True)[1]
        np.add.at(per_vertex, faces.ravel()[first_corner], 1)
        v = int(np.argmax(per_vertex > 1))
        raise MeshError(f"{what}: non-manifold vertex {v + 1}: its faces form {per_vertex[v]} separate fans")
    return Topology(edges, edge_faces, face_edges, _boundary_loops(he, (counts == 2)[inverse]))


def _edge_table(faces: np.ndarray, vertices: int):
    """``(half-edges, edges (E, 2), each half-edge's edge, faces per edge, edge_faces (E, 2))``
    (``Topology`` says what the last holds; an edge in three or more faces keeps its first only)."""
    he = half_edges(faces)  # (3F, 2)
    lo, hi = he.min(axis=1), he.max(axis=1)
    codes, inverse, counts = np.unique(lo * np.int64(vertices) + hi, return_inverse=True, return_counts=True)
    edges = np.stack([codes // vertices, codes % vertices], axis=1)
    order = np.argsort(inverse, kind="stable")
    first = np.searchsorted(inverse[order], np.arange(len(edges)))
    edge_faces = np.full((len(edges), 2), -1, dtype=np.int64)
    edge_faces[:, 0] = order[first] // 3
    two = counts == 2
    edge_faces[two, 1] = order[first[two] + 1] // 3
    return he, edges, inverse, counts, edge_faces


def _fans(faces: np.ndarray, edges: np.ndarray, edge_faces: np.ndarray) -> tuple[int, np.ndarray]:
    """The fans around the vertices: ``(count, (3F,) each corner's fan)``, corners of one
    vertex joined across the edges they share with another face (a "bowtie" vertex has two)."""
    F = len(faces)
    corner = np.arange(3 * F).reshape(F, 3)
    e_int = np.flatnonzero(edge_faces[:, 1] >= 0)
    f0, f1 = edge_faces[e_int, 0], edge_faces[e_int, 1]
    rows, cols = [], []
    for end in (0, 1):
        v = edges[e_int, end]
        rows.append(corner[f0, np.argmax(faces[f0] == v[:, None], axis=1)])
        cols.append(corner[f1, np.argmax(faces[f1] == v[:, None], axis=1)])
    r, c = np.concatenate(rows), np.concatenate(cols)
    g = sparse.coo_matrix((np.ones(len(r)), (r, c)), shape=(3 * F, 3 * F))
    return csgraph.connected_components(g, directed=False)


def split_fans(faces: np.ndarray, vertices: int) -> tuple[np.ndarray, np.ndarray | None]:
    """The faces with every vertex whose faces form several fans (a "bowtie": two parts, or
    two sheets of one, that meet at a point) parted into one vertex per fan, and each new
    vertex's original (``(V' - vertices,)``, the new ones numbered from ``vertices`` on); or
    ``faces`` and None where there is no such vertex. A vertex keeps its first fan (in
    corner order). Fans do not reach across an edge of three or more faces, so a fin or a
    sheet that meets another along such an edge comes apart from it; where an edge would
    still have three faces after the parting, nothing is parted (``topology`` refuses it)."""
    faces = np.asarray(faces, np.int64)
    _, edges, _, counts, edge_faces = _edge_table(faces, vertices)
    n, labels = _fans(faces, edges, edge_faces)
    corners = faces.ravel()
    if n == len(np.unique(corners)):
        return faces, None
    first = np.unique(labels, return_index=True)[1]  # each fan's first corner, fans in label order
    owner = corners[first]  # each fan's vertex
    order = np.lexsort((first, owner))  # a vertex's fans by first corner
    extra = np.r_[False, owner[order][1:] == owner[order][:-1]]  # all but each vertex's first fan
    ids = owner.copy()
    ids[order[extra]] = vertices + np.arange(int(extra.sum()))
    parted = ids[labels].reshape(faces.shape)
    if (_edge_table(parted, vertices + int(extra.sum()))[3] > 2).any():
        return faces, None
    return parted, owner[order[extra]]


def _boundary_loops(he: np.ndarray, interior: np.ndarray) -> list[np.ndarray]:
    """Boundary loops as vertex lists, each in its faces' orientation."""
    b = he[~interior]
    if not len(b):
        return []
    nxt = dict(zip(b[:, 0].tolist(), b[:, 1].tolist()))
    loops, seen = [], set()
    for start in b[:, 0].tolist():
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen:
            seen.add(v)
            loop.append(v)
            v = nxt[v]
        loops.append(np.array(loop, dtype=np.int64))
    return loops


# ---------------------------------------------------------------- validation


def validate(seq: Sequence, warn=None) -> Topology:
    """Check ``seq`` for a geometry video; return its topology or raise ``MeshError``. Faces
    of zero area in some frames, vertices that meet in some frames and vertices in no face
    are allowed: ``warn(message)`` names them (vertices at one place in every frame are twins,
    see ``twins``; vertices in no face, ``loose_places``)."""
    V, F = seq.vertices.shape[1], len(seq.faces)
    if seq.vertices.ndim != 3 or seq.vertices.shape[2] != 3:
        raise MeshError(f"vertices must be (T, V, 3), got {seq.vertices.shape}")
    if seq.frames < 1 or F < 1:
        raise MeshError(f"{'no frame' if seq.frames < 1 else 'no face'}: nothing to convert")
    if V > MAX_VERTICES or F > MAX_FACES:
        raise MeshError(f"{V} vertices and {F} faces: a source mesh has at most {MAX_VERTICES} and {MAX_FACES}")
    for a, part in chunks(seq.vertices):
        bad = ~np.isfinite(part).all(axis=2)
        if bad.any():
            t, v = np.argwhere(bad)[0]
            raise MeshError(f"{seq.frame_name(a + t)}: vertex {v + 1} has a NaN or infinite coordinate")
        far = (np.abs(part) > MAX_COORDINATE).any(axis=2)
        if far.any():
            t, v = np.argwhere(far)[0]
            raise MeshError(
                f"{seq.frame_name(a + t)}: vertex {v + 1} lies beyond +-{MAX_COORDINATE:g} (rescale the clip)"
            )
    rep = collapsed(seq.faces)
    if rep.any():
        raise MeshError(f"face {np.argmax(rep) + 1} is degenerate: it repeats a vertex")
    if V > 3 * F:
        raise MeshError(f"{V} vertices for {F} faces: a source mesh has at most three per face")
    loose = np.setdiff1d(np.arange(V), seq.faces.ravel())
    if len(loose) and warn is not None:
        names = ", ".join(str(v + 1) for v in loose[:5]) + (" ..." if len(loose) > 5 else "")
        warn(f"warning: {len(loose)} {'vertices are' if len(loose) > 1 else 'vertex is'} in no face ({names}); "
             "each decodes at its nearest vertex's place, and the refinement carries it to its own")  # fmt: skip
    apart = int(np.sum(coincident(seq.vertices) == np.arange(V)))  # places that differ in some frame
    touching = [a + k for a, part in chunks(seq.vertices) for k in range(len(part))
                if len(np.unique(part[k], axis=0)) < apart]  # fmt: skip
    if touching and warn is not None:
        t = touching[0]
        _, first, inverse = np.unique(seq.vertices[t], axis=0, return_index=True, return_inverse=True)
        v = int(np.flatnonzero(first[inverse.ravel()] != np.arange(V))[0])  # a vertex at another's place
        w = int(first[inverse.ravel()[v]])
        when = ", ".join(seq.frame_name(k) for k in touching[:3]) + (" ..." if len(touching) > 3 else "")
        warn(f"warning: vertices touch in {len(touching)} frame{'s' if len(touching) > 1 else ''} ({when}; "
             f"e.g. vertices {w + 1} and {v + 1} in {seq.frame_name(t)}); they stay apart")  # fmt: skip
    frames, faces, flat = _zero_area_faces(seq.vertices, seq.faces)
    if flat:
        raise MeshError("every face has zero area in every frame: there is no surface to parametrize")
    if len(faces) and warn is not None:
        names = ", ".join(str(f + 1) for f in faces[:5]) + (" ..." if len(faces) > 5 else "")
        when = ", ".join(seq.frame_name(t) for t in frames[:3]) + (" ..." if len(frames) > 3 else "")
        warn(f"warning: {len(faces)} face{'s' if len(faces) > 1 else ''} ({names}) of zero area in "
             f"{len(frames)} frame{'s' if len(frames) > 1 else ''} ({when}); the stretch counts each face by its "
             "area, so they weigh nothing there")  # fmt: skip
    return topology(seq.faces, V)


def coincident(vertices: np.ndarray | Frames) -> np.ndarray:
    """``(V,) int64``: for each vertex of ``vertices (T, V, 3)`` the first vertex at the same
    place in every frame (itself when there is none)."""
    V = vertices.shape[1]
    first = np.unique(vertices[0], axis=0, return_index=True, return_inverse=True)[1:]
    rep = first[0][first[1].ravel()]  # the first vertex at the same place in frame 1
    cand = np.flatnonzero(rep != np.arange(V))
    same = np.ones(len(cand), bool)
    for _, part in chunks(vertices):  # and in every other frame
        same &= np.all(part[:, cand] == part[:, rep[cand]], axis=(0, 2))
    rep[cand[~same]] = cand[~same]
    return rep


def twins(vertices: np.ndarray | Frames, faces: np.ndarray, parted: np.ndarray | None = None) -> np.ndarray | None:
    """``(V,) int64``: each vertex's representative, the first vertex at the same place in
    every frame (itself when there is none), as exporters leave them along texture seams; or
    None when there are none, or when welding them would not leave a manifold, consistently
    oriented mesh whose faces keep three corners (the parts then stay apart). ``parted``:
    ``split_fans``' originals of the last vertices, which stay apart from their own."""
    rep = coincident(vertices)
    if parted is not None:
        root = np.r_[np.arange(len(rep) - len(parted)), parted]
        own = root[rep] == root
        rep[own] = np.arange(len(rep))[own]
    if np.array_equal(rep, np.arange(len(rep))):
        return None
    V = len(rep)
    welded = rep[faces]
    if np.any(collapsed(welded)):
        return None
    try:
        topology(welded, V)
    except MeshError:
        return None
    return rep


def loose_places(first: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The vertices of ``faces`` (sorted) and, for each vertex of ``first (V, 3)`` (a frame),
    the index among them of the one it samples the geometry video at: itself, or for a
    vertex in no face the nearest vertex that is in one (in ``first``)."""
    used = np.unique(faces)
    place = np.zeros(len(first), np.int64)
    place[used] = np.arange(len(used))
    loose = np.setdiff1d(np.arange(len(first)), used)
    if len(loose):
        place[loose] = spatial.cKDTree(first[used]).query(first[loose])[1]
    return used, place


def degenerate_faces(vertices: np.ndarray | Frames, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The frames in which some face has zero area (relative to the frame's extent), and those faces."""
    return _zero_area_faces(vertices, faces)[:2]


def _zero_area_faces(vertices: np.ndarray | Frames, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """``degenerate_faces``, and whether every face has zero area in every frame."""
    hit_frames, hit_faces, flat = [], np.zeros(len(faces), bool), True
    for first, part in chunks(vertices):
        for t, frame in enumerate(part, first):
            ext = np.ptp(frame, axis=0).max()
            zero = face_areas(frame, faces) <= 1e-14 * ext * ext
            if zero.any():
                hit_frames.append(t)
                hit_faces |= zero
            flat &= bool(zero.all())
    return np.array(hit_frames, np.int64), np.flatnonzero(hit_faces), flat


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(F,)`` areas of the triangles (``vertices (V, 3)``, or ``(..., V, 3)`` giving ``(..., F)``)."""
    a, b, c = (vertices[..., faces[:, k], :] for k in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=-1)


def normal_curvature(xyz: np.ndarray, faces: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``(V,)`` mean absolute normal curvature ``|2 N_v . (v_i - v)| / |v_i - v|^2`` over
    each vertex's edges, from one frame ``xyz (V, 3)``: the feature content of Sect. 4.2.1
    (the paper's way of combining the per-edge curvatures is lost from our copy; the mean
    of their magnitudes is our choice), and what the parametrization spends pixels on."""
    V = len(xyz)
    fn = np.cross(xyz[faces[:, 1]] - xyz[faces[:, 0]], xyz[faces[:, 2]] - xyz[faces[:, 0]])  # area-weighted
    normal = np.zeros((V, 3))
    for k in range(3):
        np.add.at(normal, faces[:, k], fn)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    a, b = edges[:, 0], edges[:, 1]
    d = xyz[b] - xyz[a]
    inv = 2.0 / np.maximum(np.einsum("ei,ei->e", d, d), 1e-300)
    ka = np.abs(np.einsum("ei,ei->e", normal[a], d)) * inv
    kb = np.abs(np.einsum("ei,ei->e", normal[b], d)) * inv
    total = np.bincount(a, ka, V) + np.bincount(b, kb, V)
    return total / np.maximum(np.bincount(edges.ravel(), minlength=V), 1)


# ---------------------------------------------------------------- geometry images


def split_quads(grid: np.ndarray) -> np.ndarray:
    """Triangles of geometry image ``grid (H, W, 3)``: each quad split on its shorter 3D diagonal,
    oriented like the grid (counter-clockwise in (column, row)); a quad's two triangles are
    next to each other, row by row, so that a renderer's vertex cache reuses their shared
    corners (faster on llvmpipe than all first triangles before all second ones, when this
    order was chosen)."""
    H, W = grid.shape[:2]
    # quad corners a b / c d: a at (row i, column j), b right of it, c below, d below b
    ad = np.sum((grid[:-1, :-1] - grid[1:, 1:]) ** 2, axis=2) <= np.sum((grid[:-1, 1:] - grid[1:, :-1]) ** 2, axis=2)
    ad = ad.ravel()
    a = (np.arange(H - 1)[:, None] * W + np.arange(W - 1)[None, :]).ravel()
    b, c, d = a + 1, a + W, a + W + 1
    out = np.empty((a.size, 2, 3), dtype=np.int64)
    out[:, 0, 0], out[:, 0, 1], out[:, 0, 2] = a, b, np.where(ad, d, c)  # abd or abc
    out[:, 1, 0], out[:, 1, 1], out[:, 1, 2] = np.where(ad, a, b), d, c  # adc or bdc
    return out.reshape(-1, 3)
