"""Behaviour pins: the same seeds give the same results as when these values were recorded, so a
move or a refactor that changes what a planner or the controller computes fails here. One
planning case (GHHO, two seeds, a short budget) and one navigation case (the practical mode
through a door, the exact global plan). On the CPU (device_batch 4) the values are exact up to
the printing precision; a change of JAX or XLA version may move the last bits."""
from __future__ import annotations

import pytest

from test_nav import rooms


def test_ghho_lengths_are_pinned():
    from ghho_jax.maps import builtin_scenario
    from ghho_jax.planning import get_planner

    sc = builtin_scenario("paper-20")
    r = get_planner("ghho")(sc.grid_map, sc.start, sc.goal, seeds=[0, 1], config={"iterations": 40})
    assert [p.length for p in r] == pytest.approx([30.2355397746595, 29.012617216398702], rel=1e-9)


def test_a_navigation_episode_is_pinned():
    from ghho_jax.nav.navigate import navigate

    # the door at 1.55 m: with the door at 1.65 m the episode meets a near-tie of two samples
    # that the LLVM levels of `make test` (0) and `make test-all` (1) break differently
    res = navigate(rooms([(1.55, 0.7)]), "ghho-dwa-replan", [0], global_algo="anyangle",
                   traces=False)
    e = res.episodes[0]
    assert e["steps"] == 132
    assert e["time_s"] == pytest.approx(13.200014, abs=1e-5)
    assert e["length"] == pytest.approx(4.501999855041504, rel=1e-6)
