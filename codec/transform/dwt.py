"""3D wavelet transform of one group of frames (paper, Sect. 3.2): the numpy reference.

A GOF is an array ``(3, T, H, W)``: the x, y and z planes of T geometry images. The forward
transform applies a 1D transform along time (``temporal_levels`` dyadic levels), then a 2D
CDF 9/7 transform by lifting with whole-sample symmetric extension to every temporal slice
(``spatial_levels`` Mallat levels), and finally scales every subband by the l2 norm of its
synthesis functions so that the transform is energy preserving: an error of energy E added
to the coefficients of any subband comes back as an error of about E in the samples. That is
what makes the bit-planes of all subbands comparable for 3D-SPECK.

Along time the paper uses orthonormal Haar (``"haar"``). CDF 9/7 along time too (``"cdf97"``,
the same lifting as in space) is ours: a pixel of a geometry video follows one point of the
surface, whose trajectory is smooth, and the longer filter predicts it better than a
two-frame average does (``tests/bench/rd.py --methods ours-cdf97,ours-haar`` compares them;
the sample-domain error falls more than the surface distance, which does not see the part
of it that lies along the surface).

Better still, and the encoder's default, is the Karhunen-Loeve transform along time
(``"klt"``, ours): one orthonormal T x T basis per GOF length for the whole clip, the
eigenvectors of the samples' second moments along time (``klt_basis``), stored in the
header as float16 (512 bytes for 16 frames) and used as the synthesis matrix, its inverse
for analysis. A gallop or a dance repeats a few modes of motion, which a fixed filter
cannot know; the basis learns them. Its components come out by falling energy, so
3D-SPECK's splits along time separate the strong ones from the weak as they do bands. Its
gain grows with the GOF: 48 frames hold a gallop's whole cycle (tests/bench/rd.py --gof 48).

Layout after the transform, along each axis: ``[low | high]`` with the low band first and
``ceil(n / 2)`` long, recursively on the low band (Mallat order). Any length ``n >= 1`` works;
an axis shorter than 2 is not split further.

The OpenCL version in ``dwt_cl.py`` computes the same thing, and its inverse the same
floats (``inverse`` says why); tests compare the two. So does the C version of the inverse's
KLT along time and spatial levels (``c/dwt.c``), which the inverse here runs on
(``reference=True``: the numpy steps, which stay as its reference).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from geovideo.codec.transform import _dwt

# CDF 9/7 lifting constants (Daubechies & Sweldens 1998; JPEG 2000 Part 1, Annex F).
ALPHA = -1.586134342059924
BETA = -0.052980118572961
GAMMA = 0.882911075530934
DELTA = 0.443506852043971
KAPPA = 1.230174104914001
LOW_SCALE = 1.0 / KAPPA
HIGH_SCALE = KAPPA

MAX_LEVELS = 8


def max_levels(n: int) -> int:
    """How many dyadic levels an axis of length ``n`` allows (each needs a length >= 2)."""
    levels = 0
    while n >= 2 and levels < MAX_LEVELS:
        n = (n + 1) // 2
        levels += 1
    return levels


def band_lengths(n: int, levels: int) -> list[int]:
    """Lengths of the low band after 0, 1, ..., ``levels`` levels: ``[n, ceil(n/2), ...]``."""
    lengths = [n]
    for _ in range(levels):
        lengths.append((lengths[-1] + 1) // 2)
    return lengths


# --------------------------------------------------------------------------- 1D lifting
def _part(x: np.ndarray, axis: int, start: int | None, stop: int | None, step: int | None = None) -> np.ndarray:
    """``x[start:stop:step]`` along ``axis`` (a view)."""
    index = [slice(None)] * x.ndim
    index[axis] = slice(start, stop, step)
    return x[tuple(index)]


def _work(x: np.ndarray) -> np.dtype:
    """The float type an inverse computes ``x`` in: float32 stays float32, as a device
    computes (the decoder's coefficients are float32), anything else float64."""
    return np.dtype(np.float32 if x.dtype == np.float32 else np.float64)


def _right_sums(s: np.ndarray, nd: int, axis: int) -> np.ndarray:
    """``s[i] + s[i + 1]`` along ``axis`` for the ``nd`` odd samples, by whole-sample
    symmetric extension: past the end, the right neighbour of d[i] (position 2i + 1) mirrors
    to s[i] itself."""
    ns = s.shape[axis]
    shape = list(s.shape)
    shape[axis] = nd
    out = np.empty(shape, s.dtype)
    m = min(nd, ns - 1)
    np.add(_part(s, axis, 0, m), _part(s, axis, 1, m + 1), out=_part(out, axis, 0, m))
    if nd > m:
        np.add(_part(s, axis, ns - 1, ns), _part(s, axis, ns - 1, ns), out=_part(out, axis, m, nd))
    return out


def _left_sums(d: np.ndarray, ns: int, axis: int) -> np.ndarray:
    """``d[i - 1] + d[i]`` along ``axis`` for the ``ns`` even samples, by whole-sample
    symmetric extension: d[-1] mirrors to d[0], and past the end d[nd] to d[nd - 1]."""
    nd = d.shape[axis]
    shape = list(d.shape)
    shape[axis] = ns
    out = np.empty(shape, d.dtype)
    np.add(_part(d, axis, 0, 1), _part(d, axis, 0, 1), out=_part(out, axis, 0, 1))
    np.add(_part(d, axis, 0, nd - 1), _part(d, axis, 1, nd), out=_part(out, axis, 1, nd))
    if ns > nd:
        np.add(_part(d, axis, nd - 1, nd), _part(d, axis, nd - 1, nd), out=_part(out, axis, nd, ns))
    return out


def cdf97_forward_1d(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """One level of CDF 9/7 along ``axis``: ``n`` samples -> [low | high]. The neighbours are
    slices, not gathers: along the first axis of an image they are whole rows."""
    n = x.shape[axis]
    if n < 2:
        return x.copy()
    s = _part(x, axis, 0, None, 2).astype(np.float64)
    d = _part(x, axis, 1, None, 2).astype(np.float64)
    ns, nd = s.shape[axis], d.shape[axis]
    d += ALPHA * _right_sums(s, nd, axis)
    s += BETA * _left_sums(d, ns, axis)
    d += GAMMA * _right_sums(s, nd, axis)
    s += DELTA * _left_sums(d, ns, axis)
    return np.concatenate([s * LOW_SCALE, d * HIGH_SCALE], axis=axis)


def cdf97_inverse_1d(y: np.ndarray, axis: int = -1) -> np.ndarray:
    """Inverse of :func:`cdf97_forward_1d` along ``axis``, in ``_work(y)``."""
    n = y.shape[axis]
    if n < 2:
        return y.copy()
    ns, work = (n + 1) // 2, _work(y)
    s = _part(y, axis, 0, ns).astype(work) * work.type(KAPPA)  # the device's multiplies, not / LOW_SCALE
    d = _part(y, axis, ns, None).astype(work) * (work.type(1) / work.type(KAPPA))
    nd = d.shape[axis]
    s -= DELTA * _left_sums(d, ns, axis)
    d -= GAMMA * _right_sums(s, nd, axis)
    s -= BETA * _left_sums(d, ns, axis)
    d -= ALPHA * _right_sums(s, nd, axis)
    x = np.empty(y.shape, dtype=work)
    _part(x, axis, 0, None, 2)[...] = s
    _part(x, axis, 1, None, 2)[...] = d
    return x


def haar_forward_1d(x: np.ndarray) -> np.ndarray:
    """One orthonormal Haar level along the last axis, [low | high]; an odd last sample is
    copied to the end of the low band (so the transform stays orthonormal)."""
    n = x.shape[-1]
    if n < 2:
        return x.astype(np.float64)
    a = x[..., 0 : n - 1 : 2].astype(np.float64)
    b = x[..., 1::2].astype(np.float64)
    low = (a + b) * np.sqrt(0.5)
    high = (a - b) * np.sqrt(0.5)
    if n % 2:
        low = np.concatenate([low, x[..., -1:].astype(np.float64)], axis=-1)
    return np.concatenate([low, high], axis=-1)


def haar_inverse_1d(y: np.ndarray) -> np.ndarray:
    """Inverse of :func:`haar_forward_1d`, in ``_work(y)``."""
    n, work = y.shape[-1], _work(y)
    if n < 2:
        return y.astype(work)
    ns, nd = (n + 1) // 2, n // 2
    low, high = y[..., :nd].astype(work), y[..., ns:].astype(work)
    x = np.empty(y.shape, dtype=work)
    x[..., 0 : 2 * nd : 2] = (low + high) * work.type(np.sqrt(0.5))
    x[..., 1 : 2 * nd : 2] = (low - high) * work.type(np.sqrt(0.5))
    if n % 2:
        x[..., -1] = y[..., ns - 1]
    return x


def _multilevel(x: np.ndarray, axis: int, levels: int, step) -> np.ndarray:
    """Apply ``step`` on the low band of ``axis`` for ``levels`` levels (forward order)."""
    x = np.moveaxis(np.array(x, dtype=np.float64), axis, -1)
    for n in band_lengths(x.shape[-1], levels)[:-1]:
        x[..., :n] = step(x[..., :n])
    return np.moveaxis(x, -1, axis)


def _multilevel_inverse(x: np.ndarray, axis: int, levels: int, step) -> np.ndarray:
    x = np.moveaxis(np.array(x, dtype=_work(x)), axis, -1)
    for n in reversed(band_lengths(x.shape[-1], levels)[:-1]):
        x[..., :n] = step(x[..., :n])
    return np.moveaxis(x, -1, axis)


# --------------------------------------------------------------------------- subband weights
@functools.lru_cache(maxsize=32)
def synthesis_norms(n: int, levels: int) -> tuple[np.ndarray, np.ndarray]:
    """RMS l2 norm of the 1D synthesis functions of each band after ``l`` levels.

    Returns ``(low, high)``, each ``(levels + 1,)`` float64: ``low[l]`` for the low band of an
    ``l``-level decomposition of a length-``n`` signal, ``high[l]`` for its level-``l`` high
    band (``high[0]`` unused). Computed exactly, by synthesizing every impulse, in chunks.
    """
    low = np.ones(levels + 1)
    high = np.ones(levels + 1)
    lengths = band_lengths(n, levels)
    for lev in range(1, levels + 1):
        sums = np.zeros(2)
        for start in range(0, lengths[lev - 1], 256):
            idx = np.arange(start, min(start + 256, lengths[lev - 1]))
            impulses = np.zeros((idx.size, n))
            impulses[np.arange(idx.size), idx] = 1.0
            synth = _multilevel_inverse(impulses, -1, lev, cdf97_inverse_1d)
            energy = np.sum(synth**2, axis=-1)
            is_high = idx >= lengths[lev]
            sums += [energy[~is_high].sum(), energy[is_high].sum()]
        n_low, n_high = lengths[lev], lengths[lev - 1] - lengths[lev]
        low[lev] = np.sqrt(sums[0] / n_low)
        high[lev] = np.sqrt(sums[1] / n_high) if n_high else 1.0
    return low, high


def _band_levels(n: int, levels: int) -> np.ndarray:
    """``(n,)`` int: the level whose high band holds each index, ``levels + 1`` for the low band."""
    lev = np.full(n, levels + 1)
    for level, (a, b) in enumerate(zip(band_lengths(n, levels)[1:], band_lengths(n, levels)), 1):
        lev[a:b] = level
    return lev


@functools.lru_cache(maxsize=16)
def spatial_weights(h: int, w: int, levels: int) -> np.ndarray:
    """``(h, w)`` float32: the factor applied to each coefficient of a 2D Mallat transform so
    that every subband's synthesis functions have unit RMS norm."""
    lev_y, lev_x = _band_levels(h, levels), _band_levels(w, levels)
    low_y, high_y = synthesis_norms(h, levels)
    low_x, high_x = synthesis_norms(w, levels)
    # The 2D level at which (i, j) was split off: the finer of its two 1D levels.
    lev = np.minimum(np.minimum.outer(lev_y, lev_x), levels)
    fy = np.where(lev_y[:, None] == lev, high_y[lev], low_y[lev])
    fx = np.where(lev_x[None, :] == lev, high_x[lev], low_x[lev])
    return (fy * fx).astype(np.float32)


@functools.lru_cache(maxsize=16)
def temporal_weights(n: int, levels: int, temporal_filter: str) -> np.ndarray:
    """``(n,)`` float32: the factor of each temporal band, as ``spatial_weights`` in 1D."""
    if temporal_filter in ("haar", "klt"):  # orthonormal
        return np.ones(n, np.float32)
    lev = _band_levels(n, levels)
    low, high = synthesis_norms(n, levels)
    return np.where(lev > levels, low[levels], high[np.minimum(lev, levels)]).astype(np.float32)


@functools.lru_cache(maxsize=16)
def _reciprocals(h: int, w: int, levels: int, n: int, temporal_levels: int, temporal_filter: str):
    one = np.float32(1)
    return one / spatial_weights(h, w, levels), one / temporal_weights(n, temporal_levels, temporal_filter)


TEMPORAL_FILTERS = ("haar", "cdf97", "klt")


# --------------------------------------------------------------------------- KLT along time
def klt_basis(gofs) -> np.ndarray:
    """``(n, n)`` float64 orthonormal: the Karhunen-Loeve basis along time of GOFs
    ``(3, n, H, W)`` (the eigenvectors of the sum of their n x n second-moment matrices),
    columns by falling eigenvalue, each signed so that its largest entry is positive. The
    synthesis matrix B: samples along time = B @ coefficients."""
    moment: np.ndarray | float = 0.0
    for g in gofs:  # one (n, 3 H W) float64 matrix per GOF: the order of its sums is the basis's float16 bytes
        x = np.empty((g.shape[1], g.shape[0], *g.shape[2:]))
        x[...] = np.moveaxis(g, 1, 0)  # one copy, cast as it goes
        x = x.reshape(g.shape[1], -1)
        moment = moment + x @ x.T
    _, vectors = np.linalg.eigh(moment)
    vectors = vectors[:, ::-1]
    signs = np.sign(vectors[np.argmax(np.abs(vectors), axis=0), np.arange(vectors.shape[1])])
    return vectors * np.where(signs == 0, 1, signs)


@functools.lru_cache(maxsize=8)
def _klt_matrix(basis: bytes, n: int, inverse: bool) -> np.ndarray:
    """float64 ``(n, n)``: the synthesis matrix stored as float32 bytes (``inverse``), or its
    inverse, the analysis matrix. Only the encoder asks for the latter: a decoder never
    inverts the untrusted bytes of a file (which may well be singular)."""
    b = np.frombuffer(basis, np.float32).astype(np.float64).reshape(n, n)
    return b if inverse else np.linalg.inv(b)


def _along_time(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``x`` ``(3, T, ...)`` with every time series multiplied by ``m`` ``(T, T)``."""
    return np.einsum("ij,cj...->ci...", m, x)


def _along_time_in_order(x: np.ndarray, m: np.ndarray, out: np.ndarray, reference: bool = False) -> None:
    """``out`` (which may be ``x``) = ``_along_time(x, m)`` in ``x``'s float type, each sum
    from 0 over j = 0, 1, ... in turn: the device's order (dwt.cl's matrix_time), which a
    matrix library's need not be. In C (c/dwt.c) for contiguous float32; else, or with
    ``reference``, in numpy, ``ORDERED_ROWS`` image rows at a time, in cache: the same floats."""
    c, T, H = x.shape[:3]
    fast = x.dtype == out.dtype == m.dtype == np.float32 and x.flags.c_contiguous and out.flags.c_contiguous
    if fast and not reference and x.size:
        m = np.ascontiguousarray(m)
        for i in range(c):  # one coordinate's T x (H W) floats each
            _dwt.along_time(x[i], out[i], m, T)
        return
    rows = min(H, ORDERED_ROWS)
    acc = np.empty((c, T, rows, *x.shape[3:]), x.dtype)
    term = np.empty_like(acc)
    column = m.T.reshape(T, 1, T, *(1,) * (x.ndim - 2))  # column j of m, along the output's time axis
    for r in range(0, H, rows):
        part = x[:, :, r : r + rows]
        n = part.shape[2]
        a, t = acc[:, :, :n], term[:, :, :n]
        a.fill(0)
        for j in range(T):  # term j of every output sample's sum at once, in turn
            np.multiply(column[j], part[:, j : j + 1], out=t)
            a += t
        out[:, :, r : r + n] = a


ORDERED_ROWS = 32  # image rows per pass of the ordered product along time


# --------------------------------------------------------------------------- the 3D transform
@dataclass(frozen=True)
class Plan:
    """Shape and depth of the transform of one GOF: ``(3, frames, height, width)``."""

    frames: int
    height: int
    width: int
    spatial_levels: int = 4
    temporal_levels: int = 4
    temporal_filter: str = "haar"  # one of TEMPORAL_FILTERS
    temporal_basis: bytes = b""  # "klt": the (frames, frames) float32 synthesis matrix, row-major
    component_weights: bytes = b""  # "klt": a float32 factor per component (temporal_weights); b"": all 1

    def __post_init__(self):
        if self.temporal_filter not in TEMPORAL_FILTERS:
            raise ValueError(f"temporal filter {self.temporal_filter!r} is not one of {TEMPORAL_FILTERS}")
        if (self.temporal_filter == "klt") != (len(self.temporal_basis) == 4 * self.frames**2):
            raise ValueError(f"a KLT along time needs a {self.frames}x{self.frames} float32 basis, and only it")
        if self.component_weights:
            w = np.frombuffer(self.component_weights, np.float32)
            if self.temporal_filter != "klt" or len(self.component_weights) != 4 * self.frames:
                raise ValueError(f"component weights are the KLT's, one float32 per frame ({self.frames})")
            if not np.all(np.isfinite(w) & (w > 0)):
                raise ValueError("component weights must be finite and positive")

    @classmethod
    def for_shape(
        cls, frames: int, height: int, width: int, spatial: int = 4, temporal: int = 4, temporal_filter: str = "haar",
        temporal_basis: bytes = b"", component_weights: bytes = b"",
    ):  # fmt: skip
        """The plan with as many levels as requested and the sizes allow (a KLT along time
        has no levels: ``temporal_levels`` is then 0)."""
        spatial = min(spatial, max_levels(height), max_levels(width))
        temporal = 0 if temporal_filter == "klt" else min(temporal, max_levels(frames))
        return cls(frames, height, width, spatial, temporal, temporal_filter, temporal_basis, component_weights)

    @property
    def shape(self) -> tuple[int, int, int, int]:
        return (3, self.frames, self.height, self.width)

    def weights(self) -> np.ndarray:
        """``(H, W)`` float32: the spatial subbands' factors (``spatial_weights``)."""
        return spatial_weights(self.height, self.width, self.spatial_levels)

    def temporal_weights(self) -> np.ndarray:
        """``(T,)`` float32: the temporal subbands' factors: all 1 for Haar and the KLT, which
        are orthonormal, unless the KLT's components carry ``component_weights``."""
        if self.component_weights:
            return np.frombuffer(self.component_weights, np.float32)
        return temporal_weights(self.frames, self.temporal_levels, self.temporal_filter)

    def inverse_weights(self) -> tuple[np.ndarray, np.ndarray]:
        """The reciprocals of ``weights`` and ``temporal_weights``, float32: what the inverse
        multiplies by, on every path the same floats."""
        spatial, temporal = _reciprocals(self.height, self.width, self.spatial_levels, self.frames,
                                         self.temporal_levels, self.temporal_filter)  # fmt: skip
        return spatial, np.float32(1) / self.temporal_weights() if self.component_weights else temporal

    def temporal_matrix(self, inverse: bool) -> np.ndarray:
        """The KLT's synthesis matrix along time (``inverse``) or its analysis matrix, float64
        ``(T, T)``."""
        return _klt_matrix(self.temporal_basis, self.frames, inverse)

    def _time(
        self, x: np.ndarray, inverse: bool, dtype=np.float64, out: np.ndarray | None = None, reference: bool = False
    ) -> np.ndarray:  # fmt: skip
        """The transform along time of ``x (c, T, H, W)``, a new array of ``dtype`` (or ``out``),
        on ``TIME_ROWS`` rows at a time (the KLT's inverse: ``_along_time_in_order``, in C
        unless ``reference``): the same arithmetic as on the whole array (it is elementwise
        across rows), with a few rows' temporaries, which stay in cache."""
        out = np.empty(x.shape, dtype) if out is None else out
        if self.temporal_filter == "klt" and inverse:  # in _work(x), in the device's order
            _along_time_in_order(x, self.temporal_matrix(True).astype(_work(x)), out, reference)
            return out
        if self.temporal_filter == "klt":  # the forward, in float64
            along = functools.partial(_along_time, m=self.temporal_matrix(False))
        else:
            steps = {"haar": (haar_forward_1d, haar_inverse_1d), "cdf97": (cdf97_forward_1d, cdf97_inverse_1d)}
            multilevel = _multilevel_inverse if inverse else _multilevel
            along = functools.partial(
                multilevel, axis=1, levels=self.temporal_levels, step=steps[self.temporal_filter][inverse]
            )
        for r in range(0, x.shape[2], TIME_ROWS):
            out[:, :, r : r + TIME_ROWS] = along(x[:, :, r : r + TIME_ROWS])
        return out


def forward(gof: np.ndarray, plan: Plan) -> np.ndarray:
    """``(3, T, H, W)`` samples -> ``(3, T, H, W)`` float32 energy-preserving coefficients."""
    if gof.shape != plan.shape:
        raise ValueError(f"GOF shape {gof.shape} does not match the plan's {plan.shape}")
    x = plan._time(gof, inverse=False)
    _spatial(x, plan.spatial_levels, inverse=False)
    x *= plan.weights()
    x *= plan.temporal_weights()[:, None, None]
    return x.astype(np.float32)


TIME_ROWS = 16  # image rows per pass of the transform along time


def _spatial(x: np.ndarray, levels: int, inverse: bool, lod: int = 0, reference: bool = False) -> None:
    """The 2D CDF 9/7 levels of ``x (..., H, W)`` in place, in its float type (``forward``'s
    float64, ``inverse``'s float32): rows then columns per level, coarse levels last
    (inverse: the reverse, the ``lod`` finest left out). One image at a time: the same
    arithmetic as on the whole array, with one image's temporaries. The inverse of contiguous
    float32 runs in C (c/dwt.c), the same floats as this reference (``reference``: numpy)."""
    h, w = x.shape[-2:]
    if inverse and not reference and x.dtype == np.float32 and x.flags.c_contiguous and x.size:
        _dwt.inverse_2d(x, h, w, levels, lod)
        return
    bands = list(zip(band_lengths(h, levels)[:-1], band_lengths(w, levels)[:-1]))
    for index in np.ndindex(x.shape[:-2]):
        image = x[index]  # a view, whatever the layout
        if inverse:
            for a, b in reversed(bands[lod:]):
                image[:a, :b] = cdf97_inverse_1d(image[:a, :b], axis=0)
                image[:a, :b] = cdf97_inverse_1d(image[:a, :b])
        else:
            for a, b in bands:
                image[:a, :b] = cdf97_forward_1d(image[:a, :b])
                image[:a, :b] = cdf97_forward_1d(image[:a, :b], axis=0)


def lod_shape(plan: Plan, lod: int) -> tuple[int, int]:
    """Height and width of the geometry images at level of detail ``lod`` (0: full size,
    1: the low band of the finest level, ``ceil(n / 2)``, ...); ``ValueError`` past the
    transform's depth."""
    if not 0 <= lod <= plan.spatial_levels:
        raise ValueError(f"level of detail {lod} is outside 0..{plan.spatial_levels}")
    return band_lengths(plan.height, plan.spatial_levels)[lod], band_lengths(plan.width, plan.spatial_levels)[lod]


def lod_gain(lod: int) -> float:
    """What ``lod`` levels of the 2D low-pass multiply a constant by (the inverse divides it out)."""
    return float(cdf97_forward_1d(np.ones(8))[0]) ** (2 * lod)


def check_out(out: np.ndarray | None, plan: Plan, lod: int) -> None:
    """``ValueError`` unless ``out`` is None or what an inverse may write into: contiguous
    float32 of the plan's shape, at level of detail 0 (``Transform.inverse``)."""
    if out is not None and (lod or out.shape != plan.shape or out.dtype != np.float32 or not out.flags.c_contiguous):
        raise ValueError("out must be contiguous float32 of the plan's shape, at level of detail 0")


def inverse(
    coeffs: np.ndarray, plan: Plan, lod: int = 0, scale: float = 1.0, out: np.ndarray | None = None,
    reference: bool = False,
) -> np.ndarray:  # fmt: skip
    """Inverse of :func:`forward`: ``(3, T, H, W)`` coefficients, times ``scale``, -> float32
    samples, new or in ``out`` (at ``lod`` 0; ``coeffs`` itself may be given: they are read
    first).

    It computes in float32 (the forward, in float64) exactly as ``dwt.cl`` does, operation
    for operation: the weights, ``scale`` and the level of detail's gain as one factor per
    coefficient, then along time, then the spatial levels. So every decoder, numpy or an
    OpenCL device (IEEE float32 sums and products, not contracted), gets the same floats,
    and the refinement's local frames (``refine.local_frames``) are the encoder's.

    With ``lod`` > 0 the ``lod`` finest spatial levels are not synthesized: the result is
    the low band ``(3, T) + lod_shape(plan, lod)``, divided by the low-pass gain so it holds
    positions, sampled at pixels ``0, 2^lod, 2 * 2^lod, ...`` of the full grid (low-pass
    filtered: a coarser surface, not a subsampled one).

    The KLT's synthesis along time and the spatial levels run in C (``_along_time_in_order``,
    ``_spatial``); ``reference`` runs them in numpy, the same floats.
    """
    if coeffs.shape != plan.shape:
        raise ValueError(f"coefficient shape {coeffs.shape} does not match the plan's {plan.shape}")
    check_out(out, plan, lod)
    hl, wl = lod_shape(plan, lod)
    out = np.empty((3, plan.frames, hl, wl), np.float32) if out is None else out
    factor = np.float32(scale / lod_gain(lod))
    weight, tweight = plan.inverse_weights()
    block = np.empty((1, *coeffs.shape[1:]), np.float32)  # one coordinate: nothing mixes them
    for c in range(3):
        for t in range(plan.frames):  # coefficient * (factor * temporal weight * spatial weight), as dwt.cl
            np.multiply(coeffs[c, t], (factor * tweight[t]) * weight, out=block[0, t])
        # along time into out (coefficients c are read: out may be them), or in place for a coarser level
        into = out[c : c + 1] if not lod else block
        plan._time(block, inverse=True, dtype=np.float32, out=into, reference=reference)
        _spatial(into, plan.spatial_levels, inverse=True, lod=lod, reference=reference)
        if lod:
            out[c] = block[0, :, :hl, :wl]
    return out
