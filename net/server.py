"""``geovideo serve``: a directory of .gvs files over HTTP/1.1, with byte ranges and shaping.

GET and HEAD of the files in one directory (never outside it), single byte ranges (206 with
Content-Range, 416 when unsatisfiable; a multi-range or malformed Range header is ignored,
as RFC 9110 allows), strong ETags and If-Range, CORS for players in browsers, a JSON listing
of the clips at ``/``. Bodies are paced by a token bucket per client address (``--rate`` or
``--trace``: each client's link, which all its connections share, so that a client that
reconnects finds its link as it left it) after an optional added latency; nothing is
buffered whole.

The protocol is HTTP/1.1 on an asyncio protocol of its own (keep-alive, pipelining, no
request bodies): :meth:`Server.reply` decides what a request gets, :class:`_Connection`
parses requests and writes replies. An unpaced body of up to ``WHOLE`` bytes is read and
handed to the transport in one go, the player's common case; anything else is sent in
chunks by a task that waits for the client. Units as in :mod:`geovideo.net.shaping`.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import functools
import http
import json
import os
import re
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass
from email.utils import formatdate
from pathlib import Path
from stat import S_ISREG
from urllib.parse import unquote

from geovideo.codec import FormatError, GvsFile

from .shaping import Schedule, TokenBucket

CHUNK = 16384  # bytes per paced write at most; at low rates, 50 ms' worth (1 KB at least)
WHOLE = 1 << 18  # an unpaced body up to this size is written at once, longer ones in parts of it (the
# bytes a connection holds in memory stay near this, whatever it asks for)
MAX_HEAD = 16384  # bytes of request line and headers at most (431 beyond)
WRITE_TIMEOUT = 10.0  # a client that accepts nothing of what is sent for this long is dropped
KEEPALIVE_TIMEOUT = 15.0  # an idle connection, or one whose headers do not complete, closes after this
SHUTDOWN_TIMEOUT = 2.0  # on Ctrl-C, responses under way get this long to finish
LINKS = 4096  # clients whose paced links are kept (one seen before all of them gets a new one)
RESOLVE_TTL = 1.0  # seconds a request path's file is remembered (a file added, removed or relinked shows after it)
UNSATISFIABLE = "unsatisfiable"
CORS = {
    "Access-Control-Allow-Origin": "*",
    "Access-Control-Allow-Headers": "Range, If-Range",
    "Access-Control-Expose-Headers": "Content-Range, Content-Length, Accept-Ranges, ETag",
}
ALLOW = {**CORS, "Allow": "GET, HEAD, OPTIONS"}
PHRASES = {s.value: s.phrase for s in http.HTTPStatus}
TOKEN = re.compile(rb"[!#$%&'*+\-.^_`|~0-9A-Za-z]+")


def resolve(root: Path, raw_path: str) -> Path | None:
    """The file a request path names inside ``root``, or None for anything else: encoded
    slashes or backslashes, NUL, ``.`` or ``..`` segments, hidden files, and any path whose
    real location (symlinks followed) is outside ``root``."""
    raw = raw_path.split("?", 1)[0]
    if re.search(r"%(2f|5c|00)", raw, re.IGNORECASE) or "\\" in raw or "\x00" in raw:
        return None
    parts = unquote(raw).split("/")
    if parts[0] != "" or any(p in ("", ".", "..") or p.startswith(".") for p in parts[1:]):
        return None
    base = root.resolve()
    path = base.joinpath(*parts[1:]).resolve()
    if not path.is_relative_to(base) or path == base or not path.is_file():
        return None
    return path


def parse_range(value: str, size: int):
    """``(first, last)`` inclusive for a single satisfiable range, UNSATISFIABLE, or None to
    ignore the header (malformed, or several ranges)."""
    m = re.fullmatch(r"\s*bytes\s*=\s*(\d*)\s*-\s*(\d*)\s*", value)
    if not m or m.group(1) == m.group(2) == "":
        return None
    first, last = m.groups()
    if first == "":  # the last N bytes
        n = int(last)
        return (max(0, size - n), size - 1) if n > 0 and size > 0 else UNSATISFIABLE
    start = int(first)
    if last and int(last) < start:
        return None
    if start >= size:
        return UNSATISFIABLE
    return (start, min(int(last), size - 1) if last else size - 1)


def clip_listing(root: Path) -> list[dict]:
    """What ``GET /`` returns: one record per .gvs file, with its header's essentials."""
    items = []
    for path in sorted(root.glob("*.gvs")):
        if path.name.startswith(".") or not resolve(root, "/" + path.name):
            continue
        item = {"name": path.name, "bytes": path.stat().st_size}
        try:
            f = GvsFile(path)
            h = f.header
            item.update(frames=h.frames, gofs=h.gof_count, grid=[h.height, h.width], vertices=h.vertices,
                        frame_rate=h.frame_rate, bpv=round(h.bpv(f.size), 4))  # fmt: skip
        except (FormatError, OSError) as e:
            item["error"] = str(e)
        items.append(item)
    return items


@dataclass
class Request:
    """One parsed request head; ``headers`` keyed by lower-case name (repeats joined by ", ")."""

    method: str
    target: str
    version: str
    headers: dict[str, str]

    @property
    def keep_alive(self) -> bool:
        if "connection" not in self.headers:
            return self.version == "HTTP/1.1"
        tokens = {t.strip().lower() for t in self.headers["connection"].split(",")}
        return "close" not in tokens and (self.version == "HTTP/1.1" or "keep-alive" in tokens)


class BadRequest(Exception):
    """A request that gets ``status`` and the connection closed: it cannot be parsed, or has a body."""

    def __init__(self, status: int, text: str):
        super().__init__(text)
        self.status = status


def parse_request(head: bytes) -> Request:
    """The request in ``head`` (its bytes before the blank line), or :class:`BadRequest`."""
    lines = head.split(b"\r\n")
    if head.count(b"\r") != len(lines) - 1 or head.count(b"\n") != len(lines) - 1:
        raise BadRequest(400, "a bare CR or LF in the request head")
    words = lines[0].split(b" ")
    if len(words) != 3 or not TOKEN.fullmatch(words[0]) or not words[1] or not words[1].isascii():
        raise BadRequest(400, "malformed request line")
    method, target, version = (w.decode("ascii") for w in words)
    if version not in ("HTTP/1.1", "HTTP/1.0"):
        raise BadRequest(505 if re.fullmatch(r"HTTP/\d\.\d", version) else 400, f"not HTTP/1.x: {version[:20]}")
    headers: dict[str, str] = {}
    for line in lines[1:]:
        name, colon, value = line.partition(b":")
        if not colon or not TOKEN.fullmatch(name):  # a space before the colon, or a folded line
            raise BadRequest(400, "malformed header line")
        key, text = name.decode("ascii").lower(), value.strip(b" \t").decode("latin-1")
        headers[key] = f"{headers[key]}, {text}" if key in headers else text
    if "transfer-encoding" in headers or headers.get("content-length", "0") != "0":
        raise BadRequest(400, "request bodies are not accepted")
    if version == "HTTP/1.1" and "host" not in headers:
        raise BadRequest(400, "no Host header")
    return Request(method, target, version, headers)


@dataclass
class Reply:
    """What a request gets: status, headers, then ``body`` or ``length`` bytes of the open
    file ``fd`` from ``offset`` (the connection closes ``fd``)."""

    status: int
    headers: dict[str, str]
    body: bytes = b""
    fd: int = -1
    offset: int = 0
    length: int = 0
    send_body: bool = True  # False for HEAD: the headers say what GET would send
    close: bool = False  # close the connection after this reply

    @property
    def content_length(self) -> int:
        return self.length if self.fd >= 0 else len(self.body)

    def head(self, version: str = "HTTP/1.1") -> bytes:
        """The status line and headers, with Date, Content-Length and Connection (``version``:
        the request's; an HTTP/1.0 client is told that the connection stays open)."""
        lines = [f"HTTP/1.1 {self.status} {PHRASES[self.status]}", f"Date: {_date()}"]
        lines += [f"{k}: {v}" for k, v in self.headers.items()]
        if self.status != 204:
            lines.append(f"Content-Length: {self.content_length}")
        if self.close:
            lines.append("Connection: close")
        elif version == "HTTP/1.0":
            lines.append("Connection: keep-alive")
        return ("\r\n".join(lines) + "\r\n\r\n").encode("latin-1")


def _date() -> str:
    """The Date header's value."""
    return _http_date(int(time.time()))


@functools.lru_cache(maxsize=2)
def _http_date(t: int) -> str:
    """An HTTP date, formatted once per second (formatting is slow)."""
    return formatdate(t, usegmt=True)


@functools.lru_cache(maxsize=1024)
def _file_headers(size: int, mtime_ns: int) -> dict[str, str]:
    """A file's headers, its validators among them, by size and time (kept: dates format slowly)."""
    etag, last_modified = f'"{size:x}-{mtime_ns:x}"', formatdate(mtime_ns / 1e9, usegmt=True)
    return {**CORS, "Accept-Ranges": "bytes", "ETag": etag, "Last-Modified": last_modified,
            "Content-Type": "application/octet-stream"}  # fmt: skip


class Server:
    """The settings and the request semantics; connections to it are :class:`_Connection`."""

    def __init__(self, root, schedule: Schedule | None = None, latency: float = 0.0, log=None):
        """``log``: called with one access-log line per request (None: no log)."""
        self.root = Path(root)
        if not self.root.is_dir():
            raise ValueError(f"{root} is not a directory")
        self.schedule, self.latency, self.log = schedule, latency, log
        self.started = time.monotonic()  # traces run from here
        self._links: collections.OrderedDict[str, TokenBucket] = collections.OrderedDict()  # by client address
        self._resolved: dict[str, tuple[Path | None, float]] = {}

    def _resolve(self, raw_path: str) -> Path | None:
        """:func:`resolve`, remembered for ``RESOLVE_TTL`` seconds per request path: the real
        path takes a system call per path component, on what is otherwise a short request."""
        t = time.monotonic()
        hit = self._resolved.get(raw_path)
        if hit is not None and hit[1] > t:
            return hit[0]
        if len(self._resolved) >= 4096:
            self._resolved.clear()
        path = resolve(self.root, raw_path)
        self._resolved[raw_path] = (path, t + RESOLVE_TTL)
        return path

    def reply(self, request: Request) -> Reply:
        """What ``request`` gets; a file reply holds the file open (see :class:`Reply`)."""
        if request.method == "OPTIONS":
            return Reply(204, ALLOW)
        if request.method not in ("GET", "HEAD"):
            return Reply(405, ALLOW)
        head_only = request.method == "HEAD"
        if request.target.split("?", 1)[0] == "/":
            body = json.dumps({"clips": clip_listing(self.root)}, indent=1).encode()
            return Reply(200, {**CORS, "Content-Type": "application/json"}, body, send_body=not head_only)
        opened = self._open(request.target)
        if opened is None:
            return Reply(404, {**CORS, "Content-Type": "text/plain"}, b"not found\n", send_body=not head_only)
        fd, st = opened
        size = st.st_size
        headers = dict(_file_headers(size, st.st_mtime_ns))
        etag, last_modified = headers["ETag"], headers["Last-Modified"]
        span = None
        if "range" in request.headers:
            if_range = request.headers.get("if-range")
            if if_range is None or if_range in (etag, last_modified):
                span = parse_range(request.headers["range"], size)
        if span == UNSATISFIABLE:
            os.close(fd)
            return Reply(416, {**headers, "Content-Range": f"bytes */{size}"})
        first, last = span if span else (0, size - 1)
        if span:
            headers["Content-Range"] = f"bytes {first}-{last}/{size}"
        return Reply(206 if span else 200, headers, fd=fd, offset=first, length=last - first + 1,
                     send_body=not head_only)  # fmt: skip

    def _open(self, target: str) -> tuple[int, os.stat_result] | None:
        """The file ``target`` names, open, and its stat; None where there is none."""
        path = self._resolve(target)
        if path is None:
            return None
        try:
            fd = os.open(path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
        except OSError:  # gone since it was resolved
            self._resolved.pop(target, None)
            return None
        st = os.fstat(fd)
        if not S_ISREG(st.st_mode):  # no longer a regular file
            os.close(fd)
            return None
        return fd, st

    def bucket(self, remote: str) -> TokenBucket | None:
        """The pacing of a new connection from ``remote``: its client's link, made at its first
        connection and kept for the ``LINKS`` clients seen last. Per connection instead, a
        client would get a fresh burst with each connection it opens, even in an outage."""
        if self.schedule is None:
            return None
        if remote not in self._links:
            self._links[remote] = TokenBucket(self.schedule, self.started)
            if len(self._links) > LINKS:
                self._links.popitem(last=False)  # the client seen longest ago
        self._links.move_to_end(remote)
        return self._links[remote]


class _Connection(asyncio.Protocol):
    """One client: requests parsed from the bytes received and answered in order.

    A reply that can go at once (unpaced, no added latency, its body at most ``WHOLE``) is
    written from ``data_received``; any other is a task, and the requests behind it wait.
    A tick checks the timeouts: an idle connection, or a client that takes nothing of
    what was written, is closed."""

    def __init__(self, server: Server, connections: set):
        self.server, self.connections = server, connections
        self.loop = asyncio.get_running_loop()
        self.buffer = bytearray()
        self.busy = False  # a reply task is under way
        self.eof = False  # the client has sent all it will
        self.closing = False  # no further request is answered
        self.writes_paused = self.reads_paused = False
        self.drained: asyncio.Future | None = None
        self.task: asyncio.Task | None = None
        self.sent = self.flushed = 0  # bytes handed to the transport; of those, flushed at the last tick
        self.progress_at = self.waiting_since = time.monotonic()

    def connection_made(self, transport) -> None:
        self.transport = transport
        peer = transport.get_extra_info("peername")
        self.remote = peer[0] if isinstance(peer, tuple) else str(peer)
        self.bucket = self.server.bucket(self.remote)
        self.connections.add(self)
        self.ticker = self.loop.call_later(self._tick_s(), self._tick)

    @staticmethod
    def _tick_s() -> float:
        return min(1.0, KEEPALIVE_TIMEOUT / 4, WRITE_TIMEOUT / 4)

    def connection_lost(self, exc) -> None:
        self.connections.discard(self)
        self.ticker.cancel()
        self.closing = True
        if self.task is not None:  # and with it the wait for the client it may be in
            self.task.cancel()

    def pause_writing(self) -> None:
        self.writes_paused = True

    def resume_writing(self) -> None:
        self.writes_paused = False
        if self.drained is not None and not self.drained.done():
            self.drained.set_result(None)
        if not self.busy:
            self._serve()

    def data_received(self, data: bytes) -> None:
        self.buffer += data
        self._serve()

    def eof_received(self) -> bool:
        self.eof = True  # the client sends no more: answer what it sent, then close
        self._serve()
        return True

    def finish(self) -> None:
        """Answer nothing more; close once the reply under way is out (for shutdown)."""
        self.closing = True
        if not self.busy:
            self.transport.close()

    def _tick(self) -> None:
        t = time.monotonic()
        pending = self.transport.get_write_buffer_size()
        flushed = self.sent - pending
        if pending == 0 or flushed != self.flushed:
            self.progress_at, self.flushed = t, flushed
        if pending and t - self.progress_at > WRITE_TIMEOUT:  # the client takes nothing
            self.transport.abort()
            return
        if pending or self.busy:
            self.waiting_since = t
        elif t - self.waiting_since > KEEPALIVE_TIMEOUT:  # idle, or its headers never completed
            self.transport.close()
            return
        self.ticker = self.loop.call_later(self._tick_s(), self._tick)

    def _write(self, data: bytes, more: bytes = b"") -> None:
        self.sent += len(data) + len(more)
        if more:
            self.transport.writelines((data, more))  # one send for a reply's head and body
        else:
            self.transport.write(data)

    def _serve(self) -> None:
        """Answer the complete requests in the buffer, in order, while the client keeps up."""
        while not (self.busy or self.writes_paused or self.closing):
            end = self.buffer.find(b"\r\n\r\n", 0, MAX_HEAD + 4)
            if end < 0:
                if len(self.buffer) >= MAX_HEAD + 4:
                    self._refuse(BadRequest(431, "request headers too large"))
                elif self.eof:
                    self.closing = True
                    self.transport.close()
                break
            head = bytes(self.buffer[:end])
            del self.buffer[: end + 4]
            try:
                request = parse_request(head)
            except BadRequest as e:
                self._refuse(e)
                break
            self._answer(request)
            self.waiting_since = time.monotonic()
        full = len(self.buffer) >= MAX_HEAD + 4
        if full != self.reads_paused and not self.transport.is_closing():  # pipelined requests pile up
            self.transport.pause_reading() if full else self.transport.resume_reading()
            self.reads_paused = full

    def _refuse(self, e: BadRequest) -> None:
        reply = Reply(e.status, {**CORS, "Content-Type": "text/plain"}, f"{e}\n".encode(), close=True)
        self._write(reply.head(), reply.body)
        self._log("-", "-", reply, "-", time.monotonic())
        self.closing = True
        self.transport.close()

    def _answer(self, request: Request) -> None:
        t0 = time.monotonic()
        if self.server.latency or self.bucket is not None:
            self._start(self._answer_later(request, t0))
            return
        reply = self._reply(request)
        if reply.fd >= 0 and reply.send_body and reply.length > WHOLE:
            self._start(self._send(request, reply, t0))
            return
        body = reply.body if reply.send_body else b""
        if reply.fd >= 0:
            try:
                body = os.pread(reply.fd, reply.length, reply.offset) if reply.send_body else b""
            finally:
                os.close(reply.fd)
        self._write(reply.head(request.version), body)
        self._done(request, reply, t0, short=reply.send_body and len(body) < reply.content_length)

    def _reply(self, request: Request) -> Reply:
        reply = self.server.reply(request)
        reply.close = not request.keep_alive
        return reply

    def _start(self, coro) -> None:
        self.busy = True
        self.task = self.loop.create_task(coro)

    async def _answer_later(self, request: Request, t0: float) -> None:
        if self.server.latency:
            await asyncio.sleep(self.server.latency)
        await self._send(request, self._reply(request), t0)

    async def _send(self, request: Request, reply: Reply, t0: float) -> None:
        """Write ``reply``, its body in chunks as the client and the pacing allow; then go on."""
        short = False
        try:
            self._write(reply.head(request.version), reply.body if reply.send_body else b"")
            offset, left = reply.offset, reply.length if reply.fd >= 0 and reply.send_body else 0
            while left > 0:
                size = WHOLE
                if self.bucket is not None:
                    size = int(min(CHUNK, max(1024, self.bucket.rate() * 0.05 / 8)))
                chunk = os.pread(reply.fd, min(size, left), offset)
                if not chunk:  # the file shrank under us: end the reply short
                    short = True
                    break
                if self.bucket is not None:
                    await self.bucket.take(len(chunk))
                self._write(chunk)
                offset, left = offset + len(chunk), left - len(chunk)
                if self.writes_paused:
                    self.drained = self.loop.create_future()
                    await self.drained
        except (ConnectionError, OSError):
            self.transport.abort()
            return
        finally:
            if reply.fd >= 0:
                os.close(reply.fd)
        self.busy, self.task = False, None
        self._done(request, reply, t0, short)
        self._serve()

    def _done(self, request: Request, reply: Reply, t0: float, short: bool) -> None:
        self._log(request.method, request.target, reply, request.headers.get("range", "-"), t0)
        if reply.close or short:  # a short body leaves the client waiting: only closing ends it
            self.closing = True
            self.transport.close()
        elif self.closing:  # shut down, or the client half-closed, while this was under way
            self.transport.close()

    def _log(self, method: str, target: str, reply: Reply, span: str, t0: float) -> None:
        if self.server.log is not None:
            self.server.log(f'{self.remote} "{method} {target}" {reply.status} {reply.content_length} '
                            f"range={span} {time.monotonic() - t0:.3f}s")  # fmt: skip


class _Listener:
    """A listening server and its connections: :meth:`stop` lets replies under way finish."""

    def __init__(self, server: Server):
        self.connections: set[_Connection] = set()
        self.server = server

    async def start(self, host: str, port: int, sock: socket.socket | None = None) -> int:
        loop = asyncio.get_running_loop()
        factory = lambda: _Connection(self.server, self.connections)  # noqa: E731
        if sock is not None:
            self.listening = await loop.create_server(factory, sock=sock, backlog=1024)
        else:
            self.listening = await loop.create_server(factory, host, port, backlog=1024)
        return self.listening.sockets[0].getsockname()[1]

    async def stop(self) -> None:
        self.listening.close()
        for c in list(self.connections):
            c.finish()
        deadline = time.monotonic() + SHUTDOWN_TIMEOUT
        while self.connections and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        for c in list(self.connections):
            c.transport.abort()
        await asyncio.sleep(0)  # let the aborted connections' callbacks run
        await self.listening.wait_closed()


async def serve(server: Server, host: str = "127.0.0.1", port: int = 8000, ready=None, sock=None) -> None:
    """Serve until cancelled (on ``sock`` when given); ``ready(port)`` is called once listening."""
    listener = _Listener(server)
    port = await listener.start(host, port, sock)
    if ready:
        ready(port)
    try:
        await asyncio.Event().wait()
    finally:
        await listener.stop()


def serve_processes(server: Server, host: str, port: int, workers: int, ready=None) -> None:
    """Serve until interrupted from ``workers`` processes sharing one listening socket, each
    with its own event loop (the kernel hands each connection to one of them). This process
    only watches them: interrupted or terminated, it stops them all."""
    sock = socket.create_server((host, port), backlog=1024)
    children = []

    def stop(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        for _ in range(workers):
            pid = os.fork()
            if pid == 0:  # a worker: serve until stopped, then leave without the parent's cleanup
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                code = 0
                try:
                    asyncio.run(serve(server, sock=sock))
                except KeyboardInterrupt:
                    pass
                except BaseException as e:  # said here: this process ends without the parent's handlers
                    print(f"geovideo: error: serving process {os.getpid()}: {e}", file=sys.stderr, flush=True)
                    code = 1
                os._exit(code)
            children.append(pid)
        if ready:
            ready(sock.getsockname()[1])
        while children:  # until every worker has ended (one that fails ends alone)
            pid, _ = os.wait()
            children = [c for c in children if c != pid]
    except KeyboardInterrupt:
        pass
    finally:
        for pid in children:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)
        for pid in children:
            with contextlib.suppress(ChildProcessError):
                os.waitpid(pid, 0)
        sock.close()
        signal.signal(signal.SIGTERM, previous)


class BackgroundServer:
    """A server on its own thread and event loop, for tests, benchmarks and the demo.

    ``with BackgroundServer(Server(folder)) as url: ...`` serves on 127.0.0.1 at a free port.
    """

    def __init__(self, server: Server, host: str = "127.0.0.1", port: int = 0):
        self.server, self.host, self.port = server, host, port
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True)
        self._listener: _Listener | None = None

    def __enter__(self) -> str:
        self._thread.start()
        listener = _Listener(self.server)
        self.port = asyncio.run_coroutine_threadsafe(listener.start(self.host, self.port), self._loop).result(
            timeout=10
        )
        self._listener = listener
        return f"http://{self.host}:{self.port}"

    def __exit__(self, *exc) -> None:
        if self._listener is not None:
            asyncio.run_coroutine_threadsafe(self._listener.stop(), self._loop).result(timeout=10)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=10)
        self._loop.close()
