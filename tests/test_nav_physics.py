"""The physics backends run the same controller as the kinematic runner: on two scenarios the
native MuJoCo episodes arrive as the kinematic ones do, without contact, and the replay of a
physics episode reproduces the commands it sent."""
from __future__ import annotations

import os

import numpy as np
import pytest

pytest.importorskip("mujoco")

from ghho_jax.nav import replay  # noqa: E402
from ghho_jax.nav.navigate import navigate  # noqa: E402
from ghho_jax.scenarios import get_scenario  # noqa: E402

from conftest import run_json_script, without_test_xla_opt  # noqa: E402


@pytest.mark.parametrize("name", ["unknown-1", "dynamic-1"])
def test_native_physics_arrives_like_the_kinematic_runner(name):
    sc = get_scenario(name)
    seeds = [0, 1]
    kin = navigate(sc, "ghho-dwa-replan", seeds, profile="qbot2e", global_algo="anyangle")
    phy = navigate(sc, "ghho-dwa-replan", seeds, profile="qbot2e", global_algo="anyangle",
                   backend="native")
    assert [e["reached"] for e in phy.episodes] == [e["reached"] for e in kin.episodes]
    assert all(e["reached"] for e in phy.episodes)
    assert not any(e["collision"] for e in phy.episodes)          # any MuJoCo contact counts
    assert all(e["gap"] > 0 for e in phy.episodes)
    for k, p in zip(kin.episodes, phy.episodes):                    # the same route, driven alike
        assert abs(p["length"] - k["length"]) < 0.1 * k["length"]
        assert abs(p["time_s"] - k["time_s"]) < 0.15 * k["time_s"]
    rep = replay.replay(phy, 0)
    v = phy.traces["valid"][0]
    # the replay's program is not the episode's: at the LLVM level 0 of `make test`
    # (tests/conftest.py) their last bits may differ and flip a near-tie between two samples
    # (1 step of 1149 on dynamic-1; at XLA's default level, what users run, none)
    assert replay.agreement(rep, phy.traces["v_cmd"][0][v], phy.traces["w_cmd"][0][v]) >= 0.995


@pytest.mark.slow
def test_a_physics_episode_does_not_depend_on_its_batch():
    """Seed 0 of ``dynamic-1`` alone and as the 7th of eight seeds: the same 300 physics steps,
    bit for bit, in MJX and in native MuJoCo. MJX's vmapped step gives a lane other last bits at
    another width (alone and in a batch of three these traces differed) and, at width 8, in
    lanes 6 and 7; so on the CPU MJX runs one episode a call and native MuJoCo at the
    controller's fixed width. In a subprocess at XLA's default optimisation level: the width
    dependence is the users' compilation (tests/conftest.py). ~90 s (MJX compiles)."""
    pytest.importorskip("mujoco.mjx")
    code = """
        import json, os
        import numpy as np
        from ghho_jax.nav.navigate import navigate
        from ghho_jax.scenarios import get_scenario

        sc = get_scenario("dynamic-1")
        same = {}
        for backend in ("mjx", "native"):
            kw = dict(profile="qbot2e", global_algo="anyangle", backend=backend, max_steps=300)
            a = navigate(sc, "ghho-dwa-replan", [0], **kw).traces
            b = navigate(sc, "ghho-dwa-replan", [5, 6, 7, 8, 9, 10, 0, 11], **kw).traces
            va, vb = a["valid"][0], b["valid"][6]
            same[backend] = [int(va.sum()), int(vb.sum())] + [
                bool(np.array_equal(a[k][0][va], b[k][6][vb]))
                for k in ("x", "y", "theta", "v_cmd", "w_cmd")]
        print(json.dumps({"same": same, "xla_flags": os.environ.get("XLA_FLAGS", "")}))
    """
    out = run_json_script(code, env={**os.environ, "XLA_FLAGS": without_test_xla_opt(
        os.environ.get("XLA_FLAGS", ""))})
    assert "optimization_level" not in out["xla_flags"]
    assert out["same"] == {b: [300, 300] + [True] * 5 for b in ("mjx", "native")}
