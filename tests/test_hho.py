"""HHO (Heidari et al. 2019): equation-level checks, determinism, feasibility, bad input."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ghho_jax import planning
from ghho_jax.errors import InputError
from ghho_jax.geometry import GridIndex, polyline_free
from ghho_jax.maps.gridmap import GridMap
from ghho_jax.planners import hho

ROWS = ["..........",
        "...#......",
        "...#...#..",
        "...#...#..",
        ".......#..",
        "..........",
        ".....#....",
        ".....#....",
        "..........",
        ".........."]
MAP = GridMap(np.array([[c == "#" for c in r] for r in ROWS]))
START, GOAL = (0, 0), (9, 9)
CFG = {"population": 16, "iterations": 40}


def test_levy_sigma_and_statistics():
    assert hho.levy_sigma(1.5) == pytest.approx(0.6966, abs=1e-4)
    lf = np.asarray(hho.levy(jax.random.key(0), (200_000,), 1.5))
    rng = np.random.default_rng(0)
    ref = 0.01 * rng.standard_normal(400_000) * 0.6966 / np.abs(rng.standard_normal(400_000)) ** (1 / 1.5)
    assert np.median(np.abs(lf)) == pytest.approx(np.median(np.abs(ref)), rel=0.03)
    assert abs(np.median(lf)) < 2e-4                     # symmetric
    # heavy tails: far more mass beyond 20 x the median than a Gaussian of the same median
    m = np.median(np.abs(lf))
    assert (np.abs(lf) > 20 * m).mean() > 0.005          # Gaussian: ~ 1e-80
    assert (np.abs(lf) > 20 * m).mean() == pytest.approx((np.abs(ref) > 20 * np.median(np.abs(ref))).mean(), rel=0.1)


def test_levy_step_is_finite_where_the_box_muller_radius_is_zero():
    # u = v = 0 (a zero radius, once in 2^24 draws) gave 0 * inf = NaN; v = 0 alone gave inf
    u = jnp.asarray([0.0, 1.0, -0.5, 0.3, 1e-3], jnp.float32)
    v = jnp.asarray([0.0, 0.0, 0.0, 0.7, -2.0], jnp.float32)
    for beta in (1.5, 0.3):
        lf = np.asarray(hho.levy_step(u, v, beta))
        assert np.all(np.isfinite(lf)) and lf[0] == 0.0
        assert lf[1] > 1e15 and lf[2] < -1e15           # still far beyond any bound
    lf = np.asarray(hho.levy_step(u, v, 1.5))
    ref = 0.01 * hho.levy_sigma(1.5) * u[3:] / np.abs(v[3:]) ** (1 / 1.5)
    np.testing.assert_allclose(lf[3:], ref, rtol=1e-6)   # the other draws: the formula


def test_escape_energy_schedule():
    t = np.arange(200)
    e = np.asarray(hho.escape_energy(1.0, t, 200))
    np.testing.assert_allclose(e, 2 * (1 - t / 200))
    assert e[0] == 2.0 and np.all(np.diff(e) < 0)
    assert np.all(np.abs(hho.escape_energy(np.linspace(-1, 1, 11)[:, None], t[100:], 200)) <= 1)


@pytest.fixture(scope="module")
def runs():
    plan = planning.get_planner("hho")
    one = plan(MAP, START, GOAL, seeds=[3], config=CFG)
    four = plan(MAP, START, GOAL, seeds=[1, 2, 3, 4], config=CFG)
    return one, four


def test_same_seed_same_result_whatever_the_batch(runs):
    one, four = runs
    a, b = one[0], four[2]
    assert a.seed == b.seed == 3
    assert a.success == b.success
    np.testing.assert_array_equal(a.path, b.path)
    assert a.extra["curve"] == b.extra["curve"]
    assert a.extra["fitness"] == b.extra["fitness"]
    assert [r.seed for r in four] == [1, 2, 3, 4]


def test_results_feasible_and_curve_monotone(runs):
    _, four = runs
    idx = GridIndex.build(MAP.occupancy)
    assert sum(r.success for r in four) >= 2
    for r in four:
        curve = np.asarray(r.extra["curve"])
        assert len(curve) == CFG["iterations"] and np.all(np.diff(curve) <= 0)
        if r.success:
            assert polyline_free(idx, r.path)
            np.testing.assert_allclose(r.path[0], [0.5, 0.5])
            np.testing.assert_allclose(r.path[-1], [9.5, 9.5])
            assert r.length >= math.hypot(9, 9) - 1e-9
            assert r.length == pytest.approx(r.extra["fitness"], rel=1e-5)
        else:
            assert len(r.path) == 0 and r.reason


@pytest.mark.parametrize("config", [
    {"population": 1}, {"iterations": 0}, {"levy_beta": float("nan")}, {"population": 2.5},
    {"segmented": True, "global_hawks": 60}, {"mutation": "yes"}, {"colour": 1},
    {"encoding": "zigzag"}, {"box": -1.0}, {"mutation_tries": 0}, {"mutation_slots": -1},
    {"mutation_slots": 2.5}, {"mutation_pool": "all"}, {"mutation_pick": 3},
    {"mutation_rounds": 0}, {"infeasible": "keep"}, {"clearance": -0.5},
    {"clearance": float("inf")}, {"encoding": "waypoints", "clearance": 0.5},
    {"chaos_seq": "dimension"}, {"refine_astar": True},
])
def test_bad_config(config):
    with pytest.raises(InputError) as err:
        planning.get_planner("hho")(MAP, START, GOAL, seeds=[0], config=config)
    field = err.value.field
    assert field in config or field in ("config", "D") or field.startswith("chaos"), field


def test_bad_seeds_and_cells():
    plan = planning.get_planner("hho")
    with pytest.raises(InputError):
        plan(MAP, START, GOAL, seeds=[], config=CFG)
    with pytest.raises(InputError):
        plan(MAP, START, GOAL, seeds=[-1], config=CFG)
    with pytest.raises(InputError):
        plan(MAP, (3, 1), GOAL, seeds=[0], config=CFG)          # blocked start
    with pytest.raises(InputError):
        plan(MAP, START, GOAL, seeds=[0], config={**CFG, "encoding": "column", "waypoints": 0})


def test_unreachable_goal_is_a_failure_not_an_error():
    occ = np.zeros((5, 5), bool)
    occ[:, 2] = True
    res = planning.get_planner("hho")(GridMap(occ), (0, 0), (4, 4), seeds=[0, 1], config=CFG)
    assert [r.success for r in res] == [False, False]
    assert all("no column path" in r.reason for r in res)
