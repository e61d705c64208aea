"""The RMS metric: exact closest points (C against numpy), analytic cases, bpv."""

import numpy as np
import pytest

from geovideo.codec import container
from geovideo.codec.eval import metrics
from geovideo.codec.mesh import split_quads, synthetic
from geovideo.codec.remesh import _geometry


def soup(rng, n=80):
    v = rng.normal(size=(60, 3))
    f = rng.integers(0, 60, size=(n, 3))
    return v, f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]


def test_point_triangle_c_equals_numpy_including_degenerate(rng):
    tri = rng.normal(size=(500, 3, 3))
    tri[:10, 2] = tri[:10, 1]  # two equal corners
    tri[10:20, 2] = 2 * tri[10:20, 1] - tri[10:20, 0]  # collinear
    tri[20:25] = tri[20:25, :1]  # a single point
    p = rng.normal(size=(400, 3)) * 2
    cand = rng.integers(0, 500, size=(400, 6))
    c = np.frombuffer(_geometry.triangle_sqdist(p, np.ascontiguousarray(tri), cand, 6), dtype=np.float64)
    t = tri[cand]
    ref = metrics.point_triangle_sqdist(p[:, None], t[..., 0, :], t[..., 1, :], t[..., 2, :]).min(axis=1)
    assert np.allclose(c, ref, rtol=1e-9, atol=1e-12)
    # and never closer than a dense sampling of the triangles says (the closest point is on the triangle)
    g = np.linspace(0, 1, 41)
    u, w = np.meshgrid(g, g)
    keep = u + w <= 1
    pts = tri[:, 0, None] * (1 - u - w)[keep][None, :, None] + tri[:, 1, None] * u[keep][None, :, None]
    pts = pts + tri[:, 2, None] * w[keep][None, :, None]  # (500, m, 3)
    sampled = ((p[:50, None, None] - pts[None]) ** 2).sum(-1).min(axis=(1, 2))
    exact = metrics.point_triangle_sqdist(p[:50, None], tri[None, :, 0], tri[None, :, 1], tri[None, :, 2]).min(1)
    assert np.all(exact <= sampled + 1e-12) and np.all(sampled - exact < 0.01)


@pytest.mark.parametrize("scale", [0.01, 1.0, 30.0])
def test_bvh_distance_equals_brute_force(rng, scale):
    v, f = soup(rng)
    md = metrics.MeshDistance(v, f)
    p = rng.normal(size=(300, 3)) * scale * 2
    assert np.allclose(md.sqdist(p), md.sqdist_reference(p), rtol=1e-12, atol=1e-15)
    assert md.sqdist(np.zeros((0, 3))).shape == (0,)


def test_one_tree_answers_several_threads_at_once(rng):
    from concurrent.futures import ThreadPoolExecutor

    v, f = soup(rng)
    md = metrics.MeshDistance(v, f)
    points = [rng.normal(size=(3000, 3)) for _ in range(8)]
    with ThreadPoolExecutor(4) as pool:
        together = list(pool.map(md.sqdist, points))
    assert all(np.array_equal(t, md.sqdist(p)) for t, p in zip(together, points))


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError):
        _geometry.bvh(np.zeros(8))
    t = np.zeros((1, 3, 3))
    t[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        _geometry.bvh(t)
    tree = _geometry.bvh(np.zeros((1, 3, 3)))
    with pytest.raises(ValueError):
        _geometry.bvh_sqdist(tree, np.zeros(4))
    with pytest.raises(ValueError):
        _geometry.bvh_sqdist(object(), np.zeros(3))
    with pytest.raises(IndexError):
        _geometry.triangle_sqdist(np.zeros(3), np.zeros(9), np.array([5], dtype=np.int64), 1)


def test_concentric_spheres():
    v, f = synthetic.icosphere(5)  # 10242 vertices: facets within 2e-4 of the sphere
    err = metrics.surface_rms(v, f, v * 1.01, f, samples=50_000)
    assert err.rms_f == pytest.approx(0.01, rel=0.03) and err.rms_b == pytest.approx(0.01, rel=0.03)
    assert err.diagonal == pytest.approx(2 * np.sqrt(3), rel=0.01)


def test_plane_and_its_translate():
    i, j = np.mgrid[0:20, 0:30] / 10.0
    grid = np.stack([j, i, np.zeros_like(i)], axis=-1)
    faces = split_quads(grid)
    for d in (1e-4, 0.05):
        err = metrics.surface_rms(grid.reshape(-1, 3), faces, (grid + [0, 0, d]).reshape(-1, 3), faces, 20_000)
        assert err.rms_f == pytest.approx(d, rel=1e-9) and err.rms == pytest.approx(d, rel=1e-9)
    same = metrics.surface_rms(grid.reshape(-1, 3), faces, grid.reshape(-1, 3), faces, 20_000)
    assert same.rms < 1e-12


def test_samples_are_area_uniform_and_deterministic(rng):
    # two triangles of areas 1 and 3: samples split 1:3
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [10, 0, 0], [13, 0, 0], [10, 2, 0]], float)
    f = np.array([[0, 1, 2], [3, 4, 5]])
    s = metrics.surface_samples(v, f, 40_000, seed=3)
    assert np.mean(s[:, 0] > 5) == pytest.approx(0.75, abs=0.01)
    assert np.array_equal(s, metrics.surface_samples(v, f, 40_000, seed=3))
    inside = s[s[:, 0] < 5]
    assert np.all(inside[:, 0] / 1 + inside[:, 1] / 2 <= 1 + 1e-12) and np.all(inside >= -1e-12)


def test_bits_per_vertex():
    assert container.bits_per_vertex(1000, 100, 10) == 8.0


def test_bd_rate_of_a_curve_against_itself_scaled():
    from geovideo.codec.eval.evaluate import bd_rate, pareto

    ref = [(b, 1e-2 / b**1.3) for b in (0.5, 1, 2, 4, 8)]
    assert bd_rate(ref, [(0.7 * b, r) for b, r in ref]) == pytest.approx(-0.3, abs=1e-9)
    assert bd_rate(ref, [(b, r) for b, r in ref]) == pytest.approx(0.0, abs=1e-12)
    # only the RMS range both cover counts; disjoint ranges give NaN
    assert np.isnan(bd_rate(ref, [(b, r * 1e-3) for b, r in ref]))
    assert pareto([(1, 5), (2, 6), (3, 2), (0.5, 9)]) == [(0.5, 9), (1, 5), (3, 2)]


def test_samples_are_stratified_along_the_order():
    # areas 1 and 3 laid end to end: of 4 samples the first lies in the first triangle, the
    # other three in the second, whatever the seed (independent samples would not)
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [10, 0, 0], [13, 0, 0], [10, 2, 0]], float)
    f = np.array([[0, 1, 2], [3, 4, 5]])
    for seed in range(20):
        assert list(metrics.surface_samples(v, f, 4, seed, np.array([0, 1]))[:, 0] > 5) == [False, True, True, True]
        assert list(metrics.surface_samples(v, f, 4, seed, np.array([1, 0]))[:, 0] > 5) == [True, True, True, False]


def test_spatial_order_is_the_morton_curve_of_the_centroids(rng):
    v = rng.random((300, 3)) * [4.0, 1.0, 0.5]
    f = rng.integers(0, 300, (500, 3))
    c = v[f].mean(axis=1)
    cells = ((c - c.min(0)) / np.ptp(c, 0) * 1023).astype(np.int64)
    code = sum(((cells[:, a] >> b) & 1) << (3 * b + a) for b in range(10) for a in range(3))  # bit by bit
    assert np.array_equal(metrics.spatial_order(v, f), np.argsort(code, kind="stable"))
