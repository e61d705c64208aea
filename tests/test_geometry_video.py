"""Cut, parametrization and sampling: fast paths against references, a one-to-one map on the
synthetic creature and on each clip of ../shared/data, pixels on the surface, partners across the cut."""

import os
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import Delaunay

from geovideo.codec import geometry_video, mesh
from geovideo.codec.errors import MeshError
from geovideo.codec.eval import metrics
from geovideo.codec.mesh import synthetic
from geovideo.codec.remesh import cut, parametrize, sampling

DATA = Path(os.environ.get("GEOVIDEO_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


def planar(rng, n=300):
    uv = rng.random((n, 2))
    f = Delaunay(uv).simplices.astype(np.int64)
    a, b = uv[f[:, 1]] - uv[f[:, 0]], uv[f[:, 2]] - uv[f[:, 0]]
    flip = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0] < 0
    f[flip] = f[flip][:, [0, 2, 1]]
    return uv, f


def test_stretch_fast_equals_reference_and_energy_twins(rng):
    uv, f = planar(rng)
    xyz = rng.normal(size=(5, len(uv), 3))
    metric = parametrize.SurfaceMetric(xyz, f)
    fast, ref = parametrize.stretch(uv, metric), parametrize.stretch_reference(uv, xyz, f)
    assert np.allclose(fast.l2sq, ref.l2sq, rtol=1e-10) and np.allclose(fast.area3d, ref.area3d)
    e_np, g_np = parametrize.stretch_energy(uv, metric)
    e_c, g_c = parametrize.stretch_energy_c(uv, metric)
    assert e_c == pytest.approx(e_np, rel=1e-12) and np.allclose(g_c, g_np, rtol=1e-9, atol=1e-9 * abs(g_np).max())
    assert e_np == pytest.approx(np.sum(fast.area3d * fast.l2sq), rel=1e-12)
    d = rng.normal(size=uv.shape) * 1e-7  # the gradient is the energy's derivative
    assert (parametrize.stretch_energy_c(uv + d, metric)[0] - e_c) / np.sum(g_c * d) == pytest.approx(1, abs=0.02)
    step = rng.normal(size=uv.shape) * 0.02
    from geovideo.codec.remesh import _geometry

    assert _geometry.max_step(uv, step, metric.faces) == pytest.approx(parametrize.max_step(uv, step, f), rel=1e-12)
    weighted = parametrize.SurfaceMetric(xyz, f, rng.random(len(f)) + 0.5)  # signal-specialized weights
    e_np, g_np = parametrize.stretch_energy(uv, weighted)
    e_c, g_c = parametrize.stretch_energy_c(uv, weighted)
    assert e_c == pytest.approx(e_np, rel=1e-12) and np.allclose(g_c, g_np, rtol=1e-9, atol=1e-9 * abs(g_np).max())
    assert weighted.weight.sum() == pytest.approx(weighted.area.sum())  # weights keep the total
    flipped = uv.copy()
    flipped[f[0, 0]] = flipped[f[0, 1]]
    assert parametrize.stretch_energy_c(flipped, metric)[0] == np.inf


def test_square_boundary():
    uv = parametrize.square_boundary(np.arange(10), np.ones(10))
    corners = [k for k in range(10) if tuple(uv[k]) in {(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)}]
    assert len(corners) == 4
    s = np.where(
        uv[:, 1] == 0,
        uv[:, 0],
        np.where(uv[:, 0] == 1, 1 + uv[:, 1], np.where(uv[:, 1] == 1, 3 - uv[:, 0], 4 - uv[:, 1])),
    )
    assert np.all(np.diff(s) > 0)
    with pytest.raises(ValueError, match="cannot span"):
        parametrize.square_boundary(np.arange(3), np.ones(3))


def check_map(disk, uv, xyz):
    st = parametrize.stretch(uv, parametrize.SurfaceMetric(disk.positions(xyz), disk.faces))
    assert np.all(st.area_uv > 0), "a uv triangle is flipped or flat"
    assert st.area_uv.sum() == pytest.approx(1.0, rel=1e-9)  # the faces tile the square exactly once
    b = uv[disk.boundary]
    on_side = (np.abs(b) < 1e-12) | (np.abs(b - 1) < 1e-12)
    assert np.all(on_side.any(axis=1)), "a boundary vertex left the square's boundary"
    return st


def test_creature_is_a_closed_genus_0_animation():
    v, f = synthetic.creature()
    assert v.shape == (64, 10242, 3) and 5000 <= v.shape[1] <= 20000
    topo = mesh.validate(mesh.Sequence(v, f))
    assert topo.loops == [] and topo.euler == 2
    assert np.array_equal(v, synthetic.creature()[0])  # deterministic
    assert np.abs(v[16] - v[0]).max() > 0.3  # the limbs really move


def test_map_is_one_to_one_and_pixels_lie_on_the_surface(creature, converted):
    topo = mesh.validate(creature)
    sub = creature.vertices[geometry_video.cut_frames(creature.frames, 16)]
    res = cut.global_cut(sub, creature.faces, topo, rounds=4)
    st = check_map(res.disk, res.uv, sub)
    assert st.norm == pytest.approx(res.stretch, rel=1e-6) and res.stretch < res.history[0]
    gv = converted
    assert gv.frames.shape == (16, 64, 64, 3) and gv.frames.dtype == np.float32 and gv.vertices == 2562
    # each pixel is a point of the original surface (sampling by barycentric interpolation)
    for t in (0, 15):
        d = metrics.MeshDistance(creature.vertices[t], creature.faces).sqdist(gv.frames[t].reshape(-1, 3))
        assert np.sqrt(d.max()) < 1e-5


def test_partners_meet_across_the_cut(converted):
    gv = converted
    rim = sampling.perimeter(gv.size)
    assert np.all(gv.partners >= 0)  # a closed surface: every boundary pixel has another side
    p = gv.frames[0][rim[:, 0], rim[:, 1]]
    q = gv.frames[0][rim[gv.partners, 0], rim[gv.partners, 1]]
    gap = np.linalg.norm(p - q, axis=1)
    spacing = np.median(np.linalg.norm(np.diff(gv.frames[0], axis=1), axis=-1))
    assert np.median(gap) < 0.5 * spacing and np.percentile(gap, 95) < 3 * spacing
    back = gv.partners[gv.partners]
    ring = 4 * (gv.size - 1)
    assert np.percentile(np.minimum(abs(back - np.arange(ring)), ring - abs(back - np.arange(ring))), 95) <= 2


def test_features_and_clip_file(converted, tmp_path):
    gv = converted
    assert gv.features.shape == (64, 64) and np.all(np.isfinite(gv.features)) and gv.features.min() >= 0
    gv.gof = 8
    geometry_video.save(tmp_path / "c.npz", gv)
    back = geometry_video.load(tmp_path / "c.npz")
    assert np.array_equal(back.frames, gv.frames) and np.array_equal(back.partners, gv.partners)
    assert back.gof == 8 and back.vertices == gv.vertices
    np.savez(tmp_path / "bad.npz", frames=gv.frames, partners=np.zeros(5, np.int64))
    with pytest.raises(MeshError, match="'partners' must be"):
        geometry_video.load(tmp_path / "bad.npz")
    (tmp_path / "junk.npz").write_bytes(b"PK junk")
    with pytest.raises(MeshError, match="cannot read"):
        geometry_video.load(tmp_path / "junk.npz")


def test_open_mesh_boundaries_join_the_cut():
    v, f = synthetic.icosphere(3)
    c = v[f].mean(axis=1)
    holes = [int(np.argmax(c @ [0, 0, 1])), int(np.argmax(c @ [1, 0, 0])), int(np.argmax(c @ [0, -1, 0]))]
    seq = mesh.Sequence(np.stack([v, v * [1.2, 1, 1]]), np.delete(f, holes, axis=0))
    topo = mesh.validate(seq)
    assert len(topo.loops) == 3
    gv = geometry_video.convert(seq, 32, cut_rounds=2)
    assert np.sum(gv.partners < 0) > 0  # the holes' rims have no other side
    res = cut.global_cut(seq.vertices, seq.faces, topo, rounds=2, refine=20)
    check_map(res.disk, res.uv, seq.vertices)


@pytest.mark.parametrize(
    "name, spec",
    [
        ("horse-gallop", "horse-gallop"),
        ("elephant-gallop", "elephant-gallop/elephant-gallop.obj"),
        ("samba", "samba/samba.obj"),
    ],
)
def test_real_clips_map_one_to_one(name, spec):
    if not (DATA / name).is_dir():
        pytest.skip(f"{DATA / name} is absent")
    seq = mesh.load(DATA / spec)
    topo = mesh.validate(seq)
    sub = seq.vertices[geometry_video.cut_frames(seq.frames, 8)]
    res = cut.global_cut(sub, seq.faces, topo, rounds=3, search_iterations=6, refine=50)
    check_map(res.disk, res.uv, sub)
    smp = sampling.sampler(res.disk, res.uv, 64)  # raises if a pixel is left uncovered
    assert smp.matrix.shape == (64 * 64, seq.vertices.shape[1])
    assert np.allclose(np.asarray(smp.matrix.sum(axis=1)).ravel(), 1.0)


def test_smallest_and_flattest_inputs():
    # a tetrahedron: the diameter path is one edge, which opens nothing; the cut goes one edge further
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    faces = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    seq = mesh.Sequence(tet[None], faces)
    gv = geometry_video.convert(seq, 16)
    err = metrics.remeshing_error(seq, gv.frames, samples=2000)[0]
    assert np.all(np.isfinite(gv.frames)) and err.rms < 0.01 * err.diagonal  # its creases fall between pixels
    # a flat open sheet: no curvature to weight by, one boundary loop, no partners across a cut
    i, j = np.mgrid[0:10, 0:10] / 9.0
    grid = np.stack([j, i, np.zeros_like(i)], axis=-1)
    sheet = mesh.Sequence(grid.reshape(1, -1, 3), mesh.split_quads(grid))
    gv = geometry_video.convert(sheet, 16)
    assert gv.stretch == pytest.approx(1.0, abs=1e-6) and np.all(gv.partners == -1)
    assert metrics.remeshing_error(sheet, gv.frames, samples=2000)[0].rms < 1e-9


def test_auto_size_follows_the_vertex_count():
    from geovideo.player.cli import build_parser

    assert [geometry_video.auto_size(v) for v in (100, 1024, 1025, 8431, 9971, 42321, 10**6)] == [
        64, 64, 128, 256, 256, 512, 512]  # fmt: skip
    assert build_parser().parse_args(["convert", "m", "-o", "c.npz", "--size", "auto"]).size == "auto"
    assert build_parser().parse_args(["encode", "m", "-o", "c.gvs", "--size", "256"]).size == 256
    with pytest.raises(SystemExit):
        build_parser().parse_args(["convert", "m", "-o", "c.npz", "--size", "big"])


def test_convert_is_the_same_whatever_blas_threads():
    """The map does not depend on how many threads BLAS was given (a cluster worker's
    count is not a shell's): convert runs it on one."""
    from threadpoolctl import threadpool_limits

    v, f = synthetic.creature(4, 5)  # large enough for OpenBLAS to split its sums (smaller ones agree anyway)
    seq = mesh.Sequence(v, f)
    with threadpool_limits(limits=2, user_api="blas"):
        a = geometry_video.convert(seq, 32, cut_rounds=1)
    with threadpool_limits(limits=1, user_api="blas"):
        b = geometry_video.convert(seq, 32, cut_rounds=1)
    assert np.array_equal(a.frames, b.frames) and np.array_equal(a.connectivity.uv, b.connectivity.uv)


@pytest.mark.parametrize("unit", [1e-3, 1e3, 1e6])
def test_the_map_does_not_depend_on_the_mesh_unit(unit):
    """The same animation in millimetres, or kilometres, stretches as little as in metres:
    the optimizer's steps and stops are lengths in the square, not in the mesh's units."""
    v, f = synthetic.creature(8, 3)
    one = geometry_video.convert(mesh.Sequence(v, f), 64).stretch
    other = geometry_video.convert(mesh.Sequence((v * unit).astype(np.float32), f), 64).stretch
    assert other == pytest.approx(one, rel=2e-3)


def test_mean_value_weights_stay_positive_and_finite_where_vertices_touch():
    v, f = synthetic.icosphere(2)
    plain = parametrize.mean_value_weights(v, f)
    a, b = f[0][:2]
    touching = v.copy()
    touching[b] = touching[a]  # an edge of no length: two of its corners have no angle
    w = parametrize.mean_value_weights(touching, f)
    assert np.all(np.isfinite(w.data)) and w.data.min() > 0 and w.nnz == plain.nnz
    untouched = np.setdiff1d(np.arange(len(v)), f[(f == b).any(axis=1)])  # no face of theirs has b, which moved
    assert np.array_equal(w[untouched].toarray(), plain[untouched].toarray())


@pytest.mark.parametrize("frames", ["first", "every"])
def test_vertices_that_touch_in_the_first_frame_or_in_every_one_still_convert(frames):
    """The mean-value start comes from the first frame: two vertices that meet there (as in
    every frame) must not leave it singular."""
    v, f = synthetic.creature(6, 2)
    a, b = f[0][:2]  # the two ends of an edge
    touched = [0] if frames == "first" else list(range(len(v)))
    v = v.copy()
    v[touched, b] = v[touched, a]
    gv = geometry_video.convert(mesh.Sequence(v, f), 32, cut_rounds=1)
    assert np.all(np.isfinite(gv.frames)) and np.all(np.isfinite(gv.connectivity.uv))
