"""What every global planner returns: :class:`PlanResult`, and :func:`plan_results`, the one
result per seed of a deterministic planner. This module imports no planner, so every planner
module can import it."""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import numpy as np

from ghho_jax import metrics


@dataclasses.dataclass
class PlanResult:
    """One planning run. ``path`` is in grid coordinates (cell (x, y) is [x, x+1] x [y, y+1]), so a
    cell centre is (x + 0.5, y + 0.5); it is empty when ``success`` is False. ``length`` is in
    metres (cells x resolution)."""

    algo: str
    seed: int
    success: bool
    path: np.ndarray
    length: float
    turns: int
    time_s: float
    reason: str | None = None
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)


PlannerFn = Callable[..., list[PlanResult]]


def plan_results(algo: str, seeds: list[int], path: np.ndarray | None, length: float, elapsed: float,
                 resolution: float, reason: str | None, extra: dict | None = None) -> list[PlanResult]:
    """One identical :class:`PlanResult` per seed for a deterministic planner."""
    ok = path is not None
    pts = path if ok else np.zeros((0, 2))
    turns = metrics.count_turns(pts) if ok else 0
    out = []
    for seed in seeds:
        out.append(PlanResult(algo=algo, seed=int(seed), success=ok, path=pts.copy(),
                              length=float(length * resolution) if ok else math.inf,
                              turns=turns, time_s=elapsed, reason=reason,
                              extra=dict(extra or {})))
    return out
