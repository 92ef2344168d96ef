"""Tests of ghho_jax.geometry against independent brute-force oracles.

The segment oracle (:func:`oracle_segment_free`) does not share any code or idea with the
prefix-sum implementation: it samples the segment densely in exact rational arithmetic and applies
the rule of the module docstring to each sample point and to each open piece between two samples.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ghho_jax.geometry import (GridIndex, clearance_field, inflate_occupancy, path_clearance,
                               polyline_free, sample_field, segment_free, segments_clearance)

SETTINGS = settings(max_examples=300, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# =========================================================================== oracles
def _blocked(occ: np.ndarray, cx: int, cy: int) -> bool:
    """Cell (cx, cy) is blocked; everything outside the map is blocked."""
    h, w = occ.shape
    return not (0 <= cx < w and 0 <= cy < h) or bool(occ[cy, cx])


def _point_bad_as_piece(occ, X, Y, D) -> bool:
    """The open piece of segment around the point (X/D, Y/D) (which is not an event point) is bad.

    Between two consecutive events the segment lies in one cell interior, or runs along one edge."""
    cx, cy = X // D, Y // D
    on_x, on_y = X % D == 0, Y % D == 0
    assert not (on_x and on_y), "a piece between two events cannot sit on a vertex"
    if on_x:   # running along the vertical edge x = cx, between cells cx-1 and cx of row cy
        return _blocked(occ, cx - 1, cy) and _blocked(occ, cx, cy)
    if on_y:   # running along the horizontal edge y = cy, between rows cy-1 and cy of column cx
        return _blocked(occ, cx, cy - 1) and _blocked(occ, cx, cy)
    return _blocked(occ, cx, cy)   # inside a cell


def _vertex_is_pinch(occ, vx: int, vy: int) -> bool:
    sw, se = _blocked(occ, vx - 1, vy - 1), _blocked(occ, vx, vy - 1)
    nw, ne = _blocked(occ, vx - 1, vy), _blocked(occ, vx, vy)
    return (sw and ne) or (se and nw)


def oracle_segment_free(occ: np.ndarray, a: tuple[int, int], b: tuple[int, int], L: int) -> bool:
    """Exact rule for a segment between lattice points ``a / L`` and ``b / L`` (integer tuples).

    Samples t = i / M, i = 0..M, with M = 2 lcm(|qx|, |qy|) (q = b - a in lattice units). A grid-line
    crossing x = k happens at t = (L k - ax) / qx, a multiple of 1 / |qx|, so every event (grid
    line crossing, vertex) is an even sample, and every odd sample is the midpoint of an open piece
    that stays in one cell interior or on one edge. Coordinates are kept as exact integers over the
    common denominator D = L M (the same as ``fractions.Fraction`` arithmetic, faster)."""
    h, w = occ.shape
    for X, Y in (a, b):
        if not (0 <= X <= L * w and 0 <= Y <= L * h):
            return False
    qx, qy = b[0] - a[0], b[1] - a[1]
    if qx == 0 and qy == 0:                      # a single point
        X, Y = a
        if X % L == 0 and Y % L == 0:
            return not _vertex_is_pinch(occ, X // L, Y // L)
        return not _point_bad_as_piece(occ, X, Y, L)
    M = 2 * math.lcm(abs(qx) or 1, abs(qy) or 1)
    D = L * M
    for i in range(M + 1):
        X, Y = a[0] * M + i * qx, a[1] * M + i * qy
        if i % 2 == 1:
            if _point_bad_as_piece(occ, X, Y, D):
                return False
        elif X % D == 0 and Y % D == 0 and _vertex_is_pinch(occ, X // D, Y // D):
            return False
    return True


def _float_oracle(occ: np.ndarray, a: np.ndarray, b: np.ndarray, n: int = 4000) -> bool:
    """For generic float endpoints inside the map: free iff no sample lies in a blocked interior.

    Samples: n uniform ones plus the midpoints between consecutive grid-line crossings (so a corner
    clipped by less than the uniform spacing is not missed)."""
    d = b - a
    ts = [np.linspace(0.0, 1.0, n)]
    for k in range(2):
        if d[k] != 0:
            lines = np.arange(0, occ.shape[1 - k] + 1)
            t = (lines - a[k]) / d[k]
            ts.append(t[(t > 0) & (t < 1)])
    t = np.unique(np.concatenate(ts + [[0.0, 1.0]]))
    t = np.concatenate([t, (t[1:] + t[:-1]) / 2])
    p = a + t[:, None] * d
    cx, cy = np.floor(p[:, 0]).astype(int), np.floor(p[:, 1]).astype(int)
    padded = np.pad(occ, 1, constant_values=True)
    return not padded[cy + 1, cx + 1].any()


def _float_case_is_ambiguous(occ, a, b, tol=1e-6) -> bool:
    """Segments whose answer depends on a 1e-6 margin: endpoints near a grid line, near-axis-
    parallel segments, or passing near a grid vertex."""
    h, w = occ.shape
    if np.any(np.abs(np.concatenate([a, b]) - np.round(np.concatenate([a, b]))) < tol):
        return True
    d = b - a
    if np.any(np.abs(d) < tol):
        return True
    vx, vy = np.meshgrid(np.arange(w + 1), np.arange(h + 1))
    v = np.stack([vx.ravel(), vy.ravel()], 1).astype(float)
    t = np.clip(((v - a) @ d) / (d @ d), 0, 1)
    dist = np.hypot(*(a + t[:, None] * d - v).T)
    return bool(dist.min() < tol)


def _point_square_distance(p: np.ndarray, lo: np.ndarray) -> np.ndarray:
    """(P, C) distances from points p (P, 2) to unit squares with lower-left corners lo (C, 2)."""
    g = np.maximum(np.maximum(lo[None] - p[:, None], p[:, None] - (lo[None] + 1.0)), 0.0)
    return np.hypot(g[..., 0], g[..., 1])


def _brute_clearance(occ: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Distance from points p (P, 2) inside the map to the blocked squares and the map outside."""
    h, w = occ.shape
    ys, xs = np.nonzero(occ)
    d_out = np.min(np.stack([p[:, 0], w - p[:, 0], p[:, 1], h - p[:, 1]], 1), axis=1)
    d_out = np.maximum(d_out, 0.0)
    if len(xs) == 0:
        return d_out
    lo = np.stack([xs, ys], 1).astype(float)
    return np.minimum(d_out, _point_square_distance(p, lo).min(axis=1))


# =========================================================================== strategies
@st.composite
def grids(draw, shapes=None):
    if shapes is None:
        h, w = draw(st.integers(1, 8)), draw(st.integers(1, 8))
    else:
        h, w = draw(st.sampled_from(shapes))
    levels = draw(hnp.arrays(np.int8, (h, w), elements=st.integers(0, 9)))
    threshold = draw(st.integers(0, 10))       # density ~ threshold / 10
    return levels < threshold


@st.composite
def lattice_case(draw, n_segments=None, shapes=None):
    occ = draw(grids(shapes))
    h, w = occ.shape
    L = draw(st.sampled_from([1, 2, 4]))
    # mostly inside the map, sometimes one lattice step outside
    px = st.integers(-1, L * w + 1)
    py = st.integers(-1, L * h + 1)
    pt = st.tuples(px, py)
    n = n_segments if n_segments is not None else draw(st.integers(1, 12))
    segs = draw(st.lists(st.tuples(pt, st.one_of(pt, st.just(None))), min_size=n, max_size=n))
    # None as second endpoint: an axis-parallel segment or a point from the first one
    out = []
    for a, b in segs:
        if b is None:
            k = draw(st.integers(0, 2))
            b = (a[0], draw(py)) if k == 0 else (draw(px), a[1]) if k == 1 else a
        out.append((a, b))
    return occ, L, out


# =========================================================================== segment rule: properties
@SETTINGS
@given(lattice_case())
def test_segment_free_numpy_matches_exact_oracle(case):
    occ, L, segs = case
    idx = GridIndex.build(occ)
    a = np.array([s[0] for s in segs], float) / L
    b = np.array([s[1] for s in segs], float) / L
    got = segment_free(idx, a, b)
    assert got.shape == (len(segs),)
    for k, (sa, sb) in enumerate(segs):
        want = oracle_segment_free(occ, sa, sb, L)
        assert bool(got[k]) == want, (occ.astype(int), a[k], b[k], want)


_JAX_SHAPES = [(1, 1), (2, 5), (5, 3), (8, 8)]   # few shapes: one compilation each


@pytest.fixture(scope="module")
def jax_segment_free():
    return jax.jit(jax.vmap(lambda i, a, b: segment_free(i, a, b, xp=jnp), in_axes=(None, 0, 0)))


@settings(max_examples=80, deadline=None, suppress_health_check=list(HealthCheck))
@given(lattice_case(n_segments=16, shapes=_JAX_SHAPES))
def test_segment_free_jax_float32_matches_exact_oracle(jax_segment_free, case):
    occ, L, segs = case
    idx = GridIndex.build(occ).to_jax()
    a = jnp.asarray(np.array([s[0] for s in segs], np.float32) / L)
    b = jnp.asarray(np.array([s[1] for s in segs], np.float32) / L)
    assert a.dtype == jnp.float32
    got = np.asarray(jax_segment_free(idx, a, b))
    for k, (sa, sb) in enumerate(segs):
        want = oracle_segment_free(occ, sa, sb, L)
        assert bool(got[k]) == want, (occ.astype(int), a[k], b[k], want)


@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
@given(grids(), st.integers(0, 2**32 - 1))
def test_segment_free_random_float_endpoints(occ, seed):
    rng = np.random.default_rng(seed)
    h, w = occ.shape
    a = rng.random((8, 2)) * [w, h]
    b = rng.random((8, 2)) * [w, h]
    got = segment_free(GridIndex.build(occ), a, b)
    checked = 0
    for k in range(len(a)):
        if _float_case_is_ambiguous(occ, a[k], b[k]):
            continue
        checked += 1
        assert bool(got[k]) == _float_oracle(occ, a[k], b[k]), (occ.astype(int), a[k], b[k])
    assert checked >= 1


def test_segment_free_random_float_endpoints_are_rarely_filtered():
    rng = np.random.default_rng(0)
    occ = rng.random((6, 7)) < 0.3
    ab = rng.random((200, 2, 2)) * [7, 6]
    assert sum(_float_case_is_ambiguous(occ, a, b) for a, b in ab) < 5


# =========================================================================== batching
def test_segment_free_batched_equals_loop():
    rng = np.random.default_rng(1)
    occ = rng.random((9, 11)) < 0.3
    idx = GridIndex.build(occ)
    a = np.round(rng.random((300, 2)) * [11, 9] * 2) / 2     # half-lattice: many exact cases
    b = np.round(rng.random((300, 2)) * [11, 9] * 2) / 2
    b[:40, 0] = a[:40, 0]                                    # vertical
    b[40:80, 1] = a[40:80, 1]                                # horizontal
    b[80:90] = a[80:90]                                      # points
    batched = segment_free(idx, a, b)
    loop = np.array([bool(segment_free(idx, a[k], b[k])) for k in range(len(a))])
    assert batched.shape == (300,)
    np.testing.assert_array_equal(batched, loop)
    assert 0 < loop.sum() < len(loop)
    # broadcasting (N, 1, 2) against (1, M, 2)
    cross = segment_free(idx, a[:20, None, :], b[None, :30, :])
    assert cross.shape == (20, 30)
    for i in range(20):
        for j in range(30):
            assert cross[i, j] == segment_free(idx, a[i], b[j])
    # the same through jax.jit on the whole batch (no vmap) in float32
    jidx = idx.to_jax()
    jgot = jax.jit(lambda i, p, q: segment_free(i, p, q, xp=jnp))(
        jidx, jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32))
    np.testing.assert_array_equal(np.asarray(jgot), loop)


# =========================================================================== hand cases
def _occ(h, w, cells):
    occ = np.zeros((h, w), bool)
    for x, y in cells:
        occ[y, x] = True
    return occ


# jitted (one compile per map shape): op-by-op dispatch of the same code took seconds per case
_jax_segment_free = jax.jit(lambda i, p, q: segment_free(i, p, q, xp=jnp))


def _free(occ, a, b):
    """numpy float64 answer, checked against the jax float32 one and the oracle on quarter lattice."""
    idx = GridIndex.build(occ)
    got = bool(segment_free(idx, np.array(a, float), np.array(b, float)))
    jgot = bool(_jax_segment_free(idx.to_jax(), jnp.array(a, jnp.float32),
                                  jnp.array(b, jnp.float32)))
    assert got == jgot, (a, b)
    qa = tuple(int(round(4 * v)) for v in a)
    qb = tuple(int(round(4 * v)) for v in b)
    if np.allclose(np.array(qa) / 4, a) and np.allclose(np.array(qb) / 4, b):
        assert got == oracle_segment_free(occ, qa, qb, 4), (a, b)
    return got


def test_diagonal_pinch_is_blocked():
    occ = _occ(4, 4, [(1, 1), (2, 2)])         # diagonal neighbours touching at vertex (2, 2)
    assert not _free(occ, (1, 3), (3, 1))       # squeezes through the vertex
    assert not _free(occ, (1.5, 2.5), (2.5, 1.5))
    assert not _free(occ, (2, 2), (1, 3))       # ends on the pinch vertex
    assert not _free(occ, (1, 3), (2, 2))
    assert not _free(occ, (2, 2), (2, 2))       # a point on the pinch vertex
    assert _free(occ, (1, 3), (1.5, 2.5))       # stops before the vertex
    other = _occ(4, 4, [(2, 1), (1, 2)])        # the other diagonal
    assert not _free(other, (1, 1), (3, 3))
    assert not _free(other, (2, 0), (2, 4))     # vertical line through the pinch vertex
    assert not _free(other, (0, 2), (4, 2))     # horizontal line through it


def test_passing_single_blocked_corner_is_free():
    occ = _occ(3, 3, [(1, 1)])
    assert _free(occ, (0, 2), (2, 0))           # through its corner (1, 1)
    assert _free(occ, (0.5, 0.5), (1, 1))       # ends on its corner
    assert _free(occ, (1, 1), (2.5, 0.25))      # starts on its corner, goes away
    assert not _free(occ, (0.5, 3), (3, 0.5))   # x + y = 3.5 cuts through it
    assert _free(occ, (1, 1), (1, 1))           # a point on its corner
    assert _free(occ, (0, 1), (0, 1))
    assert not _free(occ, (0, 0), (2, 2))       # through the cell
    assert not _free(occ, (1.5, 1.5), (1.5, 1.5))   # a point inside it
    assert not _free(occ, (0.5, 0.5), (1.25, 1.5))


def test_running_along_edges():
    # NB: where a wall meets the map border, its corners on the border are pinch vertices
    # (the border ring is blocked), so the segments below stop short of the border.
    wall = _occ(4, 4, [(1, y) for y in range(4)])         # column x = 1 blocked
    assert _free(wall, (1, 0.5), (1, 3.5))                # along its left side (x=0 free)
    assert not _free(wall, (1, 0), (1, 3.5))              # (1, 0): wall corner meets the border
    assert _free(wall, (2, 0.5), (2, 3.5))                # along its right side
    assert _free(wall, (1, 1), (1, 1.5))
    thick = _occ(4, 4, [(0, y) for y in range(4)] + [(1, y) for y in range(4)])
    assert not _free(thick, (1, 0), (1, 4))               # between two blocked columns
    assert not _free(thick, (1, 1.5), (1, 2.5))
    assert not _free(thick, (1, 2), (1, 3))
    assert _free(thick, (2, 0.5), (2, 3.5))               # right side of the thick wall
    # a partial double wall: column 1 rows 1..4, plus (0, 3): both sides blocked in row 3 only
    part = _occ(6, 4, [(1, 1), (1, 2), (1, 3), (1, 4), (0, 3)])
    assert _free(part, (1, 0.5), (1, 2.5))
    assert not _free(part, (1, 0.5), (1, 3))              # (1, 3): pinch of (1, 2) and (0, 3)
    assert not _free(part, (1, 3.25), (1, 3.75))          # between (0, 3) and (1, 3)
    assert _free(part, (1, 4.5), (1, 5.5))
    # the same horizontally
    row = _occ(4, 5, [(x, 2) for x in range(5)])
    assert _free(row, (0.5, 2), (4.5, 2))
    assert _free(row, (0.5, 3), (4.5, 3))
    rows = _occ(4, 5, [(x, 2) for x in range(5)] + [(x, 1) for x in range(5)])
    assert not _free(rows, (0.5, 2), (4.5, 2))
    assert not _free(rows, (3.25, 2), (3.75, 2))
    assert _free(rows, (0.5, 3), (4.5, 3))


def test_points_on_edges_between_two_blocked_cells():
    """A point inside a wall (on an edge with blocked cells on both sides) is not free, whatever
    the edge's orientation."""
    vertical_wall = _occ(3, 3, [(0, 1), (1, 1)])          # edge x = 1 between them, y in [1, 2]
    assert not _free(vertical_wall, (1, 1.5), (1, 1.5))
    horizontal_wall = _occ(3, 3, [(1, 0), (1, 1)])        # edge y = 1 between them, x in [1, 2]
    assert not _free(horizontal_wall, (1.5, 1), (1.5, 1))
    # on the map border next to a blocked cell (the outside counts as blocked)
    border = _occ(3, 3, [(1, 0), (0, 1)])
    assert not _free(border, (1.5, 0), (1.5, 0))
    assert not _free(border, (0, 1.5), (0, 1.5))
    assert _free(border, (2.5, 0), (2.5, 0))
    assert _free(border, (0, 2.5), (0, 2.5))


def test_map_border():
    occ = _occ(3, 4, [])
    assert _free(occ, (0.5, 0), (3.5, 0))        # along the bottom border
    assert _free(occ, (1, 0), (3, 0))
    assert _free(occ, (0, 0.5), (0, 2.5))
    assert _free(occ, (4, 2.5), (4, 0.5))
    assert _free(occ, (0.5, 3), (3.5, 3))
    assert _free(occ, (0, 1), (4, 2))
    assert _free(occ, (2, 0), (2, 0))
    # The map's corners are pinch vertices of the blocked border ring (e.g. at (0, 0) the cells
    # (0, -1) and (-1, 0) touch diagonally): by the rule, a segment may not end there.
    assert not _free(occ, (0, 0), (4, 0))
    assert not _free(occ, (0, 0), (4, 3))
    assert not _free(occ, (4, 3), (4, 3))
    side = _occ(3, 4, [(2, 0)])                   # blocked cell on the bottom border
    assert not _free(side, (0.5, 0), (3.5, 0))   # runs between it and the outside
    assert _free(side, (0.5, 0), (1.5, 0))
    assert not _free(side, (0.5, 0), (2, 0))     # (2, 0): its corner meets the outside ring
    assert _free(side, (0, 1), (1, 0))
    assert _free(side, (3.25, 0), (3.75, 0))
    assert _free(side, (2, 1), (3, 1))           # along its top edge


def test_leaving_the_map():
    occ = _occ(3, 3, [])
    assert not _free(occ, (0.5, 0.5), (3.5, 0.5))
    assert not _free(occ, (-0.25, 1), (1, 1))
    assert not _free(occ, (1, 1), (1, 3.25))
    assert not _free(occ, (-1, -1), (-1, -1))
    assert not _free(occ, (4, 1), (5, 1))
    assert _free(occ, (3, 2.5), (0.5, 0))


def test_vertical_horizontal_and_point_segments():
    occ = _occ(5, 5, [(2, 2)])
    assert not _free(occ, (2.5, 0.5), (2.5, 4.5))   # vertical through the cell
    assert _free(occ, (2.5, 0.5), (2.5, 2))         # stops on its bottom edge
    assert _free(occ, (2.5, 3), (2.5, 4.5))
    assert not _free(occ, (2.5, 1.5), (2.5, 2.25))
    assert not _free(occ, (0.5, 2.5), (4.5, 2.5))   # horizontal through it
    assert _free(occ, (0.5, 2.5), (2, 2.5))
    assert _free(occ, (3, 2.5), (4.5, 2.5))
    assert _free(occ, (0.5, 2), (4.5, 2))           # along its bottom edge
    assert _free(occ, (3, 0), (3, 5))               # along its right edge
    assert _free(occ, (0.5, 0.5), (0.5, 0.5))       # points
    assert not _free(occ, (2.5, 2.5), (2.5, 2.5))
    assert _free(occ, (2, 2.5), (2, 2.5))           # on its edge (one side blocked)
    assert _free(occ, (2.5, 3), (2.5, 3))


def test_float_eps_tolerance():
    occ = _occ(3, 3, [(1, 1)])
    idx = GridIndex.build(occ)
    # grazing the cell's edge by less than eps is touching, not entering
    assert segment_free(idx, np.array([0.5, 1.0 + 1e-12]), np.array([2.5, 1.0 - 1e-12]))
    assert not segment_free(idx, np.array([0.5, 1.001]), np.array([2.5, 1.001]))


# =========================================================================== polyline_free
def test_polyline_free_with_and_without_mask():
    occ = _occ(4, 4, [(1, 1), (2, 2)])
    idx = GridIndex.build(occ)
    good = np.array([[0.5, 0.5], [3.5, 0.5], [3.5, 3.5]])
    bad = np.array([[0.5, 0.5], [0.5, 3.5], [3.5, 0.5]])        # last segment through the pinch
    assert polyline_free(idx, good)
    assert not polyline_free(idx, bad)
    batch = np.stack([good, bad])
    np.testing.assert_array_equal(polyline_free(idx, batch), [True, False])
    # mask: the bad segment of `bad` does not count
    np.testing.assert_array_equal(polyline_free(idx, batch, mask=[[True, True], [True, False]]),
                                  [True, True])
    np.testing.assert_array_equal(polyline_free(idx, batch, mask=[[False, False], [False, True]]),
                                  [True, False])
    # padded fixed-size paths: garbage after the last valid point, masked out (jax, jit)
    padded = np.concatenate([good, [[2.0, 2.0]]], 0)      # last segment ends on the pinch
    jf = jax.jit(lambda i, p, m: polyline_free(i, p, mask=m, xp=jnp))
    jidx = idx.to_jax()
    jp = jnp.asarray(padded, jnp.float32)
    assert not bool(jf(jidx, jp, jnp.array([True, True, True])))
    assert bool(jf(jidx, jp, jnp.array([True, True, False])))
    assert not bool(polyline_free(idx, padded))
    assert bool(polyline_free(idx, padded, mask=[True, True, False]))


# =========================================================================== clearance
@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(grids(), st.integers(0, 2**32 - 1), st.integers(1, 4))
def test_path_clearance_matches_dense_sampling(occ, seed, n_points):
    rng = np.random.default_rng(seed)
    h, w = occ.shape
    pts = rng.random((n_points, 2)) * [w, h]
    if n_points > 1 and rng.random() < 0.3:
        pts = np.round(pts * 2) / 2                              # exact touching cases
    exact = path_clearance(occ, pts)
    if n_points == 1:
        samples, gap = pts, 0.0
    else:
        t = np.linspace(0, 1, 2001)[:, None]
        samples = np.concatenate([a + t * (b - a) for a, b in zip(pts[:-1], pts[1:])])
        gap = max(np.hypot(*(b - a)) for a, b in zip(pts[:-1], pts[1:])) / 2000
    brute = _brute_clearance(occ, samples).min()
    assert exact <= brute + 1e-9
    assert brute <= exact + gap / 2 + 1e-9


def test_path_clearance_hand_cases():
    occ = _occ(5, 5, [(2, 2)])
    assert path_clearance(occ, [[2.5, 0.5]]) == pytest.approx(0.5)        # nearest: the border
    assert path_clearance(occ, [[1.5, 1.5]]) == pytest.approx(math.sqrt(0.5))
    assert path_clearance(occ, [[1.0, 2.5], [1.0, 2.5]]) == pytest.approx(1.0)
    assert path_clearance(occ, [[0.5, 2.5], [4.5, 2.5]]) == 0.0           # through the cell
    assert path_clearance(occ, [[1.5, 2.5], [1.5, 3.5]]) == pytest.approx(0.5)
    assert path_clearance(occ, [[1.5, 3.5], [1.75, 3.25]]) == pytest.approx(math.hypot(.25, .25))
    assert path_clearance(occ, [[2, 1], [3, 1]]) == pytest.approx(1.0)
    # the outside of the map is blocked, however far out the path goes
    assert path_clearance(occ, [[2.5, 0.5], [2.5, -0.5]]) == 0.0
    assert path_clearance(occ, [[-3.0, 2.5]]) == 0.0
    assert path_clearance(occ, [[2.5, 8.0], [2.5, 9.0]]) == 0.0


@pytest.mark.parametrize("seed", range(6))
def test_segments_clearance_is_path_clearance_of_each_segment(seed):
    """Many segments at once equal one :func:`path_clearance` call per segment: exactly without
    ``limit``; with it, exactly wherever the clearance is at most the limit, and above it elsewhere."""
    rng = np.random.default_rng(seed)
    h, w = rng.integers(4, 20, 2)
    occ = rng.random((h, w)) < 0.25
    a = rng.random((50, 2)) * [w + 1, h + 1] - 0.5          # some ends outside the map
    b = rng.random((50, 2)) * [w + 1, h + 1] - 0.5
    if seed % 2:
        a, b = np.round(a * 2) / 2, np.round(b * 2) / 2      # on cell edges and corners
    exact = np.array([path_clearance(occ, np.stack([p, q])) for p, q in zip(a, b)])
    np.testing.assert_array_equal(segments_clearance(occ, a, b), exact)
    for limit in (0.0, 0.3, 0.6, 2.0):
        got = segments_clearance(occ, a, b, limit=limit)
        near = exact <= limit
        np.testing.assert_array_equal(got[near], exact[near])
        assert (got[~near] > limit).all()


# =========================================================================== inflate_occupancy
def _brute_inflate(occ: np.ndarray, r: float) -> np.ndarray:
    h, w = occ.shape
    out = occ.copy()
    if r <= 0:
        return out
    for y in range(h):
        for x in range(w):
            cx, cy = x + 0.5, y + 0.5
            if min(cx, w - cx, cy, h - cy) < r:           # the outside of the map
                out[y, x] = True
                continue
            for by in range(h):
                for bx in range(w):
                    if occ[by, bx]:
                        gx = max(bx - cx, 0.0, cx - (bx + 1))
                        gy = max(by - cy, 0.0, cy - (by + 1))
                        if math.hypot(gx, gy) < r:
                            out[y, x] = True
    return out


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(grids(), st.sampled_from([0.0, 0.3, 0.5, 0.6, math.sqrt(0.5), 0.75, 1.0, 1.2, 1.5,
                                 math.hypot(0.5, 1.5), 2.0, 2.3, 3.5]))
def test_inflate_occupancy_matches_brute_force(occ, radius):
    big = np.zeros((occ.shape[0] + 6, occ.shape[1] + 6), bool)   # room for the radius to act
    big[3:-3, 3:-3] = occ
    for grid in (occ, big):
        got = inflate_occupancy(grid, radius)
        assert got.dtype == bool and got.shape == grid.shape
        np.testing.assert_array_equal(got, _brute_inflate(grid, radius))


def test_inflate_occupancy_hand_cases():
    occ = _occ(7, 7, [(3, 3)])
    np.testing.assert_array_equal(inflate_occupancy(occ, 0.0), occ)
    r05 = inflate_occupancy(occ, 0.5)               # neighbours' centres are at exactly 0.5
    np.testing.assert_array_equal(r05, occ)
    r051 = inflate_occupancy(occ, 0.51)
    assert r051[3, 2] and r051[2, 3] and not r051[2, 2]
    assert r051[0, 3] and not r051[1, 3]             # the map border, distance 0.5
    r075 = inflate_occupancy(occ, 0.75)
    assert r075[2, 2] and not r075[3, 1]


# =========================================================================== clearance field
@pytest.mark.parametrize("s", [1, 2, 4])
def test_clearance_field_at_samples_and_random_points(s):
    rng = np.random.default_rng(s)
    occ = rng.random((9, 12)) < 0.2
    field = clearance_field(occ, s)
    assert field.shape == (9 * s, 12 * s)
    # at the sample points: never below the exact clearance, over by less than 0.5 / s
    v, u = np.mgrid[0:9 * s, 0:12 * s]
    xy = np.stack([(u.ravel() + 0.5) / s, (v.ravel() + 0.5) / s], 1)
    true = _brute_clearance(occ, xy)
    err = field.ravel() - true
    assert err.min() >= -1e-12
    assert err.max() < 0.5 / s
    np.testing.assert_allclose(sample_field(field, s, xy), field.ravel(), atol=1e-12)
    # At random points the lookup is a bilinear interpolation of the samples. The 0.5 / s bound of
    # the docstring is for the samples only; in between, with c_i the (up to 4) samples used and w_i
    # their weights, |interp - true| <= sum_i w_i (|c_i - p| + over_i) because the true clearance
    # is 1-Lipschitz; sum_i w_i |c_i - p| <= sqrt(0.5) / s (also where the border clamps), and
    # 0 <= over_i < 0.5 / s. Measured: -0.6 / s .. +0.5 / s.
    p = rng.random((3000, 2)) * [12, 9]
    p[:200] = np.round(p[:200] * s) / s                     # on sample-cell corners
    p[200:400, 0] = rng.random(200) * 0.5 / s                # next to the map border
    p[400:600, 1] = 9 - rng.random(200) * 0.5 / s
    got = sample_field(field, s, p)
    exact = np.array([path_clearance(occ, q[None]) for q in p])
    np.testing.assert_allclose(exact, _brute_clearance(occ, p), atol=1e-12)
    err = got - exact
    assert err.min() >= -math.sqrt(0.5) / s - 1e-12
    assert err.max() <= (math.sqrt(0.5) + 0.5) / s + 1e-12
    # within half a sample of the map border there is no sample further out: the lookup clamps
    # to the outermost samples (constant extension), so it is continuous across x = 0.5 / s
    def at(x, y):
        return sample_field(field, s, np.stack(np.broadcast_arrays(x, y), -1))

    ys, xs = rng.random(50) * 9, rng.random(50) * 12
    for lo, hi in [(0.0, 0.5 / s), (0.5 / s - 1e-9, 0.5 / s)]:
        np.testing.assert_allclose(at(lo, ys), at(hi, ys), atol=1e-8)          # left border
        np.testing.assert_allclose(at(xs, lo), at(xs, hi), atol=1e-8)          # bottom border
        np.testing.assert_allclose(at(12 - lo, ys), at(12 - hi, ys), atol=1e-8)  # right
        np.testing.assert_allclose(at(xs, 9 - lo), at(xs, 9 - hi), atol=1e-8)    # top
    # continuous everywhere inside (no jumps at sample lines)
    q = rng.random((500, 2)) * [12, 9]
    q[:, 0] = (np.floor(q[:, 0] * s) + 0.5) / s            # on a sample column
    for dx in (1e-9, -1e-9):
        np.testing.assert_allclose(sample_field(field, s, q + [dx, 0]), sample_field(field, s, q),
                                   atol=1e-7)
    # inside blocked cells (deeper than half a sample): exactly 0
    cell = np.minimum(np.floor(p).astype(int), [11, 8])
    inside = occ[cell[:, 1], cell[:, 0]]
    frac = p - np.floor(p)
    deep = inside & np.all((frac >= 0.5 / s) & (frac <= 1 - 0.5 / s), axis=1)
    assert deep.any() or s == 1
    np.testing.assert_array_equal(got[deep], 0.0)
    # outside the map: 0
    np.testing.assert_array_equal(sample_field(field, s, [[-0.1, 1], [12.1, 1], [1, -1], [1, 9.5]]),
                                  0.0)
    # jitted jax agrees with numpy
    jf = jax.jit(lambda f, q: sample_field(f, s, q, xp=jnp))
    jgot = np.asarray(jf(jnp.asarray(field, jnp.float32), jnp.asarray(p, jnp.float32)))
    np.testing.assert_allclose(jgot, got, atol=1e-4)


def test_clearance_field_rejects_bad_samples_per_cell():
    with pytest.raises(ValueError):
        clearance_field(np.zeros((2, 2), bool), 0)
