"""Glue bead quality along the true glue path: volume, width and centre-line offset per 1 mm.

The deposited droplets are projected onto the glue path (a closed polyline) and binned by arc
length. Per bin the bead's **volume** is the droplets' volume; its **width** follows from the
volume per mm through the cross-section model of :class:`BeadModel` (a circular segment meeting
the sole at the glue's contact angle) widened by the droplets' lateral scatter, so a slower TCP
(more glue per mm) gives a wider bead; its **offset** is the volume-weighted mean lateral distance
of the droplets from the path, positive towards the inside of the loop (the ``inward``
direction). All inputs are in one frame (e.g. the sole frame), in mm.

The **seam** -- where the cycle starts and ends, the nozzle at rest there in the paper's loop --
gets its own metrics, and the width statistics that rank a bead are taken away from it: a
rest-to-rest loop leaves a blob at its seam that says nothing about how even the bead is
elsewhere (issue 13: with the seam counted, beta = 1 ranked no better than beta = 0 though its
bead is several times more even away from it). Bins within ``BeadModel.seam_window_mm`` of the
seam (arc length, either way) are the seam's; the rest are "away". The seam's metrics: its
**extent** (the stretch around the seam whose width lies outside the away bead's 1st-99th
percentile band, gaps of up to 5 mm bridged: a blob and the thin stretch next to it are one
disturbance), its **excess volume** (the glue in that stretch beyond what the away bead's mean
volume per bin would put there; negative when the seam is starved) and its **largest width**
(within the window). The paper's "maximum 4 mm deviation ... in width" at beta = 0 (§4.3) is a
look at the bead: it compares with the width's **range** away from the seam (widest minus
narrowest section, ``width_mm.range``); ``max_deviation`` (the largest departure from the mean)
is at least half of it.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .checks import check_array, check_number, check_points
from .errors import InputError
from .geometry import arc_length, loop_box_filter, project_to_loop, segment_lengths, subdivide_loop
from .io import write_json
from .plots import figure, save_figure

if TYPE_CHECKING:
    from .world import World

__all__ = ["BeadModel", "BeadReport", "measure_bead", "measure_deposit", "plot_bead_profile",
           "render_bead_top_view"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class BeadModel:
    """How deposited droplets make a bead, and how it is measured.

    Cross-section: a circular segment of width ``w`` meeting the sole at the contact angle
    ``theta``, of area ``A = w**2 * (theta - sin(theta) cos(theta)) / (4 sin(theta)**2)``; the
    volume per mm of path is that area, which gives ``w_cs``. Lateral scatter: the droplets'
    volume-weighted lateral variance ``s2`` adds to the segment's own lateral variance
    ``c(theta) * w**2`` (``c`` = 1/16 at 90 deg, tending to 1/20 for a flat bead), and the bead is
    the segment with the summed variance: ``w = sqrt(w_cs**2 + s2 / c(theta))``.

    Attributes:
        contact_angle_deg: the glue's contact angle on the sole, in (0, 90] [deg].
        bin_mm: nominal bin length along the path in [mm]; the path is cut into
            ``round(length / bin_mm)`` equal bins.
        levelling_mm: glue levels out along the bead over about this length [mm]: the volume and
            lateral moments per bin are averaged over the bins holding glue in a centred window
            of this many bins (odd, circular) before the cross-section is applied; 0 for none.
            Coverage and gaps use the raw volume per bin.
        capture_mm: droplets farther than this from the path [mm] are not part of the bead (they
            count in ``off_path_fraction``).
        min_volume_mm3: a bin holds glue when its raw volume exceeds this [mm^3].
        seam_window_mm: bins within this arc length [mm] of the seam (either way) are the
            seam's; the width statistics "away from the seam" leave them out.
    """

    contact_angle_deg: float = 40.0
    bin_mm: float = 1.0
    levelling_mm: float = 3.0
    capture_mm: float = 10.0
    min_volume_mm3: float = 0.0
    seam_window_mm: float = 30.0

    def __post_init__(self):
        check_number(self.contact_angle_deg, "BeadModel.contact_angle_deg", low=0, high=90,
                     low_open=True)
        check_number(self.bin_mm, "BeadModel.bin_mm", positive=True)
        check_number(self.levelling_mm, "BeadModel.levelling_mm", low=0)
        check_number(self.capture_mm, "BeadModel.capture_mm", positive=True)
        check_number(self.min_volume_mm3, "BeadModel.min_volume_mm3", low=0)
        check_number(self.seam_window_mm, "BeadModel.seam_window_mm", low=0, high=1000)

    @property
    def area_factor(self) -> float:
        """``A / w**2`` of the cross-section (pi/8 for a half disc at 90 deg)."""
        th = math.radians(self.contact_angle_deg)
        return (th - math.sin(2.0 * th) / 2.0) / (4.0 * math.sin(th) ** 2)

    @property
    def variance_factor(self) -> float:
        """Lateral variance of the cross-section's area over ``w**2`` (1/16 at 90 deg)."""
        from scipy.integrate import quad

        th = math.radians(self.contact_angle_deg)
        s, c = math.sin(th), math.cos(th)

        def height(u):  # of the segment at x = u * w / 2, written without cancellation
            return (1.0 - u * u) / (math.sqrt(1.0 - u * u * s * s) + c)

        area = quad(height, -1.0, 1.0, epsabs=0.0, epsrel=1e-12)[0]
        moment = quad(lambda u: u * u * height(u), -1.0, 1.0, epsabs=0.0, epsrel=1e-12)[0]
        return moment / area / 4.0

    def width_mm(self, area_mm2, lateral_var_mm2=0.0) -> np.ndarray:
        """Bead width in [mm] from the cross-section area [mm^2] (= volume per mm of path) and
        the droplets' lateral variance [mm^2]; arrays broadcast."""
        a = np.asarray(area_mm2, dtype=float)
        s2 = np.asarray(lateral_var_mm2, dtype=float)
        return np.sqrt(a / self.area_factor + s2 / self.variance_factor)


@dataclass(frozen=True)
class BeadReport:
    """The bead measured along the glue path.

    Per-bin arrays have shape (B,), bin ``i`` covering arc length ``[i, i + 1) * bin_mm`` from
    the path's first point. Widths and offsets are 0 where a bin holds no glue (see ``covered``).
    Summary statistics are over the covered bins only.

    Attributes:
        s_mm: (B,) bin centres, arc length along the path in [mm].
        volume_mm3: (B,) glue volume per bin (raw, before levelling) in [mm^3].
        width_mm: (B,) bead width in [mm].
        offset_mm: (B,) centre-line offset in [mm], positive towards the inside of the loop.
        covered: (B,) bool, the bin holds glue.
        gaps_mm: (G, 2) each gap's start (arc length) and length, in [mm].
        path_length_mm: length of the closed glue path in [mm].
        bin_mm: actual bin length in [mm].
        coverage: share of the path length with glue, in [0, 1].
        width_stats: mean, std, min, max, max_deviation (max |w - mean|) of the width [mm].
        offset_stats: mean, std, min, max, max_abs of the offset [mm].
        glue_missed_fraction: share of the emitted glue that missed the sole, in [0, 1].
        off_path_fraction: share of the landed glue farther than ``capture_mm`` from the path.
        total_volume_mm3: glue volume on the path (captured) in [mm^3].
        model: the bead model used.
        away_stats: the width's statistics [mm] over the covered bins away from the seam: mean,
            std, min, max, p1, p99, max_deviation (max |w - mean|), range (max - min); without a
            seam, over every covered bin.
        seam: the seam's metrics, or None when no seam was given: ``s_mm`` (its arc length),
            ``window_mm``, ``excess_volume_mm3``, ``max_width_mm``, ``extent_mm`` and
            ``extent_start_mm`` (where the disturbed stretch begins, arc length).
        underdosed_length_mm: TCP path length [mm] over which the pump's cap held the flow back
            (:attr:`cell.dispenser.Deposit.underdosed_length_mm`).
        missing_volume_mm3: the glue the cap withheld [mm^3].
    """

    s_mm: np.ndarray
    volume_mm3: np.ndarray
    width_mm: np.ndarray
    offset_mm: np.ndarray
    covered: np.ndarray
    gaps_mm: np.ndarray
    path_length_mm: float
    bin_mm: float
    coverage: float
    width_stats: dict
    offset_stats: dict
    glue_missed_fraction: float
    off_path_fraction: float
    total_volume_mm3: float
    model: BeadModel
    away_stats: dict = field(default_factory=dict)
    seam: dict | None = None
    underdosed_length_mm: float = 0.0
    missing_volume_mm3: float = 0.0

    @property
    def gaps_count(self) -> int:
        """Number of stretches of path without glue."""
        return len(self.gaps_mm)

    @property
    def longest_gap_mm(self) -> float:
        """Length of the longest stretch without glue in [mm] (0 when there is none)."""
        return float(self.gaps_mm[:, 1].max()) if len(self.gaps_mm) else 0.0

    def to_dict(self) -> dict:
        """The summary as plain JSON-ready values (what ``bead.json`` holds): ``width_mm`` is
        the width away from the seam (the headline), ``width_all_bins_mm`` over every bin."""
        emitted = self.total_volume_mm3 + self.missing_volume_mm3
        return {
            "coverage": self.coverage,
            "gaps_count": self.gaps_count,
            "longest_gap_mm": self.longest_gap_mm,
            "gaps_mm": [{"start": float(a), "length": float(b)} for a, b in self.gaps_mm],
            "width_mm": dict(self.away_stats or self.width_stats),
            "width_all_bins_mm": dict(self.width_stats),
            "seam": None if self.seam is None else dict(self.seam),
            "pump_saturation": {
                "underdosed_length_mm": self.underdosed_length_mm,
                "missing_volume_mm3": self.missing_volume_mm3,
                "missing_fraction": self.missing_volume_mm3 / emitted if emitted > 0 else 0.0},
            "offset_mm": dict(self.offset_stats),
            "glue_missed_fraction": self.glue_missed_fraction,
            "off_path_fraction": self.off_path_fraction,
            "total_volume_mm3": self.total_volume_mm3,
            "path_length_mm": self.path_length_mm,
            "bin_mm": self.bin_mm,
            "bins": len(self.s_mm),
            "model": asdict(self.model),
        }

    def to_json(self, path: str | os.PathLike, *, force: bool = False) -> Path:
        """Write the summary as JSON (``bead.json``); never over a file unless ``force``."""
        return write_json(path, self.to_dict(), force=force)


def _unit_rows(name: str, a: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(a, axis=1)
    bad = np.flatnonzero(n < 1e-9)
    if bad.size:
        raise InputError(f"{name}[{bad[0]}] is zero or parallel to the path tangent")
    return a / n[:, None]


def _stats(x: np.ndarray, extra: str) -> dict:
    if x.size == 0:
        return {"mean": 0.0, "std": 0.0, "min": 0.0, "max": 0.0, extra: 0.0}
    mean = float(x.mean())
    last = float(np.abs(x - mean).max()) if extra == "max_deviation" else float(np.abs(x).max())
    return {"mean": mean, "std": float(x.std()), "min": float(x.min()), "max": float(x.max()),
            extra: last}


def measure_bead(points_mm, volumes_mm3, glue_path_mm, *, surface_normals=None, inward=None,
                 model: BeadModel = BeadModel(), missed_fraction: float = 0.0,
                 seam_point_mm=None) -> BeadReport:
    """Measure the glue bead along the true glue path, in 1 mm bins.

    Args:
        points_mm: (K, 3) where the droplets landed, mm (K may be 0: no glue).
        volumes_mm3: (K,) each droplet's volume in [mm^3], > 0.
        glue_path_mm: (M, 3) the closed glue path (first point not repeated), same frame, mm.
        surface_normals: (M, 3) the sole's surface normal at each path point; default +z.
        inward: (M, 3) the direction towards the inside of the loop at each path point (taken
            perpendicular to the path; when given, the normals are not used); default
            ``normal x tangent`` (the inside of a loop ordered counter-clockwise seen from the
            normals' side, as the project's loops are).
        model: the bead model.
        missed_fraction: share of the emitted glue that did not land on the sole (from
            :attr:`cell.dispenser.Deposit.missed_fraction`), reported as ``glue_missed_fraction``.
        seam_point_mm: (3,) where the cycle starts and ends (same frame): its foot on the path is
            the seam, which gets its own metrics (see the module's docstring); None for none.

    Returns:
        BeadReport.

    Raises:
        InputError: shapes, non-finite values, volumes <= 0, a path of fewer than 3 points or
            with a zero-length segment, or normals parallel to the path.
    """
    if not isinstance(model, BeadModel):
        raise InputError(f"model must be a BeadModel, got {type(model).__name__}")
    q = check_points(points_mm, "points_mm", min_rows=0)
    vol = check_array(volumes_mm3, "volumes_mm3", (len(q),))
    bad = np.flatnonzero(vol <= 0)
    if bad.size:
        raise InputError(f"volumes_mm3[{bad[0]}] = {vol[bad[0]]} is not > 0")
    path = check_points(glue_path_mm, "glue_path_mm", min_rows=3)
    m = len(path)
    check_number(missed_fraction, "missed_fraction", low=0, high=1)
    seg_len = segment_lengths(path)
    bad = np.flatnonzero(seg_len < 1e-9)
    if bad.size:
        raise InputError(f"glue_path_mm[{bad[0]}] and the next point coincide "
                         "(zero-length segment)")
    length = float(seg_len.sum())

    # subdivide the segments (the polyline is unchanged), the frames along: one frame per
    # sub-segment, the path's vertex frames interpolated at its middle
    given = ("inward", inward) if inward is not None else ("surface_normals", surface_normals)
    frames = None if given[1] is None else check_array(given[1], given[0], (m, 3))
    dense = subdivide_loop(path if frames is None else np.hstack([path, frames]),
                           min(0.25, model.bin_mm / 4))
    d_pts = dense[:, :3]
    d_seg = np.roll(d_pts, -1, axis=0) - d_pts
    d_len = segment_lengths(d_pts)
    d_s = arc_length(d_pts)[:-1]
    tangent = d_seg / d_len[:, None]
    mid = None if frames is None else 0.5 * (dense[:, 3:] + np.roll(dense[:, 3:], -1, axis=0))
    if inward is not None:
        assert mid is not None  # inward comes from the frames
        w = mid - np.einsum("ij,ij->i", mid, tangent)[:, None] * tangent
        w = _unit_rows("inward", w)
    else:
        n = np.broadcast_to([0.0, 0.0, 1.0], tangent.shape) if mid is None else mid
        w = _unit_rows("surface_normals", np.cross(n, tangent))

    # foot of each point on the path: distance, arc length, signed lateral offset
    off = np.zeros(len(q))
    s = np.zeros(len(q))
    dist = np.zeros(len(q))
    if len(q):
        dist, j, t = project_to_loop(q, d_pts)
        r = q - (d_pts[j] + t[:, None] * d_seg[j])
        s = (d_s[j] + t * d_len[j]) % length
        off = np.einsum("ij,ij->i", r, w[j])

    n_bins = max(1, round(length / model.bin_mm))
    bin_len = length / n_bins
    near = dist <= model.capture_mm
    idx = np.minimum((s[near] / bin_len).astype(int), n_bins - 1)
    v, o = vol[near], off[near]
    w0 = np.bincount(idx, v, n_bins)
    w1 = np.bincount(idx, v * o, n_bins)
    w2 = np.bincount(idx, v * o * o, n_bins)
    covered = w0 > model.min_volume_mm3

    k = max(round(model.levelling_mm / bin_len), 1)
    k += 1 - k % 2
    # level over the bins of the window that hold glue: a bead's end is not thinned by the gap
    # (the filter's running sum leaves ~1e-17 in empty windows: a share is a multiple of 1 / k)
    share = loop_box_filter(covered.astype(float), k)
    share = np.where(share > 0.5 / k, share, 1.0)
    l0, l1, l2 = (loop_box_filter(np.where(covered, x, 0.0), k)[covered] / share[covered]
                  for x in (w0, w1, w2))
    mean_off = l1 / l0  # a covered bin's window holds its own glue: l0 > 0
    width, offset = np.zeros(n_bins), np.zeros(n_bins)
    width[covered] = model.width_mm(l0 / bin_len, np.maximum(l2 / l0 - mean_off ** 2, 0.0))
    offset[covered] = mean_off

    gaps = _gaps(covered) * bin_len
    total = float(vol.sum())
    if not covered.any():
        logger.warning("no glue on the path: coverage 0 over %.1f mm", length)
    seam_s = None
    if seam_point_mm is not None:
        sp = check_array(seam_point_mm, "seam_point_mm", (3,))[None]
        _, js, ts = project_to_loop(sp, d_pts)
        seam_s = float((d_s[js[0]] + ts[0] * d_len[js[0]]) % length)
    away, seam = _seam_metrics(width, covered, w0, bin_len, length, seam_s, model,
                               max(k, round(5.0 / bin_len)))
    return BeadReport(
        s_mm=(np.arange(n_bins) + 0.5) * bin_len, volume_mm3=w0, width_mm=width,
        offset_mm=offset, covered=covered, gaps_mm=gaps, path_length_mm=length, bin_mm=bin_len,
        coverage=float(covered.mean()), width_stats=_stats(width[covered], "max_deviation"),
        offset_stats=_stats(offset[covered], "max_abs"),
        glue_missed_fraction=float(missed_fraction),
        off_path_fraction=float(vol[~near].sum() / total) if total > 0 else 0.0,
        total_volume_mm3=float(v.sum()), model=model, away_stats=away, seam=seam)


def _width_stats(w: np.ndarray) -> dict:
    """mean, std, min, max, p1, p99, max_deviation, range of widths [mm] (zeros for none)."""
    out = _stats(w, "max_deviation")
    p1, p99 = np.percentile(w, [1, 99]) if w.size else (0.0, 0.0)
    out.update(p1=float(p1), p99=float(p99), range=out["max"] - out["min"])
    return out


def _seam_metrics(width, covered, volume, bin_len: float, length: float, seam_s: float | None,
                  model: BeadModel, bridge: int) -> tuple[dict, dict | None]:
    """The width statistics away from the seam and the seam's own metrics (module docstring);
    ``bridge``: the longest run of undisturbed bins the seam's extent steps over (a levelling
    window, at least 5 mm: a blob and the thin stretch beside it are one disturbance)."""
    if seam_s is None:
        return _width_stats(width[covered]), None
    n = len(width)
    centres = (np.arange(n) + 0.5) * bin_len
    gap = np.abs(centres - seam_s)
    near = np.minimum(gap, length - gap) <= model.seam_window_mm
    away = covered & ~near
    if not away.any():  # the window takes the whole loop: nothing is away from the seam
        away = covered
    stats = _width_stats(width[away])
    per_bin = float(volume[away].mean()) if away.any() else 0.0
    win = near & covered
    disturbed = ~covered | (width < stats["p1"]) | (width > stats["p99"])
    i0 = min(int(seam_s / bin_len), n - 1)
    offsets = []  # the disturbed bins around the seam bin, walking out both ways over short gaps
    for step in (-1, 1):
        quiet = 0
        for j in range(n // 2):
            if disturbed[(i0 + step * j) % n]:
                offsets.append(step * j)
                quiet = 0
            elif (quiet := quiet + 1) > bridge:
                break
    extent, start, excess = 0.0, seam_s, 0.0
    if offsets:
        run = (i0 + np.arange(min(offsets), max(offsets) + 1)) % n
        extent, start = len(run) * bin_len, float(run[0]) * bin_len
        excess = float(volume[run].sum() - per_bin * len(run))
    seam = {"s_mm": seam_s, "window_mm": model.seam_window_mm, "excess_volume_mm3": excess,
            "max_width_mm": float(width[win].max()) if win.any() else 0.0,
            "extent_mm": float(extent), "extent_start_mm": float(start)}
    return stats, seam


def _gaps(covered: np.ndarray) -> np.ndarray:
    """(G, 2) start bin and length in bins of each circular run of uncovered bins."""
    n = len(covered)
    if covered.all():
        return np.zeros((0, 2))
    if not covered.any():
        return np.array([[0.0, float(n)]])
    first = int(np.argmax(covered))
    c = np.roll(covered, -first)  # starts with glue: no run wraps around the end
    edges = np.diff(np.concatenate([[1], c.astype(int), [1]]))
    starts, ends = np.flatnonzero(edges == -1), np.flatnonzero(edges == 1)
    return np.column_stack([(starts + first) % n, ends - starts]).astype(float)


def measure_deposit(deposit, glue_path_mm, **kwargs) -> BeadReport:
    """:func:`measure_bead` of a :class:`cell.dispenser.Deposit`, with the glue path given in the
    frame of the body the glue landed on (the sole frame); keyword arguments as measure_bead."""
    rep = measure_bead(deposit.points_body_mm, deposit.volumes_mm3, glue_path_mm,
                       missed_fraction=deposit.missed_fraction, **kwargs)
    from dataclasses import replace

    return replace(rep, underdosed_length_mm=float(getattr(deposit, "underdosed_length_mm", 0.0)),
                   missing_volume_mm3=float(getattr(deposit, "missing_volume_mm3", 0.0)))


def _wrapped_spans(start: float, length: float, total: float):
    """The one or two intervals of [0, total) a stretch of ``length`` from ``start`` covers."""
    start %= total
    return [(a, b) for a, b in ((start, min(start + length, total)),
                                (0.0, max(start + length - total, 0.0))) if b > a]


def plot_bead_profile(report: BeadReport, path: str | os.PathLike, *, force: bool = False) -> Path:
    """Plot the bead's width and centre-line offset along the path (PNG); gaps are shaded grey,
    the seam (where the cycle starts and ends) is marked with its window and its disturbed
    extent, and the mean and the 1-99 % band are those away from the seam."""
    fig, (ax_w, ax_o) = figure(2, 1, sharex=True, figsize=(10, 5.5))
    width = np.where(report.covered, report.width_mm, np.nan)
    offset = np.where(report.covered, report.offset_mm, np.nan)
    ax_w.plot(report.s_mm, width, lw=1, color="tab:blue")
    st = report.away_stats or report.width_stats
    where = " away from the seam" if report.seam else ""
    ax_w.axhline(st["mean"], color="k", lw=0.8, ls="--",
                 label=f"mean{where} {st['mean']:.2f} mm, std {st['std']:.2f} mm, "
                       f"range {st['max'] - st['min']:.2f} mm")
    if "p1" in st:
        ax_w.axhspan(st["p1"], st["p99"], color="tab:blue", alpha=0.08, lw=0,
                     label=f"1-99 %{where}: {st['p1']:.2f}-{st['p99']:.2f} mm")
    ax_o.plot(report.s_mm, offset, lw=1, color="tab:red")
    ax_o.axhline(0.0, color="k", lw=0.8)
    total = report.path_length_mm
    for ax in (ax_w, ax_o):
        for start, length in report.gaps_mm:
            for a, b in _wrapped_spans(start, length, total):
                ax.axvspan(a, b, color="0.85", lw=0)
        if report.seam:
            sm = report.seam
            ax.axvline(sm["s_mm"], color="tab:orange", lw=1.2,
                       label="seam (start and end)" if ax is ax_w else None)
            win = sm["window_mm"]
            for k, (a, b) in enumerate(_wrapped_spans(sm["s_mm"] - win, 2 * win, total)):
                ax.axvspan(a, b, color="tab:orange", alpha=0.08, lw=0,
                           label=f"seam window +-{win:g} mm" if ax is ax_w and not k else None)
            for k, (a, b) in enumerate(_wrapped_spans(sm["extent_start_mm"], sm["extent_mm"],
                                                      total)):
                ax.axvspan(a, b, color="tab:orange", alpha=0.25, lw=0,
                           label=(f"seam extent {sm['extent_mm']:.1f} mm, excess "
                                  f"{sm['excess_volume_mm3']:.1f} mm³")
                           if ax is ax_w and not k else None)
        ax.grid(alpha=0.3)
    ax_w.set_ylabel("bead width [mm]")
    ax_w.legend(loc="upper right", fontsize=8)
    ax_w.set_title(f"coverage {100 * report.coverage:.1f} %, {report.gaps_count} gap(s), "
                   f"longest {report.longest_gap_mm:.1f} mm, "
                   f"glue missed {100 * report.glue_missed_fraction:.2f} %")
    ax_o.set_ylabel("offset inward [mm]")
    ax_o.set_xlabel("arc length along the glue path [mm]")
    return save_figure(fig, path, force=force)


def render_bead_top_view(world: World, sole_body: int, points_mm, path: str | os.PathLike, *,
                         glue_path_mm=None, size_px: tuple[int, int] = (1000, 600),
                         margin_mm: float = 15.0, force: bool = False) -> Path:
    """A top view of the sole with the bead (PNG): the world rendered from above
    (:meth:`cell.world.World.render_top_view`), the glue points drawn over it at their pixels.

    Args:
        world: the world holding the sole.
        sole_body: the sole's body id; the view frames its bounding box.
        points_mm: (K, 3) glue points in mm, world frame (``Deposit.points_mm``).
        path: output PNG.
        glue_path_mm: optional (M, 3) glue path in mm, world frame, drawn as a thin line.
        size_px: image (width, height) in pixels.
        margin_mm: space around the sole's bounding box in [mm].
        force: overwrite an existing file.
    """
    pts = check_points(points_mm, "points_mm", min_rows=0)
    width, height = size_px
    view = world.render_top_view(sole_body, size_px, margin_mm=margin_mm)
    fig, ax = figure(figsize=(width / 100, height / 100))
    ax.imshow(view.rgb, interpolation="nearest")
    if glue_path_mm is not None:
        gp = view.pixels(check_points(glue_path_mm, "glue_path_mm"))
        gp = np.vstack([gp, gp[:1]])
        ax.plot(gp[:, 0], gp[:, 1], color="tab:red", lw=0.5, ls="--", label="glue path", zorder=2)
    if len(pts):
        px = view.pixels(pts)
        ax.scatter(px[:, 0], px[:, 1], s=1.0, color="tab:blue", alpha=0.7, lw=0, zorder=1,
                   label=f"glue ({len(pts)} droplets)")
        ax.legend(loc="upper right", fontsize=7, markerscale=8)
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)
    ax.set_axis_off()
    return save_figure(fig, path, force=force)
