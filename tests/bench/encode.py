"""Encoding on every core (issue 18): ``encode --workers N`` against one worker, same run.

    python tests/bench/encode.py [--clips elephant-gallop,horse-gallop] [--meshes DIR,...]
                                 [--workers 2] [--repeat 5] [--cache DIR]

Each clip is converted at the default size (cached in --cache) and encoded as ``geovideo
encode`` does (side information, the source mesh, --precision 16), with one worker and with
--workers threads, alternately, --repeat times each. Printed: the median seconds of each,
their ratio, every run's seconds (this machine's speed drifts between runs), and whether every
encode wrote the same bytes.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import common  # tests/bench/common.py, beside this script
from common import data_dir

from geovideo.codec import encode as encoder
from geovideo.codec import geometry_video, mesh, post


def encode(gv: geometry_video.GeometryVideo, side, transform, workers: int) -> tuple[float, bytes]:
    """Seconds and bytes of ``gv``'s encode as ``geovideo encode`` makes it, on ``workers`` threads."""
    t0 = time.perf_counter()
    data = encoder.encode_clip(gv.frames, gv.vertices, transform=transform, side=side, workers=workers,
                            source=encoder.Source(gv.connectivity, gv.positions), origin=gv.origin)  # fmt: skip
    return time.perf_counter() - t0, data


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default="elephant-gallop,horse-gallop", help="clips of ../shared/data, comma-separated")
    ap.add_argument("--meshes", default="", help="more clips: MESHES paths, comma-separated")
    ap.add_argument("--workers", type=int, default=2, help="threads of the parallel encode (default 2)")
    ap.add_argument("--repeat", type=int, default=5, help="encodes of each kind (default 5)")
    ap.add_argument("--cache", default="/tmp/geovideo-bench/encode")
    args = ap.parse_args()
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    transform = encoder.default_transform()  # OpenCL where a device builds the kernels, else numpy
    print(f"transform: {transform.name}", flush=True)
    paths = [data_dir() / c for c in args.clips.split(",") if c] + [Path(m) for m in args.meshes.split(",") if m]
    for path in paths:
        if not path.exists():
            print(f"{path}: does not exist, skipped")
            continue
        npz = cache / f"{path.name}.npz"
        if not npz.exists():
            seq = mesh.load(path)
            geometry_video.save(npz, geometry_video.convert(seq, geometry_video.auto_size(seq.vertices.shape[1])))
        gv = geometry_video.load(npz)
        tiles = gv.connectivity.charts
        side = post.side_info(gv.frames, gv.features, tiles=tiles)
        times = {1: [], args.workers: []}
        outputs = set()
        for _ in range(args.repeat):
            for w in times:
                seconds, data = encode(gv, side, transform, w)
                times[w].append(seconds)
                outputs.add(data)
        one, many = statistics.median(times[1]), statistics.median(times[args.workers])
        print(f"{path.name}: {gv.frames.shape[0]} frames of {gv.size}^2, {gv.vertices} vertices; encode median "
              f"{one:.1f} s with 1 worker, {many:.1f} s with {args.workers} ({one / many:.2f}x); "
              f"{'identical bytes' if len(outputs) == 1 else 'BYTES DIFFER'} over {2 * args.repeat} encodes",
              flush=True)  # fmt: skip
        print(f"  runs, s: 1 worker {', '.join(f'{t:.1f}' for t in times[1])}; {args.workers} workers "
              f"{', '.join(f'{t:.1f}' for t in times[args.workers])}", flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(common.run(main, "encode"))
