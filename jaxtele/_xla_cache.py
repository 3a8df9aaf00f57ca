"""The persistent XLA compilation cache shared by the runtime (bundles) and the studies."""

from __future__ import annotations

import os
from pathlib import Path


def enable_compile_cache(min_compile_time_s: float = 1.0) -> str | None:
    """Point JAX's persistent compilation cache at ``$JAXTELE_XLA_CACHE``.

    Default ``~/.cache/jaxtele/xla``; ``off`` (or ``0``, ``none``, empty) disables it; a cache dir
    that is already configured wins. Programs compiling faster than ``min_compile_time_s`` are
    not cached. Returns the cache dir in use, or None.
    """
    import jax

    path = os.environ.get("JAXTELE_XLA_CACHE", str(Path.home() / ".cache" / "jaxtele" / "xla"))
    if path.lower() in ("off", "0", "none", ""):
        return None
    try:
        if jax.config.jax_compilation_cache_dir:
            return jax.config.jax_compilation_cache_dir
        Path(path).mkdir(parents=True, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time_s))
    except (AttributeError, OSError):  # pragma: no cover - old jax / read-only home
        return None
    return path
