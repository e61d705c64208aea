"""The quality of experience of a streaming session, as the ABR literature defines it.

The linear QoE of Yin et al. 2015 (MPC) and Pensieve, per session::

    QoE = sum_k q_k - sum_k |q_{k+1} - q_k| - mu * (stall seconds + start-up seconds)

with q_k = 20 log10(diagonal / RMS_k) in dB for the k-th GOF shown (at the bytes it held
when it started playing) and mu = q(top rung) - q(bottom rung), per second. RMS_k comes from
a :class:`Quality` table: per file GOF, the RMS at each of its index breakpoints, measured
against the source meshes (:func:`geovideo.codec.eval.evaluate.breakpoint_rms`) or, without
them, the index's own estimates; log-linear between breakpoints. :func:`ceiling` bounds the
QoE any client can reach on a trace, so that a rule's figures can be read against it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .abr import rms_at


@dataclass(frozen=True)
class Quality:
    tables: tuple[tuple[tuple[int, float], ...], ...]  # per file GOF: (bytes, MSE), bytes increasing
    diagonal: float  # model units, as the RMS
    measured: bool  # against the meshes, or the index's estimates

    @classmethod
    def from_index(cls, gofs, diagonal: float) -> Quality:
        return cls(tuple(tuple(g.breakpoints) for g in gofs), diagonal, False)

    @classmethod
    def from_rms(cls, tables, diagonal: float) -> Quality:
        """``tables``: per file GOF, (bytes, RMS) pairs."""
        return cls(tuple(tuple((int(b), float(r) ** 2) for b, r in t) for t in tables), diagonal, True)

    def db(self, gof: int, nbytes: int) -> float:
        """q of file GOF ``gof`` cut to ``nbytes`` bytes, in dB."""
        return 20 * math.log10(self.diagonal / max(rms_at(self.tables[gof], nbytes), 1e-30))

    def mean_db(self, nbytes_of) -> float:
        """The mean over file GOFs of q at ``nbytes_of(gof)`` bytes."""
        return sum(self.db(k, nbytes_of(k)) for k in range(len(self.tables))) / len(self.tables)


def qoe(shown_bytes: list[int], stall_s: float, startup_s: float, quality: Quality, mu: float) -> dict:
    """The session's QoE and its terms. ``shown_bytes``: per GOF in play order (GOF i of the
    play order is file GOF i mod n), the bytes it held when it started playing."""
    n = len(quality.tables)
    q = [quality.db(i % n, b) for i, b in enumerate(shown_bytes)]
    switches = sum(abs(b - a) for a, b in zip(q, q[1:]))
    startup = 0.0 if math.isnan(startup_s) else startup_s
    return {
        "qoe": sum(q) - switches - mu * (stall_s + startup),
        "mean_quality": sum(q) / max(1, len(q)),
        "switch_penalty": switches,
    }


def _hull(quality: Quality, gof: int) -> list[tuple[float, float]]:
    """The upper concave hull of file GOF ``gof``'s (bytes, q) curve, from 0 bytes (q is linear
    in the bytes between breakpoints, as ``rms_at`` interpolates, and flat below the first)."""
    points = [(0.0, quality.db(gof, 0))] + [(float(b), quality.db(gof, b)) for b, _ in quality.tables[gof]]
    hull: list[tuple[float, float]] = []
    for p in points:
        while len(hull) >= 2:
            (b0, q0), (b1, q1) = hull[-2], hull[-1]
            if (q1 - q0) * (p[0] - b0) <= (p[1] - q0) * (b1 - b0):  # hull[-1] lies on or under the chord
                hull.pop()
            else:
                break
        if hull and p[0] == hull[-1][0]:
            hull[-1] = (p[0], max(p[1], hull[-1][1]))
        else:
            hull.append(p)
    while len(hull) >= 2 and hull[-1][1] <= hull[-2][1]:  # past the top, bytes buy nothing
        hull.pop()
    return hull


def ceiling(quality: Quality, shown: int, link_bytes, mu: float, longest: float, step: float = 0.05) -> float:
    """A QoE that no client waiting at most ``longest`` seconds in all (start-up and stalls)
    can pass: ``shown`` GOFs in play order given, with hindsight, every byte the link delivers
    before the last of them starts (``link_bytes(w)`` after ``w`` seconds of waits, each
    charged mu), spread to maximize the sum of q, and no switch charged.

    Each GOF's curve is taken at its concave hull (at least q at every byte count), and the
    sum's maximum under a byte budget B is its Lagrangian dual, exact on hulls: the minimum
    over the hulls' slopes lambda of sum_k max_b (q_k(b) - lambda b) + lambda B. Waits are
    tried ``step`` apart, each credited the next one's bytes, so that the figure stays a bound
    between them.
    """
    n = len(quality.tables)
    hulls = [np.array(_hull(quality, k)) for k in range(n)]
    counts = [shown // n + (1 if k < shown % n else 0) for k in range(n)]
    lam = np.unique(np.concatenate([[0.0]] + [np.diff(h[:, 1]) / np.diff(h[:, 0]) for h in hulls]))
    fixed = sum(c * (h[None, :, 1] - lam[:, None] * h[None, :, 0]).max(axis=1) for c, h in zip(counts, hulls) if c)
    waits = np.linspace(0.0, longest, max(2, math.ceil(longest / step) + 1))
    best = [float((lam * link_bytes(w) + fixed).min()) for w in waits]
    return max(b - mu * w for b, w in zip(best[1:], waits))
