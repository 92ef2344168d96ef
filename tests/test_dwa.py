"""DWA local planner: config validation, world, one control step, the paper's behaviours.

Scenario worlds share one shape (56 x 60 cells of 1 m, one unknown box, one moving obstacle slot)
so each configuration compiles once for the whole module. Whole episodes run the navigation
controller in its goal mode (the DWA aimed at the goal) on the kinematic runner."""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ghho_jax.dwa import costs, default_config, dwa_step, jitted_step, make_world
from ghho_jax.dwa import controller as ctl
from ghho_jax.dwa.world import moving_state
from ghho_jax.errors import InputError
from ghho_jax.maps.gridmap import GridMap
from ghho_jax.nav.runner import run_episodes

H, W = 56, 60
CY = H // 2
STEPS = 400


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


def run(cfg, world, start, goal, steps=STEPS):
    """One DWA episode towards ``goal`` (the controller's goal mode, never giving up early):
    a metrics dict and the (T,) traces of the valid steps."""
    c = ctl.goal_mode(cfg).replace(stuck_time=1e4, progress_time=1e4)
    start = np.asarray(start, np.float32)
    route = ctl.stack_routes([ctl.make_route([start[:2], goal])])
    out = run_episodes(c, world, route, start[None], steps, traces=True)
    tr = out["traces"]
    v = tr["valid"][0].astype(bool)
    t = {k: np.asarray(a[0])[v] for k, a in tr.items()}
    m = {"reached": bool(out["reached"][0]), "collision": bool(out["collision"][0]),
         "contact": bool(out["contact"][0]), "min_clearance": float(out["min_clear"][0]),
         "path_length": float(out["length"][0]), "safe": float(out["min_clear"][0]) >= cfg.radius,
         "dynamic_weighting_steps": int(t["dynamic_weighting"].sum()),
         "attraction_steps": int(t["attraction"].sum())}
    return m, t


#: the navigation planners' reading of the paper's "continuous obstacle" (ghho_jax.nav.navigate)
READING = dict(trap_full_fan=True, trap_ignore_border=True)


@pytest.fixture(scope="module")
def cfgs():
    return {"trad": default_config(variant="traditional"), "impr": default_config(**READING),
            "sector": default_config(use_dynamic_weighting=False),
            "noattr": default_config(use_attraction=False, **READING),
            "literal": default_config()}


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
                                 dict(trap_min_run=99), dict(safety_distance=-0.1),
                                 dict(moving_reverse="yes")])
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


def test_a_robot_in_contact_may_move_out_but_not_deeper():
    """A robot pushed into contact with a wall (centre 0.2 m from it, radius 0.3 m), standing,
    facing away: moving away is admissible, so it leaves; facing the wall it may only stop or
    turn (before, every move of a robot in contact was inadmissible and it stayed wedged)."""
    occ = empty()
    occ[:, 20] = True                                      # the wall's face at x = 21 m
    w = world_of(occ)
    cfg = default_config(safety_distance=0.05, admissible_omega=False, record_candidates=True)
    away = jnp.array([21.2, CY, 0.0, 0.0, 0.0], jnp.float32)
    v, _, info = dwa_step(cfg, w, away, jnp.array([40.0, CY]), 0.0, jnp.zeros((1,), bool))
    assert float(v) > 0 and not bool(info.no_admissible)
    towards = away.at[2].set(math.pi)
    _, _, info = dwa_step(cfg, w, towards, jnp.array([0.0, CY]), 0.0, jnp.zeros((1,), bool))
    from ghho_jax.dwa.planner import window_axes

    adm = np.asarray(info.candidate_admissible)
    vs = np.repeat(np.asarray(window_axes(cfg, 0.0, 0.0)[0]), cfg.samples[1])   # v-major
    assert adm.any() and not adm[vs > 1e-6].any()          # only standing or turning in place


@pytest.mark.slow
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


# --------------------------------------------------------------------------- the paper's figures
@pytest.mark.slow
def test_fig6_wall_ahead_improved_turns_earlier_and_gentler(cfgs):
    w = fig6_world()
    start, goal = [13.0, CY, 0.0], [37.0, CY]
    out = {}
    for name in ("trad", "sector", "impr"):
        m, tr = run(cfgs[name], w, start, goal)
        x, y, om = tr["x"], tr["y"], tr["w"]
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


@pytest.mark.slow
def test_fig7_u_trap(cfgs):
    w = fig7_world()
    start, goal = [12.0, CY + 0.5, 0.0], [42.0, CY + 0.5]
    mt, _ = run(cfgs["trad"], w, start, goal)
    mi, _ = run(cfgs["impr"], w, start, goal)
    assert not mt["reached"] and not mt["collision"]
    assert mi["reached"] and not mi["collision"] and mi["safe"]
    assert mi["dynamic_weighting_steps"] > 0


@pytest.mark.slow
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


@pytest.mark.slow
def test_robot_at_the_admissibility_edge_can_still_turn_away():
    """Eq. (19)'s omega bound let a robot ~1 mm from the admissibility boundary turn at only
    |w| <= sqrt(2 dist b_w) (0.07 rad/s): wedged beside a wall it stalled for good.
    admissible_omega=False (the navigation planners' setting) keeps turning on the spot
    admissible."""
    occ = empty()
    occ[CY + 1:CY + 3, 10:30] = True                   # a wall just above the robot
    w = world_of(occ)
    cfg = default_config("qbot2e", admissible_omega=False)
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


def test_safety_distance_keeps_the_band_and_lets_a_robot_inside_it_leave():
    """Sec. 3.1.2 (3): with a safety distance a rollout that enters the band of radius + d is
    inadmissible; a robot already inside the band (pushed there) may turn and back out, never
    go deeper."""
    occ = empty()
    occ[:, 20] = True
    w = world_of(occ)
    goal = jnp.array([40.0, CY], jnp.float32)
    sensed = jnp.zeros((1,), bool)
    far = jnp.array([20.0 - 0.3 - 0.2, CY, 0.0, 0.0, 0.0], jnp.float32)   # 0.2 m of gap, facing it
    c0 = default_config(admissible_omega=False, record_candidates=True)
    c1 = c0.replace(safety_distance=0.25)
    n0 = int(jitted_step(c0)(w, far, goal, 0.0, sensed)[2].n_admissible)
    i1 = jitted_step(c1)(w, far, goal, 0.0, sensed)[2]
    assert int(i1.n_admissible) > 0                         # inside the band: turning is allowed
    assert int(i1.n_admissible) < n0
    # every admissible rollout keeps at least the clearance it starts with
    adm = np.asarray(i1.candidate_admissible)
    ends = np.asarray(i1.candidates)[adm][:, -1, 0]
    assert np.all(ends <= float(far[0]) + 1e-4)


def test_reversed_prediction_of_a_disc_that_turns_back():
    """A disc moving away from the robot along its sweep: the constant-velocity prediction lets
    the robot drive into the disc's wake at full speed; with moving_reverse the rollouts also
    clear the disc's reversed prediction and fewer fast samples are admissible."""
    w = world_of(empty(), moving=[[26.0, CY - 0.5, 26.0, CY + 6.0, 0.6, 0.4]])
    state = jnp.array([25.3, CY - 0.5, 0.0, 0.6, 0.0], jnp.float32)
    goal = jnp.array([40.0, CY - 0.5], jnp.float32)
    sensed = jnp.zeros((1,), bool)
    base = default_config("qbot2e", record_candidates=True)
    t = 0.5            # the disc at (26, CY - 0.2) moving +y, away from the robot's line
    n_fwd = int(jitted_step(base)(w, state, goal, t, sensed)[2].n_admissible)
    n_rev = int(jitted_step(base.replace(moving_reverse=True))(w, state, goal, t, sensed)[2].n_admissible)
    assert n_rev < n_fwd


@pytest.mark.slow
def test_line_of_sight_keeps_the_radius_along_the_segment():
    """Sec. 3.1.5's test: a segment passing 0.45 m below a block is clear for a 0.3 m robot and not
    for a 0.5 m one (the 1-Lipschitz bound between consecutive samples); one through the block is
    never clear; the robot's own position is not tested (a robot at its radius from a wall sees a
    target away from it)."""
    from ghho_jax.dwa.planner import line_of_sight
    from ghho_jax.dwa.world import static_clearance_xy

    occ = empty()
    occ[CY + 1:, 30:32] = True
    w = world_of(occ)
    cfg = default_config()
    dist = lambda x, y: static_clearance_xy(w, x, y, jnp.zeros((1,), bool))  # noqa: E731
    a = jnp.array([28.0, CY + 1 - 0.45], jnp.float32)
    b = jnp.array([34.0, CY + 1 - 0.45], jnp.float32)
    assert bool(line_of_sight(cfg, w, a, b, dist))
    assert not bool(line_of_sight(cfg.replace(radius=0.5), w, a, b, dist))
    assert not bool(line_of_sight(cfg, w, a, jnp.array([31.0, CY + 3.0], jnp.float32), dist))
    at_wall = jnp.array([29.7, CY + 3.0], jnp.float32)               # 0.3 m from the block's side
    assert bool(line_of_sight(cfg, w, at_wall, jnp.array([20.0, CY + 3.0], jnp.float32), dist))


def test_a_disc_margin_that_grows_with_the_prediction_time_admits_fewer_samples():
    """moving_margin_rate (an option, off by default): a disc crossing 1 m ahead of a robot at
    speed; with a margin of 0.1 m per second of prediction fewer samples are admissible."""
    w = world_of(empty(), moving=[[27.0, CY - 8.0, 27.0, CY + 8.0, 0.5, 0.4]])
    state = jnp.array([26.0, CY, 0.0, 0.6, 0.0], jnp.float32)
    goal = jnp.array([40.0, CY], jnp.float32)
    sensed = jnp.zeros((1,), bool)
    base = default_config("qbot2e", safety_distance=0.05, moving_reverse=True)
    t = 14.0           # the disc at (27, CY - 1) moving +y, across the robot's line 1 m ahead
    n_on = int(jitted_step(base.replace(moving_margin_rate=0.1))(w, state, goal, t, sensed)[2]
               .n_admissible)
    n_off = int(jitted_step(base)(w, state, goal, t, sensed)[2].n_admissible)
    assert 0 < n_on < n_off


def test_moving_reach_covers_a_disc_that_turns_back_during_the_rollout():
    """moving_reach: a disc now at p moving at v may be anywhere on p + s v, |s| <= tau, at time
    tau (it may turn back at any moment); the forward and reversed predictions are only the two
    ends of that stretch, and a point beside its middle is far from both."""
    from ghho_jax.dwa.world import moving_distance_xy, moving_reach_distance_xy
    from ghho_jax.nav.navigate import controller_config

    w = world_of(empty(), moving=[[10.0, 10.0, 20.0, 10.0, 1.0, 0.4]])
    pos, vel = (jnp.asarray(a) for a in moving_state(w, jnp.float32(2.0)))   # at (12, 10), +x
    seen = jnp.ones((1,), bool)
    x = jnp.array([12.0, 12.0, 9.0, 16.0], jnp.float32)
    y = jnp.array([10.6, 10.0, 10.0, 10.0], jnp.float32)
    tau = jnp.float32(2.0)
    reach = np.asarray(moving_reach_distance_xy(w, x, y, pos, vel, tau, seen))
    np.testing.assert_allclose(reach, [0.2, -0.4, 0.6, 1.6], atol=1e-4)
    ends = np.minimum(*(np.asarray(moving_distance_xy(w, x, y, (pos[:, 0] + s * vel[:, 0])[:, None],
                                                      (pos[:, 1] + s * vel[:, 1])[:, None], seen))
                        for s in (tau, -tau)))
    assert ends[0] > 1.6 > reach[0]              # beside the middle: far from both ends
    assert np.all(reach <= ends + 1e-6)
    assert controller_config("ghho-dwa-replan", "qbot2e").dwa.moving_reach      # practical mode
    assert not controller_config("ghho-dwa", "qbot2e").dwa.moving_reach         # the paper's
    assert ctl.PRACTICAL_DWA == {"moving_reach": True}


def test_moving_patrol_predicts_the_disc_that_turns_back_at_its_end():
    """moving_patrol: a disc 0.1 m before the end of its segment, moving away from the robot,
    turns back in 0.17 s. At constant velocity it stays ahead of a robot that follows it at full
    speed, so that rollout is admissible; on its patrol it comes back and meets the rollout too
    soon to brake (inadmissible). Where no disc turns back within the horizon the two
    predictions agree."""
    from ghho_jax.dwa.planner import window

    w = world_of(empty(), moving=[[10.0, CY, 13.0, CY, 0.6, 0.4]])
    t = 2.9 / 0.6                                          # the disc at x = 12.9, moving +x
    np.testing.assert_allclose(np.asarray(moving_state(w, jnp.float32(t))[0])[0], [12.9, CY],
                               atol=1e-4)
    goal = jnp.array([20.0, CY], jnp.float32)

    def admissible(state, t, patrol):
        """The window's samples and which of them are admissible."""
        cfg = default_config("qbot2e", safety_distance=0.05, record_candidates=True,
                             moving_reverse=False, moving_reach=False, moving_patrol=patrol)
        _, _, info = dwa_step(cfg, w, state, goal, t, jnp.zeros((1,), bool))
        vs, ws = (np.asarray(a) for a in window(cfg, state[3], state[4]))
        return vs, ws, np.asarray(info.candidate_admissible)

    state = jnp.array([11.8, CY, 0.0, 0.65, 0.0], jnp.float32)
    fast = []
    for patrol in (False, True):
        vs, ws, ok = admissible(state, t, patrol)
        straight = (vs == vs.max()) & (np.abs(ws) < 1e-6)      # full speed ahead
        assert straight.sum() == 1
        fast.append(bool(ok[straight][0]))
    assert fast == [True, False]
    t_far = 0.5 / 0.6                                      # at x = 10.5, moving +x: no turn in 2 s
    state_far = jnp.array([7.0, CY, 0.0, 0.65, 0.0], jnp.float32)
    np.testing.assert_array_equal(admissible(state_far, t_far, False)[2],
                                  admissible(state_far, t_far, True)[2])


def test_the_qbot_samples_only_what_its_wheels_can_drive():
    """V_s of a differential drive: both wheel rims within 0.7 m/s, 0.23 m apart (the Kobuki
    driver; the MJCF clips its wheel servos there). At 0.7 m/s, with a target to the left, the
    fast turning samples of the window are inadmissible, so the command is one the physics robot
    follows; the paper's Table 9 robot has no wheel limit."""
    from ghho_jax.dwa.planner import window
    from ghho_jax.sim.arena import WHEEL_RADIUS, WHEEL_TRACK, load_robot_spec

    cfg = default_config("qbot2e", safety_distance=0.05, record_candidates=True)
    assert cfg.wheel_track == pytest.approx(WHEEL_TRACK)
    spec = load_robot_spec()
    servo = max(a.ctrlrange[1] for a in spec.actuators)
    assert cfg.wheel_speed_max == pytest.approx(servo * WHEEL_RADIUS)
    state = jnp.array([20.0, CY, 0.0, 0.7, 0.5], jnp.float32)
    goal = jnp.array([22.0, CY + 3.0], jnp.float32)
    v, om, info = dwa_step(cfg, world_of(empty()), state, goal, 0.0, jnp.zeros((1,), bool))
    vs, ws = (np.asarray(a) for a in window(cfg, state[3], state[4]))
    adm = np.asarray(info.candidate_admissible)
    wheel = np.abs(vs) + 0.5 * WHEEL_TRACK * np.abs(ws)
    assert adm.any() and (~adm & (wheel > 0.7 + 1e-6)).any()
    assert np.all(wheel[adm] <= 0.7 + 1e-6)
    assert float(v) + 0.5 * WHEEL_TRACK * abs(float(om)) <= 0.7 + 1e-6
    assert default_config("paper").wheel_track == 0.0
