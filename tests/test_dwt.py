import dataclasses
import itertools
import warnings

import numpy as np
import pytest

from geovideo.codec.transform import NumpyTransform, dwt

SIZES = [1, 2, 3, 7, 8, 9, 15, 16, 17, 31, 32, 33]


@pytest.mark.parametrize("n", SIZES)
def test_1d_lifting_and_haar_reconstruct(n, rng):
    x = rng.standard_normal((3, n))
    levels = dwt.max_levels(n)
    y = dwt._multilevel(x, -1, levels, dwt.cdf97_forward_1d)
    np.testing.assert_allclose(dwt._multilevel_inverse(y, -1, levels, dwt.cdf97_inverse_1d), x, atol=1e-12)
    h = dwt._multilevel(x, -1, levels, dwt.haar_forward_1d)
    np.testing.assert_allclose(np.sum(h**2), np.sum(x**2))  # orthonormal
    np.testing.assert_allclose(dwt._multilevel_inverse(h, -1, levels, dwt.haar_inverse_1d), x, atol=1e-12)


def test_cdf97_is_symmetric_extension():
    """With whole-sample symmetric extension a constant stays constant past both ends, so its
    high band is exactly zero for any length (a wrong mirror would leak at the boundaries)."""
    for n in (5, 8, 13):
        y = dwt.cdf97_forward_1d(np.full(n, 2.5))
        np.testing.assert_allclose(y[(n + 1) // 2 :], 0, atol=1e-12)


def test_levels_follow_the_sizes():
    assert dwt.Plan.for_shape(16, 512, 512) == dwt.Plan(16, 512, 512, 4, 4)
    assert dwt.Plan.for_shape(1, 512, 512).temporal_levels == 0
    assert dwt.Plan.for_shape(3, 5, 512).spatial_levels == 3  # 5 -> 3 -> 2 -> 1
    assert dwt.Plan.for_shape(15, 64, 64).temporal_levels == 4
    assert dwt.Plan.for_shape(64, 64, 64, temporal=6).temporal_levels == 6


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _plan(shape, temporal_filter, gof, temporal=6):
    """A plan for ``gof``; a KLT along time gets ``gof``'s own basis."""
    basis = dwt.klt_basis([gof]).astype(np.float32).tobytes() if temporal_filter == "klt" else b""
    return dwt.Plan.for_shape(*shape, temporal=temporal, temporal_filter=temporal_filter, temporal_basis=basis)


@pytest.mark.parametrize("temporal_filter", dwt.TEMPORAL_FILTERS)
@pytest.mark.parametrize("shape", [(16, 64, 64), (15, 33, 47), (1, 65, 31), (4, 17, 17), (48, 16, 16)])
def test_3d_reconstructs_and_preserves_error_energy(shape, temporal_filter, rng):
    gof = rng.standard_normal((3, *shape)).astype(np.float32)
    plan = _plan(shape, temporal_filter, gof)
    coeffs = dwt.forward(gof, plan)
    np.testing.assert_allclose(dwt.inverse(coeffs, plan), gof, atol=1e-5)
    # White noise on the coefficients comes back with the same energy, within 2%.
    noise = rng.standard_normal(plan.shape).astype(np.float32)
    error = dwt.inverse(coeffs + noise, plan).astype(np.float64) - dwt.inverse(coeffs, plan)
    assert abs(np.sum(error**2) / np.sum(noise.astype(np.float64) ** 2) - 1) < 0.02


@pytest.mark.parametrize("hw", [(64, 64), (33, 47), (17, 16)])
def test_every_subband_synthesizes_with_unit_mean_energy(hw):
    """Each subband's unit impulses, inverse transformed, carry energy 1 on average: the
    weights make every subband's bit-planes worth the same to the reconstruction."""
    h, w = hw
    levels = dwt.Plan.for_shape(1, h, w).spatial_levels
    hs, ws = dwt.band_lengths(h, levels), dwt.band_lengths(w, levels)
    bands = [(slice(0, hs[-1]), slice(0, ws[-1]))]  # LL
    for lev in range(1, levels + 1):  # HL, LH, HH of each level
        lo_y, hi_y = slice(0, hs[lev]), slice(hs[lev], hs[lev - 1])
        lo_x, hi_x = slice(0, ws[lev]), slice(ws[lev], ws[lev - 1])
        bands += [(lo_y, hi_x), (hi_y, lo_x), (hi_y, hi_x)]
    for ys, xs in bands:
        positions = [(y, x) for y in range(h)[ys] for x in range(w)[xs]]
        if not positions:
            continue
        plan = dwt.Plan(len(positions), h, w, levels, 0)
        impulses = np.zeros(plan.shape, np.float32)
        for k, (y, x) in enumerate(positions):
            impulses[0, k, y, x] = 1
        energy = np.sum(dwt.inverse(impulses, plan)[0].astype(np.float64) ** 2) / len(positions)
        assert abs(energy - 1) < 1e-3, (ys, xs, energy)


@pytest.mark.parametrize("frames", [16, 13, 48])
def test_every_temporal_band_synthesizes_with_unit_mean_energy(frames):
    """The same along time, for CDF 9/7 (Haar is orthonormal: every weight is 1)."""
    plan = dwt.Plan.for_shape(frames, 1, 1, temporal=6, temporal_filter="cdf97")
    lengths = dwt.band_lengths(frames, plan.temporal_levels)
    bands = [(0, lengths[-1])] + [(lengths[lev], lengths[lev - 1]) for lev in range(1, plan.temporal_levels + 1)]
    for a, b in bands:
        energy = 0.0
        for t in range(a, b):
            impulse = np.zeros(plan.shape, np.float32)
            impulse[0, t] = 1
            energy += np.sum(dwt.inverse(impulse, plan).astype(np.float64) ** 2)
        assert abs(energy / (b - a) - 1) < 1e-3, (a, b, energy)
    np.testing.assert_array_equal(dwt.Plan.for_shape(frames, 1, 1, temporal=6).temporal_weights(), 1)


def test_cdf97_along_time_predicts_smooth_trajectories_better_than_haar():
    """What it is for: a point moving on a smooth path leaves less energy in the two finest
    temporal high bands of 9/7 than of Haar (0.34 against 0.79 here)."""
    t = np.arange(16, dtype=np.float64)
    path = np.stack([np.sin(t / 5), np.cos(t / 7), t**2 / 200]).reshape(3, 16, 1, 1).astype(np.float32)
    high = {}
    for f in ("haar", "cdf97"):
        c = dwt.forward(path, dwt.Plan.for_shape(16, 1, 1, temporal_filter=f)).astype(np.float64)
        high[f] = np.sum(c[:, 4:] ** 2)
    assert high["cdf97"] < 0.5 * high["haar"]


def test_the_klt_decorrelates_time_and_orders_by_energy(rng):
    """The KLT's coefficients along time are uncorrelated, their energies falling; a plan
    without its basis (or with one for another length) is refused."""
    t = np.arange(12, dtype=np.float64)[:, None, None]
    phase = rng.uniform(0, 6, (1, 8, 8))
    gof = np.stack([np.sin(t / 3 + phase), np.cos(t / 4 + phase), t / 12 + 0 * phase]).astype(np.float32)
    plan = _plan((12, 8, 8), "klt", gof)
    analysis, synthesis = plan.temporal_matrix(inverse=False), plan.temporal_matrix(inverse=True)
    np.testing.assert_allclose(analysis @ synthesis, np.eye(12), atol=1e-6)
    c = dwt._along_time(gof.astype(np.float64), analysis)
    flat = np.moveaxis(c, 1, 0).reshape(12, -1)
    moment = flat @ flat.T
    energy = np.diag(moment)
    assert np.all(np.diff(energy) <= 1e-9 * energy[0])
    assert np.abs(moment - np.diag(energy)).max() < 1e-5 * energy[0]
    with pytest.raises(ValueError, match="basis"):
        dwt.Plan.for_shape(12, 8, 8, temporal_filter="klt")
    with pytest.raises(ValueError, match="basis"):
        dwt.Plan.for_shape(11, 8, 8, temporal_filter="klt", temporal_basis=plan.temporal_basis)


def _weighted(plan: dwt.Plan) -> tuple[dwt.Plan, np.ndarray]:
    """``plan`` with the encoder's KLT component weights (1, 1, then sqrt 2), and the weights."""
    w = np.where(np.arange(plan.frames) < 2, 1, np.sqrt(2)).astype(np.float32)
    return dataclasses.replace(plan, component_weights=w.tobytes()), w


def test_klt_component_weights_scale_the_coefficients_and_come_back(rng):
    """The forward multiplies the KLT's component j by w_j, the inverse divides it back, the C
    inverse to the reference's bit; a plan refuses weights that are not the KLT's, that are of
    another length, or that are not finite and positive."""
    shape = (16, 17, 20)
    gof = rng.standard_normal((3, *shape)).astype(np.float32)
    plain = _plan(shape, "klt", gof)
    weighted, w = _weighted(plain)
    a, b = dwt.forward(gof, plain), dwt.forward(gof, weighted)
    np.testing.assert_allclose(b, a * w[:, None, None], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(dwt.inverse(b, weighted), gof, atol=1e-5)
    for lod in (0, 1):
        assert _same_bits(dwt.inverse(b, weighted, lod, 0.5), dwt.inverse(b, weighted, lod, 0.5, reference=True))
    with pytest.raises(ValueError, match="KLT's"):
        dataclasses.replace(_plan(shape, "cdf97", gof), component_weights=w.tobytes())
    with pytest.raises(ValueError, match="KLT's"):
        dataclasses.replace(plain, component_weights=w[:8].tobytes())
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="finite and positive"):
            dataclasses.replace(
                plain, component_weights=np.where(np.arange(16) == 3, bad, w).astype(np.float32).tobytes()
            )


def test_smooth_data_compacts_into_the_low_band():
    t, y, x = np.meshgrid(np.arange(16), np.arange(64), np.arange(64), indexing="ij")
    gof = np.stack([np.sin(x / 20.0 + t / 10.0), np.cos(y / 15.0), x * y / 4096.0]).astype(np.float32)
    plan = dwt.Plan.for_shape(16, 64, 64)
    c = dwt.forward(gof, plan).astype(np.float64)
    low = c[:, :4, :16, :16]  # 1/64 of the volume: the coarsest temporal and spatial bands
    assert np.sum(low**2) > 0.99 * np.sum(c**2)


@pytest.mark.parametrize(
    "shape",
    [(1, 1, 1), (2, 2, 2), (16, 64, 64), (15, 33, 47), (3, 31, 17), (5, 65, 129), (7, 127, 1), (17, 16, 63),
     (48, 8, 20)],
)  # fmt: skip
@pytest.mark.parametrize("temporal_filter", dwt.TEMPORAL_FILTERS)
def test_opencl_matches_numpy(shape, temporal_filter, cl_transform, rng):
    gof = rng.standard_normal((3, *shape)).astype(np.float32)
    plan = _plan(shape, temporal_filter, gof, temporal=4)
    ref = dwt.forward(gof, plan)
    got = cl_transform.forward(gof, plan)
    np.testing.assert_allclose(got, ref, atol=2e-5 * np.abs(ref).max())
    back = cl_transform.inverse(ref, plan, scale=0.5)
    assert _same_bits(back, dwt.inverse(ref, plan, scale=0.5))  # every decoder the same floats
    over = ref.copy()  # read back over the coefficients, as ClipDecoder asks
    assert cl_transform.inverse(over, plan, scale=0.5, out=over) is over and np.array_equal(over, back)


def test_opencl_applies_the_component_weights(cl_transform, rng):
    gof = rng.standard_normal((3, 16, 33, 40)).astype(np.float32)
    plan, _ = _weighted(_plan(gof.shape[1:], "klt", gof, temporal=4))
    ref = dwt.forward(gof, plan)
    np.testing.assert_allclose(cl_transform.forward(gof, plan), ref, atol=2e-5 * np.abs(ref).max())
    assert _same_bits(cl_transform.inverse(ref, plan, scale=0.5), dwt.inverse(ref, plan, scale=0.5))


@pytest.mark.parametrize("shape", [(16, 64, 64), (5, 65, 129), (3, 31, 17)])
def test_opencl_gives_the_same_floats_in_a_host_array_and_a_device_buffer(shape, cl_transform, monkeypatch, rng):
    """An inverse in place in ``empty``'s page-aligned array (on a CPU device: the array is
    the buffer, the spatial passes one coordinate at a time) and through a device copy with
    the passes over all planes at once give the same floats."""
    gof = rng.standard_normal((3, *shape)).astype(np.float32)
    plan = _plan(shape, "klt", gof, temporal=4)
    coeffs = dwt.forward(gof, plan)
    got = {}
    for in_host in (True, False):
        monkeypatch.setattr(cl_transform, "in_host", in_host)
        over = cl_transform.empty(coeffs.shape)
        assert over.ctypes.data % 4096 == 0
        over[...] = coeffs
        assert cl_transform.inverse(over, plan, scale=0.5, out=over) is over
        got[in_host] = over
        fwd = cl_transform.forward(gof, plan)
        np.testing.assert_allclose(fwd, coeffs, atol=2e-5 * np.abs(coeffs).max())
    assert _same_bits(got[True], got[False])
    assert _same_bits(got[True], dwt.inverse(coeffs, plan, scale=0.5))


@pytest.mark.parametrize("temporal_filter", dwt.TEMPORAL_FILTERS)
def test_the_forward_computes_in_float64_whatever_its_input(temporal_filter, rng):
    """Only the inverse works in float32: an encoder's coefficients do not depend on whether
    its frames came as float32 or float64."""
    gof = rng.standard_normal((3, 16, 32, 32)).astype(np.float32)
    plan = _plan(gof.shape[1:], temporal_filter, gof, temporal=4)
    assert np.array_equal(dwt.forward(gof, plan), dwt.forward(gof.astype(np.float64), plan))


def test_the_inverse_may_write_over_its_coefficients(rng):
    transform = NumpyTransform()
    gof = rng.standard_normal((3, 15, 33, 47)).astype(np.float32)
    plan = _plan(gof.shape[1:], "klt", gof, temporal=4)
    coeffs = dwt.forward(gof, plan)
    want = transform.inverse(coeffs, plan, scale=0.5)
    over = coeffs.copy()
    assert transform.inverse(over, plan, scale=0.5, out=over) is over and np.array_equal(over, want)
    with pytest.raises(ValueError, match="level of detail 0"):
        transform.inverse(coeffs, plan, lod=1, out=coeffs)


def test_opencl_device_choice_errors_are_clear(monkeypatch, cl_transform):
    from geovideo.codec import cl

    with pytest.raises(RuntimeError, match="matches no device"):
        cl.choose_device("no-such-device-anywhere")
    with pytest.raises(RuntimeError, match="no such platform"):
        cl.choose_device("99:0")
    assert cl.choose_device("0:0") is not None


def test_a_kernel_that_does_not_build_is_an_error_and_the_default_warns(tmp_path, monkeypatch, cl_transform):
    """Only a machine without OpenCL falls back to numpy quietly: a kernel that fails to build
    raises ``KernelError`` (with the file's name), and ``default_transform`` says so in a
    ``KernelWarning`` before it takes numpy."""
    from geovideo.codec import cl, transform

    broken = tmp_path / "broken.cl"
    broken.write_text("kernel void k(global float *a) { a[0] = undeclared; }")
    with pytest.raises(cl.KernelError, match="broken.cl does not build"):
        cl.program(cl_transform.context, broken)

    def fails(context, path, options=()):
        raise cl.KernelError(f"{path.name} does not build on a test device")

    monkeypatch.setattr(cl, "program", fails)
    with pytest.warns(cl.KernelWarning, match="dwt.cl does not build"):
        assert isinstance(transform.default_transform(), transform.NumpyTransform)
    monkeypatch.setattr(cl, "unusable", lambda: "a device that compiles nothing")
    with pytest.warns(cl.DeviceWarning, match="compiles nothing"):
        assert isinstance(transform.default_transform(), transform.NumpyTransform)
    monkeypatch.setattr(cl, "available", lambda: False)
    monkeypatch.setattr(cl, "unusable", lambda: "no OpenCL platform")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert isinstance(transform.default_transform(), transform.NumpyTransform)  # no platform: no warning


def test_a_device_that_compiles_nothing_is_unusable(monkeypatch):
    """``unusable`` names the device and the compiler's error when not even the probe builds."""
    from geovideo.codec import cl

    class Refuses:
        def __init__(self, context, source):
            pass

        def build(self):
            raise cl.cl.RuntimeError("clBuildProgram failed\nerror: unknown target CPU 'generic'\n")

    if not cl.available():
        pytest.skip("no OpenCL platform")
    monkeypatch.setattr(cl.cl, "Program", Refuses)
    cl._unusable.cache_clear()
    try:
        assert cl.unusable() == f"{cl.choose_device().name.strip()} compiles no OpenCL kernel " + (
            "(error: unknown target CPU 'generic')"
        )
    finally:
        cl._unusable.cache_clear()


@pytest.mark.parametrize("shape", [(16, 64, 64), (5, 33, 47)])
def test_a_coarser_level_of_detail_is_the_surface_at_every_other_pixel(shape, cl_transform):
    """``lod`` 1 and 2 keep the low bands: for a smooth surface they hold (nearly) the
    positions at pixels 0, 2, 4, ... and 0, 4, 8, ... of the full grid, and OpenCL agrees."""
    t, y, x = np.meshgrid(*(np.arange(n, dtype=np.float64) for n in shape), indexing="ij")
    gof = np.stack([x / 10, y / 10 + 0.1 * t, np.sin(x / 15) * np.cos(y / 15)]).astype(np.float32)
    plan = dwt.Plan.for_shape(*shape)
    coeffs = dwt.forward(gof, plan)
    for lod in (1, 2):
        h, w = dwt.lod_shape(plan, lod)
        coarse = dwt.inverse(coeffs, plan, lod)
        assert coarse.shape == (3, shape[0], h, w)
        step = 2**lod
        sub = gof[..., ::step, ::step]
        assert np.abs(coarse - sub)[..., 2:-2, 2:-2].max() < 0.02  # interior: the smooth surface itself
        assert _same_bits(cl_transform.inverse(coeffs, plan, lod=lod), coarse)
    with pytest.raises(ValueError, match="outside 0..4"):
        dwt.inverse(coeffs, plan, 5)


def test_the_reference_goes_an_image_and_a_few_rows_at_a_time_with_the_whole_arrays_arithmetic(rng):
    # The reference transform works on one image (spatially) or a few rows (along time) at a
    # time to keep its temporaries small; the lifting is elementwise, so every bit must match
    # the same steps on the whole array.
    x = rng.normal(size=(3, 9, 37, 45))
    whole = x.copy()
    for a, b in zip(dwt.band_lengths(37, 3)[:-1], dwt.band_lengths(45, 3)[:-1]):
        whole[..., :a, :b] = dwt.cdf97_forward_1d(whole[..., :a, :b])
        whole[..., :a, :b] = np.swapaxes(dwt.cdf97_forward_1d(np.swapaxes(whole[..., :a, :b], -1, -2)), -1, -2)
    parts = x.copy()
    dwt._spatial(parts, 3, inverse=False)
    assert np.array_equal(parts, whole)
    strided = np.swapaxes(np.swapaxes(x, 0, 1).copy(), 0, 1)  # the same values, not C-contiguous
    dwt._spatial(strided, 3, inverse=False)
    assert not strided.flags.c_contiguous and np.array_equal(strided, whole)
    plan = dwt.Plan.for_shape(9, 37, 45, 3, 2, "cdf97")
    along = dwt._multilevel(x, 1, 2, dwt.cdf97_forward_1d)
    assert np.array_equal(plan._time(x, inverse=False), along)


@pytest.mark.parametrize(
    "shape", [(1, 1, 1), (2, 2, 3), (3, 17, 5), (2, 1, 9), (2, 9, 1), (4, 37, 53), (2, 64, 64), (1, 100, 129)]
)
def test_the_c_inverse_gives_the_reference_floats(shape, rng):
    """The KLT along time and the spatial levels of the inverse in C (c/dwt.c) against the
    numpy reference, to the bit, at every level of detail: the refinement's local frames
    depend on every decoder getting the encoder's floats. Large and tiny values, and zeros of
    both signs, too."""
    gof = (rng.standard_normal((3, *shape)) * 10.0 ** rng.integers(-3, 4, (3, *shape))).astype(np.float32)
    special = np.float32([0.0, -0.0, 1e30, -1e30, 3e-39])  # (NaN's bits may follow the operands' order)
    flat = gof.reshape(-1)
    flat[rng.choice(flat.size, min(flat.size, special.size), replace=False)] = special[: min(flat.size, special.size)]
    basis = np.linalg.qr(rng.standard_normal((shape[0], shape[0])))[0].astype(np.float32).tobytes()
    for levels, along in itertools.product(range(dwt.MAX_LEVELS + 1), ("cdf97", "klt")):
        plan = dwt.Plan.for_shape(*shape, levels, 2, along, basis if along == "klt" else b"")
        for lod in range(plan.spatial_levels + 1):
            fast = dwt.inverse(gof, plan, lod, scale=0.75)
            slow = dwt.inverse(gof, plan, lod, scale=0.75, reference=True)
            assert _same_bits(fast, slow), (levels, along, lod)
        x, y = gof.copy(), gof.copy()  # levels past what the sizes allow: each short axis left as it is
        dwt._spatial(x, levels, inverse=True)
        dwt._spatial(y, levels, inverse=True, reference=True)
        assert _same_bits(x, y)


def test_the_c_inverse_refuses_what_it_cannot_transform():
    from geovideo.codec.transform import _dwt

    image = np.zeros((2, 4, 4), np.float32)
    for args in ((4, 4, 9, 0), (4, 4, 2, 3), (4, 4, -1, 0), (0, 4, 1, 0), (3, 4, 1, 0), (4, 4, 1, -1)):
        with pytest.raises(ValueError, match="whole h x w float32 images"):
            _dwt.inverse_2d(image, *args)
    with pytest.raises(TypeError):
        _dwt.inverse_2d(b"\0" * 64, 4, 4, 1, 0)  # read-only
    assert np.all(image == 0)
    x, m = np.ones((3, 8), np.float32), np.eye(3, dtype=np.float32)
    out = np.zeros_like(x)
    for args in ((x, out, m, 2), (x, out, m, 0), (x, out[:2], m, 3), (x, out, m[:2], 3), (x[:, :7], out[:, :1], m, 3)):
        with pytest.raises((ValueError, BufferError), match="t x n float32|contiguous"):
            _dwt.along_time(*args)
    with pytest.raises(ValueError, match="one buffer or apart"):  # a shifted view of the same memory
        flat = np.zeros(32, np.float32)
        _dwt.along_time(flat[:24], flat[8:], m, 3)
    assert np.all(out == 0)
    _dwt.along_time(x, x, 2 * m, 3)  # in place
    assert np.all(x == 2)
