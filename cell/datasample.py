"""The cell's dataset sample: one random cycle as compact arrays (or the figure-rich run folder).

:func:`cell_sample` is the default sample function of :mod:`cell.dataset`. From the sample's seed
it draws a sole (size, side, shape), its pose on the belt and the scanner's noise, runs one cycle
in memory (:func:`cell.cellrun.simulate`: no run folder, figures or replay) and returns its
arrays, float32 where precision allows. Frames: the cloud, the true rim and glue path and the
knots are in the belt frame; the trajectory, joints' TCP and droplets in the world frame at the
robot station (belt x + ``station_shift_mm`` = world x); the bead along the true glue path (arc
length, sole frame). The fields (index columns) are the sole's parameters, its pose, the scanner
noise, the settings and the cycle's headline metrics.

The cloud (about 450 k points at the dataset's 0.5 x 0.4 mm grid, 5.4 MB as float32, 2.6 MB
compressed) is stored as the profiler measured it, which compresses 4x better: the points of
each profile in turn (``profile_points`` of them at belt x ``profile_x_mm``), each point's laser
ray (``cloud_ray``; ``ray_y_mm`` its y on the belt), the height in the sensor's 0.01 mm steps
(``cloud_z_10um``) and y's offset in um from the ray's line at that height (``cloud_dy_um``,
|dy| <= 2 um: the height's rounding). :func:`decode` (which :func:`cell.dataset.open` applies)
gives back ``points_mm`` (N, 3) float32, exact in x and z, y to 0.5 um. The mesh is regenerated
from the sole's parameters by :func:`sole_mesh` (stored only for a user mesh).

Labels per point: ``on_sole`` (the laser hit the sole), ``rim_distance_mm`` (float16, to 0.5 um
at 1 mm and 4 um at 10 mm: the exact distance to the true rim up to ``rim_clip_mm``, 10 mm by
default, and 10 mm beyond) and ``rim_index`` (the nearest true-rim sample where that distance is
at most ``rim_tol_mm``, 1 mm, else -1). Why clipped: the label is about the edge, and 80 % of the
points (belt and sole interior) lie farther than 10 mm from it; the unclipped distance costs
0.5 MB more per sample and 0.4-0.9 s more to compute (``rim_clip_mm=1000`` gives it).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from .checks import check_int, check_number
from .dataset import sample_function
from .errors import InputError

__all__ = ["DATASET_SCANNER", "check_params", "cell_sample", "sample_settings", "decode",
           "sole_mesh"]

logger = logging.getLogger(__name__)

DATASET_SCANNER: dict[str, Any] = {"spacing_mm": 0.5, "rate_hz": 250.0, "threads": 1}
"""The dataset's scan grid: 0.5 mm between rays, 0.4 mm between profiles at the belt's 100 mm/s.
A quarter of the default scan's 1.9 M points: the rim stage's knots stay within 0.1 / 0.4 mm
(mean / max) of the truth, a sample fits in 2 MB, and the scan and rim stages take a quarter of
their time (the default grid's knots: 0.02 / 0.15 mm). One ray-casting thread: a dataset runs
one worker per core."""
_CLOUD = ("profile_points", "cloud_ray", "cloud_z_10um", "cloud_dy_um")


def check_params(*, n_knots: int = 85, knot_sets=(169, 85, 43), rim_tol_mm: float = 1.0,
                 rim_clip_mm: float = 10.0, mesh: str | None = None) -> None:
    """Raise :class:`~cell.errors.InputError` for parameters :func:`cell_sample` cannot use."""
    from .cellrun import MAX_KNOTS

    check_int(n_knots, "n_knots", low=4, high=MAX_KNOTS)
    if not isinstance(knot_sets, (list, tuple)) or not knot_sets:
        raise InputError(f"knot_sets must be a non-empty list of knot counts, got {knot_sets!r}")
    for n in knot_sets:
        check_int(n, "knot_sets[]", low=4, high=MAX_KNOTS)
    clip = check_number(rim_clip_mm, "rim_clip_mm", positive=True, high=1000.0)
    check_number(rim_tol_mm, "rim_tol_mm", positive=True, high=clip)
    if mesh is not None and not (isinstance(mesh, str) and Path(mesh).is_file()):
        raise InputError(f"mesh must be the path of a mesh file, got {mesh!r}")


def sample_settings(seed: int, *, n_knots: int = 85, mesh: str | None = None):
    """The :class:`~cell.cellrun.RunSettings` of the sample seeded ``seed``: a random sole (or
    ``mesh``) and pose, the scanner's noise drawn in [0.02, 0.1] mm, the dataset's scan grid."""
    from .cellrun import RunSettings
    from .scanner import ScannerConfig

    rng = np.random.default_rng(seed)
    noise = round(float(rng.uniform(0.02, 0.1)), 4)
    return RunSettings(seed=int(seed), random_sole=mesh is None, mesh=mesh, random_pose=True,
                       n_knots=n_knots, scanner=ScannerConfig(noise_mm=noise, **DATASET_SCANNER))


# -- reading: what cell.dataset.open applies, and the mesh --------------------------------------
def decode(sample: dict) -> dict:
    """A loaded sample with its cloud as ``points_mm`` (N, 3) float32, belt frame, and
    ``cloud_profile`` (N,) the profile of each point (the encoding's arrays but ``cloud_ray``
    removed)."""
    if not all(k in sample for k in _CLOUD):
        return sample
    h = sample["settings"]["scanner"]["stand_off_mm"]
    out = {k: v for k, v in sample.items() if k not in ("cloud_z_10um", "cloud_dy_um",
                                                          "profile_points")}
    out["points_mm"] = _points(sample, h).astype(np.float32)
    out["cloud_profile"] = np.repeat(np.arange(len(sample["profile_points"]), dtype=np.int32),
                                     sample["profile_points"])
    return out


def sole_mesh(sample: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (V, 3) mm, faces (F, 3))`` of a sample's sole in the sole frame: remade from its
    parameters (``cell.sole.make_sole``, the same mesh as the cycle's), or the stored user mesh."""
    if "mesh_vertices_mm" in sample:
        return sample["mesh_vertices_mm"], sample["mesh_faces"]
    from .sole import SoleSpec, make_sole

    spec = dict(sample["sole"])
    spec["bumps"] = tuple(tuple(b) for b in spec.get("bumps", ()))
    sole = make_sole(SoleSpec(**spec), margin_mm=sample["settings"]["margin_mm"])
    return sole.vertices, sole.faces


def _points(a: dict, stand_off_mm: float) -> np.ndarray:
    """(N, 3) float64 points of an encoded cloud, belt frame, mm."""
    h, z = stand_off_mm, a["cloud_z_10um"] * 0.01
    y = a["ray_y_mm"][a["cloud_ray"]] * (h - z) / h + a["cloud_dy_um"] * 1e-3
    return np.column_stack([np.repeat(a["profile_x_mm"], a["profile_points"]), y, z])


# -- making ------------------------------------------------------------------------------------
@sample_function("npz", "run", validate=check_params, load=decode)
def cell_sample(index: int, seed: int, work_dir: Path | None, *, n_knots: int = 85,
                knot_sets=(169, 85, 43), rim_tol_mm: float = 1.0, rim_clip_mm: float = 10.0,
                mesh: str | None = None) -> dict:
    """One random cell cycle: its arrays (``work_dir`` None: the npz format) or its run folder's
    files written into ``work_dir`` (the run format: settings, CSVs, PLY, STL, figures).

    Args:
        index: the sample's index (unused: everything comes from ``seed``).
        seed: the sample's seed.
        work_dir: where a run folder goes, or None.
        n_knots: knots of the executed cycle.
        knot_sets: knot counts extracted from the same scan (the paper's 169 / 85 / 43).
        rim_tol_mm: a point within this of the true rim gets its ``rim_index``.
        rim_clip_mm: ``rim_distance_mm`` is exact up to this and this beyond.
        mesh: a user mesh (in mm) instead of random parametric soles.

    Returns:
        The fields, ``timings_s`` per stage and (npz) ``arrays``.
    """
    from .cellrun import run_cell, simulate
    from .world import World

    settings = sample_settings(seed, n_knots=n_knots, mesh=mesh)
    also = tuple(int(n) for n in knot_sets if n != n_knots)
    if work_dir is not None:
        res = run_cell(settings, Path(work_dir) / "run", write_timings=False, replay=False,
                       also_knots=also)
        return {**_fields(res), "timings_s": res.timings_s}
    with World() as world:
        res = simulate(settings, world, also_knots=also)
    start = time.perf_counter()
    arrays = _arrays(res, tuple(int(n) for n in knot_sets), rim_tol_mm, rim_clip_mm)
    return {**_fields(res), "arrays": arrays,
            "timings_s": {**res.timings_s, "arrays": time.perf_counter() - start}}


def _fields(res) -> dict:
    spec = res.sole.spec
    s = res.settings
    return {"size_eu": spec.size_eu if spec else None, "side": spec.side if spec else None,
            "sole": dataclasses.asdict(spec) if spec else None, "pose": dataclasses.asdict(res.pose),
            "noise_mm": s.scanner.noise_mm, **res.summary,
            "station_shift_mm": s.layout.station_x_mm - res.pose.x_mm,
            "frames": {"cloud": "belt", "rim": "belt", "knots": "belt", "trajectory": "world",
                       "joints": "joint space", "droplets": "world",
                       "bead": "arc length along the true glue path (sole frame)"},
            "settings": s.to_dict()}


def _arrays(res, knot_sets: tuple[int, ...], rim_tol_mm: float, rim_clip_mm: float) -> dict:
    f4 = np.float32
    scan, s, pose = res.scan, res.settings, res.pose
    a = _encode_cloud(scan)
    a["on_sole"] = scan.on_sole
    if res.sole.rim is not None:
        rim = pose.to_belt(res.sole.rim)
        a["rim_distance_mm"], a["rim_index"] = _rim_labels(scan.points_belt, rim, rim_tol_mm,
                                                           rim_clip_mm)
        a["rim_mm"], a["glue_path_mm"] = rim.astype(f4), pose.to_belt(res.sole.glue_path).astype(f4)
    else:  # a user mesh: no truth, but its mesh (a generated one is remade from its parameters)
        a["mesh_vertices_mm"], a["mesh_faces"] = res.sole.vertices.astype(f4), res.sole.faces.astype(np.int32)
    for n in knot_sets:
        k = res.knot_sets[n]
        a[f"knots{n}_mm"], a[f"knots{n}_tangents"], a[f"knots{n}_normals"] = (
            x.astype(f4) for x in (k.positions, k.tangents, k.normals))
    t = res.trajectory.times(s.rate_hz)
    pos, vel, acc = res.trajectory.sample(t)
    a.update(trajectory_t_s=t.astype(f4), trajectory_mm=pos.astype(f4),
             trajectory_vel_mm_s=vel.astype(f4), trajectory_acc_mm_s2=acc.astype(f4),
             joints_t_s=res.joints.t_s.astype(f4), joints_rad=res.joints.q_rad.astype(f4),
             droplets_mm=res.deposit.points_mm.astype(f4),
             droplets_t_s=res.deposit.land_times_s.astype(f4))
    b = res.bead
    a.update(bead_s_mm=b.s_mm.astype(f4), bead_width_mm=b.width_mm.astype(f4),
             bead_offset_mm=b.offset_mm.astype(f4), bead_volume_mm3=b.volume_mm3.astype(f4),
             bead_covered=b.covered)
    return a


def _rim_labels(points, rim, tol_mm: float, clip_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """(N,) float16 distance to the closed polyline ``rim``, exact up to ``clip_mm`` and
    ``clip_mm`` beyond; (N,) int16 (int32 for a rim of 32 k samples or more) nearest rim sample
    where the distance is <= ``tol_mm``, else -1.

    Only points whose nearest rim sample is within ``clip_mm`` + half the longest segment can be
    within ``clip_mm`` of the polyline: a bounded k-d tree query of the points in the rim's box
    finds them (0.04 s for a 450 k-point scan against 0.4-0.9 s for the unbounded query of all)
    and they alone are projected exactly."""
    from scipy.spatial import cKDTree

    from .geometry import project_to_loop, segment_lengths

    reach = clip_mm + 0.5 * float(segment_lengths(rim).max())
    lo, hi = rim.min(axis=0) - reach, rim.max(axis=0) + reach
    # half the scan is belt; column by column: numpy's all(axis=1) over (N, 3) is 5x slower
    box = np.flatnonzero(np.logical_and.reduce([(points[:, k] >= lo[k]) & (points[:, k] <= hi[k])
                                                for k in range(3)]))
    found = cKDTree(rim).query(points[box], distance_upper_bound=reach)[0]
    near = box[np.isfinite(found)]
    dist = np.full(len(points), clip_mm)
    index = np.full(len(points), -1, np.int16 if len(rim) < 2**15 else np.int32)
    d, seg, frac = project_to_loop(points[near], rim)
    dist[near] = np.minimum(d, clip_mm)
    index[near] = np.where(d <= tol_mm, np.rint(seg + frac).astype(np.int64) % len(rim), -1)
    return dist.astype(np.float16), index


def _encode_cloud(scan) -> dict:
    """The cloud as the profiler measured it (see the module's docstring); checked to decode."""
    cfg = scan.scanner
    if not cfg.quantisation_mm == 0.01:
        raise InputError(f"the compact cloud needs the scanner's 0.01 mm height steps, got "
                         f"quantisation_mm={cfg.quantisation_mm}")
    p, h, half = scan.points_belt, cfg.stand_off_mm, cfg.field_mm / 2
    ray_y = np.linspace(-half, half, cfg.n_rays)
    # A point lies on its laser ray from the emitter (0, 0, h): y = ray_y (h - z) / h.
    ray = np.rint((p[:, 1] * h / (h - p[:, 2]) + half) / cfg.spacing_mm).astype(np.int64)
    z = np.rint(p[:, 2] / 0.01)
    dy = np.rint((p[:, 1] - ray_y[ray] * (h - z * 0.01) / h) * 1e3)
    # heights up to 0.8 stand-off = 320 mm fit int16 steps; points come profile by profile
    a = {"profile_x_mm": -scan.profile_encoder_mm, "ray_y_mm": ray_y,
         "profile_points": np.bincount(scan.profile, minlength=len(scan.profile_encoder_mm)),
         "cloud_ray": ray.astype(np.uint16), "cloud_z_10um": z.astype(np.int16),
         "cloud_dy_um": dy.astype(np.int8)}
    if np.any(np.diff(scan.profile) < 0) or np.abs(z).max(initial=0) > 32_000 or cfg.n_rays > 65_000:
        raise InputError("the compact cloud needs the points profile by profile, heights within "
                         "+-320 mm and at most 65 000 rays a profile")
    err = np.abs(_points(a, h) - p).max(initial=0.0)  # e.g. a point off its ray (int8 dy wraps)
    if not err <= 1e-3:
        raise InputError(f"the compact cloud decodes {err * 1e3:.2f} um off the scan (at most 1 um)")
    return a
