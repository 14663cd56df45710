"""The one validation vocabulary of SoleCell: ``check_*`` helpers used at every public boundary.

Each helper converts its argument (``np.asarray(..., dtype=float)`` for arrays), checks it and
returns it, or raises the project's own error with the offending name, index or value in the
message and as attributes (pytransform3d style: ``check_points(p, "knots")`` ->
``InputError("Expected knots of shape (N, 3), got (4, 2)")``). Nothing here imports more than
numpy, so every module can use it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from .errors import InputError, LimitError, ScanError

__all__ = ["check_number", "check_int", "check_bool", "check_increasing", "check_choice",
           "check_points", "check_array", "check_cloud", "check_rotations", "check_unit_quaternion"]


def check_number(value: Any, name: str, *, positive: bool = False, low: float | None = None,
                 high: float | None = None, low_open: bool = False,
                 high_open: bool = False) -> float:
    """A finite real number (not a bool), optionally > 0 and within [low, high].

    Args:
        value: what the caller gave.
        name: the setting's name, for the message (e.g. ``"v_max_mm_s"``).
        positive: require value > 0.
        low, high: inclusive bounds (``low_open`` / ``high_open``: require value > low /
            value < high). With both, the message names the interval: ``in [0, 0.5]``.

    Returns:
        the value as a float.

    Raises:
        LimitError: with ``name`` and ``value``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise LimitError(f"{name} must be a number, got {value!r}", name, None)
    v = float(value)
    if not math.isfinite(v):
        raise LimitError(f"{name} must be a finite number, got {value!r}", name, v)
    if positive and v <= 0:
        raise LimitError(f"{name} must be > 0, got {v:g}", name, v)
    below = low is not None and (v < low or (low_open and v == low))
    above = high is not None and (v > high or (high_open and v == high))
    if (below or above) and low is not None and high is not None:
        raise LimitError(f"{name} must be in {'(' if low_open else '['}{low:g}, {high:g}"
                         f"{')' if high_open else ']'}, got {v:g}", name, v)
    if below:
        raise LimitError(f"{name} must be {'>' if low_open else '>='} {low:g}, got {v:g}", name, v)
    if above:
        raise LimitError(f"{name} must be {'<' if high_open else '<='} {high:g}, got {v:g}", name, v)
    return v


def check_int(value: Any, name: str, *, low: int | None = None, high: int | None = None) -> int:
    """An integer (not a bool, not a float) within [low, high].

    Raises:
        LimitError: with ``name`` and ``value``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise LimitError(f"{name} must be an integer, got {value!r}", name, None)
    v = int(value)
    if (low is not None and v < low) or (high is not None and v > high):
        rng = (f">= {low}" if high is None else f"<= {high}" if low is None
               else f"in [{low}, {high}]")
        raise LimitError(f"{name} must be an integer {rng}, got {v}", name, v)
    return v


def check_bool(value: Any, name: str) -> bool:
    """True or False itself (not 0/1, not a string such as ``"no"``, which would be truthy).

    Raises:
        InputError: naming the setting.
    """
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} must be true or false, got {value!r}")
    return bool(value)


def check_increasing(t: Any, name: str = "t_s") -> np.ndarray:
    """A finite (N,) array whose every value is larger than the one before (sample times).

    Raises:
        InputError: naming the first sample that does not increase (``index``) and its value.
    """
    a = check_array(t, name, (None,))
    bad = np.flatnonzero(~(np.diff(a) > 0))
    if len(bad):
        i = int(bad[0]) + 1
        exc = InputError(f"{name} must increase; sample {i} does not ({a[i]:.6g} after "
                         f"{a[i - 1]:.6g})")
        exc.index = i  # type: ignore[attr-defined]
        raise exc
    return a


def check_choice(value: Any, name: str, choices: Iterable[str]) -> str:
    """One of a set of strings (a mode).

    Raises:
        InputError: naming the choices.
    """
    options = tuple(choices)
    if not isinstance(value, str) or value not in options:
        raise InputError(f"{name} must be one of {', '.join(map(repr, options))}; got {value!r}")
    return value


def check_array(a: Any, name: str, shape: tuple[int | None, ...], *, min_rows: int = 0,
                error: type[InputError] = InputError) -> np.ndarray:
    """A finite float array of a given shape (``None`` = any length on that axis).

    Args:
        a: array-like.
        name: what it is, for the message.
        shape: e.g. ``(None, 3)`` for (N, 3), ``(None,)`` for (N,), ``(6,)``.
        min_rows: the fewest rows (first axis) accepted.
        error: the :class:`~cell.errors.InputError` subclass to raise (e.g. ``KnotError``); it
            is built from the message alone.

    Returns:
        the array as float.

    Raises:
        InputError: (or ``error``) wrong shape, too few rows, or a non-finite entry, whose row
            is named and set as the error's ``index`` attribute.
    """
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        raise error(f"{name} must be numbers, an array of shape {_shape_text(shape)}") from None
    if arr.ndim != len(shape) or any(s is not None and s != d
                                     for s, d in zip(shape, arr.shape, strict=True)):
        raise error(f"Expected {name} of shape {_shape_text(shape)}, got {arr.shape}")
    if arr.ndim and len(arr) < min_rows:
        raise error(f"{name} needs at least {min_rows} rows, got {len(arr)}")
    finite = np.isfinite(arr)
    if not finite.all():
        bad = int(np.flatnonzero(~finite.reshape(len(arr), -1).all(axis=1))[0]) if arr.ndim else 0
        exc = error(f"{name}[{bad}] is not finite")
        exc.index = bad  # type: ignore[attr-defined]
        raise exc
    return arr


def check_points(p: Any, name: str = "points", *, min_rows: int = 1,
                 error: type[InputError] = InputError) -> np.ndarray:
    """An (N, 3) finite float array of positions (N >= ``min_rows``)."""
    return check_array(p, name, (None, 3), min_rows=min_rows, error=error)


def check_cloud(points: Any, name: str = "cloud") -> np.ndarray:
    """A scanned point cloud: (N, 3) finite points in mm, N >= 1, not in metres.

    Raises:
        InputError: wrong shape, a non-finite point (``index``), or a cloud spanning under
            2 mm (metres given for millimetres).
        ScanError: no points.
    """
    pts = check_array(points, name, (None, 3))
    if len(pts) == 0:
        raise ScanError(f"{name} is empty")
    from .geometry import bounds  # (geometry imports this module)

    lo, hi = bounds(pts)  # column by column: 28 ms against 3 ms for a 450 k-point scan
    extent = hi - lo
    if len(pts) > 1 and extent.max() < 2.0:
        raise InputError(f"{name} spans only {extent.round(4).tolist()}: in metres? "
                         "SoleCell reads clouds in mm (scale by 1000)")
    return pts


def check_rotations(r: Any, n: int | None = None, name: str = "rotations",
                    tol: float = 1e-6) -> np.ndarray:
    """(N, 3, 3) proper rotation matrices (orthonormal, det +1 within ``tol``).

    Raises:
        InputError: wrong shape, or the index of the first matrix that is not a rotation.
    """
    a = check_array(r, name, (n, 3, 3))
    err = np.abs(np.einsum("nji,njk->nik", a, a) - np.eye(3)).max(axis=(1, 2)) if len(a) else []
    bad = np.flatnonzero((np.asarray(err) > tol) | (np.linalg.det(a) <= 0)) if len(a) else np.empty(0, int)
    if len(bad):
        raise InputError(f"{name}[{int(bad[0])}] is not a proper rotation matrix")
    return a


def check_unit_quaternion(q: Any, name: str = "orientation_xyzw") -> np.ndarray:
    """A (4,) quaternion (x, y, z, w) of unit length (within 1e-3); returned normalised."""
    a = check_array(q, name, (4,))
    norm = float(np.linalg.norm(a))
    if abs(norm - 1.0) > 1e-3:
        raise InputError(f"{name} must be a unit quaternion (x, y, z, w), got length {norm:.4g}")
    return a / norm


def _shape_text(shape: tuple[int | None, ...]) -> str:
    dims = ["N" if s is None else str(s) for s in shape]
    return f"({dims[0]},)" if len(dims) == 1 else f"({', '.join(dims)})"
