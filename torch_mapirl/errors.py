"""Exceptions and warnings raised by torch_mapirl.

Every validation error names the argument, its shape where it matters, the rule that was
broken and the first offending index or value, for example::

    transitions[3, 1, :] sums to 1.1, expected 1 (tolerance 1e-10)

The classes subclass the built-in exception a caller would expect (``ValueError``,
``TypeError``, ``RuntimeError``) so that generic ``except ValueError`` handlers keep working.
"""

from __future__ import annotations

__all__ = [
    "MapIRLError",
    "MDPValidationError",
    "MDPTypeError",
    "ArgumentError",
    "DemonstrationError",
    "SolverError",
    "NonFiniteError",
    "NotPositiveDefiniteError",
    "FileFormatError",
    "TaskFailedError",
    "ConvergenceWarning",
    "NoMaximumWarning",
    "SamplerWarning",
]


class MapIRLError(Exception):
    """Root of every exception raised on purpose by torch_mapirl."""


class MDPValidationError(MapIRLError, ValueError):
    """An MDP component (transitions, discount, initial distribution, features) is invalid."""


class MDPTypeError(MapIRLError, TypeError):
    """An MDP component or solver argument has the wrong type or dtype."""


class ArgumentError(MapIRLError, ValueError):
    """A function argument (reward, policy, values, right-hand side) has the wrong shape or value."""


class DemonstrationError(MapIRLError, ValueError):
    """Demonstrations are empty, ragged in the wrong way, or out of the MDP's range."""


class SolverError(MapIRLError, RuntimeError):
    """A linear solve or an MDP solve failed (singular system, non-finite result)."""


class NonFiniteError(MapIRLError, ValueError, FloatingPointError):
    """A reward, objective or gradient is NaN or infinite; during a fit the message names the step."""


class NotPositiveDefiniteError(MapIRLError, ValueError):
    """A precision or covariance matrix is not positive definite; the message gives its smallest eigenvalue."""


class FileFormatError(MapIRLError, ValueError):
    """A file the library reads is empty, truncated, corrupted, of another kind or version, or altered.

    The message names the file, the kind of file expected and what is wrong with it.
    """


class TaskFailedError(MapIRLError, RuntimeError):
    """A study task's worker died on every attempt; the message names the task's result file."""


class NoMaximumWarning(UserWarning):
    """A flat-prior fit stopped where the objective still rises along θ → 2θ: no finite MAP exists."""


class ConvergenceWarning(UserWarning):
    """An iterative method stopped at its iteration cap before reaching its tolerance."""


class SamplerWarning(UserWarning):
    """Posterior draws that should not be trusted yet: R-hat, ESS, divergences, step size or tree depth."""
