"""Wall times of the exact reference planners (``astar``, ``anyangle`` radius 0 and radius r).

For every MovingAI map in ``tests/data`` (a few ``.scen`` lines each, spread over the file, the
longest buckets included) and every built-in scenario (paper-20/40/50, lab; skipped with a note if
``ghho_jax.maps.builtin_scenario`` is missing):

* ``cold``: median over ``--repeats`` runs of the first query with every graph cache cleared
  (includes building the 8-connected graph / the visibility or tangent graph of the map);
* ``warm``: median per-query time over the queries once the map's graph is cached (what a batch
  of queries on one map pays per query);
* graph size of the last query: ``corners`` (convex corners), ``nodes`` and ``edges`` of the graph
  Dijkstra ran on (for astar: free cells and 8-connected edges).

Radius ``--radius`` (cells, default 0.3) runs where start and goal have that clearance. On the
``lab`` map the QBot 2e radius (0.176 m = 3.52 cells) is timed too.

    python eval/bench_reference.py [--repeats 3] [--queries 5] [--radius 0.3]

Host side, single process; on a shared machine the numbers are noisy (medians help).
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from ghho_jax.maps import load_map, read_scen
from ghho_jax.reference import solve_anyangle
from ghho_jax.reference.anyangle import clear_caches as clear_anyangle_caches
from ghho_jax.reference.astar import astar, clear_caches as clear_astar_caches, grid_graph

DATA = Path(__file__).resolve().parent.parent / "tests" / "data"
QBOT_RADIUS_M = 0.176


def clear_caches() -> None:
    clear_astar_caches()
    clear_anyangle_caches()


def run_astar(occ, s, g):
    path, length = astar(occ, s, g)
    graph = grid_graph(occ)
    return length, {"nodes": int((~occ).sum()), "edges": int(graph.nnz)}


def run_anyangle(occ, s, g, r):
    sol = solve_anyangle(occ, s, g, r)
    return sol.length, sol.stats


def bench(name, occ, queries, algo, r, repeats):
    fn = (lambda s, g: run_astar(occ, s, g)) if algo == "astar" else (
        lambda s, g: run_anyangle(occ, s, g, r))
    cold = []
    for _ in range(repeats):
        clear_caches()
        t0 = time.perf_counter()
        fn(*queries[0])
        cold.append(time.perf_counter() - t0)
    warm, lengths, stats = [], [], {}
    for s, g in queries:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            length, stats = fn(s, g)
            times.append(time.perf_counter() - t0)
        warm.append(statistics.median(times))
        lengths.append(length)
    finite = [x for x in lengths if np.isfinite(x)]
    return {
        "map": name, "algo": algo, "r": r, "q": len(queries),
        "solved": len(finite), "cold": statistics.median(cold), "warm": statistics.median(warm),
        "corners": stats.get("corners", "-"), "nodes": stats.get("nodes", "-"),
        "edges": stats.get("edges", "-"),
        "len": float(np.mean(finite)) if finite else float("nan"),
    }


def clearance_ok(occ, cells, r):
    from ghho_jax.geometry import path_clearance

    return all(path_clearance(occ, np.asarray([c], float) + 0.5) >= r for c in cells)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--queries", type=int, default=5)
    ap.add_argument("--radius", type=float, default=0.3, help="radius in cells")
    args = ap.parse_args(argv)

    cases = []  # (name, occ, [(start, goal)], extra radii)
    for path in sorted(DATA.glob("*.map")):
        scen = path.with_suffix(".scen")
        if not scen.exists():
            continue
        entries = read_scen(scen)
        pick = np.unique(np.linspace(len(entries) // 2, len(entries) - 1, args.queries).astype(int))
        cases.append((path.stem, load_map(path).occupancy,
                      [(entries[i].start, entries[i].goal) for i in pick], []))
    try:
        from ghho_jax.maps import builtin_names, builtin_scenario
    except ImportError:
        print("note: ghho_jax.maps.builtin_scenario not available yet: built-in maps skipped")
        builtin_names = None
    if builtin_names is not None:
        for name in builtin_names():
            bs = builtin_scenario(name)
            extra = [QBOT_RADIUS_M / bs.grid_map.resolution] if name == "lab" else []
            cases.append((name, bs.grid_map.occupancy, [(bs.start, bs.goal)], extra))

    print(f"# bench_reference  python {platform.python_version()}  numpy {np.__version__}  "
          f"repeats={args.repeats}  cpu_count={os.cpu_count()}")
    head = (f"{'map':<24} {'HxW':>7} {'algo':<8} {'r_cells':>7} {'q':>2} {'ok':>2} "
            f"{'cold_s':>8} {'warm_s':>8} {'corners':>7} {'nodes':>6} {'edges':>7} {'mean_len':>9}")
    print(head)
    print("-" * len(head))
    for name, occ, queries, extra in cases:
        runs = [("astar", 0.0), ("anyangle", 0.0)]
        for r in [args.radius] + extra:
            qs = [(s, g) for s, g in queries if clearance_ok(occ, (s, g), r)]
            if not qs:
                print(f"{name:<24} radius {r:.3g}: no query with start/goal clearance >= r, skipped")
                continue
            runs.append(("anyangle", r, qs))
        for run in runs:
            algo, r = run[0], run[1]
            qs = run[2] if len(run) > 2 else queries
            row = bench(name, occ, qs, algo, r, args.repeats)
            hw = f"{occ.shape[0]}x{occ.shape[1]}"
            print(f"{name:<24} {hw:>7} {algo:<8} {r:>7.3g} {row['q']:>2} {row['solved']:>2} "
                  f"{row['cold']:>8.4f} {row['warm']:>8.4f} {row['corners']!s:>7} "
                  f"{row['nodes']!s:>6} {row['edges']!s:>7} {row['len']:>9.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
