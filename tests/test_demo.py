"""The main job: outputs, folder handling and atomic metrics.json."""
from __future__ import annotations

import json
import os

import pytest

from ghho_jax.demo import prepare_out_dir, run_demo, write_json_atomic
from ghho_jax.errors import InputError


@pytest.mark.e2e
@pytest.mark.slow
def test_demo_quick_writes_everything(tmp_path, capsys):
    from ghho_jax.sim import default_backend

    out = tmp_path / "nested" / "demo"          # a missing folder is created
    payload = run_demo(out_dir=out, quick=True)
    for name in ("metrics.json", "path.png", "profiles.png", "demo.rrd"):
        assert (out / name).stat().st_size > 0, name
    data = json.loads((out / "metrics.json").read_text())
    default = default_backend()                  # native on a CPU, mjx with a GPU
    assert data["backend"] == default and data["profile"] == "paper"
    assert [(r["planner"], r["backend"]) for r in data["rows"]] == [
        ("ghho-dwa-replan", default), ("dwa", default), ("ghho-dwa-replan", "kinematic"),
        ("ghho-dwa", "kinematic"), ("ghho", "kinematic")]
    assert all("physics" in r["note"] for r in data["rows"][:2])
    assert data["versions"]["jax"] and data["scenario"]["name"] == "dynamic-1"
    assert data["optimum_m"] > 0
    # the recording: the physics ghho-dwa-replan episode with the replayed decisions
    rep = data["replay"]
    assert rep["compared_with"] == ["v_cmd", "w_cmd"] and rep["agreement"] == 1.0, rep
    assert rep["rrd_bytes"] == (out / "demo.rrd").stat().st_size
    from ghho_jax.record import read_summary

    summary = read_summary(out / "demo.rrd")
    steps = summary["/plots/v"]["step"]
    assert steps == rep["rows"] == data["rows"][0]["steps"] + 1
    for ent in ("/world/dwa/candidates", "/world/dwa/chosen", "/world/dwa/sector",
                "/plots/cost/heading"):
        assert summary[ent]["step"] == steps, ent
    text = capsys.readouterr().out
    assert f"rerun {out / 'demo.rrd'}" in text and "ghho-dwa" in text and default in text
    assert payload["rows"] == data["rows"]


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match="--out"):
        prepare_out_dir(blocker / "sub")
    if os.geteuid() != 0:  # root can write anywhere
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(InputError, match="not writable"):
            prepare_out_dir(ro)


def test_interrupted_write_leaves_no_half_file(tmp_path):
    target = tmp_path / "metrics.json"

    class Boom:
        pass

    with pytest.raises(TypeError):
        write_json_atomic(target, {"ok": 1, "bad": Boom()})
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []
    write_json_atomic(target, {"ok": 1})
    assert json.loads(target.read_text()) == {"ok": 1}
