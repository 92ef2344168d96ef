"""The persistent compilation cache's directory rules (ghho_jax/compile_cache.py)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from ghho_jax import compile_cache

ROOT = Path(__file__).resolve().parents[1]


def test_cache_dir_rules(monkeypatch, tmp_path):
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    monkeypatch.delenv(compile_cache.ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compile_cache.cache_dir() == tmp_path / "xdg" / "ghho_jax" / "xla"
    monkeypatch.setenv(compile_cache.ENV, str(tmp_path / "mine"))
    assert compile_cache.cache_dir() == tmp_path / "mine"
    for off in ("off", "OFF", "0", "false"):
        monkeypatch.setenv(compile_cache.ENV, off)
        assert compile_cache.cache_dir() is None
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax"))   # JAX's own wins
    assert compile_cache.cache_dir() == tmp_path / "jax"


def _config_after_enable(env: dict) -> dict:
    code = ("import json, jax; from ghho_jax.compile_cache import enable; p = enable(); "
            "print(json.dumps([None if p is None else str(p), jax.config.jax_compilation_cache_dir, "
            "jax.config.jax_persistent_cache_min_compile_time_secs]))")
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_enable_sets_jax_config_or_stays_off(tmp_path):
    env = {k: v for k, v in os.environ.items()
           if k not in ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS")}
    env[compile_cache.ENV] = str(tmp_path / "c")
    path, jax_dir, min_s = _config_after_enable(env)
    assert path == jax_dir == str(tmp_path / "c") and min_s == compile_cache.MIN_COMPILE_S
    env[compile_cache.ENV] = "off"
    path, jax_dir, _ = _config_after_enable(env)
    assert path is None and not jax_dir
