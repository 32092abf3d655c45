"""Checks of numbers where they enter (kwargs, YAML fields): a ValueError names the argument, what
is accepted and the value given. NaN, inf, booleans (YAML's `true` is not 1.0), strings and
complex numbers are rejected, never converted."""

from __future__ import annotations

import math
import numbers

import numpy as np

# The largest encoder noise (std) a plant takes: 0.1 rad is already a poor encoder, and 10 rad of
# noise is no measurement at all (PlantOptions and the --q-noise / --dq-noise flags check these).
Q_NOISE_MAX = 0.1  # rad
DQ_NOISE_MAX = 10.0  # rad/s


def _interval(low, high, low_open: bool, high_open: bool) -> str:
    if low is None and high is None:
        return ""
    left = "(" if low_open or low is None else "["
    right = ")" if high_open or high is None else "]"
    return f" in {left}{'-inf' if low is None else f'{low:g}'}, {'inf' if high is None else f'{high:g}'}{right}"


def _inside(x: float, low, high, low_open: bool, high_open: bool) -> bool:
    if low is not None and (x <= low if low_open else x < low):
        return False
    return not (high is not None and (x >= high if high_open else x > high))


def number(value, name: str, low=None, high=None, low_open: bool = False, high_open: bool = False) -> float:
    """value as a float, if it is a real, finite number inside the interval."""
    accepted = f"a finite number{_interval(low, high, low_open, high_open)}"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be {accepted}, got {value!r} ({type(value).__name__})")
    x = float(value)
    if not math.isfinite(x) or not _inside(x, low, high, low_open, high_open):
        raise ValueError(f"{name} must be {accepted}, got {value!r}")
    return x


def flag(value, name: str) -> bool:
    """value, if it is a boolean (True/False): a string such as "no" would otherwise count as True."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r} ({type(value).__name__})")
    return bool(value)


def vector(
    value, name: str, n: int | None = None, low=None, high=None, low_open: bool = False, broadcast: bool = False
) -> np.ndarray:
    """value as a float array of n entries (a scalar is broadcast when `broadcast`), each a real,
    finite number inside the interval."""
    shape = "a number or " if broadcast else ""
    what = f"{shape}{'a list of ' + str(n) if n else 'a list of'} finite numbers{_interval(low, high, low_open, False)}"
    arr = np.asarray(value, dtype=object) if not isinstance(value, np.ndarray) else value
    if arr.dtype.kind not in "iuf" and not all(
        isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) for v in np.ravel(arr)
    ):
        raise ValueError(f"{name} must be {what}, got {_shown(value)}")
    arr = np.asarray(arr, dtype=float)
    if broadcast and arr.ndim == 0 and n is not None:
        arr = np.full(n, float(arr))
    if arr.ndim != 1 or (n is not None and arr.shape != (n,)) or arr.size == 0:
        raise ValueError(f"{name} must be {what}, got {_shown(value)} (shape {arr.shape})")
    bad = ~np.isfinite(arr) | ~np.array([_inside(x, low, high, low_open, False) for x in arr.tolist()])
    if bad.any():
        raise ValueError(f"{name} must be {what}, got {_shown(value)} (entries {np.flatnonzero(bad).tolist()})")
    return arr


def _shown(value) -> str:
    if isinstance(value, np.ndarray):
        return repr(value.tolist())[:200]
    return repr(value)[:200]
