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
(exact, :func:`ghho_jax.reference.columns.segments_clear`); the graph is cached per (map, c),
and the graph of a map that blocks a few more cells than a cached one is that one's, with the
moves near the added cells tested again (:mod:`ghho_jax.reference.mapcache`).

Coordinates: ``start``/``goal`` are integer cells ``(x, y)`` (``occupancy[y, x]``); the returned
path is the sequence of cell centres in *grid coordinates* (``cell + 0.5``), shape ``(N, 2)``.
"""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

from ghho_jax.errors import InputError
from ghho_jax.maps.gridmap import GridMap
from ghho_jax.reference.mapcache import MapCache, added_squares
from ghho_jax.result import PlanResult, plan_results

SQRT2 = math.sqrt(2.0)


def _check_occupancy(occupancy: Any) -> np.ndarray:
    return GridMap(occupancy).occupancy


def _check_cells(occ: np.ndarray, start: Any, goal: Any) -> tuple[tuple[int, int], tuple[int, int]]:
    gm = GridMap(occ)
    return gm.check_cell("start", start), gm.check_cell("goal", goal)


def grid_graph(occupancy: np.ndarray, clearance: float = 0.0) -> csr_matrix:
    """The 8-connected graph :func:`astar` searches on ``occupancy`` at ``clearance`` (cells), from
    the per-map cache (built on first use)."""
    return _graph(_check_occupancy(occupancy), clearance)


def clear_caches() -> None:
    """Empty the per-map graph cache (the next query builds its graph again)."""
    GRAPH_CACHE.clear()


#: The four move directions: the (source, destination) cells of every possible move, as slices
#: of a (H, W) array ("anti": (x + 1, y) -> (x, y + 1)); a move's mask is indexed like its source
#: slice (row-major).
_ENDS = {
    "right": ((slice(None), slice(None, -1)), (slice(None), slice(1, None))),
    "up": ((slice(None, -1), slice(None)), (slice(1, None), slice(None))),
    "diag": ((slice(None, -1), slice(None, -1)), (slice(1, None), slice(1, None))),
    "anti": ((slice(None, -1), slice(1, None)), (slice(1, None), slice(None, -1))),
}
_DIAGONAL = ("diag", "anti")


def _ends(a: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``a`` at the source and at the destination cell of every move of direction ``name``."""
    src, dst = _ENDS[name]
    return a[src], a[dst]


def _move_cells(shape: tuple[int, int], name: str) -> tuple[np.ndarray, np.ndarray]:
    """Source and destination node ids of every possible move of direction ``name``."""
    return _ends(np.arange(shape[0] * shape[1]).reshape(shape), name)


def _move_free(free: np.ndarray, name: str) -> np.ndarray:
    """The moves of direction ``name`` between free nodes (a diagonal needs all four cells of its
    2 x 2 block free: no corner cutting)."""
    if name in _DIAGONAL:
        (a, b), (c, d) = _ends(free, "diag"), _ends(free, "anti")
        return a & b & c & d
    a, b = _ends(free, name)
    return a & b


def _segments(shape, name, mask):
    """The (source, destination) cell-centre segments of the moves in ``mask``."""
    w = shape[1]
    src, dst = (c[mask] for c in _move_cells(shape, name))
    a = np.stack([src % w, src // w], 1) + 0.5
    b = np.stack([dst % w, dst // w], 1) + 0.5
    return a, b


def _moves(occ: np.ndarray, clearance: float = 0.0) -> dict[str, np.ndarray]:
    """The allowed moves of every direction (module docstring), as masks over source cells."""
    from ghho_jax.geometry import inflate_occupancy
    from ghho_jax.reference.columns import segments_clear

    free = ~(inflate_occupancy(occ, clearance) if clearance > 0 else occ)
    out = {}
    for name in _ENDS:
        mask = _move_free(free, name)
        if clearance > 0 and mask.any():
            a, b = _segments(occ.shape, name, mask)
            mask[mask] = segments_clear(occ, a, b, clearance)
        out[name] = mask
    return out


def _moves_update(parent_occ, parent, occ, added, clearance) -> dict[str, np.ndarray]:
    """:func:`_moves` of ``occ`` from the moves of its subset ``parent_occ``
    (:mod:`ghho_jax.reference.mapcache`): the moves between nodes that still keep the clearance,
    tested again only against the added cells, where a move can come within the clearance of
    one (an endpoint within ``ceil(c) + 1`` cells of it)."""
    from scipy import ndimage

    from ghho_jax.geometry import inflate_occupancy
    from ghho_jax.reference.columns import clear_segments

    free = ~inflate_occupancy(occ, clearance)
    k = int(math.ceil(clearance)) + 1
    near = ndimage.binary_dilation(added, structure=np.ones((2 * k + 1, 2 * k + 1), bool))
    squares = added_squares(added)
    out = {}
    for name in _ENDS:
        mask = parent[name] & _move_free(free, name)
        test = mask & np.logical_or(*_ends(near, name))
        if test.any():
            a, b = _segments(occ.shape, name, test)
            mask[test] = clear_segments(squares, a, b, clearance)
        out[name] = mask
    return out


def _to_graph(shape: tuple[int, int], moves: dict[str, np.ndarray]) -> csr_matrix:
    """Sparse (H*W, H*W) upper-triangular adjacency of the moves (node id of cell (x, y) is
    ``y * W + x``; blocked cells are isolated nodes)."""
    h, w = shape
    rows, cols, vals = [], [], []
    for name in _ENDS:
        src, dst = (c[moves[name]] for c in _move_cells(shape, name))
        rows.append(src)
        cols.append(dst)
        vals.append(np.full(len(src), SQRT2 if name in _DIAGONAL else 1.0))
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    v = np.concatenate(vals)
    return coo_matrix((v, (r, c)), shape=(h * w, h * w)).tocsr()


def _graph_built(occ, clearance):
    moves = _moves(occ, clearance)
    return moves, _to_graph(occ.shape, moves)


def _graph_updated(parent_occ, parent, occ, added, clearance):
    moves = _moves_update(parent_occ, parent[0], occ, added, clearance)
    return moves, _to_graph(occ.shape, moves)


#: The graphs built so far, with their moves (per map and clearance;
#: :mod:`ghho_jax.reference.mapcache`).
GRAPH_CACHE = MapCache(_graph_built, _graph_updated)


def _graph(occ: np.ndarray, clearance: float = 0.0) -> csr_matrix:
    return GRAPH_CACHE.get(occ, clearance)[1]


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
    graph = _graph(occ, clearance)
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
