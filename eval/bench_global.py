"""Speed of the batched JAX planners: all runs of one call as one jitted computation.

    .venv/bin/python eval/bench_global.py                 # 30 GHHO/HHO runs on paper-40, cold CLI
    .venv/bin/python eval/bench_global.py --runs 1 30 256 --no-cold   # batch-size sweep

Reported apart: compile time (ahead of time, once per shape) and run time (best and median of
``--repeat`` calls after ``block_until_ready``), and the amortised time per run. ``--cold`` (on by
default) also times the whole command a user types, ``ghho-dwa plan --map M --algo ghho --runs 30``
(``python -m ghho_jax``), in a fresh process with the compile cache off
(``GHHO_JAX_COMPILE_CACHE=off``): import, problem build, compilation and the runs, for paper-40 and
the MovingAI maps given by ``--cold-maps`` (start/goal from line ``--scen-line`` of the .scen).

The mealpy comparison (optional; mealpy is not a dependency, ``make bench-deps`` installs it, and
it is skipped with a message when it is absent) runs mealpy's ``OriginalHHO`` on the same fitness
(``encoding.fitness`` in NumPy, same encoding, 50 hawks x 200 iterations) and compares its per-run
time with ours. The CPU is split into one JAX device per core
(``ghho_jax.batch.use_cpu_cores``, as the CLI does; ``--cpu-devices 1`` for one). Timings on a
shared machine are noisy: the load average is recorded next to them.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import time

import numpy as np

from ghho_jax.planners import common, encoding as enc, hho

ROOT = pathlib.Path(__file__).resolve().parents[1]


def bench_jax(algo, gm, start, goal, runs, params, repeat):
    seeds = list(range(runs))
    out, spec, prob_np, info, compile_s, run_s = common.run_batch(algo, hho.run, params, gm, start,
                                                                  goal, seeds)
    times = [run_s]
    for _ in range(repeat - 1):
        times.append(common.run_batch(algo, hho.run, params, gm, start, goal, seeds)[-1])
    ok = out.best_fit < float(prob_np.penalty)
    return {"algo": algo, "runs": runs, "compile_s": compile_s, "run_best_s": min(times),
            "run_median_s": statistics.median(times), "per_run_s": min(times) / runs,
            "feasible": int(ok.sum()), "mean_length": float(out.best_fit[ok].mean()) if ok.any() else None,
            "encoding": spec.kind, "dim": spec.dim, "load_avg": os.getloadavg()}


def bench_mealpy(gm, start, goal, params, runs):
    try:
        from mealpy import HHO, FloatVar
    except ImportError:
        print("mealpy is not installed (it is not a dependency; `make bench-deps` installs it): "
              "no mealpy comparison")
        return None
    spec, prob_np, _ = enc.build(gm, start, goal, column_relative=params.column_relative)

    def f(x):
        return float(enc.fitness(spec, prob_np, np.asarray(x), np)[0])

    problem = {"obj_func": f, "bounds": FloatVar(lb=prob_np.lb.tolist(), ub=prob_np.ub.tolist()),
               "minmax": "min", "log_to": None}
    times, fits = [], []
    for seed in range(runs):
        model = HHO.OriginalHHO(epoch=params.iterations, pop_size=params.population)
        t0 = time.perf_counter()
        best = model.solve(problem, seed=seed)
        times.append(time.perf_counter() - t0)
        fits.append(float(best.target.fitness))
    return {"algo": "mealpy.OriginalHHO", "runs": runs, "per_run_s": float(np.mean(times)),
            "per_run_min_s": min(times), "fitness": fits}


def cold_cli(map_arg, start, goal, runs):
    """Wall time of ``python -m ghho_jax plan ... --runs N --json`` in a fresh process, compile
    cache off; the JSON's per-run times give the run part."""
    cmd = [sys.executable, "-m", "ghho_jax", "plan", "--map", str(map_arg), "--algo", "ghho",
           "--runs", str(runs), "--json"]
    if start is not None:
        cmd += ["--start", str(start[0]), str(start[1]), "--goal", str(goal[0]), str(goal[1])]
    env = {**os.environ, "GHHO_JAX_COMPILE_CACHE": "off", "PYTHONPATH": str(ROOT)}
    load = os.getloadavg()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-2000:])
    res = json.loads(proc.stdout.splitlines()[-1])
    ok = [r for r in res["runs"] if r["success"]]
    return {"command": " ".join(["ghho-dwa"] + cmd[3:]), "wall_s": wall,
            "runs_s": sum(r["time_s"] for r in res["runs"]), "success": f"{len(ok)}/{runs}",
            "mean_length": float(np.mean([r["length"] for r in ok])) if ok else None,
            "load_avg_before": load}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--map", default="paper-40")
    ap.add_argument("--runs", type=int, nargs="*", default=[30])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--config", default="{}", help="JSON overrides for the HHO/GHHO params")
    ap.add_argument("--mealpy-runs", type=int, default=2)
    ap.add_argument("--no-mealpy", action="store_true")
    ap.add_argument("--no-cold", action="store_true")
    ap.add_argument("--cold-maps", nargs="*",
                    default=["tests/data/random-32-32-10.map", "tests/data/warehouse-10-20-10-2-1.map"])
    ap.add_argument("--scen-line", type=int, default=100)
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / "global_bench.json"))
    ap.add_argument("--cpu-devices", type=int, default=None,
                    help="JAX CPU devices (default: as the CLI, one per core; 1: one device)")
    args = ap.parse_args(argv)
    from ghho_jax.batch import use_cpu_cores
    from ghho_jax.errors import check_json_object

    use_cpu_cores(args.cpu_devices)     # as the CLI does, before JAX starts

    import jax

    from ghho_jax.maps import builtin_scenario, read_scen
    from ghho_jax.versions import package_versions

    over = check_json_object("--config", args.config)
    report = {"map": args.map, "devices": [str(d) for d in jax.devices()], "argv": sys.argv[1:],
              "versions": package_versions(), "cpu_count": os.cpu_count(), "results": [],
              "cold": []}
    if not args.no_cold:       # first, before this process's own compilations warm anything
        for m in [args.map] + list(args.cold_maps):
            if m.endswith(".map"):
                e = read_scen(ROOT / pathlib.Path(m).with_suffix(".scen"))[args.scen_line]
                r = cold_cli(m, e.start, e.goal, 30)
            else:
                r = cold_cli(m, None, None, 30)
            report["cold"].append(r)
            print(f"cold `{r['command']}`: {r['wall_s']:.2f} s in all, runs {r['runs_s']:.2f} s, "
                  f"{r['success']} ok (load {r['load_avg_before'][0]:.2f})", flush=True)
    sc = builtin_scenario(args.map)
    ghho_p = common.make_params(hho.HHOParams, {"chaotic_init": True, "segmented": True,
                                                "mutation": True, **over})
    hho_p = common.make_params(hho.HHOParams, over)
    for runs in args.runs:
        for name, p in (("ghho", ghho_p), ("hho", hho_p)):
            r = bench_jax(name, sc.grid_map, sc.start, sc.goal, runs, p, args.repeat)
            report["results"].append(r)
            print(f"{name:5s} {args.map} runs={runs:5d}: compile {r['compile_s']:.2f} s, run best "
                  f"{r['run_best_s']:.3f} s (median {r['run_median_s']:.3f} s), "
                  f"{1e3 * r['per_run_s']:.2f} ms/run, feasible {r['feasible']}/{runs} "
                  f"(load {r['load_avg'][0]:.2f})", flush=True)
    if not args.no_mealpy:
        m = bench_mealpy(sc.grid_map, sc.start, sc.goal, hho_p, args.mealpy_runs)
        report["mealpy"] = m if m is not None else "not installed"
        if m is not None:
            print(f"mealpy OriginalHHO: {m['per_run_s']:.3f} s/run (mean of {m['runs']})")
            for r in report["results"]:
                r["speedup_vs_mealpy_per_run"] = m["per_run_s"] / r["per_run_s"]
                print(f"  speed-up per run vs mealpy: {r['algo']} (batch {r['runs']}): "
                      f"{r['speedup_vs_mealpy_per_run']:.1f}x")
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1, default=str))


if __name__ == "__main__":
    main()
