"""The main job (``ghho-dwa demo``, run by ``make demo``).

It runs the fusion on the default scenario, ``dynamic-1`` (``paper-50`` with an unknown box and a
moving disc), on the **default physics backend** (:func:`ghho_jax.fusion_physics.check_physics_backend`
with None: ``native`` MuJoCo on a CPU, ``mjx`` when JAX sees a GPU), QBot 2e robot profile:

* physics rows: ``ghho-dwa`` (the paper's system) and ``dwa`` (traditional, goal only) -- the two
  planners the physics backends drive (:data:`ghho_jax.fusion_physics.PHYSICS_PLANNERS`);
* kinematic rows, for comparison (``kinematic=True``, the default): ``ghho-dwa`` on the kinematic
  model (Eqs. (14)-(16)) and ``ghho`` (the global path followed blindly: it has no physics
  version).

It prints the metrics table and writes to ``OUT``:

* ``metrics.json``: the rows (each with its ``backend``), the scenario, the config, the replay
  summary and the package versions (written atomically: a temporary file, then a rename, so an
  interrupted run leaves no half file);
* ``path.png``: the map, the unknown and moving obstacles, the global path, the physics
  ``ghho-dwa`` trajectory and the other rows' trajectories;
* ``profiles.png``: v, omega and theta over time of the physics ``ghho-dwa`` episode (like
  Figs. 13-15; measured velocities);
* ``demo.rrd``: a rerun recording of the physics ``ghho-dwa`` episode with, at each step, the DWA's
  candidate rollouts, the chosen one, the sector fan and the chosen sample's cost terms. The
  episodes do not store those: they are *replayed* (:mod:`ghho_jax.replay`) at every recorded
  physics state, so the recording shows what the DWA decided at each recorded state (the replayed
  choice is checked against the command the physics run actually sent; ``replay.agreement`` in
  metrics.json). Candidates are thinned to :data:`ghho_jax.replay.POINT_BUDGET` points
  (:func:`ghho_jax.replay.auto_thinning`). Open it with ``rerun OUT/demo.rrd``.

The reference optimum (``anyangle``) is printed beside the rows.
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
DEFAULT_PROFILE = "qbot2e"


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
             scenario_name: str = DEFAULT_SCENARIO, profile: str = DEFAULT_PROFILE,
             record: bool = True, backend: str | None = None,
             kinematic: bool = True) -> dict[str, Any]:
    """Run the demo (module docstring). ``backend`` None: the default physics backend;
    ``kinematic``: add the kinematic comparison rows; ``quick``: a small global search and at most
    600 steps (for tests)."""
    import dataclasses

    from tqdm.auto import tqdm

    from ghho_jax import replay
    from ghho_jax.fusion import episode_logs, navigate
    from ghho_jax.fusion_physics import PHYSICS_PLANNERS, check_physics_backend
    from ghho_jax.plots import plot_path, plot_profiles
    from ghho_jax.reference import anyangle
    from ghho_jax.scenarios import get_scenario
    from ghho_jax.versions import package_versions

    out = prepare_out_dir(out_dir)
    backend = check_physics_backend(backend)
    sc = dataclasses.replace(get_scenario(scenario_name), profile=profile)
    gm = sc.grid_map
    _, optimum_cells = anyangle(gm.occupancy, sc.start, sc.goal)
    optimum = optimum_cells * gm.resolution
    global_config = {"iterations": 40, "population": 20} if quick else {}
    max_steps = 600 if quick else None
    runs = [(p, backend) for p in ("ghho-dwa", "dwa") if p in PHYSICS_PLANNERS]
    if kinematic:
        runs += [("ghho-dwa", "kinematic"), ("ghho", "kinematic")]
    results = {}
    t_all = time.perf_counter()
    for planner, be in tqdm(runs, desc="demo", unit="run"):
        results[(planner, be)] = navigate(sc, planner, [0], backend=be, max_steps=max_steps,
                                          global_config=global_config)
    wall = time.perf_counter() - t_all
    rows = [dict(res.episodes[0], planner=planner, backend=be)
            for (planner, be), res in results.items()]
    print(f"\nscenario {sc.name} ({sc.description}), profile {sc.profile}; "
          f"any-angle optimum {optimum:.2f} m")
    print(f"{'planner':<10} {'backend':<9} {'reached':>8} {'collision':>9} {'time_s':>7} "
          f"{'length':>8} {'turns':>6} {'sum|dθ|':>8} {'min_clear':>9}  reason")
    for r in rows:
        t = f"{r['time_s']:.1f}" if r["time_s"] is not None else "-"
        mc = f"{r['min_clearance']:.3f}" if r["min_clearance"] is not None else "-"
        print(f"{r['planner']:<10} {r['backend']:<9} {str(r['reached']):>8} {str(r['collision']):>9} "
              f"{t:>7} {r['length']:>8.2f} {r['turns']:>6} {r['smoothness']:>8.2f} {mc:>9}  "
              f"{r['reason'] or ''}")
    logs = {key: episode_logs(res) for key, res in results.items()}
    key_main = ("ghho-dwa", backend)
    main = logs[key_main][0] if logs[key_main] else None
    files: dict[str, str] = {}
    replay_info: dict[str, Any] = {}
    if main is not None:
        others = {f"{p} ({be})": lg[0].pose[:, :2] for (p, be), lg in logs.items()
                  if (p, be) != key_main and lg and lg[0].n_steps >= 2}
        files["path.png"] = str(plot_path(main, out / "path.png", others=others,
                                          title=f"{sc.name}: ghho-dwa, {backend} physics"))
        files["profiles.png"] = str(plot_profiles(
            main.t, main.v, main.w, main.pose[:, 2], out / "profiles.png",
            title=f"ghho-dwa, {backend} physics: measured v, ω, θ"))
        if record:
            from ghho_jax.record import record_episode

            res = results[key_main]
            t_rep = time.perf_counter()
            rep, valid = replay.replay_result(res, 0)
            nxt = ("v_cmd", "w_cmd") if "v_cmd" in res.traces else ("v", "w")
            agree = replay.agreement(rep, res.traces[nxt[0]][0][valid], res.traces[nxt[1]][0][valid])
            rec = record_episode(replay.attach(main, rep), out / "demo.rrd")
            files["demo.rrd"] = str(rec)
            replay_info = {
                "agreement": agree, "compared_with": list(nxt), "rows": int(len(rep.v)),
                "candidate_rows": int(len(rep.candidate_rows)),
                "candidates_per_row": int(len(rep.candidate_index)),
                "every": int(rep.candidate_rows[1] - rep.candidate_rows[0])
                if len(rep.candidate_rows) > 1 else 1,
                "sector": "chosen", "seconds": time.perf_counter() - t_rep,
                "rrd_bytes": os.path.getsize(rec)}
            print(f"replayed the DWA at {replay_info['rows']} recorded states: chosen (v, w) equals "
                  f"the recorded next command ({'/'.join(nxt)}) at {100 * agree:.1f} % of the steps; "
                  f"{replay_info['candidates_per_row']} candidates every {replay_info['every']} "
                  f"step(s); demo.rrd {replay_info['rrd_bytes'] / 1e6:.1f} MB")
    payload = {"scenario": sc.as_dict(), "backend": backend, "optimum_m": optimum, "rows": rows,
               "wall_s": wall, "quick": quick, "global_config": global_config, "files": files,
               "replay": replay_info, "versions": package_versions()}
    write_json_atomic(out / "metrics.json", payload)
    files["metrics.json"] = str(out / "metrics.json")
    print("\nwrote " + ", ".join(files.values()))
    if "demo.rrd" in files:
        print(f"open the recording with: rerun {files['demo.rrd']}")
    return payload
