"""The 3D DWT of ``dwt.py`` on OpenCL (kernels in ``dwt.cl``), PoCL by default.

Queues are passed in or made once per :class:`OpenCLTransform` (``codec/cl.py`` chooses the
device); buffers are cached per transform, so one object should serve a whole clip. On a
CPU device an inverse in place (``out`` is the coefficients, from :meth:`OpenCLTransform.empty`)
runs in the host array itself: no device copy of the GOF, no copies to and from it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyopencl as cl

from geovideo.codec import cl as opencl
from geovideo.codec.transform import dwt

BLOCK = 16  # CB in dwt.cl: columns or pixels per work-item
ONE = (1, 1)  # work-group size of every launch (see dwt.cl)
PAGE = 4096  # host arrays a CPU device may use as its buffers start on a page (any runtime's alignment)


def _blocks(n: int) -> int:
    return -(-n // BLOCK)


def _filter(plan: dwt.Plan) -> np.int32:
    """The time kernels' ``filter`` argument."""
    return np.int32(dwt.TEMPORAL_FILTERS.index(plan.temporal_filter))


class OpenCLTransform:
    """Forward and inverse 3D DWT of ``(3, T, H, W)`` float32 GOFs on one OpenCL queue."""

    name = "opencl"

    def __init__(self, queue: cl.CommandQueue | None = None):
        queue = queue or opencl.queue()
        self.queue = queue
        self.context = queue.context
        self.device = queue.device
        self.program = opencl.program(self.context, Path(__file__).with_name("dwt.cl"))
        self._k = {name: cl.Kernel(self.program, name) for name in (
            "rows_forward", "rows_inverse", "columns_forward", "columns_inverse",
            "time_forward", "time_inverse", "scale")}  # fmt: skip
        self._weights: dict[tuple, tuple] = {}
        self._gofs: dict[int, cl.Buffer] = {}
        self._scratch: dict[int, cl.Buffer] = {}
        self.in_host = bool(self.device.type & cl.device_type.CPU)  # its buffers may be host arrays (USE_HOST_PTR)

    def empty(self, shape: tuple[int, ...]) -> np.ndarray:
        """A new float32 array of ``shape`` on a page boundary (``Transform.empty``)."""
        n = int(np.prod(shape)) * 4
        raw = np.empty(n + PAGE, np.uint8)
        start = -raw.ctypes.data % PAGE
        return raw[start : start + n].view(np.float32).reshape(shape)

    def _weight_buffers(self, plan: dwt.Plan, inverse: bool):
        """(spatial weights, temporal weights, matrix along time) for the forward transform, or
        their inverses for the inverse transform (the matrix: the KLT's, else a placeholder)."""
        key = (plan.frames, plan.height, plan.width, plan.spatial_levels, plan.temporal_levels, plan.temporal_filter,
               plan.temporal_basis, plan.component_weights, inverse)  # fmt: skip
        if key not in self._weights:
            if len(self._weights) > 8:
                self._weights.clear()
            flags = cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR
            weights = plan.inverse_weights() if inverse else (plan.weights(), plan.temporal_weights())
            matrix = plan.temporal_matrix(inverse) if plan.temporal_filter == "klt" else np.zeros(1)
            self._weights[key] = tuple(
                cl.Buffer(self.context, flags, hostbuf=np.ascontiguousarray(a, np.float32)) for a in (*weights, matrix)
            )
        return self._weights[key]

    def _chunk(self, plan: dwt.Plan) -> int:
        """Planes per launch of the spatial passes, hence the scratch's: one coordinate's on a
        CPU device, whose scratch is host memory, all three elsewhere (more work per launch)."""
        return plan.frames if self.in_host else 3 * plan.frames

    def _buffer(self, cache: dict, nbytes: int) -> cl.Buffer:
        if nbytes not in cache:
            if len(cache) > 2:
                cache.clear()
            cache[nbytes] = cl.Buffer(self.context, cl.mem_flags.READ_WRITE, nbytes)
        return cache[nbytes]

    def scratch(self, plan: dwt.Plan) -> cl.Buffer:
        """The scratch ``enqueue_forward`` and ``enqueue_inverse`` take, kept for the next GOF."""
        return self._buffer(self._scratch, self._chunk(plan) * plan.height * plan.width * 4)

    def buffers(self, plan: dwt.Plan) -> tuple[cl.Buffer, cl.Buffer]:
        """A device buffer for a GOF of ``plan`` and its ``scratch``, both kept for the next GOF."""
        return self._buffer(self._gofs, 3 * plan.frames * plan.height * plan.width * 4), self.scratch(plan)

    def _levels(self, plan: dwt.Plan):
        hs = dwt.band_lengths(plan.height, plan.spatial_levels)[:-1]
        ws = dwt.band_lengths(plan.width, plan.spatial_levels)[:-1]
        return list(zip(hs, ws))

    def _chunks(self, plan: dwt.Plan):
        """(first plane, planes) of each launch of a spatial pass."""
        slices, chunk = 3 * plan.frames, self._chunk(plan)
        return [(np.int32(first), min(chunk, slices - first)) for first in range(0, slices, chunk)]

    # The enqueue_* methods work on device buffers, for callers that keep data on the device.
    def enqueue_forward(self, a: cl.Buffer, b: cl.Buffer, plan: dwt.Plan) -> None:
        """Transform the GOF in ``a`` in place (``b``: the scratch of ``buffers``)."""
        q, k, (T, H, W) = self.queue, self._k, (plan.frames, plan.height, plan.width)
        slices, i32 = 3 * T, np.int32
        spatial, temporal, matrix = self._weight_buffers(plan, inverse=False)
        if plan.temporal_levels or plan.temporal_filter == "klt":
            k["time_forward"](
                q, (_blocks(H * W), 3), ONE, a, i32(T), i32(plan.temporal_levels), i32(H * W), _filter(plan), matrix
            )
        for h, w in self._levels(plan):
            for first, n in self._chunks(plan):
                k["rows_forward"](q, (h, n), ONE, a, b, i32(H), i32(W), i32(w), first)
                k["columns_forward"](q, (_blocks(w), n), ONE, b, a, i32(H), i32(W), i32(h), i32(w), first)
        k["scale"](q, (_blocks(H * W), slices), ONE, a, spatial, temporal, np.float32(1.0), i32(H * W), i32(T))

    def enqueue_inverse(self, a: cl.Buffer, b: cl.Buffer, plan: dwt.Plan, scale: float = 1.0, lod: int = 0) -> None:
        """Inverse-transform the coefficients in ``a`` (times ``scale``) in place; with
        ``lod`` > 0 the finest levels are skipped and the low band (top left of each plane,
        ``dwt.lod_shape``) holds the positions, as in ``dwt.inverse``."""
        q, k, (T, H, W) = self.queue, self._k, (plan.frames, plan.height, plan.width)
        slices, i32 = 3 * T, np.int32
        factor = np.float32(scale / dwt.lod_gain(lod))
        spatial, temporal, matrix = self._weight_buffers(plan, inverse=True)
        if plan.temporal_levels or plan.temporal_filter == "klt":  # time first, the weights on the way in
            k["time_inverse"](q, (_blocks(H * W), 3), ONE, a, i32(T), i32(plan.temporal_levels), i32(H * W),
                              _filter(plan), matrix, spatial, temporal, factor)  # fmt: skip
        else:
            k["scale"](q, (_blocks(H * W), slices), ONE, a, spatial, temporal, factor, i32(H * W), i32(T))
        for h, w in reversed(self._levels(plan)[lod:]):
            for first, n in self._chunks(plan):
                k["columns_inverse"](q, (_blocks(w), n), ONE, a, b, i32(H), i32(W), i32(h), i32(w), first)
                k["rows_inverse"](q, (h, n), ONE, b, a, i32(H), i32(W), i32(w), first)

    def _run(self, x: np.ndarray, plan: dwt.Plan, inverse: bool, scale: float = 1.0, then=None, lod: int = 0, out=None):
        if x.shape != plan.shape:
            raise ValueError(f"array shape {x.shape} does not match the plan's {plan.shape}")
        dwt.check_out(out, plan, lod)
        hl, wl = dwt.lod_shape(plan, lod)
        if then is not None and lod:
            raise ValueError("post-processing runs on full-size frames only")
        host = np.ascontiguousarray(x, dtype=np.float32)
        if inverse and out is host and self.in_host and host.ctypes.data % PAGE == 0:
            a = cl.Buffer(self.context, cl.mem_flags.READ_WRITE | cl.mem_flags.USE_HOST_PTR, hostbuf=host)
            self.enqueue_inverse(a, self.scratch(plan), plan, scale, lod)
            if then is not None:
                then(a)
            mapped, _ = cl.enqueue_map_buffer(self.queue, a, cl.map_flags.READ, 0, host.shape, host.dtype)
            mapped.base.release(self.queue)  # the map makes the host array hold the device's result
            return host
        a, b = self.buffers(plan)
        cl.enqueue_copy(self.queue, a, host)
        if inverse:
            self.enqueue_inverse(a, b, plan, scale, lod)
            if then is not None:
                then(a)
        else:
            self.enqueue_forward(a, b, plan)
        out = np.empty_like(host) if out is None else out  # host was copied to the device: out may be x
        cl.enqueue_copy(self.queue, out, a)
        return out if not lod else np.ascontiguousarray(out[..., :hl, :wl])

    def forward(self, gof: np.ndarray, plan: dwt.Plan) -> np.ndarray:
        return self._run(gof, plan, inverse=False)

    def inverse(
        self, coeffs: np.ndarray, plan: dwt.Plan, scale: float = 1.0, then=None, lod: int = 0, out=None
    ) -> np.ndarray:
        """The inverse transform (at level of detail ``lod``, see ``dwt.inverse``), new or read
        back into ``out`` (``Transform.inverse``); ``then(buffer)``, when given, is enqueued on
        the result on the device before it is read back (the decoder's post-processing)."""
        return self._run(coeffs, plan, inverse=True, scale=scale, then=then, lod=lod, out=out)
