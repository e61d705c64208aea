"""One cut for all frames: the mesh opened into a topological disk along a set of edges.

Following Gu, Gortler & Hoppe (2002) as extended to sequences by Briceño et al. (2003):
start from a cut that makes the surface a disk, then repeatedly parametrize, find the vertex
of largest stretch averaged over frames, and add the shortest path (Dijkstra on edge lengths
averaged over frames) from it to the current cut; the cut of least stretch is kept (see
``global_cut`` for where and why we depart from the paper's stopping rule).

The initial cut of a genus-0 surface, which is all Gu et al.'s face-peeling leaves of it
once straightened, is a tree joining the boundary loops: here each loop is joined to the
others by the shortest path, and a closed surface (where that tree is a single vertex)
starts from the path between the two ends of its approximate geodesic diameter.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from geovideo.codec.errors import MeshError
from geovideo.codec.mesh import Topology, normal_curvature, topology
from geovideo.codec.remesh import parametrize


@dataclass
class Disk:
    """A mesh opened along a cut.

    ``faces (F', 3)`` index the disk's vertices; ``lift (V', V)`` sparse maps the original
    vertices to them (a copy of a vertex, or the midpoint of a split chord);
    ``face_origin (F',)`` the original face each disk face lies in; ``boundary (B,)`` the
    boundary loop (disk vertices, counter-clockwise); ``boundary_source (B,)`` the original
    vertex of each (a negative id of its own for the midpoint of a split boundary edge).
    """

    faces: np.ndarray
    lift: sparse.csr_matrix
    face_origin: np.ndarray
    boundary: np.ndarray
    boundary_source: np.ndarray

    def positions(self, xyz: np.ndarray) -> np.ndarray:
        """``(T, V', 3)`` disk vertex positions from original ``xyz (T, V, 3)``."""
        T, V, _ = xyz.shape
        flat = np.moveaxis(xyz, 0, 1).reshape(V, -1)
        return np.moveaxis((self.lift @ flat).reshape(-1, T, 3), 1, 0)


def mean_edge_lengths(xyz: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``(E,)`` length of each edge averaged over frames ``xyz (T, V, 3)``."""
    return np.linalg.norm(xyz[:, edges[:, 0]] - xyz[:, edges[:, 1]], axis=-1).mean(axis=0)


def open_disk(faces: np.ndarray, topo: Topology, cut: np.ndarray) -> Disk:
    """Open ``faces`` along the edges where ``cut (E,) bool`` holds (boundary edges always
    count as cut); ``MeshError`` unless the result is one disk."""
    F, V = len(faces), int(faces.max()) + 1
    corner = np.arange(3 * F).reshape(F, 3)
    joined = ~cut & ~topo.boundary_edges
    e = np.flatnonzero(joined)
    f0, f1 = topo.edge_faces[e, 0], topo.edge_faces[e, 1]
    rows, cols = [], []
    for end in (0, 1):
        v = topo.edges[e, end][:, None]
        rows.append(corner[f0, np.argmax(faces[f0] == v, axis=1)])
        cols.append(corner[f1, np.argmax(faces[f1] == v, axis=1)])
    g = sparse.coo_matrix((np.ones(2 * len(e)), (np.concatenate(rows), np.concatenate(cols))), (3 * F, 3 * F))
    n, label = csgraph.connected_components(g, directed=False)
    dfaces = label.reshape(F, 3).astype(np.int64)
    source = np.empty(n, dtype=np.int64)
    source[label] = faces.ravel()
    dtopo = topology(dfaces, n, "cut mesh")
    if len(dtopo.loops) != 1 or dtopo.euler != 1:
        raise MeshError(
            f"the cut leaves {len(dtopo.loops)} boundary loops and Euler characteristic {dtopo.euler}, not a disk"
        )
    dfaces, origin, lift, dtopo = _split_chords(dfaces, dtopo, n, source, V)
    loop = dtopo.loops[0]
    own = np.concatenate([source, -2 - np.arange(len(source), lift.shape[0])])  # a split's midpoint: its own id
    return Disk(dfaces, lift, origin, loop, own[loop])


def _split_chords(faces: np.ndarray, topo: Topology, n: int, source: np.ndarray, V: int):
    """Split every interior edge whose two ends are on the boundary at its midpoint, so that
    every face keeps an interior vertex and none can be flattened onto a side of the square;
    first, while the boundary has fewer than the square's four corners (a part of one or two
    faces), split a boundary edge. ``topo`` is the ``n`` vertices' ``faces``' topology.
    Returns faces, each face's original face, the ``(V', V)`` lift and the faces' topology."""
    rows, cols, vals = list(range(n)), source.tolist(), [1.0] * n
    faces, origin = faces.copy(), np.arange(len(faces))
    lift_of: dict[int, list[tuple[int, float]]] = {}  # a midpoint's original vertices and weights

    def midpoint(a: int, b: int) -> int:
        """A new vertex halfway between disk vertices ``a`` and ``b`` (copies or midpoints)."""
        nonlocal n
        ends = [lift_of[int(x)] if int(x) in lift_of else [(int(source[x]), 1.0)] for x in (a, b)]
        lift_of[n] = [(col, 0.5 * w) for end in ends for col, w in end]
        for col, w in lift_of[n]:
            rows.append(n)
            cols.append(col)
            vals.append(w)
        n += 1
        return n - 1

    while len(topo.loops[0]) < 4:
        e = int(np.flatnonzero(topo.boundary_edges)[0])
        a, b = topo.edges[e]
        f = int(topo.edge_faces[e, 0])
        m = midpoint(a, b)
        tri = faces[f]
        k = int(np.flatnonzero((tri != a) & (tri != b))[0])
        p, q, c = tri[(k + 1) % 3], tri[(k + 2) % 3], tri[k]
        faces[f] = (p, m, c)
        faces = np.concatenate([faces, [[m, q, c]]])
        origin = np.append(origin, origin[f])
        topo = topology(faces, n, "cut mesh")
    while True:
        on_b = np.zeros(n, dtype=bool)
        on_b[topo.edges[topo.boundary_edges].ravel()] = True
        chord = ~topo.boundary_edges & on_b[topo.edges[:, 0]] & on_b[topo.edges[:, 1]]
        if not chord.any():
            break
        touched = np.zeros(len(faces), dtype=bool)
        new_faces, new_origin = [], []
        for ei in np.flatnonzero(chord):
            pair = topo.edge_faces[ei]
            if touched[pair].any():
                continue  # split in the next pass, once this face's new halves exist
            touched[pair] = True
            a, b = topo.edges[ei]  # both on the boundary
            m = midpoint(a, b)
            for f in pair:
                tri = faces[f]
                k = int(np.flatnonzero((tri != a) & (tri != b))[0])  # the corner opposite the chord
                p, q, c = tri[(k + 1) % 3], tri[(k + 2) % 3], tri[k]
                faces[f] = (p, m, c)
                new_faces.append((m, q, c))
                new_origin.append(origin[f])
        faces = np.concatenate([faces, np.array(new_faces, dtype=np.int64)])
        origin = np.concatenate([origin, np.array(new_origin, dtype=np.int64)])
        topo = topology(faces, n, "cut mesh")
    return faces, origin, sparse.coo_matrix((vals, (rows, cols)), shape=(n, V)).tocsr(), topo


# ---------------------------------------------------------------- the cut itself


@dataclass
class EdgeGraph:
    """The mesh's edges as a weighted graph (lengths averaged over frames) for Dijkstra,
    and the way back from a predecessor tree to edge indices."""

    graph: sparse.csr_matrix
    index: dict  # min(u, v) * V + max(u, v) -> edge
    V: int

    @classmethod
    def of(cls, topo: Topology, lengths: np.ndarray, V: int) -> EdgeGraph:
        g = sparse.coo_matrix((lengths, (topo.edges[:, 0], topo.edges[:, 1])), (V, V))
        index = dict(zip((topo.edges[:, 0] * V + topo.edges[:, 1]).tolist(), range(len(topo.edges))))
        return cls((g + g.T).tocsr(), index, V)

    def path(self, pred: np.ndarray, target: int) -> list[int]:
        """Edges from ``target`` back to the root of Dijkstra's predecessor tree ``pred``."""
        out, v = [], target
        while pred[v] >= 0:
            u = int(pred[v])
            out.append(self.index[min(u, v) * self.V + max(u, v)])
            v = u
        return out


def initial_cut(topo: Topology, edges: EdgeGraph) -> np.ndarray:
    """``(E,) bool``: the boundary loops joined by shortest paths, or the diameter path; of a
    surface with handles, a cut graph through them (``handle_cut``)."""
    g = edges.graph
    cut = topo.boundary_edges.copy()
    if topo.euler + len(topo.loops) < 2:  # genus > 0
        return handle_cut(topo, edges)
    if not topo.loops:
        d = csgraph.dijkstra(g, indices=0)
        a = int(np.argmax(d))
        d, pred = csgraph.dijkstra(g, indices=a, return_predecessors=True)
        path = edges.path(pred, int(np.argmax(d)))
        if len(path) == 1:  # a one-edge cut opens nothing (a tetrahedron): go one edge further
            u, w = topo.edges[path[0]]
            nxt = next(e for e in np.flatnonzero((topo.edges == w).any(axis=1)) if u not in topo.edges[e])
            path.append(int(nxt))
        cut[path] = True
        return cut
    joined = set(topo.loops[0].tolist())
    left = [set(loop.tolist()) for loop in topo.loops[1:]]
    while left:
        d, pred, _ = csgraph.dijkstra(g, indices=sorted(joined), return_predecessors=True, min_only=True)
        k, v = min(((k, v) for k, loop in enumerate(left) for v in loop), key=lambda kv: d[kv[1]])
        path = edges.path(pred, v)
        cut[path] = True
        joined |= set(topo.edges[path].ravel().tolist()) | left.pop(k)
    return cut


def handle_cut(topo: Topology, edges: EdgeGraph) -> np.ndarray:
    """``(E,) bool``: a cut graph that opens a surface of any genus into a disk, by the
    tree-cotree construction (Eppstein 2003; Erickson & Whittlesey 2005): a shortest-path
    tree of the vertices, then a spanning tree of the faces across the other edges that
    crosses the edges of longest loops first; every edge it does not cross is cut (with the
    boundary), and dangling branches are pruned. What is left is the boundary and one short
    loop through each handle, joined at the tree's root; ``global_cut`` then adds paths to
    where the stretch is worst, as for any other start."""
    V, E = edges.V, len(topo.edges)
    a, b = topo.edges[:, 0], topo.edges[:, 1]
    dist, pred = csgraph.dijkstra(edges.graph, indices=0, return_predecessors=True)
    in_tree = np.zeros(E, bool)
    child = np.flatnonzero(pred >= 0)
    in_tree[[edges.index[min(int(p), int(v)) * V + max(int(p), int(v))] for p, v in zip(pred[child], child)]] = True
    length = np.asarray(edges.graph[a, b]).ravel()
    loop = dist[a] + dist[b] + length  # the loop each edge closes through the tree
    dual = np.flatnonzero(~in_tree & ~topo.boundary_edges)
    F = len(topo.face_edges)
    weight = loop[dual].max() - loop[dual] + 1.0  # a minimum spanning tree of this crosses long loops first
    f0, f1 = topo.edge_faces[dual, 0], topo.edge_faces[dual, 1]
    tree = csgraph.minimum_spanning_tree(sparse.coo_matrix((weight, (f0, f1)), (F, F)).tocsr()).tocoo()
    crossed = np.zeros(E, bool)
    pair = {(int(x), int(y)): int(e) for x, y, e in zip(f0, f1, dual)}
    for x, y in zip(tree.row.tolist(), tree.col.tolist()):
        crossed[pair[(x, y)] if (x, y) in pair else pair[(y, x)]] = True
    cut = ~crossed
    degree = np.bincount(topo.edges[cut].ravel(), minlength=V)
    at: dict[int, list[int]] = {}  # vertex -> its cut edges, for the pruning
    for e in np.flatnonzero(cut).tolist():
        at.setdefault(int(a[e]), []).append(e)
        at.setdefault(int(b[e]), []).append(e)
    leaves = [v for v in range(V) if degree[v] == 1]
    while leaves:
        v = leaves.pop()
        if degree[v] != 1:
            continue
        e = next(e for e in at[v] if cut[e])
        cut[e] = False
        for w in (int(a[e]), int(b[e])):
            degree[w] -= 1
            if degree[w] == 1:
                leaves.append(w)
    return cut


def curvature_of(xyz: np.ndarray, faces: np.ndarray, topo: Topology) -> np.ndarray:
    """``(V,)`` mean absolute normal curvature per vertex, averaged over four of the frames
    ``xyz (T, V, 3)``: what the signal weights follow (and the feature content of Sect. 4.2.1)."""
    return np.mean([normal_curvature(x, faces, topo.edges) for x in xyz[:: max(1, len(xyz) // 4)]], axis=0)


@dataclass
class CutResult:
    cut: np.ndarray  # (E,) bool
    disk: Disk
    uv: np.ndarray  # (V', 2) on the disk's vertices
    stretch: float  # normalized L2 stretch, averaged over frames
    rounds: int  # paths added to the initial cut
    history: list[float]  # stretch step by step: plain in the search, signal-weighted in the L-BFGS


def parametrize_disk(disk: Disk, xyz: np.ndarray, iterations: int, patience: int = 3):
    """Square boundary by arc length (mean over frames), then stretch minimization."""
    pos = disk.positions(xyz)
    loop = disk.boundary
    edge_len = np.linalg.norm(pos[:, loop] - pos[:, np.roll(loop, -1)], axis=-1).mean(axis=0)
    uv_b = parametrize.square_boundary(loop, edge_len)
    return parametrize.minimize_stretch(disk.faces, pos, loop, uv_b, iterations, patience)


def _worst_vertex(disk: Disk, start: parametrize.Stretch, faces: np.ndarray, far: np.ndarray) -> int:
    """The vertex of largest stretch in the mean-value map (which exaggerates stretch where
    the surface still needs a cut, as Gu et al. use Floater's) among those ``far`` from the
    cut: next to the cut the largest stretch sits at the tip of the last path, and a path
    of one or two edges from there rarely helps (without a minimum distance the search
    stalls; tests/bench/geometry_video.py prints the stretch reached)."""
    per_vertex = np.zeros(len(far))
    np.maximum.at(per_vertex, faces[disk.face_origin].ravel(), np.repeat(start.l2sq, 3))
    per_vertex[~far] = -1
    return int(np.argmax(per_vertex)) if per_vertex.max() >= 0 else -1


def global_cut(
    xyz: np.ndarray,
    faces: np.ndarray,
    topo: Topology,
    rounds: int = 8,
    search_iterations: int = 12,
    refine: int = 1500,
    min_distance: float = 0.08,
    signal: float = 1.5,
    curvature: np.ndarray | None = None,
    progress: Callable[[str], None] | None = None,
) -> CutResult:
    """Cut and parametrization for frames ``xyz (T, V, 3)`` (pass a subset of a long clip).

    Each of ``rounds`` rounds adds the path to the worst vertex at least ``min_distance`` x
    the bounding-box diagonal from the cut, and re-parametrizes (mean-value start and up to
    ``search_iterations`` reweightings); the cut of least stretch is kept. Gu et al. stop
    at the first round that does not improve; on a long-legged clip the stretch can get
    worse for several rounds before cutting the legs brings it far below round 0's, so every
    round is tried. When no vertex is that far from the cut any more, the distance is
    halved (twice at most). The kept map then gets ``refine`` L-BFGS iterations on the
    stretch itself, each face's term weighted by ``(curvature / mean curvature) ** signal``
    (0 for plain geometric stretch; ``curvature (V,)`` per vertex, from
    ``curvature_of(xyz, ...)`` unless given). The weighting spends the grid's samples where
    the surface bends, which lowers the remeshing error (tests/bench/geometry_video.py prints
    it; ``signal`` 1.5 was the best of those tried).
    """
    say = progress or (lambda msg: None)
    V = xyz.shape[1]
    diagonal = float(np.linalg.norm(np.ptp(xyz[0], axis=0)))
    edges = EdgeGraph.of(topo, mean_edge_lengths(xyz, topo.edges), V)
    cut = initial_cut(topo, edges)
    disk = open_disk(faces, topo, cut)
    p = parametrize_disk(disk, xyz, search_iterations, patience=2)
    say(f"cut round 0: {int(cut.sum())} cut edges, stretch {p.stretch:.4f}")
    best, reach = (cut, disk, p, 0), min_distance
    for r in range(1, rounds + 1):
        on_cut = np.zeros(V, dtype=bool)
        on_cut[topo.edges[cut].ravel()] = True
        dist, pred, _ = csgraph.dijkstra(
            edges.graph, indices=np.flatnonzero(on_cut), return_predecessors=True, min_only=True
        )
        target = _worst_vertex(disk, p.start, faces, dist >= reach * diagonal)
        while target < 0 and reach > min_distance / 4:  # every vertex is near the cut: look closer
            reach /= 2
            target = _worst_vertex(disk, p.start, faces, dist >= reach * diagonal)
        if target < 0:
            break
        cut = cut.copy()
        cut[edges.path(pred, target)] = True
        disk = open_disk(faces, topo, cut)
        p = parametrize_disk(disk, xyz, search_iterations, patience=2)
        say(f"cut round {r}: {int(cut.sum())} cut edges, stretch {p.stretch:.4f}")
        if p.stretch < best[2].stretch:
            best = (cut, disk, p, r)
    cut, disk, p, done = best
    say(f"cut: round {done} kept, {int(cut.sum())} edges, stretch {p.stretch:.4f}")
    weights = None
    if signal:
        # Signal-specialized (Sander et al. 2002): stretch weighted by curvature, so curved parts
        # get more pixels and flat ones fewer; the floor keeps flat parts from losing all of theirs.
        kappa = curvature_of(xyz, faces, topo) if curvature is None else curvature
        per_face = kappa[faces[disk.face_origin]].mean(axis=1)
        if np.mean(per_face) > 0:  # a flat sheet has no curvature to follow
            weights = np.clip(per_face / np.mean(per_face), 0.1, 20.0) ** signal
    uv, more = parametrize.optimize_stretch(
        p.uv, p.metric.reweighted(weights), disk.boundary, refine,
        progress=lambda what, s: say(f"{what}: weighted stretch {s:.4f}"),
    )  # fmt: skip
    final = parametrize.stretch(uv, p.metric).norm
    return CutResult(cut, disk, uv, final, done, p.history + more[1:])


__all__ = ["CutResult", "Disk", "global_cut", "initial_cut", "open_disk"]
