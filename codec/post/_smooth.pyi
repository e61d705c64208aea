"""Directional Taubin smoothing: its pairs and passes (c/_smooth.c over c/smooth.h)."""

from typing import Any

Buffer = Any  # anything with the buffer protocol (numpy arrays, bytes, bytearray)

def taubin(x: Buffer, centre: Buffer, nb: Buffer, passes: int, lam: float, mu: float, /) -> None: ...
def choose_pairs(frame: Buffer, N: int, mask: Buffer, dirs: Buffer, out: Buffer, none: int, /) -> None: ...
