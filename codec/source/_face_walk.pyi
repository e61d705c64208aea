"""The connectivity block's face walk (c/_face_walk.c over c/face_walk.h)."""

from typing import Any

Buffer = Any  # anything with the buffer protocol (numpy arrays, bytes, bytearray)

def encode(q: Buffer, a: Buffer, near: Buffer, sign: int, faces: Buffer) -> tuple[bytes, bytes]: ...
def decode(q: Buffer, a: Buffer, near: Buffer, sign: int, ranks: Buffer, escapes: Buffer) -> bytes | int: ...
