"""Success-rate statistics: Wilson score interval."""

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
