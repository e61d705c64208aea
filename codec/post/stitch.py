"""Stitching of the boundary (paper, Sect. 4.1): the boundary map, its side-information
code, and the stitch itself (numpy reference; ``post_cl`` has the OpenCL twin).

The boundary is the perimeter of the geometry image, ``4 (N - 1)`` pixels counter-clockwise
from (0, 0) (``sampling.perimeter``). The *map* sends each perimeter pixel to a perimeter
pixel (its *image*) at the same place on the surface, so that after lossy coding the two
sides of the cut can be pulled together: each boundary pixel becomes the average of itself
and its image.

The encoder builds the map as the paper does, from the uncoded geometry video alone: each
pixel's nearest other perimeter pixel in 3D (distances summed over up to 8 frames), a pixel
mapping to itself where its two neighbours map to each other (the tip of a cut), then the
0- and 2-pixel-difference repairs. Two details are ours. The nearest pixel is sought among
all but the pixel's two neighbours on the perimeter: where one side of the cut is sampled
more densely than the other, the nearest pixel of a dense-side pixel is its own neighbour,
and the paper's rule would average the two, which stitches nothing. And a pixel with no
candidate within twice the median perimeter spacing maps to itself (an open mesh's own
boundary, which has no other side). Excluding the neighbours closes the cut further and
agrees with the exact partners more often, for a slightly longer code (tests/bench/post.py
prints the side information's size and the RMS with and without stitching).

Coding (all fixed-length fields as wide as the largest value needs, see ``bits.width``):
the number of segments, the minimum and maximum segment lengths; per segment its length
minus the minimum, the image of its first pixel and one direction bit (ours: the two
sides of a cut run opposite ways, so images step by -1 along a cut and +1 where a pixel
maps to itself; the paper does not say how it tells them apart). Then the exceptions: their
count, and for each the distance from the previous exception (Elias gamma: ours, the paper
says only "relative to the previous one"), one bit (0: the two images are the same, 1: a
gap) and for a gap the difference over 2 in unary (Golomb, m = 1).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from geovideo.codec.errors import FormatError
from geovideo.codec.post.bits import BitReader, BitWriter, width
from geovideo.codec.remesh.sampling import perimeter

MAX_STEP = 3  # successive images further apart than this start a new segment (Sect. 4.1)
FAR = 2.0  # a pixel with no other perimeter pixel within this many median spacings maps to itself


def _sdiff(a, b, n: int):
    """Signed difference b - a on a cycle of n, in [-n/2, n/2)."""
    return (np.asarray(b) - np.asarray(a) + n // 2) % n - n // 2


def boundary_positions(frames: np.ndarray, max_frames: int = 8) -> np.ndarray:
    """``(n, 3 t) float64``: each perimeter pixel's positions in up to ``max_frames`` evenly
    spaced frames of ``frames (T, N, N, 3)``, side by side (distances then sum over frames)."""
    which, per = map_frames(len(frames), max_frames), perimeter(frames.shape[1])
    p = np.asarray(frames[which][:, per[:, 0], per[:, 1]], dtype=np.float64)  # (t, n, 3)
    return np.moveaxis(p, 0, 1).reshape(len(per), -1)


def map_frames(count: int, max_frames: int = 8) -> np.ndarray:
    """The frames of a clip of ``count`` that the boundary map looks at: up to ``max_frames``,
    evenly spaced."""
    return np.unique(np.linspace(0, count - 1, min(count, max_frames)).round().astype(int))


def nearest_map(x: np.ndarray, far: float = FAR) -> np.ndarray:
    """Each perimeter pixel's nearest perimeter pixel in ``x (n, d)`` other than itself and
    its two neighbours on the perimeter, with the two self-mapping rules of the module
    docstring."""
    n = len(x)
    i = np.arange(n)
    _, idx = cKDTree(x).query(x, k=min(4, n))
    idx = np.atleast_2d(idx).reshape(n, -1)
    near = (idx == i[:, None]) | (idx == ((i + 1) % n)[:, None]) | (idx == ((i - 1) % n)[:, None])
    first = np.argmax(~near, axis=1)  # the first candidate that is neither itself nor a neighbour
    m = np.where(~near[i, first], idx[i, first], i).astype(np.int64)
    spacing = np.median(np.linalg.norm(x - np.roll(x, 1, axis=0), axis=1))
    alone = np.linalg.norm(x - x[m], axis=1) > far * spacing  # no other side: the mesh's own boundary
    tip = (m[(i - 1) % n] == (i + 1) % n) & (m[(i + 1) % n] == (i - 1) % n)
    return np.where(alone | tip, i, m)


def _segments(m: np.ndarray, n: int) -> list[tuple[int, int, int]]:
    """``(start, length, direction)`` of the runs whose successive images step by 0..3 in
    one direction (the direction of the first nonzero step, -1 when there is none)."""
    steps = _sdiff(m[:-1], m[1:], n)
    out, start, d = [], 0, 0
    for i, s in enumerate(steps.tolist()):
        if d == 0 and 0 < abs(s) <= MAX_STEP:
            d = 1 if s > 0 else -1
        if not 0 <= s * (d or 1) <= MAX_STEP:
            out.append((start, i + 1 - start, d or -1))
            start, d = i + 1, 0
    out.append((start, len(m) - start, d or -1))
    return out


def _repair(m: np.ndarray, x: np.ndarray, start: int, length: int, d: int) -> None:
    """The 0- and 2-pixel-difference repairs inside one segment, in place: of the two
    one-pixel shifts that make the images consecutive, the one that adds less distance,
    among those that keep the neighbouring steps within 0..3."""
    n = len(m)

    def step(i):  # direction-relative step from pixel i to pixel i + 1
        return int(_sdiff(m[i], m[i + 1], n)) * d

    def cost(i, j):
        return float(np.sum((x[i] - x[j % n]) ** 2))

    end = start + length
    for i in range(start, end - 1):
        s = step(i)
        if s not in (0, 2):
            continue
        delta = 1 if s == 2 else -1  # how the shift changes step(i-1) and step(i+1)
        options = []
        if i == start or 0 <= step(i - 1) + delta <= MAX_STEP:  # move image i (by +d for a gap, -d for a tie)
            j = (m[i] + (d if s == 2 else -d)) % n
            options.append((cost(i, j) - cost(i, m[i]), i, j))
        if i + 2 >= end or 0 <= step(i + 1) + delta <= MAX_STEP:  # move image i + 1 (-d for a gap, +d for a tie)
            j = (m[i + 1] + (-d if s == 2 else d)) % n
            options.append((cost(i + 1, j) - cost(i + 1, m[i + 1]), i + 1, j))
        if options:
            _, k, j = min(options)
            m[k] = j


def build_map(frames: np.ndarray) -> np.ndarray:
    """``(4 (N - 1),) int64``: the boundary map of geometry video ``frames (T, N, N, 3)``."""
    x = boundary_positions(frames)
    m = nearest_map(x)
    for start, length, d in _segments(m, len(m)):
        _repair(m, x, start, length, d)
    return m


# ---------------------------------------------------------------- side information


def encode_map(m: np.ndarray) -> bytes:
    """The map's code (module docstring); ``decode_map`` inverts it exactly."""
    n = len(m)
    segs = _segments(m, n)
    lengths = [s[1] for s in segs]
    lo, hi = min(lengths), max(lengths)
    w = BitWriter()
    w.put(len(segs), width(n))
    w.put(lo, width(n))
    w.put(hi, width(n))
    for start, length, d in segs:
        w.put(length - lo, width(hi - lo))
        w.put(int(m[start]), width(n - 1))
        w.put(1 if d > 0 else 0, 1)
    exceptions = []
    for start, length, d in segs:
        for i in range(start, start + length - 1):
            s = int(_sdiff(m[i], m[i + 1], n)) * d
            if s != 1:
                exceptions.append((i, s))
    w.put(len(exceptions), width(n))
    prev = -1
    for i, s in exceptions:
        w.gamma(i - prev)
        prev = i
        w.put(0 if s == 0 else 1, 1)
        if s:
            w.unary(s - 2)
    return w.getvalue()


def decode_map(data: bytes, size: int) -> np.ndarray:
    """The map of an ``size`` x ``size`` geometry image from its code; ``FormatError`` if
    the code is malformed (lengths that do not cover the perimeter, images off it, ...)."""
    n = 4 * (size - 1)
    r = BitReader(data, "boundary map")
    count, lo, hi = r.get(width(n)), r.get(width(n)), r.get(width(n))
    if not (1 <= count <= n and 1 <= lo <= hi <= n):
        raise FormatError(f"boundary map: {count} segments of {lo}..{hi} pixels on a perimeter of {n}")
    segs, total = [], 0
    for _ in range(count):
        length = lo + r.get(width(hi - lo))
        first = r.get(width(n - 1))
        d = 1 if r.get(1) else -1
        if length > hi or first >= n:
            raise FormatError("boundary map: a segment's length or first image is out of range")
        segs.append((total, length, first, d))
        total += length
    if total != n:
        raise FormatError(f"boundary map: segments cover {total} pixels, the perimeter has {n}")
    steps = np.ones(n, dtype=np.int64)  # steps[i]: from pixel i to i + 1, direction-relative
    last = np.zeros(n, dtype=bool)  # pixels that end a segment
    last[[s + length - 1 for s, length, _, _ in segs]] = True
    pos = -1
    for _ in range(r.get(width(n))):
        pos += r.gamma(n)
        if pos >= n or last[pos]:
            raise FormatError(f"boundary map: an exception at pixel {pos} is not inside a segment")
        steps[pos] = 2 + r.unary(n) if r.get(1) else 0
    m = np.empty(n, dtype=np.int64)
    for start, length, first, d in segs:
        m[start] = first
        m[start + 1 : start + length] = first + d * np.cumsum(steps[start : start + length - 1])
    return m % n


def stitch(frames: np.ndarray, m: np.ndarray, per: np.ndarray | None = None) -> np.ndarray:
    """Frames ``(..., N, N, 3)`` with each perimeter pixel replaced by the average of itself
    and its image under ``m`` (all from the values before stitching); ``per (n, 2)`` the
    pixels ``m`` maps, the image's perimeter unless given (``charts.perimeters``)."""
    per = perimeter(frames.shape[-2]) if per is None else per
    src = frames[..., per[:, 0], per[:, 1], :]
    out = frames.copy()
    out[..., per[:, 0], per[:, 1], :] = 0.5 * (src + src[..., m, :])
    return out
