"""USD in and out (``.usd``/``.usda``/``.usdc``, through ``usd-core``: ``pip install
'geovideo[usd]'``): UsdGeomMesh prims with time-sampled points in, every mesh of the stage one
part of the sequence; one mesh's time samples out."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from geovideo.codec.errors import MeshError
from geovideo.codec.mesh.formats import MAX_FRAMES, check_size, fan_corners, need
from geovideo.codec.mesh.sequence import Sequence


def read_usd(path: str | Path) -> Sequence:
    """Every UsdGeomMesh of a USD stage, in world space, at each time sample of its points or
    of the transforms that place it (the union over meshes; one frame when none is animated).
    Polygons become fans; a left-handed mesh is turned; ``primvars:st`` becomes the sequence's
    ``vt``. A mesh skinned by a UsdSkel skeleton is posed by UsdSkel's own baking, into an
    in-memory copy of the stage (the file is never written)."""
    need("pxr", "usd")
    from pxr import Usd, UsdGeom, UsdSkel

    path = Path(path)
    if not path.is_file():
        raise MeshError(f"{path}: does not exist")
    try:
        stage = Usd.Stage.Open(str(path))
    except Exception as e:  # pxr's Tf.ErrorException: one "Error in 'where' at ... : 'what'" per line
        what = [m.group(1) for m in re.finditer(r": '(.*)'\s*$", str(e), re.M)]
        raise MeshError(f"{path}: not a readable USD stage ({what[0] if what else e})") from None
    if stage is None:
        raise MeshError(f"{path}: not a readable USD stage")
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    if not meshes:
        raise MeshError(f"{path}: no UsdGeomMesh on the stage")
    if any(UsdSkel.BindingAPI(m.GetPrim()).GetInheritedSkeleton() for m in meshes):
        stage = Usd.Stage.Open(stage.Flatten())  # an anonymous copy: the baking writes into it, not into the file
        if not UsdSkel.BakeSkinning(stage.Traverse()):
            raise MeshError(f"{path}: its UsdSkel skinning could not be evaluated (UsdSkel.BakeSkinning failed)")
        meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    # a frame wherever a mesh's points or a transform above them (its own or an ancestor's) has a sample
    times = sorted({t for m in meshes for t in m.GetPointsAttr().GetTimeSamples()} |
                   {t for m in meshes for t in _transform_times(m.GetPrim())})  # fmt: skip
    if len(times) > MAX_FRAMES:
        raise MeshError(f"{path}: {len(times)} time samples, more than {MAX_FRAMES}")
    codes = [Usd.TimeCode(t) for t in times] or [Usd.TimeCode.Default()]
    first = [m.GetPointsAttr().Get(codes[0]) for m in meshes]
    check_size(path, len(codes), sum(0 if p is None else len(p) for p in first))
    parts, at = [], 0
    for m, points0 in zip(meshes, first):
        counts = np.asarray(m.GetFaceVertexCountsAttr().Get() or [], np.int64)
        index = np.asarray(m.GetFaceVertexIndicesAttr().Get() or [], np.int64)
        n = 0 if points0 is None else len(points0)
        name = m.GetPath().pathString
        if counts.sum() != len(index) or (counts < 3).any() or (len(index) and (index.min() < 0 or index.max() >= n)):
            raise MeshError(f"{path}: {name}: its face counts and indices do not describe polygons of {n} points")
        corner = fan_corners(counts)  # into faceVertexIndices
        if m.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded:
            corner = corner[:, ::-1]
        frames = []
        for code in codes:
            p = m.GetPointsAttr().Get(code)
            if p is None or len(p) != n:
                raise MeshError(f"{path}: {name}: its points change count over time")
            xf = np.asarray(UsdGeom.Xformable(m.GetPrim()).ComputeLocalToWorldTransform(code), np.float64)
            ph = np.concatenate([np.asarray(p, np.float64), np.ones((n, 1))], axis=1)
            frames.append((ph @ xf)[:, :3])  # Gf matrices act on row vectors
        st = UsdGeom.PrimvarsAPI(m).GetPrimvar("st")
        tex = corners = None
        if st and st.HasValue():
            values = np.asarray(st.Get(codes[0]), np.float32).reshape(-1, 2)
            flat = np.asarray(st.GetIndices() or np.arange(len(values)), np.int64)
            interp = st.GetInterpolation()
            if interp == UsdGeom.Tokens.faceVarying and len(flat) == len(index):
                tex, corners = values, flat[corner]
            elif interp in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying) and len(flat) == n:
                tex, corners = values, flat[index[corner]]
            if corners is not None and (corners.min() < 0 or corners.max() >= len(values)):
                raise MeshError(f"{path}: {name}: its st indices lie outside its st values")
        parts.append((np.stack(frames), index[corner] + at, tex, corners))
        at += n
    positions = np.concatenate([p[0] for p in parts], axis=1)
    faces = np.concatenate([p[1] for p in parts])
    tex = corners = None
    texs = [p[2] for p in parts]
    if all(x is not None for x in texs):
        offsets = np.cumsum([0] + [len(x) for x in texs[:-1] if x is not None])
        tex = np.concatenate([x for x in texs if x is not None])
        corners = np.concatenate([p[3] + o for p, o in zip(parts, offsets)])
    names = [f"{path.name} at time {t:g}" for t in times] or [path.name]
    return Sequence(positions, faces, names, tex, corners)


def write_usd(path: str | Path, frames: np.ndarray, faces: np.ndarray, frame_rate: float = 30.0,
              texcoords: np.ndarray | None = None, corner_texcoords: np.ndarray | None = None,
              origin=(0.0, 0.0, 0.0)) -> None:  # fmt: skip
    """A USD stage (the format by ``path``'s suffix) with one UsdGeomMesh ``/Mesh`` whose points
    are time-sampled at codes 0, 1, ... at ``frame_rate`` per second, and ``primvars:st``
    (face-varying, indexed) when ``texcoords`` are given. A nonzero ``origin`` becomes the
    mesh's translation (double precision), the points being measured from it, as USD's
    points are float32."""
    need("pxr", "usd")
    from pxr import Sdf, Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateNew(str(path))
    if stage is None:
        raise MeshError(f"{path}: cannot create a USD stage there")
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(len(frames) - 1)
    stage.SetTimeCodesPerSecond(frame_rate)
    stage.SetFramesPerSecond(frame_rate)
    m = UsdGeom.Mesh.Define(stage, "/Mesh")
    stage.SetDefaultPrim(m.GetPrim())
    faces = np.asarray(faces, np.int32)
    m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, np.int32)))
    m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.ravel()))
    m.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    if any(origin):
        from pxr import Gf

        m.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*map(float, origin)))
    points = m.CreatePointsAttr()
    extent = m.CreateExtentAttr()
    for t, p in enumerate(np.asarray(frames, np.float32)):
        points.Set(Vt.Vec3fArray.FromNumpy(p), Usd.TimeCode(t))
        extent.Set(Vt.Vec3fArray.FromNumpy(np.stack([p.min(0), p.max(0)])), Usd.TimeCode(t))
    if texcoords is not None:
        st = UsdGeom.PrimvarsAPI(m).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                  UsdGeom.Tokens.faceVarying)  # fmt: skip
        st.Set(Vt.Vec2fArray.FromNumpy(np.asarray(texcoords, np.float32)))
        st.SetIndices(Vt.IntArray.FromNumpy(np.asarray(corner_texcoords, np.int32).ravel()))
    stage.GetRootLayer().Save()


def _transform_times(prim) -> set[float]:
    """The time samples of the transforms that place ``prim``: its own and its ancestors'
    (a rigid animation moves the prim, not its points)."""
    from pxr import UsdGeom

    out: set[float] = set()
    while prim and prim.IsValid() and not prim.IsPseudoRoot():
        xf = UsdGeom.Xformable(prim)
        if xf:
            out.update(xf.GetTimeSamples())
        prim = prim.GetParent()
    return out
