"""Package versions recorded beside every result (reproducibility), with a digest of the
package's own source: ``ghho_jax`` stays 0.1.0 while its code changes, and a checkout run
without installing it (a GPU host) has no version at all, so ``ghho_jax_source`` (the first 12
hex digits of a SHA-256 over the package's ``.py`` files, by relative path) names the code
that made a result."""
from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import pathlib
import platform

_PACKAGES = ("ghho_jax", "jax", "jaxlib", "numpy", "scipy", "mujoco", "mujoco-mjx", "rerun-sdk")


@functools.cache
def source_digest() -> str:
    """SHA-256 (12 hex digits) of the package's ``.py`` files: path and contents, sorted."""
    root = pathlib.Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:12]


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    out["ghho_jax_source"] = source_digest()
    return out
