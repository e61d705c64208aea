"""The connectivity block's faces as a walk over the parameter square: each face's corners
ranked among the ``NEAR`` vertices nearest the previous corner in uv, so that the ranks,
mostly small, compress (``connectivity`` packs the streams). The faces come back in the
canonical order and rotation (``connectivity.canonical``). The walk runs in C
(c/face_walk.c); ``_walk`` here is its reference, which the tests compare it with."""

from __future__ import annotations

import functools

import numpy as np

from geovideo.codec.errors import FormatError
from geovideo.codec.source import _face_walk
from geovideo.codec.source.packing import deflate, inflate, pack_indices, unpack_indices

NEAR = 32  # candidates a face corner is ranked among (_candidates)
ESCAPE = 255  # a rank byte that says: the corner is in the escape stream instead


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
    code: bytearray = bytearray()
    esc: list[int] = []
    result = np.empty((F, 3), np.int64) if decoding else faces
    pos = e = 0
    near_l = near.tolist()
    for i in range(F):
        ai = int(a[i])
        xa, ya = qx[ai], qy[ai]
        known = sorted(
            (x for x in around.get(ai, ()) if x > ai and (x, ai) in seen and (ai, x) not in seen),
            key=lambda x: ((qx[x] - xa) ** 2 + (qy[x] - ya) ** 2, x),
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
                raise FormatError(f"connectivity block: {DECODE_ERRORS[4]}")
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
        raise FormatError(f"connectivity block: {DECODE_ERRORS[1]}")
    k = int(ranks[pos])
    if k == ESCAPE:
        if e >= len(escapes) or first + 1 + int(escapes[e]) >= limit:
            raise FormatError(f"connectivity block: {DECODE_ERRORS[2]}")
        return first + 1 + int(escapes[e]), pos + 1, e + 1
    if k < len(known):
        return known[k], pos + 1, e
    r = rest()
    if k - len(known) >= len(r):
        raise FormatError(f"connectivity block: {DECODE_ERRORS[3]}")
    return r[k - len(known)], pos + 1, e


def encode(faces: np.ndarray, q: np.ndarray, sign: int) -> list[bytes]:
    """Canonical ``faces`` as three streams: faces per smallest vertex, the corners' ranks
    (``_walk``) and the escapes."""
    a = np.ascontiguousarray(faces[:, 0], np.int64)
    counts = np.bincount(a, minlength=len(q))
    code, esc = _face_walk.encode(_int64(q), a, _near(q, a, sign), sign, _int64(faces))
    return [
        deflate(pack_indices(counts, "plain")), deflate(code),
        deflate(pack_indices(np.frombuffer(esc, np.int64), "plain")),
    ]  # fmt: skip


def decode(streams: list[bytes], q: np.ndarray, F: int, sign: int) -> np.ndarray:
    """The ``F`` canonical faces of the three streams ``encode`` wrote, the walk in C."""
    a, ranks, escapes = _read(streams, len(q), F)
    out = _face_walk.decode(_int64(q), a, _near(q, a, sign), sign, ranks, _int64(escapes))
    if isinstance(out, int):
        raise FormatError(f"connectivity block: {DECODE_ERRORS[out]}")
    return np.frombuffer(out, np.int64).reshape(F, 3).copy()


def decode_reference(streams: list[bytes], q: np.ndarray, F: int, sign: int) -> np.ndarray:
    """``decode`` by the Python walk, the near candidates searched for every face: slow, and
    the reference the C walk is checked against (tests/test_face_walk.py, tests/bench/connectivity.py)."""
    a, ranks, escapes = _read(streams, len(q), F)
    return _walk(q, a, _candidates(q, 2 * q[a], a, None, sign), sign, ranks=ranks, escapes=escapes.tolist())


def _read(streams: list[bytes], V: int, F: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each face's first corner, the ranks and the escapes, checked against ``V`` and ``F``."""
    counts = unpack_indices(inflate(streams[0], 4 * V, "face counts"), V, "plain", F + 1, "face count")
    if counts.sum() != F:
        raise FormatError(f"connectivity block: face counts add up to {counts.sum()}, not {F}")
    ranks = np.frombuffer(inflate(streams[1], 2 * F, "face ranks"), np.uint8)
    n_esc = int(np.sum(ranks == ESCAPE))
    escapes = unpack_indices(inflate(streams[2], 4 * n_esc, "face escapes"), n_esc, "plain", V, "face escape")
    return np.repeat(np.arange(V), counts), ranks, escapes


DECODE_ERRORS = {1: "face ranks end early", 2: "a face escape is missing or names no vertex",
                 3: "a face corner's rank names no vertex", 4: "a face's corners are not distinct"}  # fmt: skip
"""The walk's errors, by the C walk's codes (c/face_walk.h); ``_walk`` words them the same."""


def _near(q: np.ndarray, a: np.ndarray, sign: int) -> np.ndarray:
    """``(F, NEAR)``: each face's near candidates (``_candidates``, padded with -1 where the
    mesh has fewer vertices), which depend on its first corner only: searched once per first
    corner."""
    firsts, inverse = np.unique(a, return_inverse=True)
    rows = _candidates(q, 2 * q[firsts], firsts, None, sign)
    rows = np.pad(rows, ((0, 0), (0, NEAR - rows.shape[1])), constant_values=-1)
    return _int64(rows[inverse])


def _int64(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, np.int64)


# ---------------------------------------------------------------- the block
