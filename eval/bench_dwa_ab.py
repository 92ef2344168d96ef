"""Round-robin A/B timing of the sharded 1024-robot DWA step under several configurations.

    XLA_FLAGS=--xla_force_host_platform_device_count=2 .venv/bin/python eval/bench_dwa_ab.py \
        '{}' '{"use_sector": false}' '{"variant": "traditional"}' [--batch 1024] [--rounds 10]

Each argument is a JSON object of :func:`ghho_jax.dwa.default_config` overrides (paper profile,
the world of ``eval/bench_dwa.py``). Every configuration is compiled first; then the
configurations are timed in turns, ``--rounds`` times 3 calls each, so that the host's drift
(~2x within an hour on a shared 2-core VM) hits them all alike. Prints the median, first
quartile and minimum per batch step, robot-control-steps/s, and the share of robots whose chosen
(v, w) equals the first configuration's. Measures; decides nothing.

``--floor`` also times, in the same turns, blocks that make *only* the clearance lookups of the
first configuration's step, and nothing else: the known-map bilinear lookup, the boxes and the
moving obstacles at each point, as the step does for every rollout point and ray-marching step
(:func:`lookup_block`). One block per part, because every part is a separate pass in the step:

* the rollout points (``n_samples * n_steps``);
* the sphere-tracing steps of the sector and continuity rays (``(sector_rays + trap_rays) *
  ray_iters``; in the step they are 16 dependent passes, here one);
* the line-of-sight points and the ray-connectivity midpoints (``los_samples + trap_rays - 1``);
* a block with no lookup at all: the cost of one sharded call.

The floor is that call cost plus each part's time above it. A step that makes these lookups
cannot be faster than the floor, however the rest of it is written.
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
    ap.add_argument("--floor", action="store_true",
                    help="also time the first configuration's clearance lookups alone")
    args = ap.parse_args(argv)

    import jax

    from bench_dwa import batch_inputs, bench_world, sharded_block
    from ghho_jax.dwa import default_config
    from ghho_jax.errors import InputError
    from ghho_jax.planners.common import sharded_call

    overrides = []
    for text in args.configs:
        try:
            over = json.loads(text)
        except json.JSONDecodeError as err:
            raise InputError("configs", text, f"not JSON: {err}") from None
        if not isinstance(over, dict):
            raise InputError("configs", text, "must be a JSON object")
        overrides.append(over)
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
    parts = lookup_parts(runs[0][1]) if args.floor else []
    for name, count in parts:
        block = lookup_block(count)
        cfg = (name, count)
        _, compile_s, _ = sharded_call(("bench_dwa_ab", "floor", cfg), block, rows, world)
        runs.append(({"lookups": name, "per_robot": count}, ("floor", cfg), block, None))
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
        same = ("" if out is None else
                f"; same (v, w) as the first: {np.mean(np.all(np.abs(out - first) < 1e-4, -1)):.3f}")
        print(f"{json.dumps(over):58s} median {np.median(t) * 1e3:6.2f} ms, p25 "
              f"{np.percentile(t, 25) * 1e3:6.2f}, min {t.min() * 1e3:6.2f} -> "
              f"{b / np.median(t):,.0f} robot-control-steps/s{same}")
    if parts:
        med = [float(np.median(t)) for t in times[-len(parts):]]
        call = med[-1]
        floor = call + sum(m - call for m in med[:-1])
        print(f"lookup floor of {json.dumps(runs[0][0])}: {floor * 1e3:.2f} ms per batch step "
              f"(call {call * 1e3:.2f} ms + " + " + ".join(
                  f"{name} {(m - call) * 1e3:.2f}" for (name, _), m in zip(parts[:-1], med[:-1]))
              + f") -> at most {b / floor:,.0f} robot-control-steps/s; the step itself: "
              f"{float(np.median(times[0])) * 1e3:.2f} ms")
    return 0


def lookup_parts(cfg) -> list[tuple[str, int]]:
    """The clearance lookups per robot of one step of ``cfg``, by part (module docstring)."""
    rays = (cfg.sector_rays * cfg.use_sector + cfg.trap_rays * cfg.use_dynamic_weighting)
    los = cfg.los_samples * cfg.use_attraction + (cfg.trap_rays - 1) * cfg.use_dynamic_weighting
    parts = [("rollouts", cfg.n_samples * cfg.n_steps), ("rays", rays * cfg.ray_iters),
             ("line of sight", los)]
    return [(name, int(n)) for name, n in parts if n] + [("none (the call)", 0)]


def lookup_block(count: int):
    """A ``sharded_call`` block (rows of ``bench_dwa.batch_inputs``) that makes ``count``
    clearance lookups per robot -- known map, boxes (masked by ``sensed``, as in the step) and the
    moving obstacles -- and returns their minimum. The points are fixed offsets scaled by each
    robot's speed, within 3 m of it: computing them costs a multiply-add, and XLA cannot fold them
    into constants."""
    import jax
    import jax.numpy as jnp

    from ghho_jax.dwa.world import moving_distance_xy, moving_state, static_clearance_xy

    angle = np.linspace(0.0, 14.0 * np.pi, max(count, 1))
    reach = np.linspace(0.1, 3.0, max(count, 1))
    ox, oy = (reach * np.cos(angle)).astype(np.float32), (reach * np.sin(angle)).astype(np.float32)

    def block(r, w):
        def one(state, goal, t, sensed):
            if count == 0:
                return state[0] + goal[0] + t
            px, py = state[0] + ox * state[3], state[1] + oy * state[3]
            mpos, _ = moving_state(w, t)
            seen = jnp.ones(mpos.shape[:1], bool)
            return jnp.min(jnp.minimum(
                static_clearance_xy(w, px, py, sensed),
                moving_distance_xy(w, px, py, mpos[:, 0], mpos[:, 1], seen)))
        return jax.vmap(one)(*r)

    return block


if __name__ == "__main__":
    try:
        sys.exit(main())
    except Exception as err:  # one line, non-zero exit
        from ghho_jax.errors import InputError

        if isinstance(err, InputError):
            print(f"error: {err}", file=sys.stderr)
            sys.exit(2)
        raise
