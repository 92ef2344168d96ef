"""The static planner registry: every name resolves to a function, the many-problems forms are
planners too, and ``ghho_jax.planning`` serves them."""
from __future__ import annotations

from ghho_jax import planning, registry
from ghho_jax.result import PlanResult


def test_every_registry_entry_loads():
    for table in (registry.PLANNERS, registry.MANY):
        for name, spec in table.items():
            assert callable(registry.load(spec)), name
    assert set(registry.MANY) <= set(registry.PLANNERS)


def test_planning_serves_the_registry():
    assert list(planning.planners()) == list(registry.PLANNERS)
    assert planning.get_planner("astar") is registry.load(registry.PLANNERS["astar"])
    assert planning.get_planner_many("hho") is registry.load(registry.MANY["hho"])
    assert planning.get_planner_many("astar") is None
    assert planning.PlanResult is PlanResult
