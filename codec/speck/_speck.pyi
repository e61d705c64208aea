"""The 3D-SPECK C core (c/_speck.c over c/speck.h)."""

from typing import Any

Buffer = Any  # anything with the buffer protocol (numpy arrays, bytes, bytearray)

class CorruptStream(ValueError): ...

def encode(
    coefficients: Buffer, frames: int, height: int, width: int, max_bytes: int, bias: float = ..., raw: bool = ...
) -> tuple[bytes, list[tuple[int, float, tuple[float, float, float]]]]: ...
def decode(
    data: Buffer, frames: int, height: int, width: int, out: Buffer, bias: float = ..., raw: bool = ...,
    scratch: Buffer | None = ...,
) -> tuple[int, int, int]: ...  # fmt: skip
def scratch_size(frames: int, height: int, width: int) -> int: ...
