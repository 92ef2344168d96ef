"""Round-robin A/B timing of the sharded 1024-robot DWA step under several configurations.

    XLA_FLAGS=--xla_force_host_platform_device_count=2 .venv/bin/python eval/bench_dwa_ab.py \
        '{}' '{"use_sector": false}' '{"variant": "traditional"}' [--batch 1024] [--rounds 10]

Each argument is a JSON object of :func:`ghho_jax.dwa.default_config` overrides (paper profile,
the world of ``eval/bench_dwa.py``). Every configuration is compiled first; then the
configurations are timed in turns, ``--rounds`` times 3 calls each, so that the host's drift
(~2x within an hour on a shared 2-core VM) hits them all alike. Prints the median, first
quartile and minimum per batch step, robot-control-steps/s, and the share of robots whose chosen
(v, w) equals the first configuration's. Measures; decides nothing.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "eval"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("configs", nargs="+", help="JSON objects of config overrides")
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=10)
    args = ap.parse_args(argv)

    import jax

    from bench_dwa import batch_inputs, bench_world, sharded_block
    from ghho_jax.dwa import default_config
    from ghho_jax.errors import check_json_object
    from ghho_jax.planners.common import sharded_call

    overrides = [check_json_object("configs", text) for text in args.configs]
    world = bench_world()
    b = args.batch
    rows = batch_inputs(world, [45.0, 45.0], b, np.random.default_rng(0))
    runs = []
    for i, over in enumerate(overrides):
        cfg = default_config(**over)
        block = sharded_block(cfg)
        out, compile_s, _ = sharded_call(("bench_dwa_ab", i, cfg), block, rows, world)
        runs.append((over, cfg, block, np.stack([np.asarray(o) for o in out], -1)))
        print(f"compiled {json.dumps(over)} in {compile_s:.1f} s", flush=True)
    times: list[list[float]] = [[] for _ in runs]
    for _ in range(args.rounds):
        for i, (_, cfg, block, _) in enumerate(runs):
            for _ in range(3):
                times[i].append(sharded_call(("bench_dwa_ab", i, cfg), block, rows, world)[2])
    first = runs[0][3]
    print(f"batch {b} on {len(jax.devices())} x {jax.devices()[0].device_kind}; {3 * args.rounds} "
          f"runs each, in turns")
    for (over, _, _, out), t in zip(runs, times):
        t = np.asarray(t)
        same = float(np.mean(np.all(np.abs(out - first) < 1e-4, axis=-1)))
        print(f"{json.dumps(over):58s} median {np.median(t) * 1e3:6.2f} ms, p25 "
              f"{np.percentile(t, 25) * 1e3:6.2f}, min {t.min() * 1e3:6.2f} -> "
              f"{b / np.median(t):,.0f} robot-control-steps/s; same (v, w) as the first: {same:.3f}")
    return 0


if __name__ == "__main__":
    from ghho_jax.errors import exit_with_one_line_errors

    exit_with_one_line_errors(main)
