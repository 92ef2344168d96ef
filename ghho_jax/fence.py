"""A fusion boundary for XLA's CPU backend (:func:`fenced`), shared by the geometry and DWA code.

XLA fuses cheap elementwise producers into their consumers. On the CPU a gather is a scalar loop,
so a gather fused with its index arithmetic runs all of that arithmetic scalar, and a gather fused
into a consumer makes the whole consumer scalar. Measured: the DWA rollout lookup of a 1024-robot
control step took 4.7 ms with the index arithmetic inside the gather, 2.1 + 1.2 ms apart; the
exact segment test inside GHHO spent ~20 ns per gathered element, with its floor/clip/slope
arithmetic fused in.
"""
from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from jax import lax


def fenced(fn: Any) -> Any:
    """``fn`` run as a computation of its own: its inputs and its outputs are buffers, not fused
    into the surrounding code. ``fn`` maps arrays or pytrees of arrays (the first leaf an integer
    or float array) to an array or a pytree of arrays; it must not close over traced values (pass
    them as arguments: ``custom_vmap`` cannot lift closed-over tracers).

    Why (module docstring): fused, gathers and their neighbours run as scalar loops.
    ``lax.optimization_barrier`` does not survive the CPU pipeline, but a conditional's branches are
    separate computations: ``fn`` runs as the taken branch of a ``lax.cond`` on a predicate read
    from the first argument that always holds but that XLA cannot fold (``(v | 1) != 0`` for its
    first element's bits); the other branch returns zeros and differs, so the conditional is not
    simplified away. Computing ``fn`` inside the branch (rather than passing a result through an
    identity branch) writes the output once, with no copy. Under ``vmap`` the rule below runs
    the vmapped ``fn`` under one such conditional (a batched predicate would turn it into a select,
    which fuses again). Only on the CPU backend (``jax.default_backend()`` at trace time): GPU
    kernels run gathers in parallel anyway, and a GPU conditional reads its predicate back to
    the host."""
    if jax.default_backend() != "cpu":
        return fn

    @jax.custom_batching.custom_vmap
    def run(*args: Any) -> Any:
        lead = jnp.reshape(jax.tree_util.tree_leaves(args)[0], (-1,))[:1]
        if jnp.issubdtype(lead.dtype, jnp.floating):
            lead = lax.bitcast_convert_type(lead.astype(jnp.float32), jnp.int32)
        elif not jnp.issubdtype(lead.dtype, jnp.integer):
            raise TypeError(f"fenced: the first argument must be an integer or float array, "
                            f"got {lead.dtype}")

        # lax.cond traces the taken branch first: the other one reads its output shapes from
        # that trace instead of tracing ``fn`` once more with eval_shape (~45 % of the time
        # fenced spent tracing GHHO's waypoint programs)
        out_shapes: list = []

        def taken(*a: Any) -> Any:
            out = fn(*a)
            out_shapes.append(jax.tree_util.tree_map(
                lambda x: jax.ShapeDtypeStruct(jnp.shape(x), jnp.result_type(x)), out))
            return out

        def zeros(*a: Any) -> Any:
            shapes = out_shapes[-1] if out_shapes else jax.eval_shape(fn, *a)
            return jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

        return lax.cond((lead[0] | 1) != 0, taken, zeros, *args)

    @run.def_vmap
    def _rule(axis_size: int, in_batched: Any, *args: Any) -> Any:
        axes = tuple(jax.tree_util.tree_map(lambda flag: 0 if flag else None, b)
                     for b in in_batched)
        out = fenced(jax.vmap(fn, in_axes=axes))(*args)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return run
