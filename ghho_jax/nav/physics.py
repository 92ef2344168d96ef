"""The controller driving the QBot 2e in MuJoCo: native (C engine, CPU) or MJX (JAX).

The same :func:`ghho_jax.dwa.controller.control` as the kinematic episodes decides at the
control rate (``dt`` = 0.1 s, 20 physics steps of 5 ms) from the pose and velocity *read from the
physics* (body-frame forward speed and yaw rate); the command (v, w) is turned into wheel speeds
(differential drive) and held for the period. The physics world is the scenario's known map
(merged boxes + border walls) with one obstacle slot per unknown box (a 1 m high box) and per
moving disc (a capsule moving on its segment with the scenario's speed and phase).

* **collision**: the chassis proxy (a sphere of the robot's radius) penetrates an obstacle geom on
  any physics step of the period (MuJoCo contact); it ends the episode. Any contact counts (no
  at-fault test, unlike the kinematic runner).
* **clearance** (traces, ``min_clear``): the centre distance of the physics pose to the true
  obstacles at that time, as in the kinematic runner.
* a replanning request is answered at once, before the next control period (the robot keeps
  its last command meanwhile: a braking one).
* a NaN/Inf physics state ends that episode only (``physics NaN``).

Robot per profile: ``qbot2e`` is the model file as is; ``paper`` (Table 9, no physical robot
given) is a stand-in: the QBot 2e dynamics with the chassis proxy resized to the profile's radius
and the wheel command range widened to reach ``v_max``; the result's note says which.
"""
from __future__ import annotations

import functools
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ghho_jax.dwa import controller as ctl
from ghho_jax.dwa.world import true_clearance
from ghho_jax.errors import InputError
from ghho_jax.nav import setup

OBSTACLE_HEIGHT = 1.0

#: Episodes per MJX batch on the CPU (:func:`run_physics`). One: MJX's vmapped step is not the
#: same function of a lane at every width and position (the same inputs in all 8 lanes of a
#: width-8 batch gave lanes 6 and 7 other last bits), and on the CPU one episode a call costs
#: no more per episode (3.6 ms a control period alone, 4.1 ms a lane at width 8, measured on
#: ``dynamic-4``'s arena).
MJX_CPU_WIDTH = 1


def physics_obstacles(scenario: Any) -> list:
    """The scenario's unknown boxes (static box slots) and moving discs (capsule slots)."""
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


def robot_model_args(dwa: Any) -> tuple[dict[str, Any], str]:
    """Arena keyword arguments for the profile's robot and a note saying which robot it is."""
    from ghho_jax.sim import ROBOT_RADIUS, WHEEL_RADIUS, WHEEL_TRACK

    if abs(dwa.radius - ROBOT_RADIUS) < 1e-6 and dwa.v_max <= 20.0 * WHEEL_RADIUS + 1e-6:
        return {}, "QBot 2e model (models/qbot2e.xml) as is"
    limit = max((dwa.v_max + dwa.w_max * 0.5 * WHEEL_TRACK) / WHEEL_RADIUS, 20.0)
    return ({"robot_radius": float(dwa.radius), "wheel_speed_limit": float(limit)},
            f"stand-in robot: QBot 2e dynamics with chassis radius {dwa.radius:g} m and wheel "
            f"command range +-{limit:.1f} rad/s (profile v_max {dwa.v_max:g} m/s)")


@functools.lru_cache(maxsize=16)
def _control_fn(cfg: ctl.ControllerConfig) -> Any:
    """jit(vmap) of the controller over the episodes of one scenario (world shared)."""
    def one(world, route, state, pose, vel, t):
        st, cmd, info = ctl.control(cfg, world, route, state, pose, vel, t)
        return st, cmd, info.target, info.mode

    return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0, 0, 0)))


@functools.lru_cache(maxsize=16)
def _init_fn(cfg: ctl.ControllerConfig) -> Any:
    return jax.jit(jax.vmap(lambda w, r, p, t: ctl.initial_state(cfg, w, r, p, t),
                            in_axes=(None, 0, 0, 0)))


@functools.lru_cache(maxsize=16)
def _clear_fn() -> Any:
    return jax.jit(jax.vmap(true_clearance, in_axes=(None, 0, 0)))


def _sim_scenarios(sc: Any, starts: np.ndarray) -> list:
    """The simulator's scenario of each episode of ``sc`` (its start pose, the goal's centre)."""
    from ghho_jax.sim import Scenario as SimScenario

    gm = sc.grid_map
    goal = setup.cell_centre(gm, sc.goal)
    obstacles = tuple(physics_obstacles(sc))
    return [SimScenario(gm, (float(s[0]), float(s[1]), float(s[2])), (float(goal[0]), float(goal[1])),
                        obstacles, sc.name) for s in starts]


def _group(cfg, sc, world, routes, starts, max_steps, sim, replanner, active, index):
    """Episodes of one scenario on ``sim`` (they share the arena's obstacle slots)."""
    b = len(starts)
    sims = _sim_scenarios(sc, starts)
    control = _control_fn(cfg)
    clear_fn = _clear_fn()
    keys = ("t", "x", "y", "theta", "v", "w", "v_cmd", "w_cmd", "clearance", "target_x", "target_y",
            "mode", "valid")
    tr = {k: np.zeros((b, max_steps), bool if k == "valid" else (np.int32 if k == "mode" else np.float32))
          for k in keys}
    routes = ctl.Route(*(np.array(a) for a in routes))
    state = sim.reset(sims)
    pose0 = np.asarray(state.pose, np.float32)
    cst = jax.tree_util.tree_map(np.array, _init_fn(cfg)(world, routes, pose0,
                                                         np.asarray(state.t, np.float32)))
    cst = ctl.CtrlState(*cst)
    done = ~np.asarray(active, bool)
    collision = np.zeros(b, bool)
    failed = np.zeros(b, bool)
    no_way = np.zeros(b, bool)
    reasons: list[str | None] = [None] * b
    length = np.zeros(b)
    min_clear = np.asarray(clear_fn(world, pose0[:, :2], np.asarray(state.t, np.float32)), float)
    steps = np.zeros(b, int)
    route_log: list[list[Any]] = [[] for _ in range(b)]
    n_run = 0
    for n in range(max_steps):
        live = ~done & ~np.asarray(cst.done)
        if not live.any():
            break
        pose = np.asarray(state.pose, np.float32)
        vel = np.asarray(state.vel, np.float32)
        t = np.asarray(state.t, np.float32)
        new, cmd, target, mode = control(world, routes, cst, pose, vel, t)
        new = ctl.CtrlState(*(np.array(a) for a in new))
        cmd = np.where(live[:, None], np.asarray(cmd, np.float64), 0.0)
        cst = ctl.CtrlState(*(np.where(live.reshape((-1,) + (1,) * (np.ndim(a) - 1)), a, o)
                              for a, o in zip(new, cst)))
        # the episode ended at this control call (goal, gave up): not stepped further
        live = live & ~np.asarray(cst.done)
        state = sim.step(state, cmd)
        n_run = n + 1
        pose1 = np.asarray(state.pose, np.float32)
        t1 = np.asarray(state.t, np.float32)
        vel1 = np.asarray(state.vel, np.float32)
        clear = np.asarray(clear_fn(world, pose1[:, :2], t1), float)
        f_now = np.asarray(state.failed) & live
        c_now = np.asarray(state.collided) & live & ~f_now
        for i in np.nonzero(f_now)[0]:
            reasons[i] = "physics NaN: " + (list(state.reason)[i] or "non-finite state")
        for key, val in (("t", t1), ("x", pose1[:, 0]), ("y", pose1[:, 1]), ("theta", pose1[:, 2]),
                         ("v", vel1[:, 0]), ("w", vel1[:, 1]), ("v_cmd", cmd[:, 0]),
                         ("w_cmd", cmd[:, 1]), ("clearance", clear), ("target_x", target[:, 0]),
                         ("target_y", target[:, 1]), ("mode", mode)):
            tr[key][:, n] = np.where(live, val, tr[key][:, n - 1] if n else val)
        tr["valid"][:, n] = live
        length += np.where(live, np.hypot(*(pose1[:, :2] - pose[:, :2]).T), 0.0)
        min_clear = np.where(live, np.minimum(min_clear, clear), min_clear)
        steps += live
        failed |= f_now
        collision |= c_now
        done = done | f_now | c_now
        # replanning requests, answered before the next period
        ask = np.nonzero(np.asarray(cst.replan) & ~done & ~np.asarray(cst.done))[0]
        for i in ask:
            robot = np.concatenate([pose1[i], vel1[i]])
            r = replanner(int(index[i]), robot, np.asarray(cst.sensed[i]), float(t1[i])) \
                if replanner is not None else "keep"
            one = ctl.CtrlState(*(a[i] for a in cst))
            if r is None:
                no_way[i] = True
                done[i] = True
                continue
            if isinstance(r, str):
                route_log[i].append((int(steps[i]), None))
                one = ctl.keep_route(one, t1[i])
            else:
                size = routes.pts.shape[1]
                if int(r.pts.shape[0]) > size:
                    routes = ctl.stack_routes([ctl.Route(*(a[k] for a in routes)) for k in range(b)],
                                              int(r.pts.shape[0]))
                    size = routes.pts.shape[1]
                r = ctl.make_route(np.asarray(r.pts[:int(r.n)]), size)
                for a, v in zip(routes, r):
                    a[i] = v
                route_log[i].append((int(steps[i]), r))
                one = ctl.new_route(cfg, one, r, pose1[i], t1[i])
            for a, v in zip(cst, one):
                a[i] = np.asarray(v)
    out = {k: v[:, :max(n_run, 1)] for k, v in tr.items()}
    c = cst
    res = {"reached": np.asarray(c.reached) & ~collision & ~failed, "collision": collision,
           "stuck": np.asarray(c.stuck), "no_way": no_way, "failed": failed,
           "steps": steps, "length": length, "min_clear": min_clear,
           "time_to_goal": np.asarray(c.t_goal, float),     # physics time starts at 0
           "replans": np.asarray(c.replans), "turn_avg": np.asarray(c.turn_avg),
           "speed_avg": np.asarray(c.speed_avg), "off_route": np.asarray(c.off_route),
           "route_log": route_log, "traces": out, "reasons": reasons}
    return res


def _chunks(idx: np.ndarray, width: int | None) -> list[tuple[np.ndarray, int]]:
    """``idx`` in consecutive chunks of ``width`` (None: one chunk), the last one padded by
    repeating its last index (:func:`ghho_jax.batch.pad_rows`): (chunk, number of real entries)."""
    from ghho_jax.batch import pad_rows

    if width is None:
        return [(idx, len(idx))]
    return [(pad_rows(idx[k:k + width], width), len(idx[k:k + width]))
            for k in range(0, len(idx), width)]


def _rows(res: dict[str, Any], m: int) -> dict[str, Any]:
    """The first ``m`` episodes of a :func:`_group` result (the chunk's padding dropped)."""
    return {k: ({kk: vv[:m] for kk, vv in v.items()} if k == "traces" else v[:m])
            for k, v in res.items()}


def run_physics(cfg: ctl.ControllerConfig, scenarios: Sequence[Any], world: Any, routes: ctl.Route,
                starts: np.ndarray, max_steps: int, *, backend: str = "native",
                replanner: Any = None, active: Any = None,
                device_batch: int | None = None) -> tuple[dict[str, Any], str]:
    """Physics episodes, one simulator per distinct scenario; the same result layout as
    :func:`ghho_jax.nav.runner.run_episodes` (plus ``failed`` and ``reasons``).

    On the CPU the episodes of a scenario run in chunks of a fixed width, so that an episode's
    result does not depend on the other episodes of its batch (a long episode turns different
    last float bits into another trajectory): native MuJoCo at the controller's width
    :func:`ghho_jax.planners.common.episode_device_batch` (8; the last chunk padded with
    inactive copies), MJX one episode at a time (:data:`MJX_CPU_WIDTH`), since MJX's vmapped
    step gives a lane other last bits at another batch width and, at some widths (8, 16, 24, 32),
    at another position in the batch. A given ``device_batch`` is used for both; on a GPU each
    scenario's episodes run as one batch."""
    from ghho_jax.planners.common import episode_device_batch
    from ghho_jax.sim import arena_for, make_sim

    if backend not in ("native", "mjx"):
        raise InputError("backend", backend, "physics backends are ['native', 'mjx']")
    b = len(scenarios)
    active = np.ones(b, bool) if active is None else np.asarray(active, bool)
    width = episode_device_batch(device_batch)
    if backend == "mjx" and device_batch is None and width is not None:
        width = MJX_CPU_WIDTH
    groups: dict[int, list[int]] = {}
    for i, sc in enumerate(scenarios):
        groups.setdefault(id(sc), []).append(i)
    parts = {}
    kw, note = robot_model_args(cfg.dwa)
    routes = ctl.Route(*(np.asarray(a) for a in routes))
    for idx in groups.values():
        idx = np.asarray(idx)
        sc = scenarios[idx[0]]
        w = setup.world_for(sc)
        arena = arena_for(_sim_scenarios(sc, starts[idx[:1]]), control_dt=float(cfg.dt), **kw)
        sim = make_sim(arena, backend)
        try:
            for chunk, m in _chunks(idx, width):
                on = active[chunk] & (np.arange(len(chunk)) < m)
                sub = ctl.Route(*(a[chunk] for a in routes))
                res = _group(cfg, sc, w, sub, starts[chunk], max_steps, sim, replanner, on, chunk)
                parts[tuple(chunk[:m])] = _rows(res, m)
        finally:
            close = getattr(sim, "close", None)
            if close is not None:
                close()
    t_len = max(r["traces"]["x"].shape[1] for r in parts.values())
    out: dict[str, Any] = {}
    for key in ("reached", "collision", "stuck", "no_way", "failed", "steps", "length", "min_clear",
                "time_to_goal", "replans", "turn_avg", "speed_avg", "off_route"):
        first = next(iter(parts.values()))[key]
        arr = np.zeros(b, np.asarray(first).dtype)
        for idx, r in parts.items():
            arr[list(idx)] = r[key]
        out[key] = arr
    out["route_log"] = [None] * b
    out["reasons"] = [None] * b
    tr: dict[str, np.ndarray] = {}
    for idx, r in parts.items():
        for k, v in r["traces"].items():
            if k not in tr:
                tr[k] = np.zeros((b, t_len), v.dtype)
            tr[k][list(idx), :v.shape[1]] = v
            if v.shape[1] < t_len:
                tr[k][list(idx), v.shape[1]:] = v[:, -1:] if k != "valid" else False
        for j, i in enumerate(idx):
            out["route_log"][i] = r["route_log"][j]
            out["reasons"][i] = r["reasons"][j]
    out["traces"] = tr
    out["step_limit"] = ~out["reached"] & ~out["collision"] & ~out["stuck"] & ~out["no_way"] & active
    return out, f"{backend} physics: {note}"
