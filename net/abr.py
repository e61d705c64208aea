"""Adaptive bitrate: a throughput estimator and the rules that choose how many bytes to fetch.

Units as in :mod:`geovideo.net.shaping`: bytes, bits per second, seconds.

A rule answers two questions, from the buffer level (seconds of video held ahead of the
playhead) and the throughput estimate: ``choose`` - how many bytes of the next GOF to
fetch; ``top_up`` - whether to spend spare time refining a GOF already buffered, and up
to how many bytes. ``on_download`` tells it what each download did. Because every prefix
of a GOF is a valid stream, our rule needs no ladder: any byte count is a quality level,
and the index's breakpoints say what each costs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


class ThroughputEstimator:
    """Two exponentially weighted moving averages of throughput, each sample weighted by its
    download's duration (half-lives of ``fast`` and ``slow`` seconds of downloading); the
    smaller wins, so a drop is believed at once and a rise only once it lasts.

    Both start at a modest ``prior`` rate: weighting by duration then makes a first sample
    that is only the sender's burst (a few KB in a millisecond) count for next to nothing.
    """

    def __init__(self, fast: float = 0.4, slow: float = 2.0, prior: float = 1e6):
        self.half_lives = (fast, slow)
        self.averages = [prior, prior]

    def add(self, nbytes: int, seconds: float) -> None:
        if nbytes <= 0 or seconds <= 0:
            return
        rate = 8 * nbytes / seconds
        for i, h in enumerate(self.half_lives):
            a = 0.5 ** (seconds / h)
            self.averages[i] = a * self.averages[i] + (1 - a) * rate

    @property
    def estimate(self) -> float:
        """Bits per second."""
        return min(self.averages)


@dataclass(frozen=True)
class Download:
    gof: int  # index in the play order
    nbytes: int
    seconds: float
    abandoned: bool


class EmbeddedRule:
    """Ours: fetch each new GOF at a byte budget that tracks the throughput (a little below
    it while the buffer is under ``target`` seconds), then spend spare time where the index
    says a byte buys the most: the buffered GOF whose next breakpoint lowers its RMS error
    the most per byte. Even quality beats even bytes, since the error is convex in them."""

    prefix_is_playable = True  # a cut-short download still shows

    def __init__(self, gof_seconds: float, target: float = 2.0, max_buffer: float = 4.0, safety: float = 0.9):
        self.gof_seconds, self.target, self.max_buffer, self.safety = gof_seconds, target, max_buffer, safety

    def choose(self, gof: int, length: int, buffer_s: float, estimate: float) -> int:
        level = min(1.0, max(0.5, 0.5 + 0.5 * buffer_s / self.target))
        return int(min(length, max(512, self.safety * estimate * self.gof_seconds * level / 8)))

    def top_up(self, held: dict, buffer_s: float, estimate: float):
        """``held``: play index -> (bytes held, breakpoints) of the GOFs buffered ahead of the
        one playing. Returns ``(play index, bytes wanted)`` or None."""
        if buffer_s < self.target or not held:
            return None
        budget = self.safety * estimate * (buffer_s - self.target + self.gof_seconds) / 8
        best, plan = 0.0, None
        for k, (have, points) in held.items():
            nxt = next((b for b, _ in points if b > have), None)
            if nxt is None:
                continue
            want = int(min(nxt, have + budget))
            gain = (rms_at(points, have) - rms_at(points, want)) / max(1, want - have)
            if gain > best:
                best, plan = gain, (k, want)
        return plan

    def on_download(self, d: Download) -> None:
        pass


class LadderRule:
    """The DASH-like baseline with the same codec: each GOF offered at a fixed ladder of
    truncation points (one per bitrate), the highest rung under ``safety`` x the estimate,
    segments played only when complete, no refinement."""

    prefix_is_playable = False

    def __init__(
        self, gof_seconds: float, ladder_bps=(3e5, 8e5, 1.6e6, 3.2e6, 6.4e6), safety: float = 0.9, max_buffer=6.0
    ):
        self.gof_seconds, self.ladder, self.safety = gof_seconds, tuple(sorted(ladder_bps)), safety
        self.max_buffer = max_buffer

    def choose(self, gof: int, length: int, buffer_s: float, estimate: float | None) -> int:
        rate = self.ladder[0]
        if estimate is not None:
            rate = max([r for r in self.ladder if r <= self.safety * estimate], default=self.ladder[0])
        return int(min(length, rate * self.gof_seconds / 8))

    def top_up(self, held, buffer_s, estimate):
        return None

    def on_download(self, d: Download) -> None:
        pass


def rms_at(breakpoints, nbytes: int) -> float:
    """The RMS error (model units) a GOF's first ``nbytes`` bytes leave, from its index
    breakpoints: log-linear between them; the first breakpoint's below it."""
    if not breakpoints:
        return math.nan
    if nbytes <= breakpoints[0][0]:
        return math.sqrt(breakpoints[0][1])
    for (b0, e0), (b1, e1) in zip(breakpoints, breakpoints[1:]):
        if nbytes <= b1:
            f = (nbytes - b0) / max(1, b1 - b0)
            lo, hi = math.log(max(e0, 1e-30)), math.log(max(e1, 1e-30))
            return math.sqrt(math.exp(lo + f * (hi - lo)))
    return math.sqrt(breakpoints[-1][1])
