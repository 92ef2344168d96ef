"""Rerun recordings: write a synthetic EpisodeLog, read the .rrd back with rerun.chunk.RrdReader."""
from __future__ import annotations

import builtins
import os
import sys

import numpy as np
import pytest

from ghho_jax.errors import InputError
from ghho_jax.maps.gridmap import GridMap
from ghho_jax.record import EpisodeLog, episode_log_from_traces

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


def test_episode_log_from_traces():
    from ghho_jax.dwa.episode import EpisodeResult, Traces
    from ghho_jax.dwa.world import make_world

    gm = GridMap(np.zeros((10, 10), bool))
    world = make_world(gm, unknown_boxes=[[3, 3, 4, 5]], moving=[[1, 8, 8, 8, 1.0, 0.3]])
    B, S = 2, 6
    valid = np.zeros((B, S), bool)
    valid[0, :4] = True
    valid[1, :] = True
    z = np.zeros((B, S))
    t = np.tile(np.arange(1, S + 1) * 0.5, (B, 1))
    tr = Traces(x=z + 1, y=z + 2, theta=z, v=z + 0.5, w=z, t=t, valid=valid, clearance=z + 1,
                dynamic_weighting=valid, attraction=valid, target=z.astype(int))
    res = EpisodeResult(*[np.zeros(B)] * len(EpisodeResult._fields))
    log = episode_log_from_traces(gm, tr, result=res, index=0, world=world, robot_radius=0.2)
    assert log.n_steps == 4
    np.testing.assert_allclose(log.unknown_boxes_m, [[3, 3, 4, 5]])
    assert log.moving_xy.shape == (4, 1, 2)
    np.testing.assert_allclose(log.moving_xy[:, 0, 0], 1 + t[0, :4], atol=1e-5)   # 1 m/s along x
    assert "reached" in log.metrics and log.robot_radius == 0.2
    with pytest.raises(InputError, match="index"):
        episode_log_from_traces(gm, tr)


# --------------------------------------------------------------------------- replayed DWA decisions
def small_scenario():
    """6 m x 4 m, 0.25 m cells, QBot 2e: a known block, an unknown box behind it, a moving disc
    crossing near the goal (the scenario of tests/test_fusion_physics.py)."""
    from ghho_jax.scenarios import Scenario

    occ = np.zeros((16, 24), bool)
    occ[5:11, 11:13] = True
    gm = GridMap(occ, 0.25)
    unknown = np.array([[16, 7, 18, 9]])
    moving = np.array([[19.0, 2.0, 19.0, 14.0, 0.2, 0.15, 0.0]])
    return Scenario("small", gm, (2, 8), (21, 8), unknown, moving, "qbot2e")


REPLAY_STEPS = 150


def _kinematic_episode(**overrides):
    """A real kinematic ghho-dwa episode of ``small_scenario`` (any-angle key points as
    subgoals, for speed; DWA config ``overrides``), run by ``dwa.run_episodes`` -- the episode
    function ``navigate`` runs. Returns ``(NavResult, Traces, config, start state)``."""
    from ghho_jax import fusion
    from ghho_jax.dwa import run_episodes

    sc = small_scenario()
    cfg = fusion.dwa_config(sc, "ghho-dwa")
    if overrides:
        cfg = cfg.replace(**overrides)
    plan = fusion.global_plans(sc, "anyangle", [0], None)[0]
    kp = fusion.subgoals_from_path(sc.grid_map, plan.path)
    start = fusion._start_pose(sc, kp[0])
    goal = sc.grid_map.to_world(np.asarray(sc.goal, float) + 0.5)
    sub, n_sub = fusion._pad_subgoals([kp])
    res, tr = run_episodes(cfg, fusion.world_for(sc), start[None], goal[None], sub, n_sub,
                           REPLAY_STEPS)
    traces = {k: np.asarray(getattr(tr, k)) for k in ("t", "x", "y", "theta", "v", "w",
                                                     "clearance", "valid")}
    row = {"seed": 0, "reached": bool(res.reached[0]), "steps": int(res.steps[0])}
    nav = fusion.NavResult(sc, "ghho-dwa", "kinematic", [row], [plan.path], [kp], traces,
                           scenarios=[sc])
    return nav, tr, cfg, start


@pytest.fixture(scope="module")
def kinematic_run():
    """:func:`_kinematic_episode` at the default config, run once so that the full ``Traces``
    (with ``target``) are at hand; returns ``(NavResult, Traces)``."""
    nav, tr, _, _ = _kinematic_episode()
    return nav, tr


def test_replay_matches_the_kinematic_episode(kinematic_run):
    """The replayed choice at recorded state i is the (v, w) recorded at step i + 1 (>= 95 %;
    measured: 100 %), and the replayed targets are the episode's Traces.target."""
    from ghho_jax import fusion, replay

    res, tr = kinematic_run
    rep, valid = replay.replay_result(res, 0, every=1)
    n = int(valid.sum())
    assert n > 50 and len(rep.v) == n
    agree = replay.agreement(rep, res.traces["v"][0][valid], res.traces["w"][0][valid])
    assert agree >= 0.95, agree
    # decision at row i aims at the target of step i + 1
    np.testing.assert_array_equal(rep.target[:-1], np.asarray(tr.target[0])[valid][1:])
    assert rep.target.max() > 0                      # it did switch subgoals
    assert rep.sensed[-1].any()                      # and sensed the unknown box
    # shapes: candidates from the pose, chosen rollout, sector of the chosen sample
    cfg = fusion.dwa_config(res.scenario, "ghho-dwa")
    nv, nw = cfg.samples
    assert rep.candidates.shape == (n, nv * nw, cfg.n_steps + 1, 2)
    np.testing.assert_allclose(rep.candidates[:, :, 0],
                               np.repeat(rep.trajectory[:, None, 0, :2], nv * nw, 1), atol=1e-6)
    assert rep.trajectory.shape == (n, cfg.n_steps + 1, 3)
    assert rep.sector.shape == (n, 3)
    assert np.all(rep.sector[:, 2] >= cfg.sector_min_half_angle - 1e-6)
    np.testing.assert_allclose(rep.sector[:, 1], rep.trajectory[:, -1, 2], atol=1e-6)
    assert set(rep.terms) == {"heading", "clearance", "velocity", "sector", "attraction"}


@pytest.mark.slow
def test_replay_follows_the_orbit_guard():
    """With a guard low enough to switch the dynamic weighting off and on within the episode, the
    replay (which rebuilds the guard from the recorded angular velocities) still chooses the
    recorded (v, w)."""
    from ghho_jax import replay
    from ghho_jax.dwa.episode import orbit_guard

    nav, tr, cfg, start = _kinematic_episode(orbit_guard=0.02, orbit_guard_tau=2.0)
    valid = np.asarray(tr.valid[0])
    w = np.asarray(tr.w[0])[valid]
    acc, off, flags = 0.0, False, []
    for wi in np.concatenate([[start[4]], w]):
        acc, off = orbit_guard(cfg, acc, off, wi)
        flags.append(bool(off))
    assert any(flags) and not all(flags)               # the guard switched within the episode
    rep, ok = replay.replay_result(nav, 0, config=cfg, every=1)
    assert replay.agreement(rep, np.asarray(tr.v[0])[ok], w) >= 0.99


def test_replay_thinning_and_every(kinematic_run, tmp_path):
    from ghho_jax import fusion, replay

    res, _ = kinematic_run
    rep, valid = replay.replay_result(res, 0, every=4, max_candidates=40)
    full, _ = replay.replay_result(res, 0, every=1)          # compiled by the test above
    n = int(valid.sum())
    assert len(rep.v) == n and list(rep.candidate_rows) == list(range(0, n, 4))
    assert rep.candidates.shape[:2] == (len(range(0, n, 4)), len(rep.candidate_index))
    assert len(rep.candidate_index) <= 40
    np.testing.assert_allclose(rep.v, full.v)
    np.testing.assert_allclose(rep.candidates[1], full.candidates[4][rep.candidate_index],
                               atol=1e-6)
    # rows without candidates draw none; chosen and sector at every row
    log = replay.attach(fusion.episode_logs(res)[0], rep)
    path = record_episode(log, tmp_path / "thin.rrd")
    counts = {}
    for chunk in rr.chunk.RrdReader(str(path)).stream():
        if chunk.entity_path in ("/world/dwa/candidates", "/world/dwa/chosen") \
                and not chunk.is_static:
            col = chunk.to_record_batch().column("LineStrips2D:strips").to_pylist()
            counts.setdefault(chunk.entity_path, []).extend(len(s or []) for s in col)
    per = len(rep.candidate_index)
    assert counts["/world/dwa/candidates"] == [per if i % 4 == 0 else 0 for i in range(n)]
    assert counts["/world/dwa/chosen"] == [1] * n
    # the grid thinning keeps the corners; the budget rule
    assert replay.thinned_index((11, 21), None).tolist() == list(range(231))
    idx = replay.thinned_index((11, 21), 56)
    assert len(idx) <= 56 and {0, 20, 210, 230} <= set(idx.tolist())
    cfg = type("C", (), {"n_samples": 231, "n_steps": 20})()
    assert replay.auto_thinning(cfg, 100) == (1, None)
    every, most = replay.auto_thinning(cfg, 5000)
    assert every > 1 and most == 28
    assert (5000 / every) * most * 21 <= replay.POINT_BUDGET * 1.01
    assert replay.auto_thinning(cfg, 1000) == (1, 1_000_000 // (1000 * 21))
    # bad inputs
    sc = res.scenario
    dcfg, world = fusion.dwa_config(sc, "ghho-dwa"), fusion.world_for(sc)
    for bad, field in ((dict(rule="x"), "rule"), (dict(sector="x"), "sector"),
                       (dict(every=0), "every")):
        with pytest.raises(InputError) as err:
            replay.replay_states(dcfg, world, np.zeros(5), np.zeros((2, 5)), np.zeros(2),
                                 np.zeros(2), **bad)
        assert err.value.field == field
    with pytest.raises(InputError, match="states"):
        replay.replay_states(dcfg, world, np.zeros(5), np.zeros((2, 4)), np.zeros(2), np.zeros(2))
    with pytest.raises(InputError, match="config"):
        replay.replay_states(None, world, np.zeros(5), np.zeros((2, 5)), np.zeros(2), np.zeros(2))


def test_recording_carries_candidates(kinematic_run, tmp_path):
    """episode_logs(candidates=True) -> .rrd with candidates, chosen and sector at every step."""
    from ghho_jax.fusion import episode_logs

    res, _ = kinematic_run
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


def test_cli_navigate_record_has_candidates(tmp_path):
    from ghho_jax.cli import main

    out = tmp_path / "nav.rrd"
    rc = main(["navigate", "--scenario", "dynamic-1", "--planner", "dwa", "--max-steps", "40",
               "--record", str(out), "--json"])
    assert rc == 0
    summary = read_summary(out)
    steps = summary["/episodes/0/plots/v"]["step"]
    assert steps == 40
    for ent in ("candidates", "chosen"):
        assert summary[f"/episodes/0/world/dwa/{ent}"]["step"] == steps, ent
    assert "/episodes/0/world/dwa/sector" not in summary          # traditional DWA: no sector
    assert summary["/episodes/0/plots/cost/heading"]["step"] == steps
    assert "/episodes/0/plots/cost/sector" not in summary
