"""The connectivity block's faces as a walk across the mesh's edges (FORMAT.md, "faces"): from a
seed face, each edge whose other side is not yet known asks whether a face lies across it, and
that face's third corner is ranked among the vertices a decoder can tell are likely: those that
would close the front of the faces so far, then those nearest the corner predicted by the
parallelogram rule in the parameter square. Most ranks are 0 or 1, and an adaptive range
coder (the SPECK coder's) codes them.

The walk runs in C (c/face_walk.c); ``_walk`` here is its reference, with the same coder in
Python (``speck.reference``), which the tests compare it with."""

from __future__ import annotations

from collections import deque

import numpy as np

from geovideo.codec.errors import FormatError
from geovideo.codec.source import _face_walk
from geovideo.codec.speck import reference as rc

NEAR = 24  # vertices nearest the predicted corner that are candidates
RANKS = 31  # ranks 0 .. RANKS - 1 name a candidate, RANKS is an escape
GAMMA = 32  # most bits a gamma-coded number may have
FRONT_SCAN = 64  # a vertex's first neighbours (in the order met) that can be front candidates
FRONT, NEW, VISITED = 1, 11, 100  # weights of the squared distance to the prediction, by kind of candidate
SEED, CORNER, ESCAPE = 0, 1, 2  # the gamma codes' models


class _Models:
    def __init__(self):
        init = 1 << (rc.PROB_BITS - 1)
        self.across = [init, init]
        self.gamma = [[init] * (GAMMA + 1) for _ in range(3)]
        self.rank = [rc.SymbolModel(RANKS + 1, 5) for _ in range(3)]


def _put_gamma(enc: rc.Encoder, unary: list, n: int) -> None:
    m = n + 1
    k = m.bit_length() - 1
    for i in range(k):
        enc.bit(unary, i, 1)
    enc.bit(unary, k, 0)
    for i in range(k - 1, -1, -1):
        enc.bit([1 << (rc.PROB_BITS - 1)], 0, (m >> i) & 1)


def _get_gamma(dec: rc.Decoder, unary: list) -> int:
    k = 0
    while dec.bit(unary, k):
        k += 1
        if k > GAMMA:
            raise FormatError(f"connectivity block: {DECODE_ERRORS[5]}")
    m = 1
    for _ in range(k):
        m = (m << 1) | dec.bit([1 << (rc.PROB_BITS - 1)], 0)
    return m - 1


class _State:
    """What encoder and decoder both know: the directed edges seen, the visited vertices, the
    queue of gates (x, y, w): an edge x -> y of a face whose third corner is w."""

    def __init__(self, q: np.ndarray, sign: int):
        self.q, self.sign = q, sign
        self.qx, self.qy = q[:, 0].tolist(), q[:, 1].tolist()
        self.seen: set[tuple[int, int]] = set()
        self.around: dict[int, list[int]] = {}  # each vertex's neighbours in the order met
        self.visited = [False] * len(q)
        self.gates: deque = deque()

    def add(self, a: int, b: int, c: int, seed: bool) -> None:
        for u, v in ((a, b), (b, c), (c, a)):
            if (u, v) in self.seen:
                continue
            if (v, u) not in self.seen:  # the two meet
                self.around.setdefault(u, []).append(v)
                self.around.setdefault(v, []).append(u)
            self.seen.add((u, v))
        self.visited[a] = self.visited[b] = self.visited[c] = True
        if seed:
            self.gates.append((a, b, c))
        self.gates.extend([(b, c, a), (c, a, b)])

    def candidates(self, x: int, y: int, w: int) -> tuple[list[int], int]:
        """The ranked candidates for c in the face y -> x -> c across the gate x -> y, and the
        context: how many front vertices there are (at most 2)."""
        qx, qy, seen = self.qx, self.qy, self.seen
        px, py = qx[x] + qx[y] - qx[w], qy[x] + qy[y] - qy[w]
        keyed: dict[int, tuple] = {}
        front = [t for t in self.around.get(x, [])[:FRONT_SCAN] if (t, x) in seen and (x, t) not in seen]
        front += [t for t in self.around.get(y, [])[:FRONT_SCAN] if (y, t) in seen and (t, y) not in seen]
        for t in front:
            if t not in (x, y):
                keyed[t] = (0, FRONT * ((qx[t] - px) ** 2 + (qy[t] - py) ** 2), t)
        n_front = len(keyed)
        d2 = (self.q[:, 0] - px) ** 2 + (self.q[:, 1] - py) ** 2  # exact integers
        ex, ey = qx[x] - qx[y], qy[x] - qy[y]
        k = min(NEAR, len(d2))
        near = np.flatnonzero(d2 <= np.partition(d2, k - 1)[k - 1])  # by index; the NEAR nearest among them
        for t in near[np.argsort(d2[near], kind="stable")][:NEAR].tolist():
            if t in (x, y) or t in keyed:
                continue
            s = ex * (qy[t] - qy[y]) - ey * (qx[t] - qx[y])
            d = int(d2[t])
            if (s <= 0) if self.sign > 0 else (s >= 0):
                keyed[t] = (1, d, t)
            else:
                keyed[t] = (0, (VISITED if self.visited[t] else NEW) * d, t)
        return [k[2] for k in sorted(keyed.values())][:RANKS], min(n_front, 2)


class _Writer:
    """The encoder's side of the walk: it knows the canonical faces and says what it codes."""

    def __init__(self, faces: np.ndarray, m: _Models):
        self.m, self.enc = m, rc.Encoder(False)
        self.faces = [(int(a), int(b), int(c)) for a, b, c in faces]
        self.by_edge: dict[tuple[int, int], list[int]] = {}
        for i, (a, b, c) in enumerate(self.faces):
            for e in ((a, b), (b, c), (c, a)):
                self.by_edge.setdefault(e, []).append(i)
        self.done = [False] * len(self.faces)
        self.next_seed, self.prev, self.face = 0, 0, -1

    def seed(self) -> tuple[int, int, int]:
        while self.done[self.next_seed]:
            self.next_seed += 1
        s = self.faces[self.next_seed]
        self.done[self.next_seed] = True
        for n, kind in ((s[0] - self.prev, SEED), (s[1] - s[0] - 1, CORNER), (s[2] - s[0] - 1, CORNER)):
            _put_gamma(self.enc, self.m.gamma[kind], n)
        self.prev = s[0]
        return s

    def across(self, x: int, y: int, more: int) -> bool:
        self.face = next((i for i in self.by_edge.get((y, x), ()) if not self.done[i]), -1)
        self.enc.bit(self.m.across, more, int(self.face >= 0))
        return self.face >= 0

    def corner(self, x: int, y: int, cands: list[int], ctx: int) -> int:
        c = next(v for v in self.faces[self.face] if v not in (x, y))
        r = cands.index(c) if c in cands else RANKS
        self.enc.symbol(self.m.rank[ctx], r)
        if r == RANKS:
            d = c - x
            _put_gamma(self.enc, self.m.gamma[ESCAPE], 2 * d if d >= 0 else -2 * d - 1)
        self.done[self.face] = True
        return c


class _Reader:
    """The decoder's side of the walk: what the stream says, checked."""

    def __init__(self, data: bytes, V: int, m: _Models):
        self.m, self.dec, self.V, self.prev = m, rc.Decoder(data, False), V, 0

    def seed(self) -> tuple[int, int, int]:
        n = [_get_gamma(self.dec, self.m.gamma[SEED if k == 0 else CORNER]) for k in range(3)]
        if n[0] >= self.V - self.prev:
            raise _error(2)
        a = self.prev + n[0]
        if n[1] >= self.V - a - 1 or n[2] >= self.V - a - 1 or n[1] == n[2]:
            raise _error(2)
        self.prev = a
        return a, a + 1 + n[1], a + 1 + n[2]

    def across(self, x: int, y: int, more: int) -> bool:
        return bool(self.dec.bit(self.m.across, more))

    def corner(self, x: int, y: int, cands: list[int], ctx: int) -> int:
        r = self.dec.symbol(self.m.rank[ctx])
        if r < RANKS:
            if r >= len(cands):
                raise _error(3)
            return cands[r]
        z = _get_gamma(self.dec, self.m.gamma[ESCAPE])
        c = x + ((-(z >> 1) - 1) if z & 1 else (z >> 1))
        if not (0 <= c < self.V) or c in (x, y):
            raise _error(4)
        return c


def _walk(q: np.ndarray, sign: int, F: int, faces: np.ndarray | None = None, data: bytes = b""):
    """The walk: with canonical ``faces`` it encodes (returns the stream's bytes); else it
    decodes ``data`` (returns the faces in the order met; ``FormatError`` where it is bad)."""
    st, m = _State(np.asarray(q, np.int64), sign), _Models()
    side: _Writer | _Reader = _Writer(faces, m) if faces is not None else _Reader(data, len(q), m)
    out: list[tuple[int, int, int]] = []
    while len(out) < F:
        s = side.seed()
        out.append(s)
        st.add(*s, seed=True)
        while len(out) < F and st.gates:
            x, y, w = st.gates.popleft()
            if (y, x) in st.seen:
                continue
            more = 0
            while len(out) < F and side.across(x, y, more):
                c = side.corner(x, y, *st.candidates(x, y, w))
                out.append((y, x, c))
                st.add(y, x, c, seed=False)
                more = 1
    if isinstance(side, _Writer):
        side.enc.flush()
        return bytes(side.enc.out)
    if not side.dec.ok:
        raise _error(1)
    return np.array(out, np.int64).reshape(-1, 3)


def _error(code: int) -> FormatError:
    return FormatError(f"connectivity block: {DECODE_ERRORS[code]}")


DECODE_ERRORS = {1: "the faces stream ends before its faces do", 2: "a seed face names no face of the mesh",
                 3: "a face corner's rank names no vertex", 4: "an escaped face corner names no vertex",
                 5: "a number in the faces stream is too long"}  # fmt: skip
"""The walk's errors, by the C walk's codes (c/face_walk.h); ``_walk`` words them the same."""


def encode(faces: np.ndarray, q: np.ndarray, sign: int) -> bytes:
    """The faces stream of canonical ``faces`` (``connectivity.canonical``) at places ``q``."""
    return _face_walk.encode(_int64(q), sign, _int64(faces))


def decode(stream: bytes, q: np.ndarray, F: int, sign: int) -> np.ndarray:
    """The ``F`` faces of a faces stream, in canonical order, the walk in C."""
    out = _face_walk.decode(_int64(q), sign, F, stream)
    if isinstance(out, int):
        raise FormatError(f"connectivity block: {DECODE_ERRORS[out]}")
    return _canonical(np.frombuffer(out, np.int64).reshape(F, 3))


def decode_reference(stream: bytes, q: np.ndarray, F: int, sign: int) -> np.ndarray:
    """``decode`` by the Python walk: slow, and the reference the C walk is checked against
    (tests/test_face_walk.py, tests/bench/connectivity.py)."""
    return _canonical(_walk(_int64(q), sign, F, data=stream))


def _canonical(faces: np.ndarray) -> np.ndarray:
    from geovideo.codec.source.connectivity import canonical  # connectivity imports this module

    return canonical(faces)[0]


def _int64(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, np.int64)
