"""``geovideo``: the command line. Parsers only: each option's type checks it on its own
(``options``), and each verb calls into ``commands`` (the file verbs) or
``show`` (render, play, serve, demo)."""

from __future__ import annotations

import argparse
import os
import select
import sys
import warnings

from geovideo.codec import clip as clipmod
from geovideo.codec import encode as encodemod
from geovideo.codec import geometry_video
from geovideo.codec.errors import DeviceError, FormatError, MeshError
from geovideo.codec.eval import metrics
from geovideo.codec.post import smooth
from geovideo.net import StreamError
from geovideo.player import commands, options, show

PLAY_KEYS = (
    "space pauses, left/right seek one GOF, W wireframe, S smoothing on/off, N normal colours, G source mesh or "
    "grid, Q or Esc quits; "
    "drag with the left button to orbit, the wheel zooms"
)
POST_HELP = (
    "post-processing after decoding, comma-separated: stitch (close the cut), smooth (adaptive directional "
    "Taubin smoothing), triangulate (stretch-adaptive index buffer); all; or none"
)
POST_DEFAULT = " (default: stitch for the source mesh, stitch,smooth for the grid: play's, where it can smooth in time)"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="geovideo", description="Geometry-video codec for animated meshes.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    backend = dict(
        choices=["auto", "opencl", "numpy"],
        default="auto",
        help="wavelet transform: OpenCL (device from GEOVIDEO_CL_DEVICE) or the numpy reference",
    )

    meshes_help = (
        "MESHES: a folder or glob of OBJ or PLY frames (natural order), an OBJ or PLY whose sibling .pc2 holds the "
        "frames (read a range of frames at a time: the format for long clips), a glTF "
        "2.0 file (.glb/.gltf: every mesh of the scene, morph targets and skins posed at --frame-rate; needs "
        "geovideo[gltf]) or a USD file (.usd/.usda/.usdc: every UsdGeomMesh at its points' and transforms' time "
        "samples, a UsdSkel rig posed at its animation's; needs geovideo[usd]). Several parts, handles, faces that "
        "collapse in some frames or name a vertex twice, and parts that touch at a vertex or meet along an edge "
        "are fine."
    )
    animation = dict(
        type=options.ranged(int, 0), default=0,
        help="a glTF's animation to pose, by its index in the file (default 0, the first; a wrong one is refused "
        "with the file's list)",
    )  # fmt: skip
    frame_rate = dict(
        type=options.frame_rate, default=30.0,
        help="frames per second: the rate a glTF animation is sampled at, and the playback rate an encode stores "
        "(default 30)",
    )  # fmt: skip

    def conversion(parser):
        parser.add_argument(
            "--size", type=options.size, default="auto",
            help="geometry image size N, 8..4096, or auto (the default): the smallest power of two with N^2 >= 4 x "
            "the mesh's vertices, 64..512, so that the grid follows the mesh",
        )  # fmt: skip
        parser.add_argument(
            "--cut-rounds",
            type=options.ranged(int, 0, 64),
            default=geometry_video.CUT_ROUNDS,
            help=f"paths the cut search may add to the initial cut (default {geometry_video.CUT_ROUNDS})",
        )
        parser.add_argument("--frame-rate", **frame_rate)
        parser.add_argument("--animation", **animation)

    c = sub.add_parser("convert", help="turn a mesh sequence into a geometry video (CLIP.npz)", description=meshes_help)
    c.add_argument("meshes", help="MESHES (see above)")
    c.add_argument("-o", "--output", required=True, help="CLIP.npz to write (frames, partners, features)")
    conversion(c)
    c.add_argument(
        "--gof",
        type=options.ranged(int, 1, 64),
        default=16,
        help="frames per GOF stored for the encoder, 1..64 (default 16)",
    )
    c.add_argument(
        "--check-frames", type=options.ranged(int, 0), default=3,
        help="frames (evenly spaced) whose remeshing error is reported at the end; 0 skips it (default 3)",
    )  # fmt: skip
    c.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    c.set_defaults(func=commands.cmd_convert)

    def encoding(parser):
        """The options of an encode (``encode``'s and ``batch``'s)."""
        parser.add_argument(
            "--max-bpv", type=options.positive, default=None, help="cap the whole file at B bits per vertex per frame"
        )
        parser.add_argument(
            "--workers", type=options.ranged(int, 1, 256), default=len(os.sched_getaffinity(0)),
            help="threads that transform and code GOFs, a few GOFs' refinements and their candidates side by side; the "
            "file is the same for any number (default: the cores this process may use)",
        )  # fmt: skip
        parser.add_argument(
            "--gof", type=options.ranged(int, 1, 64), default=None,
            help="frames per group of frames, 1..64 (default: the clip's, or 16). Longer GOFs suit storage: a whole "
            "motion cycle in one GOF codes in fewer bits (tests/bench/rd.py --gof 48), at the cost of coarser random "
            "access and a player holding more frames per GOF",
        )  # fmt: skip
        parser.add_argument(
            "--spatial-levels", type=options.ranged(int, 0, 8), default=None,
            help=f"CDF 9/7 levels in space (default {clipmod.DEFAULT_SPATIAL_LEVELS}, fewer on grids under 256^2 so "
            "that the coarsest band keeps 4 x 4; the paper uses 4: tests/bench/rd.py --spatial-levels 4 compares)",
        )  # fmt: skip
        parser.add_argument(
            "--temporal-levels", type=options.ranged(int, 0, 8), default=4,
            help="wavelet levels along time for --temporal-filter cdf97 or haar (default 4; the KLT has none)",
        )  # fmt: skip
        parser.add_argument(
            "--temporal-filter", choices=("klt", "cdf97", "haar"), default="klt",
            help="the transform along time: klt (default; ours: the clip's own Karhunen-Loeve basis, stored in the "
            "header), cdf97 (ours) or haar (the paper's); tests/bench/rd.py --methods ours-cdf97,ours-haar compares "
            "them",
        )  # fmt: skip
        parser.add_argument(
            "--planes",
            type=options.ranged(int, 1, 31),
            default=encodemod.DEFAULT_PLANES,
            help=f"bit-planes below the largest coefficient (default {encodemod.DEFAULT_PLANES})",
        )
        parser.add_argument(
            "--precision", type=options.precision, default=encodemod.DEFAULT_PRECISION,
            help="the full stream keeps every source vertex within the bounding box's diagonal / 2^BITS: a refinement "
            f"layer after each GOF's geometry video codes what it leaves (4..{encodemod.MAX_PRECISION}, float32's "
            f"reach; default {encodemod.DEFAULT_PRECISION}; "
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
            "--feature-threshold", type=options.positive, default=smooth.THRESHOLD,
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
    e.add_argument(
        "-o", "--output", required=True,
        help="the .gvs file to write; it appears once complete (a part of its own, OUTPUT.PID-N.part, until "
        "then). The frames are read, sampled and coded a GOF at a time, so memory does not grow with the clip's "
        "length",
    )  # fmt: skip
    e.add_argument(
        "--scheduler", dest="gof_scheduler", default=None, metavar="ADDRESS",
        help="a running Dask scheduler's address (e.g. tcp://host:8786): its workers code the GOFs, as many at a "
        "time as the cluster has threads, each on a transform of --backend's kind; the file is the same as here "
        "(needs geovideo[cluster]; default: here, on --workers threads)",
    )  # fmt: skip
    encoding(e)
    e.set_defaults(func=commands.cmd_encode)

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
    bt.set_defaults(func=commands.cmd_batch)

    i = sub.add_parser("info", help="print a .gvs file's header and index")
    i.add_argument("file")
    i.set_defaults(func=commands.cmd_info)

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
    d.add_argument("--post", default=None, help=POST_HELP + POST_DEFAULT)
    rate = d.add_mutually_exclusive_group()
    rate.add_argument(
        "--bpv", type=options.positive, default=None, help="decode only as many bytes as B bits per vertex"
    )
    rate.add_argument(
        "--fraction",
        type=options.ranged(float, 0.0, 1.0),
        default=1.0,
        help="decode this fraction of each GOF (default 1)",
    )
    d.add_argument("--backend", **backend)
    d.set_defaults(func=commands.cmd_decode)

    x = sub.add_parser(
        "eval", help="rate-distortion of a .gvs file against its meshes: RMS per rate", description=meshes_help
    )
    x.add_argument("meshes", help="MESHES the file was made from")
    x.add_argument("file", help="the .gvs file")
    x.add_argument(
        "--bpv",
        type=options.rates,
        default=[0.5, 1.0, 2.0, 4.0],
        help="rates to decode at, comma-separated (default 0.5,1,2,4)",
    )
    x.add_argument(
        "--frames", type=options.ranged(int, 0), default=0, help="evaluate K evenly spaced frames only (default 0: all)"
    )
    x.add_argument(
        "--samples",
        type=options.ranged(int, 100),
        default=metrics.DEFAULT_SAMPLES,
        help=f"surface samples per frame and side (default {metrics.DEFAULT_SAMPLES}; tests/bench/eval.py measures "
        "how close that comes to a dense sampling)",
    )
    x.add_argument("--clip", default=None, help="CLIP.npz the file was encoded from: adds the remeshing floor")
    x.add_argument("--animation", **animation)
    x.add_argument("--post", default=None, help=POST_HELP + POST_DEFAULT)
    x.add_argument(
        "--mesh", choices=["source", "grid"], default=None,
        help="measure the source mesh a decoder returns, or the grid (default: source when the file has one)",
    )  # fmt: skip
    x.add_argument("--json", default=None, help="write the table as JSON")
    x.add_argument("--plot", default=None, help="draw RMS against bpv (log-log) into this PNG (needs matplotlib)")
    x.add_argument(
        "--workers", type=options.ranged(int, 1, 256), default=len(os.sched_getaffinity(0)),
        help="threads that compare frames while the next rate decodes; the figures are the same for any number "
        "(default: the cores this process may use)",
    )  # fmt: skip
    x.add_argument("--backend", **backend)
    x.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    x.set_defaults(func=commands.cmd_eval)

    from geovideo.player.demo import HIGH_BPV, LOW_BPV

    demo_bpv = (HIGH_BPV, LOW_BPV)

    def view(parser, width, height, up="y"):  # what render, play and demo draw, and from where
        parser.add_argument(
            "--width", type=options.ranged(int, 16, 8192), default=width, help=f"image width (default {width})"
        )
        parser.add_argument(
            "--height", type=options.ranged(int, 16, 8192), default=height, help=f"image height (default {height})"
        )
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
    r.add_argument("--frame", type=options.ranged(int, 0), default=0, help="frame K, counted from 0 (default 0)")
    r.add_argument("-o", "--output", required=True, help="FRAME.png to write")
    r.add_argument(
        "--bpv", type=options.positive, default=None, help="decode only the prefix of B bits per vertex (default: all)"
    )
    r.add_argument(
        "--lod",
        type=options.ranged(int, 0, 8),
        default=0,
        help="level of detail: 0 full size, 1 N/2, 2 N/4... (default 0)",
    )
    r.add_argument(
        "--mesh", choices=["source", "grid"], default=None,
        help="draw the source mesh (its faces, positions sampled from the geometry image plus the refinement) or "
        "the N x N grid (default: source when the file carries the connectivity)",
    )  # fmt: skip
    view(r, 800, 600)
    r.add_argument("--backend", **backend)
    r.set_defaults(func=show.cmd_render)

    y = sub.add_parser(
        "play", help="play a .gvs file or URL in a window (glfw), or headless into PNG frames",
        description="In the window: " + PLAY_KEYS + ". The title shows frames drawn per second, the bpv of the "
        "GOF on screen and the seconds buffered.",
    )  # fmt: skip
    y.add_argument("source", help="a .gvs file, or an http:// URL served by 'geovideo serve' (streamed with ABR)")
    y.add_argument("--headless", action="store_true", help="no window: render offscreen (EGL) and write PNG frames")
    y.add_argument(
        "--frames", type=options.ranged(int, 0), default=None,
        help="frames to show (the clip loops); default 48 headless, and in a window 0: until it is closed",
    )  # fmt: skip
    y.add_argument("--out", default="frames", help="headless: folder for frame_NNNN.png (default ./frames)")
    y.add_argument(
        "--skip-late", action="store_true",
        help="headless, streaming: drop the frames drawing left behind the clock, as a window does (default: write "
        "every frame asked for, late ones late); the summary counts them",
    )  # fmt: skip
    y.add_argument("--screenshot", default=None, help="window: save the last picture drawn to this PNG")
    y.add_argument(
        "--bpv", type=options.positive, default=None, help="a file only: play the prefix of B bits per vertex"
    )
    y.add_argument(
        "--post", default=None,
        help=POST_HELP + " (default: stitch for the source mesh, stitch,smooth for the grid; stitch only where no "
        "OpenCL device can smooth in time; none with --lod)",
    )  # fmt: skip
    y.add_argument(
        "--mesh", choices=["source", "grid"], default=None,
        help="draw the source mesh (positions sampled from the geometry image, plus the refinement as it arrives) "
        "or the N x N grid (the geometry video alone, post-processed: the refinement is the source vertices'); "
        "G toggles in the window (default: source when the file carries the connectivity; a "
        "stream then starts on the grid and turns to the source mesh once its connectivity block has come, "
        "fetched after start-up; source: that block is fetched first; grid: never)",
    )  # fmt: skip
    y.add_argument(
        "--lod", type=options.ranged(int, 0, 8), default=0,
        help="level of detail: 0 full size, 1 half (N/2), 2 a quarter...; the coarse frames come from the wavelet "
        "low band (no finest-level synthesis, no post-processing, a quarter of the vertices per level)",
    )  # fmt: skip
    view(y, 640, 480)
    y.add_argument("--backend", **backend)
    y.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    y.set_defaults(func=show.cmd_play)

    v = sub.add_parser("serve", help="serve a folder of .gvs files over HTTP with byte ranges and shaping")
    v.add_argument("dir", help="the folder; nothing outside it is ever served")
    v.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    v.add_argument(
        "--port", type=options.ranged(int, 0, 65535), default=8000, help="port (default 8000; 0 picks a free one)"
    )
    shape = v.add_mutually_exclusive_group()
    shape.add_argument(
        "--rate", help="pace each client (its connections together, by address) at this rate, e.g. 4Mbit or 500kbit"
    )
    shape.add_argument(
        "--trace", help="pace each client by a bandwidth trace: lines 'SECONDS RATE' (see geovideo.net.shaping)"
    )
    v.add_argument(
        "--latency",
        type=options.ranged(float, 0.0, 60_000.0),
        default=0.0,
        help="milliseconds added before each response",
    )
    v.add_argument(
        "--workers", type=options.ranged(int, 1, 256), default=1,
        help="serving processes sharing the port, each with its own event loop (default 1; one per core "
        "for many clients); a client's link is paced within each process its connections reach",
    )  # fmt: skip
    v.add_argument(
        "--access-log", action="store_true",
        help="log each request on stderr: client, request line, status, bytes, Range, seconds (default off)",
    )  # fmt: skip
    v.set_defaults(func=show.cmd_serve)

    m = sub.add_parser(
        "demo", help="synthetic animation -> geometry video -> encode -> stream through a bandwidth drop -> play",
        description="The built-in galloping creature is converted, encoded, served on 127.0.0.1 through a "
        f"bandwidth trace ({demo_bpv[0]:g} bpv, then {demo_bpv[1]:g}, then {demo_bpv[0]:g} again, a third of the "
        "time each) and played as it streams: in a window where a display exists, else as PNG frames. Then a "
        "summary: frames shown, bpv per GOF, stalls, the surface error of what was shown and the remeshing error.",
    )  # fmt: skip
    m.add_argument(
        "--frames", type=options.ranged(int, 2, 1024), default=32, help="frames of the synthetic creature (default 32)"
    )
    m.add_argument(
        "--subdivisions",
        type=options.ranged(int, 1, 7),
        default=5,
        help="icosphere subdivisions of its mesh (default 5: 10242 vertices)",
    )
    m.add_argument("--size", type=options.ranged(int, 8, 1024), default=128, help="geometry image size N (default 128)")
    m.add_argument("--cut-rounds", type=options.ranged(int, 0, 64), default=6, help="cut search rounds (default 6)")
    m.add_argument(
        "--seconds",
        type=options.ranged(float, 1.0, 600.0),
        default=9.0,
        help="seconds played, the clip looping (default 9)",
    )
    m.add_argument("--headless", action="store_true", help="no window even where a display exists: PNG frames")
    m.add_argument("--out", default=None, help="headless: folder for the PNG frames (default ./demo-frames)")
    m.add_argument("--json", default=None, help="also write the summary as JSON")
    m.add_argument(
        "--samples",
        type=options.ranged(int, 100),
        default=20_000,
        help="surface samples per frame and side (default 20000)",
    )
    view(m, 640, 480, up="z")  # the synthetic creature stands on z
    m.add_argument("--backend", **backend)
    m.add_argument("-q", "--quiet", action="store_true", help="no progress output (the summary is still printed)")
    m.set_defaults(func=show.cmd_demo)
    return p


def _one_line(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as the command line words everything: ``geovideo: warning: ...`` on one line."""
    print(f"geovideo: warning: {message}", file=file or sys.stderr)


def _stdout_closed() -> bool:
    """Whether standard output's reader has gone; if so, it is pointed at /dev/null, so that
    the interpreter's flush at exit does not fail a second time."""
    try:
        sys.stdout.flush()
        poll = select.poll()  # a pipe whose reader has gone reports an error even with nothing left to write
        poll.register(sys.stdout.fileno(), select.POLLOUT)
        if not any(events & select.POLLERR for _, events in poll.poll(0)):
            return False
    except BrokenPipeError:
        pass
    except (OSError, ValueError):  # not a file (a test's capture): not a pipe either
        return False
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return True


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    warnings.showwarning = _one_line
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("geovideo: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError as e:
        if _stdout_closed():  # its reader stopped early (geovideo info F | head): quiet, as Unix tools are
            return 141  # 128 + SIGPIPE, what a shell reports for them
        print(f"geovideo: error: {e.strerror or e}", file=sys.stderr)
        return 2
    except StreamError as e:
        print(f"geovideo: error: {e}", file=sys.stderr)
        return 2
    except FormatError as e:
        print(f"geovideo: error: malformed stream: {e}", file=sys.stderr)
        return 2
    except (MeshError, DeviceError) as e:
        print(f"geovideo: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # the file's name (and a rename's target) and the system's words, not "[Errno 2] ..."
        names = " -> ".join(str(n) for n in (e.filename, e.filename2) if n is not None)
        print(f"geovideo: error: {f'{names}: ' if names else ''}{e.strerror or e}", file=sys.stderr)
        return 2
    except ValueError as e:
        print(f"geovideo: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
