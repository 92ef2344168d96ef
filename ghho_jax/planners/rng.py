"""Counter-based random numbers for the planners' inner loops.

Every run still starts from ``jax.random.key(seed)``: :func:`stream` draws two 32-bit words from
it (threefry, once per run), and every number of the run is then a pure function of those words,
a draw-site counter and the element index: ``u = h(h(w0 ^ site) + w1 + index)`` with ``h`` the
"triple32" integer hash (C. Wellons' hash-prospector, bias ~0.02; a bijection of uint32). Same seed,
same numbers, whatever the batch, the device or the vmap width.

Why not ``jax.random`` everywhere: on the 2-core CPU threefry costs ~40 ns a number (1M uniforms:
38.6 ms; this hash: 2.4 ms), which made random numbers ~80 % of an HHO iteration, and each draw
inlines a threefry circuit that the compiler has to process (compile time).
"""
from __future__ import annotations

import math
from typing import Any

GOLDEN = 0x9E3779B9


def _h(x):
    """triple32: a well-mixed bijection of uint32."""
    import jax.numpy as jnp

    x = x ^ (x >> 17)
    x = x * jnp.uint32(0xED5AD4BB)
    x = x ^ (x >> 11)
    x = x * jnp.uint32(0xAC4C1B51)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x31848BAB)
    x = x ^ (x >> 14)
    return x


def stream(key: Any) -> Any:
    """The (2,) uint32 words of a run's stream, from its ``jax.random`` key."""
    import jax
    import jax.numpy as jnp

    return jax.random.bits(key, (2,), jnp.uint32)


def fold(s: Any, site: Any) -> Any:
    """A new stream for draw site ``site`` (int or traced int: an iteration, a pass, ...)."""
    import jax.numpy as jnp

    site = jnp.asarray(site).astype(jnp.uint32)
    a = _h(s[0] ^ _h(site * jnp.uint32(GOLDEN) + jnp.uint32(0x632BE5AB)))
    b = _h(s[1] + _h(site ^ jnp.uint32(0x85EBCA6B)) + a)
    return jnp.stack([a, b])


def bits(s: Any, shape: tuple) -> Any:
    """uint32 random words of ``shape``."""
    import jax.numpy as jnp

    n = math.prod(shape)
    idx = jnp.arange(n, dtype=jnp.uint32).reshape(shape)
    return _h(_h(idx * jnp.uint32(GOLDEN) + s[0]) ^ s[1])


def uniform(s: Any, shape: tuple, minval: float = 0.0, maxval: float = 1.0) -> Any:
    """float32 uniform in [minval, maxval) (24 random bits)."""
    import jax.numpy as jnp

    u = (bits(s, shape) >> 8).astype(jnp.float32) * jnp.float32(1.0 / 16777216.0)
    return minval + u * (maxval - minval)


def normal_pair(s: Any, shape: tuple) -> tuple[Any, Any]:
    """Two independent float32 standard normals of ``shape`` (both outputs of one Box-Muller)."""
    import jax.numpy as jnp

    u = uniform(fold(s, 1), shape)
    v = uniform(fold(s, 2), shape)
    r = jnp.sqrt(-2.0 * jnp.log(1.0 - u))           # 1 - u in (0, 1]: finite
    c = jnp.cos(jnp.float32(2.0 * math.pi) * v)
    sn = jnp.sqrt(jnp.maximum(1.0 - c * c, 0.0))    # sin(2 pi v) without a second range reduction
    return r * c, jnp.where(v < 0.5, r * sn, -r * sn)


def normal(s: Any, shape: tuple) -> Any:
    """float32 standard normal (Box-Muller from two uniforms)."""
    return normal_pair(s, shape)[0]


def randint(s: Any, shape: tuple, low: int, high: int) -> Any:
    """int32 uniform in [low, high)."""
    import jax.numpy as jnp

    u = uniform(s, shape)
    return jnp.minimum(low + jnp.floor(u * (high - low)).astype(jnp.int32), high - 1)
