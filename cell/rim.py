"""Point cloud -> the sole's rim: the closed top edge of its side wall, ordered and smoothed.

The method, stage by stage (:func:`extract_rim`):

1. *Belt*: a RANSAC plane (open3d ``segment_plane``) through a 20 k-point subsample; it is the
   belt only if it is horizontal and nothing lies below it. Points more than ``clearance_mm``
   above it are the sole.
2. *Clean*: 1.5 mm voxels, statistical outlier removal, normals (open3d); voxels whose normal
   is within ``top_angle_deg`` of +z are the top surface.
3. *Seed loop*: the top voxels on a top-view grid, closed morphologically (bridges dropouts and
   missing profile lines), holes filled, split into objects (exactly one sole is required) and
   contoured at the half level (contourpy): one ordered closed loop that follows concave
   stretches such as the medial arch, whatever the point density. Accurate to about a voxel.
4. *Edge*, at full resolution, twice (the second pass seeded by the first): every sole point
   near the seed goes to its nearest seed sample; per sample a cubic profile of the top surface
   across the edge is fitted just inside it, and the rim is at the outermost points that are
   not below that surface and have no point a millimetre above them nearby (the wall has: the
   edge above it) -- the second outermost, corrected for the point spacing, so a stray point
   does not move it. Its height: those outermost points carried to the edge along the profile.
5. *Gaps*: samples without such points, or off the median of their neighbours, are
   unmeasured; a run of them longer than ``max_gap_mm`` raises :class:`~cell.errors.RimError`
   naming where, shorter runs are interpolated along the loop. A hole wider than the closing
   bridges leaves a notch instead: an inward turn sharper than a sole's outline has (35 deg over
   10 mm) raises RimError there too.
6. *Smoothing* along the loop with the "twiced" Gaussian ``2 G - G * G``, flat to fourth order
   in frequency, so it removes noise without pulling the loop inward on curves (a plain
   Gaussian of sigma 2 mm shrinks a 25 mm radius by 0.08 mm).

Why this method -- measured with ``benchmarks/bench_knots.py`` (generated EU 42 sole, a 200 k-
point scan at 0.5 mm spacing, sigma 0.05 mm, one thread): open3d's own boundary detection
(``o3d.t.geometry.PointCloud.compute_boundary_points`` on the top-surface points, 0.5 mm voxels)
then nearest-neighbour ordering took 460 ms, and its 169 knots lay 0.29 mm (mean) / 0.78 mm (max)
off the true rim: voxel centroids sit inside the edge and the greedy order zig-zags. This method
took 117 ms, its knots 0.09 / 0.37 mm off; on the default scan (1.9 M points, 0.25 x 0.2 mm)
0.02 / 0.15 mm in 0.39 s. (Alpha shapes of the projected top points were not tried: like the
boundary points they run through the outermost points, not the edge.)

Frames: the output is in the input cloud's frame (sole or belt frame), z up. Loops are closed
without repeating their first point, counter-clockwise seen from +z, starting at their smallest
x (the heel in the sole frame).
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from .checks import check_array, check_cloud, check_number, check_points
from .errors import InputError, RimError, ScanError
from .geometry import bounds, loop_length, loop_tangents, resample_loop, signed_area

__all__ = ["RimSettings", "Rim", "extract_rim", "inset_rim", "remove_belt"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RimSettings:
    """Settings of :func:`extract_rim`; lengths in mm, angles in degrees.

    Attributes:
        belt_tol_mm: RANSAC inlier distance of the belt plane.
        clearance_mm: points at least this high above the belt belong to the sole.
        voxel_mm: voxel size for outlier removal, normals and the top-view grid.
        top_angle_deg: a surface tilted less than this from horizontal is top surface.
        close_mm: dropouts and missing profile lines up to twice this wide are bridged.
        max_gap_mm: the longest stretch of rim without scan points that is interpolated.
        smooth_mm: sigma of the smoothing along the rim, arc length (at least 3 point spacings).
        spacing_mm: spacing of the rim samples returned.
        min_area_mm2: smallest top-view area counted as a sole.
        noise_mm: range noise sigma of the scan, for telling top points from wall points.
        seed: seed of open3d's RANSAC, so that the result is deterministic.
    """

    belt_tol_mm: float = 0.5
    clearance_mm: float = 1.5
    voxel_mm: float = 1.5
    top_angle_deg: float = 45.0
    close_mm: float = 8.0
    max_gap_mm: float = 6.0
    smooth_mm: float = 2.0
    spacing_mm: float = 0.5
    min_area_mm2: float = 2000.0
    noise_mm: float = 0.05
    seed: int = 0

    def __post_init__(self):
        for name in ("belt_tol_mm", "clearance_mm", "voxel_mm", "close_mm", "max_gap_mm",
                     "smooth_mm", "spacing_mm", "min_area_mm2"):
            check_number(getattr(self, name), f"RimSettings.{name}", positive=True)
        check_number(self.top_angle_deg, "RimSettings.top_angle_deg", low=0, high=90,
                     low_open=True, high_open=True)
        check_number(self.noise_mm, "RimSettings.noise_mm", low=0, high=2)


@dataclass(frozen=True, eq=False)
class Rim:
    """A closed loop on a sole's top surface (its rim, or the rim moved inward by a margin).

    Attributes:
        points: (M, 3) samples in mm, the cloud's frame, about ``spacing_mm`` apart; closed loop
            not repeated, counter-clockwise seen from +z, starting at the smallest x.
        normals: (M, 3) unit normals of the top surface at the samples (z > 0).
        measured: (M,) bool, False where the loop was interpolated across a gap in the scan.
        belt_plane: (4,) the belt plane ``(a, b, c, d)``, ``a x + b y + c z + d = 0``, ``c > 0``,
            unit normal; None when the cloud holds no belt.
        margin_mm: how far the loop lies inward of the rim along the top surface (0: the rim).
        timings_s: wall time in [s] of each stage that made it, in order.
    """

    points: np.ndarray
    normals: np.ndarray
    measured: np.ndarray
    belt_plane: np.ndarray | None = None
    margin_mm: float = 0.0
    timings_s: dict = field(default_factory=dict)

    def __post_init__(self):
        pts = check_points(self.points, "Rim.points", min_rows=4).copy()
        nrm = check_array(self.normals, "Rim.normals", (len(pts), 3)).copy()
        meas = np.array(self.measured, dtype=bool)
        if meas.shape != (len(pts),):
            raise InputError(f"Expected Rim.measured of shape ({len(pts)},), got {meas.shape}")
        for name, a in (("points", pts), ("normals", nrm), ("measured", meas)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def length_mm(self) -> float:
        """Length of the closed loop in [mm]."""
        return loop_length(self.points)

    @property
    def tangents(self) -> np.ndarray:
        """(M, 3) unit tangents along the loop (central differences)."""
        return loop_tangents(self.points)


# -- along the loop ----------------------------------------------------------------------------
def _turns(xy: np.ndarray) -> np.ndarray:
    """(M,) signed turn in [rad] at each vertex of a closed polyline (+ counter-clockwise)."""
    e = np.roll(xy, -1, axis=0) - xy
    ang = np.arctan2(e[:, 1], e[:, 0])
    return (np.diff(ang, append=ang[:1]) + np.pi) % (2 * np.pi) - np.pi


def _turning(xy: np.ndarray) -> float:
    """Total signed turning of a closed polyline in turns (1 for a simple CCW loop)."""
    return float(np.sum(_turns(xy)) / (2 * np.pi))


def _notch(xy: np.ndarray, window: int) -> tuple[int, float]:
    """Sharpest inward (clockwise) turn of a CCW loop over ``window`` samples: (index, rad)."""
    dth = _turns(xy)
    turn = np.zeros_like(dth)  # turning over samples i .. i+window
    for k in range(window):
        turn = turn + np.roll(dth, -k)
    i = int(np.argmin(turn))
    return (i + window // 2) % len(xy), float(turn[i])


def _loop_median(values: np.ndarray, half: int) -> np.ndarray:
    """Median of each sample's +-``half`` neighbours on a loop, NaNs ignored (all NaN: NaN)."""
    padded = np.concatenate([values[-half:], values, values[:half]])
    window = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows
        return np.nanmedian(window, axis=1)


def _smooth_loop(values: np.ndarray, sigma: float, twice: bool = True) -> np.ndarray:
    """Gaussian smoothing along a periodic sequence; ``twice``: 2G - G*G (does not shrink)."""
    from scipy import ndimage

    g = ndimage.gaussian_filter1d(values, sigma, axis=0, mode="wrap")
    if not twice:
        return g
    return g + ndimage.gaussian_filter1d(values - g, sigma, axis=0, mode="wrap")


def _horizontal_frame(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents (M, 2) of a CCW closed loop and its outward normals (right of travel)."""
    tan = loop_tangents(xy)
    return tan, np.column_stack([tan[:, 1], -tan[:, 0]])


# -- stages -------------------------------------------------------------------------------------
def remove_belt(points: np.ndarray, s: RimSettings | None = None
                ) -> tuple[np.ndarray, np.ndarray | None]:
    """Split off the belt: ``(sole points (K, 3), belt plane (4,) or None)``.

    The largest plane (RANSAC) among the lowest points is the belt if it is within 10 deg of
    horizontal, holds 5 % of the points, has (almost) none below it and reaches along x (the
    belt's travel) as far as the points above it; otherwise the cloud is taken to hold no belt
    (e.g. a cloud already cropped to the sole): every point is returned.
    """
    import open3d as o3d

    s = s or RimSettings()
    # every k-th point: ~20 k points find the belt as well as 2 M do, 30x faster; and only the
    # lowest 30 % of them, where the belt is (soles' tops can hold more points than the belt)
    sub = points[:: max(1, len(points) // 20000)]
    low = np.ascontiguousarray(sub[sub[:, 2] <= np.quantile(sub[:, 2], 0.3)])
    plane = None
    if len(low) >= 3:
        o3d.utility.random.seed(s.seed)
        try:
            model, inliers = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(low)) \
                .segment_plane(s.belt_tol_mm, 3, 200)
        except RuntimeError as exc:  # open3d refuses degenerate clouds
            logger.debug("no plane found: %s", exc)
        else:
            model = np.asarray(model, dtype=float)
            model /= np.linalg.norm(model[:3]) * (1.0 if model[2] >= 0 else -1.0)
            below = np.mean(sub @ model[:3] + model[3] < -3 * s.belt_tol_mm)
            # the scan runs over belt before and after the sole: a plane whose points do not
            # reach as far along x as the points above it (a flat part of a sole's top, in a
            # cloud without a belt) is not the belt
            on, above = low[np.asarray(inliers)], sub[sub @ model[:3] + model[3] > s.clearance_mm]
            ends = len(above) == 0 or (on[:, 0].min() <= above[:, 0].min() + 1.0
                                       and on[:, 0].max() >= above[:, 0].max() - 1.0)
            if model[2] > np.cos(np.radians(10.0)) and below < 0.01 \
                    and len(inliers) >= 0.05 * len(sub) and ends:
                plane = model
    if plane is None:
        logger.info("no belt plane in the cloud; all %d points taken as the sole", len(points))
        return points, None
    sole = points[points @ plane[:3] + plane[3] > s.clearance_mm]
    logger.debug("belt plane %s; %d of %d points above it", np.round(plane, 4), len(sole),
                 len(points))
    return sole, plane


def _top_voxels(sole: np.ndarray, s: RimSettings) -> np.ndarray:
    """Voxel centres (K, 3) of the top surface: outliers removed, normal near +z."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sole)).voxel_down_sample(s.voxel_mm)
    pcd, _ = pcd.remove_statistical_outlier(nb_neighbors=16, std_ratio=2.0)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * s.voxel_mm, max_nn=16))
    up = np.abs(np.asarray(pcd.normals)[:, 2]) >= np.cos(np.radians(s.top_angle_deg))
    return np.asarray(pcd.points)[up]


def _seed_loop(top: np.ndarray, sole: np.ndarray, s: RimSettings,
               depth: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Closed CCW loop (M, 2) around the one sole's top-view footprint, from a contour.

    Also returns the sole points (K, 3) within about ``depth`` of the loop seen from above, and
    the scan's point spacing in mm (square root of the top area per point).

    Raises:
        ScanError: no object as large as a sole, or more than one.
    """
    import contourpy
    from scipy import ndimage

    h = s.voxel_mm
    pad = s.close_mm + 4 * h
    lo, hi = bounds(top[:, :2])
    lo = lo - pad
    shape = np.ceil((hi + pad - lo) / h).astype(int) + 1
    ij = np.floor((top[:, :2] - lo) / h).astype(int)
    mask = np.zeros(shape, bool)
    mask[ij[:, 0], ij[:, 1]] = True
    # closing with a disc of radius close_mm, by distance transforms (linear time at any radius)
    grown = ndimage.distance_transform_edt(~mask) <= s.close_mm / h
    mask = ndimage.binary_fill_holes(ndimage.distance_transform_edt(grown) > s.close_mm / h)
    labels, count = ndimage.label(mask, structure=np.ones((3, 3)))
    areas = ndimage.sum_labels(mask, labels, index=np.arange(1, count + 1)) * h * h
    big = np.flatnonzero(areas >= s.min_area_mm2)
    if len(big) == 0:
        raise ScanError(f"no sole on the belt: the largest object seen from above covers "
                        f"{areas.max(initial=0):.0f} mm^2, less than a sole's "
                        f"{s.min_area_mm2:.0f} mm^2 (min_area_mm2)")
    if len(big) > 1:
        centres = ndimage.center_of_mass(mask, labels, big + 1)
        where = "; ".join(f"{areas[k]:.0f} mm^2 at x={lo[0] + c[0] * h:.0f}, "
                          f"y={lo[1] + c[1] * h:.0f} mm" for k, c in zip(big, centres, strict=True))
        raise ScanError(f"{len(big)} soles in the cloud ({where}); scan one sole at a time")
    one = labels == big[0] + 1
    gen = contourpy.contour_generator(x=lo[0] + h * np.arange(shape[0]),
                                      y=lo[1] + h * np.arange(shape[1]),
                                      z=ndimage.gaussian_filter(one.astype(float), 1.0).T,
                                      line_type="Separate")
    lines: list[np.ndarray] = gen.lines(0.5)  # type: ignore[assignment]  # "Separate": arrays
    loop = max(lines, key=len)[:-1]  # closed lines repeat their first point
    # the sole points in cells within depth (+ a cell) of the footprint's boundary
    band = np.maximum(ndimage.distance_transform_edt(one), ndimage.distance_transform_edt(~one))
    band = band <= depth / h + 1.5
    ij = np.floor((sole[:, :2] - lo) / h).astype(int)
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < shape[1])
    near = np.zeros(len(sole), bool)
    near[inside] = band[ij[inside, 0], ij[inside, 1]]
    on_top = one[ij[inside, 0], ij[inside, 1]].sum()
    spacing = float(np.sqrt(one.sum() * h * h / max(on_top, 1)))
    return (loop if signed_area(loop) > 0 else loop[::-1]), sole[near], spacing


@dataclass(frozen=True)
class _Edge:
    points: np.ndarray  # (M, 3) edge points, one per seed sample
    normals: np.ndarray  # (M, 3)
    measured: np.ndarray  # (M,) bool


def _flat(points: np.ndarray, rise_mm: float, cell: float) -> np.ndarray:
    """(K,) bool: no point within about a cell (seen from above) is ``rise_mm`` higher.

    Wall points fail this (the top edge rises above them), top points pass it whatever the
    density: a top/wall split at full resolution without normals.
    """
    from scipy import ndimage

    ij = np.floor((points[:, :2] - bounds(points[:, :2])[0]) / cell).astype(int)
    zmax = np.full(bounds(ij)[1] + 1, -np.inf)
    np.maximum.at(zmax, (ij[:, 0], ij[:, 1]), points[:, 2])
    zmax = ndimage.maximum_filter(zmax, size=3, mode="constant", cval=-np.inf)
    return zmax[ij[:, 0], ij[:, 1]] - points[:, 2] < rise_mm


def _refine(seed: np.ndarray, pts: np.ndarray, flat: np.ndarray, s: RimSettings,
            depth: float, spacing: float, precise: bool) -> _Edge:
    """Find the edge of the top surface along the outward normal of each seed sample.

    Args:
        seed: (M, 2) CCW loop, samples about 1 mm apart.
        pts: (K, 3) sole points at full resolution near the seed.
        flat: (K,) bool, from :func:`_flat`.
        depth: search this far inside and outside the seed, mm.
        spacing: the scan's point spacing, mm.
        precise: top points must also not lie below the fitted surface (a sharper edge; needs
            a seed within a millimetre, as pass 1 gives). Edges more than 1.5 mm inside a
            precise seed count as not seen (the seed bridges a hole in the scan there).
    """
    from scipy import ndimage
    from scipy.spatial import cKDTree

    m = len(seed)
    tan, out = _horizontal_frame(seed)
    dist, sid = cKDTree(seed).query(pts[:, :2], distance_upper_bound=depth)
    near = np.isfinite(dist)
    p, sid, flat = pts[near], sid[near], flat[near]
    rel = p[:, :2] - seed[sid]
    d = np.einsum("ij,ij->i", rel, out[sid])
    t = np.einsum("ij,ij->i", rel, tan[sid])
    z = p[:, 2]

    # The top surface near the edge, z = cubic in d + linear in t (a cup edge curves it; a
    # quadratic leaves its slope at the edge 15 deg off), fitted per sample to flat points just
    # inside the seed, refitted without outliers (wall points just below the edge among them).
    # Each sample pools its four neighbours' points (a strip 5 mm wide); Legendre polynomials
    # of d scaled to the window keep it well conditioned, a tiny ridge keeps sparse scans
    # (1 mm lines: few rows in the window) solvable.
    delta = 4 * s.noise_mm + 0.05
    lo, hi = -max(3.0, 5 * spacing), -max(0.3, 0.5 * spacing)
    nb = 5

    def legendre(dd, tt):
        # the cubic term continues along its tangent from 0.6 mm beyond the window on (and
        # before it): the loosely fitted cubics of sparse scans do not run wild out there
        x = (2 * dd - lo - hi) / (hi - lo)
        c = np.clip(x, -1.0, 1.0 + 1.2 / (hi - lo))
        return np.column_stack([np.ones_like(x), x, tt, 1.5 * x * x - 0.5,
                                (2.5 * c * c - 1.5) * c + (7.5 * c * c - 1.5) * (x - c)])

    basis = legendre(d, t)
    window = flat & (d > lo) & (d < hi)
    use = window
    for cut in (0.6, 3 * delta, 3 * delta):
        w = use.astype(float)
        ata = np.zeros((m, nb, nb))
        atb = np.zeros((m, nb))
        for i in range(nb):
            atb[:, i] = np.bincount(sid, w * basis[:, i] * z, minlength=m)
            for j in range(i, nb):
                ata[:, i, j] = ata[:, j, i] = np.bincount(sid, w * basis[:, i] * basis[:, j],
                                                          minlength=m)
        ata, atb = (ndimage.convolve1d(a, np.ones(5), axis=0, mode="wrap") for a in (ata, atb))
        count = ata[:, 0, 0]
        ok = count >= 10
        ata[:, [1, 2, 3, 4], [1, 2, 3, 4]] += 1e-3 * count[:, None]
        # prior: the cubic's coefficient is ~0.1 mm or less (a cup edge's is 0.12), which
        # matters only where the points are few and noisy
        ata[:, 4, 4] += (s.noise_mm / 0.1) ** 2
        ata[~ok] = np.eye(nb)
        coef = np.linalg.solve(ata, atb[..., None])[..., 0]
        resid = z - np.einsum("ij,ij->i", basis, coef[sid])
        use = window & (np.abs(resid) < cut)
    top = flat
    if precise:
        # on the surface: not below it (a wall point 0.25 mm down is 0.03 mm out at 6 deg
        # draft), a little more allowed above it (top surface the fit misses), and not far
        # beyond the window
        top = flat & (resid > -delta) & (resid < 3 * delta) & (d < hi + 2.0)

    # outermost top points: the second largest d per sample (one stray point does not count)
    order = np.lexsort((-d, sid))
    order = order[top[order]]
    first = np.searchsorted(sid[order], np.arange(m))
    last = np.searchsorted(sid[order], np.arange(m), side="right")
    has = last > first
    d_raw = np.full(m, -np.inf)
    if len(order):
        d_raw[has] = d[order[np.minimum(first + 1, last - 1)[has]]]
    # The second outermost of points spread along d at a linear density lam sits on average
    # 1.5 / lam inside the true edge (scanner points form a lattice, not a Poisson process).
    # Pass 1 leaves it there: a seed inside the edge keeps the wall out of pass 2's window.
    lam = count / 5 / (hi - lo)
    d_edge = d_raw + (1.5 / np.maximum(lam, 1e-9) if precise else 0.0)
    # (pass 1: the grid contour is within 2.5 mm of the edge; deeper "edges" are points of a
    # scan hole's far side that fell to this sample)
    measured = ok & has & (d_edge > (-1.5 if precise else -3.5))
    # the edge moves smoothly along the loop: a sample off the median of its +-5 neighbours
    # saw something else (e.g. points from a scan hole's far corner)
    med = _loop_median(np.where(measured, d_edge, np.nan), 5)
    measured &= ~(np.abs(d_edge - med) > max(0.4 if precise else 0.75, 1.5 * spacing))
    d_edge = np.where(measured, d_edge, 0.0)

    def profile(c, dd):  # the fitted surface across the edge (t = 0) and its slope along d
        e = 1e-3
        zs = [np.einsum("ij,ij->i", legendre(dd + k * e, np.zeros_like(dd)), c) for k in (0, -1, 1)]
        return zs[0], (zs[2] - zs[1]) / (2 * e)

    z_fit, slope = profile(coef, d_edge)
    # the edge's height: the outermost 0.3 mm of top points, each carried to the edge along the
    # fitted profile (a shorter extrapolation than the fit's own, so less model error)
    band = top & (d > d_raw[sid] - 0.3)
    carried = z[band] + z_fit[sid[band]] - profile(coef[sid[band]], d[band])[0]
    n_band = np.bincount(sid[band], minlength=m)
    zz = np.where(n_band > 0, np.bincount(sid[band], carried, minlength=m)
                  / np.maximum(n_band, 1), z_fit)
    normals = np.column_stack([-slope[:, None] * out - coef[:, 2:3] * tan, np.ones(m)])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return _Edge(np.column_stack([seed + d_edge[:, None] * out, zz]), normals, measured)


def _fill_gaps(edge: _Edge, spacing: float, max_gap: float) -> _Edge:
    """Interpolate unmeasured runs along the loop; RimError for a run longer than ``max_gap``."""
    meas = edge.measured
    m = len(meas)
    if not meas.any():
        raise RimError("no rim found: no top-surface points along the sole's outline")
    if meas.all():
        return edge
    # runs of unmeasured samples, on the loop (rolled so that index 0 is measured)
    shift = int(np.argmax(meas))
    flips = np.flatnonzero(np.diff(np.r_[0, np.roll(~meas, -shift).astype(int), 0]))
    runs = sorted(zip(flips[::2], flips[1::2], strict=True), key=lambda r: r[0] - r[1])
    a, b = runs[0]  # the longest
    if (b - a) * spacing > max_gap:
        mid = edge.points[(shift + (a + b) // 2) % m]
        raise RimError(
            f"the rim cannot be closed: {(b - a) * spacing:.0f} mm of it have no scan points, "
            f"the gap centred at x={mid[0]:.1f}, y={mid[1]:.1f} mm (at most max_gap_mm="
            f"{max_gap:g} mm is bridged); rescan the sole or clear what hides it", gap_at=mid)
    idx, good = np.arange(m), np.flatnonzero(meas)
    pts = np.column_stack([np.interp(idx, good, edge.points[good, k], period=m) for k in range(3)])
    nrm = np.column_stack([np.interp(idx, good, edge.normals[good, k], period=m)
                           for k in range(3)])
    return _Edge(pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True), meas)


def _finish(points, normals, measured, spacing_mm) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resample a loop to ``spacing_mm`` and start it at its smallest x."""
    n = max(int(round(loop_length(points) / spacing_mm)), 16)
    out = resample_loop(np.column_stack([points, normals, measured]), n)
    start = int(np.argmin(out[:, 0]))
    out = np.roll(out, -start, axis=0)
    nrm = out[:, 3:6] / np.linalg.norm(out[:, 3:6], axis=1, keepdims=True)
    return out[:, :3], nrm, out[:, 6] > 0.5


def extract_rim(points, settings: RimSettings | None = None) -> Rim:
    """Find the rim of the one sole in a scanned point cloud.

    Args:
        points: (N, 3) cloud in mm, z up (sole or belt frame), belt points included or not.
        settings: see :class:`RimSettings`.

    Returns:
        The rim, in the cloud's frame, with ``timings_s`` of its stages.

    Raises:
        InputError: wrong shape or non-finite points.
        ScanError: empty cloud, no sole on the belt, more than one sole.
        RimError: the rim cannot be closed (a gap longer than ``max_gap_mm``; ``gap_at`` holds
            its centre) or is not one simple loop.
    """
    s = settings or RimSettings()
    clock = [time.perf_counter()]
    timings = {}

    def lap(stage: str):
        clock.append(time.perf_counter())
        timings[stage] = clock[-1] - clock[-2]

    pts = check_cloud(points)
    sole, plane = remove_belt(pts, s)
    lap("belt")
    if len(sole) < 100:
        raise ScanError(f"no sole on the belt: only {len(sole)} of {len(pts)} points lie more than "
                        f"{s.clearance_mm:g} mm above the belt plane")
    top = _top_voxels(sole, s)
    if len(top) < 10:
        raise ScanError(f"no sole on the belt: only {len(top)} top-surface voxels found")
    lap("clean + normals")
    ds, depth = 1.0, 7.0
    seed, near, spacing = _seed_loop(top, sole, s, depth)
    seed = resample_loop(seed, max(int(round(loop_length(seed) / ds)), 16))
    cell = max(0.5, 1.2 * spacing)
    flat = _flat(near, rise_mm=0.6 + 5 * s.noise_mm + 0.3 * cell, cell=cell)
    lap("seed loop")
    sigma = max(s.smooth_mm, 3 * spacing) / ds
    # pass 1 starts from the grid contour, which may bulge where the closing bridged a stray
    # voxel or a hole: it only seeds pass 2, which alone judges gaps
    edge = _refine(seed, near, flat, s, depth, spacing, precise=False)
    if edge.measured.any():
        edge = _fill_gaps(edge, ds, np.inf)
    lap("edge pass 1")
    seed = _smooth_loop(edge.points, sigma)[:, :2]
    edge = _fill_gaps(_refine(seed, near, flat, s, depth, spacing, precise=True), ds,
                      s.max_gap_mm)
    lap("edge pass 2")
    smooth = _smooth_loop(edge.points, sigma)
    turns = _turning(smooth[:, :2])
    if abs(turns - 1) > 0.05:
        raise RimError(f"the rim found is not one simple loop (it turns {turns:.2f} times); "
                       "is more than one object touching the sole?")
    # A lost stretch of rim together with the top surface behind it (an occlusion wider than
    # the closing bridges) leaves a notch: a sole's outline never turns inward by more than
    # ~15 deg over 10 mm (its medial arch: concave radius >= 38 mm), a notch does.
    i, turn = _notch(smooth[:, :2], int(round(10.0 / ds)))
    if turn < -np.radians(35.0):
        p = smooth[i]
        raise RimError(f"the rim cannot be closed: it has a notch at x={p[0]:.1f}, y={p[1]:.1f} "
                       f"mm, turning {np.degrees(-turn):.0f} deg inward over 10 mm (a sole's "
                       "outline does not): part of the rim is missing from the scan there",
                       gap_at=p)
    # normals vary slowly along the rim but each sample's is noisy (a cubic's slope at its
    # end): smoothed three times wider than the points
    rim = _finish(smooth, _smooth_loop(edge.normals, 3 * sigma, twice=False), edge.measured,
                  s.spacing_mm)
    lap("smooth + resample")
    logger.info("rim: %d samples, %.1f mm long, %.0f%% measured, point spacing %.2f mm",
                len(rim[0]), loop_length(rim[0]), 100 * rim[2].mean(), spacing)
    return Rim(*rim, belt_plane=plane, timings_s=timings)


def _inside(xy: np.ndarray, shape) -> np.ndarray:
    """(shape) bool: the cells of a grid of unit cells (centres at k + 0.5) inside the closed
    polygon ``xy`` (M, 2), by the even-odd rule along each column of centres.

    Replaces matplotlib's ``Path.contains_points`` (0.13 s for the glue path's 33 k cells
    against 3 ms): each edge toggles the cells above where it crosses a column's centre line.
    """
    a, b = xy, np.roll(xy, -1, axis=0)
    lo, hi = np.minimum(a[:, 0], b[:, 0]), np.maximum(a[:, 0], b[:, 0])
    k0, k1 = np.ceil(lo - 0.5).astype(int), np.ceil(hi - 0.5).astype(int)  # centres in [lo, hi)
    edge = np.repeat(np.arange(len(xy)), k1 - k0)
    col = np.arange(len(edge)) - np.repeat(np.cumsum(k1 - k0) - (k1 - k0), k1 - k0) + k0[edge]
    ax, ay, bx, by = a[edge, 0], a[edge, 1], b[edge, 0], b[edge, 1]
    y = ay + (col + 0.5 - ax) * (by - ay) / (bx - ax)
    first = np.clip(np.floor(y - 0.5).astype(int) + 1, 0, shape[1])  # cells with centre above y
    flips = np.zeros((shape[0], shape[1] + 1), np.int32)
    ok = (col >= 0) & (col < shape[0])
    np.add.at(flips, (col[ok], first[ok]), 1)
    return (np.cumsum(flips[:, :-1], axis=1) & 1).astype(bool)


def _lerp(x, x0, x1, f0, f1):
    """np.interp's formula between (x0, f0) and (x1, f1), to the last bit (f0 where x0 == x1)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (f1 - f0) / (x1 - x0) * (x - x0) + f0
    return np.where(x1 == x0, f0, out)


def _interp_rows(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """(n,) ``np.interp(x[i], xp[i], fp[i])`` for every row i of (n, m) increasing ``xp``."""
    m, rows = xp.shape[1], np.arange(len(x))
    j = (xp <= x[:, None]).sum(axis=1) - 1
    j0 = np.clip(j, 0, m - 2)
    out = _lerp(x, xp[rows, j0], xp[rows, j0 + 1], fp[rows, j0], fp[rows, j0 + 1])
    return np.where(j < 0, fp[:, 0], np.where(j >= m - 1, fp[:, -1], out))


def inset_rim(rim: Rim, points, margin_mm: float, settings: RimSettings | None = None) -> Rim:
    """The rim moved inward by ``margin_mm`` along the top surface: the glue path.

    Each rim sample moves along the horizontal inward normal until the path length along the
    scanned top surface (a height profile binned from the cloud) equals the margin; its height
    is the profile's there.

    Args:
        rim: from :func:`extract_rim` on the same cloud.
        points: (N, 3) the cloud the rim came from, mm.
        margin_mm: distance along the top surface in [mm], 0..20 (0 returns ``rim``).
        settings: see :class:`RimSettings` (clearance, smoothing, spacing).

    Raises:
        InputError: margin out of range, or the moved loop is no longer simple (margin larger
            than the sole's curves allow).
        RimError: the top surface is not scanned that far inside the rim somewhere.
    """
    from scipy import ndimage
    from scipy.spatial import cKDTree

    s = settings or RimSettings()
    check_number(margin_mm, "margin_mm", low=0, high=20)
    if margin_mm == 0:
        return rim
    t0 = time.perf_counter()
    pts = check_cloud(points)
    if rim.belt_plane is not None:
        pl = rim.belt_plane
        pts = pts[pts @ pl[:3] + pl[3] > s.clearance_mm]
    n = max(int(round(rim.length_mm)), 16)  # 1 mm samples
    loop = resample_loop(np.column_stack([rim.points, rim.measured]), n)
    tan, out = _horizontal_frame(loop[:, :2])
    inward = -out
    reach, step = 2 * margin_mm + 2.0, 0.25
    # points inside the rim within reach of it (a 1 mm top-view grid), then each to its nearest
    # rim sample, at a distance d along that sample's inward normal
    lo = loop[:, :2].min(axis=0) - 2
    shape = np.ceil(loop[:, :2].max(axis=0) + 2 - lo).astype(int) + 1
    inside = _inside(loop[:, :2] - lo, shape)
    band = np.where(inside, ndimage.distance_transform_edt(inside) <= reach + 1.5,
                    ndimage.distance_transform_edt(~inside) <= 1.5)
    ij = np.floor(pts[:, :2] - lo).astype(int)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < shape[1])
    ok[ok] = band[ij[ok, 0], ij[ok, 1]]
    pts = pts[ok]
    dist, sid = cKDTree(loop[:, :2]).query(pts[:, :2], distance_upper_bound=reach)
    keep = np.isfinite(dist)
    pts, sid = pts[keep], sid[keep]
    d = np.einsum("ij,ij->i", pts[:, :2] - loop[sid, :2], inward[sid])
    ok = (d >= 0) & (d < reach)
    nbin = int(np.ceil(reach / step))
    flat_idx = sid[ok] * nbin + (d[ok] / step).astype(int)
    count = np.bincount(flat_idx, minlength=n * nbin).reshape(n, nbin)
    zsum = np.bincount(flat_idx, pts[ok, 2], minlength=n * nbin).reshape(n, nbin)
    # pool two neighbours either side (a strip 5 mm wide), as for the rim itself
    count, zsum = (ndimage.convolve1d(a, np.ones(5), axis=0, mode="wrap") for a in (count, zsum))
    good = count > 0
    short = good.sum(axis=1) < 0.5 * nbin
    if short.any():
        i = int(np.argmax(short))
        raise RimError(f"the top surface is not scanned {margin_mm:g} mm inside the rim near "
                       f"x={loop[i, 0]:.1f}, y={loop[i, 1]:.1f} mm", gap_at=loop[i, :3])
    # Each sample's height profile across the edge, in one pass over all samples (a loop of
    # np.interp and gaussian_filter1d per sample took 0.15 s of the cycle's 1.9 s; the same
    # operations row by row give the same numbers to the last bit, tests/test_rim.py checks).
    centres = (np.arange(nbin) + 0.5) * step
    cols = np.broadcast_to(np.arange(nbin), good.shape)
    prev = np.maximum.accumulate(np.where(good, cols, -1), axis=1)
    nxt = np.minimum.accumulate(np.where(good, cols, nbin)[:, ::-1], axis=1)[:, ::-1]
    mean = np.where(good, zsum / np.maximum(count, 1), 0.0)
    rows = np.arange(n)[:, None]
    p0, p1 = np.maximum(prev, 0), np.minimum(nxt, nbin - 1)
    p0 = np.where(prev < 0, p1, p0)
    p1 = np.where(nxt >= nbin, p0, p1)
    zp = _lerp(centres[None, :], centres[p0], centres[p1], mean[rows, p0], mean[rows, p1])
    zp = np.where(good, mean, zp)
    zp = ndimage.gaussian_filter1d(zp, 1.0, axis=1, mode="nearest")
    # the profile starts at the rim itself
    dd = np.r_[0.0, centres]
    zp = np.column_stack([loop[:, 2], zp])
    arc = np.column_stack([np.zeros(n), np.cumsum(np.hypot(np.diff(dd), np.diff(zp, axis=1)),
                                                  axis=1)])
    h = _interp_rows(np.full(n, float(margin_mm)), arc, np.broadcast_to(dd, arc.shape))
    zg = _interp_rows(h, np.broadcast_to(dd, zp.shape), zp)
    slope = _interp_rows(h, np.broadcast_to(centres[:-1] + step / 2, (n, nbin - 1)),
                         np.diff(zp[:, 1:], axis=1) / step)
    sigma = s.smooth_mm
    glue = _smooth_loop(np.column_stack([loop[:, :2] + h[:, None] * inward, zg]), sigma)
    if abs(_turning(glue[:, :2]) - 1) > 0.05:
        raise InputError(f"margin_mm={margin_mm:g} is too large for this sole: the glue path "
                         "moved that far inward crosses itself")
    gtan, _ = _horizontal_frame(glue[:, :2])
    seg = np.linalg.norm(np.roll(glue[:, :2], -1, axis=0) - np.roll(glue[:, :2], 1, axis=0),
                         axis=1)
    slope_t = (np.roll(glue[:, 2], -1) - np.roll(glue[:, 2], 1)) / seg
    slope = _smooth_loop(slope, sigma, twice=False)
    normals = np.column_stack([-slope[:, None] * inward - slope_t[:, None] * gtan, np.ones(n)])
    out_pts = _finish(glue, normals, loop[:, 3] > 0.5, s.spacing_mm)
    timings = {**rim.timings_s, "inset": time.perf_counter() - t0}
    return Rim(*out_pts, belt_plane=rim.belt_plane, margin_mm=float(margin_mm),
               timings_s=timings)
