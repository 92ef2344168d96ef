"""Shared driver of the population planners (HHO, GHHO, SSA): parameters, batching seeds into one
jitted computation, and turning the result into :class:`~ghho_jax.planning.PlanResult`.

* Every algorithm module provides ``run(params, spec, problem, key) -> RunOutput`` (pure, one run);
  :func:`solve` vmaps it over ``jax.random.key(seed)`` for the seeds of one call, so a run depends
  only on its own seed (not on the batch size or its position in the batch).
* The batch goes through the mesh/``shard_map`` machinery of :mod:`ghho_jax.batch`
  (:func:`sharded_call`): the seeds are padded to a multiple of the device count and sharded over
  a 1-D mesh, the problem arrays are replicated, each device vmaps its shard. Config key
  ``devices`` (default: all devices JAX sees) picks how many. A run depends only on its seed and
  on the vmap width XLA compiled it at (the last float bits can change with the width on CPU);
  config key ``device_batch=W`` fixes that width, and then results are bit-identical whatever
  the device count, the batch size or the position in the batch (:func:`sharded_call`). On the
  CPU the default is :data:`CPU_DEVICE_BATCH` (4), so there results never depend on the batch;
  ``device_batch=0`` vectorises each device's whole shard at once (the width then follows the
  batch size; the default on GPUs).
* The sharded batch function is compiled ahead of time (``lower().compile()``) once per
  (algorithm, static parameters, encoding spec, array shapes, padded batch size, devices) and
  cached; the compile time is reported apart from the run time (``extra["compile_s"]``, 0 when
  cached).
* ``time_s`` of each result is the batch's wall time (after ``block_until_ready``, without
  compilation) divided by the number of seeds: the amortised per-run time.
* Success needs the best individual to have no colliding segment and its float64 path to pass
  :func:`ghho_jax.geometry.polyline_free`; otherwise ``success`` is False, the path is empty and
  ``reason`` says why. The optional ``shortcut`` post-pass (greedy line of sight) is reported in
  ``extra["shortcut"]`` next to the raw result, never instead of it.
"""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable, NamedTuple

import numpy as np

from ghho_jax.errors import InputError, check_number
from ghho_jax.geometry import GridIndex, polyline_free
from ghho_jax.metrics import count_turns, path_length
from ghho_jax.planners import encoding as enc
from ghho_jax.result import PlanResult

HOST_FIELDS = ("shortcut", "encoding", "waypoints", "box", "column_relative", "clearance",
               "refine", "refine_top", "refine_astar", "refine_band")
#: What happens to an individual that is still infeasible after the (optional) mutation:
#: "discard" -- a move to it is thrown away (the individual keeps its position), an initial one is
#: re-drawn (:func:`ghho_jax.planners.encoding.random_walk_rows`, column encoding); "penalty" -- it
#: is kept and the fitness penalty ranks it.
INFEASIBLE = ("discard", "penalty")


#: Default ``device_batch`` on the CPU. Measured (96 random paper-50 problems, GHHO
#: 20 x 40, 2-core CPU, warm): whole shard 23.5-25.7 s, width 1 27.1 s, 4 24.8 s, 8 28.5 s,
#: 16 33.9 s, 32 41.8 s (wider groups pad each encoding-shape group further). At a fixed width a
#: run's bits no longer depend on how many problems share its batch (at the whole-shard width 2
#: of 6 plans of a 6-scenario batch differed from the same scenarios' plans in a 12-batch).
CPU_DEVICE_BATCH = 4

#: Default ``device_batch`` of the DWA episode batches on the CPU (:func:`episode_device_batch`).
#: Without a fixed width an episode's last bits, and so sometimes its end, depended on the batch:
#: a 3,330-step paper-50 episode ended 4 steps apart alone and in a batch, and between episode
#: runner widths of 128 and 1024 (docs/scaling.md). At 4, 8 and 16 it ended the same
#: in every batch tried, and all 1000 episodes of that suite gave the same steps at the three
#: widths. Measured (2-core CPU): the 1000-episode suite 78.6 / 61.9 / 60.2 s at 4 / 8 / 16
#: (58.2 s unfixed), that one episode alone 1.08 / 2.07 / 5.97 s (1.53 s unfixed): 8 is cheap at
#: both ends.
EPISODE_CPU_DEVICE_BATCH = 8


def episode_device_batch(device_batch: int | None = None) -> int | None:
    """The ``device_batch`` of a DWA episode batch: not given (None) -> :data:`EPISODE_CPU_DEVICE_BATCH`
    on the CPU, None (the whole shard) elsewhere; 0 -> the whole shard; W -> W."""
    import jax

    if device_batch is None:
        return EPISODE_CPU_DEVICE_BATCH if jax.default_backend() == "cpu" else None
    return int(check_number("device_batch", device_batch, integer=True, minimum=0)) or None


def default_device_batch() -> int | None:
    """``device_batch`` when none is given: :data:`CPU_DEVICE_BATCH` on the CPU, else None (the
    whole shard: a GPU needs the width; its results may then depend on the batch size)."""
    import jax

    return CPU_DEVICE_BATCH if jax.default_backend() == "cpu" else None


class RunOutput(NamedTuple):
    best_x: Any      # (D,)
    best_fit: Any    # ()
    curve: Any       # (T,) best fitness after each iteration (Fig. 3)
    final_x: Any     # (N, D) final population
    final_fit: Any   # (N,)


def make_params(cls: type, config: dict | None):
    """Frozen dataclass ``cls`` from its defaults and ``config`` overrides, validated.

    ``config["devices"]`` (not a field: it does not change the result) is validated against the
    devices JAX sees and carried on the instance as ``params._devices`` (None: all devices)."""
    config = dict(config or {})
    devices = config.pop("devices", None)
    device_batch = config.pop("device_batch", None)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(config) - set(fields))
    if unknown:
        known = sorted(fields) + ["device_batch", "devices"]
        raise InputError("config", unknown[0], f"unknown key; known: {known}")
    params = dataclasses.replace(cls(), **config)
    params.validate()
    return with_devices(params, devices, device_batch)


def with_devices(params, devices=None, device_batch=None):
    """Attach the (validated) sharding options to a frozen params instance, outside its fields
    (they do not change the algorithm, so not its eq/hash): ``devices`` (None: all JAX sees) and
    ``device_batch`` (see :func:`sharded_call`)."""
    if devices is not None:
        from ghho_jax.batch import select_devices

        devices = len(select_devices(devices))
    if device_batch is not None:
        device_batch = int(check_number("device_batch", device_batch, integer=True, minimum=0))
    object.__setattr__(params, "_devices", devices)
    object.__setattr__(params, "_device_batch", device_batch)
    return params


def params_devices(params) -> dict[str, int | None]:
    """``{"devices": ..., "device_batch": ...}`` of a params instance, as :func:`sharded_call`
    takes them: devices None = all; device_batch not set = :func:`default_device_batch`, 0 = None
    (the whole shard)."""
    db = getattr(params, "_device_batch", None)
    if db is None:
        db = default_device_batch()
    return {"devices": getattr(params, "_devices", None), "device_batch": db or None}


def check_bool(field: str, value: Any) -> None:
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(field, value, "must be true or false")


def check_choice(field: str, value: Any, choices: tuple) -> None:
    if not isinstance(value, str) or value not in choices:
        raise InputError(field, value, f"must be one of {list(choices)}")


def check_common(p) -> None:
    """Checks shared by the population planners' parameter classes."""
    from ghho_jax.reference.columns import check_clearance

    check_number("population", p.population, integer=True, minimum=2)
    check_number("iterations", p.iterations, integer=True, minimum=1)
    check_choice("encoding", p.encoding, enc.ENCODINGS)
    for name in ("shortcut", "column_relative", "refine"):
        check_bool(name, getattr(p, name))
    check_clearance(p.clearance)
    if p.clearance > 0 and p.encoding != "column":
        raise InputError("clearance", p.clearance,
                         f"needs encoding='column' (encoding={p.encoding!r} has no clearance test)")
    check_number("refine_top", p.refine_top, integer=True, minimum=1, maximum=p.population)
    if getattr(p, "refine_astar", False) and not p.refine:
        raise InputError("refine_astar", True, "needs refine=True")
    band = getattr(p, "refine_band", 0.0)
    check_number("refine_band", band, nonnegative=True)
    if band > 0 and not p.refine:
        raise InputError("refine_band", band, "needs refine=True")
    if p.waypoints is not None:
        check_number("waypoints", p.waypoints, integer=True, minimum=1)
    if p.box is not None:
        check_number("box", p.box, positive=True)


def check_seeds(seeds: Any) -> list[int]:
    if seeds is None or isinstance(seeds, (str, bytes)):
        raise InputError("seeds", seeds, "must be a list of integers")
    seeds = list(seeds)
    if len(seeds) < 1:
        raise InputError("runs", 0, "need at least one run (one seed)")
    out = []
    for s in seeds:
        s = check_number("seed", s, integer=True, minimum=0, maximum=2 ** 32 - 1)
        out.append(int(s))
    return out


_PROBLEMS: dict[Any, Any] = {}
_PROBLEM_BYTES = [0]
_INDEXES: dict[Any, Any] = {}
#: Bytes of built problems kept (beyond the tables they share with the other problems of their
#: map): a suite of 1000 random start/goal pairs is planned again for every planner and seed set.
PROBLEM_CACHE_BYTES = 256 << 20


def map_index(grid_map) -> GridIndex:
    """The map's :class:`GridIndex` (memoised; the host checks of every result use it)."""
    map_key = (hash(grid_map), grid_map.shape)
    if map_key not in _INDEXES:
        if len(_INDEXES) >= 16:
            _INDEXES.clear()
        _INDEXES[map_key] = GridIndex.build(grid_map.occupancy)
    return _INDEXES[map_key]


def problem_for(grid_map, start, goal, params):
    """``(spec, problem (float64 host arrays), the same in the planners' dtypes (host arrays),
    info)`` of one start/goal pair, memoised. Raises :class:`encoding.Unreachable`."""
    key = (hash(grid_map), grid_map.shape, tuple(start), tuple(goal), params.encoding,
           params.waypoints, params.box, params.column_relative, float(params.clearance))
    if key not in _PROBLEMS:
        if _PROBLEM_BYTES[0] >= PROBLEM_CACHE_BYTES:
            _PROBLEMS.clear()
            _PROBLEM_BYTES[0] = 0
        try:
            spec, prob_np, info = enc.build(grid_map, start, goal, encoding=params.encoding,
                                            waypoints=params.waypoints, box=params.box,
                                            column_relative=params.column_relative,
                                            clearance=params.clearance, index=map_index(grid_map))
        except enc.Unreachable as err:
            _PROBLEMS[key] = err
            return _PROBLEMS[key]
        prob_dev = enc.device_dtypes(prob_np)
        _PROBLEMS[key] = (spec, prob_np, prob_dev, info)
        _PROBLEM_BYTES[0] += sum(np.asarray(getattr(p, f)).nbytes for p in (prob_np, prob_dev)
                                 for f in enc.PER_PROBLEM)
    return _PROBLEMS[key]


_SHARDED: dict[Any, Any] = {}


def _spec_tree(tree, sharding):
    import jax

    return jax.tree.map(lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=sharding), tree)


def _place(tree, sharding):
    import jax

    def put(a):
        a = np.asarray(a)
        return jax.make_array_from_callback(a.shape, sharding, lambda idx, a=a: a[idx])

    return jax.tree.map(put, tree)


def sharded_call(key: Any, block_fn: Callable, batched: Any, shared: Any = (), *,
                 devices: int | None = None, device_batch: int | None = None) -> tuple[Any, float, float]:
    """``block_fn(batched_shard, shared)`` over the leading axis of ``batched``, sharded.

    The machinery of :func:`ghho_jax.batch.run_batch` (pad by repeating the last row, 1-D mesh
    ``("batch",)``, ``shard_map``, gather, strip), plus what that function lacks: ``shared``
    arguments replicated to every device instead of stacked per run (a problem or a world shared
    by the whole batch), and ahead-of-time compilation cached under ``(key, shapes, padded size,
    device_batch, device ids)`` so the compile time is measured apart. ``block_fn`` gets a slice
    of ``batched`` (its own batch axis) and must treat rows independently (e.g. ``jax.vmap``).

    ``device_batch``: None vectorises each device's whole shard at once (fastest; on one device
    exactly the plain ``jit(vmap)``). XLA may pick different kernels for different batch widths,
    so the last bits of a run can depend on the width (seen on CPU). Give ``device_batch=W`` and
    each device runs its shard as ``lax.map`` over groups of exactly W rows (the batch is padded
    to a multiple of W x devices): then every run is computed at width W whatever the device
    count or batch size, and results are bit-identical across device counts.

    Returns (NumPy outputs without padding, compile_s, run_s); run_s covers placing the inputs,
    the run and ``block_until_ready``, not the copy back."""
    import jax
    from jax.experimental import multihost_utils
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

    from ghho_jax.batch import leading_size, pad_rows, select_devices

    try:
        from jax import shard_map
    except ImportError:  # older JAX
        from jax.experimental.shard_map import shard_map

    size = leading_size(batched)
    devs = select_devices(devices)
    n_dev = len(devs)
    if device_batch is None:
        per = width = -(-size // n_dev)
    else:
        width = int(check_number("device_batch", device_batch, integer=True, minimum=1))
        per = -(-size // (width * n_dev)) * width
    groups = per // width
    padded = per * n_dev
    host = pad_rows(batched, padded)
    shared = jax.tree.map(np.asarray, shared)
    mesh = Mesh(np.array(devs), ("batch",))
    row_sh, rep_sh = NamedSharding(mesh, P("batch")), NamedSharding(mesh, P())
    shapes = tuple((tuple(np.shape(a)), str(np.asarray(a).dtype))
                   for a in jax.tree.leaves((host, shared)))
    ckey = (key, jax.tree.structure((host, shared)), shapes, width, tuple(d.id for d in devs))
    compile_s = 0.0
    if ckey not in _SHARDED:
        # check_vma off: replicated (unvarying) inputs meeting per-run values in scan carries
        # would otherwise need pcast annotations inside every kernel
        def local(rows, common_args):
            if groups == 1:
                return block_fn(rows, common_args)
            grouped = jax.tree.map(lambda a: a.reshape((groups, width) + a.shape[1:]), rows)
            out = jax.lax.map(lambda g: block_fn(g, common_args), grouped)
            return jax.tree.map(lambda a: a.reshape((per,) + a.shape[2:]), out)

        body = shard_map(local, mesh=mesh, in_specs=(P("batch"), P()), out_specs=P("batch"),
                         check_vma=False)
        t0 = time.perf_counter()
        exe = jax.jit(body).lower(_spec_tree(host, row_sh), _spec_tree(shared, rep_sh)).compile()
        compile_s = time.perf_counter() - t0
        if len(_SHARDED) > 64:
            _SHARDED.clear()
        _SHARDED[ckey] = exe
    exe = _SHARDED[ckey]
    t0 = time.perf_counter()
    out = exe(_place(host, row_sh), _place(shared, rep_sh))
    out = jax.block_until_ready(out)
    run_s = time.perf_counter() - t0
    if jax.process_count() > 1:
        out = multihost_utils.process_allgather(out, tiled=True)
    out = jax.tree.map(lambda a: np.asarray(a)[:size], jax.device_get(out))
    return out, compile_s, run_s


def run_batch(name: str, run_fn: Callable, params, grid_map, start, goal, seeds):
    """Run all seeds as one batched computation, sharded as ``params_devices(params)`` says
    (:func:`sharded_call`). Returns (RunOutput numpy, spec, prob_np, info, compile_s, run_s).
    Raises :class:`encoding.Unreachable` when the encoding has no feasible path."""
    import jax

    seeds = check_seeds(seeds)
    built = problem_for(grid_map, start, goal, params)
    if isinstance(built, enc.Unreachable):
        raise built
    spec, prob_np, prob_dev, info = built
    static = static_params(params)

    def block(seed_rows, prob):
        keys = jax.vmap(jax.random.key)(seed_rows)
        return jax.vmap(lambda k: run_fn(static, spec, prob, k))(keys)

    out, compile_s, run_s = sharded_call((name, static, spec), block, np.asarray(seeds, np.uint32),
                                         jax.tree.map(np.asarray, prob_dev), **params_devices(params))
    out = RunOutput(*(np.asarray(a) for a in out))
    return out, spec, prob_np, info, compile_s, run_s


def static_params(params):
    """``params`` with the host-only fields at their defaults (they shape the problem, not the
    compiled program), so runs that differ only there share one executable."""
    names = {f.name for f in dataclasses.fields(params)}
    return dataclasses.replace(params, **{f: getattr(type(params)(), f) for f in HOST_FIELDS
                                          if f in names})


def _trivial(name: str, params, grid_map, start, goal, seeds) -> list[PlanResult] | None:
    """Results decided on the host: start == goal, or a column problem without units (start and
    goal in adjacent slices: the straight segment or nothing). None otherwise."""
    if tuple(start) == tuple(goal):
        p = np.array([[start[0] + 0.5, start[1] + 0.5]])
        ok = path_ok_map(grid_map, p, params.clearance)
        return [_host_result(name, s, p, grid_map, None) if ok else _unreachable(
            name, s, f"start has clearance < {params.clearance:g}") for s in seeds]
    if params.encoding in ("column", "auto"):
        from ghho_jax.reference.columns import column_frame
        frame = column_frame(grid_map.shape, start, goal)
        if frame.units == 0:
            p = np.array([[start[0] + 0.5, start[1] + 0.5], [goal[0] + 0.5, goal[1] + 0.5]])
            ok = path_ok_map(grid_map, p, params.clearance)
            if ok or params.encoding == "column":
                from ghho_jax.reference.columns import no_column_path_reason
                why = no_column_path_reason(frame, params.clearance)
                return [_host_result(name, s, p, grid_map, None) if ok else
                        _failed(name, params, grid_map, start, goal, s, why) for s in seeds]
    return None


def path_ok_map(grid_map, path, clearance: float = 0.0) -> bool:
    """:func:`encoding.path_ok` on ``grid_map`` (the exact host check of a result)."""
    return enc.path_ok(grid_map.occupancy, map_index(grid_map), path, clearance)


def _host_result(name, seed, path, grid_map, reason) -> PlanResult:
    if path is None:
        return _unreachable(name, seed, reason)
    return PlanResult(algo=name, seed=seed, success=True, path=path,
                      length=path_length(path, grid_map.resolution), turns=count_turns(path),
                      time_s=0.0, extra={"encoding": "host", "dim": 0, "compile_s": 0.0})


def solve(name: str, run_fn: Callable, params, grid_map, start, goal, seeds) -> list[PlanResult]:
    """The ``plan`` API for a population planner (see :mod:`ghho_jax.planning`)."""
    seeds = check_seeds(seeds)
    trivial = _trivial(name, params, grid_map, start, goal, seeds)
    if trivial is not None:
        return trivial
    try:
        out, spec, prob_np, info, compile_s, run_s = run_batch(name, run_fn, params, grid_map,
                                                               start, goal, seeds)
    except enc.Unreachable as err:
        return [_failed(name, params, grid_map, start, goal, s, str(err)) for s in seeds]
    corners = enc.convex_corners(grid_map.occupancy) if params.refine else None
    n_devices = _n_devices(params)
    return [_result(name, params, grid_map, start, goal, spec, prob_np, info, out, i, seed,
                    compile_s, run_s / len(seeds), len(seeds), n_devices, corners)
            for i, seed in enumerate(seeds)]


def _failed(name, params, grid_map, start, goal, seed, reason) -> PlanResult:
    """A run without a path of its own: failure, or with ``refine_astar`` the refined A* route
    (``extra["fallback"]``)."""
    if getattr(params, "refine_astar", False):
        p = astar_route(grid_map, start, goal, params.clearance)
        if p is not None:
            extra = {}
            band = float(getattr(params, "refine_band", 0.0))
            if band > 0 and params.clearance <= 0:
                p = _band_search(grid_map, start, goal, [p], band, p, extra)
            res = _host_result(name, seed, p, grid_map, None)
            res.extra.update(fallback="astar+refine", ghho_reason=reason, **extra)
            return res
    return _unreachable(name, seed, reason)


def _band_search(grid_map, start, goal, paths, band, path, extra):
    """Option ``refine_band`` (beyond the paper): the exact any-angle shortest path through the
    convex corners within ``band`` cells of ``paths``
    (:func:`ghho_jax.reference.anyangle.anyangle_near`), kept if shorter and exact-checked."""
    from ghho_jax.reference.anyangle import anyangle_near

    near, _ = anyangle_near(grid_map.occupancy, tuple(start), tuple(goal), paths, band)
    if near is not None and path_length(near) < path_length(path) - 1e-12 \
            and path_ok_map(grid_map, near):
        extra["from"] = "band"
        return near
    return path


def astar_route(grid_map, start, goal, clearance: float = 0.0, corners=None):
    """Option ``refine_astar`` (beyond the paper): the 8-connected A* route (with the clearance)
    refined like a planner's path (:func:`ghho_jax.planners.encoding.refine`; with clearance > 0
    the exact-clearance shortcut), or None when A* finds no route."""
    from ghho_jax.reference import astar

    path, _ = astar(grid_map.occupancy, tuple(start), tuple(goal), clearance)
    if path is None:
        return None
    index = map_index(grid_map)
    if clearance > 0:
        r = enc.shortcut(index, path, grid_map.occupancy, clearance)
    else:
        corners = enc.convex_corners(grid_map.occupancy) if corners is None else corners
        r = enc.refine(index, corners, path)
    return r if path_ok_map(grid_map, r, clearance) else path


def _unreachable(name: str, seed: int, err: Any) -> PlanResult:
    reason = str(err)
    return PlanResult(algo=name, seed=seed, success=False, path=np.zeros((0, 2)),
                      length=math.inf, turns=0, time_s=0.0, reason=reason)


def _n_devices(params) -> int:
    from ghho_jax.batch import select_devices

    return len(select_devices(params_devices(params)["devices"]))


def _result(name, params, grid_map, start, goal, spec, prob_np, info, out: RunOutput, i: int,
            seed: int, compile_s: float, time_s: float, batch_size: int, n_devices: int,
            corners) -> PlanResult:
    """Run ``i`` of a batch output as a checked :class:`PlanResult`."""
    res = grid_map.resolution
    clearance = float(params.clearance)
    x = out.best_x[i].astype(np.float64)
    finite = bool(np.all(np.isfinite(x)))    # a numerical fault is reported, never decoded
    if finite:
        _, nbad = enc.fitness(spec, prob_np, x, np)
        path = enc.host_path(spec, prob_np, x, info.get("frame"))
    else:
        nbad, path = -1, np.zeros((0, 2))
    extra: dict[str, Any] = {
        "curve": out.curve[i].astype(float).tolist(),
        "fitness": float(out.best_fit[i]),
        "n_bad": int(nbad),
        "encoding": spec.kind,
        "dim": spec.dim,
        "compile_s": compile_s,
        "batch_s": time_s * batch_size,
        "batch_size": batch_size,
        "devices": n_devices,
        "device_batch": params_devices(params)["device_batch"],
        "penalty": float(prob_np.penalty),
        "clearance": clearance,
        **{k: v for k, v in info.items() if k not in ("encoding", "frame")},
    }
    reason = None
    ok = finite and int(nbad) == 0 and path_ok_map(grid_map, path, clearance)
    if not ok:
        reason = ("non-finite best position" if not finite
                  else "no feasible path found" if int(nbad) > 0
                  else "best path failed the float64 exact check")
    if not ok and getattr(params, "refine_astar", False):
        fb = _failed(name, params, grid_map, start, goal, seed, reason)
        fb.extra.update({k: v for k, v in extra.items() if k not in fb.extra})
        fb.time_s = time_s
        return fb
    if ok and params.refine:
        t0 = time.perf_counter()
        extra["raw"] = {"path": path.tolist(), "length": path_length(path, res),
                        "turns": count_turns(path)}
        path = refine_result(spec, prob_np, info, grid_map, corners, path, out, i,
                             params.refine_top, clearance)
        seeds_for_band = [np.asarray(extra["raw"]["path"]), path]
        if getattr(params, "refine_astar", False):
            a = astar_route(grid_map, start, goal, clearance, corners)
            extra["astar_refined_length"] = None if a is None else path_length(a, res)
            if a is not None:
                seeds_for_band.append(a)
                if path_length(a) < path_length(path) - 1e-12:
                    path = a
                    extra["from"] = "astar+refine"
        band = float(getattr(params, "refine_band", 0.0))
        if band > 0 and clearance <= 0:
            path = _band_search(grid_map, start, goal, seeds_for_band, band, path, extra)
        extra["refine_s"] = time.perf_counter() - t0
        time_s += extra["refine_s"]
    if ok and params.shortcut:
        sc = enc.shortcut(map_index(grid_map), path, grid_map.occupancy, clearance)
        sc_ok = path_ok_map(grid_map, sc, clearance)
        extra["shortcut"] = {"success": sc_ok, "path": sc.tolist(),
                             "length": path_length(sc, res), "turns": count_turns(sc)}
    return PlanResult(
        algo=name, seed=seed, success=ok,
        path=path if ok else np.zeros((0, 2)),
        length=path_length(path, res) if ok else math.inf,
        turns=count_turns(path) if ok else 0,
        time_s=time_s, reason=reason, extra=extra)


def _group_problems(name: str, params, grid_maps, starts, goals, seeds, key_fields):
    """The shared prologue of :func:`solve_many` and :func:`solve_each`: the results decided on
    the host (trivial or unreachable problems), the built problems, and the problem indices
    grouped by (spec, shapes of ``key_fields``, frame transpose)."""
    import jax

    results: list[PlanResult | None] = [None] * len(seeds)
    groups: dict[Any, list[int]] = {}
    built: dict[int, Any] = {}
    for i, (gm, s, g) in enumerate(zip(grid_maps, starts, goals)):
        s, g = validate_start_goal(gm, s, g)
        trivial = _trivial(name, params, gm, s, g, [seeds[i]])
        if trivial is not None:
            results[i] = trivial[0]
            continue
        got = problem_for(gm, s, g, params)
        if isinstance(got, enc.Unreachable):
            results[i] = _failed(name, params, gm, s, g, seeds[i], str(got))
            continue
        built[i] = got
        spec, prob_np, _, info = got
        shapes = tuple(np.shape(a) for f in key_fields for a in jax.tree.leaves(getattr(prob_np, f)))
        groups.setdefault((spec, shapes, bool(info.get("transpose"))), []).append(i)
    return results, built, groups


def solve_many(name: str, run_fn: Callable, params, grid_map, starts, goals, seeds) -> list[PlanResult]:
    """Many planning problems on ONE map (run ``i``: ``starts[i] -> goals[i]`` with ``seeds[i]``)
    as few batched computations: the problems are grouped by their static encoding
    (:class:`~ghho_jax.planners.encoding.Spec`: the column units are padded to a few sizes per
    map) and their shared tables, and each group is one sharded call that vmaps over (seed,
    problem arrays) with the map's tables shared. A run depends only on its seed, its problem and
    the vmap width (as in :func:`solve`), so it equals :func:`solve`'s run of the same problem
    and seed up to the last float bits. Returns one :class:`PlanResult` per run, in order
    (no feasible path in the encoding: ``success=False`` with the reason)."""
    import jax

    seeds = check_seeds(seeds)
    starts, goals = list(starts), list(goals)
    if not (len(starts) == len(goals) == len(seeds)):
        raise InputError("starts", len(starts), f"need one start and one goal per seed ({len(seeds)})")
    static = static_params(params)
    results, built, groups = _group_problems(name, params, [grid_map] * len(seeds), starts, goals,
                                             seeds, enc.PER_PROBLEM)
    corners = enc.convex_corners(grid_map.occupancy) if params.refine else None
    n_devices = _n_devices(params)
    for (spec, _, _), idx in groups.items():
        probs_dev = [built[i][2] for i in idx]
        per = {f: np.stack([np.asarray(getattr(p, f)) for p in probs_dev]) for f in enc.PER_PROBLEM}
        first = probs_dev[0]
        shared = tuple(jax.tree.map(np.asarray, getattr(first, f)) for f in enc.SHARED)

        def block(rows, common_args, spec=spec):
            seed_rows, fields = rows
            keys = jax.vmap(jax.random.key)(seed_rows)

            def one(k, f):
                prob = enc.Problem(**dict(zip(enc.SHARED, common_args)), **f)
                return run_fn(static, spec, prob, k)

            return jax.vmap(one)(keys, fields)

        batched = (np.asarray([seeds[i] for i in idx], np.uint32), per)
        out, compile_s, run_s = sharded_call((name, static, spec, "many"), block, batched, shared,
                                             **params_devices(params))
        out = RunOutput(*(np.asarray(a) for a in out))
        for j, i in enumerate(idx):
            spec_i, prob_np, _, info = built[i]
            s, g = validate_start_goal(grid_map, starts[i], goals[i])
            results[i] = _result(name, params, grid_map, s, g, spec_i, prob_np, info, out, j,
                                 seeds[i], compile_s, run_s / len(idx), len(idx), n_devices,
                                 corners)
    return results


def solve_each(name: str, run_fn: Callable, params, grid_maps, starts, goals, seeds) -> list[PlanResult]:
    """Many planning problems, each on its OWN map (run ``i``: ``starts[i] -> goals[i]`` on
    ``grid_maps[i]`` with ``seeds[i]``; the maps share one shape, e.g. a known map plus different
    sensed obstacles): grouped by static encoding like :func:`solve_many`, every table stacked per
    problem. A group runs as calls of one fixed size (``device_batch`` x devices, the last one
    padded), so a stream of small batches (replanning requests) compiles one program per
    encoding. A run depends only on its seed, its problem and the batch width."""
    import jax

    seeds = check_seeds(seeds)
    grid_maps, starts, goals = list(grid_maps), list(starts), list(goals)
    if not (len(grid_maps) == len(starts) == len(goals) == len(seeds)):
        raise InputError("grid_maps", len(grid_maps),
                         f"need one map, start and goal per seed ({len(seeds)})")
    static = static_params(params)
    results, built, groups = _group_problems(name, params, grid_maps, starts, goals, seeds,
                                             enc.Problem._fields)
    n_devices = _n_devices(params)
    for (spec, _, _), idx in groups.items():
        fields = jax.tree.map(lambda *a: np.stack([np.asarray(x) for x in a]),
                              *[built[i][2] for i in idx])
        rows = (np.asarray([seeds[i] for i in idx], np.uint32), fields)
        dev = params_devices(params)
        chunk = (dev["device_batch"] or 1 << max(len(idx) - 1, 0).bit_length()) * n_devices

        def block(r, _, spec=spec):
            seed_rows, probs = r
            keys = jax.vmap(jax.random.key)(seed_rows)
            return jax.vmap(lambda k, p: run_fn(static, spec, p, k))(keys, probs)

        parts, compile_s, run_s = [], 0.0, 0.0
        for a in range(0, len(idx), chunk):      # fixed-size calls: one program per encoding
            part = jax.tree.map(lambda x: x[a:a + chunk], rows)
            n = len(part[0])
            part = jax.tree.map(lambda x: np.concatenate([x, np.repeat(x[-1:], chunk - n, 0)]), part)
            o, c_s, r_s = sharded_call((name, static, spec, "each"), block, part, (), **dev)
            parts.append(jax.tree.map(lambda x: np.asarray(x)[:n], o))
            compile_s, run_s = compile_s + c_s, run_s + r_s
        out = RunOutput(*(np.concatenate([p[k] for p in parts]) for k in range(len(parts[0]))))
        for j, i in enumerate(idx):
            spec_i, prob_np, _, info = built[i]
            gm = grid_maps[i]
            s, g = validate_start_goal(gm, starts[i], goals[i])
            corners = enc.convex_corners(gm.occupancy) if params.refine else None
            results[i] = _result(name, params, gm, s, g, spec_i, prob_np, info, out, j,
                                 seeds[i], compile_s, run_s / len(idx), len(idx), n_devices,
                                 corners)
    return results


def refine_result(spec, prob_np, info, grid_map, corners, path, out: RunOutput, i: int, top: int,
                  clearance: float = 0.0) -> np.ndarray:
    """Option ``refine`` (beyond the paper): :func:`ghho_jax.planners.encoding.refine` of the
    best path and of the ``top - 1`` next best distinct feasible final individuals of run ``i``;
    the shortest refined path (each checked with the exact host test; the raw best path is the
    fall-back, so the result is never longer than it). With ``clearance > 0`` the corner moves
    (which touch obstacles) are not made: the refinement is the exact-clearance line-of-sight
    shortcut."""
    index = map_index(grid_map)
    cands = [path]
    if top > 1:
        order = np.argsort(out.final_fit[i], kind="stable")
        seen = {path.tobytes()}
        for j in order:
            if len(cands) >= top or out.final_fit[i][j] >= float(prob_np.penalty):
                break
            p = enc.host_path(spec, prob_np, out.final_x[i][j].astype(np.float64), info.get("frame"))
            if p.tobytes() not in seen and path_ok_map(grid_map, p, clearance):
                seen.add(p.tobytes())
                cands.append(p)
    best, best_len = path, path_length(path)
    for p in cands:
        if clearance > 0:
            r = enc.shortcut(index, p, grid_map.occupancy, clearance)
        else:
            r = enc.refine(index, corners, p)
        if path_length(r) < best_len - 1e-12 and path_ok_map(grid_map, r, clearance):
            best, best_len = r, path_length(r)
    return best


def validate_start_goal(grid_map, start, goal):
    start = grid_map.check_cell("start", start)
    goal = grid_map.check_cell("goal", goal)
    return start, goal


def evaluate(params, spec, prob, x, s, initial: bool = False):
    """Candidate positions ``x`` (..., D) -> (positions, fitness, feasible), shared by the
    population planners: the hard-constraint mutation when ``params.mutation`` is on (GHHO,
    :func:`ghho_jax.planners.encoding.mutate_rows`; waypoints: ``repair_many``), else the plain
    fitness. With ``params.infeasible == "discard"`` and ``initial``, individuals still
    infeasible are re-drawn by :func:`ghho_jax.planners.encoding.random_walk_rows` (column
    encoding; the "discarded and re-drawn" initial population of the baselines, and GHHO's
    fall-back when the mutation did not make an initial hawk feasible)."""
    import jax.numpy as jnp

    from ghho_jax.planners import rng

    lead, d = x.shape[:-1], x.shape[-1]
    flat = x.reshape(-1, d)
    m = flat.shape[0]
    mutation = bool(getattr(params, "mutation", False))
    k_mut, k_walk = rng.fold(s, 0), rng.fold(s, 1)
    if spec.kind == "column":
        rows = enc.gene_rows(spec, prob, flat)
        if mutation:
            y = flat + prob.base[:, 1] if spec.relative else flat
            new, ok = enc.mutate_rows(prob, rows, k_mut, pool=params.mutation_pool,
                                      pick=params.mutation_pick,
                                      rounds=params.mutation_init_rounds if initial
                                      else params.mutation_rounds,
                                      target=y)
            flat = jnp.where(new != rows, enc.rows_genes(spec, prob, new), flat)
            rows = new
        else:
            ok = enc.rows_ok(prob, rows)
        if initial and getattr(params, "infeasible", "penalty") == "discard":
            walk, found = enc.random_walk_rows(prob, k_walk, m, params.walk_tries)
            use = ~ok.all(-1) & found
            rows = jnp.where(use[:, None], walk, rows)
            flat = jnp.where(use[:, None], enc.rows_genes(spec, prob, walk), flat)
            ok = jnp.where(use[:, None], enc.rows_ok(prob, walk), ok)
        fit = enc.rows_length(prob, rows) + prob.penalty * (~ok).sum(-1)
    else:
        if mutation:
            slots = getattr(params, "mutation_slots", None)
            if slots is None:
                slots = 8 * math.ceil(m * spec.units / 160)
            flat, ok = enc.repair_many(spec, prob, flat, k_mut, params.mutation_tries, slots)
        else:
            ok = enc.segments_ok(spec, prob, enc.decode(spec, prob, flat))
        fit = enc.fitness_with_flags(spec, prob, flat, ok)
    return flat.reshape(x.shape), fit.reshape(lead), ok.all(-1).reshape(lead)
