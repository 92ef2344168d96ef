"""Ant Colony Optimization (ACO) baseline on the occupancy grid, in JAX (paper Sec. 4.2, Table 3).

Formulation
-----------
The Ant System of Dorigo, Maniezzo & Colorni, "Ant System: optimization by a colony of cooperating
agents", IEEE Trans. Systems, Man, and Cybernetics B 26(1):29-41, 1996, applied to grid path
planning the way the paper's MATLAB baseline [29] does:

* Every ant starts on the start cell and walks on the 8-connected grid. At each step it picks one
  of the *allowed* neighbours ``j`` of its cell ``i`` with probability
  ``p_ij ∝ tau_ij^alpha * eta_j^beta``. Allowed: inside the map, free, not yet visited by this ant
  (tabu list = a visited mask), and for a diagonal move both orthogonal cells free (no corner
  cutting, the MovingAI rule; such a centre-to-centre polyline always passes
  :func:`ghho_jax.geometry.polyline_free`).
* An ant succeeds when it steps on the goal cell. It fails for this iteration when it has no
  allowed neighbour (dead end) or has made ``max_steps`` moves (default ``H * W``, which no simple
  path can exceed, so by default only dead ends fail). A failed ant's tour is discarded and the
  ant walks again, up to ``redraw`` times per iteration (default 3; "paths that fail to avoid
  obstacles are discarded", Sec. 2.2.3, the way the paper ran its baselines); one still failed
  after that lays no pheromone.
* After all ants have walked: ``tau <- (1 - rho) * tau + sum_k Q / L_k`` over the edges of every
  successful ant ``k`` (``L_k`` its length in cells), i.e. the Ant-System "ant-cycle" update.
* The best path over all iterations is returned.

Choices where the paper is silent (documented here, not tuned)
---------------------------------------------------------------
* **Heuristic** ``eta_j = 1 / (d(j, goal) + 1e-3)`` with ``d`` the Euclidean distance in cells
  between cell centres. The goal cell itself therefore has a huge heuristic: an ant next to the
  goal steps on it. Probabilities are computed in log space
  (``alpha * log tau + beta * log eta`` fed to a categorical draw), so ``beta = 6`` never overflows.
* **Pheromone lives on directed edges** ``(cell, direction)``: an array ``(H * W, 8)``, initialised
  to ``tau0 = 1``. It is floored at ``1e-30`` after each update only so that ``log tau`` stays
  finite when ``rho = 1`` (at Table 3 settings ``0.9^200 ~ 7e-10`` never reaches the floor).
* ``Q = 1`` (Table 3 does not give it).
* Costs are step lengths: 1 for orthogonal and sqrt(2) for diagonal moves.
* Randomness: run ``r`` uses ``jax.random.key(seed_r)``; iteration ``t`` uses
  ``fold_in(key, t)``, ant ``a`` its ``a``-th split and step ``s`` ``fold_in(ant_key, s)``. A run
  therefore gives the same path whatever the batch it is in.
* ``time_s`` of each :class:`~ghho_jax.planning.PlanResult` is the wall time of the one batched
  (vmapped over seeds, sharded over devices by :func:`ghho_jax.planners.common.sharded_call`;
  config keys ``devices``, ``device_batch``) computation divided by the number of seeds;
  compilation is done ahead of time, timed separately and reported as ``extra["compile_s"]``
  (0 when the executable was cached).
* ``extra["convergence"]`` is the best length found so far after each iteration, in metres, and
  ``None`` for iterations before any ant reached the goal.

Static shapes: an ant's walk is a ``lax.while_loop`` over a fixed ``(max_steps + 1,)`` cell buffer
with a count, vmapped over ants; iterations are a ``lax.scan``; seeds are vmapped on top. One
executable is compiled per (map shape, ants, iterations, max_steps, padded number of seeds,
variant, devices) and cached; the map, start, goal and the real-valued parameters are runtime arguments.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, Callable

import jax
import numpy as np

from ghho_jax.errors import InputError, check_number
from ghho_jax.geometry import GridIndex, polyline_free
from ghho_jax.metrics import count_turns, path_length
from ghho_jax.planners.common import params_devices, sharded_call
from ghho_jax.result import PlanResult

HEURISTIC_EPS = 1e-3
TAU_FLOOR = 1e-30
TAU0 = 1.0

# The 8 moves (dx, dy), counter-clockwise from +x, and their costs in cells.
MOVES = np.array([(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)],
                 dtype=np.int32)
MOVE_COST = np.hypot(MOVES[:, 0], MOVES[:, 1]).astype(np.float32)
# direction index of a (dx, dy) delta, looked up at (dy + 1) * 3 + (dx + 1); -1 for no move
_DIR_OF_DELTA = np.full(9, -1, dtype=np.int32)
for _d, (_dx, _dy) in enumerate(MOVES):
    _DIR_OF_DELTA[(_dy + 1) * 3 + (_dx + 1)] = _d


# --------------------------------------------------------------------------- parameters
@dataclasses.dataclass(frozen=True)
class ACOParams:
    """ACO settings; defaults are the paper's Table 3 (Q, tau0 and the heuristic are ours)."""

    ants: int = 50
    iterations: int = 200
    alpha: float = 2.0      # pheromone factor
    beta: float = 6.0       # heuristic factor
    rho: float = 0.1        # evaporation
    q: float = 1.0          # deposit constant Q
    max_steps: int | None = None   # moves per ant before it fails; None = H * W
    redraw: int = 3                # new walks of a failed ant per iteration

    def __post_init__(self) -> None:
        validate_common_params(self)

    @classmethod
    def from_config(cls, config: dict[str, Any] | None) -> "ACOParams":
        return params_from_config(cls, config)


def validate_common_params(p: Any) -> None:
    """Check and normalise, in place, the options that ACO and ACO-GA parameters share."""
    set_ = lambda k, v: object.__setattr__(p, k, v)  # noqa: E731
    set_("ants", int(check_number("ants", p.ants, integer=True, minimum=1)))
    set_("iterations", int(check_number("iterations", p.iterations, integer=True, minimum=1)))
    set_("alpha", float(check_number("alpha", p.alpha, nonnegative=True)))
    set_("beta", float(check_number("beta", p.beta, nonnegative=True)))
    set_("rho", float(check_number("rho", p.rho, nonnegative=True, maximum=1.0)))
    set_("q", float(check_number("q", p.q, positive=True)))
    if p.max_steps is not None:
        set_("max_steps", int(check_number("max_steps", p.max_steps, integer=True, minimum=1)))
    set_("redraw", int(check_number("redraw", p.redraw, integer=True, minimum=0)))


def params_from_config(cls: type, config: dict[str, Any] | None) -> Any:
    """``cls`` from ``config``; the sharding keys ``devices`` and ``device_batch`` (see
    :func:`ghho_jax.planners.common.sharded_call`) ride on the instance, outside its fields."""
    from ghho_jax.planners.common import with_devices

    config = dict(config or {})
    sharding = {k: config.pop(k, None) for k in ("devices", "device_batch")}
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(config) - names)
    if unknown:
        raise InputError("config", unknown, f"unknown option(s); choose from "
                         f"{sorted(names) + ['device_batch', 'devices']}")
    return with_devices(cls(**config), **sharding)


# --------------------------------------------------------------------------- grid helpers (jnp)
def move_table(free: Any, height: int, width: int) -> Any:
    """``(H * W, 8)`` int32: the flat index of the cell reached by each move, or -1 where the move
    is not allowed (off the map, blocked source or target, or a diagonal that cuts a corner)."""
    import jax.numpy as jnp

    f = jnp.pad(jnp.asarray(free, bool).reshape(height, width), 1, constant_values=False)
    ys, xs = jnp.meshgrid(jnp.arange(height), jnp.arange(width), indexing="ij")
    cols = []
    for dx, dy in MOVES:
        dx, dy = int(dx), int(dy)
        ok = f[1:-1, 1:-1] & f[1 + dy:1 + dy + height, 1 + dx:1 + dx + width]
        if dx and dy:
            ok = ok & f[1:-1, 1 + dx:1 + dx + width] & f[1 + dy:1 + dy + height, 1:-1]
        cols.append(jnp.where(ok, (ys + dy) * width + xs + dx, -1).reshape(-1))
    return jnp.stack(cols, axis=1).astype(jnp.int32)


def direction_of(a: Any, b: Any, width: int) -> Any:
    """Direction index of the move from flat cell ``a`` to flat cell ``b`` (-1 if not adjacent)."""
    import jax.numpy as jnp

    dx = b % width - a % width
    dy = b // width - a // width
    adj = (jnp.abs(dx) <= 1) & (jnp.abs(dy) <= 1)
    code = jnp.clip((dy + 1) * 3 + (dx + 1), 0, 8)
    return jnp.where(adj, jnp.asarray(_DIR_OF_DELTA)[code], -1)


def cells_length(cells: Any, n: Any, width: int) -> Any:
    """Length in cells of the first ``n`` cells of a flat-index path (float32)."""
    import jax.numpy as jnp

    a, b = cells[:-1], cells[1:]
    dx = jnp.abs(b % width - a % width)
    dy = jnp.abs(b // width - a // width)
    step = jnp.where((dx == 1) & (dy == 1), jnp.float32(math.sqrt(2.0)), (dx + dy).astype(jnp.float32))
    valid = jnp.arange(cells.shape[0] - 1) < n - 1
    return jnp.sum(jnp.where(valid, step, 0.0))


def path_feasible(cells: Any, n: Any, nbt: Any, start: Any, goal: Any) -> Any:
    """True if the first ``n`` cells go from ``start`` to ``goal`` by allowed moves only
    (8-connected, free, no corner cut), per the move table ``nbt``."""
    import jax.numpy as jnp

    m = cells.shape[0]
    a = jnp.clip(cells[:-1], 0, nbt.shape[0] - 1)
    b = cells[1:]
    edge_ok = jnp.any(nbt[a] == b[:, None], axis=1)
    valid = jnp.arange(m - 1) < n - 1
    last = cells[jnp.clip(n - 1, 0, m - 1)]
    return (n >= 1) & (n <= m) & (cells[0] == start) & (last == goal) & jnp.all(edge_ok | ~valid)


@functools.partial(jax.tree_util.register_dataclass, data_fields=["nbt", "start", "goal"],
                   meta_fields=["width", "n_cells", "max_len"])
@dataclasses.dataclass(frozen=True)
class Context:
    """Per-run constants handed to the operators: a pytree whose arrays are traced and whose ints
    are static, so it can be passed straight to ``jax.jit``."""

    nbt: Any        # (H*W, 8) move table
    start: Any      # flat start cell
    goal: Any       # flat goal cell
    width: int
    n_cells: int    # H * W
    max_len: int    # cell buffer length (max_steps + 1)


# --------------------------------------------------------------------------- the solver
PopulationOp = Callable[..., tuple[Any, Any, Any, Any]]


def _walk(key: Any, tau: Any, log_eta: Any, ctx: Context, alpha: Any, beta: Any,
          max_steps: int) -> tuple[Any, Any, Any, Any]:
    """One ant's tour. Returns (cells (max_len,), n cells, length, success)."""
    import jax
    import jax.numpy as jnp

    cost = jnp.asarray(MOVE_COST)
    cells0 = jnp.full((ctx.max_len,), -1, jnp.int32).at[0].set(ctx.start)
    visited0 = jnp.zeros((ctx.n_cells,), bool).at[ctx.start].set(True)
    status0 = jnp.where(ctx.start == ctx.goal, 1, 0)   # 0 walking, 1 at goal, 2 failed
    state0 = (jnp.int32(0), ctx.start, visited0, cells0, jnp.float32(0.0), status0)

    def cond(s):
        return s[5] == 0

    def body(s):
        t, cur, visited, cells, length, _ = s
        nbs = ctx.nbt[cur]
        nbc = jnp.clip(nbs, 0, ctx.n_cells - 1)
        ok = (nbs >= 0) & ~visited[nbc]
        logits = jnp.where(ok, alpha * jnp.log(tau[cur]) + beta * log_eta[nbc], -jnp.inf)
        d = jax.random.categorical(jax.random.fold_in(key, t), logits)
        moved = jnp.any(ok)
        nxt = jnp.where(moved, nbc[d], cur)
        t1 = t + 1
        status = jnp.where(~moved, 2, jnp.where(nxt == ctx.goal, 1, jnp.where(t1 >= max_steps, 2, 0)))
        cells = jnp.where(moved, cells.at[jnp.minimum(t1, ctx.max_len - 1)].set(nxt), cells)
        return (jnp.where(moved, t1, t), nxt, visited.at[nxt].set(True), cells,
                length + jnp.where(moved, cost[d], 0.0), status)

    t, _, _, cells, length, status = jax.lax.while_loop(cond, body, state0)
    return cells, t + 1, length, status == 1


def _deposit(cells: Any, n: Any, length: Any, success: Any, q: Any, ctx: Context) -> Any:
    """Sum of ``Q / L_k`` over the directed edges of the successful paths, shape (H*W*8,)."""
    import jax.numpy as jnp

    a, b = cells[:, :-1], cells[:, 1:]
    d = direction_of(a, b, ctx.width)
    valid = (jnp.arange(ctx.max_len - 1)[None, :] < (n - 1)[:, None]) & success[:, None] & (d >= 0)
    amount = jnp.where(success & (length > 0), q / jnp.where(length > 0, length, 1.0), 0.0)
    idx = jnp.where(valid, a * 8 + d, ctx.n_cells * 8)
    return jnp.zeros((ctx.n_cells * 8,), jnp.float32).at[idx.reshape(-1)].add(
        jnp.broadcast_to(amount[:, None], idx.shape).reshape(-1), mode="drop")


def _run_one(key_data: Any, free: Any, start: Any, goal: Any, alpha: Any, beta: Any, rho: Any,
             q: Any, op_params: Any, *, height: int, width: int, ants: int, iterations: int,
             max_steps: int, population_op: PopulationOp | None,
             redraw: int = 3) -> tuple[Any, Any, Any, Any]:
    import jax
    import jax.numpy as jnp

    n_cells = height * width
    max_len = max_steps + 1
    key = jax.random.wrap_key_data(key_data)
    nbt = move_table(free, height, width)
    ctx = Context(nbt, start, goal, width, n_cells, max_len)
    xs = (jnp.arange(n_cells) % width).astype(jnp.float32)
    ys = (jnp.arange(n_cells) // width).astype(jnp.float32)
    d_goal = jnp.hypot(xs - (goal % width), ys - (goal // width))
    log_eta = -jnp.log(d_goal + HEURISTIC_EPS)

    walk = jax.vmap(lambda k, tau: _walk(k, tau, log_eta, ctx, alpha, beta, max_steps),
                    in_axes=(0, None))

    def iteration(carry, it):
        tau, best_cells, best_n, best_len = carry
        k_it = jax.random.fold_in(key, it)
        k_walk, k_op = jax.random.split(k_it)
        tau2 = tau.reshape(n_cells, 8)
        cells, n, length, success = walk(jax.random.split(k_walk, ants), tau2)

        def again(c):                   # re-walk the failed ants (their tours are discarded)
            r, cells, n, length, success = c
            c2, n2, l2, s2 = walk(jax.random.split(jax.random.fold_in(k_walk, r + 1), ants), tau2)
            take = ~success
            return (r + 1, jnp.where(take[:, None], c2, cells), jnp.where(take, n2, n),
                    jnp.where(take, l2, length), jnp.where(take, s2, success))

        _, cells, n, length, success = jax.lax.while_loop(
            lambda c: (c[0] < redraw) & ~c[4].all(), again, (0, cells, n, length, success))
        cand = (cells, n, length, success)
        if population_op is not None:
            cells, n, length, success = population_op(k_op, cells, n, length, success, ctx,
                                                      op_params)
            cand = tuple(jnp.concatenate([u, v]) for u, v in zip(cand, (cells, n, length, success)))
        c_cells, c_n, c_len, c_ok = cand
        masked = jnp.where(c_ok, c_len, jnp.inf)
        i = jnp.argmin(masked)
        better = masked[i] < best_len
        best_cells = jnp.where(better, c_cells[i], best_cells)
        best_n = jnp.where(better, c_n[i], best_n)
        best_len = jnp.where(better, masked[i], best_len)
        tau = jnp.maximum((1.0 - rho) * tau + _deposit(cells, n, length, success, q, ctx),
                          TAU_FLOOR)
        return (tau, best_cells, best_n, best_len), best_len

    init = (jnp.full((n_cells * 8,), TAU0, jnp.float32), jnp.full((max_len,), -1, jnp.int32),
            jnp.int32(0), jnp.float32(jnp.inf))
    (_, best_cells, best_n, best_len), conv = jax.lax.scan(iteration, init, jnp.arange(iterations))
    return best_cells, best_n, best_len, conv


def _block_fn(height: int, width: int, ants: int, iterations: int, max_steps: int,
              population_op: PopulationOp | None, redraw: int = 3) -> Callable:
    """``(keys (b, 2) uint32, shared args) -> outputs (b, ...)``: the colony vmapped over seeds,
    for :func:`ghho_jax.planners.common.sharded_call`."""
    import jax

    one = functools.partial(_run_one, height=height, width=width, ants=ants, iterations=iterations,
                            max_steps=max_steps, population_op=population_op, redraw=redraw)
    return lambda keys, shared: jax.vmap(one, in_axes=(0,) + (None,) * 8)(keys, *shared)


def _seed_keys(seeds: list[int]) -> np.ndarray:
    import jax

    out = []
    for s in seeds:
        s = int(check_number("seed", s, integer=True, minimum=0, maximum=2**32 - 1))
        out.append(np.asarray(jax.random.key_data(jax.random.key(s))))
    return np.stack(out).astype(np.uint32)


def solve(grid_map: Any, start: Any, goal: Any, *, seeds: list[int], params: Any,
          population_op: PopulationOp | None = None, op_params: tuple[float, ...] = (),
          algo: str = "aco") -> list[PlanResult]:
    """Run the (batched) colony for every seed and convert to :class:`PlanResult` s."""
    if seeds is None or isinstance(seeds, (str, bytes)):
        raise InputError("seeds", seeds, "must be a list of integers")
    seeds = list(seeds)
    if not seeds:
        raise InputError("runs", 0, "need at least one run (one seed)")
    sx, sy = grid_map.check_cell("start", start)
    gx, gy = grid_map.check_cell("goal", goal)
    h, w = grid_map.shape
    max_steps = params.max_steps if params.max_steps is not None else h * w
    keys = _seed_keys(seeds)
    free = ~np.asarray(grid_map.occupancy, bool).reshape(-1)
    shared = (free, np.int32(sy * w + sx), np.int32(gy * w + gx), np.float32(params.alpha),
              np.float32(params.beta), np.float32(params.rho), np.float32(params.q),
              np.asarray(op_params, np.float32))
    static = (h, w, params.ants, params.iterations, max_steps, population_op, params.redraw)
    out, compile_s, elapsed = sharded_call(("aco",) + static, _block_fn(*static), keys, shared,
                                           **params_devices(params))
    best_cells, best_n, best_len, conv = out
    index = GridIndex.build(grid_map.occupancy)
    res = grid_map.resolution
    results = []
    for r, seed in enumerate(seeds):
        curve = [None if not math.isfinite(v) else float(v) * res for v in conv[r]]
        extra = {"convergence": curve, "compile_s": compile_s, "batch_s": elapsed,
                 "batch_size": len(seeds), "params": dataclasses.asdict(params)}
        common = dict(algo=algo, seed=int(seed), time_s=elapsed / len(seeds), extra=extra)
        n = int(best_n[r])
        if n == 0 or not math.isfinite(float(best_len[r])):
            results.append(PlanResult(success=False, path=np.zeros((0, 2)), length=math.inf,
                                      turns=0, reason="no ant reached the goal", **common))
            continue
        cells = best_cells[r, :n].astype(np.int64)
        pts = np.stack([cells % w + 0.5, cells // w + 0.5], axis=1).astype(np.float64)
        check = pts if len(pts) > 1 else np.concatenate([pts, pts])
        ends_ok = tuple(cells[[0, -1]]) == (sy * w + sx, gy * w + gx)
        if not ends_ok or not bool(polyline_free(index, check)):
            results.append(PlanResult(success=False, path=np.zeros((0, 2)), length=math.inf,
                                      turns=0, reason="internal error: best path failed the "
                                      "collision/endpoint check", **common))
            continue
        results.append(PlanResult(success=True, path=pts, length=path_length(pts, res),
                                  turns=count_turns(pts), **common))
    return results


def plan(grid_map: Any, start: Any, goal: Any, *, seeds: list[int],
         config: dict[str, Any] | None = None) -> list[PlanResult]:
    """ACO (Table 3: 50 ants, 200 iterations, alpha 2, beta 6, rho 0.1). ``config`` overrides
    any :class:`ACOParams` field."""
    return solve(grid_map, start, goal, seeds=seeds, params=ACOParams.from_config(config),
                 algo="aco")
