"""One DWA control step (Sec. 3.1): window, rollouts, scoring, choice. Pure and jit-able.

:func:`dwa_step` samples the dynamic window (Eqs. (17)-(18), static ``n_v x n_w`` grid, see
:mod:`ghho_jax.dwa.config`), rolls every sample out with the unicycle model (Eqs. (14)-(16)) in
one ``lax.scan`` over the horizon (vectorised over the samples), measures the clearance of every
rollout point to the known map, the sensed unknown boxes and the visible moving obstacles
predicted at constant velocity, applies the admissibility test of Eq. (19), scores the admissible
samples with :mod:`ghho_jax.dwa.costs` and returns the best ``(v, w)``.

Admissibility (Eq. (19)): ``dist(v, w)`` is the arc length travelled before the first rollout point
whose clearance is below the robot radius (the last safe pose). When the whole rollout is free,
``dist`` is its arc length plus the gap (clearance - radius) at its end: the robot can certainly go
that far, and no farther is known. (Taking ``dist = inf`` for a free rollout, as often done, is
unsafe with Table 9: the 3 s rollout at 1.5 m/s sees 4.5 m ahead but braking from 1.5 m/s at
0.2 m/s^2 takes 5.6 m, and the traditional DWA then drove into the bottom of the U-trap.) A sample is admissible when ``v <= sqrt(2 dist b_v)`` and (``admissible_omega``)
``|w| <= sqrt(2 dist b_w)`` -- the paper's Eq. (19) also bounds ``w`` (dimensionally loose: dist in
metres against an angular deceleration; kept as written, it only binds within ~0.25 m of contact).
Both tests are taken with ``dist`` reduced by ``brake_margin_steps * |v| * dt`` (default 2: one
control period before braking can start, plus the discretisation of the braking and of the rollout
points); without it the robot rides the admissibility boundary and one step later finds no
admissible sample. When no sample is admissible anyway, the least-violating one (largest
``dist - v^2 / (2 b_v)``) is taken and ``StepInfo.no_admissible`` is set.

Line of sight (Sec. 3.1.5): the segment from the robot to the (sub)goal must be free on the known
map by the exact :func:`ghho_jax.geometry.segment_free` *and* every pair of consecutive points of
``los_samples`` evenly spaced ones on it (spacing ``s``), clearances ``c_k`` and ``c_k+1`` (known +
sensed + visible moving obstacles), must have ``(c_k + c_k+1 - s) / 2 >= radius``; clearance is
1-Lipschitz, so every point of the segment then clears the robot radius (up to the field's
sub-cell interpolation error). The first interval, from the robot, is not tested.

Speed (same decisions as the straightforward implementation, see ``eval/bench_dwa.py``)
------------------------------------------------------------------------------------
XLA on CPU runs ``sin``/``cos``/``atan2``/``fmod`` and ``argmax`` (a variadic reduce) as scalar
code, and a ``(..., 2)`` point layout with reductions over the last axis does not vectorise. So:
the rollout is factorised over the ``n_w`` axis (:func:`rollout_grid`, vectorised
:func:`sincos`, prefix sums as one small matrix product); clearance queries take separate x/y
arrays (:mod:`ghho_jax.dwa.world`, ``*_xy``); ``argmax`` is a max and a min reduction
(:func:`first_argmax`), the first unsafe rollout step a min reduction. On 36,000 random states
(3 worlds, 6 configurations) the chosen ``(v, w)`` equalled the previous implementation's in
99.4-100 % per configuration (100 % for the traditional variant). The differences were float32
rounding deciding ties by construction -- the outermost sector rays lie exactly on the fan edges
of the extreme ``w`` samples, now decided by ``costs.FAN_TOL`` -- and admissibility boundaries.
"""
from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from ghho_jax.dwa import costs
from ghho_jax.dwa.config import DWAConfig
from ghho_jax.dwa.world import (World, box_distance_xy, known_clearance_of, moving_distance_xy,
                                moving_reach_distance_xy, moving_state, static_clearance_xy,
                                to_grid, visible_moving, world_axes)
from ghho_jax.geometry import segment_free



UNSAFE_CODE = 1.0e4   # > any rollout length in steps and any gap (m); see _dwa_step


class StepInfo(NamedTuple):
    """What one control step decided and why (all jit-friendly arrays)."""

    v: Any                  # () chosen linear velocity
    w: Any                  # () chosen angular velocity
    score: Any              # () score of the chosen sample
    terms: Any              # dict name -> () normalised term of the chosen sample
    raw_terms: Any          # dict name -> () raw term of the chosen sample
    trajectory: Any         # (K + 1, 3) chosen rollout, starting at the current pose
    fan_radius: Any         # () Eq. (20), capped
    fan_axis: Any           # () current heading (axis of the continuity fan)
    fan_half_angle: Any     # () half-angle of the continuity fan (Eqs. (21)-(23))
    trap_run: Any           # () longest connected run of hit rays in the continuity fan
    dynamic_weighting: Any  # () bool: heading weight switched to trap_weight
    line_of_sight: Any      # () bool: clear segment to the (sub)goal
    attraction: Any         # () bool: target attraction term active
    n_admissible: Any       # () int
    no_admissible: Any      # () bool: braking fallback used
    candidates: Any         # (N, K, 2) all rollouts when config.record_candidates, else None
    candidate_admissible: Any  # (N,) or None
    candidate_score: Any    # (N,) or None


def first_argmax(x: Any) -> Any:
    """``jnp.argmax`` of a 1-D array (first index of the maximum) as a max and a min reduction:
    XLA's CPU argmax (a variadic reduce) was ~10x slower."""
    idx = jnp.arange(x.shape[-1], dtype=jnp.int32)
    return jnp.min(jnp.where(x == jnp.max(x, axis=-1, keepdims=True), idx, x.shape[-1]), axis=-1)


def window(config: DWAConfig, v_c: Any, w_c: Any) -> tuple[Any, Any]:
    """Eqs. (17)-(18): the dynamic window clipped to the limits, as the static sample grid.

    Returns ``(v, w)`` of shape ``(n_v * n_w,)`` (v-major)."""
    vs, ws = window_axes(config, v_c, w_c)
    nv, nw = config.samples
    return jnp.repeat(vs, nw), jnp.tile(ws, nv)


def window_axes(config: DWAConfig, v_c: Any, w_c: Any) -> tuple[Any, Any]:
    """The two axes of the sample grid: ``v`` (n_v,) and ``w`` (n_w,)."""
    nv, nw = config.samples
    v_lo = jnp.clip(v_c - config.brake_v * config.dt, config.v_min, config.v_max)
    v_hi = jnp.clip(v_c + config.acc_v * config.dt, config.v_min, config.v_max)
    w_lo = jnp.clip(w_c - config.brake_w * config.dt, -config.w_max, config.w_max)
    w_hi = jnp.clip(w_c + config.acc_w * config.dt, -config.w_max, config.w_max)
    sv = jnp.linspace(0.0, 1.0, nv)
    sw = jnp.linspace(0.0, 1.0, nw)
    return v_lo + (v_hi - v_lo) * sv, w_lo + (w_hi - w_lo) * sw


def sincos(x: Any) -> tuple[Any, Any]:
    """``(sin x, cos x)`` from elementwise arithmetic only (vectorised by XLA on CPU, where
    ``jnp.sin``/``jnp.cos`` are scalar calls of ~10 ns each): Cody-Waite reduction by ``pi/2``
    (three-part constant), then the Cephes ``sinf``/``cosf`` minimax polynomials on ``[-pi/4,
    pi/4]``. Absolute error ~1e-7 for ``|x|`` up to ~1e4 rad (the rollout uses ``|x| <= K dt
    w_max``)."""
    k = jnp.round(x * (2.0 / jnp.pi))
    r = x - k * 1.5703125
    r = r - k * 4.837512969970703125e-4
    r = r - k * 7.549789948768648e-8
    z = r * r
    sp = ((-1.9515295891e-4 * z + 8.3321608736e-3) * z - 1.6666654611e-1) * z * r + r
    cp = ((2.443315711809948e-5 * z - 1.388731625493765e-3) * z + 4.166664568298827e-2) * z * z \
        - 0.5 * z + 1.0
    q = jnp.mod(k.astype(jnp.int32), 4)
    sin = jnp.where(q == 0, sp, jnp.where(q == 1, cp, jnp.where(q == 2, -sp, -cp)))
    cos = jnp.where(q == 0, cp, jnp.where(q == 1, -sp, jnp.where(q == 2, -cp, sp)))
    return sin, cos


def rollout_sums(config: DWAConfig, pose: Any, vs: Any, ws: Any) -> tuple[Any, Any]:
    """Eqs. (14)-(16) over the horizon for the whole ``n_v x n_w`` grid (module docstring, "Speed").

    The heading before step ``j + 1``, ``theta_j = theta_0 + j w dt``, depends on ``w`` only, so
    the Euler rollout factorises: ``x_k = x_0 + v dt sum_{j<k} cos(theta_j)`` (same for ``y``).
    ``cos(theta_j) = cos(theta_0) cos(j w dt) - sin(theta_0) sin(j w dt)`` (angle addition, the
    small angles by :func:`sincos`) and the prefix sums over ``j`` (one small matrix product with
    a triangular matrix) are computed for the ``n_w`` angular velocities only: ``n_w x K`` work
    instead of ``N x K``, no sequential loop. The values equal the step-by-step Euler rollout up
    to float32 rounding (~1e-6 m). Returns the prefix sums ``cs`` (a pair, (n_w, K) each; the
    position after step ``k`` is start + ``v dt cs[.][w, k - 1]``, :func:`grid_points`) and the
    headings (n_w, K) after steps 1..K."""
    dt = config.dt
    k = config.n_steps
    th0 = pose[2]
    j = jnp.arange(k, dtype=jnp.float32)                     # steps taken before step j + 1
    phi = j[None, :] * (ws * dt)[:, None]                    # (n_w, K)
    sphi, cphi = sincos(phi)
    c0, s0 = jnp.cos(th0), jnp.sin(th0)
    c = c0 * cphi - s0 * sphi                                # cos(theta_j)
    s = s0 * cphi + c0 * sphi                                # sin(theta_j)
    tri = (jnp.arange(k)[:, None] <= jnp.arange(k)[None, :]).astype(jnp.float32)   # [j, k]: j <= k
    # one product of [c; s] concatenated along the n_w axis: stacked on a new leading axis the
    # result came out component-major under vmap and was transposed for every consumer; two
    # products recomputed the angles for each
    nw = ws.shape[0]
    both = jnp.dot(jnp.concatenate([c, s], axis=0), tri, precision=lax.Precision.HIGHEST)
    cs = (both[:nw], both[nw:])                                                    # (n_w, K) each
    ths = th0 + (j + 1.0)[None, :] * (ws * dt)[:, None]
    return cs, ths


def grid_points(pose: Any, vdt: Any, cs: Any) -> tuple[Any, Any]:
    """Rollout positions ``(n_v, n_w, K)`` from :func:`rollout_sums`' prefix sums ``cs`` and
    ``vdt = v dt`` (n_v,)."""
    return (pose[0] + vdt[:, None, None] * cs[0][None],
            pose[1] + vdt[:, None, None] * cs[1][None])


def rollout_grid(config: DWAConfig, pose: Any, vs: Any, ws: Any) -> tuple[Any, Any, Any]:
    """Eqs. (14)-(16) for the ``n_v x n_w`` grid: ``x, y`` (n_v, n_w, K) after steps 1..K and
    the headings (n_w, K) (:func:`rollout_sums`, :func:`grid_points`)."""
    cs, ths = rollout_sums(config, pose, vs, ws)
    x, y = grid_points(pose, vs * config.dt, cs)
    return x, y, ths


def rollout(config: DWAConfig, pose: Any, v: Any, w: Any) -> tuple[Any, Any]:
    """Eqs. (14)-(16) over the horizon for every sample: ``lax.scan`` over the K steps (reference
    form for arbitrary sample sets; :func:`dwa_step` uses :func:`rollout_grid`).

    Returns positions (N, K, 2) and headings (N, K) after steps 1..K."""
    dt = config.dt

    def step(carry, _):
        x, y, th = carry
        x = x + v * jnp.cos(th) * dt
        y = y + v * jnp.sin(th) * dt
        th = th + w * dt
        return (x, y, th), (x, y, th)

    init = (jnp.full_like(v, pose[0]), jnp.full_like(v, pose[1]), jnp.full_like(v, pose[2]))
    _, (xs, ys, ths) = lax.scan(step, init, None, length=config.n_steps)
    return jnp.stack([xs.T, ys.T], axis=-1), ths.T


def cast_rays(dist_fn: Any, origin: Any, angles: Any, max_range: Any, iters: int,
              hit_tol: float, cone: float) -> tuple[Any, Any]:
    """Sphere tracing of rays from ``origin`` at ``angles`` (R,) through the distance function
    ``dist_fn(x, y)`` (separate coordinate arrays); ``max_range`` and ``cone`` are scalars or
    per-ray (R,).

    A ray hits when the distance at its tip is within ``hit_tol + t * cone`` (cone tracing: each
    ray stands for a cone as wide as the ray spacing, so grazing rays converge within ``iters``).
    Rays that have not converged after ``iters`` steps count as no hit. Returns
    ``(distance (R,), hit within max_range (R,))``."""
    dx, dy = jnp.cos(angles), jnp.sin(angles)
    limit = max_range + 1.0

    def body(_, carry):
        t, hit = carry
        d = dist_fn(origin[0] + t * dx, origin[1] + t * dy)
        now = ~hit & (d <= hit_tol + t * cone)
        hit = hit | now
        t = jnp.where(hit, t, jnp.minimum(t + jnp.maximum(d, hit_tol), limit))
        return t, hit

    t0 = jnp.zeros(angles.shape, jnp.float32)
    t, hit = lax.fori_loop(0, iters, body, (t0, jnp.zeros(angles.shape, bool)))
    return t, hit & (t <= max_range)


def line_of_sight(config: DWAConfig, world: World, xy: Any, goal: Any, dist_fn: Any) -> Any:
    """Exact known-map segment test plus a radius check along the segment (module docstring).
    ``dist_fn(x, y)`` takes separate coordinate arrays."""
    free = segment_free(world.index, to_grid(world, xy), to_grid(world, goal), xp=jnp)
    n = config.los_samples
    s = jnp.linspace(0.0, 1.0, n)
    px = xy[0] + s * (goal - xy)[0]
    py = xy[1] + s * (goal - xy)[1]
    spacing = jnp.sqrt(jnp.sum((goal - xy) ** 2)) / (n - 1)
    # clearance is 1-Lipschitz: between two samples it is at least (c_k + c_k+1 - spacing) / 2.
    # The first interval, from the robot itself, is not tested: a robot standing at its radius
    # from a wall still sees a target away from the wall
    c = dist_fn(px, py)
    low = 0.5 * (c[:-1] + c[1:] - spacing)
    wide = jnp.all((low >= config.radius) | (jnp.arange(n - 1) == 0))
    return free & wide


def dwa_step(config: DWAConfig, world: World, robot_state: Any, subgoal: Any, t: Any,
             sensed: Any, trap_allowed: Any = True, v_cap: Any = None) -> tuple[Any, Any, StepInfo]:
    """One control step. ``robot_state`` = ``[x, y, theta, v, w]`` (m, rad, m/s, rad/s),
    ``subgoal`` (2,) m, ``t`` the time (s, for the moving obstacles), ``sensed`` (U,) bool mask of
    the unknown boxes the robot knows, ``trap_allowed`` () bool: False suspends the dynamic
    weighting (the episode's ``orbit_guard`` option), ``v_cap`` () m/s or None: samples faster are
    inadmissible, except the window's slowest (the controller's corner speed). Returns
    ``(v, w, StepInfo)``. Pure; jit with
    ``config`` static (it is a static pytree, so ``jax.jit(dwa_step)`` works directly). Called
    outside any trace (eagerly) it runs the cached :func:`jitted_step` instead of dispatching
    its few hundred operations one by one."""
    args = (world, robot_state, subgoal, t, sensed, trap_allowed, v_cap)
    if not any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves(args)):
        return jitted_step(config)(*args)
    return _dwa_step(config, *args)


def _dwa_step(config: DWAConfig, world: World, robot_state: Any, subgoal: Any, t: Any,
              sensed: Any, trap_allowed: Any = True, v_cap: Any = None) -> tuple[Any, Any, StepInfo]:
    robot_state = jnp.asarray(robot_state, jnp.float32)
    subgoal = jnp.asarray(subgoal, jnp.float32)
    t = jnp.asarray(t, jnp.float32)
    pose = robot_state[:3]
    v_c, w_c = robot_state[3], robot_state[4]
    xy, th = pose[:2], pose[2]
    cfg = config
    k_steps = cfg.n_steps
    nv, nw = cfg.samples

    # ---- obstacles as the robot knows them now
    seen = visible_moving(world, pose, t, cfg.sensor_range, cfg.sensor_fov, cfg.sense_moving)
    mpos, mvel = moving_state(world, t)

    def dist_now(px, py):
        return jnp.minimum(static_clearance_xy(world, px, py, sensed),
                           moving_distance_xy(world, px, py, mpos[:, 0], mpos[:, 1], seen))

    # ---- window and rollouts (Eqs. (14)-(18)), on the (n_v, n_w, K) grid
    vs, ws = window_axes(cfg, v_c, w_c)
    cs, gth = rollout_sums(cfg, pose, vs, ws)                            # 2 x (nw, K), (nw, K)
    n = nv * nw
    vdt = vs * cfg.dt

    def points(cs: Any, pose: Any, vdt: Any) -> tuple[Any, Any]:
        x, y = grid_points(pose, vdt, cs)
        return x.reshape(n, k_steps), y.reshape(n, k_steps)                # (N, K), v-major

    ks = jnp.arange(1, k_steps + 1, dtype=jnp.float32) * cfg.dt          # (K,)
    if cfg.moving_patrol:    # option (config docstring): where each disc is on its patrol
        pred = jax.vmap(lambda tk: moving_state(world, t + tk)[0], out_axes=1)(ks)   # (M, K, 2)
        pred_x, pred_y = pred[..., 0], pred[..., 1]
    else:
        pred_x = mpos[:, 0:1] + ks[None, :] * mvel[:, 0:1]               # (M, K)
        pred_y = mpos[:, 1:2] + ks[None, :] * mvel[:, 1:2]
    gx, gy = points(cs, pose, vdt)
    # the known-map lookup evaluates the points inside its index pass (world.known_clearance_of)
    c_known = known_clearance_of(world, points, cs, pose, vdt)           # (N, K), a buffer
    box_mask = sensed & world.box_valid
    c_static = jnp.minimum(c_known, box_distance_xy(gx, gy, world.boxes, box_mask))
    # option (config docstring): with moving_reach a disc that may turn back at any moment is
    # anywhere between its reversed and its forward prediction; moving_reverse alone checks the
    # two ends of that stretch
    two_ends = cfg.moving_reverse and not cfg.moving_reach and not cfg.moving_patrol
    reach = cfg.moving_reach and not cfg.moving_patrol
    if reach:
        c_moving = moving_reach_distance_xy(world, gx, gy, mpos, mvel, ks[None, :], seen)
    else:
        c_moving = moving_distance_xy(world, gx, gy, pred_x[:, None, :], pred_y[:, None, :], seen)
    if two_ends:
        # a moving obstacle may turn back at any time (the discs sweep back and forth): the
        # rollouts keep clear of its reversed prediction too
        rev_x = mpos[:, 0:1] - ks[None, :] * mvel[:, 0:1]
        rev_y = mpos[:, 1:2] - ks[None, :] * mvel[:, 1:2]
        c_moving = jnp.minimum(c_moving, moving_distance_xy(world, gx, gy, rev_x[:, None, :],
                                                            rev_y[:, None, :], seen))
    # option (config docstring): the constant-velocity prediction is wrong where a disc turns
    # back or is seen late, so its footprint grows with the prediction time (None: no op traced)
    margin_k = (cfg.moving_margin + cfg.moving_margin_rate * ks
                if cfg.moving_margin > 0 or cfg.moving_margin_rate > 0 else None)   # (K,)
    if margin_k is not None:
        c_moving = c_moving - margin_k[None, :]
    # Eq. (19)'s safety distance: a rollout point is unsafe within radius + safety_distance of an
    # obstacle; a robot already inside that band may turn or move out, not deeper. So may a robot
    # in contact (a disc pushed it there; a floor at the radius left it no move but turning in
    # place, for the rest of the episode), but a move then has to gain 1 mm over the clearance
    # now and over that of standing still one period on (the discs where they will be): the
    # runner's at-fault test compares the new pose with the old one at the new time, and a move
    # along the contact within float rounding of it would read as one that made it worse.
    keep = cfg.radius + cfg.safety_distance
    s_now = static_clearance_xy(world, xy[0], xy[1], sensed)
    c_now = jnp.minimum(s_now, moving_distance_xy(world, xy[0], xy[1], mpos[:, 0], mpos[:, 1],
                                                  seen))
    if cfg.moving_patrol:
        nxt_x, nxt_y = pred_x[:, 0], pred_y[:, 0]
    else:
        nxt_x, nxt_y = mpos[:, 0] + cfg.dt * mvel[:, 0], mpos[:, 1] + cfg.dt * mvel[:, 1]
    c_next = jnp.minimum(s_now, moving_distance_xy(world, xy[0], xy[1], nxt_x, nxt_y, seen))
    keep = jnp.where(c_now < cfg.radius + 1e-3, jnp.maximum(c_now, c_next) + 1e-3,
                     jnp.maximum(jnp.minimum(keep, c_now - 1e-3), cfg.radius))
    gap_k = jnp.minimum(c_static, c_moving) - keep                       # (N, K)
    pth = jnp.broadcast_to(gth[None], (nv, nw, k_steps)).reshape(n, k_steps)
    v, w = jnp.repeat(vs, nw), jnp.tile(ws, nv)
    # Eq. (19): distance travelled before the first unsafe rollout point. One reduction gives
    # both that step and the smallest gap: unsafe steps k are encoded as k - UNSAFE_CODE (exact in
    # float32), far below any gap, so the minimum is the first unsafe step when there is one and
    # the smallest gap otherwise. (Two reductions made XLA's CPU backend recompute the whole
    # clearance of every rollout point -- gather, interpolation, boxes, moving obstacles -- for
    # the second one.) A rollout with an unsafe point keeps that code as its ``gap``: the
    # clearance term clips it to 0, as it clipped the true (negative) minimum.
    code = jnp.where(gap_k < 0, jnp.arange(k_steps, dtype=jnp.float32) - UNSAFE_CODE, gap_k)
    gap = jnp.min(code, axis=1)
    any_unsafe = gap < -0.5 * UNSAFE_CODE
    first = jnp.where(any_unsafe, (gap + UNSAFE_CODE).astype(jnp.int32), k_steps)
    travelled = jnp.abs(v) * first.astype(jnp.float32) * cfg.dt
    # the end gap recomputed at the end points from the known clearance's last column (the same
    # values as gap_k[:, -1]): with gap_k read by this slice as well as by the reduction, XLA kept
    # the per-obstacle distances of every rollout point as separate buffers instead of fusing
    # them into the reduction
    end_x, end_y = gx[:, -1], gy[:, -1]
    if reach:
        end_moving = moving_reach_distance_xy(world, end_x, end_y, mpos, mvel, ks[-1], seen)
    else:
        end_moving = moving_distance_xy(world, end_x, end_y, pred_x[:, -1:], pred_y[:, -1:], seen)
    if two_ends:
        end_moving = jnp.minimum(end_moving, moving_distance_xy(world, end_x, end_y, rev_x[:, -1:],
                                                                rev_y[:, -1:], seen))
    if margin_k is not None:
        end_moving = end_moving - margin_k[-1]
    end_gap = jnp.minimum(
        jnp.minimum(c_known[:, -1], box_distance_xy(end_x, end_y, world.boxes, box_mask)),
        end_moving) - keep
    dist = jnp.where(first < k_steps, travelled, travelled + jnp.maximum(end_gap, 0.0))
    dist = jnp.maximum(dist - cfg.brake_margin_steps * jnp.abs(v) * cfg.dt, 0.0)
    slack = dist - v * v / (2.0 * cfg.brake_v)            # >= 0 <=> v <= sqrt(2 dist b_v)
    if cfg.admissible_omega:
        slack = jnp.minimum(slack, dist - w * w / (2.0 * cfg.brake_w))
    ok = slack >= 0
    if cfg.wheel_track > 0:       # V_s of a differential drive (config docstring)
        ok = ok & (jnp.abs(v) + 0.5 * cfg.wheel_track * jnp.abs(w) <= cfg.wheel_speed_max + 1e-6)
    d_target = jnp.sqrt(jnp.sum((subgoal - xy) ** 2))
    # |heading error| to the target, for the navigation fixes that need it
    target_err = jnp.abs(costs.wrap(jnp.arctan2(subgoal[1] - xy[1], subgoal[0] - xy[0]) - th))
    if cfg.turn_speed_limit:
        # navigation fix (config docstring): the circle tangent to the heading through the target
        # has radius d / (2 sin|e|); a robot faster than w_max times that radius circles the
        # target. Samples above the cap are inadmissible, except the slowest of the window.
        sin_e = jnp.where(target_err > jnp.pi / 2, 1.0, jnp.sin(target_err))
        radius = d_target / (2.0 * jnp.maximum(sin_e, 1e-6))
        v_turn = cfg.w_max * radius
        if cfg.wheel_track > 0:   # at speed v the wheels leave |w| <= (wheel_speed_max - v) / (L/2)
            v_turn = jnp.minimum(v_turn, cfg.wheel_speed_max * radius
                                 / (radius + 0.5 * cfg.wheel_track))
        ok = ok & (v <= jnp.maximum(v_turn, vs[0]) + 1e-6)
    if v_cap is not None:
        ok = ok & (v <= jnp.maximum(v_cap, vs[0]) + 1e-6)
    cands = costs.Candidates(v=v, w=w, end_x=gx[:, -1], end_y=gy[:, -1], end_theta=pth[:, -1],
                             gap=gap, admissible=ok)

    # ---- sector rays (Eqs. (20)-(25)) and the continuity fan (Sec. 3.1.4): both ray sets are
    # sphere-traced in one loop (one pass of clearance lookups per iteration for all rays)
    zero = jnp.zeros((), jnp.float32)
    fan_r = jnp.minimum(d_target, cfg.sector_max_range)
    trap_half = costs.fan_half_angle(w_c, cfg.trap_min_half_angle, cfg.sector_tau)
    sets = []
    if cfg.use_sector:
        r_s = cfg.sector_rays
        span = cfg.sector_span
        ray_angle = th + w_c * cfg.horizon + jnp.linspace(-span, span, r_s)
        sets.append((ray_angle, fan_r, jnp.sin(span / (r_s - 1))))
    if cfg.use_dynamic_weighting:
        r_c = cfg.trap_rays
        trap_r = jnp.minimum(d_target, cfg.trap_max_range)
        ang = th + trap_half * jnp.linspace(-1.0, 1.0, r_c)
        sets.append((ang, trap_r, jnp.sin(trap_half / (r_c - 1))))
    if sets:
        all_d, all_hit = cast_rays(
            dist_now, xy, jnp.concatenate([a for a, _, _ in sets]),
            jnp.concatenate([jnp.full(a.shape, r) for a, r, _ in sets]), cfg.ray_iters,
            cfg.ray_hit_tol, jnp.concatenate([jnp.full(a.shape, c) for a, _, c in sets]))
    if cfg.use_sector:
        ray_dist, ray_hit = all_d[:r_s], all_hit[:r_s]
    else:
        ray_angle = ray_dist = jnp.zeros((1,), jnp.float32)
        ray_hit = jnp.zeros((1,), bool)
    if cfg.use_dynamic_weighting:
        td, thit = all_d[-r_c:], all_hit[-r_c:]
        hx = xy[0] + td * jnp.cos(ang)
        hy = xy[1] + td * jnp.sin(ang)
        if cfg.trap_ignore_border:
            # navigation fix: a ray stopped by the map's border is no hit (the border is not an
            # obstacle between the robot and its target; it made every fan along it "continuous")
            hs, ws_ = world.field.shape[-2:]
            bgx = (hx - world.origin[0]) / world.resolution
            bgy = (hy - world.origin[1]) / world.resolution
            bd = jnp.minimum(jnp.minimum(bgx, ws_ / world.spc - bgx),
                             jnp.minimum(bgy, hs / world.spc - bgy)) * world.resolution
            thit = thit & (bd > 2.0 * cfg.ray_hit_tol + td * jnp.sin(trap_half / (r_c - 1)))
        mx, my = 0.5 * (hx[:-1] + hx[1:]), 0.5 * (hy[:-1] + hy[1:])
        chord = jnp.sqrt((hx[1:] - hx[:-1]) ** 2 + (hy[1:] - hy[:-1]) ** 2)
        connected = dist_now(mx, my) < jnp.maximum(cfg.radius, cfg.trap_connect_ratio * chord)
        trapped, trap_run = costs.continuous_obstacle(
            thit, connected, cfg.trap_min_run)
        if cfg.trap_full_fan:
            # navigation fix: continuous only when one connected run spans the whole fan (no way
            # around it inside the fan); a block narrower than the fan is left to the rollouts
            trapped = trapped & (trap_run >= r_c)
    else:
        trapped, trap_run = jnp.zeros((), bool), jnp.zeros((), jnp.int32)

    # ---- line of sight and weights (Secs. 3.1.4-3.1.5)
    if cfg.use_attraction:
        los = line_of_sight(cfg, world, xy, subgoal, dist_now)
    else:
        los = jnp.zeros((), bool)
    attract = los if cfg.use_attraction else jnp.zeros((), bool)
    dyn = trapped & ~attract & trap_allowed
    weights = {"heading": jnp.where(dyn, cfg.trap_weight, cfg.alpha), "clearance": cfg.beta,
               "velocity": cfg.gamma, "sector": cfg.epsilon,
               "attraction": jnp.where(attract, cfg.attraction_weight, 0.0)}
    ctx = costs.Context(pose=pose, goal=subgoal, d_target=d_target, ray_angle=ray_angle,
                        ray_dist=ray_dist, ray_hit=ray_hit)
    score, norm, raw = costs.evaluate(cands, ctx, cfg, weights)

    # ---- choice (or braking when nothing is admissible)
    best = first_argmax(score)
    n_adm = jnp.sum(ok)
    none = n_adm == 0
    best = jnp.where(none, first_argmax(slack), best)    # fallback: the least-violating sample
    v_out, w_out = v[best], w[best]
    traj = jnp.concatenate([pose[None, :], jnp.stack([gx[best], gy[best], pth[best]], axis=-1)],
                           axis=0)
    info = StepInfo(
        v=v_out, w=w_out, score=jnp.where(none, -jnp.inf, score[best]),
        terms={k: a[best] for k, a in norm.items()}, raw_terms={k: a[best] for k, a in raw.items()},
        trajectory=traj, fan_radius=fan_r, fan_axis=th, fan_half_angle=trap_half + zero,
        trap_run=trap_run, dynamic_weighting=dyn, line_of_sight=los, attraction=attract,
        n_admissible=n_adm, no_admissible=none,
        candidates=jnp.stack([gx, gy], axis=-1) if cfg.record_candidates else None,
        candidate_admissible=ok if cfg.record_candidates else None,
        candidate_score=score if cfg.record_candidates else None,
    )
    return v_out, w_out, info


@functools.lru_cache(maxsize=64)
def jitted_step(config: DWAConfig) -> Any:
    """``jax.jit`` of :func:`dwa_step` for one configuration (cached by the hashable config)."""
    return jax.jit(functools.partial(_dwa_step, config))


@functools.lru_cache(maxsize=64)
def batched_step(config: DWAConfig, world_batched: bool = False) -> Any:
    """``jit(vmap(dwa_step))`` over robots (and worlds when ``world_batched``), cached."""
    fn = functools.partial(_dwa_step, config)
    axes = world_axes("batched" if world_batched else "shared")
    return jax.jit(jax.vmap(fn, in_axes=(axes, 0, 0, 0, 0)))
