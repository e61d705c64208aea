"""The .gvs container: round trip, and every malformed file rejected with FormatError."""

import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geovideo.codec import FormatError, GvsFile, container, encode_clip
from geovideo.codec.container import HEADER, ClipHeader
from geovideo.codec.mesh import synthetic
from geovideo.codec.transform import NumpyTransform


@pytest.fixture(scope="module")
def stream():
    """A real, small .gvs file: 20 frames of 16x16 in GOFs of 8 (the last has 4)."""
    return encode_clip(synthetic.wobbling_sphere(20, 16), vertices=100, gof_size=8, transform=NumpyTransform())


def test_round_trip(stream, tmp_path):
    header, gofs = container.parse(stream, len(stream))
    assert (header.frames, header.vertices, header.height, header.gof_size, header.gof_count) == (20, 100, 16, 8, 3)
    assert [g.frames for g in gofs] == [8, 8, 4]
    assert header.temporal_filter == "klt" and len(header.temporal_basis) == 2 * (8 * 8 + 4 * 4)
    assert gofs[0].offset == container.header_length(stream)
    assert gofs[-1].offset + gofs[-1].length == len(stream)
    for g in gofs:
        assert g.breakpoints and g.breakpoints[-1][0] == g.length
        errors = [e for _, e in g.breakpoints]
        assert errors == sorted(errors, reverse=True)
    path = tmp_path / "clip.gvs"
    path.write_bytes(stream)
    f = GvsFile(path)
    assert f.header == header and f.gofs == gofs
    assert f.payload(1) == stream[gofs[1].offset : gofs[1].offset + gofs[1].length]
    assert f.payload(1, 10) == f.payload(1)[:10]
    assert f.payload(1, -5) == b""


def _with_crc(data: bytes) -> bytes:
    """Recompute the CRC so that a mutation reaches the check behind it."""
    n = struct.unpack_from("<I", data, HEADER.size - 4)[0]
    body = data[: n - 4]
    return body + struct.pack("<I", zlib.crc32(body)) + data[n:]


def _set(fmt: str, offset: int, value, crc: bool = True):
    def mutate(data: bytes) -> bytes:
        b = bytearray(data)
        struct.pack_into(fmt, b, offset, value)
        return _with_crc(bytes(b)) if crc else bytes(b)

    return mutate


def _gof_field(fmt: str, field_offset: int, value, gof: int = 0):
    def mutate(data: bytes) -> bytes:
        header, gofs = container.parse(data)
        pos = HEADER.size + sum(container.GOF_ENTRY.size + 8 * len(g.breakpoints) for g in gofs[:gof])
        b = bytearray(data)
        struct.pack_into(fmt, b, pos + field_offset, value)
        return _with_crc(bytes(b))

    return mutate


def _nan_basis(data: bytes) -> bytes:
    """A NaN in the KLT basis, the index's last bytes before its CRC."""
    n = struct.unpack_from("<I", data, HEADER.size - 4)[0]
    b = bytearray(data)
    struct.pack_into("<H", b, n - 6, 0x7E00)  # float16 NaN
    return _with_crc(bytes(b))


# Each corrupt input that must be rejected, with the reason the reader must give.
CORRUPT = [
    ("empty file", lambda d: b"", "too short"),
    ("truncated header", lambda d: d[:40], "too short"),
    ("truncated index", lambda d: d[: HEADER.size + 5], "too short"),
    ("bad magic", lambda d: b"GIF89a!!" + d[8:], "bad magic"),
    ("future version", lambda d: d[:8] + bytes([container.VERSION + 1, 0]) + d[10:], "unsupported version"),
    ("wrong header size", lambda d: d[:10] + b"\x10\x00" + d[12:], "header size"),
    (
        "flipped index bit",
        lambda d: d[: HEADER.size + 3] + bytes([d[HEADER.size + 3] ^ 4]) + d[HEADER.size + 4 :],
        "CRC",
    ),
    ("zero frames", _set("<I", 12, 0), "frames 0"),
    ("absurd frame count", _set("<I", 12, 2**31), "frames"),
    ("zero grid", _set("<H", 20, 0), "grid"),
    ("grid too large", _set("<H", 22, 60000), "grid"),
    ("GOF size 0", _set("<B", 24, 0), "GOF size"),
    ("GOF size 65", _set("<B", 24, 65), "GOF size"),
    ("too many levels", _set("<B", 25, 40), "levels"),
    ("reserved flag bit", _set("<B", 27, 64 | 4), "flags"),
    ("reserved transform along time", _set("<B", 27, 6), "flags"),
    ("Haar flags on a KLT file", _set("<B", 27, 0), "stray bytes"),
    ("NaN in the KLT basis", _nan_basis, "basis is not finite"),
    ("side-information flag without a block", _set("<B", 27, 1), "side"),
    ("GOF count mismatch", _set("<I", 28, 2), "GOF count"),
    ("absurd GOF count", _set("<I", 28, 2**30), "GOF count"),
    ("NaN step", _set("<d", 32, float("nan")), "quantization step"),
    ("negative step", _set("<d", 32, -1.0), "quantization step"),
    ("huge step", _set("<d", 32, 1e300), "quantization step"),
    ("infinite bbox", _set("<f", 40, float("inf")), "bounding box"),
    ("inverted bbox", _set("<f", 40, 1e9), "min exceeds max"),
    ("zero frame rate", _set("<f", 64, 0.0), "frame rate"),
    ("vertex count past the limit", _set("<I", 16, 2**32 - 1), "vertex count"),
    ("index length too small", _set("<I", 68, 10, crc=False), "index length"),
    ("index length absurd", _set("<I", 68, 2**31, crc=False), "index length"),
    ("GOF offset off", _gof_field("<Q", 0, 12345), "starts at"),
    ("GOF frames wrong", _gof_field("<H", 12, 3), "frames, expected"),
    ("too many breakpoints", _gof_field("<B", 14, 200), "breakpoints"),
    ("breakpoint past GOF", _gof_field("<I", 15, 2**31), "outside"),
    ("NaN breakpoint error", _gof_field("<f", 19, float("nan")), "NaN"),
]


@pytest.mark.parametrize("mutate, reason", [(m, r) for _, m, r in CORRUPT], ids=[n for n, _, _ in CORRUPT])
def test_corrupt_file_is_rejected(stream, tmp_path, mutate, reason):
    data = mutate(stream)
    path = tmp_path / "bad.gvs"
    path.write_bytes(data)
    with pytest.raises(FormatError, match=reason):
        GvsFile(path)


def test_a_file_cut_short_holds_prefixes_and_a_stream_cut_short_is_refused(stream, tmp_path):
    with pytest.raises(FormatError, match="past the end"):
        container.parse(stream[:-1], len(stream) - 1)  # a server's file whose GOFs outrun it
    path = tmp_path / "cut.gvs"
    path.write_bytes(stream[:-1])
    f = GvsFile(path)
    assert f.held[-1] == f.gofs[-1].length - 1 and not f.complete and "cut short" in f.missing()
    assert f.payload(len(f.gofs) - 1) == stream[f.gofs[-1].offset : -1]
    path.write_bytes(stream)
    assert GvsFile(path).complete and GvsFile(path).missing() == ""


def test_the_transform_along_time_is_two_flag_bits_and_haar_without_them():
    """Files written before 9/7 or the KLT along time have the bits clear and still decode as
    Haar; only the KLT stores a basis (float16, one per GOF length)."""
    clip = synthetic.wobbling_sphere(8, 16)
    for f, code in container.TEMPORAL_CODES.items():
        data = encode_clip(clip, gof_size=8, temporal_filter=f, transform=NumpyTransform())
        header, _ = container.parse(data, len(data))
        assert header.temporal_filter == f and (data[27] & container.TEMPORAL_MASK) >> 1 == code
        assert len(header.temporal_basis) == (2 * 64 if f == "klt" else 0)


def test_header_length_needs_only_the_fixed_header(stream):
    assert container.header_length(stream[: HEADER.size - 1]) is None
    n = container.header_length(stream[: HEADER.size])
    header, gofs = container.parse(stream[:n])
    assert len(gofs) == header.gof_count


def test_writer_refuses_what_the_reader_would(stream):
    h = ClipHeader(10, 0, 8, 8, 4, 4, 4, 1.0, (0, 0, 0), (1, 1, 1))
    with pytest.raises(FormatError, match="one payload"):
        container.pack(h, [b""], [[]])
    with pytest.raises(FormatError, match="grid"):
        container.pack(ClipHeader(1, 0, 5000, 8, 4, 4, 4, 1.0, (0, 0, 0), (1, 1, 1)), [b""], [[]])


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_random_mutations_raise_format_error_or_parse(stream, data):
    """Any mutation of a real file: FormatError, or a file whose payloads decode (wrongly)."""
    from geovideo.codec.clip import ClipDecoder

    b = bytearray(stream)
    for _ in range(data.draw(st.integers(1, 6))):
        kind = data.draw(st.sampled_from(["flip", "byte", "cut", "crc"]))
        if kind == "flip" and b:
            i = data.draw(st.integers(0, len(b) - 1))
            b[i] ^= 1 << data.draw(st.integers(0, 7))
        elif kind == "byte" and b:
            b[data.draw(st.integers(0, len(b) - 1))] = data.draw(st.integers(0, 255))
        elif kind == "cut":
            del b[data.draw(st.integers(0, len(b))) :]
        elif kind == "crc" and len(b) >= HEADER.size:
            try:
                b = bytearray(_with_crc(bytes(b)))
            except struct.error:
                pass
    try:
        header, gofs = container.parse(bytes(b), len(b))
    except FormatError:
        return
    dec = ClipDecoder(header, NumpyTransform())
    for k, g in enumerate(gofs[:2]):
        try:
            frames, _ = dec.decode_gof(k, bytes(b[g.offset : g.offset + g.length]))
        except FormatError:
            continue
        assert frames.shape == (g.frames, header.height, header.width, 3)
        assert np.all(np.isfinite(frames))


def test_the_connectivity_block_can_be_left_out_and_checked_later(source_clip, stream):
    data = source_clip
    length = container.header_length(data)
    at, n, needed = container.connectivity_span(data[:length])
    assert needed == 0 and n > 0 and at + n < length
    for cut in range(container.HEADER.size, at):  # too short to tell: it says how much more it needs
        got = container.connectivity_span(data[:cut])
        assert got == (at, n, 0) or got[2] > cut
    assert container.connectivity_span(stream[:200]) == (0, 0, 0)  # no block
    full, gofs = container.parse(data[:length])
    without = data[:at] + bytes(n) + data[at + n : length]
    h, g = container.parse(without, without_connectivity=True)
    assert h.connectivity == b"" and h.heads == full.heads and h.refine_step == full.refine_step and g == gofs
    assert h.side == full.side and h.temporal_basis == full.temporal_basis
    with pytest.raises(FormatError, match="CRC"):  # the zeros are not the block: a whole parse says so
        container.parse(without)
