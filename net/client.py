"""The range-fetching client: a clip's header and index, then GOF prefixes, topped up later.

Works against any server that answers HTTP Range requests. Units as in
:mod:`geovideo.net.shaping` (bytes, bits per second, seconds).

``RangeFetcher.open()`` reads header and index with one range request (two if the index is
longer than the first guess); ``open(defer_connectivity=True)`` leaves out a long connectivity
block, which only the source mesh needs, for the session to fetch while the grid plays
(``RemoteClip.pending``, ``with_connectivity``); ``fetch(start, end)`` gets bytes ``[start, end)`` of the file,
resuming after resets and truncated responses, and stops at a deadline with what it has:
every prefix of a GOF is a valid stream, so an abandoned download still counts.
"""

from __future__ import annotations

import asyncio
import dataclasses
import re
from collections.abc import Callable
from dataclasses import dataclass, field

import aiohttp

from geovideo.codec import FormatError, container
from geovideo.codec.container import ClipHeader, GofEntry
from geovideo.codec.source import connectivity

from . import StreamError
from .shaping import now

FIRST_REQUEST = 16384  # bytes asked for first: the header, the index of ~90 GOFs, then GOF 0's start
OUTAGE_TIMEOUT = 120.0  # seconds without a byte on a live connection before a fetch gives up
CHUNK = 16384
CONNECTIONS = 2  # fetches in flight at once: the one ending and the next (Session's overlap)


@dataclass(frozen=True)
class RemoteClip:
    url: str
    size: int  # bytes of the whole file
    etag: str | None
    header: ClipHeader
    gofs: list[GofEntry]
    index_bytes: int
    first_bytes: bytes = b""  # what the first request brought beyond the index: GOF 0's start
    pending: tuple[int, int] | None = None  # (offset, length) of a connectivity block not fetched yet
    index: bytes = b""  # with ``pending``: header and index, zeros where the block goes
    block_start: bytes = b""  # with ``pending``: the block's first bytes, which the first request brought

    def gof_seconds(self, k: int) -> float:
        return self.gofs[k].frames / self.header.frame_rate

    def with_connectivity(self, block: bytes) -> RemoteClip:
        """This clip once its pending connectivity ``block`` has come: the index checked whole
        (its CRC covers the block); a :class:`StreamError` if it fails."""
        if self.pending is None:
            return self
        at, n = self.pending
        if len(block) != n:
            raise StreamError(f"{self.url}: {len(block)} bytes of a {n}-byte connectivity block")
        try:
            header, gofs = container.parse(self.index[:at] + block + self.index[at + n :], self.size,
                                           unpack_source=False)  # fmt: skip
        except FormatError as e:
            raise StreamError(f"{self.url}: {e}") from e
        return dataclasses.replace(self, header=header, gofs=gofs, pending=None, index=b"", block_start=b"")


@dataclass
class Received:
    """What one :meth:`RangeFetcher.fetch` call has received so far; ``progress`` (if any) is
    called with each chunk as it comes, so that a caller can use a prefix at once and overlap
    its next request with this one's end."""

    asked: float  # when the fetch began
    progress: Callable[[bytes], None] | None = None
    got: bytearray = field(default_factory=bytearray)
    latency: float = 0.0  # from ``asked`` to the first byte

    def add(self, chunk: bytes) -> None:
        if not self.got:
            self.latency = now() - self.asked
        self.got += chunk
        if self.progress is not None:
            self.progress(chunk)


class RangeFetcher:
    """Range requests for one URL over keep-alive connections: one per fetch in flight, at
    most ``CONNECTIONS`` (a session overlaps a request with the end of the one before).

    A failed request is retried ``retries`` times in a row, each after twice the last pause
    (from ``backoff``); bytes received start the count again. A response that stalls, no
    byte for ``stall_timeout`` on a connection that was made, is a link gone quiet (an
    outage), not a server gone: it is asked for again, without counting, for as long as
    ``outage_timeout`` seconds pass without a byte."""

    def __init__(self, url: str, stall_timeout: float = 2.0, retries: int = 5, backoff: float = 0.1,
                 outage_timeout: float = OUTAGE_TIMEOUT):  # fmt: skip
        self.url, self.stall_timeout, self.retries, self.backoff = url, stall_timeout, retries, backoff
        self.outage_timeout = outage_timeout
        self.session: aiohttp.ClientSession | None = None
        self.etag: str | None = None
        self.size: int | None = None
        self.bytes_received = 0
        self.latency = 0.0  # seconds from the last fetch's request to its first byte (per call: Received)

    async def __aenter__(self) -> RangeFetcher:
        self.session = aiohttp.ClientSession(
            connector=aiohttp.TCPConnector(limit=CONNECTIONS, force_close=False),
            timeout=aiohttp.ClientTimeout(total=None, sock_connect=5, sock_read=self.stall_timeout),
            auto_decompress=False,
        )
        return self

    async def __aexit__(self, *exc) -> None:
        if self.session:
            await self.session.close()

    async def open(self, defer_connectivity: bool = False) -> RemoteClip:
        """Header and index, validated against the file's size. ``defer_connectivity``: a
        connectivity block that the first request did not bring whole is left out (not that
        of a multi-chart video, which is drawn only as the source mesh): ``pending`` says
        where it lies, and :meth:`RemoteClip.with_connectivity` takes it in."""
        first = await self.fetch(0, FIRST_REQUEST, allow_short=True)
        try:
            length = container.header_length(first)
            if length is None:
                raise FormatError(f"{len(first)} bytes is too short for a .gvs header")
            if defer_connectivity and length > len(first):
                first, deferred = await self._open_deferred(first, length)
                if deferred is not None:
                    return deferred
            if length > len(first):
                first += await self.fetch(len(first), length)
            # The connectivity block is unpacked (and checked) where it is first used, by the
            # decoder, so that downloading starts at once; a bad block is a FormatError there.
            header, gofs = container.parse(first[:length], self.size, unpack_source=False)
        except FormatError as e:
            raise StreamError(f"{self.url}: {e}") from e
        size = self.size or len(first)
        return RemoteClip(
            self.url, size, self.etag, header, gofs, length, first[length : gofs[0].offset + gofs[0].length]
        )

    async def _open_deferred(self, first: bytes, length: int) -> tuple[bytes, RemoteClip | None]:
        """:meth:`open` without the connectivity block; None where it must be fetched (with
        the file's first bytes as far as they were read here)."""
        at, n, needed = container.connectivity_span(first)
        while needed > len(first):  # a long index: on to where the block starts
            first += await self.fetch(len(first), min(length, max(needed, 2 * len(first))))
            at, n, needed = container.connectivity_span(first)
        if n == 0 or at + n <= len(first):  # no block, or here already
            return first, None
        if len(first) < at + connectivity.FIXED.size:
            first += await self.fetch(len(first), at + connectivity.FIXED.size)
        if connectivity.charted(first[at:]):
            return first, None
        index = first[:at] + bytes(n) + await self.fetch(at + n, length)  # the KLT basis and the CRC
        header, gofs = container.parse(index, self.size, without_connectivity=True)
        return first, RemoteClip(self.url, self.size or length, self.etag, header, gofs, length, b"", (at, n), index,
                                 first[at:])  # fmt: skip

    async def fetch(self, start: int, end: int, deadline: float | None = None, allow_short: bool = False) -> bytes:
        """Bytes ``[start, end)``; fewer if ``deadline`` (monotonic) passes first, or, with
        ``allow_short``, if the file ends before ``end``."""
        call = await self.fetch_received(start, end, deadline, allow_short=allow_short)
        self.latency = call.latency
        return bytes(call.got)

    async def fetch_received(self, start: int, end: int, deadline: float | None = None,
                             progress: Callable[[bytes], None] | None = None,
                             allow_short: bool = False) -> Received:  # fmt: skip
        """:meth:`fetch` with its own latency, each chunk passed to ``progress`` as it comes:
        what a caller that overlaps fetches needs (``self.latency`` is the last to finish)."""
        call = Received(now(), progress)
        got, failures, quiet = call.got, 0, None  # quiet: since when the link has sent nothing
        while start + len(got) < end:
            if deadline is not None and now() >= deadline:
                break
            held, done = len(got), False
            try:
                done = await self._one_request(start + len(got), end, call, deadline)
                failures = 0
            except (TimeoutError, aiohttp.ClientError, ConnectionError) as e:
                if len(got) > held:
                    quiet = None
                if isinstance(e, aiohttp.SocketTimeoutError):  # connected, then silent: an outage
                    quiet = now() - self.stall_timeout if quiet is None else quiet
                    if now() - quiet > self.outage_timeout:
                        raise StreamError(f"{self.url}: no byte came for {now() - quiet:.0f} s") from e
                    continue
                failures = 0 if len(got) > held else failures + 1  # progress resets the count
                if failures > self.retries:
                    raise StreamError(
                        f"{self.url}: gave up after {self.retries} retries: {e or type(e).__name__}"
                    ) from e
                await asyncio.sleep(self.backoff * 2 ** (failures - 1))
            if self.size is not None and start + len(got) >= self.size:
                if not allow_short and start + len(got) < end:
                    raise StreamError(f"{self.url}: the file ends at byte {self.size}, before {end}")
                break
            if done:
                break
        return call

    async def _one_request(self, pos: int, end: int, call: Received, deadline: float | None) -> bool:
        """One GET from ``pos``; adds to ``call``. True when no further request can help."""
        headers = {"Range": f"bytes={pos}-{end - 1}", "Accept-Encoding": "identity"}
        if self.etag:
            headers["If-Range"] = self.etag
        if self.session is None:
            raise RuntimeError("RangeFetcher used outside 'async with'")
        async with self.session.get(self.url, headers=headers) as resp:
            if resp.status == 416:
                self._learn_size(resp.headers.get("Content-Range", ""), None)
                return True  # nothing at pos: the caller decides whether that is short
            if resp.status == 200:
                if self.etag and resp.headers.get("ETag") != self.etag:
                    raise StreamError(f"{self.url}: the file changed on the server")
                skip = pos  # a server without ranges sends it all: skip to pos, read no further than end
                self.size = resp.content_length
            elif resp.status == 206:
                first = self._learn_size(resp.headers.get("Content-Range", ""), pos)
                if first != pos:
                    raise StreamError(f"{self.url}: asked for byte {pos}, got a range from {first}")
                skip = 0
            else:
                raise StreamError(f"{self.url}: HTTP {resp.status} {resp.reason}")
            self.etag = self.etag or resp.headers.get("ETag")
            remaining = end - pos
            while remaining > 0:
                if deadline is None:
                    chunk = await resp.content.readany()
                else:
                    left = deadline - now()
                    if left <= 0:
                        return True  # abandoned: what arrived is a valid prefix
                    try:
                        chunk = await asyncio.wait_for(resp.content.readany(), left)
                    except TimeoutError:
                        return True
                if not chunk:
                    return False  # the response ended early: the caller resumes, or sees the end
                self.bytes_received += len(chunk)
                if skip:
                    drop = min(skip, len(chunk))
                    chunk, skip = chunk[drop:], skip - drop
                take = chunk[:remaining]
                if take:
                    call.add(take)
                remaining -= len(take)
        return True

    def _learn_size(self, content_range: str, pos: int | None) -> int | None:
        m = re.fullmatch(r"bytes (?:(\d+)-(\d+)|\*)/(\d+)", content_range.strip())
        if not m:
            raise StreamError(f"{self.url}: bad Content-Range {content_range!r}")
        self.size = int(m.group(3))
        return int(m.group(1)) if m.group(1) is not None else None
