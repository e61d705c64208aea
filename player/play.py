"""Playback of a .gvs file or URL: where the bytes come from (``Feed``), the one playback
loop (``run``: decode pipeline -> a target) and its headless target (``PngTarget``: the
renderer -> PNG frames); the window is the other target (``window.py``).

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
from typing import Protocol

from geovideo.codec import decode, post
from geovideo.codec.container import GvsFile
from geovideo.net import StreamError

from . import render
from .pipeline import DecodePipeline, PlaybackClock, checked_mesh, locate


def pick_mesh(h, mesh: str | None, drawing: bool = False) -> str:
    """What to decode or draw: ``mesh`` as asked ("source" needs the file's connectivity), or
    by default the source mesh where the file has it, else the grid. A renderer draws the
    grid's every quad, so a multi-chart video is ``drawing`` in the source mesh only."""
    if mesh is None:
        return "source" if h.connectivity else "grid"
    if checked_mesh(mesh) == "source" and not h.connectivity:
        raise ValueError("the file has no connectivity block: use --mesh grid")
    if mesh == "grid" and drawing and h.chart_labels is not None:
        raise ValueError("a multi-chart video is drawn as the source mesh (the grid's quads would join its charts)")
    return mesh


def default_steps(mesh: str, lod: int = 0) -> tuple[str, ...]:
    """The post-processing a player applies unless told: ``post.default_steps``, none at a
    coarser level of detail (its side information describes full-size frames)."""
    return () if lod else post.default_steps(mesh)


def source_steps(mesh: str | None, steps: tuple[str, ...] | None, lod: int = 0) -> tuple[str, ...] | None:
    """The post-processing to turn to once a stream's deferred connectivity block has come:
    ``steps`` as asked, else the source mesh's default; None where a mesh was asked for
    (the player keeps drawing that one)."""
    if mesh is not None:
        return None
    return default_steps("source", lod) if steps is None else steps


def is_url(source: str) -> bool:
    return source.startswith(("http://", "https://"))


@dataclass
class PlayStats:
    frames: int = 0
    stalls: int = 0
    stall_s: float = 0.0
    skipped: int = 0  # frames not drawn because drawing lagged the clock (a window's, or when asked to skip)
    shown_bytes: dict[int, int] = field(default_factory=dict)  # play index -> payload bytes it was shown from
    decode_s: list[float] = field(default_factory=list)
    render_s: list[float] = field(default_factory=list)
    bpv: float = float("nan")  # of what was shown: its GOFs' bytes and the header
    second_at: float = 0.0  # time.monotonic() of the second frame shown, and of the last
    last_at: float = 0.0

    def shown(self, d, seconds: float) -> None:
        """Count a frame of decode ``d`` on screen, drawn in ``seconds``."""
        self.last_at = time.monotonic()
        if self.frames == 1:
            self.second_at = self.last_at
        self.render_s.append(seconds)
        if d.index not in self.shown_bytes:
            self.decode_s.append(d.seconds)
        self.shown_bytes[d.index] = max(self.shown_bytes.get(d.index, 0), d.nbytes)
        self.frames += 1

    @property
    def frames_per_s(self) -> float:
        """Frames shown per second from the second on: the rate once start-up is over, stalls
        counted. The first interval is start-up too: the clock starts once the first picture is
        up, so a target on the clock shows the second frame one draw past its time, and every
        later frame as late, not later."""
        span = self.last_at - self.second_at
        return (self.frames - 2) / span if self.frames > 2 and span > 0 else float("nan")

    def finish(self, h, index_bytes: int) -> PlayStats:
        shown = len(self.shown_bytes)
        if shown:
            per_gof = sum(self.shown_bytes.values()) / shown
            frames = sum(h.gof_frames(i % h.gof_count) for i in self.shown_bytes) / shown
            self.bpv = h.bpv(per_gof + index_bytes * frames / h.frames, frames)  # and its frames' share of the index
        return self


class Feed:
    """The bytes of a file or a stream, into a ``DecodePipeline``.

    ``header``, ``lengths`` (payload bytes per GOF) and ``index_bytes`` are known once made;
    ``start(pipeline, seconds)`` begins (a stream downloads for ``seconds`` of play in a
    thread), ``follow(pipeline, i)`` is called as play index ``i`` comes on screen (a file
    feeds the GOFs up to the pipeline's capacity ahead), ``check()`` raises what the
    download failed with, ``close()`` waits for the download to end, ``stop()`` ends it.
    """

    def __init__(self, source: str, bpv: float | None = None, mesh: str | None = None):
        """``mesh`` as asked (None: the source mesh where the file has it). A stream's long
        connectivity block is deferred unless "source" was asked for: the grid plays until
        it has come (``arrived``), or, with "grid", it is never fetched."""
        self.source, self.stream, self.mesh = source, is_url(source), mesh
        self._fed: set[int] = set()
        self._failed: list[BaseException] = []
        self._thread = self._session = None
        self._arrived: list = []
        if self.stream:
            from geovideo.net.client import RangeFetcher

            async def header():
                async with RangeFetcher(source) as fetcher:
                    return await fetcher.open(defer_connectivity=mesh != "source")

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

        def arrived(clip) -> None:  # on the download thread: unpacked here, so that the display never waits
            clip.header.source  # noqa: B018 -- a bad block is a FormatError here, raised by check()
            self._arrived.append(clip.header)

        rule = EmbeddedRule(self.remote.gof_seconds(0))
        self._session = Session(self.source, rule, seconds, sink=p.add, clip=self.remote, on_source=arrived,
                                fetch_source=self.mesh != "grid")  # fmt: skip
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

    def arrived(self):
        """The header with its connectivity, once, when a deferred block has come; else None."""
        return self._arrived.pop() if self._arrived else None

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


class Target(Protocol):
    """Where the playback loop draws: PNG frames (``PngTarget``) or a window (``window``).

    ``waits``: every frame asked for is drawn, in order, from its own GOF (a file: its whole
    cut; a stream: once the clock reaches it), or else the clock says which frame is shown
    and nothing blocks. ``mesh``: "source" or "grid", as drawn now; ``changed``: the view
    changed, so the frame on screen is drawn again."""

    waits: bool
    mesh: str
    changed: bool

    def running(self) -> bool: ...

    def poll(self, clock: PlaybackClock, p: DecodePipeline, feed: Feed) -> None: ...

    def draw(self, d, j: int, n: int, new: bool) -> None: ...

    def idle(self, clock: PlaybackClock, p: DecodePipeline, i: int, j: int, d) -> None: ...

    def use_source(self, h, steps: tuple[str, ...]) -> None: ...


def run(feed: Feed, p: DecodePipeline, target: Target, frames: int, stats: PlayStats, seconds: float = 0.0,
        skip_late: bool = False, progress=None, source_steps: tuple[str, ...] | None = None) -> None:  # fmt: skip
    """The playback loop, for every target: ``frames`` frames (a stream waited on: frames of
    clip time; a window: 0 is no limit, and a stream stops after ``seconds``), each frame's
    best decode from ``p`` as ``feed`` brings the bytes, stalls held on the clock and counted
    in ``stats``; ``skip_late``: a target that waits drops the frames the clock has passed.
    When a stream's deferred connectivity block comes, the source mesh is decoded and drawn
    from then on, post-processed with ``source_steps``."""
    h = feed.header
    clock = PlaybackClock(h.frame_rate)
    n, shown, stalled_at = 0, None, None  # the next frame (when waiting); what is on screen; since when nothing is
    drawn = None  # a target that never waits: (the clip frame drawn last, the clock's seeks then)
    while target.running():
        arrived = feed.arrived()
        if arrived is not None and source_steps is not None:
            target.use_source(arrived, source_steps)
            p.set_mesh("source")
            p.set_header(arrived, source_steps)
        target.poll(clock, p, feed)
        if target.waits:
            if n >= frames:
                break
            if feed.stream:  # real time: never before the clock's frame; behind it, on at once or skip
                while clock.frame() < n:
                    time.sleep(clock.until_next())
                if skip_late and clock.frame() > n:
                    stats.skipped += min(clock.frame(), frames) - n
                    n = clock.frame()
                    if n >= frames:
                        break
        else:
            n = clock.frame()
            if (feed.stream and n >= seconds * h.frame_rate) or (not feed.stream and frames and stats.frames >= frames):
                break
        i, j = locate(h, n)
        feed.follow(p, i)
        p.set_playhead(i)
        d = p.best(i)
        if target.waits and not feed.stream:  # a file: always the frame's own GOF, as cut
            d = p.wait_for(i, feed.cuts[i % h.gof_count], timeout=120)
            if d is None:
                raise RuntimeError(f"GOF {i % h.gof_count} did not decode")
        elif target.waits and d is None:  # nothing of this GOF yet: a stall (start-up is not one)
            from geovideo.net.client import OUTAGE_TIMEOUT  # as long as the fetcher rides an outage out

            t0 = time.monotonic()
            d = p.wait_for(i, 1, timeout=OUTAGE_TIMEOUT)
            feed.check()
            if d is None:
                raise StreamError(f"no bytes of GOF {i % h.gof_count} arrived in {OUTAGE_TIMEOUT:.0f} s")
            waited = time.monotonic() - t0
            clock.stall(waited)
            if stats.frames:
                stats.stalls += 1
                stats.stall_s += waited
        elif d is None:  # never blocking: the last picture stays and the clock holds
            feed.check()
            if feed.finished:  # the download has ended: nothing more will come
                break
            now = time.monotonic()
            if stalled_at is None:
                stats.stalls += shown is not None
            else:
                clock.stall(now - stalled_at)
                stats.stall_s += (now - stalled_at) if shown is not None else 0.0
            stalled_at = now
            target.idle(clock, p, i, j, None)
            continue
        stalled_at = None
        key = (d.index, d.nbytes, d.steps, j, target.mesh)  # a new frame, or the same one decoded better
        if target.waits or key != shown or target.changed:
            t0 = time.perf_counter()
            target.draw(d, j, n, key != shown)
            if target.waits or shown is None or key[0] != shown[0] or key[3] != shown[3]:
                stats.shown(d, time.perf_counter() - t0)  # counted once per clip frame
                if not target.waits and drawn is not None and drawn[1] == clock.seeks:
                    stats.skipped += max(0, n - drawn[0] - 1)  # the frames the clock passed while drawing
            else:
                stats.shown_bytes[d.index] = max(stats.shown_bytes[d.index], d.nbytes)
            if shown is None:  # the clock starts with the first picture up: its upload is start-up
                clock.seek(n)
            drawn = (n, clock.seeks)
            shown, target.changed = key, False
            if progress and target.waits and stats.frames % 16 == 1:
                progress(f"frame {n + 1}/{frames}: GOF {i % h.gof_count}, {d.nbytes} bytes")
        if target.waits:
            n += 1
        target.idle(clock, p, i, j, d)


class PngTarget:
    """Headless: each frame rendered offscreen (EGL) and written as ``out/frame_NNNN.png``."""

    waits, changed = True, False

    def __init__(self, out: Path, h, mesh: str, width: int, height: int, mode: str, view):
        self.out, self.h, self.mesh, self.mode = out, h, mesh, mode
        self.renderer = render.Renderer(render.headless_context(), width, height)
        self.camera = render.orbit_camera(h.bbox_min, h.bbox_max, *view)

    def running(self) -> bool:
        return True

    def poll(self, clock, p, feed) -> None:
        pass

    def draw(self, d, j: int, n: int, new: bool) -> None:
        self.renderer.show(d, j, self.h.source)
        render.save_png(self.out / f"frame_{n:04d}.png", self.renderer.draw(self.camera, self.mode))

    def idle(self, clock, p, i, j, d) -> None:
        pass

    def use_source(self, h, steps) -> None:
        self.h, self.mesh = h, "source"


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
    feed = Feed(source, bpv, mesh)
    out.mkdir(parents=True, exist_ok=True)  # once the source opens: a play that fails at once leaves no folder
    h = feed.header
    turn = source_steps(mesh, steps, lod)
    mesh = pick_mesh(h, mesh, drawing=True)
    steps = default_steps(mesh, lod) if steps is None else steps
    stats = PlayStats()
    target = PngTarget(out, h, mesh, width, height, mode, view)
    try:
        with DecodePipeline(h, feed.lengths, transform, steps, lod=lod, mesh=mesh) as p:
            feed.start(p, frames / h.frame_rate + 1.0)
            run(feed, p, target, frames, stats, skip_late=skip_late, progress=progress, source_steps=turn)
            feed.close()
    finally:
        target.renderer.release()
    return stats.finish(h, feed.index_bytes)
