"""Post-processing (paper, Sect. 4): the side-information codes, stitching, smoothing and
the stretch-adaptive triangulation, each OpenCL kernel against its numpy reference."""

import numpy as np
import pytest

from geovideo.codec import clip, container, encode, mesh, post
from geovideo.codec.errors import FormatError
from geovideo.codec.post import limits, smooth, stitch, triangulate
from geovideo.codec.post.bits import BitReader, BitWriter
from geovideo.codec.remesh import sampling
from geovideo.codec.source import connectivity
from geovideo.codec.transform import NumpyTransform


@pytest.fixture(scope="module")
def post_cl(cl_transform):
    from geovideo.codec.post.post_cl import PostCL

    return PostCL(cl_transform.queue)


def test_bit_codes_round_trip_and_overruns_are_format_errors():
    w = BitWriter()
    values = [1, 2, 3, 7, 8, 1000, 65535]
    for v in values:
        w.gamma(v)
        w.unary(v % 5)
        w.put(v % 16, 4)
    r = BitReader(w.getvalue())
    for v in values:
        assert (r.gamma(1 << 20), r.unary(10), r.get(4)) == (v, v % 5, v % 16)
    with pytest.raises(FormatError, match="ends early"):
        BitReader(b"\x00").gamma(1 << 20)
    with pytest.raises(FormatError, match="exceeds"):
        BitReader(b"\xff\xff").unary(3)


def test_boundary_map_agrees_with_the_exact_partners_and_its_code_round_trips(converted):
    gv = converted
    m = stitch.build_map(gv.frames)
    n = 4 * (gv.size - 1)
    assert m.shape == (n,) and m.min() >= 0 and m.max() < n
    off = np.abs(stitch._sdiff(m, gv.partners, n))
    assert np.mean(off <= 1) > 0.85  # the 3D nearest neighbour finds the other side of the cut
    code = stitch.encode_map(m)
    assert np.array_equal(stitch.decode_map(code, gv.size), m)
    assert len(code) < n // 2  # under 4 bits per perimeter pixel (a plain index takes 8)


def test_boundary_map_code_of_any_map_round_trips(rng):
    for size in (2, 3, 17, 33):
        n = 4 * (size - 1)
        for _ in range(20):
            m = rng.integers(0, n, n)
            runs = rng.random(n) < 0.7  # long stretches of steps of -1, 0, 2 and 3
            steps = rng.choice([-1, -1, -1, 0, -2, -3], n)
            for i in range(1, n):
                if runs[i]:
                    m[i] = (m[i - 1] + steps[i]) % n
            assert np.array_equal(stitch.decode_map(stitch.encode_map(m), size), m)


def test_corrupt_boundary_map_codes_raise_format_error(converted, rng):
    code = stitch.encode_map(stitch.build_map(converted.frames))
    for n in range(len(code)):  # every truncation
        try:
            m = stitch.decode_map(code[:n], converted.size)
        except FormatError:
            continue
        assert m.shape == (4 * (converted.size - 1),)
    for _ in range(300):  # random bytes: a map or a FormatError, nothing else
        blob = rng.integers(0, 256, rng.integers(0, 64)).astype(np.uint8).tobytes()
        try:
            stitch.decode_map(blob, converted.size)
        except FormatError:
            pass


def test_stitching_closes_an_opened_seam(converted, rng):
    gv = converted
    m = stitch.build_map(gv.frames)
    rim = sampling.perimeter(gv.size)
    spacing = np.median(np.linalg.norm(np.diff(gv.frames[0], axis=1), axis=-1))
    opened = gv.frames[:2].copy()
    opened[:, rim[:, 0], rim[:, 1]] += rng.normal(0, 2 * spacing, (2, len(rim), 3)).astype(np.float32)

    def gaps(x):  # distance across the cut, to the exact partner
        p = x[:, rim[:, 0], rim[:, 1]]
        return np.linalg.norm(p - p[:, gv.partners], axis=-1)

    closed = stitch.stitch(opened, m)
    assert np.median(gaps(closed)) < 0.25 * np.median(gaps(opened))
    mutual = m[m] == np.arange(len(m))  # pixels that are each other's image meet exactly
    p = closed[:, rim[:, 0], rim[:, 1]]
    assert mutual.mean() > 0.5 and np.abs(p[:, mutual] - p[:, m[mutual]]).max() < 1e-6
    inside = np.ones(gv.frames.shape[1:3], bool)
    inside[rim[:, 0], rim[:, 1]] = False
    assert np.array_equal(closed[:, inside], opened[:, inside])  # only the boundary moves


def test_stitch_kernel_equals_reference(post_cl, converted, rng):
    m = stitch.build_map(converted.frames)
    x = converted.frames[:3] + rng.normal(0, 1e-3, converted.frames[:3].shape).astype(np.float32)
    assert np.array_equal(post_cl.stitch(x, m), stitch.stitch(x, m))


def test_feature_blocks_code_round_trips_and_rejects_garbage(converted, rng):
    blocks = smooth.feature_blocks(converted.features)
    assert blocks.shape == (16, 16) and 0.05 < blocks.mean() < 0.6
    for b in (blocks, np.zeros((16, 16), bool), np.ones((16, 16), bool), rng.random((16, 16)) < 0.5):
        assert np.array_equal(smooth.decode_blocks(smooth.encode_blocks(b), 64), b)
    for size in (1, 5, 63, 65):
        b = rng.random(smooth.block_grid(size)) < 0.3
        assert np.array_equal(smooth.decode_blocks(smooth.encode_blocks(b), size), b)
    code = smooth.encode_blocks(blocks)
    with pytest.raises(FormatError):
        smooth.decode_blocks(code[: len(code) // 2], 64)
    with pytest.raises(FormatError):
        smooth.decode_blocks(smooth.encode_blocks(rng.random((20, 20)) < 0.5), 64)  # too many blocks


def _surface(size, rng, noise=0.0):
    """A smooth bumpy sheet sampled unevenly, with optional noise: (N, N, 3) float32."""
    v, u = np.meshgrid(np.linspace(0, 1, size) ** 1.3, np.linspace(0, 2, size), indexing="ij")
    g = np.stack([u, v, 0.2 * np.sin(3 * u) * np.cos(4 * v)], -1)
    return (g + rng.normal(0, noise, g.shape)).astype(np.float32)


@pytest.mark.parametrize("sweep", [True, False], ids=["sweep", "pass"])
@pytest.mark.parametrize("size", [31, 32, 33, 130])
def test_smoothing_kernels_equal_reference(post_cl, rng, size, sweep, monkeypatch):
    monkeypatch.setattr(post_cl, "sweep", sweep)  # either schedule, whatever the device
    from geovideo.codec.post.post_cl import FRAMES_PER_PASS

    # one full pass and a partial one, whose group of eight frames is partial too
    count = FRAMES_PER_PASS + 3 if size == 33 else 3
    frames = np.stack([_surface(size, rng, 0.003) for _ in range(count)])
    blocks = rng.random(smooth.block_grid(size)) < 0.3
    mask = smooth.smooth_mask(blocks, size)
    mid = count // 2  # smooth_gof chooses the pairs on the middle frame
    pairs = smooth.choose_pairs(frames[mid], mask)
    got = post_cl.choose_pairs(frames[mid], mask)
    assert np.mean(got == pairs) > 0.999  # identical up to float near-ties
    assert np.all(pairs[~mask] == smooth.NONE)
    ref = smooth.smooth_gof(frames, mask)
    np.testing.assert_allclose(post_cl.smooth(frames, mask, pairs), ref, atol=2e-6)
    out = post_cl.smooth(frames, mask)  # pairs chosen on the device
    same = np.all(got == pairs, axis=-1)
    np.testing.assert_allclose(out[:, same & ~mask], frames[:, same & ~mask])  # only smoothed pixels move
    assert np.abs(out - ref).max() < 1e-3


@pytest.mark.parametrize("sweep", [True, False], ids=["sweep", "pass"])
@pytest.mark.parametrize("iterations", [1, 7])
def test_smoothing_kernels_equal_reference_for_any_count_of_passes(post_cl, rng, iterations, sweep, monkeypatch):
    """A sweep runs ``post_cl.SWEEP`` passes down the rows: here fewer, and a count that
    leaves a shorter last sweep."""
    from geovideo.codec.post.post_cl import SWEEP

    assert 2 * iterations < SWEEP or 2 * iterations % SWEEP
    monkeypatch.setattr(post_cl, "sweep", sweep)
    frames = np.stack([_surface(40, rng, 0.003) for _ in range(5)])
    mask = smooth.smooth_mask(rng.random(smooth.block_grid(40)) < 0.3, 40)
    pairs = smooth.choose_pairs(frames[2], mask)
    ref = np.stack([smooth.taubin(f, pairs, iterations) for f in frames])
    assert not np.allclose(ref, frames, atol=1e-4)
    np.testing.assert_allclose(post_cl.smooth(frames, mask, pairs, iterations), ref, atol=2e-6)


@pytest.mark.parametrize("size", [64, 130])
def test_no_pair_the_device_chooses_leaves_the_image(post_cl, size):
    """Every pixel but the outermost ring, on a flat noisy sheet: a pair reaching past the left
    edge (abs() is unsigned in OpenCL C) wrapped into the row above, and once past the buffer."""
    v, u = np.meshgrid(np.linspace(0, 1, size), np.linspace(0, 1, size), indexing="ij")
    frame = np.stack([u, v, 0.05 * np.random.default_rng(5).standard_normal(u.shape)], -1).astype(np.float32)
    mask = np.zeros((size, size), bool)
    mask[1:-1, 1:-1] = True
    got = post_cl.choose_pairs(frame, mask)
    ys, xs = np.nonzero(mask)
    offsets = smooth.DIRECTIONS[got[ys, xs].astype(np.int64)]  # (M, 2 pairs, 2)
    for s in (1, -1):
        y, x = ys[:, None] + s * offsets[..., 0], xs[:, None] + s * offsets[..., 1]
        assert np.all((0 <= y) & (y < size) & (0 <= x) & (x < size))
    assert np.mean(got == smooth.choose_pairs(frame, mask)) > 0.999  # as the other test: float near-ties aside


@pytest.mark.parametrize("size", [3, 17, 64, 130])
@pytest.mark.parametrize("iterations", [0, 1, 25])
def test_smoothing_in_c_equals_its_numpy_reference_to_the_bit(rng, size, iterations):
    frame = _surface(size, rng, 0.003)
    mask = smooth.smooth_mask(rng.random(smooth.block_grid(size)) < 0.3, size)
    pairs = smooth.choose_pairs(frame, mask)
    got, ref = smooth.taubin(frame, pairs, iterations), smooth.taubin_reference(frame, pairs, iterations)
    assert got.dtype == np.float32 and got.shape == frame.shape
    assert np.array_equal(got.view(np.uint32), ref.view(np.uint32))
    if iterations and mask.any():
        assert not np.array_equal(got, frame)


@pytest.mark.parametrize("size", [1, 2, 5, 17, 130])
def test_pairs_in_c_equal_their_numpy_reference(rng, size):
    frame = _surface(size, rng, 0.003)
    if size == 17:  # not finite, and ties: a column equal to its neighbour
        frame[3, 4], frame[8, 8, 2], frame[:, 5] = np.nan, np.inf, frame[:, 6]
    mask = (
        smooth.smooth_mask(rng.random(smooth.block_grid(size)) < 0.3, size) if size > 5 else np.ones((size, size), bool)
    )
    got = smooth.choose_pairs(frame, mask)
    assert got.dtype == np.uint8 and got.shape == (size, size, 2)
    assert np.array_equal(got, smooth.choose_pairs_reference(frame, mask))


def test_a_gof_is_smoothed_frame_by_frame_with_its_middle_frames_pairs(rng):
    frames = np.stack([_surface(40, rng, 0.003) for _ in range(5)])
    mask = smooth.smooth_mask(rng.random(smooth.block_grid(40)) < 0.3, 40)
    pairs = smooth.choose_pairs_reference(frames[2], mask)
    ref = np.stack([smooth.taubin_reference(f, pairs) for f in frames])
    assert np.array_equal(smooth.smooth_gof(frames, mask), ref)  # the frames side by side, the same floats


def test_smoothing_in_c_refuses_an_index_outside_the_image_and_leaves_the_pixels():
    from geovideo.codec.post import _smooth

    x = np.arange(12, dtype=np.float32).reshape(4, 3)
    before = x.copy()
    with pytest.raises(ValueError, match="outside the image"):
        _smooth.taubin(x, np.array([1], np.int64), np.array([0, 2, 3, 4], np.int64), 2, 0.5, -0.5)
    assert np.array_equal(x, before)
    with pytest.raises(ValueError, match="float32"):
        _smooth.taubin(x, np.array([1], np.int64), np.array([0, 2, 3], np.int64), 2, 0.5, -0.5)


def test_smoothing_removes_noise_and_keeps_feature_blocks(rng):
    clean = _surface(64, rng)
    noisy = clean + rng.normal(0, 0.004, clean.shape).astype(np.float32)
    blocks = np.zeros(smooth.block_grid(64), bool)
    blocks[4:8, 4:8] = True
    mask = smooth.smooth_mask(blocks, 64)
    out = smooth.taubin(noisy, smooth.choose_pairs(noisy, mask))
    err = lambda x: np.sqrt(np.mean(np.sum((x - clean)[mask] ** 2, -1)))  # noqa: E731
    assert err(out) < 0.5 * err(noisy)
    assert np.array_equal(out[~mask], noisy[~mask])


@pytest.mark.parametrize("size", [2, 3, 17, 64])
def test_triangulation_is_valid(rng, size):
    wild = rng.normal(size=(size, size, 3)).astype(np.float32)
    wild[rng.random((size, size)) < 0.3] = [np.nan, np.inf, -np.inf]  # a NaN cost once left its pixels out
    for g in (rng.normal(size=(size, size, 3)).astype(np.float32), _surface(size, rng), wild):
        f = triangulate.triangulate(g)
        assert len(f) == 2 * (size - 1) ** 2 and triangulate.problems(f, size) == []


def test_triangulation_of_the_creature_is_valid(converted):
    f = triangulate.triangulate(converted.frames[0])
    assert triangulate.problems(f, converted.size) == []
    assert triangulate.problems(mesh.split_quads(converted.frames[0]), converted.size) == []  # the check itself


def test_problems_are_found():
    q = mesh.split_quads(np.zeros((4, 4, 3), np.float32))
    assert triangulate.problems(q[1:], 4)  # a hole
    assert triangulate.problems(np.concatenate([q, q[:1]]), 4)  # an overlap
    assert triangulate.problems(q[:, ::-1], 4)  # clockwise


def test_triangulation_removes_serration_on_an_anisotropic_helix():
    # A cylinder sampled along helices: every quad is a long, twisted parallelogram, the case
    # of Sect. 4.3 where splitting quads on the shorter diagonal serrates a smooth surface.
    N = 64
    u, v = np.meshgrid(np.linspace(0, 1, N), np.linspace(0, 1, N))
    th = 2 * np.pi * (0.9 * v + 3 * u)
    g = np.stack([2 * u, np.cos(th), np.sin(th)], -1).astype(np.float32)
    adaptive, quads = triangulate.triangulate(g), mesh.split_quads(g)
    assert triangulate.problems(adaptive, N) == []

    def angles(f, margin):  # dihedral angles between faces at least `margin` pixels inside
        x, y = f % N, f // N
        keep = (x.min(1) >= margin) & (x.max(1) < N - margin) & (y.min(1) >= margin) & (y.max(1) < N - margin)
        return np.degrees(triangulate.dihedral_angles(g, f[keep]))

    a, q = angles(adaptive, 0), angles(quads, 0)
    assert np.mean(a) < 0.2 * np.mean(q) and np.percentile(a, 99) < 0.6 * np.percentile(q, 99)
    # the largest angle away from the border (along it the region must close on a fixed row)
    assert angles(adaptive, 6).max() < angles(quads, 6).max()


def test_side_information_travels_in_the_header_and_counts_in_the_rate(converted, tmp_path):
    gv = converted
    side = post.side_info(gv.frames, gv.features)
    plain = encode.encode_clip(gv.frames, vertices=gv.vertices, transform=NumpyTransform())
    said: list[str] = []
    data = encode.encode_clip(gv.frames, vertices=gv.vertices, transform=NumpyTransform(), side=side,
                              progress=said.append)  # fmt: skip
    header, gofs = container.parse(data, len(data))
    blob = header.side  # with the smoothing limits the encoder measured
    back = post.unpack_side(blob, gv.size, header.gof_count)
    assert post.pack_side(back) == blob and len(data) - len(plain) == len(blob) + 4
    assert np.array_equal(back.boundary_map, side.boundary_map)
    assert np.array_equal(back.feature_blocks, side.feature_blocks)
    assert side.smoothing_limits is None and len(back.smoothing_limits) == 1  # the caller's side is left alone
    tried = limits.candidates([b for b, _ in gofs[0].breakpoints] + [gofs[0].length])
    assert back.smoothing_limits[0] in set(tried) | {post.ALWAYS}
    limit = back.smoothing_limits[0]  # said in words, not as the stored 2^32 - 1
    words = "always" if limit == post.ALWAYS else "never" if limit == 0 else f"below {limit} bytes"
    assert f"smoothing limits: {words}" in said
    basis = len(header.temporal_basis)
    assert gofs[0].offset == container.index_size([len(g.breakpoints) for g in gofs], len(blob), basis)
    with pytest.raises(FormatError, match="record"):
        post.unpack_side(b"\x07\x01\x00\x00\x00x", gv.size)  # an unknown kind
    with pytest.raises(FormatError):
        post.unpack_side(blob[: len(blob) // 2], gv.size)
    path = tmp_path / "c.gvs"
    path.write_bytes(data)
    f = container.GvsFile(path)
    proc = post.processor(f.header, post.STEPS, NumpyTransform())
    assert proc.active == post.STEPS
    dec = clip.ClipDecoder(f.header, NumpyTransform())
    n = f.gofs[0].length // 8
    raw, _ = dec.decode_gof(0, f.payload(0, n))
    done, _ = dec.decode_gof(0, f.payload(0, n), proc)
    copy = raw.copy()
    np.testing.assert_allclose(done, proc.apply(raw, 0, n), atol=1e-5)
    assert np.array_equal(raw, copy)  # apply leaves its input alone
    assert triangulate.problems(proc.faces(done), gv.size) == []


def test_smoothing_limits_are_searched_between_the_breakpoints():
    points = [100, 200, 400, 1600]
    c = limits.candidates([0, *points, 400])
    assert c == sorted(set(c)) and set(points) <= set(c) and 0 not in c and len(c) > len(points)
    assert len(c) == 1 + 3 * limits.BETWEEN  # BETWEEN - 1 more in each of the 3 intervals
    steps = np.array(c[1:]) / np.array(c[:-1])
    assert steps.max() <= 4 ** (1 / limits.BETWEEN) * 1.01  # evenly spaced in log, the widest interval too


def test_a_limit_tests_the_prefixes_past_the_geometry_video_once():
    """Past ``end`` every prefix decodes as ``end`` does: the same limit, from one test of them."""
    yy, xx = np.mgrid[0:8, 0:8] / 7
    uncoded = np.stack([xx, yy, np.zeros_like(xx)], axis=-1)[None].repeat(5, 0)  # planes z = 0
    searcher = object.__new__(limits.SmoothingLimits)  # its processors are stand-ins
    searcher.stitched = None

    class Smoothing:  # wins on large errors, loses on small ones: the first prefix past 1 / `at` loses
        at = 0.0

        def apply(self, x):
            return x * [1, 1, 0.5 if np.abs(x[..., 2]).max() > self.at else 2]

    searcher.smoothing = Smoothing()
    points = [100, 200, 400, 1600, 6400]

    def decodes(end, tried):
        def decoded(n, _):
            tried.append(n)
            x = uncoded.astype(np.float32)
            x[..., 2] += 1 / min(n, end)  # what the geometry video's first `end` bytes give
            return x

        return decoded

    for end in (150, 500, 1600, 9000):
        for lose_past in (120, 300, 1000, 3000, 10**6):  # the last: never (the bisection runs up past end)
            searcher.smoothing.at = 1 / lose_past
            every, once = [], []
            assert searcher.of(uncoded, points, decodes(end, once), end=end) == searcher.of(
                uncoded, points, decodes(end, every)
            )
            assert max(once) <= end and len(set(once)) == len(once) <= len(every)
        assert len(once) < len(every) or end > points[-1]


def test_smoothing_loses_where_it_takes_away_the_sources_detail():
    """The uncoded geometry video misses a bump the source has; the decode has it back (its
    coding error) and smoothing removes it: the pixels alone say smoothing wins, the source's
    vertices say it loses, and so does their mean."""
    N = 16
    yy, xx = np.mgrid[0:N, 0:N] / (N - 1)
    flat = np.stack([xx, yy, np.zeros_like(xx)], axis=-1)[None].repeat(3, 0)  # (3, N, N, 3), z = 0
    bump = 0.05 * np.exp(-((xx - 0.5) ** 2 + (yy - 0.5) ** 2) / 0.02)
    stitched = flat.copy()
    stitched[..., 2] += bump
    normals = np.broadcast_to([0.0, 0.0, 1.0], flat.shape)
    uv = np.stack(np.meshgrid(np.linspace(0, 1, 7), np.linspace(0, 1, 7)), -1).reshape(-1, 2)
    detail = 0.05 * np.exp(-((uv[:, 0] - 0.5) ** 2 + (uv[:, 1] - 0.5) ** 2) / 0.02)  # the source's vertices' z

    def forward(frames):  # each source vertex's distance along z from the frames sampled at its uv
        return float(np.mean((connectivity.sample(frames, uv)[..., 2] - detail) ** 2))

    f32 = lambda a: np.asarray(a, np.float32)  # noqa: E731  (decoded frames are float32)
    assert not limits.loses(f32(stitched), f32(flat), flat, normals)
    assert limits.loses(f32(stitched), f32(flat), flat, normals, forward)
    assert not limits.loses(f32(stitched), f32(stitched), flat, normals, forward)  # no change: no loss


def test_the_smoothing_limits_reference_mesh_is_measured_not_coded(converted, monkeypatch):
    gv = converted
    side = post.side_info(gv.frames, gv.features)
    plain = encode.encode_clip(gv.frames, vertices=gv.vertices, transform=NumpyTransform(), side=side)
    seen, measure = [], limits.SmoothingLimits.of

    def spy(self, uncoded, breakpoints, decoded, forward=None, end=None):
        seen.append(forward)
        return measure(self, uncoded, breakpoints, decoded, forward, end)

    monkeypatch.setattr(limits.SmoothingLimits, "of", spy)
    ref = encode.Source(gv.connectivity, gv.positions)
    data = encode.encode_clip(gv.frames, vertices=gv.vertices, transform=NumpyTransform(), side=side, reference=ref)
    h = container.parse(data)[0]
    assert len(data) == len(plain) and not h.connectivity  # only a limit's value may differ
    assert len(seen) == h.gof_count and callable(seen[0])
    pick = limits.SmoothingLimits.frames(h.gof_frames(0))  # it measures the source at the frames it looks at
    others = [(t + len(gv.frames) // 2) % len(gv.frames) for t in pick]
    assert 20 * seen[0](gv.frames[pick]) < seen[0](gv.frames[others])
    with pytest.raises(ValueError, match="do not match"):
        encode.encode_clip(gv.frames, vertices=gv.vertices, transform=NumpyTransform(), side=side,
                           reference=encode.Source(gv.connectivity, gv.positions[:-1]))  # fmt: skip


def test_decoding_on_the_device_equals_the_host_path(cl_transform, converted):
    gv = converted
    data = encode.encode_clip(
        gv.frames, vertices=gv.vertices, transform=cl_transform, side=post.side_info(gv.frames, gv.features)
    )
    header, gofs = container.parse(data, len(data))
    payload = data[gofs[0].offset : gofs[0].offset + gofs[0].length // 4]
    dec = clip.ClipDecoder(header, cl_transform)
    on_device, _ = dec.decode_gof(0, payload, post.processor(header, ("stitch", "smooth"), cl_transform))
    on_host, _ = dec.decode_gof(0, payload, post.processor(header, ("stitch", "smooth"), NumpyTransform()))
    assert np.abs(on_device - on_host).max() < 1e-3


def test_parse_steps():
    assert post.parse_steps("smooth,stitch") == ("stitch", "smooth")
    assert post.parse_steps("none") == () and post.parse_steps("all") == post.STEPS
    with pytest.raises(ValueError, match="unknown"):
        post.parse_steps("stitch,sharpen")
