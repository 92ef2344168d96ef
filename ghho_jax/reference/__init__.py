"""Exact reference planners (host side, NumPy/SciPy): 8-connected grid shortest paths, exact
any-angle shortest paths (radius 0 and radius r) and the exact optimum of the column encoding.
Their planner functions ``plan_astar``, ``plan_anyangle`` and ``plan_column_dp`` are the global
planners ``astar``, ``anyangle`` and ``column_dp`` of :mod:`ghho_jax.registry`."""
from ghho_jax.reference.anyangle import AnyAngleSolution, anyangle, convex_corners, solve_anyangle
from ghho_jax.reference.astar import astar
from ghho_jax.reference.columns import column_optimum

__all__ = ["AnyAngleSolution", "anyangle", "astar", "column_optimum", "convex_corners",
           "solve_anyangle"]
