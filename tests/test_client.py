"""The range client against an in-process server, and against servers that misbehave."""

import asyncio
import os
import shutil
import socket
import subprocess
import threading
import time

import pytest

pytest.importorskip("aiohttp")

from geovideo.codec import encode_clip  # noqa: E402
from geovideo.codec.mesh import synthetic
from geovideo.codec.transform import NumpyTransform  # noqa: E402
from geovideo.net.client import RangeFetcher, StreamError  # noqa: E402
from geovideo.net.server import BackgroundServer, Server  # noqa: E402
from geovideo.net.shaping import Schedule  # noqa: E402


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("clips")
    (root / "a.gvs").write_bytes(encode_clip(synthetic.wobbling_sphere(40, 24), transform=NumpyTransform()))
    (root / "big.gvs").write_bytes(
        encode_clip(synthetic.wobbling_sphere(16, 64, facets=24), transform=NumpyTransform())
    )
    (root / "junk.gvs").write_bytes(b"\x89GVS\r\n\x1a\n" + bytes(200))
    return root


def run(coro):
    return asyncio.run(coro)


def test_open_and_fetch_gof_prefixes_then_top_up(folder):
    data = (folder / "a.gvs").read_bytes()

    async def go(url):
        async with RangeFetcher(url + "/a.gvs") as f:
            clip = await f.open()
            g = clip.gofs[1]
            head = await f.fetch(g.offset, g.offset + 100)
            rest = await f.fetch(g.offset + 100, g.offset + g.length)  # refinement: [have, want)
            return clip, head, rest

    with BackgroundServer(Server(folder)) as url:
        clip, head, rest = run(go(url))
    assert clip.size == len(data) and clip.header.frames == 40 and len(clip.gofs) == 3
    assert clip.etag and clip.index_bytes == clip.gofs[0].offset
    g = clip.gofs[1]
    assert head + rest == data[g.offset : g.offset + g.length]


def test_fetches_in_flight_at_once_share_the_client_s_link(folder):
    """Two fetches overlap on two connections; the server paces them as one link, and each
    call reports its own time to a first byte."""
    data = (folder / "big.gvs").read_bytes()
    a, b = (0, 35_000), (35_000, 70_000)

    async def go(url):
        async with RangeFetcher(url + "/big.gvs") as f:
            t0 = time.monotonic()
            first = asyncio.create_task(f.fetch_received(*a))
            await asyncio.sleep(0.1)
            second = await f.fetch_received(*b)
            return await first, second, time.monotonic() - t0

    with BackgroundServer(Server(folder, Schedule.constant(1.6e6), latency=0.05)) as url:
        first, second, seconds = run(go(url))
    assert bytes(first.got) == data[slice(*a)] and bytes(second.got) == data[slice(*b)]
    assert 0.04 < first.latency < 0.09 and 0.04 < second.latency < 0.3
    assert seconds > (70_000 - 16384) * 8 / 1.6e6  # one link's rate, not one per connection


def test_deadline_abandons_with_the_prefix_kept(folder):
    async def go(url):
        async with RangeFetcher(url + "/big.gvs") as f:
            clip = await f.open()
            g = clip.gofs[0]
            t0 = time.monotonic()
            part = await f.fetch(g.offset + 20000, g.offset + g.length, deadline=time.monotonic() + 0.5)
            return clip, part, time.monotonic() - t0

    # 200 kbit/s: the rest of the GOF would take seconds; the fetch gives up after 0.5 s.
    with BackgroundServer(Server(folder, Schedule.constant(2e5))) as url:
        clip, part, elapsed = run(go(url))
    g = clip.gofs[0]
    assert g.length > 40000 and 0 < len(part) < g.length - 20000 and elapsed < 1.5
    assert part == (folder / "big.gvs").read_bytes()[g.offset + 20000 : g.offset + 20000 + len(part)]
    assert clip.first_bytes == (folder / "big.gvs").read_bytes()[clip.index_bytes : 16384]


def test_a_range_past_the_end_is_a_stream_error(folder):
    size = (folder / "a.gvs").stat().st_size

    async def go(url, start, end, allow_short=False):
        async with RangeFetcher(url + "/a.gvs") as f:
            return await f.fetch(start, end, allow_short=allow_short)

    with BackgroundServer(Server(folder)) as url:
        for start in (size - 10, size, size + 100):  # ends inside, at and past the end (206 and 416)
            with pytest.raises(StreamError, match="the file ends"):
                run(go(url, start, size + 200))
        assert len(run(go(url, size - 10, size + 200, allow_short=True))) == 10


def test_errors_are_stream_errors(folder):
    async def go(url, name):
        async with RangeFetcher(url + name, retries=1, backoff=0.01) as f:
            return await f.open()

    with BackgroundServer(Server(folder)) as url:
        with pytest.raises(StreamError, match="HTTP 404"):
            run(go(url, "/missing.gvs"))
        with pytest.raises(StreamError, match="unsupported version"):
            run(go(url, "/junk.gvs"))
    free = socket.socket()
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()
    with pytest.raises(StreamError, match="gave up"):
        run(go(f"http://127.0.0.1:{port}", "/a.gvs"))


def test_an_outage_is_ridden_out_and_only_a_long_one_gives_up(folder):
    """Nothing for 1.5 s after the link's first burst, then 4 Mbit/s: many stall timeouts in a
    row, none of them a failed retry; with an outage timeout under the outage, a StreamError."""
    size = (folder / "big.gvs").stat().st_size
    assert size > 40000

    async def go(url, **kw):
        async with RangeFetcher(url + "/big.gvs", stall_timeout=0.2, retries=1, backoff=0.01, **kw) as f:
            return await f.fetch(0, 40000)

    with BackgroundServer(Server(folder, Schedule((0.0, 1.5), (0.0, 4e6)))) as url:
        t0 = time.monotonic()
        assert run(go(url)) == (folder / "big.gvs").read_bytes()[:40000]
        assert time.monotonic() - t0 >= 1.0
    with BackgroundServer(Server(folder, Schedule((0.0, 30.0), (0.0, 4e6)))) as url:
        with pytest.raises(StreamError, match="no byte came for"):
            run(go(url, outage_timeout=0.8))


class FlakyServer:
    """A raw HTTP server that answers Range requests but resets every connection after
    ``cut`` body bytes: the client must resume where it stopped."""

    def __init__(self, data: bytes, cut: int):
        self.data, self.cut, self.requests = data, cut, 0
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.port = self.sock.getsockname()[1]
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            with conn:
                req = b""
                while b"\r\n\r\n" not in req:
                    piece = conn.recv(4096)
                    if not piece:
                        break
                    req += piece
                self.requests += 1
                line = [h for h in req.decode().split("\r\n") if h.lower().startswith("range:")][0]
                first, last = line.split("=")[1].split("-")
                first, last = int(first), min(int(last), len(self.data) - 1)
                body = self.data[first : last + 1]
                head = (
                    f"HTTP/1.1 206 Partial Content\r\nContent-Length: {len(body)}\r\n"
                    f'Content-Range: bytes {first}-{last}/{len(self.data)}\r\nETag: "x"\r\n\r\n'
                )
                conn.sendall(head.encode() + body[: self.cut])  # then drop the connection

    def close(self):
        self.sock.close()


def test_resets_mid_response_resume_from_the_bytes_held(folder):
    data = (folder / "a.gvs").read_bytes()
    flaky = FlakyServer(data, cut=3000)

    async def go():
        async with RangeFetcher(f"http://127.0.0.1:{flaky.port}/a.gvs", backoff=0.01, retries=3) as f:
            clip = await f.open()
            g = clip.gofs[0]
            return clip, await f.fetch(g.offset, g.offset + g.length)

    try:
        clip, got = run(go())
    finally:
        flaky.close()
    g = clip.gofs[0]
    assert got == data[g.offset : g.offset + g.length]
    assert flaky.requests > g.length // 3000  # it really was cut, and resumed each time


def test_server_restart_mid_stream(folder):
    """The server goes away between two requests and comes back on the same port."""
    data = (folder / "a.gvs").read_bytes()
    server = BackgroundServer(Server(folder))
    url = server.__enter__()
    port = server.port

    async def go():
        async with RangeFetcher(url + "/a.gvs", backoff=0.2, retries=6) as f:
            clip = await f.open()
            server.__exit__(None, None, None)  # down...
            again = BackgroundServer(Server(folder), port=port)
            threading.Timer(0.3, again.__enter__).start()  # ...and back after 0.3 s
            g = clip.gofs[2]
            try:
                return clip, await f.fetch(g.offset, g.offset + g.length)
            finally:
                await asyncio.sleep(0.5)
                again.__exit__(None, None, None)

    clip, got = run(go())
    g = clip.gofs[2]
    assert got == data[g.offset : g.offset + g.length]


@pytest.mark.skipif(shutil.which("nginx") is None, reason="nginx not installed")
def test_against_nginx(folder, tmp_path):
    free = socket.socket()
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()
    conf = tmp_path / "nginx.conf"
    user = "user root;\n" if os.geteuid() == 0 else ""  # workers must read pytest's private tmp folder
    conf.write_text(
        user + f"daemon off; pid {tmp_path}/nginx.pid; error_log {tmp_path}/error.log;\n"
        f"events {{}}\nhttp {{ access_log off; client_body_temp_path {tmp_path};\n"
        f"  server {{ listen 127.0.0.1:{port}; root {folder}; }} }}\n"
    )
    proc = subprocess.Popen(["nginx", "-c", str(conf), "-p", str(tmp_path)])
    try:
        time.sleep(0.5)

        async def go():
            async with RangeFetcher(f"http://127.0.0.1:{port}/a.gvs") as f:
                clip = await f.open()
                g = clip.gofs[1]
                return clip, await f.fetch(g.offset, g.offset + g.length)

        clip, got = run(go())
        g = clip.gofs[1]
        assert got == (folder / "a.gvs").read_bytes()[g.offset : g.offset + g.length]
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_a_stalled_response_is_abandoned_at_the_deadline(folder):
    """A server that sends 1000 body bytes and then nothing: the client keeps the 1000."""
    data = (folder / "a.gvs").read_bytes()
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(4)
    port = sock.getsockname()[1]

    def stall():
        conn, _ = sock.accept()
        conn.recv(4096)
        head = (
            f"HTTP/1.1 206 Partial Content\r\nContent-Length: 5000\r\nContent-Range: bytes 100-5099/{len(data)}\r\n\r\n"
        )
        conn.sendall(head.encode() + data[100:1100])
        time.sleep(5)
        conn.close()

    threading.Thread(target=stall, daemon=True).start()

    async def go():
        async with RangeFetcher(f"http://127.0.0.1:{port}/a.gvs", stall_timeout=10) as f:
            t0 = time.monotonic()
            got = await f.fetch(100, 5100, deadline=time.monotonic() + 0.5)
            return got, time.monotonic() - t0

    try:
        got, elapsed = run(go())
    finally:
        sock.close()
    assert got == data[100:1100] and elapsed < 2


def test_open_can_leave_a_long_connectivity_block_for_later(source_clip, tmp_path, monkeypatch):
    import geovideo.net.client as client
    from geovideo.codec import container

    monkeypatch.setattr(client, "FIRST_REQUEST", 256)  # the block then lies past the first request
    (tmp_path / "s.gvs").write_bytes(source_clip)
    full, _ = container.parse(source_clip)

    async def go(defer):
        with BackgroundServer(Server(tmp_path)) as url:
            async with RangeFetcher(url + "/s.gvs") as f:
                return await f.open(defer_connectivity=defer), f.bytes_received

    (clip, got), (whole, got_whole) = run(go(True)), run(go(False))
    at, n = clip.pending
    assert whole.pending is None and whole.header.connectivity == full.connectivity
    assert clip.header.connectivity == b"" and clip.header.heads == full.heads and clip.first_bytes == b""
    assert got < got_whole and source_clip[at : at + len(clip.block_start)] == clip.block_start
    assert clip.with_connectivity(source_clip[at : at + n]).header == full
    bad = bytearray(source_clip[at : at + n])
    bad[n // 2] ^= 1
    with pytest.raises(StreamError, match="CRC"):
        clip.with_connectivity(bytes(bad))
    monkeypatch.setattr(client.connectivity, "charted", lambda head: True)  # a multi-chart video waits for it
    assert run(go(True))[0].pending is None
