"""Test configuration.

* float32 is the default (the run-time precision); tests that cross-check against MuJoCo, SciPy or
  finite differences in float64 use the ``x64`` fixture (``jax.enable_x64`` for that test only).
* ``jax_numpy_rank_promotion = "raise"``: implicit rank broadcasting is a bug in a kernel.
* Tests never read ``../shared``: the product stands alone.
"""

from __future__ import annotations

import jax
import pytest

jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture
def x64():
    """Run the test body with 64-bit JAX arrays."""
    with jax.enable_x64(True):
        yield


@pytest.fixture
def rng():
    """A fresh seeded generator per test, so results do not depend on test order."""
    import numpy as np

    return np.random.default_rng(20261212)
