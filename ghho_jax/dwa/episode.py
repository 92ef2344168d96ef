"""Whole DWA episodes as one ``lax.scan``, batched with ``jax.vmap``, plus host-side metrics.

An episode follows a padded list of subgoals in order, then the goal: ``subgoals[:n_subgoals]``
(``(S, 2)`` m, rows past ``n_subgoals`` are ignored) and finally ``goal``. The robot switches to the
next target when it is within ``config.subgoal_radius`` of the current one (the goal itself is
never skipped); it has **reached** the goal within ``config.goal_tolerance``.

Each step: sense the unknown boxes (the ``sensed`` mask only grows), possibly switch subgoal,
call :func:`ghho_jax.dwa.planner.dwa_step`, move by Eqs. (14)-(16) for ``dt``, then check:

* **contact**: the true clearance (known map, *every* unknown box, moving obstacles at their true
  position) of the new pose is below the robot radius;
* **collision** (at fault, ends the episode): contact *and* the robot's own move made it worse,
  i.e. the clearance of the new pose is smaller than that of the old pose, both measured with the
  obstacles at the new time. A moving obstacle running into a robot that stands still or backs
  away is a contact, not a collision;
* **stuck**: the distance to the current target has not dropped by ``config.stuck_progress`` for
  ``config.stuck_time`` seconds (reset at each subgoal switch); ends the episode when
  ``config.stop_when_stuck``.

An episode may start later in the scenario's time (``t0``, s: the moving obstacles are where they
are at ``t0``; traces carry scenario time, ``time_to_goal`` is counted from ``t0``) and with some
unknown boxes already known (``sensed``), so that it can be resumed.

Traces are per step (``max_steps`` long) with a ``valid`` mask (False after the episode ended).
Per-episode results are computed in JAX (:class:`EpisodeResult`); the number of turns needs the
host-side :func:`ghho_jax.metrics.count_turns` and is added by :func:`episode_metrics`.
"""
from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ghho_jax import metrics
from ghho_jax.dwa.config import DWAConfig
from ghho_jax.dwa.planner import dwa_step, line_of_sight
from ghho_jax.dwa.world import (World, join_world, sense, split_world, stack_worlds,  # noqa: F401
                                static_clearance_xy, true_clearance, world_axes, world_layout)
from ghho_jax.errors import InputError, check_number


class EpisodeState(NamedTuple):
    robot: Any       # (5,) x, y, theta, v, w
    t: Any
    k: Any           # index of the current target (n_subgoals = the goal)
    sensed: Any      # (U,)
    done: Any
    reached: Any
    collision: Any
    contact: Any
    stuck: Any
    best_d: Any
    t_best: Any
    steps: Any
    length: Any
    min_clear: Any
    max_w: Any
    max_dw: Any
    sum_dth: Any
    t_goal: Any
    turn_acc: Any    # recent turning (rad), leaky over orbit_guard_tau (the orbit_guard option)
    trap_off: Any    # dynamic weighting suspended by the orbit guard


class Traces(NamedTuple):
    x: Any
    y: Any
    theta: Any
    v: Any
    w: Any
    t: Any
    valid: Any
    clearance: Any          # true clearance of the pose after the step (m, centre distance)
    dynamic_weighting: Any
    attraction: Any
    target: Any             # index of the target followed


class EpisodeResult(NamedTuple):
    reached: Any
    collision: Any
    contact: Any
    stuck: Any
    time_to_goal: Any       # s (NaN when not reached)
    path_length: Any        # m
    sum_abs_dtheta: Any     # rad, sum |w| dt
    max_abs_w: Any          # rad/s
    max_abs_dw: Any         # rad/s per step
    min_clearance: Any      # m, centre to the nearest obstacle (collision iff < radius)
    steps: Any


def _target(subgoals: Any, n_sub: Any, goal: Any, k: Any) -> Any:
    s = subgoals.shape[0]
    return jnp.where(jnp.asarray(k < n_sub)[..., None], subgoals[jnp.clip(k, 0, max(s - 1, 0))], goal)


def _visible(cfg: DWAConfig, world: World, pose: Any, sensed: Any, subgoals: Any, n_sub: Any,
             goal: Any, js: Any) -> Any:
    """(J,) bool: targets ``js`` (index ``n_sub`` and beyond is the goal) in clear line of sight
    from ``pose`` -- the exact known-map segment test plus a clearance of at least ``radius +
    subgoal_los_margin`` to the known map and the sensed boxes
    (:func:`ghho_jax.dwa.planner.line_of_sight`)."""
    los_cfg = cfg.replace(radius=cfg.radius + cfg.subgoal_los_margin) \
        if cfg.subgoal_los_margin > 0 else cfg
    is_sub = (js < n_sub)[:, None]
    pts = _target(subgoals, n_sub, goal, js)

    def dist(px, py):
        return static_clearance_xy(world, px, py, sensed)

    # key points of any-angle paths lie ON obstacle corners (clearance 0): the segment is
    # tested up to 2 radii short of the key point (the robot passes near it, never on it);
    # the goal itself is tested in full
    xy = pose[:2]
    seg = pts - xy[None, :]
    ln = jnp.sqrt(jnp.sum(seg * seg, axis=1, keepdims=True))
    short = jnp.where(is_sub, jnp.maximum(ln - 2.0 * cfg.radius, 0.0) / jnp.maximum(ln, 1e-6), 1.0)
    ends = xy[None, :] + seg * short
    return jax.vmap(lambda p: line_of_sight(los_cfg, world, xy, p, dist))(ends)


def aim_target(cfg: DWAConfig, world: World, pose: Any, sensed: Any, subgoals: Any, n_sub: Any,
               goal: Any, k: Any) -> Any:
    """(2,) the point DWA heads for this step: target ``k`` (:func:`advance_subgoal`).

    ``subgoal_regress`` = R > 0 (option, config docstring): when target ``k`` is out of line of
    sight (:func:`_visible`; typically a box sensed after the "visible" switch had jumped ahead
    hides it) and farther than ``subgoal_pass_radius``, the robot heads for the latest of the R
    earlier subgoals that is in sight and not yet passed (the robot is short of the line through
    it perpendicular to the next leg): the route round the box that the jump had skipped. The
    index ``k`` itself (switching, progress, the stall rule) is unchanged.

    ``subgoal_detour`` = N > 0 (option): when target ``k`` is out of line of sight, the robot
    heads for :func:`detour_target`'s waypoint round what hides it."""
    tgt = _target(subgoals, n_sub, goal, k)
    if cfg.subgoal_detour > 0:
        hidden = ~_visible(cfg, world, pose, sensed, subgoals, n_sub, goal, k[None])[0]
        return jnp.where(hidden, detour_target(cfg, world, pose, sensed, tgt), tgt)
    if cfg.subgoal_regress <= 0:
        return tgt
    js = k - jnp.arange(cfg.subgoal_regress + 1, dtype=jnp.int32)
    pts = _target(subgoals, n_sub, goal, js)
    nxt = _target(subgoals, n_sub, goal, js + 1)
    ahead = jnp.sum((pose[:2][None, :] - pts) * (nxt - pts), axis=1) <= 0
    vis = _visible(cfg, world, pose, sensed, subgoals, n_sub, goal, js)
    d = jnp.sqrt(jnp.sum((tgt - pose[:2]) ** 2))
    back = (vis & ahead & (js >= 0))[1:]
    hidden = ~vis[0] & (d > cfg.subgoal_pass_radius) & jnp.any(back)
    return jnp.where(hidden, pts[1 + jnp.argmax(back)], tgt)


def detour_target(cfg: DWAConfig, world: World, pose: Any, sensed: Any, target: Any) -> Any:
    """(2,) a waypoint round what hides ``target``: ``subgoal_detour`` option (config docstring).

    A local wavefront on an N x N grid (N = ``subgoal_detour``, cells of ``detour_cell`` m)
    centred on the robot: a cell is free when its centre has at least ``radius + detour_margin``
    clearance to the known map and the sensed boxes. Sources are the free border cells and the
    cell holding the target, each valued at its straight-line distance to the target; 2N
    relaxation sweeps over the 8 neighbours give every free cell its cost-to-target (path
    inside the window + straight line beyond it). The waypoint is the cell of least cost within
    ``detour_lookahead`` of the robot (the target itself when no such cell is reachable)."""
    n = int(cfg.subgoal_detour)
    h = float(cfg.detour_cell)
    offs = ((np.arange(n) - (n - 1) / 2.0) * h).astype(np.float32)
    gx = pose[0] + jnp.broadcast_to(offs[None, :], (n, n))
    gy = pose[1] + jnp.broadcast_to(offs[:, None], (n, n))
    free = static_clearance_xy(world, gx, gy, sensed) >= cfg.radius + cfg.detour_margin
    to_target = jnp.sqrt((gx - target[0]) ** 2 + (gy - target[1]) ** 2)
    edge = np.zeros((n, n), bool)
    edge[[0, -1], :] = edge[:, [0, -1]] = True
    inf = jnp.float32(1e9)
    cost = jnp.where(free & (edge | (to_target <= h)), to_target, inf)
    steps = [(dy, dx, h * math.hypot(dy, dx)) for dy in (-1, 0, 1) for dx in (-1, 0, 1)
             if dy or dx]

    def sweep(c, _):
        p = jnp.pad(c, 1, constant_values=inf)
        best = c
        for dy, dx, w in steps:
            best = jnp.minimum(best, p[1 + dy:1 + dy + n, 1 + dx:1 + dx + n] + w)
        return jnp.where(free, best, inf), None

    cost, _ = lax.scan(sweep, cost, None, length=2 * n)
    near = np.hypot(offs[None, :], offs[:, None]) <= cfg.detour_lookahead
    pick = jnp.where(near, cost, inf).ravel()
    i = jnp.argmin(pick)
    ok = pick[i] < inf / 2
    return jnp.where(ok, jnp.stack([gx.ravel()[i], gy.ravel()[i]]), target)


def advance_subgoal(cfg: DWAConfig, world: World, pose: Any, sensed: Any, subgoals: Any,
                    n_sub: Any, goal: Any, k: Any) -> Any:
    """The target index after this step's switch (index ``n_sub`` is the goal).

    ``subgoal_switch = "radius"`` (the paper): ``k + 1`` when the robot is within
    ``subgoal_radius`` of target ``k``. ``"visible"`` (navigation fix, config docstring): also the
    farthest of the next ``subgoal_lookahead`` targets (the goal included) in clear line of sight
    -- the exact known-map segment test plus a clearance of at least ``radius +
    subgoal_los_margin`` along the segment to the known map and the sensed boxes
    (:func:`ghho_jax.dwa.planner.line_of_sight`). The index never decreases."""
    d = jnp.sqrt(jnp.sum((_target(subgoals, n_sub, goal, k) - pose[:2]) ** 2))
    k_new = k + ((k < n_sub) & (d < cfg.subgoal_radius)).astype(jnp.int32)
    if cfg.subgoal_switch == "visible":
        js = k + 1 + jnp.arange(cfg.subgoal_lookahead, dtype=jnp.int32)
        vis = _visible(cfg, world, pose, sensed, subgoals, n_sub, goal, js)
        far = jnp.max(jnp.where(vis & (js <= n_sub), js, -1))
        # passed: within subgoal_pass_radius and beyond the line through the key point that is
        # perpendicular to the next leg of the path
        cur = _target(subgoals, n_sub, goal, k)
        nxt = _target(subgoals, n_sub, goal, k + 1)
        passed = (k < n_sub) & (d < cfg.subgoal_pass_radius) & (
            jnp.dot(pose[:2] - cur, nxt - cur) > 0)
        k_new = jnp.maximum(jnp.maximum(k_new, far), k + passed.astype(jnp.int32))
    if cfg.subgoal_skip_blocked:
        # a subgoal the robot cannot stand on (clearance to the known map and the sensed boxes
        # below its radius: a sensed box covers it) is dropped; the goal never is
        tgt = _target(subgoals, n_sub, goal, k_new)
        blocked = static_clearance_xy(world, tgt[0], tgt[1], sensed) < cfg.radius
        k_new = k_new + ((k_new < n_sub) & blocked).astype(jnp.int32)
    return k_new


def orbit_guard(cfg: DWAConfig, turn_acc: Any, trap_off: Any, w: Any) -> tuple[Any, Any]:
    """The ``orbit_guard`` navigation fix (config docstring), updated before each control
    decision with the robot's current angular velocity ``w`` (the one it has turned at over the
    last period): ``(turn_acc, trap_off)``. ``turn_acc`` is the turning (rad) of the last
    ~``orbit_guard_tau`` seconds, a leaky integral of ``|w| dt``; the decision is taken with the
    dynamic weighting suspended while ``trap_off``, which is set once ``turn_acc`` exceeds
    ``orbit_guard`` full turns and cleared when it falls below half of that. Off (0): both stay
    as they are (zero, False). The kinematic episodes, the physics controllers and
    :mod:`ghho_jax.replay` all call this."""
    if cfg.orbit_guard <= 0:
        return turn_acc, trap_off
    acc = turn_acc * math.exp(-cfg.dt / cfg.orbit_guard_tau) + jnp.abs(w) * cfg.dt
    limit = 2.0 * math.pi * cfg.orbit_guard
    return acc, jnp.where(trap_off, acc > 0.5 * limit, acc > limit)


def episode(config: DWAConfig, world: World, start: Any, goal: Any, subgoals: Any, n_subgoals: Any,
            max_steps: int, t0: Any = 0.0, sensed0: Any = None) -> tuple[EpisodeResult, Traces]:
    """One episode, pure (``jit``/``vmap``-able; ``config`` and ``max_steps`` static).

    ``start`` (5,) [x, y, theta, v, w]; ``goal`` (2,); ``subgoals`` (S, 2) with S >= 1;
    ``n_subgoals`` () int in [0, S]; ``t0`` () the scenario time (s) at the start (the moving
    obstacles are where they are at ``t0``; ``Traces.t`` is scenario time, ``time_to_goal`` and the
    stuck timer count from ``t0``); ``sensed0`` (U,) bool: unknown boxes already known at the start
    (default none; the boxes sensed from the start pose are added)."""
    init = initial_state(config, world, start, goal, subgoals, n_subgoals, t0, sensed0)
    step = step_fn(config, world, goal, subgoals, n_subgoals, max_steps)
    final, traces = lax.scan(step, init, jnp.arange(max_steps, dtype=jnp.int32))
    return finish(final, jnp.asarray(t0, jnp.float32)), traces


def initial_state(config: DWAConfig, world: World, start: Any, goal: Any, subgoals: Any,
                  n_subgoals: Any, t0: Any = 0.0, sensed0: Any = None) -> EpisodeState:
    """The :class:`EpisodeState` before the first step (see :func:`episode`)."""
    cfg = config
    start = jnp.asarray(start, jnp.float32)
    goal = jnp.asarray(goal, jnp.float32)
    subgoals = jnp.asarray(subgoals, jnp.float32)
    n_sub = jnp.asarray(n_subgoals, jnp.int32)
    f32 = jnp.float32
    t0 = jnp.asarray(t0, f32)
    zero = jnp.zeros((), f32)
    known0 = (jnp.zeros_like(world.box_valid) if sensed0 is None
              else jnp.asarray(sensed0, bool) & world.box_valid)
    sensed0 = sense(world, start[:3], known0, cfg.sensor_range, cfg.sensor_fov)
    tgt0 = _target(subgoals, n_sub, goal, jnp.zeros((), jnp.int32))
    init = EpisodeState(
        robot=start, t=t0, k=jnp.zeros((), jnp.int32), sensed=sensed0,
        done=jnp.zeros((), bool), reached=jnp.zeros((), bool), collision=jnp.zeros((), bool),
        contact=jnp.zeros((), bool), stuck=jnp.zeros((), bool),
        best_d=jnp.sqrt(jnp.sum((tgt0 - start[:2]) ** 2)), t_best=t0,
        steps=jnp.zeros((), jnp.int32), length=zero,
        min_clear=true_clearance(world, start[:2], t0), max_w=zero, max_dw=zero, sum_dth=zero,
        t_goal=jnp.full((), jnp.nan, f32), turn_acc=zero, trap_off=jnp.zeros((), bool))

    return init


def step_fn(config: DWAConfig, world: World, goal: Any, subgoals: Any, n_subgoals: Any,
            max_steps: int) -> Any:
    """``step(state, idx) -> (state, Traces row)``: one control step of :func:`episode` (a
    ``lax.scan`` body over the step index ``idx``; steps at ``idx >= max_steps`` or after the
    episode ended leave the state unchanged and are marked invalid)."""
    cfg = config
    goal = jnp.asarray(goal, jnp.float32)
    subgoals = jnp.asarray(subgoals, jnp.float32)
    n_sub = jnp.asarray(n_subgoals, jnp.int32)

    def step(s: EpisodeState, idx: Any):
        pose = s.robot[:3]
        sensed = sense(world, pose, s.sensed, cfg.sensor_range, cfg.sensor_fov)
        k = advance_subgoal(cfg, world, pose, sensed, subgoals, n_sub, goal, s.k)
        if cfg.subgoal_skip_stalled > 0:
            # option (config docstring): a subgoal the robot has made no progress towards for
            # subgoal_skip_stalled seconds (an orbit round a key point behind or under an unknown
            # box) is dropped; the goal never is, so the stuck rule still ends hopeless episodes
            stalled = (k == s.k) & (k < n_sub) & ((s.t - s.t_best) > cfg.subgoal_skip_stalled)
            k = k + stalled.astype(jnp.int32)
        switch = k != s.k
        tgt = _target(subgoals, n_sub, goal, k)
        d_tgt = jnp.sqrt(jnp.sum((tgt - pose[:2]) ** 2))
        aim = aim_target(cfg, world, pose, sensed, subgoals, n_sub, goal, k)
        best_d = jnp.where(switch, d_tgt, s.best_d)
        t_best = jnp.where(switch, s.t, s.t_best)

        turn_acc, trap_off = orbit_guard(cfg, s.turn_acc, s.trap_off, s.robot[4])
        v, w, info = dwa_step(cfg, world, s.robot, aim, s.t, sensed, ~trap_off)
        x, y, th = pose[0], pose[1], pose[2]
        nx = x + v * jnp.cos(th) * cfg.dt              # Eq. (14)
        ny = y + v * jnp.sin(th) * cfg.dt              # Eq. (15)
        nth = th + w * cfg.dt                          # Eq. (16)
        nxy = jnp.stack([nx, ny])
        t1 = s.t + cfg.dt
        c_new = true_clearance(world, nxy, t1)
        c_old = true_clearance(world, pose[:2], t1)
        contact = c_new < cfg.radius
        at_fault = contact & (c_new < c_old - 1e-6)
        d_new = jnp.sqrt(jnp.sum((tgt - nxy) ** 2))
        reached = (k >= n_sub) & (d_new <= cfg.goal_tolerance)
        better = d_new < best_d - cfg.stuck_progress
        best_d = jnp.where(better, d_new, best_d)
        t_best = jnp.where(better, t1, t_best)
        stuck = (t1 - t_best) > cfg.stuck_time
        done = reached | at_fault | (stuck & cfg.stop_when_stuck)
        new = EpisodeState(
            robot=jnp.stack([nx, ny, nth, v, w]), t=t1, k=k, sensed=sensed, done=done,
            reached=reached, collision=at_fault, contact=s.contact | contact, stuck=stuck,
            best_d=best_d, t_best=t_best, steps=s.steps + 1,
            length=s.length + jnp.abs(v) * cfg.dt, min_clear=jnp.minimum(s.min_clear, c_new),
            max_w=jnp.maximum(s.max_w, jnp.abs(w)),
            max_dw=jnp.maximum(s.max_dw, jnp.abs(w - s.robot[4])),
            sum_dth=s.sum_dth + jnp.abs(w) * cfg.dt,
            t_goal=jnp.where(reached, t1, s.t_goal), turn_acc=turn_acc, trap_off=trap_off)
        active = ~s.done & (idx < max_steps)
        out = jax.tree_util.tree_map(lambda a, b: jnp.where(active, a, b), new, s)
        tr = Traces(x=out.robot[0], y=out.robot[1], theta=out.robot[2], v=out.robot[3],
                    w=out.robot[4], t=out.t, valid=active, clearance=c_new,
                    dynamic_weighting=info.dynamic_weighting & active,
                    attraction=info.attraction & active, target=k)
        return out, tr

    return step


def finish(final: EpisodeState, t0: Any) -> EpisodeResult:
    """Per-episode results from the last state."""
    return EpisodeResult(
        reached=final.reached, collision=final.collision, contact=final.contact,
        stuck=final.stuck, time_to_goal=final.t_goal - t0, path_length=final.length,
        sum_abs_dtheta=final.sum_dth, max_abs_w=final.max_w, max_abs_dw=final.max_dw,
        min_clearance=final.min_clear, steps=final.steps)


#: Steps per chunk of :func:`episodes_early_exit`.
EXIT_CHUNK = 64


def _chunks(max_steps: int, chunk: int = EXIT_CHUNK) -> tuple[int, int]:
    """(steps per chunk, number of chunks) of a ``max_steps`` episode run in chunks."""
    chunk = int(max(1, min(chunk, max_steps)))
    return chunk, -(-max_steps // chunk)


def _chunk_runner(config: DWAConfig, max_steps: int, chunk: int) -> Any:
    """``run(world, state, goal, subgoals, n, i) -> (state, traces)``: chunk ``i`` of one episode."""
    def run_chunk(w, st, g, sg, n, i):
        step = step_fn(config, w, g, sg, n, max_steps)
        return lax.scan(step, st, i * chunk + jnp.arange(chunk, dtype=jnp.int32))

    return run_chunk


def _batched_initial(config: DWAConfig, layout: str) -> Any:
    """:func:`initial_state` vmapped over a batch of episodes, the world of ``layout``
    (:data:`ghho_jax.dwa.world.LAYOUTS`)."""
    return jax.vmap(lambda w, s, g, sg, n, t, se: initial_state(config, w, s, g, sg, n, t, se),
                    in_axes=(world_axes(layout), 0, 0, 0, 0, 0, 0))


def episodes_early_exit(config: DWAConfig, world: World, start: Any, goal: Any, subgoals: Any,
                        n_subgoals: Any, max_steps: int, t0: Any, sensed0: Any,
                        layout: str, chunk: int = EXIT_CHUNK) -> tuple[EpisodeResult, Traces]:
    """A batch of B episodes (leading axis) that stops as soon as every episode has ended.

    The vmapped :func:`episode` scans all ``max_steps`` steps even when every robot has long
    reached its goal (navigation step limits are generous, ~4x a typical episode). Here the
    vmapped scan runs ``chunk`` steps at a time inside a ``lax.while_loop`` whose condition is
    "some episode of the batch is still running", writing each chunk's traces into
    ``(B, max_steps)`` buffers. Active steps compute exactly what :func:`episode` computes (the
    same step function); trace rows never executed are filled as :func:`episode` leaves them
    after the end (the final pose, speed and time, ``valid`` False, the target index kept; the
    clearance is that of the final pose). The results equal :func:`episode`'s (positions, speeds,
    flags bit for bit; the clearance values up to float32 rounding, ~1e-6 m: XLA fuses the
    vmapped chunk differently)."""
    chunk, n_chunks = _chunks(max_steps, chunk)
    length = n_chunks * chunk
    w_axis = world_axes(layout)
    init = _batched_initial(config, layout)(world, start, goal, subgoals, n_subgoals, t0, sensed0)
    b = start.shape[0]
    f32 = jnp.float32
    buf = Traces(*(jnp.zeros((b, length), dt) for dt in
                   (f32, f32, f32, f32, f32, f32, bool, f32, bool, bool, jnp.int32)))
    run_chunk = _chunk_runner(config, max_steps, chunk)

    def body(carry):
        i, state, tr_buf = carry
        state, tr = jax.vmap(run_chunk, in_axes=(w_axis, 0, 0, 0, 0, None))(
            world, state, goal, subgoals, n_subgoals, i)
        tr_buf = jax.tree_util.tree_map(
            lambda bb, t: lax.dynamic_update_slice_in_dim(bb, t.astype(bb.dtype), i * chunk, axis=1),
            tr_buf, tr)
        return i + 1, state, tr_buf

    def cond(carry):
        i, state, _ = carry
        return (i < n_chunks) & jnp.any(~state.done)

    done_chunks, final, tr = lax.while_loop(cond, body, (jnp.zeros((), jnp.int32), init, buf))
    ran = (jnp.arange(length) < done_chunks * chunk)[None, :]

    def fill(a, last):
        return jnp.where(ran, a, last[:, None].astype(a.dtype))

    robot = final.robot
    c_end = jax.vmap(lambda w, xy, t: true_clearance(w, xy, t), in_axes=(w_axis, 0, 0))(
        world, robot[:, :2], final.t)
    no = jnp.zeros((b,), bool)
    tr = Traces(x=fill(tr.x, robot[:, 0]), y=fill(tr.y, robot[:, 1]), theta=fill(tr.theta, robot[:, 2]),
                v=fill(tr.v, robot[:, 3]), w=fill(tr.w, robot[:, 4]), t=fill(tr.t, final.t),
                valid=fill(tr.valid, no), clearance=fill(tr.clearance, c_end),
                dynamic_weighting=fill(tr.dynamic_weighting, no), attraction=fill(tr.attraction, no),
                target=fill(tr.target, final.k))
    tr = jax.tree_util.tree_map(lambda a: a[:, :max_steps], tr)
    return finish(final, t0), tr


@functools.lru_cache(maxsize=64)
def _segment_fn(config: DWAConfig, max_steps: int, seg_chunks: int, layout: str) -> Any:
    """jit: advance a batch of :class:`EpisodeState` by at most ``seg_chunks`` chunks of
    :data:`EXIT_CHUNK` steps, each episode from its own chunk ``c0`` (B,) on (episodes that
    started later are at earlier steps), stopping early when every episode has ended or reached
    the step limit. No traces. A step's index only decides whether it is past ``max_steps``
    (:func:`step_fn`), so an episode computes the same whichever chunk its neighbours are at.

    Signature ``fn(world, state, goal, subgoals, n_subgoals, c0) -> state``."""
    chunk, n_total = _chunks(max_steps)
    w_axis = world_axes(layout)
    run_chunk = _chunk_runner(config, max_steps, chunk)

    def fn(world, state, goal, subgoals, n_subgoals, c0):
        def body(carry):
            j, st = carry
            st, _ = jax.vmap(run_chunk, in_axes=(w_axis, 0, 0, 0, 0, 0))(world, st, goal, subgoals,
                                                                          n_subgoals, c0 + j)
            return j + 1, st

        def cond(carry):
            j, st = carry
            return (j < seg_chunks) & jnp.any(~st.done & (c0 + j < n_total))

        return lax.while_loop(cond, body, (jnp.zeros((), jnp.int32), state))[1]

    return jax.jit(fn)


@functools.lru_cache(maxsize=64)
def _initial_fn(config: DWAConfig, layout: str) -> Any:
    return jax.jit(_batched_initial(config, layout))


def episodes_compacting(config: DWAConfig, world: World, start: Any, goal: Any, subgoals: Any,
                        n_subgoals: Any, max_steps: int, t0: Any, sensed0: Any,
                        layout: str, *, seg_chunks: int = 2, max_width: int | None = None,
                        run: Any = None) -> EpisodeResult:
    """The results of :func:`episodes_early_exit` without traces, computed in segments of
    ``seg_chunks * EXIT_CHUNK`` steps on at most ``max_width`` episodes at a time (a power of two;
    default: all of them). Between segments (host side) the episodes that have ended leave the
    batch and waiting ones take their places, each from its own first step; once none waits, the
    running ones are padded (by repeating one) to a power of two, so there are at most
    ~log2(max_width) compiled widths. So the batch computes little more than the executed steps:
    a few long episodes no longer keep a wide batch stepping, and an ended one idles for less
    than a segment. The state, step function and step indices are those of
    :func:`episodes_early_exit`, so the results are the same (tests/test_dwa.py) when every
    episode is computed at one fixed width, as :func:`ghho_jax.fusion._run_dwa`'s runner does on
    the CPU (``planners.common.EPISODE_CPU_DEVICE_BATCH``: otherwise last bits, and now and then
    an episode's end, follow the batch width).

    ``run(fn, rows, shared, key)`` executes ``fn(rows, shared)`` on a batch of rows (default: on
    the default device; :func:`ghho_jax.fusion._run_dwa` passes a sharded runner, which caches
    the compiled ``fn`` under its own key plus ``key``, the segment length). The world's
    per-episode part travels with the rows and its shared part once
    (:func:`ghho_jax.dwa.world.split_world`). Host-side NumPy results (an :class:`EpisodeResult`
    of arrays)."""
    if run is None:
        def run(fn, rows, shared, key):
            return jax.tree_util.tree_map(np.asarray, fn(rows, shared))
    seg_chunks = int(check_number("seg_chunks", seg_chunks, integer=True, minimum=1))
    state = jax.tree_util.tree_map(np.array, _initial_fn(config, layout)(
        world, start, goal, subgoals, n_subgoals, t0, sensed0))
    b = len(state.done)
    if max_width is None:
        max_width = b
    max_width = int(check_number("max_width", max_width, integer=True, minimum=1))
    max_width = _power_of_two_at_least(max_width)
    seg = _segment_fn(config, max_steps, seg_chunks, layout)
    _, n_total = _chunks(max_steps)
    goal, subgoals, n_subgoals = np.asarray(goal), np.asarray(subgoals), np.asarray(n_subgoals)
    world_rows, world_shared = split_world(world, layout)
    world_rows = jax.tree_util.tree_map(np.asarray, world_rows)
    c_next = np.zeros(b, np.int32)                       # next chunk of every episode
    waiting = np.nonzero(~state.done)[0]                 # in order; episodes over at the start stay out
    running = waiting[:0]
    while True:
        take = max_width - len(running)
        running, waiting = np.concatenate([running, waiting[:take]]), waiting[take:]
        if not len(running):
            break
        width = max_width if len(waiting) else _power_of_two_at_least(len(running))
        idx = np.concatenate([running, np.full(width - len(running), running[-1])])
        rows = {"state": jax.tree_util.tree_map(lambda a: a[idx], state), "goal": goal[idx],
                "subgoals": subgoals[idx], "n": n_subgoals[idx], "c0": c_next[idx],
                **jax.tree_util.tree_map(lambda a: a[idx], world_rows)}
        new = run(lambda r, w: seg(join_world(r, w, layout), r["state"], r["goal"], r["subgoals"],
                                   r["n"], r["c0"]),
                  rows, world_shared, ("seg_chunks", seg_chunks))
        n_run = len(running)
        state = jax.tree_util.tree_map(
            lambda a, v: _scatter(a, running, np.asarray(v)[:n_run]), state, new)
        # an episode still running after the segment ran all of it (the segment stops early
        # only when every episode has ended or reached the limit)
        c_next[running] = np.minimum(c_next[running] + seg_chunks, n_total)
        running = running[~state.done[running] & (c_next[running] < n_total)]
    return finish(state, np.asarray(t0, np.float32))


def _power_of_two_at_least(n: int) -> int:
    return 1 << int(math.ceil(math.log2(n)))


def _scatter(a: np.ndarray, idx: np.ndarray, v: np.ndarray) -> np.ndarray:
    a = a.copy()
    a[idx] = v
    return a


@functools.lru_cache(maxsize=64)
def _episode_fn(config: DWAConfig, max_steps: int, batched: bool, layout: str = "shared") -> Any:
    """jit of one episode, or of a batch (``batched``: :func:`episodes_early_exit`)."""
    if batched:
        def fn(world, start, goal, subgoals, n_subgoals, t0, sensed0):
            return episodes_early_exit(config, world, start, goal, subgoals, n_subgoals, max_steps,
                                       t0, sensed0, layout)
    else:
        def fn(world, start, goal, subgoals, n_subgoals, t0, sensed0):
            return episode(config, world, start, goal, subgoals, n_subgoals, max_steps, t0, sensed0)
    return jax.jit(fn)


# --------------------------------------------------------------------------- host-side validation
def _check_state(field: str, value: Any) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(field, value, "must be numbers") from None
    if arr.shape[-1:] == (3,):
        arr = np.concatenate([arr, np.zeros(arr.shape[:-1] + (2,))], axis=-1)
    if arr.shape[-1:] != (5,):
        raise InputError(f"{field}.shape", arr.shape, "must end in 3 (x, y, theta) or 5 (+ v, w)")
    if not np.all(np.isfinite(arr)):
        raise InputError(field, arr.tolist(), "must be finite (no NaN/inf)")
    return arr


def _check_points(field: str, value: Any, batch: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(field, value, "must be numbers") from None
    if arr.shape[-1:] != (2,):
        raise InputError(f"{field}.shape", arr.shape, "last axis must be (x, y)")
    if not np.all(np.isfinite(arr)):
        raise InputError(field, arr.tolist(), "must be finite (no NaN/inf)")
    return arr


@functools.lru_cache(maxsize=None)
def _clearance_at_times(layout: str) -> Any:
    """jit: true clearance of one point per episode at its time, the world of ``layout``."""
    return jax.jit(jax.vmap(true_clearance, in_axes=(world_axes(layout), 0, 0)))


def _world_clearance_np(world: World, xy: np.ndarray, t: float = 0.0) -> np.ndarray:
    return np.asarray(jax.jit(true_clearance)(world, jnp.asarray(xy, jnp.float32),
                                              jnp.asarray(t, jnp.float32)))


def _prepare(config: DWAConfig, world: World, start: Any, goal: Any, subgoals: Any,
             n_subgoals: Any, max_steps: Any, batch: bool, t0: Any = 0.0,
             sensed: Any = None) -> tuple:
    if not isinstance(config, DWAConfig):
        raise InputError("config", type(config).__name__, "must be a DWAConfig")
    if not isinstance(world, World):
        raise InputError("world", type(world).__name__, "must be a World (make_world)")
    config.validate()
    max_steps = int(check_number("max_steps", max_steps, integer=True, minimum=1))
    st = _check_state("start_pose", start)
    g = _check_points("goal", goal, ())
    if batch:
        if st.ndim != 2:
            raise InputError("start_pose.shape", st.shape, "batched: must be (B, 3) or (B, 5)")
        b = st.shape[0]
        if g.shape != (b, 2):
            raise InputError("goal.shape", g.shape, f"batched: must be ({b}, 2)")
    else:
        if st.ndim != 1:
            raise InputError("start_pose.shape", st.shape, "must be (3,) or (5,)")
        if g.shape != (2,):
            raise InputError("goal.shape", g.shape, "must be (2,)")
    lead = st.shape[:-1]
    if subgoals is None:
        sg = np.zeros(lead + (1, 2))
        n = np.zeros(lead, np.int64)
    else:
        sg = _check_points("subgoals", subgoals, lead)
        if sg.ndim != len(lead) + 2 or sg.shape[:len(lead)] != lead or sg.shape[-2] < 1:
            raise InputError("subgoals.shape", sg.shape, f"must be {lead + ('S', 2)} with S >= 1")
        if n_subgoals is None:
            n = np.full(lead, sg.shape[-2], np.int64)
        else:
            n = np.asarray(n_subgoals)
            if n.shape != lead or not np.issubdtype(n.dtype, np.integer):
                raise InputError("n_subgoals", n_subgoals, f"must be integer(s) of shape {lead}")
        if np.any(n < 0) or np.any(n > sg.shape[-2]):
            raise InputError("n_subgoals", n.tolist(), f"must be in [0, {sg.shape[-2]}]")
    try:
        t0a = np.broadcast_to(np.asarray(t0, dtype=np.float64), lead).copy()
    except (TypeError, ValueError):
        raise InputError("t0", t0, f"must be a number (or {lead} numbers)") from None
    if not np.all(np.isfinite(t0a)):
        raise InputError("t0", t0a.tolist(), "must be finite")
    n_u = world.box_valid.shape[-1]
    if sensed is None:
        sen = np.zeros(lead + (n_u,), bool)
    else:
        sen = np.asarray(sensed)
        if sen.dtype != bool:
            raise InputError("sensed", sensed, "must be a bool mask")
        try:
            sen = np.broadcast_to(sen, lead + (n_u,)).copy()
        except ValueError:
            raise InputError("sensed.shape", sen.shape,
                             f"must be ({n_u},) or {lead + (n_u,)} (one flag per unknown box)") from None
    layout = world_layout(world)
    if layout != "shared":
        n_w = (world.field if layout == "batched" else world.boxes).shape[0]
        if not batch:
            raise InputError("world", f"{n_w} stacked worlds", "one episode needs one world")
        if n_w != st.shape[0]:
            raise InputError("world", n_w, f"batched worlds must number {st.shape[0]}")
    # the start must not be in contact with an obstacle
    if batch:
        clear = np.asarray(_clearance_at_times(layout)(world, jnp.asarray(st[:, :2], jnp.float32),
                                                       jnp.asarray(t0a, jnp.float32)))
    else:
        clear = _world_clearance_np(world, st[..., :2], float(t0a))
    if np.any(clear < config.radius):
        i = int(np.argmin(clear))
        raise InputError("start_pose", st.reshape(-1, 5)[i, :3].tolist(),
                         f"robot (radius {config.radius} m) overlaps an obstacle "
                         f"(clearance {float(np.min(clear)):.3f} m)")
    return (config, world, jnp.asarray(st, jnp.float32), jnp.asarray(g, jnp.float32),
            jnp.asarray(sg, jnp.float32), jnp.asarray(n, jnp.int32), max_steps,
            jnp.asarray(t0a, jnp.float32), jnp.asarray(sen))


def run_episode(config: DWAConfig, world: World, start_pose: Any, goal: Any, subgoals: Any = None,
                n_subgoals: Any = None, max_steps: int = 1000, *, t0: float = 0.0,
                sensed: Any = None) -> tuple[EpisodeResult, Traces]:
    """Validate (InputError before compiling), then run one episode (jitted, cached per config
    and ``max_steps``). ``start_pose`` (3,) or (5,) with initial ``v, w``; metres. ``t0``: the
    scenario time (s) at the start (resume an episode later in the scenario; see
    :func:`episode`); ``sensed``: (U,) bool, unknown boxes already known (default none)."""
    cfg, wd, st, g, sg, n, ms, t, sen = _prepare(config, world, start_pose, goal, subgoals,
                                                 n_subgoals, max_steps, batch=False, t0=t0,
                                                 sensed=sensed)
    return _episode_fn(cfg, ms, False)(wd, st, g, sg, n, t, sen)


def run_episodes(config: DWAConfig, world: World, start_poses: Any, goals: Any,
                 subgoals: Any = None, n_subgoals: Any = None, max_steps: int = 1000, *,
                 t0: Any = 0.0, sensed: Any = None) -> tuple[EpisodeResult, Traces]:
    """A batch of B episodes in one ``vmap``: ``start_poses`` (B, 3|5), ``goals`` (B, 2),
    ``subgoals`` (B, S, 2), ``n_subgoals`` (B,), ``t0`` () or (B,) start times (s), ``sensed``
    (U,) or (B, U) bool masks of the unknown boxes known at the start. ``world`` is one World
    (shared) or a stacked batch of B worlds of the same shapes (``stack_worlds``, or
    ``stack_obstacles`` for the worlds of one known map)."""
    cfg, wd, st, g, sg, n, ms, t, sen = _prepare(config, world, start_poses, goals, subgoals,
                                                 n_subgoals, max_steps, batch=True, t0=t0,
                                                 sensed=sensed)
    return _episode_fn(cfg, ms, True, world_layout(wd))(wd, st, g, sg, n, t, sen)


def episode_metrics(result: EpisodeResult, traces: Traces, config: DWAConfig, *,
                    index: int | None = None, angle_tol: float = math.radians(10.0),
                    simplify_tol: float = 0.2) -> dict[str, Any]:
    """Host side: one episode's results and trace metrics as a plain dict.

    ``index`` picks one episode of a batch. Turns use :func:`ghho_jax.metrics.count_turns` on the
    driven trajectory in metres (RDP ``simplify_tol`` m, then vertices turning by more than
    ``angle_tol``); length uses :func:`ghho_jax.metrics.path_length`."""
    def pick(a):
        a = np.asarray(a)
        return a[index] if index is not None else a

    r = jax.tree_util.tree_map(pick, result)
    tr = jax.tree_util.tree_map(pick, traces)
    valid = tr.valid.astype(bool)
    pts = np.stack([tr.x[valid], tr.y[valid]], axis=1)
    w = tr.w[valid]
    return {
        "reached": bool(r.reached), "collision": bool(r.collision), "contact": bool(r.contact),
        "stuck": bool(r.stuck), "steps": int(r.steps),
        "time_to_goal": float(r.time_to_goal) if bool(r.reached) else None,
        "path_length": metrics.path_length(pts) if len(pts) > 1 else 0.0,
        "turns": metrics.count_turns(pts, angle_tol, simplify_tol) if len(pts) > 2 else 0,
        "sum_abs_dtheta": float(r.sum_abs_dtheta), "max_abs_w": float(r.max_abs_w),
        "max_abs_dw": float(r.max_abs_dw), "min_clearance": float(r.min_clearance),
        "safe": bool(float(r.min_clearance) >= config.radius),
        "dynamic_weighting_steps": int(np.sum(tr.dynamic_weighting)),
        "attraction_steps": int(np.sum(tr.attraction)),
        "mean_abs_w": float(np.mean(np.abs(w))) if len(w) else 0.0,
    }
