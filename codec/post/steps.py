"""The steps a decoder applies to decoded geometry videos (paper, Sect. 4): ``stitch``
(Sect. 4.1, ``stitch.py``), ``smooth`` (Sect. 4.2, ``smooth.py``) and ``triangulate``
(Sect. 4.3, ``triangulate.py``). A ``PostProcessor`` runs stitching and smoothing on OpenCL
(``post_cl``) or numpy, from the file's side information (``side.py``), and gives the index
buffer of each GOF.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from geovideo.codec import mesh
from geovideo.codec.post import smooth, stitch
from geovideo.codec.post.side import SideInfo, unpack_side
from geovideo.codec.remesh import charts

STEPS = ("stitch", "smooth", "triangulate")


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


def default_steps(mesh: str) -> tuple[str, ...]:
    """The steps decode, eval and play apply unless asked otherwise (play leaves smoothing out
    where no device can smooth in time): stitch and smooth for the grid (the paper's);
    stitching alone for the source mesh, where smoothing helps some clips and not others."""
    return ("stitch",) if mesh == "source" else ("stitch", "smooth")


class Processor(Protocol):
    """What a decoder asks of post-processing (``PostProcessor`` is the one we have): frames in,
    frames out, on the host or where the inverse transform left them on the device."""

    cl: Any  # the OpenCL processor (``post_cl.PostCL``) whose queue ``enqueue`` runs on, or None

    def apply(self, frames: np.ndarray, k: int | None = None, nbytes: int | None = None) -> np.ndarray:
        """GOF ``k``'s ``frames (T, N, N, 3)``, decoded from ``nbytes`` bytes, post-processed."""
        ...

    def enqueue(self, buffer, frames: int, k: int | None = None, nbytes: int | None = None) -> None:
        """``apply`` on a device buffer ``(3, frames, N, N)`` in place, on ``cl``'s queue."""
        ...

    def faces(self, frames: np.ndarray) -> np.ndarray | None:
        """The index buffer of a GOF's post-processed frames, or None (each frame's quads split)."""
        ...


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
        blocks = side.feature_blocks
        self.mask = (
            smooth.smooth_mask(blocks, size, side.block) if "smooth" in self.active and blocks is not None else None
        )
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
        from geovideo.codec.post.triangulate import triangulate

        return triangulate(frames[len(frames) // 2])


def processor(header, steps: tuple[str, ...], transform=None) -> PostProcessor | None:
    """A ``PostProcessor`` for a clip's header (None when ``steps`` is empty), on the OpenCL
    queue of ``transform`` when it has one, else on numpy."""
    if not steps:
        return None
    return PostProcessor.for_header(header, steps, device(transform))


def device(transform):
    """A ``post_cl.PostCL`` on ``transform``'s OpenCL queue, or None when it has none."""
    if transform is None or transform.queue is None:
        return None
    from geovideo.codec.post.post_cl import PostCL

    return PostCL(transform.queue)


def frame_faces(frame: np.ndarray, faces: np.ndarray | None, labels: np.ndarray | None = None) -> np.ndarray:
    """``faces`` if given, else the shorter-diagonal split of ``frame``; of a multi-chart
    video's (``labels``: ``ClipHeader.chart_labels``), those within one tile."""
    faces = mesh.split_quads(frame) if faces is None else faces
    return faces if labels is None else charts.grid_faces(faces, labels)
