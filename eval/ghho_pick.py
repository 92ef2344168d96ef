"""GHHO's mutation pick, ``random`` (the default) against ``nearest``, on random start/goal pairs.

    .venv/bin/python eval/ghho_pick.py --out docs/results/ghho_pick
    .venv/bin/python eval/ghho_pick.py --algo ghho+ --maps paper-50 lab --profiles qbot2e

Each pair is a random navigation scenario of the map (``random_scenarios``, seeds ``--seed0`` on),
planned the way navigation plans it: with the robot's clearance of ``--profiles`` (radius + plan
margin, ``nav.planning.plan_paths``), the planner's seed = the scenario's seed. Reported per map
and profile: successes of each pick, and on the pairs both solve, the length over the any-angle
optimum at the same clearance (median and mean), the paired mean difference (nearest - random)
with a 95 % normal interval, and in how many pairs each is shorter. Writes ``ghho_pick.md`` and
``ghho_pick.json`` (arguments, per-pair lengths, versions) under ``--out``.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import platform
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
PICKS = ("random", "nearest")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--algo", default="ghho", choices=["ghho", "ghho+"])
    ap.add_argument("--maps", nargs="*", default=["paper-20", "paper-40", "paper-50", "lab",
                                                  "movingai:random-32-32-10"])
    ap.add_argument("--profiles", nargs="*", default=["qbot2e", "paper"])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed0", type=int, default=60000)
    ap.add_argument("--out", default=str(ROOT / "results" / "ghho_pick"))
    args = ap.parse_args(argv)
    from ghho_jax.maps import load_map
    from ghho_jax.nav import planning
    from ghho_jax.nav.navigate import controller_config
    from ghho_jax.scenarios import random_scenarios
    from ghho_jax.versions import package_versions

    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lines = ["| map | profile | scenarios | success random / nearest | length / optimum, median: "
             "random / nearest | mean: random / nearest | nearest - random (95% CI) | "
             "nearest shorter / longer |", "|---|---|---|---|---|---|---|---|"]
    record = []
    t0 = time.perf_counter()
    for map_name in args.maps:
        gm = load_map(map_name)
        made, _ = random_scenarios(gm, range(args.seed0, args.seed0 + args.n))
        seeds = [s.seed for s in made]
        for profile in args.profiles:
            cfg = controller_config("ghho-dwa", profile)
            got = {}
            for pick in PICKS:
                planning.clear_cache()
                got[pick] = planning.plan_paths(made, args.algo, seeds, cfg, {"mutation_pick": pick})
            planning.clear_cache()
            opt = planning.plan_paths(made, "anyangle", seeds, cfg, {})
            pairs = [(a.length / o.length, b.length / o.length, s)
                     for a, b, o, s in zip(got["random"], got["nearest"], opt, seeds)
                     if a.success and b.success and o.success]
            r = np.array([p[:2] for p in pairs]).reshape(-1, 2)
            d = r[:, 1] - r[:, 0]
            h = 1.96 * d.std(ddof=1) / math.sqrt(len(d)) if len(d) > 1 else math.nan
            ok = [sum(p.success for p in got[k]) for k in PICKS]
            row = (f"| {map_name} | {profile} | {len(made)} | {ok[0]} / {ok[1]} | "
                   f"{np.median(r[:, 0]):.3f} / {np.median(r[:, 1]):.3f} | "
                   f"{r[:, 0].mean():.3f} / {r[:, 1].mean():.3f} | "
                   f"{d.mean():+.3f} [{d.mean() - h:+.3f}, {d.mean() + h:+.3f}] | "
                   f"{int((d < -1e-9).sum())} / {int((d > 1e-9).sum())} |")
            print(row, flush=True)
            lines.append(row)
            record.append({"map": map_name, "profile": profile, "success": dict(zip(PICKS, ok)),
                           "pairs": [{"seed": s, "random": a, "nearest": b} for a, b, s in pairs]})
    wall = time.perf_counter() - t0
    head = (f"`{args.algo}`, mutation_pick random against nearest; command: `python eval/ghho_pick.py "
            f"--algo {args.algo} --maps {' '.join(args.maps)} --profiles {' '.join(args.profiles)} "
            f"--n {args.n} --seed0 {args.seed0}`; {wall:.0f} s on {platform.processor() or platform.machine()}")
    (out / "ghho_pick.md").write_text(head + "\n\n" + "\n".join(lines) + "\n")
    (out / "ghho_pick.json").write_text(json.dumps(
        {"args": vars(args), "rows": record, "wall_s": wall, "versions": package_versions()},
        indent=1))


if __name__ == "__main__":
    main()
