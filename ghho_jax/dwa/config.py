"""Configuration of the DWA local planner: robot profiles, the Table 8 weights, the values the paper
leaves unset. A :class:`DWAConfig` is a frozen dataclass registered as a static pytree, so one
compiled step is cached per configuration; build it with :func:`default_config` plus overrides
by name (validated: :class:`~ghho_jax.errors.InputError` before anything compiles).

Profiles
--------
``paper`` (default) -- Table 9: v_max 1.5 m/s, w_max 20 deg/s, accelerations 0.2 m/s^2 and
50 deg/s^2, resolutions 0.02 m/s and 1 deg/s, dt 0.1 s, prediction 3 s; radius 0.3 m (the paper
gives none). ``qbot2e`` -- the QBot 2e's Kobuki base: radius 0.176 m, 0.7 m/s, 180 deg/s,
0.5 m/s^2 and 3.5 rad/s^2 (the Kobuki driver's limiter), resolutions 0.01 m/s and 2 deg/s,
prediction 2 s, and the wheel limit: each wheel's rim at most 0.7 m/s, 0.23 m apart (the
Kobuki driver; ``models/qbot2e.xml`` clips its wheel servos there). Decelerations equal
accelerations; v_min = 0.

Velocity space (Eq. (17)'s V_s): ``[v_min, v_max] x [-w_max, w_max]``, and for a robot with a
``wheel_track`` the pairs its wheels can drive, ``|v| + |w| wheel_track / 2 <=
wheel_speed_max`` (a differential drive turns at top speed only by slowing down: the QBot 2e
turns at 180 deg/s only below 0.34 m/s). Samples outside it are inadmissible.

Samples (Eqs. (17)-(18)): the dynamic window intersected with the limits, sampled on a static
``n_v x n_w`` grid spanning it (``n = round(window / resolution) + 1`` unless set).

Values the paper leaves unset (our choices)
-------------------------------------------
* Sector field, Eq. (26): gain ``sector_k`` 1, ``sector_d0`` = radius, ``sector_delta`` 4 m
  (paper; 0.6 m QBot): obstacles start to count ~2 delta away (the Fig. 6 wall world turns ~4 m
  earlier than the traditional DWA). Fan half-angle ``max(|w| sector_tau / 2, 10 deg)``,
  ``sector_tau`` 1 s (Eq. (21) reads ``dtheta = w``).
* Dynamic weighting, Sec. 3.1.4: ``trap_rays`` 11 rays across the current fan (half-angle at least
  25 deg, radius ``d_target`` capped at ``trap_max_range`` 15 m / 5 m); neighbouring hits are
  joined when their midpoint is closer to an obstacle than ``trap_connect_ratio`` x their chord.
  "Continuous obstacles that could lead to local optima" is read as one joined run spanning the
  whole fan (``trap_full_fan``: a block narrower than the fan has a way round inside it) with
  rays stopped by the map border not counting (``trap_ignore_border``); while it holds the
  heading weight is ``trap_weight`` -0.2 (-4 alpha: -alpha was too weak for the Fig. 7 U).
* Target attraction, Sec. 3.1.5: ``attraction_weight`` 0.3 on the distance to the target while
  the straight segment to it is clear (``los_samples`` points, 1-Lipschitz bound).
* Safety constraint, Sec. 3.1.2 (3): the robot keeps ``safety_distance`` beyond its radius
  (a robot pushed inside that band may turn or move out, not deeper); Eq. (19)'s braking bound
  with ``brake_margin_steps`` control periods of margin. ``admissible_omega`` also bounds |w| by
  Eq. (19) (dimensionally loose; turning on the spot never moves a disc robot's footprint, and
  the bound left a robot beside a wall unable to turn away: off in navigation).
* ``turn_speed_limit``: samples faster than ``w_max d / (2 sin|e|)`` (d, e: distance and heading
  error to the target) are inadmissible, but the window's slowest: the robot slows down for a
  target inside its turning circle.
* Moving obstacles are sensed within ``sensor_range`` (5 m, 360 deg) and predicted at constant
  velocity; ``moving_reverse`` also keeps the rollouts clear of the reversed prediction (the
  discs sweep back and forth); ``moving_reach`` (beyond the paper) keeps them clear of the whole
  stretch between the reversed and the forward prediction, where a disc that turns back during
  the rollout is (``moving_reverse`` checks the two ends only); ``moving_margin`` +
  ``moving_margin_rate`` t grow their footprint. ``moving_patrol`` (beyond the paper, off by
  default) instead predicts each sensed disc on its patrol: back and forth between the two ends
  of its segment, where it really is at every rollout time. It assumes the robot knows each
  disc's segment (as the replanner's ``avoid_discs`` does), not only its position and velocity;
  ``moving_reverse`` and ``moving_reach`` are then not needed (the prediction is exact).
* Clearance term capped at ``clearance_cap`` (1.5 m / 0.5 m). Key points are reached within
  ``subgoal_radius`` (1 m / 0.3 m), the goal within ``goal_tolerance`` (0.5 m / 0.15 m).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax

from ghho_jax.errors import InputError, check_number

PROFILES = ("paper", "qbot2e")
VARIANTS = ("improved", "traditional")


@dataclasses.dataclass(frozen=True)
class DWAConfig:
    """All DWA parameters (SI units: m, s, rad). Frozen, hashable, a static pytree node."""

    # ---- robot (Table 9 for "paper")
    profile: str = "paper"
    radius: float = 0.3
    v_min: float = 0.0
    v_max: float = 1.5
    w_max: float = math.radians(20.0)
    acc_v: float = 0.2
    acc_w: float = math.radians(50.0)
    brake_v: float = 0.2
    brake_w: float = math.radians(50.0)
    wheel_track: float = 0.0            # m between the drive wheels; 0: no wheel-speed limit
    wheel_speed_max: float = math.inf   # m/s at each wheel's rim
    v_res: float = 0.02
    w_res: float = math.radians(1.0)
    dt: float = 0.1
    horizon: float = 3.0
    n_v: int = 0          # 0: derived from v_res (see module docstring)
    n_w: int = 0          # 0: derived from w_res
    # ---- Table 8 weights (score = alpha*heading + beta*clearance + gamma*velocity - eps*sector)
    alpha: float = 0.05
    beta: float = 0.1
    gamma: float = 0.3
    epsilon: float = 0.2
    # ---- variant switches (the three improvements of Sec. 3.1.3-3.1.5)
    variant: str = "improved"
    use_sector: bool = True
    use_dynamic_weighting: bool = True
    use_attraction: bool = True
    # ---- admissibility (Eq. (19)) and the safety distance (Sec. 3.1.2 (3))
    admissible_omega: bool = True
    safety_distance: float = 0.0
    brake_margin_steps: float = 2.0
    turn_speed_limit: bool = False
    clearance_cap: float = 1.5
    # ---- sector potential field, Eqs. (20)-(26)
    sector_k: float = 1.0
    sector_d0: float = 0.3
    sector_delta: float = 4.0
    sector_tau: float = 1.0
    sector_min_half_angle: float = math.radians(10.0)
    sector_rays: int = 32
    sector_max_range: float = math.inf
    ray_iters: int = 16
    ray_hit_tol: float = 0.02
    # ---- dynamic weighting (Sec. 3.1.4)
    trap_rays: int = 11
    trap_min_run: int = 3
    trap_min_half_angle: float = math.radians(25.0)
    trap_max_range: float = 15.0
    trap_weight: float = -0.2
    trap_connect_ratio: float = 0.4
    trap_full_fan: bool = False
    trap_ignore_border: bool = False
    # ---- target attraction (Sec. 3.1.5)
    attraction_weight: float = 0.3
    los_samples: int = 48
    # ---- sensing and moving obstacles
    sensor_range: float = 5.0
    sensor_fov: float = 2 * math.pi
    sense_moving: bool = True
    moving_margin: float = 0.0
    moving_margin_rate: float = 0.0
    moving_reverse: bool = False
    moving_reach: bool = False
    moving_patrol: bool = False
    # ---- targets (read by the controller)
    subgoal_radius: float = 1.0
    goal_tolerance: float = 0.5
    # ---- recording
    record_candidates: bool = False

    # ------------------------------------------------------------------ derived (static) values
    @property
    def n_steps(self) -> int:
        """Rollout steps over the prediction period."""
        return max(int(round(self.horizon / self.dt)), 1)

    @property
    def samples(self) -> tuple[int, int]:
        """Static sample grid (n_v, n_w)."""
        nv = self.n_v or int(round((self.acc_v + self.brake_v) * self.dt / self.v_res)) + 1
        nw = self.n_w or int(round((self.acc_w + self.brake_w) * self.dt / self.w_res)) + 1
        return nv, nw

    @property
    def n_samples(self) -> int:
        nv, nw = self.samples
        return nv * nw

    @property
    def sector_span(self) -> float:
        """Half-width of the angular band (around the current heading + w_c T) the sector rays
        cover: every candidate fan lies inside it."""
        dw = max(self.acc_w, self.brake_w) * self.dt * self.horizon
        half = max(self.w_max * self.sector_tau / 2, self.sector_min_half_angle)
        return min(math.pi, dw + half)

    def replace(self, **overrides: Any) -> "DWAConfig":
        return with_overrides(self, **overrides)

    # ------------------------------------------------------------------ validation
    def validate(self) -> "DWAConfig":
        if self.profile not in PROFILES:
            raise InputError("profile", self.profile, f"choose from {PROFILES}")
        if self.variant not in VARIANTS:
            raise InputError("variant", self.variant, f"choose from {VARIANTS}")
        for f in ("radius", "v_max", "w_max", "acc_v", "acc_w", "brake_v", "brake_w", "v_res",
                  "w_res", "dt", "horizon", "sector_k", "sector_delta", "sector_tau",
                  "sensor_range", "sensor_fov", "subgoal_radius", "goal_tolerance", "clearance_cap"):
            check_number(f, getattr(self, f), positive=True)
        for f in ("v_min", "safety_distance", "brake_margin_steps", "trap_connect_ratio",
                  "sector_min_half_angle", "trap_min_half_angle", "ray_hit_tol", "sector_d0",
                  "moving_margin", "moving_margin_rate", "wheel_track"):
            check_number(f, getattr(self, f), nonnegative=True)
        for f in ("alpha", "beta", "gamma", "epsilon", "attraction_weight", "trap_weight"):
            check_number(f, getattr(self, f))
        for f in ("sector_max_range", "trap_max_range", "wheel_speed_max"):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and v > 0):
                raise InputError(f, v, "must be > 0 (inf allowed)")
        for f in ("use_sector", "use_dynamic_weighting", "use_attraction", "admissible_omega",
                  "turn_speed_limit", "trap_full_fan", "trap_ignore_border", "sense_moving",
                  "moving_reverse", "moving_reach", "moving_patrol", "record_candidates"):
            if not isinstance(getattr(self, f), bool):
                raise InputError(f, getattr(self, f), "must be true or false")
        if not self.v_min < self.v_max:
            raise InputError("v_min", self.v_min, f"must be < v_max={self.v_max}")
        if self.horizon < self.dt:
            raise InputError("horizon", self.horizon, f"must be >= dt={self.dt}")
        for f, lo in (("n_v", 0), ("n_w", 0), ("sector_rays", 3), ("ray_iters", 1),
                      ("trap_rays", 2), ("trap_min_run", 1), ("los_samples", 2)):
            check_number(f, getattr(self, f), integer=True, minimum=lo)
        if self.trap_min_run > self.trap_rays:
            raise InputError("trap_min_run", self.trap_min_run,
                             f"must be <= trap_rays={self.trap_rays}")
        nv, nw = self.samples
        if nv < 2:
            raise InputError("n_v", nv, "the window holds < 2 linear-velocity samples "
                             "(acc * dt smaller than v_res, or n_v < 2): no way to change speed")
        if nw < 2:
            raise InputError("n_w", nw, "the window holds < 2 angular-velocity samples "
                             "(acc * dt smaller than w_res, or n_w < 2)")
        if self.v_res > self.v_max - self.v_min:
            raise InputError("v_res", self.v_res, "larger than the velocity range")
        return self


jax.tree_util.register_static(DWAConfig)

_PROFILE_VALUES: dict[str, dict[str, Any]] = {
    "paper": {},
    "qbot2e": dict(
        profile="qbot2e", radius=0.176, v_min=0.0, v_max=0.7, w_max=math.radians(180.0),
        acc_v=0.5, acc_w=3.5, brake_v=0.5, brake_w=3.5, wheel_track=0.23, wheel_speed_max=0.7,
        v_res=0.01, w_res=math.radians(2.0),
        dt=0.1, horizon=2.0, sector_d0=0.176, sector_delta=0.6, clearance_cap=0.5,
        subgoal_radius=0.3, goal_tolerance=0.15, sensor_range=5.0, trap_max_range=5.0),
}

_TRADITIONAL = dict(use_sector=False, use_dynamic_weighting=False, use_attraction=False)
_FIELDS = {f.name for f in dataclasses.fields(DWAConfig)}


def with_overrides(config: DWAConfig, **overrides: Any) -> DWAConfig:
    bad = sorted(set(overrides) - _FIELDS)
    if bad:
        raise InputError("override", bad[0], f"unknown DWA config field; known: {sorted(_FIELDS)}")
    return dataclasses.replace(config, **overrides).validate()


def default_config(profile: str = "paper", variant: str = "improved", **overrides: Any) -> DWAConfig:
    """The configuration of ``profile`` ("paper" = Table 9, "qbot2e") and ``variant``
    ("improved" = all three improvements, "traditional" = classic three-term DWA), with field
    overrides (e.g. ``n_v=20, n_w=20``, ``use_attraction=False``). Validated (InputError)."""
    if profile not in _PROFILE_VALUES:
        raise InputError("profile", profile, f"choose from {PROFILES}")
    if variant not in VARIANTS:
        raise InputError("variant", variant, f"choose from {VARIANTS}")
    base = dict(_PROFILE_VALUES[profile])
    base["variant"] = variant
    if variant == "traditional":
        base.update(_TRADITIONAL)
    base.update(overrides)
    return with_overrides(DWAConfig(), **base)
