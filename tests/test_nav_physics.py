"""The physics backends run the same controller as the kinematic runner: on two scenarios the
native MuJoCo episodes arrive as the kinematic ones do, without contact, and the replay of a
physics episode reproduces the commands it sent."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from ghho_jax.nav import replay  # noqa: E402
from ghho_jax.nav.navigate import navigate  # noqa: E402
from ghho_jax.scenarios import get_scenario  # noqa: E402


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
