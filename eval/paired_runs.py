"""Paired comparison of two ``eval/bench_navigation.py --json`` runs of the same scenarios.

    .venv/bin/python eval/paired_runs.py ghho_dwa.json dwa.json

Both runs must have the same ``--n``, ``--seed``, ``--map``, ``--distinct``, ``--unknown`` and
``--moving`` (so episode ``i`` is the same scenario in both) and their per-episode lists (written
for ``--n`` <= 20,000). Prints, for each run, reached / at-fault collisions / stuck, and on the
episodes that both reached the mean and median time to goal and path length, the per-episode
ratio A / B (median, mean, 90th percentile) and how often A was lower. Measures; decides
nothing.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

SAME = ("n", "seed", "map", "distinct", "unknown", "moving", "profile")


def load(path: str) -> dict:
    run = json.loads(Path(path).read_text())
    if "episodes" not in run or "time_to_goal_each" not in run["episodes"]:
        raise SystemExit(f"error: {path}: no per-episode results (a bench_navigation --json run "
                         "with --n <= 20,000 of this version)")
    return run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("a")
    ap.add_argument("b")
    args = ap.parse_args(argv)
    runs = [load(args.a), load(args.b)]
    differ = {k: [r["args"].get(k) for r in runs] for k in SAME
              if runs[0]["args"].get(k) != runs[1]["args"].get(k)}
    if differ:
        raise SystemExit(f"error: the runs are of different scenarios: {differ}")
    names = [f"{r['args']['planner']} {r['args'].get('dwa_config') or ''}".strip() for r in runs]
    t = [np.array([np.nan if x is None else x for x in r["episodes"]["time_to_goal_each"]], float)
         for r in runs]
    length = [np.array(r["episodes"]["path_length_each"], float) for r in runs]
    for name, r in zip(names, runs):
        e = r["episodes"]
        print(f"{name}: reached {e['reached']}, collisions {e['collision']}, stuck {e['stuck']} "
              f"of {r['args']['n']}")
    both = ~np.isnan(t[0]) & ~np.isnan(t[1])
    print(f"reached by both: {int(both.sum())}")
    for label, (x, y) in (("time to goal (s)", t), ("path length (m)", length)):
        x, y = x[both], y[both]
        ratio = x / y
        print(f"{label}: A mean {x.mean():.2f} median {np.median(x):.2f}; B mean {y.mean():.2f} "
              f"median {np.median(y):.2f}; A/B median {np.median(ratio):.3f} mean {ratio.mean():.3f} "
              f"p90 {np.percentile(ratio, 90):.3f}; A lower in {100 * np.mean(x < y):.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
