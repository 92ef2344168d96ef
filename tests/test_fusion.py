"""Scenarios and the GHHO-DWA fusion on small worlds (kinematic backend)."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from ghho_jax.errors import InputError
from ghho_jax.maps import GridMap, builtin_scenario
from ghho_jax.scenarios import (Scenario, get_scenario, moving_position, random_scenario,
                                scenario_names)


def small_scenario(boxes=(), moving=()) -> Scenario:
    occ = np.zeros((14, 14), bool)
    occ[5:9, 5:9] = True          # a known block in the middle
    gm = GridMap(occ, resolution=1.0, name="small")
    return Scenario("small", gm, (1, 1), (12, 12), np.asarray(boxes, int).reshape(-1, 4),
                    np.asarray(moving, float).reshape(-1, 7), "qbot2e", None, "test world")


def test_named_scenarios_are_valid():
    for name in scenario_names():
        sc = get_scenario(name)
        truth = sc.true_occupancy()
        assert not truth[sc.start[1], sc.start[0]] and not truth[sc.goal[1], sc.goal[0]]
        from ghho_jax.reference import astar

        path, _ = astar(truth, sc.start, sc.goal)
        assert path is not None, name
    assert len(get_scenario("unknown-0").unknown_boxes) == 0
    assert len(get_scenario("unknown-1").unknown_boxes) == 1
    assert len(get_scenario("unknown-many").unknown_boxes) == 3
    assert all(len(get_scenario(f"dynamic-{i}").moving) >= 1 for i in range(1, 5))
    assert get_scenario("lab").profile == "qbot2e"
    # the unknown obstacles lie on the route the default GHHO really plans (seeds 0-4): each box
    # of unknown-1 / unknown-many is within 1.5 cells of every one of those global paths
    from ghho_jax.fusion import global_plans

    plans = global_plans(get_scenario("unknown-0"), "ghho", list(range(5)), {})
    assert all(p.success for p in plans)
    for name in ("unknown-1", "unknown-many"):
        for x0, y0, x1, y1 in get_scenario(name).unknown_boxes:
            for p in plans:
                dense = np.concatenate([a + np.linspace(0, 1, 50)[:, None] * (b - a)
                                        for a, b in zip(p.path[:-1], p.path[1:])])
                qx = np.maximum(np.maximum(x0 - dense[:, 0], dense[:, 0] - x1), 0)
                qy = np.maximum(np.maximum(y0 - dense[:, 1], dense[:, 1] - y1), 0)
                assert np.hypot(qx, qy).min() <= 1.5, (name, p.seed)


def test_unknown_scenario_name():
    with pytest.raises(InputError, match="scenario"):
        get_scenario("nope")


def test_moving_position_ping_pong():
    mov = np.array([[0.0, 0.0, 4.0, 0.0, 1.0, 0.3, 0.0], [0.0, 0.0, 4.0, 0.0, 1.0, 0.3, 2.0]])
    for t, expect in ((0.0, 0.0), (2.0, 2.0), (4.0, 4.0), (6.0, 2.0), (8.0, 0.0), (9.0, 1.0)):
        assert moving_position(mov, t)[0, 0] == pytest.approx(expect)
    assert moving_position(mov, 0.0)[1, 0] == pytest.approx(2.0)  # phase shifts the start


def test_random_scenario_reproducible_and_safe():
    gm = builtin_scenario("paper-50").grid_map
    a = random_scenario(gm, 7, n_unknown=3, n_moving=2)
    b = random_scenario(gm, 7, n_unknown=3, n_moving=2)
    assert a.start == b.start and a.goal == b.goal
    assert np.array_equal(a.unknown_boxes, b.unknown_boxes) and np.array_equal(a.moving, b.moving)
    c = random_scenario(gm, 8, n_unknown=3, n_moving=2)
    assert (a.start, a.goal) != (c.start, c.goal) or not np.array_equal(a.unknown_boxes, c.unknown_boxes)
    for sc in (a, c):
        truth = sc.true_occupancy()
        assert not truth[sc.start[1], sc.start[0]] and not truth[sc.goal[1], sc.goal[0]]
        assert len(sc.unknown_boxes) == 3 and len(sc.moving) == 2
        for x0, y0, x1, y1 in sc.unknown_boxes:
            for cx, cy in (sc.start, sc.goal):
                assert not (x0 - 3 <= cx < x1 + 3 and y0 - 3 <= cy < y1 + 3)
    json.dumps(a.as_dict())


def test_random_scenario_too_many_obstacles():
    occ = np.zeros((6, 30), bool)
    occ[:, 14] = True
    occ[2, 14] = False            # a single one-cell door
    gm = GridMap(occ, name="door")
    with pytest.raises(InputError, match="n_unknown|map"):
        random_scenario(gm, 0, n_unknown=40, n_moving=0, max_tries=20, min_distance=20)


@pytest.fixture(scope="module")
def nav_results():
    from ghho_jax.fusion import navigate

    sc = small_scenario(boxes=[[9, 9, 11, 10]])
    common = dict(max_steps=400, global_config={"population": 20, "iterations": 30})
    return {p: navigate(sc, p, [0, 1], **common) for p in ("ghho", "ghho-dwa")}, sc


@pytest.mark.slow
def test_fusion_episode_fields(nav_results):
    results, sc = nav_results
    for planner, res in results.items():
        assert len(res.episodes) == 2
        for e in res.episodes:
            assert set(e) >= {"seed", "reached", "collision", "stuck", "time_s", "length", "turns",
                              "smoothness", "min_clearance"}
            if e["reached"]:
                assert e["time_s"] > 0 and e["length"] > 0
                assert not e["collision"]


def test_ghho_dwa_uses_key_points_as_subgoals(nav_results):
    from ghho_jax.dwa import default_config
    from ghho_jax.fusion import dwa_config, subgoals_from_path
    from ghho_jax.geometry import clearance_field, sample_field
    from ghho_jax.metrics import key_points

    results, sc = nav_results
    gm = sc.grid_map
    res = results["ghho-dwa"]
    cfg = dwa_config(sc, "ghho-dwa")
    field = clearance_field(gm.occupancy, 4) * gm.resolution
    goal = gm.to_world(np.asarray(sc.goal) + 0.5)
    checked = 0
    for path, kp in zip(res.global_paths, res.key_points):
        if path is None:
            continue
        checked += 1
        every = gm.to_world(key_points(path))
        assert np.allclose(kp[-1], goal)                         # the goal last, never moved
        # the paper's rule (no navigation fixes): exactly the key points after the start
        faithful = default_config(profile=sc.profile, nav_fixes=False)
        assert np.allclose(subgoals_from_path(gm, path, faithful), every[1:])
        assert np.allclose(subgoals_from_path(gm, path), every[1:])
        # with the fixes: densified legs, points moved to >= subgoal_clearance (when the search
        # disc holds such a point), each near the key-point polyline, spaced about subgoal_spacing
        inner = kp[:-1]
        c = sample_field(field, 4, gm.to_grid(inner))
        seg_a, seg_b = every[:-1], every[1:]
        d = np.min([np.hypot(*(inner - (a + np.clip(np.sum((inner - a) * (b - a), 1) / max(np.sum((b - a) ** 2), 1e-12),
                                                        0, 1)[:, None] * (b - a))).T)
                    for a, b in zip(seg_a, seg_b)], axis=0)
        assert np.all(d <= 2 * cfg.subgoal_clearance + 1e-6)
        assert np.mean(c >= cfg.subgoal_clearance - 1e-6) > 0.9
        steps = np.hypot(*np.diff(np.vstack([every[:1], kp]), axis=0).T)
        assert np.all(steps <= cfg.subgoal_spacing + 4 * cfg.subgoal_clearance + 1e-6)
        assert len(kp) >= len(every) - 1
    assert checked


def test_summary_confidence_intervals():
    from ghho_jax.fusion import summarise, wilson_interval

    lo, hi = wilson_interval(95, 100)
    assert 0.88 < lo < 0.95 < hi < 0.99
    rows = [{"reached": i % 2 == 0, "collision": False, "stuck": i % 2 == 1, "time_s": 10.0 + i,
             "length": 20.0, "turns": 2, "smoothness": 1.0, "min_clearance": 0.5} for i in range(10)]
    sm = summarise(rows, optimum=10.0)
    assert sm["reached_rate"] == 0.5 and sm["length_over_optimum"]["mean"] == pytest.approx(2.0)
    assert sm["time_s"]["ci95"][0] < sm["time_s"]["mean"] < sm["time_s"]["ci95"][1]


def test_bad_navigation_input():
    from ghho_jax.fusion import navigate

    sc = small_scenario()
    with pytest.raises(InputError, match="planner"):
        navigate(sc, "teleport", [0])
    with pytest.raises(InputError, match="backend"):
        navigate(sc, "dwa", [0], backend="warp")
    with pytest.raises(InputError, match="seed"):
        navigate(sc, "dwa", [-1])
    with pytest.raises(InputError, match="max_steps"):
        navigate(sc, "dwa", [0], max_steps=0)


@pytest.mark.slow
def test_replanning_resumes_and_sees_obstacles():
    from ghho_jax.fusion import navigate
    from ghho_jax.replan import _advance, _sensed_boxes

    # unit pieces: sensing and time carry-over of the moving discs
    boxes = np.array([[5.0, 5.0, 6.0, 6.0], [20.0, 20.0, 21.0, 21.0]])
    seen = _sensed_boxes(boxes, np.array([[1.0, 1.0], [2.0, 5.5]]), 5.0)
    assert seen.tolist() == [True, False]
    mov = np.array([[0, 0, 4, 0, 1.0, 0.3, 0.5]])
    assert np.allclose(moving_position(_advance(mov, 2.0), 0.0), moving_position(mov, 2.0))
    # a wall of unknown cells across the corridor the global path uses
    occ = np.zeros((12, 16), bool)
    occ[0:8, 7:9] = True                               # known wall with a gap at the top
    gm = GridMap(occ, resolution=0.5, name="gap")
    sc = Scenario("gap", gm, (1, 1), (14, 1), np.array([[7, 8, 9, 10]]), np.zeros((0, 7)), "qbot2e", None,
                  "unknown block in most of the gap the known shortest path uses")
    faithful = {"nav_fixes": False}  # the paper's DWA: radius subgoal switching, no extra fixes
    plain = navigate(sc, "ghho-dwa", [0], global_algo="astar", max_steps=900,
                     dwa_overrides=faithful).episodes[0]
    replan = navigate(sc, "ghho-dwa-replan", [0], global_algo="astar", max_steps=900,
                      dwa_overrides=faithful).episodes[0]
    assert not plain["reached"] and plain["stuck"]        # the paper's system cannot adapt here
    assert replan["reached"] and not replan["collision"]  # the replanning variant gets through


def test_random_scenario_passable_boxes_leave_a_short_way_round():
    from ghho_jax.scenarios import _route_length

    gm = builtin_scenario("paper-50").grid_map
    for seed in range(3):
        sc = random_scenario(gm, seed, n_unknown=3, n_moving=0, profile="qbot2e", max_detour=0.15)
        known = _route_length(gm.occupancy, sc.start, sc.goal, 0.176, 1.0)
        true = _route_length(sc.true_occupancy(), sc.start, sc.goal, 0.176, 1.0)
        assert len(sc.unknown_boxes) == 3 and true <= 1.15 * known + 1e-9
    with pytest.raises(InputError, match="max_detour"):
        random_scenario(gm, 0, max_detour=-1.0)


def test_corridor_passable_tells_a_closed_corridor_from_a_local_detour():
    from ghho_jax.scenarios import corridor_passable

    # a wall across the map with two gaps: the known route takes the gap at x = 2; the far gap is
    # at x = 17
    occ = np.zeros((12, 20), bool)
    occ[6, :] = True
    occ[6, 2] = occ[6, 17] = False
    gm = GridMap(occ, resolution=1.0, name="two-gaps")

    def scenario(boxes):
        return Scenario("t", gm, (2, 1), (2, 10), np.asarray(boxes, int).reshape(-1, 4),
                        np.zeros((0, 7)), "qbot2e", None, "")

    assert corridor_passable(scenario([]), 1.0)
    beside = scenario([[1, 3, 2, 4]])        # a box beside the route: a way round close to it
    assert corridor_passable(beside, 2.0)
    closed = scenario([[2, 6, 3, 7]])        # a box in the route's gap: the way round is 15 m off
    assert not corridor_passable(closed, 3.0)
    assert corridor_passable(closed, 16.0)
    with pytest.raises(InputError, match="width"):
        corridor_passable(closed, float("nan"))


def test_offset_points_moves_corner_key_points_off_the_walls():
    from ghho_jax.fusion import offset_points
    from ghho_jax.geometry import clearance_field, sample_field
    from ghho_jax.maps.gridmap import GridMap

    occ = np.zeros((10, 10), bool)
    occ[4:6, 4:6] = True                               # a 2 x 2 block, corners at 4 and 6
    gm = GridMap(occ, resolution=0.5)
    corner = np.array([[2.0, 2.0], [3.0, 3.0], [0.6, 4.5]])   # block corner, block corner, open
    out = offset_points(gm, corner, 0.4)
    field = clearance_field(occ, 4) * 0.5
    c = sample_field(field, 4, gm.to_grid(out))
    assert np.all(c >= 0.4 - 1e-9)
    assert np.all(np.hypot(*(out - corner).T) <= 0.8 + 1e-9)
    # a point that already has the clearance stays where it is
    assert np.allclose(offset_points(gm, out, 0.4), out)
    # to the NEAREST such point: a corner point moves by the clearance itself (one search step)
    moved = np.hypot(*(out[:2] - corner[:2]).T)
    assert np.all(moved <= 0.4 + 0.5 / 8 + 1e-9) and np.all(moved >= 0.4 - 0.5 / 8)
    assert np.allclose(out[2], corner[2]) or sample_field(field, 4, gm.to_grid(corner[2:]))[0] < 0.4


def test_replan_options_are_checked():
    sc = small_scenario()
    from ghho_jax.fusion import navigate_batch
    with pytest.raises(InputError, match="replan_options"):
        navigate_batch([sc], "ghho-dwa", [0], replan_options={"max_replans": 3})
    with pytest.raises(InputError, match="unknown keys"):
        navigate_batch([sc], "ghho-dwa-replan", [0], replan_options={"max_replan": 3})


def test_failure_analysis_classes(tmp_path):
    import runpy
    from pathlib import Path
    from types import SimpleNamespace

    script = runpy.run_path(str(Path(__file__).resolve().parents[1] / "eval" / "failure_analysis.py"))
    classify = script["classify"]
    args = SimpleNamespace(corridor_width=3.0, orbit_window=20.0, orbit_turns=2.0)
    sc = small_scenario()
    n = 300
    base = {"x": np.linspace(1.5, 3.0, n), "y": np.linspace(1.5, 3.0, n), "valid": np.ones(n, bool),
            "clearance": np.full(n, 1.0)}
    stuck = {"collision": False, "reason": "stuck"}
    spin = dict(base, theta=np.linspace(0.0, 4.5 * 2 * np.pi, n))     # 3 turns in the last 20 s
    straight = dict(base, theta=np.full(n, 0.7))
    wedged = dict(straight, clearance=np.full(n, 0.19))
    assert classify(stuck, sc, spin, 0.1, 0.176, args) == "orbit"
    assert classify(stuck, sc, straight, 0.1, 0.176, args) == "other"
    assert classify(stuck, sc, wedged, 0.1, 0.176, args) == "wedged"
    assert classify({"collision": True}, sc, straight, 0.1, 0.176, args) == "collision"
    # the whole script on three dwa episodes (no global planner to compile)
    out = tmp_path / "fa.json"
    assert script["main"](["--planner", "dwa", "--n", "3", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["episodes"]
    assert len(rows) == 3 and all((r["class"] is None) == r["reached"] for r in rows)
    assert all(r["class"] in (None,) + script["CLASSES"] for r in rows)
