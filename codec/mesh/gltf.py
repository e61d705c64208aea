"""glTF 2.0 in (``.glb``/``.gltf``): morph targets and linear-blend skinning, evaluated at the
clip's frame rate; every mesh of the scene is one part of the sequence, in scene order.
Needs the optional extra ``pygltflib`` (``pip install 'geovideo[gltf]'``)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from geovideo.codec.errors import MeshError
from geovideo.codec.mesh.formats import MAX_FRAMES, check_size, need
from geovideo.codec.mesh.sequence import Sequence

MAX_ELEMENTS = 1 << 26  # of an accessor that no buffer bounds (all zeros, or sparse)
COMPRESSED = ("KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_meshopt_compression")
COMPONENTS = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
NORMALIZED = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}


def _get(obj, name: str):
    """A glTF property, whether the library gave its object or the plain JSON dict."""
    return obj.get(name) if isinstance(obj, dict) else getattr(obj, name, None)


class _Gltf:
    """A glTF document's accessors, nodes and animation, every index and offset checked."""

    def __init__(self, path: Path):
        pygltflib = need("pygltflib", "gltf")
        try:
            with warnings.catch_warnings():  # its warnings restate what the checks below report
                warnings.simplefilter("ignore")
                self.doc = pygltflib.GLTF2.load(str(path))
        except Exception as e:  # the library raises whatever its parser meets
            raise MeshError(f"{path}: not a readable glTF file ({e})") from None
        if self.doc is None:
            raise MeshError(f"{path}: not a readable glTF file")
        packed = [e for e in self.doc.extensionsRequired or [] if e in COMPRESSED]
        if packed:
            raise MeshError(f"{path}: its geometry is compressed ({packed[0]}), which this reader does not decode: "
                            "write it uncompressed first (e.g. gltf-transform copy)")  # fmt: skip
        self.path = path
        self.buffers = []
        for k, b in enumerate(self.doc.buffers):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    data = self.doc.get_data_from_buffer_uri(b.uri)
            except Exception as e:
                raise MeshError(f"{path}: buffer {k} cannot be read ({e})") from None
            if data is None or len(data) < b.byteLength:
                raise MeshError(f"{path}: buffer {k} holds fewer than its {b.byteLength} bytes")
            self.buffers.append(bytes(data))
        self.parent: dict[int, int] = {}
        for k, node in enumerate(self.doc.nodes):
            for c in node.children or []:
                if not 0 <= c < len(self.doc.nodes) or c in self.parent:
                    raise MeshError(f"{path}: node {k} has a child that is not a node or has two parents")
                self.parent[c] = k

    def shown(self) -> list[int]:
        """The nodes of the scene shown (the default one, else the first), depth first; every
        node where the file has no scene."""
        doc = self.doc
        if not doc.scenes:
            return list(range(len(doc.nodes)))
        scene = doc.scene if doc.scene is not None and 0 <= doc.scene < len(doc.scenes) else 0
        out, todo, seen = [], list(reversed(doc.scenes[scene].nodes or [])), set()
        while todo:
            k = todo.pop()
            if not 0 <= k < len(doc.nodes) or k in seen:
                raise MeshError(f"{self.path}: the scene refers to node {k} twice or to no node")
            seen.add(k)
            out.append(k)
            todo.extend(reversed(doc.nodes[k].children or []))
        return out

    def _view(self, index: int, what: str) -> tuple[bytes, int, int | None]:
        views = self.doc.bufferViews
        if index is None or not 0 <= index < len(views):
            raise MeshError(f"{self.path}: {what} refers to no buffer view")
        v = views[index]
        if not 0 <= v.buffer < len(self.buffers):
            raise MeshError(f"{self.path}: buffer view {index} refers to no buffer")
        start = v.byteOffset or 0
        if start < 0 or start + v.byteLength > len(self.buffers[v.buffer]):
            raise MeshError(f"{self.path}: buffer view {index} runs past its buffer")
        return self.buffers[v.buffer][start : start + v.byteLength], v.byteLength, v.byteStride

    def _read(self, view: int | None, offset: int, count: int, ctype: int, width: int, what: str) -> np.ndarray:
        if ctype not in COMPONENTS or count < 0:
            raise MeshError(f"{self.path}: {what} has component type {ctype} or count {count}")
        dtype = np.dtype(COMPONENTS[ctype])
        if view is None:
            if count > MAX_ELEMENTS:
                raise MeshError(f"{self.path}: {what} has {count} elements and no buffer view")
            return np.zeros((count, width), dtype)
        data, _, stride = self._view(view, what)
        item = dtype.itemsize * width
        stride = stride or item
        if offset < 0 or stride < item or (count and offset + (count - 1) * stride + item > len(data)):
            raise MeshError(f"{self.path}: {what} runs past its buffer view")
        raw = np.frombuffer(data, np.uint8, count * stride - (stride - item) if count else 0, offset)
        if stride != item:
            raw = np.lib.stride_tricks.as_strided(np.pad(raw, (0, stride - item)), (count, stride), (stride, 1))
        return np.ascontiguousarray(raw.reshape(count, -1)[:, :item]).view(dtype).reshape(count, width)

    def accessor(self, index: int | None, what: str) -> np.ndarray:
        """Accessor ``index`` as ``(count, width)`` float64 (integers exact, normalized ones
        scaled to [0, 1] or [-1, 1]), sparse substitutions applied."""
        acc = self.doc.accessors
        if index is None or not 0 <= index < len(acc):
            raise MeshError(f"{self.path}: {what} refers to no accessor")
        a = acc[index]
        if a.type not in WIDTH:
            raise MeshError(f"{self.path}: {what} has accessor type {a.type!r}")
        width = WIDTH[a.type]
        out = self._read(a.bufferView, a.byteOffset or 0, a.count, a.componentType, width, what).astype(np.float64)
        s = a.sparse
        if s is not None and _get(s, "count"):
            n, ind, val = int(_get(s, "count")), _get(s, "indices"), _get(s, "values")
            idx = self._read(_get(ind, "bufferView"), _get(ind, "byteOffset") or 0, n, _get(ind, "componentType"), 1,
                             f"{what}'s sparse indices").ravel().astype(np.int64)  # fmt: skip
            if idx.min() < 0 or idx.max() >= a.count:
                raise MeshError(f"{self.path}: {what}'s sparse indices lie outside its {a.count} elements")
            out[idx] = self._read(_get(val, "bufferView"), _get(val, "byteOffset") or 0, n, a.componentType, width,
                                  f"{what}'s sparse values")  # fmt: skip
        if a.normalized and a.componentType in NORMALIZED:
            out = np.maximum(out / NORMALIZED[a.componentType], -1.0)
        if not np.all(np.isfinite(out)):
            raise MeshError(f"{self.path}: {what} holds a NaN or infinite number")
        return out

    def local(self, k: int, pose: dict) -> np.ndarray:
        """Node ``k``'s 4 x 4 local transform, with the animated ``pose[(k, path)]`` in place."""
        n = self.doc.nodes[k]
        if n.matrix is not None and not any((k, p) in pose for p in ("translation", "rotation", "scale")):
            return np.asarray(n.matrix, np.float64).reshape(4, 4).T  # glTF stores columns
        t = np.asarray(pose.get((k, "translation"), n.translation or (0, 0, 0)), np.float64)
        q = np.asarray(pose.get((k, "rotation"), n.rotation or (0, 0, 0, 1)), np.float64)
        s = np.asarray(pose.get((k, "scale"), n.scale or (1, 1, 1)), np.float64)
        out = np.eye(4)
        out[:3, :3] = _quaternion_matrix(q) * s[None, :]
        out[:3, 3] = t
        return out

    def world(self, k: int, pose: dict) -> np.ndarray:
        m, seen = self.local(k, pose), {k}
        while k in self.parent:
            k = self.parent[k]
            if k in seen:
                raise MeshError(f"{self.path}: the node hierarchy has a cycle")
            seen.add(k)
            m = self.local(k, pose) @ m
        return m


def _quaternion_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / max(float(np.linalg.norm(q)), 1e-300)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def _slerp(a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
    if np.dot(a, b) < 0:
        b = -b
    d = float(np.clip(np.dot(a, b), -1, 1))
    if d > 0.9995:
        q = a + u * (b - a)
    else:
        th = np.arccos(d)
        q = (np.sin((1 - u) * th) * a + np.sin(u * th) * b) / np.sin(th)
    return q / np.linalg.norm(q)


def _sample(times: np.ndarray, values: np.ndarray, mode: str, t: float, rotation: bool) -> np.ndarray:
    """An animation sampler's value at time ``t`` (held before the first key and after the last)."""
    if mode == "CUBICSPLINE":
        values = values.reshape(len(times), 3, -1)  # in-tangent, value, out-tangent
    if t <= times[0] or len(times) == 1:
        out = values[0, 1] if mode == "CUBICSPLINE" else values[0]
    elif t >= times[-1]:
        out = values[-1, 1] if mode == "CUBICSPLINE" else values[-1]
    else:
        k = int(np.searchsorted(times, t, side="right")) - 1
        dt = times[k + 1] - times[k]
        u = (t - times[k]) / dt if dt > 0 else 0.0
        if mode == "STEP":
            out = values[k]
        elif mode == "CUBICSPLINE":
            p0, m0, p1, m1 = values[k, 1], dt * values[k, 2], values[k + 1, 1], dt * values[k + 1, 0]
            u2, u3 = u * u, u * u * u
            out = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * m1
        elif rotation:
            out = _slerp(values[k], values[k + 1], u)
        else:
            out = values[k] + u * (values[k + 1] - values[k])
    return out / np.linalg.norm(out) if rotation else out


def _channels(g: _Gltf, animation: int) -> list[tuple]:
    """Animation ``animation``'s channels as (node, path, key times, values, interpolation)."""
    doc, path = g.doc, g.path
    out: list[tuple] = []
    if not doc.animations:
        return out
    if not 0 <= animation < len(doc.animations):
        names = ", ".join(f"{k} {a.name!r}" if a.name else str(k) for k, a in enumerate(doc.animations))
        raise MeshError(f"{path}: no animation {animation}; it has {len(doc.animations)}: {names}")
    anim = doc.animations[animation]
    for ch in anim.channels:
        if not 0 <= ch.sampler < len(anim.samplers) or ch.target.node is None:
            continue
        s = anim.samplers[ch.sampler]
        times = g.accessor(s.input, "an animation's key times").ravel()
        if len(times) == 0 or np.any(np.diff(times) < 0):
            raise MeshError(f"{path}: an animation's key times are empty or not increasing")
        values = g.accessor(s.output, "an animation's values")
        mode = s.interpolation or "LINEAR"
        keys = len(times) * (3 if mode == "CUBICSPLINE" else 1)  # a cubic spline's keys have two tangents
        if ch.target.path == "weights":  # scalars, one per morph target
            if values.size % keys:
                raise MeshError(f"{path}: an animation has {values.size} morph weights for {len(times)} keys")
            values = values.reshape(keys, -1)
        elif len(values) != keys:
            raise MeshError(f"{path}: an animation sampler has {len(values)} values for {len(times)} keys")
        out.append((ch.target.node, ch.target.path, times, values, mode))
    return out


def _strip_or_fan(index: np.ndarray, mode: int) -> np.ndarray:
    """The triangles of a TRIANGLE_STRIP (5) or TRIANGLE_FAN (6) as glTF orders their corners
    (strip: triangle i is v_i, v_{i+1+i%2}, v_{i+2-i%2}; fan: v_{i+1}, v_{i+2}, v_0), flat;
    those that repeat a vertex (a strip's joins) left out."""
    n = max(len(index) - 2, 0)
    i = np.arange(n)
    if mode == 5:
        tri = np.stack([index[i], index[i + 1 + i % 2], index[i + 2 - i % 2]], axis=1)
    else:
        tri = np.stack([index[i + 1], index[i + 2], np.full(n, index[0] if n else 0)], axis=1)
    keep = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])
    return tri[keep].ravel()


def _parts(g: _Gltf) -> list[tuple]:
    """The triangle primitives of the nodes shown, as (node index, node, positions, faces,
    uv or None, morph targets, skin or None); a skin is (joint nodes, inverse bind matrices,
    joints (V, 4n), weights (V, 4n) summing to 1, n the JOINTS_n sets)."""
    doc, path, parts = g.doc, g.path, []
    for k in g.shown():
        node = doc.nodes[k]
        if node.mesh is None:
            continue
        if not 0 <= node.mesh < len(doc.meshes):
            raise MeshError(f"{path}: node {k} refers to no mesh")
        for prim in doc.meshes[node.mesh].primitives:
            mode = 4 if prim.mode is None else prim.mode
            if mode not in (4, 5, 6):
                continue  # points and lines: no surface
            attr = prim.attributes
            pos = g.accessor(attr.POSITION, "POSITION")
            if pos.shape[1] != 3:
                raise MeshError(f"{path}: POSITION is not VEC3")
            faces = (g.accessor(prim.indices, "indices").ravel().astype(np.int64) if prim.indices is not None
                     else np.arange(len(pos)))  # fmt: skip
            if len(faces) and (faces.min() < 0 or faces.max() >= len(pos)):
                raise MeshError(f"{path}: a primitive's indices are not triangles of its {len(pos)} vertices")
            if mode != 4:
                faces = _strip_or_fan(faces, mode)
            elif len(faces) % 3:
                raise MeshError(f"{path}: a primitive's indices are not triangles of its {len(pos)} vertices")
            uv = g.accessor(attr.TEXCOORD_0, "TEXCOORD_0") if attr.TEXCOORD_0 is not None else None
            targets = [g.accessor(_get(t, "POSITION"), "a morph target") if _get(t, "POSITION") is not None
                       else np.zeros_like(pos) for t in (prim.targets or [])]  # fmt: skip
            if any(t.shape != pos.shape for t in targets):
                raise MeshError(f"{path}: a morph target's size differs from its mesh's")
            skin = None
            if node.skin is not None:
                if not 0 <= node.skin < len(doc.skins) or attr.JOINTS_0 is None or attr.WEIGHTS_0 is None:
                    raise MeshError(f"{path}: node {k}'s skin or its JOINTS_0/WEIGHTS_0 are missing")
                sk = doc.skins[node.skin]
                sets = 1  # JOINTS_n and WEIGHTS_n, four influences each: a rig with more has JOINTS_1 ...
                while (
                    getattr(attr, f"JOINTS_{sets}", None) is not None
                    and getattr(attr, f"WEIGHTS_{sets}", None) is not None
                ):
                    sets += 1
                influences = [g.accessor(getattr(attr, f"{kind}_{n}"), f"{kind}_{n}")
                              for n in range(sets) for kind in ("JOINTS", "WEIGHTS")]  # fmt: skip
                if any(a.shape != (len(pos), 4) for a in influences):
                    raise MeshError(f"{path}: JOINTS_n and WEIGHTS_n must be VEC4 per vertex")
                joints = np.hstack(influences[0::2]).astype(np.int64)
                weights = np.hstack(influences[1::2])
                if (
                    joints.min() < 0
                    or joints.max() >= len(sk.joints)
                    or any(not 0 <= j < len(doc.nodes) for j in sk.joints)
                ):
                    raise MeshError(f"{path}: a skin joint refers outside the skin or to no node")
                ibm = np.tile(np.eye(4), (len(sk.joints), 1, 1))
                if sk.inverseBindMatrices is not None:  # column-major in the file
                    m = g.accessor(sk.inverseBindMatrices, "inverseBindMatrices")
                    if m.shape[1] != 16:
                        raise MeshError(f"{path}: inverseBindMatrices is not MAT4")
                    ibm = m.reshape(-1, 4, 4).transpose(0, 2, 1)
                if len(ibm) != len(sk.joints):
                    raise MeshError(f"{path}: {len(ibm)} inverse bind matrices for {len(sk.joints)} joints")
                skin = (sk.joints, ibm, joints, weights / np.maximum(weights.sum(1, keepdims=True), 1e-300))
            parts.append((k, node, pos, faces.reshape(-1, 3), uv, targets, skin))
    return parts


def read_gltf(path: str | Path, frame_rate: float = 30.0, animation: int = 0) -> Sequence:
    """Every triangle mesh of a glTF scene (the default one), posed by its ``animation`` at
    ``frame_rate`` from its first key to its last (one frame when it has none): morph targets
    weighted, skins blended (linear), node transforms applied. TEXCOORD_0 becomes the
    sequence's ``vt``."""
    path = Path(path)
    g = _Gltf(path)
    doc = g.doc
    channels = _channels(g, animation)
    if channels:
        t0, t1 = min(c[2][0] for c in channels), max(c[2][-1] for c in channels)
        count = int(np.floor((t1 - t0) * frame_rate + 1e-6)) + 1
        if count > MAX_FRAMES:
            raise MeshError(f"{path}: {count} frames at {frame_rate:g} fps, more than {MAX_FRAMES}")
        clock = t0 + np.arange(count) / frame_rate
    else:
        clock = np.zeros(1)
    parts = _parts(g)
    if not parts:
        raise MeshError(f"{path}: no triangle mesh in the scene")
    check_size(path, len(clock), sum(len(p[2]) for p in parts))
    frames = np.empty((len(clock), sum(len(p[2]) for p in parts), 3))
    for t, now in enumerate(clock):
        pose = {(n, p): _sample(times, values, mode, now, p == "rotation") for n, p, times, values, mode in channels}
        at = 0
        for k, node, pos, _, _, targets, skin in parts:
            x = pos.copy()
            if targets:
                w = _get(node, "weights") or doc.meshes[node.mesh].weights or [0.0] * len(targets)
                w = pose.get((k, "weights"), w)
                w = np.asarray(w, np.float64).ravel()
                if len(w) != len(targets):
                    raise MeshError(f"{path}: node {k} has {len(w)} morph weights for {len(targets)} targets")
                x = x + np.tensordot(w, np.stack(targets), axes=1)
            h = np.concatenate([x, np.ones((len(x), 1))], axis=1)
            if skin is None:
                x = (h @ g.world(k, pose).T)[:, :3]
            else:  # the skinned mesh's own node transform does not apply (glTF 2.0, skins)
                joint_nodes, ibm, joints, weights = skin
                mats = np.stack([g.world(j, pose) @ m for j, m in zip(joint_nodes, ibm)])  # (J, 4, 4)
                blend = np.einsum("vk,vkij->vij", weights, mats[joints])
                x = np.einsum("vij,vj->vi", blend, h)[:, :3]
            frames[t, at : at + len(x)] = x
            at += len(x)
    faces, uvs, at = [], [], 0
    for _, _, pos, f, uv, _, _ in parts:
        faces.append(f + at)
        uvs.append(uv)
        at += len(pos)
    tex = corners = None
    if all(u is not None for u in uvs):
        tex = (np.concatenate(uvs) * [1, -1] + [0, 1]).astype(np.float32)  # glTF's v runs down, OBJ's up
        corners = np.concatenate(faces)
    names = [f"{path.name} at {now:.3f} s" for now in clock]
    return Sequence(frames, np.concatenate(faces), names, tex, corners)
