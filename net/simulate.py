"""Streaming sessions in simulated time: the player's own session, rules and client code on an
event loop whose clock jumps to the next timer, over a model of the link.

:class:`VirtualLoop` is an asyncio loop whose ``time()`` is simulated: when every task
waits on a timer, the clock moves to the earliest one at once. :class:`SimulatedLink` is a
:class:`~geovideo.net.client.RangeFetcher` whose requests are answered from the file in
memory, each after a round-trip time, its bytes paced by the server's own token bucket and
chunking (``geovideo serve --trace``) over the trace, so that sessions take the time of
their computing, not of their video (``tests/bench/streaming.py`` checks them against real
time). Units as in :mod:`geovideo.net.shaping`.
"""

from __future__ import annotations

import asyncio
import selectors
from pathlib import Path

from .client import RangeFetcher, Received
from .server import CHUNK
from .session import Session
from .shaping import Schedule, TokenBucket, now

RTT = 0.08  # seconds from a request to its first byte, as in Pensieve's simulator


class SimulationError(RuntimeError):
    """Every task waits and no timer is due: the simulated session can never finish."""


class _Selector(selectors.DefaultSelector):
    """Polls without waiting; where the loop would wait ``timeout`` seconds, the clock moves."""

    def __init__(self, clock: list[float]):
        super().__init__()
        self.clock = clock

    def select(self, timeout=None):
        events = super().select(0)
        if events or timeout == 0:
            return events
        if timeout is None:
            raise SimulationError("every task waits and no timer is due")
        self.clock[0] += max(timeout, 1e-6)  # always forward, even past a timer float rounding left due
        return []


class VirtualLoop(asyncio.SelectorEventLoop):
    def __init__(self):
        self._clock = [0.0]
        super().__init__(_Selector(self._clock))

    def time(self) -> float:
        return self._clock[0]


class SimulatedLink(RangeFetcher):
    """Connections to a server holding ``data`` (a .gvs file's bytes) behind one link that
    follows ``schedule`` from the moment the link is opened: fetches in flight at once share
    its token bucket, as the server's connections from one client do."""

    def __init__(self, data: bytes, schedule: Schedule, rtt: float = RTT, url: str = "sim://clip.gvs"):
        super().__init__(url, retries=0)
        self.data, self.schedule, self.rtt = data, schedule, rtt
        self.bucket: TokenBucket | None = None

    async def __aenter__(self) -> SimulatedLink:
        self.bucket = TokenBucket(self.schedule, now())
        return self

    async def __aexit__(self, *exc) -> None:
        pass

    async def _one_request(self, pos: int, end: int, call: Received, deadline: float | None) -> bool:
        self.size, self.etag = len(self.data), '"sim"'
        if deadline is not None and now() + self.rtt >= deadline:
            await asyncio.sleep(max(0.0, deadline - now()))
            return True
        await asyncio.sleep(self.rtt)
        last = min(end, len(self.data))
        bucket = self.bucket
        assert bucket is not None, "opened by __aenter__"
        while pos < last:
            n = min(last - pos, int(min(CHUNK, max(1024, bucket.rate() * 0.05 / 8))))  # as the server cuts
            try:
                if deadline is None:
                    await bucket.take(n)
                else:
                    await asyncio.wait_for(bucket.take(n), max(0.0, deadline - now()))
            except TimeoutError:
                return True  # abandoned at the deadline: what arrived is a valid prefix
            call.add(self.data[pos : pos + n])
            self.bytes_received += n
            pos += n
        return True


def simulate(path: str | Path | bytes, rule, schedule: Schedule, duration_s: float, rtt: float = RTT,
             overlap: bool = True):  # fmt: skip
    """One session of ``duration_s`` seconds of video in simulated time; its PlaybackStats.
    ``overlap``: as :class:`~geovideo.net.session.Session` takes it."""
    data = path if isinstance(path, bytes) else Path(path).read_bytes()
    link = SimulatedLink(data, schedule, rtt)
    session = Session("sim://clip.gvs", rule, duration_s, fetcher=link, overlap=overlap)
    with asyncio.Runner(loop_factory=VirtualLoop) as runner:
        return runner.run(session.run())
