"""Mesh sequence -> geometry video: validate, cut, parametrize, sample (``convert``), and the
clip file (``.npz``) that carries the result to the encoder and the post-processing.

The clip file holds ``frames (T, N, N, 3) float32``, ``vertices`` (the source mesh's vertex
count, for bpv), ``partners (4 (N-1),) int64`` (each perimeter pixel's partner across the
cut, see ``sampling``), ``features (N, N) float32`` (Sect. 4.2.1's feature content), and
``stretch`` (the map's normalized L2 stretch, averaged over frames) and ``gof`` (the GOF
size asked for at conversion, 0 for the encoder's default).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import cut, metrics, sampling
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

    @property
    def size(self) -> int:
        return self.frames.shape[1]


def cut_frames(count: int, limit: int) -> np.ndarray:
    """The frames the cut and the stretch are averaged over: all, or ``limit`` evenly spaced."""
    return np.unique(np.linspace(0, count - 1, min(count, limit)).round().astype(int))


def auto_size(vertices: int) -> int:
    """The grid size for a mesh of ``vertices``: the smallest power of two N with N^2 >= 4 x
    vertices, 64..512. Measured with tests/bench/rd.py (RMS at equal bpv, 3 frames, the
    default codec: KLT along time, 6 spatial levels), 256^2 against 512^2 on horse-gallop
    (8431 vertices): 4.78e-3 vs 5.23e-3 at 0.25 bpv, 1.54e-3 vs 1.62e-3 at 1, equal at 2,
    7.2e-4 vs 6.5e-4 at 3 and 2.4e-4 vs 1.9e-4 at 16, where 256^2 nears its remeshing floor
    (2.07e-4 against 7.3e-5): BD-rate +1.5% overall, the same on samba (9971 vertices). The
    smaller grid wins at low rates and costs the player a quarter of the work (with the
    Haar and 4 levels of before, it won by 23-30% below 3 bpv)."""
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
    return GeometryVideo(frames, seq.vertices.shape[1], partners, features, res.stretch, info=info)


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
    return GeometryVideo(frames, vertices, partners, features, stretch, gof)
