"""The connectivity block: what each of its streams costs, and how fast it packs and unpacks.

    python tests/bench/connectivity.py [--clips A.gvs,B.gvs] [--repeat 5] [--cache DIR]

Per clip: each stream's bytes and bits per face; the median seconds of the faces' decode
from the same stream by ``face_walk.decode`` (the walk in C) and the seconds of one decode by
``face_walk.decode_reference`` (the Python walk), their ratio and that both give the same
faces; the median seconds of the whole ``connectivity.unpack`` and of ``connectivity.pack``,
and that packing gives the block's own bytes back.

Default clip: elephant-gallop encoded by ``geovideo encode --size 512`` (cached in --cache).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import common  # tests/bench/common.py, beside this script
import numpy as np

from geovideo.codec import GvsFile
from geovideo.codec.source import connectivity, face_walk


def measure(path: Path, repeat: int) -> dict | None:
    """One clip's row (printed as it goes), or None where the file has no connectivity block."""
    h = GvsFile(path, unpack_source=False).header
    block = h.connectivity
    if not block:
        print(f"{path}: no connectivity block")
        return None
    fixed, streams, part = connectivity.streams_of(block)
    F = fixed[0]
    names = ["uv", "faces", *part]
    print(f"{path.name}: {h.vertices} vertices, {F} faces, block {len(block)} bytes "
          f"({8 * len(block) / F:.2f} bits per face)")  # fmt: skip
    for name, s in zip(names, streams):
        print(f"  {name:15s} {len(s):8d} bytes  {8 * len(s) / F:5.2f} bits per face")
    q = connectivity.places(streams[0], h.vertices, fixed[2])
    twice = connectivity.COUNT.unpack_from(part["collapsed faces"])[0] if "collapsed faces" in part else 0
    faces_args = (streams[1], q, F - twice, 1 if fixed[3] else -1)  # the walk leaves the collapsed faces out
    faces = face_walk.decode(*faces_args)
    faces_s = common.median_s(lambda: face_walk.decode(*faces_args), repeat)
    t0 = time.perf_counter()
    reference = face_walk.decode_reference(*faces_args)  # once: a Python walk is slow
    reference_s = time.perf_counter() - t0
    same_faces = bool(np.array_equal(reference, faces))
    conn = connectivity.unpack(block, h.vertices, h.height)
    unpack_s = common.median_s(lambda: connectivity.unpack(block, h.vertices, h.height), repeat)
    pack_s = common.median_s(lambda: connectivity.pack(conn), repeat)
    same_bytes = connectivity.pack(conn) == block
    print(f"  faces {faces_s:.3f} s (C walk); Python reference {reference_s:.3f} s: {reference_s / faces_s:.1f}x; "
          f"same faces: {same_faces}")  # fmt: skip
    print(f"  whole unpack {unpack_s:.3f} s; pack {pack_s:.3f} s; the block's own bytes: {same_bytes}")
    return {"clip": path.name, "vertices": h.vertices, "faces": F, "block_bytes": len(block),
            "streams": {n: len(s) for n, s in zip(names, streams)}, "faces_s": faces_s,
            "reference_faces_s": reference_s, "unpack_s": unpack_s, "pack_s": pack_s, "same_faces": same_faces,
            "same_bytes": same_bytes}  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default=None, help="comma-separated .gvs files with a connectivity block")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--cache", default="/tmp/geovideo-bench")
    args = ap.parse_args()
    paths = [Path(p) for p in args.clips.split(",")] if args.clips else [common.default_clip(Path(args.cache))[0]]
    rows = []
    for path in paths:
        row = measure(path, args.repeat)
        if row is None:
            return 1
        rows.append(row)
        if not (row["same_faces"] and row["same_bytes"]):
            return 1
    common.keep(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(common.run(main, "connectivity"))
