"""JAX's persistent compilation cache for the command line (and, through the environment, the tests).

GHHO's programs take ~95 s to compile on the 2-core CPU and the episode runner ~60 s; without a
cache every process pays that again. :func:`enable` points JAX's persistent cache
(``jax_compilation_cache_dir``) at a directory, so a second ``ghho-dwa`` run of the same shapes
loads the compiled programs instead. The cache is keyed by the program, the compile options and
the backend, so a stale entry is never used for another program; a cache that cannot be read or
written only costs the compilation (JAX warns and compiles).

Which directory, first match wins:

* ``JAX_COMPILATION_CACHE_DIR`` set: JAX's own setting, left alone (the tests set it, so all their
  processes -- both xdist workers, notebook kernels, CLI subprocesses -- share one cache);
* ``GHHO_JAX_COMPILE_CACHE`` = ``off`` (or ``0``, ``no``, ``false``): no cache;
* ``GHHO_JAX_COMPILE_CACHE`` = a path: that directory;
* otherwise ``$XDG_CACHE_HOME/ghho_jax/xla`` (default ``~/.cache/ghho_jax/xla``).

Programs that compile in under ``MIN_COMPILE_S`` are not stored. The ``eval/`` benchmarks do not
call this: they report compilation times, which a warm cache would hide (set
``JAX_COMPILATION_CACHE_DIR`` to use one there).
"""
from __future__ import annotations

import os
from pathlib import Path

ENV = "GHHO_JAX_COMPILE_CACHE"
OFF = ("off", "0", "no", "false")
MIN_COMPILE_S = 0.5


def cache_dir() -> Path | None:
    """The directory :func:`enable` would use (module docstring), or None for no cache."""
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return Path(os.environ["JAX_COMPILATION_CACHE_DIR"])
    value = os.environ.get(ENV, "").strip()
    if value.lower() in OFF:
        return None
    if value:
        return Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "ghho_jax" / "xla"


def enable() -> Path | None:
    """Turn the persistent compilation cache on (module docstring); call before the first
    compilation. Returns the directory, or None when it is off."""
    import jax

    path = cache_dir()
    if path is None or os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return path
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    return path
