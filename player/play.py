"""Playback of a .gvs file or URL: where the bytes come from (``Feed``) and the headless
front end (decode pipeline -> renderer -> PNG frames); the window is ``window.py``.

From a file, every GOF is fed whole (or cut to ``bpv``) a few GOFs ahead of the playhead,
and headless playback waits for each frame's GOF to decode: the output is the same whatever
the machine's speed. From a URL a ``net`` session streams in real time (embedded ABR rule)
into the pipeline, and the playback clock decides which frame is shown: the best decode
ready, waiting (a stall, which holds the clock) only when its GOF has none. A stream plays
``frames`` frames of clip time: each frame due is written once, as ``frame_NNNN.png`` with
its frame number, and frames that came due while the last one was drawn are skipped.
"""

from __future__ import annotations

import asyncio
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from geovideo.codec import decode
from geovideo.codec.container import GvsFile

from . import render
from .pipeline import DecodePipeline, PlaybackClock, locate


def pick_mesh(h, mesh: str | None, drawing: bool = False) -> str:
    """What to decode or draw: ``mesh`` as asked ("source" needs the file's connectivity), or
    by default the source mesh where the file has it, else the grid. A renderer draws the
    grid's every quad, so a multi-chart video is ``drawing`` in the source mesh only."""
    if mesh is None:
        return "source" if h.connectivity else "grid"
    if mesh == "source" and not h.connectivity:
        raise ValueError("the file has no connectivity block: use --mesh grid")
    if mesh not in ("source", "grid"):
        raise ValueError(f"mesh must be source or grid, not {mesh!r}")
    if mesh == "grid" and drawing and h.chart_labels is not None:
        raise ValueError("a multi-chart video is drawn as the source mesh (the grid's quads would join its charts)")
    return mesh


def default_steps(mesh: str, lod: int = 0) -> tuple[str, ...]:
    """The post-processing a player applies unless told: stitch and smooth for the grid (the
    paper's); stitching only for the source mesh, which has no seam to close and which
    smoothing does not help (tests/bench/rd.py); none at a coarser level of detail."""
    if lod:
        return ()
    return ("stitch",) if mesh == "source" else ("stitch", "smooth")


def is_url(source: str) -> bool:
    return source.startswith(("http://", "https://"))


@dataclass
class PlayStats:
    frames: int = 0
    stalls: int = 0
    stall_s: float = 0.0
    skipped: int = 0  # frames not drawn because drawing lagged the clock (only when asked to skip)
    shown_bytes: dict[int, int] = field(default_factory=dict)  # play index -> payload bytes it was shown from
    decode_s: list[float] = field(default_factory=list)
    render_s: list[float] = field(default_factory=list)
    bpv: float = float("nan")  # of what was shown: its GOFs' bytes and the header

    def shown(self, d, seconds: float) -> None:
        """Count a frame of decode ``d`` on screen, drawn in ``seconds``."""
        self.render_s.append(seconds)
        if d.index not in self.shown_bytes:
            self.decode_s.append(d.seconds)
        self.shown_bytes[d.index] = max(self.shown_bytes.get(d.index, 0), d.nbytes)
        self.frames += 1

    def finish(self, h, index_bytes: int) -> PlayStats:
        shown = len(self.shown_bytes)
        if shown:
            per_gof = sum(self.shown_bytes.values()) / shown
            frames = sum(h.gof_frames(i % h.gof_count) for i in self.shown_bytes) / shown
            self.bpv = h.bpv(per_gof + index_bytes * h.gof_size / h.frames, frames)
        return self


class Feed:
    """The bytes of a file or a stream, into a ``DecodePipeline``.

    ``header``, ``lengths`` (payload bytes per GOF) and ``index_bytes`` are known once made;
    ``start(pipeline, seconds)`` begins (a stream downloads for ``seconds`` of play in a
    thread), ``follow(pipeline, i)`` is called as play index ``i`` comes on screen (a file
    feeds the GOFs up to the pipeline's capacity ahead), ``check()`` raises what the
    download failed with, ``close()`` waits for the download to end, ``stop()`` ends it.
    """

    def __init__(self, source: str, bpv: float | None = None):
        self.source, self.stream = source, is_url(source)
        self._fed: set[int] = set()
        self._failed: list[BaseException] = []
        self._thread = self._session = None
        if self.stream:
            from geovideo.net.client import RangeFetcher

            async def header():
                async with RangeFetcher(source) as fetcher:
                    return await fetcher.open()

            self.remote = asyncio.run(header())
            self.header, self.index_bytes = self.remote.header, self.remote.index_bytes
            self.lengths = [g.length for g in self.remote.gofs]
            self.cuts = self.lengths
        else:
            self.file = GvsFile(source)
            self.header, self.index_bytes = self.file.header, self.file.index_bytes
            self.lengths = [g.length for g in self.file.gofs]
            self.cuts = decode.cuts(self.file, bpv)  # a file cut short: what it holds

    def start(self, p: DecodePipeline, seconds: float) -> None:
        if not self.stream:
            return
        from geovideo.net.abr import EmbeddedRule
        from geovideo.net.session import Session

        self._session = Session(self.source, EmbeddedRule(self.remote.gof_seconds(0)), seconds, sink=p.add)
        self._loop = asyncio.new_event_loop()
        self._task = self._loop.create_task(self._session.run())

        def run():
            try:
                self._loop.run_until_complete(self._task)
            except asyncio.CancelledError:  # stop()
                pass
            except BaseException as e:  # reported by check()
                self._failed.append(e)
            finally:
                self._loop.close()

        self._thread = threading.Thread(target=run, name="geovideo-download", daemon=True)
        self._thread.start()

    def follow(self, p: DecodePipeline, i: int) -> None:
        if self.stream:
            return
        n = self.header.gof_count
        for ahead in range(i, i + p.capacity):
            if ahead not in self._fed:
                p.add(ahead, self.file.payload(ahead % n, self.cuts[ahead % n]))
                self._fed.add(ahead)
        self._fed = {j for j in self._fed if j >= i}

    @property
    def finished(self) -> bool:
        """Whether a stream's download has ended (a file's bytes are always there)."""
        return self._thread is not None and not self._thread.is_alive()

    def check(self) -> None:
        if self._failed:
            raise self._failed[0]

    def stop(self) -> None:
        """End the download now (the window closed)."""
        if self._thread is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._task.cancel)
        self.close(timeout=5.0)

    def close(self, timeout: float = 60.0) -> None:
        """Wait for the download to finish (it ends with the requested seconds of play)."""
        if self._thread is not None:
            self._thread.join(timeout=timeout)
        self.check()


def play(
    source: str,
    out: Path,
    frames: int,
    steps: tuple[str, ...] | None = None,
    bpv: float | None = None,
    transform=None,
    width: int = 640,
    height: int = 480,
    mode: str = "shaded",
    view: tuple[float, float, str] = (30.0, 20.0, "z"),
    progress=None,
    lod: int = 0,
    mesh: str | None = None,
    skip_late: bool = False,
) -> PlayStats:
    """Write ``frames`` PNG frames of ``source`` (a .gvs path or an http URL) into ``out``;
    ``mesh`` "source" or "grid" (None: the source mesh when the file carries it); ``steps``
    the post-processing (None: ``default_steps``). A stream plays on the clock: every frame
    is written, late ones late, unless ``skip_late`` drops those drawing left behind (they
    are counted in ``skipped``)."""
    out.mkdir(parents=True, exist_ok=True)
    feed = Feed(source, bpv)
    h = feed.header
    mesh = pick_mesh(h, mesh, drawing=True)
    steps = default_steps(mesh, lod) if steps is None else steps
    stats = PlayStats()
    r = render.Renderer(render.headless_context(), width, height)
    camera = render.orbit_camera(h.bbox_min, h.bbox_max, *view)
    with DecodePipeline(h, feed.lengths, transform, steps, lod=lod, grid_faces=mesh == "grid") as p:
        feed.start(p, frames / h.frame_rate + 1.0)
        clock = PlaybackClock(h.frame_rate)
        n = 0
        while n < frames:
            if feed.stream:  # real time: never before the clock's frame; behind it, on at once or skip
                while clock.frame() < n:
                    time.sleep(clock.until_next())
                if skip_late and clock.frame() > n:
                    stats.skipped += min(clock.frame(), frames) - n
                    n = clock.frame()
                    if n >= frames:
                        break
            i, j = locate(h, n)
            feed.follow(p, i)
            p.set_playhead(i)
            d = p.best(i)
            if not feed.stream:  # a file: always the frame's own GOF, as cut
                d = p.wait_for(i, feed.cuts[i % h.gof_count], timeout=120)
                if d is None:
                    raise RuntimeError(f"GOF {i % h.gof_count} did not decode")
            elif d is None:  # nothing of this GOF yet: a stall (start-up is not one)
                t0 = time.monotonic()
                d = p.wait_for(i, 1, timeout=30)
                feed.check()
                if d is None:
                    raise RuntimeError(f"no bytes of GOF {i % h.gof_count} arrived in 30 s")
                waited = time.monotonic() - t0
                clock.stall(waited)
                if stats.frames:
                    stats.stalls += 1
                    stats.stall_s += waited
            t0 = time.perf_counter()
            r.show(d, j, mesh, h.source)
            render.save_png(out / f"frame_{n:04d}.png", r.draw(camera, mode))
            stats.shown(d, time.perf_counter() - t0)
            if progress and stats.frames % 16 == 1:
                progress(f"frame {n + 1}/{frames}: GOF {i}, {d.nbytes} bytes")
            n += 1
        feed.close()
    r.release()
    return stats.finish(h, feed.index_bytes)
