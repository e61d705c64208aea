"""Adaptive smoothing (paper, Sect. 4.2): feature blocks, their side-information code, and
directional Taubin smoothing (in C, with its numpy reference; ``post_cl`` has the OpenCL twin).

Feature blocks (Sect. 4.2.1): the geometry image is cut into 4 x 4 blocks; a block whose
total feature content (``GeometryVideo.features``, the per-pixel mean absolute normal
curvature) exceeds ``threshold`` times the mean block's is a *feature block* and is left
alone. One bit per block, coded as runs: the first bit, then the lengths of the runs of
equal bits in serpentine order (row 0 left to right, row 1 right to left, ...) in Elias
gamma code (the paper says only "a single bit" per block; the runs are ours, and bring the
horse's 16384 blocks from 2048 bytes to 1018).

Directional Taubin smoothing (Sect. 4.2.2): every non-boundary pixel of a non-feature block
is smoothed with the two best of the 16 symmetric pairs of its 7 x 7 neighbourhood (one pair
per line through the pixel, the two pixels nearest it on that line): the pair with the
smallest total 3D distance to the pixel, then the best of the rest. The update is
``x += c * (mean of the four - x)``, with ``c = lambda = 0.6307`` then ``c = mu = -0.6347``,
25 times. The pairs are chosen once per GOF, on its middle frame as it comes in (stitched);
the paper does not say when it chooses them. Choosing per pass would cost 16 distance pairs
per pixel and pass; choosing per frame costs time on every frame and, when tried, did not
change the RMS measurably.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from geovideo.codec.post import _smooth
from geovideo.codec.post.bits import BitReader, BitWriter

BLOCK = 4
LAMBDA, MU = 0.6307, -0.6347
ITERATIONS = 25
THRESHOLD = 1.0  # feature blocks: content above this many times the mean block's
NONE = 16  # pair code of a pixel that is not smoothed: offset (0, 0)
DIRECTIONS = np.array([
    (0, 1), (1, 0), (1, 1), (1, -1), (1, 2), (2, 1), (1, -2), (2, -1),
    (1, 3), (3, 1), (1, -3), (3, -1), (2, 3), (3, 2), (2, -3), (3, -2),
])  # fmt: skip
"""(row, column) offsets: the 16 lines through a pixel of a 7 x 7 window, each by the pixel
on it nearest the centre (its mirror image is the pair's other half)."""


def block_grid(size: int, block: int = BLOCK) -> tuple[int, int]:
    n = -(-size // block)
    return n, n


def feature_blocks(features: np.ndarray, threshold: float = THRESHOLD, block: int = BLOCK) -> np.ndarray:
    """``(ceil(N / block),) * 2 bool``: the blocks whose total feature content exceeds
    ``threshold`` times the mean over blocks."""
    N = features.shape[0]
    nb = block_grid(N, block)[0]
    padded = np.zeros((nb * block, nb * block), dtype=np.float64)
    padded[:N, :N] = np.abs(features)
    sums = padded.reshape(nb, block, nb, block).sum(axis=(1, 3))
    return sums > threshold * sums.mean()


def _serpentine(bits: np.ndarray) -> np.ndarray:
    out = bits.copy()
    out[1::2] = out[1::2, ::-1]
    return out.ravel()


def encode_blocks(blocks: np.ndarray) -> bytes:
    """The run code of the module docstring; ``decode_blocks`` inverts it."""
    flat = _serpentine(blocks.astype(bool))
    w = BitWriter()
    w.put(int(flat[0]), 1)
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    for run in np.diff(np.r_[0, change, len(flat)]):
        w.gamma(int(run))
    return w.getvalue()


def decode_blocks(data: bytes, size: int, block: int = BLOCK) -> np.ndarray:
    """Feature blocks of an ``size`` x ``size`` image from their code (``FormatError`` when
    the runs do not add up to the number of blocks)."""
    nb = block_grid(size, block)[0]
    total = nb * nb
    r = BitReader(data, "feature blocks")
    flat = np.empty(total, dtype=bool)
    value, pos = bool(r.get(1)), 0
    while pos < total:
        run = r.gamma(total - pos)
        flat[pos : pos + run] = value
        pos, value = pos + run, not value
    grid = flat.reshape(nb, nb)
    grid[1::2] = grid[1::2, ::-1].copy()
    return grid


def smooth_mask(blocks: np.ndarray, size: int, block: int = BLOCK) -> np.ndarray:
    """``(N, N) bool``: the pixels smoothing moves (non-boundary pixels of non-feature blocks)."""
    mask = ~np.repeat(np.repeat(blocks, block, 0), block, 1)[:size, :size]
    mask[0, :] = mask[-1, :] = mask[:, 0] = mask[:, -1] = False
    return mask


def choose_pairs(frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``(N, N, 2) uint8``: each pixel's two best directions (indices into ``DIRECTIONS``),
    ``NONE`` for pixels outside ``mask``; in C (c/smooth.c), equal to ``choose_pairs_reference``."""
    N = frame.shape[0]
    out = np.empty((N, N, 2), np.uint8)
    _smooth.choose_pairs(np.ascontiguousarray(frame, np.float32), N, np.ascontiguousarray(mask, np.uint8),
                         DIRECTIONS.astype(np.int8), out, NONE)  # fmt: skip
    return out


def choose_pairs_reference(frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``choose_pairs`` in numpy: a pair's cost is its two 3D distances from the pixel summed, in
    float32 (each the root of (x^2 + y^2) + z^2); a pair off the image, or not finite, costs
    infinity; ties go to the lower index."""
    N = frame.shape[0]
    f = frame.astype(np.float32)
    p = np.pad(f, ((3, 3), (3, 3), (0, 0)), constant_values=np.nan)
    cost = np.empty((len(DIRECTIONS), N, N), dtype=np.float32)
    for k, (dy, dx) in enumerate(DIRECTIONS):
        a = p[3 + dy : 3 + dy + N, 3 + dx : 3 + dx + N] - f
        b = p[3 - dy : 3 - dy + N, 3 - dx : 3 - dx + N] - f
        cost[k] = _length(a) + _length(b)
    cost = np.where(np.isnan(cost), np.inf, cost)
    order = np.argsort(cost, axis=0, kind="stable")[:2]  # (2, N, N): ties to the lower index
    out = np.moveaxis(order, 0, -1).astype(np.uint8)
    out[~mask] = NONE
    return out


def _length(d: np.ndarray) -> np.ndarray:
    """The length of each vector of ``d (..., 3)``, the order of its sums fixed (as c/smooth.c)."""
    return np.sqrt((d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) + d[..., 2] * d[..., 2])


def _neighbours(pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The smoothed pixels ``(M,)`` of ``pairs`` and their four neighbours ``(M, 4)``, as flat
    indices: pair 0's two halves, then pair 1's."""
    N = pairs.shape[0]
    ys, xs = np.nonzero(pairs[..., 0] != NONE)
    offsets = DIRECTIONS[pairs[ys, xs].astype(np.int64)]  # (M, 2 pairs, 2)
    nb = [((ys + s * offsets[:, j, 0]) * N + xs + s * offsets[:, j, 1]) for j in (0, 1) for s in (1, -1)]
    return ys * N + xs, np.stack(nb, axis=1)


def taubin(frame: np.ndarray, pairs: np.ndarray, iterations: int = ITERATIONS) -> np.ndarray:
    """``frame (N, N, 3)`` after ``iterations`` lambda/mu passes with the given pairs; in C
    (c/smooth.c), equal to the bit to ``taubin_reference``."""
    return _taubin(frame, *_neighbours(pairs), iterations)


def _taubin(frame: np.ndarray, centre: np.ndarray, nb: np.ndarray, iterations: int = ITERATIONS) -> np.ndarray:
    """``taubin`` from ``_neighbours``, on a copy of ``frame``."""
    x = np.array(frame, np.float32, order="C")
    _smooth.taubin(x, centre, nb, 2 * iterations, LAMBDA, MU)
    return x


def taubin_reference(frame: np.ndarray, pairs: np.ndarray, iterations: int = ITERATIONS) -> np.ndarray:
    """``taubin`` in numpy."""
    centre, nb = _neighbours(pairs)
    nb = nb.T  # (4, M): each neighbour's column
    x = frame.reshape(-1, 3).astype(np.float32).copy()
    for _ in range(iterations):
        for c in (np.float32(LAMBDA), np.float32(MU)):
            mean = ((x[nb[0]] + x[nb[1]]) + (x[nb[2]] + x[nb[3]])) * np.float32(0.25)
            x[centre] = x[centre] + c * (mean - x[centre])  # every right-hand side read before the write
    return x.reshape(frame.shape)


def smooth_gof(frames: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Each frame of ``frames (T, N, N, 3)`` smoothed with the pairs of the middle frame, the
    frames side by side on the cores there are (the C passes release the interpreter)."""
    centre, nb = _neighbours(choose_pairs(frames[len(frames) // 2], mask))
    workers = min(len(frames), len(os.sched_getaffinity(0)))
    if workers < 2:
        return np.stack([_taubin(f, centre, nb) for f in frames])
    with ThreadPoolExecutor(workers, thread_name_prefix="smooth") as pool:
        return np.stack(list(pool.map(lambda f: _taubin(f, centre, nb), frames)))
