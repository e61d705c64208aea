"""3D-SPECK (paper, Sect. 3) with adaptive arithmetic coding: the C core behind ``coder``,
and its pure-Python twin in ``reference``."""

from geovideo.codec.speck.coder import BIAS, Breakpoint, DecodeInfo, decode, encode, scratch_for

__all__ = ["BIAS", "Breakpoint", "DecodeInfo", "decode", "encode", "scratch_for"]
