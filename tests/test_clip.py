"""The whole codec on a clip: GOFs, rates, embedded decoding, both transforms."""

import numpy as np
import pytest

from geovideo.codec import ClipDecoder, container, encode_clip
from geovideo.codec.clip import prefix_for_bpv
from geovideo.codec.container import bits_per_vertex
from geovideo.codec.encode import _extent
from geovideo.codec.mesh import synthetic
from geovideo.codec.transform import NumpyTransform


def _decode_all(data, transform, bpv=None):
    header, gofs = container.parse(data, len(data))
    n = container.header_length(data)
    cuts = [g.length for g in gofs] if bpv is None else prefix_for_bpv(header, gofs, bpv, n)
    dec = ClipDecoder(header, transform)
    frames = [dec.decode_gof(k, data[g.offset : g.offset + c])[0] for k, (g, c) in enumerate(zip(gofs, cuts))]
    return np.concatenate(frames), n + sum(cuts), header


def _rms(a, b):
    return float(np.sqrt(np.mean((a.astype(np.float64) - b) ** 2)))


@pytest.mark.parametrize("frames, gof", [(35, 16), (16, 16), (5, 1), (20, 64), (9, 4)])
def test_full_stream_is_near_lossless_for_any_gof_split(frames, gof):
    clip = synthetic.wobbling_sphere(frames, 24)
    data = encode_clip(clip, gof_size=gof, transform=NumpyTransform())
    rec, _, header = _decode_all(data, NumpyTransform())
    assert rec.shape == clip.shape
    assert header.gof_count == -(-frames // gof)
    assert _rms(rec, clip) < 1e-5 * header.diagonal


def test_error_falls_with_the_rate_and_matches_the_index():
    clip = synthetic.wobbling_sphere(32, 32)
    data = encode_clip(clip, vertices=500, transform=NumpyTransform())
    header, gofs = container.parse(data, len(data))
    errors = []
    for bpv in (0.5, 1, 2, 4, 8, 16):
        rec, used, _ = _decode_all(data, NumpyTransform(), bpv)
        assert bits_per_vertex(used, 500, 32) <= bpv + 1e-9
        errors.append(_rms(rec, clip))
    assert errors == sorted(errors, reverse=True) and errors[-1] < errors[0] / 10
    # The index's breakpoints predict the error the decoder gets at those bytes (within 25%:
    # they are counted on the coefficients, and the transform preserves energy on average,
    # not coefficient by coefficient; at the first planes a few boundary coefficients rule).
    dec = ClipDecoder(header, NumpyTransform())
    g = gofs[0]
    for nbytes, mse in g.breakpoints[4::3]:
        rec, _ = dec.decode_gof(0, data[g.offset : g.offset + nbytes])
        measured = np.mean((rec.astype(np.float64) - clip[:16]) ** 2)
        assert measured == pytest.approx(mse, rel=0.25)


def test_max_bpv_caps_the_file():
    clip = synthetic.wobbling_sphere(20, 32)
    for cap in (1.0, 2.0):  # the header holds 544 bytes of KLT bases here: 0.5 bpv (1250 bytes) is mostly index
        data = encode_clip(clip, vertices=1000, max_bpv=cap, transform=NumpyTransform())
        assert cap * 0.8 <= bits_per_vertex(len(data), 1000, 20) <= cap
    with pytest.raises(ValueError, match="does not even pay"):
        encode_clip(clip, vertices=300, max_bpv=0.001, transform=NumpyTransform())


def test_bad_clips_are_refused():
    with pytest.raises(ValueError, match=r"\(T, H, W, 3\)"):
        encode_clip(np.zeros((4, 8, 8), np.float32))
    bad = synthetic.wobbling_sphere(4, 8)
    bad[1, 2, 3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        encode_clip(bad)
    bad[1, 2, 3, 0] = -np.inf
    with pytest.raises(ValueError, match="infinite"):
        encode_clip(bad)
    bad[1, 2, 3, 0] = 3e30  # finite in float32, but no step could span it
    with pytest.raises(ValueError, match=r"coordinates reach 3e\+30: a clip's must lie within"):
        encode_clip(bad)
    with pytest.raises(container.FormatError, match="GOF size"):
        encode_clip(synthetic.wobbling_sphere(4, 8), gof_size=65)


def test_extent_is_the_per_coordinate_min_and_max():
    rng = np.random.default_rng(4)
    frames = rng.normal(size=(5, 6, 7, 3)).astype(np.float32)
    for x in (frames, frames[:, ::2, 1:]):  # also a strided view
        least, most = _extent(x)
        np.testing.assert_array_equal(least, x.min(axis=(0, 1, 2)))
        np.testing.assert_array_equal(most, x.max(axis=(0, 1, 2)))


def test_constant_clip():
    clip = np.ones((4, 8, 8, 3), np.float32)
    rec, _, _ = _decode_all(encode_clip(clip, transform=NumpyTransform()), NumpyTransform())
    np.testing.assert_allclose(rec, clip)


def test_opencl_and_numpy_decode_alike(cl_transform):
    clip = synthetic.wobbling_sphere(20, 40)
    data = encode_clip(clip, transform=cl_transform)
    a, _, header = _decode_all(data, cl_transform, bpv=4)
    b, _, _ = _decode_all(data, NumpyTransform(), bpv=4)
    np.testing.assert_allclose(a, b, atol=1e-5 * header.diagonal)
    # Encoding with either transform gives streams of the same quality (bytes may differ
    # where float rounding moves a coefficient across a quantization step).
    ref, _, _ = _decode_all(encode_clip(clip, transform=NumpyTransform()), NumpyTransform(), bpv=4)
    assert _rms(a, clip) == pytest.approx(_rms(ref, clip), rel=0.05)


def test_full_stream_codes_at_least_16_planes_below_the_largest_coefficient():
    clip = synthetic.wobbling_sphere(16, 32)
    data = encode_clip(clip, transform=NumpyTransform())
    header, gofs = container.parse(data, len(data))
    dec = ClipDecoder(header, NumpyTransform())
    _, info = dec.decode_gof(0, data[gofs[0].offset : gofs[0].offset + gofs[0].length])
    assert info.planes >= 17 and info.planes_complete == info.planes


def test_a_singular_klt_basis_decodes_without_error(cl_transform):
    """The decoder never inverts a file's basis: all zeros decodes (to the centre), on both
    transforms, instead of raising a linear-algebra error."""
    import struct
    import zlib

    clip = synthetic.wobbling_sphere(12, 16)
    data = bytearray(encode_clip(clip, gof_size=8, transform=NumpyTransform()))
    header, gofs = container.parse(bytes(data), len(data))
    n = container.header_length(bytes(data))
    basis = len(header.temporal_basis)
    data[n - 4 - basis : n - 4] = bytes(basis)
    struct.pack_into("<I", data, n - 4, zlib.crc32(bytes(data[: n - 4])))
    header, gofs = container.parse(bytes(data), len(data))
    for transform in (NumpyTransform(), cl_transform):
        dec = ClipDecoder(header, transform)
        for k, g in enumerate(gofs):
            frames, _ = dec.decode_gof(k, bytes(data[g.offset : g.offset + g.length]))
            np.testing.assert_allclose(frames, np.broadcast_to(header.center, frames.shape), atol=1e-6)


def test_default_spatial_levels_keep_a_4x4_coarsest_band():
    from geovideo.codec.clip import default_spatial_levels

    assert [default_spatial_levels(n, n) for n in (512, 256, 128, 64, 32, 8, 4)] == [6, 6, 5, 4, 3, 1, 0]
    assert default_spatial_levels(512, 100) == 5  # 100 -> 50 -> 25 -> 13 -> 7 -> 4
