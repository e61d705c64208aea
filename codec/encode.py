"""Encoding: a geometry video, held or read on demand, into a .gvs file (GOFs -> 3D DWT ->
3D-SPECK, each GOF's refinement of the source mesh after it -> container), a GOF at a time:
here on threads, or whole GOFs on an executor's workers (a Dask cluster)."""

from __future__ import annotations

import collections
import dataclasses
import io
import math
import shutil
import tempfile
import threading
from collections.abc import Callable
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from typing import BinaryIO

import numpy as np
from threadpoolctl import threadpool_limits

from geovideo.codec import container, post, speck
from geovideo.codec.clip import ClipDecoder, default_spatial_levels, gof_plan, refinement_gain, synthesis
from geovideo.codec.container import ClipHeader
from geovideo.codec.mesh.formats import MAX_COORDINATE
from geovideo.codec.remesh import charts
from geovideo.codec.source import connectivity, refine
from geovideo.codec.source.connectivity import Connectivity
from geovideo.codec.transform import default_transform, dwt, footprint, named_transform

DEFAULT_PLANES = 22
"""Bit-planes below the largest coefficient of the clip that the full stream codes: enough
for the full stream to reach the remeshing floor with ``clip.DEFAULT_SPATIAL_LEVELS`` (each
spatial level doubles the low band's peak, so it needs one more plane)."""

DEFAULT_PRECISION = 16
"""``encode --precision``: the full stream keeps every source vertex within the bounding
box's diagonal / 2^16 of where it was: near-lossless for meshes, whose OBJ files carry 6 to
7 significant digits, and where further bytes no longer pay (tests/bench/rd.py)."""
MAX_PRECISION = 24
"""The finest ``--precision``: decoded positions are float32, whose 24-bit significand cannot
hold a vertex closer than about the diagonal / 2^24 (and the coefficients past it would need
more bit-planes than SPECK codes)."""

LOWEST_BPV = 0.1
"""The lowest rate the encoder weighs when it picks where a GOF's refinement starts
(``_refined_gof``)."""

HIGHEST_BPV = 16.0
"""The highest rate it weighs: the top of the rates a stream is played at. Past it every
candidate's refinement goes on to the same precision; weighing those rates as well made the
choice follow how long each full stream is, not what it gives where it is played."""

SEARCH_STEP = 3
"""The refinement's candidate heads are first tried every ``SEARCH_STEP``-th, then around the
best: a score that falls to its least and then rises has its least within the steps tried."""

SPLITS = 4
"""Then the bit-plane between the best bit-plane end and the better of its neighbours is tried
at ``SPLITS - 1`` points, evenly spaced in bytes: a head may end inside a bit-plane."""

COMPONENT_WEIGHT = math.sqrt(2)
"""With a refinement layer, the factor of a GOF's KLT components past its first few
(``component_weights``): their bit-planes arrive half a plane sooner in the geometry video.
What a head leaves of them, the motion, the refinement pays for at every vertex and frame,
coefficient by coefficient, where the video codes it in far fewer, smooth coefficients; what
it leaves of the first ones, the mean shape, costs the refinement little."""


def component_weights(frames: int) -> np.ndarray:
    """``(frames,)`` float16: the KLT components' factors in a clip with a refinement layer:
    1 for the first ``max(1, frames // 8)`` (a GOF's mean and slowest motion), then
    ``COMPONENT_WEIGHT``, as the header stores them."""
    w = np.full(frames, COMPONENT_WEIGHT)
    w[: max(1, frames // 8)] = 1.0
    return w.astype("<f2")


@dataclasses.dataclass
class Source:
    """The source mesh an encoder codes beside the geometry video: its ``connectivity`` (a
    ``connectivity.Connectivity``) and ``positions (T, V, 3)``; ``precision`` bits (the full
    stream's worst vertex error is the diagonal / 2^precision), or None for no refinement."""

    connectivity: Connectivity
    positions: np.ndarray
    precision: int | None = DEFAULT_PRECISION


def _klt_bases(gof, center: np.ndarray, header: ClipHeader) -> bytes:
    """The header's KLT bases (float16): one per GOF length, from every GOF of that length
    (``gof(k)``: GOF ``k``'s frames)."""
    out = []
    for n in header.basis_lengths:
        which = [k for k in range(header.gof_count) if header.gof_frames(k) == n]
        gofs = (np.moveaxis(gof(k) - center, 3, 0) for k in which)
        out.append(dwt.klt_basis(gofs).astype("<f2").tobytes())
    return b"".join(out)


def _extent(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each coordinate's least and greatest value in ``frames (..., W, 3)``, NaN where one is
    NaN: over whole image rows first, one long inner loop each (a reduction over every axis
    but the last runs three values at a time)."""
    rows = frames.reshape(-1, frames.shape[-2] * frames.shape[-1])
    c = frames.shape[-1]
    return rows.min(axis=0).reshape(-1, c).min(axis=0), rows.max(axis=0).reshape(-1, c).max(axis=0)


def encode_clip(frames, vertices: int = 0, **options) -> bytes:
    """The bytes of the .gvs file of geometry video ``frames``: ``write_clip`` into memory."""
    out = io.BytesIO()
    write_clip(out, frames, vertices, **options)
    return out.getvalue()


@threadpool_limits.wrap(limits=1, user_api="blas")
def write_clip(
    out: BinaryIO,
    frames,
    vertices: int = 0,
    gof_size: int = 16,
    spatial_levels: int | None = None,
    temporal_levels: int = 4,
    temporal_filter: str = "klt",
    max_bpv: float | None = None,
    planes: int = DEFAULT_PLANES,
    frame_rate: float = 30.0,
    transform=None,
    progress: Callable[[str], None] | None = None,
    side=None,
    source: Source | None = None,
    workers: int = 1,
    executor: Executor | None = None,
    reference: Source | None = None,
    origin=(0.0, 0.0, 0.0),
) -> int:
    """Encode a geometry video ``frames (T, H, W, 3)`` as a .gvs file written to ``out``;
    return the bytes written.

    ``frames`` may be made or read on demand (``mesh.Frames``): the encoder takes them a GOF
    at a time, in three passes (the bounding box; the KLT bases; the largest coefficient,
    which sets the quantization step; then the coding itself, which transforms each GOF
    again), and keeps the payloads in a temporary file until the index before them is known,
    so that its memory depends on the GOF and the grid, not on the clip's length.

    ``vertices`` is the source mesh's vertex count (bpv is counted against it; 0 uses the
    grid's H * W). ``spatial_levels`` None is ``default_spatial_levels``. ``temporal_filter``
    is ``"klt"`` (ours, the default: one basis per GOF length, estimated here from the whole
    clip and stored in the header), ``"cdf97"`` (ours) or ``"haar"`` (the paper's): see
    ``dwt.py`` for what each gains. ``max_bpv`` caps the whole file, header and index
    included. ``side`` is the post-processing's side information (a ``post.SideInfo``, left
    unchanged), stored in the header with the smoothing limits measured here as each GOF is
    coded (``post.SmoothingLimits``). ``source`` (a ``Source``) adds the connectivity block
    and, with a precision, each GOF's refinement layer after its geometry video; a
    multi-chart source (``charts``) leaves uncoded the coefficients that reach no tile pixel.
    The smoothing limits are measured against the source mesh too where the encoder has one:
    ``source``'s, or without it ``reference`` (a ``Source`` coded nowhere). ``origin``: where
    the coordinates of ``frames`` and ``source`` are measured from (``GeometryVideo.origin``),
    stored in the header for the decoders to add back.
    ``workers`` threads code GOFs side by side, ``REFINING`` GOFs' refinements at once and each
    one's candidates (the C coders and numpy release the interpreter): ``transform`` (None:
    ``default_transform()``) transforms the GOFs here, and each thread decodes on its own
    transform of its kind. With an
    ``executor`` (a ``concurrent.futures.Executor``: processes, or a Dask cluster's
    ``Client.get_executor()``) whole GOFs are coded there instead, ``workers`` of them at a
    time. The bytes depend on neither. BLAS runs on one thread here and in ``_code_whole``
    (a limit on the whole process while they run): the cores are the workers', which BLAS's
    own threads would contend for (idle ones spin), and its sums would then follow their count.
    """
    if workers < 1:
        raise ValueError("workers must be at least 1")
    if frames.ndim != 4 or frames.shape[3] != 3:
        raise ValueError(f"frames must be (T, H, W, 3), got {frames.shape}")
    if not 1 <= planes <= 30:
        raise ValueError("planes must be in 1..30")
    if gof_size < 1:
        raise ValueError("gof_size must be at least 1")
    T, H, W, _ = frames.shape
    if (
        source is None
        and reference is not None
        and reference.positions.shape != (T, reference.connectivity.vertices, 3)
    ):
        raise ValueError(f"reference positions {reference.positions.shape} do not match {T} frames of "
                         f"{reference.connectivity.vertices} vertices")  # fmt: skip
    if spatial_levels is None:
        spatial_levels = default_spatial_levels(H, W)
    transform = transform or default_transform()
    gof_count = -(-T // gof_size)

    def gof(k: int) -> np.ndarray:
        return np.asarray(frames[k * gof_size : (k + 1) * gof_size])

    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for k in range(gof_count):  # pass 1: the bounding box
        least, most = _extent(gof(k))
        if not (np.all(np.isfinite(least)) and np.all(np.isfinite(most))):  # a NaN or an infinity shows in one
            raise ValueError("frames contain NaN or infinite coordinates")
        lo = np.minimum(lo, least.astype(np.float64))
        hi = np.maximum(hi, most.astype(np.float64))
    reach = float(np.max(np.abs(np.concatenate([lo, hi]))))
    if reach > MAX_COORDINATE:
        raise ValueError(f"coordinates reach {reach:.3g}: a clip's must lie within +-{MAX_COORDINATE:g} (rescale it)")
    center = ((lo + hi) / 2).astype(np.float32)
    if side is not None and side.feature_blocks is not None:  # room for the limits, measured below
        side = dataclasses.replace(side, smoothing_limits=[post.ALWAYS] * gof_count)
    side_bytes = post.pack_side(side) if side is not None else b""
    probe = ClipHeader(
        T, vertices, H, W, gof_size, spatial_levels, temporal_levels, 1.0, tuple(lo), tuple(hi), frame_rate, side_bytes,
        temporal_filter, origin=(float(origin[0]), float(origin[1]), float(origin[2])),
    )  # fmt: skip
    container.validate_header(probe, with_basis=False)
    if source is not None:  # the connectivity block, on a thread of its own while the passes run
        packing = _beside(workers, _packed, probe, source.connectivity)
    if temporal_filter == "klt":  # pass 2: the bases along time
        probe = dataclasses.replace(probe, temporal_basis=_klt_bases(gof, center, probe))
        if progress:
            progress(f"KLT along time: {len(probe.temporal_basis)} bytes of basis")
        weights = [component_weights(n) for n in probe.basis_lengths]
        if source is not None and source.precision is not None and any((w != 1).any() for w in weights):
            probe = dataclasses.replace(probe, temporal_weights=b"".join(w.tobytes() for w in weights))

    tiles = source.connectivity.charts if source is not None else None
    unseen = None if tiles is None else ~footprint.seen(charts.labels(tiles, H) >= 0, spatial_levels)

    peak, kept = 0.0, {}  # kept: the first GOFs' coefficients, coded first, not transformed again
    for k in range(gof_count):  # pass 3: the largest coefficient
        c = _coefficients(probe, center, unseen, gof(k), transform)
        peak = max(peak, float(c.max()), -float(c.min()))
        if executor is None and k < workers:
            kept[k] = c
        del c
        if progress:
            progress(f"transform GOF {k + 1}/{gof_count}")
    step = 2.0 ** (math.floor(math.log2(peak)) + 1 - planes) if peak > 0 else 1.0
    header = dataclasses.replace(probe, step=step)
    layout, positions, decoded = None, None, None
    measured = source or reference  # what the smoothing limits are measured against
    if source is not None:  # counted in the budgets: the connectivity block is in the index
        header, layout, positions, decoded = _with_source(header, source, *packing.result())
    limited = side if side is not None and side.feature_blocks is not None else None
    if limited is not None and source is None and reference is not None:
        positions = reference.positions  # for the smoothing limits only
    coder = _GofCoder(dataclasses.replace(header, heads=()), center, unseen, _budgets(header, max_bpv, planes),
                      transform.name, limited, layout, decoded,
                      None if measured is None else measured.connectivity)  # fmt: skip

    def source_of(k: int) -> np.ndarray | None:
        a = k * gof_size
        return None if positions is None else np.asarray(positions[a : a + header.gof_frames(k)], dtype=np.float64)

    lengths, breakpoints, heads, found = [], [], [], []
    with tempfile.SpooledTemporaryFile(SPOOL_BYTES) as spool, _Pool(1 if executor else workers) as pool:
        if executor is None:  # GOFs' geometry videos side by side; then their refinements, REFINING at once
            coefficients = ((k, kept.pop(k) if k in kept else _coefficients(header, center, unseen, gof(k), transform))
                            for k in range(gof_count))  # fmt: skip
            coded = _ahead(pool.submit, coder.code, coefficients, workers)
            results = _finished(
                coder, coded, gof if limited else None, source_of, pool, min(workers, REFINING), progress
            )
        else:  # whole GOFs there
            whole = ((coder, k, gof(k), source_of(k)) for k in range(gof_count))
            results = _ahead(executor.submit, _code_whole, whole, workers)
        for k, (data, points, head, limit) in enumerate(results):
            if progress:
                progress(f"GOF {k + 1}/{header.gof_count}: {len(data)} bytes")
            spool.write(data)
            lengths.append(len(data))
            breakpoints.append(points)
            heads.append(head)
            found.append(limit)
        if source is not None:
            header = dataclasses.replace(header, heads=tuple(heads))
        if limited is not None:
            header = dataclasses.replace(header, side=post.pack_side(dataclasses.replace(side, smoothing_limits=found)))
            if progress:
                shown = ", ".join(
                    "always" if x == post.ALWAYS else "never" if x == 0 else f"below {x} bytes" for x in found[:8]
                )
                progress(f"smoothing limits: {shown}" + (" ..." if len(found) > 8 else ""))
        index = container.pack_index(header, lengths, breakpoints)
        out.write(index)
        spool.seek(0)
        shutil.copyfileobj(spool, out, 1 << 20)
    return len(index) + sum(lengths)


REFINING = 2
"""GOFs whose refinements ``write_clip`` runs at once, at most: one alone leaves cores idle
where its search narrows and while its tail is coded again; each one more holds another
GOF's decoded candidates in memory."""

SPOOL_BYTES = 64 << 20
"""Payload bytes ``write_clip`` keeps in memory before it moves them to a temporary file."""


def _coefficients(header: ClipHeader, center: np.ndarray, unseen, frames: np.ndarray, transform) -> np.ndarray:
    """The 3D DWT of a GOF's ``frames`` less ``center``, with the coefficients that no tile
    pixel of a multi-chart video sees (``unseen``) zeroed: they are not worth a bit."""
    c = transform.forward(np.ascontiguousarray(np.moveaxis(frames - center, 3, 0), dtype=np.float32),
                          gof_plan(header, len(frames)))  # fmt: skip
    if unseen is not None:
        c[:, :, unseen] = 0
    return c


def _packed(header: ClipHeader, conn: Connectivity) -> tuple[bytes, Connectivity]:
    """``conn``'s connectivity block (``connectivity.pack``) in ``header``'s clip, and the
    connectivity a decoder reads from it (``ClipHeader.source``: the uv as quantized)."""
    header = dataclasses.replace(header, connectivity=connectivity.pack(conn))
    return header.connectivity, header.source


def _with_source(header: ClipHeader, source: Source, packed: bytes, decoded: Connectivity):
    """The header with the connectivity block ``packed`` (``_packed``, as is ``decoded``) and
    the refinement's step; the refinement's layout; the source positions (checked); ``decoded``."""
    conn = source.connectivity
    if source.precision is not None and not 4 <= source.precision <= MAX_PRECISION:
        raise ValueError(f"precision must be 4..{MAX_PRECISION} bits")
    if source.positions.shape != (header.frames, conn.vertices, 3) or conn.vertices != header.vertices:
        raise ValueError(f"source positions {source.positions.shape} do not match {header.frames} frames of "
                         f"{header.vertices} vertices")  # fmt: skip
    header = dataclasses.replace(header, connectivity=packed, heads=(0,) * header.gof_count)
    if source.precision is not None:
        step = refine.normal_step(header.diagonal / 2.0**source.precision, refinement_gain(header))
        header = dataclasses.replace(header, refine_step=step)
    return header, refine.Layout.for_uv(decoded.uv, decoded.twins), source.positions, decoded


@dataclasses.dataclass
class _GofCoder:
    """Coding one GOF of a clip, the same for each: 3D-SPECK (``code``), then the source
    mesh's refinement and the smoothing limit (``finish``). Picklable, for an executor's
    workers, which make their own transform of the same kind (``_code_whole``)."""

    header: ClipHeader  # step, connectivity and refinement step set; no heads
    center: np.ndarray
    unseen: np.ndarray | None
    budgets: list[int | None]
    backend: str  # the transform's name
    side: post.SideInfo | None  # with feature blocks: the smoothing limits are measured
    layout: refine.Layout | None  # with the source mesh
    source: Connectivity | None  # the source mesh as a decoder reads it (the header's, decoded once)
    mesh: Connectivity | None = None  # the source mesh (coded or not) the smoothing limits are measured against

    def code(self, k: int, coeffs: np.ndarray):
        """GOF ``k``'s geometry video from its coefficients: payload, breakpoints (with component
        weights, a refinement's file, the errors are the weighted coefficients': ``_refined_gof``
        then takes only their bytes and measures the errors at the source vertices)."""
        step = self.header.step
        data, points = speck.encode(coeffs / np.float32(step), max_bytes=self.budgets[k])
        return data, [(p.bytes, p.sqerr * step * step / coeffs.size) for p in points]

    def tools(self, transform):
        """What ``finish`` decodes and post-processes with, on ``transform``."""
        limits = None if self.side is None else post.SmoothingLimits(self.header, self.side, transform)
        return ClipDecoder(self.header, transform), limits

    def finish(self, k, data, points, frames, positions, tools, run=map, progress=None):
        """GOF ``k``'s payload, breakpoints, geometry video bytes and smoothing limit, from its
        geometry video's ``data`` and ``points``: ``refined``, then ``limit``."""
        data, points, head = self.refined(k, data, points, positions, run, progress)
        return data, points, head, self.limit(k, data, points, head, frames, positions, tools)

    def refined(self, k, data, points, positions, run=map, progress=None):
        """GOF ``k``'s payload, breakpoints and geometry video bytes: ``positions (t, V, 3)``
        float64 refine its geometry video (when the clip has a source mesh); ``run`` maps the
        refinement's candidates and the decodes of their heads."""
        h, head = self.header, len(data)
        if self.layout is not None:

            def decoded(nbytes: int, video=data) -> np.ndarray:  # on any thread, each on its own transform
                return ClipDecoder(h, _thread_transform(self.backend)).decode_gof(k, video[:nbytes])[0]

            data, points, head = _refined_gof(decoded, data, [b for b, _ in points], positions, self.source,
                                              self.layout, h.refine_step, synthesis(h, len(positions)),
                                              self.budgets[k], run)  # fmt: skip
            if progress:
                rms = np.sqrt(points[-1][1]) if points else 0.0
                progress(f"refine GOF {k + 1}/{h.gof_count}: geometry video {head} + refinement "
                         f"{len(data) - head} bytes, RMS per coordinate {rms:.3e}")  # fmt: skip
        return data, points, head

    def limit(self, k, data, points, head, frames, positions, tools) -> int:
        """GOF ``k``'s smoothing limit (``post.ALWAYS`` where not measured) from ``refined``'s
        payload, breakpoints and ``head``: ``frames`` give it (when measured; with
        ``positions``, against them too), decoded and post-processed with ``tools``."""
        decoder, limits = tools
        if limits is None:
            return post.ALWAYS
        video = data[:head]
        forward = None if self.mesh is None else _forward(positions[limits.frames(len(frames))], self.mesh)
        return limits.of(frames, [b for b, _ in points] + [len(data)],
                         lambda n, proc: decoder.decode_gof(k, video[:n], proc)[0], forward, head)  # fmt: skip

    def limit_here(self, k, data, points, head, frames, positions) -> int:
        """``limit`` with tools on this thread's transform (a transform's buffers are its own)."""
        return self.limit(k, data, points, head, frames, positions, self.tools(_thread_transform(self.backend)))


_local = threading.local()


def _forward(positions: np.ndarray, conn: Connectivity) -> Callable[[np.ndarray], float]:
    """The smoothing limit's forward distance (``post.limits.loses``) of the source mesh
    ``positions (t, V, 3)``: each vertex's distance from decoded frames ``(t, H, W, 3)``
    sampled at its uv, along its normal, squared and averaged."""
    welded = conn.faces if conn.twins is None else conn.twins[conn.faces]  # a seam's twins share one normal
    normals = refine.vertex_normals(positions, welded).astype(np.float64)

    def forward(frames: np.ndarray) -> float:
        gap = connectivity.sample(frames, conn.uv) - positions
        return float(np.mean(np.sum(gap * normals, axis=-1) ** 2))

    return forward


def _finished(coder: _GofCoder, coded, gof, source_of, pool: _Pool, count: int, progress):
    """``coder.finish`` of each GOF of ``coded`` (payload and breakpoints, in order): up to
    ``count`` GOFs' refinements at once, their candidates and decodes on ``pool``, and each
    smoothing limit (``gof(k)``'s, where measured) on ``pool`` beside the refinements after
    it. One refinement alone leaves cores idle where its search narrows and while its tail is
    coded again; the next fills them."""
    pending = None  # the last GOF's refinement and its limit under way
    with _Pool(count) as gofs:  # their own threads: a refinement waits on what it put on pool
        items = ((k, *c, source_of(k), pool.map, progress) for k, c in enumerate(coded))
        for k, refined in enumerate(_ahead(gofs.submit, coder.refined, items, count)):
            if pending is not None:  # the next refinement is under way: now wait for the last limit
                yield *pending[0], pending[1].result()
            if gof is None:
                pending = refined, _done(post.ALWAYS)
            else:
                pending = refined, pool.submit(coder.limit_here, k, *refined, gof(k), source_of(k))
    if pending is not None:
        yield *pending[0], pending[1].result()


def _beside(workers: int, fn, *args) -> Future:
    """``fn(*args)`` on a thread of its own while the caller goes on (with one worker, now)."""
    if workers == 1:
        return _done(fn(*args))
    pool = ThreadPoolExecutor(1)
    try:
        return pool.submit(fn, *args)
    finally:
        pool.shutdown(wait=False)  # the thread ends with its call


def _done(value) -> Future:
    done: Future = Future()
    done.set_result(value)
    return done


@threadpool_limits.wrap(limits=1, user_api="blas")
def _code_whole(coder: _GofCoder, k: int, frames: np.ndarray, positions: np.ndarray | None):
    """All of GOF ``k``'s coding, where an executor runs it: on a transform of the coder's
    kind, one per thread (a transform's buffers are its own)."""
    transform = _thread_transform(coder.backend)
    data, points = coder.code(k, _coefficients(coder.header, coder.center, coder.unseen, frames, transform))
    return coder.finish(k, data, points, frames if coder.side is not None else None, positions, coder.tools(transform))


def _thread_transform(kind: str):
    """This thread's transform of ``kind`` (a transform's buffers are its own)."""
    made = _local.__dict__.setdefault("transforms", {})
    if kind not in made:
        made[kind] = named_transform(kind)
    return made[kind]


def _ahead(submit, fn, items, count: int):
    """``fn(*item)`` for each item, in order, through ``submit`` (an executor's), with at most
    ``count`` calls under way or done ahead of the one the consumer waits for: the items are
    made as they are needed, so that only that many are held."""
    pending: collections.deque = collections.deque()
    for item in items:
        pending.append(submit(fn, *item))
        if len(pending) >= count:
            yield pending.popleft().result()
    while pending:
        yield pending.popleft().result()


class _Pool:
    """``count`` threads, or none for one, where ``submit`` calls at once."""

    def __init__(self, count: int):
        self._pool = ThreadPoolExecutor(count) if count > 1 else None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)

    def map(self, fn, items):
        return map(fn, items) if self._pool is None else self._pool.map(fn, items)

    def submit(self, fn, *args) -> Future:
        if self._pool is not None:
            return self._pool.submit(fn, *args)
        return _done(fn(*args))


def _refined_gof(decoded, data, cuts, src, conn, layout, step, basis, budget, run=map):
    """A GOF's payload: its geometry video's first ``head`` bytes, then the refinement
    of what they leave at the source vertices. ``head`` is the one among the geometry
    video's bit-plane ends (and its end), or of points inside the plane beside the best of
    those (``SPLITS``), whose combined curve has the lowest mean log error
    over log-spaced rates from ``LOWEST_BPV`` to ``HIGHEST_BPV`` (or the longest candidate),
    the error along the normals only (what the surface distance sees), each vertex's weighed as
    its values are coded (``refine.vertex_weights``, squared). The candidates are
    searched (``SEARCH_STEP``), each tried one coded and its errors per bit-plane computed
    exactly, as far as ``HIGHEST_BPV`` (the chosen one then to its end); the index gets the
    chosen one's, measured.
    Returns the payload, its breakpoints and ``head``; ``run`` maps the candidates and the
    decodes of their heads (``decoded(nbytes)``: frames from the first ``nbytes`` bytes)."""
    cuts = sorted(set(cuts) | {len(data)})
    samples = dict(zip(cuts, run(lambda b: connectivity.sample(decoded(b), conn.uv), cuts)))  # float32, as decoded
    error = refine.SurfaceError(src, conn.faces, conn.twins)  # the index's: what the surface distance sees
    head_points = [(b, error(samples[b])) for b in cuts if b > 0]
    if step == 0:  # connectivity only: the geometry video is the whole payload
        return data, head_points[-1 - container.MAX_BREAKPOINTS + 1 :], len(data)
    n = src.size

    def frames_at(head: int) -> np.ndarray:  # made again where needed: a GOF's set of them is the encoder's peak
        return refine.local_frames(samples[head], conn.faces, conn.twins)

    def weights_at(head: int) -> np.ndarray:
        return refine.vertex_weights(samples[head][len(src) // 2], conn.faces, conn.twins)

    highest = int(HIGHEST_BPV * src.shape[0] * src.shape[1] / 8)

    def limit(head: int, scored: bool) -> int | None:  # a candidate's tail is coded as far as its score looks
        cap = None if budget is None else max(0, budget - head)
        return max(0, highest - head) if scored and (cap is None or cap > highest - head) else cap

    def leaves(head: int) -> float:  # what a head leaves along the normals, each vertex's error as its values
        frames, w = frames_at(head), weights_at(head)  # are coded
        normal = np.einsum("tvi,tvi->tv", frames[..., 0], src - samples[head])
        return float(np.sum(normal**2 * (w * w)[None, :])) / n

    def attempt(head: int):
        tail, points = refine.encode(src - samples[head], layout, step, basis, frames_at(head), limit(head, True),
                                     weights_at(head))  # fmt: skip
        curve = [(b, seen[b]) for b in cuts if 0 < b < head] + [(head, seen[head])]
        return head, tail, points, curve + [(head + b, float(e[0]) / n) for b, e in points]

    seen = dict(zip(cuts, run(leaves, cuts)))
    tries: dict[int, tuple] = {}

    def attempts(heads) -> None:
        tries.update((t[0], t) for t in run(attempt, [h for h in dict.fromkeys(heads) if h not in tries]))

    attempts(cuts[::SEARCH_STEP] + cuts[-1:])
    if not any(head + len(t[1]) >= highest for head, t in tries.items()):
        attempts(cuts)  # the rates scored run to the longest candidate's end: every one is needed
    lo = max(1, int(LOWEST_BPV * src.shape[0] * src.shape[1] / 8))
    hi = min(max(head + len(t[1]) for head, t in tries.items()), highest)
    rates = np.geomspace(lo, max(hi, lo + 1), 96)

    def score(curve):
        b = np.array([p[0] for p in curve])
        e = np.array([max(p[1], 1e-300) for p in curve])
        at = np.searchsorted(b, rates, side="right") - 1  # the last breakpoint a rate reaches
        return float(np.mean(np.log(e[np.maximum(at, 0)])))

    while True:  # around the best so far, until it has every candidate within SEARCH_STEP - 1 tried
        best = cuts.index(min(tries, key=lambda h: (score(tries[h][3]), h)))
        near = cuts[max(0, best - SEARCH_STEP + 1) : best + SEARCH_STEP]
        if all(h in tries for h in near):
            break
        attempts(near)
    sides = [i for i in (best - 1, best + 1) if 0 <= i < len(cuts) and cuts[i] in tries]
    if sides:  # inside the plane between the best end and the better of its neighbours
        lo, hi = sorted((cuts[best], cuts[min(sides, key=lambda i: score(tries[cuts[i]][3]))]))
        inside = [b for b in dict.fromkeys(lo + (hi - lo) * j // SPLITS for j in range(1, SPLITS)) if b not in samples]
    else:
        inside = []
    samples.update(zip(inside, run(lambda b: connectivity.sample(decoded(b), conn.uv), inside)))
    seen.update(zip(inside, run(leaves, inside)))
    attempts(inside)
    head, tail, points, _ = tries[min(tries, key=lambda h: (score(tries[h][3]), h))]
    frames, base, w = frames_at(head), samples[head].astype(np.float64), weights_at(head)
    if limit(head, True) != limit(head, False) and len(tail) >= limit(head, True):  # cut for its score: code it all
        tail, points = refine.encode(src - samples[head], layout, step, basis, frames, limit(head, False), w)
    payload = data[:head] + tail
    if budget is not None:
        payload = payload[:budget]
    curve = [p for p in head_points if p[0] < head]  # the index: what a decoder gets, measured
    curve.append((head, error(samples[head])))
    ends = [b for b in sorted({b for b, _ in points} | {len(tail)}) if 0 < b and head + b <= len(payload)]

    def measured(b: int) -> float:  # the refinement's own errors, measured
        return error(base + refine.decode(tail[:b], len(src), layout, step, basis, frames, weights=w))

    curve += [(head + b, e) for b, e in zip(ends, run(measured, ends))]
    if len(curve) > container.MAX_BREAKPOINTS:  # keep the refinement's, drop the earliest of the video's
        curve = curve[len(curve) - container.MAX_BREAKPOINTS :]
    return payload, curve, head


def _budgets(header: ClipHeader, max_bpv: float | None, planes: int) -> list[int | None]:
    """Payload bytes per GOF so that the whole file stays within ``max_bpv`` (the index
    holds at most one breakpoint per bit-plane)."""
    if max_bpv is None:
        return [None] * header.gof_count
    if max_bpv <= 0:
        raise ValueError("max_bpv must be positive")
    vertices = header.counted_vertices
    points = container.MAX_BREAKPOINTS if header.connectivity else planes
    worst_index = container.header_size(header, [points] * header.gof_count)
    total = max_bpv * vertices * header.frames / 8 - worst_index
    if total <= 0:
        raise ValueError(f"{max_bpv} bpv does not even pay for the header and index")
    return [int(total * header.gof_frames(k) / header.frames) for k in range(header.gof_count)]
