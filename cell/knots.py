"""Rim -> N knots with tool frames: what the planner moves through and the nozzle follows.

The knots are taken along the rim (or the glue path inside it) from the loop's start (its
smallest x, the heel in the sole frame), counter-clockwise seen from +z, the loop not repeated
(the planner closes it), spaced one of three ways (:data:`KNOT_SPACINGS`):

- ``arc``: equal arc length (this project's default; evenly spaced knots make beta irrelevant,
  as the paper's task #1 shows);
- ``scan-lines``: equal belt travel, on the smoothed loop: where a profile scanner's lines cross
  the rim, one per line on each side, sparse where the rim runs across the belt at heel and toe;
- ``subsample``: the paper's way (§4.2: "43 points ... sampled from 262 scanned points"): every
  k-th of the scanner's own rim points (:func:`scan_rim_points`: per profile line and crossing,
  the measured point nearest the rim, noise and all), moved onto the glue path.

The paper's counts are 169, 85 and 43 (§4.2); any n >= 4 works, or (``arc``) the fewest knots
whose planned path stays within a tolerance of the rim.

Each knot carries a tool frame: the unit tangent along the loop, the top surface's unit normal
(made orthogonal to the tangent), and ``inward = normal x tangent``, the direction into the sole
along its surface (left of travel on a counter-clockwise loop). Positions are in mm, in the
frame of the cloud they came from.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .checks import check_choice, check_cloud, check_int, check_number, check_points
from .errors import InputError, KnotError
from .geometry import hausdorff, loop_tangents, resample_loop, segment_lengths
from .rim import Rim, RimSettings, extract_rim, inset_rim

__all__ = [
    "KNOT_COLUMNS",
    "PAPER_COUNTS",
    "KNOT_SPACINGS",
    "Knots",
    "resample_knots",
    "scan_rim_points",
    "knots_from_cloud",
    "fewest_knots",
    "planned_loop",
    "read_knots_csv",
    "plot_knots",
]

logger = logging.getLogger(__name__)

KNOT_COLUMNS = ("x_mm", "y_mm", "z_mm", "tx", "ty", "tz", "nx", "ny", "nz")
"""Header of a knots CSV: position in mm, unit tangent, unit surface normal."""

PAPER_COUNTS = (169, 85, 43)
"""The paper's knot counts (§4.2)."""


@dataclass(frozen=True, eq=False)
class Knots:
    """Knots on a closed loop with a tool frame each.

    Attributes:
        positions: (n, 3) knots in mm (loop not repeated, counter-clockwise from +z).
        tangents: (n, 3) unit tangents along the loop.
        normals: (n, 3) unit top-surface normals, orthogonal to the tangents.
        margin_mm: how far inside the rim they lie, along the top surface.
    """

    positions: np.ndarray
    tangents: np.ndarray
    normals: np.ndarray
    margin_mm: float = 0.0

    def __post_init__(self):
        arrays = {name: check_points(getattr(self, name), f"Knots.{name}", error=KnotError).copy()
                  for name in ("positions", "tangents", "normals")}
        n = len(arrays["positions"])
        if n < 4 or any(len(a) != n for a in arrays.values()):
            raise KnotError(f"need n >= 4 knots with one tangent and normal each, got "
                            f"{[len(a) for a in arrays.values()]}")
        for name in ("tangents", "normals"):
            norm = np.linalg.norm(arrays[name], axis=1)
            bad = np.flatnonzero(np.abs(norm - 1) > 1e-3)
            if len(bad):
                raise KnotError(f"Knots.{name}[{bad[0]}] is not a unit vector (length "
                                f"{norm[bad[0]]:.4g})", int(bad[0]))
            arrays[name] /= norm[:, None]
        dots = np.abs(np.einsum("ij,ij->i", arrays["tangents"], arrays["normals"]))
        if dots.max() > 1e-3:
            i = int(np.argmax(dots))
            raise KnotError(f"knot {i}: tangent and normal are not orthogonal (cos {dots[i]:.3g})", i)
        for name, a in arrays.items():
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n(self) -> int:
        """Number of knots."""
        return len(self.positions)

    @property
    def inward(self) -> np.ndarray:
        """(n, 3) unit vectors into the sole along its surface: normal x tangent."""
        return np.cross(self.normals, self.tangents)

    @property
    def spacing_mm(self) -> np.ndarray:
        """(n,) distance from each knot to the next, the closing one included, mm."""
        return segment_lengths(self.positions)

    @property
    def spacing_cv(self) -> float:
        """Coefficient of variation of :attr:`spacing_mm` (0 for perfectly even knots)."""
        s = self.spacing_mm
        return float(s.std() / s.mean())

    def to_csv(self, path: str | os.PathLike, *, force: bool = False) -> Path:
        """Write ``x_mm,y_mm,z_mm,tx,ty,tz,nx,ny,nz``, one row per knot (never over a file
        unless ``force``)."""
        from .io import write_csv

        return write_csv(path, KNOT_COLUMNS, np.hstack([self.positions, self.tangents,
                                                        self.normals]), force=force, fmt="%.6f")


def read_knots_csv(path: str | os.PathLike) -> Knots:
    """Read a knots CSV written by :meth:`Knots.to_csv`.

    A file with only ``x_mm,y_mm,z_mm`` gets frames from the loop itself (tangents by central
    differences, normals +z made orthogonal to them).

    Raises:
        InputError: missing file, missing columns, non-numeric rows.
        KnotError: fewer than 4 knots, non-unit or non-orthogonal frame vectors.
    """
    from .io import read_csv

    cols = read_csv(path, KNOT_COLUMNS[:3])
    pos = np.column_stack([cols[c] for c in KNOT_COLUMNS[:3]])
    if all(c in cols for c in KNOT_COLUMNS[3:]):
        tan = np.column_stack([cols[c] for c in KNOT_COLUMNS[3:6]])
        nrm = np.column_stack([cols[c] for c in KNOT_COLUMNS[6:]])
    else:
        if len(pos) < 4:
            raise KnotError(f"{path}: need at least 4 knots, got {len(pos)}")
        tan, nrm = _frames(pos, np.tile([0.0, 0.0, 1.0], (len(pos), 1)))
    try:
        return Knots(pos, tan, nrm)
    except KnotError as exc:
        raise KnotError(f"{path}: {exc}", exc.index) from None


def _frames(points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents of a closed loop and the normals made orthogonal to them (Gram-Schmidt)."""
    t = loop_tangents(points)
    n = normals - np.einsum("ij,ij->i", normals, t)[:, None] * t
    return t, n / np.linalg.norm(n, axis=1, keepdims=True)


def _check_count(n, available: int) -> int:
    n = check_int(n, "the number of knots", low=4)
    if n > available:
        raise InputError(f"{n} knots asked for, but the loop has only {available} points to "
                         "take them from")
    return n


KNOT_SPACINGS = ("arc", "scan-lines", "subsample")
"""How knots are spread along a loop: ``arc`` = equal arc length; ``scan-lines`` = equal belt
travel (x) on the smoothed loop, one per scan line on each side, sparse where the rim runs
across the belt at heel and toe; ``subsample`` = every k-th of the scanner's own rim points
(:func:`scan_rim_points`), as the paper took 43 of its 262 scanned points."""


def scan_rim_points(rim: Rim, points, *, loop: Rim | None = None,
                    radius_mm: float = 1.0) -> np.ndarray:
    """The scanner's own points on the rim: per profile line and per place the rim crosses it,
    the measured point of that profile nearest the rim (what a profiler's edge detection
    reports: raw, noise and all, one per line on each side, sparse at heel and toe).

    Args:
        rim: the rim found in ``points`` (:func:`cell.rim.extract_rim`).
        points: (N, 3) the scan in the belt frame, mm: a profile's points share one x.
        loop: the glue path inside the rim (:func:`cell.rim.inset_rim`): each point is moved by
            the inset at its place (the nearest glue-path sample to its crossing, minus the
            crossing), so the points lie on the glue path with the scan's own scatter.
        radius_mm: a crossing with no measured point this close [mm] on its profile has none.

    Returns:
        (R, 3) points in loop order from the rim's start (smallest x), belt frame, mm.

    Raises:
        InputError: bad points, or fewer than 4 rim points found (not a belt-frame scan?).
    """
    from scipy.spatial import cKDTree

    pts = check_cloud(points)
    check_number(radius_mm, "radius_mm", positive=True)
    r = rim.points
    pts = pts[(pts[:, 2] > r[:, 2].min() - radius_mm) & (pts[:, 2] < r[:, 2].max() + radius_mm)]
    xs = np.unique(pts[:, 0])  # the profile lines
    # where each rim segment crosses a line: x_line in [x_i, x_i+1) (either direction), circular
    a, b = r, np.roll(r, -1, axis=0)
    lo, hi = np.minimum(a[:, 0], b[:, 0]), np.maximum(a[:, 0], b[:, 0])
    first, last = np.searchsorted(xs, lo), np.searchsorted(xs, hi)
    seg = np.repeat(np.arange(len(r)), last - first)
    line = np.concatenate([np.arange(f, e) for f, e in zip(first, last, strict=True)]
                          ).astype(np.int64) if len(seg) else np.zeros(0, np.int64)
    frac = (xs[line] - a[seg, 0]) / (b[seg, 0] - a[seg, 0])
    cross = a[seg] + frac[:, None] * (b[seg] - a[seg])
    # the nearest measured point on the same profile: x scaled so other lines are far away
    far = 1e6
    tree = cKDTree(np.column_stack([pts[:, 0] * far, pts[:, 1:]]))
    dist, near = tree.query(np.column_stack([cross[:, 0] * far, cross[:, 1:]]),
                            distance_upper_bound=radius_mm)
    ok = np.isfinite(dist)
    order = np.argsort(seg[ok] + frac[ok], kind="stable")  # loop order
    near, cross = near[ok][order], cross[ok][order]
    _, keep = np.unique(near, return_index=True)  # two crossings, one point: once
    keep = np.sort(keep)
    raw, cross = pts[near[keep]], cross[keep]
    if len(raw) < 4:
        raise InputError(f"only {len(raw)} scanned points found on the rim: is the cloud a "
                         "belt-frame scan (profiles at constant x)?")
    if loop is not None:
        _, j = cKDTree(loop.points).query(cross)
        raw = raw + loop.points[j] - cross
    return raw


def resample_knots(rim: Rim, n: int | None = 85, *, tolerance_mm: float | None = None,
                   beta: float = 1.0, spacing: str = "arc", raw_points=None) -> Knots:
    """Take knots along a rim (or glue path), starting at its first point.

    Args:
        rim: the loop (:func:`cell.rim.extract_rim` / :func:`cell.rim.inset_rim`), belt frame
            for ``scan-lines`` (x is the belt's travel).
        n: number of knots, >= 4 (the paper: 169, 85, 43). Ignored with ``tolerance_mm``.
        tolerance_mm: instead of ``n``: the fewest knots whose planned path
            (:func:`planned_loop`) stays within this distance of the loop, mm (``arc`` only).
        beta: knot-time exponent the planner will use (only with ``tolerance_mm``).
        spacing: one of :data:`KNOT_SPACINGS`.
        raw_points: for ``subsample``: (R, 3) the scanner's rim points on the loop, in loop
            order (:func:`scan_rim_points` with ``loop=rim``); the knots are the points
            ``floor(i R / n)``, i = 0..n-1: every k-th for k = R / n.

    Returns:
        The knots, frames from the loop's tangents and surface normals (for ``subsample``,
        those of the loop sample nearest each point).

    Raises:
        InputError: n < 4, more knots than the loop (or the raw points) has points, bad
            tolerance or spacing, ``subsample`` without raw points.
    """
    if not isinstance(rim, Rim):
        raise InputError(f"rim must be a Rim, got {type(rim).__name__}")
    check_choice(spacing, "spacing", KNOT_SPACINGS)
    if spacing == "subsample":
        from scipy.spatial import cKDTree

        if raw_points is None or tolerance_mm is not None:
            raise InputError("spacing='subsample' takes every k-th of the scanner's rim points: "
                             "give raw_points (cell.knots.scan_rim_points), and n, not "
                             "tolerance_mm")
        raw = check_points(raw_points, "raw_points", min_rows=4)
        n = _check_count(n, len(raw))
        pick = raw[(np.arange(n) * len(raw)) // n]
        dense = resample_knots(rim, len(rim.points))  # frames at every loop sample
        _, j = cKDTree(dense.positions).query(pick)
        return Knots(pick, dense.tangents[j], dense.normals[j], dense.margin_mm)
    if spacing == "scan-lines":
        if tolerance_mm is not None:
            raise InputError("tolerance_mm picks knots at equal arc length; it cannot go with "
                             "spacing='scan-lines'")
        n = _check_count(n, len(rim.points))
        dense = resample_knots(rim, len(rim.points))  # frames at every loop sample
        p = dense.positions
        travel = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(p[:, 0])))])
        total = travel[-1] + abs(p[0, 0] - p[-1, 0])
        idx = np.unique(np.searchsorted(travel, np.arange(n) * total / n))
        idx = idx[idx < len(p)]
        return Knots(p[idx], dense.tangents[idx], dense.normals[idx], dense.margin_mm)
    if tolerance_mm is not None:
        n = fewest_knots(rim, tolerance_mm, beta=beta)
    n = _check_count(n, len(rim.points))
    # the loop's own tangents and normals, interpolated to the knots with the positions
    tan, nrm = _frames(rim.points, rim.normals)
    s = resample_loop(np.column_stack([rim.points, tan, nrm]), n)
    tan, nrm = s[:, 3:6] / np.linalg.norm(s[:, 3:6], axis=1, keepdims=True), s[:, 6:9]
    nrm = nrm - np.einsum("ij,ij->i", nrm, tan)[:, None] * tan
    return Knots(s[:, :3], tan, nrm / np.linalg.norm(nrm, axis=1, keepdims=True), rim.margin_mm)


def knots_from_cloud(points, n: int | None = 85, *, margin_mm: float = 0.0,
                     tolerance_mm: float | None = None, beta: float = 1.0,
                     settings: RimSettings | None = None, spacing: str = "arc") -> Knots:
    """Scanned cloud -> rim -> glue path (``margin_mm`` inside) -> knots.

    Args:
        points: (N, 3) cloud in mm, z up, belt points included or not.
        n: number of knots (see :func:`resample_knots`).
        margin_mm: glue path distance inside the rim along the top surface, 0..20 mm.
        tolerance_mm: fewest knots within this tolerance instead of ``n``.
        beta: knot-time exponent the planner will use (for ``tolerance_mm``).
        settings: rim extraction settings.
        spacing: one of :data:`KNOT_SPACINGS` (``scan-lines`` and ``subsample`` need a
            belt-frame cloud).

    Raises:
        InputError: bad points or counts (also: fewer points in the cloud than knots asked for).
        ScanError: empty cloud, no sole, two soles, a sole cut off at the cloud's edge.
        RimError: the rim cannot be closed (``gap_at`` locates the gap).

    Warns:
        CellWarning: the rim's footprint is not a sole's (:mod:`cell.plausible`).
    """
    import warnings

    from .errors import CellWarning
    from .plausible import check_whole_sole, footprint_problem

    pts = check_cloud(points)
    if tolerance_mm is None and len(pts) < check_int(n, "the number of knots", low=4):
        raise InputError(f"the cloud has {len(pts)} points, fewer than the {n} knots asked for")
    rim = extract_rim(pts, settings)
    check_whole_sole(rim.points, pts, rim.belt_plane is not None)
    problem = footprint_problem(rim.points, "the scanned rim")
    if problem:
        warnings.warn(problem, CellWarning, stacklevel=2)
    loop = inset_rim(rim, pts, margin_mm, settings)
    raw = scan_rim_points(rim, pts, loop=loop) if spacing == "subsample" else None
    return resample_knots(loop, n, tolerance_mm=tolerance_mm, beta=beta, spacing=spacing,
                          raw_points=raw)


# -- planned paths -----------------------------------------------------------------------------
def planned_loop(positions: np.ndarray, *, beta: float = 1.0, closed: str = "periodic",
                 samples: int = 20000) -> np.ndarray:
    """The path :func:`cell.planner.plan` makes through closed-loop knots, densely sampled.

    Args:
        positions: (n, 3) knots in mm, loop not repeated.
        beta: knot-time exponent.
        closed: ``"periodic"`` (a C1 loop) or ``"paper"`` (the paper's way: the first knot
            repeated at the end, rest to rest, with the paper's uniform-scale timing).
        samples: points along the path.

    Returns:
        (samples, 3) points along the path in mm (its end = its start).
    """
    from .planner import plan

    check_choice(closed, "closed", ("periodic", "paper"))
    # geometry does not depend on the limits or (for a given beta) on the timing law:
    # constant speed samples the periodic loop evenly
    traj = plan(positions, beta=beta, v_max=100.0, a_max=1000.0,
                timing="constant-speed" if closed == "periodic" else "uniform-scale",
                closed=True if closed == "periodic" else "paper")
    return traj.sample(np.linspace(0.0, traj.duration, int(samples)))[0]


def fewest_knots(rim: Rim, tolerance_mm: float, *, beta: float = 1.0, closed: str = "periodic",
                 n_min: int = 4, n_max: int | None = None) -> int:
    """The fewest knots whose planned path stays within ``tolerance_mm`` of the loop.

    The deviation (largest distance either way between the planned path and the loop) falls
    with n, though not strictly: bisection finds the crossing, then the count is confirmed.

    Raises:
        InputError: tolerance not > 0, or not met even with ``n_max`` knots.
    """
    check_number(tolerance_mm, "tolerance_mm", positive=True)
    n_max = n_max or min(len(rim.points), 2000)

    def deviation(n: int) -> float:
        k = resample_loop(rim.points, n)
        return hausdorff(planned_loop(k, beta=beta, closed=closed, samples=max(4000, 20 * n)),
                         rim.points)

    if deviation(n_max) > tolerance_mm:
        raise InputError(f"even {n_max} knots leave the planned path more than {tolerance_mm:g} mm "
                         "off the rim; choose a larger tolerance")
    lo, hi = n_min - 1, n_max  # deviation(hi) <= tolerance; lo is assumed not to be
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if deviation(mid) <= tolerance_mm:
            hi = mid
        else:
            lo = mid
    logger.info("fewest knots within %.3g mm: %d", tolerance_mm, hi)
    return hi


# -- figure ----------------------------------------------------------------------------------------
def plot_knots(knots: Knots, path: str | os.PathLike, *, cloud: np.ndarray | None = None,
               truth: np.ndarray | None = None, force: bool = False) -> Path:
    """PNG: the cloud from above (coloured by height), the knots numbered, start and direction.

    Every knot is numbered up to 60 knots, every 5th beyond. ``truth`` (M, 3) draws a
    reference loop (e.g. the true glue path) too.
    """
    from .plots import figure, save_figure

    fig, ax = figure(figsize=(11, 5.5))
    lo = knots.positions[:, :2].min(axis=0) - 15
    hi = knots.positions[:, :2].max(axis=0) + 15
    if cloud is not None and len(cloud):
        c = np.asarray(cloud, dtype=float)
        c = c[((c[:, :2] > lo) & (c[:, :2] < hi)).all(axis=1)]
        # one point per 0.7 mm cell: an even, deterministic thinning for the scatter
        _, first = np.unique(np.floor(c[:, :2] / 0.7).astype(np.int64), axis=0, return_index=True)
        c = c[np.sort(first)]
        sc = ax.scatter(c[:, 0], c[:, 1], c=c[:, 2], s=0.4, cmap="viridis", linewidths=0)
        fig.colorbar(sc, ax=ax, label="z [mm]", shrink=0.8)
    if truth is not None:
        t = np.vstack([truth, truth[:1]])
        ax.plot(t[:, 0], t[:, 1], "k-", lw=0.8, label="reference")
    p = np.vstack([knots.positions, knots.positions[:1]])
    ax.plot(p[:, 0], p[:, 1], "r.-", lw=0.6, ms=5, label=f"{knots.n} knots")
    step = 1 if knots.n <= 60 else 5
    for i in range(0, knots.n, step):
        ax.annotate(str(i), knots.positions[i, :2], xytext=3 * knots.inward[i, :2],
                    textcoords="offset points", fontsize=6, color="darkred", ha="center",
                    va="center")
    ax.plot(*knots.positions[0, :2], "ko", ms=7, mfc="none", label="knot 0 (start)")
    ax.quiver(*knots.positions[0, :2], *knots.tangents[0, :2], color="k", scale=25,
              width=0.004)
    ax.set_aspect("equal")
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), xlabel="x [mm]", ylabel="y [mm]",
           title=f"{knots.n} knots, counter-clockwise from knot 0"
                 + ("" if step == 1 else f" (every {step}th numbered)"))
    ax.legend(loc="upper right", fontsize=8)
    return save_figure(fig, path, force=force)
