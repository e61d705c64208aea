"""The HTTP server: Range semantics, caching headers, CORS, the listing, path safety, shaping."""

import contextlib
import http.client
import json
import os
import socket
import time
from urllib.parse import urlparse

import pytest

pytest.importorskip("aiohttp")

from geovideo.codec import encode_clip  # noqa: E402
from geovideo.codec.mesh import synthetic
from geovideo.codec.transform import NumpyTransform  # noqa: E402
from geovideo.net.server import BackgroundServer, Server, parse_range, resolve  # noqa: E402
from geovideo.net.shaping import Schedule, parse_rate  # noqa: E402


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("clips")
    (root / "a.gvs").write_bytes(encode_clip(synthetic.wobbling_sphere(20, 16), transform=NumpyTransform()))
    (root / "blob.bin").write_bytes(bytes(range(256)) * 1000)  # 256000 bytes
    (root / "broken.gvs").write_bytes(b"not a geometry video")
    (root / ".hidden").write_bytes(b"secret")
    (root / "sub").mkdir()
    (root / "sub" / "inner.bin").write_bytes(b"inner")
    outside = tmp_path_factory.mktemp("outside")
    (outside / "secret.txt").write_bytes(b"secret")
    os.symlink(outside / "secret.txt", root / "link.bin")
    return root


@pytest.fixture(scope="module")
def url(folder):
    with BackgroundServer(Server(folder)) as u:
        yield u


def request(url, path, method="GET", headers=None):
    u = urlparse(url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=10)
    conn.putrequest(method, path, skip_accept_encoding=True)  # the path goes out exactly as given
    for k, v in (headers or {}).items():
        conn.putheader(k, v)
    conn.endheaders()
    resp = conn.getresponse()
    body = resp.read()
    conn.close()
    return resp, body


def test_whole_file_with_caching_and_cors_headers(url, folder):
    resp, body = request(url, "/blob.bin")
    assert resp.status == 200 and body == (folder / "blob.bin").read_bytes()
    assert resp.getheader("Accept-Ranges") == "bytes"
    assert resp.getheader("Content-Length") == "256000"
    assert resp.getheader("ETag").startswith('"') and resp.getheader("Last-Modified")
    assert resp.getheader("Access-Control-Allow-Origin") == "*"
    assert "Content-Range" in resp.getheader("Access-Control-Expose-Headers")
    assert resp.getheader("Content-Encoding") in (None, "identity")


@pytest.mark.parametrize(
    "spec, first, last",
    [("bytes=0-99", 0, 99), ("bytes=1000-", 1000, 255999), ("bytes=-10", 255990, 255999),
     ("bytes=255990-999999", 255990, 255999), ("bytes=5-5", 5, 5)],
)  # fmt: skip
def test_single_ranges(url, folder, spec, first, last):
    resp, body = request(url, "/blob.bin", headers={"Range": spec})
    assert resp.status == 206
    assert resp.getheader("Content-Range") == f"bytes {first}-{last}/256000"
    assert body == (folder / "blob.bin").read_bytes()[first : last + 1]


@pytest.mark.parametrize("spec", ["bytes=256000-", "bytes=999999-1000000", "bytes=-0"])
def test_unsatisfiable_range_is_416(url, spec):
    resp, _ = request(url, "/blob.bin", headers={"Range": spec})
    assert resp.status == 416 and resp.getheader("Content-Range") == "bytes */256000"


@pytest.mark.parametrize("spec", ["bytes=0-1,5-6", "items=0-5", "bytes=9-3", "bytes=-", "garbage"])
def test_multi_or_malformed_range_is_ignored(url, spec):
    resp, body = request(url, "/blob.bin", headers={"Range": spec})
    assert resp.status == 200 and len(body) == 256000


def test_if_range(url):
    etag = request(url, "/blob.bin", "HEAD")[0].getheader("ETag")
    resp, body = request(url, "/blob.bin", headers={"Range": "bytes=0-9", "If-Range": etag})
    assert resp.status == 206 and len(body) == 10
    resp, body = request(url, "/blob.bin", headers={"Range": "bytes=0-9", "If-Range": '"stale"'})
    assert resp.status == 200 and len(body) == 256000  # the file changed: send it whole


def test_head_and_methods(url):
    resp, body = request(url, "/blob.bin", "HEAD", headers={"Range": "bytes=0-9"})
    assert resp.status == 206 and body == b"" and resp.getheader("Content-Length") == "10"
    resp, _ = request(url, "/blob.bin", "OPTIONS")
    assert resp.status == 204 and "Range" in resp.getheader("Access-Control-Allow-Headers")
    resp, _ = request(url, "/blob.bin", "DELETE")
    assert resp.status == 405 and "GET" in resp.getheader("Allow")


def test_listing(url):
    resp, body = request(url, "/")
    clips = {c["name"]: c for c in json.loads(body)["clips"]}
    assert resp.status == 200 and set(clips) == {"a.gvs", "broken.gvs"}
    assert clips["a.gvs"]["frames"] == 20 and clips["a.gvs"]["grid"] == [16, 16]
    assert "too short" in clips["broken.gvs"]["error"]


@pytest.mark.parametrize(
    "path",
    ["/../outside/secret.txt", "/%2e%2e/secret.txt", "/sub/..%2fblob.bin", "/sub%2finner.bin", "/%2Fetc/passwd",
     "//etc/passwd", "/etc/passwd", "/link.bin", "/.hidden", "/sub/./inner.bin", "/sub\\inner.bin", "/nope.gvs",
     "/blob.bin%00", "/sub", "/..", "/%2e%2e%2f%2e%2e%2fetc%2fpasswd"],
)  # fmt: skip
def test_nothing_outside_the_folder(url, path):
    resp, body = request(url, path)
    assert resp.status == 404 and b"secret" not in body and b"root:" not in body


def test_subfolders_are_served(url):
    resp, body = request(url, "/sub/inner.bin")
    assert resp.status == 200 and body == b"inner"


def test_resolve_and_parse_range_directly(folder):
    assert resolve(folder, "/blob.bin") == (folder / "blob.bin").resolve()
    assert resolve(folder, "/blob.bin?x=1") == (folder / "blob.bin").resolve()
    assert resolve(folder, "/") is None and resolve(folder, "") is None
    assert parse_range("bytes=0-0", 0) == "unsatisfiable"
    assert parse_range("bytes=-5", 3) == (0, 2)


def test_rates_and_traces():
    assert parse_rate("4Mbit") == 4e6 and parse_rate("500kbit") == 5e5 and parse_rate("2e6") == 2e6
    for bad in ("fast", "4 Mbyte", "0", "-3Mbit"):
        with pytest.raises(ValueError):
            parse_rate(bad)
    s = Schedule.parse("# step down and up\n0 4Mbit\n10 1Mbit  # dip\n20 4Mbit\n")
    assert [s.rate_at(t) for t in (0, 9.9, 10, 15, 25, 1e6)] == [4e6, 4e6, 1e6, 1e6, 4e6, 4e6]
    with pytest.raises(ValueError, match="line 2"):
        Schedule.parse("0 4Mbit\n0 1Mbit\n")
    with pytest.raises(ValueError, match="no steps"):
        Schedule.parse("# nothing\n")


def test_shaping_paces_the_body(folder):
    # 256000 bytes at 2 Mbit/s is about 1.0 s; the bucket's 16 KB burst comes first.
    with BackgroundServer(Server(folder, Schedule.constant(2e6))) as u:
        t0 = time.monotonic()
        resp, body = request(u, "/blob.bin")
        elapsed = time.monotonic() - t0
    assert resp.status == 200 and len(body) == 256000
    assert elapsed >= 0.8 * (256000 - 16384) * 8 / 2e6  # never faster than the rate


def test_a_client_that_reconnects_keeps_its_link(folder):
    """A trace of nothing but an outage: the link's first burst, then no byte, however many
    connections the client opens (per connection, each would bring a fresh burst)."""
    with BackgroundServer(Server(folder, Schedule((0.0,), (0.0,)))) as u:
        host, port = urlparse(u).hostname, urlparse(u).port
        got = []
        for _ in range(3):
            with socket.create_connection((host, port), timeout=5) as s:
                s.sendall(b"GET /blob.bin HTTP/1.1\r\nHost: x\r\nRange: bytes=0-9999\r\n\r\n")
                data, t0 = b"", time.monotonic()
                s.settimeout(0.3)
                with contextlib.suppress(TimeoutError):
                    while time.monotonic() - t0 < 1.0:
                        chunk = s.recv(65536)
                        if not chunk:
                            break
                        data += chunk
            got.append(len(data.partition(b"\r\n\r\n")[2]))
    assert got[0] == 10000 and got[1] < 10000 and got[2] == 0 and sum(got) <= 16384


def test_latency_is_added(folder):
    with BackgroundServer(Server(folder, latency=0.3)) as u:
        t0 = time.monotonic()
        request(u, "/blob.bin", headers={"Range": "bytes=0-0"})
        assert time.monotonic() - t0 >= 0.3


def test_a_client_that_hangs_up_does_not_hurt_the_server(url):
    u = urlparse(url)
    with socket.create_connection((u.hostname, u.port), timeout=5) as s:
        s.sendall(b"GET /blob.bin HTTP/1.1\r\nHost: x\r\n\r\n")
        s.recv(100)  # take the headers' start, then vanish mid-body
    resp, body = request(url, "/blob.bin", headers={"Range": "bytes=0-3"})
    assert resp.status == 206 and body == bytes(range(4))


def test_serve_command(folder, tmp_path):
    import subprocess
    import sys

    trace = tmp_path / "trace.txt"
    trace.write_text("0 8Mbit\n5 2Mbit\n")
    proc = subprocess.Popen(
        [sys.executable, "-m", "geovideo.player.cli", "serve", str(folder), "--port", "0", "--trace", str(trace)],
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        line = proc.stderr.readline()
        assert "serving" in line and "trace" in line
        port = int(line.split("http://127.0.0.1:")[1].split("/")[0])
        resp, body = request(f"http://127.0.0.1:{port}", "/")
        assert resp.status == 200 and "a.gvs" in body.decode()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    bad = subprocess.run([sys.executable, "-m", "geovideo.player.cli", "serve", str(folder), "--rate", "fast"],
                         capture_output=True, text=True, timeout=30)  # fmt: skip
    assert bad.returncode == 2 and "not a rate" in bad.stderr


def test_idle_and_slow_header_clients_are_dropped(folder, monkeypatch):
    import geovideo.net.server as srv

    monkeypatch.setattr(srv, "KEEPALIVE_TIMEOUT", 1.0)
    with BackgroundServer(Server(folder)) as u:
        host, port = urlparse(u).hostname, urlparse(u).port
        for partial in (b"", b"GET /blob.bin HTTP/1.1\r\nHost: x\r\n"):  # idle; headers never finished
            with socket.create_connection((host, port), timeout=10) as s:
                s.sendall(partial)
                t0 = time.monotonic()
                assert s.recv(100) == b""  # closed by the server...
                assert time.monotonic() - t0 < 5  # ...soon after the timeout


def test_access_log_has_a_line_per_request(folder):
    lines = []
    with BackgroundServer(Server(folder, log=lines.append)) as url:
        resp, body = request(url, "/a.gvs", headers={"Range": "bytes=0-99"})
        assert resp.status == 206 and len(body) == 100
        request(url, "/missing.gvs")
    assert len(lines) == 2
    assert '"GET /a.gvs" 206 100 range=bytes=0-99' in lines[0] and '"GET /missing.gvs" 404' in lines[1]


def test_serve_with_workers_shares_the_port_and_stops_them_all(folder):
    import shutil
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "geovideo.player.cli", "serve", str(folder), "--port", "0", "--workers", "2"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    try:
        port = int(proc.stderr.readline().split("http://127.0.0.1:")[1].split("/")[0])
        for _ in range(8):  # new connections each: the kernel spreads them over the workers
            resp, body = request(f"http://127.0.0.1:{port}", "/a.gvs", headers={"Range": "bytes=0-9"})
            assert resp.status == 206 and len(body) == 10
    finally:
        proc.terminate()
        assert proc.wait(timeout=20) is not None
    if shutil.which("pgrep"):
        gone = subprocess.run(["pgrep", "-f", f"serve {folder} --port 0 --workers 2"], capture_output=True, text=True)
        assert gone.stdout.strip() == ""  # no worker outlives the parent
    bad = subprocess.run([sys.executable, "-m", "geovideo.player.cli", "serve", str(folder), "--workers", "0"],
                         capture_output=True, text=True, timeout=30)  # fmt: skip
    assert bad.returncode != 0 and "--workers" in bad.stderr


def test_a_file_removed_after_it_was_served_is_404(tmp_path):
    (tmp_path / "x.gvs").write_bytes(b"x" * 100)
    with BackgroundServer(Server(tmp_path)) as url:
        assert request(url, "/x.gvs")[0].status == 200
        (tmp_path / "x.gvs").unlink()  # the server still remembers where it was
        assert request(url, "/x.gvs")[0].status == 404


# The protocol: the server parses HTTP/1.1 itself (geovideo.net.server._Connection).


def exchange(url, data: bytes, timeout: float = 10) -> bytes:
    """Send ``data`` on a new connection and read until the server closes it."""
    u = urlparse(url)
    out = bytearray()
    with socket.create_connection((u.hostname, u.port), timeout=timeout) as s:
        s.sendall(data)
        while chunk := s.recv(65536):
            out += chunk
    return bytes(out)


def replies(data: bytes) -> list[tuple[int, dict, bytes]]:
    """The responses in ``data``, one after another: (status, headers by lower-case name, body)."""
    out = []
    while data:
        end = data.index(b"\r\n\r\n")
        lines = data[:end].decode("latin-1").split("\r\n")
        headers = {k.lower(): v.strip() for k, _, v in (line.partition(":") for line in lines[1:])}
        n = int(headers.get("content-length", 0))
        out.append((int(lines[0].split()[1]), headers, data[end + 4 : end + 4 + n]))
        data = data[end + 4 + n :]
    return out


def test_pipelined_requests_are_answered_in_order(url, folder):
    blob = (folder / "blob.bin").read_bytes()
    asks = [(7, 9), (0, 0), (255999, 255999)]
    data = b"".join(f"GET /blob.bin HTTP/1.1\r\nHost: x\r\nRange: bytes={a}-{b}\r\n\r\n".encode() for a, b in asks)
    got = replies(exchange(url, data + b"GET /blob.bin HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"))
    assert [(st, body) for st, _, body in got] == [(206, blob[a : b + 1]) for a, b in asks] + [(200, blob)]
    assert got[-1][1]["connection"] == "close" and "connection" not in got[0][1]


def test_http10_closes_unless_asked_to_keep_alive(url):
    (status, headers, body), = replies(exchange(url, b"GET /sub/inner.bin HTTP/1.0\r\n\r\n"))  # fmt: skip
    assert status == 200 and body == b"inner" and headers["connection"] == "close"
    u = urlparse(url)
    with socket.create_connection((u.hostname, u.port), timeout=10) as s:
        s.sendall(b"GET /sub/inner.bin HTTP/1.0\r\nConnection: keep-alive\r\n\r\n")
        time.sleep(0.3)
        first = s.recv(65536)
        s.sendall(b"GET /sub/inner.bin HTTP/1.0\r\n\r\n")  # the same connection still answers
        rest = b""
        while chunk := s.recv(65536):
            rest += chunk
    assert [r[2] for r in replies(first + rest)] == [b"inner", b"inner"]
    assert replies(first)[0][1]["connection"] == "keep-alive"


def test_a_half_closed_client_gets_its_answers(url):
    u = urlparse(url)
    with socket.create_connection((u.hostname, u.port), timeout=10) as s:
        s.sendall(b"GET /sub/inner.bin HTTP/1.1\r\nHost: x\r\n\r\n" * 2)
        s.shutdown(socket.SHUT_WR)
        data = b""
        while chunk := s.recv(65536):
            data += chunk
    assert [r[2] for r in replies(data)] == [b"inner", b"inner"]


@pytest.mark.parametrize(
    "head, status",
    [(b"GARBAGE\r\n\r\n", 400), (b"GET /blob.bin HTTP/2.0\r\nHost: x\r\n\r\n", 505),
     (b"GET /blob.bin HTTP/1.1\r\n\r\n", 400), (b"GET /blob.bin FTP/1.1\r\nHost: x\r\n\r\n", 400),
     (b"GET  /blob.bin HTTP/1.1\r\nHost: x\r\n\r\n", 400), (b"G\xc3\xa9T /blob.bin HTTP/1.1\r\nHost: x\r\n\r\n", 400),
     (b"GET /blob.bin HTTP/1.1\r\nHost: x\r\nContent-Length: 5\r\n\r\nhello", 400),
     (b"GET /blob.bin HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: chunked\r\n\r\n0\r\n\r\n", 400),
     (b"GET /blob.bin HTTP/1.1\r\nHost: x\r\n folded\r\n\r\n", 400),
     (b"GET /blob.bin HTTP/1.1\r\nHost: x\nX-Injected: 1\r\n\r\n", 400),
     (b"GET /blob.bin HTTP/1.1\r\nHost : x\r\n\r\n", 400),
     (b"GET /blob.bin HTTP/1.1\r\nHost: x\r\nX: " + b"a" * 20000, 431)],
)  # fmt: skip
def test_a_bad_request_gets_its_status_and_a_close(url, head, status):
    got = replies(exchange(url, head + b"GET /blob.bin HTTP/1.1\r\nHost: x\r\n\r\n"))
    assert [r[0] for r in got] == [status]  # and nothing after it: the connection closed
    assert got[0][1]["connection"] == "close"


def test_parse_request():
    from geovideo.net.server import BadRequest, parse_request

    r = parse_request(b"GET /a.gvs?x=1 HTTP/1.1\r\nHost: h\r\nRANGE: bytes=0-1\r\nX-A: 1\r\nx-a: 2")
    assert (r.method, r.target, r.version) == ("GET", "/a.gvs?x=1", "HTTP/1.1")
    assert r.headers == {"host": "h", "range": "bytes=0-1", "x-a": "1, 2"} and r.keep_alive
    assert not parse_request(b"GET / HTTP/1.1\r\nHost: h\r\nConnection: Keep-Alive, close").keep_alive
    assert not parse_request(b"GET / HTTP/1.0").keep_alive
    assert parse_request(b"GET / HTTP/1.0\r\nConnection: keep-alive").keep_alive
    assert parse_request(b"GET / HTTP/1.1\r\nHost: h\r\nContent-Length: 0").method == "GET"
    with pytest.raises(BadRequest, match="request line"):
        parse_request(b"GET /\r\nHost: h")


def test_random_bytes_never_hurt_the_server(url):
    import random

    rnd = random.Random(5)
    u = urlparse(url)
    pieces = [b"GET ", b"/blob.bin", b" HTTP/1.1", b"\r\n", b"Host: x", b"Range: bytes=", b"-", b"5", b":", b" ",
              b"\r\n\r\n", b"\x00", b"\xff", b"%2e", b"HEAD", b"Connection: close"]  # fmt: skip
    for _ in range(60):
        data = b"".join(rnd.choice(pieces) if rnd.random() < 0.8 else bytes([rnd.randrange(256)]) for _ in range(40))
        with socket.create_connection((u.hostname, u.port), timeout=10) as s:
            s.sendall(data)
            s.shutdown(socket.SHUT_WR)  # all it will send: the server answers what it can and closes
            while s.recv(65536):
                pass
    resp, body = request(url, "/blob.bin", headers={"Range": "bytes=0-3"})
    assert resp.status == 206 and body == bytes(range(4))


def test_a_body_longer_than_one_write_goes_out_in_parts(tmp_path):
    import geovideo.net.server as srv

    data = os.urandom(3 * srv.WHOLE + 5)
    (tmp_path / "big.bin").write_bytes(data)
    with BackgroundServer(Server(tmp_path)) as u:
        assert request(u, "/big.bin")[1] == data
        resp, body = request(u, "/big.bin", headers={"Range": f"bytes=10-{2 * srv.WHOLE + 20}"})
        assert resp.status == 206 and body == data[10 : 2 * srv.WHOLE + 21]
        resp, body = request(u, "/big.bin", "HEAD")
        assert resp.getheader("Content-Length") == str(len(data)) and body == b""


def test_a_client_that_reads_nothing_is_dropped(tmp_path, monkeypatch):
    import geovideo.net.server as srv

    monkeypatch.setattr(srv, "WRITE_TIMEOUT", 1.0)
    (tmp_path / "big.bin").write_bytes(bytes(32 << 20))
    server = BackgroundServer(Server(tmp_path))
    u = urlparse(server.__enter__())
    try:
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        s.connect((u.hostname, u.port))
        s.sendall(b"GET /big.bin HTTP/1.1\r\nHost: x\r\n\r\n")
        deadline = time.monotonic() + 10
        while server._listener.connections and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not server._listener.connections  # dropped, though the client is still there
        s.close()
    finally:
        server.__exit__(None, None, None)


def test_stopping_lets_a_reply_under_way_finish(folder):
    import threading

    server = BackgroundServer(Server(folder, Schedule.constant(4e6)))  # the blob takes about 0.5 s
    url = server.__enter__()
    got = {}
    t = threading.Thread(target=lambda: got.update(r=request(url, "/blob.bin")))
    t.start()
    time.sleep(0.2)
    server.__exit__(None, None, None)
    t.join(timeout=10)
    assert got["r"][0].status == 200 and len(got["r"][1]) == 256000
