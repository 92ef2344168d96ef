"""Exact any-angle shortest paths on occupancy grids, host side (NumPy + SciPy).

``anyangle(occupancy, start, goal, radius=0.0)`` returns the *exact* shortest collision-free
polyline from the start cell centre to the goal cell centre, in grid coordinates (cell (x, y) is
the square ``[x, x+1] x [y, y+1]``), and its length in cells.

Radius 0: visibility graph over convex corners
----------------------------------------------
"Collision free" is the segment rule of :func:`ghho_jax.geometry.segment_free`: a segment may touch
blocked cells and run along an edge blocked on one side, but may not enter a blocked interior, pass
through a *pinch* vertex (two diagonally touching blocked cells) or run along an edge blocked on
both sides; the outside of the map is blocked. So the free set is the union of the closed free
squares minus the pinch vertices. It is a closed polygonal domain (minus finitely many boundary
points), so a shortest path is a polyline that bends only at reflex vertices of the free set, i.e.
at **convex corners** of the blocked set: grid vertices with exactly one of their four cells
blocked (the padded border ring included, so map-border vertices never qualify). Other vertices are
never needed: at a vertex with 2 adjacent blocked cells the free angle is 180 degrees, with 3 it is
90 degrees, and a pinch vertex splits into two 90-degree wedges and cannot be crossed at all.

Nodes are the start, the goal and the convex corners. Edges are the pairs that ``segment_free``
accepts, tested all at once in chunked NumPy batches; a segment with ``|dx| > |dy|`` is tested in
the transposed map (the rule is symmetric in x and y) and every segment with the
``max_columns`` window of ``segment_free`` that holds its column span, so a test costs
``O(min(|dx|, |dy|))`` instead of ``O(W)``. Pruning that keeps exactness: a taut path
bending at corner ``c`` uses only segments whose line supports the blocked cell at ``c``; with the
blocked cell in quadrant ``(sx, sy)`` of ``c`` that is ``sx * sy * dx * dy <= 0`` for the segment
direction ``(dx, dy)``, so pairs failing it at either end are dropped before testing. The
shortest path is then ``scipy.sparse.csgraph.dijkstra``. The corner-corner part of the graph
depends only on the map and is cached (small LRU keyed on the occupancy bytes); a query adds only
the start and goal edges.

Radius r > 0: tangent visibility graph (exact)
----------------------------------------------
Now a path must keep Euclidean clearance ``>= r`` from the blocked set (blocked squares and the
outside of the map). The forbidden region is the union of the blocked squares grown by an open
disk of radius r; its boundary consists of straight pieces and circular arcs of radius r around
the convex corners, and a shortest path consists of segments tangent to these circles and arcs
along them. On a corner's circle only the quarter arc in the quadrant *opposite* the blocked cell
can have clearance r (elsewhere the blocked cell's own sides are closer than r), so only tangent
points in that quadrant are kept. Pinch vertices get no circle (their grown boundary is a concave
corner, never an arc). The graph:

* nodes: the tangent points of the 4 common tangents of every pair of corner circles (2 outer,
  2 inner when the centres are >= 2r apart), of the 2 tangents from the start and from the goal to
  every circle, plus start and goal; only tangent points inside their circle's quarter are made;
* segment edges: those tangents whose **exact** clearance is ``>= r - 1e-9`` (clearance > 0
  implies the radius-0 rule, so the fast ``segment_free`` batch filters first). The clearance is the
  exact segment-to-unit-square distance (same formula as ``geometry._segment_square_distance``),
  evaluated only against the blocked squares that can be within r of the segment: for a segment
  with ``|slope| <= 1`` (else axes swapped) and each column it can reach, the rows within r of its
  y-range there. Squares outside that window are provably >= r away, so this is exact, not a
  sampled test;
* arc edges: between consecutive tangent points on a circle, cost ``r * angle``, kept iff the arc's
  exact clearance is ``>= r - 1e-9``. The arc's distance to a square is a piecewise smooth function
  of the angle whose minimum lies at an arc end, at a crossing of the square's four edge lines, at
  an extremum of cos/sin (axis angles) or in the direction of a square vertex; all those candidate
  angles are evaluated exactly (against the squares within 2r of the centre), so this too is exact.

Dijkstra over this graph (undirected; a path with a cusp is still a feasible path with its true
length, so it can never beat the optimum) gives the exact optimum. Start and goal must themselves
have clearance >= r, else the result is "start/goal has clearance < radius". Returned polyline:
segment endpoints plus arcs sampled at an angular step chosen so that the chord sagitta is at most
``ARC_SAGITTA = 5e-7`` cells (inscribed: all vertices lie on the true arc), so the polyline's exact
clearance is >= r - 5e-7 and its length is below the exact ``length`` by at most
``ARC_SAGITTA / 3`` (< 1.7e-7) cells per radian of arc. The reported length is the exact graph
length (segments + ``r * angle``).

Cost and limits: both graphs test all corner pairs, ``O(n_corners^2)`` segment tests (each
``O(min(|dx|, |dy|))`` gathers), so they suit maps with up to a few thousand convex corners
(warehouse 161x63, 800 corners: ~0.5 s cold for radius 0, ~1.7 s for radius 0.3, ~20 ms / ~0.2 s
per further query on the cached graph; a random 50x50 map at 25 % obstacles, ~1040 corners: ~0.3 s
/ ~0.4 s). The radius-r graph has up to 4 tangents per corner pair and ~10x more nodes. Both are
cached per map (and radius); ``stats["graph_cached"]`` says whether a query reused one. Run
``eval/bench_reference.py`` for current times.

Turn counting: the radius-r polyline contains the densely sampled arcs, so
``metrics.count_turns`` (1 degree tolerance) counts roughly one turn per degree of arc;
``stats["arcs"]`` is the number of arcs (bends around corners).

Not used: ``extremitypathfinder`` (squeezes through diagonal contacts and crosses walls along
collinear edges) and Theta* (not optimal).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ghho_jax import metrics
from ghho_jax.errors import InputError, check_number
from ghho_jax.geometry import GridIndex, path_clearance, segment_free, segment_square_distance
from ghho_jax.maps.gridmap import GridMap
from ghho_jax.result import PlanResult, plan_results

CLEARANCE_TOL = 1e-9      # a segment/arc with exact clearance >= r - CLEARANCE_TOL is accepted
QUADRANT_TOL = 1e-12      # tangent point direction may leave the quarter by this much (rounding)
ARC_SAGITTA = 5e-7        # max distance (cells) between a returned chord and the true arc
MERGE_TOL = 1e-10         # tangent points on one circle closer than this (radians) are one node
_MIN_WEIGHT = 1e-300      # zero-length edges get this weight (csgraph sums duplicates, not min)
_SEG_BUDGET = 1_500_000   # elements per chunk of the batched segment tests


@dataclasses.dataclass
class AnyAngleSolution:
    """Full answer of :func:`solve_anyangle`: ``path``/``length`` as :func:`anyangle` returns them,
    ``reason`` why there is no path (None on success), ``stats`` graph sizes and timings."""

    path: np.ndarray | None
    length: float
    reason: str | None
    stats: dict[str, Any]


# --------------------------------------------------------------------------- helpers
def convex_corners(occupancy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Grid vertices with exactly one blocked cell among their four (the map's outside counts as
    blocked). Returns ``xy`` (n, 2) float grid coordinates and ``quad`` (n, 2) int: the signs
    ``(sx, sy)`` of the quadrant the blocked cell lies in, seen from the vertex."""
    p = np.pad(np.asarray(occupancy, bool), 1, constant_values=True)
    # vertex (i, j), i in 0..W, j in 0..H: SW cell (i-1, j-1) = p[j, i], SE = p[j, i+1], ...
    sw, se, nw, ne = p[:-1, :-1], p[:-1, 1:], p[1:, :-1], p[1:, 1:]
    mask = (sw.astype(np.int8) + se + nw + ne) == 1
    jj, ii = np.nonzero(mask)
    sx = np.where(se | ne, 1, -1)[mask]
    sy = np.where(nw | ne, 1, -1)[mask]
    xy = np.stack([ii, jj], axis=1).astype(np.float64)
    return xy, np.stack([sx, sy], axis=1).astype(np.int64)


class _SegmentTester:
    """Batched :func:`segment_free` at ``O(min(|dx|, |dy|))`` cost per segment.

    The segment rule is symmetric under swapping x and y, so a segment with ``|dx| > |dy|`` is
    tested in the transposed map with swapped coordinates; then every segment spans few columns
    and is tested with ``segment_free(..., max_columns=k)`` for a power-of-two bucket ``k`` that
    holds its column span (exact for such segments, see ``segment_free``)."""

    def __init__(self, occ: np.ndarray):
        self.index = GridIndex.build(occ)
        self.index_t = GridIndex.build(np.ascontiguousarray(occ.T))

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        a = np.asarray(a, np.float64).reshape(-1, 2)
        b = np.asarray(b, np.float64).reshape(-1, 2)
        out = np.zeros(len(a), dtype=bool)
        swap = np.abs(b[:, 0] - a[:, 0]) > np.abs(b[:, 1] - a[:, 1])
        for flag, index in ((False, self.index), (True, self.index_t)):
            sel = np.nonzero(swap == flag)[0]
            if len(sel) == 0:
                continue
            aa, bb = a[sel], b[sel]
            if flag:
                aa, bb = aa[:, ::-1], bb[:, ::-1]
            lo = np.minimum(aa[:, 0], bb[:, 0])
            hi = np.maximum(aa[:, 0], bb[:, 0])
            span = np.ceil(hi + 1e-9) - np.floor(lo)
            wp = int(index.cells_cum.shape[1])
            size, done = 2, np.zeros(len(sel), bool)
            while not done.all():
                full = size >= wp
                group = np.nonzero(~done & ((span <= size) | full))[0]
                done[group] = True
                step = max(64, _SEG_BUDGET // min(size, wp))
                for s in range(0, len(group), step):
                    g = group[s:s + step]
                    out[sel[g]] = segment_free(index, aa[g], bb[g],
                                               max_columns=None if full else size)
                size *= 2
        return out


def _pair_blocks(n: int, block_elems: int = 2_000_000):
    """Yield (i, j) index arrays of all pairs i < j, in blocks of about ``block_elems`` pairs."""
    rows = max(1, block_elems // max(n, 1))
    for i0 in range(0, n, rows):
        i1 = min(n, i0 + rows)
        ii, jj = np.meshgrid(np.arange(i0, i1), np.arange(n), indexing="ij")
        keep = jj > ii
        yield ii[keep], jj[keep]


def _graph_shortest(n_nodes: int, u: np.ndarray, v: np.ndarray, w: np.ndarray, source: int,
                    target: int) -> tuple[float, list[int] | None]:
    """Dijkstra on an undirected graph given as edge lists (duplicates keep the minimum)."""
    if len(u) == 0:
        return math.inf, None
    lo, hi = np.minimum(u, v), np.maximum(u, v)
    w = np.maximum(np.asarray(w, np.float64), _MIN_WEIGHT)
    order = np.lexsort((w, hi, lo))
    lo, hi, w = lo[order], hi[order], w[order]
    first = np.ones(len(lo), bool)
    first[1:] = (lo[1:] != lo[:-1]) | (hi[1:] != hi[:-1])
    lo, hi, w = lo[first], hi[first], w[first]
    graph = coo_matrix((w, (lo, hi)), shape=(n_nodes, n_nodes)).tocsr()
    dist, pred = dijkstra(graph, directed=False, indices=source, return_predecessors=True)
    if not np.isfinite(dist[target]):
        return math.inf, None
    chain = [target]
    while chain[-1] != source:
        chain.append(int(pred[chain[-1]]))
    chain.reverse()
    return float(dist[target]), chain


def _validate(occupancy: Any, start: Any, goal: Any, radius: Any):
    gm = GridMap(occupancy)
    s = gm.check_cell("start", start)
    g = gm.check_cell("goal", goal)
    r = float(check_number("radius", radius, nonnegative=True))
    return gm.occupancy, s, g, r


# --------------------------------------------------------------------------- radius 0
@functools.lru_cache(maxsize=8)
def _corner_graph_cached(key: bytes, shape: tuple[int, int]):
    occ = np.frombuffer(key, dtype=bool).reshape(shape)
    return _corner_graph(occ)


def clear_caches() -> None:
    """Empty the per-map visibility and tangent graph caches (the next query builds its graph
    again)."""
    _corner_graph_cached.cache_clear()
    _tangent_graph_cached.cache_clear()


def _corner_graph(occ: np.ndarray):
    """Convex corners and the visible, tangent-pruned corner-corner pairs (the query-free part)."""
    t0 = time.perf_counter()
    xy, quad = convex_corners(occ)
    tester = _SegmentTester(occ)
    prod = quad[:, 0] * quad[:, 1]
    eu, ev, tested = [], [], 0
    for i, j in _pair_blocks(len(xy)):
        d = xy[j] - xy[i]
        dxdy = d[:, 0] * d[:, 1]
        keep = (dxdy == 0) | ((prod[i] == prod[j]) & (prod[i] * dxdy < 0))
        i, j = i[keep], j[keep]
        tested += len(i)
        ok = tester(xy[i], xy[j])
        eu.append(i[ok])
        ev.append(j[ok])
    eu = np.concatenate(eu) if eu else np.zeros(0, np.int64)
    ev = np.concatenate(ev) if ev else np.zeros(0, np.int64)
    ew = np.hypot(*(xy[ev] - xy[eu]).T) if len(eu) else np.zeros(0)
    stats = {"corners": len(xy), "pairs_tested": tested, "corner_edges": len(eu),
             "graph_build_s": time.perf_counter() - t0}
    return xy, quad, tester, eu, ev, ew, stats


def _solve_radius0(occ: np.ndarray, s: tuple[int, int], g: tuple[int, int]) -> AnyAngleSolution:
    before = _corner_graph_cached.cache_info().hits
    xy, quad, tester, eu, ev, ew, gstats = _corner_graph_cached(occ.tobytes(), occ.shape)
    cached = _corner_graph_cached.cache_info().hits > before
    n = len(xy)
    ps, pg = np.array(s, float) + 0.5, np.array(g, float) + 0.5
    prod = quad[:, 0] * quad[:, 1]
    us, vs, ws = [eu], [ev], [ew]
    for node, p in ((n, ps), (n + 1, pg)):
        d = xy - p
        cand = np.nonzero(prod * d[:, 0] * d[:, 1] <= 0)[0]
        ok = tester(np.broadcast_to(p, (len(cand), 2)), xy[cand])
        cand = cand[ok]
        us.append(np.full(len(cand), node))
        vs.append(cand)
        ws.append(np.hypot(*(xy[cand] - p).T))
    if bool(tester(ps, pg)[0]):
        us.append(np.array([n]))
        vs.append(np.array([n + 1]))
        ws.append(np.array([float(np.hypot(*(pg - ps)))]))
    u, v, w = np.concatenate(us), np.concatenate(vs), np.concatenate(ws)
    stats = dict(gstats, nodes=n + 2, edges=len(u), graph_cached=cached)
    length, chain = _graph_shortest(n + 2, u, v, w, n, n + 1)
    if chain is None:
        return AnyAngleSolution(None, math.inf, "unreachable", stats)
    pts = np.vstack([xy, ps, pg])[chain]
    length = metrics.path_length(pts)
    return AnyAngleSolution(pts, length, None, stats)


# --------------------------------------------------------------------------- exact clearance
def _pair_segment_square_distance(a: np.ndarray, b: np.ndarray, lo: np.ndarray) -> np.ndarray:
    """Exact distance between segment ``a[k]-b[k]`` and the unit square with lower-left ``lo[k]``,
    elementwise (all (P, 2)): :func:`ghho_jax.geometry.segment_square_distance`."""
    return segment_square_distance(a, b, lo)


def _segment_near_distance(padded: np.ndarray, m: int, a: np.ndarray, b: np.ndarray,
                           r: float) -> np.ndarray:
    """Exact distance from each segment ``a-b`` (grid coordinates, (S, 2), inside the map) to the
    blocked squares that can be within ``r`` of it; ``inf`` where there is none. So the result is
    the segment's exact clearance whenever that is < r, and >= r otherwise.

    ``padded`` is the occupancy padded by ``m > r + 1`` blocked cells (the outside is blocked)."""
    out = np.full(len(a), np.inf)
    if len(a) == 0:
        return out
    a = np.asarray(a, np.float64) + m
    b = np.asarray(b, np.float64) + m
    d = b - a
    steep = np.abs(d[:, 1]) > np.abs(d[:, 0])
    nr_est = int(math.floor(3 + 4 * r)) + 1
    for flag, grid in ((False, padded), (True, padded.T)):
        sel = np.nonzero(steep == flag)[0]
        if len(sel) == 0:
            continue
        A, B = a[sel], b[sel]
        if flag:
            A, B = A[:, ::-1], B[:, ::-1]
        swap = B[:, 0] < A[:, 0]
        A, B = np.where(swap[:, None], B, A), np.where(swap[:, None], A, B)
        dx = B[:, 0] - A[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            slope = np.where(dx > 0, (B[:, 1] - A[:, 1]) / dx, 0.0)
        k0 = np.floor(A[:, 0] - r).astype(np.int64)
        ncol = np.floor(B[:, 0] + r).astype(np.int64) - k0 + 1
        order = np.argsort(ncol, kind="stable")
        ncol_sorted = ncol[order]
        sub = np.full(len(sel), np.inf)
        p = 0
        while p < len(order):
            # largest q with (q - p) * ncol_sorted[q - 1] * nr_est <= budget
            q = p + 1
            hi_q = len(order)
            while q < hi_q:
                mid = (q + hi_q + 1) // 2
                if (mid - p) * ncol_sorted[mid - 1] * nr_est <= _SEG_BUDGET:
                    q = mid
                else:
                    hi_q = mid - 1
            idx = order[p:q]
            p = q
            T = int(ncol_sorted[q - 1])
            t = np.arange(T)
            k = k0[idx, None] + t                                         # (s, T)
            vcol = t[None, :] < ncol[idx, None]
            xmin, xmax = A[idx, 0:1], B[idx, 0:1]
            xl = np.maximum(xmin, k - r)
            xr = np.minimum(xmax, k + 1.0 + r)
            sl = slope[idx, None]
            yl = A[idx, 1:2] + (xl - xmin) * sl
            yr = A[idx, 1:2] + (xr - xmin) * sl
            jlo = np.floor(np.minimum(yl, yr) - r).astype(np.int64)
            jhi = np.floor(np.maximum(yl, yr) + r).astype(np.int64)
            nrow = np.where(vcol, jhi - jlo + 1, 0)
            NR = int(nrow.max())
            if NR <= 0:
                continue
            u = np.arange(NR)
            j = jlo[..., None] + u                                        # (s, T, NR)
            valid = vcol[..., None] & (u < nrow[..., None])
            kk = np.broadcast_to(k[..., None], j.shape)
            jc = np.clip(j, 0, grid.shape[0] - 1)
            kc = np.clip(kk, 0, grid.shape[1] - 1)
            hit = valid & grid[jc, kc]
            si, ti, ui = np.nonzero(hit)
            if len(si) == 0:
                continue
            lo = np.stack([kk[si, ti, ui], j[si, ti, ui]], axis=1).astype(np.float64)
            dist = _pair_segment_square_distance(A[idx][si], B[idx][si], lo)
            part = np.full(len(idx), np.inf)
            np.minimum.at(part, si, dist)
            sub[idx] = np.minimum(sub[idx], part)
        out[sel] = sub
    return out


def _arc_near_distance(padded: np.ndarray, m: int, centre: np.ndarray, theta_a: np.ndarray,
                       span: np.ndarray, r: float, budget: int = _SEG_BUDGET) -> np.ndarray:
    """Exact minimum distance from each arc ``centre + r * (cos, sin)(theta)``, ``theta`` in
    ``[theta_a, theta_a + span]`` (span <= pi/2), to the blocked squares within 2r of its centre
    (the only ones that can come within r of it). ``centre`` are integer grid vertices (A, 2)."""
    w = max(1, int(math.ceil(2 * r)))
    off = np.arange(-w, w)
    ox, oy = [o.ravel() for o in np.meshgrid(off, off, indexing="ij")]
    out = np.full(len(centre), np.inf)
    axis = np.array([0.0, 0.5 * np.pi, np.pi, -0.5 * np.pi])
    step = max(1, budget // (len(ox) * 20))
    for s in range(0, len(centre), step):
        c = centre[s:s + step]
        ta = theta_a[s:s + step, None, None]
        sp = span[s:s + step, None, None]
        cx = c[:, 0:1]
        cy = c[:, 1:2]
        lx = cx + ox                                                       # (A, K)
        ly = cy + oy
        blocked = padded[(ly + m).astype(np.int64), (lx + m).astype(np.int64)]
        cands = []
        for X in (lx, lx + 1.0):
            ac = np.arccos(np.clip((X - cx) / r, -1.0, 1.0))
            cands += [ac, -ac]
        for Y in (ly, ly + 1.0):
            asn = np.arcsin(np.clip((Y - cy) / r, -1.0, 1.0))
            cands += [asn, np.pi - asn]
        for vx in (lx, lx + 1.0):
            for vy in (ly, ly + 1.0):
                cands.append(np.arctan2(vy - cy, vx - cx))
        theta = np.stack(cands, axis=-1)                                   # (A, K, 12)
        theta = np.concatenate([theta, np.broadcast_to(axis, theta.shape[:2] + (4,))], axis=-1)
        delta = np.mod(theta - ta, 2 * np.pi)
        delta = np.where(delta <= sp, delta, 0.0)
        delta = np.concatenate([delta, np.broadcast_to(sp, delta.shape[:2] + (1,))], axis=-1)
        ang = ta + delta
        px = cx[..., None] + r * np.cos(ang)
        py = cy[..., None] + r * np.sin(ang)
        gx = np.maximum(np.maximum(lx[..., None] - px, px - (lx[..., None] + 1.0)), 0.0)
        gy = np.maximum(np.maximum(ly[..., None] - py, py - (ly[..., None] + 1.0)), 0.0)
        f = np.hypot(gx, gy).min(axis=-1)                                  # (A, K)
        out[s:s + step] = np.where(blocked, f, np.inf).min(axis=-1)
    return out


# --------------------------------------------------------------------------- radius > 0
def _clear(tester: _SegmentTester, padded: np.ndarray, m: int, a: np.ndarray, b: np.ndarray,
           r: float) -> np.ndarray:
    """Exact test ``clearance(segment) >= r - CLEARANCE_TOL`` (r > 0). Clearance > 0 implies the
    radius-0 segment rule, so the fast :class:`_SegmentTester` runs first and the exact distance
    only on its survivors."""
    ok = tester(a, b)
    idx = np.nonzero(ok)[0]
    ok[idx] = _segment_near_distance(padded, m, a[idx], b[idx], r) >= r - CLEARANCE_TOL
    return ok


_QUAD_START = {(1, 1): 0.0, (-1, 1): 0.5 * np.pi, (-1, -1): np.pi, (1, -1): 1.5 * np.pi}


def _in_quarter(e: np.ndarray, quad: np.ndarray) -> np.ndarray:
    """Unit directions ``e`` lying in the quadrant opposite the blocked cell (closed)."""
    return (-quad[:, 0] * e[:, 0] >= -QUADRANT_TOL) & (-quad[:, 1] * e[:, 1] >= -QUADRANT_TOL)


def _rot(v: np.ndarray, ang: np.ndarray) -> np.ndarray:
    c, s = np.cos(ang), np.sin(ang)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], axis=1)


@functools.lru_cache(maxsize=4)
def _tangent_graph_cached(key: bytes, shape: tuple[int, int], r: float):
    occ = np.frombuffer(key, dtype=bool).reshape(shape)
    return _tangent_graph(occ, r)


def _tangent_graph(occ: np.ndarray, r: float):
    """Corner circles and their clear common tangents (the query-free part of the graph).

    Returns ``(xy, quad, padded, m, seg)`` with ``seg`` a dict of arrays ``ci, cj`` (corner ids),
    ``ei, ej`` (unit directions from the centres to the tangent points), ``length``."""
    t0 = time.perf_counter()
    xy, quad = convex_corners(occ)
    m = int(math.ceil(2 * r)) + 2
    padded = np.pad(occ, m, constant_values=True)
    tester = _SegmentTester(occ)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("ci", "cj", "ei", "ej", "length")}
    candidates = 0
    for i, j in _pair_blocks(len(xy), block_elems=500_000):
        d = xy[j] - xy[i]
        dist = np.hypot(d[:, 0], d[:, 1])
        u = d / dist[:, None]
        perp = np.stack([-u[:, 1], u[:, 0]], axis=1)
        cand = []
        for sgn in (1.0, -1.0):                                   # outer tangents
            cand.append((i, j, sgn * perp, sgn * perp))
        inner = dist >= 2 * r - 1e-12
        ii, jj, ui, di = i[inner], j[inner], u[inner], dist[inner]
        alpha = np.arccos(np.minimum(1.0, 2 * r / di))
        for sgn in (1.0, -1.0):                                   # inner tangents
            e = _rot(ui, sgn * alpha)
            cand.append((ii, jj, e, -e))
        for ci, cj, ei, ej in cand:
            ok = _in_quarter(ei, quad[ci]) & _in_quarter(ej, quad[cj])
            ci, cj, ei, ej = ci[ok], cj[ok], ei[ok], ej[ok]
            candidates += len(ci)
            pa, pb = xy[ci] + r * ei, xy[cj] + r * ej
            clear = _clear(tester, padded, m, pa, pb, r)
            parts["ci"].append(ci[clear])
            parts["cj"].append(cj[clear])
            parts["ei"].append(ei[clear])
            parts["ej"].append(ej[clear])
            parts["length"].append(np.hypot(*(pb[clear] - pa[clear]).T))
    seg = {k: (np.concatenate(v) if v else np.zeros((0, 2) if k in ("ei", "ej") else 0))
           for k, v in parts.items()}
    seg["ci"] = seg["ci"].astype(np.int64)
    seg["cj"] = seg["cj"].astype(np.int64)
    stats = {"corners": len(xy), "tangents_tested": candidates, "corner_tangents": len(seg["ci"]),
             "graph_build_s": time.perf_counter() - t0}
    return xy, quad, padded, m, tester, seg, stats


def _point_tangents(p: np.ndarray, xy: np.ndarray, quad: np.ndarray, r: float):
    """Tangents from point ``p`` to every corner circle, kept inside the circle's quarter."""
    w = p - xy
    dist = np.hypot(w[:, 0], w[:, 1])
    far = dist >= r - CLEARANCE_TOL   # (start/goal clearance was checked with the same tolerance)
    idx = np.nonzero(far)[0]
    wu = w[idx] / dist[idx, None]
    beta = np.arccos(np.minimum(1.0, r / dist[idx]))
    cs, es = [], []
    for sgn in (1.0, -1.0):
        e = _rot(wu, sgn * beta)
        ok = _in_quarter(e, quad[idx])
        cs.append(idx[ok])
        es.append(e[ok])
    return np.concatenate(cs), np.concatenate(es)


def _solve_radius(occ: np.ndarray, s: tuple[int, int], g: tuple[int, int],
                  r: float) -> AnyAngleSolution:
    ps, pg = np.array(s, float) + 0.5, np.array(g, float) + 0.5
    for name, p in (("start", ps), ("goal", pg)):
        if path_clearance(occ, p[None]) < r - CLEARANCE_TOL:
            return AnyAngleSolution(None, math.inf, f"{name} has clearance < radius",
                                    {"radius": r})
    before = _tangent_graph_cached.cache_info().hits
    xy, quad, padded, m, tester, seg, gstats = _tangent_graph_cached(occ.tobytes(), occ.shape, r)
    cached = _tangent_graph_cached.cache_info().hits > before
    t0 = time.perf_counter()
    # tangent point list: (corner, direction) for both ends of every clear tangent segment
    pc = [seg["ci"], seg["cj"]]
    pe = [seg["ei"], seg["ej"]]
    nseg = len(seg["ci"])
    # query segments: start/goal -> circle, kept if clear
    q_end, q_len = [], []
    for which, p in ((0, ps), (1, pg)):
        c, e = _point_tangents(p, xy, quad, r)
        tp = xy[c] + r * e
        clear = _clear(tester, padded, m, np.broadcast_to(p, tp.shape), tp, r)
        pc.append(c[clear])
        pe.append(e[clear])
        q_end.append(np.full(int(clear.sum()), which))
        q_len.append(np.hypot(*(tp[clear] - p).T))
    corner = np.concatenate(pc)
    e = np.concatenate(pe)
    # angle inside the quarter, in [0, pi/2] (up to rounding)
    start_ang = np.array([_QUAD_START[(-int(a), -int(b))] for a, b in quad])
    theta = np.arctan2(e[:, 1], e[:, 0])
    psi = np.mod(theta - start_ang[corner], 2 * np.pi)
    psi = np.where(psi > 1.5 * np.pi, psi - 2 * np.pi, psi)
    # merge equal points on a circle into one node
    order = np.lexsort((psi, corner))
    cs, ps_sorted = corner[order], psi[order]
    new = np.ones(len(order), bool)
    new[1:] = (cs[1:] != cs[:-1]) | (ps_sorted[1:] - ps_sorted[:-1] > MERGE_TOL)
    group = np.cumsum(new) - 1
    node_of = np.empty(len(order), np.int64)
    node_of[order] = group
    n_nodes = int(group[-1]) + 1 if len(group) else 0
    node_corner = cs[new]
    node_psi = ps_sorted[new]
    # arcs between consecutive nodes of one circle
    same = node_corner[1:] == node_corner[:-1]
    a_idx = np.nonzero(same)[0]
    span = node_psi[a_idx + 1] - node_psi[a_idx]
    arc_d = _arc_near_distance(padded, m, xy[node_corner[a_idx]],
                               start_ang[node_corner[a_idx]] + node_psi[a_idx], span, r)
    arc_ok = arc_d >= r - CLEARANCE_TOL
    S, G = n_nodes, n_nodes + 1
    us = [node_of[:nseg], a_idx[arc_ok]]
    vs = [node_of[nseg:2 * nseg], a_idx[arc_ok] + 1]
    ws = [seg["length"], r * span[arc_ok]]
    off = 2 * nseg
    for which, lens in zip((0, 1), q_len):
        k = len(lens)
        us.append(np.full(k, S if which == 0 else G))
        vs.append(node_of[off:off + k])
        ws.append(lens)
        off += k
    direct = bool(_clear(tester, padded, m, ps[None], pg[None], r)[0])
    if direct:
        us.append(np.array([S]))
        vs.append(np.array([G]))
        ws.append(np.array([float(np.hypot(*(pg - ps)))]))
    u, v, w = np.concatenate(us), np.concatenate(vs), np.concatenate(ws)
    stats = dict(gstats, radius=r, nodes=n_nodes + 2, edges=len(u), arcs_tested=len(a_idx),
                 arcs_clear=int(arc_ok.sum()), graph_cached=cached,
                 query_s=time.perf_counter() - t0)
    length, chain = _graph_shortest(n_nodes + 2, u, v, w, S, G)
    if chain is None:
        return AnyAngleSolution(None, math.inf, "unreachable", stats)
    node_xy = xy[node_corner] + r * np.stack([np.cos(start_ang[node_corner] + node_psi),
                                              np.sin(start_ang[node_corner] + node_psi)], 1)
    node_xy = np.vstack([node_xy, ps, pg])
    pts = [node_xy[chain[0]]]
    n_arcs = 0
    for x, y in zip(chain[:-1], chain[1:]):
        if x < n_nodes and y < n_nodes and node_corner[x] == node_corner[y]:
            n_arcs += 1
            c = xy[node_corner[x]]
            base = start_ang[node_corner[x]]
            a0, a1 = node_psi[x], node_psi[y]
            dstep = 2.0 * math.acos(max(-1.0, 1.0 - ARC_SAGITTA / r))
            k = max(1, int(math.ceil(abs(a1 - a0) / dstep)))
            ang = base + a0 + (a1 - a0) * np.arange(1, k) / k
            pts.extend(c + r * np.stack([np.cos(ang), np.sin(ang)], 1))
        pts.append(node_xy[y])
    stats["arcs"] = n_arcs
    return AnyAngleSolution(np.asarray(pts), length, None, stats)


def anyangle_near(occupancy: np.ndarray, start: tuple[int, int], goal: tuple[int, int],
                  paths: list, width: float) -> tuple[np.ndarray | None, float]:
    """The shortest any-angle path (radius 0) that bends only at convex corners within Euclidean
    distance ``width`` (cells) of one of ``paths`` (polylines, grid coordinates): the exact
    radius-0 graph restricted to those corners, Dijkstra. With ``width`` large enough it is
    :func:`anyangle`; a post-pass for planners (``ghho+``), not a reference. Returns
    ``(path, length)`` or ``(None, inf)``."""
    from ghho_jax.geometry import point_segment_distance

    occ, s, g, _ = _validate(occupancy, start, goal, 0.0)
    if s == g:
        return np.array([[s[0] + 0.5, s[1] + 0.5]]), 0.0
    xy, quad, tester, eu, ev, ew, _ = _corner_graph_cached(occ.tobytes(), occ.shape)
    n = len(xy)
    keep = np.zeros(n, bool)
    for p in paths:
        p = np.asarray(p, np.float64).reshape(-1, 2)
        if len(p) < 2 or n == 0:
            continue
        for k in range(0, len(p) - 1, 64):
            a, b = p[k:k + 65][:-1], p[k + 1:k + 65]
            d = point_segment_distance(xy[:, None, :], a[None], b[None]).min(axis=1)
            keep |= d <= width
    ps, pg = np.array(s, float) + 0.5, np.array(g, float) + 0.5
    prod = quad[:, 0] * quad[:, 1]
    km = keep[eu] & keep[ev]
    us, vs, ws = [eu[km]], [ev[km]], [ew[km]]
    for node, p in ((n, ps), (n + 1, pg)):
        d = xy - p
        cand = np.nonzero(keep & (prod * d[:, 0] * d[:, 1] <= 0))[0]
        ok = tester(np.broadcast_to(p, (len(cand), 2)), xy[cand]) if len(cand) else np.zeros(0, bool)
        cand = cand[ok]
        us.append(np.full(len(cand), node))
        vs.append(cand)
        ws.append(np.hypot(*(xy[cand] - p).T))
    if bool(tester(ps, pg)[0]):
        us.append(np.array([n]))
        vs.append(np.array([n + 1]))
        ws.append(np.array([float(np.hypot(*(pg - ps)))]))
    length, chain = _graph_shortest(n + 2, np.concatenate(us), np.concatenate(vs),
                                    np.concatenate(ws), n, n + 1)
    if chain is None:
        return None, math.inf
    pts = np.vstack([xy, ps, pg])[chain]
    return pts, metrics.path_length(pts)


# --------------------------------------------------------------------------- public API
def solve_anyangle(occupancy: np.ndarray, start: tuple[int, int], goal: tuple[int, int],
                   radius: float = 0.0) -> AnyAngleSolution:
    """Like :func:`anyangle` but also returns why there is no path and the graph statistics."""
    occ, s, g, r = _validate(occupancy, start, goal, radius)
    if s == g:
        p = np.array([[s[0] + 0.5, s[1] + 0.5]])
        if r > 0 and path_clearance(occ, p) < r - CLEARANCE_TOL:
            return AnyAngleSolution(None, math.inf, "start has clearance < radius", {"radius": r})
        return AnyAngleSolution(p, 0.0, None, {"radius": r, "nodes": 1, "edges": 0})
    if r == 0.0:
        return _solve_radius0(occ, s, g)
    return _solve_radius(occ, s, g, r)


def anyangle(occupancy: np.ndarray, start: tuple[int, int], goal: tuple[int, int],
             radius: float = 0.0) -> tuple[np.ndarray | None, float]:
    """Exact shortest any-angle path from the centre of cell ``start`` to the centre of cell
    ``goal`` (integer cells (x, y)), keeping clearance >= ``radius`` cells from the blocked set
    (0: the segment rule of :func:`ghho_jax.geometry.segment_free`). Returns ``(path, length)``,
    path in grid coordinates (N, 2), length in cells; ``(None, inf)`` if there is no such path
    (unreachable, or start/goal closer than ``radius`` to an obstacle). See the module docstring."""
    sol = solve_anyangle(occupancy, start, goal, radius)
    return sol.path, sol.length


def plan_anyangle(grid_map: GridMap, start: Any, goal: Any, *, seeds: list[int],
                  config: dict | None = None) -> list[PlanResult]:
    """Registered planner ``anyangle``; config ``radius_m`` (metres) or ``clearance`` (cells, the
    option every planner takes; the same exact radius mode), default 0. Deterministic: computed
    once, one identical result per seed; ``extra`` holds the graph statistics."""
    config = dict(config or {})
    unknown = sorted(set(config) - {"radius_m", "clearance"})
    if unknown:
        raise InputError("config", unknown, "unknown option(s); anyangle takes radius_m or clearance")
    if "radius_m" in config and "clearance" in config:
        raise InputError("clearance", config["clearance"], "give radius_m (metres) or clearance "
                         "(cells), not both")
    radius_m = float(check_number("radius_m", config.get("radius_m", 0.0), nonnegative=True))
    radius = radius_m / grid_map.resolution
    if "clearance" in config:
        radius = float(check_number("clearance", config["clearance"], nonnegative=True))
    start = grid_map.check_cell("start", start)
    goal = grid_map.check_cell("goal", goal)
    t0 = time.perf_counter()
    sol = solve_anyangle(grid_map.occupancy, start, goal, radius)
    elapsed = time.perf_counter() - t0
    return plan_results("anyangle", seeds, sol.path, sol.length, elapsed, grid_map.resolution,
                        sol.reason, extra=sol.stats)
