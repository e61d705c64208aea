"""Mesh sequence -> geometry video: validate, cut, parametrize, sample (``convert``), and the
clip file (``.npz``) that carries the result to the encoder and the post-processing.

The clip file holds ``frames (T, N, N, 3) float32``, ``vertices`` (the source mesh's vertex
count, for bpv), ``partners (4 (N-1),) int64`` (each perimeter pixel's partner across the
cut, see ``sampling``), ``features (N, N) float32`` (Sect. 4.2.1's feature content), and
``stretch`` (the map's normalized L2 stretch, averaged over frames) and ``gof`` (the GOF
size asked for at conversion, 0 for the encoder's default). It also carries the source mesh
for the connectivity block and the refinement (``source/connectivity.py``): ``faces (F, 3) int64``,
``uv (V, 2)`` each source vertex's place in the square on a grid of ``uv_bits`` bits,
``positions (T, V, 3) float32`` the source frames, and ``texcoords (K, 2)`` with
``corner_texcoords (F, 3)`` where the source has ``vt``, ``charts (C, 3)`` the tiles of a
multi-chart video (``charts``; ``partners`` is then absent) and ``twins (V,)`` each vertex's
representative where texture seams duplicated vertices (``mesh.twins``). Coordinates are
measured from ``origin (3,) float64`` where the clip has one (a clip far from 0, ``_centred``).
"""

from __future__ import annotations

import os
import struct
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import sparse
from threadpoolctl import threadpool_limits

from geovideo.codec.errors import FormatError, MeshError
from geovideo.codec.mesh import (
    FileFrames,
    Frames,
    Sequence,
    Shifted,
    chunks,
    collapsed,
    columns,
    face_areas,
    loose_places,
    orient,
    split_fans,
    topology,
    twins,
    validate,
)
from geovideo.codec.mesh.formats import MAX_COORDINATE
from geovideo.codec.remesh import charts, cut, sampling
from geovideo.codec.source import connectivity
from geovideo.codec.source.connectivity import Connectivity


@dataclass
class GeometryVideo:
    frames: np.ndarray | Frames  # (T, N, N, 3) float32, held or made on demand (``convert(lazy=True)``, ``load``)
    vertices: int = 0  # of the source mesh; 0 = unknown
    partners: np.ndarray | None = None  # (4 (N-1),) int64
    features: np.ndarray | None = None  # (N, N) float32
    stretch: float = float("nan")
    gof: int = 0  # frames per GOF the encoder should use; 0 = its default
    info: dict = field(default_factory=dict)  # what convert measured: times, cut, stretch history
    connectivity: Connectivity | None = None  # the source mesh's faces, uv, vt
    positions: np.ndarray | Frames | None = None  # (T, V, 3) float32 (or read on demand): the source frames
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) float64: coordinates are from here

    @property
    def size(self) -> int:
        return self.frames.shape[1]


CUT_ROUNDS = 8
"""Paths the cut search may add to the initial cut, by default (``convert``, ``--cut-rounds``)."""


def cut_frames(count: int, limit: int) -> np.ndarray:
    """The frames the cut and the stretch are averaged over: all, or ``limit`` evenly spaced."""
    return np.unique(np.linspace(0, count - 1, min(count, limit)).round().astype(int))


def auto_size(vertices: int) -> int:
    """The grid size for a mesh of ``vertices``: the smallest power of two N with N^2 >= 4 x
    vertices, 64..512, so that the grid follows the mesh. Against the next size up it wins at
    low rates, loses near its own (higher) remeshing floor, which the source mesh's refinement
    goes past anyway, and costs the player a quarter of the work (tests/bench/rd.py,
    ``--methods ours-256,ours`` and ``source-N``)."""
    n = 64
    while n < 512 and n * n < 4 * vertices:
        n *= 2
    return n


def convert(
    seq: Sequence,
    size: int = 512,
    cut_rounds: int = CUT_ROUNDS,
    stretch_frames: int = 16,
    progress: Callable[[str], None] | None = None,
    lazy: bool = False,
) -> GeometryVideo:
    """The geometry video of ``seq`` on a ``size`` x ``size`` grid.

    Cut and parametrization use ``stretch_frames`` evenly spaced frames (all frames of a
    shorter clip); sampling uses every frame, all at once, or with ``lazy`` as the frames are
    asked for (``sampling.Sampled``: a long clip's video is never held whole). BLAS runs on
    one thread here: its sums come out in an order that depends on the thread count, and the
    stretch search amplifies the last bit, so the same mesh gives the same geometry video in
    any process (a batch's cluster workers run with other thread counts than a shell).
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _convert(seq, size, cut_rounds, stretch_frames, progress, lazy)


def _convert(seq: Sequence, size: int, cut_rounds: int, stretch_frames: int, progress, lazy: bool) -> GeometryVideo:
    if not 8 <= size <= 4096:
        raise ValueError(f"grid size {size} is outside 8..4096")
    say = progress or (lambda msg: None)
    times = {}
    t0 = time.perf_counter()
    given, (seq, twice) = seq, _set_aside(seq, say)
    seq, turned = _oriented(seq, say)
    whole, V = seq, seq.vertices.shape[1]
    seq, parted = _parted(seq, say)
    topo = validate(seq, warn=say)
    times["validate"] = time.perf_counter() - t0
    seq, origin = _centred(seq)
    if any(origin):
        at = ", ".join(f"{v:.9g}" for v in origin)
        say(f"the clip lies farther from 0 than its size: its coordinates are measured from its first frame's "
            f"centre ({at}), where float32 keeps their precision")  # fmt: skip
    source = seq  # the mesh the stream carries; seq becomes the surface the video is made of
    if parted is not None:
        source = Sequence(columns(seq.vertices, np.arange(V)), whole.faces, whole.names, whole.texcoords,
                          whole.corner_texcoords)  # fmt: skip
    rep = twins(seq.vertices, seq.faces, parted)
    if rep is not None:  # one surface across texture seams: parametrized welded, restored in the stream
        n = len(rep)
        own = np.flatnonzero(rep == np.arange(n))
        index = np.full(n, -1, np.int64)
        index[own] = np.arange(len(own))
        seq = Sequence(columns(seq.vertices, own), index[rep[seq.faces]], seq.names)
        topo = topology(seq.faces, len(own))
        say(f"welded {n - len(own)} vertices that share their place with another in every frame (texture seams)")
    used, place = loose_places(np.asarray(seq.vertices[0], np.float64), seq.faces)
    if len(used) < seq.vertices.shape[1]:  # vertices in no face: the surface without them; each samples its nearest
        seq = Sequence(columns(seq.vertices, used), np.searchsorted(used, seq.faces), seq.names)
        topo = topology(seq.faces, len(used))
    parts = charts.components(seq.faces, seq.vertices.shape[1])
    say(f"validated: {seq.frames} frames, {V} vertices, {len(source.faces)} faces, "
        f"{len(topo.loops)} boundary loops, {len(parts)} part{'s' if len(parts) > 1 else ''}")  # fmt: skip
    which = cut_frames(seq.frames, stretch_frames)
    sub = seq.vertices[which]
    t0 = time.perf_counter()
    curvature = cut.curvature_of(sub, seq.faces, topo)  # the signal weights and the feature map both use it
    bits = connectivity.uv_bits_for(size)
    if len(parts) == 1:
        res = cut.global_cut(sub, seq.faces, topo, rounds=cut_rounds, curvature=curvature, progress=say)
        times["cut and parametrize"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        smp = sampling.sampler(res.disk, res.uv, size)
        partners = sampling.partners(res.disk, res.uv, size)
        features = sampling.pixel_features(smp, sub[0], seq.faces, curvature)
        uv = connectivity.quantize_uv(connectivity.source_uv(res.disk.lift, res.uv, seq.vertices.shape[1]), bits)
        stretch, tiles = res.stretch, None
        info: dict[str, Any] = {"cut_edges": int(res.cut.sum()), "cut_rounds": res.rounds}
    else:
        smp, features, uv, stretch, tiles, info = _charts(seq, sub, parts, size, cut_rounds, curvature, say)
        times["cut and parametrize"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        partners = None  # one square's exact partners; a multi-chart video's stitching maps each tile (post/side.py)
        uv = charts.snap(connectivity.quantize_uv(uv, bits), tiles, size)
        info["charts"] = len(tiles)
    frames = smp.frames(seq.vertices) if lazy else smp.sample(seq.vertices)
    uv = connectivity.fit_places(np.asarray(frames[which]), sub, uv, bits, tiles)  # on the stretch's frames
    times["sample"] = time.perf_counter() - t0
    say(f"{'sampler for' if lazy else 'sampled'} {seq.frames} frames on {size}x{size}: stretch {stretch:.4f}")
    info["times"] = times
    uv = uv[place]
    if rep is not None:
        uv = uv[index[rep]]
        rep = rep[:V]  # a source vertex's twin is a source vertex (never one of its fans, which come after)
    faces, corners = source.faces, source.corner_texcoords
    if twice is not None:  # the stream keeps every face, in the source's order
        faces = _put_back(given.faces, faces, twice)
        turned = _put_back(np.zeros(len(twice), bool), turned, twice)
        if corners is not None and given.corner_texcoords is not None:
            corners = _put_back(given.corner_texcoords, corners, twice)
    conn = connectivity.Connectivity(faces, uv[:V], bits, source.texcoords, corners, tiles, rep,
                                     None if turned is None or not turned.any() else turned)  # fmt: skip
    held = not isinstance(source.vertices, Frames)  # a point cache's are float32 already, read on demand
    return GeometryVideo(frames, V, partners, features, stretch, info=info, connectivity=conn,
                         positions=np.asarray(source.vertices, np.float32) if held else source.vertices,
                         origin=origin)  # fmt: skip


def _centred(seq: Sequence) -> tuple[Sequence, np.ndarray]:
    """``seq`` measured from the centre of its first frame's box, and that centre (float64),
    where the centre lies farther from 0 than the box's diagonal: every array downstream
    (the video, the source positions, the decoders' arithmetic) is float32, whose step at
    the clip's coordinates would otherwise grow with that distance. Else ``seq`` and 0."""
    first = np.asarray(seq.vertices[0], np.float64)
    lo, hi = first.min(axis=0), first.max(axis=0)
    centre = (lo + hi) / 2
    if not np.linalg.norm(centre) > np.linalg.norm(hi - lo):
        return seq, np.zeros(3)
    held = not isinstance(seq.vertices, Frames)
    moved = np.asarray(seq.vertices, np.float64) - centre if held else Shifted(seq.vertices, centre)
    return Sequence(moved, seq.faces, seq.names, seq.texcoords, seq.corner_texcoords), centre


def _set_aside(seq: Sequence, say) -> tuple[Sequence, np.ndarray | None]:
    """``seq`` without the faces that name a vertex twice, and which those were (``(F,)
    bool``, None where there are none); ``say`` warns of them. They have no surface: the
    video is made without them, and the stream keeps them as they are. A mesh of nothing
    else is left to ``validate`` to refuse."""
    if not _indexed(seq):
        return seq, None
    f = np.asarray(seq.faces)
    twice = collapsed(f)
    if not twice.any() or twice.all():
        return seq, None
    n = int(twice.sum())
    say(f"warning: {n} face{'s name' if n > 1 else ' names'} a vertex twice (face {int(np.argmax(twice)) + 1} "
        "first): no surface, so left out of the geometry video; decoded as given")  # fmt: skip
    corners = seq.corner_texcoords
    corners = np.asarray(corners)[~twice] if corners is not None and np.shape(corners) == f.shape else corners
    return Sequence(seq.vertices, f[~twice], seq.names, seq.texcoords, corners), twice


def _put_back(given: np.ndarray, kept: np.ndarray | None, twice: np.ndarray) -> np.ndarray:
    """``given`` (one row per source face) with the rows of the faces ``_set_aside`` kept replaced by ``kept``."""
    out = np.array(given, copy=True)
    if kept is not None:
        out[~twice] = kept
    return out


def _indexed(seq: Sequence) -> bool:
    """Whether ``seq``'s faces are rows of three indices into its vertices (else ``validate``
    names what is wrong with them)."""
    f, V = np.asarray(seq.faces), seq.vertices.shape[1]
    return f.ndim == 2 and f.shape[1:] == (3,) and len(f) > 0 and f.min() >= 0 and f.max() < V


def _plain_triangles(seq: Sequence) -> bool:
    """Whether ``seq``'s faces are triangles of three distinct vertices of its own."""
    return _indexed(seq) and not collapsed(seq.faces).any()


def _parted(seq: Sequence, say) -> tuple[Sequence, np.ndarray | None]:
    """``seq`` with each vertex whose faces form several fans (a "bowtie", or the ends of an
    edge of three faces) parted into one vertex per fan (``mesh.split_fans``: appended, each
    at its original's place in every frame), and the new vertices' originals; ``say`` warns
    of them. The video is made of the parted surface; the stream carries the source's faces,
    and each such vertex decodes at the place of its first fan."""
    if not _plain_triangles(seq):
        return seq, None
    V = seq.vertices.shape[1]
    faces, parted = split_fans(seq.faces, V)
    if parted is None:
        return seq, None
    joints = np.unique(parted)
    names = ", ".join(str(v + 1) for v in joints[:5]) + (" ..." if len(joints) > 5 else "")
    n = len(joints)
    say(f"warning: {n} non-manifold vert{'ices' if n > 1 else 'ex'} ({names}), where parts or sheets of faces "
        "meet (at the vertex, or along an edge of three or more faces): parametrized as one vertex per fan of "
        "faces, decoded as one")  # fmt: skip
    vertices = columns(seq.vertices, np.r_[np.arange(V), parted])
    return Sequence(vertices, faces, seq.names, seq.texcoords, seq.corner_texcoords), parted


def _oriented(seq: Sequence, say) -> tuple[Sequence, np.ndarray | None]:
    """``seq`` with its faces wound consistently (``mesh.orient``: what the cut, the face walk
    and the normals need), and which faces that turned; ``say`` warns of them. The stream
    keeps which were turned, and a decoder writes them back as they came."""
    if not _plain_triangles(seq):
        return seq, None
    f, V = np.asarray(seq.faces), seq.vertices.shape[1]
    faces, turned = orient(f, V)
    if turned is None:
        return seq, None
    corners = seq.corner_texcoords
    if corners is not None and np.shape(corners) == np.shape(faces):
        corners = np.asarray(corners).copy()
        corners[turned] = corners[turned][:, [0, 2, 1]]
    n = int(turned.sum())
    say(f"warning: {n} face{'s are' if n > 1 else ' is'} wound against {'their' if n > 1 else 'its'} neighbours "
        f"(face {int(np.argmax(turned)) + 1} first): coded turned, and decoded as they came")  # fmt: skip
    return Sequence(seq.vertices, faces, seq.names, seq.texcoords, corners), turned


def _charts(seq: Sequence, sub: np.ndarray, parts: list[np.ndarray], size: int, rounds: int, curvature, say):
    """A multi-chart geometry video's sampler (its empty pixels filled), feature map, source
    uv (unquantized), stretch (area-weighted over parts), tiles and ``info`` (cut edges over
    all parts, the most rounds any part's cut kept): each part cut and
    parametrized on its own, turned to the same orientation in the square (the connectivity
    block's face walk assumes one), and placed on its tile (``charts``)."""
    V = seq.vertices.shape[1]
    part_of = np.empty(V, np.int64)
    for k, verts in enumerate(parts):
        part_of[verts] = k
    found = []
    for k, verts in enumerate(parts):
        remap = np.full(V, -1, np.int64)
        remap[verts] = np.arange(len(verts))
        faces = remap[seq.faces[part_of[seq.faces[:, 0]] == k]]
        xyz = sub[:, verts]
        res = cut.global_cut(xyz, faces, topology(faces, len(verts), f"part {k + 1}"), rounds=rounds,
                             curvature=curvature[verts])  # fmt: skip
        if connectivity.orientation(res.uv, res.disk.faces) < 0:  # mirrored: turn it over
            res.uv[:, 0] = 1 - res.uv[:, 0]
        area = float(face_areas(xyz, faces).sum(axis=-1).mean())
        found.append((verts, faces, res, area))
        say(f"part {k + 1}/{len(parts)}: {len(verts)} vertices, {int(res.cut.sum())} cut edges, "
            f"stretch {res.stretch:.4f}")  # fmt: skip
    tiles = charts.layout(np.array([f[3] for f in found]), size)
    say(
        f"{len(tiles)} charts packed on {size}x{size}: tiles of {', '.join(str(n) for n in tiles[:8, 2])}"
        + (" ..." if len(tiles) > 8 else "")
        + f" pixels, {np.mean(charts.labels(tiles, size) < 0):.1%} empty"
    )
    rows, cols, vals = [], [], []
    features = np.zeros((size, size), np.float32)
    uv = np.zeros((V, 2))
    for (verts, faces, res, _), (r, c, n) in zip(found, tiles):
        smp = sampling.sampler(res.disk, res.uv, int(n))
        m = smp.matrix.tocoo()
        i, j = np.divmod(m.row, n)
        rows.append((r + i) * size + c + j)
        cols.append(verts[m.col])
        vals.append(m.data)
        features[r : r + n, c : c + n] = sampling.pixel_features(smp, sub[0][verts], faces, curvature[verts])
        uv[verts] = charts.place(connectivity.source_uv(res.disk.lift, res.uv, len(verts)), (r, c, n), size)
    matrix = sparse.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), (size * size, V))
    smp = sampling.Sampler(size, matrix.tocsr(), None, charts.Fill.of(tiles, size))
    weights = np.array([f[3] for f in found])
    stretch = float(np.sum(weights * [f[2].stretch for f in found]) / weights.sum())
    info: dict[str, Any] = {"cut_edges": sum(int(f[2].cut.sum()) for f in found),
                            "cut_rounds": max(f[2].rounds for f in found)}  # fmt: skip
    return smp, features, uv, stretch, tiles, info


# ---------------------------------------------------------------- the clip file


def save(path: str | Path, gv: GeometryVideo) -> None:
    """``gv`` as a clip file (an uncompressed ``.npz``); the frames and source positions are
    written a few frames at a time, so that frames made on demand are never held whole."""
    arrays: dict[str, Any] = {"frames": gv.frames, "vertices": np.int64(gv.vertices),
                              "stretch": np.float64(gv.stretch), "gof": np.int64(gv.gof)}  # fmt: skip
    if any(gv.origin):
        arrays["origin"] = np.asarray(gv.origin, np.float64)
    if gv.partners is not None:
        arrays["partners"] = gv.partners
    if gv.features is not None:
        arrays["features"] = gv.features
    if gv.connectivity is not None:
        c = gv.connectivity
        arrays.update(faces=c.faces, uv=c.uv, uv_bits=np.int64(c.uv_bits), positions=gv.positions)
        if c.texcoords is not None:
            arrays.update(texcoords=c.texcoords, corner_texcoords=c.corner_texcoords)
        if c.charts is not None:
            arrays.update(charts=c.charts)
        if c.twins is not None:
            arrays.update(twins=c.twins)
        if c.turned is not None:
            arrays.update(turned=c.turned)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED, allowZip64=True) as z:
        for name, a in arrays.items():
            with z.open(f"{name}.npy", "w", force_zip64=True) as f:
                if name in STREAMED:
                    header = {"descr": "<f4", "fortran_order": False, "shape": tuple(a.shape)}
                    np.lib.format.write_array_header_1_0(f, header)
                    for _, part in chunks(a):
                        f.write(np.ascontiguousarray(part, "<f4").tobytes())
                else:
                    np.lib.format.write_array(f, np.asanyarray(a), allow_pickle=False)


STREAMED = ("frames", "positions")
"""The clip file's arrays that grow with the clip: float32, written and (``load(lazy=True)``)
read a few frames at a time."""


def load(path: str | Path, lazy: bool = False) -> GeometryVideo:
    """A clip file, checked: ``MeshError`` naming what is missing or malformed. With ``lazy``
    the frames and source positions are read from the file as they are asked for
    (``mesh.FileFrames``), where the file stores them uncompressed, as ``save`` does."""
    try:
        stored = _stored_arrays(path) if lazy else {}
        with np.load(path, allow_pickle=False) as z:
            if "frames" not in z:
                raise MeshError(f"{path}: no 'frames' array")
            frames: np.ndarray | Frames = (
                stored["frames"] if "frames" in stored else np.asarray(z["frames"], dtype=np.float32)
            )
            vertices = int(z["vertices"]) if "vertices" in z else 0
            partners = np.asarray(z["partners"], dtype=np.int64) if "partners" in z else None
            features = np.asarray(z["features"], dtype=np.float32) if "features" in z else None
            stretch = float(z["stretch"]) if "stretch" in z else float("nan")
            gof = int(z["gof"]) if "gof" in z else 0
            origin = np.asarray(z["origin"], np.float64) if "origin" in z else np.zeros(3)
            source = {k: stored[k] if k in stored else np.asarray(z[k]) for k in SOURCE_KEYS if k in z}
    except MeshError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise MeshError(f"cannot read {path}: {e}") from None
    if frames.ndim != 4 or frames.shape[-1] != 3 or 0 in frames.shape:
        raise MeshError(f"{path}: 'frames' must be (T, H, W, 3), got {frames.shape}")
    N = frames.shape[1]
    if partners is not None and (
        partners.shape != (4 * (N - 1),) or partners.min() < -1 or partners.max() >= 4 * (N - 1)
    ):
        raise MeshError(f"{path}: 'partners' must be 4 (N-1) perimeter indices or -1")
    if features is not None and features.shape != frames.shape[1:3]:
        raise MeshError(f"{path}: 'features' must be {frames.shape[1:3]}, got {features.shape}")
    if not 0 <= gof <= 64:
        raise MeshError(f"{path}: 'gof' must be 0..64, got {gof}")
    if origin.shape != (3,) or not np.all(np.abs(origin) <= MAX_COORDINATE):  # NaN fails too
        raise MeshError(f"{path}: 'origin' must be 3 finite coordinates within +-{MAX_COORDINATE:g}")
    conn, positions = _source(path, source, frames.shape[0], vertices, N) if source else (None, None)
    return GeometryVideo(frames, vertices, partners, features, stretch, gof, connectivity=conn, positions=positions,
                         origin=origin)  # fmt: skip


LOCAL_HEADER = struct.Struct("<4s22xHH")  # a zip member's local header: signature ... name and extra lengths


def _stored_arrays(path: str | Path) -> dict[str, FileFrames]:
    """The clip file's ``STREAMED`` arrays that it stores uncompressed as C-order float32, as
    frames read from the file on demand."""
    out = {}
    with zipfile.ZipFile(path) as z, open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        for name in STREAMED:
            try:
                info = z.getinfo(f"{name}.npy")
            except KeyError:
                continue
            if info.compress_type != zipfile.ZIP_STORED:
                continue
            f.seek(info.header_offset)
            signature, name_length, extra_length = LOCAL_HEADER.unpack(f.read(LOCAL_HEADER.size))
            if signature != b"PK\x03\x04":
                raise MeshError(f"{path}: '{name}' has no local zip header")
            f.seek(info.header_offset + LOCAL_HEADER.size + name_length + extra_length)
            start = f.tell()
            version = np.lib.format.read_magic(f)
            read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, fortran, dtype = read(f)
            if fortran or dtype != np.dtype("<f4") or len(shape) < 2:
                continue
            offset = f.tell()
            end = offset + 4 * int(np.prod(shape))
            if end - start != info.file_size or end > size:
                raise MeshError(f"{path}: '{name}' is cut short")
            out[name] = FileFrames(path, offset, shape, np.float32)
    return out


SOURCE_KEYS = ("faces", "uv", "uv_bits", "positions", "texcoords", "corner_texcoords", "charts", "twins", "turned")


def _source(path, z: dict, frames: int, vertices: int, size: int):
    """The clip file's source mesh, checked; ``MeshError`` naming the array that is wrong."""
    missing = [k for k in SOURCE_KEYS[:4] if k not in z]
    if missing:
        raise MeshError(f"{path}: has a source mesh but no {missing[0]!r}")
    faces, uv, positions = z["faces"].astype(np.int64), z["uv"].astype(np.float64), z["positions"]
    if uv.shape != (vertices, 2) or not np.all((uv >= 0) & (uv <= 1)):
        raise MeshError(f"{path}: 'uv' must be ({vertices}, 2) in [0, 1]")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0 or faces.min() < 0 or faces.max() >= vertices:
        raise MeshError(f"{path}: 'faces' must be (F, 3) indices into {vertices} vertices")
    if positions.shape != (frames, vertices, 3) or not all(np.isfinite(p).all() for _, p in chunks(positions)):
        raise MeshError(f"{path}: 'positions' must be ({frames}, {vertices}, 3) and finite")
    bits = int(z["uv_bits"])
    if not 8 <= bits <= 24:
        raise MeshError(f"{path}: 'uv_bits' must be 8..24")
    tc = ct = None
    if "texcoords" in z or "corner_texcoords" in z:
        tc, ct = z.get("texcoords"), z.get("corner_texcoords")
        if tc is None or ct is None or tc.ndim != 2 or tc.shape[1] != 2 or ct.shape != faces.shape:
            raise MeshError(f"{path}: 'texcoords' (K, 2) and 'corner_texcoords' (F, 3) go together")
        if len(tc) == 0 or ct.min() < 0 or ct.max() >= len(tc):
            raise MeshError(f"{path}: 'corner_texcoords' refer outside 'texcoords'")
        tc, ct = tc.astype(np.float32), ct.astype(np.int64)
    tiles, uv, rep = None, connectivity.quantize_uv(uv, bits), None
    if "twins" in z:
        rep = z["twins"].astype(np.int64)
        if rep.shape != (vertices,) or rep.min() < 0 or np.any(rep > np.arange(vertices)) or np.any(rep[rep] != rep):
            raise MeshError(f"{path}: 'twins' must give each of {vertices} vertices a representative at or before it")
        uv = uv[rep]
    if "charts" in z:
        tiles = z["charts"].astype(np.int64)
        try:
            charts.check(tiles, size)
            uv = charts.snap(uv, tiles, size)
        except FormatError as e:
            raise MeshError(f"{path}: 'charts': {e}") from None
    turned = None
    if "turned" in z:
        turned = np.asarray(z["turned"])
        if turned.shape != (len(faces),) or turned.dtype != bool:
            raise MeshError(f"{path}: 'turned' must be ({len(faces)},) bool")
    held = not isinstance(positions, Frames)
    return connectivity.Connectivity(faces, uv, bits, tc, ct, tiles, rep, turned), positions.astype(
        np.float32
    ) if held else positions
