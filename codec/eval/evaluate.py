"""Rate-distortion of a .gvs file against the mesh sequence it came from.

For each rate, every GOF is decoded from the prefix that rate allows (header and index
counted, as ``decode.cuts`` cuts it), post-processed when asked (``post``),
each frame's geometry image triangulated (on the shorter diagonal of each quad, or by the
stretch-adaptive triangulation when that step is asked for), and compared with the
original frame by
``metrics`` (forward, backward and mean RMS). One decode per GOF and rate; the original
frames' samples and distance structures are built once and shared by all rates. Frames are
compared on ``workers`` threads (the C distance queries run without the GIL) while the next
rate decodes, with BLAS on one thread: its own threads would spin on the cores the
comparisons use.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from geovideo.codec import clip, container, decode
from geovideo.codec.container import GvsFile
from geovideo.codec.errors import MeshError
from geovideo.codec.eval import metrics
from geovideo.codec.mesh import Sequence
from geovideo.codec.post import PostProcessor


@dataclass
class RatePoint:
    bpv: float | None  # what the prefixes really cost, header and index included; None for the floor
    bytes: int
    rms_f: float
    rms_b: float
    rms: float
    rms_diag: float  # rms as a fraction of the frames' mean bounding-box diagonal
    worst_rms: float  # of the worst frame

    def as_dict(self) -> dict:
        return asdict(self)


def check_match(seq: Sequence, gvs: GvsFile) -> None:
    h = gvs.header
    if h.frames != seq.frames:
        raise MeshError(f"the meshes have {seq.frames} frames, the stream {h.frames}")
    if h.vertices and h.vertices != seq.vertices.shape[1]:
        raise MeshError(f"the meshes have {seq.vertices.shape[1]} vertices, the stream was made from {h.vertices}")


@threadpool_limits.wrap(limits=1, user_api="blas")
def rate_distortion(
    seq: Sequence,
    gvs: GvsFile,
    rates: list[float],
    frames: np.ndarray | None = None,
    samples: int = metrics.DEFAULT_SAMPLES,
    transform=None,
    floor: np.ndarray | None = None,
    progress: Callable[[str], None] | None = None,
    post: PostProcessor | None = None,
    source: bool = False,
    workers: int | None = None,
) -> tuple[list[RatePoint], RatePoint | None]:
    """One ``RatePoint`` per rate in ``rates`` (bpv), over ``frames`` (all by default), and
    the remeshing floor when the uncompressed geometry video ``floor (T, N, N, 3)`` is given
    (never post-processed: it is the geometry video itself). ``source`` measures the source
    mesh a decoder returns (``ClipDecoder.decode_source``: the source faces, positions from
    the geometry video and its refinement) instead of the grid. ``workers`` threads compare
    frames (default: the cores this process may use); the figures do not depend on it."""
    check_match(seq, gvs)
    h = gvs.header
    which = np.arange(h.frames) if frames is None else np.asarray(frames)
    dec = clip.ClipDecoder(h, transform)
    cuts = [decode.cuts(gvs, r) for r in rates]
    errors: list[list[metrics.FrameError]] = [[] for _ in rates]
    floor_errors = []
    with _pool(workers) as pool:
        for k, g in enumerate(gvs.gofs):
            first = k * h.gof_size
            mine = [int(t) for t in which if first <= t < first + g.frames]
            if not mine:
                continue
            refs = _originals(pool, seq, mine, samples)
            for r, errs in enumerate(
                _gof_errors(pool, dec, gvs, k, [c[k] for c in cuts], refs, seq.faces, post, source)
            ):
                errors[r] += errs
            if floor is not None:
                done = [
                    pool.submit(refs[t].compare_grid, decode.from_origin(floor[t], h.origin), h.chart_labels)
                    for t in mine
                ]
                floor_errors += [f.result() for f in done]
            if progress:
                progress(f"GOF {k + 1}/{len(gvs.gofs)}: {len(mine)} frames at {len(rates)} rates")
    vertices = seq.vertices.shape[1]
    points = []
    for r, cut in enumerate(cuts):
        used = gvs.index_bytes + sum(cut)
        points.append(_point(errors[r], container.bits_per_vertex(used, vertices, h.frames), used))
    floor_point = _point(floor_errors, None, 0) if floor is not None else None
    return points, floor_point


@threadpool_limits.wrap(limits=1, user_api="blas")
def breakpoint_rms(
    seq: Sequence,
    gvs: GvsFile,
    samples: int = metrics.DEFAULT_SAMPLES,
    transform=None,
    progress=None,
    workers: int | None = None,
) -> list[list[tuple[int, float]]]:
    """Per GOF, ``(bytes, RMS)`` at each of its index breakpoints: the mean over the GOF's
    frames of the surface RMS of what its first ``bytes`` bytes decode to, in the source
    connectivity where the file carries it and as the grid otherwise (no post-processing)."""
    check_match(seq, gvs)
    h = gvs.header
    dec = clip.ClipDecoder(h, transform)
    tables = []
    with _pool(workers) as pool:
        for k, g in enumerate(gvs.gofs):
            first = k * h.gof_size
            refs = _originals(pool, seq, list(range(first, first + g.frames)), samples)
            cuts = sorted({b for b, _ in g.breakpoints if 0 < b <= g.length})
            errs = _gof_errors(pool, dec, gvs, k, cuts, refs, seq.faces, None, bool(h.connectivity))
            tables.append([(nbytes, float(np.mean([e.rms for e in row]))) for nbytes, row in zip(cuts, errs)])
            if progress:
                progress(f"GOF {k + 1}/{len(gvs.gofs)}: {len(cuts)} breakpoints")
    return tables


def _pool(workers: int | None) -> ThreadPoolExecutor:
    return ThreadPoolExecutor(workers or len(os.sched_getaffinity(0)), thread_name_prefix="eval")


def _originals(pool: ThreadPoolExecutor, seq: Sequence, frames: list[int], samples: int) -> dict:
    """Clip frame -> ``OriginalFrame`` for ``frames``, read here and built on the pool."""
    vertices = np.asarray(seq.vertices[frames], dtype=np.float64)
    built = pool.map(lambda v: metrics.OriginalFrame(v, seq.faces, samples), vertices)
    return dict(zip(frames, built))


def _gof_errors(pool, dec, gvs: GvsFile, k: int, cuts: list[int], refs: dict, faces, post, source: bool) -> list:
    """For each byte count of ``cuts``, GOF ``k``'s first bytes decoded (``decode.gof``: the
    source mesh, measured with the meshes' own ``faces``, or the grid split into triangles as
    ``post`` would), one ``FrameError`` per frame of ``refs`` (clip frame -> ``OriginalFrame``).
    A decode's frames are compared on the pool while the next decodes; two decodes at most are held."""

    def compare(d: decode.Decoded, t: int) -> metrics.FrameError:
        i = t - d.first
        return refs[t].compare(d.absolute(i).reshape(-1, 3).astype(np.float64), faces if source else d.faces(i))

    out: list[list[metrics.FrameError]] = []
    pending: list[Future] = []
    for nbytes in cuts:
        d = decode.gof(dec, gvs, k, nbytes, post, source)
        batch = [pool.submit(compare, d, t) for t in refs]
        out += [[f.result() for f in pending]] if pending else []
        pending = batch
    return out + ([[f.result() for f in pending]] if pending else [])


def _point(errs: list[metrics.FrameError], bpv: float | None, nbytes: int) -> RatePoint:
    rms_f = float(np.mean([e.rms_f for e in errs]))
    rms_b = float(np.mean([e.rms_b for e in errs]))
    rms = float(np.mean([e.rms for e in errs]))
    diag = float(np.mean([e.diagonal for e in errs]))
    return RatePoint(bpv, nbytes, rms_f, rms_b, rms, rms / diag, float(max(e.rms for e in errs)))


def pareto(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The (bpv, rms) points no other point beats on both, by increasing bpv (RMS then falls)."""
    out: list[tuple[float, float]] = []
    for bpv, rms in sorted(points):
        if not out or rms < out[-1][1]:
            out.append((bpv, rms))
    return out


def bd_rate(reference: list[tuple[float, float]], test: list[tuple[float, float]], samples: int = 256) -> float:
    """The Bjontegaard delta rate of ``test`` against ``reference``, each a list of (bpv, RMS):
    the mean relative difference in rate at equal RMS over the RMS range both cover (log rate
    as a monotone cubic (PCHIP) of log RMS, the curve-fitting variant of VCEG-M33 that
    current reports use). -0.3 means ``test`` needs 30% fewer bits. NaN when the ranges do
    not overlap or a curve has fewer than two points."""
    from scipy.interpolate import PchipInterpolator

    curves = []
    for pts in (reference, test):
        front = pareto([(b, r) for b, r in pts if b > 0 and r > 0])
        if len(front) < 2:
            return float("nan")
        d = np.log([r for _, r in front])[::-1]  # increasing
        curves.append((d, PchipInterpolator(d, np.log([b for b, _ in front])[::-1])))
    lo, hi = max(c[0][0] for c in curves), min(c[0][-1] for c in curves)
    if not lo < hi:
        return float("nan")
    grid = np.linspace(lo, hi, samples)
    return float(np.exp(np.mean(curves[1][1](grid) - curves[0][1](grid))) - 1)


def plot(points: list[RatePoint], path: str, title: str = "", floor: RatePoint | None = None) -> None:
    """A log-log plot of RMS against bpv (needs matplotlib: ``pip install 'geovideo[plot]'``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.loglog([p.bpv for p in points], [p.rms for p in points], "o-", label="geovideo (3D-SPECK)")
    if floor is not None:
        ax.axhline(floor.rms, ls="--", color="gray", label=f"remeshing floor {floor.rms:.3g}")
    rates = [p.bpv for p in points if p.bpv is not None]
    ax.set_xticks(rates, [f"{b:.3g}" for b in rates])
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("bits per vertex per frame")
    ax.set_ylabel("RMS surface distance (model units)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
