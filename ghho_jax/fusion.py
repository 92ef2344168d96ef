"""GHHO-DWA: the global plan's key points become DWA's subgoals (Sec. 3.2, Table 2).

Pipeline (``planner="ghho-dwa"``)
---------------------------------
1. GHHO plans on the *known* map (the paper's GHHO ignores the robot's size; so do we: the DWA's
   clearance and collision terms use the radius).
2. Its key points (:func:`ghho_jax.metrics.key_points`: turning points after merging collinear
   ones) become DWA's subgoals, in order; the start point is dropped and the last one is the goal.
3. The DWA switches to the next subgoal within ``subgoal_radius`` and has reached the goal within
   ``goal_tolerance`` (``ghho_jax.dwa.config``).
4. DWA avoids unknown and moving obstacles on the way (sensed within 5 m, 360 deg).

Planners compared on the same scenarios
---------------------------------------
* ``hho``, ``ghho``: the global path followed *exactly* with no local avoidance (a perfect path
  tracker: accelerate at the profile's limit to v_max along the polyline, heading = segment
  direction, turning on the spot at vertices takes no time). Collision = the true clearance (known
  map, unknown boxes, moving discs at that time) falls below the robot radius; the episode ends
  there. They collide with what they did not know, and the results say so.
* ``dwa``: the traditional DWA aimed at the final goal only.
* ``ghho-dwa``: the paper's system (improved DWA).
* ``ghho-dwa-replan``: beyond the paper (Sec. 5 says the system cannot adapt): the episode runs in
  chunks of ``replan_every`` seconds; after a chunk, an unfinished episode whose remaining key-point
  polyline is now blocked by a sensed unknown obstacle (exact segment test on the known + sensed
  grid, inflated by the robot radius), or that is stuck, is replanned by GHHO on the known + sensed
  map from its current cell, and continues with the new key points.

Seeds: a run's seed is the GHHO seed (``jax.random.key(seed)``); for ``--scenario random`` it also
draws the scenario. The traditional ``dwa`` is deterministic: its seeds give identical episodes on
a named scenario.
"""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Sequence

import numpy as np

from ghho_jax.errors import InputError, check_number
from ghho_jax.scenarios import Scenario

NAV_PLANNERS = ("hho", "ghho", "dwa", "ghho-dwa", "ghho-dwa-replan")
BACKENDS = ("kinematic",)
SUBGOAL_PAD = 16          # subgoal arrays are padded to a multiple of this (fewer recompiles)
MAX_UNKNOWN = 8           # obstacle slots of a world (fixed so random scenarios batch together)
MAX_MOVING = 8
# Turns of a driven trajectory: RDP at half the robot radius (m), then bends of more than 10 deg.
TURN_ANGLE_TOL = math.radians(10.0)
TURN_SIMPLIFY = 0.5


@dataclasses.dataclass
class NavResult:
    scenario: Scenario
    planner: str
    backend: str
    episodes: list[dict[str, Any]]
    global_paths: list[np.ndarray | None]      # grid coordinates, one per episode
    key_points: list[np.ndarray | None]        # metres (subgoals incl. the goal)
    traces: dict[str, np.ndarray] | None       # (B, T) arrays: t, x, y, theta, v, w, clearance, valid
    wall_s: float = 0.0
    scenarios: list[Scenario] | None = None    # one per episode (None: all are `scenario`)


def check_planner(name: str) -> str:
    if name not in NAV_PLANNERS:
        raise InputError("planner", name, f"unknown navigation planner; choose from {list(NAV_PLANNERS)}")
    return name


def check_backend(name: str) -> str:
    if name in ("native", "mjx"):
        return name
    if name not in BACKENDS:
        raise InputError("backend", name, "choose from ['kinematic', 'native', 'mjx']")
    return name


def dwa_config(scenario: Scenario, planner: str, overrides: dict[str, Any] | None = None):
    from ghho_jax.dwa import default_config

    overrides = dict(overrides or {})
    variant = overrides.pop("variant", "traditional" if planner == "dwa" else "improved")
    profile = overrides.pop("profile", scenario.profile)
    return default_config(profile=profile, variant=variant, **overrides)


def world_for(scenario: Scenario, *, max_unknown: int = MAX_UNKNOWN, max_moving: int = MAX_MOVING):
    """The DWA world of a scenario: known map, unknown boxes and moving discs in metres."""
    from ghho_jax.dwa import make_world

    gm = scenario.grid_map
    boxes = np.asarray(scenario.unknown_boxes, float).reshape(-1, 4)
    boxes_m = np.concatenate([gm.to_world(boxes[:, :2]), gm.to_world(boxes[:, 2:])], axis=1) if len(boxes) \
        else np.zeros((0, 4))
    mov = np.asarray(scenario.moving, float).reshape(-1, 7)
    if len(mov):
        mov_m = np.concatenate([gm.to_world(mov[:, 0:2]), gm.to_world(mov[:, 2:4]), mov[:, 4:7]], axis=1)
    else:
        mov_m = np.zeros((0, 7))
    kwargs = dict(unknown_boxes=boxes_m, max_unknown=max(max_unknown, len(boxes_m)),
                  max_moving=max(max_moving, len(mov_m)))
    return make_world(gm, moving=mov_m, **kwargs)


def obstacle_slots(scenarios: Sequence[Scenario]) -> dict[str, int]:
    """``world_for`` slot counts that fit every scenario of a batch (at least 1 each): the largest
    numbers of unknown boxes and moving obstacles. Padded slots are masked out exactly (distance
    ``BIG``), so the counts change the cost of a step, not its result; every slot costs a distance
    evaluation at every rollout and ray point."""
    nu = max([len(np.asarray(sc.unknown_boxes).reshape(-1, 4)) for sc in scenarios] + [1])
    nm = max([len(np.asarray(sc.moving).reshape(-1, 7)) for sc in scenarios] + [1])
    return {"max_unknown": nu, "max_moving": nm}


def default_max_steps(scenario: Scenario, config) -> int:
    """A generous step limit: 4x the time to drive the map's half perimeter at v_max, >= 60 s."""
    gm = scenario.grid_map
    span = (gm.width + gm.height) * gm.resolution
    seconds = max(4.0 * span / config.v_max, 60.0)
    return int(math.ceil(seconds / config.dt))


def global_plans(scenario: Scenario, algo: str, seeds: Sequence[int], config: dict[str, Any] | None):
    from ghho_jax.planning import get_planner

    return get_planner(algo)(scenario.grid_map, scenario.start, scenario.goal, seeds=list(seeds),
                             config=dict(config or {}))


_PLAN_CACHE: dict[Any, Any] = {}


def plan_scenarios(scenarios: Sequence[Scenario], algo: str, seeds: Sequence[int],
                   config: dict[str, Any] | None) -> list[Any]:
    """The global plan of every (scenario, seed) pair, as few batched planner calls: one per
    distinct scenario (its seeds batched), or -- for many scenarios of one map with a planner
    that has a many-problems form (``hho``, ``ghho``) -- one per static problem shape over all
    (start, goal, seed) triples. Results are memoised on (map, start, goal, algo, seed, config),
    so planners that share a global planner (``ghho``, ``ghho-dwa``, ``ghho-dwa-replan``) plan
    each scenario once per process."""
    from ghho_jax.planning import get_planner_many

    import json as _json

    cfg_key = _json.dumps(dict(config or {}), sort_keys=True, default=str)

    def key(sc, seed):
        return (hash(sc.grid_map), sc.grid_map.shape, tuple(sc.start), tuple(sc.goal), algo, seed, cfg_key)

    todo = [i for i, (sc, sd) in enumerate(zip(scenarios, seeds)) if key(sc, sd) not in _PLAN_CACHE]
    if todo:
        groups: dict[int, list[int]] = {}
        for i in todo:
            groups.setdefault(id(scenarios[i]), []).append(i)
        many = get_planner_many(algo)
        grid = scenarios[todo[0]].grid_map
        if len(groups) > 1 and many is not None and all(scenarios[i].grid_map is grid for i in todo):
            got = many(grid, [scenarios[i].start for i in todo], [scenarios[i].goal for i in todo],
                       seeds=[seeds[i] for i in todo], config=dict(config or {}))
            batches = [(todo, got)]
        else:
            batches = [(idx, global_plans(scenarios[idx[0]], algo, [seeds[i] for i in idx], config))
                       for idx in groups.values()]
        if len(_PLAN_CACHE) > 100_000:
            _PLAN_CACHE.clear()
        for idx, got in batches:
            for i, p in zip(idx, got):
                _PLAN_CACHE[key(scenarios[i], seeds[i])] = p
    return [_PLAN_CACHE[key(sc, sd)] for sc, sd in zip(scenarios, seeds)]


def subgoals_from_path(grid_map, path_grid: np.ndarray, config: Any = None) -> np.ndarray:
    """Key points of a global path in metres, without the start point (the last is the goal).

    With ``config.subgoal_merge = f > 0`` (a navigation fix, on with ``nav_fixes``) a key point
    closer than ``f * config.subgoal_radius`` to the previous kept one (the start for the first)
    is dropped; the goal is always kept. A jagged waypoint path on a fine grid (``lab``: 0.05 m
    cells) has key points ~0.2 m apart, inside the switching radius, and the robot looped
    around them (lab: 14.5-17.8 m driven for a 6.4 m global path; 8.6-9.3 m with the merge).
    Many paths at once: :func:`subgoals_from_paths` (the same result, one offset search)."""
    return subgoals_from_paths(grid_map, [path_grid], config)[0]


def subgoals_from_paths(grid_maps, paths: list[Any], config: Any = None) -> list[Any]:
    """:func:`subgoals_from_path` of every path (``None`` stays ``None``); ``grid_maps`` is one
    map for all or one per path. The ``subgoal_clearance`` offsets of all paths on one map are a
    single :func:`offset_points` call (paper-50: ~0.3-0.5 ms a plan on a 2-core host, was ~1.2)."""
    from ghho_jax.metrics import key_points

    maps = list(grid_maps) if isinstance(grid_maps, (list, tuple)) else [grid_maps] * len(paths)
    if len(maps) != len(paths):
        raise InputError("grid_maps", len(maps), f"one map, or one per path ({len(paths)})")
    spacing = float(getattr(config, "subgoal_spacing", 0.0) or 0.0)
    want = float(getattr(config, "subgoal_clearance", 0.0) or 0.0)
    gap = float(getattr(config, "subgoal_merge", 0.0) or 0.0) * float(getattr(config, "subgoal_radius", 0.0) or 0.0)
    routes: list[Any] = [None] * len(paths)
    for i, (gm, path) in enumerate(zip(maps, paths)):
        if path is None:
            continue
        pts = gm.to_world(key_points(np.asarray(path, float)))
        if spacing > 0 and len(pts) > 1:
            pts = _densify(pts, spacing)
        routes[i] = pts
    if want > 0:
        by_map: dict[int, list[int]] = {}
        for i, pts in enumerate(routes):
            if pts is not None and len(pts) > 2:
                by_map.setdefault(id(maps[i]), []).append(i)
        for idx in by_map.values():
            inner = np.concatenate([routes[i][1:-1] for i in idx])
            moved = offset_points(maps[idx[0]], inner, want)
            bounds = np.cumsum([0] + [len(routes[i]) - 2 for i in idx])
            for i, a, b in zip(idx, bounds[:-1], bounds[1:]):
                routes[i] = np.concatenate([routes[i][:1], moved[a:b], routes[i][-1:]])
    return [None if pts is None else _merge_close(pts, gap) for pts in routes]


def _densify(pts: np.ndarray, spacing: float) -> np.ndarray:
    """Points every <= ``spacing`` m along the polyline (its vertices kept)."""
    seg = pts[1:] - pts[:-1]
    n = np.maximum(np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / spacing).astype(int), 1)
    which = np.repeat(np.arange(len(seg)), n)
    k = np.arange(len(which)) - np.repeat(np.cumsum(n) - n, n) + 1
    return np.concatenate([pts[:1], pts[which] + seg[which] * (k / n[which])[:, None]])


def _merge_close(pts: np.ndarray, gap: float) -> np.ndarray:
    """Drop the key points within ``gap`` of the previous kept one (the goal stays); no start."""
    if gap <= 0 or len(pts) < 3:
        return pts[1:]
    far = (np.hypot(pts[None, :, 0] - pts[:, None, 0], pts[None, :, 1] - pts[:, None, 1]) >= gap).tolist()
    kept, last = [], 0
    for j in range(1, len(pts) - 1):
        if far[last][j]:
            kept.append(j)
            last = j
    kept.append(len(pts) - 1)
    return pts[kept]


#: the clearance field of the last map offset_points saw: (occupancy array, resolution, field in m)
_OFFSET_FIELD: list[Any] = [None, None, None]


def offset_points(grid_map, pts_m: np.ndarray, clearance: float, *, search: float | None = None,
                  step: float | None = None) -> np.ndarray:
    """Move every point (metres) whose known-map clearance is below ``clearance`` (m) to the
    nearest point within ``search`` (default ``2 * clearance``) that has it, or to the point of
    largest clearance there when none has it (navigation fix ``subgoal_clearance``).

    Any-angle key points lie ON obstacle corners (clearance 0) and grid key points next to them:
    the heading term then pulls the robot into the corner and the DWA stalls in the pocket beside
    it. Clearance is the bilinear lookup of :func:`ghho_jax.geometry.clearance_field` (4 samples
    per cell); candidates form a polar grid of spacing ``step`` (default 1/8 of the resolution).
    The goal is never moved (callers pass the interior key points only)."""
    from ghho_jax.geometry import clearance_field, sample_field

    pts_m = np.asarray(pts_m, float).reshape(-1, 2)
    if len(pts_m) == 0:
        return pts_m
    res = grid_map.resolution
    if _OFFSET_FIELD[0] is not grid_map.occupancy or _OFFSET_FIELD[1] != res:
        _OFFSET_FIELD[:] = [grid_map.occupancy, res, clearance_field(grid_map.occupancy, 4) * res]
    field = _OFFSET_FIELD[2]
    search = 2.0 * clearance if search is None else search
    step = res / 8.0 if step is None else step
    radii = np.arange(step, search + 1e-9, step)
    ang = np.linspace(0.0, 2.0 * np.pi, 32, endpoint=False)
    ring = np.concatenate([[[0.0, 0.0]], (radii[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
                                           [None]).reshape(-1, 2)])
    dist = np.hypot(ring[:, 0], ring[:, 1])
    out = pts_m.copy()
    # ring[0] is the point itself: a point that clears is kept, and only the others are searched
    low = np.flatnonzero(sample_field(field, 4, grid_map.to_grid(pts_m)) < clearance)
    if len(low) == 0:
        return out
    cand = pts_m[low, None, :] + ring[None, :, :]                        # (P, R, 2)
    c = sample_field(field, 4, grid_map.to_grid(cand))                    # (P, R)
    ok = c >= clearance
    best = np.where(ok.any(axis=1), np.argmin(np.where(ok, dist[None], np.inf), axis=1),
                    np.argmax(c, axis=1))
    out[low] = cand[np.arange(len(low)), best]
    return out


def _pad_subgoals(subgoal_list: list[np.ndarray | None]) -> tuple[np.ndarray, np.ndarray]:
    longest = max([len(s) for s in subgoal_list if s is not None] + [1])
    width = SUBGOAL_PAD * math.ceil(longest / SUBGOAL_PAD)
    out = np.zeros((len(subgoal_list), width, 2), np.float32)
    n = np.zeros(len(subgoal_list), np.int32)
    for i, s in enumerate(subgoal_list):
        if s is None or len(s) < 2:
            continue
        inner = s[:-1]  # the last key point is the goal, passed separately
        out[i, :len(inner)] = inner
        n[i] = len(inner)
    return out, n


def _start_pose(scenario: Scenario, toward: np.ndarray | None) -> np.ndarray:
    gm = scenario.grid_map
    xy = gm.to_world(np.asarray(scenario.start, float) + 0.5)
    target = toward if toward is not None else gm.to_world(np.asarray(scenario.goal, float) + 0.5)
    theta = math.atan2(target[1] - xy[1], target[0] - xy[0])
    return np.array([xy[0], xy[1], theta, 0.0, 0.0], np.float32)


# --------------------------------------------------------------------------- path followers (hho, ghho)
def _follow_fn(config, max_steps: int, layout: str):
    """Jitted exact path tracker (see the module docstring), vmapped over episodes."""
    import jax
    import jax.numpy as jnp

    from ghho_jax.dwa.world import true_clearance, world_axes

    dt, vmax, acc, radius = config.dt, config.v_max, config.acc_v, config.radius

    def one(world, pts, n_pts):
        # pts (N, 2) metres, valid up to n_pts; arc length parametrisation
        seg = pts[1:] - pts[:-1]
        lens = jnp.sqrt(jnp.sum(seg * seg, -1))
        lens = jnp.where(jnp.arange(lens.shape[0]) < n_pts - 1, lens, 0.0)
        cum = jnp.concatenate([jnp.zeros(1), jnp.cumsum(lens)])
        total = cum[-1]
        t = (jnp.arange(max_steps) + 1) * dt
        t_acc = vmax / acc
        s = jnp.where(t < t_acc, 0.5 * acc * t * t, 0.5 * acc * t_acc * t_acc + vmax * (t - t_acc))
        s = jnp.minimum(s, total)
        v = jnp.where(t < t_acc, acc * t, vmax)
        i = jnp.clip(jnp.searchsorted(cum, s, side="right") - 1, 0, lens.shape[0] - 1)
        u = (s - cum[i]) / jnp.maximum(lens[i], 1e-9)
        xy = pts[i] + u[:, None] * seg[i]
        theta = jnp.arctan2(seg[i, 1], seg[i, 0])
        clear = jax.vmap(lambda p, tt: true_clearance(world, p, tt))(xy, t)
        hit = clear < radius
        first_hit = jnp.where(jnp.any(hit), jnp.argmax(hit), max_steps)
        arrive = jnp.where(jnp.any(s >= total - 1e-6), jnp.argmax(s >= total - 1e-6), max_steps)
        end = jnp.minimum(first_hit, arrive)
        valid = jnp.arange(max_steps) <= end
        w = jnp.concatenate([jnp.zeros(1), jnp.diff(jnp.unwrap(theta)) / dt])
        return {"x": xy[:, 0], "y": xy[:, 1], "theta": theta, "v": jnp.where(valid, v, 0.0), "w": w,
                "t": t, "clearance": clear, "valid": valid,
                "reached": (arrive <= first_hit) & (arrive < max_steps),
                "collision": first_hit < max_steps, "steps": jnp.minimum(end + 1, max_steps)}

    return jax.jit(jax.vmap(one, in_axes=(world_axes(layout), 0, 0)))


_FOLLOW_CACHE: dict[Any, Any] = {}


def _run_followers(config, world, paths_m: list[np.ndarray], max_steps: int,
                   devices: int | None = None, device_batch: int | None = None):
    from ghho_jax.dwa.world import join_world, split_world, world_layout
    from ghho_jax.planners.common import episode_device_batch, sharded_call

    layout = world_layout(world)
    width = SUBGOAL_PAD * math.ceil(max(len(p) for p in paths_m) / SUBGOAL_PAD)
    pts = np.zeros((len(paths_m), width, 2), np.float32)
    n = np.ones(len(paths_m), np.int32)
    for i, p in enumerate(paths_m):
        pts[i, :len(p)] = p
        pts[i, len(p):] = p[-1]
        n[i] = len(p)
    key = (config, max_steps, layout)
    if key not in _FOLLOW_CACHE:
        _FOLLOW_CACHE[key] = _follow_fn(config, max_steps, layout)
    fn = _FOLLOW_CACHE[key]
    world_rows, world_shared = split_world(world, layout)
    out, _, _ = sharded_call(("follow",) + key,
                             lambda r, w: fn(join_world(r, w, layout), r["pts"], r["n"]),
                             {"pts": pts, "n": n, **world_rows}, world_shared, devices=devices,
                             device_batch=episode_device_batch(device_batch))
    return {k: np.array(v) for k, v in out.items()}


# --------------------------------------------------------------------------- DWA episodes
def _run_dwa(config, world, starts, goals, subgoals, n_sub, max_steps, devices: int | None = None,
             device_batch: int | None = None, traces: bool = True, width: int | None = None):
    """``dwa.run_episodes`` (same checks, same jitted episode function), sharded over devices by
    :func:`ghho_jax.planners.common.sharded_call` (a shared world is replicated, a stacked one
    sharded with the episodes; an ``"obstacles"``-layout batch replicates its map and shards its
    obstacles, :func:`ghho_jax.dwa.world.split_world`). ``traces=False``: the per-episode flags
    and steps only, computed by :func:`ghho_jax.dwa.episode.episodes_compacting` (no trace
    buffers; at most ``width`` episodes run at a time, ended ones leave the batch and waiting ones
    take their places every 128 steps), with the path length and the time to the goal of each
    (:func:`_result_arrays`)."""
    from ghho_jax.dwa.episode import _episode_fn, _prepare
    from ghho_jax.dwa.world import join_world, split_world, world_layout
    from ghho_jax.planners.common import episode_device_batch, sharded_call

    cfg, wd, st, g, sg, n, ms, t0, sen = _prepare(config, world, starts, goals, subgoals, n_sub, max_steps,
                                                  batch=True)
    layout = world_layout(wd)
    if not traces:
        from ghho_jax.dwa.episode import episodes_compacting

        def run(fn, rows, shared, key):
            return sharded_call(("dwa-segment", cfg, ms, layout) + key, fn, rows, shared,
                                devices=devices, device_batch=episode_device_batch(device_batch))[0]

        res = episodes_compacting(cfg, wd, st, g, sg, n, ms, t0, sen, layout, run=run,
                                  max_width=width)
        return _result_arrays(res)
    fn = _episode_fn(cfg, ms, True, layout)
    world_rows, world_shared = split_world(wd, layout)
    rows = {"start": st, "goal": g, "subgoals": sg, "n": n, "t0": t0, "sensed": sen, **world_rows}
    (res, tr), _, _ = sharded_call(
        ("dwa", cfg, ms, layout),
        lambda r, w: fn(join_world(r, w, layout), r["start"], r["goal"], r["subgoals"], r["n"], r["t0"],
                        r["sensed"]),
        rows, world_shared, devices=devices, device_batch=episode_device_batch(device_batch))
    out = {f: np.array(getattr(tr, f)) for f in ("x", "y", "theta", "v", "w", "t", "clearance", "valid")}
    out.update(_result_arrays(res))
    return out


def _result_arrays(res) -> dict[str, np.ndarray]:
    """The per-episode results both forms of :func:`_run_dwa` return: the flags, the executed
    steps, the path length (m) and the time to the goal (s from the episode's start; NaN when
    not reached)."""
    return {"reached": np.array(res.reached), "collision": np.array(res.collision),
            "stuck": np.array(res.stuck), "steps": np.array(res.steps),
            "path_length": np.array(res.path_length), "time_to_goal": np.array(res.time_to_goal)}


def _episode_rows(scenarios, config, seeds, out, plans, reasons) -> list[dict[str, Any]]:
    from ghho_jax import metrics

    rows = []
    for b, seed in enumerate(seeds):
        scenario = scenarios[b]
        valid = out["valid"][b].astype(bool)
        xy = np.stack([out["x"][b][valid], out["y"][b][valid]], axis=1)
        start_xy = scenario.grid_map.to_world(np.asarray(scenario.start, float) + 0.5)
        xy = np.concatenate([start_xy[None], xy], axis=0)
        if not valid.any():
            rows.append({"seed": int(seed), "reached": False, "collision": False, "stuck": False,
                         "time_s": None, "length": 0.0, "turns": 0, "smoothness": 0.0, "max_abs_w": 0.0,
                         "max_abs_dw": 0.0, "min_clearance": None, "steps": 0,
                         "reason": reasons[b] or "did not start"})
            continue
        theta = out["theta"][b][valid]
        w = out["w"][b][valid]
        reached = bool(out["reached"][b])
        steps = int(valid.sum())
        dth = np.abs(np.diff(np.unwrap(np.concatenate([[theta[0]] if len(theta) else [0.0], theta]))))
        row = {
            "seed": int(seed),
            "reached": reached,
            "collision": bool(out["collision"][b]),
            "stuck": bool(out.get("stuck", np.zeros(len(seeds), bool))[b]),
            "time_s": round(steps * config.dt, 6) if reached else None,
            "length": float(metrics.path_length(xy)),
            "turns": int(metrics.count_turns(xy, TURN_ANGLE_TOL, TURN_SIMPLIFY * config.radius))
            if len(xy) > 2 else 0,
            "smoothness": float(dth.sum()),
            "max_abs_w": float(np.max(np.abs(w))) if len(w) else 0.0,
            "max_abs_dw": float(np.max(np.abs(np.diff(w)))) if len(w) > 1 else 0.0,
            "min_clearance": float(np.min(out["clearance"][b][valid])) if steps else None,
            "steps": steps,
            "reason": reasons[b],
        }
        if not reached and row["reason"] is None:
            row["reason"] = ("collision" if row["collision"] else "stuck" if row["stuck"]
                             else "step limit")
        plan = plans[b]
        if plan is not None:
            row["global_length"] = float(plan.length)
        rows.append(row)
    return rows


def navigate(scenario: Scenario, planner: str, seeds: Sequence[int], **kwargs: Any) -> NavResult:
    """Run ``planner`` on ``scenario`` once per seed (one batch); see the module docstring and
    :func:`navigate_batch` for the keyword arguments."""
    seeds = list(seeds)
    return navigate_batch([scenario] * len(seeds), planner, seeds, **kwargs)


def navigate_batch(scenarios: Sequence[Scenario], planner: str, seeds: Sequence[int], *,
                   backend: str = "kinematic", max_steps: int | None = None,
                   global_config: dict[str, Any] | None = None, dwa_overrides: dict[str, Any] | None = None,
                   global_algo: str | None = None, devices: int | None = None,
                   device_batch: int | None = None,
                   replan_options: dict[str, Any] | None = None) -> NavResult:
    """One episode per (scenario, seed) pair, all episodes as ONE batched DWA computation.

    Scenarios must share the map shape and the robot profile (their worlds are stacked). The
    global planner runs once per distinct scenario, batched over that scenario's seeds.
    ``global_algo`` replaces the global planner (default ``hho`` for ``hho``, else ``ghho``): e.g.
    ``anyangle`` gives the fusion with the exact optimum as its global path, an upper bound on
    what a better global planner can buy. ``devices`` (default all) and ``device_batch`` shard the
    kinematic episode batch (:func:`ghho_jax.planners.common.sharded_call`; ``device_batch``
    default :func:`ghho_jax.planners.common.episode_device_batch`: 8 on the CPU, so an episode
    ends the same whatever its batch; 0: the whole shard at once); the global planner
    takes its own ``global_config={"devices": N}``. ``replan_options`` go to
    :func:`ghho_jax.replan.run_replanning` (``ghho-dwa-replan`` only: ``max_replans``,
    ``chunk_s``)."""
    check_planner(planner)
    if replan_options and planner != "ghho-dwa-replan":
        raise InputError("replan_options", sorted(replan_options), "only for ghho-dwa-replan")
    from ghho_jax.replan import REPLAN_OPTIONS

    unknown = sorted(set(replan_options or {}) - set(REPLAN_OPTIONS))
    if unknown:
        raise InputError("replan_options", unknown, f"unknown keys (known: {', '.join(REPLAN_OPTIONS)})")
    backend = check_backend(backend)
    seeds = [int(check_number("seed", s, integer=True, nonnegative=True)) for s in seeds]
    scenarios = list(scenarios)
    if not seeds:
        raise InputError("runs", 0, "need at least one run")
    if len(scenarios) != len(seeds):
        raise InputError("scenarios", len(scenarios), f"need one scenario per seed ({len(seeds)})")
    first = scenarios[0]
    if any(sc.grid_map.shape != first.grid_map.shape or sc.profile != first.profile for sc in scenarios):
        raise InputError("scenarios", len(scenarios), "must share the map shape and the robot profile")
    config = dwa_config(first, planner, dwa_overrides)
    if max_steps is None:
        max_steps = max(default_max_steps(sc, config) for sc in scenarios)
    max_steps = int(check_number("max_steps", max_steps, integer=True, minimum=1))
    if backend != "kinematic":
        from ghho_jax.fusion_physics import navigate_physics

        if any(sc is not first for sc in scenarios):
            raise InputError("backend", backend, "physics runs take one scenario per call")
        return navigate_physics(first, planner, seeds, backend=backend, config=config, max_steps=max_steps,
                                global_config=global_config, global_algo=global_algo)
    t0 = time.perf_counter()
    n = len(seeds)
    plans: list[Any] = [None] * n
    reasons: list[str | None] = [None] * n
    subgoal_list: list[np.ndarray | None] = [None] * n
    if planner != "dwa":
        algo = global_algo or ("hho" if planner == "hho" else "ghho")
        plans = plan_scenarios(scenarios, algo, seeds, global_config)
        subgoal_list = subgoals_from_paths([sc.grid_map for sc in scenarios],
                                           [p.path if p.success else None for p in plans], config)
        reasons = [None if p.success else f"global planner failed: {p.reason}" for p in plans]
    shared = all(sc is first for sc in scenarios)
    slots = obstacle_slots(scenarios)
    if shared:
        world = world_for(first, **slots)
    else:
        from ghho_jax.dwa import stack_obstacles, stack_worlds
        from ghho_jax.dwa.world import shares_map

        worlds = [world_for(sc, **slots) for sc in scenarios]
        # one known map: stored once, the scenarios' obstacles stacked (a paper-50 world is ~850 KB)
        world = stack_obstacles(worlds) if shares_map(worlds) else stack_worlds(worlds)
    if planner in ("hho", "ghho"):
        paths_m = [sc.grid_map.to_world(p.path) if p.success else None for sc, p in zip(scenarios, plans)]
        fallback = [np.stack([sc.grid_map.to_world(np.asarray(sc.start, float) + 0.5)] * 2) for sc in scenarios]
        out = _run_followers(config, world, [p if p is not None else f for p, f in zip(paths_m, fallback)],
                             max_steps, devices=devices, device_batch=device_batch)
        out["stuck"] = np.zeros(n, bool)
    else:
        starts = np.stack([_start_pose(sc, s[0] if s is not None and len(s) else None)
                           for sc, s in zip(scenarios, subgoal_list)])
        goals = np.stack([sc.grid_map.to_world(np.asarray(sc.goal, float) + 0.5) for sc in scenarios])
        if planner == "ghho-dwa-replan":
            from ghho_jax.replan import run_replanning

            out = run_replanning(scenarios, config, starts, goals, subgoal_list, max_steps, seeds=seeds,
                                 global_config=global_config, global_algo=global_algo,
                                 devices=devices, device_batch=device_batch, **(replan_options or {}))
        else:
            subgoals, n_sub = _pad_subgoals(subgoal_list)
            out = _run_dwa(config, world, starts, goals.astype(np.float32), subgoals, n_sub, max_steps,
                           devices=devices, device_batch=device_batch)
    for i in range(n):
        if planner != "dwa" and subgoal_list[i] is None:  # no global path: the robot never starts
            for key in ("reached", "collision", "stuck", "valid"):
                out[key][i] = False
    rows = _episode_rows(scenarios, config, seeds, out, plans, reasons)
    traces = {k: out[k] for k in ("t", "x", "y", "theta", "v", "w", "clearance", "valid")}
    return NavResult(first, planner, backend, rows,
                     [p.path if (p is not None and p.success) else None for p in plans],
                     subgoal_list, traces, wall_s=time.perf_counter() - t0, scenarios=scenarios)


# --------------------------------------------------------------------------- summaries
def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95% Wilson score interval of a binomial rate."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_interval(values: Sequence[float]) -> dict[str, float | None]:
    """Mean with a 95% t-interval (normal approximation for n > 30)."""
    from scipy import stats

    vals = np.asarray([v for v in values if v is not None and np.isfinite(v)], float)
    if len(vals) == 0:
        return {"mean": None, "ci95": None, "n": 0}
    mean = float(vals.mean())
    if len(vals) < 2:
        return {"mean": mean, "ci95": None, "n": 1}
    half = float(stats.t.ppf(0.975, len(vals) - 1) * vals.std(ddof=1) / math.sqrt(len(vals)))
    return {"mean": mean, "ci95": [mean - half, mean + half], "n": int(len(vals))}


def summarise(rows: list[dict[str, Any]], optimum: float | None = None) -> dict[str, Any]:
    n = len(rows)
    out: dict[str, Any] = {"episodes": n}
    for key in ("reached", "collision", "stuck"):
        k = sum(bool(r[key]) for r in rows)
        out[f"{key}_rate"] = k / n if n else None
        out[f"{key}_ci95"] = list(wilson_interval(k, n))
    reached = [r for r in rows if r["reached"]]
    for key in ("time_s", "length", "turns", "smoothness", "min_clearance"):
        out[key] = mean_interval([r[key] for r in reached])
    if optimum:
        out["length_over_optimum"] = mean_interval([r["length"] / optimum for r in reached])
    return out


def episode_logs(result: NavResult, *, candidates: bool = False, every: int | None = None,
                 candidate_budget: int | None = None,
                 dwa_overrides: dict[str, Any] | None = None) -> list[Any]:
    """One :class:`ghho_jax.record.EpisodeLog` per episode that moved (for recordings and
    figures). ``candidates``: also replay the DWA at every recorded state
    (:func:`ghho_jax.replay.with_candidates`: candidates, chosen rollout, sector, cost terms;
    planners dwa and ghho-dwa), keeping candidates at every ``every``-th step (None: thinned to
    ``candidate_budget`` rollout points per episode, default ``replay.POINT_BUDGET``);
    ``dwa_overrides``: those the run used."""
    import types

    from ghho_jax.record import episode_log_from_traces

    scenarios = result.scenarios or [result.scenario] * len(result.episodes)
    config = dwa_config(result.scenario, result.planner, dwa_overrides)
    traces = types.SimpleNamespace(**result.traces)
    logs = []
    worlds: dict[int, Any] = {}
    for i, row in enumerate(result.episodes):
        if not np.asarray(result.traces["valid"][i]).any():
            continue
        sc = scenarios[i]
        gm = sc.grid_map
        if id(sc) not in worlds:
            worlds[id(sc)] = world_for(sc)
        one = types.SimpleNamespace(**{k: np.asarray(v)[i] for k, v in vars(traces).items()})
        path = result.global_paths[i]
        log = episode_log_from_traces(
            gm, one, world=worlds[id(sc)], global_path_m=gm.to_world(path) if path is not None else None,
            key_points_m=result.key_points[i], goal_m=gm.to_world(np.asarray(sc.goal, float) + 0.5),
            robot_radius=config.radius, name=f"{sc.name}/{result.planner}/seed{row['seed']}", metrics=row)
        if candidates:
            from ghho_jax.replay import with_candidates

            log = with_candidates(log, result, i, config=dwa_config(sc, result.planner, dwa_overrides),
                                  every=every, budget=candidate_budget)
        logs.append(log)
    return logs
