"""The column encoding's exact optimum (``column_dp``) against brute force, its exact clearance
tables, and the ``clearance`` option of the reference planners."""
import itertools
import math

import numpy as np
import pytest

from ghho_jax.errors import InputError
from ghho_jax.geometry import GridIndex, path_clearance, polyline_free
from ghho_jax.maps.gridmap import GridMap
from ghho_jax.planning import get_planner
from ghho_jax.reference import column_optimum
from ghho_jax.reference import columns as cols


def brute_force(occ, start, goal, clearance):
    """Shortest column path by enumerating every row vector of the frame (tiny maps only)."""
    fr = cols.column_frame(occ.shape, start, goal)
    occ_c = cols.canonical(occ, fr.transpose)
    xs = np.arange(fr.start[0], fr.goal[0] + 1) + 0.5
    idx = GridIndex.build(occ_c)
    best = math.inf
    for rows in itertools.product(range(occ_c.shape[0]), repeat=fr.units):
        pts = np.stack([xs, np.array([fr.start[1], *rows, fr.goal[1]]) + 0.5], 1)
        ok = (path_clearance(occ_c, pts) >= clearance if clearance > 0
              else polyline_free(idx, pts))
        if ok:
            best = min(best, float(np.hypot(*np.diff(pts, axis=0).T).sum()))
    return best


def test_column_dp_equals_brute_force_on_small_maps():
    rng = np.random.default_rng(0)
    checked = finite = 0
    while checked < 60:
        h, w = int(rng.integers(3, 6)), int(rng.integers(3, 7))
        occ = rng.random((h, w)) < 0.25
        free = np.argwhere(~occ)
        if len(free) < 2:
            continue
        s, g = free[rng.choice(len(free), 2, replace=False)]
        s, g = (int(s[1]), int(s[0])), (int(g[1]), int(g[0]))
        c = float(rng.choice([0.0, 0.0, 0.3, 0.5]))
        sol = column_optimum(occ, s, g, c)
        want = brute_force(occ, s, g, c)
        assert sol.length == pytest.approx(want, abs=1e-9) or (sol.length == want == math.inf)
        if math.isfinite(want):
            finite += 1
            assert sol.path[0].tolist() == [s[0] + 0.5, s[1] + 0.5]
            assert sol.path[-1].tolist() == [g[0] + 0.5, g[1] + 0.5]
            assert np.hypot(*np.diff(sol.path, axis=0).T).sum() == pytest.approx(want)
        else:
            assert sol.reason and "no column path" in sol.reason
        checked += 1
    assert finite > 20


def test_clearance_tables_are_exact():
    """A table entry at clearance c is True iff the segment's exact clearance is >= c."""
    rng = np.random.default_rng(3)
    occ = rng.random((9, 11)) < 0.2
    for c in (0.3, 0.5, 0.9):
        table = cols.segment_table(occ, c)
        free = cols.free_cells(occ, c)
        j, r, s = np.nonzero(np.ones_like(table))
        sel = rng.choice(len(j), 400, replace=False)
        for jj, rr, ss in zip(j[sel], r[sel], s[sel]):
            pts = np.array([[jj + .5, rr + .5], [jj + 1.5, ss + .5]])
            assert table[jj, rr, ss] == (path_clearance(occ, pts) >= c), (c, jj, rr, ss)
        for x in range(occ.shape[1]):
            for y in range(occ.shape[0]):
                assert free[x, y] == (path_clearance(occ, [[x + .5, y + .5]]) >= c)


def test_column_dp_planner_and_paper_maps():
    from ghho_jax.maps import builtin_scenario

    want = {"paper-20": 28.1973, "paper-40": 58.0078}
    for name, length in want.items():
        sc = builtin_scenario(name)
        (r,) = get_planner("column_dp")(sc.grid_map, sc.start, sc.goal, seeds=[0], config={})
        assert r.success and r.length == pytest.approx(length, abs=1e-4)
        assert polyline_free(GridIndex.build(sc.grid_map.occupancy), r.path)
    with pytest.raises(InputError, match="clearance"):
        get_planner("column_dp")(sc.grid_map, sc.start, sc.goal, seeds=[0], config={"clearance": -1})
    with pytest.raises(InputError, match="config"):
        get_planner("column_dp")(sc.grid_map, sc.start, sc.goal, seeds=[0], config={"radius": 1})


@pytest.mark.parametrize("algo", ["astar", "anyangle", "column_dp"])
def test_reference_planners_keep_the_clearance(algo):
    occ = np.zeros((12, 14), bool)
    occ[3:9, 5:8] = True
    occ[0:2, 10] = True
    gm = GridMap(occ)
    for c in (0.0, 0.7, 1.5):
        (r,) = get_planner(algo)(gm, (1, 6), (12, 5), seeds=[0], config={"clearance": c})
        assert r.success, (algo, c, r.reason)
        assert path_clearance(occ, r.path) >= c - (1e-6 if algo == "anyangle" else 0.0)
    (tight,) = get_planner(algo)(gm, (1, 6), (12, 5), seeds=[0], config={"clearance": 3.0})
    assert not tight.success and tight.reason
