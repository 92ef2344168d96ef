"""Physics throughput of the closed-loop arena (QBot 2e in ``paper-50``).

Unit: an **env-step** is one physics step (``model.opt.timestep`` = 5 ms) of one environment.
One control period (0.1 s, DWA at 10 Hz) is ``arena.n_substeps`` = 20 env-steps per environment.

The arena is the ``paper-50`` built-in map (merged boxes + walls) with two obstacle slots (one
static unknown box, one moving box), the same model the closed loop uses. Each environment
starts on a different free cell and is driven by a random (v, omega) held for each control period
(open loop, so the number measures the physics, not the controller). ``--dwa`` additionally times
the closed loop with the jitted, vmapped improved DWA as the controller.

    python eval/bench_physics.py                       # native (threads 1 and 2) + mjx on CPU
    python eval/bench_physics.py --backend native --batch 1024,4096
    python eval/bench_physics.py --backend mjx --batch 1024,4096,16384,65536   # on a GPU

Compile time (MJX: first call of the jitted batched step) is reported apart from the timed runs;
timed runs call ``block_until_ready``.
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from ghho_jax.maps import builtin_scenario
from ghho_jax.sim import Obstacle, Scenario, arena_for, check_start


def make_scenarios(batch: int, seed: int = 0) -> list[Scenario]:
    bs = builtin_scenario("paper-50")
    gm = bs.grid_map
    rng = np.random.default_rng(seed)
    free = np.argwhere(~gm.occupancy)
    goal = gm.to_world(gm.cell_centre(bs.goal))
    static = Obstacle(start=(24.5, 4.5))
    mover = Obstacle(start=(4.5, 20.5), end=(4.5, 30.5), speed=0.5)
    out, tries = [], 0
    while len(out) < batch:
        y, x = free[rng.integers(len(free))]
        xy = gm.to_world(gm.cell_centre((x, y)))
        tries += 1
        if np.hypot(*(xy - np.array([24.5, 4.5]))) < 1.0:
            continue
        try:
            check_start(gm, xy)
        except Exception:
            continue
        out.append(Scenario(gm, (float(xy[0]), float(xy[1]), float(rng.uniform(-np.pi, np.pi))),
                            (float(goal[0]), float(goal[1])), (static, mover)))
    return out


def random_actions(rng, periods: int, batch: int) -> np.ndarray:
    v = rng.uniform(0.0, 0.6, (periods, batch))
    w = rng.uniform(-1.5, 1.5, (periods, batch))
    return np.stack([v, w], axis=-1)


def bench_native(batch: int, periods: int, nthread: int, seed: int = 0,
                 repeat: int = 3, explicit_pairs: bool = True) -> dict:
    from ghho_jax.sim.native import NativeSim

    scs = make_scenarios(batch, seed)
    arena = arena_for(scs, explicit_pairs=explicit_pairs)
    sim = NativeSim(arena, nthread=nthread)
    st = sim.reset(scs)
    acts = random_actions(np.random.default_rng(seed), periods, batch)
    st = sim.step(st, acts[0])                     # warm-up (thread pool start)
    walls = []
    for _ in range(repeat):                        # the machine is shared: best and median
        s = sim.reset(scs)
        t0 = time.perf_counter()
        for k in range(periods):
            s = sim.step(s, acts[k])
        walls.append(time.perf_counter() - t0)
    st = s
    wall = min(walls)
    n = batch * periods * arena.n_substeps
    sim.close()
    return dict(backend="native", batch=batch, nthread=nthread, periods=periods, wall=wall,
                env_steps=n, rate=n / wall, median_rate=n / float(np.median(walls)),
                collided=int(st.ever_collided.sum()),
                failed=int(st.failed.sum()), boxes=arena.n_boxes)


def bench_mjx(batch: int, periods: int, seed: int = 0) -> dict:
    import jax

    from ghho_jax.sim.mjx_backend import MjxSim

    scs = make_scenarios(batch, seed)
    arena = arena_for(scs)
    t0 = time.perf_counter()
    sim = MjxSim(arena)
    st = sim.reset(scs)
    jax.block_until_ready(st.pose)
    t_setup = time.perf_counter() - t0
    acts = random_actions(np.random.default_rng(seed), periods + 1, batch).astype(np.float32)
    t0 = time.perf_counter()
    st = sim.step(st, acts[0])
    jax.block_until_ready(st.pose)
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    for k in range(periods):
        st = sim.step(st, acts[k + 1])
    jax.block_until_ready(st.pose)
    wall = time.perf_counter() - t0
    n = batch * periods * arena.n_substeps
    return dict(backend="mjx", batch=batch, periods=periods, wall=wall, env_steps=n,
                rate=n / wall, compile=t_compile, setup=t_setup,
                collided=int(np.asarray(st.ever_collided).sum()),
                failed=int(np.asarray(st.failed).sum()), device=str(jax.devices()[0]),
                boxes=arena.n_boxes)


def bench_dwa_native(batch: int, periods: int, nthread: int, seed: int = 0) -> dict:
    import jax

    from ghho_jax.dwa import default_config
    from ghho_jax.sim.closed_loop import DWAController, Observation
    from ghho_jax.sim.native import NativeSim

    scs = make_scenarios(batch, seed)
    arena = arena_for(scs)
    sim = NativeSim(arena, nthread=nthread)
    cfg = default_config("qbot2e")
    ctl = DWAController(cfg, scs)
    fn = jax.jit(ctl)
    st = sim.reset(scs)
    cs = ctl.init()

    def obs(s):
        return Observation(*(np.asarray(a, np.float32) for a in
                             (s.pose, s.vel, s.t, s.goal, s.obstacle_xy)))

    t0 = time.perf_counter()
    a, cs = fn(obs(st), cs)
    jax.block_until_ready(a)
    t_compile = time.perf_counter() - t0
    t_ctrl = t_phys = 0.0
    for _ in range(periods):
        t0 = time.perf_counter()
        a, cs = fn(obs(st), cs)
        a = np.asarray(a)
        t1 = time.perf_counter()
        st = sim.step(st, a)
        t2 = time.perf_counter()
        t_ctrl += t1 - t0
        t_phys += t2 - t1
    n = batch * periods * arena.n_substeps
    sim.close()
    return dict(batch=batch, periods=periods, compile=t_compile, t_ctrl=t_ctrl, t_phys=t_phys,
                rate=n / (t_ctrl + t_phys), phys_rate=n / t_phys,
                periods_per_s=batch * periods / (t_ctrl + t_phys))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--backend", choices=["native", "mjx", "both"], default="both")
    p.add_argument("--batch", default=None,
                   help="comma list of batch sizes (default: native 1024, mjx 64 on CPU / "
                        "1024 on GPU), e.g. 1024,4096,16384,65536")
    p.add_argument("--periods", type=int, default=20, help="control periods timed per run")
    p.add_argument("--threads", default=None, help="native threads, comma list (default 1,2)")
    p.add_argument("--repeat", type=int, default=3, help="native timed runs (best, median)")
    p.add_argument("--dwa", action="store_true", help="also time the closed loop with the DWA")
    p.add_argument("--compare-pairs", action="store_true",
                   help="native: also time the arena without explicit contact pairs (broadphase "
                        "over all geoms, the model before the explicit-pair change)")
    args = p.parse_args(argv)
    import jax
    import mujoco

    gpu = any(d.platform == "gpu" for d in jax.devices())
    print(f"# bench_physics  mujoco {mujoco.__version__}  jax {jax.__version__}  "
          f"devices {jax.devices()}  cpus {os.cpu_count()}  {platform.processor() or platform.machine()}")
    print("# env-step = one 5 ms physics step of one environment (20 per 0.1 s control period)")
    if hasattr(os, "getloadavg"):
        print(f"# load average before the run: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cpus")
    batches = None if args.batch is None else [int(b) for b in args.batch.split(",")]
    if args.backend in ("native", "both"):
        threads = [1, 2] if args.threads is None else [int(t) for t in args.threads.split(",")]
        for b in batches or [1024]:
            for t, pairs in [(t, pr) for t in threads
                             for pr in ((True, False) if args.compare_pairs else (True,))]:
                r = bench_native(b, args.periods, t, repeat=args.repeat, explicit_pairs=pairs)
                print(f"native  batch {b:6d}  threads {t}  pairs {'on ' if pairs else 'off'}  "
                      f"{r['env_steps']:9d} env-steps in "
                      f"{r['wall']:.3f} s  = {r['rate']:12,.0f} env-steps/s best of "
                      f"{args.repeat} (median {r['median_rate']:,.0f})  (map boxes {r['boxes']}, collided {r['collided']}, failed {r['failed']})")
        if args.dwa:
            for b in batches or [256]:
                r = bench_dwa_native(b, args.periods, 2)
                print(f"native+DWA  batch {b:6d}  DWA compile {r['compile']:.2f} s  controller "
                      f"{r['t_ctrl']:.3f} s  physics {r['t_phys']:.3f} s  -> "
                      f"{r['rate']:12,.0f} env-steps/s closed loop  "
                      f"({r['periods_per_s']:,.0f} control periods/s)")
    if args.backend in ("mjx", "both"):
        for b in batches or [1024 if gpu else 64]:
            r = bench_mjx(b, args.periods)
            print(f"mjx     batch {b:6d}  setup {r['setup']:.2f} s  compile {r['compile']:.2f} s  "
                  f"{r['env_steps']:9d} env-steps in {r['wall']:.3f} s  = {r['rate']:12,.0f} "
                  f"env-steps/s  on {r['device']}  (collided {r['collided']}, failed "
                  f"{r['failed']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
