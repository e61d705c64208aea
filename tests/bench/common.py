"""What the benchmark scripts share: where the real meshes are, and medians of timings."""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path


def data_dir() -> Path:
    """../shared/data beside the repository, or $GEOVIDEO_DATA."""
    return Path(os.environ.get("GEOVIDEO_DATA", Path(__file__).resolve().parents[3] / "shared" / "data"))


def encoder_stamp() -> str:
    """A digest of the codec's source (geovideo/codec: Python, C, OpenCL): what an encode in a
    cache was made with, so that a benchmark never measures an older encoder's file."""
    import hashlib

    import geovideo.codec

    root = Path(geovideo.codec.__file__).parent
    digest = hashlib.sha256()
    for f in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".c", ".h", ".cl")):
        digest.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes())
    return digest.hexdigest()[:16]


def _stamp_of(path: Path) -> Path:
    return path.with_name(path.name + ".encoder")


def encoded_here(path: Path) -> bool:
    """Whether ``path`` exists and was encoded by this code (``mark_encoded``)."""
    stamp = _stamp_of(path)
    return path.exists() and stamp.exists() and stamp.read_text() == encoder_stamp()


def mark_encoded(path: Path) -> None:
    """Record that ``path`` was just encoded by this code."""
    _stamp_of(path).write_text(encoder_stamp())


def default_clip(cache: Path) -> tuple[Path, Path]:
    """elephant-gallop encoded by ``geovideo encode --size 512`` (cached in ``cache``), and its meshes."""
    import subprocess
    import sys

    meshes = data_dir() / "elephant-gallop"
    if not meshes.is_dir():
        sys.exit(f"no --clip given and {meshes} is absent")
    path = cache / "elephant-gallop-512.gvs"
    if not encoded_here(path):  # none, or an older encoder's
        cache.mkdir(parents=True, exist_ok=True)
        print(f"encoding {meshes} into {path} ...", flush=True)
        cmd = [sys.executable, "-m", "geovideo.player.cli", "encode", str(meshes), "-o", str(path), "--size", "512"]
        subprocess.run(cmd, check=True)
        mark_encoded(path)
    return path, meshes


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


RESULTS = Path(__file__).resolve().parents[2] / "docs" / "bench"  # one NAME.json per benchmark, its latest run
_kept: dict = {}


def keep(figures) -> None:
    """Hand the benchmark's figures (anything JSON can hold) to its record (``run``)."""
    _kept["figures"] = figures


def _machine() -> dict:
    import platform

    cpu = ""
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
    except (OSError, StopIteration):
        cpu = platform.processor()
    try:
        from geovideo.codec import cl

        device = cl.choose_device().name.strip() if cl.available() else "none"
    except Exception as e:  # a benchmark's record must not fail on a device it does not use
        device = f"unknown ({e})"
    return {"cpu": cpu, "cores": len(os.sched_getaffinity(0)), "python": platform.python_version(),
            "system": platform.platform(), "opencl": device}  # fmt: skip


def _commit() -> dict:
    import subprocess

    root = RESULTS.parents[1]

    def git(*args: str) -> str:
        out = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True)
        return out.stdout.strip() if out.returncode == 0 else ""

    # the records themselves (this run's and earlier runs') are outputs: a tree changed only there is clean
    changed = git("status", "--porcelain", "-uno", "--", ".", ":!docs/bench", ":!docs/benchmarks.md")
    return {"commit": git("rev-parse", "--short=12", "HEAD"), "dirty": bool(changed)}


class _Tee:
    def __init__(self, stream):
        self.stream, self.text = stream, []

    def write(self, s: str) -> int:
        self.text.append(s)
        return self.stream.write(s)

    def flush(self) -> None:
        self.stream.flush()

    def __getattr__(self, name):
        return getattr(self.stream, name)


def run(main, name: str) -> int:
    """Run a benchmark's ``main()`` and, when it succeeds, record what it printed (and what it
    ``keep``s) with the commit, the machine and the command line in docs/bench/NAME.json;
    ``python tests/bench/report.py`` collects the records into docs/benchmarks.md."""
    import datetime
    import json
    import shlex
    import sys

    tee = _Tee(sys.stdout)
    sys.stdout = tee
    try:
        code = main() or 0
    finally:
        sys.stdout = tee.stream
    if code == 0 and not os.environ.get("GEOVIDEO_BENCH_NO_RECORD"):
        command = shlex.join(["python", f"tests/bench/{Path(sys.argv[0]).name}", *sys.argv[1:]])
        record = {"benchmark": name, "command": command,
                  "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                  **_commit(), "machine": _machine(), "printed": "".join(tee.text),
                  "figures": _kept.get("figures")}  # fmt: skip
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / f"{name}.json").write_text(json.dumps(record, indent=1, default=str) + "\n")
    return code
