"""Runners: the bridge from a study design to the simulation of :mod:`jaxtele.sim`.

A runner takes ``(seed, design, params, n_subjects, population_seed, batch_size, progress)`` and
returns the per-trial outcome of :mod:`jaxtele.tuning.studies`. The defaults here call the MJX
scenes (``jaxtele.sim.run_plank_trials`` / ``run_handover_trials``).
"""

from __future__ import annotations

from jaxtele.errors import JaxteleError


def _sim():
    try:
        import jaxtele.sim as sim
    except ImportError as e:  # pragma: no cover - depends on the install
        raise JaxteleError(f"jaxtele.sim is not importable: {e}") from None
    return sim


def plank_runner(seed, design, agent_params, n_users, user_seed, batch_size=None, progress=False):
    """Avateering trials in the MJX plank scene (seed 1)."""
    sim = _sim()
    if not hasattr(sim, "run_plank_trials"):
        raise JaxteleError("jaxtele.sim.run_plank_trials is not available in this build")
    raise JaxteleError("plank runner: adapter pending")  # replaced when the sim API lands


def handover_runner(seed, design, dmp_params, n_partners, partner_seed, batch_size=None,
                    progress=False):
    """Handover trials in the MJX handover scene (seed 2)."""
    sim = _sim()
    if not hasattr(sim, "run_handover_trials"):
        raise JaxteleError("jaxtele.sim.run_handover_trials is not available in this build")
    raise JaxteleError("handover runner: adapter pending")


__all__ = ["handover_runner", "plank_runner"]
