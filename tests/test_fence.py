"""ghho_jax.fence.fenced: same values as the plain function, under jit and vmap, and the fusion
boundary (a conditional) survives XLA's CPU pipeline."""
import jax
import jax.numpy as jnp
import numpy as np

from ghho_jax.dwa.costs import atan2
from ghho_jax.fence import fenced


def _index_then_gather(x, table):
    i = jnp.clip((x * 3.0).astype(jnp.int32), 0, table.shape[0] - 1)
    return table[i] * 2.0, i


def test_fenced_equals_plain_under_jit_and_vmap():
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.uniform(-1, 40, (5, 7)), jnp.float32)
    table = jnp.asarray(rng.normal(size=(100,)), jnp.float32)
    want = _index_then_gather(x, table)
    got = jax.jit(fenced(_index_then_gather))(x, table)
    for a, b in zip(got, want):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # vmapped over x only (table shared), and over both
    got_v = jax.jit(jax.vmap(fenced(_index_then_gather), in_axes=(0, None)))(x, table)
    tables = jnp.stack([table + k for k in range(5)])
    got_vv = jax.jit(jax.vmap(fenced(_index_then_gather)))(x, tables)
    for k in range(5):
        np.testing.assert_array_equal(np.asarray(got_v[0][k]), np.asarray(want[0][k]))
        np.testing.assert_array_equal(np.asarray(got_vv[0][k]),
                                      np.asarray(_index_then_gather(x[k], tables[k])[0]))


def test_fence_survives_compilation_on_cpu():
    x = jnp.linspace(0.0, 30.0, 64)
    table = jnp.arange(100.0)
    f = jax.jit(jax.vmap(fenced(_index_then_gather), in_axes=(0, None)))
    hlo = f.lower(x.reshape(8, 8), table).compile().as_text()
    if jax.default_backend() == "cpu":
        assert "conditional(" in hlo          # the boundary is kept (not folded, not a select)
    else:                                     # other backends: fenced is the plain function
        assert "conditional(" not in hlo


def test_atan2_polynomial_matches_numpy():
    rng = np.random.default_rng(1)
    y = (rng.normal(size=200_000) * rng.choice([1e-3, 1.0, 100.0], 200_000)).astype(np.float32)
    x = rng.normal(size=200_000).astype(np.float32)
    x[:8], y[:4] = 0.0, 0.0
    got = np.asarray(atan2(jnp.asarray(y), jnp.asarray(x)), np.float64)
    want = np.arctan2(y.astype(np.float64), x.astype(np.float64))
    assert np.max(np.abs(got - want)) < 5e-7
