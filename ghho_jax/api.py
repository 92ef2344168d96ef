"""The public batched-evaluation API: ``evaluate(scenarios, planner, seeds, ...)`` runs a batch of
navigation episodes and returns an :class:`Evaluation` (per-episode rows, the summary with 95 %
intervals, the config, seeds and versions; ``to_json`` / ``to_frame``). The CLI, the notebooks and
``eval/nav_suites.py`` call it."""
from __future__ import annotations

import dataclasses
import json
import threading
from typing import Any, Sequence

from ghho_jax.nav.navigate import NavResult, navigate
from ghho_jax.nav.stats import summarise


def optimum_length(scenario: Any, radius: float, true_map: bool = False) -> float | None:
    """The any-angle optimum's length (m) on the scenario's known map (``true_map``: with its
    unknown boxes too, the shortest way that exists), keeping ``radius`` (m) from the
    obstacles; None when there is no such path."""
    from ghho_jax.reference.anyangle import anyangle

    gm = scenario.grid_map
    occ = scenario.true_occupancy() if true_map else gm.occupancy
    _, length = anyangle(occ, tuple(scenario.start), tuple(scenario.goal),
                         radius=radius / gm.resolution)
    return None if not (length < float("inf")) else length * gm.resolution


class Optima:
    """The any-angle optimum of each distinct scenario (:func:`optimum_length`), computed in a
    background thread from construction on and collected by :meth:`get`: the host-side optima
    (tens of ms each, in Python) run while JAX computes the episodes, which releases the
    interpreter lock, instead of after them. The lengths are the same either way. (Worker
    processes would also split the optima over cores, but a spawned worker re-imports the
    caller's main module, which breaks scripts without a ``__main__`` guard.)"""

    def __init__(self, scenarios: Sequence[Any], radius: float, true_map: bool = False):
        from concurrent.futures import ThreadPoolExecutor

        self._keys: dict[int, int] = {}
        distinct = []
        for sc in scenarios:
            if id(sc) not in self._keys:
                self._keys[id(sc)] = len(distinct)
                distinct.append(sc)
        self._stop = threading.Event()
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="ghho_jax-optima")
        self._future = self._pool.submit(self._run, distinct, radius, true_map)
        self._pool.shutdown(wait=False)

    def _run(self, scenarios: list, radius: float, true_map: bool) -> list:
        out = []
        for sc in scenarios:
            if self._stop.is_set():      # close(): the caller failed, nobody will read them
                break
            out.append(optimum_length(sc, radius, true_map))
        return out

    def close(self) -> None:
        """Stop after the optimum in progress (the process then exits without waiting for all)."""
        self._stop.set()

    def get(self, scenario: Any) -> float | None:
        return self._future.result()[self._keys[id(scenario)]]


def add_optimum(row: dict[str, Any], length: float | None, v_max: float,
                key: str = "optimum") -> dict[str, Any]:
    """``row`` with ``key`` (m, the optimum's length) and ``time_over_<key>`` (time to goal over
    length / v_max; reached episodes only)."""
    row[key] = length
    row[f"time_over_{key}"] = (row["time_s"] / (length / v_max)
                               if row.get("reached") and length else None)
    return row


def add_true_optimum(row: dict[str, Any], length: float | None, v_max: float) -> dict[str, Any]:
    """``row`` with ``true_optimum`` (m: the any-angle optimum on the true map, unknown boxes
    included) and ``time_over_true_optimum`` (:func:`add_optimum`). The known map's optimum
    ignores the detours that the boxes force on anyone; this one is the shortest way that exists,
    which a robot that must discover the boxes cannot be expected to drive either: the two
    bracket a fair reference."""
    return add_optimum(row, length, v_max, "true_optimum")


@dataclasses.dataclass
class Evaluation:
    """One evaluated batch. ``rows``: one dict per episode (:mod:`ghho_jax.nav.navigate` lists
    the fields) plus ``optimum`` (m) and ``time_over_optimum`` (time to goal over the optimum's
    length / v_max, reached episodes only); ``summary``: :func:`ghho_jax.nav.stats.summarise`."""

    planner: str
    profile: str
    backend: str
    seeds: list[int]
    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    config: dict[str, Any]
    versions: dict[str, str]
    wall_s: float
    timings: dict[str, float]
    result: NavResult = dataclasses.field(repr=False)

    def to_json(self) -> dict[str, Any]:
        """Everything but the raw result, JSON-ready."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "result"}
        return json.loads(json.dumps(d, default=_plain))

    def to_frame(self):
        """The rows as a pandas DataFrame when pandas is installed, else a dict of columns."""
        cols = sorted({k for r in self.rows for k in r})
        try:
            import pandas as pd
        except ImportError:
            return {k: [r.get(k) for r in self.rows] for k in cols}
        return pd.DataFrame(self.rows, columns=cols)


def _plain(v: Any) -> Any:
    import numpy as np

    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if dataclasses.is_dataclass(v):
        return dataclasses.asdict(v)
    return str(v)


def evaluate(scenarios: Any, planner: str, seeds: Sequence[int], *, profile: str = "paper",
             backend: str = "kinematic", overrides: dict[str, Any] | None = None,
             global_algo: str | None = None, global_config: dict[str, Any] | None = None,
             max_steps: int | None = None, traces: bool = False, devices: int | None = None,
             optimum: bool = True, true_optimum: bool = False) -> Evaluation:
    """Run ``planner`` on ``scenarios`` (one, or one per seed) for ``seeds`` and summarise
    (:func:`ghho_jax.nav.navigate.navigate` takes the same arguments). ``optimum``: also compute
    each scenario's any-angle optimum and the time over it; ``true_optimum``: also the optimum
    with the unknown boxes (the shortest way that exists; :func:`add_true_optimum`)."""
    from ghho_jax.nav.navigate import controller_config, scenario_list
    from ghho_jax.versions import package_versions

    optima = true = None
    if optimum and len(seeds) > 0:     # started first: they run beside the episodes (Optima)
        scs = scenario_list(scenarios, len(seeds))
        radius = controller_config(planner, profile or scs[0].profile, overrides).radius
        optima = Optima(scs, radius)
        if true_optimum:
            true = Optima(scs, radius, true_map=True)
    try:
        res = navigate(scenarios, planner, list(seeds), profile=profile, backend=backend,
                       overrides=overrides, global_algo=global_algo, global_config=global_config,
                       max_steps=max_steps, traces=traces, devices=devices)
    except BaseException:
        for o in (optima, true):
            if o is not None:
                o.close()
        raise
    cfg = res.config
    rows = []
    for sc, row in zip(res.scenarios, res.episodes):
        row = dict(row)
        if optima is not None:
            add_optimum(row, optima.get(sc), cfg.dwa.v_max)
        if true is not None:
            add_true_optimum(row, true.get(sc), cfg.dwa.v_max)
        rows.append(row)
    return Evaluation(planner=planner, profile=profile, backend=backend, seeds=list(res.seeds),
                      rows=rows, summary=summarise(rows),
                      config=json.loads(json.dumps(dataclasses.asdict(cfg), default=_plain)),
                      versions=package_versions(), wall_s=res.wall_s, timings=dict(res.timings),
                      result=res)
