"""Success-rate statistics: Wilson score interval, exact McNemar test of paired outcomes."""

from __future__ import annotations

import math


def wilson(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95% Wilson score interval (low, high) of a binomial proportion; (0, 1) when n == 0."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def summarize(successes: list[bool]) -> dict:
    """Success rate, count and Wilson interval of per-episode outcomes."""
    n, k = len(successes), sum(map(bool, successes))
    low, high = wilson(k, n)
    return {"n": n, "successes": k, "success_rate": k / n if n else None, "ci95": [low, high]}


def mcnemar_exact(a: list[bool], b: list[bool]) -> dict:
    """Exact McNemar test of two methods' per-episode outcomes on the same seeds: the episodes only `a` solved, only
    `b` solved, and the two-sided p-value of the binomial test on those discordant pairs (1.0 when there are none)."""
    if len(a) != len(b):
        raise ValueError(f"paired outcomes need the same episodes: got {len(a)} and {len(b)}")
    a_only = sum(bool(x) and not bool(y) for x, y in zip(a, b))
    b_only = sum(bool(y) and not bool(x) for x, y in zip(a, b))
    n = a_only + b_only
    tail = sum(math.comb(n, k) for k in range(min(a_only, b_only) + 1)) / 2**n
    return {"a_only": a_only, "b_only": b_only, "p_value": min(1.0, 2 * tail)}
