"""The connectivity block: what each of its streams costs, and how fast it packs and unpacks.

    python tests/bench/connectivity.py [--clips A.gvs,B.gvs] [--repeat 5] [--cache DIR]

Per clip: each stream's bytes and bits per face; the median seconds of ``connectivity.unpack``
(the face walk in C, near candidates searched once per first corner) and of the same block
decoded by the Python reference (``face_walk._walk`` after a search per face, which is how
unpack ran before the C walk), their ratio, and that both give the same faces; the median
seconds of ``connectivity.pack`` and that it gives the block's own bytes back.

Default clip: elephant-gallop encoded by ``geovideo encode --size 512`` (cached in --cache).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import common  # tests/bench/common.py, beside this script
import numpy as np

from geovideo.codec import GvsFile
from geovideo.codec.source import connectivity, face_walk
from geovideo.codec.source.packing import inflate, unpack_indices

STREAMS = ("uv", "face counts", "face ranks", "face escapes", "vt indices", "vt", "twins", "charts")


def reference_faces(block: bytes, conn: connectivity.Connectivity) -> np.ndarray:
    """The block's faces through the Python walk, from the streams as ``face_walk.decode`` reads them."""
    (F, _, bits, orient, _, _, _), streams = connectivity._split(block)
    q = np.rint(conn.uv * ((1 << bits) - 1)).astype(np.int64)  # a one-chart clip: uv as stored
    V, sign = len(q), 1 if orient else -1
    a = np.repeat(np.arange(V), unpack_indices(inflate(streams[1], 4 * V, ""), V, "plain", F + 1, ""))
    ranks = np.frombuffer(inflate(streams[2], 2 * F, ""), np.uint8)
    n = int(np.sum(ranks == face_walk.ESCAPE))
    escapes = unpack_indices(inflate(streams[3], 4 * n, ""), n, "plain", V, "")
    near = face_walk._candidates(q, 2 * q[a], a, None, sign)
    return face_walk._walk(q, a, near, sign, ranks=ranks, escapes=escapes.tolist())


def measure(path: Path, repeat: int) -> dict | None:
    """One clip's row (printed as it goes), or None where the file has no connectivity block."""
    h = GvsFile(path, unpack_source=False).header
    block = h.connectivity
    if not block:
        print(f"{path}: no connectivity block")
        return None
    fixed, streams = connectivity._split(block)
    F, flags = fixed[0], fixed[5]
    names = [n for n in STREAMS if (n not in ("vt indices", "vt") or flags & 1) and (n != "twins" or flags & 4)]
    names = [n for n in names if n != "charts" or flags & 2]
    print(f"{path.name}: {h.vertices} vertices, {F} faces, block {len(block)} bytes "
          f"({8 * len(block) / F:.2f} bits per face)")  # fmt: skip
    for name, s in zip(names, streams):
        print(f"  {name:13s} {len(s):8d} bytes  {8 * len(s) / F:5.2f} bits per face")
    conn = connectivity.unpack(block, h.vertices, h.height)
    unpack_s = common.median_s(lambda: connectivity.unpack(block, h.vertices, h.height), repeat)
    same_faces, reference_s = True, float("nan")  # the reference reads uv as stored: one chart, no twins
    if h.charts is None and conn.twins is None:
        reference_s = common.median_s(lambda: reference_faces(block, conn), max(1, repeat // 2))
        same_faces = bool(np.array_equal(reference_faces(block, conn), conn.faces))
    pack_s = common.median_s(lambda: connectivity.pack(conn), repeat)
    same_bytes = connectivity.pack(conn) == block
    print(f"  unpack {unpack_s:.3f} s (C walk); Python reference walk {reference_s:.3f} s: "
          f"{reference_s / unpack_s:.1f}x; same faces: {same_faces}")  # fmt: skip
    print(f"  pack {pack_s:.3f} s; the block's own bytes: {same_bytes}")
    return {"clip": path.name, "vertices": h.vertices, "faces": F, "block_bytes": len(block),
            "streams": {n: len(s) for n, s in zip(names, streams)}, "unpack_s": unpack_s,
            "reference_unpack_s": reference_s, "pack_s": pack_s, "same_faces": same_faces,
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
