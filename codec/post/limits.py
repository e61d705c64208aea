"""The encoder's measurement of where smoothing stops paying (the side information's
smoothing limits), beyond the paper, which smooths at every rate."""

from __future__ import annotations

import numpy as np

from geovideo.codec.post.side import ALWAYS, SideInfo
from geovideo.codec.post.steps import PostProcessor, device


def _normals(frames: np.ndarray) -> np.ndarray:
    """Unit normals ``(..., N, N, 3)`` of geometry images from their grid derivatives."""
    du, dv = np.gradient(frames.astype(np.float64), axis=(-3, -2))
    n = np.cross(du, dv)
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)


def smoothing_limits(header, side: SideInfo, uncoded, cuts, decoded, transform=None) -> list[int]:
    """Per GOF, the payload bytes from which smoothing stops paying (``ALWAYS`` if never),
    measured by the encoder: ``uncoded(k)`` gives GOF ``k``'s frames, ``cuts[k]`` the prefix
    lengths to try (its breakpoints), ``decoded(k, nbytes, processor)`` the GOF decoded
    from a prefix and post-processed.

    Beyond the paper, which smooths at every rate: at high rates smoothing raises the RMS
    (tests/bench/post.py shows it). The test is the error along the uncoded surface's
    normals (a stand-in for the surface distance that ignores sliding along the surface),
    stitched against stitched and smoothed, on three frames around the middle one (whose
    pairs the decoder uses for the whole GOF); smoothing is assumed to keep losing above the
    first prefix where it loses, so the prefixes are searched by bisection."""
    cl = device(transform)
    size = header.height
    stitched = PostProcessor(size, side, ("stitch",), cl)
    smoothing = PostProcessor(size, side, ("smooth",), cl)
    limits = []
    for k, candidates in enumerate(cuts):
        ref = uncoded(k)
        T = len(ref)
        pick = sorted({max(0, T // 2 - 2), T // 2, min(T - 1, T // 2 + 2)})  # centred on frame T // 2
        ref, normals = ref[pick].astype(np.float64), _normals(ref[pick])

        def loses(nbytes: int, k=k, pick=pick, ref=ref, normals=normals) -> bool:
            x = decoded(k, nbytes, stitched)[pick]
            y = smoothing.apply(x)
            err = [np.mean(np.sum((z - ref) * normals, axis=-1) ** 2) for z in (x, y)]
            return err[1] > err[0]

        c = sorted(set(candidates))
        lo, hi = 0, len(c)  # the first candidate where smoothing loses lies in c[lo:hi], or nowhere
        while lo < hi:
            mid = (lo + hi) // 2
            if loses(c[mid]):
                hi = mid
            else:
                lo = mid + 1
        limits.append(c[lo] if lo < len(c) else ALWAYS)
    return limits
