"""Validators for caller input: coerce and return, or raise ValueError naming the argument."""

from __future__ import annotations

import math

import numpy as np


def finite_array(value: object, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a float array of exactly ``shape`` with finite entries."""
    array = np.asarray(value, dtype=float)
    if array.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {array}")
    return array


def positive(value: float, name: str) -> float:
    """``value`` as a positive finite float."""
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value
