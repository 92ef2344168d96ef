"""The navigation controller: one pure per-step decision over a state pytree.

Every way of running an episode calls :func:`control` once per control period with what the robot
observes (pose, velocity, time): the kinematic episodes (:mod:`ghho_jax.nav.runner`), both physics
backends (:mod:`ghho_jax.nav.physics`), the recording replay (:mod:`ghho_jax.nav.replay`). It does,
in this order:

1. **sensing** -- unknown boxes within ``sensor_range`` become known (:func:`world.sense`);
2. **progress** -- the position along the route (arc length ``s``, by projection onto the route
   near the last ``s``) and, in ``keypoints`` mode, the key point switch;
3. **the goal test** -- within ``goal_tolerance`` of the goal: done, reached;
4. **target selection** -- ``targeting="keypoints"`` (the paper, Table 2): the next key point of
   the global path, switched within ``subgoal_radius``; ``targeting="path"``: the farthest point of
   the route within ``lookahead`` ahead of ``s`` that is in clear line of sight (known map and
   sensed boxes, clearance ``radius + los_margin``);
5. **monitoring** -- no progress for ``progress_time`` seconds is a *stall*; with ``recover`` a
   stall starts a recovery (turn in place towards the target, then back off where the space behind
   is free); with ``replan`` a stall after a recovery, or the route ahead blocked by a sensed box,
   sets the replanning request (the runner replans on what the robot knows and installs a new
   route with :func:`new_route`); a new or kept route starts the cycle again, so stalls on it
   alternate recovery and replanning (a replan that returns the same route is followed by a
   recovery, not by another replan); no progress for ``stuck_time`` ends the episode (stuck);
6. **the command** -- the DWA step (:func:`ghho_jax.dwa.planner.dwa_step`) towards the target, or the
   recovery's command, or braking while a replan is pending.

The state (:class:`CtrlState`) is all the controller remembers; the route (:class:`Route`) is the
global plan it follows. Both are fixed-shape pytrees, so ``control`` is ``jit``/``vmap``-able with
the :class:`ControllerConfig` static.

Configuration: :class:`ControllerConfig` holds the controller's own fields and the DWA's
(:class:`ghho_jax.dwa.config.DWAConfig`, field ``dwa``). :func:`paper_mode` is the paper's
GHHO-DWA (key points, no recovery, no replanning); :func:`practical_mode` the one we recommend
(path tracking, recovery, replanning). Every field is documented below with its reason.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ghho_jax.dwa.config import DWAConfig
from ghho_jax.dwa.planner import dwa_step, line_of_sight
from ghho_jax.dwa.world import World, box_distance_xy, moving_state, moving_distance_xy, sense, \
    static_clearance_xy, visible_moving
from ghho_jax.errors import InputError, check_number

TARGETINGS = ("keypoints", "path")

# modes of the controller
TRACK, TURN, BACK, WAIT = 0, 1, 2, 3
# why a replan was requested
REPLAN_NONE, REPLAN_BLOCKED, REPLAN_STALL = 0, 1, 2


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """The controller's parameters (SI units) plus the DWA's (``dwa``). Frozen, hashable, static.

    Fields, and why each exists:

    * ``targeting``: ``"keypoints"`` is the paper's fusion (Sec. 3.2, Table 2: the key points of
      the global path are DWA's subgoals in turn, switched within ``dwa.subgoal_radius``);
      ``"path"`` follows the whole route by arc length and aims at the farthest visible route
      point within ``lookahead`` (a carrot, as in pure pursuit): a key point that the robot
      overshoots, or that an unknown box covers, no longer holds it, and a turn through a door
      is aimed at through the door.
    * ``lookahead`` (m): how far ahead along the route the carrot may be; ``lookahead_points``
      candidates are tested per step (evenly spaced). The carrot's line of sight must keep the
      robot radius plus ``los_margin`` (m) from the known map and the sensed boxes. With
      ``los_margin`` a little below the plan's margin, the robot cuts corners in the open but
      tracks the route itself where it runs close to obstacles (a door, a gap): there only route
      points just ahead keep that clearance on the straight line to them.
    * ``plan_margin`` (m): the global plan keeps ``radius + plan_margin`` from the known map
      (the runner plans with that clearance, and with the radius alone where the map leaves no
      more: a one-cell door). Key points then do not sit on obstacle corners, and a plan through
      a door runs down its middle. The route is simplified within this margin.
    * ``pass_keypoints``: in ``keypoints`` mode a key point also counts as arrived at once the
      robot's progress along the route has passed it (the paper says "arrive at the local subgoal
      point" without a rule; a robot whose turning circle is wider than ``subgoal_radius``
      overshoots a key point at a sharp turn and would otherwise turn back for it).
    * ``key_points``: the route handed to the controller is the global path reduced to its key
      points (:func:`ghho_jax.nav.setup.sight_key_points`): from each kept vertex straight to the
      farthest later vertex that the segment reaches keeping :attr:`keypoint_clearance` from the
      known map. The paper hands "key points of the global path" to the DWA without saying how
      they are chosen; a column-encoded path has a vertex in every column, most of them small
      zig-zags that a robot turning on a 4.3 m circle cannot follow.
    * ``trap_unknown_only``: with a global route, the DWA's dynamic weighting (Sec. 3.1.4) may
      act only while a sensed unknown box is within ``dwa.trap_max_range``. The route was planned
      around the known map, so a known wall across the fan is one the route passes; with the
      weighting free to act there, a robot a little off a route that threads two known blocks
      sees a "continuous obstacle", turns its heading weight negative and drives away.
    * ``corner_speed`` (on in :func:`practical_mode`): the DWA's samples are capped at the speed
      from which the robot can still make the turn at the current key point (``path`` mode: at
      the route's next vertex ahead of the progress ``s``): an arc tangent to the
      approach and to the next leg, touching them ``subgoal_radius`` from the key point, has
      radius ``R = subgoal_radius / tan(phi / 2)`` (phi: the turn angle), so the robot must arrive
      at ``v_c = w_max R`` or slower, and may be at ``sqrt(v_c^2 + 2 b (d - subgoal_radius))`` at
      distance ``d`` (b: the braking limit). The paper's Table 9 robot (20 deg/s, 0.2 m/s^2)
      turns on a 4.3 m circle at full speed; without the cap it overshoots the key points of a
      sharp turn and leaves the route. Eq. (19)'s admissible velocities bound the speed by the
      braking distance to obstacles; this bounds it by the braking distance to the turn.
    * ``skip_covered``: in ``keypoints`` mode a key point that a sensed unknown box covers (its
      clearance is below the robot radius) can never be reached, so it is passed over (the paper
      does not say; without it the robot circles the box until stuck). The goal never is.
    * ``progress_min`` (m), ``progress_time`` (s): progress is ``s`` growing by ``progress_min``
      (``keypoints``: the distance to the current key point shrinking by it); none for
      ``progress_time`` is a stall.
    * ``recover``: on a stall, turn in place towards the target (at most ``recover_turn_time``),
      then back off straight at ``recover_back_speed`` for ``recover_back_time`` where the space
      behind has room (``radius + 0.05`` m); the DWA then gets another ``progress_time``.
      ``recover_turn_time`` 0 means half a turn at the angular limit plus 1 s. A robot
      wedged facing a wall or orbiting a key point gets out of that state. A robot still moving
      forward when the recovery starts first brakes at its limit along the DWA's best
      admissible arc (a turn in place needs it stopped: the paper robot, 0.2 m/s^2, needs 4.7 s
      from 0.94 m/s, and turning blind meanwhile drove it into a box on ``unknown-many``).
    * ``replan``: request a new global plan when the route ahead, within ``blocked_range`` (m of
      arc length), runs closer than the robot radius to a sensed box, or when a stall follows a
      recovery. A range longer than the sensor's replans as soon as a box on the route is seen;
      a short one drives on towards the box first and then has to come back. The runner
      answers with :func:`new_route` (or ends the episode: no way left). ``max_replans`` bounds the
      requests per episode.
    * ``avoid_discs`` (m, 0 = off; beyond the paper; 1.5 in :func:`practical_mode`): a replan
      also keeps out of the sweep (the whole back-and-forth segment, widened by the disc's
      radius) of every moving disc within this distance of the robot when the replan is asked
      for, and of those found so in earlier replans of the episode. A disc that patrols a door is
      then a closed door, and the robot takes another one instead of waiting in front of it until
      it gives up. Where the sweeps leave no way, the replan ignores them. The "no way left" test
      never counts them.
    * ``stuck_time`` (s): no progress for this long ends the episode (stuck).
    * ``route_restarts_stuck`` (beyond the paper; on in :func:`practical_mode`): a new route
      from a replan restarts the ``stuck_time`` window, so a route installed after a long wait
      gets a full window to show progress (off: the window runs on from the last progress on any
      route, and a replan late in it ends the episode seconds later).
    * ``window_tau`` (s): time constant of the turning and speed averages that classify a failure
      (orbit: turning without progress; wedged: not moving).
    """

    dwa: DWAConfig = DWAConfig()
    targeting: str = "keypoints"
    lookahead: float = 0.0
    lookahead_points: int = 8
    los_margin: float = 0.1
    plan_margin: float = 0.15
    skip_covered: bool = True
    pass_keypoints: bool = True
    corner_speed: bool = False
    key_points: bool = False
    trap_unknown_only: bool = False
    progress_min: float = 0.3
    progress_time: float = 8.0
    recover: bool = False
    recover_turn_time: float = 0.0
    recover_back_time: float = 1.5
    recover_back_speed: float = 0.1
    replan: bool = False
    blocked_range: float = 3.0
    max_replans: int = 20
    stuck_time: float = 30.0
    avoid_discs: float = 0.0
    route_restarts_stuck: bool = False
    window_tau: float = 10.0

    @property
    def reach(self) -> float:
        """The carrot's look-ahead (m): ``lookahead``, or the rollout's reach v_max * horizon."""
        return self.lookahead or max(self.dwa.v_max * self.dwa.horizon, 4.0 * self.dwa.radius)

    def replace(self, **overrides: Any) -> "ControllerConfig":
        return with_overrides(self, **overrides)

    @property
    def keypoint_clearance(self) -> float:
        """The clearance (m) of the ``key_points`` segments: the plan's, radius + plan_margin."""
        return self.dwa.radius + self.plan_margin

    @property
    def radius(self) -> float:
        return self.dwa.radius

    @property
    def dt(self) -> float:
        return self.dwa.dt

    def validate(self) -> "ControllerConfig":
        if not isinstance(self.dwa, DWAConfig):
            raise InputError("dwa", type(self.dwa).__name__, "must be a DWAConfig")
        self.dwa.validate()
        if self.targeting not in TARGETINGS:
            raise InputError("targeting", self.targeting, f"choose from {TARGETINGS}")
        for f in ("progress_min", "progress_time", "stuck_time", "window_tau",
                  "blocked_range"):
            check_number(f, getattr(self, f), positive=True)
        for f in ("lookahead", "los_margin", "plan_margin", "recover_back_time", "recover_back_speed",
                  "recover_turn_time", "avoid_discs"):
            check_number(f, getattr(self, f), nonnegative=True)
        check_number("lookahead_points", self.lookahead_points, integer=True, minimum=1)
        check_number("max_replans", self.max_replans, integer=True, nonnegative=True)
        for f in ("skip_covered", "pass_keypoints", "corner_speed", "key_points",
                  "trap_unknown_only", "recover", "replan", "route_restarts_stuck"):
            if not isinstance(getattr(self, f), bool):
                raise InputError(f, getattr(self, f), "must be true or false")
        if self.los_margin > self.plan_margin:
            raise InputError("los_margin", self.los_margin,
                             f"must be <= plan_margin={self.plan_margin}")
        if self.stuck_time < self.progress_time:
            raise InputError("stuck_time", self.stuck_time,
                             f"must be >= progress_time={self.progress_time}")
        return self


jax.tree_util.register_static(ControllerConfig)

CONTROLLER_FIELDS = tuple(f.name for f in dataclasses.fields(ControllerConfig) if f.name != "dwa")
DWA_FIELDS = tuple(f.name for f in dataclasses.fields(DWAConfig))


def with_overrides(config: ControllerConfig, **overrides: Any) -> ControllerConfig:
    """``config`` with fields replaced by name: controller fields and DWA fields alike (one flat
    namespace; the two sets of names are disjoint). Unknown names raise InputError."""
    mine = {k: v for k, v in overrides.items() if k in CONTROLLER_FIELDS}
    theirs = {k: v for k, v in overrides.items() if k in DWA_FIELDS}
    bad = sorted(set(overrides) - set(mine) - set(theirs))
    if bad:
        raise InputError("override", bad[0], "unknown controller or DWA config field; known: "
                         f"{sorted(CONTROLLER_FIELDS + DWA_FIELDS)}")
    dwa = config.dwa.replace(**theirs) if theirs else config.dwa
    return dataclasses.replace(config, dwa=dwa, **mine).validate()


def paper_mode(dwa: DWAConfig) -> ControllerConfig:
    """The paper's GHHO-DWA (Sec. 3.2): the key points of the global path (``key_points``) as
    subgoals, no recovery, no replanning; the dynamic weighting acts near sensed unknown boxes
    only (``trap_unknown_only``: the route already passes the known walls, docs/design.md)."""
    return ControllerConfig(dwa=dwa, targeting="keypoints", key_points=True, recover=False,
                            replan=False, trap_unknown_only=True).validate()


#: The settings of :func:`practical_mode` beyond path tracking, recovery and replanning (each
#: field's reason is in :class:`ControllerConfig`; the runs that chose them are in
#: docs/design.md): a sensed box is acted on where the route meets it within 8 m, beyond the
#: 5 m sensor range, not 3 m before the robot reaches it; a replan beside a disc that patrols a
#: passage keeps out of its sweep; a new route gets a full stuck window; the robot slows down
#: for the route's next corner to a speed at which it can make the turn.
PRACTICAL = dict(blocked_range=8.0, avoid_discs=1.5, route_restarts_stuck=True, corner_speed=True)
#: The DWA setting of :func:`practical_mode`: a moving disc, which may turn back at any moment,
#: is kept clear of along the whole stretch of its line of motion that it can reach during the
#: rollout, either way (``moving_reach``); the paper's DWA does not say how moving obstacles are
#: predicted, and the forward and reversed constant-velocity predictions alone let a robot cross
#: behind a disc just before it turned back into it (docs/design.md, "The practical mode's
#: settings").
PRACTICAL_DWA = dict(moving_reach=True)


def practical_mode(dwa: DWAConfig) -> ControllerConfig:
    """Path tracking by progress, recovery and replanning (beyond the paper; recommended), with
    :data:`PRACTICAL` and :data:`PRACTICAL_DWA`."""
    return ControllerConfig(dwa=dwa.replace(**PRACTICAL_DWA), targeting="path", recover=True,
                            replan=True, **PRACTICAL).validate()


def goal_mode(dwa: DWAConfig) -> ControllerConfig:
    """The plain DWA: the goal is the only target (no global plan)."""
    return ControllerConfig(dwa=dwa, targeting="keypoints", skip_covered=False, recover=False,
                            replan=False).validate()


# --------------------------------------------------------------------------- route
class Route(NamedTuple):
    """A global plan as the controller follows it: the polyline ``pts[:n]`` (m) from the robot's
    start to the goal, padded to a fixed length by repeating the goal; ``cum`` its arc length at
    every vertex. The key points of ``keypoints`` mode are ``pts[1:n]`` (the last is the goal)."""

    pts: Any     # (P, 2)
    cum: Any     # (P,)
    n: Any       # () int32 >= 1


ROUTE_PAD = 32


def route_size(n_points: int) -> int:
    """The padded length of a route of ``n_points`` vertices (a multiple of :data:`ROUTE_PAD`)."""
    return ROUTE_PAD * max(1, math.ceil(n_points / ROUTE_PAD))


def make_route(points_m: Any, size: int | None = None) -> Route:
    """Host side: a :class:`Route` (NumPy arrays) of the polyline ``points_m`` (k, 2), k >= 1."""
    pts = np.asarray(points_m, np.float64).reshape(-1, 2)
    if len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise InputError("route", pts.tolist(), "needs at least one finite point")
    if len(pts) > 1:
        keep = np.ones(len(pts), bool)
        keep[1:] = np.hypot(*np.diff(pts, axis=0).T) > 1e-9
        pts = pts[keep]
    size = route_size(len(pts)) if size is None else int(size)
    if size < len(pts):
        raise InputError("route size", size, f"smaller than the route's {len(pts)} points")
    out = np.repeat(pts[-1:], size, axis=0)
    out[:len(pts)] = pts
    seg = np.hypot(*np.diff(out, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    return Route(out.astype(np.float32), cum.astype(np.float32), np.int32(len(pts)))


def stack_routes(routes: list[Route], size: int | None = None) -> Route:
    """Host side: routes padded to one size and stacked (leading axis)."""
    size = size or max(int(r.pts.shape[0]) for r in routes)
    out = [r if r.pts.shape[0] == size else make_route(r.pts[:int(r.n)], size) for r in routes]
    return Route(*(np.stack(a) for a in zip(*out)))


def point_at(route: Route, s: Any) -> Any:
    """(..., 2) the route point at arc length ``s`` (...,), clipped to [0, length]."""
    cum = route.cum
    total = cum[route.n - 1]
    s = jnp.clip(s, 0.0, total)
    p = cum.shape[0]
    j = jnp.clip(jnp.sum(cum[None, :] <= jnp.reshape(s, (-1, 1)), axis=1) - 1, 0, p - 2)
    j = jnp.reshape(j, jnp.shape(s))
    a, b = route.pts[j], route.pts[j + 1]
    ln = cum[j + 1] - cum[j]
    u = jnp.where(ln > 1e-9, (s - cum[j]) / jnp.where(ln > 1e-9, ln, 1.0), 0.0)
    return a + u[..., None] * (b - a)


def project(route: Route, xy: Any, s: Any, back: float, ahead: float) -> tuple[Any, Any]:
    """The arc length of the route point nearest to ``xy`` among those with arc length in
    ``[s - back, s + ahead]``, and the distance to it. Only the window is searched, so a route
    that folds back on itself is not short-cut."""
    a, b = route.pts[:-1], route.pts[1:]
    c0, c1 = route.cum[:-1], route.cum[1:]
    seg = b - a
    ln2 = jnp.sum(seg * seg, axis=1)
    u = jnp.clip(jnp.sum((xy[None, :] - a) * seg, axis=1) / jnp.maximum(ln2, 1e-12), 0.0, 1.0)
    lo, hi = s - back, s + ahead
    # restrict u to the window on each segment
    ln = c1 - c0
    safe = jnp.maximum(ln, 1e-9)
    u = jnp.clip(u, jnp.clip((lo - c0) / safe, 0.0, 1.0), jnp.clip((hi - c0) / safe, 0.0, 1.0))
    q = a + u[:, None] * seg
    d = jnp.sqrt(jnp.sum((q - xy[None, :]) ** 2, axis=1))
    ok = (c1 >= lo) & (c0 <= hi) & (jnp.arange(a.shape[0]) < route.n - 1)
    d = jnp.where(ok, d, jnp.inf)
    i = jnp.argmin(d)
    single = route.n <= 1
    s_new = jnp.where(single, 0.0, c0[i] + u[i] * ln[i])
    dist = jnp.where(single, jnp.sqrt(jnp.sum((route.pts[0] - xy) ** 2)), d[i])
    return s_new, dist


# --------------------------------------------------------------------------- state
class CtrlState(NamedTuple):
    s: Any            # () progress along the route (m)
    k: Any            # () key point index (keypoints mode; route vertex index, 1..n-1)
    sensed: Any       # (U,) unknown boxes the robot knows
    best: Any         # () progress measure at the last progress event
    t_stall: Any      # () time of the last progress event or of the last recovery / replan
    t_progress: Any   # () time of the last progress event
    mode: Any         # () TRACK | TURN | BACK | WAIT
    t_mode: Any       # () time the mode began
    stalls: Any       # () stalls since the last progress event
    replans: Any      # () replans requested in this episode
    replan: Any       # () bool: a replan is requested (the runner clears it)
    replan_why: Any   # () REPLAN_* of the pending request
    turn_avg: Any     # () leaky |w| integral over window_tau (rad)
    speed_avg: Any    # () leaky mean |v| over window_tau (m/s)
    off_route: Any    # () distance from the route (m)
    target: Any       # (2,) the point aimed at last
    done: Any         # () bool
    reached: Any      # () bool
    stuck: Any        # () bool
    t_goal: Any       # () time the goal was reached (NaN before)


def initial_state(cfg: ControllerConfig, world: World, route: Route, pose: Any, t: Any,
                  sensed: Any = None) -> CtrlState:
    """The state before the first step: nothing known but what is sensed from ``pose``."""
    f32 = jnp.float32
    pose = jnp.asarray(pose, f32)
    t = jnp.asarray(t, f32)
    known = jnp.zeros_like(world.box_valid) if sensed is None else jnp.asarray(sensed, bool)
    sensed = sense(world, pose, known & world.box_valid, cfg.dwa.sensor_range, cfg.dwa.sensor_fov)
    k0 = jnp.minimum(jnp.ones((), jnp.int32), route.n - 1)
    d0 = jnp.sqrt(jnp.sum((route.pts[k0] - pose[:2]) ** 2))
    best = jnp.where(cfg.targeting == "path", 0.0, -d0).astype(f32)
    z = jnp.zeros((), f32)
    return CtrlState(
        s=z, k=k0, sensed=sensed, best=best, t_stall=t, t_progress=t,
        mode=jnp.zeros((), jnp.int32), t_mode=t, stalls=jnp.zeros((), jnp.int32),
        replans=jnp.zeros((), jnp.int32), replan=jnp.zeros((), bool),
        replan_why=jnp.zeros((), jnp.int32), turn_avg=z, speed_avg=z, off_route=z,
        target=route.pts[k0], done=jnp.zeros((), bool), reached=jnp.zeros((), bool),
        stuck=jnp.zeros((), bool), t_goal=jnp.full((), jnp.nan, f32))


def new_route(cfg: ControllerConfig, state: CtrlState, route: Route, pose: Any, t: Any) -> CtrlState:
    """The state after the runner installed ``route`` (a replan from ``pose`` at time ``t``):
    progress restarts at the route's start, the stall timer and count restart (and the stuck
    window, with ``route_restarts_stuck``), the request is cleared."""
    f32 = jnp.float32
    t = jnp.asarray(t, f32)
    k0 = jnp.minimum(jnp.ones((), jnp.int32), route.n - 1)
    d0 = jnp.sqrt(jnp.sum((route.pts[k0] - jnp.asarray(pose, f32)[:2]) ** 2))
    best = jnp.where(cfg.targeting == "path", 0.0, -d0).astype(f32)
    t_progress = t if cfg.route_restarts_stuck else state.t_progress
    return state._replace(s=jnp.zeros((), f32), k=k0, best=best, t_stall=t, t_progress=t_progress,
                          mode=jnp.full((), TRACK, jnp.int32), t_mode=t,
                          stalls=jnp.zeros((), jnp.int32),
                          replan=jnp.zeros((), bool), replan_why=jnp.zeros((), jnp.int32))


def keep_route(state: CtrlState, t: Any) -> CtrlState:
    """The state after the runner declined a replanning request (the planner found nothing but
    a way exists): the request is cleared and the stall timer and count restart on the same
    route."""
    t = jnp.asarray(t, jnp.float32)
    return state._replace(t_stall=t, mode=jnp.full((), TRACK, jnp.int32), t_mode=t,
                          stalls=jnp.zeros((), jnp.int32), replan=jnp.zeros((), bool),
                          replan_why=jnp.zeros((), jnp.int32))


class Info(NamedTuple):
    """What one call decided (for traces, recordings and tests)."""

    target: Any             # (2,) aimed at
    mode: Any               # () mode after the decision
    dwa_used: Any           # () bool: the command came from the DWA step
    dynamic_weighting: Any  # () bool (DWA)
    attraction: Any         # () bool (DWA)
    stall: Any              # () bool: a stall was detected this step
    step: Any               # the DWA's StepInfo (None-free pytree)


# --------------------------------------------------------------------------- the decision
def _clearance_fn(world: World, sensed: Any):
    def dist(px, py):
        return static_clearance_xy(world, px, py, sensed)
    return dist


def _carrot(cfg: ControllerConfig, world: World, route: Route, xy: Any, s: Any, sensed: Any) -> Any:
    """The farthest route point within ``lookahead`` ahead of ``s`` in clear line of sight; the
    nearest candidate when none is (the DWA finds its way there)."""
    m = cfg.lookahead_points
    sig = s + cfg.reach * jnp.arange(1, m + 1, dtype=jnp.float32) / m
    pts = point_at(route, sig)                                       # (m, 2)
    los_cfg = cfg.dwa.replace(radius=cfg.dwa.radius + cfg.los_margin)
    dist = _clearance_fn(world, sensed)
    vis = jax.vmap(lambda p: line_of_sight(los_cfg, world, xy, p, dist))(pts)
    j = jnp.max(jnp.where(vis, jnp.arange(m), -1))
    return pts[jnp.maximum(j, 0)]


def _route_blocked(cfg: ControllerConfig, world: World, route: Route, s: Any, sensed: Any) -> Any:
    """Whether the route within ``blocked_range`` ahead runs closer than the robot radius to a
    *sensed* box (the known map was planned around; only new knowledge can block it). The route
    is tested at points at most half a radius apart, so a box that the route only clips is found."""
    n = max(16, math.ceil(cfg.blocked_range / (0.5 * cfg.dwa.radius)) + 1)
    sig = s + cfg.blocked_range * jnp.arange(n, dtype=jnp.float32) / (n - 1)
    pts = point_at(route, sig)
    d = box_distance_xy(pts[:, 0], pts[:, 1], world.boxes, sensed & world.box_valid)
    return jnp.any(d < cfg.dwa.radius)


def _recovery_command(cfg: ControllerConfig, world: World, robot: Any, t: Any, mode: Any,
                      target: Any, sensed: Any) -> tuple[Any, Any]:
    """The command of the recovery modes, within the dynamic window: TURN turns in place towards
    ``target`` at the angular limit; BACK backs off straight while the space behind is free."""
    d = cfg.dwa
    x, y, th, v, w = robot[0], robot[1], robot[2], robot[3], robot[4]
    err = jnp.arctan2(target[1] - y, target[0] - x) - th
    err = jnp.arctan2(jnp.sin(err), jnp.cos(err))
    w_want = jnp.where(mode == TURN, jnp.sign(err) * jnp.minimum(d.w_max, 2.0 * jnp.abs(err) + 0.2),
                       0.0)
    # behind: the point 0.3 m back must clear the static map, the boxes and the discs where they
    # are and where they will be while the back-off lasts (constant velocity), so the robot does
    # not back into a disc coming from behind or the side
    back = jnp.stack([x - 0.3 * jnp.cos(th), y - 0.3 * jnp.sin(th)])
    pos, mvel = moving_state(world, t)
    seen = visible_moving(world, robot[:3], t, d.sensor_range, d.sensor_fov, d.sense_moving)
    room = static_clearance_xy(world, back[0], back[1], sensed)
    for tau in (0.0, d.dt, 0.5 * cfg.recover_back_time, cfg.recover_back_time):
        room = jnp.minimum(room, moving_distance_xy(
            world, back[0], back[1], pos[:, 0] + tau * mvel[:, 0], pos[:, 1] + tau * mvel[:, 1],
            seen))
    v_want = jnp.where((mode == BACK) & (room > d.radius + 0.05), -cfg.recover_back_speed, 0.0)
    v_cmd = jnp.clip(v_want, v - d.brake_v * d.dt, v + d.acc_v * d.dt)
    w_cmd = jnp.clip(w_want, w - d.brake_w * d.dt, w + d.acc_w * d.dt)
    w_cmd = jnp.clip(w_cmd, -d.w_max, d.w_max)
    return v_cmd, w_cmd


def corner_cap(cfg: ControllerConfig, route: Route, xy: Any, k: Any) -> Any:
    """The ``corner_speed`` cap (m/s) on the approach to key point ``k`` (config docstring); no cap
    (v_max) towards the goal."""
    d = cfg.dwa
    last = route.n - 1
    kp = route.pts[k]
    nxt = route.pts[jnp.minimum(k + 1, last)]
    a_in, a_out = kp - xy, nxt - kp
    n_in = jnp.sqrt(jnp.sum(a_in ** 2))
    n_out = jnp.sqrt(jnp.sum(a_out ** 2))
    cos_phi = jnp.sum(a_in * a_out) / jnp.maximum(n_in * n_out, 1e-9)
    phi = jnp.arccos(jnp.clip(cos_phi, -1.0, 1.0))                      # turn angle, 0..pi
    r_turn = d.subgoal_radius / jnp.tan(jnp.maximum(phi, 1e-3) / 2.0)
    v_c = jnp.where((k < last) & (n_out > 1e-6), d.w_max * r_turn, d.v_max)
    return jnp.sqrt(v_c ** 2 + 2.0 * d.brake_v * jnp.maximum(n_in - d.subgoal_radius, 0.0))


def control(cfg: ControllerConfig, world: World, route: Route, state: CtrlState, pose: Any,
            vel: Any, t: Any) -> tuple[CtrlState, Any, Info]:
    """One control period: ``(state, command (v, w), Info)`` from the observed ``pose`` (x, y,
    theta), ``vel`` (v, w) and time ``t`` (module docstring). A done state stays done and
    commands (0, 0)."""
    d = cfg.dwa
    f32 = jnp.float32
    pose = jnp.asarray(pose, f32)
    vel = jnp.asarray(vel, f32)
    t = jnp.asarray(t, f32)
    xy = pose[:2]
    robot = jnp.concatenate([pose, vel])
    sensed = sense(world, pose, state.sensed, d.sensor_range, d.sensor_fov)
    goal = route.pts[route.n - 1]
    last = route.n - 1
    total = route.cum[last]

    # ---- progress along the route
    s_proj, off = project(route, xy, state.s, 1.0, cfg.reach)
    s = jnp.maximum(state.s, s_proj)
    k = state.k
    if cfg.targeting == "keypoints":
        d_k = jnp.sqrt(jnp.sum((route.pts[k] - xy) ** 2))
        switch = (k < last) & ((d_k < d.subgoal_radius) | (cfg.pass_keypoints & (s >= route.cum[k])))
        k = k + switch.astype(jnp.int32)
        if cfg.skip_covered:
            tgt = route.pts[k]
            covered = static_clearance_xy(world, tgt[0], tgt[1], sensed) < d.radius
            k = k + ((k < last) & covered).astype(jnp.int32)
        switched = k != state.k
        measure = -jnp.sqrt(jnp.sum((route.pts[k] - xy) ** 2))
        best = jnp.where(switched, measure, state.best)
    else:
        switched = jnp.zeros((), bool)
        measure = s
        best = state.best
    progressed = switched | (measure > best + cfg.progress_min)
    best = jnp.where(progressed & ~switched, measure, best)
    t_progress = jnp.where(progressed, t, state.t_progress)
    t_stall = jnp.where(progressed, t, state.t_stall)
    stalls = jnp.where(progressed, 0, state.stalls)

    # ---- goal test
    d_goal = jnp.sqrt(jnp.sum((goal - xy) ** 2))
    at_goal = d_goal <= d.goal_tolerance
    if cfg.targeting == "keypoints":
        at_goal = at_goal & (k >= last)

    # ---- target
    if cfg.targeting == "path":
        target = _carrot(cfg, world, route, xy, s, sensed)
        target = jnp.where(total - s <= cfg.reach + 1e-3, jnp.where(
            jnp.sqrt(jnp.sum((goal - target) ** 2)) < 1e-3, goal, target), target)
    else:
        target = route.pts[k]

    # ---- monitoring: stalls, recovery, replanning
    mode = state.mode
    t_mode = state.t_mode
    replan, why, replans = state.replan, state.replan_why, state.replans
    stall = (t - t_stall > cfg.progress_time) & (mode == TRACK)
    if cfg.replan:
        blocked = _route_blocked(cfg, world, route, s, sensed) & (mode != WAIT) & (cfg.targeting == "path")
        want = (blocked | (stall & (stalls >= 1 if cfg.recover else True))) & (replans < cfg.max_replans)
        replan = replan | want
        why = jnp.where(want & ~state.replan, jnp.where(blocked, REPLAN_BLOCKED, REPLAN_STALL), why)
        replans = replans + (want & ~state.replan).astype(jnp.int32)
        enter_wait = want & (mode != WAIT)
        mode = jnp.where(enter_wait, WAIT, mode)
        t_mode = jnp.where(enter_wait, t, t_mode)
    else:
        want = jnp.zeros((), bool)
    if cfg.recover:
        start_rec = stall & ~want
        mode = jnp.where(start_rec, TURN, mode)
        t_mode = jnp.where(start_rec, t, t_mode)
        # TURN ends when aligned or after recover_turn_time; BACK after recover_back_time
        err = jnp.arctan2(target[1] - xy[1], target[0] - xy[0]) - pose[2]
        err = jnp.abs(jnp.arctan2(jnp.sin(err), jnp.cos(err)))
        turn_time = cfg.recover_turn_time or (math.pi / d.w_max + 1.0)
        turn_over = (mode == TURN) & ((err < math.radians(15.0)) | (t - t_mode > turn_time))
        mode = jnp.where(turn_over, BACK, mode)
        t_mode = jnp.where(turn_over, t, t_mode)
        back_over = (mode == BACK) & (t - t_mode >= cfg.recover_back_time - 1e-4)
        mode = jnp.where(back_over, TRACK, mode)
        t_mode = jnp.where(back_over, t, t_mode)
        t_stall = jnp.where(back_over, t, t_stall)
    stalls = stalls + stall.astype(jnp.int32)
    if not cfg.recover and not cfg.replan:
        t_stall = jnp.where(stall, t, t_stall)

    # ---- the command
    v_cap = None
    if cfg.corner_speed:
        # the corner to make: the key point, or (path mode) the next route vertex ahead of s
        corner = k if cfg.targeting == "keypoints" else \
            jnp.clip(jnp.sum(route.cum <= s + 1e-3), 1, route.n - 1).astype(jnp.int32)
        v_cap = corner_cap(cfg, route, xy, corner)
    if cfg.trap_unknown_only:
        near = box_distance_xy(xy[0], xy[1], world.boxes, sensed & world.box_valid)
        trap_ok = near < d.trap_max_range
    else:
        trap_ok = True
    if cfg.recover:
        # A recovery turns in place, which a robot still moving forward cannot do: until it can
        # stop within one period it brakes at its limit along the DWA's best admissible arc
        # (the DWA capped at the window's slowest speed), not blind on a turning arc
        recovering = (mode == TURN) | (mode == BACK)
        coasting = recovering & (vel[0] > d.brake_v * d.dt + 1e-6)
        v_cap = jnp.where(coasting, 0.0, d.v_max if v_cap is None else v_cap)
    v, w, step = dwa_step(d, world, robot, target, t, sensed, trap_allowed=trap_ok, v_cap=v_cap)
    if cfg.recover:
        rv, rw = _recovery_command(cfg, world, robot, t, mode, target, sensed)
        in_rec = recovering & ~coasting
        v = jnp.where(in_rec, rv, v)
        w = jnp.where(in_rec, rw, w)
    else:
        in_rec = jnp.zeros((), bool)
    if cfg.replan:
        waiting = mode == WAIT
        bv = jnp.maximum(vel[0] - d.brake_v * d.dt, 0.0) if d.v_min >= 0 else 0.0
        v = jnp.where(waiting, jnp.minimum(bv, jnp.maximum(vel[0] + d.brake_v * d.dt, 0.0)), v)
        w = jnp.where(waiting, 0.0, w)
    else:
        waiting = jnp.zeros((), bool)

    # ---- end of the episode
    gave_up = (t - t_progress > cfg.stuck_time) & ~at_goal
    done = state.done | at_goal | gave_up
    reached = state.reached | at_goal
    v = jnp.where(done, 0.0, v)
    w = jnp.where(done, 0.0, w)
    decay = math.exp(-d.dt / cfg.window_tau)
    new = CtrlState(
        s=s, k=k, sensed=sensed, best=best, t_stall=t_stall, t_progress=t_progress, mode=mode,
        t_mode=t_mode, stalls=stalls, replan=replan & ~done, replan_why=why, replans=replans,
        turn_avg=state.turn_avg * decay + jnp.abs(vel[1]) * d.dt,
        speed_avg=state.speed_avg * decay + (1.0 - decay) * jnp.abs(vel[0]), off_route=off,
        target=target, done=done, reached=reached, stuck=state.stuck | (gave_up & ~state.done),
        t_goal=jnp.where(at_goal & ~state.done, t, state.t_goal))
    keep = state.done
    new = jax.tree_util.tree_map(lambda a, b: jnp.where(keep, b, a), new, state)
    info = Info(target=target, mode=new.mode, dwa_used=~in_rec & ~waiting & ~done,
                dynamic_weighting=step.dynamic_weighting & ~in_rec & ~done,
                attraction=step.attraction & ~in_rec & ~done, stall=stall & ~keep,
                step=step)
    return new, jnp.stack([v, w]), info


# --------------------------------------------------------------------------- failure classes
FAILURES = ("reached", "collision", "no way left", "orbit", "wedged", "off route", "stalled",
            "step limit", "no global plan")


def classify(reached: bool, collision: bool, stuck: bool, no_way: bool, no_plan: bool,
             turn_avg: float, speed_avg: float, off_route: float, cfg: ControllerConfig) -> str:
    """The failure class of one ended episode (host side), from its flags and the controller's
    windows at the end: *orbit* turned more than a full turn per ``window_tau`` while moving;
    *wedged* barely moved (mean speed below 0.02 m/s); *off route* ended more than 2 m from the
    route; *stalled* any other give-up; *step limit* ran out of time while still progressing."""
    if reached:
        return "reached"
    if collision:
        return "collision"
    if no_plan:
        return "no global plan"
    if no_way:
        return "no way left"
    if not stuck:
        return "step limit"
    if off_route > 2.0:
        return "off route"
    if turn_avg > 2.0 * math.pi and speed_avg >= 0.02:
        return "orbit"
    if speed_avg < 0.02:
        return "wedged"
    return "stalled"
