"""Rates as eval reports them: the Wilson score interval, and three decimals.

A success rate over a few hundred tasks is an estimate; the Wilson interval stays inside [0, 1]
and keeps its coverage near 0 and 1, where the results of interest lie (a normal interval around
0.99 would reach above 1). Every rate eval prints goes through :func:`rate_text`.
"""

from __future__ import annotations

import math


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval ``(lo, hi)`` of ``successes`` out of ``n`` (95% at z = 1.96)."""
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, got {successes} of {n}")
    p, z2 = successes / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def rate_text(value: float | None) -> str:
    """A rate with three decimals, ``–`` when there is none."""
    return "–" if value is None else f"{value:.3f}"


def interval_text(interval: tuple[float, float] | list[float]) -> str:
    """An interval as ``lo–hi``, three decimals each."""
    lo, hi = interval
    return f"{lo:.3f}–{hi:.3f}"
