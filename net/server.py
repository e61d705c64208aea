"""``geovideo serve``: a directory of .gvs files over HTTP/1.1, with byte ranges and shaping.

GET and HEAD of the files in one directory (never outside it), single byte ranges (206 with
Content-Range, 416 when unsatisfiable; a multi-range or malformed Range header is ignored,
as RFC 9110 allows), strong ETags and If-Range, CORS for players in browsers, a JSON listing
of the clips at ``/``. Bodies are streamed in chunks paced by a per-connection token bucket
(``--rate`` or ``--trace``) after an optional added latency; nothing is buffered whole.
Units as in :mod:`geovideo.net.shaping`.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import re
import signal
import socket
import sys
import threading
import time
import weakref
from email.utils import formatdate
from pathlib import Path
from urllib.parse import unquote

from aiohttp import web

from geovideo.codec import FormatError, GvsFile

from .shaping import Schedule, TokenBucket

CHUNK = 16384  # bytes per write at most; at low rates, 50 ms' worth (1 KB at least)
WRITE_TIMEOUT = 10.0  # a client that takes longer to accept one chunk is dropped
KEEPALIVE_TIMEOUT = 15.0  # an idle connection, or one whose headers do not complete, closes after this
SHUTDOWN_TIMEOUT = 2.0  # on Ctrl-C, responses under way get this long to finish
RESOLVE_TTL = 1.0  # seconds a request path's file is remembered (a file added, removed or relinked shows after it)
UNSATISFIABLE = "unsatisfiable"
CORS = {
    "Access-Control-Allow-Origin": "*",
    "Access-Control-Allow-Headers": "Range, If-Range",
    "Access-Control-Expose-Headers": "Content-Range, Content-Length, Accept-Ranges, ETag",
}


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


class Server:
    """The request handler and its settings; :meth:`app` builds the aiohttp application."""

    def __init__(self, root, schedule: Schedule | None = None, latency: float = 0.0, log=None):
        """``log``: called with one access-log line per request (None: no log)."""
        self.root = Path(root)
        if not self.root.is_dir():
            raise ValueError(f"{root} is not a directory")
        self.schedule, self.latency, self.log = schedule, latency, log
        self.started = time.monotonic()  # traces run from here
        self._buckets: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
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

    def app(self) -> web.Application:
        app = web.Application()
        app.router.add_route("*", "/{tail:.*}", self.handle)
        return app

    def _bucket(self, request: web.Request) -> TokenBucket | None:
        if self.schedule is None:
            return None
        conn = request.transport  # one per connection: keep-alive requests share a bucket
        if conn is None:
            return TokenBucket(self.schedule, self.started)
        if conn not in self._buckets:
            self._buckets[conn] = TokenBucket(self.schedule, self.started)
        return self._buckets[conn]

    async def handle(self, request: web.Request) -> web.StreamResponse:
        if self.log is None:
            return await self._handle(request)
        t0 = time.monotonic()
        resp = await self._handle(request)
        span = request.headers.get("Range", "-")
        self.log(f'{request.remote} "{request.method} {request.raw_path}" {resp.status} {resp.content_length or 0} '
                 f'range={span} {time.monotonic() - t0:.3f}s')  # fmt: skip
        return resp

    async def _handle(self, request: web.Request) -> web.StreamResponse:
        if request.method == "OPTIONS":
            return web.Response(status=204, headers={**CORS, "Allow": "GET, HEAD, OPTIONS"})
        if request.method not in ("GET", "HEAD"):
            return web.Response(status=405, headers={**CORS, "Allow": "GET, HEAD, OPTIONS"})
        if self.latency:
            await asyncio.sleep(self.latency)
        if request.raw_path.split("?", 1)[0] == "/":
            body = json.dumps({"clips": clip_listing(self.root)}, indent=1).encode()
            return web.Response(body=body, content_type="application/json", headers=CORS)
        path = self._resolve(request.raw_path)
        try:
            stat = path.stat() if path is not None else None
        except OSError:  # gone since it was resolved
            self._resolved.pop(request.raw_path, None)
            stat = None
        if stat is None or path is None:
            return web.Response(status=404, text="not found\n", headers=CORS)
        size = stat.st_size
        etag = f'"{size:x}-{stat.st_mtime_ns:x}"'
        last_modified = formatdate(stat.st_mtime, usegmt=True)
        headers = {**CORS, "Accept-Ranges": "bytes", "ETag": etag, "Last-Modified": last_modified,
                   "Content-Type": "application/octet-stream"}  # fmt: skip
        span = None
        if "Range" in request.headers:
            if_range = request.headers.get("If-Range")
            if if_range is None or if_range in (etag, last_modified):
                span = parse_range(request.headers["Range"], size)
        if span == UNSATISFIABLE:
            return web.Response(status=416, headers={**headers, "Content-Range": f"bytes */{size}"})
        first, last = span if span else (0, size - 1)
        if span:
            headers["Content-Range"] = f"bytes {first}-{last}/{size}"
        resp = web.StreamResponse(status=206 if span else 200, headers=headers)
        resp.content_length = last - first + 1
        await resp.prepare(request)
        if request.method == "HEAD":
            return resp
        try:
            await self._send(request, resp, path, first, last - first + 1)
        except (TimeoutError, ConnectionError):  # the client left, or stopped reading
            if request.transport is not None:
                request.transport.close()
        return resp

    async def _send(self, request, resp, path: Path, offset: int, length: int) -> None:
        bucket = self._bucket(request)
        size = CHUNK
        with open(path, "rb") as fh:
            if bucket is None and request.transport is not None:  # unpaced: the kernel copies (headers are out)
                try:
                    sending = asyncio.get_running_loop().sendfile(request.transport, fh, offset, length)
                    await asyncio.wait_for(sending, WRITE_TIMEOUT * (1 + length / CHUNK))  # the loop's least rate
                    return
                except NotImplementedError:  # a transport without sendfile (TLS): the loop below
                    pass
            fh.seek(offset)
            while length > 0:
                if bucket:
                    size = int(min(CHUNK, max(1024, bucket.rate() * 0.05 / 8)))
                chunk = fh.read(min(size, length))
                if not chunk:  # the file shrank under us: end the response short
                    break
                if bucket:
                    await bucket.take(len(chunk))
                await asyncio.wait_for(resp.write(chunk), WRITE_TIMEOUT)
                length -= len(chunk)


async def _start(server: Server, host: str, port: int, sock: socket.socket | None = None):
    runner = web.AppRunner(server.app(), keepalive_timeout=KEEPALIVE_TIMEOUT, access_log=None,
                           shutdown_timeout=SHUTDOWN_TIMEOUT)  # fmt: skip
    await runner.setup()
    site = web.SockSite(runner, sock) if sock is not None else web.TCPSite(runner, host, port)
    await site.start()
    return runner, runner.addresses[0][1]


async def serve(server: Server, host: str = "127.0.0.1", port: int = 8000, ready=None, sock=None) -> None:
    """Serve until cancelled (on ``sock`` when given); ``ready(port)`` is called once listening."""
    runner, port = await _start(server, host, port, sock)
    if ready:
        ready(port)
    try:
        await asyncio.Event().wait()
    finally:
        await runner.cleanup()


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
        self._runner = None

    def __enter__(self) -> str:
        self._thread.start()
        future = asyncio.run_coroutine_threadsafe(_start(self.server, self.host, self.port), self._loop)
        self._runner, self.port = future.result(timeout=10)
        return f"http://{self.host}:{self.port}"

    def __exit__(self, *exc) -> None:
        if self._runner is not None:
            asyncio.run_coroutine_threadsafe(self._runner.cleanup(), self._loop).result(timeout=10)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=10)
        self._loop.close()
