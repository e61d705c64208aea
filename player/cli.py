"""The ``geovideo`` command line: convert, encode, info, decode, eval, render, play, serve, demo.

Rendering and headless playback live in ``render.py`` and ``play.py``; the window front
end and the streaming demo are still to come, so ``demo`` runs an encode/decode round trip
on a built-in clip.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from geovideo.codec import clip as clipmod
from geovideo.codec import geometry_video, mesh, post, smooth
from geovideo.codec.container import GvsFile
from geovideo.codec.errors import FormatError, MeshError
from geovideo.net import StreamError

PLAY_KEYS = (
    "space pauses, left/right seek one GOF, W wireframe, S smoothing on/off, N normal colours, G source mesh or "
    "grid, Q or Esc quits; "
    "drag with the left button to orbit, the wheel zooms"
)
POST_HELP = (
    "post-processing after decoding, comma-separated: stitch (close the cut), smooth (adaptive directional "
    "Taubin smoothing), triangulate (stretch-adaptive index buffer); all; or none"
)


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _transform(name: str):
    if name == "numpy":
        return clipmod.NumpyTransform()
    if name == "opencl":
        from geovideo.codec.dwt_cl import OpenCLTransform

        return OpenCLTransform()
    return clipmod.default_transform()


def _size(text: str):
    """--size: a number or "auto"."""
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or auto, got {text!r}") from None


def _is_clip(path: str) -> bool:
    return path.lower().endswith(".npz")


def _convert(spec: str, args) -> tuple[geometry_video.GeometryVideo, mesh.Sequence]:
    """Load MESHES and turn them into a geometry video, with progress on stderr."""
    t0 = time.perf_counter()
    quiet = getattr(args, "quiet", False)
    say = (lambda msg: None) if quiet else (lambda msg: _say(f"[{time.perf_counter() - t0:6.1f} s] {msg}"))
    seq = mesh.load(spec, args.frame_rate)
    say(f"loaded {spec}: {seq.frames} frames")
    size = geometry_video.auto_size(seq.vertices.shape[1]) if args.size == "auto" else int(args.size)
    if args.size == "auto":
        say(f"grid size {size} for {seq.vertices.shape[1]} vertices (--size auto)")
    gv = geometry_video.convert(seq, size, cut_rounds=args.cut_rounds, progress=say)
    return gv, seq


def _report_remeshing(seq: mesh.Sequence, gv: geometry_video.GeometryVideo, count: int) -> None:
    if count <= 0:
        return
    which = geometry_video.cut_frames(seq.frames, count)
    t0 = time.perf_counter()
    tiles = gv.connectivity.charts if gv.connectivity is not None else None
    errs = geometry_video.remeshing_error(seq, gv.frames, which, tiles=tiles)
    worst = max(errs, key=lambda e: e.rms)
    mean = float(np.mean([e.rms for e in errs]))
    _say(f"remeshing error (RMS) over {len(which)} of {seq.frames} frames: mean {mean:.3e}, worst {worst.rms:.3e} "
         f"({100 * worst.rms / worst.diagonal:.4f}% of the diagonal), {time.perf_counter() - t0:.1f} s")  # fmt: skip


def cmd_convert(args) -> int:
    if not 1 <= args.gof <= 64:
        raise SystemExit("geovideo: error: --gof must be in 1..64")
    _check_frame_rate(args)
    _check_output_folder(args.output)
    t0 = time.perf_counter()
    gv, seq = _convert(args.meshes, args)
    gv.gof = args.gof
    geometry_video.save(args.output, gv)
    _say(f"wrote {args.output}: {gv.frames.shape[0]} frames of {gv.size}x{gv.size} in {time.perf_counter() - t0:.1f} s")
    _report_remeshing(seq, gv, args.check_frames)
    return 0


def check_encoding(args) -> None:
    """The encoding options (``encode``'s and ``batch``'s), checked before any work."""
    if not args.feature_threshold > 0:
        raise SystemExit("geovideo: error: --feature-threshold must be positive")
    if args.precision and not 4 <= args.precision <= 30:
        raise SystemExit("geovideo: error: --precision must be 0 or 4..30 bits")
    if args.max_bpv is not None and not args.max_bpv > 0:
        raise SystemExit("geovideo: error: --max-bpv must be a positive rate")
    if not 1 <= args.workers <= 256:
        raise SystemExit("geovideo: error: --workers must be in 1..256")
    _check_frame_rate(args)


def _check_frame_rate(args) -> None:
    if not 0 < args.frame_rate <= 1000:
        raise SystemExit(f"geovideo: error: --frame-rate must be in (0, 1000], got {args.frame_rate:g}")


def cmd_encode(args) -> int:
    check_encoding(args)
    _check_output_folder(args.output)
    t0 = time.perf_counter()
    data, frames, vertices = encode_bytes(args.source, args)
    Path(args.output).write_bytes(data)
    bpv = clipmod.bits_per_vertex(len(data), vertices, frames)
    _say(f"wrote {args.output}: {len(data)} bytes, {bpv:.3f} bpv, {time.perf_counter() - t0:.2f} s")
    return 0


def cmd_batch(args) -> int:
    from geovideo.player import batch

    check_encoding(args)
    return batch.run(args)


def encode_bytes(spec: str, args) -> tuple[bytes, int, int]:
    """What ``encode`` writes for MESHES or CLIP.npz ``spec`` with ``args``' options (``batch``
    runs it per clip): the .gvs bytes, the frames, and the vertices its bpv is counted against."""
    if _is_clip(spec):
        gv = geometry_video.load(spec)
    else:
        gv, _ = _convert(spec, args)
    frames, vertices = gv.frames, gv.vertices
    gof = args.gof or gv.gof or 16
    source = None
    multi = gv.connectivity is not None and gv.connectivity.charts is not None
    if multi and args.no_connectivity:
        raise ValueError(f"{spec} has {len(gv.connectivity.charts)} charts, whose layout travels in the "
                         "connectivity block: --no-connectivity cannot apply")  # fmt: skip
    if gv.connectivity is not None and not args.no_connectivity:
        source = clipmod.Source(gv.connectivity, gv.positions, args.precision or None)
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
    data = clipmod.encode_clip(
        frames, vertices=vertices, gof_size=gof, spatial_levels=args.spatial_levels,
        temporal_levels=args.temporal_levels, temporal_filter=args.temporal_filter, max_bpv=args.max_bpv,
        planes=args.planes,
        frame_rate=args.frame_rate, transform=_transform(args.backend), progress=None if args.quiet else _say,
        side=side, source=source, workers=args.workers,
    )  # fmt: skip
    return data, frames.shape[0], vertices or frames.shape[1] * frames.shape[2]


def _check_output_folder(output: str) -> None:
    """Refuse, before any work, an output file whose folder does not exist."""
    folder = Path(output).resolve().parent
    if not folder.is_dir():
        raise SystemExit(f"geovideo: error: {folder} does not exist (the folder of {output})")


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
    v = h.vertices or h.height * h.width
    print(f"{args.file}: {f.size} bytes, {clipmod.bits_per_vertex(f.size, v, h.frames):.3f} bpv")
    print(f"  frames {h.frames} at {h.frame_rate:g} fps, grid {h.height}x{h.width}, GOF {h.gof_size}, "
          f"{h.spatial_levels} spatial levels, along time " + (f"KLT ({len(h.temporal_basis)} bytes of basis)"
          if h.temporal_filter == "klt" else f"{h.temporal_levels} levels of {h.temporal_filter}"))  # fmt: skip
    print(f"  source vertices {h.vertices or 'unknown'}, quantization step {h.step:.3e}, diagonal {h.diagonal:.4g}")
    print(f"  header + index {f.index_bytes} bytes")
    if h.connectivity:
        c = h.source
        vt = f", {len(c.texcoords)} texture coordinates" if c.texcoords is not None else ", no texture coordinates"
        refinement = f"refinement step {h.refine_step:.3e}" if h.refine_step else "no refinement"
        if c.charts is not None:
            vt += f", {len(c.charts)} charts"
        if c.twins is not None:
            vt += f", {int(np.sum(c.twins != np.arange(c.vertices)))} vertices twinned along texture seams"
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


def _processor(f: GvsFile, steps: tuple[str, ...], transform):
    proc = post.processor(f.header, steps, transform)
    if proc is not None and set(proc.active) != set(steps):
        missing = ", ".join(s for s in steps if s not in proc.active)
        _say(f"note: {f.path} has no side information for {missing}; skipped")
    return proc


def _decode_all(f: GvsFile, cuts: list[int], backend: str, steps: tuple[str, ...] = ()):
    """All frames, and per GOF the index buffer when triangulating (else None)."""
    h = f.header
    transform = _transform(backend)
    dec = clipmod.ClipDecoder(h, transform)
    proc = _processor(f, steps, transform)
    out = np.empty((_held_frames(f), h.height, h.width, 3), dtype=np.float32)
    faces = []
    for k, n in enumerate(cuts[: f.holding()]):
        frames, _ = dec.decode_gof(k, f.payload(k, n), proc)
        out[k * h.gof_size : k * h.gof_size + len(frames)] = frames
        faces.append(proc.faces(frames) if proc is not None else None)
    return out, faces


def _decode_source(f: GvsFile, cuts: list[int], backend: str, steps: tuple[str, ...] = ()) -> np.ndarray:
    """``(T, V, 3) float32``: every frame at the source vertices."""
    h = f.header
    transform = _transform(backend)
    dec = clipmod.ClipDecoder(h, transform)
    proc = _processor(f, steps, transform)
    out = np.empty((_held_frames(f), h.vertices, 3), dtype=np.float32)
    for k, n in enumerate(cuts[: f.holding()]):
        positions, _, _ = dec.decode_source(k, f.payload(k, n), proc)
        out[k * h.gof_size : k * h.gof_size + len(positions)] = positions
    return out


def cmd_decode(args) -> int:
    f = _open(args.file)
    h = f.header
    _check_bpv(args)  # --fraction is checked in main, for every command
    use_source = _mesh(h, args) == "source"
    suffix = Path(args.output).suffix.lower()
    fmt = args.format or ("npz" if _is_clip(args.output) else "pc2" if suffix == ".pc2" else
                          "usd" if suffix in (".usd", ".usda", ".usdc") else "obj")  # fmt: skip
    if fmt in ("pc2", "usd") and not use_source:
        raise SystemExit(f"geovideo: error: --format {fmt} needs the source mesh (a point cache of the grid is not "
                         "a mesh)")  # fmt: skip
    if fmt == "usd" and suffix not in (".usd", ".usda", ".usdc"):
        raise SystemExit("geovideo: error: --format usd writes one file: name it OUT.usd, OUT.usda or OUT.usdc")
    if args.bpv is not None:
        cuts = clipmod.prefix_for_bpv(h, f.gofs, args.bpv, f.index_bytes)
    else:
        cuts = [int(g.length * args.fraction) for g in f.gofs]
    cuts = [min(c, held) for c, held in zip(cuts, f.held)]
    t0 = time.perf_counter()
    used = f.index_bytes + sum(cuts)
    frames = _held_frames(f)
    if use_source:
        _write_source(args.output, fmt, _decode_source(f, cuts, args.backend, _steps(args.post)), h)
        v = h.vertices
        _say(f"wrote {args.output}: {frames} frames of the source mesh ({fmt}) from {used} bytes "
             f"({clipmod.bits_per_vertex(used, v, h.frames):.3f} bpv) in {time.perf_counter() - t0:.2f} s")  # fmt: skip
        return 0
    out, faces = _decode_all(f, cuts, args.backend, _steps(args.post))
    if fmt == "npz":
        np.savez(args.output, frames=out, vertices=np.int64(h.vertices))
    else:
        folder = Path(args.output)
        folder.mkdir(parents=True, exist_ok=True)
        write = mesh.write_obj if fmt == "obj" else mesh.write_ply
        for t in range(frames):
            tri = post.frame_faces(out[t], faces[t // h.gof_size], h.chart_labels)
            write(folder / f"frame_{t + 1:04d}.{fmt}", out[t].reshape(-1, 3), tri)
    v = h.vertices or h.height * h.width
    _say(f"wrote {args.output}: {frames} frames ({fmt}) from {used} bytes "
         f"({clipmod.bits_per_vertex(used, v, h.frames):.3f} bpv) in {time.perf_counter() - t0:.2f} s")  # fmt: skip
    return 0


def _write_source(output: str, fmt: str, positions: np.ndarray, h) -> None:
    """The source mesh's frames ``positions (T, V, 3)``: one OBJ (with the source's vt) or PLY
    per frame in the folder ``output``, one PC2 point cache, or an npz of 'positions' and
    'faces'."""
    conn = h.source
    if fmt == "pc2":
        mesh.write_pc2(output, positions, 0.0, 1.0)
        return
    if fmt == "usd":
        from geovideo.codec import formats

        formats.write_usd(output, positions, conn.faces, h.frame_rate, conn.texcoords, conn.corner_texcoords)
        return
    if fmt == "npz":
        np.savez(output, positions=positions, faces=conn.faces)
        return
    folder = Path(output)
    folder.mkdir(parents=True, exist_ok=True)
    for t in range(len(positions)):
        path = folder / f"frame_{t + 1:04d}.{fmt}"
        if fmt == "obj":
            mesh.write_obj(path, positions[t], conn.faces, conn.texcoords, conn.corner_texcoords)
        else:
            mesh.write_ply(path, positions[t], conn.faces)


def cmd_eval(args) -> int:
    import json

    from geovideo.codec import evaluate

    try:
        rates = [float(r) for r in args.bpv.split(",") if r.strip()]
    except ValueError:
        raise SystemExit(f"geovideo: error: --bpv takes numbers separated by commas, got {args.bpv!r}") from None
    if not rates or min(rates) <= 0:
        raise SystemExit("geovideo: error: --bpv needs one or more positive rates")
    if args.samples < 100 or args.frames < 0:
        raise SystemExit("geovideo: error: --samples must be at least 100 and --frames at least 0")
    if args.plot:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise SystemExit("geovideo: error: --plot needs matplotlib: pip install 'geovideo[plot]'") from None
        _check_output_folder(args.plot)
    f = GvsFile(args.file)
    seq = mesh.load(args.meshes, f.header.frame_rate)  # a glTF is posed at the rate the file plays at
    if not f.complete:
        raise SystemExit(f"geovideo: error: {f.missing()}; eval needs the whole file")
    which = None if args.frames == 0 else geometry_video.cut_frames(seq.frames, args.frames)
    floor = geometry_video.load(args.clip).frames if args.clip else None
    transform = _transform(args.backend)
    proc = _processor(f, _steps(args.post), transform)
    use_source = _mesh(f.header, args) == "source"
    t0 = time.perf_counter()
    points, floor_point = evaluate.rate_distortion(
        seq, f, rates, which, args.samples, transform, floor,
        progress=None if args.quiet else lambda m: _say(f"[{time.perf_counter() - t0:6.1f} s] {m}"), post=proc,
        source=use_source,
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


def cmd_demo(args) -> int:
    from geovideo.player import demo

    if not (1 <= args.seconds <= 600 and 2 <= args.frames <= 1024 and 8 <= args.size <= 1024):
        raise SystemExit("geovideo: error: --seconds must be in 1..600, --frames in 2..1024, --size in 8..1024")
    _check_view(args)
    t0 = time.perf_counter()

    def say(msg: str) -> None:
        if not args.quiet:
            _say(f"[{time.perf_counter() - t0:6.1f} s] {msg}")

    opt = demo.Options(
        frames=args.frames, subdivisions=args.subdivisions, size=args.size, cut_rounds=args.cut_rounds,
        seconds=args.seconds, out=Path(args.out) if args.out else None, window=not args.headless,
        width=args.width, height=args.height, mode=args.mode, view=(args.azimuth, args.elevation, args.up),
        samples=args.samples, transform=_transform(args.backend),
    )  # fmt: skip
    summary = demo.run(opt, say)
    print(demo.report(summary))
    if args.json:
        import json

        Path(args.json).write_text(json.dumps(summary, indent=1))
    say("done")
    return 0


def _mesh(h, args, drawing: bool = False) -> str:
    """--mesh, or by default the source mesh where the file has one (``play.pick_mesh``)."""
    from geovideo.player.play import pick_mesh

    try:
        return pick_mesh(h, args.mesh, drawing)
    except ValueError as e:
        raise SystemExit(f"geovideo: error: {args.file}: {e}") from None


def _check_bpv(args) -> None:
    """--bpv, where given, must be a positive finite rate (checked before any work)."""
    if args.bpv is not None and not 0 < args.bpv < float("inf"):
        raise SystemExit(f"geovideo: error: --bpv must be a positive rate, got {args.bpv:g}")


def _check_view(args) -> None:
    if not (16 <= args.width <= 8192 and 16 <= args.height <= 8192):
        raise SystemExit("geovideo: error: --width and --height must be in 16..8192")


def cmd_render(args) -> int:
    from geovideo.player import render

    f = _open(args.file)
    h = f.header
    if not 0 <= args.frame < h.frames:
        raise SystemExit(f"geovideo: error: --frame must be in 0..{h.frames - 1}")
    if args.frame >= _held_frames(f):
        raise SystemExit(f"geovideo: error: frame {args.frame} is in GOF {args.frame // h.gof_size}, which the file "
                         "does not hold")  # fmt: skip
    _check_view(args)
    k = args.frame // h.gof_size
    _check_bpv(args)
    if args.bpv is not None:
        n = clipmod.prefix_for_bpv(h, f.gofs, args.bpv, f.index_bytes)[k]
    else:
        n = f.gofs[k].length
    n = min(n, f.held[k])
    _check_lod(args, h)
    use_source = _mesh(h, args, drawing=True) == "source"
    dec = clipmod.ClipDecoder(h, _transform(args.backend))
    ctx = render.headless_context()
    r = render.Renderer(ctx, args.width, args.height)
    t = args.frame - k * h.gof_size
    if use_source:
        frames, offsets, _ = dec.decode_source_parts(k, f.payload(k, n), lod=args.lod)
        r.upload_source(frames[t], h.source.uv, h.source.faces, None if offsets is None else offsets[t])
    else:
        frames, _ = dec.decode_gof(k, f.payload(k, n), lod=args.lod)
        r.upload(frames[t])
    camera = render.orbit_camera(h.bbox_min, h.bbox_max, args.azimuth, args.elevation, args.up)
    render.save_png(args.output, r.draw(camera, args.mode))
    what = f"the source mesh from a {frames.shape[1]}x{frames.shape[2]} grid" if use_source else (
        f"{frames.shape[1]}x{frames.shape[2]} grid")  # fmt: skip
    _say(f"wrote {args.output}: frame {args.frame} from {n} of GOF {k}'s {f.gofs[k].length} bytes, {args.mode}, {what}")
    return 0


def _check_lod(args, h) -> None:
    if not 0 <= args.lod <= h.spatial_levels:
        raise SystemExit(f"geovideo: error: --lod must be in 0..{h.spatial_levels} for this clip")


def cmd_play(args) -> int:
    from geovideo.player import play

    frames = args.frames if args.frames is not None else (48 if args.headless else 0)
    if frames < (1 if args.headless else 0):
        raise SystemExit("geovideo: error: --frames must be positive (0, in a window: until it is closed)")
    _check_view(args)
    _check_bpv(args)
    if args.skip_late and not args.headless:
        raise SystemExit("geovideo: error: --skip-late applies to --headless (a window always keeps the clock)")
    if args.bpv is not None and play.is_url(args.source):
        raise SystemExit("geovideo: error: --bpv applies to files; a URL is streamed at what the network allows")
    if not 0 <= args.lod <= 8:
        raise SystemExit("geovideo: error: --lod must be in 0..8")
    steps = _steps(args.post) if args.post is not None else None  # None: the player's default for what it draws
    if args.lod and steps:
        _say("note: post-processing works on full-size frames only; --lod plays without it")
        steps = ()
    t0 = time.perf_counter()
    common = dict(
        steps=steps, bpv=args.bpv, transform=_transform(args.backend), width=args.width, height=args.height,
        mode=args.mode, view=(args.azimuth, args.elevation, args.up), progress=None if args.quiet else _say,
        lod=args.lod, mesh=args.mesh,
    )  # fmt: skip
    if not play.is_url(args.source):  # the player opens it again: here only the index, for what it holds
        f = _open(args.source, unpack_source=False)
        if f.holding() < len(f.gofs):  # the clip would loop into GOFs it lacks: play what it holds, once
            frames = min(frames, _held_frames(f)) if frames else _held_frames(f)
            _say(f"note: playing the {_held_frames(f)} frames it holds, once")
    if args.headless:
        stats = play.play(args.source, Path(args.out), frames, skip_late=args.skip_late, **common)
        what = f"wrote {stats.frames} frames to {args.out}"
        if stats.skipped:
            what += f" (skipped {stats.skipped} that drawing left behind the clock, as --skip-late asks)"
    else:
        from geovideo.player import window

        try:
            stats = window.run(args.source, frames, screenshot=args.screenshot, **common)
        except window.DisplayError as e:
            raise SystemExit(f"geovideo: error: {e}") from None
        what = f"showed {stats.frames} frames"
    if not stats.frames:
        _say(f"{what} in {time.perf_counter() - t0:.1f} s")
        return 0
    _say(f"{what} in {time.perf_counter() - t0:.1f} s: {stats.stalls} stalls ({stats.stall_s:.2f} s), "
         f"{stats.bpv:.3f} bpv shown, decode {np.median(stats.decode_s):.3f} s per GOF, "
         f"draw {np.median(stats.render_s) * 1e3:.0f} ms per frame (median)")  # fmt: skip
    return 0


def cmd_serve(args) -> int:
    import asyncio

    from geovideo.net.server import Server, serve, serve_processes
    from geovideo.net.shaping import Schedule, parse_rate

    if not 1 <= args.workers <= 256:
        raise SystemExit("geovideo: error: --workers must be in 1..256")

    if args.trace:
        schedule = Schedule.parse(Path(args.trace).read_text(), args.trace)
    else:
        schedule = Schedule.constant(parse_rate(args.rate)) if args.rate else None
    server = Server(args.dir, schedule, args.latency / 1000, log=_say if args.access_log else None)
    shaping = f", rate {args.rate}" if args.rate else (f", trace {args.trace}" if args.trace else "")

    def ready(port):
        _say(f"serving {args.dir} on http://{args.host}:{port}/{shaping} (Ctrl-C stops)")

    try:
        if args.workers > 1:
            serve_processes(server, args.host, args.port, args.workers, ready)
        else:
            asyncio.run(serve(server, args.host, args.port, ready))
    except KeyboardInterrupt:
        pass
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="geovideo", description="Geometry-video codec for animated meshes.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    backend = dict(
        choices=["auto", "opencl", "numpy"],
        default="auto",
        help="wavelet transform: OpenCL (device from GEOVIDEO_CL_DEVICE) or the numpy reference",
    )

    meshes_help = (
        "MESHES: a folder or glob of OBJ frames (natural order), an OBJ whose sibling .pc2 holds the frames, a glTF "
        "2.0 file (.glb/.gltf: every mesh of the scene, morph targets and skins posed at --frame-rate; needs "
        "geovideo[gltf]) or a USD file (.usd/.usda/.usdc: every UsdGeomMesh at its points' time samples; needs "
        "geovideo[usd]). Several parts, handles and faces that collapse in some frames are fine."
    )
    frame_rate = dict(
        type=float, default=30.0,
        help="frames per second: the rate a glTF animation is sampled at, and the playback rate an encode stores "
        "(default 30)",
    )  # fmt: skip

    def conversion(parser):
        parser.add_argument(
            "--size", type=_size, default="auto",
            help="geometry image size N, 8..4096, or auto (the default): the smallest power of two with N^2 >= 4 x "
            "the mesh's vertices, 64..512, so that the grid follows the mesh",
        )  # fmt: skip
        parser.add_argument(
            "--cut-rounds", type=int, default=8, help="paths the cut search may add to the initial cut (default 8)"
        )
        parser.add_argument("--frame-rate", **frame_rate)

    c = sub.add_parser("convert", help="turn a mesh sequence into a geometry video (CLIP.npz)", description=meshes_help)
    c.add_argument("meshes", help="MESHES (see above)")
    c.add_argument("-o", "--output", required=True, help="CLIP.npz to write (frames, partners, features)")
    conversion(c)
    c.add_argument("--gof", type=int, default=16, help="frames per GOF stored for the encoder, 1..64 (default 16)")
    c.add_argument(
        "--check-frames", type=int, default=3,
        help="frames (evenly spaced) whose remeshing error is reported at the end; 0 skips it (default 3)",
    )  # fmt: skip
    c.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    c.set_defaults(func=cmd_convert)

    def encoding(parser):
        """The options of an encode (``encode``'s and ``batch``'s)."""
        parser.add_argument(
            "--max-bpv", type=float, default=None, help="cap the whole file at B bits per vertex per frame"
        )
        parser.add_argument(
            "--workers", type=int, default=len(os.sched_getaffinity(0)),
            help="threads that code GOFs and their refinement candidates side by side; the file is the same for any "
            "number (default: the cores this process may use)",
        )  # fmt: skip
        parser.add_argument(
            "--gof", type=int, default=None,
            help="frames per group of frames, 1..64 (default: the clip's, or 16). For storage rather than streaming, "
            "--gof 48 needs far fewer bits at equal RMS (a gallop's whole cycle fits; tests/bench/rd.py --gof 48), at "
            "the cost of 48-frame random access and 3x the player's memory per GOF",
        )  # fmt: skip
        parser.add_argument(
            "--spatial-levels", type=int, default=None,
            help=f"CDF 9/7 levels in space (default {clipmod.DEFAULT_SPATIAL_LEVELS}, fewer on grids under 256^2 so "
            "that the coarsest band keeps 4 x 4; the paper's 4 need more bits at equal RMS: tests/bench/rd.py "
            "--spatial-levels 4)",
        )  # fmt: skip
        parser.add_argument(
            "--temporal-levels", type=int, default=4,
            help="wavelet levels along time for --temporal-filter cdf97 or haar (default 4; the KLT has none)",
        )  # fmt: skip
        parser.add_argument(
            "--temporal-filter", choices=("klt", "cdf97", "haar"), default="klt",
            help="the transform along time: klt (default; ours: the clip's own Karhunen-Loeve basis, stored in the "
            "header), cdf97 (ours) or haar (the paper's). klt needs the fewest bits at equal RMS, then cdf97, then "
            "haar (tests/bench/rd.py --methods ours-cdf97,ours-haar)",
        )  # fmt: skip
        parser.add_argument(
            "--planes",
            type=int,
            default=clipmod.DEFAULT_PLANES,
            help=f"bit-planes below the largest coefficient (default {clipmod.DEFAULT_PLANES})",
        )
        parser.add_argument(
            "--precision", type=int, default=clipmod.DEFAULT_PRECISION,
            help="the full stream keeps every source vertex within the bounding box's diagonal / 2^BITS: a refinement "
            f"layer after each GOF's geometry video codes what it leaves (default {clipmod.DEFAULT_PRECISION}; "
            "0: no refinement, the file decodes no closer than the geometry video's own floor)",
        )  # fmt: skip
        parser.add_argument(
            "--no-connectivity", action="store_true",
            help="leave out the source mesh (faces, uv, vt) and the refinement: the file decodes to the grid only",
        )  # fmt: skip
        parser.add_argument(
            "--no-side-info", action="store_true",
            help="leave out the post-processing's side information (boundary maps and feature blocks)",
        )  # fmt: skip
        parser.add_argument(
            "--feature-threshold", type=float, default=smooth.THRESHOLD,
            help="4x4 blocks whose feature content exceeds this many times the mean block's are not smoothed "
            f"(default {smooth.THRESHOLD:g})",
        )  # fmt: skip
        conversion(parser)
        parser.add_argument("--backend", **backend)
        parser.add_argument("-q", "--quiet", action="store_true", help="no progress output")

    e = sub.add_parser(
        "encode", help="encode MESHES or a geometry video (CLIP.npz) into a .gvs file", description=meshes_help
    )
    e.add_argument("source", help="MESHES, or CLIP.npz: float32 'frames' (T, N, N, 3), optional 'vertices'")
    e.add_argument("-o", "--output", required=True, help="the .gvs file to write")
    encoding(e)
    e.set_defaults(func=cmd_encode)

    bt = sub.add_parser(
        "batch", help="encode a library of clips, each a task, here or on a Dask cluster; resumable",
        description=meshes_help,
    )  # fmt: skip
    bt.add_argument(
        "clips", nargs="+", help="one or more: a MANIFEST (a .txt of MESHES or CLIP.npz, one per line), a GLOB, a clip"
    )
    bt.add_argument("-o", "--output", required=True, help="the folder for NAME.gvs, one per clip; finished ones are "
                    "skipped, so a stopped batch goes on where it stopped")  # fmt: skip
    bt.add_argument(
        "--scheduler", default=None,
        help="a running Dask scheduler's address (e.g. tcp://host:8786): each clip a task on its cluster, whose "
        "workers must see the clips (needs geovideo[cluster]); default: here, one clip after another",
    )  # fmt: skip
    encoding(bt)
    bt.set_defaults(func=cmd_batch)

    i = sub.add_parser("info", help="print a .gvs file's header and index")
    i.add_argument("file")
    i.set_defaults(func=cmd_info)

    d = sub.add_parser("decode", help="decode a .gvs file (or a prefix of each GOF) into meshes or a .npz")
    d.add_argument("file")
    d.add_argument("-o", "--output", required=True,
                   help="a folder for one mesh per frame, OUT.npz, OUT.pc2 or OUT.usd[a|c]")  # fmt: skip
    d.add_argument(
        "--mesh", choices=["source", "grid"], default=None,
        help="source: the source's own mesh (its vertex order, faces and vt), positions from the geometry video "
        "and its refinement; grid: the N x N geometry image as a mesh (default: source when the file carries the "
        "connectivity, else grid)",
    )  # fmt: skip
    d.add_argument(
        "--format", choices=["obj", "ply", "npz", "pc2", "usd"], default=None,
        help="obj or ply: one mesh per frame (a grid's quads split on the shorter diagonal, or triangulated, see "
        "--post); npz: float32 'positions' and 'faces' of the source, or 'frames' of the grid; pc2: one point "
        "cache of the source's frames, as Blender and 3ds Max read it; usd: one stage (.usd/.usda/.usdc) whose "
        "mesh has the source's frames as time samples, needs geovideo[usd] (default: from the output's "
        "extension, else obj)",
    )  # fmt: skip
    d.add_argument("--post", default="none", help=POST_HELP + " (default none)")
    rate = d.add_mutually_exclusive_group()
    rate.add_argument("--bpv", type=float, default=None, help="decode only as many bytes as B bits per vertex")
    rate.add_argument("--fraction", type=float, default=1.0, help="decode this fraction of each GOF (default 1)")
    d.add_argument("--backend", **backend)
    d.set_defaults(func=cmd_decode)

    x = sub.add_parser(
        "eval", help="rate-distortion of a .gvs file against its meshes: RMS per rate", description=meshes_help
    )
    x.add_argument("meshes", help="MESHES the file was made from")
    x.add_argument("file", help="the .gvs file")
    x.add_argument("--bpv", default="0.5,1,2,4", help="rates to decode at, comma-separated (default 0.5,1,2,4)")
    x.add_argument("--frames", type=int, default=0, help="evaluate K evenly spaced frames only (default 0: all)")
    x.add_argument("--samples", type=int, default=100_000, help="surface samples per frame and side (default 100000)")
    x.add_argument("--clip", default=None, help="CLIP.npz the file was encoded from: adds the remeshing floor")
    x.add_argument("--post", default="none", help=POST_HELP + " (default none)")
    x.add_argument(
        "--mesh", choices=["source", "grid"], default=None,
        help="measure the source mesh a decoder returns, or the grid (default: source when the file has one)",
    )  # fmt: skip
    x.add_argument("--json", default=None, help="write the table as JSON")
    x.add_argument("--plot", default=None, help="draw RMS against bpv (log-log) into this PNG (needs matplotlib)")
    x.add_argument("--backend", **backend)
    x.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    x.set_defaults(func=cmd_eval)

    from geovideo.player.demo import HIGH_BPV, LOW_BPV

    demo_bpv = (HIGH_BPV, LOW_BPV)

    def view(parser, width, height, up="y"):  # what render, play and demo draw, and from where
        parser.add_argument("--width", type=int, default=width, help=f"image width (default {width})")
        parser.add_argument("--height", type=int, default=height, help=f"image height (default {height})")
        parser.add_argument("--mode", choices=["shaded", "normals", "wireframe"], default="shaded", help="shading")
        parser.add_argument(
            "--azimuth", type=float, default=30.0, help="camera azimuth about the up axis, degrees (default 30)"
        )
        parser.add_argument("--elevation", type=float, default=20.0, help="camera elevation, degrees (default 20)")
        parser.add_argument(
            "--up", choices=["x", "y", "z"], default=up,
            help=f"the clip's up axis (default {up}" + ("; OBJ sequences are most often y-up)" if up == "y" else ")"),
        )  # fmt: skip

    r = sub.add_parser("render", help="render one frame of a .gvs file to a PNG (headless, through EGL)")
    r.add_argument("file", help="the .gvs file")
    r.add_argument("--frame", type=int, default=0, help="frame K, counted from 0 (default 0)")
    r.add_argument("-o", "--output", required=True, help="FRAME.png to write")
    r.add_argument("--bpv", type=float, default=None, help="decode only the prefix of B bits per vertex (default: all)")
    r.add_argument("--lod", type=int, default=0, help="level of detail: 0 full size, 1 N/2, 2 N/4... (default 0)")
    r.add_argument(
        "--mesh", choices=["source", "grid"], default=None,
        help="draw the source mesh (its faces, positions sampled from the geometry image plus the refinement) or "
        "the N x N grid (default: source when the file carries the connectivity)",
    )  # fmt: skip
    view(r, 800, 600)
    r.add_argument("--backend", **backend)
    r.set_defaults(func=cmd_render)

    y = sub.add_parser(
        "play", help="play a .gvs file or URL in a window (glfw), or headless into PNG frames",
        description="In the window: " + PLAY_KEYS + ". The title shows frames drawn per second, the bpv of the "
        "GOF on screen and the seconds buffered.",
    )  # fmt: skip
    y.add_argument("source", help="a .gvs file, or an http:// URL served by 'geovideo serve' (streamed with ABR)")
    y.add_argument("--headless", action="store_true", help="no window: render offscreen (EGL) and write PNG frames")
    y.add_argument(
        "--frames", type=int, default=None,
        help="frames to show (the clip loops); default 48 headless, and in a window 0: until it is closed",
    )  # fmt: skip
    y.add_argument("--out", default="frames", help="headless: folder for frame_NNNN.png (default ./frames)")
    y.add_argument(
        "--skip-late", action="store_true",
        help="headless, streaming: drop the frames drawing left behind the clock, as a window does (default: write "
        "every frame asked for, late ones late); the summary counts them",
    )  # fmt: skip
    y.add_argument("--screenshot", default=None, help="window: save the last picture drawn to this PNG")
    y.add_argument("--bpv", type=float, default=None, help="a file only: play the prefix of B bits per vertex")
    y.add_argument(
        "--post", default=None,
        help=POST_HELP + " (default: stitch for the source mesh, stitch,smooth for the grid; none with --lod)",
    )  # fmt: skip
    y.add_argument(
        "--mesh", choices=["source", "grid"], default=None,
        help="draw the source mesh (positions sampled from the geometry image, plus the refinement as it arrives) "
        "or the N x N grid; G toggles in the window (default: source when the file carries the connectivity)",
    )  # fmt: skip
    y.add_argument(
        "--lod", type=int, default=0,
        help="level of detail: 0 full size, 1 half (N/2), 2 a quarter...; the coarse frames come from the wavelet "
        "low band (no finest-level synthesis, no post-processing, a quarter of the vertices per level)",
    )  # fmt: skip
    view(y, 640, 480)
    y.add_argument("--backend", **backend)
    y.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    y.set_defaults(func=cmd_play)

    v = sub.add_parser("serve", help="serve a folder of .gvs files over HTTP with byte ranges and shaping")
    v.add_argument("dir", help="the folder; nothing outside it is ever served")
    v.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    v.add_argument("--port", type=int, default=8000, help="port (default 8000; 0 picks a free one)")
    shape = v.add_mutually_exclusive_group()
    shape.add_argument("--rate", help="pace every connection at this rate, e.g. 4Mbit or 500kbit")
    shape.add_argument("--trace", help="pace by a bandwidth trace: lines 'SECONDS RATE' (see geovideo.net.shaping)")
    v.add_argument("--latency", type=float, default=0.0, help="milliseconds added before each response")
    v.add_argument(
        "--workers", type=int, default=1,
        help="serving processes sharing the port, each with its own event loop (default 1; one per core "
        "serves many clients faster); a shaped connection is paced within its process",
    )  # fmt: skip
    v.add_argument(
        "--access-log", action="store_true",
        help="log each request on stderr: client, request line, status, bytes, Range, seconds (default off)",
    )  # fmt: skip
    v.set_defaults(func=cmd_serve)

    m = sub.add_parser(
        "demo", help="synthetic animation -> geometry video -> encode -> stream through a bandwidth drop -> play",
        description="The built-in galloping creature is converted, encoded, served on 127.0.0.1 through a "
        f"bandwidth trace ({demo_bpv[0]:g} bpv, then {demo_bpv[1]:g}, then {demo_bpv[0]:g} again, a third of the "
        "time each) and played as it streams: in a window where a display exists, else as PNG frames. Then a "
        "summary: frames shown, bpv per GOF, stalls, the surface error of what was shown and the remeshing error.",
    )  # fmt: skip
    m.add_argument("--frames", type=int, default=32, help="frames of the synthetic creature (default 32)")
    m.add_argument(
        "--subdivisions", type=int, default=5, help="icosphere subdivisions of its mesh (default 5: 10242 vertices)"
    )
    m.add_argument("--size", type=int, default=128, help="geometry image size N (default 128)")
    m.add_argument("--cut-rounds", type=int, default=6, help="cut search rounds (default 6)")
    m.add_argument("--seconds", type=float, default=9.0, help="seconds played, the clip looping (default 9)")
    m.add_argument("--headless", action="store_true", help="no window even where a display exists: PNG frames")
    m.add_argument("--out", default=None, help="headless: folder for the PNG frames (default ./demo-frames)")
    m.add_argument("--json", default=None, help="also write the summary as JSON")
    m.add_argument("--samples", type=int, default=20_000, help="surface samples per frame and side (default 20000)")
    view(m, 640, 480, up="z")  # the synthetic creature stands on z
    m.add_argument("--backend", **backend)
    m.add_argument("-q", "--quiet", action="store_true", help="no progress output (the summary is still printed)")
    m.set_defaults(func=cmd_demo)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "fraction", None) is not None and not 0 <= args.fraction <= 1:
        raise SystemExit("geovideo: error: --fraction must be in [0, 1]")
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("geovideo: interrupted", file=sys.stderr)
        return 130
    except StreamError as e:
        print(f"geovideo: error: {e}", file=sys.stderr)
        return 2
    except FormatError as e:
        print(f"geovideo: error: malformed stream: {e}", file=sys.stderr)
        return 2
    except MeshError as e:
        print(f"geovideo: error: {e}", file=sys.stderr)
        return 2
    except (ValueError, OSError) as e:
        print(f"geovideo: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
