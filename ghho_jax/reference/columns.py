"""The column encoding's geometry and its exact optimum (host side, NumPy).

The paper's GHHO encodes a path by one row per intermediate column (start in the first column,
goal in the last; Table 3 "search dimension 18" on a 20 x 20 map). This module generalises that
*slice* encoding to any start and goal and holds everything about it that depends only on the map:

Frame (:func:`column_frame`)
    The slices are the grid lines of the dominant axis of ``start -> goal``: the columns strictly
    between start and goal when ``|dx| >= |dy|``, else the rows (the map is then transposed, so in
    the *canonical frame* the slices are always columns and a gene is always a row). If the start
    lies right of the goal the problem is solved goal -> start and the path reversed. A path has
    one vertex per slice, at a cell centre, joined by straight segments; it is monotone along the
    axis. With the start in column 0 and the goal in column ``W - 1`` this is the paper's
    encoding exactly. Paths that must double back along the axis (mazes, rooms) are not in the
    search space: then no column path exists and the planners say so.

Exact segment tables (:func:`segment_table`)
    ``table[j, r, s]``: the segment from the centre of canonical cell ``(j, r)`` to ``(j + 1, s)``
    is free. Clearance 0: :func:`ghho_jax.geometry.segment_free` (the one exact segment rule).
    Clearance ``c > 0``: the exact Euclidean distance from the segment to every blocked square and
    to the outside of the map is ``>= c`` (the distance formula of
    :func:`ghho_jax.geometry.path_clearance`, evaluated against the blocked squares that can be
    within ``c``: a square farther than ``c`` in x or y cannot be closer in Euclidean distance, so
    the pruning is exact). Tables are cached per (map, transposition, clearance).

Exact optimum (:func:`column_optimum`, planner ``column_dp``)
    The shortest path of the encoding: a dynamic program over the slices, ``cost[k+1][s] = min_r
    cost[k][r] + sqrt(1 + (r - s)^2)`` over free segments, ``O(U H^2)``. This is the exact
    optimum of the search space that HHO/GHHO/SSA explore, so their gap to it measures the
    optimiser; the gap between it and :func:`ghho_jax.reference.anyangle` measures the encoding.
"""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from ghho_jax.errors import InputError, check_number
from ghho_jax.geometry import (GridIndex, inflate_occupancy, path_clearance, polyline_free,
                               segment_free, segment_square_distance)
from ghho_jax.maps.gridmap import GridMap
from ghho_jax.reference.mapcache import MapCache, added_squares
from ghho_jax.result import PlanResult, plan_results

#: Largest segment table built (entries of ``(W' - 1, H', H')``); larger maps need another
#: encoding (``encoding="waypoints"``).
TABLE_MAX_ENTRIES = 1 << 25


@dataclasses.dataclass(frozen=True)
class ColumnFrame:
    """Where a start/goal pair puts the slices. Canonical coordinates: ``transpose`` swaps x and
    y; ``reverse``: the canonical problem runs from the goal to the start."""

    transpose: bool
    reverse: bool
    shape: tuple[int, int]        # canonical (H', W')
    start: tuple[int, int]        # canonical start cell (x, y), left of ``goal``
    goal: tuple[int, int]

    @property
    def units(self) -> int:
        """Number of slices strictly between start and goal (the genes)."""
        return self.goal[0] - self.start[0] - 1

    def to_original(self, pts: np.ndarray) -> np.ndarray:
        """Canonical polyline (start -> goal of the canonical problem) -> the caller's polyline
        (its start -> its goal, original coordinates)."""
        pts = np.asarray(pts, np.float64)
        if self.transpose:
            pts = pts[..., ::-1]
        return pts[::-1] if self.reverse else pts


def column_frame(shape: tuple[int, int], start: tuple[int, int], goal: tuple[int, int]) -> ColumnFrame:
    """The canonical frame of ``start -> goal`` on a map of ``shape = (H, W)`` (cells (x, y))."""
    h, w = shape
    sx, sy = (int(v) for v in start)
    gx, gy = (int(v) for v in goal)
    transpose = abs(gy - sy) > abs(gx - sx)
    if transpose:
        sx, sy, gx, gy = sy, sx, gy, gx
        h, w = w, h
    reverse = sx > gx
    if reverse:
        sx, sy, gx, gy = gx, gy, sx, sy
    return ColumnFrame(transpose, reverse, (h, w), (sx, sy), (gx, gy))


def canonical(occupancy: np.ndarray, transpose: bool) -> np.ndarray:
    occ = np.asarray(occupancy, bool)
    return np.ascontiguousarray(occ.T) if transpose else occ


def check_clearance(value: Any) -> float:
    """The ``clearance`` option (cells, >= 0; 0 = the paper's segment rule)."""
    return float(check_number("clearance", value, nonnegative=True))


# --------------------------------------------------------------------------- exact tables
def _boundary_squares(occ: np.ndarray, pad: int) -> np.ndarray:
    """Lower-left corners (x, y) of the blocked squares that touch a free cell (4-neighbours),
    the map padded by ``pad`` blocked cells (the outside is blocked). A segment between free cell
    centres that comes within ``c`` of the blocked set comes within ``c`` of one of these (its
    nearest blocked point lies on the boundary)."""
    p = np.pad(occ, pad, constant_values=True)
    q = np.pad(p, 1, constant_values=True)
    free_nb = (~q[:-2, 1:-1]) | (~q[2:, 1:-1]) | (~q[1:-1, :-2]) | (~q[1:-1, 2:])
    ys, xs = np.nonzero(p & free_nb)
    return np.stack([xs - pad, ys - pad], 1).astype(np.float64)


def segments_clear(occupancy: np.ndarray, a: np.ndarray, b: np.ndarray, c: float) -> np.ndarray:
    """Exact: segment ``a[i] -> b[i]`` (grid coordinates, endpoints inside the map) keeps Euclidean
    distance ``>= c`` from every blocked square and from the outside of the map."""
    a, b = np.asarray(a, np.float64).reshape(-1, 2), np.asarray(b, np.float64).reshape(-1, 2)
    if c <= 0:
        return np.ones(len(a), bool)
    squares = _boundary_squares(np.asarray(occupancy, bool), int(math.ceil(c)) + 1)
    return clear_segments(squares, a, b, c)


def clear_segments(squares: np.ndarray, a: np.ndarray, b: np.ndarray, c: float,
                   budget: int = 4_000_000) -> np.ndarray:
    """Exact: distance from each segment ``a[i] -> b[i]`` to the squares is ``>= c``. Squares whose
    x or y gap to the segment's bounding box is ``>= c`` cannot be closer than ``c`` and are skipped
    (they are masked before the exact distance)."""
    out = np.ones(len(a), bool)
    if len(a) == 0 or len(squares) == 0:
        return out
    lo_seg = np.minimum(a, b)
    hi_seg = np.maximum(a, b)
    step = max(1, budget // max(len(squares), 1))
    for k in range(0, len(a), step):
        sl = slice(k, k + step)
        lo, hi = lo_seg[sl, None, :], hi_seg[sl, None, :]
        q = squares[None]
        near = ((q + 1.0 > lo - c) & (q < hi + c)).all(-1)          # (S, K)
        rows, cols = np.nonzero(near)
        if len(rows) == 0:
            continue
        d = segment_square_distance(a[sl][rows], b[sl][rows], squares[cols])
        bad = d < c
        out[k + rows[bad]] = False
    return out


def _slice_segments(j: int, rr: np.ndarray, ss: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The segments from the centres of cells ``(j, rr)`` to ``(j + 1, ss)``."""
    a = np.stack([np.full(len(rr), j + 0.5), rr + 0.5], 1)
    b = np.stack([np.full(len(rr), j + 1.5), ss + 0.5], 1)
    return a, b


def _near_slice(squares: np.ndarray, j: int, clearance: float) -> np.ndarray:
    """The squares that a segment of slice ``j`` can come within ``clearance`` of (by x)."""
    return squares[(squares[:, 0] + 1.0 > j + 0.5 - clearance)
                   & (squares[:, 0] < j + 1.5 + clearance)]


def _table_uncached(occ: np.ndarray, clearance: float) -> np.ndarray:
    h, w = occ.shape
    index = GridIndex.build(occ)
    cell_ok = free_cells(occ, clearance)                              # (W, H)
    table = np.zeros((max(w - 1, 0), h, h), bool)
    rows = np.arange(h)
    r, s = np.meshgrid(rows, rows, indexing="ij")
    squares = _boundary_squares(occ, int(math.ceil(clearance)) + 1) if clearance > 0 else None
    for j in range(w - 1):
        cand = cell_ok[j][:, None] & cell_ok[j + 1][None, :]
        rr, ss = r[cand], s[cand]
        if len(rr) == 0:
            continue
        a, b = _slice_segments(j, rr, ss)
        ok = segment_free(index, a, b, max_columns=3)
        if clearance > 0:
            idx = np.nonzero(ok)[0]
            ok[idx] = clear_segments(_near_slice(squares, j, clearance), a[idx], b[idx], clearance)
        table[j, rr, ss] = ok
    return table


def _table_update(parent_occ: np.ndarray, parent: np.ndarray, occ: np.ndarray, added: np.ndarray,
                  clearance: float) -> np.ndarray:
    """:func:`_table_uncached` of ``occ`` from the table of its subset ``parent_occ``
    (:mod:`ghho_jax.reference.mapcache`): the entries whose cells still keep the clearance,
    tested again only against the added cells, in the slices they can reach."""
    cell_ok = free_cells(occ, clearance)
    table = parent & cell_ok[:-1, :, None] & cell_ok[1:, None, :]
    squares = added_squares(added)
    for j in range(table.shape[0]):
        sq = _near_slice(squares, j, clearance)
        if not len(sq):
            continue
        rr, ss = np.nonzero(table[j])
        table[j, rr, ss] = clear_segments(sq, *_slice_segments(j, rr, ss), clearance)
    return table


def _read_only(fn):
    """``fn`` whose returned table is made read-only (it is shared through the cache)."""
    def wrapped(*args):
        table = fn(*args)
        table.setflags(write=False)
        return table
    return wrapped


#: The segment tables built so far (per map and clearance; :mod:`ghho_jax.reference.mapcache`).
TABLE_CACHE = MapCache(_read_only(_table_uncached), _read_only(_table_update))


def clear_caches() -> None:
    """Empty the per-map table cache (the next query builds its table again)."""
    TABLE_CACHE.clear()


def segment_table(occupancy: np.ndarray, clearance: float = 0.0) -> np.ndarray:
    """``(W - 1, H, H)`` bool: ``table[j, r, s]`` = the segment from the centre of cell ``(j, r)``
    to the centre of ``(j + 1, s)`` is free (clearance 0) or keeps exact Euclidean distance
    ``>= clearance`` cells from the blocked set and the outside (module docstring). Read-only,
    cached per map and clearance."""
    occ = np.ascontiguousarray(np.asarray(occupancy, bool))
    h, w = occ.shape
    if max(w - 1, 0) * h * h > TABLE_MAX_ENTRIES:
        raise InputError("encoding", "column",
                         f"map too large for the column encoding's segment table ({w - 1} x {h} x "
                         f"{h} > {TABLE_MAX_ENTRIES}); use encoding='waypoints'")
    return TABLE_CACHE.get(occ, clearance)


def free_cells(occupancy: np.ndarray, clearance: float = 0.0) -> np.ndarray:
    """``(W, H)`` bool (indexed [column, row]): the cell is free and its centre keeps distance
    ``>= clearance`` from the blocked set and the outside (exact, :func:`inflate_occupancy`)."""
    occ = np.asarray(occupancy, bool)
    blocked = inflate_occupancy(occ, clearance) if clearance > 0 else occ
    return np.ascontiguousarray((~blocked).T)


def frame_table(occupancy: np.ndarray, frame: ColumnFrame, clearance: float = 0.0) -> np.ndarray:
    """The segment table of the frame's canonical map."""
    return segment_table(canonical(occupancy, frame.transpose), clearance)


# --------------------------------------------------------------------------- the exact optimum
@dataclasses.dataclass
class ColumnSolution:
    """``path`` (original coordinates, start -> goal, cell centres) and ``length`` (cells) of the
    best column path, or ``None`` / inf with ``reason``; ``rows``: the canonical row per slice."""

    path: np.ndarray | None
    length: float
    rows: np.ndarray | None
    reason: str | None
    frame: ColumnFrame


def reachable(table: np.ndarray, frame: ColumnFrame) -> bool:
    """Is there any column path (forward reachability over the frame's slices)?"""
    (sx, sy), (gx, gy) = frame.start, frame.goal
    reach = np.zeros(table.shape[1], bool)
    reach[sy] = True
    for j in range(sx, gx):
        reach = (reach[:, None] & table[j]).any(axis=0)
        if not reach.any():
            return False
    return bool(reach[gy])


NO_COLUMN_PATH = ("no column path: no path with one vertex per {axis} between start and goal "
                  "(monotone along the start-goal axis) is collision-free{clear}; the map needs "
                  "backtracking along that axis (encoding='waypoints' searches around an A* route, "
                  "beyond the paper)")


def no_column_path_reason(frame: ColumnFrame, clearance: float) -> str:
    clear = f" at clearance {clearance:g}" if clearance > 0 else ""
    return NO_COLUMN_PATH.format(axis="row" if frame.transpose else "column", clear=clear)


def column_optimum(occupancy: np.ndarray, start: tuple[int, int], goal: tuple[int, int],
                   clearance: float = 0.0) -> ColumnSolution:
    """The exact best column path (module docstring); ``start``/``goal`` integer free cells."""
    occ = np.asarray(occupancy, bool)
    frame = column_frame(occ.shape, start, goal)
    if tuple(start) == tuple(goal):
        p = np.array([[start[0] + 0.5, start[1] + 0.5]])
        return ColumnSolution(p, 0.0, np.zeros(0, int), None, frame)
    table = frame_table(occ, frame, clearance)
    (sx, sy), (gx, gy) = frame.start, frame.goal
    h = table.shape[1]
    rows = np.arange(h)
    step = np.sqrt(1.0 + (rows[:, None] - rows[None, :]) ** 2.0)
    cost = np.full(h, np.inf)
    cost[sy] = 0.0
    back = []
    for j in range(sx, gx):
        tot = np.where(table[j], cost[:, None] + step, np.inf)       # (from r, to s)
        arg = np.argmin(tot, axis=0)
        cost = tot[arg, rows]
        back.append(arg)
    if not np.isfinite(cost[gy]):
        return ColumnSolution(None, math.inf, None, no_column_path_reason(frame, clearance), frame)
    chain = [gy]
    for arg in back[::-1]:
        chain.append(int(arg[chain[-1]]))
    chain = np.asarray(chain[::-1])                                  # rows of columns sx..gx
    cols = np.arange(sx, gx + 1)
    pts = np.stack([cols + 0.5, chain + 0.5], 1).astype(np.float64)
    return ColumnSolution(frame.to_original(pts), float(cost[gy]), chain[1:-1], None, frame)


def plan_column_dp(grid_map: GridMap, start: Any, goal: Any, *, seeds: list[int],
                   config: dict | None = None) -> list[PlanResult]:
    """Registered planner ``column_dp``: the exact optimum of the column encoding
    (:func:`column_optimum`); config ``clearance`` (cells, default 0). Deterministic: one
    identical result per seed."""
    config = dict(config or {})
    unknown = sorted(set(config) - {"clearance"})
    if unknown:
        raise InputError("config", unknown, "unknown option(s); column_dp takes clearance")
    clearance = check_clearance(config.get("clearance", 0.0))
    start = grid_map.check_cell("start", start)
    goal = grid_map.check_cell("goal", goal)
    t0 = time.perf_counter()
    sol = column_optimum(grid_map.occupancy, start, goal, clearance)
    elapsed = time.perf_counter() - t0
    if sol.path is not None and len(sol.path) > 1:       # the host check every planner passes
        ok = (path_clearance(grid_map.occupancy, sol.path) >= clearance if clearance > 0
              else bool(polyline_free(GridIndex.build(grid_map.occupancy), sol.path)))
        if not ok:   # pragma: no cover - the table is the exact test
            raise RuntimeError("column_dp path failed the exact check")
    return plan_results("column_dp", seeds, sol.path, sol.length, elapsed, grid_map.resolution,
                    sol.reason, extra={"units": sol.frame.units, "transpose": sol.frame.transpose})
