"""The peers rd.py measures ours against, each at its own rate knob: per-frame Draco, x265 on
the geometry video's three planes, JPEG 2000 per image, zstd of quantized deltas (pip
install '.[bench]')."""

from __future__ import annotations

import io
import time

import numpy as np
from scoring import Scorer, point

DRACO_BITS = (8, 9, 10, 11, 12, 13, 14)
X265_CRF = (0, 6, 12, 18, 24, 30)
J2K_DB = (40, 50, 60, 70, 80, 90)
ZSTD_BITS = (12, 16)
RANGE_BYTES = 24  # the clip's per-axis range (2 x 3 float32) a quantizing method sends


def draco(seq, sc: Scorer) -> list[dict]:
    import DracoPy

    out = []
    faces = seq.faces.astype(np.uint32)
    for bits in DRACO_BITS:
        t0 = time.perf_counter()
        blobs = [DracoPy.encode(seq.vertices[t].astype(np.float32), faces, quantization_bits=bits,
                                compression_level=10) for t in range(seq.frames)]  # fmt: skip
        enc_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        decoded = {t: DracoPy.decode(blobs[t]) for t in range(seq.frames)}
        dec_s = time.perf_counter() - t0
        err = sc.mesh({t: (d.points, np.asarray(d.faces).reshape(-1, 3)) for t, d in decoded.items()})
        out.append(point("draco", bits, sum(map(len, blobs)), seq.vertices.shape[1], seq.frames, err, enc_s, dec_s))
    return out


def quantize(frames: np.ndarray, bits: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each coordinate to ``bits`` bits over the clip's own range: (codes uint16, lo, step)."""
    lo = frames.reshape(-1, 3).min(0).astype(np.float64)
    step = np.maximum(frames.reshape(-1, 3).max(0) - lo, 1e-12) / (2**bits - 1)
    return np.round((frames - lo) / step).astype(np.uint16), lo, step


def x265(seq, gv, sc: Scorer, preset: str, keyint: int = 0) -> list[dict]:
    """``keyint`` > 0: a closed GOP of that many frames (an intra frame every ``keyint``, no
    reference across), the random access of our ``keyint``-frame GOFs; 0: x265's default
    (one intra frame at the start of these 48 frames, open GOPs)."""
    import av

    codes, lo, step = quantize(gv.frames, 12)
    N = gv.size
    out = []
    for crf in X265_CRF:
        t0 = time.perf_counter()
        buf = io.BytesIO()
        with av.open(buf, "w", format="hevc") as c:
            s = c.add_stream("libx265", rate=30)
            s.width = s.height = N
            s.pix_fmt = "gbrp12le"
            gop = f"keyint={keyint}:min-keyint={keyint}:open-gop=0:scenecut=0:" if keyint else ""
            s.options = {"preset": preset, "crf": str(crf), "x265-params": gop + "log-level=error"}
            for t in range(seq.frames):
                for p in s.encode(av.VideoFrame.from_ndarray(codes[t], format="gbrp12le")):
                    c.mux(p)
            for p in s.encode(None):
                c.mux(p)
        data = buf.getvalue()
        enc_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        with av.open(io.BytesIO(data), format="hevc") as d:
            dec = [fr.to_ndarray(format="gbrp12le") for fr in d.decode(video=0)]
        dec_s = time.perf_counter() - t0
        if len(dec) != seq.frames:
            raise RuntimeError(f"x265 crf {crf}: {len(dec)} frames decoded of {seq.frames}")
        err = sc.grid({t: lo + dec[t] * step for t in sc.which}, gv.origin)
        out.append(point("x265", crf, len(data) + RANGE_BYTES, seq.vertices.shape[1], seq.frames, err, enc_s, dec_s))
    return out


def jpeg2000(seq, gv, sc: Scorer) -> list[dict]:
    import imagecodecs

    codes, lo, step = quantize(gv.frames, 12)
    out = []
    for db in J2K_DB:
        t0 = time.perf_counter()
        blobs = [imagecodecs.jpeg2k_encode(codes[t], level=db, bitspersample=12, reversible=False, mct=False)
                 for t in range(seq.frames)]  # fmt: skip
        enc_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        dec = {t: imagecodecs.jpeg2k_decode(blobs[t]) for t in range(seq.frames)}
        dec_s = time.perf_counter() - t0
        err = sc.grid({t: lo + dec[t] * step for t in sc.which}, gv.origin)
        nbytes = sum(map(len, blobs)) + RANGE_BYTES
        out.append(point("jpeg2000", db, nbytes, seq.vertices.shape[1], seq.frames, err, enc_s, dec_s))
    return out


def zstd_deltas(seq, sc: Scorer) -> list[dict]:
    import zstandard

    out = []
    faces_bytes = len(zstandard.ZstdCompressor(level=19).compress(seq.faces.astype(np.int32).tobytes()))
    for bits in ZSTD_BITS:
        t0 = time.perf_counter()
        codes, lo, step = quantize(seq.vertices, bits)
        deltas = np.diff(codes.astype(np.int32), axis=0, prepend=0)  # frame 0 intra, then differences
        data = zstandard.ZstdCompressor(level=19).compress(deltas.astype(np.int32).tobytes())
        enc_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        back = np.cumsum(np.frombuffer(zstandard.ZstdDecompressor().decompress(data), np.int32).reshape(codes.shape),
                         axis=0)  # fmt: skip
        dec_s = time.perf_counter() - t0
        err = sc.mesh({t: (lo + back[t] * step, seq.faces) for t in sc.which})
        nbytes = len(data) + faces_bytes + RANGE_BYTES
        out.append(point("zstd", bits, nbytes, seq.vertices.shape[1], seq.frames, err, enc_s, dec_s))
    return out
