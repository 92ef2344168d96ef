"""Scale-out throughput: runs/s against batch size (and device count), through the one entry point
(``ghho_jax.planners.common.sharded_call``, the mesh/``shard_map`` machinery of ``ghho_jax.batch``).

One-GPU run (launched once, under a 10-minute limit), from the repository root, with a Python
whose JAX sees the GPU (on the project's device machine that is plain ``python3``, JAX with CUDA,
no ``.venv`` there; ``$OUT`` is the folder that comes back):

    PYTHONUNBUFFERED=1 timeout 590 python3 eval/bench_scale.py --max-seconds 480 --json $OUT/bench_scale_gpu.json

(about 480 s of sweeps + JAX start-up + the last point; the JSON is rewritten after every point,
so a run cut short still leaves what it finished). Elsewhere:

    .venv/bin/python eval/bench_scale.py --quick                      # CPU smoke run (~1 min: compiles)
    .venv/bin/python eval/bench_scale.py --devices 1,2,4,8 --json results/bench_scale.json

Two workloads, batch sizes 256, 1024, 4096, 16384, 65536 by default (powers of 4):

* ``plan``: the device batch of ``ghho-dwa plan --algo ghho`` on ``--map`` (default paper-40; the
  paper's 50 agents x 200 iterations): B seeds as one sharded batch (``common.run_batch``, the
  batch ``plan`` runs; the host-side per-run path checks of ``plan`` are not timed).
* ``navigate``: ``ghho_jax.nav.navigate.navigate`` (what ``ghho-dwa navigate --planner ghho-dwa``
  runs) on the named paper-50 scenario ``--scenario`` (default unknown-1) for B seeds, sharded
  over the devices (``devices``, for the GHHO plans and the episodes), ``--max-steps`` steps per
  episode (default 300). The first call computes the B global plans (``navigate`` memoises them
  per seed) and compiles; the timed calls run the episodes on them (``global_s`` and
  ``episodes_s`` of the last call are stored too).

Per (workload, devices, batch size): the compile time apart (``plan``: ahead-of-time
``lower().compile()``; ``navigate``: the first call's time beyond the best timed call), the first
run, then up to ``--repeat`` timed runs. Every timed run ends in
``jax.block_until_ready`` on its outputs before the clock stops, and nothing is left in flight
before the next clock starts (the outputs are copied to the host between runs, untimed). The run
time includes placing the inputs on the devices. runs/s = B / best run time. The device kind
(``jax.devices()[0].device_kind``) is printed and stored.

``--max-seconds`` (default 480) is the wall-time budget of the whole sweep, shared out between the
(workload, devices) sweeps (what one leaves unused goes to the next). A sweep stops growing the
batch when its share is spent or when the next point, predicted from the last one (its compile time
plus two runs at the run time scaled linearly with the batch), would not fit; a point that fails
(e.g. out of device memory) is recorded with its error and its sweep stops growing. Stopped sweeps
say why in the JSON (``sweeps[].stopped``). Heavy optional packages (rerun, mujoco) are never
imported.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import time
import traceback

ROOT = pathlib.Path(__file__).resolve().parents[1]

FULL_BATCHES = [256, 1024, 4096, 16384, 65536]


def _int_list(text: str) -> list[int]:
    try:
        vals = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated integers") from None
    if not vals or min(vals) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected integers >= 1")
    return vals


def _timed_runs(call, repeat: int, deadline: float) -> dict:
    """``call()`` -> (outputs, compile_s, run_s), as ``sharded_call``/``run_batch`` return it: the
    first call (compiles once, then runs), then up to ``repeat`` timed calls (at least one; no new
    one once ``deadline`` would be passed)."""
    t0 = time.perf_counter()
    first = call()
    first_wall = time.perf_counter() - t0
    compile_s, first_run = first[-2], first[-1]
    times, walls = [], []
    for i in range(repeat):
        per_call = (walls[-1] if walls else first_wall - compile_s)
        if i >= 1 and time.perf_counter() + per_call > deadline:
            break
        t1 = time.perf_counter()
        times.append(call()[-1])
        walls.append(time.perf_counter() - t1)
    return {"out": first, "compile_s": compile_s, "first_run_s": first_run, "first_call_s": first_wall,
            "times_s": times, "call_wall_s": min(walls)}


def bench_plan(args, devices: int, batch: int, deadline: float) -> dict:
    from ghho_jax.maps import builtin_scenario
    from ghho_jax.planners import common, hho

    sc = builtin_scenario(args.map)
    # the "ghho" planner's configuration (planners/ghho.py): HHO + the three improvements
    cfg = {"chaotic_init": True, "segmented": True, "mutation": True, "population": args.population,
           "iterations": args.iterations, "devices": devices}
    params = common.make_params(hho.HHOParams, cfg)
    start, goal = common.validate_start_goal(sc.grid_map, sc.start, sc.goal)
    seeds = list(range(batch))
    r = _timed_runs(lambda: common.run_batch("ghho", hho.run, params, sc.grid_map, start, goal, seeds),
                    args.repeat, deadline)
    out, _spec, prob_np = r.pop("out")[:3]
    r["feasible"] = int((out.best_fit < float(prob_np.penalty)).sum())
    return r


def bench_navigate(args, devices: int, batch: int, deadline: float) -> dict:
    from ghho_jax.nav.navigate import navigate
    from ghho_jax.scenarios import get_scenario

    sc = get_scenario(args.scenario)
    gconf = {"population": args.population, "iterations": args.iterations, "devices": devices}
    seeds = list(range(batch))

    def call():
        t0 = time.perf_counter()
        res = navigate(sc, "ghho-dwa", seeds, max_steps=args.max_steps, global_config=gconf,
                       traces=False, check_way=False, devices=devices)
        # no compile time of its own: _timed_runs then takes the whole first call as its run
        return res, 0.0, time.perf_counter() - t0

    r = _timed_runs(call, args.repeat, deadline)
    res = r.pop("out")[0]
    # the first call compiles and computes the global plans (navigate memoises them per seed);
    # the later calls time the episodes, and "compile_s" is what the first call took beyond them
    r["compile_s"] = max(r["first_call_s"] - min(r["times_s"]), 0.0)
    r.update(reached=sum(e["reached"] for e in res.episodes),
             collision=sum(e["collision"] for e in res.episodes),
             global_s=res.timings.get("global_s"), episodes_s=res.timings.get("episodes_s"))
    return r


def _predict(last: dict, batch: int) -> float:
    """Wall seconds the next point should take: compile (about batch-independent) + first run +
    one timed run, the run time scaled linearly with the batch (pessimistic below saturation)."""
    per_call = last["call_wall_s"] * batch / last["batch"]
    return last["compile_s"] + 2.0 * per_call


def _summary(points: list[dict]) -> str:
    lines = []
    for w in dict.fromkeys(p["workload"] for p in points):
        for d in dict.fromkeys(p["devices"] for p in points if p["workload"] == w):
            row = [p for p in points if p["workload"] == w and p["devices"] == d and "runs_per_s" in p]
            if row:
                lines.append(f"{w} x{d}: " + ", ".join(f"B={p['batch']}: {p['runs_per_s']:.1f}/s" for p in row))
    return "\n".join(lines)


def main(argv=None) -> int:
    t_start = time.perf_counter()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="CPU-friendly sizes (smoke run)")
    ap.add_argument("--devices", type=_int_list, default=None,
                    help="comma-separated device counts (default: 1, 2, 4, ... up to all devices, and all)")
    ap.add_argument("--plan-batches", type=_int_list, default=None,
                    help="GHHO batch sizes (seeds; default 256,1024,4096,16384,65536)")
    ap.add_argument("--nav-batches", type=_int_list, default=None,
                    help="DWA batch sizes (episodes; default 256,1024,4096,16384,65536)")
    ap.add_argument("--workloads", default="plan,navigate", help="plan, navigate or both")
    ap.add_argument("--map", default="paper-40", help="map of the plan workload (paper-20, paper-40, paper-50)")
    ap.add_argument("--scenario", default="unknown-1", help="named paper-50 scenario of the navigate workload")
    ap.add_argument("--population", type=int, default=None, help="GHHO population (default 50; quick 10)")
    ap.add_argument("--iterations", type=int, default=None, help="GHHO iterations (default 200; quick 10)")
    ap.add_argument("--max-steps", type=int, default=None, help="DWA steps per episode (default 300; quick 20)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per point (after the first run)")
    ap.add_argument("--max-seconds", type=float, default=480.0,
                    help="wall-time budget of the sweep (s); past it no larger batch is started (default 480)")
    ap.add_argument("--json", "--out", dest="json", default=None,
                    help="JSON results file (default results/bench_scale[_quick].json)")
    args = ap.parse_args(argv)
    if not args.max_seconds > 0:
        ap.error("--max-seconds must be > 0")
    for name in ("population", "iterations", "max_steps", "repeat"):
        v = getattr(args, name)
        if v is not None and v < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1")

    import jax

    n_visible = len(jax.devices())
    if args.devices is None:
        counts = [1 << k for k in range(n_visible.bit_length()) if (1 << k) <= n_visible] + [n_visible]
        args.devices = sorted(set(counts))
    if max(args.devices) > n_visible:
        ap.error(f"--devices {max(args.devices)}: only {n_visible} device(s) visible to JAX")
    q = args.quick
    args.population = args.population or (10 if q else 50)
    args.iterations = args.iterations or (10 if q else 200)
    args.max_steps = args.max_steps or (20 if q else 300)
    if q:
        args.repeat = min(args.repeat, 2)
    args.plan_batches = sorted(args.plan_batches or ([4, 16] if q else FULL_BATCHES))
    args.nav_batches = sorted(args.nav_batches or ([4, 16] if q else FULL_BATCHES))
    workloads = [w.strip() for w in args.workloads.split(",") if w.strip()]
    for w in workloads:
        if w not in ("plan", "navigate"):
            ap.error(f"--workloads: unknown {w!r}")
    out_path = pathlib.Path(args.json or ROOT / "results" / f"bench_scale{'_quick' if q else ''}.json")
    out_path.parent.mkdir(parents=True, exist_ok=True)

    from ghho_jax.versions import package_versions

    dev0 = jax.devices()[0]
    kind = dev0.device_kind
    report = {"device_kind": kind, "platform": dev0.platform, "visible_devices": n_visible,
              "process_count": jax.process_count(),
              "config": {k: v for k, v in vars(args).items() if k != "json"},
              "versions": package_versions(), "started": time.strftime("%Y-%m-%d %H:%M:%S"),
              "points": [], "sweeps": []}

    def save():
        report["elapsed_s"] = time.perf_counter() - t_start
        tmp = out_path.with_name(out_path.name + ".tmp")
        tmp.write_text(json.dumps(report, indent=2, default=str))
        tmp.replace(out_path)

    fns = {"plan": (bench_plan, args.plan_batches), "navigate": (bench_navigate, args.nav_batches)}
    print(f"device kind: {kind} ({dev0.platform}) x {n_visible} visible; budget {args.max_seconds:.0f} s")
    print(f"plan: GHHO {args.population}x{args.iterations} on {args.map}, batches {args.plan_batches}; "
          f"navigate: ghho-dwa episodes on {args.scenario}, max_steps {args.max_steps}, "
          f"batches {args.nav_batches}")
    print(f"{'workload':<9} {'devices':>7} {'batch':>7} {'compile_s':>10} {'first_s':>9} {'best_s':>9} "
          f"{'median_s':>9} {'runs/s':>11}", flush=True)
    sweeps = [(w, d) for w in workloads for d in args.devices]
    for k, (w, d) in enumerate(sweeps):
        fn, batches = fns[w]
        now = time.perf_counter()
        deadline = now + max(args.max_seconds - (now - t_start), 0.0) / (len(sweeps) - k)
        sweep = {"workload": w, "devices": d, "batches_done": [], "stopped": "done"}
        last = None
        for i, b in enumerate(batches):
            now = time.perf_counter()
            if now >= deadline and (i > 0 or now - t_start >= args.max_seconds):
                sweep.update(stopped="budget", skipped=batches[i:])
                break
            if last is not None and now + _predict(last, b) > deadline:
                sweep.update(stopped="budget (next point predicted to overrun)", skipped=batches[i:],
                             predicted_s=round(_predict(last, b), 2))
                break
            point = {"workload": w, "devices": d, "batch": b}
            try:
                r = fn(args, d, b, deadline)
                best = min(r["times_s"])
                point.update(r, best_s=best, median_s=statistics.median(r["times_s"]),
                             runs_per_s=b / best if best > 0 else None)
                print(f"{w:<9} {d:>7} {b:>7} {r['compile_s']:>10.2f} {r['first_run_s']:>9.4f} {best:>9.4f} "
                      f"{point['median_s']:>9.4f} {point['runs_per_s']:>11.1f}", flush=True)
                last = point
                sweep["batches_done"].append(b)
            except Exception as exc:  # noqa: BLE001 - recorded; larger batches would fail too
                point["error"] = f"{type(exc).__name__}: {exc}"
                point["traceback"] = traceback.format_exc(limit=5)
                print(f"{w:<9} {d:>7} {b:>7}  failed: {point['error'][:100]}", flush=True)
                report["points"].append(point)
                sweep.update(stopped=f"error at batch {b}", skipped=batches[i + 1:])
                break
            report["points"].append(point)
            save()
        if sweep["stopped"] != "done":
            print(f"{w:<9} {d:>7}  stopped growing: {sweep['stopped']}"
                  + (f"; skipped {sweep['skipped']}" if sweep.get("skipped") else ""), flush=True)
        report["sweeps"].append(sweep)
        save()
    report["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    save()
    print("runs/s against batch size (device kind " + kind + "):\n" + _summary(report["points"]))
    print(f"wrote {out_path} ({time.perf_counter() - t_start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
