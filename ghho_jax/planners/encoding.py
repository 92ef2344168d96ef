"""Path encodings and the fitness shared by every population planner (HHO, GHHO, SSA).

An individual is a real vector ``x`` of ``D`` genes inside the box ``[lb, ub]``. It is grouped into
``U`` *units* of ``G`` genes (``D = U * G``); unit ``u`` decodes to polyline vertex ``u + 1``, the
path being ``start, p_1, ..., p_U, goal`` (grid coordinates, cell centres at ``+0.5``).

``column`` encoding (the paper's, Table 3 "search dimension 18" on a 20 x 20 map)
    ``G = 1``, ``D = U = W - 2``. Gene ``j`` is the row of the path in column ``j + 1``: it is
    rounded to the nearest integer row (``round_rows=True``, as the public MATLAB codes of this
    family do) and the vertex is the centre ``(j + 1.5, row + 0.5)``. The start must be in column 0
    and the goal in column ``W - 1`` (or the reverse: then the problem is solved goal-to-start and
    the path reversed). Genes live in ``[0, H - 1]``. Option beyond the paper,
    ``column_relative=True``: gene ``j`` is a row *offset* in ``[-(H - 1), H - 1]`` from the
    straight start-goal line (row clipped to the map): HHO's well-known pull of positions towards
    the origin of the search space then pulls paths towards the straight line instead of towards
    row 0 (measured in ``eval/global_tables.py``). With rounded rows every segment joins two
    cell centres of adjacent columns, so the exact test :func:`ghho_jax.geometry.segment_free` is
    evaluated once per (column, row, row) triple on the host and looked up (``table``); this is a
    cache of the one exact geometry test, not a second checker. ``round_rows=False`` (an option
    beyond the paper: continuous rows) calls ``segment_free`` in JAX with a 3-column window.

``waypoints`` encoding (general maps: rooms, mazes, warehouses; not in the paper)
    ``G = 2``. A coarse route is the 8-connected A* path (:func:`ghho_jax.reference.astar`, with a
    small in-module Dijkstra fallback while that module does not exist). ``U`` base points are put
    at equal arc-length spacing along it, and unit ``u`` is a 2-D offset in ``[-box, box]^2`` around
    base point ``u`` (vertex clipped to the map rectangle). Segments are tested with
    ``segment_free(max_columns=...)``; the window is set from the largest possible segment, so the
    windowed test is exact here.

Float32 vs float64: the JAX fitness runs in float32 (geometry tolerance 1e-4 cell), the host check
of the returned path in float64 (1e-9). To make both agree, free vertices (waypoints, continuous
rows) are snapped to a lattice of 1/16 cell: for segments between lattice points every quantity the
exact test compares with a grid line is either exactly on it or at least ``1 / (256 |dx|)`` away
(> 1e-4 for the windowed segments used here), far above float32 rounding. Obstacle corners, where
any-angle optima bend, are lattice points, so the lattice costs no optimality there.

Fitness (minimised)
    ``F(x) = length(x) + penalty * n_bad(x)``, ``n_bad`` = number of colliding segments (a vertex
    on a blocked cell makes both its segments collide). ``penalty`` = 1 + the longest possible
    decoded path (sum of the largest possible segment lengths), so **every feasible path beats
    every infeasible one** and fewer collisions always rank better. A planner reports success only
    if its best path has ``n_bad == 0`` and passes the host (float64) exact check.

Hard-constraint mutation (GHHO, Sec. 2.2.3, Remark 3: "mutate the dimensions that failed to
avoid obstacles").

* Column encoding with a segment table (``spec.chain``): :func:`chain_repair`, one left-to-right
  pass over the columns (``lax.scan``; O(U) table lookups per individual). Unit ``u`` failed if
  the segment from the previous (already final) vertex to it collides, or if it is a dead end (no
  free column path on to the goal: then a later segment must collide whatever the later genes
  are). A failed unit, and only a failed unit, takes the *valid* row (free segment from the
  previous vertex and not a dead end) nearest to its gene value (or a random valid row). The
  previous vertex is always valid, so some valid row always exists: every repaired individual is
  collision-free whenever any column path exists. Why a chain and not independent re-draws: a
  unit whose neighbours are many rows apart has no free single-unit re-draw; fixing the units in
  path order makes each unit's left neighbour final before it is tested. The tables
  (:func:`chain_tables`, ``(U, H, H)`` int16 "nearest valid row below/above") are built on the
  host from the exact segment table.
* Other encodings (waypoints, continuous rows, very large maps): :func:`repair`, in three
  vectorised passes: (1) units whose own vertex lies on a blocked cell, (2) even and (3) odd units
  one of whose two segments still collides (red-black). Each bad unit gets ``tries`` re-draws,
  all tested at once: draw ``k`` (k = 1..tries) is uniform within ``k / tries`` of the box width
  around the current value (clipped to the box); the first draw whose two segments are free
  replaces the unit; if none is free the unit keeps its value (the fitness penalty ranks it).
  A unit's draws come from its own key (``fold_in(stage key, unit)``), so :func:`repair_many`
  builds and tests them only for the units that need one (3-9 % of them), the whole population
  at once.

Host-side post-passes (options beyond the paper): :func:`shortcut` (greedy line of sight,
reported apart) and :func:`refine` (any-angle refinement of the vertices to convex obstacle
corners, option ``refine`` / the ``"ghho+"`` preset).
"""
from __future__ import annotations

import dataclasses
import heapq
import math
from typing import Any, NamedTuple

import numpy as np

from ghho_jax.errors import InputError
from ghho_jax.geometry import GridIndex, segment_free

ENCODINGS = ("column", "waypoints", "auto")
TABLE_MAX_ENTRIES = 1 << 24
CHAIN_MAX_ENTRIES = 1 << 22   # (U, H, H) int16 chain-repair tables up to this size (else draws)
LATTICE = 16.0   # free vertices are snapped to multiples of 1/16 cell (see module docstring)


class Unreachable(InputError):
    """No route at all from start to goal: planners report failure (success False), not bad input."""


@dataclasses.dataclass(frozen=True)
class Spec:
    """Static (hashable) description of an encoding: part of the jit cache key."""

    kind: str                 # "column" | "waypoints"
    units: int                # U
    genes_per_unit: int       # G
    use_table: bool           # column + rounded rows: segment table lookups
    round_rows: bool
    max_columns: int | None   # window for segment_free (None = full)
    reverse: bool             # column encoding solved goal -> start (host reverses the path)
    relative: bool = False    # column genes are row offsets from the start-goal line
    chain: bool = False       # column + table: chain repair tables (chain_lo/hi) are built

    @property
    def dim(self) -> int:
        return self.units * self.genes_per_unit


class Problem(NamedTuple):
    """Array data of one planning problem (a pytree, passed to the jitted functions)."""

    index: GridIndex     # jax GridIndex of the map
    start: Any           # (2,) grid coords of the first vertex
    goal: Any            # (2,) grid coords of the last vertex
    lb: Any              # (D,)
    ub: Any              # (D,)
    base: Any            # (U, 2): column: (x of centre, unused); waypoints: base points
    table: Any           # column+table: (W - 1, H, H) bool; else (1, 1, 1)
    size: Any            # (2,) (W, H) float
    penalty: Any         # () float
    chain_lo: Any = None  # (U, H, H) int16 nearest valid row <= r (or -1); else (1, 1, 1)
    chain_hi: Any = None  # (U, H, H) int16 nearest valid row >= r (or H); else (1, 1, 1)


# --------------------------------------------------------------------------- host-side building
def segment_table(index: GridIndex, width: int, height: int) -> np.ndarray:
    """``table[j, r, s]``: the segment from the centre of cell (j, r) to (j + 1, s) is free
    (exact :func:`segment_free`, float64)."""
    j, r, s = np.meshgrid(np.arange(width - 1), np.arange(height), np.arange(height), indexing="ij")
    a = np.stack([j + 0.5, r + 0.5], -1).reshape(-1, 2)
    b = np.stack([j + 1.5, s + 0.5], -1).reshape(-1, 2)
    out = np.empty(len(a), bool)
    step = 1 << 16
    for k in range(0, len(a), step):
        out[k:k + step] = segment_free(index, a[k:k + step], b[k:k + step], max_columns=3)
    return out.reshape(width - 1, height, height)


def column_path_exists(table: np.ndarray, start_row: int, goal_row: int) -> bool:
    """Is there a column-encoded path (one cell centre per column) from start to goal?"""
    reach = np.zeros(table.shape[1], bool)
    reach[start_row] = True
    for j in range(table.shape[0]):
        reach = (reach[:, None] & table[j]).any(axis=0)
        if not reach.any():
            return False
    return bool(reach[goal_row])


def chain_tables(table: np.ndarray, goal_row: int) -> tuple[np.ndarray, np.ndarray]:
    """Tables of the chain repair (column encoding, see :func:`chain_repair`).

    ``valid[u, p, s]``: unit ``u`` (column ``u + 1``) may take row ``s`` after row ``p`` in column
    ``u``: the segment is free (``table[u, p, s]``) and some column path continues from
    ``(u + 1, s)`` to the goal (backward reachability, so a row that is not a dead end).
    Returns ``lo[u, p, r]`` = the largest valid ``s <= r`` (-1 if none) and ``hi[u, p, r]`` = the
    smallest valid ``s >= r`` (H if none), int16; ``valid[u, p, r] == (lo[u, p, r] == r)``."""
    cols, h, _ = table.shape
    units = cols - 1
    reach = np.zeros((units, h), bool)          # reach[u, s]: goal reachable from unit u at row s
    reach[units - 1] = table[units, :, goal_row]
    for u in range(units - 2, -1, -1):
        reach[u] = (table[u + 1] & reach[u + 1][None, :]).any(axis=1)
    valid = table[:units] & reach[:, None, :]    # (U, H, H)
    rows = np.arange(h)
    lo = np.maximum.accumulate(np.where(valid, rows, -1), axis=-1)
    hi = np.minimum.accumulate(np.where(valid, rows, h)[..., ::-1], axis=-1)[..., ::-1]
    dt = np.int16 if h < 32000 else np.int32
    return lo.astype(dt), hi.astype(dt)


def _dijkstra_route(index: GridIndex, occ: np.ndarray, start, goal) -> np.ndarray | None:
    """8-connected shortest route between cell centres (fallback when ghho_jax.reference is
    missing); a move is allowed iff the exact segment test says it is free."""
    h, w = occ.shape
    moves = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]
    ys, xs = np.mgrid[0:h, 0:w]
    ok = {}
    for dx, dy in moves:
        a = np.stack([xs + 0.5, ys + 0.5], -1)
        b = a + np.array([dx, dy], float)
        inside = (xs + dx >= 0) & (xs + dx < w) & (ys + dy >= 0) & (ys + dy < h)
        free = np.zeros((h, w), bool)
        free[inside] = segment_free(index, a[inside], b[inside], max_columns=3)
        ok[(dx, dy)] = free & ~occ
    dist = np.full((h, w), np.inf)
    prev = -np.ones((h, w, 2), int)
    sx, sy = start
    dist[sy, sx] = 0.0
    heap = [(0.0, sx, sy)]
    while heap:
        d, x, y = heapq.heappop(heap)
        if d > dist[y, x]:
            continue
        if (x, y) == tuple(goal):
            break
        for dx, dy in moves:
            if ok[(dx, dy)][y, x]:
                nx, ny = x + dx, y + dy
                nd = d + math.hypot(dx, dy)
                if nd < dist[ny, nx] - 1e-12:
                    dist[ny, nx] = nd
                    prev[ny, nx] = (x, y)
                    heapq.heappush(heap, (nd, nx, ny))
    gx, gy = goal
    if not np.isfinite(dist[gy, gx]):
        return None
    cells = [(gx, gy)]
    while cells[-1] != (sx, sy):
        x, y = cells[-1]
        cells.append(tuple(prev[y, x]))
    return np.asarray(cells[::-1], float) + 0.5


def coarse_route(grid_map, index: GridIndex, start, goal) -> np.ndarray | None:
    """The waypoint encoding's seed route (grid coords), or None if the goal is unreachable."""
    try:
        from ghho_jax.reference import astar
        astar = getattr(astar, "astar", astar)      # package function or module of that name
    except ImportError:
        astar = None
    if callable(astar):
        path, _ = astar(grid_map.occupancy, tuple(start), tuple(goal))
        return None if path is None else np.asarray(path, float)
    return _dijkstra_route(index, grid_map.occupancy, start, goal)


def _resample(route: np.ndarray, count: int) -> np.ndarray:
    seg = np.hypot(*np.diff(route, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    targets = s[-1] * np.arange(1, count + 1) / (count + 1)
    return np.stack([np.interp(targets, s, route[:, 0]), np.interp(targets, s, route[:, 1])], -1)


def build(grid_map, start, goal, *, encoding: str = "auto", round_rows: bool = True,
          waypoints: int | None = None, box: float | None = None, column_relative: bool = False,
          index: GridIndex | None = None):
    """Build ``(spec, problem_numpy, info)`` for a map and start/goal cells (validated ints).
    ``index``: the map's :class:`GridIndex` when the caller has it (problems of one map share it)."""
    if encoding not in ENCODINGS:
        raise InputError("encoding", encoding, f"must be one of {ENCODINGS}")
    occ = grid_map.occupancy
    h, w = occ.shape
    start = tuple(int(v) for v in start)
    goal = tuple(int(v) for v in goal)
    index = GridIndex.build(occ) if index is None else index
    info: dict[str, Any] = {}
    column_ok = (w >= 3 and {start[0], goal[0]} == {0, w - 1} and start[0] != goal[0])
    if encoding == "column" and not column_ok:
        raise InputError("encoding", "column",
                         f"map too small (W={w} < 3) or start/goal not in the first/last column "
                         f"(start={start}, goal={goal}, W={w}) for the column encoding")
    table = None
    if column_ok and encoding in ("column", "auto"):
        reverse = start[0] == w - 1
        s, g = (goal, start) if reverse else (start, goal)
        use_table = round_rows and (w - 1) * h * h <= TABLE_MAX_ENTRIES
        if use_table or encoding == "auto":
            table = segment_table(index, w, h)
        if encoding == "auto" and not column_path_exists(table, s[1], g[1]):
            info["auto"] = "no column path: waypoints"
        else:
            units = w - 2
            chain = use_table and units * h * h <= CHAIN_MAX_ENTRIES
            spec = Spec("column", units, 1, use_table, round_rows, 3, reverse, column_relative,
                        chain)
            if chain:
                lo_t, hi_t = chain_tables(table, g[1])
            else:
                lo_t = hi_t = np.zeros((1, 1, 1), np.int16)
            xs = np.arange(1, w - 1) + 0.5
            line = s[1] + (g[1] - s[1]) * (xs - 0.5 - s[0]) / (g[0] - s[0])   # row of the line
            lo, hi = (-(h - 1.0), h - 1.0) if column_relative else (0.0, h - 1.0)
            diag = math.hypot(1.0, h)
            prob = Problem(index=index, start=np.array(s, float) + 0.5,
                           goal=np.array(g, float) + 0.5,
                           lb=np.full(units, lo), ub=np.full(units, hi),
                           base=np.stack([xs, line], -1),
                           table=table if use_table else np.zeros((1, 1, 1), bool),
                           size=np.array([w, h], float),
                           penalty=np.array((units + 1) * diag + 1.0),
                           chain_lo=lo_t, chain_hi=hi_t)
            info["encoding"] = "column"
            return spec, prob, info
    # ---- waypoints
    route = coarse_route(grid_map, index, start, goal)
    if route is None:
        raise Unreachable("goal", goal, "is not reachable from the start (no coarse route)")
    length = float(np.hypot(*np.diff(route, axis=0).T).sum()) if len(route) > 1 else 0.0
    if waypoints is None:
        # one unit per ~4 cells of route, rounded up to a multiple of 4: problems of one map then
        # share few static shapes (Spec), so a batch of random start/goal pairs compiles a few
        # programs instead of one per route length (common.solve_many)
        units = int(np.clip(4 * math.ceil(math.ceil(length / 4.0) / 4), 4, 40))
    else:
        units = int(waypoints)
        if units < 1:
            raise InputError("waypoints", waypoints, "must be >= 1 (D >= 1)")
    spacing = length / (units + 1)
    r = float(box) if box is not None else float(np.clip(0.75 * spacing, 1.5, 4.0))
    if not (math.isfinite(r) and r > 0):
        raise InputError("box", box, "must be a finite number > 0")
    base = _resample(route, units) if len(route) > 1 else np.repeat(route[:1], units, 0)
    diag = math.hypot(w, h)
    max_seg = min(spacing + 2 * r * math.sqrt(2.0), diag)
    max_columns = 8 * int(math.ceil((min(spacing + 2 * r, w) + 3) / 8))   # few distinct shapes
    max_columns = None if max_columns >= w + 2 else max_columns
    prob = Problem(index=index, start=np.array(start, float) + 0.5, goal=np.array(goal, float) + 0.5,
                   lb=np.full(2 * units, -r), ub=np.full(2 * units, r), base=base,
                   table=np.zeros((1, 1, 1), bool), size=np.array([w, h], float),
                   penalty=np.array((units + 1) * max(max_seg, diag) + 1.0),
                   chain_lo=np.zeros((1, 1, 1), np.int16), chain_hi=np.zeros((1, 1, 1), np.int16))
    spec = Spec("waypoints", units, 2, False, round_rows, max_columns, False)
    info.update(encoding="waypoints", route_length=length, box=r)
    return spec, prob, info


def device_dtypes(prob: Problem) -> Problem:
    """``prob`` as host (NumPy) arrays of the dtypes the jitted planners take (float32 geometry,
    bool table, int16 chain tables, the index's int32 tables): what batched calls stack and
    shard, with no JAX array made per problem (``to_jax`` of 1000 problems cost ~2.5 s)."""
    f32 = np.float32
    index = prob.index._replace(size=np.asarray(prob.index.size, f32))
    return Problem(index, *(np.asarray(a, f32) for a in prob[1:6]), np.asarray(prob.table, bool),
                   np.asarray(prob.size, f32), np.asarray(prob.penalty, f32),
                   np.asarray(prob.chain_lo), np.asarray(prob.chain_hi))


def to_jax(prob: Problem) -> Problem:
    """:func:`device_dtypes` as JAX arrays."""
    import jax

    return jax.tree.map(jax.numpy.asarray, device_dtypes(prob))


# --------------------------------------------------------------------------- decoding + fitness
def _unit_points(spec: Spec, prob: Problem, genes: Any, xp: Any, units: Any = None) -> Any:
    """genes (..., U, G) -> vertices (..., U, 2); with ``units`` (K,) unit indices, genes
    (..., K, G) of those units."""
    base = prob.base if units is None else prob.base[units]
    if spec.kind == "column":
        rows = genes[..., 0]
        if spec.relative:
            rows = xp.clip(rows + base[:, 1], 0.0, prob.size[1] - 1.0)
        rows = xp.round(rows) if spec.round_rows else xp.round(rows * LATTICE) / LATTICE
        x = xp.broadcast_to(base[:, 0], rows.shape)
        return xp.stack([x, rows + 0.5], -1)
    pts = xp.round((base + genes) * LATTICE) / LATTICE
    return xp.clip(pts, 0.0, prob.size)


def decode(spec: Spec, prob: Problem, x: Any, xp: Any = None) -> Any:
    """Genes (..., D) -> polyline (..., U + 2, 2) from start to goal (grid coords)."""
    if xp is None:
        import jax.numpy as xp
    x = xp.asarray(x)
    genes = x.reshape(x.shape[:-1] + (spec.units, spec.genes_per_unit))
    mid = _unit_points(spec, prob, genes, xp)
    lead = mid.shape[:-2]
    s = xp.broadcast_to(prob.start, lead + (1, 2)).astype(mid.dtype)
    g = xp.broadcast_to(prob.goal, lead + (1, 2)).astype(mid.dtype)
    return xp.concatenate([s, mid, g], axis=-2)


def _rows(spec: Spec, prob: Problem, pts: Any, xp: Any) -> Any:
    return xp.floor(pts[..., 1]).astype(xp.int32)


def _seg_free(spec: Spec, prob: Problem, a: Any, b: Any, col: Any, xp: Any) -> Any:
    """Free flags of segments a -> b (..., 2); ``col`` = column of ``a`` (column+table only)."""
    if spec.use_table:
        ra = xp.floor(a[..., 1]).astype(xp.int32)
        rb = xp.floor(b[..., 1]).astype(xp.int32)
        return prob.table[col, ra, rb]
    return segment_free(prob.index, a, b, xp=xp, max_columns=spec.max_columns)


def segments_ok(spec: Spec, prob: Problem, pts: Any, xp: Any = None) -> Any:
    """(..., U + 2, 2) polyline -> (..., U + 1) segment-free flags."""
    if xp is None:
        import jax.numpy as xp
    cols = xp.arange(spec.units + 1)
    return _seg_free(spec, prob, pts[..., :-1, :], pts[..., 1:, :], cols, xp)


def _length(pts: Any, xp: Any) -> Any:
    d = pts[..., 1:, :] - pts[..., :-1, :]
    return xp.sqrt((d ** 2).sum(-1)).sum(-1)


def fitness(spec: Spec, prob: Problem, x: Any, xp: Any = None) -> tuple[Any, Any]:
    """``(F, n_bad)`` of genes (..., D): length + penalty * colliding segments (module docstring)."""
    if xp is None:
        import jax.numpy as xp
    pts = decode(spec, prob, x, xp)
    nbad = (~segments_ok(spec, prob, pts, xp)).sum(-1)
    return _length(pts, xp) + prob.penalty * nbad, nbad


def fitness_with_flags(spec: Spec, prob: Problem, x: Any, ok: Any) -> Any:
    """:func:`fitness`'s F of genes (..., D) whose segment-free flags ``ok`` (..., U + 1) are known
    (from :func:`repair_many`)."""
    import jax.numpy as jnp

    return _length(decode(spec, prob, x, jnp), jnp) + prob.penalty * (~ok).sum(-1)


def clip(prob: Problem, x: Any) -> Any:
    import jax.numpy as jnp

    return jnp.clip(x, prob.lb, prob.ub)


def _unit_draws(key: Any, unit: Any, tries: int, genes_per_unit: int) -> Any:
    """The ``(tries, G)`` uniform draws in [-1, 1) of one unit at one stage: their own key,
    ``fold_in(stage key, unit)``, so a unit's draws do not depend on which units are drawn."""
    import jax

    return jax.random.uniform(jax.random.fold_in(key, unit), (tries, genes_per_unit),
                              minval=-1.0, maxval=1.0)


def repair(spec: Spec, prob: Problem, x: Any, key: Any, tries: int) -> Any:
    """Hard-constraint mutation (Sec. 2.2.3): re-draw colliding units (module docstring).

    ``x``: (D,) genes of one individual; :func:`repair_many` of that one row, in one round.
    Planners call :func:`repair_many` on the whole population: the same genes (a test pins it)."""
    return repair_many(spec, prob, x[None], key[None], tries)[0][0]


def repair_many(spec: Spec, prob: Problem, x: Any, keys: Any, tries: int, slots: int = 0) -> tuple[Any, Any]:
    """:func:`repair` of every row of ``x`` (M, D) with ``keys[i]`` (M,), and the segment-free
    flags (M, U + 1) of the result.

    Three stages: (1) units whose own vertex lies on a blocked cell, then red-black over units
    with a colliding segment, (2) even and (3) odd units. A unit that needs a re-draw tries
    ``tries`` of them (draw ``i`` uniform within ``i / tries`` of the box width around its current
    value, from the unit's own key ``fold_in(stage key, unit)``) and takes the first whose two
    segments are free: the smallest change found. Only those units are drawn and tested -- 3-9 %
    of the units of a GHHO population on paper-50 (20 hawks, 16 units), whose re-draw tests were
    ~94 % of an iteration when every unit did them. Per stage their indices are gathered
    (``jnp.nonzero``) and handled ``slots`` at a time (0: all M * U in one round); a
    ``fori_loop`` runs as many rounds as the stage needs, so no unit is skipped, and every round
    reads the stage's starting genes, so the round width never changes the result. The segment
    flags are computed once, after the vertex stage: a red-black stage changes only units whose
    two neighbours stay, and a changed unit's two segments were just tested free."""
    import jax
    import jax.numpy as jnp

    m = x.shape[0]
    u, g = spec.units, spec.genes_per_unit
    total = m * u
    width = total if slots <= 0 else min(int(slots), total)
    padded = width * ((total + width - 1) // width)
    lb = prob.lb.reshape(u, g)
    ub = prob.ub.reshape(u, g)
    cols = jnp.arange(u)
    stage_keys = jax.vmap(lambda k: jax.random.split(k, 3))(keys)              # (M, 3)
    radius = (jnp.arange(1, tries + 1, dtype=jnp.float32) / tries)[:, None, None] * (ub - lb)

    def redraw(genes, pts, need, stage):
        """Genes after re-drawing the units in ``need`` (M, U), and which of them changed."""
        flat = need.reshape(-1)
        order = jnp.nonzero(flat, size=padded, fill_value=total)[0]

        def one_round(r, out):
            f = jax.lax.dynamic_slice(order, (r * width,), (width,))
            valid = f < total
            fc = jnp.minimum(f, total - 1)
            hawk, unit = fc // u, fc % u
            draws = jax.vmap(lambda k, c: _unit_draws(k, c, tries, g), out_axes=1)(
                stage_keys[hawk, stage], unit)                                 # (tries, K, G)
            cand = jnp.clip(genes[hawk, unit][None] + draws * radius[:, unit], lb[unit], ub[unit])
            cpts = _unit_points(spec, prob, cand, jnp, units=unit)             # (tries, K, 2)
            left = jnp.broadcast_to(pts[hawk, unit], cpts.shape)
            right = jnp.broadcast_to(pts[hawk, unit + 2], cpts.shape)
            cok = (_seg_free(spec, prob, left, cpts, unit, jnp)
                   & _seg_free(spec, prob, cpts, right, unit + 1, jnp))        # (tries, K)
            pick = jnp.take_along_axis(cand, jnp.argmax(cok, axis=0)[None, :, None], axis=0)[0]
            row = jnp.where(valid & cok.any(axis=0), hawk, m)                  # m: dropped
            new, changed = out
            return new.at[row, unit].set(pick, mode="drop"), changed.at[row, unit].set(True, mode="drop")

        rounds = (flat.sum() + width - 1) // width
        return jax.lax.fori_loop(0, rounds, one_round, (genes, jnp.zeros((m, u), bool)))

    def decoded(genes):
        return decode(spec, prob, genes.reshape(m, -1), jnp)                  # (M, U + 2, 2)

    genes = x.reshape(m, u, g)
    pts = decoded(genes)
    mid = pts[:, 1:-1]
    genes, _ = redraw(genes, pts, ~segment_free(prob.index, mid, mid, xp=jnp, max_columns=1), 0)
    pts = decoded(genes)
    ok = segments_ok(spec, prob, pts, jnp)                                    # (M, U + 1)
    pad = jnp.zeros((m, 1), bool)
    for stage in (1, 2):
        need = ~(ok[:, :-1] & ok[:, 1:]) & ((cols % 2) == stage - 1)[None]
        genes, changed = redraw(genes, pts, need, stage)
        ok = ok | jnp.concatenate([changed, pad], 1) | jnp.concatenate([pad, changed], 1)
        if stage == 1:
            pts = decoded(genes)
    return genes.reshape(m, -1), ok


REPAIR_PICKS = ("nearest", "random")


def chain_repair(spec: Spec, prob: Problem, x: Any, key: Any = None, pick: str = "nearest") -> Any:
    """Hard-constraint mutation for the column encoding with a segment table (``spec.chain``):
    one left-to-right pass over the units (``lax.scan`` over columns, batched over any leading
    axes of ``x``: (..., D) -> (..., D)).

    Unit ``u`` (the row of column ``u + 1``) *failed* if the segment from the previous, already
    final vertex to it collides, or if it is a dead end (no free column path from it to the goal,
    so some later segment must collide whatever the later genes are). Only failed units are
    mutated: their row is re-drawn among the *valid* rows (free segment from the previous vertex,
    not a dead end; :func:`chain_tables`). ``pick="nearest"`` takes the valid row nearest to the
    gene's current (continuous) row value (the smallest mutation that avoids the obstacle; O(1)
    per unit: two table lookups), ``"random"`` a uniformly random valid row (O(H) per unit).
    Units that did not fail keep their genes exactly. Since the start row is valid whenever a
    column path exists, the result is always collision-free then (``n_bad == 0``). If no valid
    row exists (no column path at all) the unit is kept and the fitness penalty ranks it."""
    import jax
    import jax.numpy as jnp

    h = prob.chain_lo.shape[1]
    lead = x.shape[:-1]
    y = x
    if spec.relative:
        y = jnp.clip(x + prob.base[:, 1], 0.0, prob.size[1] - 1.0)
    r = jnp.round(y).astype(jnp.int32)
    p0 = jnp.broadcast_to(jnp.floor(prob.start[1]).astype(jnp.int32), lead)
    rows_h = jnp.arange(h, dtype=jnp.int32)
    if pick == "random":
        noise = jax.random.uniform(key, (spec.units,) + lead + (h,))
    else:
        noise = jnp.zeros((spec.units,) + lead + (0,))

    def body(p, inp):
        u, yu, ru, nz = inp
        lo = prob.chain_lo[u][p, ru].astype(jnp.int32)
        hi = prob.chain_hi[u][p, ru].astype(jnp.int32)
        ok = lo == ru
        any_valid = (lo >= 0) | (hi < h)
        if pick == "random":
            valid = prob.chain_lo[u][p] == rows_h      # (..., H)
            new = jnp.argmax(jnp.where(valid, nz, -1.0), axis=-1).astype(jnp.int32)
        else:
            take_hi = (hi < h) & ((lo < 0) | (hi.astype(yu.dtype) - yu < yu - lo))
            new = jnp.where(take_hi, hi, lo)
        new = jnp.where(ok | ~any_valid, ru, new)
        return new, new

    ys = jnp.moveaxis(y, -1, 0)
    rs = jnp.moveaxis(r, -1, 0)
    _, rows = jax.lax.scan(body, p0, (jnp.arange(spec.units), ys, rs, noise))
    rows = jnp.moveaxis(rows, 0, -1)
    gene = rows.astype(x.dtype)
    if spec.relative:
        gene = gene - prob.base[:, 1]
    return jnp.where(rows != r, gene, x)


# --------------------------------------------------------------------------- host-side results
def host_path(spec: Spec, prob_np: Problem, x: np.ndarray) -> np.ndarray:
    """Float64 polyline of genes ``x`` (start -> goal in the caller's order), duplicates dropped."""
    pts = decode(spec, prob_np, np.asarray(x, np.float64), np)
    if spec.reverse:
        pts = pts[::-1]
    keep = np.ones(len(pts), bool)
    keep[1:] = np.any(np.abs(np.diff(pts, axis=0)) > 1e-12, axis=1)
    return pts[keep]


def shortcut(index: GridIndex, path: np.ndarray) -> np.ndarray:
    """Greedy line-of-sight post-pass: from each kept vertex jump to the farthest later vertex
    visible along an exact free segment. Never longer than the input (triangle inequality)."""
    pts = np.asarray(path, np.float64)
    if len(pts) <= 2:
        return pts.copy()
    out = [0]
    i = 0
    while i < len(pts) - 1:
        later = np.arange(i + 1, len(pts))
        free = segment_free(index, np.broadcast_to(pts[i], (len(later), 2)), pts[later])
        free[0] = True
        j = int(later[np.nonzero(free)[0].max()])
        out.append(j)
        i = j
    return pts[out]


def convex_corners(occupancy: np.ndarray) -> np.ndarray:
    """Grid vertices (x, y) with exactly one blocked cell among their four (the map border counts
    as blocked): the only points where a locally shortest any-angle path can bend."""
    p = np.pad(np.asarray(occupancy, bool), 1, constant_values=True)
    n = (p[:-1, :-1].astype(int) + p[:-1, 1:] + p[1:, :-1] + p[1:, 1:])   # vertex (i, j) of padded
    ys, xs = np.nonzero(n == 1)
    return np.stack([xs, ys], -1).astype(np.float64)        # padded vertex (i, j) = grid (i, j)


def _in_triangle(pts: np.ndarray, a, c, b, tol: float = 1e-12) -> np.ndarray:
    def cross(o, u, v):
        return (u[0] - o[0]) * (v[..., 1] - o[1]) - (u[1] - o[1]) * (v[..., 0] - o[0])

    d1, d2, d3 = cross(a, c, pts), cross(c, b, pts), cross(b, a, pts)
    neg = (d1 < -tol) | (d2 < -tol) | (d3 < -tol)
    pos = (d1 > tol) | (d2 > tol) | (d3 > tol)
    return ~(neg & pos)


def refine(index: GridIndex, corners: np.ndarray, path: np.ndarray,
           max_sweeps: int = 200) -> np.ndarray:
    """Any-angle refinement of a polyline (an option beyond the paper; host, float64): repeated
    sweeps over the interior vertices ``c`` (neighbours ``a``, ``b``):

    * if ``a -> b`` is free, ``c`` is dropped (line of sight);
    * else ``c`` moves to the convex obstacle corner inside the triangle ``a c b`` that gives the
      shortest free ``a -> c' -> b`` (every point of the triangle is nearer the ends than ``c``).

    Every step keeps the path free (exact :func:`segment_free`) and never makes it longer. At a
    fixed point every vertex is a corner that the path wraps (a blocked ``a -> b`` meets the
    triangle, and the first corner a line sweeping from ``c`` to ``a b`` hits is visible from both
    ends), i.e. the path is taut: the shortest path of its homotopy class. It is the any-angle
    optimum when the input is in the optimum's class."""
    pts = [np.asarray(p, np.float64) for p in np.asarray(path, np.float64)]
    for _ in range(max_sweeps):
        changed = False
        i = 1
        while i < len(pts) - 1:
            a, c, b = pts[i - 1], pts[i], pts[i + 1]
            if bool(segment_free(index, a, b)):
                del pts[i]
                changed = True
                continue
            inside = _in_triangle(corners, a, c, b)
            cand = corners[inside]
            cand = cand[np.abs(cand - c).sum(-1) > 1e-12]
            if len(cand):
                cost = np.hypot(*(cand - a).T) + np.hypot(*(b - cand).T)
                here = math.dist(a, c) + math.dist(c, b)
                order = np.argsort(cost)
                cand, cost = cand[order], cost[order]
                keep = cost < here - 1e-9
                cand, cost = cand[keep], cost[keep]
                if len(cand):
                    free = (segment_free(index, np.broadcast_to(a, cand.shape), cand)
                            & segment_free(index, cand, np.broadcast_to(b, cand.shape)))
                    if free.any():
                        pts[i] = cand[int(np.argmax(free))]
                        changed = True
            i += 1
        if not changed:
            break
    return np.asarray(pts)
