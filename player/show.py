"""The commands that draw, play and serve: render, play, serve, demo (see ``commands`` for
the file verbs and the helpers both share)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from geovideo.codec import GvsFile, decode
from geovideo.codec import clip as clipmod
from geovideo.player.commands import _below_index, _held_frames, _mesh, _open, _say, _steps, _transform


def cmd_render(args) -> int:
    from geovideo.player import render

    f = _open(args.file)
    h = f.header
    if args.frame >= h.frames:
        raise SystemExit(f"geovideo: error: --frame must be in 0..{h.frames - 1}")
    if args.frame >= _held_frames(f):
        raise SystemExit(f"geovideo: error: frame {args.frame} is in GOF {args.frame // h.gof_size}, which the file "
                         "does not hold")  # fmt: skip
    k = args.frame // h.gof_size
    _below_index(f, args.bpv)
    n = decode.cuts(f, args.bpv)[k]
    if args.lod > h.spatial_levels:
        raise SystemExit(f"geovideo: error: --lod must be in 0..{h.spatial_levels} for this clip")
    use_source = _mesh(h, args, drawing=True) == "source"
    dec = clipmod.ClipDecoder(h, _transform(args.backend))
    ctx = render.headless_context()
    r = render.Renderer(ctx, args.width, args.height)
    t = args.frame - k * h.gof_size
    if use_source:
        positions, frames, _ = dec.decode_source(k, f.payload(k, n), lod=args.lod)
        r.upload_source(positions[t], h.source.faces, h.source.twins)
    else:
        frames, _ = dec.decode_gof(k, f.payload(k, n), lod=args.lod)
        r.upload(frames[t])
    camera = render.orbit_camera(h.bbox_min, h.bbox_max, args.azimuth, args.elevation, args.up)
    render.save_png(args.output, r.draw(camera, args.mode))
    what = f"the source mesh from a {frames.shape[1]}x{frames.shape[2]} grid" if use_source else (
        f"{frames.shape[1]}x{frames.shape[2]} grid")  # fmt: skip
    _say(f"wrote {args.output}: frame {args.frame} from {n} of GOF {k}'s {f.gofs[k].length} bytes, {args.mode}, {what}")
    return 0


def _without_smoothing(mesh: str | None, f: GvsFile | None) -> tuple[str, ...]:
    """The default post-processing where no OpenCL device runs: smoothing on the CPU (in C)
    takes about as long again as a GOF's decode, and playback falls behind. Said where the
    grid plays: asked for, or a file's default (a stream, ``f`` None, turns to the source
    mesh soon)."""
    from geovideo.player import play

    if mesh == "grid" or (f is not None and play.pick_mesh(f.header, mesh) == "grid"):
        _say("note: no OpenCL device here: the grid plays stitched, not smoothed (--post stitch,smooth asks for it)")
    return play.default_steps("source")


def cmd_play(args) -> int:
    from geovideo.player import play

    frames = args.frames if args.frames is not None else (48 if args.headless else 0)
    if frames < (1 if args.headless else 0):
        raise SystemExit("geovideo: error: --frames must be positive (0, in a window: until it is closed)")
    if args.skip_late and not args.headless:
        raise SystemExit("geovideo: error: --skip-late applies to --headless (a window always keeps the clock)")
    if args.bpv is not None and play.is_url(args.source):
        raise SystemExit("geovideo: error: --bpv applies to files; a URL is streamed at what the network allows")
    steps = _steps(args.post) if args.post is not None else None  # None: the player's default for what it draws
    if args.lod and steps:
        _say("note: post-processing works on full-size frames only; --lod plays without it")
        steps = ()
    f = None if play.is_url(args.source) else _open(args.source, unpack_source=False)  # the index, for what it holds
    if f is not None:
        _below_index(f, args.bpv)
    transform = _transform(args.backend)
    if steps is None and transform.queue is None and not args.lod:
        steps = _without_smoothing(args.mesh, f)
    t0 = time.perf_counter()
    common = dict(
        steps=steps, bpv=args.bpv, transform=transform, width=args.width, height=args.height,
        mode=args.mode, view=(args.azimuth, args.elevation, args.up), progress=None if args.quiet else _say,
        lod=args.lod, mesh=args.mesh,
    )  # fmt: skip
    if f is not None and f.holding() < len(f.gofs):  # it would loop into GOFs it lacks: play what it holds, once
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
        what = f"showed {stats.frames} frames (skipped {stats.skipped} that drawing left behind the clock)"
    if not stats.frames:
        _say(f"{what} in {time.perf_counter() - t0:.1f} s")
        return 0
    rate = f", {stats.frames_per_s:.1f} frames/s from the second on" if stats.frames > 2 else ""
    _say(f"{what} in {time.perf_counter() - t0:.1f} s: {stats.stalls} stalls ({stats.stall_s:.2f} s), "
         f"{stats.bpv:.3f} bpv shown{rate}, decode {np.median(stats.decode_s):.3f} s per GOF, "
         f"draw {np.median(stats.render_s) * 1e3:.0f} ms per frame (median)")  # fmt: skip
    return 0


def cmd_serve(args) -> int:
    import asyncio

    from geovideo.net.server import Server, serve, serve_processes
    from geovideo.net.shaping import Schedule, parse_rate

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


def cmd_demo(args) -> int:
    from geovideo.player import demo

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
