"""Closed loop in physics: a controller at 10 Hz on the simulated state, physics in between.

A *controller* is a pure function ``controller(obs, cstate) -> (action, cstate)`` on a batch:
``obs`` is an :class:`Observation` (pose and velocity read from the physics, time, goal, obstacle
slot centres), ``action`` is ``[B, 2]`` (v, omega) and ``cstate`` whatever the controller carries
(``None`` for a stateless one). :class:`DWAController` wraps :func:`ghho_jax.dwa.dwa_step` (vmapped
over the batch, subgoal switching and the sensed-box mask in ``cstate``);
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


class DWAState(NamedTuple):
    k: Any        # [B] index of the current target (n_subgoals = the goal)
    sensed: Any   # [B, U] bool
    turn: Any     # [B] recent turning (rad), the orbit_guard navigation fix (dwa.episode)
    trap_off: Any  # [B] bool: the dynamic weighting suspended by it


class DWAController:
    """:func:`ghho_jax.dwa.dwa_step` as a batched controller on the physics state.

    The DWA's world is built per scenario: the known map, the scenario's static obstacles as
    unknown boxes (the DWA discovers them with its sensor model) and its moving obstacles with
    the same motion law as the physics slots. ``subgoals`` ([B, S, 2] m, e.g. GHHO key points)
    with ``n_subgoals`` ([B]) are followed in order, then the goal (switch radius
    ``config.subgoal_radius``). The robot state handed to the DWA is the physics pose and the
    physics velocity (v, omega)."""

    def __init__(self, config: Any, scenarios: Sequence[Scenario], subgoals: Any = None,
                 n_subgoals: Any = None, max_obstacles: int | None = None):
        import jax.numpy as jnp

        from ghho_jax.dwa import make_world, stack_worlds

        scenarios = list(scenarios)
        if not scenarios:
            raise InputError("scenarios", scenarios, "need at least one scenario")
        self.config = config
        b = len(scenarios)
        n_obs = max(len(s.obstacles) for s in scenarios)
        n_pad = n_obs if max_obstacles is None else int(max_obstacles)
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
        if subgoals is None:
            subgoals = np.zeros((b, 1, 2))
            n_subgoals = np.zeros(b, np.int32)
        subgoals = np.asarray(subgoals, dtype=np.float32)
        if subgoals.ndim != 3 or subgoals.shape[0] != b or subgoals.shape[2] != 2:
            raise InputError("subgoals.shape", subgoals.shape, f"must be [{b}, S, 2]")
        if n_subgoals is None:
            n_subgoals = np.full(b, subgoals.shape[1], np.int32)
        n_subgoals = np.asarray(n_subgoals, dtype=np.int32).reshape(-1)
        if n_subgoals.shape != (b,) or np.any(n_subgoals < 0) or np.any(
                n_subgoals > subgoals.shape[1]):
            raise InputError("n_subgoals", n_subgoals.tolist(), f"must be [{b}] in [0, S]")
        self.subgoals = jnp.asarray(subgoals)
        self.n_subgoals = jnp.asarray(n_subgoals)
        self.batch = b

    def init(self) -> DWAState:
        import jax.numpy as jnp

        return DWAState(k=jnp.zeros(self.batch, jnp.int32),
                        sensed=jnp.zeros(self.world.box_valid.shape, bool),
                        turn=jnp.zeros(self.batch, jnp.float32),
                        trap_off=jnp.zeros(self.batch, bool))

    def __call__(self, obs: Observation, cstate: DWAState):
        import jax
        import jax.numpy as jnp

        from ghho_jax.dwa.episode import advance_subgoal, aim_target, orbit_guard
        from ghho_jax.dwa.planner import dwa_step
        from ghho_jax.dwa.world import sense

        cfg = self.config

        def one(world, pose, vel, t, goal, subs, n_sub, k, sensed, turn, trap_off):
            pose = pose.astype(jnp.float32)
            sensed = sense(world, pose, sensed, cfg.sensor_range, cfg.sensor_fov)
            # the episode's switching rule (radius, or visible/passed: DWAConfig.subgoal_switch)
            k = advance_subgoal(cfg, world, pose, sensed, subs, n_sub, goal, k)
            robot = jnp.concatenate([pose, vel.astype(jnp.float32)])
            aim = aim_target(cfg, world, pose, sensed, subs, n_sub, goal, k)
            turn, trap_off = orbit_guard(cfg, turn, trap_off, robot[4])
            v, w, _ = dwa_step(cfg, world, robot, aim, t.astype(jnp.float32), sensed, ~trap_off)
            return jnp.stack([v, w]), k, sensed, turn, trap_off

        act, k, sensed, turn, trap_off = jax.vmap(one)(
            self.world, obs.pose, obs.vel, obs.t, obs.goal, self.subgoals, self.n_subgoals,
            cstate.k, cstate.sensed, cstate.turn, cstate.trap_off)
        return act, DWAState(k=k, sensed=sensed, turn=turn, trap_off=trap_off)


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
