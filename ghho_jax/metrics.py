"""Path metrics shared by every planner and evaluation (the paper's Tables 4-7 and 10-12).

Definitions (the paper leaves them vague; these are ours, see ``docs/metrics.md``):

* **length**: sum of segment lengths, in metres (grid cells x resolution).
* **turns**: the polyline is first cleaned (zero-length segments dropped, collinear points merged:
  a vertex whose heading change is at most ``angle_tol`` is removed); optionally it is simplified
  with Ramer-Douglas-Peucker at ``simplify_tol`` cells (for dense DWA trajectories). ``turns`` is
  the number of remaining interior vertices, each of which changes heading by more than
  ``angle_tol``.
* **smoothness**: the sum and the maximum of the absolute heading change over the interior
  vertices (radians), after dropping zero-length segments.
* **safety**: the exact minimum clearance between the path and the blocked set (metres), compared
  with the robot radius; ``collision_free`` is the exact segment rule of :mod:`ghho_jax.geometry`
  for radius 0, and ``min_clearance >= radius`` otherwise.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ghho_jax.geometry import GridIndex, path_clearance, polyline_free

DEFAULT_ANGLE_TOL = math.radians(1.0)


def _as_path(points: Any) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) > 1:
        keep = np.ones(len(pts), bool)
        keep[1:] = np.any(np.abs(np.diff(pts, axis=0)) > 1e-12, axis=1)
        pts = pts[keep]
    return pts


def path_length(points: Any, resolution: float = 1.0) -> float:
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(pts) < 2:
        return 0.0
    return float(np.hypot(*np.diff(pts, axis=0).T).sum() * resolution)


def heading_changes(points: Any) -> np.ndarray:
    """Absolute heading change (radians, in [0, pi]) at each interior vertex."""
    pts = _as_path(points)
    if len(pts) < 3:
        return np.zeros(0)
    d = np.diff(pts, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    dh = np.diff(h)
    return np.abs((dh + np.pi) % (2 * np.pi) - np.pi)


def merge_collinear(points: Any, angle_tol: float = DEFAULT_ANGLE_TOL) -> np.ndarray:
    """Drop repeated points and vertices whose heading change is at most ``angle_tol``.

    Removal is greedy from the start, re-measuring against the last kept point, so a slow drift
    of many tiny bends still shows up once it exceeds the tolerance."""
    pts = _as_path(points)
    if len(pts) < 3:
        return pts
    kept = [pts[0]]
    for i in range(1, len(pts) - 1):
        a, b, c = kept[-1], pts[i], pts[i + 1]
        h1 = math.atan2(b[1] - a[1], b[0] - a[0])
        h2 = math.atan2(c[1] - b[1], c[0] - b[0])
        dh = abs((h2 - h1 + math.pi) % (2 * math.pi) - math.pi)
        if dh > angle_tol:
            kept.append(b)
    kept.append(pts[-1])
    return np.asarray(kept)


def simplify_rdp(points: Any, tol: float) -> np.ndarray:
    """Ramer-Douglas-Peucker simplification (tolerance in the points' units)."""
    pts = _as_path(points)
    if len(pts) < 3 or tol <= 0:
        return pts
    keep = np.zeros(len(pts), bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(pts) - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = pts[i], pts[j]
        seg = b - a
        norm = math.hypot(*seg)
        mid = pts[i + 1:j]
        if norm < 1e-12:
            dist = np.hypot(*(mid - a).T)
        else:
            dist = np.abs(seg[0] * (mid[:, 1] - a[1]) - seg[1] * (mid[:, 0] - a[0])) / norm
        k = int(np.argmax(dist))
        if dist[k] > tol:
            m = i + 1 + k
            keep[m] = True
            stack.append((i, m))
            stack.append((m, j))
    return pts[keep]


def count_turns(points: Any, angle_tol: float = DEFAULT_ANGLE_TOL, simplify_tol: float = 0.0) -> int:
    pts = simplify_rdp(points, simplify_tol) if simplify_tol > 0 else points
    return max(len(merge_collinear(pts, angle_tol)) - 2, 0)


def key_points(points: Any, angle_tol: float = DEFAULT_ANGLE_TOL) -> np.ndarray:
    """Start, turning points and goal of a polyline (collinear vertices merged). The route the
    controller follows is reduced by :func:`ghho_jax.nav.setup.sight_key_points` instead."""
    return merge_collinear(points, angle_tol)


@dataclasses.dataclass(frozen=True)
class PathMetrics:
    length: float
    turns: int
    smoothness_sum: float
    smoothness_max: float
    min_clearance: float
    collision_free: bool

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def evaluate_path(occupancy: np.ndarray, points: Any, *, resolution: float = 1.0,
                  robot_radius: float = 0.0, angle_tol: float = DEFAULT_ANGLE_TOL,
                  simplify_tol: float = 0.0, index: GridIndex | None = None) -> PathMetrics:
    """All path metrics of one polyline in grid coordinates. ``robot_radius`` is in metres."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    dh = heading_changes(pts)
    clearance = path_clearance(occupancy, pts) * resolution
    if robot_radius > 0:
        free = clearance >= robot_radius
    else:
        idx = index if index is not None else GridIndex.build(occupancy)
        free = bool(polyline_free(idx, pts)) if len(pts) > 1 else bool(
            polyline_free(idx, np.stack([pts[0], pts[0]])))
    return PathMetrics(
        length=path_length(pts, resolution),
        turns=count_turns(pts, angle_tol, simplify_tol),
        smoothness_sum=float(dh.sum()),
        smoothness_max=float(dh.max()) if len(dh) else 0.0,
        min_clearance=float(clearance),
        collision_free=bool(free),
    )
