"""The one error type users see: a one-line message, exit code 2."""

from __future__ import annotations


class TwinbenchError(ValueError):
    """Bad input: the message names the offending file, key or value, on one line."""

    exit_code = 2

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(message.split()))


def require_finite(name: str, value: float) -> float:
    """Return ``value`` as a float, or raise naming ``name`` if it is NaN or infinite."""
    number = float(value)
    if number != number or number in (float("inf"), float("-inf")):
        raise TwinbenchError(f"{name} must be a finite number, got {value!r}")
    return number


def require_positive(name: str, value: float) -> float:
    """Return ``value`` if finite and > 0, else raise naming ``name``."""
    number = require_finite(name, value)
    if number <= 0.0:
        raise TwinbenchError(f"{name} must be > 0, got {value!r}")
    return number


def require_non_negative(name: str, value: float) -> float:
    """Return ``value`` if finite and >= 0 (a standard uncertainty, say), else raise."""
    number = require_finite(name, value)
    if number < 0.0:
        raise TwinbenchError(f"{name} must be >= 0, got {value!r}")
    return number
