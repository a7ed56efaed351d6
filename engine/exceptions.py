"""Exceptions raised by :mod:`engine`.

Every exception subclasses :class:`EngineError`, and also the standard exception a
caller would expect (``ValueError`` for bad input, ``RuntimeError`` for a numerical
failure), as python-control does. This module imports nothing.
"""

from __future__ import annotations

__all__ = ["EngineError", "InputRangeError", "IntegrationError"]


class EngineError(Exception):
    """Base class of every error raised by :mod:`engine`."""


class InputRangeError(EngineError, ValueError):
    """An argument is outside its allowed range, not finite, or malformed.

    Parameters
    ----------
    name : str
        Name of the offending argument, as the public function spells it.
    value : object
        The value that was given.
    allowed : str
        The allowed range or form, in words, with its unit (``"0 < clearance <=
        1e-4 m"``).
    detail : str, optional
        More context (for example which sample of a history is at fault).
    """

    def __init__(
        self, name: str, value: object, allowed: str, detail: str | None = None
    ) -> None:
        self.name = name
        self.value = value
        self.allowed = allowed
        self.detail = detail
        message = f"{name}={value!r} is not allowed: expected {allowed}"
        if detail:
            message = f"{message} ({detail})"
        super().__init__(message)


class IntegrationError(EngineError, RuntimeError):
    """A numerical integration or solve failed; no result is returned."""
