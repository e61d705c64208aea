"""Bandwidth traces that are not in ../shared/data, for checking the streaming targets there.

    python tests/bench/traces.py OUT_DIR [--count 12] [--seed 2026]
    python tests/bench/streaming.py --traces OUT_DIR

Each trace is a random walk of the rate in log space (steps of 0.35 in the log, held for
0.2 s plus an exponential 1.5 s on average, within 0.15-8 Mbit/s, starting at 0.5-4
Mbit/s), with an outage (rate 0 for 1-8 s) before 2% of the steps but the first, 120-300 s long: deeper
and more sudden swings than the Norway commute traces, in ``geovideo serve --trace`` format.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def trace(rng: np.random.Generator, name: str) -> str:
    t, rate, length = 0.0, np.log(rng.uniform(0.5, 4.0)), rng.uniform(120, 300)
    lines = [f"# {name}: a random walk of the rate in log space, with outages (tests/bench/traces.py)"]
    while t < length:
        if t > 0 and rng.random() < 0.02:  # a session starts on a working link
            lines.append(f"{t:.2f} 0")
            t += rng.uniform(1, 8)
        rate = float(np.clip(rate + rng.normal(0, 0.35), np.log(0.15), np.log(8.0)))
        lines.append(f"{t:.2f} {np.exp(rate):.3f}Mbit")
        t += rng.exponential(1.5) + 0.2
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path, help="folder to write NAME.trace files into (made if absent)")
    ap.add_argument("--count", type=int, default=12, help="how many traces (default 12)")
    ap.add_argument("--seed", type=int, default=2026, help="the random seed (default 2026)")
    args = ap.parse_args()
    if args.count < 1:
        ap.error("--count must be at least 1")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        ap.error(f"{args.out}: {e.strerror or e}")
    rng = np.random.default_rng(args.seed)
    for i in range(args.count):
        name = f"walk_{args.seed}_{i:02d}"
        (args.out / f"{name}.trace").write_text(trace(rng, name))
    print(f"wrote {args.count} traces to {args.out}")


if __name__ == "__main__":
    main()
