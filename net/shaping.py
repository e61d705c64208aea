"""Bandwidth shaping: rates, bandwidth traces and a token bucket.

Units, here and everywhere in ``geovideo.net``: rates in bits per second, sizes in bytes,
times in seconds (monotonic clock).

A trace file has one step per line, ``SECONDS RATE``: the rate holds from that time (since
the trace started) until the next step, and the last rate holds for ever. Rates are a
number of bits per second or a number with a unit (``500kbit``, ``4Mbit``, ``1.5Gbit``);
``#`` starts a comment; a trace may hold a rate of 0 (an outage). The benchmark's traces use
the same format.

Times come from the running event loop's clock (``loop.time()``: the monotonic clock in a
real loop, simulated time in :mod:`geovideo.net.simulate`), so the same pacing serves both.
"""

from __future__ import annotations

import asyncio
import bisect
import math
import re
import time
from dataclasses import dataclass

_UNITS = {"": 1, "bit": 1, "kbit": 1e3, "mbit": 1e6, "gbit": 1e9, "bps": 1, "kbps": 1e3, "mbps": 1e6, "gbps": 1e9}


def parse_rate(text: str, allow_zero: bool = False) -> float:
    """``"4Mbit"`` -> 4e6 bits per second; 0 only with ``allow_zero`` (a trace's outage).
    Raises ValueError on anything else."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*([a-zA-Z]*)\s*", text)
    if not m or m.group(2).lower() not in _UNITS:
        raise ValueError(f"not a rate: {text!r} (use e.g. 500kbit, 4Mbit)")
    rate = float(m.group(1)) * _UNITS[m.group(2).lower()]
    if rate == 0 and allow_zero:
        return 0.0
    if not 1e3 <= rate <= 1e11:
        raise ValueError(f"rate {text!r} outside 1 kbit/s .. 100 Gbit/s")
    return rate


@dataclass(frozen=True)
class Schedule:
    """A piecewise-constant rate over time: ``rates[i]`` holds from ``times[i]`` on."""

    times: tuple[float, ...]
    rates: tuple[float, ...]

    @classmethod
    def constant(cls, rate: float) -> Schedule:
        return cls((0.0,), (rate,))

    @classmethod
    def parse(cls, text: str, name: str = "trace") -> Schedule:
        times: list[float] = []
        rates: list[float] = []
        for number, line in enumerate(text.splitlines(), 1):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            parts = line.split()
            try:
                if len(parts) != 2:
                    raise ValueError("expected SECONDS RATE")
                t, r = float(parts[0]), parse_rate(parts[1], allow_zero=True)
                if t < 0 or (times and t <= times[-1]):
                    raise ValueError("times must start at >= 0 and increase")
            except ValueError as e:
                raise ValueError(f"{name}, line {number}: {e}") from None
            times.append(t)
            rates.append(r)
        if not times:
            raise ValueError(f"{name}: no steps")
        if times[0] > 0:  # before the first step, the first rate
            times[0] = 0.0
        return cls(tuple(times), tuple(rates))

    def rate_at(self, t: float) -> float:
        return self.rates[max(0, bisect.bisect_right(self.times, t) - 1)]

    def bits_until(self, t: float) -> float:
        """The bits the rate carries from 0 to ``t`` (the last rate holds on past the end)."""
        edges = [*self.times, math.inf]
        return sum(r * max(0.0, min(t, b) - a) for a, b, r in zip(edges, edges[1:], self.rates))


def now() -> float:
    """Seconds on the running event loop's clock (the monotonic clock outside one)."""
    try:
        return asyncio.get_running_loop().time()
    except RuntimeError:
        return time.monotonic()


BURST = 16384
"""Bytes a link may send at once, after an idle spell (the token bucket's depth)."""


class TokenBucket:
    """Paces one link (the server's: a client's connections): ``await take(n)`` returns
    once ``n`` bytes may be sent.

    Tokens (bits) accrue at the schedule's rate since ``start``, up to ``burst`` bytes'
    worth, so an idle connection cannot save up more than a short burst.
    """

    def __init__(self, schedule: Schedule, start: float, burst: int = BURST):
        self.schedule, self.start, self.burst_bits = schedule, start, 8 * burst
        self.tokens, self.stamp = float(self.burst_bits), now()

    def rate(self) -> float:
        """The rate now, in bits per second."""
        return self.schedule.rate_at(now() - self.start)

    def _refill(self) -> None:
        t = now()
        rate = self.schedule.rate_at(t - self.start)
        self.tokens = min(self.burst_bits, self.tokens + (t - self.stamp) * rate)
        self.stamp = t

    async def take(self, nbytes: int) -> None:
        need = 8 * nbytes
        while True:
            self._refill()
            if self.tokens >= min(need, self.burst_bits):
                self.tokens -= need  # may go negative: a large chunk is paid off later
                return
            rate = self.schedule.rate_at(self.stamp - self.start)
            short = min(need, self.burst_bits) - self.tokens
            await asyncio.sleep(min(0.05, max(1e-4, short / rate)) if rate > 0 else 0.05)  # an outage: look again soon
