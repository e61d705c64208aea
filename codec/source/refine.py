"""The refinement layer: what the geometry video leaves at the source vertices, coded as an
embedded stream of its own, so that a GOF's bytes keep lowering the error past the
remeshing floor down to a chosen precision.

For one GOF of ``t`` frames, the residual ``r (t, V, 3)`` is the source positions minus the
geometry video decoded from its first ``head`` bytes and sampled at the vertices
(``connectivity.sample``). Each vertex's residual is expressed in a frame of its own
(``local_frames``: the normal of the head's mesh, then two tangents), so that what the eye
and the surface distance see, the error along the normal, is coded first: the tangential
components are divided by a step ``TANGENT_WEIGHT`` times the normal's and so reach each
bit-plane that many planes later. It is then transformed along time by the GOF's synthesis
basis B (the clip's KLT when it has one; the identity otherwise), each vertex's values
multiplied by its weight (``vertex_weights``: its share of the surface, which the surface RMS
integrates over; tests/bench/rd.py measures what it gains), laid out on a small 2D
grid in the Morton order of the vertices' places in the square (neighbours on the surface
land in the same quadtree blocks) and coded by the same 3D-SPECK as the geometry video.

The full stream leaves every coefficient within its step, hence every vertex within
``g * sqrt(s_n^2 + 2 s_t^2)`` of its source position (``g = max_i sum_j |B_ij|``;
``normal_step`` picks the steps from the tolerance asked for).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from geovideo.codec import speck
from geovideo.codec.source import _vertices

TANGENT_WEIGHT = 4.0
"""The tangential components' step over the normal's: the tangents' bit-planes arrive two
planes after the normal's (chosen with tests/bench/rd.py against one step for x, y, z)."""


@dataclass(frozen=True)
class Layout:
    """Where each vertex's coefficients sit: ``slots (V,)`` flat indices into an ``height`` x
    ``width`` grid (powers of two, width = height or 2 x height); the other slots hold 0."""

    height: int
    width: int
    slots: np.ndarray

    @classmethod
    def for_uv(cls, uv: np.ndarray, twins: np.ndarray | None = None) -> Layout:
        """Slots in the Morton order of ``uv``; a vertex's twin (its representative, see
        ``connectivity.Connectivity``) shares its slot, so both decode to the same offset."""
        if twins is not None:
            own = np.flatnonzero(twins == np.arange(len(uv)))
            inner = cls.for_uv(uv[own])
            slot_of = np.empty(len(uv), np.int64)
            slot_of[own] = inner.slots
            return cls(inner.height, inner.width, slot_of[twins])
        V = len(uv)
        b = 0
        while (1 << (2 * b)) < V:
            b += 1  # square side 2^b holds V
        width = 1 << b
        height = width // 2 if width * width // 2 >= V and width > 1 else width
        q = np.rint(np.clip(uv, 0, 1) * 65535).astype(np.uint64)
        order = np.argsort(_interleave(q[:, 0], q[:, 1]), kind="stable")  # rank -> vertex
        rank = np.arange(V, dtype=np.uint64)
        x, y = _deinterleave(rank)  # the rank's place on the grid, in Morton order too
        slots = np.empty(V, dtype=np.int64)
        slots[order] = (y * np.uint64(width) + x).astype(np.int64)
        return cls(height, width, slots)


def _spread(v: np.ndarray) -> np.ndarray:
    """The bits of 16-bit ``v`` moved to the even positions of a 32-bit word."""
    v = v.astype(np.uint64) & np.uint64(0xFFFF)
    for shift, mask in ((8, 0x00FF00FF), (4, 0x0F0F0F0F), (2, 0x33333333), (1, 0x55555555)):
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


def _interleave(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return _spread(x) | (_spread(y) << np.uint64(1))


def _compact(v: np.ndarray) -> np.ndarray:
    v = v & np.uint64(0x55555555)
    for shift, mask in ((1, 0x33333333), (2, 0x0F0F0F0F), (4, 0x00FF00FF), (8, 0x0000FFFF)):
        v = (v | (v >> np.uint64(shift))) & np.uint64(mask)
    return v


def _deinterleave(code: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return _compact(code), _compact(code >> np.uint64(1))


def basis_gain(basis: np.ndarray | None) -> float:
    """max_i sum_j |B_ij|: how far a coefficient error of 1 can move a sample."""
    return 1.0 if basis is None else float(np.abs(basis).sum(axis=1).max())


def normal_step(tolerance: float, gain: float) -> float:
    """The normal component's step whose full stream keeps every vertex within ``tolerance``
    (Euclidean), the tangential ones' being ``TANGENT_WEIGHT`` times it; a little under, for
    the float32 rounding of the decoder's own arithmetic."""
    return 0.98 * tolerance / (gain * np.sqrt(1 + 2 * TANGENT_WEIGHT**2))


def tolerance(step: float, gain: float) -> float:
    """The tolerance whose ``normal_step`` is ``step``: how far the full stream may leave a vertex."""
    return step * gain * np.sqrt(1 + 2 * TANGENT_WEIGHT**2) / 0.98


def _steps(step: float) -> np.ndarray:
    return np.array([step, TANGENT_WEIGHT * step, TANGENT_WEIGHT * step])


MAX_WEIGHT = 8.0
"""The largest ``vertex_weights``: no vertex's values more than three bit-planes ahead."""


def vertex_weights(positions: np.ndarray, faces: np.ndarray, twins: np.ndarray | None = None) -> np.ndarray:
    """``(V,) float64``: what each vertex's coded values are multiplied by, from the mesh
    ``positions (V, 3)`` (the head's middle frame) with ``faces``: the square root of the
    vertex's share of the surface (a third of its faces' area) over the tenth percentile of
    the shares, within 1 .. ``MAX_WEIGHT``. The surface RMS is an integral over the surface:
    a vertex that stands for more of it reaches SPECK's bit-planes sooner. Weights of 1 or
    more keep the precision's bound. With ``twins``, shares are those of the welded surface,
    and a twin has its representative's weight."""
    faces = np.asarray(faces if twins is None else twins[faces], np.int64)
    p = np.asarray(positions, np.float64).T  # (3, V), as _cross takes its vectors
    x, y, z = _cross(p[:, faces[:, 1]] - p[:, faces[:, 0]], p[:, faces[:, 2]] - p[:, faces[:, 0]])
    # each face's third to its corners, summed in face order (as FORMAT.md writes it)
    share = np.bincount(faces.ravel(), np.repeat(np.sqrt(x * x + y * y + z * z) / 6, 3), minlength=p.shape[1])
    own = share if twins is None else share[twins == np.arange(len(share))]
    positive = own[own > 0]
    if not positive.size:
        return np.ones(len(share))
    w = np.clip(np.sqrt(share / np.quantile(positive, 0.1)), 1.0, MAX_WEIGHT)
    return w if twins is None else w[twins]


class SurfaceError:
    """The error the index's breakpoints give a decode of the source mesh: the mean over frames
    and vertices of the squared distance along the source's vertex normal, each vertex
    weighted by its share of the surface (a third of its faces' area, the shares averaging 1
    in each frame). The surface distance sees that, where an error per coordinate also counts
    the moves along the surface, which it hardly sees and which the refinement's tangents,
    coded planes later, leave for long: the ABR, which equalizes the index's errors across
    GOFs, would then take a GOF whose refinement has begun for worse than it is
    (tests/bench/streaming.py prints how closely the index follows the measured RMS).
    ``source (t, V, 3)`` with ``faces``; with ``twins``, normals are those of the surface
    welded across texture seams."""

    def __init__(self, source: np.ndarray, faces: np.ndarray, twins: np.ndarray | None = None):
        faces = np.asarray(faces, np.int64)
        self.source = np.asarray(source, np.float64)
        self.normals = vertex_normals(self.source, faces if twins is None else twins[faces])
        p = np.ascontiguousarray(self.source.transpose(2, 1, 0))  # (3, V, t)
        cross = _cross(p[:, faces[:, 1]] - p[:, faces[:, 0]], p[:, faces[:, 2]] - p[:, faces[:, 0]])
        area = np.sqrt(cross[0] ** 2 + cross[1] ** 2 + cross[2] ** 2) / 6  # (F, t): a third of each face's
        share = (_incidence(faces, p.shape[1]).astype(np.float64) @ area).T  # (t, V)
        mean = share.mean(axis=1, keepdims=True)
        self.shares = np.where(mean > 0, share / np.where(mean > 0, mean, 1), 1.0)
        self.bare = ~_nonzero(self.normals.transpose(2, 0, 1))  # (t, V): no normal (its faces have no area)

    def __call__(self, decoded: np.ndarray) -> float:
        """The error of ``decoded (t, V, 3)`` against the source; a vertex without a normal
        counts its error per coordinate."""
        gap = np.asarray(decoded, np.float64) - self.source
        along = np.einsum("tvi,tvi->tv", gap, self.normals) ** 2
        if self.bare.any():
            along[self.bare] = np.sum(gap[self.bare] ** 2, axis=-1) / 3
        return float(np.mean(along * self.shares))


def vertex_normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(t, V, 3) float32`` unit area-weighted vertex normals of ``positions (t, V, 3)``;
    (0, 0, 0) where a vertex's faces have no area."""
    return np.ascontiguousarray(_normals(positions, faces).transpose(2, 1, 0))


def _normals(positions: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``vertex_normals`` as ``(3, V, t)``: a component at a time, the layout the arithmetic
    here runs on (each operand one contiguous block, where x, y, z interleaved are not)."""
    t, V = positions.shape[:2]
    p = np.ascontiguousarray(np.asarray(positions, np.float32).transpose(2, 1, 0))  # (3, V, t)
    a = np.take(p, faces[:, 0], axis=1)  # (3, F, t), contiguous as p[:, faces[:, 0]] is not
    u, v = np.take(p, faces[:, 1], axis=1), np.take(p, faces[:, 2], axis=1)
    u -= a  # in place: three of these are the largest arrays here
    v -= a
    del a
    fn = _cross(u, v)
    incidence = _incidence(faces, V)
    return _unit(np.stack([incidence @ c for c in fn]))  # each vertex's sum over its faces, normalized


def _unit(v: np.ndarray) -> np.ndarray:
    """``v (3, ...)`` divided by its length; 0 where that is 0."""
    length = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return np.where(length > 0, v / np.where(length > 0, length, 1), 0).astype(np.float32)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``u x v`` of vectors ``(3, ...)``."""
    out = np.empty(np.broadcast_shapes(u.shape, v.shape), np.result_type(u, v))
    out[0] = u[1] * v[2] - u[2] * v[1]
    out[1] = u[2] * v[0] - u[0] * v[2]
    out[2] = u[0] * v[1] - u[1] * v[0]
    return out


def _incidence(faces: np.ndarray, vertices: int) -> sparse.csr_matrix:
    """``(V, F) float32``: 1 where a vertex is a corner of a face."""
    F = len(faces)
    ones = np.ones(3 * F, np.float32)
    return sparse.csr_matrix((ones, (faces.ravel(), np.repeat(np.arange(F), 3))), (vertices, F))


def local_frames(
    positions: np.ndarray, faces: np.ndarray, twins: np.ndarray | None = None, first: int = 0, count: int | None = None
) -> np.ndarray:  # fmt: skip
    """``(t, V, 3, 3) float32``: per frame and vertex, orthonormal columns (normal, tangent,
    bitangent) of the mesh ``positions (t, V, 3)`` with ``faces``. The tangent follows one
    direction per vertex across the GOF (perpendicular to its normal in the middle frame),
    so a residual that moves with the surface keeps its components; a vertex without a
    normal gets the axes x, y, z. With ``twins`` (``connectivity.Connectivity``), the normals
    are those of the surface welded across texture seams, and a twin has its representative's
    frame. ``first`` and ``count`` (all by default) ask for frames first .. first + count - 1
    only, the same floats. In C (c/vertices.c), equal to the bit to ``local_frames_reference``:
    an encoder and a decoder must choose the same tangents."""
    count = len(positions) - first if count is None else count
    if not (0 <= first and 0 <= count <= len(positions) - first):
        raise ValueError(f"frames {first}..{first + count - 1} of {len(positions)}")
    if twins is not None:
        return local_frames(positions, twins[faces], None, first, count)[:, twins]
    p = np.ascontiguousarray(positions, np.float32)
    out = np.empty((count, p.shape[1], 3, 3), np.float32)
    if count and p.shape[1]:
        _vertices.local_frames(p, len(p), np.ascontiguousarray(faces, np.int64), first, out)
    return out


def local_frames_reference(positions: np.ndarray, faces: np.ndarray, twins: np.ndarray | None = None) -> np.ndarray:
    """``local_frames`` in numpy."""
    if twins is not None:
        return local_frames_reference(positions, twins[faces])[:, twins]
    n = _normals(positions, faces)  # (3, V, t), as the rest of the arithmetic
    mid = n[:, :, n.shape[2] // 2]
    axis = np.eye(3, dtype=np.float32)[:, np.argmin(np.abs(mid), axis=0)]  # (3, V): the axis least along the normal
    a = _cross(mid, axis)[:, :, None]
    t1 = _unit(a - (n[0] * a[0] + n[1] * a[1] + n[2] * a[2]) * n)
    frames = np.empty((n.shape[2], n.shape[1], 3, 3), np.float32)
    for k, column in enumerate((n, t1, _cross(n, t1))):
        for i in range(3):
            frames[:, :, i, k] = column[i].T
    frames[~(_nonzero(t1) & _nonzero(n)).T] = np.eye(3)
    return frames


def _nonzero(v: np.ndarray) -> np.ndarray:
    """Whether each vector of ``v (3, ...)`` has a nonzero component."""
    return (v[0] != 0) | (v[1] != 0) | (v[2] != 0)


def encode(
    residual: np.ndarray, layout: Layout, step: float, basis: np.ndarray | None, frames: np.ndarray,
    max_bytes: int | None = None, weights: np.ndarray | None = None,
) -> tuple[bytes, list[tuple[int, np.ndarray]]]:  # fmt: skip
    """The embedded stream of ``residual (t, V, 3)`` in the ``local_frames`` ``frames`` with
    normal step ``step``, and its breakpoints ``(bytes, (3,) squared errors summed over the
    t * V values of the normal, tangent and bitangent components)``, in squared model
    units (SPECK's per block; with ``weights``, each vertex's error times its weight squared).
    ``basis`` is the ``(t, t)`` synthesis matrix (None: identity); the encoder inverts it, a
    decoder never does. ``weights (V,)``: ``vertex_weights``, each vertex's values multiplied by it."""
    t, V, _ = residual.shape
    r = np.einsum("tvij,tvi->tvj", frames, residual.astype(np.float64)) / _steps(step)  # local components
    if basis is not None:
        r = np.einsum("ij,jvc->ivc", np.linalg.inv(basis), r)
    if weights is not None:
        r *= weights[None, :, None]
    grid = np.zeros((3, t, layout.height * layout.width), dtype=np.float32)
    grid[:, :, layout.slots] = np.moveaxis(r, 2, 0)
    data, points = speck.encode(grid.reshape(3, t, layout.height, layout.width), max_bytes=max_bytes)
    return data, [(p.bytes, np.array(p.block_sqerr) * _steps(step) ** 2) for p in points]


FRAMES_AT_ONCE = 4
"""Frames whose local frames ``decode_at`` holds at a time: a few of a GOF's, not all."""


def components(data: bytes, count: int, layout: Layout, step: float, basis: np.ndarray | None,
               out: np.ndarray | None = None, scratch: bytearray | None = None,
               weights: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """``(3, count, V) float64``: each vertex's local components (normal, tangent, bitangent)
    from any prefix of its stream, divided by its ``weights`` (the encoder's: None for 1),
    along time through ``basis``, in model units; ``out`` and ``scratch`` are the SPECK
    decoder's (``speck.decode``), reused by a caller that decodes GOF after GOF."""
    grid, _ = speck.decode(data, count, layout.height, layout.width, out=out, scratch=scratch)
    grid = grid.reshape(3, count, -1)
    c = np.empty((3, count, len(layout.slots)))  # a component at a time: no GOF-sized temporaries
    for i in range(3):
        values = np.take(grid[i], layout.slots, axis=1).astype(np.float64)
        if weights is not None:
            values /= weights
        if basis is not None:
            np.matmul(basis, values, out=c[i])  # along time
        else:
            c[i] = values
    c *= _steps(step)[:, None, None]
    return c


def decode(
    data: bytes, count: int, layout: Layout, step: float, basis: np.ndarray | None, frames: np.ndarray,
    out: np.ndarray | None = None, scratch: bytearray | None = None, weights: np.ndarray | None = None,
) -> np.ndarray:  # fmt: skip
    """``(count, V, 3) float32``: the residual from any prefix of its stream, back in x, y, z
    through the ``local_frames`` ``frames`` (``components`` says the rest)."""
    c = components(data, count, layout, step, basis, out, scratch, weights)
    xyz = np.empty((count, c.shape[2], 3), np.float32)
    _vertices.to_xyz(np.ascontiguousarray(frames, np.float32), count, c, xyz)
    return xyz


def decode_at(
    data: bytes, count: int, layout: Layout, step: float, basis: np.ndarray | None, positions: np.ndarray,
    faces: np.ndarray, twins: np.ndarray | None = None, out: np.ndarray | None = None,
    scratch: bytearray | None = None, weights: np.ndarray | None = None,
) -> np.ndarray:  # fmt: skip
    """``decode`` in the local frames of the mesh ``positions (count, V, 3)`` with ``faces``
    (and ``twins``), made ``FRAMES_AT_ONCE`` frames at a time: a decoder's, in bounded memory.
    The same floats as ``decode`` with ``local_frames(positions, faces, twins)``."""
    c = components(data, count, layout, step, basis, out, scratch, weights)
    xyz = np.empty((count, c.shape[2], 3), np.float32)
    for first in range(0, count, FRAMES_AT_ONCE):
        n = min(FRAMES_AT_ONCE, count - first)
        frames = np.ascontiguousarray(local_frames(positions, faces, twins, first, n))  # with twins: a gather
        _vertices.to_xyz(frames, n, np.ascontiguousarray(c[:, first : first + n]), xyz[first : first + n])
    return xyz


def to_xyz_reference(frames: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``decode``'s last step (in C there, c/vertices.c) in numpy: ``(t, V, 3) float32`` from
    the local components ``c (3, t, V) float64`` through ``frames (t, V, 3, 3)``."""
    r = frames[..., 0] * c[0][..., None]  # (t, V, 3): the columns of each local frame, weighted
    r += frames[..., 1] * c[1][..., None]
    r += frames[..., 2] * c[2][..., None]
    return r.astype(np.float32)
