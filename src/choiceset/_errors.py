"""Exception hierarchy. Every error the library raises for bad input is a ``ChoiceSetError``.

``ChoiceSetError`` subclasses :class:`ValueError`, so ``except ValueError`` keeps working; the
CLI catches it, prints one line and exits with status 2.
"""

from __future__ import annotations


class ChoiceSetError(ValueError):
    """Base class of all input errors raised by choiceset."""


class ShapeError(ChoiceSetError):
    """An array has the wrong number of dimensions or a mismatched size."""


class NonFiniteError(ChoiceSetError):
    """An array that must be finite contains NaN or infinity."""


class EmptyError(ChoiceSetError):
    """A set that must be non-empty (demonstrations, a choice set, hypotheses) is empty."""


class ConfigError(ChoiceSetError):
    """A configuration value, file or option is invalid; the message names the key."""


class UnknownNameError(ChoiceSetError):
    """A method, task, learner or generator name is not registered."""


class NumericalError(ChoiceSetError):
    """A computation produced a non-finite value that would otherwise leave the library."""
