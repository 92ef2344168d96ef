"""Navigation (ghho_jax.nav): doors, replanning, the runner's invariants, replay, bad input.

Worlds: two rooms of a 6 x 4 m floor on 0.1 m cells split by a wall with doors, the QBot 2e
(radius 0.176 m). The global plans come from the exact any-angle planner (``global_algo``) so that
the tests are about the controller, not the global search."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ghho_jax.errors import InputError
from ghho_jax.maps import GridMap
from ghho_jax.nav import replay
from ghho_jax.nav.navigate import controller_config, navigate
from ghho_jax.scenarios import Scenario

RES = 0.1
H, W = 40, 60


def rooms(doors, boxes=(), moving=()):
    """A wall at x = 3.0-3.2 m with the given doors (bottom y in m, width in m)."""
    occ = np.zeros((H, W), bool)
    occ[:, 30:32] = True
    for y0, width in doors:
        occ[int(round(y0 / RES)):int(round((y0 + width) / RES)), 30:32] = False
    gm = GridMap(occ, RES, name="rooms")
    return Scenario("rooms", gm, (8, 20), (52, 20), np.asarray(boxes, int).reshape(-1, 4),
                    np.asarray(moving, float).reshape(-1, 7), "qbot2e")


def test_a_door_two_radii_and_0_3_m_wide_is_crossed():
    r = 0.176
    width = 2 * r + 0.3                                  # 0.652 m: 7 cells
    sc = rooms([(1.65, 0.7)])
    assert width <= 0.7
    for planner in ("ghho-dwa-replan", "ghho-dwa"):
        res = navigate(sc, planner, [0], global_algo="anyangle")
        e = res.episodes[0]
        assert e["reached"] and not e["collision"], (planner, e)
        assert e["gap"] > 0.0
        x = res.traces["x"][0][res.traces["valid"][0]]
        assert x.min() < 3.0 < x.max()                   # it went through the wall's line


def test_replanning_finds_the_other_door_when_the_planned_one_is_closed():
    """Door 1 (on the straight line) is closed by an unknown box; ghho-dwa-replan senses it,
    replans on what it knows and goes through door 2."""
    sc = rooms([(1.65, 0.7), (0.3, 0.7)], boxes=[[29, 16, 33, 24]])
    res = navigate(sc, "ghho-dwa-replan", [0], global_algo="anyangle")
    e = res.episodes[0]
    assert e["reached"] and not e["collision"] and e["replans"] >= 1, e
    v = res.traces["valid"][0]
    x, y = res.traces["x"][0][v], res.traces["y"][0][v]
    cross = np.argmin(np.abs(x - 3.1))
    assert y[cross] < 1.0                                # through door 2 (y 0.3-1.0 m)
    assert res.route_logs[0] and res.route_logs[0][0][1] is not None
    paper = navigate(sc, "ghho-dwa", [0], global_algo="anyangle").episodes[0]
    assert paper["replans"] == 0                         # the paper's mode never replans


def test_no_way_left_when_the_only_door_is_closed():
    sc = rooms([(1.65, 0.7)], boxes=[[29, 16, 33, 24]])
    res = navigate(sc, "ghho-dwa-replan", [0], global_algo="anyangle")
    e = res.episodes[0]
    assert e["failure"] == "no way left" and e["way"] is False and not e["reached"]


def _crossing_y(route_m):
    """Where a route (m) crosses the wall's line x = 3.1 m."""
    pts = np.asarray(route_m.pts[:int(route_m.n)], float)
    k = int(np.nonzero(np.diff(np.sign(pts[:, 0] - 3.1)))[0][0])
    a, b = pts[k], pts[k + 1]
    return a[1] + (3.1 - a[0]) / (b[0] - a[0]) * (b[1] - a[1])


def test_avoid_discs_replans_round_a_disc_that_patrols_the_door():
    """Option avoid_discs: a replan asked for beside a disc sweeping across door 1 goes through
    door 2; without the option, or where the disc patrols the only door, through door 1."""
    from ghho_jax.nav.planning import Replanner

    disc = [[26, 14, 26, 26, 0.3, 0.2, 0.0]]             # sweeps door 1's approach, x = 2.6 m
    two = rooms([(1.65, 0.7), (0.3, 0.7)], moving=disc)
    one = rooms([(1.65, 0.7)], moving=disc)
    robot = np.array([2.0, 2.0, 0.0, 0.0, 0.0])            # 0.6 m before the sweep
    sensed = np.zeros(0, bool)
    for sc, avoid, door in ((two, 1.5, "2"), (two, 0.0, "1"), (one, 1.5, "1")):
        cfg = controller_config("ghho-dwa-replan", "qbot2e", {"avoid_discs": avoid})
        route = Replanner([sc], "anyangle", [0], cfg)(0, robot, sensed, 0.0)
        y = _crossing_y(route)
        assert (y < 1.0) if door == "2" else (1.65 < y < 2.35), (avoid, door, y)


def test_avoid_discs_lets_a_robot_standing_in_the_sweep_leave_it():
    """A robot standing in the middle of the disc's sweep before door 1: the replan's route
    leaves the sweep on a short straight segment and goes through door 2 (before, the sweeps
    were dropped because the robot's own cell was in them, and every replan sent it through
    door 1 again)."""
    from ghho_jax.nav.planning import Replanner

    disc = [[26, 14, 26, 26, 0.3, 0.2, 0.0]]
    two = rooms([(1.65, 0.7), (0.3, 0.7)], moving=disc)
    robot = np.array([2.6, 2.0, 0.0, 0.0, 0.0])            # in the sweep
    cfg = controller_config("ghho-dwa-replan", "qbot2e", {"avoid_discs": 1.5})
    route = Replanner([two], "anyangle", [0], cfg)(0, robot, np.zeros(0, bool), 0.0)
    assert _crossing_y(route) < 1.0


def test_the_way_is_tested_exactly_unless_the_drive_showed_it(monkeypatch):
    """A reached episode that never came within the radius of anything shows the way; every
    other episode gets the exact test, once per distinct scenario."""
    from ghho_jax.nav import navigate as nav

    open_ = rooms([(1.65, 0.7)])
    closed = rooms([(1.65, 0.7)], boxes=[[29, 16, 33, 24]])
    calls = []
    real = nav.has_way
    monkeypatch.setattr(nav, "has_way", lambda sc, r: calls.append(sc) or real(sc, r))
    r = 0.176
    out = {"reached": np.array([True, True, False, False, False]),
           "collision": np.zeros(5, bool),
           "min_clear": np.array([r + 0.1, r - 0.01, r + 0.1, r + 0.1, r + 0.1])}
    ways = nav.episode_ways([open_, open_, closed, closed, open_], r, out, np.ones(5, bool))
    assert ways == [True, True, False, False, True]
    assert [id(c) for c in calls] == [id(open_), id(closed)]   # contact -> exact; closed once


@pytest.mark.slow
def test_results_only_run_equals_the_traced_run_and_a_batch_equals_its_episodes():
    sc = rooms([(1.65, 0.7), (0.3, 0.7)], boxes=[[29, 16, 33, 24]],
               moving=[[40, 5, 40, 35, 0.3, 0.25, 0.0]])
    other = dataclasses.replace(sc, goal=(52, 35), name="rooms-2")
    both = navigate([sc, other], "ghho-dwa-replan", [0, 1], global_algo="anyangle", traces=False)
    alone = navigate(sc, "ghho-dwa-replan", [0], global_algo="anyangle", traces=True)
    keys = ("reached", "collision", "failure", "steps", "replans", "time_s", "length")
    assert {k: both.episodes[0][k] for k in keys} == {k: alone.episodes[0][k] for k in keys}
    assert both.traces is None and alone.traces is not None
    assert int(alone.traces["valid"][0].sum()) == alone.episodes[0]["steps"]


def test_identical_episodes_run_once_and_each_seed_gets_its_row():
    from ghho_jax.nav.navigate import distinct_episodes

    sc = rooms([(1.65, 0.7)], moving=[[40, 5, 40, 35, 0.3, 0.25, 0.0]])
    other = dataclasses.replace(sc, goal=(52, 35), name="rooms-2")
    batch = navigate([sc, other, sc], "ghho-dwa", [3, 4, 5], global_algo="anyangle")
    alone = [navigate(s, "ghho-dwa", [seed], global_algo="anyangle")
             for s, seed in ((sc, 3), (other, 4), (sc, 5))]
    keys = ("seed", "reached", "failure", "steps", "time_s", "length", "min_clearance", "turns")
    for row, one in zip(batch.episodes, alone):
        assert {k: row[k] for k in keys} == {k: one.episodes[0][k] for k in keys}
    for i in (0, 2):
        assert np.array_equal(batch.traces["x"][i][batch.traces["valid"][i]],
                              alone[i].traces["x"][0][alone[i].traces["valid"][0]])
    r = [batch.routes[i] for i in range(3)]
    from ghho_jax.dwa import controller as ctl
    routes = [ctl.make_route(np.asarray(p)) for p in r]
    starts = np.zeros((3, 5))
    assert list(distinct_episodes([sc, other, sc], routes, starts, [True] * 3)) == [0, 1, 0]
    assert distinct_episodes([sc, other], routes[:2], starts[:2], [True] * 2) is None


def test_replay_reproduces_every_decision_through_a_replan():
    sc = rooms([(1.65, 0.7), (0.3, 0.7)], boxes=[[29, 16, 33, 24]])
    res = navigate(sc, "ghho-dwa-replan", [0], global_algo="anyangle")
    rep = replay.replay(res, 0)
    v = res.traces["valid"][0]
    assert len(rep.v) == int(v.sum()) + 1
    assert replay.agreement(rep, res.traces["v"][0][v], res.traces["w"][0][v]) == 1.0
    assert rep.candidates.shape[-1] == 2 and rep.sector is not None
    logs = replay.episode_logs(res, candidates=True)
    assert logs[0].n_steps == len(rep.v) and logs[0].candidates is not None


def test_bad_input_names_the_field():
    sc = rooms([(1.65, 0.7)])
    for kwargs, field in ((dict(planner="magic"), "planner"), (dict(backend="cuda"), "backend"),
                          (dict(overrides={"nope": 1}), "override"),
                          (dict(profile="tank"), "profile"), (dict(seeds=[-1]), "seed")):
        args = dict(planner="ghho-dwa-replan", seeds=[0])
        args.update(kwargs)
        with pytest.raises(InputError, match=field):
            navigate(sc, args.pop("planner"), args.pop("seeds"), **args)
    with pytest.raises(InputError, match="planner"):
        controller_config("fast")


def test_the_public_evaluate_api_rows_summary_and_json():
    """``ghho_jax.evaluate``: one row per seed with the optimum and the time over it, the
    summary of those rows, and a JSON form that round-trips."""
    import json

    import ghho_jax
    from ghho_jax.nav.stats import summarise

    sc = rooms([(1.65, 0.7)])
    ev = ghho_jax.evaluate(sc, "ghho-dwa-replan", [0, 1], global_algo="anyangle")
    assert len(ev.rows) == 2 and ev.seeds == [0, 1]
    r = ev.rows[0]
    assert r["reached"] and r["optimum"] == pytest.approx(4.4, abs=0.5)
    v_max = ev.config["dwa"]["v_max"]
    assert v_max == 1.5                                  # the default profile: Table 9
    assert r["time_over_optimum"] == pytest.approx(r["time_s"] / (r["optimum"] / v_max), rel=1e-6)
    assert ev.summary == summarise(ev.rows)
    d = json.loads(json.dumps(ev.to_json()))
    assert d["rows"][1]["seed"] == 1 and d["config"]["dwa"]["v_max"] == v_max
    cols = ev.to_frame()
    assert list(cols["seed"]) == [0, 1]


def test_evaluate_gives_the_time_over_the_true_map_optimum_too():
    """With door 1 closed by an unknown box the shortest way that exists runs through door 2:
    the true-map optimum is longer than the known map's and the time over it smaller."""
    import ghho_jax

    sc = rooms([(1.65, 0.7), (0.3, 0.7)], boxes=[[29, 16, 33, 24]])
    r = ghho_jax.evaluate(sc, "ghho-dwa-replan", [0], profile="qbot2e", global_algo="anyangle",
                          true_optimum=True).rows[0]
    assert r["reached"] and r["true_optimum"] > r["optimum"] + 0.5
    assert r["time_over_true_optimum"] < r["time_over_optimum"]
