"""Persistent XLA compilation cache for the MJX studies (compiles take minutes on a small CPU).

:func:`enable` points JAX's persistent compilation cache at ``$JAXTELE_XLA_CACHE`` (default
``~/.cache/jaxtele/xla``) unless a cache dir is already configured; ``JAXTELE_XLA_CACHE=off``
disables it. Used by ``jaxtele evaluate``, ``jaxtele demo``, the notebooks and the benchmarks.
"""

from __future__ import annotations

import os
from pathlib import Path


def enable() -> str | None:
    import jax

    path = os.environ.get("JAXTELE_XLA_CACHE", str(Path.home() / ".cache" / "jaxtele" / "xla"))
    if path.lower() in ("off", "0", "none", ""):
        return None
    try:
        if jax.config.jax_compilation_cache_dir:
            return jax.config.jax_compilation_cache_dir
        Path(path).mkdir(parents=True, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)
    except (AttributeError, OSError):  # pragma: no cover - old jax / read-only home
        return None
    return path
