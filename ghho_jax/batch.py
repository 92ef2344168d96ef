"""One entry point for every batched run: pad, shard over devices, gather, strip, chunk, resume.

``run_batch(fn, inputs)`` applies ``fn`` (a function of ONE run's inputs, a pytree of arrays) to
every row of ``inputs`` (the same pytree with a leading batch axis):

1. the batch is padded to a multiple of the device count (by repeating the last row; the padded
   rows are computed and thrown away);
2. the batch axis is sharded over a 1-D ``jax.sharding.Mesh`` of the devices with
   ``NamedSharding(mesh, P("batch"))`` and each device runs ``jax.vmap(fn)`` on its shard inside
   ``shard_map``, so no run ever sees another run's data;
3. the outputs are gathered to the host (``multihost_utils.process_allgather`` across hosts) and
   the padding is stripped.

Per-run randomness must come from the run's own inputs (its seed and run index), never from its
position in the batch: then results are bit-identical whatever the device count or chunking.

``run_chunked`` splits studies larger than device memory into chunks of a fixed size (the last one
padded, so there is one compilation), shows a tqdm bar over chunks, and, given ``out_dir``, writes
each finished chunk atomically as ``chunk_000123.npz``; a rerun loads the chunks already there and
computes only the missing ones. A ``manifest.json`` records the study's identity (a caller-given
``study`` dict: config, seeds, versions) and a rerun with a different identity is refused rather
than mixed.

Several hosts: start the same script on every host after ``jax.distributed.initialize()`` (see
``docs/scaling.md``); ``jax.devices()`` then lists every device of every host, every process builds
the same host-side ``inputs``, and ``jax.make_array_from_callback`` hands each process its slice.
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ghho_jax.errors import InputError, check_number


CPU_DEVICES_ENV = "GHHO_JAX_CPU_DEVICES"
_HOST_COUNT_FLAG = "--xla_force_host_platform_device_count"


def _flag_settable(flag: str) -> bool:
    """An XLA start-up flag can still be set: JAX is not imported and ``XLA_FLAGS`` does not
    name ``flag`` already (the user's setting wins)."""
    import sys

    return "jax" not in sys.modules and flag not in os.environ.get("XLA_FLAGS", "")


def _add_xla_flag(flag: str, value: Any) -> None:
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {flag}={value}".strip()


def use_cpu_cores(n: int | None = None) -> int | None:
    """Expose the CPU as ``n`` JAX devices (default: ``GHHO_JAX_CPU_DEVICES``, else every core
    this process may use), so that batches shard over all cores: XLA runs one device's small
    vmapped kernels on one thread, and a 2-core machine ran 30 GHHO runs 1.6x faster with two
    devices. Results do not change (per-run keys and a fixed ``device_batch``; ``docs/scaling.md``).
    Only the CPU platform is affected (GPUs stay as they are). It must run before JAX starts a
    backend: with ``jax`` already imported, or ``XLA_FLAGS`` already naming a host device count,
    it does nothing. Returns the count set, or None."""
    if not _flag_settable(_HOST_COUNT_FLAG):
        return None
    if n is None:
        value = os.environ.get(CPU_DEVICES_ENV, "").strip()
        if value:
            n = int(check_number(CPU_DEVICES_ENV, value, integer=True, minimum=1))
        else:
            n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    os.environ[CPU_DEVICES_ENV] = str(n)           # child processes (the CLI) follow
    if n <= 1:
        return None
    _add_xla_flag(_HOST_COUNT_FLAG, n)
    return n


GPU_DETERMINISTIC_FLAG = "--xla_gpu_deterministic_ops"


def deterministic_gpu_ops() -> bool:
    """Ask XLA for deterministic GPU kernels (``--xla_gpu_deterministic_ops=true`` in
    ``XLA_FLAGS``). Without it two runs of the same GHHO batch on one H200 gave different plans
    in 3 of 2000 runs (the last float bits, then the search); with it two runs agreed on all 2000
    and took no longer (docs/scaling.md). The CPU is unaffected. Like :func:`use_cpu_cores` it
    must run before JAX starts a backend, and does nothing once ``jax`` is imported or when
    ``XLA_FLAGS`` already names the flag (so ``=false`` there turns it off). Returns whether it
    set the flag."""
    if not _flag_settable(GPU_DETERMINISTIC_FLAG):
        return False
    _add_xla_flag(GPU_DETERMINISTIC_FLAG, "true")
    return True


def select_devices(devices: int | None = None) -> list:
    """The first ``devices`` devices JAX sees (all of them for None)."""
    import jax

    available = jax.devices()
    if devices is None:
        return list(available)
    n = check_number("devices", devices, integer=True, minimum=1)
    if n > len(available):
        raise InputError("devices", n, f"only {len(available)} device(s) visible to JAX")
    return list(available[:n])


def leading_size(inputs: Any) -> int:
    """The common leading (batch) axis length of every leaf of ``inputs``; InputError if the
    leaves disagree or the batch is empty."""
    import jax

    leaves = jax.tree.leaves(inputs)
    if not leaves:
        raise InputError("inputs", inputs, "no arrays to batch over")
    sizes = {np.shape(leaf)[0] if np.ndim(leaf) else None for leaf in leaves}
    if len(sizes) != 1 or None in sizes:
        raise InputError("inputs", sorted(map(str, sizes)), "every leaf needs the same leading batch axis")
    (size,) = sizes
    if size < 1:
        raise InputError("inputs", size, "batch is empty")
    return int(size)


def pad_rows(inputs: Any, target: int) -> Any:
    """Every leaf of ``inputs`` padded to ``target`` rows by repeating its last row."""
    import jax

    def pad(leaf):
        leaf = np.asarray(leaf)
        extra = target - leaf.shape[0]
        if extra == 0:
            return leaf
        return np.concatenate([leaf, np.repeat(leaf[-1:], extra, axis=0)], axis=0)

    return jax.tree.map(pad, inputs)


@functools.lru_cache(maxsize=64)
def _compiled(fn: Callable, device_ids: tuple[int, ...]) -> tuple[Callable, Any]:
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

    try:
        from jax import shard_map
    except ImportError:  # older JAX
        from jax.experimental.shard_map import shard_map

    by_id = {d.id: d for d in jax.devices()}
    mesh = Mesh(np.array([by_id[i] for i in device_ids]), ("batch",))
    sharded = shard_map(jax.vmap(fn), mesh=mesh, in_specs=P("batch"), out_specs=P("batch"))
    return jax.jit(sharded), NamedSharding(mesh, P("batch"))


def run_batch(fn: Callable, inputs: Any, *, devices: int | None = None) -> Any:
    """``jax.vmap(fn)(inputs)`` sharded over ``devices`` devices; returns NumPy arrays.

    ``fn`` must be hashable and stable (a module-level function or a cached partial) so it
    compiles once per shape."""
    import jax
    from jax.experimental import multihost_utils

    size = leading_size(inputs)
    devs = select_devices(devices)
    n = len(devs)
    padded_size = -(-size // n) * n
    host = pad_rows(inputs, padded_size)
    compiled, sharding = _compiled(fn, tuple(d.id for d in devs))
    global_in = jax.tree.map(
        lambda leaf: jax.make_array_from_callback(leaf.shape, sharding, lambda idx, leaf=leaf: leaf[idx]), host)
    out = compiled(global_in)
    if jax.process_count() > 1:
        out = multihost_utils.process_allgather(out, tiled=True)
    out = jax.device_get(out)
    return jax.tree.map(lambda leaf: np.asarray(leaf)[:size], out)


def _slice_rows(inputs: Any, start: int, stop: int) -> Any:
    import jax

    return jax.tree.map(lambda leaf: np.asarray(leaf)[start:stop], inputs)


def _study_id(study: dict[str, Any]) -> str:
    blob = json.dumps(study, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def _save_npz_atomic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def run_chunked(fn: Callable, inputs: Any, *, chunk_size: int, devices: int | None = None,
                out_dir: str | os.PathLike | None = None, study: dict[str, Any] | None = None,
                progress: bool = True, desc: str = "chunks",
                on_chunk: Callable[[int], None] | None = None) -> Any:
    """``run_batch`` over fixed-size chunks, with optional per-chunk results on disk and resume.

    Outputs must be a flat dict of arrays when ``out_dir`` is given (they are stored as ``.npz``).
    ``on_chunk(index)`` is called after each newly computed chunk is stored."""
    import jax
    from tqdm.auto import tqdm

    chunk_size = check_number("chunk_size", chunk_size, integer=True, minimum=1)
    size = leading_size(inputs)
    n_chunks = -(-size // chunk_size)
    folder = None
    if out_dir is not None:
        folder = Path(out_dir)
        folder.mkdir(parents=True, exist_ok=True)
        manifest = {"study_id": _study_id({"study": study or {}, "size": size, "chunk_size": chunk_size}),
                    "size": size, "chunk_size": chunk_size, "n_chunks": n_chunks, "study": study or {}}
        mpath = folder / "manifest.json"
        if mpath.exists():
            old = json.loads(mpath.read_text())
            if old.get("study_id") != manifest["study_id"]:
                raise InputError("out_dir", str(folder),
                                 "holds chunks of a different study (config, seeds or sizes differ); "
                                 "use a new folder")
        else:
            mpath.write_text(json.dumps(manifest, indent=2, default=str))
    parts = []
    bar = tqdm(range(n_chunks), desc=desc, disable=not progress, unit="chunk")
    for c in bar:
        start, stop = c * chunk_size, min((c + 1) * chunk_size, size)
        cpath = folder / f"chunk_{c:06d}.npz" if folder is not None else None
        if cpath is not None and cpath.exists():
            with np.load(cpath) as z:
                parts.append({k: z[k] for k in z.files})
            continue
        rows = pad_rows(_slice_rows(inputs, start, stop), chunk_size)
        out = run_batch(fn, rows, devices=devices)
        out = jax.tree.map(lambda leaf: leaf[: stop - start], out)
        if cpath is not None:
            if not isinstance(out, dict):
                raise InputError("fn", type(out).__name__, "must return a dict of arrays to be stored")
            _save_npz_atomic(cpath, out)
        parts.append(out)
        if on_chunk is not None:
            on_chunk(c)
    return jax.tree.map(lambda *leaves: np.concatenate(leaves, axis=0), *parts)
