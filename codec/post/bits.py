"""Bit-level writing and reading for the side information (``stitch``, ``smooth``).

Bits are packed most significant first. The reader raises ``FormatError`` when asked for
more bits than it holds, so a truncated or corrupt block can never loop or over-allocate.
"""

from __future__ import annotations

from geovideo.codec.errors import FormatError


def width(n: int) -> int:
    """Bits that hold every value in 0..n (at least 1)."""
    return max(1, int(n).bit_length())


class BitWriter:
    def __init__(self):
        self._bits: list[int] = []

    def put(self, value: int, nbits: int) -> None:
        """``value`` (0 <= value < 2^nbits) in ``nbits`` bits."""
        if not 0 <= value < 1 << nbits:
            raise ValueError(f"{value} does not fit in {nbits} bits")
        self._bits.extend((value >> (nbits - 1 - i)) & 1 for i in range(nbits))

    def unary(self, n: int) -> None:
        """Golomb code with m = 1: ``n`` ones, then a zero."""
        self._bits.extend([1] * n + [0])

    def gamma(self, n: int) -> None:
        """Elias gamma code of ``n`` >= 1: ``bitlen(n) - 1`` zeros, then ``n`` in binary."""
        if n < 1:
            raise ValueError("Elias gamma codes positive integers")
        b = n.bit_length()
        self._bits.extend([0] * (b - 1))
        self.put(n, b)

    def __len__(self) -> int:
        return len(self._bits)

    def getvalue(self) -> bytes:
        bits = self._bits + [0] * (-len(self._bits) % 8)
        return bytes(sum(bits[i + k] << (7 - k) for k in range(8)) for i in range(0, len(bits), 8))


class BitReader:
    def __init__(self, data: bytes, what: str = "side information"):
        self._data, self._pos, self._end, self._what = data, 0, 8 * len(data), what

    def _bit(self) -> int:
        if self._pos >= self._end:
            raise FormatError(f"{self._what} ends early (truncated or corrupt)")
        b = (self._data[self._pos >> 3] >> (7 - (self._pos & 7))) & 1
        self._pos += 1
        return b

    def get(self, nbits: int) -> int:
        v = 0
        for _ in range(nbits):
            v = (v << 1) | self._bit()
        return v

    def unary(self, limit: int) -> int:
        n = 0
        while self._bit():
            n += 1
            if n > limit:
                raise FormatError(f"{self._what}: a unary code exceeds {limit}")
        return n

    def gamma(self, limit: int) -> int:
        """An Elias gamma code, refused above ``limit`` (bounds the loop and the value)."""
        zeros = 0
        while not self._bit():
            zeros += 1
            if zeros > limit.bit_length():
                raise FormatError(f"{self._what}: an Elias gamma code exceeds {limit}")
        v = (1 << zeros) | self.get(zeros)
        if v > limit:
            raise FormatError(f"{self._what}: value {v} exceeds {limit}")
        return v

    @property
    def bits_left(self) -> int:
        return self._end - self._pos
