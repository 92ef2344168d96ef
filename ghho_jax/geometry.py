"""Exact geometry on occupancy grids, shared by every planner, validator and metric.

All positions are *grid coordinates* (see :mod:`ghho_jax.maps.gridmap`): cell (x, y) is the closed
square ``[x, x+1] x [y, y+1]``.

The segment rule
----------------
A segment is **free** if and only if all three hold:

1. it enters no blocked cell's interior;
2. it does not pass through (or end on) a grid vertex where two diagonally touching blocked cells
   meet (no squeezing between diagonal neighbours);
3. it does not run along a cell edge that has blocked cells on both sides.

The map's border counts as blocked: a ring of blocked cells surrounds the map. Touching a blocked
cell's side or corner is allowed (zero clearance); a robot radius is handled by
:func:`path_clearance` / :func:`inflate_occupancy`, not by this rule.

Implementation: :class:`GridIndex` holds prefix sums of the padded grid, of "both sides blocked"
edges and of pinch vertices. A segment is tested one column strip at a time (the rows it enters in
strip ``i`` form one contiguous range, counted with a prefix-sum difference) plus one check per
vertical grid line for vertices. That is ``O(W)`` gathers, no sort, no data-dependent loop, so the
same code runs in NumPy (float64, batched by broadcasting) and in ``jax.jit``/``jax.vmap``
(float32). Functions take ``xp`` = ``numpy`` or ``jax.numpy``.

Tolerance: a coordinate within ``eps`` of a grid line counts as on it. ``eps`` defaults to 1e-9 for
float64 and 1e-4 for float32 inputs (an error of 1e-4 cells is ~1e-5 m on a 0.1 m grid); grazing a
cell interior by less than ``eps`` is not counted as entering it.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from scipy import ndimage

from ghho_jax.errors import InputError

EPS64 = 1e-9
EPS32 = 1e-4


class GridIndex(NamedTuple):
    """Prefix-sum tables of one map for the exact segment test (a pytree: works under jit/vmap).

    Shifted coordinates: grid coordinate ``g`` maps to ``g + 1``, so padded cell ``[j, i]`` is the
    square ``[i, i+1] x [j, j+1]``. ``Hp = H + 2`` rows and ``Wp = W + 2`` columns.
    """

    cells_cum: Any   # (Hp + 1, Wp): blocked cells in rows < j of column i
    vedge_cum: Any   # (Hp + 1, Wp + 1): vertical edge x = i blocked on both sides, rows < j
    hedge_cum: Any   # (Hp + 1, Wp + 1): horizontal edge y = j, both sides blocked, columns < i
    pinch_cum: Any   # (Hp + 2, Wp + 1): pinch vertices (i, j') with j' < j, per vertex column i
    pinch: Any       # (Hp + 1, Wp + 1): pinch vertex flags at (x = i, y = j)
    size: Any        # (2,) float: (W, H) of the unpadded map, in cells

    @staticmethod
    def build(occupancy: np.ndarray) -> "GridIndex":
        occ = np.asarray(occupancy, dtype=bool)
        if occ.ndim != 2 or occ.size == 0:
            raise InputError("occupancy.shape", occ.shape, "must be a non-empty 2-D array")
        p = np.pad(occ, 1, constant_values=True)            # (Hp, Wp)
        hp, wp = p.shape
        # Everything beyond the padded ring is blocked too: pad once more for neighbour lookups.
        q = np.pad(p, 1, constant_values=True)               # q[j+1, i+1] = p[j, i]
        # vertical edge at x = i (i in 0..Wp) between columns i-1 and i, for row j in 0..Hp-1
        left = q[1:-1, 0:wp + 1]
        right = q[1:-1, 1:wp + 2]
        vedge = left & right                                  # (Hp, Wp + 1)
        # horizontal edge at y = j (j in 0..Hp) between rows j-1 and j, for column i in 0..Wp-1
        below = q[0:hp + 1, 1:-1]
        above = q[1:hp + 2, 1:-1]
        hedge = below & above                                 # (Hp + 1, Wp)
        # vertex (i, j), i in 0..Wp, j in 0..Hp; its four cells are p[j-1|j, i-1|i]
        sw = q[0:hp + 1, 0:wp + 1]
        se = q[0:hp + 1, 1:wp + 2]
        nw = q[1:hp + 2, 0:wp + 1]
        ne = q[1:hp + 2, 1:wp + 2]
        pinch = (sw & ne) | (se & nw)                         # (Hp + 1, Wp + 1)

        def cum0(a):
            return np.concatenate([np.zeros((1,) + a.shape[1:], np.int32),
                                   np.cumsum(a, axis=0, dtype=np.int32)], axis=0)

        def cum1(a):
            return np.concatenate([np.zeros((a.shape[0], 1), np.int32),
                                   np.cumsum(a, axis=1, dtype=np.int32)], axis=1)

        return GridIndex(
            cells_cum=cum0(p),
            vedge_cum=cum0(vedge),
            hedge_cum=cum1(hedge),
            pinch_cum=cum0(pinch),
            pinch=pinch,
            size=np.array([occ.shape[1], occ.shape[0]], dtype=np.float64),
        )

    def to_jax(self) -> "GridIndex":
        import jax.numpy as jnp

        return GridIndex(*(jnp.asarray(a) for a in self[:-1]), jnp.asarray(self.size, jnp.float32))


def _eps_for(a: Any, eps: float | None) -> float:
    if eps is not None:
        return eps
    return EPS64 if getattr(a, "dtype", np.float64) == np.float64 else EPS32


def _plain_reads(tables: list, rows: list, cols: list) -> list:
    """``[t[r, c] for ...]`` (indices already clipped into their tables)."""
    return [t[r, c] for t, r, c in zip(tables, rows, cols)]


def _promised_reads(rows: list, cols: list, tables: list) -> list:
    # in bounds by construction: skip the gather's clamping (rows first: the fence reads its
    # predicate from the first argument)
    return [t.at[r, c].get(mode="promise_in_bounds") for t, r, c in zip(tables, rows, cols)]


def _fenced_reads(tables: list, rows: list, cols: list) -> list:
    """:func:`_plain_reads` as one fenced pass under JAX (:func:`ghho_jax.fence.fenced`)."""
    from ghho_jax.fence import fenced

    return fenced(_promised_reads)(rows, cols, tables)


def segment_free(index: GridIndex, a: Any, b: Any, *, xp: Any = np, eps: float | None = None,
                 max_columns: int | None = None) -> Any:
    """Exact segment test (the rule in the module docstring).

    ``a`` and ``b`` are grid coordinates with shape ``(..., 2)``; the result has shape ``(...)``.
    Endpoints must lie inside the map (closed rectangle ``[0, W] x [0, H]``); a segment with an
    endpoint outside is not free.

    ``max_columns`` (static int, optional): enumerate only ``max_columns`` column strips (and
    ``max_columns + 1`` vertical grid lines) starting at ``floor(xmin)`` instead of all ``W + 2``,
    so a segment costs ``O(max_columns)`` gathers. The answer is exact for every segment with
    ``ceil(xmax + eps) - floor(xmin) <= max_columns`` (it spans at most ``max_columns - 1`` whole
    columns); a longer segment is reported **not free** (conservative, never a false "free").
    ``None`` (default) keeps the full enumeration.
    """
    a = xp.asarray(a)
    b = xp.asarray(b)
    dtype = xp.result_type(a.dtype, b.dtype, xp.float32)
    a = a.astype(dtype) + 1.0
    b = b.astype(dtype) + 1.0
    eps = _eps_for(a, eps)
    hp1, wp = index.cells_cum.shape           # Hp + 1, Wp
    hp = hp1 - 1
    ax, ay, bx, by = a[..., 0], a[..., 1], b[..., 0], b[..., 1]
    dx, dy = bx - ax, by - ay
    xmin, xmax = xp.minimum(ax, bx), xp.maximum(ax, bx)
    ymin, ymax = xp.minimum(ay, by), xp.maximum(ay, by)
    vertical = xp.abs(dx) <= eps
    safe_dx = xp.where(vertical, 1.0, dx)
    slope = dy / safe_dx

    def rows_entered(lo, hi):
        """Rows whose open interior the open y-interval (lo, hi) meets (or the point lo == hi)."""
        return xp.floor(lo + eps).astype(xp.int32), (xp.ceil(hi - eps) - 1).astype(xp.int32)

    def range_count(cum, col, j0, j1, take=_plain_reads):
        """Sum of a per-column table over rows j0..j1 (inclusive), 0 for an empty range."""
        j0c = xp.clip(j0, 0, cum.shape[0] - 1)
        j1c = xp.clip(j1 + 1, 0, cum.shape[0] - 1)
        colc = xp.clip(col, 0, cum.shape[1] - 1)
        hi, lo = take([cum, cum], [j1c, j0c], [colc, colc])
        return xp.where(j1 >= j0, hi - lo, 0)

    # ---- non-vertical segments: one column strip at a time
    if max_columns is None:
        base = xp.zeros_like(xmin)[..., None]
        nstrip = wp
        fits = True
    else:
        nstrip = int(max_columns)
        if nstrip < 1:
            raise InputError("max_columns", max_columns, "must be an integer >= 1")
        base = xp.floor(xmin)[..., None]
        fits = (xp.ceil(xmax + eps) - base[..., 0]) <= nstrip
    strips = base + xp.arange(nstrip, dtype=dtype)                       # (..., nstrip)
    xl = xp.maximum(strips, xmin[..., None])
    xr = xp.minimum(strips + 1.0, xmax[..., None])
    in_strip = (xr - xl > eps) & ~vertical[..., None]
    yl = ay[..., None] + (xl - ax[..., None]) * slope[..., None]
    yr = ay[..., None] + (xr - ax[..., None]) * slope[..., None]
    ylo, yhi = xp.minimum(yl, yr), xp.maximum(yl, yr)
    j0, j1 = rows_entered(ylo, yhi)
    cols = strips.astype(xp.int32)
    hit_cells = in_strip & (range_count(index.cells_cum, cols, j0, j1) > 0)
    # horizontal segment on a grid line y = j: edge rule, column by column
    yround = xp.round(ylo)
    on_hline = in_strip & (xp.abs(yhi - ylo) <= eps) & (xp.abs(ylo - yround) <= eps)
    jh = xp.clip(yround.astype(xp.int32), 0, hp)
    hc = xp.clip(cols, 0, wp - 1)
    hedge_here = (index.hedge_cum[jh, hc + 1] - index.hedge_cum[jh, hc]) > 0
    hit_hedge = on_hline & hedge_here
    # vertices on the segment: one per vertical grid line x = k it meets
    lines = base + xp.arange(nstrip + 1, dtype=dtype)                   # (..., nstrip + 1)
    on_seg = (lines >= xmin[..., None] - eps) & (lines <= xmax[..., None] + eps) & ~vertical[..., None]
    yk = ay[..., None] + (lines - ax[..., None]) * slope[..., None]
    yk_round = xp.round(yk)
    at_vertex = on_seg & (xp.abs(yk - yk_round) <= eps)
    jv = xp.clip(yk_round.astype(xp.int32), 0, hp)
    kv = xp.clip(lines.astype(xp.int32), 0, wp)
    hit_vertex = at_vertex & index.pinch[jv, kv]
    bad_general = xp.any(hit_cells | hit_hedge, axis=-1) | xp.any(hit_vertex, axis=-1)

    # ---- vertical segments (and single points): one column, or one vertical grid line. These
    # per-segment lookups are fenced under JAX (_fenced_reads): with their index arithmetic fused
    # in, each gather ran it scalar (~20 ns an element inside GHHO's fitness; the per-strip
    # lookups above stay fused into their reductions: fenced, their (..., strips) index arrays
    # would be written out, and that was slower)
    take = _plain_reads if xp is np else _fenced_reads
    xround = xp.round(ax)
    on_vline = xp.abs(ax - xround) <= eps
    col = xp.floor(ax).astype(xp.int32)
    vj0, vj1 = rows_entered(ymin, ymax)
    bad_col = ~on_vline & (range_count(index.cells_cum, col, vj0, vj1, take) > 0)
    kline = xround.astype(xp.int32)
    bad_edge = on_vline & (range_count(index.vedge_cum, kline, vj0, vj1, take) > 0)
    pj0 = xp.ceil(ymin - eps).astype(xp.int32)
    pj1 = xp.floor(ymax + eps).astype(xp.int32)
    bad_pinch = on_vline & (range_count(index.pinch_cum, kline, pj0, pj1, take) > 0)
    # a single point on a horizontal edge with both sides blocked (the vertical-edge case is
    # bad_edge; without this a point inside a horizontal wall would read free)
    yr0 = xp.round(ay)
    on_hpoint = ~on_vline & (ymax - ymin <= eps) & (xp.abs(ay - yr0) <= eps)
    jp = xp.clip(yr0.astype(xp.int32), 0, hp)
    cp = xp.clip(col, 0, wp - 1)
    h_hi, h_lo = take([index.hedge_cum] * 2, [jp, jp], [cp + 1, cp])
    bad_hpoint = on_hpoint & ((h_hi - h_lo) > 0)
    bad_vertical = bad_col | bad_edge | bad_pinch | bad_hpoint

    bad = xp.where(vertical, bad_vertical, bad_general)
    w, h = index.size[0], index.size[1]
    inside = ((xmin >= 1.0 - eps) & (xmax <= w + 1.0 + eps)
              & (ymin >= 1.0 - eps) & (ymax <= h + 1.0 + eps))
    ok = inside & ~bad
    if max_columns is not None:
        ok = ok & (fits | vertical)
    return ok


def polyline_free(index: GridIndex, points: Any, *, mask: Any = None, xp: Any = np,
                  eps: float | None = None, max_columns: int | None = None) -> Any:
    """True if every segment of the polyline ``points`` (shape ``(..., N, 2)``) is free.

    ``mask`` (shape ``(..., N - 1)``) marks the segments that count, for padded fixed-size paths.
    """
    points = xp.asarray(points)
    ok = segment_free(index, points[..., :-1, :], points[..., 1:, :], xp=xp, eps=eps,
                      max_columns=max_columns)
    if mask is not None:
        ok = ok | ~xp.asarray(mask, dtype=bool)
    return xp.all(ok, axis=-1)


# --------------------------------------------------------------------------- clearance (host side)
def _blocked_squares(occupancy: np.ndarray) -> np.ndarray:
    """Lower-left corners of blocked squares, including a ring of border cells around the map."""
    p = np.pad(np.asarray(occupancy, bool), 1, constant_values=True)
    ys, xs = np.nonzero(p)
    return np.stack([xs - 1.0, ys - 1.0], axis=1)


def segment_square_distance(a: np.ndarray, b: np.ndarray, lo: np.ndarray) -> np.ndarray:
    """Exact distance between segments ``a-b`` and unit squares with lower-left corners ``lo``.

    Elementwise with NumPy broadcasting over the leading axes (all ``(..., 2)``); zero when they
    intersect, else the minimum of segment-endpoint-to-square and square-corner-to-segment
    distances."""
    a, b, lo = np.asarray(a, float), np.asarray(b, float), np.asarray(lo, float)
    hi = lo + 1.0
    d = b - a
    # Liang-Barsky clip of the segment against the box: intersection iff t-interval non-empty.
    t0 = np.zeros(np.broadcast_shapes(a.shape[:-1], lo.shape[:-1]))
    t1 = np.ones_like(t0)
    for k in range(2):
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo[..., k] - a[..., k]) / d[..., k]
            tb = (hi[..., k] - a[..., k]) / d[..., k]
        par = d[..., k] == 0
        inside_slab = (a[..., k] >= lo[..., k]) & (a[..., k] <= hi[..., k])
        tmin = np.where(par, np.where(inside_slab, -np.inf, np.inf), np.minimum(ta, tb))
        tmax = np.where(par, np.where(inside_slab, np.inf, -np.inf), np.maximum(ta, tb))
        t0 = np.maximum(t0, tmin)
        t1 = np.minimum(t1, tmax)
    intersects = t0 <= t1

    def point_box(p):
        q = np.maximum(np.maximum(lo - p, p - hi), 0.0)
        return np.hypot(q[..., 0], q[..., 1])

    corners = [lo, hi, np.concatenate([lo[..., :1], hi[..., 1:]], -1),
               np.concatenate([hi[..., :1], lo[..., 1:]], -1)]
    dist = np.minimum(point_box(a), point_box(b))
    for c in corners:
        dist = np.minimum(dist, point_segment_distance(c, a, b))
    return np.where(intersects, 0.0, dist)


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments ``a-b`` (all ``(..., 2)``, NumPy broadcasting)."""
    p, a, b = np.asarray(p, float), np.asarray(a, float), np.asarray(b, float)
    d = b - a
    t = np.clip(((p - a) * d).sum(-1) / np.maximum((d ** 2).sum(-1), 1e-300), 0.0, 1.0)
    e = p - (a + t[..., None] * d)
    return np.hypot(e[..., 0], e[..., 1])


def _segment_square_distance(a: np.ndarray, b: np.ndarray, lo: np.ndarray) -> np.ndarray:
    """All pairs: segments ``a-b`` (S, 2) against squares ``lo`` (C, 2) -> (S, C)."""
    return segment_square_distance(a[:, None, :], b[:, None, :], lo[None, :, :])


def path_clearance(occupancy: np.ndarray, points: Any, *, limit: float | None = None,
                   chunk: int = 256) -> float:
    """Exact minimum Euclidean distance (cells) between a polyline and the blocked set.

    The blocked set is the union of blocked squares and everything outside the map. A single point
    is a valid polyline. With ``limit``, exact wherever it is at most ``limit`` and above it
    elsewhere (:func:`segments_clearance`). Host side (NumPy)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) == 0:
        raise InputError("points", pts.shape, "path has no points")
    a = pts[:-1] if len(pts) > 1 else pts
    b = pts[1:] if len(pts) > 1 else pts
    return float(segments_clearance(occupancy, a, b, limit=limit, chunk=chunk).min())


def segments_clearance(occupancy: np.ndarray, a: Any, b: Any, *, limit: float | None = None,
                       chunk: int = 64) -> np.ndarray:
    """Exact clearance (cells) of each segment ``a[i]-b[i]`` ((S, 2) grid coords) from the blocked
    set (squares and the map's outside) for many segments in one NumPy pass; :func:`path_clearance`
    is its minimum over a polyline's segments.
    With ``limit``, the squares farther than ``limit`` from the segments' bounding box are not
    examined, so a segment clearer than ``limit`` may read as any value above it (``inf`` where
    no square is near): exact wherever the answer is at most ``limit``."""
    a = np.asarray(a, np.float64).reshape(-1, 2)
    b = np.asarray(b, np.float64).reshape(-1, 2)
    h, w = np.shape(occupancy)
    out = np.full(len(a), np.inf)
    pts = np.concatenate([a, b])
    outside = ((a < 0.0).any(-1) | (a[:, 0] > w) | (a[:, 1] > h)
               | (b < 0.0).any(-1) | (b[:, 0] > w) | (b[:, 1] > h))
    squares = _blocked_squares(occupancy)
    if limit is not None and len(pts):
        lo, hi = pts.min(0), pts.max(0)
        gap = np.maximum(np.maximum(squares - hi, lo - (squares + 1.0)), 0.0)
        squares = squares[np.hypot(gap[:, 0], gap[:, 1]) <= limit + 1e-6]
    if len(squares) and limit is not None:
        # exact distances only for the (segment, square) pairs whose boxes are within `limit`:
        # a square nearer than `limit` to a segment is nearer than it to the segment's box, so
        # every minimum at most `limit` is the same as over all squares
        seg_lo, seg_hi = np.minimum(a, b), np.maximum(a, b)
        for s in range(0, len(a), chunk):
            g = np.maximum(np.maximum(squares[None] - seg_hi[s:s + chunk, None],
                                      seg_lo[s:s + chunk, None] - (squares[None] + 1.0)), 0.0)
            si, ci = np.nonzero(np.hypot(g[..., 0], g[..., 1]) <= limit + 1e-6)
            if len(si):
                d = segment_square_distance(a[s + si], b[s + si], squares[ci])
                np.minimum.at(out, s + si, d)
    elif len(squares):
        for s in range(0, len(a), chunk):
            d = segment_square_distance(a[s:s + chunk, None, :], b[s:s + chunk, None, :],
                                        squares[None, :, :])
            out[s:s + chunk] = d.min(-1)
    return np.where(outside, 0.0, out)


def inflate_occupancy(occupancy: np.ndarray, radius: float) -> np.ndarray:
    """Block every cell whose centre lies closer than ``radius`` (cells) to a blocked square or to the
    map's outside. Exact: a binary dilation with the footprint of centre-to-square distances."""
    occ = np.asarray(occupancy, bool)
    if radius <= 0:
        return occ.copy()
    r = int(np.ceil(radius + 0.5))
    off = np.arange(-r, r + 1)
    ox, oy = np.meshgrid(off, off)
    gap_x = np.maximum(np.abs(ox) - 0.5, 0.0)
    gap_y = np.maximum(np.abs(oy) - 0.5, 0.0)
    footprint = np.hypot(gap_x, gap_y) < radius
    padded = np.pad(occ, r + 1, constant_values=True)
    dilated = ndimage.binary_dilation(padded, structure=footprint)
    return dilated[r + 1:-(r + 1), r + 1:-(r + 1)]


def clearance_field(occupancy: np.ndarray, samples_per_cell: int = 4) -> np.ndarray:
    """Distance (cells) from sample points to the blocked set, for fast lookups in JAX.

    Sample ``[v, u]`` sits at grid coordinates ``((u + 0.5) / s, (v + 0.5) / s)``, ``s =
    samples_per_cell``. Distances come from a Euclidean distance transform (scipy) of the
    up-sampled grid: the EDT finds the nearest blocked sub-cell, and the value is the exact
    distance to that sub-cell's square. It can over-estimate the true clearance by at most the
    distance between the sample and the EDT's choice of square, under ``0.5 / s`` cells.
    Samples inside blocked cells are 0."""
    s = int(samples_per_cell)
    if s < 1:
        raise InputError("samples_per_cell", samples_per_cell, "must be an integer >= 1")
    occ = np.pad(np.asarray(occupancy, bool), 1, constant_values=True)
    fine = np.kron(occ, np.ones((s, s), dtype=bool))
    _, (iy, ix) = ndimage.distance_transform_edt(~fine, return_indices=True)
    v, u = np.mgrid[0:fine.shape[0], 0:fine.shape[1]]
    py, px = (v + 0.5) / s, (u + 0.5) / s
    lo_y, lo_x = iy / s, ix / s
    gx = np.maximum(np.maximum(lo_x - px, px - (lo_x + 1.0 / s)), 0.0)
    gy = np.maximum(np.maximum(lo_y - py, py - (lo_y + 1.0 / s)), 0.0)
    dist = np.where(fine, 0.0, np.hypot(gx, gy))
    return dist[s:-s, s:-s]


def sample_field(field: Any, samples_per_cell: int, xy: Any, *, xp: Any = np) -> Any:
    """Bilinear lookup of a :func:`clearance_field` at grid coordinates ``xy`` (``(..., 2)``).

    Points outside the map read 0 (the outside is blocked)."""
    s = samples_per_cell
    xy = xp.asarray(xy)
    h, w = field.shape
    u = xy[..., 0] * s - 0.5
    v = xy[..., 1] * s - 0.5
    u0 = xp.floor(u)
    v0 = xp.floor(v)
    fu, fv = u - u0, v - v0
    u0i = xp.clip(u0.astype(xp.int32), 0, w - 1)
    v0i = xp.clip(v0.astype(xp.int32), 0, h - 1)
    u1i = xp.clip(u0.astype(xp.int32) + 1, 0, w - 1)   # from the unclipped index: clamp, don't shift
    v1i = xp.clip(v0.astype(xp.int32) + 1, 0, h - 1)
    val = ((1 - fu) * (1 - fv) * field[v0i, u0i] + fu * (1 - fv) * field[v0i, u1i]
           + (1 - fu) * fv * field[v1i, u0i] + fu * fv * field[v1i, u1i])
    outside = (xy[..., 0] < 0) | (xy[..., 1] < 0) | (xy[..., 0] > w / s) | (xy[..., 1] > h / s)
    return xp.where(outside, 0.0, val)
