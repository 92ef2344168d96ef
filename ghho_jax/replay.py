"""Replay of DWA decisions along a recorded trajectory: candidates, chosen rollout, sector, terms.

The episodes do not store what the DWA looked at in each step (the candidate rollouts would be
``T x N x K`` points per episode: ~37 KB per step for the QBot 2e profile, 231 samples of 20
steps). Instead, :func:`replay_states` re-runs the DWA step at every *recorded* state of an
episode, in ONE jitted call (no Python loop over the steps):

1. **Sensed mask**, as :func:`ghho_jax.dwa.episode.episode` and the physics controller build it:
   the boxes sensed from the start pose (``sensed0`` plus :func:`ghho_jax.dwa.world.sense` at the
   start), then OR-ed with what is sensed from every recorded pose up to and including the current
   one (``sense`` is a pure function of the pose, so the mask is a cumulative OR of per-pose masks:
   one ``vmap`` and one ``cummax``). The decision taken at recorded state ``i`` senses at pose ``i``
   first, exactly like the next step of the episode did.
2. **Target index** (subgoal ``k``, ``k == n_subgoals`` is the goal): a ``lax.scan`` over the start
   and the recorded poses, with the rule of the backend that produced the trajectory.
   ``rule="episode"`` is the kinematic episode's :func:`ghho_jax.dwa.episode.advance_subgoal`
   (``config.subgoal_switch``: "radius" or "visible"); ``rule="radius"`` is the physics
   controller's (:func:`ghho_jax.fusion_physics._control_fn`: the radius switch only, whatever
   ``subgoal_switch`` says). The sequential part is this cheap index update only.
3. **DWA step**: :func:`ghho_jax.dwa.planner._dwa_step` with ``config.replace(record_candidates=
   True)``, ``jax.vmap``-ed over the recorded states (pose, v, w, t, target, sensed mask).

Row ``i`` of a :class:`Replay` is **the decision the DWA takes at recorded state ``i``** (the state
*after* control step ``i``): its candidates start at pose ``i``, and on a kinematic trajectory its
chosen ``(v, w)`` is the ``(v, w)`` recorded at row ``i + 1`` (the last row's decision was never
executed). On a physics trajectory (``backend`` native / mjx) the states are the ones *read from
the physics* (pose, body-frame speed and yaw rate), which is also what the physics controller gave
the DWA; the replay then shows what DWA decided at each recorded state, and its chosen ``(v, w)``
is the *commanded* ``(v_cmd, w_cmd)`` of row ``i + 1`` (not the measured velocities, which lag).

Agreement (:func:`agreement`, tolerance 1e-4), measured: kinematic ``ghho-dwa`` on ``dynamic-1``
(paper-50, QBot 2e profile, GHHO seed 0): the replayed ``(v, w)`` equals the recorded next-step
``(v, w)`` at 1254 of the 1254 executed steps (100 %); on the small scenario of
``tests/test_record.py`` at 102 of 102 (100 %; the test asserts >= 95 %), and the replayed target
indices equal ``Traces.target``. Native physics, same scenario: 621 of 621 (100 %) against the
commanded ``(v_cmd, w_cmd)``. The inputs are the same float32 values, but the vmapped step is
compiled apart from the episode's ``lax.scan``, so last-bit float differences (and then a
different choice between two near-equal scores) are possible. A wrong target rule shows at once:
a physics run whose controller switched subgoals by ``advance_subgoal`` (a patched
``_control_fn``), replayed with ``rule="radius"``, agreed at 14 % only.

What is drawn as the **sector** (``sector=``):

* ``"chosen"`` (default): the fan of the *chosen* sample's sector term (Eqs. (20)-(23) as
  implemented in :func:`ghho_jax.dwa.costs.sector`): apex the robot, radius ``StepInfo.fan_radius``
  (``min(d_target, sector_max_range)``, Eq. (20)), axis the chosen rollout's end heading
  ``theta_T``, half-angle ``max(|w| tau / 2, sector_min_half_angle)``. The obstacle points inside it
  are what the chosen sample's sector cost sums.
* ``"rays"``: the band the sector rays are cast over once per step (every candidate's fan lies
  inside it): radius ``fan_radius``, axis ``theta + w_c * horizon``, half-angle
  ``config.sector_span``.
* ``"trap"``: the continuity fan of the dynamic weighting (Sec. 3.1.4): radius ``min(d_target,
  trap_max_range)``, axis the current heading (``StepInfo.fan_axis``), half-angle
  ``StepInfo.fan_half_angle``.

(``StepInfo.fan_radius`` belongs to the sector rays, ``fan_axis`` / ``fan_half_angle`` to the
continuity fan: none of the three fans is ``[fan_radius, fan_axis, fan_half_angle]``.) The
traditional DWA (``use_sector=False``) has no sector: ``Replay.sector`` is None.

Cost terms: the chosen sample's **normalised** terms (``StepInfo.terms``: what the score weighs;
comparable in one plot), keyed by name, plus ``score`` (NaN where no sample was admissible and the
braking fallback was taken). ``raw_terms`` holds the raw values (rad, m, m/s ...).

Size (``every``, ``max_candidates``): the candidates are kept at every ``every``-th row only
(rows 0, every, 2 every, ...) and, per kept row, thinned to at most ``max_candidates`` rollouts by
striding the ``n_v x n_w`` sample grid evenly (its corners always kept). The chosen rollout,
the sector and the terms are kept at every row. In a recording (:func:`attach`) a row without
candidates draws none, so with ``every > 1`` the candidate fan blinks: prefer thinning
(``max_candidates``) to ``every``; :func:`auto_thinning` picks both from a budget of points
(default :data:`POINT_BUDGET` = 1e6 rollout points per episode, ~8.5 bytes each in an ``.rrd``:
~9 MB). Within the budget everything is kept; above it the grid is thinned first (to no fewer than
max(24, N/8) rollouts) and only then are rows skipped. Measured: the demo's native-physics
``ghho-dwa`` episode (622 rows, QBot 2e, 231 samples of 21 points) keeps 76 rollouts at every row.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import numpy as np

from ghho_jax.errors import InputError, check_number

RULES = ("episode", "radius")
SECTORS = ("chosen", "rays", "trap")
#: planners whose episodes are a plain DWA run that can be replayed (hho / ghho follow the path
#: without a DWA; ghho-dwa-replan changes its subgoals mid-episode, which the result does not keep)
REPLAYABLE = ("dwa", "ghho-dwa")
#: default budget of candidate points in one episode's recording (~8.5 bytes each in an .rrd)
POINT_BUDGET = 1_000_000
#: replayed episodes are padded to a multiple of this many rows (one compilation for similar lengths)
PAD_ROWS = 128


class Replay(NamedTuple):
    """The DWA decisions at the T recorded states (NumPy; module docstring for the meaning)."""

    v: np.ndarray                    # (T,) chosen linear velocity
    w: np.ndarray                    # (T,) chosen angular velocity
    trajectory: np.ndarray           # (T, K + 1, 3) chosen rollout, from the current pose
    candidates: np.ndarray           # (Tc, Nc, K + 1, 2) rollouts at candidate_rows, from the pose
    candidate_rows: np.ndarray       # (Tc,) rows that carry candidates
    candidate_index: np.ndarray      # (Nc,) which of the N samples were kept (v-major)
    candidate_admissible: np.ndarray  # (Tc, Nc) bool
    sector: np.ndarray | None        # (T, 3) [radius m, axis rad, half-angle rad] or None
    terms: dict                      # name -> (T,) normalised term of the chosen sample
    raw_terms: dict                  # name -> (T,) raw term of the chosen sample
    score: np.ndarray                # (T,) NaN where nothing was admissible
    target: np.ndarray               # (T,) target index the decision aimed at
    sensed: np.ndarray               # (T, U) bool: unknown boxes known at the decision
    dynamic_weighting: np.ndarray    # (T,) bool
    attraction: np.ndarray           # (T,) bool
    n_admissible: np.ndarray         # (T,) int


# --------------------------------------------------------------------------- the jitted replay
@functools.lru_cache(maxsize=32)
def _replay_fn(config: Any, rule: str, every: int, keep: tuple[int, ...], sector: str):
    import jax
    import jax.numpy as jnp
    from jax import lax

    from ghho_jax.dwa.episode import _target, advance_subgoal, aim_target, orbit_guard
    from ghho_jax.dwa.planner import _dwa_step
    from ghho_jax.dwa.world import sense

    cfg = config.replace(record_candidates=True)
    keep_idx = np.asarray(keep, np.int32)

    def fn(world, start, states, t, goal, subgoals, n_sub, sensed0):
        poses = states[:, :3]
        known = sensed0 & world.box_valid
        s_start = sense(world, start[:3], known, cfg.sensor_range, cfg.sensor_fov)
        none = jnp.zeros_like(world.box_valid)
        per_pose = jax.vmap(lambda p: sense(world, p, none, cfg.sensor_range, cfg.sensor_fov))(poses)
        cum = lax.cummax(per_pose.astype(jnp.int32), axis=0) > 0
        sensed = cum | s_start[None, :]                                  # (T, U)

        def advance(k, xs):
            pose, sen = xs
            if rule == "episode":
                k1 = advance_subgoal(cfg, world, pose, sen, subgoals, n_sub, goal, k)
            else:
                d = jnp.sqrt(jnp.sum((_target(subgoals, n_sub, goal, k) - pose[:2]) ** 2))
                k1 = k + ((k < n_sub) & (d < cfg.subgoal_radius)).astype(jnp.int32)
            return k1, k1

        all_poses = jnp.concatenate([start[None, :3], poses], axis=0)
        all_sensed = jnp.concatenate([s_start[None], sensed], axis=0)
        _, ks = lax.scan(advance, jnp.zeros((), jnp.int32), (all_poses, all_sensed))
        k_dec = ks[1:]                     # ks[0]: target of step 0 (from the start pose)
        # the point each decision headed for (the episode's aim_target: target k_dec unless an
        # option aimed elsewhere)
        tgt = jax.vmap(lambda p, sen, k: aim_target(cfg, world, p, sen, subgoals, n_sub, goal, k))(
            poses, sensed, k_dec)

        # the orbit guard's state at each decision, from the angular velocities the robot had
        # at the start and at every earlier decision (the episodes and the physics controllers
        # update it the same way); the start's own decision is not replayed
        def guard(carry, w):
            carry = orbit_guard(cfg, *carry, w)
            return carry, carry[1]

        _, trap_off = lax.scan(guard, (jnp.zeros((), jnp.float32), jnp.zeros((), bool)),
                               jnp.concatenate([start[4:5], states[:, 4]]))
        trap_off = trap_off[1:]
        _, _, info = jax.vmap(lambda st, g, tt, sen, off: _dwa_step(cfg, world, st, g, tt, sen,
                                                                     ~off))(
            states, tgt, t, sensed, trap_off)
        cand = info.candidates[::every][:, keep_idx]                     # (Tc, Nc, K, 2)
        rows = states[::every]
        start_pt = jnp.broadcast_to(rows[:, None, None, :2], cand.shape[:2] + (1, 2))
        cand = jnp.concatenate([start_pt, cand], axis=2)
        traj = info.trajectory
        if cfg.use_sector:
            if sector == "chosen":
                from ghho_jax.dwa.costs import fan_half_angle

                sec = jnp.stack([info.fan_radius, traj[:, -1, 2],
                                 fan_half_angle(info.w, cfg.sector_min_half_angle, cfg.sector_tau)], 1)
            elif sector == "rays":
                sec = jnp.stack([info.fan_radius, states[:, 2] + states[:, 4] * cfg.horizon,
                                 jnp.full_like(info.fan_radius, cfg.sector_span)], 1)
            else:
                d_t = jnp.sqrt(jnp.sum((tgt - states[:, :2]) ** 2, axis=1))
                sec = jnp.stack([jnp.minimum(d_t, cfg.trap_max_range), info.fan_axis,
                                 info.fan_half_angle], 1)
        else:
            sec = None
        return dict(v=info.v, w=info.w, trajectory=traj, candidates=cand,
                    candidate_admissible=info.candidate_admissible[::every][:, keep_idx],
                    sector=sec, terms=info.terms, raw_terms=info.raw_terms, score=info.score,
                    target=k_dec, sensed=sensed, dynamic_weighting=info.dynamic_weighting,
                    attraction=info.attraction, n_admissible=info.n_admissible)

    return jax.jit(fn)


def thinned_index(samples: tuple[int, int], max_candidates: int | None) -> np.ndarray:
    """Indices (v-major) of at most ``max_candidates`` samples of the ``n_v x n_w`` grid, evenly
    strided along both axes with the corners kept (None: all)."""
    nv, nw = samples
    if max_candidates is None or max_candidates >= nv * nw:
        return np.arange(nv * nw)
    max_candidates = int(check_number("max_candidates", max_candidates, integer=True, minimum=1))
    best = (1, 1)
    for a in range(1, nv + 1):          # a v-levels x b w-levels, as many as fit, w first
        b = min(nw, max_candidates // a)
        if b >= 1 and a * b > best[0] * best[1]:
            best = (a, b)
    a, b = best
    iv = np.unique(np.round(np.linspace(0, nv - 1, a)).astype(int))
    iw = np.unique(np.round(np.linspace(0, nw - 1, b)).astype(int))
    return (iv[:, None] * nw + iw[None, :]).reshape(-1)


def auto_thinning(config: Any, n_rows: int, budget: int = POINT_BUDGET) -> tuple[int, int | None]:
    """``(every, max_candidates)`` keeping ``n_rows`` rows of candidates under ``budget`` points:
    thin the sample grid first (down to ~1/8 of it, at least 24 rollouts), then keep every n-th
    row. Within budget: ``(1, None)`` (everything)."""
    budget = int(check_number("budget", budget, integer=True, minimum=1))
    n, k = config.n_samples, config.n_steps + 1
    if n_rows * n * k <= budget:
        return 1, None
    per_row = max(budget // max(n_rows * k, 1), 1)
    floor = min(n, max(24, n // 8))
    if per_row >= floor:
        return 1, int(per_row)
    every = math.ceil(n_rows * floor * k / budget)
    return every, floor


def replay_states(config: Any, world: Any, start: Any, states: Any, t: Any, goal: Any,
                  subgoals: Any = None, n_subgoals: Any = None, *, sensed0: Any = None,
                  rule: str = "episode", every: int = 1, max_candidates: int | None = None,
                  sector: str = "chosen") -> Replay:
    """The DWA decisions at recorded states (module docstring), one jitted ``vmap``.

    ``config`` the episode's :class:`~ghho_jax.dwa.config.DWAConfig`; ``world`` its (unbatched)
    :class:`~ghho_jax.dwa.world.World`; ``start`` (5,) the state at the episode's start; ``states``
    (T, 5) the recorded states ``[x, y, theta, v, w]`` after each step; ``t`` (T,) their times
    (s); ``goal`` (2,); ``subgoals`` (S, 2) with ``n_subgoals`` valid rows (None: goal only);
    ``sensed0`` (U,) bool, boxes known before the start; ``rule`` "episode" (kinematic) or
    "radius" (physics controller); ``every`` / ``max_candidates``: which candidates are kept;
    ``sector`` "chosen", "rays" or "trap"."""
    import jax.numpy as jnp

    from ghho_jax.dwa.config import DWAConfig
    from ghho_jax.dwa.world import World

    if not isinstance(config, DWAConfig):
        raise InputError("config", type(config).__name__, "must be a DWAConfig")
    if not isinstance(world, World) or np.ndim(world.field) != 2:
        raise InputError("world", type(world).__name__, "must be one (unbatched) World")
    if rule not in RULES:
        raise InputError("rule", rule, f"choose from {list(RULES)}")
    if sector not in SECTORS:
        raise InputError("sector", sector, f"choose from {list(SECTORS)}")
    every = int(check_number("every", every, integer=True, minimum=1))
    st = np.asarray(states, np.float32)
    if st.ndim != 2 or st.shape[1] != 5 or len(st) < 1:
        raise InputError("states.shape", st.shape, "must be (T, 5) with T >= 1")
    tt = np.asarray(t, np.float32)
    if tt.shape != (len(st),):
        raise InputError("t.shape", tt.shape, f"must be ({len(st)},)")
    s0 = np.asarray(start, np.float32)
    if s0.shape == (3,):
        s0 = np.concatenate([s0, np.zeros(2, np.float32)])
    if s0.shape != (5,):
        raise InputError("start.shape", s0.shape, "must be (3,) or (5,)")
    for name, arr in (("states", st), ("t", tt), ("start", s0)):
        if not np.all(np.isfinite(arr)):
            raise InputError(name, "NaN/inf", "must be finite")
    if subgoals is None:
        sg, n = np.zeros((1, 2), np.float32), 0
    else:
        sg = np.asarray(subgoals, np.float32).reshape(-1, 2)
        n = len(sg) if n_subgoals is None else int(n_subgoals)
        if len(sg) == 0:
            sg = np.zeros((1, 2), np.float32)
        if not 0 <= n <= len(sg):
            raise InputError("n_subgoals", n, f"must be in [0, {len(sg)}]")
    u = world.box_valid.shape[-1]
    sen0 = np.zeros(u, bool) if sensed0 is None else np.asarray(sensed0, bool).reshape(u)
    keep = thinned_index(config.samples, max_candidates)
    fn = _replay_fn(config, rule, every, tuple(int(i) for i in keep), sector)
    # pad to a multiple of PAD_ROWS (repeating the last state: rows only look back) so that
    # episodes of similar length share one compilation
    n_rows = len(st)
    pad = -n_rows % (PAD_ROWS * every)
    if pad:
        st = np.concatenate([st, np.repeat(st[-1:], pad, axis=0)])
        tt = np.concatenate([tt, np.repeat(tt[-1:], pad)])
    out = fn(world, jnp.asarray(s0), jnp.asarray(st), jnp.asarray(tt),
             jnp.asarray(goal, jnp.float32), jnp.asarray(sg), jnp.asarray(n, jnp.int32),
             jnp.asarray(sen0))
    n_cand = -(-n_rows // every)

    def host(k, v):
        if v is None:
            return None
        if isinstance(v, dict):
            return {kk: np.asarray(vv)[:n_rows] for kk, vv in v.items()}
        return np.asarray(v)[:n_cand if k.startswith("candidate") else n_rows]

    np_ = {k: host(k, v) for k, v in out.items()}
    score = np_["score"].astype(np.float64)
    score[~np.isfinite(score)] = np.nan
    return Replay(v=np_["v"], w=np_["w"], trajectory=np_["trajectory"],
                  candidates=np_["candidates"], candidate_rows=np.arange(0, n_rows, every),
                  candidate_index=keep, candidate_admissible=np_["candidate_admissible"],
                  sector=np_["sector"], terms=np_["terms"], raw_terms=np_["raw_terms"],
                  score=score, target=np_["target"], sensed=np_["sensed"],
                  dynamic_weighting=np_["dynamic_weighting"], attraction=np_["attraction"],
                  n_admissible=np_["n_admissible"])


def agreement(rep: Replay, v_next: Any, w_next: Any, tol: float = 1e-4) -> float:
    """Fraction of the executed decisions (rows 0..T-2) whose chosen ``(v, w)`` equals the
    recorded ``(v, w)`` of the next row (``v_next``/``w_next`` (T,): the recorded velocities of a
    kinematic run, or the commanded ``v_cmd``/``w_cmd`` of a physics run), within ``tol``. NaN
    for a single row."""
    v_next = np.asarray(v_next, np.float64)
    w_next = np.asarray(w_next, np.float64)
    if len(rep.v) < 2:
        return float("nan")
    ok = (np.abs(rep.v[:-1] - v_next[1:]) <= tol) & (np.abs(rep.w[:-1] - w_next[1:]) <= tol)
    return float(np.mean(ok))


# --------------------------------------------------------------------------- NavResult glue
def rule_for(backend: str) -> str:
    """The target rule of a backend's controller: "episode" for the kinematic episodes; for the
    physics backends ``ghho_jax.fusion_physics.SUBGOAL_RULE`` when that module defines it, else
    "radius" (what its ``_control_fn`` does today: the radius switch only, even when
    ``config.subgoal_switch`` is "visible")."""
    if backend == "kinematic":
        return "episode"
    from ghho_jax import fusion_physics

    return getattr(fusion_physics, "SUBGOAL_RULE", "radius")


def replay_result(result: Any, index: int, *, config: Any = None, every: int | None = None,
                  max_candidates: int | None = None, sector: str = "chosen",
                  budget: int = POINT_BUDGET) -> tuple[Replay, np.ndarray]:
    """Replay episode ``index`` of a :class:`ghho_jax.fusion.NavResult` (planners
    :data:`REPLAYABLE`). ``config`` the DWA config the run used (default: the planner's default for
    the scenario; pass the same ``dwa_overrides``); ``every`` None: :func:`auto_thinning` with
    ``budget`` points (``max_candidates`` then too, unless given). Returns ``(replay, valid)``:
    the rows are the episode's valid steps (``valid`` the (T,) mask of the result's traces)."""
    from ghho_jax import fusion

    if result.planner not in REPLAYABLE:
        raise InputError("planner", result.planner, f"replay runs the DWA episodes of "
                         f"{list(REPLAYABLE)}")
    scenarios = result.scenarios or [result.scenario] * len(result.episodes)
    if not 0 <= index < len(scenarios):
        raise InputError("index", index, f"out of range for {len(scenarios)} episodes")
    sc = scenarios[index]
    if config is None:
        config = fusion.dwa_config(sc, result.planner)
    valid = np.asarray(result.traces["valid"][index]).astype(bool)
    if not valid.any():
        raise InputError("index", index, "the episode has no valid step")
    tr = {k: np.asarray(result.traces[k][index])[valid] for k in ("x", "y", "theta", "v", "w", "t")}
    states = np.stack([tr["x"], tr["y"], tr["theta"], tr["v"], tr["w"]], axis=1)
    kp = result.key_points[index]
    if result.planner == "dwa":
        kp = None
    start = fusion._start_pose(sc, kp[0] if kp is not None and len(kp) else None)
    goal = sc.grid_map.to_world(np.asarray(sc.goal, float) + 0.5)
    if kp is not None and len(kp) >= 2:
        subgoals, n_sub = kp[:-1], len(kp) - 1
    else:
        subgoals, n_sub = None, 0
    if every is None:
        every, auto_max = auto_thinning(config, len(states), budget)
        if max_candidates is None:
            max_candidates = auto_max
    world = fusion.world_for(sc)
    rep = replay_states(config, world, start, states, tr["t"], goal, subgoals, n_sub,
                        rule=rule_for(result.backend), every=every,
                        max_candidates=max_candidates, sector=sector)
    return rep, valid


def attach(log: Any, rep: Replay) -> Any:
    """A copy of the :class:`ghho_jax.record.EpisodeLog` ``log`` (one row per replayed row) with
    ``candidates`` (NaN at rows without candidates: the recording draws none there),
    ``chosen_traj``, ``sector`` and ``cost_terms`` (normalised terms and ``score``) filled in."""
    n = log.n_steps
    if len(rep.v) != n:
        raise InputError("replay", len(rep.v), f"has {len(rep.v)} rows, the log {n}")
    cand = np.full((n,) + rep.candidates.shape[1:], np.nan, np.float32)
    cand[rep.candidate_rows] = rep.candidates
    terms = {k: np.asarray(v, np.float64) for k, v in rep.terms.items()}
    terms["score"] = rep.score
    return dataclasses.replace(log, candidates=cand, chosen_traj=rep.trajectory,
                               sector=rep.sector, cost_terms={**log.cost_terms, **terms})


def with_candidates(log: Any, result: Any, index: int, *, config: Any = None,
                    every: int | None = None, max_candidates: int | None = None,
                    sector: str = "chosen", budget: int | None = None) -> Any:
    """``log`` (episode ``index`` of ``result``) with the replayed DWA decisions attached
    (:func:`replay_result`, :func:`attach`; ``budget`` None: :data:`POINT_BUDGET`); returned
    unchanged for planners without a DWA to replay (``hho``, ``ghho``, ``ghho-dwa-replan``)."""
    if result.planner not in REPLAYABLE:
        return log
    rep, _ = replay_result(result, index, config=config, every=every,
                           max_candidates=max_candidates, sector=sector,
                           budget=POINT_BUDGET if budget is None else budget)
    return attach(log, rep)
