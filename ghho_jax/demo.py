"""The main job (``ghho-dwa demo``, run by ``make demo``).

It runs navigation on the default scenario, ``dynamic-1`` (``paper-50`` with an unknown box on
GHHO's route and a moving disc crossing it), with the default robot profile (the paper's Table 9),
on the **default physics backend** (``native`` MuJoCo on a CPU, ``mjx`` when JAX sees a GPU):

* physics rows: ``ghho-dwa-replan`` (the recommended mode: GHHO's route followed by progress, with
  recovery and replanning) and ``dwa`` (the traditional DWA aimed at the goal);
* kinematic rows (``kinematic=True``, the default): ``ghho-dwa-replan``, ``ghho-dwa`` (the paper's
  fusion: key points as subgoals) and ``ghho`` (the global path followed blindly).

It prints the table (time to goal, length, turns, clearance beyond the radius) with the any-angle
optimum, and writes to ``OUT``: ``metrics.json`` (rows, scenario, config, versions; written
atomically), ``path.png`` (map, obstacles, global path, the physics ``ghho-dwa-replan``
trajectory and the others), ``profiles.png`` (v, omega, theta over time, measured in physics) and
``demo.rrd``: a rerun recording of the physics ``ghho-dwa-replan`` episode with the DWA's candidate
rollouts, the chosen one, the sector fan and the cost terms at every step -- the controller
*replayed* over the recorded physics states (:mod:`ghho_jax.nav.replay`; its agreement with the
commands the run sent is in metrics.json). Open it with ``rerun OUT/demo.rrd``.
"""
from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from ghho_jax.errors import InputError

DEFAULT_SCENARIO = "dynamic-1"


def prepare_out_dir(out_dir: str | os.PathLike) -> Path:
    path = Path(out_dir)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError("--out", str(path), f"cannot create the output folder ({exc.strerror})") from None
    if not path.is_dir() or not os.access(path, os.W_OK):
        raise InputError("--out", str(path), "output folder is not writable")
    return path


def write_json_atomic(path: Path, payload: Any) -> None:
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o644)                  # mkstemp makes it 0600; a results file is public
        with os.fdopen(fd, "w") as fh:
            json.dump(payload, fh, indent=2, default=float)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def run_demo(out_dir: str | os.PathLike = "results/demo", quick: bool = False,
             scenario_name: str = DEFAULT_SCENARIO, profile: str | None = None,
             record: bool = True, backend: str | None = None,
             kinematic: bool = True) -> dict[str, Any]:
    """Run the demo (module docstring). ``backend`` None: the default physics backend;
    ``kinematic``: add the kinematic comparison rows; ``quick``: a small global search and at most
    600 steps (for tests)."""
    from tqdm.auto import tqdm

    from ghho_jax.nav import replay
    from ghho_jax.nav.navigate import GLOBAL_ALGOS, navigate
    from ghho_jax.plots import plot_path, plot_profiles
    from ghho_jax.reference import anyangle
    from ghho_jax.scenarios import DEFAULT_PROFILE, get_scenario
    from ghho_jax.sim import default_backend
    from ghho_jax.versions import package_versions

    out = prepare_out_dir(out_dir)
    backend = backend or default_backend()
    if backend not in ("native", "mjx"):
        raise InputError("backend", backend, "the demo's physics backend: native or mjx")
    profile = profile or DEFAULT_PROFILE
    sc = get_scenario(scenario_name)
    gm = sc.grid_map
    _, optimum_cells = anyangle(gm.occupancy, sc.start, sc.goal)
    optimum = optimum_cells * gm.resolution
    global_config = {"iterations": 40, "population": 20} if quick else {}
    max_steps = 600 if quick else None
    runs = [("ghho-dwa-replan", backend), ("dwa", backend)]
    if kinematic:
        runs += [("ghho-dwa-replan", "kinematic"), ("ghho-dwa", "kinematic"), ("ghho", "kinematic")]
    results = {}
    t_all = time.perf_counter()
    for planner, be in tqdm(runs, desc="demo", unit="run"):
        results[(planner, be)] = navigate(sc, planner, [0], profile=profile, backend=be,
                                          max_steps=max_steps, global_config=global_config)
    wall = time.perf_counter() - t_all
    rows = [dict(res.episodes[0], planner=planner, backend=be, note=res.note)
            for (planner, be), res in results.items()]
    print(f"\nscenario {sc.name} ({sc.description}), profile {profile}; "
          f"any-angle optimum {optimum:.2f} m")
    print(f"{'planner':<16} {'backend':<9} {'result':>10} {'time_s':>7} {'length':>8} {'turns':>6} "
          f"{'gap_m':>7} {'replans':>7} {'global plan':>17}")
    for r in rows:
        t = f"{r['time_s']:.1f}" if r["time_s"] is not None else "-"
        gap = f"{r['gap']:.3f}" if r["gap"] is not None else "-"
        # the global plan: its planner and its length (+ over the optimum); dwa has none
        algo = GLOBAL_ALGOS.get(r["planner"])
        g = r.get("global_length")
        plan = f"{algo} {g:.2f} (+{100 * (g / optimum - 1):.1f}%)" if algo and g else "-"
        print(f"{r['planner']:<16} {r['backend']:<9} {r['failure']:>10} {t:>7} {r['length']:>8.2f} "
              f"{r.get('turns', '-'):>6} {gap:>7} {r['replans']:>7} {plan:>17}")
    logs = {key: replay.episode_logs(res) for key, res in results.items()}
    key_main = ("ghho-dwa-replan", backend)
    main = logs[key_main][0] if logs[key_main] else None
    files: dict[str, str] = {}
    replay_info: dict[str, Any] = {}
    if main is not None:
        others = {f"{p} ({be})": lg[0].pose[:, :2] for (p, be), lg in logs.items()
                  if (p, be) != key_main and lg and lg[0].n_steps >= 2}
        files["path.png"] = str(plot_path(main, out / "path.png", others=others,
                                          title=f"{sc.name}: ghho-dwa-replan, {backend} physics"))
        files["profiles.png"] = str(plot_profiles(
            main.t, main.v, main.w, main.pose[:, 2], out / "profiles.png",
            title=f"ghho-dwa-replan, {backend} physics: measured v, ω, θ"))
        if record:
            from ghho_jax.record import record_episode

            res = results[key_main]
            t_rep = time.perf_counter()
            rep = replay.replay(res, 0)
            valid = np.asarray(res.traces["valid"][0]).astype(bool)
            agree = replay.agreement(rep, res.traces["v_cmd"][0][valid], res.traces["w_cmd"][0][valid])
            rec = record_episode(replay.attach(main, rep), out / "demo.rrd")
            files["demo.rrd"] = str(rec)
            replay_info = {
                "agreement": agree, "compared_with": ["v_cmd", "w_cmd"], "rows": int(len(rep.v)),
                "candidate_rows": int(len(rep.candidate_rows)),
                "candidates_per_row": int(len(rep.candidate_index)),
                "seconds": time.perf_counter() - t_rep, "rrd_bytes": os.path.getsize(rec)}
            print(f"replayed the controller at {replay_info['rows']} recorded states: its command "
                  f"equals the one the run sent at {100 * agree:.1f} % of the steps; "
                  f"{replay_info['candidates_per_row']} candidates per step; demo.rrd "
                  f"{replay_info['rrd_bytes'] / 1e6:.1f} MB")
    payload = {"scenario": sc.as_dict(), "profile": profile, "backend": backend,
               "optimum_m": optimum, "rows": rows, "wall_s": wall, "quick": quick,
               "global_config": global_config, "files": files, "replay": replay_info,
               "versions": package_versions()}
    write_json_atomic(out / "metrics.json", payload)
    files["metrics.json"] = str(out / "metrics.json")
    print("\nwrote " + ", ".join(files.values()))
    if "demo.rrd" in files:
        print(f"open the recording with: rerun {files['demo.rrd']}")
    return payload
