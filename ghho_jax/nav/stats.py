"""Summaries of navigation episodes, with 95% intervals: Wilson for rates, t for means, and
order statistics for the clearance beyond the radius (median and 1st percentile)."""
from __future__ import annotations

import collections
import math
from typing import Any, Sequence

import numpy as np

from ghho_jax.dwa.controller import FAILURES


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95% Wilson score interval of a binomial rate."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_interval(values: Sequence[float | None]) -> dict[str, Any]:
    """Mean with a 95% t-interval, and the median."""
    from scipy import stats

    vals = np.asarray([v for v in values if v is not None and np.isfinite(v)], float)
    if len(vals) == 0:
        return {"mean": None, "ci95": None, "median": None, "n": 0}
    mean = float(vals.mean())
    out = {"mean": mean, "ci95": None, "median": float(np.median(vals)), "n": int(len(vals))}
    if len(vals) > 1:
        half = float(stats.t.ppf(0.975, len(vals) - 1) * vals.std(ddof=1) / math.sqrt(len(vals)))
        out["ci95"] = [mean - half, mean + half]
    return out


def distinct_episodes(rows: list[dict[str, Any]]) -> int:
    """The number of different episodes among ``rows`` (class, steps, replans, length in mm)."""
    return len({(r.get("failure"), r.get("steps"), r.get("replans"),
                 None if r.get("length") is None else round(float(r["length"]), 3)) for r in rows})


def summarise(rows: list[dict[str, Any]], *, exclude_no_way: bool = True) -> dict[str, Any]:
    """Rates (with Wilson intervals) over the episodes that have a way to the goal (the
    scenarios whose unknown boxes close every way, ``row["way"] is False``, are counted apart),
    failure classes, means of time, length and clearance over the reached ones, the gap
    beyond the radius (median, 1st percentile) over all episodes, ``contacts``: the episodes
    with a contact (gap < 0) that the at-fault rule does not count, and ``distinct_episodes``:
    how many rated episodes differ (in class, steps, replans or length to the mm). A named
    scenario run with a deterministic global planner repeats one episode for every seed."""
    rated = [r for r in rows if not (exclude_no_way and r.get("way") is False)]
    n = len(rated)
    out: dict[str, Any] = {"episodes": len(rows), "rated": n,
                           "no_way_scenarios": len(rows) - n}
    for key in ("reached", "collision"):
        k = sum(bool(r[key]) for r in rated)
        out[key] = k
        out[f"{key}_rate"] = k / n if n else None
        out[f"{key}_ci95"] = list(wilson_interval(k, n))
    out["distinct_episodes"] = distinct_episodes(rated)
    out["contacts"] = sum(1 for r in rows if r.get("gap") is not None and r["gap"] < 0
                          and not r["collision"])
    cls = collections.Counter(r["failure"] for r in rated)
    out["classes"] = {c: cls.get(c, 0) for c in FAILURES if cls.get(c, 0)}
    reached = [r for r in rated if r["reached"]]
    for key in ("time_s", "length", "turns", "smoothness", "min_clearance"):
        out[key] = mean_interval([r.get(key) for r in reached])
    for key in ("time_over_optimum", "time_over_true_optimum"):
        if any(r.get(key) is not None for r in reached):
            out[key] = mean_interval([r.get(key) for r in reached])
    gaps = np.asarray([r["gap"] for r in rows if r.get("gap") is not None], float)
    out["gap"] = ({"median": float(np.median(gaps)), "p1": float(np.percentile(gaps, 1)),
                   "min": float(gaps.min())} if len(gaps) else None)
    return out
