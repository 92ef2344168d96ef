"""DWA evaluation terms: each a small pure function of the candidate set, composable and ablatable.

The score of candidate ``i`` (maximised; Table 8 weights) is

    G_i = alpha' * heading_i + beta * clearance_i + gamma * velocity_i
          - epsilon * sector_i + zeta' * attraction_i

where every term is first *normalised over the admissible samples*. ``alpha'`` is ``alpha``, or
``trap_weight`` (negative) while the dynamic weighting is active (Sec. 3.1.4); ``zeta'`` is
``attraction_weight`` while the target attraction is active (Sec. 3.1.5), else 0. A term is
ablated by its config switch (``use_sector`` ...) or by a zero weight.

Raw terms (per candidate; rollout end pose ``p_T, theta_T``)
-----------------------------------------------------------
* ``heading``: ``pi - |angle between theta_T and the bearing from p_T to the (sub)goal|``
  (classic DWA "180 - angle").
* ``clearance``: the smallest gap (clearance minus robot radius, m) along the rollout, clipped to
  ``[0, clearance_cap]``.
* ``velocity``: ``v``.
* ``sector``: the mean Gaussian repulsion (Eq. (26)) ``k exp(-(d - d0)^2 / (2 delta^2))`` of the
  obstacle points inside the candidate's fan. The fan (Eqs. (20)-(23)) has its apex at the robot's
  **current** position, radius ``d_target`` (Eq. (20), capped by ``sector_max_range``), axis the
  candidate's **rollout-end heading** ``theta_T`` and half-angle ``max(|w| tau / 2,
  sector_min_half_angle)`` (Eq. (21): ``dtheta = w``; the minimum keeps the fan non-empty at
  ``w = 0``). With the axis at the current heading (Eqs. (22)-(23) read literally) every
  candidate would share the same fan for ``+w`` and ``-w`` and the term could not steer.
  Obstacle points are the first hits of ``sector_rays`` rays cast once per control step from
  the robot (sphere tracing on the known + sensed clearance and the visible moving obstacles);
  ``d`` is the hit distance (Eq. (24)), ``a`` the ray angle (Eq. (25)); a ray on the fan edge
  (within ``FAN_TOL`` = 1e-5 rad; the outermost rays lie exactly on the edges of the extreme
  samples' fans) is inside. Rays that hit nothing
  within the fan radius contribute 0, so the term is the fan's obstacle *density*.
* ``attraction``: ``d_ref - |goal - p_T|`` with ``d_ref = d_target + v_max T`` (>= 0): how close
  the rollout ends to the (sub)goal.

Normalisation
-------------
Classic DWA: ``x_i / sum_j x_j`` over the admissible samples (0 if the sum is 0). The **sector**
term is divided by its largest possible sum ``N_adm * k`` instead of its actual sum, so that it
keeps the Gaussian's distance scale: sum-normalising would blow a 1e-6 repulsion from an obstacle
20 m away up to full strength.

Continuous obstacles (dynamic weighting, Sec. 3.1.4)
----------------------------------------------------
``trap_rays`` rays are cast across the *current* fan (apex the robot, axis the current heading,
half-angle ``max(|w_c| tau / 2, trap_min_half_angle)``, radius ``d_target`` capped by
``trap_max_range``). Two neighbouring rays are *connected* when both hit within the radius and the
midpoint of their two hit points has clearance below ``max(radius, trap_connect_ratio * chord)``
(ratio 0.4): the midpoint of a chord along one straight wall has clearance 0, across a right-angle
inner corner at most ~0.35 chord, across the gap between two separate obstacles ~0.5 chord. An
obstacle is **continuous** when a run of at least ``trap_min_run`` consecutive rays is pairwise
connected (so a wall or the inside of a U counts, two posts with a gap the robot fits through do
not); ``trap_full_fan`` (the planner) asks the run to span the whole fan.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

TERMS = ("heading", "clearance", "velocity", "sector", "attraction")
FAN_TOL = 1e-5    # rad: rays on a fan edge (ties by construction) count as inside ("<=")


class Candidates(NamedTuple):
    """The rolled-out samples of one control step (N samples, K rollout steps)."""

    v: Any           # (N,)
    w: Any           # (N,)
    end_x: Any       # (N,) rollout end position after K steps (m)
    end_y: Any       # (N,)
    end_theta: Any   # (N,) rollout end heading
    gap: Any         # (N,) min(clearance - radius) along the rollout (m); any value < 0 when a
    #                  point is unsafe (planner: the first unsafe step's code)
    admissible: Any  # (N,) bool, Eq. (19)


class Context(NamedTuple):
    """Per-step quantities shared by the terms."""

    pose: Any        # (3,) current x, y, theta
    goal: Any        # (2,) the (sub)goal
    d_target: Any    # () Eq. (20)
    ray_angle: Any   # (R,) absolute angles of the sector rays
    ray_dist: Any    # (R,) hit distance (m)
    ray_hit: Any     # (R,) bool: hit within the fan radius


def wrap(a: Any) -> Any:
    """Angle to ``[-pi, pi)``: ``a - 2 pi floor((a + pi) / (2 pi))`` (vectorised arithmetic; XLA's
    CPU ``fmod`` behind ``jnp.mod`` is a scalar call). Equal to ``mod(a + pi, 2 pi) - pi`` up to
    float32 rounding."""
    return a - (2 * jnp.pi) * jnp.floor((a + jnp.pi) * (1.0 / (2 * jnp.pi)))


def atan2(y: Any, x: Any) -> Any:
    """``arctan2(y, x)`` from elementwise arithmetic only (XLA's CPU ``atan2`` is a scalar call,
    ~12 ns each): octant reduction to ``t = min/max`` of ``|x|, |y|`` in ``[0, 1]``, a further
    reduction by ``tan(pi/8)``, then the Cephes ``atanf`` minimax polynomial. Absolute error
    ~2e-7 rad; ``atan2(0, 0)`` = 0 as for ``jnp.arctan2`` (signed zeros aside)."""
    ax, ay = jnp.abs(x), jnp.abs(y)
    hi = jnp.maximum(ax, ay)
    t = jnp.minimum(ax, ay) / jnp.where(hi > 0, hi, 1.0)
    big = t > 0.41421356237309503                       # tan(pi/8)
    t = jnp.where(big, (t - 1.0) / (t + 1.0), t)
    z = t * t
    a = (((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z
         - 3.33329491539e-1) * z * t + t
    a = jnp.where(big, a + jnp.pi / 4, a)
    a = jnp.where(ay > ax, jnp.pi / 2 - a, a)
    a = jnp.where(x < 0, jnp.pi - a, a)
    return jnp.where(y < 0, -a, a)


# --------------------------------------------------------------------------- raw terms
def heading(c: Candidates, ctx: Context, cfg: Any) -> Any:
    bearing = atan2(ctx.goal[1] - c.end_y, ctx.goal[0] - c.end_x)
    return jnp.pi - jnp.abs(wrap(bearing - c.end_theta))


def clearance(c: Candidates, ctx: Context, cfg: Any) -> Any:
    return jnp.clip(c.gap, 0.0, cfg.clearance_cap)


def velocity(c: Candidates, ctx: Context, cfg: Any) -> Any:
    return c.v


def repulsion(d: Any, cfg: Any) -> Any:
    """Eq. (26): ``k exp(-(d - d0)^2 / (2 delta^2))``."""
    return cfg.sector_k * jnp.exp(-((d - cfg.sector_d0) ** 2) / (2.0 * cfg.sector_delta ** 2))


def fan_half_angle(w: Any, min_half: float, tau: float) -> Any:
    """Eqs. (21)-(23): half of ``dtheta = |w| tau``, at least ``min_half``."""
    return jnp.maximum(jnp.abs(w) * tau / 2.0, min_half)


def sector(c: Candidates, ctx: Context, cfg: Any) -> Any:
    axis = c.end_theta
    half = fan_half_angle(c.w, cfg.sector_min_half_angle, cfg.sector_tau)
    # + FAN_TOL: the outermost rays lie exactly on the fan edges of the extreme samples (the ray
    # band is built that way, see DWAConfig.sector_span); without it float32 rounding decided
    # whether they counted, and any rewrite of the arithmetic flipped those ties
    inside = jnp.abs(wrap(ctx.ray_angle[None, :] - axis[:, None])) <= half[:, None] + FAN_TOL
    force = jnp.where(ctx.ray_hit, repulsion(ctx.ray_dist, cfg), 0.0)                   # (R,)
    n_in = jnp.maximum(jnp.sum(inside, axis=1), 1)
    return jnp.sum(jnp.where(inside, force[None, :], 0.0), axis=1) / n_in


def attraction(c: Candidates, ctx: Context, cfg: Any) -> Any:
    d_end = jnp.sqrt((ctx.goal[0] - c.end_x) ** 2 + (ctx.goal[1] - c.end_y) ** 2)
    return jnp.maximum(ctx.d_target + cfg.v_max * cfg.horizon - d_end, 0.0)


RAW = {"heading": heading, "clearance": clearance, "velocity": velocity, "sector": sector,
       "attraction": attraction}


# --------------------------------------------------------------------------- normalisation
def normalise(x: Any, mask: Any) -> Any:
    """``x_i / sum`` over the admissible samples ``mask`` (0 where the sum is 0)."""
    total = jnp.sum(jnp.where(mask, x, 0.0))
    return jnp.where(total > 0, x / jnp.where(total > 0, total, 1.0), 0.0)


def normalise_sector(x: Any, mask: Any, k: float) -> Any:
    """The sector term over its largest possible sum (module docstring)."""
    return x / (jnp.maximum(jnp.sum(mask), 1) * k)


def active_terms(cfg: Any) -> tuple[str, ...]:
    """The terms this configuration evaluates (static)."""
    names = ["heading", "clearance", "velocity"]
    if cfg.use_sector:
        names.append("sector")
    if cfg.use_attraction:
        names.append("attraction")
    return tuple(names)


def evaluate(c: Candidates, ctx: Context, cfg: Any, weights: dict[str, Any]
             ) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    """Score every candidate. ``weights`` maps term name -> signed weight (traced values allowed;
    the sector weight enters with a minus sign: it is a cost). Returns ``(score, normalised terms,
    raw terms)``; inadmissible samples score ``-inf``."""
    raw, norm = {}, {}
    score = jnp.zeros_like(c.v)
    for name in active_terms(cfg):
        r = RAW[name](c, ctx, cfg)
        if name == "sector":
            n = normalise_sector(r, c.admissible, cfg.sector_k)
            score = score - weights[name] * n
        else:
            n = normalise(r, c.admissible)
            score = score + weights[name] * n
        raw[name], norm[name] = r, n
    return jnp.where(c.admissible, score, -jnp.inf), norm, raw


# --------------------------------------------------------------------------- continuous obstacles
def longest_run(mask: Any) -> Any:
    """Length of the longest run of True in a 1-D bool array (static length, unrolled)."""
    best = jnp.zeros((), jnp.int32)
    cur = jnp.zeros((), jnp.int32)
    for i in range(mask.shape[0]):
        cur = jnp.where(mask[i], cur + 1, 0)
        best = jnp.maximum(best, cur)
    return best


def continuous_obstacle(hit: Any, connected: Any, min_run: int) -> tuple[Any, Any]:
    """Continuity test of Sec. 3.1.4 on the rays of the current fan: ``hit`` (R,) rays that hit
    within the fan radius, ``connected`` (R-1,) neighbouring hit points joined (module
    docstring). A *run* is a maximal chain of consecutive connected hits (a lone hit is a run of
    1); continuous iff the longest run has at least ``min_run`` rays. Returns ``(continuous,
    longest run length)``."""
    link = connected & hit[:-1] & hit[1:]
    run = jnp.where(jnp.any(hit), longest_run(link) + 1, 0)
    return run >= min_run, run
