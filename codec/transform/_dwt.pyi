"""The inverse of the 3D DWT, along time and the spatial levels (c/_dwt.c over c/dwt.h)."""

from typing import Any

Buffer = Any  # anything with the buffer protocol (numpy arrays, bytes, bytearray)

def inverse_2d(x: Buffer, h: int, w: int, levels: int, lod: int, /) -> None: ...
def along_time(x: Buffer, out: Buffer, m: Buffer, t: int, /) -> None: ...
