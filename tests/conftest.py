"""Test-session set-up: one persistent JAX compilation cache for every process of the run.

Set in the environment before JAX is imported, so both xdist workers, the notebook kernels and
the CLI subprocesses inherit it (ghho_jax/compile_cache.py): a program compiled by one is loaded
by the others. The directory is under ``.pytest_cache/`` (ignored by git, removed by ``make
clean``); a clean clone -- CI -- starts with it empty. ``GHHO_JAX_TEST_COMPILE_CACHE=off``
runs without it.
"""
from __future__ import annotations

import os
from pathlib import Path

from ghho_jax.compile_cache import OFF     # imports no JAX: the variables below are read at its import

_setting = os.environ.get("GHHO_JAX_TEST_COMPILE_CACHE", "").strip()
if _setting.lower() not in OFF and "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _setting or str(
        Path(__file__).resolve().parents[1] / ".pytest_cache" / "jax-compile")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

