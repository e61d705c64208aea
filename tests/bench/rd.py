"""Rate-distortion against the peers a user would pick (issue 7), on ../shared/data.

    python tests/bench/rd.py [--clips horse-gallop,elephant-gallop,samba] [--max-frames 48]
                             [--eval-frames 16] [--samples 100000] [--x265-preset slow]
                             [--methods ours,draco,...] [--gof 16] [--temporal-levels 4]
                             [--temporal-filter klt] [--spatial-levels N] [--cache DIR] [--out DIR]

Per sequence (its first --max-frames frames: samba has 175, the others 48), every method is
measured with the same metric (``metrics``: RMS of the METRO-style two-sided distance to the
original meshes, --samples per frame and side, on --eval-frames evenly spaced frames, the
same reference structures for every method; sixteen, so that a peer's key frame, x265's intra
frame or zstd's first, weighs about what it does in the clip, not a third as with three) and
the same bpv (8 x bytes / (original vertices x frames), every frame's bytes counted, the first
frame's included: all methods are intra at frame 0):

- ours: one encode at 512^2 with side information (header, index and side information
  counted), truncated to 12 rates from 0.25 to 16 bpv (``clip.prefix_for_bpv``), stitched
  and smoothed as the player shows it;
- Draco per frame (DracoPy, quantization 8..14 bits, compression level 10): each frame a
  complete mesh, so its connectivity is paid in every frame (that is what per-frame Draco
  sends);
- x265 Main 4:4:4 12-bit on our geometry video (PyAV's libx265, gbrp12le, a crf sweep): each
  coordinate quantized to 12 bits over the clip's range (24 bytes of range counted);
  connectivity is the grid's, implicit, as for ours. By default x265 codes the 48 frames as
  one open GOP (one intra frame): the random access of ours with ``--gof 48``; ``x265-k16``
  closes a GOP every 16 frames, as our default 16-frame GOFs are;
- JPEG 2000 per frame on our geometry video (imagecodecs/OpenJPEG, 12 bits, irreversible
  9/7, fixed-quality layers in dB), the same quantization and accounting as x265;
- 12- and 16-bit quantization of the original vertices + frame differences + zstd-19, with the
  connectivity (the faces, zstd-19) counted once;
- source (``source-N`` at N^2; plain ``source`` at the encoder's default size, ``--size
  auto``): the default encode, which carries the source connectivity and a refinement layer
  to ``--precision 16``, decoded to the source mesh as decode and play give it by default
  (its faces; positions sampled from the stitched geometry video, plus the refinement), at
  SOURCE_RATES and the full stream, every byte counted (connectivity included);
- famc: the MPEG-4 FAMC reference's points as measured in ../shared/DESIGN.md ("anchors":
  openFAMC, 20-cluster affine partition, 48 frames, frame 0 as Draco 14-bit counted, surface
  RMS of frames 0/23/47): fixed numbers, for the BD-rate only (no encode here). All 48 frames
  are one FAMC segment, one key frame for the clip: the random access of ours with ``--gof 48``;
- famc-k16: the same FAMC with a key frame every 16 frames (our default GOFs' random access):
  ../shared/famc's scripts run on frames 1-16, 17-32 and 33-48 as three clips, each with its
  first frame as Draco 14-bit, bytes summed, the RMS averaged over frames 0/8/15 of each (a
  key frame one in three, as 0/23/47 are); measured here (FAMC_K16);
- famc-all, famc-k16-all: the same FAMC streams, their decoded frames scored by this file's
  ``Scorer`` (100,000 samples) on every frame, so the mean counts a key frame once per
  segment, as it plays. The anchors above give a key frame, coded almost losslessly, a third of
  the mean, which puts FAMC's error below its mean over the clip. Measured here; with
  ``--max-frames 24``, horse's first gallop cycle (its 48 frames are that cycle played twice,
  which one segment codes the second time for less), frames 1-24 as one segment. A peer
  without anchors for the clip and frame count is left out.

Beside the BD-rates, for each ``source`` method: the BD-rate against Draco over Draco's whole
range (our curve covers it), the fraction of Draco q12's bits at which we reach its RMS, and
the RMS at the full stream against the remeshing floor.

Output: a table per sequence on stdout and in --out/rd.json (bpv, RMS, RMS as % of the
diagonal, encode and decode seconds for the whole sequence), a log-log plot per sequence
(--out/rd_NAME.png, the remeshing floor of each grid size dashed) and the BD-rate of ours
against each peer over the RMS range both cover (``evaluate.bd_rate``). Geometry videos and
encodes are cached in --cache (encodes again once the codec's source has changed:
``common.encoded_here``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import common
import numpy as np
from common import data_dir
from peers import draco, jpeg2000, x265, zstd_deltas
from scoring import Scorer, point

from geovideo.codec import clip, decode, encode, geometry_video, mesh, post
from geovideo.codec.container import GvsFile
from geovideo.codec.eval import evaluate
from geovideo.codec.transform import default_transform

OUR_RATES = (0.25, 0.4, 0.6, 1, 1.5, 2, 3, 4, 6, 8, 11, 16)
SOURCE_RATES = OUR_RATES + (24,)  # and the full stream
FAMC = {  # (bpv, RMS) of openFAMC on the first 48 frames; ../shared/DESIGN.md, "Anchors"
    "horse-gallop": [(0.64, 2.22e-3), (0.87, 1.40e-3), (1.61, 7.02e-4), (3.46, 1.93e-4), (6.59, 5.1e-5)],
    "samba": [(0.72, 3.17e-3), (1.24, 1.19e-3), (2.46, 3.50e-4), (5.10, 9.58e-5), (9.25, 2.88e-5)],
    "elephant-gallop": [(0.37, 1.91e-3), (0.50, 1.40e-3), (0.96, 6.62e-4), (2.18, 2.30e-4), (4.40, 6.40e-5)],
}
FAMC_K16 = {  # the same settings, a key frame every 16 frames (famc-k16 above), qCoord 1, 3, 5, 7, 9
    "horse-gallop": [(1.685, 3.039e-3), (2.326, 1.255e-3), (3.742, 3.884e-4), (6.307, 1.066e-4), (10.18, 3.208e-5)],
    "samba": [(1.951, 2.434e-3), (2.815, 7.857e-4), (4.475, 2.299e-4), (7.509, 6.669e-5), (12.12, 2.160e-5)],
    "elephant-gallop": [(1.087, 3.101e-3), (1.458, 1.416e-3), (2.337, 4.655e-4), (4.176, 1.452e-4), (7.086, 4.231e-5)],
}
FAMC_ALL = {  # famc's streams, the RMS over every frame (famc-all above; tests/bench/famc.py)
    "horse-gallop": [(0.640, 4.430e-3), (0.873, 2.314e-3), (1.605, 9.444e-4), (3.457, 2.799e-4), (6.586, 6.613e-5)],
    "samba": [(0.715, 3.709e-3), (1.241, 1.383e-3), (2.460, 4.492e-4), (5.097, 1.337e-4), (9.253, 3.291e-5)],
    "elephant-gallop": [(0.367, 3.955e-3), (0.503, 2.121e-3), (0.954, 9.284e-4), (2.176, 3.325e-4), (4.404, 8.200e-5)],
}
FAMC_ALL_24 = {  # the same on frames 1-24 as one segment: horse's first gallop cycle
    "horse-gallop": [(1.159, 4.842e-3), (1.575, 2.324e-3), (2.588, 7.964e-4), (4.715, 2.251e-4), (8.095, 5.468e-5)],
}
FAMC_K16_ALL = {  # famc-k16's streams, the RMS over every frame (tests/bench/famc.py --segment 16)
    "horse-gallop": [(1.685, 3.695e-3), (2.326, 1.640e-3), (3.742, 5.279e-4), (6.307, 1.417e-4), (10.18, 3.498e-5)],
    "samba": [(1.951, 2.750e-3), (2.815, 9.907e-4), (4.475, 3.003e-4), (7.509, 8.605e-5), (12.12, 2.210e-5)],
    "elephant-gallop": [(1.087, 3.854e-3), (1.458, 1.870e-3), (2.337, 6.338e-4), (4.176, 1.958e-4), (7.086, 5.012e-5)],
}
ANCHORS = {  # (method, frames of the clip): the anchors
    ("famc", 48): FAMC,
    ("famc-k16", 48): FAMC_K16,
    ("famc-all", 48): FAMC_ALL,
    ("famc-all", 24): FAMC_ALL_24,
    ("famc-k16-all", 48): FAMC_K16_ALL,
}
PEERS_WITH_ANCHORS = {m for m, _ in ANCHORS}


def geometry_video_of(name: str, seq: mesh.Sequence, cache: Path, size: int = 512):
    """The N x N geometry video of ``seq`` (cached in ``cache``)."""
    cache.mkdir(parents=True, exist_ok=True)
    npz = cache / (f"{name}-{seq.frames}" + ("" if size == 512 else f"-{size}") + ".npz")
    if not npz.exists() or geometry_video.load(npz).connectivity is None:  # an older convert's: no source mesh
        t0 = time.perf_counter()
        geometry_video.save(npz, geometry_video.convert(seq, size))
        print(f"  converted in {time.perf_counter() - t0:.0f} s", flush=True)
    return geometry_video.load(npz)


def encoded(
    name: str, seq: mesh.Sequence, cache: Path, transform, size: int = 512,
    gof: tuple[int, int, str, int | None] = (16, 4, "klt", None), source: bool = False,
):  # fmt: skip
    """(geometry video, its full encode with side information and ``gof`` = (frames per GOF,
    temporal levels, temporal filter, spatial levels or None for the default), cached, the
    encode's seconds)."""
    gv = geometry_video_of(name, seq, cache, size)
    spatial = clip.default_spatial_levels(size, size) if gof[3] is None else gof[3]
    stem = (
        f"{name}-{seq.frames}"
        + ("" if size == 512 else f"-{size}")
        + ("" if gof[:2] == (16, 4) else f"-g{gof[0]}t{gof[1]}")
        + ("" if gof[2] == "klt" else f"-{gof[2]}")
        + ("" if gof[3] is None else f"-s{spatial}")
        + ("-source" if source else "")
    )
    gvs, timing = cache / f"{stem}.gvs", cache / f"{stem}.encode_s"
    cached = GvsFile(gvs).header if common.encoded_here(gvs) else None  # none, or an older encoder's
    stale = not cached or (cached.temporal_filter, cached.spatial_levels) != (gof[2], spatial)
    if stale or bool(cached.connectivity) != source:
        t0 = time.perf_counter()
        side = post.side_info(gv.frames, gv.features)
        reference = encode.Source(gv.connectivity, gv.positions)
        data = encode.encode_clip(gv.frames, vertices=seq.vertices.shape[1], gof_size=gof[0], temporal_levels=gof[1],
                                temporal_filter=gof[2], spatial_levels=spatial, transform=transform, side=side,
                                source=reference if source else None, reference=reference,
                                origin=gv.origin)  # fmt: skip
        gvs.write_bytes(data)
        common.mark_encoded(gvs)
        timing.write_text(f"{time.perf_counter() - t0:.3f}")
    return gv, gvs, float(timing.read_text()) if timing.exists() else float("nan")


def ours(seq, gv, gvs_path, enc_s, sc: Scorer, transform, label: str = "ours") -> list[dict]:
    f = GvsFile(gvs_path)
    h = f.header
    proc = post.processor(h, post.default_steps("grid"), transform)
    out = []
    for rate in OUR_RATES:
        t0 = time.perf_counter()
        d = decode.decode_file(f, decode.cuts(f, rate), False, proc, transform)
        dec_s = time.perf_counter() - t0
        out.append(point(label, rate, d.nbytes, seq.vertices.shape[1], seq.frames, sc.grid(d.absolute()), enc_s,
                         dec_s))  # fmt: skip
    return out


def ours_source(seq, gvs_path, enc_s, sc: Scorer, transform, label: str) -> list[dict]:
    """Our default encode decoded to the source mesh as decode and play do by default
    (``post.default_steps``), at SOURCE_RATES and the full stream."""
    f = GvsFile(gvs_path)
    h = f.header
    proc = post.processor(h, post.default_steps("source"), transform)
    full, least = h.bpv(f.size), h.bpv(f.index_bytes)  # below the header and index nothing decodes
    out = []
    for rate in [r for r in SOURCE_RATES if least < r < full] + [full]:
        t0 = time.perf_counter()
        d = decode.decode_file(f, decode.cuts(f, rate), True, proc, transform)
        dec_s = time.perf_counter() - t0
        err = sc.mesh({t: (d.absolute(t), seq.faces) for t in sc.which})
        out.append(point(label, round(rate, 3), d.nbytes, seq.vertices.shape[1], seq.frames, err, enc_s, dec_s))
    return out


def rate_at(curve: list[tuple[float, float]], rms: float) -> float:
    """The bpv at which ``curve`` (bpv, RMS) reaches ``rms`` (log-log interpolation; NaN outside)."""
    pts = evaluate.pareto(curve)
    for (b0, e0), (b1, e1) in zip(pts, pts[1:]):
        if e1 <= rms <= e0:
            w = (np.log(rms) - np.log(e0)) / (np.log(e1) - np.log(e0)) if e1 < e0 else 0.0
            return float(np.exp(np.log(b0) + w * (np.log(b1) - np.log(b0))))
    return float("nan")


def plot(name: str, rows: list[dict], floors: dict[int, float], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    for method in dict.fromkeys(r["method"] for r in rows):
        pts = sorted((r["bpv"], r["rms"]) for r in rows if r["method"] == method)
        mine = method.startswith(("ours", "source"))
        ax.loglog(*zip(*pts), "o-" if mine else ".-", label=method, lw=2 if mine else 1)
    for (size, floor), shade in zip(sorted(floors.items(), reverse=True), ("0.4", "0.6", "0.75", "0.85")):
        ax.axhline(floor, ls="--", color=shade, label=f"remeshing floor {size}\u00b2: {floor:.3g}")
    ax.set_xlabel("bits per vertex per frame (every byte counted)")
    ax.set_ylabel("RMS surface distance (model units)")
    ax.set_title(name)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default="horse-gallop,elephant-gallop,samba")
    ap.add_argument("--max-frames", type=int, default=48, help="frames of each sequence used (default 48)")
    ap.add_argument(
        "--eval-frames", type=int, default=16, help="evenly spaced frames the RMS is measured on (default 16)"
    )
    ap.add_argument("--samples", type=int, default=100_000, help="surface samples per frame and side")
    ap.add_argument("--x265-preset", default="slow", help="x265 preset (the paper: veryslow, ~5x slower here)")
    ap.add_argument(
        "--methods", default="ours,draco,x265,jpeg2000,zstd",
        help="comma-separated; source and source-N: the default encode decoded to the source mesh (at the "
        "encoder's --size auto, or N^2); famc: the FAMC anchors of DESIGN.md (one key frame); famc-k16: "
        "FAMC with a key frame every 16 frames, measured here; famc-all, famc-k16-all: the same FAMC streams "
        "scored on every frame; "
        "ours-N and x265-N add ours and x265 on an N x N geometry video (default: 512^2), "
        "ours-haar and ours-N-haar ours with the paper's Haar along time (ours-cdf97: CDF 9/7); "
        "x265-kK and x265-N-kK x265 with a closed GOP of K frames (our K-frame GOFs' random access)",
    )  # fmt: skip
    ap.add_argument("--gof", type=int, default=16, help="our encodes' frames per GOF (default 16)")
    ap.add_argument("--temporal-levels", type=int, default=4, help="our encodes' levels along time (default 4)")
    ap.add_argument("--temporal-filter", default="klt", choices=("klt", "cdf97", "haar"), help="ours along time (klt)")
    ap.add_argument("--spatial-levels", type=int, default=None, help="ours in space (default: the encoder's)")
    ap.add_argument("--cache", default="/tmp/geovideo-bench")
    ap.add_argument("--out", default="rd-out")
    return ap


def record_name(argv: list[str]) -> str:
    """The record's name: ``rd`` at the default 16-frame GOFs, ``rd-gofN`` for another
    length, which leaves the default's record as it is (both are in docs/benchmarks.md)."""
    gof = parser().parse_args(argv).gof
    return "rd" if gof == 16 else f"rd-gof{gof}"


def main() -> int:
    args = parser().parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    methods = args.methods.split(",")
    gof = (args.gof, args.temporal_levels, args.temporal_filter, args.spatial_levels)
    transform = default_transform()  # OpenCL where its kernels build, else the numpy reference
    report = {}
    t_all = time.perf_counter()
    for name in args.clips.split(","):
        folder = data_dir() / name
        if not folder.exists():
            print(f"{name}: not in {data_dir()}, skipped")
            continue
        t0 = time.perf_counter()
        seq = mesh.load(str(folder))
        if seq.frames > args.max_frames:
            seq = mesh.Sequence(seq.vertices[: args.max_frames], seq.faces)
        print(f"{name}: {seq.frames} frames of {seq.vertices.shape[1]} vertices", flush=True)
        grid_methods = [m for m in methods if not m.startswith(("source", "famc"))]
        auto = geometry_video.auto_size(seq.vertices.shape[1])
        gv = geometry_video_of(name, seq, Path(args.cache), 512 if grid_methods else auto)
        sc = Scorer(seq, geometry_video.cut_frames(seq.frames, args.eval_frames), args.samples)
        floor = sc.grid(gv.frames, gv.origin)
        floors = {gv.size: floor[0]}  # the floor of every grid size used, each a method's own limit
        rows = []
        for m in methods:
            t1 = time.perf_counter()
            if m == "source" or m.startswith("source-"):
                size = int(m.split("-")[1]) if "-" in m else auto
                g, path, seconds = encoded(name, seq, Path(args.cache), transform, size, gof, source=True)
                rows += ours_source(seq, path, seconds, sc, transform, m)
                floors.setdefault(size, sc.grid(g.frames, g.origin)[0])
            elif m in PEERS_WITH_ANCHORS:
                diag = float(np.mean([np.linalg.norm(np.ptp(seq.vertices[t], axis=0)) for t in sc.which]))
                anchors = ANCHORS.get((m, seq.frames), {}).get(name, [])
                if not anchors:
                    print(f"  {m}: no anchors for {seq.frames} frames of {name}, left out", flush=True)
                rows += [point(m, 0, b * seq.vertices.shape[1] * seq.frames / 8, seq.vertices.shape[1], seq.frames,
                               (e, diag), float("nan"), float("nan")) for b, e in anchors]  # fmt: skip
            elif m == "ours" or m.startswith("ours-"):  # ours-256: on a 256^2 geometry video; ours-haar: Haar in time
                parts = m.split("-")[1:]
                size = next((int(p) for p in parts if p.isdigit()), 512)
                g, path, seconds = encoded(
                    name, seq, Path(args.cache), transform, size,
                    (*gof[:2], next((p for p in parts if p in ("haar", "cdf97")), gof[2]), gof[3]),
                )  # fmt: skip
                rows += ours(seq, g, path, seconds, sc, transform, m)
                floors.setdefault(size, sc.grid(g.frames, g.origin)[0])
            elif m == "draco":
                rows += draco(seq, sc)
            elif m == "x265" or m.startswith("x265-"):  # x265-256: on the 256^2 video; x265-k16: keyint 16
                parts = m.split("-")[1:]
                size = next((int(p) for p in parts if p.isdigit()), 512)
                keyint = next((int(p[1:]) for p in parts if p[:1] == "k" and p[1:].isdigit()), 0)
                g = geometry_video_of(name, seq, Path(args.cache), size)
                rows += [dict(r, method=m) for r in x265(seq, g, sc, args.x265_preset, keyint)]
                floors.setdefault(size, sc.grid(g.frames, g.origin)[0])
            elif m == "jpeg2000":
                rows += jpeg2000(seq, gv, sc)
            elif m == "zstd":
                rows += zstd_deltas(seq, sc)
            else:
                raise SystemExit(f"unknown method {m!r}")
            print(f"  {m}: {time.perf_counter() - t1:.0f} s", flush=True)
        print(f"  {'method':9s} {'param':>6s} {'bpv':>8s} {'RMS':>10s} {'% diag':>8s} {'enc s':>7s} {'dec s':>7s}")
        for r in rows:
            print(f"  {r['method']:9s} {r['param']:>6g} {r['bpv']:8.3f} {r['rms']:10.3e} {r['rms_diag_pct']:8.4f} "
                  f"{r['encode_s']:7.2f} {r['decode_s']:7.2f}")  # fmt: skip
        print(f"  remeshing floor: {floor[0]:.3e} ({100 * floor[0] / floor[1]:.4f}% of the diagonal)", end="")
        print("".join(f"; at {n}^2: {v:.3e}" for n, v in floors.items() if n != 512))
        curves = {m: [(r["bpv"], r["rms"]) for r in rows if r["method"] == m] for m in methods}
        bd = {}
        for mine in (m for m in methods if m.startswith(("ours", "source"))):
            bd[mine] = {m: evaluate.bd_rate(c, curves[mine]) for m, c in curves.items() if m != mine and c}
            print(f"  BD-rate of {mine} against: " + ", ".join(f"{m} {100 * v:+.1f}%" for m, v in bd[mine].items()))
        for mine in (m for m in methods if m.startswith("source")):
            last = [r for r in rows if r["method"] == mine][-1]
            own = floors[int(mine.split("-")[1]) if "-" in mine else auto]
            line = f"  {mine}: full stream {last['bpv']:.2f} bpv at RMS {last['rms']:.3e}, its remeshing floor / "
            line += f"{own / last['rms']:.1f}"
            bd[mine]["floor_over_full_stream"] = own / last["rms"]
            size = int(mine.split("-")[1]) if "-" in mine else auto
            grid = "ours" if size == 512 else f"ours-{size}"  # the grid output at the same size
            if grid in curves:
                at = {r["param"]: r["rms"] for r in rows if r["method"] == grid}
                ratios = [
                    (r["param"], r["rms"] / at[r["param"]]) for r in rows if r["method"] == mine and r["param"] in at
                ]
                print(f"  {mine} RMS / {grid} RMS at equal bpv: " + ", ".join(f"{p:g}: {x:.2f}" for p, x in ratios))
                bd[mine]["rms_over_grid"] = dict(ratios)
            if "draco" in curves:
                q12 = next(r for r in rows if r["method"] == "draco" and r["param"] == 12)
                ratio = rate_at(curves[mine], q12["rms"]) / q12["bpv"]
                line += f"; Draco q12's RMS {q12['rms']:.3e} at {ratio:.2f} x its {q12['bpv']:.2f} bpv"
                bd[mine]["draco_q12_rate_ratio"] = ratio
            print(line)
        plot(name, rows, floors, out / f"rd_{name}.png")
        report[name] = {"frames": seq.frames, "vertices": int(seq.vertices.shape[1]), "eval_frames": sc.which,
                        "samples": args.samples, "floor_rms": floor[0], "floor_rms_diag_pct": 100 * floor[0] / floor[1],
                        "floor_rms_by_size": floors,
                        "rows": rows, "bd_rate": bd, "seconds": time.perf_counter() - t0}  # fmt: skip
        (out / "rd.json").write_text(json.dumps(report, indent=1, default=int))
        print(f"  {name}: {time.perf_counter() - t0:.0f} s; wrote {out / f'rd_{name}.png'}", flush=True)
    print(f"all: {time.perf_counter() - t_all:.0f} s")
    common.keep(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(common.run(main, record_name(sys.argv[1:])))
