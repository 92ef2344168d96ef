"""Navigation scenarios (Sec. 4.3-4.4): a known map, start and goal, unknown static obstacles the
planner does not know, and moving obstacles.

Named scenarios
---------------
* ``unknown-0``, ``unknown-1``, ``unknown-many``: Sec. 4.3.1 on ``paper-50``, start (0, 0) (the
  paper's 1-based (1, 1)), goal (49, 49), with zero, one and three unknown boxes placed ON the
  global route of the default GHHO (``GHHO_ROUTE_PAPER50``), at fixed fractions of its length
  (Figs. 13-15: the paper puts them on its own planner's path).
* ``dynamic-1`` … ``dynamic-4``: Sec. 4.3.2 on ``paper-50``, with unknown static boxes and moving
  discs that sweep back and forth across that route (Figs. 17-18):
  1: one unknown box and one moving disc; 2: one unknown box and two moving discs;
  3: a continuous unknown wall across the path and one moving disc ("avoiding continuous
  obstacles", Fig. 17c); 4: three unknown boxes and three moving discs.
  Each disc is timed (its ``phase``) to be on the route when a robot moving at ``nominal_speed``
  along it would arrive there, so the encounter really happens.
* ``lab``: Sec. 4.4, the indoor room with six boxes (all known: the robot scanned the room).

``random_scenario(grid_map, seed, ...)`` draws start and goal, ``n_unknown`` boxes on or near the
known shortest path (each on cells that are free, so boxes never overlap the map or each other) and
``n_moving`` discs crossing it. With ``max_detour = f`` every box must also leave a way round
that is at most ``(1 + f)`` times the known shortest length (8-connected, robot-inflated): a
*passable* box, which a local planner can avoid, not one that closes a corridor (which only a
global replan gets past). Nothing is placed within ``keep_out`` cells
of the start or the goal, and the goal stays reachable (8-connected, on the true map inflated by
the robot radius) or the draw is repeated; if it cannot be done an :class:`InputError` names the
count that does not fit. Randomness is a NumPy ``Generator`` seeded with the scenario seed
(host-side data, not a JAX computation).

Units: positions are grid coordinates (cells; cell (x, y) is [x, x+1] x [y, y+1]); speeds in
m/s, radii in metres. An unknown box is a block of whole cells ``[x0, x1) x [y0, y1)``.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ghho_jax.errors import InputError, check_number
from ghho_jax.maps import GridMap, builtin_scenario


class ScenarioError(InputError):
    """A random scenario that cannot be made on this map (reported per seed, not a bad input)."""


DEFAULT_PROFILE = "paper"


@dataclasses.dataclass(frozen=True, eq=False)
class Scenario:
    name: str
    grid_map: GridMap                      # what the planner knows
    start: tuple[int, int]
    goal: tuple[int, int]
    unknown_boxes: np.ndarray              # (k, 4) int cells [x0, y0, x1, y1), hidden from the planner
    moving: np.ndarray                     # (m, 7) [sx, sy, ex, ey, speed m/s, radius m, phase s]
    profile: str = DEFAULT_PROFILE
    seed: int | None = None
    description: str = ""

    def true_occupancy(self) -> np.ndarray:
        occ = self.grid_map.occupancy.copy()
        for x0, y0, x1, y1 in np.asarray(self.unknown_boxes, int).reshape(-1, 4):
            occ[y0:y1, x0:x1] = True
        return occ

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "map": self.grid_map.name, "start": list(self.start),
                "goal": list(self.goal), "unknown_boxes": np.asarray(self.unknown_boxes).tolist(),
                "moving": np.asarray(self.moving).tolist(), "profile": self.profile, "seed": self.seed}


def moving_position(moving: np.ndarray, t: Any, xp: Any = np) -> Any:
    """Positions (m, 2) at time ``t`` (s) of discs going back and forth between start and end.

    A pure function of time: travelled distance ``s = speed * (t + phase)`` folded into
    ``[0, 2L]`` (ping-pong). Works with NumPy and ``jax.numpy``."""
    m = xp.asarray(moving)
    a, b = m[:, 0:2], m[:, 2:4]
    speed, phase = m[:, 4], m[:, 6]
    seg = b - a
    length = xp.sqrt((seg ** 2).sum(-1))
    safe = xp.where(length > 0, length, 1.0)
    s = xp.mod(speed * (t + phase), 2 * safe)
    u = xp.where(s <= safe, s, 2 * safe - s) / safe
    u = xp.where(length > 0, u, 0.0)
    return a + u[:, None] * seg


def _robot_radius(profile: str) -> float:
    from ghho_jax.dwa import default_config

    return float(default_config(profile=profile).radius)


def _route_length(occ: np.ndarray, start, goal, radius_m: float, resolution: float) -> float | None:
    """8-connected shortest length (cells) on ``occ`` inflated by the robot radius; None if none."""
    from ghho_jax.geometry import inflate_occupancy
    from ghho_jax.reference import astar

    occ = inflate_occupancy(occ, radius_m / resolution)
    if occ[start[1], start[0]] or occ[goal[1], goal[0]]:
        return None
    path, length = astar(occ, start, goal)
    return None if path is None else float(length)


def _reachable(occ: np.ndarray, start, goal, radius_m: float, resolution: float) -> bool:
    return _route_length(occ, start, goal, radius_m, resolution) is not None


def _known_path(grid_map: GridMap, start, goal) -> np.ndarray:
    from ghho_jax.reference import astar

    path, _ = astar(grid_map.occupancy, start, goal)
    if path is None:
        raise InputError("goal", goal, "unreachable from the start on the known map")
    return path


def _point_at(path: np.ndarray, frac: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Point at arc-length fraction ``frac`` of a polyline, its unit direction and arc length."""
    seg = np.diff(path, axis=0)
    lens = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(lens)])
    s = frac * cum[-1]
    i = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1))
    u = (s - cum[i]) / max(lens[i], 1e-12)
    d = seg[i] / max(lens[i], 1e-12)
    return path[i] + u * seg[i], d, s


def _box_at(point: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    w, h = size
    x0 = int(np.floor(point[0] - w / 2 + 0.5))
    y0 = int(np.floor(point[1] - h / 2 + 0.5))
    return np.array([x0, y0, x0 + w, y0 + h])


def _clip_box(box: np.ndarray, grid_map: GridMap) -> np.ndarray:
    x0, y0, x1, y1 = box
    return np.array([max(x0, 0), max(y0, 0), min(x1, grid_map.width), min(y1, grid_map.height)])


def _near(box: np.ndarray, cell, keep_out: int) -> bool:
    x0, y0, x1, y1 = box
    cx, cy = cell
    return (x0 - keep_out <= cx < x1 + keep_out) and (y0 - keep_out <= cy < y1 + keep_out)


_FIELD: list[Any] = [None, None]


def _known_field(grid_map: GridMap) -> np.ndarray:
    """The known map's clearance field in metres (4 samples per cell), kept for the last map."""
    from ghho_jax.geometry import clearance_field

    if _FIELD[0] is not grid_map.occupancy:
        _FIELD[:] = [grid_map.occupancy, clearance_field(grid_map.occupancy, 4) * grid_map.resolution]
    return _FIELD[1]


def _disc_sweep(grid_map: GridMap, path: np.ndarray, frac: float, amplitude: float, speed: float,
                radius: float, nominal_speed: float, direction: str = "across") -> np.ndarray:
    """A disc sweeping through the path point at ``frac`` -- ``"across"`` the path, ``"along"``
    it, or along the grid axis nearest to it (``"axis"``: aisles) -- as far as ``amplitude``
    cells each way while it keeps clear of the known map, timed to meet a robot that drives
    at ``nominal_speed``."""
    from ghho_jax.geometry import sample_field

    p, d, s = _point_at(path, frac)
    if direction == "across":
        n = np.array([-d[1], d[0]])
    elif direction == "along":
        n = d
    else:
        n = np.array([1.0, 0.0]) if abs(d[0]) >= abs(d[1]) else np.array([0.0, 1.0])
    field = _known_field(grid_map)
    ends = []
    for sign in (-1.0, 1.0):
        amp = amplitude
        while amp > 0.5:
            pts = p + sign * np.linspace(0, amp, 32)[:, None] * n
            if np.all(sample_field(field, 4, pts) >= radius):
                break
            amp -= 0.5
        ends.append(p + sign * max(amp, 0.0) * n)
    a, b = ends
    half = float(np.hypot(*(p - a)))
    arrival = s * grid_map.resolution / nominal_speed
    period = 2 * float(np.hypot(*(b - a))) * grid_map.resolution / speed if speed > 0 else 1.0
    # at time `arrival` the disc should have travelled `half` (from a to the crossing point)
    phase = (half * grid_map.resolution / speed - arrival) % period if speed > 0 else 0.0
    return np.array([a[0], a[1], b[0], b[1], speed, radius, phase])


def _crossing_disc(grid_map: GridMap, path: np.ndarray, frac: float, amplitude: float, speed: float,
                   radius: float, nominal_speed: float) -> np.ndarray:
    """A disc sweeping across the path at ``frac`` (the named scenarios' discs)."""
    return _disc_sweep(grid_map, path, frac, amplitude, speed, radius, nominal_speed, "across")


def _make(name, base, start, goal, boxes, moving, profile, description, seed=None) -> Scenario:
    boxes = np.asarray(boxes, dtype=np.int64).reshape(-1, 4)
    moving = np.asarray(moving, dtype=np.float64).reshape(-1, 7)
    return Scenario(name, base, tuple(start), tuple(goal), boxes, moving, profile, seed, description)


NARROW_DISC_RADIUS = 0.25  # m: the discs of the last draws, for one-cell aisles
NOMINAL_SPEED = 1.0  # m/s, used only to time the moving discs of the named scenarios


#: The two routes the named ``paper-50`` scenarios put their obstacles on (cell-centre
#: coordinates); each box and disc is placed on both, at about the same fraction of its length
#: (a box or wall moves along the route, by at most 10 % of its length, to where it leaves
#: ``NAMED_PASSAGE`` beside it: a way round that the local planner can find), so a planner
#: meets them whichever of the two corridors it takes. The paper places its unknown
#: obstacles on its planner's own path (Figs. 14-15).
#:
#: ``GHHO_ROUTE_PAPER50``: the key points of the best column-encoded path (GHHO's encoding, one
#: row per column) that keeps the paper robot's planning clearance (0.3 m + 0.15 m) from the
#: known map, the corridor above the diagonal that the faithful GHHO takes.
GHHO_ROUTE_PAPER50 = np.array([
    [0.5, 0.5], [1.5, 4.5], [2.5, 9.5], [4.5, 17.5], [5.5, 22.5], [9.5, 22.5], [24.5, 37.5],
    [32.5, 37.5], [42.5, 47.5], [47.5, 47.5], [49.5, 49.5]])
#: ``OPTIMUM_ROUTE_PAPER50``: the any-angle optimum with the same clearance (72.89 m; ``ghho-dwa
#: plan --map paper-50 --algo anyangle --set radius_m=0.45``), the corridor below the diagonal
#: that ``ghho+`` (the practical mode's global planner) takes; its arcs round to these vertices.
OPTIMUM_ROUTE_PAPER50 = np.array([
    [0.5, 0.5], [14.8, 9.4], [25.4, 13.9], [25.6, 16.3], [37.3, 24.7], [49.5, 49.5]])
NAMED_ROUTES_PAPER50 = (GHHO_ROUTE_PAPER50, OPTIMUM_ROUTE_PAPER50)


#: Room (m) a named obstacle leaves beside it: the paper robot's planning diameter, 2 x 0.45 m.
NAMED_PASSAGE = 0.9


def _open_fraction(grid_map: GridMap, path: np.ndarray, frac: float, half_extent: float,
                   search: float = 0.1) -> float:
    """The fraction nearest ``frac`` (within ``search``) where the known map's clearance is at
    least ``half_extent + NAMED_PASSAGE`` (m), so an obstacle of that half-extent there leaves a
    way round it; where none is, the fraction of the largest clearance."""
    from ghho_jax.geometry import sample_field

    field = _known_field(grid_map)
    fr = frac + np.linspace(-search, search, 41)
    fr = fr[(fr > 0.05) & (fr < 0.95)]
    fr = fr[np.argsort(np.abs(fr - frac), kind="stable")]
    pts = np.stack([_point_at(path, f)[0] for f in fr])
    clear = sample_field(field, 4, pts)
    ok = np.nonzero(clear >= half_extent + NAMED_PASSAGE)[0]
    return float(fr[ok[0]] if len(ok) else fr[int(np.argmax(clear))])


def _paper50_named(name: str) -> Scenario:
    sc = builtin_scenario("paper-50")
    gm, start, goal = sc.grid_map, sc.start, sc.goal

    def box(frac, size=(2, 2), shift=(0.0, 0.0)):
        out = []
        for path in NAMED_ROUTES_PAPER50:
            f = _open_fraction(gm, path, frac, 0.5 * math.hypot(*size) * gm.resolution)
            p, _, _ = _point_at(path, f)
            out.append(_clip_box(_box_at(p + np.asarray(shift), size), gm))
        return out

    def disc(frac, amplitude=4.0, speed=0.5, radius=0.4):
        return [_crossing_disc(gm, path, frac, amplitude, speed, radius, NOMINAL_SPEED)
                for path in NAMED_ROUTES_PAPER50]

    def wall(frac, length=5):
        out = []
        for path in NAMED_ROUTES_PAPER50:
            p, d, _ = _point_at(path, _open_fraction(gm, path, frac, 0.5 * length * gm.resolution))
            horizontal_path = abs(d[0]) >= abs(d[1])
            size = (1, length) if horizontal_path else (length, 1)
            out.append(_clip_box(_box_at(p, size), gm))
        return out

    def each(*groups):
        return [item for g in groups for item in g]

    specs = {
        "unknown-0": ([], [], "no unknown obstacle (Fig. 13)"),
        "unknown-1": (box(0.5), [], "one unknown 2x2 box on each of the two routes (Fig. 14)"),
        "unknown-many": (each(box(0.25), box(0.5, (1, 1)), box(0.75)), [],
                         "three unknown boxes on each of the two routes (Fig. 15)"),
        "dynamic-1": (box(0.35), disc(0.65),
                      "one unknown box and one moving disc crossing each of the two routes"),
        "dynamic-2": (box(0.5), each(disc(0.3), disc(0.75, speed=0.4)),
                      "one unknown box and two moving discs crossing each of the two routes"),
        "dynamic-3": (wall(0.45), disc(0.75),
                      "a continuous unknown wall across each of the two routes, one moving disc"),
        "dynamic-4": (each(box(0.2), box(0.5, (1, 1)), box(0.8)),
                      each(disc(0.35), disc(0.6, speed=0.3), disc(0.9)),
                      "three unknown boxes and three moving discs on each of the two routes"),
    }
    boxes, moving, description = specs[name]
    return _make(name, gm, start, goal, boxes, moving, DEFAULT_PROFILE, description)


SCENARIO_NAMES = ("unknown-0", "unknown-1", "unknown-many", "dynamic-1", "dynamic-2", "dynamic-3",
                  "dynamic-4", "lab")


def scenario_names() -> list[str]:
    return list(SCENARIO_NAMES)


def get_scenario(name: str) -> Scenario:
    """A named scenario (see the module docstring)."""
    if name == "lab":
        sc = builtin_scenario("lab")
        return _make("lab", sc.grid_map, sc.start, sc.goal, [], [], DEFAULT_PROFILE,
                     "indoor room with six known 0.5 m boxes (Sec. 4.4)")
    if name in SCENARIO_NAMES:
        return _paper50_named(name)
    raise InputError("scenario", name, f"unknown scenario; choose from {list(SCENARIO_NAMES) + ['random']}")


def corridor_passable(scenario: Scenario, width: float) -> bool:
    """Whether the goal can be reached without leaving the corridor of half-width ``width`` (m)
    around the known map's shortest path: 8-connected on the TRUE map (unknown boxes included)
    inflated by the robot radius, through cells whose centre lies within ``width`` of a cell of
    that path.

    A diagnostic for local planners: where it is False the unknown boxes close the route's
    corridor and the way round runs more than ``width`` off it, through another corridor, which a
    planner that follows the known route's key points without replanning does not find (the
    paper's own caveat about its fusion). ``random_scenario(max_detour=f)`` bounds the length of
    the way round, not how far it strays, so such scenarios occur in the static suite too
    (docs/benchmarks.md)."""
    from scipy import ndimage

    from ghho_jax.geometry import inflate_occupancy
    from ghho_jax.reference import astar

    width = check_number("width", width, nonnegative=True)
    gm = scenario.grid_map
    path = _known_path(gm, scenario.start, scenario.goal)           # cell centres, (x, y)
    off_path = np.ones(gm.occupancy.shape, bool)
    for a, b in zip(path[:-1], path[1:]):
        n = int(np.ceil(4 * np.hypot(*(b - a)))) + 1                # 4 samples per cell of length
        pts = a[None] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None]
        off_path[np.floor(pts[:, 1]).astype(int), np.floor(pts[:, 0]).astype(int)] = False
    outside = ndimage.distance_transform_edt(off_path) * gm.resolution > width
    occ = inflate_occupancy(scenario.true_occupancy(), _robot_radius(scenario.profile) / gm.resolution)
    blocked = occ | outside
    if blocked[scenario.start[1], scenario.start[0]] or blocked[scenario.goal[1], scenario.goal[0]]:
        return False
    return astar(blocked, scenario.start, scenario.goal)[0] is not None


def random_scenario(grid_map: GridMap, seed: int, *, n_unknown: int = 3, n_moving: int = 2,
                    profile: str = DEFAULT_PROFILE, box_sizes: tuple[int, ...] = (1, 2),
                    keep_out: int = 3, speed_range: tuple[float, float] = (0.2, 0.6),
                    disc_radius: float = 0.4, amplitude_range: tuple[float, float] = (2.0, 5.0),
                    min_distance: float | None = None, max_tries: int = 200, name: str = "random",
                    max_detour: float | None = None) -> Scenario:
    """Draw a random scenario on ``grid_map`` (see the module docstring). Every draw that does not
    fit (a box on the start, the goal or another obstacle, or one that leaves no way; a disc whose
    sweep is shorter than a cell) is redrawn from the same seeded generator, up to ``max_tries``
    times per obstacle (boxes shrink to one cell after half of them; discs cross the path, then,
    for corridors too narrow to cross, sweep along it, then along the nearest grid axis with a
    radius of at most ``NARROW_DISC_RADIUS``, a person in an aisle); only then does it raise
    :class:`ScenarioError`."""
    seed = check_number("seed", seed, integer=True, nonnegative=True)
    n_unknown = check_number("n_unknown", n_unknown, integer=True, nonnegative=True)
    n_moving = check_number("n_moving", n_moving, integer=True, nonnegative=True)
    keep_out = check_number("keep_out", keep_out, integer=True, nonnegative=True)
    disc_radius = check_number("disc_radius", disc_radius, positive=True)
    max_tries = check_number("max_tries", max_tries, integer=True, minimum=1)
    for i, v in enumerate(speed_range):
        check_number(f"speed_range[{i}]", v, nonnegative=True)
    rng = np.random.default_rng(seed)
    radius = _robot_radius(profile)
    res = grid_map.resolution
    occ = grid_map.occupancy
    free = np.argwhere(~occ)  # (y, x)
    if len(free) < 2:
        raise InputError("map", grid_map.name or grid_map.shape, "has fewer than two free cells")
    if min_distance is None:
        min_distance = 0.5 * max(grid_map.width, grid_map.height)
    # 1) start and goal
    for _ in range(max_tries):
        (sy, sx), (gy, gx) = free[rng.choice(len(free), 2, replace=False)]
        start, goal = (int(sx), int(sy)), (int(gx), int(gy))
        if np.hypot(gx - sx, gy - sy) >= min_distance and _reachable(occ, start, goal, radius, res):
            break
    else:
        raise ScenarioError("map", grid_map.name or grid_map.shape,
                            f"no reachable start/goal pair at least {min_distance:.1f} cells apart found")
    path = _known_path(grid_map, start, goal)
    known_len = _route_length(occ, start, goal, radius, res)
    if max_detour is not None:
        max_detour = check_number("max_detour", max_detour, nonnegative=True)
    # 2) unknown boxes on or near the path, keeping the goal reachable
    boxes: list[np.ndarray] = []
    truth = occ.copy()
    for k in range(n_unknown):
        for attempt in range(max_tries):
            p, _, _ = _point_at(path, rng.uniform(0.1, 0.9))
            sizes = box_sizes if attempt < max_tries // 2 else (1,)
            size = int(rng.choice(sizes)), int(rng.choice(sizes))
            b = _clip_box(_box_at(p + rng.uniform(-1.0, 1.0, 2), size), grid_map)
            if b[2] <= b[0] or b[3] <= b[1] or _near(b, start, keep_out) or _near(b, goal, keep_out):
                continue
            if truth[b[1]:b[3], b[0]:b[2]].any():  # must add new obstacle cells, not overlap
                continue
            trial = truth.copy()
            trial[b[1]:b[3], b[0]:b[2]] = True
            true_len = _route_length(trial, start, goal, radius, res)
            if true_len is None:
                continue
            if max_detour is not None and true_len > (1.0 + max_detour) * known_len + 1e-9:
                continue       # the box closes a corridor: no local way round (replanning needed)
            truth = trial
            boxes.append(b)
            break
        else:
            raise ScenarioError("n_unknown", n_unknown, f"could not place unknown obstacle {k + 1} "
                                f"in {max_tries} draws without blocking the goal or touching the "
                                "start/goal")
    # 3) moving discs crossing the path (along it in a corridor too narrow to cross), never
    # sweeping over start or goal
    moving: list[np.ndarray] = []
    for k in range(n_moving):
        for attempt in range(max_tries):
            stage = min(2, 3 * attempt // max_tries)
            way = ("across", "along", "axis")[stage]
            size = disc_radius if stage < 2 else min(disc_radius, NARROW_DISC_RADIUS)
            disc = _disc_sweep(grid_map, path, rng.uniform(0.05, 0.95), rng.uniform(*amplitude_range),
                               rng.uniform(*speed_range), size, NOMINAL_SPEED, way)
            a, b = disc[0:2], disc[2:4]
            if np.hypot(*(b - a)) < 1.0:
                continue
            sweep = a + np.linspace(0, 1, 32)[:, None] * (b - a)
            gap = keep_out + disc_radius / res
            if (np.min(np.hypot(*(sweep - (np.asarray(start) + 0.5)).T)) < gap
                    or np.min(np.hypot(*(sweep - (np.asarray(goal) + 0.5)).T)) < gap):
                continue
            moving.append(disc)
            break
        else:
            raise ScenarioError("n_moving", n_moving, f"could not place moving obstacle {k + 1} "
                                f"across or along the path in {max_tries} draws")
    return _make(name, grid_map, start, goal, boxes, moving, profile,
                 f"random: {n_unknown} unknown boxes, {n_moving} moving discs", seed=seed)


def random_scenarios(grid_map: GridMap, seeds: Any, **kwargs: Any
                     ) -> tuple[list[Scenario], list[dict[str, Any]]]:
    """:func:`random_scenario` for every seed: ``(scenarios, failures)``. A seed whose scenario
    cannot be made is reported in ``failures`` (``{"seed", "reason"}``) and the others are made."""
    made, failed = [], []
    for s in seeds:
        try:
            made.append(random_scenario(grid_map, int(s), **kwargs))
        except ScenarioError as e:
            failed.append({"seed": int(s), "reason": str(e)})
    return made, failed
