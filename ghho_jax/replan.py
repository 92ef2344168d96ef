"""``ghho-dwa-replan``: GHHO-DWA with global replanning (beyond the paper, which notes in Sec. 5 that
the system cannot adapt its global path).

The episode runs in chunks of ``chunk_s`` seconds (one batched DWA call per chunk for all
episodes; one compilation). After each chunk, for every episode still running:

* unknown boxes within the sensor range of any pose driven so far become *known* (they are moved
  into the known map of that episode's next world, which is exactly what the DWA's sensed mask
  would have done);
* the remaining route (current position, the subgoals not yet reached, the goal) is checked with
  the exact segment test on the known + sensed map inflated by the robot radius; a blocked route,
  or no progress toward the goal of ``stuck_progress`` within ``stuck_time`` (the DWA config's
  values), triggers a GHHO replan from the robot's current cell on the known + sensed map (at most
  ``max_replans`` = 12 times, each with another GHHO seed; after that a stuck episode ends as
  stuck; 200 static paper-50 scenarios: 194/200 reached with 5 replans, 196/200 with 12);
* the next chunk resumes from the last pose and velocity. Scenario time carries over: the moving
  discs' phases are advanced by the elapsed time, so they are where they would have been.

Each chunk's batched DWA call goes through :func:`ghho_jax.planners.common.sharded_call`, like the
plain ``ghho-dwa`` episodes (:func:`ghho_jax.fusion._run_dwa`): the episodes and their stacked
worlds are padded to a multiple of the device count and sharded over a 1-D mesh of ``devices``
devices (default: all JAX sees); ``device_batch`` fixes the per-device vmap width. The host-side
sensing and replanning between chunks are per episode, so the results do not depend on how the
batch was split.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from ghho_jax.errors import InputError


#: the keyword options of :func:`run_replanning` that callers may set (``navigate_batch``)
REPLAN_OPTIONS = ("max_replans", "chunk_s")


def _sensed_boxes(boxes_m: np.ndarray, poses_xy: np.ndarray, sensor_range: float) -> np.ndarray:
    """Which boxes (k, 4) came within ``sensor_range`` of any of the poses (n, 2)."""
    if len(boxes_m) == 0 or len(poses_xy) == 0:
        return np.zeros(len(boxes_m), bool)
    p = poses_xy[:, None, :]
    lo, hi = boxes_m[None, :, :2], boxes_m[None, :, 2:]
    gap = np.maximum(np.maximum(lo - p, p - hi), 0.0)
    return (np.hypot(gap[..., 0], gap[..., 1]) <= sensor_range).any(axis=0)


def _route_blocked(occ_inflated: np.ndarray, grid_map, pose_xy: np.ndarray, route_m: np.ndarray) -> bool:
    from ghho_jax.geometry import GridIndex, polyline_free

    pts = grid_map.to_grid(np.concatenate([pose_xy[None], route_m], axis=0))
    return not bool(polyline_free(GridIndex.build(occ_inflated), pts))


def _nearest_free(occ: np.ndarray, cell: tuple[int, int]) -> tuple[int, int] | None:
    free = np.argwhere(~occ)
    if len(free) == 0:
        return None
    d = np.hypot(free[:, 1] - cell[0], free[:, 0] - cell[1])
    y, x = free[int(np.argmin(d))]
    return int(x), int(y)


def run_replanning(scenarios: Sequence[Any], config: Any, starts: np.ndarray, goals: np.ndarray,
                   subgoal_list: list[np.ndarray | None], max_steps: int, *, seeds: Sequence[int],
                   global_config: dict[str, Any] | None, global_algo: str | None = None,
                   chunk_s: float = 10.0, max_replans: int = 12, devices: int | None = None,
                   device_batch: int | None = None) -> dict[str, np.ndarray]:
    """Run the replanning episodes; returns the same dict of (B, max_steps) traces and (B,) flags as
    the plain DWA run, plus ``replans`` (B,). ``devices`` (default: all JAX sees) and
    ``device_batch`` shard each chunk's episode batch (:func:`ghho_jax.planners.common.sharded_call`);
    the global replans take ``global_config={"devices": N}``."""
    from ghho_jax.batch import select_devices
    from ghho_jax.dwa import stack_worlds
    from ghho_jax.dwa.episode import _episode_fn
    from ghho_jax.errors import check_number
    from ghho_jax.fusion import _pad_subgoals, global_plans, subgoals_from_path, world_for
    from ghho_jax.geometry import inflate_occupancy
    from ghho_jax.maps import GridMap
    from ghho_jax.planners.common import episode_device_batch, sharded_call

    if chunk_s <= 0 or not math.isfinite(chunk_s):
        raise InputError("chunk_s", chunk_s, "must be a positive number of seconds")
    max_replans = int(check_number("max_replans", max_replans, integer=True, nonnegative=True))
    # fail before the first chunk, not inside it
    if devices is not None:
        devices = len(select_devices(devices))
    # resolved once: a second pass would read 0's None (whole shard) as "not given"
    group = episode_device_batch(device_batch)
    algo = global_algo or "ghho"
    b_n = len(scenarios)
    chunk = max(1, int(round(chunk_s / config.dt)))
    fields = ("x", "y", "theta", "v", "w", "t", "clearance", "valid")
    out = {f: np.zeros((b_n, max_steps), np.float32) for f in fields}
    out["valid"] = np.zeros((b_n, max_steps), bool)
    reached = np.zeros(b_n, bool)
    collision = np.zeros(b_n, bool)
    stuck = np.zeros(b_n, bool)
    done = np.array([s is None for s in subgoal_list])   # no global path: never starts
    replans = np.zeros(b_n, np.int32)
    used = np.zeros(b_n, np.int32)
    pose = np.asarray(starts, np.float32).copy()
    routes = [None if s is None else np.asarray(s, float) for s in subgoal_list]
    boxes_m = []
    sensed = []
    for sc in scenarios:
        gm = sc.grid_map
        bx = np.asarray(sc.unknown_boxes, float).reshape(-1, 4)
        boxes_m.append(np.concatenate([gm.to_world(bx[:, :2]), gm.to_world(bx[:, 2:])], 1) if len(bx)
                       else np.zeros((0, 4)))
        sensed.append(np.zeros(len(bx), bool))
    best_d = np.array([np.hypot(*(pose[i, :2] - goals[i])) for i in range(b_n)])
    t_best = np.zeros(b_n)
    while not done.all() and used.max(initial=0) < max_steps:
        worlds, sub_rows = [], []
        for i, sc in enumerate(scenarios):
            occ = sc.grid_map.occupancy.copy()
            bx = np.asarray(sc.unknown_boxes, int).reshape(-1, 4)
            for (x0, y0, x1, y1), s in zip(bx, sensed[i]):
                if s:
                    occ[y0:y1, x0:x1] = True
            part = type(sc)(sc.name, GridMap(occ, sc.grid_map.resolution, sc.grid_map.origin, sc.grid_map.name),
                            sc.start, sc.goal, bx[~sensed[i]] if len(bx) else bx,
                            _advance(sc.moving, used[i] * config.dt), sc.profile, sc.seed, sc.description)
            worlds.append(world_for(part))
            sub_rows.append(routes[i] if routes[i] is not None else goals[i][None])
        subgoals, n_sub = _pad_subgoals(sub_rows)
        # straight to the compiled episode: a resumed pose may legitimately touch a moving disc,
        # which run_episodes' start check would reject
        stacked = stack_worlds(worlds)
        fn = _episode_fn(config, chunk, True, "batched")
        rows = {"world": stacked, "start": np.asarray(pose, np.float32),
                "goal": np.asarray(goals, np.float32), "subgoals": np.asarray(subgoals, np.float32),
                "n": np.asarray(n_sub, np.int32), "t0": np.zeros(b_n, np.float32),
                "sensed": np.zeros(stacked.box_valid.shape, bool)}
        (res, tr), _, _ = sharded_call(
            ("dwa-replan", config, chunk),
            lambda r, _: fn(r["world"], r["start"], r["goal"], r["subgoals"], r["n"], r["t0"], r["sensed"]),
            rows, (), devices=devices, device_batch=group)
        valid = np.asarray(tr.valid).astype(bool)
        for i, sc in enumerate(scenarios):
            if done[i]:
                continue
            k = int(valid[i].sum())
            k = min(k, max_steps - used[i])
            if k > 0:
                sl = slice(used[i], used[i] + k)
                for f in fields:
                    src = np.asarray(getattr(tr, f))[i, :k]
                    out[f][i, sl] = src + (used[i] * config.dt if f == "t" else 0.0)
                last = np.asarray([tr.x[i, k - 1], tr.y[i, k - 1], tr.theta[i, k - 1], tr.v[i, k - 1],
                                   tr.w[i, k - 1]], np.float32)
                driven = np.stack([np.asarray(tr.x)[i, :k], np.asarray(tr.y)[i, :k]], 1)
                sensed[i] |= _sensed_boxes(boxes_m[i], driven, config.sensor_range)
                target = int(np.asarray(tr.target)[i, k - 1])
                if routes[i] is not None and len(routes[i]) > 1:
                    routes[i] = routes[i][min(target, len(routes[i]) - 1):]
                pose[i] = last
                used[i] += k
            if bool(res.reached[i]):
                reached[i], done[i] = True, True
                continue
            if bool(res.collision[i]):
                collision[i], done[i] = True, True
                continue
            now = used[i] * config.dt
            d = float(np.hypot(*(pose[i, :2] - goals[i])))
            if d < best_d[i] - config.stuck_progress:
                best_d[i], t_best[i] = d, now
            is_stuck = now - t_best[i] > config.stuck_time
            gm = sc.grid_map
            occ = sc.grid_map.occupancy.copy()
            for (x0, y0, x1, y1), s in zip(np.asarray(sc.unknown_boxes, int).reshape(-1, 4), sensed[i]):
                if s:
                    occ[y0:y1, x0:x1] = True
            infl = inflate_occupancy(occ, config.radius / gm.resolution)
            blocked = routes[i] is not None and _route_blocked(infl, gm, pose[i, :2], routes[i])
            if (blocked or is_stuck) and replans[i] < max_replans:
                here = tuple(int(v) for v in np.floor(gm.to_grid(pose[i, :2])))
                here = _nearest_free(occ, here)
                known = GridMap(occ, gm.resolution, gm.origin, gm.name)
                rs = type(sc)(sc.name, known, here, sc.goal, sc.unknown_boxes, sc.moving, sc.profile, sc.seed,
                              sc.description)
                try:
                    (plan,) = global_plans(rs, algo, [int(seeds[i]) + 7919 * (replans[i] + 1)], global_config)
                except InputError:
                    plan = None
                replans[i] += 1
                if plan is not None and plan.success:
                    routes[i] = subgoals_from_path(known, plan.path, config)
                    best_d[i], t_best[i] = d, now
            elif is_stuck:
                stuck[i], done[i] = True, True
            if used[i] >= max_steps:
                done[i] = True
    out.update(reached=reached, collision=collision, stuck=stuck, steps=used, replans=replans)
    return out


def _advance(moving: np.ndarray, seconds: float) -> np.ndarray:
    mov = np.asarray(moving, float).reshape(-1, 7).copy()
    mov[:, 6] += seconds
    return mov
