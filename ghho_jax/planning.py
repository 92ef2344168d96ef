"""What every global planner returns, and the registry the CLI and evaluation scripts use.

A planner is a function ``plan(grid_map, start, goal, *, seeds, config) -> list[PlanResult]``:
``start``/``goal`` are integer cells (x, y), already validated; ``seeds`` is a list of ints, one
result per seed, in order; ``config`` is a dict of overrides (empty for defaults). Deterministic
planners (the reference ones) ignore the seed but still return one result per seed.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable

import numpy as np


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
_PLANNERS: dict[str, PlannerFn] = {}


def register(name: str) -> Callable[[PlannerFn], PlannerFn]:
    def deco(fn: PlannerFn) -> PlannerFn:
        _PLANNERS[name] = fn
        return fn
    return deco


_MANY: dict[str, PlannerFn] = {}


def register_many(name: str) -> Callable[[PlannerFn], PlannerFn]:
    """Register the many-problems form ``plan_many(grid_map, starts, goals, *, seeds, config)`` of
    planner ``name`` (one batched computation for many start/goal pairs of one map)."""
    def deco(fn: PlannerFn) -> PlannerFn:
        _MANY[name] = fn
        return fn
    return deco


def get_planner_many(name: str) -> PlannerFn | None:
    """The many-problems form of planner ``name``, or None when it has none."""
    planners()
    return _MANY.get(name)


def planners() -> dict[str, PlannerFn]:
    """All registered global planners by name (importing their modules registers them)."""
    import ghho_jax.reference  # noqa: F401  (registers astar, anyangle)
    try:
        import ghho_jax.planners  # noqa: F401  (registers hho, ghho, aco, aco_ga, ssa)
    except ImportError:
        pass
    return dict(_PLANNERS)


def get_planner(name: str) -> PlannerFn:
    from ghho_jax.errors import InputError

    table = planners()
    if name not in table:
        raise InputError("algo", name, f"unknown planner; choose from {sorted(table)}")
    return table[name]
