"""From a scenario to what the controller needs: the DWA world, the start pose, the route.

* :func:`world_for` -- the scenario's known map, unknown boxes and moving discs in metres (the
  truth the episode runs in; the robot knows the boxes only once sensed).
* :func:`route_from_path` -- a global path (grid coordinates) as the controller's route in metres:
  from the start cell's centre to the goal cell's centre, simplified by Ramer-Douglas-Peucker
  within ``tolerance`` (the plan's margin: the simplified route stays within the margin of the
  plan, so it keeps at least the robot radius of clearance) and checked segment by segment
  (a simplified segment that loses clearance is split back at the original vertices).
* :func:`start_pose` -- the start cell's centre, facing the first route point.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from ghho_jax.dwa import controller as ctl
from ghho_jax.errors import InputError

MAX_UNKNOWN = 8
MAX_MOVING = 8


def world_for(scenario: Any, *, max_unknown: int = 1, max_moving: int = 1):
    """The DWA world of a scenario (metres); obstacle slots padded to at least the given counts."""
    from ghho_jax.dwa.world import make_world

    gm = scenario.grid_map
    boxes = np.asarray(scenario.unknown_boxes, float).reshape(-1, 4)
    boxes_m = np.concatenate([gm.to_world(boxes[:, :2]), gm.to_world(boxes[:, 2:])], axis=1) \
        if len(boxes) else np.zeros((0, 4))
    mov_m = moving_metres(scenario)
    return make_world(gm, unknown_boxes=boxes_m, moving=mov_m,
                      max_unknown=max(max_unknown, len(boxes_m), 1),
                      max_moving=max(max_moving, len(mov_m), 1))


def moving_metres(scenario: Any) -> np.ndarray:
    """The scenario's moving discs (k, 7) with their sweep ends in metres (speed m/s, radius m,
    phase s as given)."""
    gm = scenario.grid_map
    mov = np.asarray(scenario.moving, float).reshape(-1, 7)
    if not len(mov):
        return np.zeros((0, 7))
    return np.concatenate([gm.to_world(mov[:, 0:2]), gm.to_world(mov[:, 2:4]), mov[:, 4:7]], axis=1)


def obstacle_slots(scenarios: Sequence[Any]) -> dict[str, int]:
    """Slot counts that fit every scenario of a batch (so their worlds stack)."""
    nu = max([len(np.asarray(sc.unknown_boxes).reshape(-1, 4)) for sc in scenarios] + [1])
    nm = max([len(np.asarray(sc.moving).reshape(-1, 7)) for sc in scenarios] + [1])
    return {"max_unknown": nu, "max_moving": nm}


def batch_world(scenarios: Sequence[Any]):
    """One world for a batch: shared when all episodes run one scenario, the obstacles stacked
    when they share a known map, everything stacked otherwise."""
    from ghho_jax.dwa.world import shares_map, stack_obstacles
    from ghho_jax.dwa.world import stack_worlds

    first = scenarios[0]
    slots = obstacle_slots(scenarios)
    if all(sc is first for sc in scenarios):
        return world_for(first, **slots)
    cache: dict[int, Any] = {}
    worlds = []
    for sc in scenarios:
        if id(sc) not in cache:
            cache[id(sc)] = world_for(sc, **slots)
        worlds.append(cache[id(sc)])
    return stack_obstacles(worlds) if shares_map(worlds) else stack_worlds(worlds)


def cell_centre(grid_map: Any, cell: Any) -> np.ndarray:
    return grid_map.to_world(np.asarray(cell, float) + 0.5)


def start_pose(scenario: Any, toward: np.ndarray | None = None) -> np.ndarray:
    """(5,) the start cell's centre facing ``toward`` (m; default the goal), at rest."""
    gm = scenario.grid_map
    xy = cell_centre(gm, scenario.start)
    target = cell_centre(gm, scenario.goal) if toward is None else np.asarray(toward, float)
    if np.hypot(*(target - xy)) < 1e-9:
        target = cell_centre(gm, scenario.goal)
    theta = math.atan2(target[1] - xy[1], target[0] - xy[0])
    return np.array([xy[0], xy[1], theta, 0.0, 0.0], np.float32)


def _segment_clear(occ: np.ndarray, a: np.ndarray, b: np.ndarray, clearance: float) -> bool:
    """Exact: the segment a-b (grid coords) keeps ``clearance`` (cells) from every blocked
    square and the map outside."""
    from ghho_jax.geometry import segments_clearance

    return bool(segments_clearance(occ, a, b, limit=clearance)[0] >= clearance - 1e-9)


def simplify(occ: np.ndarray, path: np.ndarray, tolerance: float, clearance: float) -> np.ndarray:
    """RDP within ``tolerance`` (cells), then every simplified segment whose exact clearance is
    below ``clearance`` (cells) is replaced by the original vertices it spans."""
    from ghho_jax.metrics import simplify_rdp

    path = np.asarray(path, float)
    if len(path) < 3 or tolerance <= 0:
        return path
    simple = simplify_rdp(path, tolerance)
    if clearance <= 0:
        return simple
    # indices of the kept vertices in the original path
    idx = []
    j = 0
    for p in simple:
        while j < len(path) and np.hypot(*(path[j] - p)) > 1e-12:
            j += 1
        idx.append(min(j, len(path) - 1))
    out = [path[idx[0]]]
    for a, b in zip(idx[:-1], idx[1:]):
        if b > a + 1 and not _segment_clear(occ, path[a], path[b], clearance):
            out.extend(path[a + 1:b + 1])
        else:
            out.append(path[b])
    return np.asarray(out)


def sight_key_points(occ: np.ndarray, path: np.ndarray, clearance: float) -> np.ndarray:
    """The key points of a path (grid coords): from each kept vertex, the farthest later vertex
    that the straight segment reaches keeping ``clearance`` (cells) from the known map (the
    usual redundant-node removal); where no segment keeps it (a one-cell door), the next vertex.
    The candidates are tested farthest first, 32 at a time
    (:func:`ghho_jax.geometry.segments_clearance`)."""
    from ghho_jax.geometry import segments_clearance

    path = np.asarray(path, float)
    if len(path) < 3 or clearance <= 0:
        return path
    out, i, n = [path[0]], 0, len(path)
    while i < n - 1:
        j = i + 1
        for hi in range(n - 1, i + 1, -32):            # j = hi, hi - 1, ..., > i + 1
            js = np.arange(hi, max(i + 1, hi - 32), -1)
            free = segments_clearance(occ, np.broadcast_to(path[i], (len(js), 2)), path[js],
                                      limit=clearance) >= clearance - 1e-9
            if free.any():
                j = int(js[np.argmax(free)])
                break
        out.append(path[j])
        i = j
    return np.asarray(out)


def route_from_path(grid_map: Any, path_grid: Any, *, tolerance_m: float = 0.0,
                    clearance_m: float = 0.0, start_m: np.ndarray | None = None,
                    size: int | None = None, keypoint_clearance_m: float = 0.0) -> ctl.Route:
    """The controller's route of a global path in grid coordinates (module docstring);
    ``start_m`` (m) is prepended when given (a replan from the robot's position);
    ``keypoint_clearance_m`` > 0 reduces the path to its :func:`sight_key_points` first."""
    path = np.asarray(path_grid, float).reshape(-1, 2)
    if len(path) == 0:
        raise InputError("path", path.tolist(), "empty path")
    res = grid_map.resolution
    path = sight_key_points(grid_map.occupancy, path, keypoint_clearance_m / res)
    path = simplify(grid_map.occupancy, path, tolerance_m / res, clearance_m / res)
    pts = grid_map.to_world(path)
    if start_m is not None:
        pts = np.concatenate([np.asarray(start_m, float).reshape(1, 2), pts])
    return ctl.make_route(pts, size)


def goal_route(scenario: Any, size: int | None = None) -> ctl.Route:
    """The route of the plain DWA: the goal alone (its only key point)."""
    gm = scenario.grid_map
    return ctl.make_route(np.stack([cell_centre(gm, scenario.start), cell_centre(gm, scenario.goal)]),
                          size)
