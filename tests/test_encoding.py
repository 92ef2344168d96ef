"""Encodings, fitness, the hard-constraint mutation (row re-draws on bit-word row sets), the
baselines' random-walk re-draw, and the host post-passes."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ghho_jax.errors import InputError
from ghho_jax.geometry import GridIndex, polyline_free, segment_free
from ghho_jax.maps.gridmap import GridMap
from ghho_jax.planners import encoding as enc
from ghho_jax.planners import rng
from ghho_jax.reference import columns as cols

# 6 x 5 map (H = 5 rows, W = 6 columns); '#' blocked. Row 0 is the first line.
SMALL = ["......",
         "..#...",
         "..#.#.",
         "......",
         "......"]


def grid(rows):
    return GridMap(np.array([[c == "#" for c in r] for r in rows]))


def test_column_decode_and_fitness_exact():
    gm = grid(SMALL)
    spec, prob, info = enc.build(gm, (0, 0), (5, 4), encoding="column")
    assert spec.kind == "column" and spec.dim == 4 and info["units_real"] == 4
    x = np.array([0.2, 0.4, 1.6, 3.4])           # rows 0, 0, 2, 3
    pts = enc.decode(spec, prob, x, np)
    np.testing.assert_allclose(pts, [[.5, .5], [1.5, .5], [2.5, .5], [3.5, 2.5], [4.5, 3.5],
                                     [5.5, 4.5]])
    f, nbad = enc.fitness(spec, prob, x, np)
    length = 1 + 1 + math.sqrt(5) + math.sqrt(2) + math.sqrt(2)
    free = segment_free(GridIndex.build(gm.occupancy), pts[:-1], pts[1:])
    assert nbad == int((~free).sum()) and nbad > 0
    assert f == pytest.approx(length + prob.penalty * nbad)
    fj, nj = enc.fitness(spec, enc.to_jax(prob), jnp.asarray(x, jnp.float32))
    assert int(nj) == nbad and float(fj) == pytest.approx(f, rel=1e-6)


def test_penalty_beats_every_feasible_path():
    gm = grid(SMALL)
    spec, prob, _ = enc.build(gm, (0, 0), (5, 4), encoding="column")
    x = np.random.default_rng(0).uniform(prob.lb, prob.ub, (4000, spec.dim))
    f, nbad = enc.fitness(spec, prob, x, np)
    assert (nbad == 0).any() and (nbad > 0).any()
    assert f[nbad == 0].max() < f[nbad > 0].min()


def test_generalised_column_encoding_frames_and_padding():
    """Slices along the dominant axis (transposed when it is y), solved goal -> start when the
    start is right of the goal; units padded to the map's bucket, padding on the goal."""
    occ = np.zeros((12, 9), bool)
    occ[5, 2:7] = True
    gm = GridMap(occ)
    # y-major, goal above... start (7, 11) -> goal (1, 0): |dy| > |dx| -> transposed, reversed
    spec, prob, info = enc.build(gm, (7, 11), (1, 0))
    frame = info["frame"]
    assert frame.transpose and frame.reverse and info["units_real"] == 10
    assert spec.units == enc.unit_bucket(10, 12 - 2) == 10
    x = np.zeros(spec.dim)
    path = enc.host_path(spec, prob, x, frame)
    np.testing.assert_allclose(path[0], [7.5, 11.5])
    np.testing.assert_allclose(path[-1], [1.5, 0.5])
    # a short problem is padded to a bucket; the padding decodes onto the goal
    spec, prob, info = enc.build(gm, (2, 1), (5, 3))
    assert info["units_real"] == 2 and spec.units == enc.unit_bucket(2, 7) == 4
    assert not prob.unit_on[2:].any() and not prob.seg_on[3:].any()
    pts = enc.decode(spec, prob, np.zeros(spec.dim), np)
    np.testing.assert_allclose(pts[3:], [[5.5, 3.5]] * 3)
    assert enc.fitness(spec, prob, np.zeros(spec.dim), np)[0] == pytest.approx(
        enc.rows_length(prob, enc.gene_rows(spec, prob, np.zeros(spec.dim), np), np))
    assert enc.unit_bucket(7, 48) == 24 and enc.unit_bucket(48, 48) == 48
    assert enc.unit_bucket(25, 48) == 48 and enc.unit_bucket(24, 48) == 24


def test_bad_inputs_and_unreachable():
    gm = grid(SMALL)
    with pytest.raises(InputError, match="encoding"):
        enc.build(gm, (0, 0), (5, 4), encoding="spiral")
    with pytest.raises(InputError, match="waypoints"):
        enc.build(gm, (1, 0), (3, 4), encoding="waypoints", waypoints=0)
    with pytest.raises(InputError, match="clearance"):
        enc.build(gm, (0, 0), (5, 4), encoding="waypoints", clearance=0.5)
    with pytest.raises(InputError, match="clearance"):
        enc.build(gm, (0, 0), (5, 4), clearance=-1.0)
    closed = grid(["..#..", "..#..", "..#.."])
    with pytest.raises(enc.Unreachable, match="no column path"):
        enc.build(closed, (0, 0), (4, 0))
    with pytest.raises(enc.Unreachable, match="reachable"):
        enc.build(closed, (0, 0), (4, 0), encoding="auto")


def test_auto_falls_back_to_waypoints_column_does_not():
    # a wall with one gap at the bottom: reaching (4, 0) from (1, 0) needs a detour down and up
    rows = ["...#..", "...#..", "...#..", "......"]
    with pytest.raises(enc.Unreachable, match="backtracking"):
        enc.build(grid(rows), (1, 0), (4, 0))
    spec, _, info = enc.build(grid(rows), (1, 0), (4, 0), encoding="auto")
    assert spec.kind == "waypoints" and info["frame"] is None


# --------------------------------------------------------------------------- bit-word row sets
def test_bit_words_and_picks_match_brute_force():
    # jitted: op-by-op dispatch of the bit tricks took seconds per case
    bit_rows = jax.jit(enc.bit_rows, static_argnums=1)
    pick_random, pick_nearest, bit_test = (jax.jit(f) for f in
                                           (enc.pick_random, enc.pick_nearest, enc.bit_test))
    r = np.random.default_rng(0)
    for h in (5, 32, 40, 70):
        b = r.random((600, h)) < r.random((600, 1))
        w = jnp.asarray(enc.pack_bits(b))
        np.testing.assert_array_equal(np.asarray(bit_rows(w, h)), b)
        row, has = (np.asarray(v) for v in pick_random(w, rng.stream(jax.random.key(0))))
        np.testing.assert_array_equal(has, b.any(1))
        assert b[np.arange(600), np.minimum(row, h - 1)][has].all()
        t = r.uniform(-2, h + 2, 600)
        row = np.asarray(pick_nearest(w, jnp.asarray(t, jnp.float32))[0])
        for i in np.nonzero(b.any(1))[0]:
            assert abs(abs(int(row[i]) - t[i]) - np.abs(np.nonzero(b[i])[0] - t[i]).min()) < 1e-4
        probe = r.integers(0, h, 600)
        np.testing.assert_array_equal(np.asarray(bit_test(w, jnp.asarray(probe))),
                                      b[np.arange(600), probe])
    every3 = np.zeros((30000, 40), bool)
    every3[:, ::3] = True
    row, _ = pick_random(jnp.asarray(enc.pack_bits(every3)), rng.stream(jax.random.key(1)))
    counts = np.bincount(np.asarray(row), minlength=40)[::3]      # uniform over the 14 set rows
    assert counts.min() > 0.85 * 30000 / 14 and counts.max() < 1.15 * 30000 / 14


@pytest.fixture(scope="module")
def paper40():
    from ghho_jax.maps import builtin_scenario

    sc = builtin_scenario("paper-40")
    spec, prob, info = enc.build(sc.grid_map, sc.start, sc.goal)
    return sc, spec, prob, enc.to_jax(prob)


@pytest.mark.parametrize("pool, pick", [("both", "random"), ("both", "nearest"), ("free", "random")])
def test_mutation_redraws_only_failed_dimensions(paper40, pool, pick):
    sc, spec, prob, pj = paper40
    h = prob.table.shape[1]
    from ghho_jax.reference import column_optimum

    base = column_optimum(sc.grid_map.occupancy, sc.start, sc.goal).rows
    r = np.random.default_rng(1)
    rows = np.repeat(base[None], 64, 0)
    for i in range(64):                                # a few dimensions moved at random
        k = r.choice(spec.units, 1 + i % 4, replace=False)
        rows[i, k] = r.integers(0, h, len(k))
    ok0 = enc.rows_ok(prob, rows, np)
    failed0 = ~(ok0[:, :-1] & ok0[:, 1:])
    new, ok = jax.jit(lambda x: enc.mutate_rows(pj, x, rng.stream(jax.random.key(2)), pool=pool,
                                                pick=pick, rounds=1))(jnp.asarray(rows, jnp.int32))
    four = jax.jit(lambda x: enc.mutate_rows(pj, x, rng.stream(jax.random.key(2)), pool=pool,
                                             pick=pick, rounds=4)[1])(jnp.asarray(rows, jnp.int32))
    new, ok = np.asarray(new), np.asarray(ok)
    np.testing.assert_array_equal(ok, enc.rows_ok(prob, new, np))    # flags are the result's
    changed = new != rows
    assert changed.any()
    # one pair of passes: the even pass may only touch failed dimensions; an odd dimension may be
    # re-drawn when it failed before the pass or its even neighbour's re-draw made it fail
    even = np.arange(spec.units) % 2 == 0
    assert not (changed & ~failed0 & even[None]).any()
    if pool == "both":         # most of the perturbed hawks are fixed within 4 rounds (58 -> 16)
        assert (~np.asarray(four).all(1)).sum() < (~ok0.all(1)).sum() / 2


def test_mutation_makes_hawks_feasible_and_keeps_feasible_ones(paper40):
    """Random row vectors on paper-40: rounds of the mutation (pool "both") make most of them
    feasible (some configurations cannot be fixed by re-drawing failed dimensions only: the
    planner then discards the move); a feasible hawk is never changed."""
    sc, spec, prob, pj = paper40
    h = prob.table.shape[1]
    rows = jax.random.randint(jax.random.key(3), (200, spec.units), 0, h)
    f = jax.jit(lambda x, n: enc.mutate_rows(pj, x, rng.stream(jax.random.key(4)), rounds=n),
                static_argnums=1)
    before = (~enc.rows_ok(prob, np.asarray(rows), np).all(1)).sum()
    after = [(~np.asarray(f(rows, n)[1]).all(1)).sum() for n in (1, 16)]
    assert before == 200 and after[0] > after[1] and after[1] < 100
    new, ok = f(rows, 16)
    fixed = np.asarray(new)[np.asarray(ok).all(1)]
    again, ok2 = f(jnp.asarray(fixed), 16)
    np.testing.assert_array_equal(np.asarray(again), fixed)
    assert np.asarray(ok2).all()


def test_random_walk_redraw_is_feasible(paper40):
    sc, spec, prob, pj = paper40
    rows, found = jax.jit(lambda s: enc.random_walk_rows(pj, s, 64, 8))(rng.stream(jax.random.key(5)))
    rows, found = np.asarray(rows), np.asarray(found)
    assert found.mean() > 0.5
    assert enc.rows_ok(prob, rows[found], np).all()
    assert len({tuple(r) for r in rows[found]}) > 0.9 * found.sum()   # random, not one path


# --------------------------------------------------------------------------- waypoints
@pytest.mark.slow
def test_repair_many_equals_repair_of_every_row():
    """The compacted waypoint repair is the per-hawk rule for any round width."""
    from ghho_jax.maps import load_map

    gm = load_map("paper-20")
    spec, prob, _ = enc.build(gm, (0, 0), (19, 19), encoding="waypoints")
    pj = enc.to_jax(prob)
    x = pj.lb + jax.random.uniform(jax.random.key(3), (24, spec.dim)) * (pj.ub - pj.lb)
    s = rng.stream(jax.random.key(4))
    want, ok_want = jax.jit(lambda xx: enc.repair_many(spec, pj, xx, s, 8, 0))(x)
    assert int((np.asarray(want) != np.asarray(x)).any(axis=1).sum()) >= 12
    flags = jax.jit(lambda xx: enc.segments_ok(spec, pj, enc.decode(spec, pj, xx)))(want)
    np.testing.assert_array_equal(np.asarray(ok_want), np.asarray(flags))
    for slots in (1, 8):
        got, ok = jax.jit(lambda xx: enc.repair_many(spec, pj, xx, s, 8, slots))(x)
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want), err_msg=f"slots={slots}")


@pytest.mark.slow
def test_waypoints_encoding_and_shortcut():
    rows = ["........",
            ".######.",
            "........",
            "........",
            ".######.",
            "........"]
    gm = grid(rows)
    spec, prob, info = enc.build(gm, (0, 0), (7, 5), encoding="waypoints", waypoints=4)
    assert spec.dim == 8 and info["encoding"] == "waypoints"
    zero = np.zeros(spec.dim)
    pts = enc.decode(spec, prob, zero, np)
    assert pts.shape == (6, 2)
    np.testing.assert_allclose(pts * 16, np.round(pts * 16))           # lattice of 1/16 cell
    f64 = enc.fitness(spec, prob, zero, np)
    f32 = enc.fitness(spec, enc.to_jax(prob), jnp.zeros(spec.dim, jnp.float32))
    assert int(f32[1]) == int(f64[1]) and float(f32[0]) == pytest.approx(f64[0], rel=1e-5)
    route = enc.coarse_route(gm, (0, 0), (7, 5))
    idx = GridIndex.build(gm.occupancy)
    sc = enc.shortcut(idx, route)
    assert polyline_free(idx, sc) and len(sc) < len(route)
    d = lambda p: np.hypot(*np.diff(p, axis=0).T).sum()
    assert d(sc) <= d(route) + 1e-12
    # with a clearance the shortcut keeps it (exact test)
    from ghho_jax.geometry import path_clearance
    sc2 = enc.shortcut(idx, route, gm.occupancy, 0.5)
    assert path_clearance(gm.occupancy, sc2) >= 0.5 and d(sc2) <= d(route) + 1e-12


def test_refine_reaches_the_any_angle_optimum_from_a_column_path():
    from ghho_jax.reference import anyangle

    rows = ["........",
            "........",
            "..###...",
            "..###...",
            "........",
            "........"]
    gm = grid(rows)
    idx = GridIndex.build(gm.occupancy)
    corners = enc.convex_corners(gm.occupancy)
    assert {(2.0, 2.0), (5.0, 4.0)} <= {tuple(c) for c in corners}
    assert (3.0, 3.0) not in {tuple(c) for c in corners}
    path = np.array([[x + .5, y + .5] for x, y in
                     [(0, 0), (1, 1), (2, 1), (3, 1), (4, 1), (5, 1), (6, 3), (7, 5)]])
    assert polyline_free(idx, path)
    out = enc.refine(idx, corners, path)
    assert polyline_free(idx, out)
    d = lambda p: np.hypot(*np.diff(p, axis=0).T).sum()
    assert d(out) <= d(path)
    assert d(out) == pytest.approx(anyangle(gm.occupancy, (0, 0), (7, 5))[1], abs=1e-9)


def test_table_of_the_encoding_is_the_exact_segment_test():
    gm = grid(SMALL)
    idx = GridIndex.build(gm.occupancy)
    table = cols.segment_table(gm.occupancy)
    for j, r, s in [(1, 0, 2), (2, 3, 0), (3, 2, 2), (0, 0, 4), (4, 1, 3)]:
        assert table[j, r, s] == bool(segment_free(idx, [j + .5, r + .5], [j + 1.5, s + .5]))
