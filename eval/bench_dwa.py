"""Speed of one DWA control step (JAX) against a plain NumPy per-sample Python-loop DWA.

    .venv/bin/python eval/bench_dwa.py [--batch 1024] [--big-batch 16384] [--repeats 20]
    XLA_FLAGS=--xla_force_host_platform_device_count=2 .venv/bin/python eval/bench_dwa.py --episodes 1024

With several JAX devices (on a CPU: one forced host device per core, as above) the batch and the
episodes are also timed sharded over all of them (XLA runs one device's elementwise work on one
thread, so a single CPU device uses one core).

Reports, after compilation (compile time printed apart): one robot, one control step at the
paper's sample grid (3 x 11) and at 20 x 20; a vmapped batch of robots (robot-control-steps/s,
improved and traditional); whole batched episodes of the plain DWA driving to a goal
(``ghho_jax.nav.runner.run_episodes`` with the controller's goal mode: ``lax.scan`` over the steps);
the NumPy reference (same samples, same terms, same rays, float64) and the speed ratio, plus
whether both pick the same (v, w). Timings on a shared CPU are noisy.
"""
from __future__ import annotations

import argparse
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from ghho_jax.dwa import batched_step, default_config, dwa_step, jitted_step, make_world
from ghho_jax.dwa.controller import goal_mode, make_route, stack_routes
from ghho_jax.geometry import sample_field, segment_free
from ghho_jax.maps.gridmap import GridMap


def bench_world():
    occ = np.zeros((50, 50), bool)
    occ[20:30, 30] = True
    occ[10, 10:25] = True
    occ[35:45, 15:18] = True
    return make_world(GridMap(occ), moving=[[20.0, 5.0, 20.0, 45.0, 1.0, 0.5]], max_moving=2)


# --------------------------------------------------------------------------- NumPy reference
class NumpyDWA:
    """The same step as ghho_jax.dwa.planner.dwa_step, one sample / ray / step at a time."""

    def __init__(self, cfg, world):
        self.c = cfg
        self.field = np.asarray(world.field, np.float64)
        self.spc = float(world.spc)
        self.origin = np.asarray(world.origin, np.float64)
        self.res = float(world.resolution)
        self.index = type(world.index)(*(np.asarray(a) for a in world.index))
        self.mov = np.asarray(world.moving, np.float64)
        self.mvalid = np.asarray(world.moving_valid)

    def moving(self, t):
        out = []
        for m in self.mov:
            s, e, sp = m[0:2], m[2:4], m[4]
            L = math.hypot(*(e - s))
            if L < 1e-9 or sp <= 0:
                out.append((s, np.zeros(2)))
                continue
            u = (e - s) / L
            ph = (sp * (t + m[8])) % (2 * L)
            out.append((s + u * (L - abs(ph - L)), u * sp * (1 if ph < L else -1)))
        return out

    def dist(self, p, mpos):
        d = float(sample_field(self.field, self.spc, (np.asarray(p) - self.origin) / self.res))
        for j, (q, _) in enumerate(mpos):
            if self.mvalid[j]:
                m = self.mov[j]
                g = np.maximum(np.abs(np.asarray(p) - q) - m[6:8], 0.0)
                d = min(d, math.hypot(*g) - m[5])
        return d

    def rays(self, o, angles, rng, cone, mpos):
        ds, hits = [], []
        for a in angles:
            t, hit = 0.0, False
            for _ in range(self.c.ray_iters):
                d = self.dist(o + t * np.array([math.cos(a), math.sin(a)]), mpos)
                if d <= self.c.ray_hit_tol + t * cone:
                    hit = True
                    break
                t = min(t + max(d, self.c.ray_hit_tol), rng + 1.0)
            ds.append(t)
            hits.append(hit and t <= rng)
        return np.array(ds), np.array(hits)

    def step(self, state, goal, t):
        c = self.c
        x0, y0, th0, vc, wc = map(float, state)
        goal = np.asarray(goal, float)
        mnow = self.moving(t)
        nv, nw = c.samples
        vs = np.linspace(np.clip(vc - c.brake_v * c.dt, c.v_min, c.v_max),
                         np.clip(vc + c.acc_v * c.dt, c.v_min, c.v_max), nv)
        ws = np.linspace(np.clip(wc - c.brake_w * c.dt, -c.w_max, c.w_max),
                         np.clip(wc + c.acc_w * c.dt, -c.w_max, c.w_max), nw)
        d_t = math.hypot(*(goal - (x0, y0)))
        # sector and trap rays, LOS: once per step
        span = c.sector_span
        ang = th0 + wc * c.horizon + np.linspace(-span, span, c.sector_rays)
        fan_r = min(d_t, c.sector_max_range)
        rd, rh = self.rays(np.array([x0, y0]), ang, fan_r, math.sin(span / (c.sector_rays - 1)), mnow)
        half = max(abs(wc) * c.sector_tau / 2, c.trap_min_half_angle)
        ta = th0 + half * np.linspace(-1, 1, c.trap_rays)
        td, th = self.rays(np.array([x0, y0]), ta, min(d_t, c.trap_max_range),
                           math.sin(half / (c.trap_rays - 1)), mnow)
        hp = np.array([x0, y0]) + td[:, None] * np.stack([np.cos(ta), np.sin(ta)], 1)
        run = best = 0
        for r in range(c.trap_rays):
            if not th[r]:
                run = 0
                continue
            if r > 0 and th[r - 1]:
                mid, chord = 0.5 * (hp[r] + hp[r - 1]), math.hypot(*(hp[r] - hp[r - 1]))
                run = run + 1 if self.dist(mid, mnow) < max(c.radius, c.trap_connect_ratio * chord) else 1
            else:
                run = 1
            best = max(best, run)
        trapped = best >= c.trap_min_run
        gi = lambda p: (np.asarray(p) - self.origin) / self.res
        los = bool(segment_free(self.index, gi((x0, y0)), gi(goal)))
        sp = d_t / (c.los_samples - 1)
        for s in np.linspace(0, 1, c.los_samples):
            if self.dist(np.array([x0, y0]) + s * (goal - (x0, y0)), mnow) < c.radius + sp / 2:
                los = False
        dyn = trapped and not los
        rows = []
        for v in vs:                                   # the per-sample Python loop
            for w in ws:
                x, y, th = x0, y0, th0
                gap, first = np.inf, None
                for k in range(c.n_steps):
                    x, y, th = x + v * math.cos(th) * c.dt, y + v * math.sin(th) * c.dt, th + w * c.dt
                    tk = (k + 1) * c.dt
                    pred = [(q + tk * u, u) for q, u in mnow]
                    g = self.dist((x, y), pred) - c.radius
                    gap = min(gap, g)
                    if g < 0 and first is None:
                        first = k
                trav = abs(v) * (first if first is not None else c.n_steps) * c.dt
                dist = trav if first is not None else trav + max(g, 0.0)
                dist = max(dist - c.brake_margin_steps * abs(v) * c.dt, 0.0)
                slack = min(dist - v * v / (2 * c.brake_v), dist - w * w / (2 * c.brake_w))
                bearing = math.atan2(goal[1] - y, goal[0] - x)
                head = math.pi - abs((bearing - th + math.pi) % (2 * math.pi) - math.pi)
                hw = max(abs(w) * c.sector_tau / 2, c.sector_min_half_angle)
                inside = np.abs((ang - th + np.pi) % (2 * np.pi) - np.pi) <= hw
                force = np.where(rh, c.sector_k * np.exp(-(rd - c.sector_d0) ** 2 / (2 * c.sector_delta ** 2)), 0)
                sec = force[inside].sum() / max(inside.sum(), 1)
                att = max(d_t + c.v_max * c.horizon - math.hypot(goal[0] - x, goal[1] - y), 0.0)
                rows.append((v, w, slack, head, min(max(gap, 0), c.clearance_cap), v, sec, att))
        a = np.array(rows)
        ok = a[:, 2] >= 0
        norm = lambda col: a[:, col] / a[ok, col].sum() if a[ok, col].sum() > 0 else 0 * a[:, col]
        score = ((c.trap_weight if dyn else c.alpha) * norm(3) + c.beta * norm(4) + c.gamma * norm(5)
                 - c.epsilon * a[:, 6] / (max(ok.sum(), 1) * c.sector_k)
                 + (c.attraction_weight if los else 0.0) * norm(7))
        score = np.where(ok, score, -np.inf)
        i = int(np.argmax(score)) if ok.any() else int(np.argmax(a[:, 2]))
        return a[i, 0], a[i, 1]


# --------------------------------------------------------------------------- timing helpers
def batch_inputs(world, goal, b, rng):
    """Host rows of a ``b``-robot batch step: random states in the bench world, one goal, t = 0,
    nothing sensed."""
    st = np.c_[rng.uniform(3, 47, (b, 2)), rng.uniform(-3, 3, b), rng.uniform(0, 1.5, b),
               rng.uniform(-0.3, 0.3, b)].astype(np.float32)
    return (st, np.tile(np.asarray(goal, np.float32), (b, 1)), np.zeros((b,), np.float32),
            np.zeros((b, world.max_unknown), bool))


def sharded_block(cfg):
    """The batch step as a ``sharded_call`` block: rows of :func:`batch_inputs`, the world shared."""
    def block(r, w):
        return jax.vmap(lambda a, g_, t_, s_: dwa_step(cfg, w, a, g_, t_, s_)[:2])(*r)

    return block


def time_fn(fn, repeats):
    best = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best.append(time.perf_counter() - t0)
    return float(np.median(best)), float(np.min(best))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--big-batch", type=int, default=0, help="also time this batch (GPU runs)")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--numpy-steps", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=256, help="robots in the episode benchmark (0: skip)")
    ap.add_argument("--episode-steps", type=int, default=300)
    args = ap.parse_args()
    world = bench_world()
    rng = np.random.default_rng(0)
    print(f"jax {jax.__version__} on {jax.devices()[0].device_kind}; world 50x50 cells, "
          f"1 moving obstacle; timings are medians (min) of {args.repeats} runs on a shared CPU")
    goal = jnp.array([45.0, 45.0], jnp.float32)
    sensed = jnp.zeros((world.max_unknown,), bool)
    for label, over in (("paper grid 3x11", {}), ("20x20 grid", dict(n_v=20, n_w=20))):
        cfg = default_config(**over)
        step = jitted_step(cfg)
        st = jnp.array([5.0, 5.0, 0.7, 0.8, 0.05], jnp.float32)
        t0 = time.perf_counter()
        jax.block_until_ready(step(world, st, goal, 0.0, sensed))
        comp = time.perf_counter() - t0
        med, mn = time_fn(lambda: step(world, st, goal, 0.0, sensed), args.repeats * 5)
        print(f"[{label}] {cfg.n_samples} samples x {cfg.n_steps} steps: compile {comp:.2f} s; "
              f"one robot one step {med * 1e3:.3f} ms (min {mn * 1e3:.3f} ms)")
        # NumPy reference on the same states
        ref = NumpyDWA(cfg, world)
        states = np.c_[rng.uniform(3, 47, (args.numpy_steps, 2)), rng.uniform(-3, 3, args.numpy_steps),
                       rng.uniform(0, 1.5, args.numpy_steps), rng.uniform(-0.3, 0.3, args.numpy_steps)]
        same, t_np = 0, []
        for s in states:
            from ghho_jax.dwa.world import true_clearance
            if float(true_clearance(world, jnp.asarray(s[:2], jnp.float32), 0.0)) < cfg.radius:
                s[:2] = [5.0, 5.0]
            t0 = time.perf_counter()
            vn, wn = ref.step(s, np.asarray(goal), 0.0)
            t_np.append(time.perf_counter() - t0)
            vj, wj, _ = step(world, jnp.asarray(s, jnp.float32), goal, 0.0, sensed)
            same += int(abs(vn - float(vj)) < 1e-3 and abs(wn - float(wj)) < 1e-3)
        tn = float(np.median(t_np))
        print(f"[{label}] NumPy per-sample loop: {tn * 1e3:.1f} ms/step -> JAX is {tn / med:.0f}x "
              f"faster; same (v, w) chosen in {same}/{len(states)} states")
    for b, variant in [(args.batch, "improved"), (args.batch, "traditional")] + (
            [(args.big_batch, "improved")] if args.big_batch else []):
        cfg = default_config(variant=variant)
        f = batched_step(cfg)
        rows = batch_inputs(world, goal, b, rng)
        st, gs, ts, ss = (jnp.asarray(a) for a in rows)
        t0 = time.perf_counter()
        jax.block_until_ready(f(world, st, gs, ts, ss))
        comp = time.perf_counter() - t0
        med, mn = time_fn(lambda: f(world, st, gs, ts, ss), max(3, args.repeats // 2))
        print(f"[batch {b}, paper grid, {variant}] compile {comp:.2f} s; {med * 1e3:.1f} ms per "
              f"batch step -> {b / med:,.0f} robot-control-steps/s (best {b / mn:,.0f})")
        if len(jax.devices()) > 1:
            # the same batch sharded over every device (on a CPU: one XLA host device per core,
            # XLA_FLAGS=--xla_force_host_platform_device_count=N; one device runs one thread)
            from ghho_jax.planners.common import sharded_call

            block = sharded_block(cfg)
            _, comp, _ = sharded_call(("bench_dwa", cfg), block, rows, world)
            runs = [sharded_call(("bench_dwa", cfg), block, rows, world)[2]
                    for _ in range(max(3, args.repeats // 2))]
            med, mn = float(np.median(runs)), float(min(runs))
            print(f"[batch {b}, paper grid, {variant}, sharded over {len(jax.devices())} devices] "
                  f"compile {comp:.2f} s; {med * 1e3:.1f} ms per batch step -> {b / med:,.0f} "
                  f"robot-control-steps/s (best {b / mn:,.0f})")
    if args.episodes:
        # whole episodes of the plain DWA driving to a goal (the controller's goal mode, what the
        # "dwa" navigation planner runs): ``nav.runner.run_episodes``, segments of ``lax.scan``
        # over the steps, vmapped over robots; on one device, then sharded over all of them
        from ghho_jax.nav.runner import run_episodes

        b, k = args.episodes, args.episode_steps
        starts = np.c_[rng.uniform(3, 8, (b, 2)), rng.uniform(-3, 3, b)]
        goals = rng.uniform(40, 47, (b, 2))
        routes = stack_routes([make_route(np.stack([s[:2], g])) for s, g in zip(starts, goals)])
        n_dev = len(jax.devices())
        for variant in ("improved", "traditional"):
            cfg = goal_mode(default_config(variant=variant))
            for devices in [1] + ([n_dev] if n_dev > 1 else []):
                def episodes():
                    return run_episodes(cfg, world, routes, starts, k, devices=devices)

                t0 = time.perf_counter()
                episodes()
                comp = time.perf_counter() - t0
                ts = []
                for _ in range(3):
                    t0 = time.perf_counter()
                    out = episodes()
                    ts.append(time.perf_counter() - t0)
                done = int(np.sum(out["steps"]))     # executed steps (episodes stop at the goal)
                where = f"sharded over {devices} devices" if devices > 1 else "one device"
                print(f"[episodes {b} robots x <= {k} steps, {variant}, {where}] first call "
                      f"{comp:.1f} s; {min(ts):.2f} s -> {done / np.median(ts):,.0f} "
                      f"robot-control-steps/s (best {done / min(ts):,.0f}; {done:,} executed "
                      f"steps); reached {int(np.sum(out['reached']))}/{b}")

if __name__ == "__main__":
    main()
