"""The optax fitting harness: jitted steps, a tqdm progress bar, the loss curve, checkpoints.

:func:`optimize` minimises ``loss_fn(params, key) -> scalar`` over a pytree of parameters with any
``optax.GradientTransformation``. The step is jitted once (a second run with new values of the
same shapes does not retrace); each step draws a fresh key from ``jax.random.fold_in(key, step)``
so a fit is reproducible from its seed. Every ``checkpoint_every`` steps and at the end the
parameters are written as ``params_<step>.npz`` (one array per pytree leaf, keyed by its path)
plus ``params_<step>.json`` (same values as lists) and ``losses.json`` in ``checkpoint_dir``.
The best parameters seen (lowest loss) are returned alongside the last ones.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from jaxtele.errors import ConfigError, NonFiniteError, RangeError


class FitResult(NamedTuple):
    params: object        # last parameters (pytree)
    best_params: object   # parameters at the lowest loss seen
    best_loss: float
    losses: np.ndarray    # shape=(steps,), float64: loss at each step (before its update)
    checkpoints: tuple    # paths written


def _key_str(path) -> str:
    import jax

    return jax.tree_util.keystr(path).strip(".").replace("'", "").replace("[", ".").replace("]", "") or "value"


def params_to_dict(params) -> dict:
    """Flatten a params pytree to ``{"path.to.leaf": np.ndarray}``."""
    import jax

    leaves, _ = jax.tree_util.tree_flatten_with_path(params)
    return {_key_str(p): np.asarray(v) for p, v in leaves}


def save_params(path, params, **meta) -> tuple[str, str]:
    """Write ``params`` to ``<path>.npz`` and ``<path>.json``; returns both paths."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    d = params_to_dict(params)
    npz = path.with_suffix(".npz")
    np.savez(npz, **d)
    js = path.with_suffix(".json")
    js.write_text(json.dumps({"params": {k: np.asarray(v).tolist() for k, v in d.items()},
                              "shapes": {k: list(np.shape(v)) for k, v in d.items()}, **meta},
                             indent=1))
    return str(npz), str(js)


def load_params(path, like):
    """Read a checkpoint (``.npz`` or ``.json``) into the structure of the pytree ``like``."""
    import jax

    path = Path(path)
    if path.suffix == ".json":
        raw = json.loads(path.read_text())["params"]
        d = {k: np.asarray(v) for k, v in raw.items()}
    else:
        with np.load(path.with_suffix(".npz")) as z:
            d = {k: z[k] for k in z.files}
    leaves, tdef = jax.tree_util.tree_flatten_with_path(like)
    out = []
    for p, v in leaves:
        k = _key_str(p)
        if k not in d:
            raise ConfigError(f"{path}: checkpoint lacks parameter {k!r}")
        a = np.asarray(d[k], dtype=np.asarray(v).dtype)
        if a.shape != np.shape(v):
            raise ConfigError(f"{path}: parameter {k!r} has shape {a.shape}, expected {np.shape(v)}")
        out.append(a)
    return jax.tree_util.tree_unflatten(tdef, [jax.numpy.asarray(a) for a in out])


_TRACES = {"count": 0}


def trace_count() -> int:
    """How many times a fitting step has been traced (for no-retrace tests)."""
    return _TRACES["count"]


def make_step(loss_fn: Callable, optimizer, project: Callable | None = None):
    """Jitted ``step(params, opt_state, key) -> (params, opt_state, loss)``."""
    import jax
    import optax

    def step(params, opt_state, key):
        _TRACES["count"] += 1
        loss, g = jax.value_and_grad(loss_fn)(params, key)
        g = jax.tree_util.tree_map(lambda x: jax.numpy.where(jax.numpy.isfinite(x), x, 0.0), g)
        upd, opt_state = optimizer.update(g, opt_state, params)
        params = optax.apply_updates(params, upd)
        if project is not None:
            params = project(params)
        return params, opt_state, loss

    return jax.jit(step)


def optimize(loss_fn: Callable, params, *, steps: int = 200, optimizer=None, lr: float = 1e-2,
             seed: int = 0, project: Callable | None = None, progress: bool = True,
             desc: str = "fit", checkpoint_dir=None, checkpoint_every: int = 0,
             step_fn=None) -> FitResult:
    """Minimise ``loss_fn(params, key)`` with optax.

    Args:
      loss_fn: differentiable scalar loss of (params pytree, PRNG key).
      params: initial parameters (pytree of float arrays).
      steps: optimisation steps (>= 1).
      optimizer: an ``optax.GradientTransformation`` (default ``optax.adam(lr)``).
      seed: PRNG seed; step ``i`` uses ``fold_in(PRNGKey(seed), i)``.
      project: optional map applied after each update (e.g. clip to admissible ranges).
      progress: show a tqdm bar with the current loss.
      checkpoint_dir / checkpoint_every: write params every N steps (0 = only at the end).
      step_fn: a step from :func:`make_step` to reuse (avoids a re-trace across fits).

    Non-finite gradient entries are zeroed; a non-finite loss at step 0 raises
    :class:`NonFiniteError`.
    """
    import jax
    import optax

    if steps < 1:
        raise RangeError(f"steps: must be >= 1, got {steps}")
    if optimizer is None:
        optimizer = optax.adam(lr)
    step = step_fn if step_fn is not None else make_step(loss_fn, optimizer, project)
    opt_state = optimizer.init(params)
    key0 = jax.random.PRNGKey(seed)
    losses = np.zeros(steps)
    best, best_loss = params, np.inf
    ckpts: list[str] = []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=steps, desc=desc, leave=False)
    for i in range(steps):
        new_params, opt_state, loss = step(params, opt_state, jax.random.fold_in(key0, i))
        lv = float(loss)
        if i == 0 and not np.isfinite(lv):
            raise NonFiniteError(f"{desc}: loss is not finite at the initial parameters")
        losses[i] = lv
        if lv < best_loss:
            best, best_loss = params, lv
        params = new_params
        if bar is not None:
            bar.update(1)
            if i % 5 == 0 or i == steps - 1:
                bar.set_postfix(loss=f"{lv:.4g}")
        if checkpoint_dir is not None and checkpoint_every and (i + 1) % checkpoint_every == 0:
            ckpts.extend(save_params(Path(checkpoint_dir) / f"params_{i + 1:05d}", params,
                                     step=i + 1, loss=lv))
    if bar is not None:
        bar.close()
    if checkpoint_dir is not None:
        ckpts.extend(save_params(Path(checkpoint_dir) / "params_final", params, step=steps,
                                 loss=float(losses[-1])))
        ckpts.extend(save_params(Path(checkpoint_dir) / "params_best", best, loss=float(best_loss)))
        (Path(checkpoint_dir) / "losses.json").write_text(json.dumps(losses.tolist()))
    return FitResult(params, best, float(best_loss), losses, tuple(ckpts))


__all__ = ["FitResult", "load_params", "make_step", "optimize", "params_to_dict", "save_params",
           "trace_count"]
