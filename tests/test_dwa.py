"""DWA local planner: config validation, world, one control step, the paper's behaviours.

Scenario worlds share one shape (56 x 60 cells of 1 m, one unknown box, one moving obstacle slot) so
each configuration compiles once for the whole module (``_episode_fn`` is cached by config and
``max_steps``)."""
from __future__ import annotations

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ghho_jax.dwa import (costs, default_config, dwa_step, episode_metrics, jitted_step,
                          make_world, run_episode, run_episodes, stack_worlds)
import importlib

episode_mod = importlib.import_module("ghho_jax.dwa.episode")
from ghho_jax.dwa.world import moving_state
from ghho_jax.errors import InputError
from ghho_jax.maps.gridmap import GridMap

H, W = 56, 60
CY = H // 2
STEPS = 400
DATA = Path(__file__).parent / "data"


def world_of(occ, **kw):
    kw.setdefault("max_unknown", 1)
    kw.setdefault("max_moving", 1)
    return make_world(GridMap(occ), **kw)


def empty():
    return np.zeros((H, W), bool)


def fig6_world():
    occ = empty()
    occ[CY - 3:CY + 3, 25] = True          # a 6 m wall across the straight line start -> goal
    return world_of(occ)


def fig7_world():
    occ = empty()
    occ[CY - 6:CY + 7, 30] = True          # bottom of the U
    occ[CY - 6, 23:31] = True              # the two arms, opening towards the start
    occ[CY + 6, 23:31] = True
    return world_of(occ)


def run(cfg, world, start, goal, **kw):
    res, tr = run_episode(cfg, world, start, goal, max_steps=STEPS, **kw)
    return episode_metrics(res, tr, cfg), tr


@pytest.fixture(scope="module")
def cfgs():
    return {"trad": default_config(variant="traditional"), "impr": default_config(),
            "sector": default_config(use_dynamic_weighting=False),
            "noattr": default_config(use_attraction=False)}


# --------------------------------------------------------------------------- configuration
def test_defaults_are_table_8_and_9():
    c = default_config()
    assert (c.alpha, c.beta, c.gamma, c.epsilon) == (0.05, 0.1, 0.3, 0.2)
    assert c.v_max == 1.5 and math.isclose(math.degrees(c.w_max), 20.0)
    assert c.acc_v == 0.2 and math.isclose(math.degrees(c.acc_w), 50.0)
    assert c.v_res == 0.02 and math.isclose(math.degrees(c.w_res), 1.0)
    assert c.dt == 0.1 and c.horizon == 3.0 and c.n_steps == 30
    assert c.samples == (3, 11)
    t = default_config(variant="traditional")
    assert not (t.use_sector or t.use_dynamic_weighting or t.use_attraction)
    q = default_config("qbot2e")
    assert q.radius == 0.176 and q.v_max == 0.7 and math.isclose(math.degrees(q.w_max), 180.0)
    assert default_config(n_v=20, n_w=20).n_samples == 400
    assert hash(c) == hash(default_config())          # static, hashable: one compile per config


@pytest.mark.parametrize("bad", [dict(v_max=0.0), dict(v_max=-1.0), dict(acc_v=0.0),
                                 dict(w_res=0.0), dict(v_res=-0.02), dict(dt=0.0),
                                 dict(w_max=float("nan")), dict(n_v=1), dict(acc_v=0.01, brake_v=0.01),
                                 dict(acc_w=1e-4, brake_w=1e-4), dict(v_min=2.0),
                                 dict(variant="fancy"), dict(no_such_field=1),
                                 dict(trap_min_run=99)])
def test_bad_config_raises(bad):
    with pytest.raises(InputError):
        default_config(**bad)


# --------------------------------------------------------------------------- world
def test_make_world_validates_shapes():
    occ = empty()
    with pytest.raises(InputError):
        make_world(GridMap(occ), unknown_boxes=[[1, 2, 3]])
    with pytest.raises(InputError):
        make_world(GridMap(occ), unknown_boxes=[[3, 3, 1, 1]])
    with pytest.raises(InputError):
        make_world(GridMap(occ), moving=np.zeros((2, 5)))
    with pytest.raises(InputError):
        make_world(GridMap(occ), moving=[[0, 0, 1, 1, -1.0, 0.5]])
    with pytest.raises(InputError):
        make_world(GridMap(occ), unknown_boxes=[[1, 1, 2, 2], [3, 3, 4, 4]], max_unknown=1)
    with pytest.raises(InputError):
        make_world(GridMap(occ), unknown_cells=[[W + 3, 0]])
    w = make_world(GridMap(occ), unknown_cells=[[4, 5]], moving=[[0, 0, 4, 0, 1.0, 0.5]],
                   max_unknown=3, max_moving=2)
    assert w.boxes.shape == (3, 4) and w.moving.shape == (2, 9)      # [..., r, hx, hy, phase]
    assert np.asarray(w.box_valid).tolist() == [True, False, False]
    np.testing.assert_allclose(np.asarray(w.boxes[0]), [4, 5, 5, 6])


def test_moving_obstacle_goes_back_and_forth():
    w = make_world(GridMap(empty()), moving=[[10, 10, 14, 10, 2.0, 0.5]])
    for t, x, vx in [(0.0, 10, 2), (1.0, 12, 2), (2.5, 13, -2), (4.0, 10, 2), (5.0, 12, 2)]:
        pos, vel = moving_state(w, jnp.float32(t))
        np.testing.assert_allclose(np.asarray(pos[0]), [x, 10], atol=1e-5)
        np.testing.assert_allclose(np.asarray(vel[0]), [vx, 0], atol=1e-5)


def test_moving_obstacle_phase_columns():
    disc = [10, 10, 14, 10, 2.0, 0.5]
    w6 = make_world(GridMap(empty()), moving=[disc])
    w7 = make_world(GridMap(empty()), moving=[disc + [1.5]])             # disc with a phase (s)
    w9 = make_world(GridMap(empty()), moving=[disc + [0.2, 0.1, 1.5]])   # rounded box with a phase
    assert w6.moving.shape == w7.moving.shape == (1, 9)
    for t in (0.0, 0.7, 2.2, 5.1):
        p7, v7 = moving_state(w7, jnp.float32(t))
        p9, _ = moving_state(w9, jnp.float32(t))
        p6, v6 = moving_state(w6, jnp.float32(t + 1.5))
        np.testing.assert_allclose(np.asarray(p7), np.asarray(p6), atol=1e-5)
        np.testing.assert_allclose(np.asarray(v7), np.asarray(v6), atol=1e-5)
        np.testing.assert_allclose(np.asarray(p9), np.asarray(p6), atol=1e-5)
    np.testing.assert_allclose(np.asarray(w9.moving[0, 5:]), [0.5, 0.2, 0.1, 1.5])
    with pytest.raises(InputError):
        make_world(GridMap(empty()), moving=np.zeros((1, 10)))


# --------------------------------------------------------------------------- one step
def test_step_respects_window_and_limits():
    cfg = default_config()
    w = fig6_world()
    step = jitted_step(cfg)
    sensed = jnp.zeros((1,), bool)
    for state in ([5, CY, 0, 0, 0], [5, CY, 0, 1.5, math.radians(20)], [5, CY, 1, 0.7, -0.1]):
        v, om, info = step(w, jnp.array(state, jnp.float32), jnp.array([37.0, CY]), 0.0, sensed)
        assert abs(float(v) - state[3]) <= cfg.acc_v * cfg.dt + 1e-6
        assert abs(float(om) - state[4]) <= cfg.acc_w * cfg.dt + 1e-6
        assert 0 <= float(v) <= cfg.v_max + 1e-6 and abs(float(om)) <= cfg.w_max + 1e-6
        assert info.trajectory.shape == (cfg.n_steps + 1, 3)
        assert int(info.n_admissible) > 0 and not bool(info.no_admissible)
        assert set(info.terms) == {"heading", "clearance", "velocity", "sector", "attraction"}


def test_step_eq19_rejects_fast_samples_near_a_wall():
    occ = empty()
    occ[:, 20] = True
    w = world_of(occ)
    cfg = default_config(variant="traditional", record_candidates=True)
    state = jnp.array([17.0, CY, 0.0, 1.2, 0.0], jnp.float32)       # 2.7 m from the wall at 1.2 m/s
    v, om, info = dwa_step(cfg, w, state, jnp.array([40.0, CY]), 0.0, jnp.zeros((1,), bool))
    adm = np.asarray(info.candidate_admissible)
    assert not adm.all() and info.candidates.shape == (cfg.n_samples, cfg.n_steps, 2)
    assert float(v) < 1.2 or bool(info.no_admissible)                # it must brake


def test_step_is_vmappable_and_recording_is_static():
    cfg = default_config(n_v=20, n_w=20)
    w = fig6_world()
    states = jnp.array([[5, CY, 0, 0.5, 0], [8, CY - 4, 0.3, 1.0, 0.1]], jnp.float32)
    goals = jnp.array([[37.0, CY], [37.0, CY]])
    f = jax.jit(jax.vmap(lambda s, g: dwa_step(cfg, w, s, g, 0.0, jnp.zeros((1,), bool))[:2]))
    v, om = f(states, goals)
    for i in range(2):
        v1, w1, info = dwa_step(cfg, w, states[i], goals[i], 0.0, jnp.zeros((1,), bool))
        assert math.isclose(float(v[i]), float(v1), abs_tol=1e-5)
        assert math.isclose(float(om[i]), float(w1), abs_tol=1e-5)
        assert info.candidates is None


def test_continuity_rule():
    t, f = True, False
    hit = jnp.array([f, t, t, t, f, t, t, f])
    ok, run = costs.continuous_obstacle(hit, jnp.ones(7, bool), 3)
    assert bool(ok) and int(run) == 3
    ok, run = costs.continuous_obstacle(hit, jnp.array([t, t, f, t, t, t, t]), 3)   # link broken
    assert not bool(ok) and int(run) == 2
    ok, _ = costs.continuous_obstacle(jnp.zeros(8, bool), jnp.ones(7, bool), 1)
    assert not bool(ok)
    # concave option: far middle flanked by nearer sides is a pocket, a flat wall is not
    d_u = jnp.array([5.0, 5.5, 8.0, 8.0, 5.5, 5.0])
    d_flat = jnp.array([6.0, 5.5, 5.0, 5.0, 5.5, 6.0])
    h6, c5 = jnp.ones(6, bool), jnp.ones(5, bool)
    assert bool(costs.continuous_obstacle(h6, c5, 3, d_u, 1.0)[0])
    assert not bool(costs.continuous_obstacle(h6, c5, 3, d_flat, 1.0)[0])


def test_continuous_obstacle_detection_in_a_world():
    cfg = default_config()
    step = jitted_step(cfg)
    sensed = jnp.zeros((1,), bool)
    goal = jnp.array([45.0, CY + 0.5])
    wall = empty()
    wall[CY - 8:CY + 9, 30] = True                       # a 17 m wall ahead, 10 m away
    posts = empty()
    posts[CY - 8:CY - 1, 30] = True                      # two walls with a 4 m gap on the axis
    posts[CY + 3:CY + 10, 30] = True
    state = jnp.array([20.0, CY + 0.5, 0.0, 1.0, 0.0], jnp.float32)
    _, _, i_wall = step(world_of(wall), state, goal, 0.0, sensed)
    _, _, i_open = step(world_of(empty()), state, goal, 0.0, sensed)
    _, _, i_posts = step(world_of(posts), state, goal, 0.0, sensed)
    assert bool(i_wall.dynamic_weighting) and not bool(i_wall.line_of_sight)
    assert not bool(i_open.dynamic_weighting) and bool(i_open.line_of_sight)
    assert bool(i_open.attraction)
    assert int(i_posts.trap_run) < int(i_wall.trap_run)


def test_dynamic_weighting_with_the_target_behind():
    """A wall ahead, the target behind the robot (and out of sight behind a second wall): the
    paper's rule flags the wall ahead and turns the heading weight negative, which holds the robot
    facing the wall; ``trap_target_ahead`` leaves the weights alone there. With the target ahead
    (beyond the wall) both flag it."""
    sensed = jnp.zeros((1,), bool)
    occ = empty()
    occ[CY - 8:CY + 9, 30] = True                        # the wall ahead, 10 m away
    occ[CY - 8:CY + 9, 12] = True                        # a wall between the robot and the target
    w = world_of(occ)
    state = jnp.array([20.0, CY + 0.5, 0.0, 1.0, 0.0], jnp.float32)
    behind, ahead = jnp.array([5.0, CY + 0.5]), jnp.array([45.0, CY + 0.5])
    paper = jitted_step(default_config(trap_target_ahead=False))
    option = jitted_step(default_config())                   # on among the navigation fixes
    assert bool(paper(w, state, behind, 0.0, sensed)[2].dynamic_weighting)
    assert not bool(option(w, state, behind, 0.0, sensed)[2].dynamic_weighting)
    assert bool(paper(w, state, ahead, 0.0, sensed)[2].dynamic_weighting)
    assert bool(option(w, state, ahead, 0.0, sensed)[2].dynamic_weighting)


# --------------------------------------------------------------------------- the paper's figures
@pytest.mark.slow
def test_fig6_wall_ahead_improved_turns_earlier_and_gentler(cfgs):
    w = fig6_world()
    start, goal = [13.0, CY, 0.0], [37.0, CY]
    out = {}
    for name in ("trad", "sector", "impr"):
        m, tr = run(cfgs[name], w, start, goal)
        v = np.asarray(tr.valid)
        x, y, om = (np.asarray(a)[v] for a in (tr.x, tr.y, tr.w))
        onset = x[np.argmax(np.abs(y - CY) > 0.25)]       # where it leaves the straight line
        before = x < goal[0] - 3.0                         # the avoidance, not the final approach
        out[name] = (m, onset, np.abs(om[before]).max())
        assert m["reached"] and not m["collision"]
    (mt, ot, pt), (ms, os_, ps), (mi, oi, pi) = out["trad"], out["sector"], out["impr"]
    # sector field (Sec. 3.1.3 / Fig. 6): earlier, gentler, safer
    assert os_ < ot - 2.0
    assert ps < pt - math.radians(1.0)
    assert ms["min_clearance"] > mt["min_clearance"] + 0.3
    # the full improved variant also reacts earlier, turns more gently and keeps a larger clearance
    assert oi < ot - 2.0 and mi["min_clearance"] > mt["min_clearance"] + 0.3
    assert pi < pt - math.radians(1.0)


def test_fig7_u_trap(cfgs):
    w = fig7_world()
    start, goal = [12.0, CY + 0.5, 0.0], [42.0, CY + 0.5]
    mt, _ = run(cfgs["trad"], w, start, goal)
    mi, _ = run(cfgs["impr"], w, start, goal)
    assert not mt["reached"] and not mt["collision"]
    assert mi["reached"] and not mi["collision"] and mi["safe"]
    assert mi["dynamic_weighting_steps"] > 0


def test_target_attraction_avoids_the_detour(cfgs):
    occ = empty()
    occ[24, 5:45] = True               # a long wall ahead of the robot, the goal off to the right
    w = world_of(occ)
    start, goal = [20.0, 14.0, math.pi / 2], [32.0, 16.0]
    ma, _ = run(cfgs["impr"], w, start, goal)
    mn, _ = run(cfgs["noattr"], w, start, goal)
    assert ma["reached"] and ma["attraction_steps"] > 0
    assert mn["dynamic_weighting_steps"] > 0
    assert (not mn["reached"]) or mn["path_length"] > ma["path_length"] + 1.0
    assert ma["path_length"] < 1.3 * math.dist(start[:2], goal)


def test_moving_obstacle_crossing(cfgs):
    # a 0.5 m disc crossing the straight line at x = 25 when the robot gets there (t ~ 13-14 s)
    w = world_of(empty(), moving=[[25.0, CY - 14.0, 25.0, CY + 14.0, 1.0, 0.5]])
    m, tr = run(cfgs["impr"], w, [10.0, CY, 0.0], [40.0, CY])
    assert m["reached"] and not m["collision"] and not m["contact"]
    # the obstacle really came close (it crosses the line start -> goal when the robot is there)
    assert m["min_clearance"] < 5.0


def test_episode_resumes_at_t0(cfgs):
    # the crossing disc of the moving-obstacle test: stopping after 100 steps and resuming from
    # that state at t0 = 10 s continues the same trajectory (the disc is where it was)
    w = world_of(empty(), moving=[[25.0, CY - 14.0, 25.0, CY + 14.0, 1.0, 0.5]])
    ra, ta = run_episode(cfgs["impr"], w, [10.0, CY, 0.0], [40.0, CY], max_steps=STEPS)
    k = 100
    state = [float(np.asarray(a)[k - 1]) for a in (ta.x, ta.y, ta.theta, ta.v, ta.w)]
    t0 = float(np.asarray(ta.t)[k - 1])
    assert math.isclose(t0, 10.0, abs_tol=1e-3)
    rb, tb = run_episode(cfgs["impr"], w, state, [40.0, CY], max_steps=STEPS, t0=t0)
    n = int(rb.steps)
    assert bool(rb.reached) and n == int(ra.steps) - k
    np.testing.assert_allclose(np.asarray(tb.x)[:n], np.asarray(ta.x)[k:k + n], atol=1e-4)
    np.testing.assert_allclose(np.asarray(tb.y)[:n], np.asarray(ta.y)[k:k + n], atol=1e-4)
    np.testing.assert_allclose(np.asarray(tb.t)[:n], np.asarray(ta.t)[k:k + n], atol=1e-3)
    assert math.isclose(float(rb.time_to_goal), float(ra.time_to_goal) - t0, abs_tol=1e-3)
    # starting at t0 = 10 s instead of 0 s is a different scenario moment (the disc has moved)
    rc, tc = run_episode(cfgs["impr"], w, [10.0, CY, 0.0], [40.0, CY], max_steps=STEPS, t0=10.0)
    assert not np.allclose(np.asarray(tc.y)[:150], np.asarray(ta.y)[:150], atol=1e-3)
    with pytest.raises(InputError):
        run_episode(cfgs["impr"], w, [10.0, CY, 0.0], [40.0, CY], t0=float("nan"))


def test_episode_initial_sensed_mask(cfgs):
    # a box 12 m ahead, beyond the 5 m sensor range: known from the start, the robot reacts
    # to it earlier than when it must first sense it
    w = world_of(empty(), unknown_boxes=[[24.0, CY - 1.5, 26.0, CY + 1.5]])
    start, goal = [12.0, CY, 0.0], [40.0, CY]
    r0, t0_ = run_episode(cfgs["impr"], w, start, goal, max_steps=STEPS)
    r1, t1_ = run_episode(cfgs["impr"], w, start, goal, max_steps=STEPS, sensed=np.array([True]))
    assert bool(r0.reached) and bool(r1.reached) and not bool(r1.collision)

    def onset(tr):
        v = np.asarray(tr.valid)
        x, y = np.asarray(tr.x)[v], np.asarray(tr.y)[v]
        return x[np.argmax(np.abs(y - CY) > 0.25)]

    assert onset(t1_) < onset(t0_) - 1.0
    with pytest.raises(InputError):
        run_episode(cfgs["impr"], w, start, goal, sensed=np.array([True, False]))
    with pytest.raises(InputError):
        run_episode(cfgs["impr"], w, start, goal, sensed=np.array([1]))


def test_unknown_box_is_sensed_and_avoided(cfgs):
    w = world_of(empty(), unknown_boxes=[[24.0, CY - 1.5, 26.0, CY + 1.5]])
    m, _ = run(cfgs["impr"], w, [10.0, CY, 0.0], [40.0, CY])
    assert m["reached"] and not m["collision"] and m["safe"]


def test_subgoals_are_followed_in_order(cfgs):
    # the paper's radius switching (nav_fixes=False): every subgoal is visited in order; with the
    # default "visible" switching the robot would (intentionally) aim at the visible goal at once
    w = world_of(empty())
    faithful = default_config(nav_fixes=False)
    sub = np.array([[20.0, 38.0], [30.0, 38.0], [0.0, 0.0]])      # third row is padding
    res, tr = run_episode(faithful, w, [10.0, CY, 0.0], [40.0, CY], subgoals=sub,
                          n_subgoals=2, max_steps=STEPS)
    m = episode_metrics(res, tr, faithful)
    v = np.asarray(tr.valid)
    assert m["reached"]
    tgt = np.asarray(tr.target)[v]
    assert tgt[0] == 0 and tgt[-1] == 2 and np.all(np.diff(tgt) >= 0)
    assert np.asarray(tr.y)[v].max() > 36.0                  # it went up to the subgoals


@pytest.mark.slow
def test_batched_episodes_match_single(cfgs):
    w = world_of(empty())
    starts = np.array([[10.0, CY, 0.0], [12.0, 20.0, 0.5]])
    goals = np.array([[40.0, CY], [30.0, 40.0]])
    sub = np.zeros((2, 1, 2))
    res, tr = run_episodes(cfgs["impr"], w, starts, goals, sub, np.zeros(2, np.int64), STEPS)
    r1, _ = run_episode(cfgs["impr"], w, starts[1], goals[1], max_steps=STEPS)
    assert bool(res.reached[1]) == bool(r1.reached)
    assert math.isclose(float(res.path_length[1]), float(r1.path_length), rel_tol=1e-3)
    worlds = stack_worlds([w, fig6_world()])
    resw, _ = run_episodes(cfgs["impr"], worlds, starts, goals, sub, np.zeros(2, np.int64), STEPS)
    assert np.asarray(resw.reached).all()


@pytest.mark.slow
def test_one_map_obstacle_batch_equals_the_fully_stacked_batch():
    """stack_obstacles (one known map stored once, the obstacles stacked) runs the same episodes
    as stack_worlds (every leaf stacked), bit for bit, traced and results-only, and the map's
    arrays are built once per map; worlds of another map are refused."""
    from ghho_jax.dwa import stack_obstacles
    from ghho_jax.dwa.world import world_layout, world_row
    from ghho_jax.fusion import _run_dwa

    occ = empty()
    occ[CY - 3:CY + 4, 25] = True
    ws = [world_of(occ, unknown_boxes=[[30.0, CY - 1.0, 31.0, CY + 1.0]],
                   moving=[[35.0, 10.0, 35.0, 45.0, 0.5, 0.4]]),
          world_of(occ, unknown_boxes=[[20.0, 10.0, 22.0, 12.0]]),
          world_of(occ, moving=[[10.0, 30.0, 40.0, 30.0, 0.6, 0.4]])]
    assert ws[0].field is ws[1].field and ws[0].field_quad is ws[2].field_quad   # built once
    full, shared_map = stack_worlds(ws), stack_obstacles(ws)
    assert (world_layout(full), world_layout(shared_map)) == ("batched", "obstacles")
    assert shared_map.field.ndim == 2 and shared_map.boxes.shape == (3, 1, 4)
    np.testing.assert_array_equal(world_row(shared_map, 1).boxes, ws[1].boxes)
    cfg = default_config("qbot2e")
    starts = np.array([[5.0, CY + 0.5, 0.0], [5.0, CY - 6.0, 0.3], [50.0, 10.0, 3.0]], np.float32)
    goals = np.array([[45.0, CY + 0.5], [45.0, CY + 6.0], [20.0, 40.0]], np.float32)
    sub, n = np.zeros((3, 1, 2), np.float32), np.zeros(3, np.int32)
    for traces in (True, False):
        a = _run_dwa(cfg, full, starts, goals, sub, n, 900, traces=traces)
        b = _run_dwa(cfg, shared_map, starts, goals, sub, n, 900, traces=traces)
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert a["reached"].any() and a["steps"].min() > 50
    other = empty()
    other[5, 5] = True
    with pytest.raises(InputError, match="another known map"):
        stack_obstacles([ws[0], world_of(other)])
    with pytest.raises(InputError, match="world"):           # 3 worlds for 2 episodes
        run_episodes(cfg, shared_map, starts[:2], goals[:2], max_steps=10)


# --------------------------------------------------------------------------- bad input
def test_bad_episode_input_raises_before_compiling(cfgs, monkeypatch):
    def no_compile(*a, **k):
        raise AssertionError("compiled before validating")

    monkeypatch.setattr(episode_mod, "_episode_fn", no_compile)
    occ = empty()
    occ[CY, 10] = True
    w = world_of(occ)
    c = cfgs["impr"]
    with pytest.raises(InputError):                          # start inside an obstacle
        run_episode(c, w, [10.5, CY + 0.5, 0.0], [40.0, CY])
    with pytest.raises(InputError):                          # touching it (radius 0.3 m)
        run_episode(c, w, [11.2, CY + 0.5, 0.0], [40.0, CY])
    with pytest.raises(InputError):
        run_episode(c, w, [5.0, float("nan"), 0.0], [40.0, CY])
    with pytest.raises(InputError):
        run_episode(c, w, [5.0, 5.0, 0.0], [40.0, float("inf")])
    with pytest.raises(InputError):
        run_episode(c, w, [5.0, 5.0], [40.0, CY])
    with pytest.raises(InputError):
        run_episode(c, w, [5.0, 5.0, 0.0], [40.0, CY], subgoals=[[1.0, 2.0, 3.0]])
    with pytest.raises(InputError):
        run_episode(c, w, [5.0, 5.0, 0.0], [40.0, CY], subgoals=[[1.0, 2.0]], n_subgoals=3)
    with pytest.raises(InputError):
        run_episode(c, w, [5.0, 5.0, 0.0], [40.0, CY], max_steps=0)
    with pytest.raises(InputError):
        run_episodes(c, w, np.zeros((2, 3)) + 5, np.zeros((3, 2)), max_steps=10)


def test_improved_follows_grid_path_key_points_around_obstacles():
    """The fusion's situation (Sec. 3.2): key points of an 8-connected grid path that hugs block
    corners next to the map border. The default improved DWA (navigation fixes: visible/passed
    subgoal switching, border-blind full-fan trap test, turn speed limit) reaches the goal; the
    faithful configuration is not required to (it fled from the pocket along the border)."""
    from ghho_jax.metrics import key_points

    occ = np.zeros((20, 30), bool)
    occ[0:2, 10] = True                 # a block on the border, the path squeezes over it
    occ[5:20, 18] = True                # a wall with a gap along the bottom
    occ[0:3, 18] = False
    occ[3, 18] = True
    occ[8:12, 24:26] = True
    w = make_world(GridMap(occ), max_unknown=1, max_moving=1)
    path = np.array([[0.5, 0.5]] + [[x + 0.5, 0.5] for x in range(1, 9)] + [[9.5, 1.5], [10.5, 2.5],
                     [11.5, 1.5]] + [[x + 0.5, 1.5] for x in range(12, 21)] + [[21.5, 2.5],
                     [22.5, 3.5], [23.5, 4.5], [24.5, 5.5], [25.5, 6.5], [26.5, 7.5],
                     [26.5, 8.5], [26.5, 9.5], [26.5, 10.5], [26.5, 11.5], [26.5, 12.5],
                     [27.5, 13.5]])
    kp = key_points(path)[1:]
    cfg = default_config("qbot2e")
    res, tr = run_episode(cfg, w, [0.5, 0.5, 0.0], kp[-1], subgoals=kp[:-1], max_steps=900)
    m = episode_metrics(res, tr, cfg)
    assert m["reached"] and not m["collision"] and m["safe"], m


def test_known_clearance_quad_lookup_equals_sample_field():
    """The one-gather corner-quad lookup (world.field_quad) gives exactly the bilinear
    sample_field values, inside, on the edges and outside the map, with and without the
    precomputed quads, for any input layout."""
    from ghho_jax.dwa.world import known_clearance_xy
    from ghho_jax.geometry import sample_field

    rng = np.random.default_rng(3)
    occ = rng.random((13, 17)) < 0.2
    gm = GridMap(occ, resolution=0.5, origin=(-1.0, 2.0))
    world = make_world(gm, max_unknown=1, max_moving=1)
    g = np.concatenate([rng.uniform(-0.5, 17.5, (300, 1)), rng.uniform(-0.5, 13.5, (300, 1))], 1)
    g = np.concatenate([g, [[0, 0], [17, 13], [17, 0], [0, 13], [8.5, 6.25]]]).astype(np.float32)
    want = sample_field(np.asarray(world.field), 4, g.astype(np.float64)) * 1.0
    xy = np.asarray(gm.to_world(g), np.float32)
    got = np.asarray(known_clearance_xy(world, jnp.asarray(xy[:, 0]), jnp.asarray(xy[:, 1])))
    np.testing.assert_allclose(got, want, atol=2e-5)
    bare = world._replace(field_quad=None)
    got2 = known_clearance_xy(bare, jnp.asarray(xy[:, 0]).reshape(5, 61), jnp.asarray(xy[:, 1]).reshape(5, 61))
    np.testing.assert_array_equal(np.asarray(got2).reshape(-1), got)


def test_robot_at_the_admissibility_edge_can_still_turn_away():
    """Eq. (19)'s omega bound let a robot ~1 mm from the admissibility boundary turn at only
    |w| <= sqrt(2 dist b_w) (0.07 rad/s): wedged beside a wall it stalled for good. The navigation
    fix admissible_omega=False (on with nav_fixes) keeps turning on the spot admissible."""
    occ = empty()
    occ[CY + 1:CY + 3, 10:30] = True                   # a wall just above the robot
    w = world_of(occ)
    cfg = default_config("qbot2e")
    y = CY + 1 - cfg.radius - 0.002                    # 2 mm of gap below the wall
    state = jnp.array([20.0, y, math.pi / 2, 0.0, 0.0], jnp.float32)  # facing the wall
    sensed = jnp.zeros((1,), bool)
    goal = jnp.array([20.0, CY - 10.0], jnp.float32)
    paper = cfg.replace(admissible_omega=True, record_candidates=True)
    fixed = cfg.replace(record_candidates=True)
    assert not fixed.admissible_omega
    _, w_paper, i_paper = jitted_step(paper)(w, state, goal, 0.0, sensed)
    _, w_fixed, i_fixed = jitted_step(fixed)(w, state, goal, 0.0, sensed)
    nv, nw = fixed.samples
    w_samples = np.tile(np.linspace(-1.0, 1.0, nw), nv) * fixed.acc_w * fixed.dt   # window at w = 0
    adm_paper = np.asarray(i_paper.candidate_admissible)
    adm_fixed = np.asarray(i_fixed.candidate_admissible)
    assert adm_fixed.sum() > adm_paper.sum()
    assert np.max(np.abs(w_samples[adm_paper])) < 0.15      # the paper's bound: sqrt(2 * 2 mm * b_w)
    assert np.max(np.abs(w_samples[adm_fixed])) > 0.3       # the whole window


def test_subgoal_covered_by_a_sensed_box_is_skipped():
    from ghho_jax.dwa.episode import advance_subgoal

    box = [[29.0, CY - 1.0, 31.0, CY + 1.0]]             # covers the first subgoal (30, CY)
    w = world_of(empty(), unknown_boxes=box)
    subgoals = jnp.array([[30.0, CY], [40.0, CY], [0.0, 0.0]], jnp.float32)
    goal = jnp.array([50.0, CY], jnp.float32)
    pose = jnp.array([10.0, CY, 0.0], jnp.float32)
    k0 = jnp.zeros((), jnp.int32)
    for fix, sensed, want in ((True, True, 1), (True, False, 0), (False, True, 0)):
        cfg = default_config("qbot2e", subgoal_skip_blocked=fix, subgoal_switch="radius")
        k = advance_subgoal(cfg, w, pose, jnp.array([sensed]), subgoals, jnp.asarray(2), goal, k0)
        assert int(k) == want, (fix, sensed)
    # the goal itself is never skipped
    cfg = default_config("qbot2e", subgoal_skip_blocked=True, subgoal_switch="radius")
    k = advance_subgoal(cfg, w, pose, jnp.array([True]), subgoals, jnp.asarray(0), jnp.array([30.0, CY]), k0)
    assert int(k) == 0


@pytest.mark.slow
def test_results_only_episodes_equal_traced_ones():
    """fusion._run_dwa(traces=False) (the speed benchmark's mode: no (B, max_steps) buffers), all
    episodes at once or two at a time, gives the same per-episode flags and step counts as the
    traced run, and the traced early-exit
    batch the same end (step count; position within float32 rounding of another fusion) as the
    single-episode scan."""
    from ghho_jax.fusion import _run_dwa

    occ = empty()
    occ[CY - 3:CY + 4, 25] = True
    w = world_of(occ)
    cfg = default_config("qbot2e")
    starts = np.array([[5.0, CY + 0.5, 0.0, 0.0, 0.0], [5.0, CY - 6.0, 0.3, 0.0, 0.0],
                       [50.0, 10.0, 3.0, 0.0, 0.0]], np.float32)
    goals = np.array([[45.0, CY + 0.5], [45.0, CY + 6.0], [20.0, 40.0]], np.float32)
    sub, n = np.zeros((3, 1, 2), np.float32), np.zeros(3, np.int32)
    a = _run_dwa(cfg, w, starts, goals, sub, n, 900)
    b = _run_dwa(cfg, w, starts, goals, sub, n, 900, traces=False)
    # two at a time: the third waits and starts, from its own first step, where one has ended
    c = _run_dwa(cfg, w, starts, goals, sub, n, 900, traces=False, width=2)
    assert "x" in a and "x" not in b
    for k in ("reached", "collision", "stuck", "steps", "path_length", "time_to_goal"):
        np.testing.assert_array_equal(a[k], b[k])
        np.testing.assert_array_equal(a[k], c[k])
    assert a["reached"].any()
    # the length is the arc length driven (sum |v| dt of the traced steps), the time to goal the
    # reached episode's steps
    np.testing.assert_allclose(a["path_length"], (np.abs(a["v"]) * a["valid"]).sum(1) * cfg.dt,
                               rtol=1e-4)
    assert np.isnan(a["time_to_goal"][~a["reached"]]).all()
    np.testing.assert_allclose(a["time_to_goal"][a["reached"]], a["steps"][a["reached"]] * cfg.dt,
                               rtol=1e-4)
    res, tr = run_episode(cfg, w, starts[0], goals[0], max_steps=900)
    last = int(res.steps) - 1
    assert abs(float(tr.x[last]) - float(a["x"][0, last])) < 1e-2   # float32, other fusion
    assert int(res.steps) == int(a["steps"][0])


def test_moving_margin_keeps_rollouts_farther_from_a_disc():
    # QBot 2e at 0.7 m/s towards a 0.3 m disc 2.5 m ahead that barely moves: with the disc's
    # predicted footprint grown by 0.5 m (or by 0.2 m/s of prediction time) the chosen 3 s
    # rollout passes it farther away
    w = world_of(empty(), moving=[[12.5, CY, 12.55, CY, 0.01, 0.3]])
    st = jnp.array([10.0, CY, 0.0, 0.7, 0.0], jnp.float32)
    goal = jnp.array([20.0, CY], jnp.float32)
    sensed = jnp.zeros((w.max_unknown,), bool)
    gap = {}
    assert default_config("qbot2e").moving_margin == 0.3                # in NAV_FIXES
    assert default_config("qbot2e").moving_margin_rate == 0.2
    for label, over in (("none", {"moving_margin": 0.0, "moving_margin_rate": 0.0}),
                        ("margin", {"moving_margin": 0.5, "moving_margin_rate": 0.0}),
                        ("rate", {"moving_margin": 0.0, "moving_margin_rate": 0.2})):
        _, _, info = jitted_step(default_config("qbot2e", **over))(w, st, goal, 0.0, sensed)
        traj = np.asarray(info.trajectory)[:, :2]
        gap[label] = float(np.min(np.hypot(*(traj - [12.5, CY]).T)))
    assert gap["margin"] > gap["none"] + 0.1 and gap["rate"] > gap["none"] + 0.1
    with pytest.raises(InputError, match="moving_margin"):
        default_config(moving_margin=-0.1)


def test_stalled_subgoal_is_dropped_but_never_the_goal():
    # subgoal_skip_stalled (a navigation fix): with no progress towards the current subgoal for
    # longer than the limit, the next target takes over; towards the goal nothing is skipped
    from ghho_jax.dwa.episode import initial_state, step_fn

    w = world_of(empty())
    goal = jnp.array([40.0, CY], jnp.float32)
    subs = jnp.array([[20.0, CY + 8.0], [30.0, CY + 8.0]], jnp.float32)
    assert default_config("qbot2e").subgoal_skip_stalled == 8.0       # in NAV_FIXES
    cfg = default_config("qbot2e", subgoal_switch="radius")           # no line-of-sight switch
    start = jnp.array([10.0, CY, 0.0, 0.0, 0.0], jnp.float32)

    steps = {}

    def first_target(config, k, stalled_for):
        s = initial_state(config, w, start, goal, subs, 2)
        s = s._replace(k=jnp.int32(k), t=jnp.float32(30.0), t_best=jnp.float32(30.0 - stalled_for))
        if config not in steps:
            steps[config] = jax.jit(step_fn(config, w, goal, subs, 2, 10))
        return int(steps[config](s, 0)[1].target)

    assert first_target(cfg, 0, 5.0) == 0                     # not stalled long enough
    assert first_target(cfg, 0, 9.0) == 1                     # stalled: the next subgoal
    assert first_target(cfg, 1, 9.0) == 2                     # the last subgoal: then the goal
    assert first_target(cfg, 2, 9.0) == 2                     # the goal is never dropped
    assert first_target(cfg.replace(subgoal_skip_stalled=0.0), 0, 9.0) == 0   # option off


def test_orbit_guard_counts_recent_turning_with_hysteresis():
    # orbit_guard (a navigation fix): the turning of the last ~tau seconds is a leaky integral of
    # |w| dt; past orbit_guard turns the dynamic weighting is suspended, below half it resumes
    from ghho_jax.dwa.episode import orbit_guard

    assert default_config("qbot2e").orbit_guard == 1.0                # in NAV_FIXES
    assert default_config("qbot2e", nav_fixes=False).orbit_guard == 0.0
    cfg = default_config("qbot2e", orbit_guard=1.0, orbit_guard_tau=10.0)
    acc, off = jnp.float32(0.0), jnp.zeros((), bool)
    on_at = off_at = None
    for i in range(400):                  # 1 rad/s for 20 s, then straight on
        acc, off = orbit_guard(cfg, acc, off, jnp.float32(1.0 if i < 200 else 0.0))
        if bool(off) and on_at is None:
            on_at = (i + 1) * cfg.dt
        if on_at is not None and not bool(off) and off_at is None:
            off_at = (i + 1) * cfg.dt
    # 10 (1 - exp(-t / 10)) = 2 pi at t = 9.9 s; after 20 s it holds 8.65 rad, and
    # 8.65 exp(-t / 10) = pi 10.1 s after the turning stopped
    assert 9.0 < on_at < 11.0
    assert 29.5 < off_at < 31.0
    # turning back and forth counts too (|w|); off: nothing is accumulated
    acc, off = orbit_guard(cfg.replace(orbit_guard=0.0), jnp.float32(0.0), jnp.zeros((), bool),
                           jnp.float32(3.0))
    assert float(acc) == 0.0 and not bool(off)


def test_orbit_guard_suspends_the_dynamic_weighting():
    # the wall of test_dynamic_weighting_with_the_target_behind, target ahead beyond it: flagged,
    # unless the step is told that the dynamic weighting is suspended
    sensed = jnp.zeros((1,), bool)
    occ = empty()
    occ[CY - 8:CY + 9, 30] = True
    w = world_of(occ)
    state = jnp.array([20.0, CY + 0.5, 0.0, 1.0, 0.0], jnp.float32)
    ahead = jnp.array([45.0, CY + 0.5])
    step = jitted_step(default_config())
    assert bool(step(w, state, ahead, 0.0, sensed, True)[2].dynamic_weighting)
    assert not bool(step(w, state, ahead, 0.0, sensed, False)[2].dynamic_weighting)
    assert bool(dwa_step(default_config(), w, state, ahead, 0.0, sensed)[2].dynamic_weighting)


@pytest.mark.slow
def test_detour_target_goes_round_a_sensed_wall_and_is_off_by_default():
    # subgoal_detour (option): a target hidden behind a sensed wall is replaced by the cheapest
    # cell of a local wavefront within detour_lookahead -- past the wall's end, never through it
    from ghho_jax.dwa.episode import aim_target, detour_target

    # a 1 m thick wall 6 m long across the line robot -> target, open at its top end
    w = world_of(empty(), unknown_boxes=[[24.0, CY - 4.0, 25.0, CY + 2.0]])
    cfg = default_config("qbot2e")
    assert cfg.subgoal_detour == 0                                     # not in NAV_FIXES
    det = cfg.replace(subgoal_detour=21)
    pose = jnp.array([22.5, CY, 0.0], jnp.float32)
    target = jnp.array([28.0, CY], jnp.float32)
    sensed = jnp.array([True])
    p = np.asarray(detour_target(det, w, pose, sensed, target))
    assert np.hypot(*(p - np.asarray(pose[:2]))) <= det.detour_lookahead + 1e-4
    assert p[1] > CY + 0.5                                             # up, towards the open end
    subs = jnp.array([[28.0, CY]], jnp.float32)
    goal = jnp.array([40.0, CY], jnp.float32)
    aim = np.asarray(aim_target(det, w, pose, sensed, subs, jnp.asarray(1), goal, jnp.asarray(0)))
    np.testing.assert_allclose(aim, p, atol=1e-5)                      # hidden: the detour
    # unsensed wall: the target is in sight, aimed at directly; option off: always the target
    aim = aim_target(det, w, pose, jnp.array([False]), subs, jnp.asarray(1), goal, jnp.asarray(0))
    np.testing.assert_allclose(np.asarray(aim), [28.0, CY])
    aim = aim_target(cfg, w, pose, sensed, subs, jnp.asarray(1), goal, jnp.asarray(0))
    np.testing.assert_allclose(np.asarray(aim), [28.0, CY])
    # the recording's replay decides as the episode did: it heads for the detour waypoint too
    from ghho_jax import replay

    robot = jnp.array([22.5, CY, 0.0, 0.3, 0.0], jnp.float32)
    rep = replay.replay_states(det, w, robot, robot[None], np.zeros(1), goal, subs, 1,
                               sensed0=np.array([True]))
    v, om, _ = dwa_step(det, w, robot, jnp.asarray(p), jnp.float32(0.0), sensed)
    v0, om0, _ = dwa_step(det, w, robot, target, jnp.float32(0.0), sensed)
    assert (float(v0), float(om0)) != pytest.approx((float(v), float(om)))
    np.testing.assert_allclose([rep.v[0], rep.w[0]], [float(v), float(om)], atol=1e-6)


def test_regress_heads_for_the_skipped_subgoal_round_a_box():
    # subgoal_regress (option): target k hidden by a sensed box -> the latest earlier subgoal
    # in sight and not yet passed; the index k is left alone
    from ghho_jax.dwa.episode import aim_target

    w = world_of(empty(), unknown_boxes=[[27.0, CY - 2.0, 28.0, CY + 1.0]])
    cfg = default_config("qbot2e", subgoal_regress=4)
    pose = jnp.array([20.0, CY, 0.0], jnp.float32)
    # the route bends round the box's top end: 0 behind the robot, 1 and 2 above the box, 3 past it
    subs = jnp.array([[18.0, CY], [25.0, CY + 2.0], [27.5, CY + 2.5], [32.0, CY]], jnp.float32)
    goal = jnp.array([40.0, CY], jnp.float32)

    def aim(k, sensed):
        return np.asarray(aim_target(cfg, w, pose, jnp.array([sensed]), subs, jnp.asarray(4), goal,
                                     jnp.asarray(k)))

    np.testing.assert_allclose(aim(3, True), [27.5, CY + 2.5])         # 3 hidden: back to 2
    np.testing.assert_allclose(aim(3, False), [32.0, CY])              # box not sensed: 3
    np.testing.assert_allclose(aim(1, True), [25.0, CY + 2.0])         # 1 in sight: itself
    np.testing.assert_allclose(
        np.asarray(aim_target(cfg.replace(subgoal_regress=0), w, pose, jnp.array([True]), subs,
                              jnp.asarray(4), goal, jnp.asarray(3))), [32.0, CY])
    with pytest.raises(InputError, match="subgoal_detour"):             # one or the other
        default_config("qbot2e", subgoal_regress=4, subgoal_detour=21)


@pytest.mark.slow
def test_an_episode_does_not_depend_on_its_batch():
    """A long random paper-50 episode (ghho-dwa's key points of scenario 10975, 3 unknown boxes and
    2 moving discs) run alone and in a batch of three: the same flags and step count, traced or
    results-only. Before the episode runners computed every episode at a fixed width on the CPU
    (``planners.common.EPISODE_CPU_DEVICE_BATCH``), this episode ended 4 steps apart alone and in
    a batch (at this suite's XLA level and at the default one; docs/scaling.md)."""
    import json as _json

    from ghho_jax.fusion import _run_dwa, dwa_config, obstacle_slots, world_for
    from ghho_jax.dwa import stack_obstacles
    from ghho_jax.dwa.world import world_row
    from ghho_jax.maps import load_map
    from ghho_jax.scenarios import random_scenario

    case = _json.loads((DATA / "episode_width_case.json").read_text())
    gm = load_map(case["map"])
    eps = case["episodes"]
    scs = [random_scenario(gm, e["scenario_seed"], n_unknown=case["n_unknown"],
                           n_moving=case["n_moving"], profile=case["profile"]) for e in eps]
    world = stack_obstacles([world_for(s, **obstacle_slots(scs)) for s in scs])
    cfg = dwa_config(scs[0], "ghho-dwa")
    starts = np.array([e["start"] for e in eps], np.float32)
    goals = np.array([e["goal"] for e in eps], np.float32)
    # the subgoals (the key points without the goal) padded as in the 1000-scenario suite this
    # episode came from (its program's shapes)
    sub = np.zeros((len(eps), case["subgoal_width"], 2), np.float32)
    n = np.array([len(e["subgoals"]) for e in eps], np.int32)
    for i, e in enumerate(eps):
        sub[i, :n[i]] = e["subgoals"]
    ms = case["max_steps"]
    for traces in (True, False):
        together = _run_dwa(cfg, world, starts, goals, sub, n, ms, traces=traces)
        alone = _run_dwa(cfg, world_row(world, np.array([0])), starts[:1], goals[:1], sub[:1],
                         n[:1], ms, traces=traces)
        assert int(together["steps"][0]) > 3000           # long enough to drift apart
        for k in ("reached", "collision", "stuck", "steps"):
            assert alone[k][0] == together[k][0], (traces, k, alone[k][0], together[k][0])
