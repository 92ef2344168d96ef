"""Reading and writing occupancy grids: MovingAI ``.map``/``.scen``, ROS map_server ``.yaml`` +
image, plain ``.png``/``.pgm`` images, ``.npy`` arrays and ``.txt`` 0/1 grids.

:func:`ghho_jax.maps.load_map` (:mod:`ghho_jax.maps.loader`) accepts a built-in map name or a path
and dispatches on the (case-insensitive) extension to the readers here. :func:`save_map` writes
any of these formats. Every bad input raises
:class:`~ghho_jax.errors.InputError` naming the field (``map`` for the file itself) and the value.

Row conventions (see :mod:`ghho_jax.maps.gridmap`)
------------------------------------------------
* MovingAI ``.map``, ``.txt``, ``.npy`` and plain ``.png``/``.pgm``: row ``y`` is the ``y``-th text
  line / array row / image row from the top. No flip: a plain image of a map looks upside down
  compared with a y-up plot, exactly like a MovingAI file does.
* ROS ``.yaml``: image row 0 is the *top* of the map, so map row ``y`` is image row ``H - 1 - y``
  (nav2 ``map_io``: ``data[width * (height - y - 1) + x]``).

Format details and choices where the specs are silent
-----------------------------------------------------
* MovingAI ``.map``: header lines ``type octile``, ``height H``, ``width W`` (in either order),
  then ``map``, then exactly ``H`` lines of exactly ``W`` characters (trailing whitespace and
  ``\\r`` stripped; trailing blank lines allowed, any other extra line is an error). ``.``, ``G``
  and ``S`` are passable; ``@``, ``O``, ``T``, ``W`` and every other character are blocked.
  Errors name ``map.type``, ``map.height``, ``map.width``, ``map header`` or ``map line N`` (``N``
  = 1-based line number in the file). The format keeps no resolution: loaded maps get
  ``resolution`` (default 1.0) from the caller. Writer: ``.`` free, ``@`` blocked.
* MovingAI ``.scen``: optional first line ``version 1`` (``version 1.0`` also accepted, any other
  version is an error); then one entry per line, 9 tab-separated fields (whitespace-separated if
  the line has no tab): bucket, map, width, height, start x, start y, goal x, goal y, optimal
  length. Coordinates are *cell* coordinates (the integer point (x, y) is the centre of cell
  (x, y)), must lie inside ``width x height``; blank lines are skipped; an empty file gives ``[]``.
  Errors name ``scen line N``.
* ROS map_server ``.yaml`` (nav2 semantics): required keys ``image`` (relative to the yaml's
  folder unless absolute), ``resolution`` (> 0), ``origin`` ``[x, y, yaw]``, ``negate`` (0/1 or
  bool), ``occupied_thresh`` and ``free_thresh`` (in [0, 1], ``free_thresh < occupied_thresh``);
  optional ``mode`` ``trinary`` (default) | ``scale`` | ``raw``. A non-zero yaw is rejected
  (GridMap has no rotation). Per pixel, like nav2: ``shade`` = mean of R, G, B (plus the alpha
  channel in trinary mode when the image has one), scaled to [0, 1]; ``p = 1 - shade`` (``shade``
  if ``negate``); ``p > occupied_thresh`` -> occupied, ``p < free_thresh`` -> free, else unknown.
  In scale mode a pixel that is not fully opaque is unknown, and in-between values (which nav2
  scales to 1..99) are unknown too, since the grid is binary. Raw mode (negate ignored, like nav2)
  uses ``v = round(255 * shade)`` directly: ``v == 0`` free, ``v == 100`` occupied, anything else
  unknown. (nav2 keeps 1..99 as probabilities; a binary grid has no place for them.) Unknown cells
  are blocked unless ``unknown_as_free=True``. 16-bit greyscale images are scaled by 65535.
  Writer: ``<stem>.yaml`` + ``<stem>.pgm`` (8-bit P5), trinary, occupied 0 (black), free 254,
  ``occupied_thresh 0.65``, ``free_thresh 0.25``, ``negate 0``, yaw 0.
* Plain ``.png``/``.pgm``: darkness ``d = 1 - mean(R, G, B) / 255`` (alpha ignored); a pixel is
  blocked iff ``d > threshold`` (default 0.5, in [0, 1]). Writer: blocked 0, free 255, 8-bit
  greyscale.
* ``.npy``: a 2-D bool array, or a numeric array holding only 0 and 1 (``allow_pickle=False``).
  Writer: bool array.
* ``.txt``: one row per line of ``0`` (free) / ``1`` (blocked); spaces and tabs between digits are
  ignored; all rows the same length; trailing blank lines allowed. Errors name ``txt line N``.
  Writer: digits without spaces.
* Only ``.yaml`` keeps resolution and origin; for the other formats ``load_map`` takes
  ``resolution`` (default 1.0) and the origin is (0, 0).
"""
from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ghho_jax.errors import InputError
from ghho_jax.maps.gridmap import GridMap

PASSABLE = frozenset(".GS")
_PASSABLE_BYTES = np.frombuffer(b".GS", np.uint8)
ROS_MODES = ("trinary", "scale", "raw")
EXTENSIONS = (".map", ".yaml", ".yml", ".png", ".pgm", ".npy", ".txt")


# --------------------------------------------------------------------------- helpers
def _read_text(path: Path, field: str = "map") -> str:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(field, str(path), f"cannot read: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(field, str(path), "not a text file (not UTF-8)") from None


def _check_grid(occ: np.ndarray, source: str) -> np.ndarray:
    if occ.ndim != 2:
        raise InputError("map", source, f"must be a 2-D grid, got shape {occ.shape}")
    if occ.size == 0:
        raise InputError("map", source, f"map has no cells (shape {occ.shape})")
    return occ


def _existing_file(path: Any, field: str = "map") -> Path:
    p = Path(os.fspath(path))
    if not p.exists():
        raise InputError(field, str(path), "no such file")
    if not p.is_file():
        raise InputError(field, str(path), "not a regular file")
    return p


# --------------------------------------------------------------------------- MovingAI .map
def parse_movingai_map(text: str, source: str = "map") -> np.ndarray:
    """Parse the text of a MovingAI ``.map`` file into a bool occupancy array (True = blocked)."""
    lines = text.split("\n")
    header: dict[str, str] = {}
    i = 0
    while True:
        if i >= len(lines) or i >= 4:
            raise InputError("map header", source,
                             "expected 'type octile', 'height H', 'width W' then 'map'")
        line = lines[i].strip()
        i += 1
        if line == "map":
            break
        parts = line.split()
        if len(parts) != 2 or parts[0] not in ("type", "height", "width") or parts[0] in header:
            raise InputError("map header", line, f"bad header line {i} in {source} (expected "
                             "'type octile', 'height H', 'width W' then 'map')")
        header[parts[0]] = parts[1]
    for key in ("type", "height", "width"):
        if key not in header:
            raise InputError(f"map.{key}", None, f"missing from the header of {source}")
    if header["type"] != "octile":
        raise InputError("map.type", header["type"], "must be 'octile'")
    dims = {}
    for key in ("height", "width"):
        try:
            dims[key] = int(header[key])
        except ValueError:
            raise InputError(f"map.{key}", header[key], "must be an integer") from None
        if dims[key] < 1:
            raise InputError(f"map.{key}", dims[key], "must be >= 1 (map has no cells)")
    h, w = dims["height"], dims["width"]
    body = lines[i:]
    while body and not body[-1].strip():
        body.pop()
    if len(body) < h:
        raise InputError("map.height", h, f"{source} has only {len(body)} map lines (truncated?)")
    if len(body) > h:
        raise InputError(f"map line {i + h + 1}", body[h][:40], f"extra line after {h} map rows")
    occ = np.empty((h, w), dtype=bool)
    for y, row in enumerate(body):
        row = row.rstrip()
        if len(row) != w:
            raise InputError(f"map line {i + y + 1}", row[:40],
                             f"has {len(row)} characters, map.width is {w}")
        if row.isascii():
            occ[y] = ~np.isin(np.frombuffer(row.encode("ascii"), np.uint8), _PASSABLE_BYTES)
        else:
            occ[y] = [c not in PASSABLE for c in row]
    return occ


def read_movingai_map(path: Any, *, resolution: float = 1.0) -> GridMap:
    p = _existing_file(path)
    occ = parse_movingai_map(_read_text(p), source=str(p))
    return GridMap(occ, resolution=resolution, name=p.stem)


def write_movingai_map(grid_map: GridMap, path: Any) -> None:
    rows = ["".join("@" if c else "." for c in row) for row in grid_map.occupancy]
    text = f"type octile\nheight {grid_map.height}\nwidth {grid_map.width}\nmap\n"
    Path(path).write_text(text + "\n".join(rows) + "\n", encoding="ascii")


# --------------------------------------------------------------------------- MovingAI .scen
@dataclasses.dataclass(frozen=True)
class ScenEntry:
    """One MovingAI scenario line; ``start``/``goal`` are cell coordinates (x, y)."""

    bucket: int
    map: str
    width: int
    height: int
    start: tuple[int, int]
    goal: tuple[int, int]
    optimal_length: float


def parse_scen(text: str, source: str = "scen") -> list[ScenEntry]:
    entries: list[ScenEntry] = []
    first = True
    for n, raw in enumerate(text.split("\n"), start=1):
        line = raw.strip()
        if not line:
            continue
        field = f"scen line {n}"
        if first:
            first = False
            if line.split()[0] == "version":
                if line.split() not in (["version", "1"], ["version", "1.0"]):
                    raise InputError(field, line, f"unsupported version in {source} (want 'version 1')")
                continue
        parts = line.split("\t") if "\t" in line else line.split()
        if len(parts) != 9:
            raise InputError(field, line[:60], f"expected 9 fields, got {len(parts)} in {source}")
        try:
            bucket, width, height, sx, sy, gx, gy = (int(parts[k]) for k in (0, 2, 3, 4, 5, 6, 7))
            opt = float(parts[8])
        except ValueError:
            raise InputError(field, line[:60], f"non-numeric field in {source}") from None
        if width < 1 or height < 1:
            raise InputError(field, (width, height), "map width/height must be >= 1")
        for name, (x, y) in (("start", (sx, sy)), ("goal", (gx, gy))):
            if not (0 <= x < width and 0 <= y < height):
                raise InputError(field, (x, y), f"{name} outside the {width}x{height} map")
        if not math.isfinite(opt) or opt < 0:
            raise InputError(field, opt, "optimal length must be finite and >= 0")
        entries.append(ScenEntry(bucket, parts[1].strip(), width, height, (sx, sy), (gx, gy), opt))
    return entries


def read_scen(path: Any) -> list[ScenEntry]:
    """Read a MovingAI ``.scen`` file (see the module docstring)."""
    p = _existing_file(path, "scen")
    return parse_scen(_read_text(p, "scen"), source=str(p))


# --------------------------------------------------------------------------- images
def _image_channels(path: Path, field: str) -> tuple[np.ndarray, np.ndarray | None, float]:
    """(RGB float array (H, W, 3) in [0, maxval], alpha (H, W) in [0, maxval] or None, maxval)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            img.load()
            mode = img.mode
            if mode in ("I;16", "I;16B", "I;16L", "I;16N", "I"):
                grey = np.asarray(img, dtype=np.float64)
                if grey.ndim != 2:
                    raise InputError(field, str(path), f"unsupported image shape {grey.shape}")
                return np.repeat(grey[..., None], 3, axis=2), None, 65535.0
            if mode == "F":
                raise InputError(field, str(path), "floating-point images are not supported")
            has_alpha = mode in ("LA", "RGBA", "PA", "La", "RGBa") or "transparency" in img.info
            rgba = np.asarray(img.convert("RGBA"), dtype=np.float64)
    except InputError:
        raise
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise InputError(field, str(path), f"cannot read image (truncated or corrupt?): {exc}") from None
    return rgba[..., :3], (rgba[..., 3] if has_alpha else None), 255.0


def read_image(path: Any, *, threshold: float = 0.5, resolution: float = 1.0) -> GridMap:
    """A plain PNG/PGM: blocked iff darkness ``1 - mean(RGB)/max > threshold``; no row flip."""
    from ghho_jax.errors import check_number

    threshold = check_number("threshold", threshold, minimum=0.0, maximum=1.0)
    p = _existing_file(path)
    rgb, _, maxval = _image_channels(p, "map")
    darkness = (maxval - rgb.mean(axis=2)) / maxval
    occ = _check_grid(darkness > threshold, str(p))
    return GridMap(occ, resolution=resolution, name=p.stem)


def write_image(grid_map: GridMap, path: Any) -> None:
    from PIL import Image

    img = np.where(grid_map.occupancy, 0, 255).astype(np.uint8)
    Image.fromarray(img).save(Path(path))


# --------------------------------------------------------------------------- ROS map_server
def _yaml_number(doc: dict, key: str) -> float:
    if key not in doc:
        raise InputError(f"yaml.{key}", None, "missing required key")
    value = doc[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"yaml.{key}", value, "must be a finite number")
    return float(value)


def read_ros_yaml(path: Any, *, unknown_as_free: bool = False) -> GridMap:
    """A ROS map_server / nav2 map: yaml metadata + image (see the module docstring)."""
    import yaml

    p = _existing_file(path)
    try:
        doc = yaml.safe_load(_read_text(p))
    except yaml.YAMLError as exc:
        raise InputError("map", str(p), f"not valid YAML: {exc}") from None
    if not isinstance(doc, dict):
        raise InputError("map", str(p), "YAML must be a mapping of keys (image, resolution, ...)")
    if "image" not in doc:
        raise InputError("yaml.image", None, "missing required key")
    if not isinstance(doc["image"], str) or not doc["image"]:
        raise InputError("yaml.image", doc["image"], "must be a file name")
    image = Path(doc["image"])
    if not image.is_absolute():
        image = p.parent / image
    if not image.is_file():
        raise InputError("yaml.image", str(image), "no such image file")
    resolution = _yaml_number(doc, "resolution")
    if resolution <= 0:
        raise InputError("yaml.resolution", resolution, "must be > 0")
    if "origin" not in doc:
        raise InputError("yaml.origin", None, "missing required key")
    origin = doc["origin"]
    if (not isinstance(origin, (list, tuple)) or len(origin) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                       for v in origin)):
        raise InputError("yaml.origin", origin, "must be [x, y, yaw], three finite numbers")
    if origin[2] != 0:
        raise InputError("yaml.origin", origin, "a non-zero yaw (rotated map) is not supported")
    occ_t = _yaml_number(doc, "occupied_thresh")
    free_t = _yaml_number(doc, "free_thresh")
    for key, value in (("occupied_thresh", occ_t), ("free_thresh", free_t)):
        if not 0.0 <= value <= 1.0:
            raise InputError(f"yaml.{key}", value, "must be in [0, 1]")
    if free_t >= occ_t:
        raise InputError("yaml.free_thresh", free_t, f"must be < occupied_thresh ({occ_t})")
    if "negate" not in doc:
        raise InputError("yaml.negate", None, "missing required key")
    negate = doc["negate"]
    if isinstance(negate, bool):
        pass
    elif isinstance(negate, int) and negate in (0, 1):
        negate = bool(negate)
    else:
        raise InputError("yaml.negate", negate, "must be 0, 1, true or false")
    mode = doc.get("mode", "trinary")
    if mode not in ROS_MODES:
        raise InputError("yaml.mode", mode, f"must be one of {', '.join(ROS_MODES)}")

    rgb, alpha, maxval = _image_channels(image, "yaml.image")
    if mode == "trinary" and alpha is not None:
        shade = (rgb.sum(axis=2) + alpha) / 4.0 / maxval
    else:
        shade = rgb.mean(axis=2) / maxval
    if mode == "raw":
        value = np.rint(shade * 255.0)
        occupied = value == 100
        free = value == 0
    else:
        prob = shade if negate else 1.0 - shade
        occupied = prob > occ_t
        free = prob < free_t
        if mode == "scale" and alpha is not None:
            opaque = alpha >= maxval
            occupied &= opaque
            free &= opaque
    blocked = ~free if not unknown_as_free else occupied
    occ = _check_grid(blocked[::-1], str(image))      # image row 0 is the map's top row
    return GridMap(occ, resolution=resolution, origin=(float(origin[0]), float(origin[1])),
                   name=p.stem)


def write_ros_yaml(grid_map: GridMap, path: Any) -> Path:
    """Write ``<stem>.yaml`` and ``<stem>.pgm`` next to it (trinary). Returns the image path."""
    import yaml
    from PIL import Image

    p = Path(path)
    image = p.with_suffix(".pgm")
    pixels = np.where(grid_map.occupancy[::-1], 0, 254).astype(np.uint8)
    Image.fromarray(pixels).save(image)
    doc = {
        "image": image.name,
        "mode": "trinary",
        "resolution": float(grid_map.resolution),
        "origin": [float(grid_map.origin[0]), float(grid_map.origin[1]), 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.25,
    }
    p.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return image


# --------------------------------------------------------------------------- .npy and .txt
def read_npy(path: Any, *, resolution: float = 1.0) -> GridMap:
    p = _existing_file(path)
    try:
        arr = np.load(p, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise InputError("map", str(p), f"cannot read .npy: {exc}") from None
    if not isinstance(arr, np.ndarray):
        raise InputError("map", str(p), "must hold a single array")
    _check_grid(arr, str(p))
    if arr.dtype != bool:
        if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
            raise InputError("map", str(p), f"array dtype {arr.dtype} is not bool or numeric")
        if not np.all((arr == 0) | (arr == 1)):
            raise InputError("map", str(p), "numeric arrays must hold only 0 and 1")
    return GridMap(arr.astype(bool), resolution=resolution, name=p.stem)


def write_npy(grid_map: GridMap, path: Any) -> None:
    np.save(Path(path), np.asarray(grid_map.occupancy, dtype=bool), allow_pickle=False)


def parse_text_grid(text: str, source: str = "txt") -> np.ndarray:
    lines = text.split("\n")
    while lines and not lines[-1].strip():
        lines.pop()
    rows = []
    for n, line in enumerate(lines, start=1):
        row = "".join(line.split())
        if not row:
            raise InputError(f"txt line {n}", line, f"blank line inside the grid of {source}")
        if set(row) - {"0", "1"}:
            raise InputError(f"txt line {n}", line[:40], "only 0 (free) and 1 (blocked) allowed")
        if rows and len(row) != len(rows[0]):
            raise InputError(f"txt line {n}", line[:40],
                             f"has {len(row)} cells, line 1 has {len(rows[0])}")
        rows.append([c == "1" for c in row])
    if not rows:
        raise InputError("map", source, "map has no cells (empty file)")
    return np.array(rows, dtype=bool)


def read_text_grid(path: Any, *, resolution: float = 1.0) -> GridMap:
    p = _existing_file(path)
    return GridMap(parse_text_grid(_read_text(p), str(p)), resolution=resolution, name=p.stem)


def write_text_grid(grid_map: GridMap, path: Any) -> None:
    rows = ["".join("1" if c else "0" for c in row) for row in grid_map.occupancy]
    Path(path).write_text("\n".join(rows) + "\n", encoding="ascii")


# --------------------------------------------------------------------------- dispatch
def file_suffix(path: Any) -> str:
    """The lower-case extension of ``path`` (``""`` when it has none)."""
    return Path(os.fspath(path)).suffix.lower()


def save_map(grid_map: GridMap, path: Any) -> None:
    """Write ``grid_map`` in the format given by the extension of ``path`` (see module docstring).

    ``.yaml``/``.yml`` also writes ``<stem>.pgm`` beside it. Other formats drop resolution/origin."""
    if not isinstance(grid_map, GridMap):
        raise InputError("grid_map", type(grid_map).__name__, "must be a GridMap")
    ext = file_suffix(path)
    writers = {".map": write_movingai_map, ".yaml": write_ros_yaml, ".yml": write_ros_yaml,
               ".png": write_image, ".pgm": write_image, ".npy": write_npy, ".txt": write_text_grid}
    if ext not in writers:
        raise InputError("path", str(path), f"unknown map format {ext!r} (known: {', '.join(EXTENSIONS)})")
    try:
        writers[ext](grid_map, path)
    except OSError as exc:
        raise InputError("path", str(path), f"cannot write: {exc.strerror or exc}") from None
