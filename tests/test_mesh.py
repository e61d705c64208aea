"""Loading, validating and writing mesh sequences: hand-written OBJ and PC2 files, every bad case."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geovideo.codec import mesh
from geovideo.codec.errors import MeshError
from geovideo.codec.mesh import synthetic

TETRA = """# a tetrahedron, outward faces
v 0 0 0
v 1 0 0
v 0 1 0
v 0 0 1
f 1 3 2
f 1 2 4
f 2 3 4
f 1 4 3
"""


def write(path, text):
    path.write_text(text)
    return path


def test_obj_plain_slashes_negative_and_polygons(tmp_path):
    v, f = mesh.read_obj(write(tmp_path / "t.obj", TETRA))
    assert v.shape == (4, 3) and f.tolist() == [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]
    text = "v 0 0 0\nv 1 0 0 1.0\nv 1 1 0\nv 0 1 0\nvt 0 0\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -4 -2 -1\n"
    v, f = mesh.read_obj(write(tmp_path / "q.obj", text))
    assert v.shape == (4, 3) and f.tolist() == [[0, 1, 2], [0, 2, 3], [0, 2, 3]]


def test_obj_relative_indices_count_back_from_their_own_line_and_tabs_separate(tmp_path):
    """A negative index counts back from the vertices (or vt) defined before its face line,
    not from the file's last: two objects each written with -3 -2 -1 are two triangles."""
    text = ("o a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf -3/-3 -2/-2 -1/-1\n"
            "o b\nv 5 0 0\nv 6 0 0\nv 5 1 0\nvt .5 .5\nvt 1 1\nvt 0 .5\nf -3/-3 -2/-2 -1/-1\n")  # fmt: skip
    v, f, (tc, corners) = mesh.read_textured_obj(write(tmp_path / "r.obj", text))
    assert v.shape == (6, 3) and f.tolist() == [[0, 1, 2], [3, 4, 5]] and corners.tolist() == f.tolist()
    v, f = mesh.read_obj(write(tmp_path / "t.obj", "v\t0 0 0\n  v 1\t0 0\n\tv 0 1 0\n f\t1 2 3\n"))
    assert v.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0]] and f.tolist() == [[0, 1, 2]]


@pytest.mark.parametrize(
    "text, message",
    [
        ("v 0 0\nf 1 1 1\n", "three numbers"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", "face 1 refers to a vertex outside 1..3"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", "face 1 has 2 vertices"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n", "not an integer"),
    ],
)
def test_bad_obj(tmp_path, text, message):
    with pytest.raises(MeshError, match=message):
        mesh.read_obj(write(tmp_path / "bad.obj", text))


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_random_mutations_of_a_ply_raise_mesh_error_or_read(tmp_path_factory, data):
    """A PLY is untrusted bytes: any change to one, header or body, gives its mesh or a
    ``MeshError``, never another exception."""
    v, f = synthetic.icosphere(1)
    path = tmp_path_factory.mktemp("ply") / "m.ply"
    mesh.write_ply(path, v, f)
    raw = bytearray(path.read_bytes())
    for _ in range(data.draw(st.integers(1, 4))):
        at = data.draw(st.integers(0, len(raw) - 1))
        kind = data.draw(st.sampled_from(["set", "cut", "insert"]))
        if kind == "set":
            raw[at] = data.draw(st.integers(0, 255))
        elif kind == "cut":
            del raw[at : at + data.draw(st.integers(1, 40))]
        else:
            raw[at:at] = data.draw(st.binary(min_size=1, max_size=8))
    path.write_bytes(bytes(raw))
    try:
        vertices, faces = mesh.read_ply(path)
    except MeshError:
        return
    assert vertices.shape[1] == 3 and (not len(faces) or (faces.min() >= 0 and faces.max() < len(vertices)))


def test_folder_in_natural_order_and_frame_checks(tmp_path):
    v, f = synthetic.icosphere(1)
    for k in (1, 2, 10):
        mesh.write_obj(tmp_path / f"f{k}.obj", v * k, f)
    seq = mesh.load(tmp_path)
    assert [n for n in seq.names] == ["f1.obj", "f2.obj", "f10.obj"]
    assert np.allclose(seq.vertices[2], v * 10, atol=1e-5)
    assert mesh.load(str(tmp_path / "f*.obj")).frames == 3
    mesh.write_obj(tmp_path / "f11.obj", v[:-1], f[~(f == len(v) - 1).any(1)])
    with pytest.raises(MeshError, match=r"frame 4 \(f11.obj\): 41 vertices, frame 1 has 42"):
        mesh.load(tmp_path)
    g = f.copy()
    g[0] = g[0, [1, 2, 0]]
    mesh.write_obj(tmp_path / "f11.obj", v, g[[1, 0, *range(2, len(g))]])
    with pytest.raises(MeshError, match="faces differ from frame 1"):
        mesh.load(tmp_path)
    with pytest.raises(MeshError, match="no OBJ or PLY files"):
        mesh.load(tmp_path / "nothing-*.obj")
    scans = tmp_path / "scans"  # a format not read: named, with what is
    scans.mkdir()
    (scans / "0.stl").write_bytes(b"solid x\nendsolid x\n")
    with pytest.raises(MeshError, match=r"scans: no OBJ or PLY files there \(it holds .stl files\); MESHES is"):
        mesh.load(scans)
    with pytest.raises(MeshError, match=r"0.stl: not a mesh format geovideo reads; MESHES is OBJ or PLY frames"):
        mesh.load(scans / "0.stl")


def _ply(path, fmt: str, vertex_props: str, vertices: list, face_props: str, faces: list) -> None:
    """A PLY file written by hand: ``vertices`` and ``faces`` as rows of numbers (a face's row
    starts with its count), each packed by its properties' types."""
    head = (f"ply\nformat {fmt} 1.0\ncomment by hand\nelement vertex {len(vertices)}\n{vertex_props}"
            f"element face {len(faces)}\n{face_props}end_header\n")  # fmt: skip
    if fmt == "ascii":
        body = "".join(" ".join(str(x) for x in row) + "\n" for row in vertices + faces).encode()
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        body = b"".join(np.array(row[:3], order + "f4").tobytes() + np.array(row[3:], order + "u1").tobytes()
                        for row in vertices)  # fmt: skip
        body += b"".join(np.array(row[:1], "u1").tobytes() + np.array(row[1:], order + "i4").tobytes() for row in faces)
    path.write_bytes(head.encode() + body)


def test_ply_frames_ascii_and_binary_of_both_byte_orders(tmp_path):
    v, f = synthetic.icosphere(1)
    frames = tmp_path / "frames"
    frames.mkdir()
    for t in range(3):
        mesh.write_ply(frames / f"f{t}.ply", v * (t + 1), f)  # binary little-endian triangles
    seq = mesh.load(frames)
    assert seq.frames == 3 and np.array_equal(seq.faces, f)
    assert np.allclose(seq.vertices[2], (v * 3).astype(np.float32))
    square = [[0, 0, 0, 9], [1, 0, 0, 9], [1, 1, 0, 9], [0, 1, 0, 9], [2, 0, 0, 9]]
    props = "property float x\nproperty float y\nproperty float z\nproperty uchar red\n"
    listed = "property list uchar int vertex_indices\n"
    for fmt in ("ascii", "binary_little_endian", "binary_big_endian"):  # a quad and a triangle: lists of two lengths
        _ply(tmp_path / f"{fmt}.ply", fmt, props, square, listed, [[4, 0, 1, 2, 3], [3, 1, 4, 2]])
        got, faces = mesh.read_ply(tmp_path / f"{fmt}.ply")
        assert got.tolist() == [r[:3] for r in square] and faces.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 2]], fmt
    edges = "element edge 1\nproperty int vertex1\nproperty int vertex2\n"  # an element between them: skipped
    (tmp_path / "e.ply").write_text(f"ply\nformat ascii 1.0\nelement vertex 3\n{props}{edges}element face 1\n{listed}"
                                    "end_header\n0 0 0 1\n1 0 0 1\n0 1 0 1\n0 1\n3 0 1 2\n")  # fmt: skip
    assert mesh.read_ply(tmp_path / "e.ply")[1].tolist() == [[0, 1, 2]]
    (tmp_path / "bad.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty fancy x\nend_header\n")
    with pytest.raises(MeshError, match="line 4: not a PLY header line"):
        mesh.read_ply(tmp_path / "bad.ply")
    _ply(tmp_path / "far.ply", "ascii", props, square, listed, [[3, 0, 1, 7]])
    with pytest.raises(MeshError, match="a face refers to a vertex outside 0..4"):
        mesh.read_ply(tmp_path / "far.ply")
    data = (frames / "f0.ply").read_bytes()
    (tmp_path / "short.ply").write_bytes(data[:-5])
    with pytest.raises(MeshError, match="ends inside its face element"):
        mesh.read_ply(tmp_path / "short.ply")
    (tmp_path / "huge.ply").write_bytes(data.replace(b"element vertex 42", b"element vertex 999999999"))
    with pytest.raises(MeshError, match="more than a source mesh may have"):
        mesh.read_ply(tmp_path / "huge.ply")


def test_pc2_round_trip_and_corruption(tmp_path):
    v, f = synthetic.icosphere(1)
    frames = np.stack([v, 2 * v, 3 * v])
    mesh.write_obj(tmp_path / "s.obj", v, f)
    mesh.write_pc2(tmp_path / "s.pc2", frames)
    seq = mesh.load(tmp_path / "s.obj")
    assert seq.frames == 3 and np.allclose(seq.vertices, frames, atol=1e-6)
    data = (tmp_path / "s.pc2").read_bytes()
    cases = [
        (b"POINTCACHE3\0" + data[12:], "no POINTCACHE2 magic"),
        (data[:12] + (2).to_bytes(4, "little") + data[16:], "version 2"),
        (data[:16] + (41).to_bytes(4, "little") + data[20:], "41 points per frame, the OBJ beside it has 42"),
        (data[:-4], "the header promises"),
        (data[:20], "shorter than the 32-byte"),
        (data[:28] + (0).to_bytes(4, "little") + data[32:], "0 frames"),
    ]
    for bad, message in cases:
        (tmp_path / "s.pc2").write_bytes(bad)
        with pytest.raises(MeshError, match=message):
            mesh.load(tmp_path / "s.obj")


def seq_of(v, f, frames=2):
    return mesh.Sequence(np.stack([v * (1 + 0.1 * k) for k in range(frames)]), np.asarray(f))


def test_validation_accepts_closed_and_open_genus_0():
    v, f = synthetic.icosphere(2)
    assert mesh.validate(seq_of(v, f)).loops == []
    # remove two opposite faces: two boundary loops of 3 vertices, still genus 0 (like the horse)
    c = v[f].mean(axis=1)
    far = int(np.argmin(c @ c[0]))
    topo = mesh.validate(seq_of(v, np.delete(f, [0, far], axis=0)))
    assert sorted(len(loop) for loop in topo.loops) == [3, 3] and topo.euler == 0


def test_validation_names_each_problem():
    v, f = synthetic.icosphere(1)
    bad = seq_of(v, f)
    bad.vertices[1, 5, 2] = np.nan
    with pytest.raises(MeshError, match="frame 2: vertex 6 has a NaN or infinite coordinate"):
        mesh.validate(bad)
    far = seq_of(v, f)
    far.vertices[0, 3, 1] = -2e15
    with pytest.raises(MeshError, match=r"frame 1: vertex 4 lies beyond \+-1e\+15"):
        mesh.validate(far)
    with pytest.raises(MeshError, match="every face has zero area in every frame"):
        mesh.validate(seq_of(v * 0 + 1, f))  # every vertex at one place
    with pytest.raises(MeshError, match="face 1 is degenerate: it repeats a vertex"):
        mesh.validate(seq_of(v, np.vstack([[0, 0, 1], f])))
    flat = seq_of(v, f)
    flat.vertices[1, f[3, 2]] = (flat.vertices[1, f[3, 0]] + flat.vertices[1, f[3, 1]]) / 2
    said = []
    mesh.validate(flat, warn=said.append)  # a face that collapses in one frame is accepted, and named
    assert len(said) == 1 and "in 1 frame (frame 2)" in said[0] and "(4" in said[0]
    touch = seq_of(v, f, 3)
    touch.vertices[2, 7] = touch.vertices[2, 30]  # two vertices meet in frame 3 only (no face has both)
    said = []
    mesh.validate(touch, warn=said.append)
    assert any("vertices touch in 1 frame (frame 3; e.g. vertices 8 and 31" in s for s in said), said
    with pytest.raises(MeshError, match="non-manifold edge"):
        mesh.validate(seq_of(np.vstack([v, [[5, 5, 5]]]), np.vstack([f, [[f[0, 0], f[0, 1], len(v)]]])))
    with pytest.raises(MeshError, match="inconsistently oriented"):
        mesh.validate(seq_of(v, np.vstack([f[:1, ::-1], f[1:]])))
    said = []
    mesh.validate(seq_of(np.vstack([v, [[9, 9, 9]]]), f), warn=said.append)  # a vertex in no face: named, kept
    assert any("1 vertex is in no face (43)" in s for s in said), said
    with pytest.MonkeyPatch.context() as mp:  # the size limit, without a mesh that large
        mp.setattr("geovideo.codec.mesh.sequence.MAX_VERTICES", len(v) - 1)
        with pytest.raises(MeshError, match=f"{len(v)} vertices and {len(f)} faces: a source mesh has at most"):
            mesh.validate(seq_of(v, f))
    tv, tf = synthetic.torus(8, 6)
    assert mesh.validate(seq_of(tv, tf)).euler == 0  # a handle is fine: the cut opens it (test_geometry_video)
    # two tetrahedra sharing one vertex: a bowtie
    t = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    tv = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1]], float)
    t2 = np.where(t == 0, 0, t + 3)[:, ::-1]
    with pytest.raises(MeshError, match="non-manifold vertex 1"):
        mesh.validate(seq_of(tv, np.vstack([t, t2])))
    parted, originals = mesh.split_fans(np.vstack([t, t2]), len(tv))
    assert originals.tolist() == [0]  # the second fan of vertex 1 (0-based 0) becomes vertex 8
    assert np.array_equal(parted[:4], t) and np.array_equal(parted[4:], np.where(t2 == 0, 7, t2))
    mesh.topology(parted, len(tv) + 1)  # a manifold now
    assert mesh.split_fans(t, 4)[1] is None  # nothing to part


def test_orient_turns_the_fewest_faces_and_refuses_a_moebius_strip():
    v, f = synthetic.icosphere(2)
    rng = np.random.default_rng(0)
    assert mesh.orient(f, len(v))[1] is None  # wound one way already: nothing to turn
    for share in (0.2, 0.8):  # a minority turned back; a majority wound the other way wins
        wound = f.copy()
        odd = rng.random(len(f)) < share
        wound[odd] = wound[odd][:, [0, 2, 1]]
        out, turned = mesh.orient(wound, len(v))
        assert np.array_equal(turned, odd if share < 0.5 else ~odd)
        assert np.array_equal(out, f if share < 0.5 else f[:, [0, 2, 1]])
        mesh.topology(out, len(v))  # every edge run once each way
    second = f[:, [0, 2, 1]] + len(v)  # a second part, wound the other way but for three faces
    second[:3] = second[:3][:, [0, 2, 1]]
    out, turned = mesh.orient(np.vstack([f, second]), 2 * len(v))  # each part keeps its own majority
    assert np.flatnonzero(turned).tolist() == [len(f), len(f) + 1, len(f) + 2]
    n = 12  # a strip of 2n triangles closed with a half twist
    top, bot = np.arange(n), np.arange(n) + n
    strip = []
    for i in range(n):
        a, b, c, d = top[i], top[(i + 1) % n], bot[i], bot[(i + 1) % n]
        if i == n - 1:
            b, d = d, b
        strip += [[a, b, c], [b, d, c]]
    with pytest.raises(MeshError, match="not orientable"):
        mesh.orient(np.array(strip), 2 * n)


def test_writers(tmp_path):
    grid = np.random.default_rng(0).random((5, 6, 3))
    faces = mesh.split_quads(grid)
    assert faces.shape == (2 * 4 * 5, 3) and set(faces.ravel()) == set(range(30))
    mesh.write_obj(tmp_path / "g.obj", grid.reshape(-1, 3), faces)
    v, f = mesh.read_obj(tmp_path / "g.obj")
    assert np.allclose(v, grid.reshape(-1, 3), atol=1e-6) and np.array_equal(f, faces)
    mesh.write_ply(tmp_path / "g.ply", grid.reshape(-1, 3), faces)
    data = (tmp_path / "g.ply").read_bytes()
    body = data[data.index(b"end_header\n") + 11 :]
    assert len(body) == 30 * 12 + len(faces) * 13
    # every triangle counter-clockwise in (column, row)
    ij = np.stack(np.unravel_index(faces, (5, 6)), -1)[..., ::-1].astype(float)  # (F, 3, 2) as (x=col, y=row)
    e1, e2 = ij[:, 1] - ij[:, 0], ij[:, 2] - ij[:, 0]
    assert np.all(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] > 0)
