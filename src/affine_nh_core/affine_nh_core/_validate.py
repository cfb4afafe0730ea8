"""Input validation helpers shared by the public API (not used inside hot loops)."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .errors import InvalidInputError, format_vector


def as_vector(name: str, value, length: int | None = None) -> np.ndarray:
    """Return `value` as a finite float vector of the given length, or raise InvalidInputError naming `name`."""
    arr = _as_shaped_vector(name, value, length)
    if not np.isfinite(arr).all():
        _raise_non_finite(name, arr)
    return arr


def as_list(name: str, value, length: int | None = None) -> list:
    """Validated vector as a list of Python floats (for the fast scalar code paths)."""
    arr = _as_shaped_vector(name, value, length)
    values = arr.tolist()
    if not all_finite(values):        # a scalar loop over a few floats: cheaper than numpy's here
        _raise_non_finite(name, arr)
    return values


def _as_shaped_vector(name: str, value, length: int | None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name}: not a numeric vector: {value!r}") from exc
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise InvalidInputError(f"{name}: expected a vector, got an array of shape {arr.shape}")
    if length is not None and arr.shape[0] != length:
        raise InvalidInputError(f"{name}: expected {length} components, got {arr.shape[0]}: {format_vector(arr)}")
    return arr


def _raise_non_finite(name: str, arr: np.ndarray) -> None:
    bad = [i for i in range(arr.shape[0]) if not math.isfinite(arr[i])]
    raise InvalidInputError(f"{name}: non-finite component(s) {bad}: {format_vector(arr)}")


def as_scalar(name: str, value) -> float:
    """A finite float, or InvalidInputError naming `name`."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name}: not a number: {value!r}") from exc
    if not math.isfinite(v):
        raise InvalidInputError(f"{name}: must be finite, got {v}")
    return v


def all_finite(*vectors: Sequence[float]) -> bool:
    """Cheap finiteness check of several float lists (NaN/inf propagate through the sum)."""
    total = 0.0
    for vec in vectors:
        for v in vec:
            total += v * 0.0
    return total == 0.0
