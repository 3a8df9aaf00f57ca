"""Scale-out with JAX's own SPMD: shard a batch of independent trials over every visible device.

Monte Carlo studies and population fits are batches of independent examples (trials, users), so
the batch axis is the only one we shard. The pattern is::

    keys = jax.random.split(key, n_trials)          # split BEFORE sharding: same seed -> same keys
    out = sharded_map(run_one_trial, keys, params)  # jit(vmap(f)) with the batch axis sharded

``sharded_map`` pads the batch to a multiple of the device count, places it with a
``NamedSharding(mesh, P("batch"))``, runs ``jit(vmap(f))`` (XLA partitions it: no communication,
every device runs its slice) and un-pads. Because the per-example inputs are identical, the result
equals the unsharded ``vmap`` bit for bit on identical devices.

Several hosts: start one process per host with the same program and call
:func:`initialize_distributed` first (or set the environment variables it reads)::

    JAXTELE_COORDINATOR=host0:12345 JAXTELE_NUM_PROCESSES=2 JAXTELE_PROCESS_ID=0 \
        jaxtele evaluate --study avateering --users 100000 --json out.json   # on host0
    JAXTELE_COORDINATOR=host0:12345 JAXTELE_NUM_PROCESSES=2 JAXTELE_PROCESS_ID=1 \
        jaxtele evaluate --study avateering --users 100000 --json out.json   # on host1

``jax.devices()`` then lists the devices of every host and the same mesh spans them. On CPU the
sharding can be exercised with ``XLA_FLAGS=--xla_force_host_platform_device_count=8``.
"""

from __future__ import annotations

import os
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

BATCH_AXIS = "batch"


def initialize_distributed() -> bool:
    """Call ``jax.distributed.initialize`` from ``JAXTELE_COORDINATOR``/``_NUM_PROCESSES``/
    ``_PROCESS_ID`` when they are set (multi-host runs); a no-op otherwise. Returns True if it ran."""
    coord = os.environ.get("JAXTELE_COORDINATOR")
    if not coord:
        return False
    jax.distributed.initialize(
        coordinator_address=coord,
        num_processes=int(os.environ["JAXTELE_NUM_PROCESSES"]),
        process_id=int(os.environ["JAXTELE_PROCESS_ID"]),
    )
    return True


def batch_mesh(devices=None) -> Mesh:
    """A 1-D mesh named ``"batch"`` over ``devices`` (default: all visible devices)."""
    devs = np.array(jax.devices() if devices is None else list(devices))
    return Mesh(devs, (BATCH_AXIS,))


def _pad_leading(x, n_pad):
    if n_pad == 0:
        return x
    pad = jnp.repeat(x[-1:], n_pad, axis=0)  # repeat the last example: valid inputs, discarded
    return jnp.concatenate([x, pad], axis=0)


def sharded_map(f: Callable, *args: Any, in_axes=0, mesh: Mesh | None = None,
                devices=None) -> Any:
    """``jax.vmap(f, in_axes)(*args)`` with the mapped axis sharded over the devices of ``mesh``.

    Args:
      f: a function of one example (pure, jit-able).
      *args: pytrees; leaves mapped with ``in_axes = 0`` carry the batch on axis 0.
      in_axes: as for ``vmap`` (an int/None or a tuple with one entry per arg).
      mesh: a 1-D mesh with axis ``"batch"``; default :func:`batch_mesh` over ``devices``.

    Returns the same pytree as the ``vmap`` call, gathered to a regular (replicated) array.
    With one device this is plain ``jit(vmap(f))``.
    """
    mesh = mesh or batch_mesh(devices)
    n_dev = mesh.devices.size
    axes = in_axes if isinstance(in_axes, tuple) else (in_axes,) * len(args)
    if len(axes) != len(args):
        raise ValueError("in_axes must have one entry per positional argument")
    sizes = {int(np.shape(leaf)[0]) for a, ax in zip(args, axes, strict=True) if ax is not None
             for leaf in jax.tree_util.tree_leaves(a)}
    if len(sizes) != 1:
        raise ValueError(f"mapped arguments must share one batch size, got {sorted(sizes)}")
    n = sizes.pop()
    n_pad = (-n) % n_dev
    shard = NamedSharding(mesh, P(BATCH_AXIS))
    repl = NamedSharding(mesh, P())
    placed = []
    for a, ax in zip(args, axes, strict=True):
        if ax is None:
            placed.append(jax.device_put(a, repl))
        else:
            padded = jax.tree_util.tree_map(lambda x: _pad_leading(jnp.asarray(x), n_pad), a)
            placed.append(jax.device_put(padded, shard))
    run = _compiled_vmap(f, tuple(axes))
    with mesh:
        out = run(*placed)
    return jax.tree_util.tree_map(lambda x: x[:n], out)


def shard_batch(tree: Any, mesh: Mesh | None = None) -> Any:
    """Place every array leaf of ``tree`` with its leading (batch) axis split over the devices.

    For code that is already ``jit(vmap(...))`` inside (the trial runners): jit follows the input
    sharding, so the batch runs SPMD over all devices with no change to the kernel. A leaf whose
    leading size is not a multiple of the device count (or a single device) is left as it is:
    the computation is then replicated, still correct. Same inputs -> same per-example results.
    """
    mesh = mesh or batch_mesh()
    n_dev = mesh.devices.size
    if n_dev == 1:
        return tree
    shard = NamedSharding(mesh, P(BATCH_AXIS))

    def put(x):
        if not hasattr(x, "shape") or np.ndim(x) == 0 or np.shape(x)[0] % n_dev:
            return x
        return jax.device_put(x, shard)

    return jax.tree_util.tree_map(put, tree)


_CACHE: dict = {}


def _compiled_vmap(f, axes):
    key = (f, axes)
    if key not in _CACHE:
        _CACHE[key] = jax.jit(jax.vmap(f, in_axes=axes))
    return _CACHE[key]


def device_summary() -> dict:
    """Backend, device count and kinds: printed by studies and benchmarks."""
    devs = jax.devices()
    return {"backend": jax.default_backend(), "n_devices": len(devs),
            "device_kind": devs[0].device_kind if devs else "", "n_processes": jax.process_count()}
