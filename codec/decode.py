"""A .gvs file decoded: the bytes a rate allows of each GOF, post-processed, as frames with
their faces. The one loop every caller shares (the command line, ``eval``, the demo, the
benchmarks); a player that streams uses ``ClipDecoder`` through its own pipeline instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from geovideo.codec import mesh, post
from geovideo.codec.clip import ClipDecoder, prefix_for_bpv, refinement_gain
from geovideo.codec.container import GvsFile
from geovideo.codec.post import Processor
from geovideo.codec.source import refine
from geovideo.codec.transform import Transform


@dataclass
class Decoded:
    """Frames of a clip, from frame ``first``: ``positions (T, V, 3)`` at the source vertices
    (``source``), else ``(T, N, N, 3)`` geometry images; ``nbytes``: the payload bytes
    decoded, and for a whole file (``decode_file``) its header and index too: every byte
    its bpv counts."""

    positions: np.ndarray
    source_faces: np.ndarray | None  # the source mesh's, shared by every frame
    gof_faces: list[np.ndarray | None]  # the grid's: per GOF its triangulation (None: each frame's quads split)
    labels: np.ndarray | None  # a multi-chart grid's pixel tiles (``ClipHeader.chart_labels``)
    gof_size: int
    first: int = 0
    nbytes: int = 0
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the file's: what ``positions`` are measured from

    def absolute(self, t: int | slice = slice(None)) -> np.ndarray:
        """``positions[t]`` in the source's own coordinates (``from_origin``)."""
        return from_origin(self.positions[t], self.origin)

    @property
    def source(self) -> bool:
        return self.source_faces is not None

    def faces(self, t: int) -> np.ndarray:
        """``(F, 3) int64`` triangles of frame ``t`` (relative to ``first``): the source's, or
        its grid's, within tiles (``post.frame_faces``)."""
        if self.source_faces is not None:
            return self.source_faces
        tri = self.gof_faces[t // self.gof_size]  # ``first`` is always a GOF's first frame
        return post.frame_faces(self.positions[t], tri, self.labels)


def cuts(f: GvsFile, bpv: float | None = None, fraction: float = 1.0) -> list[int]:
    """Payload bytes to decode of each GOF: what ``bpv`` allows, header and index counted
    (``clip.prefix_for_bpv``), else ``fraction`` of each; never more than the file holds."""
    if bpv is not None:
        want = prefix_for_bpv(f.header, f.gofs, bpv, f.index_bytes)
    else:
        want = [int(g.length * fraction) for g in f.gofs]
    return [min(c, held) for c, held in zip(want, f.held)]


def from_origin(coordinates: np.ndarray, origin) -> np.ndarray:
    """``coordinates`` of a file measured from its ``origin`` (``ClipHeader.origin``) in the
    source's own: float64 with the origin added, where there is one; else as they are."""
    return np.asarray(coordinates, np.float64) + origin if any(origin) else coordinates


def gof(
    dec: ClipDecoder, f: GvsFile, k: int, nbytes: int, processor: Processor | None = None, source: bool = False
) -> Decoded:
    """GOF ``k`` of ``f`` decoded from its first ``nbytes`` payload bytes and post-processed
    by ``processor``: at the source vertices (``source``; the file must carry the source
    mesh) or as geometry images."""
    h = dec.header
    if source and not h.connectivity:
        raise ValueError(f"{f.path} carries no source mesh: decode it as the grid")
    data = f.payload(k, nbytes)
    if source:
        positions, _, _ = dec.decode_source(k, data, processor)
        return Decoded(positions, h.source.faces, [], None, h.gof_size, k * h.gof_size, len(data), h.origin)
    frames, _ = dec.decode_gof(k, data, processor)
    tri = processor.faces(frames) if processor is not None else None
    return Decoded(frames, None, [tri], h.chart_labels, h.gof_size, k * h.gof_size, len(data), h.origin)


def decode_file(
    f: GvsFile,
    gof_bytes: list[int],
    source: bool = False,
    processor: Processor | None = None,
    transform: Transform | None = None,
) -> Decoded:
    """Every GOF ``f`` holds bytes of, each from its first ``gof_bytes[k]`` bytes (``cuts``),
    one after another (see ``gof``)."""
    h = f.header
    dec = ClipDecoder(h, transform)
    shape = (h.vertices, 3) if source else (h.height, h.width, 3)
    held = gof_bytes[: f.holding()]
    positions = np.empty((sum(h.gof_frames(k) for k in range(len(held))), *shape), np.float32)
    faces, nbytes = [], f.index_bytes
    for k, n in enumerate(held):
        part = gof(dec, f, k, n, processor, source)
        positions[k * h.gof_size : k * h.gof_size + len(part.positions)] = part.positions
        faces += part.gof_faces
        nbytes += part.nbytes
    return Decoded(positions, h.source.faces if source else None, faces, h.chart_labels, h.gof_size, 0, nbytes,
                   h.origin)  # fmt: skip


FORMATS = ("obj", "ply", "pc2", "usd", "npz")


def output_format(path: str) -> str:
    """The format a decoded clip is written in when the name ``path`` alone decides it."""
    suffix = Path(path).suffix.lower()
    if suffix in (".npz", ".pc2"):
        return suffix[1:]
    return "usd" if suffix in (".usd", ".usda", ".usdc") else "obj"


def check_output(output: str | Path, fmt: str, source: bool) -> None:
    """``ValueError`` unless frames of the source mesh (``source``) or of the grid can be
    written to ``output`` as ``fmt``; for checking before a long decode."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r} (choose from {', '.join(FORMATS)})")
    if fmt in ("pc2", "usd") and not source:
        raise ValueError(f"{fmt} needs the source mesh (a point cache of the grid is not a mesh)")
    if fmt == "usd" and Path(output).suffix.lower() not in (".usd", ".usda", ".usdc"):
        raise ValueError("usd writes one file: name it OUT.usd, OUT.usda or OUT.usdc")


def save(d: Decoded, output: str | Path, fmt: str, header) -> None:
    """Write ``d`` as ``fmt``: one OBJ (the source's texture coordinates included) or PLY per
    frame in the folder ``output``; a PC2 point cache or a USD file of the source mesh's
    frames; or an npz ('positions' and 'faces' of the source mesh, else the grid's 'frames'
    and the source's 'vertices' count). ``ValueError`` when the format cannot hold ``d``.
    Coordinates are the source's own (``Decoded.absolute``): a USD mesh keeps the file's
    origin as its translation, OBJ writes the digits the file's precision needs
    (``obj_digits``), PLY and npz are in double precision where the file has an origin; a
    PC2 holds float32, which rounds coordinates far from 0."""
    check_output(output, fmt, d.source)
    conn = header.source if d.source else None  # check_output: pc2 and usd have it
    faces, corners = conn.as_given() if conn is not None else (None, None)  # as the source winds them
    if fmt == "pc2":
        mesh.write_pc2(output, d.absolute(), 0.0, 1.0)
    elif fmt == "usd":
        from geovideo.codec.mesh import usd

        assert conn is not None and faces is not None
        usd.write_usd(output, d.positions, faces, header.frame_rate, conn.texcoords, corners, d.origin)
    elif fmt == "npz" and faces is not None:
        np.savez(output, positions=d.absolute(), faces=faces)
    elif fmt == "npz":
        np.savez(output, frames=d.absolute(), vertices=np.int64(header.vertices))
    else:
        folder = Path(output)
        folder.mkdir(parents=True, exist_ok=True)
        digits = obj_digits(header)
        for t in range(len(d.positions)):
            path, xyz = folder / f"frame_{t + 1:04d}.{fmt}", d.absolute(t).reshape(-1, 3)
            if fmt == "obj" and conn is not None and faces is not None:
                mesh.write_obj(path, xyz, faces, conn.texcoords, corners, digits)
            elif fmt == "obj":
                mesh.write_obj(path, xyz, d.faces(t), digits=digits)
            else:
                mesh.write_ply(path, xyz, d.faces(t) if faces is None else faces, double=any(d.origin))


def obj_digits(header) -> int:
    """Significant digits for an OBJ of the file's frames: 7, or as many as keep rounding
    within a tenth of what the full stream leaves (the refinement's tolerance, else the
    coefficient step), at the clip's farthest coordinate, origin included (at most 17)."""
    if header.refine_step:
        finest = refine.tolerance(header.refine_step, refinement_gain(header))
    else:
        finest = header.step
    return max(7, min(17, math.ceil(math.log10(max(header.reach, 1e-300) / (finest / 10))) + 1))
