"""Tables 4-7 of the paper (global planners) on paper-20, paper-40 and paper-50, with the exact
optima, the paper-40 corridor analysis, rank-sum tests, and GHHO / ghho+ on the bundled MovingAI
maps (``movingai:*``, the maps of tests/data). One command writes everything:

    ghho-dwa eval global                                   # 30 runs, Table 3 settings -> results/global
    ghho-dwa eval global --quick                           # smoke test (few runs, small budget)
    python -m ghho_jax.suites.global_tables --devices 4    # seeds sharded over 4 JAX devices

and, from the repository root, the repository's files (``eval/global_tables.py`` runs this module):

    .venv/bin/python eval/global_tables.py --out docs/results --readme   # docs/results + README.md

Rows: the paper's planners with their Table 3 defaults (``aco``, ``aco_ga``, ``hho``, ``ssa``,
``ghho`` = the faithful GHHO), ``ghho-rows`` (GHHO with genes measured from row 0, the other
reading of the paper's encoding, see docs/global.md), ``ghho+`` (the improved preset beyond the
paper: GHHO + any-angle refinement of its best hawks and of the A* route), and the exact
references ``column_dp`` (optimum of the column encoding) and ``anyangle`` (any-angle optimum).

Columns: success (runs with a collision-free path, exact test), length min / mean / std (m, over
successful runs; std = sample standard deviation), gap to the column optimum and to the any-angle
optimum (mean length / optimum - 1), runs at the column optimum (length <= it + 1e-6) and at the
any-angle optimum (within 1e-6 relative), turns min / mean (``metrics.count_turns``), time per run
min / mean (s: the batched call's run time / runs, compilation excluded) and compile s (the
batch's compilation, 0 when cached). Timings are wall-clock on a shared machine: noisy.

Writes ``global_tables.md`` (all tables), ``global_tables_4_7.csv``, ``global_readme_table.md``
(the README's table, also inserted into README.md between its markers with ``--readme``) and
``global_run.json`` (arguments, seeds, per-run lengths, timings, versions) under ``--out``
(default ``results/global`` in the current directory). ``--readme`` edits ``./README.md``: run it
from the repository root.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import pathlib
import platform
import sys
import time

import numpy as np

from ghho_jax import planning
from ghho_jax.errors import InputError, exit_with_one_line_errors
from ghho_jax.registry import SHARDED_ALGOS

#: the README that ``--readme`` edits (the current directory's: the repository root)
README = pathlib.Path("README.md")

#: table rows: name -> (registered planner, config overrides)
ROWS = {
    "aco": ("aco", {}),
    "aco_ga": ("aco_ga", {}),
    "hho": ("hho", {}),
    "ssa": ("ssa", {}),
    "ghho": ("ghho", {}),
    "ghho-rows": ("ghho", {"column_relative": False}),
    "ghho+": ("ghho+", {}),
}
REFERENCES = ("column_dp", "anyangle")
POPULATION_ALGOS = {"hho", "ghho", "ghho+", "ssa", "de", "random"}
LABEL = {"aco": "ACO", "aco_ga": "ACO_GA", "hho": "HHO", "ssa": "SSA", "ghho": "GHHO (faithful)",
         "ghho-rows": "GHHO, row genes", "ghho+": "`ghho+` (beyond the paper)",
         "column_dp": "column optimum (exact)", "anyangle": "any-angle optimum (exact)"}
FIELDS = ["map", "planner", "runs", "success", "len_min", "len_mean", "len_std", "gap_col_pct",
          "gap_any_pct", "n_col_opt", "n_any_opt", "turns_min", "turns_mean", "time_min",
          "time_mean", "compile_s"]
README_START = "<!-- global-table:start (eval/global_tables.py writes this block) -->"
README_END = "<!-- global-table:end -->"


def run_algo(table, name, spec, gm, start, goal, seeds, base_cfg, devices=None):
    """Run planner row ``name`` = ``spec`` (planner, overrides): the budget ``base_cfg``
    (population, iterations) goes to the population planners (``ants`` for the colonies),
    ``devices`` to the sharded ones."""
    algo, over = spec
    if algo not in table:
        print(f"warning: planner {algo!r} is not registered; skipping {name}", file=sys.stderr)
        return None
    cfg = {}
    if algo in POPULATION_ALGOS:
        cfg.update(base_cfg)
    elif algo in ("aco", "aco_ga"):
        cfg.update({k: v for k, v in base_cfg.items() if k == "iterations"})
        if "population" in base_cfg:
            cfg["ants"] = base_cfg["population"]
    cfg.update(over)
    if devices is not None and algo in SHARDED_ALGOS:
        cfg["devices"] = devices
    return table[algo](gm, start, goal, seeds=seeds, config=cfg)


def summarize(map_name, name, results, col_opt, any_opt):
    ok = [r for r in results if r.success]
    lens = np.array([r.length for r in ok])
    row = {"map": map_name, "planner": name, "runs": len(results),
           "success": f"{len(ok)}/{len(results)}"}
    if len(ok):
        row.update(len_min=lens.min(), len_mean=lens.mean(),
                   len_std=lens.std(ddof=1) if len(lens) > 1 else 0.0,
                   gap_col_pct=100 * (lens.mean() / col_opt - 1),
                   gap_any_pct=100 * (lens.mean() / any_opt - 1),
                   n_col_opt=int((lens <= col_opt + 1e-6).sum()),
                   n_any_opt=int((lens <= any_opt * (1 + 1e-6)).sum()),
                   turns_min=min(r.turns for r in ok),
                   turns_mean=float(np.mean([r.turns for r in ok])))
    else:
        row.update({k: math.nan for k in FIELDS[4:13]})
    row.update(time_min=min(r.time_s for r in results),
               time_mean=float(np.mean([r.time_s for r in results])),
               compile_s=float(results[0].extra.get("compile_s", 0.0) or 0.0))
    return row


def fmt(v, nd=3):
    if isinstance(v, (float, np.floating)):
        return "–" if math.isnan(v) else f"{v:.{nd}f}"
    return str(v)


def markdown_table(rows, header, keys, digits=None):
    digits = digits or {}
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        lines.append("| " + " | ".join(fmt(r.get(k, ""), digits.get(k, 3)) for k in keys) + " |")
    return "\n".join(lines)


def corridor_cells(gm, path):
    """Free cells the path crosses that have blocked cells directly above and below (or left and
    right): the one-cell-wide corridors."""
    occ = gm.occupancy
    h, w = occ.shape
    cells = set()
    pts = np.asarray(path)
    for a, b in zip(pts[:-1], pts[1:]):
        for t in np.linspace(0.0, 1.0, 64):
            x, y = (a + t * (b - a)).astype(int)
            x, y = min(x, w - 1), min(y, h - 1)
            up = y + 1 >= h or occ[y + 1, x]
            down = y - 1 < 0 or occ[y - 1, x]
            left = x - 1 < 0 or occ[y, x - 1]
            right = x + 1 >= w or occ[y, x + 1]
            if not occ[y, x] and ((up and down) or (left and right)):
                cells.add((int(x), int(y)))
    return sorted(cells)


def corridor_analysis(gm, start, goal, by_planner, col_path):
    """The paper-40 question: how much longer is the best path that avoids the one-row corridor
    the column optimum threads, and which runs use the corridor?"""
    from ghho_jax.geometry import GridIndex, polyline_free
    from ghho_jax.maps.gridmap import GridMap
    from ghho_jax.reference import anyangle, column_optimum

    cells = corridor_cells(gm, col_path)
    if not cells:
        return None
    occ = gm.occupancy.copy()
    for x, y in cells:
        occ[y, x] = True
    blocked = GridMap(occ, resolution=gm.resolution)
    idx = GridIndex.build(occ)
    col = column_optimum(occ, start, goal).length * gm.resolution
    anyl = anyangle(occ, start, goal)[1] * gm.resolution
    use = {}
    for name, res in by_planner.items():
        ok = [r for r in res if r.success]
        use[name] = (sum(not bool(polyline_free(idx, r.path)) for r in ok), len(ok))
    return {"cells": cells, "column_without": col, "anyangle_without": anyl, "uses": use,
            "map_without": blocked}


def ranksum(by_planner, a, others):
    """Mann-Whitney U of planner ``a``'s lengths against each of ``others`` (failed runs count
    as infinitely long); one-sided: ``a`` shorter."""
    from scipy.stats import mannwhitneyu

    out = []
    la = [r.length if r.success else math.inf for r in by_planner.get(a, [])]
    for b in others:
        lb = [r.length if r.success else math.inf for r in by_planner.get(b, [])]
        if not la or not lb:
            continue
        u, p = mannwhitneyu(la, lb, alternative="less")
        out.append({"a": a, "b": b, "u": float(u), "p_less": float(p),
                    "median_a": float(np.median(la)), "median_b": float(np.median(lb))})
    return out


def movingai(table, args, base_cfg, seeds):
    """GHHO (faithful) and ``ghho+`` on ``--scen-lines`` lines of each bundled MovingAI map."""
    from ghho_jax.maps import MOVINGAI_PREFIX, load_map, movingai_names, movingai_scen
    from ghho_jax.reference import anyangle, column_optimum

    rows = []
    for map_name in movingai_names():
        bare = map_name[len(MOVINGAI_PREFIX):]
        gm = load_map(map_name)
        entries = movingai_scen(map_name)
        pick = np.linspace(0, len(entries) - 1, args.scen_lines).round().astype(int)
        stats = {"ghho": [], "ghho+": []}
        n_col = 0
        for li in pick:
            e = entries[li]
            aa = anyangle(gm.occupancy, e.start, e.goal)[1]
            col = column_optimum(gm.occupancy, e.start, e.goal).length
            n_col += math.isfinite(col)
            for name in stats:
                res = run_algo(table, name, ROWS[name], gm, e.start, e.goal, seeds, base_cfg,
                               args.devices)
                for r in res:
                    stats[name].append({"line": int(li), "ok": r.success, "len": r.length,
                                        "any": aa, "col": col,
                                        "fallback": r.extra.get("fallback") is not None,
                                        "time": r.time_s})
        for name, st in stats.items():
            ok = [s for s in st if s["ok"]]
            g_any = np.array([s["len"] / s["any"] - 1 for s in ok]) * 100
            g_col = np.array([s["len"] / s["col"] - 1 for s in ok if math.isfinite(s["col"])]) * 100
            rows.append({"map": bare, "planner": name, "lines": len(pick),
                         "lines_with_column_path": n_col, "runs": len(st),
                         "success": f"{len(ok)}/{len(st)}",
                         "gap_col_pct": float(g_col.mean()) if len(g_col) else math.nan,
                         "gap_any_pct": float(g_any.mean()) if len(g_any) else math.nan,
                         "gap_any_max_pct": float(g_any.max()) if len(g_any) else math.nan,
                         "fallbacks": sum(s["fallback"] for s in st),
                         "time_mean": float(np.mean([s["time"] for s in st]))})
        print(f"{bare}: done", file=sys.stderr, flush=True)
    return rows


def update_readme(block: str, readme: pathlib.Path = README) -> None:
    """Replace the block between README_START and README_END of ``readme`` with ``block``."""
    if not readme.is_file():
        raise InputError("--readme", str(readme), "no such file (run from the repository root)")
    text = readme.read_text()
    if README_START not in text or README_END not in text:
        print("warning: README.md has no global-table markers; not updated", file=sys.stderr)
        return
    a = text.index(README_START) + len(README_START)
    b = text.index(README_END)
    readme.write_text(text[:a] + "\n" + block.strip() + "\n" + text[b:])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="few runs, small budget (smoke test)")
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--population", type=int, default=None, help="default: the planners' (50)")
    ap.add_argument("--iterations", type=int, default=None, help="default: the planners' (200)")
    ap.add_argument("--maps", nargs="*", default=["paper-20", "paper-40", "paper-50"])
    ap.add_argument("--rows", nargs="*", default=list(ROWS), choices=list(ROWS))
    ap.add_argument("--scen-lines", type=int, default=8)
    ap.add_argument("--scen-runs", type=int, default=5)
    ap.add_argument("--no-movingai", action="store_true")
    ap.add_argument("--readme", action="store_true",
                    help="also replace ./README.md's table block (run from the repository root)")
    ap.add_argument("--out", default="results/global",
                    help="output folder (default: %(default)s; the repository's: docs/results)")
    ap.add_argument("--devices", type=int, default=None, metavar="N",
                    help="shard each planner's seed batch over the first N JAX devices (default: all)")
    args = ap.parse_args(argv)
    if args.devices is not None:
        from ghho_jax.batch import select_devices

        try:
            select_devices(args.devices)
        except InputError as err:
            ap.error(f"--devices {args.devices}: {err.why}")
    if args.readme and not README.is_file():     # before the long run, not after it
        ap.error(f"--readme: no {README} in the current directory {pathlib.Path.cwd()} "
                 "(run from the repository root)")
    if args.quick:
        args.runs, args.population, args.iterations = 3, 12, 20
        args.maps, args.scen_lines, args.scen_runs = ["paper-20"], 2, 2
    import jax

    from ghho_jax.maps import builtin_scenario
    from ghho_jax.versions import package_versions

    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = planning.planners()
    base_cfg = {k: v for k, v in (("population", args.population),
                                  ("iterations", args.iterations)) if v is not None}
    seeds = list(range(args.first_seed, args.first_seed + args.runs))
    meta = {"argv": sys.argv[1:] if argv is None else list(argv), "seeds": seeds,
            "budget": base_cfg or "planner defaults (Table 3)", "rows": {k: ROWS[k] for k in args.rows},
            "timing": {}, "runs": {}, "versions": package_versions(),
            "platform": platform.platform(), "devices": [str(d) for d in jax.devices()]}
    main_rows, corridor_text, rank_rows, sections = [], [], [], []
    for map_name in args.maps:
        sc = builtin_scenario(map_name)
        gm, start, goal = sc.grid_map, sc.start, sc.goal
        refs = {a: table[a](gm, start, goal, seeds=[0], config={}) for a in REFERENCES}
        col_opt, any_opt = refs["column_dp"][0].length, refs["anyangle"][0].length
        by = {}
        for name in args.rows:
            t0 = time.perf_counter()
            res = run_algo(table, name, ROWS[name], gm, start, goal, seeds, base_cfg, args.devices)
            if res is None:
                continue
            by[name] = res
            wall = time.perf_counter() - t0
            meta["timing"][f"{map_name}/{name}"] = {"wall_s": wall,
                                                    "compile_s": res[0].extra.get("compile_s"),
                                                    "batch_s": res[0].extra.get("batch_s")}
            meta["runs"][f"{map_name}/{name}"] = [r.length if r.success else None for r in res]
            print(f"{map_name} {name}: {sum(r.success for r in res)}/{len(res)} ok, {wall:.1f} s",
                  file=sys.stderr, flush=True)
        for name, res in by.items():
            main_rows.append(summarize(map_name, name, res, col_opt, any_opt))
        for a in REFERENCES:
            main_rows.append(summarize(map_name, a, refs[a], col_opt, any_opt))
        rank_rows += [dict(r, map=map_name) for r in ranksum(by, "ghho", ["hho", "ssa", "aco", "aco_ga"])]
        cor = corridor_analysis(gm, start, goal, by, refs["column_dp"][0].path)
        if cor is not None and map_name == "paper-40":
            uses = ", ".join(f"{LABEL.get(k, k)} {u}/{n}" for k, (u, n) in cor["uses"].items())
            corridor_text.append(
                f"**{map_name}**: the column optimum ({col_opt:.3f} m) threads a one-cell "
                f"corridor ({len(cor['cells'])} cells: {cor['cells'][0]} ... {cor['cells'][-1]}). "
                f"With those cells blocked, the best column path is {cor['column_without']:.3f} m "
                f"(+{100 * (cor['column_without'] / col_opt - 1):.2f}%) and the any-angle optimum "
                f"{cor['anyangle_without']:.3f} m (+{100 * (cor['anyangle_without'] / any_opt - 1):.2f}% "
                f"over {any_opt:.3f} m). Runs that pass through the corridor: {uses}.")
            meta["corridor"] = {k: v for k, v in cor.items() if k != "map_without"}
    keys = ["planner", "success", "len_min", "len_mean", "len_std", "gap_col_pct", "gap_any_pct",
            "n_col_opt", "n_any_opt", "turns_min", "turns_mean", "time_min", "time_mean",
            "compile_s"]
    header = ["planner", "success", "min m", "mean m", "std m", "gap col.%", "gap any%",
              "#col.opt", "#any opt", "turns min", "turns mean", "time min s", "time mean s",
              "compile s"]
    digits = {"gap_col_pct": 2, "gap_any_pct": 2, "turns_mean": 2, "time_min": 4, "time_mean": 4,
              "compile_s": 1}
    budget = (f"{base_cfg.get('population', 50)} agents x {base_cfg.get('iterations', 200)} "
              "iterations" if base_cfg else "Table 3 defaults (50 agents x 200 iterations)")
    text = [f"# Global planning: Tables 4-7 regenerated", "",
            f"`python eval/global_tables.py {' '.join(meta['argv'])}`: {len(seeds)} runs "
            f"(seeds {seeds[0]}-{seeds[-1]}), {budget}. Column definitions: the script's "
            "docstring.", ""]
    for map_name in args.maps:
        rows = [dict(r, planner=LABEL.get(r["planner"], r["planner"])) for r in main_rows
                if r["map"] == map_name]
        text += [f"## {map_name}", "", markdown_table(rows, header, keys, digits), ""]
    if corridor_text:
        text += ["## The paper-40 corridor", ""] + corridor_text + [""]
    if rank_rows:
        text += ["## Rank-sum tests (Mann-Whitney U, one-sided: GHHO shorter; failures count as "
                 "infinitely long)", "",
                 markdown_table(rank_rows, ["map", "GHHO vs", "U", "p", "median GHHO m",
                                            "median other m"],
                                ["map", "b", "u", "p_less", "median_a", "median_b"],
                                {"u": 1, "p_less": 6}), ""]
    if not args.no_movingai:
        mseeds = list(range(args.first_seed, args.first_seed + args.scen_runs))
        mrows = movingai(table, args, base_cfg, mseeds)
        meta["movingai"] = mrows
        text += [f"## MovingAI maps (tests/data): {args.scen_lines} .scen lines x "
                 f"{args.scen_runs} runs", "",
                 "GHHO is the faithful planner (column encoding: no path where the map needs "
                 "backtracking along the start-goal axis); `ghho+` falls back to the refined A* "
                 "route then (``fallbacks``). Gaps are the mean over successful runs of length / "
                 "optimum - 1.", "",
                 markdown_table(mrows, ["map", "planner", "lines", "lines with a column path",
                                        "runs", "success", "gap col.%", "gap any%",
                                        "max gap any%", "fallbacks", "time mean s"],
                                ["map", "planner", "lines", "lines_with_column_path", "runs",
                                 "success", "gap_col_pct", "gap_any_pct", "gap_any_max_pct",
                                 "fallbacks", "time_mean"],
                                {"gap_col_pct": 2, "gap_any_pct": 3, "gap_any_max_pct": 3,
                                 "time_mean": 4}), ""]
    (out / "global_tables.md").write_text("\n".join(text))
    with open(out / "global_tables_4_7.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        w.writeheader()
        for r in main_rows:
            w.writerow({k: r.get(k, "") for k in FIELDS})
    # the README's table: the paper's planners, GHHO and ghho+, and the two optima
    rm = ["| map | planner | success | min m | mean m | gap to column optimum | gap to any-angle "
          "optimum | runs at the column optimum |", "|---|---|---|---|---|---|---|---|"]
    for r in main_rows:
        if r["planner"] in ("ghho-rows",):
            continue
        rm.append(f"| {r['map']} | {LABEL.get(r['planner'], r['planner'])} | {r['success']} | "
                  f"{fmt(r.get('len_min'))} | {fmt(r.get('len_mean'))} | "
                  f"{fmt(r.get('gap_col_pct'), 2)}% | {fmt(r.get('gap_any_pct'), 2)}% | "
                  f"{r.get('n_col_opt', '')} |")
    block = (f"Generated by `python eval/global_tables.py {' '.join(meta['argv'])}` "
             f"({len(seeds)} runs, {budget}; file `docs/results/global_tables.md`):\n\n"
             + "\n".join(rm))
    (out / "global_readme_table.md").write_text(block + "\n")
    if args.readme:
        update_readme(block)
    (out / "global_run.json").write_text(json.dumps(meta, indent=1, default=str))
    print("\n".join(text))
    return 0


if __name__ == "__main__":
    exit_with_one_line_errors(main)
