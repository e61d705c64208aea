"""The source mesh in the stream: its faces, each vertex's place in the parameter square and
its texture coordinates (the *connectivity block*, once per file), and sampling a decoded
geometry image back at the source vertices.

A decoder that has the block returns the user's own mesh: the source's vertex count and
order, its faces, its ``vt``; every vertex is one sample of the geometry image, so a closed
source decodes closed (a vertex on the cut takes one side of it, always the same one).

Layout of the block (FORMAT.md, "Connectivity block"): a small fixed part, then lzma
streams (raw LZMA2, no container) of the integer arrays, each transformed first so that it
compresses (``_pack_indices``); sizes come from the fixed part and the header, never from
the compressed data, so a decoder's allocations are bounded before it inflates anything.
"""

from __future__ import annotations

import functools
import lzma
import struct
from dataclasses import dataclass

import numpy as np

from geovideo.codec.errors import FormatError
from geovideo.codec.remesh import charts

FIXED = struct.Struct("<IIBBBBI")  # faces F, texcoords K, uv bits, orientation, vt method, flags, parts
PART = struct.Struct("<I")  # compressed length of each stream that follows
FILTERS = [{"id": lzma.FILTER_LZMA2, "preset": 9 | lzma.PRESET_EXTREME}]
MAX_FACES = 1 << 26
MAX_TEXCOORDS = 1 << 26
METHODS = ("plain", "delta", "fresh")  # how an index array is made compressible (_pack_indices)
NEAR = 32  # candidates a face corner is ranked among (_candidates)
ESCAPE = 255  # a rank byte that says: the corner is in the escape stream instead


@dataclass
class Connectivity:
    """What a decoder needs to return the source mesh.

    ``faces (F, 3) int64`` the source's triangles, each with its orientation (``pack``
    stores them in the order of ``canonical``, and ``unpack`` returns that order);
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

    @property
    def vertices(self) -> int:
        return len(self.uv)


def uv_bits_for(size: int) -> int:
    """Bits per parameter coordinate on an ``size`` x ``size`` grid: a quarter of a pixel.
    Sampling a little off a vertex's exact place moves it along the surface, which the
    surface distance hardly sees; the refinement layer corrects what is left."""
    return min(24, max(8, int(np.ceil(np.log2(max(size - 1, 1)))) + 2))


def quantize_uv(uv: np.ndarray, bits: int) -> np.ndarray:
    """``uv`` on the grid of ``bits`` bits, as the decoder will see it."""
    scale = (1 << bits) - 1
    return np.rint(np.clip(uv, 0.0, 1.0) * scale) / scale


# ---------------------------------------------------------------- sampling


def sample(frames: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples ``(T, V, 3) float32`` of geometry images ``frames (T, H, W, 3)`` at
    ``uv (V, 2)``: pixel (row i, column j) sits at uv = (j / (W - 1), i / (H - 1)).
    The reference for the vertex shader's fetch (shaders/source_mesh.vert)."""
    T, H, W, _ = frames.shape
    index, weight = _bilinear(uv.tobytes(), len(uv), H, W)
    flat = frames.reshape(T, H * W, 3)
    out = np.zeros((T, len(uv), 3), np.float32)
    for corner in range(4):  # (i0, j0), (i0, j1), (i1, j0), (i1, j1)
        out += flat[:, index[corner]] * weight[corner][None, :, None]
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
    faces = np.asarray(faces, np.int64)
    turn = np.argmin(faces, axis=1)[:, None]
    idx = (turn + np.arange(3)[None, :]) % 3  # (F, 3) corner positions after turning
    f = np.take_along_axis(faces, idx, axis=1)
    order = np.lexsort((f[:, 2], f[:, 1], f[:, 0]))
    c = None if corners is None else np.take_along_axis(np.asarray(corners, np.int64), idx, axis=1)[order]
    return f[order], c


def orientation(q: np.ndarray, faces: np.ndarray) -> int:
    """+1 or -1: the sign most faces have in the square (the parametrization may mirror)."""
    a, b, c = q[faces[:, 0]], q[faces[:, 1]], q[faces[:, 2]]
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    return 1 if np.sum(cross > 0) >= np.sum(cross < 0) else -1


def _candidates(q: np.ndarray, centre2: np.ndarray, first: np.ndarray, other: np.ndarray | None, sign: int):
    """``(F, NEAR)``: each face's candidates for a corner, by rank: vertices after ``first``
    (the face's smallest) sorted by (squared distance of 2 q[x] to ``centre2``, x), -1 where
    there are no more. For the third corner, ``other`` is the second: candidates are then
    also not it and on the face's side (``sign``) of the edge first -> other. Only points
    strictly nearer than the NEAR-th nearest of all count, so the ranks do not depend on
    how the search breaks ties."""
    from scipy.spatial import cKDTree

    V = len(q)
    k = min(NEAR, V)
    _, idx = cKDTree(2 * q.astype(np.float64)).query(centre2.astype(np.float64), k=k)
    idx = np.asarray(idx).reshape(len(centre2), k)
    d2 = np.sum((2 * q[idx] - centre2[:, None, :]) ** 2, axis=-1)  # exact integers, (F, k)
    limit = d2.max(axis=1) if k == NEAR else np.full(len(centre2), np.iinfo(np.int64).max)
    ok = (idx > first[:, None]) & (d2 < limit[:, None])
    if other is not None:
        a, b, x = q[first], q[other], q[idx]
        cross = (b[:, 0] - a[:, 0])[:, None] * (x[..., 1] - a[:, None, 1]) - (b[:, 1] - a[:, 1])[:, None] * (
            x[..., 0] - a[:, None, 0]
        )
        ok &= (idx != other[:, None]) & (np.sign(cross) == sign)
    order = np.lexsort((np.where(ok, idx, V), np.where(ok, d2, np.iinfo(np.int64).max)), axis=1)
    return np.where(np.take_along_axis(ok, order, 1), np.take_along_axis(idx, order, 1), -1)


def _walk(q: np.ndarray, a: np.ndarray, near: np.ndarray, sign: int, faces=None, ranks=None, escapes=None):
    """The faces' corners b and c in canonical order, each as a rank among candidates the
    decoder knows at that point (FORMAT.md, "face ranks"): first the vertices that the faces
    so far make likely (for b, the other ends of open edges into a; for c, the common
    neighbours of a and b, then their other neighbours), then the ``near`` ones
    (``_candidates``: nearest the first corner in the square). With ``faces`` it encodes:
    returns (ranks bytes, escapes list); with ``ranks`` and ``escapes`` it decodes: returns
    the faces (``FormatError`` where a rank names none)."""
    F = len(a)
    qx, qy = q[:, 0].tolist(), q[:, 1].tolist()
    seen: set[tuple[int, int]] = set()  # directed edges of the faces so far
    around: dict[int, set[int]] = {}  # v -> its neighbours in the faces so far
    decoding = faces is None
    code, esc = bytearray(), []
    result = np.empty((F, 3), np.int64) if decoding else faces
    pos = e = 0
    near_l = near.tolist()
    for i in range(F):
        ai = int(a[i])
        known = sorted(
            (x for x in around.get(ai, ()) if x > ai and (x, ai) in seen and (ai, x) not in seen),
            key=lambda x, ai=ai: ((qx[x] - qx[ai]) ** 2 + (qy[x] - qy[ai]) ** 2, x),
        )
        rest = functools.partial(_rest_b, near_l[i], ai, seen, known)
        if decoding:
            bi, pos, e = _pick(ranks, pos, known, rest, escapes, e, ai, len(qx))
        else:
            bi = int(faces[i, 1])
            _rank(code, esc, bi, known, rest, ai)
        around_a, around_b = around.get(ai, set()), around.get(bi, set())
        third = functools.partial(_third, qx, qy, ai, bi, sign, seen)
        # a common neighbour of a and b (most often the third corner) first, then their others
        known_c = third(around_a | around_b, around_a & around_b)
        rest = functools.partial(_rest_c, third, near_l[i], known_c)
        if decoding:
            ci, pos, e = _pick(ranks, pos, known_c, rest, escapes, e, ai, len(qx))
            if ci == bi or ci <= ai or bi <= ai:
                raise FormatError("connectivity block: a face's corners are not distinct")
            result[i] = ai, bi, ci
        else:
            ci = int(faces[i, 2])
            _rank(code, esc, ci, known_c, rest, ai)
        for u, v in ((ai, bi), (bi, ci), (ci, ai)):
            seen.add((u, v))
            around.setdefault(u, set()).add(v)
            around.setdefault(v, set()).add(u)
    return result if decoding else (bytes(code), esc)


def _rest_b(near_row: list, a: int, seen: set, known: list) -> list:
    """The second corner's candidates after ``known``: the nearest, unless a -> x was seen."""
    return [x for x in near_row if x >= 0 and (a, x) not in seen and x not in known]


def _third(qx: list, qy: list, a: int, b: int, sign: int, seen: set, pool, first=()) -> list:
    """The vertices of ``pool`` that can close the face a -> b on its side: those in
    ``first`` before the others, each group nearest the edge's middle first (ties by index)."""
    ax, ay, bx, by = qx[a], qy[a], qx[b], qy[b]
    dx, dy, sx, sy = bx - ax, by - ay, ax + bx, ay + by
    positive = sign > 0
    keyed = [
        (y not in first, (2 * qx[y] - sx) ** 2 + (2 * qy[y] - sy) ** 2, y) for y in pool
        if y > a and y != b and (dx * (qy[y] - ay) - dy * (qx[y] - ax) > 0) == positive
        and (b, y) not in seen and (y, a) not in seen
    ]  # fmt: skip
    keyed.sort()
    return [k[2] for k in keyed]


def _rest_c(third, near_row: list, known: list) -> list:
    return third([y for y in near_row if y >= 0 and y not in known])


def _rank(code: bytearray, esc: list, x: int, known: list, rest, first: int) -> None:
    """Append the rank of ``x`` among ``known`` then ``rest()`` (built only when needed), or
    an escape."""
    if x in known:
        k = known.index(x)
    else:
        r = rest()
        k = len(known) + r.index(x) if x in r else ESCAPE
    if k >= ESCAPE:
        code.append(ESCAPE)
        esc.append(x - first - 1)
    else:
        code.append(k)


def _pick(ranks, pos: int, known: list, rest, escapes, e: int, first: int, limit: int) -> tuple[int, int, int]:
    """The vertex that rank ``ranks[pos]`` names (the inverse of ``_rank``), below ``limit``."""
    if pos >= len(ranks):
        raise FormatError("connectivity block: face ranks end early")
    k = int(ranks[pos])
    if k == ESCAPE:
        if e >= len(escapes) or first + 1 + int(escapes[e]) >= limit:
            raise FormatError("connectivity block: a face escape is missing or names no vertex")
        return first + 1 + int(escapes[e]), pos + 1, e + 1
    if k < len(known):
        return known[k], pos + 1, e
    r = rest()
    if k - len(known) >= len(r):
        raise FormatError("connectivity block: a face corner's rank names no vertex")
    return r[k - len(known)], pos + 1, e


def _encode_faces(faces: np.ndarray, q: np.ndarray, sign: int) -> list[bytes]:
    """Canonical ``faces`` as three streams: faces per smallest vertex, the corners' ranks
    (``_walk``) and the escapes."""
    a = faces[:, 0]
    counts = np.bincount(a, minlength=len(q))
    code, esc = _walk(q, a, _candidates(q, 2 * q[a], a, None, sign), sign, faces=faces)
    return [
        _deflate(_pack_indices(counts, "plain")), _deflate(code),
        _deflate(_pack_indices(np.asarray(esc, np.int64), "plain")),
    ]  # fmt: skip


def _decode_faces(streams: list[bytes], q: np.ndarray, F: int, sign: int) -> np.ndarray:
    V = len(q)
    counts = _unpack_indices(_inflate(streams[0], 4 * V, "face counts"), V, "plain", F + 1, "face count")
    if counts.sum() != F:
        raise FormatError(f"connectivity block: face counts add up to {counts.sum()}, not {F}")
    a = np.repeat(np.arange(V), counts)
    ranks = np.frombuffer(_inflate(streams[1], 2 * F, "face ranks"), np.uint8)
    n_esc = int(np.sum(ranks == ESCAPE))
    escapes = _unpack_indices(_inflate(streams[2], 4 * n_esc, "face escapes"), n_esc, "plain", V, "face escape")
    return _walk(q, a, _candidates(q, 2 * q[a], a, None, sign), sign, ranks=ranks, escapes=escapes.tolist())


# ---------------------------------------------------------------- the block


def _deflate(data: bytes) -> bytes:
    return lzma.compress(data, format=lzma.FORMAT_RAW, filters=FILTERS)


def _inflate(data: bytes, size: int, what: str) -> bytes:
    """Exactly ``size`` bytes from an lzma stream; ``FormatError`` naming ``what`` otherwise."""
    d = lzma.LZMADecompressor(format=lzma.FORMAT_RAW, filters=FILTERS)
    try:
        out = d.decompress(data, max_length=size)
    except lzma.LZMAError as e:
        raise FormatError(f"connectivity block: {what} is corrupt ({e})") from None
    if len(out) != size or not d.eof:
        raise FormatError(f"connectivity block: {what} does not hold {size} bytes")
    return out


def _zigzag(d: np.ndarray) -> np.ndarray:
    return ((d << 1) ^ (d >> 63)).astype(np.uint64)


def _unzigzag(z: np.ndarray) -> np.ndarray:
    z = z.astype(np.int64)
    return (z >> 1) ^ -(z & 1)


def _pack_indices(idx: np.ndarray, method: str) -> bytes:
    """Flat non-negative indices as little-endian uint32, after ``method``: ``plain`` as they
    are, ``delta`` each minus the one before (zigzag), ``fresh`` the distance below one past
    the largest so far (0 for an index never seen, in files numbered by first use)."""
    flat = idx.ravel().astype(np.int64)
    if method == "delta":
        flat = _zigzag(np.diff(flat, prepend=0)).astype(np.int64)
    elif method == "fresh":
        top = np.maximum.accumulate(np.concatenate([[-1], flat[:-1]])) + 1
        flat = _zigzag(top - flat).astype(np.int64)
    if flat.size and flat.max() >= 1 << 32:
        raise ValueError("index too large")
    # byte planes, most significant last: the high bytes of small numbers are runs of zeros
    return flat.astype("<u4").view(np.uint8).reshape(-1, 4).T.tobytes()


def _unpack_indices(data: bytes, count: int, method: str, limit: int, what: str) -> np.ndarray:
    planes = np.frombuffer(data, np.uint8).reshape(4, count)
    flat = np.ascontiguousarray(planes.T).view("<u4").ravel().astype(np.int64)
    if method == "delta":
        flat = np.cumsum(_unzigzag(flat))
    elif method == "fresh":
        out = np.empty(count, np.int64)
        d, top = _unzigzag(flat), 0
        for i in range(count):  # sequential by nature: each index moves the top of the next
            v = top - int(d[i])
            if not 0 <= v < limit:
                raise FormatError(f"connectivity block: {what} {i} is {v}, outside 0..{limit - 1}")
            out[i] = v
            top = max(top, v + 1)
        return out
    if count and (flat.min() < 0 or flat.max() >= limit):
        raise FormatError(f"connectivity block: {what} outside 0..{limit - 1}")
    return flat


def _best_indices(idx: np.ndarray) -> tuple[int, bytes]:
    """The method (index into METHODS) whose stream compresses smallest, and that stream."""
    packed = [_deflate(_pack_indices(idx, m)) for m in METHODS]
    best = int(np.argmin([len(p) for p in packed]))
    return best, packed[best]


def pack(conn: Connectivity) -> bytes:
    """The connectivity block's bytes (FORMAT.md)."""
    faces, V = np.asarray(conn.faces, np.int64), conn.vertices
    if faces.ndim != 2 or faces.shape[1] != 3 or not 1 <= len(faces) <= MAX_FACES:
        raise ValueError(f"faces must be (F, 3) with 1..{MAX_FACES} faces")
    if faces.min() < 0 or faces.max() >= V:
        raise ValueError("a face refers to a vertex outside the mesh")
    scale = (1 << conn.uv_bits) - 1
    q = np.rint(np.clip(conn.uv, 0, 1) * scale).astype(np.int64)  # (V, 2)
    faces, ct = canonical(faces, conn.corner_texcoords)
    sign = orientation(q, faces)
    uv_stream = _deflate(_pack_indices(_zigzag(np.diff(q, axis=0, prepend=0)).astype(np.int64).T, "plain"))
    streams = [uv_stream, *_encode_faces(faces, q, sign)]
    K, vt_method, flags = 0, 0, 0
    if conn.texcoords is not None:
        tc = np.asarray(conn.texcoords, "<f4")
        K = len(tc)
        if ct is None or not 1 <= K <= MAX_TEXCOORDS or ct.shape != faces.shape or ct.min() < 0 or ct.max() >= K:
            raise ValueError("texture coordinates must be (K, 2) with (F, 3) corner indices into them")
        vt_method, vt_stream = _best_indices(ct)
        # float32 bit patterns as byte planes, then lzma: exact, and the exponents compress
        streams += [vt_stream, _deflate(tc.view(np.uint8).reshape(-1, 4).T.tobytes())]
        flags |= 1
    if conn.twins is not None:
        streams.append(_deflate(_pack_indices(np.arange(V) - np.asarray(conn.twins, np.int64), "plain")))
        flags |= 4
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
    if not 8 <= bits <= 24 or orient > 1 or vt_method >= len(METHODS) or flags & ~7:
        raise FormatError("connectivity block: uv bits, a method or the flags are invalid")
    if parts != 4 + (2 if flags & 1 else 0) + (flags & 4) // 4 + (flags & 2) // 2 or (K > 0) != bool(flags & 1):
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


def tiles(data: bytes, size: int) -> np.ndarray | None:
    """The chart tiles of a block (None for a one-chart video), checked, without decoding
    the faces: what a player needs before it knows how to draw the file."""
    fixed, streams = _split(data)
    return _tiles(streams[-1], size) if fixed[5] & 2 else None


def _tiles(stream: bytes, size: int) -> np.ndarray:
    if len(stream) % 6:
        raise FormatError("charts: the tiles stream is not rows of three uint16")
    out = np.frombuffer(stream, "<u2").reshape(-1, 3).astype(np.int64)
    charts.check(out, size)
    return out


def unpack(data: bytes, vertices: int, size: int) -> Connectivity:
    """The connectivity of a mesh of ``vertices`` on a ``size`` x ``size`` grid from its
    block; ``FormatError`` naming the part that is wrong."""
    if vertices < 3:
        raise FormatError("connectivity block: the header gives fewer than 3 source vertices")
    (F, K, bits, orient, vt_method, flags, parts), streams = _split(data)
    q = _unpack_indices(_inflate(streams[0], 8 * vertices, "uv"), 2 * vertices, "plain", 1 << 32, "uv")
    q = np.cumsum(_unzigzag(q.reshape(2, vertices).T), axis=0)
    scale = (1 << bits) - 1
    if q.min() < 0 or q.max() > scale:
        raise FormatError("connectivity block: a uv coordinate lies outside the square")
    faces = _decode_faces(streams[1:4], q, F, 1 if orient else -1)
    conn = Connectivity(faces, q / scale, bits)
    if flags & 1:
        ct = _unpack_indices(_inflate(streams[4], 12 * F, "vt indices"), 3 * F, METHODS[vt_method], K, "vt index")
        tc = np.frombuffer(_inflate(streams[5], 8 * K, "vt"), np.uint8).reshape(4, 2 * K).T.copy()
        tc = tc.view("<f4").reshape(K, 2)
        if not np.all(np.isfinite(tc)):
            raise FormatError("connectivity block: a texture coordinate is not finite")
        conn.texcoords, conn.corner_texcoords = tc.astype(np.float32), ct.reshape(F, 3)
    if flags & 4:
        d = _unpack_indices(_inflate(streams[6 if flags & 1 else 4], 4 * vertices, "twins"), vertices, "plain",
                            vertices, "twin")  # fmt: skip
        twins = np.arange(vertices) - d
        if twins.min() < 0 or np.any(twins[twins] != twins):
            raise FormatError("connectivity block: a twin lies before vertex 0 or is itself a twin")
        conn.twins = twins
        conn.uv = conn.uv[twins]  # a twin samples where its representative does
    if flags & 2:
        conn.charts = _tiles(streams[-1], size)
        conn.uv = charts.snap(conn.uv, conn.charts, size)
    return conn
