"""Rerun recordings: write a synthetic EpisodeLog, read the .rrd back with rerun.chunk.RrdReader."""
from __future__ import annotations

import builtins
import os
import sys

import numpy as np
import pytest

from ghho_jax.errors import InputError
from ghho_jax.maps.gridmap import GridMap
from ghho_jax.record import EpisodeLog

rr = pytest.importorskip("rerun")
from ghho_jax.record import read_summary, record_batch, record_episode  # noqa: E402

T, C, H, M = 12, 5, 4, 2
TIMED = ["/world/robot/footprint", "/world/robot/heading", "/world/dwa/candidates",
         "/world/dwa/chosen", "/world/dwa/sector", "/world/moving", "/plots/v", "/plots/w",
         "/plots/theta", "/plots/clearance", "/plots/cost/heading", "/plots/cost/sector"]
STATIC = ["/world/map", "/world/unknown", "/world/global_path", "/world/key_points",
          "/world/start", "/world/goal", "/world/trajectory", "/metrics"]


def make_log(name: str = "demo", **over) -> EpisodeLog:
    occ = np.zeros((8, 10), bool)
    occ[2:5, 4] = True
    gm = GridMap(occ, resolution=0.5, origin=(1.0, -1.0))
    rng = np.random.default_rng(0)
    t = np.arange(T) * 0.1
    pose = np.stack([np.linspace(1.3, 5.5, T), np.linspace(-0.7, 2.5, T), np.linspace(0, 1, T)], 1)
    parts = dict(
        grid_map=gm, t=t, pose=pose, v=np.linspace(0, 1, T), w=np.sin(t), clearance=np.ones(T),
        cost_terms={"heading": rng.random(T), "sector": rng.random(T)},
        chosen_traj=rng.random((T, H, 3)), candidates=rng.random((T, C, H, 2)),
        sector=np.tile([2.0, 0.3, 0.5], (T, 1)), moving_xy=rng.random((T, M, 2)) + 3,
        moving_radius=[0.3, 0.4], unknown_boxes_m=[[2.0, 2.0, 2.5, 2.5]],
        global_path_m=[[1.3, -0.7], [4.0, 1.0], [5.5, 2.5]], key_points_m=[[4.0, 1.0]],
        name=name, metrics={"reached": True, "path_length": 5.3})
    parts.update(over)
    return EpisodeLog(**parts)


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "episode.rrd"
    out = record_episode(make_log(), path)
    assert out == path and path.stat().st_size > 0
    return path, read_summary(path)


def test_entity_tree_and_row_counts(single):
    _, summary = single
    for ent in TIMED:
        assert summary[ent]["step"] == T, ent
        assert summary[ent]["sim_time"] == T, ent
    for ent in STATIC:
        assert summary[ent].get("static", 0) >= 1, ent
        assert "step" not in summary[ent], ent


def test_blueprint_saved(single):
    _, summary = single
    assert summary["__blueprints__"] == 1
    views = summary["__views__"]
    assert views.count("2D") == 1
    assert views.count("TimeSeries") == 5          # v, w, theta, clearance, cost terms


def test_per_step_batches_and_time_values(single):
    path, _ = single
    reader = rr.chunk.RrdReader(str(path))
    seen = {}
    for chunk in reader.stream():
        if not chunk.is_static and chunk.entity_path in (
                "/world/dwa/candidates", "/world/moving", "/plots/v"):
            seen[chunk.entity_path] = chunk.to_record_batch()
    strips = seen["/world/dwa/candidates"].column("LineStrips2D:strips").to_pylist()
    assert [len(s) for s in strips] == [C] * T
    assert all(len(strip) == H for s in strips for strip in s)
    pos = seen["/world/moving"].column("Points2D:positions").to_pylist()
    assert [len(p) for p in pos] == [M] * T
    v = seen["/plots/v"]
    assert v.column("step").to_pylist() == list(range(T))
    sim = np.array(v.column("sim_time").cast("int64").to_pylist())
    np.testing.assert_allclose(sim, np.arange(T) * 0.1e9, atol=1)   # nanoseconds
    vals = np.array([x[0] for x in v.column("Scalars:scalars").to_pylist()])
    np.testing.assert_allclose(vals, np.linspace(0, 1, T), atol=1e-6)


def test_optional_parts_absent(tmp_path):
    log = make_log(cost_terms={}, candidates=None, chosen_traj=None, sector=None, moving_xy=None,
                   moving_radius=None, clearance=None, metrics={}, key_points_m=None)
    summary = read_summary(record_episode(log, tmp_path / "min.rrd"))
    for ent in ("/world/dwa/candidates", "/world/dwa/chosen", "/world/dwa/sector",
                "/world/moving", "/plots/clearance", "/metrics", "/world/key_points"):
        assert ent not in summary
    assert summary["/plots/v"]["step"] == T
    assert summary["__views__"].count("TimeSeries") == 3


def test_nan_candidates_dropped(tmp_path):
    cand = np.random.default_rng(1).random((T, C, H, 2))
    cand[:, 0] = np.nan                             # a padded candidate slot
    path = record_episode(make_log(candidates=cand), tmp_path / "nan.rrd")
    for chunk in rr.chunk.RrdReader(str(path)).stream():
        if chunk.entity_path == "/world/dwa/candidates":
            strips = chunk.to_record_batch().column("LineStrips2D:strips").to_pylist()
            assert [len(s) for s in strips] == [C - 1] * T


def test_batch_one_subtree_per_episode(tmp_path):
    logs = [make_log("a"), make_log("b", cost_terms={}), make_log("c")]
    summary = read_summary(record_batch(logs, tmp_path / "batch.rrd"))
    for i in range(3):
        assert summary[f"/episodes/{i}/plots/v"]["step"] == T
        assert summary[f"/episodes/{i}/world/map"]["static"] == 1
        assert summary[f"/episodes/{i}/world/dwa/candidates"]["step"] == T
    assert "/episodes/1/plots/cost/heading" not in summary
    assert "/episodes/3/plots/v" not in summary
    assert not any(k.startswith("/world") or k.startswith("/plots") for k in summary)
    assert summary["__views__"].count("2D") == 3


def test_bad_paths_raise_input_error(tmp_path):
    log = make_log()
    with pytest.raises(InputError, match="path"):
        record_episode(log, tmp_path / "missing_dir" / "x.rrd")
    with pytest.raises(InputError, match=r"\.rrd"):
        record_episode(log, tmp_path / "x.txt")
    with pytest.raises(InputError, match="directory"):
        d = tmp_path / "d.rrd"
        d.mkdir()
        record_episode(log, d)
    (tmp_path / "afile").write_text("x")
    with pytest.raises(InputError, match="not a directory"):
        record_episode(log, tmp_path / "afile" / "x.rrd")
    if os.path.isdir("/sys"):                    # unwritable even for root
        with pytest.raises(InputError, match="cannot be written"):
            record_episode(log, "/sys/ghho_test.rrd")
    if os.geteuid() != 0:                        # root can write anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            with pytest.raises(InputError, match="cannot be written"):
                record_episode(log, ro / "x.rrd")
        finally:
            ro.chmod(0o700)
    with pytest.raises(InputError, match="logs"):
        record_batch([], tmp_path / "e.rrd")
    with pytest.raises(InputError, match="log"):
        record_episode({"t": [0]}, tmp_path / "e.rrd")


def test_missing_rerun_gives_clear_import_error(tmp_path, monkeypatch):
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "rerun" or name.startswith("rerun."):
            raise ImportError("No module named 'rerun'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(ImportError, match="rerun-sdk"):
        record_episode(make_log(), tmp_path / "x.rrd")


def test_record_module_imports_without_rerun():
    code = ("import sys; sys.modules['rerun'] = None; sys.modules['rerun.blueprint'] = None\n"
            "import ghho_jax.record as r, ghho_jax.plots as p\n"
            "print('ok', hasattr(r, 'EpisodeLog'))")
    import subprocess

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "ok True" in out.stdout


@pytest.mark.parametrize("over, field", [
    (dict(pose=np.zeros((T, 2))), "pose.shape"),
    (dict(v=np.zeros(T + 1)), "v.shape"),
    (dict(t=np.arange(T)[::-1] * 1.0), "t"),
    (dict(candidates=np.zeros((T, C, H, 3))), "candidates.shape"),
    (dict(chosen_traj=np.zeros((T - 1, H, 2))), "chosen_traj.shape"),
    (dict(sector=np.zeros((T, 2))), "sector.shape"),
    (dict(moving_radius=[0.3]), "moving_xy.shape"),
    (dict(moving_radius=None), "moving_radius"),
    (dict(unknown_boxes_m=[[2, 2, 1, 3]]), "unknown_boxes_m"),
    (dict(cost_terms={"a/b": np.zeros(T)}), "cost_terms"),
    (dict(robot_radius=-1.0), "robot_radius"),
    (dict(grid_map=np.zeros((3, 3))), "grid_map"),
    (dict(v=[np.nan] * T), "v"),
])
def test_episode_log_validation(over, field):
    with pytest.raises(InputError) as err:
        make_log(**over)
    assert err.value.field == field


# --------------------------------------------------------------------------- episodes and replay
def small_scenario():
    """6 m x 4 m, 0.25 m cells, QBot 2e: a known block, an unknown box behind it, a moving disc
    crossing near the goal."""
    from ghho_jax.scenarios import Scenario

    occ = np.zeros((16, 24), bool)
    occ[5:11, 11:13] = True
    gm = GridMap(occ, 0.25)
    unknown = np.array([[16, 7, 18, 9]])
    moving = np.array([[19.0, 2.0, 19.0, 14.0, 0.2, 0.15, 0.0]])
    return Scenario("small", gm, (2, 8), (21, 8), unknown, moving, "qbot2e")


@pytest.fixture(scope="module")
def kinematic_run():
    """A real kinematic ghho-dwa episode of ``small_scenario`` (the exact any-angle plan as the
    global path, for speed)."""
    from ghho_jax.nav.navigate import navigate

    return navigate(small_scenario(), "ghho-dwa", [0], global_algo="anyangle", max_steps=150)


def test_episode_log_of_a_result(kinematic_run):
    from ghho_jax.record import episode_log

    res = kinematic_run
    log = episode_log(res, 0)
    n = int(res.traces["valid"][0].sum())
    assert log.n_steps == n + 1                              # the start, then every step
    np.testing.assert_allclose(log.unknown_boxes_m, [[4.0, 1.75, 4.5, 2.25]])
    assert log.moving_xy.shape == (n + 1, 1, 2)
    assert log.robot_radius == pytest.approx(0.176) and log.metrics["seed"] == 0
    assert log.key_points_m is not None and log.goal_m is not None
    with pytest.raises(InputError, match="index"):
        episode_log(res, 5)


def test_replay_reproduces_the_kinematic_episode(kinematic_run):
    """The replayed command at observation i is the (v, w) recorded at step i (100 %: the
    controller is a pure function of its state and what it observed)."""
    from ghho_jax.nav import replay

    res = kinematic_run
    rep = replay.replay(res, 0, every=1)
    v = res.traces["valid"][0].astype(bool)
    n = int(v.sum())
    assert n > 50 and len(rep.v) == n + 1
    assert replay.agreement(rep, res.traces["v"][0][v], res.traces["w"][0][v]) == 1.0
    np.testing.assert_allclose(rep.target[:n], np.stack([res.traces["target_x"][0][v],
                                                         res.traces["target_y"][0][v]], 1), atol=1e-6)
    cfg = res.config.dwa
    nv, nw = cfg.samples
    assert rep.candidates.shape == (n + 1, nv * nw, cfg.n_steps + 1, 2)
    np.testing.assert_allclose(rep.candidates[:, :, 0],
                               np.repeat(rep.trajectory[:, None, 0, :2], nv * nw, 1), atol=1e-6)
    assert rep.sector.shape == (n + 1, 3)


@pytest.mark.slow
def test_replay_thinning_and_every(kinematic_run):
    from ghho_jax.nav import replay

    res = kinematic_run
    rep = replay.replay(res, 0, every=4, max_candidates=40)
    full = replay.replay(res, 0, every=1)
    assert len(rep.candidate_index) <= 40 and rep.candidate_rows[1] == 4
    np.testing.assert_allclose(rep.v, full.v)
    assert replay.thinned_index((11, 21), None).tolist() == list(range(231))
    idx = replay.thinned_index((11, 21), 56)
    assert len(idx) <= 56 and 0 in idx and 230 in idx
    dwa = res.config.dwa
    assert replay.auto_thinning(dwa, 100) == (1, None)
    every, most = replay.auto_thinning(dwa, 5000)
    assert (5000 / every) * most * (dwa.n_steps + 1) <= replay.POINT_BUDGET * 1.01
    with pytest.raises(InputError, match="every"):
        replay.replay(res, 0, every=0)


def test_recording_carries_candidates(kinematic_run, tmp_path):
    """episode_logs(candidates=True) -> .rrd with candidates, chosen and sector at every step."""
    from ghho_jax.nav.replay import episode_logs

    res = kinematic_run
    log = episode_logs(res, candidates=True)[0]      # within budget: every step, all samples
    n = log.n_steps
    assert log.candidates.shape[:2] == (n, 231) and log.chosen_traj.shape[0] == n
    path = record_episode(log, tmp_path / "cand.rrd")
    summary = read_summary(path)
    for ent in ("/world/dwa/candidates", "/world/dwa/chosen", "/world/dwa/sector",
                "/plots/cost/heading", "/plots/cost/sector", "/plots/cost/score", "/plots/v"):
        assert summary[ent]["step"] == n, ent
        assert summary[ent]["sim_time"] == n, ent
    plain = episode_logs(res)[0]
    assert plain.candidates is None and plain.sector is None and not plain.cost_terms


@pytest.mark.slow
def test_cli_navigate_record_has_candidates(tmp_path):
    from ghho_jax.cli import main

    out = tmp_path / "nav.rrd"
    rc = main(["navigate", "--scenario", "dynamic-1", "--planner", "dwa", "--max-steps", "40",
               "--record", str(out), "--json"])
    assert rc == 0
    summary = read_summary(out)
    steps = summary["/episodes/0/plots/v"]["step"]
    assert steps == 41                                   # the start and 40 steps
    for ent in ("candidates", "chosen"):
        assert summary[f"/episodes/0/world/dwa/{ent}"]["step"] == steps, ent
    assert "/episodes/0/world/dwa/sector" not in summary          # traditional DWA: no sector
    assert summary["/episodes/0/plots/cost/heading"]["step"] == steps
    assert "/episodes/0/plots/cost/sector" not in summary
