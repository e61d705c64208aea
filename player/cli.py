"""The ``geovideo`` command line. Subcommands: encode, info, decode, serve, demo.

Mesh input and output (convert, eval), playback (play) and rendering come with their own
modules; until then ``demo`` runs an encode/decode round trip on a built-in clip.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from geovideo.codec import clip as clipmod
from geovideo.codec import synthetic
from geovideo.codec.container import GvsFile, header_length
from geovideo.codec.errors import FormatError


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _transform(name: str):
    if name == "numpy":
        return clipmod.NumpyTransform()
    if name == "opencl":
        from geovideo.codec.dwt_cl import OpenCLTransform

        return OpenCLTransform()
    return clipmod.default_transform()


def _load_clip(path: Path) -> tuple[np.ndarray, int]:
    """``frames (T, N, N, 3)`` and the source vertex count (0 if absent) from a .npz."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if "frames" not in z:
                raise SystemExit(f"geovideo: error: {path} has no 'frames' array")
            frames = np.asarray(z["frames"], dtype=np.float32)
            vertices = int(z["vertices"]) if "vertices" in z else 0
    except (OSError, ValueError) as e:
        raise SystemExit(f"geovideo: error: cannot read {path}: {e}") from None
    if frames.ndim != 4 or frames.shape[-1] != 3 or 0 in frames.shape:
        raise SystemExit(f"geovideo: error: 'frames' must be (T, H, W, 3), got {frames.shape}")
    return frames, vertices


def cmd_encode(args) -> int:
    frames, vertices = _load_clip(Path(args.clip))
    t0 = time.perf_counter()
    data = clipmod.encode_clip(
        frames, vertices=vertices, gof_size=args.gof, spatial_levels=args.spatial_levels,
        temporal_levels=args.temporal_levels, max_bpv=args.max_bpv, planes=args.planes,
        frame_rate=args.frame_rate, transform=_transform(args.backend), progress=None if args.quiet else _say,
    )  # fmt: skip
    Path(args.output).write_bytes(data)
    v = vertices or frames.shape[1] * frames.shape[2]
    bpv = clipmod.bits_per_vertex(len(data), v, frames.shape[0])
    _say(f"wrote {args.output}: {len(data)} bytes, {bpv:.3f} bpv, {time.perf_counter() - t0:.2f} s")
    return 0


def cmd_info(args) -> int:
    f = GvsFile(args.file)
    h = f.header
    v = h.vertices or h.height * h.width
    print(f"{args.file}: {f.size} bytes, {clipmod.bits_per_vertex(f.size, v, h.frames):.3f} bpv")
    print(f"  frames {h.frames} at {h.frame_rate:g} fps, grid {h.height}x{h.width}, GOF {h.gof_size}, "
          f"levels {h.spatial_levels} spatial / {h.temporal_levels} temporal")  # fmt: skip
    print(f"  source vertices {h.vertices or 'unknown'}, quantization step {h.step:.3e}, diagonal {h.diagonal:.4g}")
    print(f"  header + index {f.index_bytes} bytes")
    for k, g in enumerate(f.gofs):
        last = g.breakpoints[-1] if g.breakpoints else (0, float("nan"))
        print(f"  GOF {k:3d}: {g.frames:2d} frames, {g.length:9d} bytes at {g.offset}, {len(g.breakpoints)} "
              f"breakpoints, the last at {last[0]} bytes leaving RMS {np.sqrt(last[1]):.3e}")  # fmt: skip
    return 0


def cmd_decode(args) -> int:
    f = GvsFile(args.file)
    h = f.header
    if args.bpv is not None:
        cuts = clipmod.prefix_for_bpv(h, f.gofs, args.bpv, f.index_bytes)
    else:
        cuts = [int(g.length * args.fraction) for g in f.gofs]
    dec = clipmod.ClipDecoder(h, _transform(args.backend))
    out = np.empty((h.frames, h.height, h.width, 3), dtype=np.float32)
    t0 = time.perf_counter()
    for k, n in enumerate(cuts):
        frames, _ = dec.decode_gof(k, f.payload(k, n))
        out[k * h.gof_size : k * h.gof_size + len(frames)] = frames
    used = f.index_bytes + sum(cuts)
    np.savez(args.output, frames=out, vertices=np.int64(h.vertices))
    v = h.vertices or h.height * h.width
    _say(f"wrote {args.output}: {h.frames} frames from {used} bytes "
         f"({clipmod.bits_per_vertex(used, v, h.frames):.3f} bpv) in {time.perf_counter() - t0:.2f} s")  # fmt: skip
    return 0


def cmd_demo(args) -> int:
    frames = synthetic.wobbling_sphere(args.frames, args.size)
    T, N = frames.shape[0], frames.shape[1]
    _say(f"demo: synthetic clip, {T} frames of {N}x{N} (the mesh, streaming and player stages are not built yet)")
    t0 = time.perf_counter()
    transform = _transform(args.backend)
    data = clipmod.encode_clip(frames, transform=transform)
    _say(f"encoded {len(data)} bytes in {time.perf_counter() - t0:.2f} s with the {transform.name} transform")
    from geovideo.codec.container import parse

    header, gofs = parse(data[: header_length(data)], len(data))
    dec = clipmod.ClipDecoder(header, transform)
    diag = header.diagonal
    print(f"{'bpv':>8} {'bytes':>9} {'RMS error':>10} {'% diag':>8}")
    for bpv in (0.05, 0.1, 0.25, 0.5, 1, 2, 4, 8):
        cuts = clipmod.prefix_for_bpv(header, gofs, bpv, header_length(data))
        err, used = 0.0, header_length(data) + sum(cuts)
        for k, (g, n) in enumerate(zip(gofs, cuts)):
            rec, _ = dec.decode_gof(k, data[g.offset : g.offset + n])
            ref = frames[k * header.gof_size : k * header.gof_size + g.frames]
            err += float(np.sum((rec.astype(np.float64) - ref) ** 2))
        rms = np.sqrt(err / frames.size)
        real = clipmod.bits_per_vertex(used, N * N, T)
        print(f"{real:8.3f} {used:9d} {rms:10.3e} {100 * rms / diag:8.4f}")
    return 0


def cmd_serve(args) -> int:
    import asyncio

    from geovideo.net.server import Server, serve
    from geovideo.net.shaping import Schedule, parse_rate

    if args.trace:
        schedule = Schedule.parse(Path(args.trace).read_text(), args.trace)
    else:
        schedule = Schedule.constant(parse_rate(args.rate)) if args.rate else None
    server = Server(args.dir, schedule, args.latency / 1000)
    shaping = f", rate {args.rate}" if args.rate else (f", trace {args.trace}" if args.trace else "")

    def ready(port):
        _say(f"serving {args.dir} on http://{args.host}:{port}/{shaping} (Ctrl-C stops)")

    try:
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

    e = sub.add_parser("encode", help="encode a geometry video (.npz with 'frames') into a .gvs file")
    e.add_argument("clip", help="CLIP.npz: float32 'frames' (T, N, N, 3), optional 'vertices' (source mesh)")
    e.add_argument("-o", "--output", required=True, help="the .gvs file to write")
    e.add_argument("--max-bpv", type=float, default=None, help="cap the whole file at B bits per vertex per frame")
    e.add_argument("--gof", type=int, default=16, help="frames per group of frames, 1..64 (default 16)")
    e.add_argument("--spatial-levels", type=int, default=4, help="CDF 9/7 levels (default 4)")
    e.add_argument("--temporal-levels", type=int, default=4, help="Haar levels along time (default 4)")
    e.add_argument(
        "--planes",
        type=int,
        default=clipmod.DEFAULT_PLANES,
        help=f"bit-planes below the largest coefficient (default {clipmod.DEFAULT_PLANES})",
    )
    e.add_argument("--frame-rate", type=float, default=30.0, help="playback rate stored in the file (default 30)")
    e.add_argument("--backend", **backend)
    e.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    e.set_defaults(func=cmd_encode)

    i = sub.add_parser("info", help="print a .gvs file's header and index")
    i.add_argument("file")
    i.set_defaults(func=cmd_info)

    d = sub.add_parser("decode", help="decode a .gvs file (or a prefix of each GOF) into a .npz")
    d.add_argument("file")
    d.add_argument("-o", "--output", required=True, help="OUT.npz with float32 'frames' (T, N, N, 3)")
    rate = d.add_mutually_exclusive_group()
    rate.add_argument("--bpv", type=float, default=None, help="decode only as many bytes as B bits per vertex")
    rate.add_argument("--fraction", type=float, default=1.0, help="decode this fraction of each GOF (default 1)")
    d.add_argument("--backend", **backend)
    d.set_defaults(func=cmd_decode)

    v = sub.add_parser("serve", help="serve a folder of .gvs files over HTTP with byte ranges and shaping")
    v.add_argument("dir", help="the folder; nothing outside it is ever served")
    v.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    v.add_argument("--port", type=int, default=8000, help="port (default 8000; 0 picks a free one)")
    shape = v.add_mutually_exclusive_group()
    shape.add_argument("--rate", help="pace every connection at this rate, e.g. 4Mbit or 500kbit")
    shape.add_argument("--trace", help="pace by a bandwidth trace: lines 'SECONDS RATE' (see geovideo.net.shaping)")
    v.add_argument("--latency", type=float, default=0.0, help="milliseconds added before each response")
    v.set_defaults(func=cmd_serve)

    m = sub.add_parser("demo", help="encode a built-in synthetic clip and decode it at several rates")
    m.add_argument("--frames", type=int, default=32, help="frames of the synthetic clip (default 32)")
    m.add_argument("--size", type=int, default=128, help="grid size N (default 128)")
    m.add_argument("--backend", **backend)
    m.set_defaults(func=cmd_demo)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "fraction", None) is not None and not 0 <= args.fraction <= 1:
        raise SystemExit("geovideo: error: --fraction must be in [0, 1]")
    try:
        return args.func(args)
    except FormatError as e:
        print(f"geovideo: error: malformed stream: {e}", file=sys.stderr)
        return 2
    except (ValueError, OSError) as e:
        print(f"geovideo: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
