"""The source mesh in the stream: its faces, each vertex's place in the parameter square and
its texture coordinates (the *connectivity block*, once per file), and sampling a decoded
geometry image back at the source vertices.

A decoder that has the block returns the user's own mesh: the source's vertex count and
order, its faces, its ``vt``; every vertex is one sample of the geometry image, so a closed
source decodes closed (a vertex on the cut takes one side of it, always the same one). A
vertex's place is its parametrization's, moved by the encoder to where the geometry image
passes closest to it (``fit_places``): a decoder only reads it.

Layout of the block (FORMAT.md, "Connectivity block"): a small fixed part, then the faces
as a range-coded walk (``face_walk``) and lzma streams (raw LZMA2, no container) of the other
integer arrays, each transformed first so that it compresses (``packing``); sizes come from
the fixed part and the header, never from the compressed data, so a decoder's allocations
are bounded before it inflates anything.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from geovideo.codec.errors import FormatError
from geovideo.codec.mesh.formats import MAX_FACES, MAX_VERTICES
from geovideo.codec.mesh.sequence import collapsed
from geovideo.codec.remesh import charts
from geovideo.codec.source import _vertices, face_walk
from geovideo.codec.source.packing import (
    METHODS,
    best_indices,
    deflate,
    inflate,
    pack_indices,
    unpack_indices,
    unzigzag,
    zigzag,
)

FIXED = struct.Struct("<IIBBBBI")  # faces F, texcoords K, uv bits, orientation, vt method, flags, parts
PART = struct.Struct("<I")  # compressed length of each stream that follows
COUNT = struct.Struct("<I")  # how many collapsed faces, raw, before their lzma stream
OPTIONAL = (("vt indices", 1), ("vt", 1), ("twins", 4), ("turned faces", 8), ("collapsed faces", 16), ("charts", 2))
"""The streams after the uv and the faces, in their order, each with the flag that says it is there."""
MAX_TEXCOORDS = 1 << 26


@dataclass
class Connectivity:
    """What a decoder needs to return the source mesh.

    ``faces (F, 3) int64`` the source's triangles, each with its orientation, all wound
    one way (``turned`` says which the source winds the other; ``pack`` stores them in the
    order of ``canonical``, and ``unpack`` returns that order);
    ``uv (V, 2) float64`` each vertex's position in the parameter square (``u`` along
    columns, ``v`` along rows, both in [0, 1], on the grid of ``uv_bits`` bits: that is what
    the stream stores); ``texcoords (K, 2) float32`` and ``corner_texcoords (F, 3) int64``
    the OBJ's ``vt`` and the index of each face corner's, or None where the source has none;
    ``charts`` the tiles of a multi-chart geometry video (each vertex's uv then lies on its
    part's tile: ``charts.snap``), or None; ``twins`` each vertex's representative where a
    texture seam duplicated vertices (``mesh.twins``: a twin has its representative's uv and
    decodes to its position at every prefix), or None.
    """

    faces: np.ndarray
    uv: np.ndarray
    uv_bits: int = 16
    texcoords: np.ndarray | None = None
    corner_texcoords: np.ndarray | None = None
    charts: np.ndarray | None = None  # (C, 3) tiles (row, column, side) of a multi-chart video (charts.py)
    twins: np.ndarray | None = None  # (V,) each vertex's representative (mesh.twins), None if all are their own
    turned: np.ndarray | None = None  # (F,) bool: faces the source winds against their neighbours (mesh.orient)

    @property
    def vertices(self) -> int:
        return len(self.uv)

    def as_given(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The faces and their ``corner_texcoords`` wound as the source winds them: ``faces``
        with the ``turned`` ones turned back (``faces`` themselves are wound consistently,
        as the geometry video, the refinement's normals and a renderer need them)."""
        if self.turned is None:
            return self.faces, self.corner_texcoords
        f, ct = self.faces.copy(), None if self.corner_texcoords is None else self.corner_texcoords.copy()
        f[self.turned] = f[self.turned][:, [0, 2, 1]]
        if ct is not None:
            ct[self.turned] = ct[self.turned][:, [0, 2, 1]]
        return f, ct


def uv_bits_for(size: int) -> int:
    """Bits per parameter coordinate on an ``size`` x ``size`` grid: a quarter of a pixel.
    Sampling a little off a vertex's exact place moves it along the surface, which the
    surface distance hardly sees; the refinement layer corrects what is left."""
    return min(24, max(8, int(np.ceil(np.log2(max(size - 1, 1)))) + 2))


def quantize_uv(uv: np.ndarray, bits: int) -> np.ndarray:
    """``uv`` on the grid of ``bits`` bits, as the decoder will see it."""
    scale = (1 << bits) - 1
    return np.rint(np.clip(uv, 0.0, 1.0) * scale) / scale


FIT_RADIUS = 4
"""How far (in steps of the uv grid) ``fit_places`` looks around a vertex's parametrization."""


def fit_places(images: np.ndarray, positions: np.ndarray, uv: np.ndarray, bits: int,
               tiles: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """``uv (V, 2)`` (on the grid of ``bits`` bits, snapped to ``tiles`` where given) moved, each
    vertex within ``FIT_RADIUS`` steps, to where the geometry images ``images (T, N, N, 3)``
    pass closest to it: the least squared distance to its ``positions (T, V, 3)`` summed over
    the frames, the nearer place on a tie. Bilinear sampling between pixels is not the
    parametrization's piecewise-linear map, so at the parametrization's own place a vertex
    samples a point beside it on the surface, an error the refinement would pay for; any
    place is as cheap to store, and a decoder reads the place, not how it was chosen.
    A vertex stays on the tile it is on, where ``charts.snap`` leaves it."""
    size, scale = images.shape[1], (1 << bits) - 1
    q = np.rint(np.clip(uv, 0, 1) * scale).astype(np.int64)
    positions = np.asarray(positions, np.float32)
    stays = None if tiles is None else _stays_on_tile(q, tiles, size, scale)

    def cost(places: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        at = places / scale if tiles is None else charts.snap(places / scale, tiles, size)
        d = sample(images, at) - positions
        return np.einsum("tvc,tvc->v", d, d, dtype=np.float64), at

    best, out = cost(q)
    steps = [(du, dv) for du in range(-FIT_RADIUS, FIT_RADIUS + 1) for dv in range(-FIT_RADIUS, FIT_RADIUS + 1)]
    for du, dv in sorted(steps, key=lambda s: (s[0] ** 2 + s[1] ** 2, s))[1:]:  # nearest first: ties keep them
        cand = np.clip(q + [du, dv], 0, scale)
        if stays is not None:
            off = ~stays(cand)
            cand[off] = q[off]
        c, at = cost(cand)
        better = c < best
        best[better], out[better] = c[better], at[better]
    return out


def _stays_on_tile(q: np.ndarray, tiles: np.ndarray, size: int, scale: int) -> Callable[[np.ndarray], np.ndarray]:
    """For ``fit_places`` on a multi-chart video: which candidate places ``(V, 2)`` on the uv grid
    lie on the tile of ``q``'s nearest pixel, where ``charts.snap`` leaves them (so that a
    decoder reads back the place sampled)."""
    lab = charts.labels(tiles, size)

    def tile(places: np.ndarray) -> np.ndarray:  # the tile of each place's nearest pixel (-1: empty)
        j, i = np.rint(places / scale * (size - 1)).astype(np.int64).T
        return lab[i, j]

    own = tile(q)

    def stays(cand: np.ndarray) -> np.ndarray:
        ok = tile(cand) == own
        safe = np.where(ok[:, None], cand, q) / scale  # snap needs a tile under every place
        return ok & np.all(charts.snap(safe, tiles, size) == safe, axis=1)

    return stays


# ---------------------------------------------------------------- sampling


def sample(frames: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples ``(T, V, 3) float32`` of geometry images ``frames (T, H, W, 3)`` (in
    float32, as decoded) at ``uv (V, 2)``: pixel (row i, column j) sits at uv = (j / (W - 1),
    i / (H - 1)). In C (c/vertices.c), equal to the bit to ``sample_reference``."""
    frames = np.asarray(frames, np.float32)
    T, H, W, _ = frames.shape
    out = np.empty((T, len(uv), 3), np.float32)
    if T:
        index, weight = _bilinear(uv.tobytes(), len(uv), H, W)
        planes = np.ascontiguousarray(np.moveaxis(frames, -1, 0))  # (3, T, H, W): a decoder's frames as they are
        _vertices.sample(planes, T, index, weight, out)
    return out


def sample_reference(frames: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """``sample`` in numpy."""
    frames = np.asarray(frames, np.float32)
    T, H, W, _ = frames.shape
    index, weight = _bilinear(uv.tobytes(), len(uv), H, W)
    planes = np.moveaxis(frames, -1, 0)  # (3, T, H, W): a view of the planar frames a decoder returns
    out = np.empty((T, len(uv), 3), np.float32)
    acc, tap = np.empty(len(uv), np.float32), np.empty(len(uv), np.float32)
    for t in range(T):  # an image plane at a time, each corner gathered into place: the plane stays in cache
        for c in range(3):
            image = planes[c, t].reshape(-1)
            np.take(image, index[0], out=acc)
            acc *= weight[0]
            for corner in range(1, 4):  # (i0, j0), (i0, j1), (i1, j0), (i1, j1)
                np.take(image, index[corner], out=tap)
                tap *= weight[corner]
                acc += tap
            out[t, :, c] = acc
    return out


@functools.lru_cache(maxsize=8)
def _bilinear(uv_bytes: bytes, V: int, H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    """The four texels around each place and their weights, ``(4, V)`` each: a decoder
    samples the same places GOF after GOF."""
    uv = np.frombuffer(uv_bytes, np.float64).reshape(V, 2)
    x, y = uv[:, 0] * (W - 1), uv[:, 1] * (H - 1)
    j0 = np.clip(np.floor(x).astype(np.int64), 0, max(W - 2, 0))
    i0 = np.clip(np.floor(y).astype(np.int64), 0, max(H - 2, 0))
    j1, i1 = np.minimum(j0 + 1, W - 1), np.minimum(i0 + 1, H - 1)
    fx, fy = (x - j0).astype(np.float32), (y - i0).astype(np.float32)
    index = np.stack([i0 * W + j0, i0 * W + j1, i1 * W + j0, i1 * W + j1])
    weight = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy])
    return index, weight


def source_uv(lift, uv_disk: np.ndarray, vertices: int) -> np.ndarray:
    """``(V, 2)``: each source vertex's place in the square, from a cut's disk (``cut.Disk``'s
    ``lift (V', V)`` and the disk vertices' ``uv_disk (V', 2)``). A vertex on the cut has
    several copies; it takes the first, so every frame puts it on the same side."""
    lift = lift.tocoo()
    copy = lift.data == 1.0  # plain copies; split-chord midpoints have two entries of 0.5
    rows, cols = lift.row[copy], lift.col[copy]
    first = np.full(vertices, np.iinfo(np.int64).max)
    np.minimum.at(first, cols, rows)
    if (first == np.iinfo(np.int64).max).any():
        raise ValueError("a source vertex has no copy on the disk")
    return uv_disk[first]


# ---------------------------------------------------------------- faces


def canonical(faces: np.ndarray, corners: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """The faces (and their per-corner ``corners``, e.g. vt indices) each turned so that its
    smallest vertex comes first, keeping its orientation, and sorted: the order in which the
    stream stores them. The same triangles; only the order of the list and of each face's
    first corner differ from the source's."""
    f, c, _ = _canonical(faces, corners)
    return f, c


def _canonical(faces: np.ndarray, corners: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """``canonical``, and the order it sorts the faces in."""
    faces = np.asarray(faces, np.int64)
    turn = np.argmin(faces, axis=1)[:, None]
    idx = (turn + np.arange(3)[None, :]) % 3  # (F, 3) corner positions after turning
    f = np.take_along_axis(faces, idx, axis=1)
    order = np.lexsort((f[:, 2], f[:, 1], f[:, 0]))
    c = None if corners is None else np.take_along_axis(np.asarray(corners, np.int64), idx, axis=1)[order]
    return f[order], c, order


def orientation(q: np.ndarray, faces: np.ndarray) -> int:
    """+1 or -1: the sign most faces have in the square (the parametrization may mirror)."""
    a, b, c = q[faces[:, 0]], q[faces[:, 1]], q[faces[:, 2]]
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    return 1 if np.sum(cross > 0) >= np.sum(cross < 0) else -1


def pack(conn: Connectivity) -> bytes:
    """The connectivity block's bytes (FORMAT.md)."""
    faces, V = np.asarray(conn.faces, np.int64), conn.vertices
    if faces.ndim != 2 or faces.shape[1] != 3 or not 1 <= len(faces) <= MAX_FACES:
        raise ValueError(f"faces must be (F, 3) with 1..{MAX_FACES} faces")
    if faces.min() < 0 or faces.max() >= V:
        raise ValueError("a face refers to a vertex outside the mesh")
    if not 3 <= V <= min(MAX_VERTICES, 3 * len(faces)):
        raise ValueError(f"{V} vertices for {len(faces)} faces: 3 .. {MAX_VERTICES}, at most three per face")
    scale = (1 << conn.uv_bits) - 1
    q = np.rint(np.clip(conn.uv, 0, 1) * scale).astype(np.int64)  # (V, 2)
    faces, ct, order = _canonical(faces, conn.corner_texcoords)
    twice = collapsed(faces)  # left out of the walk, in a stream of their own
    if twice.all():
        raise ValueError("every face repeats a vertex: there is no triangle")
    walked = faces[~twice]
    sign = orientation(q, walked)
    uv_stream = deflate(pack_indices(zigzag(np.diff(q, axis=0, prepend=0)).astype(np.int64).T, "plain"))
    streams = [uv_stream, face_walk.encode(walked, q, sign)]
    K, vt_method, flags = 0, 0, 0
    if conn.texcoords is not None:
        tc = np.asarray(conn.texcoords, "<f4")
        K = len(tc)
        if ct is None or not 1 <= K <= MAX_TEXCOORDS or ct.shape != faces.shape or ct.min() < 0 or ct.max() >= K:
            raise ValueError("texture coordinates must be (K, 2) with (F, 3) corner indices into them")
        vt_method, vt_stream = best_indices(ct)
        # float32 bit patterns as byte planes, then lzma: exact, and the exponents compress
        streams += [vt_stream, deflate(tc.view(np.uint8).reshape(-1, 4).T.tobytes())]
        flags |= 1
    if conn.twins is not None:
        streams.append(deflate(pack_indices(np.arange(V) - np.asarray(conn.twins, np.int64), "plain")))
        flags |= 4
    if conn.turned is not None and np.any(conn.turned):
        turned = np.asarray(conn.turned, bool)
        if turned.shape != (len(faces),):
            raise ValueError("turned must say of each face whether it is turned")
        streams.append(deflate(np.packbits(turned[order], bitorder="little").tobytes()))
        flags |= 8
    if twice.any():  # their count, then their corners as they are
        streams.append(COUNT.pack(int(twice.sum())) + deflate(pack_indices(faces[twice].T, "plain")))
        flags |= 16
    if conn.charts is not None:
        streams.append(np.asarray(conn.charts, "<u2").tobytes())  # (row, column, side) per tile, as they are
        flags |= 2
    fixed = FIXED.pack(len(faces), K, conn.uv_bits, 1 if sign > 0 else 0, vt_method, flags, len(streams))
    return fixed + b"".join(PART.pack(len(s)) for s in streams) + b"".join(streams)


def _split(data: bytes) -> tuple[tuple, list[bytes]]:
    """The block's fixed fields and its streams, the counts checked against each other."""
    if len(data) < FIXED.size:
        raise FormatError("connectivity block: shorter than its fixed part")
    fixed = FIXED.unpack_from(data)
    F, K, bits, orient, vt_method, flags, parts = fixed
    if not 1 <= F <= MAX_FACES or K > MAX_TEXCOORDS:
        raise FormatError(f"connectivity block: {F} faces or {K} texture coordinates out of range")
    if not 8 <= bits <= 24 or orient > 1 or vt_method >= len(METHODS) or flags & ~31:
        raise FormatError("connectivity block: uv bits, a method or the flags are invalid")
    if parts != 2 + sum(bool(flags & bit) for _, bit in OPTIONAL) or (K > 0) != bool(flags & 1):
        raise FormatError(f"connectivity block: {parts} streams do not match its flags")
    pos = FIXED.size + parts * PART.size
    if len(data) < pos:
        raise FormatError("connectivity block: ends inside its stream lengths")
    lengths = struct.unpack_from(f"<{parts}I", data, FIXED.size)
    if pos + sum(lengths) != len(data):
        raise FormatError("connectivity block: its streams do not add up to its length")
    streams = []
    for n in lengths:
        streams.append(data[pos : pos + n])
        pos += n
    return fixed, streams


def streams_of(data: bytes) -> tuple[tuple, list[bytes], dict[str, bytes]]:
    """A block's fixed fields, its streams, and its optional ones by name (``OPTIONAL``)."""
    fixed, streams = _split(data)
    return fixed, streams, dict(zip([name for name, bit in OPTIONAL if fixed[5] & bit], streams[2:]))


def charted(head: bytes) -> bool:
    """Whether a block holds a chart layout (a multi-chart video), from its first ``FIXED.size`` bytes."""
    if len(head) < FIXED.size:
        raise FormatError("connectivity block: too short for its fixed fields")
    return bool(FIXED.unpack_from(head)[5] & 2)


def tiles(data: bytes, size: int) -> np.ndarray | None:
    """The chart tiles of a block (None for a one-chart video), checked, without decoding
    the faces: what a player needs before it knows how to draw the file."""
    streams = _split(data)[1]
    return _tiles(streams[-1], size) if charted(data) else None


def _tiles(stream: bytes, size: int) -> np.ndarray:
    if len(stream) % 6:
        raise FormatError("charts: the tiles stream is not rows of three uint16")
    out = np.frombuffer(stream, "<u2").reshape(-1, 3).astype(np.int64)
    charts.check(out, size)
    return out


def places(stream: bytes, vertices: int, bits: int) -> np.ndarray:
    """``(V, 2) int64``: the vertices' places on the grid of ``bits`` bits, from the uv stream,
    as the face walk reads them (before any twin or chart moves them)."""
    q = unpack_indices(inflate(stream, 8 * vertices, "uv"), 2 * vertices, "plain", 1 << 32, "uv")
    q = np.cumsum(unzigzag(q.reshape(2, vertices).T), axis=0)
    if q.min() < 0 or q.max() > (1 << bits) - 1:
        raise FormatError("connectivity block: a uv coordinate lies outside the square")
    return q


def _collapsed_faces(stream: bytes, F: int, vertices: int) -> np.ndarray:
    """The collapsed faces' stream: ``(D, 3) int64``, each naming a vertex twice, canonical."""
    if len(stream) < COUNT.size:
        raise FormatError("connectivity block: collapsed faces: no count")
    D = COUNT.unpack_from(stream)[0]
    if not 1 <= D < F:
        raise FormatError(f"connectivity block: collapsed faces: {D} of {F} faces")
    f = unpack_indices(inflate(stream[COUNT.size :], 12 * D, "collapsed faces"), 3 * D, "plain", vertices, "vertex")
    f = f.reshape(3, D).T.copy()
    canon = canonical(f)[0]
    if not collapsed(f).all() or not np.array_equal(f, canon):
        raise FormatError("connectivity block: collapsed faces: a face names three vertices, or they are out of order")
    return f


def unpack(data: bytes, vertices: int, size: int) -> Connectivity:
    """The connectivity of a mesh of ``vertices`` on a ``size`` x ``size`` grid from its
    block; ``FormatError`` naming the part that is wrong."""
    (F, K, bits, orient, vt_method, flags, parts), streams, part = streams_of(data)
    # before anything is inflated to sizes these give: at most three vertices per face
    if not 3 <= vertices <= min(MAX_VERTICES, 3 * F):
        raise FormatError(f"connectivity block: {vertices} source vertices for {F} faces "
                          f"(3 .. {MAX_VERTICES}, at most three per face)")  # fmt: skip
    q = places(streams[0], vertices, bits)
    scale = (1 << bits) - 1
    twice = _collapsed_faces(part["collapsed faces"], F, vertices) if "collapsed faces" in part else None
    faces = face_walk.decode(streams[1], q, F - (0 if twice is None else len(twice)), 1 if orient else -1)
    if twice is not None:  # back among the others, in canonical order
        faces = canonical(np.concatenate([faces, twice]))[0]
    conn = Connectivity(faces, q / scale, bits)
    if flags & 1:
        ct = unpack_indices(inflate(part["vt indices"], 12 * F, "vt indices"), 3 * F, METHODS[vt_method], K,
                            "vt index")  # fmt: skip
        tc = np.frombuffer(inflate(part["vt"], 8 * K, "vt"), np.uint8).reshape(4, 2 * K).T.copy()
        tc = tc.view("<f4").reshape(K, 2)
        if not np.all(np.isfinite(tc)):
            raise FormatError("connectivity block: a texture coordinate is not finite")
        conn.texcoords, conn.corner_texcoords = tc.astype(np.float32), ct.reshape(F, 3)
    if "twins" in part:
        d = unpack_indices(inflate(part["twins"], 4 * vertices, "twins"), vertices, "plain", vertices, "twin")
        twins = np.arange(vertices) - d
        if twins.min() < 0 or np.any(twins[twins] != twins):
            raise FormatError("connectivity block: a twin lies before vertex 0 or is itself a twin")
        conn.twins = twins
        conn.uv = conn.uv[twins]  # a twin samples where its representative does
    if "turned faces" in part:
        bits8 = np.frombuffer(inflate(part["turned faces"], (F + 7) // 8, "turned faces"), np.uint8)
        turned = np.unpackbits(bits8, bitorder="little").astype(bool)
        if turned[F:].any() or not turned[:F].any():
            raise FormatError("connectivity block: turned faces: bits past the last face, or none set")
        conn.turned = turned[:F]
    if "charts" in part:
        conn.charts = _tiles(part["charts"], size)
        conn.uv = charts.snap(conn.uv, conn.charts, size)
    return conn
