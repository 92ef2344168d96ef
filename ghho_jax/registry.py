"""The global planners by name, as a static table: name -> ``"module:function"``. Nothing is
imported until a planner is asked for (:func:`load`), so this module imports no planner and no
planner module imports it. :mod:`ghho_jax.planning` is the public interface to it.

A planner of ``ghho_jax.planners`` needs JAX; when its module cannot be imported the planner is
left out of :func:`ghho_jax.planning.planners` (the reference planners of
``ghho_jax.reference`` need only NumPy/SciPy and are always there).
"""
from __future__ import annotations

import importlib
from typing import Any, Callable

#: ``plan(grid_map, start, goal, *, seeds, config) -> list[PlanResult]`` of each planner.
PLANNERS: dict[str, str] = {
    "anyangle": "ghho_jax.reference.anyangle:plan_anyangle",
    "astar": "ghho_jax.reference.astar:plan_astar",
    "column_dp": "ghho_jax.reference.columns:plan_column_dp",
    "de": "ghho_jax.planners.de:plan_de",
    "random": "ghho_jax.planners.de:plan_random",
    "ghho": "ghho_jax.planners.ghho:plan",
    "ghho+": "ghho_jax.planners.ghho:plan_improved",
    "hho": "ghho_jax.planners.hho:plan",
    "ssa": "ghho_jax.planners.ssa:plan",
    "aco": "ghho_jax.planners.aco:plan",
    "aco_ga": "ghho_jax.planners.aco_ga:plan",
}

#: The many-problems form ``plan_many(grid_map, starts, goals, *, seeds, config)`` (one batched
#: computation for many start/goal pairs of one map) of the planners that have one.
MANY: dict[str, str] = {
    "ghho": "ghho_jax.planners.ghho:plan_many",
    "ghho+": "ghho_jax.planners.ghho:plan_many_improved",
    "hho": "ghho_jax.planners.hho:plan_many",
}

#: The form ``plan_each(grid_maps, starts, goals, *, seeds, config)`` for many problems each on
#: its own map of one shape (navigation's replans on what each robot has sensed), batched.
EACH: dict[str, str] = {
    "ghho": "ghho_jax.planners.ghho:plan_each",
    "ghho+": "ghho_jax.planners.ghho:plan_each_improved",
    "hho": "ghho_jax.planners.hho:plan_each",
}

#: Planners whose seed batch can be sharded over JAX devices (config ``devices``, see
#: :mod:`ghho_jax.planners.common`); the others run on the host.
SHARDED_ALGOS: tuple[str, ...] = ("hho", "ghho", "ghho+", "ssa", "aco", "aco_ga")

#: Planners whose module may fail to import (JAX missing): skipped rather than raised.
OPTIONAL_PREFIX = "ghho_jax.planners."


def load(spec: str) -> Callable[..., Any]:
    """The function a ``"module:function"`` entry names (importing its module)."""
    module, _, attr = spec.partition(":")
    return getattr(importlib.import_module(module), attr)


def try_load(spec: str) -> Callable[..., Any] | None:
    """:func:`load`, or None when ``spec``'s module is optional and cannot be imported."""
    try:
        return load(spec)
    except ImportError:
        if spec.startswith(OPTIONAL_PREFIX):
            return None
        raise
