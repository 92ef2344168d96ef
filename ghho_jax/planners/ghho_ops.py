"""GHHO's improvement-specific operators (:mod:`ghho_jax.planners.ghho` describes them):
the Circle-Tent chaotic map, Eqs. (11)-(13), with the chaotic initial population it draws, and
the group of hawks that keep exploring in the segmented search. :mod:`ghho_jax.planners.hho` (the
algorithm) uses them; :mod:`ghho_jax.planners.ghho` re-exports them."""
from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def circle_map(x, xp=None):
    """Eq. (11): ``mod(x + 0.2 - (0.5 / 2 pi) sin(2 pi x), 1)``."""
    if xp is None:
        import jax.numpy as xp
    return xp.mod(x + 0.2 - (0.5 / TWO_PI) * xp.sin(TWO_PI * x), 1.0)


def tent_map(x, a=0.499, xp=None):
    """Eq. (12): ``x / a`` on [0, a), ``(1 - x) / (1 - a)`` on [a, 1]."""
    if xp is None:
        import jax.numpy as xp
    return xp.where(x < a, x / a, (1.0 - x) / (1.0 - a))


def circle_tent_map(x, a=0.499, xt=0.1, xc=0.9, xp=None):
    """Eq. (13): ``x_t * tent(x) + x_c * circle(x)``."""
    if xp is None:
        import jax.numpy as xp
    return xt * tent_map(x, a, xp) + xc * circle_map(x, xp)


def circle_tent_sequence(x0, count: int, a=0.499, xt=0.1, xc=0.9):
    """``[x_1, ..., x_count]`` of Eq. (13) from ``x_0`` (``lax.scan``)."""
    import jax

    def body(x, _):
        nxt = circle_tent_map(x, a, xt, xc)
        return nxt, nxt

    _, seq = jax.lax.scan(body, x0, None, length=count)
    return seq


def circle_tent_population(key, n: int, d: int, a=0.499, xt=0.1, xc=0.9, seq: str = "run"):
    """(n, d) chaotic values in [0, 1). ``seq="run"`` (the default): one sequence from a seeded
    ``x_0``, hawk-major; ``"hawk"`` (beyond the paper): one sequence of length ``d`` per hawk from
    its own seeded ``x_0``, so the hawks do not all share one phase of the 5-cycle."""
    import jax

    if seq == "hawk":
        x0 = jax.random.uniform(key, (n,))
        return jax.vmap(lambda v: circle_tent_sequence(v, d, a, xt, xc))(x0)
    x0 = jax.random.uniform(key, ())
    return circle_tent_sequence(x0, n * d, a, xt, xc).reshape(n, d)


def global_group(fit, k: int, how: str = "worst"):
    """Bool mask of the ``k`` hawks that keep exploring from T/2 on."""
    import jax
    import jax.numpy as jnp

    n = fit.shape[0]
    if how == "first":
        return jnp.arange(n) < k
    _, idx = jax.lax.top_k(fit, k)          # largest fitness = worst
    return jnp.zeros(n, bool).at[idx].set(True)
