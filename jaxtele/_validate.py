"""Boundary validation helpers shared by the public entry points (NumPy side, before jit)."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from jaxtele.errors import NonFiniteError, RangeError, ShapeError


def is_tracer(x) -> bool:
    """True when ``x`` is a JAX tracer (inside jit/vmap/grad): value checks are skipped then."""
    import jax

    return isinstance(x, jax.core.Tracer)


def check_shape(name: str, x, shape: Sequence[int | None]) -> None:
    """Raise :class:`ShapeError` unless ``x.shape`` matches ``shape`` (None = any size).

    Leading batch dimensions are not allowed here: public kernels are written for one example
    and batched with ``jax.vmap``.
    """
    s = tuple(np.shape(x))
    if len(s) != len(shape) or any(e is not None and e != a for e, a in zip(shape, s, strict=True)):
        want = "(" + ", ".join("*" if e is None else str(e) for e in shape) + ")"
        raise ShapeError(f"{name}: expected shape {want}, got {s}")


def check_finite(name: str, x) -> None:
    """Raise :class:`NonFiniteError` if a concrete ``x`` holds NaN/inf (tracers pass)."""
    if is_tracer(x):
        return
    a = np.asarray(x)
    if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
        raise NonFiniteError(f"{name}: contains NaN or infinity")


def check_positive(name: str, x, *, strict: bool = True) -> None:
    """Raise :class:`RangeError` unless a concrete ``x`` is > 0 (or >= 0 when not strict)."""
    if is_tracer(x):
        return
    a = np.asarray(x)
    check_finite(name, a)
    bad = np.any(a <= 0) if strict else np.any(a < 0)
    if bad:
        raise RangeError(f"{name}: must be {'>' if strict else '>='} 0, got {a.tolist()}")
