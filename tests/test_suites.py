"""What ``ghho-dwa eval`` needs outside the repository: the bundled MovingAI maps resolve by name
(and equal tests/data's files), the wheel's build config ships them, the suites are package modules
that ``cmd_eval`` calls directly with no ``eval/`` or ``tests/`` path, and ``eval/`` holds thin
scripts over them. Cheap checks only: no planner runs."""
from __future__ import annotations

import ast
import importlib
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ghho_jax.errors import InputError
from ghho_jax.maps import (MOVINGAI_PREFIX, builtin_names, load_map, movingai_map, movingai_names,
                           movingai_scen, read_movingai_map, read_scen)

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"


def test_bundled_movingai_names_resolve_to_the_test_maps():
    names = movingai_names()
    assert names == sorted(MOVINGAI_PREFIX + p.stem for p in DATA.glob("*.map"))
    for name in names:
        bare = name.removeprefix(MOVINGAI_PREFIX)
        ref = read_movingai_map(DATA / f"{bare}.map")
        gm = load_map(name)
        assert gm.name == ref.name == bare and gm.resolution == 1.0
        np.testing.assert_array_equal(gm.occupancy, ref.occupancy)
        assert movingai_scen(name) == read_scen(DATA / f"{bare}.scen")
    assert load_map("movingai:room-32-32-4", resolution=0.05).resolution == 0.05
    assert movingai_map("movingai:room-32-32-4").shape == (32, 32)
    assert not set(names) & set(builtin_names())       # no start/goal: not in `ghho-dwa maps`


@pytest.mark.parametrize("bad", ["movingai:nope", "movingai:", "movingai:../paper-20"])
def test_unknown_movingai_name_is_an_input_error(bad):
    with pytest.raises(InputError, match="unknown bundled MovingAI map"):
        load_map(bad)
    with pytest.raises(InputError, match="unknown bundled MovingAI map"):
        movingai_scen(bad)


def test_the_wheel_ships_the_package_with_its_map_data():
    """hatchling's ``packages = ["ghho_jax"]`` takes every file under ghho_jax/ that git tracks
    (nothing of it is ignored): the bundled maps are in the package folder."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert cfg["tool"]["hatch"]["build"]["targets"]["wheel"]["packages"] == ["ghho_jax"]
    assert cfg["project"]["scripts"]["ghho-dwa"] == "ghho_jax.cli:main"
    data = ROOT / "ghho_jax" / "maps" / "data" / "movingai"
    assert sorted(p.name for p in data.iterdir()) == sorted(
        p.name for p in DATA.iterdir() if p.suffix in (".map", ".scen"))


def test_eval_runs_package_suites_without_repository_paths():
    import ghho_jax.cli as cli

    assert set(cli.EVAL_SUITES) == {"global", "navigation", "physics"}
    for module, full, quick in cli.EVAL_SUITES.values():
        assert module.startswith("ghho_jax.suites.")
        assert callable(importlib.import_module(module).main)
        for arg in full + quick:
            assert "eval/" not in arg and "tests/" not in arg and not arg.endswith(".map"), arg
    src = Path(cli.__file__).read_text()
    assert "runpy" not in src and '/ "eval"' not in src and "parents[" not in src
    for module in {m for m, _, _ in cli.EVAL_SUITES.values()}:
        text = Path(importlib.import_module(module).__file__).read_text()
        for needle in ("parents[", '/ "tests"', '"tests/data', "from ghho_jax.cli"):  # top layer
            assert needle not in text, (module, needle)


@pytest.mark.parametrize("name", ["global_tables", "nav_suites"])
def test_eval_scripts_are_thin_wrappers(name):
    tree = ast.parse((ROOT / "eval" / f"{name}.py").read_text())
    assert ast.get_docstring(tree) and "eval/" in ast.get_docstring(tree)
    imports = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert f"ghho_jax.suites.{name}" in {n.module for n in imports if isinstance(n, ast.ImportFrom)}
    assert not [n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))]
    assert "sys.path" not in (ROOT / "eval" / f"{name}.py").read_text()


def test_readme_flag_needs_a_readme_in_the_working_directory(tmp_path, monkeypatch, capsys):
    from ghho_jax.suites import global_tables

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:                 # before any planner runs
        global_tables.main(["--quick", "--readme"])
    assert exc.value.code == 2 and "README.md" in capsys.readouterr().err
    with pytest.raises(InputError, match="README.md"):
        global_tables.update_readme("block")
    (tmp_path / "README.md").write_text(f"a\n{global_tables.README_START}\nold\n"
                                        f"{global_tables.README_END}\nb\n")
    global_tables.update_readme("new")
    assert (tmp_path / "README.md").read_text() == (f"a\n{global_tables.README_START}\nnew\n"
                                                    f"{global_tables.README_END}\nb\n")


def test_failure_class_figure_of_batch_files(tmp_path):
    from ghho_jax.errors import InputError
    from ghho_jax.suites.nav_suites import main

    runs = tmp_path / "nav"
    runs.mkdir()
    for planner, classes in (("dwa", {"reached": 1, "orbit": 2}), ("ghho-dwa", {"reached": 3})):
        (runs / f"s__{planner}.json").write_text(json.dumps(
            {"name": "s", "planner": planner, "profile": "qbot2e", "backend": "kinematic",
             "summary": {"classes": classes}}))
    png = tmp_path / "fig" / "classes.png"
    assert main(["classes", str(runs), "--png", str(png)]) == 0
    assert png.stat().st_size > 1000
    with pytest.raises(InputError, match="no batch files"):
        main(["classes", str(tmp_path / "fig"), "--png", str(png)])
