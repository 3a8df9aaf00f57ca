"""Persistent XLA compilation cache for the MJX studies (compiles take minutes on a small CPU).

:func:`enable` points JAX's persistent compilation cache at ``$JAXTELE_XLA_CACHE`` (default
``~/.cache/jaxtele/xla``) unless a cache dir is already configured; ``JAXTELE_XLA_CACHE=off``
disables it. Used by ``jaxtele evaluate``, ``jaxtele demo``, the notebooks and the benchmarks.
"""

from __future__ import annotations

from jaxtele._xla_cache import enable_compile_cache


def enable() -> str | None:
    """The shared cache helper, caching programs that compile for at least 2 s."""
    return enable_compile_cache(min_compile_time_s=2.0)
