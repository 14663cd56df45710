"""Shoe soles as watertight triangle meshes in the sole frame, with their ground truth.

A sole is either generated from a :class:`SoleSpec` (:func:`make_sole`) or read from a user's
mesh (:func:`load_sole`). Generated soles come with their ground truth: the **rim** (the top edge
of the side wall, where the upper is glued) and the **glue path** (the rim moved inward along the
top surface by a margin), both densely sampled closed loops in the sole frame: first point not
repeated, counter-clockwise seen from above, starting at the heel (smallest x). Each loop point
carries the top-surface normal and the inward unit direction along the top surface.

Sole frame (ARCHITECTURE.md): origin on the bottom plane z = 0 at the centre of the footprint's
bounding box, +x heel to toe, +y to the sole's left, +z up; millimetres.

How a sole is built: a shoe-last outline (a periodic spline through designer points, scaled by
the EU size) is split at heel and toe into two chains, resampled by arc length and paired into
straight columns; the top surface is a height field on that column grid (rows clustered at the
edges so a raised cup edge is resolved), the bottom follows the toe spring, and the side wall is
one band of quads between the footprint and the top outline, inset by the draft angle.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import math
import os
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .checks import check_choice, check_number, check_points
from .errors import CellWarning, InputError, MeshError
from .geometry import (
    arc_length,
    loop_length,
    loop_tangents,
    order_loop,
    resample_loop,
    segment_lengths,
    signed_area,
    subdivide_loop,
)

__all__ = ["SoleSpec", "Sole", "make_sole", "load_sole", "check_mesh_file", "mesh_extent_mm",
           "plot_sole", "sole_length_mm", "MESH_FORMATS"]

logger = logging.getLogger(__name__)

# Right-sole outline for length 1: (x from heel 0 to toe 1, y with +y medial), counter-clockwise
# from the heel along the lateral side. Proportions of a shoe last: heel ~0.24 wide, medial arch
# pulled in at the waist, ball 0.36 wide at ~0.72, toe tip on the medial side.
_OUTLINE = np.array([
    (0.000, 0.000), (0.020, -0.068), (0.080, -0.108), (0.180, -0.118), (0.300, -0.120),
    (0.420, -0.128), (0.550, -0.148), (0.680, -0.163), (0.800, -0.150), (0.900, -0.112),
    (0.960, -0.060), (0.992, 0.005), (0.998, 0.060), (0.978, 0.115), (0.935, 0.160),
    (0.860, 0.190), (0.740, 0.198), (0.620, 0.168), (0.500, 0.118), (0.400, 0.100),
    (0.300, 0.102), (0.180, 0.114), (0.080, 0.104), (0.020, 0.064),
])
SIDES = ("left", "right")
_N_COLUMNS = 600       # columns heel -> toe: outline vertices every ~0.5 mm
_N_ROWS = 48           # rows across the top, cosine-clustered at both edges
_LOOP_SPACING_MM = 0.5  # rim / glue path sampling
_WATERTIGHT: set[bytes] = set()  # sha256 of generated soles' faces found watertight
_SPEC_RANGES = {"size_eu": (35, 48), "width_scale": (0.7, 1.3), "arch_depth": (0, 2),
                "forefoot_mm": (3, 60), "heel_rise_mm": (0, 60), "toe_spring_mm": (0, 30),
                "draft_deg": (-20, 20), "cup_height_mm": (0, 20), "cup_width_mm": (1, 20)}


def sole_length_mm(size_eu: float) -> float:
    """Sole length in [mm] for an EU (Paris point) size: 2/3 cm per size plus 10 mm allowance."""
    return 20.0 / 3.0 * float(size_eu) + 10.0


@dataclass(frozen=True)
class SoleSpec:
    """Settings of a generated sole (a right sole, mirrored for ``side="left"``).

    Attributes:
        size_eu: EU size 35..48; length = 20/3 * size + 10 mm (42 -> 290 mm).
        side: ``"left"`` or ``"right"``.
        width_scale: width relative to the standard last (1 -> 105 mm at size 42).
        arch_depth: medial arch concavity, 0 (straight) .. 2 (deep); 1 standard.
        forefoot_mm: sole thickness under the ball and toe in [mm].
        heel_rise_mm: extra thickness at the heel in [mm] (heel height = forefoot + rise).
        toe_spring_mm: lift of the toe tip off the belt in [mm] (bottom and top rise together).
        draft_deg: side-wall draft: the top outline is inset by height * tan(draft); may be < 0.
        cup_height_mm: height of a raised cup edge (a lip along the rim) in [mm], 0 for none.
        cup_width_mm: width of that lip, measured inward from the rim, in [mm].
        bumps: small bumps on the top surface, each ``(x_frac, y_frac, height_mm, radius_mm)``:
            x_frac in [0, 1] heel to toe, y_frac in [-0.5, 0.5] of the width (+ medial),
            a Gaussian of that height and standard deviation ``radius_mm``.
    """

    size_eu: float = 42.0
    side: str = "right"
    width_scale: float = 1.0
    arch_depth: float = 1.0
    forefoot_mm: float = 10.0
    heel_rise_mm: float = 15.0
    toe_spring_mm: float = 8.0
    draft_deg: float = 3.0
    cup_height_mm: float = 0.0
    cup_width_mm: float = 6.0
    bumps: tuple[tuple[float, float, float, float], ...] = ()

    def __post_init__(self):
        check_choice(self.side, "SoleSpec.side", SIDES)
        for name, (low, high) in _SPEC_RANGES.items():
            check_number(getattr(self, name), f"SoleSpec.{name}", low=low, high=high)
        what = "(x_frac 0..1, y_frac -0.5..0.5, |height| <= 5 mm, radius 1..50 mm)"
        if not isinstance(self.bumps, (list, tuple)):
            raise InputError(f"SoleSpec.bumps must be a list of {what}, got {self.bumps!r}")
        for i, b in enumerate(self.bumps):
            if not isinstance(b, (list, tuple)) or len(b) != 4:
                raise InputError(f"SoleSpec.bumps[{i}] = {b!r} is not 4 numbers {what}")
            for c in b:
                check_number(c, f"SoleSpec.bumps[{i}]")
        bumps = tuple(tuple(float(c) for c in b) for b in self.bumps)
        for i, b in enumerate(bumps):
            if not (0 <= b[0] <= 1 and -0.5 <= b[1] <= 0.5 and abs(b[2]) <= 5 and 1 <= b[3] <= 50):
                raise InputError(f"SoleSpec.bumps[{i}] = {b} is not {what}")
        object.__setattr__(self, "bumps", bumps)

    @property
    def length_mm(self) -> float:
        """Sole length heel to toe in [mm]."""
        return sole_length_mm(self.size_eu)

    @classmethod
    def random(cls, rng: np.random.Generator, **fixed) -> SoleSpec:
        """A random plausible sole: size, side, shape, heights, draft, cup edge, bumps.

        Args:
            rng: the generator every draw comes from.
            **fixed: fields to keep instead of drawing (e.g. ``size_eu=42, side="left"``).
        """
        if not isinstance(rng, np.random.Generator):
            raise InputError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        unknown = set(fixed) - set(cls.__dataclass_fields__)
        if unknown:
            raise InputError(f"SoleSpec has no field(s) {', '.join(sorted(unknown))}")
        cup = rng.random() < 0.3
        n_bumps = int(rng.integers(0, 6))
        drawn: dict[str, Any] = dict(
            size_eu=float(rng.integers(36, 48)),
            side=str(rng.choice(SIDES)),
            width_scale=float(rng.uniform(0.93, 1.07)),
            arch_depth=float(rng.uniform(0.5, 1.5)),
            forefoot_mm=float(rng.uniform(8, 13)),
            heel_rise_mm=float(rng.uniform(8, 18)),
            toe_spring_mm=float(rng.uniform(4, 12)),
            draft_deg=float(rng.uniform(0, 6)),
            cup_height_mm=float(rng.uniform(1, 4)) if cup else 0.0,
            cup_width_mm=float(rng.uniform(4, 8)),
            bumps=tuple((float(rng.uniform(0.1, 0.9)), float(rng.uniform(-0.35, 0.35)),
                         float(rng.uniform(0.2, 0.8)), float(rng.uniform(8, 20)))
                        for _ in range(n_bumps)),
        )
        drawn.update(fixed)
        return cls(**drawn)


@dataclass(frozen=True, eq=False, repr=False)
class Sole:
    """A sole: its closed triangle mesh and (optionally) its ground truth, in the sole frame, mm.

    Attributes:
        vertices: (V, 3) float, mm, sole frame.
        faces: (F, 3) int, counter-clockwise seen from outside (outward normals).
        rim: (M, 3) top edge of the side wall, or None (a user mesh without ground truth).
            Closed loop (first point not repeated), counter-clockwise from above, starting at the
            heel (smallest x), spacing <= 1 mm.
        rim_inward: (M, 3) unit vectors, inward along the top surface at each rim point.
        rim_normal: (M, 3) unit top-surface normals (pointing up) at each rim point.
        glue_path: (M, 3) the rim moved inward by ``margin_mm`` along the top surface (point i is
            the offset of rim point i), or None.
        glue_inward, glue_normal: (M, 3) the same frames at the glue path points.
        margin_mm: the glue path's inward margin in [mm].
        spec: the SoleSpec it was generated from (None for a user mesh).
        origin_mm: (3,) the sole frame's origin in the source mesh's own coordinates
            (mesh coordinates = sole coordinates + origin_mm; zeros for generated soles).
        source: the file a user mesh was read from, else None.
        rim_source: where the rim comes from: ``"generated"`` (the parametric sole's own edge),
            ``"given"`` (the user's rim), ``"mesh"`` (a user mesh's top edge, found from its
            faces), or None (no rim).
    """

    vertices: np.ndarray
    faces: np.ndarray
    rim: np.ndarray | None = None
    rim_inward: np.ndarray | None = None
    rim_normal: np.ndarray | None = None
    glue_path: np.ndarray | None = None
    glue_inward: np.ndarray | None = None
    glue_normal: np.ndarray | None = None
    margin_mm: float = 0.0
    spec: SoleSpec | None = None
    origin_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    source: str | None = None
    rim_source: str | None = None

    def __repr__(self) -> str:
        e = self.extent_mm
        what = f"spec={self.spec}" if self.spec else f"source={self.source!r}"
        return (f"Sole({len(self.vertices)} vertices, {len(self.faces)} faces, "
                f"{e[0]:.1f} x {e[1]:.1f} x {e[2]:.1f} mm, rim "
                f"{'none' if self.rim is None else len(self.rim)}, {what})")

    @property
    def has_ground_truth(self) -> bool:
        """True when the rim and glue path are known."""
        return self.rim is not None

    @property
    def extent_mm(self) -> np.ndarray:
        """(3,) bounding-box size (length, width, height) in [mm]."""
        return np.ptp(self.vertices, axis=0)

    def save(self, out_dir: str | os.PathLike, *, force: bool = False, fmt: str = "stl") -> dict:
        """Write ``sole.stl`` (or ``.ply``), ``rim.csv``, ``glue_path.csv`` and ``sole.json``.

        CSV columns: ``x_mm,y_mm,z_mm`` then the frames ``nx,ny,nz`` (top-surface normal) and
        ``ix,iy,iz`` (inward direction). Nothing is written if any output exists and ``force`` is
        false; with ``force`` a mesh of the other format (``sole.ply`` beside a new
        ``sole.stl``) is removed, so the folder holds one sole. The rim files are skipped for a
        sole without a rim.

        Returns:
            ``{"mesh": path, "rim": path, "glue_path": path, "json": path}`` (present ones).
        """
        import trimesh

        from .io import atomic_path, check_writable, write_json, write_points_csv

        if fmt not in ("stl", "ply"):
            raise InputError(f"mesh format must be 'stl' or 'ply', got {fmt!r}")
        out = Path(out_dir)
        paths = {"mesh": out / f"sole.{fmt}", "json": out / "sole.json"}
        if self.has_ground_truth:
            paths.update(rim=out / "rim.csv", glue_path=out / "glue_path.csv")
        for p in paths.values():  # all or nothing
            check_writable(p, force)
        with atomic_path(paths["mesh"], force) as tmp:
            trimesh.Trimesh(self.vertices, self.faces, process=False).export(tmp, file_type=fmt)
        stale = out / f"sole.{'ply' if fmt == 'stl' else 'stl'}"  # the other format's old mesh
        if force and stale.is_file() and not stale.is_symlink():
            stale.unlink()
        if self.has_ground_truth:
            assert self.rim is not None and self.rim_normal is not None  # the ground truth
            assert self.rim_inward is not None
            assert self.glue_path is not None and self.glue_normal is not None
            assert self.glue_inward is not None
            for key, pts, nrm, inw in (("rim", self.rim, self.rim_normal, self.rim_inward),
                                       ("glue_path", self.glue_path, self.glue_normal,
                                        self.glue_inward)):
                if pts is None or nrm is None or inw is None:
                    raise InputError(f"the sole's {key} has no frames to write")
                extra = {c: v for c, v in zip(("nx", "ny", "nz", "ix", "iy", "iz"),
                                              np.hstack([nrm, inw]).T, strict=True)}
                write_points_csv(paths[key], pts, extra=extra, force=force)
        write_json(paths["json"], {
            "spec": asdict(self.spec) if self.spec else None, "source": self.source,
            "margin_mm": self.margin_mm, "origin_mm": self.origin_mm,
            "extent_mm": self.extent_mm, "vertices": len(self.vertices), "faces": len(self.faces),
            "rim_points": 0 if self.rim is None else len(self.rim),
            "rim_length_mm": 0.0 if self.rim is None else loop_length(self.rim),
        }, force=force)
        logger.info("sole written to %s", out)
        return paths


# -- loops ---------------------------------------------------------------------------------------
def _every(points: np.ndarray, spacing: float) -> np.ndarray:
    """The closed loop resampled from its first point at most ``spacing`` mm apart (>= 8)."""
    return resample_loop(points, max(8, math.ceil(loop_length(points) / spacing)))


def _inward_2d(loop: np.ndarray, window: int = 2) -> np.ndarray:
    """(M, 3) horizontal unit inward normals of a CCW closed loop (tangent over +-window)."""
    t = loop_tangents(loop[:, :2], window)
    return np.column_stack([-t[:, 1], t[:, 0], np.zeros(len(loop))])  # left of the tangent


def _tangent_frame(inward_h: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Inward directions along the surface: the horizontal inward normal in the tangent plane."""
    v = inward_h - np.sum(inward_h * normal, axis=1, keepdims=True) * normal
    return v / np.linalg.norm(v, axis=1, keepdims=True)


# -- generated soles ------------------------------------------------------------------------------
def _outline(spec: SoleSpec, n: int = 6000) -> np.ndarray:
    """(n, 2) dense right-sole outline in mm, CCW, starting at its heel tip (smallest x)."""
    from scipy.interpolate import splev, splprep

    pts = _OUTLINE.copy()
    x = pts[:, 0]
    medial = pts[:, 1] > 0
    # arch_depth 1 is the table; 0 fills the medial waist out by 3 % of the length, 2 cuts it in.
    pts[medial, 1] += (1.0 - spec.arch_depth) * 0.03 * np.exp(-(((x[medial] - 0.45) / 0.12) ** 2))
    length = spec.length_mm
    pts = pts * [length, length * spec.width_scale]
    closed = np.vstack([pts, pts[:1]])
    tck, _ = splprep(closed.T, s=0.0, per=True)
    xy = np.column_stack(splev(np.linspace(0.0, 1.0, n, endpoint=False), tck))
    xy[:, 0] *= length / np.ptp(xy[:, 0])  # the spline may under/overshoot the table's ends
    return order_loop(xy)


def _chain(xy: np.ndarray, n: int) -> np.ndarray:
    """Resample an open polyline to n points uniform in arc length."""
    s = arc_length(xy, closed=False)
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])])


class _Heights:
    """Bottom and top heights of a right sole as functions of position (mm, outline frame)."""

    def __init__(self, spec: SoleSpec, x_heel: float, width: float, rim_xy: np.ndarray):
        from scipy.spatial import cKDTree

        self.spec, self.x0, self.length, self.width = spec, x_heel, spec.length_mm, width
        self.rim_tree = cKDTree(_every(rim_xy, 0.1))

    def rim_distance(self, xy):
        """(N,) distance in the plane to the rim in [mm], inf beyond the cup's width (where the
        cup adds nothing): a bounded k-d tree search, 10-20x faster than the full one on the
        top grid, most of which lies far from the rim (61 of the sole's 120 ms)."""
        return self.rim_tree.query(xy, distance_upper_bound=self.spec.cup_width_mm)[0]

    def bottom(self, x):
        u = np.clip((np.asarray(x) - self.x0) / self.length, 0.0, 1.0)
        return self.spec.toe_spring_mm * np.clip((u - 0.7) / 0.3, 0.0, 1.0) ** 2

    def top(self, x, y, dist=None):
        """Top height; ``dist`` = distance to the rim in the plane (looked up when None)."""
        s = self.spec
        x, y = np.asarray(x, float), np.asarray(y, float)
        u = (x - self.x0) / self.length
        w = np.clip((u - 0.15) / 0.45, 0.0, 1.0)
        z = self.bottom(x) + s.forefoot_mm + s.heel_rise_mm * (1.0 - w * w * (3 - 2 * w))
        if s.cup_height_mm > 0:
            if dist is None:
                dist = self.rim_distance(np.column_stack([x.ravel(), y.ravel()])).reshape(x.shape)
            c = np.clip(1.0 - np.asarray(dist) / s.cup_width_mm, 0.0, 1.0)
            z = z + s.cup_height_mm * c * c * (3 - 2 * c)
        for bx, by, h, r in s.bumps:
            cx, cy = self.x0 + bx * self.length, by * self.width
            z = z + h * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * r * r))
        return z

    def normal(self, xy, h: float = 0.01):
        """(M, 3) unit upward top-surface normals (central differences of :meth:`top`)."""
        x, y = xy[:, 0], xy[:, 1]
        zx = (self.top(x + h, y) - self.top(x - h, y)) / (2 * h)
        zy = (self.top(x, y + h) - self.top(x, y - h)) / (2 * h)
        n = np.column_stack([-zx, -zy, np.ones_like(zx)])
        return n / np.linalg.norm(n, axis=1, keepdims=True)


def make_sole(spec: SoleSpec = SoleSpec(), *, margin_mm: float = 0.0) -> Sole:
    """Generate a watertight sole mesh and its ground-truth rim and glue path.

    Args:
        spec: shape settings; the default gives about 290 x 105 x 25 mm.
        margin_mm: glue path distance inward from the rim along the top surface, in [mm], 0..20.

    Returns:
        Sole in the sole frame (mm) with rim, glue path and their frames.

    Raises:
        InputError: bad spec or margin.
        MeshError: the spec gives a folded or non-watertight mesh.
    """
    if not isinstance(spec, SoleSpec):
        raise InputError(f"spec must be a SoleSpec, got {type(spec).__name__}")
    check_number(margin_mm, "margin_mm", low=0, high=20)
    n, r = _N_COLUMNS, _N_ROWS
    outline = _outline(spec)
    toe = int(np.argmax(outline[:, 0]))
    lateral = _chain(outline[: toe + 1], n + 1)                              # heel -> toe, -y
    medial = _chain(np.vstack([outline[toe:], outline[:1]])[::-1], n + 1)    # heel -> toe, +y
    bottom_ring = np.vstack([lateral, medial[-2:0:-1]])                      # (2n, 2), CCW
    width = float(np.ptp(outline[:, 1]))
    heights = _Heights(spec, float(outline[0, 0]), width, outline)

    # Top outline: the footprint inset by wall height * tan(draft) along the inward normal.
    zb = heights.bottom(bottom_ring[:, 0])
    zt = heights.top(bottom_ring[:, 0], bottom_ring[:, 1], dist=np.zeros(len(bottom_ring)))
    inset = (zt - zb) * math.tan(math.radians(spec.draft_deg))
    top_ring = bottom_ring + inset[:, None] * _inward_2d(bottom_ring, window=1)[:, :2]
    heights = _Heights(spec, float(outline[0, 0]), width, top_ring)

    # Top grid: tips 0 and n, columns 1..n-1 of r+1 rows from the lateral to the medial chain.
    lat_t, med_t = top_ring[: n + 1], np.vstack([top_ring[:1], top_ring[: n - 1 : -1]])
    v = 0.5 * (1.0 - np.cos(np.pi * np.arange(r + 1) / r))
    cols = lat_t[1:n, None, :] + v[None, :, None] * (med_t[1:n] - lat_t[1:n])[:, None, :]
    grid_xy = np.vstack([lat_t[:1], cols.reshape(-1, 2), lat_t[n:n + 1]])
    dist = np.zeros((n - 1, r + 1))
    if spec.cup_height_mm > 0:  # only the cup edge needs the distance to the rim
        dist[:, 1:r] = heights.rim_distance(cols[:, 1:r].reshape(-1, 2)).reshape(n - 1, r - 1)
    grid_z = heights.top(grid_xy[:, 0], grid_xy[:, 1],
                         dist=np.r_[0.0, dist.ravel(), 0.0])
    top_v = np.column_stack([grid_xy, grid_z])
    bot_v = np.column_stack([bottom_ring, zb])

    def g(j, k):  # top-grid vertex index of column j (0..n), row k
        return np.where(j == 0, 0, np.where(j == n, 1 + (n - 1) * (r + 1), 1 + (j - 1) * (r + 1) + k))

    ring_top = np.r_[g(np.arange(n + 1), 0), g(np.arange(n - 1, 0, -1), r)]  # top ring ids, CCW
    j, k = (x.ravel() for x in np.meshgrid(np.arange(1, n - 1), np.arange(r), indexing="ij"))
    a, b, c, d = g(j, k), g(j + 1, k), g(j + 1, k + 1), g(j, k + 1)
    kk = np.arange(r)
    top_f = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d]),
                       np.column_stack([np.zeros(r, int), g(1, kk), g(1, kk + 1)]),
                       np.column_stack([g(n - 1, kk), np.full(r, g(n, 0)), g(n - 1, kk + 1)])])
    nt, m = len(top_v), 2 * n
    i0, i1 = np.arange(m), (np.arange(m) + 1) % m
    wall_f = np.vstack([np.column_stack([nt + i0, nt + i1, ring_top[i1]]),
                        np.column_stack([nt + i0, ring_top[i1], ring_top[i0]])])
    # Bottom: one quad per column between the two chains (ids into the bottom ring).
    lat_b, med_b = np.arange(n + 1), np.r_[0, np.arange(m - 1, n, -1), n]
    jj = np.arange(n)
    bot_f = nt + np.vstack([np.column_stack([lat_b[jj], med_b[jj + 1], lat_b[jj + 1]]),
                            np.column_stack([lat_b[jj], med_b[jj], med_b[jj + 1]])])
    bot_f = bot_f[(bot_f[:, 0] != bot_f[:, 1]) & (bot_f[:, 1] != bot_f[:, 2])
                  & (bot_f[:, 0] != bot_f[:, 2])]
    vertices = np.vstack([top_v, bot_v])
    faces = np.vstack([top_f, wall_f, bot_f]).astype(np.int64)

    # A fold would make the top surface overlap itself: every top triangle must be CCW from above.
    e1 = vertices[top_f[:, 1], :2] - vertices[top_f[:, 0], :2]
    e2 = vertices[top_f[:, 2], :2] - vertices[top_f[:, 0], :2]
    if np.any(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] <= 0):
        raise MeshError(f"SoleSpec {spec} gives a folded top surface: the draft moves the top "
                        f"outline by up to {np.abs(inset).max():.1f} mm; reduce draft_deg or the "
                        "heights")

    # Ground truth on the mesh's own rim edges, then frames from the height function.
    rim = _every(vertices[ring_top], _LOOP_SPACING_MM)
    rim_normal = heights.normal(rim[:, :2])
    inward_h = _inward_2d(rim)
    rim_inward = _tangent_frame(inward_h, rim_normal)
    if margin_mm > 0:
        glue, _ = _offset_on_surface(rim, inward_h, margin_mm, heights.top, vertices, faces)
        glue_normal = heights.normal(glue[:, :2])
        glue_inward = _tangent_frame(inward_h, glue_normal)
    else:
        glue, glue_normal, glue_inward = rim.copy(), rim_normal.copy(), rim_inward.copy()

    # Sole frame: footprint bbox centre at the origin (the bottom is already at z >= 0, min 0).
    centre = np.r_[0.5 * (vertices[:, :2].min(0) + vertices[:, :2].max(0)), 0.0]
    vertices, rim, glue = vertices - centre, rim - centre, glue - centre
    if spec.side == "left":
        flip = np.array([1.0, -1.0, 1.0])
        vertices, faces = vertices * flip, faces[:, ::-1].copy()
        rim, rim_normal, rim_inward, glue, glue_normal, glue_inward = (
            np.roll(a[::-1] * flip, 1, axis=0)
            for a in (rim, rim_normal, rim_inward, glue, glue_normal, glue_inward))
    sole = Sole(vertices, faces, rim, rim_inward, rim_normal, glue, glue_inward, glue_normal,
                float(margin_mm), spec, rim_source="generated")
    # Watertightness depends on the faces alone (trimesh, process=False), and every generated
    # sole of one side has the same faces: check each topology once per process (20 ms a sole).
    key = hashlib.sha256(faces.tobytes()).digest()
    if key not in _WATERTIGHT:
        _check_watertight(vertices, faces, f"generated sole {spec}")
        _WATERTIGHT.add(key)
    logger.debug("made sole %s: %d vertices, %d faces, rim %.1f mm", spec, len(vertices),
                 len(faces), loop_length(rim))
    return sole


def _offset_on_surface(rim, inward_h, margin, top_z, vertices, faces, n_steps: int = 161):
    """Glue path: each rim point moved inward along the top surface by ``margin`` (arc length).

    The horizontal offset that gives that surface length comes from ``top_z(x, y)`` (the height
    function of a generated sole, or the mesh's own heights); the height of the moved point is
    read from the mesh itself (a vertical ray), so it lies on it. ``n_steps`` samples of height
    along each inward line. Returns ((M, 3) glue path, (M, 3) the mesh's face normals there).
    """
    steps = np.linspace(0.0, 2.0 * margin, n_steps)
    xy = rim[:, None, :2] + steps[None, :, None] * inward_h[:, None, :2]
    z = top_z(xy[..., 0], xy[..., 1])
    # a vertical ray right on the rim (an edge of the mesh) can miss it or pass down the wall:
    # the rim's own height at step 0, and the last height met where a ray missed
    z[:, 0] = rim[:, 2]
    if np.isnan(z).any():
        last = np.maximum.accumulate(np.where(np.isnan(z), 0, np.arange(z.shape[1])), axis=1)
        z = np.take_along_axis(z, last, axis=1)
    seg = np.sqrt(np.diff(steps)[None, :] ** 2 + np.diff(z, axis=1) ** 2)
    s = np.concatenate([np.zeros((len(rim), 1)), np.cumsum(seg, axis=1)], axis=1)
    h = np.array([np.interp(margin, si, steps) for si in s])
    gxy = rim[:, :2] + h[:, None] * inward_h[:, :2]
    gz, normal, ok = _drop_onto(vertices, faces, gxy)
    if not ok.all():
        raise MeshError(f"glue path point {int(np.flatnonzero(~ok)[0])} falls off the sole; "
                        f"margin {margin} mm is too large")
    return np.column_stack([gxy, gz]), normal


def _drop_onto(vertices, faces, xy):
    """First hit of vertical rays from above the mesh at ``xy``: (z, face normal, hit mask)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(faces, np.uint32)))
    z0 = float(vertices[:, 2].max()) + 10.0
    rays = np.column_stack([xy, np.full(len(xy), z0), np.zeros((len(xy), 2)), -np.ones(len(xy))])
    res = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
    t = res["t_hit"].numpy().astype(float)
    ok = np.isfinite(t)
    normal = res["primitive_normals"].numpy().astype(float)
    return np.where(ok, z0 - t, 0.0), normal, ok


def _check_watertight(vertices, faces, what, path=None):
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    if not mesh.is_watertight:
        raise MeshError(f"{what}: the mesh is not watertight (it has open edges or holes)", path)
    return mesh


# -- user meshes ---------------------------------------------------------------------------------
MESH_FORMATS = (".stl", ".obj", ".ply")
"""The mesh files :func:`load_sole` reads."""


def check_mesh_file(path: str | os.PathLike) -> Path:
    """Check, without reading the whole file, that ``path`` can be a mesh :func:`load_sole`
    reads: a readable regular file with a known suffix, not empty, and for a binary STL or PLY
    not shorter than its header says (so a cut-off file is called truncated, not empty). Light:
    no trimesh, a few hundred bytes read; a settings check uses it.

    Raises:
        MeshError: missing, a folder, unsupported format, empty, not that format, truncated.
    """
    from .io import check_readable

    try:
        path = check_readable(path, "mesh file")
    except InputError as exc:
        raise MeshError(str(exc), os.fspath(path)) from None
    where = str(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_FORMATS:
        raise MeshError(f"{path}: unsupported mesh format '{path.suffix}' (use STL, OBJ or PLY)",
                        where)
    size = path.stat().st_size
    if size == 0:
        raise MeshError(f"{path}: the file is empty (0 bytes)", where)
    with path.open("rb") as f:
        head = f.read(512)
    if suffix == ".stl" and not (head.lstrip().startswith(b"solid") and b"facet" in head):
        if size < 84:
            raise MeshError(f"{path}: truncated: {size} bytes, shorter than a binary STL's "
                            "84-byte header", where)
        n = int(np.frombuffer(head[80:84], "<u4")[0])
        if n == 0:
            raise MeshError(f"{path}: the STL holds no triangles", where)
        if size < 84 + 50 * n:
            raise MeshError(f"{path}: truncated: {size} of the {84 + 50 * n} bytes its header "
                            f"promises for {n} triangles", where)
    elif suffix == ".ply":
        if not head.startswith(b"ply"):
            raise MeshError(f"{path}: not a PLY file (it does not start with 'ply')", where)
        _check_ply_mesh_size(path, size)
    return path


def _check_ply_mesh_size(path: Path, size: int) -> None:
    """A binary PLY mesh is at least as long as its vertices and triangular faces need."""
    with path.open("rb") as f:
        head = f.read(65536)
    end = head.find(b"end_header")
    if end < 0:
        raise MeshError(f"{path}: truncated: no complete PLY header", str(path))
    lines = head[:end].decode("ascii", "replace").splitlines()
    if not any(line.startswith("format binary") for line in lines):
        return
    sizes = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2,
             "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4,
             "float32": 4, "double": 8, "float64": 8}
    need, count, element = end + len(b"end_header\n"), 0, ""
    for line in lines:
        words = line.split()
        if words[:1] == ["element"] and len(words) == 3:
            element, count = words[1], int(words[2])
        elif words[:1] == ["property"] and len(words) >= 3:
            if words[1] == "list" and len(words) >= 5:  # a triangle at least: count + 3 indices
                need += count * (sizes.get(words[2], 1) + 3 * sizes.get(words[3], 4))
            else:
                need += count * sizes.get(words[1], 0)
    if size < need:
        raise MeshError(f"{path}: truncated: {size} of the at least {need} bytes its header "
                        f"promises ({element or 'no'} elements)", str(path))


def mesh_extent_mm(path: str | os.PathLike) -> np.ndarray:
    """(3,) bounding-box size of a mesh file in its own units (mm for a sole), read by trimesh
    (once per file version: a run's checks ask for it more than once).

    Raises:
        MeshError: as :func:`check_mesh_file`, or trimesh cannot read it.
    """
    path = check_mesh_file(path)
    st = path.stat()
    return _extent(str(path.resolve()), st.st_mtime_ns, st.st_size).copy()


@functools.lru_cache(maxsize=8)
def _extent(path: str, mtime_ns: int, size: int) -> np.ndarray:
    import trimesh

    try:
        from .quiet import to_log

        with to_log(logger, logging.DEBUG):
            mesh = trimesh.load(path, force="mesh")
        bounds = np.asarray(mesh.bounds, dtype=float)
    except Exception as exc:  # trimesh raises many types for bad files
        raise MeshError(f"{path}: cannot read the mesh ({' '.join(str(exc).split())})",
                        str(path)) from None
    if bounds.shape != (2, 3) or not np.isfinite(bounds).all():
        raise MeshError(f"{path}: the mesh is empty (no triangles)", str(path))
    return bounds[1] - bounds[0]


def load_sole(path: str | os.PathLike, *, rim=None, margin_mm: float = 0.0) -> Sole:
    """Read a user's sole mesh (STL, OBJ or PLY, in mm) with its rim and glue path.

    The mesh is translated into the sole frame (footprint bbox centre at the origin, lowest point
    on z = 0); ``Sole.origin_mm`` keeps the translation. The mesh must lie bottom down with its
    length roughly along x; it is not rotated.

    The rim is the one given, else the mesh's own top rim: the outer edge of its upward-facing
    faces (normals within 60 deg of +z), where the top surface meets the side wall. Either way
    the glue path is the rim moved ``margin_mm`` inward along the top surface (heights read from
    the mesh), so a cycle's bead is judged against the part's geometry, not against the scan
    (``Sole.rim_source`` says which rim it is).

    Args:
        path: mesh file in millimetres.
        rim: optional rim in the mesh's own coordinates: an (M, 3) array or a CSV path with
            ``x_mm,y_mm,z_mm`` columns; it is ordered (counter-clockwise, from the heel) and
            densified to <= 1 mm.
        margin_mm: the glue path's distance inward from the rim along the top surface, 0..20 mm.

    Raises:
        MeshError: missing/unreadable/truncated file, empty, not watertight, wrong units
            (bounding box under 1 mm or over 2 m), not lying bottom down, more than one top rim
            or none, or a given rim off the mesh.

    Warns:
        CellWarning: the footprint is not a sole's (size, aspect, length along y).
    """
    import trimesh

    from .plausible import footprint_problem
    from .quiet import to_log

    margin_mm = check_number(margin_mm, "margin_mm", low=0, high=20)
    path = check_mesh_file(path)
    try:
        with to_log(logger, logging.DEBUG):
            mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types for bad files
        raise MeshError(f"{path}: cannot read the mesh ({' '.join(str(exc).split())})",
                        str(path)) from None
    v = np.asarray(getattr(mesh, "vertices", np.empty((0, 3))), dtype=float)
    f = np.asarray(getattr(mesh, "faces", np.empty((0, 3))), dtype=np.int64)
    if len(v) == 0 or len(f) == 0:
        raise MeshError(f"{path}: the mesh is empty (no triangles)", str(path))
    if not np.isfinite(v).all():
        raise MeshError(f"{path}: the mesh has non-finite vertex coordinates", str(path))
    ext = np.ptp(v, axis=0)
    if ext.max() < 1.0:
        raise MeshError(f"{path}: bounding box {ext.round(4).tolist()} is under 1 mm: the mesh "
                        "looks like it is in metres; SoleCell reads meshes in mm (scale by 1000)",
                        str(path))
    if ext.max() > 2000.0:
        raise MeshError(f"{path}: bounding box {ext.round(1).tolist()} is over 2 m: wrong units? "
                        "SoleCell reads meshes in mm", str(path))
    mesh = _check_watertight(v, f, str(path), str(path))
    if mesh.volume < 0:  # inside-out winding: flip so normals point outward
        f = f[:, ::-1].copy()
    origin = np.r_[0.5 * (v[:, :2].min(0) + v[:, :2].max(0)), v[:, 2].min()]
    v = v - origin
    top = _top_rim(v, f, path)
    problem = footprint_problem(top, str(path))
    if problem:
        warnings.warn(problem, CellWarning, stacklevel=2)
    if rim is None:
        source = "mesh"
        loop = order_loop(top)
    else:
        source = "given"
        if isinstance(rim, (str, os.PathLike)):
            from .io import read_points_csv

            rim = read_points_csv(rim)
        try:
            rim = check_points(rim, "rim", min_rows=8)
        except InputError as exc:
            raise MeshError(f"{path}: {exc}", str(path)) from None
        loop = order_loop(rim - origin)
    step = segment_lengths(loop)
    loop = subdivide_loop(loop, 1.0)  # keep the rim's points, spacing <= 1 mm
    inward_h = _inward_2d(loop, window=max(2, int(round(2.0 / np.median(step).clip(0.05)))))
    z, normal, ok = _drop_onto(v, f, loop[:, :2] + 0.3 * inward_h[:, :2])
    if rim is not None and (not ok.all() or np.abs(z - loop[:, 2]).max() > 2.0):
        bad = int(np.flatnonzero(~ok | (np.abs(z - loop[:, 2]) > 2.0))[0])
        raise MeshError(f"{path}: rim point {bad} at {loop[bad].round(2).tolist()} mm (sole frame) "
                        "is not on the mesh's top edge; give the rim in the mesh's coordinates",
                        str(path))
    normal = np.where(ok[:, None], normal * np.sign(normal[:, 2:3] + 1e-12), [0.0, 0.0, 1.0])
    inward = _tangent_frame(inward_h, normal)
    glue, glue_normal, glue_inward = loop.copy(), normal.copy(), inward.copy()
    if margin_mm > 0:
        def top_z(x, y):
            z, _, hit = _drop_onto(v, f, np.column_stack([x.ravel(), y.ravel()]))
            return np.where(hit, z, np.nan).reshape(x.shape)

        # 41 heights along 2 x margin: the same path within 0.01 mm as 161 (0.3 s less)
        glue, glue_normal = _offset_on_surface(loop, inward_h, margin_mm, top_z, v, f, n_steps=41)
        glue_normal *= np.sign(glue_normal[:, 2:3] + 1e-12)
        glue_inward = _tangent_frame(inward_h, glue_normal)
    return Sole(v, f, loop, inward, normal, glue, glue_inward, glue_normal, float(margin_mm), None,
                origin, str(path), source)


def _top_rim(v: np.ndarray, f: np.ndarray, path) -> np.ndarray:
    """The outer edge of a mesh's upward-facing faces (sole frame, mm, closed, not repeated),
    after checking that the mesh lies bottom down and has one top rim.

    Measured on the parametric soles: 83-89 % of the underside's area lies within 2 mm of the
    lowest point; upside down, 18-24 %; a sphere 8 %.

    Raises:
        MeshError: not bottom down, no upward-facing surface, or several separate top rims.
    """
    import trimesh

    mesh = trimesh.Trimesh(v, f, process=False)
    nz, area, centre_z = mesh.face_normals[:, 2], mesh.area_faces, mesh.triangles_center[:, 2]
    down = nz < -0.5
    flat = float(area[down & (centre_z < 2.0)].sum() / max(float(area[down].sum()), 1e-300))
    if flat < 0.5:
        raise MeshError(f"{path}: only {flat:.0%} of its underside lies within 2 mm of its lowest "
                        "point; a sole lies bottom down on the belt (upside down, or not a sole?)",
                        str(path))
    up = nz > 0.5
    loops = trimesh.Trimesh(v, f[up], process=False).outline().discrete if up.any() else []
    loops = [lp[:-1] if np.allclose(lp[0], lp[-1]) else lp for lp in loops]
    loops = [lp for lp in loops if len(lp) >= 3]
    if not loops:
        raise MeshError(f"{path}: no upward-facing top surface, so no rim to glue along",
                        str(path))
    areas = np.array([abs(signed_area(lp[:, :2])) for lp in loops])
    outer = loops[int(np.argmax(areas))]
    others = [i for i, lp in enumerate(loops) if areas[i] > 0.1 * areas.max()
              and not _inside(lp[:, :2].mean(axis=0), outer[:, :2])]
    if others:
        sizes = ", ".join(f"{a:.0f}" for a in sorted(areas[[int(np.argmax(areas)), *others]],
                                                    reverse=True))
        raise MeshError(f"{path}: {1 + len(others)} separate top surfaces ({sizes} mm^2 seen from "
                        "above): one sole per mesh", str(path))
    return outer


def _inside(point: np.ndarray, loop_xy: np.ndarray) -> bool:
    """Whether a 2-D point is inside a closed polygon (even-odd rule)."""
    x, y = point
    a, b = loop_xy, np.roll(loop_xy, -1, axis=0)
    crosses = (a[:, 1] > y) != (b[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return bool(np.count_nonzero(crosses & (xs > x)) % 2)


# -- figure --------------------------------------------------------------------------------------
def plot_sole(sole: Sole, path: str | os.PathLike, *, force: bool = False) -> Path:
    """PNG of the sole from above (coloured by height) with its rim and glue path, and a side view.

    Raises:
        OutputExistsError: ``path`` exists and ``force`` is false.
    """
    from .plots import figure, save_figure

    v, f = sole.vertices, sole.faces
    nz = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])[:, 2]
    top = f[nz > 0]
    fig, (ax, ax2) = figure(2, 1, figsize=(9, 6.5), gridspec_kw={"height_ratios": [3, 1]})
    tpc = ax.tripcolor(v[:, 0], v[:, 1], top, v[:, 2], shading="gouraud", cmap="viridis")
    fig.colorbar(tpc, ax=ax, label="z [mm]", shrink=0.8)
    rim, glue = sole.rim, sole.glue_path
    if rim is not None and glue is not None:
        for loop, style, label in ((rim, "r-", "rim"), (glue, "w--", "glue path")):
            closed = np.vstack([loop, loop[:1]])
            ax.plot(closed[:, 0], closed[:, 1], style, lw=1.2, label=label)
        ax.plot(*rim[0, :2], "ko", ms=6, label="start (heel)")
        k = len(rim) // 8
        ax.annotate("", rim[k + 5, :2], rim[k, :2],
                    arrowprops={"arrowstyle": "->", "color": "k", "lw": 1.5})
        ax.legend(loc="upper right", fontsize=8)
        s = arc_length(rim, closed=False)
        ax2.plot(s, rim[:, 2], "r-", lw=1, label="rim")
        ax2.plot(s, glue[:, 2], "k--", lw=1, label="glue path")
        ax2.set_xlabel("arc length from the heel [mm]")
        ax2.legend(fontsize=8)
    else:
        ax2.plot(v[:, 0], v[:, 2], ",", color="0.4")
        ax2.set_xlabel("x [mm]")
    ax2.set_ylabel("z [mm]")
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm] (heel -> toe)")
    ax.set_ylabel("y [mm]")
    name = f"EU {sole.spec.size_eu:g} {sole.spec.side}" if sole.spec else Path(sole.source or "").name
    e = sole.extent_mm
    ax.set_title(f"sole {name}: {e[0]:.0f} x {e[1]:.0f} x {e[2]:.0f} mm")
    return save_figure(fig, path, force=force)
