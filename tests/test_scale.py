"""Scale-out through one entry point: planners and DWA episodes (plain and replanning) sharded over 4
forced host devices give exactly the single-device results (``ghho_jax.planners.common.sharded_call``);
``ghho-dwa eval --devices N`` reaches the evaluation suites and their planner calls."""
from __future__ import annotations

import json
import os
import textwrap
from pathlib import Path

import numpy as np
import pytest

from conftest import run_json_script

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
def test_navigation_sharded_equals_single_device(tmp_path):
    """The kinematic episodes (plain and replanning) over 1, 4 and 3 forced host devices give the
    same rows and traces: every segment's batch goes through one sharded call at a fixed vmap
    width, and replanning happens on the host per episode."""
    out = run_py("""
        from ghho_jax.maps import GridMap
        from ghho_jax.nav.navigate import navigate
        from ghho_jax.scenarios import Scenario

        occ = np.zeros((12, 16), bool)
        occ[0:8, 7:9] = True                               # known wall with a gap at the top
        gm = GridMap(occ, resolution=0.5, name="gap")
        scs = [Scenario("gap", gm, s, (14, 1), np.array([[7, 8, 9, 10]]), np.zeros((0, 7)),
                        "qbot2e") for s in [(1, 1), (2, 5), (1, 10)]]
        runs = {}
        for n in (1, 4, 3):
            runs[n] = navigate(scs, "ghho-dwa-replan", [0, 1, 2], global_algo="anyangle",
                               max_steps=300, devices=n)
        base = runs[1]
        res = {str(n): all(np.array_equal(base.traces[k], r.traces[k]) for k in base.traces)
               and r.episodes == base.episodes for n, r in runs.items()}
        res["replans"] = [e["replans"] for e in base.episodes]
        res["moved"] = bool(base.traces["valid"].any())
        print(json.dumps(res))
    """, tmp_path)
    assert out["1"] and out["4"] and out["3"] and out["moved"]
    assert min(out["replans"]) >= 0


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


# --------------------------------------------------------------------------- ghho-dwa eval --devices
def _load_script(name: str) -> dict:
    """The namespace of the suite module ``ghho_jax.suites.NAME`` (``name`` with ``.py``)."""
    import importlib

    return vars(importlib.import_module(f"ghho_jax.suites.{Path(name).stem}"))


def _one_line_error(code, err, *needles):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error:"), (code, err)
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def test_eval_devices_flag_reaches_the_scripts(capsys, monkeypatch):
    from ghho_jax.cli import main
    from ghho_jax.suites import global_tables, nav_suites

    with pytest.raises(SystemExit) as exc:
        main(["eval", "global", "--devices", "1", "--help"])
    assert exc.value.code == 0 and "--devices N" in capsys.readouterr().out
    seen = []
    for mod in (global_tables, nav_suites):
        monkeypatch.setattr(mod, "main", lambda argv, mod=mod: seen.append([mod.__name__, *argv]))
    for what in ("global", "navigation", "physics"):
        assert main(["eval", what, "--quick", "--devices", "1"]) == 0
    assert [a[0] for a in seen] == ["ghho_jax.suites.global_tables", "ghho_jax.suites.nav_suites",
                                    "ghho_jax.suites.nav_suites"]
    assert all(a[-2:] == ["--devices", "1"] for a in seen)
    assert "--quick" in seen[0] and seen[1][1] == "random" and seen[2][1] == "named"
    seen.clear()
    assert main(["eval", "global"]) == 0 and seen[0][1:] == []      # no flag: the suites' default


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


@pytest.mark.slow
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
    with pytest.raises(SystemExit) as exc:
        _load_script("global_tables.py")["main"](["--devices", "0"])
    assert exc.value.code == 2 and "--devices 0" in capsys.readouterr().err


