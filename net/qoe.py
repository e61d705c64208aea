"""The quality of experience of a streaming session, as the ABR literature defines it.

The linear QoE of Yin et al. 2015 (MPC) and Pensieve, per session::

    QoE = sum_k q_k - sum_k |q_{k+1} - q_k| - mu * (stall seconds + start-up seconds)

with q_k = 20 log10(diagonal / RMS_k) in dB for the k-th GOF shown (at the bytes it held
when it started playing) and mu = q(top rung) - q(bottom rung), per second. RMS_k comes from
a :class:`Quality` table: per file GOF, the RMS at each of its index breakpoints, measured
against the source meshes (:func:`geovideo.codec.eval.evaluate.breakpoint_rms`) or, without
them, the index's own estimates; log-linear between breakpoints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
