"""Physics validation: QBot 2e model, arena from a map, native and MJX backends, closed loop."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from ghho_jax.errors import InputError  # noqa: E402
from ghho_jax.maps.gridmap import GridMap  # noqa: E402
from ghho_jax.sim import (ModelLoadError, Obstacle, Scenario, arena_for, build_arena,  # noqa: E402
                          default_backend, find_free_start, make_sim, merge_rectangles,
                          obstacle_positions, rectangles_to_mask, wheel_speeds)
from ghho_jax.sim.closed_loop import go_to_goal_controller, run_native  # noqa: E402
from ghho_jax.sim.native import NativeSim  # noqa: E402

R, L = 0.035, 0.23


def open_map(n: int = 12, res: float = 1.0) -> GridMap:
    return GridMap(np.zeros((n, n), bool), res)


def sim_for(scenarios, **kw):
    arena = arena_for(scenarios, **kw)
    return NativeSim(arena, nthread=0)


def run_const(sim, scenarios, action, periods):
    st = sim.reset(scenarios)
    act = np.tile(np.asarray(action, float), (st.batch, 1))
    for _ in range(periods):
        st = sim.step(st, act)
    return st


# ------------------------------------------------------------------------------ model behaviour
def test_model_mass_and_wheel_geometry():
    m = mujoco.MjModel.from_xml_path(os.path.join(os.path.dirname(__file__), "..", "models",
                                                  "qbot2e.xml"))
    base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "base")
    assert math.isclose(m.body_subtreemass[base], 3.6, rel_tol=1e-9)
    gl = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "wheel_left")
    gr = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "wheel_right")
    assert m.geom_size[gl][0] == pytest.approx(R)
    bl, br = m.geom_bodyid[gl], m.geom_bodyid[gr]
    assert m.body_pos[bl][1] - m.body_pos[br][1] == pytest.approx(L)
    chassis = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "chassis")
    assert m.geom_size[chassis][0] == pytest.approx(0.176)
    # only wheels and casters touch the floor; the chassis does not
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")

    def touches(a, b):
        return bool((m.geom_contype[a] & m.geom_conaffinity[b])
                    or (m.geom_contype[b] & m.geom_conaffinity[a]))

    assert touches(floor, gl) and touches(floor, gr)
    assert not touches(floor, chassis)
    casters = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n)
               for n in ("caster_front", "caster_rear")]
    for c in casters:
        assert touches(floor, c) and m.geom_condim[c] == 1 and m.geom_priority[c] > 0


def test_18_rad_s_on_both_wheels_gives_063_m_s():
    sc = Scenario(open_map(), (1.5, 6.0, 0.0), (10.5, 6.0))
    sim = sim_for(sc)
    v = 18 * R
    assert np.allclose(wheel_speeds(v, 0.0), [18.0, 18.0])
    st = run_const(sim, sc, (v, 0.0), 20)          # 2 s
    x0 = st.pose[0, 0]
    st2 = sim.step(st, np.array([[v, 0.0]]))
    measured = (st2.pose[0, 0] - x0) / 0.1
    # steady state: contact penetration (~0.14 mm) shortens the rolling radius by 0.4 %
    assert measured == pytest.approx(0.63, abs=0.01)
    assert st2.vel[0, 0] == pytest.approx(0.63, abs=0.01)
    assert abs(st2.pose[0, 1] - 6.0) < 1e-3 and abs(st2.pose[0, 2]) < 1e-3
    assert not st2.collided.any() and not st2.failed.any()


def test_turn_in_place():
    sc = Scenario(open_map(), (6.0, 6.0, 0.3), (10.5, 6.0))
    sim = sim_for(sc)
    # opposite wheel speeds +-10 rad/s: omega = 2 * 10 * r / L
    w_expected = 2 * 10 * R / L
    assert np.allclose(wheel_speeds(0.0, w_expected), [-10.0, 10.0])
    st = run_const(sim, sc, (0.0, w_expected), 10)  # 1 s
    assert st.vel[0, 1] == pytest.approx(w_expected, rel=0.02)
    assert abs(st.vel[0, 0]) < 0.01
    assert np.hypot(st.pose[0, 0] - 6.0, st.pose[0, 1] - 6.0) < 0.01  # little translation
    turned = np.mod(st.pose[0, 2] - 0.3, 2 * np.pi)
    assert turned == pytest.approx(w_expected * 1.0, abs=0.1)


def test_unicycle_agreement():
    """Physics under a smooth commanded (v, omega) trace vs the unicycle model integrated with the
    same commands: within 5 cm and 0.05 rad over 6 s (the servo lag is a few ms)."""
    sc = Scenario(open_map(16), (3.0, 8.0, 0.0), (14.5, 8.0))
    sim = sim_for(sc)
    st = sim.reset(sc)
    dt = 0.1
    x, y, th = sc.start
    errs = []
    for k in range(60):
        t = k * dt
        v = 0.35 + 0.2 * math.sin(0.5 * t)
        w = 0.6 * math.sin(0.8 * t)
        st, poses = sim.trajectory_step(st, np.array([[v, w]]))
        for _ in range(20):                       # unicycle, same 5 ms sub-steps
            x += v * math.cos(th) * 0.005
            y += v * math.sin(th) * 0.005
            th += w * 0.005
        errs.append((math.hypot(st.pose[0, 0] - x, st.pose[0, 1] - y),
                     abs(math.remainder(st.pose[0, 2] - th, 2 * math.pi))))
        assert np.allclose(poses[0, -1], st.pose[0])
    errs = np.asarray(errs)
    assert errs[:, 0].max() < 0.05, errs[:, 0].max()
    assert errs[:, 1].max() < 0.05, errs[:, 1].max()
    assert errs[:, 0].max() > 0  # the physics is not the kinematic model itself


def test_driving_into_a_box_is_a_collision():
    occ = np.zeros((10, 10), bool)
    occ[3:7, 6] = True                            # wall segment at x in [6, 7]
    gm = GridMap(occ, 1.0)
    sc = Scenario(gm, (3.0, 5.0, 0.0), (9.5, 5.0))
    sim = sim_for(sc)
    st = sim.reset(sc)
    first = None
    for k in range(60):
        st = sim.step(st, np.array([[0.5, 0.0]]))
        if st.collided[0] and first is None:
            first = k
            x_at = st.pose[0, 0]
    assert first is not None
    # contact happens when the footprint (0.176 m) reaches the box face at x = 6
    assert 6.0 - 0.176 - 0.06 < x_at < 6.0 - 0.176 + 0.02
    assert st.ever_collided[0]
    assert st.pose[0, 0] < 6.0 - 0.1             # the box stopped it
    # the same drive parallel to the wall does not collide
    sc2 = Scenario(gm, (1.0, 8.5, 0.0), (9.5, 8.5))
    st2 = run_const(sim_for(sc2), sc2, (0.5, 0.0), 40)
    assert not st2.ever_collided.any() and st2.pose[0, 0] > 2.9   # 4 s at 0.5 m/s


def test_static_and_moving_obstacle_slots():
    gm = open_map(12)
    static = Obstacle(start=(6.0, 6.0))
    mover = Obstacle(start=(2.0, 2.0), end=(2.0, 10.0), speed=1.0)
    # robot parked in the mover's way; a second env has no obstacles at all
    sc = Scenario(gm, (2.0, 6.0, 0.0), (10.5, 10.5), (static, mover))
    sc_empty = Scenario(gm, (2.0, 6.0, 0.0), (10.5, 10.5))
    sim = sim_for([sc, sc_empty])
    st = sim.reset([sc, sc_empty])
    hit = np.zeros(2, bool)
    for k in range(40):                            # 4 s: mover reaches y = 6 at about 3.6 s
        st = sim.step(st, np.zeros((2, 2)))
        hit |= st.collided
        expect = obstacle_positions([[2.0, 2.0]], [[2.0, 10.0]], [1.0], st.t[0])
        assert np.allclose(st.obstacle_xy[0, 1], expect[0])
    assert hit[0] and not hit[1]
    # slot positions written into the physics follow the law
    assert np.allclose(st.obstacle_xy[0, 0], (6.0, 6.0))
    # triangle wave: back at the start after 2 * length / speed
    assert np.allclose(obstacle_positions([[0.0, 0.0]], [[4.0, 0.0]], [2.0], 4.0), [[0.0, 0.0]])
    assert np.allclose(obstacle_positions([[0.0, 0.0]], [[4.0, 0.0]], [2.0], 3.0), [[2.0, 0.0]])


def test_nan_state_is_a_failed_episode_not_propagated():
    gm = open_map(10)
    sc = Scenario(gm, (3.0, 5.0, 0.0), (8.5, 5.0))
    sim = sim_for([sc, sc, sc])
    st = sim.reset([sc, sc, sc])
    st.physics[0, sim._qvel] = np.nan                # env 0: NaN state
    st.physics[1, sim._qvel.start + 6] = 1e30         # env 1: wheel spinning absurdly fast
    act = np.array([[0.3, 0.0], [0.3, 0.0], [0.3, 0.0]])
    st = sim.step(st, act)
    st = sim.step(st, np.array([[0.3, 0.0], [0.3, 0.0], [np.nan, 0.0]]))
    assert st.failed[0] and "NaN" in st.reason[0]
    assert st.failed[1] and "NaN" in st.reason[1]
    assert st.failed[2] and st.reason[2] == "non-finite action"
    st = sim.step(st, act)
    assert np.all(np.isfinite(st.pose[1:])) and not st.collided.any()
    # a fresh env in the same batch keeps running
    st = sim.reset([sc, sc])
    st = sim.step(st, np.array([[0.3, 0.0], [0.3, 0.0]]))
    assert not st.failed.any()


# ------------------------------------------------------------------------------ arena
@pytest.mark.parametrize("seed", range(6))
def test_merge_rectangles_exact(seed):
    rng = np.random.default_rng(seed)
    occ = rng.random((23, 31)) < (0.1 + 0.12 * seed)
    rects = merge_rectangles(occ)
    cover = rectangles_to_mask(rects, occ.shape)
    assert np.array_equal(cover > 0, occ) and cover.max(initial=0) <= 1
    assert len(rects) <= occ.sum()


def test_merge_builtin_maps_and_box_counts():
    from ghho_jax.maps import builtin_scenario

    for name, most in (("paper-50", 60), ("lab", 12)):
        occ = builtin_scenario(name).grid_map.occupancy
        rects = merge_rectangles(occ)
        cover = rectangles_to_mask(rects, occ.shape)
        assert np.array_equal(cover > 0, occ) and cover.max() == 1
        assert len(rects) <= most, (name, len(rects), int(occ.sum()))
    # a filled block is one box, an empty map none, a full map one
    occ = np.zeros((5, 7), bool)
    occ[1:4, 2:6] = True
    assert merge_rectangles(occ).tolist() == [[2, 1, 4, 3]]
    assert merge_rectangles(np.zeros((3, 3), bool)).shape == (0, 4)
    assert len(merge_rectangles(np.ones((4, 4), bool))) == 1


def test_arena_geoms_match_the_map():
    occ = np.zeros((6, 8), bool)
    occ[2:4, 3:5] = True
    gm = GridMap(occ, 0.5, origin=(1.0, -2.0))
    arena = build_arena(gm, [Obstacle((2.0, -1.0))])
    m = arena.model
    box = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "map_box0")
    # cells x 3..4, y 2..3 at 0.5 m: centre grid (4, 3) -> (1 + 4 * 0.5, -2 + 3 * 0.5), half 0.5
    assert np.allclose(m.geom_pos[box][:2], (3.0, -0.5)) and np.allclose(m.geom_size[box][:2], 0.5)
    assert arena.n_boxes == 1 and arena.n_slots == 1 and len(arena.obstacle_geoms) == 1 + 4 + 1
    # the arena MJCF reloads on its own
    m2 = mujoco.MjModel.from_xml_string(arena.xml)
    assert m2.ngeom == m.ngeom and m2.nmocap == 1


# ------------------------------------------------------------------------------ bad inputs
def test_bad_inputs():
    occ = np.zeros((6, 6), bool)
    occ[2, 2] = True
    gm = GridMap(occ, 1.0)
    with pytest.raises(InputError, match="start"):
        Scenario(gm, (2.5, 2.5, 0.0), (5.5, 5.5))             # on a blocked cell
    with pytest.raises(InputError, match="footprint"):
        Scenario(gm, (3.1, 2.5, 0.0), (5.5, 5.5))             # footprint overlaps the box
    with pytest.raises(InputError, match="start"):
        Scenario(gm, (-3.0, 2.5, 0.0), (5.5, 5.5))            # outside the map
    with pytest.raises(InputError, match="start"):
        Scenario(gm, (1.5, float("nan"), 0.0), (5.5, 5.5))
    full = GridMap(np.ones((4, 4), bool), 1.0)
    with pytest.raises(InputError, match="no free cell"):
        Scenario(full, (1.5, 1.5, 0.0), (2.5, 2.5))
    with pytest.raises(InputError, match="no free cell"):
        find_free_start(full)
    tiny = GridMap(np.zeros((3, 3), bool), 0.1)                # 0.3 m room: the robot never fits
    with pytest.raises(InputError, match="fits"):
        find_free_start(tiny)
    assert find_free_start(gm) == (0.5, 0.5)
    with pytest.raises(InputError, match="control_dt"):
        build_arena(gm, control_dt=0.0123)
    with pytest.raises(InputError, match="half_size"):
        Obstacle((1.0, 1.0), half_size=(0.0, 0.2))
    with pytest.raises(InputError, match="speed"):
        Obstacle((1.0, 1.0), (2.0, 2.0), speed=-1.0)
    sc = Scenario(gm, (0.5, 0.5, 0.0), (5.5, 5.5), (Obstacle((4.5, 0.5)),))
    sim = sim_for(sc)
    big = Scenario(gm, (0.5, 0.5, 0.0), (5.5, 5.5), (Obstacle((4.5, 0.5), half_size=(0.4, 0.4)),))
    with pytest.raises(InputError, match="half_size"):
        sim.reset(big)
    with pytest.raises(InputError, match="obstacles"):
        sim.reset(Scenario(gm, (0.5, 0.5, 0.0), (5.5, 5.5), (Obstacle((4.5, 0.5)),) * 2))
    with pytest.raises(InputError, match="grid_map"):
        sim.reset(Scenario(open_map(6), (0.5, 0.5, 0.0), (5.5, 5.5)))
    st = sim.reset(sc)
    with pytest.raises(InputError, match="action"):
        sim.step(st, np.zeros((1, 3)))
    with pytest.raises(InputError, match="action"):
        sim.step(st, np.zeros((2, 2)))
    with pytest.raises(InputError, match="backend"):
        make_sim(sim.arena, "bullet")


def test_model_file_errors_name_the_file(tmp_path):
    gm = open_map(4)
    missing = tmp_path / "nope.xml"
    with pytest.raises(ModelLoadError, match="nope.xml"):
        build_arena(gm, model_path=missing)
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><geom type='sphere'/></worldbody")
    with pytest.raises(ModelLoadError, match="broken.xml"):
        build_arena(gm, model_path=broken)
    norobot = tmp_path / "norobot.xml"
    norobot.write_text("<mujoco><worldbody><geom name='chassis' type='sphere' size='.1'/>"
                       "</worldbody></mujoco>")
    with pytest.raises(ModelLoadError, match="norobot.xml"):
        build_arena(gm, model_path=norobot)


def test_default_backend_on_this_machine():
    import jax

    gpu = any(d.platform == "gpu" for d in jax.devices())
    assert default_backend() == ("mjx" if gpu else "native")


# ------------------------------------------------------------------------------ closed loop
def test_closed_loop_go_to_goal_native():
    gm = open_map(10)
    scs = [Scenario(gm, (1.5, 1.5, 0.0), (8.5, 8.5)),
           Scenario(gm, (8.5, 1.5, math.pi), (1.5, 7.5))]
    sim = sim_for(scs)
    res = run_native(sim, scs, go_to_goal_controller(), max_steps=400, goal_tolerance=0.15)
    assert res.reached.all(), (res.reason, res.final_pose)
    assert not res.collided.any() and not res.failed.any()
    straight = np.array([math.hypot(7, 7), math.hypot(7, 6)])
    assert np.all(res.path_length >= straight - 0.2) and np.all(res.path_length < straight + 1.5)
    assert np.all(res.time_to_goal > straight / 0.5)             # v_max 0.5 m/s
    assert res.poses.shape == (res.steps, 2, 3)


def test_closed_loop_dwa_native_simple_map():
    dwa = pytest.importorskip("ghho_jax.dwa")
    from ghho_jax.sim.closed_loop import DWAController

    occ = np.zeros((16, 24), bool)
    occ[6:10, 11:13] = True                   # a 1 m x 2 m block between start and goal
    gm = GridMap(occ, 0.25)
    sc = Scenario(gm, (0.75, 2.0, 0.0), (5.25, 2.0))
    from ghho_jax.nav.navigate import controller_config

    cfg = controller_config("ghho-dwa", "qbot2e")
    ctl = DWAController(cfg, [sc])
    res = run_native(sim_for(sc), [sc], ctl, ctl.init(), max_steps=300,
                     goal_tolerance=cfg.dwa.goal_tolerance)
    assert res.reached[0], (res.reason, res.final_pose)
    assert not res.collided[0]
    assert res.path_length[0] > 4.5 + 0.1      # it had to go around the block


# ------------------------------------------------------------------------------ MJX
@pytest.mark.slow
def test_mjx_matches_native_on_a_short_episode():
    """MJX (float32) vs the C engine (float64) on the same 1.5 s episode with a moving obstacle:
    poses within 1 cm / 0.01 rad, same collision flags. Compiling MJX on CPU takes ~40 s."""
    pytest.importorskip("mujoco.mjx")
    import jax

    from ghho_jax.sim.mjx_backend import MjxSim

    occ = np.zeros((8, 8), bool)
    occ[3:5, 5] = True
    gm = GridMap(occ, 1.0)
    mover = Obstacle((3.0, 1.5), (3.0, 6.5), 0.5)
    scs = [Scenario(gm, (1.5, 4.0, 0.0), (6.5, 4.0), (mover,)),
           Scenario(gm, (4.3, 4.0, 0.0), (6.5, 4.0), (mover,))]   # env 1 drives into the box
    arena = arena_for(scs)
    nat = NativeSim(arena, nthread=0)
    mj = MjxSim(arena)
    a = nat.reset(scs)
    b = mj.reset(scs)
    acts = [np.array([[0.4, 0.3 * math.sin(0.5 * k)], [0.5, 0.0]]) for k in range(15)]
    coll_a = np.zeros(2, bool)
    coll_b = np.zeros(2, bool)
    for act in acts:
        a = nat.step(a, act)
        b = mj.step(b, act)
        coll_a |= a.collided
        coll_b |= np.asarray(b.collided)
    jax.block_until_ready(b.pose)
    pa, pb = a.pose, np.asarray(b.pose, dtype=float)
    assert np.all(np.hypot(*(pa[:, :2] - pb[:, :2]).T) < 0.01), (pa, pb)
    assert np.all(np.abs(np.angle(np.exp(1j * (pa[:, 2] - pb[:, 2])))) < 0.01)
    assert np.allclose(a.vel, np.asarray(b.vel), atol=0.02)
    assert np.array_equal(coll_a, coll_b) and coll_a[1] and not coll_a[0]
    assert np.allclose(a.obstacle_xy, np.asarray(b.obstacle_xy), atol=1e-5)
    assert not np.asarray(b.failed).any()


@pytest.mark.slow
def test_mjx_closed_loop_go_to_goal():
    """run_mjx: the whole episode is one lax.scan; the P controller reaches the goal in MJX."""
    pytest.importorskip("mujoco.mjx")
    from ghho_jax.sim.closed_loop import run_mjx
    from ghho_jax.sim.mjx_backend import MjxSim

    gm = open_map(6)
    scs = [Scenario(gm, (1.0, 1.0, 0.0), (3.0, 2.0)), Scenario(gm, (4.5, 4.5, 0.0), (4.5, 2.5))]
    sim = MjxSim(arena_for(scs))
    res = run_mjx(sim, scs, go_to_goal_controller(), max_steps=60, goal_tolerance=0.15)
    assert res.reached.all(), (res.reason, res.final_pose)
    assert not res.collided.any() and not res.failed.any()
    assert res.poses.shape == (60, 2, 3)
    d = np.linalg.norm(res.final_pose[:, :2] - np.array([[3.0, 2.0], [4.5, 2.5]]), axis=-1)
    assert np.all(d < 0.15)
    assert np.all(res.path_length > [math.hypot(2, 1) - 0.2, 2.0 - 0.2])


@pytest.mark.slow
def test_closed_loop_dwa_paper50_reaches_goal_in_physics():
    """GHHO-DWA-style run in physics through the closed loop: the route = the exact any-angle path
    with 0.4 m clearance (the reference planner standing in for GHHO), the navigation controller
    (ghho-dwa-replan's path tracking, no replanning) at 10 Hz on the physics pose/velocity, the
    QBot 2e in MuJoCo."""
    dwa = pytest.importorskip("ghho_jax.dwa")
    from ghho_jax.maps import builtin_scenario
    from ghho_jax.metrics import key_points
    from ghho_jax.reference import anyangle
    from ghho_jax.sim.closed_loop import DWAController

    bs = builtin_scenario("paper-50")
    gm = bs.grid_map
    path, length = anyangle(gm.occupancy, bs.start, bs.goal, radius=0.4 / gm.resolution)
    from ghho_jax.nav.navigate import controller_config

    route = gm.to_world(key_points(path))
    sc = Scenario.from_cells(gm, bs.start, bs.goal, theta=math.pi / 4)
    cfg = controller_config("ghho-dwa-replan", "qbot2e", {"replan": False})
    ctl = DWAController(cfg, [sc], [route])
    res = run_native(sim_for(sc), [sc], ctl, ctl.init(), max_steps=2500,
                     goal_tolerance=cfg.dwa.goal_tolerance)
    assert res.reached[0], (res.reason, res.final_pose, res.path_length)
    assert not res.collided[0] and not res.failed[0]
    assert res.path_length[0] >= length * gm.resolution - 1.0
