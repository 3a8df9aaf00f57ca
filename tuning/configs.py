"""Tuned configs (the ``jaxtele.export`` schema) <-> the kernels' parameter pytrees.

The shipped tuned config is ``tuning/configs/tuned.json`` (:data:`TUNED_PATH`), written by the
fits (``jaxtele fit ... --config-out``) in the schema of :mod:`jaxtele.export.config`.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np

TUNED_PATH = Path(__file__).resolve().parent / "configs" / "tuned.json"


def _export():
    from jaxtele.export import config as c

    return c


def load(path=None) -> dict:
    """Validated bare config: ``None`` -> the shipped tuned config (or the embedded defaults when
    it is absent), ``"default"`` -> the embedded defaults, else the file at ``path``."""
    c = _export()
    if path is None:
        if TUNED_PATH.exists():
            return c.load_config(TUNED_PATH)
        return c.validate_config(c.default_config())
    if str(path) == "default":
        return c.validate_config(c.default_config())
    return c.load_config(path)


def save(cfg: dict, path) -> str:
    """Validate and write ``cfg`` (with units) as JSON."""
    c = _export()
    v = c.validate_config(cfg)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(c.config_with_units(v), indent=1))
    return str(path)


def agent_params(cfg: dict):
    """:class:`jaxtele.arbitration.AgentParams` from ``avateering.agent_params`` (None if the
    arbitration module or the section is missing)."""
    try:
        from jaxtele.arbitration import AgentParams, default_agent_params
    except ImportError:
        return None
    import jax.numpy as jnp

    d = cfg.get("avateering", {}).get("agent_params", {})
    base = default_agent_params()
    fields = base._asdict()
    vals = {}
    for k, v0 in fields.items():
        v = d.get(k, v0)
        vals[k] = jnp.asarray(np.asarray(v, dtype=np.asarray(v0).dtype).reshape(np.shape(v0)))
    return AgentParams(**vals)


def dmp_params(cfg: dict):
    """:class:`jaxtele.dmp.DMPParams` (3-D) from ``handover.dmp``."""
    from jaxtele.dmp.handover import handover_dmp

    d = cfg["handover"]["dmp"]
    w = np.asarray(d["weights"], dtype=np.float32).reshape(int(d["n_bases"]), 3).T
    return handover_dmp(3, int(d["n_bases"]), K=float(d["K"]), D=float(d["D"]),
                        alpha=float(d["alpha"]), tau=float(d["tau"]), mu=float(d["mu"]),
                        sigma=float(d["sigma"]), Kv=float(d["Kv"]),
                        shape_gain=float(d["shape_gain"]), weights=w)


def merge_dmp(cfg: dict, p) -> dict:
    from jaxtele.tuning.fits import dmp_to_config

    out = copy.deepcopy(cfg)
    out["handover"]["dmp"] = dmp_to_config(p)
    out.setdefault("provenance", {})["dmp"] = "jaxtele fit dmp (synthetic reaches, optax Adam)"
    return out


def merge_gate(cfg: dict, p) -> dict:
    out = copy.deepcopy(cfg)
    out["handover"]["dmp"]["mu"] = float(p.mu)
    out["handover"]["dmp"]["sigma"] = float(p.sigma)
    out.setdefault("provenance", {})["gate"] = "jaxtele fit gate (transition at mid-reach)"
    return out


def merge_agent(cfg: dict, params, technique: str | None = None) -> dict:
    out = copy.deepcopy(cfg)
    fields = params._asdict() if hasattr(params, "_asdict") else dict(params)
    out["avateering"]["agent_params"] = {k: np.asarray(v).tolist() for k, v in fields.items()}
    if technique is not None:
        out["avateering"]["technique"] = technique
    out.setdefault("provenance", {})["agent"] = (
        f"jaxtele fit agent --technique {technique} (differentiable surrogate, optax Adam)")
    return out


__all__ = ["TUNED_PATH", "agent_params", "dmp_params", "load", "merge_agent", "merge_dmp",
           "merge_gate", "save"]
