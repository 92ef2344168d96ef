"""The ``ghho-dwa`` command line (also ``python -m ghho_jax``).

Every bad input is reported as one line on stderr (``error: field=value: why``) with exit code 2.
"""
from __future__ import annotations

import argparse
import json
import sys
from typing import Any, Sequence

import numpy as np

from ghho_jax.errors import InputError, check_number
from ghho_jax.scenarios import DEFAULT_PROFILE
from ghho_jax.registry import PLANNERS, SHARDED_ALGOS

PLANNER_NAMES = sorted(PLANNERS)

EXAMPLES_PLAN = """examples:
  ghho-dwa plan --map paper-20 --algo anyangle
  ghho-dwa plan --map paper-40 --algo astar --json
  ghho-dwa plan --map movingai:room-32-32-4 --start 21 14 --goal 9 0 --algo anyangle --json
  ghho-dwa plan --map paper-20 --algo ghho --runs 30 --seed 0 --set iterations=100
"""


EXAMPLES_NAVIGATE = """examples:
  ghho-dwa navigate --scenario dynamic-1 --planner ghho-dwa-replan
  ghho-dwa navigate --scenario unknown-1 --planner ghho-dwa --runs 5 --json
  ghho-dwa navigate --scenario random --map paper-50 --planner ghho-dwa-replan --runs 10 --seed 100
  ghho-dwa navigate --scenario lab --planner ghho-dwa-replan --profile qbot2e --record lab.rrd
  ghho-dwa navigate --scenario dynamic-3 --planner ghho-dwa-replan --backend native
"""


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors in one line with exit code 2."""

    def error(self, message: str) -> None:  # pragma: no cover - exercised via CLI tests
        sys.stderr.write(f"error: {message} (see {self.prog} --help)\n")
        raise SystemExit(2)


def _parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items or ():
        if "=" not in item:
            raise InputError("--set", item, "must be KEY=VALUE")
        key, raw = item.split("=", 1)
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[key.strip()] = value
    return out


def resolve_map(spec: str, start: Sequence[float] | None, goal: Sequence[float] | None):
    """Load a built-in map or a map file and the start/goal cells (defaults from the built-in scenario)."""
    from ghho_jax.maps import builtin_names, builtin_scenario, load_map

    if spec in builtin_names():
        sc = builtin_scenario(spec)
        grid_map = sc.grid_map
        start = sc.start if start is None else start
        goal = sc.goal if goal is None else goal
    else:
        grid_map = load_map(spec)
    if start is None:
        raise InputError("start", None, "required for a map file (--start X Y)")
    if goal is None:
        raise InputError("goal", None, "required for a map file (--goal X Y)")
    start = grid_map.check_cell("start", start)
    goal = grid_map.check_cell("goal", goal)
    return grid_map, start, goal


def to_cell_coords(path: np.ndarray) -> list[list[float]]:
    """Grid coordinates -> cell coordinates (integer = cell centre), rounded for printing."""
    arr = np.asarray(path, dtype=float).reshape(-1, 2) - 0.5
    return [[round(float(x), 6), round(float(y), 6)] for x, y in arr]


def _check_devices(devices: int | None) -> int | None:
    """``--devices``: None (all) or 1..number of devices JAX sees (InputError otherwise)."""
    if devices is None:
        return None
    from ghho_jax.batch import select_devices

    return len(select_devices(devices))


def cmd_plan(args: argparse.Namespace) -> int:
    from ghho_jax.planning import get_planner
    from ghho_jax.versions import package_versions

    runs = check_number("runs", args.runs, integer=True, minimum=1)
    seed = check_number("seed", args.seed, integer=True, nonnegative=True)
    config = _parse_overrides(args.set)
    planner = get_planner(args.algo)
    if args.devices is not None:
        _check_devices(args.devices)
        if args.algo not in SHARDED_ALGOS:
            raise InputError("devices", args.devices, f"algo {args.algo} runs on the host; --devices "
                             f"applies to {list(SHARDED_ALGOS)}")
        config["devices"] = args.devices
    grid_map, start, goal = resolve_map(args.map, args.start, args.goal)
    seeds = list(range(seed, seed + runs))
    results = planner(grid_map, start, goal, seeds=seeds, config=config)
    out = {
        "map": args.map,
        "algo": args.algo,
        "start": list(start),
        "goal": list(goal),
        "resolution": grid_map.resolution,
        "config": config,
        "runs": [
            {
                "seed": r.seed,
                "success": bool(r.success),
                "length": float(r.length) if r.success else None,
                "turns": int(r.turns) if r.success else None,
                "time_s": float(r.time_s),
                "reason": r.reason,
                "path": to_cell_coords(r.path) if r.success else [],
            }
            for r in results
        ],
        "versions": package_versions(),
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"map {args.map} {grid_map.shape[1]}x{grid_map.shape[0]} res {grid_map.resolution} m  "
              f"algo {args.algo}  start {start}  goal {goal}")
        print(f"{'seed':>6} {'success':>8} {'length':>10} {'turns':>6} {'time_s':>9}  reason")
        for r in out["runs"]:
            length = f"{r['length']:.4f}" if r["success"] else "-"
            turns = str(r["turns"]) if r["success"] else "-"
            print(f"{r['seed']:>6} {str(r['success']):>8} {length:>10} {turns:>6} {r['time_s']:>9.4f}  "
                  f"{r['reason'] or ''}")
    return 0


def cmd_maps(args: argparse.Namespace) -> int:
    from ghho_jax.maps import builtin_names, builtin_scenario

    rows = []
    for name in builtin_names():
        sc = builtin_scenario(name)
        m = sc.grid_map
        rows.append({"name": name, "width": m.width, "height": m.height, "resolution": m.resolution,
                     "blocked": int(m.occupancy.sum()), "start": list(sc.start), "goal": list(sc.goal),
                     "description": sc.description})
    if args.json:
        print(json.dumps(rows))
    else:
        for r in rows:
            print(f"{r['name']:<10} {r['width']:>4}x{r['height']:<4} res {r['resolution']:<5} "
                  f"start {tuple(r['start'])} goal {tuple(r['goal'])}  {r['description']}")
    return 0


def cmd_navigate(args: argparse.Namespace) -> int:
    from ghho_jax.nav.navigate import check_backend, check_planner, navigate
    from ghho_jax.nav.stats import summarise
    from ghho_jax.scenarios import get_scenario, random_scenarios
    from ghho_jax.versions import package_versions

    check_planner(args.planner)
    backend = check_backend(args.backend)
    runs = check_number("runs", args.runs, integer=True, minimum=1)
    seed = check_number("seed", args.seed, integer=True, nonnegative=True)
    seeds = list(range(seed, seed + runs))
    overrides = _parse_overrides(args.set)
    global_config = _parse_overrides(args.global_set)
    devices = _check_devices(args.devices)
    if devices is not None and backend != "kinematic":
        raise InputError("devices", devices, f"applies to the kinematic backend, not {backend}")
    if devices is not None and args.planner != "dwa":
        global_config.setdefault("devices", devices)
    failed: list[dict[str, Any]] = []
    if args.scenario == "random":
        if not args.map:
            raise InputError("--map", None, "required with --scenario random")
        from ghho_jax.maps import load_map

        grid_map = load_map(args.map)
        scenarios, failed = random_scenarios(grid_map, seeds, n_unknown=args.unknown,
                                             n_moving=args.moving, profile=args.profile)
        seeds = [sc.seed for sc in scenarios]
        scenario_name = f"random:{args.map}"
        if not scenarios:
            raise InputError("--scenario", "random", f"no scenario could be made: {failed[0]['reason']}")
    else:
        scenarios = [get_scenario(args.scenario)] * len(seeds)
        scenario_name = args.scenario
    profile = args.profile
    res = navigate(scenarios, args.planner, seeds, profile=profile, backend=backend,
                   overrides=overrides, global_algo=args.global_algo, global_config=global_config,
                   max_steps=args.max_steps, devices=devices)
    episodes = res.episodes
    if args.scenario == "random":
        episodes = [dict(e, scenario=sc.as_dict()) for e, sc in zip(episodes, scenarios)]
    out = {"scenario": scenario_name, "planner": args.planner, "backend": backend,
           "profile": profile, "episodes": episodes, "summary": summarise(episodes),
           "scenarios_not_made": failed,
           "config": {"overrides": overrides, "global_algo": args.global_algo or None,
                      "global": global_config, "max_steps": args.max_steps, "devices": devices},
           "note": res.note, "versions": package_versions()}
    if args.record:
        from ghho_jax.nav.replay import episode_logs
        from ghho_jax.record import record_batch

        record_batch(episode_logs(res, candidates=True), args.record)
        out["recording"] = str(args.record)
    if args.json:
        print(json.dumps(out, default=float))
    else:
        print(f"scenario {scenario_name}  planner {args.planner}  backend {backend}  profile {profile}")
        print(f"{'seed':>6} {'failure':>12} {'time_s':>8} {'length':>8} {'turns':>6} {'gap':>7} "
              f"{'replans':>7}")
        for e in episodes:
            t = f"{e['time_s']:.1f}" if e["time_s"] is not None else "-"
            gap = f"{e['gap']:.3f}" if e["gap"] is not None else "-"
            print(f"{e['seed']:>6} {e['failure']:>12} {t:>8} {e['length']:>8.2f} "
                  f"{e.get('turns', '-'):>6} {gap:>7} {e['replans']:>7}")
        sm = out["summary"]
        lo, hi = sm["reached_ci95"]
        print(f"reached {sm['reached']}/{sm['rated']} = {sm['reached_rate']:.3f} (95% CI {lo:.3f}-{hi:.3f}), "
              f"collisions {sm['collision']}; classes {sm['classes']}"
              + (f"; {sm['no_way_scenarios']} scenario(s) leave no way (not rated)"
                 if sm["no_way_scenarios"] else ""))
        for f in failed:
            print(f"seed {f['seed']}: scenario not made: {f['reason']}")
        if args.record:
            print(f"recording written to {args.record} (open it with: rerun {args.record})")
    return 0


#: ``ghho-dwa eval WHAT``: the suite module of :mod:`ghho_jax.suites` (``main(argv) -> int``) and
#: its arguments (full, quick); the maps are built-in or bundled, so it runs wherever the package
#: is installed
EVAL_SUITES = {
    "global": ("ghho_jax.suites.global_tables", [], ["--quick"]),
    "navigation": ("ghho_jax.suites.nav_suites",
                   ["random", "--maps", "paper-50", "movingai:random-32-32-10",
                    "movingai:warehouse-10-20-10-2-1", "movingai:room-32-32-4",
                    "movingai:maze-32-32-4", "--n", "1000", "--profile", "qbot2e"],
                   ["random", "--maps", "paper-50", "--n", "4", "--profile", "qbot2e",
                    "--planners", "ghho-dwa-replan"]),
    "physics": ("ghho_jax.suites.nav_suites", ["named", "--seeds", "20", "--backend", "native"],
                ["named", "--seeds", "1", "--scenarios", "unknown-1", "--backend", "native",
                 "--planners", "ghho-dwa-replan"]),
}


def cmd_eval(args: argparse.Namespace) -> int:
    """Run the evaluation suites of :mod:`ghho_jax.suites` (they write JSON, CSV, markdown and
    PNG under ``results/`` of the current directory). ``--devices N`` is checked here and passed
    on as the suites' own ``--devices N``."""
    import importlib

    from tqdm.auto import tqdm

    devices = None
    if args.devices is not None:
        try:
            devices = _check_devices(args.devices)
        except InputError as err:
            raise InputError("--devices", args.devices, err.why) from None
    names = list(EVAL_SUITES) if args.what == "all" else [args.what]
    # every suite imported before the first (long) one starts
    mains = {name: importlib.import_module(EVAL_SUITES[name][0]).main for name in names}
    for name in tqdm(names, desc="eval", unit="table set", disable=len(names) == 1):
        module, full, quick = EVAL_SUITES[name]
        argv = ((quick if args.quick else full)
                + (["--devices", str(devices)] if devices is not None else []))
        try:
            code = mains[name](argv)
        except SystemExit as exc:          # the suite's argparse: its message is on stderr
            code = exc.code
        if code not in (0, None):
            raise InputError("eval", name, f"suite {module} exited with {code}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from ghho_jax.demo import run_demo

    run_demo(out_dir=args.out, quick=args.quick)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ghho-dwa", description="GHHO-DWA path planning for indoor AGVs on occupancy grids.",
                     formatter_class=argparse.RawDescriptionHelpFormatter,
                     epilog="run `ghho-dwa COMMAND --help` for the options and examples of each command")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("plan", help="plan a global path", epilog=EXAMPLES_PLAN,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--map", required=True, help="built-in map name (see `ghho-dwa maps`), bundled "
                   "MovingAI map (movingai:NAME) or a map file (.map, .yaml, .png, .pgm, .npy, .txt)")
    p.add_argument("--start", nargs=2, type=float, metavar=("X", "Y"),
                   help="start cell (x = column, y = row); defaults to the built-in scenario's")
    p.add_argument("--goal", nargs=2, type=float, metavar=("X", "Y"), help="goal cell")
    p.add_argument("--algo", required=True, help="planner name (ghho_jax.registry): " + ", ".join(PLANNER_NAMES))
    p.add_argument("--seed", type=int, default=0, help="first seed (runs use seed, seed+1, ...)")
    p.add_argument("--runs", type=int, default=1, help="number of seeded runs, executed as one batch")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="planner config override (repeatable)")
    p.add_argument("--devices", type=int, default=None, metavar="N",
                   help="shard the batch of runs over the first N JAX devices (default: all)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("navigate", help="run a navigation planner on a scenario (kinematic by default)",
                       epilog=EXAMPLES_NAVIGATE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", required=True, help="unknown-0, unknown-1, unknown-many, dynamic-1..4, lab, "
                   "or random (with --map)")
    p.add_argument("--planner", required=True, help="hho, ghho, dwa, ghho-dwa, ghho-dwa-replan")
    p.add_argument("--map", help="map for --scenario random: built-in name, movingai:NAME or file")
    p.add_argument("--unknown", type=int, default=3, help="unknown static obstacles (random scenarios)")
    p.add_argument("--moving", type=int, default=2, help="moving obstacles (random scenarios)")
    p.add_argument("--profile", choices=["paper", "qbot2e"], default=DEFAULT_PROFILE,
                   help="robot profile: paper = Table 9 (v_max 1.5 m/s, w_max 20 deg/s, radius 0.3 m), "
                   "qbot2e = the QBot 2e (0.7 m/s, 180 deg/s, radius 0.176 m); default: %(default)s")
    p.add_argument("--runs", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backend", default="kinematic", help="kinematic (default), native or mjx (physics)")
    p.add_argument("--max-steps", type=int, default=None, help="step limit per episode (default: from map size)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="controller or DWA config override (repeatable)")
    p.add_argument("--global-algo", default=None,
                   help="global planner instead of GHHO (e.g. anyangle: the exact optimum)")
    p.add_argument("--global-set", action="append", metavar="KEY=VALUE", help="global planner override")
    p.add_argument("--devices", type=int, default=None, metavar="N",
                   help="shard the episode batch (and the global planner's seeds) over the first N JAX "
                   "devices (default: all; kinematic backend)")
    p.add_argument("--record", metavar="FILE.rrd", help="write a rerun recording of the episodes")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_navigate)

    p = sub.add_parser("maps", help="list the built-in maps and their scenarios",
                       epilog="examples:\n  ghho-dwa maps\n  ghho-dwa maps --json",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_maps)

    p = sub.add_parser("eval", help="regenerate the paper's tables and figures into results/",
                       epilog="examples:\n  ghho-dwa eval global\n  ghho-dwa eval navigation --quick\n"
                              "  ghho-dwa eval global --devices 4\n  ghho-dwa eval all",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", nargs="?", default="all", choices=["global", "navigation", "physics", "all"])
    p.add_argument("--quick", action="store_true", help="smoke-test sizes")
    p.add_argument("--devices", type=int, default=None, metavar="N",
                   help="shard the scripts' batched planner seeds and kinematic episodes over the "
                   "first N JAX devices (default: all)")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("demo", help="the main job on the built-in default scenario",
                       epilog="examples:\n  ghho-dwa demo\n  ghho-dwa demo --out /tmp/demo",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="results/demo", help="output folder (created if missing)")
    p.add_argument("--quick", action="store_true", help="reduced size (for tests)")
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from ghho_jax.batch import deterministic_gpu_ops, use_cpu_cores
    from ghho_jax.compile_cache import enable

    try:
        use_cpu_cores()  # every CPU core a JAX device, set before JAX starts (ghho_jax/batch.py)
        deterministic_gpu_ops()  # the same GPU run twice gives the same result (ghho_jax/batch.py)
        enable()         # compiled programs kept across runs (ghho_jax/compile_cache.py)
        return int(args.func(args) or 0)
    except (InputError, OSError) as exc:
        msg = " ".join(str(exc).split())
        sys.stderr.write(f"error: {msg}\n")
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
