"""A geometry video's GOFs in a .gvs file and back: what the encoder (``encode``) and
decoders share, and ``ClipDecoder``, which turns any prefix of a GOF's payload back into
frames (3D-SPECK, then the inverse 3D DWT on a transform backend: ``dwt`` numpy reference
or ``dwt_cl`` OpenCL).
"""

from __future__ import annotations

import functools

import numpy as np

from geovideo.codec import post, speck
from geovideo.codec.container import ClipHeader, GofEntry
from geovideo.codec.source import connectivity, refine
from geovideo.codec.transform import Transform, default_transform, dwt

DEFAULT_SPATIAL_LEVELS = 6
"""CDF 9/7 levels in space, fewer where the coarsest band would be smaller than 4 x 4
(``default_spatial_levels``). The paper uses 4; 6 leaves the coarsest band 4 x 4 at 256^2
and 8 x 8 at 512^2, and needs fewer bits at equal RMS, most of the gain below 1 bpv
(``tests/bench/rd.py --spatial-levels 4`` is the comparison)."""


def default_spatial_levels(height: int, width: int) -> int:
    """``DEFAULT_SPATIAL_LEVELS``, or fewer so that the coarsest band keeps 4 x 4 samples."""
    levels, n = 0, min(height, width)
    while levels < DEFAULT_SPATIAL_LEVELS and (n + 1) // 2 >= 4:
        n, levels = (n + 1) // 2, levels + 1
    return levels


def gof_plan(header: ClipHeader, frames: int) -> dwt.Plan:
    """The 3D DWT's plan for GOFs of ``frames`` of the clip of ``header``."""
    basis = header.basis(frames) if header.temporal_filter == "klt" else b""
    return dwt.Plan.for_shape(
        frames, header.height, header.width, header.spatial_levels, header.temporal_levels, header.temporal_filter,
        basis, header.weights(frames),
    )  # fmt: skip


def head_bytes(header: ClipHeader, k: int, nbytes: int) -> int:
    """Of the first ``nbytes`` bytes of GOF ``k``'s payload, those of the geometry video."""
    return min(nbytes, header.heads[k]) if header.heads else nbytes


def refinement_gain(header: ClipHeader) -> float:
    """How far a refinement coefficient's error of 1 can move a sample, at worst over the
    clip's GOF lengths (``refine.basis_gain`` of each one's ``synthesis``)."""
    return max(refine.basis_gain(synthesis(header, n)) for n in header.basis_lengths)


def synthesis(header: ClipHeader, frames: int) -> np.ndarray | None:
    """The refinement's basis along time for GOFs of ``frames``: the clip's KLT (the plan's
    synthesis matrix), else None."""
    return gof_plan(header, frames).temporal_matrix(True) if header.temporal_filter == "klt" else None


def prefix_for_bpv(header: ClipHeader, gofs: list[GofEntry], bpv: float, index_bytes: int) -> list[int]:
    """Bytes to take from each GOF so that header, index and prefixes come to ``bpv``: the
    same bpv for every GOF, as the paper does. Sharing them at equal slope of the index's
    error curves did no better in tests/bench/rd.py, with the errors per sample and again
    with a source mesh's errors along the normals (``refine.SurfaceError``), so it was not
    kept."""
    vertices = header.counted_vertices
    total = bpv * vertices * header.frames / 8 - index_bytes
    return [max(0, min(g.length, int(total * g.frames / header.frames))) for g in gofs]


class ClipDecoder:
    """Decodes GOFs of one clip from whatever prefix of their payload is at hand."""

    def __init__(self, header: ClipHeader, transform: Transform | None = None):
        self.header = header
        self.transform = transform or default_transform()
        self._scratch: dict[tuple, bytearray] = {}

    def decode_coefficients(self, k: int, data: bytes) -> tuple[np.ndarray, speck.DecodeInfo]:
        """SPECK-decode GOF ``k`` from a prefix of its payload, in quantization steps, into a
        new array (``decode_gof`` has the inverse transform write the frames over it)."""
        h = self.header
        out, scratch = self._speck_buffers((3, h.gof_frames(k), h.height, h.width))
        return speck.decode(data, h.gof_frames(k), h.height, h.width, out=out, scratch=scratch)

    def _speck_buffers(self, shape: tuple[int, ...]) -> tuple[np.ndarray, bytearray]:
        """A new output for the SPECK decoder's blocks of ``shape``, and its scratch, made once."""
        if shape not in self._scratch:
            self._scratch[shape] = speck.scratch_for(*shape[1:])
        return self.transform.empty(shape), self._scratch[shape]

    @functools.cached_property
    def _layout(self) -> refine.Layout:
        return refine.Layout.for_uv(self.header.source.uv, self.header.source.twins)

    def decode_source(
        self, k: int, data: bytes, processor: post.Processor | None = None, lod: int = 0, keep_frames: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, speck.DecodeInfo]:
        """GOF ``k`` at the source vertices from a prefix of its payload: ``(positions (t, V, 3)
        float32, frames (t, H, W, 3), info)``. Within the geometry video's bytes the frames are
        post-processed by ``processor`` and sampled; past them, the frames are the geometry
        video's own (what the encoder measured its refinement against), the positions their
        samples plus the refinement decoded from the rest (at ``lod`` 0 only: it refines the
        full-size frames' samples). ``keep_frames`` False drops the frames once sampled (None
        in their place): what a player asks, which needs the positions alone."""
        h = self.header
        if h.source is None:
            raise ValueError("the file has no connectivity block")
        head = head_bytes(h, k, len(data))
        refined = len(data) > head and h.refine_step > 0 and lod == 0  # it refines the full-size samples
        decoded, info = self.decode_gof(k, data[:head], None if refined else processor, lod)
        at = connectivity.sample(decoded, h.source.uv)
        frames = decoded if keep_frames else None
        del decoded  # without keep_frames, gone before the refinement's own arrays are made
        if refined:
            n = h.gof_frames(k)
            layout = self._layout
            out, scratch = self._speck_buffers((3, n, layout.height, layout.width))
            weights = refine.vertex_weights(at[n // 2], h.source.faces, h.source.twins)
            at += refine.decode_at(data[head:], n, layout, h.refine_step, synthesis(h, n), at, h.source.faces,
                                   h.source.twins, out, scratch, weights)  # fmt: skip
        return at, frames, info

    def decode_gof(
        self, k: int, data: bytes, processor: post.Processor | None = None, lod: int = 0
    ) -> tuple[np.ndarray, speck.DecodeInfo]:
        """Frames ``(t, H, W, 3)`` float32 of GOF ``k`` from a prefix of its payload, after
        ``processor`` (a ``post.PostProcessor``) when given: on the device, right after the
        inverse DWT, when both run on the same OpenCL queue.

        ``lod`` > 0 gives coarser frames (``dwt.lod_shape``: N/2, N/4, ...) from the low band
        of the ``lod`` finest levels, which are not synthesized. Every coefficient is still
        entropy-decoded (each bit's context depends on the ones before it); the inverse DWT's
        finest levels, and the renderer's work, are what it saves. The side information
        describes full-size frames, so ``processor`` must be None."""
        if not 0 <= k < self.header.gof_count:
            raise IndexError(f"GOF {k} of {self.header.gof_count}")
        if lod and processor is not None:
            raise ValueError("post-processing runs on full-size frames only (lod 0)")
        data = data[: head_bytes(self.header, k, len(data))]  # a refinement is not the video's
        coeffs, info = self.decode_coefficients(k, data)
        plan = gof_plan(self.header, coeffs.shape[1])
        dwt.lod_shape(plan, lod)  # ValueError past the transform's depth
        queue = self.transform.queue
        on_queue = processor is not None and processor.cl is not None and queue is processor.cl.queue
        device = processor if on_queue else None
        on_device = device is not None
        then = None if device is None else (lambda buf: device.enqueue(buf, coeffs.shape[1], k, len(data)))
        # the frames over the coefficients, which are read first: no second GOF-sized array
        samples = self.transform.inverse(coeffs, plan, scale=self.header.step, then=then, lod=lod,
                                         out=None if lod else coeffs)  # fmt: skip
        frames = np.moveaxis(samples, 0, 3)  # a view of the transform's planar array
        if processor is not None and not on_device:
            # stitching and smoothing commute with the shift to the centre
            frames = processor.apply(frames, k, len(data))
        frames += np.asarray(self.header.center, dtype=np.float32)
        return frames, info
