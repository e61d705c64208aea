"""Streaming benchmark: our embedded-stream ABR against the rules players ship, on real traces.

    python tests/bench/streaming.py [--clip FILE.gvs] [--meshes MESHES] [--traces DIR]
                                    [--json OUT] [--seconds S] [--real-time] [--load N]
                                    [--overlap ours|all|none]

Each trace (a ``geovideo serve --trace`` file) is played once per client with the clip
looped to the trace's length (or ``--seconds``): ``ours`` (EmbeddedRule: any byte count of
each GOF, top-ups in place, each request sent a round trip before the last one ends) and
dash.js's ``throughput``, ``bola`` and ``dynamic`` rules on a 5-rung ladder of whole GOF
segments cut from the same embedded streams (0.25-4 Mbit/s), one request at a time as dash.js
asks (``--overlap all`` lets them overlap too, to tell the transport's share from the rule's).
By default in simulated time: the player's session, rule and client code on a virtual clock
over a model of the link (the server's pacing, an 80 ms request round trip);
``--real-time`` plays the same through ``geovideo serve --trace --latency 80`` instead.

QoE per session (geovideo.net.qoe): sum of q_k - sum |q_{k+1} - q_k| - mu (stall + start-up
seconds), q_k = 20 log10(diagonal / RMS_k) dB, RMS_k the surface RMS of GOF k's decode
against the meshes measured at every index breakpoint (once per clip, cached beside it) and
log-linear between, mu = q(top rung) - q(bottom rung). Without --meshes, the index's own
estimates stand in. Beside the clients, each trace's ceiling (geovideo.net.qoe.ceiling): a
QoE that no client can pass that waits (start-up and stalls) no longer than the longest one
did or than the targets allow (1 s of start-up, the stalls of a baseline), which says how much
the link leaves to any ABR rule. It follows the simulated link's clock; with --real-time the
server's link starts a moment before the session, which the bound does not count.
Defaults: an elephant-gallop encode (512^2, cached in --cache) and ../shared/data/traces.

Play starts on the grid: a long connectivity block (the source mesh's) is fetched after
start-up (``source``: when it was whole), and GOFs shown before it count at their geometry
video's bytes, on the same table (the source mesh sampled from those bytes; the grid shown
then differs from it by the remeshing, which the table does not see).

``--load N``: N concurrent connections asking random single ranges of 10-200 KB of the clip,
from nginx and from ``geovideo serve`` (1 and 2 workers) on the same file, one after the
other on the same machine (needs wrk and nginx).

Targets (issue 16): ours' QoE >= the best baseline's on >= 90% of traces and its mean QoE
>= 10% above the best baseline's mean; stalls and stall seconds <= every baseline's on
every trace; start-up <= 1 s; under load, no failed request and >= 0.5x nginx's throughput.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import common
import numpy as np
from common import data_dir  # tests/bench/common.py, beside this script

from geovideo.codec import GvsFile, mesh
from geovideo.codec.eval import evaluate, metrics
from geovideo.net.abr import BolaRule, DynamicRule, EmbeddedRule, ThroughputRule, rms_at
from geovideo.net.qoe import Quality, ceiling, qoe
from geovideo.net.session import Session
from geovideo.net.shaping import BURST, Schedule
from geovideo.net.simulate import RTT, simulate

CLIENTS = {"ours": EmbeddedRule, "throughput": ThroughputRule, "bola": BolaRule, "dynamic": DynamicRule}


def quality_of(clip: Path, gvs: GvsFile, meshes: Path | None) -> Quality:
    """Measured per-breakpoint RMS (cached beside the clip), or the index's estimates."""
    if meshes is None:
        h = gvs.header  # the clip's bounding box stands in for the frames' mean diagonal
        return Quality.from_index(gvs.gofs, math.dist(h.bbox_min, h.bbox_max))
    st = clip.stat()
    cache = clip.with_name(clip.name + ".quality.json")
    key = {"clip_bytes": st.st_size, "clip_mtime_ns": st.st_mtime_ns, "meshes": str(Path(meshes).resolve()),
           "samples": metrics.DEFAULT_SAMPLES}  # fmt: skip
    if cache.exists():
        saved = json.loads(cache.read_text())
        if saved.get("key") == key:
            return Quality.from_rms(saved["tables"], saved["diagonal"])
    seq = mesh.load(meshes)
    t0 = time.perf_counter()
    tables = evaluate.breakpoint_rms(seq, gvs, progress=lambda m: print(f"  quality table: {m}", flush=True))
    squares = [(np.ptp(v, axis=1) ** 2).sum(axis=-1) for _, v in mesh.chunks(seq.vertices)]  # frames on demand
    diagonal = float(np.concatenate(squares).mean() ** 0.5)
    print(f"  quality table measured in {time.perf_counter() - t0:.0f} s", flush=True)
    cache.write_text(json.dumps({"key": key, "tables": tables, "diagonal": diagonal}))
    return Quality.from_rms(tables, diagonal)


def index_against_measured(gvs: GvsFile, quality: Quality) -> str:
    """How closely the index's RMS (what the ABR sees) follows the measured one: the spread of
    log(measured / index) over every GOF's breakpoints, the ratio's median and range. A spread
    of 0 is a constant ratio, which ranks the GOFs' prefixes as the measured RMS would."""
    pairs = [(math.sqrt(mse), rms_at(g.breakpoints, b)) for g, table in zip(gvs.gofs, quality.tables)
             for b, mse in table if b > 0]  # fmt: skip
    ratios = [math.log(measured / index) for measured, index in pairs if measured > 0 and index > 0]
    if not ratios:
        return "the index against the measured RMS: no breakpoints to compare"
    r = np.exp(ratios)
    return (
        f"the index against the measured RMS at {len(ratios)} breakpoints: measured / index median "
        f"{np.median(r):.3f}, {r.min():.3f}..{r.max():.3f}, spread of the log ratio {np.std(ratios):.3f}"
    )


def trace_length(schedule: Schedule) -> float:
    return schedule.times[-1] if len(schedule.times) > 1 else 60.0


async def _real_session(url: str, rule, seconds: float, overlap: bool):
    return await asyncio.wait_for(Session(url, rule, seconds, overlap=overlap).run(), timeout=3 * seconds + 60)


def play_real_time(clip: Path, trace: Path, rule, seconds: float, overlap: bool):
    """One session through ``geovideo serve --trace`` in a subprocess, started for it."""
    folder = Path(tempfile.mkdtemp(prefix="geovideo-stream-"))
    shutil.copy(clip, folder / "clip.gvs")  # a copy: serve refuses links that lead out of its folder
    cmd = [sys.executable, "-m", "geovideo.player.cli", "serve", str(folder), "--port", "0",
           "--trace", str(trace), "--latency", str(1000 * RTT)]  # fmt: skip
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        port = int(line.split("http://127.0.0.1:")[1].split("/")[0])
        return asyncio.run(_real_session(f"http://127.0.0.1:{port}/clip.gvs", rule, seconds, overlap))
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        shutil.rmtree(folder, ignore_errors=True)


def row(trace: str, client: str, stats, quality: Quality, mu: float) -> dict:
    terms = qoe(stats.shown_bytes, stats.stall_s, stats.startup_s, quality, mu)
    return {"trace": trace, "client": client, **terms, "stalls": stats.stalls, "stall_s": stats.stall_s,
            "startup_s": stats.startup_s, "source_s": stats.source_s, "bytes": stats.bytes_fetched}  # fmt: skip


def summarize(rows: list[dict], ceilings: dict[str, float]) -> None:
    traces = sorted({r["trace"] for r in rows})
    by = {(r["trace"], r["client"]): r for r in rows}
    print(f"\n{'client':10s} {'mean QoE':>10s} {'quality dB':>10s} {'switch dB':>10s} {'stalls':>7s} {'stall s':>8s} "
          f"{'start-up s':>10s} {'MB':>7s}")  # fmt: skip
    means = {}
    for c in CLIENTS:
        rs = [by[t, c] for t in traces if (t, c) in by]
        if not rs:
            continue
        means[c] = statistics.mean(r["qoe"] for r in rs)
        m = {k: statistics.mean(r[k] for r in rs) for k in ("mean_quality", "switch_penalty", "stalls", "stall_s",
                                                            "startup_s", "bytes")}  # fmt: skip
        print(f"{c:10s} {means[c]:10.0f} {m['mean_quality']:10.2f} {m['switch_penalty']:10.1f} {m['stalls']:7.2f} "
              f"{m['stall_s']:8.2f} {m['startup_s']:10.2f} {m['bytes'] / 1e6:7.2f}")  # fmt: skip
    baselines = [c for c in means if c != "ours"]
    if "ours" not in means or not baselines:
        return
    best = max(baselines, key=means.get)
    wins = sum(1 for t in traces if by[t, "ours"]["qoe"] >= max(by[t, c]["qoe"] for c in baselines))
    calm = sum(
        1
        for t in traces
        if all(
            by[t, "ours"]["stalls"] <= by[t, c]["stalls"] and by[t, "ours"]["stall_s"] <= by[t, c]["stall_s"] + 1e-9
            for c in baselines
        )  # fmt: skip
    )
    print(f"\nours' QoE >= the best baseline's on {wins}/{len(traces)} traces ({100 * wins / len(traces):.0f}%); "
          f"mean QoE {100 * (means['ours'] / means[best] - 1):+.1f}% against the best baseline ({best}); "
          f"stalls and stall seconds <= every baseline's on {calm}/{len(traces)} traces; "
          f"start-up at most {max(by[t, 'ours']['startup_s'] for t in traces):.2f} s")  # fmt: skip
    top = statistics.mean(ceilings[t] for t in traces)
    above = sum(1 for t in traces if 1.1 * max(by[t, c]["qoe"] for c in baselines) > ceilings[t])
    print(f"ceiling (a bound: every byte the link carries, spread with hindsight, no switch charged, waits no longer "
          f"than any client's or the targets allow): mean QoE {top:.0f}, "
          f"{100 * (top / means[best] - 1):+.1f}% against {best}; "
          f"ours reaches {100 * means['ours'] / top:.1f}% of it, {best} {100 * means[best] / top:.1f}%; "
          f"1.1x the best baseline's QoE lies above it on {above}/{len(traces)} traces")  # fmt: skip
    passed = [(t, c) for t in traces for c in CLIENTS if (t, c) in by and by[t, c]["qoe"] > ceilings[t] + 1e-6]
    if passed:
        print(f"error: a session passed its ceiling (a bug in the bound or the QoE): {passed}")
    source = [by[t, "ours"]["source_s"] for t in traces]
    if any(math.isfinite(x) for x in source):
        came = sorted(x for x in source if math.isfinite(x))
        print(f"ours' source mesh (its connectivity block, fetched after start-up): from "
              f"{statistics.median(came):.2f} s (median), at most {came[-1]:.2f} s, "
              f"on {len(came)}/{len(traces)} traces")  # fmt: skip


WRK_SCRIPT = """
math.randomseed(7)
local size = {size}
request = function()
  local n = math.random(10000, 200000)
  local first = math.random(0, size - n)
  return wrk.format("GET", "/clip.gvs", {{["Range"] = "bytes=" .. first .. "-" .. (first + n - 1)}})
end
"""

NGINX_CONF = """
worker_processes auto;
pid {dir}/nginx.pid;
error_log {dir}/error.log;
events {{ worker_connections 4096; }}
http {{
  access_log off;
  sendfile on;
  tcp_nopush on;
  client_body_temp_path {dir}; proxy_temp_path {dir}; fastcgi_temp_path {dir}; uwsgi_temp_path {dir};
  scgi_temp_path {dir};
  server {{ listen 127.0.0.1:{port}; root {root}; }}
}}
"""


def wrk(url: str, connections: int, size: int, seconds: int, folder: Path) -> dict:
    script = folder / "ranges.lua"
    script.write_text(WRK_SCRIPT.format(size=size))
    cmd = ["wrk", "-t", "2", "-c", str(connections), "-d", f"{seconds}s", "--timeout", "10s", "-s", str(script), url]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    fields = {"requests": 0, "bytes": 0.0, "errors": 0, "non2xx": 0}
    for line in out.splitlines():
        words = line.split()
        if "requests in" in line:
            fields["requests"] = int(words[0])
            fields["bytes"] = _size(words[4].rstrip(","))
        elif line.strip().startswith("Socket errors"):
            fields["errors"] = sum(int(w.rstrip(",")) for w in words if w.rstrip(",").isdigit())
        elif "Non-2xx" in line:
            fields["non2xx"] = int(words[-1])
    fields["MB_per_s"] = fields["bytes"] / 1e6 / seconds
    return fields


def _size(text: str) -> float:
    for unit, scale in (("GB", 2**30), ("MB", 2**20), ("KB", 2**10), ("B", 1)):
        if text.endswith(unit):
            return float(text[: -len(unit)]) * scale
    return float(text)


def load_test(
    clip: Path, connections: int, seconds: int = 10, workers: tuple[int, ...] = (1, 2), rounds: int = 3
) -> list[dict]:
    """nginx and ``geovideo serve`` all listening at once, loaded in turn, ``rounds`` times
    over; each server's throughput as a ratio to nginx's in the same round, the median quoted."""
    if not (shutil.which("wrk") and shutil.which("nginx")):
        print("\nload test skipped: it needs wrk and nginx on PATH (Debian: apt-get install wrk nginx-light)")
        return []
    folder = Path(tempfile.mkdtemp(prefix="geovideo-load-"))
    root = folder / "root"
    root.mkdir()
    shutil.copy(clip, root / "clip.gvs")
    size = (root / "clip.gvs").stat().st_size
    print(f"\nload: {connections} connections, random single ranges of 10-200 KB of a {size / 1e6:.1f} MB clip, "
          f"{seconds} s per run, {rounds} rounds (wrk -t 2; servers and load on the same machine)")  # fmt: skip
    port = 18000 + os.getpid() % 1000
    (folder / "nginx.conf").write_text(NGINX_CONF.format(dir=folder, port=port, root=root))
    subprocess.run(["nginx", "-c", str(folder / "nginx.conf"), "-p", str(folder)], check=True)
    urls, procs = {"nginx": f"http://127.0.0.1:{port}/"}, []
    runs: dict[str, list[dict]] = {name: [] for name in ["nginx"] + [f"geovideo serve --workers {n}" for n in workers]}
    try:
        for n in workers:
            cmd = [sys.executable, "-m", "geovideo.player.cli", "serve", str(root), "--port", "0", "--workers", str(n)]
            procs.append(subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True))
            ours = int(procs[-1].stderr.readline().split("http://127.0.0.1:")[1].split("/")[0])
            urls[f"geovideo serve --workers {n}"] = f"http://127.0.0.1:{ours}/"
        time.sleep(0.5)
        for _ in range(rounds):
            for name, url in urls.items():
                runs[name].append(wrk(url, connections, size, seconds, folder))
    finally:
        subprocess.run(["nginx", "-c", str(folder / "nginx.conf"), "-p", str(folder), "-s", "stop"], check=False)
        for proc in procs:
            proc.terminate()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
    figures = []
    for name, rs in runs.items():
        if not rs:
            continue
        ratios = [r["MB_per_s"] / n["MB_per_s"] for r, n in zip(rs, runs["nginx"])]
        ratio = statistics.median(ratios)
        failed = sum(r["errors"] + r["non2xx"] for r in rs)
        print(f"  {name:26s} {statistics.median(r['requests'] for r in rs) / seconds:8.0f} requests/s "
              f"{statistics.median(r['MB_per_s'] for r in rs):8.1f} MB/s (medians); failed requests {failed}; "
              f"{ratio:.2f}x nginx (median of the rounds' ratios: "
              f"{', '.join(f'{x:.2f}' for x in ratios)})",
              flush=True)  # fmt: skip
        figures.append({"server": name, "connections": connections, "MB_per_s": [r["MB_per_s"] for r in rs],
                        "requests_per_s": [r["requests"] / seconds for r in rs], "failed": failed,
                        "ratio_to_nginx": ratio})  # fmt: skip
    shutil.rmtree(folder, ignore_errors=True)
    return figures


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clip", type=Path, help="the .gvs to stream (default: an elephant-gallop encode)")
    ap.add_argument("--meshes", type=Path, help="the clip's source meshes, for the measured quality table")
    ap.add_argument("--traces", type=Path, default=None, help="a folder of trace files (default ../shared/data/traces)")
    ap.add_argument("--only", default="", help="comma-separated trace names (file stems) to run, default all")
    ap.add_argument("--json", type=Path, help="write the per-trace, per-client rows here")
    ap.add_argument("--seconds", type=float, default=None, help="play each trace's first S seconds only")
    ap.add_argument("--real-time", action="store_true", help="through 'geovideo serve --trace' in real time")
    ap.add_argument("--clients", default=",".join(CLIENTS), help="which clients (default all)")
    ap.add_argument("--overlap", choices=("ours", "all", "none"), default="ours",
                    help="which clients send a request a round trip before the last one ends (default ours; "
                         "dash.js asks for one segment at a time)")  # fmt: skip
    ap.add_argument("--load", type=int, default=0,
                    help="then the load test, N connections (500 in the issue); --only none: it alone")  # fmt: skip
    ap.add_argument("--cache", type=Path, default=Path("/tmp/geovideo-bench"),
                    help="where the default clip's encode is kept (default /tmp/geovideo-bench)")  # fmt: skip
    args = ap.parse_args()

    meshes = args.meshes
    if args.clip is None:
        args.clip, meshes = common.default_clip(args.cache)
    gvs = GvsFile(args.clip)
    h = gvs.header
    gof_s = h.gof_size / h.frame_rate
    folder = args.traces or data_dir() / "traces"
    paths = sorted(folder.glob("*.trace")) if folder.is_dir() else []
    if args.only:
        paths = [p for p in paths if p.stem in args.only.split(",")]
    if not paths and not args.load:
        sys.exit(f"no .trace files in {folder}")
    if paths:
        quality = quality_of(args.clip, gvs, meshes)
        rungs = ThroughputRule(gof_s)
        top = quality.mean_db(lambda k: rungs.rung_bytes(len(rungs.ladder) - 1, gvs.gofs[k].length))
        bottom = quality.mean_db(lambda k: rungs.rung_bytes(0, gvs.gofs[k].length))
        mu = top - bottom
        source = "measured against the meshes" if quality.measured else "the index's estimates"
        print(f"clip {args.clip.name}: {h.frames} frames, {len(gvs.gofs)} GOFs of {gof_s:.3f} s, {gvs.size} bytes; "
              f"quality {source}; ladder {', '.join(f'{r / 1e6:g}' for r in rungs.ladder)} Mbit/s, "
              f"q {bottom:.1f}..{top:.1f} dB, mu {mu:.1f} per second")  # fmt: skip
        if quality.measured:
            print(index_against_measured(gvs, quality))
        print(f"{'trace':18s} {'client':10s} {'QoE':>8s} {'q dB':>6s} {'switch':>7s} {'stalls':>6s} {'stall s':>7s} "
              f"{'start s':>7s} {'source':>6s} {'MB':>6s} {'run s':>6s}")  # fmt: skip
    clients = [c for c in args.clients.split(",") if c]
    rows, ceilings = [], {}
    for path in paths:
        schedule = Schedule.parse(path.read_text(), path.name)
        seconds = min(args.seconds or math.inf, trace_length(schedule))
        for c in clients:
            rule, overlap = CLIENTS[c](gof_s), args.overlap == "all" or (args.overlap == "ours" and c == "ours")
            t0 = time.perf_counter()
            if args.real_time:
                stats = play_real_time(args.clip, path, rule, seconds, overlap)
            else:
                stats = simulate(args.clip, rule, schedule, seconds, overlap=overlap)
            r = row(path.stem, c, stats, quality, mu)
            shown = len(stats.shown_bytes)  # GOFs scored: the session's count, the same for every client
            rows.append(r)
            print(f"{path.stem:18s} {c:10s} {r['qoe']:8.0f} {r['mean_quality']:6.2f} {r['switch_penalty']:7.1f} "
                  f"{r['stalls']:6d} {r['stall_s']:7.2f} {r['startup_s']:7.2f} {r['source_s']:6.2f} "
                  f"{r['bytes'] / 1e6:6.2f} {time.perf_counter() - t0:6.1f}", flush=True)  # fmt: skip
        if not clients:
            continue
        last = (shown - 1) * gof_s  # when the last GOF starts, plus the waits (a short GOF only brings it sooner)
        mine = [r for r in rows if r["trace"] == path.stem]  # waits: any client's, or the targets' (1 s, a stall's)
        waits = max([1.0 + max(r["stall_s"] for r in mine)] + [r["stall_s"] + r["startup_s"] for r in mine])
        link = lambda w, s=schedule, last=last: BURST + s.bits_until(w + last) / 8  # noqa: E731
        ceilings[path.stem] = ceiling(quality, shown, link, mu, waits)
    if rows:
        summarize(rows, ceilings)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    load = load_test(args.clip, args.load) if args.load else []
    common.keep({"sessions": rows, "ceilings": ceilings, "load": load})


if __name__ == "__main__":
    raise SystemExit(common.run(main, "streaming"))
