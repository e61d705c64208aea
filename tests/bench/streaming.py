"""Streaming benchmark: our embedded-stream ABR against a DASH-like ladder, through the
shaping server on 127.0.0.1, playing a clip at 30 frames/s in real time without rendering.

    python tests/bench/streaming.py [--seconds 120] [--size 512] [--traces constant,step,sawtooth,walk]

Units: rates in bits/s (traces as in geovideo.net.shaping), bytes, seconds. RMS is that of
the shown GOFs, from the index's breakpoints at the bytes each held when it started
playing (model units; the clip's diagonal is printed). The baseline uses the same codec:
5 truncation points per GOF (0.3, 0.8, 1.6, 3.2, 6.4 Mbit/s), the highest under 0.9 x the
throughput estimate, a GOF played only once its segment is complete, no refinement.

Targets (issue 5): on every trace, stalls no more than the baseline's and mean RMS >= 15%
lower; startup <= 1 s at 2 Mbit/s; 200 concurrent clients served with no failed request.
"""

from __future__ import annotations

import argparse
import asyncio
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from geovideo.codec import encode_clip, synthetic
from geovideo.net.abr import EmbeddedRule, LadderRule
from geovideo.net.client import RangeFetcher
from geovideo.net.server import BackgroundServer, Server
from geovideo.net.session import Session
from geovideo.net.shaping import Schedule


def traces(seconds: float) -> dict[str, str]:
    """The benchmark's bandwidth traces, as trace-file text."""
    rng = random.Random(5)
    walk, rate, t = [], 2e6, 0.0
    while t < seconds:
        walk.append(f"{t:.1f} {rate:.0f}")
        rate = min(8e6, max(3e5, rate * 2 ** rng.uniform(-0.6, 0.6)))
        t += 2.0
    saw = [f"{t:.1f} {r:.0f}" for t in range(0, int(seconds), 2) for r in [8e6 - (t % 20) / 20 * 7.5e6]]
    third = seconds / 3
    return {
        "constant": "0 2Mbit\n",
        "step": f"0 4Mbit\n{third:.1f} 700kbit\n{2 * third:.1f} 4Mbit\n",
        "sawtooth": "\n".join(saw) + "\n",
        "walk": "\n".join(walk) + "\n",
    }


async def play(url: str, rule, seconds: float):
    return await asyncio.wait_for(Session(url, rule, seconds).run(), timeout=3 * seconds + 30)


async def load_test(url: str, clients: int) -> tuple[int, int, float]:
    """``clients`` at once, each: header and index, then one GOF prefix. (ok, failed, s)."""

    async def one(k: int) -> bool:
        try:
            async with RangeFetcher(url, retries=0) as f:
                clip = await f.open()
                g = clip.gofs[k % len(clip.gofs)]
                data = await f.fetch(g.offset, g.offset + min(g.length, 20000))
                return len(data) == min(g.length, 20000)
        except Exception:
            return False

    t0 = time.monotonic()
    results = await asyncio.gather(*(one(k) for k in range(clients)))
    return sum(results), clients - sum(results), time.monotonic() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=120, help="length of each trace (default 120)")
    ap.add_argument("--size", type=int, default=512, help="grid of the synthetic clip (default 512)")
    ap.add_argument("--traces", default="constant,step,sawtooth,walk")
    ap.add_argument("--clients", type=int, default=200, help="concurrent clients in the load test")
    args = ap.parse_args()

    folder = Path(tempfile.mkdtemp(prefix="geovideo-bench-"))
    frames = synthetic.wobbling_sphere(64, args.size, facets=96 * args.size // 512)
    data = encode_clip(frames, vertices=9216)
    (folder / "clip.gvs").write_bytes(data)
    gof_s = 16 / 30
    print(f"clip: 64 frames of {args.size}^2 looped, {len(data)} bytes, 4 GOFs of {gof_s:.3f} s, "
          f"diagonal {float(((frames.max((0, 1, 2)) - frames.min((0, 1, 2))) ** 2).sum() ** 0.5):.3f}")  # fmt: skip
    print(f"{'trace':9s} {'client':9s} {'startup s':>9s} {'stalls':>6s} {'stall s':>8s} {'bytes/GOF':>10s} "
          f"{'mean RMS':>10s} {'switches':>8s}   RMS vs baseline")  # fmt: skip
    for name in args.traces.split(","):
        text = traces(args.seconds)[name]
        rows = {}
        for label, rule in (("ours", EmbeddedRule(gof_s)), ("baseline", LadderRule(gof_s))):
            server = Server(folder, Schedule.parse(text, name))  # a fresh trace clock per run
            with BackgroundServer(server) as url:
                st = asyncio.run(play(url + "/clip.gvs", rule, args.seconds))
            rows[label] = st
            gain = "" if label == "ours" else f"   ours {100 * (1 - rows['ours'].mean_rms / st.mean_rms):+.1f}% lower"
            print(f"{name:9s} {label:9s} {st.startup_s:9.2f} {st.stalls:6d} {st.stall_s:8.2f} {st.mean_bytes:10.0f} "
                  f"{st.mean_rms:10.3e} {st.switches:8d}{gain}", flush=True)  # fmt: skip

    # Startup at 2 Mbit/s (the constant trace) is in the table; the load test is separate.
    proc = subprocess.Popen([sys.executable, "-m", "geovideo.player.cli", "serve", str(folder), "--port", "0"],
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        line = proc.stderr.readline()
        port = int(line.split("http://127.0.0.1:")[1].split("/")[0])
        ok, failed, s = asyncio.run(load_test(f"http://127.0.0.1:{port}/clip.gvs", args.clients))
        print(f"\nload: {args.clients} concurrent clients (index + one 20 KB GOF prefix each): "
              f"{ok} ok, {failed} failed, {s:.2f} s")  # fmt: skip
    finally:
        proc.terminate()
        proc.wait(timeout=10)


if __name__ == "__main__":
    main()
