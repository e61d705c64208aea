"""FAMC's rate-distortion scored as rd.py scores ours: the anchors of rd.py's famc-all and
famc-k16-all.

    python tests/bench/famc.py [--clips horse-gallop] [--frames 48] [--segment 0|16]
                               [--python FAMC_PYTHON] [--work DIR]

Runs the MPEG-4 FAMC reference through ../shared/famc's scripts (its README says how to build
it; FAMC=its build folder), with the settings of DESIGN.md's anchors: 20-cluster affine
partition, qCoord 1, 3, 5, 7, 9, qAT 12, ratioWeights 1.0, each segment's first frame as Draco
14-bit, counted. ``--segment 0`` codes the frames as one segment (one key frame, famc-all);
``--segment 16`` as segments of 16 frames, each its own clip, bytes summed (famc-k16-all).
Each decoded frame, the key frames included, is then scored by rd.py's ``Scorer`` (100,000
surface samples per side) and the mean taken over every frame, as it plays; beside it, the
mean over frames 0, L/2 - 1 and L - 1 of each segment of L (DESIGN.md's 0/23/47; rd.py's
famc-k16 took 0/8/15), which gives a key frame, coded almost losslessly, a third of the
weight. Prints each rate and the clip's line of rd.py's anchors. ../shared/famc's scripts
need DracoPy, trimesh and libigl: ``--python`` names an interpreter that has them (by default
this one).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import common
import numpy as np
from common import data_dir
from scoring import Scorer

from geovideo.codec import mesh

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "famc"
QCOORDS = (1, 3, 5, 7, 9)
DRIVER = """
import sys
sys.path.insert(0, {shared!r})
import prep, run_one
prep.main("m", {src!r}, {prep!r}, nframes={n})
for q in {qs!r}:
    run_one.main("m", {src!r}, {prep!r}, {out!r} + str(q), 20, q, 12, 1.0, nframes={n}, eval_frames=(0,))
"""


def write_objs(folder: Path, frames: np.ndarray, faces: np.ndarray) -> None:
    """``frames`` as 1.obj .. N.obj, the names ../shared/famc's scripts read."""
    folder.mkdir(parents=True, exist_ok=True)
    tail = "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces)
    for i, x in enumerate(frames):
        (folder / f"{i + 1}.obj").write_text("".join(f"v {p:.7g} {q:.7g} {r:.7g}\n" for p, q, r in x) + tail)


def segment(seq: mesh.Sequence, first: int, count: int, work: Path, python: str, famc: str) -> dict[int, tuple]:
    """FAMC on frames first .. first + count - 1 as one clip: per qCoord, (bytes, decoded frames)."""
    src, prep, out = work / "src", work / "prep", work / "out"
    if not all((work / f"out{q}" / "result.json").exists() for q in QCOORDS):
        write_objs(src, np.asarray(seq.vertices[first : first + count]), np.asarray(seq.faces))
        driver = DRIVER.format(shared=str(SHARED), src=str(src), prep=str(prep), out=str(out), n=count, qs=QCOORDS)
        log = work / "famc.log"
        with open(log, "w") as fh:
            done = subprocess.run([python, "-c", driver], stdout=fh, stderr=subprocess.STDOUT,
                                  env={**os.environ, "FAMC": famc})  # fmt: skip
        if done.returncode:
            raise SystemExit(f"famc.py: the FAMC scripts failed on {work}: see {log}")
    if str(SHARED) not in sys.path:
        sys.path.insert(0, str(SHARED))  # its VRML reader, numpy only
    from wrlio import read_interpolator

    key = np.load(prep / "frame0_draco.npy")
    result = {}
    for q in QCOORDS:
        r = json.loads((work / f"out{q}" / "result.json").read_text())
        _, _, _, decoded = read_interpolator(str(work / f"out{q}" / "m_dec.wrl"))
        result[q] = (r["total_bytes"], np.concatenate([key[None], decoded], 0))
    return result


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--clips", default="horse-gallop,elephant-gallop,samba", help="clips of ../shared/data, comma-separated"
    )
    ap.add_argument("--frames", type=int, default=48, help="the first F frames of each clip (default 48)")
    ap.add_argument("--segment", type=int, default=0, help="frames per FAMC segment (0: all in one, the default)")
    ap.add_argument("--python", default=sys.executable, help="the interpreter for ../shared/famc's scripts")
    ap.add_argument(
        "--work", default="/tmp/geovideo-bench/famc", help="FAMC's inputs and outputs (kept: a rerun scores them again)"
    )
    ap.add_argument("--samples", type=int, default=100_000, help="surface samples per frame and side")
    return ap


def main() -> int:
    ap = parser()
    args = ap.parse_args()
    if args.segment < 0 or args.frames < 1:
        ap.error("--segment must be 0 or more and --frames 1 or more")
    if shutil.which(args.python) is None:
        raise SystemExit(f"famc.py: --python {args.python}: no such interpreter")
    famc = os.environ.get("FAMC", "")
    if not (Path(famc) / "build-linux/bin/FAMCEncoder").exists():
        raise SystemExit("famc.py: set FAMC to the folder ../shared/famc/build.sh built (build-linux/bin/FAMCEncoder)")
    figures = {}
    for name in args.clips.split(","):
        if not (data_dir() / name).exists():
            print(f"{name}: not in {data_dir()}, skipped")
            continue
        t0 = time.perf_counter()
        seq = mesh.load(str(data_dir() / name))
        n = min(args.frames, seq.frames)
        length = args.segment or n
        starts = list(range(0, n, length))
        if n % length:
            raise SystemExit(f"famc.py: {n} frames are not whole segments of {length}")
        parts = [segment(seq, s, length, Path(args.work) / f"{name}-{n}-{length}" / f"seg{s}", args.python, famc)
                 for s in starts]  # fmt: skip
        every = list(range(n))
        anchors_way = sorted({s + o for s in starts for o in (0, length // 2 - 1, length - 1)})
        sc = Scorer(mesh.Sequence(seq.vertices[:n], seq.faces), every, args.samples)
        V, faces = seq.vertices.shape[1], np.asarray(seq.faces)
        print(f"{name}: {n} frames of {V} vertices, FAMC segments of {length} frames", flush=True)
        rows = []
        for q in QCOORDS:
            nbytes = sum(p[q][0] for p in parts)
            decoded = np.concatenate([p[q][1] for p in parts], 0)
            errs = {t: sc.refs[t].compare(decoded[t], faces).rms for t in every}
            bpv = 8 * nbytes / (V * n)
            rms, theirs = float(np.mean(list(errs.values()))), float(np.mean([errs[t] for t in anchors_way]))
            rows.append({"qcoord": q, "bytes": nbytes, "bpv": bpv, "rms": rms, "rms_anchor_frames": theirs})
            print(f"  qCoord {q}: {bpv:.3f} bpv, RMS over every frame {rms:.3e}, over frames {anchors_way} "
                  f"{theirs:.3e} ({rms / theirs:.2f}x)", flush=True)  # fmt: skip
        points = ", ".join(f"({r['bpv']:.4g}, {r['rms']:.3e})".replace("e-0", "e-") for r in rows)
        print(f'  rd.py\'s anchors ({n} frames): "{name}": [{points}],')
        print(f"  {name}: {time.perf_counter() - t0:.0f} s", flush=True)
        figures[name] = {"frames": n, "segment": length, "rows": rows}
    common.keep(figures)
    return 0


def record_name(argv: list[str]) -> str:
    """famc, or famc-kL for segments of L frames: one record for each."""
    length = parser().parse_args(argv).segment
    return "famc" if length == 0 else f"famc-k{length}"


if __name__ == "__main__":
    raise SystemExit(common.run(main, record_name(sys.argv[1:])))
