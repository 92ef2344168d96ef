"""GHHO: HHO with the paper's three improvements (Sec. 2.2, Table 1), each switchable for an
ablation (``chaotic_init``, ``segmented``, ``mutation``; all on for "ghho"). The algorithm itself
is :mod:`ghho_jax.planners.hho`; the improvement-specific operators are in
:mod:`ghho_jax.planners.ghho_ops` (re-exported here) and this module holds the GHHO planners.

1. Circle-Tent chaotic initialisation, Eqs. (11)-(13), a = 0.499, x_t = 0.1, x_c = 0.9. "mod" is
   read as mod 1 (the Circle map's usual form). One chaotic sequence per run: ``x_0 ~ U(0, 1)`` from
   the run's key, iterated ``N * D`` times with Eq. (13); value ``k = i * D + j`` (hawk-major)
   initialises dimension ``j`` of hawk ``i`` as ``LB + x_k (UB - LB)``. Eq. (13) maps [0, 1] into
   [0, x_t + x_c) = [0, 1).
   **Finding**: with the paper's constants Eq. (13) is *not* chaotic. Its Circle part (K = 0.5 < 1,
   Omega = 0.2) is mode-locked, and every start falls within a few dozen steps onto one attracting
   5-cycle {0.1046, 0.2514, 0.3850, 0.5563, 0.7940}, so after the transient each gene takes one of
   five values (the paper's Fig. 2 shows a uniform cloud; we cannot reproduce it). Implemented as
   written; the ablation in ``eval/global_tables.py`` measures its effect.
2. Segmented global-local search (Sec. 2.2.2): from the paper's ``t >= T/2`` (t = 1..T) on,
   ``global_hawks`` (4) hawks keep doing the exploration of Eq. (1) whatever |E| is, the rest follow
   the usual |E|-schedule (which from T/2 is all exploitation). Which hawks: the paper does not
   say; by default the ``global_hawks`` *worst* by current fitness (re-chosen every iteration: the
   least useful exploiters explore; ``global_select="worst"``), or the fixed first indices
   (``"first"``).
3. Hard-constraint mutation (Sec. 2.2.3, Remark 3): every generated position (the initial
   population, the besiege/exploration result, Y and Z of the dives) is mutated before its
   fitness is computed. Column encoding (the paper's):
   :func:`ghho_jax.planners.encoding.mutate_rows` re-draws only the failed dimensions (a
   colliding segment), uniformly among the rows of their column that make both segments free
   (else those free from the left neighbour, else the free cells), even and odd dimensions in
   turn, up to 4 pairs of passes (16 for the initial population); a move it cannot make
   feasible is discarded. Other encodings: :func:`ghho_jax.planners.encoding.repair_many`.
   The named option ``mutation_pick="nearest"`` moves the dimension to the pooled row nearest
   the gene instead (the smallest adjustment back to feasibility): much shorter paths where few
   rows are blocked (``lab`` with the robot's clearance: 1.08x against 1.74x the optimum), but
   the paper robot's fusion reaches less often on the named scenarios (docs/global.md).

Genes are row offsets from the straight start-goal line (``column_relative=True``, the default
of every population planner; the paper does not say what a gene is measured from).

Planners defined here (named in :mod:`ghho_jax.registry`)
----------------------------------------------------------
* ``"ghho"``: the paper's GHHO, faithful defaults (the three improvements on, Table 3 values), fed
  no exact planner.
* ``"ghho+"``: a named preset beyond the paper, **not** the paper's algorithm: GHHO, then an
  exact any-angle refinement (``refine``, :func:`ghho_jax.planners.encoding.refine`) of its 8
  best distinct final hawks and of the A* route (``refine_astar``), and the exact any-angle
  search through the corners within ``refine_band`` (12) cells of them; host-side, the raw GHHO
  path is kept in ``extra["raw"]`` and the refinement time is added to ``time_s``. Any
  ``config`` key overrides the preset.
"""
from __future__ import annotations

from ghho_jax.planners import common, hho
from ghho_jax.planners.ghho_ops import (TWO_PI, circle_map, circle_tent_map,  # noqa: F401
                                        circle_tent_population, circle_tent_sequence,
                                        global_group, tent_map)


def default_params():
    return hho.HHOParams(chaotic_init=True, segmented=True, mutation=True)


FAITHFUL = {"chaotic_init": True, "segmented": True, "mutation": True}
IMPROVED = {"refine": True, "refine_top": 8, "refine_astar": True, "refine_band": 12.0}


def plan(grid_map, start, goal, *, seeds, config=None):
    """GHHO: HHO + Circle-Tent init + segmented search + hard-constraint mutation."""
    on = {"chaotic_init": True, "segmented": True, "mutation": True}
    params = common.make_params(hho.HHOParams, {**on, **dict(config or {})})
    return hho.plan_with("ghho", params, grid_map, start, goal, seeds)


def plan_many(grid_map, starts, goals, *, seeds, config=None):
    """GHHO for many problems of one map at once (run ``i``: ``starts[i] -> goals[i]``)."""
    on = {"chaotic_init": True, "segmented": True, "mutation": True}
    params = common.make_params(hho.HHOParams, {**on, **dict(config or {})})
    return hho.plan_many_with("ghho", params, grid_map, starts, goals, seeds)


def plan_improved(grid_map, start, goal, *, seeds, config=None):
    """GHHO + the improved preset ``IMPROVED`` (beyond the paper; module docstring)."""
    on = {"chaotic_init": True, "segmented": True, "mutation": True, **IMPROVED}
    params = common.make_params(hho.HHOParams, {**on, **dict(config or {})})
    return hho.plan_with("ghho+", params, grid_map, start, goal, seeds)


def plan_each(grid_maps, starts, goals, *, seeds, config=None):
    """GHHO for many problems, each on its own map of one shape (replanning on what each robot
    has sensed), batched (:func:`ghho_jax.planners.common.solve_each`)."""
    from ghho_jax.planners import common, hho

    params = common.make_params(hho.HHOParams, {**FAITHFUL, **dict(config or {})})
    return hho.plan_each_with("ghho", params, grid_maps, starts, goals, seeds)


def plan_each_improved(grid_maps, starts, goals, *, seeds, config=None):
    """``ghho+`` for many problems, each on its own map of one shape, batched."""
    from ghho_jax.planners import common, hho

    params = common.make_params(hho.HHOParams, {**FAITHFUL, **IMPROVED, **dict(config or {})})
    return hho.plan_each_with("ghho+", params, grid_maps, starts, goals, seeds)


def plan_many_improved(grid_map, starts, goals, *, seeds, config=None):
    """``ghho+`` for many problems of one map at once."""
    from ghho_jax.planners import common, hho

    params = common.make_params(hho.HHOParams, {**FAITHFUL, **IMPROVED, **dict(config or {})})
    return hho.plan_many_with("ghho+", params, grid_map, starts, goals, seeds)
