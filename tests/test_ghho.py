"""GHHO improvements (Sec. 2.2): Circle-Tent map (Eq. 13), global group, mutation; solves maps."""
import json
import math
import os
import pathlib
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ghho_jax import planning
from ghho_jax.geometry import GridIndex, polyline_free
from ghho_jax.maps.gridmap import GridMap
from ghho_jax.planners import ghho

from conftest import run_json_script, without_test_xla_opt
from test_hho import CFG, GOAL, MAP, START

DATA = pathlib.Path(__file__).parent / "data"


def hand_circle_tent(x, a=0.499, xt=0.1, xc=0.9):
    tent = x / a if x < a else (1 - x) / (1 - a)
    circle = (x + 0.2 - (0.5 / (2 * math.pi)) * math.sin(2 * math.pi * x)) % 1.0
    return xt * tent + xc * circle


def test_circle_tent_map_values():
    # Eq. (13) by hand for x0 = 0.3 (tent branch x < a) and x0 = 0.7 (x >= a)
    x = 0.3
    t, c = 0.3 / 0.499, (0.5 - 0.5 / (2 * math.pi) * math.sin(0.6 * math.pi)) % 1
    assert float(ghho.circle_tent_map(jnp.float32(x))) == pytest.approx(0.1 * t + 0.9 * c, abs=1e-6)
    assert float(ghho.circle_tent_map(0.7, xp=np)) == pytest.approx(hand_circle_tent(0.7), abs=1e-12)
    seq = np.asarray(ghho.circle_tent_sequence(jnp.float32(0.3), 30))
    expect, v = [], 0.3
    for _ in range(30):
        v = hand_circle_tent(v)
        expect.append(v)
    np.testing.assert_allclose(seq[:10], expect[:10], atol=1e-5)   # float32: chaos grows errors
    assert np.all((seq >= 0) & (seq < 1))


def test_chaotic_population_is_seeded_and_locks_to_a_period_5_orbit():
    # Finding: Eq. (13) with a = 0.499, x_t = 0.1, x_c = 0.9 is not chaotic; its Circle part
    # (K = 0.5 < 1, Omega = 0.2) is mode-locked and every start falls onto one attracting
    # 5-cycle {0.1046, 0.2514, 0.3850, 0.5563, 0.7940} after a short transient.
    pop = np.asarray(ghho.circle_tent_population(jax.random.key(5), 50, 18))
    assert pop.shape == (50, 18) and pop.min() >= 0 and pop.max() < 1
    again = np.asarray(ghho.circle_tent_population(jax.random.key(5), 50, 18))
    np.testing.assert_array_equal(pop, again)
    other = np.asarray(ghho.circle_tent_population(jax.random.key(6), 50, 18))
    assert not np.array_equal(pop, other)
    orbit = np.array([0.1046, 0.2514, 0.3850, 0.5563, 0.7940])
    tail = pop.reshape(-1)[100:]
    assert np.abs(tail[:, None] - orbit[None]).min(axis=1).max() < 1e-3


def test_global_group_selects_worst():
    fit = jnp.array([3.0, 9.0, 1.0, 7.0, 8.0, 2.0])
    assert np.asarray(ghho.global_group(fit, 2)).tolist() == [False, True, False, False, True, False]
    assert np.asarray(ghho.global_group(fit, 2, "first")).tolist()[:3] == [True, True, False]


@pytest.fixture(scope="module")
def ghho_runs():
    return planning.get_planner("ghho")(MAP, START, GOAL, seeds=[1, 2, 3, 4],
                                         config={**CFG, "shortcut": True})


def test_ghho_solves_small_map(ghho_runs):
    idx = GridIndex.build(MAP.occupancy)
    assert all(r.success for r in ghho_runs)
    for r in ghho_runs:
        assert polyline_free(idx, r.path)
        sc = r.extra["shortcut"]
        assert sc["success"] and sc["length"] <= r.length + 1e-9
        assert polyline_free(idx, np.asarray(sc["path"]))


@pytest.mark.slow
def test_ghho_on_a_movingai_scenario_uses_the_column_encoding():
    """A start/goal pair not in the first/last column: the generalised column encoding (slices
    along the dominant axis), no fall-back to an A* route."""
    from ghho_jax.maps import load_map, read_scen

    gm = load_map(DATA / "random-32-32-10.map")
    entry = read_scen(DATA / "random-32-32-10.scen")[40]
    idx = GridIndex.build(gm.occupancy)
    res = planning.get_planner("ghho")(gm, entry.start, entry.goal, seeds=[0, 1], config=CFG)
    assert all(r.success for r in res), [r.reason for r in res]
    for r in res:
        assert r.extra["encoding"] == "column" and "fallback" not in r.extra
        assert polyline_free(idx, r.path)
        assert r.length >= math.dist(entry.start, entry.goal) - 1e-9
        assert r.length <= 1.5 * entry.optimal_length


def test_faithful_ghho_is_fed_no_exact_planner(monkeypatch):
    """No A*, DP or any-angle call anywhere in the faithful GHHO, also for a start/goal pair that
    is not in the first/last column (the former "auto" encoding used an A* route there)."""
    import sys

    def forbidden(*a, **k):
        raise AssertionError("the faithful GHHO called an exact planner")

    for mod, names in (("ghho_jax.reference.astar", ["astar"]),
                       ("ghho_jax.reference.anyangle", ["anyangle", "solve_anyangle"]),
                       ("ghho_jax.reference.columns", ["column_optimum"]),
                       ("ghho_jax.reference", ["astar", "anyangle", "column_optimum"])):
        for n in names:
            monkeypatch.setattr(sys.modules[mod], n, forbidden)
    res = planning.get_planner("ghho")(MAP, (1, 2), (8, 7), seeds=[0], config=CFG)
    assert res[0].success and res[0].extra["encoding"] == "column"
    with pytest.raises(AssertionError, match="exact planner"):    # the guard does bite
        planning.get_planner("ghho+")(MAP, (1, 2), (8, 7), seeds=[0], config=CFG)


def test_faithful_mutation_leaves_only_feasible_hawks():
    """Every hawk of the initial population and of the final one is collision-free on paper-40
    (mutation, then the discard of moves it could not fix). The check can fail: without the
    discard rule, moves the mutation could not fix stay in the population."""
    import jax
    import jax.numpy as jnp
    from ghho_jax.maps import builtin_scenario
    from ghho_jax.planners import common, hho

    on = {"chaotic_init": True, "segmented": True, "mutation": True}
    sc = builtin_scenario("paper-40")
    params = common.make_params(hho.HHOParams, {**on, **CFG})
    out, spec, prob_np, _, _, _ = common.run_batch("ghho", hho.run, params, sc.grid_map,
                                                   sc.start, sc.goal, [0, 1, 2, 3])
    assert (out.final_fit < float(prob_np.penalty)).all()
    _, _, prob_dev, _ = common.problem_for(sc.grid_map, sc.start, sc.goal, params)
    static = common.static_params(params)
    st = jax.jit(lambda k: hho.init(static, spec, jax.tree.map(jnp.asarray, prob_dev), k))(
        jax.random.key(5))
    assert (np.asarray(st.fit) < float(prob_np.penalty)).all()
    params = common.make_params(hho.HHOParams, {**on, **CFG, "infeasible": "penalty"})
    out, _, prob_np, _, _, _ = common.run_batch("ghho", hho.run, params, sc.grid_map, sc.start,
                                                sc.goal, [0, 1, 2, 3])
    assert (out.final_fit >= float(prob_np.penalty)).any()


@pytest.mark.slow
def test_clearance_option_for_ghho_and_hho():
    from ghho_jax.geometry import path_clearance

    occ = np.zeros((12, 12), bool)
    occ[4:8, 4:8] = True
    occ[0:3, 9] = True
    gm = GridMap(occ)
    for algo in ("ghho", "hho", "ghho+"):
        for c in (0.0, 1.2):
            res = planning.get_planner(algo)(gm, (1, 2), (10, 9), seeds=[0, 1],
                                             config={**CFG, "clearance": c})
            for r in res:
                assert r.success, (algo, c, r.reason)
                assert path_clearance(occ, r.path) >= c
    res = planning.get_planner("ghho")(gm, (1, 2), (10, 9), seeds=[0], config={**CFG, "clearance": 4.0})
    assert not res[0].success and "clearance" in res[0].reason


def test_default_ghho_feasible_on_paper_40_small_budget():
    from ghho_jax.maps import builtin_scenario

    sc = builtin_scenario("paper-40")
    idx = GridIndex.build(sc.grid_map.occupancy)
    res = planning.get_planner("ghho")(sc.grid_map, sc.start, sc.goal, seeds=[0, 1, 2],
                                       config={"population": 10, "iterations": 5})
    assert all(r.success for r in res), [r.reason for r in res]
    for r in res:
        assert r.extra["n_bad"] == 0 and polyline_free(idx, r.path)
    again = planning.get_planner("ghho")(sc.grid_map, sc.start, sc.goal, seeds=[2, 1, 0],
                                         config={"population": 10, "iterations": 5})
    np.testing.assert_array_equal(again[1].path, res[1].path)    # a run depends on its seed only
    np.testing.assert_array_equal(again[0].path, res[2].path)
    assert again[0].extra["curve"] == res[2].extra["curve"]


def test_a_run_whose_levy_draw_has_zero_radius_returns_a_feasible_path():
    # paper-50, (37, 16) -> (0, 38), seed 170845, the suites' clearance: a Levy step of this run
    # was NaN (hho.levy_step), its hawk became the rabbit and the host decode raised IndexError
    from ghho_jax.maps.builtin import builtin_map

    gm = builtin_map("paper-50")
    res = planning.get_planner_each("ghho")([gm], [(37, 16)], [(0, 38)], seeds=[170845],
                                             config={"clearance": 0.326})
    assert res[0].success, res[0].reason
    assert res[0].extra["n_bad"] == 0 and math.isfinite(res[0].length)


def test_improved_preset_keeps_the_raw_result_and_is_never_longer():
    from ghho_jax.reference import anyangle

    res = planning.get_planner("ghho+")(MAP, START, GOAL, seeds=[1, 2], config=CFG)
    idx = GridIndex.build(MAP.occupancy)
    opt = anyangle(MAP.occupancy, START, GOAL)[1]
    for r in res:
        assert r.success and r.algo == "ghho+" and polyline_free(idx, r.path)
        assert r.length <= r.extra["raw"]["length"] + 1e-9
        assert r.extra["refine_s"] >= 0
        assert r.length == pytest.approx(opt, rel=5e-3)
    # no column path (a wall with a gap behind the start): ghho+ falls back to the refined A* route
    walled = GridMap(np.array([[c == "#" for c in r] for r in ["...#..", "...#..", "...#..", "......"]]))
    (r,) = planning.get_planner("ghho+")(walled, (1, 0), (4, 0), seeds=[0], config=CFG)
    assert r.success and r.extra["fallback"] == "astar+refine" and "no column path" in r.extra["ghho_reason"]
    with pytest.raises(planning_error()):
        planning.get_planner("ghho+")(MAP, START, GOAL, seeds=[0], config={"refine_top": 0})


def planning_error():
    from ghho_jax.errors import InputError
    return InputError


@pytest.mark.slow
def test_plan_many_matches_single_problem_runs_and_reports_unreachable():
    from ghho_jax.maps.gridmap import GridMap
    from ghho_jax.planning import get_planner, get_planner_many

    occ = np.zeros((16, 16), bool)
    occ[4:12, 7] = True
    occ[14, 0:3] = True
    occ[15, 2] = True                      # cell (0, 15) is walled in: unreachable goal
    occ[13, 0] = True
    gm = GridMap(occ)
    cfg = {"population": 8, "iterations": 8}
    starts = [(1, 1), (2, 8), (1, 1)]
    goals = [(14, 14), (13, 9), (0, 15)]
    seeds = [0, 1, 3]
    many = get_planner_many("ghho")(gm, starts, goals, seeds=seeds, config=cfg)
    assert [r.seed for r in many] == seeds
    assert not many[2].success and "no column path" in many[2].reason
    assert many[1].success and tuple(many[1].path[-1]) == (13.5, 9.5)
    for s, g, sd, r in zip(starts[:1], goals[:1], seeds[:1], many[:1]):
        one = get_planner("ghho")(gm, s, g, seeds=[sd], config=cfg)[0]
        assert r.success == one.success
        if r.success:
            assert r.length == pytest.approx(one.length, rel=1e-5)
            assert tuple(r.path[0]) == (s[0] + 0.5, s[1] + 0.5)


@pytest.mark.slow
def test_a_run_does_not_depend_on_its_batch_on_the_cpu():
    """Same seed, same result, whatever the batch size or the position in it: on the CPU the
    planners run at the fixed width ``CPU_DEVICE_BATCH`` by default (at the whole-shard width,
    ``device_batch=0``, 4 of these 6 runs changed in their last bits in a batch of 9).

    Run in a subprocess at XLA's default optimisation level: the width dependence comes from the
    LLVM code generation that the rest of the suite turns down to save compile time
    (tests/conftest.py), so only the users' compilation can show it."""
    code = textwrap.dedent("""
        import json, os
        import jax
        from ghho_jax import planning
        from ghho_jax.maps import builtin_scenario
        from ghho_jax.planners.common import CPU_DEVICE_BATCH, default_device_batch

        assert jax.default_backend() != "cpu" or default_device_batch() == CPU_DEVICE_BATCH
        sc = builtin_scenario("paper-20")

        def plan(seeds):
            rs = planning.get_planner("ghho")(sc.grid_map, sc.start, sc.goal, seeds=seeds,
                                              config={"population": 8, "iterations": 8})
            return {s: [float(r.extra["fitness"]), [float(c) for c in r.extra["curve"]],
                        r.path.tobytes().hex()] for s, r in zip(seeds, rs)}

        base = plan(list(range(6)))
        diff = []
        for seeds in ([2], [5, 4, 3, 2, 1, 0], list(range(9))):
            got = plan(seeds)
            diff.append([s for s in seeds if s in base and got[s] != base[s]])
        print(json.dumps({"diff": diff, "xla_flags": os.environ.get("XLA_FLAGS", "")}))
    """)
    out = run_json_script(code, env={**os.environ, "XLA_FLAGS": without_test_xla_opt(
        os.environ.get("XLA_FLAGS", ""))})
    assert "optimization_level" not in out["xla_flags"]
    assert out["diff"] == [[], [], []]
