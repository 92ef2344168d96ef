"""The fusion (Sec. 3.2) with MuJoCo physics instead of the kinematic model: ``navigate(...,
backend="native" | "mjx")`` lands here (:func:`navigate_physics`).

What is simulated
-----------------
* **Physics world** (:mod:`ghho_jax.sim`): the QBot 2e model driving in an arena built from the
  scenario's *known* map (merged boxes + border walls), plus one obstacle slot per unknown box
  (a static 1 m high box covering the box's cells) and per moving disc (a vertical capsule of
  the disc's radius, moving back and forth on its segment with the scenario's speed and phase:
  the same motion law as the DWA's world, :func:`ghho_jax.dwa.world.moving_state`).
* **Planner**: the DWA (``dwa``: traditional, aimed at the goal; ``ghho-dwa``: improved, GHHO key
  points as subgoals) plans at the control rate ``config.dt`` (0.1 s = 10 Hz, 20 physics steps of
  5 ms) from the pose and velocity *read from the physics* (body-frame forward speed and yaw
  rate). It knows the known map only and senses unknown boxes and moving discs exactly as in
  the kinematic episode (:func:`ghho_jax.dwa.world.sense`, ``config.sense_moving``); its world
  is :func:`ghho_jax.fusion.world_for`, identical to the kinematic one. The command (v, w) is
  turned into wheel speeds (differential drive) and held for the period; the wheel servos'
  command range clips it (the QBot 2e cannot give 0.7 m/s *and* 180 deg/s at once).
* **Episode bookkeeping** mirrors :func:`ghho_jax.dwa.episode.episode`: subgoal switch within
  ``subgoal_radius``, reached within ``goal_tolerance`` of the goal (after the last subgoal),
  stuck when the distance to the current target has not dropped by ``stuck_progress`` for
  ``stuck_time`` (ends the episode when ``stop_when_stuck``).
* **Collision** = the chassis proxy (a sphere of the robot's radius) penetrates an obstacle geom
  in the physics on any physics step of the period (MuJoCo contact, ``dist < 0``); it ends the
  episode. Unlike the kinematic rows there is no "at fault" test: any contact counts.
* **Clearance** (traces and ``min_clearance``): centre distance of the *physics* pose to the true
  obstacles (known map, every unknown box, moving discs at that time), as in the kinematic rows.
* **Failure**: a NaN/Inf (or diverged) physics state ends that episode only, with reached False
  and reason ``"physics NaN: ..."``; the other episodes of the batch go on.

Robot model per profile
-----------------------
``qbot2e``: the model file as is (radius 0.176 m, wheel command +-20 rad/s = 0.7 m/s).
``paper`` (Table 9 AGV: radius 0.3 m, v_max 1.5 m/s, no physical robot given): a *stand-in*, the
QBot 2e dynamics with the chassis proxy resized to ``config.radius`` and the wheel command range
widened to ``(v_max + w_max * track / 2) / wheel_radius``; results say so (``compile_note``).

Planners ``hho`` and ``ghho`` (the global path followed exactly, without a controller) have no
physics counterpart here: :class:`~ghho_jax.errors.InputError`. ``ghho-dwa-replan`` neither.
"""
from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any, Sequence

import numpy as np

from ghho_jax.errors import InputError, check_number
from ghho_jax.scenarios import Scenario

PHYSICS_PLANNERS = ("dwa", "ghho-dwa")
PHYSICS_BACKENDS = ("native", "mjx")
#: height of the physics obstacles made from unknown boxes and moving discs (m; paper Sec. 4.4)
OBSTACLE_HEIGHT = 1.0


def check_physics_planner(planner: str) -> str:
    from ghho_jax.fusion import check_planner

    check_planner(planner)
    if planner not in PHYSICS_PLANNERS:
        raise InputError("planner", planner,
                         f"has no physics version (it follows the global path without a "
                         f"controller); physics backends run {list(PHYSICS_PLANNERS)}, or use "
                         "backend 'kinematic'")
    return planner


def check_physics_backend(backend: str | None) -> str:
    if backend is None:
        from ghho_jax.sim import default_backend

        return default_backend()
    if backend not in PHYSICS_BACKENDS:
        raise InputError("backend", backend, f"physics backends are {list(PHYSICS_BACKENDS)}")
    return backend


# --------------------------------------------------------------------------- scenario -> physics
def physics_obstacles(scenario: Scenario) -> list:
    """The scenario's unknown boxes (static box slots) and moving discs (capsule slots with
    speed and phase) as :class:`ghho_jax.sim.Obstacle` in world metres."""
    from ghho_jax.sim import Obstacle

    gm = scenario.grid_map
    out = []
    for x0, y0, x1, y1 in np.asarray(scenario.unknown_boxes, float).reshape(-1, 4):
        lo = gm.to_world(np.array([x0, y0]))
        hi = gm.to_world(np.array([x1, y1]))
        c = 0.5 * (lo + hi)
        out.append(Obstacle(start=(float(c[0]), float(c[1])),
                            half_size=(float(0.5 * (hi[0] - lo[0])), float(0.5 * (hi[1] - lo[1]))),
                            height=OBSTACLE_HEIGHT))
    for sx, sy, ex, ey, speed, radius, phase in np.asarray(scenario.moving, float).reshape(-1, 7):
        a = gm.to_world(np.array([sx, sy]))
        b = gm.to_world(np.array([ex, ey]))
        out.append(Obstacle(start=(float(a[0]), float(a[1])), end=(float(b[0]), float(b[1])),
                            speed=float(speed), radius=float(radius), phase=float(phase),
                            height=OBSTACLE_HEIGHT))
    return out


def robot_model_args(config: Any) -> tuple[dict[str, Any], str]:
    """Arena keyword arguments for the profile's robot and a note saying which robot it is."""
    from ghho_jax.sim import ROBOT_RADIUS, WHEEL_RADIUS, WHEEL_TRACK

    if abs(config.radius - ROBOT_RADIUS) < 1e-6 and config.v_max <= 20.0 * WHEEL_RADIUS + 1e-6:
        return {}, "QBot 2e model (models/qbot2e.xml) as is"
    limit = (config.v_max + config.w_max * 0.5 * WHEEL_TRACK) / WHEEL_RADIUS
    limit = max(limit, 20.0)
    return ({"robot_radius": float(config.radius), "wheel_speed_limit": float(limit)},
            f"stand-in robot: QBot 2e dynamics with chassis radius {config.radius:g} m and wheel "
            f"command range +-{limit:.1f} rad/s (profile v_max {config.v_max:g} m/s)")


def _check_start(scenario: Scenario, config: Any, world: Any) -> np.ndarray:
    """InputError unless the start cell is free (known map and unknown boxes) with room for the
    robot; returns the start centre (m)."""
    import jax
    import jax.numpy as jnp

    from ghho_jax.dwa.world import true_clearance

    gm = scenario.grid_map
    truth = scenario.true_occupancy()
    if not np.any(~truth):
        raise InputError("scenario.grid_map", gm.name or gm.shape, "map has no free cell for a start")
    sx, sy = (int(v) for v in scenario.start)
    if not (0 <= sx < gm.width and 0 <= sy < gm.height) or truth[sy, sx]:
        raise InputError("scenario.start", scenario.start, "is outside the map or on a blocked cell "
                         "(known map or unknown box)")
    xy = gm.to_world(np.asarray(scenario.start, float) + 0.5)
    clear = float(jax.jit(true_clearance)(world, jnp.asarray(xy, jnp.float32), jnp.float32(0.0)))
    if clear < config.radius:
        raise InputError("scenario.start", scenario.start,
                         f"robot (radius {config.radius} m) overlaps an obstacle at t = 0 "
                         f"(clearance {clear:.3f} m)")
    return xy


#: Target rule of the physics controller (read by :mod:`ghho_jax.replay`): the same
#: :func:`ghho_jax.dwa.episode.advance_subgoal` as the kinematic episodes.
SUBGOAL_RULE = "episode"


# --------------------------------------------------------------------------- controller (jitted)
@functools.lru_cache(maxsize=16)
def _control_fn(config: Any):
    """jit(vmap): sense, subgoal switch, DWA command; world shared (in_axes None)."""
    import jax
    import jax.numpy as jnp

    from ghho_jax.dwa.episode import _target, advance_subgoal, aim_target, orbit_guard
    from ghho_jax.dwa.planner import dwa_step
    from ghho_jax.dwa.world import sense

    cfg = config

    def one(world, pose, vel, t, goal, subs, n_sub, k, sensed, best_d, t_best, turn, trap_off):
        pose = pose.astype(jnp.float32)
        t = t.astype(jnp.float32)
        sensed = sense(world, pose, sensed, cfg.sensor_range, cfg.sensor_fov)
        # the kinematic episode's own switch rule (radius, or "visible" with the navigation fixes)
        k_new = advance_subgoal(cfg, world, pose, sensed, subs, n_sub, goal, k)
        switch = k_new != k
        k = k_new
        tgt = _target(subs, n_sub, goal, k)
        d = jnp.sqrt(jnp.sum((tgt - pose[:2]) ** 2))
        best_d = jnp.where(switch, d, best_d)
        t_best = jnp.where(switch, t, t_best)
        robot = jnp.concatenate([pose, vel.astype(jnp.float32)])
        aim = aim_target(cfg, world, pose, sensed, subs, n_sub, goal, k)
        turn, trap_off = orbit_guard(cfg, turn, trap_off, robot[4])
        v, w, _ = dwa_step(cfg, world, robot, aim, t, sensed, ~trap_off)
        return jnp.stack([v, w]), k, sensed, best_d, t_best, tgt, turn, trap_off

    return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0, None, 0, 0, 0, 0, 0, 0, 0, 0)))


@functools.lru_cache(maxsize=16)
def _after_fn(config: Any):
    """jit(vmap): clearance of the new physics pose, reached, stuck (after a control period)."""
    import jax
    import jax.numpy as jnp

    from ghho_jax.dwa.world import true_clearance

    cfg = config

    def one(world, pose, t, tgt, k, n_sub, best_d, t_best):
        xy = pose[:2].astype(jnp.float32)
        t = t.astype(jnp.float32)
        clear = true_clearance(world, xy, t)
        d = jnp.sqrt(jnp.sum((tgt - xy) ** 2))
        reached = (k >= n_sub) & (d <= cfg.goal_tolerance)
        better = d < best_d - cfg.stuck_progress
        best_d = jnp.where(better, d, best_d)
        t_best = jnp.where(better, t, t_best)
        stuck = (t - t_best) > cfg.stuck_time
        return clear, reached, stuck, best_d, t_best

    return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0, 0, 0, 0, 0)))


def _initial_sensed(config: Any, world: Any, starts: np.ndarray) -> np.ndarray:
    import jax
    import jax.numpy as jnp

    from ghho_jax.dwa.world import sense

    fn = jax.vmap(lambda p: sense(world, p, jnp.zeros_like(world.box_valid), config.sensor_range,
                                  config.sensor_fov))
    return np.asarray(fn(jnp.asarray(starts[:, :3], jnp.float32)))


def _failure_reason(sim_reason: str) -> str:
    if sim_reason == "non-finite action":
        return "controller NaN: the DWA returned a non-finite command (physics not stepped)"
    return f"physics NaN: {sim_reason or 'non-finite state'}"


# --------------------------------------------------------------------------- the episode loop
def run_physics_episodes(scenario: Scenario, config: Any, world: Any, starts: np.ndarray,
                         goal_m: np.ndarray, subgoals: np.ndarray, n_sub: np.ndarray,
                         max_steps: int, *, backend: str = "native", active: np.ndarray | None = None,
                         nthread: int | None = None) -> tuple[dict[str, np.ndarray], list, str]:
    """Closed loop DWA <-> physics for a batch of episodes on one scenario.

    Returns ``(out, reasons, note)``: ``out`` holds (B, T) traces (t, x, y, theta, v, w measured
    in the physics, v_cmd, w_cmd, clearance, valid) and (B,) reached, collision, stuck, failed,
    steps; ``reasons`` a failure reason or None per episode; ``note`` the robot model used."""
    import jax.numpy as jnp

    from ghho_jax.sim import Scenario as SimScenario
    from ghho_jax.sim import arena_for, make_sim

    b = len(starts)
    active = np.ones(b, bool) if active is None else np.asarray(active, bool)
    obstacles = physics_obstacles(scenario)
    gm = scenario.grid_map
    sim_scs = [SimScenario(gm, (float(s[0]), float(s[1]), float(s[2])),
                           (float(goal_m[0]), float(goal_m[1])), tuple(obstacles), scenario.name)
               for s in starts]
    kw, note = robot_model_args(config)
    arena = arena_for(sim_scs, control_dt=float(config.dt), **kw)
    sim = make_sim(arena, backend, **({"nthread": nthread} if backend == "native" and nthread
                                      is not None else {}))
    try:
        state = sim.reset(sim_scs)
        control = _control_fn(config)
        after = _after_fn(config)
        subs = jnp.asarray(subgoals, jnp.float32)
        nsub = jnp.asarray(n_sub, jnp.int32)
        goal = jnp.asarray(goal_m, jnp.float32)
        k = jnp.zeros(b, jnp.int32)
        sensed = jnp.asarray(_initial_sensed(config, world, starts))
        tgt0 = np.where((n_sub > 0)[:, None], subgoals[:, 0], goal_m[None])
        best_d = jnp.asarray(np.hypot(*(tgt0 - starts[:, :2]).T), jnp.float32)
        t_best = jnp.zeros(b, jnp.float32)
        turn = jnp.zeros(b, jnp.float32)
        trap_off = jnp.zeros(b, bool)

        keys = ("t", "x", "y", "theta", "v", "w", "v_cmd", "w_cmd", "clearance", "valid")
        tr = {key: np.zeros((b, max_steps), bool if key == "valid" else np.float32) for key in keys}
        done = ~active
        reached = np.zeros(b, bool)
        collision = np.zeros(b, bool)
        stuck = np.zeros(b, bool)
        failed = np.zeros(b, bool)
        reasons: list[str | None] = [None] * b
        steps_run = 0
        for n in range(max_steps):
            if done.all():
                break
            pose = np.asarray(state.pose, np.float32)
            vel = np.asarray(state.vel, np.float32)
            t = np.asarray(state.t, np.float32)
            act, k, sensed, best_d, t_best, tgt, turn, trap_off = control(
                world, pose, vel, t, goal, subs, nsub, k, sensed, best_d, t_best, turn, trap_off)
            act = np.where(done[:, None], 0.0, np.asarray(act, np.float64))
            state = sim.step(state, act)
            steps_run = n + 1
            pose1 = np.asarray(state.pose, np.float32)
            t1 = np.asarray(state.t, np.float32)
            clear, r_now, s_now, best_d, t_best = after(world, pose1, t1, tgt, k, nsub, best_d,
                                                        t_best)
            clear, r_now, s_now = np.asarray(clear), np.asarray(r_now), np.asarray(s_now)
            f_now = np.asarray(state.failed) & ~done
            c_now = np.asarray(state.collided) & ~done & ~f_now
            live = ~done
            vel1 = np.asarray(state.vel, np.float32)
            for key, val in (("t", t1), ("x", pose1[:, 0]), ("y", pose1[:, 1]),
                             ("theta", pose1[:, 2]), ("v", vel1[:, 0]), ("w", vel1[:, 1]),
                             ("v_cmd", act[:, 0]), ("w_cmd", act[:, 1]), ("clearance", clear)):
                tr[key][:, n] = np.where(live, val, tr[key][:, n - 1] if n else val)
            tr["valid"][:, n] = live
            sim_reason = list(state.reason)
            for i in np.nonzero(f_now)[0]:
                reasons[i] = _failure_reason(sim_reason[i])
            failed |= f_now
            collision |= c_now
            reached |= live & ~f_now & ~c_now & r_now
            stuck |= live & ~f_now & s_now
            done = done | f_now | c_now | reached | (live & s_now & bool(config.stop_when_stuck))
        out = {key: val[:, :max(steps_run, 1)] for key, val in tr.items()}
        out.update(reached=reached, collision=collision, stuck=stuck, failed=failed,
                   steps=out["valid"].sum(axis=1))
        return out, reasons, note
    finally:
        close = getattr(sim, "close", None)
        if close is not None:
            close()


def navigate_physics(scenario: Scenario, planner: str, seeds: Sequence[int], *,
                     backend: str | None = None, config: Any = None, max_steps: int | None = None,
                     global_config: dict[str, Any] | None = None, global_algo: str | None = None,
                     dwa_overrides: dict[str, Any] | None = None,
                     nthread: int | None = None) -> Any:
    """:func:`ghho_jax.fusion.navigate` with the physics (see the module docstring); returns the
    same :class:`~ghho_jax.fusion.NavResult` (rows via :func:`ghho_jax.fusion._episode_rows`;
    traces t, x, y, theta, v, w, clearance, valid plus the commanded v_cmd, w_cmd; ``v``/``w``
    are the physics-measured velocities). ``backend`` None: :func:`ghho_jax.sim.default_backend`
    (``mjx`` when JAX sees a GPU, else ``native``). ``global_algo`` replaces GHHO (e.g.
    ``anyangle``, an explicitly labelled stand-in)."""
    from ghho_jax import fusion

    check_physics_planner(planner)
    backend = check_physics_backend(backend)
    if not isinstance(scenario, Scenario):
        raise InputError("scenario", type(scenario).__name__, "must be a ghho_jax.scenarios.Scenario")
    seeds = [int(check_number("seed", s, integer=True, nonnegative=True)) for s in seeds]
    if not seeds:
        raise InputError("runs", 0, "need at least one run")
    if config is None:
        config = fusion.dwa_config(scenario, planner, dwa_overrides)
    elif dwa_overrides:
        raise InputError("dwa_overrides", dwa_overrides, "give either config or dwa_overrides")
    if max_steps is None:
        max_steps = fusion.default_max_steps(scenario, config)
    max_steps = int(check_number("max_steps", max_steps, integer=True, minimum=1))
    t0 = time.perf_counter()
    world = fusion.world_for(scenario)
    _check_start(scenario, config, world)
    gm = scenario.grid_map
    goal_m = gm.to_world(np.asarray(scenario.goal, float) + 0.5).astype(np.float32)
    plans: list[Any] = [None] * len(seeds)
    reasons: list[str | None] = [None] * len(seeds)
    subgoal_list: list[np.ndarray | None] = [None] * len(seeds)
    if planner != "dwa":
        algo = global_algo or "ghho"
        plans = fusion.global_plans(scenario, algo, seeds, global_config)
        subgoal_list = fusion.subgoals_from_paths(gm, [p.path if p.success else None for p in plans], config)
        reasons = [None if p.success else f"global planner failed: {p.reason}" for p in plans]
    starts = np.stack([fusion._start_pose(scenario, s[0] if s is not None and len(s) else None)
                       for s in subgoal_list])
    subgoals, n_sub = fusion._pad_subgoals(subgoal_list)
    active = np.array([planner == "dwa" or s is not None for s in subgoal_list])
    out, fail_reasons, note = run_physics_episodes(
        scenario, config, world, starts, goal_m, subgoals, n_sub, max_steps, backend=backend,
        active=active, nthread=nthread)
    reasons = [f or r for f, r in zip(fail_reasons, reasons)]
    rows = _rows(scenario, config, planner, seeds, out, plans, reasons)
    for row, f in zip(rows, out["failed"]):
        row["physics_failed"] = bool(f)
    traces = {key: out[key] for key in ("t", "x", "y", "theta", "v", "w", "v_cmd", "w_cmd",
                                        "clearance", "valid")}
    if planner != "dwa" and global_algo and global_algo != "ghho":
        note += f"; global planner {global_algo!r} stands in for GHHO"
    note = f"{backend} physics: {note}"
    for row in rows:
        row["physics_model"] = note
    fields = {f.name for f in dataclasses.fields(fusion.NavResult)}
    extra = {"scenarios": [scenario] * len(seeds), "compile_note": f"{backend} physics ({note})"}
    return fusion.NavResult(scenario, planner, backend, rows,
                            [p.path if (p is not None and p.success) else None for p in plans],
                            subgoal_list, traces, wall_s=time.perf_counter() - t0,
                            **{k: v for k, v in extra.items() if k in fields})


def _rows(scenario, config, planner, seeds, out, plans, reasons):
    """:func:`ghho_jax.fusion._episode_rows` under either of its signatures (per-episode
    scenarios list, or one scenario plus the planner name)."""
    import inspect

    from ghho_jax import fusion

    params = list(inspect.signature(fusion._episode_rows).parameters)
    if params and params[0] == "scenarios":
        return fusion._episode_rows([scenario] * len(seeds), config, seeds, out, plans, reasons)
    return fusion._episode_rows(scenario, config, planner, seeds, out, plans, reasons)
