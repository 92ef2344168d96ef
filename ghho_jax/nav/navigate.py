"""Navigation episodes for every planner, on the kinematic model or in physics.

Planners (``NAV_PLANNERS``)
---------------------------
* ``ghho-dwa`` -- the paper's fusion (Sec. 3.2, Table 2): GHHO plans on the known map, its key
  points become the improved DWA's subgoals in turn (``targeting="keypoints"``); no recovery, no
  replanning.
* ``ghho-dwa-replan`` -- the practical mode we recommend (beyond the paper): the improved DWA
  follows the global route by progress and aims at a visible point ahead on it
  (``targeting="path"``), recovers from stalls, and replans on what it knows when the route ahead
  is blocked by a sensed box or a recovery did not help (:mod:`ghho_jax.dwa.controller`,
  :mod:`ghho_jax.nav.planning`). Its global planner is ``ghho+``: GHHO with the any-angle
  refinement of its best hawks (beyond the paper; the faithful GHHO's paths run 10-20 % longer
  on paper-50 and the robot drives them).
* ``dwa`` -- the traditional DWA aimed at the goal (no global plan).
* ``hho``, ``ghho`` -- the global path followed blindly (:mod:`ghho_jax.nav.followers`).

Every global plan keeps ``radius + plan_margin`` of clearance from the known map
(:mod:`ghho_jax.nav.planning`). ``global_algo`` replaces GHHO (e.g. ``anyangle``: the exact
optimum as the global plan, an upper bound on what a better global planner buys).

Seeds: a run's seed is the global planner's seed; ``dwa`` is deterministic.

Each episode's row: ``seed``, ``reached``, ``collision`` (at fault), ``failure`` (one of
:data:`ghho_jax.dwa.controller.FAILURES`), ``time_s`` (to the goal), ``length``, ``turns``,
``smoothness`` (sum |dtheta|), ``min_clearance`` (m, centre distance), ``gap`` (beyond the
radius), ``replans``, ``steps``, ``global_length``, ``way`` (False when the unknown boxes close
every way of the robot's width: decided exactly, ``anyangle`` with the robot radius on the true
map; True without that test where the robot reached the goal never closer than its radius to
anything, :func:`episode_ways`) and ``reason``.
"""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Sequence

import numpy as np

from ghho_jax.dwa import controller as ctl
from ghho_jax.dwa.config import DWAConfig, default_config
from ghho_jax.errors import InputError, check_number
from ghho_jax.nav import planning, setup
from ghho_jax.scenarios import DEFAULT_PROFILE   # the one default robot (shown in --help)

NAV_PLANNERS = ("hho", "ghho", "dwa", "ghho-dwa", "ghho-dwa-replan")
BACKENDS = ("kinematic", "native", "mjx")
TURN_ANGLE_TOL = math.radians(10.0)
TURN_SIMPLIFY = 0.5          # x radius: RDP tolerance of a driven trajectory before counting turns
#: The global planner of each navigation planner (``global_algo`` overrides it): the paper's
#: fusion uses the faithful GHHO; the practical mode GHHO with the any-angle refinement of its
#: best hawks (``ghho+``, a named option beyond the paper).
GLOBAL_ALGOS = {"hho": "hho", "ghho": "ghho", "ghho-dwa": "ghho", "ghho-dwa-replan": "ghho+"}

#: The DWA settings every navigation planner shares (robot and sensor model; each documented in
#: :class:`ghho_jax.dwa.config.DWAConfig`).
ROBOT_SAFETY = dict(safety_distance=0.05, admissible_omega=False, moving_reverse=True,
                    turn_speed_limit=True)
#: The sector field's reach of the faithful fusion ``ghho-dwa``, per profile: ``sector_delta``
#: about 3.4 robot radii
#: for both robots (the QBot 2e's own 0.6 m at 0.176 m; 1.0 m at the paper robot's 0.3 m). The
#: bare ``paper`` DWA config keeps 4 m, which reproduces Figs. 6-7 (an open wall and a U); on the
#: paper maps, where GHHO's routes pass ~0.45 m from known blocks through ~1 m gaps, 4 m made the
#: gaps look closed and the robot swung into the open beside them. The practical mode keeps the
#: profile's value: with 1.0 m the paper robot orbited the moving discs of ``dynamic-4``
#: (docs/design.md has the runs).
NAV_SECTOR = {"paper": dict(sector_delta=1.0), "qbot2e": {}}
#: How the improved DWA reads the paper's "continuous obstacle" (Sec. 3.1.4) in every mode.
CONTINUITY = dict(trap_full_fan=True, trap_ignore_border=True)


def check_planner(name: str) -> str:
    if name not in NAV_PLANNERS:
        raise InputError("planner", name, f"unknown navigation planner; choose from {list(NAV_PLANNERS)}")
    return name


def check_backend(name: str) -> str:
    if name not in BACKENDS:
        raise InputError("backend", name, f"choose from {list(BACKENDS)}")
    return name


def controller_config(planner: str, profile: str = DEFAULT_PROFILE,
                      overrides: dict[str, Any] | None = None) -> ctl.ControllerConfig:
    """The controller of ``planner`` for robot ``profile`` ("paper" = Table 9, "qbot2e"), with
    field overrides by name (controller and DWA fields alike)."""
    check_planner(planner)
    variant = "traditional" if planner == "dwa" else "improved"
    extra = dict(ROBOT_SAFETY, **(CONTINUITY if variant == "improved" else {}),
                 **(NAV_SECTOR.get(profile, {}) if planner == "ghho-dwa" else {}))
    dwa = default_config(profile=profile, variant=variant, **extra)
    mode = {"dwa": ctl.goal_mode, "ghho-dwa": ctl.paper_mode,
            "ghho-dwa-replan": ctl.practical_mode}.get(planner, ctl.paper_mode)
    cfg = mode(dwa)
    return cfg.replace(**overrides) if overrides else cfg


@dataclasses.dataclass
class NavResult:
    """One batch of episodes."""

    scenarios: list[Any]
    planner: str
    backend: str
    config: ctl.ControllerConfig
    seeds: list[int]
    episodes: list[dict[str, Any]]
    global_paths: list[np.ndarray | None]      # grid coordinates
    routes: list[np.ndarray | None]            # metres: the route each episode started on
    route_logs: list[list[tuple[int, np.ndarray | None]]]  # (decision, route m | None: kept)
    traces: dict[str, np.ndarray] | None       # (B, T)
    wall_s: float = 0.0
    timings: dict[str, float] = dataclasses.field(default_factory=dict)
    note: str = ""

    @property
    def scenario(self) -> Any:
        return self.scenarios[0]


def default_max_steps(scenario: Any, dwa: DWAConfig) -> int:
    """A generous step limit: 4x the time to drive the map's half perimeter at v_max, >= 60 s."""
    gm = scenario.grid_map
    span = (gm.width + gm.height) * gm.resolution
    return int(math.ceil(max(4.0 * span / dwa.v_max, 60.0) / dwa.dt))


def has_way(scenario: Any, radius: float) -> bool:
    """Exact: the true map (unknown boxes included) leaves a way of clearance ``radius``."""
    from ghho_jax.maps import GridMap

    gm = scenario.grid_map
    true = GridMap(scenario.true_occupancy(), gm.resolution, gm.origin, gm.name)
    return not planning.no_way(true.occupancy, gm, tuple(scenario.start), tuple(scenario.goal), radius)


def episode_ways(scs: Sequence[Any], radius: float, out: dict[str, Any], active: Any) -> list[bool]:
    """Each episode's ``way``: True where the robot reached the goal and its true clearance
    never fell below the radius (its drive is a way); else :func:`has_way`, the exact test,
    computed once per distinct scenario. Skipping the exact test (a tangent graph of the
    scenario's own map) where the drive already shows the way keeps it off a suite's wall time."""
    known: dict[int, bool] = {}
    ways = []
    for i, sc in enumerate(scs):
        if (bool(active[i]) and bool(out["reached"][i]) and not bool(out["collision"][i])
                and float(out["min_clear"][i]) >= radius):
            ways.append(True)
            continue
        if id(sc) not in known:
            known[id(sc)] = has_way(sc, radius)
        ways.append(known[id(sc)])
    return ways


def scenario_list(scenarios: Any, n: int) -> list[Any]:
    """``scenarios`` (one for all, or one per seed) as a list of ``n`` (InputError otherwise)."""
    if isinstance(scenarios, (list, tuple)):
        if len(scenarios) != n:
            raise InputError("scenarios", len(scenarios), f"need one scenario per seed ({n})")
        return list(scenarios)
    return [scenarios] * n


def navigate(scenarios: Any, planner: str, seeds: Sequence[int], *, profile: str | None = None,
             backend: str = "kinematic", overrides: dict[str, Any] | None = None,
             global_algo: str | None = None, global_config: dict[str, Any] | None = None,
             max_steps: int | None = None, traces: bool = True, check_way: bool = True,
             devices: int | None = None, device_batch: int | None = None) -> NavResult:
    """One episode per seed (``scenarios``: one scenario for all, or one per seed), all as one
    batched computation (module docstring). ``profile`` defaults to the scenarios' own."""
    check_planner(planner)
    backend = check_backend(backend)
    seeds = [int(check_number("seed", s, integer=True, nonnegative=True)) for s in seeds]
    if not seeds:
        raise InputError("runs", 0, "need at least one run")
    scs = scenario_list(scenarios, len(seeds))
    first = scs[0]
    if any(sc.grid_map.shape != first.grid_map.shape for sc in scs):
        raise InputError("scenarios", len(scs), "must share the map shape")
    profile = profile or first.profile
    cfg = controller_config(planner, profile, overrides)
    if max_steps is None:
        max_steps = max(default_max_steps(sc, cfg.dwa) for sc in scs)
    max_steps = int(check_number("max_steps", max_steps, integer=True, minimum=1))
    algo = global_algo or GLOBAL_ALGOS.get(planner, "ghho")
    gconf = dict(global_config or {})
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    n = len(seeds)
    plans: list[Any] = [None] * n
    reasons: list[str | None] = [None] * n
    if planner != "dwa":
        plans = planning.plan_paths(scs, algo, seeds, cfg, gconf)
        reasons = [None if p.success else f"global planner failed: {p.reason}" for p in plans]
    timings["global_s"] = time.perf_counter() - t0
    routes: list[ctl.Route | None] = []
    for sc, p in zip(scs, plans):
        if planner == "dwa":
            routes.append(setup.goal_route(sc))
        elif p is None or not p.success:
            routes.append(None)
        elif planner in ("hho", "ghho"):
            routes.append(ctl.make_route(sc.grid_map.to_world(np.asarray(p.path, float))))
        else:
            routes.append(setup.route_from_path(
                sc.grid_map, p.path, tolerance_m=cfg.plan_margin, clearance_m=cfg.radius,
                keypoint_clearance_m=cfg.keypoint_clearance if cfg.key_points else 0.0))
    starts = np.stack([setup.start_pose(sc, None if r is None or int(r.n) < 2 else np.asarray(r.pts[1]))
                       for sc, r in zip(scs, routes)])
    filler = [r if r is not None else setup.goal_route(sc) for sc, r in zip(scs, routes)]
    active = np.array([r is not None for r in routes])
    # Without replanning an episode is a function of its scenario, route and start alone (the
    # seed only enters through the global plan): each distinct one is run once (``run``)
    inverse = None if cfg.replan else distinct_episodes(scs, filler, starts, active)
    run = np.arange(n) if inverse is None else np.unique(inverse, return_index=True)[1]
    scs_run, on = [scs[i] for i in run], active[run]
    stacked = ctl.stack_routes([filler[i] for i in run], max(int(r.pts.shape[0]) for r in filler))
    world = setup.batch_world(scs_run)
    t1 = time.perf_counter()
    note = ""
    if planner in ("hho", "ghho"):
        if backend != "kinematic":
            raise InputError("backend", backend, f"{planner} follows its path blindly: kinematic only")
        from ghho_jax.nav.followers import run_followers

        m = len(run)
        out = run_followers(cfg.dwa, world, stacked, max_steps, devices=devices,
                            device_batch=device_batch)
        out["reached"] &= on
        out["collision"] &= on
        tr = {k: out[k] for k in ("x", "y", "theta", "v", "w", "t", "clearance", "valid")}
        tr["valid"] = tr["valid"] & on[:, None]
        out.update(stuck=np.zeros(m, bool), no_way=np.zeros(m, bool), replans=np.zeros(m, int),
                   time_to_goal=np.where(out["reached"], out["steps"] * cfg.dt, np.nan),
                   turn_avg=np.zeros(m), speed_avg=np.zeros(m), off_route=np.zeros(m),
                   step_limit=~out["reached"] & ~out["collision"] & on, route_log=[[] for _ in range(m)],
                   traces=tr)
    else:
        replanner = None
        if cfg.replan:
            replanner = planning.Replanner(scs, algo, seeds, cfg, gconf)
        if backend == "kinematic":
            from ghho_jax.nav.runner import run_episodes

            out = run_episodes(cfg, world, stacked, starts[run], max_steps, replanner=replanner,
                               traces=traces, active=on, devices=devices,
                               device_batch=device_batch)
        else:
            from ghho_jax.nav.physics import run_physics

            out, note = run_physics(cfg, scs_run, world, stacked, starts[run], max_steps,
                                    backend=backend, replanner=replanner, active=on,
                                    device_batch=device_batch)
    if inverse is not None:
        out = expand(out, inverse)
    timings["episodes_s"] = time.perf_counter() - t1
    ways = episode_ways(scs, cfg.radius, out, active) if check_way else [None] * n
    rows = episode_rows(scs, cfg, planner, seeds, out, plans, reasons, ways, active)
    tr = out.get("traces")
    res = NavResult(
        scenarios=scs, planner=planner, backend=backend, config=cfg, seeds=seeds, episodes=rows,
        global_paths=[p.path if (p is not None and p.success) else None for p in plans],
        routes=[None if r is None else np.asarray(r.pts[:int(r.n)]) for r in routes],
        route_logs=[[(s, None if r is None else np.asarray(r.pts[:int(r.n)])) for s, r in log]
                    for log in out["route_log"]],
        traces=tr, wall_s=time.perf_counter() - t0, timings=timings, note=note)
    return res


def distinct_episodes(scs, routes, starts, active) -> np.ndarray | None:
    """Index of each episode's first identical one among those (same scenario object, route,
    start pose and activity) as ``np.unique``'s inverse; None when all are distinct."""
    keys: dict[Any, int] = {}
    inv = np.empty(len(scs), np.int64)
    for i, (sc, r) in enumerate(zip(scs, routes)):
        k = (id(sc), bool(active[i]), np.asarray(starts[i]).tobytes(),
             np.asarray(r.pts[:int(r.n)]).tobytes())
        inv[i] = keys.setdefault(k, len(keys))
    return None if len(keys) == len(scs) else inv


def expand(out: Any, inverse: np.ndarray) -> Any:
    """The result of the distinct episodes (:func:`distinct_episodes`) spread back to every
    episode: arrays and lists indexed by episode are gathered, anything else is kept."""
    m = int(inverse.max()) + 1
    if isinstance(out, dict):
        return {k: expand(v, inverse) for k, v in out.items()}
    if isinstance(out, np.ndarray) and out.ndim and out.shape[0] == m:
        return out[inverse]
    if isinstance(out, list) and len(out) == m:
        return [out[j] for j in inverse]
    return out


def episode_rows(scs, cfg, planner, seeds, out, plans, reasons, ways, active) -> list[dict[str, Any]]:
    from ghho_jax import metrics

    rows = []
    tr = out.get("traces")
    for i, seed in enumerate(seeds):
        sc = scs[i]
        reached = bool(out["reached"][i]) and bool(active[i])
        collision = bool(out["collision"][i]) and bool(active[i])
        failure = ctl.classify(reached, collision, bool(out["stuck"][i]), bool(out["no_way"][i]),
                               not active[i], float(out["turn_avg"][i]), float(out["speed_avg"][i]),
                               float(out["off_route"][i]), cfg)
        row = {"seed": int(seed), "scenario": sc.name, "reached": reached, "collision": collision,
               "failure": failure,
               "time_s": round(float(out["time_to_goal"][i]), 6) if reached else None,
               "length": float(out["length"][i]) if active[i] else 0.0,
               "min_clearance": float(out["min_clear"][i]) if active[i] else None,
               "gap": float(out["min_clear"][i]) - cfg.radius if active[i] else None,
               "replans": int(out["replans"][i]), "steps": int(out["steps"][i]),
               "way": ways[i], "reason": reasons[i]}
        if tr is not None and active[i]:
            valid = np.asarray(tr["valid"][i]).astype(bool)
            start = setup.start_pose(sc)[:2]
            xy = np.concatenate([start[None], np.stack([tr["x"][i][valid], tr["y"][i][valid]], 1)])
            th = np.asarray(tr["theta"][i])[valid]
            row["turns"] = int(metrics.count_turns(xy, TURN_ANGLE_TOL, TURN_SIMPLIFY * cfg.radius)) \
                if len(xy) > 2 else 0
            row["smoothness"] = float(np.abs(np.diff(np.unwrap(th))).sum()) if len(th) > 1 else 0.0
        p = plans[i]
        if p is not None and getattr(p, "success", False):
            row["global_length"] = float(p.length)
        if row["reason"] is None and not reached:
            row["reason"] = failure
        rows.append(row)
    return rows
