"""Scale-out through one entry point: planners and DWA episodes (plain and replanning) sharded over 4
forced host devices give exactly the single-device results (``ghho_jax.planners.common.sharded_call``);
``ghho-dwa eval --devices N`` reaches the evaluation scripts and their planner calls."""
from __future__ import annotations

import json
import os
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from conftest import run_json_script

ROOT = Path(__file__).resolve().parents[1]

PRELUDE = textwrap.dedent("""
    import os, sys, json
    os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
    import jax, numpy as np
    assert len(jax.devices()) == 4
""")


def run_py(code: str, tmp_path: Path) -> dict:
    return run_json_script(code, prelude=PRELUDE, timeout=600)


@pytest.mark.slow
def test_ghho_sharded_equals_single_device(tmp_path):
    out = run_py("""
        import dataclasses
        from ghho_jax.maps import builtin_scenario
        from ghho_jax.planners import common, hho
        from ghho_jax.planning import get_planner

        sc = builtin_scenario("paper-20")
        cfg = {"population": 8, "iterations": 8}
        seeds = list(range(6))

        def plan(**kw):
            rs = get_planner("ghho")(sc.grid_map, sc.start, sc.goal, seeds=seeds, config={**cfg, **kw})
            return [(r.path.tolist(), r.extra["curve"], r.extra["fitness"]) for r in rs], rs

        # the plain jit(vmap) of the seeds on one device (the code before sharding)
        params = common.make_params(hho.HHOParams, {**cfg, "chaotic_init": True, "segmented": True,
                                                    "mutation": True})
        spec, prob_np, prob_j, info = common.problem_for(sc.grid_map, sc.start, sc.goal, params)
        static = dataclasses.replace(params, **{f: getattr(type(params)(), f) for f in common.HOST_FIELDS})
        plain = jax.jit(lambda s, p: jax.vmap(lambda k: hho.run(static, spec, p, jax.random.key(k)))(s))
        ref = plain(np.arange(6, dtype=np.uint32), prob_j)
        one, rs = plan(devices=1, device_batch=0)     # 0: the whole shard at once, as plain
        res = {"plain": bool(np.array_equal(np.asarray(ref.curve), np.array([c for _, c, _ in one]))
                             and np.array_equal(np.asarray(ref.best_fit), np.array([f for _, _, f in one]))),
               "compile_first": rs[0].extra["compile_s"] > 0, "devices": rs[0].extra["devices"]}
        _, rs = plan(devices=1, device_batch=0)
        res["compile_cached"] = rs[0].extra["compile_s"] == 0.0
        # fixed vmap width: bit-identical whatever the device count (6 seeds on 4 devices: padded to 8)
        base, _ = plan(devices=1, device_batch=2)
        for n in (4, 3):
            got, rs = plan(devices=n, device_batch=2)
            res[str(n)] = got == base and rs[0].extra["devices"] == n
        print(json.dumps(res))
    """, tmp_path)
    assert out == {"plain": True, "compile_first": True, "devices": 1, "compile_cached": True,
                   "4": True, "3": True}


@pytest.mark.slow
def test_ghho_dwa_sharded_equals_single_device(tmp_path):
    out = run_py("""
        from ghho_jax.fusion import navigate
        from ghho_jax.scenarios import get_scenario

        sc = get_scenario("unknown-1")
        gc = {"population": 8, "iterations": 5}
        runs = {}
        for n in (1, 4, 3):   # 5 episodes: padded to 8 on 4 devices, to 6 on 3
            r = navigate(sc, "ghho-dwa", list(range(5)), max_steps=15, global_config={**gc, "devices": n},
                         devices=n)
            runs[n] = r
        base = runs[1]
        res = {str(n): all(np.array_equal(base.traces[k], r.traces[k]) for k in base.traces)
               and [e for e in r.episodes] == [e for e in base.episodes] for n, r in runs.items()}
        res["shape"] = list(base.traces["x"].shape)
        res["moved"] = bool(base.traces["valid"].any())
        print(json.dumps(res))
    """, tmp_path)
    assert out == {"1": True, "4": True, "3": True, "shape": [5, 15], "moved": True}


@pytest.mark.slow  # ~25 s on the 2-core machine: one DWA compile per device count
def test_replan_sharded_equals_single_device(tmp_path):
    # ghho-dwa-replan: every chunk's DWA batch goes through sharded_call; 3 episodes (padded to 4
    # on 4 devices), 3 s chunks, each episode replans once (the unknown block closes the gap)
    out = run_py("""
        import ghho_jax.replan as replan
        from ghho_jax.fusion import navigate_batch
        from ghho_jax.maps import GridMap
        from ghho_jax.planners import common
        from ghho_jax.scenarios import Scenario

        occ = np.zeros((12, 16), bool)
        occ[0:8, 7:9] = True                               # known wall with a gap at the top
        gm = GridMap(occ, resolution=0.5, name="gap")
        scs = [Scenario("gap", gm, s, (14, 1), np.array([[7, 8, 9, 10]]), np.zeros((0, 7)), "qbot2e", None,
                        "unknown block in the gap") for s in [(1, 1), (2, 5), (1, 10)]]
        orig = replan.run_replanning
        runs, raw = {}, {}
        for n in (1, 4):
            # devices forced here: navigate_batch does not forward its own `devices` to replan yet
            def wrapped(*a, n=n, **kw):
                kw.update(devices=n, chunk_s=3.0)
                raw[n] = orig(*a, **kw)
                return raw[n]
            replan.run_replanning = wrapped
            runs[n] = navigate_batch(scs, "ghho-dwa-replan", [0, 1, 2], global_algo="astar", max_steps=300,
                                     dwa_overrides={"nav_fixes": False}, devices=n)
        base = runs[1]
        res = {"4": all(np.array_equal(base.traces[k], runs[4].traces[k]) for k in base.traces)
               and runs[4].episodes == base.episodes
               and all(np.array_equal(raw[1][k], raw[4][k]) for k in raw[1])}
        res["replans"] = raw[1]["replans"].tolist()
        res["moved"] = bool(base.traces["valid"].any())
        # the chunks really ran through the mesh: compiled for 1 and for 4 devices
        res["meshes"] = sorted({len(k[-1]) for k in common._SHARDED if k[0][0] == "dwa-replan"})
        print(json.dumps(res))
    """, tmp_path)
    assert out == {"4": True, "replans": [1, 1, 1], "moved": True, "meshes": [1, 4]}


def test_bad_devices():
    from ghho_jax.errors import InputError
    from ghho_jax.planning import get_planner
    from ghho_jax.maps import builtin_scenario

    sc = builtin_scenario("paper-20")
    for bad in (0, 10_000, 1.5):
        with pytest.raises(InputError, match="devices"):
            get_planner("ghho")(sc.grid_map, sc.start, sc.goal, seeds=[0], config={"devices": bad})
        with pytest.raises(InputError, match="devices"):
            get_planner("aco")(sc.grid_map, sc.start, sc.goal, seeds=[0], config={"devices": bad})
    for bad in (-1, 2.5):
        with pytest.raises(InputError, match="device_batch"):
            get_planner("ghho")(sc.grid_map, sc.start, sc.goal, seeds=[0], config={"device_batch": bad})
    from ghho_jax.replan import run_replanning

    # device_batch 0 is the whole shard (planners.common.episode_device_batch), as for the planners
    for kw in ({"devices": 0}, {"devices": 10_000}, {"device_batch": -1}, {"device_batch": 2.5}):
        with pytest.raises(InputError, match=next(iter(kw))):   # before any chunk runs
            run_replanning([], None, np.zeros((0, 5)), np.zeros((0, 2)), [], 10, seeds=[],
                           global_config=None, **kw)


# --------------------------------------------------------------------------- ghho-dwa eval --devices
def _load_script(name: str) -> dict:
    import runpy

    return runpy.run_path(str(ROOT / "eval" / name))   # not as __main__: only its functions


def _one_line_error(code, err, *needles):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error:"), (code, err)
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def test_eval_devices_flag_reaches_the_scripts(capsys, monkeypatch):
    import runpy

    from ghho_jax.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["eval", "global", "--devices", "1", "--help"])
    assert exc.value.code == 0 and "--devices N" in capsys.readouterr().out
    seen = []
    monkeypatch.setattr(runpy, "run_path", lambda path, run_name=None: seen.append(list(sys.argv)))
    for what in ("global", "physics"):
        assert main(["eval", what, "--quick", "--devices", "1"]) == 0
    assert [Path(a[0]).name for a in seen] == ["global_tables.py", "physics_tables.py"]
    assert all(a[1:] == ["--quick", "--devices", "1"] for a in seen)
    seen.clear()
    assert main(["eval", "global"]) == 0 and seen[0][1:] == []      # no flag: the scripts' default
    # navigation_tables.py is edited elsewhere: until it takes --devices, `eval` refuses up front
    # (one line, before any script runs) instead of failing inside the script
    seen.clear()
    capsys.readouterr()
    code = main(["eval", "all", "--devices", "1"])
    if '"--devices"' in (ROOT / "eval" / "navigation_tables.py").read_text():
        assert code == 0 and [a[-2:] for a in seen] == [["--devices", "1"]] * 3
    else:
        _one_line_error(code, capsys.readouterr().err, "--devices", "navigation_tables.py")
        assert seen == []


def test_eval_bad_devices_is_one_line_error(capsys):
    from ghho_jax.cli import main

    for bad in ("0", "-1", "10000"):
        code = main(["eval", "global", "--devices", bad])
        _one_line_error(code, capsys.readouterr().err, "--devices", bad)
    with pytest.raises(SystemExit) as exc:           # not an integer: argparse, still one line
        main(["eval", "global", "--devices", "two"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error:") and "--devices" in err


def test_eval_scripts_pass_devices_to_the_planners(capsys):
    g = _load_script("global_tables.py")
    calls = []

    def fake(gm, start, goal, seeds, config):
        calls.append(dict(config))
        return []

    table = {"ghho": fake, "aco": fake, "astar": fake}
    for algo in table:
        g["run_algo"](table, algo, (algo, {}), None, (0, 0), (1, 1), [0], {"iterations": 3}, 2)
    g["run_algo"](table, "ghho", ("ghho", {}), None, (0, 0), (1, 1), [0], {"iterations": 3})
    assert [c.get("devices") for c in calls] == [2, 2, None, None]   # astar runs on the host
    # a real (tiny) GHHO batch through run_algo: the key reaches the planner and is honoured
    from ghho_jax.maps import builtin_scenario
    from ghho_jax.planning import planners

    sc = builtin_scenario("paper-20")
    (res,) = g["run_algo"](planners(), "ghho", ("ghho", {}), sc.grid_map, sc.start, sc.goal, [0],
                           {"population": 4, "iterations": 2}, 1)
    assert res.extra["devices"] == 1
    for script in ("global_tables.py", "physics_tables.py"):
        with pytest.raises(SystemExit) as exc:
            _load_script(script)["main"](["--devices", "0"])
        assert exc.value.code == 2 and "--devices 0" in capsys.readouterr().err
    kw = _load_script("physics_tables.py")["device_kwargs"]
    ghho = {"planner": "ghho-dwa", "global_algo": "ghho"}
    assert kw(ghho, None) == ({}, {})
    assert kw(ghho, 3) == ({"devices": 3}, {"devices": 3})
    assert kw({"planner": "ghho-dwa", "global_algo": "anyangle"}, 3) == ({"devices": 3}, {})
    assert kw({"planner": "dwa", "global_algo": None}, 3) == ({"devices": 3}, {})


# --------------------------------------------------------------------------- bench_navigation --state-dir
def test_bench_navigation_resumes_from_its_state_dir(tmp_path, capsys):
    """A run cut by ``--deadline`` goes on from ``--state-dir`` and ends with the results of an
    uncut run; a state directory of other arguments is refused."""
    main = _load_script("bench_navigation.py")["main"]
    base = ["--planner", "dwa", "--n", "6", "--chunk", "2", "--max-steps", "25", "--no-optima",
            "--single-pass", "--seed", "500"]
    whole, cut, state = tmp_path / "whole.json", tmp_path / "cut.json", tmp_path / "state"
    assert main(base + ["--json", str(whole)]) == 0
    # a deadline already passed: the process stops before its first chunk, its JSON says so
    assert main(base + ["--state-dir", str(state), "--deadline", "1e-3", "--json", str(cut)]) == 3
    assert json.loads(cut.read_text())["incomplete"]["chunks_done"] == 0
    assert "[resume] 0/3 chunks done" in capsys.readouterr().out
    assert main(base + ["--state-dir", str(state), "--json", str(cut)]) == 0
    assert len(list(state.glob("chunk_*.pkl"))) == 3
    # a third process finds every chunk done and runs none
    assert main(base + ["--state-dir", str(state), "--json", str(cut)]) == 0
    a, b = json.loads(whole.read_text())["episodes"], json.loads(cut.read_text())["episodes"]
    assert a["steps_each"] == b["steps_each"] and a["executed_steps"] == b["executed_steps"] > 0
    for k in ("reached", "collision", "stuck"):
        assert a[k] == b[k]
    with pytest.raises(SystemExit, match="max_steps"):
        main(base[:-2] + ["--seed", "500", "--max-steps", "30", "--state-dir", str(state)])
