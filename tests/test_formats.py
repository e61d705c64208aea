"""glTF (morph targets, skins) and USD in, USD out: files built here, checked against the
animation computed independently, then through convert, encode and decode."""

from __future__ import annotations

import numpy as np
import pytest

from geovideo.codec import GvsFile, clip, encode, geometry_video, mesh
from geovideo.codec.errors import MeshError
from geovideo.codec.mesh import synthetic, usd
from geovideo.codec.transform import NumpyTransform

pygltflib = pytest.importorskip("pygltflib")


def _capsule():
    """A closed capsule along y, from y = 0 to 2: vertices and faces."""
    v, f = synthetic.icosphere(2)
    return v * [0.4, 1.0, 0.4] + [0, 1.0, 0], f


class _Builder:
    """A glTF document with its binary blob, an accessor per array."""

    def __init__(self):
        self.doc = pygltflib.GLTF2(scene=0, scenes=[pygltflib.Scene(nodes=[])])
        self.blob = b""

    def add(self, array, ctype, kind) -> int:
        data = np.ascontiguousarray(array).tobytes()
        self.doc.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(self.blob), byteLength=len(data)))
        self.blob += data + b"\0" * (-len(data) % 4)
        flat = np.asarray(array).reshape(len(array), -1)
        self.doc.accessors.append(pygltflib.Accessor(
            bufferView=len(self.doc.bufferViews) - 1, componentType=ctype, count=len(array), type=kind,
            min=flat.min(0).tolist() if kind != "MAT4" else None, max=flat.max(0).tolist() if kind != "MAT4" else None,
        ))  # fmt: skip
        return len(self.doc.accessors) - 1

    def save(self, path):
        self.doc.buffers = [pygltflib.Buffer(byteLength=len(self.blob))]
        self.doc.set_binary_blob(self.blob)
        if str(path).endswith(".gltf"):
            self.doc.convert_buffers(pygltflib.BufferFormat.DATAURI)
        self.doc.save(str(path))


def _animate(doc, times: int, values: int, node: int, path: str) -> None:
    """One linear channel driving ``path`` of ``node`` from accessors ``times`` and ``values``."""
    target = pygltflib.AnimationChannelTarget(node=node, path=path)
    doc.animations = [pygltflib.Animation(
        samplers=[pygltflib.AnimationSampler(input=times, output=values, interpolation="LINEAR")],
        channels=[pygltflib.AnimationChannel(sampler=0, target=target)],
    )]  # fmt: skip


def _quat_z(angle):
    return np.stack([np.zeros_like(angle), np.zeros_like(angle), np.sin(angle / 2), np.cos(angle / 2)], -1)


def skinned_capsule(path, keys=(0.0, 0.5, 1.0), angles=(0.0, 0.8, -0.4), sets: int = 1):
    """A capsule bent at y = 1 by a two-joint skin whose upper joint turns about z; returns
    the frames expected at 30 fps (computed here, not by the reader). ``sets`` 2: the upper
    joint's influence in JOINTS_1 / WEIGHTS_1, as a rig of more than four influences has it."""
    v, f = _capsule()
    w1 = np.clip((v[:, 1] - 0.6) / 0.8, 0, 1)  # the upper joint's weight, blended through the middle
    b = _Builder()
    pos = b.add(v.astype(np.float32), 5126, "VEC3")
    idx = b.add(f.astype(np.uint16).ravel(), 5123, "SCALAR")
    zero = 0 * w1
    if sets == 2:
        joints = b.add(np.zeros((len(v), 4), np.uint8), 5121, "VEC4")
        weights = b.add(np.stack([1 - w1, zero, zero, zero], 1).astype(np.float32), 5126, "VEC4")
        more = (b.add(np.tile(np.array([1, 0, 0, 0], np.uint8), (len(v), 1)), 5121, "VEC4"),
                b.add(np.stack([w1, zero, zero, zero], 1).astype(np.float32), 5126, "VEC4"))  # fmt: skip
    else:
        joints = b.add(np.tile(np.array([0, 1, 0, 0], np.uint8), (len(v), 1)), 5121, "VEC4")
        weights = b.add(np.stack([1 - w1, w1, zero, zero], 1).astype(np.float32), 5126, "VEC4")
    uv = b.add(np.stack([v[:, 0] + 0.5, v[:, 1] / 2], 1).astype(np.float32), 5126, "VEC2")
    ibm = np.stack([np.eye(4), np.eye(4)])
    ibm[1, 1, 3] = -1.0  # the upper joint sits at y = 1 (matrices column-major in the file)
    inv = b.add(ibm.transpose(0, 2, 1).astype(np.float32).reshape(2, 16), 5126, "MAT4")
    times = b.add(np.array(keys, np.float32), 5126, "SCALAR")
    rot = b.add(_quat_z(np.array(angles)).astype(np.float32), 5126, "VEC4")
    doc = b.doc
    attributes = pygltflib.Attributes(POSITION=pos, JOINTS_0=joints, WEIGHTS_0=weights, TEXCOORD_0=uv)
    if sets == 2:
        attributes.JOINTS_1, attributes.WEIGHTS_1 = more  # pygltflib writes the attributes it does not name too
    doc.meshes = [pygltflib.Mesh(primitives=[pygltflib.Primitive(attributes=attributes, indices=idx)])]
    doc.nodes = [pygltflib.Node(mesh=0, skin=0, translation=[5.0, 0, 0]),  # ignored: the skin places it
                 pygltflib.Node(children=[2]), pygltflib.Node(translation=[0, 1.0, 0])]  # fmt: skip
    doc.skins = [pygltflib.Skin(joints=[1, 2], inverseBindMatrices=inv)]
    doc.scenes[0].nodes = [0, 1]
    _animate(doc, times, rot, 2, "rotation")
    b.save(path)
    t = np.arange(31) / 30.0
    angle = np.interp(t, keys, angles)  # slerp about one axis is linear in the angle
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    p = v - [0, 1.0, 0]
    bent = np.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], np.broadcast_to(p[:, 2], (31, len(v)))], -1)
    bent = bent + [0, 1.0, 0]
    return (1 - w1)[None, :, None] * v[None] + w1[None, :, None] * bent, f


def morphing_sphere(path):
    """A sphere with one morph target (a bulge, stored sparse) whose weight goes 0 -> 1 -> 0
    over 0.4 s, on a node moved by a translation; returns the expected frames at 30 fps."""
    v, f = synthetic.icosphere(2)
    delta = np.where(v[:, 2:3] > 0.3, 0.5 * v, 0.0).astype(np.float32)
    b = _Builder()
    pos = b.add(v.astype(np.float32), 5126, "VEC3")
    idx = b.add(f.astype(np.uint32).ravel(), 5125, "SCALAR")
    moved = np.flatnonzero(np.any(delta != 0, axis=1)).astype(np.uint32)
    si, sv = b.add(moved, 5125, "SCALAR"), b.add(delta[moved], 5126, "VEC3")
    indices = pygltflib.AccessorSparseIndices(bufferView=b.doc.accessors[si].bufferView, componentType=5125)
    values = pygltflib.AccessorSparseValues(bufferView=b.doc.accessors[sv].bufferView)
    sparse = pygltflib.Sparse(count=len(moved), indices=indices, values=values)
    b.doc.accessors.append(pygltflib.Accessor(componentType=5126, count=len(v), type="VEC3", sparse=sparse))
    target = len(b.doc.accessors) - 1
    times = b.add(np.array([0.0, 0.2, 0.4], np.float32), 5126, "SCALAR")
    w = b.add(np.array([0.0, 1.0, 0.0], np.float32), 5126, "SCALAR")
    doc = b.doc
    prim = pygltflib.Primitive(
        attributes=pygltflib.Attributes(POSITION=pos), indices=idx, targets=[pygltflib.Attributes(POSITION=target)]
    )
    doc.meshes = [pygltflib.Mesh(weights=[0.0], primitives=[prim])]
    doc.nodes = [pygltflib.Node(mesh=0, translation=[0, 0, 2.0])]
    doc.scenes[0].nodes = [0]
    _animate(doc, times, w, 0, "weights")
    b.save(path)
    weight = np.interp(np.arange(13) / 30.0, [0, 0.2, 0.4], [0, 1, 0])
    return v[None] + weight[:, None, None] * delta[None] + [0, 0, 2.0], f


@pytest.mark.parametrize("name, sets", [("skin.glb", 1), ("skin.gltf", 1), ("skin8.glb", 2)])
def test_gltf_skin_is_posed_per_frame(tmp_path, name, sets):
    expected, f = skinned_capsule(tmp_path / name, sets=sets)
    seq = mesh.load(tmp_path / name)
    assert seq.frames == 31 and np.array_equal(seq.faces, f)
    assert np.abs(seq.vertices - expected).max() < 1e-5
    v = _capsule()[0]  # TEXCOORD_0 as OBJ's vt: v flipped (glTF's runs down), one per vertex
    assert np.array_equal(seq.corner_texcoords, f)
    assert np.allclose(seq.texcoords, np.stack([v[:, 0] + 0.5, 1 - v[:, 1] / 2], 1), atol=1e-6)


def test_gltf_morph_targets(tmp_path):
    expected, f = morphing_sphere(tmp_path / "morph.glb")
    seq = mesh.load(tmp_path / "morph.glb")
    assert seq.frames == 13 and np.array_equal(seq.faces, f)
    assert np.abs(seq.vertices - expected).max() < 1e-5
    doc = pygltflib.GLTF2.load(str(tmp_path / "morph.glb"))
    doc.nodes.append(pygltflib.Node(mesh=0))  # a second instance, in no scene: not shown, not read
    doc.save(str(tmp_path / "morph2.glb"))
    assert mesh.load(tmp_path / "morph2.glb").vertices.shape == seq.vertices.shape
    first = doc.animations[0]  # a second animation: the same key weights, over twice the time
    first.name = "bulge"
    blob, keys = doc.binary_blob(), np.array([0.0, 0.4, 0.8], np.float32).tobytes()
    doc.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(keys)))
    doc.accessors.append(pygltflib.Accessor(bufferView=len(doc.bufferViews) - 1, componentType=5126, count=3,
                                            type="SCALAR", min=[0.0], max=[0.8]))  # fmt: skip
    doc.buffers[0].byteLength = len(blob) + len(keys)
    doc.set_binary_blob(blob + keys)
    doc.animations.append(pygltflib.Animation(name="slow", samplers=[pygltflib.AnimationSampler(
        input=len(doc.accessors) - 1, output=first.samplers[0].output, interpolation="LINEAR")],
        channels=[pygltflib.AnimationChannel(sampler=0, target=first.channels[0].target)]))  # fmt: skip
    doc.save(str(tmp_path / "two.glb"))
    assert np.array_equal(mesh.load(tmp_path / "two.glb").vertices, seq.vertices)  # the first by default
    slow = mesh.load(tmp_path / "two.glb", animation=1)
    assert slow.frames == 25 and np.abs(slow.vertices[::2] - expected).max() < 1e-5
    with pytest.raises(MeshError, match="no animation 2; it has 2: 0 'bulge', 1 'slow'"):
        mesh.load(tmp_path / "two.glb", animation=2)


def test_gltf_strips_and_fans_are_triangles(tmp_path):
    """TRIANGLE_STRIP and TRIANGLE_FAN primitives read as their triangles, in the corner order
    glTF gives them (all counter-clockwise here); a strip's joins, which repeat a vertex, are
    left out, and lines are skipped."""
    b = _Builder()
    square = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], np.float32)
    pos, beside = b.add(square, 5126, "VEC3"), b.add((square + [2, 0, 0]).astype(np.float32), 5126, "VEC3")
    strip = b.add(np.array([0, 1, 2, 3, 3], np.uint16), 5123, "SCALAR")  # a join at its end: no triangle
    fan = b.add(np.array([0, 1, 3, 2], np.uint16), 5123, "SCALAR")
    b.doc.meshes = [pygltflib.Mesh(primitives=[
        pygltflib.Primitive(attributes=pygltflib.Attributes(POSITION=pos), indices=strip, mode=5),
        pygltflib.Primitive(attributes=pygltflib.Attributes(POSITION=beside), indices=fan, mode=6),
        pygltflib.Primitive(attributes=pygltflib.Attributes(POSITION=pos), mode=1),  # lines
    ])]  # fmt: skip
    b.doc.nodes = [pygltflib.Node(mesh=0)]
    b.doc.scenes[0].nodes = [0]
    b.save(tmp_path / "strips.glb")
    seq = mesh.load(tmp_path / "strips.glb")
    assert seq.faces.tolist() == [[0, 1, 2], [1, 3, 2], [5, 7, 4], [7, 6, 4]]
    p = seq.vertices[0]
    n = np.cross(p[seq.faces[:, 1]] - p[seq.faces[:, 0]], p[seq.faces[:, 2]] - p[seq.faces[:, 0]])
    assert np.all(n @ n[0] > 0)  # every one facing the way the first does


def test_gltf_errors_are_clear(tmp_path):
    (tmp_path / "bad.glb").write_bytes(b"glTF\x02\0\0\0garbage")
    with pytest.raises(MeshError, match="bad.glb"):
        mesh.load(tmp_path / "bad.glb")
    with pytest.raises(MeshError, match="does not exist"):
        mesh.load(tmp_path / "missing.gltf")
    _, _ = skinned_capsule(tmp_path / "s.glb")
    doc = pygltflib.GLTF2.load(str(tmp_path / "s.glb"))
    doc.accessors[0].count = 10**6  # positions past the end of their buffer view
    doc.save(str(tmp_path / "s2.glb"))
    with pytest.raises(MeshError, match="POSITION runs past its buffer view"):
        mesh.load(tmp_path / "s2.glb")
    doc.extensionsRequired = ["KHR_draco_mesh_compression"]
    doc.save(str(tmp_path / "draco.glb"))
    with pytest.raises(MeshError, match="compressed \\(KHR_draco_mesh_compression\\)"):
        mesh.load(tmp_path / "draco.glb")
    doc.extensionsRequired = []
    doc.accessors[0].bufferView = None  # a billion zeros: refused before anything is allocated
    doc.accessors[0].count = 10**9
    doc.save(str(tmp_path / "s3.glb"))
    with pytest.raises(MeshError, match="POSITION has 1000000000 elements and no buffer view"):
        mesh.load(tmp_path / "s3.glb")


def test_skinned_gltf_round_trips_within_the_precision(tmp_path):
    """The target: a skinned glTF through convert, encode and a full decode comes back within
    the encode's precision (diagonal / 2^precision per vertex)."""
    _, _ = skinned_capsule(tmp_path / "skin.glb")
    seq = mesh.load(tmp_path / "skin.glb")
    gv = geometry_video.convert(seq, 32, cut_rounds=1)
    source = encode.Source(gv.connectivity, gv.positions, 12)
    data = encode.encode_clip(gv.frames, gv.vertices, source=source, transform=NumpyTransform())
    (tmp_path / "skin.gvs").write_bytes(data)
    f = GvsFile(tmp_path / "skin.gvs")
    dec = clip.ClipDecoder(f.header, NumpyTransform())
    back = np.concatenate([dec.decode_source(k, f.payload(k, f.gofs[k].length))[0] for k in range(len(f.gofs))])
    assert np.linalg.norm(back - seq.vertices, axis=-1).max() <= f.header.diagonal / 2**12


pxr = pytest.importorskip("pxr")


def test_usd_round_trip(tmp_path):
    """USD out and in, exact; then the target: through the codec within the precision, and
    ``decode --format usd``'s stage reads back as the decoded frames."""
    v, f = synthetic.double_torus(8)
    tex = np.random.default_rng(0).random((len(f) * 3, 2)).astype(np.float32)
    corners = np.arange(len(f) * 3).reshape(-1, 3)
    usd.write_usd(tmp_path / "a.usda", v, f, 24.0, tex, corners)
    seq = mesh.load(tmp_path / "a.usda")
    assert seq.frames == 8 and np.array_equal(seq.faces, f)
    assert np.array_equal(seq.vertices, v.astype(np.float32).astype(np.float64))
    assert np.array_equal(seq.texcoords[seq.corner_texcoords], tex[corners])
    gv = geometry_video.convert(seq, 32, cut_rounds=1)
    data = encode.encode_clip(gv.frames, gv.vertices, source=encode.Source(gv.connectivity, gv.positions, 12),
                            transform=NumpyTransform())  # fmt: skip
    (tmp_path / "a.gvs").write_bytes(data)
    from geovideo.player import cli

    assert cli.main(["decode", str(tmp_path / "a.gvs"), "-o", str(tmp_path / "out.usdc"), "--backend", "numpy"]) == 0
    back = mesh.load(tmp_path / "out.usdc")
    h = GvsFile(tmp_path / "a.gvs").header
    assert np.linalg.norm(back.vertices - v, axis=-1).max() <= h.diagonal / 2**12  # the vertex order is kept
    assert np.array_equal(np.sort(np.sort(back.faces, 1), 0), np.sort(np.sort(f, 1), 0))  # the same triangles


def test_a_far_clip_decodes_to_usd_and_pc2_in_its_own_coordinates(tmp_path, capsys):
    """A clip far from 0: USD keeps the file's origin as the mesh's translation (its points
    are float32), so the stage reads back within the precision; a PC2 is float32 through and
    through, and ``decode`` says how coarse that is there."""
    v, f = synthetic.creature(6, 2)
    far = v + np.array([0.0, 5.0e5, 0.0])
    gv = geometry_video.convert(mesh.Sequence(far, f), 32, cut_rounds=1)
    data = encode.encode_clip(gv.frames, gv.vertices, source=encode.Source(gv.connectivity, gv.positions, 12),
                              transform=NumpyTransform(), origin=gv.origin)  # fmt: skip
    (tmp_path / "far.gvs").write_bytes(data)
    from geovideo.player import cli

    assert cli.main(["decode", str(tmp_path / "far.gvs"), "-o", str(tmp_path / "out.usda"), "--backend", "numpy"]) == 0
    back = mesh.load(tmp_path / "out.usda")
    h = GvsFile(tmp_path / "far.gvs").header
    assert np.linalg.norm(back.vertices - far, axis=-1).max() <= h.diagonal / 2**12
    capsys.readouterr()
    assert cli.main(["decode", str(tmp_path / "far.gvs"), "-o", str(tmp_path / "out.pc2"), "--backend", "numpy"]) == 0
    assert "a PC2 holds float32, which rounds coordinates 5e+05 from 0 in steps of 0.031" in capsys.readouterr().err


def test_usd_polygons_and_errors(tmp_path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(tmp_path / "quads.usda"))
    m = UsdGeom.Mesh.Define(stage, "/World/Box")
    m.CreateFaceVertexCountsAttr([4, 3])
    m.CreateFaceVertexIndicesAttr([0, 1, 2, 3, 0, 2, 4])
    pts = m.CreatePointsAttr()
    for t in range(3):
        pts.Set([(0, 0, t), (1, 0, 0), (1, 1, 0), (0, 1, 0), (2, 2, 0)], t)
    UsdGeom.Xformable(m.GetPrim()).AddTranslateOp().Set((10.0, 0, 0))
    stage.GetRootLayer().Save()
    seq = mesh.load(tmp_path / "quads.usda")
    assert seq.frames == 3 and seq.faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 2, 4]]
    assert seq.vertices[2, 0].tolist() == [10.0, 0.0, 2.0]  # the prim's transform applied
    parent = UsdGeom.Xform.Define(stage, "/World")  # a rigid animation: the parent moves, not the points
    lift = parent.AddTranslateOp()
    for t in (0, 4):
        lift.Set((0, 0, 100.0 * t), t)
    stage.GetRootLayer().Save()
    seq = mesh.load(tmp_path / "quads.usda")
    assert seq.frames == 4  # the points' samples 0, 1, 2 and the parent's 4
    assert seq.vertices[:, 1].tolist() == [[11.0, 0, 0], [11.0, 0, 100], [11.0, 0, 200], [11.0, 0, 400]]
    m.CreateFaceVertexIndicesAttr([0, 1, 2, 3, 0, 2, 9])
    stage.GetRootLayer().Save()
    with pytest.raises(MeshError, match="do not describe polygons of 5 points"):
        mesh.load(tmp_path / "quads.usda")
    (tmp_path / "bad.usda").write_text("not a layer\n")
    with pytest.raises(MeshError, match="bad.usda: not a readable USD stage"):
        mesh.load(tmp_path / "bad.usda")


def test_usd_skinning_is_posed_and_the_file_left_as_it_was(tmp_path):
    """A UsdSkel rig: a two-joint skeleton whose tip turns about z, a strip bound to it (the
    top two points to the tip). The reader poses it through UsdSkel's baking, frame by frame,
    and never writes the file."""
    from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt

    path = tmp_path / "skinned.usda"
    stage = Usd.Stage.CreateNew(str(path))
    root = UsdSkel.Root.Define(stage, "/Root")
    skel = UsdSkel.Skeleton.Define(stage, "/Root/Skel")
    joints = ["base", "base/tip"]
    tip = Gf.Matrix4d().SetTranslate(Gf.Vec3d(0, 1, 0))
    skel.CreateJointsAttr(joints)
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1), tip]))  # in world space
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1), tip]))  # each in its parent's
    anim = UsdSkel.Animation.Define(stage, "/Root/Skel/Anim")
    anim.CreateJointsAttr(joints)
    anim.CreateTranslationsAttr().Set(Vt.Vec3fArray([Gf.Vec3f(0, 0, 0), Gf.Vec3f(0, 1, 0)]))
    anim.CreateScalesAttr().Set(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)] * 2))
    rotations = anim.CreateRotationsAttr()
    for t in range(5):
        half = 0.1 * t  # the tip turns by 0.2 t about z
        rotations.Set(Vt.QuatfArray([Gf.Quatf(1), Gf.Quatf(float(np.cos(half)), 0, 0, float(np.sin(half)))]), t)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    UsdSkel.BindingAPI.Apply(root.GetPrim()).CreateSkeletonRel().SetTargets([skel.GetPath()])
    body = UsdGeom.Mesh.Define(stage, "/Root/Body")
    rest = np.array([[0, 0, 0], [0.1, 0, 0], [0, 1.5, 0], [0.1, 1.5, 0]])
    body.CreatePointsAttr([tuple(p) for p in rest])
    body.CreateFaceVertexCountsAttr([3, 3])
    body.CreateFaceVertexIndicesAttr([0, 1, 3, 0, 3, 2])
    binding = UsdSkel.BindingAPI.Apply(body.GetPrim())
    binding.CreateJointIndicesPrimvar(False, 1).Set(Vt.IntArray([0, 0, 1, 1]))
    binding.CreateJointWeightsPrimvar(False, 1).Set(Vt.FloatArray([1, 1, 1, 1]))
    binding.CreateGeomBindTransformAttr().Set(Gf.Matrix4d(1))
    stage.GetRootLayer().Save()
    written = path.read_bytes()
    seq = mesh.load(path)
    assert seq.frames == 5 and path.read_bytes() == written
    angle = 0.2 * np.arange(5)[:, None]
    top = rest[2:] - [0, 1, 0]
    c, s = np.cos(angle), np.sin(angle)
    turned = np.stack([c * top[:, 0] - s * top[:, 1], s * top[:, 0] + c * top[:, 1] + 1, 0 * angle + top[:, 2]], -1)
    assert np.abs(seq.vertices[:, :2] - rest[:2]).max() < 1e-6
    assert np.abs(seq.vertices[:, 2:] - turned).max() < 1e-5
