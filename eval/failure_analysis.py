"""Why navigation episodes fail: each failed episode of a random suite gets one class.

    .venv/bin/python eval/failure_analysis.py --planner ghho-dwa --n 200
    .venv/bin/python eval/failure_analysis.py --planner ghho-dwa --moving 2 --dwa-overrides '{"moving_margin": 0.2}'

The suite is the one of ``eval/navigation_tables.py`` (``random_scenario`` with ``--unknown``
passable boxes, ``--max-detour``, ``--moving`` discs, seeds ``--seed`` ... ``--seed + n - 1``, the
scenario seed is also the planner seed). Classes, first match wins:

* ``collision``: an at-fault collision ended the episode;
* ``global``: the global planner found no path;
* ``corridor_closed``: the way round leaves the corridor of half-width ``--corridor-width`` (m)
  around the known route (:func:`ghho_jax.scenarios.corridor_passable` is False): it runs through
  another corridor, which a planner that follows the known route's key points without replanning
  does not find;
* ``orbit``: the robot turned at least ``--orbit-turns`` full turns (sum of |d theta|) in the
  last ``--orbit-window`` seconds: a DWA limit cycle, typically around a key point covered by an
  unknown box or cut off behind it;
* ``wedged``: it ended within 5 cm of the robot radius from an obstacle;
* ``off_route``: it ended more than 2 m from the known route;
* ``other``: stuck or out of steps otherwise.

Prints one line per class and writes ``--json`` (per-episode class, the config, the seeds and the
package versions). A diagnostic, not a test: it decides nothing.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ghho_jax.errors import InputError  # noqa: E402
from ghho_jax.fusion import NAV_PLANNERS, navigate_batch  # noqa: E402
from ghho_jax.geometry import point_segment_distance  # noqa: E402
from ghho_jax.maps import load_map  # noqa: E402
from ghho_jax.scenarios import _known_path, corridor_passable, random_scenario  # noqa: E402

CLASSES = ("collision", "global", "corridor_closed", "orbit", "wedged", "off_route", "other")


def classify(episode: dict, scenario, trace: dict, dt: float, radius: float, args) -> str:
    if episode["collision"]:
        return "collision"
    if str(episode.get("reason") or "").startswith("global"):
        return "global"
    if not corridor_passable(scenario, args.corridor_width):
        return "corridor_closed"
    valid = trace["valid"].astype(bool)
    theta = trace["theta"][valid]
    window = max(int(round(args.orbit_window / dt)), 2)
    if np.sum(np.abs(np.diff(theta[-window:]))) >= 2 * math.pi * args.orbit_turns:
        return "orbit"
    if trace["clearance"][valid][-1] < radius + 0.05:
        return "wedged"
    gm = scenario.grid_map
    end = np.array([trace["x"][valid][-1], trace["y"][valid][-1]])
    route = gm.to_world(_known_path(gm, scenario.start, scenario.goal))     # cell centres
    if np.min(point_segment_distance(end, route[:-1], route[1:])) > 2.0:
        return "off_route"
    return "other"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--map", default="paper-50")
    ap.add_argument("--planner", default="ghho-dwa", choices=NAV_PLANNERS)
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=10_000)
    ap.add_argument("--unknown", type=int, default=3)
    ap.add_argument("--moving", type=int, default=0)
    ap.add_argument("--max-detour", type=float, default=0.15)
    ap.add_argument("--profile", choices=["paper", "qbot2e"], default="qbot2e")
    ap.add_argument("--global-config", default='{"population": 20, "iterations": 40}')
    ap.add_argument("--dwa-overrides", default=None, help="JSON DWA config overrides")
    ap.add_argument("--corridor-width", type=float, default=3.0)
    ap.add_argument("--orbit-turns", type=float, default=2.0)
    ap.add_argument("--orbit-window", type=float, default=20.0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    try:
        gm = load_map(args.map)
        seeds = list(range(args.seed, args.seed + args.n))
        scenarios = [random_scenario(gm, s, n_unknown=args.unknown, n_moving=args.moving,
                                     profile=args.profile, max_detour=args.max_detour) for s in seeds]
        overrides = json.loads(args.dwa_overrides) if args.dwa_overrides else None
        t0 = time.perf_counter()
        res = navigate_batch(scenarios, args.planner, seeds, global_config=json.loads(args.global_config),
                             dwa_overrides=overrides)
    except (InputError, json.JSONDecodeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    from ghho_jax.fusion import dwa_config
    from ghho_jax.versions import package_versions

    cfg = dwa_config(scenarios[0], args.planner, overrides)
    classes: list[str | None] = []
    for i, (e, sc) in enumerate(zip(res.episodes, scenarios)):
        if e["reached"]:
            classes.append(None)
            continue
        trace = {k: np.asarray(res.traces[k][i]) for k in ("x", "y", "theta", "clearance", "valid")}
        classes.append(classify(e, sc, trace, cfg.dt, cfg.radius, args))
    reached = sum(e["reached"] for e in res.episodes)
    print(f"{args.planner} on {args.map}: {reached}/{args.n} reached ({wall:.0f} s); "
          f"corridor width {args.corridor_width} m")
    for c in CLASSES:
        print(f"  {c:16s} {classes.count(c)}")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "args": vars(args), "seeds": seeds, "versions": package_versions(),
            "episodes": [{"seed": s, "reached": e["reached"], "class": c}
                         for s, e, c in zip(seeds, res.episodes, classes)]}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
