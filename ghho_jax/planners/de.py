"""Two reference optimisers on the same encodings, fitness and infeasible-path rules as HHO/GHHO
(:mod:`ghho_jax.planners.encoding`), for the controlled experiments of ``eval/ghho_diagnosis.py``
(not from the paper):

* ``"de"``: plain differential evolution, DE/rand/1/bin (Storn & Price 1997): for each member
  ``i`` a mutant ``v = x_r1 + F (x_r2 - x_r3)`` (r1, r2, r3 distinct, != i), binomial crossover
  with rate ``CR`` (one gene always from ``v``), clip to the bounds, greedy replacement if the
  trial is not worse. F = 0.5, CR = 0.9, 50 members. ``iterations`` defaults to 400 so the number
  of fitness evaluations (N + N T = 20,050) equals HHO's (N + 2 N T with T = 200).
* ``"random"``: random search with the same evaluation budget: ``2 N`` uniform positions per
  iteration (N + 2 N T in all), the best kept.

Both take ``mutation`` (GHHO's hard-constraint mutation applied to every generated position) and
``infeasible`` ("discard": infeasible initial members re-drawn, as the baselines; "penalty").
"""
from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

from ghho_jax.errors import check_number
from ghho_jax.planners import common, encoding as enc, rng


@dataclasses.dataclass(frozen=True)
class DEParams:
    population: int = 50
    iterations: int = 400
    f: float = 0.5
    cr: float = 0.9
    mutation: bool = False
    mutation_pool: str = "both"
    mutation_pick: str = "random"
    mutation_rounds: int = 4
    mutation_init_rounds: int = 16   # ... for the initial population
    mutation_tries: int = 8
    mutation_slots: int | None = None
    infeasible: str = "discard"
    walk_tries: int = 8
    encoding: str = "column"
    waypoints: int | None = None
    box: float | None = None
    column_relative: bool = True     # genes: row offsets from the start-goal line (encoding)
    clearance: float = 0.0
    shortcut: bool = False
    refine: bool = False
    refine_top: int = 1

    def validate(self) -> None:
        common.check_common(self)
        if self.population < 4:
            check_number("population", self.population, integer=True, minimum=4)
        check_number("f", self.f, positive=True, maximum=2.0)
        check_number("cr", self.cr, minimum=0.0, maximum=1.0)
        common.check_bool("mutation", self.mutation)
        common.check_choice("mutation_pool", self.mutation_pool, enc.MUTATION_POOLS)
        common.check_choice("mutation_pick", self.mutation_pick, enc.MUTATION_PICKS)
        check_number("mutation_rounds", self.mutation_rounds, integer=True, minimum=1)
        check_number("mutation_init_rounds", self.mutation_init_rounds, integer=True, minimum=1)
        common.check_choice("infeasible", self.infeasible, common.INFEASIBLE)
        check_number("walk_tries", self.walk_tries, integer=True, minimum=1)


@dataclasses.dataclass(frozen=True)
class RandomParams(DEParams):
    iterations: int = 200


class State(NamedTuple):
    x: Any
    fit: Any
    best: Any
    best_fit: Any


def _init(params, spec, prob, key) -> State:
    import jax
    import jax.numpy as jnp

    k0, k1 = jax.random.split(key)
    x = prob.lb + jax.random.uniform(k0, (params.population, spec.dim)) * (prob.ub - prob.lb)
    x, fit, _ = common.evaluate(params, spec, prob, x, rng.stream(k1), initial=True)
    b = jnp.argmin(fit)
    return State(x, fit, x[b], fit[b])


def _best(st: State, x, fit) -> State:
    import jax.numpy as jnp

    b = jnp.argmin(fit)
    better = fit[b] < st.best_fit
    return State(x, fit, jnp.where(better, x[b], st.best),
                 jnp.where(better, fit[b], st.best_fit))


def de_step(params: DEParams, spec, prob, st: State, s) -> State:
    """One DE/rand/1/bin generation (``s``: the generation's rng stream)."""
    import jax.numpy as jnp

    n, d = st.x.shape
    # three distinct partners != i: offsets 1 <= a < b < c <= n - 1 from i (mod n)
    r = rng.uniform(rng.fold(s, 0), (n, 3))
    a = 1 + jnp.floor(r[:, 0] * (n - 1)).astype(jnp.int32)
    b = 1 + jnp.floor(r[:, 1] * (n - 2)).astype(jnp.int32)
    b = b + (b >= a)
    c = 1 + jnp.floor(r[:, 2] * (n - 3)).astype(jnp.int32)
    lo, hi = jnp.minimum(a, b), jnp.maximum(a, b)
    c = c + (c >= lo)
    c = c + (c >= hi)
    i = jnp.arange(n)
    v = st.x[(i + a) % n] + params.f * (st.x[(i + b) % n] - st.x[(i + c) % n])
    cross = rng.uniform(rng.fold(s, 1), (n, d)) < params.cr
    cross = cross | (jnp.arange(d)[None] == rng.randint(rng.fold(s, 2), (n, 1), 0, d))
    trial = enc.clip(prob, jnp.where(cross, v, st.x))
    trial, tfit, _ = common.evaluate(params, spec, prob, trial, rng.fold(s, 3))
    take = tfit <= st.fit
    x = jnp.where(take[:, None], trial, st.x)
    fit = jnp.where(take, tfit, st.fit)
    return _best(st, x, fit)


def random_step(params, spec, prob, st: State, s) -> State:
    """2 N uniform positions, the best kept."""
    import jax.numpy as jnp

    n, d = st.x.shape
    x = prob.lb + rng.uniform(rng.fold(s, 0), (2 * n, d)) * (prob.ub - prob.lb)
    x, fit, _ = common.evaluate(params, spec, prob, x, rng.fold(s, 1))
    b = jnp.argmin(fit)
    better = fit[b] < st.best_fit
    return State(st.x, st.fit, jnp.where(better, x[b], st.best), jnp.where(better, fit[b], st.best_fit))


def _runner(step):
    def run(params, spec, prob, key) -> common.RunOutput:
        import jax
        import jax.numpy as jnp

        k0, kr = jax.random.split(key)
        st = _init(params, spec, prob, k0)
        s = rng.stream(kr)

        def body(c, t):
            c = step(params, spec, prob, c, rng.fold(s, t))
            return c, c.best_fit

        st, curve = jax.lax.scan(body, st, jnp.arange(params.iterations))
        return common.RunOutput(st.best, st.best_fit, curve, st.x, st.fit)
    return run


run_de = _runner(de_step)
run_random = _runner(random_step)


def plan_de(grid_map, start, goal, *, seeds, config=None):
    """Plain DE/rand/1/bin on the column encoding (a reference optimiser, not the paper)."""
    params = common.make_params(DEParams, config)
    start, goal = common.validate_start_goal(grid_map, start, goal)
    return common.solve("de", run_de, params, grid_map, start, goal, seeds)


def plan_random(grid_map, start, goal, *, seeds, config=None):
    """Random search with HHO's evaluation budget (a reference, not the paper)."""
    params = common.make_params(RandomParams, config)
    start, goal = common.validate_start_goal(grid_map, start, goal)
    return common.solve("random", run_random, params, grid_map, start, goal, seeds)
