"""Which wavelet coefficients reach which pixels: the exact footprints of the CDF 9/7
synthesis, level by level, so that an encoder can leave uncoded what no pixel it keeps sees."""

from __future__ import annotations

import numpy as np

from geovideo.codec.transform.dwt import band_lengths


def _footprints(n: int, levels: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Along one axis of ``n`` samples transformed ``levels`` times by CDF 9/7 (``dwt``): per
    level j = 1..levels, the sample intervals ``(k, 2)`` that each low coefficient of level j
    and each high one reach in synthesis. One level takes low coefficient k to samples
    2k - 3 .. 2k + 3 and high coefficient k to 2k - 3 .. 2k + 5 of the level below (the 7- and
    9-tap synthesis filters), clipped to the axis: the symmetric extension folds what lies
    past an end back inside the same interval."""
    lengths = band_lengths(n, levels)

    def down(iv: np.ndarray, j: int) -> np.ndarray:  # intervals at level j's samples -> level 0
        for m in range(j - 1, 0, -1):  # samples of level m are low coefficients of level m
            iv = np.stack([np.maximum(2 * iv[:, 0] - 3, 0), np.minimum(2 * iv[:, 1] + 3, lengths[m - 1] - 1)], 1)
        return iv

    low: list = [None]  # level 0 has no coefficients of its own
    high: list = [None]
    for j in range(1, levels + 1):
        k = np.arange(lengths[j])
        low.append(down(np.stack([np.maximum(2 * k - 3, 0), np.minimum(2 * k + 3, lengths[j - 1] - 1)], 1), j))
        k = np.arange(lengths[j - 1] - lengths[j])
        high.append(down(np.stack([np.maximum(2 * k - 3, 0), np.minimum(2 * k + 5, lengths[j - 1] - 1)], 1), j))
    return low, high


def seen(mask: np.ndarray, levels: int) -> np.ndarray:
    """``(H, W) bool``: the spatial wavelet coefficients (``dwt``'s Mallat layout, ``levels``
    CDF 9/7 levels) whose synthesis reaches a pixel where ``mask (H, W)`` holds. The others
    change no tile pixel: the encoder need not code them (what the decoder makes of the
    empty pixels is masked out anyway: ``remesh.charts``)."""
    H, W = mask.shape
    s = np.zeros((H + 1, W + 1), np.int64)
    s[1:, 1:] = mask.astype(np.int64).cumsum(0).cumsum(1)
    (rlow, rhigh), (clow, chigh) = _footprints(H, levels), _footprints(W, levels)
    hl, wl = band_lengths(H, levels), band_lengths(W, levels)
    out = np.zeros((H, W), bool)

    def block(r0: int, c0: int, rows: np.ndarray, cols: np.ndarray) -> None:
        a, b = rows[:, :1], rows[:, 1:] + 1
        c, d = cols[None, :, 0], cols[None, :, 1] + 1
        out[r0 : r0 + len(rows), c0 : c0 + len(cols)] = (s[b, d] - s[a, d] - s[b, c] + s[a, c]) > 0

    if levels == 0:
        return mask.astype(bool).copy()
    block(0, 0, rlow[levels], clow[levels])
    for j in range(1, levels + 1):
        block(0, wl[j], rlow[j], chigh[j])  # low along rows, high along columns
        block(hl[j], 0, rhigh[j], clow[j])
        block(hl[j], wl[j], rhigh[j], chigh[j])
    return out
