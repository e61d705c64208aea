"""How the connectivity block's integer arrays are stored: made compressible (``METHODS``:
as they are, as zigzagged deltas, or as first appearances) and packed into raw LZMA2
streams whose inflated size the caller bounds before anything is inflated."""

from __future__ import annotations

import lzma

import numpy as np

from geovideo.codec.errors import FormatError

FILTERS = [{"id": lzma.FILTER_LZMA2, "preset": 9 | lzma.PRESET_EXTREME}]
METHODS = ("plain", "delta", "fresh")  # how an index array is made compressible (pack_indices)


def deflate(data: bytes) -> bytes:
    return lzma.compress(data, format=lzma.FORMAT_RAW, filters=FILTERS)


def inflate(data: bytes, size: int, what: str) -> bytes:
    """Exactly ``size`` bytes from an lzma stream; ``FormatError`` naming ``what`` otherwise."""
    d = lzma.LZMADecompressor(format=lzma.FORMAT_RAW, filters=FILTERS)
    try:
        out = d.decompress(data, max_length=size)
    except lzma.LZMAError as e:
        raise FormatError(f"connectivity block: {what} is corrupt ({e})") from None
    if len(out) != size or not d.eof:
        raise FormatError(f"connectivity block: {what} does not hold {size} bytes")
    return out


def zigzag(d: np.ndarray) -> np.ndarray:
    return ((d << 1) ^ (d >> 63)).astype(np.uint64)


def unzigzag(z: np.ndarray) -> np.ndarray:
    z = z.astype(np.int64)
    return (z >> 1) ^ -(z & 1)


def pack_indices(idx: np.ndarray, method: str) -> bytes:
    """Flat non-negative indices as little-endian uint32, after ``method``: ``plain`` as they
    are, ``delta`` each minus the one before (zigzag), ``fresh`` the distance below one past
    the largest so far (0 for an index never seen, in files numbered by first use)."""
    flat = idx.ravel().astype(np.int64)
    if method == "delta":
        flat = zigzag(np.diff(flat, prepend=0)).astype(np.int64)
    elif method == "fresh":
        top = np.maximum.accumulate(np.concatenate([[-1], flat[:-1]])) + 1
        flat = zigzag(top - flat).astype(np.int64)
    if flat.size and flat.max() >= 1 << 32:
        raise ValueError("index too large")
    # byte planes, most significant last: the high bytes of small numbers are runs of zeros
    return flat.astype("<u4").view(np.uint8).reshape(-1, 4).T.tobytes()


def unpack_indices(data: bytes, count: int, method: str, limit: int, what: str) -> np.ndarray:
    planes = np.frombuffer(data, np.uint8).reshape(4, count)
    flat = np.ascontiguousarray(planes.T).view("<u4").ravel().astype(np.int64)
    if method == "delta":
        flat = np.cumsum(unzigzag(flat))
    elif method == "fresh":
        out = np.empty(count, np.int64)
        d, top = unzigzag(flat), 0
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


def best_indices(idx: np.ndarray) -> tuple[int, bytes]:
    """The method (index into METHODS) whose stream compresses smallest, and that stream."""
    packed = [deflate(pack_indices(idx, m)) for m in METHODS]
    best = int(np.argmin([len(p) for p in packed]))
    return best, packed[best]
