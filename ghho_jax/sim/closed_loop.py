"""Closed loop in physics: a controller at 10 Hz on the simulated state, physics in between.

A *controller* is a pure function ``controller(obs, cstate) -> (action, cstate)`` on a batch:
``obs`` is an :class:`Observation` (pose and velocity read from the physics, time, goal, obstacle
slot centres), ``action`` is ``[B, 2]`` (v, omega) and ``cstate`` whatever the controller carries
(``None`` for a stateless one). :class:`DWAController` wraps the navigation controller
(:func:`ghho_jax.dwa.controller.control`, vmapped over the batch; its state in ``cstate``);
:func:`go_to_goal_controller` is a plain proportional controller for tests.

* :func:`run_native` - Python loop over control periods; the controller is jitted once and called
  once per period for the whole batch; :class:`~ghho_jax.sim.native.NativeSim` steps the physics.
* :func:`run_mjx` - the whole episode is one ``lax.scan`` of (controller, MJX control period),
  vmapped over environments inside :class:`~ghho_jax.sim.mjx_backend.MjxSim`; compiled once per
  (batch, max_steps).

An environment is *done* when it reached the goal (centre within ``goal_tolerance``), failed
(NaN physics) or collided (when ``stop_on_collision``); a done environment is commanded (0, 0).
"""
from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np

from ghho_jax.errors import InputError, check_number
from ghho_jax.sim.arena import Scenario


class Observation(NamedTuple):
    pose: Any          # [B, 3] x, y, theta (physics)
    vel: Any           # [B, 2] v, omega (physics, body frame)
    t: Any             # [B]
    goal: Any          # [B, 2]
    obstacle_xy: Any   # [B, k, 2]


def observe(state: Any) -> Observation:
    return Observation(state.pose, state.vel, state.t, state.goal, state.obstacle_xy)


@dataclasses.dataclass
class ClosedLoopResult:
    reached: np.ndarray        # [B] bool
    time_to_goal: np.ndarray   # [B] s, NaN when not reached
    collided: np.ndarray       # [B] bool: chassis penetrated an obstacle (physics contact)
    failed: np.ndarray         # [B] bool: physics NaN/divergence
    reason: list               # [B] str: "reached", "collision", "timeout", or the failure
    path_length: np.ndarray    # [B] m driven (sum over control periods)
    steps: int                 # control periods simulated
    poses: np.ndarray | None   # [T, B, 3] pose after each control period (when recorded)
    actions: np.ndarray | None  # [T, B, 2]
    final_pose: np.ndarray     # [B, 3]


# ---------------------------------------------------------------------------------------------
# controllers
# ---------------------------------------------------------------------------------------------
def go_to_goal_controller(k_v: float = 0.8, k_w: float = 2.5, v_max: float = 0.5,
                          w_max: float = 2.0) -> Callable:
    """Proportional go-to-goal (no obstacle avoidance): turn towards the goal, drive when facing
    it. Stateless; works on NumPy or JAX arrays."""

    def controller(obs: Observation, cstate: Any = None):
        import jax.numpy as jnp

        d = obs.goal - obs.pose[:, :2]
        dist = jnp.sqrt(jnp.sum(d * d, axis=-1))
        err = jnp.arctan2(d[:, 1], d[:, 0]) - obs.pose[:, 2]
        err = jnp.mod(err + jnp.pi, 2 * jnp.pi) - jnp.pi
        w = jnp.clip(k_w * err, -w_max, w_max)
        v = jnp.clip(k_v * dist, 0.0, v_max) * jnp.maximum(jnp.cos(err), 0.0) ** 4
        return jnp.stack([v, w], axis=-1), cstate

    return controller


class DWAController:
    """The navigation controller (:func:`ghho_jax.dwa.controller.control`, vmapped) as a batched
    closed-loop controller on the physics state.

    ``config`` a :class:`~ghho_jax.dwa.controller.ControllerConfig`. The DWA's world is built per
    scenario: the known map, the scenario's static obstacles as unknown boxes (discovered by the
    sensor model) and its moving obstacles with the same motion law as the physics slots.
    ``routes`` (one polyline in metres per scenario, start first; default: start -> goal) are
    what the controller follows. ``cstate`` is the batched
    :class:`~ghho_jax.dwa.controller.CtrlState`; no replanning here (``config.replan`` off)."""

    def __init__(self, config: Any, scenarios: Sequence[Scenario], routes: Any = None,
                 max_obstacles: int | None = None):
        from ghho_jax.dwa import controller as ctl
        from ghho_jax.dwa.world import make_world, stack_worlds

        scenarios = list(scenarios)
        if not scenarios:
            raise InputError("scenarios", scenarios, "need at least one scenario")
        if not isinstance(config, ctl.ControllerConfig):
            raise InputError("config", type(config).__name__, "must be a ControllerConfig")
        if config.replan:
            raise InputError("config.replan", True, "the closed loop has no replanner")
        self.config = config
        b = len(scenarios)
        n_obs = max(len(s.obstacles) for s in scenarios)
        n_pad = max(n_obs if max_obstacles is None else int(max_obstacles), 1)
        worlds = []
        for sc in scenarios:
            boxes, moving = [], []
            for o in sc.obstacles:
                hx, hy = o.half_size
                if o.radius is not None:      # disc (moving or not): a moving row, r > 0
                    moving.append([*o.start, *o.end, o.speed, o.radius, 0.0, 0.0, o.phase])
                elif o.speed > 0 and o.start != o.end:
                    moving.append([*o.start, *o.end, o.speed, 0.0, hx, hy, o.phase])
                else:
                    x, y = o.start
                    boxes.append([x - hx, y - hy, x + hx, y + hy])
            worlds.append(make_world(sc.grid_map, np.asarray(boxes).reshape(-1, 4),
                                     np.asarray(moving).reshape(-1, 9), max_unknown=n_pad,
                                     max_moving=n_pad))
        self.world = stack_worlds(worlds)
        if routes is None:
            routes = [np.array([sc.start[:2], sc.goal]) for sc in scenarios]
        if len(routes) != b:
            raise InputError("routes", len(routes), f"need one route per scenario ({b})")
        self.routes = ctl.stack_routes([ctl.make_route(r) for r in routes])
        self.starts = np.array([sc.start for sc in scenarios], np.float32)
        self.batch = b
        self._ctl = ctl

    def init(self) -> Any:
        import jax

        ctl = self._ctl
        return jax.vmap(lambda w, r, p: ctl.initial_state(self.config, w, r, p, 0.0))(
            self.world, self.routes, self.starts)

    def __call__(self, obs: Observation, cstate: Any):
        import jax
        import jax.numpy as jnp

        ctl = self._ctl

        def one(world, route, st, pose, vel, t):
            st, cmd, _ = ctl.control(self.config, world, route, st, pose, vel, t)
            return cmd, st

        act, cstate = jax.vmap(one)(self.world, self.routes, cstate, obs.pose.astype(jnp.float32),
                                    obs.vel.astype(jnp.float32), obs.t.astype(jnp.float32))
        return act, cstate


# ---------------------------------------------------------------------------------------------
# loops
# ---------------------------------------------------------------------------------------------
def _check_loop_args(max_steps: Any, goal_tolerance: Any) -> tuple[int, float]:
    max_steps = int(check_number("max_steps", max_steps, integer=True, positive=True))
    goal_tolerance = float(check_number("goal_tolerance", goal_tolerance, positive=True))
    return max_steps, goal_tolerance


def _reasons(reached, collided, failed, fail_reason) -> list[str]:
    out = []
    for i in range(len(reached)):
        if failed[i]:
            out.append(fail_reason[i] or "physics failure")
        elif reached[i]:
            out.append("reached")
        elif collided[i]:
            out.append("collision")
        else:
            out.append("timeout")
    return out


def run_native(sim: Any, scenarios: Scenario | Sequence[Scenario], controller: Callable,
               cstate: Any = None, *, max_steps: int = 600, goal_tolerance: float = 0.15,
               stop_on_collision: bool = True, record: bool = True) -> ClosedLoopResult:
    """Closed loop with :class:`~ghho_jax.sim.native.NativeSim`: Python loop over control
    periods, one jitted batched controller call per period."""
    import jax
    import jax.numpy as jnp

    max_steps, goal_tolerance = _check_loop_args(max_steps, goal_tolerance)
    state = sim.reset(scenarios)
    b = state.batch
    ctrl = jax.jit(controller)
    reached = np.zeros(b, bool)
    t_goal = np.full(b, np.nan)
    length = np.zeros(b)
    poses, actions = [], []
    steps = 0
    for _ in range(max_steps):
        dist = np.linalg.norm(state.pose[:, :2] - state.goal, axis=-1)
        newly = (~reached) & (dist < goal_tolerance) & (~state.failed)
        t_goal[newly] = state.t[newly]
        reached |= newly
        done = reached | state.failed | (state.ever_collided if stop_on_collision else False)
        if np.all(done):
            break
        obs = Observation(*(jnp.asarray(a, jnp.float32) for a in
                            (state.pose, state.vel, state.t, state.goal, state.obstacle_xy)))
        act, cstate = ctrl(obs, cstate)
        act = np.where(done[:, None], 0.0, np.asarray(act, dtype=float))
        prev = state.pose[:, :2]
        state = sim.step(state, act)
        length += np.where(done, 0.0, np.linalg.norm(state.pose[:, :2] - prev, axis=-1))
        steps += 1
        if record:
            poses.append(state.pose.copy())
            actions.append(act)
    dist = np.linalg.norm(state.pose[:, :2] - state.goal, axis=-1)
    newly = (~reached) & (dist < goal_tolerance) & (~state.failed)
    t_goal[newly] = state.t[newly]
    reached |= newly
    return ClosedLoopResult(
        reached=reached, time_to_goal=t_goal, collided=state.ever_collided.copy(),
        failed=state.failed.copy(),
        reason=_reasons(reached, state.ever_collided, state.failed, state.reason),
        path_length=length, steps=steps,
        poses=np.asarray(poses) if record and poses else None,
        actions=np.asarray(actions) if record and actions else None,
        final_pose=state.pose.copy())


def mjx_episode_fn(sim: Any, controller: Callable, max_steps: int, goal_tolerance: float,
                   stop_on_collision: bool = True) -> Callable:
    """Pure episode ``(state, cstate) -> (final carry, (poses [T, B, 3], actions [T, B, 2]))``
    as one ``lax.scan``; jit it (``run_mjx`` does)."""
    import jax
    import jax.numpy as jnp

    def body(carry, _):
        state, cstate, reached, t_goal, length = carry
        dist = jnp.sqrt(jnp.sum((state.pose[:, :2] - state.goal) ** 2, axis=-1))
        newly = (~reached) & (dist < goal_tolerance) & (~state.failed)
        t_goal = jnp.where(newly, state.t, t_goal)
        reached = reached | newly
        done = reached | state.failed
        if stop_on_collision:
            done = done | state.ever_collided
        act, cstate = controller(observe(state), cstate)
        act = jnp.where(done[:, None], 0.0, act.astype(jnp.float32))
        new = sim.step_batch(state, act)
        step_len = jnp.sqrt(jnp.sum((new.pose[:, :2] - state.pose[:, :2]) ** 2, axis=-1))
        length = length + jnp.where(done, 0.0, step_len)
        return (new, cstate, reached, t_goal, length), (new.pose, act)

    def episode(state, cstate):
        b = state.pose.shape[0]
        carry = (state, cstate, jnp.zeros(b, bool), jnp.full(b, jnp.nan, jnp.float32),
                 jnp.zeros(b, jnp.float32))
        return jax.lax.scan(body, carry, None, length=max_steps)

    return episode


def run_mjx(sim: Any, scenarios: Scenario | Sequence[Scenario], controller: Callable,
            cstate: Any = None, *, max_steps: int = 600, goal_tolerance: float = 0.15,
            stop_on_collision: bool = True, record: bool = True) -> ClosedLoopResult:
    """Closed loop with :class:`~ghho_jax.sim.mjx_backend.MjxSim`: one jitted ``lax.scan``."""
    import jax

    max_steps, goal_tolerance = _check_loop_args(max_steps, goal_tolerance)
    state = sim.reset(scenarios)
    fn = jax.jit(mjx_episode_fn(sim, controller, max_steps, goal_tolerance, stop_on_collision))
    (final, _, reached, t_goal, length), (poses, acts) = fn(state, cstate)
    jax.block_until_ready(final.pose)
    final_pose = np.asarray(final.pose, dtype=float)
    goal = np.asarray(final.goal, dtype=float)
    reached = np.asarray(reached)
    t_goal = np.asarray(t_goal, dtype=float)
    failed = np.asarray(final.failed)
    dist = np.linalg.norm(final_pose[:, :2] - goal, axis=-1)
    newly = (~reached) & (dist < goal_tolerance) & (~failed)
    t_goal = np.where(newly, np.asarray(final.t, dtype=float), t_goal)
    reached = reached | newly
    collided = np.asarray(final.ever_collided)
    return ClosedLoopResult(
        reached=reached, time_to_goal=t_goal, collided=collided, failed=failed,
        reason=_reasons(reached, collided, failed, final.reason),
        path_length=np.asarray(length, dtype=float), steps=max_steps,
        poses=np.asarray(poses, dtype=float) if record else None,
        actions=np.asarray(acts, dtype=float) if record else None, final_pose=final_pose)


def run(sim: Any, scenarios: Scenario | Sequence[Scenario], controller: Callable,
        cstate: Any = None, **kwargs: Any) -> ClosedLoopResult:
    """:func:`run_native` or :func:`run_mjx` by ``sim.name``."""
    if getattr(sim, "name", None) == "native":
        return run_native(sim, scenarios, controller, cstate, **kwargs)
    if getattr(sim, "name", None) == "mjx":
        return run_mjx(sim, scenarios, controller, cstate, **kwargs)
    raise InputError("sim", type(sim).__name__, "must be a NativeSim or MjxSim")
