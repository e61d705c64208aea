"""Mesh files in and out: OBJ or PLY frames (natural order: 2 before 10), OBJ + PC2 point
caches, glTF and USD (``formats``); vertex order kept exactly as in the files."""

from __future__ import annotations

import glob as globmod
import os
import re
import struct
from pathlib import Path

import numpy as np

from geovideo.codec.errors import MeshError
from geovideo.codec.mesh.formats import GLTF_SUFFIXES, USD_SUFFIXES
from geovideo.codec.mesh.frames import FileFrames
from geovideo.codec.mesh.sequence import Sequence

PC2_MAGIC = b"POINTCACHE2\0"
PC2_HEADER = struct.Struct("<12siiffi")  # magic, version, points, start frame, sample rate, samples

# ---------------------------------------------------------------- reading


def _natural_key(path: Path) -> list:
    return [int(s) if s.isdigit() else s.lower() for s in re.split(r"(\d+)", path.name)]


def read_obj(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``vertices (V, 3) float64`` and ``faces (F, 3) int64`` of an OBJ file, in file order.

    Polygons are split into triangle fans (a corner that repeats the vertex before it left
    out first, as in a triangle written ``f 1 2 3 3``); texture and normal indices (``f 1/2/3``) and
    negative (relative) indices are understood; every index is range-checked.
    """
    vertices, faces, _ = read_textured_obj(path, texcoords=False)
    return vertices, faces


def read_textured_obj(path: str | Path, texcoords: bool = True):
    """``read_obj`` and, read in the same pass, the file's texture coordinates: ``vt (K, 2)
    float32`` and each face corner's index into them ``(F, 3) int64`` (split into the same
    fans), or None when the file has no ``vt`` or a face corner lacks one."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise MeshError(f"{path}: cannot read: {e.strerror or e}") from None
    data = data.replace(b"\t", b" ")  # a tab separates as a space does
    lines = data.splitlines()
    if data[:1] == b" " or b"\n " in data:  # indented lines, found at C speed
        lines = [ln.lstrip() for ln in lines]
    vlines = [ln[2:] for ln in lines if ln.startswith(b"v ")]
    flines = [ln[2:] for ln in lines if ln.startswith(b"f ")]

    def line_of(prefix: bytes, k: int) -> int:  # the file line of the k-th line so marked, for errors
        return [i for i, ln in enumerate(lines, 1) if ln.startswith(prefix)][k]

    tokens = b" ".join(vlines).split()
    try:
        if len(tokens) == 3 * len(vlines):
            vertices = np.array(tokens, dtype=np.float64).reshape(-1, 3)
        else:  # some lines carry w or colours: keep the first three numbers of each
            vertices = np.array([ln.split()[:3] for ln in vlines], dtype=np.float64)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise ValueError
    except ValueError:
        k = next(k for k, ln in enumerate(vlines) if not _numbers(ln.split()[:3], 3))
        raise MeshError(f"{path}, line {line_of(b'v ', k)}: a vertex line does not hold three numbers") from None
    faces = _parse_faces(flines, len(vertices), path, where=lambda k: line_of(b"f ", k),
                         before=lambda: _before(lines, b"v "))  # fmt: skip
    vt = [ln.split()[1:3] for ln in lines if ln.startswith(b"vt ")] if texcoords else []
    if not vt:
        return vertices, faces, None
    try:
        tc = np.array(vt, dtype=np.float64).reshape(-1, 2)
    except ValueError:
        k = next(k for k, v in enumerate(vt) if not _numbers(v, 2))
        raise MeshError(f"{path}, line {line_of(b'vt ', k)}: a vt line does not hold two numbers") from None
    if not np.all(np.isfinite(tc)):
        raise MeshError(f"{path}: a texture coordinate is not finite")
    corners = _parse_faces(flines, len(tc), path, field=1, where=lambda k: line_of(b"f ", k),
                           before=lambda: _before(lines, b"vt "))  # fmt: skip
    return vertices, faces, None if corners is None else (tc.astype(np.float32), corners)


def _numbers(tokens: list[bytes], n: int) -> bool:
    """Whether ``tokens`` are ``n`` numbers (to find the line a parse error came from)."""
    try:
        return len([float(t) for t in tokens]) == n
    except ValueError:
        return False


def _before(lines: list[bytes], prefix: bytes) -> list[int]:
    """For each face line in ``lines``, how many lines marked ``prefix`` come before it: where a
    negative (relative) index counts back from."""
    out, seen = [], 0
    for ln in lines:
        if ln.startswith(prefix):
            seen += 1
        elif ln.startswith(b"f "):
            out.append(seen)
    return out


def _parse_faces(flines: list[bytes], n: int, path: Path, field: int = 0, where=None,
                 before=None) -> np.ndarray | None:  # fmt: skip
    """The ``field``-th index of every face corner (0: the vertex, 1: the vt), split into fans
    and range-checked against ``n``; for the vt, None where a corner has none. ``where(k)``:
    the file line of face line ``k``, for errors; ``before()``: per face line, the vertices (or
    vt) defined before it, which a negative index counts back from (all ``n`` if not given)."""
    where = where or (lambda k: k + 1)
    joined = b" ".join(flines)
    tokens = joined.split()
    faces = None
    if field == 0 and b"/" not in joined and b"-" not in joined and len(tokens) == 3 * len(flines):
        try:
            faces = np.array(tokens, dtype=np.int64).reshape(-1, 3) - 1  # the common case: plain triangles
        except ValueError:
            pass  # the slow path below names the bad face
    what = "an index" if field == 0 else "a vt index"
    origin = None  # per triangle, its face line (None: one triangle per line)
    if faces is None:
        tri: list[list[int]] = []
        origin = []
        counts = before() if before is not None and b"-" in joined else [n] * len(flines)
        for k, ln in enumerate(flines):
            parts = [tok.split(b"/") for tok in ln.split()]
            if field and any(len(p) <= field or not p[field] for p in parts):
                return None  # some corner has no vt: the mesh is not fully textured
            try:
                if len(parts) > 3:  # a polygon that repeats a corner (a triangle written as "f 1 2 3 3")
                    parts = _distinct_corners(parts)
                idx = [int(p[field]) for p in parts]
            except ValueError:
                raise MeshError(f"{path}, line {where(k)}: face {k + 1} has {what} that is not an integer") from None
            if len(idx) < 3:
                raise MeshError(f"{path}, line {where(k)}: face {k + 1} has {len(idx)} vertices")
            idx = [i - 1 if i > 0 else counts[k] + i for i in idx]
            tri.extend([idx[0], idx[j], idx[j + 1]] for j in range(1, len(idx) - 1))
            origin.extend([k] * (len(idx) - 2))
        faces = np.array(tri, dtype=np.int64).reshape(-1, 3)
    bad = np.flatnonzero((faces < 0).any(1) | (faces >= n).any(1))
    if len(bad):
        target = "a vertex" if field == 0 else "a vt"
        k = int(bad[0]) if origin is None else origin[bad[0]]
        raise MeshError(f"{path}, line {where(k)}: face {k + 1} refers to {target} outside 1..{n}")
    return faces


def _distinct_corners(parts: list[list[bytes]]) -> list[list[bytes]]:
    """A polygon's corners without those that repeat the vertex before them (cyclically), so
    that its fan has no triangle without area; as they were if fewer than three would be left."""
    v = [int(p[0]) for p in parts]
    keep = [p for k, p in enumerate(parts) if v[k] != v[k - 1]]
    return keep if len(keep) >= 3 else parts


def open_pc2(path: str | Path, points: int) -> FileFrames:
    """Frames ``(T, points, 3)`` of a PC2 point cache, checked against its header and read on
    demand (``frames.FileFrames``)."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(PC2_HEADER.size)
            size = os.fstat(f.fileno()).st_size
    except OSError as e:
        raise MeshError(f"{path}: cannot read: {e.strerror or e}") from None
    if len(head) < PC2_HEADER.size:
        raise MeshError(f"{path}: {len(head)} bytes, shorter than the 32-byte PC2 header")
    magic, version, count, _start, _rate, samples = PC2_HEADER.unpack(head)
    if magic != PC2_MAGIC:
        raise MeshError(f"{path}: not a PC2 file (no POINTCACHE2 magic)")
    if version != 1:
        raise MeshError(f"{path}: PC2 version {version}, only 1 is known")
    if count != points:
        raise MeshError(f"{path}: {count} points per frame, the OBJ beside it has {points} vertices")
    if samples < 1:
        raise MeshError(f"{path}: {samples} frames")
    expected = PC2_HEADER.size + samples * count * 12
    if size != expected:
        raise MeshError(f"{path}: {size} bytes, the header promises {expected} ({samples} frames)")
    return FileFrames(path, PC2_HEADER.size, (samples, count, 3))


def read_pc2(path: str | Path, points: int) -> np.ndarray:
    """Frames ``(T, points, 3) float64`` of a PC2 point cache, checked against its header."""
    return np.asarray(open_pc2(path, points))


FRAME_SUFFIXES = (".obj", ".ply")


def mesh_files(spec: str | Path) -> list[Path]:
    """The OBJ (or PLY) frames named by ``spec``: a folder (its OBJ files, else its PLY files),
    a glob, or one file; natural order."""
    p = Path(spec)
    if p.is_dir():
        listed = [f for f in p.iterdir() if f.is_file()]
        files = [f for f in listed if f.suffix.lower() == ".obj"] or [f for f in listed if f.suffix.lower() == ".ply"]
    elif p.is_file():
        files = [p]
    else:
        files = [Path(f) for f in globmod.glob(str(spec)) if Path(f).is_file()]
        if not files and not globmod.has_magic(str(spec)):
            raise MeshError(f"{spec}: does not exist")
    if not files:
        # what the folder holds instead (an encode's own part file aside), to name it
        others = sorted({f.suffix.lower() for f in p.iterdir() if f.is_file()} - {"", ".part"}) if p.is_dir() else []
        held = f" (it holds {', '.join(others)} files)" if others else ""
        raise MeshError(f"{spec}: no OBJ or PLY files there{held}; MESHES is {READABLE}")
    files = sorted(files, key=_natural_key)
    foreign = [f for f in files if f.suffix.lower() not in FRAME_SUFFIXES]
    if foreign:
        raise MeshError(f"{foreign[0]}: not a mesh format geovideo reads; MESHES is {READABLE}")
    if len({f.suffix.lower() for f in files}) > 1:
        raise MeshError(f"{spec}: both OBJ and PLY frames; name one kind (a glob such as *.obj)")
    return files


READABLE = ("OBJ or PLY frames, an OBJ or PLY beside its .pc2, a glTF (.glb/.gltf) or a USD file "
            "(.usd/.usda/.usdc)")  # fmt: skip


def _frame(path: Path, texcoords: bool = True):
    """One frame file's vertices, faces and (an OBJ's) texture coordinates."""
    if path.suffix.lower() == ".ply":
        from geovideo.codec.mesh.ply import read_ply

        return (*read_ply(path), None)
    return read_textured_obj(path, texcoords)


def load(spec: str | Path, frame_rate: float = 30.0, animation: int = 0) -> Sequence:
    """Load MESHES: a folder or glob of OBJ (or PLY) frames, an OBJ (or PLY) with a sibling ``.pc2``, a glTF
    (posed by its ``animation``-th animation at ``frame_rate``, ``gltf``) or a USD file (``usd``)."""
    suffix = Path(spec).suffix.lower()
    if suffix in GLTF_SUFFIXES + USD_SUFFIXES:
        if not Path(spec).is_file():
            raise MeshError(f"{spec}: does not exist")
        if suffix in GLTF_SUFFIXES:
            from geovideo.codec.mesh import gltf

            return gltf.read_gltf(spec, frame_rate, animation)
        from geovideo.codec.mesh import usd

        return usd.read_usd(spec)
    files = mesh_files(spec)
    if len(files) == 1 and files[0].with_suffix(".pc2").is_file():
        vertices, faces, tex = _frame(files[0])
        cache = open_pc2(files[0].with_suffix(".pc2"), len(vertices))
        pc2 = files[0].with_suffix(".pc2").name
        return Sequence(cache, faces, [f"{pc2}[{t}]" for t in range(len(cache))], *(tex or (None, None)))
    first_v, faces, tex = _frame(files[0])
    frames = np.empty((len(files), *first_v.shape))
    frames[0] = first_v
    for t, f in enumerate(files[1:], 1):
        v, fc, _ = _frame(f, texcoords=False)
        if len(v) != len(first_v):
            raise MeshError(f"frame {t + 1} ({f.name}): {len(v)} vertices, frame 1 has {len(first_v)}")
        if fc.shape != faces.shape or not np.array_equal(fc, faces):
            raise MeshError(f"frame {t + 1} ({f.name}): its faces differ from frame 1's")
        frames[t] = v
    return Sequence(frames, faces, [f.name for f in files], *(tex or (None, None)))


# ---------------------------------------------------------------- writing


def write_obj(
    path: str | Path, vertices: np.ndarray, faces: np.ndarray, texcoords: np.ndarray | None = None,
    corner_texcoords: np.ndarray | None = None, digits: int = 7,
) -> None:  # fmt: skip
    """An OBJ file of ``vertices (V, 3)`` and ``faces (F, 3)`` (0-based), with ``vt`` lines
    and ``f v/vt`` corners when ``texcoords (K, 2)`` and ``corner_texcoords (F, 3)`` are given;
    coordinates to ``digits`` significant digits."""
    v = np.asarray(vertices, dtype=np.float64)
    with open(path, "w") as f:
        f.write((f"v %.{digits}g %.{digits}g %.{digits}g\n" * len(v)) % tuple(v.ravel()))
        if texcoords is None:
            f.write(("f %d %d %d\n" * len(faces)) % tuple((np.asarray(faces) + 1).ravel()))
            return
        f.write(("vt %.9g %.9g\n" * len(texcoords)) % tuple(np.asarray(texcoords, np.float64).ravel()))
        both = np.stack([np.asarray(faces) + 1, np.asarray(corner_texcoords) + 1], axis=-1)  # (F, 3, 2)
        f.write(("f %d/%d %d/%d %d/%d\n" * len(faces)) % tuple(both.ravel()))


def write_ply(path: str | Path, vertices: np.ndarray, faces: np.ndarray, double: bool = False) -> None:
    """A binary little-endian PLY file of ``vertices (V, 3)`` (as float, or ``double``) and
    ``faces (F, 3)``."""
    kind = "double" if double else "float"
    head = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(vertices)}\nproperty {kind} x\nproperty {kind} y\nproperty {kind} z\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    rec = np.empty(len(faces), dtype=[("n", "u1"), ("i", "<i4", 3)])
    rec["n"], rec["i"] = 3, faces
    with open(path, "wb") as f:
        f.write(head.encode())
        f.write(np.asarray(vertices, dtype="<f8" if double else "<f4").tobytes())
        f.write(rec.tobytes())


def write_pc2(path: str | Path, frames: np.ndarray, start: float = 0.0, rate: float = 1.0) -> None:
    """A PC2 point cache of ``frames (T, V, 3)`` (float32, the format of ``read_pc2``)."""
    frames = np.asarray(frames, dtype="<f4")
    with open(path, "wb") as f:
        f.write(PC2_HEADER.pack(PC2_MAGIC, 1, frames.shape[1], start, rate, frames.shape[0]))
        f.write(frames.tobytes())
