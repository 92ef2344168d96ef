"""Navigation evaluation: the paper's Tables 10-12 and the dynamic-obstacle suite (Sec. 4.3-4.4).

    python eval/navigation_tables.py                 # full: named scenarios + 1000 random per map
    python eval/navigation_tables.py --quick         # smoke size
    python eval/navigation_tables.py --suite-n 200 --profile qbot2e

Writes under ``results/navigation/``:
* ``tables_10_12.csv`` / ``.md``: length, turns, smoothness and safety per planner on
  ``unknown-0``, ``unknown-1``, ``unknown-many`` (Tables 10/11) and ``lab`` (Table 12);
* ``static_suite.csv`` / ``.md`` (3 passable unknown boxes on or near the known shortest path --
  each leaves a way round at most 15% longer --, no moving obstacle), ``dynamic_suite`` (the same
  + 2 moving discs crossing the path) and ``blocking_suite`` (3 boxes that may close a corridor,
  the goal still reachable):
  random scenarios per planner on ``paper-50`` and two MovingAI maps: success, collisions, stuck,
  time to goal and length over the ``anyangle`` optimum, with 95% confidence intervals (Wilson
  for rates, t for means), and the failure reasons; ``in_corridor`` counts the scenarios whose way
  round stays within ``--corridor-width`` (3 m) of the known route and ``success_in_corridor`` is
  the success on those (the others need another corridor: ``scenarios.corridor_passable``);
* ``<scenario>_<planner>.png`` paths and profiles; ``run.json`` with the config, the seeds and the
  package versions.

Robot profile: ``qbot2e`` by default (the real robot of Sec. 4.4). With the paper's Table 9
profile (``--profile paper``: 1.5 m/s but 20 deg/s) and the Fig. 6-tuned sector width
(``sector_delta`` = 4 m) the robot is pushed off GHHO's route between paper-50's 1 m obstacles and
gets stuck (measured: docs/benchmarks.md); ``sector_delta`` = 2 m gets it through but loses the
Fig. 6/7 behaviour, so the default stays as tuned and the evaluation runs the QBot 2e.

How the paper's Yes/No columns are judged (our thresholds, also in docs/metrics.md):
* **Smoothness = Yes** iff the driven trajectory is executable by the robot: max |omega| <= the
  profile's omega_max (+1e-6) and max |d omega| per control step <= the angular acceleration limit
  times dt (+1e-6). A polyline followed exactly (``hho``, ``ghho``) turns on the spot at its
  vertices, so it is "No" whenever it has a turn.
* **Safety = Yes** iff the episode had no collision and its minimum clearance (robot centre to the
  nearest true obstacle) is >= the robot radius.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ghho_jax.fusion import (episode_logs, navigate, navigate_batch, summarise, wilson_interval)  # noqa: E402
from ghho_jax.maps import load_map  # noqa: E402
from ghho_jax.reference import anyangle  # noqa: E402
from ghho_jax.scenarios import corridor_passable, get_scenario, random_scenario  # noqa: E402
from ghho_jax.versions import package_versions  # noqa: E402

PLANNERS = ("ghho-dwa", "ghho-dwa-replan", "ghho", "hho", "dwa")
SUITE_MAPS = ("paper-50", str(ROOT / "tests/data/room-32-32-4.map"), str(ROOT / "tests/data/random-32-32-10.map"))


def judged(row, config) -> tuple[str, str]:
    smooth = (row["max_abs_w"] <= config.w_max + 1e-6
              and row["max_abs_dw"] <= config.acc_w * config.dt + 1e-6)
    safe = (not row["collision"]) and row["min_clearance"] is not None and row["min_clearance"] >= config.radius
    return ("Yes" if smooth else "No"), ("Yes" if safe else "No")


def write_table(rows: list[dict], stem: Path) -> None:
    if not rows:
        return
    keys = list(rows[0])
    with open(stem.with_suffix(".csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else ("-" if v is None else str(v))  # noqa: E731
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")


def named_tables(args, out: Path) -> list[dict]:
    from ghho_jax.fusion import dwa_config
    from ghho_jax.plots import plot_path, plot_profiles

    rows = []
    for name in ("unknown-0", "unknown-1", "unknown-many", "lab"):
        sc = get_scenario(name)
        if name != "lab":
            sc = dataclasses.replace(sc, profile=args.profile)
        _, opt = anyangle(sc.grid_map.occupancy, sc.start, sc.goal)
        for planner in args.planners:
            t0 = time.perf_counter()
            res = navigate(sc, planner, list(range(args.seeds)), global_config=args.global_config,
                           devices=args.devices)
            cfg = dwa_config(sc, planner)
            reached = [e for e in res.episodes if e["reached"]]
            for e in res.episodes:
                e["smooth"], e["safe"] = judged(e, cfg)
            best = min(reached, key=lambda e: e["length"]) if reached else res.episodes[0]
            rows.append({
                "scenario": name, "planner": planner, "profile": sc.profile, "runs": len(res.episodes),
                "reached": len(reached), "collisions": sum(e["collision"] for e in res.episodes),
                "length_mean": float(np.mean([e["length"] for e in reached])) if reached else None,
                "length_best": best["length"] if reached else None,
                "optimum": opt * sc.grid_map.resolution,
                "turns_mean": float(np.mean([e["turns"] for e in reached])) if reached else None,
                "smoothness_sum_mean": float(np.mean([e["smoothness"] for e in reached])) if reached else None,
                "smooth": sum(e["smooth"] == "Yes" for e in res.episodes),
                "safe": sum(e["safe"] == "Yes" for e in res.episodes),
                "wall_s": time.perf_counter() - t0,
            })
            logs = episode_logs(res)
            if logs:
                plot_path(logs[0], out / f"{name}_{planner}_path.png")
                lg = logs[0]
                plot_profiles(lg.t, lg.v, lg.w, lg.pose[:, 2], out / f"{name}_{planner}_profiles.png")
            print(rows[-1], flush=True)
    return rows


#: kind -> (moving discs?, passable boxes only?). "static": the issue's random static-unknown suite
#: (boxes a local planner can get round: ``random_scenario(max_detour=...)``); "dynamic": the same
#: plus moving discs; "blocking": boxes anywhere the goal stays reachable, corridors closed
#: included (what replanning is for).
SUITES = {"static": (False, True), "dynamic": (True, True), "blocking": (False, False)}


def suite_rows(args, out: Path, kind: str) -> list[dict]:
    """``kind`` = "static" (unknown boxes, no moving obstacles: the issue's random static-unknown
    suite) or "dynamic" (unknown boxes and moving discs). Every planner runs the same scenarios;
    ghho, ghho-dwa and ghho-dwa-replan share their GHHO plans (fusion.plan_scenarios)."""
    from ghho_jax.fusion import mean_interval

    with_moving, passable = SUITES[kind]
    n_moving = args.moving if with_moving else 0
    detour = args.max_detour if passable else None
    rows = []
    maps = args.suite_map_names or SUITE_MAPS[: args.suite_maps]
    for spec in maps:
        gm = load_map(spec)
        seeds = list(range(args.suite_seed, args.suite_seed + args.suite_n))
        t0 = time.perf_counter()
        scenarios = [random_scenario(gm, s, n_unknown=args.unknown, n_moving=n_moving,
                                     profile=args.profile, max_detour=detour) for s in seeds]
        optima = [anyangle(gm.occupancy, sc.start, sc.goal)[1] * gm.resolution for sc in scenarios]
        # scenarios whose way round stays within corridor_width of the known route (the rest
        # need a detour through another corridor: scenarios.corridor_passable)
        local = [corridor_passable(sc, args.corridor_width) for sc in scenarios]
        n_local = sum(local)
        print(f"[{kind} {Path(spec).stem}] {len(scenarios)} scenarios + optima in "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
        by_planner: dict[str, list[dict]] = {}
        for planner in args.planners:
            t0 = time.perf_counter()
            res = navigate_batch(scenarios, planner, seeds, global_config=args.global_config,
                                 devices=args.devices)
            for e, opt in zip(res.episodes, optima):
                e["over_optimum"] = e["length"] / opt if e["reached"] else None
            by_planner[planner] = res.episodes
            sm = summarise(res.episodes)
            ov = mean_interval([e["over_optimum"] for e in res.episodes if e["over_optimum"] is not None])
            reasons: dict[str, int] = {}
            for e in res.episodes:
                if not e["reached"]:
                    key = (e.get("reason") or "not reached").split(":")[0]
                    reasons[key] = reasons.get(key, 0) + 1
            n_in = sum(1 for e, ok in zip(res.episodes, local) if ok and e["reached"])
            rows.append({
                "suite": kind, "map": Path(spec).stem, "planner": planner, "profile": args.profile,
                "episodes": sm["episodes"],
                "success": sm["reached_rate"], "success_ci": sm["reached_ci95"],
                "collision": sm["collision_rate"], "collision_ci": sm["collision_ci95"],
                "stuck": sm["stuck_rate"], "stuck_ci": sm["stuck_ci95"],
                "time_s": sm["time_s"]["mean"], "time_ci": sm["time_s"]["ci95"],
                "length_over_opt": ov["mean"], "length_over_opt_ci": ov["ci95"],
                "failures": json.dumps(reasons, sort_keys=True),
                "in_corridor": n_local,
                "success_in_corridor": n_in / max(n_local, 1),
                "success_in_corridor_ci": list(wilson_interval(n_in, n_local)),
                "wall_s": time.perf_counter() - t0,
            })
            rows[-1].update(paired_with_reference(by_planner, planner))
            print(rows[-1], flush=True)
            write_table(rows, out / f"{kind}_suite")     # after every planner: a cut run keeps its rows
    return rows


def paired_with_reference(by_planner: dict[str, list[dict]], planner: str,
                          reference: str = "dwa") -> dict:
    """Time to goal and length over the optimum of ``planner`` and of ``reference`` on the
    episodes that *both* reached (the per-planner means are over each planner's own reached
    episodes, so a planner that reaches harder scenarios looks slower there). Empty columns
    when ``reference`` has not run (yet) or is the planner itself."""
    from ghho_jax.fusion import mean_interval

    keys = ("paired_n", "time_paired_s", "ref_time_paired_s", "length_over_opt_paired",
            "ref_length_over_opt_paired")
    if planner == reference or reference not in by_planner:
        return {k: None for k in keys}
    both = [(a, b) for a, b in zip(by_planner[planner], by_planner[reference])
            if a["reached"] and b["reached"]]
    return dict(zip(keys, (
        len(both),
        mean_interval([a["time_s"] for a, _ in both])["mean"],
        mean_interval([b["time_s"] for _, b in both])["mean"],
        mean_interval([a["over_optimum"] for a, _ in both])["mean"],
        mean_interval([b["over_optimum"] for _, b in both])["mean"])))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "results/navigation"))
    ap.add_argument("--seeds", type=int, default=5, help="GHHO seeds per named scenario")
    ap.add_argument("--suite-n", type=int, default=1000, help="random scenarios per map")
    ap.add_argument("--suite-maps", type=int, default=3)
    ap.add_argument("--suite-map-names", default=None,
                    help="comma list of suite maps (names or paths), instead of the first --suite-maps "
                         "of paper-50, room-32-32-4, random-32-32-10")
    ap.add_argument("--suite-seed", type=int, default=10_000)
    ap.add_argument("--suites", default="static,dynamic,blocking",
                    help="comma list of random suites: static (passable unknown boxes), dynamic "
                         "(+ moving discs), blocking (boxes may close corridors)")
    ap.add_argument("--max-detour", type=float, default=0.15,
                    help="passable boxes: the way round is at most (1 + this) x the known shortest length")
    ap.add_argument("--corridor-width", type=float, default=3.0,
                    help="the suites also report success on the scenarios whose way round stays "
                         "within this distance (m) of the known route (scenarios.corridor_passable)")
    ap.add_argument("--unknown", type=int, default=3)
    ap.add_argument("--moving", type=int, default=2)
    ap.add_argument("--profile", choices=["paper", "qbot2e"], default="qbot2e",
                    help="robot profile of the paper-50 named scenarios and the random suites "
                         "(default qbot2e; see the module docstring)")
    ap.add_argument("--planners", default=",".join(PLANNERS))
    ap.add_argument("--global-config", default=None,
                    help='JSON overrides of the global planners, e.g. \'{"population": 30}\'')
    ap.add_argument("--devices", type=int, default=None, metavar="N",
                    help="shard the episode batches and the global planner's seeds over the first N "
                         "JAX devices (default: all)")
    ap.add_argument("--skip-suite", action="store_true")
    ap.add_argument("--skip-named", action="store_true")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    args.planners = [p for p in args.planners.split(",") if p]
    args.suite_map_names = [m for m in (args.suite_map_names or "").split(",") if m]
    for m in args.suite_map_names:
        load_map(m)                      # a bad name fails here, before any suite runs
    args.global_config = json.loads(args.global_config) if args.global_config else {}
    if args.quick:
        args.seeds, args.suite_n, args.suite_maps = 2, 8, 1
        args.global_config = {"iterations": 40, "population": 20, **args.global_config}
    if args.devices is not None:
        args.global_config["devices"] = args.devices
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if not args.skip_named:
        rows = named_tables(args, out)
        write_table(rows, out / "tables_10_12")
    if not args.skip_suite:
        for kind in [k for k in args.suites.split(",") if k]:
            if kind not in SUITES:
                raise SystemExit(f"error: --suites={kind}: choose from {sorted(SUITES)}")
            suite_rows(args, out, kind)
    (out / "run.json").write_text(json.dumps({
        "args": {k: v for k, v in vars(args).items()}, "versions": package_versions(),
        "wall_s": time.perf_counter() - t0}, indent=2, default=str))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
