"""Path encodings, the fitness and the hard-constraint mutation shared by the population planners
(HHO, GHHO, SSA, DE).

An individual is a real vector ``x`` of ``D`` genes inside the box ``[lb, ub]``, grouped into ``U``
*units* of ``G`` genes (``D = U * G``); unit ``u`` decodes to polyline vertex ``u + 1`` of the path
``start, p_1, ..., p_U, goal`` (grid coordinates, cell centres at ``+ 0.5``).

``column`` encoding (the default; the paper's, Table 3 "search dimension 18" on a 20 x 20 map)
    ``G = 1``: gene ``u`` is the row of the path in slice ``u``, rounded to the nearest integer row
    (as the public MATLAB codes of this family do; clipped to the map), the vertex the centre of
    that cell. The slices are the columns strictly between start and goal, or the rows when the
    start-goal axis is closer to vertical (:mod:`ghho_jax.reference.columns`: the *canonical
    frame* transposes the map then, and solves goal -> start when the start is right of the
    goal). With the start in column 0 and the goal in column ``W - 1`` it is the paper's encoding
    exactly: ``D = W - 2``. No exact planner is involved: the encoding's own exact optimum
    (``column_dp``) is only a reference.
    Every segment joins the centres of two adjacent slices, so the exact segment test is computed
    once per (slice, row, row) on the host (:func:`ghho_jax.reference.columns.segment_table`;
    with ``clearance > 0`` the exact clearance test) and looked up: a cache of the one exact
    geometry test, not a second checker. Genes live in ``[0, H' - 1]``; option beyond the paper
    ``column_relative=True``: gene ``u`` is a row *offset* in ``[-(H' - 1), H' - 1]`` from the
    straight start-goal line (HHO's pull towards the origin of the search space then pulls
    towards the line instead of row 0).
    Static shapes: the unit count is padded to two sizes per map (:func:`unit_bucket`:
    ``U_max = W' - 2`` and its half), padded units sit on the goal (zero-length free
    segments), so the problems of one map share a few compiled programs (``plan_many``). A problem
    whose start and goal are in adjacent slices has no unit (D = 0): its only path is the straight
    segment, decided on the host.

``waypoints`` encoding (an option beyond the paper, **seeded by an A* route**)
    ``G = 2``. A coarse route is the 8-connected A* path (:func:`ghho_jax.reference.astar`). ``U``
    base points are put at equal arc-length spacing along it, and unit ``u`` is a 2-D offset in
    ``[-box, box]^2`` around base point ``u`` (vertex clipped to the map, snapped to a lattice of
    1/16 cell so the float32 and float64 segment tests agree). Segments are tested with
    ``segment_free(max_columns=...)``, a window set from the largest possible segment (exact).
    ``clearance > 0`` is not supported here (InputError).

Fitness (minimised)
    ``F(x) = length(x) + penalty * n_bad(x)``, ``n_bad`` = number of colliding segments.
    ``penalty`` = 1 + the longest possible decoded path, so every feasible path beats every
    infeasible one. A planner reports success only if its best path has ``n_bad == 0`` and passes
    the host (float64) exact check.

Hard-constraint mutation (GHHO, Sec. 2.2.3, Table 1 "mutatePosition", Remark 3: "mutating
dimensions that failed to successfully avoid obstacles ... ensuring that it returns to the
feasible solution space"), column encoding: :func:`mutate_rows`. A dimension *failed* if one of
its two segments collides (a vertex on a blocked cell makes both collide). Only failed dimensions
are re-drawn, among the rows of their own slice; ``pool="both"`` (default): the rows whose two
segments are free given the neighbours' current rows (else the rows free from the left neighbour,
else the free cells of the slice); ``pool="free"``: the free cells of the slice. ``pick="random"``
(default) draws uniformly in the pool, ``"nearest"`` takes the pooled row nearest to the gene.
Even and odd dimensions are re-drawn in turn (red-black: two neighbours never move at once, so a
re-drawn dimension's segments are free as tested) and the two passes repeat until the hawk is
feasible or ``rounds`` pairs of passes are done. A hawk still infeasible after that is reported
(``feasible`` False) and the planner discards the move (the hawk keeps its previous position).
Waypoint encoding: :func:`repair_many` (random re-draws of the colliding units).

Baselines (HHO, SSA: "paths that fail to avoid obstacles are discarded", Sec. 2.2.3), column
encoding: an infeasible initial individual is re-drawn by :func:`random_walk_rows` (each slice's
row uniform among the rows with a free segment from the previous vertex, restarted when it runs
into a dead end), and a move to an infeasible position is discarded.

Host-side post-passes (options beyond the paper): :func:`shortcut` (greedy line of sight,
reported apart) and :func:`refine` (any-angle refinement of the vertices to convex obstacle
corners, option ``refine`` / the ``"ghho+"`` preset).
"""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import numpy as np

from ghho_jax.errors import InputError
from ghho_jax.geometry import (GridIndex, path_clearance, polyline_free, segment_free,
                               segments_clearance)
from ghho_jax.planners import rng
from ghho_jax.reference import columns as cols

ENCODINGS = ("column", "waypoints", "auto")
MUTATION_POOLS = ("both", "free", "both-either")
MUTATION_PICKS = ("random", "nearest")
LATTICE = 16.0   # waypoint vertices are snapped to multiples of 1/16 cell (float32 == float64)


class Unreachable(InputError):
    """No route at all from start to goal: planners report failure (success False), not bad input."""


@dataclasses.dataclass(frozen=True)
class Spec:
    """Static (hashable) description of an encoding: part of the jit cache key."""

    kind: str                 # "column" | "waypoints"
    units: int                # U (column: padded to a bucket)
    genes_per_unit: int       # G
    max_columns: int | None = None   # waypoints: window for segment_free (None = full)
    relative: bool = False    # column genes are row offsets from the start-goal line

    @property
    def dim(self) -> int:
        return self.units * self.genes_per_unit


class Problem(NamedTuple):
    """Array data of one planning problem (a pytree, passed to the jitted functions). ``SHARED``
    fields depend only on the map (and frame); the others differ between problems."""

    index: GridIndex     # waypoints: the map's index; column: a 1 x 1 stand-in (unused)
    table: Any           # column: (W' - 1, H', H') bool segment table; waypoints: (1, 1, 1)
    bits: Any            # column: (W' - 1, H', NW) uint32, row r's set {s: table[j, r, s]}
    bits_t: Any          # column: (W' - 1, H', NW) uint32, row s's set {r: table[j, r, s]}
    free_bits: Any       # column: (W', NW) uint32 free cells of each slice; waypoints: (1, 1)
    start: Any           # (2,) grid coords of the first vertex (canonical frame)
    goal: Any            # (2,) grid coords of the last vertex
    lb: Any              # (D,)
    ub: Any              # (D,)
    base: Any            # (U, 2): column: (x of the slice centre, row of the start-goal line);
                         #   waypoints: base points
    seg_col: Any         # (U + 1,) int32: table slice of each segment (column)
    seg_on: Any          # (U + 1,) bool: segment is real (False: padded, on the goal)
    unit_on: Any         # (U,) bool: unit is real (False: padding, pinned to the goal row)
    ends: Any            # (2,) int32: start row, goal row (column)
    size: Any            # (2,) (W', H') float
    penalty: Any         # () float


SHARED = ("index", "table", "bits", "bits_t", "free_bits")
PER_PROBLEM = tuple(f for f in Problem._fields if f not in SHARED)


def unit_bucket(units: int, max_units: int) -> int:
    """The padded unit count of a column problem: ``ceil(max_units / 2)`` if it holds ``units``,
    else ``max_units`` (two compiled programs per map orientation; a problem pays at most twice
    its own size)."""
    half = -(-max_units // 2)
    return half if units <= half else max_units


_DUMMY_INDEX = GridIndex.build(np.zeros((1, 1), bool))


# --------------------------------------------------------------------------- host-side building
def coarse_route(grid_map, start, goal) -> np.ndarray | None:
    """The waypoint encoding's seed route: the 8-connected A* path (grid coords), or None."""
    from ghho_jax.reference import astar

    path, _ = astar(grid_map.occupancy, tuple(start), tuple(goal))
    return None if path is None else np.asarray(path, float)


def _resample(route: np.ndarray, count: int) -> np.ndarray:
    seg = np.hypot(*np.diff(route, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    targets = s[-1] * np.arange(1, count + 1) / (count + 1)
    return np.stack([np.interp(targets, s, route[:, 0]), np.interp(targets, s, route[:, 1])], -1)


def build(grid_map, start, goal, *, encoding: str = "column", waypoints: int | None = None,
          box: float | None = None, column_relative: bool = False, clearance: float = 0.0,
          index: GridIndex | None = None, pad: bool = True):
    """Build ``(spec, problem_numpy, info)`` for a map and start/goal cells (validated ints).

    ``encoding``: "column" (default), "waypoints", or "auto" (column when a column path exists,
    else waypoints: beyond the paper, as it falls back to an A* seed). ``info["frame"]`` is the
    column frame (None for waypoints). Raises :class:`Unreachable` when the encoding has no
    feasible path (column: no column path; waypoints: no route) and ``InputError`` for bad input.
    ``pad``: pad the column units to :func:`unit_bucket` (False: exactly ``U``)."""
    if encoding not in ENCODINGS:
        raise InputError("encoding", encoding, f"must be one of {ENCODINGS}")
    occ = np.asarray(grid_map.occupancy, bool)
    h, w = occ.shape
    start = tuple(int(v) for v in start)
    goal = tuple(int(v) for v in goal)
    clearance = cols.check_clearance(clearance)
    if encoding in ("column", "auto"):
        frame = cols.column_frame(occ.shape, start, goal)
        table = cols.frame_table(occ, frame, clearance)
        if cols.reachable(table, frame):
            return _build_column(occ, frame, table, clearance, column_relative, pad)
        if encoding == "column":
            raise Unreachable("encoding", "column", cols.no_column_path_reason(frame, clearance))
    if clearance > 0:
        raise InputError("clearance", clearance, "the waypoints encoding supports clearance 0 only")
    index = GridIndex.build(occ) if index is None else index
    route = coarse_route(grid_map, start, goal)
    if route is None:
        raise Unreachable("goal", goal, "is not reachable from the start (no A* route)")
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
    none = np.zeros((1, 1, 1), np.uint32)
    prob = Problem(index=index, table=np.zeros((1, 1, 1), bool), bits=none, bits_t=none,
                   free_bits=np.zeros((1, 1), np.uint32),
                   start=np.array(start, float) + 0.5, goal=np.array(goal, float) + 0.5,
                   lb=np.full(2 * units, -r), ub=np.full(2 * units, r), base=base,
                   seg_col=np.zeros(units + 1, np.int32), seg_on=np.ones(units + 1, bool),
                   unit_on=np.ones(units, bool), ends=np.zeros(2, np.int32),
                   size=np.array([w, h], float),
                   penalty=np.array((units + 1) * max(max_seg, diag) + 1.0))
    spec = Spec("waypoints", units, 2, max_columns)
    return spec, prob, {"encoding": "waypoints", "route_length": length, "box": r, "frame": None}


def _build_column(occ, frame, table, clearance, relative, pad):
    hc, wc = frame.shape
    (sx, sy), (gx, gy) = frame.start, frame.goal
    real = frame.units
    units = unit_bucket(real, max(wc - 2, 1)) if pad and real > 0 else real
    u = np.arange(units)
    on = u < real
    xs = np.where(on, sx + 1 + u + 0.5, gx + 0.5)
    line = np.where(on, sy + (gy - sy) * (u + 1) / (gx - sx), gy)
    k = np.arange(units + 1)
    seg_on = k <= real
    lo, hi = (-(hc - 1.0), hc - 1.0) if relative else (0.0, hc - 1.0)
    diag = math.hypot(1.0, hc)
    bits, bits_t, free_bits = _column_bits(table, occ, frame, clearance)
    prob = Problem(index=_DUMMY_INDEX, table=table, bits=bits, bits_t=bits_t, free_bits=free_bits,
                   start=np.array([sx + 0.5, sy + 0.5]), goal=np.array([gx + 0.5, gy + 0.5]),
                   lb=np.full(units, lo), ub=np.full(units, hi), base=np.stack([xs, line], -1),
                   seg_col=np.where(seg_on, sx + k, 0).astype(np.int32), seg_on=seg_on,
                   unit_on=on, ends=np.array([sy, gy], np.int32), size=np.array([wc, hc], float),
                   penalty=np.array((units + 1) * diag + 1.0))
    spec = Spec("column", units, 1, None, bool(relative))
    return spec, prob, {"encoding": "column", "frame": frame, "units_real": real,
                        "transpose": frame.transpose}


_BITS: dict[Any, Any] = {}


def _column_bits(table, occ, frame, clearance):
    """The bit-word row sets of a frame's table (memoised per table)."""
    key = (id(table), frame.transpose, float(clearance))
    if key not in _BITS or _BITS[key][0] is not table:
        if len(_BITS) >= 16:
            _BITS.clear()
        free = cols.free_cells(cols.canonical(occ, frame.transpose), clearance)
        _BITS[key] = (table, pack_bits(table), pack_bits(np.swapaxes(table, 1, 2)), pack_bits(free))
    return _BITS[key][1:]


def device_dtypes(prob: Problem) -> Problem:
    """``prob`` as host (NumPy) arrays of the dtypes the jitted planners take (float32 geometry,
    bool tables, int32 indices): what batched calls stack and shard, with no JAX array made per
    problem."""
    f32 = np.float32
    index = prob.index._replace(size=np.asarray(prob.index.size, f32))
    return Problem(index, np.asarray(prob.table, bool), np.asarray(prob.bits, np.uint32),
                   np.asarray(prob.bits_t, np.uint32), np.asarray(prob.free_bits, np.uint32),
                   *(np.asarray(getattr(prob, f), f32) for f in ("start", "goal", "lb", "ub", "base")),
                   np.asarray(prob.seg_col, np.int32), np.asarray(prob.seg_on, bool),
                   np.asarray(prob.unit_on, bool), np.asarray(prob.ends, np.int32),
                   np.asarray(prob.size, f32), np.asarray(prob.penalty, f32))


def to_jax(prob: Problem) -> Problem:
    """:func:`device_dtypes` as JAX arrays."""
    import jax

    return jax.tree.map(jax.numpy.asarray, device_dtypes(prob))


# --------------------------------------------------------------------------- column: rows
def _xp(xp):
    if xp is None:
        import jax.numpy as xp
    return xp


def gene_rows(spec: Spec, prob: Problem, x: Any, xp: Any = None) -> Any:
    """Column genes (..., U) -> integer canonical rows (..., U) (rounded, clipped to the map;
    padded units on the goal row)."""
    xp = _xp(xp)
    y = x + prob.base[:, 1] if spec.relative else x
    h = prob.table.shape[1]
    r = xp.clip(xp.round(y), 0, h - 1).astype(xp.int32)
    return xp.where(prob.unit_on, r, prob.ends[1])


def rows_genes(spec: Spec, prob: Problem, rows: Any) -> Any:
    """Integer rows -> the genes that decode to them (inverse of :func:`gene_rows`)."""
    g = rows.astype(prob.lb.dtype)
    return g - prob.base[:, 1] if spec.relative else g


def _full_rows(prob: Problem, rows: Any, xp: Any) -> Any:
    lead = rows.shape[:-1]
    s = xp.broadcast_to(prob.ends[0], lead + (1,)).astype(rows.dtype)
    g = xp.broadcast_to(prob.ends[1], lead + (1,)).astype(rows.dtype)
    return xp.concatenate([s, rows, g], axis=-1)


def rows_ok(prob: Problem, rows: Any, xp: Any = None) -> Any:
    """(..., U) rows -> (..., U + 1) segment-free flags (table lookups; padded segments free)."""
    xp = _xp(xp)
    if xp is np:
        full = _full_rows(prob, rows, xp)
        return prob.table[prob.seg_col, full[..., :-1], full[..., 1:]] | ~prob.seg_on
    from ghho_jax.fence import fenced

    # fenced: ``rows`` usually come from a long elementwise chain (a hawk update, rounding);
    # fused into the gather, that chain was recomputed for every segment looked up (GHHO's 30
    # runs on paper-40 took 15 % longer)
    return fenced(_rows_ok_jnp)(rows, prob)


def _rows_ok_jnp(rows: Any, prob: Problem) -> Any:
    import jax.numpy as jnp

    full = _full_rows(prob, rows, jnp)
    _, h, _ = prob.table.shape
    flat = (prob.seg_col * h + full[..., :-1]) * h + full[..., 1:]
    return _gather(prob.table, flat) | ~prob.seg_on


def rows_length(prob: Problem, rows: Any, xp: Any = None) -> Any:
    """Length (cells) of the column path of ``rows``: every real segment spans one slice."""
    xp = _xp(xp)
    d = xp.diff(_full_rows(prob, rows, xp), axis=-1).astype(prob.penalty.dtype)
    return xp.where(prob.seg_on, xp.sqrt(1.0 + d * d), 0.0).sum(-1)


def rows_fitness(prob: Problem, rows: Any, xp: Any = None) -> tuple[Any, Any]:
    """``(F, n_bad)`` of column rows (..., U)."""
    xp = _xp(xp)
    nbad = (~rows_ok(prob, rows, xp)).sum(-1)
    return rows_length(prob, rows, xp) + prob.penalty * nbad, nbad


# --------------------------------------------------------------------------- decoding + fitness
def _unit_points(spec: Spec, prob: Problem, genes: Any, xp: Any, units: Any = None) -> Any:
    """Waypoint genes (..., U, 2) -> vertices (..., U, 2); with ``units`` (K,) unit indices,
    genes (..., K, 2) of those units."""
    base = prob.base if units is None else prob.base[units]
    pts = xp.round((base + genes) * LATTICE) / LATTICE
    return xp.clip(pts, 0.0, prob.size)


def decode(spec: Spec, prob: Problem, x: Any, xp: Any = None) -> Any:
    """Genes (..., D) -> polyline (..., U + 2, 2) from start to goal (canonical grid coords)."""
    xp = _xp(xp)
    x = xp.asarray(x)
    if spec.kind == "column":
        rows = gene_rows(spec, prob, x, xp)
        mid = xp.stack([xp.broadcast_to(prob.base[:, 0], rows.shape).astype(prob.base.dtype),
                        rows.astype(prob.base.dtype) + 0.5], -1)
    else:
        genes = x.reshape(x.shape[:-1] + (spec.units, spec.genes_per_unit))
        mid = _unit_points(spec, prob, genes, xp)
    lead = mid.shape[:-2]
    s = xp.broadcast_to(prob.start, lead + (1, 2)).astype(mid.dtype)
    g = xp.broadcast_to(prob.goal, lead + (1, 2)).astype(mid.dtype)
    return xp.concatenate([s, mid, g], axis=-2)


def _seg_free(spec: Spec, prob: Problem, a: Any, b: Any, xp: Any) -> Any:
    """Waypoint segments a -> b (..., 2): exact windowed test."""
    return segment_free(prob.index, a, b, xp=xp, max_columns=spec.max_columns)


def segments_ok(spec: Spec, prob: Problem, pts: Any, xp: Any = None) -> Any:
    """Waypoints: (..., U + 2, 2) polyline -> (..., U + 1) segment-free flags."""
    xp = _xp(xp)
    return _seg_free(spec, prob, pts[..., :-1, :], pts[..., 1:, :], xp)


def _length(pts: Any, xp: Any) -> Any:
    d = pts[..., 1:, :] - pts[..., :-1, :]
    return xp.sqrt((d ** 2).sum(-1)).sum(-1)


def fitness(spec: Spec, prob: Problem, x: Any, xp: Any = None) -> tuple[Any, Any]:
    """``(F, n_bad)`` of genes (..., D): length + penalty * colliding segments (module docstring)."""
    xp = _xp(xp)
    if spec.kind == "column":
        return rows_fitness(prob, gene_rows(spec, prob, xp.asarray(x), xp), xp)
    pts = decode(spec, prob, x, xp)
    nbad = (~segments_ok(spec, prob, pts, xp)).sum(-1)
    return _length(pts, xp) + prob.penalty * nbad, nbad


def fitness_with_flags(spec: Spec, prob: Problem, x: Any, ok: Any) -> Any:
    """:func:`fitness`'s F of waypoint genes (..., D) whose segment flags ``ok`` are known."""
    import jax.numpy as jnp

    return _length(decode(spec, prob, x, jnp), jnp) + prob.penalty * (~ok).sum(-1)


def clip(prob: Problem, x: Any) -> Any:
    import jax.numpy as jnp

    return jnp.clip(x, prob.lb, prob.ub)


# --------------------------------------------------------------------------- column: mutation
def pack_bits(b: np.ndarray) -> np.ndarray:
    """Bool (..., H) -> uint32 words (..., ceil(H / 32)): bit ``k`` of word ``w`` = ``b[32 w + k]``
    (the row sets the mutation draws from; one word holds 32 rows)."""
    b = np.asarray(b, bool)
    h = b.shape[-1]
    nw = max(1, -(-h // 32))
    pad = np.zeros(b.shape[:-1] + (nw * 32 - h,), bool)
    bits = np.concatenate([b, pad], -1).reshape(b.shape[:-1] + (nw, 32)).astype(np.uint64)
    return (bits << np.arange(32, dtype=np.uint64)).sum(-1).astype(np.uint32)


def _select_bit(v: Any, k: Any) -> Any:
    """Position of the ``k``-th (0-based) set bit of uint32 ``v`` (binary search on popcounts)."""
    import jax
    import jax.numpy as jnp

    pos = jnp.zeros(v.shape, jnp.int32)
    for width in (16, 8, 4, 2, 1):
        low = jax.lax.population_count(v & jnp.uint32((1 << width) - 1)).astype(jnp.int32)
        go = k >= low
        k = jnp.where(go, k - low, k)
        v = jnp.where(go, v >> width, v)
        pos = pos + jnp.where(go, width, 0)
    return pos


def _word(words: Any, w: Any) -> Any:
    """``words[..., w]`` for a traced word index ``w`` (...,): a select over the few words."""
    import jax.numpy as jnp

    out = words[..., 0]
    for i in range(1, words.shape[-1]):
        out = jnp.where(w == i, words[..., i], out)
    return out


def bit_test(words: Any, row: Any) -> Any:
    """Is ``row`` (...,) in the row set ``words`` (..., NW)?"""
    import jax.numpy as jnp

    v = _word(words, row // 32)
    return ((v >> (row % 32).astype(jnp.uint32)) & jnp.uint32(1)) == 1


def pick_random(words: Any, s: Any) -> tuple[Any, Any]:
    """A row drawn uniformly from each row set ``words`` (..., NW) uint32 (``s``: a
    :mod:`ghho_jax.planners.rng` stream). Returns (row int32, set non-empty)."""
    return pick_at(words, rng.uniform(s, words.shape[:-1]))


def pick_at(words: Any, u: Any) -> tuple[Any, Any]:
    """:func:`pick_random` with its uniform numbers ``u`` (...,) in [0, 1) given: the row of rank
    ``floor(u * count)`` in each set."""
    import jax
    import jax.numpy as jnp

    counts = jax.lax.population_count(words).astype(jnp.int32)          # (..., NW)
    total = counts.sum(-1)
    k = jnp.floor(u * total).astype(jnp.int32)
    k = jnp.minimum(k, jnp.maximum(total - 1, 0))
    w = jnp.zeros(k.shape, jnp.int32)
    v = words[..., 0]
    before = jnp.zeros(k.shape, jnp.int32)
    acc = counts[..., 0]
    for i in range(1, words.shape[-1]):                    # first word whose running count > k
        go = k >= acc
        w = jnp.where(go, i, w)
        v = jnp.where(go, words[..., i], v)
        before = jnp.where(go, acc, before)
        acc = acc + counts[..., i]
    return (32 * w + _select_bit(v, k - before)).astype(jnp.int32), total > 0


def pick_nearest(words: Any, target: Any) -> tuple[Any, Any]:
    """The row of each set ``words`` (..., NW) nearest to ``target`` (..., float; ties: the lower
    row). Returns (row int32, set non-empty)."""
    import jax
    import jax.numpy as jnp

    nw = words.shape[-1]
    t = jnp.clip(jnp.floor(target), -1, 32 * nw).astype(jnp.int32)      # rows <= t | rows > t
    best_lo = jnp.full(t.shape, -1, jnp.int32)                          # highest set row <= t
    best_hi = jnp.full(t.shape, 32 * nw, jnp.int32)                     # lowest set row > t
    for w in range(nw):
        v = words[..., w]
        n_lo = jnp.clip(t - 32 * w + 1, 0, 32)                          # bits 0 .. n_lo-1 are <= t
        mask_lo = jnp.where(n_lo >= 32, jnp.uint32(0xFFFFFFFF),
                            (jnp.uint32(1) << n_lo.astype(jnp.uint32)) - jnp.uint32(1))
        lo = v & mask_lo
        hi = v & ~mask_lo
        has_lo = lo != 0
        best_lo = jnp.where(has_lo, 32 * w + 31 - jax.lax.clz(lo).astype(jnp.int32), best_lo)
        low_bit = hi & (~hi + jnp.uint32(1))
        first_hi = 32 * w + 31 - jax.lax.clz(low_bit).astype(jnp.int32)
        best_hi = jnp.where((hi != 0) & (best_hi == 32 * nw), first_hi, best_hi)
    d_lo = jnp.where(best_lo >= 0, target - best_lo, jnp.inf)
    d_hi = jnp.where(best_hi < 32 * nw, best_hi - target, jnp.inf)
    row = jnp.where(d_hi < d_lo, best_hi, best_lo)
    return row.astype(jnp.int32), jnp.isfinite(jnp.minimum(d_lo, d_hi))


def bit_rows(words: Any, h: int) -> Any:
    """Unpack row sets (..., NW) -> bool (..., H) (tests and diagnostics)."""
    import jax.numpy as jnp

    k = jnp.arange(h)
    return ((words[..., k // 32] >> (k % 32).astype(jnp.uint32)) & jnp.uint32(1)) == 1


def _flat_get(flat: Any, table: Any) -> Any:
    return table.reshape(-1).at[flat].get(mode="promise_in_bounds")


def _gather(table: Any, flat: Any) -> Any:
    """``table.reshape(-1)[flat]`` (indices in bounds by construction)."""
    return _flat_get(flat, table)


def _gather_words(table: Any, col: Any, row: Any) -> Any:
    """``table[col, row]`` (..., NW): one gather of NW-word rows of the (C * H, NW) table (one
    index per element; a flat gather with an index per word spent as long on the indices)."""
    c, h, nw = table.shape
    return table.reshape(c * h, nw).at[col * h + row].get(mode="promise_in_bounds")


def _interleave(even: Any, odd: Any) -> Any:
    """(..., K) and (..., K) -> (..., 2K): even[..., 0], odd[..., 0], even[..., 1], ..."""
    import jax.numpy as jnp

    return jnp.stack([even, odd], -1).reshape(even.shape[:-1] + (2 * even.shape[-1],))


def _nonempty(words: Any) -> Any:
    """Is the row set ``words`` (..., NW) non-empty? (..., 1): an OR over the few words, which
    XLA fuses with its neighbours (a reduction over the word axis ran as kernels of its own)."""
    acc = words[..., 0]
    for i in range(1, words.shape[-1]):
        acc = acc | words[..., i]
    return (acc != 0)[..., None]


def _pick_tested(cand: Any, u: Any, a: Any, b: Any, *, nearest: bool = False) -> tuple:
    """A row of each set ``cand`` (:func:`pick_at` with ``u``, or :func:`pick_nearest` to ``u``),
    whether the set is non-empty, and whether the row is in ``a`` and in ``b``: a pass's picks
    and the re-drawn dimension's two segment flags from one computation."""
    new, has = pick_nearest(cand, u) if nearest else pick_at(cand, u)
    return new, has, bit_test(a, new), bit_test(b, new)


def mutate_rows(prob: Problem, rows: Any, s: Any, *, pool: str = "both", pick: str = "random",
                rounds: int = 4, target: Any = None) -> tuple[Any, Any]:
    """Hard-constraint mutation of column rows (M, U) (module docstring): re-draw the failed
    dimensions only, even then odd, for ``rounds`` pairs of passes. ``target``
    (M, U) float: the genes' rows before rounding (``pick="nearest"``).

    Row sets are bit words (``Problem.bits``): a pass reads two words per dimension of its
    parity, picks a row, and reads the re-drawn dimension's new segment flags from the same words
    (both neighbours are fixed during the pass), so the segment table is read once per call. The
    loop keeps the even and the odd units (and the even and the odd segments) in arrays of their
    own, so a pass reads its neighbours by a one-column shift instead of re-interleaving.
    Returns (rows, ok (M, U + 1) segment flags of the result)."""
    import jax
    import jax.numpy as jnp

    from ghho_jax.fence import fenced

    m, u = rows.shape
    k = (u + 1) // 2
    u2 = 2 * k
    pad = u2 - u
    goal, start = prob.ends[1], prob.ends[0]
    on = jnp.concatenate([prob.unit_on, jnp.zeros(pad, bool)]).reshape(-1, 2)
    seg_col = jnp.concatenate([prob.seg_col, jnp.zeros(pad, jnp.int32)])       # (U2 + 1,)
    cols_l = seg_col[:-1].reshape(-1, 2)           # slice of unit u's left segment
    cols_r = seg_col[1:].reshape(-1, 2)
    nfree = prob.free_bits.shape[0]
    free = prob.free_bits[jnp.minimum(seg_col[:-1] + 1, nfree - 1)]
    free = free.reshape(-1, 2, free.shape[-1])
    if target is None:
        target = rows.astype(jnp.float32)
    ok = rows_ok(prob, rows, jnp)
    if pad:
        rows = jnp.concatenate([rows, jnp.full((m, 1), goal, rows.dtype)], 1)
        target = jnp.concatenate([target, jnp.zeros((m, 1), target.dtype)], 1)
        ok = jnp.concatenate([ok, jnp.ones((m, 1), bool)], 1)
    ev, od = rows[:, 0::2], rows[:, 1::2]
    ok_e, ok_o = ok[:, 0::2], ok[:, 1::2]          # (M, K + 1) even segments, (M, K) odd ones
    tg = (target[:, 0::2], target[:, 1::2])
    s_col = jnp.full((m, 1), start, rows.dtype)
    g_col = jnp.full((m, 1), goal, rows.dtype)

    # every pass's uniform numbers at once (pass j: the stream fold(s, j)); one op, not one per pass
    draws = (jax.vmap(lambda j: rng.uniform(rng.fold(s, j), (m, k)))(jnp.arange(2 * rounds))
             if pick == "random" else jnp.zeros((2 * rounds, 1, 1)))

    pick_fn = functools.partial(_pick_tested, nearest=pick != "random")

    def redraw(p, cur, left, right, okl, okr, u):
        """One pass over the units of parity ``p`` (rows ``cur``, neighbours fixed)."""
        fail = ~(okl & okr) & on[:, p]
        a = _gather_words(prob.bits, cols_l[:, p], left)
        b = _gather_words(prob.bits_t, cols_r[:, p], right)
        if pool == "free":
            cand = jnp.broadcast_to(free[None, :, p], a.shape)
        else:
            both = a & b
            side = a if pool == "both" else a | b
            cand = jnp.where(_nonempty(both), both, side)
            cand = jnp.where(_nonempty(cand), cand, free[None, :, p])
        # fenced: the picked rows feed several consumers; fused, XLA's CPU backend recomputes the
        # pick in each of them (a pass took 5x longer). The candidate sets stay outside: fused
        # into the pick they are recomputed there (30 % slower)
        new, has, in_a, in_b = fenced(pick_fn)(cand, u if pick == "random" else tg[p], a, b)
        change = fail & has
        return (jnp.where(change, new, cur), jnp.where(change, in_a, okl),
                jnp.where(change, in_b, okr))

    def body(i, c):
        ev, od, ok_e, ok_o = c
        left = jnp.concatenate([s_col, od[:, :-1]], 1)
        ev, nl, nr = redraw(0, ev, left, od, ok_e[:, :-1], ok_o, draws[2 * i])
        ok_e = jnp.concatenate([nl, ok_e[:, -1:]], 1)
        ok_o = nr
        right = jnp.concatenate([ev[:, 1:], g_col], 1)
        od, nl, nr = redraw(1, od, ev, right, ok_o, ok_e[:, 1:], draws[2 * i + 1])
        ok_o = nl
        ok_e = jnp.concatenate([ok_e[:, :1], nr], 1)
        return ev, od, ok_e, ok_o

    # a fixed number of rounds, not a loop until feasible: once every hawk is feasible a pass
    # changes nothing, and under vmap a data-dependent loop would select every carry each round
    ev, od, ok_e, ok_o = jax.lax.fori_loop(0, rounds, body, (ev, od, ok_e, ok_o))
    rows = _interleave(ev, od)
    ok = jnp.concatenate([_interleave(ok_e[:, :-1], ok_o), ok_e[:, -1:]], 1)
    return rows[:, :u], ok[:, :u + 1]


def random_walk_rows(prob: Problem, s: Any, n: int, tries: int = 8) -> tuple[Any, Any]:
    """``n`` random column paths (n, U) for the baselines' re-draw of infeasible individuals: row
    ``u`` uniform among the rows with a free segment from vertex ``u`` (the last real one also
    free to the goal); ``tries`` walks per path, the first that reaches the goal is kept (no
    look-ahead, no exact planner). Returns (rows, found (n,))."""
    import jax
    import jax.numpy as jnp

    u = prob.unit_on.shape[0]
    last = prob.unit_on & ~jnp.concatenate([prob.unit_on[1:], jnp.zeros(1, bool)])
    to_goal = prob.bits_t[prob.seg_col[1:], prob.ends[1]]               # (U, NW): s -> goal
    walks = n * tries

    def body(c, inp):
        prev, alive = c
        j, on, is_last, goal_ok, k = inp
        cand = prob.bits[j, prev]                                        # (walks, NW)
        cand = jnp.where(is_last, cand & goal_ok[None], cand)
        row, has = pick_random(cand, rng.fold(s, k))
        row = jnp.where(on, row, prob.ends[1])
        alive = alive & (has | ~on)
        return (row, alive), row

    init = (jnp.full((walks,), prob.ends[0], jnp.int32), jnp.ones((walks,), bool))
    (_, alive), rows = jax.lax.scan(body, init, (prob.seg_col[:-1], prob.unit_on, last,
                                                 to_goal, jnp.arange(u)))
    rows = rows.T.reshape(n, tries, u)
    alive = alive.reshape(n, tries)
    first = jnp.argmax(alive, axis=1)
    return rows[jnp.arange(n), first], alive.any(axis=1)


# --------------------------------------------------------------------------- waypoints: repair
def _unit_draws(s: Any, hawk: Any, unit: Any, tries: int, genes_per_unit: int) -> Any:
    """The ``(tries, G)`` uniform draws in [-1, 1) of one unit of one hawk at one stage (stream
    ``s``): their own stream, so a unit's draws do not depend on which units are drawn."""
    return rng.uniform(rng.fold(rng.fold(s, hawk), unit), (tries, genes_per_unit),
                       minval=-1.0, maxval=1.0)


def repair(spec: Spec, prob: Problem, x: Any, s: Any, tries: int) -> Any:
    """Waypoint encoding's mutation of one individual ``x`` (D,): :func:`repair_many` of that row."""
    return repair_many(spec, prob, x[None], s, tries)[0][0]


def repair_many(spec: Spec, prob: Problem, x: Any, s: Any, tries: int, slots: int = 0) -> tuple[Any, Any]:
    """Waypoint encoding: re-draw the colliding units of every row of ``x`` (M, D) (stream
    ``s``); returns the genes and the segment-free flags (M, U + 1) of the result.

    Three stages: (1) units whose own vertex lies on a blocked cell, then red-black over units
    with a colliding segment, (2) even and (3) odd units. A unit that needs a re-draw tries
    ``tries`` of them (draw ``i`` uniform within ``i / tries`` of the box width around its current
    value, from the unit's own key ``fold_in(stage key, unit)``) and takes the first whose two
    segments are free; if none is, it keeps its value. Only those units are drawn and tested:
    their indices are gathered (``jnp.nonzero``) and handled ``slots`` at a time (0: all M * U in
    one round); a ``fori_loop`` runs as many rounds as the stage needs, and every round reads the
    stage's starting genes, so the round width never changes the result."""
    import jax
    import jax.numpy as jnp

    m = x.shape[0]
    u, g = spec.units, spec.genes_per_unit
    total = m * u
    width = total if slots <= 0 else min(int(slots), total)
    padded = width * ((total + width - 1) // width)
    lb = prob.lb.reshape(u, g)
    ub = prob.ub.reshape(u, g)
    cols_u = jnp.arange(u)
    stage_s = [rng.fold(s, i) for i in range(3)]
    radius = (jnp.arange(1, tries + 1, dtype=jnp.float32) / tries)[:, None, None] * (ub - lb)

    def redraw(genes, pts, need, stage):
        flat = need.reshape(-1)
        order = jnp.nonzero(flat, size=padded, fill_value=total)[0]

        def one_round(r, out):
            f = jax.lax.dynamic_slice(order, (r * width,), (width,))
            valid = f < total
            fc = jnp.minimum(f, total - 1)
            hawk, unit = fc // u, fc % u
            draws = jax.vmap(lambda h_, c: _unit_draws(stage_s[stage], h_, c, tries, g),
                             out_axes=1)(hawk, unit)                           # (tries, K, G)
            cand = jnp.clip(genes[hawk, unit][None] + draws * radius[:, unit], lb[unit], ub[unit])
            cpts = _unit_points(spec, prob, cand, jnp, units=unit)             # (tries, K, 2)
            left = jnp.broadcast_to(pts[hawk, unit], cpts.shape)
            right = jnp.broadcast_to(pts[hawk, unit + 2], cpts.shape)
            cok = (_seg_free(spec, prob, left, cpts, jnp) & _seg_free(spec, prob, cpts, right, jnp))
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
        need = ~(ok[:, :-1] & ok[:, 1:]) & ((cols_u % 2) == stage - 1)[None]
        genes, changed = redraw(genes, pts, need, stage)
        ok = ok | jnp.concatenate([changed, pad], 1) | jnp.concatenate([pad, changed], 1)
        if stage == 1:
            pts = decoded(genes)
    return genes.reshape(m, -1), ok


# --------------------------------------------------------------------------- host-side results
def host_path(spec: Spec, prob_np: Problem, x: np.ndarray, frame=None) -> np.ndarray:
    """Float64 polyline of genes ``x`` (start -> goal in the caller's order and coordinates),
    duplicates dropped."""
    pts = decode(spec, prob_np, np.asarray(x, np.float64), np)
    keep = np.ones(len(pts), bool)
    keep[1:] = np.any(np.abs(np.diff(pts, axis=0)) > 1e-12, axis=1)
    pts = pts[keep]
    return frame.to_original(pts) if frame is not None else pts


def path_ok(occupancy: np.ndarray, index: GridIndex, path: np.ndarray, clearance: float = 0.0) -> bool:
    """The host check of a returned path: the exact segment rule (clearance 0) or exact
    clearance >= ``clearance`` (:func:`ghho_jax.geometry.path_clearance`)."""
    path = np.asarray(path, np.float64)
    if clearance > 0:
        return bool(path_clearance(occupancy, path, limit=clearance) >= clearance)
    if len(path) < 2:
        return bool(polyline_free(index, np.concatenate([path, path])))
    return bool(polyline_free(index, path))


def _visible(occupancy, index, a, b, clearance):
    """Exact: segments a[i] -> b[i] free (clearance 0) or with clearance >= ``clearance``."""
    if clearance <= 0:
        return segment_free(index, a, b)
    return segments_clearance(occupancy, a, b, limit=clearance) >= clearance


def shortcut(index: GridIndex, path: np.ndarray, occupancy: np.ndarray | None = None,
             clearance: float = 0.0) -> np.ndarray:
    """Greedy line-of-sight post-pass: from each kept vertex jump to the farthest later vertex
    visible along an exact free segment (with ``clearance > 0``: exact clearance >= it; needs
    ``occupancy``). Never longer than the input (triangle inequality)."""
    pts = np.asarray(path, np.float64)
    if len(pts) <= 2:
        return pts.copy()
    out = [0]
    i = 0
    while i < len(pts) - 1:
        later = np.arange(i + 1, len(pts))
        free = _visible(occupancy, index, np.broadcast_to(pts[i], (len(later), 2)), pts[later],
                        clearance)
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
