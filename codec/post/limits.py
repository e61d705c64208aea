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


class SmoothingLimits:
    """The payload bytes, per GOF, from which smoothing stops paying (``ALWAYS`` if never),
    measured by the encoder one GOF at a time (``of``), with the post-processing of ``side``
    on ``transform``'s device where it has one.

    Beyond the paper, which smooths at every rate: at high rates smoothing raises the RMS
    (tests/bench/post.py shows it). The test is the error along the uncoded surface's
    normals (a stand-in for the surface distance that ignores sliding along the surface),
    stitched against stitched and smoothed, on three frames around the middle one (whose
    pairs the decoder uses for the whole GOF); smoothing is assumed to keep losing above the
    first prefix where it loses, so the prefixes are searched by bisection."""

    def __init__(self, header, side: SideInfo, transform=None):
        cl = device(transform)
        self.stitched = PostProcessor(header.height, side, ("stitch",), cl)
        self.smoothing = PostProcessor(header.height, side, ("smooth",), cl)

    def of(self, uncoded: np.ndarray, candidates, decoded) -> int:
        """The limit of a GOF whose frames are ``uncoded``: the first of the prefix lengths
        ``candidates`` where smoothing loses, ``decoded(nbytes, processor)`` giving the GOF
        decoded from a prefix and post-processed."""
        T = len(uncoded)
        pick = sorted({max(0, T // 2 - 2), T // 2, min(T - 1, T // 2 + 2)})  # centred on frame T // 2
        ref, normals = uncoded[pick].astype(np.float64), _normals(uncoded[pick])

        def loses(nbytes: int) -> bool:
            x = decoded(nbytes, self.stitched)[pick]
            y = self.smoothing.apply(x)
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
        return c[lo] if lo < len(c) else ALWAYS
