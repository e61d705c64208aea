"""Post-processing of decoded geometry videos (paper, Sect. 4): the side information in the
.gvs header, and the steps a decoder applies: ``stitch`` (Sect. 4.1, ``stitch.py``),
``smooth`` (Sect. 4.2, ``smooth.py``) and ``triangulate`` (Sect. 4.3, ``triangulate.py``).

The encoder makes the side information from the uncoded geometry video (``side_info``) and
stores it in the header (``pack_side``; FORMAT.md has the layout); a decoder reads it back
(``unpack_side``) and builds a ``PostProcessor``, which runs stitching and smoothing on
OpenCL (``post_cl``) or numpy, and gives the index buffer of each GOF.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from . import charts, mesh, smooth, stitch
from .errors import FormatError

STEPS = ("stitch", "smooth", "triangulate")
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
        return SideInfo(tile_maps=[stitch.build_map(frames[:, r : r + n, c : c + n]) for r, c, n in tiles])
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
        elif kind == TILE_MAPS:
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


def parse_steps(spec: str) -> tuple[str, ...]:
    """``"stitch,smooth"`` -> ("stitch", "smooth"); "" or "none" -> (); "all" -> every step."""
    spec = spec.strip().lower()
    if spec in ("", "none"):
        return ()
    if spec == "all":
        return STEPS
    steps = tuple(s.strip() for s in spec.split(",") if s.strip())
    bad = [s for s in steps if s not in STEPS]
    if bad:
        raise ValueError(f"unknown post-processing step {bad[0]!r} (choose from {', '.join(STEPS)}, all, none)")
    return tuple(s for s in STEPS if s in steps)


class PostProcessor:
    """The steps ``steps`` for one clip: ``apply`` to decoded frames, ``faces`` for their
    index buffer. A step whose side information the file lacks is skipped (``active`` says
    which run). ``cl`` is a ``post_cl.PostCL`` (OpenCL) or None for the numpy reference."""

    def __init__(self, size: int, side: SideInfo, steps: tuple[str, ...] = STEPS, cl=None, tiles=None):
        self.size, self.side, self.cl = size, side, cl
        self.active = tuple(
            s for s in steps
            if (s == "stitch" and (side.boundary_map is not None or side.tile_maps is not None))
            or (s == "smooth" and side.feature_blocks is not None)
            or s == "triangulate"
        )  # fmt: skip
        self.mask = smooth.smooth_mask(side.feature_blocks, size, side.block) if "smooth" in self.active else None
        self.boundary_map, self.per = side.boundary_map, None  # per: the pixels the map maps (None: the perimeter)
        if side.tile_maps is not None:  # every tile's map on the tiles' perimeters, one after another
            start = np.cumsum([0] + [len(m) for m in side.tile_maps[:-1]])
            self.boundary_map = np.concatenate([m + s for m, s in zip(side.tile_maps, start)])
            self.per = charts.perimeters(tiles)
        if "stitch" not in self.active:
            self.boundary_map = None

    @classmethod
    def for_header(cls, header, steps: tuple[str, ...] = STEPS, cl=None) -> PostProcessor:
        tiles = header.charts
        return cls(header.height, unpack_side(header.side, header.height, header.gof_count, tiles), steps, cl, tiles)

    def smooths(self, k: int | None, nbytes: int | None) -> bool:
        """Whether GOF ``k`` decoded from ``nbytes`` bytes is smoothed: below the limit the
        encoder measured for it (always when either is unknown)."""
        limits = self.side.smoothing_limits
        if self.mask is None:
            return False
        return limits is None or k is None or nbytes is None or not 0 <= k < len(limits) or nbytes < limits[k]

    def apply(self, frames: np.ndarray, k: int | None = None, nbytes: int | None = None) -> np.ndarray:
        """Stitched and smoothed copies of GOF ``k``'s ``frames (T, N, N, 3)``, decoded from
        ``nbytes`` bytes of its payload."""
        mask = self.mask if self.smooths(k, nbytes) else None
        if self.boundary_map is None and mask is None:
            return frames
        if self.cl is not None:
            return self.cl.apply(frames, self.boundary_map, mask, self.per)
        out = frames
        if self.boundary_map is not None:
            out = stitch.stitch(out, self.boundary_map, self.per)
        if mask is not None:
            out = smooth.smooth_gof(out, mask)
        return out

    def enqueue(self, buffer, frames: int, k: int | None = None, nbytes: int | None = None) -> None:
        """``apply`` on a device buffer ``(3, frames, N, N)`` in place (OpenCL only)."""
        mask = self.mask if self.smooths(k, nbytes) else None
        self.cl.enqueue(buffer, frames, self.size, self.boundary_map, mask, per=self.per)

    def faces(self, frames: np.ndarray) -> np.ndarray | None:
        """The index buffer of one GOF's (post-processed) ``frames (T, N, N, 3)``: the
        stretch-adaptive triangulation of its middle frame, shared by the GOF (see
        ``triangulate.py`` for the measurement behind sharing it); None when "triangulate"
        is not asked for (each frame then takes ``mesh.split_quads`` of itself)."""
        if "triangulate" not in self.active:
            return None
        from .triangulate import triangulate

        return triangulate(frames[len(frames) // 2])


def _normals(frames: np.ndarray) -> np.ndarray:
    """Unit normals ``(..., N, N, 3)`` of geometry images from their grid derivatives."""
    du, dv = np.gradient(frames.astype(np.float64), axis=(-3, -2))
    n = np.cross(du, dv)
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)


def smoothing_limits(header, side: SideInfo, uncoded, cuts, decoded, transform=None) -> list[int]:
    """Per GOF, the payload bytes from which smoothing stops paying (``ALWAYS`` if never),
    measured by the encoder: ``uncoded(k)`` gives GOF ``k``'s frames, ``cuts[k]`` the prefix
    lengths to try (its breakpoints), ``decoded(k, nbytes, processor)`` the GOF decoded
    from a prefix and post-processed.

    Beyond the paper, which smooths at every rate: at high rates smoothing raises the RMS
    (tests/bench/post.py shows it). The test is the error along the uncoded surface's
    normals (a stand-in for the surface distance that ignores sliding along the surface),
    stitched against stitched and smoothed, on three frames around the middle one (whose
    pairs the decoder uses for the whole GOF); smoothing is assumed to keep losing above the
    first prefix where it loses, so the prefixes are searched by bisection."""
    cl = _device(transform)
    size = header.height
    stitched = PostProcessor(size, side, ("stitch",), cl)
    smoothing = PostProcessor(size, side, ("smooth",), cl)
    limits = []
    for k, candidates in enumerate(cuts):
        ref = uncoded(k)
        T = len(ref)
        pick = sorted({max(0, T // 2 - 2), T // 2, min(T - 1, T // 2 + 2)})  # centred on frame T // 2
        ref, normals = ref[pick].astype(np.float64), _normals(ref[pick])

        def loses(nbytes: int, k=k, pick=pick, ref=ref, normals=normals) -> bool:
            x = decoded(k, nbytes, stitched)[pick]
            y = smoothing.apply(x)
            err = [np.mean(np.sum((z - ref) * normals, axis=-1) ** 2) for z in (x, y)]
            return err[1] > err[0]

        c = sorted(set(candidates))
        lo, hi = 0, len(c)  # the first candidate where smoothing loses lies in c[lo:hi], or nowhere
        while lo < hi:
            mid = (lo + hi) // 2
            if loses(c[mid]):
                hi = mid
            else:
                lo = mid + 1
        limits.append(c[lo] if lo < len(c) else ALWAYS)
    return limits


def processor(header, steps: tuple[str, ...], transform=None) -> PostProcessor | None:
    """A ``PostProcessor`` for a clip's header (None when ``steps`` is empty), on the OpenCL
    queue of ``transform`` when it has one, else on numpy."""
    if not steps:
        return None
    return PostProcessor.for_header(header, steps, _device(transform))


def _device(transform):
    """A ``post_cl.PostCL`` on ``transform``'s OpenCL queue, or None when it has none."""
    if getattr(transform, "queue", None) is None:
        return None
    from .post_cl import PostCL

    return PostCL(transform.queue)


def frame_faces(frame: np.ndarray, faces: np.ndarray | None, labels: np.ndarray | None = None) -> np.ndarray:
    """``faces`` if given, else the shorter-diagonal split of ``frame``; of a multi-chart
    video's (``labels``: ``ClipHeader.chart_labels``), those within one tile."""
    faces = mesh.split_quads(frame) if faces is None else faces
    return faces if labels is None else charts.grid_faces(faces, labels)
