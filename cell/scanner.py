"""A laser-line triangulation profiler over the belt: rays, occlusion, noise, stitching.

Geometry (world frame, mm; think Keyence LJ-X or LMI Gocator): the laser emitter at
(0, 0, stand_off) fans ``n_rays`` rays in the plane x = 0 across the belt, ``spacing_mm`` apart
on the belt over ``field_mm``; the camera looks at the laser line from upstream, at
(-baseline, 0, stand_off) with baseline = stand_off * tan(triangulation angle). A point is
measured only where a laser ray first hits the belt or a sole **and** the camera sees that point
(a second ray, camera -> point, meets nothing on the way), with both incidence angles under
``max_incidence_deg``: steep walls and concave edges shadow as on a real sensor.

Profiles come at ``rate_hz`` while the belt carries the sole through the laser plane, so the
line spacing along the belt is speed / rate (0.2 mm by default). Each profile's points are
stitched into the belt frame with the encoder reading: belt x = -encoder. With belt jitter on
the belt's true travel wanders around speed * t; with encoder compensation the stitching uses the
encoder (exact), without it the nominal speed * t (the profiles land misplaced, as on a
time-triggered sensor that assumes a constant speed).

Measurement errors: Gaussian range noise along the laser ray (``noise_mm``), random point
dropouts, whole lost profiles, and height quantisation.

Ray casting: the conveyor's bodies stand still at one encoder reading ``e_ref`` and the rays move
instead: profile k, taken at belt travel x_k, is cast against the world shifted by e_ref - x_k.
That is exact for the belt (a box along x) and everything it carries, and lets all profiles go
to the caster in a few large batches. Camera rays whose low part (below the carried soles'
top) stays clear of the soles' bounding box cannot be shadowed and are not cast. Bodies not on
the conveyor (a robot downstream) must stay out of the scanner's view. Two casters give the same
points (tests check it): PyBullet's ``rayTestBatch`` on the world itself, or open3d's
``RaycastingScene`` built from the same meshes at the poses the bodies have in the world. open3d
is the default: measured on the default scan (``benchmarks/bench_scanner.py``) it casts 25-35x
more rays per second than ``rayTestBatch`` (6-8 M against 0.2-0.3 M on one thread) and makes
the whole scan 10-15x faster.

Speed: the rays go to the caster in chunks of ~32 k; between casts, column operations turn a
chunk's hits into incidence tests and the camera rays worth casting, then the seen hits into
stitched points in both frames, with the random draws, one per chunk, in a fixed order. A
second core goes to the caster's own threads (``threads``): open3d's calls keep the GIL (the
benchmark checks it), so a worker thread casting the next chunk cannot overlap the Python around
it, and one writing the points beside the casts was measured slower on two cores.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .checks import check_number
from .conveyor import Conveyor, ConveyorConfig, SolePose
from .errors import InputError, LimitError, ScanError
from .limits import check_scan
from .sole import Sole

if TYPE_CHECKING:  # pybullet loads with the first World, not with this module
    from .world import World

__all__ = ["ScannerConfig", "Scan", "scan", "scan_body", "plot_scan"]

logger = logging.getLogger(__name__)

CASTERS = ("open3d", "pybullet")
_VIEW_TOL_MM = 0.05  # the camera ray stops this short of the point: no self-hit at the point
_CHUNK_RAYS = 1 << 15  # laser rays cast at once (the random draws come per chunk)
_CONVEYOR, _POSE = ConveyorConfig(), SolePose()  # frozen defaults


@dataclass(frozen=True)
class ScannerConfig:
    """Settings of the laser-line profiler.

    Attributes:
        field_mm: width of the laser line on the belt in [mm] (centred across the belt).
        spacing_mm: distance between neighbouring laser rays on the belt in [mm].
        stand_off_mm: height of the laser emitter (and camera) above the belt in [mm].
        triangulation_angle_deg: angle between the laser plane and the camera's line of sight
            to the line's centre, in [deg]; sets the baseline.
        rate_hz: profiles per second in [Hz].
        noise_mm: standard deviation of the range noise along the laser ray in [mm].
        dropout: probability that a measured point is lost.
        line_dropout: probability that a whole profile is lost.
        quantisation_mm: height resolution in [mm] (0: none).
        max_incidence_deg: points seen by laser or camera at a larger incidence are lost.
        belt_jitter: the belt speed jitters (``ConveyorConfig.jitter_frac``, ``jitter_tau_s``).
        encoder_compensation: stitch with the encoder (True) or with nominal speed * t.
        caster: ``"open3d"`` (RaycastingScene, default) or ``"pybullet"`` (rayTestBatch).
        threads: ray-casting threads; 0 lets the caster use every core.
        margin_mm: belt travel scanned before and after the sole's footprint, in [mm].
    """

    field_mm: float = 320.0
    spacing_mm: float = 0.25
    stand_off_mm: float = 400.0
    triangulation_angle_deg: float = 30.0
    rate_hz: float = 500.0
    noise_mm: float = 0.05
    dropout: float = 0.005
    line_dropout: float = 0.0
    quantisation_mm: float = 0.01
    max_incidence_deg: float = 85.0
    belt_jitter: bool = False
    encoder_compensation: bool = True
    caster: str = "open3d"
    threads: int = 0
    margin_mm: float = 5.0

    def __post_init__(self):
        for name in ("field_mm", "spacing_mm", "stand_off_mm", "rate_hz"):
            check_number(getattr(self, name), name, positive=True)
        check_number(self.triangulation_angle_deg, "triangulation_angle_deg", low=1.0, high=80.0)
        check_number(self.noise_mm, "noise_mm", low=0.0, high=10.0)
        check_number(self.dropout, "dropout", low=0.0, high=0.99)
        check_number(self.line_dropout, "line_dropout", low=0.0, high=0.99)
        check_number(self.quantisation_mm, "quantisation_mm", low=0.0, high=10.0)
        check_number(self.max_incidence_deg, "max_incidence_deg", low=1.0, high=90.0)
        check_number(self.margin_mm, "margin_mm", low=0.0, high=1000.0)
        if self.n_rays > 100_000:
            raise LimitError(f"field_mm / spacing_mm gives {self.n_rays} rays per profile; "
                             "at most 100000", "spacing_mm", self.spacing_mm)
        if self.caster not in CASTERS:
            raise InputError(f"caster must be one of {', '.join(CASTERS)}, got {self.caster!r}")
        if isinstance(self.threads, bool) or not isinstance(self.threads, int) or self.threads < 0:
            raise InputError(f"threads must be an integer >= 0, got {self.threads!r}")
        for name in ("belt_jitter", "encoder_compensation"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"{name} must be True or False, got {getattr(self, name)!r}")

    @property
    def n_rays(self) -> int:
        """Laser rays per profile."""
        return int(round(self.field_mm / self.spacing_mm)) + 1

    @property
    def baseline_mm(self) -> float:
        """Distance from the laser emitter to the camera along the belt in [mm]."""
        return self.stand_off_mm * math.tan(math.radians(self.triangulation_angle_deg))

    @property
    def laser_mm(self) -> np.ndarray:
        """(3,) laser emitter, world frame, mm."""
        return np.array([0.0, 0.0, self.stand_off_mm])

    @property
    def camera_mm(self) -> np.ndarray:
        """(3,) camera centre, world frame, mm (upstream of the laser plane)."""
        return np.array([-self.baseline_mm, 0.0, self.stand_off_mm])

    def ideal(self) -> ScannerConfig:
        """The same scanner without noise, dropouts or quantisation."""
        return replace(self, noise_mm=0.0, dropout=0.0, line_dropout=0.0, quantisation_mm=0.0)


@dataclass(frozen=True, eq=False)
class Scan:
    """A stitched point cloud of one sole on the belt.

    Attributes:
        points_belt: (N, 3) measured points in the belt frame, mm (what a real cell has).
        points_sole: (N, 3) the same points in the sole frame, mm (the pose is known here).
        profile: (N,) int32, index of the profile each point belongs to.
        on_sole: (N,) bool, simulation truth: the laser hit the sole (not the belt).
        pose: the sole's pose on the belt.
        scanner: scanner settings.
        conveyor: conveyor settings.
        profile_encoder_mm: (K,) stitching encoder reading of every profile, mm.
        profile_travel_mm: (K,) true belt travel at every profile, mm.
        sole_origin_mm: (3,) the sole frame's origin in the sole mesh's own coordinates.
        rays_cast: laser and camera rays cast in total.
    """

    points_belt: np.ndarray
    points_sole: np.ndarray
    profile: np.ndarray
    on_sole: np.ndarray
    pose: SolePose
    scanner: ScannerConfig
    conveyor: ConveyorConfig
    profile_encoder_mm: np.ndarray
    profile_travel_mm: np.ndarray
    sole_origin_mm: np.ndarray
    rays_cast: int

    @property
    def encoder_mm(self) -> np.ndarray:
        """(N,) encoder reading used to stitch each point's profile, mm."""
        return self.profile_encoder_mm[self.profile]

    @property
    def line_spacing_mm(self) -> float:
        """Nominal distance between profiles along the belt, speed / rate, in [mm]."""
        return self.conveyor.speed_mm_s / self.scanner.rate_hz

    def points(self, frame: str = "sole") -> np.ndarray:
        """(N, 3) points in ``"sole"`` (the sole mesh's own coordinates) or ``"belt"`` frame."""
        if frame == "belt":
            return self.points_belt
        if frame == "sole":
            return self.points_sole + self.sole_origin_mm
        raise InputError(f"frame must be 'sole' or 'belt', got {frame!r}")

    def settings(self) -> dict:
        """JSON-ready description: settings, pose, sizes (the PLY's sidecar)."""
        return {
            "units": "mm",
            "points": int(len(self.points_belt)),
            "sole_points": int(self.on_sole.sum()),
            "profiles": int(len(self.profile_encoder_mm)),
            "line_spacing_mm": self.line_spacing_mm,
            "encoder_start_mm": float(self.profile_encoder_mm[0]),
            "encoder_end_mm": float(self.profile_encoder_mm[-1]),
            "pose": asdict(self.pose),
            "sole_origin_mm": self.sole_origin_mm,
            "scanner": asdict(self.scanner),
            "conveyor": asdict(self.conveyor),
            "rays_cast": self.rays_cast,
        }

    def save(self, path: str | os.PathLike, *, frame: str = "sole", force: bool = False,
             extra: dict | None = None) -> tuple[Path, Path]:
        """Write the points as a PLY (mm) and the settings as JSON beside it (same stem).

        Args:
            path: the point-cloud file (``.ply``; ``.pcd``/``.xyz`` also work).
            frame: ``"sole"`` (the sole mesh's own coordinates) or ``"belt"``.
            force: overwrite existing files.
            extra: more JSON entries (e.g. the seed and the mesh path).

        Returns:
            (cloud path, JSON path). Nothing is written if either exists and ``force`` is false.
        """
        from .io import check_writable, write_json, write_point_cloud

        path = Path(path)
        side = path.with_suffix(".json")
        if side == path:
            raise InputError(f"{path}: the point cloud needs a suffix other than .json")
        pts = self.points(frame)
        check_writable(path, force)
        check_writable(side, force)
        write_point_cloud(path, pts, force=force)
        write_json(side, {"frame": frame, **self.settings(), **(extra or {})}, force=force)
        return path, side


# -- ray casters -----------------------------------------------------------------------------------
# Both take rays as an (N, 6) float32 array: origin (mm, world) and the segment to its end.
class _PybulletCaster:
    """rayTestBatch on the world itself."""

    def __init__(self, conveyor: Conveyor, threads: int):
        self.world, self.threads = conveyor.world, threads

    def first_hits(self, rays):
        """(t in [0, 1] or inf, (N, 3) normals, (N,) body ids or -1) of the first hits."""
        a = rays[:, :3].astype(float)
        h = self.world.ray_test(a, a + rays[:, 3:], threads=self.threads)
        return np.where(h.hit, h.fraction, np.inf), h.normal, h.body

    def occluded(self, rays):
        """(N,) bool: the segment meets a body."""
        a = rays[:, :3].astype(float)
        return self.world.ray_test(a, a + rays[:, 3:], threads=self.threads).hit


class _Open3dCaster:
    """open3d RaycastingScene of the belt box and the carried soles at their world poses."""

    def __init__(self, conveyor: Conveyor, threads: int):
        import open3d as o3d
        import trimesh
        from scipy.spatial.transform import Rotation

        self.o3d, self.threads = o3d, threads
        self.scene = o3d.t.geometry.RaycastingScene()
        box = trimesh.creation.box(conveyor.belt_hi - conveyor.belt_lo)
        meshes = [(conveyor.body, box.vertices + (conveyor.belt_hi + conveyor.belt_lo) / 2,
                   box.faces)]
        for body in conveyor.carried:
            pos, q = conveyor.world.pose(body)  # where PyBullet holds it
            sole = conveyor.sole(body)
            meshes.append((body, sole.vertices @ Rotation.from_quat(q).as_matrix().T + pos,
                           sole.faces))
        self.body_of = np.full(len(meshes) + 1, -1, dtype=np.int64)  # last: INVALID_ID -> -1
        for body, v, f in meshes:
            gid = self.scene.add_triangles(o3d.core.Tensor.from_numpy(np.asarray(v, np.float32)),
                                           o3d.core.Tensor.from_numpy(np.asarray(f, np.uint32)))
            self.body_of[gid] = body

    def first_hits(self, rays):
        r = self.scene.cast_rays(self.o3d.core.Tensor.from_numpy(rays), nthreads=self.threads)
        t = r["t_hit"].numpy()
        gid = np.minimum(r["geometry_ids"].numpy(), len(self.body_of) - 1)
        return np.where(t <= 1.0, t, np.inf), r["primitive_normals"].numpy(), self.body_of[gid]

    def occluded(self, rays):
        occ = self.scene.test_occlusions(self.o3d.core.Tensor.from_numpy(rays), tnear=0.0,
                                         tfar=1.0, nthreads=self.threads)
        return occ.numpy().astype(bool)


# -- per-chunk column operations -------------------------------------------------------------------
# Column operations in a fixed floating-point order (a seed gives the same cloud to the last bit);
# the random draws come between them. Plain numpy, measured against the numba kernels that did
# the same (same cloud, bit for bit), CPU s of the default scan on one caster thread: the first
# scan in a process (what a command does) 1.16 numpy, 1.22-1.24 numba with its cache (numba
# already imported), 2.33 numba on a fresh clone; every further scan in the same process
# +0.07 for numpy (0.59-0.77 against 0.52-0.65).
def _laser_hits(t_hit, nrm, shift, seg_y, seg_z, unit_y, unit_z, h, b, b_n, cos_max, top,
                box_lo, box_hi):
    """The laser hits of one chunk, their incidence test, and the camera rays worth casting.

    Args: t_hit (m,) first-hit fraction along each laser ray (> 1 or inf: none); nrm (m, 3) its
    normal; shift (rows,) the laser plane's x in the frozen world for each profile of the chunk;
    seg_y, seg_z, unit_y, unit_z (n_rays,) the laser rays' segments and directions; h, b the
    stand-off and baseline (mm); b_n the baseline in nrm's dtype; cos_max the incidence limit;
    top the shadowers' top minus h; box_lo, box_hi (3,) the shadowers' box (mm, frozen world).

    Returns:
        per hit in ray order: ``hit`` (ray index), ``py``, ``pz`` (the hit below the emitter, mm),
        ``ok`` (both incidences pass); per camera ray that must be cast: ``cand`` (its hit) and
        ``cam`` (float32 origin and segment).
    """
    hit = np.flatnonzero(t_hit <= 1.0)
    row, i = np.divmod(hit, len(seg_y))
    th = t_hit[hit].astype(np.float64)
    y, z = th * seg_y[i], th * seg_z[i]
    nx, ny, nz = nrm[hit].T
    dist = np.sqrt(b * b + y * y + z * z)
    ok = ((np.abs(ny * unit_y[i] + nz * unit_z[i]) >= cos_max)
          & (np.abs(nx * b_n + ny * y + nz * z) >= cos_max * dist))
    # The camera ray leaves the box's height after the fraction f of its way up; before that
    # it spans x in [wx - f b, wx] and y between y and (1 - f) y.
    f = np.minimum(np.maximum((top - z) / -z, 0.0), 1.0)
    wx, y_far = shift[row], (1.0 - f) * y
    cand = np.flatnonzero(ok & (f > 0) & (wx >= box_lo[0]) & (wx - f * b <= box_hi[0])
                          & (np.maximum(y, y_far) >= box_lo[1])
                          & (np.minimum(y, y_far) <= box_hi[1]))
    short = 1.0 - _VIEW_TOL_MM / dist[cand]  # stops just short of the point: no self-hit
    cam = np.empty((len(cand), 6), np.float32)
    cam[:, 0], cam[:, 1], cam[:, 2] = wx[cand] - b, 0.0, h
    cam[:, 3], cam[:, 4], cam[:, 5] = b * short, y[cand] * short, z[cand] * short
    return hit, y, z, ok, cand, cam


def _measure(j, noise, q_mm, hit, py, pz, hit_body, body, ks, enc, unit_y, unit_z, h, c, s, tx,
             ty, belt, sole, prof, on, o):
    """Write the measured hits ``j`` (hit indices) as points from row ``o`` on; returns the end.

    noise (len(j),) or (0,): range noise along the laser ray (mm); q_mm height quantisation (0:
    none); ks (rows,) profile index per row; enc (K,) stitching encoder per profile; (c, s, tx,
    ty): belt -> sole frame as SolePose.to_sole (rotation by -yaw after the shift (tx, ty)).
    Writes belt, sole (N, 3) points (mm), prof (N,) profile and on (N,) on the body.
    """
    r = hit[j]
    row, i = np.divmod(r, len(unit_y))
    y, z = py[j], h + pz[j]
    if len(noise):
        y, z = y + noise * unit_y[i], z + noise * unit_z[i]
    if q_mm > 0:
        z = np.rint(z / q_mm) * q_mm
    x = -enc[ks[row]]  # stitch: the laser plane is belt x = -encoder
    e = o + len(j)
    belt[o:e, 0], belt[o:e, 1], belt[o:e, 2] = x, y, z
    x, y = x + tx, y + ty
    sole[o:e, 0], sole[o:e, 1], sole[o:e, 2] = c * x - s * y, s * x + c * y, z
    prof[o:e], on[o:e] = ks[row], hit_body[r] == body
    return e


# -- scanning -------------------------------------------------------------------------------------
def scan(sole: Sole, *, scanner: ScannerConfig = ScannerConfig(),
         conveyor: ConveyorConfig = _CONVEYOR, pose: SolePose = _POSE,
         rng: np.random.Generator, world: World | None = None, progress: bool = False) -> Scan:
    """Scan a sole carried through the profiler on the belt.

    Args:
        sole: the sole (its mesh in the sole frame).
        scanner: profiler settings.
        conveyor: belt settings.
        pose: the sole's pose on the belt.
        rng: source of the noise, dropouts and belt jitter.
        world: a World to build the conveyor and sole body in (they stay in it, the belt at the
            end of the scan); None: a private World, closed afterwards.
        progress: show a progress bar.

    Returns:
        The stitched Scan.

    Raises:
        MeshError: the sole does not fit on the belt.
        ScanError: the sole is outside the scanner's field or nothing was measured on it.
        LimitError: the scan would cast more than :data:`cell.limits.MAX_SCAN_RAYS` rays.
    """
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    own = world is None
    from .world import World

    w = World() if world is None else world
    try:
        belt = Conveyor(w, conveyor)
        body = belt.place(sole, pose)
        return scan_body(belt, body, scanner=scanner, rng=rng, progress=progress)
    finally:
        if own:
            w.close()


def scan_body(conveyor: Conveyor, body: int, *, scanner: ScannerConfig = ScannerConfig(),
              rng: np.random.Generator, progress: bool = False) -> Scan:
    """Scan a sole body already on a :class:`Conveyor` (see :func:`scan`).

    The belt runs from just before the sole's footprint reaches the laser plane until just after
    it has left it; the conveyor is left at the last profile's travel.
    """
    from tqdm import tqdm

    if not isinstance(scanner, ScannerConfig):
        raise InputError(f"scanner must be a ScannerConfig, got {type(scanner).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    cfg, belt_cfg = scanner, conveyor.config
    sole, pose = conveyor.sole(body), conveyor.pose(body)
    vb = pose.to_belt(sole.vertices)
    lo, hi = vb.min(0), vb.max(0)
    half = cfg.field_mm / 2
    if lo[1] < -half or hi[1] > half:
        raise ScanError(f"sole at {pose} spans y = {lo[1]:.1f} .. {hi[1]:.1f} mm, outside the "
                        f"scanner's field of +-{half:.0f} mm")
    if hi[2] > 0.8 * cfg.stand_off_mm:
        raise ScanError(f"sole is {hi[2]:.0f} mm tall: too close to the scanner "
                        f"(stand-off {cfg.stand_off_mm:.0f} mm)")

    # Profile times and belt travel: from footprint + margin entering to leaving the laser plane.
    e0, e1 = -(hi[0] + cfg.margin_mm), -(lo[0] - cfg.margin_mm)
    check_scan(cfg, belt_cfg, e1 - e0)  # the rays it will cast, before any is
    v = belt_cfg.speed_mm_s
    n = int(math.ceil((e1 - e0) * cfg.rate_hz / v)) + 1
    jitter_rng = rng if cfg.belt_jitter else None
    while True:
        t = np.arange(n) / cfg.rate_hz
        travel = belt_cfg.travel_mm(t, rng=jitter_rng)
        if travel[-1] >= e1 - e0:
            break
        n = int(n * 1.25) + 1
    k_n = int(np.searchsorted(travel, e1 - e0 - 1e-9)) + 1
    t, travel = t[:k_n], travel[:k_n]
    x_act = e0 + travel
    enc = x_act if cfg.encoder_compensation else e0 + v * t
    lines = np.ones(k_n, bool) if cfg.line_dropout == 0 else rng.random(k_n) >= cfg.line_dropout
    profiles = np.flatnonzero(lines)

    e_ref = 0.5 * (e0 + e1)
    conveyor.move_to(e_ref)
    caster = (_Open3dCaster if cfg.caster == "open3d" else _PybulletCaster)(conveyor, cfg.threads)
    # Box around everything that can shadow (the carried soles, frozen world): a camera ray that
    # stays clear of it needs no test (the belt is below every camera ray).
    shadowers = np.vstack([conveyor.pose(c).to_belt(conveyor.sole(c).vertices)
                           for c in conveyor.carried]) + [e_ref, 0.0, 0.0]
    box_lo, box_hi = shadowers.min(0), shadowers.max(0)
    # Laser ray i runs from the emitter along seg[i] (in the plane x = 0) to just under the belt
    # top. A hit at fraction t is (0, t seg_y, H + t seg_z) in the sensor frame; the camera
    # sees it along (b, t seg_y, t seg_z) from (-b, 0, H): everything is a column operation.
    ys = np.linspace(-half, half, cfg.n_rays)
    seg_y, seg_z = 1.02 * ys, np.full_like(ys, -1.02 * cfg.stand_off_mm)
    norm = np.hypot(seg_y, seg_z)
    unit_y, unit_z = seg_y / norm, seg_z / norm
    h_mm, b_mm = cfg.stand_off_mm, cfg.baseline_mm
    cos_max = math.cos(math.radians(cfg.max_incidence_deg))
    per = max(1, _CHUNK_RAYS // cfg.n_rays)  # profiles per chunk
    laser = np.empty((per * cfg.n_rays, 6), np.float32)
    laser[:, 1:4] = (0.0, h_mm, 0.0)
    laser[:, 4], laser[:, 5] = np.tile(seg_y, per), np.tile(seg_z, per)
    cap = len(profiles) * cfg.n_rays  # at most one point per laser ray
    points_belt, points_sole = np.empty((cap, 3)), np.empty((cap, 3))
    k, on = np.empty(cap, np.int32), np.empty(cap, bool)
    # Belt -> sole frame, exactly as SolePose.to_sole: shift by -translation, rotate by -yaw.
    rot_c, rot_s = math.cos(math.radians(pose.yaw_deg)), -math.sin(math.radians(pose.yaw_deg))
    top, no_noise = box_hi[2] - h_mm, np.empty(0)
    n_pts = rays_cast = 0
    with tqdm(total=len(profiles), disable=not progress, unit="profile", desc="scan") as bar:
        for s in range(0, len(profiles), per):
            ks = profiles[s:s + per]
            shift = e_ref - x_act[ks]                    # the laser plane in the frozen world
            m = len(ks) * cfg.n_rays
            laser[:m, 0] = np.repeat(shift, cfg.n_rays)
            t_hit, nrm, hit_body = caster.first_hits(laser[:m])
            hit, py, pz, ok, cand, cam = _laser_hits(
                t_hit, nrm, shift, seg_y, seg_z, unit_y, unit_z, h_mm, b_mm, nrm.dtype.type(b_mm),
                cos_max, top, box_lo, box_hi)
            # The camera's ray to each hit stops just short of it: any hit on it is a shadow.
            ok[cand[caster.occluded(cam)]] = False
            j = np.flatnonzero(ok)
            n_cam = len(cand)
            rays_cast += m + n_cam
            # Measurement errors (a seed gives one cloud: the draws come in a fixed order).
            if cfg.dropout > 0:
                j = j[rng.random(len(j)) >= cfg.dropout]
            noise = cfg.noise_mm * rng.standard_normal(len(j)) if cfg.noise_mm > 0 else no_noise
            n_pts = _measure(j, noise, cfg.quantisation_mm, hit, py, pz, hit_body, body, ks, enc,
                             unit_y, unit_z, h_mm, rot_c, rot_s, -pose.x_mm, -pose.y_mm,
                             points_belt, points_sole, k, on, n_pts)
            bar.update(len(ks))
    conveyor.move_to(float(x_act[-1]))
    points_belt, points_sole, k, on = points_belt[:n_pts], points_sole[:n_pts], k[:n_pts], on[:n_pts]
    if not on.any():
        raise ScanError(f"the scan measured no point on the sole ({len(on)} belt points)")
    logger.info("scan: %d profiles, %d points (%d on the sole), %d rays cast", len(profiles),
                len(on), int(on.sum()), rays_cast)
    return Scan(points_belt, points_sole, k, on, pose, cfg, belt_cfg, enc.copy(), x_act,
                np.array(sole.origin_mm, dtype=float), rays_cast)


# -- figure ----------------------------------------------------------------------------------------
def plot_scan(scan_: Scan, path: str | os.PathLike, *, frame: str = "sole", sole: Sole | None = None,
              force: bool = False, max_points: int = 300_000) -> Path:
    """PNG of the cloud from above, coloured by height (every k-th point if it is large).

    Args:
        scan_: the scan.
        path: PNG file.
        frame: ``"sole"`` or ``"belt"`` (as :meth:`Scan.points`).
        sole: draw this sole's ground-truth rim on top (sole frame only).
        force: overwrite.
        max_points: at most this many points are drawn.
    """
    from .plots import figure, save_figure

    pts = scan_.points(frame)
    step = max(1, int(math.ceil(len(pts) / max_points)))
    p = pts[::step]
    fig, ax = figure(figsize=(9, 5))
    sc = ax.scatter(p[:, 0], p[:, 1], c=p[:, 2], s=0.2, cmap="viridis", linewidths=0,
                    rasterized=True)
    fig.colorbar(sc, ax=ax, label="z [mm]", shrink=0.8)
    if sole is not None and sole.rim is not None and sole.has_ground_truth and frame == "sole":
        rim = np.vstack([sole.rim, sole.rim[:1]]) + sole.origin_mm
        ax.plot(rim[:, 0], rim[:, 1], "r-", lw=0.8, label="true rim")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(f"scan ({frame} frame): {len(pts)} points, {len(scan_.profile_encoder_mm)} "
                 f"profiles, yaw {scan_.pose.yaw_deg:.1f} deg")
    return save_figure(fig, path, force=force)
