"""The encoder's measurement of where smoothing stops paying (the side information's
smoothing limits), beyond the paper, which smooths at every rate."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from geovideo.codec.post.side import ALWAYS, SideInfo
from geovideo.codec.post.steps import PostProcessor, device

BETWEEN = 4
"""Prefix lengths tried per interval between two breakpoints (geometrically spaced): a GOF's
breakpoints are bit-plane ends, each plane many more bytes than the one before, and a limit
is one of the prefixes tried."""


def _normals(frames: np.ndarray) -> np.ndarray:
    """Unit normals ``(..., N, N, 3)`` of geometry images from their grid derivatives."""
    du, dv = np.gradient(frames.astype(np.float64), axis=(-3, -2))
    n = np.cross(du, dv)
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)


def candidates(breakpoints, between: int = BETWEEN) -> list[int]:
    """The prefix lengths a limit is searched among: the positive ``breakpoints`` and, in
    each interval between two of them, ``between - 1`` more, geometrically spaced."""
    c = sorted({int(b) for b in breakpoints if b > 0})
    out = set(c)
    for lo, hi in zip(c, c[1:]):
        out.update(int(round(lo * (hi / lo) ** (i / between))) for i in range(1, between))
    return sorted(out)


def _ratio(smoothed: float, stitched: float) -> float:
    """RMS after smoothing over RMS before, from the two mean squares."""
    if stitched > 0:
        return float(np.sqrt(smoothed / stitched))
    return 1.0 if smoothed == 0 else np.inf


def loses(stitched: np.ndarray, smoothed: np.ndarray, uncoded: np.ndarray, normals: np.ndarray,
          forward: Callable[[np.ndarray], float] | None = None) -> bool:  # fmt: skip
    """Whether smoothing raises the error of frames ``stitched`` (the same frames
    ``smoothed``), a stand-in for the surface RMS, the mean of a backward and a forward
    distance. Backward: each pixel's distance from the ``uncoded`` frames along their unit
    ``normals``. Forward, where the encoder has the source mesh: ``forward(frames)``, the
    mean square of the source's distance from decoded frames (``encode`` measures it at the
    source's vertices); the source holds detail between the pixels that smoothing takes
    further away. Smoothing loses when the mean of the two RMS ratios exceeds 1 (the
    backward one alone without ``forward``)."""
    ratios = [_ratio(*(float(np.mean(np.sum((z - uncoded) * normals, axis=-1) ** 2)) for z in (smoothed, stitched)))]
    if forward is not None:
        ratios.append(_ratio(forward(smoothed), forward(stitched)))
    return float(np.mean(ratios)) > 1.0


class SmoothingLimits:
    """The payload bytes, per GOF, from which smoothing stops paying (``ALWAYS`` if never),
    measured by the encoder one GOF at a time (``of``), with the post-processing of ``side``
    on ``transform``'s device where it has one.

    Beyond the paper, which smooths at every rate: at high rates smoothing raises the RMS
    (tests/bench/post.py shows it). The test (``loses``) looks at three frames around the
    middle one (whose pairs the decoder uses for the whole GOF), stitched against stitched
    and smoothed; smoothing is assumed to keep losing above the first prefix where it
    loses, so the prefixes (``candidates``) are searched by bisection."""

    def __init__(self, header, side: SideInfo, transform=None):
        cl = device(transform)
        self.stitched = PostProcessor(header.height, side, ("stitch",), cl)
        self.smoothing = PostProcessor(header.height, side, ("smooth",), cl)

    @staticmethod
    def frames(T: int) -> list[int]:
        """The frames of a ``T``-frame GOF that the test looks at."""
        return sorted({max(0, T // 2 - 2), T // 2, min(T - 1, T // 2 + 2)})  # centred on frame T // 2

    def of(
        self,
        uncoded: np.ndarray,
        breakpoints,
        decoded,
        forward: Callable[[np.ndarray], float] | None = None,
        end: int | None = None,
    ) -> int:
        """The limit of a GOF whose frames are ``uncoded``: the first prefix length
        (``candidates`` of ``breakpoints``) where smoothing loses, ``decoded(nbytes,
        processor)`` giving the GOF decoded from a prefix and post-processed; ``forward``
        (``loses``) takes the frames ``frames(len(uncoded))`` of such a decode. Prefixes
        past ``end`` decode as ``end`` does (a source mesh's refinement follows the geometry
        video): each is tested once."""
        pick = self.frames(len(uncoded))
        ref = uncoded[pick].astype(np.float64)
        normals = _normals(ref)
        verdicts: dict[int, bool] = {}

        def loses_at(nbytes: int) -> bool:
            n = nbytes if end is None else min(nbytes, end)
            if n not in verdicts:
                x = decoded(n, self.stitched)[pick]
                verdicts[n] = loses(x, self.smoothing.apply(x), ref, normals, forward)
            return verdicts[n]

        c = candidates(breakpoints)
        lo, hi = 0, len(c)  # the first candidate where smoothing loses lies in c[lo:hi], or nowhere
        while lo < hi:
            mid = (lo + hi) // 2
            if loses_at(c[mid]):
                hi = mid
            else:
                lo = mid + 1
        return c[lo] if lo < len(c) else ALWAYS
