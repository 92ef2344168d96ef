"""The blind path followers ``hho`` and ``ghho``: the global path followed exactly, without a
local planner -- a perfect tracker that accelerates at the profile's limit to ``v_max`` along the
polyline, heading along each segment, turning on the spot at vertices in no time. Collision =
the true clearance (known map, unknown boxes, moving discs at that time) falls below the robot
radius; the episode ends there. They collide with what they did not know, and the results say so.
"""
from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ghho_jax.dwa import controller as ctl
from ghho_jax.dwa.world import join_world, split_world, true_clearance, world_axes, world_layout


@functools.lru_cache(maxsize=16)
def _follow_fn(dwa: Any, max_steps: int, layout: str):
    dt, vmax, acc, radius = dwa.dt, dwa.v_max, dwa.acc_v, dwa.radius

    def one(world, route):
        pts, cum = route.pts, route.cum
        seg = pts[1:] - pts[:-1]
        lens = cum[1:] - cum[:-1]
        total = cum[route.n - 1]
        t = (jnp.arange(max_steps) + 1) * dt
        t_acc = vmax / acc
        s = jnp.where(t < t_acc, 0.5 * acc * t * t, 0.5 * acc * t_acc * t_acc + vmax * (t - t_acc))
        s = jnp.minimum(s, total)
        v = jnp.where(t < t_acc, acc * t, vmax)
        i = jnp.clip(jnp.searchsorted(cum, s, side="right") - 1, 0, lens.shape[0] - 1)
        u = (s - cum[i]) / jnp.maximum(lens[i], 1e-9)
        xy = pts[i] + u[:, None] * seg[i]
        theta = jnp.arctan2(seg[i, 1], seg[i, 0])
        clear = jax.vmap(lambda p, tt: true_clearance(world, p, tt))(xy, t)
        hit = clear < radius
        first_hit = jnp.where(jnp.any(hit), jnp.argmax(hit), max_steps)
        done = s >= total - 1e-6
        arrive = jnp.where(jnp.any(done), jnp.argmax(done), max_steps)
        end = jnp.minimum(first_hit, arrive)
        valid = jnp.arange(max_steps) <= end
        w = jnp.concatenate([jnp.zeros(1), jnp.diff(jnp.unwrap(theta)) / dt])
        steps = jnp.minimum(end + 1, max_steps)
        return {"x": xy[:, 0], "y": xy[:, 1], "theta": theta, "v": jnp.where(valid, v, 0.0), "w": w,
                "t": t, "clearance": clear, "valid": valid,
                "reached": (arrive <= first_hit) & (arrive < max_steps),
                "collision": first_hit < max_steps, "steps": steps,
                "length": jnp.sum(jnp.where(valid, v, 0.0)) * dt,
                "min_clear": jnp.min(jnp.where(valid, clear, jnp.inf))}

    return jax.jit(jax.vmap(one, in_axes=(world_axes(layout), 0)))


def run_followers(dwa: Any, world: Any, routes: ctl.Route, max_steps: int, *,
                  devices: int | None = None, device_batch: int | None = None) -> dict[str, Any]:
    """Follow every route (stacked) exactly; NumPy results and (B, T) traces."""
    from ghho_jax.planners.common import episode_device_batch, sharded_call

    layout = world_layout(world)
    fn = _follow_fn(dwa, max_steps, layout)
    rows, shared = split_world(world, layout)
    out, _, _ = sharded_call(("follow", dwa, max_steps, layout),
                             lambda r, w: fn(join_world(r, w, layout), ctl.Route(*r["route"])),
                             {"route": tuple(np.asarray(a) for a in routes), **rows}, shared,
                             devices=devices, device_batch=episode_device_batch(device_batch))
    return {k: np.array(v) for k, v in out.items()}
