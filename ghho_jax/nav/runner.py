"""Kinematic episodes: the controller (:mod:`ghho_jax.dwa.controller`) driving the unicycle model
of Eqs. (14)-(16), many episodes as one batched computation.

A step: the controller decides from the robot's pose, velocity and time; the robot moves by
``(v, w)`` for ``dt``; then

* **contact**: the true clearance (known map, *every* unknown box, the moving discs where they
  are) of the new pose is below the robot radius;
* **collision** (at fault, ends the episode): a contact that the robot's own move made worse
  (the clearance of the new pose below that of the old one, both at the new time) while it was
  not braking at its deceleration limit. A disc that runs into a robot standing still, backing
  away or stopping as hard as it can is a contact, not a collision (passive safety).

Episodes run in *segments* of ``seg_steps`` steps (one jitted, vmapped call; each episode's
chunks stop early once it is not running). Between segments, on the host:

* episodes that have ended leave the batch and waiting ones take their places (at most
  ``max_width`` run at once), so a few long episodes do not keep a wide batch stepping;
* episodes whose controller asked for a new global plan (they are *paused*: their time does not
  advance) are handed to ``replanner``; it returns a new :class:`~ghho_jax.dwa.controller.Route`
  or None (no way left: the episode ends). Replanning is instantaneous in scenario time.

Every episode is computed at the same vmap width (``device_batch``, 8 on the CPU), so an episode
ends the same whatever batch it is in.
"""
from __future__ import annotations

import functools
import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ghho_jax.dwa import controller as ctl
from ghho_jax.dwa.world import World, join_world, split_world, true_clearance, world_axes, \
    world_layout
from ghho_jax.errors import InputError, check_number


class Episode(NamedTuple):
    """The carried state of one kinematic episode."""

    ctrl: Any        # controller.CtrlState
    robot: Any       # (5,) x, y, theta, v, w
    t: Any           # () scenario time (s)
    steps: Any       # () control periods driven
    collision: Any   # () bool (at fault)
    contact: Any     # () bool
    length: Any      # () m driven
    min_clear: Any   # () smallest true clearance (m, centre distance)
    max_w: Any       # () rad/s
    max_dw: Any      # () rad/s per step
    sum_dth: Any     # () rad
    limit: Any       # () int32 step limit (data, not a compile-time constant: one program for
                     # every limit)


class Trace(NamedTuple):
    """One step's row of a traced run (after the step)."""

    x: Any
    y: Any
    theta: Any
    v: Any
    w: Any
    t: Any
    clearance: Any
    target_x: Any
    target_y: Any
    mode: Any
    dynamic_weighting: Any
    attraction: Any
    valid: Any


TRACE_FIELDS = Trace._fields


def initial_episode(cfg: ctl.ControllerConfig, world: World, route: ctl.Route, start: Any,
                    t0: Any, sensed: Any = None, limit: Any = 0) -> Episode:
    start = jnp.asarray(start, jnp.float32)
    t0 = jnp.asarray(t0, jnp.float32)
    z = jnp.zeros((), jnp.float32)
    st = ctl.initial_state(cfg, world, route, start[:3], t0, sensed)
    return Episode(ctrl=st, robot=start, t=t0, steps=jnp.zeros((), jnp.int32),
                   collision=jnp.zeros((), bool), contact=jnp.zeros((), bool), length=z,
                   min_clear=true_clearance(world, start[:2], t0), max_w=z, max_dw=z, sum_dth=z,
                   limit=jnp.asarray(limit, jnp.int32))


def running(ep: Episode) -> Any:
    """Still stepping: not ended, not waiting for a plan, below the step limit."""
    return ~ep.ctrl.done & ~ep.collision & ~ep.ctrl.replan & (ep.steps < ep.limit)


def step(cfg: ctl.ControllerConfig, world: World, route: ctl.Route, ep: Episode
         ) -> tuple[Episode, Trace]:
    """One step of one episode (a no-op, marked invalid, when it is not running)."""
    d = cfg.dwa
    active = running(ep)
    pose = ep.robot[:3]
    ctrl, cmd, info = ctl.control(cfg, world, route, ep.ctrl, pose, ep.robot[3:], ep.t)
    move = active & ~ctrl.done
    v, w = cmd[0], cmd[1]
    x, y, th = pose[0], pose[1], pose[2]
    nx = x + v * jnp.cos(th) * d.dt                 # Eq. (14)
    ny = y + v * jnp.sin(th) * d.dt                 # Eq. (15)
    nth = th + w * d.dt                             # Eq. (16)
    t1 = ep.t + d.dt
    nxy = jnp.stack([nx, ny])
    c_new = true_clearance(world, nxy, t1)
    c_old = true_clearance(world, pose[:2], t1)
    contact = c_new < d.radius
    # passive safety: a robot braking at its deceleration limit (or standing) is not at fault
    braking = jnp.abs(v) <= jnp.maximum(jnp.abs(ep.robot[3]) - d.brake_v * d.dt, 0.0) + 1e-4
    at_fault = contact & (c_new < c_old - 1e-6) & ~braking
    moved = Episode(
        ctrl=ctrl, robot=jnp.stack([nx, ny, nth, v, w]), t=t1, steps=ep.steps + 1,
        collision=at_fault, contact=ep.contact | contact, length=ep.length + jnp.abs(v) * d.dt,
        min_clear=jnp.minimum(ep.min_clear, c_new), max_w=jnp.maximum(ep.max_w, jnp.abs(w)),
        max_dw=jnp.maximum(ep.max_dw, jnp.abs(w - ep.robot[4])),
        sum_dth=ep.sum_dth + jnp.abs(w) * d.dt, limit=ep.limit)
    # the goal test happens at the control call: a call that ends the episode does not move it
    ended = ep._replace(ctrl=ctrl)
    new = jax.tree_util.tree_map(lambda a, b: jnp.where(move, a, b), moved, ended)
    new = jax.tree_util.tree_map(lambda a, b: jnp.where(active, a, b), new, ep)
    tr = Trace(x=new.robot[0], y=new.robot[1], theta=new.robot[2], v=new.robot[3],
               w=new.robot[4], t=new.t, clearance=jnp.where(move, c_new, c_old),
               target_x=info.target[0], target_y=info.target[1], mode=info.mode,
               dynamic_weighting=info.dynamic_weighting & move, attraction=info.attraction & move,
               valid=move)
    return new, tr


CHUNK = 32


@functools.lru_cache(maxsize=32)
def segment_fn(cfg: ctl.ControllerConfig, seg_steps: int, layout: str, traces: bool) -> Callable:
    """``fn(world, routes, eps) -> (eps, traces | None)``: every episode of the (vmapped) batch
    advanced by at most ``seg_steps`` steps, in chunks of :data:`CHUNK` that stop once no episode
    of the batch is running."""
    chunk = min(CHUNK, seg_steps)
    n_chunks = -(-seg_steps // chunk)
    w_axis = world_axes(layout)

    def run_chunk(world, route, ep):
        def body(e, _):
            return step(cfg, world, route, e)
        return lax.scan(body, ep, None, length=chunk)

    vchunk = jax.vmap(run_chunk, in_axes=(w_axis, 0, 0))

    def fn(world, routes, eps):
        b = eps.steps.shape[0]
        if traces:
            dts = [jnp.float32] * 9 + [jnp.int32, bool, bool, bool]
            buf = Trace(*(jnp.zeros((b, n_chunks * chunk), dt) for dt in dts))
        else:
            buf = None

        def body(carry):
            i, e, tb = carry
            e, tr = vchunk(world, routes, e)
            if traces:
                tb = jax.tree_util.tree_map(
                    lambda bb, v: lax.dynamic_update_slice_in_dim(bb, v.astype(bb.dtype), i * chunk,
                                                                  axis=1), tb, tr)
            return i + 1, e, tb

        def cond(carry):
            i, e, _ = carry
            return (i < n_chunks) & jnp.any(running(e))

        _, eps, buf = lax.while_loop(cond, body, (jnp.zeros((), jnp.int32), eps, buf))
        return eps, buf

    return fn


@functools.lru_cache(maxsize=32)
def _initial_fn(cfg: ctl.ControllerConfig, layout: str) -> Callable:
    return jax.jit(jax.vmap(lambda w, r, s, t, se, n: initial_episode(cfg, w, r, s, t, se, n),
                            in_axes=(world_axes(layout), 0, 0, 0, 0, 0)))


@functools.lru_cache(maxsize=32)
def _new_route_fn(cfg: ctl.ControllerConfig) -> Callable:
    return jax.jit(jax.vmap(lambda st, r, p, t: ctl.new_route(cfg, st, r, p, t)))


@functools.lru_cache(maxsize=1)
def _keep_fn() -> Callable:
    return jax.jit(jax.vmap(ctl.keep_route))


def _power_of_two_at_least(n: int) -> int:
    return 1 << max(0, int(math.ceil(math.log2(max(n, 1)))))


def _take(tree: Any, idx: np.ndarray) -> Any:
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[idx], tree)


def _put(tree: Any, idx: np.ndarray, rows: Any) -> Any:
    def put(a, v):
        a = np.array(a)
        a[idx] = np.asarray(v)[:len(idx)]
        return a
    return jax.tree_util.tree_map(put, tree, rows)


Replanner = Callable[[int, np.ndarray, np.ndarray, float], "ctl.Route | None"]


def run_episodes(cfg: ctl.ControllerConfig, world: World, routes: ctl.Route, starts: Any,
                 max_steps: int, *, t0: Any = 0.0, sensed: Any = None,
                 replanner: Replanner | None = None, traces: bool = False, active: Any = None,
                 seg_steps: int = 128, max_width: int | None = None, devices: int | None = None,
                 device_batch: int | None = None) -> dict[str, Any]:
    """Run B episodes (``routes`` stacked, ``starts`` (B, 5) or (B, 3)) to their end.

    ``max_width``: most episodes stepped at once (None: 128 on the CPU, 2048 on an accelerator,
    which needs the width).
    ``active`` (B,) bool: False episodes never start (no global plan).
    ``replanner(i, pose (5,), sensed (U,), t)`` answers episode ``i``'s replanning request with a
    :class:`~ghho_jax.dwa.controller.Route` (host NumPy), None (no way left: the episode ends) or
    a string (keep the current route). Returns NumPy
    arrays: the final :class:`Episode` fields flattened (``reached``, ``collision``, ``stuck``,
    ``steps``, ...), ``no_way`` (B,), ``routes`` (the route each episode ended on), ``route_log``
    (per episode, the ``(step, Route)`` installed by replanning before decision ``step``; Route
    None: the request was declined, the route kept), and with ``traces``
    the (B, T) :class:`Trace` arrays (T = the longest episode)."""
    from ghho_jax.planners.common import episode_device_batch, sharded_call

    max_steps = int(check_number("max_steps", max_steps, integer=True, minimum=1))
    seg_steps = int(check_number("seg_steps", seg_steps, integer=True, minimum=1))
    if max_width is None:
        max_width = 128 if jax.default_backend() == "cpu" else 2048
    max_width = _power_of_two_at_least(int(check_number("max_width", max_width, integer=True,
                                                        minimum=1)))
    starts = np.asarray(starts, np.float32)
    if starts.ndim != 2 or starts.shape[1] not in (3, 5):
        raise InputError("starts.shape", starts.shape, "must be (B, 3) or (B, 5)")
    if starts.shape[1] == 3:
        starts = np.concatenate([starts, np.zeros((len(starts), 2), np.float32)], axis=1)
    b = len(starts)
    routes = ctl.Route(*(np.asarray(a) for a in routes))
    if routes.pts.shape[0] != b:
        raise InputError("routes", routes.pts.shape[0], f"need one route per episode ({b})")
    layout = world_layout(world)
    t0 = np.broadcast_to(np.asarray(t0, np.float32), (b,)).copy()
    n_u = int(np.shape(world.box_valid)[-1])
    sensed = np.zeros((b, n_u), bool) if sensed is None else \
        np.broadcast_to(np.asarray(sensed, bool), (b, n_u)).copy()
    world_rows, world_shared = split_world(world, layout)
    world_rows = jax.tree_util.tree_map(np.asarray, world_rows)
    eps = jax.tree_util.tree_map(np.array, _initial_fn(cfg, layout)(
        world, routes, starts, t0, sensed, np.full(b, max_steps, np.int32)))
    if active is not None:          # episodes without a plan never start
        eps.ctrl.done[~np.asarray(active, bool)] = True
    group = episode_device_batch(device_batch)
    seg = segment_fn(cfg, seg_steps, layout, traces)
    no_way = np.zeros(b, bool)
    route_log: list[list[tuple[int, ctl.Route]]] = [[] for _ in range(b)]
    tr_rows: list[list[Any]] = [[] for _ in range(b)]

    def live(e):
        return (~np.asarray(e.ctrl.done) & ~np.asarray(e.collision) & ~np.asarray(e.ctrl.replan)
                & (np.asarray(e.steps) < max_steps))

    waiting = list(np.nonzero(live(eps))[0])
    run_now: list[int] = []
    while True:
        take = max_width - len(run_now)
        run_now, waiting = run_now + waiting[:take], waiting[take:]
        if run_now:
            idx = np.asarray(run_now)
            # one width for every segment (one compilation): the places of ended episodes are
            # filled with a copy of an episode marked done, whose group stops at once
            width = min(max_width, _power_of_two_at_least(b))
            pad = np.concatenate([idx, np.full(width - len(idx), idx[-1])])
            rows = {"routes": _take(routes, pad), "eps": _take(eps, pad),
                    **jax.tree_util.tree_map(lambda a: a[pad], world_rows)}
            if width > len(idx):
                done = np.asarray(rows["eps"].ctrl.done).copy()
                done[len(idx):] = True
                rows["eps"] = rows["eps"]._replace(ctrl=rows["eps"].ctrl._replace(done=done))
            (new, tbuf), _, _ = sharded_call(
                ("nav-seg", cfg, seg_steps, layout, traces),
                lambda r, ws: seg(join_world(r, ws, layout), ctl.Route(*r["routes"]), Episode(*r["eps"])),
                rows, world_shared, devices=devices, device_batch=group)
            new = Episode(*new)
            new = new._replace(ctrl=ctl.CtrlState(*new.ctrl))
            eps = _put(eps, idx, new)
            if traces:
                tb = Trace(*tbuf)
                for j, i in enumerate(idx):
                    tr_rows[i].append(jax.tree_util.tree_map(lambda a: a[j], tb))
        # replanning requests
        ask = np.nonzero(np.asarray(eps.ctrl.replan) & ~np.asarray(eps.ctrl.done)
                         & ~np.asarray(eps.collision) & (np.asarray(eps.steps) < max_steps))[0]
        resumed: list[int] = []
        if len(ask):
            if replanner is None:
                raise InputError("replanner", None, "the controller asks for replans (replan=True) "
                                 "but no replanner was given")
            reqs = [(int(i), np.asarray(eps.robot[i]), np.asarray(eps.ctrl.sensed[i]),
                     float(eps.t[i])) for i in ask]
            if hasattr(replanner, "many"):          # one batched answer for the whole pause
                got = list(replanner.many(reqs))
            else:
                got = [replanner(*q) for q in reqs]
            ok = [j for j, r in enumerate(got) if isinstance(r, ctl.Route)]
            kept = ask[[j for j, r in enumerate(got) if isinstance(r, str)]]
            for j, r in enumerate(got):
                i = ask[j]
                if r is None:
                    no_way[i] = True
                    eps.ctrl.done[i] = True      # ends here: no way left
                    eps.ctrl.replan[i] = False
            if len(kept):
                for i in kept:
                    route_log[i].append((int(eps.steps[i]), None))
                st = _keep_fn()(_take(eps.ctrl, kept), np.asarray(eps.t)[kept])
                eps = eps._replace(ctrl=_put(eps.ctrl, kept, ctl.CtrlState(*st)))
                resumed += list(kept)
            if ok:
                size = routes.pts.shape[1]
                new_r = [got[j] for j in ok]
                need = max(int(r.pts.shape[0]) for r in new_r)
                if need > size:
                    routes = ctl.stack_routes([ctl.Route(*(a[i] for a in routes)) for i in range(b)],
                                              need)
                    size = need
                fixed = ctl.stack_routes(new_r, size)
                ii = ask[ok]
                routes = _put(routes, ii, fixed)
                for j, i in zip(ok, ii):
                    route_log[i].append((int(eps.steps[i]), ctl.Route(*(np.asarray(a[j]) for a in fixed))))
                st = _new_route_fn(cfg)(_take(eps.ctrl, ii), fixed, np.asarray(eps.robot)[ii, :3],
                                        np.asarray(eps.t)[ii])
                eps = eps._replace(ctrl=_put(eps.ctrl, ii, ctl.CtrlState(*st)))
                resumed += list(ii)
        still = [i for i in run_now if live(eps)[i]]
        run_now = still + [i for i in resumed if i not in still]
        if not run_now and not waiting:
            break
    out = {f: np.asarray(getattr(eps, f)) for f in ("t", "steps", "collision", "contact", "length",
                                                     "min_clear", "max_w", "max_dw", "sum_dth")}
    c = eps.ctrl
    out.update(reached=np.asarray(c.reached), stuck=np.asarray(c.stuck), replans=np.asarray(c.replans),
               t_goal=np.asarray(c.t_goal), time_to_goal=np.asarray(c.t_goal) - t0,
               turn_avg=np.asarray(c.turn_avg), speed_avg=np.asarray(c.speed_avg),
               off_route=np.asarray(c.off_route), no_way=no_way, robot=np.asarray(eps.robot),
               step_limit=(np.asarray(eps.steps) >= max_steps) & ~np.asarray(c.done)
               & ~np.asarray(eps.collision), routes=routes, route_log=route_log)
    if traces:
        out["traces"] = _join_traces(tr_rows, b)
    return out


def _join_traces(rows: list[list[Any]], b: int) -> dict[str, np.ndarray]:
    """Per-episode segment rows -> (B, T) arrays of the valid steps, in order (padding after
    the end repeats the last valid row, ``valid`` False)."""
    per = []
    for i in range(b):
        if rows[i]:
            cat = {f: np.concatenate([np.asarray(getattr(r, f)) for r in rows[i]]) for f in TRACE_FIELDS}
            keep = cat["valid"].astype(bool)
            per.append({f: v[keep] for f, v in cat.items()})
        else:
            per.append({f: np.zeros(0, np.float32 if f not in ("valid", "dynamic_weighting",
                                                              "attraction", "mode") else
                                    (np.int32 if f == "mode" else bool)) for f in TRACE_FIELDS})
    t_len = max([len(p["x"]) for p in per] + [1])
    out = {}
    for f in TRACE_FIELDS:
        dt = per[0][f].dtype if per else np.float32
        arr = np.zeros((b, t_len), dt)
        for i, p in enumerate(per):
            n = len(p[f])
            if n:
                arr[i, :n] = p[f]
                arr[i, n:] = p[f][-1]
        out[f] = arr
    out["valid"] = np.zeros((b, t_len), bool)
    for i, p in enumerate(per):
        out["valid"][i, :len(p["x"])] = True
    return out
