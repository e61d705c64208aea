"""The side information of the paper's post-processing (Sect. 4), as the .gvs header holds it
(FORMAT.md has the layout): the encoder makes it from the uncoded geometry video
(``side_info``) and packs it (``pack_side``); a decoder reads it back (``unpack_side``)."""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from geovideo.codec.errors import FormatError
from geovideo.codec.post import smooth, stitch

RECORD = struct.Struct("<BI")  # kind, length
BOUNDARY_MAP, FEATURE_BLOCKS, SMOOTHING_LIMITS, TILE_MAPS = 1, 2, 3, 4
ALWAYS = 0xFFFFFFFF  # a smoothing limit that no prefix reaches


@dataclass
class SideInfo:
    boundary_map: np.ndarray | None = None  # (4 (N - 1),) int64
    feature_blocks: np.ndarray | None = None  # (ceil(N / block),) * 2 bool
    block: int = smooth.BLOCK
    smoothing_limits: list[int] | None = None  # per GOF: smooth only prefixes shorter than this
    tile_maps: list[np.ndarray] | None = None  # a multi-chart video's: each tile's boundary map, on its perimeter


def side_info(
    frames: np.ndarray,
    features: np.ndarray | None,
    threshold: float = smooth.THRESHOLD,
    tiles: np.ndarray | None = None,
) -> SideInfo:
    """The side information of geometry video ``frames (T, N, N, 3)`` with per-pixel
    ``features (N, N)`` (no feature blocks when None). With ``tiles`` (a multi-chart video,
    ``charts``), a boundary map per tile, each along the tile's own cut, and no feature
    blocks: smoothing's neighbourhoods would reach across a tile's edge."""
    if tiles is not None:
        few = np.asarray(frames[stitch.map_frames(len(frames))])  # the frames every tile's map looks at
        return SideInfo(tile_maps=[stitch.build_map(few[:, r : r + n, c : c + n]) for r, c, n in tiles])
    blocks = smooth.feature_blocks(features, threshold) if features is not None else None
    return SideInfo(stitch.build_map(frames), blocks)


def pack_side(side: SideInfo) -> bytes:
    out = b""
    if side.boundary_map is not None:
        code = stitch.encode_map(side.boundary_map)
        out += RECORD.pack(BOUNDARY_MAP, len(code)) + code
    if side.feature_blocks is not None:
        code = bytes([side.block]) + smooth.encode_blocks(side.feature_blocks)
        out += RECORD.pack(FEATURE_BLOCKS, len(code)) + code
    if side.smoothing_limits is not None:
        code = struct.pack(f"<{len(side.smoothing_limits)}I", *side.smoothing_limits)
        out += RECORD.pack(SMOOTHING_LIMITS, len(code)) + code
    if side.tile_maps is not None:
        codes = [stitch.encode_map(m) for m in side.tile_maps]
        code = struct.pack("<I", len(codes)) + b"".join(struct.pack("<I", len(c)) + c for c in codes)
        out += RECORD.pack(TILE_MAPS, len(code)) + code
    return out


def unpack_side(data: bytes, size: int, gofs: int | None = None, tiles: np.ndarray | None = None) -> SideInfo:
    """The side information of an ``size`` x ``size`` clip of ``gofs`` GOFs, with ``tiles``
    where it is a multi-chart video (``FormatError`` if malformed)."""
    side, pos, seen = SideInfo(), 0, set()
    while pos < len(data):
        if pos + RECORD.size > len(data):
            raise FormatError("side information ends inside a record header")
        kind, n = RECORD.unpack_from(data, pos)
        pos += RECORD.size
        if kind in seen or kind not in (BOUNDARY_MAP, FEATURE_BLOCKS, SMOOTHING_LIMITS, TILE_MAPS):
            raise FormatError(f"side information: unknown or repeated record kind {kind}")
        if n > len(data) - pos:
            raise FormatError(f"side information: record of {n} bytes runs past the end")
        body, pos = data[pos : pos + n], pos + n
        seen.add(kind)
        if (kind == BOUNDARY_MAP and tiles is not None) or (kind == TILE_MAPS and tiles is None):
            raise FormatError("side information: a boundary map does not match the file's charts")
        if kind == BOUNDARY_MAP:
            side.boundary_map = stitch.decode_map(body, size)
        elif kind == TILE_MAPS and tiles is not None:  # (checked above)
            side.tile_maps = _tile_maps(body, tiles)
        elif kind == SMOOTHING_LIMITS:
            if len(body) % 4 or (gofs is not None and len(body) != 4 * gofs):
                raise FormatError(f"smoothing limits: {len(body)} bytes for {gofs} GOFs")
            side.smoothing_limits = list(struct.unpack(f"<{len(body) // 4}I", body))
        else:
            if not body or not 1 <= body[0] <= 64:
                raise FormatError("feature blocks: block size not in 1..64")
            side.block = body[0]
            side.feature_blocks = smooth.decode_blocks(body[1:], size, side.block)
    return side


def _tile_maps(body: bytes, tiles: np.ndarray) -> list[np.ndarray]:
    """Each tile's boundary map from a TILE_MAPS record (FORMAT.md)."""
    if len(body) < 4 or struct.unpack_from("<I", body)[0] != len(tiles):
        raise FormatError(f"tile boundary maps: the record does not hold one map for each of {len(tiles)} tiles")
    maps, pos = [], 4
    for _, _, n in tiles:
        if pos + 4 > len(body):
            raise FormatError("tile boundary maps: the record ends inside a map's length")
        (length,) = struct.unpack_from("<I", body, pos)
        if length > len(body) - pos - 4:
            raise FormatError("tile boundary maps: a map runs past the record")
        maps.append(stitch.decode_map(body[pos + 4 : pos + 4 + length], int(n)))
        pos += 4 + length
    if pos != len(body):
        raise FormatError("tile boundary maps: bytes left after the last map")
    return maps
