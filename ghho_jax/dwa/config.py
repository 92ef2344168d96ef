"""Configuration of the DWA local planner: robot profiles, Table 8 weights, the paper's unset values.

Everything here is a frozen, hashable dataclass registered with ``jax.tree_util.register_static``:
a :class:`DWAConfig` passes through ``jit``/``vmap`` as a static value, so one compiled function is
cached per configuration (and per array shape). Build one with :func:`default_config` and override
any field by name; :meth:`DWAConfig.validate` (called by :func:`default_config`) raises
:class:`~ghho_jax.errors.InputError` before anything is compiled.

Robot profiles
--------------
``paper`` (default) -- Table 9: ``v_max`` 1.5 m/s, ``w_max`` 20 deg/s, linear acceleration
0.2 m/s^2, angular acceleration 50 deg/s^2, resolutions 0.02 m/s and 1 deg/s, time step 0.1 s,
prediction period 3 s. The paper gives no robot size; we use a radius of **0.3 m** (on its 1 m
cells the robot fits through a one-cell gap with 0.2 m to spare). ``v_min`` = 0 (no reversing; the
paper names v_min but gives no value). Deceleration limits equal the acceleration limits.

``qbot2e`` -- Quanser QBot 2e on a Yujin Kobuki base. Kobuki user guide (Yujin Robot, "Kobuki User
Guide", hardware specification): diameter 351.5 mm -> radius **0.176 m**, maximum translational
velocity **0.7 m/s**, maximum rotational velocity **180 deg/s** (the guide notes that gyro
performance degrades above ~110 deg/s). Quanser's QBot 2e data sheet quotes the same Kobuki base
(0.7 m/s). Accelerations are not in either document; we take the defaults of the Kobuki driver's
acceleration limiter (kobuki_driver ``AccelerationLimiter``: 0.5 m/s^2 and 3.5 rad/s^2, quoted
from memory of that source, not re-checked here). Resolutions 0.01 m/s and 2 deg/s, dt 0.1 s,
horizon 2 s (chosen: a 0.35 m-sized robot needs less look-ahead than the paper's 1.5 m/s AGV).

Velocity samples (Eqs. (17)-(18))
---------------------------------
The dynamic window ``[v_c - b_v dt, v_c + a_v dt] x [w_c - b_w dt, w_c + a_w dt]`` (Eq. (17)) is
intersected with the limits (Eq. (18)) and sampled on a **static** grid of ``n_v x n_w`` points
spanning the clipped window evenly (``linspace``), so shapes never depend on the state. By default
``n_v = round(window width / v_res) + 1`` for the unclipped window (paper: 0.04 / 0.02 + 1 = 3
and 10 / 1 + 1 = 11, i.e. 33 samples). When the window is clipped by a limit the same number of
samples spans the shorter interval (finer than the resolution). ``n_v``/``n_w`` can be set
explicitly (e.g. 20 x 20); both must be >= 2 (a window with one sample cannot change speed).

Values the paper leaves unset (our choices, all fields of :class:`DWAConfig`)
---------------------------------------------------------------------------
* Sector field, Eq. (26): ``sector_k`` = 1 (the gain; the sector term is normalised by
  ``N * k``, see :mod:`ghho_jax.dwa.costs`), ``sector_d0`` = robot radius (repulsion peaks at
  contact), ``sector_delta`` = 4.0 m (paper profile; 0.6 m for qbot2e): obstacles start to count
  ~2 delta away. Tuned on the Fig. 6 wall world: 2 m and 3 m gave no earlier turn than the
  traditional DWA, 4 m turns ~4 m earlier.
* Fan angle, Eqs. (21)-(23): ``dtheta = |w| * sector_tau`` with ``sector_tau`` = 1 s (Eq. (21)
  reads ``dtheta = w_t``: the angle numerically equal to the angular rate), half-angle at least
  ``sector_min_half_angle`` = 10 deg so the fan is not empty when ``w = 0``.
* Continuous obstacles (Sec. 3.1.4): ``trap_rays`` = 11 rays across the current fan (half-angle
  at least ``trap_min_half_angle`` = 25 deg), a run of ``trap_min_run`` = 3 consecutive rays that
  hit within the fan radius with neighbouring hit points "connected" (see ``costs``). The fan radius
  for this test is ``d_target`` capped at ``trap_max_range`` = 15 m (~3 rollout reaches v_max T;
  5 m for qbot2e): without the cap the map border, tens of metres away, is a "continuous
  obstacle" in almost every fan, the heading weight stays negative and the robot flees from the
  goal (seen in the U-trap test world). Rays are sphere-traced for ``ray_iters`` = 16 steps.
  ``trap_weight`` = -0.2 (= -4 alpha): the heading weight used while trapped (-alpha = -0.05 was
  too weak to turn the robot before it entered the U of the Fig. 7 world with delta = 4 m). With the
  ``trap_concave`` option (off by default: it missed the U of the Fig. 7 world)
  the run must also be a pocket at least ``trap_depth`` = 1 m deep (0.3 m for qbot2e).
* Target attraction (Sec. 3.1.5): ``attraction_weight`` = 0.3 on the goal-distance term.
* Clearance cap ``clearance_cap`` = 1.5 m (paper) / 0.5 m (qbot2e).
* Episode: switch to the next subgoal within ``subgoal_radius`` = 1.0 m (paper) / 0.3 m (qbot2e),
  goal reached within ``goal_tolerance`` = 0.5 m / 0.15 m, stuck when the distance to the current
  subgoal has not dropped by ``stuck_progress`` = 0.5 m / 0.1 m for ``stuck_time`` = 20 s.
* Sensing: unknown obstacles are sensed within ``sensor_range`` = 5 m over ``sensor_fov`` =
  360 deg (no occlusion), and then stay known.

Navigation fixes (beyond the paper; :data:`NAV_FIXES`, on by default for ``variant="improved"``,
off with ``default_config(..., nav_fixes=False)``, which is the faithful paper configuration)
-------------------------------------------------------------------------------------------
Diagnosed on the fusion scenarios: grid key points sit next to obstacle corners (any-angle ones ON
corners, clearance 0), so the robot never came within ``subgoal_radius``; the continuity fan
(heading axis) called a single block ahead or the map border a "continuous obstacle", the heading
weight turned negative and the robot fled along the border until "stuck".

* ``subgoal_switch="visible"``: besides the radius switch, aim at the farthest of the next
  ``subgoal_lookahead`` = 4 targets in clear line of sight (exact ``segment_free`` plus clearance
  >= radius + ``subgoal_los_margin`` to known map and sensed boxes, the segment ending 2 radii
  short of a key point), and drop a subgoal once *passed* (within ``subgoal_pass_radius`` = 2 m and
  beyond the perpendicular to the next leg). ``"radius"`` is the paper's rule.
* ``trap_full_fan``: continuous only when one connected run spans the whole trap fan (an obstacle
  narrower than the fan is left to the rollouts; the U of Fig. 7 and a long wall still count).
* ``trap_ignore_border``: rays stopped by the map border count as no hit.
* ``subgoal_merge`` = 2: a GHHO key point closer than 2 x ``subgoal_radius`` to the previous kept
  one is not made a subgoal (:func:`ghho_jax.fusion.subgoals_from_path`; fine-grid waypoint paths
  had key points inside the switching radius and the robot looped around them).
* ``admissible_omega = False`` (session 3): Eq. (19)'s bound on ``w`` is dropped. Turning on
  the spot never moves a disc robot's footprint, but the bound ``|w| <= sqrt(2 dist b_w)`` allowed
  only ``|w| <= 0.07`` rad/s once the robot had come within ~1 mm of the admissibility boundary
  next to a wall; it could then neither drive (every forward rollout inadmissible) nor turn
  away, and stalled for good (diagnosed on random paper-50 scenarios: the robot wedged between a
  wall and an unknown box turned at 0.035 rad/s for the rest of the episode).
* ``subgoal_clearance`` = 0.45 m: a key point with less known-map clearance moves to the nearest
  point that has it (:func:`ghho_jax.fusion.offset_points`). Any-angle key points lie ON obstacle
  corners and the heading term pulled the robot into the pocket next to the corner.
* ``subgoal_spacing`` = 1 m: long legs of the key-point polyline get evenly spaced intermediate
  subgoals (then moved off the walls like the key points), so the heading target stays near the
  route when a leg runs along a wall or an unknown box pushes the robot off it.
* ``subgoal_skip_blocked`` (an option, OFF in ``NAV_FIXES``): a subgoal whose clearance to the
  known map and the sensed boxes is below the robot radius (a sensed box covers it) is dropped
  (never the goal). No gain on 64 random scenarios (60 vs 61 with replanning, 42 vs 43 without),
  and with it the named dynamic-1 ended stuck.
  Session 6, 200 static paper-50 scenarios with the later fixes: 145 against 144 reached.
* ``subgoal_skip_stalled`` = 8 s (session 6): a subgoal towards which the robot has made no
  progress (``stuck_progress``) for 8 s is dropped and the next one becomes the target; the goal
  never is, so the stuck rule (20 s) still ends hopeless episodes. ``eval/failure_analysis.py`` on
  200 static paper-50 scenarios had found 32 of the 41 failures that a local planner could have
  avoided (way round within 3 m of the route) to be *orbits*: the robot circled at full speed,
  >= 2 turns in its last 20 s, round a key point covered by an unknown box or cut off behind one
  (the heading term pulls towards it, the sector term and the dynamic weighting push away).
  Same 200 scenarios (seeds 10000-10199, GHHO 20 x 40, QBot 2e), ``ghho-dwa``: 144 -> 174
  reached (33 gained, 3 lost; 5 s: 173), 0 collisions; the dynamic suite's 200 (the same +
  2 moving discs): 139 -> 166 reached, 9 -> 9 collisions.
Measured on 64 random static paper-50 scenarios (3 passable unknown boxes, QBot 2e, the any-angle
optimum as the global path, so that only the local planner differs): the fixes of session 2 alone
reached the goal in 29/64; each of these changed it by at most a few scenarios, together 37/64
(41-45/64 with the dynamic weighting off or restricted to concave pockets, ``trap_concave``: within
the noise of 64 scenarios, so the paper's rule stays; replanning variant 60/64). Most remaining failures are unknown boxes that close a 1-cell corridor
of the route; the way round runs through another corridor, out of any local planner's reach
(docs/benchmarks.md).
* ``subgoal_regress`` = R (session 7, an option, OFF in ``NAV_FIXES``;
  :func:`ghho_jax.dwa.episode.aim_target`): while target ``k`` is out of line of sight and
  farther than ``subgoal_pass_radius``, head for the latest of the R earlier subgoals in sight and
  not yet passed. The "visible" switch may jump many subgoals ahead on the known map (seed 10043
  jumped from subgoal 23 to the goal) and a box sensed later hides the new target; the skipped
  subgoals held the way round. 200 static paper-50 scenarios (seeds 10000-10199, GHHO 20 x 40,
  QBot 2e), ``ghho-dwa``: 174 -> 178 reached with R = 4 (12 gained, 8 lost; without the
  not-passed filter also 178; R = 8: 173). Within the run-to-run spread of a 200-scenario suite,
  so it stays off.
* ``subgoal_detour`` = N (session 7, an option, OFF in ``NAV_FIXES``;
  :func:`ghho_jax.dwa.episode.detour_target`): while target ``k`` is out of line of sight, DWA
  heads for the cheapest cell within ``detour_lookahead`` (1.5 m) of a local N x N wavefront
  (``detour_cell`` = 0.5 m cells, free when the clearance to the known map and the sensed boxes
  is at least ``radius + detour_margin``) whose sources are the window's border cells and the
  target's cell, valued at their straight-line distance to the target. Same 200 scenarios, N =
  21 (a 10.5 m window): 174 -> 178 reached (18 gained -- orbits behind boxes, the goal jumped to
  past a box -- and 14 lost: the robot circles the waypoint in front of a box that closes a
  corridor, where without it the stall rule had let it wander into the way round); with a 2.5 m
  lookahead 172. The episodes run ~25% longer (221 s against 179 s for the 200). Stays off.
  ``subgoal_regress`` and ``subgoal_detour`` exclude each other (an InputError names both). A
  recording's replay (:mod:`ghho_jax.replay`) heads for the same point as the episode.
* ``trap_target_ahead`` (session 5): the dynamic weighting only while the (sub)goal lies within
  90 deg of the heading. The continuity fan's axis is the heading, so with the target behind the
  robot the "continuous obstacle" is a wall in front that is not between robot and target; the
  negative heading weight then rewarded facing *away from the target*, i.e. facing that wall, and
  the sector term agreed: robots froze 1 mm from a wall for the rest of the episode (3 of the 4
  ``ghho-dwa-replan`` failures on 200 static paper-50 scenarios; replanning could not move them).
  200 static paper-50 scenarios, GHHO 20 x 40: ``ghho-dwa`` 137 -> 144 reached (9 gained, 2
  lost), ``ghho-dwa-replan`` 196 -> 200. The paper's figure tests (Figs. 6, 7) pass either way.
* ``orbit_guard`` = 1 turn (session 10; :func:`ghho_jax.dwa.episode.orbit_guard`): the turning
  of the last ~``orbit_guard_tau`` = 10 s (a leaky integral of ``|w| dt``, updated before every
  decision with the robot's angular velocity) suspends the dynamic weighting once it exceeds one
  full turn, until it falls below half a turn. Of the 14 orbits among the failures of 200 static
  paper-50 scenarios (seeds 10000-10199), the 5 plotted circled at ~0.5 m radius in front of a
  wall between the robot and its target, the cycle the rules allow: facing the wall, the robot
  turns away (negative heading weight), the target falls behind (``trap_target_ahead`` lifts
  the weighting), it turns back into the wall, and so on; with the dynamic weighting off 9 of
  the 14 were reached (but the whole suite fell from 174 to 169: it helps elsewhere). Paired,
  GHHO 20 x 40, QBot 2e, ``ghho-dwa`` reached: seeds 10000-10199 174 -> **179** (10 gained, 5
  lost; 0.75 turns: 181; 1.5: 179; 0.5: 183), seeds 10200-10599 357 -> **362** (16 / 11; 0.5
  turns: 355), 0 collisions in all; dynamic (+ 2 moving discs), seeds 10000-10199: 173 -> 174
  reached, 6 -> 6 at-fault collisions (0.75 turns: 170 / 9). Together +10 of 600 static
  scenarios (26 gained, 16 lost; a sign test gives p ~ 0.16, so this is a small effect whose
  mechanism, not its significance, is established); seven of the gained scenarios are gained at
  every threshold tried. The episodes, the physics controllers and the replay
  (:mod:`ghho_jax.replay`) update it the same way.
* ``moving_margin`` = 0.3 m and ``moving_margin_rate`` = 0.2 m/s (session 13; 0.2 m from session
  6 and 0.1 m/s from session 8 before):
  in the rollouts a sensed moving obstacle's footprint grows by ``moving_margin + rate * t``
  (m; ``t`` the prediction time). The constant-velocity prediction is wrong where a disc turns
  back at the end of its sweep, and the at-fault collisions of the dynamic suite were discs coming
  in from the side at 60-120 deg while the robot braked too late. 200 dynamic paper-50 scenarios
  (seeds 10000-10199, GHHO 20 x 40, QBot 2e), ``ghho-dwa`` reached / at-fault collisions:
  off 139 / 9; ``moving_margin`` = 0.1 m: 129 / 7; 0.2 m: 130 / 4; ``moving_margin_rate`` =
  0.1 m/s: 130 / 7
  (``dwa`` on the same scenarios: 111 / 5). Alone it trades arrivals for collisions; together
  with ``subgoal_skip_stalled`` it costs none: 166 / 9 without the margin, **169 / 4** with it.
  Session 8, the rate on top (400 dynamic scenarios each, GHHO 20 x 40, QBot 2e, paired):
  paper-50 seeds 10000-10399 338 / 14 -> **339 / 7** (collisions in 8 episodes only without the
  rate, in 1 only with it; ``moving_margin`` = 0.35 m instead: 340 / 11), random-32-32-10 seeds
  20000-20399 324 / 14 -> **329 / 10** (9 / 5); together 17 / 6, sign test p ~ 0.035. On the
  episodes both reached, +1.3 and +1.5 s and +0.8 and +0.6 m. ``dwa`` on the same scenarios:
  225 / 8 and 249 / 14.
  Session 13, on three 1000-scenario dynamic suites (3 unknown boxes and 2 discs each; GHHO
  20 x 40, QBot 2e; results-only episodes on the same plans), reached / at-fault collisions,
  (0.2, 0.1) -> **(0.3, 0.2)**: paper-50 seeds 10000-10999 867 / 33 -> 882 / 7, paper-50 seeds
  11000-11999 886 / 23 -> 868 / 13, random-32-32-10 seeds 20000-20999 806 / 31 -> 839 / 5;
  together 2559 / 87 -> 2589 / 25 (stuck 351 -> 383). Tried on the first suite: (0.3, 0.1)
  860 / 22, (0.2, 0.2) 871 / 19, (0.3, 0.3) 866 / 13, (0.4, 0.3) 870 / 10. ``dwa`` on the
  second and third suites: 596 / 20 and 617 / 30. Not kept: a braking test against the moving
  obstacles (a sample admissible only if, after one step and braking at full deceleration, every
  pose the robot moves through clears the predicted discs): 862 / 37 alone, 870 / 13 on top of
  (0.3, 0.2), i.e. worse both times. The margins do not apply to the static suite.
* ``turn_speed_limit``: samples with ``v > w_max d / (2 sin|e|)`` (``d``, ``e``: distance and
  heading error to the target; ``sin`` taken as 1 beyond 90 deg) are inadmissible, except the
  window's slowest speed: the robot can reach a target inside its turning circle (paper profile:
  1.5 m/s at 20 deg/s is a 4.3 m radius).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax

from ghho_jax.errors import InputError, check_number

PROFILES = ("paper", "qbot2e")
VARIANTS = ("improved", "traditional")
NORMALISERS = ("sum", "minmax")
SUBGOAL_SWITCHES = ("radius", "visible")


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
    admissible_omega: bool = True     # Eq. (19) also bounds |w| by sqrt(2 dist b_w)
    safety_distance: float = 0.0      # Sec. 3.1.2 (3): gap kept beyond the radius (m)
    brake_margin_steps: float = 2.0   # Eq. (19) dist shortened by this many v * dt (planner doc)
    normalise: str = "sum"            # classic DWA: each term divided by its sum over samples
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
    trap_concave: bool = False        # option: continuous obstacle must also be a pocket (costs doc)
    trap_depth: float = 1.0
    trap_connect_ratio: float = 0.4   # neighbouring hits joined if midpoint clearance < 0.4 chord
    trap_full_fan: bool = False       # navigation fix: the connected run must span the whole fan
    trap_ignore_border: bool = False  # navigation fix: rays stopped by the map border do not hit
    trap_target_ahead: bool = False   # option: dynamic weighting only with the target within 90 deg
    #                                   of the heading (the fan then lies between robot and target)
    orbit_guard: float = 0.0          # navigation fix (episodes): dynamic weighting suspended while
    #                                   the robot has turned this many turns within ~orbit_guard_tau
    orbit_guard_tau: float = 10.0     # time constant (s) of that turn count (a leaky integrator)
    # ---- target attraction (Sec. 3.1.5)
    attraction_weight: float = 0.3
    los_samples: int = 48
    # ---- sensing
    sensor_range: float = 5.0
    sensor_fov: float = 2 * math.pi
    sense_moving: bool = True
    moving_margin: float = 0.0        # option: predicted moving obstacles grown by this (m) ...
    moving_margin_rate: float = 0.0   # ... plus this (m/s) times the prediction time
    moving_reverse: bool = False      # rollouts also keep clear of each disc's reversed prediction
    # ---- navigation fixes beyond the paper (module docstring, "Navigation fixes")
    turn_speed_limit: bool = False    # v <= w_max d / (2 sin|heading error|)
    # ---- episodes
    subgoal_switch: str = "radius"    # "radius" (paper) | "visible" (farthest visible subgoal)
    subgoal_lookahead: int = 4        # "visible": later subgoals tested per step
    subgoal_los_margin: float = 0.0   # "visible": extra clearance (m) on the line of sight
    subgoal_pass_radius: float = 2.0  # "visible": a subgoal passed within this distance is done
    subgoal_merge: float = 0.0        # key points closer than this x subgoal_radius to the previous
    #                                   kept one are dropped (navigation fix; the goal is kept)
    subgoal_clearance: float = 0.0    # key points with less known-map clearance (m) move to the
    #                                   nearest point that has it (navigation fix; 0 = off)
    subgoal_skip_blocked: bool = False  # drop a subgoal covered by a sensed box (navigation fix)
    subgoal_skip_stalled: float = 0.0  # option: drop a subgoal approached without progress this long (s)
    subgoal_regress: int = 0          # option: while the target is hidden, head for the latest
    #                                   visible one of this many earlier subgoals (episode.aim_target)
    subgoal_detour: int = 0           # option: N x N local wavefront round a hidden target (0 = off)
    detour_cell: float = 0.5          # its cell size (m)
    detour_margin: float = 0.05       # clearance beyond the radius for a free cell (m)
    detour_lookahead: float = 1.5     # the waypoint is the cheapest cell this close (m)
    subgoal_spacing: float = 0.0      # legs of the key-point polyline longer than this (m) get
    #                                   evenly spaced intermediate subgoals (navigation fix; 0 = off)
    subgoal_radius: float = 1.0
    goal_tolerance: float = 0.5
    stuck_time: float = 20.0
    stuck_progress: float = 0.5
    stop_when_stuck: bool = True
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
        if self.subgoal_switch not in SUBGOAL_SWITCHES:
            raise InputError("subgoal_switch", self.subgoal_switch,
                             f"choose from {SUBGOAL_SWITCHES}")
        if self.normalise not in NORMALISERS:
            raise InputError("normalise", self.normalise, f"choose from {NORMALISERS}")
        for f in ("radius", "v_max", "w_max", "acc_v", "acc_w", "brake_v", "brake_w", "v_res",
                  "w_res", "dt", "horizon", "sector_k", "sector_delta", "sector_tau",
                  "sensor_range", "sensor_fov", "subgoal_radius", "goal_tolerance", "stuck_time",
                  "clearance_cap", "detour_cell", "detour_lookahead", "orbit_guard_tau"):
            check_number(f, getattr(self, f), positive=True)
        for f in ("v_min", "safety_distance", "brake_margin_steps", "trap_depth", "trap_connect_ratio", "sector_min_half_angle", "trap_min_half_angle", "ray_hit_tol",
                  "stuck_progress", "sector_d0", "subgoal_los_margin", "subgoal_pass_radius",
                  "subgoal_merge", "subgoal_clearance", "subgoal_spacing", "moving_margin", "subgoal_skip_stalled",
                  "moving_margin_rate", "detour_margin", "orbit_guard"):
            check_number(f, getattr(self, f), nonnegative=True)
        for f in ("alpha", "beta", "gamma", "epsilon", "attraction_weight", "trap_weight"):
            check_number(f, getattr(self, f))
        for f in ("sector_max_range", "trap_max_range"):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and v > 0):
                raise InputError(f, v, "must be > 0 (inf allowed)")
        if not self.v_min < self.v_max:
            raise InputError("v_min", self.v_min, f"must be < v_max={self.v_max}")
        if self.horizon < self.dt:
            raise InputError("horizon", self.horizon, f"must be >= dt={self.dt}")
        for f, lo in (("n_v", 0), ("n_w", 0), ("sector_rays", 3), ("ray_iters", 1),
                      ("trap_rays", 2), ("trap_min_run", 1), ("los_samples", 2),
                      ("subgoal_lookahead", 1), ("subgoal_regress", 0), ("subgoal_detour", 0)):
            check_number(f, getattr(self, f), integer=True, minimum=lo)
        if self.subgoal_regress and self.subgoal_detour:
            raise InputError("subgoal_detour", self.subgoal_detour,
                             f"choose one of subgoal_regress={self.subgoal_regress} and subgoal_detour")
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
        acc_v=0.5, acc_w=3.5, brake_v=0.5, brake_w=3.5, v_res=0.01, w_res=math.radians(2.0),
        dt=0.1, horizon=2.0, sector_d0=0.176, sector_delta=0.6, clearance_cap=0.5,
        subgoal_radius=0.3, goal_tolerance=0.15, stuck_progress=0.1, sensor_range=5.0,
        trap_max_range=5.0, trap_depth=0.3),
}

#: Navigation fixes beyond the paper (module docstring), on by default for the improved variant.
NAV_FIXES = dict(subgoal_switch="visible", turn_speed_limit=True, trap_full_fan=True,
                 trap_ignore_border=True, subgoal_merge=2.0, admissible_omega=False,
                 subgoal_clearance=0.45, subgoal_spacing=1.0, trap_target_ahead=True,
                 subgoal_skip_stalled=8.0, moving_margin=0.3, moving_margin_rate=0.2,
                 orbit_guard=1.0)
_TRADITIONAL = dict(use_sector=False, use_dynamic_weighting=False, use_attraction=False)
_FIELDS = {f.name for f in dataclasses.fields(DWAConfig)}


def with_overrides(config: DWAConfig, **overrides: Any) -> DWAConfig:
    bad = sorted(set(overrides) - _FIELDS)
    if bad:
        raise InputError("override", bad[0], f"unknown DWA config field; known: {sorted(_FIELDS)}")
    return dataclasses.replace(config, **overrides).validate()


def default_config(profile: str = "paper", variant: str = "improved", nav_fixes: bool | None = None,
                   **overrides: Any) -> DWAConfig:
    """The configuration of ``profile`` ("paper" = Table 9, "qbot2e") and ``variant``
    ("improved" = all three improvements, "traditional" = classic three-term DWA), with field
    overrides (e.g. ``n_v=20, n_w=20``, ``use_attraction=False``). Validated (InputError).

    ``nav_fixes`` (default: on for "improved", off for "traditional") adds :data:`NAV_FIXES`, the
    navigation fixes beyond the paper (module docstring); ``nav_fixes=False`` is the faithful
    paper configuration."""
    if profile not in _PROFILE_VALUES:
        raise InputError("profile", profile, f"choose from {PROFILES}")
    if variant not in VARIANTS:
        raise InputError("variant", variant, f"choose from {VARIANTS}")
    base = dict(_PROFILE_VALUES[profile])
    base["variant"] = variant
    if variant == "traditional":
        base.update(_TRADITIONAL)
    if nav_fixes is None:
        nav_fixes = variant == "improved"
    if nav_fixes:
        base.update(NAV_FIXES)
    base.update(overrides)
    return with_overrides(DWAConfig(), **base)
