"""Replay of an episode's decisions: the same controller run again over the recorded
observations, now keeping what the DWA looked at (candidates, chosen rollout, sector, terms).

The episodes store per-step states only (the candidate rollouts would be ``T x N x K`` points).
The controller is a pure function of its state and of what it observes, so running
:func:`ghho_jax.dwa.controller.control` again in a ``lax.scan`` over the recorded observations --
the start, then the pose, velocity and time after every step -- with the routes the episode
installed at the steps it installed them, reproduces every decision, and with
``record_candidates`` on, its DWA step returns the candidates.

Decision ``i`` is taken at observation ``i`` (the start for ``i = 0``, else the state after step
``i - 1``); its command is the ``(v, w)`` recorded at step ``i`` on a kinematic run and the
commanded ``(v_cmd, w_cmd)`` of step ``i`` on a physics run (:func:`agreement` measures it). The
last observation's decision is the one that ended the episode.

Size: candidates are kept at every ``every``-th decision, thinned to ``max_candidates`` rollouts
by striding the ``n_v x n_w`` grid evenly (corners kept); :func:`auto_thinning` picks both from a
budget of rollout points (:data:`POINT_BUDGET`, ~9 MB of ``.rrd``).
"""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ghho_jax.dwa import controller as ctl
from ghho_jax.errors import InputError, check_number
from ghho_jax.nav import setup

POINT_BUDGET = 1_000_000
PAD_ROWS = 128
REPLAYABLE = ("dwa", "ghho-dwa", "ghho-dwa-replan")


class Replay(NamedTuple):
    """The decisions at the T observations (NumPy)."""

    v: np.ndarray                    # (T,)
    w: np.ndarray                    # (T,)
    target: np.ndarray               # (T, 2) aimed at
    mode: np.ndarray                 # (T,)
    trajectory: np.ndarray           # (T, K + 1, 3) chosen rollout
    candidates: np.ndarray           # (Tc, Nc, K + 1, 2) at candidate_rows
    candidate_rows: np.ndarray       # (Tc,)
    candidate_index: np.ndarray      # (Nc,) samples kept (v-major)
    sector: np.ndarray | None        # (T, 3) radius, axis, half-angle of the chosen sample's fan
    terms: dict                      # name -> (T,) normalised term of the chosen sample
    score: np.ndarray                # (T,) NaN where nothing was admissible
    dynamic_weighting: np.ndarray    # (T,)
    attraction: np.ndarray           # (T,)


def thinned_index(samples: tuple[int, int], max_candidates: int | None) -> np.ndarray:
    """Indices (v-major) of at most ``max_candidates`` samples of the ``n_v x n_w`` grid, evenly
    strided along both axes with the corners kept (None: all)."""
    nv, nw = samples
    if max_candidates is None or max_candidates >= nv * nw:
        return np.arange(nv * nw)
    max_candidates = int(check_number("max_candidates", max_candidates, integer=True, minimum=1))
    best = (1, 1)
    for a in range(1, nv + 1):
        b = min(nw, max_candidates // a)
        if b >= 1 and a * b > best[0] * best[1]:
            best = (a, b)
    a, b = best
    iv = np.unique(np.round(np.linspace(0, nv - 1, a)).astype(int))
    iw = np.unique(np.round(np.linspace(0, nw - 1, b)).astype(int))
    return (iv[:, None] * nw + iw[None, :]).reshape(-1)


def auto_thinning(dwa: Any, n_rows: int, budget: int = POINT_BUDGET) -> tuple[int, int | None]:
    """``(every, max_candidates)`` keeping ``n_rows`` rows under ``budget`` rollout points: thin
    the sample grid first (to ~1/8 of it, at least 24 rollouts), then keep every n-th row."""
    budget = int(check_number("budget", budget, integer=True, minimum=1))
    n, k = dwa.n_samples, dwa.n_steps + 1
    if n_rows * n * k <= budget:
        return 1, None
    per_row = max(budget // max(n_rows * k, 1), 1)
    floor = min(n, max(24, n // 8))
    if per_row >= floor:
        return 1, int(per_row)
    return math.ceil(n_rows * floor * k / budget), floor


@functools.lru_cache(maxsize=16)
def _replay_fn(cfg: ctl.ControllerConfig, every: int, keep: tuple[int, ...]) -> Any:
    from ghho_jax.dwa.costs import fan_half_angle

    rec = dataclasses.replace(cfg, dwa=cfg.dwa.replace(record_candidates=True))
    keep_idx = np.asarray(keep, np.int32)

    def fn(world, routes, which, event, pose, vel, t, state0):
        def body(st, xs):
            k, ev, p, v, tt = xs
            route = ctl.Route(*(a[k] for a in routes))
            fresh = ctl.new_route(rec, st, route, p, tt)
            kept = ctl.keep_route(st, tt)
            st = jax.tree_util.tree_map(lambda a, b, c: jnp.where(ev == 1, a, jnp.where(ev == 2, b, c)),
                                        fresh, kept, st)
            st, cmd, info = ctl.control(rec, world, route, st, p, v, tt)
            return st, (cmd, info)

        _, (cmd, info) = lax.scan(body, state0, (which, event, pose, vel, t))
        step = info.step
        cand = step.candidates[::every][:, keep_idx]
        rows = pose[::every]
        start_pt = jnp.broadcast_to(rows[:, None, None, :2], cand.shape[:2] + (1, 2))
        cand = jnp.concatenate([start_pt, cand], axis=2)
        sec = None
        if rec.dwa.use_sector:
            sec = jnp.stack([step.fan_radius, step.trajectory[:, -1, 2],
                             fan_half_angle(step.w, rec.dwa.sector_min_half_angle,
                                            rec.dwa.sector_tau)], 1)
        return dict(v=cmd[:, 0], w=cmd[:, 1], target=info.target, mode=info.mode,
                    trajectory=step.trajectory, candidates=cand, sector=sec, terms=step.terms,
                    score=step.score, dynamic_weighting=info.dynamic_weighting,
                    attraction=info.attraction)

    return jax.jit(fn)


def observations(result: Any, index: int) -> dict[str, np.ndarray]:
    """What the controller observed before each decision of episode ``index``: the start, then
    the state after every step (T + 1 rows: the last decision is the one that ended it)."""
    sc = result.scenarios[index]
    valid = np.asarray(result.traces["valid"][index]).astype(bool)
    tr = {k: np.asarray(result.traces[k][index])[valid] for k in ("x", "y", "theta", "v", "w", "t")}
    route = result.routes[index]
    start = setup.start_pose(sc, None if route is None or len(route) < 2 else route[1])
    t0 = float(tr["t"][0] - result.config.dt) if len(tr["t"]) else 0.0
    return {"pose": np.concatenate([start[None, :3], np.stack([tr["x"], tr["y"], tr["theta"]], 1)]),
            "vel": np.concatenate([start[None, 3:], np.stack([tr["v"], tr["w"]], 1)]),
            "t": np.concatenate([[t0], tr["t"]]).astype(np.float32)}


def replay(result: Any, index: int, *, every: int | None = None,
           max_candidates: int | None = None, budget: int = POINT_BUDGET) -> Replay:
    """Replay episode ``index`` of a :class:`ghho_jax.nav.navigate.NavResult` (module
    docstring): one row per observation (:func:`observations`)."""
    if result.planner not in REPLAYABLE:
        raise InputError("planner", result.planner, f"replay runs the controller of {list(REPLAYABLE)}")
    if not 0 <= index < len(result.scenarios):
        raise InputError("index", index, f"out of range for {len(result.scenarios)} episodes")
    if result.traces is None:
        raise InputError("result.traces", None, "the run kept no traces (traces=False)")
    if result.routes[index] is None:
        raise InputError("index", index, "the episode never started (no global plan)")
    cfg = result.config
    sc = result.scenarios[index]
    obs = observations(result, index)
    pose, vel, t = obs["pose"], obs["vel"], obs["t"]
    n = len(pose)
    routes = [result.routes[index]]
    which = np.zeros(n, np.int32)
    event = np.zeros(n, np.int32)
    for s, r in result.route_logs[index]:
        if s >= n:
            continue
        if r is None:
            event[s] = 2
        else:
            routes.append(r)
            which[s:] = len(routes) - 1
            event[s] = 1
    size = max(ctl.route_size(len(r)) for r in routes)
    stacked = ctl.stack_routes([ctl.make_route(r, size) for r in routes], size)
    if every is None:
        every, auto_max = auto_thinning(cfg.dwa, n, budget)
        max_candidates = auto_max if max_candidates is None else max_candidates
    every = int(check_number("every", every, integer=True, minimum=1))
    keep = thinned_index(cfg.dwa.samples, max_candidates)
    pad = -n % (PAD_ROWS * every)
    if pad:
        pose = np.concatenate([pose, np.repeat(pose[-1:], pad, 0)])
        vel = np.concatenate([vel, np.repeat(vel[-1:], pad, 0)])
        t = np.concatenate([t, np.repeat(t[-1:], pad)])
        which = np.concatenate([which, np.repeat(which[-1:], pad)])
        event = np.concatenate([event, np.zeros(pad, np.int32)])
    world = setup.world_for(sc)
    first = ctl.Route(*(a[0] for a in stacked))
    state0 = ctl.initial_state(cfg, world, first, obs["pose"][0], obs["t"][0])
    fn = _replay_fn(cfg, every, tuple(int(i) for i in keep))
    out = fn(world, stacked, jnp.asarray(which), jnp.asarray(event), jnp.asarray(pose, jnp.float32),
             jnp.asarray(vel, jnp.float32), jnp.asarray(t), state0)
    n_cand = -(-n // every)
    host = {k: (None if v is None else ({kk: np.asarray(vv)[:n] for kk, vv in v.items()}
                                        if isinstance(v, dict) else np.asarray(v)))
            for k, v in out.items()}
    score = np.asarray(host["score"][:n], np.float64)
    score[~np.isfinite(score)] = np.nan
    return Replay(v=host["v"][:n], w=host["w"][:n], target=host["target"][:n],
                  mode=host["mode"][:n], trajectory=host["trajectory"][:n],
                  candidates=host["candidates"][:n_cand], candidate_rows=np.arange(0, n, every),
                  candidate_index=keep, sector=None if host["sector"] is None else host["sector"][:n],
                  terms=host["terms"], score=score, dynamic_weighting=host["dynamic_weighting"][:n],
                  attraction=host["attraction"][:n])


def agreement(rep: Replay, v_cmd: Any, w_cmd: Any, tol: float = 1e-4) -> float:
    """Fraction of the executed decisions (rows 0..T-1 of T + 1) whose replayed command equals
    the recorded one of that step (the traces' valid ``v``/``w`` of a kinematic run, or
    ``v_cmd``/``w_cmd`` of a physics run) within ``tol``."""
    v_cmd = np.asarray(v_cmd, np.float64)
    w_cmd = np.asarray(w_cmd, np.float64)
    m = min(len(v_cmd), len(rep.v) - 1)
    if m <= 0:
        return float("nan")
    ok = (np.abs(rep.v[:m] - v_cmd[:m]) <= tol) & (np.abs(rep.w[:m] - w_cmd[:m]) <= tol)
    return float(np.mean(ok))


def episode_logs(result: Any, *, candidates: bool = False, budget: int | None = None) -> list[Any]:
    """One :class:`ghho_jax.record.EpisodeLog` per episode that moved (recordings, figures);
    with ``candidates`` the replayed DWA decisions are attached (planners :data:`REPLAYABLE`),
    ``budget`` rollout points shared between the episodes (default :data:`POINT_BUDGET` each)."""
    from ghho_jax.record import episode_log

    logs = []
    moved = [i for i in range(len(result.episodes))
             if result.traces is not None and np.asarray(result.traces["valid"][i]).any()]
    per = POINT_BUDGET if budget is None else max(1, int(budget) // max(len(moved), 1))
    for i in moved:
        log = episode_log(result, i)
        if candidates and result.planner in REPLAYABLE:
            rep = replay(result, i, budget=per)
            log = attach(log, rep)
        logs.append(log)
    return logs


def attach(log: Any, rep: Replay) -> Any:
    """A copy of ``log`` with the replayed candidates (NaN at rows without: none drawn there),
    the chosen rollouts, the sector and the cost terms (normalised, and the score)."""
    n = log.n_steps
    if len(rep.v) != n:
        raise InputError("replay", len(rep.v), f"has {len(rep.v)} rows, the log {n}")
    cand = np.full((n,) + rep.candidates.shape[1:], np.nan, np.float32)
    cand[rep.candidate_rows] = rep.candidates
    terms = {k: np.asarray(v, np.float64) for k, v in rep.terms.items()}
    terms["score"] = rep.score
    return dataclasses.replace(log, candidates=cand, chosen_traj=rep.trajectory, sector=rep.sector,
                               cost_terms={**log.cost_terms, **terms})
