"""ghho_jax.batch: sharding over 4 forced host devices equals one device, padding, resume."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from conftest import run_json_script

ROOT = Path(__file__).resolve().parents[1]

PRELUDE = textwrap.dedent("""
    import os, sys, json
    os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
    import jax, jax.numpy as jnp, numpy as np
    from ghho_jax.batch import run_batch, run_chunked

    def noisy(row):
        key = jax.random.fold_in(jax.random.key(row["seed"]), row["index"])
        x = jax.random.normal(key, (16,))
        return {"value": jnp.cumsum(jnp.sin(x) * row["scale"])[-1], "vec": x[:3]}
""")


def run_py(code: str, tmp_path: Path) -> dict:
    return run_json_script(code, prelude=PRELUDE, timeout=300)


def test_sharded_equals_single_device_with_padding(tmp_path):
    out = run_py("""
        assert len(jax.devices()) == 4
        inputs = {"seed": np.full(11, 7, np.uint32), "index": np.arange(11, dtype=np.uint32),
                  "scale": np.linspace(0.5, 2.0, 11).astype(np.float32)}
        one = run_batch(noisy, inputs, devices=1)
        res = {}
        for n in (2, 3, 4):
            many = run_batch(noisy, inputs, devices=n)
            res[n] = all(np.array_equal(one[k], many[k]) for k in one)
        # a row's result does not depend on its neighbours: run row 5 alone
        alone = run_batch(noisy, {k: v[5:6] for k, v in inputs.items()}, devices=4)
        res["alone"] = bool(np.array_equal(alone["value"], one["value"][5:6]))
        res["shape"] = list(one["value"].shape) + list(one["vec"].shape)
        print(json.dumps({str(k): v for k, v in res.items()}))
    """, tmp_path)
    assert out == {"2": True, "3": True, "4": True, "alone": True, "shape": [11, 11, 3]}


@pytest.mark.slow
def test_killed_study_resumes_to_identical_file(tmp_path):
    common = """
        import json
        inputs = {"seed": np.full(10, 3, np.uint32), "index": np.arange(10, dtype=np.uint32),
                  "scale": np.ones(10, np.float32)}
        study = {"planner": "toy", "seed": 3}
    """
    # 1) uninterrupted
    run_py(common + f"""
        r = run_chunked(noisy, inputs, chunk_size=3, devices=4, out_dir={str(tmp_path / 'full')!r}, study=study,
                        progress=False)
        np.savez({str(tmp_path / 'full.npz')!r}, **r)
        print(json.dumps({{"ok": True}}))
    """, tmp_path)
    # 2) killed abruptly after the second chunk, then restarted
    script = tmp_path / "killed.py"
    script.write_text(PRELUDE + textwrap.dedent(common + f"""
        def die(c):
            if c == 1:
                os._exit(9)
        run_chunked(noisy, inputs, chunk_size=3, devices=2, out_dir={str(tmp_path / 'resumed')!r}, study=study,
                    progress=False, on_chunk=die)
    """))
    proc = subprocess.run([sys.executable, str(script)], cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
                          capture_output=True, timeout=300)
    assert proc.returncode == 9
    done = sorted(p.name for p in (tmp_path / "resumed").glob("chunk_*.npz"))
    assert done == ["chunk_000000.npz", "chunk_000001.npz"]
    out = run_py(common + f"""
        computed = []
        r = run_chunked(noisy, inputs, chunk_size=3, devices=4, out_dir={str(tmp_path / 'resumed')!r}, study=study,
                        progress=False, on_chunk=computed.append)
        np.savez({str(tmp_path / 'resumed.npz')!r}, **r)
        print(json.dumps({{"computed": computed}}))
    """, tmp_path)
    assert out["computed"] == [2, 3]  # only the missing chunks were run
    with np.load(tmp_path / "full.npz") as a, np.load(tmp_path / "resumed.npz") as b:
        assert a.files == b.files
        for k in a.files:
            assert np.array_equal(a[k], b[k])
    for name in ("chunk_000000.npz", "chunk_000003.npz"):
        with np.load(tmp_path / "full" / name) as a, np.load(tmp_path / "resumed" / name) as b:
            assert all(np.array_equal(a[k], b[k]) for k in a.files)


def test_different_study_refused(tmp_path):
    import jax
    import jax.numpy as jnp

    from ghho_jax.batch import run_chunked
    from ghho_jax.errors import InputError

    def f(row):
        return {"y": row["x"] * 2.0}

    inputs = {"x": np.arange(5, dtype=np.float32)}
    r = run_chunked(f, inputs, chunk_size=2, out_dir=tmp_path, study={"a": 1}, progress=False)
    assert np.array_equal(r["y"], np.arange(5) * 2.0)
    with pytest.raises(InputError, match="out_dir"):
        run_chunked(f, inputs, chunk_size=2, out_dir=tmp_path, study={"a": 2}, progress=False)


def test_bad_batch_inputs():
    from ghho_jax.batch import run_batch
    from ghho_jax.errors import InputError

    with pytest.raises(InputError, match="inputs"):
        run_batch(lambda r: r, {"a": np.zeros(3), "b": np.zeros(4)})
    with pytest.raises(InputError, match="devices"):
        run_batch(lambda r: r, {"a": np.zeros(3)}, devices=0)
    with pytest.raises(InputError, match="devices"):
        run_batch(lambda r: r, {"a": np.zeros(3)}, devices=999)


def test_deterministic_gpu_ops_sets_the_flag_before_jax_starts_only():
    env = {**os.environ, "XLA_FLAGS": " ".join(
        f for f in os.environ.get("XLA_FLAGS", "").split() if "deterministic_ops" not in f)}
    out = run_json_script("""
        import json, os
        from ghho_jax.batch import deterministic_gpu_ops
        first = deterministic_gpu_ops()
        flags = os.environ["XLA_FLAGS"]
        again = deterministic_gpu_ops()           # already named: left as it is
        import jax
        print(json.dumps({"first": first, "again": again, "n": flags.count("deterministic_ops"),
                          "set": "--xla_gpu_deterministic_ops=true" in flags,
                          "devices": jax.device_count() >= 1}))
    """, env=env)
    assert out == {"first": True, "again": False, "n": 1, "set": True, "devices": True}
    off = run_json_script("""
        import json, os
        import jax
        from ghho_jax.batch import deterministic_gpu_ops
        print(json.dumps({"set": deterministic_gpu_ops(), "flags": os.environ.get("XLA_FLAGS", "")}))
    """, env=env)
    assert off["set"] is False and "deterministic_ops" not in off["flags"]   # JAX imported first


def test_use_cpu_cores_splits_the_cpu_before_jax_starts():
    """One JAX CPU device per requested core; a no-op once JAX is imported; a bad
    ``GHHO_JAX_CPU_DEVICES`` is named in the CLI's one-line error (exit 2)."""
    env = {k: v for k, v in os.environ.items() if k != "GHHO_JAX_CPU_DEVICES"}
    env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split()
                                if "host_platform_device_count" not in f)
    out = run_json_script("""
        import json
        from ghho_jax.batch import use_cpu_cores
        n = use_cpu_cores(3)
        import jax
        print(json.dumps({"n": n, "devices": jax.device_count(), "again": use_cpu_cores(2)}))
    """, env=env)
    assert out == {"n": 3, "devices": 3, "again": None}
    proc = subprocess.run([sys.executable, "-m", "ghho_jax", "maps"], capture_output=True, text=True,
                          cwd=ROOT, env={**env, "PYTHONPATH": str(ROOT), "GHHO_JAX_CPU_DEVICES": "two"},
                          timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == ["error: GHHO_JAX_CPU_DEVICES='two': must be a number"]
