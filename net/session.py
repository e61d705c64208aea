"""A streaming session in real time without rendering: one download loop, one playback clock.

The download loop asks the rule for the next GOF's byte budget, fetches it (abandoning at
the GOF's play time when the rule's streams are playable from any prefix), tells the
estimator and the rule, and in spare time tops up buffered GOFs. Once playing, each
request goes out while the one before is a round trip from its end (``overlap``, on a
second connection), so that the link does not idle through every round trip; never two
for one GOF at once. The playback clock shows GOF after GOF at the clip's frame rate as
soon as it holds something playable, stalling otherwise; a GOF's quality is what it held
when it started playing (its bytes count as they come: an embedded GOF plays from any
prefix). A clip shorter than the requested duration is played in a loop (GOF i of the
play order is GOF i mod n of the file).

A long connectivity block (the source mesh's) is left out of the first requests, so that
play starts on the grid (``RangeFetcher.open(defer_connectivity=True)``); it is fetched in
pieces whenever ``SOURCE_BUFFER`` seconds are buffered or, with a rule that cuts GOFs at
their deadlines (ours), right after a GOF whose budget its geometry video could not use up;
until it is whole, every GOF is fetched, counted and shown only up to its geometry video's
bytes (what the grid can use).

Units as in :mod:`geovideo.net.shaping`. Memory: bytes are counted, not kept, unless a
``sink`` is given (the player's decode pipeline), and at most ``max_buffer`` seconds ahead.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass, field

from .abr import Download, Rule, ThroughputEstimator, rms_at
from .client import FIRST_REQUEST, RangeFetcher, Received, RemoteClip
from .shaping import now

SOURCE_BUFFER = 2.0  # seconds of video buffered before a piece of a pending connectivity block is fetched


@dataclass
class PlaybackStats:
    startup_s: float = math.nan
    stalls: int = 0
    stall_s: float = 0.0
    shown_bytes: list[int] = field(default_factory=list)  # per GOF, when it started playing
    shown_rms: list[float] = field(default_factory=list)
    downloads: list[Download] = field(default_factory=list)
    bytes_fetched: int = 0
    source_s: float = math.nan  # when a deferred connectivity block was whole, from the start (nan: never)

    @property
    def mean_bytes(self) -> float:
        return sum(self.shown_bytes) / max(1, len(self.shown_bytes))

    @property
    def mean_rms(self) -> float:
        return sum(self.shown_rms) / max(1, len(self.shown_rms))

    @property
    def switches(self) -> int:
        """GOF-to-GOF changes of the shown RMS by more than 25% either way."""
        r = self.shown_rms
        return sum(1 for a, b in zip(r, r[1:]) if max(a, b) > 1.25 * min(a, b))


class Session:
    """``fetcher``: what the bytes come through, a :class:`RangeFetcher` for ``url`` unless
    given (the simulator's link, :class:`geovideo.net.simulate.SimulatedLink`, is one too);
    ``clip``: the header and index when the caller has fetched them already (the player);
    ``on_source(clip)``: called with the clip once a deferred connectivity block is whole;
    ``fetch_source`` False: never fetch it (a player drawing the grid); ``overlap`` False: one
    request at a time, each asked for once the last has ended (as dash.js does)."""

    def __init__(
        self, url: str, rule: Rule, duration_s: float, sink=None, startup_wait: float = 0.8, fetcher=None,
        clip: RemoteClip | None = None, on_source=None, fetch_source: bool = True, overlap: bool = True,
    ):  # fmt: skip
        self.url, self.rule, self.duration_s, self.sink = url, rule, duration_s, sink
        self.overlap = overlap
        self.asked: dict[int, int] = {}  # play index -> the bytes a fetch in flight will end at
        self.block_busy = False  # a piece of the connectivity block is in flight
        self.receiving = 0  # fetches in flight whose bytes have begun to come
        self.since: float | None = None  # since when the link has been receiving, unsampled (None: idle)
        self.unsampled = 0  # bytes come since then
        self.fetcher, self.clip, self.on_source, self.fetch_source = fetcher, clip, on_source, fetch_source
        self.block: bytearray | None = None  # a pending connectivity block's bytes so far
        self.startup_wait = startup_wait
        self.stats = PlaybackStats()
        self.held: dict[int, int] = {}  # play index -> bytes held
        self.playing = -1  # play index on screen
        self.play_started: float | None = None
        self.gof_started = 0.0  # when the GOF on screen started
        self.estimator = ThroughputEstimator()

    def _file_gof(self, clip: RemoteClip, i: int):
        return clip.gofs[i % len(clip.gofs)]

    def _usable(self, clip: RemoteClip, i: int) -> tuple[int, tuple]:
        """Play index ``i``'s bytes and breakpoints worth fetching: while the connectivity
        block is pending, its geometry video's only (the refinement needs the block)."""
        g = self._file_gof(clip, i)
        if self.block is None or not clip.header.heads:
            return g.length, g.breakpoints
        head = clip.header.heads[i % len(clip.gofs)]
        return head, tuple(p for p in g.breakpoints if p[0] <= head)

    def _shown(self, clip: RemoteClip, i: int) -> int:
        return min(self.held.get(i, 0), self._usable(clip, i)[0])

    def _playable(self, clip, i: int) -> bool:
        g, have = self._file_gof(clip, i), self.held.get(i, 0)
        first = g.breakpoints[0][0] if g.breakpoints else 1
        if self.rule.prefix_is_playable:
            return have >= min(first, g.length)
        return i in self._complete

    def _ready_to_start(self, clip, t0: float) -> bool:
        """Start once two GOFs are playable (a second of video at 30 fps), or after
        ``startup_wait`` seconds with the first one: a little patience buys a buffer."""
        return now() - t0 >= self.startup_wait or self._playable(clip, 1)

    def _buffer_s(self, clip, fetched: int) -> float:
        """Seconds of video held ahead of the playhead."""
        ahead = sum(clip.gof_seconds(i % len(clip.gofs)) for i in range(self.playing + 1, fetched))
        if self.playing >= 0:
            ahead += max(0.0, clip.gof_seconds(self.playing % len(clip.gofs)) - (now() - self.gof_started))
        return ahead

    async def run(self) -> PlaybackStats:
        self._complete: set[int] = set()
        t0 = self.t0 = now()
        async with self.fetcher or RangeFetcher(self.url) as f:
            if self.clip is not None:
                clip, f.etag, f.size = self.clip, self.clip.etag, self.clip.size
            else:
                clip = await f.open(defer_connectivity=True)
                rest = clip.index_bytes - FIRST_REQUEST  # an index past the first request came in a second one:
                if rest > 2 * FIRST_REQUEST:  # when long, a sample of the link (a short one is the server's burst)
                    self.estimator.add(rest, now() - t0, f.latency)
            if clip.pending is not None:
                self.block = bytearray(clip.block_start)
            gof_s = clip.gof_seconds(0)
            total = max(1, math.ceil(self.duration_s / gof_s))
            if clip.first_bytes and self.rule.prefix_is_playable:
                self._got(0, len(clip.first_bytes), clip.first_bytes)
            player = asyncio.create_task(self._playback(clip, total, t0))
            try:
                await self._downloads(f, clip, total)
                await player
            finally:
                player.cancel()
            self.stats.bytes_fetched = f.bytes_received
        return self.stats

    def _got(self, i: int, have: int, data: bytes | None, complete: bool = False) -> None:
        self.held[i] = have
        if complete:
            self._complete.add(i)
        if self.sink and data:
            self.sink(i, data)

    async def _downloads(self, f: RangeFetcher, clip: RemoteClip, total: int) -> None:
        """Plans request after request; with ``overlap``, once playing, the next one goes out
        while the last is a round trip from its end, so that the link does not idle through
        the round trip (before, a second request would share the link with the first GOFs,
        which start-up waits for; from the start measured no better)."""
        self.nxt = 0  # the next GOF, in play order, not asked for yet
        self.capped = False  # the last GOF was cut to its geometry video: the block's turn next
        flight: list[tuple[asyncio.Task, asyncio.Future]] = []  # (fetch, set near its end)
        try:
            while self.playing < total - 1:
                await asyncio.sleep(0)  # let the playback clock run between requests
                for task, _ in flight:
                    if task.done():
                        task.result()  # a failed fetch fails the session
                flight = [(t, n) for t, n in flight if not t.done()]
                early = self.overlap and self.play_started is not None  # before, the first GOFs' ends gate start-up
                if len(flight) > 1 or (flight and not (early and flight[0][1].done())):
                    waits = [t for t, _ in flight] + [n for _, n in flight if not n.done()]
                    await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
                    continue
                fetch = self._plan(f, clip, total)
                if fetch is None:
                    await asyncio.sleep(0.02)
                    continue
                near = asyncio.get_running_loop().create_future()
                flight.append((asyncio.create_task(fetch(near)), near))
        finally:
            for task, _ in flight:
                task.cancel()

    def _plan(self, f: RangeFetcher, clip: RemoteClip, total: int):
        """The next request, as a coroutine function of its near-the-end future, or None:
        nothing to fetch now. A GOF or the block already in flight is not asked for again."""
        due = self.playing + 1
        if 0 <= due < self.nxt and due not in self.asked and not self._playable(clip, due):  # stalled on a
            usable, points = self._usable(clip, due)  # GOF cut short of playable: up to its first breakpoint
            want = min(usable, max(points[0][0] if points else 0, 4096, self.held.get(due, 0) + 1))
            return lambda near: self._fetch(f, clip, due, want, near, True)
        buffer_s = self._buffer_s(clip, self.nxt)
        self.rule.on_buffer(buffer_s)
        if (self.block is not None and self.fetch_source and not self.block_busy
                and (buffer_s >= SOURCE_BUFFER or self.nxt >= total or self.capped)):  # fmt: skip
            self.capped, self.block_busy = False, True
            return lambda near: self._fetch_block(f, clip, near)
        if self.nxt < total and buffer_s < self.rule.max_buffer:
            i = self.nxt
            length, points = self._usable(clip, i)
            want = self.rule.choose(i, length, buffer_s, self.estimator, points)
            if want is not None:  # None: the rule waits for the buffer to drain
                # the link affords bytes that need the block: its turn next (a ladder's segment,
                # played only whole and never cut at its deadline, would risk a stall behind it)
                cut = length < self._file_gof(clip, i).length  # to its geometry video, the block pending
                self.capped = self.capped or (self.rule.prefix_is_playable and cut and want >= length)
                self.nxt += 1
                want = max(min(want, length), self.held.get(i, 0))
                return lambda near: self._fetch(f, clip, i, want, near)
        ahead = {i: (self.asked.get(i, self.held.get(i, 0)), self._usable(clip, i)[1])  # in flight: as it
                 for i in range(self.playing + 2, self.nxt)}  # fmt: skip  # will be
        plan = self.rule.top_up(ahead, buffer_s, self.estimator)
        if plan is None or plan[0] in self.asked:  # the one to refine is in flight: its end first
            return None
        return lambda near: self._fetch(f, clip, *plan, near)

    async def _request(self, f: RangeFetcher, start: int, end: int, near: asyncio.Future,
                       deadline: float | None = None, on_bytes=None) -> Received:  # fmt: skip
        """Bytes ``[start, end)`` of the file, each chunk passed to ``on_bytes`` as it comes;
        ``near`` is set once at most a round trip's worth of the link remains to come. The
        estimator learns the link's rate from the bytes that came since its last sample, over
        the time some fetch was receiving: fetches that overlap share the link, so each
        one's own rate would understate it."""
        left = (self.estimator.estimate or 0.0) * (self.estimator.rtt or 0.0) / 8
        seen = 0

        def progress(chunk: bytes) -> None:
            nonlocal seen
            if not seen:
                self.receiving += 1
                self.since = now() if self.since is None else self.since
            self.unsampled += len(chunk)
            seen += len(chunk)
            if on_bytes is not None:
                on_bytes(chunk)
            if end - start - seen <= left and not near.done():
                near.set_result(None)

        try:
            got = await f.fetch_received(start, end, deadline, progress)
        finally:
            self.receiving -= 1 if seen else 0
        if self.since is not None:
            self.estimator.add(self.unsampled, now() - self.since + got.latency, got.latency)
        self.unsampled, self.since = 0, now() if self.receiving else None
        return got

    async def _fetch_block(self, f: RangeFetcher, clip: RemoteClip, near: asyncio.Future) -> None:
        """The next piece of the pending connectivity block: about half a GOF's time of the link."""
        assert clip.pending is not None and self.block is not None
        at, n = clip.pending
        piece = max(16384, int((self.estimator.estimate or 0.0) * clip.gof_seconds(0) / 16))
        try:
            got = await self._request(f, at + len(self.block), at + min(n, len(self.block) + piece), near)
        finally:
            self.block_busy = False
        self.block += got.got
        if len(self.block) >= n:
            whole = clip.with_connectivity(bytes(self.block))
            self.block = None
            self.stats.source_s = now() - self.t0
            if self.on_source is not None:
                self.on_source(whole)

    def _deadline(self, clip, i: int) -> float | None:
        """When play index ``i`` starts playing at the earliest: playback runs (the GOF after
        the one on screen starts when that one ends, or now if play has stalled), or will
        start with GOF 0 now or at the latest once ``startup_wait`` is over (the clock may not
        have looked yet); None while GOF 0 cannot play."""
        if not self.rule.prefix_is_playable:
            return None
        if self.play_started is None:
            if not self._playable(clip, 0):
                return None
            ready = self._ready_to_start(clip, self.t0)
            start, first = now() if ready else max(now(), self.t0 + self.startup_wait), 0
        else:
            start = max(now(), self.gof_started + clip.gof_seconds(self.playing % len(clip.gofs)))
            first = self.playing + 1
        return start + sum(clip.gof_seconds(j % len(clip.gofs)) for j in range(first, i))

    async def _fetch(self, f: RangeFetcher, clip: RemoteClip, i: int, want: int, near: asyncio.Future,
                     urgent: bool = False) -> None:  # fmt: skip
        g = self._file_gof(clip, i)
        have = self.held.get(i, 0)
        if want <= have:
            self._got(i, have, None, complete=True)
            return
        deadline = None if urgent else self._deadline(clip, i)
        self.asked[i] = want
        t = now()

        def arrived(chunk: bytes) -> None:  # playable at once: every prefix of a GOF is a stream
            if i > self.playing:  # bytes for a GOF already on screen come too late to count
                self._got(i, self.held.get(i, 0) + len(chunk), chunk)

        try:
            got = await self._request(f, g.offset + have, g.offset + want, near, deadline, arrived)
        finally:
            del self.asked[i]
        seconds, n = now() - t, len(got.got)
        d = Download(i, n, seconds, have + n < want, min(seconds, got.latency))
        self.stats.downloads.append(d)
        self.rule.on_download(d)
        if i > self.playing and not d.abandoned:
            self._complete.add(i)

    async def _playback(self, clip: RemoteClip, total: int, t0: float) -> None:
        for i in range(total):
            waited = now()
            while not self._playable(clip, i) or (i == 0 and not self._ready_to_start(clip, t0)):
                await asyncio.sleep(0.005)
            t = now()
            if self.play_started is None:
                self.play_started = t
                self.stats.startup_s = t - t0
            elif t - waited > 0.01:
                self.stats.stalls += 1
                self.stats.stall_s += t - waited
            self.playing, self.gof_started = i, t
            g = self._file_gof(clip, i)
            self.stats.shown_bytes.append(self._shown(clip, i))
            self.stats.shown_rms.append(rms_at(g.breakpoints, self._shown(clip, i)))
            await asyncio.sleep(clip.gof_seconds(i % len(clip.gofs)))
