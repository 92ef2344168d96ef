"""The DWA local planner (Sec. 3.1 of the paper) and the navigation controller, in JAX.

* :func:`default_config` -- robot profiles ("paper" = Table 9, "qbot2e"), Table 8 weights,
  variant "improved" (sector field + dynamic weighting + target attraction) or "traditional".
* :func:`make_world` -- known map, unknown boxes, moving obstacles (fixed-shape pytree).
* :func:`dwa_step` -- one pure, jit-able DWA step.
* :mod:`ghho_jax.dwa.controller` -- the per-step navigation decision around it (targets,
  progress, recovery, replanning request), used by every runner.
"""
from ghho_jax.dwa.config import DWAConfig, default_config
from ghho_jax.dwa.planner import StepInfo, batched_step, dwa_step, jitted_step
from ghho_jax.dwa.world import World, make_world, stack_obstacles, stack_worlds

__all__ = ["DWAConfig", "default_config", "World", "make_world", "StepInfo", "dwa_step",
           "jitted_step", "batched_step", "stack_worlds", "stack_obstacles"]
