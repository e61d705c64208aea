"""The command line's option types: each parses one option and checks it alone, so that a
bad value stops in the parser with the option's name (``argparse.ArgumentTypeError``)."""

from __future__ import annotations

import argparse
import math

from geovideo.codec.encode import MAX_PRECISION


def ranged(kind, lo, hi=math.inf):
    """An option type: a ``kind`` (int or float) in ``lo..hi``."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            kind_name = "an integer" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"expected {kind_name}, got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be in {lo}..{hi}, got {text}" if hi < math.inf else
                                             f"must be at least {lo}, got {text}")  # fmt: skip
        return value

    return parse


def positive(text: str) -> float:
    """An option type: a positive finite number (a rate, a threshold)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0 < value < math.inf:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def rates(text: str) -> list[float]:
    """An option type: positive rates separated by commas."""
    return [positive(r) for r in text.split(",") if r.strip()] or [positive("")]


def size(text: str):
    """--size: 8..4096 or "auto"."""
    return text if text == "auto" else ranged(int, 8, 4096)(text)


def precision(text: str) -> int:
    """--precision: 0 (no refinement) or 4..MAX_PRECISION bits."""
    bits = ranged(int, 0, MAX_PRECISION)(text)
    if 0 < bits < 4:
        raise argparse.ArgumentTypeError(f"must be 0 or 4..{MAX_PRECISION} bits, got {text}")
    return bits


def frame_rate(text: str) -> float:
    rate = positive(text)
    if rate > 1000:
        raise argparse.ArgumentTypeError(f"must be in (0, 1000], got {text}")
    return rate
