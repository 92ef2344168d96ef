"""What every global planner returns, and the registry the CLI and evaluation scripts use.

A planner is a function ``plan(grid_map, start, goal, *, seeds, config) -> list[PlanResult]``:
``start``/``goal`` are integer cells (x, y), already validated; ``seeds`` is a list of ints, one
result per seed, in order; ``config`` is a dict of overrides (empty for defaults). Deterministic
planners (the reference ones) ignore the seed but still return one result per seed.

The planners by name are the static table of :mod:`ghho_jax.registry`; a planner's module is
imported when it is first asked for. :class:`PlanResult` lives in :mod:`ghho_jax.result` (which
the planner modules import) and is re-exported here.
"""
from __future__ import annotations

from ghho_jax import registry
from ghho_jax.result import PlannerFn, PlanResult

__all__ = ["PlanResult", "PlannerFn", "get_planner", "get_planner_many", "planners"]


def planners() -> dict[str, PlannerFn]:
    """All available global planners by name (a planner whose module cannot be imported, for
    want of JAX, is left out)."""
    out = {}
    for name, spec in registry.PLANNERS.items():
        fn = registry.try_load(spec)
        if fn is not None:
            out[name] = fn
    return out


def get_planner(name: str) -> PlannerFn:
    from ghho_jax.errors import InputError

    spec = registry.PLANNERS.get(name)
    fn = registry.try_load(spec) if spec is not None else None
    if fn is None:
        raise InputError("algo", name, f"unknown planner; choose from {sorted(planners())}")
    return fn


def get_planner_each(name: str) -> PlannerFn | None:
    """The form of planner ``name`` for many problems each on its own map of one shape, or None
    when it has none."""
    spec = registry.EACH.get(name)
    return registry.try_load(spec) if spec is not None else None


def get_planner_many(name: str) -> PlannerFn | None:
    """The many-problems form of planner ``name``, or None when it has none."""
    spec = registry.MANY.get(name)
    return registry.try_load(spec) if spec is not None else None
