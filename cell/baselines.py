"""The comparator the paper measures against: a clamped cubic spline, and an overshoot measure.

The cubic spline (scipy's ``CubicSpline`` with zero end velocities) runs through the same knots
at the same knot times as the Catmull-Rom path. The paper (Fig. 11-12) finds that it overshoots
between knots 3 and 4 of both Table 1 tasks; :func:`overshoot` measures that.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.interpolate import CubicSpline

from .errors import InputError

__all__ = ["cubic_spline", "overshoot", "polyline_distance"]


def cubic_spline(knots: np.ndarray, knot_times: np.ndarray) -> CubicSpline:
    """A clamped (zero end velocity) cubic spline through (n, 3) knots at (n,) knot times."""
    knots = np.asarray(knots, dtype=float)
    knot_times = np.asarray(knot_times, dtype=float)
    if knots.ndim != 2 or knots.shape[1] != 3 or len(knot_times) != len(knots):
        raise InputError(f"Expected (n, 3) knots and (n,) times, got {knots.shape} and {knot_times.shape}")
    return CubicSpline(knot_times, knots, bc_type="clamped")


def polyline_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance in mm from (N, 3) points to the line segment from ``a`` to ``b`` (3,)."""
    ab = b - a
    s = np.clip((points - a) @ ab / max(ab @ ab, 1e-300), 0.0, 1.0)
    return np.linalg.norm(points - (a + s[:, None] * ab), axis=1)


def overshoot(path: Callable[[np.ndarray], np.ndarray], knots: np.ndarray, knot_times: np.ndarray,
              samples: int = 400) -> np.ndarray:
    """Per segment, the largest deviation in mm of a path from the knot polyline.

    Args:
        path: maps (N,) times to (N, 3) positions in mm.
        knots: (n, 3) knots in mm.
        knot_times: (n,) times at which the path passes the knots.
        samples: samples per segment.

    Returns:
        (n - 1,) deviation of the path between knots i and i + 1 from the chord between them.
    """
    knots = np.asarray(knots, dtype=float)
    out = np.empty(len(knots) - 1)
    frac = np.linspace(0.0, 1.0, samples)
    for i in range(len(knots) - 1):
        t = knot_times[i] + frac * (knot_times[i + 1] - knot_times[i])
        out[i] = polyline_distance(path(t), knots[i], knots[i + 1]).max()
    return out
