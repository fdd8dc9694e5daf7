"""The one error type users see: a one-line message, exit code 2."""

from __future__ import annotations

import sys


class TwinbenchError(ValueError):
    """Bad input: the message names the offending file, key or value, on one line."""

    exit_code = 2

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(message.split()))


MAX_MAGNITUDE = 1e12
"""Largest |value| a user-given number may have. Squares and products of such numbers stay far from
float overflow (1e308), so no arithmetic downstream overflows; no physical quantity twinbench
models (°C, W/K, J/K, V, A, s) comes near it."""


def require_finite(name: str, value: float) -> float:
    """Return ``value`` as a float, or raise naming ``name`` if it is NaN, infinite or larger in
    magnitude than :data:`MAX_MAGNITUDE`."""
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        raise TwinbenchError(f"{name} must be a number, got {value!r}") from None
    if number != number or number in (float("inf"), float("-inf")):
        raise TwinbenchError(f"{name} must be a finite number, got {value!r}")
    if abs(number) > MAX_MAGNITUDE:
        raise TwinbenchError(f"{name} must be at most {MAX_MAGNITUDE:.0e} in magnitude, got {value!r}")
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


def warn(message: str) -> None:
    """A one-line ``warning: ...`` on stderr for input that is used but looks wrong (never a
    traceback-style Python warning: the user sees one line naming the file and the cause)."""
    print(f"warning: {' '.join(message.split())}", file=sys.stderr, flush=True)
