"""Harris Hawks Optimisation (Heidari et al. 2019), the paper's Sec. 2.1, in JAX; with the three
GHHO switches of Sec. 2.2 (``chaotic_init``, ``segmented``, ``mutation``; see
:mod:`ghho_jax.planners.ghho`), all off for plain "hho".

Equations follow the original paper/code, because the GHHO paper garbles two of them:

* Eq. (1), exploration (|E| >= 1), with q, r1..r4 ~ U(0, 1) drawn per hawk:
  ``q >= 0.5: X = X_rand - r1 |X_rand - 2 r2 X|`` (X_rand a random hawk);
  ``q < 0.5:  X = (X_rabbit - X_m) - r3 (LB + r4 (UB - LB))``; X_m = population mean per
  dimension, Eq. (2). (The GHHO paper prints ``r(Lb + rUb - Lb)``.)
* Escape energy ``E = 2 E0 (1 - t / T)``, ``E0 ~ U(-1, 1)`` per hawk per iteration, t = 0..T-1;
  jump strength ``J = 2 (1 - r5)``; escape chance ``r ~ U(0, 1)`` per hawk.
* Soft besiege, Eq. (3) (the GHHO paper drops the brackets): ``X = dX - E |J X_rabbit - X|``,
  ``dX = X_rabbit - X``. Hard besiege, Eq. (4): ``X = X_rabbit - E |dX|``.
* Rapid dives, Eqs. (5)-(10): ``Y = X_rabbit - E |J X_rabbit - X|`` (``X_m`` instead of ``X`` for
  the hard dive), ``Z = Y + S * LF(D)``, ``S ~ U(0, 1)^D``; the hawk takes Y if F(Y) < F(X), else Z
  if F(Z) < F(X), else stays (Eqs. 7-8).
* Levy flight: ``LF = 0.01 u sigma / |v|^(1/beta)``, ``u, v ~ N(0, 1)^D``, beta = 1.5,
  ``sigma = (Gamma(1+b) sin(pi b/2) / (Gamma((1+b)/2) b 2^((b-1)/2)))^(1/b)`` (~0.6966).
* Positions are clipped to [LB, UB] before every fitness evaluation (the original clips at the
  start of the next iteration and evaluates Y and Z unclipped; a decoded path needs in-bounds
  genes). The rabbit (best so far) is updated after every evaluation.

Vectorisation: all N hawks compute every branch and pick theirs with ``where``; Y-or-X and Z are
evaluated together (2 N fitness calls per iteration).

Where mealpy's ``OriginalHHO`` (the speed peer in ``eval/bench_global.py``, not an oracle) differs:
its X_m is a scalar (mean over hawks *and* dimensions), its Levy step is one scalar for all
dimensions, and it adds a greedy selection (keep the old hawk if the new one is worse) that the
original lacks.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

from ghho_jax.errors import InputError, check_number
from ghho_jax.planners import common, ghho_ops, rng
from ghho_jax.planners import encoding as enc


@dataclasses.dataclass(frozen=True)
class HHOParams:
    """HHO/GHHO parameters; defaults = Table 3 (50 hawks, 200 iterations, 4 global hawks,
    x_tent/x_circle = 0.1/0.9) with the GHHO improvements off (the ``"ghho"`` planner turns on
    ``chaotic_init``, ``segmented`` and ``mutation``). Options marked "beyond the paper" are
    named, measured variants (``eval/global_tables.py``, docs/global.md)."""

    population: int = 50
    iterations: int = 200
    global_hawks: int = 4
    chaotic_init: bool = False
    segmented: bool = False
    mutation: bool = False
    mutation_pool: str = "both"      # rows a failed dimension is re-drawn among (encoding module)
    mutation_pick: str = "random"    # "random" in the pool | "nearest" to the gene (encoding)
    mutation_rounds: int = 4         # red-black pass pairs before a hawk counts as not fixed
    mutation_init_rounds: int = 16   # ... for the initial population
    mutation_tries: int = 8          # waypoint encoding: random re-draws per unit
    mutation_slots: int | None = None  # waypoint encoding: re-draws built per round (speed only)
    infeasible: str = "discard"      # "discard": infeasible moves are thrown away (the hawk keeps
                                     # its position) and infeasible initial hawks re-drawn; "penalty":
                                     # kept and ranked by the fitness penalty
    walk_tries: int = 8              # random walks per re-drawn initial hawk (baselines)
    per_dim_random: bool = False     # beyond the paper: draw r1..r4 and J per dimension
    global_select: str = "worst"     # which hawks stay global from T/2: "worst" | "first"
    levy_beta: float = 1.5
    levy_scale: float = 0.01         # the 0.01 of LF (Heidari et al.); other values beyond the paper
    chaos_a: float = 0.499
    chaos_xt: float = 0.1
    chaos_xc: float = 0.9
    chaos_seq: str = "run"           # "run": one Eq. (13) sequence per run; "hawk" (beyond the
                                     # paper): one per hawk, so hawks do not share the 5-cycle
    encoding: str = "column"
    waypoints: int | None = None
    box: float | None = None
    column_relative: bool = True     # genes: row offsets from the start-goal line (encoding)
    clearance: float = 0.0           # cells; segments keep this distance from obstacles (0: paper)
    shortcut: bool = False
    refine: bool = False             # beyond the paper: any-angle refinement of the result
    refine_top: int = 1              # ... of the best and the next refine_top - 1 final hawks
    refine_astar: bool = False       # beyond the paper: the refinement also starts from the A*
                                     # route (and replaces a failed run; the "ghho+" preset)
    refine_band: float = 0.0         # beyond the paper: exact any-angle search through the
                                     # corners within this many cells of the refined paths

    def validate(self) -> None:
        common.check_common(self)
        for name in ("chaotic_init", "segmented", "mutation", "per_dim_random"):
            common.check_bool(name, getattr(self, name))
        check_number("global_hawks", self.global_hawks, integer=True, minimum=0)
        if self.segmented and self.global_hawks > self.population:
            raise InputError("global_hawks", self.global_hawks,
                             f"must not exceed population={self.population}")
        check_number("mutation_tries", self.mutation_tries, integer=True, minimum=1)
        check_number("mutation_rounds", self.mutation_rounds, integer=True, minimum=1)
        check_number("mutation_init_rounds", self.mutation_init_rounds, integer=True, minimum=1)
        check_number("walk_tries", self.walk_tries, integer=True, minimum=1)
        if self.mutation_slots is not None:
            check_number("mutation_slots", self.mutation_slots, integer=True, minimum=0)
        common.check_choice("mutation_pool", self.mutation_pool, enc.MUTATION_POOLS)
        common.check_choice("mutation_pick", self.mutation_pick, enc.MUTATION_PICKS)
        common.check_choice("infeasible", self.infeasible, common.INFEASIBLE)
        common.check_choice("global_select", self.global_select, ("worst", "first"))
        common.check_choice("chaos_seq", self.chaos_seq, ("run", "hawk"))
        common.check_bool("refine_astar", self.refine_astar)
        check_number("levy_beta", self.levy_beta, minimum=0.3, maximum=1.99)
        check_number("levy_scale", self.levy_scale, nonnegative=True)
        check_number("chaos_a", self.chaos_a, minimum=1e-6, maximum=1 - 1e-6)
        check_number("chaos_xt", self.chaos_xt, nonnegative=True)
        check_number("chaos_xc", self.chaos_xc, nonnegative=True)
        if self.chaos_xt + self.chaos_xc > 1.0 + 1e-12:
            raise InputError("chaos_xt + chaos_xc", self.chaos_xt + self.chaos_xc,
                             "must be <= 1 so Eq. (13) stays in [0, 1)")


def default_params() -> HHOParams:
    return HHOParams()


class State(NamedTuple):
    x: Any           # (N, D) positions
    fit: Any         # (N,) fitness of x
    rabbit: Any      # (D,) best position so far
    rabbit_fit: Any  # ()
    t: Any           # () int32 iteration index


def levy_sigma(beta: float) -> float:
    """Mantegna's sigma for the Levy flight (HHO's Eq. for LF)."""
    num = math.gamma(1 + beta) * math.sin(math.pi * beta / 2)
    den = math.gamma((1 + beta) / 2) * beta * 2 ** ((beta - 1) / 2)
    return (num / den) ** (1 / beta)


def levy(s, shape, beta: float = 1.5, scale: float = 0.01):
    """LF(D) = 0.01 u sigma / |v|^(1/beta), u, v ~ N(0, 1) (``scale`` = the 0.01); ``s`` a
    :mod:`ghho_jax.planners.rng` stream (or a ``jax.random`` key)."""
    if not _is_stream(s):
        s = rng.stream(s)
    return levy_step(*rng.normal_pair(s, shape), beta, scale)


def levy_step(u, v, beta: float = 1.5, scale: float = 0.01):
    """LF from its two normals, always finite. The Box-Muller pair shares one radius, which is
    exactly 0 once in 2^24 draws: then u = v = 0 and 0 / 0^(1/beta) would be NaN (and a hawk at
    NaN passes the fitness, its cells read at clamped indices). So |v| is floored at the smallest
    normal float32 (which changes only v = 0: any other |v| is > 1e-11) and the exponent capped
    at 80 (which binds only for beta < 0.32); a step that was +-inf is now one far beyond the
    bounds, so after the clip it is the same."""
    import jax.numpy as jnp

    av = jnp.maximum(jnp.abs(v), jnp.finfo(jnp.float32).tiny)
    return (scale * levy_sigma(beta)) * u * jnp.exp(jnp.minimum(jnp.log(av) * (-1.0 / beta), 80.0))


def _is_stream(s) -> bool:
    return getattr(s, "dtype", None) is not None and str(s.dtype) == "uint32" and s.shape == (2,)


def escape_energy(e0, t, iterations):
    """E = 2 E0 (1 - t / T)."""
    return 2.0 * e0 * (1.0 - t / iterations)


def init(params: HHOParams, spec, prob, key) -> State:
    """Table 1's initialisation: Circle-Tent (``chaotic_init``, Eq. 13) or uniform positions,
    then the mutation (GHHO) or the re-draw of infeasible hawks (baselines), and the rabbit."""
    import jax
    import jax.numpy as jnp

    n, d = params.population, spec.dim
    k_init, k_mut = jax.random.split(key)
    if params.chaotic_init:
        u = ghho_ops.circle_tent_population(k_init, n, d, params.chaos_a, params.chaos_xt,
                                            params.chaos_xc, params.chaos_seq)
    else:
        u = jax.random.uniform(k_init, (n, d))
    x = prob.lb + u * (prob.ub - prob.lb)
    x, fit, _ = common.evaluate(params, spec, prob, x, rng.stream(k_mut), initial=True)
    b = jnp.argmin(fit)
    return State(x, fit, x[b], fit[b], jnp.zeros((), jnp.int32))


def step(params: HHOParams, spec, prob, state: State, s) -> State:
    """One HHO iteration (all hawks), plus the enabled GHHO improvements; ``s`` is the
    iteration's :mod:`ghho_jax.planners.rng` stream."""
    import jax.numpy as jnp

    n, d = state.x.shape
    ks = [rng.fold(s, i) for i in range(8)]
    x, rabbit = state.x, state.rabbit
    lb, ub = prob.lb, prob.ub
    t = state.t.astype(jnp.float32)
    e0 = rng.uniform(ks[0], (n,), minval=-1.0, maxval=1.0)
    e = escape_energy(e0, t, params.iterations)[:, None]
    r = rng.uniform(ks[1], (7, n, 1))
    q, r1, r2, r3, r4, r5, esc = r
    if params.per_dim_random:           # option beyond the paper: r1..r4 and J per dimension
        r1, r2, r3, r4, r5 = rng.uniform(ks[6], (5, n, d))
    x_rand = x[rng.randint(ks[2], (n,), 0, n)]
    x_m = x.mean(axis=0)
    # Eq. (1)
    explore = jnp.where(q >= 0.5, x_rand - r1 * jnp.abs(x_rand - 2.0 * r2 * x),
                        (rabbit - x_m) - r3 * (lb + r4 * (ub - lb)))
    jump = 2.0 * (1.0 - r5)
    soft = (rabbit - x) - e * jnp.abs(jump * rabbit - x)          # Eq. (3)
    hard = rabbit - e * jnp.abs(rabbit - x)                       # Eq. (4)
    y = jnp.where(jnp.abs(e) >= 0.5, rabbit - e * jnp.abs(jump * rabbit - x),   # Eq. (5)
                  rabbit - e * jnp.abs(jump * rabbit - x_m))      # Eq. (9)
    sv = rng.uniform(ks[3], (n, d))
    z = y + sv * levy(ks[4], (n, d), params.levy_beta, params.levy_scale)  # Eqs. (6), (10)

    explore_mode = jnp.abs(e[:, 0]) >= 1.0
    if params.segmented and params.global_hawks > 0:
        late = 2 * (state.t + 1) >= params.iterations    # paper's t = 1..T: t >= T/2
        group = ghho_ops.global_group(state.fit, params.global_hawks, params.global_select)
        explore_mode = explore_mode | (late & group)
    dive = ~explore_mode & (esc[:, 0] < 0.5)
    besiege = jnp.where(jnp.abs(e) >= 0.5, soft, hard)
    a = jnp.where(explore_mode[:, None], explore, jnp.where(dive[:, None], y, besiege))
    cand = enc.clip(prob, jnp.stack([a, z]))                      # (2, N, D)
    (a, z), (fa, fz), (oka, _) = common.evaluate(params, spec, prob, cand, ks[5])
    take_a = ~dive | (fa < state.fit)
    if params.infeasible == "discard":   # a move the mutation could not make feasible: thrown away
        take_a = (~dive & oka) | (fa < state.fit)
    take_z = dive & ~(fa < state.fit) & (fz < state.fit)          # Eqs. (7)-(8)
    new_x = jnp.where(take_a[:, None], a, jnp.where(take_z[:, None], z, x))
    new_fit = jnp.where(take_a, fa, jnp.where(take_z, fz, state.fit))
    b = jnp.argmin(new_fit)
    better = new_fit[b] < state.rabbit_fit
    return State(new_x, new_fit, jnp.where(better, new_x[b], rabbit),
                 jnp.where(better, new_fit[b], state.rabbit_fit), state.t + 1)


def run(params: HHOParams, spec, prob, key) -> common.RunOutput:
    """``lax.scan`` of :func:`step` over ``params.iterations``; one run (vmap for seeds)."""
    import jax
    import jax.numpy as jnp

    k0, kr = jax.random.split(key)
    state = init(params, spec, prob, k0)
    s = rng.stream(kr)

    def body(st, t):
        st = step(params, spec, prob, st, rng.fold(s, t))
        return st, st.rabbit_fit

    state, curve = jax.lax.scan(body, state, jnp.arange(params.iterations))
    return common.RunOutput(state.rabbit, state.rabbit_fit, curve, state.x, state.fit)


def plan_with(name: str, params: HHOParams, grid_map, start, goal, seeds):
    start, goal = common.validate_start_goal(grid_map, start, goal)
    return common.solve(name, run, params, grid_map, start, goal, seeds)


def plan_many_with(name: str, params: HHOParams, grid_map, starts, goals, seeds):
    """Many (start, goal, seed) runs on one map, batched (:func:`common.solve_many`)."""
    return common.solve_many(name, run, params, grid_map, starts, goals, seeds)


def plan_each_with(name: str, params: HHOParams, grid_maps, starts, goals, seeds):
    """Many (map, start, goal, seed) runs, each on its own map (:func:`common.solve_each`)."""
    return common.solve_each(name, run, params, grid_maps, starts, goals, seeds)


def plan_many(grid_map, starts, goals, *, seeds, config=None):
    """``plan`` for many problems of one map at once (run ``i``: ``starts[i] -> goals[i]``)."""
    return plan_many_with("hho", common.make_params(HHOParams, config), grid_map, starts, goals, seeds)


def plan(grid_map, start, goal, *, seeds, config=None):
    """Plain HHO (the three GHHO improvements off unless ``config`` switches them on)."""
    params = common.make_params(HHOParams, config)
    return plan_with("hho", params, grid_map, start, goal, seeds)


def plan_each(grid_maps, starts, goals, *, seeds, config=None):
    """``plan`` for many problems, each on its own map of one shape, batched."""
    return plan_each_with("hho", common.make_params(HHOParams, config), grid_maps, starts, goals,
                          seeds)
