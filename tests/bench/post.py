"""Post-processing benchmark (issue 4): speed of stitching, smoothing and triangulation per
512^2 frame, side-information size, and RMS with and without each step.

    python tests/bench/post.py [--clips horse-gallop,elephant-gallop] [--frames 4] [--samples 100000]

Per clip from ../shared/data (or $GEOVIDEO_DATA): convert (512^2), encode with side
information, then
- side information: bytes, bpv (counted in every rate, as the header carries it);
- times (medians of 5 runs; OpenCL on the default device, where one builds the kernels,
  then the CPU's: stitching in numpy, smoothing in C on every core and in its numpy
  reference on one): stitching and smoothing of a decoded 16-frame GOF per frame,
  triangulation per frame;
- at 0.5, 1, 2, 4 bpv, over K evenly spaced frames: RMS with no post-processing, each step
  alone and all three; the triangulation computed once per GOF (its middle frame) and per
  frame; the 95th percentile of the distance between boundary pixels and their partners
  across the cut (exact partners from the parametrization) before and after stitching; the
  mean and 99th percentile dihedral angle, triangulated against quads split on the shorter
  diagonal.
Figures go to stdout and, with --json, to a file.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import common
import numpy as np
from common import data_dir, median_s  # tests/bench/common.py, beside this script

from geovideo.codec import clip, container, encode, geometry_video, mesh, post
from geovideo.codec.container import GvsFile
from geovideo.codec.eval import metrics
from geovideo.codec.post import smooth, stitch, triangulate
from geovideo.codec.post.post_cl import PostCL
from geovideo.codec.remesh import sampling

RATES = (0.5, 1, 2, 4)
CONFIGS = {"none": (), "stitch": ("stitch",), "smooth": ("smooth",), "triangulate": ("triangulate",),
           "all": post.STEPS}  # fmt: skip


def bench_clip(name: str, frames_k: int, samples: int, tmp: Path, speed_only: bool = False) -> dict:
    seq = mesh.load(str(data_dir() / name))
    t0 = time.perf_counter()
    gv = geometry_video.convert(seq, 512)
    print(f"{name}: converted in {time.perf_counter() - t0:.1f} s", flush=True)
    transform = encode.default_transform()  # OpenCL where a device builds the kernels, else numpy
    cl = PostCL(transform.queue) if transform.queue is not None else None
    path = tmp / f"{name}.gvs"
    t0 = time.perf_counter()
    data = encode.encode_clip(  # a grid-only file, its smoothing limits measured against the source as `encode` does
        gv.frames, vertices=gv.vertices, transform=transform, side=post.side_info(gv.frames, gv.features),
        reference=encode.Source(gv.connectivity, gv.positions), origin=gv.origin,
    )  # fmt: skip
    path.write_bytes(data)
    t_encode = time.perf_counter() - t0
    f = GvsFile(path)
    h = f.header
    blob = h.side
    side = post.unpack_side(blob, h.height, h.gof_count)  # what a decoder reads, smoothing limits included
    res = {"clip": name, "vertices": gv.vertices, "frames": h.frames,
           "side_bytes": len(blob), "side_bpv": container.bits_per_vertex(len(blob) + 4, gv.vertices, h.frames),
           "map_code_bytes": len(stitch.encode_map(side.boundary_map)),
           "block_code_bytes": len(smooth.encode_blocks(side.feature_blocks)),
           "feature_block_fraction": float(side.feature_blocks.mean()), "encode_s": t_encode,
           "smoothing_limits": side.smoothing_limits, "gof_bytes": [g.length for g in f.gofs]}  # fmt: skip
    full = post.PostProcessor(h.height, side, post.STEPS, cl)

    # speed, on GOF 0 decoded at 1 bpv
    dec = clip.ClipDecoder(h, transform)
    cuts = clip.prefix_for_bpv(h, f.gofs, 1.0, f.index_bytes)
    gof, _ = dec.decode_gof(0, f.payload(0, cuts[0]))
    T = len(gof)
    print(f"  encoded in {t_encode:.1f} s; smoothing limits {side.smoothing_limits} of GOF bytes "
          f"{[g.length for g in f.gofs]}", flush=True)  # fmt: skip
    t_stitch = t_smooth = float("nan")  # no OpenCL device: its figures are not measured
    if cl is not None:
        import pyopencl

        host = np.ascontiguousarray(
            np.moveaxis(gof - np.float32(h.center), -1, 0)
        )  # (3, T, N, N), as the IDWT leaves it
        buf = pyopencl.Buffer(cl.context, pyopencl.mem_flags.READ_WRITE, host.nbytes)

        def on_device(boundary_map, mask):  # from the inverse DWT's buffer, as the decoder runs it
            pyopencl.enqueue_copy(cl.queue, buf, host)
            cl.queue.finish()
            t0 = time.perf_counter()
            cl.enqueue(buf, T, h.height, boundary_map, mask)
            cl.queue.finish()
            return time.perf_counter() - t0

        t_stitch = statistics.median(on_device(full.boundary_map, None) for _ in range(7))
        t_smooth = statistics.median(on_device(None, full.mask) for _ in range(5))
    t_stitch_np = median_s(lambda: stitch.stitch(gof, side.boundary_map))
    pairs = smooth.choose_pairs(gof[T // 2], full.mask)
    t_smooth_c = median_s(lambda: smooth.smooth_gof(gof, full.mask), runs=3)  # on every core
    t_choose_np = median_s(lambda: smooth.choose_pairs_reference(gof[T // 2], full.mask), runs=3)
    t_smooth_np = T * median_s(lambda: smooth.taubin_reference(gof[0], pairs), runs=3) + t_choose_np  # one GOF
    t_tri = median_s(lambda: triangulate.triangulate(gof[T // 2]), runs=3)
    res["ms_per_frame"] = {
        "stitch_opencl": 1e3 * t_stitch / T, "smooth_opencl": 1e3 * t_smooth / T, "stitch_numpy": 1e3 * t_stitch_np / T,
        "smooth_c": 1e3 * t_smooth_c / T, "smooth_numpy": 1e3 * t_smooth_np / T, "triangulate": 1e3 * t_tri,
    }  # fmt: skip
    print(f"  side information {len(blob)} bytes = {res['side_bpv']:.4f} bpv; ms per frame: "
          + ", ".join(f"{k} {v:.2f}" for k, v in res["ms_per_frame"].items()), flush=True)  # fmt: skip
    if speed_only:
        return res

    which = geometry_video.cut_frames(h.frames, frames_k)
    refs = {t: metrics.OriginalFrame(seq.vertices[t], seq.faces, samples) for t in which}
    rim = sampling.perimeter(h.height)
    procs = {c: post.PostProcessor(h.height, side, steps, cl) for c, steps in CONFIGS.items()}
    table = []
    for bpv in RATES:
        cuts = clip.prefix_for_bpv(h, f.gofs, bpv, f.index_bytes)
        errs = {c: [] for c in (*CONFIGS, "all, per-frame triangulation")}
        gaps = {"before": [], "after": []}
        angles = {"adaptive": [], "quads": []}
        for k in sorted({int(t) // h.gof_size for t in which}):
            raw, _ = dec.decode_gof(k, f.payload(k, cuts[k]))
            mine = [int(t) for t in which if int(t) // h.gof_size == k]
            for c, proc in procs.items():
                x = proc.apply(raw, k, cuts[k]) if c not in ("none", "triangulate") else raw
                faces = proc.faces(x)
                for t in mine:
                    g = x[t - k * h.gof_size]
                    v = g.reshape(-1, 3).astype(np.float64)
                    errs[c].append(refs[t].compare(v, post.frame_faces(g, faces)).rms)
                    if c == "all":
                        own = triangulate.triangulate(g)
                        errs["all, per-frame triangulation"].append(refs[t].compare(v, own).rms)
                        angles["adaptive"].append(np.degrees(triangulate.dihedral_angles(g, faces)))
                        angles["quads"].append(np.degrees(triangulate.dihedral_angles(g, mesh.split_quads(g))))
                    if c in ("none", "stitch"):
                        p = g[rim[:, 0], rim[:, 1]]
                        ok = gv.partners >= 0
                        d = np.linalg.norm(p[ok] - p[gv.partners[ok]], axis=1)
                        gaps["before" if c == "none" else "after"].append(d)
        row = {"bpv": bpv, "rms": {c: float(np.mean(e)) for c, e in errs.items()}}
        row["rms_ratio"] = {c: row["rms"][c] / row["rms"]["none"] for c in errs}
        row["gap_p95"] = {s: float(np.percentile(np.concatenate(d), 95)) for s, d in gaps.items()}
        row["dihedral_deg"] = {
            s: {"mean": float(np.mean(np.concatenate(a))), "p99": float(np.percentile(np.concatenate(a), 99))}
            for s, a in angles.items()
        }
        table.append(row)
        rms = ", ".join(f"{c} {v:.3e} ({row['rms_ratio'][c]:.3f})" for c, v in row["rms"].items())
        gap, ang = row["gap_p95"], row["dihedral_deg"]
        print(f"  {bpv:4g} bpv: RMS {rms}; boundary gap p95 {gap['before']:.3e} -> {gap['after']:.3e} "
              f"({gap['after'] / gap['before']:.3f}); dihedral mean/p99 adaptive {ang['adaptive']['mean']:.2f}/"
              f"{ang['adaptive']['p99']:.1f}, quads {ang['quads']['mean']:.2f}/{ang['quads']['p99']:.1f}",
              flush=True)  # fmt: skip
    res["rates"] = table
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clips", default="horse-gallop,elephant-gallop")
    ap.add_argument("--frames", type=int, default=4, help="frames evaluated per clip (evenly spaced)")
    ap.add_argument("--samples", type=int, default=metrics.DEFAULT_SAMPLES)
    ap.add_argument("--json", default=None)
    ap.add_argument("--speed-only", action="store_true", help="side information and times only, no RMS")
    args = ap.parse_args()
    import tempfile

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.clips.split(","):
            if not (data_dir() / name).exists():
                print(f"{name}: not in {data_dir()}, skipped")
                continue
            out.append(bench_clip(name, args.frames, args.samples, Path(tmp), args.speed_only))
    common.keep(out)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    raise SystemExit(common.run(main, "post"))
