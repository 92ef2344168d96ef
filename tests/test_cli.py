"""The command line: output shapes, exit codes and one-line errors for bad input."""
from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ghho_jax.cli import main

DATA = Path(__file__).parent / "data"


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, *needles):
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("error:")
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    assert "Traceback" not in err


def test_plan_json_astar_movingai(capsys):
    code, out, err = run_cli(capsys, "plan", "--map", str(DATA / "room-32-32-4.map"), "--start", "21", "14",
                             "--goal", "9", "0", "--algo", "astar", "--json")
    assert code == 0, err
    obj = json.loads(out)
    assert set(obj) >= {"map", "algo", "start", "goal", "runs", "versions"}
    assert obj["start"] == [21, 14] and obj["goal"] == [9, 0]
    (run,) = obj["runs"]
    assert run["success"] is True
    # .scen line: 21 14 -> 9 0 has optimal length 23.65685425
    assert abs(run["length"] - 23.65685425) < 1e-6
    assert run["path"][0] == [21.0, 14.0] and run["path"][-1] == [9.0, 0.0]
    assert "jax" in obj["versions"] and "numpy" in obj["versions"]


def test_plan_runs_and_seeds(capsys):
    code, out, _ = run_cli(capsys, "plan", "--map", "paper-20", "--algo", "anyangle", "--runs", "3", "--seed",
                           "5", "--json")
    assert code == 0
    runs = json.loads(out)["runs"]
    assert [r["seed"] for r in runs] == [5, 6, 7]
    assert len({r["length"] for r in runs}) == 1  # deterministic planner


def test_plan_table_output(capsys):
    code, out, _ = run_cli(capsys, "plan", "--map", "paper-20", "--algo", "astar")
    assert code == 0
    assert "length" in out and "True" in out


def test_maps_lists_builtins(capsys):
    code, out, _ = run_cli(capsys, "maps", "--json")
    assert code == 0
    names = {r["name"] for r in json.loads(out)}
    assert {"paper-20", "paper-40", "paper-50", "lab"} <= names


def test_unreachable_goal_is_success_false(capsys, tmp_path):
    grid = np.zeros((5, 5), dtype=int)
    grid[:, 2] = 1  # a wall splits the map
    path = tmp_path / "split.txt"
    path.write_text("\n".join("".join(str(v) for v in row) for row in grid) + "\n")
    for algo in ("astar", "anyangle"):
        code, out, err = run_cli(capsys, "plan", "--map", str(path), "--start", "0", "0", "--goal", "4", "4",
                                 "--algo", algo, "--json")
        assert code == 0, err
        (run,) = json.loads(out)["runs"]
        assert run["success"] is False and run["reason"]
        assert run["path"] == []


@pytest.mark.parametrize("argv, needles", [
    (["plan", "--map", "paper-20", "--algo", "nope"], ["algo", "nope"]),
    (["plan", "--map", "paper-20", "--algo", "astar", "--start", "-1", "0"], ["start", "outside"]),
    (["plan", "--map", "paper-20", "--algo", "astar", "--goal", "20", "3"], ["goal", "outside"]),
    (["plan", "--map", "paper-20", "--algo", "astar", "--start", "nan", "0"], ["start"]),
    (["plan", "--map", "paper-20", "--algo", "astar", "--runs", "0"], ["runs"]),
    (["plan", "--map", "paper-20", "--algo", "astar", "--seed", "-3"], ["seed"]),
    (["plan", "--map", "no/such/file.map", "--algo", "astar", "--start", "0", "0", "--goal", "1", "1"],
     ["no/such/file.map"]),
    (["plan", "--map", "nosuchbuiltin", "--algo", "astar", "--start", "0", "0", "--goal", "1", "1"],
     ["nosuchbuiltin"]),
    (["plan", "--map", str(DATA / "room-32-32-4.map"), "--algo", "astar"], ["start"]),
])
def test_bad_input_one_line(capsys, argv, needles):
    code, _, err = run_cli(capsys, *argv)
    assert_one_line_error(code, err, *needles)


def test_start_on_blocked_cell(capsys):
    from ghho_jax.maps import builtin_scenario

    occ = builtin_scenario("paper-20").grid_map.occupancy
    y, x = map(int, np.argwhere(occ)[0])
    code, _, err = run_cli(capsys, "plan", "--map", "paper-20", "--algo", "astar", "--start", str(x), str(y))
    assert_one_line_error(code, err, "start", "blocked")


def test_malformed_map_file(capsys, tmp_path):
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nheight 4\nwidth 4\nmap\n....\n..\n")
    code, _, err = run_cli(capsys, "plan", "--map", str(bad), "--algo", "astar", "--start", "0", "0",
                           "--goal", "1", "1")
    assert_one_line_error(code, err, "map")


def test_usage_error_is_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["plan", "--map", "paper-20"])  # --algo missing
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error:")


def test_module_entry_point_help():
    proc = subprocess.run([sys.executable, "-m", "ghho_jax", "plan", "--help"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0
    assert "examples:" in proc.stdout and "--algo" in proc.stdout


def test_length_matches_metrics(capsys):
    from ghho_jax.maps import builtin_scenario
    from ghho_jax.metrics import path_length

    code, out, _ = run_cli(capsys, "plan", "--map", "paper-40", "--algo", "anyangle", "--json")
    assert code == 0
    (run,) = json.loads(out)["runs"]
    pts = np.asarray(run["path"]) + 0.5
    res = builtin_scenario("paper-40").grid_map.resolution
    assert math.isclose(path_length(pts, res), run["length"], rel_tol=1e-6)


def test_every_command_has_help_with_examples(capsys):
    for cmd in ("plan", "navigate", "maps", "demo", "eval"):
        with pytest.raises(SystemExit) as exc:
            main([cmd, "--help"])
        assert exc.value.code == 0
        assert "examples:" in capsys.readouterr().out, cmd


def test_versions_name_the_package_source_by_a_digest_that_follows_its_code(tmp_path):
    import importlib.util
    import shutil

    from ghho_jax.versions import package_versions

    digest = package_versions()["ghho_jax_source"]
    assert len(digest) == 12 and int(digest, 16) >= 0

    def digest_of(root):
        spec = importlib.util.spec_from_file_location(f"v{id(root)}", root / "versions.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod.source_digest()

    pkg = pathlib.Path(__file__).resolve().parents[1] / "ghho_jax"
    copy = tmp_path / "a" / "ghho_jax"
    shutil.copytree(pkg, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert digest_of(copy) == digest                      # the same code, wherever it lies
    (copy / "geometry.py").write_text((copy / "geometry.py").read_text() + "\n# changed\n")
    assert digest_of(copy) != digest
