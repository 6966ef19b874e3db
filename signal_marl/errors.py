"""The package's exception types.

Every error a user can trigger derives from `SignalMarlError`; the subclasses also derive from
the builtin they refine (``ValueError``, ``KeyError``, ``RuntimeError``) so generic handlers still work.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence


def closest_hint(name: str, valid: Sequence[str], cutoff: float = 0.6) -> str:
    """``" Did you mean 'x'?"`` for the valid name closest to ``name`` (``""`` when none is close)."""
    close = difflib.get_close_matches(str(name), list(valid), n=1, cutoff=cutoff)
    return f" Did you mean {close[0]!r}?" if close else ""


class SignalMarlError(Exception):
    """Base class of every error raised by signal_marl."""


class ConfigurationError(SignalMarlError, ValueError):
    """An argument, override or configuration value is invalid."""


class UnknownScenarioError(SignalMarlError, KeyError):
    """A scenario id is not registered."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable.
        return str(self.args[0]) if self.args else ""


class NetworkBuildError(SignalMarlError, RuntimeError):
    """A network source file is missing or netconvert rejected it."""


class DemandError(SignalMarlError, ValueError):
    """A demand (volume) table is malformed or a demand name is unknown."""


class SimulationError(SignalMarlError, RuntimeError):
    """SUMO failed, or a simulation was used in a way SUMO does not support."""


class EnvStateError(SignalMarlError, RuntimeError):
    """The environment was used out of order (step before reset, after the episode ended, ...)."""


class ActionError(SignalMarlError, ValueError):
    """An action dictionary has a missing or unknown agent, or an out-of-range action."""
