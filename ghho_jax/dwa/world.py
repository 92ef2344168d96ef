"""The world a DWA robot drives in: a pytree of fixed shape, so worlds batch under ``jax.vmap``.

Everything inside is in **metres** (world coordinates ``origin + grid * resolution``); the known
map is stored as a clearance field (:func:`ghho_jax.geometry.clearance_field`, converted to metres)
plus the :class:`~ghho_jax.geometry.GridIndex` for the exact line-of-sight test.

Obstacles
---------
* **Known static**: the grid map (its outside counts as blocked).
* **Unknown static**: axis-aligned boxes ``[xmin, ymin, xmax, ymax]`` (m), padded to
  ``max_unknown`` rows with a validity mask. The robot only knows a box once it has been *sensed*
  (its nearest point within ``sensor_range`` and inside ``sensor_fov``); the episode keeps a
  ``sensed`` bool mask (one flag per box) that only grows. Unknown cells are given as unit boxes.
* **Moving**: rounded boxes (half-extents ``hx, hy`` plus a radius ``r``: a disc is ``hx = hy = 0``,
  a box is ``r = 0``) moving back and forth between a start and an end point at a constant speed.
  Stored row layout ``[sx, sy, ex, ey, speed, r, hx, hy, phase]`` (``(M, 9)``). Inputs: ``(M, 6)``
  discs ``[sx, sy, ex, ey, speed, r]``, ``(M, 7)`` discs with a phase ``[..., r, phase]``, ``(M, 8)``
  rounded boxes ``[..., r, hx, hy]``, ``(M, 9)`` rounded boxes with a phase. The position is a pure
  function of time: the ping-pong (triangle wave) position at ``t + phase`` (phase in seconds,
  default 0: at ``s`` at ``t = 0``); the planner predicts them at constant velocity over its
  horizon (the true motion may reverse inside it). A moving obstacle is seen only within
  ``sensor_range`` when ``config.sense_moving`` (no memory needed).

Fast queries
------------
The planner calls the ``*_xy`` functions, which take the x and y coordinates as two separate arrays
(structure of arrays: XLA on CPU vectorises those; the ``(..., 2)`` layout with a reduction over the
last axis did not, and cost ~15x more for the moving obstacles). They compute the same values with
the same floating-point operations as the ``(..., 2)`` functions, which are kept (and now call them).
The bilinear field lookup reads ``World.field_quad`` (built by :func:`make_world`): the field
padded by one edge-replicated sample, stored as one row of its four bilinear corners per sample
(``[f(i, j), f(i, j + 1), f(i + 1, j), f(i + 1, j + 1)]``), so a lookup is **one** gather of four
contiguous floats without per-corner clamping instead of four scalar gathers (XLA's CPU gathers
are scalar loops: on the 1024-robot DWA benchmark the four gathers were ~40 % of a control step;
the quad gather cut the traditional step from 12.2 to 8.5 ms). The values equal
:func:`ghho_jax.geometry.sample_field`'s up to float32 rounding. Memory: 4x the padded field per world.
A last all-zero row is the clearance outside the map (outside points index it: no mask pass).
On the CPU the index arithmetic and the gather run as two separate passes
(:func:`ghho_jax.fence.fenced`: with both fused, the gather loop runs the arithmetic scalar, and
the gather fused into its consumers makes those scalar too), and
:func:`known_clearance_of` evaluates the query points inside the index pass, so the rollout
points are never written out.
"""
from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ghho_jax.errors import InputError
from ghho_jax.fence import fenced
from ghho_jax.geometry import GridIndex, clearance_field, sample_field
from ghho_jax.maps.gridmap import GridMap

BIG = 1e6


class World(NamedTuple):
    """Fixed-shape world pytree (see the module docstring). Build it with :func:`make_world`."""

    field: Any         # (Hs, Ws) float32: clearance (m) of the known map at sub-cell samples
    spc: Any           # () float32: field samples per cell
    index: GridIndex   # exact segment-test tables of the known map (grid coordinates)
    origin: Any        # (2,) float32 (m)
    resolution: Any    # () float32 (m per cell)
    boxes: Any         # (U, 4) float32 unknown static boxes [xmin, ymin, xmax, ymax] (m)
    box_valid: Any     # (U,) bool
    moving: Any        # (M, 9) float32 [sx, sy, ex, ey, speed, r, hx, hy, phase]
    moving_valid: Any  # (M,) bool
    field_quad: Any = None  # ((Hs + 1) * (Ws + 1) + 1, 4) float32: the edge-padded field's
    #                         bilinear corner quads and a zero row (module docstring; None: built
    #                         on the fly from ``field``)

    @property
    def max_unknown(self) -> int:
        return int(self.boxes.shape[-2])

    @property
    def max_moving(self) -> int:
        return int(self.moving.shape[-2])


def _as_rows(field: str, value: Any, widths: tuple[int, ...]) -> np.ndarray:
    if value is None:
        return np.zeros((0, widths[0]))
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(field, value, "must be a numeric array") from None
    if arr.size == 0:
        return np.zeros((0, widths[0]))
    if arr.ndim != 2 or arr.shape[1] not in widths:
        raise InputError(f"{field}.shape", arr.shape,
                         f"must be (n, {' or '.join(map(str, widths))})")
    if not np.all(np.isfinite(arr)):
        raise InputError(field, "NaN/inf", "must be finite")
    return arr


def make_world(grid_map: GridMap, unknown_boxes: Any = None, moving: Any = None, *,
               unknown_cells: Any = None, max_unknown: int | None = None,
               max_moving: int | None = None, samples_per_cell: int = 4) -> World:
    """Build a :class:`World` (host side; validates every input, raises InputError).

    ``unknown_boxes``: ``(U, 4)`` metres ``[xmin, ymin, xmax, ymax]``; ``unknown_cells``: ``(C, 2)``
    integer cells (x, y) of the map, added as unit boxes; ``moving``: ``(M, 6)`` discs
    ``[sx, sy, ex, ey, speed, radius]``, ``(M, 7)`` discs ``[..., radius, phase]``, ``(M, 8)``
    rounded boxes ``[..., radius, hx, hy]`` or ``(M, 9)`` ``[..., radius, hx, hy, phase]``
    (metres, m/s, phase in s: the obstacle is where it would be at ``t + phase``). ``max_unknown``/``max_moving`` pad to a fixed count (at least 1 row each, so
    reductions are never empty) so that worlds with different obstacle counts batch together.
    """
    if not isinstance(grid_map, GridMap):
        raise InputError("grid_map", type(grid_map).__name__, "must be a GridMap")
    res = grid_map.resolution
    origin = np.asarray(grid_map.origin, dtype=np.float64)
    boxes = _as_rows("unknown_boxes", unknown_boxes, (4,))
    if len(boxes) and np.any(boxes[:, 2:] <= boxes[:, :2]):
        raise InputError("unknown_boxes", boxes.tolist(), "each box needs xmin < xmax, ymin < ymax")
    cells = _as_rows("unknown_cells", unknown_cells, (2,))
    if len(cells):
        if np.any(cells != np.round(cells)):
            raise InputError("unknown_cells", cells.tolist(), "must be integer cells")
        if np.any(cells < 0) or np.any(cells[:, 0] >= grid_map.width) or np.any(
                cells[:, 1] >= grid_map.height):
            raise InputError("unknown_cells", cells.tolist(), "outside the map")
        lo = origin + cells * res
        boxes = np.concatenate([boxes, np.concatenate([lo, lo + res], axis=1)], axis=0)
    mov = _as_rows("moving", moving, (6, 7, 8, 9))
    if mov.shape[1] in (6, 7):          # discs: hx = hy = 0, phase last
        z = np.zeros((len(mov), 2))
        mov = np.concatenate([mov[:, :6], z, mov[:, 6:]], axis=1)
    if mov.shape[1] == 8:
        mov = np.concatenate([mov, np.zeros((len(mov), 1))], axis=1)
    if len(mov):
        if np.any(mov[:, 4] < 0):
            raise InputError("moving.speed", mov[:, 4].tolist(), "must be >= 0")
        if np.any(mov[:, 5:8] < 0):
            raise InputError("moving.size", mov[:, 5:8].tolist(), "radius, hx, hy must be >= 0")
        if np.any(mov[:, 5:8].sum(axis=1) <= 0):
            raise InputError("moving.size", mov[:, 5:8].tolist(), "each obstacle needs a size > 0")
    n_u = len(boxes) if max_unknown is None else max_unknown
    n_m = len(mov) if max_moving is None else max_moving
    from ghho_jax.errors import check_number
    n_u = max(int(check_number("max_unknown", n_u, integer=True, nonnegative=True)), 1)
    n_m = max(int(check_number("max_moving", n_m, integer=True, nonnegative=True)), 1)
    if len(boxes) > n_u:
        raise InputError("max_unknown", max_unknown, f"smaller than the {len(boxes)} unknown boxes")
    if len(mov) > n_m:
        raise InputError("max_moving", max_moving, f"smaller than the {len(mov)} moving obstacles")
    s = int(check_number("samples_per_cell", samples_per_cell, integer=True, minimum=1))

    pb = np.zeros((n_u, 4))
    pb[:len(boxes)] = boxes
    pm = np.zeros((n_m, 9))
    pm[:len(mov)] = mov
    pm[len(mov):, 5] = 1.0     # padded rows: harmless unit discs, masked out
    known = _map_tables(grid_map, s)
    return World(
        **known,
        boxes=jnp.asarray(pb, jnp.float32),
        box_valid=jnp.asarray(np.arange(n_u) < len(boxes)),
        moving=jnp.asarray(pm, jnp.float32),
        moving_valid=jnp.asarray(np.arange(n_m) < len(mov)),
    )


@functools.lru_cache(maxsize=4)      # a 512 x 512 map's tables are ~80 MB
def _map_tables(grid_map: GridMap, samples_per_cell: int) -> dict[str, Any]:
    """The known-map leaves of a World (field, index, quads, origin, resolution), built once per
    map: the worlds of one map's scenarios then share these arrays (the same objects), which
    :func:`stack_obstacles` relies on, and building a scenario's world costs no distance
    transform (~35 ms on paper-50)."""
    res = grid_map.resolution
    field32 = (clearance_field(grid_map.occupancy, samples_per_cell) * res).astype(np.float32)
    return dict(
        field=jnp.asarray(field32),
        spc=jnp.asarray(float(samples_per_cell), jnp.float32),
        index=GridIndex.build(grid_map.occupancy).to_jax(),
        origin=jnp.asarray(np.asarray(grid_map.origin, dtype=np.float64), jnp.float32),
        resolution=jnp.asarray(res, jnp.float32),
        field_quad=jnp.asarray(_corner_quads(np.pad(field32, 1, mode="edge"), np)),
    )


# --------------------------------------------------------------------------- batch layouts
#: The per-scenario leaves of a World; the others describe the known map.
OBSTACLE_FIELDS = ("boxes", "box_valid", "moving", "moving_valid")

#: How a World holds a batch of B worlds: ``"shared"`` one world for every episode,
#: ``"batched"`` every leaf stacked (``stack_worlds``: maps may differ), ``"obstacles"`` one known
#: map and the obstacle leaves stacked (:func:`stack_obstacles`: the scenarios of one map; a
#: paper-50 world is ~850 KB, its obstacles ~130 bytes).
LAYOUTS = ("shared", "batched", "obstacles")


def world_layout(world: World) -> str:
    """The :data:`LAYOUTS` entry of ``world``, read from its shapes."""
    if np.ndim(world.field) == 3:
        return "batched"
    return "obstacles" if np.ndim(world.boxes) == 3 else "shared"


def world_axes(layout: str) -> Any:
    """``jax.vmap`` ``in_axes`` of a World of this layout."""
    if layout == "shared":
        return None
    if layout == "batched":
        return 0
    if layout != "obstacles":
        raise InputError("layout", layout, f"must be one of {LAYOUTS}")
    return World(field=None, spc=None, index=None, origin=None, resolution=None, boxes=0,
                 box_valid=0, moving=0, moving_valid=0, field_quad=None)


def split_world(world: World, layout: str) -> tuple[Any, Any]:
    """``(per-episode rows, shared part)`` of a World for a sharded batch call
    (:func:`ghho_jax.planners.common.sharded_call`); :func:`join_world` puts them back."""
    if layout == "shared":
        return {}, world
    if layout == "batched":
        return {"world": world}, ()
    return ({"obstacles": {f: getattr(world, f) for f in OBSTACLE_FIELDS}},
            world._replace(**{f: None for f in OBSTACLE_FIELDS}))


def join_world(rows: dict[str, Any], shared: Any, layout: str) -> World:
    """The World of :func:`split_world`'s two parts (inside the batched call)."""
    if layout == "shared":
        return shared
    if layout == "batched":
        return rows["world"]
    return shared._replace(**rows["obstacles"])


def stack_obstacles(worlds: list[World]) -> World:
    """Worlds of ONE known map as an ``"obstacles"``-layout batch: the map's leaves once, the
    obstacle leaves stacked (leading axis B). Raises InputError when the maps differ (then use
    ``stack_worlds``) or the obstacle slots differ in shape."""
    if not worlds:
        raise InputError("worlds", 0, "need at least one world")
    first = worlds[0]
    for i, w in enumerate(worlds[1:], 1):
        if not _same_map(first, w):
            raise InputError("worlds", i, f"world {i} has another known map: use stack_worlds")
    shapes = {tuple(np.shape(getattr(w, f)) for f in OBSTACLE_FIELDS) for w in worlds}
    if len(shapes) != 1:
        raise InputError("worlds", sorted(shapes), "all worlds need the same obstacle slots "
                         "(max_unknown, max_moving)")
    return first._replace(**{f: jnp.stack([getattr(w, f) for w in worlds]) for f in OBSTACLE_FIELDS})


def stack_worlds(worlds: list[World]) -> World:
    """Stack worlds of identical shapes into one batched World (leading axis B, every leaf: the
    ``"batched"`` layout, for worlds whose known maps differ; the worlds of one map batch in
    far less memory with :func:`ghho_jax.dwa.world.stack_obstacles`)."""
    shapes = {tuple(np.shape(a) for a in jax.tree_util.tree_leaves(w)) for w in worlds}
    if len(shapes) != 1:
        raise InputError("worlds", len(worlds), "all worlds must have the same shapes "
                         "(same map size, samples_per_cell, max_unknown, max_moving)")
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *worlds)


def shares_map(worlds: list[World]) -> bool:
    """Whether all ``worlds`` have the same known map (so :func:`stack_obstacles` takes them).
    Worlds that ``make_world`` built from one map share its arrays, which is checked first."""
    return all(_same_map(worlds[0], w) for w in worlds[1:])


def _same_map(a: World, b: World) -> bool:
    for name in World._fields:
        if name in OBSTACLE_FIELDS or getattr(a, name) is getattr(b, name):
            continue
        la, lb = jax.tree_util.tree_leaves(getattr(a, name)), jax.tree_util.tree_leaves(getattr(b, name))
        if len(la) != len(lb) or not all(np.array_equal(x, y) for x, y in zip(la, lb)):
            return False
    return True


def world_row(world: World, i: Any, layout: str | None = None) -> World:
    """Episode ``i``'s World of a batch of any layout (host or traced index)."""
    layout = layout or world_layout(world)
    if layout == "shared":
        return world
    if layout == "batched":
        return jax.tree_util.tree_map(lambda a: a[i], world)
    return world._replace(**{f: getattr(world, f)[i] for f in OBSTACLE_FIELDS})


# --------------------------------------------------------------------------- pure (jit-able) queries
def to_grid(world: World, xy: Any) -> Any:
    return (xy - world.origin) / world.resolution


def _corner_quads(padded: Any, xp: Any) -> Any:
    """``(Hs + 2, Ws + 2)`` padded field -> ``((Hs + 1) * (Ws + 1) + 1, 4)`` bilinear corner
    quads; the last row is all zero (the clearance outside the map)."""
    q = xp.stack([padded[:-1, :-1], padded[:-1, 1:], padded[1:, :-1], padded[1:, 1:]], axis=-1)
    return xp.concatenate([q.reshape(-1, 4), xp.zeros((1, 4), q.dtype)])


def _quads(world: World) -> Any:
    fq = world.field_quad
    return _corner_quads(jnp.pad(world.field, 1, mode="edge"), jnp) if fq is None else fq


def known_clearance_xy(world: World, x: Any, y: Any) -> Any:
    """Clearance (m) of the points ``(x, y)`` (same shapes) to the known map: the bilinear lookup
    of :func:`ghho_jax.geometry.sample_field` (same values up to float32 rounding), one quad
    gather per point; points outside the map read the all-zero last row of the quad table."""
    return known_clearance_of(world, _identity_points, x, y)


def _identity_points(x: Any, y: Any) -> tuple[Any, Any]:
    return x, y


def known_clearance_of(world: World, points: Any, *args: Any) -> Any:
    """:func:`known_clearance_xy` of the points ``x, y = points(*args)``. ``points`` (pure, closing
    over no traced value) is evaluated inside the index pass, so the coordinates themselves are
    never written to memory (the rollout points are a cheap function of the rollout's prefix
    sums: materialising them cost ~1.4 ms of a 1024-robot control step)."""
    quads = _quads(world)
    h, w = world.field.shape[-2:]
    zero_row = (h + 1) * (w + 1)
    # one scalar reciprocal instead of a division per point (the world is a traced argument in
    # batched episodes; float32 rounding differs from sample_field's by ~1 ulp)
    scale = world.spc / world.resolution

    def corners(*a: Any) -> Any:
        *pargs, origin, scale = a
        x, y = points(*pargs)
        ex = (x - origin[0]) * scale
        ey = (y - origin[1]) * scale
        # floor by truncation of a positive number (vectorised; XLA's CPU floor is a scalar
        # call): u >= -1 after the clip, and every point inside the map has u >= -0.5
        u = jnp.clip(ex - 0.5, -1.0, w)
        v = jnp.clip(ey - 0.5, -1.0, h)
        iu = (u + 1.0).astype(jnp.int32)          # floor(u) + 1, in [0, w + 1]
        iv = (v + 1.0).astype(jnp.int32)
        fu = u + 1.0 - iu.astype(jnp.float32)
        fv = v + 1.0 - iv.astype(jnp.float32)
        i = jnp.minimum(iv, h) * (w + 1) + jnp.minimum(iu, w)
        outside = (ex < 0) | (ey < 0) | (ex > w) | (ey > h)
        return jnp.where(outside, zero_row, i), fu, fv

    def interpolate(i: Any, fu: Any, fv: Any, table: Any) -> Any:
        q = table.at[i].get(mode="promise_in_bounds")
        return ((1 - fu) * (1 - fv) * q[..., 0] + fu * (1 - fv) * q[..., 1]
                + (1 - fu) * fv * q[..., 2] + fu * fv * q[..., 3])

    # index arithmetic and gather as separate passes (fenced: fused, both ran as scalar loops)
    i, fu, fv = fenced(corners)(*args, world.origin, scale)
    return fenced(interpolate)(i, fu, fv, quads)


def box_distance_xy(x: Any, y: Any, boxes: Any, mask: Any) -> Any:
    """Smallest distance from the points ``(x, y)`` to the boxes (U, 4) selected by ``mask`` (U,)
    (``BIG`` when none is); 0 inside. One pass per box (U is small and static); the minimum is
    taken over squared distances and one square root follows (sqrt is monotone and correctly
    rounded, so the value is the same as the minimum of the per-box distances)."""
    out = jnp.full(jnp.shape(x), BIG * BIG, jnp.float32)
    for j in range(boxes.shape[0]):
        qx = jnp.maximum(jnp.maximum(boxes[j, 0] - x, x - boxes[j, 2]), 0.0)
        qy = jnp.maximum(jnp.maximum(boxes[j, 1] - y, y - boxes[j, 3]), 0.0)
        out = jnp.minimum(out, jnp.where(mask[j], qx * qx + qy * qy, BIG * BIG))
    return jnp.sqrt(out + 1e-12)


def static_clearance_xy(world: World, x: Any, y: Any, box_mask: Any) -> Any:
    """:func:`static_clearance` on separate coordinate arrays."""
    d = known_clearance_xy(world, x, y)
    return jnp.minimum(d, box_distance_xy(x, y, world.boxes, box_mask & world.box_valid))


def moving_distance_xy(world: World, x: Any, y: Any, px: Any, py: Any, mask: Any) -> Any:
    """:func:`moving_distance` on separate coordinate arrays: ``px, py`` are (M, ...) obstacle
    positions (row ``m`` broadcasts against ``x``)."""
    out = jnp.full(jnp.shape(x), BIG, jnp.float32)
    keep = mask & world.moving_valid
    for m in range(world.moving.shape[0]):
        row = world.moving[m]
        qx = jnp.maximum(jnp.abs(x - px[m]) - row[6], 0.0)
        qy = jnp.maximum(jnp.abs(y - py[m]) - row[7], 0.0)
        d = jnp.sqrt(qx * qx + qy * qy + 1e-12) - row[5]
        out = jnp.minimum(out, jnp.where(keep[m], d, BIG))
    return out


def moving_reach_distance_xy(world: World, x: Any, y: Any, pos: Any, vel: Any, reach: Any,
                             mask: Any) -> Any:
    """Distance from points ``x, y`` to the moving obstacles anywhere on their line of motion
    within ``reach`` seconds of travel either way (a disc that may turn back at any moment is at
    time ``tau`` somewhere between its reversed and its forward prediction); ``pos``, ``vel``
    (M, 2) their state now, ``reach`` broadcasting against ``x`` (s)."""
    out = jnp.full(jnp.shape(x), BIG, jnp.float32)
    keep = mask & world.moving_valid
    for m in range(world.moving.shape[0]):
        row = world.moving[m]
        vx, vy = vel[m, 0], vel[m, 1]
        dx, dy = x - pos[m, 0], y - pos[m, 1]
        vv = vx * vx + vy * vy
        s = jnp.clip((dx * vx + dy * vy) / jnp.maximum(vv, 1e-12), -reach, reach)
        qx = jnp.maximum(jnp.abs(dx - s * vx) - row[6], 0.0)
        qy = jnp.maximum(jnp.abs(dy - s * vy) - row[7], 0.0)
        d = jnp.sqrt(qx * qx + qy * qy + 1e-12) - row[5]
        out = jnp.minimum(out, jnp.where(keep[m], d, BIG))
    return out


def box_distance(xy: Any, boxes: Any) -> Any:
    """Distance from points ``xy`` (..., 2) to boxes (U, 4): (..., U); 0 inside."""
    lo = boxes[:, :2]
    hi = boxes[:, 2:]
    q = jnp.maximum(jnp.maximum(lo - xy[..., None, :], xy[..., None, :] - hi), 0.0)
    return jnp.sqrt(jnp.sum(q * q, axis=-1) + 1e-12)


def known_clearance(world: World, xy: Any) -> Any:
    """Clearance (m) of points ``xy`` (..., 2) to the known map (bilinear field lookup)."""
    xy = jnp.asarray(xy)
    return known_clearance_xy(world, xy[..., 0], xy[..., 1])


def static_clearance(world: World, xy: Any, box_mask: Any) -> Any:
    """Clearance (m) to the known map and to the unknown boxes selected by ``box_mask`` (U,)."""
    xy = jnp.asarray(xy)
    return static_clearance_xy(world, xy[..., 0], xy[..., 1], box_mask)


def moving_state(world: World, t: Any) -> tuple[Any, Any]:
    """True positions (M, 2) and velocities (M, 2) of the moving obstacles at time ``t`` (each at
    its ping-pong position at ``t + phase``)."""
    m = world.moving
    s, e, speed = m[:, 0:2], m[:, 2:4], m[:, 4]
    seg = e - s
    length = jnp.sqrt(jnp.sum(seg * seg, axis=-1))
    still = (length < 1e-9) | (speed <= 0)
    safe_len = jnp.where(still, 1.0, length)
    u = seg / safe_len[:, None]
    phase = jnp.mod(speed * (t + m[:, 8]), 2.0 * safe_len)
    along = safe_len - jnp.abs(phase - safe_len)
    direction = jnp.where(phase < safe_len, 1.0, -1.0)
    pos = jnp.where(still[:, None], s, s + u * along[:, None])
    vel = jnp.where(still[:, None], 0.0, u * (speed * direction)[:, None])
    return pos, vel


def moving_distance(world: World, xy: Any, pos: Any, mask: Any) -> Any:
    """Distance (m) from points ``xy`` (..., 2) to the rounded boxes at positions ``pos`` (M, 2)
    (or ``(..., M, 2)``), minimum over the obstacles selected by ``mask`` (M,)."""
    xy = jnp.asarray(xy)
    pos = jnp.asarray(pos)
    px = jnp.moveaxis(pos[..., 0], -1, 0)
    py = jnp.moveaxis(pos[..., 1], -1, 0)
    return moving_distance_xy(world, xy[..., 0], xy[..., 1], px, py, mask)


def true_clearance(world: World, xy: Any, t: Any) -> Any:
    """Physical clearance (m): known map, every unknown box, moving obstacles at time ``t``."""
    pos, _ = moving_state(world, t)
    return jnp.minimum(static_clearance(world, xy, jnp.ones_like(world.box_valid)),
                       moving_distance(world, xy, pos, jnp.ones_like(world.moving_valid)))


def _in_fov(xy: Any, theta: Any, targets: Any, fov: float) -> Any:
    if fov >= 2 * np.pi - 1e-9:
        return jnp.ones(targets.shape[:-1], bool)
    d = targets - xy
    bearing = jnp.arctan2(d[..., 1], d[..., 0]) - theta
    bearing = jnp.mod(bearing + jnp.pi, 2 * jnp.pi) - jnp.pi
    return jnp.abs(bearing) <= fov / 2


def sense(world: World, pose: Any, sensed: Any, sensor_range: float, fov: float) -> Any:
    """Grow the ``sensed`` mask (U,) with the boxes whose nearest point is within range/FOV."""
    xy = pose[:2]
    near = jnp.clip(xy, world.boxes[:, :2], world.boxes[:, 2:])
    d = box_distance(xy, world.boxes)
    seen = (d <= sensor_range) & _in_fov(xy, pose[2], near, fov) & world.box_valid
    return sensed | seen


def visible_moving(world: World, pose: Any, t: Any, sensor_range: float, fov: float,
                   enabled: bool) -> Any:
    """Which moving obstacles the robot sees now (M,)."""
    if not enabled:
        return world.moving_valid
    pos, _ = moving_state(world, t)
    d = moving_distance_each(world, pose[:2], pos)
    return (d <= sensor_range) & _in_fov(pose[:2], pose[2], pos, fov) & world.moving_valid


def moving_distance_each(world: World, xy: Any, pos: Any) -> Any:
    half = world.moving[:, 6:8]
    q = jnp.maximum(jnp.abs(xy[None, :] - pos) - half, 0.0)
    return jnp.sqrt(jnp.sum(q * q, axis=-1) + 1e-12) - world.moving[:, 5]
