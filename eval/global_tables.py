"""Tables 4-7 of the paper (global planners on paper-20 / paper-40), an ablation of the three GHHO
improvements, and the same table on the four MovingAI maps of tests/data.

    .venv/bin/python eval/global_tables.py            # full: 30 runs, 50 agents x 200 iterations
    .venv/bin/python eval/global_tables.py --quick    # smoke test
    .venv/bin/python eval/global_tables.py --devices 4  # seeds sharded over 4 JAX devices

Writes CSV + markdown tables, convergence curves and box plots (PNG) and ``run.json`` (config,
seeds, package versions) under ``--out`` (default ``results/global``).

Column definitions
    success: share of runs that returned a collision-free path (exact test).
    len min/mean/var: path length (m) over successful runs (var = population variance).
    #min: runs whose length is within 1e-4 m of the shortest length any algorithm found on that
        map/scenario (the paper's "frequency of minimum value").
    gap%: mean length / any-angle optimum - 1 (the exact optimum from ghho_jax.reference).
    #opt0.1%: runs within 0.1 % of the any-angle optimum.
    turns min/mean: ghho_jax.metrics.count_turns.
    time min/mean: PlanResult.time_s = the batched call's run time / runs (amortised; compile time
        excluded and reported in run.json); timings are noisy (shared 2-core machine).
    sc mean: mean length after the optional line-of-sight shortcut post-pass (reported apart).
    raw mean: for planners with the any-angle ``refine`` post-pass ("ghho+"), the mean length of
        the raw GHHO path before it (their len columns are the refined paths).

Rows: "ghho" is the paper's GHHO (faithful defaults); "ghho+rel" and "ghho+" are options beyond
the paper (column_relative; the "ghho+" preset = column_relative + refine), measured next to it.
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

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ghho_jax import planning  # noqa: E402

PAPER_ALGOS = ["aco", "aco_ga", "hho", "ssa", "ghho"]
# name -> (registered planner, config overrides)
VARIANTS = {
    "ghho+rel": ("ghho", {"column_relative": True}),
    "ghho+": ("ghho+", {}),            # improved preset: column_relative + any-angle refine
}
ABLATION = {
    "hho": ("hho", {}),
    "hho+chaos": ("hho", {"chaotic_init": True}),
    "hho+segmented": ("hho", {"segmented": True}),
    "hho+mutation": ("hho", {"mutation": True}),
    "ghho": ("ghho", {}),
    "ghho+rel": ("ghho", {"column_relative": True}),
    "ghho+": ("ghho+", {}),
}
POPULATION_ALGOS = {"hho", "ghho", "ghho+", "ssa"}
# planners whose seed batch is sharded over devices (config key "devices")
from ghho_jax.cli import SHARDED_ALGOS  # noqa: E402
FIELDS = ["map", "algo", "runs", "success", "len_min", "len_mean", "len_var", "n_min", "optimum",
          "gap_pct", "n_opt", "turns_min", "turns_mean", "time_min", "time_mean", "sc_mean", "raw_mean"]


def summarize(map_name, algo, results, optimum, best_any):
    ok = [r for r in results if r.success]
    lens = np.array([r.length for r in ok])
    row = {"map": map_name, "algo": algo, "runs": len(results),
           "success": len(ok) / max(len(results), 1), "optimum": optimum}
    if len(ok):
        sc = [r.extra["shortcut"]["length"] for r in ok if "shortcut" in r.extra]
        raw = [r.extra["raw"]["length"] for r in ok if "raw" in r.extra]
        row.update(raw_mean=np.mean(raw) if raw else math.nan)
        row.update(len_min=lens.min(), len_mean=lens.mean(), len_var=lens.var(),
                   n_min=int((lens <= best_any + 1e-4).sum()),
                   gap_pct=100 * (lens.mean() / optimum - 1) if optimum else math.nan,
                   n_opt=int((lens <= optimum * 1.001).sum()) if optimum else 0,
                   turns_min=min(r.turns for r in ok), turns_mean=np.mean([r.turns for r in ok]),
                   sc_mean=np.mean(sc) if sc else math.nan)
    else:
        row.update(len_min=math.nan, len_mean=math.nan, len_var=math.nan, n_min=0,
                   gap_pct=math.nan, n_opt=0, turns_min=math.nan, turns_mean=math.nan,
                   sc_mean=math.nan, raw_mean=math.nan)
    times = [r.time_s for r in results]
    row.update(time_min=min(times), time_mean=float(np.mean(times)))
    return row


def fmt(v):
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4f}"
    return str(v)


def write_table(rows, path: pathlib.Path, title: str):
    with open(path.with_suffix(".csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in FIELDS})
    lines = [f"### {title}", "", "| " + " | ".join(FIELDS) + " |",
             "|" + "---|" * len(FIELDS)]
    lines += ["| " + " | ".join(fmt(r.get(k, "")) for k in FIELDS) + " |" for r in rows]
    text = "\n".join(lines) + "\n"
    path.with_suffix(".md").write_text(text)
    print(text)
    return text


def run_algo(table, name, spec, gm, start, goal, seeds, base_cfg, devices=None):
    algo, over = spec
    if algo not in table:
        print(f"warning: planner {algo!r} is not registered; skipping {name}", file=sys.stderr)
        return None
    if devices is not None and algo in SHARDED_ALGOS:
        over = {**over, "devices": devices}   # kept by the defaults retry below too
    cfg = dict(base_cfg) if algo in POPULATION_ALGOS else {
        k: v for k, v in base_cfg.items() if k in ("iterations",)}
    if algo not in POPULATION_ALGOS and "population" in base_cfg:
        cfg["ants"] = base_cfg["population"]
    cfg.update(over)
    try:
        return table[algo](gm, start, goal, seeds=seeds, config=cfg)
    except Exception as err:  # an unknown key for another engineer's planner: retry defaults
        if algo in POPULATION_ALGOS:
            raise
        print(f"warning: {algo} with {cfg} failed ({err}); retrying with its defaults",
              file=sys.stderr)
        return table[algo](gm, start, goal, seeds=seeds, config=over)


def optimum_of(gm, start, goal):
    try:
        from ghho_jax.reference import anyangle
    except ImportError:
        print("warning: ghho_jax.reference.anyangle missing; no optimality gap", file=sys.stderr)
        return math.nan
    return float(anyangle(gm.occupancy, tuple(start), tuple(goal))[1]) * gm.resolution


def plots(out: pathlib.Path, map_name: str, results_by_algo: dict):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for algo, res in results_by_algo.items():
        curves = [r.extra["curve"] for r in res if "curve" in r.extra]
        if curves:
            ax[0].plot(np.mean(np.asarray(curves, float), axis=0), label=algo)
    ax[0].set_yscale("log")
    ax[0].set_xlabel("iteration")
    ax[0].set_ylabel("mean best fitness (length + penalty)")
    ax[0].legend(fontsize=7)
    names = [a for a, res in results_by_algo.items() if any(r.success for r in res)]
    ax[1].boxplot([[r.length for r in results_by_algo[a] if r.success] for a in names])
    ax[1].set_xticks(range(1, len(names) + 1), names, rotation=30, fontsize=7)
    ax[1].set_ylabel("path length (m)")
    fig.suptitle(map_name)
    fig.tight_layout()
    fig.savefig(out / f"{map_name}_curves_box.png", dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="few runs/iterations (smoke test)")
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--population", type=int, default=50)
    ap.add_argument("--iterations", type=int, default=200)
    ap.add_argument("--maps", nargs="*", default=["paper-20", "paper-40"])
    ap.add_argument("--scen-lines", type=int, default=10)
    ap.add_argument("--scen-runs", type=int, default=5)
    ap.add_argument("--scen-algos", nargs="*", default=["hho", "ssa", "ghho"])
    ap.add_argument("--no-movingai", action="store_true")
    ap.add_argument("--no-ablation", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "results" / "global"))
    ap.add_argument("--devices", type=int, default=None, metavar="N",
                    help="shard each planner's seed batch over the first N JAX devices (default: all)")
    args = ap.parse_args(argv)
    if args.devices is not None:
        from ghho_jax.batch import select_devices
        from ghho_jax.errors import InputError

        try:
            select_devices(args.devices)
        except InputError as err:
            ap.error(f"--devices {args.devices}: {err.why}")
    if args.quick:
        args.runs, args.iterations, args.population = 3, 20, 12
        args.scen_lines, args.scen_runs = 2, 2
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from ghho_jax.maps import builtin_scenario, load_map, read_scen

    table = planning.planners()
    base_cfg = {"population": args.population, "iterations": args.iterations}
    pop_cfg = {**base_cfg, "shortcut": True}
    seeds = list(range(args.runs))
    meta = {"argv": sys.argv[1:], "seeds": seeds, "config": base_cfg, "timing": {},
            "python": platform.python_version(), "platform": platform.platform()}
    import jax
    meta["jax"] = jax.__version__
    meta["numpy"] = np.__version__
    meta["devices"] = [str(d) for d in jax.devices()]
    meta["devices_used"] = args.devices   # --devices (None: all of them)
    texts = []
    main_rows, abl_rows = [], []
    for map_name in args.maps:
        sc = builtin_scenario(map_name)
        gm, start, goal = sc.grid_map, sc.start, sc.goal
        opt = optimum_of(gm, start, goal)
        by_algo = {}
        specs = {a: (a, {}) for a in PAPER_ALGOS}
        specs.update(VARIANTS)
        if not args.no_ablation:
            specs.update(ABLATION)
        for name, spec in specs.items():
            t0 = time.perf_counter()
            res = run_algo(table, name, spec, gm, start, goal, seeds,
                           pop_cfg if spec[0] in POPULATION_ALGOS else base_cfg, args.devices)
            if res is None:
                continue
            by_algo[name] = res
            meta["timing"][f"{map_name}/{name}"] = {
                "wall_s": time.perf_counter() - t0,
                "compile_s": res[0].extra.get("compile_s"),
                "batch_s": res[0].extra.get("batch_s")}
            print(f"{map_name} {name}: {sum(r.success for r in res)}/{len(res)} ok, "
                  f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
        best_any = min([r.length for res in by_algo.values() for r in res if r.success]
                       + [math.inf])
        for name, res in by_algo.items():
            row = summarize(map_name, name, res, opt, best_any)
            if name in PAPER_ALGOS or name in VARIANTS:
                main_rows.append(row)
            if name in ABLATION:
                abl_rows.append(row)
        plots(out, map_name, {k: v for k, v in by_algo.items()
                              if k in PAPER_ALGOS or k in VARIANTS})
    texts.append(write_table(main_rows, out / "tables_4_7",
                             f"Tables 4-7: {args.runs} runs, {args.population} agents x "
                             f"{args.iterations} iterations"))
    if abl_rows:
        texts.append(write_table(abl_rows, out / "ablation", "Ablation of the GHHO improvements"))
    if not args.no_movingai:
        rows = []
        data = ROOT / "tests" / "data"
        for mp in sorted(data.glob("*.map")):
            gm = load_map(mp)
            entries = read_scen(mp.with_suffix(".scen"))
            pick = np.linspace(0, len(entries) - 1, args.scen_lines).round().astype(int)
            per_algo = {a: [] for a in args.scen_algos}
            gaps = {a: [] for a in args.scen_algos}
            for li in pick:
                e = entries[li]
                opt = optimum_of(gm, e.start, e.goal)
                # a fixed waypoint count per map keeps one compiled shape for all its lines
                cfg = {**pop_cfg, "encoding": "waypoints",
                       "waypoints": int(min(40, max(6, math.ceil(max(gm.shape) / 4))))}
                for a in args.scen_algos:
                    res = run_algo(table, a, (a, {}), gm, e.start, e.goal,
                                   list(range(args.scen_runs)), cfg, args.devices)
                    if res is None:
                        continue
                    per_algo[a] += res
                    gaps[a] += [r.length / opt - 1 for r in res if r.success]
                print(f"{mp.stem} line {li} done", file=sys.stderr)
            for a, res in per_algo.items():
                if not res:
                    continue
                ok = [r for r in res if r.success]
                g = np.array(gaps[a]) if gaps[a] else np.array([math.nan])
                sc = [r.extra["shortcut"]["length"] / r.length for r in ok if "shortcut" in r.extra]
                rows.append({"map": mp.stem, "algo": a, "runs": len(res),
                             "success": len(ok) / len(res), "len_min": math.nan,
                             "len_mean": float(np.mean([r.length for r in ok])) if ok else math.nan,
                             "len_var": math.nan, "n_min": 0, "optimum": math.nan,
                             "gap_pct": 100 * float(np.mean(g)),
                             "n_opt": int((g <= 1e-3).sum()),
                             "turns_min": min((r.turns for r in ok), default=math.nan),
                             "turns_mean": float(np.mean([r.turns for r in ok])) if ok else math.nan,
                             "time_min": min(r.time_s for r in res),
                             "time_mean": float(np.mean([r.time_s for r in res])),
                             "sc_mean": float(np.mean(sc)) if sc else math.nan})
        texts.append(write_table(rows, out / "movingai",
                                 f"MovingAI maps: {args.scen_lines} .scen lines x {args.scen_runs} "
                                 "runs (gap% = mean over runs of length/any-angle - 1; sc_mean = "
                                 "shortcut length / raw length)"))
    (out / "run.json").write_text(json.dumps(meta, indent=1, default=str))
    (out / "tables.md").write_text("\n".join(texts))


if __name__ == "__main__":
    main()
