"""The inverse spatial levels of the 3D DWT (c/_dwt.c over c/dwt.h)."""

from typing import Any

Buffer = Any  # anything with the buffer protocol (numpy arrays, bytes, bytearray)

def inverse_2d(x: Buffer, h: int, w: int, levels: int, lod: int, /) -> None: ...
