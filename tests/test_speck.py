"""3D-SPECK: the C core against its pure-Python twin, and the embedded-stream properties."""

import hashlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from geovideo.codec import FormatError, speck
from geovideo.codec.speck import reference as ref


def smooth_block(shape, seed=0, planes=12):
    """Coefficients shaped like a wavelet transform's: large at low indices, small elsewhere."""
    rng = np.random.default_rng(seed)
    _, T, H, W = shape
    t, y, x = np.meshgrid(np.arange(T), np.arange(H), np.arange(W), indexing="ij")
    envelope = 2.0**planes / (1 + t + y + x) ** 2
    return (rng.standard_normal(shape) * envelope).astype(np.float32)


@st.composite
def blocks(draw):
    T, H, W = draw(st.integers(1, 4)), draw(st.integers(1, 16)), draw(st.integers(1, 16))
    seed = draw(st.integers(0, 2**32 - 1))
    planes = draw(st.integers(0, 14))
    return smooth_block((3, T, H, W), seed, planes)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(c=blocks(), raw=st.booleans())
def test_c_core_and_python_reference_write_the_same_bytes(c, raw):
    data, points = speck.encode(c, raw=raw)
    want, want_points = ref.encode(c, 8 * c.size + 64, raw=raw)
    assert data == want
    assert [p.bytes for p in points] == [b for b, _, _ in want_points]
    np.testing.assert_allclose([p.sqerr for p in points], [e for _, e, _ in want_points], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose([p.block_sqerr for p in points], [b for _, _, b in want_points], rtol=1e-6, atol=1e-9)
    got, info = speck.decode(data, *c.shape[1:], raw=raw)
    expect, used, planes, complete = ref.decode(data, *c.shape[1:], raw=raw)
    np.testing.assert_allclose(got, expect, rtol=1e-6)
    assert (info.bytes_used, info.planes, info.planes_complete) == (used, planes, complete)


@pytest.mark.parametrize("raw", [False, True])
def test_every_prefix_decodes_like_the_reference(raw):
    c = smooth_block((3, 2, 9, 7), seed=5, planes=10)
    data, _ = speck.encode(c, raw=raw)
    for cut in range(len(data) + 1):
        got, info = speck.decode(data[:cut], 2, 9, 7, raw=raw)
        expect, used, _, complete = ref.decode(data[:cut], 2, 9, 7, raw=raw)
        np.testing.assert_allclose(got, expect, rtol=1e-6, err_msg=f"cut {cut}")
        assert (info.bytes_used, info.planes_complete) == (used, complete)


def test_full_stream_is_lossless_to_the_quantization_step():
    c = smooth_block((3, 4, 16, 16), seed=1, planes=18)
    data, points = speck.encode(c)
    got, info = speck.decode(data, 4, 16, 16)
    assert info.planes >= 17 and info.planes_complete == info.planes  # >= 16 planes below the top
    mag = np.floor(np.abs(c))
    nonzero = mag > 0
    np.testing.assert_allclose(np.abs(got[nonzero]), mag[nonzero] + 0.5 + speck.BIAS)
    assert np.all(got[~nonzero] == 0)
    assert np.all(np.sign(got[nonzero]) == np.sign(c[nonzero]))
    # The encoder's last breakpoint is the whole stream and its error is what decoding leaves.
    assert points[-1].bytes == len(data)
    assert points[-1].sqerr == pytest.approx(float(np.sum((got.astype(np.float64) - c) ** 2)), rel=1e-6)


@pytest.mark.parametrize("raw", [False, True])
def test_error_never_grows_with_the_prefix(raw):
    c = smooth_block((3, 8, 32, 32), seed=2, planes=16)
    data, points = speck.encode(c, raw=raw)
    cuts = sorted({int(len(data) * f) for f in np.geomspace(1e-3, 1, 60)} | {0, 1, 2, 5, 6, len(data)})
    errors = []
    for cut in cuts:
        got, _ = speck.decode(data[:cut], 8, 32, 32, raw=raw)
        errors.append(float(np.sum((got.astype(np.float64) - c) ** 2)))
    assert errors[0] == pytest.approx(float(np.sum(c.astype(np.float64) ** 2)))
    for (a, ea), (b, eb) in zip(zip(cuts, errors), zip(cuts[1:], errors[1:])):
        assert eb <= ea * (1 + 1e-3), f"error grew from {ea} at {a} bytes to {eb} at {b}"
    # Breakpoints: a breakpoint's prefix completes its bit-plane (and may decode a few of the
    # next plane's decisions too), so it leaves at most the error the encoder recorded.
    for k, p in enumerate(points):
        got, info = speck.decode(data[: p.bytes], 8, 32, 32, raw=raw)
        assert info.planes_complete >= k + 1
        assert float(np.sum((got.astype(np.float64) - c) ** 2)) <= p.sqerr * (1 + 1e-6) + 1e-6


def test_arithmetic_coding_beats_raw_bits():
    """On a geometry video's coefficients, at every bit-plane end below 1 bit per coefficient."""
    from geovideo.codec.mesh import synthetic
    from geovideo.codec.transform import dwt

    gof = np.moveaxis(synthetic.wobbling_sphere(16, 64), 3, 0).copy()
    plan = dwt.Plan.for_shape(16, 64, 64)
    c = dwt.forward(gof - gof.mean(axis=(1, 2, 3), keepdims=True), plan)
    c /= 2.0 ** (np.floor(np.log2(np.abs(c).max())) - 19)
    coded, pc = speck.encode(c)
    raw, pr = speck.encode(c, raw=True)
    # Same decisions, so the same error at each bit-plane's end.
    np.testing.assert_allclose([p.sqerr for p in pc], [p.sqerr for p in pr])
    ratios = [a.bytes / b.bytes for a, b in zip(pc, pr) if 1000 < 8 * b.bytes < c.size]
    assert ratios and max(ratios) < 0.92, ratios


@pytest.mark.parametrize("limit", [0, 1, 2, 3, 7, 100, 1000])
def test_max_bytes_cuts_a_prefix_of_the_full_stream(limit):
    c = smooth_block((3, 4, 16, 16), seed=4, planes=14)
    full, _ = speck.encode(c)
    cut, points = speck.encode(c, max_bytes=limit)
    assert cut == full[:limit]
    assert all(p.bytes <= len(cut) for p in points)


def test_zero_block_and_single_coefficient():
    data, points = speck.encode(np.zeros((3, 2, 3, 4), np.float32))
    assert data[0] == 0
    got, info = speck.decode(data, 2, 3, 4)
    assert not got.any() and info.planes == 0
    one = np.array([5.7, -1.2, 0.4], np.float32).reshape(3, 1, 1, 1)
    got, _ = speck.decode(speck.encode(one)[0], 1, 1, 1)
    np.testing.assert_allclose(got.ravel(), [5.4375, -1.4375, 0.0])


def test_bad_arguments_and_streams():
    with pytest.raises(ValueError, match="NaN"):
        speck.encode(np.full((3, 1, 2, 2), np.nan, np.float32))
    with pytest.raises(ValueError, match="31 bit-planes"):
        speck.encode(np.full((3, 1, 2, 2), 2.0**32, np.float32))
    with pytest.raises(ValueError, match=r"\(3, T, H, W\)"):
        speck.encode(np.zeros((2, 1, 2, 2), np.float32))
    with pytest.raises(FormatError, match="31 bit-planes"):
        speck.decode(bytes([32, 1, 2, 3]), 1, 2, 2)
    with pytest.raises(ValueError, match="out must be"):
        speck.decode(b"", 1, 2, 2, out=np.zeros((3, 1, 2, 3), np.float32))
    from geovideo.codec.speck import _speck

    with pytest.raises(ValueError, match="must be 48 bytes"):
        _speck.decode(b"", 1, 2, 2, bytearray(47))
    with pytest.raises(ValueError, match="shape out of range"):
        _speck.decode(b"", 0, 2, 2, bytearray(0))
    with pytest.raises(ValueError, match="shape out of range"):
        _speck.decode(b"", 65536, 65535, 65535, bytearray(0))


@settings(max_examples=60, deadline=None)
@given(data=st.binary(max_size=400), raw=st.booleans())
def test_random_bytes_decode_without_crashing(data, raw):
    if data and data[0] > 31:
        with pytest.raises(FormatError):
            speck.decode(data, 3, 5, 6, raw=raw)
        return
    got, info = speck.decode(data, 3, 5, 6, raw=raw)
    assert np.all(np.isfinite(got)) and info.bytes_used <= len(data)


@settings(max_examples=60, deadline=None)
@given(flips=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 7)), min_size=1, max_size=8))
def test_flipped_bits_give_a_wrong_picture_not_a_crash(flips):
    c = smooth_block((3, 4, 16, 16), seed=6, planes=12)
    data = bytearray(speck.encode(c)[0])
    for pos, bit in flips:
        data[1 + pos % (len(data) - 1)] ^= 1 << bit
    got, _ = speck.decode(bytes(data), 4, 16, 16)
    assert np.all(np.isfinite(got))


def golden_block():
    """A block from integer arithmetic alone (no RNG, whose streams may change with numpy)."""
    i = np.arange(3 * 4 * 16 * 16, dtype=np.int64)
    t, y, x = (i // 256) % 4, (i // 16) % 16, i % 16
    noise = (i * 2654435761) % 65536 - 32768
    return (noise / (1 + t + y + x) ** 2).astype(np.float32).reshape(3, 4, 16, 16)


def test_golden_stream():
    """Pins the bitstream: a change here is a format change (bump FORMAT.md's version)."""
    c = golden_block()
    data, _ = speck.encode(c)
    assert hashlib.sha256(data).hexdigest()[:16] == GOLDEN_SHA
    got, _ = speck.decode(data, 4, 16, 16)
    assert hashlib.sha256(got.tobytes()).hexdigest()[:16] == GOLDEN_DECODED


GOLDEN_SHA = "499db1cc28ed4d86"
GOLDEN_DECODED = "ba3c151418740cd8"


def test_scratch_reuse_gives_the_same_decode():
    c = smooth_block((3, 4, 16, 16), seed=8, planes=12)
    data, _ = speck.encode(c)
    scratch = speck.scratch_for(4, 16, 16)
    plain, _ = speck.decode(data[: len(data) // 2], 4, 16, 16)
    for _ in range(2):  # a dirty scratch from the previous call is cleared by the decoder
        again, _ = speck.decode(data[: len(data) // 2], 4, 16, 16, scratch=scratch)
        np.testing.assert_array_equal(again, plain)
    small, _ = speck.decode(data[: len(data) // 2], 4, 16, 16, scratch=bytearray(10))  # too small: ignored
    np.testing.assert_array_equal(small, plain)
    with pytest.raises(BufferError):
        speck.decode(data, 4, 16, 16, scratch=b"read-only bytes")
