"""Execute the notebooks in ``notebooks/`` end to end (issue #7).

How: :class:`nbclient.NotebookClient` with ``kernel_name="python3"``. That name needs no
installed kernel spec: jupyter_client always offers the *native* ``python3`` kernel when
``ipykernel`` is importable, and starts it with ``sys.executable``, i.e. the interpreter running
pytest (the project venv). So nothing like ``python -m ipykernel install --user`` is required.
Needs ``nbclient``, ``nbformat`` and ``ipykernel`` (the ``test`` extra); without them the tests are
skipped, not failed.

Each notebook is run from a copy in ``tmp_path`` (the committed files keep no outputs) with the
repository root as the working directory and ``MPLBACKEND=Agg``. A failing cell fails the test
with the cell's traceback (:class:`nbclient.exceptions.CellExecutionError`).
"""
from __future__ import annotations

import os
import pathlib
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
CELL_TIMEOUT_S = 300


def _execute(name: str, tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> float:
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    src = NOTEBOOKS / name
    nb = nbformat.read(src, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), (
        f"{name} has committed outputs; strip them")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("TMPDIR", str(tmp_path))          # figures and recordings land here
    client = nbclient.NotebookClient(nb, kernel_name="python3", timeout=CELL_TIMEOUT_S,
                                     resources={"metadata": {"path": str(ROOT)}})
    t0 = time.perf_counter()
    client.execute()
    elapsed = time.perf_counter() - t0
    nbformat.write(nb, tmp_path / name)                   # executed copy, for inspection
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    return elapsed


@pytest.mark.e2e
@pytest.mark.slow
def test_01_global_planning(tmp_path, monkeypatch):
    _execute("01_global_planning.ipynb", tmp_path, monkeypatch)


@pytest.mark.e2e
@pytest.mark.slow
def test_02_dwa(tmp_path, monkeypatch):
    _execute("02_dwa.ipynb", tmp_path, monkeypatch)


@pytest.mark.e2e
@pytest.mark.slow
def test_03_navigation(tmp_path, monkeypatch):
    pytest.importorskip("mujoco")
    pytest.importorskip("rerun")
    _execute("03_navigation.ipynb", tmp_path, monkeypatch)


def test_notebooks_present_and_clean():
    """Fast check (not slow): the three notebooks exist, parse, and carry no outputs."""
    nbformat = pytest.importorskip("nbformat")
    names = sorted(p.name for p in NOTEBOOKS.glob("*.ipynb"))
    assert names == ["01_global_planning.ipynb", "02_dwa.ipynb", "03_navigation.ipynb"]
    for name in names:
        nb = nbformat.read(NOTEBOOKS / name, as_version=4)
        nbformat.validate(nb)
        for c in nb.cells:
            if c.cell_type == "code":
                assert not c.get("outputs") and c.get("execution_count") is None, name
