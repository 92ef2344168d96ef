"""Exact 8-connected grid shortest paths (the MovingAI benchmark rule), host side.

Graph
-----
Nodes are the free cells. A cell is joined to its 4 orthogonal neighbours at cost 1 and to its 4
diagonal neighbours at cost sqrt(2). A diagonal move needs **both** orthogonally adjacent cells
free (no corner cutting), which is the rule MovingAI's ``.scen`` optimal lengths are computed with.
The map's outside is blocked.

Method
------
The name ``astar`` is kept for the API, but the search is a plain Dijkstra over the whole graph:
the graph is built with vectorised NumPy (one pass per direction) as a ``scipy.sparse`` matrix and
solved by ``scipy.sparse.csgraph.dijkstra`` from the start cell (compiled code). On the maps this
project uses (<= ~10^4 free cells) that takes a few milliseconds, faster than a pure-Python heapq
A* with the octile heuristic, and it is exact by construction (Dijkstra is A* with a zero
heuristic). The built graph is cached per occupancy array (a small LRU keyed on its bytes), so
many queries on one map share it.

The length is recounted from the path as ``n_orthogonal + sqrt(2) * n_diagonal`` moves (not the
floating Dijkstra sum), so it reproduces the ``.scen`` lengths to rounding.

Clearance (option ``clearance = c`` cells, default 0): a cell is a node only if its centre keeps
distance ``>= c`` from the blocked set and the outside, and a move only if its segment does
(exact, :func:`ghho_jax.reference.columns.segments_clear`); the graph is cached per (map, c).

Coordinates: ``start``/``goal`` are integer cells ``(x, y)`` (``occupancy[y, x]``); the returned
path is the sequence of cell centres in *grid coordinates* (``cell + 0.5``), shape ``(N, 2)``.
"""
from __future__ import annotations

import functools
import math
import time
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

from ghho_jax.errors import InputError
from ghho_jax.maps.gridmap import GridMap
from ghho_jax.result import PlanResult, plan_results

SQRT2 = math.sqrt(2.0)


def _check_occupancy(occupancy: Any) -> np.ndarray:
    return GridMap(occupancy).occupancy


def _check_cells(occ: np.ndarray, start: Any, goal: Any) -> tuple[tuple[int, int], tuple[int, int]]:
    gm = GridMap(occ)
    return gm.check_cell("start", start), gm.check_cell("goal", goal)


@functools.lru_cache(maxsize=8)
def _grid_graph_cached(key: bytes, shape: tuple[int, int], clearance: float = 0.0) -> csr_matrix:
    occ = np.frombuffer(key, dtype=bool).reshape(shape)
    return _grid_graph(occ, clearance)


def grid_graph(occupancy: np.ndarray, clearance: float = 0.0) -> csr_matrix:
    """The 8-connected graph :func:`astar` searches on ``occupancy`` at ``clearance`` (cells), from
    the per-map cache (built on first use)."""
    occ = _check_occupancy(occupancy)
    return _grid_graph_cached(occ.tobytes(), occ.shape, float(clearance))


def clear_caches() -> None:
    """Empty the per-map graph cache (the next query builds its graph again)."""
    _grid_graph_cached.cache_clear()


def _grid_graph(occ: np.ndarray, clearance: float = 0.0) -> csr_matrix:
    """Sparse (H*W, H*W) upper-triangular adjacency of the 8-connected, no-corner-cutting graph.

    Node id of cell (x, y) is ``y * W + x``; blocked cells are isolated nodes. ``clearance > 0``:
    nodes and moves as the module docstring says."""
    from ghho_jax.geometry import inflate_occupancy
    from ghho_jax.reference.columns import segments_clear

    h, w = occ.shape
    free = ~(inflate_occupancy(occ, clearance) if clearance > 0 else occ)
    ids = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []

    def add(mask: np.ndarray, src: np.ndarray, dst: np.ndarray, cost: float) -> None:
        src, dst = src[mask], dst[mask]
        if clearance > 0 and len(src):
            a = np.stack([src % w, src // w], 1) + 0.5
            b = np.stack([dst % w, dst // w], 1) + 0.5
            keep = segments_clear(occ, a, b, clearance)
            src, dst = src[keep], dst[keep]
        rows.append(src)
        cols.append(dst)
        vals.append(np.full(len(src), cost))

    # right: (x, y) -> (x + 1, y)
    add(free[:, :-1] & free[:, 1:], ids[:, :-1], ids[:, 1:], 1.0)
    # up: (x, y) -> (x, y + 1)
    add(free[:-1, :] & free[1:, :], ids[:-1, :], ids[1:, :], 1.0)
    # diagonal (x, y) -> (x + 1, y + 1): needs (x + 1, y) and (x, y + 1) free
    diag = free[:-1, :-1] & free[1:, 1:] & free[:-1, 1:] & free[1:, :-1]
    add(diag, ids[:-1, :-1], ids[1:, 1:], SQRT2)
    # anti-diagonal (x + 1, y) -> (x, y + 1): same four cells
    add(diag, ids[:-1, 1:], ids[1:, :-1], SQRT2)
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    v = np.concatenate(vals)
    return coo_matrix((v, (r, c)), shape=(h * w, h * w)).tocsr()


def _octile_length(cells: np.ndarray) -> float:
    steps = np.abs(np.diff(cells, axis=0)).sum(axis=1)
    n_diag = int((steps == 2).sum())
    n_orth = int((steps == 1).sum())
    return n_orth + SQRT2 * n_diag


def astar(occupancy: np.ndarray, start: tuple[int, int],
          goal: tuple[int, int], clearance: float = 0.0) -> tuple[np.ndarray | None, float]:
    """Shortest 8-connected path (diagonal cost sqrt(2), no corner cutting; with ``clearance``
    cells > 0 only cells and moves that keep that distance, module docstring).

    Returns ``(path, length)``: ``path`` the cell centres in grid coordinates, float64 ``(N, 2)``,
    ``length`` in cells; ``(None, inf)`` if the goal is unreachable. Bad inputs (not a 2-D grid,
    start/goal not integer free cells inside the map) raise :class:`InputError`."""
    occ = _check_occupancy(occupancy)
    (sx, sy), (gx, gy) = _check_cells(occ, start, goal)
    h, w = occ.shape
    if (sx, sy) == (gx, gy):
        return np.array([[sx + 0.5, sy + 0.5]]), 0.0
    graph = _grid_graph_cached(occ.tobytes(), occ.shape, float(clearance))
    s, g = sy * w + sx, gy * w + gx
    dist, pred = dijkstra(graph, directed=False, indices=s, return_predecessors=True)
    if not np.isfinite(dist[g]):
        return None, math.inf
    node = g
    chain = [node]
    while node != s:
        node = int(pred[node])
        if node < 0:  # pragma: no cover - dijkstra guarantees a chain when dist is finite
            raise RuntimeError("broken predecessor chain")
        chain.append(node)
    chain.reverse()
    ids = np.asarray(chain)
    cells = np.stack([ids % w, ids // w], axis=1).astype(np.float64)
    return cells + 0.5, _octile_length(cells)


def plan_astar(grid_map: GridMap, start: Any, goal: Any, *, seeds: list[int],
               config: dict | None = None) -> list[PlanResult]:
    """Registered planner ``astar``: deterministic, one identical result per seed (the path is
    computed once; ``time_s`` is the wall time of that computation). Config ``clearance``
    (cells, default 0)."""
    from ghho_jax.reference.columns import check_clearance

    config = dict(config or {})
    unknown = sorted(set(config) - {"clearance"})
    if unknown:
        raise InputError("config", unknown, "unknown option(s); astar takes clearance")
    clearance = check_clearance(config.get("clearance", 0.0))
    start = grid_map.check_cell("start", start)
    goal = grid_map.check_cell("goal", goal)
    t0 = time.perf_counter()
    path, length = astar(grid_map.occupancy, start, goal, clearance)
    elapsed = time.perf_counter() - t0
    reason = None
    if path is None:
        reason = "unreachable" if clearance <= 0 else f"unreachable at clearance {clearance:g}"
    return plan_results("astar", seeds, path, length, elapsed, grid_map.resolution, reason)
