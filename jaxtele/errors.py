"""Typed errors. Every error jaxtele raises on bad input derives from :class:`JaxteleError`.

The CLI catches :class:`JaxteleError` and prints its message on one line with a non-zero exit,
so messages must name the offending argument and what was expected.
"""

from __future__ import annotations


class JaxteleError(Exception):
    """Base class of every error jaxtele raises deliberately."""


class ShapeError(JaxteleError, ValueError):
    """An array has the wrong shape or number of dimensions."""


class RangeError(JaxteleError, ValueError):
    """A value is outside its admissible range (negative time constant, sigma <= 0, ...)."""


class NonFiniteError(JaxteleError, ValueError):
    """An input contains NaN or infinity where a finite value is required."""


class UnknownNameError(JaxteleError, KeyError):
    """An unknown robot, site, joint, technique or study name."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class ModelError(JaxteleError):
    """A robot model file is missing, malformed or lacks a required element."""


class BundleError(JaxteleError):
    """An exported bundle is corrupt, from another schema version or inconsistent."""


class SourceError(JaxteleError):
    """A runtime source (replay file, UDP port, sensor) cannot be opened or parsed."""


class ConfigError(JaxteleError):
    """A configuration file or CLI option is invalid."""
