"""Player benchmark (issue 6): decode-pipeline throughput, render speed, peak memory.

    python tests/bench/player.py [--clip elephant-gallop] [--bpv 2] [--gofs 12] [--cache DIR] [--json F]
                                 [--temporal-filter klt|cdf97|haar]

The clip (from ../shared/data, or $GEOVIDEO_DATA) is converted at 512^2 and encoded with
side information into --cache (default /tmp/geovideo-bench), once per state of the codec's source
(``common.encoded_here``), in two files: with the
source connectivity (and its refinement), and as the geometry video alone. Then, on 2 cores, with
the default transform (OpenCL on the default device, or numpy where no device compiles our
kernels; the first line says which):

1. Decode pipeline: ``DecodePipeline`` fed as the file player feeds it (each GOF's prefix
   for --bpv, up to 4 GOFs ahead of a playhead that advances as soon as its GOF is
   decoded), over --gofs GOFs (the clip loops): frames per second of decoded output, medians
   of 3 runs. On the geometry video alone: stitch + smooth (the player's default for the
   grid with a device; skipped on numpy; smoothing every GOF, even where the file's limits
   leave it out because it does not pay there), stitch only, none, --lod 1 and --lod 2. On the file
   with the source connectivity, as ``play`` decodes it by default: its refinement past the
   geometry video's bytes (the frames, not post-processed there, are what it refines).
2. The stages of the geometry video alone, GOF 0, medians of 5: SPECK decode; inverse DWT
   as the decoder runs it (in place in its coefficient array, a copy of the coefficients
   into it included; on a device that is not the CPU, upload and read back included);
   inverse DWT + stitching + smoothing (on the device, if there is one; smoothing forced as
   in 1, and whether the file's limit smooths at --bpv).
3. Rendering on this machine's OpenGL (llvmpipe without a GPU) of the clip's own frames at
   512^2, 256^2 and 128^2 (the --lod 0/1/2 decodes) into 960 x 720: texture upload + draw +
   finish (what the window does before swapping; the index buffer is the GOF's, uploaded
   once) and the same + read back (headless), medians of 15 after 3 warm-up frames; and the
   source mesh drawn from its decoded positions (one frame's positions uploaded, the
   source's faces once; back faces culled where it is closed, as ``play`` draws it).
4. Peak memory (max RSS) of ``geovideo play`` as a process: headless from the file at --bpv
   (96 frames), and in a 960 x 720 window under Xvfb when xvfb-run exists (96 frames drawn:
   the source mesh, the grid, the grid at --lod 1; the figure is the largest process of the
   run, Xvfb included), with the window's frames drawn per second (decoding and drawing share
   the 2 cores), over the whole run (start-up included) and from the first frame drawn on, and
   the frames it skipped (the clip's frames the clock passed while the window drew: none is
   real time; the rate from the first frame on then falls short of the clip's by the last
   draw's time).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import common
from common import data_dir, median_s  # tests/bench/common.py, beside this script

from geovideo.codec import clip, encode, geometry_video, mesh, post
from geovideo.codec.container import GvsFile
from geovideo.codec.mesh import split_quads
from geovideo.codec.transform import default_transform
from geovideo.player import render
from geovideo.player.pipeline import DecodePipeline
from geovideo.player.play import Feed

CONFIGS = (("stitch + smooth", ("stitch", "smooth"), 0), ("stitch", ("stitch",), 0), ("none", (), 0),
           ("lod 1 (256^2)", (), 1), ("lod 2 (128^2)", (), 2))  # fmt: skip
SOURCE = "source, refined"  # the pipeline row of the file with the source connectivity


def prepare(name: str, cache: Path, temporal_filter: str = "klt") -> tuple[Path, Path]:
    """The clip encoded with the source connectivity, and as a geometry video alone (what the
    grid player decodes: no refinement, so stitching and smoothing run), made once per encoder."""
    cache.mkdir(parents=True, exist_ok=True)
    stem = name if temporal_filter == "klt" else f"{name}-{temporal_filter}"
    paths = cache / f"{stem}.gvs", cache / f"{stem}-grid.gvs"
    spatial = clip.default_spatial_levels(512, 512)

    def current(path: Path, source: bool) -> bool:  # not a cache from an older encoder or other settings
        if not common.encoded_here(path):
            return False
        h = GvsFile(path).header
        return (h.temporal_filter, h.spatial_levels, bool(h.connectivity)) == (temporal_filter, spatial, source)

    if current(paths[0], True) and current(paths[1], False):
        return paths
    t0 = time.perf_counter()
    seq = mesh.load(str(data_dir() / name))
    gv = geometry_video.convert(seq, 512)
    side = post.side_info(gv.frames, gv.features)
    for path, source in zip(paths, (encode.Source(gv.connectivity, gv.positions), None), strict=True):
        data = encode.encode_clip(gv.frames, vertices=gv.vertices, transform=default_transform(), side=side,
                                  temporal_filter=temporal_filter, source=source, origin=gv.origin)  # fmt: skip
        path.write_bytes(data)
        common.mark_encoded(path)
    print(f"{name}: converted and encoded in {time.perf_counter() - t0:.0f} s into {paths[0]} and {paths[1]}")
    return paths


def smoothing_always(h):
    """``h`` with its smoothing limits lifted: the pipeline the issue names smooths, whether or
    not the encoder found that smoothing pays at the rate measured."""
    side = post.unpack_side(h.side, h.height, h.gof_count, h.charts)
    if side.smoothing_limits is None:
        return h
    return dataclasses.replace(h, side=post.pack_side(dataclasses.replace(side, smoothing_limits=None)))


def pipeline_fps(path: Path, bpv: float, gofs: int, steps, lod: int, transform, mesh: str = "grid") -> float:
    """Frames per second out of the pipeline fed as ``play`` feeds it from a file, decoding for
    ``mesh``; with "smooth" in ``steps``, smoothing every GOF (``smoothing_always``)."""
    feed = Feed(str(path), bpv)
    h = smoothing_always(feed.header) if "smooth" in steps else feed.header
    with DecodePipeline(h, feed.lengths, transform, steps, lod=lod, mesh=mesh) as p:
        t0 = time.perf_counter()
        frames = 0
        for i in range(gofs):
            feed.follow(p, i)
            p.set_playhead(i)
            frames += p.wait_for(i, feed.cuts[i % h.gof_count], timeout=120).count
        return frames / (time.perf_counter() - t0)


def stages(f: GvsFile, cuts: list[int], transform) -> dict:
    h = f.header
    dec = clip.ClipDecoder(h, transform)
    proc = post.processor(smoothing_always(h), ("stitch", "smooth"), transform)
    data = f.payload(0, cuts[0])
    coeffs, _ = dec.decode_coefficients(0, data)
    plan = clip.gof_plan(h, coeffs.shape[1])
    t = coeffs.shape[1]

    work = transform.empty(coeffs.shape)

    def inverse(then=None):  # as ClipDecoder.decode_gof does: in place, in the transform's own kind of array
        work[...] = coeffs
        transform.inverse(work, plan, h.step, then=then, out=work)

    def processed():  # post-processed on the device, right after the inverse
        inverse(lambda b: proc.enqueue(b, t, 0, len(data)))

    return {
        "speck_ms": median_s(lambda: dec.decode_coefficients(0, data), 5, 1) * 1e3 / t,
        "idwt_ms": median_s(inverse, 5, 1) * 1e3 / t,
        # numpy smoothing, the reference, is far slower than playback, and not what play does without a device
        "idwt_stitch_smooth_ms": median_s(processed, 5, 1) * 1e3 / t if transform.queue is not None else None,
        "smoothing_on": bool(post.processor(h, ("smooth",), transform).smooths(0, len(data))),  # the file's limit
    }


def render_speed(f: GvsFile, cuts: list[int], transform) -> dict:
    ctx = render.headless_context()
    r = render.Renderer(ctx, 960, 720)
    h = f.header
    dec = clip.ClipDecoder(h, transform)
    cam = render.orbit_camera(h.bbox_min, h.bbox_max, up="y")
    out = {"renderer": ctx.info["GL_RENDERER"]}
    for lod in (0, 1, 2):
        frame = dec.decode_gof(0, f.payload(0, cuts[0]), lod=lod)[0][0]
        n = frame.shape[0]
        faces = split_quads(frame)  # once per GOF, as the pipeline does: each frame uploads its texture only

        def window_like(frame=frame, faces=faces):
            r.upload(frame, faces)
            r.render(r.fbo, cam)
            ctx.finish()

        def headless(frame=frame, faces=faces):
            r.upload(frame, faces)
            r.draw(cam)

        a, b = median_s(window_like, 15, 3), median_s(headless, 15, 3)
        out[f"{n}"] = {"upload_draw_ms": a * 1e3, "fps": 1 / a, "with_readback_ms": b * 1e3, "readback_fps": 1 / b}
    positions = dec.decode_source(0, f.payload(0, cuts[0]))[0]

    def source_like():
        r.upload_source(positions[0], h.source.faces, h.source.twins)
        r.render(r.fbo, cam)
        ctx.finish()

    a = median_s(source_like, 15, 3)
    out["source"] = {"upload_draw_ms": a * 1e3, "fps": 1 / a, "faces": len(h.source.faces)}
    r.release()
    return out


# Runs argv[1:] and reports its peak RSS. A child's ru_maxrss starts at its parent's RSS at
# fork (Linux keeps the high-water mark across exec), so the bench, large after encoding,
# would inflate every figure; this small process in between keeps the measure honest.
MEASURE = (
    "import os, subprocess, sys\n"
    "p = subprocess.Popen(sys.argv[1:])\n"
    "_, status, usage = os.wait4(p.pid, 0)\n"
    "print(f'max_rss_kb {usage.ru_maxrss}', file=sys.stderr)\n"
    "sys.exit(os.waitstatus_to_exitcode(status))\n"
)


def peak_memory(path: Path, bpv: float) -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "geovideo.player.cli", "play", str(path), "--bpv", str(bpv), "--up", "y",
               "--frames", "96", "-q"]  # fmt: skip
        runs = [("headless", cmd + ["--headless", "--out", tmp])]
        if shutil.which("xvfb-run"):
            xvfb = ["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24"]
            size = ["--width", "960", "--height", "720"]
            runs += [(f"window, {m}", xvfb + cmd + size + ["--mesh", m]) for m in ("source", "grid")]
            runs += [("window, grid lod 1", xvfb + cmd + size + ["--mesh", "grid", "--lod", "1"])]
        for name, c in runs:
            t0 = time.perf_counter()
            with tempfile.TemporaryFile("w+") as log:
                proc = subprocess.run([sys.executable, "-c", MEASURE, *c], stdout=subprocess.DEVNULL, stderr=log)
                log.seek(0)
                err = log.read()
            rss = re.findall(r"max_rss_kb (\d+)", err)
            if proc.returncode != 0 or not rss:
                out[name] = {"error": f"exit {proc.returncode}: {err.strip()[-300:]}"}
                continue
            entry = {"max_rss_mb": int(rss[-1]) / 1024, "seconds": time.perf_counter() - t0}
            m = re.search(r"(showed|wrote) (\d+) frames.* in ([0-9.]+) s", err)
            steady = re.search(r"([0-9.]+|nan) frames/s from the second on", err)
            if m and name.startswith("window"):
                entry["frames_drawn_per_s"] = int(m.group(2)) / float(m.group(3))
                entry["frames_drawn_per_s_from_second"] = float(steady.group(1)) if steady else float("nan")
                skipped = re.search(r"skipped (\d+) that drawing left behind", err)
                entry["frames_skipped"] = int(skipped.group(1)) if skipped else None
            stalls, draw = re.search(r": (\d+) stalls", err), re.search(r"draw (\d+) ms per frame", err)
            if stalls and draw:  # the run's stalls, and the median draw alone (the rate above includes start-up)
                entry["stalls"], entry["median_draw_ms"] = int(stalls.group(1)), int(draw.group(1))
            out[name] = entry
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clip", default="elephant-gallop")
    ap.add_argument("--bpv", type=float, default=2.0)
    ap.add_argument("--gofs", type=int, default=12, help="GOFs played per pipeline run (the clip loops)")
    ap.add_argument("--cache", default="/tmp/geovideo-bench")
    ap.add_argument("--json", default=None)
    ap.add_argument(
        "--temporal-filter", default="klt", choices=("klt", "cdf97", "haar"), help="the encode's (default klt)"
    )
    args = ap.parse_args()
    if not (data_dir() / args.clip).exists():
        print(f"no {data_dir() / args.clip}: nothing to measure", file=sys.stderr)
        return 1
    path, grid_path = prepare(args.clip, Path(args.cache), args.temporal_filter)
    f = GvsFile(path)
    h = f.header
    cuts = clip.prefix_for_bpv(h, f.gofs, args.bpv, f.index_bytes)
    transform = default_transform()
    device = transform.device.name if transform.queue is not None else "numpy (no usable OpenCL device)"
    print(f"{args.clip}: {h.height}^2, {h.frames} frames in {h.gof_count} GOFs, {args.bpv:g} bpv "
          f"({sum(cuts)} payload bytes); inverse DWT and post-processing on {device}", flush=True)  # fmt: skip
    result = {"clip": args.clip, "bpv": args.bpv, "device": device, "pipeline_fps": {}}

    print(f"1. decode pipeline, frames/s (medians of 3 runs of {args.gofs} GOFs): the geometry video alone "
          f"(SPECK, inverse DWT, post-processing), then the source mesh as play decodes it by default")  # fmt: skip
    for name, steps, lod in (*CONFIGS, (SOURCE, ("stitch",), 0)):
        if (
            "smooth" in steps and transform.queue is None
        ):  # far slower than playback: not what play does without a device
            print(f"   {name:16s} skipped: smoothing on numpy (the reference; play leaves it out there)", flush=True)
            continue
        which, mesh = (path, "source") if name == SOURCE else (grid_path, "grid")
        runs = [pipeline_fps(which, args.bpv, args.gofs, steps, lod, transform, mesh) for _ in range(3)]
        result["pipeline_fps"][name] = {"median": statistics.median(runs), "runs": runs}
        each = ", ".join(f"{x:.1f}" for x in runs)
        print(f"   {name:16s} {statistics.median(runs):6.1f}   (runs {each})", flush=True)

    g = GvsFile(grid_path)
    s = stages(g, clip.prefix_for_bpv(g.header, g.gofs, args.bpv, g.index_bytes), transform)
    result["stages_ms_per_frame"] = s
    smoothed = "skipped (numpy)" if s["idwt_stitch_smooth_ms"] is None else f"{s['idwt_stitch_smooth_ms']:.1f} ms"
    print(f"2. per frame of the geometry video (GOF 0, medians of 5): SPECK decode {s['speck_ms']:.1f} ms, "
          f"inverse DWT {s['idwt_ms']:.1f} ms, "
          f"inverse DWT + stitch + smooth {smoothed} (smoothing forced; the file's limit has it "
          f"{'on' if s['smoothing_on'] else 'off'} at this rate)", flush=True)  # fmt: skip

    rs = render_speed(f, cuts, transform)
    result["render"] = rs
    print(f"3. render into 960 x 720 on {rs['renderer']} (medians of 15):")
    for n in ("512", "256", "128"):
        e = rs[n]
        print(f"   {n}^2: upload + draw {e['upload_draw_ms']:6.1f} ms ({e['fps']:5.1f} frames/s); with read back "
              f"{e['with_readback_ms']:6.1f} ms ({e['readback_fps']:5.1f} frames/s)", flush=True)  # fmt: skip
    e = rs["source"]
    print(f"   the source mesh ({e['faces']} faces) from its positions: upload + draw "
          f"{e['upload_draw_ms']:6.1f} ms ({e['fps']:5.1f} frames/s)", flush=True)  # fmt: skip

    mem = peak_memory(path, args.bpv)
    result["memory"] = mem
    print("4. geovideo play, 96 frames at", args.bpv, "bpv:")
    for name, e in mem.items():
        if "error" in e:
            print(f"   {name}: failed: {e['error']}")
            continue
        extra = ""
        if "frames_drawn_per_s" in e:
            extra = (f", {e['frames_drawn_per_s']:.1f} frames drawn/s with start-up, "
                     f"{e['frames_drawn_per_s_from_second']:.1f} from the second on, "
                     f"{e['frames_skipped']} skipped")  # fmt: skip
        if "median_draw_ms" in e:
            extra += f", {e['stalls']} stalls, median draw {e['median_draw_ms']} ms"
        print(f"   {name}: peak RSS {e['max_rss_mb']:.0f} MB, {e['seconds']:.1f} s{extra}")
    common.keep(result)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(common.run(main, "player"))
