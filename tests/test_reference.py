"""Exact reference planners: astar (8-connected, MovingAI rule) and anyangle (radius 0 and r)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ghho_jax.errors import InputError
from ghho_jax.geometry import (GridIndex, _blocked_squares, _segment_square_distance,
                               path_clearance, polyline_free, segment_free)
from ghho_jax.maps import GridMap, load_map, read_scen
from ghho_jax.metrics import count_turns, path_length
from ghho_jax.planning import get_planner, planners
from ghho_jax.reference import anyangle, astar, convex_corners, solve_anyangle
from ghho_jax.reference.anyangle import (_arc_near_distance, _pair_segment_square_distance,
                                         _segment_near_distance, _SegmentTester)

DATA = Path(__file__).parent / "data"
MAPS = {  # map name -> take every k-th .scen line (>= 200 lines in total)
    "maze-32-32-4": 3,
    "random-32-32-10": 7,
    "room-32-32-4": 5,
    "warehouse-10-20-10-2-1": 15,
}


@pytest.fixture(scope="module")
def movingai():
    return {name: (load_map(DATA / f"{name}.map"), read_scen(DATA / f"{name}.scen"))
            for name in MAPS}


def random_map(rng, h, w, density):
    occ = rng.random((h, w)) < density
    free = np.argwhere(~occ)
    if len(free) < 2:
        return None
    a, b = rng.choice(len(free), 2, replace=False)
    (sy, sx), (gy, gx) = free[a], free[b]
    return occ, (int(sx), int(sy)), (int(gx), int(gy))


def dijkstra_len(n, u, v, w, s, t):
    if len(u) == 0:
        return math.inf
    g = coo_matrix((np.maximum(w, 1e-300), (u, v)), shape=(n, n)).tocsr()
    return float(dijkstra(g, directed=False, indices=s)[t])


def brute_anyangle0(occ, s, g):
    """Independent radius-0 check: visibility graph over ALL grid vertices + start/goal, all pairs,
    no pruning."""
    h, w = occ.shape
    vy, vx = np.mgrid[0:h + 1, 0:w + 1]
    pts = np.vstack([np.stack([vx.ravel(), vy.ravel()], 1).astype(float),
                     np.array(s, float) + 0.5, np.array(g, float) + 0.5])
    n = len(pts)
    iu, ju = np.triu_indices(n, 1)
    ok = segment_free(GridIndex.build(occ), pts[iu], pts[ju])
    iu, ju = iu[ok], ju[ok]
    return dijkstra_len(n, iu, ju, np.hypot(*(pts[ju] - pts[iu]).T), n - 2, n - 1)


def point_square_distance(p, lo):
    """Exact distances (N, C) from points to unit squares with lower-left corners ``lo``."""
    q = np.maximum(np.maximum(lo[None] - p[:, None], p[:, None] - lo[None] - 1.0), 0.0)
    return np.hypot(q[..., 0], q[..., 1])


def brute_radius(occ, s, g, r, nang=36):
    """Independent radius-r upper bound: points on circumscribed polygons (radius r / cos(pi/nang))
    around EVERY grid vertex plus start/goal, all pairs whose exact clearance (all blocked squares,
    geometry._segment_square_distance) is >= r. Every graph path is feasible, so its length is an
    upper bound on the exact optimum, converging to it as nang grows."""
    h, w = occ.shape
    half = math.pi / nang
    big = (r + 1e-9) / math.cos(half)    # chords keep clearance r + 1e-9 > r despite rounding
    vy, vx = np.mgrid[0:h + 1, 0:w + 1]
    ang = 2 * half * np.arange(nang)
    cx = vx.ravel()[:, None] + big * np.cos(ang)
    cy = vy.ravel()[:, None] + big * np.sin(ang)
    pts = np.stack([cx.ravel(), cy.ravel()], 1)
    inside = (pts[:, 0] >= 0) & (pts[:, 0] <= w) & (pts[:, 1] >= 0) & (pts[:, 1] <= h)
    pts = pts[inside]
    sq = _blocked_squares(occ)
    # keep points with clearance in [r, r + 0.02]: an optimal path bends only where its clearance
    # constraint is active, and any subset of points still gives an upper bound
    dist = point_square_distance(pts, sq).min(1)
    clear = (dist >= r) & (dist <= r + 0.02)
    pts = np.vstack([pts[clear], np.array(s, float) + 0.5, np.array(g, float) + 0.5])
    n = len(pts)
    iu, ju = np.triu_indices(n, 1)
    # clearance >= r > 0 implies the radius-0 segment rule: a cheap necessary pre-filter
    pre = segment_free(GridIndex.build(occ), pts[iu], pts[ju])
    iu, ju = iu[pre], ju[pre]
    # a sample point closer than r rejects a pair for sure (cheap); survivors get the exact test
    t = np.linspace(0.0, 1.0, 9)
    keep = np.zeros(len(iu), bool)
    for k in range(0, len(iu), 4000):
        a, b = pts[iu[k:k + 4000]], pts[ju[k:k + 4000]]
        samples = (a[:, None] + t[None, :, None] * (b - a)[:, None]).reshape(-1, 2)
        ok = (point_square_distance(samples, sq).min(1) >= r).reshape(len(a), -1).all(1)
        idx = np.nonzero(ok)[0]
        ok[idx] = _segment_square_distance(a[idx], b[idx], sq).min(1) >= r
        keep[k:k + 4000] = ok
    iu, ju = iu[keep], ju[keep]
    return dijkstra_len(n, iu, ju, np.hypot(*(pts[ju] - pts[iu]).T), n - 2, n - 1)


# --------------------------------------------------------------------------- astar
def test_astar_matches_movingai_optimal_lengths(movingai):
    checked = 0
    for name, k in MAPS.items():
        grid_map, entries = movingai[name]
        for e in entries[::k]:
            path, length = astar(grid_map.occupancy, e.start, e.goal)
            assert path is not None
            assert abs(length - e.optimal_length) < 1e-6, (name, e)
            assert np.allclose(path[0], np.array(e.start) + 0.5)
            assert np.allclose(path[-1], np.array(e.goal) + 0.5)
            cells = (path - 0.5).astype(int)
            assert not grid_map.occupancy[cells[:, 1], cells[:, 0]].any()
            steps = np.abs(np.diff(cells, axis=0))
            assert steps.max() == 1
            diag = np.nonzero(steps.sum(1) == 2)[0]   # no corner cutting
            for i in diag:
                (x0, y0), (x1, y1) = cells[i], cells[i + 1]
                assert not grid_map.occupancy[y0, x1] and not grid_map.occupancy[y1, x0]
            assert abs(path_length(path) - length) < 1e-9
            checked += 1
    assert checked >= 200


def test_astar_no_corner_cutting_and_trivial_cases():
    occ = np.zeros((2, 2), bool)
    occ[0, 1] = True                      # (1, 0) blocked: diagonal (0,0)->(1,1) is cut
    path, length = astar(occ, (0, 0), (1, 1))
    assert length == pytest.approx(2.0)
    assert len(path) == 3
    path, length = astar(np.zeros((3, 3), bool), (0, 0), (2, 2))
    assert length == pytest.approx(2 * math.sqrt(2))
    path, length = astar(np.zeros((3, 3), bool), (1, 1), (1, 1))
    assert length == 0.0 and path.shape == (1, 2)


def test_unreachable_returns_none_and_failed_planresult():
    occ = np.zeros((5, 5), bool)
    occ[:, 2] = True
    assert astar(occ, (0, 0), (4, 4)) == (None, math.inf)
    assert anyangle(occ, (0, 0), (4, 4)) == (None, math.inf)
    assert anyangle(occ, (0, 0), (4, 4), 0.3) == (None, math.inf)
    gm = GridMap(occ, resolution=0.5)
    for algo in ("astar", "anyangle"):
        res = get_planner(algo)(gm, (0, 0), (4, 4), seeds=[0, 1], config={})
        assert len(res) == 2
        assert all(not r.success and r.reason == "unreachable" and len(r.path) == 0 for r in res)
        assert all(math.isinf(r.length) for r in res)


def test_bad_inputs_raise_input_error():
    occ = np.zeros((4, 4), bool)
    occ[1, 1] = True
    for fn in (astar, anyangle):
        with pytest.raises(InputError, match="start"):
            fn(occ, (1, 1), (3, 3))                   # blocked
        with pytest.raises(InputError, match="goal"):
            fn(occ, (0, 0), (4, 0))                   # outside
        with pytest.raises(InputError, match="start"):
            fn(occ, (0.5, 0), (3, 3))                 # not integer
        with pytest.raises(InputError, match="occupancy"):
            fn(np.zeros(4, bool), (0, 0), (1, 0))
    for bad in (-0.1, float("nan"), "x"):
        with pytest.raises(InputError, match="radius"):
            anyangle(occ, (0, 0), (3, 3), bad)
    gm = GridMap(occ)
    with pytest.raises(InputError, match="config"):
        get_planner("astar")(gm, (0, 0), (3, 3), seeds=[0], config={"radius_m": 1})
    with pytest.raises(InputError, match="config"):
        get_planner("anyangle")(gm, (0, 0), (3, 3), seeds=[0], config={"radius": 1})
    with pytest.raises(InputError, match="radius_m"):
        get_planner("anyangle")(gm, (0, 0), (3, 3), seeds=[0], config={"radius_m": -1})


def test_registered_planners_report_metres_and_turns():
    assert {"astar", "anyangle"} <= set(planners())
    occ = np.zeros((5, 5), bool)
    occ[2, 2] = True
    gm = GridMap(occ, resolution=0.1)
    (ra,) = get_planner("astar")(gm, (0, 2), (4, 2), seeds=[7], config={})
    path, cells = astar(occ, (0, 2), (4, 2))
    assert ra.success and ra.seed == 7 and ra.reason is None and ra.algo == "astar"
    assert ra.length == pytest.approx(cells * 0.1)
    assert ra.turns == count_turns(ra.path) and ra.time_s > 0
    res = get_planner("anyangle")(gm, (0, 2), (4, 2), seeds=[1, 2], config={})
    assert [r.seed for r in res] == [1, 2]
    assert res[0].length == pytest.approx((2 * math.sqrt(2.5) + 1) * 0.1)
    assert res[0].turns == 2 and res[0].extra["corners"] == 4
    (rr,) = get_planner("anyangle")(gm, (0, 2), (4, 2), seeds=[0], config={"radius_m": 0.03})
    assert rr.success and rr.length > res[0].length
    assert path_clearance(occ, rr.path) >= 0.3 - 1e-6
    (rf,) = get_planner("anyangle")(gm, (0, 2), (4, 2), seeds=[0], config={"radius_m": 0.06})
    assert not rf.success and "clearance < radius" in rf.reason


# --------------------------------------------------------------------------- anyangle, radius 0
def test_anyangle_hand_made_cases():
    # empty map: the straight line
    path, length = anyangle(np.zeros((6, 9), bool), (0, 0), (8, 5))
    assert len(path) == 2 and length == pytest.approx(math.hypot(8, 5), abs=1e-12)
    # one blocked cell between start and goal: over (or under) its two corners
    occ = np.zeros((3, 5), bool)
    occ[1, 2] = True
    path, length = anyangle(occ, (0, 1), (4, 1))
    assert length == pytest.approx(2 * math.hypot(1.5, 0.5) + 1, abs=1e-12)
    mids = {tuple(p) for p in path[1:-1]}
    assert mids in ({(2.0, 2.0), (3.0, 2.0)}, {(2.0, 1.0), (3.0, 1.0)})
    # diagonal pinch: (1,2) and (2,1) touch at vertex (2,2); the straight line (1,1)->(2,2)
    # passes through it, so the path must wrap one of the two cells: sqrt(2)/2 + 1 + 1 + sqrt(2)/2
    occ = np.zeros((4, 4), bool)
    occ[2, 1] = occ[1, 2] = True
    path, length = anyangle(occ, (1, 1), (2, 2))
    assert length == pytest.approx(2 + math.sqrt(2), abs=1e-12)
    assert not np.any(np.all(np.isclose(path, 2.0), axis=1))
    assert bool(polyline_free(GridIndex.build(occ), path))
    # running along a wall (edges blocked on one side only) is allowed: (0,1) -> (5,1) around a
    # wall in row 1, columns 1..4, via its two corners and its whole top (or bottom) side
    occ = np.zeros((3, 6), bool)
    occ[1, 1:5] = True
    path, length = anyangle(occ, (0, 1), (5, 1))
    assert length == pytest.approx(math.sqrt(2) + 4, abs=1e-12)
    assert len(path) == 4 and path[1][1] == path[2][1] and abs(path[2][0] - path[1][0]) == 4


def test_convex_corners():
    occ = np.zeros((3, 3), bool)
    occ[1, 1] = True
    xy, quad = convex_corners(occ)
    got = {(tuple(p), tuple(q)) for p, q in zip(xy.astype(int).tolist(), quad.tolist())}
    assert got == {((1, 1), (1, 1)), ((2, 1), (-1, 1)), ((1, 2), (1, -1)), ((2, 2), (-1, -1))}
    occ[2, 2] = True                        # pinch at (2, 2): not a corner any more
    xy, _ = convex_corners(occ)
    assert (2, 2) not in {tuple(p) for p in xy.astype(int).tolist()}
    assert len(convex_corners(np.zeros((4, 4), bool))[0]) == 0   # border vertices never count


def test_anyangle_equals_all_vertex_visibility_graph_on_random_maps():
    rng = np.random.default_rng(1234)
    done = 0
    while done < 30:
        h, w = rng.integers(8, 13, size=2)
        case = random_map(rng, int(h), int(w), rng.uniform(0.15, 0.4))
        if case is None:
            continue
        occ, s, g = case
        path, length = anyangle(occ, s, g)
        expect = brute_anyangle0(occ, s, g)
        if math.isinf(expect):
            assert path is None and math.isinf(length)
        else:
            assert abs(length - expect) < 1e-9, (occ.astype(int), s, g, length, expect)
            assert bool(polyline_free(GridIndex.build(occ), path))
            assert abs(path_length(path) - length) < 1e-9
        done += 1


def test_anyangle_bounded_by_astar_and_straight_line(movingai):
    for name, (grid_map, entries) in movingai.items():
        occ = grid_map.occupancy
        index = GridIndex.build(occ)
        for e in entries[:: max(1, len(entries) // 4)]:
            path, length = anyangle(occ, e.start, e.goal)
            straight = math.dist(e.start, e.goal)
            assert straight - 1e-9 <= length <= e.optimal_length + 1e-9
            assert bool(polyline_free(index, path))
            assert np.allclose(path[[0, -1]], np.array([e.start, e.goal]) + 0.5)
            assert abs(path_length(path) - length) < 1e-9


# --------------------------------------------------------------------------- exact clearance parts
def test_segment_tester_equals_segment_free():
    """The transposed, column-windowed batch test gives exactly segment_free's answers."""
    rng = np.random.default_rng(3)
    for h, w in ((7, 19), (23, 9), (16, 16)):
        occ = rng.random((h, w)) < 0.3
        vy, vx = np.mgrid[0:h + 1, 0:w + 1]
        verts = np.stack([vx.ravel(), vy.ravel()], 1).astype(float)
        a = np.vstack([verts[rng.integers(0, len(verts), 3000)], rng.uniform(0, [w, h], (500, 2))])
        b = np.vstack([verts[rng.integers(0, len(verts), 3000)], rng.uniform(0, [w, h], (500, 2))])
        b[:300, 0] = a[:300, 0]
        b[300:600, 1] = a[300:600, 1]
        expect = segment_free(GridIndex.build(occ), a, b)
        np.testing.assert_array_equal(_SegmentTester(occ)(a, b), expect)


def test_pair_segment_square_distance_matches_geometry():
    rng = np.random.default_rng(5)
    a = rng.uniform(-2, 6, (300, 2))
    b = np.where(rng.random((300, 1)) < 0.1, a, rng.uniform(-2, 6, (300, 2)))
    lo = rng.integers(-1, 5, (300, 2)).astype(float)
    full = _segment_square_distance(a, b, lo)
    np.testing.assert_allclose(_pair_segment_square_distance(a, b, lo), np.diag(full), atol=1e-12)


def test_segment_near_distance_is_exact_below_r():
    rng = np.random.default_rng(7)
    for r in (0.3, 0.8, 1.7):
        occ = rng.random((9, 11)) < 0.2
        m = int(math.ceil(2 * r)) + 2
        padded = np.pad(occ, m, constant_values=True)
        a = rng.uniform(0, [11, 9], (400, 2))
        b = rng.uniform(0, [11, 9], (400, 2))
        b[:40, 0] = a[:40, 0]                   # vertical
        b[40:80, 1] = a[40:80, 1]               # horizontal
        b[80:100] = a[80:100]                   # points
        near = _segment_near_distance(padded, m, a, b, r)
        full = _segment_square_distance(a, b, _blocked_squares(occ)).min(1)
        np.testing.assert_allclose(np.minimum(near, r), np.minimum(full, r), atol=1e-12)


def test_arc_near_distance_matches_dense_sampling():
    rng = np.random.default_rng(11)
    occ = rng.random((10, 10)) < 0.3
    sq = _blocked_squares(occ)
    for r in (0.4, 0.9, 1.6):
        m = int(math.ceil(2 * r)) + 2
        padded = np.pad(occ, m, constant_values=True)
        c = rng.integers(1, 10, (60, 2)).astype(float)
        ta = rng.uniform(-np.pi, np.pi, 60)
        span = rng.uniform(0, np.pi / 2, 60)
        exact = _arc_near_distance(padded, m, c, ta, span, r)
        n = 2000
        t = np.linspace(0, 1, n + 1)
        for k in range(60):
            ang = ta[k] + span[k] * t
            p = c[k] + r * np.stack([np.cos(ang), np.sin(ang)], 1)
            sampled = point_square_distance(p, sq).min()
            # sampled >= exact (exact is the true minimum); close to it (sample step r * span / n)
            if exact[k] < r:
                assert exact[k] <= sampled + 1e-12
                assert sampled - exact[k] <= r * span[k] / n + 1e-9
            else:
                assert sampled >= r - r * span[k] / n - 1e-9


# --------------------------------------------------------------------------- anyangle, radius r
def test_radius_hand_made_case():
    # one blocked cell (2, 2) on the way: tangent from start to the circle at corner (2, 3), the
    # outer tangent y = 3 + r to corner (3, 3), tangent down to the goal
    occ = np.zeros((5, 5), bool)
    occ[2, 2] = True
    for r in (1e-4, 0.3, 0.45):
        path, length = anyangle(occ, (0, 2), (4, 2), r)
        d = math.sqrt(2.5)
        alpha = math.atan(1 / 3) + math.asin(r / d)
        assert length == pytest.approx(2 * math.sqrt(d * d - r * r) + 1 + 2 * r * alpha, abs=1e-12)
        assert path_clearance(occ, path) >= r - 1e-6
        assert 0 <= length - path_length(path) < 1e-6


def test_radius_corridor_and_start_clearance():
    # two 5x5 rooms joined by a 1-cell corridor (row 2, columns 5..7)
    occ = np.ones((5, 13), bool)
    occ[:, :5] = False
    occ[:, 8:] = False
    occ[2, 5:8] = False
    path, length = anyangle(occ, (2, 2), (10, 2), 0.45)
    assert length == pytest.approx(8.0)
    assert path_clearance(occ, path) >= 0.45 - 1e-6
    sol = solve_anyangle(occ, (2, 2), (10, 2), 0.6)          # corridor too narrow
    assert sol.path is None and sol.reason == "unreachable" and math.isinf(sol.length)
    sol = solve_anyangle(occ, (0, 2), (10, 2), 0.6)          # start next to the wall
    assert sol.path is None and sol.reason == "start has clearance < radius"
    sol = solve_anyangle(occ, (2, 2), (12, 2), 0.6)
    assert sol.reason == "goal has clearance < radius"
    sol = solve_anyangle(occ, (2, 2), (2, 2), 0.6)
    assert sol.length == 0.0 and len(sol.path) == 1


@pytest.mark.parametrize("size, density, rmin, rmax, cases, seed", [
    (8, 0.25, 0.2, 0.75, 8, 99),       # small radii: arcs always clear (r <= 0.5) or nearly
    (13, 0.06, 0.8, 2.2, 2, 5),        # large radii: other squares cut some arcs
])
def test_radius_against_brute_force_upper_bound(size, density, rmin, rmax, cases, seed):
    rng = np.random.default_rng(seed)
    done, gaps = 0, []
    while done < cases:
        case = random_map(rng, size, size, density)
        if case is None:
            continue
        occ, s, g = case
        r = float(rng.uniform(rmin, rmax))
        ends = np.array([s, g], float) + 0.5
        if path_clearance(occ, ends[:1]) < r or path_clearance(occ, ends[1:]) < r:
            continue
        if path_clearance(occ, ends) >= r:      # want a path that has to bend
            continue
        path, length = anyangle(occ, s, g, r)
        upper = brute_radius(occ, s, g, r, nang=48)
        if math.isfinite(upper):
            assert path is not None
            assert length <= upper + 1e-9
            gaps.append(upper - length)
            # measured gaps (r < 0.75): <= 3e-3 at nang=36, <= 9e-4 at nang=72 (~ 1/nang^2); the
            # gap grows ~ r (4.6e-3 seen at r = 1.33, nang=48)
            assert upper - length < 5e-3 * max(1.0, r), (occ.astype(int), s, g, r, length, upper)
        if path is not None:
            l0 = anyangle(occ, s, g)[1]
            assert length >= l0 - 1e-9
            assert path_clearance(occ, path) >= r - 1e-6
        done += 1
    assert gaps and max(gaps) > 0  # the brute force is a strict upper bound somewhere


def test_radius_on_movingai_maps(movingai):
    for name in ("random-32-32-10", "room-32-32-4"):
        grid_map, entries = movingai[name]
        occ = grid_map.occupancy
        for e in entries[::150]:
            l0 = anyangle(occ, e.start, e.goal)[1]
            for r in (0.3, 0.7):
                sol = solve_anyangle(occ, e.start, e.goal, r)
                if sol.path is None:
                    assert sol.reason in ("unreachable", "start has clearance < radius",
                                          "goal has clearance < radius")
                    continue
                assert sol.length >= l0 - 1e-9
                assert path_clearance(occ, sol.path) >= r - 1e-6
                # chords of the sampled arcs: shorter by <= 1.7e-7 per radian of arc
                assert 0 <= sol.length - path_length(sol.path) < 1e-5


def test_tables_of_a_map_with_added_boxes_equal_a_fresh_build():
    """The per-map caches update a cached map's segment table and graph for a map that blocks a
    few more cells (a replan's known map): the result equals a fresh build, entry for entry."""
    import importlib

    columns = importlib.import_module("ghho_jax.reference.columns")
    grid = importlib.import_module("ghho_jax.reference.astar")
    rng = np.random.default_rng(7)
    for _ in range(12):
        h, w = (int(v) for v in rng.integers(12, 30, 2))
        base = rng.random((h, w)) < rng.uniform(0.05, 0.2)
        occ = base.copy()
        for _ in range(int(rng.integers(1, 4))):
            x, y = int(rng.integers(0, w - 3)), int(rng.integers(0, h - 3))
            occ[y:y + int(rng.integers(1, 4)), x:x + int(rng.integers(1, 4))] = True
        for c in (0.7, 2.6):
            columns.clear_caches()
            grid.clear_caches()
            fresh_table = columns.segment_table(occ, c)
            fresh_graph = grid.grid_graph(occ, c)
            columns.clear_caches()
            grid.clear_caches()
            columns.segment_table(base, c)
            grid.grid_graph(base, c)
            n_table, n_graph = columns.TABLE_CACHE.updates, grid.GRAPH_CACHE.updates
            assert np.array_equal(columns.segment_table(occ, c), fresh_table)
            assert (grid.grid_graph(occ, c) != fresh_graph).nnz == 0
            assert columns.TABLE_CACHE.updates == n_table + 1
            assert grid.GRAPH_CACHE.updates == n_graph + 1
    columns.clear_caches()
    grid.clear_caches()
