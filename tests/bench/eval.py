"""``geovideo eval`` on every core with fewer surface samples (issue 18), and what that costs in precision.

    python tests/bench/eval.py [--clip FILE.gvs --meshes MESHES] [--bpv 0.25,0.5,1,2,4,8]
                               [--repeat 1] [--workers N] [--precision-frames 3] [--cache DIR]

The clip's rate-distortion as ``geovideo eval`` measures it (every frame, the source mesh
where the file carries one), run alternately --repeat times each way:
- before: 100,000 samples per frame and side on one thread (eval's settings until issue 18);
- now: eval's defaults (``metrics.DEFAULT_SAMPLES``, one thread per core or --workers).
Printed: the median seconds of each and their ratio, both tables, and the largest relative
difference of each figure (RMS forward, backward, mean, worst frame) between them.

Precision of the default sample count: on --precision-frames evenly spaced frames at each
rate, the frame's RMS from 4 seeds at the default count against a 400,000-sample reference
(relative standard deviation and largest deviation). The clip's figures average every
frame's, so they vary less than one frame's.

Default clip: elephant-gallop encoded by ``geovideo encode --size 512`` (cached in --cache).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import common  # tests/bench/common.py, beside this script
import numpy as np

from geovideo.codec import GvsFile, clip, decode, geometry_video, mesh
from geovideo.codec.eval import evaluate, metrics
from geovideo.codec.transform.dwt_cl import OpenCLTransform

BEFORE_SAMPLES = 100_000
FIGURES = ("rms_f", "rms_b", "rms", "worst_rms")


def timed_eval(seq, gvs, rates, samples: int, workers: int, transform) -> tuple[float, list]:
    t0 = time.perf_counter()
    points, _ = evaluate.rate_distortion(seq, gvs, rates, samples=samples, transform=transform,
                                         source=bool(gvs.header.connectivity), workers=workers)  # fmt: skip
    return time.perf_counter() - t0, points


def precision(seq, gvs, rates, frames, transform) -> list[tuple[float, float, float]]:
    """Per rate: the largest relative standard deviation and deviation of a frame's RMS at the
    default count (4 seeds) from a 400,000-sample reference, over ``frames``."""
    h = gvs.header
    dec = clip.ClipDecoder(h, transform)
    source = bool(h.connectivity)
    out = []
    for r in rates:
        cut = decode.cuts(gvs, r)
        sds, devs = [], []
        for t in frames:
            k = t // h.gof_size
            d = decode.gof(dec, gvs, k, cut[k], None, source)
            rec = d.absolute(t - d.first).reshape(-1, 3).astype(np.float64)
            faces = seq.faces if source else d.faces(t - d.first)
            orig = np.asarray(seq.vertices[t], np.float64)

            def rms(n: int, seed: int, orig=orig, rec=rec, faces=faces) -> float:
                return metrics.surface_rms(orig, seq.faces, rec, faces, n, seed).rms

            ref = rms(400_000, 1000)
            est = np.array([rms(metrics.DEFAULT_SAMPLES, 2 * s) for s in range(4)])
            sds.append(np.std(est) / ref)
            devs.append(np.max(np.abs(est - ref)) / ref)
        out.append((r, max(sds), max(devs)))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clip", type=Path, help="a .gvs file (default: an elephant-gallop encode)")
    ap.add_argument("--meshes", type=Path, help="the MESHES it was made from (needed with --clip)")
    ap.add_argument("--bpv", default="0.25,0.5,1,2,4,8", help="rates, comma-separated (default 0.25,0.5,1,2,4,8)")
    ap.add_argument("--repeat", type=int, default=1, help="evals of each kind, alternately (default 1)")
    ap.add_argument("--workers", type=int, default=None, help="threads of the default eval (default: the cores)")
    ap.add_argument("--precision-frames", type=int, default=3, help="frames of the precision study (0: none)")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/geovideo-bench"))
    args = ap.parse_args()
    if args.clip is None:
        args.clip, args.meshes = common.default_clip(args.cache)
    elif args.meshes is None:
        ap.error("--clip needs --meshes")
    rates = [float(b) for b in args.bpv.split(",")]
    gvs = GvsFile(args.clip)
    seq = mesh.load(args.meshes, gvs.header.frame_rate)
    transform = OpenCLTransform()
    print(f"{args.clip} against {args.meshes}: {seq.frames} frames, {seq.vertices.shape[1]} vertices, "
          f"rates {rates}, {'source mesh' if gvs.header.connectivity else 'grid'}")  # fmt: skip
    times: dict[str, list[float]] = {"before": [], "now": []}
    tables = {}
    for i in range(args.repeat):
        for kind, samples, workers in (("before", BEFORE_SAMPLES, 1), ("now", metrics.DEFAULT_SAMPLES, args.workers)):
            s, tables[kind] = timed_eval(seq, gvs, rates, samples, workers, transform)
            times[kind].append(s)
            print(f"  run {i + 1}: {kind:6} {s:7.1f} s", flush=True)
    before, now = statistics.median(times["before"]), statistics.median(times["now"])
    cores = args.workers or len(os.sched_getaffinity(0))
    print(f"\nbefore ({BEFORE_SAMPLES} samples, 1 thread): median {before:.1f} s")
    print(f"now    ({metrics.DEFAULT_SAMPLES} samples, {cores} threads): median {now:.1f} s")
    print(f"speed-up: {before / now:.2f}x (medians of {args.repeat})\n")
    print(f"{'bpv':>7} " + " ".join(f"{f + ' before':>16} {f + ' now':>13} {'diff':>7}" for f in FIGURES))
    worst = dict.fromkeys(FIGURES, 0.0)
    for b, n in zip(tables["before"], tables["now"]):
        cells = []
        for f in FIGURES:
            x, y = getattr(b, f), getattr(n, f)
            worst[f] = max(worst[f], abs(y - x) / x)
            cells.append(f"{x:16.4e} {y:13.4e} {100 * (y - x) / x:+6.2f}%")
        print(f"{b.bpv:7.3f} " + " ".join(cells))
    print("largest relative difference: " + ", ".join(f"{f} {100 * v:.2f}%" for f, v in worst.items()))
    figures = {"before_s": times["before"], "now_s": times["now"], "speedup": before / now,
               "largest_difference": worst, "samples": metrics.DEFAULT_SAMPLES, "threads": cores}  # fmt: skip
    if args.precision_frames:
        frames = [int(t) for t in geometry_video.cut_frames(seq.frames, args.precision_frames)]
        print(f"\nprecision of {metrics.DEFAULT_SAMPLES} samples: a frame's RMS over 4 seeds against 400000 samples, "
              f"frames {frames}")  # fmt: skip
        rows = precision(seq, gvs, rates, frames, transform)
        for r, sd, dev in rows:
            print(
                f"  {r:5g} bpv: relative sd {100 * sd:.2f}% (largest over frames), largest deviation {100 * dev:.2f}%"
            )
        figures["precision"] = [{"bpv": r, "sd": sd, "deviation": dev} for r, sd, dev in rows]
    common.keep(figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(common.run(main, "eval"))
