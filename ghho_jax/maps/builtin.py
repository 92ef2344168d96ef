"""Built-in maps, loadable by name: ``paper-20``, ``paper-40``, ``paper-50`` and ``lab``; and the
bundled MovingAI benchmark maps, loadable as ``movingai:NAME`` (:func:`movingai_names`).

The paper's maps are not published. These are reconstructions in the spirit of its Figs. 9 and 11
(environment models 1 and 2) and Figs. 13-18 (the 50 x 50 dynamic scenes), plus the indoor
experiment of Sec. 4.4. Each layout is a literal MovingAI-style text file in
``ghho_jax/maps/data/<name>.map`` (``.`` free, ``@`` blocked; text line ``k`` after the header is
row ``y = k``). They were generated once by a throwaway script (random and clustered axis-aligned
rectangles, seeds searched until the path-length targets below held) and are FIXED: the tests pin a
SHA-256 of every occupancy array. Do not regenerate them; edit a file only deliberately, together
with its pinned hash.

Choices (the paper is silent on exact layouts)
----------------------------------------------
* Resolution 1 m per cell for the ``paper-*`` maps, origin (0, 0). Start is cell (0, 0) in the first
  column, goal is the far corner in the last column, because the paper's global planner encodes one
  gene (a row) per intermediate column. The paper's 1-based (1, 1) -> (50, 50) is our (0, 0) -> (49, 49).
* Cells within Chebyshev distance 2 of start and goal are free.
* Each paper map admits a *column-monotone* path (one row per column, consecutive cell centres
  joined by straight segments that pass :func:`ghho_jax.geometry.segment_free`). Measured with the
  generator (8-connected Dijkstra using the same segment rule / best column-monotone polyline /
  best path on a 48-direction graph with steps of up to 4 cells, close to any-angle; metres):

  ============  ==========  ===============  ===========  =============================
  map           8-connected column-monotone  any-angle    paper
  ============  ==========  ===============  ===========  =============================
  paper-20      28.63       28.20            28.15        min 27.70 (GHHO, Table 4)
  paper-40      59.25       58.01            57.72        min 56.48 (GHHO, Table 6)
  paper-50      76.91       75.11            72.30        75.1 (GHHO-DWA)
  ============  ==========  ===============  ===========  =============================

  paper-40 has more, clustered obstacles straddling the diagonal (the paper's "more complex"
  environment 2). paper-50 has a large central block on the diagonal and open corridors around it,
  leaving room for extra unknown and moving obstacles.
* ``lab`` (Sec. 4.4): a 6 m x 4 m room at 0.05 m per cell (120 x 80 cells), its walls the one-cell
  border ring, with six 0.5 m x 0.5 m boxes (10 x 10 cells). Gaps between boxes are >= 0.65 m and
  between a box and a wall >= 0.55 m, so the QBot 2e (radius 0.176 m) fits through every gap. The
  straight start-goal segment hits a box, so the path has to weave between them; the map stays
  solvable after inflating by the robot radius. Start (8, 8) and goal (111, 71) are cells near the
  opposite corners (world centres (0.425, 0.425) m and (5.575, 3.575) m). Rows are y upwards,
  like a ROS map.

Bundled MovingAI maps
---------------------
Four maps of the MovingAI grid benchmarks (https://movingai.com/benchmarks/grids.html) with their
``.scen`` files ship in ``ghho_jax/maps/data/movingai/`` (copies of ``tests/data/``):
``movingai:maze-32-32-4``, ``movingai:random-32-32-10``, ``movingai:room-32-32-4`` and
``movingai:warehouse-10-20-10-2-1``. :func:`movingai_map` reads one exactly as
:func:`ghho_jax.maps.read_movingai_map` reads its file (same occupancy, name = the bare name),
:func:`movingai_scen` its scenario lines. They have no start/goal of their own (pick a ``.scen``
line), so they are not among :func:`builtin_names`.
"""
from __future__ import annotations

import dataclasses
from importlib import resources

from ghho_jax.errors import InputError
from ghho_jax.maps.gridmap import GridMap
from ghho_jax.maps.io import ScenEntry, parse_movingai_map, parse_scen


@dataclasses.dataclass(frozen=True)
class BuiltinScenario:
    """A built-in map with its start and goal cells (integer cell coordinates (x, y))."""

    name: str
    grid_map: GridMap
    start: tuple[int, int]
    goal: tuple[int, int]
    description: str


_SPECS: dict[str, tuple[tuple[int, int], tuple[int, int], float, str]] = {
    "paper-20": ((0, 0), (19, 19), 1.0,
                 "20x20 grid, 1 m cells, random rectangular obstacles (paper environment model 1, "
                 "Fig. 9), corner to corner"),
    "paper-40": ((0, 0), (39, 39), 1.0,
                 "40x40 grid, 1 m cells, more and clustered rectangular obstacles across the "
                 "diagonal (paper environment model 2, Fig. 11), corner to corner"),
    "paper-50": ((0, 0), (49, 49), 1.0,
                 "50x50 grid, 1 m cells, rectangular obstacles around a central block with open "
                 "corridors for unknown and moving obstacles (paper Figs. 13-18), corner to corner"),
    "lab": ((8, 8), (111, 71), 0.05,
            "6 m x 4 m room at 0.05 m cells, walls on the border, six 0.5 m boxes (paper Sec. 4.4, "
            "QBot 2e experiment); start and goal near opposite corners, path weaves between boxes"),
}

_CACHE: dict[str, BuiltinScenario] = {}


def builtin_names() -> list[str]:
    """Names accepted by :func:`builtin_scenario` and :func:`ghho_jax.maps.load_map`."""
    return list(_SPECS)


def is_builtin(name: object) -> bool:
    return isinstance(name, str) and name in _SPECS


def builtin_scenario(name: str) -> BuiltinScenario:
    """The built-in map ``name`` with its start/goal cells. Unknown name -> InputError(``map``)."""
    if not is_builtin(name):
        raise InputError("map", name, f"unknown built-in map (known: {', '.join(_SPECS)})")
    if name not in _CACHE:
        start, goal, resolution, description = _SPECS[name]
        text = resources.files("ghho_jax.maps").joinpath("data", f"{name}.map").read_text("ascii")
        occ = parse_movingai_map(text, source=f"builtin:{name}")
        grid_map = GridMap(occ, resolution=resolution, name=name)
        grid_map.check_cell("start", start)
        grid_map.check_cell("goal", goal)
        _CACHE[name] = BuiltinScenario(name, grid_map, start, goal, description)
    return _CACHE[name]


def builtin_map(name: str) -> GridMap:
    return builtin_scenario(name).grid_map


#: prefix of the bundled MovingAI map names (``movingai:room-32-32-4``)
MOVINGAI_PREFIX = "movingai:"


def _movingai_dir():
    return resources.files("ghho_jax.maps").joinpath("data", "movingai")


def movingai_names() -> list[str]:
    """The bundled MovingAI maps' names (``movingai:NAME``), sorted."""
    return sorted(MOVINGAI_PREFIX + f.name[: -len(".map")] for f in _movingai_dir().iterdir()
                  if f.name.endswith(".map"))


def is_movingai(name: object) -> bool:
    """Whether ``name`` is spelt like a bundled MovingAI map (``movingai:...``)."""
    return isinstance(name, str) and name.startswith(MOVINGAI_PREFIX)


def _movingai_text(name: str, suffix: str) -> tuple[str, str]:
    """(bare name, text of its ``suffix`` file); unknown name -> InputError(``map``)."""
    if name not in movingai_names():
        raise InputError("map", name, f"unknown bundled MovingAI map (known: {', '.join(movingai_names())})")
    bare = name[len(MOVINGAI_PREFIX):]
    return bare, _movingai_dir().joinpath(bare + suffix).read_text("ascii")


def movingai_map(name: str, *, resolution: float = 1.0) -> GridMap:
    """The bundled MovingAI map ``name`` (``movingai:NAME``), ``resolution`` metres per cell."""
    bare, text = _movingai_text(name, ".map")
    return GridMap(parse_movingai_map(text, source=name), resolution=resolution, name=bare)


def movingai_scen(name: str) -> list[ScenEntry]:
    """The scenario lines of the bundled MovingAI map ``name`` (its ``.scen`` file)."""
    _, text = _movingai_text(name, ".scen")
    return parse_scen(text, source=name)
