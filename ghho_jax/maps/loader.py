"""Loading a map by name or path: :func:`load_map`. A built-in map name (see
:mod:`ghho_jax.maps.builtin`) wins over a file of the same name in the working directory, and so
does a bundled MovingAI map's name ``movingai:NAME`` (``movingai:room-32-32-4``, see
:func:`ghho_jax.maps.movingai_names`; the files ship in the package, so the name works wherever
the package is installed); a path is read by the reader of :mod:`ghho_jax.maps.io` for its
(case-insensitive) extension."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ghho_jax.errors import InputError
from ghho_jax.maps import io
from ghho_jax.maps.builtin import (builtin_names, builtin_scenario, is_builtin, is_movingai,
                                   movingai_map)
from ghho_jax.maps.gridmap import GridMap


def load_map(source: Any, *, resolution: float | None = None, unknown_as_free: bool = False,
             threshold: float = 0.5) -> GridMap:
    """A built-in map by name, a bundled MovingAI map (``movingai:NAME``), or a map file by path
    (dispatch on the extension).

    ``resolution`` (metres per cell, default 1.0) applies to the formats that keep none (``.map``,
    ``.png``, ``.pgm``, ``.npy``, ``.txt``) and to the bundled MovingAI maps; built-ins and
    ``.yaml`` carry their own and passing it for them is an error. ``unknown_as_free`` applies to ``.yaml``; ``threshold`` to plain images.
    """
    if is_builtin(source):
        if resolution is not None:
            raise InputError("resolution", resolution, f"built-in map {source!r} has its own")
        return builtin_scenario(source).grid_map
    if is_movingai(source):
        return movingai_map(source, resolution=1.0 if resolution is None else resolution)
    if isinstance(source, GridMap):
        return source
    if not isinstance(source, (str, os.PathLike)):
        raise InputError("map", source, "must be a built-in map name or a file path")
    ext = io.file_suffix(source)
    if not Path(os.fspath(source)).exists():
        hint = "" if ext else f" or built-in map name (built-ins: {', '.join(builtin_names())})"
        raise InputError("map", str(source), f"no such file{hint}")
    if ext not in io.EXTENSIONS:
        raise InputError("map", str(source),
                         f"unknown map format {ext or '(no extension)'!r} (known: {', '.join(io.EXTENSIONS)})")
    if ext in (".yaml", ".yml"):
        if resolution is not None:
            raise InputError("resolution", resolution, "a .yaml map sets its own resolution")
        return io.read_ros_yaml(source, unknown_as_free=unknown_as_free)
    res = 1.0 if resolution is None else resolution
    if ext == ".map":
        return io.read_movingai_map(source, resolution=res)
    if ext in (".png", ".pgm"):
        return io.read_image(source, threshold=threshold, resolution=res)
    if ext == ".npy":
        return io.read_npy(source, resolution=res)
    return io.read_text_grid(source, resolution=res)
