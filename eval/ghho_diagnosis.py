"""Controlled experiments on GHHO's parts, on the column encoding and its fitness.

    .venv/bin/python eval/ghho_diagnosis.py                      # the docs/global.md table
    .venv/bin/python eval/ghho_diagnosis.py --variants ghho hho --maps paper-20 --seeds 100:130

Every variant is a registered planner plus config overrides, run for the same seeds on the same
problem (start/goal of the built-in map). Reported per map and variant: feasible runs, mean length,
its gap to the exact optimum of the encoding (``column_dp``) with a 95 % t-interval over the runs,
best length, how many runs found the column optimum (within 1e-6), and the batch time. Writes
``diagnosis.md`` and ``diagnosis.json`` (config, seeds, versions, per-run lengths) under ``--out``.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import platform
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]

GHHO = {"chaotic_init": True, "segmented": True, "mutation": True}
#: name -> (planner, config overrides)
VARIANTS = {
    "ghho": ("ghho", {}),
    "ghho-no-chaos": ("ghho", {"chaotic_init": False}),
    "ghho-no-segmented": ("ghho", {"segmented": False}),
    "ghho-no-mutation": ("ghho", {"mutation": False}),
    "ghho-penalty": ("ghho", {"infeasible": "penalty"}),
    "ghho-pick-nearest": ("ghho", {"mutation_pick": "nearest"}),
    "ghho-pool-free": ("ghho", {"mutation_pool": "free"}),
    "ghho-pool-either": ("ghho", {"mutation_pool": "both-either"}),
    "ghho-pool-either-16": ("ghho", {"mutation_pool": "both-either", "mutation_rounds": 16}),
    "ghho-rounds-1": ("ghho", {"mutation_rounds": 1}),
    "ghho-rounds-16": ("ghho", {"mutation_rounds": 16}),
    "ghho-chaos-per-hawk": ("ghho", {"chaos_seq": "hawk"}),
    "ghho-relative": ("ghho", {"column_relative": True}),
    "ghho-rows": ("ghho", {"column_relative": False}),
    "hho-rows": ("hho", {"column_relative": False}),
    "ghho-levy-1": ("ghho", {"levy_scale": 1.0}),
    "hho": ("hho", {}),
    "hho-relative": ("hho", {"column_relative": True}),
    "hho-relative-penalty": ("hho", {"column_relative": True, "infeasible": "penalty"}),
    "ssa-relative": ("ssa", {"column_relative": True}),
    "de+mutation-relative": ("de", {"mutation": True, "column_relative": True}),
    "ghho-relative-r1": ("ghho", {"column_relative": True, "mutation_rounds": 1}),
    "ghho-relative-init4": ("ghho", {"column_relative": True, "mutation_init_rounds": 4}),
    "ghho-relative-init64": ("ghho", {"column_relative": True, "mutation_init_rounds": 64}),
    "ghho-relative-r2": ("ghho", {"column_relative": True, "mutation_rounds": 2}),
    "ghho-relative-either": ("ghho", {"column_relative": True, "mutation_pool": "both-either"}),
    "ghho-relative-free": ("ghho", {"column_relative": True, "mutation_pool": "free"}),
    "ghho-relative-nearest": ("ghho", {"column_relative": True, "mutation_pick": "nearest"}),
    "ghho-relative-no-mutation": ("ghho", {"column_relative": True, "mutation": False}),
    "hho-penalty": ("hho", {"infeasible": "penalty"}),
    "hho+mutation": ("hho", {"mutation": True}),
    "ssa": ("ssa", {}),
    "random": ("random", {}),
    "random+mutation": ("random", {"mutation": True}),
    "de": ("de", {}),
    "de+mutation": ("de", {"mutation": True}),
}
DEFAULT = ["ghho", "ghho-no-chaos", "ghho-no-segmented", "ghho-no-mutation", "ghho-penalty",
           "ghho-pick-nearest", "ghho-pool-free", "ghho-rounds-1", "ghho-chaos-per-hawk",
           "ghho-relative", "ghho-levy-1", "hho", "hho+mutation", "ssa", "random",
           "random+mutation", "de", "de+mutation"]


def seeds_arg(text: str) -> list[int]:
    if ":" in text:
        a, b = text.split(":")
        return list(range(int(a), int(b)))
    return [int(v) for v in text.split(",")]


def t_interval(x: np.ndarray) -> tuple[float, float]:
    from scipy import stats

    if len(x) < 2:
        return (math.nan, math.nan)
    h = stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x))
    return (float(x.mean() - h), float(x.mean() + h))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variants", nargs="*", default=DEFAULT, choices=sorted(VARIANTS))
    ap.add_argument("--maps", nargs="*", default=["paper-20", "paper-40"])
    ap.add_argument("--seeds", type=seeds_arg, default=list(range(30)), help="a:b or a,b,c")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                    help="override applied to every variant (e.g. iterations=50)")
    ap.add_argument("--out", default=str(ROOT / "results" / "diagnosis"))
    args = ap.parse_args(argv)
    from ghho_jax.maps import builtin_scenario
    from ghho_jax.planning import get_planner
    from ghho_jax.reference import column_optimum
    from ghho_jax.versions import package_versions

    extra = {}
    for item in args.set:
        k, _, v = item.partition("=")
        extra[k] = json.loads(v)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, runs = [], {}
    for map_name in args.maps:
        sc = builtin_scenario(map_name)
        best = column_optimum(sc.grid_map.occupancy, sc.start, sc.goal).length * sc.grid_map.resolution
        for name in args.variants:
            algo, cfg = VARIANTS[name]
            cfg = {**cfg, **extra}
            t0 = time.perf_counter()
            res = get_planner(algo)(sc.grid_map, sc.start, sc.goal, seeds=args.seeds, config=cfg)
            wall = time.perf_counter() - t0
            lens = np.array([r.length for r in res if r.success])
            gap = 100 * (lens / best - 1) if len(lens) else np.array([])
            lo, hi = t_interval(gap)
            row = {"map": map_name, "variant": name, "planner": algo, "config": cfg,
                   "feasible": f"{len(lens)}/{len(res)}",
                   "mean": float(lens.mean()) if len(lens) else math.nan,
                   "gap_pct": float(gap.mean()) if len(gap) else math.nan, "gap_lo": lo, "gap_hi": hi,
                   "best": float(lens.min()) if len(lens) else math.nan,
                   "n_column_opt": int((lens <= best + 1e-6).sum()),
                   "batch_s": float(res[0].extra.get("batch_s", math.nan)),
                   "compile_s": float(res[0].extra.get("compile_s", math.nan)), "wall_s": wall,
                   "column_optimum": best}
            rows.append(row)
            runs[f"{map_name}/{name}"] = [r.length if r.success else None for r in res]
            print(f"{map_name:9s} {name:22s} {row['feasible']:>6s} mean {row['mean']:8.3f} "
                  f"gap {row['gap_pct']:6.2f}% [{lo:6.2f}, {hi:6.2f}] best {row['best']:8.3f} "
                  f"opt {row['n_column_opt']:2d} batch {row['batch_s']:6.2f}s wall {wall:6.1f}s",
                  flush=True)
    lines = ["| map | variant | config | feasible | mean length | gap to column optimum (95% CI) "
             "| best | runs at column optimum | batch s |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cfg = ", ".join(f"{k}={v}" for k, v in r["config"].items()) or "defaults"
        lines.append(f"| {r['map']} | {r['variant']} | `{r['planner']}` {cfg} | {r['feasible']} | "
                     f"{r['mean']:.3f} | {r['gap_pct']:.2f}% [{r['gap_lo']:.2f}, {r['gap_hi']:.2f}] | "
                     f"{r['best']:.3f} | {r['n_column_opt']} | {r['batch_s']:.2f} |")
    (out / "diagnosis.md").write_text("\n".join(lines) + "\n")
    meta = {"argv": sys.argv[1:], "seeds": args.seeds, "maps": args.maps, "rows": rows,
            "runs": runs, "versions": package_versions(), "python": platform.python_version(),
            "platform": platform.platform()}
    (out / "diagnosis.json").write_text(json.dumps(meta, indent=1, default=str))


if __name__ == "__main__":
    main()
