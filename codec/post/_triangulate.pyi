"""The stretch-adaptive triangulation (c/_triangulate.c over c/triangulate.h)."""

from typing import Any

Buffer = Any  # anything with the buffer protocol (numpy arrays, bytes, bytearray)

def triangulate(xyz: Buffer, N: int, reach: int) -> bytes: ...
