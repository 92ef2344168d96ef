"""Occupancy grids: :class:`GridMap`, the built-in maps and the file formats."""
from ghho_jax.maps.builtin import (MOVINGAI_PREFIX, BuiltinScenario, builtin_map, builtin_names,
                                   builtin_scenario, movingai_map, movingai_names, movingai_scen)
from ghho_jax.maps.gridmap import GridMap
from ghho_jax.maps.io import (ScenEntry, parse_movingai_map, read_image, read_movingai_map,
                              read_npy, read_ros_yaml, read_scen, read_text_grid, save_map,
                              write_ros_yaml)
from ghho_jax.maps.loader import load_map

__all__ = [
    "MOVINGAI_PREFIX", "BuiltinScenario", "GridMap", "ScenEntry", "builtin_map", "builtin_names",
    "builtin_scenario", "load_map", "movingai_map", "movingai_names", "movingai_scen", "parse_movingai_map", "read_image", "read_movingai_map", "read_npy",
    "read_ros_yaml", "read_scen", "read_text_grid", "save_map", "write_ros_yaml",
]
