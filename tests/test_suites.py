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


def test_merge_joins_chunks_of_seeds_and_counts_distinct_episodes(tmp_path, capsys):
    """Chunks of one batch merge into one file whose summary is recomputed from the joined rows;
    the table says how many of the episodes differ (a deterministic plan repeats one)."""
    from ghho_jax.errors import InputError
    from ghho_jax.nav.stats import summarise
    from ghho_jax.suites.nav_suites import main

    def row(seed, reached, length):
        return {"seed": seed, "reached": reached, "collision": False, "way": True, "steps": 10,
                "replans": 0, "length": length, "time_s": 1.0 if reached else None, "gap": 0.1,
                "failure": "reached" if reached else "orbit"}

    chunks = {"c0": [row(0, True, 5.0), row(1, True, 5.0)], "c2": [row(2, False, 7.0)]}
    for folder, rows in chunks.items():
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "s__ghho-dwa__paper__kinematic.json").write_text(json.dumps(
            {"name": "s", "planner": "ghho-dwa", "profile": "paper", "backend": "kinematic",
             "seeds": [r["seed"] for r in rows], "episodes": rows, "summary": summarise(rows),
             "wall_s": 2.0, "command": f"nav_suites named --seeds {len(rows)} --seed0 "
                                       f"{rows[0]['seed']} --out {folder}"}))
    out = tmp_path / "all"
    assert main(["merge", str(out), str(tmp_path / "c0"), str(tmp_path / "c2")]) == 0
    merged = json.loads((out / "s__ghho-dwa__paper__kinematic.json").read_text())
    assert merged["seeds"] == [0, 1, 2] and merged["wall_s"] == 4.0
    assert merged["summary"]["reached"] == 2 and merged["summary"]["rated"] == 3
    assert merged["summary"]["distinct_episodes"] == 2
    assert "--seeds 3 --seed0 0" in merged["command"] and len(merged["chunk_commands"]) == 2
    capsys.readouterr()
    assert main(["table", str(out)]) == 0
    text = capsys.readouterr().out
    assert "2/3 (2 distinct)" in text
    with pytest.raises(InputError, match="two chunks"):
        main(["merge", str(tmp_path / "again"), str(tmp_path / "c0"), str(tmp_path / "c0")])


def test_true_optimum_is_added_to_a_stored_random_batch(tmp_path, capsys):
    """``nav_suites true-optimum FILE`` makes the file's scenarios again from its command and adds
    the optimum on the true map (unknown boxes included), never shorter than the known map's, and
    the time over it; the summary is recomputed."""
    from ghho_jax.api import optimum_length
    from ghho_jax.nav.stats import summarise
    from ghho_jax.scenarios import random_scenario
    from ghho_jax.suites.nav_suites import main

    gm = load_map("movingai:room-32-32-4")
    rows = []
    for seed in (20000, 20001):
        known = optimum_length(random_scenario(gm, seed, profile="qbot2e"), 0.176)
        rows.append({"seed": seed, "reached": True, "collision": False, "way": True, "steps": 10,
                     "replans": 0, "length": 40.0, "time_s": 80.0, "gap": 0.1,
                     "failure": "reached", "optimum": known,
                     "time_over_optimum": 80.0 / (known / 0.7)})
    f = tmp_path / "room-32-32-4__ghho-dwa-replan__qbot2e__kinematic.json"
    f.write_text(json.dumps(
        {"name": "room-32-32-4", "planner": "ghho-dwa-replan", "profile": "qbot2e",
         "backend": "kinematic", "seeds": [20000, 20001], "episodes": rows,
         "summary": summarise(rows), "config": {"dwa": {"radius": 0.176, "v_max": 0.7}},
         "command": "python -m ghho_jax.suites.nav_suites random --maps movingai:room-32-32-4 "
                    "--n 2 --seed0 20000 --planners ghho-dwa-replan --profile qbot2e"}))
    assert main(["true-optimum", str(f)]) == 0
    p = json.loads(f.read_text())
    for r in p["episodes"]:
        sc = random_scenario(gm, r["seed"], profile="qbot2e")
        assert r["true_optimum"] == optimum_length(sc, 0.176, true_map=True)
        assert r["true_optimum"] >= r["optimum"] - 1e-9
        assert r["time_over_true_optimum"] == pytest.approx(80.0 / (r["true_optimum"] / 0.7))
    assert p["summary"] == summarise(p["episodes"])
    assert "time_over_true_optimum" in p["summary"]
