"""Is a GPU run repeatable? The GHHO plans of the same random paper-50 scenarios, made by
``--runs`` processes at once with XLA's deterministic GPU kernels on and as many with them off;
prints how many plans (their lengths) differ between the runs of each setting and across them.

    PYTHONPATH=$PWD python3 eval/gpu_determinism.py --seed0 100000 --n 2000 --runs 2

One process: ``--one S N OUT FLAG`` (FLAG true/false), the GHHO plans of ``nav.planning.plan_paths``
(the suites' planning, QBot 2e, ``ghho-dwa``), lengths and seconds written to OUT."""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time


def one(s0: int, n: int, out: str) -> None:
    from ghho_jax.maps.builtin import builtin_map
    from ghho_jax.nav import planning
    from ghho_jax.nav.navigate import controller_config
    from ghho_jax.scenarios import random_scenarios

    made, _ = random_scenarios(builtin_map("paper-50"), range(s0, s0 + n), n_unknown=3,
                               n_moving=2, profile="qbot2e")
    t = time.perf_counter()
    plans = planning.plan_paths(made, "ghho", [sc.seed for sc in made],
                                controller_config("ghho-dwa", "qbot2e", None), {})
    with open(out, "w") as f:
        json.dump({"length": [p.length if p.success else None for p in plans],
                   "plan_s": time.perf_counter() - t}, f)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed0", type=int, default=100000)
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--one", nargs=4, metavar=("S", "N", "OUT", "FLAG"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        s0, n, out, _ = args.one
        one(int(s0), int(n), out)
        return 0
    tmp = tempfile.mkdtemp(prefix="gpu_det_")
    procs = {}
    for flag in ("true", "false"):
        for r in range(args.runs):
            out = os.path.join(tmp, f"{flag}{r}.json")
            env = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false",
                   "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} "
                                f"--xla_gpu_deterministic_ops={flag}".strip()}
            procs[(flag, r)] = (out, subprocess.Popen(
                [sys.executable, __file__, "--one", str(args.seed0), str(args.n), out, flag], env=env))
    got = {}
    for key, (out, p) in procs.items():
        if p.wait() != 0:
            print(f"run {key} failed (exit {p.returncode})")
            return 1
        with open(out) as f:
            got[key] = json.load(f)
    import jax

    print(f"device: {jax.devices()[0].device_kind}; {args.n} scenarios from seed {args.seed0}")
    keys = list(got)
    for i, a in enumerate(keys):
        for b in keys[i + 1:]:
            d = sum(x != y for x, y in zip(got[a]["length"], got[b]["length"]))
            print(f"deterministic={a[0]} run {a[1]} vs deterministic={b[0]} run {b[1]}: "
                  f"{d} of {args.n} plans differ")
    for key in keys:
        print(f"deterministic={key[0]} run {key[1]}: {got[key]['plan_s']:.1f} s of planning")
    return 0


if __name__ == "__main__":
    sys.exit(main())
