"""Traditional and improved DWA local planner (Sec. 3.1 of the paper), vectorised in JAX.

* :func:`default_config` -- robot profiles ("paper" = Table 9, "qbot2e"), Table 8 weights,
  variant "improved" (sector field + dynamic weighting + target attraction) or "traditional".
* :func:`make_world` -- known map, unknown boxes, moving obstacles (fixed-shape pytree).
* :func:`dwa_step` -- one pure, jit-able control step.
* :func:`run_episode` / :func:`run_episodes` -- whole episodes (``lax.scan``), batched by ``vmap``;
  :func:`episode_metrics` turns results and traces into a dict.
"""
from ghho_jax.dwa.config import DWAConfig, default_config
from ghho_jax.dwa.episode import (EpisodeResult, Traces, episode, episode_metrics, run_episode,
                                  run_episodes, stack_worlds)
from ghho_jax.dwa.planner import StepInfo, batched_step, dwa_step, jitted_step
from ghho_jax.dwa.world import World, make_world, stack_obstacles

__all__ = ["DWAConfig", "default_config", "World", "make_world", "StepInfo", "dwa_step",
           "jitted_step", "batched_step", "episode", "run_episode", "run_episodes",
           "stack_worlds", "stack_obstacles", "episode_metrics", "EpisodeResult", "Traces"]
