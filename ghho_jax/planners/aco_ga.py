"""ACO_GA baseline: ACO whose ant paths also go through genetic operators every generation
(paper Sec. 4.2, Table 3; the paper's MATLAB baseline is its reference [30], whose details our
copy of the paper does not give).

Formulation
-----------
The colony, heuristic, tabu list, pheromone and its update are exactly those of
:mod:`ghho_jax.planners.aco` (Dorigo et al.'s Ant System). Hybridising ACO with a GA on the
ants' tours follows the usual ACO-GA scheme for grid path planning (ants construct the
population, GA crossover/mutation refine it, the refined population lays the pheromone). Each
generation:

1. the ants walk (as in ACO);
2. **crossover** (probability ``p_crossover`` = 0.8 per pair): the ants are paired by a random
   permutation; two successful parents that share an interior cell (common-node crossover,
   the standard GA operator for grid paths) exchange their tails at a common cell drawn
   uniformly among the shared ones. Tails that create a loop are cut (the path from the first to
   the last visit of a repeated cell is removed), so children are simple paths;
3. **mutation** (probability ``p_mutation`` = 0.05 per successful path): node replacement, a
   documented simpler operator than re-walking a sub-path: an interior cell ``c_k`` is drawn
   uniformly and replaced by a cell drawn uniformly among those that are reachable from
   ``c_{k-1}`` and reach ``c_{k+1}`` by allowed moves (8-connected, free, no corner cut) and are
   not already on the path; nothing happens when there is none;
4. offspring replace their parents only when feasible (start -> goal by allowed moves, checked
   with :func:`ghho_jax.planners.aco.path_feasible`, and not longer than the path buffer);
   infeasible offspring are discarded;
5. pheromone update as in ACO, laid by the population after the GA operators; the best path so
   far is taken over the ants' tours *and* the offspring.

Choices where the paper is silent: Table 3 gives no alpha, beta or Q for ACO_GA, so ACO's
(2, 6, 1) are used; no selection step beyond "offspring replace parents" (the pheromone already
biases the next generation to good paths). Everything else (static shapes, seeding, timing,
convergence curve) is as documented in :mod:`ghho_jax.planners.aco`.
"""
from __future__ import annotations

import dataclasses
from typing import Any

from ghho_jax.errors import check_number
from ghho_jax.planners.aco import (ACOParams, Context, cells_length, params_from_config,
                                   path_feasible, solve, validate_common_params)
from ghho_jax.result import PlanResult


@dataclasses.dataclass(frozen=True)
class ACOGAParams(ACOParams):
    """ACO_GA settings; defaults are Table 3 (p_crossover 0.8, p_mutation 0.05, rho 0.1, 50 ants,
    200 generations) plus ACO's alpha/beta/Q."""

    p_crossover: float = 0.8
    p_mutation: float = 0.05

    def __post_init__(self) -> None:
        validate_common_params(self)
        for name in ("p_crossover", "p_mutation"):
            object.__setattr__(self, name, float(check_number(name, getattr(self, name),
                                                              minimum=0.0, maximum=1.0)))

    @classmethod
    def from_config(cls, config: dict[str, Any] | None) -> "ACOGAParams":
        return params_from_config(cls, config)


# --------------------------------------------------------------------------- operators (one path)
def remove_loops(cells: Any, n: Any, n_cells: int, out_len: int) -> tuple[Any, Any, Any]:
    """Cut every loop of a flat-index path: from each cell jump to its last occurrence.

    Returns ``(out (out_len,), k, fits)``: the simple path (padded with -1), its number of cells
    and whether it fitted into ``out_len``. Consecutive cells of the result are consecutive in the
    input, so allowed moves stay allowed."""
    import jax
    import jax.numpy as jnp

    m = cells.shape[0]
    idx = jnp.arange(m)
    valid = idx < n
    last = jnp.full((n_cells,), -1, jnp.int32).at[jnp.where(valid, cells, n_cells)].max(
        idx.astype(jnp.int32), mode="drop")

    def body(s):
        pos, k, out = s
        x = cells[pos]
        out = out.at[jnp.minimum(k, out_len - 1)].set(jnp.where(k < out_len, x, out[out_len - 1]))
        return last[x] + 1, k + 1, out

    _, k, out = jax.lax.while_loop(lambda s: s[0] < n, body,
                                   (jnp.int32(0), jnp.int32(0), jnp.full((out_len,), -1, jnp.int32)))
    fits = k <= out_len
    return out, k, fits


def crossover(key: Any, c1: Any, n1: Any, c2: Any, n2: Any, ctx: Context) -> tuple[Any, ...]:
    """Common-node crossover of two simple paths (flat cells, buffers of ``ctx.max_len``).

    Returns ``(a, na, ok_a, b, nb, ok_b)``; ``ok`` is False (and the child is the parent) when the
    parents share no interior cell or the child is infeasible / too long."""
    import jax
    import jax.numpy as jnp

    m = ctx.max_len
    idx = jnp.arange(m, dtype=jnp.int32)
    pos2 = jnp.full((ctx.n_cells,), -1, jnp.int32).at[jnp.where(idx < n2, c2, ctx.n_cells)].set(
        idx, mode="drop")
    j_of_i = pos2[jnp.clip(c1, 0, ctx.n_cells - 1)]
    cand = (idx > 0) & (idx < n1 - 1) & (j_of_i > 0) & (j_of_i < n2 - 1) & (c1 >= 0)
    any_common = jnp.any(cand)
    i = jax.random.categorical(key, jnp.where(cand, 0.0, -jnp.inf)).astype(jnp.int32)
    i = jnp.where(any_common, i, 0)
    j = jnp.where(any_common, j_of_i[i], 0)
    big = jnp.arange(2 * m, dtype=jnp.int32)

    def splice(h1, cut1, h2, cut2, nh2):
        raw = jnp.where(big < cut1, h1[jnp.clip(big, 0, m - 1)],
                        h2[jnp.clip(big - cut1 + cut2, 0, m - 1)])
        raw_n = cut1 + nh2 - cut2
        raw = jnp.where(big < raw_n, raw, -1)
        out, k, fits = remove_loops(raw, raw_n, ctx.n_cells, m)
        ok = any_common & fits & path_feasible(out, k, ctx.nbt, ctx.start, ctx.goal)
        return out, k, ok

    (a, b), (na, nb), (ok_a, ok_b) = jax.vmap(splice)(
        jnp.stack([c1, c2]), jnp.stack([i, j]), jnp.stack([c2, c1]), jnp.stack([j, i]),
        jnp.stack([n2, n1]))
    a, na = jnp.where(ok_a, a, c1), jnp.where(ok_a, na, n1)
    b, nb = jnp.where(ok_b, b, c2), jnp.where(ok_b, nb, n2)
    return a, na, ok_a, b, nb, ok_b


def mutate(key: Any, c: Any, n: Any, ctx: Context) -> tuple[Any, Any]:
    """Node-replacement mutation of a simple path. Returns ``(c', changed)`` (``c'`` has the same
    number of cells ``n``; it is ``c`` when nothing changed)."""
    import jax
    import jax.numpy as jnp

    m = ctx.max_len
    k_node, k_new = jax.random.split(key)
    interior = (jnp.arange(m) > 0) & (jnp.arange(m) < n - 1)
    k = jax.random.categorical(k_node, jnp.where(interior, 0.0, -jnp.inf)).astype(jnp.int32)
    k = jnp.clip(k, 1, m - 2)
    prev, nxt = c[k - 1], c[k + 1]
    on_path = jnp.zeros((ctx.n_cells,), bool).at[jnp.where(jnp.arange(m) < n, c, ctx.n_cells)].set(
        True, mode="drop")
    cand = ctx.nbt[jnp.clip(prev, 0, ctx.n_cells - 1)]                    # (8,)
    candc = jnp.clip(cand, 0, ctx.n_cells - 1)
    reach = jnp.any(ctx.nbt[candc] == nxt, axis=1)
    ok = (cand >= 0) & ~on_path[candc] & reach
    pick = jax.random.categorical(k_new, jnp.where(ok, 0.0, -jnp.inf))
    new = c.at[k].set(candc[pick])
    changed = (n >= 3) & jnp.any(ok) & jnp.any(interior)
    changed = changed & path_feasible(new, n, ctx.nbt, ctx.start, ctx.goal)
    return jnp.where(changed, new, c), changed


def ga_step(key: Any, cells: Any, n: Any, length: Any, success: Any, ctx: Context,
            op_params: Any) -> tuple[Any, Any, Any, Any]:
    """The GA part of one ACO_GA generation on the ants' tours ``cells (A, max_len)``.
    ``op_params = [p_crossover, p_mutation]``."""
    import jax
    import jax.numpy as jnp

    p_cx, p_mut = op_params[0], op_params[1]
    ants = cells.shape[0]
    k_perm, k_do, k_cx, k_mdo, k_mut = jax.random.split(key, 5)
    pairs = ants // 2
    if pairs > 0:
        perm = jax.random.permutation(k_perm, ants)
        i1, i2 = perm[0:2 * pairs:2], perm[1:2 * pairs:2]
        do = (jax.random.uniform(k_do, (pairs,)) < p_cx) & success[i1] & success[i2]
        a, na, ok_a, b, nb, ok_b = jax.vmap(crossover, in_axes=(0, 0, 0, 0, 0, None))(
            jax.random.split(k_cx, pairs), cells[i1], n[i1], cells[i2], n[i2], ctx)
        acc_a, acc_b = do & ok_a, do & ok_b
        cells = cells.at[i1].set(jnp.where(acc_a[:, None], a, cells[i1]))
        n = n.at[i1].set(jnp.where(acc_a, na, n[i1]))
        cells = cells.at[i2].set(jnp.where(acc_b[:, None], b, cells[i2]))
        n = n.at[i2].set(jnp.where(acc_b, nb, n[i2]))
    do_m = (jax.random.uniform(k_mdo, (ants,)) < p_mut) & success
    mutated, changed = jax.vmap(mutate, in_axes=(0, 0, 0, None))(
        jax.random.split(k_mut, ants), cells, n, ctx)
    cells = jnp.where((do_m & changed)[:, None], mutated, cells)
    new_len = jax.vmap(cells_length, in_axes=(0, 0, None))(cells, n, ctx.width)
    length = jnp.where(success, new_len, length)
    return cells, n, length, success


def plan(grid_map: Any, start: Any, goal: Any, *, seeds: list[int],
         config: dict[str, Any] | None = None) -> list[PlanResult]:
    """ACO_GA (Table 3: 50 ants, 200 generations, p_crossover 0.8, p_mutation 0.05, rho 0.1).
    ``config`` overrides any :class:`ACOGAParams` field."""
    params = ACOGAParams.from_config(config)
    return solve(grid_map, start, goal, seeds=seeds, params=params, population_op=ga_step,
                 op_params=(params.p_crossover, params.p_mutation), algo="aco_ga")
