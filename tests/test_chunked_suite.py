"""eval/chunked_suite.sh, the chunked and resumable runner of large navigation suites (slow: it
starts a Python process per chunk)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ghho_jax.suites import nav_suites

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_chunked_suite_runs_chunks_and_resumes(tmp_path):
    """eval/chunked_suite.sh: each chunk is a nav_suites batch of its own seeds; run again, the
    chunks whose files exist are skipped (resume), and merge joins them into one batch."""
    out = tmp_path / "s"
    cmd = ["bash", str(ROOT / "eval" / "chunked_suite.sh"), str(out), "--map", "paper-20",
           "--planner", "dwa", "--n", "2", "--chunks", "0 1", "--workers", "2", "--seed0", "500"]
    env = {**os.environ, "PYTHON": sys.executable, "JAX_PLATFORMS": "cpu"}
    subprocess.run(cmd, check=True, env=env, cwd=ROOT, capture_output=True, timeout=600)
    files = sorted(out.glob("c*/*.json"))
    assert [f.parent.name for f in files] == ["c0", "c1"]
    seeds = [json.loads(f.read_text())["seeds"] for f in files]
    assert seeds == [[500, 501], [502, 503]]
    stamp = [f.stat().st_mtime_ns for f in files]
    subprocess.run(cmd, check=True, env=env, cwd=ROOT, capture_output=True, timeout=600)
    assert [f.stat().st_mtime_ns for f in files] == stamp           # resumed: nothing rerun
    assert (out / "logs" / "jobs.txt").read_text().count("rc=0") == 4
    assert nav_suites.main(["merge", str(tmp_path / "m"), *(str(f.parent) for f in files)]) == 0
    merged = json.loads(next((tmp_path / "m").glob("*.json")).read_text())
    assert merged["seeds"] == [500, 501, 502, 503] and len(merged["episodes"]) == 4
    parts = [json.loads(f.read_text()) for f in files]
    for k in ("global_s", "episodes_s"):                           # summed, not the first chunk's
        assert merged["timings"][k] == pytest.approx(sum(p["timings"][k] for p in parts))
