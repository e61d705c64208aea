"""The .gvs container: header, index, GOF payloads. ``FORMAT.md`` documents every byte.

Reading never trusts a field before checking it: sizes against the format's limits, counts
against each other, offsets against the file's length, and a CRC over header and index.
Everything wrong raises :class:`FormatError` with the field's name.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

from geovideo.codec.errors import FormatError
from geovideo.codec.mesh.formats import MAX_COORDINATE, MAX_VERTICES

MAGIC = b"\x89GVS\r\n\x1a\n"
VERSION = 3  # 3: the connectivity block's faces are a range-coded walk; older files are read without one
SOURCE_SINCE = 3  # the oldest version whose connectivity block (and so refinement) this reader reads
HEADER = struct.Struct("<8sHHIIHHBBBBId3f3ffI")  # everything up to the index
GOF_ENTRY = struct.Struct("<QIHB")  # offset, length, frames, breakpoints
BREAKPOINT = struct.Struct("<If")  # bytes, mean squared error per sample
CRC = struct.Struct("<I")

MAX_FRAMES = 1 << 20
MAX_GRID = 4096
MAX_GOF = 64
MAX_LEVELS = 8
MAX_BREAKPOINTS = 63  # a bit-plane pass each, of the geometry video and then of the refinement
MAX_GOF_SAMPLES = 1 << 28  # 3 * gof * height * width: bounds the decoder's buffers (1 GiB)
MAX_INDEX = GOF_ENTRY.size + MAX_BREAKPOINTS * BREAKPOINT.size  # per GOF
MAX_SIDE = 1 << 20  # bytes of side information (post-processing; see post/side.py)
SIDE_LENGTH = struct.Struct("<I")
HAS_SIDE = 1  # flags bit 0: a side-information block follows the index
TEMPORAL_SHIFT, TEMPORAL_MASK = 1, 6  # flags bits 1-2: the transform along time (dwt.py), by code:
TEMPORAL_CODES = {"haar": 0, "cdf97": 1, "klt": 2}  # Haar (the paper's), CDF 9/7, KLT (a basis block follows)
MAX_BASIS = 2 * 2 * MAX_GOF**2  # bytes of KLT bases: at most two GOF lengths, float16
MIN_STEP, MAX_STEP = 1e-30, 1e20  # so that 2^31 steps, the largest magnitude, stay finite in float32
HAS_SOURCE = 8  # flags bit 3: a source block (connectivity and refinement) follows the side information
SOURCE_FIXED = struct.Struct("<Id")  # connectivity bytes, refinement step (0: no refinement)
HEAD = struct.Struct("<I")  # per GOF: bytes of geometry video before its refinement
MAX_SOURCE = 1 << 29  # bytes of connectivity
HAS_ORIGIN = 16  # flags bit 4: the clip's origin ends the index
ORIGIN = struct.Struct("<3d")  # the origin (x, y, z): what every coordinate of the file is measured from
HAS_WEIGHTS = 32  # flags bit 5: a factor per KLT component follows the KLT basis
MAX_WEIGHTS = 2 * 2 * MAX_GOF  # bytes of component weights: at most two GOF lengths, float16
WEIGHT_RANGE = (1 / 256, 256)  # a component weight's bounds


@dataclass(frozen=True)
class ClipHeader:
    """What a decoder needs before the first GOF. Lengths in samples, coordinates in model units."""

    frames: int
    vertices: int  # of the source mesh; 0 if unknown
    height: int
    width: int
    gof_size: int
    spatial_levels: int
    temporal_levels: int
    step: float  # quantization step of the coefficients
    bbox_min: tuple[float, float, float]
    bbox_max: tuple[float, float, float]
    frame_rate: float = 30.0
    side: bytes = b""  # side information for post-processing (post/side.py decodes it); b"" if none
    temporal_filter: str = "haar"  # along time: "haar" (the paper's), "cdf97" or "klt" (dwt.TEMPORAL_FILTERS)
    temporal_basis: bytes = b""  # "klt": the synthesis matrices, float16, for each GOF length (basis_lengths)
    temporal_weights: bytes = b""  # "klt": a factor per component, float16, for each GOF length; b"": all 1
    connectivity: bytes = b""  # the source mesh (connectivity.pack); b"" if the file has none
    refine_step: float = 0.0  # the refinement layer's coefficient step (refine.py); 0 if none
    heads: tuple[int, ...] = ()  # with connectivity: per GOF, the geometry video's bytes before the refinement
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the clip's coordinates, box included, are from here
    version: int = VERSION  # of the format: what a decoder reads the payloads as (1 .. VERSION)

    @functools.cached_property
    def source(self):
        """The source mesh's ``connectivity.Connectivity`` (None without a connectivity block);
        ``FormatError`` if the block is malformed."""
        if not self.connectivity:
            return None
        from geovideo.codec.source import connectivity

        return connectivity.unpack(self.connectivity, self.vertices, self._chart_grid)

    @functools.cached_property
    def charts(self) -> np.ndarray | None:
        """``(C, 3)`` the tiles of a multi-chart video (``charts``), else None; read from the
        connectivity block without decoding its faces. ``FormatError`` if malformed."""
        if not self.connectivity:
            return None
        from geovideo.codec.source import connectivity

        return connectivity.tiles(self.connectivity, self._chart_grid)

    @property
    def _chart_grid(self) -> int:
        """The side a chart layout is checked against: a multi-chart grid is square (0 fails the check)."""
        return self.height if self.height == self.width else 0

    @functools.cached_property
    def chart_labels(self) -> np.ndarray | None:
        """``(H, W)``: each pixel's tile in a multi-chart video (-1 where empty), else None."""
        if self.charts is None:
            return None
        from geovideo.codec.remesh import charts

        return charts.labels(self.charts, self.height)

    @property
    def gof_count(self) -> int:
        return -(-self.frames // self.gof_size)

    def gof_frames(self, k: int) -> int:
        """Frames in GOF ``k`` (the last one may be shorter)."""
        return min(self.gof_size, self.frames - k * self.gof_size)

    @property
    def basis_lengths(self) -> list[int]:
        """The GOF lengths a KLT basis is stored for, in order: the GOF size, then the last
        GOF's when it is shorter."""
        return list(dict.fromkeys(self.gof_frames(k) for k in (0, self.gof_count - 1)))

    def basis(self, frames: int) -> bytes:
        """The KLT synthesis matrix for GOFs of ``frames`` frames, as float32 bytes (dwt.Plan)."""
        return self._per_length(self.temporal_basis, frames, lambda n: n * n, "basis")

    def weights(self, frames: int) -> bytes:
        """The KLT components' factors for GOFs of ``frames`` frames, as float32 bytes (dwt.Plan's
        ``component_weights``), or b"" where the file has none."""
        return self._per_length(self.temporal_weights, frames, lambda n: n, "weights") if self.temporal_weights else b""

    def _per_length(self, blob: bytes, frames: int, count, what: str) -> bytes:
        """The float16 values ``blob`` holds for GOFs of ``frames`` frames, as float32 bytes: one
        run of ``count(n)`` values per GOF length n of ``basis_lengths``, in that order."""
        offset = 0
        for n in self.basis_lengths:
            if n == frames:
                return np.frombuffer(blob, "<f2", count(n), offset).astype(np.float32).tobytes()
            offset += 2 * count(n)
        raise ValueError(f"no {what} for {frames}-frame GOFs")

    @property
    def center(self) -> tuple[float, float, float]:
        (x0, y0, z0), (x1, y1, z1) = self.bbox_min, self.bbox_max
        return (x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2

    @property
    def diagonal(self) -> float:
        return math.dist(self.bbox_min, self.bbox_max)

    @property
    def reach(self) -> float:
        """How far from 0 the clip's coordinates go, the origin added (one axis at a time)."""
        return max(abs(o) + max(abs(a), abs(b)) for o, a, b in zip(self.origin, self.bbox_min, self.bbox_max))

    @property
    def counted_vertices(self) -> int:
        """The vertices bpv counts: the source mesh's, or the grid's where the file does not know it."""
        return self.vertices or self.height * self.width

    def bpv(self, nbytes: int, frames: int | None = None) -> float:
        """``nbytes`` of this clip (``frames`` of it; all by default) in bits per vertex per frame."""
        return bits_per_vertex(nbytes, self.counted_vertices, self.frames if frames is None else frames)


def bits_per_vertex(nbytes: int, vertices: int, frames: int) -> float:
    """bpv: 8 x bytes / (vertices of the original mesh x frames), every byte counted."""
    return 8.0 * nbytes / (vertices * frames)


@dataclass(frozen=True)
class GofEntry:
    offset: int  # from the start of the file
    length: int
    frames: int
    breakpoints: tuple[tuple[int, float], ...] = field(default=())  # (bytes, MSE per sample)


def index_size(gof_breakpoints: list[int], side: int = 0, basis: int = 0) -> int:
    """Bytes of header + index for GOFs with these numbers of breakpoints, ``side`` bytes of
    side information and ``basis`` bytes of KLT bases."""
    entries = sum(GOF_ENTRY.size + n * BREAKPOINT.size for n in gof_breakpoints)
    return HEADER.size + entries + (SIDE_LENGTH.size + side if side else 0) + basis + CRC.size


def origin_size(h: ClipHeader) -> int:
    return ORIGIN.size if any(h.origin) else 0


def header_size(h: ClipHeader, gof_breakpoints: list[int]) -> int:
    """Bytes of ``h``'s header + index, every block included, for GOFs with these numbers of
    breakpoints."""
    head = index_size(gof_breakpoints, len(h.side), len(h.temporal_basis))
    return head + source_size(h) + origin_size(h) + len(h.temporal_weights)


def _check(cond: bool, message: str) -> None:
    if not cond:
        raise FormatError(message)


def validate_header(h: ClipHeader, with_basis: bool = True) -> None:
    _check(1 <= h.version <= VERSION, f"version {h.version} not in 1..{VERSION}")
    _check(1 <= h.frames <= MAX_FRAMES, f"frames {h.frames} not in 1..{MAX_FRAMES}")
    _check(1 <= h.height <= MAX_GRID and 1 <= h.width <= MAX_GRID, f"grid {h.height}x{h.width} not in 1..{MAX_GRID}")
    _check(1 <= h.gof_size <= MAX_GOF, f"GOF size {h.gof_size} not in 1..{MAX_GOF}")
    _check(0 <= h.vertices <= MAX_VERTICES, f"vertex count {h.vertices} not in 0..{MAX_VERTICES}")
    _check(3 * h.gof_size * h.height * h.width <= MAX_GOF_SAMPLES, "GOF size x grid exceeds the format's limit")
    _check(h.spatial_levels <= MAX_LEVELS and h.temporal_levels <= MAX_LEVELS, "too many wavelet levels")
    _check(MIN_STEP <= h.step <= MAX_STEP, f"quantization step {h.step} not in [{MIN_STEP}, {MAX_STEP}]")
    box = (*h.bbox_min, *h.bbox_max)
    _check(all(math.isfinite(v) for v in box), "bounding box is not finite")
    _check(all(a <= b for a, b in zip(h.bbox_min, h.bbox_max)), "bounding box min exceeds max")
    _check(all(math.isfinite(v) and abs(v) <= MAX_COORDINATE for v in h.origin), f"origin {h.origin} out of range")
    _check(math.isfinite(h.frame_rate) and 0 < h.frame_rate <= 1000, f"frame rate {h.frame_rate} out of range")
    _check(len(h.side) <= MAX_SIDE, f"{len(h.side)} bytes of side information (at most {MAX_SIDE})")
    _check(h.temporal_filter in TEMPORAL_CODES, f"temporal filter {h.temporal_filter!r} is not one of {TEMPORAL_CODES}")
    if with_basis:
        _check_basis(h)
    if h.connectivity:
        _check(h.version >= SOURCE_SINCE, f"a version {h.version} connectivity block (its faces are coded as this "
               f"reader no longer reads them): re-encode the clip")  # fmt: skip
        _check(len(h.connectivity) <= MAX_SOURCE, f"{len(h.connectivity)} bytes of connectivity (at most {MAX_SOURCE})")
        _check(len(h.heads) == h.gof_count, f"{len(h.heads)} refinement heads for {h.gof_count} GOFs")
        _check(
            h.refine_step == 0 or MIN_STEP <= h.refine_step <= MAX_STEP, f"refinement step {h.refine_step} out of range"
        )
        _check(h.vertices >= 3, "a connectivity block needs the source's vertex count")


def _basis_size(h: ClipHeader) -> int:
    return 2 * sum(n * n for n in h.basis_lengths) if h.temporal_filter == "klt" else 0


def _check_basis(h: ClipHeader) -> None:
    want = _basis_size(h)
    _check(len(h.temporal_basis) == want, f"{len(h.temporal_basis)} bytes of KLT basis, expected {want}")
    _check(bool(np.all(np.isfinite(np.frombuffer(h.temporal_basis, "<f2")))), "KLT basis is not finite")
    if h.temporal_weights:
        want = _weights_size(h)
        _check(h.temporal_filter == "klt", "component weights without the KLT along time")
        _check(
            len(h.temporal_weights) == want, f"{len(h.temporal_weights)} bytes of component weights, expected {want}"
        )
        w = np.frombuffer(h.temporal_weights, "<f2").astype(np.float64)
        lo, hi = WEIGHT_RANGE
        _check(bool(np.all(np.isfinite(w) & (w >= lo) & (w <= hi))), f"a component weight is not in [{lo}, {hi}]")


def _weights_size(h: ClipHeader) -> int:
    return 2 * sum(h.basis_lengths)


def pack(header: ClipHeader, payloads: list[bytes], breakpoints: list[list[tuple[int, float]]]) -> bytes:
    """The whole file: header, index and payloads."""
    return pack_index(header, [len(p) for p in payloads], breakpoints) + b"".join(payloads)


def pack_index(header: ClipHeader, lengths: list[int], breakpoints: list[list[tuple[int, float]]]) -> bytes:
    """The file's header and index (with its CRC), for payloads of ``lengths`` bytes that follow it."""
    validate_header(header)
    _check(len(lengths) == header.gof_count == len(breakpoints), "one payload and breakpoint list per GOF")
    head = header_size(header, [len(b) for b in breakpoints])
    flags = (HAS_SIDE if header.side else 0) | TEMPORAL_CODES[header.temporal_filter] << TEMPORAL_SHIFT
    flags |= (HAS_SOURCE if header.connectivity else 0) | (HAS_ORIGIN if any(header.origin) else 0)
    flags |= HAS_WEIGHTS if header.temporal_weights else 0
    fixed = HEADER.pack(
        MAGIC, header.version, HEADER.size, header.frames, header.vertices, header.height, header.width,
        header.gof_size, header.spatial_levels, header.temporal_levels, flags, header.gof_count, header.step,
        *header.bbox_min, *header.bbox_max, header.frame_rate, head,
    )  # fmt: skip
    parts, offset = [fixed], head
    for k, (length, points) in enumerate(zip(lengths, breakpoints)):
        _check(len(points) <= MAX_BREAKPOINTS, "too many breakpoints")
        parts.append(GOF_ENTRY.pack(offset, length, header.gof_frames(k), len(points)))
        parts.extend(BREAKPOINT.pack(b, e) for b, e in points)
        offset += length
        if header.connectivity:
            _check(header.heads[k] <= length, f"GOF {k}'s geometry video is longer than its payload")
    if header.side:
        parts += [SIDE_LENGTH.pack(len(header.side)), header.side]
    if header.connectivity:
        parts.append(SOURCE_FIXED.pack(len(header.connectivity), header.refine_step))
        parts += [HEAD.pack(n) for n in header.heads] + [header.connectivity]
    parts += [header.temporal_basis, header.temporal_weights]
    if any(header.origin):
        parts.append(ORIGIN.pack(*header.origin))
    index = b"".join(parts)
    return index + CRC.pack(zlib.crc32(index))


def source_size(h: ClipHeader) -> int:
    return SOURCE_FIXED.size + HEAD.size * h.gof_count + len(h.connectivity) if h.connectivity else 0


def header_length(prefix: bytes) -> int | None:
    """Total bytes of header + index, from the file's first ``HEADER.size`` bytes (None if
    ``prefix`` is shorter): a client's first request can then fetch exactly that much."""
    if len(prefix) < HEADER.size:
        return None
    fields = HEADER.unpack_from(prefix)
    _check(fields[0] == MAGIC, "not a .gvs file (bad magic)")
    _check(1 <= fields[1] <= VERSION, f"unsupported version {fields[1]} (this reader knows 1 .. {VERSION})")
    _check(fields[2] == HEADER.size, f"header size {fields[2]} is not {HEADER.size}")
    length, gofs = fields[-1], fields[11]
    _check(1 <= gofs <= MAX_FRAMES, f"GOF count {gofs} out of range")
    side = SIDE_LENGTH.size + MAX_SIDE if fields[10] & HAS_SIDE else 0
    side += MAX_BASIS if fields[10] & TEMPORAL_MASK else 0
    side += SOURCE_FIXED.size + HEAD.size * gofs + MAX_SOURCE if fields[10] & HAS_SOURCE else 0
    side += ORIGIN.size if fields[10] & HAS_ORIGIN else 0
    side += MAX_WEIGHTS if fields[10] & HAS_WEIGHTS else 0
    lo, hi = HEADER.size + gofs * GOF_ENTRY.size + CRC.size, HEADER.size + gofs * MAX_INDEX + side + CRC.size
    _check(lo <= length <= hi, f"index length {length} impossible for {gofs} GOFs")
    return length


def connectivity_span(prefix: bytes) -> tuple[int, int, int]:
    """``(offset, length, needed)``: where the connectivity block lies in the file (length 0:
    there is none), read from a prefix of it. ``needed`` > ``len(prefix)``: the prefix ends
    before that is known; ask again with at least ``needed`` bytes. A client can then fetch
    the index without the block (:func:`parse` with ``without_connectivity``) and the block
    later. Only the walk to the block is checked here; :func:`parse` checks the rest."""
    length = header_length(prefix)
    if length is None:
        return 0, 0, HEADER.size
    f = HEADER.unpack_from(prefix)
    if not f[10] & HAS_SOURCE:
        return 0, 0, 0
    pos = HEADER.size
    for _ in range(f[11]):  # the GOF entries, each with its breakpoints
        if len(prefix) < pos + GOF_ENTRY.size:
            return 0, 0, pos + GOF_ENTRY.size
        pos += GOF_ENTRY.size + GOF_ENTRY.unpack_from(prefix, pos)[3] * BREAKPOINT.size
    if f[10] & HAS_SIDE:
        if len(prefix) < pos + SIDE_LENGTH.size:
            return 0, 0, pos + SIDE_LENGTH.size
        pos += SIDE_LENGTH.size + SIDE_LENGTH.unpack_from(prefix, pos)[0]
    block = pos + SOURCE_FIXED.size + HEAD.size * f[11]
    if len(prefix) < block:
        return 0, 0, block
    n = SOURCE_FIXED.unpack_from(prefix, pos)[0]
    _check(0 < n <= MAX_SOURCE and block + n <= length - CRC.size, f"connectivity block of {n} bytes does not fit")
    return block, n, 0


def parse(
    prefix: bytes, file_size: int | None = None, partial: bool = False, unpack_source: bool = True,
    without_connectivity: bool = False,
) -> tuple[ClipHeader, list[GofEntry]]:  # fmt: skip
    """Header and index from the start of a file (at least :func:`header_length` bytes).

    ``file_size``, when known, bounds every GOF's extent (``partial``: a file cut short may
    end inside them). ``unpack_source`` False leaves the connectivity block to be unpacked and
    checked on first use (``ClipHeader.source``). ``without_connectivity``: the block's bytes
    are not there (any bytes stand in for them, see :func:`connectivity_span`): the header
    has no connectivity, its refinement heads and step only, and the CRC, which covers the
    block, is left to a parse with the block in place.
    """
    length = header_length(prefix)
    if length is None or len(prefix) < length:
        raise FormatError("file too short for its header and index")
    f = HEADER.unpack_from(prefix)
    stored = CRC.unpack_from(prefix, length - CRC.size)[0]
    if not without_connectivity:
        _check(zlib.crc32(prefix[: length - CRC.size]) == stored, "header or index corrupt (CRC mismatch)")
    code = (f[10] & TEMPORAL_MASK) >> TEMPORAL_SHIFT
    _check(
        f[10] & ~(HAS_SIDE | TEMPORAL_MASK | HAS_SOURCE | HAS_ORIGIN | HAS_WEIGHTS) == 0
        and code in TEMPORAL_CODES.values(),
        f"reserved flags {f[10]:#x}",
    )
    header = ClipHeader(
        frames=f[3], vertices=f[4], height=f[5], width=f[6], gof_size=f[7], spatial_levels=f[8],
        temporal_levels=f[9], step=f[12], bbox_min=tuple(f[13:16]), bbox_max=tuple(f[16:19]), frame_rate=f[19],
        temporal_filter=next(name for name, c in TEMPORAL_CODES.items() if c == code), version=f[1],
    )  # fmt: skip
    validate_header(header, with_basis=False)
    _check(f[11] == header.gof_count, f"GOF count {f[11]} but {header.frames} frames make {header.gof_count}")
    basis = _basis_size(header)
    gofs, pos, expect = [], HEADER.size, length
    for k in range(header.gof_count):
        _check(pos + GOF_ENTRY.size <= length - CRC.size, f"index ends inside GOF {k}'s entry")
        offset, size, frames, count = GOF_ENTRY.unpack_from(prefix, pos)
        pos += GOF_ENTRY.size
        _check(offset == expect, f"GOF {k} starts at {offset}, expected {expect}")
        _check(frames == header.gof_frames(k), f"GOF {k} has {frames} frames, expected {header.gof_frames(k)}")
        _check(count <= MAX_BREAKPOINTS, f"GOF {k} has {count} breakpoints (at most {MAX_BREAKPOINTS})")
        _check(pos + count * BREAKPOINT.size <= length - CRC.size, f"index ends inside GOF {k}'s breakpoints")
        points = tuple(BREAKPOINT.unpack_from(prefix, pos + i * BREAKPOINT.size) for i in range(count))
        pos += count * BREAKPOINT.size
        _check(all(0 < b <= size for b, _ in points), f"GOF {k} has a breakpoint outside its {size} bytes")
        _check(all(a[0] <= b[0] for a, b in zip(points, points[1:])), f"GOF {k}'s breakpoints are not in order")
        _check(all(math.isfinite(e) and e >= 0 for _, e in points), f"GOF {k} has a negative or NaN error")
        gofs.append(GofEntry(offset, size, frames, points))
        expect = offset + size
    side = b""
    if f[10] & HAS_SIDE:
        _check(pos + SIDE_LENGTH.size <= length - CRC.size, "index ends inside the side-information length")
        n = SIDE_LENGTH.unpack_from(prefix, pos)[0]
        pos += SIDE_LENGTH.size
        _check(0 < n <= MAX_SIDE and pos + n <= length - CRC.size, f"side information of {n} bytes does not fit")
        side, pos = bytes(prefix[pos : pos + n]), pos + n
        header = dataclasses.replace(header, side=side)
    if f[10] & HAS_SOURCE:
        end = length - CRC.size
        _check(pos + SOURCE_FIXED.size + HEAD.size * len(gofs) <= end, "index ends inside the source block")
        n, refine_step = SOURCE_FIXED.unpack_from(prefix, pos)
        pos += SOURCE_FIXED.size
        heads = struct.unpack_from(f"<{len(gofs)}I", prefix, pos)
        pos += HEAD.size * len(gofs)
        _check(0 < n <= MAX_SOURCE and pos + n <= end, f"connectivity block of {n} bytes does not fit")
        bad = [k for k, (a, g) in enumerate(zip(heads, gofs)) if a > g.length]
        _check(not bad, f"GOF {bad[0] if bad else 0}'s geometry video is longer than its payload")
        _check(math.isfinite(refine_step), "refinement step is not finite")
        block = b"" if without_connectivity else bytes(prefix[pos : pos + n])
        header = dataclasses.replace(header, connectivity=block, refine_step=refine_step, heads=tuple(heads))
        pos += n
        validate_header(header, with_basis=False)
    _check(pos + basis <= length - CRC.size, "index ends inside the KLT basis")
    header = dataclasses.replace(header, temporal_basis=bytes(prefix[pos : pos + basis]))
    pos += basis
    if f[10] & HAS_WEIGHTS:  # checked with the basis, below
        n = _weights_size(header)
        _check(pos + n <= length - CRC.size, "index ends inside the component weights")
        header = dataclasses.replace(header, temporal_weights=bytes(prefix[pos : pos + n]))
        pos += n
    _check_basis(header)
    if f[10] & HAS_ORIGIN:
        _check(pos + ORIGIN.size <= length - CRC.size, "index ends inside the origin")
        origin = ORIGIN.unpack_from(prefix, pos)
        pos += ORIGIN.size
        _check(any(origin), "an origin block holding (0, 0, 0)")
        header = dataclasses.replace(header, origin=origin)
        validate_header(header, with_basis=False)
    _check(pos == length - CRC.size, f"index has {length - CRC.size - pos} stray bytes")
    if header.connectivity and unpack_source:
        header.source  # noqa: B018 -- unpacked once here, so that a bad block is refused on reading
    if file_size is not None and not partial:
        _check(expect <= file_size, f"GOFs end at byte {expect}, past the end of the {file_size}-byte file")
    return header, gofs


class GvsFile:
    """A .gvs file on disk: the parsed header and index, and GOF payloads read on demand.

    A file cut short after its index (a partial download) opens: ``held[k]`` is how many of
    GOF ``k``'s bytes it holds, every prefix of them decodes, and ``missing()`` says what is
    not there."""

    def __init__(self, path, unpack_source: bool = True):
        """``unpack_source`` False: the connectivity block is unpacked on first use (``parse``)."""
        self.path = path
        with open(path, "rb") as fh:
            fh.seek(0, 2)
            self.size = fh.tell()
            fh.seek(0)
            first = fh.read(HEADER.size)
            length = header_length(first)
            if length is None or length > self.size:
                raise FormatError("file too short for its header and index")
            index = first + fh.read(length - len(first))
            self.header, self.gofs = parse(index, self.size, partial=True, unpack_source=unpack_source)
        self.index_bytes = length
        self.held = [max(0, min(g.length, self.size - g.offset)) for g in self.gofs]

    @property
    def complete(self) -> bool:
        return all(h == g.length for h, g in zip(self.held, self.gofs))

    def holding(self) -> int:
        """How many GOFs, from the first, hold at least one byte."""
        return next((k for k, h in enumerate(self.held) if h == 0), len(self.gofs))

    def missing(self) -> str:
        """What a file cut short lacks, in a sentence ("" when complete)."""
        if self.complete:
            return ""
        end = self.gofs[-1].offset + self.gofs[-1].length
        cut = next(k for k, (h, g) in enumerate(zip(self.held, self.gofs)) if h < g.length)
        what = f"GOF {cut} holds {self.held[cut]} of its {self.gofs[cut].length} bytes"
        rest = len(self.gofs) - cut - 1
        if rest:
            what += f", GOF {cut + 1} nothing" if rest == 1 else f", GOFs {cut + 1}..{len(self.gofs) - 1} nothing"
        return f"{self.path}: cut short at byte {self.size} of {end}: {what}"

    def payload(self, k: int, max_bytes: int | None = None) -> bytes:
        """The first ``max_bytes`` bytes (all by default) of GOF ``k``'s stream."""
        g = self.gofs[k]
        n = self.held[k] if max_bytes is None else max(0, min(self.held[k], int(max_bytes)))
        with open(self.path, "rb") as fh:
            fh.seek(g.offset)
            return fh.read(n)
