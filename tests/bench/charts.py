"""Clips of several parts and with handles (issue 15): round trip, playback, rate-distortion
against per-frame Draco, and what the empty pixels of a multi-chart video cost.

    python tests/bench/charts.py [--clips multi,genus2,wolf] [--meshes DIR[,DIR...]] [--frames 64]
                                 [--eval-frames 3] [--samples 100000] [--cache DIR] [--json OUT]

Clips: ``multi`` (``synthetic.multi_part_creature``: a body, two eyes and a genus-1 ring),
``genus2`` (``synthetic.double_torus``), ``wolf`` (../shared/data, three parts, six poses),
and any MESHES given with --meshes (a folder of OBJ frames, OBJ + PC2, glTF or USD). Each is
converted at the default size and encoded with the defaults (``encode``'s), then:

- round trip: the full stream decoded to the source mesh: the same faces (in the stream's
  canonical order), the vertex order kept, every part's boundary loops those of the source
  (a closed part closed), the largest vertex error against the precision's bound;
- playback: ``geovideo play --headless`` of the file, its summary line;
- rate-distortion: the source mesh at ``rd.SOURCE_RATES`` and per-frame Draco (8..14 bits),
  the same surface RMS (``rd.Scorer``), the BD-rate of ours against Draco;
- empty pixels (multi-chart clips): the first GOF's geometry video alone, coded as the
  encoder codes it (biharmonic fill, coefficients that reach no tile pixel left uncoded),
  with every coefficient coded, with a harmonic fill, and with the empty pixels at the clip's
  centre (zeros for the coder): the bytes each needs for the tiles' RMS the first reaches at
  1 bpv (and 0.25 and 4), as a ratio. "Every coefficient coded" over "as encoded" is what
  the empty pixels would cost on their own; the rest is the fill's effect on the
  coefficients a tile shares with them.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import common  # tests/bench/common.py, beside this script
import numpy as np
from common import data_dir
from peers import draco
from rd import SOURCE_RATES, ours_source
from scoring import Scorer

from geovideo.codec import clip, container, decode, encode, geometry_video, mesh, post
from geovideo.codec.container import GvsFile, bits_per_vertex
from geovideo.codec.eval import evaluate
from geovideo.codec.mesh import synthetic
from geovideo.codec.remesh import charts
from geovideo.codec.source import connectivity
from geovideo.codec.transform import default_transform

EMPTY_RATES = (0.25, 1.0, 4.0)


def sequence(name: str, frames: int) -> mesh.Sequence | None:
    if name == "multi":
        return mesh.Sequence(*synthetic.multi_part_creature(frames))
    if name == "genus2":
        return mesh.Sequence(*synthetic.double_torus(frames, 6))
    path = data_dir() / name if name == "wolf" else Path(name)
    if not path.exists():
        print(f"{name}: {path} does not exist, skipped")
        return None
    seq = mesh.load(path)
    return seq if seq.frames <= frames else mesh.Sequence(seq.vertices[:frames], seq.faces)


def _manifold(faces: np.ndarray, V: int, parts: bool = False):
    """The topology of ``faces`` with its non-manifold vertices parted per fan, as convert
    parts them (and with ``parts``, how many connected parts that leaves)."""
    faces = faces[~mesh.collapsed(faces)]
    parted, extra = mesh.split_fans(faces, V)  # (a face naming a vertex twice has no surface)
    n = V + (0 if extra is None else len(extra))
    topo = mesh.topology(parted, n)
    return (topo, len(charts.components(parted, n))) if parts else topo


def round_trip(seq: mesh.Sequence, f: GvsFile, transform) -> dict:
    h = f.header
    pos = decode.decode_file(f, decode.cuts(f), source=True, transform=transform).absolute()
    V = seq.vertices.shape[1]
    given = connectivity.canonical(h.source.as_given()[0])[0]  # as the source winds them
    same_faces = bool(np.array_equal(given, connectivity.canonical(seq.faces)[0]))
    loops, wound = [], mesh.orient(seq.faces, V)[0]  # loops need faces wound one way
    for part in charts.components(seq.faces, V):  # each part's boundary loops, source and decoded
        keep = np.isin(wound[:, 0], part)
        loops.append(sorted(map(len, _manifold(wound[keep], V).loops)))
    back = [sorted(map(len, _manifold(h.source.faces[np.isin(h.source.faces[:, 0], p)], V).loops))
            for p in charts.components(h.source.faces, V)]  # fmt: skip
    err = float(np.linalg.norm(pos - seq.vertices, axis=-1).max())
    return {"faces_identical": same_faces, "vertex_order_kept": pos.shape == seq.vertices.shape,
            "boundaries_kept": sorted(loops) == sorted(back), "closed_parts": sum(not lp for lp in loops),
            "parts": len(loops), "max_error": err, "bound": h.diagonal / 2**encode.DEFAULT_PRECISION}  # fmt: skip


def play(path: Path, out: Path) -> str:
    command = [sys.executable, "-m", "geovideo.player.cli", "play", str(path), "--headless", "--frames", "32"]
    run = subprocess.run([*command, "--out", str(out)], capture_output=True, text=True)
    lines = (run.stderr + run.stdout).strip().splitlines()
    return (lines[-1] if lines else "") + ("" if run.returncode == 0 else f" (exit {run.returncode})")


def _harmonic(frames: np.ndarray, tiles: np.ndarray) -> np.ndarray:
    from scipy.sparse.linalg import splu

    N = frames.shape[1]
    inside = (charts.labels(tiles, N) >= 0).ravel()
    e, t = np.flatnonzero(~inside), np.flatnonzero(inside)
    lap = charts.laplacian(N)
    flat = np.moveaxis(frames, 0, 2).reshape(N * N, -1).astype(np.float64)
    flat[e] = splu(lap[e][:, e].tocsc()).solve(-(lap[e][:, t] @ flat[t]))
    return np.moveaxis(flat.reshape(N, N, len(frames), 3), 2, 0).astype(np.float32)


def empty_pixels(gv: geometry_video.GeometryVideo, transform) -> dict:
    """Bytes at equal tile RMS of the first GOF's geometry video, four ways (module docstring)."""
    tiles = gv.connectivity.charts
    lab = charts.labels(tiles, gv.size)
    T = min(16, len(gv.frames))
    frames = gv.frames[:T]
    centre = (gv.frames.min(axis=(0, 1, 2)) + gv.frames.max(axis=(0, 1, 2))) / 2
    zeros = frames.copy()
    zeros[:, lab < 0] = centre
    src = encode.Source(gv.connectivity, gv.positions[:T], None)  # the layout only: no refinement
    ways = {"as encoded": (frames, src), "every coefficient": (frames, None),
            "harmonic fill": (_harmonic(frames, tiles), src), "zeros": (zeros, src)}  # fmt: skip
    curves = {}
    for name, (fr, source) in ways.items():
        data = encode.encode_clip(fr, gv.vertices, gof_size=T, transform=transform, source=source, origin=gv.origin)
        h, gofs = container.parse(data)[:2]
        dec, g = clip.ClipDecoder(h, transform), gofs[0]
        head = h.heads[0] if h.heads else g.length
        pts = []
        for nb in np.unique(np.geomspace(64, head, 48).astype(int)):
            rec, _ = dec.decode_gof(0, data[g.offset : g.offset + nb])
            pts.append((nb, float(np.sqrt(np.mean((rec[:, lab >= 0] - frames[:, lab >= 0]) ** 2)))))
        curves[name] = np.array(pts)
    ref = curves["as encoded"]
    out = {"empty_share": float(np.mean(lab < 0))}
    for bpv in EMPTY_RATES:
        nb = bpv * gv.vertices * T / 8
        rms = float(np.exp(np.interp(np.log(nb), np.log(ref[:, 0]), np.log(ref[:, 1]))))
        out[str(bpv)] = {
            name: float(np.exp(np.interp(np.log(rms), np.log(c[::-1, 1]), np.log(c[::-1, 0])))) / nb
            for name, c in curves.items()
        }  # fmt: skip
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default="multi,genus2,wolf", help="multi, genus2, wolf (comma-separated)")
    ap.add_argument("--meshes", default="", help="more clips: MESHES paths, comma-separated")
    ap.add_argument("--frames", type=int, default=64, help="frames of each clip (default 64)")
    ap.add_argument("--eval-frames", type=int, default=3, help="evenly spaced frames the RMS is measured on")
    ap.add_argument("--samples", type=int, default=100_000, help="surface samples per frame and side")
    ap.add_argument("--cache", default="/tmp/geovideo-bench/charts")
    ap.add_argument("--json", default=None, help="write every figure as JSON")
    args = ap.parse_args()
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    transform = default_transform()  # OpenCL where its kernels build, else the numpy reference
    report = {}
    for name in [c for c in args.clips.split(",") + args.meshes.split(",") if c]:
        seq = sequence(name, args.frames)
        if seq is None:
            continue
        V = seq.vertices.shape[1]
        label = Path(name).name
        size = geometry_video.auto_size(V)
        t0 = time.perf_counter()
        gv = geometry_video.convert(seq, size)
        convert_s = time.perf_counter() - t0
        multi = gv.connectivity.charts is not None
        t0 = time.perf_counter()
        source = encode.Source(gv.connectivity, gv.positions)
        side = post.side_info(gv.frames, gv.features, tiles=gv.connectivity.charts)
        data = encode.encode_clip(gv.frames, V, transform=transform, source=source, side=side, origin=gv.origin)
        encode_s = time.perf_counter() - t0
        path = cache / f"{label}.gvs"
        path.write_bytes(data)
        f = GvsFile(path)
        topo, pieces = _manifold(mesh.orient(seq.faces, V)[0], V, parts=True)  # the genus of the parted surface
        parts = len(charts.components(seq.faces, V))
        print(f"{label}: {seq.frames} frames, {V} vertices, {len(seq.faces)} faces, {parts} parts, genus "
              f"{(2 * pieces - topo.euler - len(topo.loops)) // 2} (over all parts), "
              f"{size}^2, {len(gv.connectivity.charts) if multi else 1} chart(s); convert {convert_s:.1f} s, "
              f"encode {encode_s:.1f} s, {len(data)} bytes ({bits_per_vertex(len(data), V, seq.frames):.2f} bpv)",
              flush=True)  # fmt: skip
        row = {"frames": seq.frames, "vertices": V, "size": size, "convert_s": convert_s, "encode_s": encode_s,
               "bytes": len(data)}  # fmt: skip
        row["round_trip"] = round_trip(seq, f, transform)
        rt = row["round_trip"]
        print(f"  round trip: faces identical {rt['faces_identical']}, vertex order kept {rt['vertex_order_kept']}, "
              f"boundaries kept {rt['boundaries_kept']} ({rt['closed_parts']} of {rt['parts']} parts closed), "
              f"max error {rt['max_error']:.3e} (bound {rt['bound']:.3e})")  # fmt: skip
        row["play"] = play(path, cache / f"{label}-frames")
        print(f"  play: {row['play']}", flush=True)
        sc = Scorer(seq, geometry_video.cut_frames(seq.frames, args.eval_frames), args.samples)
        rows = ours_source(seq, path, encode_s, sc, transform, "source") + draco(seq, sc)
        curves = {m: [(r["bpv"], r["rms"]) for r in rows if r["method"] == m] for m in ("source", "draco")}
        row["rd"] = rows
        row["bd_rate_vs_draco"] = evaluate.bd_rate(curves["draco"], curves["source"])
        print("  " + "  ".join(f"{r['method']}:{r['bpv']:.2f}->{r['rms']:.2e}" for r in rows))
        print(f"  BD-rate against per-frame Draco: {100 * row['bd_rate_vs_draco']:+.1f}% "
              f"(source rates {SOURCE_RATES[0]}..{SOURCE_RATES[-1]} bpv and the full stream)", flush=True)  # fmt: skip
        if multi:
            row["empty"] = ep = empty_pixels(gv, transform)
            print(f"  empty pixels: {100 * ep['empty_share']:.1f}% of the grid; bytes for the tiles' RMS of the "
                  "encode at B bpv (first GOF, geometry video only), against the encode:")  # fmt: skip
            for bpv in EMPTY_RATES:
                print(f"    {bpv:g} bpv: " + ", ".join(f"{k} {v:.3f}x" for k, v in ep[str(bpv)].items()))
        report[label] = row
    common.keep(report)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(common.run(main, "charts"))
