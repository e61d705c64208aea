"""Benchmark: mesh sequence -> geometry video on the clips of ../shared/data.

For each clip, in a fresh child process (so peak memory is the clip's own): load, convert
(validate, cut and parametrize, sample) at N x N, the peak resident memory after
conversion, then the remeshing error (RMS of DESIGN.md, 100k samples per frame and side)
on every frame: mean, worst frame, and worst as a fraction of the diagonal.

    python tests/bench/geometry_video.py [--size 512] [--clips horse-gallop,elephant-gallop,samba]
                                         [--frames 0] [--samples 100000] [--json out.json]

Targets (issue 3): worst-frame remeshing error at 512^2 <= 1.5e-4 (elephant) and <= 1.6e-4
(horse); convert <= 20 s (horse), <= 60 s (elephant), <= 40 s (samba) on 2 cores; peak
memory <= 3 GB (elephant).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import resource
import sys
import time
from pathlib import Path

import common  # tests/bench/common.py, beside this script
import numpy as np

DATA = Path(os.environ.get("GEOVIDEO_DATA", Path(__file__).resolve().parents[3] / "shared" / "data"))
CLIPS = {
    "horse-gallop": ("horse-gallop", 1.6e-4, 20.0),
    "elephant-gallop": ("elephant-gallop/elephant-gallop.obj", 1.5e-4, 60.0),
    "samba": ("samba/samba.obj", None, 40.0),
}


def run_clip(name: str, size: int, frames: int, samples: int, queue) -> None:
    from geovideo.codec import geometry_video, mesh
    from geovideo.codec.eval import metrics

    spec, _, _ = CLIPS[name]
    t0 = time.perf_counter()
    seq = mesh.load(DATA / spec)
    t_load = time.perf_counter() - t0
    t0 = time.perf_counter()
    gv = geometry_video.convert(seq, size)
    t_convert = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    which = None if frames == 0 else geometry_video.cut_frames(seq.frames, frames)
    t0 = time.perf_counter()
    errs = metrics.remeshing_error(seq, gv.frames, which, samples, origin=gv.origin)
    t_err = time.perf_counter() - t0
    rms = np.array([e.rms for e in errs])
    worst = int(np.argmax(rms))
    queue.put({
        "clip": name, "frames": seq.frames, "vertices": seq.vertices.shape[1], "size": size,
        "load_s": t_load, "convert_s": t_convert, "times": gv.info["times"], "peak_mb": peak_mb,
        "stretch": gv.stretch, "cut_edges": gv.info["cut_edges"], "cut_rounds": gv.info["cut_rounds"],
        "rms_mean": float(rms.mean()), "rms_worst": float(rms[worst]),
        "worst_frame": int(which[worst] if which is not None else worst),
        "rms_f_mean": float(np.mean([e.rms_f for e in errs])), "rms_b_mean": float(np.mean([e.rms_b for e in errs])),
        "worst_diag": float(rms[worst] / errs[worst].diagonal), "error_frames": len(errs), "error_s": t_err,
    })  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--clips", default=",".join(CLIPS))
    ap.add_argument("--frames", type=int, default=0, help="frames whose error is measured (0: all)")
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    if not DATA.is_dir():
        print(f"{DATA} is absent: nothing to measure", file=sys.stderr)
        return 1
    ctx = mp.get_context("spawn")
    rows = []
    for name in args.clips.split(","):
        queue = ctx.Queue()
        p = ctx.Process(target=run_clip, args=(name, args.size, args.frames, args.samples, queue))
        p.start()
        row = queue.get()
        p.join()
        rows.append(row)
        _, target_rms, target_s = CLIPS[name]
        t = row["times"]
        print(f"{name}: {row['frames']} frames, {row['vertices']} vertices, {args.size}^2")
        print(f"  load {row['load_s']:.1f} s + convert {row['convert_s']:.1f} s (validate {t['validate']:.1f}, "
              f"cut and parametrize {t['cut and parametrize']:.1f}, sample {t['sample']:.1f}) = "
              f"{row['load_s'] + row['convert_s']:.1f} s   target <= {target_s:.0f} s")  # fmt: skip
        print(f"  peak memory {row['peak_mb']:.0f} MB; stretch {row['stretch']:.3f}, {row['cut_edges']} cut edges "
              f"after {row['cut_rounds']} rounds")  # fmt: skip
        goal = f"   target <= {target_rms:.2g}" if target_rms else ""
        print(f"  remeshing error over {row['error_frames']} frames: mean {row['rms_mean']:.3e} "
              f"(forward {row['rms_f_mean']:.3e}, backward {row['rms_b_mean']:.3e}), worst {row['rms_worst']:.3e} "
              f"at frame {row['worst_frame'] + 1} ({100 * row['worst_diag']:.4f}% of the diagonal){goal}; "
              f"measured in {row['error_s']:.0f} s", flush=True)  # fmt: skip
    common.keep(rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(common.run(main, "geometry_video"))
