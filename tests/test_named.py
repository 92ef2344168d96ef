"""The named scenarios (Sec. 4.3-4.4), 20 global-planner seeds each, with the default robot
(the paper's Table 9 profile): the practical mode ``ghho-dwa-replan`` arrives without an
at-fault collision. One batch per map (the plans and the episodes batched). Every named
obstacle stands on both paper-50 corridors, so the practical mode meets and replans around
them; the fixture takes longer than pytest's default 600 s limit."""
from __future__ import annotations

import collections

import pytest

from ghho_jax.nav.navigate import navigate
from ghho_jax.scenarios import get_scenario, scenario_names

SEEDS = list(range(7000, 7020))        # not seeds any mechanism was tuned on


@pytest.fixture(scope="module")
def named_run():
    by = collections.defaultdict(list)
    paper50 = [n for n in scenario_names() if n != "lab"]
    for names in (paper50, ["lab"]):           # one batch per map
        scs = [get_scenario(n) for n in names for _ in SEEDS]
        res = navigate(scs, "ghho-dwa-replan", SEEDS * len(names), traces=False)
        for sc, e in zip(scs, res.episodes):
            by[sc.name].append(e)
    return by


@pytest.mark.suite
@pytest.mark.timeout(2400)        # the first test builds the fixture: 160 episodes, ~10-15 min
@pytest.mark.parametrize("name", scenario_names())
def test_named_scenario_is_reached_on_20_seeds(named_run, name):
    eps = named_run[name]
    assert len(eps) == 20
    reached = sum(e["reached"] for e in eps)
    assert not any(e["collision"] for e in eps), [e["failure"] for e in eps]
    assert reached >= 19, collections.Counter(e["failure"] for e in eps)
    assert min(e["gap"] for e in eps) > 0.0
