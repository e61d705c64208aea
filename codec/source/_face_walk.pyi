"""The connectivity block's faces stream (c/_face_walk.c over c/face_walk.h)."""

from typing import Any

Buffer = Any  # anything with the buffer protocol (numpy arrays, bytes, bytearray)

def encode(q: Buffer, sign: int, faces: Buffer) -> bytes: ...
def decode(q: Buffer, sign: int, F: int, data: Buffer) -> bytes | int: ...
