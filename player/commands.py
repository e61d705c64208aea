"""The commands behind ``geovideo``'s file verbs: convert, encode, batch, info, decode, eval.
Each takes the parsed options (``cli.build_parser`` has validated what it can alone) and
calls into the codec; what depends on a file is checked here, before any long work."""

from __future__ import annotations

import contextlib
import io
import itertools
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

import numpy as np

from geovideo.codec import container, decode, geometry_video, mesh, post
from geovideo.codec import encode as encodemod
from geovideo.codec.container import GvsFile
from geovideo.codec.eval import metrics
from geovideo.codec.transform import NumpyTransform, default_transform


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _below_index(f: GvsFile, bpv: float | None) -> None:
    """A note where ``bpv`` does not even pay for the file's header and index: no GOF byte
    decodes, and every vertex sits at the clip's centre."""
    least = f.header.bpv(f.index_bytes)
    if bpv is not None and bpv < least:
        _say(f"note: {bpv:g} bpv is below the {least:.3f} bpv of {f.path}'s header and index: no GOF byte is "
             "decoded, every vertex lies at the clip's centre")  # fmt: skip


def _transform(name: str):
    if name == "numpy":
        return NumpyTransform()
    if name == "opencl":
        from geovideo.codec import cl
        from geovideo.codec.transform.dwt_cl import OpenCLTransform

        try:
            return OpenCLTransform()
        except cl.DeviceError as e:
            raise SystemExit(f"geovideo: error: --backend opencl: {e}") from None
        except cl.KernelError as e:  # the device's own failure in one line; ours with its build log
            raise SystemExit(f"geovideo: error: --backend opencl: {cl.unusable() or e}") from None
    return default_transform()


def _is_clip(path: str) -> bool:
    return path.lower().endswith(".npz")


def _convert(spec: str, args) -> tuple[geometry_video.GeometryVideo, mesh.Sequence]:
    """Load MESHES and turn them into a geometry video (sampled as its frames are asked for),
    with progress on stderr."""
    t0 = time.perf_counter()
    quiet = getattr(args, "quiet", False)
    say = (lambda msg: None) if quiet else (lambda msg: _say(f"[{time.perf_counter() - t0:6.1f} s] {msg}"))
    seq = mesh.load(spec, args.frame_rate, args.animation)
    say(f"loaded {spec}: {seq.frames} frames")
    size = geometry_video.auto_size(seq.vertices.shape[1]) if args.size == "auto" else int(args.size)
    if args.size == "auto":
        say(f"grid size {size} for {seq.vertices.shape[1]} vertices (--size auto)")
    gv = geometry_video.convert(seq, size, cut_rounds=args.cut_rounds, progress=say, lazy=True)
    return gv, seq


def _report_remeshing(seq: mesh.Sequence, gv: geometry_video.GeometryVideo, count: int) -> None:
    if count <= 0:
        return
    which = geometry_video.cut_frames(seq.frames, count)
    t0 = time.perf_counter()
    tiles = gv.connectivity.charts if gv.connectivity is not None else None
    errs = metrics.remeshing_error(seq, gv.frames, which, tiles=tiles, origin=gv.origin)
    worst = max(errs, key=lambda e: e.rms)
    mean = float(np.mean([e.rms for e in errs]))
    _say(f"remeshing error (RMS) over {len(which)} of {seq.frames} frames: mean {mean:.3e}, worst {worst.rms:.3e} "
         f"({100 * worst.rms / worst.diagonal:.4f}% of the diagonal), {time.perf_counter() - t0:.1f} s")  # fmt: skip


def cmd_convert(args) -> int:
    _check_output_folder(args.output)
    t0 = time.perf_counter()
    gv, seq = _convert(args.meshes, args)
    gv.gof = args.gof
    geometry_video.save(args.output, gv)
    _say(f"wrote {args.output}: {gv.frames.shape[0]} frames of {gv.size}x{gv.size} in {time.perf_counter() - t0:.1f} s")
    _report_remeshing(seq, gv, args.check_frames)
    return 0


def cmd_encode(args) -> int:
    _check_output_folder(args.output)
    t0 = time.perf_counter()
    with written(args.output) as out:
        nbytes, frames, vertices = encode_file(args.source, args, out)
    bpv = container.bits_per_vertex(nbytes, vertices, frames)
    _say(f"wrote {args.output}: {nbytes} bytes, {bpv:.3f} bpv, {time.perf_counter() - t0:.2f} s")
    return 0


def cmd_batch(args) -> int:
    from geovideo.player import batch

    return batch.run(args)


def encode_bytes(spec: str, args) -> tuple[bytes, int, int]:
    """``encode_file`` into memory (``batch`` runs it per clip): the .gvs bytes, the frames,
    and the vertices its bpv is counted against."""
    out = io.BytesIO()
    _, frames, vertices = encode_file(spec, args, out)
    return out.getvalue(), frames, vertices


def encode_file(spec: str, args, out: BinaryIO) -> tuple[int, int, int]:
    """Write to ``out`` what ``encode`` makes of MESHES or CLIP.npz ``spec`` with ``args``'
    options, reading and sampling the frames a GOF at a time: the bytes written, the frames,
    and the vertices its bpv is counted against."""
    if _is_clip(spec):
        gv = geometry_video.load(spec, lazy=True)
        given = {"--size": args.size != "auto", "--cut-rounds": args.cut_rounds != geometry_video.CUT_ROUNDS,
                 "--animation": args.animation != 0}  # fmt: skip
        ignored = [name for name, differs in given.items() if differs]
        if ignored:
            one = len(ignored) == 1
            _say(f"note: {spec} is converted already ({gv.size}x{gv.size}); {', '.join(ignored)} "
                 f"{'applies' if one else 'apply'} to MESHES only and {'is' if one else 'are'} ignored")  # fmt: skip
    else:
        gv, _ = _convert(spec, args)
    frames, vertices = gv.frames, gv.vertices
    gof = args.gof or gv.gof or 16
    source = reference = None
    multi = gv.connectivity is not None and gv.connectivity.charts is not None
    if multi and args.no_connectivity:
        raise ValueError(f"{spec} has {len(gv.connectivity.charts)} charts, whose layout travels in the "
                         "connectivity block: --no-connectivity cannot apply")  # fmt: skip
    if gv.connectivity is not None and not args.no_connectivity:
        source = encodemod.Source(gv.connectivity, gv.positions, args.precision or None)
    elif gv.connectivity is not None:  # not coded, but the smoothing limits are measured against it
        reference = encodemod.Source(gv.connectivity, gv.positions)
    elif gv.connectivity is None and not args.quiet:
        _say("note: no source mesh in the clip (made by an older convert?): the file decodes to the grid only")
    side = None
    if not args.no_side_info:
        tiles = gv.connectivity.charts if multi else None
        side = post.side_info(frames, gv.features, args.feature_threshold, tiles)
        if not args.quiet and multi:
            _say(f"side information: a boundary map for each of {len(tiles)} charts")
        elif not args.quiet:
            _say("side information: boundary map" + (" and feature blocks" if gv.features is not None
                                                     else " (no features in the clip)"))  # fmt: skip
    with _gof_executor(getattr(args, "gof_scheduler", None)) as (executor, threads):
        nbytes = encodemod.write_clip(
            out, frames, vertices=vertices, gof_size=gof, spatial_levels=args.spatial_levels,
            temporal_levels=args.temporal_levels, temporal_filter=args.temporal_filter, max_bpv=args.max_bpv,
            planes=args.planes, frame_rate=args.frame_rate, transform=_transform(args.backend),
            progress=None if args.quiet else _say, side=side, source=source, workers=threads or args.workers,
            executor=executor, reference=reference, origin=gv.origin,
        )  # fmt: skip
    return nbytes, frames.shape[0], vertices or frames.shape[1] * frames.shape[2]


@contextlib.contextmanager
def _gof_executor(address: str | None):
    """(an executor on the Dask cluster at ``address``, its threads), or (None, 0) for none."""
    if not address:
        yield None, 0
        return
    try:
        from distributed import Client
    except ImportError:
        raise SystemExit(
            "geovideo: error: --scheduler needs dask.distributed: pip install 'geovideo[cluster]'"
        ) from None
    try:
        client = Client(address, timeout=30)
    except OSError as e:
        raise SystemExit(f"geovideo: error: --scheduler {address}: {e}") from None
    from geovideo.codec import cl

    with client:
        try:
            yield client.get_executor(pure=False), max(1, sum(client.nthreads().values()))
        except (cl.DeviceError, cl.KernelError) as e:  # raised on a worker, whose device is not this one's
            raise SystemExit(
                f"geovideo: error: --scheduler {address}: a worker's transform: {e} "
                "(--backend numpy needs no OpenCL there)"
            ) from None


_parts = itertools.count()


@contextlib.contextmanager
def written(path: str | Path) -> Iterator[BinaryIO]:
    """A file to write ``path`` through: it appears there, whole, only when the block ends
    without an error. Each writer (process or thread) writes a part of its own beside it,
    ``PATH.PID-N.part``, and renames it into place: two writers of one output never mix."""
    path = Path(path)
    part = path.with_name(f"{path.name}.{os.getpid()}-{next(_parts)}.part")
    try:
        with open(part, "xb") as out:
            yield out
        os.replace(part, path)
    finally:
        part.unlink(missing_ok=True)


def _check_output_folder(output: str) -> None:
    """Refuse, before any work, an output file whose folder does not exist, or that is a folder."""
    folder = Path(output).resolve().parent
    if not folder.is_dir():
        raise SystemExit(f"geovideo: error: {folder} does not exist (the folder of {output})")
    if Path(output).is_dir():
        raise SystemExit(f"geovideo: error: {output} is a folder; -o names the file to write")


def _open(path: str, unpack_source: bool = True) -> GvsFile:
    """A .gvs file; one cut short (a partial download) opens with a note of what it lacks."""
    f = GvsFile(path, unpack_source)
    if not f.complete:
        _say(f"note: {f.missing()}; using what it holds")
    return f


def _held_frames(f: GvsFile) -> int:
    """Frames of the GOFs a file holds bytes of, from the first."""
    return sum(g.frames for g in f.gofs[: f.holding()])


def cmd_info(args) -> int:
    f = _open(args.file)
    h = f.header
    print(f"{args.file}: {f.size} bytes, {h.bpv(f.size):.3f} bpv, format version {h.version}")
    print(f"  frames {h.frames} at {h.frame_rate:g} fps, grid {h.height}x{h.width}, GOF {h.gof_size}, "
          f"{h.spatial_levels} spatial levels, along time " + (f"KLT ({len(h.temporal_basis)} bytes of basis)"
          if h.temporal_filter == "klt" else f"{h.temporal_levels} levels of {h.temporal_filter}"))  # fmt: skip
    for n in h.basis_lengths if h.temporal_weights else ():  # the GOF size's, then a shorter last GOF's
        w = np.frombuffer(h.weights(n), np.float32)
        print(f"  KLT component weights ({n} frames): " + " ".join(f"{x:.4g}" for x in w))
    print(f"  source vertices {h.vertices or 'unknown'}, quantization step {h.step:.3e}, diagonal {h.diagonal:.4g}")
    if any(h.origin):
        print(f"  coordinates measured from ({h.origin[0]:.9g}, {h.origin[1]:.9g}, {h.origin[2]:.9g})")
    print(f"  header + index {f.index_bytes} bytes")
    if h.connectivity:
        c = h.source
        vt = f", {len(c.texcoords)} texture coordinates" if c.texcoords is not None else ", no texture coordinates"
        refinement = f"refinement step {h.refine_step:.3e}" if h.refine_step else "no refinement"
        if c.charts is not None:
            vt += f", {len(c.charts)} charts"
        if c.twins is not None:
            vt += f", {int(np.sum(c.twins != np.arange(c.vertices)))} vertices twinned along texture seams"
        if c.turned is not None:
            vt += f", {int(c.turned.sum())} faces the source winds the other way (decoded as it winds them)"
        twice = int(mesh.collapsed(c.faces).sum())
        if twice:
            vt += f", {twice} naming a vertex twice"
        print(f"  connectivity {len(h.connectivity)} bytes: {len(c.faces)} faces, uv on {c.uv_bits} bits{vt}; "
              f"{refinement}")  # fmt: skip
    if h.side:
        side = post.unpack_side(h.side, h.height, h.gof_count, h.charts)
        parts = [name for name, v in (("boundary map", side.boundary_map), ("a boundary map per chart", side.tile_maps),
                                      ("feature blocks", side.feature_blocks),
                                      ("smoothing limits", side.smoothing_limits)) if v is not None]  # fmt: skip
        print(f"  side information {len(h.side)} bytes: {', '.join(parts)}")
    for k, g in enumerate(f.gofs):
        last = g.breakpoints[-1] if g.breakpoints else (0, float("nan"))
        split = f" ({h.heads[k]} of geometry video)" if h.heads else ""
        print(f"  GOF {k:3d}: {g.frames:2d} frames, {g.length:9d} bytes{split} at {g.offset}, {len(g.breakpoints)} "
              f"breakpoints, the last at {last[0]} bytes leaving RMS {np.sqrt(last[1]):.3e}")  # fmt: skip
    return 0


def _steps(spec: str) -> tuple[str, ...]:
    try:
        return post.parse_steps(spec)
    except ValueError as e:
        raise SystemExit(f"geovideo: error: --post: {e}") from None


def _processor(f: GvsFile, spec: str | None, mesh: str, transform):
    """The post-processing ``--post`` asks for (``spec``), else ``post.default_steps`` of
    ``mesh``; a step asked for that the file has no side information for is noted and skipped."""
    steps = post.default_steps(mesh) if spec is None else _steps(spec)
    proc = post.processor(f.header, steps, transform)
    if spec is not None and proc is not None and set(proc.active) != set(steps):
        missing = ", ".join(s for s in steps if s not in proc.active)
        _say(f"note: {f.path} has no side information for {missing}; skipped")
    return proc


def _mesh(h, args, drawing: bool = False) -> str:
    """--mesh, or by default the source mesh where the file has one (``play.pick_mesh``)."""
    from geovideo.player.play import pick_mesh

    try:
        return pick_mesh(h, args.mesh, drawing)
    except ValueError as e:
        raise SystemExit(f"geovideo: error: {args.file}: {e}") from None


def cmd_decode(args) -> int:
    f = _open(args.file)
    h = f.header
    use_source = _mesh(h, args) == "source"
    fmt = args.format or decode.output_format(args.output)
    try:
        decode.check_output(args.output, fmt, use_source)
    except ValueError as e:
        raise SystemExit(f"geovideo: error: --format {fmt}: {e}") from None
    _below_index(f, args.bpv)
    if fmt == "pc2" and any(h.origin):
        _say(f"note: a PC2 holds float32, which rounds coordinates {h.reach:.3g} from 0 in steps of "
             f"{float(np.spacing(np.float32(h.reach))):.2g} (OBJ, PLY, USD and npz keep them)")  # fmt: skip
    t0 = time.perf_counter()
    transform = _transform(args.backend)
    proc = _processor(f, args.post, "source" if use_source else "grid", transform)
    d = decode.decode_file(f, decode.cuts(f, args.bpv, args.fraction), use_source, proc, transform)
    decode.save(d, args.output, fmt, h)
    what = " of the source mesh" if use_source else ""
    count = f"{len(d.positions)} frame" + ("" if len(d.positions) == 1 else "s")
    _say(f"wrote {args.output}: {count}{what} ({fmt}) from {d.nbytes} bytes "
         f"({h.bpv(d.nbytes):.3f} bpv) in {time.perf_counter() - t0:.2f} s")  # fmt: skip
    return 0


def cmd_eval(args) -> int:
    import json

    from geovideo.codec.eval import evaluate

    rates = args.bpv
    if args.plot:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise SystemExit("geovideo: error: --plot needs matplotlib: pip install 'geovideo[plot]'") from None
        _check_output_folder(args.plot)
    f = GvsFile(args.file)
    seq = mesh.load(args.meshes, f.header.frame_rate, args.animation)  # a glTF posed at the rate the file plays at
    if not f.complete:
        raise SystemExit(f"geovideo: error: {f.missing()}; eval needs the whole file")
    for bpv in rates:
        _below_index(f, bpv)
    which = None if args.frames == 0 else geometry_video.cut_frames(seq.frames, args.frames)
    floor = geometry_video.load(args.clip).frames if args.clip else None
    transform = _transform(args.backend)
    use_source = _mesh(f.header, args) == "source"
    proc = _processor(f, args.post, "source" if use_source else "grid", transform)
    t0 = time.perf_counter()
    points, floor_point = evaluate.rate_distortion(
        seq, f, rates, which, args.samples, transform, floor,
        progress=None if args.quiet else lambda m: _say(f"[{time.perf_counter() - t0:6.1f} s] {m}"), post=proc,
        source=use_source, workers=args.workers,
    )  # fmt: skip
    n = seq.frames if which is None else len(which)
    steps = ",".join(proc.active) if proc is not None else "none"
    print(f"{args.file} against {args.meshes} ({n} of {seq.frames} frames, {args.samples} samples per frame and side, "
          f"{'source mesh' if use_source else 'grid'}, post-processing: {steps})")  # fmt: skip
    print(f"{'bpv':>8} {'RMS fwd':>10} {'RMS bwd':>10} {'RMS':>10} {'% diag':>8} {'worst':>10}")
    for p in points + ([floor_point] if floor_point else []):
        label = f"{p.bpv:8.3f}" if p.bpv is not None else f"{'floor':>8}"
        print(f"{label} {p.rms_f:10.3e} {p.rms_b:10.3e} {p.rms:10.3e} {100 * p.rms_diag:8.4f} {p.worst_rms:10.3e}")
    if args.json:
        table = {"file": str(args.file), "meshes": str(args.meshes), "frames": n, "samples": args.samples,
                 "post": steps,
                 "rates": [p.as_dict() for p in points],
                 "floor": floor_point.as_dict() if floor_point else None}  # fmt: skip
        Path(args.json).write_text(json.dumps(table, indent=1))
    if args.plot:
        evaluate.plot(points, args.plot, Path(args.file).name, floor_point)
        _say(f"wrote {args.plot}")
    return 0
