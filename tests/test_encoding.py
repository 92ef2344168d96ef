"""Encodings, fitness, repair (hard-constraint mutation) and the shortcut post-pass."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ghho_jax.errors import InputError
from ghho_jax.geometry import GridIndex, polyline_free, segment_free
from ghho_jax.maps.gridmap import GridMap
from ghho_jax.planners import encoding as enc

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
    spec, prob, _ = enc.build(gm, (0, 0), (5, 4), encoding="column")
    assert spec.kind == "column" and spec.dim == 4 and spec.units == 4
    x = np.array([0.2, 0.4, 1.6, 3.4])           # rows 0, 0, 2, 3
    pts = enc.decode(spec, prob, x, np)
    np.testing.assert_allclose(pts, [[.5, .5], [1.5, .5], [2.5, .5], [3.5, 2.5], [4.5, 3.5],
                                     [5.5, 4.5]])
    f, nbad = enc.fitness(spec, prob, x, np)
    length = 1 + 1 + math.sqrt(5) + math.sqrt(2) + math.sqrt(2)
    # segment (2.5,.5)->(3.5,2.5) crosses blocked (2,1)? it starts in column 2 above row 0 ...
    free = segment_free(prob.index, pts[:-1], pts[1:])
    assert nbad == int((~free).sum())
    assert f == pytest.approx(length + prob.penalty * nbad)
    # jax float32 agrees with numpy
    fj, nj = enc.fitness(spec, enc.to_jax(prob), jnp.asarray(x, jnp.float32))
    assert int(nj) == nbad and float(fj) == pytest.approx(f, rel=1e-6)


def test_penalty_beats_every_feasible_path():
    gm = grid(SMALL)
    spec, prob, _ = enc.build(gm, (0, 0), (5, 4), encoding="column")
    rng = np.random.default_rng(0)
    x = rng.uniform(prob.lb, prob.ub, (4000, spec.dim))
    f, nbad = enc.fitness(spec, prob, x, np)
    assert (nbad == 0).any() and (nbad > 0).any()
    assert f[nbad == 0].max() < f[nbad > 0].min()


def test_table_is_the_exact_segment_test():
    gm = grid(SMALL)
    idx = GridIndex.build(gm.occupancy)
    table = enc.segment_table(idx, gm.width, gm.height)
    for j, r, s in [(1, 0, 2), (2, 3, 0), (3, 2, 2), (0, 0, 4), (4, 1, 3)]:
        assert table[j, r, s] == bool(segment_free(idx, [j + .5, r + .5], [j + 1.5, s + .5]))


def test_windowed_segment_test_agrees_with_full():
    rng = np.random.default_rng(1)
    occ = rng.random((12, 15)) < 0.3
    idx = GridIndex.build(occ)
    a = rng.integers(0, 16, (3000, 2)) / np.array([1, 1]) * rng.choice([1, .5, .25], (3000, 1))
    a = np.clip(a, 0, [15, 12])
    b = np.clip(a + rng.uniform(-4, 4, (3000, 2)).round(2), 0, [15, 12])
    full = segment_free(idx, a, b)
    win = segment_free(idx, a, b, max_columns=6)
    np.testing.assert_array_equal(full, win)          # |dx| <= 4 fits a 6-column window
    narrow = segment_free(idx, a, b, max_columns=2)   # conservative: never a false "free"
    assert not (narrow & ~full).any()
    wj = segment_free(idx.to_jax(), jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32),
                      xp=jnp, max_columns=6)
    assert (np.asarray(wj) == full).mean() > 0.995


def test_bad_inputs():
    gm = grid(SMALL)
    with pytest.raises(InputError, match="column"):
        enc.build(gm, (1, 0), (5, 4), encoding="column")
    with pytest.raises(InputError, match="too small"):
        enc.build(GridMap(np.zeros((3, 2), bool)), (0, 0), (1, 2), encoding="column")
    with pytest.raises(InputError):
        enc.build(gm, (0, 0), (5, 4), encoding="spiral")
    with pytest.raises(InputError):
        enc.build(gm, (1, 0), (3, 4), encoding="waypoints", waypoints=0)
    closed = GridMap(np.array([[c == "#" for c in r] for r in ["..#..", "..#..", "..#.."]]))
    with pytest.raises(enc.Unreachable):
        enc.build(closed, (0, 0), (4, 0))


def test_auto_falls_back_to_waypoints():
    gm = grid(SMALL)
    spec, _, _ = enc.build(gm, (0, 0), (5, 4))
    assert spec.kind == "column"
    # a wall with one gap at the top: no monotone column path from the bottom row
    rows = ["...#..", "...#..", "...#..", "......"]
    spec, prob, info = enc.build(grid(rows), (0, 0), (5, 0))
    assert spec.kind == "column" or "auto" in info
    spec, prob, info = enc.build(grid(rows), (1, 0), (4, 0))
    assert spec.kind == "waypoints" and spec.genes_per_unit == 2


def test_repair_fixes_a_blocked_dimension():
    gm = grid(SMALL)
    spec, prob, _ = enc.build(gm, (0, 0), (5, 0), encoding="column")
    x = np.array([0.0, 1.0, 0.0, 0.0])          # column 2 row 1 is blocked
    assert enc.fitness(spec, prob, x, np)[1] > 0
    pj = enc.to_jax(prob)
    fixed = jax.jit(lambda xx, k: enc.repair(spec, pj, xx, k, 8))(jnp.asarray(x, jnp.float32),
                                                                  jax.random.key(0))
    fixed = np.asarray(fixed, np.float64)
    assert enc.fitness(spec, prob, fixed, np)[1] == 0
    assert fixed[0] == 0.0 and fixed[2] == 0.0 and fixed[3] == 0.0   # good units untouched
    # a feasible individual is left alone
    same = jax.jit(lambda xx, k: enc.repair(spec, pj, xx, k, 8))(jnp.asarray(fixed, jnp.float32),
                                                                 jax.random.key(1))
    np.testing.assert_array_equal(np.asarray(same), fixed)


@pytest.mark.parametrize("encoding, round_rows", [("waypoints", True), ("column", False)])
@pytest.mark.slow
def test_repair_many_equals_repair_of_every_row(encoding, round_rows):
    """The compacted population repair is the per-hawk rule, bit for bit, and its segment
    flags are those of its result, whatever the round
    width (1: one unit per round, many rounds; 8: a few units per round)."""
    from ghho_jax.maps import load_map

    gm = load_map("paper-20")
    free = np.argwhere(~gm.occupancy)
    start, goal = tuple(free[0][::-1]), tuple(free[-1][::-1])
    if encoding == "column":
        start, goal = (0, int(np.flatnonzero(~gm.occupancy[:, 0])[0])), (
            gm.width - 1, int(np.flatnonzero(~gm.occupancy[:, -1])[-1]))
    spec, prob, _ = enc.build(gm, start, goal, encoding=encoding, round_rows=round_rows)
    assert not spec.chain
    pj = enc.to_jax(prob)
    x = pj.lb + jax.random.uniform(jax.random.key(3), (24, spec.dim)) * (pj.ub - pj.lb)
    keys = jax.random.split(jax.random.key(4), 24)
    want = jax.jit(jax.vmap(lambda xx, k: enc.repair(spec, pj, xx, k, 8)))(x, keys)
    assert int((np.asarray(want) != np.asarray(x)).any(axis=1).sum()) >= 12   # repair did work
    flags = jax.jit(lambda xx: enc.segments_ok(spec, pj, enc.decode(spec, pj, xx)))(want)
    for slots in (1, 8):
        got, ok = jax.jit(lambda xx, k: enc.repair_many(spec, pj, xx, k, 8, slots))(x, keys)
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want), err_msg=f"slots={slots}")
        np.testing.assert_array_equal(np.asarray(ok), np.asarray(flags), err_msg=f"slots={slots}")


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
    route = enc.coarse_route(gm, prob.index, (0, 0), (7, 5))
    sc = enc.shortcut(prob.index, route)
    assert polyline_free(prob.index, sc)
    assert len(sc) < len(route)
    d = lambda p: np.hypot(*np.diff(p, axis=0).T).sum()
    assert d(sc) <= d(route) + 1e-12


def test_chain_tables_and_chain_repair_make_every_individual_feasible():
    rows = ["......",
            "..#...",
            "..#.#.",
            "....#.",
            "......"]
    gm = grid(rows)
    spec, prob, _ = enc.build(gm, (0, 0), (5, 4), encoding="column")
    assert spec.chain
    table = enc.segment_table(GridIndex.build(gm.occupancy), gm.width, gm.height)
    assert enc.column_path_exists(table, 0, 4)
    lo, hi = prob.chain_lo, prob.chain_hi
    h = gm.height
    for u in range(spec.units):
        for p in range(h):
            for r in range(h):
                valid = [s for s in range(h) if table[u, p, s]
                         and enc.column_path_exists(table[u + 1:], s, 4)]
                assert lo[u, p, r] == max([s for s in valid if s <= r], default=-1)
                assert hi[u, p, r] == min([s for s in valid if s >= r], default=h)
    pj = enc.to_jax(prob)
    rng = np.random.default_rng(0)
    x = rng.uniform(prob.lb, prob.ub, (500, spec.dim)).astype(np.float32)
    for pick in enc.REPAIR_PICKS:
        fixed = np.asarray(jax.jit(lambda xx, k: enc.chain_repair(spec, pj, xx, k, pick))(
            jnp.asarray(x), jax.random.key(0)), np.float64)
        assert (enc.fitness(spec, prob, fixed, np)[1] == 0).all()
        # individuals that were already feasible are untouched
        ok = enc.fitness(spec, prob, x.astype(np.float64), np)[1] == 0
        assert ok.any()
        np.testing.assert_array_equal(fixed[ok], x[ok])
    # nearest: a failing unit moves to the valid row nearest to its gene value
    x0 = np.array([2.0, 1.2, 2.0, 4.0], np.float32)       # (2, 1) is blocked
    assert table[0, 0, 2] and prob.chain_lo[0, 0, 2] == 2      # unit 0 is fine
    f0 = np.asarray(enc.chain_repair(spec, pj, jnp.asarray(x0), None, "nearest"))
    valid = [s for s in range(h) if prob.chain_lo[1, 2, s] == s]
    best = min(valid, key=lambda s: abs(s - 1.2))
    assert f0[0] == 2.0 and f0[1] == best and enc.fitness(spec, prob, f0, np)[1] == 0


def test_chain_repair_relative_encoding():
    gm = grid(SMALL)
    spec, prob, _ = enc.build(gm, (0, 0), (5, 4), encoding="column", column_relative=True)
    pj = enc.to_jax(prob)
    x = np.random.default_rng(1).uniform(prob.lb, prob.ub, (300, spec.dim)).astype(np.float32)
    fixed = np.asarray(enc.chain_repair(spec, pj, jnp.asarray(x), jax.random.key(2), "random"))
    assert (fixed >= prob.lb - 1e-5).all() and (fixed <= prob.ub + 1e-5).all()
    assert (enc.fitness(spec, prob, fixed.astype(np.float64), np)[1] == 0).all()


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
    # a column path below the block, from (0, 0) to (7, 5)
    path = np.array([[x + .5, y + .5] for x, y in
                     [(0, 0), (1, 1), (2, 1), (3, 1), (4, 1), (5, 1), (6, 3), (7, 5)]])
    assert polyline_free(idx, path)
    out = enc.refine(idx, corners, path)
    assert polyline_free(idx, out)
    d = lambda p: np.hypot(*np.diff(p, axis=0).T).sum()
    assert d(out) <= d(path)
    assert d(out) == pytest.approx(anyangle(gm.occupancy, (0, 0), (7, 5))[1], abs=1e-9)
