"""The source mesh in the stream: the connectivity block, sampling at the source vertices,
and the refinement layer (every prefix decodes, the error falls, the full stream meets the
precision asked for)."""

import dataclasses
import struct
import time
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geovideo.codec import FormatError, GvsFile, MeshError, clip, container, decode, geometry_video, mesh, post
from geovideo.codec import encode as encoder
from geovideo.codec.clip import ClipDecoder
from geovideo.codec.eval import metrics
from geovideo.codec.mesh import synthetic
from geovideo.codec.remesh import charts
from geovideo.codec.source import _vertices, connectivity, packing, refine
from geovideo.codec.transform import NumpyTransform
from geovideo.player import commands


@pytest.fixture(scope="module")
def creature():
    """A closed synthetic creature (642 vertices, 20 frames) and its 32 x 32 geometry video."""
    v, f = synthetic.creature(20, 3)
    seq = mesh.Sequence(v, f)
    return seq, geometry_video.convert(seq, 32, cut_rounds=2)


@pytest.fixture(scope="module")
def encoded(creature, tmp_path_factory):
    seq, gv = creature
    data = encoder.encode_clip(
        gv.frames, vertices=gv.vertices, gof_size=8, transform=NumpyTransform(),
        source=encoder.Source(gv.connectivity, gv.positions, 14),
    )  # fmt: skip
    path = tmp_path_factory.mktemp("source") / "c.gvs"
    path.write_bytes(data)
    return seq, GvsFile(path)


def _boundary_edges(faces: np.ndarray) -> int:
    e = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, count = np.unique(e, axis=0, return_counts=True)
    return int(np.sum(count == 1))


def _textured(conn: connectivity.Connectivity, seed: int = 0) -> connectivity.Connectivity:
    rng = np.random.default_rng(seed)
    tc = rng.random((len(conn.faces) + 7, 2)).astype(np.float32)
    ct = rng.integers(0, len(tc), conn.faces.shape)
    return connectivity.Connectivity(conn.faces, conn.uv, conn.uv_bits, tc, ct)


def test_connectivity_round_trips_faces_order_uv_and_vt(creature):
    _, gv = creature
    conn = _textured(gv.connectivity)
    back = connectivity.unpack(connectivity.pack(conn), conn.vertices, 32)
    faces, corners = connectivity.canonical(conn.faces, conn.corner_texcoords)
    assert np.array_equal(back.faces, faces) and np.array_equal(back.corner_texcoords, corners)
    assert np.array_equal(back.uv, conn.uv) and back.uv_bits == conn.uv_bits
    assert np.array_equal(back.texcoords, conn.texcoords)
    # each corner keeps its vertex and its vt: the same textured triangles
    same = {tuple(np.r_[f, c]) for f, c in zip(faces, corners)}
    assert same == {tuple(np.r_[f, c]) for f, c in zip(*connectivity.canonical(back.faces, back.corner_texcoords))}


def test_canonical_keeps_every_triangle_and_its_orientation():
    faces = np.array([[5, 2, 9], [1, 7, 3], [4, 0, 8]])
    out, _ = connectivity.canonical(faces)
    assert out.tolist() == [[0, 8, 4], [1, 7, 3], [2, 9, 5]]  # each a rotation of a source face
    for f in out:
        assert any(np.array_equal(np.roll(g, r), f) for g in faces for r in range(3))


def test_a_mesh_whose_uv_all_coincide_still_round_trips():
    """Ties everywhere: every rank falls back to escapes, and nothing is lost."""
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])
    conn = connectivity.Connectivity(faces, np.full((4, 2), 0.5), 12)
    back = connectivity.unpack(connectivity.pack(conn), 4, 32)
    assert np.array_equal(back.faces, connectivity.canonical(faces)[0])


def test_corrupt_connectivity_is_a_format_error(creature):
    _, gv = creature
    data = connectivity.pack(_textured(gv.connectivity))
    V = gv.connectivity.vertices
    cases = {
        "shorter than its fixed part": data[:10],
        "do not add up": data[:-1],
        "out of range": struct.pack("<I", 0) + data[4:],
        "streams do not match": data[:12] + struct.pack("<I", 3) + data[16:],
        "is corrupt|does not hold": data[: connectivity.FIXED.size + 24]
        + bytes(40)
        + data[connectivity.FIXED.size + 64 :],
    }
    for reason, bad in cases.items():
        with pytest.raises(FormatError, match=reason):
            connectivity.unpack(bad, V, 32)
    with pytest.raises(FormatError):
        connectivity.unpack(data, V + 5, 32)  # the header's vertex count disagrees with the block
    F = connectivity.FIXED.unpack_from(data)[0]
    for vertices in (3 * F + 1, 2**32 - 1):  # more than the faces can hold: refused before any inflating
        with pytest.raises(FormatError, match="at most three per face"):
            connectivity.unpack(data, vertices, 32)


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_random_mutations_of_the_block_raise_format_error_or_decode(creature, data):
    _, gv = creature
    b = bytearray(connectivity.pack(gv.connectivity))
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(b) - 1))
        b[i] = data.draw(st.integers(0, 255))
    try:
        conn = connectivity.unpack(bytes(b), gv.connectivity.vertices, 32)
    except FormatError:
        return
    assert conn.faces.min() >= 0 and conn.faces.max() < gv.connectivity.vertices
    assert np.all((conn.uv >= 0) & (conn.uv <= 1))


def test_sample_is_bilinear_and_exact_on_pixels():
    rng = np.random.default_rng(1)
    frames = rng.random((2, 5, 7, 3)).astype(np.float32)
    rows, cols = np.meshgrid(np.arange(5), np.arange(7), indexing="ij")
    uv = np.stack([cols.ravel() / 6, rows.ravel() / 4], axis=1)
    assert np.allclose(connectivity.sample(frames, uv), frames.reshape(2, -1, 3), atol=1e-6)
    mid = connectivity.sample(frames, np.array([[0.5 / 6, 0.5 / 4]]))[:, 0]
    assert np.allclose(mid, frames[:, :2, :2].mean(axis=(1, 2)), atol=1e-6)


def test_fit_places_finds_where_the_images_pass_through_each_vertex():
    """Vertices that lie on the images' bilinear surface, a few steps from the places given,
    are moved exactly there; farther than FIT_RADIUS, or off their tile, they move no closer
    than the fit may; no vertex ever ends farther from its positions than it started."""
    size, bits, R = 16, 6, connectivity.FIT_RADIUS
    scale = (1 << bits) - 1
    rows, cols = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    images = np.stack([np.stack([cols, rows, np.sin(rows + cols * t)], -1) for t in (1, 2)]).astype(np.float32)
    rng = np.random.default_rng(2)
    true = rng.integers(R + 1, scale - R - 1, (50, 2))
    positions = connectivity.sample(images, true / scale)
    given = true + rng.integers(-R, R + 1, true.shape)
    given[0] = true[0] + [R + 2, 0]  # beyond the radius: stops at the window's edge, R steps nearer
    fit = connectivity.fit_places(images, positions, given / scale, bits)
    q = np.rint(fit * scale).astype(np.int64)
    assert np.allclose(fit * scale, q) and np.abs(q - given).max() <= R
    assert np.array_equal(q[1:], true[1:]) and q[0, 0] == true[0, 0] + 2
    start = np.sum((connectivity.sample(images, given / scale) - positions) ** 2, axis=(0, 2))
    assert np.all(np.sum((connectivity.sample(images, fit) - positions) ** 2, axis=(0, 2)) <= start)
    tiles = np.array([[0, 0, 8], [0, 8, 8], [8, 0, 8]])  # the vertex wants the next tile's first column
    edge = np.array([[7 / 15 * scale, 2 / 15 * scale]])
    want = connectivity.sample(images, np.array([[8 / 15, 2 / 15]]))
    fit = connectivity.fit_places(images, want, np.rint(edge) / scale, bits, tiles)
    assert fit[0, 0] <= 7 / 15 + 1e-12  # still on its own tile
    assert np.array_equal(charts.snap(np.rint(fit * scale) / scale, tiles, size), fit)  # as a decoder reads it back


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def test_sampling_in_c_equals_its_reference_to_the_bit(creature):
    rng = np.random.default_rng(2)
    frames = rng.normal(0, 1, (3, 9, 11, 3)).astype(np.float32)
    uv = np.concatenate([rng.random((200, 2)), [[0, 0], [1, 1], [1, 0], [0.5, 1]]])
    assert _same_bits(connectivity.sample(frames, uv), connectivity.sample_reference(frames, uv))
    planar = np.moveaxis(np.ascontiguousarray(np.moveaxis(frames, -1, 0)), 0, -1)  # as a decoder returns them
    assert _same_bits(connectivity.sample(planar, uv), connectivity.sample_reference(frames, uv))
    gv = creature[1]
    assert _same_bits(connectivity.sample(gv.frames[:4], gv.connectivity.uv),
                      connectivity.sample_reference(gv.frames[:4], gv.connectivity.uv))  # fmt: skip


def test_a_vertex_weighs_by_its_share_of_the_surface():
    # a fan of four triangles around vertex 0, one of them 16 times the others' area, and a
    # vertex (6) that only a flat face holds
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -4, 0], [4, 0, 0], [9, 9, 9]], np.float64)
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5], [6, 6, 1]])
    w = refine.vertex_weights(p, faces)
    share = np.array([(0.5 + 0.5 + 2 + 8) / 3, 0.5 / 3, 1 / 3, 2.5 / 3, 10 / 3, 8 / 3, 0.0])
    ref = np.quantile(share[share > 0], 0.1)
    assert np.allclose(w, np.clip(np.sqrt(share / ref), 1, refine.MAX_WEIGHT))
    assert w[6] == 1 and w.min() >= 1 and w.max() <= refine.MAX_WEIGHT and w[4] > w[2] > 1
    twins = np.array([0, 1, 2, 3, 4, 5, 1])  # vertex 6 a twin of 1: the faces welded, 6 takes 1's weight
    wt = refine.vertex_weights(p, faces, twins)
    assert wt[6] == wt[1] and np.array_equal(refine.vertex_weights(p, faces, np.arange(7)), w)
    assert np.array_equal(refine.vertex_weights(np.zeros((7, 3)), faces), np.ones(7))  # no area at all


def test_local_frames_in_c_equal_their_reference_to_the_bit(creature):
    """Bit for bit, where an encoder and a decoder on different paths must pick the same
    tangent: a real mesh with its twins, and the odd cases (a face naming a vertex twice, a
    flat face, a vertex of no face, normals with two components of equal size, a NaN)."""
    seq, gv = creature
    conn = gv.connectivity
    positions = connectivity.sample(gv.frames[:5], conn.uv)
    assert _same_bits(refine.local_frames(positions, conn.faces, conn.twins),
                      refine.local_frames_reference(positions, conn.faces, conn.twins))  # fmt: skip
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 2, 0], [5, 5, 5], [0, 0, 1], [1, 0, 1],
                  [3, 3, 3], [3, 4, 2], [4, 2, 2]], np.float32)  # fmt: skip
    faces = np.array([[0, 1, 2], [1, 3, 2], [0, 0, 1], [0, 3, 4], [1, 2, 6], [6, 7, 1], [2, 1, 1], [8, 9, 10]])
    assert np.ptp(np.abs(refine._normals(p[None], faces)[1:, 8, 0])) == 0  # (-2, -1, -1): y and z tie
    rng = np.random.default_rng(3)
    frames = np.stack([p, p + rng.normal(0, 0.1, p.shape).astype(np.float32), p * 2, p, p])
    frames[4, 7] = np.nan
    a, b = refine.local_frames(frames, faces), refine.local_frames_reference(frames, faces)
    assert np.array_equal(a, b, equal_nan=True)
    assert _same_bits(a[:4], b[:4])
    assert np.array_equal(a[:, 5], np.broadcast_to(np.eye(3), (5, 3, 3)))  # vertex 5 has no face: x, y, z
    with pytest.raises(ValueError):
        refine.local_frames(frames, np.array([[0, 1, len(p)]]))  # a vertex the positions do not have
    with pytest.raises(ValueError):
        refine.local_frames(frames, np.array([[0, -1, 2]]))
    for first, count in ((0, 2), (2, 3), (4, 1), (5, 0)):  # a few frames: the same floats, tangents of the middle frame
        assert _same_bits(refine.local_frames(frames, faces, None, first, count), a[first : first + count])
    twins_full = refine.local_frames(positions, conn.faces, conn.twins)
    assert _same_bits(refine.local_frames(positions, conn.faces, conn.twins, 3, 2), twins_full[3:5])
    for first, count in ((-1, 2), (4, 2), (0, 6)):
        with pytest.raises(ValueError):
            refine.local_frames(frames, faces, None, first, count)


def test_decoding_the_refinement_a_few_frames_at_a_time_gives_the_same_floats(encoded):
    _, f = encoded
    h = f.header
    dec = ClipDecoder(h, NumpyTransform())
    head = h.heads[0]
    at = connectivity.sample(dec.decode_gof(0, f.payload(0, head))[0], h.source.uv)
    n = h.gof_frames(0)
    assert n > refine.FRAMES_AT_ONCE  # several pieces
    layout = refine.Layout.for_uv(h.source.uv, h.source.twins)
    basis = clip.synthesis(h, n)
    tail = f.payload(0)[head:]
    whole = refine.decode(
        tail, n, layout, h.refine_step, basis, refine.local_frames(at, h.source.faces, h.source.twins)
    )
    assert _same_bits(
        refine.decode_at(tail, n, layout, h.refine_step, basis, at, h.source.faces, h.source.twins), whole
    )


def test_the_residual_back_in_xyz_in_c_equals_its_reference_to_the_bit():
    rng = np.random.default_rng(4)
    frames = rng.normal(0, 1, (4, 50, 3, 3)).astype(np.float32)
    c = rng.normal(0, 1e-3, (3, 4, 50))
    out = np.empty((4, 50, 3), np.float32)
    _vertices.to_xyz(frames, 4, c, out)
    assert _same_bits(out, refine.to_xyz_reference(frames, c))
    with pytest.raises(ValueError):
        _vertices.to_xyz(frames, 4, c[:, :3], out)  # c's size does not match


def test_every_prefix_decodes_with_falling_error_to_the_precision(encoded):
    seq, f = encoded
    h = f.header
    dec = ClipDecoder(h, NumpyTransform())
    tolerance = h.diagonal / 2**14
    for k, g in enumerate(f.gofs):
        src = seq.vertices[k * h.gof_size : k * h.gof_size + g.frames]
        head = h.heads[k]
        assert 0 < head < g.length  # a refinement follows the geometry video
        cuts = sorted({0, 1, head // 2, head, head + 1, *np.linspace(head, g.length, 12).astype(int)[1:]})
        cuts += [b for b, _ in g.breakpoints]
        errors, along = [], refine.SurfaceError(src, h.source.faces, h.source.twins)
        for n in sorted(set(cuts)):
            pos, frames, _ = dec.decode_source(k, f.payload(k, n))
            assert pos.shape == src.shape and np.all(np.isfinite(pos))
            errors.append(float(np.mean((pos - src) ** 2)))
        assert all(b <= a * 1.01 + 1e-12 for a, b in zip(errors, errors[1:])), errors
        assert np.linalg.norm(pos - src, axis=-1).max() <= tolerance  # the full stream meets --precision
        # the index's errors are measured at the source vertices, along their normals
        for b, e in g.breakpoints[-3:]:
            assert e == pytest.approx(along(dec.decode_source(k, f.payload(k, b))[0]), rel=1e-3)


def test_a_stream_decodes_to_the_same_floats_on_numpy_and_opencl(encoded, cl_transform):
    """The refinement's local frames come from the decoded head: a last-bit difference there
    may turn a tangent a quarter turn, so every decoder must invert the transform to the bit
    (FORMAT.md, "GOF stream"). Encoded on numpy, decoded on each."""
    _, f = encoded
    h = f.header
    for k, g in enumerate(f.gofs):
        for n in (h.heads[k], (h.heads[k] + g.length) // 2, g.length):
            data = f.payload(k, n)
            a = ClipDecoder(h, NumpyTransform()).decode_source(k, data)[0]
            assert _same_bits(a, ClipDecoder(h, cl_transform).decode_source(k, data)[0])


def test_an_older_versions_connectivity_block_is_refused_and_its_grid_still_decodes(encoded, tmp_path):
    import dataclasses

    _, f = encoded
    h = f.header
    payloads = [f.payload(k) for k in range(h.gof_count)]
    old = dataclasses.replace(h, version=container.SOURCE_SINCE - 1)
    with pytest.raises(FormatError, match="re-encode"):
        container.validate_header(old)
    data = bytearray(f.path.read_bytes())
    data[8:10] = old.version.to_bytes(2, "little")  # as an older geovideo wrote it: its CRC over the new version
    L = container.header_length(bytes(data[: container.HEADER.size]))
    data[L - 4 : L] = container.CRC.pack(zlib.crc32(bytes(data[: L - 4])))
    (tmp_path / "v2.gvs").write_bytes(bytes(data))
    with pytest.raises(FormatError, match="re-encode"):
        GvsFile(tmp_path / "v2.gvs")
    heads = [p[:n] for p, n in zip(payloads, h.heads)]  # the geometry videos alone: a file without a source block
    bare = dataclasses.replace(old, connectivity=b"", refine_step=0.0, heads=())
    path = tmp_path / "bare.gvs"
    path.write_bytes(
        container.pack(bare, heads, [[b for b in g.breakpoints if b[0] <= n] for g, n in zip(f.gofs, h.heads)])
    )
    g = GvsFile(path)
    assert g.header.version == container.SOURCE_SINCE - 1 and g.header.source is None
    want = ClipDecoder(h, NumpyTransform()).decode_gof(0, heads[0])[0]
    assert _same_bits(ClipDecoder(g.header, NumpyTransform()).decode_gof(0, g.payload(0))[0], want)


def test_the_decoded_source_mesh_is_closed_where_the_source_is(encoded):
    seq, f = encoded
    assert _boundary_edges(seq.faces) == 0
    assert np.array_equal(f.header.source.faces, connectivity.canonical(seq.faces)[0])
    assert _boundary_edges(f.header.source.faces) == 0  # one position per vertex: no seam to open
    from geovideo.player.cli import main

    for bpv in (2.0, 8.0):  # what a user gets on disk, read back: closed at every rate
        out = f.path.parent / f"obj-{bpv:g}"
        assert main(["decode", str(f.path), "-o", str(out), "--bpv", str(bpv), "--backend", "numpy"]) == 0
        v, faces = mesh.read_obj(out / "frame_0003.obj")
        assert v.shape == seq.vertices.shape[1:] and _boundary_edges(faces) == 0


def test_corrupt_connectivity_in_a_file_is_rejected(encoded, tmp_path):
    _, f = encoded
    data = bytearray(open(f.path, "rb").read())
    L = f.index_bytes
    start = data.index(f.header.connectivity[:64])
    data[start + 30 : start + 60] = bytes(30)  # inside the lzma streams
    data[L - 4 : L] = struct.pack("<I", zlib.crc32(bytes(data[: L - 4])))
    path = tmp_path / "bad.gvs"
    path.write_bytes(bytes(data))
    with pytest.raises(FormatError, match="connectivity block"):
        GvsFile(path)


def test_a_head_longer_than_its_gof_is_rejected(encoded, tmp_path):
    _, f = encoded
    h = f.header
    data = bytearray(open(f.path, "rb").read())
    L = f.index_bytes
    at = data.index(struct.pack("<Id", len(h.connectivity), h.refine_step)) + container.SOURCE_FIXED.size
    data[at : at + 4] = struct.pack("<I", f.gofs[0].length + 1)
    data[L - 4 : L] = struct.pack("<I", zlib.crc32(bytes(data[: L - 4])))
    path = tmp_path / "bad.gvs"
    path.write_bytes(bytes(data))
    with pytest.raises(FormatError, match="longer than its payload"):
        GvsFile(path)


def test_without_refinement_the_file_is_the_geometry_video_plus_connectivity(creature):
    _, gv = creature
    plain = encoder.encode_clip(gv.frames, vertices=gv.vertices, gof_size=8, transform=NumpyTransform())
    data = encoder.encode_clip(
        gv.frames, vertices=gv.vertices, gof_size=8, transform=NumpyTransform(),
        source=encoder.Source(gv.connectivity, gv.positions, None),
    )  # fmt: skip
    h, gofs = container.parse(data, len(data))
    h0, gofs0 = container.parse(plain, len(plain))
    assert h.refine_step == 0 and list(h.heads) == [g.length for g in gofs]
    assert [g.length for g in gofs] == [g.length for g in gofs0]
    with pytest.raises(ValueError, match="no connectivity"):
        ClipDecoder(h0, NumpyTransform()).decode_source(0, b"")


def test_the_shader_draws_the_decoded_positions(encoded):
    """shaders/source_mesh.vert's positions, read back by transform feedback, are those of
    ClipDecoder.decode_source (geometry image samples plus the refinement)."""
    try:
        from geovideo.player import render

        ctx = render.headless_context()
    except Exception as e:
        pytest.skip(f"no headless OpenGL: {e}")
    _, f = encoded
    pos = ClipDecoder(f.header, NumpyTransform()).decode_source(0, f.payload(0))[0]
    fbo = ctx.simple_framebuffer((4, 4))  # transform feedback needs a complete framebuffer bound
    fbo.use()
    prog = ctx.program(vertex_shader=render.shader("source_mesh.vert"), varyings=["eye_position"])
    prog["view"].write(np.eye(4, dtype="f4").tobytes())
    prog["projection"].write(np.eye(4, dtype="f4").tobytes())
    vbo = ctx.buffer(np.ascontiguousarray(pos[2], "f4").tobytes())
    vao = ctx.vertex_array(prog, [(vbo, "3f", "position")])
    out = ctx.buffer(reserve=pos.shape[1] * 12)
    vao.transform(out, vertices=pos.shape[1])
    got = np.frombuffer(out.read(), "f4").reshape(-1, 3)
    assert np.array_equal(got, pos[2])
    for obj in (vao, out, vbo, prog, fbo):
        obj.release()


def test_the_pipeline_carries_the_refinement_past_the_head(encoded):
    from geovideo.player.pipeline import DecodePipeline

    _, f = encoded
    h = f.header
    with DecodePipeline(h, [g.length for g in f.gofs], NumpyTransform(), steps=(), mesh="source") as p:
        p.add(0, f.payload(0, h.heads[0]))
        dec = ClipDecoder(h, NumpyTransform())
        d = p.wait_for(0, h.heads[0])
        assert d is not None and d.frames is None and d.faces is None  # the vertices alone, not the frames
        head = dec.decode_source(0, f.payload(0, h.heads[0]))[0]
        assert np.array_equal(d.positions, head)  # the geometry video alone, sampled
        p.add(0, f.payload(0)[h.heads[0] :])
        d = p.wait_for(0, f.gofs[0].length)
        assert d.positions.shape == (h.gof_frames(0), h.vertices, 3) and d.count == h.gof_frames(0)
        assert np.array_equal(d.positions, dec.decode_source(0, f.payload(0))[0])
        assert not np.array_equal(d.positions, head)  # refined


def test_for_the_grid_the_pipeline_decodes_the_geometry_video_alone(encoded):
    """Past the head the refinement is the source vertices': the grid gets the video's own
    frames, post-processed, and its index buffer; switching mesh decodes the GOF again."""
    from geovideo.player.pipeline import DecodePipeline

    _, f = encoded
    h = f.header
    steps = ("stitch",)
    with DecodePipeline(h, [g.length for g in f.gofs], NumpyTransform(), steps=steps, mesh="grid") as p:
        p.add(0, f.payload(0))
        d = p.wait_for(0, f.gofs[0].length)
        assert d.mesh == "grid" and d.positions is None and d.faces is not None
        proc = post.processor(h, steps, NumpyTransform())
        video, _ = ClipDecoder(h, NumpyTransform()).decode_gof(0, f.payload(0), proc)
        assert np.array_equal(d.frames, video)
        p.set_mesh("source")
        deadline = time.monotonic() + 30
        while (p.best(0) is None or p.best(0).mesh != "source") and time.monotonic() < deadline:
            time.sleep(0.01)
        d = p.best(0)
        assert d.mesh == "source" and d.positions is not None and d.frames is None and d.faces is None
        with pytest.raises(ValueError):
            p.set_mesh("quads")


def test_headless_play_draws_the_source_mesh(encoded, tmp_path):
    try:
        from geovideo.player import play, render

        render.headless_context()
    except Exception as e:
        pytest.skip(f"no headless OpenGL: {e}")
    _, f = encoded
    images = {}
    for mesh_kind in ("source", "grid"):
        out = tmp_path / mesh_kind
        stats = play.play(str(f.path), out, 3, steps=(), transform=NumpyTransform(), width=96, height=72,
                          mesh=mesh_kind)  # fmt: skip
        assert stats.frames == 3
        from PIL import Image

        images[mesh_kind] = np.asarray(Image.open(out / "frame_0002.png")).astype(int)
    background = np.round(np.array([0.1, 0.1, 0.12]) * 255)
    for img in images.values():
        assert 0.05 < np.mean(np.abs(img - background).max(axis=2) > 30) < 0.9
    # the same creature from the same camera: the silhouettes nearly agree
    masks = [np.abs(img - background).max(axis=2) > 30 for img in images.values()]
    assert np.mean(masks[0] != masks[1]) < 0.05
    with pytest.raises(ValueError, match="no connectivity"):
        play.pick_mesh(dataclass_replace(f.header, connectivity=b""), "source")


def dataclass_replace(h, **kw):
    import dataclasses

    return dataclasses.replace(h, **kw)


def test_max_bpv_counts_the_connectivity_and_the_refinement(creature):
    _, gv = creature
    cap = 6.0
    data = encoder.encode_clip(
        gv.frames, vertices=gv.vertices, gof_size=8, transform=NumpyTransform(), max_bpv=cap,
        source=encoder.Source(gv.connectivity, gv.positions, 16),
    )  # fmt: skip
    assert container.bits_per_vertex(len(data), gv.vertices, gv.frames.shape[0]) <= cap
    h, gofs = container.parse(data, len(data))
    assert all(0 < head <= g.length for head, g in zip(h.heads, gofs))


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_random_mutations_of_a_file_with_a_source_block(encoded, data):
    """FormatError, or a file whose source mesh decodes (wrongly) to finite positions."""
    _, f = encoded
    b = bytearray(open(f.path, "rb").read())
    L = f.index_bytes
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, L - 5))  # inside the header and index, CRC fixed after
        b[i] = data.draw(st.integers(0, 255))
    b[L - 4 : L] = struct.pack("<I", zlib.crc32(bytes(b[: L - 4])))
    try:
        h, gofs = container.parse(bytes(b), len(b))
    except FormatError:
        return
    if not h.connectivity:
        return
    dec = ClipDecoder(h, NumpyTransform())
    for k, g in enumerate(gofs[:1]):
        try:
            pos, _, _ = dec.decode_source(k, bytes(b[g.offset : g.offset + g.length]))
        except FormatError:
            continue
        assert pos.shape == (g.frames, h.vertices, 3) and np.all(np.isfinite(pos))


def test_speck_reports_each_blocks_error_at_each_plane():
    """The C coder's per-block squared errors (the refinement's per-component errors) against
    each block reconstructed as its decoder does it, plane by plane, in numpy."""
    from geovideo.codec import speck

    rng = np.random.default_rng(3)
    values = (rng.laplace(size=(3, 4, 17, 9)) * np.array([40.0, 5.0, 1.0])[:, None, None, None]).astype(np.float32)
    data, points = speck.encode(values)
    a = np.abs(values.reshape(3, -1).astype(np.float64))
    assert len(points) == data[0] > 1
    for i, p in enumerate(points):
        T = 2.0 ** (data[0] - 1 - i)
        rec = np.where(a >= T, np.floor(a / T) * T + (0.5 + speck.BIAS) * T, 0.0)
        want = np.sum((a - rec) ** 2, axis=1)
        assert np.allclose(p.block_sqerr, want, rtol=1e-6, atol=1e-9)
        assert p.sqerr == pytest.approx(sum(p.block_sqerr), rel=1e-9)


def test_an_obj_with_vt_round_trips_through_a_decode(tmp_path):
    """vt read in the same pass as the mesh (quads split into the same fans), written back."""
    obj = tmp_path / "quad.obj"
    obj.write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 0.5 1\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5 0.5\n"
        "f 1/1 4/4 3/3 2/2\nf 1/1 2/2 5/5\nf 2/2 3/3 5/5\nf 3/3 4/4 5/5\nf 4/4 1/1 5/5\n"
    )
    seq = mesh.load(obj)
    assert seq.faces.shape == (6, 3) and np.array_equal(seq.corner_texcoords, seq.faces)  # vt i sits at vertex i
    assert np.allclose(seq.texcoords[4], [0.5, 0.5])
    out = tmp_path / "back.obj"
    mesh.write_obj(out, seq.vertices[0], seq.faces, seq.texcoords, seq.corner_texcoords)
    v, f, (tc, ct) = mesh.read_textured_obj(out)
    assert np.array_equal(f, seq.faces) and np.array_equal(ct, seq.corner_texcoords)
    assert np.array_equal(tc, seq.texcoords)
    (tmp_path / "repeats.obj").write_text(  # triangles written as quads that repeat a corner, as some exporters do
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\n"
        "f 1/1 2/2 3/3 3/3\nf 2/2 2/2 4/4 3/3\nf 1/1 1/1 2/2 2/2\n"
    )
    v, f, (tc, ct) = mesh.read_textured_obj(tmp_path / "repeats.obj")
    assert f.tolist() == [[0, 1, 2], [1, 3, 2], [0, 0, 1], [0, 1, 1]]  # the last has two corners: kept, and refused
    assert np.array_equal(ct, f)
    (tmp_path / "partial.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2 3\n")
    assert mesh.load(tmp_path / "partial.obj").texcoords is None  # not every corner has a vt


def test_faces_wound_against_their_neighbours_are_coded_turned_and_written_back(tmp_path):
    """A source whose faces are not all wound one way converts to the same geometry video
    as its consistent twin; the block says which faces turned, and a decode writes them
    (and their vt corners) as the source had them."""
    v, f = synthetic.creature(4, 2)
    V = v.shape[1]
    rng = np.random.default_rng(3)
    odd = rng.random(len(f)) < 0.1
    wound = f.copy()
    wound[odd] = wound[odd][:, [0, 2, 1]]
    tc = rng.random((V, 2)).astype(np.float32)
    seq = mesh.Sequence(v.astype(np.float32), wound, texcoords=tc, corner_texcoords=wound.copy())
    said = []
    gv = geometry_video.convert(seq, 32, progress=said.append)
    assert any(f"{odd.sum()} faces are wound against their neighbours" in s for s in said)
    plain = geometry_video.convert(mesh.Sequence(v.astype(np.float32), f), 32)
    assert np.array_equal(gv.frames, plain.frames) and np.array_equal(gv.connectivity.uv, plain.connectivity.uv)
    back = connectivity.unpack(connectivity.pack(gv.connectivity), V, 32)
    faces, corners = back.as_given()
    want, want_corners = connectivity.canonical(wound, wound)
    got, got_corners = connectivity.canonical(faces, corners)
    assert np.array_equal(got, want) and np.array_equal(got_corners, want_corners)
    data = encoder.encode_clip(gv.frames, V, source=encoder.Source(gv.connectivity, gv.positions))
    path = tmp_path / "wound.gvs"
    path.write_bytes(data)
    f_ = container.GvsFile(path)
    decode.save(decode.decode_file(f_, decode.cuts(f_), True), tmp_path / "out", "obj", f_.header)
    out = mesh.load(tmp_path / "out")
    assert np.array_equal(connectivity.canonical(out.faces)[0], want)
    block = connectivity.pack(gv.connectivity)
    fixed = connectivity.FIXED.unpack_from(block)
    assert fixed[5] & 8  # the flag; its stream is the last (no charts here): a stream of no turned face
    parts = fixed[6]
    lengths = list(struct.unpack_from(f"<{parts}I", block, connectivity.FIXED.size))
    start = len(block) - lengths[-1]
    none = packing.deflate(bytes((len(f) + 7) // 8))
    bad = block[: connectivity.FIXED.size] + struct.pack(f"<{parts}I", *lengths[:-1], len(none))
    bad += block[connectivity.FIXED.size + 4 * parts : start] + none
    with pytest.raises(FormatError, match="turned faces"):
        connectivity.unpack(bad, V, 32)


def test_breakpoint_rms_is_measured_per_gof_and_falls_with_the_bytes(encoded):
    from geovideo.codec.eval import evaluate, metrics

    seq, gvs = encoded
    tables = evaluate.breakpoint_rms(seq, gvs, samples=500, transform=NumpyTransform())
    assert len(tables) == len(gvs.gofs)
    for g, table in zip(gvs.gofs, tables):
        assert [b for b, _ in table] == sorted({b for b, _ in g.breakpoints})
        rms = [r for _, r in table]
        assert rms[-1] < 0.05 * rms[0] and all(np.isfinite(rms))
    k, (b, r) = 1, tables[1][len(tables[1]) // 2]
    pos, _, _ = clip.ClipDecoder(gvs.header, NumpyTransform()).decode_source(k, gvs.payload(k, b))
    first = k * gvs.header.gof_size
    again = np.mean([metrics.surface_rms(seq.vertices[first + t], seq.faces, p, seq.faces, 500).rms
                     for t, p in enumerate(pos.astype(np.float64))])  # fmt: skip
    assert again == pytest.approx(r, rel=1e-6)  # the table holds what a decode of those bytes measures


@pytest.mark.parametrize("side", [False, True], ids=["plain", "limits"])
def test_workers_write_the_same_bytes(creature, side):
    """Threads share out the GOFs and the refinement candidates; the file, with side
    information its smoothing limits too, does not change."""
    _, gv = creature
    encode = lambda workers: encoder.encode_clip(  # noqa: E731
        gv.frames, vertices=gv.vertices, gof_size=8, transform=NumpyTransform(), workers=workers,
        source=encoder.Source(gv.connectivity, gv.positions, 14),
        side=post.side_info(gv.frames, gv.features) if side else None,
    )  # fmt: skip
    assert encode(3) == encode(1)
    with pytest.raises(ValueError, match="workers"):
        encode(0)


def _refined(gv) -> bytes:
    """``gv``'s file with its source mesh at precision 16, in 8-frame GOFs."""
    return encoder.encode_clip(gv.frames, vertices=gv.vertices, gof_size=8, transform=NumpyTransform(),
                               source=encoder.Source(gv.connectivity, gv.positions, 16))  # fmt: skip


def test_candidates_coded_to_the_highest_rate_choose_what_whole_ones_would(creature, monkeypatch):
    """The refinement's candidates are coded only as far as their score looks (HIGHEST_BPV):
    the file is the one their whole streams give, and some were cut."""
    _, gv = creature
    real, limits, longer = refine.encode, [], []

    def whole(residual, layout, step, basis, frames, max_bytes=None, weights=None):
        limits.append(max_bytes)
        tail = real(residual, layout, step, basis, frames, None, weights)
        longer.append(max_bytes is not None and len(tail[0]) > max_bytes)
        return tail

    cut = _refined(gv)
    monkeypatch.setattr(refine, "encode", whole)
    assert _refined(gv) == cut
    assert any(b is not None for b in limits)  # the cut ones, here coded whole
    assert any(longer)  # and a cut one was shorter than its whole stream


def test_the_head_search_finds_the_head_that_trying_every_one_finds(creature, monkeypatch):
    """Candidates tried every SEARCH_STEP-th and then around the best: the file of trying them
    all, from fewer tries."""
    _, gv = creature
    real, tried = refine.encode, []

    def counted(*args, **kw):
        tried.append(1)
        return real(*args, **kw)

    monkeypatch.setattr(refine, "encode", counted)
    searched, searches = _refined(gv), len(tried)
    monkeypatch.setattr(encoder, "SEARCH_STEP", 1)
    tried.clear()
    assert _refined(gv) == searched
    assert searches < len(tried)


def test_vertices_in_no_face_keep_their_order_and_reach_their_place(creature, tmp_path):
    """A vertex in no face (an exporter's leftover) samples the geometry video at the nearest
    vertex that is in one, and the refinement carries it to its own place: the mesh keeps
    every vertex in order, faces unchanged, the full stream within the precision."""
    seq, _ = creature
    v, f = seq.vertices, seq.faces
    T = len(v)
    stray = np.stack([v[:, 0] + [0.5, 0, 0], v[:, 5]], axis=1)  # one apart, one on vertex 5 in every frame (a twin)
    mover = (np.linspace(0, 0.3, T)[:, None] * [[0, 1, 0]] + v[:, 7])[:, None]  # near vertex 7, moving on its own
    vertices = np.concatenate([stray[:, :1], v, stray[:, 1:], mover], axis=1)  # one loose vertex before the rest
    faces = f + 1
    said = []
    mesh.validate(mesh.Sequence(vertices, faces), warn=said.append)
    assert any("3 vertices are in no face (1, 644, 645)" in s for s in said), said
    gv = geometry_video.convert(mesh.Sequence(vertices, faces), 32, cut_rounds=2)
    conn = gv.connectivity
    assert np.allclose(conn.uv[644], conn.uv[8])  # the mover samples at its nearest vertex (7, now 8)
    data = encoder.encode_clip(gv.frames, vertices=gv.vertices, gof_size=8, transform=NumpyTransform(),
                               source=encoder.Source(conn, gv.positions, 14))  # fmt: skip
    path = tmp_path / "loose.gvs"
    path.write_bytes(data)
    g = GvsFile(path)
    h = g.header
    assert np.array_equal(h.source.faces, connectivity.canonical(faces)[0])
    dec = ClipDecoder(h, NumpyTransform())
    for k in range(h.gof_count):
        pos, _, _ = dec.decode_source(k, g.payload(k))
        src = vertices[k * h.gof_size : k * h.gof_size + len(pos)]
        assert np.linalg.norm(pos - src, axis=-1).max() <= h.diagonal / 2**14
    with pytest.raises(MeshError, match="1000 vertices for 4 faces: a source mesh has at most three per face"):
        mesh.validate(mesh.Sequence(np.zeros((1, 1000, 3)) + np.arange(3000.0).reshape(1, 1000, 3), f[:4]))


def test_a_clip_far_from_the_origin_keeps_its_precision(creature, tmp_path, capsys):
    """A clip far from 0 (world coordinates) is measured from its first frame's centre, kept
    in float64 in the header: the full stream meets the precision as at 0, and every output
    holds the source's own coordinates (the OBJ with the digits that needs, PLY and npz in
    double precision). Centred as before, float32 alone would round its coordinates by more
    than the precision asked for."""
    seq, _ = creature
    offset = np.array([3.0e6, -2.0e6, 1.0e6])  # float32's step there is 0.25: 5% of the clip's size
    far = mesh.Sequence(seq.vertices + offset, seq.faces)
    said = []
    gv = geometry_video.convert(far, 32, cut_rounds=2, progress=said.append)
    assert any("measured from its first frame's centre" in s for s in said)
    assert np.abs(gv.origin - offset).max() < 2 and np.abs(np.asarray(gv.frames)).max() < 5
    clip_file = tmp_path / "far.npz"
    geometry_video.save(clip_file, gv)
    assert np.array_equal(geometry_video.load(clip_file).origin, gv.origin)  # float64, exactly
    data = encoder.encode_clip(gv.frames, vertices=gv.vertices, gof_size=8, transform=NumpyTransform(),
                               source=encoder.Source(gv.connectivity, gv.positions, 14), origin=gv.origin)  # fmt: skip
    path = tmp_path / "far.gvs"
    path.write_bytes(data)
    g = GvsFile(path)
    assert g.header.origin == tuple(gv.origin)
    d = decode.decode_file(g, decode.cuts(g), True, transform=NumpyTransform())
    bound = g.header.diagonal / 2**14
    assert np.linalg.norm(d.absolute() - far.vertices, axis=-1).max() <= bound
    assert np.abs(d.positions).max() < 5  # the decoder's own arithmetic stays near 0
    decode.save(d, tmp_path / "obj", "obj", g.header)
    decode.save(d, tmp_path / "ply", "ply", g.header)
    for kind in ("obj", "ply"):
        back = mesh.load(tmp_path / kind)
        assert np.linalg.norm(back.vertices - far.vertices, axis=-1).max() <= bound, kind
    decode.save(d, tmp_path / "out.npz", "npz", g.header)
    with np.load(tmp_path / "out.npz") as z:
        assert z["positions"].dtype == np.float64 and np.array_equal(z["positions"], d.absolute())
    near = geometry_video.convert(seq, 32, cut_rounds=2)
    assert not np.any(near.origin)  # a clip around 0 keeps its coordinates, and its files their bytes
    # what convert reports of the remeshing error: the far frames measured from their origin
    near_err = metrics.remeshing_error(seq, near.frames, np.array([0]), 2000)[0].rms
    capsys.readouterr()
    commands._report_remeshing(far, gv, 1)
    reported = float(capsys.readouterr().err.split("mean ")[1].split(",")[0])
    assert reported == pytest.approx(near_err, rel=0.05)


def resealed(body: bytes) -> bytes:
    """A header and index ``body`` (without its CRC) with the CRC that makes it read."""
    return body + struct.pack("<I", zlib.crc32(body))


def test_the_origin_is_checked_on_reading(encoded):
    """The origin block: present exactly when the flag says, finite, never (0, 0, 0)."""
    _, f = encoded
    h = f.header
    index = container.pack_index(h, [g.length for g in f.gofs], [list(g.breakpoints) for g in f.gofs])
    assert container.parse(index)[0].origin == (0.0, 0.0, 0.0)  # no flag, no block: as every earlier file
    moved = container.pack_index(dataclasses.replace(h, origin=(1e9, 0.0, -2.5)), [g.length for g in f.gofs],
                                 [list(g.breakpoints) for g in f.gofs])  # fmt: skip
    assert len(moved) == len(index) + container.ORIGIN.size
    assert container.parse(moved)[0].origin == (1e9, 0.0, -2.5)

    body = moved[:-4]
    at = len(body) - container.ORIGIN.size
    for value, message in ((float("nan"), "origin"), (1e300, "origin")):
        bad = body[:at] + struct.pack("<3d", value, 0, 0)
        with pytest.raises(FormatError, match=message):
            container.parse(resealed(bad))
    with pytest.raises(FormatError, match=r"origin block holding \(0, 0, 0\)"):
        container.parse(resealed(body[:at] + bytes(24)))
    with pytest.raises(FormatError):  # the flag without the block
        container.parse(resealed(body[:at]))


def test_the_component_weights_are_written_for_a_refinement_and_checked_on_reading(creature, encoded):
    """A file with a refinement weights its KLT components as ``component_weights`` says, for
    each GOF length (8, and the last GOF's 4); a grid's file, one without a refinement, or one
    whose weights would all be 1, has none. A weight that is not finite or out of range, the
    block without the KLT, or the flag without the block is a ``FormatError``."""
    seq, f = encoded
    h = f.header
    assert h.temporal_weights == b"".join(encoder.component_weights(n).tobytes() for n in (8, 4))
    assert np.array_equal(np.frombuffer(h.weights(8), np.float32), encoder.component_weights(8).astype(np.float32))
    assert clip.gof_plan(h, 8).component_weights == h.weights(8)
    _, gv = creature
    for source in (None, encoder.Source(gv.connectivity, gv.positions, None)):
        data = encoder.encode_clip(gv.frames[:8], vertices=gv.vertices, gof_size=8, transform=NumpyTransform(),
                                   source=None if source is None else dataclasses.replace(source,
                                   positions=gv.positions[:8]))  # fmt: skip
        assert container.parse(data, len(data))[0].temporal_weights == b""
    one = encoder.encode_clip(gv.frames[:2], vertices=gv.vertices, gof_size=1, transform=NumpyTransform(),
                              source=encoder.Source(gv.connectivity, gv.positions[:2]))  # fmt: skip
    assert container.parse(one, len(one))[0].temporal_weights == b""  # one-frame GOFs: every weight would be 1

    lengths, points = [g.length for g in f.gofs], [list(g.breakpoints) for g in f.gofs]
    index = container.pack_index(h, lengths, points)
    plain = container.pack_index(dataclasses.replace(h, temporal_weights=b""), lengths, points)
    assert len(index) == len(plain) + 2 * (8 + 4) and container.parse(plain)[0].temporal_weights == b""
    body = index[:-4]
    at = len(body) - 2 * (8 + 4)  # the weights end the index: this file has no origin

    for value in (np.nan, 0.0, -1.0, 1000.0):
        bad = body[:at] + np.float16(value).tobytes() + body[at + 2 :]
        with pytest.raises(FormatError, match="component weight"):
            container.parse(resealed(bad))
    with pytest.raises(FormatError):  # the flag without the block
        container.parse(resealed(body[:at]))
    with pytest.raises(FormatError, match="without the KLT"):
        container.pack_index(dataclasses.replace(h, temporal_filter="haar", temporal_basis=b""), lengths, points)


def test_an_obj_written_at_a_high_precision_keeps_it(creature, tmp_path):
    """The OBJ writer's digits follow the file's precision: at 24 bits (float32's), seven significant
    digits would round the creature's coordinates by more than the bound."""
    seq, gv = creature
    data = encoder.encode_clip(gv.frames, vertices=gv.vertices, gof_size=8, transform=NumpyTransform(),
                               source=encoder.Source(gv.connectivity, gv.positions, 24))  # fmt: skip
    path = tmp_path / "fine.gvs"
    path.write_bytes(data)
    g = GvsFile(path)
    assert decode.obj_digits(g.header) > 7
    decode.save(
        decode.decode_file(g, decode.cuts(g), True, transform=NumpyTransform()), tmp_path / "o", "obj", g.header
    )
    back = mesh.load(tmp_path / "o")
    assert np.linalg.norm(back.vertices - seq.vertices, axis=-1).max() <= g.header.diagonal / 2**24


def _pinched(v: np.ndarray, f: np.ndarray, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
    """``v (T, V, 3)``, ``f`` with vertex ``b`` merged into ``a`` (moved to it in every frame)
    and the vertices after ``b`` renumbered: a surface pinched at ``a``."""
    keep = np.ones(v.shape[1], bool)
    keep[b] = False
    index = np.cumsum(keep) - 1
    index[b] = index[a]
    return v[:, keep], index[f]


@pytest.mark.parametrize("kind", ["touching parts", "pinched sheet", "fin", "duplicated face"])
def test_a_vertex_where_fans_of_faces_meet_is_coded_and_decodes_as_one(kind, tmp_path):
    """A non-manifold vertex (two spheres touching at a point, one sphere pinched so that two
    of its points are one, a fin: a third face on an edge, or a face given twice) is
    parametrized as one vertex per fan and comes back as the source's: faces and order as
    given, the full stream within the precision, each edge of the closed source in two faces."""
    v, f = synthetic.creature(8, 2)
    if kind == "duplicated face":
        vertices, faces = v, np.concatenate([f, f[10:11]])
    elif kind == "fin":
        a, b, c = f[10]
        apex = (v[:, a] + v[:, b]) / 2 + [0.0, 0.0, 0.3]
        vertices, faces = np.concatenate([v, apex[:, None]], axis=1), np.concatenate([f, [[b, a, v.shape[1]]]])
    elif kind == "touching parts":
        far = int(np.argmax(np.linalg.norm(v[0] - v[0, 0], axis=1)))
        twin = v + (v[:, :1] - v[:, far : far + 1]) + [0.0, 0.0, 0.0]  # its far point on vertex 0, in every frame
        both = np.concatenate([v, twin], axis=1)
        vertices, faces = _pinched(both, np.concatenate([f, f + v.shape[1]]), 0, v.shape[1] + far)
    else:
        far = int(np.argmax(np.linalg.norm(v[0] - v[0, 0], axis=1)))
        moved = v.copy()
        moved[:, far] = moved[:, 0]  # squeezed until the two points are one
        vertices, faces = _pinched(moved, f, 0, far)
    said = []
    gv = geometry_video.convert(mesh.Sequence(vertices, faces), 32, cut_rounds=2, progress=said.append)
    joints = {"fin": "2 non-manifold vertices", "duplicated face": "3 non-manifold vertices"}.get(
        kind, "1 non-manifold vertex (1)"
    )
    assert any(joints in m and "where parts or sheets of faces meet" in m for m in said), said
    data = encoder.encode_clip(gv.frames, vertices=gv.vertices, transform=NumpyTransform(),
                               source=encoder.Source(gv.connectivity, gv.positions, 14), origin=gv.origin)  # fmt: skip
    path = tmp_path / "pinched.gvs"
    path.write_bytes(data)
    g = GvsFile(path)
    assert g.header.vertices == vertices.shape[1]
    assert np.array_equal(g.header.source.faces, connectivity.canonical(faces)[0])
    d = decode.decode_file(g, decode.cuts(g), True, transform=NumpyTransform())
    assert np.linalg.norm(d.positions - vertices, axis=-1).max() <= g.header.diagonal / 2**14
    closed = g.header.source.faces
    if kind == "fin":  # the sphere without its fin
        closed = closed[~(closed == v.shape[1]).any(axis=1)]
    if kind == "duplicated face":  # the sphere, once
        closed = np.unique(closed, axis=0)
    assert _boundary_edges(closed) == 0


def test_faces_that_name_a_vertex_twice_are_kept_out_of_the_video_and_decoded_as_given(tmp_path):
    """An exporter's ``f 1 1 2``: no triangle, so the geometry video is made without it, and
    the block's collapsed-faces stream brings it back in place (vt corners and turned bits
    count it like any face); a stream that holds a proper triangle is a ``FormatError``."""
    v, f = synthetic.creature(6, 2)
    V = v.shape[1]
    odd = np.array([[0, 0, 5], [7, 3, 3], [9, 4, 9]])
    wound = f.copy()
    wound[::9] = wound[::9][:, [0, 2, 1]]  # and some wound the other way
    faces = np.concatenate([wound[:40], odd[:1], wound[40:], odd[1:]])
    tc = np.random.default_rng(1).random((V, 2)).astype(np.float32)
    said = []
    seq = mesh.Sequence(v, faces, texcoords=tc, corner_texcoords=faces.copy())
    gv = geometry_video.convert(seq, 32, cut_rounds=2, progress=said.append)
    assert any("3 faces name a vertex twice (face 41 first)" in m for m in said), said
    plain = geometry_video.convert(mesh.Sequence(v, f), 32, cut_rounds=2)
    assert np.array_equal(np.asarray(gv.frames), np.asarray(plain.frames))  # the same surface
    block = connectivity.pack(gv.connectivity)
    back = connectivity.unpack(block, V, 32)
    want, want_corners = connectivity.canonical(faces, faces)
    got, got_corners = connectivity.canonical(*back.as_given())  # as the source winds them
    assert np.array_equal(got, want) and np.array_equal(got_corners, want_corners)
    assert back.turned is not None and not back.turned[mesh.collapsed(back.faces)].any()
    data = encoder.encode_clip(gv.frames, vertices=V, transform=NumpyTransform(),
                               source=encoder.Source(gv.connectivity, gv.positions, 14))  # fmt: skip
    path = tmp_path / "twice.gvs"
    path.write_bytes(data)
    g = GvsFile(path)
    d = decode.decode_file(g, decode.cuts(g), True, transform=NumpyTransform())
    assert np.linalg.norm(d.positions - v, axis=-1).max() <= g.header.diagonal / 2**14
    decode.save(d, tmp_path / "out", "obj", g.header)
    out = mesh.files.read_textured_obj(tmp_path / "out" / "frame_0001.obj")
    assert np.array_equal(connectivity.canonical(out[1])[0], want)
    fixed = connectivity.FIXED.unpack_from(block)
    assert fixed[5] & 16
    parts = fixed[6]
    lengths = list(struct.unpack_from(f"<{parts}I", block, connectivity.FIXED.size))
    start = len(block) - lengths[-1]
    for D, rows in ((1, [[0, 2, 5]]), (len(faces), odd)):  # a proper triangle; as many as all the faces
        rows = np.asarray(rows)
        stream = connectivity.COUNT.pack(len(rows) if D == 1 else D) + packing.deflate(
            packing.pack_indices(rows.T, "plain")
        )
        bad = block[: connectivity.FIXED.size] + struct.pack(f"<{parts}I", *lengths[:-1], len(stream))
        bad += block[connectivity.FIXED.size + 4 * parts : start] + stream
        with pytest.raises(FormatError, match="collapsed faces"):
            connectivity.unpack(bad, V, 32)


def test_the_index_error_counts_what_the_surface_distance_sees():
    """Along the normals, each vertex by its share of the surface; a move along the surface is free."""
    xs, ys = np.meshgrid(np.arange(4.0), np.arange(4.0))
    flat = np.stack([xs.ravel(), ys.ravel(), np.zeros(16)], axis=1)[None].repeat(2, axis=0)  # two frames, z = 0
    faces = np.array([[i + 4 * j, i + 1 + 4 * j, i + 5 + 4 * j] for j in range(3) for i in range(3)]
                     + [[i + 4 * j, i + 5 + 4 * j, i + 4 + 4 * j] for j in range(3) for i in range(3)])  # fmt: skip
    error = refine.SurfaceError(flat, faces)
    assert error.shares.mean(axis=1) == pytest.approx([1.0, 1.0])
    assert error(flat + [0.3, -0.2, 0.0]) == pytest.approx(0.0, abs=1e-12)  # along the surface
    assert error(flat + [0.0, 0.0, 0.1]) == pytest.approx(0.01)  # along the normal: d^2
    one = flat.copy()
    one[:, 5, 2] = 0.1  # an inner vertex (six faces) against a corner one with a single face
    corner = flat.copy()
    corner[:, 3, 2] = 0.1
    assert error(one) > 5 * error(corner) > 0
    gone = np.zeros_like(flat)  # a frame collapsed to a point has no normal: its error counts per coordinate
    assert refine.SurfaceError(gone, faces)(gone + [0.3, 0.0, 0.0]) == pytest.approx(0.03)
