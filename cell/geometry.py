"""Closed polylines: length, area, orientation, tangents, resampling, distances, filters.

Every loop the cell passes around (rims, glue paths, knot loops, planned paths) is an (M, D)
float array in mm, D = 2 or 3 (x, y[, z]), closed without repeating its first point: the segment
from the last point back to the first is part of the loop. Where a function takes extra columns
(normals, flags), arc length is measured over the first three columns only and the others are
interpolated along. The functions work in whatever frame the points are in; "counter-clockwise"
is seen from +z.

Only numpy is imported at module level (scipy inside the functions that use it), so every
module can use this one.
"""

from __future__ import annotations

import numpy as np

from .checks import check_array, check_int, check_number
from .errors import InputError

__all__ = ["bounds", "segment_lengths", "arc_length", "loop_length", "signed_area", "order_loop",
           "loop_tangents", "resample_loop", "subdivide_loop", "distance_to_segment",
           "project_to_loop", "distance_to_loop", "hausdorff", "loop_box_filter"]


def bounds(points) -> tuple[np.ndarray, np.ndarray]:
    """((d,) lowest, (d,) highest) value of each column of (N, d) points (any d; a view such as
    ``cloud[:, :2]`` too): column by column, because ``points.min(axis=0)`` walks the rows and
    took 10x as long (25 ms against 2.4 ms for both of 600 000 points' x and y, a one-off
    timing). Exact: the same numbers."""
    p = np.asarray(points)
    cols = range(p.shape[1])
    return (np.array([p[:, k].min() for k in cols]), np.array([p[:, k].max() for k in cols]))


def _loop(points, name: str = "loop", min_rows: int = 2) -> np.ndarray:
    return check_array(points, name, (None, None), min_rows=min_rows)


def segment_lengths(points, closed: bool = True) -> np.ndarray:
    """Length in [mm] of each segment: (M,) for a loop (the closing one last), (M - 1,) open."""
    p = _loop(points, min_rows=1)[:, :3]
    return np.linalg.norm(np.diff(p, axis=0, append=p[:1]) if closed else np.diff(p, axis=0),
                          axis=1)


def arc_length(points, closed: bool = True) -> np.ndarray:
    """Arc length in [mm] from the first point to each point: (M + 1,) for a loop (the last
    entry is its length, back at the first point), (M,) for an open polyline."""
    return np.concatenate([[0.0], np.cumsum(segment_lengths(points, closed))])


def loop_length(points) -> float:
    """Length in [mm] of a closed polyline (M, 2 or 3), the closing segment included."""
    return float(segment_lengths(points).sum())


def signed_area(points) -> float:
    """Signed area in [mm^2] enclosed by the loop's (x, y): > 0 when counter-clockwise."""
    xy = _loop(points, min_rows=1)
    # about the centroid: the shoelace sum of a loop far from the origin cancels digits
    x, y = xy[:, 0] - xy[:, 0].mean(), xy[:, 1] - xy[:, 1].mean()
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def order_loop(points) -> np.ndarray:
    """The loop in the project's order: counter-clockwise from +z, starting at its smallest x
    (the heel in the sole frame), first point not repeated. Extra columns come along."""
    p = _loop(points, min_rows=3)
    if np.allclose(p[0], p[-1]):
        p = p[:-1]
    if signed_area(p) < 0:
        p = p[::-1]
    return np.roll(p, -int(np.argmin(p[:, 0])), axis=0)


def loop_tangents(points, window: int = 1) -> np.ndarray:
    """(M, D) unit tangents of a loop by central differences over +-``window`` samples."""
    p = _loop(points, min_rows=3)
    t = np.roll(p, -window, axis=0) - np.roll(p, window, axis=0)
    norm = np.linalg.norm(t, axis=1, keepdims=True)
    if not norm.all():
        raise InputError(f"the loop has no direction at point {int(np.argmin(norm))}: its "
                         f"neighbours {window} samples either side coincide")
    return t / norm


def resample_loop(points, n: int, start_mm: float = 0.0) -> np.ndarray:
    """Resample a closed polyline to ``n`` points equally spaced in arc length.

    Args:
        points: (M, D) loop, first point not repeated; columns beyond the third (e.g.
            ``[xyz, normals]``) are interpolated along with the coordinates.
        n: number of samples wanted, >= 1.
        start_mm: arc length from ``points[0]`` to the first sample, mm.

    Returns:
        (n, D) samples on the loop's segments, in its direction.

    Raises:
        InputError: bad shapes, or a loop of length 0.
    """
    p = _loop(points)
    n = check_int(n, "n", low=1)
    s = arc_length(p)
    if s[-1] <= 0:
        raise InputError("cannot resample a loop of length 0")
    closed = np.vstack([p, p[:1]])
    targets = (check_number(start_mm, "start_mm") + np.arange(n) * s[-1] / n) % s[-1]
    return np.column_stack([np.interp(targets, s, closed[:, k]) for k in range(p.shape[1])])


def subdivide_loop(points, max_step_mm: float) -> np.ndarray:
    """The same loop with points inserted so no segment is longer than ``max_step_mm``.

    Every original point is kept (each segment is cut into ``ceil(length / max_step_mm)``
    equal pieces), so the polyline itself is unchanged; extra columns are interpolated.

    Returns:
        (K, D) points, K >= M.
    """
    p = _loop(points, min_rows=1)
    k, frac, _ = _pieces(segment_lengths(p), check_number(max_step_mm, "max_step_mm",
                                                          positive=True))
    return p[k] + frac[:, None] * (np.roll(p, -1, axis=0) - p)[k]


def _pieces(lengths: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut each segment into ``ceil(length / step)`` pieces: (the original segment of each new
    point, its fraction along that segment, the pieces per segment)."""
    pieces = np.maximum(np.ceil(lengths / step).astype(int), 1)
    k = np.repeat(np.arange(len(lengths)), pieces)
    frac = (np.arange(len(k)) - np.repeat(np.cumsum(pieces) - pieces, pieces)) / pieces[k]
    return k, frac, pieces


def distance_to_segment(points, a, b) -> np.ndarray:
    """(N,) distance in [mm] from (N, D) points to the segment from ``a`` to ``b`` (D,)."""
    q = _loop(points, "points", min_rows=0)
    a = check_array(a, "a", (q.shape[1],))
    ab = check_array(b, "b", (q.shape[1],)) - a
    s = np.clip((q - a) @ ab / max(ab @ ab, 1e-300), 0.0, 1.0)
    return np.linalg.norm(q - (a + s[:, None] * ab), axis=1)


def project_to_loop(query, loop) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The nearest point of a closed polyline to each query point, exactly.

    Args:
        query: (N, D) points, mm.
        loop: (M, D) closed polyline, same frame, M >= 2.

    Returns:
        ``(distance, segment, fraction)``: (N,) distance in [mm]; (N,) int, the nearest point
        lies on the segment from ``loop[segment]`` to ``loop[(segment + 1) % M]``; (N,) its
        fraction along that segment, in [0, 1]. Ties go to the earlier segment around the
        nearest vertex.
    """
    # The segments on either side of the k nearest vertices (cKDTree), k = 1 first. The nearest
    # point lies on a segment with an end v that |q - v|^2 <= d^2 + (half the longest segment)^2
    # (Pythagoras: q - foot is normal to the segment), so once the (k+1)-th nearest vertex is
    # farther than that for the best d found, nothing closer was missed; k = 2, 16, 128, ... for
    # the queries not yet sure (on a rim sampled at 0.5 mm, 1 droplet in 20 000 needs k > 1).
    # Segments longer than twice the median are searched in pieces, so that one long segment
    # does not widen that bound for all. Hand-written because no library has it in 3-D (scipy,
    # trimesh, open3d: point-to-point or point-to-mesh; shapely: 2-D). Measured with
    # benchmarks/bench_geometry.py: 1.4-1.9x the time of the search at the nearest vertex only
    # that it replaced (wrong by up to 6 mm off a 169-knot loop), 6-180x faster than brute force.
    from scipy.spatial import cKDTree

    orig = _loop(loop)
    q = check_array(query, "query", (None, orig.shape[1]))
    lengths = segment_lengths(orig)
    piece_of, start, pieces = _pieces(lengths, max(2.0 * float(np.median(lengths)),
                                                   lengths.sum() / (4 * len(orig)), 1e-300))
    p = orig[piece_of] + start[:, None] * (np.roll(orig, -1, axis=0) - orig)[piece_of]
    m, n = len(p), len(q)
    e = np.roll(p, -1, axis=0) - p
    e2 = np.maximum(np.einsum("ij,ij->i", e, e), 1e-300)  # a repeated point: a segment of 0
    reach2 = 0.25 * float(e2.max())
    tree = cKDTree(p)
    dist, seg, frac = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n)
    todo, k = np.arange(n), 1
    while len(todo):
        kq, unsure = min(m, k + 1), []
        for rows in np.array_split(todo, max(1, len(todo) * k // 250_000)):  # bounded memory
            dk, ik = (np.reshape(x, (len(rows), kq)) for x in tree.query(q[rows], k=kq))
            # the segments before and after each near vertex, in that order (a tie keeps the
            # earlier); one (rows, 2k, D) block, but a row at a time is faster for k = 1, 2
            cand = np.stack([(ik[:, :k] - 1) % m, ik[:, :k]], axis=2).reshape(len(rows), 2 * k)
            qr = q[rows, None, :] if k > 2 else q[rows]
            best, bs, bt = np.full(len(rows), np.inf), cand[:, 0], np.zeros(len(rows))
            for s in [cand] if k > 2 else cand.T:
                pa, ab = p[s], e[s]
                t = np.clip(np.einsum("...d,...d->...", qr - pa, ab) / e2[s], 0.0, 1.0)
                d = np.linalg.norm(qr - (pa + t[..., None] * ab), axis=-1)
                if k > 2:
                    j = np.argmin(d, axis=1)[:, None]
                    s, t, d = (np.take_along_axis(x, j, axis=1)[:, 0] for x in (s, t, d))
                better = d < best
                best, bs, bt = np.where(better, d, best), np.where(better, s, bs), np.where(better, t, bt)
            dist[rows], seg[rows], frac[rows] = best, bs, bt
            if kq > k:
                unsure.append(rows[~(dk[:, -1] ** 2 > dist[rows] ** 2 + reach2)])
        todo = np.concatenate(unsure) if unsure else todo[:0]
        k = min(m, 2 if k == 1 else 8 * k)
    return dist, piece_of[seg], np.minimum(start[seg] + frac / pieces[piece_of[seg]], 1.0)


def distance_to_loop(query, loop) -> np.ndarray:
    """(N,) distance in [mm] from each (N, D) query point to the closed polyline (M, D)."""
    return project_to_loop(query, loop)[0]


def hausdorff(a, b) -> float:
    """Symmetric Hausdorff distance in [mm] between two closed polylines (M, D) and (K, D).

    The larger of the two directed maxima, each taken over one loop's points to the other
    polyline (exact point-to-segment distances): it is the Hausdorff distance of the curves up
    to half the longest segment, so sample curves densely (a planned path at 20 000 points).
    """
    return float(max(distance_to_loop(a, b).max(), distance_to_loop(b, a).max()))


def loop_box_filter(values, k: int, axis: int = 0) -> np.ndarray:
    """Centred moving average over ``k`` (odd) samples along a loop, wrapping around.

    A window of the whole loop or more gives the loop's mean everywhere; ``k = 1`` returns the
    values unchanged.
    """
    from scipy import ndimage

    v = np.asarray(values, dtype=float)
    k = check_int(k, "k", low=1)
    if k % 2 == 0:
        raise InputError(f"the box filter needs an odd window (centred), got k={k}")
    if k == 1:
        return v
    if k >= v.shape[axis]:
        return np.broadcast_to(v.mean(axis=axis, keepdims=True), v.shape).copy()
    return ndimage.uniform_filter1d(v, k, axis=axis, mode="wrap")
