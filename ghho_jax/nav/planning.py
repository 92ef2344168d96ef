"""Global plans for navigation: the configured planner with the robot's clearance, and replanning.

Every plan keeps ``radius + plan_margin`` from the known obstacles (planner option
``clearance``, in cells); where the map leaves no such way (a one-cell door for a wide robot) it
is planned again with the radius plus 0.02 m. A replan (``ghho-dwa-replan``) plans from the
robot's position on what it knows: the known map plus the unknown boxes it has sensed (never the
moving discs). Where the planner finds no path at either margin, an exact planner on that map
(``anyangle``, radius = robot radius) decides whether a way exists at all: if not, the episode
ends with "no way left"; if so, the episode keeps its route (the planner failed, not the world).
A path found is a way (it keeps more than the radius), so the exact test runs only after a failed
plan. The requests of one pause are planned as one batch (``Replanner.many``).
"""
from __future__ import annotations

import json
from typing import Any, Sequence

import numpy as np

from ghho_jax.dwa import controller as ctl
from ghho_jax.errors import InputError
from ghho_jax.maps import GridMap
from ghho_jax.nav import setup

TIGHT_MARGIN = 0.02    # m beyond the radius where the comfortable margin leaves no way
KEEP = "keep"          # a replanner's answer: keep the current route


def plan_config(algo: str, cfg: ctl.ControllerConfig, grid_map: GridMap, margin: float,
                extra: dict[str, Any] | None) -> dict[str, Any]:
    """The planner's config for a plan with ``radius + margin`` of clearance."""
    c = dict(extra or {})
    clear = (cfg.radius + margin) / grid_map.resolution
    if algo == "anyangle":
        c["radius_m"] = (cfg.radius + margin)
    else:
        c["clearance"] = clear
    return c


def _call(algo: str, grid_map: GridMap, starts, goals, seeds, config) -> list[Any]:
    from ghho_jax.planning import get_planner, get_planner_many

    if _each_form(algo) is not None:   # the programs the replans use too (one per encoding)
        return _each(algo, [grid_map] * len(starts), list(starts), list(goals), list(seeds), config)
    many = get_planner_many(algo)
    if many is not None and len(starts) > 1:
        return many(grid_map, list(starts), list(goals), seeds=list(seeds), config=dict(config))
    plan = get_planner(algo)
    out = []
    for s, g, sd in zip(starts, goals, seeds):
        out.extend(plan(grid_map, s, g, seeds=[int(sd)], config=dict(config)))
    return out


_CACHE: dict[Any, Any] = {}


def clear_cache() -> None:
    """Forget the memoised global plans of :func:`plan_paths` (e.g. between two configs)."""
    _CACHE.clear()


def _each_form(algo: str):
    from ghho_jax.planning import get_planner_each

    return get_planner_each(algo)


def _each(algo: str, maps, starts, goals, seeds, config) -> list[Any]:
    """``algo``'s batched form over different maps on problem i = (maps[i], starts[i], goals[i],
    seeds[i])."""
    return _each_form(algo)(maps, starts, goals, seeds=seeds, config=dict(config))


def plan_paths(scenarios: Sequence[Any], algo: str, seeds: Sequence[int],
               cfg: ctl.ControllerConfig, extra: dict[str, Any] | None = None) -> list[Any]:
    """The global plan of every (scenario, seed) on its known map (module docstring), batched per
    map; memoised per process on (map, start, goal, algo, seed, config)."""
    key_cfg = json.dumps(dict(extra or {}), sort_keys=True, default=str)
    out: list[Any] = [None] * len(scenarios)
    for margin in (cfg.plan_margin, TIGHT_MARGIN):
        todo = [i for i in range(len(scenarios)) if out[i] is None or not out[i].success]
        if not todo:
            break
        keys = {i: (hash(scenarios[i].grid_map), tuple(scenarios[i].start), tuple(scenarios[i].goal),
                    algo, int(seeds[i]), key_cfg, round(cfg.radius + margin, 6)) for i in todo}
        need = [i for i in todo if keys[i] not in _CACHE]
        by_map: dict[int, list[int]] = {}
        for i in need:
            by_map.setdefault(id(scenarios[i].grid_map), []).append(i)
        for idx in by_map.values():
            gm = scenarios[idx[0]].grid_map
            got = _call(algo, gm, [scenarios[i].start for i in idx], [scenarios[i].goal for i in idx],
                        [seeds[i] for i in idx], plan_config(algo, cfg, gm, margin, extra))
            for i, p in zip(idx, got):
                _CACHE[keys[i]] = p
        if len(_CACHE) > 200_000:
            _CACHE.clear()
        for i in todo:
            p = _CACHE.get(keys[i])
            if p is not None and (out[i] is None or p.success):
                out[i] = p
    return out


def known_occupancy(scenario: Any, sensed: np.ndarray) -> np.ndarray:
    """The known map plus the sensed unknown boxes (cells)."""
    occ = scenario.grid_map.occupancy.copy()
    for (x0, y0, x1, y1), s in zip(np.asarray(scenario.unknown_boxes, int).reshape(-1, 4), sensed):
        if s:
            occ[y0:y1, x0:x1] = True
    return occ


def disc_sweeps(scenario: Any, which: Sequence[int]) -> np.ndarray:
    """The cells (bool map) within its radius of the sweep segment of each moving disc in
    ``which`` (option ``avoid_discs``, :class:`~ghho_jax.dwa.controller.ControllerConfig`)."""
    from ghho_jax.geometry import segment_square_distance

    gm = scenario.grid_map
    out = np.zeros(gm.occupancy.shape, bool)
    mov = np.asarray(scenario.moving, float).reshape(-1, 7)
    ys, xs = np.mgrid[0:gm.occupancy.shape[0], 0:gm.occupancy.shape[1]]
    lo = np.stack([xs.ravel(), ys.ravel()], 1).astype(float)
    for k in which:
        a, b, r = mov[k, 0:2], mov[k, 2:4], mov[k, 5] / gm.resolution
        d = segment_square_distance(a[None], b[None], lo)
        out |= (d < r).reshape(out.shape)
    return out


def near_discs(scenario: Any, xy_m: np.ndarray, t: float, distance_m: float) -> set[int]:
    """The moving discs whose edge is within ``distance_m`` of the point ``xy_m`` at time ``t``."""
    from ghho_jax.scenarios import moving_position

    mov_m = setup.moving_metres(scenario)
    if not len(mov_m):
        return set()
    pos = moving_position(mov_m, float(t))
    gap = np.hypot(*(pos - np.asarray(xy_m, float)[None]).T) - mov_m[:, 5]
    return {int(k) for k in np.nonzero(gap <= distance_m)[0]}


def _start_cell(occ: np.ndarray, gm: GridMap, xy: np.ndarray, radius_cells: float) -> tuple[int, int] | None:
    """The free cell nearest to ``xy`` (m) whose centre keeps ``radius_cells`` of clearance."""
    from ghho_jax.geometry import inflate_occupancy

    free = ~inflate_occupancy(occ, radius_cells)
    g = gm.to_grid(np.asarray(xy, float))
    cells = np.argwhere(free)
    if len(cells) == 0:
        return None
    d = np.hypot(cells[:, 1] + 0.5 - g[0], cells[:, 0] + 0.5 - g[1])
    y, x = cells[int(np.argmin(d))]
    return int(x), int(y)


def no_way(occ: np.ndarray, gm: GridMap, start: tuple[int, int], goal: tuple[int, int],
           radius_m: float) -> bool:
    """Exact: no path of clearance ``radius_m`` from the start cell to the goal cell."""
    from ghho_jax.reference.anyangle import anyangle

    if occ[start[1], start[0]] or occ[goal[1], goal[0]]:
        return True
    path, _ = anyangle(occ, start, goal, radius=radius_m / gm.resolution)
    return path is None


class Replanner:
    """Answers the runner's replanning requests (module docstring). Counts its calls and the
    planner's failures (``calls``, ``failed``, ``no_way``)."""

    def __init__(self, scenarios: Sequence[Any], algo: str, seeds: Sequence[int],
                 cfg: ctl.ControllerConfig, extra: dict[str, Any] | None = None,
                 route_size: int | None = None):
        self.scenarios = list(scenarios)
        self.algo = algo
        self.seeds = [int(s) for s in seeds]
        self.cfg = cfg
        self.extra = dict(extra or {})
        self.route_size = route_size
        self.calls = np.zeros(len(self.scenarios), int)
        self.failed = np.zeros(len(self.scenarios), int)
        self.no_way = np.zeros(len(self.scenarios), bool)
        self.avoid: list[set[int]] = [set() for _ in self.scenarios]   # option avoid_discs

    def __call__(self, i: int, robot: np.ndarray, sensed: np.ndarray, t: float) -> Any:
        """A new route, ``None`` (no way left) or ``KEEP`` (keep the current route)."""
        return self.many([(i, robot, sensed, t)])[0]

    def many(self, requests: Sequence[tuple[int, np.ndarray, np.ndarray, float]]) -> list[Any]:
        """The answers to the requests ``(episode, pose, sensed, t)`` of one pause: the ones the
        planner must answer are planned as one batch per margin where the planner has a batched
        form for different maps (``ghho``, ``ghho+``, ``hho``)."""
        cfg = self.cfg
        out: list[Any] = [KEEP] * len(requests)
        todo = []          # (j, known map, start cell, goal cell, seed, robot xy)
        exact = {}         # j -> (known occupancy, start cell, goal cell) for the way test
        for j, (i, robot, sensed, t) in enumerate(requests):
            sc = self.scenarios[i]
            gm = sc.grid_map
            self.calls[i] += 1
            occ = known_occupancy(sc, sensed)
            known = GridMap(occ, gm.resolution, gm.origin, gm.name)
            start = _start_cell(occ, gm, robot[:2], cfg.radius / gm.resolution)
            goal = tuple(int(v) for v in sc.goal)
            if start is None:
                self.no_way[i] = True
                out[j] = None
                continue
            exact[j] = (occ, start, goal)
            if cfg.avoid_discs > 0:
                known, start = self._with_disc_sweeps(i, occ, known, start, goal, robot, t)
            todo.append((j, known, start, goal, self.seeds[i] + 7919 * int(self.calls[i]),
                         np.asarray(robot[:2], float)))
        for margin in (cfg.plan_margin, TIGHT_MARGIN):
            if not todo:
                break
            got = self._plan(todo, margin)
            left = []
            for item, p in zip(todo, got):
                j, known, _, _, _, xy = item
                if p is not None and p.success:
                    out[j] = setup.route_from_path(
                        known, p.path, tolerance_m=cfg.plan_margin, clearance_m=cfg.radius,
                        start_m=xy, size=None,
                        keypoint_clearance_m=cfg.keypoint_clearance if cfg.key_points else 0.0)
                else:
                    left.append(item)
            todo = left
        for j, *_ in todo:      # the planner found no way: is there none (exact)?
            i = requests[j][0]
            occ, start, goal = exact[j]
            if no_way(occ, self.scenarios[i].grid_map, start, goal, cfg.radius):
                self.no_way[i] = True
                out[j] = None
            else:
                self.failed[i] += 1
        return out

    def _with_disc_sweeps(self, i, occ, known, start, goal, robot, t):
        """Option ``avoid_discs``: ``(map, start cell)`` with the sweeps of the discs near the
        robot now or at an earlier replan blocked, where that leaves a start cell the robot can
        reach and a way (exact, the robot radius) to the goal; else ``(known, start)`` unchanged.
        The start cell is next to the robot's (at most a diagonal step away), or, for a robot
        standing in or beside a sweep, the nearest cell clear of it within the disc's radius plus
        the robot's and 1.5 cells, on a straight segment that keeps the robot radius from the known
        map (the route leaves the sweep that way; without it a robot pinned in a door that a
        disc patrols got the same route through the door at every replan)."""
        from ghho_jax.geometry import segments_clearance

        sc = self.scenarios[i]
        gm = sc.grid_map
        self.avoid[i] |= near_discs(sc, robot[:2], t, self.cfg.avoid_discs)
        if not self.avoid[i]:
            return known, start
        which = sorted(self.avoid[i])
        sweeps = disc_sweeps(sc, which)
        blocked = occ | sweeps
        r = self.cfg.radius / gm.resolution
        s2 = _start_cell(blocked, gm, robot[:2], r)
        if s2 is None or blocked[goal[1], goal[0]]:
            return known, start
        if max(abs(s2[0] - start[0]), abs(s2[1] - start[1])) > 1:
            g = gm.to_grid(np.asarray(robot[:2], float))
            c = np.array([s2[0] + 0.5, s2[1] + 0.5])
            disc_r = float(np.max(np.asarray(sc.moving, float).reshape(-1, 7)[which, 5]))
            reach = disc_r / gm.resolution + r + 1.5
            if (np.hypot(*(c - g)) > reach
                    or segments_clearance(occ, g[None], c[None], limit=r)[0] < r - 1e-9):
                return known, start
        if no_way(blocked, gm, s2, goal, self.cfg.radius):
            return known, start
        return GridMap(blocked, gm.resolution, gm.origin, gm.name), s2

    def _plan(self, todo, margin: float) -> list[Any]:
        from ghho_jax.planning import get_planner

        config = plan_config(self.algo, self.cfg, todo[0][1], margin, self.extra)
        maps, starts, goals, seeds = ([t[k] for t in todo] for k in (1, 2, 3, 4))
        if _each_form(self.algo) is not None:
            try:
                return _each(self.algo, maps, starts, goals, seeds, config)
            except InputError:
                return [None] * len(todo)
        got = []
        for m, s, g, sd in zip(maps, starts, goals, seeds):
            try:
                (p,) = get_planner(self.algo)(m, s, g, seeds=[sd], config=dict(config))
            except InputError:
                p = None
            got.append(p)
        return got
