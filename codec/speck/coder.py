"""3D-SPECK over one GOF (paper, Sect. 3.3): the C core behind a numpy interface.

``encode`` takes the ``(3, T, H, W)`` coefficients in units of the quantization step and
returns an embedded stream with its rate-distortion breakpoints; ``decode`` turns any prefix
of such a stream back into coefficients. The pure-Python twin is ``reference``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geovideo.codec.errors import FormatError
from geovideo.codec.speck import _speck

BIAS = -0.0625
"""b of Eqs. (2)-(3): a magnitude known to lie in [m, m + 2^n) is reconstructed as
m + (0.5 + b) 2^n, a little towards zero where the density of magnitudes is higher.
The paper asks only b < 0; when it was chosen, -1/16 left less squared error than -1/8 and
-1/4 at every rate tried (tests/bench/codec.py prints PSNR per rate with it)."""


@dataclass(frozen=True)
class Breakpoint:
    """End of one bit-plane pass: the stream's first ``bytes`` bytes leave ``sqerr`` (squared
    error summed over all coefficients, in squared quantization steps), ``block_sqerr`` of
    the x, y and z blocks each."""

    bytes: int
    sqerr: float
    block_sqerr: tuple[float, float, float]


@dataclass(frozen=True)
class DecodeInfo:
    bytes_used: int
    planes: int
    planes_complete: int


def encode(coefficients: np.ndarray, max_bytes: int | None = None, raw: bool = False):
    """Code ``(3, T, H, W)`` coefficients; returns ``(stream bytes, [Breakpoint, ...])``.

    ``max_bytes`` cuts the stream (any cut is a valid prefix); by default it is bounded only by
    a generous 8 bytes per coefficient. ``raw`` writes the same decisions as plain bits.
    """
    c = np.ascontiguousarray(coefficients, dtype=np.float32)
    if c.ndim != 4 or c.shape[0] != 3:
        raise ValueError(f"coefficients must be (3, T, H, W), got {c.shape}")
    if max_bytes is None:
        max_bytes = 8 * c.size + 64
    _, T, H, W = c.shape
    data, points = _speck.encode(c, T, H, W, int(max_bytes), BIAS, raw)
    return data, [Breakpoint(b, e, blocks) for b, e, blocks in points]


def scratch_for(frames: int, height: int, width: int) -> bytearray:
    """Reusable decoder memory for blocks of this shape (see :func:`decode`)."""
    return bytearray(_speck.scratch_size(frames, height, width))


def decode(
    data,
    frames: int,
    height: int,
    width: int,
    out: np.ndarray | None = None,
    raw: bool = False,
    scratch: bytearray | None = None,
):
    """Decode any prefix of a stream; returns ``((3, T, H, W) float32, DecodeInfo)``.

    ``out`` and ``scratch`` (from :func:`scratch_for`), when given, are reused: a caller that
    decodes GOF after GOF of one shape keeps both. Raises FormatError if the stream's first
    byte is impossible; everything else about a corrupt payload gives a (wrong)
    reconstruction, never a crash.
    """
    shape = (3, frames, height, width)
    if out is None:
        out = np.empty(shape, dtype=np.float32)
    elif out.shape != shape or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise ValueError(f"out must be a C-contiguous float32 array of shape {shape}")
    try:
        used, planes, complete = _speck.decode(data, frames, height, width, out, BIAS, raw, scratch)
    except _speck.CorruptStream as e:
        raise FormatError(f"GOF stream: corrupt stream: {e}") from None
    return out, DecodeInfo(used, planes, complete)
