"""What the benchmark scripts share: where the real meshes are, and medians of timings."""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path


def data_dir() -> Path:
    """../shared/data beside the repository, or $GEOVIDEO_DATA."""
    return Path(os.environ.get("GEOVIDEO_DATA", Path(__file__).resolve().parents[3] / "shared" / "data"))


def median_s(fn, runs: int = 5, warmup: int = 0) -> float:
    """The median of ``runs`` timings of ``fn()`` in seconds, after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)
