"""Kinematic vs MuJoCo physics: the fusion scenarios rerun with the QBot 2e in the loop (issue #6).

    .venv/bin/python eval/physics_tables.py                   # default set (see below)
    .venv/bin/python eval/physics_tables.py --quick           # unknown-1 + lab, dwa only
    .venv/bin/python eval/physics_tables.py --profiles paper,qbot2e --ghho-seeds 0,1,2
    .venv/bin/python eval/physics_tables.py --devices 1   # JAX batches on the first device only

``--devices N`` shards the kinematic episode batch and the global planner's seeds (GHHO) over the
first N JAX devices (default: all); the MuJoCo physics episodes run on the host and ignore it.

For every (scenario, robot profile, planner, global planner) the same episodes run twice: with
the kinematic model (``backend="kinematic"``, Eqs. (14)-(16)) and in physics (``backend=
"native"``: MuJoCo C engine, DWA at 10 Hz on the physics pose and velocity, chassis contact =
collision; see :mod:`ghho_jax.fusion_physics`).

Scenarios: ``unknown-0``, ``unknown-1``, ``unknown-many`` (paper-50, 1 m cells) and ``lab``
(Sec. 4.4 room, qbot2e). Profiles: the scenario's own (``paper`` for paper-50: radius 0.3 m,
1.5 m/s, 20 deg/s; in physics a *stand-in* robot: QBot 2e dynamics resized to 0.3 m with a
wider wheel command range) and ``qbot2e`` (the real QBot 2e numbers) on paper-50 as well.
Planners: ``dwa`` (traditional; deterministic, one run), ``ghho-dwa`` with GHHO as the global
planner (``--ghho-seeds``) and ``ghho-dwa`` with the exact any-angle path (``anyangle``) as an
explicitly labelled stand-in for GHHO (deterministic, one run).

Writes under ``--out`` (default ``results/physics``): ``episodes.csv`` (one row per episode and
backend), ``summary.csv`` / ``summary.md`` (per configuration and backend) with a kinematic-vs-
physics comparison section, and ``run.json`` (configs, seeds, versions, timings, failures).
Files are rewritten after every configuration, so an interrupted run leaves what it finished.

Column definitions (summary)
    success: reached / runs. coll: episodes ending in a collision (kinematic: at-fault contact,
    true clearance < radius; physics: chassis contact in MuJoCo). stuck / limit: ended stuck or at
    the step limit. gfail: global planner returned no path (robot never starts). fail: physics
    NaN/divergence. len, time: means over reached episodes. clr_min / clr_mean: minimum and mean
    over episodes of the episode's minimum clearance (centre distance to the true obstacles, m;
    below the radius means overlap).
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import pathlib
import platform
import subprocess
import sys
import time
import traceback

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ghho_jax.cli import SHARDED_ALGOS  # noqa: E402
from ghho_jax.fusion import dwa_config, navigate  # noqa: E402
from ghho_jax.fusion_physics import navigate_physics  # noqa: E402
from ghho_jax.scenarios import get_scenario  # noqa: E402

SCENARIOS = ("unknown-0", "unknown-1", "unknown-many", "lab")
EP_FIELDS = ["scenario", "profile", "planner", "global", "backend", "seed", "reached", "collision",
             "stuck", "time_s", "length", "turns", "smoothness", "min_clearance", "steps", "reason"]
SUM_FIELDS = ["scenario", "profile", "planner", "global", "backend", "runs", "success", "coll",
              "stuck", "limit", "gfail", "fail", "len", "time", "clr_min", "clr_mean", "wall_s"]


def _mean(vals):
    vals = [v for v in vals if v is not None and np.isfinite(v)]
    return float(np.mean(vals)) if vals else None


def summarise(key: dict, rows: list[dict], wall: float) -> dict:
    n = len(rows)
    clear = [r["min_clearance"] for r in rows if r["min_clearance"] is not None]
    reason = [str(r.get("reason") or "") for r in rows]
    return dict(key, runs=n, success=sum(r["reached"] for r in rows),
                coll=sum(bool(r["collision"]) for r in rows),
                stuck=sum(bool(r["stuck"]) and not r["reached"] for r in rows),
                limit=sum(x == "step limit" for x in reason),
                gfail=sum(x.startswith("global planner failed") for x in reason),
                fail=sum(x.startswith("physics NaN") or x.startswith("controller NaN")
                         for x in reason),
                len=_mean([r["length"] for r in rows if r["reached"]]),
                time=_mean([r["time_s"] for r in rows if r["reached"]]),
                clr_min=min(clear) if clear else None, clr_mean=_mean(clear), wall_s=wall)


def fmt(v, digits=3):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def configurations(args) -> list[dict]:
    out = []
    for name in args.scenarios:
        own = get_scenario(name).profile
        profiles = [own] if name == "lab" else [p for p in args.profiles]
        for profile in profiles:
            for planner, algo, seeds in (("dwa", None, [0]),
                                         ("ghho-dwa", "ghho", args.ghho_seeds),
                                         ("ghho-dwa", "anyangle", [0])):
                if planner not in args.planners or (algo and algo not in args.global_algos):
                    continue
                out.append(dict(scenario=name, profile=profile, planner=planner,
                                global_algo=algo, seeds=list(seeds)))
    return out


def device_kwargs(c: dict, devices: int | None) -> tuple[dict, dict]:
    """(``navigate`` kwargs for the kinematic run, ``global_config``) for ``--devices``: the
    episode batch and the seeds of a sharded global planner (GHHO; not the host-side anyangle)."""
    if devices is None:
        return {}, {}
    algo = c["global_algo"] or "ghho"
    gcfg = {"devices": devices} if c["planner"] != "dwa" and algo in SHARDED_ALGOS else {}
    return {"devices": devices}, gcfg


def versions() -> dict:
    import jax
    import mujoco

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, capture_output=True,
                               text=True, timeout=10).stdout.strip() != ""
    except Exception:  # no git: record nothing rather than guess
        commit, dirty = None, None
    return {"python": platform.python_version(), "jax": jax.__version__,
            "mujoco": mujoco.__version__, "numpy": np.__version__, "platform": platform.platform(),
            "devices": [str(d) for d in jax.devices()], "git_commit": commit,
            "git_dirty": dirty}


def write_outputs(out: pathlib.Path, episodes, summaries, meta):
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "episodes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, EP_FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows(episodes)
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, SUM_FIELDS)
        w.writeheader()
        w.writerows(summaries)
    lines = ["# Kinematic vs physics (MuJoCo native, QBot 2e) on the fusion scenarios", "",
             "Generated by `eval/physics_tables.py`; config, seeds and versions in `run.json`.",
             "Column definitions are in the script's docstring. `global=anyangle` is the exact "
             "any-angle path standing in for GHHO (labelled, not GHHO). Profile `paper` in physics "
             "is a stand-in robot (QBot 2e dynamics, radius 0.3 m, wheel range widened for "
             "1.5 m/s).", "",
             "| " + " | ".join(SUM_FIELDS) + " |", "|" + "---|" * len(SUM_FIELDS)]
    for s in summaries:
        lines.append("| " + " | ".join(fmt(s[k]) for k in SUM_FIELDS) + " |")
    lines += ["", "## How physics differs from kinematics (same configuration)", "",
              "| scenario | profile | planner | global | success kin -> phys | coll kin -> phys "
              "| clr_min kin -> phys | len kin -> phys | note |", "|---|---|---|---|---|---|---|---|---|"]
    by = {}
    for s in summaries:
        by.setdefault((s["scenario"], s["profile"], s["planner"], s["global"]), {})[s["backend"]] = s
    for key, d in by.items():
        k, p = d.get("kinematic"), d.get("native")
        if k is None or p is None:
            continue
        notes = []
        if k["success"] != p["success"]:
            notes.append("success differs")
        if k["coll"] != p["coll"]:
            notes.append("collisions differ")
        if k["len"] and p["len"]:
            notes.append(f"len {100 * (p['len'] / k['len'] - 1):+.1f}%")
        lines.append(f"| {' | '.join(fmt(x) for x in key)} | {k['success']}/{k['runs']} -> "
                     f"{p['success']}/{p['runs']} | {k['coll']} -> {p['coll']} | "
                     f"{fmt(k['clr_min'])} -> {fmt(p['clr_min'])} | {fmt(k['len'], 2)} -> "
                     f"{fmt(p['len'], 2)} | {'; '.join(notes) or 'same outcome'} |")
    if meta.get("errors"):
        lines += ["", "## Configurations that raised", ""]
        lines += [f"- {e['config']}: `{e['error']}`" for e in meta["errors"]]
    reasons = {}
    for e in episodes:
        if not e["reached"]:
            reasons.setdefault((e["scenario"], e["profile"], e["planner"], e["global"],
                                e["backend"]), []).append(str(e["reason"]))
    if reasons:
        lines += ["", "## Why episodes did not reach the goal", ""]
        lines += [f"- {' / '.join(fmt(x) for x in k)}: {', '.join(v)}" for k, v in reasons.items()]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    (out / "run.json").write_text(json.dumps(meta, indent=1, default=str))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default=str(ROOT / "results" / "physics"))
    p.add_argument("--scenarios", default=",".join(SCENARIOS))
    p.add_argument("--profiles", default="paper,qbot2e",
                   help="robot profiles for the paper-50 scenarios (lab always uses qbot2e)")
    p.add_argument("--planners", default="dwa,ghho-dwa")
    p.add_argument("--global-algos", default="ghho,anyangle")
    p.add_argument("--ghho-seeds", default="0,1,2")
    p.add_argument("--max-steps", type=int, default=None, help="default: fusion.default_max_steps")
    p.add_argument("--quick", action="store_true", help="unknown-1 + lab, dwa only")
    p.add_argument("--devices", type=int, default=None, metavar="N",
                   help="shard the kinematic episodes and GHHO's seeds over the first N JAX devices "
                   "(default: all)")
    args = p.parse_args(argv)
    if args.devices is not None:
        from ghho_jax.batch import select_devices
        from ghho_jax.errors import InputError

        try:
            select_devices(args.devices)
        except InputError as err:
            p.error(f"--devices {args.devices}: {err.why}")
    if args.quick:
        args.scenarios, args.planners, args.profiles = "unknown-1,lab", "dwa", "qbot2e"
    args.scenarios = [s for s in args.scenarios.split(",") if s]
    args.profiles = [s for s in args.profiles.split(",") if s]
    args.planners = [s for s in args.planners.split(",") if s]
    args.global_algos = [s for s in args.global_algos.split(",") if s]
    args.ghho_seeds = [int(s) for s in args.ghho_seeds.split(",") if s]
    out = pathlib.Path(args.out)
    configs = configurations(args)
    meta = {"argv": sys.argv[1:], "configs": configs, "versions": versions(),
            "backends": ["kinematic", "native"], "max_steps": args.max_steps, "dwa_configs": {},
            "devices_used": args.devices,
            "timings": [], "errors": [], "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    episodes, summaries = [], []
    for c in configs:
        sc = get_scenario(c["scenario"])
        if c["profile"] != sc.profile:
            sc = dataclasses.replace(sc, profile=c["profile"])
        cfg_key = f"{c['profile']}/{c['planner']}"
        meta["dwa_configs"][cfg_key] = dataclasses.asdict(dwa_config(sc, c["planner"]))
        key = dict(scenario=c["scenario"], profile=c["profile"], planner=c["planner"],
                   **{"global": c["global_algo"] or "-"})
        nav_dev, gcfg = device_kwargs(c, args.devices)
        for backend in ("kinematic", "native"):
            t0 = time.perf_counter()
            try:
                if backend == "kinematic":
                    res = navigate(sc, c["planner"], c["seeds"], backend=backend,
                                   max_steps=args.max_steps, global_algo=c["global_algo"],
                                   global_config=gcfg or None, **nav_dev)
                else:  # directly: fusion.navigate does not forward global_algo to physics
                    res = navigate_physics(sc, c["planner"], c["seeds"], backend=backend,
                                           max_steps=args.max_steps, global_algo=c["global_algo"],
                                           global_config=gcfg or None)
            except Exception as exc:  # recorded and reported, never hidden
                meta["errors"].append({"config": dict(key, backend=backend),
                                       "error": f"{type(exc).__name__}: {exc}",
                                       "traceback": traceback.format_exc(limit=4)})
                print(f"ERROR {key} {backend}: {type(exc).__name__}: {exc}", flush=True)
                continue
            wall = time.perf_counter() - t0
            rows = [dict(key, backend=backend, **r) for r in res.episodes]
            episodes += rows
            s = summarise(dict(key, backend=backend), res.episodes, round(wall, 1))
            summaries.append(s)
            note = res.episodes[0].get("physics_model") if res.episodes else None
            meta["timings"].append(dict(key, backend=backend, wall_s=wall, physics_model=note))
            print(" ".join(f"{k}={fmt(v)}" for k, v in s.items()), flush=True)
            write_outputs(out, episodes, summaries, meta)
    meta["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    write_outputs(out, episodes, summaries, meta)
    print(f"wrote {out}/summary.md, summary.csv, episodes.csv, run.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
