"""Rerun recordings (``.rrd``) of DWA / GHHO-DWA episodes, written without a viewer.

The input is :class:`EpisodeLog`, a plain backend-neutral dataclass of NumPy arrays in **metres**
(world coordinates ``origin + grid * resolution``); :func:`episode_log` fills one from a
navigation result (any backend). :func:`record_episode` writes one
episode, :func:`record_batch` several into one recording (one subtree ``/episodes/<i>`` each).

Entity tree of one episode (``<p>`` is empty for :func:`record_episode`, ``/episodes/<i>`` in a
batch); ``static`` entities have no timeline, the rest are on ``step`` (sequence, 0..T-1) and
``sim_time`` (duration, seconds = ``EpisodeLog.t``), one row per step:

* ``<p>/world/map`` (static): the known occupancy grid as an RGB ``rr.Image`` (known obstacles
  dark, free white) with an ``rr.Transform3D`` (translation = origin, scale = resolution) so that
  pixel (x, y) covers the world square of cell (x, y). (``rr.GridMap`` exists in 0.41, but it is
  a 3-D scene primitive; an image keeps everything in one 2-D view.) Image row 0 is grid row 0, so
  the 2-D view (y down) shows the scene mirrored top-to-bottom against the matplotlib figures,
  consistently for every entity.
* ``<p>/world/unknown`` (static): unknown obstacles, ``rr.Boxes2D`` (orange).
* ``<p>/world/global_path``, ``<p>/world/key_points``, ``<p>/world/start``, ``<p>/world/goal``
  (static, where given): ``rr.LineStrips2D`` / ``rr.Points2D``.
* ``<p>/world/trajectory`` (static): the whole driven path (thin blue line).
* ``<p>/world/robot/footprint``: a circle of ``robot_radius`` (one line strip per step);
  ``<p>/world/robot/heading``: an ``rr.Arrows2D`` along theta.
* ``<p>/world/dwa/candidates`` (C strips per step), ``<p>/world/dwa/chosen`` (1 strip per step),
  ``<p>/world/dwa/sector`` (the fan: centre, arc, centre; 1 strip per step), where given.
* ``<p>/world/moving``: the moving discs, ``rr.Points2D`` with their radii (M per step).
* ``<p>/plots/v``, ``<p>/plots/w``, ``<p>/plots/theta``, ``<p>/plots/clearance`` (where given),
  ``<p>/plots/cost/<name>`` for each cost term: ``rr.Scalars`` (T rows each).
* ``<p>/metrics`` (static, where ``metrics`` is not empty): an ``rr.TextDocument`` (Markdown).

Every time-varying entity is sent with ``rr.send_columns`` (whole episode in one call, the
per-step batches of line strips / points through ``.partition``); there is no per-step Python
loop. A blueprint is saved with the recording (the 2-D map view beside the time-series views,
one tab per episode for a batch).

``rerun`` is imported lazily: the rest of the package (and :class:`EpisodeLog`) works without it;
the record functions raise an ``ImportError`` that says how to install it.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ghho_jax.errors import InputError
from ghho_jax.maps.gridmap import GridMap

RERUN_HINT = ("ghho_jax.record needs the Rerun SDK 0.41 (pip install 'rerun-sdk==0.41.*'); "
              "the rest of ghho_jax works without it")
APPLICATION_ID = "ghho_dwa"
FAN_POINTS = 24          # points on the arc of the sector fan
CIRCLE_POINTS = 33       # points of the footprint circle (closed)

# colours (RGBA)
C_UNKNOWN = (255, 140, 0, 200)
C_PATH = (220, 30, 30, 255)
C_KEY = (150, 0, 150, 255)
C_START = (0, 170, 0, 255)
C_GOAL = (220, 0, 0, 255)
C_TRAJ = (30, 90, 230, 160)
C_ROBOT = (30, 90, 230, 255)
C_CAND = (140, 140, 140, 90)
C_CHOSEN = (0, 190, 80, 255)
C_SECTOR = (230, 190, 0, 220)
C_MOVING = (140, 60, 200, 200)


# --------------------------------------------------------------------------- the contract
def _float_array(field: str, value: Any, ndim: int, last: int | None = None,
                 allow_nan: bool = False) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(field, value, "must be numbers") from None
    if arr.ndim != ndim or (last is not None and arr.shape[-1] != last):
        want = "(" + ", ".join(["n"] * (ndim - 1) + [str(last) if last else "n"]) + ")"
        raise InputError(f"{field}.shape", arr.shape, f"must be {want}")
    if not allow_nan and not np.all(np.isfinite(arr)):
        raise InputError(field, "NaN/inf", "must be finite")
    return arr


@dataclasses.dataclass(kw_only=True, eq=False)
class EpisodeLog:
    """One episode, backend-neutral, all in metres / radians / seconds (validated on creation).

    Required: ``grid_map`` (the *known* map), ``t`` (T,), ``pose`` (T, 3) x, y, theta, ``v`` (T,),
    ``w`` (T,). Optional (``None`` = absent, not recorded/plotted):
    ``unknown_boxes_m`` (k, 4) [xmin, ymin, xmax, ymax]; ``global_path_m`` (N, 2);
    ``key_points_m`` (K, 2); ``clearance`` (T,) m; ``cost_terms`` name -> (T,);
    ``chosen_traj`` (T, H, 2) (a trailing theta column, (T, H, 3), is dropped);
    ``candidates`` (T, C, H, 2) (NaN rows allowed, e.g. padding: they are dropped per step);
    ``sector`` (T, 3) [radius m, axis rad, half-angle rad]; ``moving_xy`` (T, M, 2) with
    ``moving_radius`` (M,); ``goal_m`` (2,) (default: the end of the global path);
    ``robot_radius`` m; ``name``; ``metrics`` (JSON-able dict).
    """

    grid_map: GridMap
    t: Any
    pose: Any
    v: Any
    w: Any
    unknown_boxes_m: Any = None
    global_path_m: Any = None
    key_points_m: Any = None
    clearance: Any = None
    cost_terms: dict = dataclasses.field(default_factory=dict)
    chosen_traj: Any = None
    candidates: Any = None
    sector: Any = None
    moving_xy: Any = None
    moving_radius: Any = None
    goal_m: Any = None
    robot_radius: float = 0.3
    name: str = ""
    metrics: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.grid_map, GridMap):
            raise InputError("grid_map", type(self.grid_map).__name__, "must be a GridMap")
        t = _float_array("t", self.t, 1)
        n = len(t)
        if n < 1:
            raise InputError("t.shape", t.shape, "needs at least one step")
        if n > 1 and np.any(np.diff(t) < 0):
            raise InputError("t", t[:5].tolist(), "must be non-decreasing")
        self.t = t
        pose = _float_array("pose", self.pose, 2, 3)
        if len(pose) != n:
            raise InputError("pose.shape", pose.shape, f"must be ({n}, 3) like t")
        self.pose = pose
        for name in ("v", "w", "clearance"):
            val = getattr(self, name)
            if val is None and name == "clearance":
                continue
            arr = _float_array(name, val, 1)
            if arr.shape != (n,):
                raise InputError(f"{name}.shape", arr.shape, f"must be ({n},) like t")
            setattr(self, name, arr)
        if self.unknown_boxes_m is None:
            boxes = np.zeros((0, 4))
        else:
            boxes = _float_array("unknown_boxes_m", np.reshape(self.unknown_boxes_m, (-1, 4))
                                 if np.size(self.unknown_boxes_m) == 0 else self.unknown_boxes_m,
                                 2, 4)
            if len(boxes) and np.any(boxes[:, 2:] <= boxes[:, :2]):
                raise InputError("unknown_boxes_m", boxes.tolist(),
                                 "each box needs xmin < xmax and ymin < ymax")
        self.unknown_boxes_m = boxes
        for name in ("global_path_m", "key_points_m"):
            val = getattr(self, name)
            if val is not None:
                arr = _float_array(name, val, 2, 2)
                setattr(self, name, arr if len(arr) else None)
        if not isinstance(self.cost_terms, Mapping):
            raise InputError("cost_terms", type(self.cost_terms).__name__,
                             "must be a dict name -> (T,) array")
        terms = {}
        for key, val in self.cost_terms.items():
            if not isinstance(key, str) or not key or "/" in key:
                raise InputError("cost_terms", key, "names must be non-empty strings without '/'")
            arr = _float_array(f"cost_terms[{key!r}]", val, 1, allow_nan=True)
            if arr.shape != (n,):
                raise InputError(f"cost_terms[{key!r}].shape", arr.shape, f"must be ({n},)")
            terms[key] = arr
        self.cost_terms = terms
        if self.chosen_traj is not None:
            ct = _float_array("chosen_traj", self.chosen_traj, 3, allow_nan=True)
            if ct.shape[0] != n or ct.shape[2] not in (2, 3) or ct.shape[1] < 1:
                raise InputError("chosen_traj.shape", ct.shape, f"must be ({n}, H, 2)")
            self.chosen_traj = ct[..., :2]
        if self.candidates is not None:
            cd = _float_array("candidates", self.candidates, 4, 2, allow_nan=True)
            if cd.shape[0] != n or cd.shape[1] < 1 or cd.shape[2] < 1:
                raise InputError("candidates.shape", cd.shape, f"must be ({n}, C, H, 2)")
            self.candidates = cd
        if self.sector is not None:
            sec = _float_array("sector", self.sector, 2, 3)
            if sec.shape[0] != n:
                raise InputError("sector.shape", sec.shape, f"must be ({n}, 3)")
            if np.any(sec[:, 0] < 0) or np.any(sec[:, 2] < 0):
                raise InputError("sector", sec[:3].tolist(), "radius and half-angle must be >= 0")
            self.sector = sec
        if (self.moving_xy is None) != (self.moving_radius is None):
            raise InputError("moving_radius", self.moving_radius,
                             "moving_xy and moving_radius go together (both or neither)")
        if self.moving_xy is not None:
            mx = _float_array("moving_xy", self.moving_xy, 3, 2)
            mr = _float_array("moving_radius", self.moving_radius, 1)
            if mx.shape[0] != n or mx.shape[1] != len(mr):
                raise InputError("moving_xy.shape", mx.shape,
                                 f"must be ({n}, M, 2) with M = len(moving_radius) = {len(mr)}")
            if np.any(mr <= 0):
                raise InputError("moving_radius", mr.tolist(), "must be > 0")
            if mx.shape[1] == 0:
                mx, mr = None, None
            self.moving_xy, self.moving_radius = mx, mr
        if self.goal_m is not None:
            g = _float_array("goal_m", self.goal_m, 1)
            if g.shape != (2,):
                raise InputError("goal_m.shape", g.shape, "must be (2,)")
            self.goal_m = g
        r = self.robot_radius
        if isinstance(r, bool) or not isinstance(r, (int, float, np.floating, np.integer)) \
                or not math.isfinite(float(r)) or float(r) <= 0:
            raise InputError("robot_radius", r, "must be a number > 0 (metres)")
        self.robot_radius = float(r)
        self.name = str(self.name)
        if not isinstance(self.metrics, Mapping):
            raise InputError("metrics", type(self.metrics).__name__, "must be a dict")
        self.metrics = dict(self.metrics)

    # ------------------------------------------------------------------ conveniences
    @property
    def n_steps(self) -> int:
        return int(len(self.t))

    @property
    def start_m(self) -> np.ndarray:
        return self.pose[0, :2].copy()

    @property
    def goal(self) -> np.ndarray | None:
        """``goal_m`` if given, else the end of the global path, else None."""
        if self.goal_m is not None:
            return self.goal_m
        if self.global_path_m is not None:
            return self.global_path_m[-1]
        return None


def episode_log(result: Any, index: int) -> EpisodeLog:
    """The :class:`EpisodeLog` of episode ``index`` of a :class:`ghho_jax.nav.navigate.NavResult`:
    one row per observation, the start first, then the state after every step (the rows the
    replay's decisions are taken at); unknown boxes and moving discs from the scenario, the global
    path and the route's key points, the episode's row as ``metrics``."""
    import jax
    import jax.numpy as jnp

    from ghho_jax.dwa.world import moving_state
    from ghho_jax.nav import setup

    n_ep = len(result.scenarios)
    if not isinstance(index, (int, np.integer)) or not 0 <= index < n_ep:
        raise InputError("index", index, f"an episode index in [0, {n_ep})")
    sc = result.scenarios[index]
    gm = sc.grid_map
    tr = result.traces
    if tr is None:
        raise InputError("result.traces", None, "the run kept no traces (traces=False)")
    valid = np.asarray(tr["valid"][index]).astype(bool)
    if not valid.any():
        raise InputError("index", index, "the episode has no valid step")
    route = result.routes[index]
    start = setup.start_pose(sc, None if route is None or len(route) < 2 else route[1])
    sel = lambda k: np.asarray(tr[k][index])[valid].astype(np.float64)  # noqa: E731
    t = np.concatenate([[sel("t")[0] - result.config.dt], sel("t")])
    pose = np.concatenate([start[None, :3], np.stack([sel("x"), sel("y"), sel("theta")], 1)])
    v = np.concatenate([[0.0], sel("v")])
    w = np.concatenate([[0.0], sel("w")])
    world = setup.world_for(sc)
    clearance = None
    if "clearance" in tr:
        from ghho_jax.dwa.world import true_clearance

        c0 = float(jax.jit(true_clearance)(world, jnp.asarray(start[:2]), jnp.float32(t[0])))
        clearance = np.concatenate([[c0], sel("clearance")])
    boxes = np.asarray(world.boxes)[np.asarray(world.box_valid)]
    mv = np.asarray(world.moving)[np.asarray(world.moving_valid)]
    moving_xy = moving_r = None
    if len(mv):
        sub = world._replace(moving=jnp.asarray(mv, jnp.float32))
        moving_xy = np.asarray(jax.vmap(lambda tt: moving_state(sub, tt)[0])(jnp.asarray(t, jnp.float32)),
                               np.float64)
        moving_r = mv[:, 5] + np.hypot(mv[:, 6], mv[:, 7])
    path = result.global_paths[index]
    row = result.episodes[index]
    return EpisodeLog(grid_map=gm, t=t, pose=pose, v=v, w=w, clearance=clearance,
                      unknown_boxes_m=boxes, global_path_m=None if path is None else gm.to_world(path),
                      key_points_m=None if route is None or result.planner == "dwa" else route[1:],
                      moving_xy=moving_xy, moving_radius=moving_r,
                      goal_m=setup.cell_centre(gm, sc.goal), robot_radius=result.config.radius,
                      name=f"{sc.name}/{result.planner}/seed{row['seed']}",
                      metrics={k: v for k, v in row.items() if not isinstance(v, (list, dict))})


# --------------------------------------------------------------------------- rerun plumbing
def _rerun() -> tuple[Any, Any]:
    try:
        import rerun as rr
        import rerun.blueprint as rrb
    except ImportError as err:
        raise ImportError(f"{RERUN_HINT} ({err})") from err
    return rr, rrb


def _check_out_path(path: Any) -> pathlib.Path:
    if not isinstance(path, (str, os.PathLike)) or str(path) == "":
        raise InputError("path", path, "must be a file path ending in .rrd")
    p = pathlib.Path(path)
    if p.suffix != ".rrd":
        raise InputError("path", str(p), "must end in .rrd")
    if p.is_dir():
        raise InputError("path", str(p), "is a directory")
    parent = p.parent if str(p.parent) else pathlib.Path(".")
    if not parent.is_dir():
        why = "is not a directory" if parent.exists() else "does not exist"
        raise InputError("path", str(p), f"parent {str(parent)!r} {why}")
    try:
        with open(p, "ab"):
            pass
    except OSError as err:
        raise InputError("path", str(p), f"cannot be written ({err.strerror or err})") from None
    return p


def _fan(sector: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(T, FAN_POINTS + 2, 2): centre, the arc from axis - half to axis + half, centre."""
    r, axis, half = sector[:, 0:1], sector[:, 1:2], sector[:, 2:3]
    s = np.linspace(-1.0, 1.0, FAN_POINTS)[None, :]
    ang = axis + half * s
    arc = xy[:, None, :] + r[..., None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    c = xy[:, None, :]
    return np.concatenate([c, arc, c], axis=1)


def _circles(xy: np.ndarray, radius: float) -> np.ndarray:
    a = np.linspace(0.0, 2 * math.pi, CIRCLE_POINTS)
    ring = radius * np.stack([np.cos(a), np.sin(a)], axis=-1)
    return xy[:, None, :] + ring[None]


def _strip_columns(rr: Any, strips: np.ndarray, color: tuple, width: float) -> tuple[Any, list]:
    """(T, S, H, 2) -> LineStrips2D columns partitioned S' per step (strips with NaN dropped,
    NaN points inside a strip dropped)."""
    t, s = strips.shape[:2]
    flat = strips.reshape(t * s, strips.shape[2], 2)
    ok_pts = np.all(np.isfinite(flat), axis=-1)
    keep = ok_pts.sum(axis=1) >= 2
    if np.all(ok_pts[keep]):
        data: Any = flat[keep]
    else:
        data = [f[m] for f, m in zip(flat[keep], ok_pts[keep])]
    lengths = keep.reshape(t, s).sum(axis=1)
    n = int(lengths.sum())
    cols = rr.LineStrips2D.columns(strips=data, colors=[color] * n, radii=[width] * n)
    return cols.partition(lengths), lengths.tolist()


def _markdown_metrics(log: EpisodeLog) -> str:
    lines = [f"# {log.name or 'episode'}", "", "| metric | value |", "|---|---|"]
    for k, v in log.metrics.items():
        if isinstance(v, float):
            v = f"{v:.4g}"
        elif not isinstance(v, (int, str, bool, type(None))):
            v = json.dumps(v, default=str)
        lines.append(f"| {k} | {v} |")
    return "\n".join(lines)


def _log_episode(rr: Any, rec: Any, log: EpisodeLog, prefix: str) -> None:
    gm = log.grid_map
    world = f"{prefix}/world"
    plots = f"{prefix}/plots"
    res = gm.resolution
    ox, oy = gm.origin
    img = np.where(gm.occupancy[..., None], np.uint8(40), np.uint8(255)).repeat(3, axis=-1)
    rec.log(f"{world}/map", rr.Transform3D(translation=[ox, oy, 0.0], scale=[res, res, 1.0]),
            rr.Image(img), static=True)
    b = log.unknown_boxes_m
    if len(b):
        rec.log(f"{world}/unknown", rr.Boxes2D(mins=b[:, :2], sizes=b[:, 2:] - b[:, :2],
                                               colors=C_UNKNOWN, radii=0.02 * res), static=True)
    lw = 0.04 * max(res, log.robot_radius)
    if log.global_path_m is not None:
        rec.log(f"{world}/global_path",
                rr.LineStrips2D([log.global_path_m], colors=C_PATH, radii=lw), static=True)
    if log.key_points_m is not None:
        rec.log(f"{world}/key_points",
                rr.Points2D(log.key_points_m, colors=C_KEY, radii=2.5 * lw), static=True)
    rec.log(f"{world}/start", rr.Points2D([log.start_m], colors=C_START, radii=4 * lw,
                                          labels=["start"]), static=True)
    if log.goal is not None:
        rec.log(f"{world}/goal", rr.Points2D([log.goal], colors=C_GOAL, radii=4 * lw,
                                             labels=["goal"]), static=True)
    xy = log.pose[:, :2]
    if len(xy) > 1:
        rec.log(f"{world}/trajectory", rr.LineStrips2D([xy], colors=C_TRAJ, radii=0.6 * lw),
                static=True)

    T = log.n_steps
    idx = [rr.TimeColumn("step", sequence=np.arange(T)),
           rr.TimeColumn("sim_time", duration=log.t)]
    rec.send_columns(f"{world}/robot/footprint", indexes=idx,
                     columns=rr.LineStrips2D.columns(strips=_circles(xy, log.robot_radius),
                                                     colors=[C_ROBOT] * T, radii=[lw] * T))
    head = 2.0 * log.robot_radius * np.stack([np.cos(log.pose[:, 2]), np.sin(log.pose[:, 2])], 1)
    rec.send_columns(f"{world}/robot/heading", indexes=idx,
                     columns=rr.Arrows2D.columns(origins=xy, vectors=head,
                                                 colors=[C_ROBOT] * T, radii=[lw] * T))
    if log.candidates is not None:
        cols, _ = _strip_columns(rr, log.candidates, C_CAND, 0.4 * lw)
        rec.send_columns(f"{world}/dwa/candidates", indexes=idx, columns=cols)
    if log.chosen_traj is not None:
        cols, _ = _strip_columns(rr, log.chosen_traj[:, None], C_CHOSEN, lw)
        rec.send_columns(f"{world}/dwa/chosen", indexes=idx, columns=cols)
    if log.sector is not None:
        rec.send_columns(f"{world}/dwa/sector", indexes=idx,
                         columns=rr.LineStrips2D.columns(strips=_fan(log.sector, xy),
                                                         colors=[C_SECTOR] * T, radii=[lw] * T))
    if log.moving_xy is not None:
        m = log.moving_xy.shape[1]
        cols = rr.Points2D.columns(positions=log.moving_xy.reshape(T * m, 2),
                                   radii=np.tile(log.moving_radius, T),
                                   colors=[C_MOVING] * (T * m))
        rec.send_columns(f"{world}/moving", indexes=idx, columns=cols.partition([m] * T))

    series = {"v": (log.v, "v (m/s)", (30, 90, 230)), "w": (log.w, "ω (rad/s)", (230, 120, 0)),
              "theta": (log.pose[:, 2], "θ (rad)", (0, 150, 60))}
    if log.clearance is not None:
        series["clearance"] = (log.clearance, "clearance (m)", (150, 0, 150))
    for key, val in log.cost_terms.items():
        series[f"cost/{key}"] = (val, key, None)
    for key, (val, label, color) in series.items():
        ent = f"{plots}/{key}"
        style = rr.SeriesLines(names=label) if color is None else \
            rr.SeriesLines(names=label, colors=[color])
        rec.log(ent, style, static=True)
        rec.send_columns(ent, indexes=idx, columns=rr.Scalars.columns(scalars=val))
    if log.metrics:
        rec.log(f"{prefix}/metrics", rr.TextDocument(_markdown_metrics(log),
                                                     media_type=rr.MediaType.MARKDOWN), static=True)


def _episode_layout(rrb: Any, log: EpisodeLog, prefix: str, name: str) -> Any:
    world = f"{prefix}/world"
    plots = f"{prefix}/plots"
    ts = [rrb.TimeSeriesView(origin=f"{plots}/v", name="v (m/s)"),
          rrb.TimeSeriesView(origin=f"{plots}/w", name="ω (rad/s)"),
          rrb.TimeSeriesView(origin=f"{plots}/theta", name="θ (rad)")]
    if log.clearance is not None:
        ts.append(rrb.TimeSeriesView(origin=f"{plots}/clearance", name="clearance (m)"))
    if log.cost_terms:
        ts.append(rrb.TimeSeriesView(origin=f"{plots}/cost", name="cost terms"))
    left: Any = rrb.Spatial2DView(origin=world, name=f"map {name}".strip())
    if log.metrics:
        left = rrb.Vertical(left, rrb.TextDocumentView(origin=f"{prefix}/metrics", name="metrics"),
                            row_shares=[4, 1])
    return rrb.Horizontal(left, rrb.Vertical(*ts), column_shares=[3, 2], name=name or "episode")


def _write(logs: Sequence[EpisodeLog], path: Any, prefixes: list[str], app_id: str) -> pathlib.Path:
    rr, rrb = _rerun()
    p = _check_out_path(path)
    names = [log.name or (f"episode {i}" if pre else "episode")
             for i, (log, pre) in enumerate(zip(logs, prefixes))]
    layouts = [_episode_layout(rrb, log, pre, nm) for log, pre, nm in zip(logs, prefixes, names)]
    body = layouts[0] if len(layouts) == 1 and not prefixes[0] else rrb.Tabs(*layouts)
    blueprint = rrb.Blueprint(body, rrb.TimePanel(timeline="sim_time"), collapse_panels=False)
    rec = rr.RecordingStream(app_id, make_default=False, make_thread_default=False)
    try:
        rec.save(str(p), default_blueprint=blueprint)
        for log, pre in zip(logs, prefixes):
            _log_episode(rr, rec, log, pre)
        rec.flush()
    except Exception as err:
        if isinstance(err, OSError):
            raise InputError("path", str(p), f"cannot be written ({err})") from None
        raise
    finally:
        rec.disconnect()
    return p


def record_episode(log: EpisodeLog, path: Any, *, application_id: str = APPLICATION_ID
                   ) -> pathlib.Path:
    """Write one episode to the ``.rrd`` file ``path`` (entity tree in the module docstring, at
    the root). Returns the path."""
    if not isinstance(log, EpisodeLog):
        raise InputError("log", type(log).__name__, "must be an EpisodeLog")
    return _write([log], path, [""], application_id)


def record_batch(logs: Sequence[EpisodeLog], path: Any, *, application_id: str = APPLICATION_ID
                 ) -> pathlib.Path:
    """Write several episodes into one recording: episode ``i`` under ``/episodes/<i>/...``
    (one blueprint tab each). Returns the path."""
    if isinstance(logs, EpisodeLog) or not isinstance(logs, Sequence) or len(logs) == 0:
        raise InputError("logs", type(logs).__name__, "must be a non-empty list of EpisodeLog")
    for i, log in enumerate(logs):
        if not isinstance(log, EpisodeLog):
            raise InputError(f"logs[{i}]", type(log).__name__, "must be an EpisodeLog")
    return _write(list(logs), path, [f"/episodes/{i}" for i in range(len(logs))], application_id)


def read_summary(path: Any) -> dict[str, Any]:
    """Read an ``.rrd`` back (``rerun.chunk.RrdReader``): entity path -> {"static": rows,
    "<timeline>": rows, ...}, plus ``"__blueprints__"`` (the number of blueprint stores) and
    ``"__views__"`` (the sorted view classes of the blueprints: "2D", "TimeSeries", ...). For
    tests and quick checks."""
    rr, _ = _rerun()
    p = pathlib.Path(path)
    if not p.is_file():
        raise InputError("path", str(p), "no such file")
    reader = rr.chunk.RrdReader(str(p))
    out: dict[str, Any] = {}
    for chunk in reader.stream():
        ent = out.setdefault(chunk.entity_path, {})
        if chunk.is_static:
            ent["static"] = ent.get("static", 0) + chunk.num_rows
        for tl in chunk.timeline_names:
            ent[tl] = ent.get(tl, 0) + chunk.num_rows
    blueprints = reader.blueprints()
    out["__blueprints__"] = len(blueprints)
    views = []
    for bp in blueprints:
        for chunk in reader.stream(store=bp):
            batch = chunk.to_record_batch()
            if "ViewBlueprint:class_identifier" in batch.schema.names:
                for row in batch.column("ViewBlueprint:class_identifier").to_pylist():
                    views.extend(row or [])
    out["__views__"] = sorted(views)
    return out
