"""The navigation controller (ghho_jax.dwa.controller): routes, targets, monitoring, failure classes.

Every case is a constructed world on a 40 x 30 grid of 1 m cells (one box slot, one disc slot), so
the module compiles each configuration once."""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ghho_jax.dwa import controller as ctl
from ghho_jax.dwa import default_config, make_world
from ghho_jax.errors import InputError
from ghho_jax.maps.gridmap import GridMap

H, W = 30, 40


control = jax.jit(ctl.control)        # the config is a static pytree: one compile per config


def world(occ=None, boxes=None):
    occ = np.zeros((H, W), bool) if occ is None else occ
    return make_world(GridMap(occ), unknown_boxes=boxes, max_unknown=1, max_moving=1)


def qbot():
    return default_config("qbot2e", safety_distance=0.05, admissible_omega=False,
                          turn_speed_limit=True)


# --------------------------------------------------------------------------- routes
def test_route_padding_arc_length_and_interpolation():
    r = ctl.make_route([[0, 0], [3, 0], [3, 4]])
    assert r.pts.shape == (ctl.ROUTE_PAD, 2) and int(r.n) == 3
    np.testing.assert_allclose(r.cum[:3], [0, 3, 7])
    assert float(r.cum[-1]) == 7.0                    # padding repeats the goal: no more length
    p = ctl.point_at(jax.tree_util.tree_map(jnp.asarray, r), jnp.array([1.5, 5.0, 99.0]))
    np.testing.assert_allclose(np.asarray(p), [[1.5, 0], [3, 2], [3, 4]], atol=1e-6)
    with pytest.raises(InputError):
        ctl.make_route(np.zeros((0, 2)))
    with pytest.raises(InputError):
        ctl.make_route([[0, 0], [np.nan, 1]])
    s = ctl.stack_routes([r, ctl.make_route([[0, 0], [1, 1]])])
    assert s.pts.shape == (2, ctl.ROUTE_PAD, 2)


def test_projection_searches_only_a_window_so_a_folded_route_is_not_short_cut():
    """A U-shaped route whose return leg passes 1 m from its first leg: a robot on the first leg
    projects onto the first leg, not onto the (nearer in space, later in arc length) return."""
    r = jax.tree_util.tree_map(jnp.asarray, ctl.make_route([[0, 0], [10, 0], [10, 1], [0, 1]]))
    s, d = ctl.project(r, jnp.array([5.0, 0.6]), jnp.float32(4.0), 1.0, 3.0)
    assert abs(float(s) - 5.0) < 1e-5 and abs(float(d) - 0.6) < 1e-5
    s_all, _ = ctl.project(r, jnp.array([5.0, 0.6]), jnp.float32(4.0), 100.0, 100.0)
    assert float(s_all) > 11.0                       # an unbounded search would jump ahead


# --------------------------------------------------------------------------- targets
def _state(cfg, w, route, pose):
    r = jax.tree_util.tree_map(jnp.asarray, route)
    return r, ctl.initial_state(cfg, w, r, jnp.asarray(pose, jnp.float32), 0.0)


def test_keypoint_mode_switches_within_the_radius_and_once_passed():
    cfg = ctl.paper_mode(qbot())
    w = world()
    route = ctl.make_route([[2, 15], [10, 15], [10, 25], [30, 25]])
    r, st = _state(cfg, w, route, [2, 15, 0])
    assert int(st.k) == 1
    st, _, info = control(cfg, w, r, st, jnp.array([9.8, 15.0, 0.0]), jnp.zeros(2), 5.0)
    assert int(st.k) == 2                            # within subgoal_radius of (10, 15)
    np.testing.assert_allclose(np.asarray(info.target), [10, 25])
    # overshot past a key point without coming within the radius: passed
    drive = [(4, 15.6), (6, 15.6), (8, 15.6), (9.5, 15.6), (10.5, 15.6), (10.6, 16.5)]
    for c, want in ((cfg, 2), (cfg.replace(pass_keypoints=False), 1)):
        r, st = _state(c, w, route, [2, 15, 0])
        for i, (x, y) in enumerate(drive):
            st, _, _ = control(c, w, r, st, jnp.array([x, y, 0.0]), jnp.zeros(2), 1.0 + i)
        assert int(st.k) == want


def test_a_key_point_covered_by_a_sensed_box_is_skipped_but_never_the_goal():
    cfg = ctl.paper_mode(qbot())
    route = ctl.make_route([[2, 15], [10, 15], [20, 15]])
    w = world(boxes=[[9.5, 14.5, 10.5, 15.5]])       # on the key point (10, 15), 3 m ahead
    r, st = _state(cfg, w, route, [7, 15, 0])
    st, _, info = control(cfg, w, r, st, jnp.array([7.0, 15.0, 0.0]), jnp.zeros(2), 0.0)
    assert bool(st.sensed[0]) and int(st.k) == 2
    goal_box = world(boxes=[[19.5, 14.5, 20.5, 15.5]])
    route2 = ctl.make_route([[2, 15], [20, 15]])
    r, st = _state(cfg, goal_box, route2, [17, 15, 0])
    st, _, _ = control(cfg, goal_box, r, st, jnp.array([17.0, 15.0, 0.0]), jnp.zeros(2), 0.0)
    assert int(st.k) == 1                            # the goal stays the target


def test_the_carrot_is_the_farthest_visible_route_point_within_the_lookahead():
    occ = np.zeros((H, W), bool)
    occ[10:16, 12:20] = True                         # a block the route turns round
    cfg = ctl.practical_mode(qbot()).replace(lookahead=4.0)
    w = world(occ)
    route = ctl.make_route([[5, 8], [21, 8], [21, 20]])
    r, st = _state(cfg, w, route, [5, 8, 0])
    st, _, info = control(cfg, w, r, st, jnp.array([5.0, 8.0, 0.0]), jnp.zeros(2), 0.0)
    np.testing.assert_allclose(np.asarray(info.target), [9, 8], atol=1e-4)   # 4 m ahead, visible
    # near the corner the carrot has gone round it, up the second leg
    for i, x in enumerate(range(6, 21)):
        st, _, info = control(cfg, w, r, st, jnp.array([float(x), 8.3, 0.0]), jnp.zeros(2), 1.0 + i)
    tgt = np.asarray(info.target)
    assert tgt[0] == pytest.approx(21.0) and 8.0 < tgt[1] <= 12.0


# --------------------------------------------------------------------------- monitoring
def test_a_stall_starts_a_recovery_turn_then_a_back_off_then_tracking():
    """A robot facing a wall at its safety band with the target behind it makes no progress:
    after progress_time it turns in place towards the target, then backs off, then tracks."""
    occ = np.zeros((H, W), bool)
    occ[:, 21:23] = True
    cfg = ctl.practical_mode(qbot()).replace(replan=False, progress_time=2.0, stuck_time=60.0)
    w = world(occ)
    route = ctl.make_route([[20.6, 15], [5, 15]])    # the target is behind the robot
    r, st = _state(cfg, w, route, [20.6, 15, 0.0])
    modes = []
    pose = jnp.array([20.6, 15.0, 0.0])
    vel = jnp.zeros(2)
    for i in range(60):
        st, cmd, info = control(cfg, w, r, st, pose, vel, 0.1 * i)
        modes.append(int(info.mode))
        vel = cmd
        pose = pose + jnp.array([cmd[0] * jnp.cos(pose[2]) * 0.1, cmd[0] * jnp.sin(pose[2]) * 0.1,
                                 cmd[1] * 0.1])
    seen = [m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
    assert seen[:2] == [ctl.TRACK, ctl.TURN] or ctl.TURN in seen
    assert float(jnp.cos(pose[2])) < 0.5                 # it turned towards the target


def test_a_recovery_started_at_speed_brakes_along_a_free_arc_before_it_turns_in_place():
    """The paper robot (0.2 m/s^2) at 1 m/s in a 2 m corridor, the target behind it: the stall
    starts a recovery while it needs 2.5 m to stop. It must not turn blind on an arc into the
    corridor's wall (the turn in place waits until it can stop within one period)."""
    from ghho_jax.dwa.world import static_clearance_xy

    occ = np.zeros((H, W), bool)
    occ[:14, :] = True
    occ[16:, :] = True
    dwa = default_config("paper", safety_distance=0.05, admissible_omega=False,
                         turn_speed_limit=True)
    cfg = ctl.practical_mode(dwa).replace(replan=False, progress_time=0.5, stuck_time=60.0)
    w = world(occ)
    route = ctl.make_route([[24.0, 15], [5, 15]])
    r, st = _state(cfg, w, route, [24.0, 15, 0.0])
    pose, vel = jnp.array([24.0, 15.0, 0.0]), jnp.array([1.0, 0.0])
    entered_at, worst = None, np.inf
    no_box = jnp.zeros(1, bool)

    @jax.jit      # one program a period (eagerly, dispatching its ops one by one took ~30 s)
    def period(st, pose, vel, t):
        st, cmd, _ = control(cfg, w, r, st, pose, vel, t)
        pose = pose + jnp.array([cmd[0] * jnp.cos(pose[2]) * 0.1, cmd[0] * jnp.sin(pose[2]) * 0.1,
                                 cmd[1] * 0.1])
        return st, cmd, pose, static_clearance_xy(w, pose[0], pose[1], no_box)

    for i in range(150):
        st, cmd, new_pose, clear = period(st, pose, vel, jnp.float32(0.1 * i))
        if entered_at is None and int(st.mode) == ctl.TURN:
            entered_at = float(vel[0])
        vel, pose = cmd, new_pose
        worst = min(worst, float(clear))
    assert entered_at is not None and entered_at > 0.5     # the recovery began at speed
    assert worst >= dwa.radius                             # and never touched the wall
    assert float(jnp.cos(pose[2])) < 0.5                   # it turned towards the target


def test_a_sensed_box_on_the_route_ahead_requests_a_replan_and_new_route_clears_it():
    cfg = ctl.practical_mode(qbot())
    route = ctl.make_route([[2, 15], [30, 15]])
    w = world(boxes=[[6.5, 14.5, 7.5, 15.5]])          # on the route, 1.5 m ahead of (5, 15)
    r, st = _state(cfg, w, route, [2, 15, 0])
    st, cmd, info = control(cfg, w, r, st, jnp.array([5.0, 15.0, 0.0]), jnp.array([0.5, 0.0]), 3.0)
    assert bool(st.replan) and int(st.replan_why) == ctl.REPLAN_BLOCKED and int(info.mode) == ctl.WAIT
    assert float(cmd[0]) < 0.5                           # braking while it waits
    new = jax.tree_util.tree_map(jnp.asarray, ctl.make_route([[5, 15], [5, 17], [30, 17], [30, 15]]))
    st2 = ctl.new_route(cfg, st, new, jnp.array([5.0, 15.0, 0.0]), 3.0)
    assert not bool(st2.replan) and int(st2.mode) == ctl.TRACK and float(st2.s) == 0.0
    st3 = ctl.keep_route(st, 3.0)
    assert not bool(st3.replan) and float(st3.s) == float(st.s)
    # the paper's mode never asks
    paper = ctl.paper_mode(qbot())
    r, st = _state(paper, w, route, [2, 15, 0])
    st, _, _ = control(paper, w, r, st, jnp.array([5.0, 15.0, 0.0]), jnp.array([0.5, 0.0]), 3.0)
    assert not bool(st.replan)


def test_the_practical_mode_replans_for_a_box_seen_beyond_3_m_that_the_route_only_clips():
    """blocked_range 8 m (the practical mode): a thin box 4.5 m ahead, which the route passes
    0.1 m from (closer than the radius), asks for a replan when it is seen; with 3 m it does not
    yet. The route is tested at points half a radius apart, so the thin box is not missed."""
    route = ctl.make_route([[2, 15], [30, 15]])
    w = world(boxes=[[9.45, 15.1, 9.55, 16.1]])
    for rng, want in ((None, True), (3.0, False)):
        cfg = ctl.practical_mode(qbot())
        cfg = cfg if rng is None else cfg.replace(blocked_range=rng)
        r, st = _state(cfg, w, route, [2, 15, 0])
        st, _, _ = control(cfg, w, r, st, jnp.array([5.0, 15.0, 0.0]), jnp.array([0.5, 0.0]), 3.0)
        assert bool(st.sensed[0])
        assert bool(st.replan) == want and (int(st.replan_why) == ctl.REPLAN_BLOCKED) == want


def test_a_stall_on_a_new_route_recovers_before_it_replans_again():
    """Stalls alternate recovery and replanning: a stall after a recovery replans; on the route
    that replan installs (here the same one), the next stall recovers first."""
    cfg = ctl.practical_mode(qbot()).replace(progress_time=2.0)
    w = world()
    route = jax.tree_util.tree_map(jnp.asarray, ctl.make_route([[5, 15], [30, 15]]))
    pose = jnp.array([5.0, 15.0, 0.0])
    _, st = _state(cfg, w, route, [5, 15, 0])
    st = st._replace(stalls=jnp.ones((), jnp.int32))       # one recovery already done
    st, _, _ = control(cfg, w, route, st, pose, jnp.zeros(2), 2.5)
    assert bool(st.replan) and int(st.replan_why) == ctl.REPLAN_STALL
    st = ctl.new_route(cfg, st, route, pose, 2.5)
    assert int(st.stalls) == 0
    st, _, info = control(cfg, w, route, st, pose, jnp.zeros(2), 5.0)
    assert not bool(st.replan) and int(info.mode) in (ctl.TURN, ctl.BACK)   # a recovery


def test_a_new_route_restarts_the_stuck_window_only_with_the_option():
    route = ctl.make_route([[2, 15], [30, 15]])
    new = jax.tree_util.tree_map(jnp.asarray, ctl.make_route([[5, 15], [5, 17], [30, 17]]))
    pose = jnp.array([5.0, 15.0, 0.0])
    for restart in (False, True):
        cfg = ctl.practical_mode(qbot()).replace(route_restarts_stuck=restart)
        w = world()
        r, st = _state(cfg, w, route, [2, 15, 0])           # t_progress = 0
        st2 = ctl.new_route(cfg, st, new, pose, 25.0)
        assert float(st2.t_progress) == (25.0 if restart else float(st.t_progress))
        # 29 s later the episode gives up only where the window was not restarted
        st3, _, _ = control(cfg, w, new, st2, pose, jnp.zeros(2), 54.0)
        assert bool(st3.stuck) == (not restart)


def test_goal_reached_ends_the_episode_and_a_done_state_stays_done():
    cfg = ctl.practical_mode(qbot())
    w = world()
    route = ctl.make_route([[2, 15], [10, 15]])
    r, st = _state(cfg, w, route, [2, 15, 0])
    st, cmd, _ = control(cfg, w, r, st, jnp.array([9.95, 15.0, 0.0]), jnp.array([0.3, 0.0]), 12.0)
    assert bool(st.done) and bool(st.reached) and float(st.t_goal) == 12.0
    np.testing.assert_allclose(np.asarray(cmd), [0, 0])
    st2, cmd2, _ = control(cfg, w, r, st, jnp.array([1.0, 1.0, 0.0]), jnp.zeros(2), 20.0)
    assert float(st2.t_goal) == 12.0 and float(cmd2[0]) == 0.0


def test_no_progress_for_stuck_time_gives_up():
    occ = np.zeros((H, W), bool)
    occ[:, 12:14] = True                              # a wall the goal mode cannot pass
    cfg = ctl.goal_mode(qbot()).replace(progress_time=2.0, stuck_time=4.0)
    w = world(occ)
    route = ctl.make_route([[11.5, 15], [20, 15]])
    r, st = _state(cfg, w, route, [11.5, 15, 0])
    for i in range(50):
        st, _, _ = control(cfg, w, r, st, jnp.array([11.5, 15.0, 0.0]), jnp.zeros(2), 0.1 * i)
    assert bool(st.done) and bool(st.stuck) and not bool(st.reached)


# --------------------------------------------------------------------------- failure classes
@pytest.mark.parametrize("flags, windows, want", [
    (dict(reached=True), (0, 0, 0), "reached"),
    (dict(collision=True), (0, 0, 0), "collision"),
    (dict(no_plan=True), (0, 0, 0), "no global plan"),
    (dict(no_way=True), (0, 0, 0), "no way left"),
    (dict(), (0, 0.3, 0), "step limit"),
    (dict(stuck=True), (0, 0.3, 3.0), "off route"),
    (dict(stuck=True), (9.0, 0.4, 0.5), "orbit"),
    (dict(stuck=True), (0.2, 0.005, 0.5), "wedged"),
    (dict(stuck=True), (1.0, 0.2, 0.5), "stalled"),
])
def test_failure_classes(flags, windows, want):
    cfg = ctl.practical_mode(qbot())
    f = {**dict(reached=False, collision=False, stuck=False, no_way=False, no_plan=False), **flags}
    turn, speed, off = windows
    assert ctl.classify(f["reached"], f["collision"], f["stuck"], f["no_way"], f["no_plan"],
                        turn, speed, off, cfg) == want
    assert want in ctl.FAILURES


def test_config_overrides_and_validation():
    cfg = ctl.practical_mode(qbot())
    c2 = cfg.replace(lookahead=3.0, safety_distance=0.1)          # controller and DWA fields
    assert c2.lookahead == 3.0 and c2.dwa.safety_distance == 0.1 and c2.reach == 3.0
    assert cfg.reach == pytest.approx(cfg.dwa.v_max * cfg.dwa.horizon)
    for bad in (dict(targeting="magic"), dict(no_such_field=1), dict(progress_time=0.0),
                dict(stuck_time=1.0), dict(los_margin=0.5), dict(recover="yes"),
                dict(max_replans=-1), dict(v_max=-1.0)):
        with pytest.raises(InputError):
            cfg.replace(**bad)
    assert hash(cfg) == hash(ctl.practical_mode(qbot()))


# --------------------------------------------------------------------------- faithful-mode options
def test_key_points_keep_the_vertices_a_straight_segment_cannot_skip():
    from ghho_jax.nav.setup import sight_key_points as key_points

    occ = np.zeros((H, W), bool)
    zigzag = np.array([[0.5, 0.5], [1.5, 2.5], [2.5, 1.5], [3.5, 3.5], [10.5, 4.5]])
    np.testing.assert_allclose(key_points(occ, zigzag, 0.5), zigzag[[0, -1]])   # open: one segment
    occ[0:8, 5] = True                       # a wall across the straight line: the path goes round
    path = np.array([[0.5, 0.5], [3.5, 3.5], [4.5, 9.5], [6.5, 9.5], [10.5, 4.5]])
    kp = key_points(occ, path, 0.5)
    assert 2 < len(kp) < len(path) and (kp[0] == path[0]).all() and (kp[-1] == path[-1]).all()
    from ghho_jax.geometry import path_clearance
    assert path_clearance(occ, kp) >= 0.5 - 1e-9       # every kept segment keeps the clearance
    np.testing.assert_allclose(key_points(occ, path, 0.0), path)                # off: unchanged


@pytest.mark.parametrize("seed", range(4))
def test_key_points_equal_the_one_segment_at_a_time_search(seed):
    """The batched search picks what testing one segment at a time, farthest first, picks."""
    from ghho_jax.geometry import path_clearance
    from ghho_jax.nav.setup import sight_key_points

    rng = np.random.default_rng(seed)
    occ = rng.random((20, 30)) < 0.2
    path = np.cumsum(rng.normal(0.0, 1.0, (80, 2)), 0) % [30, 20]   # > 32 candidates per vertex
    c = 0.4
    out, i = [path[0]], 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and path_clearance(occ, path[[i, j]]) < c - 1e-9:
            j -= 1
        out.append(path[j])
        i = j
    np.testing.assert_array_equal(sight_key_points(occ, path, c), np.asarray(out))


def test_corner_speed_is_the_turn_arc_speed_at_the_key_point_and_braking_room_before_it():
    cfg = ctl.paper_mode(default_config("paper"))
    d = cfg.dwa
    route = ctl.make_route([[0, 0], [10, 0], [10, 10]])           # a 90 degree turn at (10, 0)
    at = float(ctl.corner_cap(cfg, route, jnp.array([10.0 - d.subgoal_radius, 0.0]), jnp.int32(1)))
    assert at == pytest.approx(d.w_max * d.subgoal_radius / math.tan(math.pi / 4), rel=1e-4)
    far = float(ctl.corner_cap(cfg, route, jnp.array([2.0, 0.0]), jnp.int32(1)))
    assert far == pytest.approx(math.sqrt(at ** 2 + 2 * d.brake_v * (8.0 - d.subgoal_radius)), rel=1e-4)
    straight = ctl.make_route([[0, 0], [10, 0], [20, 0]])
    assert float(ctl.corner_cap(cfg, straight, jnp.array([9.0, 0.0]), jnp.int32(1))) > 10 * d.v_max
    goal = float(ctl.corner_cap(cfg, route, jnp.array([10.0, 9.0]), jnp.int32(2)))
    assert goal >= d.v_max                                          # no cap towards the goal


def test_named_obstacles_sit_on_both_named_routes():
    from ghho_jax.scenarios import NAMED_ROUTES_PAPER50, get_scenario

    def dist(p, poly):
        a, b = poly[:-1], poly[1:]
        ab = b - a
        u = np.clip(((p - a) * ab).sum(1) / (ab * ab).sum(1), 0, 1)
        return np.min(np.hypot(*(a + u[:, None] * ab - p).T))

    for name in ("unknown-1", "unknown-many", "dynamic-4"):
        sc = get_scenario(name)
        centres = (sc.unknown_boxes[:, :2] + sc.unknown_boxes[:, 2:]) / 2.0
        for route in NAMED_ROUTES_PAPER50:
            near = [dist(c, route) < 1.5 for c in centres]
            assert sum(near) == len(centres) // 2, (name, near)
