"""Long clips in bounded memory (issue 18): ``geovideo encode MESHES`` (convert and encode in one
process) on a long clip and on its first frames, peak resident memory and time per frame.

    python tests/bench/scale.py [--clip samba] [--frames 3000] [--short 300] [--size 512]
                                [--synthetic-frames 18000] [--synthetic-short 1800]
                                [--synthetic-size 256] [--work DIR]

The long clip is ../shared/data's CLIP looped to --frames (OBJ + PC2); the short one is its
first --short frames. A synthetic creature (``mesh.synthetic.creature``, 2,562 vertices) of
--synthetic-frames, and its first --synthetic-short, are encoded at --synthetic-size (0 skips
one; a run with ``--clip ''`` records as scale-synthetic). Each encode runs in a fresh
process at the defaults (side information, the source mesh's refinement at --precision 16,
--workers the cores available). Printed: its peak RSS (the kernel's maxrss of that
process, so this process stays small), seconds, seconds per frame, and the long clip's time
per frame over the short one's.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import common  # tests/bench/common.py, beside this script
import numpy as np
from common import data_dir

from geovideo.codec import mesh
from geovideo.codec.mesh import synthetic


def looped(source: Path, frames: int, folder: Path) -> Path:
    """An OBJ + PC2 of ``frames`` frames: ``source``'s frames over and over, written a cycle at a time."""
    folder.mkdir(parents=True, exist_ok=True)
    obj = next(source.glob("*.obj"))
    seq = mesh.load(source)
    out = folder / obj.name
    if not (out.with_suffix(".pc2")).exists():
        shutil.copy(obj, out)
        tmp = out.with_suffix(".pc2.part")
        with open(tmp, "wb") as f:
            f.write(mesh.files.PC2_HEADER.pack(mesh.files.PC2_MAGIC, 1, seq.vertices.shape[1], 0.0, 1.0, frames))
            cycle = np.asarray(seq.vertices, dtype="<f4")
            for a in range(0, frames, len(cycle)):
                f.write(cycle[: frames - a].tobytes())
        os.replace(tmp, out.with_suffix(".pc2"))
    return folder


def creature(frames: int, folder: Path) -> Path:
    """The synthetic creature's ``frames`` frames as an OBJ + PC2, made in another process: an
    encode's maxrss counts this one's peak too (the kernel carries a parent's high-water mark
    through fork and exec), and the frames are made whole."""
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "creature.obj"
    if not out.with_suffix(".pc2").exists():
        maker = multiprocessing.get_context("spawn").Process(target=_write_creature, args=(frames, out))
        maker.start()
        maker.join()
        if maker.exitcode:
            raise SystemExit(f"making the synthetic creature failed: exit {maker.exitcode}")
    return folder


def _write_creature(frames: int, out: Path) -> None:
    v, f = synthetic.creature(frames, 4)
    mesh.write_obj(out, v[0], f)
    mesh.write_pc2(out.with_suffix(".pc2"), v)


def encode(meshes: Path, size: int, output: Path) -> tuple[float, float]:
    """Peak RSS (MB) and seconds of ``geovideo encode meshes`` in a fresh process."""
    cmd = [str(Path(sys.executable).with_name("geovideo")), "encode", str(meshes), "-o", str(output),
           "--size", str(size), "--quiet"]  # fmt: skip
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd)
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)}: exit {proc.returncode}")
    return usage.ru_maxrss / 1024, seconds


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clip", default="samba", help="a clip of ../shared/data (OBJ + PC2 or OBJ frames); '' skips it")
    ap.add_argument("--frames", type=int, default=3000, help="frames of the long clip (default 3000)")
    ap.add_argument("--short", type=int, default=300, help="frames of the short clip (default 300)")
    ap.add_argument("--size", type=int, default=512, help="grid size of the clip's encodes (default 512)")
    ap.add_argument("--synthetic-frames", type=int, default=18000, help="frames of the synthetic clip (0: skip it)")
    ap.add_argument("--synthetic-short", type=int, default=1800, help="frames of its short clip (default 1800)")
    ap.add_argument("--synthetic-size", type=int, default=256, help="its grid size (default 256)")
    ap.add_argument("--work", default="/tmp/geovideo-bench/scale", help="where the clips and outputs go")
    return ap


def record_name(argv: list[str]) -> str:
    """The record's name: ``scale``, or ``scale-synthetic`` for a run of the synthetic clip
    alone (``--clip ''``), which leaves the looped clip's record as it is."""
    return "scale" if parser().parse_args(argv).clip else "scale-synthetic"


def main() -> int:
    args = parser().parse_args()
    work = Path(args.work)
    figures = {}
    source = data_dir() / args.clip
    runs = []
    if args.clip and source.exists():
        runs += [(f"{args.clip}-{n}", looped(source, n, work / f"{args.clip}-{n}"), n, args.size)
                 for n in (args.short, args.frames)]  # fmt: skip
    elif args.clip:
        print(f"{source}: does not exist, skipped")
    if args.synthetic_frames:
        runs += [(f"creature-{n}", creature(n, work / f"creature-{n}"), n, args.synthetic_size)
                 for n in (args.synthetic_short, args.synthetic_frames) if n]  # fmt: skip
    for name, folder, frames, size in runs:
        rss, seconds = encode(folder, size, work / f"{name}.gvs")
        figures[name] = {"frames": frames, "size": size, "peak_rss_mb": round(rss, 1), "seconds": round(seconds, 1),
                         "ms_per_frame": round(1000 * seconds / frames, 1),
                         "bytes": (work / f"{name}.gvs").stat().st_size}  # fmt: skip
        print(f"{name}: {frames} frames at {size}^2: peak RSS {rss:.0f} MB, {seconds:.1f} s, "
              f"{1000 * seconds / frames:.1f} ms per frame", flush=True)  # fmt: skip
    for clip, few, many in ((args.clip, args.short, args.frames),
                            ("creature", args.synthetic_short, args.synthetic_frames)):  # fmt: skip
        short, long = figures.get(f"{clip}-{few}"), figures.get(f"{clip}-{many}")
        if short and long:
            ratio = long["ms_per_frame"] / short["ms_per_frame"]
            figures[f"{clip}_time_per_frame_ratio"] = round(ratio, 3)
            print(f"{clip}: time per frame, {many} frames over {few}: {ratio:.2f}x")
    common.keep(figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(common.run(main, record_name(sys.argv[1:])))
