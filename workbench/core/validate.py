"""Input checks shared by the library: one clear ``ValueError`` naming the field.

Every public function that takes a user-reachable number or array calls one of
these, so the CLI can turn the message into one line on stderr and exit 2.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable

import numpy as np

__all__ = [
    "positive",
    "finite",
    "nonnegative",
    "finite_array",
    "choice",
]


def finite(name: str, value: float) -> float:
    """Return ``float(value)`` or raise ``ValueError`` if it is not a finite real."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return x


def positive(name: str, value: float) -> float:
    """Return ``float(value)`` or raise ``ValueError`` unless it is finite and > 0."""
    x = finite(name, value)
    if x <= 0.0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return x


def nonnegative(name: str, value: float) -> float:
    """Return ``float(value)`` or raise ``ValueError`` unless it is finite and >= 0."""
    x = finite(name, value)
    if x < 0.0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    return x


def finite_array(name: str, value, ndim: int | None = None, shape_tail: tuple | None = None):
    """Return ``value`` as a float ndarray, checking finiteness and shape.

    Parameters
    ----------
    name : str
        Field name used in the error message.
    value : array_like
        The array to check.
    ndim : int, optional
        Required number of dimensions.
    shape_tail : tuple, optional
        Required trailing shape, e.g. ``(3,)`` for an (n, 3) array.
    """
    a = np.asarray(value, dtype=float)
    if ndim is not None and a.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {a.shape}")
    if shape_tail is not None and a.shape[-len(shape_tail):] != tuple(shape_tail):
        raise ValueError(f"{name} must have trailing shape {shape_tail}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = int(np.size(a) - np.count_nonzero(np.isfinite(a)))
        raise ValueError(f"{name} contains {bad} non-finite value(s) (NaN or inf)")
    return a


def choice(name: str, value: str, options: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``options``; otherwise suggest the closest."""
    opts = list(options)
    if value in opts:
        return value
    close = difflib.get_close_matches(str(value), opts, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ValueError(f"unknown {name} {value!r}{hint}; choose from {', '.join(opts)}")
