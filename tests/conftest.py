"""Test-session set-up, in the environment before JAX is imported, so that both xdist workers, the
notebook kernels and the CLI subprocesses inherit it.

* One persistent JAX compilation cache for every process of the run (ghho_jax/compile_cache.py):
  a program compiled by one is loaded by the others. The directory is under ``.pytest_cache/``
  (ignored by git, removed by ``make clean``); a clean clone -- CI -- starts with it empty.
  ``GHHO_JAX_TEST_COMPILE_CACHE=off`` runs without it.
* XLA's CPU code generation at a lower LLVM optimisation level (``--xla_backend_optimization_level``
  appended to ``XLA_FLAGS``; XLA's default is 3): level 1 by default, level 0 under ``make test``
  (the Makefile sets ``GHHO_JAX_TEST_XLA_OPT=0``). The suite is mostly compilation: on the 2-core
  CPU ``make test``'s tests spent 240 s (of 392 s in both workers) in XLA's backend compilation at
  level 1 and 144 s (of 308 s) at level 0 (docs/benchmarks.md). The level changes how XLA's kernels
  are compiled, not what they compute (the HLO passes, fusion included, are the same), but it may
  change last bits: at level 0 ``repair_many`` and ``repair`` are not bit-identical, so the slow
  tier (``make test-all``, which holds that check) stays at 1. The one test about the last bits of
  the users' compilation (the batch-width independence in ``test_ghho.py``) runs in a subprocess
  without the flag (:func:`without_test_xla_opt`). ``GHHO_JAX_TEST_XLA_OPT=default`` keeps XLA's
  default level for the whole run, ``=N`` uses level N; an ``XLA_FLAGS`` that already sets the
  level is left alone.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from ghho_jax.compile_cache import OFF     # imports no JAX: the variables below are read at its import

_OPT_FLAG = "--xla_backend_optimization_level"

_setting = os.environ.get("GHHO_JAX_TEST_COMPILE_CACHE", "").strip()
if _setting.lower() not in OFF and "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _setting or str(
        Path(__file__).resolve().parents[1] / ".pytest_cache" / "jax-compile")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

_opt = os.environ.get("GHHO_JAX_TEST_XLA_OPT", "1").strip()
if _opt.lower() not in ("", "default") and _OPT_FLAG not in os.environ.get("XLA_FLAGS", ""):
    if not _opt.isdigit():
        raise ValueError(f"GHHO_JAX_TEST_XLA_OPT={_opt!r}: expected 'default' or a level 0-3")
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_OPT_FLAG}={_opt}".strip()


def without_test_xla_opt(flags: str) -> str:
    """``flags`` (an ``XLA_FLAGS`` value) without the optimisation level this file adds."""
    return " ".join(f for f in flags.split() if not f.startswith(_OPT_FLAG + "="))


def run_json_script(code: str, *, prelude: str = "", env: dict | None = None,
                    timeout: float = 600) -> dict:
    """Run ``prelude + dedent(code)`` in a fresh Python process (the repository root as the working
    directory and on ``PYTHONPATH``; ``env`` replaces the inherited environment) and return the
    JSON object on the last line of its output. For what one process cannot show: forced device
    counts, XLA flags read at start-up."""
    root = Path(__file__).resolve().parents[1]
    env = {**(os.environ if env is None else env), "PYTHONPATH": str(root)}
    proc = subprocess.run([sys.executable, "-c", prelude + textwrap.dedent(code)],
                          capture_output=True, text=True, cwd=root, env=env, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------- compile statistics
def pytest_addoption(parser):
    parser.addoption("--compile-stats", metavar="DIR", default=None,
                     help="write each test's wall time, XLA backend-compile seconds and compile "
                          "count to DIR/compile_stats_<pid>.txt (one file per worker)")


_STATS: dict[str, list] = {}
_CURRENT = ["-"]


def pytest_configure(config):
    if config.getoption("--compile-stats"):
        import jax.monitoring

        def listen(event, secs, **_):
            if event == "/jax/core/compile/backend_compile_duration":
                s = _STATS.setdefault(_CURRENT[0], [0.0, 0.0, 0])
                s[1] += secs
                s[2] += 1

        jax.monitoring.register_event_duration_secs_listener(listen)


def pytest_runtest_protocol(item, nextitem):
    _CURRENT[0] = item.nodeid
    item._compile_stats_t0 = time.perf_counter()


def pytest_runtest_teardown(item, nextitem):
    t0 = getattr(item, "_compile_stats_t0", None)
    if t0 is not None and item.config.getoption("--compile-stats"):
        s = _STATS.setdefault(item.nodeid, [0.0, 0.0, 0])
        s[0] = time.perf_counter() - t0


def pytest_sessionfinish(session):
    out = session.config.getoption("--compile-stats")
    if out and _STATS:
        Path(out).mkdir(parents=True, exist_ok=True)
        rows = sorted(_STATS.items(), key=lambda kv: -kv[1][0])
        with open(Path(out) / f"compile_stats_{os.getpid()}.txt", "w") as f:
            f.write("wall_s compile_s compiles test\n")
            for k, (w, c, n) in rows:
                f.write(f"{w:.2f} {c:.2f} {n} {k}\n")
