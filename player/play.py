"""Headless playback: a .gvs file or URL -> decode pipeline -> renderer -> PNG frames.

From a file every GOF is fed whole (or cut to ``bpv``) and each frame waits for its GOF's
decode: the output is the same whatever the machine's speed. From a URL a ``net`` session
streams in real time (embedded ABR rule) into the pipeline, and the playback clock decides
which frame is shown: the best decode ready, waiting (a stall, which holds the clock) only
when its GOF has none. The window front end is still to come (issue 6).
"""

from __future__ import annotations

import asyncio
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from geovideo.codec import clip as clipmod
from geovideo.codec.container import GvsFile

from . import render
from .pipeline import DecodePipeline, PlaybackClock, locate


@dataclass
class PlayStats:
    frames: int = 0
    stalls: int = 0
    stall_s: float = 0.0
    shown_bytes: dict[int, int] = field(default_factory=dict)  # play index -> payload bytes it was shown from
    decode_s: list[float] = field(default_factory=list)
    render_s: list[float] = field(default_factory=list)
    bpv: float = float("nan")  # of what was shown: its GOFs' bytes and the header


def _renderer(header, width: int, height: int, azimuth: float, elevation: float, up: str):
    r = render.Renderer(render.headless_context(), width, height)
    return r, render.orbit_camera(header.bbox_min, header.bbox_max, azimuth, elevation, up)


def play(
    source: str,
    out: Path,
    frames: int,
    steps: tuple[str, ...] = ("stitch", "smooth"),
    bpv: float | None = None,
    transform=None,
    width: int = 640,
    height: int = 480,
    mode: str = "shaded",
    view: tuple[float, float, str] = (30.0, 20.0, "z"),
    progress=None,
) -> PlayStats:
    """Write ``frames`` PNG frames of ``source`` (a .gvs path or an http URL) into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    if source.startswith(("http://", "https://")):
        return _play_url(source, out, frames, steps, transform, width, height, mode, view, progress)
    f = GvsFile(source)
    h = f.header
    cuts = clipmod.prefix_for_bpv(h, f.gofs, bpv, f.index_bytes) if bpv else [g.length for g in f.gofs]
    stats = PlayStats()
    r, camera = _renderer(h, width, height, *view)
    with DecodePipeline(h, [g.length for g in f.gofs], transform, steps) as p:
        fed = set()
        for n in range(frames):
            i, j = locate(h, n)
            for ahead in range(i, i + p.capacity):  # keep the worker busy while we render
                if ahead not in fed:
                    p.add(ahead, f.payload(ahead % h.gof_count, cuts[ahead % h.gof_count]))
                    fed.add(ahead)
            p.set_playhead(i)
            d = p.wait_for(i, cuts[i % h.gof_count], timeout=120)
            if d is None:
                raise RuntimeError(f"GOF {i % h.gof_count} did not decode")
            _show(r, camera, mode, d, j, out / f"frame_{n:04d}.png", stats)
            if progress and n % 16 == 0:
                progress(f"frame {n + 1}/{frames}")
    return _finish(stats, h, f.index_bytes)


def _show(r, camera, mode, d, j, path, stats) -> None:
    t0 = time.perf_counter()
    r.upload(d.frames[j], d.faces)
    render.save_png(path, r.draw(camera, mode))
    stats.render_s.append(time.perf_counter() - t0)
    if d.index not in stats.shown_bytes:
        stats.decode_s.append(d.seconds)
    stats.shown_bytes[d.index] = max(stats.shown_bytes.get(d.index, 0), d.nbytes)
    stats.frames += 1


def _finish(stats: PlayStats, h, index_bytes: int) -> PlayStats:
    shown = len(stats.shown_bytes)
    if shown:
        per_gof = sum(stats.shown_bytes.values()) / shown
        frames = sum(h.gof_frames(i % h.gof_count) for i in stats.shown_bytes) / shown
        vertices = h.vertices or h.height * h.width
        stats.bpv = clipmod.bits_per_vertex(per_gof + index_bytes * h.gof_size / h.frames, vertices, frames)
    return stats


def _play_url(url, out, frames, steps, transform, width, height, mode, view, progress) -> PlayStats:
    from geovideo.net.abr import EmbeddedRule
    from geovideo.net.client import RangeFetcher
    from geovideo.net.session import Session

    async def header():
        async with RangeFetcher(url) as fetcher:
            return await fetcher.open()

    remote = asyncio.run(header())
    h = remote.header
    stats = PlayStats()
    r, camera = _renderer(h, width, height, *view)
    with DecodePipeline(h, [g.length for g in remote.gofs], transform, steps) as p:
        session = Session(url, EmbeddedRule(remote.gof_seconds(0)), frames / h.frame_rate + 1.0, sink=p.add)
        failed: list[BaseException] = []

        def stream():
            try:
                asyncio.run(session.run())
            except BaseException as e:  # reported after playback
                failed.append(e)

        downloader = threading.Thread(target=stream, name="geovideo-download", daemon=True)
        downloader.start()
        clock = PlaybackClock(h.frame_rate)
        for n in range(frames):
            i, j = locate(h, clock.frame())
            p.set_playhead(i)
            d = p.best(i)
            if d is None:  # nothing of this GOF yet: a stall
                t0 = time.monotonic()
                d = p.wait_for(i, 1, timeout=30)
                if d is None:
                    raise RuntimeError(f"no bytes of GOF {i % h.gof_count} arrived in 30 s")
                clock.stall(time.monotonic() - t0)
                stats.stalls += 1
                stats.stall_s += time.monotonic() - t0
            _show(r, camera, mode, d, j, out / f"frame_{n:04d}.png", stats)
            if progress and n % 16 == 0:
                progress(f"frame {n + 1}/{frames}: GOF {i}, {d.nbytes} bytes")
        downloader.join(timeout=60)
        if failed:
            raise failed[0]
    return _finish(stats, h, remote.index_bytes)
