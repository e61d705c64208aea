"""Multi-chart geometry videos and handles: packing, the fill of the empty pixels, the layout
in the stream, and clips of several parts (and of genus 1 and 2) decoded to their own mesh."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geovideo.codec import FormatError, GvsFile, container, encode, geometry_video, mesh, post
from geovideo.codec.clip import ClipDecoder
from geovideo.codec.eval import metrics
from geovideo.codec.mesh import synthetic
from geovideo.codec.remesh import charts
from geovideo.codec.source import connectivity
from geovideo.codec.transform import NumpyTransform

WOLF = Path(__file__).resolve().parents[2] / "shared" / "data" / "wolf"


def _open_edges(faces: np.ndarray) -> int:
    e = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, count = np.unique(e, axis=0, return_counts=True)
    return int(np.sum(count == 1))


def test_layout_packs_disjoint_tiles_small_parts_small():
    tiles = charts.layout([100.0, 9.0, 1.0, 0.01, 0.01], 64)
    charts.check(tiles, 64)  # disjoint and inside
    n = tiles[:, 2]
    assert n[0] > n[1] > n[2] >= charts.MIN_SIDE and n[3] == n[4] == charts.MIN_SIDE
    lab = charts.labels(tiles, 64)
    for k, (r, c, s) in enumerate(tiles):  # a gutter around every tile: no two tiles touch
        ring = lab[max(r - 1, 0) : r + s + 1, max(c - 1, 0) : c + s + 1]
        assert set(np.unique(ring)) <= {k, -1}
    with pytest.raises(ValueError, match="do not fit"):
        charts.layout(np.ones(300), 32)


def test_fill_is_biharmonic_and_keeps_the_tiles():
    tiles = np.array([[0, 0, 10], [0, 11, 5], [12, 3, 4]])
    lab = charts.labels(tiles, 16)
    rng = np.random.default_rng(0)
    flat = rng.random((256, 2))
    out = charts.Fill.of(tiles, 16).apply(flat.copy())
    inside = lab.ravel() >= 0
    assert np.array_equal(out[inside], flat[inside])
    img = out.reshape(16, 16, 2)

    def laplace(x):  # the grid's Laplacian, written out per pixel (free at the grid's edge)
        y = np.zeros_like(x)
        for i, j in np.ndindex(16, 16):
            for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)):
                if 0 <= a < 16 and 0 <= b < 16:
                    y[i, j] += x[i, j] - x[a, b]
        return y

    assert np.abs(laplace(laplace(img))[lab < 0]).max() < 1e-9  # the bi-Laplacian vanishes where empty


def test_check_and_snap_refuse_bad_layouts():
    with pytest.raises(FormatError, match="overlap"):
        charts.check(np.array([[0, 0, 8], [4, 4, 8]]), 16)
    with pytest.raises(FormatError, match="outside"):
        charts.check(np.array([[0, 0, 8], [10, 10, 8]]), 16)
    with pytest.raises(FormatError, match="tiles, not"):
        charts.check(np.array([[0, 0, 8]]), 16)
    tiles = np.array([[0, 0, 8], [0, 9, 7]])
    with pytest.raises(FormatError, match="lies in no tile"):
        charts.snap(np.array([[0.5, 0.9]]), tiles, 16)  # row 13.5: below both tiles
    uv = charts.snap(np.array([[7.4 / 15, 0.2], [8.6 / 15, 0.2]]), tiles, 16)
    assert np.allclose(uv[:, 0] * 15, [7, 9])  # onto each one's own tile, never the gutter


@pytest.fixture(scope="module")
def multi(tmp_path_factory):
    """The multi-part creature (a body, two eyes and a genus-1 ring) at 64 x 64, encoded."""
    v, f = synthetic.multi_part_creature(16, 3)
    seq = mesh.Sequence(v, f)
    gv = geometry_video.convert(seq, 64, cut_rounds=2)
    data = encode.encode_clip(gv.frames, gv.vertices, gof_size=8, transform=NumpyTransform(),
                            source=encode.Source(gv.connectivity, gv.positions, 14))  # fmt: skip
    path = tmp_path_factory.mktemp("charts") / "multi.gvs"
    path.write_bytes(data)
    return seq, gv, GvsFile(path)


def test_multi_part_clip_decodes_to_its_own_mesh(multi):
    seq, gv, f = multi
    assert len(charts.components(seq.faces, seq.vertices.shape[1])) == 4
    assert gv.connectivity.charts.shape == (4, 3) and gv.partners is None
    h = f.header
    assert np.array_equal(h.source.charts, gv.connectivity.charts) and np.array_equal(h.source.uv, gv.connectivity.uv)
    assert np.array_equal(h.charts, h.source.charts)  # read without decoding the faces, for a player deciding
    assert np.array_equal(h.source.faces, connectivity.canonical(seq.faces)[0])
    dec = ClipDecoder(h, NumpyTransform())
    for fraction in (0.05, 0.3, 1.0):
        pos = np.concatenate([dec.decode_source(k, f.payload(k, int(g.length * fraction)))[0]
                              for k, g in enumerate(f.gofs)])  # fmt: skip
        assert pos.shape == seq.vertices.shape and _open_edges(h.source.faces) == 0  # every part closed
    assert np.linalg.norm(pos - seq.vertices, axis=-1).max() <= h.diagonal / 2**14
    # every vertex samples its own part's tile: the layout, applied to each part
    lab = h.chart_labels
    tile_of = lab[np.rint(h.source.uv[:, 1] * 63).astype(int), np.rint(h.source.uv[:, 0] * 63).astype(int)]
    for part in charts.components(seq.faces, seq.vertices.shape[1]):
        assert len(np.unique(tile_of[part])) == 1


def test_grid_output_and_metrics_never_join_charts(multi):
    seq, gv, f = multi
    h = f.header
    frames, _ = ClipDecoder(h, NumpyTransform()).decode_gof(0, f.payload(0, f.gofs[0].length))
    faces = post.frame_faces(frames[0], None, h.chart_labels)
    k = h.chart_labels.ravel()[faces]
    assert (k >= 0).all() and (k == k[:, :1]).all()
    err = metrics.remeshing_error(seq, gv.frames, np.array([0]), 2000, gv.connectivity.charts)[0]
    assert err.rms < 0.02 * err.diagonal


def test_the_empty_pixels_are_smooth(multi):
    """The fill leaves the wavelet coder little to code: at equal bytes, the tiles come back
    better than with the empty pixels at the clip's centre (zeros for the coder)."""
    _, gv, _ = multi
    lab = charts.labels(gv.connectivity.charts, 64)
    zero = gv.frames.copy()
    zero[:, lab < 0] = (gv.frames.min(axis=(0, 1, 2)) + gv.frames.max(axis=(0, 1, 2))) / 2
    err = []
    for frames in (gv.frames, zero):
        data = encode.encode_clip(frames, gv.vertices, gof_size=8, transform=NumpyTransform())
        h, gofs = container.parse(data)[:2]
        rec, _ = ClipDecoder(h, NumpyTransform()).decode_gof(0, data[gofs[0].offset : gofs[0].offset + 3000])
        err.append(float(np.mean((rec[:, lab >= 0] - gv.frames[:8][:, lab >= 0]) ** 2)))
    assert err[0] < 0.75 * err[1]


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_mutated_chart_blocks_raise_format_error_or_decode(multi, data):
    _, gv, _ = multi
    b = bytearray(connectivity.pack(gv.connectivity))
    tail = len(gv.connectivity.charts) * 6  # the tiles stream is last: aim some mutations at it
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.one_of(st.integers(len(b) - tail, len(b) - 1), st.integers(0, len(b) - 1)))
        b[i] = data.draw(st.integers(0, 255))
    try:
        conn = connectivity.unpack(bytes(b), gv.connectivity.vertices, 64)
    except FormatError:
        return
    charts.check(conn.charts, 64)
    assert np.all((conn.uv >= 0) & (conn.uv <= 1))


@pytest.mark.parametrize("genus", [1, 2])
def test_handles_are_cut_open(genus):
    """A torus and a double torus: the cut graph through the handles opens each into a disk,
    and the decode is closed."""
    if genus == 1:
        v, f = synthetic.torus(24, 8)
        v = np.stack([v * (1 + 0.05 * k) for k in range(4)])
    else:
        v, f = synthetic.double_torus(4, 3)
    seq = mesh.Sequence(v, f)
    topo = mesh.validate(seq)
    assert (2 - topo.euler) // 2 == genus
    gv = geometry_video.convert(seq, 32, cut_rounds=2)
    err = metrics.remeshing_error(seq, gv.frames, np.array([0]), 2000)[0]
    assert err.rms < 0.02 * err.diagonal
    data = encode.encode_clip(gv.frames, gv.vertices, transform=NumpyTransform(),
                            source=encode.Source(gv.connectivity, gv.positions, 12))  # fmt: skip
    h, gofs, *_ = container.parse(data)
    pos, _, _ = ClipDecoder(h, NumpyTransform()).decode_source(
        0, data[gofs[0].offset : gofs[0].offset + gofs[0].length]
    )
    assert _open_edges(h.source.faces) == 0 and np.linalg.norm(pos - v, axis=-1).max() <= h.diagonal / 2**12


@pytest.mark.skipif(not WOLF.is_dir(), reason="../shared/data/wolf is absent")
def test_wolf_through_the_command_line(tmp_path, capsys):
    from geovideo.player import cli

    out = tmp_path / "wolf.gvs"
    assert cli.main(["encode", str(WOLF), "-o", str(out), "--size", "128", "--backend", "numpy", "-q"]) == 0
    assert cli.main(["decode", str(out), "-o", str(tmp_path / "dec"), "--backend", "numpy"]) == 0
    src, back = mesh.load(WOLF), mesh.load(tmp_path / "dec")
    assert back.vertices.shape == src.vertices.shape
    assert np.array_equal(back.faces, connectivity.canonical(src.faces)[0])
    loops = [sorted(map(len, mesh.topology(s.faces, s.vertices.shape[1]).loops)) for s in (src, back)]
    assert loops[0] == loops[1]  # the same boundaries: each closed part closed, each open one as open
    assert cli.main(["play", str(out), "--headless", "--frames", "3", "--out", str(tmp_path / "png")]) == 0
    assert len(list((tmp_path / "png").glob("*.png"))) == 3
    assert cli.main(["play", str(out), "--headless", "--frames", "1", "--mesh", "grid", "--out", str(tmp_path / "p")])
    assert "a multi-chart video is drawn as the source mesh" in capsys.readouterr().err


def _split_along_seam(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mesh as an exporter leaves it along a texture seam: every vertex shared by faces on
    both sides of the plane x = 0 duplicated for the faces on the negative side."""
    neg = v[0][f].mean(axis=1)[:, 0] < 0
    shared = np.intersect1d(f[neg].ravel(), f[~neg].ravel())
    copy = np.full(v.shape[1], -1)
    copy[shared] = v.shape[1] + np.arange(len(shared))
    f = f.copy()
    f[neg] = np.where(copy[f[neg]] >= 0, copy[f[neg]], f[neg])
    return np.concatenate([v, v[:, shared]], axis=1), f


def test_texture_seams_are_welded_and_restored():
    v, f = _split_along_seam(*synthetic.creature(8, 3))
    seq = mesh.Sequence(v, f)
    assert len(charts.components(f, v.shape[1])) == 2  # two open halves, as the file has them
    rep = mesh.twins(v, f)
    assert rep is not None and np.array_equal(v[:, rep], v)
    assert mesh.topology(rep[f], v.shape[1]).loops == []  # welded: one closed surface again
    gv = geometry_video.convert(seq, 32, cut_rounds=2)
    conn = gv.connectivity
    assert conn.charts is None and np.array_equal(conn.twins, rep)  # parametrized as one closed piece
    data = encode.encode_clip(gv.frames, gv.vertices, transform=NumpyTransform(),
                            source=encode.Source(conn, gv.positions, 14))  # fmt: skip
    h, gofs, *_ = container.parse(data)
    assert np.array_equal(h.source.twins, rep) and np.array_equal(h.source.uv, conn.uv)
    dec, g = ClipDecoder(h, NumpyTransform()), gofs[0]
    for fraction in (0.1, 0.5, 1.0):
        pos, _, _ = dec.decode_source(0, data[g.offset : g.offset + int(g.length * fraction)])
        assert np.array_equal(pos[:, rep], pos)  # each seam vertex where its twin is, at every prefix: no crack
    assert np.linalg.norm(pos - v, axis=-1).max() <= h.diagonal / 2**14
    assert mesh.twins(v + np.random.default_rng(0).normal(0, 1e-3, v.shape), f) is None  # apart somewhere: kept


def test_each_tile_is_stitched_along_its_own_cut(multi, cl_transform):
    """A boundary map per tile: in the side information, round trip; stitching moves only
    tile perimeter pixels, towards images in the same tile, on numpy and OpenCL alike."""
    _, gv, _ = multi
    tiles = gv.connectivity.charts
    side = post.side_info(gv.frames, gv.features, tiles=tiles)
    back = post.unpack_side(post.pack_side(side), 64, None, tiles)
    assert all(np.array_equal(a, b) for a, b in zip(side.tile_maps, back.tile_maps))
    with pytest.raises(FormatError, match="charts"):
        post.unpack_side(post.pack_side(side), 64)  # tile maps in a file without charts
    with pytest.raises(FormatError, match="one map for each"):
        post.unpack_side(post.pack_side(side), 64, None, tiles[:3])
    proc = post.PostProcessor(64, back, ("stitch",), None, tiles)
    lab = charts.labels(tiles, 64)
    per = charts.perimeters(tiles)
    assert np.array_equal(lab[per[:, 0], per[:, 1]], lab[per[proc.boundary_map, 0], per[proc.boundary_map, 1]])
    frames = gv.frames[:4] + np.random.default_rng(0).normal(0, 1e-3, gv.frames[:4].shape).astype(np.float32)
    out = proc.apply(frames)
    moved = np.any(out != frames, axis=(0, 3))
    on_perimeter = np.zeros((64, 64), bool)
    on_perimeter[per[:, 0], per[:, 1]] = True
    assert moved.any() and not (moved & ~on_perimeter).any()
    from geovideo.codec.post.post_cl import PostCL

    device = post.PostProcessor(64, back, ("stitch",), PostCL(cl_transform.queue), tiles)
    assert np.allclose(device.apply(frames), out, atol=1e-6)


def test_parts_of_a_few_faces():
    """A lone triangle, a quad of two triangles and a tetrahedron beside a body: each gets a
    small tile (a boundary of three vertices is split to reach the square's four corners)."""
    body, faces = synthetic.creature(4, 2)
    T, parts, n = 4, [body], body.shape[1]
    pieces = [
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]]) + [3, 0, 0], [[0, 1, 2]]),
        (np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]) + [-3, 0, 0], [[0, 1, 2], [0, 2, 3]]),
        (
            np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]) + [0, 3, 0],
            [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]],
        ),
    ]
    faces = [faces]
    for p, f in pieces:
        parts.append(np.repeat(p[None].astype(float), T, 0))
        faces.append(np.array(f) + n)
        n += len(p)
    v = np.concatenate(parts, 1) * (1 + 0.01 * np.arange(T))[:, None, None]
    seq = mesh.Sequence(v, np.concatenate(faces))
    gv = geometry_video.convert(seq, 64, cut_rounds=1)
    assert len(gv.connectivity.charts) == 4
    err = metrics.remeshing_error(seq, gv.frames, np.array([0]), 2000, gv.connectivity.charts)[0]
    assert err.rms < 0.01 * err.diagonal


def test_info_names_the_charts(multi, tmp_path, capsys):
    from geovideo.player import cli

    _, gv, _ = multi
    data = encode.encode_clip(gv.frames, gv.vertices, gof_size=8, transform=NumpyTransform(),
                            side=post.side_info(gv.frames, gv.features, tiles=gv.connectivity.charts),
                            source=encode.Source(gv.connectivity, gv.positions, 12))  # fmt: skip
    (tmp_path / "m.gvs").write_bytes(data)
    assert cli.main(["info", str(tmp_path / "m.gvs")]) == 0
    out = capsys.readouterr().out
    assert "4 charts" in out and "a boundary map per chart" in out
