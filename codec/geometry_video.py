"""Mesh sequence -> geometry video: validate, cut, parametrize, sample (``convert``), and the
clip file (``.npz``) that carries the result to the encoder and the post-processing.

The clip file holds ``frames (T, N, N, 3) float32``, ``vertices`` (the source mesh's vertex
count, for bpv), ``partners (4 (N-1),) int64`` (each perimeter pixel's partner across the
cut, see ``sampling``), ``features (N, N) float32`` (Sect. 4.2.1's feature content), and
``stretch`` (the map's normalized L2 stretch, averaged over frames) and ``gof`` (the GOF
size asked for at conversion, 0 for the encoder's default). It also carries the source mesh
for the connectivity block and the refinement (``source_mesh``): ``faces (F, 3) int64``,
``uv (V, 2)`` each source vertex's place in the square on a grid of ``uv_bits`` bits,
``positions (T, V, 3) float32`` the source frames, and ``texcoords (K, 2)`` with
``corner_texcoords (F, 3)`` where the source has ``vt``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import cut, metrics, sampling, source_mesh
from .errors import MeshError
from .mesh import Sequence, validate


@dataclass
class GeometryVideo:
    frames: np.ndarray  # (T, N, N, 3) float32
    vertices: int = 0  # of the source mesh; 0 = unknown
    partners: np.ndarray | None = None  # (4 (N-1),) int64
    features: np.ndarray | None = None  # (N, N) float32
    stretch: float = float("nan")
    gof: int = 0  # frames per GOF the encoder should use; 0 = its default
    info: dict = field(default_factory=dict)  # what convert measured: times, cut, stretch history
    connectivity: source_mesh.Connectivity | None = None  # the source mesh's faces, uv, vt
    positions: np.ndarray | None = None  # (T, V, 3) float32: the source frames

    @property
    def size(self) -> int:
        return self.frames.shape[1]


def cut_frames(count: int, limit: int) -> np.ndarray:
    """The frames the cut and the stretch are averaged over: all, or ``limit`` evenly spaced."""
    return np.unique(np.linspace(0, count - 1, min(count, limit)).round().astype(int))


def auto_size(vertices: int) -> int:
    """The grid size for a mesh of ``vertices``: the smallest power of two N with N^2 >= 4 x
    vertices, 64..512, so that the grid follows the mesh. Against the next size up it wins at
    low rates, loses near its own (higher) remeshing floor, which the source mesh's refinement
    goes past anyway, and costs the player a quarter of the work (tests/bench/rd.py,
    ``--methods ours-256,ours`` and ``source-N``)."""
    n = 64
    while n < 512 and n * n < 4 * vertices:
        n *= 2
    return n


def convert(
    seq: Sequence,
    size: int = 512,
    cut_rounds: int = 8,
    stretch_frames: int = 16,
    progress: Callable[[str], None] | None = None,
) -> GeometryVideo:
    """The geometry video of ``seq`` on a ``size`` x ``size`` grid.

    Cut and parametrization use ``stretch_frames`` evenly spaced frames (all frames of a
    shorter clip); sampling uses every frame.
    """
    if not 8 <= size <= 4096:
        raise ValueError(f"grid size {size} is outside 8..4096")
    say = progress or (lambda msg: None)
    times = {}
    t0 = time.perf_counter()
    topo = validate(seq)
    times["validate"] = time.perf_counter() - t0
    say(f"validated: {seq.frames} frames, {seq.vertices.shape[1]} vertices, {len(seq.faces)} faces, "
        f"{len(topo.loops)} boundary loops")  # fmt: skip
    sub = seq.vertices[cut_frames(seq.frames, stretch_frames)]
    t0 = time.perf_counter()
    curvature = cut.curvature_of(sub, seq.faces, topo)  # the signal weights and the feature map both use it
    res = cut.global_cut(sub, seq.faces, topo, rounds=cut_rounds, curvature=curvature, progress=say)
    times["cut and parametrize"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    smp = sampling.sampler(res.disk, res.uv, size)
    frames = smp.sample(seq.vertices)
    partners = sampling.partners(res.disk, res.uv, size)
    features = sampling.pixel_features(smp, sub[0], seq.faces, curvature)
    times["sample"] = time.perf_counter() - t0
    say(f"sampled {seq.frames} frames on {size}x{size}: stretch {res.stretch:.4f}, "
        f"{int(res.cut.sum())} cut edges, {len(res.disk.boundary)} boundary vertices")  # fmt: skip
    info = {"times": times, "cut_edges": int(res.cut.sum()), "cut_rounds": res.rounds}
    bits = source_mesh.uv_bits_for(size)
    uv = source_mesh.quantize_uv(source_mesh.source_uv(res.disk.lift, res.uv, seq.vertices.shape[1]), bits)
    conn = source_mesh.Connectivity(seq.faces, uv, bits, seq.texcoords, seq.corner_texcoords)
    return GeometryVideo(frames, seq.vertices.shape[1], partners, features, res.stretch, info=info,
                         connectivity=conn, positions=seq.vertices.astype(np.float32))  # fmt: skip


def remeshing_error(
    seq: Sequence, frames: np.ndarray, which: np.ndarray | None = None, samples: int = metrics.DEFAULT_SAMPLES
) -> list[metrics.FrameError]:
    """RMS between the original frames ``which`` (all by default) and geometry images ``frames``."""
    which = np.arange(seq.frames) if which is None else which
    out = []
    for t in which:
        ref = metrics.OriginalFrame(seq.vertices[t], seq.faces, samples)
        out.append(ref.compare_grid(frames[t]))
    return out


# ---------------------------------------------------------------- the clip file


def save(path: str | Path, gv: GeometryVideo) -> None:
    extra = {}
    if gv.partners is not None:
        extra["partners"] = gv.partners
    if gv.features is not None:
        extra["features"] = gv.features
    if gv.connectivity is not None:
        c = gv.connectivity
        extra.update(faces=c.faces, uv=c.uv, uv_bits=np.int64(c.uv_bits), positions=gv.positions)
        if c.texcoords is not None:
            extra.update(texcoords=c.texcoords, corner_texcoords=c.corner_texcoords)
    with open(path, "wb") as f:
        np.savez(f, frames=gv.frames, vertices=np.int64(gv.vertices), stretch=np.float64(gv.stretch),
                 gof=np.int64(gv.gof), **extra)  # fmt: skip


def load(path: str | Path) -> GeometryVideo:
    """A clip file, checked: ``MeshError`` naming what is missing or malformed."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if "frames" not in z:
                raise MeshError(f"{path}: no 'frames' array")
            frames = np.asarray(z["frames"], dtype=np.float32)
            vertices = int(z["vertices"]) if "vertices" in z else 0
            partners = np.asarray(z["partners"], dtype=np.int64) if "partners" in z else None
            features = np.asarray(z["features"], dtype=np.float32) if "features" in z else None
            stretch = float(z["stretch"]) if "stretch" in z else float("nan")
            gof = int(z["gof"]) if "gof" in z else 0
            source = {k: np.asarray(z[k]) for k in SOURCE_KEYS if k in z}
    except MeshError:
        raise
    except (OSError, ValueError, EOFError) as e:
        raise MeshError(f"cannot read {path}: {e}") from None
    if frames.ndim != 4 or frames.shape[-1] != 3 or 0 in frames.shape:
        raise MeshError(f"{path}: 'frames' must be (T, H, W, 3), got {frames.shape}")
    N = frames.shape[1]
    if partners is not None and (
        partners.shape != (4 * (N - 1),) or partners.min() < -1 or partners.max() >= 4 * (N - 1)
    ):
        raise MeshError(f"{path}: 'partners' must be 4 (N-1) perimeter indices or -1")
    if features is not None and features.shape != frames.shape[1:3]:
        raise MeshError(f"{path}: 'features' must be {frames.shape[1:3]}, got {features.shape}")
    if not 0 <= gof <= 64:
        raise MeshError(f"{path}: 'gof' must be 0..64, got {gof}")
    conn, positions = _source(path, source, frames.shape[0], vertices) if source else (None, None)
    return GeometryVideo(frames, vertices, partners, features, stretch, gof, connectivity=conn, positions=positions)


SOURCE_KEYS = ("faces", "uv", "uv_bits", "positions", "texcoords", "corner_texcoords")


def _source(path, z: dict, frames: int, vertices: int):
    """The clip file's source mesh, checked; ``MeshError`` naming the array that is wrong."""
    missing = [k for k in SOURCE_KEYS[:4] if k not in z]
    if missing:
        raise MeshError(f"{path}: has a source mesh but no {missing[0]!r}")
    faces, uv, positions = z["faces"].astype(np.int64), z["uv"].astype(np.float64), z["positions"]
    if uv.shape != (vertices, 2) or not np.all((uv >= 0) & (uv <= 1)):
        raise MeshError(f"{path}: 'uv' must be ({vertices}, 2) in [0, 1]")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0 or faces.min() < 0 or faces.max() >= vertices:
        raise MeshError(f"{path}: 'faces' must be (F, 3) indices into {vertices} vertices")
    if positions.shape != (frames, vertices, 3) or not np.all(np.isfinite(positions)):
        raise MeshError(f"{path}: 'positions' must be ({frames}, {vertices}, 3) and finite")
    bits = int(z["uv_bits"])
    if not 8 <= bits <= 24:
        raise MeshError(f"{path}: 'uv_bits' must be 8..24")
    tc = ct = None
    if "texcoords" in z or "corner_texcoords" in z:
        tc, ct = z.get("texcoords"), z.get("corner_texcoords")
        if tc is None or ct is None or tc.ndim != 2 or tc.shape[1] != 2 or ct.shape != faces.shape:
            raise MeshError(f"{path}: 'texcoords' (K, 2) and 'corner_texcoords' (F, 3) go together")
        if len(tc) == 0 or ct.min() < 0 or ct.max() >= len(tc):
            raise MeshError(f"{path}: 'corner_texcoords' refer outside 'texcoords'")
        tc, ct = tc.astype(np.float32), ct.astype(np.int64)
    conn = source_mesh.Connectivity(faces, source_mesh.quantize_uv(uv, bits), bits, tc, ct)
    return conn, positions.astype(np.float32)
