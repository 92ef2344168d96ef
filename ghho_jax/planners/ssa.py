"""Sparrow Search Algorithm (Xue & Shen 2020), the paper's SSA baseline (Sec. 4.2.2, Table 3:
50 sparrows, 200 iterations, safety threshold ST = 0.8, producers PD = 30 %, scouts SD = 20 %),
following the authors' reference code. Uses the same encodings/fitness as HHO
(:mod:`ghho_jax.planners.encoding`).

Per iteration, with sparrows ranked by their personal-best fitness (rank i = 1 best):

* producers (rank <= PD * N), alarm R2 ~ U(0, 1) drawn once per iteration:
  ``R2 < ST: X = P * exp(-i / (alpha T))`` (alpha ~ U(0, 1) per sparrow), else
  ``X = P + Q * 1`` (Q ~ N(0, 1), one per sparrow); P = the sparrow's personal best;
* scroungers (rank > PD * N): ``i > N / 2: X = Q * exp((X_worst - P) / i^2)``, else
  ``X = X_P + (sum_d |P_d - X_P,d| A_d / D) * 1`` (A in {-1, 1}^D, i.e. ``|P - X_P| A^+ L``);
  X_P = the best *current* position after the producers moved (the code's ``bestXX``);
* scouts (SD * N sparrows chosen at random): ``f_i > f_best: X = X_best + beta |P - X_best|``
  (beta ~ N(0, 1)^D), else ``X = P + K |P - X_worst| / (f_i - f_worst + eps)`` (K ~ U(-1, 1));
* positions clipped to the bounds; a sparrow's personal best is replaced when its new position is
  better (the reference code's greedy memory).

Infeasible paths, as the paper ran its baselines ("paths that fail to avoid obstacles are
discarded", Sec. 2.2.3; ``infeasible="discard"``, the default): an infeasible initial sparrow is
re-drawn (:func:`ghho_jax.planners.encoding.random_walk_rows`), and a move to an infeasible
position is thrown away (the sparrow keeps its position). ``infeasible="penalty"`` keeps them and
lets the fitness penalty rank them.
"""
from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

from ghho_jax.errors import check_number
from ghho_jax.planners import common, rng
from ghho_jax.planners import encoding as enc


@dataclasses.dataclass(frozen=True)
class SSAParams:
    population: int = 50
    iterations: int = 200
    st: float = 0.8      # safety threshold ("soft value")
    pd: float = 0.3      # producer share ("recovery percentage")
    sd: float = 0.2      # scout share
    infeasible: str = "discard"      # see the module docstring (common.INFEASIBLE)
    walk_tries: int = 8              # random walks per re-drawn initial sparrow
    encoding: str = "column"
    waypoints: int | None = None
    box: float | None = None
    column_relative: bool = True     # genes: row offsets from the start-goal line (encoding)
    clearance: float = 0.0           # cells (see ghho_jax.planners.hho.HHOParams)
    shortcut: bool = False
    refine: bool = False             # beyond the paper: any-angle refinement (see common)
    refine_top: int = 1

    def validate(self) -> None:
        common.check_common(self)
        check_number("st", self.st, minimum=0.0, maximum=1.0)
        check_number("pd", self.pd, minimum=0.0, maximum=1.0)
        check_number("sd", self.sd, minimum=0.0, maximum=1.0)
        common.check_choice("infeasible", self.infeasible, common.INFEASIBLE)
        check_number("walk_tries", self.walk_tries, integer=True, minimum=1)

    @property
    def producers(self) -> int:
        return max(1, int(round(self.pd * self.population)))

    @property
    def scouts(self) -> int:
        return int(round(self.sd * self.population))


def default_params() -> SSAParams:
    return SSAParams()


class State(NamedTuple):
    x: Any        # (N, D) current positions
    fit: Any      # (N,)
    px: Any       # (N, D) personal bests
    pfit: Any     # (N,)
    best: Any     # (D,)
    best_fit: Any
    t: Any


def _moved(params, spec, prob, x, old_x, old_fit, key):
    """Fitness of moved positions ``x``; with ``infeasible="discard"`` an infeasible move is
    thrown away (old position and fitness kept)."""
    import jax.numpy as jnp

    x, fit, ok = common.evaluate(params, spec, prob, x, key)
    if params.infeasible == "discard":
        x = jnp.where(ok[:, None], x, old_x)
        fit = jnp.where(ok, fit, old_fit)
    return x, fit


def init(params: SSAParams, spec, prob, key) -> State:
    import jax
    import jax.numpy as jnp

    k0, k1 = jax.random.split(key)
    x = prob.lb + jax.random.uniform(k0, (params.population, spec.dim)) * (prob.ub - prob.lb)
    x, fit, _ = common.evaluate(params, spec, prob, x, rng.stream(k1), initial=True)
    b = jnp.argmin(fit)
    return State(x, fit, x, fit, x[b], fit[b], jnp.zeros((), jnp.int32))


def step(params: SSAParams, spec, prob, st: State, key) -> State:
    """One SSA iteration; ``key`` is the iteration's :mod:`ghho_jax.planners.rng` stream."""
    import jax.numpy as jnp

    n, d = st.x.shape
    ks = [rng.fold(key, i) for i in range(10)]
    order = jnp.argsort(st.pfit)
    rank = jnp.zeros(n, jnp.int32).at[order].set(jnp.arange(1, n + 1, dtype=jnp.int32))
    rankf = rank.astype(jnp.float32)[:, None]
    worst = st.px[order[-1]]
    f_worst = st.pfit[order[-1]]
    p = st.px
    # producers
    r2 = rng.uniform(ks[0], ())
    alpha = rng.uniform(ks[1], (n, 1), minval=1e-6, maxval=1.0)
    q = rng.normal(ks[2], (n, 1))
    prod = jnp.where(r2 < params.st, p * jnp.exp(-rankf / (alpha * params.iterations)), p + q)
    is_prod = (rank <= params.producers)[:, None]
    x, fit = _moved(params, spec, prob, enc.clip(prob, jnp.where(is_prod, prod, st.x)), st.x,
                    st.fit, ks[8])
    fit = jnp.where(is_prod[:, 0], fit, st.fit)
    x_p = x[jnp.argmin(fit)]
    # scroungers
    a = rng.randint(ks[3], (n, d), 0, 2).astype(jnp.float32) * 2.0 - 1.0
    q2 = rng.normal(ks[4], (n, 1))
    far = q2 * jnp.exp((worst - p) / rankf ** 2)
    near = x_p + (jnp.abs(p - x_p) * a).sum(-1, keepdims=True) / d
    scr = jnp.where(rankf > n / 2, far, near)
    x = jnp.where(is_prod, x, scr)
    # scouts
    scout = jnp.zeros(n, bool).at[jnp.argsort(rng.uniform(ks[5], (n,)))[:params.scouts]].set(True)
    beta = rng.normal(ks[6], (n, d))
    kk = rng.uniform(ks[7], (n, 1), minval=-1.0, maxval=1.0)
    denom = (st.pfit - f_worst)[:, None]
    denom = jnp.where(jnp.abs(denom) < 1e-12, -1e-12, denom)
    sc = jnp.where((st.pfit > st.best_fit)[:, None], st.best + beta * jnp.abs(p - st.best),
                   p + kk * jnp.abs(p - worst) / denom)
    x, fit = _moved(params, spec, prob, enc.clip(prob, jnp.where(scout[:, None], sc, x)), st.x,
                    st.fit, ks[9])
    better = fit < st.pfit
    px = jnp.where(better[:, None], x, st.px)
    pfit = jnp.where(better, fit, st.pfit)
    b = jnp.argmin(pfit)
    imp = pfit[b] < st.best_fit
    return State(x, fit, px, pfit, jnp.where(imp, px[b], st.best),
                 jnp.where(imp, pfit[b], st.best_fit), st.t + 1)


def run(params: SSAParams, spec, prob, key) -> common.RunOutput:
    import jax
    import jax.numpy as jnp

    k0, kr = jax.random.split(key)
    state = init(params, spec, prob, k0)
    s = rng.stream(kr)

    def body(st, t):
        st = step(params, spec, prob, st, rng.fold(s, t))
        return st, st.best_fit

    state, curve = jax.lax.scan(body, state, jnp.arange(params.iterations))
    return common.RunOutput(state.best, state.best_fit, curve, state.px, state.pfit)


def plan(grid_map, start, goal, *, seeds, config=None):
    params = common.make_params(SSAParams, config)
    start, goal = common.validate_start_goal(grid_map, start, goal)
    return common.solve("ssa", run, params, grid_map, start, goal, seeds)
