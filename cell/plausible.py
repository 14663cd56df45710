"""Does an input look like one whole sole, and a path like one that follows it?

The cell cannot tell a sole from any other part by its numbers alone: a sphere, an upside-down
sole or half a scanned cloud all give a rim, knots and a bead. These checks compare what came in
with what a sole is (a footprint 100-500 mm long and 1.6-5 times as long as wide, lying bottom
down, scanned whole) and give one line saying why not: a warning where the input may still be
meant (an unusual footprint), an error where the result would be wrong (a cut-off cloud, a path
away from its knots). The mesh checks (upright, one top rim) are made where the mesh is read,
:func:`cell.sole.load_sole`. Only numpy is imported here.
"""

from __future__ import annotations

import numpy as np

from .errors import InputError, ScanError
from .geometry import bounds

__all__ = ["FOOTPRINT_LENGTH_MM", "FOOTPRINT_ASPECT", "footprint_problem", "check_whole_sole",
           "check_path_on_knots"]

FOOTPRINT_LENGTH_MM = (100.0, 500.0)
"""A sole's length (its footprint's longer side), mm: children's to the largest work boots."""

FOOTPRINT_ASPECT = (1.6, 5.0)
"""A sole's length over its width (the parametric soles: 2.1-3.9)."""

_EDGE_MM = 1.0       # a rim point this close to the cloud's bounding box lies on its edge
_CUT_MM = 10.0       # this much rim along the edge: the sole is cut off, not just touching


def footprint_problem(loop, what: str) -> str | None:
    """Why a rim (or a glue path) does not outline a sole's footprint, or None if it does.

    Args:
        loop: (M, 3) the closed rim, mm, z up.
        what: what it belongs to, to start the message (``"sole.stl"``, ``"the scanned rim"``).

    Returns:
        One line naming the size, aspect or orientation that is off, or None.
    """
    ext = np.ptp(np.asarray(loop, dtype=float)[:, :2], axis=0)
    length, width = float(ext.max()), float(ext.min())
    lo, hi = FOOTPRINT_LENGTH_MM
    alo, ahi = FOOTPRINT_ASPECT
    why = []
    if not lo <= length <= hi:
        why.append(f"{length:.0f} mm long (a sole: {lo:.0f}-{hi:.0f} mm)")
    aspect = length / max(width, 1e-9)
    if not alo <= aspect <= ahi:
        why.append(f"{aspect:.2f} times as long as wide (a sole: {alo:g}-{ahi:g})")
    if not why and ext[1] > ext[0]:
        why.append("longer along y than along x (a sole lies heel to toe along +x)")
    if not why:
        return None
    return (f"{what} does not look like a sole: its footprint is {ext[0]:.0f} x {ext[1]:.0f} mm, "
            + " and ".join(why))


def check_whole_sole(rim_points, cloud, belt: bool) -> None:
    """Refuse a rim that runs along the edge of the cloud it came from: the scan holds only part
    of the sole (half a cloud: the "rim" follows the cut).

    A cloud with a belt holds belt points all around the sole, so its rim keeps away from the
    cloud's edges; a cloud without one (cropped to the sole) is its own edge and is not checked.

    Args:
        rim_points: (M, 3) the closed rim found in ``cloud``, mm.
        cloud: (N, 3) the point cloud, mm.
        belt: whether a belt plane was found in the cloud.

    Raises:
        ScanError: naming where and for how long the rim follows the cloud's edge.
    """
    if not belt:
        return
    rim = np.asarray(rim_points, dtype=float)[:, :2]
    lo, hi = bounds(cloud[:, :2])
    seg = np.linalg.norm(np.roll(rim, -1, axis=0) - rim, axis=1)
    for axis, side, bound in ((0, "x", lo[0]), (0, "x", hi[0]), (1, "y", lo[1]), (1, "y", hi[1])):
        near = np.abs(rim[:, axis] - bound) <= _EDGE_MM
        length = float(seg[near & np.roll(near, -1)].sum())
        if length > _CUT_MM:
            raise ScanError(f"the rim runs {length:.0f} mm along the cloud's edge at {side} = "
                            f"{bound:.1f} mm: the cloud holds only part of the sole (cut off?); "
                            "scan the whole sole")


def check_path_on_knots(path, knots, what: str = "the trajectory") -> None:
    """Refuse a TCP path that does not follow the knots it is said to pass, or that dips below the
    belt: a path planned for another part or frame (40 mm below the sole, say) would drive the
    nozzle into the part.

    Args:
        path: (N, 3) TCP positions, sole frame, mm (z = 0 on the belt).
        knots: (K, 3) the closed knot loop it should follow (sole frame, mm), or None.
        what: the path's name for the message.

    Raises:
        InputError: naming the first sample below the belt, or the farthest from the knots.
    """
    p = np.asarray(path, dtype=float)
    below = np.flatnonzero(p[:, 2] < -1e-6)
    if len(below):
        i = int(below[np.argmin(p[below, 2])])
        raise InputError(f"{what} goes {-p[i, 2]:.1f} mm below the belt (z < 0 in the sole frame) "
                         f"at sample {i}: the nozzle would drive into the belt")
    if knots is None:
        return
    from .geometry import distance_to_loop, segment_lengths

    k = np.asarray(knots, dtype=float)
    tol = 5.0 + 0.3 * float(segment_lengths(k).max())  # a spline bulges between sparse knots
    d = distance_to_loop(p, k)
    i = int(np.argmax(d))
    if d[i] > tol:
        raise InputError(f"{what} runs up to {d[i]:.1f} mm from its knots (sample {i}; at most "
                         f"{tol:.1f} mm here): it was not planned through them, or not in their "
                         "frame")
