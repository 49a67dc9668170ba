"""Input and parameter checks shared by every delta package: one place for shapes, finiteness and
signs, each raising a :mod:`delta_description.errors` exception that names the value and the limit.

* :class:`~delta_description.errors.ParameterError` -- configuration (robot YAML, gains, limits):
  :func:`check_finite`, :func:`check_positive`, :func:`check_non_negative`, :func:`positive`,
  :func:`non_negative`, :func:`per_joint`;
* :class:`~delta_description.errors.InputError` -- run-time data (points, joint arrays, times):
  :func:`as_batch`, :func:`scalar3`, :func:`check_same_shape`, :func:`joint_array`,
  :func:`positive_time`, :func:`as_times`, :func:`as_vector3`, :func:`as_points`.

Public functions accept one point / pose of shape ``(3,)`` or a batch ``(N, 3)`` where they say so.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delta_description.errors import InputError, ParameterError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_NUMBER = (int, float, np.floating, np.integer)


# ----- parameters (ParameterError) -------------------------------------------------------------
def check_finite(where: str, value: Any) -> float:
    """``value`` as a float; ParameterError naming ``where`` unless it is a finite number."""
    if isinstance(value, bool) or not isinstance(value, _NUMBER):
        raise ParameterError(f"{where} must be a number, got {value!r} ({type(value).__name__})")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(f"{where} must be finite, got {v!r}")
    return v


def check_positive(where: str, value: Any) -> float:
    """A finite float > 0."""
    v = check_finite(where, value)
    if v <= 0.0:
        raise ParameterError(f"{where} must be > 0, got {v!r}")
    return v


def check_non_negative(where: str, value: Any) -> float:
    """A finite float >= 0."""
    v = check_finite(where, value)
    if v < 0.0:
        raise ParameterError(f"{where} must be >= 0, got {v!r}")
    return v


def positive(value: Any, where: str) -> float:
    """:func:`check_positive` with the value first (the controllers' and trajectories' order)."""
    return check_positive(where, value)


def non_negative(value: Any, where: str) -> float:
    """:func:`check_non_negative` with the value first."""
    return check_non_negative(where, value)


def per_joint(value: Any, where: str, *, positive: bool = False, non_negative: bool = False) -> FloatArray:
    """A scalar or (3,) gain/limit as a (3,) float array, validated."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ParameterError(f"{where} must be a number or 3 numbers (one per joint), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{where} must be finite, got {arr!r}")
    if positive and np.any(arr <= 0.0):
        raise ParameterError(f"{where} must be > 0, got {arr!r}")
    if non_negative and np.any(arr < 0.0):
        raise ParameterError(f"{where} must be >= 0, got {arr!r}")
    return arr.copy()


# ----- run-time data (InputError) -------------------------------------------------------------
def scalar3(value: Any, name: str) -> tuple[float, float, float] | None:
    """The three floats of a single ``(3,)`` input, or ``None`` if ``value`` is not one.

    Cheap fast path for single-point calls: lists, tuples and 1-D ndarrays of length 3.
    Raises InputError for non-finite entries.
    """
    tv = type(value)
    if tv is np.ndarray:
        if value.shape != (3,) or value.dtype.kind not in "fiu":
            return None
        items = value.tolist()
    elif (tv is tuple or tv is list) and len(value) == 3:
        items = value
    else:
        return None
    try:
        x, y, z = float(items[0]), float(items[1]), float(items[2])
    except (TypeError, ValueError):
        return None    # nested or non-numeric: the general path gives the precise error
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise InputError(f"{name} must be finite, got {[x, y, z]!r}")
    return x, y, z


def as_batch(value: Any, name: str, unit: str) -> tuple[FloatArray, bool]:
    """``value`` as a float64 ``(N, 3)`` array, and whether it was a single ``(3,)`` input.

    Raises:
        InputError: not convertible to floats, wrong shape, or NaN/inf entries (the message
            names the first bad row).
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be an array of numbers ({unit}) of shape (3,) or (N, 3), "
                         f"got {value!r}") from None
    if arr.ndim == 1 and arr.shape[0] == 3:
        single = True
        arr = arr.reshape(1, 3)
    elif arr.ndim == 2 and arr.shape[1] == 3:
        single = False
    else:
        raise InputError(f"{name} must have shape (3,) or (N, 3) ({unit}), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
        row = int(bad[0])
        where = name if single else f"{name}[{row}]"
        raise InputError(f"{where} = {arr[row].tolist()!r} {unit} contains NaN or inf "
                         f"({bad.size} bad row(s))")
    return arr, single


def check_same_shape(ref: FloatArray, other: FloatArray, ref_name: str, other_name: str,
                     single_ref: bool, single_other: bool) -> None:
    """Raise InputError unless two validated batches describe the same number of poses."""
    if single_ref != single_other or ref.shape != other.shape:
        shape_ref = (3,) if single_ref else ref.shape
        shape_other = (3,) if single_other else other.shape
        raise InputError(f"{other_name} must have the same shape as {ref_name} {shape_ref}, "
                         f"got shape {shape_other}")


def joint_array(value: Any, name: str, *, batch: bool = True) -> NDArray[np.float64]:
    """``value`` as a finite float array of shape ``(3,)`` (or ``(N, 3)`` if ``batch``).

    Raises:
        InputError: wrong shape, non-numeric, NaN or inf, naming ``name``.
    """
    if type(value) is np.ndarray and value.shape == (3,) and value.dtype == np.float64:
        if not np.isfinite(value).all():
            raise InputError(f"{name} must be finite, got {value.tolist()!r}")
        return value
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be an array of numbers of shape (3,)"
                         f"{' or (N, 3)' if batch else ''}, got {value!r}") from None
    ok = arr.shape == (3,) or (batch and arr.ndim == 2 and arr.shape[1] == 3)
    if not ok:
        raise InputError(f"{name} must have shape (3,){' or (N, 3)' if batch else ''}, "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr.tolist()!r}")
    return arr


def positive_time(value: Any, name: str = "dt") -> float:
    """A finite, strictly positive float (seconds)."""
    if isinstance(value, bool) or not isinstance(value, _NUMBER):
        raise InputError(f"{name} must be a number of seconds, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise InputError(f"{name} must be finite and > 0 s, got {v!r}")
    return v


def as_times(t: Any, where: str = "t") -> FloatArray:
    """``t`` (scalar or 1-D) as a finite float array of shape (N,), seconds."""
    arr = np.atleast_1d(np.asarray(t, dtype=np.float64))
    if arr.ndim != 1:
        raise InputError(f"{where} must be a scalar or a 1-D array of times, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{where} must be finite, got {arr[~np.isfinite(arr)][:3]!r}")
    return arr


def as_vector3(v: Any, where: str) -> FloatArray:
    """``v`` as a finite float array of shape (3,)."""
    arr = np.asarray(v, dtype=np.float64)
    if arr.shape != (3,):
        raise InputError(f"{where} must have shape (3,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{where} must be finite, got {arr!r}")
    return arr.copy()


def as_points(v: Any, where: str) -> FloatArray:
    """``v`` as a finite float array of shape (N, 3), N >= 1."""
    arr = np.asarray(v, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
        raise InputError(f"{where} must have shape (N, 3), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{where} must be finite")
    return arr.copy()


__all__ = ["BoolArray", "FloatArray", "as_batch", "as_points", "as_times", "as_vector3", "check_finite",
           "check_non_negative", "check_positive", "check_same_shape", "joint_array", "non_negative", "per_joint",
           "positive", "positive_time", "scalar3"]
