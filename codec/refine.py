"""The refinement layer: what the geometry video leaves at the source vertices, coded as an
embedded stream of its own, so that a GOF's bytes keep lowering the error past the
remeshing floor down to a chosen precision.

For one GOF of ``t`` frames, the residual ``r (t, V, 3)`` is the source positions minus the
geometry video decoded from its first ``head`` bytes and sampled at the vertices
(``source_mesh.sample``). It is transformed along time by the GOF's own synthesis basis B
(the clip's KLT when it has one; the identity otherwise), laid out on a small 2D grid in the
Morton order of the vertices' places in the square (neighbours on the surface land in the
same quadtree blocks) and coded by the same 3D-SPECK as the geometry video. With a step
``s`` the full stream leaves every coefficient within ``s``, hence every coordinate within
``s * max_i sum_j |B_ij|`` (``step_for`` picks ``s`` from the precision asked for).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import speck


@dataclass(frozen=True)
class Layout:
    """Where each vertex's coefficients sit: ``slots (V,)`` flat indices into an ``height`` x
    ``width`` grid (powers of two, width = height or 2 x height); the other slots hold 0."""

    height: int
    width: int
    slots: np.ndarray

    @classmethod
    def for_uv(cls, uv: np.ndarray) -> Layout:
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


def step_for(tolerance: float, basis: np.ndarray | None) -> float:
    """The coefficient step whose full stream keeps every coordinate within ``tolerance``
    (a little under, for the float32 rounding of the decoder's own arithmetic)."""
    return 0.98 * tolerance / basis_gain(basis)


def encode(
    residual: np.ndarray, layout: Layout, step: float, basis: np.ndarray | None, max_bytes: int | None = None
) -> tuple[bytes, list[tuple[int, float]]]:
    """The embedded stream of ``residual (t, V, 3)`` and its breakpoints ``(bytes, squared
    error summed over the t * V * 3 coordinates)``. ``basis`` is the ``(t, t)`` synthesis
    matrix (None: identity); the encoder inverts it, a decoder never does."""
    t, V, _ = residual.shape
    r = residual.astype(np.float64)
    if basis is not None:
        r = np.einsum("ij,jvc->ivc", np.linalg.inv(basis), r)
    grid = np.zeros((3, t, layout.height * layout.width), dtype=np.float32)
    grid[:, :, layout.slots] = np.moveaxis(r / step, 2, 0)
    data, points = speck.encode(grid.reshape(3, t, layout.height, layout.width), max_bytes=max_bytes)
    return data, [(p.bytes, p.sqerr * step * step) for p in points]


def decode(data: bytes, frames: int, layout: Layout, step: float, basis: np.ndarray | None) -> np.ndarray:
    """``(frames, V, 3) float32``: the residual from any prefix of its stream."""
    grid, _ = speck.decode(data, frames, layout.height, layout.width)
    c = grid.reshape(3, frames, -1)[:, :, layout.slots].astype(np.float64) * step  # (3, t, V)
    c = np.moveaxis(c, 0, 2)
    if basis is not None:
        c = np.einsum("ij,jvc->ivc", basis, c)
    return c.astype(np.float32)
