"""Stitching and directional Taubin smoothing on OpenCL (kernels in ``post.cl``): the twins
of ``stitch.stitch`` and ``smooth.choose_pairs`` + ``smooth.taubin``.

``enqueue`` works on a decoded GOF where the inverse DWT leaves it, a device buffer of
``(3, T, H, W)`` floats, so a player's decode never copies frames to the host in between.
The host methods ``stitch`` and ``smooth`` are for tests and for callers holding numpy frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyopencl as cl

from geovideo.codec import cl as opencl
from geovideo.codec.post import smooth as smoothing
from geovideo.codec.remesh.sampling import perimeter

CB = 128  # pixels per work-item, as in post.cl
ONE = (1, 1)
FRAMES_PER_PASS = 16  # frames smoothed together (a multiple of 8): a work-item per coordinate of 8 frames
SWEEP = 10  # Taubin passes per kernel (even): few enough that the rows they share stay in a CPU's cache


def _offset_table(N: int) -> np.ndarray:
    """``(17,) int32``: the row-major offset of each direction in an N-wide image (NONE: 0)."""
    return np.append(smoothing.DIRECTIONS[:, 0] * N + smoothing.DIRECTIONS[:, 1], 0).astype(np.int32)


def _groups(frames: int) -> int:
    """Packed groups (``post.cl``) of ``frames`` frames: x, y and z of each eight or fewer."""
    return 3 * -(-frames // 8)


def pair_offsets(pairs: np.ndarray) -> np.ndarray:
    """``(N * N, 2) int32``: row-major offsets of ``pairs (N, N, 2)`` directions (0 for NONE)."""
    return np.ascontiguousarray(_offset_table(pairs.shape[0])[pairs.reshape(-1, 2)])


class PostCL:
    def __init__(self, queue: cl.CommandQueue | None = None):
        queue = queue or opencl.queue()
        self.queue, self.context = queue, queue.context
        self.program = opencl.program(self.context, Path(__file__).with_name("post.cl"))
        self._k = {
            n: cl.Kernel(self.program, n)
            for n in (
                "stitch_gather",
                "stitch_scatter",
                "xyzw",
                "choose_pairs",
                "pack",
                "taubin_pass",
                "taubin_sweep",
                "unpack",
            )
        }
        # the sweep keeps the rows in cache but runs one work-item per group: for small CPUs
        self.sweep = queue.device.max_compute_units <= _groups(FRAMES_PER_PASS)
        self._const: dict[tuple, cl.Buffer] = {}
        self._scratch_size = 0
        self._scratch_bufs: tuple[cl.Buffer, cl.Buffer, cl.Buffer] | None = None
        self._means_count = 0
        self._means_buf: cl.Buffer | None = None

    def _buffer(self, key: tuple, array: np.ndarray) -> cl.Buffer:
        """A read-only device copy of ``array``, made once per ``key``."""
        if key not in self._const:
            if len(self._const) > 16:
                self._const.clear()
            self._const[key] = cl.Buffer(
                self.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=array
            )
        return self._const[key]

    def _scratch(self, size: int) -> tuple[cl.Buffer, cl.Buffer, cl.Buffer]:
        """The smoothing's buffers: pair offsets (int2 per pixel) and two of FRAMES_PER_PASS
        packed frames."""
        if self._scratch_size != size or self._scratch_bufs is None:
            mf, n = cl.mem_flags.READ_WRITE, size * size
            packed = 12 * FRAMES_PER_PASS  # three float32 coordinates a frame
            self._scratch_bufs = (cl.Buffer(self.context, mf, n * 8), cl.Buffer(self.context, mf, n * packed),
                                  cl.Buffer(self.context, mf, n * packed))  # fmt: skip
            self._scratch_size = size
        return self._scratch_bufs

    def _means(self, count: int) -> cl.Buffer:
        if self._means_count < count or self._means_buf is None:
            self._means_buf = cl.Buffer(self.context, cl.mem_flags.READ_WRITE, 4 * count)
            self._means_count = count
        return self._means_buf

    def enqueue(
        self,
        a: cl.Buffer,
        frames: int,
        size: int,
        boundary_map: np.ndarray | None,
        mask: np.ndarray | None,
        iterations: int = smoothing.ITERATIONS,
        pairs: np.ndarray | None = None,
        per: np.ndarray | None = None,
    ) -> None:
        """Stitch (when ``boundary_map`` is given) and smooth (when ``mask`` is given) the
        ``(3, frames, size, size)`` GOF in buffer ``a``, in place. The pairs are chosen on the
        GOF's middle frame (``smooth.smooth_gof``) unless ``pairs (N, N, 2)`` directions are
        given; ``per`` the pixels the map maps (``stitch.stitch``)."""
        q, k, i32 = self.queue, self._k, np.int32
        HW = size * size
        plane = i32(frames * HW)
        if boundary_map is not None:
            per = perimeter(size) if per is None else per
            n = len(per)
            flat = (per[:, 0] * size + per[:, 1]).astype(np.int32)
            per_buf = self._buffer(("per", size, flat.tobytes()), flat)
            m = np.ascontiguousarray(boundary_map, dtype=np.int32)
            map_buf = self._buffer(("map", size, m.tobytes()), m)
            means = self._means(3 * frames * n)
            k["stitch_gather"](q, (n, 1, frames), None, a, means, per_buf, map_buf, i32(n), i32(HW), plane)
            k["stitch_scatter"](q, (n, 1, frames), None, a, means, per_buf, i32(n), i32(HW), plane)
        if mask is not None and iterations > 0:
            offsets, x4, y4 = self._scratch(size)
            grid = (-(-size // CB), size)
            if pairs is None:
                m8 = np.ascontiguousarray(mask, dtype=np.uint8)
                mask_buf = self._buffer(("mask", size, m8.tobytes()), m8)
                k["xyzw"](q, grid, ONE, a, x4, i32(size), i32(size), i32(frames // 2), plane)
                k["choose_pairs"](q, grid, ONE, x4, mask_buf, offsets, i32(size), i32(size))
            else:
                cl.enqueue_copy(q, offsets, pair_offsets(pairs))
            for t0 in range(0, frames, FRAMES_PER_PASS):
                count = min(FRAMES_PER_PASS, frames - t0)
                k["pack"](q, grid, ONE, a, x4, i32(size), i32(size), i32(t0), i32(count), plane)
                self._taubin(x4, y4, offsets, iterations, size, _groups(count))
                k["unpack"](q, grid, ONE, x4, a, i32(size), i32(size), i32(t0), i32(count), plane)

    def _taubin(self, x4: cl.Buffer, y4: cl.Buffer, offsets: cl.Buffer, iterations: int, size: int,
                groups: int) -> None:  # fmt: skip
        """The passes on the first ``groups`` packed groups in ``x4``, which hold the result
        (``y4``: scratch)."""
        q, i32 = self.queue, np.int32
        lm = np.float32(smoothing.LAMBDA), np.float32(smoothing.MU)
        if self.sweep:
            for p0 in range(0, 2 * iterations, SWEEP):
                passes = i32(min(SWEEP, 2 * iterations - p0))  # even: every sweep starts and ends in x4
                self._k["taubin_sweep"](q, (groups,), (1,), x4, y4, offsets, passes, *lm, i32(size), i32(size))
            return
        for _ in range(iterations):
            for src, dst, c in ((x4, y4, lm[0]), (y4, x4, lm[1])):
                self._k["taubin_pass"](q, (-(-size // CB), size, groups), (1, 1, 1), src, dst, offsets, c,
                                       i32(size), i32(size))  # fmt: skip

    def choose_pairs(self, frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``smooth.choose_pairs`` on the device: ``(N, N, 2) uint8`` directions."""
        N = frame.shape[0]
        mf = cl.mem_flags
        x4 = np.zeros((N, N, 4), dtype=np.float32)
        x4[..., :3] = frame
        xb = cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=x4)
        mb = cl.Buffer(self.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(mask, np.uint8))
        ob = cl.Buffer(self.context, mf.WRITE_ONLY, N * N * 8)
        self._k["choose_pairs"](self.queue, (-(-N // CB), N), ONE, xb, mb, ob, np.int32(N), np.int32(N))
        offsets = np.empty((N * N, 2), dtype=np.int32)
        cl.enqueue_copy(self.queue, offsets, ob)
        directions = np.argmax(offsets[..., None] == _offset_table(N), axis=-1)  # offsets are distinct for N > 6
        return directions.astype(np.uint8).reshape(N, N, 2)

    def _run(self, frames: np.ndarray, boundary_map, mask, iterations, pairs=None, per=None) -> np.ndarray:
        T, N = frames.shape[0], frames.shape[1]
        host = np.array(np.moveaxis(frames, -1, 0), dtype=np.float32, order="C")  # (3, T, N, N), always a copy
        mf = cl.mem_flags.READ_WRITE
        a = cl.Buffer(self.context, mf, host.nbytes)
        cl.enqueue_copy(self.queue, a, host)
        self.enqueue(a, T, N, boundary_map, mask, iterations, pairs, per)
        cl.enqueue_copy(self.queue, host, a)
        return np.moveaxis(host, 0, -1)

    def apply(self, frames: np.ndarray, boundary_map: np.ndarray | None, mask: np.ndarray | None,
              per: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
        """Stitch, then smooth, ``frames (T, N, N, 3)`` (either step skipped when its argument is None)."""
        return self._run(frames, boundary_map, mask, smoothing.ITERATIONS, per=per)

    def stitch(self, frames: np.ndarray, boundary_map: np.ndarray, per: np.ndarray | None = None) -> np.ndarray:
        """``stitch.stitch`` of ``frames (T, N, N, 3)``."""
        return self._run(frames, boundary_map, None, 0, per=per)

    def smooth(
        self, frames: np.ndarray, mask: np.ndarray, pairs: np.ndarray | None = None,
        iterations: int = smoothing.ITERATIONS,
    ) -> np.ndarray:  # fmt: skip
        """``smooth.smooth_gof(frames, mask)`` (or ``smooth.taubin`` of each frame with the
        given ``pairs`` and ``iterations``) of ``frames (T, N, N, 3)``."""
        return self._run(frames, None, mask, iterations, pairs)
