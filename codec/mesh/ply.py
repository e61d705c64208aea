"""PLY in (``.ply``: ASCII, binary little- and big-endian): the vertices' x, y, z and the
faces' vertex index lists, polygons split into fans; other properties and elements are
skipped. Every count is checked against the file's size before it sizes an array."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from geovideo.codec.errors import MeshError
from geovideo.codec.mesh.formats import MAX_FACES, MAX_VERTICES, fan_corners

TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2", "ushort": "u2",
         "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4",
         "double": "f8", "float64": "f8"}  # fmt: skip
MAX_HEADER = 1 << 16  # bytes


class _Element:
    def __init__(self, name: str, count: int):
        self.name, self.count = name, count
        self.props: list[tuple[str, str, str | None]] = []  # (name, type, list item type or None)


def _header(data: bytes, path: Path) -> tuple[str, list[_Element], int]:
    end = data.find(b"end_header", 0, MAX_HEADER)
    if not data.startswith(b"ply") or end < 0:
        raise MeshError(f"{path}: not a PLY file (no 'ply' magic or no end_header in its first 64 KiB)")
    body = data.index(b"\n", end) + 1 if b"\n" in data[end : end + 16] else len(data)
    fmt, elements = "", []
    for k, raw in enumerate(data[:end].decode("ascii", "replace").splitlines()[1:], 2):
        words = raw.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        try:
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                elements.append(_Element(words[1], int(words[2])))
            elif words[0] == "property" and words[1] == "list":
                elements[-1].props.append((words[4], TYPES[words[2]], TYPES[words[3]]))
            elif words[0] == "property":
                elements[-1].props.append((words[2], TYPES[words[1]], None))
            else:
                raise ValueError
        except (IndexError, KeyError, ValueError):
            raise MeshError(f"{path}, line {k}: not a PLY header line: {raw.strip()!r}") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshError(f"{path}: PLY format {fmt!r} (ascii, binary_little_endian or binary_big_endian)")
    if any(e.count < 0 for e in elements):
        raise MeshError(f"{path}: a negative element count")
    return fmt, elements, body


def read_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``vertices (V, 3) float64`` and ``faces (F, 3) int64`` of a PLY file, in file order."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise MeshError(f"{path}: cannot read: {e.strerror or e}") from None
    fmt, elements, pos = _header(data, path)
    names = [e.name for e in elements]
    if "vertex" not in names:
        raise MeshError(f"{path}: no vertex element")
    vertex = elements[names.index("vertex")]
    axes = [p[0] for p in vertex.props]
    if not {"x", "y", "z"} <= set(axes) or any(p[2] is not None for p in vertex.props if p[0] in "xyz"):
        raise MeshError(f"{path}: its vertices have no x, y and z")
    face = elements[names.index("face")] if "face" in names else None
    if face is not None and any(p[2] is not None and np.dtype(p[2]).kind == "f" for p in face.props):
        raise MeshError(f"{path}: its face index lists are not integers")
    if vertex.count > MAX_VERTICES or (face is not None and face.count > MAX_FACES):
        raise MeshError(f"{path}: {vertex.count} vertices or faces, more than a source mesh may have")
    order = ">" if fmt == "binary_big_endian" else "<"
    tables = _ascii_elements(data[pos:], elements, path) if fmt == "ascii" else {}
    vertices, faces = np.zeros((0, 3)), None
    for element in elements:
        if fmt != "ascii":
            tables[element.name], pos = _binary_element(data, pos, element, order, path)
        table = tables[element.name]
        if element is vertex:
            with np.errstate(invalid="ignore"):  # a signalling NaN in the file: validation names it later
                vertices = np.stack([np.asarray(table[a], np.float64) for a in "xyz"], axis=1)
        elif element is face:
            faces = _fans(table, path)
    faces = np.zeros((0, 3), np.int64) if faces is None else faces
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise MeshError(f"{path}: a face refers to a vertex outside 0..{len(vertices) - 1}")
    return vertices, faces


def _list_name(e: _Element) -> str | None:
    """The face element's index list: ``vertex_indices`` (or ``vertex_index``), else its one list."""
    lists = [p[0] for p in e.props if p[2] is not None]
    for name in ("vertex_indices", "vertex_index"):
        if name in lists:
            return name
    return lists[0] if len(lists) == 1 else None


def _fans(table: dict, path: Path) -> np.ndarray:
    """The faces' polygons (``__list__``: their corner counts and flat corners) as fans."""
    if "__list__" not in table:
        raise MeshError(f"{path}: its faces have no vertex index list")
    counts, corners = table["__list__"]
    if len(counts) and counts.min() < 3:
        raise MeshError(f"{path}: face {int(np.argmin(counts))} has {int(counts.min())} corners")
    return corners[fan_corners(counts)].reshape(-1, 3)


def _binary_element(data: bytes, pos: int, e: _Element, order: str, path: Path) -> tuple[dict, int]:
    """Element ``e``'s properties from ``data[pos:]``: scalars as arrays, the face list as
    ``__list__``: (each list's length, all their items one after another)."""
    listed = [p for p in e.props if p[2] is not None]
    short = MeshError(f"{path}: the file ends inside its {e.name} element")
    if not listed:
        dtype = np.dtype([(p[0], order + p[1]) for p in e.props])
        if pos + e.count * dtype.itemsize > len(data):
            raise short
        rec = np.frombuffer(data, dtype, e.count, pos)
        return {p[0]: rec[p[0]] for p in e.props}, pos + e.count * dtype.itemsize
    keep = _list_name(e) if e.name == "face" else None
    if e.count == 0:
        return {}, pos
    if pos + e.count * sum(np.dtype(p[1]).itemsize for p in e.props) > len(data):  # its least size, even empty
        raise short
    # the common case: every list as long as the first, one record type for the whole element
    fields: list[tuple] = []
    at = pos
    for p in e.props:
        if at + np.dtype(p[1]).itemsize > len(data):
            raise short
        if p[2] is None:
            fields.append((p[0], order + p[1]))
            at += np.dtype(p[1]).itemsize
        else:
            k = int(np.frombuffer(data, order + p[1], 1, at)[0])
            fields += [(p[0] + "#", order + p[1]), (p[0], order + p[2], (k,))]
            at += np.dtype(p[1]).itemsize + k * np.dtype(p[2]).itemsize
    dtype = np.dtype(fields)
    if pos + e.count * dtype.itemsize <= len(data):
        rec = np.frombuffer(data, dtype, e.count, pos)
        if all(np.all(rec[p[0] + "#"] == rec[p[0] + "#"][0]) for p in listed):
            out: dict = {p[0]: rec[p[0]] for p in e.props if p[2] is None}
            if keep is not None:
                items = rec[keep].astype(np.int64)
                out["__list__"] = (np.full(e.count, items.shape[1], np.int64), items.ravel())
            return out, pos + e.count * dtype.itemsize
    # lists of several lengths: element by element
    polygons: list[np.ndarray] = []
    at = pos
    for _ in range(e.count):
        for p in e.props:
            size = np.dtype(p[1]).itemsize
            if at + size > len(data):
                raise short
            if p[2] is None:
                at += size
                continue
            k = int(np.frombuffer(data, order + p[1], 1, at)[0])
            item = np.dtype(p[2]).itemsize
            if k < 0 or at + size + k * item > len(data):
                raise short
            if p[0] == keep:
                polygons.append(np.frombuffer(data, order + p[2], k, at + size).astype(np.int64))
            at += size + k * item
    return ({"__list__": _flat(polygons)} if keep is not None else {}), at


def _flat(polygons: list) -> tuple[np.ndarray, np.ndarray]:
    """Lists of corners as (their lengths, their items one after another)."""
    counts = np.array([len(c) for c in polygons], np.int64)
    return counts, np.concatenate([np.asarray(c, np.int64) for c in polygons]) if polygons else np.zeros(0, np.int64)


def _ascii_elements(body: bytes, elements: list[_Element], path: Path) -> dict:
    """Every element's properties of an ASCII PLY body, as ``_binary_element`` gives them."""
    lines = body.split(b"\n")
    out, at = {}, 0
    for e in elements:
        if at + e.count > len(lines):
            raise MeshError(f"{path}: the file ends inside its {e.name} element")
        rows = [ln.split() for ln in lines[at : at + e.count]]
        at += e.count
        keep = _list_name(e) if e.name == "face" else None
        table: dict = {}
        if all(p[2] is None for p in e.props):
            try:
                values = np.array(rows, np.float64).reshape(e.count, len(e.props))
            except ValueError:
                raise MeshError(f"{path}: a {e.name} line does not hold {len(e.props)} numbers") from None
            table = {p[0]: values[:, k] for k, p in enumerate(e.props)}
        else:
            polygons = []
            for k, row in enumerate(rows):
                i = 0
                try:
                    for p in e.props:
                        if p[2] is None:
                            i += 1
                            continue
                        n = int(row[i])
                        items = [int(float(x)) for x in row[i + 1 : i + 1 + n]]
                        if len(items) != n:
                            raise ValueError
                        if p[0] == keep:
                            polygons.append(items)
                        i += 1 + n
                except (IndexError, ValueError):
                    raise MeshError(f"{path}: {e.name} {k} is not what the header says") from None
            if keep is not None:
                table["__list__"] = _flat(polygons)
        out[e.name] = table
    return out
