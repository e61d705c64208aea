"""Adaptive bitrate: a throughput estimator and the rules that choose how many bytes to fetch.

Units as in :mod:`geovideo.net.shaping`: bytes, bits per second, seconds.

A rule answers two questions, from the buffer level (seconds of video held ahead of the
playhead) and the session's :class:`ThroughputEstimator`: ``choose`` - how many bytes of
the next GOF to fetch (None: not yet); ``top_up`` - whether to spend spare time refining a
GOF already buffered, and up to how many bytes. ``on_download`` tells it what each
download did (the dash.js rules keep their own estimate from it), ``on_buffer`` each buffer
level the download loop sees. Because every prefix
of a GOF is a valid stream, our rule needs no ladder: any byte count is a quality level,
and the index's breakpoints say what each costs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol


class ThroughputEstimator:
    """Two exponentially weighted moving averages of throughput, each sample weighted by its
    download's duration (half-lives of ``fast`` and ``slow`` seconds of downloading); the
    smaller wins, so a drop is believed at once and a rise only once it lasts.

    Both start at a modest ``prior`` rate: weighting by duration then makes a first sample
    that is only the sender's burst (a few KB in a millisecond) count for next to nothing.
    The fast average starts as if it had always seen the prior (its half-life soon forgets
    it); the slow one as if it had seen ``prior_s`` seconds of it, so that a link far from
    the prior is believed after a few seconds of downloading, not after a history of it
    (on a fast link the short downloads of a start-up accrue those seconds slowly).
    Without a prior (dash.js's way) they start at zero and the start is divided out.
    """

    def __init__(self, fast: float = 0.4, slow: float = 2.0, prior: float | None = 1e6, prior_s: float = 0.5):
        self.half_lives, self.prior = (fast, slow), prior
        self.prior_seconds = (math.inf, prior_s) if prior is not None else (0.0, 0.0)  # what the prior counts for
        self._sums = [(prior or 0.0) * (1 - 0.5 ** (s / h)) for s, h in zip(self.prior_seconds, self.half_lives)]
        self.weight = 0.0  # seconds of downloading seen
        self.rtt: float | None = None  # seconds to a first byte, smoothed

    def add(self, nbytes: int, seconds: float, latency: float = 0.0) -> None:
        """A download of ``nbytes`` in ``seconds``, the first ``latency`` of them before its
        first byte: dead time, which says nothing of the link's rate (it is tracked apart)."""
        self.rtt = latency if self.rtt is None else 0.8 * self.rtt + 0.2 * latency
        seconds -= latency
        if nbytes <= 0 or seconds <= 0:
            return
        rate = 8 * nbytes / seconds
        for i, h in enumerate(self.half_lives):
            a = 0.5 ** (seconds / h)
            self._sums[i] = a * self._sums[i] + (1 - a) * rate
        self.weight += seconds

    def _average(self, i: int) -> float | None:
        if self.weight <= 0:
            return self.prior  # None without one
        seen = self.weight + self.prior_seconds[i]  # seconds of samples, the prior's included
        return self._sums[i] / (1 - 0.5 ** (seen / self.half_lives[i]))  # the zero start divided out

    @property
    def estimate(self) -> float | None:
        """Bits per second (None without a prior, before the first sample)."""
        fast, slow = self._average(0), self._average(1)
        return None if fast is None or slow is None else min(fast, slow)

    @property
    def fast(self) -> float | None:
        return self._average(0)

    @property
    def slow(self) -> float | None:
        return self._average(1)


@dataclass(frozen=True)
class Download:
    gof: int  # index in the play order
    nbytes: int
    seconds: float  # from the request to its last byte
    abandoned: bool
    latency: float = 0.0  # from the request to its first byte


class Rule(Protocol):
    """What a session asks of an ABR rule (module docstring); ``EmbeddedRule`` is ours, the
    ladder rules dash.js's."""

    prefix_is_playable: bool  # whether a GOF cut short still shows (an embedded stream) or waits whole
    max_buffer: float  # seconds of video ahead beyond which nothing new is fetched

    def choose(self, gof: int, length: int, buffer_s: float, link: ThroughputEstimator, points=()) -> int | None:
        """Bytes of GOF ``gof`` (``length`` in all; ``points`` its index breakpoints) to fetch, or None: not yet."""
        ...

    def top_up(self, held: dict, buffer_s: float, link: ThroughputEstimator) -> tuple[int, int] | None:
        """``(play index, bytes wanted)`` of a buffered GOF to refine, or None."""
        ...

    def on_buffer(self, buffer_s: float) -> None: ...

    def on_download(self, d: Download) -> None: ...


class EmbeddedRule:
    """Ours: fetch each new GOF at a byte budget under the throughput (the slow average once
    the buffer holds ``target`` seconds, so that the buffer, not the quality, absorbs the
    link's swings; less while it is short), moved towards the bytes at which this GOF reaches
    the quality such budgets have bought of late (the index's estimate, smoothed over about
    ``1 / smoothing`` GOFs, within ``spread`` of the budget either way), so that harder and
    easier content look alike; then, with the buffer full, spend the link's
    spare time on the buffered GOF of the lowest quality, a little at a time: the error is
    convex in the bytes, so even quality beats even bytes, and small steps keep neighbours'
    qualities close (the QoE charges every change). Of GOFs within ``tie`` of the lowest
    quality (in RMS), the earliest goes first: passed over, it may play before its turn. A
    step may grow to ``reach`` steps to bring its GOF level with the one before it."""

    prefix_is_playable = True  # a cut-short download still shows

    def __init__(
        self, gof_seconds: float, target: float = 4.0, max_buffer: float = 18.0, safety: float = 0.9,
        smoothing: float = 0.05, spread: float = 1.5, tie: float = 1.15, top: float = 30.0,
        reach: float = 2.0,
    ):  # fmt: skip
        self.gof_seconds, self.target, self.safety = gof_seconds, target, safety
        self.buffer_time, self.buffer_time_top = max_buffer, max(top, max_buffer)
        self.smoothing, self.spread, self.tie, self.reach = smoothing, spread, tie, reach
        self.level: float | None = None  # log RMS that budgets have bought of late, smoothed
        self.whole = False  # the GOFs buffered and the last one asked for are whole: nothing to refine

    @property
    def max_buffer(self) -> float:
        """``max_buffer`` seconds, or ``top`` while every GOF held is whole (dash.js's
        ``bufferTimeAtTopQuality``: a buffer at top quality costs no quality to grow)."""
        return self.buffer_time_top if self.whole else self.buffer_time

    def choose(self, gof: int, length: int, buffer_s: float, link: ThroughputEstimator, points=()) -> int:
        """``points``: the GOF's index breakpoints, (bytes, MSE)."""
        rate = link.slow if buffer_s >= self.target else link.estimate
        rate = 0.0 if rate is None else rate  # only an estimator without a prior, before its first sample
        level = min(1.0, 0.5 + 0.5 * buffer_s / self.target)
        seconds = max(self.gof_seconds * level - (link.rtt or 0.0), self.gof_seconds / 4)
        budget = max(512, self.safety * rate * seconds / 8)
        if points:
            bought = math.log(max(rms_at(points, int(budget)), 1e-30))
            self.level = bought if self.level is None else self.level + self.smoothing * (bought - self.level)
            alike = bytes_for(points, math.exp(self.level))
            budget = min(self.spread * budget, max(budget / self.spread, alike))
        self.whole = self.whole and budget >= length
        return int(min(length, budget))

    def top_up(self, held: dict, buffer_s: float, link: ThroughputEstimator):
        """``held``: play index -> (bytes held, breakpoints) of the GOFs buffered ahead of the
        one playing. Returns ``(play index, bytes wanted)`` or None: the earliest GOF that
        its index says is about the worst (within ``tie``), a quarter of a GOF's worth of the
        link further (the session sends the next request before this one ends, so a step
        need not outlast a round trip), or as far as the RMS of the GOF before it where that
        takes more, up to ``reach`` steps: top-ups sweep forward GOF by GOF, and equal byte
        steps leave a GOF whose geometry video runs longer behind its neighbours."""
        if buffer_s < self.target or not held:
            return None
        step = max(4096, (link.estimate or 0.0) * self.gof_seconds / 4 / 8)
        open_ = [(rms_at(points, have), -k, have, points) for k, (have, points) in held.items()
                 if points and have < points[-1][0]]  # fmt: skip
        self.whole = not open_
        if not open_:
            return None
        worst = max(c[0] for c in open_)
        _, k, have, points = max((c for c in open_ if c[0] >= worst / self.tie), key=lambda c: c[1])  # the earliest
        # of those about as bad: a GOF about to play is not passed over for a neighbour a little worse
        before, before_points = held.get(-k - 1, (0, ()))
        if before_points:  # the GOF before it, buffered: level with it
            step = max(step, min(self.reach * step, bytes_for(points, rms_at(before_points, before)) - have))
        return -k, int(min(points[-1][0], have + step))

    def on_buffer(self, buffer_s: float) -> None:
        pass

    def on_download(self, d: Download) -> None:
        pass


class DashThroughput(ThroughputEstimator):
    """dash.js's throughput estimate (ThroughputController, EWMA mode): half-lives of 3 and
    8 s, no prior (its start-up correction), latency left out as dead time, the smaller
    average times the 0.9 safety factor (``safe``; None before the first sample)."""

    def __init__(self, fast: float = 3.0, slow: float = 8.0, safety: float = 0.9):
        super().__init__(fast, slow, prior=None)
        self.safety = safety

    def add_download(self, d: Download) -> None:
        self.add(d.nbytes, d.seconds, d.latency)

    @property
    def safe(self) -> float | None:
        estimate = self.estimate
        return None if estimate is None else self.safety * estimate


class _Ladder:
    """What the shipped rules share: a ladder of whole GOF segments (the first ``rate x GOF
    seconds / 8`` bytes of each embedded GOF, one rung per bit rate), played only once complete,
    never topped up, and dash.js's buffer targets: ``bufferTimeDefault`` 18 s, and 30 s
    (``bufferTimeAtTopQuality``) while on the top rung."""

    prefix_is_playable = False
    DEFAULT_LADDER = (2.5e5, 5e5, 1e6, 2e6, 4e6)  # bits per second
    INITIAL_BITRATE = 1e6  # dash.js's default first guess for video

    def __init__(self, gof_seconds: float, ladder_bps=DEFAULT_LADDER, max_buffer: float = 18.0, top: float = 30.0):
        self.gof_seconds, self.ladder = gof_seconds, tuple(sorted(ladder_bps))
        self.buffer_time, self.buffer_time_top = max_buffer, max(top, max_buffer)
        self.throughput = DashThroughput()
        self.current: int | None = None  # the rung last chosen

    @property
    def max_buffer(self) -> float:
        return self.buffer_time_top if self.current == len(self.ladder) - 1 else self.buffer_time

    def rung_bytes(self, rung: int, length: int) -> int:
        return int(min(length, self.ladder[rung] * self.gof_seconds / 8))

    def rung_for(self, bps: float | None) -> int:
        """dash.js's getOptimalRepresentationForBitrate: the highest rung at most ``bps``."""
        bps = self.INITIAL_BITRATE if bps is None else bps
        return max([i for i, r in enumerate(self.ladder) if r <= bps], default=0)

    def pick(self, buffer_s: float) -> int | None:
        """The rung to fetch next at ``buffer_s`` seconds buffered, or None: wait."""
        raise NotImplementedError

    def choose(self, gof: int, length: int, buffer_s: float, link=None, points=()) -> int | None:
        rung = self.pick(buffer_s)
        if rung is None:
            return None
        self.current = rung
        return self.rung_bytes(rung, length)

    def top_up(self, held, buffer_s, link=None):
        return None

    def on_buffer(self, buffer_s: float) -> None:
        pass

    def on_download(self, d: Download) -> None:
        self.throughput.add_download(d)


class ThroughputRule(_Ladder):
    """dash.js's ThroughputRule: the highest rung under the safe throughput."""

    def pick(self, buffer_s: float) -> int | None:
        return self.rung_for(self.throughput.safe)


class BolaRule(_Ladder):
    """BOLA (Spiteri, Urgaonkar, Sitaraman 2016) as dash.js's BolaRule runs it: utilities
    ln(bitrate) normalized to 1 at the bottom rung, Vp and gp from the buffer target and
    dash.js's 10 s minimum buffer; a start-up state on throughput until a GOF's worth of
    buffer; in steady state the rung of the best score (Vp (u + gp - 1) - buffer) / bitrate,
    an up-switch no higher than the throughput's rung (or the current one), and a pause
    while the buffer is above what the chosen rung may hold. dash.js's placeholder buffer
    (it matters for live streams and seeking) is left out."""

    MINIMUM_BUFFER_S, PER_LEVEL_S = 10.0, 2.0

    def __init__(self, gof_seconds: float, ladder_bps=_Ladder.DEFAULT_LADDER, max_buffer: float = 18.0):
        super().__init__(gof_seconds, ladder_bps, max_buffer)
        self.utilities = [math.log(r / self.ladder[0]) + 1 for r in self.ladder]
        target = max(max_buffer, self.MINIMUM_BUFFER_S + self.PER_LEVEL_S * len(self.ladder))
        self.gp = (self.utilities[-1] - 1) / (target / self.MINIMUM_BUFFER_S - 1)
        self.vp = self.MINIMUM_BUFFER_S / self.gp
        self.steady = False

    def pick(self, buffer_s: float) -> int | None:
        by_throughput = self.rung_for(self.throughput.safe)
        if not self.steady:
            self.steady = buffer_s >= self.gof_seconds and self.current is not None
            return by_throughput
        scores = [(self.vp * (u - 1 + self.gp) - buffer_s) / r for u, r in zip(self.utilities, self.ladder)]
        rung = max(range(len(scores)), key=lambda i: (scores[i], i))
        if self.current is not None and rung > self.current and rung > by_throughput:
            rung = max(by_throughput, self.current)
        top = rung == len(self.ladder) - 1
        if not top and buffer_s > self.vp * (self.utilities[rung] + self.gp):
            return None  # dash.js delays the request until the buffer drains to this level
        return rung


class DynamicRule(_Ladder):
    """dash.js's DYNAMIC strategy: BOLA once the buffer reaches the buffer target, the
    throughput rule again when it falls under half of it."""

    def __init__(self, gof_seconds: float, ladder_bps=_Ladder.DEFAULT_LADDER, max_buffer: float = 18.0):
        super().__init__(gof_seconds, ladder_bps, max_buffer)
        self.bola = BolaRule(gof_seconds, ladder_bps, max_buffer)
        self.bola.throughput = self.throughput  # one estimate, fed once per download
        self.using_bola = False

    def on_buffer(self, buffer_s: float) -> None:
        """dash.js decides on every buffer-level report (the session gives one before each
        choice, and while it waits on a full buffer)."""
        self.using_bola = buffer_s >= (0.5 if self.using_bola else 1.0) * self.buffer_time

    def pick(self, buffer_s: float) -> int | None:
        self.bola.current = self.current
        if self.using_bola:
            return self.bola.pick(buffer_s)
        self.bola.steady = False  # dash.js's BOLA restarts from its start-up state
        return self.rung_for(self.throughput.safe)


def bytes_for(breakpoints, rms: float) -> int:
    """The inverse of :func:`rms_at`: the fewest bytes whose RMS is at most ``rms`` (the
    GOF's last breakpoint if none is that good)."""
    if not breakpoints:
        return 0
    mse = rms * rms
    if breakpoints[0][1] <= mse:
        return breakpoints[0][0]
    for (b0, e0), (b1, e1) in zip(breakpoints, breakpoints[1:]):
        if e1 <= mse:
            lo, hi = math.log(max(e0, 1e-30)), math.log(max(e1, 1e-30))
            f = (math.log(mse) - lo) / (hi - lo) if hi < lo else 1.0
            return int(math.ceil(b0 + f * (b1 - b0)))
    return breakpoints[-1][0]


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
