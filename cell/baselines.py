"""The comparator the paper measures against: a cubic spline, and two measures of how a path
strays from its knots.

The cubic spline is scipy's ``CubicSpline`` with ``bc_type="clamped"`` (zero velocity at both
ends, the paper's rest-to-rest condition; C2 inside) through the same knots **at the same knot
times** as the Catmull-Rom trajectory it is compared with: in :func:`cell.studies.paper_simulation`
those of the paper's planner at beta = 1 (chordal, Eq. 4) under Table 3 case 1's limits. Both end
conditions and knot times are stated by :data:`CUBIC_END_CONDITIONS` and in the tables.

Two measures, per segment between knots i and i + 1 (the paper's Fig. 11-12 say "overshoot"):

- :func:`chord_deviation`: the largest distance of the path from the chord between the two knots
  (how far the path bulges sideways; a straight segment has 0);
- :func:`overshoot_past_knots`: how far the path runs beyond either knot along the chord's
  direction (what "overshoot" means for a motion: passing a target and coming back).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from .checks import check_array, check_points
from .geometry import distance_to_segment

if TYPE_CHECKING:
    from scipy.interpolate import CubicSpline

__all__ = ["CUBIC_END_CONDITIONS", "cubic_spline", "chord_deviation", "overshoot_past_knots"]

CUBIC_END_CONDITIONS = "clamped: zero velocity at both ends (scipy CubicSpline bc_type='clamped')"
"""The cubic comparator's end conditions, as the tables state them."""


def cubic_spline(knots: np.ndarray, knot_times: np.ndarray) -> CubicSpline:
    """A clamped (zero end velocity) cubic spline through (n, 3) knots [mm] at (n,) knot times
    [s]: position in mm at time t; ``cs(t, 1)`` and ``cs(t, 2)`` its velocity and acceleration."""
    from scipy.interpolate import CubicSpline  # here: scipy.interpolate costs ~0.25 s to import

    knots = check_points(knots, "knots", min_rows=2)
    return CubicSpline(check_array(knot_times, "knot_times", (len(knots),)), knots,
                       bc_type="clamped")


def _segments(path, knots, knot_times, samples):
    knots = check_points(knots, "knots", min_rows=2)
    knot_times = check_array(knot_times, "knot_times", (len(knots),))
    frac = np.linspace(0.0, 1.0, samples)
    for i in range(len(knots) - 1):
        yield i, knots, path(knot_times[i] + frac * (knot_times[i + 1] - knot_times[i]))


def chord_deviation(path: Callable[[np.ndarray], np.ndarray], knots: np.ndarray,
                    knot_times: np.ndarray, samples: int = 400) -> np.ndarray:
    """Per segment, the largest distance in mm of a path from the chord between its knots.

    Args:
        path: maps (N,) times to (N, 3) positions in mm.
        knots: (n, 3) knots in mm.
        knot_times: (n,) times at which the path passes the knots.
        samples: samples per segment.

    Returns:
        (n - 1,) the largest distance of the path between knots i and i + 1 from the segment
        joining them, mm.
    """
    out = np.empty(len(knots) - 1)
    for i, k, p in _segments(path, knots, knot_times, samples):
        out[i] = distance_to_segment(p, k[i], k[i + 1]).max()
    return out


def overshoot_past_knots(path: Callable[[np.ndarray], np.ndarray], knots: np.ndarray,
                         knot_times: np.ndarray, samples: int = 400) -> np.ndarray:
    """Per segment, how far in mm the path runs past either of its knots along the chord.

    With ``c`` the unit chord from knot i to knot i + 1 (length L) and ``s = (p - knot_i) . c``
    the path's progress along it, the overshoot is ``max(s - L, -s, 0)`` over the segment: the
    path going beyond knot i + 1, or back behind knot i.

    Args: as :func:`chord_deviation`.

    Returns:
        (n - 1,) overshoot in mm (0 for a path that stays between its knots' normal planes).
    """
    out = np.empty(len(knots) - 1)
    for i, k, p in _segments(path, knots, knot_times, samples):
        chord = k[i + 1] - k[i]
        length = float(np.linalg.norm(chord))
        s = (p - k[i]) @ (chord / length)
        out[i] = max(float((s - length).max()), float((-s).max()), 0.0)
    return out
