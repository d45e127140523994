"""Confidence intervals and tests the benchmarks report (one place, so every table uses the same ones)."""

from __future__ import annotations

import math
from collections.abc import Sequence


def _wilson(successes: int, n: int, z: float) -> tuple[float, float]:
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _paired_counts(x: Sequence[bool], y: Sequence[bool]) -> tuple[int, int, int, int]:
    """Scenes where both arms succeed, only x, only y, neither (the same scenes, in order)."""
    if len(x) != len(y):
        raise ValueError(f"paired comparison needs the same scenes: {len(x)} against {len(y)} outcomes")
    pairs = [(bool(a), bool(b)) for a, b in zip(x, y, strict=True)]
    return (pairs.count((True, True)), pairs.count((True, False)), pairs.count((False, True)),
            pairs.count((False, False)))


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score 95% interval of a success rate (``n == 0``: the whole of [0, 1])."""
    if n == 0:
        return (0.0, 1.0)
    low, high = _wilson(successes, n, z)
    return (round(low, 4), round(high, 4))


def paired_difference(x: Sequence[bool], y: Sequence[bool], z: float = 1.96) -> dict:
    """Success rate of ``x`` minus that of ``y`` on the same scenes, with a 95% interval.

    Newcombe's hybrid score interval for paired proportions (Stat. Med. 17, 1998): each arm's
    Wilson limits, combined through the correlation of the two arms' outcomes over the scenes,
    so that it uses the pairing as the sign test does. It answers what the sign test cannot:
    how large a difference the scenes rule out ("as good as TD" within how many points).
    Coverage is checked by simulation in tests/test_benchmark_flags.py."""
    both, x_only, y_only, neither = _paired_counts(x, y)
    n = len(x)
    if n == 0:
        return {"difference": 0.0, "ci95": (-1.0, 1.0)}
    px, py = (both + x_only) / n, (both + y_only) / n
    (lx, ux), (ly, uy) = _wilson(both + x_only, n, z), _wilson(both + y_only, n, z)
    margins = (both + x_only) * (y_only + neither) * (both + y_only) * (x_only + neither)
    phi = (both * neither - x_only * y_only) / math.sqrt(margins) if margins else 0.0
    d = px - py
    low = d - math.sqrt(max(0.0, (px - lx) ** 2 - 2 * phi * (px - lx) * (uy - py) + (uy - py) ** 2))
    high = d + math.sqrt(max(0.0, (ux - px) ** 2 - 2 * phi * (ux - px) * (py - ly) + (py - ly) ** 2))
    return {"difference": round(d, 4), "ci95": (round(max(-1.0, low), 4), round(min(1.0, high), 4))}


def paired_sign_test(x: Sequence[bool], y: Sequence[bool]) -> dict:
    """Exact two-sided sign (McNemar) test of two arms evaluated on the same scenes, in order.

    Only the scenes where the arms differ carry information: under "no difference" each of them
    goes either way with probability 1/2. Two Wilson intervals that overlap can still hide a
    difference that is one-sided scene for scene (e.g. 6 scenes won by one arm, 0 by the other:
    p = 0.031)."""
    _, x_only, y_only, _ = _paired_counts(x, y)
    n = x_only + y_only
    tail = sum(math.comb(n, i) for i in range(min(x_only, y_only) + 1)) / 2**n
    return {"scenes": len(x), "x_only": x_only, "y_only": y_only,
            # three significant digits: 40 scenes against none is p = 1.8e-12, not 0
            "p_two_sided": float(f"{min(1.0, 2 * tail):.3g}") if n else 1.0}


def paired_ratio(x: Sequence[bool], y: Sequence[bool], z: float = 1.96) -> dict:
    """Success rate of ``x`` over that of ``y`` on the same scenes, with a 95% interval.

    The delta method on the log of the ratio of two paired proportions: with ``b`` scenes won by
    ``x`` alone, ``c`` by ``y`` alone and ``a`` by both, var(log r) = (b + c) / ((a + b)(a + c)).
    Half a scene is added to an arm with no success so that the interval stays finite."""
    both, x_only, y_only, _ = _paired_counts(x, y)
    sx, sy = both + x_only, both + y_only
    if not len(x) or (sx == 0 and sy == 0):
        return {"ratio": None, "ci95": (None, None)}
    fx, fy = (sx or 0.5), (sy or 0.5)
    ratio = fx / fy
    se = math.sqrt(max(x_only + y_only, 0.5) / (fx * fy))
    return {"ratio": round(sx / sy, 4) if sy else None,
            "ci95": (round(ratio * math.exp(-z * se), 4), round(ratio * math.exp(z * se), 4))}
